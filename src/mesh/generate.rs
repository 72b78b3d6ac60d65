//! Mesh generators for tests, examples and scenes. All lengths in m; meshes lie in the
//! z = 0 plane, counter-clockwise about +z, unless mapped by [`bend_onto_cylinder`] or
//! [`bend_onto_sphere`].

use super::{MeshError, TriMesh};
use nalgebra::Vector3;

/// How each rectangular cell of [`rectangle`] is split into two right triangles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Diagonal {
    /// Every cell split along the same diagonal (lower-left to upper-right): anisotropic.
    #[default]
    Parallel,
    /// Diagonal direction alternating from column to column.
    Alternating,
    /// Diagonal direction alternating in a checkerboard ("union jack" around every other node).
    UnionJack,
}

/// A rectangle `[0, lx] x [0, ly]` with `nx x ny` nodes (node `(i, j)` has index `j nx + i`),
/// each cell split into two triangles by `diagonal`.
pub fn rectangle(nx: usize, ny: usize, lx: f64, ly: f64, diagonal: Diagonal) -> Result<TriMesh, MeshError> {
    if nx < 2 || ny < 2 {
        return Err(MeshError::Generator(format!("rectangle needs at least 2 x 2 nodes, got {nx} x {ny}")));
    }
    if !(lx > 0.0 && ly > 0.0 && lx.is_finite() && ly.is_finite()) {
        return Err(MeshError::Generator(format!("rectangle size must be positive and finite, got {lx} x {ly} m")));
    }
    let mut positions = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            positions.push(Vector3::new(lx * i as f64 / (nx - 1) as f64, ly * j as f64 / (ny - 1) as f64, 0.0));
        }
    }
    let id = |i: usize, j: usize| j * nx + i;
    let mut triangles = Vec::with_capacity(2 * (nx - 1) * (ny - 1));
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            let rising = match diagonal {
                Diagonal::Parallel => true,
                Diagonal::Alternating => i % 2 == 0,
                Diagonal::UnionJack => (i + j) % 2 == 0,
            };
            if rising {
                triangles.push([a, b, c]);
                triangles.push([a, c, d]);
            } else {
                triangles.push([a, b, d]);
                triangles.push([b, c, d]);
            }
        }
    }
    TriMesh::new(positions, triangles)
}

/// A strip `[0, length] x [0, width]` of near-equilateral triangles with edge about `edge`.
///
/// Rows of nodes run along x: `round(width / (edge sqrt(3)/2))` row spacings across (at
/// least one) and `round(length / edge)` cells along; every other row is offset by half a cell and
/// closed by a node at each end, so the short ends are straight (with half-cell right
/// triangles there, as in DisMech's strip meshes). Node ids run row by row from y = 0.
pub fn equilateral_strip(length: f64, width: f64, edge: f64) -> Result<TriMesh, MeshError> {
    if !(length > 0.0 && width > 0.0 && edge > 0.0 && length.is_finite() && width.is_finite()) {
        return Err(MeshError::Generator(format!(
            "equilateral strip needs positive length, width and edge, got {length}, {width}, {edge} m"
        )));
    }
    let nx = ((length / edge).round() as usize).max(1);
    let ny = ((width / (edge * 3f64.sqrt() / 2.0)).round() as usize).max(1);
    if nx * ny > 50_000_000 {
        return Err(MeshError::Generator(format!("equilateral strip of {nx} x {ny} cells is too large")));
    }
    let ax = length / nx as f64;
    let dy = width / ny as f64;
    let mut positions = Vec::new();
    let mut rows: Vec<Vec<usize>> = Vec::with_capacity(ny + 1);
    for j in 0..=ny {
        let y = dy * j as f64;
        let mut row = Vec::new();
        let xs: Vec<f64> = if j % 2 == 0 {
            (0..=nx).map(|i| ax * i as f64).collect()
        } else {
            std::iter::once(0.0).chain((0..nx).map(|i| ax * (i as f64 + 0.5))).chain(std::iter::once(length)).collect()
        };
        for x in xs {
            row.push(positions.len());
            positions.push(Vector3::new(x, y, 0.0));
        }
        rows.push(row);
    }
    let mut triangles = Vec::new();
    for j in 0..ny {
        zip_rows(&positions, &rows[j], &rows[j + 1], &mut triangles);
    }
    TriMesh::new(positions, triangles)
}

/// Triangulate between a lower and an upper row of nodes (both sorted by x), counter-clockwise.
fn zip_rows(p: &[Vector3<f64>], lower: &[usize], upper: &[usize], out: &mut Vec<[usize; 3]>) {
    let (mut i, mut j) = (0, 0);
    while i + 1 < lower.len() || j + 1 < upper.len() {
        let advance_lower = if i + 1 >= lower.len() {
            false
        } else if j + 1 >= upper.len() {
            true
        } else {
            p[lower[i + 1]].x <= p[upper[j + 1]].x
        };
        if advance_lower {
            out.push([lower[i], lower[i + 1], upper[j]]);
            i += 1;
        } else {
            out.push([lower[i], upper[j + 1], upper[j]]);
            j += 1;
        }
    }
}

