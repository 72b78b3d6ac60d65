//! Parameter sweeps: the cartesian product of `--set` values run as separate `lamina run`
//! cases, locally on a bounded number of processes or as a Slurm job array, and one table
//! (`sweep.csv`) of every case's settings and final figures.
//!
//! Values: `--set key=v1,v2,...` gives the values of one key; commas inside brackets,
//! braces or quotes do not separate values (`--set loads.gravity=[0,0,-9.81],[0,0,-1.62]`
//! is two values, `--set mesh.path="a,b.obj"` one). Each value is then a `--set key=value`
//! of `lamina run` (the same parsing and validation). The cases are the product of the
//! keys' values, the first key varying slowest; case `k` (0-based) goes to the folder
//! `case_<k>_<name>=<value>_...` in the sweep folder, `<k>` zero-padded to at least three
//! digits, one `<name>=<value>` per key with more than one value (`<name>`: the key's last
//! part, with the part before when the last is a list index; characters other than
//! letters, digits and `.+-_=` replaced by `_`; at most 120 characters in all).
//!
//! The sweep folder holds `cases.tsv` (one line per case, tab-separated: index, case
//! folder relative to the sweep folder, then each `key=value`), each case's folder (a
//! `lamina run` output folder plus `lamina.log`: the run's stderr and a last line
//! `exit code N`) and `sweep.csv`, which [`collect`] builds from the case folders alone (so
//! it also works after a Slurm job array). The table's columns are listed in
//! [`TABLE_COLUMNS_DOC`].

use crate::energy::Registry;
use crate::io::{IoError, fmt_real, read_text, write_atomic};
use crate::scene::{SceneError, load_scene};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

/// The columns of `sweep.csv`, in order (for the README and `--help`).
pub const TABLE_COLUMNS_DOC: &str = "case, dir, one column per swept key (its value as given), status \
(completed | failed | interrupted | running | not run), exit_code, steps, t (s; load factor for static), \
newton_iterations, wall_time_s (the run's own), node<i>_x/_y/_z (m, final tracked positions), \
max_displacement (m), reaction_fx/_fy/_fz (N, total support reaction), energy_<name> (J, the last row of \
energy.csv: each term, kinetic, gravity_potential, load_potential, total), error (its first line)";

/// A sweep that cannot be set up, run or collected.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A malformed `--set` of the sweep (missing `=`, an empty value, a key given twice).
    #[error("--set {arg}: {message}")]
    Set {
        /// The argument.
        arg: String,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A case's scene is invalid (found before any case runs).
    #[error("case {case} ({dir}): {source}")]
    Scene {
        /// Case index (0-based).
        case: usize,
        /// The case folder (relative to the sweep folder).
        dir: String,
        /// The scene's error, located as `lamina run` locates it.
        source: Box<SceneError>,
    },
    /// A bad sweep option (`--jobs 0`, a Slurm value the script cannot hold).
    #[error("{0}")]
    Option(String),
    /// `cases.tsv` cannot be read (`--collect` of a folder that is not a sweep's).
    #[error("{0} (--collect wants a sweep folder: the --out of `lamina sweep`)")]
    NoCaseList(IoError),
    /// A line of `cases.tsv` that does not parse.
    #[error("{path}:{line}: {message}")]
    CaseList {
        /// The case list.
        path: PathBuf,
        /// Line (1-based).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The `lamina run` child process could not be started.
    #[error("cannot start {exe}: {message}")]
    Spawn {
        /// The executable.
        exe: PathBuf,
        /// The operating system's explanation.
        message: String,
    },
    /// Reading or writing a file.
    #[error("{0}")]
    Io(#[from] IoError),
}

impl SweepError {
    /// Exit code of the CLI: 2 for bad input, 1 for a failure to run or write.
    pub fn exit_code(&self) -> u8 {
        match self {
            SweepError::Set { .. }
            | SweepError::Scene { .. }
            | SweepError::Option(_)
            | SweepError::NoCaseList(_)
            | SweepError::CaseList { .. } => 2,
            SweepError::Spawn { .. } | SweepError::Io(_) => 1,
        }
    }
}

/// One swept key and its values (TOML text, as given).
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// The dotted key (`stepper.dt`).
    pub key: String,
    /// Its values, in the order given.
    pub values: Vec<String>,
}

/// One case of a sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Case {
    /// Index (0-based), the Slurm array task id.
    pub index: usize,
    /// Output folder, relative to the sweep folder.
    pub dir: String,
    /// The `--set` arguments of its `lamina run` (`key=value`, one per swept key).
    pub set: Vec<String>,
}

/// A sweep: the scene, the sweep folder and the cases.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The scene file.
    pub scene: PathBuf,
    /// The sweep folder.
    pub out: PathBuf,
    /// The swept keys.
    pub axes: Vec<Axis>,
    /// The cases, by index.
    pub cases: Vec<Case>,
}

