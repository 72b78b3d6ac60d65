//! Obstacles (kind `obstacle`, src/contact/obstacle.rs): a plate dropped on the ground, a
//! sheet draped over a sphere, a plate on a slope with friction, and a ground that moves.
//! Every accepted state of every run is checked: every node's gap to the obstacle > 0 and
//! the energy finite.

mod common;
use common::{V, sheet, triangle_distance};
use lamina::energy::{ElasticTerm, TermSpec};
use lamina::mesh::TriMesh;
use lamina::model::{MassSpec, Material, Model, State};
use lamina::solve::NewtonSettings;
use lamina::time::{StepSettings, Stepper};

const H: f64 = 1e-3; // thickness (m): the default offset is H/2
const RHO: f64 = 1000.0; // kg/m^3
const G: f64 = 9.81; // m/s^2

fn spec(toml_text: &str) -> TermSpec {
    toml::from_str(&format!("kind = \"obstacle\"\n{toml_text}")).unwrap()
}

fn model(mesh: TriMesh, youngs: f64, obstacle: TermSpec, gravity: [f64; 3]) -> Model {
    Model::builder(mesh, Material::new(youngs, H))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .term(obstacle)
        .mass(MassSpec::Density(RHO))
        .gravity(gravity)
        .build()
        .unwrap()
}

fn obstacle_term(model: &Model) -> &dyn ElasticTerm {
    model.terms().iter().find(|t| t.name() == "obstacle").unwrap().as_ref()
}

/// Runs `steps` steps, checking every accepted state with `gap` (the smallest gap, m):
/// positive, energy finite. Returns the final state, the smallest gap seen over the run
/// and the number of Newton updates the collision query shortened.
fn run(model: &Model, settings: StepSettings, steps: usize, gap: impl Fn(&State) -> f64) -> (State, f64, usize) {
    let mut stepper = Stepper::new(model, settings).unwrap();
    let mut st = model.initial_state();
    let mut smallest = f64::INFINITY;
    let mut limited = 0;
    stepper
        .run(model, &mut st, steps, |s, stats| {
            limited += stats.newton.limited_steps;
            let g = gap(s);
            let e = model.elastic_energy(&s.q);
            assert!(g > 0.0, "step {}: a node at gap {g} m", s.step);
            assert!(e.is_finite(), "step {}: energy {e}", s.step);
            smallest = smallest.min(g);
        })
        .unwrap();
    (st, smallest, limited)
}

fn newton() -> NewtonSettings {
    NewtonSettings { rtol: 1e-12, ..Default::default() }
}

/// A 4 cm plate (5 x 5 nodes, Y = 1e7 Pa, h = 1 mm) released 1.5 mm above the ground
/// (its surface, offset h/2) falls, lands flat and comes to rest (implicit Euler, dt = 2 ms,
/// damping 40 1/s, 0.6 s): the contact forces balance the weight, sum within 1e-6
/// relative, every node's gap stays > 0 at every accepted state and ends in (0, d_hat).
#[test]
fn a_plate_dropped_on_the_ground_rests_on_it() {
    let ground = spec("shape = { kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }");
    let m = model(sheet(5, 0.04, 0.5 * H + 1.5e-3), 1e7, ground, [0.0, 0.0, -G]);
    let gap = |s: &State| s.q.chunks(3).map(|x| x[2] - 0.5 * H).fold(f64::INFINITY, f64::min);
    let settings = StepSettings { dt: 2e-3, damping: 40.0, newton: newton(), ..Default::default() };
    let (st, smallest, limited) = run(&m, settings, 300, gap);
    let mut grad = vec![0.0; st.q.len()];
    obstacle_term(&m).add_gradient(&st.q, &mut grad).unwrap();
    let contact: f64 = -grad.chunks(3).map(|g| g[2]).sum::<f64>();
    let weight: f64 = m.masses().iter().sum::<f64>() * G;
    // d_hat default: 1e-3 x the bounding-box diagonal (0.04 sqrt 2 m).
    let d_hat = 1e-3 * 0.04 * 2f64.sqrt();
    let end_gap = gap(&st);
    println!(
        "contact {contact} N, weight {weight} N, gap {end_gap} m (d_hat {d_hat}), smallest {smallest} m, {limited} limited updates"
    );
    assert!(limited > 0, "the landing exercises the collision query");
    assert!((contact / weight - 1.0).abs() < 1e-6, "contact {contact} N vs weight {weight} N");
    assert!(end_gap > 0.0 && end_gap < d_hat, "gap {end_gap} m, d_hat {d_hat} m");
}

