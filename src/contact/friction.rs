//! Lagged smoothed Coulomb friction against an obstacle (IPC, Li et al. 2020, sec. 5).
//!
//! Per node, with the normal force magnitude `lambda = -kappa b'(d)` (N) and the outward
//! normal `n` both lagged: taken at the start of the step, then at the converged state of
//! the step's previous solve when the stepper re-lags ([`crate::energy::StepData::lagged`],
//! [`crate::time::StepSettings::friction_updates`]; the obstacle at the solve's time), the
//! tangential relative velocity
//! `v_T = P (v - v_obstacle)`, `P = I - n n^T`, and the smoothed friction magnitude
//! `mu lambda f1(|v_T| / eps_v)`, `f1(y) = 2y - y^2` for `y < 1`, 1 beyond (C1, with
//! `f1(0) = 0`): below the smoothing velocity `eps_v` (m/s) the force grows linearly from
//! zero (a "stick" that creeps at most `eps_v`), above it is Coulomb's `mu lambda`,
//! opposing the sliding.
//!
//! Written as the dissipation potential of the step's unknown `y` (the house convention,
//! [`crate::energy::step`]): with the velocity form `v = alpha (y - y_v)`, the potential is
//! `mu lambda F0(|v_T|) / alpha`, `F0' = f1(s / eps_v)`, i.e. with `w = |P (y - o)|`
//! (`o = y_v + v_obstacle / alpha`) and `s = alpha w`:
//!
//! `D = mu lambda (alpha w^2 / eps_v - alpha^2 w^3 / (3 eps_v^2))` for `s < eps_v`,
//! `D = mu lambda (w - eps_v / (3 alpha))` for `s >= eps_v`,
//!
//! C2 across `s = eps_v` and zero in a static solve (`alpha = 0`). Its gradient is the
//! friction force; it is [`Stencil::DISSIPATIVE`] (not a stored energy).

use super::obstacle::ObstacleGeometry;
use crate::diff::real::{Real, node};
use crate::energy::{Stencil, StepData};
use nalgebra::{SVector, Vector3};

/// The friction of one node against one obstacle.
#[derive(Clone, Debug)]
pub struct ObstacleFriction {
    /// The obstacle.
    pub geometry: ObstacleGeometry,
    /// Coulomb coefficient mu (1).
    pub mu: f64,
    /// Smoothing velocity eps_v (m/s), > 0.
    pub eps_v: f64,
}

/// Rest data of one node's friction in a solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrictionRest {
    /// `mu lambda` (N): the lagged normal force times the coefficient.
    pub weight: f64,
    /// `alpha` (1/s) of the velocity form.
    pub alpha: f64,
    /// `o = y_v + v_obstacle / alpha` (m): `v_rel = alpha (y - o)`.
    pub origin: [f64; 3],
    /// The lagged outward unit normal.
    pub normal: [f64; 3],
    /// eps_v (m/s).
    pub eps_v: f64,
}

/// The friction dissipation potential (J) of a node at `x` (m), see the module docs.
#[inline(always)]
pub fn friction_potential<T: Real>(x: &Vector3<T>, r: &FrictionRest) -> T {
    if r.weight == 0.0 || r.alpha == 0.0 {
        return T::zero();
    }
    let o = Vector3::new(T::from_f64(r.origin[0]), T::from_f64(r.origin[1]), T::from_f64(r.origin[2]));
    let n = Vector3::new(T::from_f64(r.normal[0]), T::from_f64(r.normal[1]), T::from_f64(r.normal[2]));
    let d = x - o;
    let u = d - n * d.dot(&n);
    let w2 = u.dot(&u);
    let (a, e) = (r.alpha, r.eps_v);
    let w2r = w2.re();
    if w2r == 0.0 {
        // The w^3 term and its first two derivatives vanish at w = 0.
        return w2 * (r.weight * a / e);
    }
    let w = w2.sqrt();
    if a * w.re() < e {
        (w2 * (a / e) - w2 * w * (a * a / (3.0 * e * e))) * r.weight
    } else {
        (w - e / (3.0 * a)) * r.weight
    }
}

/// The change of lagged friction weights (`mu lambda`, N) over pairs of (old, new) values:
/// `max |new - old|` over the largest weight of either; 0 if every weight is 0.
pub fn lag_change(weights: impl IntoIterator<Item = (f64, f64)>) -> f64 {
    let (mut change, mut scale) = (0.0f64, 0.0f64);
    for (old, new) in weights {
        change = change.max((new - old).abs());
        scale = scale.max(old.abs()).max(new.abs());
    }
    if scale > 0.0 { change / scale } else { 0.0 }
}

/// [`lag_change`] of two lists of contact stencils (node tuple, weight `mu lambda` in N):
/// the weights summed per node tuple, a tuple missing from one list counting as 0.
pub fn lag_change_of_lists<const N: usize>(old: &[([usize; N], f64)], new: &[([usize; N], f64)]) -> f64 {
    let mut sums: std::collections::HashMap<[usize; N], (f64, f64)> = std::collections::HashMap::new();
    for (n, w) in old {
        sums.entry(*n).or_default().0 += w;
    }
    for (n, w) in new {
        sums.entry(*n).or_default().1 += w;
    }
    lag_change(sums.into_values())
}

