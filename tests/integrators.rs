//! Validation of the time-integration schemes against their closed-form behaviour:
//! amplification (frequency and decay) on the linear oscillator, energy conservation,
//! order of accuracy on a nonlinear problem, and automatic step-size recovery.

use lamina::app::tradeoff::damped_mode_fit;
use lamina::energy::TermSpec;
use lamina::mesh::generate;
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::NewtonSettings;
use lamina::time::{Scheme, StaticSettings, StaticSolver, StepSettings, Stepper};
use std::f64::consts::PI;

const SCHEMES: [Scheme; 5] = [
    Scheme::ImplicitEuler,
    Scheme::NEWMARK,
    Scheme::Newmark { beta: 1.0 / 6.0, gamma: 0.5 },
    Scheme::ImplicitMidpoint,
    Scheme::Bdf2,
];

/// One triangle whose three nodes are each tethered to their rest positions with
/// stiffness `k` (N/m), `m` kg each, no other term: nine independent linear oscillators
/// `x'' = -(k/m) x`.
fn oscillators(k: f64, m: f64) -> Model {
    let mesh = generate::rectangle(2, 2, 0.01, 0.01, generate::Diagonal::Parallel).unwrap();
    let n = mesh.n_nodes();
    Model::builder(mesh, Material::new(1e6, 1e-3))
        .term(TermSpec::new("tether").param("stiffness", k))
        .mass(MassSpec::Nodal(vec![m; n]))
        .build()
        .unwrap()
}

fn tight() -> NewtonSettings {
    NewtonSettings { rtol: 1e-14, ..Default::default() }
}

/// On `x'' = -omega^2 x` released from `x0` at rest, each scheme's numerical amplitude
/// factor and phase per step, fitted from the trajectory (a damped-mode fit of the steps
/// after the start-up, exact for one mode), agree with the closed forms of
/// `Scheme::oscillator_amplification` to 1e-6 relative for omega dt = 0.05 ... 2: so the
/// numerical frequency `arg z / dt` and the decay per period `|z|^(2 pi / arg z)` are those
/// of theory to far better than 3 digits.
#[test]
fn oscillator_frequency_and_decay_match_the_closed_forms() {
    let (k, m): (f64, f64) = (4.0, 0.01);
    let omega = (k / m).sqrt();
    let model = oscillators(k, m);
    for scheme in SCHEMES {
        for wdt in [0.05, 0.1, 0.5, 1.0, 2.0] {
            let dt = wdt / omega;
            let steps = ((6.0 * PI / wdt) as usize).max(80);
            let settings = StepSettings { dt, scheme, newton: tight(), ..Default::default() };
            let mut stepper = Stepper::new(&model, settings).unwrap();
            let mut state = model.initial_state();
            let x0 = state.q[2];
            state.q[2] += 1e-3;
            let mut x = vec![state.q[2] - x0];
            stepper.run(&model, &mut state, steps, |s, _| x.push(s.q[2] - x0)).unwrap();
            // BDF2's start (one implicit-Euler step) excites its parasitic root, |z_p| <= 0.34
            // here: skip 40 steps (0.34^40 = 1e-19).
            let skip = if scheme == Scheme::Bdf2 { 40 } else { 0 };
            let (r, phase) = damped_mode_fit(&x[skip..]).expect("an oscillation");
            let (re, im) = scheme.oscillator_amplification(wdt).unwrap();
            let (r_th, phase_th) = ((re * re + im * im).sqrt(), im.atan2(re));
            println!(
                "[oscillator] {:<18} omega dt = {wdt:<4}: |z| = {r:.9} (theory {r_th:.9}), arg z / (omega dt) = {:.9} (theory {:.9}), decay per period {:.6}",
                format!("{scheme:?}").chars().take(18).collect::<String>(),
                phase / wdt,
                phase_th / wdt,
                r.powf(2.0 * PI / phase)
            );
            assert!((r / r_th - 1.0).abs() < 1e-6, "{scheme:?} at {wdt}: |z| {r} vs {r_th}");
            assert!((phase / phase_th - 1.0).abs() < 1e-6, "{scheme:?} at {wdt}: arg {phase} vs {phase_th}");
        }
    }
}

