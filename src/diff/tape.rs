//! Hessians by forward-over-reverse AD on a per-thread tape.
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

use super::forward::Dual1;
use super::{Derivs, Stencil, StencilDim};
use crate::diff::real::Real;
use nalgebra::Const;
use std::cell::{Cell, UnsafeCell};
use std::mem::MaybeUninit;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// Marks a constant (no tape record).
const NONE: u32 = u32::MAX;

/// Records per evaluation (about 60 for a hinge, 12 for an edge).
pub const CAPACITY: usize = 256;

/// One tape record: up to two arguments with their local partials.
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
    len: Cell<usize>,
    overflow: Cell<bool>,
    records: UnsafeCell<[MaybeUninit<Record<M>>; CAPACITY]>,
}

impl<const M: usize> Tape<M> {
    fn new() -> Self {
        Self {
            len: Cell::new(0),
            overflow: Cell::new(false),
            records: UnsafeCell::new([const { MaybeUninit::uninit() }; CAPACITY]),
        }
    }

    /// Append a record; its node id is `M + position`.
    #[inline(always)]
    fn push(&self, rec: Record<M>) -> u32 {
        let n = self.len.get();
        if n >= CAPACITY {
            self.overflow.set(true);
            return NONE;
        }
        // SAFETY: `n < CAPACITY`, and records are only written here, one slot per call, and
        // read in `sweep` after the evaluation; no reference into the array is alive here.
        unsafe { (*self.records.get())[n].write(rec) };
        self.len.set(n + 1);
        (M + n) as u32
    }
}

/// Pointer to the evaluation's tape (null for constants made by `from_f64`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct TapeRef<const M: usize>(*const Tape<M>);

// SAFETY: a `Rev` never leaves the thread and the evaluation of `derivs` that created its
// tape; the bounds are needed only because `Real` requires them of every scalar.
unsafe impl<const M: usize> Send for TapeRef<M> {}
unsafe impl<const M: usize> Sync for TapeRef<M> {}

/// A recorded scalar: its dual value, its tape index (`u32::MAX` for a constant) and the
/// tape it was recorded on. Only [`derivs`] creates variables.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rev<const M: usize> {
    id: u32,
    /// Value and tangents with respect to the `M` variables.
    pub val: Dual1<M>,
    tape: TapeRef<M>,
}

impl<const M: usize> Rev<M> {
    /// A constant.
    #[inline(always)]
    pub fn constant(re: f64) -> Self {
        Self { id: NONE, val: Dual1::constant(re), tape: TapeRef(std::ptr::null()) }
    }

    #[inline(always)]
    fn record(val: Dual1<M>, x: &Self, da: Dual1<M>, y: &Self, db: Dual1<M>) -> Self {
        Self::record_with(val, x, da, y, db, false)
    }

