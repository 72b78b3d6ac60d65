//! Validation of the `midedge` bending term (one rotation DOF per edge, [`lamina::dofs`])
//! against the continuum plate energy `1/2 D (k1^2 + k2^2 + 2 nu k1 k2) A`,
//! `D = Y h^3 / (12 (1 - nu^2))`, and against Euler-Bernoulli; the DOF groups through static
//! and implicit-Euler runs.
//!
//! Every test prints what it measured, tagged `[midedge]`:
//! `cargo test --release --test midedge -- --nocapture`.
//!
//! Estimator for the shapes: the flat mesh is the rest state, the curved one the current
//! state with every node fixed; a static solve relaxes the edge rotations (the only free
//! DOFs), and the energy of the triangles away from the boundary (centroid within 0.03 m of
//! the centre) is divided by their rest area and the continuum density. Near a free boundary
//! the boundary edges' rotations relax the bending across them (a layer one triangle wide),
//! which is why the window stays inside.

use lamina::energy::TermSpec;
use lamina::mesh::{TriMesh, generate};
use lamina::model::{Material, Model};
use lamina::time::{StaticSolver, StepSettings, Stepper};
use nalgebra::Vector3;

mod common;
use common::swap_xy;

const Y: f64 = 1e7;
const H: f64 = 1e-3;
const NU: f64 = 0.3;

fn material() -> Material {
    Material::new(Y, H).with_poisson_ratio(NU)
}

fn plate_d() -> f64 {
    Y * H.powi(3) / (12.0 * (1.0 - NU * NU))
}

/// The midedge energy of the triangles whose rest centroid satisfies `keep`, over the
/// continuum energy of their rest area, with every node at `curved` and the edge rotations
/// relaxed by a static solve; also the number of Newton iterations of that solve.
fn relaxed_ratio(
    rest: &TriMesh,
    curved: &TriMesh,
    k: (f64, f64),
    keep: impl Fn(&Vector3<f64>) -> bool,
) -> (f64, usize) {
    let n = rest.n_nodes();
    let model = Model::builder(curved.clone(), material())
        .rest_positions(rest.positions.clone())
        .term(TermSpec::new("midedge"))
        .fix_nodes(0..n)
        .build()
        .unwrap();
    let mut q = model.initial_positions().to_vec();
    let report = StaticSolver::new(&model, Default::default()).unwrap().solve(&model, &mut q).unwrap();
    let iterations: usize = report.load_steps.iter().map(|r| r.iterations).sum();
    let term = &model.terms()[0];
    let (mut e, mut a) = (0.0, 0.0);
    for (t, tri) in rest.triangles.iter().enumerate() {
        let c = (rest.positions[tri[0]] + rest.positions[tri[1]] + rest.positions[tri[2]]) / 3.0;
        if keep(&c) {
            e += term.stencil_energy(&q, t);
            a += rest.triangle_area(t);
        }
    }
    let w = 0.5 * plate_d() * (k.0 * k.0 + k.1 * k.1 + 2.0 * NU * k.0 * k.1);
    (e / (w * a), iterations)
}

/// The clamped strip with `membrane` + `midedge` of `mat`, rho = 1000 kg/m^3, under gravity.
fn strip_model(strip: &lamina::app::tradeoff::CantileverStrip, mat: Material) -> Model {
    Model::builder(strip.mesh.clone(), mat)
        .term(TermSpec::new("membrane"))
        .term(TermSpec::new("midedge"))
        .mass(lamina::model::MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes(strip.clamped.clone())
        .build()
        .unwrap()
}

#[test]
fn the_edge_rotations_are_a_dof_group_after_the_positions() {
    let mesh = generate::rectangle(4, 3, 0.03, 0.02, generate::Diagonal::Alternating).unwrap();
    let topo = lamina::mesh::Topology::new(&mesh).unwrap();
    let model = Model::builder(mesh.clone(), material())
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("midedge"))
        .build()
        .unwrap();
    let layout = model.dof_layout();
    let g = layout.group("edge_rotation").unwrap();
    assert_eq!((g.offset, g.len(), g.unit), (36, topo.edges.len(), "rad"));
    assert_eq!(model.n_dofs(), 36 + topo.edges.len());
    assert_eq!(model.initial_positions()[36..], vec![0.0; topo.edges.len()][..]);
    // Massless; the stretch term alone needs no group.
    assert_eq!((model.dof_mass(36), model.dof_mass(35)), (0.0, 0.0));
    let plain = Model::builder(mesh, material()).term(TermSpec::new("stretch")).build().unwrap();
    assert_eq!((plain.n_dofs(), plain.dof_layout().has_extra()), (36, false));
    // Without a Poisson ratio: a located error naming the term.
    let e = Model::builder(
        generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap(),
        Material::new(Y, H),
    )
    .term(TermSpec::new("midedge"))
    .build()
    .unwrap_err();
    assert_eq!(e.key(), "material.poisson_ratio", "{e}");
}

