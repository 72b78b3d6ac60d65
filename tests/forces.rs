//! The fluid and damping kinds against closed forms: `viscous_damping` decays the
//! cantilever's first mode at the rate it implies and equals `stepper.damping`; `drag`
//! brings a falling plate to its terminal velocity and pushes a held plate in a stream with
//! the normal force of its law; `buoyancy` makes a free sheet accelerate at
//! `g (1 - rho_f / rho)`. The shipped scenes of these kinds run and give their headers'
//! numbers.

use assert_cmd::Command;
use lamina::app::tradeoff::{CantileverStrip, DENSITY, MATERIAL, damped_mode_fit};
use lamina::energy::{Backend, StepData, TermSpec};
use lamina::mesh::{TriMesh, generate};
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::NewtonSettings;
use lamina::time::{Scheme, StepSettings, Stepper};
use nalgebra::{Complex, Vector3};
use std::f64::consts::PI;

fn tight() -> NewtonSettings {
    NewtonSettings { rtol: 1e-14, ..Default::default() }
}

/// The trade-study strip (L = 0.1 m, b = 0.01 m, 4 rows, Y = 1.5 GPa, h = 1 mm, rho = 1000
/// kg/m^3, clamped, no gravity) with `extra` terms.
fn strip_model(strip: &CantileverStrip, extra: &[TermSpec]) -> Model {
    let mut b = Model::builder(strip.mesh.clone(), MATERIAL)
        .term(TermSpec::new("stretch").backend(Backend::Analytic))
        .term(TermSpec::new("bend").backend(Backend::Analytic))
        .mass(MassSpec::Density(DENSITY))
        .fix_nodes(strip.clamped.clone());
    for t in extra {
        b = b.term(t.clone());
    }
    b.build().unwrap()
}

/// Run `steps` steps of `settings` from rest at `q0`; the tip z (m) after each (the start
/// first), the final positions and the largest Newton count of a step.
fn run_from(
    model: &Model,
    settings: StepSettings,
    q0: &[f64],
    steps: usize,
    strip: &CantileverStrip,
) -> (Vec<f64>, Vec<f64>, usize) {
    let mut stepper = Stepper::new(model, settings).unwrap();
    let mut state = model.initial_state();
    state.q.copy_from_slice(q0);
    let rest = model.initial_positions().to_vec();
    let mut z = vec![strip.tip_z(&state.q) - strip.tip_z(&rest)];
    let mut newton = 0;
    stepper
        .run(model, &mut state, steps, |s, st| {
            z.push(strip.tip_z(&s.q) - strip.tip_z(&rest));
            newton = newton.max(st.newton.iterations);
        })
        .unwrap();
    (z, state.q, newton)
}

