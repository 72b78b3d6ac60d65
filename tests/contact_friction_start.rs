//! Issue 22 item 6: the first contact step's friction and starts inside `d_hat`.
//!
//! A 2 cm plate (3 x 3 nodes, Y = 1e7 Pa, h = 1 mm, rho = 1000 kg/m^3) on a half-space
//! ground (d_hat = 1e-4 m, default stiffness), implicit Euler, dt = 1 ms, started with its
//! surface at d_hat / 2 above the ground and at rest:
//! - on a conveyor (the ground moving at 1 m/s along x, friction mu = 0.5) it accelerates
//!   at Coulomb's mu g from the first step on until it has the belt's speed;
//! - on a still ground it stays on it (never rises above d_hat) and the barrier carries its
//!   weight;
//! - on a slope with tan theta < mu it sticks, without popping off.
//!
//! The old code lagged the friction's normal force at the step's start (there the default
//! stiffness's barrier force was 430 x the weight for Y = 1e7 Pa, 43000 x for 1e9 Pa) and
//! started the barrier at that stiffness: the plate was launched, and the conveyor's first
//! step gave it the belt's speed.
//! Now the barrier stiffness is balanced against the rest of the incremental potential at
//! the first solve with contact (IPC's gradient balance, `src/contact/adaptive.rs`) and the
//! friction is re-lagged at the converged state (`friction_updates`, src/time/stepper.rs).

use lamina::energy::TermSpec;
use lamina::mesh::TriMesh;
use lamina::model::{MassSpec, Material, Model, State};
use lamina::solve::NewtonSettings;
use lamina::time::{StepSettings, Stepper};

mod common;
use common::sheet;

const H: f64 = 1e-3; // thickness (m): the default offset is H/2
const RHO: f64 = 1000.0; // kg/m^3
const G: f64 = 9.81; // m/s^2
const D_HAT: f64 = 1e-4; // m

fn model(mesh: TriMesh, youngs: f64, keys: &str, gravity: [f64; 3]) -> Model {
    let ground: TermSpec = toml::from_str(&format!(
        "kind = \"obstacle\"\nshape = {{ kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }}\n\
         d_hat = {D_HAT}\n{keys}"
    ))
    .unwrap();
    Model::builder(mesh, Material::new(youngs, H))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .term(ground)
        .mass(MassSpec::Density(RHO))
        .gravity(gravity)
        .build()
        .unwrap()
}

fn settings() -> StepSettings {
    StepSettings { dt: 1e-3, newton: NewtonSettings { rtol: 1e-12, ..Default::default() }, ..Default::default() }
}

/// The plate's surface starts at d_hat / 2 above the ground.
fn plate() -> TriMesh {
    sheet(3, 0.02, 0.5 * H + 0.5 * D_HAT)
}

/// The largest gap (m) of a node's surface to the ground z = 0.
fn max_gap(s: &State) -> f64 {
    s.q.chunks(3).map(|x| x[2] - 0.5 * H).fold(f64::NEG_INFINITY, f64::max)
}

fn mean(s: &[f64], c: usize) -> f64 {
    s.chunks(3).map(|v| v[c]).sum::<f64>() / (s.len() / 3) as f64
}

