//! The IPC log barrier (Li et al. 2020, "Incremental Potential Contact"):
//!
//! `b(d) = -(d - d_hat)^2 ln(d / d_hat)` for `0 < d < d_hat`, 0 for `d >= d_hat`,
//!
//! a potential of a distance `d` (m) that is C2 at `d = d_hat` (value, slope and curvature
//! all vanish there) and grows without bound as `d -> 0`, so a line search that starts from
//! a positive distance and keeps the merit finite never lets it reach 0. A contact term's
//! energy is `kappa b(d)` with a stiffness `kappa` (N/m, so `kappa b` is in J).
//!
//! Written over squared distances too ([`barrier_squared`]: `d^2` is smooth where `d` is
//! not, e.g. for point-triangle distances), as the IPC codes do:
//! `b2(s) = -(s - s_hat)^2 ln(s / s_hat)` with `s = d^2`, `s_hat = d_hat^2` (units m^4;
//! the stiffness is then in J/m^4).

use crate::diff::real::Real;

/// `-(d - d_hat)^2 ln(d / d_hat)` (m^2) for `d < d_hat`, 0 otherwise; `+inf` for `d <= 0`.
#[inline(always)]
pub fn barrier<T: Real>(d: T, d_hat: f64) -> T {
    let dr = d.re();
    if dr >= d_hat {
        T::zero()
    } else if dr <= 0.0 {
        T::from_f64(f64::INFINITY)
    } else {
        let g = d - d_hat;
        -(g * g) * (d / d_hat).ln()
    }
}

/// The barrier of a squared distance `s = d^2` with `s_hat = d_hat^2` (m^4).
#[inline(always)]
pub fn barrier_squared<T: Real>(s: T, s_hat: f64) -> T {
    barrier(s, s_hat)
}

/// `b'(d)` (m), for stiffness estimates.
pub fn barrier_slope(d: f64, d_hat: f64) -> f64 {
    if d >= d_hat || d <= 0.0 {
        return 0.0;
    }
    let g = d - d_hat;
    -2.0 * g * (d / d_hat).ln() - g * g / d
}

/// `b''(d)` (1), for stiffness estimates.
pub fn barrier_curvature(d: f64, d_hat: f64) -> f64 {
    if d >= d_hat || d <= 0.0 {
        return 0.0;
    }
    let g = d - d_hat;
    -2.0 * (d / d_hat).ln() - 4.0 * g / d + g * g / (d * d)
}

/// A starting barrier stiffness `kappa` (N/m) for a contact of `d_hat` (m) on nodes of mass
/// `mass` (kg, a typical node's) in steps of `dt` (s; 0 for statics) and an elastic
/// stiffness `stiffness` (N/m) of the contacting parts: the barrier's curvature
/// `kappa b''(d_hat/2)` matches the stiffer of the inertia `m/dt^2` and `stiffness`, so the
/// contact neither dominates the step's Hessian nor vanishes in it. IPC (Li et al. 2020)
/// starts from a similar balance of magnitudes and then raises `kappa` while a gap stays
/// below a small fraction of `d_hat`; terms that adapt do so from this value.
pub fn initial_stiffness(d_hat: f64, mass: f64, dt: f64, stiffness: f64) -> f64 {
    let inertia = if dt > 0.0 { mass / (dt * dt) } else { 0.0 };
    inertia.max(stiffness) / barrier_curvature(0.5 * d_hat, d_hat)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diff::Stencil;
    use nalgebra::SVector;

    /// `b(x_0)` as a one-node stencil, to differentiate the generic function by AD.
    struct OnX(f64);
    impl Stencil<3> for OnX {
        type Rest = ();
        fn name(&self) -> &'static str {
            "barrier"
        }
        fn energy<T: Real>(&self, x: &SVector<T, 3>, _: &()) -> T {
            barrier(x[0], self.0)
        }
    }

    /// Value, slope and curvature vanish at d_hat (C2), the barrier is positive and convex
    /// inside, the closed-form slope and curvature agree with AD, and d <= 0 is infinite.
    #[test]
    fn the_barrier_is_c2_at_d_hat_and_matches_its_derivatives() {
        let d_hat = 1e-3;
        assert_eq!(barrier(d_hat, d_hat), 0.0);
        assert!(barrier_slope(d_hat * (1.0 - 1e-9), d_hat).abs() < 1e-20);
        assert!(barrier_curvature(d_hat * (1.0 - 1e-9), d_hat).abs() < 1e-7);
        assert_eq!(barrier(0.0, d_hat), f64::INFINITY);
        for k in 1..20 {
            let d = d_hat * k as f64 / 20.0;
            assert!(barrier(d, d_hat) > 0.0 && barrier_curvature(d, d_hat) > 0.0 && barrier_slope(d, d_hat) < 0.0);
            let r = crate::diff::ad(&OnX(d_hat), &SVector::<f64, 3>::new(d, 0.0, 0.0), &());
            assert!((r.value - barrier(d, d_hat)).abs() < 1e-22);
            assert!((r.grad[0] / barrier_slope(d, d_hat) - 1.0).abs() < 1e-12, "slope at {d}");
            assert!((r.hess[(0, 0)] / barrier_curvature(d, d_hat) - 1.0).abs() < 1e-12, "curvature at {d}");
        }
        // kappa b''(d_hat/2) = m/dt^2.
        let k = initial_stiffness(d_hat, 1e-3, 1e-2, 0.0);
        assert!((k * barrier_curvature(0.5 * d_hat, d_hat) - 10.0).abs() < 1e-12);
    }
}
