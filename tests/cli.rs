//! The `lamina` binary end to end: every shipped scene runs (at full or reduced size) and
//! gives the numbers its header states; every class of bad input exits with code 2, a
//! message naming the problem, and no panic; a solver failure exits with 1 and leaves valid
//! outputs.

use assert_cmd::Command;
use std::path::{Path, PathBuf};

/// Exit code, stdout, stderr of `lamina args...` run in `dir`.
fn lamina_in(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lamina")).current_dir(dir).args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "panic in lamina {args:?}:\n{stderr}");
    (out.status.code().unwrap_or(-1), stdout, stderr)
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn lamina(args: &[&str]) -> (i32, String, String) {
    lamina_in(&repo(), args)
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The tracked nodes' final (x, y, z) from a summary.
fn tracked(summary: &serde_json::Value) -> Vec<(u64, [f64; 3])> {
    summary["final"]["tracked"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["node"].as_u64().unwrap(), ["x", "y", "z"].map(|k| p[k].as_f64().unwrap())))
        .collect()
}

/// Run a scene into a fresh temporary folder; returns the folder and the summary.
fn run_scene(scene: &str, set: &[&str]) -> (tempfile::TempDir, serde_json::Value, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap().to_string();
    let mut args = vec!["run", scene, "--out", &out, "--quiet"];
    for s in set {
        args.push("--set");
        args.push(s);
    }
    let (code, stdout, stderr) = lamina(&args);
    assert_eq!(code, 0, "lamina {args:?} failed:\n{stderr}");
    let summary = json(&dir.path().join("summary.json"));
    (dir, summary, stdout)
}

#[test]
fn plate_4node_reproduces_the_seed_and_writes_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, stdout, stderr) = lamina(&["run", "scenes/plate_4node.toml", "--out", out]);
    assert_eq!(code, 0, "{stderr}");
    // The report names the output folder and the free node's final position.
    assert!(stdout.contains(&format!("outputs in {out}/")), "{stdout}");
    assert!(
        stdout.contains("node 3 at t = 5 s: x = 5.000000000e-3 m, y = -9.696584814e-3 m, z = -2.446406062e-3 m"),
        "{stdout}"
    );
    let s = json(&dir.path().join("summary.json"));
    assert_eq!(s["status"], "completed");
    assert_eq!(s["interrupted"], false);
    assert_eq!(s["statistics"]["steps"], 500);
    // 561 measured; a reordered sum in the kernels may move one step across the seed's
    // threshold, so allow a few.
    let its = s["statistics"]["newton_iterations"].as_u64().unwrap();
    assert!((555..=567).contains(&its), "{its} Newton iterations");
    assert_eq!(s["counts"]["free_dofs"], 3);
    assert_eq!(s["counts"]["edges"], 5);
    assert_eq!(s["counts"]["hinges"], 1);
    assert_eq!(s["terms"][1]["backend"], "ad");
    assert_eq!(s["settings"]["stepper"]["newton"]["criterion"], "seed");
    let t = tracked(&s);
    assert_eq!(t[0].0, 3);
    assert!((t[0].1[2] - -2.446406062e-3).abs() < 1e-12, "{:?}", t);
    // trajectory.csv: header, one row per output step (501 states).
    let traj = std::fs::read_to_string(dir.path().join("trajectory.csv")).unwrap();
    let rows: Vec<&str> = traj.lines().collect();
    assert_eq!(rows[0], "step,t,node,x,y,z");
    assert_eq!(rows.len(), 1 + 501);
    assert_eq!(rows[1], "0,0,3,0.005,-0.01,0");
    assert!(rows[500].starts_with("499,4.99,3,"), "{}", rows[500]);
    // energy.csv header and row count.
    let en = std::fs::read_to_string(dir.path().join("energy.csv")).unwrap();
    assert!(en.starts_with(
        "step,t,stretch,bend,kinetic,gravity_potential,load_potential,total,newton_iterations,residual\n"
    ));
    assert_eq!(en.lines().count(), 502);
    // The series lists 51 frames (every 10 steps from 0 to 500), all present.
    let pvd = std::fs::read_to_string(dir.path().join("series.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 51);
    assert!(pvd.contains("timestep=\"5\" group=\"\" part=\"0\" file=\"frames/frame_00050.vtu\""), "{pvd}");
    let vtu = std::fs::read_to_string(dir.path().join("frames/frame_00050.vtu")).unwrap();
    assert!(vtu.contains("NumberOfPoints=\"4\" NumberOfCells=\"2\""));
    assert!(vtu.contains("Name=\"stretch_energy_density\"") && vtu.contains("Name=\"velocity\""));
    for png in ["plot.png", "final.png"] {
        let bytes = std::fs::read(dir.path().join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
    }
    // No temporary files left behind.
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn plate_4node_static_matches_the_dynamic_end_state() {
    let (_d, s, _) = run_scene("scenes/plate_4node.toml", &["integrator.kind=static"]);
    let z = tracked(&s)[0].1[2];
    assert!((z - -2.446406062e-3).abs() < 1e-11, "{z}");
    assert_eq!(s["statistics"]["steps"], 1);
}

/// scenes/membrane_uniaxial.toml: St. Venant-Kirchhoff under a dead membrane force f with
/// f / (Y h) = 1e-3 stretches by u with u + 3/2 u^2 + u^3/2 = 1e-3 (P = F S, S = Y (u + u^2/2));
/// lateral contraction nu = 0.3 + O(1e-3).
#[test]
fn membrane_scene_stretches_by_theory_and_contracts_by_nu() {
    let (_d, s, _) = run_scene("scenes/membrane_uniaxial.toml", &[]);
    let t = tracked(&s);
    assert_eq!(t[2].0, 120);
    let (ux, uy) = (t[2].1[0] - 0.05, t[2].1[1] - 0.05);
    // Newton on u + 3/2 u^2 + 1/2 u^3 = 1e-3.
    let mut u = 1e-3;
    for _ in 0..20 {
        u -= (u + 1.5 * u * u + 0.5 * u * u * u - 1e-3) / (1.0 + 3.0 * u + 1.5 * u * u);
    }
    assert!((ux / 0.05 / u - 1.0).abs() < 1e-6, "strain {} vs {u}", ux / 0.05);
    let nu = -uy / ux;
    assert!((nu - 0.3).abs() < 1e-3, "contraction {nu}");
}

/// scenes/cantilever_discrete_shell.toml: membrane + discrete_shell, tip -> (9/8)(1 - nu^2) x
/// Euler-Bernoulli (EI = Y b h^3/12) for a narrow strip; 1 % (the mesh is ~0.6 % short).
#[test]
fn discrete_shell_cantilever_scene_is_near_its_strip_limit() {
    let (_d, s, _) = run_scene("scenes/cantilever_discrete_shell.toml", &[]);
    let eb = 1000.0 * 1e-3 * 9.81 * 0.1f64.powi(4) / (8.0 * 1.5e9 * 1e-9 / 12.0);
    for (node, p) in tracked(&s) {
        let ratio = -p[2] / eb;
        assert!((ratio / (9.0 / 8.0 * 0.91) - 1.0).abs() < 1e-2, "node {node}: tip / EB = {ratio}");
    }
}

/// scenes/fold_strip.toml: the flipped half lands on the fixed half: the tip (node 20) ends
/// over it (x < 0.05 m) at a positive height below d_hat = 0.5 mm (header: x = 2.5e-3 m,
/// z = 4.96e-4 m; tests/self_contact.rs checks every step for crossings).
#[test]
fn fold_strip_lands_on_its_fixed_half_within_d_hat() {
    // offset = 0: the tip height is asserted against d_hat as a mid-surface distance (the
    // scene's default offset, the thickness 0.1 mm, lifts it by about that much).
    let (_d, s, _) = run_scene("scenes/fold_strip.toml", &["terms.2.offset=0.0"]);
    let (node, p) = tracked(&s)[0];
    assert_eq!(node, 20);
    assert!(p[0] < 0.05 && p[2] > 0.0 && p[2] < 5e-4, "tip at {p:?}");
}

/// scenes/twisted_ribbon.toml on a coarse mesh (41 x 3 nodes) through its twist phase
/// (3 turns in 2 s): it runs, and the tracked corner of the turned end is back where it
/// started after three whole turns (the motion's Rodrigues rotation by 6 pi: to round-off);
/// tests/twisted_ribbon.rs checks every step for crossings and measures the contact.
#[test]
fn twisted_ribbon_turns_its_end_by_three_whole_turns() {
    let set = ["mesh.rectangle.nx=41", "mesh.rectangle.ny=3", "stepper.end_time=2.0"];
    let (_d, s, _) = run_scene("scenes/twisted_ribbon.toml", &set);
    let (node, p) = tracked(&s)[0];
    assert_eq!(node, 40);
    assert!((p[0] - 0.25).abs() < 1e-12 && p[1].abs() < 1e-12 && p[2].abs() < 1e-12, "corner at {p:?}");
}

/// scenes/drape_mesh_obstacle.toml: the sheet hangs over the OBJ pyramid: node 119, the
/// nearest to the apex (4.7 mm off its axis), ends just below the apex (the sheet's
/// triangles over it hold it: -2.28e-3 m measured), the corner node 0 below the base
/// (z < -0.03 m; -5.02e-2 m measured). tests/mesh_obstacle.rs checks every step for
/// crossings. A missing obstacle file is a located error.
#[test]
fn drape_mesh_obstacle_hangs_over_the_pyramid_apex() {
    let (_d, s, _) = run_scene("scenes/drape_mesh_obstacle.toml", &[]);
    let t = tracked(&s);
    let (corner, near) = (t[0], t[1]);
    assert_eq!((corner.0, near.0), (0, 119));
    let off_axis = (near.1[0].powi(2) + near.1[1].powi(2)).sqrt();
    assert!(near.1[2] < 0.0 && near.1[2] > -5e-3 && off_axis > 3e-3, "node 119 at {:?}", near.1);
    assert!(corner.1[2] < -0.03, "corner at {:?}", corner.1);
    let (code, _, err) =
        lamina(&["check", "scenes/drape_mesh_obstacle.toml", "--set", "terms.2.shape.file=\"meshes/none.obj\""]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("scenes/drape_mesh_obstacle.toml")
            && err.contains("terms.2: term 2 (obstacle): shape.file:")
            && err.contains("meshes/none.obj"),
        "{err}"
    );
}

#[test]
fn cantilever_is_about_1_12_times_euler_bernoulli() {
    let (_d, s, _) = run_scene("scenes/cantilever.toml", &[]);
    let eb = 1000.0 * 1e-3 * 9.81 * 0.1f64.powi(4) / (8.0 * 1.5e9 * 1e-9 / 12.0);
    for (node, p) in tracked(&s) {
        let ratio = -p[2] / eb;
        assert!((ratio - 1.1197).abs() < 5e-4, "node {node}: tip / EB = {ratio}");
        assert!((p[0] - 0.1).abs() < 1e-5, "node {node} is a tip node: x = {}", p[0]);
    }
    assert_eq!(s["counts"]["nodes"], 2405);
}

/// The cantilever's tolerance, rtol x F = 1e-8 x 4.4e-6 N = 4.4e-14 N, lies below every
/// row's round-off floor (eps x 0.1 m x row stiffness >= 6e-11 N), so its static solve is
/// accepted at the floor (max|f| = 4.1e-11 N after 3 updates) and reported as such. The seed
/// plate's static solve meets its tolerance itself (its last update takes the residual from
/// ~1e-8 N to ~1e-14 N, below rtol x F) and is not.
#[test]
fn solves_accepted_at_the_round_off_floor_are_counted_and_printed() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, stdout, stderr) = lamina(&["run", "scenes/cantilever.toml", "--out", out]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("1 steps, 3 Newton iterations (1 accepted at the round-off floor, not the tolerance)"),
        "{stdout}"
    );
    assert_eq!(json(&dir.path().join("summary.json"))["statistics"]["floor_decided"], 1);
    let (_d, s, stdout) = run_scene("scenes/plate_4node.toml", &["integrator.kind=static"]);
    assert_eq!(s["statistics"]["floor_decided"], 0);
    assert!(!stdout.contains("round-off floor"), "{stdout}");
}

#[test]
fn shell_cap_runs_and_is_much_stiffer_than_flat() {
    let (_d, dynamic, _) = run_scene("scenes/shell_cap.toml", &["integrator.steps=10"]);
    assert_eq!(dynamic["statistics"]["steps"], 10);
    let (_d, shell, _) = run_scene("scenes/shell_cap.toml", &["integrator.kind=static"]);
    let (_d, flat, _) = run_scene("scenes/shell_cap.toml", &["integrator.kind=static", "mesh.cylinder_cap.radius=1e3"]);
    // Tip drop of the arc-bottom node (y = 0, z = 0 at rest) of the shell and the flat strip.
    let dz_shell = tracked(&shell)[0].1[2];
    let dz_flat = tracked(&flat)[0].1[2];
    assert!(dz_shell < 0.0 && dz_flat < 0.0);
    let ratio = dz_flat / dz_shell;
    assert!((ratio - STIFFENING).abs() < 0.01 * STIFFENING, "flat {dz_flat} / shell {dz_shell} = {ratio}");
}
/// Flat / shell tip drop of node 36, measured (scenes/shell_cap.toml header).
const STIFFENING: f64 = 16.539;

#[test]
fn dismech_shell_cantilever_matches_the_stepper_reference() {
    if lamina::testing::shared_mesh("equilateral_mesh_40.txt").is_none() {
        return;
    }
    let (dir, s, stdout) = run_scene("scenes/dismech_shell_cantilever.toml", &[]);
    assert_eq!(s["statistics"]["steps"], 80);
    assert_eq!(s["counts"]["nodes"], 451);
    assert_eq!(s["counts"]["fixed_dofs"], 150);
    let t = tracked(&s);
    assert_eq!(t.iter().map(|p| p.0).collect::<Vec<_>>(), vec![441, 443, 445, 447, 449]);
    let mean_z = t.iter().map(|p| p.1[2]).sum::<f64>() / 5.0;
    assert!((mean_z - -6.825421e-3).abs() < 1e-7, "tip z(0.8 s) = {mean_z}");
    // Tip z at t = 0.07 s from trajectory.csv (mean of the 5 nodes at step 7).
    let traj = std::fs::read_to_string(dir.path().join("trajectory.csv")).unwrap();
    let z7: Vec<f64> = traj
        .lines()
        .filter(|l| l.starts_with("7,0.07,"))
        .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(z7.len(), 5);
    let m7 = z7.iter().sum::<f64>() / 5.0;
    assert!((m7 - -1.019743e-2).abs() < 1e-7, "tip z(0.07 s) = {m7}");
    assert!(stdout.is_empty(), "--quiet prints nothing: {stdout}");
}

#[test]
fn plate_midedge_scene_against_kirchhoff_with_its_edge_rotations() {
    let (dir, s, _) = run_scene("scenes/plate_midedge.toml", &[]);
    // 441 nodes x 3 + 1240 edge rotations; 83 position DOFs fixed, no rotation.
    assert_eq!((s["counts"]["dofs"].as_u64(), s["counts"]["fixed_dofs"].as_u64()), (Some(2563), Some(83)));
    let w = -tracked(&s)[0].1[2];
    // Kirchhoff: w_c = 0.00406235 q a^4 / D, D = Y h^3 / (12 (1 - nu^2)); the union-jack
    // 20 x 20 mesh is +0.80 % above it (tests/plate.rs, second order): within 1 %.
    let d = 1e7 * 1e-9 / (12.0 * (1.0 - 0.09));
    let kirchhoff = 0.00406235 * 0.02 * 0.1f64.powi(4) / d;
    assert!((w / kirchhoff - 1.0).abs() < 1e-2, "w_c = {w} = {} x Kirchhoff", w / kirchhoff);
    let last = std::fs::read_dir(dir.path().join("frames")).unwrap().filter_map(|e| e.ok()).map(|e| e.path()).max();
    let frame = std::fs::read_to_string(last.unwrap()).unwrap();
    assert!(frame.contains("Name=\"edge_rotation\" NumberOfComponents=\"3\""), "no edge_rotation cell data");
    let state = std::fs::read_to_string(dir.path().join("state.json")).unwrap();
    let st: serde_json::Value = serde_json::from_str(&state).unwrap();
    assert_eq!(st["q"].as_array().unwrap().len(), 2563, "state.json holds every DOF");
    let (code, stdout, _) = lamina(&["check", "scenes/plate_midedge.toml"]);
    assert_eq!(code, 0);
    assert!(stdout.contains("DOF groups: 1323 position (m, 83 fixed), 1240 edge_rotation (rad, 0 fixed)"), "{stdout}");
    // edge_dofs = "fixed" on the supports: every boundary edge's rotation fixed (80 edges).
    let (_, s2, _) = run_scene(
        "scenes/plate_midedge.toml",
        &[
            "boundary.fix.0.edge_dofs=\"fixed\"",
            "boundary.fix.1.edge_dofs=\"fixed\"",
            "boundary.fix.2.edge_dofs=\"fixed\"",
            "boundary.fix.3.edge_dofs=\"fixed\"",
        ],
    );
    assert_eq!(s2["counts"]["fixed_dofs"].as_u64(), Some(83 + 80));
    let w2 = -tracked(&s2)[0].1[2];
    assert!(w2 < w, "fixed rotations stiffen the support: {w2} vs {w}");
}

#[test]
fn dismech_midedge_cantilever_with_its_edge_rotations() {
    if lamina::testing::shared_mesh("equilateral_mesh_40.txt").is_none() {
        return;
    }
    let (dir, s, _) = run_scene("scenes/dismech_midedge_cantilever.toml", &[]);
    // 1353 position DOFs + one rotation per edge (1259 edges), 150 fixed (the clamped nodes).
    assert_eq!((s["counts"]["dofs"].as_u64(), s["counts"]["edges"].as_u64()), (Some(2612), Some(1259)));
    assert_eq!(s["counts"]["fixed_dofs"], 150);
    assert_eq!(s["statistics"]["steps"], 80);
    // Exact AD Hessians, the rotations solved with the positions: at most 4 Newton updates a
    // step at tol 1e-10 N (measured 195 in all, 4 at most).
    assert!(s["statistics"]["max_newton_iterations"].as_u64().unwrap() <= 4, "{}", s["statistics"]);
    let mean_z = tracked(&s).iter().map(|p| p.1[2]).sum::<f64>() / 5.0;
    // Regression value (this scene's own run, -5.992942e-3 m); the independent checks are the
    // static equilibrium below and tests/midedge.rs (this strip's aspect gives 0.98 x
    // Euler-Bernoulli at nu = 0.5). Py-DiSMech's mid-edge model gives -5.8815e-3 m here (1.9 %
    // stiffer: its curvature is linearized about a reference lagged by a step).
    assert!((mean_z - -5.992942e-3).abs() < 1e-8, "tip z(0.8 s) = {mean_z}");
    let (_, st, _) = run_scene("scenes/dismech_midedge_cantilever.toml", &["integrator.kind=static"]);
    let static_z = tracked(&st).iter().map(|p| p.1[2]).sum::<f64>() / 5.0;
    // Implicit Euler has damped the motion to within 2e-4 of the static tip by 0.8 s.
    assert!((mean_z / static_z - 1.0).abs() < 2e-4, "dynamic {mean_z}, static {static_z}");
    // The frames carry the rotations (3 per triangle) and the mean curvature per triangle.
    let frame = std::fs::read_to_string(dir.path().join("frames/frame_00080.vtu")).unwrap();
    for name in ["Name=\"edge_rotation\" NumberOfComponents=\"3\"", "Name=\"mean_curvature\""] {
        assert!(frame.contains(name), "{name} missing");
    }
}

#[test]
fn check_and_info_summarise_without_running() {
    let (code, stdout, _) = lamina(&["check", "scenes/plate_4node.toml"]);
    assert_eq!(code, 0);
    assert!(stdout.contains("4 nodes, 2 triangles, 5 edges, 1 hinges; 12 DOFs, 9 fixed, 3 free"), "{stdout}");
    assert!(stdout.contains("Hessian 6 non-zeros"), "{stdout}");
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("sq.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n").unwrap();
    let (code, stdout, _) = lamina(&["info", obj.to_str().unwrap()]);
    assert_eq!(code, 0);
    assert!(
        stdout.contains("4 nodes, 2 triangles, 5 edges (1 interior = hinges, 4 boundary), 1 boundary loops"),
        "{stdout}"
    );
    assert!(!dir.path().join("out").exists());
}

// ---------------------------------------------------------------------------------------
// Bad input: exit code 2, a message naming the problem, no panic.
// ---------------------------------------------------------------------------------------

/// A valid scene on a mesh file `m.txt` next to it.
const SCENE: &str = r#"[mesh]
path = "m.txt"

[material]
youngs_modulus = 1e7
thickness = 1e-3

[mass]
density = 1000.0

[boundary]
fixed_nodes = [0, 1]

[loads]
gravity = [0.0, 0.0, -9.81]

[stepper]
dt = 0.01
end_time = 0.02

[output]
track = [2]
"#;

const MESH: &str = "*Nodes\n0,0,0\n0.01,0,0\n0.005,0.01,0\n0.005,-0.01,0\n*Triangles\n1,2,3\n2,1,4\n";

/// Write `scene` and `mesh` into a temporary folder, run `lamina run s.toml [--set ...]`
/// there and return (code, stderr).
fn bad(scene: &str, mesh: Option<&str>, set: &[&str]) -> (i32, String) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("s.toml"), scene).unwrap();
    if let Some(m) = mesh {
        std::fs::write(dir.path().join("m.txt"), m).unwrap();
    }
    let mut args = vec!["run", "s.toml", "--quiet"];
    for s in set {
        args.push("--set");
        args.push(s);
    }
    let (code, _, stderr) = lamina_in(dir.path(), &args);
    (code, stderr)
}

