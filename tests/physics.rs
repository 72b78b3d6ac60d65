//! Physics validation of the stepper: the seed's scenes and the classical plate and beam
//! results the discrete model is known to reproduce (../shared/DESIGN.md, "physics facts").
//!
//! Every test prints what it measured, tagged `[scene]`:
//! `cargo test --release --test physics -- --nocapture`.
//! Long validations are `#[ignore]`d:
//! `cargo test --release --test physics -- --ignored --nocapture`.
//!
//! Facts used (equilateral meshes): in-plane `Y_2D = Y h`; cylindrical bending rigidity
//! `D = Y h^3 / 12` with bending Poisson ratio -1/3, so a narrow strip bends with
//! `EI = (8/9) D b` and its tip deflection is ~1.10 (limit 1.125) x Euler-Bernoulli with
//! `D b`; implicit Euler on `x'' = -omega^2 x` oscillates at `atan(omega dt)/dt` and damps
//! by `(1 + omega^2 dt^2)^(-1/2)` per step.

use lamina::app::tradeoff::CantileverStrip;
use lamina::bc::BoundaryError;
use lamina::energy::Backend;
use lamina::energy::TermSpec;
use lamina::mesh::{TriMesh, generate};
use lamina::model::{MassSpec, Material, Model, ModelError};
use lamina::solve::{Criterion, NewtonFailure, NewtonSettings};
use lamina::time::{SolveError, StaticSettings, StaticSolver, StepSettings, Stepper};
use nalgebra::Vector3;
use std::time::Instant;

// ---------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------

/// The seed's 4-node plate: nodes (m) (0,0,0), (0.01,0,0), (0.005,0.01,0), (0.005,-0.01,0);
/// triangles (1,2,3) and (2,1,4) give the seed's five edges and its hinge [1 2 3 4];
/// nodes 1-3 fixed; Y = 10 MPa, h = 1 mm, 10 g split equally, gravity -9.81 m/s^2 along z.
fn seed_model(backend: Backend) -> Model {
    let mesh = lamina::mesh::generate::four_node();
    Model::builder(mesh, seed_material())
        .term(TermSpec::new("stretch").backend(backend))
        .term(TermSpec::new("bend").backend(backend))
        .mass(MassSpec::Total(0.01))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes([0, 1, 2])
        .build()
        .unwrap()
}

fn seed_material() -> Material {
    Material::new(1e7, 1e-3)
}

/// The seed's tolerance: k_b / 0.01 m x 1e-3 = 9.6225e-5 N.
fn seed_tol() -> f64 {
    seed_material().hinge_stiffness() / 0.01 * 1e-3
}

/// The cantilever strip of [`CantileverStrip`] (the library's, shared with `lamina
/// tradeoff`): free length `l`, width `b` (m), `rows` rows of near-equilateral triangles
/// across, clamped at x <= 0 (two node layers); `tip`: the nodes at x = l.
fn strip(l: f64, b: f64, rows: usize) -> CantileverStrip {
    CantileverStrip::new(l, b, rows).unwrap()
}

/// Springs + hinges, density masses, gravity `-g` along z, clamped.
fn strip_model(s: &CantileverStrip, mat: Material, rho: f64, g: f64, backend: Backend) -> Model {
    Model::builder(s.mesh.clone(), mat)
        .term(TermSpec::new("stretch").backend(backend))
        .term(TermSpec::new("bend").backend(backend))
        .mass(MassSpec::Density(rho))
        .gravity([0.0, 0.0, -g])
        .fix_nodes(s.clamped.clone())
        .build()
        .unwrap()
}

fn mean_z(q: &[f64], nodes: &[usize]) -> f64 {
    nodes.iter().map(|&i| q[3 * i + 2]).sum::<f64>() / nodes.len() as f64
}

fn static_solve(model: &Model, settings: StaticSettings) -> (Vec<f64>, usize) {
    let mut q = model.initial_positions().to_vec();
    let r = StaticSolver::new(model, settings).unwrap().solve(model, &mut q).unwrap();
    (q, r.iterations())
}

fn sci(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.3e}")).collect::<Vec<_>>().join(", ")
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// Observed convergence orders `log(r_{k+1}/F) / log(r_k/F)` (2 for Newton's quadratic
/// convergence) over the iterations that start in the Newton basin (`r_k < F / 10`) and well
/// above the round-off floor (`r_k > 1e3 x floor`); a floor-limited `r_{k+1}` can only
/// lower the estimate.
fn convergence_orders(res: &[f64], scale: f64, floor: f64) -> Vec<f64> {
    let r: Vec<f64> = res.iter().map(|r| r / scale).collect();
    (0..r.len() - 1).filter(|&k| r[k] < 0.1 && r[k] * scale > 1e3 * floor).map(|k| r[k + 1].ln() / r[k].ln()).collect()
}

// ---------------------------------------------------------------------------------------
// The seed's 4-node plate
// ---------------------------------------------------------------------------------------

/// Positions of the free node measured with the seed's criterion (regression values;
/// physically checked below against the static equilibrium and by finite differences).
const SEED_NODE4: [(usize, [f64; 3]); 3] = [
    (10, [5.0e-3, -9.777862050e-3, -2.097887492e-3]),
    (100, [5.0e-3, -9.696584834e-3, -2.446405982e-3]),
    (500, [5.0e-3, -9.696584814e-3, -2.446406062e-3]),
];

