//! The parallel assembly engine.
//!
//! With [`Assembler::set_parallel`], each term's stencil list is cut into `T` contiguous ranges
//! of equal length (to within one stencil), `T` = [`Assembler::threads`] (default: one per
//! core). Range `j` of every term, taken together and in term order, is one unit of work run
//! by one thread. The calling thread and `cores - 1` helper threads (a dedicated rayon pool
//! shared by all assemblers) do the work in one fork and one join per assembly, in two stages
//! separated by a spinning barrier:
//!
//! 1. *Ranges*: the calling thread runs range 0, the helpers the others; whoever is done first
//!    runs any range nobody has started (so that a busy machine costs at most about the serial
//!    time). Each stencil's contributions are added in place or deferred (below).
//! 2. *Deferred adds*: once every range is done, the deferred contributions are added, cut into
//!    `T` tasks by intervals of Hessian slots (gradient DOFs) with equal entry counts, claimed
//!    the same way.
//!
//! The result (energy, gradient, Hessian) is bit-identical to the serial assembly for every `T`:
//!
//! - The serial assembly adds term by term, stencil by stencil, into the same arrays. Call
//!   (term `t`, range `j`) a *piece*; ordered by `(t, j)` lexicographically, the pieces list
//!   the stencils in exactly that serial order, so each Hessian slot and gradient DOF receives
//!   its contributions in a fixed serial sequence of pieces.
//! - A piece adds a contribution to a slot *in place* iff every earlier contribution to that
//!   slot comes from the same range. The in-place contributions to a slot are then a prefix of
//!   its serial sequence, made by one range, whose pieces and stencils run in serial order;
//!   no other range writes the slot during the range stage (the in-place write sets of the
//!   ranges are disjoint: this is what makes the shared-array writes sound).
//! - Every other contribution goes, in order, into the piece's preallocated *deferred* buffer.
//!   The deferred stage adds, for each slot, its deferred contributions piece by piece in
//!   `(t, j)` order, entry by entry: the rest of the slot's serial sequence, in serial order.
//!   Different slots are independent, so the slot intervals can go to different threads.
//! - Energy: range 0 sums its stencils' energies left to right from 0, as the serial loop does;
//!   the other ranges store per-stencil energies, added to that partial sum in order after the
//!   join (per term; then the terms' totals in term order, as serially).
//! - Non-finite derivatives: a range stops at its first non-finite stencil; scanning the pieces
//!   in `(t, j)` order after the join finds the serial path's error (term and smallest stencil
//!   index): a piece a range skipped after its failure comes after that failure in this order.
//!
//! Which entries of each piece are in place, and the deferred tasks, are precomputed once, at
//! the first parallel assembly (again only if the thread count or the term list changes),
//! together with all buffers; a parallel assembly allocates nothing but rayon's boxes for the
//! at most `2 (T - 1)` jobs it spawns (its range jobs and the keep-awake jobs below). The in-place
//! share depends on the stencil order: for meshes numbered row by row most entries are in
//! place; for a shuffled node numbering most are deferred ([`Assembler::deferred_fraction`]
//! tells; README has measured shares).
//!
//! Waking a sleeping thread costs tens to hundreds of microseconds, comparable to the whole
//! assembly, so the threads spin instead of sleeping: the calling thread while it waits for
//! the helpers, and the helpers for [`crate::parallel::KEEP_AWAKE`] after each parallel
//! assembly, waiting for the next one (that keeps them awake through a Newton loop; they burn
//! their cores meanwhile). `T = 1` is the serial path.

use super::scatter::ScatterMap;
use super::{Assembler, NonFiniteError, non_finite};
use crate::energy::{ElasticTerm, Projection};
use std::marker::PhantomData;
use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError, RwLock, TryLockError};

