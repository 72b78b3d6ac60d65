//! Hessians by forward-over-reverse AD on a stack tape.
//!
//! [`Rev<M>`] carries a first-order dual value (value + tangents with respect to the `M`
//! variables) and the index of the tape record that produced it. Every operation records
//! its arguments and its local partial derivatives, themselves first-order duals. One
//! reverse sweep with dual adjoints then gives, for every variable `i`, `dE/dx_i` (the value
//! part) and the Hessian row `d2E/dx_i dx_j` (the tangent part): the Hessian costs O(M) times
//! the energy instead of forward second-order duals' O(M^2).
//!
//! The tape lives on the stack of [`derivs`] (a fixed capacity of [`CAPACITY`] records),
//! so nothing is allocated; an energy needing more records is differentiated by the
//! forward second-order duals of [`super::forward`] instead. Nothing here knows any particular
//! energy.
//!
//! # Tape values stay inside their evaluation
//!
//! A [`Rev`] names its tape by an id, never by a pointer: every tape claims a range of ids
//! on its thread that no other tape of that thread ever uses, and the tape being recorded
//! is found through a thread-local slot that [`derivs`] sets for exactly the duration of the
//! energy call. What an energy can do with its scalars is limited at compile time: [`Real`]
//! does not require `Send` or `Sync` and [`Rev`] is neither, so a tape value cannot be moved
//! to another thread,
//!
//! ```compile_fail,E0277
//! use lamina::diff::{Real, Stencil};
//! use nalgebra::SVector;
//!
//! struct Threaded;
//! impl Stencil<3> for Threaded {
//!     type Rest = ();
//!     fn name(&self) -> &'static str { "threaded" }
//!     fn energy<T: Real>(&self, x: &SVector<T, 3>, _: &()) -> T {
//!         let v = x[0];
//!         std::thread::scope(|s| s.spawn(move || v * v).join().unwrap()) // T is not Send
//!     }
//! }
//! ```
//!
//! nor kept in a `static` (shared between threads, so it holds only `Send` values),
//!
//! ```compile_fail,E0277
//! use lamina::diff::{Real, Stencil};
//! use nalgebra::SVector;
//! use std::any::Any;
//! use std::sync::Mutex;
//!
//! static KEPT: Mutex<Option<Box<dyn Any + Send>>> = Mutex::new(None);
//!
//! struct Keeper;
//! impl Stencil<3> for Keeper {
//!     type Rest = ();
//!     fn name(&self) -> &'static str { "keeper" }
//!     fn energy<T: Real>(&self, x: &SVector<T, 3>, _: &()) -> T {
//!         *KEPT.lock().unwrap() = Some(Box::new(x[0])); // T is not Send
//!         x[0] * x[0]
//!     }
//! }
//! ```
//!
//! nor sent once downcast to the concrete type,
//!
//! ```compile_fail,E0277
//! fn send<T: Send>(_: T) {}
//! send(lamina::diff::tape::Rev::<3>::constant(1.0)); // Rev is not Send
//! ```
//!
//! while the same energies without the escape compile and run:
//!
//! ```
//! use lamina::diff::{Real, Stencil, tape};
//! use nalgebra::SVector;
//!
//! struct Square;
//! impl Stencil<3> for Square {
//!     type Rest = ();
//!     fn name(&self) -> &'static str { "square" }
//!     fn energy<T: Real>(&self, x: &SVector<T, 3>, _: &()) -> T {
//!         let v = x[0];
//!         v * v // E = x0^2: dE/dx0 = 2 x0, d2E/dx0^2 = 2
//!     }
//! }
//! let d = tape::derivs::<Square, 3>(&Square, &SVector::from([3.0, 0.0, 0.0]), &());
//! assert_eq!((d.value, d.grad[0], d.hess[(0, 0)]), (9.0, 6.0, 2.0));
//! ```
//!
//! `Real` must stay `'static` (nalgebra's vector arithmetic requires `nalgebra::Scalar`, which
//! is `'static`), so an energy can still park a value in a `thread_local!` and use it in a
//! later evaluation on the same thread, or hand it to a nested evaluation (an energy that
//! calls [`derivs`] itself). That is checked at run time: every recording operation checks
//! that its operands' ids lie in the recording tape's range, and the sweep checks the
//! result's; a value of another evaluation makes [`derivs`] panic with the message
//! [`FOREIGN_VALUE`]. It is a programming error in the energy, not a property of its input,
//! hence a panic rather than an error value; it is never undefined behaviour.

