//! Issue 22 item 4: every start is checked before the first step. A start a contact term
//! cannot hold (two triangles of the sheet intersecting, a node inside an obstacle at the
//! start time) is refused with exit 2 (a scene error, not a solver failure) and a message
//! naming where the start came from (`initial.vtu`, `initial.state`, the mesh), the term and
//! the primitives. Before: a self-intersecting `initial.vtu` ran with exit 0 and stayed
//! intersecting, a frame with a node inside the ground failed with exit 1 ("solver failure
//! ... degenerate element?"), and a crossing rest mesh was refused blaming d_hat.
//!
//! Each test builds its scene in a temporary folder (an OBJ mesh, a VTU frame or a state
//! file) and runs the binary on it. The expected pairs come from an independent check: the
//! exact test over every pair of triangles ([`lamina::testing::mesh_self_intersections`]).

use lamina::io::vtu::{VtuFormat, vtu_frame};
use lamina::mesh::TriMesh;
use lamina::mesh::generate::{self, Diagonal};
use lamina::model::State;
use nalgebra::Vector3;
use std::path::Path;
use std::process::Command;

/// `lamina ARGS` in `dir`: (exit code, stdout, stderr).
fn lamina(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lamina")).current_dir(dir).args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "panic in lamina {args:?}:\n{stderr}");
    (out.status.code().unwrap_or(-1), stdout, stderr)
}

/// `lamina run scene.toml --out out --quiet` in `dir`.
fn run(dir: &Path) -> (i32, String, String) {
    lamina(dir, &["run", "scene.toml", "--out", "out", "--quiet"])
}

fn write_obj(path: &Path, mesh: &TriMesh) {
    let mut s = String::new();
    for p in &mesh.positions {
        s.push_str(&format!("v {:e} {:e} {:e}\n", p.x, p.y, p.z));
    }
    for t in &mesh.triangles {
        s.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
    }
    std::fs::write(path, s).unwrap();
}

fn write_frame(path: &Path, mesh: &TriMesh, q: &[f64]) {
    let v = vec![0.0; q.len()];
    std::fs::write(path, vtu_frame(&mesh.triangles, &mesh.dofs(), q, &v, &[], &[], VtuFormat::Ascii)).unwrap();
}

/// Two 5 x 5-node squares of side 2 cm (alternating diagonals), the second 2 mm above the
/// first; and the node count of one.
fn two_sheets() -> (TriMesh, usize) {
    let lower = generate::rectangle(5, 5, 0.02, 0.02, Diagonal::Alternating).unwrap();
    let k = lower.n_nodes();
    let mut p = lower.positions.clone();
    p.extend(lower.positions.iter().map(|x| x + Vector3::new(0.0, 0.0, 2e-3)));
    let mut t = lower.triangles.clone();
    t.extend(lower.triangles.iter().map(|tri| tri.map(|v| v + k)));
    (TriMesh::new(p, t).unwrap(), k)
}

/// The two sheets with the upper one bent through the lower: its nodes at x < 1 cm at z =
/// +1 mm, the others at z = -1 mm (the triangles between cross the lower sheet), and moved by
/// (0.7, 1.3) mm in x, y so that its edges pass through the lower triangles' interiors: no
/// point-triangle or edge-edge pair is at distance 0, the barrier energy is finite.
fn crossing(mesh: &TriMesh, k: usize) -> Vec<f64> {
    let mut q = mesh.dofs();
    for n in k..2 * k {
        q[3 * n + 2] = if q[3 * n] < 0.01 - 1e-12 { 1e-3 } else { -1e-3 };
        q[3 * n] += 7e-4;
        q[3 * n + 1] += 1.3e-3;
    }
    q
}