fn expect_bad(scene: &str, mesh: Option<&str>, set: &[&str], needles: &[&str]) {
    let (code, stderr) = bad(scene, mesh, set);
    assert_eq!(code, 2, "expected exit 2 for {needles:?}, got {code}:\n{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "stderr lacks {n:?}:\n{stderr}");
    }
}

#[test]
fn the_valid_base_scene_runs() {
    let (code, stderr) = bad(SCENE, Some(MESH), &[]);
    assert_eq!(code, 0, "{stderr}");
}

#[test]
fn unknown_missing_and_mistyped_keys_give_file_line_and_column() {
    expect_bad(&SCENE.replace("dt = 0.01", "dtt = 0.01"), Some(MESH), &[], &["s.toml:18:1", "unknown field `dtt`"]);
    expect_bad(&SCENE.replace("thickness = 1e-3\n", ""), Some(MESH), &[], &["s.toml:4:1", "missing field `thickness`"]);
    expect_bad(&SCENE.replace("youngs_modulus = 1e7", "material = 3"), Some(MESH), &[], &["unknown field `material`"]);
    expect_bad(
        &SCENE.replace("youngs_modulus = 1e7", "youngs_modulus = \"stiff\""),
        Some(MESH),
        &[],
        &["s.toml:5:18", "invalid type: string \"stiff\", expected f64"],
    );
    expect_bad(SCENE, Some(MESH), &["stepper.dt=fast"], &["--set stepper.dt=fast", "invalid type"]);
    expect_bad(SCENE, Some(MESH), &["stepper.dt"], &["--set stepper.dt", "expected KEY=VALUE"]);
    expect_bad("[mesh\n", None, &[], &["s.toml:1:6"]);
    let (code, _, stderr) = lamina(&["run", "no/such/scene.toml"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("no/such/scene.toml: file not found"), "{stderr}");
}

#[test]
fn bad_mesh_files_name_the_file_and_line() {
    expect_bad(SCENE, None, &[], &["m.txt: file not found"]);
    expect_bad(SCENE, Some(""), &[], &["m.txt: file is empty"]);
    expect_bad(SCENE, Some("*Nodes\n0,0,0\n0.01;0\n"), &[], &["m.txt:3: malformed line '0.01;0'", "x,y,z"]);
    expect_bad(SCENE, Some(&MESH.replace("1,2,3", "0,1,2")), &[], &["m.txt:7:", "node index 0", "1-based"]);
    expect_bad(
        SCENE,
        Some(&MESH.replace("2,1,4", "2,1,5")),
        &[],
        &["m.txt:8:", "node index 5", "out of range", "4 nodes"],
    );
    // A third triangle on edge (1, 2): non-manifold.
    let nm = "*Nodes\n0,0,0\n0.01,0,0\n0.005,0.01,0\n0.005,-0.01,0\n0.005,0,0.01\n*Triangles\n1,2,3\n2,1,4\n1,2,5\n";
    expect_bad(SCENE, Some(nm), &[], &["m.txt:10: invalid mesh", "edge (1, 2) is non-manifold"]);
    // Node 4 on the segment 1-2: a zero-area triangle.
    let deg = MESH.replace("0.005,-0.01,0", "0.005,0,0");
    expect_bad(SCENE, Some(&deg), &[], &["m.txt:8: invalid mesh", "degenerate"]);
    expect_bad(SCENE, Some(&MESH.replace("0.005,-0.01,0", "0.005,-0.01,inf")), &[], &["m.txt:5: malformed line"]);
    // The same through OBJ.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("s.toml"), SCENE.replace("m.txt", "m.obj")).unwrap();
    std::fs::write(dir.path().join("m.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n").unwrap();
    let (code, _, stderr) = lamina_in(dir.path(), &["run", "s.toml"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("m.obj:4: node index 0"), "{stderr}");
}

#[test]
fn physically_invalid_values_are_rejected_by_key() {
    let m = Some(MESH);
    expect_bad(SCENE, m, &["material.youngs_modulus=0"], &["material.youngs_modulus: 0 Pa is invalid", "> 0"]);
    expect_bad(
        &SCENE.replace("youngs_modulus = 1e7", "youngs_modulus = -1e7"),
        m,
        &[],
        &["s.toml:5:1: material.youngs_modulus: -10000000 Pa is invalid"],
    );
    expect_bad(
        &SCENE.replace("thickness = 1e-3", "thickness = 0.0"),
        m,
        &[],
        &["s.toml:6:1: material.thickness: 0 m is invalid"],
    );
    expect_bad(&SCENE.replace("dt = 0.01", "dt = -0.01"), m, &[], &["s.toml:18:1: stepper.dt: -0.01 s is invalid"]);
    expect_bad(
        &SCENE.replace("youngs_modulus = 1e7", "youngs_modulus = nan"),
        m,
        &[],
        &["material.youngs_modulus: NaN Pa is invalid"],
    );
    expect_bad(SCENE, m, &["loads.gravity=[0.0, 0.0, inf]"], &["gravity (m/s^2) = inf is invalid", "finite"]);
    expect_bad(
        &SCENE.replace("density = 1000.0", "density = -1.0"),
        m,
        &[],
        &["s.toml:9:1: mass.density: -1 kg/m^3 is invalid"],
    );
    expect_bad(SCENE, m, &["stepper.end_time=-1"], &["end_time = -1 s is invalid"]);
}

#[test]
fn boundary_and_tracking_mistakes_are_rejected() {
    let m = Some(MESH);
    let sel = SCENE.replace("fixed_nodes = [0, 1]", "fixed_nodes = [0]\n[[boundary.fix]]\nx_min = 0.5");
    expect_bad(&sel, m, &[], &["boundary.fix.0", "selects no node", "x >= 0.5"]);
    expect_bad(SCENE, m, &["boundary.fixed_nodes=[0, 1, 2, 3]"], &["no free DOF"]);
    expect_bad(SCENE, m, &["boundary.fixed_nodes=[0, 9]"], &["fixed node 9 does not exist"]);
    expect_bad(SCENE, m, &["output.track=[7]"], &["output.track", "tracked node 7 does not exist", "4 nodes"]);
    expect_bad(&SCENE.replace("track = [2]", "track = [-1]"), m, &[], &["s.toml:22:10", "invalid value: integer `-1`"]);
}

#[test]
fn a_solver_failure_exits_1_and_keeps_the_outputs_so_far() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("s.toml"), SCENE).unwrap();
    std::fs::write(dir.path().join("m.txt"), MESH).unwrap();
    // One Newton iteration cannot converge the second step of a falling plate.
    let (code, _, stderr) = lamina_in(
        dir.path(),
        &["run", "s.toml", "--out", "o", "--set", "stepper.newton.max_iterations=1", "--set", "stepper.end_time=0.05"],
    );
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("solver failed after 0 completed steps (t = 0 s), residual"), "{stderr}");
    assert!(stderr.contains("no convergence in 1 iterations"), "{stderr}");
    let s = json(&dir.path().join("o/summary.json"));
    assert_eq!(s["status"], "failed");
    assert!(s["error"].as_str().unwrap().contains("no convergence"));
    // The initial state was written and is valid.
    let traj = std::fs::read_to_string(dir.path().join("o/trajectory.csv")).unwrap();
    assert_eq!(traj, "step,t,node,x,y,z\n0,0,2,0.005,0.01,0\n");
    assert!(dir.path().join("o/frames/frame_00000.vtu").exists());
}

