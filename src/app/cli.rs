//! The command line: `run` a scene, `check` it without running, `nodes` (find node ids by
//! position), `info` on a mesh file,
//! `kinds` (the registered term kinds), `tradeoff` (the speed-accuracy study,
//! [`super::tradeoff`]), `sweep` (parameter sweeps, locally or as a Slurm job array,
//! [`super::sweep`]).
//!
//! [`main_with`] is the whole `lamina` command for a given term [`Registry`]: the `lamina`
//! binary calls it with [`Registry::builtin`], and a researcher's program calls it with its
//! own kinds added, getting every subcommand exactly as `lamina` has them.
//!
//! Exit codes: 0 success, 2 bad input (scene, mesh, settings, arguments), 1 solver or output
//! failure, 130 interrupted (Ctrl-C).
//!
//! A closed stdout (`lamina run scene.toml | head -1`) stops the printing quietly: the
//! command keeps its own exit code, and a run's outputs on disk are complete. Any other
//! stdout write error is reported on stderr with exit code 1. The work is done by [`crate::scene`], [`super::run`]
//! and [`super::report`]; this module parses arguments, draws the progress bar and handles
//! Ctrl-C.

use super::report::{NodeQuery, nodes_report};
use super::run::{Progress, RunObserver, run_scene};
use crate::energy::Registry;
use crate::scene::{IntegratorKind, load_scene};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::ffi::OsString;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "lamina",
    version,
    about = "Discrete Elastic Plates and Shells: run scenes, check them, inspect meshes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene and write its outputs (ParaView series, CSV, JSON summary, PNG).
    Run {
        /// The scene file (TOML).
        scene: PathBuf,
        /// Output folder (default: the scene's output.dir, else out/<scene name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override a scene value by its dotted key, e.g. --set stepper.dt=0.001 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// No progress bar and no report on stdout (errors still go to stderr).
        #[arg(long, short)]
        quiet: bool,
    },
    /// Parse and validate a scene without running it; print the model summary.
    Check {
        /// The scene file (TOML).
        scene: PathBuf,
        /// Override a scene value by its dotted key (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Measure the speed-accuracy trade (mesh, tolerance, backend, Hessian mode, time step)
    /// on the cantilever strip; writes tradeoff.md and tradeoff.png.
    Tradeoff {
        /// Output folder (default: docs).
        #[arg(long, default_value = "docs")]
        out: PathBuf,
        /// A tiny subset that runs in seconds (coarse meshes, two time steps).
        #[arg(long)]
        quick: bool,
    },
    /// Find nodes of a scene's mesh (as `run` builds it): the nearest to a point, or those in
    /// a box; prints their ids (0-based) and coordinates (m).
    Nodes {
        /// The scene file (TOML).
        scene: PathBuf,
        /// Override a scene value by its dotted key (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// The point (m) to find the nearest nodes to, sorted by distance (ties by id).
        #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
        near: Option<String>,
        /// How many of the nearest nodes to print (>= 1, default 1); with --near only.
        #[arg(long)]
        count: Option<usize>,
        /// The nodes in the box (m, bounds inclusive), sorted by id.
        #[arg(long = "box", value_name = "XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX", allow_hyphen_values = true)]
        bbox: Option<String>,
    },
    /// Run the cartesian product of --set values as separate `run` cases (local processes, or
    /// a Slurm job array with --emit slurm) and tabulate them in sweep.csv.
    #[command(after_help = SWEEP_HELP)]
    Sweep {
        /// The scene file (TOML); not with --collect.
        #[arg(required_unless_present = "collect")]
        scene: Option<PathBuf>,
        /// KEY=V1,V2,... : the values of one key (repeatable; commas inside [..], {..} or
        /// quotes do not separate values). The cases are the product, the first key slowest.
        #[arg(long = "set", value_name = "KEY=VALUES")]
        set: Vec<String>,
        /// The sweep folder (default: out/<scene name>-sweep).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Cases run at once (default: the available cores, at most the number of cases);
        /// with --emit slurm, the array's limit of tasks at once (--array=0-N%JOBS).
        #[arg(long)]
        jobs: Option<usize>,
        /// Write a job-array script and its case list instead of running (see below).
        #[arg(long, value_enum, value_name = "SCHEDULER")]
        emit: Option<Emit>,
        /// Slurm partition (default: a commented-out placeholder line to edit).
        #[arg(long, requires = "emit")]
        partition: Option<String>,
        /// Slurm time limit per case ([D-]HH:MM:SS or minutes; default 01:00:00).
        #[arg(long, requires = "emit")]
        time: Option<String>,
        /// Slurm CPUs per case (--cpus-per-task; default 1).
        #[arg(long, requires = "emit")]
        cpus: Option<usize>,
        /// Only (re)build DIR/sweep.csv from DIR/cases.tsv and the case folders (after a
        /// Slurm job array, or to refresh the table).
        #[arg(long, value_name = "DIR", conflicts_with_all = ["scene", "set", "out", "jobs", "emit"])]
        collect: Option<PathBuf>,
        /// Nothing on stdout (errors still go to stderr).
        #[arg(long, short)]
        quiet: bool,
    },
    /// Write a state of a scene's mesh as an OBJ mesh (vertices in m, shortest round-trip
    /// decimals; 1-based faces): the positions of a state.json or of a VTU frame.
    ExportObj {
        /// The scene file (TOML) whose mesh (triangles) is written.
        scene: PathBuf,
        /// Override a scene value by its dotted key (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// A state.json or a .vtu frame (default: state.json in the scene's output folder,
        /// i.e. the last state of its latest run).
        #[arg(long)]
        from: Option<PathBuf>,
        /// The OBJ file to write.
        #[arg(long, short)]
        out: PathBuf,
    },
    /// List the term kinds a scene can name (`terms = [{ kind = ... }]`).
    Kinds,
    /// Facts about a mesh file (.obj or DisMech text): counts, boundary, edge lengths,
    /// triangle quality, orientation.
    Info {
        /// The mesh file.
        mesh: PathBuf,
    },
}

