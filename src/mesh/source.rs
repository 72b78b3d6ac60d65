//! Where a mesh comes from: a file or one of the generators, as a scene's `[mesh]` table
//! names it ([`MeshSpec`]), and building the mesh from it ([`MeshSpec::generate`]).

use super::{MeshError, TriMesh, generate};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Where the mesh comes from: exactly one of the fields.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSpec {
    /// A mesh file: `.obj`, or the DisMech text format (`*Nodes` / `*Triangles`, 1-based);
    /// relative to the scene file's folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<PathBuf>,
    /// A structured rectangle of right triangles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rectangle: Option<RectangleSpec>,
    /// A strip of near-equilateral triangles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub equilateral_strip: Option<StripSpec>,
    /// The seed's 4-node, 2-triangle plate: nodes (0,0,0), (0.01,0,0), (0.005,0.01,0),
    /// (0.005,-0.01,0) m; triangles `[0, 1, 2]`, `[1, 0, 3]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub four_node: Option<FourNodeSpec>,
    /// An equilateral strip rolled onto a cylinder (axis along x).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cylinder_cap: Option<CapSpec>,
    /// An equilateral strip lifted onto a sphere touching z = 0 at the strip's centre.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sphere_cap: Option<CapSpec>,
    /// Nodes and triangles given in the scene (0-based indices).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inline: Option<InlineMesh>,
    /// A closed geodesic sphere centred at the origin ([`generate::icosphere`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub icosphere: Option<IcosphereSpec>,
    /// A translation `[dx, dy, dz]` (m) applied to the mesh after it is read or generated
    /// (default none), e.g. to put a clamp at x = 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translate: Option<[f64; 3]>,
}

/// The names of the mesh sources, in [`MeshSpec`] field order.
pub const MESH_SOURCES: [&str; 8] =
    ["path", "rectangle", "equilateral_strip", "four_node", "cylinder_cap", "sphere_cap", "inline", "icosphere"];

/// `[mesh.rectangle]`: see [`generate::rectangle`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RectangleSpec {
    /// Nodes along x (>= 2).
    pub nx: usize,
    /// Nodes along y (>= 2).
    pub ny: usize,
    /// Size along x (m).
    pub lx: f64,
    /// Size along y (m).
    pub ly: f64,
    /// Cell diagonals: `parallel` (default; anisotropic, couples bending and twist),
    /// `alternating`, `union_jack` (isotropic).
    #[serde(default)]
    pub diagonal: generate::Diagonal,
}

/// `[mesh.equilateral_strip]`: see [`generate::equilateral_strip`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StripSpec {
    /// Length along x (m).
    pub length: f64,
    /// Width along y (m).
    pub width: f64,
    /// Target edge length (m).
    pub edge: f64,
}

/// `[mesh.four_node]`: no parameters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FourNodeSpec {}

/// `[mesh.cylinder_cap]` / `[mesh.sphere_cap]`: an equilateral strip `length x width` with
/// edge `edge` mapped onto a cylinder (axis x, arc length along y kept) or a sphere of
/// `radius` (m), concave side up (+z).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CapSpec {
    /// Length along x (m).
    pub length: f64,
    /// Width along y (m), measured along the surface for the cylinder.
    pub width: f64,
    /// Target edge length (m).
    pub edge: f64,
    /// Radius of curvature (m).
    pub radius: f64,
}

/// `[mesh.inline]`: nodes (m) and triangles (0-based) written in the scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InlineMesh {
    /// Node positions `[x, y, z]` (m).
    pub nodes: Vec<[f64; 3]>,
    /// Triangles `[i, j, k]`, 0-based node indices.
    pub triangles: Vec<[usize; 3]>,
}

/// `[mesh.icosphere]`: see [`generate::icosphere`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IcosphereSpec {
    /// Radius (m): every node on the sphere.
    pub radius: f64,
    /// Times each icosahedron face is split into four (0 to 7): `10 4^n + 2` nodes.
    pub subdivisions: u32,
}

