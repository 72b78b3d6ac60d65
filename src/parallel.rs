//! lamina's helper threads and its two-way fork-join.
//!
//! The helper threads are a dedicated rayon pool of `cores - 1` threads (so that their
//! keep-awake jobs never hold up other rayon work), shared by the parallel assembly
//! ([`crate::assembly`]) and the two-ended band factorization ([`crate::solve::band`]).
//! Waking a sleeping thread costs tens to hundreds of microseconds, comparable to a whole
//! assembly or factorization of a thousand-DOF sheet, so after each parallel
//! section the helpers spin for [`KEEP_AWAKE`], waiting for the next one, and the calling
//! thread spins (rather than sleeps) while it waits for them.
//!
//! [`join`] runs `a` on the calling thread and `b` on a helper, or both on the calling
//! thread, one after the other, when parallelism is off or there is one core. The
//! arithmetic of each closure is the same either way, so results never depend on it.

use serde::{Deserialize, Serialize};
use std::sync::atomic::AtomicBool;

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// What runs on several threads (scene table `[parallel]`, shared by the dynamic and the
/// static solvers). Results never depend on it: both parallel paths are bit-identical to
/// their serial ones. While a parallel section waits, the helper threads spin (they are
/// meant for a machine whose cores are free).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Parallelism {
    /// Assemble energy, gradient and Hessian on all cores (default false;
    /// [`crate::assembly::Assembler::set_parallel`]).
    pub assembly: bool,
    /// Factorize and solve a split band from both ends on two threads (default false;
    /// [`crate::solve::band`]).
    pub factorization: bool,
}

/// Chooses, call by call, between the parallel and the serial path of a repeated section (an
/// assembly, a factorization) by their measured wall times, so that a machine whose cores
/// are busy with other work runs the serial path, and an idle one the parallel path. Both
/// paths give bit-identical results, so switching never changes a result.
///
/// Each path is timed twice before a choice (the first sample of each is replaced by the
/// second: it includes one-time set-up and waking threads); then the path with the smaller
/// moving average (weight [`Adaptive::WEIGHT`] on the newest sample) runs, and the other is
/// re-timed once after `probe` calls (that sample replaces its stale average), `probe`
/// doubling from [`Adaptive::FIRST_PROBE`] to [`Adaptive::LAST_PROBE`] while the choice
/// stands and starting over when it flips.
#[derive(Clone, Debug)]
pub struct Adaptive {
    /// Moving average (s) and samples of the serial path.
    serial: (f64, u32),
    /// Moving average (s) and samples of the parallel path.
    parallel: (f64, u32),
    /// Calls since the last probe of the path not chosen.
    since_probe: u64,
    /// Calls between probes.
    probe: u64,
}

impl Default for Adaptive {
    fn default() -> Self {
        Self { serial: (0.0, 0), parallel: (0.0, 0), since_probe: 0, probe: Self::FIRST_PROBE }
    }
}

impl Adaptive {
    /// Weight of the newest sample in the moving averages.
    pub const WEIGHT: f64 = 0.3;
    /// Calls between the first probes of the path not chosen.
    pub const FIRST_PROBE: u64 = 16;
    /// The longest interval between probes.
    pub const LAST_PROBE: u64 = 4096;

    /// Whether the next call should take the parallel path.
    pub fn parallel_next(&self) -> bool {
        if self.parallel.1 < 2 {
            return true;
        }
        if self.serial.1 < 2 {
            return false;
        }
        let best = self.parallel.0 <= self.serial.0;
        if self.since_probe >= self.probe { !best } else { best }
    }

    /// Record that a call took path `parallel` and `elapsed`.
    pub fn record(&mut self, parallel: bool, elapsed: Duration) {
        let before = self.parallel.1 >= 2 && self.serial.1 >= 2 && self.parallel.0 <= self.serial.0;
        let probing = self.parallel.1 >= 2 && self.serial.1 >= 2 && self.since_probe >= self.probe;
        let t = elapsed.as_secs_f64();
        let slot = if parallel { &mut self.parallel } else { &mut self.serial };
        // A probe's sample replaces the stale average of the path not chosen.
        slot.0 = if slot.1 < 2 || probing { t } else { slot.0 + Self::WEIGHT * (t - slot.0) };
        slot.1 = slot.1.saturating_add(1);
        let timed = self.parallel.1 >= 3 || self.serial.1 >= 3;
        if probing {
            self.since_probe = 0;
            let after = self.parallel.0 <= self.serial.0;
            self.probe = if after == before { (self.probe * 2).min(Self::LAST_PROBE) } else { Self::FIRST_PROBE };
        } else if timed {
            self.since_probe += 1;
        }
    }

    /// The path the measurements favour (`None` before both are timed).
    pub fn prefers_parallel(&self) -> Option<bool> {
        (self.parallel.1 >= 2 && self.serial.1 >= 2).then_some(self.parallel.0 <= self.serial.0)
    }
}

/// How often [`contended`] re-reads the kernel's count of runnable tasks.
pub const CONTENTION_CHECK: Duration = Duration::from_millis(10);

