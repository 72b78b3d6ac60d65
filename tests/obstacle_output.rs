//! Issue 22 item 8: obstacles in the outputs. A run writes a PVD series per obstacle beside
//! the sheet's (`obstacles/<name>.pvd`, one entry per sheet frame at the same time; a VTU per
//! frame for a moving obstacle, one surface for a static one), `final.png` draws them, and
//! `lamina check` lists them. Expected values are computed here from the scene's numbers
//! (the motion's formula, the shapes' definitions), independently of lamina's tessellation.

use lamina::app::run::{Silent, run_scene};
use lamina::energy::Registry;
use lamina::io::vtu_read::read_vtu_positions;
use lamina::scene::load_scene;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::AtomicBool;

/// Sphere radius (m), rest centre (m), motion amplitude (m) along x and its frequency (Hz):
/// the centre is at `c + [A sin(2 pi f t), 0, 0]`.
const R: f64 = 0.01;
const C: [f64; 3] = [0.01, 0.01, -0.03];
const A: f64 = 0.004;
const F: f64 = 25.0;
/// The half-space: a point on the plane and its outward normal (not unit).
const P: [f64; 3] = [0.0, 0.0, -0.05];
const N: [f64; 3] = [0.0, 1.0, 1.0];

/// A 2 cm sheet at z = 0 without loads (it stays at rest), a sphere below it moving along x
/// (never nearer than 1 cm), a tilted static half-space and a static box, all well away
/// from it; 10 steps of 1 ms, frames every 3 steps (steps 0, 3, 6, 9 and the last, 10).
const SCENE: &str = r#"
title = "obstacles in the outputs"
terms = [
  { kind = "stretch" },
  { kind = "bend" },
  { kind = "obstacle", name = "ball", shape = { kind = "sphere", center = [0.01, 0.01, -0.03], radius = 0.01 }, motion = { translation = [0.004, 0.0, 0.0], profile = { kind = "sin", amplitude = 1.0, frequency = 25.0 } }, friction = 0.3 },
  { kind = "obstacle", name = "ground", shape = { kind = "half_space", point = [0.0, 0.0, -0.05], normal = [0.0, 1.0, 1.0] }, d_hat = 1e-4 },
  { kind = "obstacle", name = "crate", shape = { kind = "box", min = [0.05, 0.0, -0.01], max = [0.06, 0.02, 0.01] }, stiffness = 50.0 },
]

[mesh.rectangle]
nx = 5
ny = 5
lx = 0.02
ly = 0.02

[material]
youngs_modulus = 1e6
thickness = 1e-3

[mass]
density = 1000.0

[stepper]
dt = 0.001
end_time = 0.01

[output]
frame_every = 3
vtu_format = "ascii"
"#;

fn run(dir: &Path, scene: &str, out: &str, overrides: &[&str]) {
    let path = dir.join("s.toml");
    std::fs::write(&path, scene).unwrap();
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let s = load_scene(&path, &o, Some(&dir.join(out)), &Registry::builtin()).unwrap();
    run_scene(&s, &AtomicBool::new(false), &mut Silent).unwrap();
}

/// The `(timestep, file)` entries of a PVD.
fn pvd(path: &Path) -> Vec<(String, String)> {
    let t = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    t.lines()
        .filter_map(|l| {
            let ts = l.split("timestep=\"").nth(1)?.split('"').next()?.to_string();
            let f = l.split("file=\"").nth(1)?.split('"').next()?.to_string();
            Some((ts, f))
        })
        .collect()
}

