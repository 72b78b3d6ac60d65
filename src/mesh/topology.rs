//! Unique edges and hinges of a triangle mesh.

use super::{MeshError, TriMesh};
use std::collections::HashMap;

/// A hinge: an interior edge with the two nodes opposite it.
///
/// `nodes = [x0, x1, x2, x3]`: `(x0, x1)` the shared edge, traversed `x0 -> x1` by the
/// first triangle (which contains `x2`) and `x1 -> x0` by the second (which contains `x3`),
/// so that a flat, consistently oriented pair has dihedral angle 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Hinge {
    /// Node indices `[x0, x1, x2, x3]` (0-based).
    pub nodes: [usize; 4],
    /// The first and second triangle.
    pub triangles: [usize; 2],
    /// Index of the shared edge in [`Topology::edges`].
    pub edge: usize,
}

/// Edges and hinges of a mesh, in a deterministic order: edges sorted by their nodes `(a, b)`,
/// hinges in the order of their edges. With a spatially coherent node numbering (the usual
/// one), consecutive stencils are then neighbours in space whatever the order of the triangle
/// list, which keeps the assembly's memory accesses local and lets the parallel assembly's
/// contiguous stencil ranges share few Hessian entries.
#[derive(Clone, Debug, PartialEq)]
pub struct Topology {
    /// Unique edges `[a, b]` with `a < b` (0-based nodes).
    pub edges: Vec<[usize; 2]>,
    /// For each edge, the one or two triangles containing it.
    pub edge_triangles: Vec<Vec<usize>>,
    /// Interior edges as hinges.
    pub hinges: Vec<Hinge>,
}

impl Topology {
    /// Edge -> triangles, checking that no edge has more than two triangles. Keys `(a, b)`
    /// with `a < b`, values in triangle order.
    pub(crate) fn edge_map(mesh: &TriMesh) -> Result<HashMap<(usize, usize), Vec<usize>>, MeshError> {
        let mut map: HashMap<(usize, usize), Vec<usize>> = HashMap::with_capacity(3 * mesh.triangles.len() / 2 + 3);
        for (t, tri) in mesh.triangles.iter().enumerate() {
            for i in 0..3 {
                let (a, b) = (tri[i], tri[(i + 1) % 3]);
                map.entry((a.min(b), a.max(b))).or_default().push(t);
            }
        }
        // Report the non-manifold edge that appears first in triangle order.
        let mut worst: Option<((usize, usize), Vec<usize>)> = None;
        for (k, v) in &map {
            if v.len() > 2 && worst.as_ref().is_none_or(|(wk, wv)| (v[2], *k) < (wv[2], *wk)) {
                worst = Some((*k, v.clone()));
            }
        }
        if let Some(((a, b), triangles)) = worst {
            return Err(MeshError::NonManifoldEdge { a, b, triangles });
        }
        Ok(map)
    }

    /// Edges and hinges of a validated, consistently oriented mesh.
    pub fn new(mesh: &TriMesh) -> Result<Self, MeshError> {
        let map = Self::edge_map(mesh)?;
        let mut keys: Vec<(usize, usize)> = map.keys().copied().collect();
        keys.sort_unstable();
        let edges: Vec<[usize; 2]> = keys.iter().map(|&(a, b)| [a, b]).collect();
        let edge_triangles: Vec<Vec<usize>> = keys.iter().map(|k| map[k].clone()).collect();
        let mut hinges = Vec::new();
        for (e, tris) in edge_triangles.iter().enumerate() {
            if tris.len() != 2 {
                continue;
            }
            let [a, b] = edges[e];
            let (t0, t1) = (tris[0], tris[1]);
            let (ta, tb) = (&mesh.triangles[t0], &mesh.triangles[t1]);
            let traverses = |t: &[usize; 3], p: usize, q: usize| (0..3).any(|i| t[i] == p && t[(i + 1) % 3] == q);
            let (x0, x1) = if traverses(ta, a, b) { (a, b) } else { (b, a) };
            if !traverses(tb, x1, x0) {
                return Err(MeshError::InconsistentOrientation { a: t0, b: t1, n0: a, n1: b });
            }
            let opposite = |t: &[usize; 3]| t.iter().copied().find(|&v| v != a && v != b).unwrap_or(a);
            hinges.push(Hinge { nodes: [x0, x1, opposite(ta), opposite(tb)], triangles: [t0, t1], edge: e });
        }
        Ok(Self { edges, edge_triangles, hinges })
    }

    /// Edges with a single triangle.
    pub fn boundary_edges(&self) -> impl Iterator<Item = [usize; 2]> + '_ {
        self.edges.iter().zip(&self.edge_triangles).filter(|(_, t)| t.len() == 1).map(|(e, _)| *e)
    }

    /// For each node, whether it lies on a boundary edge.
    pub fn boundary_nodes(&self, n_nodes: usize) -> Vec<bool> {
        let mut on = vec![false; n_nodes];
        for [a, b] in self.boundary_edges() {
            on[a] = true;
            on[b] = true;
        }
        on
    }

    /// Number of closed boundary loops (connected components of the boundary edge graph).
    pub fn boundary_loops(&self, n_nodes: usize) -> usize {
        let mut parent: Vec<usize> = (0..n_nodes).collect();
        fn find(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let mut nodes = Vec::new();
        for [a, b] in self.boundary_edges() {
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            parent[ra] = rb;
            nodes.push(a);
        }
        let mut roots: Vec<usize> = nodes.into_iter().map(|n| find(&mut parent, n)).collect();
        roots.sort_unstable();
        roots.dedup();
        roots.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_course_four_node_plate_has_five_edges_and_one_hinge() {
        let m = crate::mesh::generate::four_node();
        let t = Topology::new(&m).unwrap();
        assert_eq!(t.edges, vec![[0, 1], [0, 2], [0, 3], [1, 2], [1, 3]]);
        assert_eq!(t.hinges.len(), 1);
        assert_eq!(t.hinges[0].nodes, [0, 1, 2, 3]);
        assert_eq!(t.boundary_loops(4), 1);
    }
}