/// Split `text` at the commas outside brackets, braces and quotes.
pub fn split_values(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut depth = 0i32;
    let mut quote: Option<char> = None;
    let mut escaped = false;
    let mut cur = String::new();
    for c in text.chars() {
        match quote {
            Some(q) => {
                if escaped {
                    escaped = false;
                } else if c == '\\' && q == '"' {
                    escaped = true;
                } else if c == q {
                    quote = None;
                }
            }
            None => match c {
                '"' | '\'' => quote = Some(c),
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                ',' if depth <= 0 => {
                    out.push(std::mem::take(&mut cur).trim().to_string());
                    continue;
                }
                _ => {}
            },
        }
        cur.push(c);
    }
    out.push(cur.trim().to_string());
    out
}

/// The swept keys of the sweep's `--set` arguments (`key=v1,v2,...`).
pub fn parse_axes(set: &[String]) -> Result<Vec<Axis>, SweepError> {
    let mut axes: Vec<Axis> = Vec::new();
    for arg in set {
        let bad = |message: String| SweepError::Set { arg: arg.clone(), message };
        let Some((key, values)) = arg.split_once('=') else {
            return Err(bad("expected KEY=VALUE[,VALUE...], e.g. stepper.dt=0.01,0.005".into()));
        };
        let key = key.trim();
        if key.is_empty() {
            return Err(bad("the key is empty: expected KEY=VALUE[,VALUE...]".into()));
        }
        if axes.iter().any(|a| a.key == key) {
            return Err(bad(format!("{key} is given twice: give all its values in one --set {key}=a,b,...")));
        }
        let values = split_values(values);
        if let Some(k) = values.iter().position(|v| v.is_empty()) {
            return Err(bad(format!("value {} of {} is empty", k + 1, values.len())));
        }
        if values.iter().any(|v| v.contains(['\t', '\n', '\r'])) {
            return Err(bad("a value holds a tab or a line break (cases.tsv cannot hold it)".into()));
        }
        axes.push(Axis { key: key.to_string(), values });
    }
    Ok(axes)
}

/// The short name of a key in case folder names: its last part, with the part before when
/// the last is a list index (`terms.1.backend` -> `backend`, `loads.gravity.2` ->
/// `gravity.2`).
fn short_key(key: &str) -> String {
    let parts: Vec<&str> = key.split('.').collect();
    match parts.as_slice() {
        [.., a, b] if b.parse::<usize>().is_ok() => format!("{a}.{b}"),
        [.., b] => b.to_string(),
        [] => String::new(),
    }
}

fn sanitize(text: &str) -> String {
    text.chars().map(|c| if c.is_ascii_alphanumeric() || ".+-_=".contains(c) { c } else { '_' }).collect()
}

/// The folder name of case `index` of `n` with the values of the keys that vary (see the
/// module docs).
pub fn case_dir_name(index: usize, n: usize, varying: &[(&str, &str)]) -> String {
    let width = n.saturating_sub(1).to_string().len().max(3);
    let mut name = format!("case_{index:0width$}");
    for (key, value) in varying {
        name.push_str(&format!("_{}={}", short_key(key), sanitize(value)));
    }
    if name.len() > 120 {
        name.truncate(120);
    }
    name
}

/// The cases of `axes` (their cartesian product, the first key varying slowest).
pub fn plan(scene: &Path, out: &Path, axes: Vec<Axis>) -> Plan {
    let n: usize = axes.iter().map(|a| a.values.len()).product();
    let mut cases = Vec::with_capacity(n);
    for index in 0..n {
        // Mixed-radix digits of the index, the last key fastest.
        let mut rest = index;
        let mut pick = vec![0; axes.len()];
        for (k, a) in axes.iter().enumerate().rev() {
            pick[k] = rest % a.values.len();
            rest /= a.values.len();
        }
        let varying: Vec<(&str, &str)> = axes
            .iter()
            .zip(&pick)
            .filter(|(a, _)| a.values.len() > 1)
            .map(|(a, &p)| (a.key.as_str(), a.values[p].as_str()))
            .collect();
        cases.push(Case {
            index,
            dir: case_dir_name(index, n, &varying),
            set: axes.iter().zip(&pick).map(|(a, &p)| format!("{}={}", a.key, a.values[p])).collect(),
        });
    }
    Plan { scene: scene.to_path_buf(), out: out.to_path_buf(), axes, cases }
}

/// Load every case's scene (with its overrides, into its folder) as `lamina run` would;
/// the first invalid one is the error. Nothing is written.
pub fn validate(plan: &Plan, registry: &Registry) -> Result<(), SweepError> {
    for c in &plan.cases {
        load_scene(&plan.scene, &c.set, Some(&plan.out.join(&c.dir)), registry).map_err(|e| SweepError::Scene {
            case: c.index,
            dir: c.dir.clone(),
            source: Box::new(e),
        })?;
    }
    Ok(())
}

