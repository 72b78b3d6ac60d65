//! Hand-derived value, gradient and Hessian of the hinge bending energy
//! `E = 1/2 k_b delta^2`, `delta = wrap(theta - theta_bar)` (the `analytic` backend of
//! [`super::Hinge`]).
//!
//! # Derivation
//!
//! The energy depends on the relative coordinates `e0 = x1 - x0`, `e1 = x2 - x0`,
//! `e2 = x3 - x0` only. With
//!
//! ```text
//! l = |e0|,  u = e0 / l,  n0 = e0 x e1,  n1 = e2 x e0,
//! m0 = n0 / |n0|^2,  m1 = n1 / |n1|^2,          (|m_i| = 1 / (l h_i), h_i the height of x2 / x3)
//! s1 = e1 . u,  s2 = e2 . u                      (positions of x2, x3 along the edge, m)
//! ```
//!
//! the gradient of the dihedral angle (the Discrete Shells / Tamstorf & Grinspun 2013 form,
//! written in relative coordinates) is
//!
//! ```text
//! dtheta/de1 = -l m0,    dtheta/de2 = -l m1,    dtheta/de0 = s1 m0 + s2 m1.
//! ```
//!
//! (Raising a wing tip along its own normal decreases theta; moving an edge end moves the
//! wing by the fraction of the edge it carries.) Differentiating once more, with
//! `dm_i/dn_i = M_i = (I - 2 n_i n_i^T / |n_i|^2) / |n_i|^2 = I / |n_i|^2 - 2 m_i m_i^T`,
//! `dn0/de0 = -[e1]x`, `dn0/de1 = [e0]x`, `dn1/de0 = [e2]x`, `dn1/de2 = -[e0]x`
//! (`[a]x b = a x b`), `dl/de0 = u^T` and `ds_i/de0 = (P e_i)^T / l`, `P = I - u u^T`:
//!
//! ```text
//! T11 = d2theta/de1 de1 = -l M0 [e0]x
//! T22 = d2theta/de2 de2 =  l M1 [e0]x
//! T12 = 0
//! T10 = d2theta/de1 de0 = -m0 u^T + l M0 [e1]x
//! T20 = d2theta/de2 de0 = -m1 u^T - l M1 [e2]x
//! T00 = d2theta/de0 de0 = m0 (P e1)^T / l + m1 (P e2)^T / l - s1 M0 [e1]x + s2 M1 [e2]x
//! ```
//!
//! `T00` is symmetric only as a whole (the two wings' parts are not gradients on their
//! own); every diagonal block is symmetrized after evaluation, which removes round-off only.
//! Then, in relative coordinates,
//!
//! ```text
//! grad E = k_b delta grad theta,    Hess E = k_b (grad theta grad theta^T + delta Hess theta),
//! ```
//!
//! mapped back to the 12 node coordinates by translation invariance: the blocks of nodes
//! x1, x2, x3 are those of e0, e1, e2; node x0 gets `g_0 = -(g_1 + g_2 + g_3)`,
//! `H_0b = -sum_a H_ab`, `H_00 = sum_ab H_ab`.
//!
//! # Degenerate stencils
//!
//! If either triangle has zero area in the current configuration (`|n0| = 0` or
//! `|n1| = 0`, which includes a zero-length shared edge), theta is undefined: value,
//! gradient and Hessian are all NaN, as for the AD backend, so that the assembler reports
//! the stencil ([`crate::assembly::NonFiniteError`]).
//!
//! Cost: a few hundred flops on static 3 x 3 blocks, no allocation.

use super::geometry::{HingeFrame, HingeRest, wrap_angle};
use crate::diff::Derivs;
use nalgebra::{Matrix3, SVector, Vector3};

/// The cross-product matrix `[a]x` with `[a]x b = a x b`.
#[inline(always)]
fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// `(a + a^T) / 2`.
#[inline(always)]
fn sym(a: &Matrix3<f64>) -> Matrix3<f64> {
    (a + a.transpose()) * 0.5
}