/// The schedulers `lamina sweep --emit` writes scripts for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Emit {
    /// A Slurm job array: sweep.sbatch and cases.tsv.
    Slurm,
}

const SWEEP_HELP: &str = "\
Each case is `lamina run SCENE --out DIR/<case folder> --quiet --set KEY=VALUE...` run by this \
executable; every case's scene is validated before any runs. A failed case is a row of the table \
(status, error) and does not stop the others. Exit code: 0 if every case completed, 1 if one did \
not, 2 for bad input (no case run), 130 if interrupted.
With --emit slurm: writes DIR/cases.tsv and DIR/sweep.sbatch (submit with `sbatch DIR/sweep.sbatch`), \
then `lamina sweep --collect DIR` builds DIR/sweep.csv.";

static CANCEL: AtomicBool = AtomicBool::new(false);
static CTRL_C: AtomicUsize = AtomicUsize::new(0);

/// Progress bar on stderr, shown once a run has taken more than a second.
struct Bar {
    bar: ProgressBar,
    enabled: bool,
    shown: bool,
    start: Instant,
}

impl RunObserver for Bar {
    fn started(&mut self, total: usize) {
        self.bar.set_length(total as u64);
        self.start = Instant::now();
    }
    fn step(&mut self, p: &Progress) {
        if self.enabled && !self.shown && self.start.elapsed() > Duration::from_secs(1) {
            self.bar.set_draw_target(ProgressDrawTarget::stderr());
            self.shown = true;
        }
        self.bar
            .set_message(format!("t = {:.4} s, {} Newton it, |f| {:.1e} N", p.time, p.newton_iterations, p.residual));
        self.bar.set_position(p.step as u64);
    }
    fn finished(&mut self) {
        self.bar.finish_and_clear();
    }
}

/// The `lamina` command line with the term kinds of `registry`, arguments from the process.
pub fn main_with(registry: Registry) -> ExitCode {
    main_with_args(registry, std::env::args_os())
}