#[test]
fn the_readme_example_scene_is_valid_and_runs() {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let from = readme.find("## Scene files").expect("README has a 'Scene files' section");
    let start = readme[from..].find("```toml\n").unwrap() + from + "```toml\n".len();
    let end = readme[start..].find("```").unwrap() + start;
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("example.toml"), &readme[start..end]).unwrap();
    let (code, stdout, stderr) = lamina_in(dir.path(), &["check", "example.toml"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("2405 nodes") && stdout.contains("bend           6588 stencils, backend analytic"),
        "{stdout}"
    );
    let (code, _, stderr) =
        lamina_in(dir.path(), &["run", "example.toml", "--quiet", "--out", "o", "--set", "integrator.steps=2"]);
    assert_eq!(code, 0, "{stderr}");
    let s = json(&dir.path().join("o/summary.json"));
    assert_eq!(s["statistics"]["steps"], 2);
}

/// Cells of the markdown table rows of `md` whose first cell is `first`.
fn table_rows<'a>(md: &'a str, first: &str) -> Vec<Vec<&'a str>> {
    md.lines()
        .filter(|l| l.starts_with('|'))
        .map(|l| l.trim_matches('|').split('|').map(str::trim).collect::<Vec<_>>())
        .filter(|c| c[0] == first)
        .collect()
}