/// Issue 22 item 3: the same drop under every dynamic scheme. Implicit midpoint's unknown
/// is the midpoint y and its step ends at 2 y - q_n; the step limit guarded y only, and
/// the run accepted end states below the ground, then failed at step 10 with a negative gap.
/// Now every accepted state of every scheme has every node's gap > 0 (the half-space holds
/// a triangle iff it holds its nodes) and finite energy, over the landing and the rest.
#[test]
fn a_plate_dropped_on_the_ground_stays_clear_under_every_scheme() {
    use lamina::time::Scheme;
    let ground = spec("shape = { kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }");
    let m = model(sheet(5, 0.04, 0.5 * H + 1.5e-3), 1e7, ground, [0.0, 0.0, -G]);
    let gap = |s: &State| s.q.chunks(3).map(|x| x[2] - 0.5 * H).fold(f64::INFINITY, f64::min);
    for scheme in [Scheme::ImplicitEuler, Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2] {
        let settings = StepSettings { dt: 2e-3, damping: 40.0, scheme, newton: newton(), ..Default::default() };
        let (st, smallest, limited) = run(&m, settings, 150, gap);
        println!("{}: smallest gap {smallest} m, {limited} limited updates", scheme.name());
        assert!(limited > 0, "{}: the landing exercises the collision query", scheme.name());
        assert!(st.step == 150 && smallest > 0.0, "{}", scheme.name());
    }
}

/// A 10 cm square sheet (11 x 11 nodes, Y = 1e4 Pa, h = 1 mm) released 2 mm above a
/// sphere of radius 3 cm (friction mu = 0.5: a frictionless sphere lets it slide off)
/// drapes over it (implicit Euler, dt = 2 ms, damping 20 1/s, 0.8 s):
/// no point of any triangle ever reaches the sphere's surface (the exact closest-point
/// distance of every triangle to the centre, minus R + h/2, > 0; issue 22 item 1: the
/// node barriers held the nodes only) at any accepted state, the energy stays finite, the
/// corners hang below the sphere's equator and the sheet has settled (every node slower
/// than 1 cm/s).
#[test]
fn a_sheet_drapes_over_a_sphere_without_penetrating() {
    let r = 0.03;
    let sphere = spec("shape = { kind = \"sphere\", center = [0.0, 0.0, 0.0], radius = 0.03 }\nfriction = 0.5");
    let m = model(sheet(11, 0.1, r + 0.5 * H + 2e-3), 1e4, sphere, [0.0, 0.0, -G]);
    let triangles = m.mesh().triangles.clone();
    let gap = |s: &State| triangle_distance(&s.q, &triangles, V::zeros()) - r - 0.5 * H;
    let settings = StepSettings { dt: 2e-3, damping: 20.0, newton: newton(), ..Default::default() };
    let (st, smallest, limited) = run(&m, settings, 400, gap);
    let corner_z = st.q[2]; // node 0: a corner
    let speed = st.v.chunks(3).map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).fold(0.0, f64::max);
    println!("smallest gap {smallest} m, corner z {corner_z} m, fastest node {speed} m/s, {limited} limited updates");
    assert!(smallest > 0.0 && speed < 1e-2, "smallest gap {smallest} m, fastest node {speed} m/s");
    assert!(corner_z < 0.0, "the corner hangs below the sphere's equator: z = {corner_z} m");
}

