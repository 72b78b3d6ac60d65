//! Time-varying loads and prescribed motion against independent references: the static
//! solutions at the same load level or clamp angle (quasi-static stepping), the closed-form
//! forced response of an oscillator, and the resonance of a base-shaken cantilever at the
//! first-mode frequency of its own free vibration.

use lamina::bc::{FixSelector, MoveSpec, RotationSpec};
use lamina::energy::TermSpec;
use lamina::loads::{Loads, PointForce};
use lamina::mesh::{TriMesh, generate};
use lamina::model::{MassSpec, Material, Model};
use lamina::motion::Motion;
use lamina::profile::Profile;
use lamina::solve::NewtonSettings;
use lamina::time::{Scheme, StaticSettings, StaticSolver, StepSettings, Stepper};
use std::f64::consts::PI;

/// The strip of these tests: L = 5 cm, b = 1 cm, h = 1 mm, Y = 1e7 Pa, rho = 1000 kg/m^3
/// (11 x 3 nodes, dx = 5 mm). Its first bending mode is near omega_1 = 1.875^2
/// sqrt(EI/(mu L^4)) ~ 38 rad/s with the mesh's EI = 8/9 D b.
const L: f64 = 0.05;

fn strip() -> TriMesh {
    generate::rectangle(11, 3, L, 0.01, generate::Diagonal::Alternating).unwrap()
}

fn clamp() -> FixSelector {
    // Two node columns (x = 0 and 5 mm): a clamp, not a pin.
    FixSelector { x_max: Some(0.0051), ..Default::default() }
}

fn tip() -> FixSelector {
    FixSelector { x_min: Some(L - 1e-9), ..Default::default() }
}

fn builder(mesh: TriMesh) -> lamina::model::ModelBuilder {
    Model::builder(mesh, Material::new(1e7, 1e-3))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .mass(MassSpec::Density(1000.0))
}

fn newton() -> NewtonSettings {
    NewtonSettings { rtol: 1e-11, ..Default::default() }
}

/// The static solution at `time` (profiles and motions at that time), from the mesh.
fn static_at(model: &Model, time: f64) -> Vec<f64> {
    let s = StaticSettings { load_steps: 4, time, newton: newton(), ..Default::default() };
    let mut q = model.initial_positions().to_vec();
    StaticSolver::new(model, s).unwrap().solve(model, &mut q).unwrap();
    q
}

/// Largest |a - b| over all DOFs, and the largest displacement of `b` from `q0`.
fn gap(a: &[f64], b: &[f64], q0: &[f64]) -> (f64, f64) {
    let d = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let u = b.iter().zip(q0).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    (d, u)
}

/// Step `model` with heavy damping through `checks` (times, on the dt grid) and compare each
/// state with the static solution at that time: the load (or clamp angle) is ramped and then
/// held for 0.5 s at each level. Mass-proportional damping c = 80 1/s ~ 2 omega_1 makes the
/// first mode critically damped and every higher mode decay at >= c/2 = 40 1/s, so after a
/// 0.5 s hold what is left of the ramp's transient is below (1 + omega_1 t) exp(-omega_1 t)
/// ~ 1e-7 of it (implicit Euler damps further): the tolerance 1e-6 of the displacement
/// holds that and the Newton tolerances (rtol 1e-11) with margin.
fn follows_statics(model: &Model, checks: &[f64]) -> Vec<f64> {
    let dt = 0.005;
    let s = StepSettings { dt, damping: 80.0, newton: newton(), ..Default::default() };
    let mut stepper = Stepper::new(model, s).unwrap();
    let mut st = model.initial_state();
    let mut errors = Vec::new();
    for &t in checks {
        let steps = ((t - st.time) / dt).round() as usize;
        stepper.run(model, &mut st, steps, |_, _| {}).unwrap();
        assert!((st.time - t).abs() < 1e-9);
        let q = static_at(model, t);
        let (d, u) = gap(&st.q, &q, model.initial_positions());
        assert!(u > 1e-3, "t = {t}: the reference moves {u} m");
        errors.push(d / u);
    }
    errors
}