/// `viscous_damping` with `c` = 8 1/s on the strip's first bending mode (omega_1 ~ 117
/// rad/s: zeta = c / (2 omega) ~ 0.034), started along the mode (tip 1 um, linear to ~1e-10):
/// the fitted amplitude factor per step `|z|` and the log decrement per period
/// `delta = -ln|z| 2 pi / arg z` match the scheme applied to the continuous eigenvalue
/// `lambda = -c/2 + i sqrt(omega^2 - c^2/4)` (the scheme's own damping accounted for):
/// midpoint and Newmark (1/4, 1/2) `(1 + dt lambda/2) / (1 - dt lambda/2)`, implicit Euler
/// `1 / (1 - dt lambda)`, at omega dt = 0.1, to 1e-6 in |z| and 1e-4 in delta. Against the
/// continuous decrement `pi c / omega_d` the midpoint rule's is low by `~(omega dt)^2 / 6 =
/// 0.17 %` (asserted within 0.3 %), and implicit Euler's is far above it (its own numerical
/// damping, `(1 + (omega dt)^2)^(-1/2)` per step, adds `~pi omega dt` per period).
#[test]
fn viscous_damping_decays_the_first_mode_at_the_rate_it_implies() {
    const C: f64 = 8.0;
    let strip = CantileverStrip::new(0.1, 0.01, 4).unwrap();
    let model = strip_model(&strip, &[TermSpec::new("viscous_damping").param("c", C)]);
    let (phi, omega) = strip.first_mode(&strip_model(&strip, &[]), 1e-6).unwrap();
    let wd = (omega * omega - 0.25 * C * C).sqrt();
    let lambda = Complex::new(-0.5 * C, wd);
    let delta_continuous = PI * C / wd;
    let wdt = 0.1;
    let dt = wdt / omega;
    let steps = (4.0 * PI / wdt) as usize; // two periods
    let one = Complex::new(1.0, 0.0);
    for scheme in [Scheme::ImplicitMidpoint, Scheme::NEWMARK, Scheme::ImplicitEuler] {
        let l = lambda * dt;
        let z_th = match scheme {
            Scheme::ImplicitEuler => one / (one - l),
            _ => (one + 0.5 * l) / (one - 0.5 * l),
        };
        let settings = StepSettings { dt, scheme, newton: tight(), ..Default::default() };
        let (z, _, newton) = run_from(&model, settings, &phi, steps, &strip);
        let (r, phase) = damped_mode_fit(&z).expect("an oscillation");
        let delta = -r.ln() * 2.0 * PI / phase;
        let delta_th = -z_th.norm().ln() * 2.0 * PI / z_th.arg();
        println!(
            "[damping] {:<16} omega_1 = {omega:.4} rad/s, c = {C} 1/s, omega dt = {wdt}: |z| {r:.9} (theory {:.9}), \
             log decrement {delta:.6} (scheme theory {delta_th:.6}, continuous {delta_continuous:.6}: {:+.3} %), \
             <= {newton} Newton iterations per step",
            scheme.name(),
            z_th.norm(),
            100.0 * (delta / delta_continuous - 1.0)
        );
        assert!((r / z_th.norm() - 1.0).abs() < 1e-6, "{scheme:?}: |z| {r} vs {}", z_th.norm());
        assert!((delta / delta_th - 1.0).abs() < 1e-4, "{scheme:?}: delta {delta} vs {delta_th}");
        if scheme != Scheme::ImplicitEuler {
            assert!((delta / delta_continuous - 1.0).abs() < 3e-3, "{scheme:?}: {delta} vs {delta_continuous}");
        } else {
            assert!(delta > 2.0 * delta_continuous, "implicit Euler's own damping: {delta} vs {delta_continuous}");
        }
    }
}

/// The kind's mass-proportional form equals `stepper.damping` (the same potential,
/// assembled as a term), and on this uniform sheet the area form with `eta = c rho h`
/// equals both (`eta A_i = c m_i`): the same trajectory to 1e-12 of the motion (round-off:
/// a few ulp of the 0.1 m coordinates), 60 midpoint steps from the first mode (tip 1 mm,
/// mildly nonlinear: the same nonlinear problem for all three) at omega dt = 0.1, c = 8 1/s.
#[test]
fn viscous_damping_equals_the_stepper_damping() {
    const C: f64 = 8.0;
    let strip = CantileverStrip::new(0.1, 0.01, 4).unwrap();
    let plain = strip_model(&strip, &[]);
    let (phi, omega) = strip.first_mode(&plain, 1e-3).unwrap();
    let eta = C * DENSITY * MATERIAL.thickness;
    let by_mass = strip_model(&strip, &[TermSpec::new("viscous_damping").param("c", C)]);
    let by_area = strip_model(&strip, &[TermSpec::new("viscous_damping").param("eta", eta)]);
    let settings = |damping| StepSettings {
        dt: 0.1 / omega,
        scheme: Scheme::ImplicitMidpoint,
        damping,
        newton: tight(),
        ..Default::default()
    };
    let (za, qa, _) = run_from(&by_mass, settings(0.0), &phi, 60, &strip);
    let (zb, qb, _) = run_from(&by_area, settings(0.0), &phi, 60, &strip);
    let (zc, qc, _) = run_from(&plain, settings(C), &phi, 60, &strip);
    let (zu, _, _) = run_from(&plain, settings(0.0), &phi, 60, &strip);
    let motion = za.iter().fold(0.0f64, |m, z| m.max(z.abs()));
    let diff = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let effect = diff(&zc, &zu);
    println!(
        "[damping] kind (c) vs stepper.damping: {:.2e} m; kind (eta) vs stepper.damping: {:.2e} m; tip motion {motion:.2e} m, \
         damping's effect {effect:.2e} m",
        diff(&qa, &qc),
        diff(&qb, &qc)
    );
    assert!(effect > 0.05 * motion, "the damping must matter: {effect} vs {motion}");
    assert!(diff(&qa, &qc) < 1e-12 * motion && diff(&za, &zc) < 1e-12 * motion, "{}", diff(&qa, &qc));
    assert!(diff(&qb, &qc) < 1e-12 * motion && diff(&zb, &zc) < 1e-12 * motion, "{}", diff(&qb, &qc));
    // A dissipation potential is not a stored energy.
    assert_eq!(by_mass.elastic_energy(&qa), plain.elastic_energy(&qa));
}