#[test]
fn tradeoff_quick_writes_the_tables_and_the_plot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, stdout, stderr) = lamina(&["tradeoff", "--quick", "--out", out]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("tradeoff.md") && stdout.contains("tradeoff.png"), "{stdout}");
    let png = std::fs::read(dir.path().join("tradeoff.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let md = std::fs::read_to_string(dir.path().join("tradeoff.md")).unwrap();
    // Static table: 2 levels (4, 8 rows) x 12 configurations (3 exact backends, 2 Gauss-Newton,
    // analytic projected; loose and tight), every one converged; the reference is 8 rows, analytic, exact, tight.
    let (r4, r8) = (table_rows(&md, "4"), table_rows(&md, "8"));
    assert_eq!((r4.len(), r8.len()), (12, 12), "{md}");
    assert!(r4.iter().chain(&r8).all(|c| c.len() == 11 && c[5] != "failed"), "{md}");
    let reference: Vec<_> = r8.iter().filter(|c| c[10] == "R P").collect();
    assert_eq!(reference.len(), 1);
    assert_eq!((reference[0][2], reference[0][3]), ("analytic / exact", "tight (rtol 1e-12)"));
    assert!(r4.iter().chain(&r8).any(|c| c[10] == "P" || c[10] == "R P"));
    let ratio = |rows: &[Vec<&str>], cfg: &str, tol: &str| -> f64 {
        rows.iter().find(|c| c[2] == cfg && c[3].starts_with(tol)).unwrap()[7].parse().unwrap()
    };
    // 4 rows (cell ~ L/35): tip/EB = 1.1694 measured, 4 % above the narrow-strip limit 1.125
    // (the clamp and the coarse width); +-0.002 covers the solver's tolerance many times over.
    let coarse = ratio(&r4, "analytic / exact", "tight");
    assert!((coarse - 1.1694).abs() < 2e-3, "4 rows: tip/EB {coarse}");
    // 8 rows: inside the discrete model's band 1.10-1.125 (measured 1.1198), for every backend
    // and mode: fd and Gauss-Newton change the tip by < 1e-5 relative.
    for c in &r8 {
        let r: f64 = c[7].parse().unwrap();
        assert!((r - 1.1198).abs() < 1e-3 && c[8] == "0", "8 rows {c:?}");
    }
    // Dynamic table: omega dt = 0.1 and 1; frequency and damping as implicit Euler predicts.
    for (wdt, tol_f, tol_d) in [("0.1", 2e-3, 0.01), ("1", 5e-3, 0.05)] {
        let rows = table_rows(&md, wdt);
        assert_eq!(rows.len(), 1, "{md}");
        let c = &rows[0];
        let (f, fp, d, dp): (f64, f64, f64, f64) =
            (c[5].parse().unwrap(), c[6].parse().unwrap(), c[7].parse().unwrap(), c[8].parse().unwrap());
        assert!((f / fp - 1.0).abs() < tol_f, "omega dt {wdt}: frequency {f} vs {fp}");
        assert!((d / dp - 1.0).abs() < tol_d, "omega dt {wdt}: amplitude per period {d} vs {dp}");
    }
    // omega dt = 0.1 keeps 0.7315 of the amplitude per period (DESIGN.md).
    let d: f64 = table_rows(&md, "0.1")[0][8].parse().unwrap();
    assert!((d - 0.7315).abs() < 1e-3, "{d}");
    // Robustness: three cases x (exact, Gauss-Newton, projected), each reported (converged or not).
    let robust = md.lines().filter(|l| l.starts_with("| (a)") || l.starts_with("| (b)") || l.starts_with("| (c)"));
    let robust: Vec<_> = robust.collect();
    assert_eq!(robust.len(), 9, "{md}");
    assert!(robust.iter().all(|l| l.contains("| yes |") || l.contains("| no: ")), "{md}");
}

/// The example program with a term kind of its own (`examples/custom_energy.rs`); `cargo test`
/// builds the examples beside the `lamina` binary.
fn custom_energy_exe() -> PathBuf {
    let lamina = PathBuf::from(env!("CARGO_BIN_EXE_lamina"));
    lamina.parent().unwrap().join("examples").join(format!("custom_energy{}", std::env::consts::EXE_SUFFIX))
}

fn custom_energy(args: &[&str]) -> (i32, String, String) {
    let exe = custom_energy_exe();
    assert!(
        exe.exists(),
        "{} not built: `cargo test --release` builds the examples (or `cargo build --release --example custom_energy`)",
        exe.display()
    );
    let out = Command::new(&exe).current_dir(repo()).args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "panic in custom_energy {args:?}:\n{stderr}");
    (out.status.code().unwrap_or(-1), stdout, stderr)
}

