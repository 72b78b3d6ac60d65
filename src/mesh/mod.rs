//! Triangle meshes: node positions, triangles, validation, and the derived topology
//! (unique edges and hinges) the energies are built on.
//!
//! Conventions: nodes and triangles are 0-based; a triangle `[a, b, c]` is oriented
//! counter-clockwise about its normal `(x_b - x_a) x (x_c - x_a)`.

pub mod generate;
pub mod source;
mod topology;

pub use topology::{Hinge, Topology};

use nalgebra::Vector3;

/// A triangle mesh: node positions (m) and triangles (0-based node index triples).
#[derive(Clone, Debug, PartialEq)]
pub struct TriMesh {
    /// Node positions (m).
    pub positions: Vec<Vector3<f64>>,
    /// Triangles, each three distinct node indices (0-based), counter-clockwise.
    pub triangles: Vec<[usize; 3]>,
}

/// Problems with a mesh; every variant names the offending element (0-based indices).
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum MeshError {
    /// No nodes or no triangles.
    #[error("mesh is empty: {nodes} nodes, {triangles} triangles (need at least 3 nodes and 1 triangle)")]
    Empty {
        /// Node count.
        nodes: usize,
        /// Triangle count.
        triangles: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("node {node}: coordinate {axis} is {value}, expected a finite number (m)")]
    NonFiniteCoordinate {
        /// Node index.
        node: usize,
        /// "x", "y" or "z".
        axis: char,
        /// The value.
        value: f64,
    },
    /// A triangle refers to a node that does not exist.
    #[error("triangle {triangle} refers to node {node}, but the mesh has {n_nodes} nodes (ids 0 to {})", n_nodes.saturating_sub(1))]
    NodeOutOfRange {
        /// Triangle index.
        triangle: usize,
        /// The node index.
        node: usize,
        /// Node count.
        n_nodes: usize,
    },
    /// A triangle names the same node twice.
    #[error("triangle {triangle} = {nodes:?} repeats a node")]
    RepeatedNode {
        /// Triangle index.
        triangle: usize,
        /// Its nodes.
        nodes: [usize; 3],
    },
    /// A triangle of (near) zero area.
    #[error("triangle {triangle} = {nodes:?} is degenerate: area {area:e} m^2 (collinear nodes)")]
    Degenerate {
        /// Triangle index.
        triangle: usize,
        /// Its nodes.
        nodes: [usize; 3],
        /// Its area (m^2).
        area: f64,
    },
    /// An edge shared by more than two triangles.
    #[error("edge ({a}, {b}) is non-manifold: shared by triangles {triangles:?} (at most 2 allowed)")]
    NonManifoldEdge {
        /// First node.
        a: usize,
        /// Second node.
        b: usize,
        /// The triangles sharing it.
        triangles: Vec<usize>,
    },
    /// The same triangle (same node set) appears twice.
    #[error("triangles {first} and {second} have the same nodes {nodes:?}")]
    DuplicateTriangle {
        /// First occurrence.
        first: usize,
        /// Second occurrence.
        second: usize,
        /// The nodes.
        nodes: [usize; 3],
    },
    /// The surface cannot be oriented consistently (a Moebius-like band).
    #[error("mesh is not orientable: triangles {a} and {b} cannot be oriented consistently across edge ({n0}, {n1})")]
    NonOrientable {
        /// One triangle.
        a: usize,
        /// The other.
        b: usize,
        /// Edge node.
        n0: usize,
        /// Edge node.
        n1: usize,
    },
    /// Two triangles traverse their shared edge in the same direction.
    #[error(
        "triangles {a} and {b} are oriented inconsistently across edge ({n0}, {n1}); call orient_consistently (the CLI does, and says so)"
    )]
    InconsistentOrientation {
        /// One triangle.
        a: usize,
        /// The other.
        b: usize,
        /// Edge node.
        n0: usize,
        /// Edge node.
        n1: usize,
    },
    /// Generator parameters out of range.
    #[error("mesh generator: {0}")]
    Generator(String),
}

