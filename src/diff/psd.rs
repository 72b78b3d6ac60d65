//! Projection of a stencil's local Hessian onto the positive semi-definite matrices
//! ([`crate::diff::HessianMode::Projected`]), as libshell and IPC codes do per element.
//!
//! The symmetric local Hessian `H = V Lambda V^T` is replaced by `V max(Lambda, 0) V^T`
//! (the eigenvalues below 0 clamped to 0; the nearest PSD matrix in the Frobenius norm),
//! by nalgebra's symmetric eigen decomposition on static sizes (no heap allocation). When
//! every eigenvalue is at least `-RELATIVE_TOLERANCE x max |lambda|` the Hessian is
//! semi-definite up to round-off and is returned unchanged, bit for bit.
//!
//! Translation-invariant stencils (an energy of the `N - 3` relative coordinates
//! `r_a = x_a - x_0`, [`crate::diff::Stencil::TRANSLATION_INVARIANT`]) have `H = P^T H_r P`
//! with `H_r` the lower-right `(N - 3) x (N - 3)` block (the Hessian in the `r_a`) and `P`
//! the (onto) map `x -> r`; `H` is PSD exactly when `H_r` is. Their projection clamps
//! `H_r` (a 9 x 9 eigen problem for a hinge instead of 12 x 12, 3 x 3 for an edge instead of
//! 6 x 6) and rebuilds `P^T H_r+ P`: PSD, unchanged where `H` is PSD, and still exactly
//! translation invariant. (For an edge it is the same matrix as the full projection, since
//! `H = [[1, -1], [-1, 1]] (x) H_r`; for a hinge it is the nearest PSD matrix in the
//! metric of the relative coordinates rather than the Euclidean one.)
//!
//! If the eigen iteration does not converge (not seen; bounded at `64 N` iterations) or
//! the matrix is not finite, it is left unchanged: the caller's finiteness check and
//! Newton's diagonal-shift fallback then apply.

use nalgebra::{Const, SMatrix, SymmetricEigen};

/// Eigenvalues `>= -RELATIVE_TOLERANCE x max |lambda|` count as non-negative (round-off
/// of a semi-definite matrix): a Hessian with no eigenvalue below that is not modified.
pub const RELATIVE_TOLERANCE: f64 = 1e-12;

/// Static sizes `M` (1..=24) whose symmetric eigen decomposition lamina runs: implemented
/// on `nalgebra::Const<M>`, so that generic code needs one bound (`Const<M>: Clamp<M>`)
/// instead of nalgebra's allocator bounds.
pub trait Clamp<const M: usize> {
    /// Clamp the negative eigenvalues of the symmetric `m` to 0 (module docs); returns
    /// true if `m` was changed. No heap allocation.
    fn clamp(m: &mut SMatrix<f64, M, M>) -> bool;
}

macro_rules! clamp_sizes {
    ($($m:literal),*) => {
        $(impl Clamp<$m> for Const<$m> {
            #[inline]
            fn clamp(m: &mut SMatrix<f64, $m, $m>) -> bool {
                if !m.iter().all(|v| v.is_finite()) {
                    return false;
                }
                let Some(eig) = SymmetricEigen::try_new(*m, f64::EPSILON, 64 * $m) else {
                    return false;
                };
                let scale = eig.eigenvalues.iter().fold(0.0f64, |a, l| a.max(l.abs()));
                if eig.eigenvalues.iter().all(|&l| l >= -RELATIVE_TOLERANCE * scale) {
                    return false;
                }
                let mut out = SMatrix::<f64, $m, $m>::zeros();
                for (k, &l) in eig.eigenvalues.iter().enumerate() {
                    if l > 0.0 {
                        let v = eig.eigenvectors.column(k);
                        for j in 0..$m {
                            let lj = l * v[j];
                            for i in 0..$m {
                                out[(i, j)] += v[i] * lj;
                            }
                        }
                    }
                }
                *m = out;
                true
            }
        })*
    };
}
clamp_sizes!(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24);

/// Clamp the negative eigenvalues of the symmetric `m` to 0 ([`Clamp`]); true if changed.
#[inline]
pub fn clamp<const M: usize>(m: &mut SMatrix<f64, M, M>) -> bool
where
    Const<M>: Clamp<M>,
{
    <Const<M> as Clamp<M>>::clamp(m)
}