/// The text of `cases.tsv`: one line per case, tab-separated: index, folder, `key=value`....
pub fn cases_tsv(plan: &Plan) -> String {
    let mut text = String::new();
    for c in &plan.cases {
        text.push_str(&format!("{}\t{}", c.index, c.dir));
        for s in &c.set {
            text.push('\t');
            text.push_str(s);
        }
        text.push('\n');
    }
    text
}

/// Read the cases of `dir/cases.tsv`.
pub fn read_cases(dir: &Path) -> Result<Vec<Case>, SweepError> {
    let path = dir.join("cases.tsv");
    let text = read_text(&path).map_err(SweepError::NoCaseList)?;
    let mut cases = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let bad = |message: String| SweepError::CaseList { path: path.clone(), line: k + 1, message };
        let f: Vec<&str> = line.split('\t').collect();
        let index: usize = f[0].parse().map_err(|_| bad(format!("'{}' is not a case index", f[0])))?;
        if index != k {
            return Err(bad(format!("case index {index}: expected {k} (one line per case, in order)")));
        }
        let dir = f.get(1).filter(|d| !d.is_empty()).ok_or_else(|| bad("no case folder".into()))?;
        if let Some(s) = f[2..].iter().find(|s| !s.contains('=')) {
            return Err(bad(format!("'{s}' is not KEY=VALUE")));
        }
        cases.push(Case { index, dir: dir.to_string(), set: f[2..].iter().map(|s| s.to_string()).collect() });
    }
    Ok(cases)
}

/// Remove the `summary.json` and `lamina.log` an earlier sweep left in `plan`'s case folders
/// (only these two files, which lamina writes), so that a case that does not run this time
/// shows as `not run`, never with old figures.
pub fn clear_stale(plan: &Plan) {
    for c in &plan.cases {
        for f in ["summary.json", "lamina.log"] {
            let _ = std::fs::remove_file(plan.out.join(&c.dir).join(f));
        }
    }
}

/// What happened to one case of a local sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Finished {
    /// Case index.
    pub index: usize,
    /// The exit code of its `lamina run` (`None`: killed by a signal).
    pub exit_code: Option<i32>,
    /// The first line of its error (empty when it completed).
    pub error: String,
    /// Wall time of the child process (s).
    pub wall: f64,
}

/// The first error line of a run's stderr (`error: ` removed), else its first non-empty line.
fn first_error(stderr: &str) -> String {
    stderr
        .lines()
        .find_map(|l| l.strip_prefix("error: "))
        .or_else(|| stderr.lines().find(|l| !l.trim().is_empty()))
        .unwrap_or("")
        .trim()
        .to_string()
}

/// Run `plan`'s cases with `exe run SCENE --out CASE --quiet --set ...`, at most `jobs` at
/// a time; writes `cases.tsv` first and each case's `lamina.log` when it ends. A case is
/// not started once `cancel` is set. `done` is called (from one thread at a time) as each
/// case ends. Returns the finished cases by index (cases never started are left out).
pub fn run_local(
    plan: &Plan,
    exe: &Path,
    jobs: usize,
    cancel: &AtomicBool,
    done: &(dyn Fn(&Case, &Finished) + Sync),
) -> Result<Vec<Finished>, SweepError> {
    if jobs == 0 {
        return Err(SweepError::Option("--jobs 0: expected at least 1".into()));
    }
    clear_stale(plan);
    write_atomic(&plan.out.join("cases.tsv"), cases_tsv(plan).as_bytes())?;
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Finished>> = Mutex::new(Vec::new());
    let failure: Mutex<Option<SweepError>> = Mutex::new(None);
    let worker = || {
        loop {
            if cancel.load(Ordering::SeqCst) || failure.lock().map(|f| f.is_some()).unwrap_or(true) {
                return;
            }
            let k = next.fetch_add(1, Ordering::SeqCst);
            let Some(case) = plan.cases.get(k) else { return };
            match run_case(plan, case, exe) {
                Ok(f) => {
                    if let Ok(mut r) = results.lock() {
                        done(case, &f);
                        r.push(f);
                    }
                }
                Err(e) => {
                    if let Ok(mut slot) = failure.lock() {
                        slot.get_or_insert(e);
                    }
                    return;
                }
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 0..jobs.min(plan.cases.len()) {
            s.spawn(worker);
        }
    });
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    let mut r = results.into_inner().unwrap_or_default();
    r.sort_by_key(|f| f.index);
    Ok(r)
}

/// Run one case as a child process and write its `lamina.log`.
fn run_case(plan: &Plan, case: &Case, exe: &Path) -> Result<Finished, SweepError> {
    let dir = plan.out.join(&case.dir);
    let mut cmd = Command::new(exe);
    cmd.arg("run").arg(&plan.scene).arg("--out").arg(&dir).arg("--quiet");
    for s in &case.set {
        cmd.arg("--set").arg(s);
    }
    let t0 = Instant::now();
    let out = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .map_err(|e| SweepError::Spawn { exe: exe.to_path_buf(), message: e.to_string() })?;
    let wall = t0.elapsed().as_secs_f64();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let mut log = stderr.clone();
    if !log.is_empty() && !log.ends_with('\n') {
        log.push('\n');
    }
    match out.status.code() {
        Some(c) => log.push_str(&format!("exit code {c}\n")),
        None => log.push_str("killed by a signal\n"),
    }
    write_atomic(&dir.join("lamina.log"), log.as_bytes())?;
    Ok(Finished { index: case.index, exit_code: out.status.code(), error: first_error(&stderr), wall })
}

/// The sweep table: a header and one row per case.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// One row per case, by index, a field per column (empty when not known).
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// The field of `column` in row `row`, if that column exists.
    pub fn get(&self, row: usize, column: &str) -> Option<&str> {
        let c = self.header.iter().position(|h| h == column)?;
        self.rows.get(row)?.get(c).map(String::as_str)
    }

    /// The table as CSV (RFC 4180: a field with a comma, quote or line break is quoted).
    pub fn csv(&self) -> String {
        let field = |f: &str| {
            if f.contains([',', '"', '\n', '\r']) { format!("\"{}\"", f.replace('"', "\"\"")) } else { f.to_string() }
        };
        let mut text = String::new();
        for row in std::iter::once(&self.header).chain(&self.rows) {
            let f: Vec<String> = row.iter().map(|f| field(f)).collect();
            text.push_str(&f.join(","));
            text.push('\n');
        }
        text
    }
}

