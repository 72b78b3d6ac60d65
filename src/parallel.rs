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
    let mut rb = None;
    let ra = pool.in_place_scope(|scope| {
        let (done, slot) = (&done, &mut rb);
        scope.spawn(move |_| {
            let _set = SetOnDrop(done);
            *slot = Some(b());
        });
        // End the keep-awake jobs now that ours is queued: a helper goes straight to it.
        wake();
        let ra = a();
        while !done.load(Ordering::Acquire) {
            std::hint::spin_loop();
        }
        wake();
        ra
    });
    keep_awake(1);
    (ra, rb.expect("the joined job ran"))
}

#[cfg(test)]
mod tests {
    use super::*;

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