/// A free horizontal square plate (0.1 m, h = 1 mm, rho = 1000 kg/m^3: m = 0.01 kg, A =
/// 0.01 m^2) falling under gravity with `drag`, 3 s of implicit Euler (dt = 5 ms) from rest.
#[allow(clippy::type_complexity)]
fn falling_plate(drag: TermSpec, dt: f64, t_end: f64) -> (Vec<(f64, f64)>, f64, usize) {
    let mesh = generate::rectangle(3, 3, 0.1, 0.1, generate::Diagonal::Alternating).unwrap();
    let model = Model::builder(mesh, Material::new(1e6, 1e-3))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .term(drag)
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .build()
        .unwrap();
    let settings = StepSettings { dt, scheme: Scheme::ImplicitEuler, newton: tight(), ..Default::default() };
    let mut stepper = Stepper::new(&model, settings).unwrap();
    let mut state = model.initial_state();
    let (mut v, mut newton) = (vec![(0.0, 0.0)], 0);
    let mut spread = 0.0f64;
    stepper
        .run(&model, &mut state, (t_end / dt).round() as usize, |s, st| {
            v.push((s.time, s.v[2]));
            newton = newton.max(st.newton.iterations);
            // The plate falls flat: every node at the same velocity.
            for i in 0..model.n_nodes() {
                spread = spread.max((s.v[3 * i + 2] - s.v[2]).abs()).max(s.v[3 * i].abs()).max(s.v[3 * i + 1].abs());
            }
        })
        .unwrap();
    (v, spread, newton)
}

