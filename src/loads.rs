//! External loads: gravity, constant point forces and a uniform surface load, all *dead*
//! loads (constant in magnitude and direction, independent of `q`), so `df_ext/dq = 0` and
//! they have the potential `-f_ext . (q - q0)`.
//!
//! The assembled external force is a 3N vector (N): `f_ext[3i + c]` acts on coordinate `c`
//! of node `i`, positive along the axis.

use crate::mesh::TriMesh;
use serde::{Deserialize, Serialize};

/// A constant force on one node.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointForce {
    /// The node (0-based).
    pub node: usize,
    /// The force (N), global x, y, z components.
    pub force: [f64; 3],
}

/// The external loads of a model. Serde (all optional):
/// `gravity = [0, 0, -9.81]`, `surface_load = [0, 0, -1.0]`,
/// `point_forces = [{ node = 3, force = [0, 0, -0.1] }]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Loads {
    /// Gravitational acceleration (m/s^2), applied as `m_i g` on every node; `None`: no
    /// gravity.
    pub gravity: Option<[f64; 3]>,
    /// Constant point forces (N); several on one node add up.
    pub point_forces: Vec<PointForce>,
    /// A uniform load per unit area of the initial mesh (Pa = N/m^2, global components, e.g.
    /// `[0, 0, -q]` for a pressure `q` pushing down a horizontal plate), lumped as
    /// `area / 3` per triangle vertex. It keeps its direction as the mesh deforms (dead load).
    pub surface_load: Option<[f64; 3]>,
}

/// A load that is not acceptable.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LoadError {
    /// A component is not finite.
    #[error("{what} = {value} is invalid: expected a finite number")]
    NotFinite {
        /// The scene key: `loads.gravity`, `loads.surface_load` or `loads.point_forces`.
        key: &'static str,
        /// Which value, with its unit.
        what: String,
        /// The value.
        value: f64,
    },
    /// A point force on a node that does not exist.
    #[error("point force on node {node}, but the mesh has {n_nodes} nodes (ids 0 to {})", n_nodes.saturating_sub(1))]
    PointForceNodeOutOfRange {
        /// The node (0-based).
        node: usize,
        /// Node count.
        n_nodes: usize,
    },
}

impl LoadError {
    /// The scene key the error is about.
    pub fn key(&self) -> &'static str {
        match self {
            LoadError::NotFinite { key, .. } => key,
            LoadError::PointForceNodeOutOfRange { .. } => "loads.point_forces",
        }
    }
}

impl Loads {
    /// No load.
    pub fn none() -> Self {
        Self::default()
    }

    /// Check the values: every component finite, every point-force node in range.
    pub fn validate(&self, n_nodes: usize) -> Result<(), LoadError> {
        let finite3 = |key: &'static str, what: &str, v: &[f64; 3]| -> Result<(), LoadError> {
            match v.iter().find(|x| !x.is_finite()) {
                Some(&value) => Err(LoadError::NotFinite { key, what: what.to_string(), value }),
                None => Ok(()),
            }
        };
        if let Some(g) = &self.gravity {
            finite3("loads.gravity", "gravity (m/s^2)", g)?;
        }
        if let Some(p) = &self.surface_load {
            finite3("loads.surface_load", "surface_load (Pa)", p)?;
        }
        for pf in &self.point_forces {
            if pf.node >= n_nodes {
                return Err(LoadError::PointForceNodeOutOfRange { node: pf.node, n_nodes });
            }
            finite3("loads.point_forces", &format!("point force on node {} (N)", pf.node), &pf.force)?;
        }
        Ok(())
    }

    /// The external force vector (N, 3N entries) for node masses `masses` (kg) on `mesh`.
    pub fn force_vector(&self, mesh: &TriMesh, masses: &[f64]) -> Vec<f64> {
        let mut f = vec![0.0; mesh.n_dofs()];
        if let Some(g) = self.gravity {
            for (i, m) in masses.iter().enumerate() {
                for c in 0..3 {
                    f[3 * i + c] += m * g[c];
                }
            }
        }
        if let Some(p) = self.surface_load {
            for (t, tri) in mesh.triangles.iter().enumerate() {
                let a3 = mesh.triangle_area(t) / 3.0;
                for &n in tri {
                    for c in 0..3 {
                        f[3 * n + c] += a3 * p[c];
                    }
                }
            }
        }
        for pf in &self.point_forces {
            for c in 0..3 {
                f[3 * pf.node + c] += pf.force[c];
            }
        }
        f
    }
}
