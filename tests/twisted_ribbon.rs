//! A ribbon whose ends are twisted by several turns self-contacts without crossing (issue 14,
//! items 5 and 7).
//!
//! The scene `scenes/twisted_ribbon.toml` on a coarse mesh (41 x 3 nodes instead of 81 x 5):
//! a 0.25 m x 0.02 m ribbon (h = 0.5 mm, Y = 10 MPa) clamped at both short ends (two node
//! columns each), `self_contact` with d_hat = 1 mm; the end x = L turns about the ribbon's
//! axis by 3 turns over 0 - 2 s (ramp), then the end x = 0 slides 0.1 m towards it over
//! 2 - 4 s (slack), held to 5 s; implicit Euler, dt = 10 ms, damping 10 1/s.
//!
//! Every accepted state: no two triangles sharing no node intersect (exact predicates,
//! [`lamina::testing::mesh_self_intersections`]), the energy is finite, every pair of
//! primitives sharing no node is apart (distance > 0). Contact is measured, not assumed:
//! pairs closer than d_hat exist both under twist alone and after the slack. Theory: under a
//! small twist the ribbon twists uniformly between the clamps (Saint-Venant torsion of a
//! uniform strip: the torque, hence the twist rate, is constant along it), so a section at
//! `x` has turned by `theta (x - c) / (L - 2 c)` (c = 6.25 mm, the clamp length); the moved
//! end's section angle is the imposed angle at every step.

use lamina::contact::distance::{point_triangle_squared, segment_segment_squared};
use lamina::energy::Registry;
use lamina::scene::load_scene;
use lamina::testing::mesh_self_intersections;
use lamina::time::Stepper;
use nalgebra::Vector3;
use std::f64::consts::TAU;
use std::path::Path;

type V = Vector3<f64>;

/// The number of pairs (point-triangle, edge-edge) sharing no node closer than `d_hat` (m),
/// and the smallest distance (m) of any such pair (all pairs: a reference independent of
/// the term's broad phase).
fn contact_stats(q: &[f64], triangles: &[[usize; 3]], edges: &[[usize; 2]], d_hat: f64) -> (usize, f64) {
    let v = |n: usize| V::new(q[3 * n], q[3 * n + 1], q[3 * n + 2]);
    let mut active = 0;
    let mut min_d2 = f64::INFINITY;
    for p in 0..q.len() / 3 {
        let x = v(p);
        for t in triangles.iter().filter(|t| !t.contains(&p)) {
            let d2 = point_triangle_squared(&x, [&v(t[0]), &v(t[1]), &v(t[2])]);
            min_d2 = min_d2.min(d2);
            active += usize::from(d2 < d_hat * d_hat);
        }
    }
    for (i, a) in edges.iter().enumerate() {
        for b in edges[i + 1..].iter().filter(|b| !a.iter().any(|n| b.contains(n))) {
            let d2 = segment_segment_squared([&v(a[0]), &v(a[1])], [&v(b[0]), &v(b[1])]);
            min_d2 = min_d2.min(d2);
            active += usize::from(d2 < d_hat * d_hat);
        }
    }
    (active, min_d2.sqrt())
}

/// What a run of the scene measured.
struct Measured {
    /// Pairs closer than d_hat, most at one state: under twist alone (t <= 2 s), after.
    twist_contact: usize,
    slack_contact: usize,
    /// The smallest pair distance over all states (m).
    min_dist: f64,
    /// The largest deviation from uniform twist at 0.3 - 0.5 s, relative to theta.
    worst_twist_error: f64,
}

