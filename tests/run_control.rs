//! Issue 21, items 7-16: what a run accepts, refuses and says before it runs. Each test is the
//! run a user made (the command line of the issue) and asserts the exit code and the message
//! that names the key; the expected values are the (a refusal where lamina ran
//! silently) or arithmetic stated beside them.

use std::path::PathBuf;
use std::process::{Command, Stdio};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `lamina ARGS` at the repository root: (exit code, stdout, stderr).
fn lamina(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lamina")).current_dir(repo()).args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "panic in lamina {args:?}:\n{stderr}");
    (out.status.code().unwrap_or(-1), stdout, stderr)
}

/// `lamina check SCENE --set S...`.
fn check(scene: &str, set: &[&str]) -> (i32, String, String) {
    let mut args = vec!["check", scene];
    for s in set {
        args.extend(["--set", s]);
    }
    lamina(&args)
}

/// `lamina run SCENE --out DIR --quiet --set S...` into a fresh folder.
fn run(scene: &str, set: &[&str]) -> (tempfile::TempDir, i32, String, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap().to_string();
    let mut args = vec!["run", scene, "--out", &out, "--quiet"];
    for s in set {
        args.extend(["--set", s]);
    }
    let (code, stdout, stderr) = lamina(&args);
    (dir, code, stdout, stderr)
}

const PLATE: &str = "scenes/plate_4node.toml";