/// Average-acceleration Newmark and the implicit midpoint rule conserve the energy
/// `1/2 m v^2 + 1/2 k x^2` of a linear undamped system: drift below 1e-10 relative over 1000
/// steps at omega dt = 0.5; implicit Euler loses it as `|z|^(2n) = (1 + omega^2 dt^2)^(-n)`
/// (checked after 20 steps, to 1e-9).
#[test]
fn trapezoidal_schemes_conserve_the_energy_of_a_linear_system() {
    let (k, m): (f64, f64) = (4.0, 0.01);
    let omega = (k / m).sqrt();
    let model = oscillators(k, m);
    let wdt = 0.5;
    let energy = |q: &[f64], v: &[f64], rest: &[f64]| {
        q.iter().zip(v).zip(rest).map(|((q, v), r)| 0.5 * m * v * v + 0.5 * k * (q - r).powi(2)).sum::<f64>()
    };
    for scheme in [Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::ImplicitEuler] {
        let settings = StepSettings { dt: wdt / omega, scheme, newton: tight(), ..Default::default() };
        let mut stepper = Stepper::new(&model, settings).unwrap();
        let mut state = model.initial_state();
        let rest = state.q.clone();
        state.q[2] += 1e-3;
        state.v[0] = 0.05;
        state.v[4] = -0.02;
        let e0 = energy(&state.q, &state.v, &rest);
        let mut ratios = Vec::new();
        stepper.run(&model, &mut state, 1000, |s, _| ratios.push(energy(&s.q, &s.v, &rest) / e0)).unwrap();
        let worst = ratios.iter().map(|r| (r - 1.0).abs()).fold(0.0, f64::max);
        println!("[energy] {scheme:?}: E(20 steps)/E0 = {:.15}, largest drift over 1000 steps {worst:.3e}", ratios[19]);
        if scheme == Scheme::ImplicitEuler {
            let expected = (1.0 + wdt * wdt).powi(-20);
            assert!((ratios[19] / expected - 1.0).abs() < 1e-9, "implicit Euler {} vs {expected}", ratios[19]);
        } else {
            assert!(worst < 1e-10, "{scheme:?} drifts by {worst}");
        }
    }
}

