//! Two-way fork-join for lamina's parallel kernels (the two-ended band factorization and
//! its solves): `join(a, b)` runs `a` on the calling thread and `b` on a helper thread, or
//! both on the calling thread, one after the other, when parallelism is off. The arithmetic
//! of each closure is the same either way, so results never depend on it.

/// Run `a` and `b`, in parallel if `parallel`, and return both results.
pub fn join<A, B, RA, RB>(parallel: bool, a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    if parallel {
        rayon::join(a, b)
    } else {
        let ra = a();
        (ra, b())
    }
}
