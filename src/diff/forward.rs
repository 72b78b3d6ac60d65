//! Automatic differentiation of any [`Stencil`] by forward-mode dual numbers.
//!
//! [`Dual2<M>`] carries a value, a gradient and a Hessian with respect to `M` variables;
//! only the upper triangle of the Hessian is computed (it is symmetric), which halves the
//! work of every product. [`Dual1<M>`] carries value and gradient only.
//!
//! Translation-invariant stencils are differentiated with respect to the `R = N - 3`
//! relative coordinates `x_a - x_0` (a = 1..K-1) and mapped back to all N coordinates:
//! `g_0 = -sum_a g_a`, `H = P^T H_rel P`. Other stencils use all N coordinates.
//!
//! Nothing in this module knows any particular energy.

use super::{Derivs, Stencil, StencilDim};
use crate::diff::real::Real;
use nalgebra::{Const, SMatrix, SVector};
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// The operators every forward dual type derives the same way from its own `constant`,
/// `+=`, `-=`, `*`, `/` and `* f64`: `Zero`, `One`, `+`, `-`, `*=`, `/=`, `+ f64`, `- f64`,
/// `/ f64`; its [`Real`] impl comes from [`super::real_via_chain`].
macro_rules! forward_dual_ops {
    ([$($g:tt)*] $t:ty) => {
        impl<$($g)*> num_traits::Zero for $t {
            fn zero() -> Self {
                Self::constant(0.0)
            }
            fn is_zero(&self) -> bool {
                *self == Self::zero()
            }
        }
        impl<$($g)*> num_traits::One for $t {
            fn one() -> Self {
                Self::constant(1.0)
            }
        }
        impl<$($g)*> Add for $t {
            type Output = Self;
            #[inline(always)]
            fn add(mut self, o: Self) -> Self {
                self += o;
                self
            }
        }
        impl<$($g)*> Sub for $t {
            type Output = Self;
            #[inline(always)]
            fn sub(mut self, o: Self) -> Self {
                self -= o;
                self
            }
        }
        assign_via_binary!([$($g)*] $t: MulAssign mul_assign *, DivAssign div_assign /);
        impl<$($g)*> Add<f64> for $t {
            type Output = Self;
            #[inline(always)]
            fn add(mut self, o: f64) -> Self {
                self.re += o;
                self
            }
        }
        impl<$($g)*> Sub<f64> for $t {
            type Output = Self;
            #[inline(always)]
            fn sub(mut self, o: f64) -> Self {
                self.re -= o;
                self
            }
        }
        impl<$($g)*> Div<f64> for $t {
            type Output = Self;
            #[inline(always)]
            fn div(self, o: f64) -> Self {
                self * (1.0 / o)
            }
        }
    };
}

/// A second-order forward dual number over `M` variables: value, gradient, and the upper
/// triangle of the (symmetric) Hessian packed row by row into `P = M (M + 1) / 2` entries
/// (`(i, j)`, `j >= i`, at `i M - i (i - 1) / 2 + (j - i)`).
///
/// Name it through [`D2<M>`] (= `<Const<M> as SizedDual2<M>>::D2`): stable Rust cannot yet
/// compute `P` from `M` in a generic context.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual2<const M: usize, const P: usize> {
    /// Value.
    pub re: f64,
    /// Gradient.
    pub g: [f64; M],
    /// Hessian, upper triangle packed by rows.
    pub h: [f64; P],
}

/// Maps a variable count `M` to its [`Dual2`] type (implemented for `M` = 0..=24).
pub trait SizedDual2<const M: usize> {
    /// The second-order dual type over `M` variables.
    type D2: Real + Hess2<M>;
}

/// Access to the parts of a second-order dual number over `M` variables.
pub trait Hess2<const M: usize>: Copy {
    /// Variable number `i` at value `re`.
    fn variable(re: f64, i: usize) -> Self;
    /// A constant.
    fn constant(re: f64) -> Self;
    /// The value.
    fn value(&self) -> f64;
    /// The gradient.
    fn gradient(&self) -> [f64; M];
    /// The full symmetric Hessian.
    fn full_hessian(&self) -> SMatrix<f64, M, M>;
}