/// Terminal velocities: quadratic `v_t = sqrt(2 m g / (rho_f C_d A))` (air, rho_f = 1.2
/// kg/m^3, C_d = 1.2: 3.6912 m/s, time scale v_t / g = 0.376 s) reached after 3 s to 1e-6
/// (the scheme's fixed point is the exact balance; the 1 % of the issue is far exceeded),
/// also in an updraft of 1 m/s (falling at v_t - 1 relative to the ground: the stream
/// branch of the potential); and on the way, v(t) = v_t tanh(g t / v_t) at t = 0.376 s
/// within implicit Euler's O(dt) error (2 %); linear `v_t = m g / (c_l A)` (c_l = 5 Pa s/m:
/// 1.962 m/s, time scale m / (c_l A) = 0.2 s) to 1e-6. Newton converges in every step
/// (the quadratic law's Hessian is 0 at u_n = 0 in the first step: the mass matrix carries
/// it); iteration counts printed.
#[test]
fn a_falling_plate_reaches_the_terminal_velocity() {
    let (m, g, a): (f64, f64, f64) = (0.01, 9.81, 0.01);
    let (rho, cd): (f64, f64) = (1.2, 1.2);
    let vt = (2.0 * m * g / (rho * cd * a)).sqrt();
    let quadratic = TermSpec::new("drag").param("fluid_density", rho).param("drag_coefficient", cd);
    let dt = 0.005;
    let (v, spread, newton) = falling_plate(quadratic.clone(), dt, 3.0);
    let last = v.last().unwrap().1;
    let tau = vt / g;
    let at_tau = v.iter().min_by(|x, y| (x.0 - tau).abs().total_cmp(&(y.0 - tau).abs())).unwrap();
    let exact_at = -vt * (g * at_tau.0 / vt).tanh();
    println!(
        "[drag] quadratic: v(3 s) = {last:.7} m/s, v_t = {vt:.7} m/s ({:.2e} relative); v({:.3} s) = {:.5} vs tanh law \
         {exact_at:.5} ({:+.2} %); nodes' velocities within {spread:.1e} m/s; <= {newton} Newton iterations per step",
        (-last / vt - 1.0).abs(),
        at_tau.0,
        at_tau.1,
        100.0 * (at_tau.1 / exact_at - 1.0)
    );
    assert!((-last / vt - 1.0).abs() < 1e-6, "{last} vs {vt}");
    assert!((at_tau.1 / exact_at - 1.0).abs() < 0.02, "{} vs {exact_at}", at_tau.1);
    assert!(spread < 1e-9 * vt, "the plate does not fall flat: {spread}");
    assert!(newton <= 8, "{newton} Newton iterations");
    let (v, _, newton) = falling_plate(
        quadratic.param("flow_velocity", toml::Value::Array(vec![0.0.into(), 0.0.into(), 1.0.into()])),
        dt,
        3.0,
    );
    let last = v.last().unwrap().1;
    println!(
        "[drag] quadratic in a 1 m/s updraft: v(3 s) = {last:.7} m/s (1 - v_t = {:.7}); <= {newton} Newton iterations",
        1.0 - vt
    );
    assert!((last - (1.0 - vt)).abs() < 1e-6 * vt, "{last} vs {}", 1.0 - vt);
    assert!(newton <= 8, "{newton} Newton iterations");
    let cl = 5.0;
    let vt = m * g / (cl * a);
    let (v, _, newton) =
        falling_plate(TermSpec::new("drag").param("law", "linear").param("linear_coefficient", cl), dt, 3.0);
    let last = v.last().unwrap().1;
    println!("[drag] linear: v(3 s) = {last:.7} m/s, v_t = {vt:.7} m/s; <= {newton} Newton iterations per step");
    assert!((-last / vt - 1.0).abs() < 1e-6, "{last} vs {vt}");
    assert!(newton <= 4, "{newton} Newton iterations");
}

/// `mesh` rotated by `theta` (rad) about the y axis (x -> x cos + z sin, z -> -x sin + z cos).
fn tilted(mut mesh: TriMesh, theta: f64) -> TriMesh {
    for p in &mut mesh.positions {
        *p = Vector3::new(p.x * theta.cos() + p.z * theta.sin(), p.y, -p.x * theta.sin() + p.z * theta.cos());
    }
    mesh
}

/// The gradient (N) of the model's only term at `q` in the solve data set: what the supports
/// of a held plate push back with (the reaction), minus the drag force on the plate.
fn drag_gradient(model: &Model, q: &[f64]) -> Vec<f64> {
    let mut g = vec![0.0; q.len()];
    model.terms()[0].add_gradient(q, &mut g).unwrap();
    g
}

