//! `mesh`: a rigid triangle mesh read from `file` (relative to the scene file; OBJ or
//! DisMech text, m, [`crate::io::mesh_files::read_mesh`], every mesh error located in the
//! file), oriented consistently (a closed mesh's inside test needs one orientation) and
//! held as itself ([`ObstacleMesh::new`]: node-face, face-node and edge-edge pairs; flat
//! edges and vertices have none). An open mesh is two-sided. Drawn as its own triangles.

use super::{Holding, ObstacleShape, ShapeKind};
use crate::contact::mesh_obstacle::ObstacleMesh;
use crate::contact::surface::{SheetExtent, Surface};

use crate::energy::{EnergyError, TermContext};
use serde::Deserialize;
use std::sync::Arc;

/// `mesh = { file }` as a scene gives it.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshFileParams {
    /// The mesh file, relative to the scene file's folder ([`TermContext::dir`]).
    pub file: std::path::PathBuf,
}

/// The `mesh` kind.
pub struct MeshFileKind;

impl ShapeKind for MeshFileKind {
    const KIND: &'static str = "mesh";
    const SUMMARY: &'static str = "file: a triangle mesh (OBJ or DisMech text, m), relative to the scene file";
    type Params = MeshFileParams;
    fn build(p: MeshFileParams, ctx: &TermContext<'_>) -> Result<Arc<dyn ObstacleShape>, EnergyError> {
        let path = ctx.dir.join(&p.file);
        let mut mesh = crate::io::mesh_files::read_mesh(&path)
            .map_err(|e| EnergyError::Input { what: "shape.file".into(), message: e.to_string() })?;
        mesh.orient_consistently().map_err(|e| EnergyError::Input {
            what: "shape.file".into(),
            message: format!("{}: {}", path.display(), e.one_based()),
        })?;
        Ok(Arc::new(ObstacleMesh::new(&mesh)?))
    }
}

/// A mesh obstacle is its own shape (also one built in code, [`ObstacleMesh::new`]).
impl ObstacleShape for ObstacleMesh {
    fn kind(&self) -> &'static str {
        MeshFileKind::KIND
    }
    fn describe(&self) -> String {
        let m = self;
        format!(
            "mesh, {} vertices, {} triangles, {}",
            m.vertices.len(),
            m.triangles.len(),
            if m.closed { "closed" } else { "open (two-sided)" }
        )
    }
    fn holding(&self) -> Holding {
        Holding::Primitives(self.clone())
    }
    fn surface(&self, _: &SheetExtent) -> Surface {
        super::mesh_surface(self)
    }
    fn surface_counts(&self) -> (usize, usize) {
        (self.vertices.len(), self.triangles.len())
    }
}