/// Project the `N x N` stencil Hessian `h` onto the PSD matrices: with `P == N` the whole
/// matrix ([`clamp`]); with `P == N - 3` (a translation-invariant stencil) its relative
/// block, rebuilt into `P^T H_r+ P` (module docs). Returns true if `h` was changed. Any
/// other `P` leaves `h` unchanged.
#[inline]
pub fn project<const N: usize, const P: usize>(h: &mut SMatrix<f64, N, N>) -> bool
where
    Const<P>: Clamp<P>,
{
    if P == N {
        let mut m = SMatrix::<f64, P, P>::from_fn(|i, j| h[(i, j)]);
        if !clamp(&mut m) {
            return false;
        }
        *h = SMatrix::from_fn(|i, j| m[(i % P, j % P)]);
        return true;
    }
    if P + 3 != N {
        return false;
    }
    let mut r = SMatrix::<f64, P, P>::from_fn(|i, j| h[(i + 3, j + 3)]);
    if !clamp(&mut r) {
        return false;
    }
    // x = (x_0, r_1 + x_0, ...): H_ab = R_ab, H_0b = -sum_a R_ab, H_00 = sum_ab R_ab (3x3 blocks).
    let mut out = SMatrix::<f64, N, N>::zeros();
    for j in 0..P {
        let mut col0 = [0.0; 3];
        for i in 0..P {
            out[(i + 3, j + 3)] = r[(i, j)];
            col0[i % 3] -= r[(i, j)];
        }
        for c in 0..3 {
            out[(c, j + 3)] = col0[c];
            out[(j + 3, c)] = col0[c];
        }
    }
    for c in 0..3 {
        for d in 0..3 {
            let mut s = 0.0;
            for a in (c..P).step_by(3) {
                for b in (d..P).step_by(3) {
                    s += r[(a, b)];
                }
            }
            out[(c, d)] = s;
        }
    }
    *h = out;
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn min_eig12(m: &SMatrix<f64, 12, 12>) -> f64 {
        SymmetricEigen::new(*m).eigenvalues.min()
    }

    fn min_eig6(m: &SMatrix<f64, 6, 6>) -> f64 {
        SymmetricEigen::new(*m).eigenvalues.min()
    }

    /// A random symmetric matrix with entries in [-1, 1] (deterministic LCG).
    fn random_sym<const M: usize>(seed: &mut u64) -> SMatrix<f64, M, M> {
        let mut a = SMatrix::<f64, M, M>::zeros();
        for j in 0..M {
            for i in j..M {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let v = ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0;
                a[(i, j)] = v;
                a[(j, i)] = v;
            }
        }
        a
    }

    /// diag(3, -2, 1, -0.5) in a rotated basis: the projection is diag(3, 0, 1, 0) in that
    /// basis (to 1e-14), PSD, and the nearest PSD matrix: `H - H+` is the negative part.
    #[test]
    fn clamps_negative_eigenvalues_and_keeps_positive_ones() {
        let mut seed = 3;
        let q = random_sym::<4>(&mut seed).qr().q();
        let lam = SMatrix::<f64, 4, 4>::from_diagonal(&nalgebra::vector![3.0, -2.0, 1.0, -0.5]);
        let mut h = q * lam * q.transpose();
        assert!(clamp(&mut h));
        let expected = q * SMatrix::<f64, 4, 4>::from_diagonal(&nalgebra::vector![3.0, 0.0, 1.0, 0.0]) * q.transpose();
        assert!((h - expected).amax() < 1e-14, "{h} vs {expected}");
    }

    /// Random indefinite 12 x 12 and 6 x 6 matrices: PSD after projection (smallest
    /// eigenvalue at least -1e-12 |H|), in both the full and the relative (translation-invariant) form; a PSD
    /// matrix is returned bit for bit.
    #[test]
    fn projections_are_psd_and_leave_psd_matrices_alone() {
        let mut seed = 11;
        for _ in 0..50 {
            let a = random_sym::<12>(&mut seed);
            let mut h = a;
            assert!(project::<12, 12>(&mut h));
            assert!(min_eig12(&h) >= -1e-12 * h.norm(), "{}", min_eig12(&h));
            // Relative form on a translation-invariant matrix P^T A9 P.
            let a9 = random_sym::<9>(&mut seed);
            let mut p = SMatrix::<f64, 9, 12>::zeros();
            for i in 0..9 {
                p[(i, i + 3)] = 1.0;
                p[(i, i % 3)] = -1.0;
            }
            let mut h = p.transpose() * a9 * p;
            assert!(project::<12, 9>(&mut h));
            assert!(min_eig12(&h) >= -1e-12 * h.norm(), "{}", min_eig12(&h));
            let t = SMatrix::<f64, 12, 1>::from_fn(|i, _| [1.0, -2.0, 0.5][i % 3]);
            assert!((h * t).amax() < 1e-12 * h.norm(), "translation invariance kept");
            let psd = a.transpose() * a;
            let mut h = psd;
            assert!(!project::<12, 12>(&mut h));
            assert_eq!(h, psd);
            let b = random_sym::<6>(&mut seed);
            let mut h = b;
            if clamp(&mut h) {
                assert!(min_eig6(&h) >= -1e-12 * h.norm());
            }
        }
        // Non-finite input is left for the caller's check.
        let mut h = SMatrix::<f64, 3, 3>::identity() * -1.0;
        h[(1, 2)] = f64::NAN;
        assert!(!clamp(&mut h) && h[(1, 2)].is_nan());
    }
}
