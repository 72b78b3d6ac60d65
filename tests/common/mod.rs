//! Helpers shared by the contact test binaries: the exact triangle-triangle intersection
//! test ([`lamina::testing::triangles_intersect`]: orientation predicates evaluated exactly,
//! touching counts as intersecting) and the centred square sheet they drop.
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
