//! Indefinite Hessians (issue 10, item 1): per-stencil PSD projection as a Hessian mode
//! (`terms.K.hessian = "projected"`) and as Newton's fallback before diagonal shifts
//! (`newton.indefinite = "project_then_shift"`, the default).
//!
//! The scene is the thin sheet: 0.2 m x 0.1 m, 21 x 11 nodes (parallel diagonals),
//! h = 0.5 mm, Y = 5 MPa, rho = 1000 kg/m^3, gravity -9.81 m/s^2 along z, the nodes on the
//! short edge x = 0 fixed. One fixed node line does not resist bending (no hinge straddles
//! it): the sheet is supported like a curtain on a rod and hangs straight down at rest,
//! stretched by its own weight, so its static tip has the closed form
//! `z_tip = -(L + rho g L^2 / (2 Y))` (uniaxial tension rho g (L - s) h per unit width,
//! in-plane modulus Y h of the lattice).
//!
//! `cargo test --release --test indefinite -- --nocapture` prints what was measured.

use lamina::assembly::Assembler;
use lamina::energy::{HessianMode, TermSpec};
use lamina::mesh::generate;
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::{Indefinite, NewtonFailure, NewtonSettings};
use lamina::time::{SolveError, StaticSettings, StaticSolver, StepSettings, Stepper};

const L: f64 = 0.2;
const RHO: f64 = 1000.0;
const YOUNG: f64 = 5e6;
const G: f64 = 9.81;

/// The sheet, both terms in Hessian mode `mode`.
fn sheet(mode: HessianMode) -> Model {
    let mesh = generate::rectangle(21, 11, L, 0.1, generate::Diagonal::Parallel).unwrap();
    Model::builder(mesh, Material::new(YOUNG, 0.5e-3))
        .term(TermSpec::new("stretch").hessian(mode))
        .term(TermSpec::new("bend").hessian(mode))
        .mass(MassSpec::Density(RHO))
        .gravity([0.0, 0.0, -G])
        .fix_nodes((0..11).map(|j| 21 * j))
        .build()
        .unwrap()
}

fn newton(indefinite: Indefinite) -> NewtonSettings {
    NewtonSettings { indefinite, ..Default::default() }
}