/// Value (J), gradient (N) and Hessian (N/m) of `1/2 k_b delta^2` at `x` (m, local order
/// x0, x1, x2, x3), by the formulas of the module docs.
#[inline]
pub fn derivs(x: &SVector<f64, 12>, rest: &HingeRest) -> Derivs<12> {
    let HingeFrame { e0, e1, e2, n0, n1 } = HingeFrame::new(x);
    let nn0 = n0.norm_squared();
    let nn1 = n1.norm_squared();
    if !(nn0 > 0.0 && nn1 > 0.0) {
        return Derivs { value: f64::NAN, grad: SVector::repeat(f64::NAN), hess: nalgebra::SMatrix::repeat(f64::NAN) };
    }
    let l = e0.norm();
    let theta = n0.cross(&n1).dot(&e0).atan2(n0.dot(&n1) * l);
    let delta = wrap_angle(theta - rest.angle);
    let k = rest.stiffness;

    let u = e0 / l;
    let m0 = n0 / nn0;
    let m1 = n1 / nn1;
    let s1 = e1.dot(&u);
    let s2 = e2.dot(&u);
    // Gradient of theta with respect to e0, e1, e2.
    let g = [m0 * s1 + m1 * s2, m0 * -l, m1 * -l];

    let id = Matrix3::identity();
    let mm0 = id / nn0 - m0 * m0.transpose() * 2.0;
    let mm1 = id / nn1 - m1 * m1.transpose() * 2.0;
    let k_e0 = skew(&e0);
    let k_e1 = skew(&e1);
    let k_e2 = skew(&e2);
    let t11 = sym(&(mm0 * k_e0 * -l));
    let t22 = sym(&(mm1 * k_e0 * l));
    let t10 = mm0 * k_e1 * l - m0 * u.transpose();
    let t20 = mm1 * k_e2 * -l - m1 * u.transpose();
    let p1 = e1 - u * s1;
    let p2 = e2 - u * s2;
    let t00 = sym(&((m0 * p1.transpose() + m1 * p2.transpose()) / l - mm0 * k_e1 * s1 + mm1 * k_e2 * s2));

    // Hessian of E in relative coordinates, blocks b[a][c] (a, c over e0, e1, e2).
    let kd = k * delta;
    let outer = |a: usize, c: usize| g[a] * g[c].transpose() * k;
    let b00 = outer(0, 0) + t00 * kd;
    let b11 = outer(1, 1) + t11 * kd;
    let b22 = outer(2, 2) + t22 * kd;
    let b10 = outer(1, 0) + t10 * kd;
    let b20 = outer(2, 0) + t20 * kd;
    let b21 = outer(2, 1);
    let b = [[b00, b10.transpose(), b20.transpose()], [b10, b11, b21.transpose()], [b20, b21, b22]];

    let mut out = Derivs::<12>::zeros();
    out.value = 0.5 * k * delta * delta;
    let mut g_sum = Vector3::zeros();
    let mut h00 = Matrix3::zeros();
    for a in 0..3 {
        let ga = g[a] * kd;
        g_sum += ga;
        out.grad.fixed_rows_mut::<3>(3 * (a + 1)).copy_from(&ga);
        // Column sum over the relative blocks: sum_c b[c][a].
        let col = b[0][a] + b[1][a] + b[2][a];
        h00 += col;
        out.hess.fixed_view_mut::<3, 3>(0, 3 * (a + 1)).copy_from(&-col);
        out.hess.fixed_view_mut::<3, 3>(3 * (a + 1), 0).copy_from(&-col.transpose());
        for c in 0..3 {
            out.hess.fixed_view_mut::<3, 3>(3 * (a + 1), 3 * (c + 1)).copy_from(&b[a][c]);
        }
    }
    out.grad.fixed_rows_mut::<3>(0).copy_from(&-g_sum);
    out.hess.fixed_view_mut::<3, 3>(0, 0).copy_from(&h00);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diff::forward as ad;
    use crate::energy::hinge::Hinge;

    fn rel(a: &[f64], b: &[f64]) -> f64 {
        let scale = a.iter().chain(b).fold(0.0f64, |m, v| m.max(v.abs()));
        a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
    }

    #[test]
    fn matches_ad_on_a_skewed_folded_hinge() {
        let x = SVector::<f64, 12>::from([0.1, -0.2, 0.05, 1.1, 0.1, -0.1, 0.4, 0.9, 0.3, 0.7, -0.8, 0.6]);
        let rest = HingeRest { angle: 0.3, stiffness: 2.5 };
        let a = derivs(&x, &rest);
        let d = ad::derivs::<Hinge, 12>(&Hinge, &x, &rest);
        assert!((a.value - d.value).abs() <= 1e-14 * d.value.abs());
        assert!(rel(a.grad.as_slice(), d.grad.as_slice()) < 1e-12);
        assert!(rel(a.hess.as_slice(), d.hess.as_slice()) < 1e-12);
    }
}