impl Stencil<3> for ObstacleFriction {
    type Rest = FrictionRest;
    const STEP_DEPENDENT: bool = true;
    const DISSIPATIVE: bool = true;

    fn name(&self) -> &'static str {
        "obstacle_friction"
    }

    fn rest_in_step(&self, _: &FrictionRest, nodes: &[usize], step: &StepData) -> FrictionRest {
        let g = &self.geometry;
        let i = nodes[0];
        let (d, normal) = g.gap_and_normal(step.lagged_of(i), g.shift(step.time));
        let lambda = if d > 0.0 { g.normal_force(d, g.kappa(step.dt)) } else { 0.0 };
        let mut origin = step.velocity_origin_of(i);
        if step.alpha > 0.0 {
            let v = g.velocity(step.time);
            for c in 0..3 {
                origin[c] += v[c] / step.alpha;
            }
        }
        FrictionRest { weight: self.mu * lambda, alpha: step.alpha, origin, normal, eps_v: self.eps_v }
    }

    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &FrictionRest) -> T {
        friction_potential(&node(x, 0), r)
    }
}

#[cfg(all(test, feature = "testing"))]
mod tests {
    use super::*;
    use crate::contact::obstacle::Stiffness;
    use crate::contact::shapes::HalfSpace;
    use crate::testing::proptest::prelude::*;

    fn stencil() -> ObstacleFriction {
        let geometry = ObstacleGeometry {
            shape: HalfSpace { point: [0.0; 3], normal: [0.0, 0.0, 1.0] },
            motion: None,
            offset: 0.0,
            d_hat: 1e-3,
            stiffness: Stiffness::Fixed(1.0),
            adaptive: Default::default(),
        };
        ObstacleFriction { geometry, mu: 0.5, eps_v: 1e-3 }
    }

    /// Sliding speeds `alpha w` from 1e-3 eps_v to 1e3 eps_v (both branches), any normal.
    /// Not `0.7..1.4 eps_v`, where the potential's third derivative jumps (FD would see it).
    fn cases() -> impl Strategy<Value = (SVector<f64, 3>, FrictionRest)> {
        (
            prop::array::uniform3(-1.0..1.0f64),
            prop::array::uniform3(-1.0..1.0f64),
            crate::testing::log_uniform(1e-3, 1e3),
            crate::testing::log_uniform(1e1, 1e4),
            crate::testing::log_uniform(1e-4, 1.0),
        )
            .prop_map(|(dir, nrm, speed, alpha, weight)| {
                let n = Vector3::from(nrm);
                let n = if n.norm() > 0.1 { n.normalize() } else { Vector3::z() };
                let mut t = Vector3::from(dir) - n * Vector3::from(dir).dot(&n);
                if t.norm() < 1e-3 {
                    t = n.cross(&Vector3::new(1.0, 0.3, 0.1));
                }
                let eps_v = 1e-3;
                // Away from s = eps_v, where the third derivative jumps (FD would see it).
                let speed = if (0.7..1.4).contains(&speed) { 3.0 * speed } else { speed };
                let w = speed * eps_v / alpha;
                let o = [0.0; 3]; // the FD step scales with |x| ~ w
                let x = Vector3::from(o) + t.normalize() * w + n * (0.3 * w);
                let r = FrictionRest { weight, alpha, origin: o, normal: [n.x, n.y, n.z], eps_v };
                (SVector::from([x.x, x.y, x.z]), r)
            })
    }

    crate::stencil_property_tests!(friction_props, stencil(), 3, cases(), fd_step = 1e-6, tol_fd = 1e-5);

    /// The force is `-mu lambda f1(s / eps_v)` along the sliding direction, tangential:
    /// Coulomb's `mu lambda` above eps_v, `mu lambda (2y - y^2)` below, 0 in statics.
    #[test]
    fn the_force_is_smoothed_coulomb() {
        let f = stencil();
        for (speed, f1) in [(5e-3, 1.0), (5e-4, 0.75), (1e-4, 0.19)] {
            let alpha = 100.0;
            let r = FrictionRest { weight: 0.2, alpha, origin: [0.0; 3], normal: [0.0, 0.0, 1.0], eps_v: 1e-3 };
            let x = SVector::from([speed / alpha, 0.0, 1e-4]);
            let d = crate::diff::ad(&f, &x, &r);
            assert!((d.grad[0] / (0.2 * f1) - 1.0).abs() < 1e-12, "{speed}: {}", d.grad[0]);
            assert_eq!((d.grad[1], d.grad[2]), (0.0, 0.0));
            let r0 = FrictionRest { alpha: 0.0, ..r };
            assert_eq!(crate::diff::ad(&f, &x, &r0).grad, SVector::<f64, 3>::zeros());
        }
        // At zero tangential motion: no force, a finite stiffness 2 mu lambda alpha / eps_v.
        let r = FrictionRest { weight: 0.2, alpha: 100.0, origin: [0.0; 3], normal: [0.0, 0.0, 1.0], eps_v: 1e-3 };
        let d = crate::diff::ad(&f, &SVector::from([0.0, 0.0, 5.0]), &r);
        assert_eq!(d.grad, SVector::<f64, 3>::zeros());
        assert!((d.hess[(0, 0)] - 2.0 * 0.2 * 100.0 / 1e-3).abs() < 1e-9 && d.hess[(2, 2)] == 0.0);
    }
}