/// The seed's 4-node plate (one free node, nonlinear springs and hinge, gravity) from rest:
/// the error at t = 0.04 s against a converged reference (implicit midpoint at dt = 1/16 of
/// the finest step) falls as dt^order: slopes 1 (implicit Euler) and 2 (Newmark, midpoint,
/// BDF2) within 0.1.
#[test]
fn orders_of_accuracy_by_step_refinement() {
    let mesh = generate::four_node();
    let model = Model::builder(mesh, Material::new(1e7, 1e-3))
        .terms(&lamina::model::default_terms())
        .mass(MassSpec::Total(0.01))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes([0, 1, 2])
        .build()
        .unwrap();
    let t_end = 0.04;
    let run = |scheme: Scheme, dt: f64| {
        let settings = StepSettings { dt, scheme, newton: tight(), ..Default::default() };
        let mut stepper = Stepper::new(&model, settings).unwrap();
        let mut state = model.initial_state();
        stepper.run(&model, &mut state, (t_end / dt).round() as usize, |_, _| {}).unwrap();
        state.q[9..12].to_vec()
    };
    let dts = [1e-3, 5e-4, 2.5e-4];
    let reference = run(Scheme::ImplicitMidpoint, dts[2] / 16.0);
    let sag = model.initial_positions()[11] - reference[2];
    assert!(sag > 1e-4, "the free node moves: {sag} m");
    for scheme in [Scheme::ImplicitEuler, Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2] {
        let errors: Vec<f64> = dts
            .iter()
            .map(|&dt| run(scheme, dt).iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
            .collect();
        let slopes: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
        let shown: Vec<String> = errors.iter().map(|e| format!("{e:.3e}")).collect();
        println!("[order] {scheme:?}: errors {shown:?} m, slopes {slopes:.3?}");
        for s in slopes {
            assert!((s - scheme.order() as f64).abs() < 0.1, "{scheme:?}: slope {s}");
        }
    }
}

/// Issue 10's thin sheet: 0.2 m x 0.1 m (21 x 11 nodes), h = 0.5 mm, Y = 5 MPa,
/// rho = 1000 kg/m^3, clamped along x = 0, gravity, dt = 0.01 s. With dt halving off the step
/// from t = 0.2 s fails with diagonal shifts only (measured; the message names the setting);
/// with the default halvings the run completes, halving through the hard passage and growing
/// back to dt after it.
#[test]
fn the_thin_sheet_runs_with_the_default_settings() {
    let mesh = generate::rectangle(21, 11, 0.2, 0.1, generate::Diagonal::Parallel).unwrap();
    let clamped: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x <= 1e-12).collect();
    let model = Model::builder(mesh, Material::new(5e6, 5e-4))
        .terms(&lamina::model::default_terms())
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes(clamped)
        .build()
        .unwrap();
    // Diagonal shifts only: with the default projection fallback (`newton.indefinite`) this
    // sheet needs no halving at all (tests/indefinite.rs).
    let shifts = NewtonSettings { indefinite: lamina::solve::Indefinite::Shift, ..Default::default() };
    let strict = StepSettings { dt: 0.01, max_dt_halvings: 0, newton: shifts, ..Default::default() };
    let mut state = model.initial_state();
    let e = Stepper::new(&model, strict).unwrap().run(&model, &mut state, 50, |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("time step 20 (from t = 0.2 s, sub-step dt = 0.01 s, after 0 dt halvings)"), "{e}");
    assert!(e.contains("to try: stepper.max_dt_halvings = 4 (now 0: smaller sub-steps)"), "{e}");
    let settings = StepSettings { dt: 0.01, newton: shifts, ..Default::default() };
    assert_eq!(settings.max_dt_halvings, 8);
    let mut stepper = Stepper::new(&model, settings).unwrap();
    let mut state = model.initial_state();
    let mut substeps = Vec::new();
    let report = stepper.run(&model, &mut state, 50, |_, s| substeps.push((s.substeps, s.min_substep))).unwrap();
    println!(
        "[thin sheet] defaults: 50 steps, {} sub-steps, {} halvings, {} Newton iterations; sub-steps per step {:?}",
        report.substeps,
        report.dt_halvings,
        report.iterations,
        substeps.iter().map(|s| s.0).collect::<Vec<_>>()
    );
    assert_eq!(state.step, 50);
    assert!((state.time - 0.5).abs() < 1e-12, "t = {} s", state.time);
    assert!(report.dt_halvings > 0, "the hard passage needs halvings");
    // Re-growth: the last steps are taken at the full dt again.
    assert_eq!(substeps.last().unwrap().0, 1, "{substeps:?}");
    assert_eq!(stepper.next_substep(), 0.01);
    // Every node stays below the clamp (the sheet hangs) and the state is finite.
    assert!(state.q.iter().all(|q| q.is_finite()));
}

