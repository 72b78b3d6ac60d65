//! Restart (issue 21, item 1): a run continued from the `state.json` of an earlier run with
//! `initial.state` is the uninterrupted run bit for bit, for every dynamic scheme (implicit
//! Euler, Newmark, BDF2, implicit midpoint) on a plain strip, with contact under adaptive
//! barrier stiffness, with error-controlled sub-steps and with sub-steps halved by failed
//! solves; its outputs carry the true steps
//! and times; a continuation that does not match the saved history is exit 2.
//!
//! Expected values: the uninterrupted run itself (the same code, one process, no file in
//! between), compared with `f64::to_bits` on every position and velocity of the final
//! `state.json` and as exact text on every `trajectory.csv` / `energy.csv` row after the
//! restart step. The tolerance is zero: step k + 1 depends only on what the state file now
//! holds (positions, velocities, time, the scheme's history, the dt-halving level, the
//! adaptive stiffness), each written in shortest round-trip form and read back exactly.

use lamina::app::run::{Silent, Summary, run_scene};
use lamina::energy::Registry;
use lamina::scene::load_scene;
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// A 4 cm x 1 cm strip (5 x 3 nodes) clamped at x = 0 under gravity: 12 steps of 5 ms.
const STRIP: &str = r#"
terms = [{ kind = "stretch" }, { kind = "bend" }]
[mesh.rectangle]
nx = 5
ny = 3
lx = 0.04
ly = 0.01
[material]
youngs_modulus = 1e6
thickness = 1e-3
[mass]
density = 1000.0
[loads]
gravity = [0.0, 0.0, -9.81]
[[boundary.fix]]
x_max = 0.0
[stepper]
dt = 0.005
end_time = 0.06
[output]
track = [14]
frame_every = 2
plots = false
"#;

/// A 1 cm plate (4 x 4 nodes) released at rest 1e-5 m above the ground (within d_hat =
/// 1.414e-5 m) under gravity: 12 steps of 1 ms. The obstacle's adaptive stiffness is on with
/// the threshold raised to 0.9 d_hat (`adaptive_gap`), so that kappa doubles before and
/// after the restart step with every scheme (its default 0.01 d_hat needs a squeeze that
/// implicit midpoint's end state does not survive on this plate).
const DROP: &str = r#"
terms = [
  { kind = "stretch" },
  { kind = "bend" },
  { kind = "obstacle", adaptive_gap = 0.9, shape = { kind = "half_space", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] } },
]
[mesh]
translate = [-0.005, -0.005, 0.00051]
[mesh.rectangle]
nx = 4
ny = 4
lx = 0.01
ly = 0.01
[material]
youngs_modulus = 1e6
thickness = 1e-3
[mass]
density = 1000.0
[loads]
gravity = [0.0, 0.0, -9.81]
[stepper]
dt = 0.001
end_time = 0.012
[output]
track = [5]
frame_every = 2
plots = false
"#;

/// The three cases: (name, scene, extra overrides, restart step, total steps).
fn case(name: &str) -> (&'static str, Vec<&'static str>, usize) {
    match name {
        "plain" => (STRIP, vec![], 12),
        "contact" => (DROP, vec![], 12),
        // Error control tight enough that the sub-step is below dt at the restart step.
        "adaptive_dt" => (STRIP, vec!["stepper.adaptive.tol=2e-7"], 12),
        // Newton capped at 3 iterations: failed solves halve the sub-step, which is still
        // halved (dt_level 1) at the restart step.
        "dt_halving" => (STRIP, vec!["stepper.newton.max_iterations=3"], 12),
        _ => unreachable!(),
    }
}

fn run(dir: &Path, scene: &str, out: &str, overrides: &[String]) -> Result<Summary, String> {
    let path = dir.join("s.toml");
    std::fs::write(&path, scene).unwrap();
    let s = load_scene(&path, overrides, Some(&dir.join(out)), &Registry::builtin()).map_err(|e| e.to_string())?;
    run_scene(&s, &AtomicBool::new(false), &mut Silent).map_err(|e| e.to_string())
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

/// The rows of a CSV output after step `k` (the text after the header, by first field).
fn rows_after(p: &Path, k: usize) -> Vec<String> {
    let text = std::fs::read_to_string(p).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| l.split(',').next().unwrap().parse::<usize>().unwrap() > k)
        .map(String::from)
        .collect()
}