/// Item 9: dt = 0.7 s with end_time = 1 s stopped at 0.7 s with exit 0; dt > end_time ran
/// 0 steps with exit 0. Both are refused now (exit 2, key stepper.end_time), with the
/// neighbouring whole end times: 1 x 0.7 = 0.7 s and 2 x 0.7 = 1.4 s.
#[test]
fn an_end_time_that_is_not_a_whole_number_of_steps_is_refused() {
    let (code, _, err) = check(PLATE, &["stepper.dt=0.7", "stepper.end_time=1.0"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("stepper.end_time"), "{err}");
    assert!(err.contains("0.7 s (1 steps) or 1.4 s (2 steps)"), "{err}");
    let (code, _, err) = check(PLATE, &["stepper.dt=1.0", "stepper.end_time=0.5"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("stepper.end_time") && err.contains("1 s (1 steps)"), "{err}");
    // A whole number of steps whose quotient rounds (0.3 / 0.1 = 2.9999999999999996) runs.
    let (code, out, err) = check(PLATE, &["stepper.dt=0.1", "stepper.end_time=0.3"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("3 steps"), "{out}");
}

/// Item 12: Newmark with beta = 0.1, gamma = 0.5 (2 beta < gamma) ran and failed at step 6;
/// it is refused with the stability bound omega dt < 1/sqrt(gamma/2 - beta) = 1/sqrt(0.15) =
/// 2.5820, unless the scene opts in.
#[test]
fn a_conditionally_stable_newmark_pair_needs_the_opt_in() {
    let set = ["integrator.kind=\"newmark\"", "integrator.beta=0.1"];
    let (code, _, err) = check(PLATE, &set);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("integrator.beta"), "{err}");
    assert!(err.contains("1/sqrt(gamma/2 - beta) = 2.5820"), "{err}");
    assert!(err.contains("integrator.conditionally_stable = true"), "{err}");
    let (code, out, err) = check(PLATE, &[set[0], set[1], "integrator.conditionally_stable=true"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("beta = 0.1, gamma = 0.5"), "{out}");
    // The opt-in belongs to Newmark only.
    let (code, _, err) = check(PLATE, &["integrator.conditionally_stable=true"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("integrator.conditionally_stable"), "{err}");
}

/// Item 10: a node both fixed and moved (node 0 of the 4-node plate is in fixed_nodes): the
/// motion won and a fix reaction was reported. Refused, naming the node and both keys.
#[test]
fn a_node_both_fixed_and_moved_is_refused() {
    let (code, _, err) =
        check(PLATE, &["boundary.move=[{ select = { nodes = [0] }, translation = [0.0, 0.0, 1e-3] }]"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("boundary.move.0"), "{err}");
    assert!(err.contains("node 0") && err.contains("boundary.fixed_nodes"), "{err}");
    // A selector fix names its entry.
    let (code, _, err) = check(
        PLATE,
        &[
            "boundary.fixed_nodes=[1, 2]",
            "boundary.fix=[{ nodes = [0] }]",
            "boundary.move=[{ select = { nodes = [0] }, translation = [0.0, 0.0, 1e-3] }]",
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("node 0") && err.contains("boundary.fix.0"), "{err}");
}

/// Item 11: two unnamed obstacles gave energy.csv columns `obstacle,obstacle`; refused, asking
/// for a name, and accepted once named.
#[test]
fn two_terms_with_one_name_are_refused() {
    let ground = "{ kind = \"obstacle\", shape = { kind = \"half_space\", point = [0.0, 0.0, -1.0], normal = [0.0, 0.0, 1.0] } }";
    let set = format!("terms=[{{ kind = \"stretch\" }}, {{ kind = \"bend\" }}, {ground}, {ground}]");
    let (code, _, err) = check(PLATE, &[&set]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("terms.3"), "{err}");
    assert!(err.contains("both named \"obstacle\""), "{err}");
    assert!(err.contains("name = \"obstacle_2\""), "{err}");
    let named = set.replacen("{ kind = \"obstacle\"", "{ kind = \"obstacle\", name = \"floor\"", 1);
    let (code, _, err) = check(PLATE, &[&named]);
    assert_eq!(code, 0, "{err}");
}

/// Item 13: `--set mass={}` said "wanted exactly 1 element, found 0 elements" without a key.
#[test]
fn a_bad_override_is_named_with_its_key_and_the_alternatives() {
    let (code, _, err) = check(PLATE, &["stepper.dt=0.01", "mass={}"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--set mass={}"), "the culprit override alone: {err}");
    assert!(!err.contains("stepper.dt=0.01"), "{err}");
    assert!(err.contains("mass:"), "{err}");
    assert!(err.contains("mass.total (kg), mass.density (kg/m^3), mass.nodal (kg per node)"), "{err}");
}

/// Item 13: a derived end time (109 x 3e-6 s = 3.2700000000000003e-4 in doubles) prints as
/// the decimal it stands for.
#[test]
fn check_prints_derived_times_as_their_decimal() {
    let (code, out, err) = check(PLATE, &["stepper.dt=3e-6", "stepper.end_time=3.27e-4"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("dt = 0.000003 s, 109 steps, end_time = 0.000327 s"), "{out}");
    assert!(!out.contains("00000003e"), "{out}");
}

/// Item 15: `check` lists the motions, the profiles, the initial state and velocities, and
/// the rigidity each term uses (the shaken cantilever: one `sin` motion of 5e-5 m; the
/// 4-node plate's seed terms read no nu).
#[test]
fn check_lists_motions_profiles_initial_state_and_rigidities() {
    let (code, out, err) = check("scenes/shaken_cantilever.toml", &[]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("boundary.move.0 moves"), "{out}");
    assert!(out.contains("translation [0.0,0.0,0.00005] m x profile"), "{out}");
    assert!(out.contains("\"kind\":\"sin\""), "{out}");
    assert!(out.contains("initial: the mesh at rest (the moved nodes on their motion at t = 0"), "{out}");
    let (code, out, err) = check(
        PLATE,
        &["initial.velocities=[{ uniform = [0.0, 0.0, 0.1] }]", "loads.gravity_profile={ kind = \"ramp\", end = 1.0 }"],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("initial.velocities.0:"), "{out}");
    assert!(out.contains("loads.gravity_profile:"), "{out}");
    // Seed terms: D = Y h^3/12 = 1e7 x 1e-9 / 12 = 8.333333e-4 N m.
    assert!(out.contains("D = Y h^3/12 = 8.333333e-4 N m"), "{out}");
    // A mid-edge scene's bending reads nu: D = Y h^3/(12 (1 - nu^2)).
    let (code, out, err) = check("scenes/plate_midedge.toml", &[]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("D = Y h^3/(12 (1 - nu^2))"), "{out}");
}

/// Item 7: `--set stepper.dt=1e-9` was killed at 24 GB within 3 s. 5 s / 1e-9 s = 5e9 steps
/// with a frame every 10 plan 5e8 frames: refused before the run (exit 2, naming
/// output.frame_every); `check` says what a run writes.
#[test]
fn a_tiny_dt_is_refused_before_it_plans_more_frames_than_the_bound() {
    let (_dir, code, _, err) = run(PLATE, &["stepper.dt=1e-9"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("output.frame_every"), "{err}");
    assert!(err.contains("5000000000 steps"), "{err}");
    assert!(err.contains("output.max_frames = 100000"), "{err}");
    // Frames off: the CSV rows alone (5e9 rows) pass the byte bound, named output.every.
    let (code, _, err) = check(PLATE, &["stepper.dt=1e-9", "output.frames=false"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("output.every") && err.contains("output.max_bytes"), "{err}");
    // Asking for it explicitly: raising the bounds lets the scene through (check only: no run).
    let (code, _, err) = check(PLATE, &["stepper.dt=1e-9", "output.max_frames=1000000000"]);
    assert_eq!(code, 2, "the frames pass, the bytes (5e8 frames) do not: {err}");
    assert!(err.contains("output.max_bytes"), "{err}");
    let (code, out, err) = check(PLATE, &["stepper.dt=1e-9", "output.max_frames=1000000000", "output.max_bytes=1e30"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("writes: 5000000000 steps"), "{out}");
    assert!(out.contains("500000002 VTU frames"), "{out}");
    // The default run: 500 steps, rows at 0..=500 (501 + the last), frames every 10.
    let (code, out, err) = check(PLATE, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("writes: 500 steps: 502 rows per CSV table, 52 VTU frames"), "{out}");
    assert!(!err.contains("note: this run writes"), "small plans are not announced: {err}");
}

/// Item 8: a closed stderr (the reader gone: `2>&1 | head -c 330`) made a run panic with exit
/// 101. Every message is written ignoring a closed pipe: the refusal still exits 2.
#[test]
fn a_closed_stderr_or_stdout_does_not_panic() {
    // stderr's reader is dropped before lamina writes its error.
    let mut child = Command::new(env!("CARGO_BIN_EXE_lamina"))
        .current_dir(repo())
        .args(["run", PLATE, "--set", "stepper.dt=0.7", "--set", "stepper.end_time=1.0"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stderr.take());
    assert_eq!(child.wait().unwrap().code(), Some(2));
    // stdout's reader dropped: `check` prints its report into a closed pipe.
    let mut child = Command::new(env!("CARGO_BIN_EXE_lamina"))
        .current_dir(repo())
        .args(["check", PLATE])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(matches!(out.status.code(), Some(0..=2)), "{:?} {stderr}", out.status);
}

/// Item 14: a thickness of 1 m on the 1 cm plate (h / size = 1 / 0.02 = 50) and a d_hat of
/// 1 m on it (d_hat / size = 50) ran without a word; `check` and `run` now warn on stderr and
/// go ahead.
#[test]
fn implausible_lengths_are_warned_about() {
    let (code, _, err) = check(PLATE, &["material.thickness=1.0"]);
    assert_eq!(code, 0, "a warning, not an error: {err}");
    assert!(err.contains("warning: material.thickness = 1 m is 50.000 x the model's size (0.02 m"), "{err}");
    let obstacle = "terms=[{ kind = \"stretch\" }, { kind = \"bend\" }, { kind = \"obstacle\", d_hat = 1.0, shape = { kind = \"half_space\", point = [0.0, 0.0, -2.0], normal = [0.0, 0.0, 1.0] } }]";
    let (code, _, err) = check(PLATE, &[obstacle]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("warning: terms.2.d_hat = 1 m (obstacle) is 50.000 x"), "{err}");
    // The defaults warn about nothing.
    let (code, _, err) = check(PLATE, &[]);
    assert_eq!(code, 0);
    assert!(!err.contains("warning"), "{err}");
}

/// Item 16: the plot title kept "Newmark" after `--set integrator.kind=...`; the title (the
/// run's report line, the plots') describes the run as run.
#[test]
fn titles_name_the_solver_that_ran() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, stdout, err) = lamina(&[
        "run",
        "scenes/cantilever_vibration.toml",
        "--out",
        out,
        "--set",
        "integrator.kind=\"bdf2\"",
        "--set",
        "stepper.end_time=0.002",
        "--set",
        "output.frames=false",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.starts_with("cantilever strip vibration, BDF2: 1 steps"), "{stdout}");
    assert!(dir.path().join("plot.png").exists());
}
