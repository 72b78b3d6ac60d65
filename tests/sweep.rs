//! `lamina sweep` end to end on the seed's 4-node plate (scenes/plate_4node.toml): a local
//! sweep with a case that fails on purpose, the up-front validation, and the Slurm script
//! (its exact text, then run task by task with bash as Slurm would, and collected).

use assert_cmd::Command;
use std::path::{Path, PathBuf};

/// Exit code, stdout, stderr of `lamina args...` (run in the repository).
fn lamina(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lamina")).current_dir(repo()).args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "panic in lamina {args:?}:\n{stderr}");
    (out.status.code().unwrap_or(-1), stdout, stderr)
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The example program with a term kind of its own (`examples/custom_energy.rs`), which
/// `cargo test` builds beside the `lamina` binary.
fn custom_energy_exe() -> PathBuf {
    let lamina = PathBuf::from(env!("CARGO_BIN_EXE_lamina"));
    let exe = lamina.parent().unwrap().join("examples").join(format!("custom_energy{}", std::env::consts::EXE_SUFFIX));
    assert!(
        exe.exists(),
        "{} not built: `cargo test --release` builds the examples (or `cargo build --release --example custom_energy`)",
        exe.display()
    );
    exe
}

/// A CSV file as (header, rows), fields unquoted (RFC 4180).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut rows = Vec::new();
    for line in text.lines() {
        let mut fields = Vec::new();
        let mut cur = String::new();
        let mut quoted = false;
        let mut chars = line.chars().peekable();
        while let Some(c) = chars.next() {
            match (c, quoted) {
                ('"', true) if chars.peek() == Some(&'"') => {
                    cur.push('"');
                    chars.next();
                }
                ('"', _) => quoted = !quoted,
                (',', false) => fields.push(std::mem::take(&mut cur)),
                _ => cur.push(c),
            }
        }
        fields.push(cur);
        rows.push(fields);
    }
    let header = rows.remove(0);
    (header, rows)
}

/// The field of `column` in each row.
fn column(table: &(Vec<String>, Vec<Vec<String>>), name: &str) -> Vec<String> {
    let c = table.0.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}: {:?}", table.0));
    table.1.iter().map(|r| r[c].clone()).collect()
}

fn num(text: &str) -> f64 {
    text.parse().unwrap_or_else(|_| panic!("'{text}' is not a number"))
}

/// Total weight of the plate (N): 10 g under 9.81 m/s^2.
const WEIGHT: f64 = 0.01 * 9.81;

