//! `half_space`: the solid `n . (x - point) < 0`, held at the sheet's nodes (exact: a plane
//! holds a triangle iff it holds its nodes). Drawn as a square patch of the plane, side
//! [`HALF_SPACE_PATCH`] x the rest sheet's bounding-box diagonal, centred on the projection
//! of the box's centre (two triangles, normal outward). It cannot turn (a turning plane is
//! a `rectangle` or a `mesh`).

use super::{Holding, ObstacleShape, ShapeKind, finite_point, fmt_point};
use crate::contact::surface::{SheetExtent, Surface};
use crate::diff::real::Real;
use crate::energy::{EnergyError, TermContext};
use nalgebra::Vector3;
use serde::Deserialize;
use std::sync::Arc;

/// Side of the half-space's drawn patch over the rest sheet's bounding-box diagonal (1).
pub const HALF_SPACE_PATCH: f64 = 2.0;

/// A half-space: the solid behind the plane through `point` with outward unit `normal`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HalfSpace {
    /// A point on the plane (m).
    pub point: [f64; 3],
    /// The outward normal (any non-zero length in a scene; unit once built).
    pub normal: [f64; 3],
}

pub(crate) fn v3<T: Real>(a: [f64; 3]) -> Vector3<T> {
    Vector3::new(T::from_f64(a[0]), T::from_f64(a[1]), T::from_f64(a[2]))
}

impl HalfSpace {
    /// Check the numbers; the normal is made unit.
    pub fn validated(self) -> Result<Self, EnergyError> {
        let point = finite_point("point", self.point)?;
        let l = Vector3::from(self.normal).norm();
        if !(l.is_finite() && l > 0.0) {
            return Err(EnergyError::InvalidParameter {
                what: "shape.normal (length)".into(),
                value: l,
                expected: "a finite non-zero normal".into(),
            });
        }
        Ok(Self { point, normal: self.normal.map(|c| c / l) })
    }

    /// The signed distance (m, positive outside) of `x`, generic over the scalar.
    #[inline(always)]
    pub fn distance<T: Real>(&self, x: &Vector3<T>) -> T {
        (x - v3::<T>(self.point)).dot(&v3::<T>(self.normal))
    }

    /// The signed distance (m) of `x` and the outward unit normal.
    pub fn distance_and_normal(&self, x: [f64; 3]) -> (f64, [f64; 3]) {
        (self.distance::<f64>(&Vector3::from(x)), self.normal)
    }

    /// The first `t` in `[0, 1]` at which `x + t dx` reaches signed distance `level` (m),
    /// with `sd(x) > level`; 1 if it does not (exact: a linear equation).
    pub fn time_to_level(&self, x: [f64; 3], dx: [f64; 3], level: f64) -> f64 {
        let d0 = self.distance::<f64>(&Vector3::from(x));
        let rate = Vector3::from(dx).dot(&Vector3::from(self.normal));
        if rate >= 0.0 { 1.0 } else { ((d0 - level) / -rate).clamp(0.0, 1.0) }
    }
}

/// The `half_space` kind.
pub struct HalfSpaceKind;

impl ShapeKind for HalfSpaceKind {
    const KIND: &'static str = "half_space";
    const SUMMARY: &'static str = "point (m) on the plane, outward normal (any length); held at nodes, cannot turn";
    type Params = HalfSpace;
    fn build(p: HalfSpace, _: &TermContext<'_>) -> Result<Arc<dyn ObstacleShape>, EnergyError> {
        Ok(Arc::new(p.validated()?))
    }
}

impl ObstacleShape for HalfSpace {
    fn kind(&self) -> &'static str {
        HalfSpaceKind::KIND
    }
    fn describe(&self) -> String {
        format!("half_space, point {} m, outward normal {}", fmt_point(self.point), fmt_point(self.normal))
    }
    fn holding(&self) -> Holding {
        Holding::Nodes(*self)
    }
    fn surface(&self, sheet: &SheetExtent) -> Surface {
        let n = Vector3::from(self.normal);
        let n = if n.norm() > 0.0 { n / n.norm() } else { Vector3::z() };
        // An orthonormal tangent basis (u, v) with u x v = n.
        let helper = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let u = helper.cross(&n).normalize();
        let v = n.cross(&u);
        let c = Vector3::from(sheet.center);
        let p = Vector3::from(self.point);
        let centre = c - n * n.dot(&(c - p));
        let a = 0.5 * HALF_SPACE_PATCH * sheet.diagonal.max(f64::MIN_POSITIVE);
        let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
        let vertices = corners.iter().flat_map(|&(i, j)| (centre + u * (i * a) + v * (j * a)).data.0[0]).collect();
        Surface { vertices, triangles: vec![[0, 1, 2], [0, 2, 3]] }
    }
    fn surface_counts(&self) -> (usize, usize) {
        (4, 2)
    }
    fn may_turn(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance, normal and the exact first time of a point reaching a level.
    #[test]
    fn distance_normal_and_time_to_level() {
        let h = HalfSpace { point: [0.0, 0.0, 1.0], normal: [0.0, 0.0, 2.0] }.validated().unwrap();
        assert_eq!(h.distance_and_normal([5.0, 1.0, 3.0]), (2.0, [0.0, 0.0, 1.0]));
        let h = HalfSpace { point: [0.0; 3], normal: [0.0, 0.0, 1.0] };
        assert!((h.time_to_level([0.0, 0.0, 1.0], [3.0, 0.0, -2.0], 0.2) - 0.4).abs() < 1e-15);
        assert_eq!(h.time_to_level([0.0, 0.0, 1.0], [3.0, 0.0, 2.0], 0.2), 1.0);
        assert!(HalfSpace { point: [0.0; 3], normal: [0.0; 3] }.validated().is_err());
    }
}
