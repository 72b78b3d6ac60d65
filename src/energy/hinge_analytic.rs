//! Hand-derived gradient and Hessian of the hinge bending energy.

use super::Derivs;
use super::hinge::HingeRest;
use nalgebra::SVector;

/// Value, gradient and Hessian of `1/2 k_b (theta - theta_bar)^2` at `x` (placeholder: AD).
pub fn derivs(x: &SVector<f64, 12>, rest: &HingeRest) -> Derivs<12> {
    super::ad::derivs::<super::hinge::Hinge, 12, 9>(&super::hinge::Hinge, x, rest)
}