/// [`main_with`] on explicit arguments (the first is the program name).
pub fn main_with_args<I, T>(registry: Registry, args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match cli.command {
        Command::Run { scene, out, set, quiet } => run(&registry, scene, out, set, quiet),
        Command::Check { scene, set } => match load_scene(&scene, &set, None, &registry) {
            Ok(s) => {
                s.warnings.iter().for_each(|w| warn(&format!("warning: {w}")));
                let text = format!("{}ok: the scene is valid\n", super::report::check_report(&s));
                finish(ExitCode::SUCCESS, say(&text))
            }
            Err(e) => fail(2, &e.to_string()),
        },
        Command::Nodes { scene, set, near, count, bbox } => nodes(&registry, &scene, &set, near, count, bbox),
        Command::Tradeoff { out, quick } => tradeoff(&out, quick),
        Command::Sweep { scene, set, out, jobs, emit, partition, time, cpus, collect, quiet } => match collect {
            Some(dir) => sweep_collect(&dir, quiet),
            None => {
                let Some(scene) = scene else { return fail(2, "give a scene file, or --collect DIR") };
                let slurm = emit.map(|_| (partition, time, cpus));
                sweep(&registry, &scene, &set, out, jobs, slurm, quiet)
            }
        },
        Command::ExportObj { scene, set, from, out } => export_obj(&registry, &scene, &set, from, &out),
        Command::Kinds => {
            let mut text = String::new();
            for (kind, summary) in registry.describe() {
                text.push_str(&format!("{kind:<16} {summary}\n"));
            }
            finish(ExitCode::SUCCESS, say(&text))
        }
        Command::Info { mesh } => match super::report::mesh_report(&mesh) {
            Ok(r) => finish(ExitCode::SUCCESS, say(&r)),
            Err(e) => fail(2, &e.to_string()),
        },
    }
}

/// `k` comma-separated finite numbers from the value of `--{flag}`.
fn numbers(flag: &str, value: &str, k: usize, what: &str) -> Result<Vec<f64>, String> {
    let bad = || format!("--{flag} {value}: expected {what} ({k} comma-separated finite numbers, m)");
    let v: Vec<f64> = value.split(',').map(|t| t.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad())?;
    if v.len() != k || v.iter().any(|x| !x.is_finite()) {
        return Err(bad());
    }
    Ok(v)
}

/// The query of `lamina nodes` from its arguments.
fn node_query(near: Option<String>, count: Option<usize>, bbox: Option<String>) -> Result<NodeQuery, String> {
    match (near, bbox) {
        (Some(_), Some(_)) => Err("give either --near or --box, not both".into()),
        (None, None) => Err("give --near x,y,z [--count k] or --box xmin,xmax,ymin,ymax,zmin,zmax".into()),
        (None, Some(_)) if count.is_some() => Err("--count goes with --near, not --box".into()),
        (Some(p), None) => {
            let v = numbers("near", &p, 3, "x,y,z")?;
            let count = count.unwrap_or(1);
            if count == 0 {
                return Err("--count 0: expected >= 1".into());
            }
            Ok(NodeQuery::Near { point: [v[0], v[1], v[2]], count })
        }
        (None, Some(b)) => {
            let v = numbers("box", &b, 6, "xmin,xmax,ymin,ymax,zmin,zmax")?;
            for (axis, name) in ["x", "y", "z"].iter().enumerate() {
                if v[2 * axis] > v[2 * axis + 1] {
                    return Err(format!(
                        "--box {b}: {name}min = {} > {name}max = {}: expected min <= max",
                        v[2 * axis],
                        v[2 * axis + 1]
                    ));
                }
            }
            Ok(NodeQuery::Box { lo: [v[0], v[2], v[4]], hi: [v[1], v[3], v[5]] })
        }
    }
}

