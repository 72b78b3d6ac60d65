//! Lagged smoothed Coulomb friction of a contact pair (IPC, Li et al. 2020, sec. 5): the
//! friction of [`super::friction`] applied at the pair's closest point on the sheet.
//!
//! A pair (a sheet node, edge or triangle against an obstacle primitive) touches at the
//! sheet point `p = sum_i w_i x_i` of its up to three nodes (barycentric weights `w`, summing
//! to 1). At the start of the step the pair's weights, its unit normal `n` (from the
//! obstacle's closest point to the sheet's) and its normal force `lambda = -kappa b'(gap)`
//! (N) are frozen; the potential is [`super::friction::friction_potential`] of `p` with the
//! origin `sum_i w_i y_v,i + v_obstacle / alpha`. Its gradient on node `i` is `w_i` times
//! the point's friction force, so the forces of a pair sum to `-mu lambda f1(..)` along the
//! sliding direction, as for one node.
//!
//! Between two sides of the sheet (self-contact, 12 coordinates: a node and a triangle, or
//! two edges) the weights are `+w` on one side's closest point and `-w` on the other's
//! (summing to 0): `p` is the vector between the closest points, its motion their relative
//! motion, and the forces on the two sides are equal and opposite (Newton's third law).

use super::friction::{FrictionRest, friction_potential};
use crate::diff::real::{Real, node};
use crate::energy::Stencil;
use nalgebra::SVector;

/// The friction of one contact pair on its (up to) three sheet nodes (`Stencil<9>`), or on
/// the four nodes of a self-contact pair (`Stencil<12>`).
#[derive(Clone, Copy, Debug, Default)]
pub struct PairFriction;

/// Rest data of a pair's friction in a solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairFrictionRest {
    /// The closest point's weights on the stencil's node slots (against an obstacle: three
    /// slots, sum 1, 0 on padding and on the fourth; self-contact: four slots, sum 0).
    pub weights: [f64; 4],
    /// The point's lagged friction data (`mu lambda`, alpha, origin of the point, normal).
    pub friction: FrictionRest,
}

/// `sum_i w_i x_i` over the first `N / 3` node slots of `x`.
#[inline(always)]
fn point<T: Real, const N: usize>(x: &SVector<T, N>, w: &[f64; 4]) -> nalgebra::Vector3<T> {
    let mut p = node(x, 0) * T::from_f64(w[0]);
    for (k, &wk) in w.iter().enumerate().take(N / 3).skip(1) {
        p += node(x, k) * T::from_f64(wk);
    }
    p
}

/// `Stencil<N>` for [`PairFriction`] (named `name`).
macro_rules! pair_friction_stencil {
    ($n:literal, $name:literal) => {
        impl Stencil<$n> for PairFriction {
            type Rest = PairFrictionRest;
            const DISSIPATIVE: bool = true;

            fn name(&self) -> &'static str {
                $name
            }

            #[inline(always)]
            fn energy<T: Real>(&self, x: &SVector<T, $n>, r: &PairFrictionRest) -> T {
                friction_potential(&point(x, &r.weights), &r.friction)
            }
        }
    };
}

pair_friction_stencil!(9, "obstacle_friction");
pair_friction_stencil!(12, "self_contact_friction");

#[cfg(all(test, feature = "testing"))]
mod tests {
    use super::*;

    /// A triangle's pair at weights (0.2, 0.3, 0.5) sliding at 1000 eps_v: the three nodes'
    /// forces are the weights times the point's Coulomb force `-mu lambda` along the
    /// sliding direction, and sum to it (to 1e-12).
    #[test]
    fn the_forces_are_the_point_force_split_by_the_weights() {
        let alpha = 100.0;
        let friction = FrictionRest { weight: 0.3, alpha, origin: [0.0; 3], normal: [0.0, 0.0, 1.0], eps_v: 1e-3 };
        let r = PairFrictionRest { weights: [0.2, 0.3, 0.5, 0.0], friction };
        // Every node moved by 1 m/s along x over 1/alpha: the point too.
        let x = SVector::<f64, 9>::from_column_slice(&[0.01, 0.0, 0.0, 0.01, 0.0, 0.0, 0.01, 0.0, 0.0]);
        let d = crate::diff::ad(&PairFriction, &x, &r);
        for (i, w) in r.weights.iter().take(3).enumerate() {
            assert!((d.grad[3 * i] - 0.3 * w).abs() < 1e-12, "{:?}", d.grad);
            assert!(d.grad[3 * i + 1].abs() + d.grad[3 * i + 2].abs() < 1e-15);
        }
    }
}