/// A 2 cm plate (3 x 3 nodes, Y = 1e7 Pa) on the ground with gravity tilted by theta
/// (a slope of angle theta), friction mu = 0.5, eps_v = 1e-4 m/s, implicit Euler dt = 1 ms:
/// - tan theta = 0.7 > mu: it slides with the acceleration g (sin - mu cos) within 2 %
///   (measured over 0.1 .. 0.2 s);
/// - tan theta = 0.3 < mu: it sticks: it creeps at the smoothed model's speed
///   eps_v (1 - sqrt(1 - tan theta / mu)) (where mu lambda f1(v / eps_v) balances the
///   weight's tangential part) within 2 %, below eps_v.
#[test]
fn a_plate_on_a_slope_sticks_below_mu_and_slides_above() {
    let (mu, eps_v) = (0.5, 1e-4);
    let d_hat = 1e-4;
    for tan in [0.7, 0.3] {
        let theta: f64 = f64::atan(tan);
        let ground = spec(&format!(
            "shape = {{ kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }}\n\
             d_hat = {d_hat}\nfriction = {mu}\nfriction_velocity = {eps_v}"
        ));
        let g = [G * theta.sin(), 0.0, -G * theta.cos()];
        let m = model(sheet(3, 0.02, 0.5 * H + 0.7 * d_hat), 1e7, ground, g);
        let gap = |s: &State| s.q.chunks(3).map(|x| x[2] - 0.5 * H).fold(f64::INFINITY, f64::min);
        let dt = 1e-3;
        let settings = StepSettings { dt, newton: newton(), ..Default::default() };
        let mut stepper = Stepper::new(&m, settings).unwrap();
        let mut st = m.initial_state();
        let mean_vx = |s: &State| s.v.chunks(3).map(|v| v[0]).sum::<f64>() / 9.0;
        let mut v = Vec::new();
        stepper
            .run(&m, &mut st, 200, |s, _| {
                assert!(gap(s) > 0.0 && m.elastic_energy(&s.q).is_finite());
                v.push(mean_vx(s));
            })
            .unwrap();
        if tan > mu {
            let a = (v[199] - v[99]) / (100.0 * dt);
            let want = G * (theta.sin() - mu * theta.cos());
            println!("slide: a = {a} m/s^2, expected {want}");
            assert!((a / want - 1.0).abs() < 0.02, "a = {a} m/s^2, expected {want}");
        } else {
            let creep = eps_v * (1.0 - (1.0 - tan / mu).sqrt());
            println!("stick: v = {} m/s, expected creep {creep}", v[199]);
            assert!((v[199] / creep - 1.0).abs() < 0.02 && v[199] < eps_v, "v = {} m/s, creep {creep}", v[199]);
        }
    }
}

/// A start inside the obstacle is refused when the model is built, naming the node.
#[test]
fn a_sheet_starting_inside_an_obstacle_is_an_error() {
    let ground = spec("shape = { kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }");
    let mut mesh = sheet(3, 0.02, 1e-3);
    mesh.positions[4].z = 2e-4; // below the surface offset h/2
    let e = Model::builder(mesh, Material::new(1e7, H))
        .term(TermSpec::new("stretch"))
        .term(ground)
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("gap (m) of node 4") && e.contains("= -0.0003"), "{e}");
}

/// A ground that rises by 2 mm (a ramp from 0.1 s to 0.3 s, `motion`) lifts the plate
/// resting on it (3 x 3 nodes, d_hat = 1e-4 m, implicit Euler, dt = 1 ms, damping 40 1/s,
/// 0.5 s): every node's gap to the moving ground stays > 0 at every accepted state, and the
/// plate ends at rest on the raised ground with every gap in (0, d_hat).
#[test]
fn a_moving_ground_lifts_the_plate() {
    let d_hat = 1e-4;
    let ground = spec(&format!(
        "shape = {{ kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }}\nd_hat = {d_hat}\n\
         motion = {{ translation = [0.0, 0.0, 2e-3], profile = {{ kind = \"ramp\", start = 0.1, end = 0.3 }} }}"
    ));
    let m = model(sheet(3, 0.02, 0.5 * H + 0.7 * d_hat), 1e7, ground, [0.0, 0.0, -G]);
    let lift = |t: f64| 2e-3 * ((t - 0.1) / 0.2).clamp(0.0, 1.0);
    let gaps = |s: &State| -> Vec<f64> { s.q.chunks(3).map(|x| x[2] - 0.5 * H - lift(s.time)).collect() };
    let settings = StepSettings { dt: 1e-3, damping: 40.0, newton: newton(), ..Default::default() };
    let (st, smallest, _) = run(&m, settings, 500, |s| gaps(s).into_iter().fold(f64::INFINITY, f64::min));
    let end = gaps(&st);
    println!("smallest gap {smallest} m, end gaps {end:?}");
    assert!(end.iter().all(|&g| g > 0.0 && g < d_hat), "{end:?}");
}

