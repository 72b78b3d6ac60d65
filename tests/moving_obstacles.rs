//! Moving obstacles never tunnel (issue 22 item 2): the obstacle's jump over a step is part
//! of the collision check (relative motion of sheet and obstacle), and the sheet in front
//! of it is carried along as Newton's start. Each run checks every accepted state with an
//! independent geometric test written here (closest point of a triangle to a sphere's
//! centre; the side of the obstacle the sheet's centre is on), not with lamina's own
//! distance code.

mod common;
use common::{V, sheet, triangle_distance};
use lamina::energy::TermSpec;
use lamina::mesh::TriMesh;
use lamina::model::{MassSpec, Material, Model, State};
use lamina::time::{StepSettings, Stepper};

const H: f64 = 1e-3; // thickness (m): the default offset is H/2
const RHO: f64 = 1000.0; // kg/m^3

/// A drum: a 10 cm square sheet (11 x 11 nodes, Y = 1e5 Pa, h = 1 mm) at z = 0, its boundary
/// clamped, no gravity, and `obstacle`.
fn drum(obstacle: &str) -> (Model, TriMesh) {
    let mesh = sheet(11, 0.1, 0.0);
    let edge: Vec<usize> = (0..mesh.n_nodes())
        .filter(|&i| {
            let p = mesh.positions[i];
            p.x.abs() > 0.0499 || p.y.abs() > 0.0499
        })
        .collect();
    let spec: TermSpec = toml::from_str(&format!("kind = \"obstacle\"\n{obstacle}")).unwrap();
    let model = Model::builder(mesh.clone(), Material::new(1e5, H))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .term(spec)
        .mass(MassSpec::Density(RHO))
        .fix_nodes(edge)
        .build()
        .unwrap();
    (model, mesh)
}

/// Runs `steps` steps of `dt` (s), calling `check` on every accepted state; returns the
/// final state or the error's message.
fn run(model: &Model, dt: f64, steps: usize, mut check: impl FnMut(&State)) -> Result<State, String> {
    let mut stepper = Stepper::new(model, StepSettings { dt, ..Default::default() }).unwrap();
    let mut st = model.initial_state();
    stepper.run(model, &mut st, steps, |s, _| check(s)).map_err(|e| e.to_string())?;
    Ok(st)
}

/// The reproduction: a sphere of radius 5 mm starting 2 cm below a drum's centre
/// and driven up at 20 m/s (4 cm per 2 ms step; ramp over 3 ms, 6 cm in all) passed clean
/// through with 0 Newton iterations and exit 0. Now at every accepted state every triangle
/// of the sheet stays outside the sphere (closest-point distance > R + h/2 - 1e-12 m) and
/// the sheet's centre stays above the sphere's centre (the sheet was pushed, never crossed):
/// after the motion the centre node is at least 4 cm - R - h/2 up (the sphere's top).
#[test]
fn a_fast_sphere_pushes_a_drum_and_never_passes_through() {
    let (r, z0, lift) = (5e-3, -0.02, 0.06);
    let (model, mesh) = drum(&format!(
        "shape = {{ kind = \"sphere\", center = [0.0, 0.0, {z0}], radius = {r} }}\n\
         motion = {{ translation = [0.0, 0.0, {lift}], profile = {{ kind = \"ramp\", start = 0.0, end = 0.003 }} }}"
    ));
    let centre_node = 60; // (0, 0): row 5, column 5 of 11 x 11
    assert_eq!(mesh.positions[centre_node].norm(), 0.0);
    let mut worst = f64::INFINITY;
    let end = run(&model, 2e-3, 3, |s| {
        let zc = z0 + lift * (s.time / 0.003).min(1.0);
        let d = triangle_distance(&s.q, &mesh.triangles, V::new(0.0, 0.0, zc)) - r - 0.5 * H;
        worst = worst.min(d);
        assert!(d > -1e-12, "t = {} s: a triangle {d} m inside the sphere", s.time);
        assert!(s.q[3 * centre_node + 2] > zc, "t = {} s: the sheet's centre is below the sphere's", s.time);
    });
    println!("smallest triangle gap {worst} m; end: {:?}", end.as_ref().map(|s| s.q[3 * centre_node + 2]));
    let st = end.expect("the sheet is pushed: the run completes");
    assert!(st.q[3 * centre_node + 2] > z0 + lift + r, "the centre node ends above the sphere's top");
}

