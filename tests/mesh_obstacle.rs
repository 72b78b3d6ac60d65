//! Triangle-mesh obstacles (kind `obstacle`, `shape = { kind = "mesh", file = .. }`,
//! src/contact/mesh_obstacle.rs): a plate on a 2-triangle ground, a sheet draped over a
//! pyramid whose apex lies between the sheet's nodes, a sheet pushed by a moving prism's
//! edge. Every accepted state of every run is checked independently of the term: no sheet
//! triangle intersects an obstacle triangle (tests/common), the smallest triangle-triangle
//! distance minus the offset (brute force over all pairs) is > 0, the energy is finite.

mod common;
use common::{V, sheet, triangles_intersect};

use lamina::contact::distance::{point_triangle_squared, segment_segment_squared};
use lamina::energy::{ElasticTerm, TermSpec};
use lamina::mesh::{TriMesh, generate};
use lamina::model::{MassSpec, Material, Model, State};
use lamina::solve::NewtonSettings;
use lamina::time::{StepSettings, Stepper};
use std::path::{Path, PathBuf};

const H: f64 = 1e-3; // thickness (m): the default offset is H/2
const RHO: f64 = 1000.0; // kg/m^3
const G: f64 = 9.81; // m/s^2

/// A rigid triangle mesh (m) and its OBJ file.
struct Obstacle {
    v: Vec<V>,
    t: Vec<[usize; 3]>,
    file: PathBuf,
}

impl Obstacle {
    fn new(dir: &Path, name: &str, v: Vec<[f64; 3]>, t: Vec<[usize; 3]>) -> Self {
        let mut text = String::from("# test obstacle\n");
        for p in &v {
            text += &format!("v {:e} {:e} {:e}\n", p[0], p[1], p[2]);
        }
        for f in &t {
            text += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        let file = dir.join(name);
        std::fs::write(&file, text).unwrap();
        Self { v: v.into_iter().map(V::from).collect(), t, file }
    }

    fn spec(&self, extra: &str) -> TermSpec {
        toml::from_str(&format!(
            "kind = \"obstacle\"\nshape = {{ kind = \"mesh\", file = {:?} }}\n{extra}",
            self.file.to_str().unwrap()
        ))
        .unwrap()
    }

    /// Triangle `k` shifted by `s` (m).
    fn triangle(&self, k: usize, s: V) -> [V; 3] {
        self.t[k].map(|i| self.v[i] + s)
    }
}

/// The smallest distance (m) between two triangles: the minimum over their 6
/// point-triangle and 9 edge-edge distances (exact for non-intersecting triangles).
fn triangle_distance(a: &[V; 3], b: &[V; 3]) -> f64 {
    let mut d2 = f64::INFINITY;
    for k in 0..3 {
        d2 = d2.min(point_triangle_squared(&a[k], [&b[0], &b[1], &b[2]]));
        d2 = d2.min(point_triangle_squared(&b[k], [&a[0], &a[1], &a[2]]));
        for l in 0..3 {
            let (ea, eb) = ([&a[k], &a[(k + 1) % 3]], [&b[l], &b[(l + 1) % 3]]);
            d2 = d2.min(segment_segment_squared(ea, eb));
        }
    }
    d2.sqrt()
}

/// At sheet positions `q` (triangles `tris`) against `obs` shifted by `s`: the number of
/// intersecting sheet-obstacle triangle pairs and the smallest gap (distance - H/2, m).
fn inspect(q: &[f64], tris: &[[usize; 3]], obs: &Obstacle, s: V) -> (usize, f64) {
    let x = |n: usize| V::new(q[3 * n], q[3 * n + 1], q[3 * n + 2]);
    let (mut crossings, mut gap) = (0, f64::INFINITY);
    for t in tris {
        let a = t.map(x);
        for k in 0..obs.t.len() {
            let b = obs.triangle(k, s);
            if triangles_intersect([&a[0], &a[1], &a[2]], [&b[0], &b[1], &b[2]]) {
                crossings += 1;
            }
            gap = gap.min(triangle_distance(&a, &b) - 0.5 * H);
        }
    }
    (crossings, gap)
}

fn model(mesh: TriMesh, youngs: f64, obstacles: &[TermSpec], gravity: [f64; 3]) -> Model {
    let mut b =
        Model::builder(mesh, Material::new(youngs, H)).term(TermSpec::new("stretch")).term(TermSpec::new("bend"));
    for o in obstacles {
        b = b.term(o.clone());
    }
    b.mass(MassSpec::Density(RHO)).gravity(gravity).build().unwrap()
}

fn term<'a>(model: &'a Model, name: &str) -> &'a dyn ElasticTerm {
    model.terms().iter().find(|t| t.name() == name).unwrap().as_ref()
}