#[test]
fn cylinders_and_spheres_against_the_continuum_energy() {
    let c = Vector3::new(0.05, 0.05, 0.0);
    let near = |p: &Vector3<f64>| (p - c).norm() < 0.03;
    let mut meshes: Vec<(String, TriMesh)> = vec![
        ("union jack 40x40".into(), generate::rectangle(41, 41, 0.1, 0.1, generate::Diagonal::UnionJack).unwrap()),
        ("alternating 40x40".into(), generate::rectangle(41, 41, 0.1, 0.1, generate::Diagonal::Alternating).unwrap()),
        ("equilateral l = 2.5 mm".into(), generate::equilateral_strip(0.1, 0.1, 2.5e-3).unwrap()),
    ];
    if let Some(path) = lamina::testing::shared_mesh("random_mesh_30.txt") {
        let m = lamina::io::read_mesh(&path).unwrap();
        meshes.push(("random_mesh_30".into(), m));
    }
    for (name, rest) in &meshes {
        let cyl = generate::bend_onto_cylinder(rest, 0.1).unwrap();
        let (c1, it1) = relaxed_ratio(rest, &cyl, (10.0, 0.0), near);
        let rest_rot = swap_xy(rest);
        let (c2, _) =
            relaxed_ratio(&rest_rot, &generate::bend_onto_cylinder(&rest_rot, 0.1).unwrap(), (10.0, 0.0), near);
        let sph = generate::bend_onto_sphere(rest, 0.5, [0.05, 0.05]).unwrap();
        let (s, it3) = relaxed_ratio(rest, &sph, (2.0, 2.0), near);
        println!(
            "[midedge] {name}: cylinder R = 0.1 m (axis x) {c1:.5}, (axis y) {c2:.5}, sphere R = 0.5 m {s:.5} x continuum; Newton iterations {it1}, {it3}"
        );
        // Theory: the mid-edge shape operator is consistent on any mesh (Grinspun et al. 2006),
        // so every ratio tends to 1, with O(l^2 / R^2) and mesh-distortion errors: 1 %.
        for (what, r) in [("cylinder x", c1), ("cylinder y", c2), ("sphere", s)] {
            assert!((r - 1.0).abs() < 1e-2, "{name} {what}: {r} x continuum");
        }
    }
}

#[test]
fn cantilever_strip_against_euler_bernoulli() {
    // The strip of tests/shell.rs (L = 0.1 m, b = 0.01 m, 16 rows, clamped at x <= 0),
    // Y = 1.5 GPa, h = 1 mm, rho = 1000 kg/m^3, static under gravity. A narrow strip of a
    // plate whose bending Poisson ratio is the material's has the beam rigidity EI = Y b h^3 / 12
    // (free anticlastic curvature), so the tip tends to Euler-Bernoulli's w L^4 / (8 EI), at
    // every nu: the hinge terms go to 9/8 of it instead (bending Poisson ratio -1/3).
    let strip = lamina::app::tradeoff::CantileverStrip::new(0.1, 0.01, 16).unwrap();
    for nu in [0.0, 0.3, 0.5] {
        let mat = Material::new(1.5e9, 1e-3).with_poisson_ratio(nu);
        let eb = strip.euler_bernoulli_tip(mat, 1000.0, 9.81);
        let model = strip_model(&strip, mat);
        let mut q = model.initial_positions().to_vec();
        let r = StaticSolver::new(&model, Default::default()).unwrap().solve(&model, &mut q).unwrap();
        let tip = -strip.tip.iter().map(|&i| q[3 * i + 2]).sum::<f64>() / strip.tip.len() as f64;
        println!(
            "[midedge] cantilever nu = {nu}: membrane + midedge tip {tip:.6e} m = {:.5} x EB; {} Newton iterations",
            tip / eb,
            r.load_steps.iter().map(|r| r.iterations).sum::<usize>()
        );
        assert!((tip / eb - 1.0).abs() < 2e-2, "nu = {nu}: tip {} x EB", tip / eb);
    }
}