/// The conveyor: the ground moves at 1 m/s along x (`motion`, a ramp of 1000 m over 1000 s),
/// mu = 0.5, eps_v = 1e-3 m/s. Theory (Coulomb, sliding): the plate accelerates at mu g =
/// 4.905 m/s^2 until it has the belt's speed (after 0.204 s), then moves with it. Asserted:
/// every step's mean acceleration `(v_k - v_(k-1)) / dt` is mu g within 1 % while the
/// relative speed at its end is above eps_v (the smoothed model is Coulomb's there: its
/// force is evaluated at the end velocity), from the first step on; at 0.25 s the plate
/// moves with the belt (within eps_v); it never leaves the ground (gap < d_hat).
/// The plate is stiff (Y = 1e9 Pa): a flexible one (1e7 Pa) settles by bending under its
/// lumped node weights (the centre node carries 6 x a corner's, one kappa for all), and that
/// vibration modulates the normal force, hence the friction, by +-5 % (physics, not lag).
/// Old code: the first step's acceleration was 1000 m/s^2 (the plate at the belt's 1 m/s
/// after 1 ms, 204 x mu g) and the plate rose to a gap of 1.98e-4 m (2 d_hat).
#[test]
fn a_plate_on_a_conveyor_accelerates_at_mu_g_from_the_first_step() {
    let (mu, eps_v) = (0.5, 1e-3);
    let keys = format!(
        "friction = {mu}\nfriction_velocity = {eps_v}\n\
         motion = {{ translation = [1000.0, 0.0, 0.0], profile = {{ kind = \"ramp\", start = 0.0, end = 1000.0 }} }}"
    );
    let m = model(plate(), 1e9, &keys, [0.0, 0.0, -G]);
    let dt = 1e-3;
    let mut stepper = Stepper::new(&m, settings()).unwrap();
    let mut st = m.initial_state();
    let (mut v, mut highest) = (vec![0.0], 0.0f64);
    stepper
        .run(&m, &mut st, 250, |s, _| {
            v.push(mean(&s.v, 0));
            highest = highest.max(max_gap(s));
        })
        .unwrap();
    let want = mu * G;
    let a: Vec<f64> = v.windows(2).map(|w| (w[1] - w[0]) / dt).collect();
    println!(
        "first accelerations {:?} m/s^2 (mu g {want}), v(0.25 s) {} m/s, highest gap {highest} m",
        &a[..5],
        v[250]
    );
    let mut checked = 0;
    for (k, a) in a.iter().enumerate() {
        if 1.0 - v[k + 1] > eps_v {
            assert!((a / want - 1.0).abs() < 0.01, "step {}: a = {a} m/s^2, mu g = {want}", k + 1);
            checked += 1;
        }
    }
    assert!(checked > 190, "{checked} sliding steps");
    assert!((v[250] - 1.0).abs() < eps_v, "v(0.25 s) = {} m/s", v[250]);
    assert!(highest < D_HAT, "highest gap {highest} m");
}

/// A plate started at d_hat / 2, at rest, on a still ground (no friction), 300 steps.
/// Theory: at rest on the ground the barrier carries the weight; nothing pushes the plate
/// up, so it never leaves the barrier's reach. Asserted: every node's gap stays in (0,
/// d_hat) at every step, and at 0.3 s the contact force is the weight within 1e-3 and the
/// plate is at rest (every |v_z| < 1e-4 m/s).
/// Old code: the barrier (430 x the weight at d_hat / 2) launched the plate to a gap of
/// 1.66e-4 m (1.66 d_hat), at up to 0.046 m/s.
#[test]
fn a_plate_started_inside_d_hat_stays_on_the_ground() {
    let m = model(plate(), 1e7, "", [0.0, 0.0, -G]);
    let mut stepper = Stepper::new(&m, settings()).unwrap();
    let mut st = m.initial_state();
    let (mut highest, mut lowest, mut fastest) = (0.0f64, f64::INFINITY, 0.0f64);
    stepper
        .run(&m, &mut st, 300, |s, _| {
            highest = highest.max(max_gap(s));
            lowest = lowest.min(s.q.chunks(3).map(|x| x[2] - 0.5 * H).fold(f64::INFINITY, f64::min));
            fastest = fastest.max(s.v.chunks(3).map(|v| v[2].abs()).fold(0.0, f64::max));
        })
        .unwrap();
    let ground = m.terms().iter().find(|t| t.name() == "obstacle").unwrap();
    let mut grad = vec![0.0; st.q.len()];
    ground.add_gradient(&st.q, &mut grad).unwrap();
    let contact: f64 = -grad.chunks(3).map(|g| g[2]).sum::<f64>();
    let weight = m.masses().iter().sum::<f64>() * G;
    let v_end = st.v.chunks(3).map(|v| v[2].abs()).fold(0.0, f64::max);
    println!("gap in [{lowest}, {highest}] m, fastest |v_z| {fastest} m/s, contact / weight {}", contact / weight);
    assert!(lowest > 0.0 && highest < D_HAT, "gap in [{lowest}, {highest}] m");
    assert!((contact / weight - 1.0).abs() < 1e-3, "contact {contact} N, weight {weight} N");
    assert!(v_end < 1e-4, "|v_z| {v_end} m/s at the end");
}