use super::forward::Dual1;
use super::{Derivs, Stencil, StencilDim};
use nalgebra::Const;
use std::cell::Cell;
use std::marker::PhantomData;
use std::mem::MaybeUninit;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Marks a constant operand of a record.
const NONE: u32 = u32::MAX;

/// The id of a constant [`Rev`] (no tape).
const NO_ID: u64 = u64::MAX;

/// Records per evaluation (about 60 for a hinge, 12 for an edge).
pub const CAPACITY: usize = 256;

/// Ids each tape claims on its thread (its span): at least `M + CAPACITY` for every `M`.
const SPAN: u64 = 512;

/// The panic message of [`derivs`] when an energy combines or returns a tape value that
/// belongs to another evaluation (kept from an earlier one, or from an enclosing one).
pub const FOREIGN_VALUE: &str = "lamina::diff::tape: an energy used a tape value of another evaluation \
     (kept from an earlier evaluation, or taken from an enclosing one); tape values must not \
     leave the energy call that created them";

/// One tape record: up to two arguments (indices on the tape: variables `0..M`, then
/// records from `M` on; `NONE` for a constant) with their local partials.
#[derive(Clone, Copy)]
struct Record<const M: usize> {
    a: u32,
    b: u32,
    /// The partials are constants (zero tangents): the sweep skips half the work.
    constant_partials: bool,
    da: Dual1<M>,
    db: Dual1<M>,
    /// Adjoint of this record's node, accumulated in the reverse sweep.
    adj: Dual1<M>,
}

/// The tape of one evaluation.
struct Tape<const M: usize> {
    /// The first id of its span `base..base + SPAN`: the value with index `k` on this tape
    /// has id `base + k`. Spans of a thread's tapes are disjoint and above `0..SPAN`.
    base: u64,
    len: Cell<usize>,
    overflow: Cell<bool>,
    /// Slots `0..len` are written (by `push`), the rest uninitialized.
    records: [Cell<MaybeUninit<Record<M>>>; CAPACITY],
}

/// The tape being recorded on this thread.
#[derive(Clone, Copy)]
struct Active {
    /// Its base (0: no evaluation is recording).
    base: u64,
    /// Its address, a `*const Tape<M>` for the `M` of the [`Rev`]s with ids in its span.
    tape: *const (),
}

thread_local! {
    /// The innermost evaluation of this thread that is recording, set by [`Recording`].
    static ACTIVE: Cell<Active> = const { Cell::new(Active { base: 0, tape: std::ptr::null() }) };
    /// The base of the next tape made on this thread.
    static NEXT_BASE: Cell<u64> = const { Cell::new(SPAN) };
}

impl<const M: usize> Tape<M> {
    fn new() -> Self {
        const { assert!(M + CAPACITY <= SPAN as usize, "a tape's ids must fit its span") };
        let base = NEXT_BASE.get();
        // 2^55 tapes per thread before this panics: over a year at 1e9 per second (a hinge
        // takes about 1 us).
        NEXT_BASE.set(base.checked_add(SPAN).filter(|b| *b < NO_ID - SPAN).expect("tape ids exhausted"));
        Self {
            base,
            len: Cell::new(0),
            overflow: Cell::new(false),
            records: [const { Cell::new(MaybeUninit::uninit()) }; CAPACITY],
        }
    }