/// Run `case` with `scheme` straight through (N steps) and as N/2 + N/2 (the second half
/// from the first's state.json); assert the continuation is the uninterrupted run bit for bit.
fn check(case_name: &str, scheme: &str) {
    let (scene, extra, n) = case(case_name);
    let k = n / 2;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut o: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    o.push(format!("integrator.kind=\"{scheme}\""));
    let dt: f64 = if case_name == "contact" { 0.001 } else { 0.005 };
    run(d, scene, "full", &o).unwrap();
    let mut part = o.clone();
    part.push(format!("stepper.end_time={}", k as f64 * dt));
    run(d, scene, "part", &part).unwrap();
    let mut more = o.clone();
    more.push("initial.state=\"part/state.json\"".into());
    let summary = run(d, scene, "more", &more).unwrap();

    let (full, cont, half) =
        (json(&d.join("full/state.json")), json(&d.join("more/state.json")), json(&d.join("part/state.json")));
    let fq = floats(&full["q"]);
    let cq = floats(&cont["q"]);
    let dq = fq.iter().zip(&cq).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    eprintln!(
        "[restart] {case_name} {scheme}: continued run {} steps, ends at step {} t = {}; max |dq| vs uninterrupted {dq:e} m",
        summary.statistics.steps, cont["step"], cont["time"]
    );
    // What the case exercises is in the state file at the restart step.
    let c = &half["continuation"];
    match (case_name, scheme) {
        ("contact", _) => {
            let f = c["adaptive_stiffness"][0]["factor"].as_f64().unwrap();
            assert!(f > 1.0, "{scheme}: the adaptive stiffness should have grown before step {k}: {c}");
        }
        ("dt_halving", _) => {
            assert!(c["dt_level"].as_u64().unwrap() > 0, "{scheme}: a halved sub-step at step {k}: {c}")
        }
        ("adaptive_dt", _) => {
            assert!(c["dt_level"].as_u64().unwrap() > 0, "{scheme}: sub-steps below dt at step {k}: {c}")
        }
        _ => {}
    }
    assert_eq!(summary.statistics.steps, n - k, "{scheme}: the continued run takes the remaining steps");
    assert_eq!((cont["step"].as_u64(), cont["time"].as_f64()), (full["step"].as_u64(), full["time"].as_f64()));
    let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&fq), bits(&cq), "{case_name} {scheme}: positions differ, max |dq| = {dq:e} m");
    assert_eq!(bits(&floats(&full["v"])), bits(&floats(&cont["v"])), "{case_name} {scheme}: velocities differ");
    assert_eq!(full["continuation"], cont["continuation"], "{case_name} {scheme}: the carried state differs");
    for f in ["trajectory.csv", "energy.csv"] {
        let (a, b) = (rows_after(&d.join("full").join(f), k), rows_after(&d.join("more").join(f), k));
        assert_eq!(a.len(), n - k, "{f}");
        assert_eq!(a, b, "{case_name} {scheme}: {f} rows after step {k}");
    }
    // The frames carry the true times and the uninterrupted run's numbers.
    let pvd = |out: &str| -> Vec<(String, String)> {
        let t = std::fs::read_to_string(d.join(out).join("series.pvd")).unwrap();
        t.lines()
            .filter_map(|l| {
                let ts = l.split("timestep=\"").nth(1)?.split('"').next()?.to_string();
                let f = l.split("file=\"").nth(1)?.split('"').next()?.to_string();
                Some((ts, f))
            })
            .collect()
    };
    let (pf, pm) = (pvd("full"), pvd("more"));
    assert_eq!(pf[pf.len() - pm.len()..], pm[..], "{case_name} {scheme}: frames of the continued run");
    for (_, f) in &pm {
        let a = std::fs::read(d.join("full").join(f)).unwrap();
        assert_eq!(a, std::fs::read(d.join("more").join(f)).unwrap(), "{f}");
    }
}

