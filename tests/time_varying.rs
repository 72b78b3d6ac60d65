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

/// The strip's clamp (two node columns) translated by `d` (m) with `profile`.
fn moved_strip(d: [f64; 3], profile: Profile, extra: &[TermSpec]) -> (Model, Vec<usize>) {
    let mesh = strip();
    let spec = MoveSpec { select: clamp(), translation: Some(d), rotation: None, profile };
    let motion = Motion::resolve(&spec, &mesh, "boundary.move.0").unwrap();
    let nodes = motion.nodes.clone();
    let mut b = builder(mesh).motion(motion);
    for t in extra {
        b = b.term(t.clone());
    }
    (b.build().unwrap(), nodes)
}

/// Issue 21, item 2: a run starts on the motion. With `s(t) = 0.3 + sin(4 pi t + 0.5)`
/// (s(0) = 0.7794, s'(0) = 4 pi cos 0.5 = 11.028 1/s) the clamp's nodes start at `X + s(0) d`
/// and move at `s'(0) d` (to 1e-18 m and 1e-15 m/s: the closed forms), every other node at
/// `X`, at rest; the kinetic energy of the start is `1/2 s'(0)^2 |d|^2 sum over the moved
/// nodes of m_i` (1e-14 relative; the old start had them at `X`, at rest: 0 J). A rotation
/// by `s(0) a` about z through the origin puts the node at (5 mm, 0, 0) at `5 mm (cos,
/// sin)(s(0) a)` with velocity `s'(0) a 5 mm (-sin, cos)`.
#[test]
fn moved_nodes_start_on_their_motion_with_its_velocity() {
    let d = [1e-3, -2e-3, 5e-3];
    let (phase, offset, f) = (0.5, 0.3, 2.0);
    let profile = Profile::Sin { amplitude: 1.0, frequency: f, phase, offset };
    let (s0, ds0) = (offset + phase.sin(), 2.0 * PI * f * phase.cos());
    let (model, moved) = moved_strip(d, profile.clone(), &[]);
    let st = model.initial_state();
    let x0 = model.initial_positions();
    let mut ke = 0.0;
    for i in 0..model.n_nodes() {
        let is_moved = moved.contains(&i);
        for c in 0..3 {
            let (q, v) = (st.q[3 * i + c], st.v[3 * i + c]);
            if is_moved {
                assert!((q - (x0[3 * i + c] + s0 * d[c])).abs() < 1e-18, "node {i}: {q}");
                assert!((v - ds0 * d[c]).abs() < 1e-15, "node {i}: {v}");
            } else {
                assert!(q == x0[3 * i + c] && v == 0.0, "node {i} ({q}, {v})");
            }
        }
        if is_moved {
            ke += 0.5 * model.masses()[i] * ds0 * ds0 * d.iter().map(|x| x * x).sum::<f64>();
        }
    }
    assert!(
        ke > 0.0 && (model.kinetic_energy(&st.v) / ke - 1.0).abs() < 1e-14,
        "{} vs {ke}",
        model.kinetic_energy(&st.v)
    );
    // A rotation about z through the origin by s(0) a, a = 0.4 rad.
    let mesh = strip();
    let a = 0.4;
    let spec = MoveSpec {
        select: clamp(),
        translation: None,
        rotation: Some(RotationSpec { axis: [0.0, 0.0, 1.0], point: [0.0; 3], angle: a }),
        profile,
    };
    let motion = Motion::resolve(&spec, &mesh, "boundary.move.0").unwrap();
    let model = builder(mesh).motion(motion).build().unwrap();
    let st = model.initial_state();
    let (sin, cos) = (s0 * a).sin_cos();
    let (q, v) = (&st.q[3..6], &st.v[3..6]); // node 1 at (5 mm, 0, 0)
    assert!((q[0] - 0.005 * cos).abs() < 1e-17 && (q[1] - 0.005 * sin).abs() < 1e-17 && q[2] == 0.0, "{q:?}");
    let w = ds0 * a * 0.005;
    assert!((v[0] + w * sin).abs() < 1e-15 && (v[1] - w * cos).abs() < 1e-15 && v[2] == 0.0, "{v:?}");
}

