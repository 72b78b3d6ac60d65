//! The solve data step-dependent terms read ([`lamina::energy::StepData`]): a damping force
//! written as a registered step-dependent stencil reproduces the stepper's built-in damping
//! in every scheme, and a time-dependent stencil sees the time at which its scheme
//! evaluates forces.

use lamina::energy::{
    ElasticTerm, EnergyError, NoParams, NodeTerm, Registry, Stencil, StepData, TermContext, TermKind, TermSpec,
};
use lamina::mesh::generate;
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::NewtonSettings;
use lamina::time::{Scheme, StepSettings, Stepper};
use lamina::{Real, node};
use nalgebra::{SVector, Vector3};

/// Mass-proportional damping `-c m v` as the dissipation potential
/// `c m alpha/2 |y - y_v|^2` of the step's unknown (c = 3 1/s).
struct Damper;

#[derive(Clone, Copy, Debug)]
struct DamperRest {
    /// c m (kg/s).
    coefficient: f64,
    alpha: f64,
    origin: [f64; 3],
}

const C: f64 = 3.0;
const STEPS: usize = 60;

impl Stencil<3> for Damper {
    type Rest = DamperRest;
    const STEP_DEPENDENT: bool = true;
    const DISSIPATIVE: bool = true;
    fn name(&self) -> &'static str {
        "damper"
    }
    fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &DamperRest) -> T {
        let o = Vector3::new(T::from_f64(r.origin[0]), T::from_f64(r.origin[1]), T::from_f64(r.origin[2]));
        let d = node(x, 0) - o;
        d.dot(&d) * (0.5 * r.coefficient * r.alpha)
    }
    fn rest_in_step(&self, rest: &DamperRest, nodes: &[usize], step: &StepData) -> DamperRest {
        DamperRest { alpha: step.alpha, origin: step.velocity_origin_of(nodes[0]), ..*rest }
    }
}

impl TermKind for Damper {
    const KIND: &'static str = "test_damper";
    const SUMMARY: &'static str = "test: -c m v";
    type Params = NoParams;
    fn build(_: &NoParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        let nodes: Vec<[usize; 1]> = (0..ctx.mesh.n_nodes()).map(|i| [i]).collect();
        let rest =
            ctx.masses.iter().map(|&m| DamperRest { coefficient: C * m, alpha: 0.0, origin: [0.0; 3] }).collect();
        Ok(Box::new(NodeTerm::new(Damper, &nodes, rest, ctx.mesh.n_nodes())?.with_step(ctx.step)))
    }
}

fn cantilever(damper: bool) -> Model {
    let mesh = generate::rectangle(6, 3, 0.05, 0.01, generate::Diagonal::Alternating).unwrap();
    let clamped: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x < 0.011).collect();
    let mut registry = Registry::builtin();
    registry.add::<Damper>();
    let mut b = Model::builder(mesh, Material::new(1e6, 1e-3))
        .registry(registry)
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes(clamped);
    if damper {
        b = b.term(TermSpec::new("test_damper"));
    }
    b.build().unwrap()
}

/// The registered damper and `stepper.damping = c` give the same trajectory in every scheme
/// (to 1e-9 of the motion: both are the same potential, assembled differently), so the step
/// data carry the scheme's velocity form exactly; the damper is left out of the elastic
/// energy (it is a dissipation potential).
#[test]
fn a_step_dependent_damper_equals_the_built_in_damping() {
    let with_term = cantilever(true);
    let plain = cantilever(false);
    assert!(with_term.depends_on_step() && !plain.depends_on_step());
    let newton = NewtonSettings { rtol: 1e-13, ..Default::default() };
    for scheme in [Scheme::ImplicitEuler, Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2] {
        let run = |model: &Model, damping: f64| {
            let s = StepSettings { dt: 0.002, scheme, damping, newton, ..Default::default() };
            let mut stepper = Stepper::new(model, s).unwrap();
            let mut st = model.initial_state();
            stepper.run(model, &mut st, STEPS, |_, _| {}).unwrap();
            st.q
        };
        let (a, b, undamped) = (run(&with_term, 0.0), run(&plain, C), run(&plain, 0.0));
        let q0 = plain.initial_positions();
        let motion = a.iter().zip(q0).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        let effect = b.iter().zip(&undamped).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(motion > 1e-3 && effect > 1e-3 * motion, "{scheme:?}: motion {motion}, damping effect {effect}");
        assert!(diff < 1e-9 * motion, "{scheme:?}: {diff} m apart (motion {motion} m)");
        assert_eq!(with_term.elastic_energy(&a), plain.elastic_energy(&a));
    }
}

