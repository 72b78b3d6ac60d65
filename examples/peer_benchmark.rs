//! The peer benchmark: DisMech's shell cantilever (mesh `../shared/meshes/equilateral_mesh_40.txt`,
//! 451 nodes, 1353 DOF), nodes with x <= 0.01 m clamped, Y = 2e8 Pa, h = 1 mm,
//! rho = 1200 kg/m^3 (mass rho h A / 3 per triangle vertex), gravity -9.81 m/s^2 along z,
//! implicit Euler with dt = 0.01 s for 80 steps, theta_bar = 0.
//!
//! For both derivative backends (ad, analytic) and three stopping rules (`dismech`: DisMech's
//! own rule with Py-DiSMech's defaults, no line search, compared with Py-DiSMech's default run,
//! 30.4 ms per step; `loose`: the seed's criterion sum |f_free| < 1e-4 N, 3.9e-10 m from the
//! converged trajectory, and `tight`: max |f_free| < 1e-10 N, both compared with Py-DiSMech's
//! tight run (tol 1e-10, ftol 1e-14, dtol 1e-10), 67.8 ms per step, which is 1.6e-9 m off), it
//! reports the wall time per step (median, min-max), the ratio to Py-DiSMech's figure, Newton
//! iterations and the tip z (mean of the 5 nodes with the largest x) at t = 0.07 s and 0.8 s.
//! Py-DiSMech's figures were measured side by side on this machine class (Intel Xeon, Sapphire
//! Rapids, 2 cores, idle, one thread each); `PY_DISMECH_DEFAULT_MS=26.09 PY_DISMECH_TIGHT_MS=45.79`
//! replaces them by a measurement on the machine at hand (those two: Py-DiSMech on the AMD EPYC VM,
//! README "Peer benchmark"). Each configuration is run `LAMINA_REPEATS` times
//! (default 5); `LAMINA_BACKENDS=analytic,ad` and `LAMINA_RULES=dismech,loose,tight` choose the
//! configurations, `LAMINA_PARALLEL=1` assembles and factorizes on all cores (`=assembly`, `=factorization`: one of them), `LAMINA_REUSE=0.1` sets
//! `newton.reuse_factorization` (modified Newton), `LAMINA_FACTOR=band|supernodal` forces the Cholesky variant (default auto),
//! `LAMINA_WATCHDOG=2` sets `newton.watchdog`, `LAMINA_LINE_SEARCH=0` turns the line search off,
//! `LAMINA_LOOSE=sum` checks the loose tolerance at the returned state (criterion `sum`) instead of the seed's rule, `LAMINA_WARM_START=0`
//! disables starting a step from the previous step's Hessian/factorization, `LAMINA_VERBOSE=1` prints each run's time split (and `=2` the
//! residual histories of slow steps), `LAMINA_BUSY=1` runs a competing busy process (a child
//! spinning on one core) for the whole benchmark, to measure the parallel mode beside other
//! work. Wall time and this thread's CPU time are both reported: on a shared machine the CPU
//! time is the steadier of the two.
//!
//! Run: `cargo run --release --example peer_benchmark`

use lamina::energy::Backend;
use lamina::energy::TermSpec;
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::{Criterion, NewtonSettings};
use lamina::time::{Predictor, StepSettings, Stepper};
use std::path::Path;
use std::time::Instant;

/// Py-DiSMech on this machine class, ms per step: its default rule, and tight tolerances.
const PY_DISMECH_DEFAULT_MS: f64 = 30.4;
const PY_DISMECH_TIGHT_MS: f64 = 67.8;

/// The Py-DiSMech reference (ms per step) from the environment variable `var` (a same-machine
/// measurement), else `default` (the Intel Xeon figure).
fn peer_ms(var: &str, default: f64) -> f64 {
    std::env::var(var).ok().and_then(|v| v.parse().ok()).filter(|v: &f64| *v > 0.0).unwrap_or(default)
}

