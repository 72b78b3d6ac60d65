//! Reference backend on num-dual's hyper-dual numbers.
//!
//! Each Hessian entry (i, j) comes from one evaluation of the energy with
//! [`num_dual::HyperDual64`], seeded `eps1 = e_i`, `eps2 = e_j`: N(N+1)/2 evaluations per
//! stencil. It is slow, but it is an implementation of forward AD independent of
//! [`super::forward`], used to cross-check it. This is the only module that names num-dual.

use super::{Derivs, Stencil};
use crate::diff::real::Real;
use nalgebra::SVector;
use num_dual::{DualNum, HyperDual64};

impl Real for HyperDual64 {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        HyperDual64::from_re(v)
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        DualNum::sqrt(&self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        DualNum::sin(&self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        DualNum::cos(&self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        DualNum::exp(&self)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        DualNum::ln(&self)
    }
    #[inline(always)]
    fn atan(self) -> Self {
        DualNum::atan(&self)
    }
    #[inline(always)]
    fn powi(self, n: i32) -> Self {
        DualNum::powi(&self, n)
    }
}

/// Value, gradient and Hessian of `stencil` at `x` with num-dual hyper-dual numbers.
pub fn derivs<S: Stencil<N>, const N: usize>(stencil: &S, x: &SVector<f64, N>, rest: &S::Rest) -> Derivs<N> {
    let mut out = Derivs::<N>::zeros();
    for i in 0..N {
        for j in i..N {
            let xd: SVector<HyperDual64, N> = SVector::from_fn(|k, _| {
                HyperDual64::new(x[k], if k == i { 1.0 } else { 0.0 }, if k == j { 1.0 } else { 0.0 }, 0.0)
            });
            let e = stencil.energy(&xd, rest);
            out.value = e.re;
            out.grad[i] = e.eps1;
            out.grad[j] = e.eps2;
            out.hess[(i, j)] = e.eps1eps2;
            out.hess[(j, i)] = e.eps1eps2;
        }
    }
    out
}