impl Assembler {
    /// [`Assembler::assemble`] on [`Assembler::threads`] threads (module docs); the Hessian
    /// values and `grad` are already zeroed.
    ///
    /// `select`: only the terms flagged (by index) are assembled, added to what the arrays
    /// hold ([`Assembler::assemble_subset`]); the others' pieces are skipped with their
    /// deferred buffers zeroed, so the sums are the serial subset's, bit for bit (a skipped
    /// piece adds nothing to any slot's sequence of contributions).
    pub(super) fn assemble_parallel(
        &mut self,
        terms: &[Box<dyn ElasticTerm>],
        q: &[f64],
        grad: &mut [f64],
        projection: Projection,
        select: Option<&[bool]>,
    ) -> Result<f64, NonFiniteError> {
        let threads = self.threads();
        let Some(helpers) = crate::parallel::pool() else {
            return match select {
                None => self.assemble_serial(terms, q, grad, projection),
                Some(select) => self.assemble_subset_serial(terms, select, q, grad, projection),
            };
        };
        let nnz = self.hessian.val().len();
        let plan = match &mut self.plan {
            Some(plan) if plan.fits(terms, threads) => plan,
            plan => plan.insert(ParallelPlan::new(terms, &self.scatter, threads, nnz, self.n_dofs)),
        };
        plan.reset();
        {
            let (values, grad) = (SharedArray::new(self.hessian.val_mut()), SharedArray::new(&mut *grad));
            let plan = &*plan;
            helpers.in_place_scope(|scope| {
                for j in 1..threads {
                    scope.spawn(move |_| plan.work(j, terms, q, projection, values, grad, select));
                }
                // End the keep-awake jobs now that ours are queued: the helpers go straight
                // from spinning to our jobs.
                crate::parallel::wake();
                plan.work(0, terms, q, projection, values, grad, select);
                // Spin until the spawned jobs are done too, so that the scope's own wait (which
                // sleeps, and waking up takes tens of microseconds) finds them finished; end
                // any keep-awake job another assembler left queued ahead of our jobs.
                spin_until_zero(&plan.applies_left);
                crate::parallel::wake();
            });
            crate::parallel::keep_awake(threads - 1);
        }
        let mut e = 0.0;
        for (t, term) in terms.iter().enumerate() {
            let mut total = 0.0;
            for (j, range) in plan.ranges.iter_mut().enumerate() {
                let piece = &range.get_mut().unwrap_or_else(PoisonError::into_inner).pieces[t];
                piece.result.map_err(|k| non_finite(term.as_ref(), k))?;
                if j == 0 {
                    total = piece.energy;
                } else {
                    for &x in &piece.energies {
                        total += x;
                    }
                }
            }
            e += total;
        }
        Ok(e)
    }
}

/// The precomputed split of a parallel assembly (module docs).
pub(super) struct ParallelPlan {
    /// Stencils per term when the plan was built.
    stencils: Vec<usize>,
    /// Range `j` of every term. Whichever thread write-locks a range first runs it (the lock
    /// is never contended otherwise); the deferred stage then reads every range's buffers.
    ranges: Vec<RwLock<RangeWork>>,
    /// The deferred stage, cut into one task per thread by slot intervals.
    applies: Vec<Mutex<ApplyWork>>,
    /// Ranges not finished yet in the current assembly.
    ranges_left: AtomicUsize,
    /// Deferred-stage tasks not finished yet in the current assembly.
    applies_left: AtomicUsize,
}

/// Range `j` of every term: the pieces `(t, j)` for all terms `t`, run in term order by one
/// thread.
struct RangeWork {
    /// Whether range 0 (which sums its energies itself).
    first: bool,
    /// Whether it has run (or is running) in the current assembly.
    done: bool,
    /// The piece of each term.
    pieces: Vec<Piece>,
}

/// One contiguous stencil range of one term: its scatter entries split into in-place and
/// deferred ones, and its preallocated buffers. The four maps are indexed by the stencil's
/// position in the range; in the gradient maps `local` is the local DOF and `slot` the
/// global DOF.
struct Piece {
    stencils: Range<usize>,
    /// Hessian entries added in place (`slot`: index into the Hessian values).
    hess_direct: ScatterMap,
    /// Hessian entries stored into `hess_buffer[e]` (`e` the entry's position in this map),
    /// to be added to the Hessian value `slot[e]` in the deferred stage.
    hess_deferred: ScatterMap,
    /// Gradient entries added in place.
    grad_direct: ScatterMap,
    /// Gradient entries stored into `grad_buffer`, added in the deferred stage.
    grad_deferred: ScatterMap,
    /// Deferred Hessian contributions (N/m).
    hess_buffer: Vec<f64>,
    /// Deferred gradient contributions (N).
    grad_buffer: Vec<f64>,
    /// Range 0: unused. Other ranges: the energy (J) of each stencil.
    energies: Vec<f64>,
    /// Range 0: the energies (J) summed left to right from 0. Other ranges: unused.
    energy: f64,
    /// `Err(k)`: stencil `k` was not finite (the range stopped there). Pieces after a failed
    /// one in the same range keep a stale value, never read (module docs).
    result: Result<(), usize>,
}