fn points(path: &Path) -> Vec<[f64; 3]> {
    read_vtu_positions(path).unwrap().chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

/// The moving sphere: one PVD entry per sheet frame with the sheet's times, a VTU per frame
/// numbered as the sheet's; at frame k every vertex is the frame-0 vertex moved by
/// `A (sin(2 pi F t_k) - sin 0)` along x (to 1e-12 m) and lies at distance R from the centre
/// `C + [A sin(2 pi F t_k), 0, 0]` (to 1e-12 m); point data `displacement` is that shift.
/// The static half-space and box: every entry lists one surface; the patch lies on the
/// plane (n . (x - p) = 0 to 1e-12 m with n = N / |N|), is a square of side 2 x the sheet's
/// bounding-box diagonal (2 x 0.02 sqrt 2 m) centred on the projection of the box's centre
/// (0.01, 0.01, 0) onto the plane; the box's 8 vertices are its corners.
#[test]
fn obstacles_are_written_as_series_with_their_motion() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run(d, SCENE, "out", &[]);
    let out = d.join("out");
    let sheet = pvd(&out.join("series.pvd"));
    let times: Vec<&str> = sheet.iter().map(|(t, _)| t.as_str()).collect();
    let expect = [0.0, 0.003, 0.006, 0.009, 0.01];
    assert_eq!(times.len(), expect.len(), "{times:?}");
    assert!(times.iter().zip(expect).all(|(t, e)| (t.parse::<f64>().unwrap() - e).abs() < 1e-15), "{times:?}");

    // The ball.
    let ball = pvd(&out.join("obstacles/ball.pvd"));
    assert_eq!(ball.len(), sheet.len());
    let x0 = points(&out.join("obstacles").join(&ball[0].1));
    assert_eq!(x0.len(), 642, "the icosphere of 3 subdivisions");
    let mut worst = (0.0f64, 0.0f64);
    for ((t, file), (ts, sheet_file)) in ball.iter().zip(&sheet) {
        assert_eq!(t, ts, "the obstacle's entry has the sheet frame's time");
        // Same number as the sheet's frame: frames/frame_00003.vtu <-> ball/frame_00003.vtu.
        assert_eq!(file.strip_prefix("ball/"), sheet_file.strip_prefix("frames/"), "{file} vs {sheet_file}");
        let tk: f64 = t.parse().unwrap();
        let s = A * (2.0 * std::f64::consts::PI * F * tk).sin();
        let centre = [C[0] + s, C[1], C[2]];
        let path = out.join("obstacles").join(file);
        let x = points(&path);
        assert_eq!(x.len(), x0.len());
        for (p, p0) in x.iter().zip(&x0) {
            let moved = [p0[0] + s, p0[1], p0[2]];
            worst.0 = worst.0.max(dist(*p, moved));
            worst.1 = worst.1.max((dist(*p, centre) - R).abs());
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let disp = text.split("Name=\"displacement\"").nth(1).unwrap().split("</DataArray>").next().unwrap();
        let first: Vec<f64> =
            disp.split('>').nth(1).unwrap().split_whitespace().take(3).map(|v| v.parse().unwrap()).collect();
        assert!(
            (first[0] - s).abs() < 1e-15 && first[1] == 0.0 && first[2] == 0.0,
            "t {t}: displacement {first:?}, shift {s}"
        );
    }
    eprintln!(
        "[obstacle_output] ball: max |x_k - (x_0 + s_k)| = {:e} m, max ||x_k - c_k| - R| = {:e} m",
        worst.0, worst.1
    );
    assert!(worst.0 < 1e-12 && worst.1 < 1e-12, "{worst:?}");

    // The ground: one static surface listed at every sheet time.
    let ground = pvd(&out.join("obstacles/ground.pvd"));
    assert_eq!(ground.iter().map(|(t, _)| t.as_str()).collect::<Vec<_>>(), times);
    assert!(ground.iter().all(|(_, f)| f == "ground/surface.vtu"), "{ground:?}");
    let x = points(&out.join("obstacles/ground/surface.vtu"));
    assert_eq!(x.len(), 4);
    let len = (N[0] * N[0] + N[1] * N[1] + N[2] * N[2]).sqrt();
    let n = N.map(|c| c / len);
    let on_plane = x.iter().map(|p| (0..3).map(|k| n[k] * (p[k] - P[k])).sum::<f64>().abs()).fold(0.0, f64::max);
    // Projection of the rest sheet's box centre (0.01, 0.01, 0) onto the plane.
    let c = [0.01, 0.01, 0.0];
    let h: f64 = (0..3).map(|k| n[k] * (c[k] - P[k])).sum();
    let foot = [0, 1, 2].map(|k| c[k] - h * n[k]);
    let centroid = [0, 1, 2].map(|k| x.iter().map(|p| p[k]).sum::<f64>() / 4.0);
    let side = 2.0 * 0.02 * 2f64.sqrt();
    eprintln!(
        "[obstacle_output] ground: max |n.(x - p)| = {on_plane:e} m, centroid off the foot by {:e} m",
        dist(centroid, foot)
    );
    assert!(on_plane < 1e-12, "{on_plane}");
    assert!(dist(centroid, foot) < 1e-12);
    for k in 0..4 {
        assert!((dist(x[k], x[(k + 1) % 4]) - side).abs() < 1e-12, "side {k}");
    }
    assert!((dist(x[0], x[2]) - side * 2f64.sqrt()).abs() < 1e-12, "a square: diagonal side sqrt 2");

    // The crate: its corners.
    let x = points(&out.join("obstacles/crate/surface.vtu"));
    let mut corners: Vec<[f64; 3]> = Vec::new();
    for &cx in &[0.05, 0.06] {
        for &cy in &[0.0, 0.02] {
            for &cz in &[-0.01, 0.01] {
                corners.push([cx, cy, cz]);
            }
        }
    }
    assert_eq!(x.len(), 8);
    assert!(corners.iter().all(|c| x.contains(c)), "{x:?}");

    // The manifest lists them: a rerun without obstacles removes them all (and their folders).
    let manifest = std::fs::read_to_string(out.join(".lamina-outputs")).unwrap();
    for f in ["obstacles/ball.pvd", "obstacles/ball/frame_00004.vtu", "obstacles/ground/surface.vtu"] {
        assert!(manifest.lines().any(|l| l == f), "{f} not in the manifest:\n{manifest}");
    }
    let plain: String = SCENE.lines().filter(|l| !l.contains("kind = \"obstacle\"")).collect::<Vec<_>>().join("\n");
    run(d, &plain, "out", &[]);
    assert!(!out.join("obstacles").exists(), "the stale obstacle series are removed with their folder");
}

/// A continued run (`initial.state`) writes the obstacle entries of its frames with the
/// uninterrupted run's times and file numbers, and the same bytes in each moving frame.
#[test]
fn a_continued_run_writes_the_uninterrupted_runs_obstacle_frames() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run(d, SCENE, "full", &[]);
    run(d, SCENE, "part", &["stepper.end_time=0.006"]);
    run(d, SCENE, "more", &["initial.state=\"part/state.json\""]);
    let (full, more) = (pvd(&d.join("full/obstacles/ball.pvd")), pvd(&d.join("more/obstacles/ball.pvd")));
    assert_eq!(more.len(), 3, "steps 6, 9 and 10: {more:?}");
    assert_eq!(full[full.len() - more.len()..], more[..]);
    for (_, f) in &more {
        let a = std::fs::read(d.join("full/obstacles").join(f)).unwrap();
        assert_eq!(a, std::fs::read(d.join("more/obstacles").join(f)).unwrap(), "{f}");
    }
}