/// The scene of the two sheets: h = 0.1 mm (offset 0.1 mm), self_contact with d_hat = 0.5 mm,
/// the lower sheet fixed, gravity, 5 steps of 1 ms; `extra` appended (an `[initial]` table).
fn sheets_scene(extra: &str) -> String {
    format!(
        r#"
terms = [{{ kind = "stretch" }}, {{ kind = "bend" }}, {{ kind = "self_contact", d_hat = 5e-4 }}]
[mesh]
path = "sheets.obj"
[material]
youngs_modulus = 1e6
thickness = 1e-4
[mass]
density = 1000.0
[boundary]
fixed_nodes = {fixed:?}
[loads]
gravity = [0.0, 0.0, -9.81]
[integrator]
steps = 5
[stepper]
dt = 1e-3
[output]
frames = false
plots = false
{extra}
"#,
        fixed = (0..25).collect::<Vec<usize>>()
    )
}

/// A frame whose upper sheet is bent through the lower one (independent check: 15
/// intersecting pairs of triangles sharing no node; no pair at distance 0, so the barrier
/// energy is finite) ran with exit 0 and its end state still intersected (measured on the
/// code before this test);
/// now exit 2, the message names `initial.vtu`, the term and the first intersecting pair
/// (triangle indices and nodes), and says what to do. A clean frame (the upper sheet 1 mm
/// lower than at rest, still 1.9 mm clear of the lower) runs.
#[test]
fn a_self_intersecting_initial_vtu_is_refused_naming_the_triangle_pair() {
    let dir = tempfile::tempdir().unwrap();
    let (mesh, k) = two_sheets();
    write_obj(&dir.path().join("sheets.obj"), &mesh);
    let q = crossing(&mesh, k);
    let pairs = lamina::testing::mesh_self_intersections(&q, &mesh.triangles);
    assert!(!pairs.is_empty());
    write_frame(&dir.path().join("crossing.vtu"), &mesh, &q);
    std::fs::write(dir.path().join("scene.toml"), sheets_scene("[initial]\nvtu = \"crossing.vtu\"")).unwrap();
    let (code, _, err) = run(dir.path());
    eprintln!("{} intersecting pairs; lamina: {err}", pairs.len());
    eprintln!("exit {code}: {err}");
    assert_eq!(code, 2, "{err}");
    let (i, j) = pairs[0];
    let (a, b) = (mesh.triangles[i], mesh.triangles[j]);
    let named = format!("triangles {i} (nodes {a:?}) and {j} (nodes {b:?}) intersect");
    assert!(err.contains("initial.vtu") && err.contains("crossing.vtu"), "{err}");
    assert!(err.contains("term 2 ('self_contact')") && err.contains(&named), "{err}");
    assert!(err.contains("start from positions without crossings"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");

    let mut clean = mesh.dofs();
    for n in k..2 * k {
        clean[3 * n + 2] = 1e-3;
    }
    write_frame(&dir.path().join("clean.vtu"), &mesh, &clean);
    std::fs::write(dir.path().join("scene.toml"), sheets_scene("[initial]\nvtu = \"clean.vtu\"")).unwrap();
    let (code, _, err) = run(dir.path());
    assert_eq!(code, 0, "{err}");
}

/// The crossing sheets as the rest mesh: refused (exit 2) with a message about the crossing,
/// naming the pair, the rest mesh and the term (before: "d_hat ... closer than d_hat").
#[test]
fn a_crossing_rest_mesh_is_refused_about_the_crossing_not_d_hat() {
    let dir = tempfile::tempdir().unwrap();
    let (mesh, k) = two_sheets();
    let q = crossing(&mesh, k);
    let positions = q.chunks_exact(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect();
    let crossed = TriMesh::new(positions, mesh.triangles.clone()).unwrap();
    write_obj(&dir.path().join("sheets.obj"), &crossed);
    std::fs::write(dir.path().join("scene.toml"), sheets_scene("")).unwrap();
    let (code, _, err) = lamina(dir.path(), &["check", "scene.toml"]);
    eprintln!("exit {code}: {err}");
    assert_eq!(code, 2, "{err}");
    let (i, j) = lamina::testing::mesh_self_intersections(&q, &mesh.triangles)[0];
    let named = format!("the rest mesh: triangles {i} (nodes {:?}) and {j}", mesh.triangles[i]);
    assert!(err.contains("terms.2") && err.contains(&named) && err.contains("intersect"), "{err}");
    assert!(!err.contains("d_hat"), "the crossing is not d_hat's fault: {err}");
}

/// A 5 x 5-node sheet 5 mm above a half-space ground `ground` at z = 0: the scene, with
/// `extra` appended. 5 steps of 1 ms, gravity.
fn ground_scene(ground_extra: &str, extra: &str) -> String {
    format!(
        r#"
terms = [
  {{ kind = "stretch" }}, {{ kind = "bend" }},
  {{ kind = "obstacle", name = "ground", shape = {{ kind = "half_space", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }}{ground_extra} }},
]
[mesh]
translate = [0.0, 0.0, 5e-3]
[mesh.rectangle]
nx = 5
ny = 5
lx = 0.02
ly = 0.02
[material]
youngs_modulus = 1e6
thickness = 1e-4
[mass]
density = 1000.0
[loads]
gravity = [0.0, 0.0, -9.81]
[integrator]
steps = 5
[stepper]
dt = 1e-3
[output]
frames = false
plots = false
{extra}
"#
    )
}

/// A frame with node 7 at z = -1 mm (inside the ground; its gap -1.05 mm with the offset
/// h/2 = 0.05 mm) failed as a solver failure after 8 dt halvings (exit 1, "degenerate
/// element: zero-length edge or collapsed triangle?"); now exit 2
/// naming initial.vtu, the node, the term 'ground' and what to do.
#[test]
fn an_initial_vtu_with_a_node_inside_the_ground_is_refused_naming_node_and_term() {
    let dir = tempfile::tempdir().unwrap();
    let mut mesh = generate::rectangle(5, 5, 0.02, 0.02, Diagonal::Parallel).unwrap();
    for p in &mut mesh.positions {
        p.z += 5e-3;
    }
    let mut q = mesh.dofs();
    q[3 * 7 + 2] = -1e-3;
    write_frame(&dir.path().join("inside.vtu"), &mesh, &q);
    std::fs::write(dir.path().join("scene.toml"), ground_scene("", "[initial]\nvtu = \"inside.vtu\"")).unwrap();
    let (code, _, err) = run(dir.path());
    eprintln!("exit {code}: {err}");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("initial.vtu") && err.contains("term 2 ('ground')"), "{err}");
    assert!(err.contains("node 7 at (") && err.contains("inside the obstacle at t = 0 s"), "{err}");
    assert!(err.contains("gap -1.05e-3 m"), "{err}");
    assert!(err.contains("must start outside every obstacle"), "{err}");
    assert!(!err.contains("solver"), "{err}");
}

/// An `initial.state` at step 10 (t = 10 ms) against a ground rising by 1 cm over the first
/// 10 ms: at the rest mesh's t = 0 the sheet (5 mm up) is clear, at the state's start time the
/// ground is at z = 1 cm, above every node: refused with exit 2 naming initial.state, node 0
/// and the obstacle at t = 0.01 s (the obstacle at its start time, not at 0); before: exit 1,
/// a solver failure at step 10.
#[test]
fn an_initial_state_is_checked_against_the_obstacle_at_its_start_time() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = generate::rectangle(5, 5, 0.02, 0.02, Diagonal::Parallel).unwrap();
    let mut q = mesh.dofs();
    for n in 0..mesh.n_nodes() {
        q[3 * n + 2] = 5e-3;
    }
    let state = State { time: 0.01, step: 10, v: vec![0.0; q.len()], q };
    lamina::io::state_file::write_state(&dir.path().join("state.json"), &state, mesh.n_nodes(), None).unwrap();
    let rising =
        ", motion = { translation = [0.0, 0.0, 1e-2], profile = { kind = \"ramp\", start = 0.0, end = 0.01 } }";
    let scene = ground_scene(rising, "[initial]\nstate = \"state.json\"").replace("steps = 5", "steps = 15");
    std::fs::write(dir.path().join("scene.toml"), scene).unwrap();
    let (code, _, err) = run(dir.path());
    eprintln!("exit {code}: {err}");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("initial.state") && err.contains("term 2 ('ground')"), "{err}");
    assert!(err.contains("node 0 at (") && err.contains("inside the obstacle at t = 0.01 s"), "{err}");
    // The same state at a ground that stays at z = 0 runs.
    let scene = ground_scene("", "[initial]\nstate = \"state.json\"").replace("steps = 5", "steps = 15");
    std::fs::write(dir.path().join("scene.toml"), scene).unwrap();
    let (code, _, err) = run(dir.path());
    assert_eq!(code, 0, "{err}");
}