/// Whether another process is ready to run on this machine right now, so that a helper
/// thread could only run by taking a core from it or by waiting for one: the kernel's count
/// of runnable tasks (`procs_running` in `/proc/stat`, Linux) less this process's runnable
/// threads is at least 1 (the parallel sections use every core), at two readings in a row.
/// Re-read at most every
/// [`CONTENTION_CHECK`] (a read costs some microseconds per thread); `false` where `/proc/stat` cannot
/// be read. On a contended machine the parallel sections run serially and the helpers do
/// not spin ([`keep_awake`]): beside a busy process, a spinning helper takes a third of each
/// core from lamina's own thread, which no measurement of the parallel section itself sees.
pub fn contended() -> bool {
    static START: OnceLock<Instant> = OnceLock::new();
    static NEXT_CHECK: AtomicU64 = AtomicU64::new(0);
    static CONTENDED: AtomicBool = AtomicBool::new(false);
    static BUSY_BEFORE: AtomicBool = AtomicBool::new(false);
    let now = START.get_or_init(Instant::now).elapsed().as_nanos() as u64;
    if now >= NEXT_CHECK.load(Ordering::Relaxed) {
        NEXT_CHECK.store(now + CONTENTION_CHECK.as_nanos() as u64, Ordering::Relaxed);
        // Ours: this process's runnable threads (the caller, helpers spinning or still in
        // rayon's own search for work). The parallel sections want every core (the caller
        // and `cores - 1` helpers), so one other runnable task is already one too many.
        let busy = match (runnable_tasks(), runnable_threads_of_this_process()) {
            (Some(running), Some(ours)) => running.saturating_sub(ours.max(1)) > 0,
            _ => false,
        };
        // Two busy readings in a row: a kernel thread waking for a moment is not a competitor.
        CONTENDED.store(busy && BUSY_BEFORE.swap(busy, Ordering::Relaxed), Ordering::Relaxed);
        if !busy {
            BUSY_BEFORE.store(false, Ordering::Relaxed);
        }
    }
    CONTENDED.load(Ordering::Relaxed)
}

/// How many of this process's threads are runnable (state `R` in
/// `/proc/self/task/*/stat`), if readable.
fn runnable_threads_of_this_process() -> Option<usize> {
    let mut n = 0;
    for task in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
        let Ok(stat) = std::fs::read_to_string(task.path().join("stat")) else { continue };
        // `pid (comm) S ...`: the state follows the last ')' (comm may contain spaces).
        if stat.rsplit_once(')').is_some_and(|(_, rest)| rest.trim_start().starts_with('R')) {
            n += 1;
        }
    }
    Some(n)
}

/// The kernel's count of runnable tasks (`procs_running` of `/proc/stat`), if readable.
fn runnable_tasks() -> Option<usize> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    stat.lines().find_map(|l| l.strip_prefix("procs_running "))?.trim().parse().ok()
}

/// How long the helpers stay awake (spinning) after a parallel assembly, waiting for the
/// next: longer than a Newton iteration of a thousand-DOF sheet, so that they stay awake
/// through a simulation and sleep soon after it.
pub(crate) const KEEP_AWAKE: Duration = Duration::from_millis(2);

/// Counts parallel sections started, so that keep-awake jobs end when the next starts.
static GENERATION: AtomicU64 = AtomicU64::new(0);

/// The pool: one thread fewer than the machine has cores (the calling thread is the other
/// one), at least one; `None` if it cannot be built.
pub(crate) fn pool() -> Option<&'static rayon::ThreadPool> {
    static POOL: OnceLock<Option<rayon::ThreadPool>> = OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(cores().saturating_sub(1).max(1))
            .thread_name(|i| format!("lamina-helper-{i}"))
            .build()
            .ok()
    })
    .as_ref()
}