/// A tip force P = 1.5e-3 N (alpha = P L^2 / EI ~ 0.5, a large deflection) ramped by a
/// table profile to 1/2 and then 1, each held 0.5 s: the damped dynamic run passes through
/// the static solutions at load 1/2 (t = 1 s) and 1 (t = 2 s) to 1e-6 of the displacement
/// (see [`follows_statics`]).
#[test]
fn a_ramped_tip_force_follows_the_static_solutions() {
    let mesh = strip();
    let clamped = clamp().select(&mesh, "clamp").unwrap();
    let tips = tip().select(&mesh, "tip").unwrap();
    let profile = Profile::Table { times: vec![0.0, 0.5, 1.0, 1.5], values: vec![0.0, 0.5, 0.5, 1.0] };
    let p = 1.5e-3 / tips.len() as f64;
    let point_forces =
        tips.iter().map(|&node| PointForce { node, force: [0.0, 0.0, -p], profile: Some(profile.clone()) }).collect();
    let model = builder(mesh).fix_nodes(clamped).loads(Loads { point_forces, ..Default::default() }).build().unwrap();
    assert!(model.loads_vary());
    // The static solve at time 0 sees no load (the profile is 0 there).
    let q0 = static_at(&model, 0.0);
    assert_eq!(gap(&q0, model.initial_positions(), model.initial_positions()).0, 0.0);
    let errors = follows_statics(&model, &[1.0, 2.0]);
    println!("ramped tip force: relative gaps to statics {errors:?}");
    assert!(errors.iter().all(|&e| e < 1e-6), "{errors:?}");
}

/// A strip sagging under gravity whose clamp is rotated (about the y axis through the
/// origin, lifting the tip) by a table profile to 0.5 rad and then 1 rad, each held 0.5 s:
/// the damped dynamic run passes through the static solutions with the clamp at the same
/// angle (gravity beta = w L^3/EI ~ 1.6) to 1e-6 of the displacement.
#[test]
fn a_slowly_rotated_clamp_passes_through_the_static_solutions() {
    let mesh = strip();
    let spec = MoveSpec {
        select: clamp(),
        translation: None,
        rotation: Some(RotationSpec { axis: [0.0, -1.0, 0.0], point: [0.0; 3], angle: 1.0 }),
        profile: Profile::Table {
            times: vec![0.0, 0.5, 1.0, 1.5, 2.0, 2.5],
            values: vec![0.0, 0.0, 0.5, 0.5, 1.0, 1.0],
        },
    };
    let motion = Motion::resolve(&spec, &mesh, "boundary.move.0").unwrap();
    let clamped = motion.nodes.clone();
    let model = builder(mesh).gravity([0.0, 0.0, -9.81]).motion(motion).build().unwrap();
    assert_eq!(model.n_free(), model.n_dofs() - 3 * clamped.len());
    let errors = follows_statics(&model, &[0.5, 1.5, 2.5]);
    println!("rotated clamp: relative gaps to statics {errors:?}");
    assert!(errors.iter().all(|&e| e < 1e-6), "{errors:?}");
    // The static reference has the clamp at the angle: node 1 (x = 5 mm) at 1 rad.
    let q = static_at(&model, 2.5);
    let x1 = [q[3], q[5]];
    assert!((x1[0] - 0.005 * 1f64.cos()).abs() < 1e-15 && (x1[1] - 0.005 * 1f64.sin()).abs() < 1e-15, "{x1:?}");
    // The clamp's reaction holds the weight: sum R_z = m g (no other support).
    let r = model.reactions_at(&q, 2.5, 1.0).unwrap();
    let rz: f64 = clamped.iter().map(|&i| r[3 * i + 2]).sum();
    let weight = model.masses().iter().sum::<f64>() * 9.81;
    assert!((rz / weight - 1.0).abs() < 1e-6, "R_z = {rz} N, weight {weight} N");
}