/// The shipped obstacle scenes are valid, and a scene whose sheet starts inside the
/// obstacle is refused by `lamina check` naming the term's line, the node and its gap.
#[test]
fn obstacle_scenes_check_and_bad_starts_are_located() {
    let check = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_lamina")).arg("check").args(args).output().unwrap();
        (out.status.code(), String::from_utf8_lossy(&out.stderr).to_string())
    };
    for scene in ["scenes/drop_on_ground.toml", "scenes/drape_sphere.toml"] {
        assert_eq!(check(&[scene]).0, Some(0), "{scene}");
    }
    let (code, err) = check(&["scenes/drop_on_ground.toml", "--set", "mesh.translate=[-0.02,-0.02,0.0]"]);
    assert_eq!(code, Some(2));
    // The obstacle's line in the scene (1-based), column 3.
    let text = std::fs::read_to_string("scenes/drop_on_ground.toml").unwrap();
    let line = 1 + text.lines().position(|l| l.trim_start().starts_with("{ kind = \"obstacle\"")).unwrap();
    assert!(
        err.contains(&format!("scenes/drop_on_ground.toml:{line}:3: terms.2: term 2 (obstacle): gap (m) of node 0"))
            && err.contains("= -0.0005 is invalid"),
        "{err}"
    );
}

/// The accepted states (positions, velocities) of `steps` implicit-Euler steps of 1 ms.
fn states_of(m: &Model, steps: usize) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut stepper = Stepper::new(m, StepSettings { dt: 1e-3, newton: newton(), ..Default::default() }).unwrap();
    let mut st = m.initial_state();
    let mut states = Vec::new();
    stepper.run(m, &mut st, steps, |s, _| states.push((s.q.clone(), s.v.clone()))).unwrap();
    states
}

/// The largest differences of positions (m) and velocities (m/s) between two runs.
fn largest_differences(a: &[(Vec<f64>, Vec<f64>)], b: &[(Vec<f64>, Vec<f64>)]) -> (f64, f64) {
    let largest = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    a.iter()
        .zip(b)
        .fold((0.0f64, 0.0f64), |(dq, dv), (a, b)| (dq.max(largest(&a.0, &b.0)), dv.max(largest(&a.1, &b.1))))
}