/// One task of the deferred stage: the deferred entries, Hessian and gradient, whose targets
/// lie in one interval of slots (DOFs), in piece order.
struct ApplyWork {
    /// Whether it has run (or is running) in the current assembly.
    done: bool,
    /// Its Hessian entries (targets: Hessian value slots).
    hess: Deferred,
    /// Its gradient entries (targets: DOFs).
    grad: Deferred,
}

/// Deferred entries of all pieces, in `(t, j)` piece order and entry order within a piece:
/// piece `p = t * ranges + j` owns `pieces[p]..pieces[p + 1]`; entry `e` adds element
/// `source[e]` of that piece's buffer to element `target[e]` of the global array.
#[derive(Default)]
struct Deferred {
    pieces: Vec<u32>,
    source: Vec<u32>,
    target: Vec<u32>,
}

/// Owner state of a slot while a plan is built: no piece has touched it yet.
const UNTOUCHED: u32 = u32::MAX;
/// Owner state: pieces of two different ranges have touched it; all later contributions are
/// deferred.
const SHARED: u32 = u32::MAX - 1;

impl ParallelPlan {
    /// Cut each of `terms` (with their scatter maps into `nnz` Hessian values over `n_dofs`
    /// DOFs) into `threads` ranges of equal length (to within one stencil), split their
    /// entries (module docs) and cut the deferred stage into `threads` tasks.
    fn new(terms: &[Box<dyn ElasticTerm>], scatter: &[ScatterMap], threads: usize, nnz: usize, n_dofs: usize) -> Self {
        assert!(n_dofs <= u32::MAX as usize, "parallel assembly: too many DOFs");
        let mut slot_owner = vec![UNTOUCHED; nnz];
        let mut dof_owner = vec![UNTOUCHED; n_dofs];
        let mut ranges: Vec<RangeWork> = (0..threads)
            .map(|j| RangeWork { first: j == 0, done: false, pieces: Vec::with_capacity(terms.len()) })
            .collect();
        for (term, map) in terms.iter().zip(scatter) {
            let (len, n) = (term.len(), term.dofs_per_stencil());
            for (j, range) in ranges.iter_mut().enumerate() {
                let stencils = j * len / threads..(j + 1) * len / threads;
                let mut maps = [(); 4].map(|_| ScatterMap { offsets: vec![0], ..Default::default() });
                for k in stencils.clone() {
                    let [hess_direct, hess_deferred, grad_direct, grad_deferred] = &mut maps;
                    let (local, slots) = map.stencil(k);
                    for (&l, &slot) in local.iter().zip(slots) {
                        split(&mut slot_owner[slot as usize], j as u32, l, slot, hess_direct, hess_deferred);
                    }
                    let dofs = term.stencil_dofs(k);
                    for a in 0..n {
                        let dof = dofs[a];
                        split(&mut dof_owner[dof], j as u32, a as u16, dof as u32, grad_direct, grad_deferred);
                    }
                    for m in &mut maps {
                        m.offsets.push(m.slot.len() as u32);
                    }
                }
                let [hess_direct, hess_deferred, grad_direct, grad_deferred] = maps;
                range.pieces.push(Piece {
                    hess_buffer: vec![0.0; hess_deferred.slot.len()],
                    grad_buffer: vec![0.0; grad_deferred.slot.len()],
                    energies: vec![0.0; if j == 0 { 0 } else { stencils.len() }],
                    energy: 0.0,
                    result: Ok(()),
                    stencils,
                    hess_direct,
                    hess_deferred,
                    grad_direct,
                    grad_deferred,
                });
            }
        }
        // Pieces in (t, j) order, for the deferred stage.
        let order: Vec<&Piece> = (0..terms.len()).flat_map(|t| ranges.iter().map(move |r| &r.pieces[t])).collect();
        let hess = deferred_tasks(order.iter().map(|p| &p.hess_deferred.slot[..]), nnz, threads);
        let grad = deferred_tasks(order.iter().map(|p| &p.grad_deferred.slot[..]), n_dofs, threads);
        let applies =
            hess.into_iter().zip(grad).map(|(hess, grad)| Mutex::new(ApplyWork { done: false, hess, grad })).collect();
        Self {
            stencils: terms.iter().map(|t| t.len()).collect(),
            ranges: ranges.into_iter().map(RwLock::new).collect(),
            applies,
            ranges_left: AtomicUsize::new(0),
            applies_left: AtomicUsize::new(0),
        }
    }

