//! The scalar type energies are written over.
//!
//! An energy is one generic function `fn energy<T: Real>(..) -> T`. It is evaluated with
//! `T = f64` for values, and with the dual-number types of [`crate::diff::forward`] (and
//! num-dual's hyper-dual numbers in the reference backend) for exact derivatives.
//!
//! `Real` is deliberately small: the arithmetic operators (also with a plain `f64` on the
//! right: write `x * 0.5`, not `0.5 * x`), and the elementary functions below. Branch on
//! [`Real::re`], the value part, never on a derivative. nalgebra's `Vector3<T>` works for any
//! `T: Real` (`dot`, `cross`, arithmetic); use [`norm`] for lengths.

use nalgebra::Vector3;
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// A scalar an energy can be evaluated with: `f64` or a dual number.
///
/// Not `Send` or `Sync`: the tape's scalars ([`crate::diff::tape::Rev`]) belong to one
/// evaluation on one thread, and an energy cannot move its scalars to another thread or into
/// a `static`. `'static` because nalgebra's vector arithmetic requires `nalgebra::Scalar`.
pub trait Real:
    Copy
    + Debug
    + PartialEq
    + 'static
    + num_traits::Zero
    + num_traits::One
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// A constant (all derivatives zero).
    fn from_f64(v: f64) -> Self;
    /// The value part (for dual numbers: the real part; for `f64`: itself).
    fn re(self) -> f64;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Sine (argument in rad).
    fn sin(self) -> Self;
    /// Cosine (argument in rad).
    fn cos(self) -> Self;
    /// Natural exponential.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Arc tangent, result in (-pi/2, pi/2) rad.
    fn atan(self) -> Self;
    /// Integer power.
    fn powi(self, n: i32) -> Self;

    /// Reciprocal `1 / self`.
    #[inline(always)]
    fn recip(self) -> Self {
        Self::one() / self
    }
    /// Absolute value (derivative sign taken from the value part; +1 at 0).
    #[inline(always)]
    fn abs(self) -> Self {
        if self.re() < 0.0 { -self } else { self }
    }
    /// `self * self`.
    #[inline(always)]
    fn squared(self) -> Self {
        self * self
    }
    /// Four-quadrant arc tangent of `self / x`, result in (-pi, pi] rad.
    ///
    /// Robust for dual numbers: it differentiates `atan(y/x)` where `|x| >= |y|` and
    /// `atan(x/y)` elsewhere, so its derivatives are finite whenever `(x, y) != (0, 0)`
    /// (num-dual's own `atan2` is NaN at `x = 0`). At `(0, 0)` it returns 0.
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        let y = self;
        let (yr, xr) = (y.re(), x.re());
        if yr == 0.0 && xr == 0.0 {
            return Self::zero();
        }
        if xr.abs() >= yr.abs() {
            let a = (y / x).atan();
            if xr > 0.0 {
                a
            } else if yr >= 0.0 {
                a + std::f64::consts::PI
            } else {
                a - std::f64::consts::PI
            }
        } else {
            let a = (x / y).atan();
            if yr > 0.0 { -a + std::f64::consts::FRAC_PI_2 } else { -a - std::f64::consts::FRAC_PI_2 }
        }
    }
}

impl Real for f64 {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline(always)]
    fn atan(self) -> Self {
        f64::atan(self)
    }
    #[inline(always)]
    fn powi(self, n: i32) -> Self {
        f64::powi(self, n)
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        f64::atan2(self, x)
    }
}

/// Dot product `a . b`, always inlined.
#[inline(always)]
pub fn dot<T: Real>(a: &Vector3<T>, b: &Vector3<T>) -> T {
    a.x * b.x + a.y * b.y + a.z * b.z
}

/// Squared length of the value parts of a 3-vector (for tests on the value, no derivatives).
#[inline(always)]
pub fn norm_squared_re<T: Real>(v: &Vector3<T>) -> f64 {
    v.x.re() * v.x.re() + v.y.re() * v.y.re() + v.z.re() * v.z.re()
}

/// Euclidean length of a 3-vector (m for positions).
#[inline(always)]
pub fn norm<T: Real>(v: &Vector3<T>) -> T {
    dot(v, v).sqrt()
}

/// The three coordinates of node `k` of a stencil vector `x` (DOF `3k + c` is coordinate `c`).
#[inline(always)]
pub fn node<T: Real, const N: usize>(x: &nalgebra::SVector<T, N>, k: usize) -> Vector3<T> {
    Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f64_atan2_matches_std_in_all_quadrants() {
        for &(y, x) in &[(1.0, 2.0), (2.0, -1.0), (-1.0, -2.0), (-2.0, 1.0), (0.0, -1.0)] {
            let ours = <f64 as Real>::atan2(y, x);
            assert!((ours - f64::atan2(y, x)).abs() < 1e-15);
        }
    }
}
