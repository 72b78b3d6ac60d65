//! Issue 22 item 3, every path: the states inside a step (the sub-steps of dt halving and of
//! the error control, rejected ones included) and every static load increment, under every
//! scheme, checked with an independent test, through the solvers' observers
//! ([`Stepper::set_substep_observer`], [`StaticSolver::set_load_step_observer`]):
//! - against the ground (a half-space): every node's gap > 0, which is exact (a plane holds
//!   a triangle iff it holds its nodes);
//! - self-contact: no two triangles sharing no node intersect
//!   ([`lamina::testing::mesh_self_intersections`], exact orientation predicates).

mod common;
use common::{V, sheet};
use lamina::energy::TermSpec;
use lamina::mesh::TriMesh;
use lamina::mesh::generate::{self, Diagonal};
use lamina::model::{MassSpec, Material, Model};
use lamina::motion::{Motion, MotionKind};
use lamina::profile::Profile;
use lamina::solve::NewtonSettings;
use lamina::time::{AdaptiveSettings, Scheme, StaticSettings, StaticSolver, StepSettings, Stepper, Substep};
use std::sync::{Arc, Mutex};

const H: f64 = 1e-3; // thickness (m): the obstacle's default offset is H/2
const G: f64 = 9.81;
const SCHEMES: [Scheme; 4] = [Scheme::ImplicitEuler, Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2];

/// What the observer saw: (sub-steps, rejected ones, the smallest check value).
#[derive(Debug, Default)]
struct Seen {
    substeps: usize,
    rejected: usize,
    smallest: f64,
    failures: Vec<String>,
}

/// An observer recording every sub-step into `seen`, with `check(q)` (> 0: clear) and a
/// finite energy.
fn observer(
    model: Arc<Model>,
    seen: Arc<Mutex<Seen>>,
    check: impl Fn(&[f64]) -> f64 + Send + Sync + 'static,
) -> lamina::time::SubstepObserver {
    Box::new(move |s: &Substep<'_>| {
        let mut seen = seen.lock().unwrap();
        let c = check(s.q);
        seen.substeps += 1;
        seen.rejected += usize::from(!s.accepted);
        seen.smallest = seen.smallest.min(c);
        let e = model.elastic_energy(s.q);
        if !(c > 0.0 && e.is_finite()) {
            seen.failures.push(format!("t = {} s (dt {} s): check {c}, energy {e}", s.time, s.dt));
        }
    })
}

/// The plate of `tests/contact_obstacle.rs`: 4 cm, 5 x 5 nodes, Y = 1e7 Pa, h = 1 mm,
/// released 1.5 mm above the ground (its surface; offset h/2), gravity.
fn ground_drop() -> Model {
    let ground: TermSpec = toml::from_str(
        "kind = \"obstacle\"\nshape = { kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }",
    )
    .unwrap();
    Model::builder(sheet(5, 0.04, 0.5 * H + 1.5e-3), Material::new(1e7, H))
        .terms(&[TermSpec::new("stretch"), TermSpec::new("bend"), ground])
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -G])
        .build()
        .unwrap()
}

/// The smallest node gap (m) to the ground's surface.
fn ground_gap(q: &[f64]) -> f64 {
    q.chunks(3).map(|x| x[2] - 0.5 * H).fold(f64::INFINITY, f64::min)
}

/// Runs `steps` steps of `model` under `settings` with every sub-step checked by `check`;
/// returns what was seen and the run's totals (dt halvings, sub-steps, rejected).
fn run_checked(
    model: Model,
    settings: StepSettings,
    steps: usize,
    start: impl FnOnce(&mut lamina::model::State),
    check: impl Fn(&[f64]) -> f64 + Send + Sync + 'static,
) -> (Seen, lamina::time::RunReport) {
    let model = Arc::new(model);
    let seen = Arc::new(Mutex::new(Seen { smallest: f64::INFINITY, ..Default::default() }));
    let mut stepper = Stepper::new(&model, settings).unwrap();
    stepper.set_substep_observer(Some(observer(model.clone(), seen.clone(), check)));
    let mut state = model.initial_state();
    start(&mut state);
    let name = settings.scheme.name();
    let report = stepper.run(&model, &mut state, steps, |_, _| {}).unwrap_or_else(|e| panic!("{name}: {e}"));
    drop(stepper);
    let seen = Arc::try_unwrap(seen).unwrap().into_inner().unwrap();
    (seen, report)
}

/// dt halving forced at the landing by a Newton iteration cap (4: the landing takes more),
/// under every scheme: every sub-step the halving produced is clear of the ground, the
/// observer saw exactly the run's sub-steps, and halvings happened.
#[test]
fn every_sub_step_of_dt_halving_stays_above_the_ground_under_every_scheme() {
    for scheme in SCHEMES {
        let newton = NewtonSettings { max_iterations: 4, rtol: 1e-10, ..Default::default() };
        let settings = StepSettings { dt: 2e-3, damping: 40.0, scheme, newton, ..Default::default() };
        let (seen, r) = run_checked(ground_drop(), settings, 60, |_| {}, ground_gap);
        println!(
            "{}: {} dt halvings, {} sub-steps in 60 steps, smallest gap {:.3e} m",
            scheme.name(),
            r.dt_halvings,
            r.substeps,
            seen.smallest
        );
        assert_eq!(seen.failures, Vec::<String>::new(), "{}", scheme.name());
        assert_eq!((seen.substeps, seen.rejected), (r.substeps, 0), "{}", scheme.name());
        assert!(r.dt_halvings > 0 && r.substeps > 60, "{}: {r:?}", scheme.name());
    }
}