macro_rules! sized_dual2 {
    ($($m:literal => $p:literal),* $(,)?) => {
        $(impl SizedDual2<$m> for nalgebra::Const<$m> {
            type D2 = Dual2<$m, $p>;
        })*
    };
}
sized_dual2!(0 => 0, 1 => 1, 2 => 3, 3 => 6, 4 => 10, 5 => 15, 6 => 21, 7 => 28, 8 => 36, 9 => 45, 10 => 55,
    11 => 66, 12 => 78, 13 => 91, 14 => 105, 15 => 120, 16 => 136, 17 => 153, 18 => 171, 19 => 190,
    20 => 210, 21 => 231, 22 => 253, 23 => 276, 24 => 300);

impl<const M: usize, const P: usize> Dual2<M, P> {
    const CHECK: () = assert!(P == M * (M + 1) / 2, "P must be M (M + 1) / 2");

    /// A constant.
    #[inline(always)]
    pub fn constant(re: f64) -> Self {
        let () = Self::CHECK;
        Self { re, g: [0.0; M], h: [0.0; P] }
    }
    /// The independent variable number `i` at value `re`.
    #[inline(always)]
    pub fn variable(re: f64, i: usize) -> Self {
        let mut d = Self::constant(re);
        d.g[i] = 1.0;
        d
    }
    /// `f(self)` given `f0 = f(a)`, `f1 = f'(a)`, `f2 = f''(a)`.
    #[inline(always)]
    fn chain(&self, f0: f64, f1: f64, f2: f64) -> Self {
        let mut r = Self::constant(f0);
        let mut k = 0;
        for i in 0..M {
            r.g[i] = f1 * self.g[i];
            let gi = f2 * self.g[i];
            for j in i..M {
                r.h[k] = f1 * self.h[k] + gi * self.g[j];
                k += 1;
            }
        }
        r
    }
    #[inline(always)]
    fn chain2(&self, f0: f64, f1: f64, f2: f64) -> Self {
        self.chain(f0, f1, f2)
    }
    /// `c * self` for a constant `c`.
    #[inline(always)]
    fn scale(mut self, c: f64) -> Self {
        self.re *= c;
        for v in &mut self.g {
            *v *= c;
        }
        for v in &mut self.h {
            *v *= c;
        }
        self
    }
    /// Full symmetric Hessian.
    #[inline(always)]
    pub fn hessian(&self) -> SMatrix<f64, M, M> {
        let mut out = SMatrix::<f64, M, M>::zeros();
        let mut k = 0;
        for i in 0..M {
            for j in i..M {
                out[(i, j)] = self.h[k];
                out[(j, i)] = self.h[k];
                k += 1;
            }
        }
        out
    }
}