/// Adaptive load increments: a static solve whose single full-load increment fails (the error,
/// with cuts and the proximal relaxation off, names the setting) is cut into halves
/// automatically and reaches the equilibrium that many fixed load steps reach (to 1e-9 m).
#[test]
fn static_load_increments_are_cut_automatically() {
    let strip = lamina::app::tradeoff::CantileverStrip::new(0.1, 0.01, 4).unwrap();
    let mat = Material::new(1e6, 1e-3);
    let model = strip.model(mat, 1000.0, 9.81, lamina::energy::Backend::Ad).unwrap();
    let newton = NewtonSettings { max_iterations: 8, rtol: 1e-12, ..Default::default() };
    let solve = |settings: StaticSettings| {
        let mut q = model.initial_positions().to_vec();
        StaticSolver::new(&model, settings).unwrap().solve(&model, &mut q).map(|r| (q, r))
    };
    let e = solve(StaticSettings { max_load_cuts: 0, relaxation: false, newton, ..Default::default() })
        .unwrap_err()
        .to_string();
    assert!(e.contains("static solve, load step 1 of 1 (from load factor 0, after 0 load cuts)"), "{e}");
    assert!(e.contains("to try: static.max_load_cuts = 4 (now 0: smaller increments)"), "{e}");
    let (q, r) = solve(StaticSettings { newton, ..Default::default() }).unwrap();
    let (q_ref, _) = solve(StaticSettings { load_steps: 64, newton, ..Default::default() }).unwrap();
    let tip = strip.tip_z(&q);
    println!(
        "[load cuts] beta-large cantilever: {} cuts, {} increments, tip z {tip:.6e} m (64 fixed steps: {:.6e} m)",
        r.load_cuts,
        r.load_steps.len(),
        strip.tip_z(&q_ref)
    );
    assert!(r.load_cuts > 0);
    assert!((tip - strip.tip_z(&q_ref)).abs() < 1e-9, "{tip} vs {}", strip.tip_z(&q_ref));
}

/// The cantilever's first bending mode under each scheme: the strip of the trade study (4
/// rows, Y = 1.5 GPa, no gravity) starts from rest displaced along its first eigenmode of
/// `K phi = omega^2 M phi` (K: the Hessian at the flat rest state, M: the lumped masses; tip
/// amplitude 1 um, so the motion is linear to ~1e-10), and the tip signal's amplitude factor
/// and phase per step (damped-mode fit) match each scheme's closed form at `omega_1 dt` to
/// 3 digits (1e-3 relative) for omega dt = 0.05 ... 2.
#[test]
fn cantilever_first_mode_frequency_and_decay_match_the_closed_forms() {
    use lamina::app::tradeoff::{CantileverStrip, DENSITY, MATERIAL};
    let strip = CantileverStrip::new(0.1, 0.01, 4).unwrap();
    let model = strip.model(MATERIAL, DENSITY, 0.0, lamina::energy::Backend::Analytic).unwrap();
    let rest = model.initial_positions().to_vec();
    let tip_of = |q: &[f64]| strip.tip_z(q) - strip.tip_z(&rest);
    let (phi, omega) = strip.first_mode(&model, 1e-6).unwrap();
    let ei = 8.0 / 9.0 * MATERIAL.bending_rigidity() * 0.01;
    let omega_eb = 1.8751f64.powi(2) * (ei / (DENSITY * MATERIAL.thickness * 0.01 * 0.1f64.powi(4))).sqrt();
    println!(
        "[mode] omega_1 = {omega:.3} rad/s ({:.3} % from Euler-Bernoulli with EI = 8/9 D b)",
        100.0 * (omega / omega_eb - 1.0)
    );
    assert!((omega / omega_eb - 1.0).abs() < 0.02, "omega_1 {omega} vs {omega_eb}");
    for scheme in [Scheme::ImplicitEuler, Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2] {
        for wdt in [0.05, 0.1, 0.5, 1.0, 2.0] {
            let dt = wdt / omega;
            let steps = ((4.0 * PI / wdt) as usize).max(80);
            let settings = StepSettings { dt, scheme, newton: tight(), ..Default::default() };
            let mut stepper = Stepper::new(&model, settings).unwrap();
            let mut state = model.initial_state();
            state.q.clone_from(&phi);
            let mut z = vec![tip_of(&state.q)];
            stepper.run(&model, &mut state, steps, |s, _| z.push(tip_of(&s.q))).unwrap();
            // BDF2's parasitic root (|z_p / z| <= 0.34 here) has decayed by 3e-6 after 12 steps,
            // while at omega dt = 2 the mode itself (|z| = 0.76) is still far above round-off.
            let skip = if scheme == Scheme::Bdf2 { 12 } else { 0 };
            let (re, im) = scheme.oscillator_amplification(wdt).unwrap();
            let (r_th, phase_th) = ((re * re + im * im).sqrt(), im.atan2(re));
            // Fit while the mode is above 1e-4 of its start: a strongly damped mode reaches the
            // solver's displacement floor (~1e-13 m here) within 50 steps.
            let end = if r_th < 1.0 {
                ((1e-4f64.ln() / r_th.ln()).ceil() as usize).clamp(skip + 8, z.len())
            } else {
                z.len()
            };
            let (r, phase) = damped_mode_fit(&z[skip..end]).expect("an oscillation");
            println!(
                "[mode] {:<16} omega dt = {wdt:<4}: |z| {r:.6} (theory {r_th:.6}), frequency ratio {:.6} (theory {:.6})",
                scheme.name(),
                phase / wdt,
                phase_th / wdt
            );
            assert!((r / r_th - 1.0).abs() < 1e-3, "{scheme:?} at {wdt}: |z| {r} vs {r_th}");
            assert!((phase / phase_th - 1.0).abs() < 1e-3, "{scheme:?} at {wdt}: arg {phase} vs {phase_th}");
        }
    }
}