/// The seed's 4-node plate (two triangles sharing the edge 0-1): nodes (0, 0, 0),
/// (0.01, 0, 0), (0.005, 0.01, 0), (0.005, -0.01, 0) m; triangles `[0, 1, 2]`, `[1, 0, 3]`.
pub fn four_node() -> TriMesh {
    let p = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(0.01, 0.0, 0.0),
        Vector3::new(0.005, 0.01, 0.0),
        Vector3::new(0.005, -0.01, 0.0),
    ];
    TriMesh { positions: p, triangles: vec![[0, 1, 2], [1, 0, 3]] }
}

/// Roll a mesh in the z = 0 plane onto a cylinder of radius `radius` (m) with axis along x:
/// `(x, y, 0) -> (x, R sin(y / R), R (1 - cos(y / R)))`; arc lengths in y are preserved.
pub fn bend_onto_cylinder(mesh: &TriMesh, radius: f64) -> Result<TriMesh, MeshError> {
    if !(radius > 0.0 && radius.is_finite()) {
        return Err(MeshError::Generator(format!("cylinder radius must be positive, got {radius} m")));
    }
    let positions = mesh
        .positions
        .iter()
        .map(|p| {
            let phi = p.y / radius;
            Vector3::new(p.x, radius * phi.sin(), radius * (1.0 - phi.cos()))
        })
        .collect();
    TriMesh::new(positions, mesh.triangles.clone())
}

/// Lift a mesh in the z = 0 plane onto a sphere of radius `radius` (m) touching the plane at
/// `center` (x, y): a point at distance `r` from `center` goes to polar angle `r / R` (arc
/// length preserved along meridians), the cap bulging towards +z... (concave side up).
pub fn bend_onto_sphere(mesh: &TriMesh, radius: f64, center: [f64; 2]) -> Result<TriMesh, MeshError> {
    if !(radius > 0.0 && radius.is_finite()) {
        return Err(MeshError::Generator(format!("sphere radius must be positive, got {radius} m")));
    }
    let positions = mesh
        .positions
        .iter()
        .map(|p| {
            let (dx, dy) = (p.x - center[0], p.y - center[1]);
            let r = (dx * dx + dy * dy).sqrt();
            let phi = r / radius;
            let s = if r > 0.0 { radius * phi.sin() / r } else { 1.0 };
            Vector3::new(center[0] + dx * s, center[1] + dy * s, radius * (1.0 - phi.cos()))
        })
        .collect();
    TriMesh::new(positions, mesh.triangles.clone())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Topology;

    #[test]
    fn rectangle_counts_for_every_diagonal() {
        for d in [Diagonal::Parallel, Diagonal::Alternating, Diagonal::UnionJack] {
            let m = rectangle(4, 3, 0.3, 0.2, d).unwrap();
            assert_eq!(m.n_nodes(), 12);
            assert_eq!(m.triangles.len(), 12);
            let t = Topology::new(&m).unwrap();
            // Edges: 3*2 horizontal... E = V + F - 1 for a disk: 12 + 12 - 1 = 23.
            assert_eq!(t.edges.len(), 23);
            assert_eq!(t.hinges.len(), 23 - 10);
            let area: f64 = (0..m.triangles.len()).map(|i| m.triangle_area(i)).sum();
            assert!((area - 0.06).abs() < 1e-14);
        }
    }

    #[test]
    fn equilateral_strip_is_consistent_and_covers_the_rectangle() {
        let m = equilateral_strip(0.1, 0.02, 0.0025).unwrap();
        let t = Topology::new(&m).unwrap();
        assert!(!t.hinges.is_empty());
        let area: f64 = (0..m.triangles.len()).map(|i| m.triangle_area(i)).sum();
        assert!((area - 0.1 * 0.02).abs() < 1e-15, "area {area}");
        // Interior edges are within 2 % of the requested length.
        let lens: Vec<f64> = t.edges.iter().map(|[a, b]| (m.positions[*a] - m.positions[*b]).norm()).collect();
        let near = lens.iter().filter(|l| (*l / 0.0025 - 1.0).abs() < 0.02).count();
        assert!(near as f64 > 0.9 * lens.len() as f64, "{near} of {}", lens.len());
        // Every triangle is counter-clockwise about +z.
        for tri in &m.triangles {
            let p = &m.positions;
            assert!((p[tri[1]] - p[tri[0]]).cross(&(p[tri[2]] - p[tri[0]])).z > 0.0);
        }
    }
}