impl MeshError {
    /// The same error with every node and triangle number counted from 1 (as a mesh file
    /// numbers its nodes; triangle k is the k-th triangle read), for messages about a file.
    pub fn one_based(self) -> Self {
        use MeshError::*;
        let p = |n: [usize; 3]| n.map(|i| i + 1);
        match self {
            NonFiniteCoordinate { node, axis, value } => NonFiniteCoordinate { node: node + 1, axis, value },
            NodeOutOfRange { triangle, node, n_nodes } => {
                NodeOutOfRange { triangle: triangle + 1, node: node + 1, n_nodes }
            }
            RepeatedNode { triangle, nodes } => RepeatedNode { triangle: triangle + 1, nodes: p(nodes) },
            Degenerate { triangle, nodes, area } => Degenerate { triangle: triangle + 1, nodes: p(nodes), area },
            NonManifoldEdge { a, b, triangles } => {
                NonManifoldEdge { a: a + 1, b: b + 1, triangles: triangles.into_iter().map(|t| t + 1).collect() }
            }
            DuplicateTriangle { first, second, nodes } => {
                DuplicateTriangle { first: first + 1, second: second + 1, nodes: p(nodes) }
            }
            NonOrientable { a, b, n0, n1 } => NonOrientable { a: a + 1, b: b + 1, n0: n0 + 1, n1: n1 + 1 },
            InconsistentOrientation { a, b, n0, n1 } => {
                InconsistentOrientation { a: a + 1, b: b + 1, n0: n0 + 1, n1: n1 + 1 }
            }
            e @ (Empty { .. } | Generator(_)) => e,
        }
    }
}

impl TriMesh {
    /// A mesh from positions (m) and triangles, validated: every node index in range, no
    /// repeated node, finite coordinates, no zero-area triangle (area below `1e-12` times the
    /// squared longest edge), no duplicate triangle, no edge in more than two triangles.
    /// Orientation is checked (and repaired) by [`TriMesh::orient_consistently`].
    pub fn new(positions: Vec<Vector3<f64>>, triangles: Vec<[usize; 3]>) -> Result<Self, MeshError> {
        let mesh = Self { positions, triangles };
        mesh.validate()?;
        Ok(mesh)
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.positions.len()
    }

    /// Number of DOFs, 3 per node.
    pub fn n_dofs(&self) -> usize {
        3 * self.positions.len()
    }

    /// The positions as a flat DOF vector `q` (m), `q[3i + c]` = coordinate `c` of node `i`.
    pub fn dofs(&self) -> Vec<f64> {
        self.positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect()
    }