/// Issue 21, item 2: no jump in the first step. The clamp held at `s = 1` (a constant
/// profile) 0.1 mm off along x: the run starts with the clamp pulled by d, whose stretch
/// energy E_0 is that of the positions `X + d` on the clamp, computed here from those
/// positions (1.7277e-4 J). The state is then continuous at t = 0: the stretch energy after
/// the first step, E_1, tends to the start's as dt -> 0, at second order (the free nodes
/// move by `a dt^2`, the axial modes of the 5 mm cells being at omega ~ 2 sqrt(Y/rho)/dx =
/// 4e4 rad/s). Measured |E_1 - E(step 0)| / E_0 at dt = 2.5 us and 0.625 us: 9.8e-3 and
/// 6.2e-4 (implicit Euler; each scheme below 1.5e-2, and 8 times smaller at dt/4). The old
/// start, the clamp at X, had E(step 0) = 0 and the clamp jumping d within the first step:
/// |E_1 - E(step 0)| / E_0 = 0.990 and 0.9994 (implicit Euler, not tending to 0; its step
/// itself is the same, as it does not read the moved DOFs' start values: the clamp's strain
/// released at once, whose step-1 stretch energy at dt = 1 ms and 0.25 ms, 6e-4 and 4.3e-2
/// of E_0, is the "57x at dt/4", is physical release plus implicit Euler's damping
/// of the 4e4 rad/s modes, not a start defect).
#[test]
fn a_motion_with_nonzero_start_value_does_not_jump_in_the_first_step() {
    let d = [1e-4, 0.0, 0.0];
    let (model, moved) = moved_strip(d, Profile::Constant { value: 1.0 }, &[]);
    let mut start = model.initial_positions().to_vec();
    for &i in &moved {
        start[3 * i] += d[0];
    }
    let stretch = |q: &[f64]| model.terms()[0].energy(q);
    let e0 = stretch(&start);
    assert!(e0 > 1e-4, "{e0}");
    assert_eq!(model.initial_state().q, start);
    let schemes =
        [Scheme::ImplicitEuler, Scheme::Newmark { beta: 0.25, gamma: 0.5 }, Scheme::Bdf2, Scheme::ImplicitMidpoint];
    for scheme in schemes {
        let mut jumps = Vec::new();
        for dt in [2.5e-6, 6.25e-7] {
            let s = StepSettings { dt, scheme, newton: newton(), ..Default::default() };
            let mut stepper = Stepper::new(&model, s).unwrap();
            let mut st = model.initial_state();
            let row0 = stretch(&st.q);
            stepper.step(&model, &mut st).unwrap();
            jumps.push((stretch(&st.q) - row0).abs() / e0);
        }
        println!(
            "[motion start] {scheme:?}: E_0 = {e0:e} J, |E_1 - E(step 0)| / E_0 = {jumps:?} at dt = 2.5, 0.625 us"
        );
        assert!(jumps[0] < 1.5e-2 && jumps[1] < jumps[0] / 8.0, "{scheme:?}: {jumps:?}");
    }
}