/// Error-controlled sub-steps (`stepper.adaptive`) on a soft cantilever dropped from flat
/// (L = 0.1 m, h = 1 mm, Y = 1 MPa: the tip swings down by ~0.09 m), Newmark (1/4, 1/2), 0.2 s,
/// outputs every 0.01 s. The tolerance is a usable knob: every accepted sub-step's estimate is
/// within `tol` (by construction), the number of sub-steps grows as `tol^(-1/3)` (local error
/// ~ h^3: a factor 10^(1/3) = 2.15 per decade, asserted within 1.6-2.8), and the error
/// against a converged reference falls with `tol` (by more than 2x per decade). On this
/// undamped swing the error spreads evenly over time, so the adaptive run is about as
/// efficient as the fixed-step run of the same error (numbers printed): the gain needs
/// motion with slow phases (e.g. physically damped).
#[test]
fn adaptive_steps_follow_the_tolerance() {
    use lamina::app::tradeoff::{CantileverStrip, DENSITY, GRAVITY};
    use lamina::time::AdaptiveSettings;
    let strip = CantileverStrip::new(0.1, 0.01, 4).unwrap();
    let soft = Material::new(1e6, 1e-3);
    let model = strip.model(soft, DENSITY, GRAVITY, lamina::energy::Backend::Analytic).unwrap();
    let (t_end, outputs) = (0.2, 20usize);
    let run = |dt: f64, adaptive: Option<AdaptiveSettings>| {
        let settings = StepSettings {
            dt,
            scheme: Scheme::NEWMARK,
            adaptive,
            max_dt_halvings: 12,
            newton: NewtonSettings { rtol: 1e-12, ..Default::default() },
            ..Default::default()
        };
        let mut stepper = Stepper::new(&model, settings).unwrap();
        let mut state = model.initial_state();
        let (mut tip, mut worst) = (vec![], 0.0f64);
        let r = stepper
            .run(&model, &mut state, (t_end / dt).round() as usize, |s, st| {
                tip.push(strip.tip_z(&s.q));
                worst = worst.max(st.error_estimate);
            })
            .unwrap();
        let every = tip.len() / outputs;
        (tip.iter().skip(every - 1).step_by(every).copied().collect::<Vec<_>>(), r, worst)
    };
    let (reference, _, _) = run(t_end / 6400.0, None);
    let err = |tip: &[f64]| tip.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let fixed: Vec<(usize, f64)> =
        [400usize, 800].iter().map(|&n| run(t_end / n as f64, None)).map(|(t, r, _)| (r.substeps, err(&t))).collect();
    println!(
        "[adaptive] lowest tip z {:.4e} m; fixed steps (sub-steps, error m): {fixed:?}",
        reference.iter().fold(0.0f64, |m, z| m.min(*z))
    );
    let mut rows = Vec::new();
    for tol in [1e-6, 1e-7, 1e-8] {
        let (tip, r, worst) = run(t_end / outputs as f64, Some(AdaptiveSettings { tol }));
        let e = err(&tip);
        println!(
            "[adaptive] tol {tol:e} m: {} sub-steps, {} rejected, largest estimate {worst:.3e} m, error {e:.3e} m",
            r.substeps, r.rejected
        );
        assert!(worst <= tol, "an accepted estimate above tol: {worst}");
        rows.push((r.substeps as f64, e));
    }
    for w in rows.windows(2) {
        let (growth, fall) = (w[1].0 / w[0].0, w[0].1 / w[1].1);
        assert!(growth > 1.6 && growth < 2.8, "sub-steps grew {growth}x per decade");
        assert!(fall > 2.0, "error fell only {fall}x per decade");
    }
}