/// Error-controlled sub-steps (`stepper.adaptive`, tol = 1e-7 m) through the landing under
/// every scheme: every sub-step, the rejected ones too, is clear of the ground, and the
/// control rejected and refined sub-steps.
#[test]
fn every_error_controlled_sub_step_stays_above_the_ground_under_every_scheme() {
    for scheme in SCHEMES {
        let settings = StepSettings {
            dt: 2e-3,
            damping: 40.0,
            scheme,
            adaptive: Some(AdaptiveSettings { tol: 1e-7 }),
            newton: NewtonSettings { rtol: 1e-10, ..Default::default() },
            ..Default::default()
        };
        let (seen, r) = run_checked(ground_drop(), settings, 60, |_| {}, ground_gap);
        println!(
            "{}: {} rejected, {} sub-steps in 60 steps, smallest gap {:.3e} m",
            scheme.name(),
            r.rejected,
            r.substeps,
            seen.smallest
        );
        assert_eq!(seen.failures, Vec::<String>::new(), "{}", scheme.name());
        assert_eq!((seen.substeps, seen.rejected), (r.substeps + r.rejected as usize, r.rejected as usize));
        assert!(r.rejected > 0 && r.substeps > 60, "{}: {r:?}", scheme.name());
    }
}

/// Two 5 x 5-node sheets of side 2 cm, the second 2 mm above the first.
fn two_sheets() -> (TriMesh, usize) {
    let lower = generate::rectangle(5, 5, 0.02, 0.02, Diagonal::Alternating).unwrap();
    let k = lower.n_nodes();
    let mut p = lower.positions.clone();
    p.extend(lower.positions.iter().map(|x| x + V::new(0.0, 0.0, 2e-3)));
    let mut t = lower.triangles.clone();
    t.extend(lower.triangles.iter().map(|tri| tri.map(|v| v + k)));
    (TriMesh::new(p, t).unwrap(), k)
}

/// The upper sheet driven 4 mm down within the first 1 ms (`boundary.move`) onto the free
/// lower one (`tests/self_contact.rs`): the jump is cut by dt halving under every scheme,
/// and every sub-step is free of intersecting triangle pairs.
#[test]
fn every_sub_step_of_a_driven_sheet_is_free_of_crossings_under_every_scheme() {
    for scheme in SCHEMES {
        let (mesh, k) = two_sheets();
        let triangles = mesh.triangles.clone();
        let motion = Motion::new(
            &mesh,
            (k..2 * k).collect(),
            MotionKind::Translation(V::new(0.0, 0.0, -4e-3)),
            Profile::Ramp { start: 0.0, end: 1e-3, from: 0.0, to: 1.0 },
        );
        let m = Model::builder(mesh, Material::new(1e6, 1e-3))
            .terms(&[
                TermSpec::new("stretch"),
                TermSpec::new("bend"),
                TermSpec::new("self_contact").param("d_hat", 5e-4),
            ])
            .mass(MassSpec::Density(1000.0))
            .motion(motion)
            .build()
            .unwrap();
        let settings = StepSettings { dt: 1e-3, scheme, ..Default::default() };
        let check = move |q: &[f64]| {
            if lamina::testing::mesh_self_intersections(q, &triangles).is_empty() { 1.0 } else { -1.0 }
        };
        let (seen, r) = run_checked(m, settings, 4, |_| {}, check);
        println!("{}: {} dt halvings, {} sub-steps in 4 steps", scheme.name(), r.dt_halvings, r.substeps);
        assert_eq!(seen.failures, Vec::<String>::new(), "{}", scheme.name());
        assert_eq!(seen.substeps, r.substeps, "{}", scheme.name());
        assert!(r.dt_halvings > 0, "{}: the first step should have been split", scheme.name());
    }
}

/// Static load steps with self-contact: a sheet 0.3 mm above a fixed one (in-plane DOFs
/// fixed, d_hat = 0.5 mm, mid-surface contact) settles under its weight ramped in 4 load
/// steps; every increment is free of intersecting triangle pairs and above the lower sheet,
/// and the observer saw the 4 increments.
#[test]
fn every_static_load_step_is_free_of_crossings() {
    let (mesh, k) = two_sheets();
    let triangles = mesh.triangles.clone();
    let in_plane = (k..2 * k).flat_map(|n| [3 * n, 3 * n + 1]);
    let m = Model::builder(mesh, Material::new(1e6, 1e-3))
        .terms(&[
            TermSpec::new("stretch"),
            TermSpec::new("bend"),
            TermSpec::new("self_contact").param("d_hat", 5e-4).param("offset", 0.0),
        ])
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -G])
        .fix_dofs((0..3 * k).chain(in_plane))
        .build()
        .unwrap();
    let mut q = m.initial_positions().to_vec();
    for n in k..2 * k {
        q[3 * n + 2] = 3e-4;
    }
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut solver = StaticSolver::new(&m, StaticSettings { load_steps: 4, ..Default::default() }).unwrap();
    let record = seen.clone();
    solver.set_load_step_observer(Some(Box::new(move |lambda, q: &[f64]| {
        let crossings = lamina::testing::mesh_self_intersections(q, &triangles).len();
        let lowest = (k..2 * k).map(|n| q[3 * n + 2]).fold(f64::INFINITY, f64::min);
        record.lock().unwrap().push((lambda, crossings, lowest));
    })));
    solver.solve(&m, &mut q).unwrap();
    let seen = seen.lock().unwrap().clone();
    println!("load steps: {seen:?}");
    assert_eq!(seen.iter().map(|s| s.0).collect::<Vec<_>>(), vec![0.25, 0.5, 0.75, 1.0]);
    assert!(seen.iter().all(|&(_, crossings, lowest)| crossings == 0 && lowest > 0.0), "{seen:?}");
}
