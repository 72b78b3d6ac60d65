//! Issue 21, items 5 and 6: a long Newton update is cut (and its failures retried with dt
//! halving), not called a singular system; "singular" is kept for a load that nothing
//! resists, and with self-contact it is reported as fast as without (the checks come before
//! the contact step limit, whose broad phase stays bounded).

use assert_cmd::Command;
use lamina::energy::TermSpec;
use lamina::mesh::generate;
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::NewtonFailure;
use lamina::time::{SolveError, StaticSettings, StaticSolver, StepSettings, Stepper};

/// `falling_plate_drag.toml`'s plate: 0.1 m x 0.1 m (5 x 5 nodes, alternating diagonals),
/// h = 1 mm, Y = 1 MPa, rho = 1000 kg/m^3 (m = 0.01 kg), gravity -9.81 m/s^2, quadratic air
/// drag (rho_f = 1.2 kg/m^3, C_d = 1.2); the nodes with x <= `fix_x` fixed (none if negative).
fn drag_plate(fix_x: f64) -> Model {
    let mesh = generate::rectangle(5, 5, 0.1, 0.1, generate::Diagonal::Alternating).unwrap();
    let fixed: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x <= fix_x).collect();
    Model::builder(mesh, Material::new(1e6, 1e-3))
        .terms(&lamina::model::default_terms())
        .term(TermSpec::new("drag").param("fluid_density", 1.2).param("drag_coefficient", 1.2))
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes(fixed)
        .build()
        .unwrap()
}

/// Runs `steps` implicit-Euler steps of `dt`; returns the final state and the Newton updates
/// cut to `max_step x L` (`NewtonReport::long_steps`) summed over the steps.
fn run(model: &Model, dt: f64, steps: usize) -> Result<(lamina::model::State, usize), SolveError> {
    let mut stepper = Stepper::new(model, StepSettings { dt, ..Default::default() }).unwrap();
    let mut state = model.initial_state();
    let mut long = 0;
    stepper.run(model, &mut state, steps, |_, s| long += s.newton.long_steps)?;
    Ok((state, long))
}

/// The free plate falling through air at dt = 5 s: the first update (the drag's Hessian is 0
/// at rest, so g dt^2 = 245 m) is longer than max_step x L = 1e3 x 0.1414 m. Before: "Newton
/// update of length 2.4525e2 exceeds 1.4142e2 ...: the system is singular", step 0, no
/// retry. Now the update is cut and the run completes (4 steps, 23 Newton iterations).
///
/// The plate falls flat (the elastic terms see a rigid translation), so every node follows
/// implicit Euler of the scalar v' = -g + k v^2, k = rho_f C_d A / (2 m) = 0.72 1/m:
/// v_{n+1} = v_n + dt (-g + k v_{n+1}^2), solved in closed form below (an independent
/// computation); node 12's z after 4 steps is dt sum v_n = -73.117077375 m. Measured
/// deviation 1.8e-9 m: Newton's tolerance (rtol 1e-8 of the step's force scale), so 1e-7 m.
#[test]
fn a_free_plate_with_drag_at_dt_5_s_is_cut_not_singular() {
    let model = drag_plate(-1.0);
    let (dt, g, k) = (5.0, 9.81, 0.5 * 1.2 * 1.2 * 0.01 / 0.01);
    let (state, long) = run(&model, dt, 4).unwrap_or_else(|e| panic!("{e}"));
    let (mut v, mut z) = (0.0f64, 0.0);
    for _ in 0..4 {
        // k dt v^2 - v + (v_n - g dt) = 0, the falling (negative) root.
        v = (1.0 - (1.0 - 4.0 * k * dt * (v - g * dt)).sqrt()) / (2.0 * k * dt);
        z += dt * v;
    }
    let z12 = state.q[3 * 12 + 2];
    println!("[free plate, dt = 5 s] z12 = {z12:.12e} m, expected {z:.12e} m; {long} long updates cut");
    assert!((z12 - z).abs() < 1e-7, "z12 = {z12} m, expected {z} m");
    // The terminal velocity sqrt(g / k) = 3.6912 m/s is the fixed point; after 4 steps of
    // 5 s (each divides the error by ~27) v is there to 1e-5 m/s.
    assert!((v + (g / k).sqrt()).abs() < 1e-5, "v = {v} m/s");
    assert!(long >= 1, "the first update is longer than max_step x L and must have been cut");
}