/// Implicit Euler, dt = 0.01 s, 30 steps: with diagonal shifts only, step 20 (t = 0.2 s ->
/// 0.21 s, the "step 21") fails and the message names the PSD settings; with the
/// projection fallback (the default) every step converges. The run is checked against
/// physics: implicit Euler only dissipates, so kinetic + elastic + gravitational energy
/// stays at or below its initial 0 (to 1e-9 of the energy turned over, m g |dz|), and no
/// node moves farther from its fixed neighbour on the rod than its rest distance x (1 + 1e-3)
/// (the sheet is nearly inextensible: rho g L / Y = 4e-4).
#[test]
fn thin_sheet_steps_through_the_fold_with_the_projection_fallback() {
    let model = sheet(HessianMode::Exact);
    // dt halvings off: this test is about the Hessian (tests/integrators.rs has the halvings).
    let settings =
        |indefinite| StepSettings { dt: 0.01, max_dt_halvings: 0, newton: newton(indefinite), ..Default::default() };
    let mut stepper = Stepper::new(&model, settings(Indefinite::Shift)).unwrap();
    let mut state = model.initial_state();
    let e = stepper.run(&model, &mut state, 30, |_, _| {}).unwrap_err();
    println!("[sheet] shifts only: {e}");
    match &e {
        SolveError::Step { step, source, .. } => {
            assert_eq!(*step, 20, "{e}");
            assert!(matches!(source.failure, NewtonFailure::Indefinite { projected: false, .. }), "{e}");
        }
        _ => panic!("{e}"),
    }
    assert!(e.to_string().contains("terms.K.hessian = \"projected\""), "{e}");

    let mut stepper = Stepper::new(&model, settings(Indefinite::ProjectThenShift)).unwrap();
    let mut state = model.initial_state();
    let r = stepper.run(&model, &mut state, 30, |_, _| {}).unwrap();
    println!(
        "[sheet] project_then_shift: {} steps, {} Newton iterations, {} projection fallbacks, {} shifts",
        r.steps, r.iterations, r.projection_fallbacks, r.factorization_fallbacks
    );
    assert_eq!(r.steps, 30);
    assert!(r.projection_fallbacks >= 1, "{r:?}");
    let q0 = model.initial_positions();
    let (m, f) = (model.masses(), model.external_force());
    let kinetic: f64 = (0..q0.len()).map(|d| 0.5 * m[d / 3] * state.v[d] * state.v[d]).sum();
    let work: f64 = (0..q0.len()).map(|d| f[d] * (state.q[d] - q0[d])).sum();
    let elastic = Assembler::energy(model.terms(), &state.q);
    let total = kinetic + elastic - work;
    println!(
        "[sheet] t = 0.3 s: kinetic {kinetic:e} J, elastic {elastic:e} J, gravity work {work:e} J, total {total:e} J"
    );
    assert!(work > 0.0 && total <= 1e-9 * work, "energy grew: {total:e} J");
    for j in 0..11 {
        let pin = 21 * j;
        for i in 1..21 {
            let n = pin + i;
            let d = (0..3).map(|c| (state.q[3 * n + c] - q0[3 * pin + c]).powi(2)).sum::<f64>().sqrt();
            let rest = L * i as f64 / 20.0;
            assert!(d <= rest * (1.0 + 1e-3), "node {n}: {d} m from the rod, rest {rest} m");
        }
    }
}

/// The static sheet in one load step (max_iterations = 200, no load cuts): with diagonal shifts only
/// Newton fails (the flat start is a mechanism, rotation about the rod, and the folding
/// iterates are strongly indefinite); with the projection fallback or in mode `projected` it
/// converges to the hanging sheet, whose mid-width tip (node 125) sits at
/// `-(L + rho g L^2 / (2 Y)) = -0.20003924 m` (to 10 % of the self-weight extension,
/// 3.9e-6 m: the fixed nodes hold the lateral contraction near the rod) and in the plane
/// x = 0 (to 1e-9 m).
#[test]
fn hanging_sheet_static_tip_matches_length_plus_self_weight_extension() {
    let extension = RHO * G * L * L / (2.0 * YOUNG);
    let expected = -(L + extension);
    for (mode, indefinite) in [
        (HessianMode::Exact, Indefinite::Shift),
        (HessianMode::Exact, Indefinite::ProjectThenShift),
        (HessianMode::Projected, Indefinite::Shift),
    ] {
        let model = sheet(mode);
        // Load cuts and proximal relaxation off: this test is about the Hessian (with the
        // default cuts shifts alone also get there, by smaller increments).
        let settings = StaticSettings {
            load_steps: 1,
            max_load_cuts: 0,
            relaxation: false,
            newton: NewtonSettings { max_iterations: 200, ..newton(indefinite) },
            ..Default::default()
        };
        let mut q = model.initial_positions().to_vec();
        let r = StaticSolver::new(&model, settings).unwrap().solve(&model, &mut q);
        match r {
            Err(e) => {
                println!("[hanging] {mode}, {indefinite:?}: {e}");
                assert_eq!((mode, indefinite), (HessianMode::Exact, Indefinite::Shift), "{e}");
            }
            Ok(r) => {
                let (x, z) = (q[3 * 125], q[3 * 125 + 2]);
                println!(
                    "[hanging] {mode}, {indefinite:?}: {} iterations, tip x = {x:e} m, z = {z:.9} m (expected {expected:.9} m)",
                    r.iterations()
                );
                assert_ne!((mode, indefinite), (HessianMode::Exact, Indefinite::Shift), "converged today?");
                assert!((z - expected).abs() <= 0.1 * extension, "tip z = {z} m, expected {expected} m");
                assert!(x.abs() <= 1e-9, "tip x = {x:e} m");
            }
        }
    }
}