/// Issue 21, item 2: Galilean invariance with a moving clamp. The strip with quadratic drag
/// (water, C_d = 1.2; no gravity): (a) its clamp moves at U = 0.1 m/s along z (a ramp profile,
/// s = t) through still water, the strip starting at U with it; (b) the clamp is fixed in a
/// stream of -U. (a) minus U t is (b): every scheme is exact on uniform motion and the
/// terms are translation invariant, so the two runs agree to round-off and the Newton
/// tolerance: asserted 1e-12 m and 1e-11 m/s after 20 steps of 1 ms for each of the four
/// dynamic schemes (measured 3e-15 to 6e-15 m; 1.4e-13 to 2.4e-13 m/s, implicit midpoint
/// 1.4e-12 m/s: its `v_{n+1} = 2 (y - q_n)/dt - v_n` carries the round-off on undamped).
/// Newmark's starting acceleration is where the old start (the clamp's nodes at rest)
/// differed: 3.5e-7 m and 2.2e-4 m/s here.
#[test]
fn a_moving_clamp_in_still_water_is_a_fixed_clamp_in_a_stream() {
    let u = 0.1;
    let drag = |flow: f64| {
        TermSpec::new("drag")
            .param("fluid_density", 1000.0)
            .param("drag_coefficient", 1.2)
            .param("flow_velocity", toml::Value::Array(vec![0.0.into(), 0.0.into(), flow.into()]))
    };
    let ramp = Profile::Ramp { start: 0.0, end: 1.0, from: 0.0, to: 1.0 };
    let (moving, moved) = moved_strip([0.0, 0.0, u], ramp, &[drag(0.0)]);
    let fixed = builder(strip()).term(drag(-u)).fix_nodes(moved.clone()).build().unwrap();
    let schemes =
        [Scheme::ImplicitEuler, Scheme::Newmark { beta: 0.25, gamma: 0.5 }, Scheme::Bdf2, Scheme::ImplicitMidpoint];
    for scheme in schemes {
        let s = StepSettings {
            dt: 1e-3,
            scheme,
            newton: NewtonSettings { rtol: 1e-14, ..Default::default() },
            ..Default::default()
        };
        let mut a = moving.initial_state();
        // The moved nodes move with the motion from the start; the free ones are set to U.
        assert!(moved.iter().all(|&i| a.v[3 * i..3 * i + 3] == [0.0, 0.0, u]));
        let free = moving.free_mask();
        for (d, v) in a.v.iter_mut().enumerate() {
            if d % 3 == 2 && free[d] {
                *v = u;
            }
        }
        let mut b = fixed.initial_state();
        let (mut sa, mut sb) = (Stepper::new(&moving, s).unwrap(), Stepper::new(&fixed, s).unwrap());
        sa.run(&moving, &mut a, 20, |_, _| {}).unwrap();
        sb.run(&fixed, &mut b, 20, |_, _| {}).unwrap();
        let (mut dq, mut dv, mut defl) = (0.0f64, 0.0f64, 0.0f64);
        for d in 0..a.q.len() {
            let shift = if d % 3 == 2 { u } else { 0.0 };
            dq = dq.max((a.q[d] - shift * a.time - b.q[d]).abs());
            dv = dv.max((a.v[d] - shift - b.v[d]).abs());
            defl = defl.max((b.q[d] - fixed.initial_positions()[d]).abs());
        }
        println!("[galilean] {scheme:?}: |dq| = {dq:e} m, |dv| = {dv:e} m/s (the stream bends the strip {defl:e} m)");
        assert!(defl > 1e-6, "{defl}");
        assert!(dq < 1e-12 && dv < 1e-11, "{scheme:?}: {dq:e} m, {dv:e} m/s");
    }
}