/// The values of the point or cell data array `name` of a VTU file (any encoding), read by
/// vtkio.
fn vtu_array(path: &std::path::Path, name: &str) -> Vec<f64> {
    use vtkio::model::{Attribute, DataSet, Piece};
    let vtk = vtkio::Vtk::import(path).unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
    let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else { panic!("not an unstructured grid") };
    let Piece::Inline(piece) = &pieces[0] else { panic!("not an inline piece") };
    piece
        .data
        .point
        .iter()
        .chain(&piece.data.cell)
        .find_map(|a| match a {
            Attribute::DataArray(d) if d.name == name => d.data.cast_into::<f64>(),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no {name} in {}", path.display()))
}

#[test]
fn a_users_term_kind_runs_from_a_scene_through_the_whole_command_line() {
    // The scene's closed form (its header): s = F h / k = 10 * 0.01 / 0.5 = 0.2, y = 0.012 m,
    // energy k s^2 = 0.02 J, 0.01 J per triangle = 200 J/m^2 of rest area 5e-5 m^2.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, stdout, stderr) = custom_energy(&["run", "examples/area_square.toml", "--out", out]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("node 2 at equilibrium: x = 1.000000000e-2 m, y = 1.200000000e-2 m"), "{stdout}");
    // energy.csv: a column named after the term, the closed-form value in the last row.
    let csv = std::fs::read_to_string(dir.path().join("energy.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "area").expect("an area column");
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    let e: f64 = last[col].parse().unwrap();
    assert!((e - 0.02).abs() < 1e-12, "area energy {e} J");
    // The VTU cell data of the last frame.
    for d in vtu_array(&dir.path().join("frames/frame_00001.vtu"), "area_energy_density") {
        assert!((d - 200.0).abs() < 1e-9, "density {d} J/m^2");
    }
    // summary.json: kind, parameters, backend.
    let s = json(&dir.path().join("summary.json"));
    assert_eq!(s["status"], "completed");
    let t = &s["terms"][0];
    assert_eq!(
        (t["name"].as_str(), t["kind"].as_str(), t["backend"].as_str()),
        (Some("area"), Some("area"), Some("ad"))
    );
    assert_eq!(t["params"]["stiffness"], 0.5);
    assert_eq!(t["hessian"], "exact");
    let y = tracked(&s)[0].1[1];
    assert!((y - 0.012).abs() < 1e-15, "y = {y} m");
    // The program has every subcommand, and lamina's own kinds beside its own.
    let (code, stdout, _) = custom_energy(&["kinds"]);
    assert_eq!(code, 0);
    let kinds: Vec<&str> = stdout.lines().map(|l| l.split_whitespace().next().unwrap()).collect();
    // lamina's own kinds (their list is asserted once, in the registry's tests) and `area`.
    let builtin = lamina::energy::Registry::builtin().kinds();
    let mut with_area = builtin.clone();
    with_area.push("area");
    with_area.sort_unstable();
    assert_eq!(kinds, with_area);
    let (code, stdout, _) = custom_energy(&["check", "examples/area_square.toml"]);
    assert_eq!(code, 0);
    assert!(stdout.contains("backend ad, hessian exact (kind area, {\"stiffness\":0.5})"), "{stdout}");
    assert!(stdout.contains("ok: the scene is valid"), "{stdout}");
    // Bad kinds and parameters are located errors.
    let (code, _, stderr) = custom_energy(&["check", "examples/area_square.toml", "--set", "terms.0.kind=areaa"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("(--set terms.0.kind=areaa): terms.0.kind:"), "{stderr}");
    assert!(
        stderr.contains(&format!("unknown term kind \"areaa\"; registered kinds: {}", with_area.join(", "))),
        "{stderr}"
    );
    let (code, _, stderr) = custom_energy(&["check", "examples/area_square.toml", "--set", "terms.0.stiffnes=1"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("terms.0.stiffnes: term 0 (area): term kind \"area\": unknown field `stiffnes`"),
        "{stderr}"
    );
    // The plain lamina binary does not know the kind, and says where it is named.
    let (code, _, stderr) = lamina(&["check", "examples/area_square.toml"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("area_square.toml:8:") && stderr.contains(&format!("registered kinds: {}", builtin.join(", "))),
        "{stderr}"
    );
}

/// `reactions.csv` rows `(step, t, group, [fx, fy, fz])`, after checking the header.
fn reactions(dir: &Path) -> Vec<(u64, f64, String, [f64; 3])> {
    let text = std::fs::read_to_string(dir.join("reactions.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("step,t,group,fx,fy,fz"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 6, "{l}");
            let v = |k: usize| f[k].parse::<f64>().unwrap();
            (f[0].parse().unwrap(), v(1), f[2].to_string(), [v(3), v(4), v(5)])
        })
        .collect()
}

/// The static cantilever: the clamp (selector 0, x <= 0: two node layers of 17 nodes, 102
/// DOFs) carries the strip's whole weight, total mass x 9.81 m/s^2, upward, to 1e-9 relative,
/// in summary.json and in the last rows of reactions.csv (step 0, the unloaded initial
/// state: zero); horizontal totals below 1e-9 of the weight.
#[test]
fn cantilever_reactions_balance_its_weight() {
    let (dir, s, _) = run_scene("scenes/cantilever.toml", &[]);
    let weight = s["counts"]["total_mass"].as_f64().unwrap() * 9.81;
    let r = &s["final"]["reactions"];
    let total = ["fx", "fy", "fz"].map(|k| r["total"][k].as_f64().unwrap());
    assert!((total[2] - weight).abs() < 1e-9 * weight, "Rz = {} N vs m g = {weight} N", total[2]);
    assert!(total[0].abs() < 1e-9 * weight && total[1].abs() < 1e-9 * weight, "{total:?}");
    assert_eq!(r["total"]["dofs"], 102);
    assert_eq!(r["groups"][0]["group"], "boundary.fix.0");
    assert_eq!(r["groups"][0]["dofs"], 102);
    assert_eq!(r["groups"].as_array().unwrap().len(), 1);
    let rows = reactions(dir.path());
    let keys: Vec<(u64, f64, &str)> = rows.iter().map(|r| (r.0, r.1, r.2.as_str())).collect();
    assert_eq!(
        keys,
        vec![(0, 0.0, "boundary.fix.0"), (0, 0.0, "total"), (1, 1.0, "boundary.fix.0"), (1, 1.0, "total")]
    );
    assert_eq!(rows[0].3, [0.0; 3]);
    // The csv's last total is the summary's (1e-15: serde_json's float parsing is not
    // always correctly rounded).
    for c in 0..3 {
        assert!((rows[3].3[c] - total[c]).abs() <= 1e-15 * weight, "{:?} vs {total:?}", rows[3].3);
    }
    assert!(s["outputs"].as_array().unwrap().iter().any(|f| f == "reactions.csv"));
}

/// A dynamic run records the reactions at every output step (every 2 steps, and the last):
/// steps 0, 2, 4, 6, 7 for the seed plate cut to 7 steps, two rows each (its
/// `boundary.fixed_nodes` and the total, equal). At step 0 the sheet is unstressed and each
/// support carries its own node's weight: 3 x 2.5 g x 9.81 m/s^2 = 0.073575 N (1e-15).
#[test]
fn dynamic_runs_record_reactions_at_every_output_step() {
    let (dir, s, _) = run_scene("scenes/plate_4node.toml", &["integrator.steps=7", "output.every=2"]);
    let rows = reactions(dir.path());
    let keys: Vec<(u64, &str)> = rows.iter().map(|r| (r.0, r.2.as_str())).collect();
    let mut want = Vec::new();
    for step in [0, 2, 4, 6, 7] {
        want.push((step, "boundary.fixed_nodes"));
        want.push((step, "total"));
    }
    assert_eq!(keys, want);
    for pair in rows.chunks(2) {
        assert_eq!(pair[0].3, pair[1].3, "step {}", pair[0].0);
        assert!((pair[0].1 - 0.01 * pair[0].0 as f64).abs() < 1e-15, "t = {}", pair[0].1);
    }
    assert!((rows[0].3[2] - 0.073575).abs() < 1e-15, "{:?}", rows[0].3);
    // The node swings: the reaction at step 7 differs from the static 0.0981 N.
    let last = rows.last().unwrap().3;
    assert!((last[2] - 0.0981).abs() > 1e-3, "{last:?}");
    let fz = s["final"]["reactions"]["total"]["fz"].as_f64().unwrap();
    assert!((fz - last[2]).abs() < 1e-15 * last[2], "summary {fz} vs csv {}", last[2]);
}

/// Groups: a selector fixing only z of node 2, `fixed_nodes` [0, 1] and `fixed_dofs` x, y of
/// node 2 (DOFs 6, 7), static, tightly solved. The selector's group has no x, y component,
/// the `fixed_dofs` group no z (exactly 0); the groups do not overlap, so they sum to the
/// total, which carries the 4 nodes' weight 0.0981 N (1e-9 relative).
#[test]
fn reactions_are_grouped_by_selector_fixed_nodes_and_fixed_dofs() {
    let set = [
        "integrator.kind=static",
        "static.newton.rtol=1e-13",
        "boundary.fixed_nodes=[0, 1]",
        "boundary.fix=[{ nodes = [2], axes = [\"z\"] }]",
        "boundary.fixed_dofs=[6, 7]",
    ];
    let (dir, s, _) = run_scene("scenes/plate_4node.toml", &set);
    let rows: Vec<_> = reactions(dir.path()).into_iter().filter(|r| r.0 == 1).collect();
    let names: Vec<&str> = rows.iter().map(|r| r.2.as_str()).collect();
    assert_eq!(names, vec!["boundary.fix.0", "boundary.fixed_nodes", "boundary.fixed_dofs", "total"]);
    let dofs: Vec<u64> = (0..3).map(|k| s["final"]["reactions"]["groups"][k]["dofs"].as_u64().unwrap()).collect();
    assert_eq!(dofs, vec![1, 6, 2]);
    assert_eq!(s["final"]["reactions"]["total"]["dofs"], 9);
    assert_eq!((rows[0].3[0], rows[0].3[1], rows[2].3[2]), (0.0, 0.0, 0.0));
    for c in 0..3 {
        let sum = rows[0].3[c] + rows[1].3[c] + rows[2].3[c];
        assert!((sum - rows[3].3[c]).abs() < 1e-15, "component {c}: {sum} vs {}", rows[3].3[c]);
    }
    assert!((rows[3].3[2] - 0.0981).abs() < 1e-9 * 0.0981, "{:?}", rows[3].3);
    assert!(rows[0].3[2] > 0.0 && rows[1].3[2] > 0.0);
}

/// Exit code and stderr of `lamina args...` whose stdout reader goes away at once (as
/// `lamina ... | head -0` would).
fn lamina_with_closed_stdout(args: &[&str]) -> (i32, String) {
    use std::io::Read;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_lamina"))
        .current_dir(repo())
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let mut stderr = String::new();
    child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    let status = child.wait().unwrap();
    (status.code().unwrap_or(-1), stderr)
}

#[test]
fn a_closed_stdout_stops_the_printing_without_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, stderr) = lamina_with_closed_stdout(&["run", "scenes/plate_4node.toml", "--out", out]);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(stderr, "");
    let s = json(&dir.path().join("summary.json"));
    assert_eq!(s["status"], "completed");
    assert_eq!(s["statistics"]["steps"], 500);
    for args in [&["check", "scenes/plate_4node.toml"][..], &["kinds"][..]] {
        let (code, stderr) = lamina_with_closed_stdout(args);
        assert!(!stderr.contains("panicked"), "lamina {args:?}: {stderr}");
        assert_eq!(code, 0, "lamina {args:?}: {stderr}");
        assert_eq!(stderr, "", "lamina {args:?}");
    }
}

#[test]
fn nodes_near_and_in_a_box_on_the_seed_plate() {
    let (code, stdout, stderr) = lamina(&["nodes", "scenes/plate_4node.toml", "--near", "0.005,0,0", "--count", "4"]);
    assert_eq!(code, 0, "{stderr}");
    // Nodes 0 and 1 tie at 5 mm, nodes 2 and 3 at 10 mm: ties go by id.
    assert_eq!(
        stdout,
        "node 0: x = 0.000000000e0 m, y = 0.000000000e0 m, z = 0.000000000e0 m, distance = 5.000000000e-3 m\n\
         node 1: x = 1.000000000e-2 m, y = 0.000000000e0 m, z = 0.000000000e0 m, distance = 5.000000000e-3 m\n\
         node 2: x = 5.000000000e-3 m, y = 1.000000000e-2 m, z = 0.000000000e0 m, distance = 1.000000000e-2 m\n\
         node 3: x = 5.000000000e-3 m, y = -1.000000000e-2 m, z = 0.000000000e0 m, distance = 1.000000000e-2 m\n"
    );
    // --count defaults to 1; distance sqrt(2) mm.
    let (code, stdout, _) = lamina(&["nodes", "scenes/plate_4node.toml", "--near", "0.011,0.001,0"]);
    assert_eq!(code, 0);
    assert_eq!(
        stdout,
        "node 1: x = 1.000000000e-2 m, y = 0.000000000e0 m, z = 0.000000000e0 m, distance = 1.414213562e-3 m\n"
    );
    // The box is inclusive (x = 0.005 m exactly on both bounds), sorted by id.
    let (code, stdout, _) = lamina(&["nodes", "scenes/plate_4node.toml", "--box", "0.005,0.005,-1,1,-1,1"]);
    assert_eq!(code, 0);
    assert_eq!(
        stdout,
        "node 2: x = 5.000000000e-3 m, y = 1.000000000e-2 m, z = 0.000000000e0 m\n\
         node 3: x = 5.000000000e-3 m, y = -1.000000000e-2 m, z = 0.000000000e0 m\n"
    );
}

#[test]
fn nodes_of_a_translated_rectangle_are_numbered_row_by_row() {
    // 3 x 2 nodes on [0, 0.2] x [0, 0.1] m, moved by 0.5 m along x: node (i, j) = j nx + i.
    let set =
        ["--set", "mesh.rectangle={ nx = 3, ny = 2, lx = 0.2, ly = 0.1 }", "--set", "mesh.translate=[0.5, 0.0, 0.0]"];
    let mut args = vec!["nodes", "scenes/plate_4node.toml"];
    args.extend_from_slice(&set);
    let mut near = args.clone();
    near.extend_from_slice(&["--near", "0.6,0.09,0", "--count", "2"]);
    let (code, stdout, stderr) = lamina(&near);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(
        stdout,
        "node 4: x = 6.000000000e-1 m, y = 1.000000000e-1 m, z = 0.000000000e0 m, distance = 1.000000000e-2 m\n\
         node 1: x = 6.000000000e-1 m, y = 0.000000000e0 m, z = 0.000000000e0 m, distance = 9.000000000e-2 m\n"
    );
    let mut bx = args.clone();
    bx.extend_from_slice(&["--box", "0.6,0.7,0,0.1,0,0"]);
    let (code, stdout, stderr) = lamina(&bx);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(
        stdout,
        "node 1: x = 6.000000000e-1 m, y = 0.000000000e0 m, z = 0.000000000e0 m\n\
         node 2: x = 7.000000000e-1 m, y = 0.000000000e0 m, z = 0.000000000e0 m\n\
         node 4: x = 6.000000000e-1 m, y = 1.000000000e-1 m, z = 0.000000000e0 m\n\
         node 5: x = 7.000000000e-1 m, y = 1.000000000e-1 m, z = 0.000000000e0 m\n"
    );
}

#[test]
fn bad_nodes_arguments_exit_2_with_one_line() {
    let p = "scenes/plate_4node.toml";
    for (args, message) in [
        (vec!["nodes", p], "error: give --near x,y,z [--count k] or --box xmin,xmax,ymin,ymax,zmin,zmax\n"),
        (
            vec!["nodes", p, "--near", "1,2"],
            "error: --near 1,2: expected x,y,z (3 comma-separated finite numbers, m)\n",
        ),
        (
            vec!["nodes", p, "--near", "1,2,nan"],
            "error: --near 1,2,nan: expected x,y,z (3 comma-separated finite numbers, m)\n",
        ),
        (vec!["nodes", p, "--near", "0,0,0", "--count", "0"], "error: --count 0: expected >= 1\n"),
        (vec!["nodes", p, "--near", "0,0,0", "--box", "0,1,0,1,0,1"], "error: give either --near or --box, not both\n"),
        (vec!["nodes", p, "--box", "0,1,0,1,0,1", "--count", "2"], "error: --count goes with --near, not --box\n"),
        (
            vec!["nodes", p, "--box", "0,1,0.5,-0.5,0,1"],
            "error: --box 0,1,0.5,-0.5,0,1: ymin = 0.5 > ymax = -0.5: expected min <= max\n",
        ),
        (
            vec!["nodes", p, "--box", "0,1,0,1"],
            "error: --box 0,1,0,1: expected xmin,xmax,ymin,ymax,zmin,zmax (6 comma-separated finite numbers, m)\n",
        ),
    ] {
        let (code, stdout, stderr) = lamina(&args);
        assert_eq!(code, 2, "{args:?}");
        assert_eq!(stdout, "", "{args:?}");
        assert_eq!(stderr, message, "{args:?}");
    }
}

#[test]
fn a_point_force_and_tracking_by_selector_match_the_same_by_id_bit_for_bit() {
    let scene = "scenes/plate_4node.toml";
    let by_id = ["integrator.kind=static", "loads.point_forces=[{ node = 3, force = [0.0, 1e-4, -1e-3] }]"];
    let by_selector = [
        "integrator.kind=static",
        "loads.point_forces=[{ select = { near = [0.005, -0.011, 0.0] }, force = [0.0, 1e-4, -1e-3] }]",
        "output.track=[{ y_max = -0.005 }]",
    ];
    let (_d1, s1, _) = run_scene(scene, &by_id);
    let (_d2, s2, _) = run_scene(scene, &by_selector);
    let (_d0, s0, _) = run_scene(scene, &["integrator.kind=static"]);
    let (t1, t2, t0) = (tracked(&s1), tracked(&s2), tracked(&s0));
    assert_eq!(t1.len(), 1);
    assert_eq!(t1[0].0, 3);
    assert_eq!(t2[0].0, 3);
    assert_eq!(t1[0].1.map(f64::to_bits), t2[0].1.map(f64::to_bits), "{t1:?} vs {t2:?}");
    // The force was applied: node 3 sags more than under gravity alone (by 9.4e-5 m, measured).
    assert!(t1[0].1[2] < t0[0].1[2] - 5e-5, "{t1:?} vs {t0:?}");
}

/// `scenes/cantilever_vibration.toml`: released from flat, the strip's tip under Newmark
/// (1/4, 1/2) swings down to twice its static sag in the last period (within 3 %: the first
/// mode carries nearly all of it, and an undamped linear oscillator suddenly loaded swings to
/// exactly 2x), while implicit Euler has damped the swing to under 20 % of Newmark's. The
/// Newmark parameters belong to `kind = "newmark"` only, and are checked, by key.
#[test]
fn vibration_scene_keeps_its_swing_with_newmark_and_loses_it_with_implicit_euler() {
    let tip_z = |dir: &std::path::Path| -> Vec<f64> {
        let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
        text.lines().skip(1).map(|l| l.rsplit(',').next().unwrap().parse().unwrap()).collect()
    };
    let (_s, statics, _) = run_scene("scenes/cantilever_vibration.toml", &["integrator.kind=static"]);
    let sag = statics["final"]["tracked"][0]["z"].as_f64().unwrap();
    let (nm, summary, _) = run_scene("scenes/cantilever_vibration.toml", &[]);
    assert_eq!(summary["settings"]["integrator"]["kind"], "newmark");
    let (ie, _, _) = run_scene("scenes/cantilever_vibration.toml", &["integrator.kind=implicit_euler"]);
    // The last period: 28 of the 100 steps of 2 ms (period ~55 ms).
    let swing = |z: &[f64]| {
        let last = &z[z.len() - 28..];
        let (lo, hi) = last.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        (lo, hi - lo)
    };
    let ((nm_low, nm_swing), (_, ie_swing)) = (swing(&tip_z(nm.path())), swing(&tip_z(ie.path())));
    println!(
        "[vibration] static sag {sag:.6e} m; Newmark lowest {nm_low:.6e} m, swing {nm_swing:.3e} m; implicit Euler swing {ie_swing:.3e} m"
    );
    assert!((nm_low / (2.0 * sag) - 1.0).abs() < 0.03, "{nm_low} vs 2 x {sag}");
    assert!(ie_swing < 0.2 * nm_swing, "{ie_swing} vs {nm_swing}");
    let (code, _, stderr) = lamina(&[
        "check",
        "scenes/cantilever_vibration.toml",
        "--set",
        "integrator.kind=implicit_euler",
        "--set",
        "integrator.gamma=0.6",
    ]);
    assert_ne!(code, 0);
    assert!(
        stderr.contains("integrator.gamma: only `kind = \"newmark\"` takes it (kind is \"implicit_euler\")"),
        "{stderr}"
    );
    let (code, _, stderr) = lamina(&["check", "scenes/cantilever_vibration.toml", "--set", "integrator.beta=0"]);
    assert_ne!(code, 0);
    assert!(stderr.contains("integrator.beta = 0 is invalid: expected 0 < beta <= 1"), "{stderr}");
}

#[test]
fn export_obj_writes_the_last_state_or_a_frame_as_an_obj_mesh() {
    // The OBJ's vertices are the positions of state.json (and of the last frame, the same
    // state), exactly: shortest round-trip decimals; its faces the mesh's, 1-based.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = out.to_str().unwrap();
    let (code, _, stderr) = lamina(&[
        "run",
        "scenes/plate_4node.toml",
        "--quiet",
        "--out",
        o,
        "--set",
        "stepper.end_time=0.05",
        "--set",
        "output.frame_every=1",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let state = json(&out.join("state.json"));
    let q: Vec<f64> = state["q"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!((state["step"].as_u64(), q.len()), (Some(5), 12));
    for from in ["state.json", "frames/frame_00005.vtu"] {
        let obj = dir.path().join("m.obj");
        let from_path = out.join(from);
        let args = [
            "export-obj",
            "scenes/plate_4node.toml",
            "--from",
            from_path.to_str().unwrap(),
            "-o",
            obj.to_str().unwrap(),
        ];
        let (code, stdout, stderr) = lamina(&args);
        assert_eq!(code, 0, "{stderr}");
        assert!(stdout.contains("(4 vertices, 2 triangles)"), "{stdout}");
        let text = std::fs::read_to_string(&obj).unwrap();
        let v: Vec<f64> = text
            .lines()
            .filter(|l| l.starts_with("v "))
            .flat_map(|l| l[2..].split(' ').map(|x| x.parse::<f64>().unwrap()).collect::<Vec<_>>())
            .collect();
        assert_eq!(v, q, "{from}");
        assert_eq!(text.lines().filter(|l| l.starts_with("f ")).count(), 2);
    }
    let (code, _, stderr) = lamina(&["export-obj", "scenes/plate_4node.toml", "--from", "nowhere.json", "-o", "x.obj"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("nowhere.json") && stderr.contains("not found"), "{stderr}");
}

/// `stepper.damping` and `stepper.adaptive` from a scene: the vibration scene with damping
/// c = 235 1/s (its first mode critically damped), BDF2 and error control settles on the
/// static sag (`integrator.kind = "static"` of the same scene, to 1e-8 m) by t = 0.2 s, with
/// sub-steps and rejections in summary.json; a negative damping is refused by key.
#[test]
fn damping_and_error_control_from_a_scene_settle_on_the_static_sag() {
    let (static_dir, statics, _) = run_scene("scenes/cantilever_vibration.toml", &["integrator.kind=static"]);
    let sag = statics["final"]["tracked"][0]["z"].as_f64().unwrap();
    let (d, s, _) = run_scene(
        "scenes/cantilever_vibration.toml",
        &["stepper.damping=235", "integrator.kind=bdf2", "stepper.adaptive={tol=1e-6}"],
    );
    let z = s["final"]["tracked"][0]["z"].as_f64().unwrap();
    let (substeps, rejected) =
        (s["statistics"]["substeps"].as_u64().unwrap(), s["statistics"]["rejected_substeps"].as_u64().unwrap());
    println!("[damped scene] z(0.2 s) = {z:.9e} m, static {sag:.9e} m; {substeps} sub-steps, {rejected} rejected");
    assert!((z - sag).abs() < 1e-8, "{z} vs {sag}");
    assert!(substeps >= 100 && rejected > 0, "{substeps} sub-steps, {rejected} rejected");
    // The sub-steps and rejections are plotted against time (steps.png, listed in the summary's
    // outputs); a run with one sub-step per step has no such plot.
    assert!(d.path().join("steps.png").is_file() && s["outputs"].to_string().contains("steps.png"));
    assert!(!static_dir.path().join("steps.png").exists());
    let (code, _, stderr) = lamina(&["check", "scenes/cantilever_vibration.toml", "--set", "stepper.damping=-1"]);
    assert_ne!(code, 0);
    assert!(stderr.contains("stepper.damping: invalid settings: damping = -1 1/s is invalid"), "{stderr}");
}

/// The time-varying scenes: the ramped tip force ends at the static solution at the full
/// load (`static.time` = the end of the ramp) to 1e-6 of the deflection (the hold's decay
/// and the Newton tolerances; see tests/time_varying.rs), and the rotated clamp's motion
/// reaction (group `boundary.move.0`) carries the strip's weight rho h A g to 1e-6 at the end
/// of its first hold (1.5 s).
#[test]
fn time_varying_scenes_reach_their_static_solutions() {
    let (_d, dynamic, _) = run_scene("scenes/ramped_load.toml", &[]);
    let (_e, statics, _) = run_scene("scenes/ramped_load.toml", &["integrator.kind=static", "static.time=2"]);
    let (zd, zs) = (tracked(&dynamic)[0].1[2], tracked(&statics)[0].1[2]);
    assert!(zs < -6e-3 && ((zd - zs) / zs).abs() < 1e-6, "dynamic z = {zd} m, static z = {zs} m");
    let total = &dynamic["final"]["reactions"]["total"];
    assert!((total["fz"].as_f64().unwrap() / 1.5e-3 - 1.0).abs() < 1e-6, "{total}");
    let (_f, s, _) = run_scene("scenes/rotated_clamp.toml", &["stepper.end_time=1.5"]);
    let group = &s["final"]["reactions"]["groups"][0];
    assert_eq!(group["group"], "boundary.move.0");
    let weight = 1000.0 * 1e-3 * 0.05 * 0.01 * 9.81;
    assert!((group["fz"].as_f64().unwrap() / weight - 1.0).abs() < 1e-6, "{group}");
}

#[test]
fn motion_and_profile_mistakes_are_rejected_by_key() {
    let scene = std::fs::read_to_string(repo().join("scenes/shaken_cantilever.toml")).unwrap();
    let both = scene.replace(
        "translation = [0.0, 0.0, 5e-5]",
        "translation = [0.0, 0.0, 5e-5]\nrotation = { axis = [0.0, 1.0, 0.0], angle = 1.0 }",
    );
    expect_bad(&both, None, &[], &["boundary.move.0", "give exactly one of `translation"]);
    expect_bad(
        &scene,
        None,
        &["boundary.move.0.profile.frequency=-1.0"],
        &["boundary.move.0.profile", "frequency = -1 is invalid"],
    );
    expect_bad(&scene, None, &["boundary.move.0.select.x_max=-1.0"], &["boundary.move.0.select", "selects no node"]);
    let ramp = std::fs::read_to_string(repo().join("scenes/ramped_load.toml")).unwrap();
    expect_bad(
        &ramp,
        None,
        &["loads.point_forces.0.profile.times=[0.0, 0.0, 1.0, 1.5]"],
        &["loads.point_forces.0.profile", "times[1] = 0 is invalid"],
    );
    expect_bad(&ramp, None, &["static.time=nan"], &["static.time"]);
    let twice = scene.replace(
        "[integrator]",
        "[[boundary.move]]\nselect = { x_max = 0.0 }\ntranslation = [0.0, 0.0, 1e-3]\n\n[integrator]",
    );
    expect_bad(&twice, None, &[], &["boundary.move.1", "node 0 is moved by boundary.move.0 already"]);
}