    /// Fraction of the scatter entries (Hessian and gradient) the plan defers.
    pub(super) fn deferred_fraction(&self) -> f64 {
        let (mut deferred, mut total) = (0, 0);
        for range in &self.ranges {
            for p in &range.read().unwrap_or_else(PoisonError::into_inner).pieces {
                deferred += p.hess_deferred.slot.len() + p.grad_deferred.slot.len();
                total += p.hess_direct.slot.len() + p.hess_deferred.slot.len();
                total += p.grad_direct.slot.len() + p.grad_deferred.slot.len();
            }
        }
        deferred as f64 / total.max(1) as f64
    }

    /// Whether the plan was built for this term list (by stencil counts) and thread count.
    fn fits(&self, terms: &[Box<dyn ElasticTerm>], threads: usize) -> bool {
        self.ranges.len() == threads
            && self.stencils.len() == terms.len()
            && self.stencils.iter().zip(terms).all(|(&n, t)| n == t.len())
    }

    /// Mark every range and task as not run, before an assembly (also after a panic in an
    /// earlier one: the locks are then poisoned; a range's data is rewritten when it runs).
    fn reset(&mut self) {
        for range in &mut self.ranges {
            range.clear_poison();
            range.get_mut().unwrap_or_else(PoisonError::into_inner).done = false;
        }
        for task in &mut self.applies {
            task.clear_poison();
            task.get_mut().unwrap_or_else(PoisonError::into_inner).done = false;
        }
        *self.ranges_left.get_mut() = self.ranges.len();
        *self.applies_left.get_mut() = self.applies.len();
    }

    /// What thread `j` of an assembly does: range `j`, then any range no thread has started
    /// yet; once every range is done, deferred task `j`, then any task no thread has started.
    /// Whoever runs what, each range and each task runs exactly once, by one thread; the
    /// calling thread (`j = 0`) never waits for a job that has not started, so the assembly
    /// finishes even if the pool never gets to its jobs.
    #[allow(clippy::too_many_arguments)]
    fn work(
        &self,
        j: usize,
        terms: &[Box<dyn ElasticTerm>],
        q: &[f64],
        projection: Projection,
        values: SharedArray<'_>,
        grad: SharedArray<'_>,
        select: Option<&[bool]>,
    ) {
        let n = self.ranges.len();
        for i in (0..n).map(|i| (j + i) % n) {
            run_range(&self.ranges[i], &self.ranges_left, terms, q, projection, values, grad, select);
        }
        spin_until_zero(&self.ranges_left);
        for i in (0..n).map(|i| (j + i) % n) {
            self.run_apply(i, values, grad);
        }
    }

