//! Central finite differences of a stencil's energy: a slow, inaccurate reference.
//!
//! Gradient: `(E(x + h e_i) - E(x - h e_i)) / 2h`; Hessian: central differences of that
//! gradient, symmetrized. Truncation error O(h^2), round-off O(eps E / h^2) in the Hessian.

use super::{Derivs, Stencil};
use nalgebra::SVector;

/// A step (m) for coordinates of size `x`: `1e-5` times the largest coordinate difference,
/// so that it scales with the stencil.
pub fn default_step<const N: usize>(x: &SVector<f64, N>) -> f64 {
    let mut size: f64 = 0.0;
    for k in 1..N / 3 {
        for c in 0..3 {
            size = size.max((x[3 * k + c] - x[c]).abs());
        }
    }
    if size > 0.0 { 1e-5 * size } else { 1e-8 }
}

/// Central-difference gradient of the energy with step `h` (m).
pub fn gradient<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    h: f64,
) -> SVector<f64, N> {
    let mut g = SVector::<f64, N>::zeros();
    let mut xp = *x;
    for i in 0..N {
        xp[i] = x[i] + h;
        let ep = stencil.energy(&xp, rest);
        xp[i] = x[i] - h;
        let em = stencil.energy(&xp, rest);
        xp[i] = x[i];
        g[i] = (ep - em) / (2.0 * h);
    }
    g
}

/// Value, central-difference gradient and Hessian with step `h` (m).
pub fn derivs<S: Stencil<N>, const N: usize>(stencil: &S, x: &SVector<f64, N>, rest: &S::Rest, h: f64) -> Derivs<N> {
    let mut out = Derivs::<N>::zeros();
    out.value = stencil.energy(x, rest);
    out.grad = gradient(stencil, x, rest, h);
    let mut xp = *x;
    for j in 0..N {
        xp[j] = x[j] + h;
        let gp = gradient(stencil, &xp, rest, h);
        xp[j] = x[j] - h;
        let gm = gradient(stencil, &xp, rest, h);
        xp[j] = x[j];
        for i in 0..N {
            out.hess[(i, j)] = (gp[i] - gm[i]) / (2.0 * h);
        }
    }
    out.hess = (out.hess + out.hess.transpose()) * 0.5;
    out
}