#[test]
fn seed_four_node_plate_dynamic_and_static() {
    let model = seed_model(Backend::Ad);
    let settings =
        StepSettings { dt: 0.01, end_time: 5.0, newton: NewtonSettings::seed(seed_tol()), ..Default::default() };
    assert_eq!(settings.steps(), 500);
    let mut stepper = Stepper::new(&model, settings).unwrap();
    let mut state = model.initial_state();
    let mut at = Vec::new();
    let mut iters = Vec::new();
    let t0 = Instant::now();
    stepper
        .run(&model, &mut state, settings.steps(), |s, st| {
            iters.push(st.newton.iterations);
            if SEED_NODE4.iter().any(|(k, _)| *k == s.step) {
                at.push((s.step, s.time, s.position(3)));
            }
        })
        .unwrap();
    let wall = t0.elapsed().as_secs_f64();
    for ((step, t, p), (k, want)) in at.iter().zip(SEED_NODE4) {
        println!("[seed 4-node] t = {t:.2} s: node 4 = ({:.9e}, {:.9e}, {:.9e}) m", p.x, p.y, p.z);
        assert_eq!(*step, k);
        // x stays on the symmetry plane of the fixed triangle exactly.
        assert!((p.x - 0.005).abs() < 1e-15, "x = {}", p.x);
        // 1e-11 m: the recorded 10 digits; the converged Newton solution differs from the
        // exact implicit-Euler step by far less.
        assert!((p.y - want[1]).abs() < 1e-11 && (p.z - want[2]).abs() < 1e-11, "t = {t}: {p:?} vs {want:?}");
    }
    let mean = iters.iter().sum::<usize>() as f64 / iters.len() as f64;
    println!(
        "[seed 4-node] Newton iterations per step: first 10 {:?}, max {}, mean {mean:.2}; 500 steps in {wall:.3} s",
        &iters[..10],
        iters.iter().max().unwrap()
    );
    assert!(*iters.iter().max().unwrap() <= 4 && mean < 1.5);

    // Static equilibrium, and the dynamic run has converged to it (implicit Euler damps).
    let (qs, it) = static_solve(&model, StaticSettings::default());
    println!(
        "[seed 4-node] static equilibrium: node 4 = ({:.9e}, {:.9e}, {:.9e}) m, {it} iterations",
        qs[9], qs[10], qs[11]
    );
    let gap = max_abs_diff(&state.q, &qs);
    println!("[seed 4-node] |q(5 s) - q_static| = {gap:.2e} m");
    assert!(gap < 1e-10, "dynamic run at 5 s is {gap} m from the static solution");
    // Independent check of the static solution: central differences of the potential
    // energy (elastic - work of gravity) vanish at it, to 1e-7 of the weight m g.
    let mg = 0.0025 * 9.81;
    for d in 9..12 {
        let h = 1e-8;
        let (mut qp, mut qm) = (qs.clone(), qs.clone());
        qp[d] += h;
        qm[d] -= h;
        let g = (model.potential_energy(&qp) - model.potential_energy(&qm)) / (2.0 * h);
        assert!(g.abs() < 1e-7 * mg, "dPi/dq[{d}] = {g} N at the static solution");
    }
    // The node hangs below the plane; the springs are barely stretched (k_s >> k_b / l^2),
    // so node 4 stays ~0.01 m from nodes 1 and 2: the plate folds about the hinge.
    let p4 = Vector3::new(qs[9], qs[10], qs[11]);
    assert!(p4.z < -2e-3);
    let l = (p4 - Vector3::new(0.0, 0.0, 0.0)).norm() / 0.01118033988749895;
    assert!((l - 1.0).abs() < 1e-3, "edge [1 4] stretch {}", l - 1.0);
}

// ---------------------------------------------------------------------------------------
// Cantilever strip
// ---------------------------------------------------------------------------------------

/// Small deflection: tip deflection / Euler-Bernoulli (`w L^4 / (8 D b)`) ~ 1.10 on an
/// equilateral mesh (EI = (8/9) D b gives the limit 1.125).
fn strip_ratio(rows: usize) -> (f64, f64) {
    let (l, b, h, rho, y) = (0.1, 0.01, 1e-3, 1000.0, 1.5e9);
    let t0 = Instant::now();
    let s = strip(l, b, rows);
    let mat = Material::new(y, h);
    let model = strip_model(&s, mat, rho, 9.81, Backend::Ad);
    let (q, it) = static_solve(&model, StaticSettings::default());
    let tip = -mean_z(&q, &s.tip);
    let eb = rho * h * b * 9.81 * l.powi(4) / (8.0 * mat.bending_rigidity() * b);
    println!(
        "[strip] L/b = 10, {rows} rows across: {} nodes, cell {:.3e} m, tip {tip:.6e} m, tip/L {:.4}, tip / EB = {:.4}, {it} Newton iterations, {:.2} s",
        model.n_nodes(),
        s.cell,
        tip / l,
        tip / eb,
        t0.elapsed().as_secs_f64()
    );
    (tip / eb, tip / l)
}

#[test]
fn cantilever_strip_small_deflection_vs_euler_bernoulli() {
    for rows in [8, 16, 32] {
        let (ratio, tip_over_l) = strip_ratio(rows);
        assert!(tip_over_l < 0.05, "not a small deflection: tip/L = {tip_over_l}");
        // The acceptance band (>= 16 rows): 1.10 +/- 0.03. 8 rows is reported only.
        if rows >= 16 {
            assert!((ratio - 1.10).abs() < 0.03, "{rows} rows: ratio {ratio}");
        }
        // Never softer than the narrow-strip limit (8/9) D b by more than the clamp's
        // discretization (~cell / L): ratio <= 1.125 + 1 %.
        assert!(ratio < 1.125 * 1.01, "{rows} rows: ratio {ratio}");
    }
}

/// Large deflection under self-weight, beta = w L^3 / EI = 10 with EI = (8/9) D b: the
/// elastica gives v/L = 0.70020.
fn elastica(l: f64, b: f64, h: f64, rows: usize, load_steps: usize) -> f64 {
    let t0 = Instant::now();
    let s = strip(l, b, rows);
    let mat = Material::new(1e9, h);
    let ei = 8.0 / 9.0 * mat.bending_rigidity() * b;
    let rho = 1000.0;
    let g = 10.0 * ei / l.powi(3) / (rho * h * b);
    let model = strip_model(&s, mat, rho, g, Backend::Ad);
    let (q, it) = static_solve(&model, StaticSettings { load_steps, ..Default::default() });
    let v = -mean_z(&q, &s.tip) / l;
    println!(
        "[elastica] beta = 10, L/b = {:.0}, {rows} rows, Searle b^2/(L h) = {:.3}: v/L = {v:.5} (elastica 0.70020, {:+.2} %), {load_steps} load steps, {it} Newton iterations, {:.2} s",
        l / b,
        b * b / (l * h),
        100.0 * (v / 0.70020 - 1.0),
        t0.elapsed().as_secs_f64()
    );
    v
}

