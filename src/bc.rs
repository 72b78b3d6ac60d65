//! Boundary conditions: fixed nodes and fixed single DOFs, turned into the free-DOF mask.
//!
//! Fixed DOFs are *eliminated*: they keep their initial coordinate (m) and zero velocity, and
//! never enter the linear system (no penalty springs). A DOF is free unless its node is in
//! [`Boundary::fixed_nodes`] or the DOF itself is in [`Boundary::fixed_dofs`].

use serde::{Deserialize, Serialize};

/// Fixed nodes or DOFs that do not fit the mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BoundaryError {
    /// A fixed node that does not exist.
    #[error("fixed node {node} does not exist: the mesh has {n_nodes} nodes (0..{n_nodes})")]
    FixedNodeOutOfRange {
        /// The node (0-based).
        node: usize,
        /// Node count.
        n_nodes: usize,
    },
    /// A fixed DOF that does not exist.
    #[error(
        "fixed DOF {dof} does not exist: the model has {n_dofs} DOFs (0..{n_dofs}, DOF 3i+c = coordinate c of node i)"
    )]
    FixedDofOutOfRange {
        /// The DOF (0-based).
        dof: usize,
        /// DOF count.
        n_dofs: usize,
    },
    /// Every DOF is fixed: there is nothing to solve for.
    #[error("no free DOF: all {n_dofs} DOFs are fixed, nothing to solve for")]
    NoFreeDof {
        /// DOF count.
        n_dofs: usize,
    },
}

impl BoundaryError {
    /// The scene key the error is about.
    pub fn key(&self) -> &'static str {
        match self {
            BoundaryError::FixedNodeOutOfRange { .. } => "boundary.fixed_nodes",
            BoundaryError::FixedDofOutOfRange { .. } => "boundary.fixed_dofs",
            BoundaryError::NoFreeDof { .. } => "boundary",
        }
    }
}

/// Which DOFs are held at their initial value.
///
/// Serde: `fixed_nodes = [0, 1, 2]`, `fixed_dofs = [11]` (both optional, default empty).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Boundary {
    /// Nodes (0-based) whose three coordinates are fixed.
    pub fixed_nodes: Vec<usize>,
    /// Single DOFs fixed, by global DOF index `3 i + c` (node `i`, coordinate `c` = 0, 1, 2 for
    /// x, y, z; 0-based).
    pub fixed_dofs: Vec<usize>,
}

impl Boundary {
    /// No DOF fixed.
    pub fn free() -> Self {
        Self::default()
    }

    /// Fix every coordinate of `nodes` (0-based).
    pub fn with_fixed_nodes(mut self, nodes: impl IntoIterator<Item = usize>) -> Self {
        self.fixed_nodes.extend(nodes);
        self
    }

    /// Fix single DOFs `3 i + c` (0-based).
    pub fn with_fixed_dofs(mut self, dofs: impl IntoIterator<Item = usize>) -> Self {
        self.fixed_dofs.extend(dofs);
        self
    }

    /// Fix coordinate `axis` (0 = x, 1 = y, 2 = z) of each of `nodes`.
    pub fn with_fixed_axis(mut self, nodes: impl IntoIterator<Item = usize>, axis: usize) -> Self {
        self.fixed_dofs.extend(nodes.into_iter().map(|n| 3 * n + axis.min(2)));
        self
    }

    /// The nodes (0-based) of `positions` (m) for which `select` is true, e.g. the clamped
    /// edge `|p| p.x <= 0.01`.
    pub fn nodes_where(
        positions: &[nalgebra::Vector3<f64>],
        select: impl Fn(&nalgebra::Vector3<f64>) -> bool,
    ) -> Vec<usize> {
        positions.iter().enumerate().filter(|(_, p)| select(p)).map(|(i, _)| i).collect()
    }

    /// The free-DOF mask over `n_nodes` nodes (`3 n_nodes` entries, `true` = free), checking
    /// that every index is in range and that at least one DOF is free.
    pub fn free_mask(&self, n_nodes: usize) -> Result<Vec<bool>, BoundaryError> {
        let n_dofs = 3 * n_nodes;
        let mut free = vec![true; n_dofs];
        for &n in &self.fixed_nodes {
            if n >= n_nodes {
                return Err(BoundaryError::FixedNodeOutOfRange { node: n, n_nodes });
            }
            free[3 * n..3 * n + 3].fill(false);
        }
        for &d in &self.fixed_dofs {
            if d >= n_dofs {
                return Err(BoundaryError::FixedDofOutOfRange { dof: d, n_dofs });
            }
            free[d] = false;
        }
        if !free.iter().any(|&f| f) {
            return Err(BoundaryError::NoFreeDof { n_dofs });
        }
        Ok(free)
    }
}