impl<const M: usize, const P: usize> Hess2<M> for Dual2<M, P> {
    #[inline(always)]
    fn variable(re: f64, i: usize) -> Self {
        Dual2::variable(re, i)
    }
    #[inline(always)]
    fn constant(re: f64) -> Self {
        Dual2::constant(re)
    }
    #[inline(always)]
    fn value(&self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn gradient(&self) -> [f64; M] {
        self.g
    }
    #[inline(always)]
    fn full_hessian(&self) -> SMatrix<f64, M, M> {
        self.hessian()
    }
}

impl<const M: usize, const P: usize> AddAssign for Dual2<M, P> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        self.re += o.re;
        for i in 0..M {
            self.g[i] += o.g[i];
        }
        for k in 0..P {
            self.h[k] += o.h[k];
        }
    }
}
impl<const M: usize, const P: usize> SubAssign for Dual2<M, P> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        self.re -= o.re;
        for i in 0..M {
            self.g[i] -= o.g[i];
        }
        for k in 0..P {
            self.h[k] -= o.h[k];
        }
    }
}
impl<const M: usize, const P: usize> Neg for Dual2<M, P> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.scale(-1.0)
    }
}
impl<const M: usize, const P: usize> Mul for Dual2<M, P> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut r = Self::constant(self.re * o.re);
        for i in 0..M {
            r.g[i] = self.re * o.g[i] + o.re * self.g[i];
        }
        let mut k = 0;
        for i in 0..M {
            let (ai, bi) = (self.g[i], o.g[i]);
            for j in i..M {
                r.h[k] = self.re * o.h[k] + o.re * self.h[k] + ai * o.g[j] + bi * self.g[j];
                k += 1;
            }
        }
        r
    }
}
impl<const M: usize, const P: usize> Div for Dual2<M, P> {
    type Output = Self;
    /// `c = a / b` from `a = c b`: `c' = (a' - c b') / b`, `c'' = (a'' - c b'' - c' b'^T - b' c'^T) / b`.
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.re;
        let mut r = Self::constant(self.re * inv);
        for i in 0..M {
            r.g[i] = (self.g[i] - r.re * o.g[i]) * inv;
        }
        let mut k = 0;
        for i in 0..M {
            let (ci, bi) = (r.g[i], o.g[i]);
            for j in i..M {
                r.h[k] = (self.h[k] - r.re * o.h[k] - ci * o.g[j] - bi * r.g[j]) * inv;
                k += 1;
            }
        }
        r
    }
}
impl<const M: usize, const P: usize> Mul<f64> for Dual2<M, P> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        self.scale(o)
    }
}
forward_dual_ops!([const M: usize, const P: usize] Dual2<M, P>);
real_via_chain!([const M: usize, const P: usize] Dual2<M, P>, |d| d.re, chain2, {
    #[inline(always)]
    fn powi(self, n: i32) -> Self {
        match n {
            0 => Self::constant(1.0),
            1 => self,
            2 => self.squared(),
            _ => {
                let nf = n as f64;
                let p2 = self.re.powi(n - 2);
                self.chain(p2 * self.re * self.re, nf * p2 * self.re, nf * (nf - 1.0) * p2)
            }
        }
    }
    #[inline(always)]
    fn recip(self) -> Self {
        let inv = 1.0 / self.re;
        self.chain(inv, -inv * inv, 2.0 * inv * inv * inv)
    }
    #[inline(always)]
    fn squared(self) -> Self {
        self.chain(self.re * self.re, 2.0 * self.re, 2.0)
    }
});

/// A first-order forward dual number over `M` variables: value and gradient.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual1<const M: usize> {
    /// Value.
    pub re: f64,
    /// Gradient.
    pub g: [f64; M],
}

impl<const M: usize> Dual1<M> {
    /// A constant.
    #[inline(always)]
    pub fn constant(re: f64) -> Self {
        Self { re, g: [0.0; M] }
    }
    /// The independent variable number `i` at value `re`.
    #[inline(always)]
    pub fn variable(re: f64, i: usize) -> Self {
        let mut d = Self::constant(re);
        d.g[i] = 1.0;
        d
    }
    #[inline(always)]
    fn chain(&self, f0: f64, f1: f64) -> Self {
        let mut r = Self::constant(f0);
        for i in 0..M {
            r.g[i] = f1 * self.g[i];
        }
        r
    }
    /// `f(self)` from `f0 = f(a)`, `f1 = f'(a)`; `f2` is not needed at first order.
    #[inline(always)]
    fn chain2(&self, f0: f64, f1: f64, _f2: f64) -> Self {
        self.chain(f0, f1)
    }
}

impl<const M: usize> AddAssign for Dual1<M> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        self.re += o.re;
        for i in 0..M {
            self.g[i] += o.g[i];
        }
    }
}
impl<const M: usize> SubAssign for Dual1<M> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        self.re -= o.re;
        for i in 0..M {
            self.g[i] -= o.g[i];
        }
    }
}
impl<const M: usize> Neg for Dual1<M> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.chain(-self.re, -1.0)
    }
}
impl<const M: usize> Mul for Dual1<M> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut r = Self::constant(self.re * o.re);
        for i in 0..M {
            r.g[i] = self.re * o.g[i] + o.re * self.g[i];
        }
        r
    }
}
impl<const M: usize> Div for Dual1<M> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.re;
        let mut r = Self::constant(self.re * inv);
        for i in 0..M {
            r.g[i] = (self.g[i] - r.re * o.g[i]) * inv;
        }
        r
    }
}
impl<const M: usize> Mul<f64> for Dual1<M> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        self.chain(self.re * o, o)
    }
}
forward_dual_ops!([const M: usize] Dual1<M>);
real_via_chain!([const M: usize] Dual1<M>, |d| d.re, chain2, {
    #[inline(always)]
    fn powi(self, n: i32) -> Self {
        match n {
            0 => Self::constant(1.0),
            1 => self,
            _ => self.chain(self.re.powi(n), n as f64 * self.re.powi(n - 1)),
        }
    }
});