/// One free node of mass m on a tether k (omega^2 = k/m, omega = 31.6 rad/s) under
/// `F sin(Omega t)` (a `sin` point-force profile, Omega = 0.6 omega), from rest: the
/// closed form is `x(t) = F/(m (omega^2 - Omega^2)) (sin Omega t - (Omega/omega) sin omega t)`.
/// Implicit midpoint (force at the middle of the step) and Newmark (at its end) with
/// omega dt = 0.0158 over 1 s: both are the trapezoidal rule on this linear problem, whose
/// phase error omega t (omega dt)^2/12 = 6.6e-4 rad on the free component (amplitude 0.6 of
/// the static amplitude F/(m (omega^2 - Omega^2))) is 4e-4 of it; tolerance 1e-3.
#[test]
fn a_sinusoidal_force_on_a_tethered_node_gives_the_closed_form_response() {
    let mesh = generate::rectangle(2, 2, 0.01, 0.01, generate::Diagonal::Alternating).unwrap();
    let (m, k, f): (f64, f64, f64) = (1e-3, 1.0, 1e-3);
    let omega = (k / m).sqrt();
    let big = 0.6 * omega;
    let profile = Profile::Sin { amplitude: 1.0, frequency: big / (2.0 * PI), phase: 0.0, offset: 0.0 };
    let model = Model::builder_without_material(mesh)
        .term(TermSpec::new("tether").param("stiffness", k))
        .mass(MassSpec::Total(4.0 * m))
        .loads(Loads {
            point_forces: vec![PointForce { node: 3, force: [0.0, 0.0, f], profile: Some(profile) }],
            ..Default::default()
        })
        .build()
        .unwrap();
    let amp = f / (m * (omega * omega - big * big));
    let exact = |t: f64| amp * ((big * t).sin() - big / omega * (omega * t).sin());
    for scheme in [Scheme::ImplicitMidpoint, Scheme::NEWMARK] {
        let dt = 5e-4;
        let s = StepSettings {
            dt,
            scheme,
            newton: NewtonSettings { rtol: 1e-13, ..Default::default() },
            ..Default::default()
        };
        let mut stepper = Stepper::new(&model, s).unwrap();
        let mut st = model.initial_state();
        let z0 = st.q[11];
        let mut worst = 0.0f64;
        for _ in 0..2000 {
            stepper.step(&model, &mut st).unwrap();
            worst = worst.max((st.q[11] - z0 - exact(st.time)).abs());
        }
        println!("{scheme:?}: max error {:.3e} of the amplitude {amp:.3e} m", worst / amp);
        assert!(worst < 1e-3 * amp, "{scheme:?}: {worst} m off (amplitude {amp} m)");
    }
}

/// The first-mode period of the clamped strip, from a free vibration (a small static tip
/// deflection released, implicit midpoint at T/200): the mean of the zero-crossing
/// intervals of the tip's z over three periods.
fn free_period() -> f64 {
    let mesh = strip();
    let clamped = clamp().select(&mesh, "clamp").unwrap();
    let tips = tip().select(&mesh, "tip").unwrap();
    let loaded = builder(mesh.clone())
        .fix_nodes(clamped.clone())
        .loads(Loads {
            point_forces: tips
                .iter()
                .map(|&node| PointForce { node, force: [0.0, 0.0, 1e-7], profile: None })
                .collect(),
            ..Default::default()
        })
        .build()
        .unwrap();
    let q = static_at(&loaded, 0.0);
    let free = builder(mesh).fix_nodes(clamped).build().unwrap();
    let guess = 2.0 * PI / 38.0;
    let dt = guess / 200.0;
    let s = StepSettings { dt, scheme: Scheme::ImplicitMidpoint, newton: newton(), ..Default::default() };
    let mut stepper = Stepper::new(&free, s).unwrap();
    let mut st = free.initial_state();
    st.q = q;
    let d = 3 * tips[0] + 2;
    let mut crossings = Vec::new();
    let mut prev = (0.0, st.q[d]);
    while crossings.len() < 7 {
        stepper.step(&free, &mut st).unwrap();
        let z = st.q[d];
        if (z > 0.0) != (prev.1 > 0.0) {
            crossings.push(prev.0 + (st.time - prev.0) * prev.1 / (prev.1 - z));
        }
        prev = (st.time, z);
    }
    2.0 * (crossings[6] - crossings[0]) / 6.0
}

