//! DisMech's stopping rule (`criterion = "dismech"`) on the DisMech shell cantilever: the
//! solve count Py-DiSMech makes with that rule, and what the rule costs in accuracy against
//! a tightly converged trajectory.

use lamina::energy::TermSpec;
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::{Criterion, NewtonSettings};
use lamina::time::{StepSettings, Stepper};

/// The DisMech shell cantilever (`scenes/dismech_shell_cantilever.toml`): 451 nodes, x <= 0.01 m
/// fixed, Y = 2e8 Pa, h = 1 mm, rho = 1200 kg/m^3, gravity, dt = 0.01 s, 80 steps.
fn cantilever() -> Option<Model> {
    let path = lamina::testing::shared_mesh("equilateral_mesh_40.txt")?;
    let mut mesh = lamina::io::read_mesh(&path).unwrap();
    mesh.orient_consistently().unwrap();
    let fixed: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x <= 0.01).collect();
    Some(
        Model::builder(mesh, Material::new(2e8, 1e-3))
            .term(TermSpec::new("stretch"))
            .term(TermSpec::new("bend"))
            .mass(MassSpec::Density(1200.0))
            .gravity([0.0, 0.0, -9.81])
            .fix_nodes(fixed)
            .build()
            .unwrap(),
    )
}

/// Positions after every step, and the solves (linear solves = Newton updates) in all.
fn run(model: &Model, newton: NewtonSettings) -> (Vec<Vec<f64>>, usize, f64) {
    let settings = StepSettings { dt: 0.01, end_time: 0.8, newton, ..Default::default() };
    let mut stepper = Stepper::new(model, settings).unwrap();
    let mut state = model.initial_state();
    let mut traj = Vec::new();
    let mut worst = 0.0f64;
    let r = stepper
        .run(model, &mut state, 80, |s, st| {
            traj.push(s.q.clone());
            worst = worst.max(st.newton.residuals.last().copied().unwrap_or(0.0));
        })
        .unwrap();
    (traj, r.iterations, worst)
}

/// With Py-DiSMech's defaults (tol 1e-4 N, ftol 1e-4, dtol 1e-2 m/s, min_force 1e-8 N, no line
/// search) lamina makes exactly the 105 solves Py-DiSMech makes for the 80 steps (measured
/// side by side, issue 11), and the trajectory stays within 2e-6 m of the tightly converged
/// one (max |f| < 1e-10 N) in every DOF at every step (issue 11 measured 1.65e-6 m at 0.11 s).
#[test]
fn dismech_rule_makes_dismechs_solves_and_costs_microns() {
    let Some(model) = cantilever() else { return };
    let newton = NewtonSettings::dismech();
    assert_eq!((newton.criterion, newton.tol, newton.ftol, newton.dtol), (Criterion::Dismech, 1e-4, 1e-4, 1e-2));
    let (rule, solves, _) = run(&model, newton);
    let tight =
        NewtonSettings { criterion: Criterion::Relative, tol: 1e-10, rtol: 0.0, step_tol: 0.0, ..Default::default() };
    let (reference, tight_solves, _) = run(&model, tight);
    let deviation = |traj: &[Vec<f64>]| {
        let mut worst = (0.0f64, 0);
        for (k, (a, b)) in traj.iter().zip(&reference).enumerate() {
            let d = a.iter().zip(b).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            if d > worst.0 {
                worst = (d, k + 1);
            }
        }
        worst
    };
    let worst = deviation(&rule);
    // The seed's rule at the same 1e-4 N (1-norm, update applied; with line search, as the peer
    // benchmark's `loose` run) for contrast.
    let seed_rule = NewtonSettings { criterion: Criterion::SumThenUpdate, tol: 1e-4, ..Default::default() };
    let (seed, seed_solves, _) = run(&model, seed_rule);
    let seed_worst = deviation(&seed);
    println!(
        "[dismech rule] seed rule (sum |f| < 1e-4 N): {seed_solves} solves, largest deviation {:.3e} m",
        seed_worst.0
    );
    assert!(seed_worst.0 < 1e-9, "{seed_worst:?}");
    println!(
        "[dismech rule] {solves} solves for 80 steps (tight: {tight_solves}); largest deviation from the tight trajectory {:.3e} m at step {} (t = {} s)",
        worst.0,
        worst.1,
        lamina::time::format_time(worst.1 as f64 * 0.01)
    );
    assert_eq!(solves, 105);
    assert!(worst.0 < 2e-6, "{worst:?}");
}

/// The rule's parts, on the same cantilever's first step: with `dtol` and `ftol` off and a
/// tolerance no solve can reach (and `min_force` off), the iteration limit is hit; `min_force` above the first
/// residual makes no solve at all; bad values are refused with the key named.
#[test]
fn dismech_rule_parts_and_settings() {
    let Some(model) = cantilever() else { return };
    let step = |newton: NewtonSettings| {
        let settings = StepSettings { dt: 0.01, max_dt_halvings: 0, newton, ..Default::default() };
        let mut state = model.initial_state();
        Stepper::new(&model, settings).unwrap().step(&model, &mut state).map(|s| (s.newton.iterations, state))
    };
    let strict = NewtonSettings {
        tol: 1e-30,
        ftol: 0.0,
        dtol: 0.0,
        min_force: 0.0,
        max_iterations: 5,
        ..NewtonSettings::dismech()
    };
    let e = step(strict).unwrap_err().to_string();
    assert!(e.contains("no convergence in 5 iterations"), "{e}");
    let (its, state) = step(NewtonSettings { min_force: 1e9, ..NewtonSettings::dismech() }).unwrap();
    assert_eq!(its, 0);
    assert_eq!(state.q, model.initial_positions());
    let bad = NewtonSettings { dtol: -1.0, ..NewtonSettings::dismech() };
    assert!(bad.validate().unwrap_err().contains("newton.dtol = -1 is invalid"));
    let none = NewtonSettings { tol: 0.0, ftol: 0.0, dtol: 0.0, ..NewtonSettings::dismech() };
    assert!(none.validate().unwrap_err().contains("could never stop"));
}
