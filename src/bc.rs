//! Boundary conditions: fixed nodes and fixed single DOFs, turned into the free-DOF mask, and
//! the scene form of prescribed motion ([`MoveSpec`], evaluated by [`crate::motion`]).
//!
//! Fixed DOFs are *eliminated*: they keep their initial coordinate (m) and zero velocity, and
//! never enter the linear system (no penalty springs). A DOF is free unless its node is in
//! [`Boundary::fixed_nodes`] or the DOF itself is in [`Boundary::fixed_dofs`] or its node is
//! moved by a [`MoveSpec`] (then the solvers set its value from the motion).

use crate::mesh::TriMesh;
use crate::profile::Profile;
use serde::{Deserialize, Serialize};

/// A coordinate axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// x.
    X,
    /// y.
    Y,
    /// z.
    Z,
}

impl Axis {
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// `[boundary]`: fixed nodes by index, fixed single DOFs, and selectors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoundarySpec {
    /// Nodes (0-based) with all three coordinates fixed.
    pub fixed_nodes: Vec<usize>,
    /// Single DOFs fixed by global index `3 i + c` (c = 0, 1, 2 for x, y, z).
    pub fixed_dofs: Vec<usize>,
    /// Selectors (`[[boundary.fix]]`), each fixing `axes` of the nodes it selects.
    pub fix: Vec<FixSelector>,
    /// Prescribed motions (`[[boundary.move]]`), each moving all three coordinates of the
    /// nodes it selects.
    #[serde(rename = "move", skip_serializing_if = "Vec::is_empty")]
    pub moves: Vec<MoveSpec>,
}

/// `[[boundary.move]]`: the nodes `select` picks follow a rigid motion of time, scaled by
/// `profile` `s(t)` (default the constant 1), from their initial positions `X` (m):
/// - `translation = [dx, dy, dz]` (m): `x(t) = X + s(t) d`;
/// - `rotation = { axis = [..], point = [..], angle = a }` (axis: any non-zero vector, point
///   in m, default the origin, angle in rad): `x(t) = p + R(s(t) a) (X - p)`, the rotation by
///   `s(t) a` about the axis through `p` (right-handed).
///
/// Exactly one of `translation` and `rotation`. The nodes' three coordinates are fixed
/// (eliminated) DOFs whose values the solvers set; their velocities are the motion's
/// (`s'(t)` from [`Profile::rate`]). A node may be moved by one `[[boundary.move]]` only.
/// A run starts on the motion: the moved nodes' initial positions are `x(0)` and their
/// initial velocities `s'(0)` times the motion's (a dynamic run from the mesh or from
/// `initial.vtu`; `initial.state` keeps the saved state; a static solve ramps from the mesh,
/// profile value `lambda s(static.time)` at load factor `lambda`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoveSpec {
    /// The moved nodes (a selector: the keys of [`FixSelector`] except `axes`).
    pub select: FixSelector,
    /// Translation `d` (m) at profile value 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation: Option<[f64; 3]>,
    /// Rotation at profile value 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<RotationSpec>,
    /// The factor `s(t)` (default the constant 1).
    #[serde(default)]
    pub profile: Profile,
}

/// `rotation = { axis = [0, 1, 0], point = [0, 0, 0], angle = 0.5 }` of a [`MoveSpec`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationSpec {
    /// The axis direction (any non-zero length; normalized).
    pub axis: [f64; 3],
    /// A point (m) on the axis (default the origin).
    #[serde(default)]
    pub point: [f64; 3],
    /// The angle (rad) at profile value 1, right-handed about `axis`.
    pub angle: f64,
}