/// A plate 0.1 m x 0.05 m (A = 5e-3 m^2) held at 30 degrees to a stream
/// of U = 5 m/s along x: the normal component of the stream is `U sin 30 = 2.5 m/s` and the
/// supports hold the plate against `F = 1/2 rho_f C_d A (U sin 30)^2 = 0.0225 N` (air, C_d =
/// 1.2) along the normal, i.e. `F_x = F sin 30` (drag) and `F_z = F cos 30` (lift); the
/// linear law (c_l = 0.5 Pa s/m) `F = c_l A U sin 30 = 6.25e-3 N`. Static evaluation (no
/// velocity: the term's gradient, which is what supports holding every node would push
/// back with), to 1e-12. A plate moving with the stream feels nothing (velocity form with
/// alpha = 200 1/s), and one moving at 1 m/s along its normal in still fluid feels
/// `1/2 rho_f C_d A` (to 1e-12).
#[test]
fn a_held_plate_in_a_stream_feels_the_normal_force_of_the_law() {
    let theta = 30f64.to_radians();
    let mesh = tilted(generate::rectangle(4, 3, 0.1, 0.05, generate::Diagonal::Alternating).unwrap(), theta);
    let n = mesh.n_nodes();
    let normal = Vector3::new(theta.sin(), 0.0, theta.cos());
    let (u, rho, cd, cl, area) = (5.0, 1.2, 1.2, 0.5, 5e-3);
    let stream = || toml::Value::Array(vec![u.into(), 0.0.into(), 0.0.into()]);
    for (spec, expected) in [
        (
            TermSpec::new("drag")
                .param("fluid_density", rho)
                .param("drag_coefficient", cd)
                .param("flow_velocity", stream()),
            0.5 * rho * cd * area * (u * theta.sin()).powi(2),
        ),
        (
            TermSpec::new("drag")
                .param("law", "linear")
                .param("linear_coefficient", cl)
                .param("flow_velocity", stream()),
            cl * area * u * theta.sin(),
        ),
    ] {
        let model = Model::builder(mesh.clone(), Material::new(1e6, 1e-3))
            .term(spec.clone())
            .mass(MassSpec::Density(1000.0))
            .build()
            .unwrap();
        let q = model.initial_positions().to_vec();
        model.step_data().update(|s| *s = StepData::at_rest(&q));
        let r = drag_gradient(&model, &q);
        let total = (0..n).fold(Vector3::zeros(), |acc, i| acc + Vector3::new(r[3 * i], r[3 * i + 1], r[3 * i + 2]));
        let force = -total;
        println!(
            "[drag] {}: held at 30 deg in 5 m/s: force on the plate ({:.6e}, {:.1e}, {:.6e}) N, |F| = {:.6e} N (law {expected:.6e} N)",
            spec.params.get("law").and_then(|v| v.as_str()).unwrap_or("quadratic"),
            force.x,
            force.y,
            force.z,
            force.norm()
        );
        assert!((force - expected * normal).norm() < 1e-12 * expected, "{force:?} vs {expected} n");
        // Each face's share goes equally to its nodes: a corner node of one face gets 1/3
        // of it; the per-node forces sum to the total (checked above) and are all along n.
        for i in 0..n {
            let f = -Vector3::new(r[3 * i], r[3 * i + 1], r[3 * i + 2]);
            assert!(f.cross(&normal).norm() < 1e-12 * expected, "node {i}: {f:?}");
        }
    }
    // Moving with the stream: no force; moving at 1 m/s along n in still air: 1/2 rho C_d A.
    let with_stream = TermSpec::new("drag")
        .param("fluid_density", rho)
        .param("drag_coefficient", cd)
        .param("flow_velocity", stream());
    let still = TermSpec::new("drag").param("fluid_density", rho).param("drag_coefficient", cd);
    for (spec, velocity, expected) in
        [(with_stream, Vector3::new(u, 0.0, 0.0), 0.0), (still, normal, 0.5 * rho * cd * area)]
    {
        let model = Model::builder(mesh.clone(), Material::new(1e6, 1e-3))
            .term(spec)
            .mass(MassSpec::Density(1000.0))
            .build()
            .unwrap();
        let q = model.initial_positions().to_vec();
        let alpha = 200.0;
        model.step_data().update(|s| {
            *s = StepData::at_rest(&q);
            s.alpha = alpha;
            for (d, y) in s.velocity_origin.iter_mut().enumerate() {
                *y -= velocity[d % 3] / alpha;
            }
        });
        let r = drag_gradient(&model, &q);
        let force = -(0..n).fold(Vector3::zeros(), |acc, i| acc + Vector3::new(r[3 * i], r[3 * i + 1], r[3 * i + 2]));
        assert!((force + expected * normal).norm() < 1e-12 * (0.5 * rho * cd * area), "{force:?} vs -{expected} n");
    }
}