/// The strip's clamp shaken in z by `A sin(2 pi f t)` (a translation with a `sin` profile),
/// damping c = 2 zeta omega_1 (zeta = 0.05): the steady amplitude of the tip relative to
/// the clamp peaks at the first-mode frequency of the free vibration (for base excitation
/// at `f_1 / sqrt(1 - 2 zeta^2)`, 0.25 % above). Sweep f/f_1 = 0.9 .. 1.1, the peak from a
/// parabola through the three largest amplitudes: within 1 % of the prediction (the grid
/// step is 2-5 %, the half-power width 2 zeta = 10 %).
#[test]
fn a_shaken_clamp_excites_the_first_mode_at_resonance() {
    let period = free_period();
    let f1 = 1.0 / period;
    println!("free vibration: f1 = {f1:.4} Hz");
    // Euler-Bernoulli with the mesh's EI = 8/9 D b, within the clamp's and the mesh's reach.
    let ei = 8.0 / 9.0 * 1e7 * 1e-9 / 12.0 * 0.01;
    let span = L - 0.005;
    let f_eb = 1.875f64.powi(2) / (2.0 * PI) * (ei / (1000.0 * 1e-3 * 0.01 * span.powi(4))).sqrt();
    println!("Euler-Bernoulli (span L - 5 mm, EI = 8/9 D b): {f_eb:.4} Hz");
    assert!((f1 / f_eb - 1.0).abs() < 0.15, "f1 = {f1} Hz, Euler-Bernoulli {f_eb} Hz");
    let zeta = 0.05;
    let c = 2.0 * zeta * 2.0 * PI * f1;
    let mesh = strip();
    let tips = tip().select(&mesh, "tip").unwrap();
    let (a, dz) = (5e-5, 3 * tips[0] + 2);
    let ratios = [0.9, 0.95, 0.98, 1.0, 1.02, 1.05, 1.1];
    let mut amps = Vec::new();
    for r in ratios {
        let f = r * f1;
        let spec = MoveSpec {
            select: clamp(),
            translation: Some([0.0, 0.0, a]),
            rotation: None,
            profile: Profile::Sin { amplitude: 1.0, frequency: f, phase: 0.0, offset: 0.0 },
        };
        let motion = Motion::resolve(&spec, &mesh, "boundary.move.0").unwrap();
        let base = 3 * motion.nodes[1] + 2;
        let base0 = mesh.positions[motion.nodes[1]].z;
        let model = builder(mesh.clone()).motion(motion).build().unwrap();
        let dt = period / 40.0;
        let s =
            StepSettings { dt, scheme: Scheme::ImplicitMidpoint, damping: c, newton: newton(), ..Default::default() };
        let mut stepper = Stepper::new(&model, s).unwrap();
        let mut st = model.initial_state();
        let z0 = st.q[dz];
        // Transients decay as exp(-zeta omega_1 t): 6 / (zeta omega_1) ~ 20 periods; then
        // 4 periods measured.
        let settle = (6.0 / (zeta * 2.0 * PI * f1) / dt).round() as usize;
        stepper.run(&model, &mut st, settle, |_, _| {}).unwrap();
        let mut amp = 0.0f64;
        stepper.run(&model, &mut st, 160, |s, _| amp = amp.max((s.q[dz] - z0 - (s.q[base] - base0)).abs())).unwrap();
        amps.push(amp / a);
    }
    println!("f/f1 {ratios:?}: relative tip amplitude / A {amps:?}");
    let k = (1..ratios.len() - 1).max_by(|&i, &j| amps[i].total_cmp(&amps[j])).unwrap();
    let (x0, x1, x2) = (ratios[k - 1], ratios[k], ratios[k + 1]);
    let (y0, y1, y2) = (amps[k - 1], amps[k], amps[k + 1]);
    // Vertex of the parabola through the three points.
    let num = (x1 - x0).powi(2) * (y1 - y2) - (x1 - x2).powi(2) * (y1 - y0);
    let den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0);
    let peak = x1 - 0.5 * num / den;
    let predicted = 1.0 / (1.0 - 2.0 * zeta * zeta).sqrt();
    println!("resonance peak at f/f1 = {peak:.4} (predicted {predicted:.4})");
    assert!((peak / predicted - 1.0).abs() < 0.01, "peak at f/f1 = {peak}, predicted {predicted}");
    assert!(amps[k] > 5.0, "the resonant amplification is {}", amps[k]);
}

/// A relative damper `-c (v_1 - v_0)` between node 0 and node 1, as the dissipation potential
/// `c alpha/2 |(y_1 - y_v1) - (y_0 - y_v0)|^2` of the step's unknown (read from the step data).
struct LinkDamper;

/// c (kg/s), alpha (1/s), the two nodes' y_v (m).
type LinkRest = (f64, f64, [f64; 3], [f64; 3]);