#[test]
fn elastica_large_deflection_beta_10() {
    // Narrow strip (Searle parameter b^2/(R h) << 1, so the anticlastic curvature is free and
    // EI = (8/9) D b holds at large curvature too): within 0.5 % (measured +0.21 %; the small-
    // deflection ratio of this mesh is ~0.5 % off 1.125, which moves v/L by ~0.15 %).
    let v = elastica(0.1, 0.005, 2e-3, 8, 3);
    assert!((v / 0.70020 - 1.0).abs() < 5e-3, "v/L = {v}");
    // The strip (L/b = 10, h = 1 mm): b^2/(L h) = 1, so at large curvature the
    // anticlastic bending is partly suppressed and the strip is stiffer than (8/9) D b
    // (towards D b): v/L a little below the elastica (measured -0.62 %); 1.5 % band.
    let v = elastica(0.1, 0.01, 1e-3, 16, 3);
    assert!(v < 0.70020 && (v / 0.70020 - 1.0).abs() < 0.015, "v/L = {v}");
}

#[test]
fn first_bending_frequency_with_implicit_euler_dispersion() {
    let (l, b, h, rho, y) = (0.1, 0.01, 1e-3, 1000.0, 1.5e9);
    let rows = 8;
    let s = strip(l, b, rows);
    let mat = Material::new(y, h);
    let model = strip_model(&s, mat, rho, 9.81, Backend::Ad);
    let ei = 8.0 / 9.0 * mat.bending_rigidity() * b;
    let omega = 1.8751f64.powi(2) * (ei / (rho * h * b * l.powi(4))).sqrt();
    let wdt = 0.1;
    let dt = wdt / omega;
    // Static deflection: the oscillation's centre, and the mesh's own EI.
    let (qs, _) = static_solve(&model, StaticSettings::default());
    let zs = mean_z(&qs, &s.tip);
    let eb = rho * h * b * 9.81 * l.powi(4) / (8.0 * mat.bending_rigidity() * b);
    let ratio = -zs / eb;
    let omega_eff = omega * (1.125 / ratio).sqrt();
    // Released from flat under gravity: mostly mode 1 about the static shape; implicit Euler
    // damps the higher modes (omega_2 dt = 0.63) within a few dozen steps.
    let mut stepper = Stepper::new(&model, StepSettings { dt, ..Default::default() }).unwrap();
    let mut state = model.initial_state();
    let period = 2.0 * std::f64::consts::PI / omega;
    let steps = (3.3 * period / dt) as usize;
    let mut z = vec![mean_z(&state.q, &s.tip)];
    let t0 = Instant::now();
    let r = stepper.run(&model, &mut state, steps, |st, _| z.push(mean_z(&st.q, &s.tip))).unwrap();
    // Extremes of the tip by parabolic interpolation: (time, displacement from static).
    let mut ext = Vec::new();
    for k in 1..z.len() - 1 {
        let (a, m, c) = (z[k - 1], z[k], z[k + 1]);
        if (m - a) * (c - m) < 0.0 {
            let off = 0.5 * (a - c) / (a - 2.0 * m + c);
            ext.push(((k as f64 + off) * dt, m - 0.25 * (a - c) * off - zs));
        }
    }
    assert!(ext.len() >= 6, "extremes {ext:?}");
    // Skip the first extreme (higher modes not yet damped).
    let e = &ext[1..];
    let half = (e[e.len() - 1].0 - e[0].0) / (e.len() - 1) as f64;
    let omega_num = std::f64::consts::PI / half;
    // Undo implicit Euler's dispersion: omega_num = atan(omega dt) / dt.
    let omega_model = (omega_num * dt).tan() / dt;
    // Amplitude decay per half period vs (1 + omega^2 dt^2)^(-N/2), N = half / dt steps.
    let decay: Vec<f64> = e.windows(2).map(|w| (w[1].1 / w[0].1).abs()).collect();
    let mean_decay = decay.iter().sum::<f64>() / decay.len() as f64;
    let w_dt = omega_model * dt;
    let expected_decay = (1.0 + w_dt * w_dt).powf(-0.5 * half / dt);
    println!(
        "[frequency] {rows} rows, omega dt = {wdt}: {steps} steps, {} Newton iterations, {:.2} s",
        r.iterations,
        t0.elapsed().as_secs_f64()
    );
    println!(
        "[frequency] f_EB(EI = 8/9 D b) = {:.4} Hz; measured numerical {:.4} Hz (implicit Euler predicts atan(omega dt)/dt = {:.4} Hz from f_EB, {:.4} Hz from this mesh's static EI); model frequency tan(omega_num dt)/dt = {:.4} Hz: {:+.3} % vs f_EB, {:+.3} % vs f with this mesh's static EI",
        omega / (2.0 * std::f64::consts::PI),
        omega_num / (2.0 * std::f64::consts::PI),
        (omega * dt).atan() / dt / (2.0 * std::f64::consts::PI),
        (omega_eff * dt).atan() / dt / (2.0 * std::f64::consts::PI),
        omega_model / (2.0 * std::f64::consts::PI),
        100.0 * (omega_model / omega - 1.0),
        100.0 * (omega_model / omega_eff - 1.0)
    );
    println!(
        "[frequency] amplitude ratio per half period {mean_decay:.5} (implicit Euler: {expected_decay:.5}); per period {:.4}",
        mean_decay * mean_decay
    );
    // The numerical period is far from the physical one (atan(0.1)/0.1 = 0.9967): the test
    // would fail by 0.3 % without the dispersion correction.
    assert!((omega_num / ((omega_eff * dt).atan() / dt) - 1.0).abs() < 2e-3);
    // Model frequency vs theory: the mesh's EI is ~0.5 % above (8/9) D b (static ratio
    // 1.12 vs 1.125), hence 1 % against f_EB and 0.2 % against the static-EI frequency.
    assert!((omega_model / omega - 1.0).abs() < 1e-2);
    assert!((omega_model / omega_eff - 1.0).abs() < 2e-3);
    // Damping as predicted, within 0.5 % (the mode-1 amplitude is measured at the tip only).
    assert!((mean_decay / expected_decay - 1.0).abs() < 5e-3, "{decay:?}");
}