/// Run the scene on an `nx x ny` mesh, checking every accepted state (module docs).
fn run(nx: usize, ny: usize) -> Measured {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/twisted_ribbon.toml");
    // offset = 0: the contact measured below is of mid-surface distances against d_hat (the
    // scene's default offset, the thickness, would hold the ribbon 0.5 mm further apart).
    let overrides =
        [format!("mesh.rectangle.nx={nx}"), format!("mesh.rectangle.ny={ny}"), "terms.2.offset=0.0".to_string()];
    let loaded = load_scene(&path, &overrides, None, &Registry::builtin()).unwrap();
    let m = &loaded.model;
    let triangles = m.mesh().triangles.clone();
    let edges = m.topology().edges.clone();
    let (l, c, d_hat, turns, twist_end) = (0.25, 0.00625, 1e-3, 3.0, 2.0);
    let theta = |t: f64| turns * TAU * (t / twist_end).min(1.0);
    // The section angle of node column i (node (i, j) has id j nx + i): of the vector across
    // the ribbon, about the x axis.
    let section = |q: &[f64], i: usize| {
        let (a, b) = (i, (ny - 1) * nx + i);
        (q[3 * b + 2] - q[3 * a + 2]).atan2(q[3 * b + 1] - q[3 * a + 1])
    };
    let cols = [nx / 4, nx / 2, 3 * nx / 4, nx - 1];
    let mut phi = [0.0f64; 4]; // unwrapped over the steps
    let mut state = loaded.initial.clone();
    let mut stepper = Stepper::new(m, loaded.stepper).unwrap();
    let (mut twist_contact, mut slack_contact, mut min_dist) = (0, 0, f64::INFINITY);
    let (mut worst_twist_error, mut halvings) = (0.0f64, 0);
    for step in 0..loaded.steps {
        let stats = stepper.step(m, &mut state).unwrap_or_else(|e| panic!("step {step}: {e}"));
        halvings += stats.dt_halvings;
        let t = state.time;
        let e = m.elastic_energy(&state.q);
        assert!(e.is_finite(), "step {step}: energy {e}");
        assert_eq!(mesh_self_intersections(&state.q, &triangles), vec![], "step {step}");
        let (active, dmin) = contact_stats(&state.q, &triangles, &edges, d_hat);
        assert!(dmin > 0.0, "step {step}: primitives touch");
        min_dist = min_dist.min(dmin);
        if t <= twist_end + 1e-9 {
            twist_contact = twist_contact.max(active);
        } else {
            slack_contact = slack_contact.max(active);
        }
        for (k, &i) in cols.iter().enumerate() {
            let d = section(&state.q, i) - phi[k];
            phi[k] += d - (d / TAU).round() * TAU;
        }
        // The moved end follows the motion (to round-off of the positions).
        assert!((phi[3] - theta(t)).abs() < 1e-9, "step {step}: end at {} rad, imposed {}", phi[3], theta(t));
        if (0.3 - 1e-9..=0.5 + 1e-9).contains(&t) {
            // Uniform twist between the clamps (theta up to 1.5 pi, tau w = 0.4).
            for (k, &i) in cols[..3].iter().enumerate() {
                let x = l * i as f64 / (nx - 1) as f64;
                let err = (phi[k] - theta(t) * (x - c) / (l - 2.0 * c)).abs() / theta(t);
                worst_twist_error = worst_twist_error.max(err);
            }
        }
    }
    eprintln!(
        "twisted ribbon {nx} x {ny}: {} steps, {halvings} dt halvings; pairs within d_hat: {twist_contact} under twist alone, \
         {slack_contact} after the slack; smallest distance {min_dist:.4e} m (d_hat {d_hat} m); \
         worst deviation from uniform twist {worst_twist_error:.2e} x theta",
        loaded.steps
    );
    Measured { twist_contact, slack_contact, min_dist, worst_twist_error }
}

#[test]
fn a_twisted_ribbon_self_contacts_without_crossing() {
    let Measured { twist_contact, slack_contact, min_dist, worst_twist_error } = run(41, 3);
    let d_hat = 1e-3;
    // Contact happens (measured 10 and 48 pairs, smallest distance 8.34e-4 m).
    assert!(twist_contact > 0 && slack_contact > 0, "no self-contact: {twist_contact}, {slack_contact}");
    assert!(min_dist > 0.0 && min_dist < d_hat, "smallest distance {min_dist}");
    // Measured 8.8e-4 (1.4e-3 on the scene's mesh): the damped run's quasi-static lag and the
    // clamps' boundary layers.
    assert!(worst_twist_error < 2e-3, "twist not uniform: {worst_twist_error}");
}

/// The scene's own mesh (81 x 5 nodes; the numbers in its header): the same checks.
/// `cargo test --release --test twisted_ribbon -- --ignored --nocapture`.
#[test]
#[ignore = "the scene's mesh: minutes"]
fn the_scene_mesh_self_contacts_without_crossing() {
    let r = run(81, 5);
    assert!(r.twist_contact > 0 && r.slack_contact > 0 && r.min_dist > 0.0 && r.min_dist < 1e-3);
    assert!(r.worst_twist_error < 2e-3, "twist not uniform: {}", r.worst_twist_error);
}