impl lamina::energy::Stencil<6> for LinkDamper {
    type Rest = LinkRest;
    const STEP_DEPENDENT: bool = true;
    const DISSIPATIVE: bool = true;
    fn name(&self) -> &'static str {
        "link_damper"
    }
    fn energy<T: lamina::Real>(&self, x: &nalgebra::SVector<T, 6>, r: &LinkRest) -> T {
        let v = |k: usize, o: &[f64; 3]| {
            lamina::node(x, k) - nalgebra::Vector3::new(T::from_f64(o[0]), T::from_f64(o[1]), T::from_f64(o[2]))
        };
        let d = v(1, &r.3) - v(0, &r.2);
        d.dot(&d) * (0.5 * r.0 * r.1)
    }
    fn rest_in_step(&self, r: &LinkRest, nodes: &[usize], step: &lamina::energy::StepData) -> LinkRest {
        (r.0, step.alpha, step.velocity_origin_of(nodes[0]), step.velocity_origin_of(nodes[1]))
    }
}

impl lamina::energy::TermKind for LinkDamper {
    const KIND: &'static str = "test_link_damper";
    const SUMMARY: &'static str = "test: -c (v_1 - v_0) between nodes 0 and 1";
    type Params = lamina::energy::NoParams;
    fn build(
        _: &lamina::energy::NoParams,
        ctx: &lamina::energy::TermContext<'_>,
    ) -> Result<Box<dyn lamina::energy::ElasticTerm>, lamina::energy::EnergyError> {
        let term = lamina::energy::EdgeTerm::new(
            LinkDamper,
            &[[0, 1]],
            vec![(2.0, 0.0, [0.0; 3], [0.0; 3])],
            ctx.mesh.n_nodes(),
        )?;
        Ok(Box::new(term.with_step(ctx.step)))
    }
}

/// The step data give a moved node its prescribed velocity (not 0): node 0 moves at U = 0.01
/// m/s along x (a ramp profile), node 1 (mass m = 1 kg) is dragged by the link damper c = 2
/// kg/s, `m v' = -c (v - U)`. With k = c dt/m, implicit Euler gives `v_{n+1} = (v_n + k U)/(1 +
/// k)` and the midpoint rule `v_{n+1} = ((1 - k/2) v_n + k U)/(1 + k/2)`: both to 1e-12 of U
/// (with a velocity of 0 in the form node 1 would not move at all).
#[test]
fn moved_nodes_have_their_prescribed_velocity_in_the_step_data() {
    let mesh = generate::rectangle(2, 2, 0.01, 0.01, generate::Diagonal::Alternating).unwrap();
    let mut registry = lamina::energy::Registry::builtin();
    registry.add::<LinkDamper>();
    let u = 0.01;
    let motion = Motion::new(
        &mesh,
        vec![0],
        lamina::motion::MotionKind::Translation(nalgebra::Vector3::new(u, 0.0, 0.0)),
        Profile::Ramp { start: 0.0, end: 1.0, from: 0.0, to: 1.0 },
    );
    let model = Model::builder_without_material(mesh)
        .registry(registry)
        .term(TermSpec::new("test_link_damper"))
        .mass(MassSpec::Nodal(vec![1.0; 4]))
        .motion(motion)
        .fix_nodes([2, 3])
        .build()
        .unwrap();
    let dt = 0.05;
    let k = 2.0 * dt;
    for scheme in [Scheme::ImplicitEuler, Scheme::ImplicitMidpoint] {
        let s = StepSettings {
            dt,
            scheme,
            newton: NewtonSettings { rtol: 1e-13, ..Default::default() },
            ..Default::default()
        };
        let mut stepper = Stepper::new(&model, s).unwrap();
        let mut st = model.initial_state();
        let mut v = 0.0;
        for _ in 0..10 {
            stepper.step(&model, &mut st).unwrap();
            v = match scheme {
                Scheme::ImplicitEuler => (v + k * u) / (1.0 + k),
                _ => ((1.0 - 0.5 * k) * v + k * u) / (1.0 + 0.5 * k),
            };
            assert!((st.v[3] - v).abs() < 1e-12 * u, "{scheme:?} at t = {}: v = {}, expected {v}", st.time, st.v[3]);
            // The moved node is where the motion puts it, at its velocity.
            assert!((st.q[0] - u * st.time).abs() < 1e-15 && st.v[0] == u, "{:?}", &st.q[..3]);
        }
        assert!(v > 0.3 * u);
    }
}