#[test]
fn a_local_sweep_runs_every_case_reports_the_failed_one_and_tabulates_the_equilibrium() {
    // 2 x 2 cases: implicit Euler for the scene's 5 s, or the static solve; Newton limited
    // to 1 iteration or 25. The static solve has its own Newton settings (static.newton),
    // so only implicit Euler with 1 iteration fails (its first step needs 4; dt halving,
    // on by default, is turned off for every case so that it does not rescue the step).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sw");
    let out_s = out.to_str().unwrap();
    let (code, stdout, stderr) = lamina(&[
        "sweep",
        "scenes/plate_4node.toml",
        "--out",
        out_s,
        "--jobs",
        "2",
        "--set",
        "integrator.kind=implicit_euler,static",
        "--set",
        "stepper.newton.max_iterations=1,25",
        "--set",
        "stepper.max_dt_halvings=0",
    ]);
    assert_eq!(code, 1, "one case failed: exit code 1\n{stdout}\n{stderr}");
    assert!(stdout.contains("sweep of scenes/plate_4node.toml: 4 cases, 2 at a time"), "{stdout}");
    assert!(stdout.contains("4 cases: "), "{stdout}");
    let t = read_csv(&out.join("sweep.csv"));
    assert_eq!(
        column(&t, "dir"),
        [
            "case_000_kind=implicit_euler_max_iterations=1",
            "case_001_kind=implicit_euler_max_iterations=25",
            "case_002_kind=static_max_iterations=1",
            "case_003_kind=static_max_iterations=25",
        ]
    );
    assert_eq!(column(&t, "integrator.kind"), ["implicit_euler", "implicit_euler", "static", "static"]);
    assert_eq!(column(&t, "stepper.newton.max_iterations"), ["1", "25", "1", "25"]);
    assert_eq!(column(&t, "status"), ["failed", "completed", "completed", "completed"]);
    assert_eq!(column(&t, "exit_code"), ["1", "0", "0", "0"]);
    assert_eq!(column(&t, "steps"), ["0", "500", "1", "1"]);
    let errors = column(&t, "error");
    assert!(errors[0].starts_with("solver failed after 0 completed steps (t = 0 s)"), "{}", errors[0]);
    assert!(errors[0].contains("no convergence in 1 iterations"), "{}", errors[0]);
    assert_eq!(errors[1..], ["", "", ""]);
    // Physics. At the static equilibrium the total support reaction carries the whole weight
    // (the elastic forces sum to zero, the free node's residual is below the Newton
    // tolerance of 9.6e-5 N, and in fact converged far below it): 1e-8 relative.
    let fz = column(&t, "reaction_fz");
    for k in [2, 3] {
        assert!((num(&fz[k]) / WEIGHT - 1.0).abs() < 1e-8, "case {k}: reaction fz {} N vs weight {WEIGHT} N", fz[k]);
    }
    // The failed case stayed at its initial state: no elastic force, the supports carry
    // the fixed nodes' weight only (3 of 4 equal masses): exact to round-off.
    assert!((num(&fz[0]) - 0.75 * WEIGHT).abs() < 1e-15, "{}", fz[0]);
    assert_eq!(column(&t, "node3_z")[0], "0");
    // The implicit Euler run at t = 5 s has come to rest at the static equilibrium
    // (damped by the scheme; the scene header states 1e-11 m): 1e-10 m.
    let z = column(&t, "node3_z");
    let (z_dyn, z_static) = (num(&z[1]), num(&z[2]));
    assert!((z_dyn - z_static).abs() < 1e-10, "z at 5 s {z_dyn} m vs equilibrium {z_static} m");
    assert!((num(&column(&t, "t")[1]) - 5.0).abs() < 1e-12);
    // The table holds what `lamina run` gives for that case, to the last digit.
    let single = dir.path().join("single");
    let (code, _, stderr) = lamina(&[
        "run",
        "scenes/plate_4node.toml",
        "--out",
        single.to_str().unwrap(),
        "--quiet",
        "--set",
        "integrator.kind=static",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(single.join("summary.json")).unwrap()).unwrap();
    assert_eq!(z_static, summary["final"]["tracked"][0]["z"].as_f64().unwrap());
    // Each case is a complete run folder with its log.
    for d in column(&t, "dir") {
        for f in ["summary.json", "energy.csv", "lamina.log"] {
            assert!(out.join(&d).join(f).exists(), "{d}/{f}");
        }
    }
    // --collect rebuilds the same table from the folders.
    let before = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let (code, stdout, stderr) = lamina(&["sweep", "--collect", out_s]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("1 failed, 3 completed"), "{stdout}");
    assert_eq!(std::fs::read_to_string(out.join("sweep.csv")).unwrap(), before);
}

#[test]
fn every_case_is_validated_before_any_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sw");
    let sweep = |set: &str| {
        lamina(&[
            "sweep",
            "scenes/plate_4node.toml",
            "--out",
            out.to_str().unwrap(),
            "--set",
            "stepper.dt=0.01,0.02",
            "--set",
            set,
        ])
    };
    // A bad key: an error up front, located as `lamina run` locates it.
    let (code, stdout, stderr) = sweep("stepper.dtt=1");
    assert_eq!(code, 2, "{stdout}{stderr}");
    let (_, _, run_err) =
        lamina(&["run", "scenes/plate_4node.toml", "--set", "stepper.dt=0.01", "--set", "stepper.dtt=1"]);
    let located = run_err.strip_prefix("error: ").unwrap().trim_end();
    assert_eq!(stderr.trim_end(), format!("error: case 0 (case_000_dt=0.01): {located}"));
    // A value invalid in the last case only: still nothing runs.
    let (code, _, stderr) = sweep("material.thickness=1e-3,-1e-3");
    assert_eq!(code, 2);
    assert!(stderr.starts_with("error: case 1 (case_001_dt=0.01_thickness=-1e-3): "), "{stderr}");
    assert!(stderr.contains("material.thickness"), "{stderr}");
    assert!(!out.exists(), "nothing written before validation passed");
    // A malformed sweep value.
    let (code, _, stderr) = sweep("material.thickness=1e-3,");
    assert_eq!((code, stderr.trim_end()), (2, "error: --set material.thickness=1e-3,: value 2 of 2 is empty"));
}

