//! `box`: a solid axis-aligned box, held as its exact mesh ([`ObstacleMesh::cuboid`]: 8
//! corners, 12 outward triangles, the face diagonals flat): sheet node against box face,
//! box corner against sheet triangle, sheet edge against box edge. Drawn as the same 12
//! triangles.

use super::{Holding, ObstacleShape, ShapeKind, fmt_point};
use crate::contact::mesh_obstacle::ObstacleMesh;
use crate::contact::surface::{SheetExtent, Surface};
use crate::energy::{EnergyError, TermContext};
use serde::Deserialize;
use std::sync::Arc;

/// `box = { min, max }` as a scene gives it.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CuboidParams {
    /// The lower corner (m).
    pub min: [f64; 3],
    /// The upper corner (m), > `min` in every coordinate.
    pub max: [f64; 3],
}

/// A solid axis-aligned box and its exact mesh.
#[derive(Clone, Debug)]
pub struct Cuboid {
    /// The corners (m).
    pub corners: CuboidParams,
    mesh: ObstacleMesh,
}

/// The `box` kind.
pub struct CuboidKind;

impl ShapeKind for CuboidKind {
    const KIND: &'static str = "box";
    const SUMMARY: &'static str = "axis-aligned, corners min and max (m), max > min";
    type Params = CuboidParams;
    fn build(p: CuboidParams, _: &TermContext<'_>) -> Result<Arc<dyn ObstacleShape>, EnergyError> {
        Ok(Arc::new(Cuboid::new(p)?))
    }
}

impl Cuboid {
    /// The box of corners `p`, validated.
    pub fn new(p: CuboidParams) -> Result<Self, EnergyError> {
        for c in 0..3 {
            if !(p.min[c].is_finite() && p.max[c].is_finite() && p.max[c] > p.min[c]) {
                return Err(EnergyError::InvalidParameter {
                    what: format!("shape.max[{c}] (m)"),
                    value: p.max[c],
                    expected: format!("finite and > min[{c}] = {}", p.min[c]),
                });
            }
        }
        Ok(Cuboid { corners: p, mesh: ObstacleMesh::cuboid(p.min, p.max)? })
    }
}

impl ObstacleShape for Cuboid {
    fn kind(&self) -> &'static str {
        CuboidKind::KIND
    }
    fn describe(&self) -> String {
        format!("box, min {} m, max {} m", fmt_point(self.corners.min), fmt_point(self.corners.max))
    }
    fn holding(&self) -> Holding {
        Holding::Primitives(self.mesh.clone())
    }
    fn surface(&self, _: &SheetExtent) -> Surface {
        super::mesh_surface(&self.mesh)
    }
    fn surface_counts(&self) -> (usize, usize) {
        (8, 12)
    }
}