/// `[[boundary.fix]]`: the nodes in `nodes` (or all nodes) that satisfy every given
/// coordinate bound (an axis-aligned box; one bound is a half space such as `x_max = 0.01`
/// for x <= 0.01 m), each bound relaxed by `tol`; with `near`, only the `count` (default 1)
/// of those nearest to the point `near` (ties by id). Selecting no node is an error.
///
/// The same selector picks nodes for `output.track` and `loads.point_forces` (there
/// without `axes`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FixSelector {
    /// Candidate nodes (0-based); default all nodes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nodes: Option<Vec<usize>>,
    /// x >= x_min (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_min: Option<f64>,
    /// x <= x_max (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_max: Option<f64>,
    /// y >= y_min (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub y_min: Option<f64>,
    /// y <= y_max (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub y_max: Option<f64>,
    /// z >= z_min (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub z_min: Option<f64>,
    /// z <= z_max (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub z_max: Option<f64>,
    /// Keep only the nodes nearest to this point (m), sorted by distance, ties by id.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub near: Option<[f64; 3]>,
    /// How many nodes `near` keeps (>= 1, default 1; all candidates when there are fewer).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub count: Option<usize>,
    /// Which coordinates to fix (default all three).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub axes: Option<Vec<Axis>>,
    /// Tolerance of the bounds (m, >= 0); default 1e-12 x the mesh's bounding-box diagonal.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tol: Option<f64>,
    /// What the edge DOFs ([`crate::dofs`], e.g. the mid-edge normals' rotations of the
    /// `midedge` term) of the edges with both ends selected do: `"free"` (default; a
    /// simply supported edge: the mid-edge normal turns freely, no moment) or `"fixed"`
    /// (held at their initial value 0: the mid-edge normal follows the averaged face normal,
    /// the boundary face's on a boundary edge). `"fixed"` needs a term with edge DOFs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub edge_dofs: Option<EdgeDofs>,
}

/// `edge_dofs = "free" | "fixed"` of a [`FixSelector`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EdgeDofs {
    /// Free (the default).
    Free,
    /// Held at their initial value.
    Fixed,
}

/// A boundary selector that cannot be resolved: the scene key and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct SelectorError {
    /// The dotted scene key (`boundary.fix.0`, `boundary.fix.1.tol`, ...).
    pub key: String,
    /// What is wrong and what was expected.
    pub message: String,
}

fn invalid(key: &str, message: impl Into<String>) -> SelectorError {
    SelectorError { key: key.to_string(), message: message.into() }
}