#[test]
fn the_slurm_script_runs_the_same_cases_and_collects_the_same_table() {
    let dir = tempfile::tempdir().unwrap();
    let root = std::fs::canonicalize(dir.path()).unwrap();
    let (slurm, local) = (root.join("slurm"), root.join("local"));
    let sets = [
        "--set",
        "stepper.end_time=0.05",
        "--set",
        "loads.gravity=[0,0,-9.81],[0,0,-1.62]",
        "--set",
        "stepper.dt=0.01,0.025",
    ];
    let mut args = vec![
        "sweep",
        "scenes/plate_4node.toml",
        "--emit",
        "slurm",
        "--out",
        slurm.to_str().unwrap(),
        "--time",
        "00:10:00",
    ];
    args.extend(sets);
    let (code, stdout, stderr) = lamina(&args);
    assert_eq!(code, 0, "{stderr}");
    let sbatch = slurm.join("sweep.sbatch");
    assert!(stdout.contains(&format!("submit: sbatch {}", sbatch.display())), "{stdout}");
    // The case list, exactly.
    let g1 = "loads.gravity=[0,0,-9.81]";
    let g2 = "loads.gravity=[0,0,-1.62]";
    let e = "stepper.end_time=0.05";
    assert_eq!(
        std::fs::read_to_string(slurm.join("cases.tsv")).unwrap(),
        format!(
            "0\tcase_000_gravity=_0_0_-9.81__dt=0.01\t{e}\t{g1}\tstepper.dt=0.01\n\
             1\tcase_001_gravity=_0_0_-9.81__dt=0.025\t{e}\t{g1}\tstepper.dt=0.025\n\
             2\tcase_002_gravity=_0_0_-1.62__dt=0.01\t{e}\t{g2}\tstepper.dt=0.01\n\
             3\tcase_003_gravity=_0_0_-1.62__dt=0.025\t{e}\t{g2}\tstepper.dt=0.025\n"
        )
    );
    // The script, exactly.
    let (s, scene, exe) = (slurm.display(), repo().join("scenes/plate_4node.toml"), env!("CARGO_BIN_EXE_lamina"));
    let scene = std::fs::canonicalize(scene).unwrap();
    let expected = format!(
        r#"#!/bin/bash
# lamina sweep: 4 cases of {scene} as a Slurm job array, written by `lamina sweep --emit slurm`.
# Submit: sbatch {s}/sweep.sbatch
# Then, when the tasks are done: lamina sweep --collect {s}  (writes {s}/sweep.csv)
# Task K runs line K+1 of cases.tsv (tab-separated: index, output folder, KEY=VALUE...) with `lamina run`.
# The executable: $LAMINA if set when submitting (sbatch passes the environment), else the one below.
#SBATCH --job-name=lamina-sweep
#SBATCH --array=0-3
#SBATCH --time=00:10:00
#SBATCH --cpus-per-task=1
##SBATCH --partition=CHANGE_ME   # remove one '#' and name a partition (or: --partition NAME)
#SBATCH --chdir={s}
#SBATCH --output={s}/slurm-%A_%a.out
default_lamina='{exe}'
LAMINA="${{LAMINA:-$default_lamina}}"
SCENE='{scene}'
line=$(sed -n "$((SLURM_ARRAY_TASK_ID + 1))p" cases.tsv)
IFS=$'\t' read -r -a f <<< "$line"
dir="${{f[1]}}"
args=()
for kv in "${{f[@]:2}}"; do args+=(--set "$kv"); done
mkdir -p "$dir"
rm -f "$dir/summary.json"
"$LAMINA" run "$SCENE" --out "$dir" --quiet "${{args[@]}}" 2> "$dir/lamina.log"
code=$?
echo "exit code $code" >> "$dir/lamina.log"
exit "$code"
"#,
        scene = scene.display()
    );
    assert_eq!(std::fs::read_to_string(&sbatch).unwrap(), expected);
    // Before any task ran: every case "not run".
    let (code, stdout, _) = lamina(&["sweep", "--collect", slurm.to_str().unwrap()]);
    assert_eq!(code, 0);
    assert!(stdout.starts_with("4 not run\n"), "{stdout}");
    // Run each array task as Slurm would (in the --chdir folder, SLURM_ARRAY_TASK_ID set).
    if std::process::Command::new("bash").arg("--version").output().is_err() {
        eprintln!("skipped running sweep.sbatch: no bash here");
        return;
    }
    for k in 0..4 {
        let st = std::process::Command::new("bash")
            .arg(&sbatch)
            .current_dir(&slurm)
            .env("SLURM_ARRAY_TASK_ID", k.to_string())
            .status()
            .unwrap();
        assert!(st.success(), "task {k}: {st}");
    }
    let (code, _, stderr) = lamina(&["sweep", "--collect", slurm.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    // The same cases run locally give the same table (wall times aside).
    let mut args = vec!["sweep", "scenes/plate_4node.toml", "--out", local.to_str().unwrap(), "--quiet"];
    args.extend(sets);
    let (code, stdout, stderr) = lamina(&args);
    assert_eq!((code, stdout.as_str()), (0, ""), "{stderr}");
    let (a, b) = (read_csv(&slurm.join("sweep.csv")), read_csv(&local.join("sweep.csv")));
    assert_eq!(a.0, b.0);
    let wall = a.0.iter().position(|h| h == "wall_time_s").unwrap();
    let strip = |t: &(Vec<String>, Vec<Vec<String>>)| -> Vec<Vec<String>> {
        t.1.iter().map(|r| r.iter().enumerate().filter(|(i, _)| *i != wall).map(|(_, f)| f.clone()).collect()).collect()
    };
    assert_eq!(strip(&a), strip(&b));
    assert_eq!(column(&a, "status"), ["completed"; 4]);
    assert_eq!(column(&a, "loads.gravity")[2], "[0,0,-1.62]");
    // Physics: after 5 steps of 0.01 s vs 2 of 0.025 s the plate is still moving; the
    // gravity potential of the free node, -m g dz, follows each case's own gravity.
    for (k, g) in [9.81, 9.81, 1.62, 1.62].iter().enumerate() {
        let dz = num(&column(&a, "node3_z")[k]);
        let ep = num(&column(&a, "energy_gravity_potential")[k]);
        assert!((ep - 0.0025 * g * dz).abs() < 1e-12 * ep.abs(), "case {k}: {ep} J vs {} J", 0.0025 * g * dz);
    }
}

#[test]
fn a_users_program_sweeps_its_own_term_kind() {
    // examples/area_square.toml (its header): equilibrium at s = F h / k, y = h (1 + s), energy
    // k s^2, with F = 10 N, h = 0.01 m: k = 0.5 gives y = 0.012 m, 0.02 J; k = 1 gives
    // y = 0.011 m, 0.01 J. The cases run as children of the user's program, which knows "area".
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sw");
    let st = Command::new(custom_energy_exe())
        .current_dir(repo())
        .args([
            "sweep",
            "examples/area_square.toml",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--set",
            "terms.0.stiffness=0.5,1.0",
        ])
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(0), "{}", String::from_utf8_lossy(&st.stderr));
    assert!(st.stdout.is_empty(), "--quiet: nothing on stdout");
    let t = read_csv(&out.join("sweep.csv"));
    assert_eq!(column(&t, "status"), ["completed", "completed"]);
    assert_eq!(column(&t, "terms.0.stiffness"), ["0.5", "1.0"]);
    for (k, (y, e)) in [(0.012, 0.02), (0.011, 0.01)].iter().enumerate() {
        let (yk, ek) = (num(&column(&t, "node2_y")[k]), num(&column(&t, "energy_area")[k]));
        assert!((yk - y).abs() < 1e-15, "case {k}: y = {yk} m, expected {y} m");
        assert!((ek - e).abs() < 1e-12, "case {k}: area energy {ek} J, expected {e} J");
    }
    // `lamina` itself does not know the kind: the sweep stops before running anything.
    let x = dir.path().join("x");
    let (code, _, stderr) = lamina(&[
        "sweep",
        "examples/area_square.toml",
        "--out",
        x.to_str().unwrap(),
        "--set",
        "terms.0.stiffness=0.5,1.0",
    ]);
    assert_eq!(code, 2);
    assert!(stderr.starts_with("error: case 0 (case_000_stiffness=0.5): "), "{stderr}");
    assert!(stderr.contains("unknown term kind"), "{stderr}");
    assert!(!x.exists());
    // --collect of a folder that is no sweep's: bad input.
    let (code, _, stderr) = lamina(&["sweep", "--collect", dir.path().to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(
        stderr
            .trim_end()
            .ends_with("cases.tsv: file not found (--collect wants a sweep folder: the --out of `lamina sweep`)"),
        "{stderr}"
    );
}
