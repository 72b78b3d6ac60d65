//! `rectangle`: a finite, two-sided flat plate of no thickness, `center` (m) plus `s a + t b`
//! for `s, t` in `[-1, 1]`, with `axes = [a, b]` its two orthogonal half-edge vectors (m).
//! Held as its exact mesh (4 corners, 2 triangles, the diagonal flat): the sheet's nodes
//! against its faces, its corners against the sheet's triangles, the sheet's edges against
//! its rim, from either side. It may move and turn. Drawn as the same two triangles.

use super::{Holding, ObstacleShape, ShapeKind, finite_point, fmt_point};
use crate::contact::mesh_obstacle::ObstacleMesh;
use crate::contact::surface::{SheetExtent, Surface};
use crate::energy::{EnergyError, TermContext};
use crate::mesh::TriMesh;
use nalgebra::Vector3;
use serde::Deserialize;
use std::sync::Arc;

/// `rectangle = { center, axes }` as a scene gives it.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RectangleParams {
    /// The centre (m).
    pub center: [f64; 3],
    /// The two half-edge vectors `a`, `b` (m): non-zero, orthogonal.
    pub axes: [[f64; 3]; 2],
}

/// A finite flat plate and its exact mesh.
#[derive(Clone, Debug)]
pub struct Rectangle {
    /// Its centre and half-edge vectors (m).
    pub params: RectangleParams,
    mesh: ObstacleMesh,
}

/// The `rectangle` kind.
pub struct RectangleKind;

impl ShapeKind for RectangleKind {
    const KIND: &'static str = "rectangle";
    const SUMMARY: &'static str = "finite two-sided plate: center (m), axes = [a, b] orthogonal half-edge vectors (m)";
    type Params = RectangleParams;
    fn build(p: RectangleParams, _: &TermContext<'_>) -> Result<Arc<dyn ObstacleShape>, EnergyError> {
        Ok(Arc::new(Rectangle::new(p)?))
    }
}

impl Rectangle {
    /// The plate of `p`, validated.
    pub fn new(p: RectangleParams) -> Result<Self, EnergyError> {
        let c = Vector3::from(finite_point("center", p.center)?);
        let a = Vector3::from(finite_point("axes[0]", p.axes[0])?);
        let b = Vector3::from(finite_point("axes[1]", p.axes[1])?);
        for (k, l) in [(0, a.norm()), (1, b.norm())] {
            if l.is_nan() || l <= 0.0 {
                return Err(EnergyError::InvalidParameter {
                    what: format!("shape.axes[{k}] (length, m)"),
                    value: l,
                    expected: "a non-zero half-edge vector".into(),
                });
            }
        }
        let cos = a.dot(&b) / (a.norm() * b.norm());
        if cos.abs() > 1e-9 {
            return Err(EnergyError::InvalidParameter {
                what: "shape.axes (cosine of the angle between a and b)".into(),
                value: cos,
                expected: "orthogonal half-edge vectors (|cos| <= 1e-9); a general plate is a mesh".into(),
            });
        }
        let corners = vec![c - a - b, c + a - b, c + a + b, c - a + b];
        let mesh = TriMesh::new(corners, vec![[0, 1, 2], [0, 2, 3]])
            .map_err(|e| EnergyError::Input { what: "shape (rectangle)".into(), message: e.to_string() })?;
        let mut mesh = ObstacleMesh::new(&mesh)?;
        mesh.vertex_label = "rectangle corner";
        Ok(Rectangle { params: p, mesh })
    }
}

impl ObstacleShape for Rectangle {
    fn kind(&self) -> &'static str {
        RectangleKind::KIND
    }
    fn describe(&self) -> String {
        let [a, b] = self.params.axes;
        format!(
            "rectangle, center {} m, half-edges {} m and {} m",
            fmt_point(self.params.center),
            fmt_point(a),
            fmt_point(b)
        )
    }
    fn holding(&self) -> Holding {
        Holding::Primitives(self.mesh.clone())
    }
    fn surface(&self, _: &SheetExtent) -> Surface {
        super::mesh_surface(&self.mesh)
    }
    fn surface_counts(&self) -> (usize, usize) {
        (4, 2)
    }
}