    /// Run deferred task `a` unless another thread has already run or is running it. Every
    /// range must be done.
    fn run_apply(&self, a: usize, values: SharedArray<'_>, grad: SharedArray<'_>) {
        let mut task = match self.applies[a].try_lock() {
            Ok(task) => task,
            Err(TryLockError::Poisoned(task)) => task.into_inner(),
            Err(TryLockError::WouldBlock) => return,
        };
        if std::mem::replace(&mut task.done, true) {
            return;
        }
        let _done = Finished(&self.applies_left);
        let n = self.ranges.len();
        for (p, (hess, grad_entries)) in task.hess.pieces.windows(2).zip(task.grad.pieces.windows(2)).enumerate() {
            let range = self.ranges[p % n].read().unwrap_or_else(PoisonError::into_inner);
            let piece = &range.pieces[p / n];
            for e in hess[0] as usize..hess[1] as usize {
                // SAFETY: task `a` adds only to the Hessian values in its own slot interval,
                // which no other task covers (`deferred_tasks`); only the thread running task
                // `a` runs this (its mutex), and every range (the only other writers) is done.
                unsafe { values.add(task.hess.target[e] as usize, piece.hess_buffer[task.hess.source[e] as usize]) };
            }
            for e in grad_entries[0] as usize..grad_entries[1] as usize {
                // SAFETY: as above, for the DOF interval of task `a`.
                unsafe { grad.add(task.grad.target[e] as usize, piece.grad_buffer[task.grad.source[e] as usize]) };
            }
        }
    }
}

/// Counts a claimed range or task as finished when dropped, also when its thread panics
/// (the other threads then get past their barrier, and the scope re-raises the panic).
struct Finished<'a>(&'a AtomicUsize);

impl Drop for Finished<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Release);
    }
}

/// Cut the deferred entries of `pieces` (each a list of targets, in piece order), into
/// `tasks` tasks by contiguous intervals of the `len` targets, balanced by entry count.
fn deferred_tasks<'a>(pieces: impl Iterator<Item = &'a [u32]> + Clone, len: usize, tasks: usize) -> Vec<Deferred> {
    let mut count = vec![0usize; len];
    let mut total = 0;
    for targets in pieces.clone() {
        for &t in targets {
            count[t as usize] += 1;
            total += 1;
        }
    }
    // task_of[target]: the task whose interval holds `target`.
    let mut task_of = vec![0u32; len];
    let mut seen = 0;
    for (target, &c) in count.iter().enumerate() {
        task_of[target] = ((seen * tasks) / total.max(1)).min(tasks.saturating_sub(1)) as u32;
        seen += c;
    }
    let mut out: Vec<Deferred> = (0..tasks).map(|_| Deferred { pieces: vec![0], ..Default::default() }).collect();
    for targets in pieces {
        for (source, &t) in targets.iter().enumerate() {
            let task = &mut out[task_of[t as usize] as usize];
            task.source.push(source as u32);
            task.target.push(t);
        }
        for task in &mut out {
            task.pieces.push(task.source.len() as u32);
        }
    }
    out
}

