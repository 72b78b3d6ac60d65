//! Helpers shared by test binaries: the exact triangle-triangle intersection test
//! ([`lamina::testing::triangles_intersect`]: orientation predicates evaluated exactly,
//! touching counts as intersecting), the centred square sheet the contact tests drop, and
//! the x-y mirror of a flat mesh the shell tests bend both ways.
#![allow(dead_code, unused_imports)]

use nalgebra::Vector3;

pub type V = Vector3<f64>;

pub use lamina::testing::triangles_intersect;

/// A square sheet of `n x n` nodes, side `a` (m), centred on (0, 0) at height `z` (m).
pub fn sheet(n: usize, a: f64, z: f64) -> lamina::mesh::TriMesh {
    let mut mesh =
        lamina::mesh::generate::rectangle(n, n, a, a, lamina::mesh::generate::Diagonal::Alternating).unwrap();
    for x in &mut mesh.positions {
        x.x -= 0.5 * a;
        x.y -= 0.5 * a;
        x.z = z;
    }
    mesh
}

/// Swap x and y of a flat mesh (triangles re-ordered to stay counter-clockwise).
pub fn swap_xy(m: &lamina::mesh::TriMesh) -> lamina::mesh::TriMesh {
    let p = m.positions.iter().map(|p| Vector3::new(p.y, p.x, p.z)).collect();
    lamina::mesh::TriMesh::new(p, m.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect()).unwrap()
}