fn nodes(
    registry: &Registry,
    scene: &std::path::Path,
    set: &[String],
    near: Option<String>,
    count: Option<usize>,
    bbox: Option<String>,
) -> ExitCode {
    let query = match node_query(near, count, bbox) {
        Ok(q) => q,
        Err(e) => return fail(2, &e),
    };
    let s = match load_scene(scene, set, None, registry) {
        Ok(s) => s,
        Err(e) => return fail(2, &e.to_string()),
    };
    let mesh = s.model.mesh();
    let text = nodes_report(mesh, &query);
    if text.is_empty() {
        let (lo, hi) = mesh.bounding_box();
        warn(&format!(
            "note: no node in the box; the mesh spans x [{:e}, {:e}], y [{:e}, {:e}], z [{:e}, {:e}] m",
            lo.x, hi.x, lo.y, hi.y, lo.z, hi.z
        ));
        return ExitCode::SUCCESS;
    }
    finish(ExitCode::SUCCESS, say(&text))
}

fn tradeoff(out: &std::path::Path, quick: bool) -> ExitCode {
    let report = match super::tradeoff::run(&super::tradeoff::Options::new(quick)) {
        Ok(r) => r,
        Err(e) => return fail(1, &e.to_string()),
    };
    match super::tradeoff::write(&report, out) {
        Ok(paths) => {
            let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
            let text = format!("trade study in {:.1} s: {}\n", report.wall, names.join(", "));
            finish(ExitCode::SUCCESS, say(&text))
        }
        Err(e) => fail(1, &e.to_string()),
    }
}

/// `lamina sweep --collect DIR`.
fn sweep_collect(dir: &std::path::Path, quiet: bool) -> ExitCode {
    match super::sweep::write_table(dir) {
        Ok((table, path)) => {
            let text = format!("{}\ntable of {} cases: {}", status_counts(&table), table.rows.len(), path.display());
            finish(ExitCode::SUCCESS, if quiet { Ok(()) } else { say(&text) })
        }
        Err(e) => fail(e.exit_code(), &e.to_string()),
    }
}

/// "N completed, M failed, ..." of a sweep table.
fn status_counts(table: &super::sweep::Table) -> String {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for r in 0..table.rows.len() {
        let s = table.get(r, "status").unwrap_or("").to_string();
        match counts.iter_mut().find(|(k, _)| *k == s) {
            Some(c) => c.1 += 1,
            None => counts.push((s, 1)),
        }
    }
    counts.iter().map(|(s, n)| format!("{n} {s}")).collect::<Vec<_>>().join(", ")
}

/// Slurm options of `lamina sweep --emit slurm`: partition, time, cpus.
type SlurmArgs = (Option<String>, Option<String>, Option<usize>);