/// Spin (yielding the core now and then) until `counter` is zero.
fn spin_until_zero(counter: &AtomicUsize) {
    let mut spins = 0u32;
    while counter.load(Ordering::Acquire) != 0 {
        spins = spins.wrapping_add(1);
        if spins.is_multiple_of(256) {
            std::thread::yield_now();
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Route one contribution of range `range` to slot (or DOF) `slot`, whose owner state is
/// `owner`: in place if no other range has touched the slot before, deferred otherwise.
fn split(owner: &mut u32, range: u32, local: u16, slot: u32, direct: &mut ScatterMap, deferred: &mut ScatterMap) {
    let map = if *owner == UNTOUCHED || *owner == range {
        *owner = range;
        direct
    } else {
        *owner = SHARED;
        deferred
    };
    map.local.push(local);
    map.slot.push(slot);
}

/// Run `range` (its piece of every term, in term order; with `select`, of the flagged terms,
/// the others' pieces zeroed) unless another thread has already run or is running it, then
/// count it in `left` as finished. A piece stops at its first non-finite stencil, and the
/// range then stops too.
#[allow(clippy::too_many_arguments)]
fn run_range(
    range: &RwLock<RangeWork>,
    left: &AtomicUsize,
    terms: &[Box<dyn ElasticTerm>],
    q: &[f64],
    projection: Projection,
    values: SharedArray<'_>,
    grad: SharedArray<'_>,
    select: Option<&[bool]>,
) {
    let mut work = match range.try_write() {
        Ok(work) => work,
        Err(TryLockError::Poisoned(work)) => work.into_inner(),
        Err(TryLockError::WouldBlock) => return,
    };
    if std::mem::replace(&mut work.done, true) {
        return;
    }
    let done = Finished(left);
    let first = work.first;
    for (t, (term, piece)) in terms.iter().zip(&mut work.pieces).enumerate() {
        if select.is_some_and(|s| !s[t]) {
            piece.hess_buffer.fill(0.0);
            piece.grad_buffer.fill(0.0);
            piece.energies.fill(0.0);
            piece.energy = 0.0;
            piece.result = Ok(());
            continue;
        }
        let start = piece.stencils.start;
        let mut energy = 0.0;
        let Piece {
            hess_direct, hess_deferred, grad_direct, grad_deferred, hess_buffer, grad_buffer, energies, ..
        } = piece;
        let result = term.visit_derivatives(q, piece.stencils.clone(), projection, &mut |k, e, g, h| {
            let i = k - start;
            if first {
                energy += e;
            } else {
                energies[i] = e;
            }
            grad.add_in_place(grad_direct, i, g);
            defer(grad_deferred, i, g, grad_buffer);
            values.add_in_place(hess_direct, i, h);
            defer(hess_deferred, i, h, hess_buffer);
        });
        piece.energy = energy;
        piece.result = result;
        if result.is_err() {
            break;
        }
    }
    // Unlock before counting the range as finished, so that the deferred stage's readers
    // do not find it still locked.
    drop(work);
    drop(done);
}

/// Store the deferred entries of stencil `i` of `map` from `local` into `buffer`.
#[inline(always)]
fn defer(map: &ScatterMap, i: usize, local: &[f64], buffer: &mut [f64]) {
    let (entries, _) = map.stencil(i);
    let start = map.offsets[i] as usize;
    for (b, &l) in buffer[start..start + entries.len()].iter_mut().zip(entries) {
        *b = local[l as usize];
    }
}

/// A mutably borrowed array (Hessian values or gradient) into which the threads of a parallel
/// assembly add concurrently, each at its own indices, through [`SharedArray::add`].
#[derive(Clone, Copy)]
struct SharedArray<'a> {
    ptr: *mut f64,
    len: usize,
    _borrow: PhantomData<&'a mut [f64]>,
}

// SAFETY: the pointer is only written through `add`, whose contract covers concurrent use
// from several threads.
unsafe impl Send for SharedArray<'_> {}
unsafe impl Sync for SharedArray<'_> {}

impl<'a> SharedArray<'a> {
    fn new(values: &'a mut [f64]) -> Self {
        Self { ptr: values.as_mut_ptr(), len: values.len(), _borrow: PhantomData }
    }

    /// Add `v` to element `index` (checked to be in bounds).
    ///
    /// # Safety
    ///
    /// No other thread may access element `index` while this runs. In a parallel assembly
    /// the array is accessed only through this function, and the index sets of the threads
    /// are disjoint by construction of the plan: during the range stage, a slot is in the
    /// in-place map of at most one range (`split`: it enters a range's in-place map only while
    /// every earlier contribution to it comes from that range, and once a second range touches
    /// it, it is deferred for all), and each range runs on one thread (its lock); during the
    /// deferred stage, which starts when every range is done, each task covers its own slot
    /// interval (`deferred_tasks`) and runs on one thread (its lock).
    #[inline(always)]
    unsafe fn add(self, index: usize, v: f64) {
        assert!(index < self.len, "parallel assembly: index out of range");
        // SAFETY: `index` is in bounds of the array, which this `SharedArray` borrows
        // exclusively for `'a`; no other thread accesses the element (the caller's contract).
        unsafe { *self.ptr.add(index) += v };
    }

    /// Add `local[l]` to element `slot` for every entry `(l, slot)` of stencil `i` of `direct`,
    /// the in-place map of a [`Piece`] of the range the calling thread runs.
    #[inline(always)]
    fn add_in_place(self, direct: &ScatterMap, i: usize, local: &[f64]) {
        let (entries, slots) = direct.stencil(i);
        for (&l, &slot) in entries.iter().zip(slots) {
            // SAFETY: in-place slots of a range are touched by no other range, and the range
            // runs on this thread only (see `add`).
            unsafe { self.add(slot as usize, local[l as usize]) };
        }
    }
}