fn newton() -> NewtonSettings {
    NewtonSettings { rtol: 1e-12, ..Default::default() }
}

/// Runs `steps` steps; `each` sees every accepted state. Returns the final state and the
/// number of Newton updates a collision query shortened.
fn run(model: &Model, settings: StepSettings, steps: usize, mut each: impl FnMut(&State)) -> (State, usize) {
    let mut stepper = Stepper::new(model, settings).unwrap();
    let mut st = model.initial_state();
    let mut limited = 0;
    stepper
        .run(model, &mut st, steps, |s, stats| {
            limited += stats.newton.limited_steps;
            assert!(model.elastic_energy(&s.q).is_finite(), "step {}: energy not finite", s.step);
            each(s);
        })
        .unwrap();
    (st, limited)
}

/// The z-sum of a term's forces (N) at `q`.
fn force(t: &dyn ElasticTerm, q: &[f64], c: usize) -> f64 {
    let mut grad = vec![0.0; q.len()];
    t.add_gradient(q, &mut grad).unwrap();
    -grad.chunks(3).map(|g| g[c]).sum::<f64>()
}

/// A 4 cm plate (5 x 5 nodes, Y = 1e7 Pa, h = 1 mm) released 1.5 mm above a ground plane
/// given as a 2-triangle OBJ (implicit Euler, dt = 2 ms, damping 40 1/s, 0.6 s; the drop of
/// tests/contact_obstacle.rs):
/// - the ground's diagonal far from the plate (every node over one triangle's interior,
///   no obstacle edge or vertex within d_hat): the node-face distance is the plane's, so
///   the run is the half-space obstacle's to the solver's tolerance (asserted 1e-9 m);
/// - the plate centred on the diagonal (nodes exactly over it, held by both triangles and
///   by edge-edge pairs): still at rest with contact = weight.
///
/// Both: contact forces sum to the weight within 1e-6 relative, the smallest gap ends in
/// (0, d_hat), no crossing and every gap > 0 at every accepted state.
#[test]
fn a_plate_dropped_on_a_two_triangle_ground_rests_as_on_the_half_space() {
    let dir = tempfile::tempdir().unwrap();
    let plate = || sheet(5, 0.04, 0.5 * H + 1.5e-3);
    let settings = StepSettings { dt: 2e-3, damping: 40.0, newton: newton(), ..Default::default() };
    let d_hat = 1e-3 * 0.04 * 2f64.sqrt(); // the default: 1e-3 x the plate's box diagonal
    let half = spec_half_space();
    let mh = model(plate(), 1e7, &[half], [0.0, 0.0, -G]);
    let (sh, _) = run(&mh, settings, 300, |_| {});
    let tris = plate().triangles;
    let weight: f64 = mh.masses().iter().sum::<f64>() * G;
    for (name, v, t) in [
        (
            "interior",
            vec![[-0.1, -0.1, 0.0], [0.3, -0.1, 0.0], [0.3, 0.3, 0.0], [-0.1, 0.3, 0.0]],
            vec![[0, 1, 3], [1, 2, 3]],
        ),
        (
            "diagonal",
            vec![[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]],
            vec![[0, 1, 2], [0, 2, 3]],
        ),
    ] {
        let ground = Obstacle::new(dir.path(), &format!("{name}.obj"), v, t);
        let m = model(plate(), 1e7, &[ground.spec("")], [0.0, 0.0, -G]);
        let mut smallest = f64::INFINITY;
        let (st, limited) = run(&m, settings, 300, |s| {
            let (crossings, gap) = inspect(&s.q, &tris, &ground, V::zeros());
            assert!(crossings == 0 && gap > 0.0, "{name}, step {}: {crossings} crossings, gap {gap} m", s.step);
            smallest = smallest.min(gap);
        });
        let contact = force(term(&m, "obstacle"), &st.q, 2);
        let (_, end_gap) = inspect(&st.q, &tris, &ground, V::zeros());
        let off = st.q.iter().zip(&sh.q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        println!(
            "{name}: contact {contact} N, weight {weight} N (rel {:e}), end gap {end_gap} m (d_hat {d_hat}), \
             smallest {smallest} m, {limited} limited updates, max |q - q_half_space| = {off:e} m",
            contact / weight - 1.0
        );
        assert!(limited > 0, "the landing exercises the collision query");
        assert!((contact / weight - 1.0).abs() < 1e-6, "{name}: contact {contact} N vs weight {weight} N");
        assert!(end_gap > 0.0 && end_gap < d_hat, "{name}: gap {end_gap} m, d_hat {d_hat} m");
        if name == "interior" {
            assert!(off < 1e-9, "interior: off the half-space run by {off} m");
        }
        // The frame fields: contact_force sums to the contact force, and the smallest
        // min_gap is the smallest triangle-triangle gap.
        let fields = term(&m, "obstacle").output_fields(&st.q, &tris);
        assert_eq!(fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(), ["contact_force", "min_gap"]);
        let fz: f64 = fields[0].values.chunks(3).map(|f| f[2]).sum();
        let min_gap = fields[1].values.iter().copied().fold(f64::INFINITY, f64::min);
        assert!((fz / contact - 1.0).abs() < 1e-12, "{name}: field {fz} N vs {contact} N");
        assert!((min_gap - end_gap).abs() < 1e-15, "{name}: min_gap {min_gap} m vs {end_gap} m");
    }
}

fn spec_half_space() -> TermSpec {
    toml::from_str(
        "kind = \"obstacle\"\nshape = { kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }",
    )
    .unwrap()
}

/// A square pyramid, apex (0, 0, 0), base z = -3 cm of half-width 3 cm, closed (6 faces).
fn pyramid(dir: &Path) -> Obstacle {
    let (a, h) = (0.03, 0.03);
    Obstacle::new(
        dir,
        "pyramid.obj",
        vec![[0.0, 0.0, 0.0], [-a, -a, -h], [a, -a, -h], [a, a, -h], [-a, a, -h]],
        vec![[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [1, 3, 2], [1, 4, 3]],
    )
}

/// A soft 10 cm sheet (10 x 10 nodes, Y = 1e4 Pa, h = 1 mm) released 2 mm above the apex
/// of a pyramid (OBJ, 6 faces), the apex under the middle of a sheet cell, 1.1 cm from the
/// nearest nodes: a node-only contact would let it through. Implicit Euler, dt = 2 ms,
/// damping 20 1/s, 0.6 s. At every accepted state no sheet triangle meets a pyramid
/// triangle and every gap is > 0; at the end the sheet hangs around the apex: the
/// triangles over it are above it (gap > 0 holds them) while nodes lie at least 5 mm
/// below it.
#[test]
fn a_sheet_draped_over_a_pyramid_never_intersects_it() {
    let dir = tempfile::tempdir().unwrap();
    let p = pyramid(dir.path());
    let mesh = sheet(10, 0.1, 0.5 * H + 2e-3);
    let tris = mesh.triangles.clone();
    let m = model(mesh, 1e4, &[p.spec("")], [0.0, 0.0, -G]);
    let settings = StepSettings { dt: 2e-3, damping: 20.0, newton: newton(), ..Default::default() };
    let mut smallest = f64::INFINITY;
    let (st, limited) = run(&m, settings, 300, |s| {
        let (crossings, gap) = inspect(&s.q, &tris, &p, V::zeros());
        assert!(crossings == 0 && gap > 0.0, "step {}: {crossings} crossings, gap {gap} m", s.step);
        smallest = smallest.min(gap);
    });
    let lowest = st.q.chunks(3).map(|x| x[2]).fold(f64::INFINITY, f64::min);
    let nearest_node = st.q.chunks(3).map(|x| (x[0] * x[0] + x[1] * x[1]).sqrt()).fold(f64::INFINITY, f64::min);
    println!(
        "smallest gap {smallest} m, lowest node z {lowest} m, nearest node {nearest_node} m off the apex axis, \
         {limited} limited updates"
    );
    assert!(lowest < -5e-3, "the sheet drapes below the apex: lowest node at z = {lowest} m");
    assert!(nearest_node > 5e-3, "the apex is between nodes: nearest at {nearest_node} m");
}

/// A free plate (3 x 2 nodes, 2 cm x 2 cm, no gravity, damping c = 40 1/s) pushed at
/// the middle of its edge by the vertical edge of a diamond prism (OBJ, closed, 8 faces)
/// that moves at v = 1 cm/s (ramp translation): no node is at the contact, only the
/// edge-edge barriers hold it. At every accepted state no triangle pair intersects and
/// every gap > 0; after 0.5 s (20 time constants 1/c) the plate moves with the prism and
/// the contact force balances the damping of the whole plate, c M v (implicit Euler is
/// exact for a steady motion), within 1e-4 relative.
#[test]
fn a_moving_prism_pushes_a_plate_by_its_edge_without_crossing() {
    let dir = tempfile::tempdir().unwrap();
    let (a, hz, v, t_end) = (5e-3, 5e-3, 1e-2, 0.5);
    let x_edge = -0.01 - 1e-3; // the prism's leading edge, 1 mm behind the plate
    let c = [x_edge - a, 0.0];
    let verts: Vec<[f64; 3]> = [-hz, hz]
        .iter()
        .flat_map(|&z| [[c[0] + a, c[1], z], [c[0], c[1] + a, z], [c[0] - a, c[1], z], [c[0], c[1] - a, z]])
        .collect();
    // Bottom 0-3, top 4-7; sides (k, k+1) quads.
    let mut faces = vec![[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7]];
    for k in 0..4 {
        let (i, j) = (k, (k + 1) % 4);
        faces.push([i, j, j + 4]);
        faces.push([i, j + 4, i + 4]);
    }
    let prism = Obstacle::new(dir.path(), "prism.obj", verts, faces);
    let motion = format!(
        "name = \"pusher\"\nd_hat = 1e-4\nmotion = {{ translation = [{}, 0.0, 0.0], profile = {{ kind = \"ramp\", start = 0.0, end = 1.0 }} }}",
        v
    );
    let mut mesh = generate::rectangle(3, 2, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
    for x in &mut mesh.positions {
        x.x -= 0.01;
        x.y -= 0.01;
    }
    let tris = mesh.triangles.clone();
    let m = model(mesh, 1e7, &[prism.spec(&motion)], [0.0; 3]);
    let dt = 1e-3;
    let settings = StepSettings { dt, damping: 40.0, newton: newton(), ..Default::default() };
    let steps = (t_end / dt).round() as usize;
    let mut smallest = f64::INFINITY;
    let (st, limited) = run(&m, settings, steps, |s| {
        let shift = V::new(v * s.time, 0.0, 0.0);
        let (crossings, gap) = inspect(&s.q, &tris, &prism, shift);
        assert!(crossings == 0 && gap > 0.0, "step {}: {crossings} crossings, gap {gap} m", s.step);
        smallest = smallest.min(gap);
    });
    let mass: f64 = m.masses().iter().sum();
    let fx = force(term(&m, "pusher"), &st.q, 0);
    let vx = st.v.chunks(3).map(|w| w[0]).sum::<f64>() / 6.0;
    let moved = st.q.chunks(3).map(|x| x[0]).fold(f64::INFINITY, f64::min) + 0.01;
    let (_, end_gap) = inspect(&st.q, &tris, &prism, V::new(v * st.time, 0.0, 0.0));
    println!(
        "contact fx {fx} N, c M v {} N (rel {:e}), mean vx {vx} m/s, plate moved {moved} m, end gap {end_gap} m, \
         smallest {smallest} m, {limited} limited updates",
        40.0 * mass * v,
        fx / (40.0 * mass * v) - 1.0
    );
    assert!((fx / (40.0 * mass * v) - 1.0).abs() < 1e-4, "contact {fx} N vs c M v {} N", 40.0 * mass * v);
    assert!(end_gap > 0.0 && end_gap < 1e-4, "end gap {end_gap} m");
}

/// Bad input is a located error: a missing file, an OBJ without faces, a degenerate
/// triangle (its line), a sheet starting through the obstacle (naming the primitives), a
/// sheet inside a closed obstacle, friction on a mesh.
#[test]
fn bad_mesh_obstacles_are_located_errors() {
    let dir = tempfile::tempdir().unwrap();
    let build = |spec: TermSpec, z: f64| {
        Model::builder(sheet(3, 0.02, z), Material::new(1e7, H))
            .term(TermSpec::new("stretch"))
            .term(spec)
            .mass(MassSpec::Density(RHO))
            .build()
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let spec = |file: &str, extra: &str| -> TermSpec {
        toml::from_str(&format!("kind = \"obstacle\"\nshape = {{ kind = \"mesh\", file = {file:?} }}\n{extra}"))
            .unwrap()
    };
    let missing = dir.path().join("missing.obj");
    let e = build(spec(missing.to_str().unwrap(), ""), 0.01);
    assert!(e.contains("term 1 (obstacle): shape.file:") && e.contains("missing.obj"), "{e}");
    let faceless = dir.path().join("faceless.obj");
    std::fs::write(&faceless, "v 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap();
    let e = build(spec(faceless.to_str().unwrap(), ""), 0.01);
    assert!(e.contains("faceless.obj") && e.contains("0 triangles"), "{e}");
    let flat = dir.path().join("flat.obj");
    std::fs::write(&flat, "v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 4\nf 1 2 3\n").unwrap();
    let e = build(spec(flat.to_str().unwrap(), ""), 0.01);
    assert!(e.contains("flat.obj:6") && e.contains("degenerate"), "{e}");
    // A thin spike whose apex is 2 mm above the sheet, through a sheet triangle's interior
    // (no primitive pair within the offset: only the crossing test sees it).
    let spike = Obstacle::new(
        dir.path(),
        "spike.obj",
        vec![[0.003, 0.001, 0.002], [0.002, 0.0, -0.01], [0.004, 0.0, -0.01], [0.003, 0.002, -0.01]],
        vec![[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]],
    );
    let e = build(spec(spike.file.to_str().unwrap(), ""), 0.0);
    assert!(e.contains("term 1 (obstacle): obstacle edge (1,") && e.contains("crossing"), "{e}");
    let p = pyramid(dir.path());
    let file = p.file.to_str().unwrap();
    // Just touching: within the offset h/2 of the apex.
    let e = build(spec(file, ""), 2e-4);
    assert!(e.contains("gap (m) of") && e.contains("is invalid: expected > 0"), "{e}");
    // A small sheet entirely inside the pyramid.
    let e = build(spec(file, "d_hat = 1e-5"), -0.02);
    assert!(e.contains("winding number of sheet node 0") && e.contains("is invalid: expected 0"), "{e}");
    // Mesh obstacles have friction (issue 22 item 5); a negative coefficient is refused.
    let e = build(spec(file, "friction = -0.3"), 0.01);
    assert!(e.contains("friction (mu) = -0.3 is invalid"), "{e}");
    let e = build(spec(file, "sideways = 1"), 0.01);
    assert!(e.contains("unknown field `sideways`"), "{e}");
}