/// A closed OBJ plate (2 x 2 cm, 2 mm thick) starting 1 cm below the drum, driven up at 10 m/s
/// (2 cm per 2 ms step; 3 cm in all): passed through before. Now no sheet node ever gets
/// above the plate's bottom face while inside its footprint... i.e. the sheet's centre
/// stays above the plate's top face at every accepted state.
#[test]
fn a_fast_mesh_plate_pushes_a_drum_and_never_passes_through() {
    let dir = std::env::temp_dir().join(format!("lamina-moving-plate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (a, t, z0) = (0.01, 2e-3, -0.01);
    let mut obj = String::new();
    for k in 0..8 {
        let (x, y, z) = (
            if k & 1 == 0 { -a } else { a },
            if k & 2 == 0 { -a } else { a },
            z0 - t * f64::from(u8::from(k & 4 == 0)),
        );
        obj += &format!("v {x} {y} {z}\n");
    }
    // Faces of the cube's 6 sides (1-based, two triangles each).
    for f in [[1, 3, 4, 2], [5, 6, 8, 7], [1, 2, 6, 5], [3, 7, 8, 4], [1, 5, 7, 3], [2, 4, 8, 6]] {
        obj += &format!("f {} {} {}\nf {} {} {}\n", f[0], f[1], f[2], f[0], f[2], f[3]);
    }
    let file = dir.join("plate.obj");
    std::fs::write(&file, obj).unwrap();
    let lift = 0.03;
    let (model, mesh) = drum(&format!(
        "shape = {{ kind = \"mesh\", file = \"{}\" }}\n\
         motion = {{ translation = [0.0, 0.0, {lift}], profile = {{ kind = \"ramp\", start = 0.0, end = 0.003 }} }}",
        file.display()
    ));
    let centre_node = 60;
    assert_eq!(mesh.positions[centre_node].norm(), 0.0);
    let end = run(&model, 2e-3, 3, |s| {
        let top = z0 + lift * (s.time / 0.003).min(1.0);
        assert!(s.q[3 * centre_node + 2] > top, "t = {} s: the sheet's centre is below the plate's top", s.time);
    });
    let _ = std::fs::remove_dir_all(&dir);
    let st = end.expect("the sheet is pushed: the run completes");
    println!("centre node ends at z = {} m", st.q[3 * centre_node + 2]);
    assert!(st.q[3 * centre_node + 2] > z0 + lift);
}

/// Issue 22 item 3, static load steps: the drum's centre node driven 3 cm down by a
/// prescribed motion (`boundary.move`, ramped with the load factor) onto a 2 mm plate
/// (a box 1 cm below, wider than a cell) in one load step used to jump to the plate's far
/// side (a finite energy there: the solve converged with the node through the plate). Now
/// the jump of every load step is checked by continuous collision detection: the load
/// step is cut down to the limit and the solve fails with a message naming the motion, and
/// the state handed back is never through the plate (the node stays above its top).
#[test]
fn a_static_load_step_never_jumps_a_moved_node_through_an_obstacle() {
    use lamina::motion::{Motion, MotionKind};
    use lamina::profile::Profile;
    use lamina::time::{StaticSettings, StaticSolver};
    let mesh = sheet(11, 0.1, 0.0);
    let edge: Vec<usize> = (0..mesh.n_nodes())
        .filter(|&i| mesh.positions[i].x.abs() > 0.0499 || mesh.positions[i].y.abs() > 0.0499)
        .collect();
    let spec: TermSpec = toml::from_str(
        "kind = \"obstacle\"\nshape = { kind = \"box\", min = [-0.02, -0.02, -0.012], max = [0.02, 0.02, -0.01] }",
    )
    .unwrap();
    let motion = Motion::new(&mesh, vec![60], MotionKind::Translation(V::new(0.0, 0.0, -0.03)), Profile::default());
    let model = Model::builder(mesh, Material::new(1e5, H))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .term(spec)
        .mass(MassSpec::Density(RHO))
        .fix_nodes(edge)
        .motion(motion)
        .build()
        .unwrap();
    let mut q = model.initial_positions().to_vec();
    let settings = StaticSettings { load_steps: 1, max_load_cuts: 4, ..Default::default() };
    let mut solver = StaticSolver::new(&model, settings).unwrap();
    // Every converged (cut) increment too keeps the node above the plate.
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let record = seen.clone();
    solver.set_load_step_observer(Some(Box::new(move |lambda, q: &[f64]| {
        record.lock().unwrap().push((lambda, q[3 * 60 + 2]))
    })));
    let e = solver.solve(&model, &mut q).unwrap_err().to_string();
    println!("{e}");
    assert!(e.contains("would move their nodes into contact") && e.contains("the load step is cut"), "{e}");
    assert!(q[3 * 60 + 2] > -0.01, "the node is above the plate: z = {} m", q[3 * 60 + 2]);
    let seen = seen.lock().unwrap().clone();
    println!("converged increments (load factor, node z): {seen:?}");
    assert!(!seen.is_empty() && seen.iter().all(|&(_, z)| z > -0.01), "{seen:?}");
}

/// The box's 12 face triangles (outward) from its 8 corners `c` (corner `k` has bit 0 for
/// x, bit 1 for y, bit 2 for z of the rest box).
fn box_faces(c: &[V; 8]) -> Vec<[V; 3]> {
    let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    quads.iter().flat_map(|f| [[c[f[0]], c[f[1]], c[f[2]]], [c[f[0]], c[f[2]], c[f[3]]]]).collect()
}

/// Sheet-box crossings at `q` (exact predicates): box edges through sheet triangles, sheet
/// edges through box faces, sheet nodes strictly inside (behind all six face planes).
fn crossings(q: &[f64], triangles: &[[usize; 3]], corners: &[V; 8]) -> usize {
    let x = |n: usize| V::new(q[3 * n], q[3 * n + 1], q[3 * n + 2]);
    let faces = box_faces(corners);
    let mut n = 0;
    for t in triangles {
        let p = t.map(x);
        for f in &faces {
            for k in 0..3 {
                n +=
                    usize::from(lamina::testing::segment_meets_triangle(&f[k], &f[(k + 1) % 3], [&p[0], &p[1], &p[2]]));
                n +=
                    usize::from(lamina::testing::segment_meets_triangle(&p[k], &p[(k + 1) % 3], [&f[0], &f[1], &f[2]]));
            }
        }
    }
    for i in 0..q.len() / 3 {
        let p = x(i);
        n += usize::from(faces.iter().all(|f| (f[1] - f[0]).cross(&(f[2] - f[0])).dot(&(p - f[0])) < 0.0));
    }
    n
}

/// Rotation (issue 22 item 2): a paddle (a 4 x 1 cm box, 2 mm thick, 1 cm below a clamped
/// drum) hinged at its left end turns up by 1 rad in 3 ms (its tip at 13 m/s: 2.7 cm per
/// 2 ms step), its tip rising from -1.1 cm to +2.3 cm, through the drum's plane. Every
/// accepted state has 0 crossings of sheet and paddle (the paddle's corners placed here by
/// Rodrigues' formula, exact predicates), and the sheet is pushed: its node above the
/// paddle's tip ends above the tip's final height... at least above z = 0.
#[test]
fn a_turning_paddle_pushes_a_drum_and_never_passes_through() {
    let (min, max) = (V::new(-0.02, -0.005, -0.012), V::new(0.02, 0.005, -0.010));
    let centre = V::new(-0.02, 0.0, -0.011);
    let angle = -1.0; // about +y: negative lifts +x
    let (model, mesh) = drum(&format!(
        "shape = {{ kind = \"box\", min = [{}, {}, {}], max = [{}, {}, {}] }}\n\
         motion = {{ translation = [0.0, 0.0, 0.0], rotation = {{ axis = [0.0, 1.0, 0.0], angle = {angle}, center = [{}, {}, {}] }}, \
         profile = {{ kind = \"ramp\", start = 0.0, end = 0.003 }} }}",
        min.x, min.y, min.z, max.x, max.y, max.z, centre.x, centre.y, centre.z
    ));
    let corners_at = |t: f64| -> [V; 8] {
        let a = angle * (t / 0.003).min(1.0);
        let (s, c) = (f64::sin(a), f64::cos(a));
        std::array::from_fn(|k| {
            let p = V::new(
                if k & 1 == 0 { min.x } else { max.x },
                if k & 2 == 0 { min.y } else { max.y },
                if k & 4 == 0 { min.z } else { max.z },
            ) - centre;
            // Rotation about +y by a: x' = c x + s z, z' = -s x + c z.
            centre + V::new(c * p.x + s * p.z, p.y, -s * p.x + c * p.z)
        })
    };
    let mut worst = 0;
    let end = run(&model, 2e-3, 3, |st| {
        let n = crossings(&st.q, &mesh.triangles, &corners_at(st.time));
        worst = worst.max(n);
        assert_eq!(n, 0, "t = {} s: the sheet crosses the paddle", st.time);
    });
    let st = end.expect("the sheet is pushed: the run completes");
    let top = corners_at(1.0).iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
    let highest = st.q.chunks(3).map(|p| p[2]).fold(f64::NEG_INFINITY, f64::max);
    println!("paddle top {top} m, sheet's highest node {highest} m, crossings {worst}");
    assert!(top > 0.02 && highest > 0.0, "the paddle lifted the sheet: top {top} m, sheet {highest} m");
}

/// Sheet triangles of `q` meeting either triangle of the rectangle `center +- a +- b`
/// (exact predicates, [`lamina::testing::triangles_intersect`]).
fn rectangle_crossings(q: &[f64], triangles: &[[usize; 3]], center: V, a: V, b: V) -> usize {
    let x = |n: usize| V::new(q[3 * n], q[3 * n + 1], q[3 * n + 2]);
    let c = [center - a - b, center + a - b, center + a + b, center - a + b];
    let plate = [[c[0], c[1], c[2]], [c[0], c[2], c[3]]];
    triangles
        .iter()
        .map(|t| {
            let p = t.map(x);
            plate
                .iter()
                .filter(|f| lamina::testing::triangles_intersect([&p[0], &p[1], &p[2]], [&f[0], &f[1], &f[2]]))
                .count()
        })
        .sum()
}

/// Shape `rectangle` (issue 22 item 9: a new shape is one file): a 4 x 4 mm plate of no
/// thickness, smaller than the drum's 1 cm cells, centred under a cell's middle 1 cm below
/// the drum and driven up by 3 cm at 10 m/s (2 cm per 2 ms step). Nodes alone would let it
/// pass between them; held as its exact primitives, no sheet triangle ever meets it (exact
/// triangle-triangle test at every accepted state), the sheet ends lifted above the plate's
/// final height and at least the offset h/2 from its centre (measured 1.9e-3 m).
#[test]
fn a_small_rectangle_pushes_a_drum_mid_cell_and_never_passes_through() {
    let (z0, lift, half) = (-0.01, 0.03, 2e-3);
    let (model, mesh) = drum(&format!(
        "shape = {{ kind = \"rectangle\", center = [0.005, 0.005, {z0}], axes = [[{half}, 0.0, 0.0], [0.0, {half}, 0.0]] }}\n\
         motion = {{ translation = [0.0, 0.0, {lift}], profile = {{ kind = \"ramp\", start = 0.0, end = 0.003 }} }}"
    ));
    let (a, b) = (V::new(half, 0.0, 0.0), V::new(0.0, half, 0.0));
    let mut worst = 0;
    let end = run(&model, 2e-3, 3, |s| {
        let c = V::new(0.005, 0.005, z0 + lift * (s.time / 0.003).min(1.0));
        let n = rectangle_crossings(&s.q, &mesh.triangles, c, a, b);
        worst = worst.max(n);
        assert_eq!(n, 0, "t = {} s: the sheet meets the rectangle", s.time);
    });
    let st = end.expect("the sheet is pushed: the run completes");
    let above = triangle_distance(&st.q, &mesh.triangles, V::new(0.005, 0.005, z0 + lift));
    println!("sheet {above} m from the rectangle's centre at the end; crossings {worst}");
    assert!(above > 0.5 * H, "the sheet ends {above} m from the plate's centre (offset h/2 = {} m)", 0.5 * H);
    let top = (0..mesh.n_nodes()).map(|i| st.q[3 * i + 2]).fold(f64::NEG_INFINITY, f64::max);
    assert!(top > z0 + lift, "the rectangle lifted the sheet: highest node {top} m");
}

/// A half-space cannot turn (a plane turning about an axis sweeps infinitely fast far from
/// it); the message names the shapes that can. A rectangle turns.
#[test]
fn only_bounded_planes_turn() {
    let spec = |shape: &str| -> TermSpec {
        toml::from_str(&format!(
            "kind = \"obstacle\"\nshape = {shape}\n\
             motion = {{ translation = [0.0, 0.0, 0.0], rotation = {{ axis = [0.0, 1.0, 0.0], angle = 1.0 }} }}"
        ))
        .unwrap()
    };
    let build = |shape: &str| {
        Model::builder(sheet(3, 0.1, 0.05), Material::new(1e5, H))
            .term(TermSpec::new("stretch"))
            .term(spec(shape))
            .mass(MassSpec::Density(RHO))
            .build()
    };
    let e = build("{ kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }")
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("motion.rotation") && e.contains("rectangle"), "{e}");
    assert!(
        build("{ kind = \"rectangle\", center = [0.0, 0.0, 0.0], axes = [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0]] }")
            .is_ok()
    );
}

/// Issue 22 item 3 with a moving obstacle: the fast sphere above under every dynamic scheme.
/// Implicit midpoint's contact terms saw the sphere where it is at mid-step while the step's
/// end state was accepted at the end time: the sphere passed through the drum in the first
/// step (at t = 2 ms the ray below met the sheet 0 times, no triangle inside the sphere at
/// that frame). Now they are evaluated at the end state and time (`src/time/scheme.rs`,
/// *Contact*) and Newton's first iterate is carried with the sphere up to that time. At
/// every accepted state every triangle stays outside the sphere where it
/// then is (closest-point distance > R + h/2 - 1e-12 m), and the sphere is still below the
/// sheet: the vertical ray up from its centre crosses the sheet's triangles an odd number
/// of times (exact segment-triangle predicates; the sheet with its rim fixed at z = 0
/// separates the sphere's start from the space above it, so an even count means it passed
/// through). (The undamped schemes bounce the sheet off the frictionless sphere: its centre
/// node may end beside and below the sphere's centre, so that is not asserted here.)
#[test]
fn a_fast_sphere_never_passes_through_under_every_scheme() {
    use lamina::time::Scheme;
    let (r, z0, lift) = (5e-3, -0.02, 0.06);
    for scheme in [Scheme::ImplicitEuler, Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2] {
        let (model, mesh) = drum(&format!(
            "shape = {{ kind = \"sphere\", center = [0.0, 0.0, {z0}], radius = {r} }}\n\
             motion = {{ translation = [0.0, 0.0, {lift}], profile = {{ kind = \"ramp\", start = 0.0, end = 0.003 }} }}"
        ));
        let mut worst = f64::INFINITY;
        let mut stepper = Stepper::new(&model, StepSettings { dt: 2e-3, scheme, ..Default::default() }).unwrap();
        let mut st = model.initial_state();
        let result = stepper.run(&model, &mut st, 5, |s, _| {
            let zc = z0 + lift * (s.time / 0.003).min(1.0);
            let d = triangle_distance(&s.q, &mesh.triangles, V::new(0.0, 0.0, zc)) - r - 0.5 * H;
            worst = worst.min(d);
            assert!(d > -1e-12, "{} t = {} s: a triangle {d} m inside the sphere", scheme.name(), s.time);
            let x = |n: usize| V::new(s.q[3 * n], s.q[3 * n + 1], s.q[3 * n + 2]);
            let (from, to) = (V::new(0.0, 0.0, zc), V::new(0.0, 0.0, zc + 1.0));
            let hits = mesh
                .triangles
                .iter()
                .filter(|t| lamina::testing::segment_meets_triangle(&from, &to, [&x(t[0]), &x(t[1]), &x(t[2])]))
                .count();
            assert!(
                hits % 2 == 1,
                "{} t = {} s: the ray up from the sphere meets the sheet {hits} times",
                scheme.name(),
                s.time
            );
        });
        println!("{}: smallest triangle gap {worst} m, {:?}", scheme.name(), result.as_ref().map(|r| r.steps));
        result.unwrap_or_else(|e| panic!("{}: {e}", scheme.name()));
    }
}