/// A free sheet (2 cm square, h = 1 mm, rho = 500 kg/m^3) in water (1000 kg/m^3) under g =
/// -9.81 m/s^2 z: one implicit Euler step of dt = 0.01 s from rest gives every node
/// `v = dt g (1 - rho_f / rho) = +0.0981 m/s` (up) to 1e-12 relative, the sheet rigid; at
/// rho_f = rho it stays at rest (|v| < 1e-15 m/s, positions unchanged to 1e-18 m).
#[test]
fn a_free_sheet_in_a_fluid_accelerates_at_g_times_one_minus_the_density_ratio() {
    let mesh = generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
    let (rho, dt, g) = (500.0, 0.01, -9.81);
    for rho_f in [1000.0, 500.0, 250.0] {
        let model = Model::builder(mesh.clone(), Material::new(1e6, 1e-3))
            .term(TermSpec::new("stretch"))
            .term(TermSpec::new("bend"))
            .term(TermSpec::new("buoyancy").param("fluid_density", rho_f))
            .mass(MassSpec::Density(rho))
            .gravity([0.0, 0.0, g])
            .build()
            .unwrap();
        let settings = StepSettings { dt, scheme: Scheme::ImplicitEuler, newton: tight(), ..Default::default() };
        let mut stepper = Stepper::new(&model, settings).unwrap();
        let mut state = model.initial_state();
        stepper.step(&model, &mut state).unwrap();
        let expected = dt * g * (1.0 - rho_f / rho);
        let q0 = model.initial_positions();
        for i in 0..model.n_nodes() {
            let (vx, vy, vz) = (state.v[3 * i], state.v[3 * i + 1], state.v[3 * i + 2]);
            assert!(vx.abs() < 1e-15 && vy.abs() < 1e-15, "node {i}: ({vx}, {vy})");
            if expected == 0.0 {
                assert!(vz.abs() < 1e-15, "rho_f = rho: node {i} moves at {vz} m/s");
                assert!((0..3).all(|c| (state.q[3 * i + c] - q0[3 * i + c]).abs() < 1e-18));
            } else {
                assert!((vz / expected - 1.0).abs() < 1e-12, "rho_f {rho_f}: node {i}: {vz} vs {expected} m/s");
            }
        }
        println!(
            "[buoyancy] rho_f / rho = {}: v_z = {:.15e} m/s (dt g (1 - rho_f/rho) = {expected:.15e})",
            rho_f / rho,
            state.v[2]
        );
    }
}

/// Exit code, stdout, stderr of `lamina args...` in the repository.
fn lamina(args: &[&str]) -> (i32, String, String) {
    let out =
        Command::new(env!("CARGO_BIN_EXE_lamina")).current_dir(env!("CARGO_MANIFEST_DIR")).args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "panic in lamina {args:?}:\n{stderr}");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into_owned(), stderr)
}

/// Run `scene` (with `--set` overrides `set`) into a temporary folder; the folder and the
/// summary.
fn run_scene_with(scene: &str, set: &[&str]) -> (tempfile::TempDir, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let mut args = vec!["run", scene, "--out", out, "--quiet"];
    for s in set {
        args.extend(["--set", s]);
    }
    let (code, _, stderr) = lamina(&args);
    assert_eq!(code, 0, "{scene}:\n{stderr}");
    let s = std::fs::read_to_string(dir.path().join("summary.json")).unwrap();
    (dir, serde_json::from_str(&s).unwrap())
}

fn run_scene(scene: &str) -> (tempfile::TempDir, serde_json::Value) {
    run_scene_with(scene, &[])
}

