//! The model's unknowns as DOF groups: what each entry of the global vector `q` is.
//!
//! The first group is always the node positions, 3 per node (`q[3i + c]` is coordinate
//! `c` of node `i`, m). Further groups follow in the order the terms asked for them, each a
//! contiguous block: one scalar per mesh edge (the mid-edge normals' rotations of the
//! `midedge` bending term, rad), and later others (a rod's twist per edge). A term asks for a
//! group while it is built ([`crate::energy::TermContext::edge_dofs`]); terms that ask for
//! the same group by name share it.
//!
//! Groups other than the positions carry no mass: the steppers treat them as massless
//! (their equations are equilibrium equations at every step), their initial values are
//! 0, and the boundary decides which of them are fixed ([`crate::bc::FixSelector::edge_dofs`]).

use serde::Serialize;

/// What a group's entries belong to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DofCarrier {
    /// One entry per component per node.
    Node,
    /// One entry per component per mesh edge (in [`crate::mesh::Topology::edges`] order).
    Edge,
}

/// One contiguous block of the global DOF vector.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DofGroup {
    /// Its name (`position`, `edge_rotation`, ...), used in outputs.
    pub name: String,
    /// What its entries belong to.
    pub carrier: DofCarrier,
    /// Entries per node or edge (3 for positions, 1 for an edge scalar).
    pub per_item: usize,
    /// Number of nodes or edges.
    pub items: usize,
    /// Index of its first entry in `q`.
    pub offset: usize,
    /// The unit of its entries (`m`, `rad`).
    pub unit: &'static str,
}

impl DofGroup {
    /// Number of entries.
    pub fn len(&self) -> usize {
        self.per_item * self.items
    }
    /// True if the group has no entry.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The global index of component `c` of item `i`.
    pub fn dof(&self, i: usize, c: usize) -> usize {
        self.offset + self.per_item * i + c
    }
    /// The global index range of the group.
    pub fn range(&self) -> std::ops::Range<usize> {
        self.offset..self.offset + self.len()
    }
}

/// The DOF groups of a model, positions first (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DofLayout {
    groups: Vec<DofGroup>,
    n_edges: usize,
}

/// The name of the position group.
pub const POSITION: &str = "position";

impl DofLayout {
    /// Positions only: `3 n_nodes` DOFs; `n_edges` mesh edges for edge groups added later.
    pub fn positions(n_nodes: usize, n_edges: usize) -> Self {
        let pos = DofGroup {
            name: POSITION.into(),
            carrier: DofCarrier::Node,
            per_item: 3,
            items: n_nodes,
            offset: 0,
            unit: "m",
        };
        Self { groups: vec![pos], n_edges }
    }

    /// The offset of the one-scalar-per-edge group `name` (unit `unit`), added after the
    /// existing groups unless a group of that name exists already (then shared).
    pub fn edge_scalars(&mut self, name: &str, unit: &'static str) -> usize {
        if let Some(g) = self.group(name) {
            return g.offset;
        }
        let offset = self.n_dofs();
        self.groups.push(DofGroup {
            name: name.to_string(),
            carrier: DofCarrier::Edge,
            per_item: 1,
            items: self.n_edges,
            offset,
            unit,
        });
        offset
    }

    /// Every group, positions first.
    pub fn groups(&self) -> &[DofGroup] {
        &self.groups
    }
    /// The group named `name`.
    pub fn group(&self, name: &str) -> Option<&DofGroup> {
        self.groups.iter().find(|g| g.name == name)
    }
    /// The groups carried by edges.
    pub fn edge_groups(&self) -> impl Iterator<Item = &DofGroup> {
        self.groups.iter().filter(|g| g.carrier == DofCarrier::Edge)
    }
    /// Total number of DOFs.
    pub fn n_dofs(&self) -> usize {
        self.groups.iter().map(DofGroup::len).sum()
    }
    /// Number of position DOFs (3 per node): the node block `q[..n_position_dofs()]`.
    pub fn n_position_dofs(&self) -> usize {
        self.groups[0].len()
    }
    /// True if there are DOFs other than positions.
    pub fn has_extra(&self) -> bool {
        self.groups.len() > 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_groups_follow_the_positions_and_are_shared_by_name() {
        let mut l = DofLayout::positions(4, 5);
        assert_eq!((l.n_dofs(), l.n_position_dofs(), l.has_extra()), (12, 12, false));
        assert_eq!(l.edge_scalars("edge_rotation", "rad"), 12);
        assert_eq!(l.edge_scalars("edge_rotation", "rad"), 12);
        assert_eq!(l.edge_scalars("twist", "rad"), 17);
        assert_eq!(l.n_dofs(), 22);
        let g = l.group("twist").unwrap();
        assert_eq!((g.dof(2, 0), g.range()), (19, 17..22));
        assert_eq!(l.edge_groups().count(), 2);
    }
}