/// CPU time of this thread (ns) from `/proc/thread-self/schedstat` (Linux), if available: on
/// a shared machine it excludes the time spent waiting for a core.
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat").ok()?.split_whitespace().next()?.parse().ok()
}

fn env_list(name: &str) -> Option<Vec<String>> {
    std::env::var(name).ok().map(|s| s.split(',').map(|v| v.trim().to_string()).collect())
}

/// Kills the busy child process when dropped.
struct Busy(std::process::Child);
impl Drop for Busy {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    if std::env::var("LAMINA_BUSY_CHILD").is_ok() {
        // The competing process: spin until killed.
        let mut x = 0u64;
        loop {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    }
    let _busy = match std::env::var("LAMINA_BUSY").as_deref() {
        Ok("1") => {
            let child = std::process::Command::new(std::env::current_exe()?).env("LAMINA_BUSY_CHILD", "1").spawn()?;
            println!("a competing busy process (pid {}) spins on one core", child.id());
            Some(Busy(child))
        }
        _ => None,
    };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes/equilateral_mesh_40.txt");
    if !path.exists() {
        println!("skipped: {} not found (the DisMech meshes live in ../shared/meshes)", path.display());
        return Ok(());
    }
    let mesh = lamina::io::read_mesh(&path)?;
    let mut tip: Vec<usize> = (0..mesh.n_nodes()).collect();
    tip.sort_by(|&a, &b| mesh.positions[b].x.total_cmp(&mesh.positions[a].x));
    tip.truncate(5);
    tip.sort_unstable();
    let clamped: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x <= 0.01).collect();
    println!("mesh {}: {} nodes, {} DOF; tip nodes {:?}", path.display(), mesh.n_nodes(), mesh.n_dofs(), tip);
    let repeats: usize = std::env::var("LAMINA_REPEATS").ok().and_then(|v| v.parse().ok()).unwrap_or(5).max(1);
    let backends = env_list("LAMINA_BACKENDS").unwrap_or_else(|| vec!["analytic".into(), "ad".into()]);
    let rules = env_list("LAMINA_RULES").unwrap_or_else(|| vec!["dismech".into(), "loose".into(), "tight".into()]);
    println!(
        "| backend | rule | wall ms/step (median of {repeats}; min-max) | CPU ms/step | vs Py-DiSMech | Newton its (80 steps) | tip z at 0.07 s (m) | tip z at 0.8 s (m) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for backend in &backends {
        let backend: Backend = match backend.as_str() {
            "ad" => Backend::Ad,
            "analytic" => Backend::Analytic,
            other => return Err(format!("LAMINA_BACKENDS: unknown backend {other}").into()),
        };
        for rule in &rules {
            let mut times = Vec::new();
            let mut cpu_times = Vec::new();
            let mut result = None;
            for _ in 0..repeats {
                let mut model = Model::builder(mesh.clone(), Material::new(2e8, 1e-3))
                    .term(TermSpec::new("stretch"))
                    .term(TermSpec::new("bend"))
                    .mass(MassSpec::Density(1200.0))
                    .gravity([0.0, 0.0, -9.81])
                    .fix_nodes(clamped.iter().copied())
                    .build()?;
                model.set_backend("stretch", backend)?;
                model.set_backend("bend", backend)?;
                let newton = match rule.as_str() {
                    "dismech" => NewtonSettings::dismech(),
                    "loose" => {
                        let criterion = if std::env::var("LAMINA_LOOSE").as_deref() == Ok("sum") {
                            Criterion::Sum
                        } else {
                            Criterion::SumThenUpdate
                        };
                        NewtonSettings { criterion, tol: 1e-4, ..Default::default() }
                    }
                    "tight" => NewtonSettings {
                        criterion: Criterion::Relative,
                        tol: 1e-10,
                        rtol: 0.0,
                        step_tol: 0.0,
                        ..Default::default()
                    },
                    other => return Err(format!("LAMINA_RULES: unknown rule {other} (dismech, loose, tight)").into()),
                };
                let predictor = match std::env::var("LAMINA_PREDICTOR").as_deref() {
                    Ok("velocity") => Predictor::Velocity,
                    _ => Predictor::Previous,
                };
                let parallel = std::env::var("LAMINA_PARALLEL").unwrap_or_default();
                let parallel = lamina::parallel::Parallelism {
                    assembly: parallel == "1" || parallel == "assembly",
                    factorization: parallel == "1" || parallel == "factorization",
                };
                let mut newton = newton;
                if std::env::var("LAMINA_LINE_SEARCH").as_deref() == Ok("0") {
                    newton.line_search = false;
                }
                if let Some(k) = std::env::var("LAMINA_WATCHDOG").ok().and_then(|v| v.parse().ok()) {
                    newton.watchdog = k;
                }
                newton.linear_solver = match std::env::var("LAMINA_FACTOR").as_deref() {
                    Ok("band") => lamina::solve::FactorKind::Band,
                    Ok("supernodal") => lamina::solve::FactorKind::Supernodal,
                    _ => lamina::solve::FactorKind::Auto,
                };
                if let Some(r) = std::env::var("LAMINA_REUSE").ok().and_then(|v| v.parse().ok()) {
                    newton.reuse_factorization = r;
                }
                let warm_start = std::env::var("LAMINA_WARM_START").as_deref() != Ok("0");
                let settings = StepSettings {
                    warm_start,
                    dt: 0.01,
                    end_time: 0.8,
                    newton,
                    predictor,
                    parallel,
                    ..Default::default()
                };
                let mut stepper = Stepper::new(&model, settings)?;
                let mut state = model.initial_state();
                let mut tip_z = [0.0; 2];
                let t0 = Instant::now();
                let c0 = thread_cpu_ns();
                let mut per_step = Vec::new();
                let report = stepper.run(&model, &mut state, 80, |s, st| {
                    per_step.push(st.newton.iterations);
                    if std::env::var("LAMINA_VERBOSE").as_deref() == Ok("2") {
                        eprintln!(
                            "step {}: residuals {:?}, cuts {}",
                            s.step, st.newton.residuals, st.newton.line_search_cuts
                        );
                    }
                    let z = tip.iter().map(|&i| s.position(i).z).sum::<f64>() / tip.len() as f64;
                    if s.step == 7 {
                        tip_z[0] = z;
                    }
                    if s.step == 80 {
                        tip_z[1] = z;
                    }
                })?;
                times.push(t0.elapsed().as_secs_f64() * 1e3 / 80.0);
                if let (Some(a), Some(b)) = (c0, thread_cpu_ns()) {
                    cpu_times.push((b - a) as f64 * 1e-6 / 80.0);
                }
                result = Some((report.iterations, tip_z));
                if std::env::var("LAMINA_VERBOSE").is_ok() {
                    eprintln!("{report:?}");
                    eprintln!("Newton iterations per step: {per_step:?}");
                }
            }
            times.sort_by(f64::total_cmp);
            cpu_times.sort_by(f64::total_cmp);
            let ms = times[repeats / 2];
            let (lo, hi) = (times[0], times[repeats - 1]);
            let cpu = cpu_times.get(cpu_times.len() / 2).map_or("n/a".to_string(), |c| format!("{c:.2}"));
            let (its, z) = result.expect("ran");
            let (peer, kind) = match rule.as_str() {
                "dismech" => (peer_ms("PY_DISMECH_DEFAULT_MS", PY_DISMECH_DEFAULT_MS), "rule-matched"),
                _ => (peer_ms("PY_DISMECH_TIGHT_MS", PY_DISMECH_TIGHT_MS), "accuracy-matched"),
            };
            let label = format!("{kind}, vs {peer} ms");
            println!(
                "| {backend} | {rule} | {ms:.2} ({lo:.2}-{hi:.2}) | {cpu} | {:.1}x ({label}) | {its} | {:.6e} | {:.6e} |",
                peer / ms,
                z[0],
                z[1]
            );
        }
    }
    Ok(())
}