/// Item 7: the rest mesh of two 1 mm sheets 0.5 mm apart (mid-surface to mid-surface) has
/// overlapping surfaces: refused naming the pair and pointing at offset / thickness; with
/// `offset = 0` (the old mid-surface contact) and d_hat below the gap it is accepted.
#[test]
fn a_rest_mesh_closer_than_the_thickness_is_refused_naming_the_pair() {
    let dir = tempfile::tempdir().unwrap();
    let (mesh, k) = two_sheets();
    let positions = mesh.positions.iter().enumerate().map(|(n, p)| {
        let below = mesh.positions[n % k];
        if n >= k { below + Vector3::new(0.0, 0.0, 5e-4) } else { *p }
    });
    write_obj(&dir.path().join("sheets.obj"), &TriMesh::new(positions.collect(), mesh.triangles.clone()).unwrap());
    let scene = sheets_scene("").replace("thickness = 1e-4", "thickness = 1e-3");
    std::fs::write(dir.path().join("scene.toml"), &scene).unwrap();
    let (code, _, err) = lamina(dir.path(), &["check", "scene.toml"]);
    eprintln!("exit {code}: {err}");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("terms.2") && err.contains("the rest mesh: node "), "{err}");
    assert!(err.contains("m apart, not more than the offset 1e-3 m (gap -5"), "{err}");
    assert!(err.contains("lower the term's offset") && err.contains("material.thickness"), "{err}");
    let scene = scene.replace("d_hat = 5e-4 }", "d_hat = 2e-4, offset = 0.0 }");
    std::fs::write(dir.path().join("scene.toml"), scene).unwrap();
    let (code, _, err) = lamina(dir.path(), &["check", "scene.toml"]);
    assert_eq!(code, 0, "{err}");
}