    /// Append a record; returns its index `M + position` (`NONE` if the tape is full).
    #[inline(always)]
    fn push(&self, rec: Record<M>) -> u32 {
        let n = self.len.get();
        if n >= CAPACITY {
            self.overflow.set(true);
            return NONE;
        }
        self.records[n].set(MaybeUninit::new(rec));
        self.len.set(n + 1);
        (M + n) as u32
    }

    /// The written records, for the sweep (which needs no other access to the tape).
    #[inline(always)]
    fn records_mut(&mut self) -> &mut [Cell<MaybeUninit<Record<M>>>] {
        &mut self.records[..self.len.get()]
    }
}

/// Record `k` of `records`, the written records ([`Tape::records_mut`]); `k <
/// records.len()`, else a panic.
#[inline(always)]
fn written<const M: usize>(records: &mut [Cell<MaybeUninit<Record<M>>>], k: usize) -> &mut Record<M> {
    // SAFETY: `records` is `Tape::records_mut`, the first `len` slots, each written by
    // `push` before `len` was raised past it; the index is bounds-checked.
    unsafe { records[k].get_mut().assume_init_mut() }
}

/// The index of the value with id `id` on the tape of `Rev<M>`s with base `base`: `NONE`
/// for a constant; a panic ([`FOREIGN_VALUE`]) for a value of any other tape.
#[inline(always)]
fn index_on<const M: usize>(id: u64, base: u64) -> u32 {
    let k = id.wrapping_sub(base);
    if k < (M + CAPACITY) as u64 {
        k as u32
    } else if id == NO_ID {
        NONE
    } else {
        foreign_value()
    }
}

/// Makes `tape` the one this thread records on, until dropped (also when unwinding); the
/// borrow keeps the tape alive and in place meanwhile.
struct Recording<'t, const M: usize> {
    previous: Active,
    _tape: PhantomData<&'t Tape<M>>,
}

impl<'t, const M: usize> Recording<'t, M> {
    fn start(tape: &'t Tape<M>) -> Self {
        let previous = ACTIVE.replace(Active { base: tape.base, tape: (tape as *const Tape<M>).cast() });
        Self { previous, _tape: PhantomData }
    }
}

impl<const M: usize> Drop for Recording<'_, M> {
    fn drop(&mut self) {
        ACTIVE.set(self.previous);
    }
}

#[cold]
#[inline(never)]
fn foreign_value() -> ! {
    panic!("{FOREIGN_VALUE}")
}

/// A recorded scalar: its dual value and its id (its tape's base plus its index on the
/// tape; `u64::MAX` for a constant). Only [`derivs`] creates variables. Neither `Send` nor
/// `Sync`: it belongs to one evaluation on one thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rev<const M: usize> {
    id: u64,
    /// Value and tangents with respect to the `M` variables.
    pub val: Dual1<M>,
    _not_send: PhantomData<*const ()>,
}

impl<const M: usize> Rev<M> {
    /// A constant.
    #[inline(always)]
    pub fn constant(re: f64) -> Self {
        Self::with_id(Dual1::constant(re), NO_ID)
    }

    #[inline(always)]
    fn with_id(val: Dual1<M>, id: u64) -> Self {
        Self { id, val, _not_send: PhantomData }
    }

    /// Variable `i` of the tape with base `base`, at value `re`.
    #[inline(always)]
    fn variable(re: f64, i: usize, base: u64) -> Self {
        Self::with_id(Dual1::variable(re, i), base + i as u64)
    }

    #[inline(always)]
    fn record(val: Dual1<M>, x: &Self, da: Dual1<M>, y: &Self, db: Dual1<M>) -> Self {
        Self::record_with(val, x, da, y, db, false)
    }