/// Issue 22 item 5: friction against a mesh obstacle (lagged per pair at its closest point,
/// `src/contact/pair_friction.rs`) is the analytic half-space's (per node) when the mesh is
/// a plane: the slope test above on a plane of two triangles read from an OBJ file (the
/// plate far from their shared diagonal, which is flat and has no pairs) follows the
/// half-space run to 1e-9 of the distance slid, sliding (tan theta = 0.7) and sticking
/// (0.3), over all 200 steps (positions and velocities).
#[test]
fn friction_on_a_mesh_plane_is_the_half_spaces() {
    let (mu, eps_v, d_hat) = (0.5, 1e-4, 1e-4);
    let dir = std::env::temp_dir().join(format!("lamina-mesh-plane-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("plane.obj");
    std::fs::write(&file, "v -0.2 -0.2 0\nv 0.4 -0.2 0\nv 0.4 0.4 0\nv -0.2 0.4 0\nf 1 2 4\nf 2 3 4\n").unwrap();
    let keys = format!("d_hat = {d_hat}\nfriction = {mu}\nfriction_velocity = {eps_v}");
    for tan in [0.7, 0.3] {
        let theta: f64 = f64::atan(tan);
        let g = [G * theta.sin(), 0.0, -G * theta.cos()];
        let mut runs = Vec::new();
        for shape in [
            "shape = { kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }".to_string(),
            format!("shape = {{ kind = \"mesh\", file = \"{}\" }}", file.display()),
        ] {
            let m = model(sheet(3, 0.02, 0.5 * H + 0.7 * d_hat), 1e7, spec(&format!("{shape}\n{keys}")), g);
            runs.push(states_of(&m, 200));
        }
        let slid = (runs[0][199].0[0] - runs[0][0].0[0]).abs().max(1e-6);
        let (dq, dv) = largest_differences(&runs[0], &runs[1]);
        println!("tan {tan}: slid {slid} m, max |dq| {dq} m, max |dv| {dv} m/s");
        assert!(dq < 1e-9 * slid && dv < 1e-9 * slid / 1e-3, "tan {tan}: |dq| {dq} m, |dv| {dv} m/s (slid {slid} m)");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 22 item 3: implicit midpoint and Newmark (beta = 1/4) hold contact forces at
/// their end-state value over the step (`src/time/scheme.rs`, *Contact*), so for the convex
/// barrier the contact's work over a step is at most the drop of its energy: dropped
/// without damping, the plate's total energy (kinetic + stored - work of gravity) never
/// rises above its initial value by more than 1e-9 of the fall's energy m g 1.5 mm (measured
/// 6e-20 J and 9e-20 J, round-off; it may fall: the rule is first order in the contact
/// forces). Every node stays above the ground. Before, with the contact force at the
/// midpoint and in Newmark's kept acceleration, the bouncing plate gained 3.3e-2 J
/// (midpoint, a node 5.7e-15 m off the ground) and 0.48 J (Newmark): 1400x and 20000x the
/// fall's 2.35e-5 J.
#[test]
fn a_plate_dropped_without_damping_never_gains_energy_under_midpoint_and_newmark() {
    use lamina::time::Scheme;
    let ground = spec("shape = { kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }");
    let m = model(sheet(5, 0.04, 0.5 * H + 1.5e-3), 1e7, ground, [0.0, 0.0, -G]);
    let total = |s: &State| {
        let kinetic: f64 = s.v.iter().enumerate().map(|(d, v)| 0.5 * m.masses()[d / 3] * v * v).sum();
        kinetic + m.elastic_energy(&s.q) - m.external_work(&s.q)
    };
    for scheme in [Scheme::ImplicitMidpoint, Scheme::NEWMARK] {
        let settings = StepSettings { dt: 2e-3, scheme, newton: newton(), ..Default::default() };
        let mut stepper = Stepper::new(&m, settings).unwrap();
        let mut st = m.initial_state();
        let e0 = total(&st);
        let (mut highest, mut lowest_gap) = (f64::NEG_INFINITY, f64::INFINITY);
        stepper
            .run(&m, &mut st, 150, |s, _| {
                highest = highest.max(total(s) - e0);
                lowest_gap = lowest_gap.min(s.q.chunks(3).map(|x| x[2] - 0.5 * H).fold(f64::INFINITY, f64::min));
            })
            .unwrap_or_else(|e| panic!("{}: {e}", scheme.name()));
        // The scale: the work of gravity over the 1.5 mm fall to the ground.
        let fall = m.masses().iter().sum::<f64>() * G * 1.5e-3;
        println!(
            "{}: largest energy gain {highest:e} J (fall {fall:e} J), smallest gap {lowest_gap:e} m",
            scheme.name()
        );
        assert!(lowest_gap > 0.0, "{}", scheme.name());
        assert!(highest <= 1e-9 * fall, "{}: energy gain {highest} J", scheme.name());
    }
}

/// The contact rule of implicit midpoint and Newmark keeps a state at rest on contact at
/// rest (`src/time/scheme.rs`, *Contact*: with the contact force held at its end value the
/// fixed point of a step is the static equilibrium, contact force = weight; a rule that
/// kept only Newmark's end-weight gamma of it would need twice the weight). From the static
/// solution of a plate on the ground, 100 undamped steps of each keep every node within
/// 1e-12 m of it and slower than 1e-9 m/s, and the contact force equals the weight within
/// 1e-6 (Newton's tolerance).
#[test]
fn a_plate_at_rest_on_the_ground_stays_at_rest_under_midpoint_and_newmark() {
    use lamina::time::{Scheme, StaticSettings, StaticSolver};
    let ground = spec("shape = { kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }");
    let m = model(sheet(5, 0.04, 0.5 * H + 3e-5), 1e7, ground, [0.0, 0.0, -G]);
    let mut rest = m.initial_positions().to_vec();
    let statics = StaticSettings { newton: newton(), ..Default::default() };
    StaticSolver::new(&m, statics).unwrap().solve(&m, &mut rest).unwrap();
    let weight: f64 = m.masses().iter().sum::<f64>() * G;
    for scheme in [Scheme::ImplicitMidpoint, Scheme::NEWMARK] {
        let settings = StepSettings { dt: 2e-3, scheme, newton: newton(), ..Default::default() };
        let mut stepper = Stepper::new(&m, settings).unwrap();
        let mut st = m.initial_state();
        st.q.clone_from(&rest);
        stepper.run(&m, &mut st, 100, |_, _| {}).unwrap_or_else(|e| panic!("{}: {e}", scheme.name()));
        let moved = st.q.iter().zip(&rest).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let speed = st.v.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let mut grad = vec![0.0; st.q.len()];
        obstacle_term(&m).add_gradient(&st.q, &mut grad).unwrap();
        let contact: f64 = -grad.chunks(3).map(|g| g[2]).sum::<f64>();
        println!(
            "{}: moved {moved:e} m, speed {speed:e} m/s, contact/weight - 1 = {:e}",
            scheme.name(),
            contact / weight - 1.0
        );
        assert!(moved < 1e-12 && speed < 1e-9, "{}: moved {moved} m, speed {speed} m/s", scheme.name());
        assert!((contact / weight - 1.0).abs() < 1e-6, "{}: contact {contact} N, weight {weight} N", scheme.name());
    }
}

/// Issue 22 item 5 on a tilted plane (the test above tilts gravity; here the geometry):
/// the plate of `friction_on_a_mesh_plane_is_the_half_spaces` on an incline of angle theta
/// (the plane through the origin with normal (-sin theta, 0, cos theta), the plate and the
/// plane's two OBJ triangles turned about the y axis by theta, gravity vertical) follows the
/// analytic half-space of that normal to 1e-9 of the distance slid, sliding (tan theta =
/// 0.7) and sticking (0.3), over all 200 steps (positions and velocities): the pair friction's
/// normals, weights and lagged normal forces are the half-space's per node over a triangle's
/// interior whatever the plane's orientation.
#[test]
fn friction_on_an_inclined_mesh_plane_is_the_inclined_half_spaces() {
    let (mu, eps_v, d_hat) = (0.5, 1e-4, 1e-4);
    let dir = std::env::temp_dir().join(format!("lamina-inclined-plane-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let keys = format!("d_hat = {d_hat}\nfriction = {mu}\nfriction_velocity = {eps_v}");
    for tan in [0.7, 0.3] {
        let theta: f64 = f64::atan(tan);
        let (s, c) = theta.sin_cos();
        // (x, y, z) of the flat setting turned about y: the normal (0, 0, 1) goes to (-s, 0, c).
        let turn = |p: V| V::new(c * p.x - s * p.z, p.y, s * p.x + c * p.z);
        let file = dir.join(format!("plane-{tan}.obj"));
        let corners = [[-0.2, -0.2], [0.4, -0.2], [0.4, 0.4], [-0.2, 0.4]].map(|[x, y]| turn(V::new(x, y, 0.0)));
        let obj: String = corners.iter().map(|p| format!("v {} {} {}\n", p.x, p.y, p.z)).collect();
        std::fs::write(&file, obj + "f 1 2 4\nf 2 3 4\n").unwrap();
        let mut runs = Vec::new();
        for shape in [
            format!("shape = {{ kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [{}, 0.0, {c}] }}", -s),
            format!("shape = {{ kind = \"mesh\", file = \"{}\" }}", file.display()),
        ] {
            let mut plate = sheet(3, 0.02, 0.5 * H + 0.7 * d_hat);
            plate.positions.iter_mut().for_each(|p| *p = turn(*p));
            let m = model(plate, 1e7, spec(&format!("{shape}\n{keys}")), [0.0, 0.0, -G]);
            runs.push(states_of(&m, 200));
        }
        let slid = (0..3).map(|k| (runs[0][199].0[k] - runs[0][0].0[k]).powi(2)).sum::<f64>().sqrt().max(1e-6);
        let (dq, dv) = largest_differences(&runs[0], &runs[1]);
        println!("inclined, tan {tan}: slid {slid} m, max |dq| {dq} m, max |dv| {dv} m/s");
        assert!(slid > 1e-6, "tan {tan}: the plate did not move");
        assert!(dq < 1e-9 * slid && dv < 1e-9 * slid / 1e-3, "tan {tan}: |dq| {dq} m, |dv| {dv} m/s (slid {slid} m)");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