/// Item 7, a folded rest mesh: a strip (21 x 3 nodes, 5 mm spacing) folded over at x = 5 cm,
/// its two layers 0.5 mm apart, with h = 1 mm: the layers' surfaces overlap away from the
/// fold (the pairs there are joined along the strip only around the fold, so they are not
/// left out as neighbours of one layer): refused naming a pair and the offset; the flat strip
/// is accepted.
#[test]
fn a_folded_rest_mesh_closer_than_the_thickness_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let flat = generate::rectangle(21, 3, 0.1, 0.01, Diagonal::Alternating).unwrap();
    let positions = flat
        .positions
        .iter()
        .map(|p| if p.x > 0.05 + 1e-12 { Vector3::new(0.1 - p.x, p.y, 5e-4) } else { *p })
        .collect();
    let folded = TriMesh::new(positions, flat.triangles.clone()).unwrap();
    let scene = |file: &str| {
        format!(
            "terms = [{{ kind = \"stretch\" }}, {{ kind = \"bend\" }}, {{ kind = \"self_contact\", d_hat = 5e-4 }}]\n\
             [mesh]\npath = \"{file}\"\n[material]\nyoungs_modulus = 1e6\nthickness = 1e-3\n[mass]\ndensity = 1000.0\n\
             [boundary]\nfixed_nodes = [0]\n[integrator]\nsteps = 1\n"
        )
    };
    write_obj(&dir.path().join("folded.obj"), &folded);
    std::fs::write(dir.path().join("scene.toml"), scene("folded.obj")).unwrap();
    let (code, _, err) = lamina(dir.path(), &["check", "scene.toml"]);
    eprintln!("exit {code}: {err}");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("terms.2") && err.contains("the rest mesh: "), "{err}");
    assert!(err.contains("not more than the offset 1e-3 m") && err.contains("lower the term's offset"), "{err}");
    write_obj(&dir.path().join("flat.obj"), &flat);
    std::fs::write(dir.path().join("scene.toml"), scene("flat.obj")).unwrap();
    let (code, _, err) = lamina(dir.path(), &["check", "scene.toml"]);
    assert_eq!(code, 0, "{err}");
}