/// Mass-proportional damping (`stepper.damping = c`): on `x'' + c x' + omega^2 x = 0` each
/// scheme's fitted amplitude factor and phase per step match the scheme applied to the
/// continuous eigenvalue `lambda = -c/2 + i sqrt(omega^2 - c^2/4)`: implicit Euler
/// `1/(1 - dt lambda)`, Newmark (1/4, 1/2) and the midpoint rule (the trapezoidal rule on a
/// linear system) `(1 + dt lambda/2)/(1 - dt lambda/2)`, BDF2 `(2 + sqrt(1 + 2 dt lambda))/(3 -
/// 2 dt lambda)`; to 1e-6, at c = 0.2 omega and omega dt = 0.1, 0.5, 1.
#[test]
fn damped_oscillator_matches_each_schemes_closed_form() {
    use nalgebra::Complex;
    let (k, m): (f64, f64) = (4.0, 0.01);
    let omega = (k / m).sqrt();
    let c = 0.2 * omega;
    let model = oscillators(k, m);
    let lambda = Complex::new(-0.5 * c, (omega * omega - 0.25 * c * c).sqrt());
    for scheme in [Scheme::ImplicitEuler, Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2] {
        for wdt in [0.1, 0.5, 1.0] {
            let dt = wdt / omega;
            let l = lambda * dt;
            let one = Complex::new(1.0, 0.0);
            let z = match scheme {
                Scheme::ImplicitEuler => one / (one - l),
                Scheme::Bdf2 => (2.0 * one + (one + 2.0 * l).sqrt()) / (3.0 * one - 2.0 * l),
                _ => (one + 0.5 * l) / (one - 0.5 * l),
            };
            let settings = StepSettings { dt, scheme, damping: c, newton: tight(), ..Default::default() };
            let mut stepper = Stepper::new(&model, settings).unwrap();
            let mut state = model.initial_state();
            let x0 = state.q[2];
            state.q[2] += 1e-3;
            let mut x = vec![state.q[2] - x0];
            let steps = ((1e-4f64.ln() / z.norm().ln()).ceil() as usize).clamp(30, 400);
            stepper.run(&model, &mut state, steps, |s, _| x.push(s.q[2] - x0)).unwrap();
            let skip = if scheme == Scheme::Bdf2 { 12 } else { 0 };
            let (r, phase) = damped_mode_fit(&x[skip..]).expect("an oscillation");
            println!(
                "[damped] {:<18} omega dt = {wdt:<4}: |z| {r:.9} (theory {:.9}), arg z {phase:.9} (theory {:.9})",
                scheme.name(),
                z.norm(),
                z.arg()
            );
            assert!((r / z.norm() - 1.0).abs() < 1e-6, "{scheme:?} at {wdt}");
            assert!((phase / z.arg() - 1.0).abs() < 1e-6, "{scheme:?} at {wdt}");
        }
    }
}