    /// As [`Rev::record`], stating whether both partials are constants. Panics
    /// ([`FOREIGN_VALUE`]) if an operand is on a tape other than the one being recorded.
    #[inline(always)]
    fn record_with(val: Dual1<M>, x: &Self, da: Dual1<M>, y: &Self, db: Dual1<M>, constant_partials: bool) -> Self {
        if x.id == NO_ID && y.id == NO_ID {
            return Self::with_id(val, NO_ID);
        }
        let active = ACTIVE.get();
        let (a, b) = (index_on::<M>(x.id, active.base), index_on::<M>(y.id, active.base));
        // SAFETY: `a` or `b` is an index, so that operand's id lies in `active.base..
        // active.base + M + CAPACITY`, within the span of the tape with base `active.base`.
        // Ids are made only by `variable` and here, each within the span of the tape it
        // records on; spans of a thread's tapes are disjoint (`NEXT_BASE` never wraps), and a
        // `Rev` never changes threads (it is not `Send`). So the operand was recorded on that
        // tape, which is a `Tape<M>` (a `Tape<M>` makes only `Rev<M>`s), and `ACTIVE` holds
        // its base (not 0: no tape has base 0) only while its `Recording` lives, when
        // `active.tape` is its address, the tape is alive and in place, and only shared
        // references to it exist.
        let tape = unsafe { &*active.tape.cast::<Tape<M>>() };
        match tape.push(Record { a, b, constant_partials, da, db, adj: Dual1::constant(0.0) }) {
            NONE => Self::with_id(val, NO_ID),
            k => Self::with_id(val, active.base + k as u64),
        }
    }

    #[inline(always)]
    fn unary(self, val: Dual1<M>, d: Dual1<M>) -> Self {
        let none = Self::constant(0.0);
        Self::record(val, &self, d, &none, Dual1::constant(0.0))
    }

    /// A unary operation with the constant derivative `c`.
    #[inline(always)]
    fn linear(self, val: Dual1<M>, c: f64) -> Self {
        let none = Self::constant(0.0);
        Self::record_with(val, &self, Dual1::constant(c), &none, Dual1::constant(0.0), true)
    }

    /// `f(self)` given `f(a)`, `f'(a)`, `f''(a)`.
    #[inline(always)]
    fn chain(self, f0: f64, f1: f64, f2: f64) -> Self {
        let mut val = Dual1::constant(f0);
        let mut d = Dual1::constant(f1);
        for i in 0..M {
            val.g[i] = f1 * self.val.g[i];
            d.g[i] = f2 * self.val.g[i];
        }
        self.unary(val, d)
    }
}

/// Reverse sweep from `out` over `tape` (recording finished): `(value, gradient, Hessian)`
/// with respect to the `M` variables, the Hessian symmetrized. Panics ([`FOREIGN_VALUE`]) if
/// `out` was recorded on another tape.
fn sweep<const M: usize>(tape: &mut Tape<M>, out: &Rev<M>) -> (f64, [f64; M], [[f64; M]; M]) {
    let mut g = [0.0; M];
    let mut h = [[0.0; M]; M];
    let last = index_on::<M>(out.id, tape.base);
    if last == NONE {
        return (out.val.re, g, h);
    }
    let records = tape.records_mut();
    let mut input = [Dual1::<M>::constant(0.0); M];
    let slot = |id: u32| id as usize;
    if slot(last) < M {
        input[slot(last)].re = 1.0;
    } else {
        written(records, slot(last) - M).adj.re = 1.0;
    }
    for k in (0..records.len()).rev() {
        // A copy: the loops below then know that `target` does not alias it.
        let rec = *written(records, k);
        let w = rec.adj;
        for (a, d) in [(rec.a, &rec.da), (rec.b, &rec.db)] {
            if a == NONE {
                continue;
            }
            // Arguments are variables or earlier records (indices below M + k).
            let target = if slot(a) < M { &mut input[slot(a)] } else { &mut written(records, slot(a) - M).adj };
            target.re += w.re * d.re;
            if rec.constant_partials {
                for j in 0..M {
                    target.g[j] += d.re * w.g[j];
                }
            } else {
                for j in 0..M {
                    target.g[j] += w.re * d.g[j] + d.re * w.g[j];
                }
            }
        }
    }
    for i in 0..M {
        g[i] = input[i].re;
        h[i] = input[i].g;
    }
    for i in 0..M {
        for j in i + 1..M {
            let s = 0.5 * (h[i][j] + h[j][i]);
            h[i][j] = s;
            h[j][i] = s;
        }
    }
    (out.val.re, g, h)
}