/// A node force `F s(t) e_z` with `s(t) = t` (a potential `-F t z`, the time read from the
/// step data) on a massive free node: implicit Euler sees the force at the end of each step
/// and the midpoint rule at its middle. With `F = m`, `z'' = t`: the midpoint rule's
/// velocities are exact (`v_n = dt^2 sum (k + 1/2) = t_n^2/2`) and its positions the
/// trapezoidal sums of them, `z(T) = T^3/6 + T dt^2/12`; implicit Euler's are
/// `z_n = dt^3 n (n+1) (n+2)/6`. Both to 1e-9.
#[test]
fn time_dependent_stencils_see_the_scheme_force_time() {
    struct Pull;
    impl Stencil<3> for Pull {
        type Rest = f64; // the time (s)
        const STEP_DEPENDENT: bool = true;
        fn name(&self) -> &'static str {
            "pull"
        }
        fn energy<T: Real>(&self, x: &SVector<T, 3>, t: &f64) -> T {
            -x[2] * *t
        }
        fn rest_in_step(&self, _: &f64, _: &[usize], step: &StepData) -> f64 {
            step.time
        }
    }
    impl TermKind for Pull {
        const KIND: &'static str = "test_pull";
        const SUMMARY: &'static str = "test: F = t e_z";
        type Params = NoParams;
        fn build(_: &NoParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
            let nodes: Vec<[usize; 1]> = (0..ctx.mesh.n_nodes()).map(|i| [i]).collect();
            Ok(Box::new(NodeTerm::new(Pull, &nodes, vec![0.0; nodes.len()], ctx.mesh.n_nodes())?.with_step(ctx.step)))
        }
    }
    let mesh = generate::rectangle(2, 2, 0.01, 0.01, generate::Diagonal::Parallel).unwrap();
    let mut registry = Registry::builtin();
    registry.add::<Pull>();
    let model = Model::builder_without_material(mesh)
        .registry(registry)
        .term(TermSpec::new("test_pull"))
        .mass(MassSpec::Nodal(vec![1.0; 4]))
        .build()
        .unwrap();
    let (dt, steps) = (0.01, 100);
    let t_end = dt * steps as f64;
    let mut z = Vec::new();
    for scheme in [Scheme::ImplicitMidpoint, Scheme::ImplicitEuler] {
        let newton = NewtonSettings { rtol: 1e-13, ..Default::default() };
        let mut stepper = Stepper::new(&model, StepSettings { dt, scheme, newton, ..Default::default() }).unwrap();
        let mut st = model.initial_state();
        stepper.run(&model, &mut st, steps, |_, _| {}).unwrap();
        z.push(st.q[2] - model.initial_positions()[2]);
    }
    let exact = t_end.powi(3) / 6.0 + t_end * dt * dt / 12.0;
    assert!((z[0] / exact - 1.0).abs() < 1e-9, "midpoint {} vs {exact}", z[0]);
    // Implicit Euler: z_n = dt^3 sum_{k<=n} sum_{j<=k} j = dt^3 n (n+1)(n+2)/6.
    let n = steps as f64;
    let euler = dt.powi(3) * n * (n + 1.0) * (n + 2.0) / 6.0;
    assert!((z[1] / euler - 1.0).abs() < 1e-9, "implicit Euler {} vs {euler}", z[1]);
}

/// A static solve in load steps hands each step's load factor to step-dependent terms
/// (pressure and actuation scale by it), so they are ramped with the loads: with 4 load steps
/// a term sees lambda = 1/4, 1/2, 3/4, 1, and the solve ends at the full-load equilibrium
/// (a node force `lambda F` against a tether `k`: z = F/k to 1e-12).
#[test]
fn static_load_steps_ramp_step_dependent_terms() {
    use std::sync::Mutex;
    static SEEN: Mutex<Vec<f64>> = Mutex::new(Vec::new());
    struct Ramped;
    impl Stencil<3> for Ramped {
        type Rest = f64; // the load factor
        const STEP_DEPENDENT: bool = true;
        fn name(&self) -> &'static str {
            "ramped"
        }
        fn energy<T: Real>(&self, x: &SVector<T, 3>, lambda: &f64) -> T {
            -x[2] * (2.0 * *lambda)
        }
        fn rest_in_step(&self, _: &f64, _: &[usize], step: &StepData) -> f64 {
            let mut seen = SEEN.lock().unwrap();
            if !seen.contains(&step.load_factor) {
                seen.push(step.load_factor);
            }
            step.load_factor
        }
    }
    impl TermKind for Ramped {
        const KIND: &'static str = "test_ramped";
        const SUMMARY: &'static str = "test: F = 2 lambda e_z";
        type Params = NoParams;
        fn build(_: &NoParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
            let nodes = [[0usize]];
            Ok(Box::new(NodeTerm::new(Ramped, &nodes, vec![1.0], ctx.mesh.n_nodes())?.with_step(ctx.step)))
        }
    }
    let mesh = generate::rectangle(2, 2, 0.01, 0.01, generate::Diagonal::Parallel).unwrap();
    let mut registry = Registry::builtin();
    registry.add::<Ramped>();
    let model = Model::builder_without_material(mesh)
        .registry(registry)
        .term(TermSpec::new("tether").param("stiffness", 50.0))
        .term(TermSpec::new("test_ramped"))
        .build()
        .unwrap();
    let mut q = model.initial_positions().to_vec();
    let settings = lamina::time::StaticSettings { load_steps: 4, ..Default::default() };
    lamina::time::StaticSolver::new(&model, settings).unwrap().solve(&model, &mut q).unwrap();
    assert!((q[2] - model.initial_positions()[2] - 2.0 / 50.0).abs() < 1e-12, "z = {}", q[2]);
    let mut seen = SEEN.lock().unwrap().clone();
    seen.sort_by(f64::total_cmp);
    assert_eq!(seen, [0.25, 0.5, 0.75, 1.0]);
}