/// A mesh source that cannot be built: the scene key and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct MeshSourceError {
    /// The dotted scene key (`mesh`, `mesh.rectangle`, `mesh.translate`, ...).
    pub key: &'static str,
    /// What is wrong and what was expected.
    pub message: String,
}

impl MeshSpec {
    /// The names of the sources given, in [`MESH_SOURCES`] order.
    pub fn sources_given(&self) -> Vec<&'static str> {
        MESH_SOURCES
            .iter()
            .zip([
                self.path.is_some(),
                self.rectangle.is_some(),
                self.equilateral_strip.is_some(),
                self.four_node.is_some(),
                self.cylinder_cap.is_some(),
                self.sphere_cap.is_some(),
                self.inline.is_some(),
                self.icosphere.is_some(),
            ])
            .filter(|(_, g)| *g)
            .map(|(n, _)| *n)
            .collect()
    }

    /// Check that exactly one source is given.
    pub fn check_one_source(&self) -> Result<(), MeshSourceError> {
        let given = self.sources_given();
        if given.len() == 1 {
            return Ok(());
        }
        Err(MeshSourceError {
            key: "mesh",
            message: format!(
                "give exactly one mesh source ({}), found {}",
                MESH_SOURCES.join(", "),
                if given.is_empty() { "none".to_string() } else { given.join(" and ") }
            ),
        })
    }

    /// The mesh of a generator source (`None` for `path`: the caller reads the file), with
    /// `translate` not yet applied.
    pub fn generate(&self) -> Result<Option<TriMesh>, MeshSourceError> {
        self.check_one_source()?;
        let err = |key: &'static str| move |e: MeshError| MeshSourceError { key, message: e.to_string() };
        let mesh = if self.path.is_some() {
            return Ok(None);
        } else if let Some(r) = &self.rectangle {
            if r.nx.saturating_mul(r.ny) > 50_000_000 {
                return Err(MeshSourceError {
                    key: "mesh.rectangle",
                    message: format!("{} x {} nodes is too large", r.nx, r.ny),
                });
            }
            generate::rectangle(r.nx, r.ny, r.lx, r.ly, r.diagonal).map_err(err("mesh.rectangle"))?
        } else if let Some(s) = &self.equilateral_strip {
            generate::equilateral_strip(s.length, s.width, s.edge).map_err(err("mesh.equilateral_strip"))?
        } else if self.four_node.is_some() {
            generate::four_node()
        } else if let Some(c) = &self.cylinder_cap {
            let flat = generate::equilateral_strip(c.length, c.width, c.edge).map_err(err("mesh.cylinder_cap"))?;
            generate::bend_onto_cylinder(&flat, c.radius).map_err(err("mesh.cylinder_cap"))?
        } else if let Some(c) = &self.sphere_cap {
            let flat = generate::equilateral_strip(c.length, c.width, c.edge).map_err(err("mesh.sphere_cap"))?;
            generate::bend_onto_sphere(&flat, c.radius, [0.5 * c.length, 0.5 * c.width])
                .map_err(err("mesh.sphere_cap"))?
        } else if let Some(m) = &self.inline {
            let p = m.nodes.iter().map(|n| Vector3::new(n[0], n[1], n[2])).collect();
            TriMesh::new(p, m.triangles.clone()).map_err(err("mesh.inline"))?
        } else if let Some(c) = &self.icosphere {
            generate::icosphere(c.radius, c.subdivisions).map_err(err("mesh.icosphere"))?
        } else {
            return Err(MeshSourceError { key: "mesh", message: "no mesh source given".into() });
        };
        Ok(Some(mesh))
    }

    /// Apply `translate` (m) to `mesh`.
    pub fn apply_translation(&self, mesh: &mut TriMesh) -> Result<(), MeshSourceError> {
        if let Some(t) = self.translate {
            if let Some(bad) = t.iter().find(|v| !v.is_finite()) {
                return Err(MeshSourceError {
                    key: "mesh.translate",
                    message: format!("{bad} m is invalid: expected finite numbers"),
                });
            }
            for p in &mut mesh.positions {
                *p += Vector3::new(t[0], t[1], t[2]);
            }
        }
        Ok(())
    }
}