/// The same plate with its edge x = 0 fixed (one node line: no bending resistance at the
/// line, so it swings down like a curtain) at dt = 100 s: the first update, 1.43e5 m, was
/// "singular" before. Now implicit Euler reaches the static answer in 3 steps: the sheet
/// hangs straight down, its centre node 12 at x = 0 (by symmetry; measured 9e-14 m), y = b/2
/// less the Poisson contraction (measured 4.99936e-2 m), z = -(L/2 + u) with the stretch of a
/// sheet hanging under its own weight, u(s) = rho g (L s - s^2/2) / Y at s = L/2: u = 3 rho g
/// L^2 / (8 Y) = 3.679e-5 m (Y = 1 MPa, rho = 1000 kg/m^3, L = 0.1 m), z = -5.003679e-2 m;
/// measured -5.003723e-2 m: 4.4e-7 m (1.2 % of u) from the 5 x 5 mesh and the lumped mass,
/// so the tolerance is 1e-6 m. And a static solve from that state (an independent solver
/// on the same equilibrium equations) moves no node by more than 1e-9 m.
#[test]
fn an_edge_fixed_plate_at_dt_100_s_reaches_the_static_answer() {
    let model = drag_plate(1e-9);
    let (state, long) = run(&model, 100.0, 3).unwrap_or_else(|e| panic!("{e}"));
    let p = &state.q[3 * 12..3 * 12 + 3];
    let u = 3.0 * 1000.0 * 9.81 * 0.01 / (8.0 * 1e6);
    println!(
        "[edge-fixed plate, dt = 100 s] node 12 at {p:?} m; analytic z = {:e} m; {long} long updates cut",
        -(0.05 + u)
    );
    assert!(p[0].abs() < 1e-9, "x = {} m: not hanging straight down", p[0]);
    assert!((p[2] + 0.05 + u).abs() < 1e-6, "z = {} m, expected {} m", p[2], -(0.05 + u));
    assert!(long >= 1, "{long}");
    let mut q = state.q.clone();
    let r = StaticSolver::new(&model, StaticSettings::default()).unwrap().solve(&model, &mut q).unwrap();
    let moved = lamina::solve::max_abs(q.iter().zip(&state.q).map(|(a, b)| a - b));
    println!("[edge-fixed plate] static solve from the dt = 100 s state: moved {moved:e} m, {r:?}");
    assert!(moved < 1e-9, "moved {moved} m");
}

/// A singular system is still called one, with the supports named: the free plate with no
/// mass in a static solve (gravity, nothing holds it) fails at once with SingularStep,
/// whose advice is the supports, not dt halvings or load cuts.
#[test]
fn an_unsupported_static_plate_is_a_singular_system_naming_the_supports() {
    let model = drag_plate(-1.0);
    let mut q = model.initial_positions().to_vec();
    let e = StaticSolver::new(&model, StaticSettings::default()).unwrap().solve(&model, &mut q).unwrap_err();
    let text = e.to_string();
    println!("[unsupported static plate] {text}");
    assert!(e.is_singular(), "{text}");
    match &e {
        SolveError::Static { source, .. } => {
            assert!(matches!(source.failure, NewtonFailure::SingularStep { .. }), "{text}");
            assert_eq!(source.iterations, 0, "{text}");
        }
        _ => panic!("{text}"),
    }
    assert!(text.contains("the system is singular") && text.contains("missing boundary conditions"), "{text}");
    assert!(text.contains("to try: support the structure") && !text.contains("max_load_cuts"), "{text}");
}

/// A scene of the unsupported strip with self-contact: 0.1 m x 0.01 m, 41 x 17 nodes,
/// h = 0.1 mm, Y = 1 MPa, d_hat = 0.5 mm, gravity, a static solve, no boundary condition.
const FREE_FOLD: &str = r#"
title = "unsupported strip with self-contact"
terms = [{ kind = "stretch" }, { kind = "bend" }, { kind = "self_contact", d_hat = 5e-4 }]

[mesh.rectangle]
nx = 41
ny = 17
lx = 0.1
ly = 0.01
diagonal = "alternating"

[material]
youngs_modulus = 1e6
thickness = 1e-4

[mass]
density = 1000.0

[loads]
gravity = [0.0, 0.0, -9.81]

[integrator]
kind = "static"
"#;

/// Issue 21 item 6: without supports, the static strip with self-contact ran the contact
/// step limit on a 4.8e8 m update (every primitive swept over the whole strip) before the
/// singular test (measured before: 6.5 s, exit 1; the 101 x 41 strip was killed at 99 s with
/// 3.9 GB). Now Newton finds the singular system first: exit 2 (a fault of the scene) with
/// the singular-system message naming the missing boundary conditions.
#[test]
fn an_unsupported_strip_with_self_contact_is_a_singular_system_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("free_fold.toml");
    std::fs::write(&scene, FREE_FOLD).unwrap();
    let out = dir.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_lamina"))
        .args(["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    println!("[unsupported fold] exit {:?}: {stderr}", o.status.code());
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("the system is singular"), "{stderr}");
    assert!(stderr.contains("missing boundary conditions"), "{stderr}");
    assert!(stderr.contains("to try: support the structure"), "{stderr}");
    // The outputs of a solver failure are there (summary.json with the status).
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "failed", "{summary}");
}