/// One test per scheme and case (16 in all: the issue's 12 and failure-driven dt halving).
macro_rules! restart_tests {
    ($($name:ident: $case:literal, $scheme:literal;)*) => {
        $(
            #[test]
            fn $name() {
                check($case, $scheme);
            }
        )*
    };
}

restart_tests! {
    implicit_euler_plain: "plain", "implicit_euler";
    newmark_plain: "plain", "newmark";
    bdf2_plain: "plain", "bdf2";
    implicit_midpoint_plain: "plain", "implicit_midpoint";
    implicit_euler_contact_adaptive_stiffness: "contact", "implicit_euler";
    newmark_contact_adaptive_stiffness: "contact", "newmark";
    bdf2_contact_adaptive_stiffness: "contact", "bdf2";
    implicit_midpoint_contact_adaptive_stiffness: "contact", "implicit_midpoint";
    implicit_euler_adaptive_dt: "adaptive_dt", "implicit_euler";
    newmark_adaptive_dt: "adaptive_dt", "newmark";
    bdf2_adaptive_dt: "adaptive_dt", "bdf2";
    implicit_midpoint_adaptive_dt: "adaptive_dt", "implicit_midpoint";
    implicit_euler_dt_halving: "dt_halving", "implicit_euler";
    newmark_dt_halving: "dt_halving", "newmark";
    bdf2_dt_halving: "dt_halving", "bdf2";
    implicit_midpoint_dt_halving: "dt_halving", "implicit_midpoint";
}

fn args(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// Exit code and stderr of `lamina args...` run in `dir`.
fn lamina_in(dir: &Path, args: &[&str]) -> (i32, String) {
    let out = assert_cmd::Command::new(env!("CARGO_BIN_EXE_lamina")).current_dir(dir).args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "panic in lamina {args:?}:\n{stderr}");
    (out.status.code().unwrap_or(-1), stderr)
}