    /// The axis-aligned bounding box `(min, max)` of the nodes (m); both zero for a mesh
    /// without nodes.
    pub fn bounding_box(&self) -> (Vector3<f64>, Vector3<f64>) {
        let first = self.positions.first().copied().unwrap_or_else(Vector3::zeros);
        self.positions.iter().fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p)))
    }

    /// Area (m^2) of triangle `t`.
    pub fn triangle_area(&self, t: usize) -> f64 {
        let [a, b, c] = self.triangles[t];
        let p = &self.positions;
        0.5 * (p[b] - p[a]).cross(&(p[c] - p[a])).norm()
    }

    /// Check the mesh (see [`TriMesh::new`]).
    pub fn validate(&self) -> Result<(), MeshError> {
        let n = self.positions.len();
        if n < 3 || self.triangles.is_empty() {
            return Err(MeshError::Empty { nodes: n, triangles: self.triangles.len() });
        }
        for (i, p) in self.positions.iter().enumerate() {
            for (axis, v) in ['x', 'y', 'z'].into_iter().zip(p.iter()) {
                if !v.is_finite() {
                    return Err(MeshError::NonFiniteCoordinate { node: i, axis, value: *v });
                }
            }
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            for &v in tri {
                if v >= n {
                    return Err(MeshError::NodeOutOfRange { triangle: t, node: v, n_nodes: n });
                }
            }
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                return Err(MeshError::RepeatedNode { triangle: t, nodes: *tri });
            }
            let p = &self.positions;
            let (a, b, c) = (p[tri[0]], p[tri[1]], p[tri[2]]);
            let longest = (b - a).norm_squared().max((c - b).norm_squared()).max((a - c).norm_squared());
            let area = 0.5 * (b - a).cross(&(c - a)).norm();
            if area.partial_cmp(&(1e-12 * longest)) != Some(std::cmp::Ordering::Greater) {
                return Err(MeshError::Degenerate { triangle: t, nodes: *tri, area });
            }
        }
        let mut seen = std::collections::HashMap::with_capacity(self.triangles.len());
        for (t, tri) in self.triangles.iter().enumerate() {
            let mut key = *tri;
            key.sort_unstable();
            if let Some(&first) = seen.get(&key) {
                return Err(MeshError::DuplicateTriangle { first, second: t, nodes: *tri });
            }
            seen.insert(key, t);
        }
        Topology::edge_map(self).map(|_| ())
    }

    /// Flip triangles so that every pair sharing an edge is consistently oriented (the shared
    /// edge runs in opposite directions in the two), keeping the first triangle of each
    /// connected piece as it is. Returns the indices of the flipped triangles (empty if the
    /// mesh was already consistent), or [`MeshError::NonOrientable`].
    pub fn orient_consistently(&mut self) -> Result<Vec<usize>, MeshError> {
        let edges = Topology::edge_map(self)?;
        let nt = self.triangles.len();
        // Adjacency: for each triangle, neighbours across each edge.
        let mut state = vec![0i8; nt]; // 0 unvisited, 1 keep, -1 flip
        let mut flipped = Vec::new();
        let directed = |tri: &[usize; 3], a: usize, b: usize, flip: bool| -> bool {
            // true if the triangle (as it will be after `flip`) traverses a -> b
            let fwd = (0..3).any(|i| tri[i] == a && tri[(i + 1) % 3] == b);
            fwd != flip
        };
        let mut neighbours: Vec<Vec<(usize, usize, usize)>> = vec![Vec::new(); nt];
        for (&(a, b), tris) in &edges {
            if tris.len() == 2 {
                neighbours[tris[0]].push((tris[1], a, b));
                neighbours[tris[1]].push((tris[0], a, b));
            }
        }
        for start in 0..nt {
            if state[start] != 0 {
                continue;
            }
            state[start] = 1;
            let mut stack = vec![start];
            while let Some(t) = stack.pop() {
                let tf = state[t] == -1;
                for &(u, a, b) in &neighbours[t] {
                    let want_flip = directed(&self.triangles[u], a, b, false) == directed(&self.triangles[t], a, b, tf);
                    let s = if want_flip { -1 } else { 1 };
                    if state[u] == 0 {
                        state[u] = s;
                        stack.push(u);
                    } else if state[u] != s {
                        return Err(MeshError::NonOrientable { a: t, b: u, n0: a, n1: b });
                    }
                }
            }
        }
        for (t, s) in state.iter().enumerate() {
            if *s == -1 {
                self.triangles[t].swap(1, 2);
                flipped.push(t);
            }
        }
        Ok(flipped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> (Vec<Vector3<f64>>, Vec<[usize; 3]>) {
        let p = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(1.0, 1.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
        ];
        (p, vec![[0, 1, 2], [0, 2, 3]])
    }

    #[test]
    fn each_bad_input_names_the_element() {
        let (p, _) = square();
        let e = TriMesh::new(p.clone(), vec![[0, 1, 7]]).unwrap_err();
        assert_eq!(e, MeshError::NodeOutOfRange { triangle: 0, node: 7, n_nodes: 4 });
        let e = TriMesh::new(p.clone(), vec![[0, 1, 2], [2, 2, 3]]).unwrap_err();
        assert_eq!(e, MeshError::RepeatedNode { triangle: 1, nodes: [2, 2, 3] });
        let mut q = p.clone();
        q[3] = Vector3::new(2.0, 0.0, 0.0);
        let e = TriMesh::new(q, vec![[0, 1, 3]]).unwrap_err();
        assert!(matches!(e, MeshError::Degenerate { triangle: 0, .. }), "{e}");
        let mut q = p.clone();
        q[2].y = f64::NAN;
        let e = TriMesh::new(q, vec![[0, 1, 2]]).unwrap_err();
        assert!(matches!(e, MeshError::NonFiniteCoordinate { node: 2, axis: 'y', .. }));
        // Three triangles on edge (0, 2).
        let mut q = p.clone();
        q.push(Vector3::new(0.5, 0.5, 1.0));
        let e = TriMesh::new(q, vec![[0, 1, 2], [0, 2, 3], [0, 2, 4]]).unwrap_err();
        assert_eq!(e, MeshError::NonManifoldEdge { a: 0, b: 2, triangles: vec![0, 1, 2] });
        assert!(e.to_string().contains("edge (0, 2)"));
    }

    #[test]
    fn inconsistent_orientation_is_repaired_and_reported() {
        let (p, _) = square();
        let mut m = TriMesh::new(p, vec![[0, 1, 2], [0, 3, 2]]).unwrap();
        let flipped = m.orient_consistently().unwrap();
        assert_eq!(flipped, vec![1]);
        assert_eq!(m.triangles[1], [0, 2, 3]);
        assert!(m.orient_consistently().unwrap().is_empty());
    }
}