    /// As [`Rev::record`], stating whether both partials are constants.
    #[inline(always)]
    fn record_with(val: Dual1<M>, x: &Self, da: Dual1<M>, y: &Self, db: Dual1<M>, constant_partials: bool) -> Self {
        let tape = if x.tape.0.is_null() { y.tape } else { x.tape };
        if x.id == NONE && y.id == NONE || tape.0.is_null() {
            return Self { id: NONE, val, tape };
        }
        // SAFETY: a non-null tape pointer comes from `derivs`, whose tape outlives every
        // `Rev` of the evaluation.
        let id =
            unsafe { &*tape.0 }.push(Record { a: x.id, b: y.id, constant_partials, da, db, adj: Dual1::constant(0.0) });
        Self { id, val, tape }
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

/// Reverse sweep from `out` over `tape`: `(value, gradient, Hessian)` with respect to the `M`
/// variables, the Hessian symmetrized.
fn sweep<const M: usize>(tape: &Tape<M>, out: &Rev<M>) -> (f64, [f64; M], [[f64; M]; M]) {
    let mut g = [0.0; M];
    let mut h = [[0.0; M]; M];
    if out.id == NONE {
        return (out.val.re, g, h);
    }
    let n_rec = tape.len.get();
    // SAFETY: the first `n_rec` records were written by `push`; recording has finished and
    // no other reference to the array exists.
    let records = unsafe { &mut *tape.records.get() };
    let mut input = [Dual1::<M>::constant(0.0); M];
    let slot = |id: u32| id as usize;
    if slot(out.id) < M {
        input[slot(out.id)].re = 1.0;
    } else {
        // SAFETY: node ids >= M name written records.
        unsafe { records[slot(out.id) - M].assume_init_mut() }.adj.re = 1.0;
    }
    for k in (0..n_rec).rev() {
        // SAFETY: k < n_rec, written by `push`.
        let rec = unsafe { *records[k].assume_init_ref() };
        let w = rec.adj;
        for (a, d) in [(rec.a, &rec.da), (rec.b, &rec.db)] {
            if a == NONE {
                continue;
            }
            let target = if slot(a) < M {
                &mut input[slot(a)]
            } else {
                // SAFETY: arguments are earlier records (ids below k + M), all written.
                &mut unsafe { records[slot(a) - M].assume_init_mut() }.adj
            };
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
        self.id == NONE && self.val.re == 0.0 && self.val.g.iter().all(|v| *v == 0.0)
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
        if o.id == NONE {
            return Self { val: self.val + o.val, ..self };
        }
        if self.id == NONE {
            return Self { val: self.val + o.val, ..o };
        }
        Self::record_with(self.val + o.val, &self, Dual1::constant(1.0), &o, Dual1::constant(1.0), true)
    }
}
impl<const M: usize> Sub for Rev<M> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        if o.id == NONE {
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
impl<const M: usize> AddAssign for Rev<M> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}
impl<const M: usize> SubAssign for Rev<M> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}
impl<const M: usize> MulAssign for Rev<M> {
    #[inline(always)]
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}
impl<const M: usize> DivAssign for Rev<M> {
    #[inline(always)]
    fn div_assign(&mut self, o: Self) {
        *self = *self / o;
    }
}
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

impl<const M: usize> Real for Rev<M> {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        Self::constant(v)
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self.val.re
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let s = self.val.re.sqrt();
        let d1 = 0.5 / s;
        self.chain(s, d1, -0.5 * d1 / self.val.re)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        let (s, c) = self.val.re.sin_cos();
        self.chain(s, c, -s)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        let (s, c) = self.val.re.sin_cos();
        self.chain(c, -s, -c)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        let e = self.val.re.exp();
        self.chain(e, e, e)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        let inv = 1.0 / self.val.re;
        self.chain(self.val.re.ln(), inv, -inv * inv)
    }
    #[inline(always)]
    fn atan(self) -> Self {
        let x = self.val.re;
        let d1 = 1.0 / (1.0 + x * x);
        self.chain(x.atan(), d1, -2.0 * x * d1 * d1)
    }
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
}

/// Value, gradient and Hessian of `stencil` at `x` by forward-over-reverse AD (see the
/// module docs); translation-invariant stencils use the `R = N - 3` relative coordinates.
/// Falls back to [`super::forward::derivs`] when the energy records more than [`CAPACITY`]
/// operations.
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
    derivs_generic::<S, N, R>(stencil, x, rest)
}

#[inline(always)]
fn derivs_generic<S: Stencil<N>, const N: usize, const R: usize>(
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
        let tape = Tape::<R>::new();
        let t = TapeRef(&tape as *const Tape<R>);
        let xd: nalgebra::SVector<Rev<R>, N> = nalgebra::SVector::from_fn(|i, _| {
            if i < 3 {
                Rev::constant(0.0)
            } else {
                Rev { id: (i - 3) as u32, val: Dual1::variable(x[i] - x[i % 3], i - 3), tape: t }
            }
        });
        let e = stencil.energy(&xd, rest);
        (!tape.overflow.get()).then(|| {
            let (v, g, h) = sweep(&tape, &e);
            super::forward::expand_relative(v, &g, &nalgebra::SMatrix::<f64, R, R>::from_fn(|i, j| h[i][j]))
        })
    } else {
        let tape = Tape::<N>::new();
        let t = TapeRef(&tape as *const Tape<N>);
        let xd: nalgebra::SVector<Rev<N>, N> =
            nalgebra::SVector::from_fn(|i, _| Rev { id: i as u32, val: Dual1::variable(x[i], i), tape: t });
        let e = stencil.energy(&xd, rest);
        (!tape.overflow.get()).then(|| {
            let (v, g, h) = sweep(&tape, &e);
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
        let rs = StretchRest::course(0.01, 1e7, 1e-3);
        let a = crate::diff::forward::derivs::<Stretch, 6>(&Stretch, &xs, &rs);
        let t = derivs::<Stretch, 6>(&Stretch, &xs, &rs);
        assert!(rel(t.hess.as_slice(), a.hess.as_slice()) < 1e-13);
    }
}
