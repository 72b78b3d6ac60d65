//! Natural-curvature actuation (`actuated_bend`): a flat strip whose rest angles are driven
//! to those of a cylinder of radius R becomes that cylinder, and a strip actuated on one
//! half curls on that half only.
//!
//! The target is the isometric roll of the strip (every edge keeps its length, every node
//! on the cylinder: src/energy/actuated_bend.rs), a state of zero stretching and zero
//! bending energy, so the static solution must be that cylinder up to Newton's tolerance:
//! the radius fitted through the final nodes equals R to 1e-6 relative (measured ~1e-13)
//! and the bending energy is at round-off. The strips are loaded by nothing but their rest
//! angles (no gravity); the two node columns at one end (the end panel) are clamped only to
//! remove the rigid modes (a rigid motion of the roll keeps that panel in place, so the
//! clamp carries no load; one clamped column would leave the rotation about its line free).

use lamina::energy::TermSpec;
use lamina::energy::actuated_bend::fit_circle;
use lamina::mesh::{TriMesh, generate};
use lamina::model::{Material, Model};
use lamina::solve::NewtonSettings;
use lamina::time::{StaticSettings, StaticSolver};

const L: f64 = 0.1;
const W: f64 = 0.02;
const R: f64 = 0.05;
/// The column spacing of the 21 x 5 node strip (m).
const DX: f64 = L / 20.0;

fn strip() -> TriMesh {
    generate::rectangle(21, 5, L, W, generate::Diagonal::Alternating).unwrap()
}

fn target() -> toml::Value {
    toml::Value::Table(toml::toml! { cylinder_radius = 0.05
    axis = "y" })
}

/// Static solve of `model` from the flat strip, tight tolerance; returns the positions.
fn solve(model: &Model) -> (Vec<f64>, usize) {
    let mut q = model.initial_positions().to_vec();
    let settings =
        StaticSettings { newton: NewtonSettings { rtol: 1e-12, ..Default::default() }, ..Default::default() };
    let r = StaticSolver::new(model, settings).unwrap().solve(model, &mut q).unwrap();
    (q, r.iterations())
}

fn model(mesh: TriMesh, spec: TermSpec, clamp: impl Fn(f64) -> bool) -> Model {
    let clamped: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| clamp(mesh.positions[i].x)).collect();
    Model::builder(mesh, Material::new(1e6, 1e-3))
        .term(TermSpec::new("stretch"))
        .term(spec)
        .fix_nodes(clamped)
        .build()
        .unwrap()
}

/// The radius (m) of the circle fitted through the (x, z) of `nodes`, and the largest
/// distance of a node from that circle (m).
fn circle_of(q: &[f64], nodes: impl Iterator<Item = usize>) -> (f64, f64) {
    let pts: Vec<[f64; 2]> = nodes.map(|i| [q[3 * i], q[3 * i + 2]]).collect();
    let (c, r) = fit_circle(&pts).unwrap();
    let off = pts.iter().fold(0.0f64, |m, p| m.max(((p[0] - c[0]).hypot(p[1] - c[1]) - r).abs()));
    (r, off)
}

#[test]
fn a_free_strip_driven_to_a_cylinder_becomes_that_cylinder() {
    // 0.1 m strip rolled to R = 0.05 m: 2 rad of curl in one static solve.
    let mesh = strip();
    let n = mesh.n_nodes();
    let m = model(mesh, TermSpec::new("actuated_bend").param("target", target()), |x| x < DX + 1e-12);
    // The flat strip's bending energy under the target angles: the scale of "round-off".
    let e_flat = m.terms()[1].energy(m.initial_positions());
    let (q, iterations) = solve(&m);
    let (r, off) = circle_of(&q, 0..n);
    let e_bend = m.terms()[1].energy(&q);
    let e_stretch = m.terms()[0].energy(&q);
    println!(
        "full strip: fitted R = {r:.12} m (rel. error {:.2e}), max off-circle {off:.2e} m, bending {e_bend:.2e} J, \
         stretching {e_stretch:.2e} J (flat: {e_flat:.3e} J), {iterations} Newton iterations",
        r / R - 1.0
    );
    assert!((r / R - 1.0).abs() < 1e-6, "fitted radius {r} m");
    assert!(off < 1e-6 * R, "a node {off} m off the circle");
    assert!(e_bend < 1e-14 * e_flat && e_stretch < 1e-14 * e_flat, "{e_bend} J, {e_stretch} J (flat {e_flat} J)");
    // Every y-line of nodes is the same polygon: the strip is a cylinder, not a twisted shape.
    for i in 0..n {
        let j = i % 21;
        assert!((q[3 * i] - q[3 * j]).abs() < 1e-9 * L && (q[3 * i + 2] - q[3 * j + 2]).abs() < 1e-9 * L);
    }
}

#[test]
fn a_strip_actuated_on_one_half_curls_on_that_half_only() {
    // Hinges with both edge nodes at x <= L/2 actuated; the end panel at x = L clamped.
    let mesh = strip();
    let rest = mesh.dofs();
    let n = mesh.n_nodes();
    let xs: Vec<f64> = mesh.positions.iter().map(|p| p.x).collect();
    let select = toml::Value::Table(toml::toml! { x_max = 0.05 });
    let spec = TermSpec::new("actuated_bend").param("target", target()).param("select", select);
    let m = model(mesh, spec, |x| x > L - DX - 1e-12);
    let (q, iterations) = solve(&m);
    let (r, off) = circle_of(&q, (0..n).filter(|&i| xs[i] <= 0.5 * L + 1e-12));
    // The other half: every node where it was (the flat half carries no moment).
    let moved = (0..n)
        .filter(|&i| xs[i] >= 0.5 * L - 1e-12)
        .map(|i| (0..3).map(|c| (q[3 * i + c] - rest[3 * i + c]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    // The actuated half really curls: its free end turned by about L / (2 R) = 1 rad.
    let tip = (q[0] - q[3 * 21], q[2] - q[3 * 21 + 2]);
    println!(
        "half strip: fitted R = {r:.12} m (rel. error {:.2e}), max off-circle {off:.2e} m, flat half moved {moved:.2e} m, \
         free end at ({:.6}, {:.6}) m, {iterations} Newton iterations",
        r / R - 1.0,
        q[0],
        q[2]
    );
    assert!((r / R - 1.0).abs() < 1e-6, "fitted radius {r} m");
    assert!(off < 1e-6 * R, "a node {off} m off the circle");
    assert!(moved < 1e-9 * L, "the unactuated half moved by {moved} m");
    assert!(q[2].abs() > 0.2 * R && tip.0.hypot(tip.1) > 0.0, "free end z = {} m", q[2]);
}

/// scenes/curling_strip.toml is the half-actuated strip of the test above: its free corner
/// lands where the test's solution puts it (0.009118, 0.025078) m to 1e-9 m, and the middle
/// of the edge (x = L/2) stays where it was.
#[test]
fn the_curling_strip_scene_curls_its_half() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lamina"))
        .args(["run", "scenes/curling_strip.toml", "--quiet", "--out"])
        .arg(dir.path())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap()).unwrap();
    let p = |k: usize, c: &str| s["final"]["tracked"][k][c].as_f64().unwrap();
    assert!((p(0, "x") - 0.009117946).abs() < 1e-9 && (p(0, "z") - 0.025077907).abs() < 1e-9, "{s}");
    assert!((p(1, "x") - 0.05).abs() < 1e-12 && p(1, "z").abs() < 1e-11, "{s}");
}