/// Pixels of `final.png` in the obstacles' orange ([`lamina::io::render::OBSTACLE_COLOUR`]
/// shaded by 0.45 to 1: g / r = 0.611, b / r = 0.278), which neither the colour bar (viridis:
/// g / r >= 0.9 where r dominates), the red markers, the grey edges nor the text have.
fn orange_pixels(path: &Path) -> usize {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let bpp = info.line_size / info.width as usize;
    buf[..info.buffer_size()]
        .chunks_exact(bpp)
        .filter(|p| {
            let (r, g, b) = (p[0] as f64, p[1] as f64, p[2] as f64);
            r > 60.0 && (0.55..0.67).contains(&(g / r)) && (0.22..0.34).contains(&(b / r))
        })
        .count()
}

/// `final.png` draws the obstacles: the run with them has pixels of their colour (more than
/// 1 % of the picture: the half-space's patch and the sphere are in view), the same scene
/// without them none.
#[test]
fn final_png_draws_the_obstacles() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run(d, SCENE, "with", &["stepper.end_time=0.002"]);
    let no_obstacles: String =
        SCENE.lines().filter(|l| !l.contains("kind = \"obstacle\"")).collect::<Vec<_>>().join("\n");
    run(d, &no_obstacles, "without", &["stepper.end_time=0.002"]);
    let (with, without) = (orange_pixels(&d.join("with/final.png")), orange_pixels(&d.join("without/final.png")));
    eprintln!("[obstacle_output] final.png: {with} obstacle pixels with the obstacles, {without} without");
    assert_eq!(without, 0);
    assert!(with > 1200 * 900 / 100, "{with}");
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `lamina check` lists every obstacle: name, shape and its parameters, motion, d_hat,
/// stiffness, friction and the series it writes; `writes:` counts the obstacles' bytes.
#[test]
fn check_lists_the_obstacles() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.toml");
    std::fs::write(&path, SCENE).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_lamina")).current_dir(repo()).arg("check").arg(&path).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    for want in [
        "obstacles:\n",
        "  ball: sphere, center [0.01, 0.01, -0.03] m, radius 0.01 m\n",
        "    motion: translation [0.004, 0, 0] m x profile {\"kind\":\"sin\",\"amplitude\":1.0,\"frequency\":25.0,",
        "friction mu = 0.3 (eps_v = 0.001 m/s); series obstacles/ball.pvd, a VTU per frame",
        "  ground: half_space, point [0, 0, -0.05] m, outward normal [0, 0.7071067811865475, 0.7071067811865475]\n",
        "    motion: static\n",
        // d_hat given; offset = h/2; stiffness from the default rule.
        "    d_hat = 1e-4 m, offset = 5e-4 m, stiffness kappa_0 = ",
        "default: kappa b''(d_hat/2) = max(mean node mass / dt^2, Y h) at dt = 0.001 s), no friction; series obstacles/ground.pvd, one static surface",
        "  crate: box, min [0.05, 0, -0.01] m, max [0.06, 0.02, 0.01] m\n",
        "stiffness kappa_0 = 5.000000e1 N/m (given)",
        ", obstacles ~",
    ] {
        assert!(text.contains(want), "missing {want:?} in:\n{text}");
    }
}