/// A plate started at d_hat / 2 on a slope with tan theta = 0.3 < mu = 0.5 (gravity
/// tilted), eps_v = 1e-4 m/s, 200 steps. Theory: it sticks; the smoothed model lets it creep
/// at eps_v (1 - sqrt(1 - tan theta / mu)) = 3.68e-5 m/s, where mu lambda f1(v / eps_v)
/// balances the weight's tangential part. Asserted: no pop-off (every gap < d_hat at every
/// step), every step's mean |v_x| below eps_v (stuck from the first step on), and the creep
/// at 0.2 s within 2 %.
/// Old code: the plate rose to a gap of 1.71e-4 m (1.71 d_hat) and slid at up to 2.1e-2 m/s
/// (200 x eps_v).
#[test]
fn a_plate_started_inside_d_hat_on_a_slope_sticks() {
    let (mu, eps_v, tan) = (0.5, 1e-4, 0.3);
    let theta: f64 = f64::atan(tan);
    let keys = format!("friction = {mu}\nfriction_velocity = {eps_v}");
    let m = model(plate(), 1e7, &keys, [G * theta.sin(), 0.0, -G * theta.cos()]);
    let mut stepper = Stepper::new(&m, settings()).unwrap();
    let mut st = m.initial_state();
    let (mut highest, mut fastest) = (0.0f64, 0.0f64);
    stepper
        .run(&m, &mut st, 200, |s, _| {
            highest = highest.max(max_gap(s));
            fastest = fastest.max(mean(&s.v, 0).abs());
        })
        .unwrap();
    let creep = eps_v * (1.0 - (1.0 - tan / mu).sqrt());
    let v = mean(&st.v, 0);
    println!("highest gap {highest} m, fastest {fastest} m/s, creep {v} m/s (theory {creep})");
    assert!(highest < D_HAT, "highest gap {highest} m");
    assert!(fastest < eps_v, "fastest {fastest} m/s");
    assert!((v / creep - 1.0).abs() < 0.02, "creep {v} m/s, theory {creep}");
}

/// A stiff plate (Y = 1e9 Pa) dropped from a gap of 1 mm onto the conveyor of the first
/// test (1 m/s, mu = 0.5), 120 steps. Theory (implicit Euler with Coulomb friction while
/// sliding): in each step the friction impulse is mu times the normal impulse the step
/// delivers, `sum m (v_x,k - v_x,k-1) = mu sum m (v_z,k - v_z,k-1 + g dt)` (momentum over
/// the nodes), through the landing too. Asserted for every step with the end-of-step
/// relative speed above eps_v: within 1 % of the normal impulse's mu share plus 1e-9 N s
/// (free fall: both 0); the plate lands (a gap below d_hat by 0.03 s) and never leaves the
/// ground afterwards (every later gap < d_hat).
/// Old code (friction lagged at the step's start only): the landing step (14) had a normal
/// impulse of 5.2e-5 N s and a friction impulse of 0 (no pair within d_hat at its start).
/// Now the worst step is within 7e-4 of mu times its normal impulse (the updates stop at a
/// relative change of the lagged normal forces of 1e-3, `stepper.friction_tolerance`).
#[test]
fn a_plate_dropped_on_a_conveyor_gets_mu_times_the_normal_impulse() {
    let (mu, eps_v) = (0.5, 1e-3);
    let keys = format!(
        "friction = {mu}\nfriction_velocity = {eps_v}\n\
         motion = {{ translation = [1000.0, 0.0, 0.0], profile = {{ kind = \"ramp\", start = 0.0, end = 1000.0 }} }}"
    );
    let m = model(sheet(3, 0.02, 0.5 * H + 1e-3), 1e9, &keys, [0.0, 0.0, -G]);
    let dt = 1e-3;
    let masses = m.masses().to_vec();
    let momentum = |v: &[f64], c: usize| v.chunks(3).zip(&masses).map(|(v, m)| m * v[c]).sum::<f64>();
    let total: f64 = masses.iter().sum();
    let mut stepper = Stepper::new(&m, settings()).unwrap();
    let mut st = m.initial_state();
    let (mut prev, mut landed, mut worst) = ((0.0, 0.0), None, 0.0f64);
    stepper
        .run(&m, &mut st, 120, |s, _| {
            let p = (momentum(&s.v, 0), momentum(&s.v, 2));
            let friction = p.0 - prev.0;
            let normal = p.1 - prev.1 + total * G * dt;
            prev = p;
            if 1.0 - p.0 / total > eps_v {
                let err = (friction - mu * normal).abs();
                worst = worst.max(err / (mu * normal.abs()).max(1e-12));
                assert!(
                    err <= 0.01 * mu * normal.abs() + 1e-9,
                    "step {}: friction {friction} N s, normal {normal} N s",
                    s.step
                );
            }
            let gap = max_gap(s);
            if gap < D_HAT && landed.is_none() {
                landed = Some(s.step);
            }
            if landed.is_some() {
                assert!(gap < D_HAT, "step {}: the plate left the ground (gap {gap} m)", s.step);
            }
        })
        .unwrap();
    println!("landed at step {landed:?}, worst relative friction impulse error {worst}");
    assert!(landed.is_some_and(|k| k <= 30), "landed {landed:?}");
}