// ---------------------------------------------------------------------------------------
// Simply supported square plate
// ---------------------------------------------------------------------------------------

/// Navier series of the simply supported square plate under uniform load `q` (Pa).
fn navier(x: f64, y: f64, a: f64, q: f64, d: f64) -> f64 {
    use std::f64::consts::PI;
    let mut w = 0.0;
    for m in (1..400).step_by(2) {
        for n in (1..400).step_by(2) {
            let (m, n) = (m as f64, n as f64);
            w += (m * PI * x / a).sin() * (n * PI * y / a).sin() / (m * n * (m * m + n * n).powi(2));
        }
    }
    16.0 * q * a.powi(4) / (PI.powi(6) * d) * w
}

/// Relative error of the deflection at the node nearest the centre vs the Navier series at
/// that node (and the node's offset from the centre).
fn ss_plate(cells: usize) -> f64 {
    let (a, h, y) = (0.1, 1e-3, 1e7);
    let t0 = Instant::now();
    let mesh = generate::equilateral_strip(a, a, a / cells as f64).unwrap();
    let edge = |p: &Vector3<f64>| p.x < 1e-12 || p.y < 1e-12 || p.x > a - 1e-12 || p.y > a - 1e-12;
    let boundary: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| edge(&mesh.positions[i])).collect();
    let mat = Material::new(y, h);
    let d = mat.bending_rigidity();
    // Load for w_c = 1e-5 m = h / 100: membrane stiffening ~ (w/h)^2 = 1e-4, negligible.
    let q = 1e-5 / (0.0040624 * a.powi(4) / d);
    let model = Model::builder(mesh.clone(), mat)
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .surface_load([0.0, 0.0, -q])
        .fix_nodes(boundary)
        .build()
        .unwrap();
    let (qs, it) = static_solve(&model, StaticSettings::default());
    let centre = Vector3::new(a / 2.0, a / 2.0, 0.0);
    let c = (0..mesh.n_nodes())
        .min_by(|&i, &j| (mesh.positions[i] - centre).norm().total_cmp(&(mesh.positions[j] - centre).norm()))
        .unwrap();
    let p = mesh.positions[c];
    let wn = navier(p.x, p.y, a, q, d);
    let w = -qs[3 * c + 2];
    let err = w / wn - 1.0;
    println!(
        "[ss plate] {cells} cells a side: {} nodes, node nearest the centre at ({:.4}, {:.4}) m: w = {w:.6e} m, Navier {wn:.6e} m (centre 0.0040624 q a^4/D = {:.6e} m), error {:+.3} %, {it} Newton iterations, {:.2} s",
        model.n_nodes(),
        p.x,
        p.y,
        0.0040624 * q * a.powi(4) / d,
        100.0 * err,
        t0.elapsed().as_secs_f64()
    );
    err
}

#[test]
fn simply_supported_square_plate_vs_navier() {
    // The series reproduces the tabulated 0.0040624 to its 5 digits (0.00406235...).
    assert!((navier(0.05, 0.05, 0.1, 1.0, 1.0) / (0.0040624 * 1e-4) - 1.0).abs() < 2e-5);
    // DESIGN.md: within ~0.1 % at 45 cells. Measured +0.05 % (+0.43 % at 30 cells, -0.29 %
    // at 15: the error oscillates in sign with the mesh pattern at the centre); 0.25 % band
    // at 45 and 0.5 % at 30 cells; the coarse 15-cell mesh is reported only.
    let e15 = ss_plate(15);
    assert!(e15.abs() < 0.02);
    assert!(ss_plate(30).abs() < 5e-3);
    assert!(ss_plate(45).abs() < 2.5e-3);
}

#[test]
#[ignore = "finer meshes: cargo test --release --test physics -- --ignored --nocapture ss_plate_refinement"]
fn ss_plate_refinement() {
    // Measured: -0.01 % (52), -0.13 % (60), +0.02 % (90), -0.01 % (97), +0.10 % (120): the
    // error shrinks with refinement but carries a +/-0.2 % scatter from the mesh at the
    // centre (rows are rounded to a whole number, so triangles are equilateral to within
    // 0.1-0.4 % depending on the count).
    let errors: Vec<f64> = [52, 60, 90, 97, 120].into_iter().map(ss_plate).collect();
    assert!(errors.iter().all(|e| e.abs() < 3e-3), "{errors:?}");
    assert!(errors[errors.len() - 1].abs() < 1e-3, "{errors:?}");
}

// ---------------------------------------------------------------------------------------
// Shells
// ---------------------------------------------------------------------------------------