/// Issue 21, item 2, through the command line: `energy.csv`'s step-0 kinetic energy of
/// `scenes/shaken_cantilever.toml` (clamp `d = 5e-5 m` along z, `s = sin(2 pi 6.836 t)`) is
/// that of the clamp moving at `s'(0) d = 2 pi 6.836 x 5e-5 m/s`: `1/2 m_c (s'(0) d)^2` with
/// `m_c = 1.5 rho h dx b = 7.5e-5 kg`, the lumped mass of the two clamped node columns (the
/// edge column gets half a cell column's mass, the next a whole one), to 1e-12 relative, for
/// each dynamic scheme (the old start had 0 J).
#[test]
fn the_kinetic_energy_of_step_0_includes_the_moved_nodes() {
    let v = 2.0 * PI * 6.836 * 5e-5;
    let expected = 0.5 * (1.5 * 1000.0 * 1e-3 * 0.005 * 0.01) * v * v;
    for kind in ["implicit_euler", "newmark", "bdf2", "implicit_midpoint"] {
        let dir = tempfile::tempdir().unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_lamina"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(["run", "scenes/shaken_cantilever.toml", "--out", dir.path().to_str().unwrap()])
            .args(["--set", &format!("integrator.kind=\"{kind}\""), "--set", "stepper.end_time=0.00365"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{kind}: {}", String::from_utf8_lossy(&out.stderr));
        let csv = std::fs::read_to_string(dir.path().join("energy.csv")).unwrap();
        let mut lines = csv.lines();
        let col = lines.next().unwrap().split(',').position(|c| c == "kinetic").unwrap();
        let row0: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(row0[0], "0");
        let ke: f64 = row0[col].parse().unwrap();
        assert!((ke / expected - 1.0).abs() < 1e-12, "{kind}: step-0 kinetic energy {ke} J, expected {expected} J");
    }
}

/// Issue 21, item 2, through the scene loader: `scenes/shaken_cantilever.toml` with the
/// clamp's profile given a phase (`s = sin(2 pi 6.836 t + 0.7)`, s(0) = sin 0.7) starts with
/// the clamp at `X + s(0) d` moving at `s'(0) d` for every dynamic scheme, and at `X` at rest
/// for a static run (load factor 0: the motion at profile value 0). From an `initial.vtu`
/// frame (here the scene's last frame after 2 steps) the free nodes take the frame's positions
/// and the clamp is again on its motion at t = 0. Closed forms, to 1e-18 m and 1e-15 m/s.
#[test]
fn the_scene_loader_starts_the_moved_nodes_on_their_motion() {
    use lamina::scene::load_scene;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/shaken_cantilever.toml");
    let (d, w, phase) = (5e-5, 2.0 * PI * 6.836, 0.7f64);
    let (s0, ds0) = (phase.sin(), w * phase.cos());
    let profile = "boundary.move.0.profile={ kind = \"sin\", amplitude = 1.0, frequency = 6.836, phase = 0.7 }";
    let registry = lamina::energy::Registry::builtin();
    let check = |initial: &lamina::model::State, model: &Model, on_motion: bool, free_q: &[f64], what: &str| {
        let x0 = model.initial_positions();
        let free = model.free_mask();
        for dof in 0..model.n_dofs() {
            let (q, v) = (initial.q[dof], initial.v[dof]);
            if free[dof] {
                assert!(q == free_q[dof] && v == 0.0, "{what}: free DOF {dof}: ({q}, {v})");
            } else {
                let (sz, vz) = if on_motion && dof % 3 == 2 { (s0 * d, ds0 * d) } else { (0.0, 0.0) };
                assert!((q - (x0[dof] + sz)).abs() < 1e-18 && (v - vz).abs() < 1e-15, "{what}: DOF {dof}: ({q}, {v})");
            }
        }
    };
    for kind in ["implicit_euler", "newmark", "bdf2", "implicit_midpoint", "static"] {
        let set = [profile.to_string(), format!("integrator.kind=\"{kind}\"")];
        let loaded = load_scene(&path, &set, None, &registry).unwrap();
        let x0 = loaded.model.initial_positions().to_vec();
        check(&loaded.initial, &loaded.model, kind != "static", &x0, kind);
    }
    let dir = tempfile::tempdir().unwrap();
    let set = [profile.to_string(), "stepper.end_time=0.0073".into(), "output.frames=true".into()];
    let loaded = load_scene(&path, &set, Some(dir.path()), &registry).unwrap();
    let mut observer = lamina::app::run::Silent;
    lamina::app::run::run_scene(&loaded, &std::sync::atomic::AtomicBool::new(false), &mut observer).unwrap();
    let frame = dir.path().join("frames/frame_00002.vtu");
    let set = [profile.to_string(), format!("initial.vtu={:?}", frame.to_str().unwrap())];
    let from_frame = load_scene(&path, &set, None, &registry).unwrap();
    let end = lamina::io::state_file::read_state(&dir.path().join("state.json"), 33, 99).unwrap();
    assert_eq!(end.step, 2);
    check(&from_frame.initial, &from_frame.model, true, &end.q, "initial.vtu");
}