/// Value, gradient and Hessian of `stencil` at `x` by second-order dual numbers (relative
/// coordinates for translation-invariant stencils).
#[inline]
pub fn derivs<S: Stencil<N>, const N: usize>(stencil: &S, x: &SVector<f64, N>, rest: &S::Rest) -> Derivs<N>
where
    Const<N>: StencilDim<N>,
{
    <Const<N> as StencilDim<N>>::forward(stencil, x, rest)
}

/// Value and gradient of `stencil` at `x` by first-order dual numbers.
#[inline]
pub fn gradient<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
) -> (f64, SVector<f64, N>)
where
    Const<N>: StencilDim<N>,
{
    <Const<N> as StencilDim<N>>::gradient(stencil, x, rest)
}

/// [`derivs`] with the relative-coordinate count `R = N - 3` explicit (what [`StencilDim`]
/// instantiates).
#[inline]
pub(crate) fn derivs_in<S: Stencil<N>, const N: usize, const R: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
) -> Derivs<N>
where
    Const<N>: SizedDual2<N>,
    Const<R>: SizedDual2<R>,
{
    const { assert!(R + 3 == N, "R must equal N - 3") };
    if S::TRANSLATION_INVARIANT {
        // Node 0 at the origin (a constant), the others relative to it (the variables).
        let xd: SVector<D2<R>, N> =
            SVector::from_fn(
                |i, _| {
                    if i < 3 { D2::<R>::constant(0.0) } else { D2::<R>::variable(x[i] - x[i % 3], i - 3) }
                },
            );
        let e = stencil.energy(&xd, rest);
        expand_relative(e.value(), &e.gradient(), &e.full_hessian())
    } else {
        let xd: SVector<D2<N>, N> = SVector::from_fn(|i, _| D2::<N>::variable(x[i], i));
        let e = stencil.energy(&xd, rest);
        Derivs { value: e.value(), grad: SVector::from(e.gradient()), hess: e.full_hessian() }
    }
}

/// The second-order dual type over `M` variables.
pub type D2<const M: usize> = <Const<M> as SizedDual2<M>>::D2;

/// [`gradient`] with `R = N - 3` explicit.
#[inline]
pub(crate) fn gradient_in<S: Stencil<N>, const N: usize, const R: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
) -> (f64, SVector<f64, N>) {
    const { assert!(R + 3 == N, "R must equal N - 3") };
    if S::TRANSLATION_INVARIANT {
        let xd: SVector<Dual1<R>, N> =
            SVector::from_fn(|i, _| if i < 3 { Dual1::constant(0.0) } else { Dual1::variable(x[i] - x[i % 3], i - 3) });
        let e = stencil.energy(&xd, rest);
        let mut g = SVector::<f64, N>::zeros();
        for i in 0..R {
            g[i + 3] = e.g[i];
            g[i % 3] -= e.g[i];
        }
        (e.re, g)
    } else {
        let xd: SVector<Dual1<N>, N> = SVector::from_fn(|i, _| Dual1::variable(x[i], i));
        let e = stencil.energy(&xd, rest);
        (e.re, SVector::from(e.g))
    }
}