impl<const M: usize> num_traits::Zero for Rev<M> {
    fn zero() -> Self {
        Self::constant(0.0)
    }
    fn is_zero(&self) -> bool {
        self.id == NO_ID && self.val.re == 0.0 && self.val.g.iter().all(|v| *v == 0.0)
    }
}
impl<const M: usize> num_traits::One for Rev<M> {
    fn one() -> Self {
        Self::constant(1.0)
    }
}

impl<const M: usize> Add for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        // Adding a constant does not change any derivative: the result aliases the node.
        if o.id == NO_ID {
            return Self { val: self.val + o.val, ..self };
        }
        if self.id == NO_ID {
            return Self { val: self.val + o.val, ..o };
        }
        Self::record_with(self.val + o.val, &self, Dual1::constant(1.0), &o, Dual1::constant(1.0), true)
    }
}
impl<const M: usize> Sub for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        if o.id == NO_ID {
            return Self { val: self.val - o.val, ..self };
        }
        Self::record_with(self.val - o.val, &self, Dual1::constant(1.0), &o, Dual1::constant(-1.0), true)
    }
}
impl<const M: usize> Mul for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        Self::record(self.val * o.val, &self, o.val, &o, self.val)
    }
}
impl<const M: usize> Div for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = Dual1::constant(1.0) / o.val;
        let q = self.val * inv;
        Self::record(q, &self, inv, &o, -(q * inv))
    }
}
impl<const M: usize> Neg for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.linear(-self.val, -1.0)
    }
}
assign_via_binary!([const M: usize] Rev<M>: AddAssign add_assign +, SubAssign sub_assign -, MulAssign mul_assign *, DivAssign div_assign /);
impl<const M: usize> Add<f64> for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: f64) -> Self {
        Self { val: self.val + o, ..self }
    }
}
impl<const M: usize> Sub<f64> for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: f64) -> Self {
        Self { val: self.val - o, ..self }
    }
}
impl<const M: usize> Mul<f64> for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        self.linear(self.val * o, o)
    }
}
impl<const M: usize> Div<f64> for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: f64) -> Self {
        self * (1.0 / o)
    }
}

real_via_chain!([const M: usize] Rev<M>, |r| r.val.re, chain, {
    #[inline(always)]
    fn powi(self, n: i32) -> Self {
        match n {
            0 => Self::constant(1.0),
            1 => self,
            _ => {
                let x = self.val.re;
                let nf = n as f64;
                let p2 = x.powi(n - 2);
                self.chain(p2 * x * x, nf * p2 * x, nf * (nf - 1.0) * p2)
            }
        }
    }
    #[inline(always)]
    fn recip(self) -> Self {
        let inv = 1.0 / self.val.re;
        self.chain(inv, -inv * inv, 2.0 * inv * inv * inv)
    }
    #[inline(always)]
    fn squared(self) -> Self {
        let x = self.val.re;
        self.chain(x * x, 2.0 * x, 2.0)
    }
});

/// Value, gradient and Hessian of `stencil` at `x` by forward-over-reverse AD (see the
/// module docs); translation-invariant stencils use the `R = N - 3` relative coordinates.
/// Falls back to [`super::forward::derivs`] when the energy records more than [`CAPACITY`]
/// operations.
///
/// # Panics
///
/// With the message [`FOREIGN_VALUE`] if the energy combines or returns a tape value of
/// another evaluation (see the module docs); never for any input `x` or `rest`.
pub fn derivs<S: Stencil<N>, const N: usize>(stencil: &S, x: &nalgebra::SVector<f64, N>, rest: &S::Rest) -> Derivs<N>
where
    Const<N>: StencilDim<N>,
{
    <Const<N> as StencilDim<N>>::tape(stencil, x, rest)
}