fn sweep(
    registry: &Registry,
    scene: &std::path::Path,
    set: &[String],
    out: Option<PathBuf>,
    jobs: Option<usize>,
    slurm: Option<SlurmArgs>,
    quiet: bool,
) -> ExitCode {
    use super::sweep as sw;
    let axes = match sw::parse_axes(set) {
        Ok(a) => a,
        Err(e) => return fail(e.exit_code(), &e.to_string()),
    };
    let out = out.unwrap_or_else(|| {
        let stem = scene.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
        PathBuf::from("out").join(format!("{stem}-sweep"))
    });
    let exe = match std::env::current_exe() {
        Ok(e) => e,
        Err(e) => return fail(1, &format!("cannot find this executable (to run the cases): {e}")),
    };
    let mut plan = sw::plan(scene, &out, axes);
    if let Err(e) = sw::validate(&plan, registry) {
        return fail(e.exit_code(), &e.to_string());
    }
    let n = plan.cases.len();
    if let Some((partition, time, cpus)) = slurm {
        // The nodes may start elsewhere: absolute paths.
        let abs = |p: &std::path::Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        plan.scene = std::fs::canonicalize(&plan.scene).unwrap_or_else(|_| abs(&plan.scene));
        plan.out = abs(&plan.out);
        let o = sw::SlurmOptions {
            exe,
            partition,
            time: time.unwrap_or_else(|| "01:00:00".into()),
            cpus: cpus.unwrap_or(1),
            throttle: jobs,
        };
        return match sw::emit_slurm(&plan, &o) {
            Ok([tsv, sbatch]) => {
                let d = plan.out.display();
                let text = format!(
                    "{n} cases: {}, {}\nsubmit: sbatch {}\nthen: lamina sweep --collect {d}",
                    tsv.display(),
                    sbatch.display(),
                    sbatch.display()
                );
                finish(ExitCode::SUCCESS, if quiet { Ok(()) } else { say(&text) })
            }
            Err(e) => fail(e.exit_code(), &e.to_string()),
        };
    }
    let jobs = match jobs {
        Some(0) => return fail(2, "--jobs 0: expected at least 1"),
        Some(j) => j,
        None => std::thread::available_parallelism().map(|c| c.get()).unwrap_or(1),
    }
    .min(n);
    // First Ctrl-C: start no new case (running ones get it too and stop after their step);
    // second: exit at once.
    let _ = ctrlc::set_handler(|| {
        if CTRL_C.fetch_add(1, Ordering::SeqCst) == 0 {
            CANCEL.store(true, Ordering::SeqCst);
            warn("\ninterrupt: starting no new case (Ctrl-C again to quit at once)");
        } else {
            std::process::exit(130);
        }
    });
    if !quiet {
        let _ = say(&format!("sweep of {}: {n} cases, {jobs} at a time, in {}/", scene.display(), out.display()));
    }
    let count = AtomicUsize::new(0);
    let done = |c: &sw::Case, f: &sw::Finished| {
        let k = count.fetch_add(1, Ordering::SeqCst) + 1;
        if quiet {
            return;
        }
        let status = match f.exit_code {
            Some(0) => "completed".to_string(),
            Some(130) => "interrupted".to_string(),
            _ => format!("failed: {}", f.error),
        };
        let _ = say(&format!("[{k}/{n}] {} ({:.2} s): {status}", c.dir, f.wall));
    };
    let finished = match sw::run_local(&plan, &exe, jobs, &CANCEL, &done) {
        Ok(f) => f,
        Err(e) => return fail(e.exit_code(), &e.to_string()),
    };
    let (table, path) = match sw::write_table(&out) {
        Ok(t) => t,
        Err(e) => return fail(e.exit_code(), &e.to_string()),
    };
    let code = if CANCEL.load(Ordering::SeqCst) {
        ExitCode::from(130)
    } else if finished.len() == n && finished.iter().all(|f| f.exit_code == Some(0)) {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    };
    let text = format!("{n} cases: {}; table: {}", status_counts(&table), path.display());
    finish(code, if quiet { Ok(()) } else { say(&text) })
}

/// Write `text` to the locked stdout and flush it.
fn say(text: &str) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", text.strip_suffix('\n').unwrap_or(text))?;
    out.flush()
}

/// The exit code after printing: `code` when the printing succeeded or stdout was closed by
/// its reader (broken pipe: stop quietly), else 1 with the write error on stderr.
fn finish(code: ExitCode, printed: std::io::Result<()>) -> ExitCode {
    match printed {
        Ok(()) => code,
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => code,
        Err(e) => fail(1, &format!("writing to stdout: {e}")),
    }
}

fn fail(code: u8, message: &str) -> ExitCode {
    warn(&format!("error: {message}"));
    ExitCode::from(code)
}

/// Write a line to stderr, ignoring a failure (a closed pipe, a full disk): `eprintln!`
/// would panic there, and nothing is left to tell the user with.
fn warn(line: &str) {
    let mut err = std::io::stderr().lock();
    let _ = writeln!(err, "{line}");
    let _ = err.flush();
}