impl FixSelector {
    /// The nodes (0-based) this selector picks on `mesh`: sorted by id, or by distance to
    /// `near` (ties by id) when it is given. `key` is the selector's dotted scene key, for
    /// errors. Selecting no node is an error; `axes` is not looked at.
    pub fn select(&self, mesh: &TriMesh, key: &str) -> Result<Vec<usize>, SelectorError> {
        let n = mesh.n_nodes();
        let (lo, hi) = mesh.bounding_box();
        let diag = (hi - lo).norm();
        let bounds = [
            (0, false, self.x_min, "x_min"),
            (0, true, self.x_max, "x_max"),
            (1, false, self.y_min, "y_min"),
            (1, true, self.y_max, "y_max"),
            (2, false, self.z_min, "z_min"),
            (2, true, self.z_max, "z_max"),
        ];
        if self.nodes.is_none() && self.near.is_none() && bounds.iter().all(|b| b.2.is_none()) {
            return Err(invalid(
                key,
                "a selector needs `nodes`, `near` or a coordinate bound (x_min, x_max, y_min, ...)",
            ));
        }
        if let Some(p) = self.near
            && p.iter().any(|c| !c.is_finite())
        {
            return Err(invalid(&format!("{key}.near"), format!("{p:?} m is invalid: expected finite numbers")));
        }
        if self.count == Some(0) {
            return Err(invalid(&format!("{key}.count"), "0 is invalid: expected >= 1"));
        }
        if self.count.is_some() && self.near.is_none() {
            return Err(invalid(&format!("{key}.count"), "`count` goes with `near = [x, y, z]`"));
        }
        for (_, _, v, name) in &bounds {
            if let Some(v) = v
                && !v.is_finite()
            {
                return Err(invalid(&format!("{key}.{name}"), format!("{v} m is invalid: expected a finite number")));
            }
        }
        let tol = self.tol.unwrap_or(1e-12 * diag);
        if !(tol.is_finite() && tol >= 0.0) {
            return Err(invalid(&format!("{key}.tol"), format!("{tol} m is invalid: expected a finite value >= 0")));
        }
        let candidates: Vec<usize> = match &self.nodes {
            Some(list) => {
                if let Some(&bad) = list.iter().find(|&&i| i >= n) {
                    return Err(invalid(
                        &format!("{key}.nodes"),
                        format!("node {bad} does not exist: the mesh has {n} nodes (ids 0 to {})", n.saturating_sub(1)),
                    ));
                }
                list.clone()
            }
            None => (0..n).collect(),
        };
        let mut chosen: Vec<usize> = candidates
            .into_iter()
            .filter(|&i| {
                let p = mesh.positions[i];
                bounds.iter().all(|&(axis, upper, v, _)| match v {
                    None => true,
                    Some(v) if upper => p[axis] <= v + tol,
                    Some(v) => p[axis] >= v - tol,
                })
            })
            .collect();
        if let Some(c) = self.near {
            let c = nalgebra::Vector3::from(c);
            let d = |i: usize| (mesh.positions[i] - c).norm();
            chosen.sort_by(|&a, &b| d(a).total_cmp(&d(b)).then(a.cmp(&b)));
            chosen.truncate(self.count.unwrap_or(1));
        }
        if chosen.is_empty() {
            let desc: Vec<String> = bounds
                .iter()
                .filter_map(|&(axis, upper, v, _)| {
                    v.map(|v| format!("{} {} {v}", ["x", "y", "z"][axis], if upper { "<=" } else { ">=" }))
                })
                .collect();
            return Err(invalid(
                key,
                format!(
                    "selector ({}) selects no node; the mesh spans x [{:.6e}, {:.6e}], y [{:.6e}, {:.6e}], z [{:.6e}, {:.6e}] m",
                    if desc.is_empty() { "nodes list".into() } else { desc.join(", ") },
                    lo.x,
                    hi.x,
                    lo.y,
                    hi.y,
                    lo.z,
                    hi.z
                ),
            ));
        }
        Ok(chosen)
    }
}

impl BoundarySpec {
    /// Resolve the selectors on `mesh` into fixed nodes and DOFs (sorted, without repeats);
    /// returns the boundary and the nodes each selector picked. A selector that selects no
    /// node is an error.
    pub fn resolve(&self, mesh: &TriMesh) -> Result<(Boundary, Vec<Vec<usize>>), SelectorError> {
        let spec = self;
        let mut b = Boundary {
            fixed_nodes: spec.fixed_nodes.clone(),
            fixed_dofs: spec.fixed_dofs.clone(),
            fixed_edges: Vec::new(),
        };
        let mut picked = Vec::new();
        for (k, sel) in spec.fix.iter().enumerate() {
            let key = format!("boundary.fix.{k}");
            let chosen = sel.select(mesh, &key)?;
            match &sel.axes {
                None => b.fixed_nodes.extend_from_slice(&chosen),
                Some(axes) if axes.is_empty() => {
                    return Err(invalid(
                        &format!("{key}.axes"),
                        "empty list: give some of \"x\", \"y\", \"z\" or omit it",
                    ));
                }
                Some(axes) => {
                    for &i in &chosen {
                        b.fixed_dofs.extend(axes.iter().map(|a| 3 * i + a.index()));
                    }
                }
            }
            if sel.edge_dofs == Some(EdgeDofs::Fixed) {
                let mut inside = vec![false; mesh.n_nodes()];
                for &i in &chosen {
                    inside[i] = true;
                }
                let before = b.fixed_edges.len();
                for t in &mesh.triangles {
                    for j in 0..3 {
                        let (a, c) = (t[j], t[(j + 1) % 3]);
                        if inside[a] && inside[c] {
                            b.fixed_edges.push([a.min(c), a.max(c)]);
                        }
                    }
                }
                if b.fixed_edges.len() == before {
                    return Err(invalid(
                        &format!("{key}.edge_dofs"),
                        format!("\"fixed\", but no mesh edge has both ends among the {} selected nodes", chosen.len()),
                    ));
                }
            }
            picked.push(chosen);
        }
        b.fixed_edges.sort_unstable();
        b.fixed_edges.dedup();
        b.fixed_nodes.sort_unstable();
        b.fixed_nodes.dedup();
        b.fixed_dofs.sort_unstable();
        b.fixed_dofs.dedup();
        Ok((b, picked))
    }
}