/// Issue 10's static sheet "fails even with 50 load steps": the first increment (1/50 of the
/// load, and every cut of it) fails from the flat start, a mechanism (rotation about the rod)
/// that must swing through 90 degrees whatever the load. With the default settings the solver
/// then relaxes to the requested load step by proximal steps and goes on: all 50 load steps
/// complete and the tip is where the one-step solve puts it (the closed form, as above, to
/// 10 % of the self-weight extension); the relaxation steps are counted in the report.
#[test]
fn the_static_sheet_in_50_load_steps_converges_by_proximal_relaxation() {
    let extension = RHO * G * L * L / (2.0 * YOUNG);
    let expected = -(L + extension);
    let model = sheet(HessianMode::Exact);
    let settings = StaticSettings { load_steps: 50, ..Default::default() };
    let mut q = model.initial_positions().to_vec();
    let r = StaticSolver::new(&model, settings).unwrap().solve(&model, &mut q).unwrap();
    let (x, z) = (q[3 * 125], q[3 * 125 + 2]);
    println!(
        "[hanging, 50 load steps] {} load cuts, {} relaxation steps, {} Newton iterations, tip z = {z:.9} m (expected {expected:.9} m)",
        r.load_cuts,
        r.relaxation_steps,
        r.iterations()
    );
    assert!(r.relaxation_steps > 0, "the first increment needs the relaxation");
    assert!((z - expected).abs() <= 0.1 * extension, "tip z = {z} m, expected {expected} m");
    assert!(x.abs() <= 1e-9, "tip x = {x:e} m");
}

/// A stiffer plate (Y = 1e7 Pa, h = 1 mm, 0.1 m x 0.05 m, two node columns clamped) sagging
/// under gravity by ~1/10 of its length, where compressed edges and bent hinges have
/// indefinite stencil Hessians: Newton with projected Hessians (mode `projected`)
/// converges to the same static solution as with exact ones, to 1e-10 of the deflection.
#[test]
fn projected_mode_converges_to_the_exact_static_solution() {
    let solve = |mode: HessianMode| {
        let mesh = generate::rectangle(9, 5, 0.1, 0.05, generate::Diagonal::Alternating).unwrap();
        let model = Model::builder(mesh, Material::new(1e7, 1e-3))
            .term(TermSpec::new("stretch").hessian(mode))
            .term(TermSpec::new("bend").hessian(mode))
            .mass(MassSpec::Density(1000.0))
            .gravity([0.0, 0.0, -9.81 * 20.0])
            .fix_nodes((0..5).flat_map(|j| [9 * j, 9 * j + 1]))
            .build()
            .unwrap();
        let settings = StaticSettings {
            load_steps: 4,
            newton: NewtonSettings { rtol: 1e-13, step_tol: 1e-15, max_iterations: 200, ..Default::default() },
            ..Default::default()
        };
        let mut q = model.initial_positions().to_vec();
        let r = StaticSolver::new(&model, settings).unwrap().solve(&model, &mut q).unwrap();
        (q, r.iterations(), model.initial_positions().to_vec())
    };
    let (exact, it_exact, q0) = solve(HessianMode::Exact);
    let (projected, it_projected, _) = solve(HessianMode::Projected);
    let sag = exact.iter().zip(&q0).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    let diff = exact.iter().zip(&projected).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    println!("[plate] sag {sag:e} m; iterations exact {it_exact}, projected {it_projected}; max difference {diff:e} m");
    assert!(sag > 5e-3, "the plate must bend well into the nonlinear range: sag {sag} m");
    assert!(diff <= 1e-10 * sag, "projected solution off by {diff:e} m (sag {sag:e} m)");
}
