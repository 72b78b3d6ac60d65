//! The linear solver allocates only the factorization it chose, and says so when a factor
//! does not fit (issue 26 item 4: `linear_solver = "auto"` used to allocate the band matrix
//! while analysing, before comparing it with the supernodal factor: 27.6 GB on a 1M-DOF
//! plate, "memory allocation failed", abort with exit 134). Measured with a global allocator
//! that tracks the live bytes' peak (this test binary only).

use faer::sparse::{SparseColMat, Triplet};
use lamina::solve::{FactorKind, LinearError, LinearSolver};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Peak;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Peak {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let live = LIVE.fetch_add(layout.size(), Ordering::SeqCst) + layout.size();
            PEAK.fetch_max(live, Ordering::SeqCst);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
            let live = LIVE.fetch_add(new_size, Ordering::SeqCst) + new_size;
            PEAK.fetch_max(live, Ordering::SeqCst);
        }
        p
    }
}

#[global_allocator]
static GLOBAL: Peak = Peak;

/// The lower triangle of the 5-point Laplacian on an `m x m` grid plus the identity
/// (positive definite): half-bandwidth `m` in the natural order.
fn grid(m: usize) -> SparseColMat<usize, f64> {
    let mut t = Vec::new();
    let id = |i: usize, j: usize| i * m + j;
    for i in 0..m {
        for j in 0..m {
            t.push(Triplet::new(id(i, j), id(i, j), 5.0));
            if i + 1 < m {
                t.push(Triplet::new(id(i + 1, j), id(i, j), -1.0));
            }
            if j + 1 < m {
                t.push(Triplet::new(id(i, j + 1), id(i, j), -1.0));
            }
        }
    }
    SparseColMat::try_new_from_triplets(m * m, m * m, &t).unwrap()
}

/// A 300 x 300 grid (90 000 unknowns): the band (half-bandwidth 300 under either ordering)
/// would need 90 000 x 304 x 8 B = 219 MB; `auto` takes the supernodal factor (the band's
/// 4e9 multiply-adds are far above its 3e7 bound). The whole solve's peak of live bytes
/// stays below half the band's size (measured 79 MB; before the fix it held the band: > 219 MB),
/// and the solution is right (H x = b with b = H 1: x = 1 to 1e-10).
#[test]
fn auto_never_allocates_the_band_it_turns_down() {
    let m = 300;
    let h = grid(m);
    let n = m * m;
    // b = H 1 from the lower triangle: each stored off-diagonal entry counts twice.
    let mut b = vec![0.0; n];
    let (ptr, rows, vals) = (h.symbolic().col_ptr(), h.symbolic().row_idx(), h.val());
    for c in 0..n {
        for k in ptr[c]..ptr[c + 1] {
            b[rows[k]] += vals[k];
            if rows[k] != c {
                b[c] += vals[k];
            }
        }
    }
    let band_bytes = 8 * n * (m + 1 + 3);
    let base = LIVE.load(Ordering::SeqCst);
    PEAK.store(base, Ordering::SeqCst);
    let mut solver = LinearSolver::new();
    solver.set_kind(FactorKind::Auto);
    solver.solve(&h, &mut b, 0.0, 10.0, 0).unwrap();
    let peak = PEAK.load(Ordering::SeqCst) - base;
    eprintln!("peak {:.1} MB against the band's {:.1} MB", peak as f64 / 1e6, band_bytes as f64 / 1e6);
    assert_eq!(solver.kind_in_use(), Some(FactorKind::Supernodal));
    assert!(peak < band_bytes / 2, "peak {peak} B, band {band_bytes} B");
    let err = b.iter().map(|x| (x - 1.0).abs()).fold(0.0, f64::max);
    assert!(err < 1e-10, "max |x - 1| = {err:e}");
}

/// A band that cannot be allocated is an error naming its size and what to do, not an
/// abort: a "star" (unknown 0 coupled to all 200 000 others) has half-bandwidth 199 999 in
/// its order (reverse Cuthill-McKee does no better), a band of 200 000 x 200 003 x 8 B =
/// 320 GB, beyond this machine (measured message: "needs 320.003 GB").
#[test]
fn a_band_too_large_for_memory_is_a_located_error() {
    let n = 200_000;
    let mut t = vec![Triplet::new(0, 0, n as f64)];
    for i in 1..n {
        t.push(Triplet::new(i, i, 1.0));
        t.push(Triplet::new(i, 0, -1e-3));
    }
    let h = SparseColMat::try_new_from_triplets(n, n, &t).unwrap();
    let mut solver = LinearSolver::new();
    solver.set_kind(FactorKind::Band);
    let mut b = vec![1.0; n];
    let e = solver.solve(&h, &mut b, 0.0, 10.0, 0).unwrap_err();
    let msg = e.to_string();
    eprintln!("{msg}");
    assert!(matches!(e, LinearError::OutOfMemory { what: "band", .. }), "{e:?}");
    assert!(msg.contains("GB") && msg.contains("supernodal"), "{msg}");
    // `auto` solves it (the supernodal factor of a star is its own pattern).
    solver.set_kind(FactorKind::Auto);
    let mut b = vec![1.0; n];
    solver.solve(&h, &mut b, 0.0, 10.0, 0).unwrap();
    assert_eq!(solver.kind_in_use(), Some(FactorKind::Supernodal));
}