#[test]
fn implicit_euler_settles_on_the_static_equilibrium_with_quadratic_newton() {
    // The strip above with nu = 0.3 dropped from rest under gravity: implicit Euler (dt = 5 ms,
    // 200 steps, 1 s; the first mode's period is ~0.07 s, damped by the scheme) ends within
    // 1e-3 of the static tip, every step converging in few Newton iterations (exact AD
    // Hessians, the edge rotations massless and solved for at every step).
    let strip = lamina::app::tradeoff::CantileverStrip::new(0.1, 0.01, 8).unwrap();
    let model = strip_model(&strip, Material::new(1.5e9, 1e-3).with_poisson_ratio(NU));
    let tip = |q: &[f64]| -strip.tip.iter().map(|&i| q[3 * i + 2]).sum::<f64>() / strip.tip.len() as f64;
    let mut q = model.initial_positions().to_vec();
    StaticSolver::new(&model, Default::default()).unwrap().solve(&model, &mut q).unwrap();
    let static_tip = tip(&q);
    let mut stepper = Stepper::new(&model, StepSettings { dt: 5e-3, ..Default::default() }).unwrap();
    let mut state = model.initial_state();
    let (mut iterations, mut worst) = (0, 0);
    for _ in 0..200 {
        let r = stepper.step(&model, &mut state).unwrap();
        iterations += r.newton.iterations;
        worst = worst.max(r.newton.iterations);
    }
    let end = tip(&state.q);
    println!(
        "[midedge] implicit Euler 200 steps: tip {end:.6e} m, static {static_tip:.6e} m ({:+.2e}); {iterations} Newton iterations, at most {worst} per step",
        end / static_tip - 1.0
    );
    assert!((end / static_tip - 1.0).abs() < 1e-3, "end {end}, static {static_tip}");
    assert!(worst <= 6, "a step took {worst} Newton iterations");
    // The edge rotations moved (they carry the bending) and stayed finite.
    let g = model.dof_layout().group("edge_rotation").unwrap();
    let max_rot = state.q[g.range()].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(max_rot > 1e-6 && max_rot.is_finite(), "{max_rot}");
}

#[test]
fn second_order_schemes_carry_the_massless_rotations() {
    // The 4-row strip (nu = 0.3) released flat under gravity, undamped: the linear response
    // swings between 0 and twice the static tip. Newmark (1/4, 1/2) and implicit midpoint
    // conserve the energy of a linear system, so over the first period (omega_1 ~ 124 rad/s, ~0.05 s; dt = 2 ms,
    // 40 steps, 1.6 periods) the deepest tip is 2 x static to the nonlinearity, the higher modes and the sampling (5 %); BDF2
    // damps mildly (1.8 to 2.05 x); implicit Euler, the reference of the test above,
    // damps strongly. The rotations are massless in every scheme.
    use lamina::time::Scheme;
    let strip = lamina::app::tradeoff::CantileverStrip::new(0.1, 0.01, 4).unwrap();
    let model = strip_model(&strip, Material::new(1.5e9, 1e-3).with_poisson_ratio(NU));
    let tip = |q: &[f64]| -strip.tip.iter().map(|&i| q[3 * i + 2]).sum::<f64>() / strip.tip.len() as f64;
    let mut q = model.initial_positions().to_vec();
    StaticSolver::new(&model, Default::default()).unwrap().solve(&model, &mut q).unwrap();
    let static_tip = tip(&q);
    for (scheme, lo, hi) in
        [(Scheme::NEWMARK, 1.95, 2.05), (Scheme::ImplicitMidpoint, 1.95, 2.05), (Scheme::Bdf2, 1.8, 2.05)]
    {
        let mut stepper = Stepper::new(&model, StepSettings { dt: 2e-3, scheme, ..Default::default() }).unwrap();
        let mut state = model.initial_state();
        let mut deepest = 0.0f64;
        for _ in 0..40 {
            stepper.step(&model, &mut state).unwrap();
            deepest = deepest.max(tip(&state.q));
        }
        let r = deepest / static_tip;
        println!("[midedge] {scheme:?}: deepest tip over the first period {r:.4} x static");
        assert!((lo..=hi).contains(&r), "{scheme:?}: {r} x static");
        assert!(state.q.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn contact_terms_read_the_positions_only_beside_edge_rotations() {
    // A flat sheet 1 mm above a half-space obstacle, with midedge's rotations after the
    // positions. The obstacle's fields have one entry per node (3 per node for the force), and
    // its step limit never reads a rotation as a node: rotations set so that, read as a fake
    // node's coordinates, they would sit above the ground and fall through it under `dq`.
    let mut mesh = generate::rectangle(4, 4, 0.03, 0.03, generate::Diagonal::Alternating).unwrap();
    for p in &mut mesh.positions {
        p.z = 1e-3;
    }
    let obstacle: TermSpec = toml::from_str(
        "kind = \"obstacle\"\nshape = { kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }",
    )
    .unwrap();
    let model = Model::builder(mesh.clone(), material()).term(TermSpec::new("midedge")).term(obstacle).build().unwrap();
    let (n, n_dofs) = (mesh.n_nodes(), model.n_dofs());
    assert!(n_dofs > 3 * n + 3);
    let mut q = model.initial_positions().to_vec();
    let mut dq = vec![0.0; n_dofs];
    for d in 3 * n..n_dofs {
        q[d] = 0.01; // a fake node at z = 0.01 m
        dq[d] = -1.0; // moved to z = -0.99 m
    }
    let term = model.terms().iter().find(|t| t.name() == "obstacle").unwrap();
    assert_eq!(term.step_limit(&q, &dq), 1.0, "no sheet node moves");
    let fields = term.output_fields(&q, &mesh.triangles);
    let force = fields.iter().find(|f| f.name == "contact_force").unwrap();
    assert_eq!(force.values.len(), 3 * n);
    let gap = fields.iter().find(|f| f.name == "min_gap").unwrap();
    assert_eq!(gap.values.len(), mesh.triangles.len());
}