/// The machine's cores (1 if unknown).
pub(crate) fn cores() -> usize {
    static CORES: OnceLock<usize> = OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// End the keep-awake jobs: a parallel section starts.
pub(crate) fn wake() {
    GENERATION.fetch_add(1, Ordering::SeqCst);
}

/// Keep up to `jobs` helpers spinning until the next parallel section or [`KEEP_AWAKE`].
pub(crate) fn keep_awake(jobs: usize) {
    let Some(pool) = pool() else { return };
    if contended() {
        return;
    }
    let generation = GENERATION.load(Ordering::SeqCst);
    for _ in 0..jobs.min(pool.current_num_threads()) {
        pool.spawn(move || {
            let start = Instant::now();
            let mut spins = 0u32;
            while GENERATION.load(Ordering::Relaxed) == generation {
                spins = spins.wrapping_add(1);
                if spins.is_multiple_of(256) {
                    if start.elapsed() > KEEP_AWAKE {
                        break;
                    }
                    std::thread::yield_now();
                } else {
                    std::hint::spin_loop();
                }
            }
        });
    }
}

/// Sets its flag when dropped (also while unwinding), so that a spinning waiter never waits
/// for a job that panicked.
struct SetOnDrop<'a>(&'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// Run `a` and `b`, in parallel if `parallel` (and there are helper threads), and return
/// both results. A panic in either is re-raised here.
pub fn join<A, B, RA, RB>(parallel: bool, a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    let pool = if parallel && cores() > 1 { pool() } else { None };
    let Some(pool) = pool else {
        let ra = a();
        return (ra, b());
    };
    let done = AtomicBool::new(false);
    // `b` runs on whichever thread takes it first: a helper, or the caller once `a` is done
    // (a helper that is not running, e.g. on a machine busy with other work, never holds
    // the caller up).
    let job = std::sync::Mutex::new(Some(b));
    let rb = std::sync::Mutex::new(None);
    let run_b = || {
        let taken = job.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take();
        if let Some(b) = taken {
            let _set = SetOnDrop(&done);
            let r = b();
            *rb.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(r);
        }
    };
    let ra = pool.in_place_scope(|scope| {
        let run_b = &run_b;
        scope.spawn(move |_| run_b());
        // End the keep-awake jobs now that ours is queued: a helper goes straight to it.
        wake();
        let ra = a();
        run_b();
        let mut spins = 0u32;
        while !done.load(Ordering::Acquire) {
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(64) {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
        wake();
        ra
    });
    keep_awake(1);
    let rb = rb.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
    (ra, rb.expect("the joined job ran"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Drive `a` for `calls` calls with the given wall times of each path; return the paths
    /// taken.
    fn drive(a: &mut Adaptive, calls: usize, serial_ms: f64, parallel_ms: f64) -> Vec<bool> {
        (0..calls)
            .map(|_| {
                let p = a.parallel_next();
                a.record(p, Duration::from_secs_f64(1e-3 * if p { parallel_ms } else { serial_ms }));
                p
            })
            .collect()
    }

    #[test]
    fn adaptive_takes_the_faster_path_and_follows_a_change() {
        let mut a = Adaptive::default();
        // Two timings of each path first (parallel, parallel, serial, serial).
        let first = drive(&mut a, 4, 1.0, 0.6);
        assert_eq!(first, vec![true, true, false, false]);
        assert_eq!(a.prefers_parallel(), Some(true));
        // Idle machine: parallel (0.6 ms) beats serial (1 ms); serial is re-timed once after
        // 16 calls, then after 32, 64, ... while the choice stands.
        let idle = drive(&mut a, 16 + 1 + 32 + 1 + 64 + 1, 1.0, 0.6);
        let serial_calls: Vec<usize> = idle.iter().enumerate().filter(|(_, p)| !**p).map(|(i, _)| i).collect();
        assert_eq!(serial_calls, vec![16, 49, 114]);
        // Busy machine: parallel now takes 10 ms. The next probe of serial is due after 128
        // calls; parallel's average then rises past serial's within a few calls of its own,
        // and from then on serial runs, with parallel probed rarely.
        let busy = drive(&mut a, 1000, 1.0, 10.0);
        let parallel_calls = busy.iter().filter(|p| **p).count();
        assert!(parallel_calls <= 10, "{parallel_calls} parallel calls of 1000 on a busy machine");
        assert_eq!(a.prefers_parallel(), Some(false));
        // Idle again: the next probe of parallel finds it faster and switches back.
        let again = drive(&mut a, 5000, 1.0, 0.6);
        assert!(again.iter().rev().take(100).filter(|p| **p).count() >= 99);
        assert_eq!(a.prefers_parallel(), Some(true));
    }

    /// This thread is runnable while it reads its own state; a busy process beside this one
    /// makes the machine contended (as soon as the next check is due). Only the positive is
    /// asserted: on a shared machine other work may make it contended anyway.
    #[test]
    fn a_busy_process_makes_the_machine_contended() {
        if runnable_tasks().is_none() {
            return; // no /proc/stat: contended() is always false (documented)
        }
        assert!(runnable_threads_of_this_process().is_some_and(|n| n >= 1));
        let mut busy = std::process::Command::new("sh").args(["-c", "while :; do :; done"]).spawn().unwrap();
        std::thread::sleep(3 * CONTENTION_CHECK);
        let seen = (0..50).any(|_| {
            std::thread::sleep(CONTENTION_CHECK);
            contended()
        });
        let _ = busy.kill();
        let _ = busy.wait();
        assert!(seen, "a spinning process beside this one was never seen");
    }

    #[test]
    fn join_returns_both_results_and_reraises_panics() {
        for parallel in [false, true] {
            let mut v = vec![0u64; 1000];
            let (left, right) = v.split_at_mut(500);
            let (a, b) = join(
                parallel,
                || left.iter_mut().enumerate().map(|(i, x)| *x = i as u64).count(),
                || right.iter_mut().map(|x| *x = 7).count() as u64 * 2,
            );
            assert_eq!((a, b), (500, 1000));
            assert_eq!((v[499], v[500]), (499, 7));
            let r = std::panic::catch_unwind(|| join(parallel, || 1, || -> i32 { panic!("b failed") }));
            assert!(r.is_err());
        }
    }
}
