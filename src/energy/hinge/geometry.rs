//! The geometry of a hinge stencil, shared by the generic energy and the analytic kernel:
//! the edge vectors and normals ([`HingeFrame`]), the signed dihedral angle and its wrap, and
//! the rest data. Conventions in the [`super`] module docs.

use crate::diff::real::{Real, node, norm, norm_squared_re};
use crate::energy::material::Material;
use nalgebra::{SVector, Vector3};
use std::f64::consts::PI;

/// Edge vectors and (unnormalized) normals of a hinge at coordinates `x` (local order x0,
/// x1 on the shared edge, x2, x3 the wing tips): `e0 = x1 - x0`, `e1 = x2 - x0`,
/// `e2 = x3 - x0`, `n0 = e0 x e1`, `n1 = e2 x e0` (m, m^2).
#[derive(Clone, Copy, Debug)]
pub struct HingeFrame<T: Real> {
    /// The shared edge `x1 - x0` (m).
    pub e0: Vector3<T>,
    /// `x2 - x0` (m).
    pub e1: Vector3<T>,
    /// `x3 - x0` (m).
    pub e2: Vector3<T>,
    /// Normal of the first triangle, `e0 x e1` (m^2).
    pub n0: Vector3<T>,
    /// Normal of the second triangle, `e2 x e0` (m^2).
    pub n1: Vector3<T>,
}

impl<T: Real> HingeFrame<T> {
    /// The frame of the hinge at `x` (m).
    #[inline(always)]
    pub fn new(x: &SVector<T, 12>) -> Self {
        let x0 = node(x, 0);
        let e0 = node(x, 1) - x0;
        let e1 = node(x, 2) - x0;
        let e2 = node(x, 3) - x0;
        Self { e0, e1, e2, n0: e0.cross(&e1), n1: e2.cross(&e0) }
    }
}

/// Rest data of one hinge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HingeRest {
    /// Rest dihedral angle `theta_bar` (rad), in (-pi, pi].
    pub angle: f64,
    /// Stiffness `k_b` (J = N m).
    pub stiffness: f64,
}

impl HingeRest {
    /// Rest angle `angle` (rad) with the material's hinge stiffness
    /// ([`Material::hinge_stiffness`]).
    pub fn for_material(angle: f64, material: &Material) -> Self {
        Self { angle, stiffness: material.hinge_stiffness() }
    }
}

/// The signed dihedral angle (rad) of a hinge stencil, generic over the scalar, in (-pi, pi].
///
/// NaN (value and derivatives) if either triangle has exactly zero area (`n0 = 0` or
/// `n1 = 0`), where the angle is undefined.
#[inline(always)]
pub fn dihedral_angle<T: Real>(x: &SVector<T, 12>) -> T {
    let HingeFrame { e0, e2, n0, n1, .. } = HingeFrame::new(x);
    if norm_squared_re(&n0) == 0.0 || norm_squared_re(&n1) == 0.0 {
        // Every coordinate times NaN: a NaN value with NaN derivatives.
        return (0..12).fold(T::zero(), |s, i| s + x[i]) * f64::NAN;
    }
    // sin theta |n0| |n1| = (n0 x n1) . e0 / |e0|, and by the quadruple product
    // (e0 x e1) x (e2 x e0) = -det(e0, e1, e2) e0, so (n0 x n1) . e0 = -(e2 . n0) |e0|^2:
    // one dot product instead of a cross product and a dot (about 15 % fewer AD records).
    let sin_part = -(e2.dot(&n0)) * norm(&e0);
    let cos_part = n0.dot(&n1);
    sin_part.atan2(cos_part)
}

/// `a` wrapped into (-pi, pi] by adding a multiple of 2 pi (derivatives unchanged).
#[inline(always)]
pub fn wrap_angle<T: Real>(a: T) -> T {
    let v = a.re();
    if v > PI {
        a - 2.0 * PI
    } else if v <= -PI {
        a + 2.0 * PI
    } else {
        a
    }
}