/// `lamina export-obj`: the positions of `from` (a state.json or a VTU frame; default the
/// scene's last state.json) on the scene's mesh, written to `out` as OBJ.
fn export_obj(registry: &Registry, scene: &Path, set: &[String], from: Option<PathBuf>, out: &Path) -> ExitCode {
    let s = match load_scene(scene, set, None, registry) {
        Ok(s) => s,
        Err(e) => return fail(2, &e.to_string()),
    };
    let from = from.unwrap_or_else(|| s.out_dir.join("state.json"));
    let mesh = s.model.mesh();
    let n = mesh.n_nodes();
    let q = if from.extension().is_some_and(|e| e.eq_ignore_ascii_case("vtu")) {
        crate::io::vtu_read::read_vtu_positions(&from)
    } else {
        crate::io::state_file::read_state(&from, n, s.model.n_dofs()).map(|mut st| {
            st.q.truncate(3 * n);
            st.q
        })
    };
    let q = match q {
        Ok(q) if q.len() == 3 * n => q,
        Ok(q) => {
            return fail(2, &format!("{}: {} points, but the scene's mesh has {n} nodes", from.display(), q.len() / 3));
        }
        Err(e) => return fail(2, &e.to_string()),
    };
    if let Err(e) = crate::io::write_atomic(out, crate::io::mesh_files::to_obj_string(mesh, Some(&q)).as_bytes()) {
        return fail(1, &e.to_string());
    }
    let text =
        format!("wrote {} ({n} vertices, {} triangles) from {}\n", out.display(), mesh.triangles.len(), from.display());
    finish(ExitCode::SUCCESS, say(&text))
}

fn run(registry: &Registry, scene_path: PathBuf, out: Option<PathBuf>, set: Vec<String>, quiet: bool) -> ExitCode {
    let scene = match load_scene(&scene_path, &set, out.as_deref(), registry) {
        Ok(s) => s,
        Err(e) => return fail(2, &e.to_string()),
    };
    scene.warnings.iter().for_each(|w| warn(&format!("warning: {w}")));
    if !quiet && scene.plan.is_large() {
        warn(&format!("note: this run writes {}", scene.plan.describe()));
    }
    // First Ctrl-C: stop after the current step; second: exit at once.
    let _ = ctrlc::set_handler(|| {
        if CTRL_C.fetch_add(1, Ordering::SeqCst) == 0 {
            CANCEL.store(true, Ordering::SeqCst);
            warn("\ninterrupt: stopping after the current step (Ctrl-C again to quit at once)");
        } else {
            std::process::exit(130);
        }
    });
    let bar = ProgressBar::with_draw_target(Some(scene.steps as u64), ProgressDrawTarget::hidden());
    bar.set_style(
        ProgressStyle::with_template("{bar:24} {pos}/{len} {msg} [{elapsed}, eta {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut observer =
        Bar { bar, enabled: !quiet && std::io::stderr().is_terminal(), shown: false, start: Instant::now() };
    let result = run_scene(&scene, &CANCEL, &mut observer);
    let dir = scene.out_dir.display();
    match result {
        Ok(summary) => {
            if quiet {
                return ExitCode::SUCCESS;
            }
            let st = &summary.statistics;
            let floor = match st.floor_decided {
                0 => String::new(),
                k => format!(" ({k} accepted at the round-off floor, not the tolerance)"),
            };
            let mut text = format!(
                "{}: {} steps, {} Newton iterations{floor}, {:.3} s\n",
                scene.title(),
                st.steps,
                st.newton_iterations,
                summary.wall_time_s.total
            );
            text.push_str(&format!("outputs in {dir}/: {}\n", summary.outputs.join(", ")));
            let when = match scene.scene.integrator.kind {
                IntegratorKind::Static => "at equilibrium".to_string(),
                _ => format!("at t = {} s", crate::time::format_time(summary.final_state.t)),
            };
            for p in &summary.final_state.tracked {
                text.push_str(&format!(
                    "node {} {when}: x = {:.9e} m, y = {:.9e} m, z = {:.9e} m\n",
                    p.node, p.x, p.y, p.z
                ));
            }
            finish(ExitCode::SUCCESS, say(&text))
        }
        Err(e) => {
            let code = e.exit_code();
            warn(&format!("error: {e}"));
            // Bad input stops before any output, except a singular system (exit 2 too).
            if code != 2 || matches!(e, super::run::RunError::Solve { .. }) {
                warn(&format!("outputs up to the last completed step are in {dir}/ (summary.json has the status)"));
            }
            ExitCode::from(code as u8)
        }
    }
}