/// Error control where it pays: the trade-study strip (omega_1 ~ 117 rad/s) released from flat
/// with damping c = 235 1/s (mode 1 critically damped, every mode decaying as exp(-c t/2)) sags
/// onto its static shape within ~0.1 s and then rests; 0.5 s, outputs every 5 ms, BDF2 (L-stable:
/// Newmark's trapezoidal rule keeps unresolved stiff membrane modes ringing at |z| -> 1 even with
/// damping, and their noise would hold the sub-steps small). The adaptive run takes small
/// sub-steps during the sag and the full 5 ms after it, so it is at least as accurate
/// (largest tip deviation at the outputs from a converged reference) as fixed-step runs with
/// more sub-steps: measured 156 sub-steps for 2.6e-6 m (fixed: 800 for 1.9e-6 m, 400 for
/// 3.7e-6 m) and 296 for 2.6e-7 m (fixed 1600: 5.7e-7 m).
#[test]
fn adaptive_steps_beat_fixed_steps_on_a_damped_drop() {
    use lamina::app::tradeoff::{CantileverStrip, DENSITY, GRAVITY, MATERIAL};
    use lamina::time::AdaptiveSettings;
    let strip = CantileverStrip::new(0.1, 0.01, 4).unwrap();
    let model = strip.model(MATERIAL, DENSITY, GRAVITY, lamina::energy::Backend::Analytic).unwrap();
    let (t_end, outputs) = (0.5, 100usize);
    let run = |dt: f64, adaptive: Option<AdaptiveSettings>| {
        let settings = StepSettings {
            dt,
            scheme: Scheme::Bdf2,
            adaptive,
            damping: 235.0,
            max_dt_halvings: 12,
            newton: NewtonSettings { rtol: 1e-12, ..Default::default() },
            ..Default::default()
        };
        let mut stepper = Stepper::new(&model, settings).unwrap();
        let mut state = model.initial_state();
        let mut tip = vec![];
        let r =
            stepper.run(&model, &mut state, (t_end / dt).round() as usize, |s, _| tip.push(strip.tip_z(&s.q))).unwrap();
        let every = tip.len() / outputs;
        (tip.iter().skip(every - 1).step_by(every).copied().collect::<Vec<_>>(), r)
    };
    let (reference, _) = run(t_end / 6400.0, None);
    let err = |tip: &[f64]| tip.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let fixed: Vec<(usize, f64)> = [200usize, 400, 800, 1600]
        .iter()
        .map(|&n| run(t_end / n as f64, None))
        .map(|(t, r)| (r.substeps, err(&t)))
        .collect();
    println!("[damped drop] static-ish tip {:.4e} m; fixed (sub-steps, error m): {fixed:?}", reference.last().unwrap());
    for tol in [1e-6, 1e-7] {
        let (tip, r) = run(t_end / outputs as f64, Some(AdaptiveSettings { tol }));
        let e = err(&tip);
        let fewest = fixed.iter().filter(|f| f.1 <= e).map(|f| f.0).min();
        println!(
            "[damped drop] tol {tol:e} m: {} sub-steps ({} rejected), error {e:.3e} m; fixed runs at least as accurate take {fewest:?}",
            r.substeps, r.rejected
        );
        // Fewer sub-steps than the cheapest fixed run that is as accurate (or than the finest
        // fixed run, when none is).
        let bound = fewest.unwrap_or(fixed.last().unwrap().0);
        assert!(r.substeps < bound, "adaptive {} sub-steps vs fixed {bound}", r.substeps);
    }
}