/// (column, value) pairs of a table row.
type Fields = Vec<(String, String)>;

/// The figures of one case folder: the fixed columns, then those that depend on the case
/// (tracked nodes, energies) with the error last.
fn case_figures(dir: &Path) -> (Fields, Fields) {
    let mut fixed = Fields::new();
    let mut extra = Fields::new();
    let log = std::fs::read_to_string(dir.join("lamina.log")).ok();
    let exit_code = log
        .as_deref()
        .and_then(|l| l.lines().rev().find_map(|l| l.strip_prefix("exit code ")))
        .map(|c| c.trim().to_string());
    let summary: Option<serde_json::Value> =
        std::fs::read_to_string(dir.join("summary.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    let num = |v: &serde_json::Value| v.as_f64().map(fmt_real).unwrap_or_default();
    let int = |v: &serde_json::Value| v.as_u64().map(|k| k.to_string()).unwrap_or_default();
    let (status, mut error) = match (&summary, &log) {
        (Some(s), _) => (
            s["status"].as_str().unwrap_or("").to_string(),
            s["error"].as_str().and_then(|e| e.lines().next()).unwrap_or("").to_string(),
        ),
        (None, Some(_)) => ("failed".to_string(), String::new()),
        (None, None) => ("not run".to_string(), String::new()),
    };
    if error.is_empty()
        && status != "completed"
        && let Some(l) = &log
    {
        error = first_error(l.lines().filter(|l| !l.starts_with("exit code ")).collect::<Vec<_>>().join("\n").as_str());
    }
    fixed.push(("status".into(), status));
    fixed.push(("exit_code".into(), exit_code.unwrap_or_default()));
    if let Some(s) = &summary {
        let f = &s["final"];
        fixed.push(("steps".into(), int(&f["step"])));
        fixed.push(("t".into(), num(&f["t"])));
        fixed.push(("newton_iterations".into(), int(&s["statistics"]["newton_iterations"])));
        fixed.push(("wall_time_s".into(), num(&s["wall_time_s"]["total"])));
        for p in f["tracked"].as_array().into_iter().flatten() {
            let node = int(&p["node"]);
            for c in ["x", "y", "z"] {
                extra.push((format!("node{node}_{c}"), num(&p[c])));
            }
        }
        extra.push(("max_displacement".into(), num(&f["max_displacement"])));
        let total = &f["reactions"]["total"];
        for c in ["fx", "fy", "fz"] {
            extra.push((format!("reaction_{c}"), num(&total[c])));
        }
    }
    // Energies: the last row of energy.csv (the last converged state, as the summary's).
    if summary.is_some()
        && let Ok(text) = std::fs::read_to_string(dir.join("energy.csv"))
    {
        let lines: Vec<&str> = text.lines().filter(|l| !l.is_empty()).collect();
        if let [head, .., last] = lines.as_slice() {
            for (name, value) in head.split(',').zip(last.split(',')) {
                if !["step", "t", "newton_iterations", "residual"].contains(&name) {
                    extra.push((format!("energy_{name}"), value.to_string()));
                }
            }
        }
    }
    extra.push(("error".into(), error));
    (fixed, extra)
}

/// Build the table of the sweep in `dir` from its `cases.tsv` and its case folders (see
/// [`TABLE_COLUMNS_DOC`]); tracked-node and energy columns are the union over the cases, in
/// order of first appearance.
pub fn collect(dir: &Path) -> Result<Table, SweepError> {
    let cases = read_cases(dir)?;
    let mut keys: Vec<String> = Vec::new();
    for c in &cases {
        for s in &c.set {
            let k = s.split_once('=').map(|(k, _)| k).unwrap_or(s);
            if !keys.iter().any(|x| x == k) {
                keys.push(k.to_string());
            }
        }
    }
    let fixed_names = ["status", "exit_code", "steps", "t", "newton_iterations", "wall_time_s"];
    let mut extra_names: Vec<String> = Vec::new();
    let mut maps: Vec<BTreeMap<String, String>> = Vec::new();
    for c in &cases {
        let mut m = BTreeMap::new();
        m.insert("case".to_string(), c.index.to_string());
        m.insert("dir".to_string(), c.dir.clone());
        for s in &c.set {
            if let Some((k, v)) = s.split_once('=') {
                m.insert(k.to_string(), v.to_string());
            }
        }
        let (fixed, extra) = case_figures(&dir.join(&c.dir));
        m.extend(fixed);
        for (k, v) in extra {
            if k != "error" && !extra_names.contains(&k) {
                extra_names.push(k.clone());
            }
            m.insert(k, v);
        }
        maps.push(m);
    }
    let mut header: Vec<String> = vec!["case".into(), "dir".into()];
    header.extend(keys);
    header.extend(fixed_names.iter().map(|s| s.to_string()));
    header.extend(extra_names);
    header.push("error".into());
    let rows = maps.iter().map(|m| header.iter().map(|h| m.get(h).cloned().unwrap_or_default()).collect()).collect();
    Ok(Table { header, rows })
}

/// [`collect`] the sweep in `dir` and write `dir/sweep.csv`; returns the table and the path.
pub fn write_table(dir: &Path) -> Result<(Table, PathBuf), SweepError> {
    let table = collect(dir)?;
    let path = dir.join("sweep.csv");
    write_atomic(&path, table.csv().as_bytes())?;
    Ok((table, path))
}

/// Options of the Slurm job-array script.
#[derive(Clone, Debug, PartialEq)]
pub struct SlurmOptions {
    /// `lamina` executable the tasks run (default of `$LAMINA` in the script).
    pub exe: PathBuf,
    /// `--partition`; `None` writes it commented out (`##SBATCH --partition=CHANGE_ME`).
    pub partition: Option<String>,
    /// `--time` per task (`[D-]HH:MM:SS` or minutes).
    pub time: String,
    /// `--cpus-per-task`.
    pub cpus: usize,
    /// At most this many tasks at once (`--array=0-N%K`), `None` for Slurm's choice.
    pub throttle: Option<usize>,
}

/// Single-quote `text` for the shell.
fn sh_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// The text of `sweep.sbatch` for `plan`, whose scene and folder are absolute paths.
pub fn slurm_script(plan: &Plan, o: &SlurmOptions) -> Result<String, SweepError> {
    let opt = |m: String| Err(SweepError::Option(m));
    if o.time.is_empty() || !o.time.chars().all(|c| c.is_ascii_digit() || c == ':' || c == '-') {
        return opt(format!("--time {}: expected [D-]HH:MM:SS or minutes, e.g. 01:30:00", o.time));
    }
    if o.cpus == 0 {
        return opt("--cpus 0: expected at least 1".into());
    }
    if let Some(p) = &o.partition
        && (p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || "_-.,".contains(c)))
    {
        return opt(format!("--partition {p}: expected a partition name (letters, digits, _ - . ,)"));
    }
    if o.throttle == Some(0) {
        return opt("--jobs 0: expected at least 1".into());
    }
    let out = plan.out.display().to_string();
    if out.contains(char::is_whitespace) {
        return opt(format!("--out {out}: #SBATCH lines cannot hold a path with spaces; choose a folder without"));
    }
    let n = plan.cases.len();
    let array = match o.throttle {
        Some(k) => format!("0-{}%{k}", n - 1),
        None => format!("0-{}", n - 1),
    };
    let partition = match &o.partition {
        Some(p) => format!("#SBATCH --partition={p}"),
        None => {
            "##SBATCH --partition=CHANGE_ME   # remove one '#' and name a partition (or: --partition NAME)".to_string()
        }
    };
    Ok(format!(
        r#"#!/bin/bash
# lamina sweep: {n} cases of {scene} as a Slurm job array, written by `lamina sweep --emit slurm`.
# Submit: sbatch {out}/sweep.sbatch
# Then, when the tasks are done: lamina sweep --collect {out}  (writes {out}/sweep.csv)
# Task K runs line K+1 of cases.tsv (tab-separated: index, output folder, KEY=VALUE...) with `lamina run`.
# The executable: $LAMINA if set when submitting (sbatch passes the environment), else the one below.
#SBATCH --job-name=lamina-sweep
#SBATCH --array={array}
#SBATCH --time={time}
#SBATCH --cpus-per-task={cpus}
{partition}
#SBATCH --chdir={out}
#SBATCH --output={out}/slurm-%A_%a.out
default_lamina={exe}
LAMINA="${{LAMINA:-$default_lamina}}"
SCENE={scene_q}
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
        scene = plan.scene.display(),
        scene_q = sh_quote(&plan.scene.display().to_string()),
        time = o.time,
        cpus = o.cpus,
        exe = sh_quote(&o.exe.display().to_string()),
    ))
}

/// Write `cases.tsv` and `sweep.sbatch` of `plan` into its folder; returns their paths.
pub fn emit_slurm(plan: &Plan, o: &SlurmOptions) -> Result<[PathBuf; 2], SweepError> {
    let script = slurm_script(plan, o)?;
    let tsv = plan.out.join("cases.tsv");
    let sbatch = plan.out.join("sweep.sbatch");
    clear_stale(plan);
    write_atomic(&tsv, cases_tsv(plan).as_bytes())?;
    write_atomic(&sbatch, script.as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(&sbatch, std::fs::Permissions::from_mode(0o755));
    }
    Ok([tsv, sbatch])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axes(set: &[&str]) -> Vec<Axis> {
        parse_axes(&set.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn values_split_at_top_level_commas_only() {
        assert_eq!(split_values("0.01, 0.005"), vec!["0.01", "0.005"]);
        assert_eq!(split_values("[0,0,-9.81],[0,0,-1.62]"), vec!["[0,0,-9.81]", "[0,0,-1.62]"]);
        assert_eq!(split_values(r#""a,b.obj","c\",d.obj""#), vec![r#""a,b.obj""#, r#""c\",d.obj""#]);
        assert_eq!(split_values("{ nodes = [0, 1] },'x,y'"), vec!["{ nodes = [0, 1] }", "'x,y'"]);
        assert_eq!(split_values("1e-3"), vec!["1e-3"]);
    }

    #[test]
    fn bad_sweep_sets_are_located_errors() {
        let err =
            |s: &[&str]| parse_axes(&s.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap_err().to_string();
        assert_eq!(err(&["stepper.dt"]), "--set stepper.dt: expected KEY=VALUE[,VALUE...], e.g. stepper.dt=0.01,0.005");
        assert_eq!(err(&["stepper.dt=0.01,"]), "--set stepper.dt=0.01,: value 2 of 2 is empty");
        assert_eq!(
            err(&["stepper.dt=1", "stepper.dt=2"]),
            "--set stepper.dt=2: stepper.dt is given twice: give all its values in one --set stepper.dt=a,b,..."
        );
        assert_eq!(err(&["=1"]), "--set =1: the key is empty: expected KEY=VALUE[,VALUE...]");
    }

    #[test]
    fn the_product_varies_the_first_key_slowest_and_names_the_varying_keys() {
        let p = plan(
            Path::new("s.toml"),
            Path::new("sw"),
            axes(&["stepper.dt=0.01,0.005", "output.every=2", "material.thickness=0.5e-3,1e-3,2e-3"]),
        );
        let dirs: Vec<&str> = p.cases.iter().map(|c| c.dir.as_str()).collect();
        assert_eq!(
            dirs,
            vec![
                "case_000_dt=0.01_thickness=0.5e-3",
                "case_001_dt=0.01_thickness=1e-3",
                "case_002_dt=0.01_thickness=2e-3",
                "case_003_dt=0.005_thickness=0.5e-3",
                "case_004_dt=0.005_thickness=1e-3",
                "case_005_dt=0.005_thickness=2e-3",
            ]
        );
        assert_eq!(p.cases[4].set, vec!["stepper.dt=0.005", "output.every=2", "material.thickness=1e-3"]);
        assert_eq!(
            cases_tsv(&p).lines().nth(4).unwrap(),
            "4\tcase_004_dt=0.005_thickness=1e-3\tstepper.dt=0.005\toutput.every=2\tmaterial.thickness=1e-3"
        );
        // No --set: one case, no values in its name.
        let one = plan(Path::new("s.toml"), Path::new("sw"), Vec::new());
        assert_eq!(one.cases, vec![Case { index: 0, dir: "case_000".into(), set: Vec::new() }]);
    }

    #[test]
    fn case_names_are_padded_sanitized_and_bounded() {
        assert_eq!(case_dir_name(7, 1000, &[]), "case_007");
        assert_eq!(case_dir_name(7, 1001, &[]), "case_0007");
        assert_eq!(case_dir_name(3, 5, &[("loads.gravity", "[0, 0, -9.81]")]), "case_003_gravity=_0__0__-9.81_");
        assert_eq!(case_dir_name(0, 2, &[("terms.1.backend", "\"analytic\"")]), "case_000_backend=_analytic_");
        assert_eq!(case_dir_name(0, 2, &[("loads.gravity.2", "-1")]), "case_000_gravity.2=-1");
        let long = "x".repeat(300);
        assert_eq!(case_dir_name(0, 2, &[("a.b", &long)]).len(), 120);
    }

    #[test]
    fn the_case_list_reads_back_and_bad_lines_are_located() {
        let dir = tempfile::tempdir().unwrap();
        let p = plan(Path::new("s.toml"), dir.path(), axes(&["stepper.dt=0.01,0.005", "loads.gravity=[0,0,-1]"]));
        std::fs::write(dir.path().join("cases.tsv"), cases_tsv(&p)).unwrap();
        assert_eq!(read_cases(dir.path()).unwrap(), p.cases);
        std::fs::write(dir.path().join("cases.tsv"), "0\tcase_000\ta=1\n2\tcase_002\ta=2\n").unwrap();
        let e = read_cases(dir.path()).unwrap_err().to_string();
        assert!(e.ends_with("cases.tsv:2: case index 2: expected 1 (one line per case, in order)"), "{e}");
    }

    /// A summary.json with the fields the table reads.
    fn summary(status: &str, error: Option<&str>, z: f64) -> String {
        serde_json::json!({
            "status": status,
            "error": error,
            "statistics": { "newton_iterations": 12 },
            "wall_time_s": { "total": 0.25 },
            "final": {
                "step": 5, "t": 0.05, "max_displacement": 2e-3,
                "tracked": [{ "node": 3, "x": 0.005, "y": -0.01, "z": z }],
                "reactions": { "groups": [], "total": { "group": "total", "dofs": 9, "fx": 0.0, "fy": 0.0, "fz": 0.0981 } }
            }
        })
        .to_string()
    }

    #[test]
    fn the_table_reports_completed_failed_and_unrun_cases() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let p = plan(Path::new("s.toml"), d, axes(&["stepper.dt=0.01,0.02", "loads.gravity=[0,0,-1],[0,0,-2]"]));
        std::fs::write(d.join("cases.tsv"), cases_tsv(&p)).unwrap();
        let case = |k: usize| d.join(&p.cases[k].dir);
        // 0: completed, with energies; 1: failed in a step; 2: bad settings (no summary); 3: not run.
        std::fs::create_dir_all(case(0)).unwrap();
        std::fs::write(case(0).join("summary.json"), summary("completed", None, -2.5e-3)).unwrap();
        std::fs::write(
            case(0).join("energy.csv"),
            "step,t,stretch,total,newton_iterations,residual\n0,0,0,0,,\n5,0.05,1e-7,-2e-5,1,3e-9\n",
        )
        .unwrap();
        std::fs::write(case(0).join("lamina.log"), "exit code 0\n").unwrap();
        std::fs::create_dir_all(case(1)).unwrap();
        std::fs::write(
            case(1).join("summary.json"),
            summary("failed", Some("solver failed after 0 completed steps\nmore"), 0.0),
        )
        .unwrap();
        std::fs::write(case(1).join("lamina.log"), "error: solver failed after 0 completed steps\nexit code 1\n")
            .unwrap();
        std::fs::create_dir_all(case(2)).unwrap();
        std::fs::write(case(2).join("lamina.log"), "error: stepper: bad\nexit code 2\n").unwrap();
        let t = collect(d).unwrap();
        assert_eq!(
            t.header,
            [
                "case",
                "dir",
                "stepper.dt",
                "loads.gravity",
                "status",
                "exit_code",
                "steps",
                "t",
                "newton_iterations",
                "wall_time_s",
                "node3_x",
                "node3_y",
                "node3_z",
                "max_displacement",
                "reaction_fx",
                "reaction_fy",
                "reaction_fz",
                "energy_stretch",
                "energy_total",
                "error"
            ]
        );
        let col = |r: usize, c: &str| t.get(r, c).unwrap().to_string();
        let statuses: Vec<String> = (0..4).map(|r| col(r, "status")).collect();
        assert_eq!(statuses, ["completed", "failed", "failed", "not run"]);
        assert_eq!(
            (col(0, "node3_z"), col(0, "energy_total"), col(0, "reaction_fz")),
            ("-0.0025".into(), "-2e-5".into(), "0.0981".into())
        );
        assert_eq!(
            (col(1, "exit_code"), col(1, "error")),
            ("1".into(), "solver failed after 0 completed steps".into())
        );
        assert_eq!(
            (col(2, "exit_code"), col(2, "error"), col(2, "node3_z")),
            ("2".into(), "stepper: bad".into(), String::new())
        );
        assert_eq!((col(3, "exit_code"), col(3, "error")), (String::new(), String::new()));
        assert_eq!(col(1, "loads.gravity"), "[0,0,-2]");
        // A value with commas is one quoted CSV field.
        let csv = t.csv();
        assert!(
            csv.lines().nth(2).unwrap().starts_with("1,case_001_dt=0.01_gravity=_0_0_-2_,0.01,\"[0,0,-2]\",failed,1,"),
            "{csv}"
        );
    }

    #[test]
    fn stale_case_results_are_cleared_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let p = plan(Path::new("s.toml"), dir.path(), axes(&["stepper.dt=0.01,0.02"]));
        let case = dir.path().join(&p.cases[1].dir);
        std::fs::create_dir_all(&case).unwrap();
        for f in ["summary.json", "lamina.log", "notes.txt"] {
            std::fs::write(case.join(f), "old").unwrap();
        }
        std::fs::write(dir.path().join("cases.tsv"), cases_tsv(&p)).unwrap();
        clear_stale(&p);
        let left: Vec<bool> =
            ["summary.json", "lamina.log", "notes.txt"].iter().map(|f| case.join(f).exists()).collect();
        assert_eq!(left, [false, false, true]);
        assert_eq!(collect(dir.path()).unwrap().get(1, "status"), Some("not run"));
    }

    #[test]
    fn the_slurm_script_is_exactly_the_documented_one() {
        let p = plan(Path::new("/data/s.toml"), Path::new("/scratch/sw"), axes(&["stepper.dt=0.01,0.005,0.0025"]));
        let o = SlurmOptions {
            exe: "/opt/bin/lamina".into(),
            partition: None,
            time: "01:00:00".into(),
            cpus: 1,
            throttle: None,
        };
        let expected = r#"#!/bin/bash
# lamina sweep: 3 cases of /data/s.toml as a Slurm job array, written by `lamina sweep --emit slurm`.
# Submit: sbatch /scratch/sw/sweep.sbatch
# Then, when the tasks are done: lamina sweep --collect /scratch/sw  (writes /scratch/sw/sweep.csv)
# Task K runs line K+1 of cases.tsv (tab-separated: index, output folder, KEY=VALUE...) with `lamina run`.
# The executable: $LAMINA if set when submitting (sbatch passes the environment), else the one below.
#SBATCH --job-name=lamina-sweep
#SBATCH --array=0-2
#SBATCH --time=01:00:00
#SBATCH --cpus-per-task=1
##SBATCH --partition=CHANGE_ME   # remove one '#' and name a partition (or: --partition NAME)
#SBATCH --chdir=/scratch/sw
#SBATCH --output=/scratch/sw/slurm-%A_%a.out
default_lamina='/opt/bin/lamina'
LAMINA="${LAMINA:-$default_lamina}"
SCENE='/data/s.toml'
line=$(sed -n "$((SLURM_ARRAY_TASK_ID + 1))p" cases.tsv)
IFS=$'\t' read -r -a f <<< "$line"
dir="${f[1]}"
args=()
for kv in "${f[@]:2}"; do args+=(--set "$kv"); done
mkdir -p "$dir"
rm -f "$dir/summary.json"
"$LAMINA" run "$SCENE" --out "$dir" --quiet "${args[@]}" 2> "$dir/lamina.log"
code=$?
echo "exit code $code" >> "$dir/lamina.log"
exit "$code"
"#;
        assert_eq!(slurm_script(&p, &o).unwrap(), expected);
        let o2 = SlurmOptions {
            partition: Some("short".into()),
            time: "2-00:30:00".into(),
            cpus: 4,
            throttle: Some(2),
            ..o.clone()
        };
        let s = slurm_script(&p, &o2).unwrap();
        let sbatch: Vec<&str> = s.lines().filter(|l| l.starts_with("#SBATCH")).collect();
        assert_eq!(
            sbatch,
            [
                "#SBATCH --job-name=lamina-sweep",
                "#SBATCH --array=0-2%2",
                "#SBATCH --time=2-00:30:00",
                "#SBATCH --cpus-per-task=4",
                "#SBATCH --partition=short",
                "#SBATCH --chdir=/scratch/sw",
                "#SBATCH --output=/scratch/sw/slurm-%A_%a.out",
            ]
        );
        let bad = |o: SlurmOptions| slurm_script(&p, &o).unwrap_err().to_string();
        assert_eq!(
            bad(SlurmOptions { time: "1h".into(), ..o.clone() }),
            "--time 1h: expected [D-]HH:MM:SS or minutes, e.g. 01:30:00"
        );
        assert_eq!(
            bad(SlurmOptions { partition: Some("a b".into()), ..o.clone() }),
            "--partition a b: expected a partition name (letters, digits, _ - . ,)"
        );
        assert_eq!(bad(SlurmOptions { cpus: 0, ..o }), "--cpus 0: expected at least 1");
    }

    #[test]
    fn shell_quoting_survives_quotes() {
        assert_eq!(sh_quote("/a b/it's"), r"'/a b/it'\''s'");
    }
}