/// [`derivs`] with `R = N - 3` explicit (what [`StencilDim`] instantiates).
pub(crate) fn derivs_in<S: Stencil<N>, const N: usize, const R: usize>(
    stencil: &S,
    x: &nalgebra::SVector<f64, N>,
    rest: &S::Rest,
) -> Derivs<N>
where
    Const<N>: super::forward::SizedDual2<N>,
    Const<R>: super::forward::SizedDual2<R>,
{
    const { assert!(R + 3 == N, "R must equal N - 3") };
    let result = if S::TRANSLATION_INVARIANT {
        let mut tape = Tape::<R>::new();
        let e = {
            let _recording = Recording::start(&tape);
            let xd: nalgebra::SVector<Rev<R>, N> = nalgebra::SVector::from_fn(|i, _| {
                if i < 3 { Rev::constant(0.0) } else { Rev::variable(x[i] - x[i % 3], i - 3, tape.base) }
            });
            stencil.energy(&xd, rest)
        };
        (!tape.overflow.get()).then(|| {
            let (v, g, h) = sweep(&mut tape, &e);
            super::forward::expand_relative(v, &g, &nalgebra::SMatrix::<f64, R, R>::from_fn(|i, j| h[i][j]))
        })
    } else {
        let mut tape = Tape::<N>::new();
        let e = {
            let _recording = Recording::start(&tape);
            let xd: nalgebra::SVector<Rev<N>, N> = nalgebra::SVector::from_fn(|i, _| Rev::variable(x[i], i, tape.base));
            stencil.energy(&xd, rest)
        };
        (!tape.overflow.get()).then(|| {
            let (v, g, h) = sweep(&mut tape, &e);
            Derivs {
                value: v,
                grad: nalgebra::SVector::from(g),
                hess: nalgebra::SMatrix::<f64, N, N>::from_fn(|i, j| h[i][j]),
            }
        })
    };
    result.unwrap_or_else(|| super::forward::derivs_in::<S, N, R>(stencil, x, rest))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::hinge::{Hinge, HingeRest};
    use crate::energy::stretch::{Stretch, StretchRest};
    use nalgebra::SVector;

    fn rel(a: &[f64], b: &[f64]) -> f64 {
        let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
        let den: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
        num / den
    }

    #[test]
    fn tape_hessians_match_forward_duals_for_hinge_and_edge() {
        let x = SVector::<f64, 12>::from([0.0, 0.0, 0.0, 0.01, 0.001, 0.0, 0.005, 0.01, 0.002, 0.004, -0.01, 0.003]);
        let r = HingeRest { angle: 0.1, stiffness: 1e-3 };
        let a = crate::diff::forward::derivs::<Hinge, 12>(&Hinge, &x, &r);
        let t = derivs::<Hinge, 12>(&Hinge, &x, &r);
        assert!((a.value - t.value).abs() <= 1e-15 * a.value.abs());
        assert!(rel(t.grad.as_slice(), a.grad.as_slice()) < 1e-13);
        assert!(rel(t.hess.as_slice(), a.hess.as_slice()) < 1e-13);
        let xs = SVector::<f64, 6>::from([0.0, 0.0, 0.0, 0.011, 0.001, -0.002]);
        let rs = StretchRest::for_material(0.01, &crate::energy::Material::new(1e7, 1e-3));
        let a = crate::diff::forward::derivs::<Stretch, 6>(&Stretch, &xs, &rs);
        let t = derivs::<Stretch, 6>(&Stretch, &xs, &rs);
        assert!(rel(t.hess.as_slice(), a.hess.as_slice()) < 1e-13);
    }
}