/// The tracked node's (t, z) rows of a run's trajectory.csv.
fn tracked_z(dir: &std::path::Path) -> Vec<(f64, f64)> {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|c| c.parse::<f64>().unwrap()).collect::<Vec<_>>())
        .map(|r| (r[1], r[5]))
        .collect()
}

/// The tracked node's final z (m) from a summary.
fn final_z(summary: &serde_json::Value) -> f64 {
    summary["final"]["tracked"][0]["z"].as_f64().unwrap()
}

/// scenes/damped_cantilever.toml: the upward swings about the static sag (taken from the
/// dry static run of scenes/buoyant_cantilever.toml) decay at the rate `c/2 = 4 1/s` the
/// damping implies, within 5 % (measured 3.92 1/s: Newmark's 1.3 % at omega dt = 0.23 and
/// the higher modes of the release from flat); energy.csv has no column for the
/// dissipation potential and its total falls.
#[test]
fn damped_cantilever_scene_decays_at_half_the_damping_coefficient() {
    let (_d, dry) = run_scene_with("scenes/buoyant_cantilever.toml", &["terms.2.fluid_density=0"]);
    let sag = final_z(&dry);
    let (dir, _) = run_scene("scenes/damped_cantilever.toml");
    let z = tracked_z(dir.path());
    // Upward peaks of z - sag, refined by a parabola through the three samples.
    let mut peaks = Vec::new();
    for w in z.windows(3) {
        let (a, b, c) = (w[0].1 - sag, w[1].1 - sag, w[2].1 - sag);
        if b > a && b >= c {
            let p = 0.5 * (a - c) / (a - 2.0 * b + c);
            peaks.push((w[1].0 + p * (w[2].0 - w[1].0), (b - 0.25 * (a - c) * p).ln()));
        }
    }
    assert!(peaks.len() >= 6, "{peaks:?}");
    let n = peaks.len() as f64;
    let (mt, ml) = (peaks.iter().map(|p| p.0).sum::<f64>() / n, peaks.iter().map(|p| p.1).sum::<f64>() / n);
    let rate = -peaks.iter().map(|p| (p.0 - mt) * (p.1 - ml)).sum::<f64>()
        / peaks.iter().map(|p| (p.0 - mt).powi(2)).sum::<f64>();
    println!("[scene] damped_cantilever: {} peaks, decay rate {rate:.4} 1/s (c/2 = 4)", peaks.len());
    assert!((rate / 4.0 - 1.0).abs() < 0.05, "decay rate {rate} 1/s");
    let energy = std::fs::read_to_string(dir.path().join("energy.csv")).unwrap();
    let header = energy.lines().next().unwrap();
    assert!(header.starts_with("step,t,stretch,bend,kinetic,") && !header.contains("viscous_damping"), "{header}");
    let total: f64 = energy.lines().last().unwrap().split(',').nth(7).unwrap().parse().unwrap();
    assert!(total < -1e-6, "total energy {total} J: the medium takes energy");
}

/// scenes/falling_plate_drag.toml: the last step's velocity is `v_t = sqrt(2 m g / (rho_f
/// C_d A)) = 3.6912 m/s` within 1e-4 (2 s = 5.3 time scales: tanh(5.3) = 1 - 5e-5).
#[test]
fn falling_plate_scene_reaches_the_terminal_velocity() {
    let (dir, _) = run_scene("scenes/falling_plate_drag.toml");
    let z = tracked_z(dir.path());
    let ((t0, z0), (t1, z1)) = (z[z.len() - 2], z[z.len() - 1]);
    let v = (z1 - z0) / (t1 - t0);
    let vt = (2.0f64 * 0.01 * 9.81 / (1.2 * 1.2 * 0.01)).sqrt();
    println!("[scene] falling_plate_drag: v = {v:.6} m/s, v_t = {vt:.6} m/s");
    assert!((-v / vt - 1.0).abs() < 1e-4, "{v} vs {vt}");
}