/// A mesh obstacle (an OBJ square 1 cm below the sheet) moving by a ramp: its frame-k
/// vertices are the file's plus `[0, 0, -0.005] * ramp(t_k)` (ramp 0 to 1 over 10 ms:
/// t_k / 0.01), to 1e-12 m. In a static run (`static.time = 0.01`, where the sine of the
/// ball is at its crest, sin(2 pi 25 0.01) = 1) both entries (load factor 0 and 1) show the
/// obstacles at `static.time`: the ball's centre at C + [A, 0, 0].
#[test]
fn mesh_obstacles_move_and_a_static_run_shows_the_obstacles_at_its_time() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let obj = "v -0.01 -0.01 -0.01\nv 0.03 -0.01 -0.01\nv 0.03 0.03 -0.01\nv -0.01 0.03 -0.01\nf 1 2 3\nf 1 3 4\n";
    std::fs::write(d.join("floor.obj"), obj).unwrap();
    let file: Vec<[f64; 3]> = obj
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let scene = SCENE.replace(
        "]\n\n[mesh.rectangle]",
        "  { kind = \"obstacle\", name = \"floor\", shape = { kind = \"mesh\", file = \"floor.obj\" }, motion = { translation = [0.0, 0.0, -0.005], profile = { kind = \"ramp\", start = 0.0, end = 0.01 } } },\n]\n\n[mesh.rectangle]",
    );
    assert!(scene.contains("floor.obj"));
    run(d, &scene, "out", &[]);
    let floor = pvd(&d.join("out/obstacles/floor.pvd"));
    assert_eq!(floor.len(), 5);
    let mut worst = 0.0f64;
    for (t, f) in &floor {
        let s = -0.005 * t.parse::<f64>().unwrap() / 0.01;
        let x = points(&d.join("out/obstacles").join(f));
        assert_eq!(x.len(), 4);
        for (p, v) in x.iter().zip(&file) {
            worst = worst.max(dist(*p, [v[0], v[1], v[2] + s]));
        }
    }
    assert!(worst < 1e-12, "{worst}");

    run(d, SCENE, "static", &["integrator.kind=\"static\"", "static.time=0.01"]);
    let ball = pvd(&d.join("static/obstacles/ball.pvd"));
    let times: Vec<&str> = ball.iter().map(|(t, _)| t.as_str()).collect();
    assert_eq!(times, ["0", "1"], "the load factors");
    let centre = [C[0] + A * (2.0 * std::f64::consts::PI * F * 0.01).sin(), C[1], C[2]];
    assert!((centre[0] - (C[0] + A)).abs() < 1e-15);
    for (_, f) in &ball {
        let x = points(&d.join("static/obstacles").join(f));
        let off = x.iter().map(|p| (dist(*p, centre) - R).abs()).fold(0.0, f64::max);
        assert!(off < 1e-12, "{f}: {off}");
    }
}
