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

/// The closest point of the triangle `t` to `p` (Ericson, Real-Time Collision Detection,
/// 5.1.5: Voronoi regions of the vertices, edges and face).
pub fn closest_on_triangle(p: V, [a, b, c]: [V; 3]) -> V {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// The smallest distance (m) of the sheet's triangles at `q` from the point `c`.
pub fn triangle_distance(q: &[f64], triangles: &[[usize; 3]], c: V) -> f64 {
    let x = |n: usize| V::new(q[3 * n], q[3 * n + 1], q[3 * n + 2]);
    triangles.iter().map(|t| (closest_on_triangle(c, t.map(x)) - c).norm()).fold(f64::INFINITY, f64::min)
}