#[test]
fn cylindrical_shell_rests_and_is_stiffer_than_flat() {
    let (l, b, h, rho, y, radius) = (0.1, 0.02, 1e-3, 1000.0, 1e9, 0.02);
    let s = strip(l, b, 8);
    // Rolled about x: the cross-section is an arc of b / R = 1 rad (a tape spring).
    let curved = generate::bend_onto_cylinder(&s.mesh, radius).unwrap();
    let mat = Material::new(y, h);
    let build = |mesh: TriMesh, gravity: bool| {
        let mut bld = Model::builder(mesh, mat)
            .term(TermSpec::new("stretch"))
            .term(TermSpec::new("bend"))
            .mass(MassSpec::Density(rho))
            .fix_nodes(s.clamped.clone());
        if gravity {
            bld = bld.gravity([0.0, 0.0, -9.81]);
        }
        bld.build().unwrap()
    };
    // Unloaded: the rest angles are the mesh's own, so nothing moves.
    let rest = build(curved.clone(), false);
    let bent: f64 = rest.terms()[1].energy(rest.initial_positions());
    assert_eq!(bent, 0.0, "rest shape must be stress-free");
    let mut st = rest.initial_state();
    let mut stepper = Stepper::new(&rest, StepSettings::default()).unwrap();
    let r = stepper.run(&rest, &mut st, 100, |_, _| {}).unwrap();
    let maxd = max_abs_diff(&st.q, rest.initial_positions());
    println!(
        "[shell] unloaded cylindrical patch: max displacement {maxd:e} m after 100 steps ({} Newton iterations)",
        r.iterations
    );
    assert!(maxd < 1e-12);
    // Under gravity, clamped at x = 0: tip deflection of the shell vs the flat mesh.
    let flat = build(s.mesh.clone(), true);
    let shell = build(curved, true);
    let (qf, itf) = static_solve(&flat, StaticSettings::default());
    let (qc, itc) = static_solve(&shell, StaticSettings::default());
    let df = mean_z(&qf, &s.tip) - mean_z(flat.initial_positions(), &s.tip);
    let dc = mean_z(&qc, &s.tip) - mean_z(shell.initial_positions(), &s.tip);
    println!(
        "[shell] gravity, clamped: tip deflection flat {df:.4e} m ({itf} it), cylindrical R = {radius} m {dc:.4e} m ({itc} it): the shell is {:.1} x stiffer",
        df / dc
    );
    assert!(df < 0.0 && dc < 0.0 && df.abs() < 0.05 * l);
    // The curved section's second moment is ~ h R^3 (phi - sin phi ...) >> b h^3 / 12: more
    // than 10 x stiffer (measured ~20x here).
    assert!(df / dc > 10.0, "ratio {}", df / dc);
}