/// scenes/buoyant_cantilever.toml: in a fluid of twice its density the tip rises by exactly
/// the dry sag (the strip's energy is even in z and the net load is the weight reversed), to
/// 1e-9 relative.
#[test]
fn buoyant_cantilever_scene_mirrors_the_dry_sag() {
    let (_d, wet) = run_scene("scenes/buoyant_cantilever.toml");
    let (_e, dry) = run_scene_with("scenes/buoyant_cantilever.toml", &["terms.2.fluid_density=0"]);
    let (w, d) = (final_z(&wet), final_z(&dry));
    println!("[scene] buoyant_cantilever: tip z {w:.9e} m wet, {d:.9e} m dry");
    assert!(d < -9e-4 && (w + d).abs() < 1e-9 * d.abs(), "{w} vs {d}");
}

/// Issue 21, item 3: buoyancy follows `loads.gravity_profile`. The free sheet of
/// [`a_free_sheet_in_a_fluid_accelerates_at_g_times_one_minus_the_density_ratio`], neutrally
/// buoyant (rho_f = rho = 500 kg/m^3), while gravity ramps in over 0.2 s (`ramp`, end 0.2):
/// weight and buoyancy cancel at every time, so after 0.1 s (10 implicit Euler steps) it is
/// at rest, |v| < 1e-12 m/s (measured 0; the old term, at full gravity from t = 0, lifted it
/// at dt g sum_k (1 - k/20) = 0.711 m/s after these 10 steps, 0.736 m/s in continuous time).
/// The same sheet clamped along x = 0, solved statically at `static.time = 0.1` (gravity at
/// half, 4 load steps): every reaction component is 0 to 1e-12 N (measured 0; the old term,
/// unscaled: sum R_z = -(1 - 0.5) m g = -9.81e-4 N, the clamp holding the buoyancy excess
/// down).
#[test]
fn a_neutrally_buoyant_sheet_stays_at_rest_while_gravity_ramps_in() {
    use lamina::loads::Loads;
    use lamina::profile::Profile;
    use lamina::time::{StaticSettings, StaticSolver};
    let mesh = generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
    let loads = Loads {
        gravity: Some([0.0, 0.0, -9.81]),
        gravity_profile: Some(Profile::Ramp { start: 0.0, end: 0.2, from: 0.0, to: 1.0 }),
        ..Default::default()
    };
    let build = |clamp: Vec<usize>| {
        Model::builder(mesh.clone(), Material::new(1e6, 1e-3))
            .term(TermSpec::new("stretch"))
            .term(TermSpec::new("bend"))
            .term(TermSpec::new("buoyancy").param("fluid_density", 500.0))
            .mass(MassSpec::Density(500.0))
            .loads(loads.clone())
            .fix_nodes(clamp)
            .build()
            .unwrap()
    };
    let model = build(Vec::new());
    let settings = StepSettings { dt: 0.01, scheme: Scheme::ImplicitEuler, newton: tight(), ..Default::default() };
    let mut stepper = Stepper::new(&model, settings).unwrap();
    let mut state = model.initial_state();
    stepper.run(&model, &mut state, 10, |_, _| {}).unwrap();
    let vmax = state.v.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    println!("[buoyancy, ramped gravity] |v| = {vmax:e} m/s after {} s", state.time);
    assert!((state.time - 0.1).abs() < 1e-12 && vmax < 1e-12, "{vmax} m/s");
    let clamp: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x == 0.0).collect();
    let model = build(clamp.clone());
    let statics = StaticSettings { load_steps: 4, time: 0.1, newton: tight(), ..Default::default() };
    let mut q = model.initial_positions().to_vec();
    StaticSolver::new(&model, statics).unwrap().solve(&model, &mut q).unwrap();
    let r = model.reactions_at(&q, 0.1, 1.0).unwrap();
    let rz: f64 = clamp.iter().map(|&i| r[3 * i + 2]).sum();
    let rmax = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    println!("[buoyancy, ramped gravity] static clamp reaction {rz:e} N (max component {rmax:e} N)");
    assert!(rmax < 1e-12, "{rz} N");
}