/// The Gauss-Newton approximation `(E, k s grad(s), k grad(s) grad(s)^T)` for a stencil with a
/// strain form ([`Stencil::strain`]), from one first-order AD pass; `None` without one.
/// `R = N - 3` explicit: call [`super::gauss_newton`].
#[inline]
pub(crate) fn gauss_newton_in<S: Stencil<N>, const N: usize, const R: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
) -> Option<Derivs<N>> {
    const { assert!(R + 3 == N, "R must equal N - 3") };
    let mut gs = SVector::<f64, N>::zeros();
    let (s, k) = if S::TRANSLATION_INVARIANT {
        let xd: SVector<Dual1<R>, N> =
            SVector::from_fn(|i, _| if i < 3 { Dual1::constant(0.0) } else { Dual1::variable(x[i] - x[i % 3], i - 3) });
        let (s, k) = stencil.strain(&xd, rest)?;
        for i in 0..R {
            gs[i + 3] = s.g[i];
            gs[i % 3] -= s.g[i];
        }
        (s.re, k)
    } else {
        let xd: SVector<Dual1<N>, N> = SVector::from_fn(|i, _| Dual1::variable(x[i], i));
        let (s, k) = stencil.strain(&xd, rest)?;
        gs = SVector::from(s.g);
        (s.re, k)
    };
    Some(Derivs { value: 0.5 * k * s * s, grad: gs * (k * s), hess: gs * gs.transpose() * k })
}

/// Map derivatives with respect to the relative coordinates `y_a = x_a - x_0` back to all
/// coordinates: `g_0 = -sum_a g_a`, `H_ab` unchanged, `H_0b = -sum_a H_ab`, `H_00 = sum H_ab`.
#[inline(always)]
pub(crate) fn expand_relative<const N: usize, const R: usize>(
    value: f64,
    g: &[f64; R],
    h: &SMatrix<f64, R, R>,
) -> Derivs<N> {
    let mut out = Derivs::<N>::zeros();
    out.value = value;
    for i in 0..R {
        out.grad[i + 3] = g[i];
        out.grad[i % 3] -= g[i];
    }
    // Column sums per coordinate: s[c][j] = sum over nodes a of H[(3a + c), j].
    let mut colsum = [[0.0; R]; 3];
    for i in 0..R {
        for j in 0..R {
            colsum[i % 3][j] += h[(i, j)];
        }
    }
    for i in 0..R {
        for j in 0..R {
            out.hess[(i + 3, j + 3)] = h[(i, j)];
        }
    }
    for c in 0..3 {
        for j in 0..R {
            out.hess[(c, j + 3)] = -colsum[c][j];
            out.hess[(j + 3, c)] = -colsum[c][j];
        }
        for d in 0..3 {
            let mut s = 0.0;
            for j in (d..R).step_by(3) {
                s += colsum[c][j];
            }
            out.hess[(c, d)] = s;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dual2_product_quotient_and_sqrt_match_closed_forms() {
        // f(a, b) = sqrt(a) * b / (a + b) at (2, 3).
        let a = Dual2::<2, 3>::variable(2.0, 0);
        let b = Dual2::<2, 3>::variable(3.0, 1);
        let f = a.sqrt() * b / (a + b);
        let (av, bv) = (2.0f64, 3.0f64);
        let fv = av.sqrt() * bv / (av + bv);
        assert!((f.re - fv).abs() < 1e-15);
        // Central differences for the reference.
        let ff = |a: f64, b: f64| a.sqrt() * b / (a + b);
        let h = 1e-5;
        let fa = (ff(av + h, bv) - ff(av - h, bv)) / (2.0 * h);
        let faa = (ff(av + h, bv) - 2.0 * fv + ff(av - h, bv)) / (h * h);
        let fab = (ff(av + h, bv + h) - ff(av + h, bv - h) - ff(av - h, bv + h) + ff(av - h, bv - h)) / (4.0 * h * h);
        assert!((f.g[0] - fa).abs() < 1e-9);
        assert!((f.h[0] - faa).abs() < 1e-5);
        assert!((f.h[1] - fab).abs() < 1e-5);
    }

    #[test]
    fn robust_atan2_has_finite_derivatives_at_zero_x() {
        let y = Dual2::<2, 3>::variable(1.0, 0);
        let x = Dual2::<2, 3>::variable(0.0, 1);
        let t = y.atan2(x);
        assert!((t.re - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        // d/dy atan2 = x / r^2 = 0, d/dx = -y / r^2 = -1.
        assert!(t.g[0].abs() < 1e-15 && (t.g[1] + 1.0).abs() < 1e-15);
        // d2/dx dy = (y^2 - x^2) / r^4 = 1, d2/dx2 = 2xy / r^4 = 0.
        assert!((t.h[1] - 1.0).abs() < 1e-15 && t.h[2].abs() < 1e-15);
    }
}