/// The issue's command line: a Newmark run to 0.03 s continued into the same output folder
/// from its state.json takes the remaining 6 steps, and its outputs start at step 6,
/// t = 0.03 s (before the fix: 12 steps from a relabelled t = 0). A continuation with
/// another scheme, another dt or another mesh is exit 2 naming `initial.state` and what to
/// do; a version-1 file still continues (with what it has: the times and steps, not the
/// history).
#[test]
fn continuation_outputs_carry_true_steps_and_mismatches_are_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("s.toml"), STRIP).unwrap();
    let base = ["run", "s.toml", "--set", "integrator.kind=\"newmark\""];
    let with = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = base.iter().map(|s| s.to_string()).collect();
        for e in extra {
            a.extend(["--set".to_string(), e.to_string()]);
        }
        a
    };
    let (code, err) = lamina_in(d, &args(&with(&["stepper.end_time=0.03"])));
    assert_eq!(code, 0, "{err}");
    let saved = std::fs::read_to_string(d.join("out/s/state.json")).unwrap();
    let cont = "initial.state=\"out/s/state.json\"";
    let (code, err) = lamina_in(d, &args(&with(&[cont])));
    assert_eq!(code, 0, "{err}");
    let s = json(&d.join("out/s/summary.json"));
    assert_eq!(s["statistics"]["steps"], 6, "the remaining steps only");
    let traj = std::fs::read_to_string(d.join("out/s/trajectory.csv")).unwrap();
    let first = traj.lines().nth(1).unwrap();
    assert!(first.starts_with("6,0.03,14,"), "the first row is the saved state at its step and time: {first}");
    assert!(traj.lines().last().unwrap().starts_with("12,0.06,"), "{traj}");
    let energy = std::fs::read_to_string(d.join("out/s/energy.csv")).unwrap();
    assert!(energy.lines().nth(1).unwrap().starts_with("6,0.03,"), "{energy}");
    let pvd = std::fs::read_to_string(d.join("out/s/series.pvd")).unwrap();
    assert!(pvd.contains("timestep=\"0.03\" group=\"\" part=\"0\" file=\"frames/frame_00003.vtu\""), "{pvd}");
    assert!(pvd.contains("timestep=\"0.06\" group=\"\" part=\"0\" file=\"frames/frame_00006.vtu\""), "{pvd}");
    assert!(!pvd.contains("frame_00000"), "{pvd}");

    // A start off the frame grid (step 7, frame_every = 2): the earlier run's last frame
    // (frame_00004.vtu, step 7) is not written again; the continuation's frames are the
    // uninterrupted run's, steps 8, 10, 12 as numbers 4, 5, 6; its first row is step 7.
    let (code, err) = lamina_in(d, &args(&with(&["stepper.end_time=0.035", "output.dir=\"odd\""])));
    assert_eq!(code, 0, "{err}");
    let odd = std::fs::read_to_string(d.join("odd/series.pvd")).unwrap();
    assert!(odd.contains("timestep=\"0.035\" group=\"\" part=\"0\" file=\"frames/frame_00004.vtu\""), "{odd}");
    let (code, err) = lamina_in(d, &args(&with(&["initial.state=\"odd/state.json\"", "output.dir=\"odd2\""])));
    assert_eq!(code, 0, "{err}");
    let times = |pvd: &str| -> Vec<String> {
        pvd.lines().filter_map(|l| Some(l.split("timestep=\"").nth(1)?.split('"').next()?.to_string())).collect()
    };
    let odd2 = std::fs::read_to_string(d.join("odd2/series.pvd")).unwrap();
    assert_eq!(times(&odd2), ["0.04", "0.05", "0.06"], "{odd2}");
    assert!(odd2.contains("timestep=\"0.04\" group=\"\" part=\"0\" file=\"frames/frame_00004.vtu\""), "{odd2}");
    let traj = std::fs::read_to_string(d.join("odd2/trajectory.csv")).unwrap();
    assert!(traj.lines().nth(1).unwrap().starts_with("7,0.035,14,"), "{traj}");

    // Mismatches, from the saved Newmark state at step 6.
    std::fs::write(d.join("state.json"), &saved).unwrap();
    let cont = "initial.state=\"state.json\"";
    for (extra, want) in [
        (
            "integrator.kind=\"bdf2\"",
            "integrator newmark (beta = 0.25, gamma = 0.5) and this scene's integrator is bdf2",
        ),
        ("integrator.beta=0.3", "this scene's integrator is newmark (beta = 0.3, gamma = 0.5)"),
        ("stepper.dt=0.004", "continue with the dt of the run that wrote it"),
        ("stepper.dt=0.005000000001", "continue with stepper.dt = 0.005"),
        ("mesh.rectangle.nx=6", "but the scene's model has 18 nodes"),
        ("initial.velocities=[{ uniform = [0.0, 0.0, 1.0] }]", "initial.velocities=[]"),
    ] {
        let (code, err) = lamina_in(d, &args(&with(&[cont, extra])));
        assert_eq!(code, 2, "{extra}: {err}");
        assert!(err.contains("initial.state") && err.contains(want), "{extra}: {err}");
    }

    // A version-1 file: q, v, step, time only. The run continues at step 6, t = 0.03 s,
    // with Newmark's acceleration recomputed from the forces at the state.
    let mut v1 = json(&d.join("state.json"));
    v1["version"] = 1.into();
    v1.as_object_mut().unwrap().remove("continuation");
    std::fs::write(d.join("v1.json"), v1.to_string()).unwrap();
    let (code, err) = lamina_in(d, &args(&with(&["initial.state=\"v1.json\"", "output.dir=\"v1\""])));
    assert_eq!(code, 0, "{err}");
    let s = json(&d.join("v1/summary.json"));
    assert_eq!((s["statistics"]["steps"].as_u64(), s["final"]["step"].as_u64()), (Some(6), Some(12)));
    assert_eq!(s["final"]["t"].as_f64(), Some(0.06));
    let back = json(&d.join("v1/state.json"));
    assert_eq!(back["version"], 2);
}
