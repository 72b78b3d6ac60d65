//! `sphere`: a solid ball, held as one vertex of radius R ([`ObstacleMesh::sphere`]): the
//! barrier acts on the distance from its centre to each sheet triangle minus R. Drawn as
//! the icosphere of [`SPHERE_SUBDIVISIONS`] subdivisions ([`crate::mesh::generate::icosphere`]:
//! 642 vertices on the sphere, 1280 outward triangles, whose faces are chords at most
//! 0.3 % of the radius inside it).

use super::{Holding, ObstacleShape, ShapeKind, finite_point, fmt_point};
use crate::contact::mesh_obstacle::ObstacleMesh;
use crate::contact::surface::{SheetExtent, Surface};
use crate::energy::{EnergyError, TermContext};
use serde::Deserialize;
use std::sync::Arc;

/// Subdivisions of the icosphere that shows a sphere (10 4^n + 2 vertices).
pub const SPHERE_SUBDIVISIONS: u32 = 3;

/// A solid ball.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sphere {
    /// Centre (m).
    pub center: [f64; 3],
    /// Radius (m), > 0.
    pub radius: f64,
}

/// The `sphere` kind.
pub struct SphereKind;

impl ShapeKind for SphereKind {
    const KIND: &'static str = "sphere";
    const SUMMARY: &'static str = "center (m), radius (m) > 0";
    type Params = Sphere;
    fn build(p: Sphere, _: &TermContext<'_>) -> Result<Arc<dyn ObstacleShape>, EnergyError> {
        finite_point("center", p.center)?;
        if !(p.radius.is_finite() && p.radius > 0.0) {
            return Err(EnergyError::InvalidParameter {
                what: "shape.radius (m)".into(),
                value: p.radius,
                expected: "a finite value > 0".into(),
            });
        }
        Ok(Arc::new(p))
    }
}

impl ObstacleShape for Sphere {
    fn kind(&self) -> &'static str {
        SphereKind::KIND
    }
    fn describe(&self) -> String {
        format!("sphere, center {} m, radius {} m", fmt_point(self.center), crate::io::fmt_real(self.radius))
    }
    fn holding(&self) -> Holding {
        Holding::Primitives(ObstacleMesh::sphere(self.center, self.radius))
    }
    fn surface(&self, _: &SheetExtent) -> Surface {
        match crate::mesh::generate::icosphere(self.radius, SPHERE_SUBDIVISIONS) {
            Ok(m) => Surface {
                vertices: m.positions.iter().flat_map(|x| [0, 1, 2].map(|k| self.center[k] + x[k])).collect(),
                triangles: m.triangles,
            },
            // A validated sphere has a positive radius; nothing to draw otherwise.
            Err(_) => Surface::default(),
        }
    }
    fn surface_counts(&self) -> (usize, usize) {
        let f = 4usize.pow(SPHERE_SUBDIVISIONS);
        (10 * f + 2, 20 * f)
    }
}