/// The DisMech shell cantilever: `../shared/meshes/equilateral_mesh_40.txt` (451 nodes,
/// 809 triangles), nodes with x <= 0.01 m fixed, Y = 2e8 Pa, h = 1 mm, rho = 1200 kg/m^3,
/// gravity -9.81 z, dt = 0.01 s, 80 steps, max |f| < 1e-10 N.
#[test]
fn dismech_shell_cantilever() {
    let Some(path) = lamina::testing::shared_mesh("equilateral_mesh_40.txt") else { return };
    let mut mesh = lamina::io::read_mesh(&path).unwrap();
    assert_eq!((mesh.n_nodes(), mesh.triangles.len()), (451, 809));
    let flipped = mesh.orient_consistently().unwrap();
    let fixed: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x <= 0.01).collect();
    let mut by_x: Vec<usize> = (0..mesh.n_nodes()).collect();
    by_x.sort_by(|&i, &j| mesh.positions[j].x.total_cmp(&mesh.positions[i].x));
    let tip = by_x[..5].to_vec();
    let model = Model::builder(mesh, Material::new(2e8, 1e-3))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .mass(MassSpec::Density(1200.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes(fixed.clone())
        .build()
        .unwrap();
    // "Residual < 1e-10 N" as the max norm of the free residual. The seed's 1-norm cannot
    // get there on this mesh: its round-off floor is ~6e-10 N (1250 free DOFs times
    // ~5e-13 N, eps x membrane stiffness 1.7e5 N/m x 0.1 m coordinates).
    let newton =
        NewtonSettings { criterion: Criterion::Relative, tol: 1e-10, rtol: 0.0, step_tol: 0.0, ..Default::default() };
    let settings = StepSettings { dt: 0.01, end_time: 0.8, newton, ..Default::default() };
    let mut stepper = Stepper::new(&model, settings).unwrap();
    let mut st = model.initial_state();
    let (mut out, mut its, mut worst) = (Vec::new(), Vec::new(), 0.0f64);
    let run = stepper
        .run(&model, &mut st, settings.steps(), |s, stats| {
            its.push(stats.newton.iterations);
            worst = worst.max(stats.newton.final_residual());
            if s.step == 7 || s.step == 80 {
                out.push((s.time, mean_z(&s.q, &tip)));
            }
        })
        .unwrap();
    let (qs, _) = static_solve(&model, StaticSettings::default());
    let zs = mean_z(&qs, &tip);
    println!(
        "[dismech] {} fixed nodes, {} triangles re-oriented; tip z(0.07 s) = {:.6e} m, tip z(0.8 s) = {:.6e} m, static {zs:.6e} m",
        fixed.len(),
        flipped.len(),
        out[0].1,
        out[1].1
    );
    println!(
        "[dismech] 80 steps: wall {:.3} s (assembly {:.3} s, factorization {:.3} s, solve {:.3} s), Newton iterations {} (max {} per step, first steps {:?}), worst final max|f| {worst:.2e} N",
        run.wall.as_secs_f64(),
        run.time_assembly.as_secs_f64(),
        run.time_factorization.as_secs_f64(),
        run.time_solve.as_secs_f64(),
        run.iterations,
        run.max_iterations,
        &its[..8]
    );
    assert_eq!(out[0].0, 0.07);
    assert!(worst < 1e-10);
    // Measured: -1.019743e-2 m at 0.07 s (first overshoot, below static), -6.825421e-3 m at
    // 0.8 s; implicit Euler has damped the motion to 0.03 % of the static deflection.
    assert!((out[0].1 - -1.019743e-2).abs() < 1e-7, "{}", out[0].1);
    assert!((out[1].1 - -6.825421e-3).abs() < 1e-7, "{}", out[1].1);
    assert!(out[0].1 < zs && ((out[1].1 - zs) / zs).abs() < 1e-3);
}

// ---------------------------------------------------------------------------------------
// Solver properties
// ---------------------------------------------------------------------------------------

#[test]
fn newton_converges_quadratically() {
    // Newton's local rate with the plain monotone line search: the watchdog's relaxed steps
    // (on by default) reach the basin sooner but through a few slower-than-quadratic updates.
    let tight = NewtonSettings { rtol: 1e-15, step_tol: 0.0, watchdog: 0, ..Default::default() };
    let mut orders = Vec::new();
    // Static solve of the seed plate from flat.
    let model = seed_model(Backend::Ad);
    let mut q = model.initial_positions().to_vec();
    let r = StaticSolver::new(&model, StaticSettings { newton: tight, ..Default::default() })
        .unwrap()
        .solve(&model, &mut q)
        .unwrap();
    let rep = &r.load_steps[0];
    let o = convergence_orders(&rep.residuals, rep.force_scale, rep.force_floor);
    println!("[quadratic] seed plate, static: residuals (N) [{}]; orders {o:.3?}", sci(&rep.residuals));
    orders.extend(o);
    // A large implicit step (dt = 0.1 s) of the seed plate: ten iterations.
    let mut st = model.initial_state();
    let rep = Stepper::new(&model, StepSettings { dt: 0.1, newton: tight, ..Default::default() })
        .unwrap()
        .step(&model, &mut st)
        .unwrap()
        .newton;
    let o = convergence_orders(&rep.residuals, rep.force_scale, rep.force_floor);
    println!("[quadratic] seed plate, step dt = 0.1 s: residuals (N) [{}]; orders {o:.3?}", sci(&rep.residuals));
    orders.extend(o);
    // A thin strip (1 900 DOFs), first step under gravity: the membrane residual jumps,
    // then Newton squares it down to the round-off floor.
    let s = strip(0.1, 0.01, 8);
    let model = strip_model(&s, Material::new(1.5e9, 1e-3), 1000.0, 9.81, Backend::Ad);
    let mut st = model.initial_state();
    let rep = Stepper::new(&model, StepSettings { dt: 0.01, newton: tight, ..Default::default() })
        .unwrap()
        .step(&model, &mut st)
        .unwrap()
        .newton;
    let o = convergence_orders(&rep.residuals, rep.force_scale, rep.force_floor);
    println!(
        "[quadratic] strip, step dt = 0.01 s: residuals (N) [{}], floor {:.1e} N; orders {o:.3?}",
        sci(&rep.residuals),
        rep.force_floor
    );
    orders.extend(o);
    assert!(orders.len() >= 3 && orders.iter().all(|&p| p > 1.8), "{orders:?}");
}

#[test]
fn ad_and_analytic_backends_give_the_same_trajectory() {
    let tight = NewtonSettings { rtol: 1e-13, step_tol: 1e-15, ..Default::default() };
    let s = strip(0.05, 0.01, 6);
    let mat = Material::new(1e7, 1e-3);
    let mut traj = Vec::new();
    for backend in [Backend::Ad, Backend::Analytic] {
        let model = strip_model(&s, mat, 1000.0, 9.81, backend);
        let mut stepper =
            Stepper::new(&model, StepSettings { dt: 0.005, newton: tight, ..Default::default() }).unwrap();
        let mut st = model.initial_state();
        let mut q = Vec::new();
        stepper.run(&model, &mut st, 30, |s, _| q.push(s.q.clone())).unwrap();
        traj.push((q, model.initial_positions().to_vec()));
    }
    let mut worst = 0.0f64;
    for (a, b) in traj[0].0.iter().zip(&traj[1].0) {
        let disp = max_abs_diff(a, &traj[0].1);
        worst = worst.max(max_abs_diff(a, b) / disp);
    }
    println!("[backends] ad vs analytic, 30 steps: max |q_ad - q_analytic| / max displacement = {worst:.2e}");
    assert!(worst < 1e-10);
}

#[test]
fn energy_never_exceeds_the_work_of_the_loads() {
    // Implicit Euler dissipates: H = E + K - W (W = work of gravity since t = 0) must never
    // increase. For a convex energy H_{n+1} <= H_n - 1/2 m |v_{n+1} - v_n|^2 exactly; the
    // hinge and compressed springs are mildly non-convex, hence a round-off allowance.
    let s = strip(0.1, 0.01, 6);
    let model = strip_model(&s, Material::new(5e7, 1e-3), 1000.0, 9.81, Backend::Ad);
    let mut stepper = Stepper::new(&model, StepSettings { dt: 2e-3, ..Default::default() }).unwrap();
    let mut st = model.initial_state();
    let energy = |q: &[f64], v: &[f64]| model.elastic_energy(q) + model.kinetic_energy(v) - model.external_work(q);
    let mut h = vec![energy(&st.q, &st.v)];
    let mut w_max = 0.0f64;
    stepper
        .run(&model, &mut st, 150, |s, _| {
            h.push(energy(&s.q, &s.v));
            w_max = w_max.max(model.external_work(&s.q).abs());
        })
        .unwrap();
    let rises = h.windows(2).map(|w| w[1] - w[0]).fold(f64::NEG_INFINITY, f64::max);
    println!(
        "[energy] 150 steps: H from {:.4e} J to {:.4e} J (work of gravity up to {w_max:.4e} J), largest rise per step {rises:.2e} J",
        h[0],
        h[h.len() - 1]
    );
    assert!(rises <= 1e-9 * w_max, "H rose by {rises} J");
    // Dissipated, but not below the static minimum of the potential.
    let (qs, _) = static_solve(&model, StaticSettings::default());
    assert!(h[h.len() - 1] < h[0] && h[h.len() - 1] >= model.potential_energy(&qs) - 1e-12 * w_max);
}

#[test]
fn no_free_dof_and_singular_systems_are_clear_errors() {
    let mesh = generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
    let mat = Material::new(1e7, 1e-3);
    let e = Model::builder(mesh.clone(), mat)
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .fix_nodes(0..9)
        .build()
        .unwrap_err();
    assert!(matches!(e, ModelError::Boundary(BoundaryError::NoFreeDof { n_dofs: 27 })));
    println!("[errors] {e}");
    // No support under a load: a rigid translation is free, static equilibrium impossible.
    let model = Model::builder(mesh.clone(), mat)
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .point_force(4, [0.0, 0.0, -1e-3])
        .build()
        .unwrap();
    let mut q = model.initial_positions().to_vec();
    let e = StaticSolver::new(&model, StaticSettings::default()).unwrap().solve(&model, &mut q).unwrap_err();
    println!("[errors] {e}");
    assert!(e.to_string().contains("singular"), "{e}");
    assert!(matches!(&e, SolveError::Static { load_step: 1, .. }));
    assert_eq!(q, model.initial_positions(), "failed solve must leave q unchanged");
    // The same in dynamics: no mass, no support, a load: the linear system is singular.
    let model = Model::builder(mesh, mat)
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .point_force(4, [0.0, 0.0, -1e-3])
        .build()
        .unwrap();
    let mut stepper = Stepper::new(&model, StepSettings::default()).unwrap();
    let mut st = model.initial_state();
    let e = stepper.step(&model, &mut st).unwrap_err();
    println!("[errors] {e}");
    assert!(e.to_string().contains("singular"), "{e}");
    match &e {
        SolveError::Step { step: 0, time, source, .. } => {
            assert_eq!(*time, 0.0);
            assert!(
                matches!(
                    source.failure,
                    NewtonFailure::Linear(_) | NewtonFailure::Indefinite { .. } | NewtonFailure::SingularStep { .. }
                ),
                "{e}"
            );
        }
        _ => panic!("{e}"),
    }
    assert_eq!(st.step, 0);
    assert_eq!(st.q, model.initial_positions(), "failed step must leave the state unchanged");
}

#[test]
fn dt_halving_rescues_a_hard_step() {
    // Four Newton iterations are not enough for a 0.5 s step of the seed plate from rest;
    // with halving enabled the step is taken as smaller sub-steps, landing on the dt grid.
    let model = seed_model(Backend::Ad);
    let newton = NewtonSettings { max_iterations: 4, ..Default::default() };
    let strict = StepSettings { dt: 0.5, newton, max_dt_halvings: 0, ..Default::default() };
    let mut st = model.initial_state();
    let e = Stepper::new(&model, strict).unwrap().step(&model, &mut st).unwrap_err();
    assert!(e.to_string().contains("time step 0 (from t = 0 s"), "{e}");
    assert!(e.to_string().contains("no convergence in 4 iterations"), "{e}");
    let halving = StepSettings { max_dt_halvings: 8, ..strict };
    let stats = Stepper::new(&model, halving).unwrap().step(&model, &mut st).unwrap();
    println!(
        "[halving] dt 0.5 s with at most 4 Newton iterations: {} halvings, {} sub-steps",
        stats.dt_halvings, stats.substeps
    );
    assert!(stats.dt_halvings > 0 && stats.substeps > 1);
    assert_eq!((st.step, st.time), (1, 0.5));
    assert!(st.q[11] < 0.0 && st.v.iter().all(|v| v.is_finite()));
}

/// The watchdog (`newton.watchdog`) takes full Newton steps that fail the line search and
/// undoes them if they do not pay off. On the seed plate's large step (dt = 0.1 s from rest)
/// the monotone line search cuts the first, overshooting update back and needs 10 updates;
/// with the watchdog the same state is reached in fewer.
#[test]
fn watchdog_reaches_the_same_state_in_fewer_updates() {
    let model = seed_model(Backend::Ad);
    let mut runs = Vec::new();
    for watchdog in [0, 2] {
        let newton = NewtonSettings { rtol: 1e-12, watchdog, ..Default::default() };
        let mut st = model.initial_state();
        let stats = Stepper::new(&model, StepSettings { dt: 0.1, newton, ..Default::default() })
            .unwrap()
            .step(&model, &mut st)
            .unwrap();
        println!(
            "[watchdog] seed plate, dt = 0.1 s, watchdog {watchdog}: {} updates, {} cuts, {} restarts",
            stats.newton.iterations, stats.newton.line_search_cuts, stats.newton.watchdog_restarts
        );
        runs.push((st.q, stats.newton.iterations, stats.newton.line_search_cuts));
    }
    let moved = runs[0].0.iter().zip(model.initial_positions()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let diff = runs[0].0.iter().zip(&runs[1].0).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(moved > 1e-3 && diff < 1e-12, "moved {moved} m, difference {diff} m");
    assert!(runs[0].2 > 0, "the monotone line search should cut here");
    assert!(runs[1].1 < runs[0].1, "watchdog {} vs monotone {} updates", runs[1].1, runs[0].1);
}

// ---------------------------------------------------------------------------------------
// Reaction forces
// ---------------------------------------------------------------------------------------

/// Sums (N) over the fixed DOFs of `r` per component.
fn fixed_sum(model: &Model, r: &[f64]) -> [f64; 3] {
    let mut s = [0.0; 3];
    for (d, (&ri, &free)) in r.iter().zip(model.free_mask()).enumerate() {
        if !free {
            s[d % 3] += ri;
        }
    }
    s
}

/// Elastic gradient (N) of the model at `q`.
fn elastic_gradient(model: &Model, q: &[f64]) -> Vec<f64> {
    let mut g = vec![0.0; model.n_dofs()];
    lamina::assembly::Assembler::gradient(model.terms(), q, &mut g).unwrap();
    g
}

/// A clamped strip (8 rows, x <= 0 fixed) in static equilibrium under its own weight: the
/// supports carry the whole weight m g = sum m_i x 9.81 N (their own nodes' weight included),
/// upward (+z: the force on the sheet), to 1e-9 relative, and no horizontal force (1e-9 of
/// the weight). Independently of the Newton tolerance, the identity `sum_fixed R = -sum_all
/// f_ext - sum_free (grad E - f_ext)` (translation invariance of the terms) holds to
/// round-off (1e-12 of the weight).
#[test]
fn reactions_of_a_clamped_strip_carry_its_weight() {
    let s = strip(0.1, 0.01, 8);
    let model = strip_model(&s, Material::new(1.5e9, 1e-3), 1000.0, 9.81, Backend::Analytic);
    let (q, _) = static_solve(&model, StaticSettings::default());
    let r = model.reactions(&q).unwrap();
    let free = model.free_mask();
    assert!(r.iter().zip(free).all(|(&ri, &f)| !f || ri == 0.0), "reactions on free DOFs");
    let weight = model.masses().iter().sum::<f64>() * 9.81;
    let total = fixed_sum(&model, &r);
    println!("[reactions] strip: total reaction {} N, weight {weight:.15e} N", sci(&total));
    assert!((total[2] - weight).abs() < 1e-9 * weight, "Rz = {} vs m g = {weight}", total[2]);
    assert!(total[0].abs() < 1e-9 * weight && total[1].abs() < 1e-9 * weight, "{total:?}");
    // The identity, with the free residual.
    let g = elastic_gradient(&model, &q);
    let f = model.external_force();
    for (c, t) in total.iter().enumerate() {
        let all_f: f64 = f.iter().skip(c).step_by(3).sum();
        let res: f64 = (c..model.n_dofs()).step_by(3).filter(|&d| free[d]).map(|d| g[d] - f[d]).sum();
        let gap = t + all_f + res;
        assert!(gap.abs() < 1e-12 * weight, "component {c}: identity off by {gap:e} N");
    }
    // Moment balance about the y axis on the deformed sheet (the terms are rotation
    // invariant): sum over the fixed nodes of (z R_x - x R_z) equals minus that of the loads
    // over all nodes, -sum (z f_x - x f_z) (= sum x m_i g, about m g L / 2), to 1e-9 of m g L. The clamp
    // carries it as a couple: its front layer (x = 0) pushes up by more than the weight,
    // its back layer (x = -cell) pulls down.
    let moment = |v: &[f64], fixed_only: bool| -> f64 {
        (0..model.n_nodes())
            .filter(|&i| !fixed_only || !free[3 * i])
            .map(|i| q[3 * i + 2] * v[3 * i] - q[3 * i] * v[3 * i + 2])
            .sum()
    };
    let (m_support, m_loads) = (moment(&r, true), moment(f, false));
    println!("[reactions] strip: support moment {m_support:.9e} N m, load moment {m_loads:.9e} N m");
    assert!((m_support + m_loads).abs() < 1e-9 * weight * 0.1, "{m_support} vs {m_loads}");
    let (mut front, mut back) = (0.0, 0.0);
    for &i in &s.clamped {
        if model.mesh().positions[i].x > -0.5 * s.cell {
            front += r[3 * i + 2];
        } else {
            back += r[3 * i + 2];
        }
    }
    println!("[reactions] strip: front layer {front:.6e} N, back layer {back:.6e} N");
    assert!(front > weight && back < 0.0, "front {front}, back {back}");
}

/// The seed's 4-node plate in static equilibrium (nodes 0, 1, 2 fixed, 2.5 g per node,
/// gravity -9.81 m/s^2 along z): the reactions sum to the weight of all four nodes, 0.01 kg x
/// 9.81 m/s^2 = 0.0981 N, upward; their elastic part (grad E at the fixed nodes) carries
/// node 3's weight 0.0025 x 9.81 N, the rest is the fixed nodes' own weight, each carried
/// by its own support: both to 1e-9 relative (solved to rtol 1e-13).
#[test]
fn reactions_of_the_seed_plate_carry_all_four_weights() {
    let model = seed_model(Backend::Ad);
    // The reactions balance the loads up to the free residual: solve tightly (the default
    // rtol 1e-8 leaves ~1e-10 N, 4e-9 of node 3's weight).
    let tight = NewtonSettings { rtol: 1e-13, ..Default::default() };
    let (q, _) = static_solve(&model, StaticSettings { newton: tight, ..Default::default() });
    let r = model.reactions(&q).unwrap();
    let total = fixed_sum(&model, &r);
    let g = elastic_gradient(&model, &q);
    let elastic = fixed_sum(&model, &g);
    let res: Vec<f64> = (9..12).map(|d| g[d] - model.external_force()[d]).collect();
    println!(
        "[reactions] seed plate: total {} N, elastic part {} N, free residual {} N",
        sci(&total),
        sci(&elastic),
        sci(&res)
    );
    let (w_all, w3) = (0.01 * 9.81, 0.0025 * 9.81);
    assert!((total[2] - w_all).abs() < 1e-9 * w_all, "Rz = {}", total[2]);
    assert!((elastic[2] - w3).abs() < 1e-9 * w3, "elastic part {}", elastic[2]);
    assert!(total[0].abs() < 1e-9 * w_all && total[1].abs() < 1e-9 * w_all, "{total:?}");
    for i in 0..3 {
        let own = r[3 * i + 2] - g[3 * i + 2];
        assert!((own - 0.0025 * 9.81).abs() < 1e-15, "node {i}: own weight {own}");
    }
}

/// Implicit Euler on the seed plate (relative criterion, rtol 1e-13): at every step, the fixed DOFs'
/// reactions balance the total weight plus the free node's inertia, `sum_fixed R_z = m g +
/// m_3 a_3z` with `a = (v_{n+1} - v_n) / dt` (the stepper's own acceleration), to 1e-9 of the
/// weight; before the node settles the reaction differs from the static one.
#[test]
fn dynamic_reactions_balance_weight_and_inertia() {
    let model = seed_model(Backend::Ad);
    let tight = NewtonSettings { rtol: 1e-13, ..Default::default() };
    let settings = StepSettings { dt: 0.01, end_time: 0.3, newton: tight, ..Default::default() };
    let mut stepper = Stepper::new(&model, settings).unwrap();
    let mut state = model.initial_state();
    let (w_all, m3) = (0.01 * 9.81, 0.0025);
    let mut worst = 0.0f64;
    let mut max_inertia = 0.0f64;
    for _ in 0..settings.steps() {
        let v0 = state.v.clone();
        stepper.step(&model, &mut state).unwrap();
        let r = model.reactions(&state.q).unwrap();
        let total = fixed_sum(&model, &r);
        let inertia = [0, 1, 2].map(|c| m3 * (state.v[9 + c] - v0[9 + c]) / settings.dt);
        let want = [inertia[0], inertia[1], w_all + inertia[2]];
        for c in 0..3 {
            worst = worst.max((total[c] - want[c]).abs());
        }
        max_inertia = max_inertia.max(inertia[2].abs());
    }
    println!(
        "[reactions] seed plate dynamic: worst |R - (m g + m_3 a)| = {worst:.3e} N, max |m_3 a_z| = {max_inertia:.3e} N"
    );
    assert!(worst < 1e-9 * w_all, "{worst}");
    assert!(max_inertia > 1e-3 * w_all, "the node accelerates: {max_inertia}");
}