/// Fixed nodes or DOFs that do not fit the mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BoundaryError {
    /// A fixed node that does not exist.
    #[error("fixed node {node} does not exist: the mesh has {n_nodes} nodes (ids 0 to {})", n_nodes.saturating_sub(1))]
    FixedNodeOutOfRange {
        /// The node (0-based).
        node: usize,
        /// Node count.
        n_nodes: usize,
    },
    /// A fixed DOF that does not exist.
    #[error(
        "fixed DOF {dof} does not exist: the model has {n_dofs} DOFs (ids 0 to {}, DOF 3i+c = coordinate c of node i)", n_dofs.saturating_sub(1)
    )]
    FixedDofOutOfRange {
        /// The DOF (0-based).
        dof: usize,
        /// DOF count.
        n_dofs: usize,
    },
    /// Edge DOFs are fixed but no term of the model has any.
    #[error(
        "edge_dofs = \"fixed\" on {edges} edges, but the model has no edge DOFs: only terms such as midedge have them"
    )]
    NoEdgeDofs {
        /// How many edges were to be fixed.
        edges: usize,
    },
    /// A fixed edge that is not an edge of the mesh.
    #[error("fixed edge ({a}, {b}) is not an edge of the mesh")]
    NotAnEdge {
        /// One end (0-based).
        a: usize,
        /// The other end (0-based).
        b: usize,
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
            BoundaryError::NoEdgeDofs { .. } | BoundaryError::NotAnEdge { .. } => "boundary.fix.edge_dofs",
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
    /// Single DOFs fixed, by global DOF index: `3 i + c` (node `i`, coordinate `c` = 0, 1, 2
    /// for x, y, z; 0-based), or an index of another DOF group ([`crate::dofs`]).
    pub fixed_dofs: Vec<usize>,
    /// Edges (node pairs, 0-based) whose edge DOFs (every edge group's) are fixed.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub fixed_edges: Vec<[usize; 2]>,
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
        self.free_mask_over(&crate::dofs::DofLayout::positions(n_nodes, 0), |_| None)
    }

    /// The free-DOF mask over the DOF groups of `layout` (`true` = free): fixed nodes and DOFs
    /// as in [`Boundary::free_mask`], and every edge group's entry of each fixed edge
    /// (`edge_index` gives an edge's index in the mesh's edge list from its sorted ends).
    pub fn free_mask_over(
        &self,
        layout: &crate::dofs::DofLayout,
        edge_index: impl Fn([usize; 2]) -> Option<usize>,
    ) -> Result<Vec<bool>, BoundaryError> {
        let n_nodes = layout.n_position_dofs() / 3;
        let n_dofs = layout.n_dofs();
        let mut free = vec![true; n_dofs];
        if !self.fixed_edges.is_empty() && layout.edge_groups().next().is_none() {
            return Err(BoundaryError::NoEdgeDofs { edges: self.fixed_edges.len() });
        }
        for &[a, b] in &self.fixed_edges {
            let e = edge_index([a.min(b), a.max(b)]).ok_or(BoundaryError::NotAnEdge { a, b })?;
            for g in layout.edge_groups() {
                free[g.dof(e, 0)] = false;
            }
        }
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
