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
///
/// The triangles depend on the cell counts only, never on rounded coordinates (between two
/// rows, each quad is closed by its shorter diagonal, compared in integer half cells): the
/// same strip in other units has the same triangle list, and the two short ends mirror each
/// other (x -> `length - x` maps the triangle set onto itself).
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
    // Per row: node ids and their x in half cells (integers: even rows 0, 2, ..., 2 nx; odd
    // rows 0, 1, 3, ..., 2 nx - 1, 2 nx).
    let mut rows: Vec<(Vec<usize>, Vec<usize>)> = Vec::with_capacity(ny + 1);
    for j in 0..=ny {
        let y = dy * j as f64;
        let half: Vec<usize> = if j % 2 == 0 {
            (0..=nx).map(|i| 2 * i).collect()
        } else {
            std::iter::once(0).chain((0..nx).map(|i| 2 * i + 1)).chain(std::iter::once(2 * nx)).collect()
        };
        let mut ids = Vec::with_capacity(half.len());
        for &k in &half {
            ids.push(positions.len());
            let x = if k == 2 * nx { length } else { ax * k as f64 / 2.0 };
            positions.push(Vector3::new(x, y, 0.0));
        }
        rows.push((ids, half));
    }
    let mut triangles = Vec::new();
    for j in 0..ny {
        zip_rows(&rows[j], &rows[j + 1], &mut triangles);
    }
    TriMesh::new(positions, triangles)
}

/// Triangulate between a lower and an upper row of nodes, each given as (node ids, x in
/// half cells), both sorted by x, counter-clockwise. Sweeping along x, the quad of the two
/// current nodes and their successors is closed by its shorter diagonal (the rows are one
/// row spacing apart, so that is the one with the smaller x offset), compared in integers:
/// at the right end, where both rows' last nodes lie at x = `length`, this gives the mirror
/// image of the left end.
fn zip_rows(lower: &(Vec<usize>, Vec<usize>), upper: &(Vec<usize>, Vec<usize>), out: &mut Vec<[usize; 3]>) {
    let ((lo, xl), (up, xu)) = (lower, upper);
    let (mut i, mut j) = (0, 0);
    while i + 1 < lo.len() || j + 1 < up.len() {
        let advance_lower = if i + 1 >= lo.len() {
            false
        } else if j + 1 >= up.len() {
            true
        } else {
            // Advancing the lower row adds the diagonal (i + 1, j), the upper row (i, j + 1).
            xl[i + 1].abs_diff(xu[j]) <= xu[j + 1].abs_diff(xl[i])
        };
        if advance_lower {
            out.push([lo[i], lo[i + 1], up[j]]);
            i += 1;
        } else {
            out.push([lo[i], up[j + 1], up[j]]);
            j += 1;
        }
    }
}

/// The equilateral lattice with zig-zag short ends (no closing half cells): `rows + 1` rows
/// of `m` nodes in the plane z = 0, spacing `l` (m) along x and `sqrt(3)/2 l` across, odd rows
/// shifted by `l/2`; node `(j, i)` (row j, column i) is `j m + i`. Every triangle is
/// equilateral with edge `l` (the lattice the hinge terms' constants are derived on).
pub fn zigzag_lattice(m: usize, rows: usize, l: f64) -> Result<TriMesh, MeshError> {
    if m < 2 || rows < 1 || !(l.is_finite() && l > 0.0) {
        return Err(MeshError::Generator(format!(
            "zigzag lattice needs at least 2 nodes per row, 1 row of cells and a finite edge > 0, got {m}, {rows}, {l} m"
        )));
    }
    let s = 3f64.sqrt() / 2.0 * l;
    let mut p = Vec::with_capacity((rows + 1) * m);
    for j in 0..=rows {
        for i in 0..m {
            p.push(Vector3::new((i as f64 + 0.5 * (j % 2) as f64) * l, j as f64 * s, 0.0));
        }
    }
    let id = |j: usize, i: usize| j * m + i;
    let mut t = Vec::with_capacity(2 * rows * (m - 1));
    for j in 0..rows {
        for i in 0..m - 1 {
            if j % 2 == 0 {
                t.push([id(j, i), id(j, i + 1), id(j + 1, i)]);
                t.push([id(j, i + 1), id(j + 1, i + 1), id(j + 1, i)]);
            } else {
                t.push([id(j, i), id(j + 1, i + 1), id(j + 1, i)]);
                t.push([id(j, i), id(j, i + 1), id(j + 1, i + 1)]);
            }
        }
    }
    TriMesh::new(p, t)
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

/// A geodesic sphere of radius `radius` (m) centred at the origin: the icosahedron with a
/// vertex on each pole (0, 0, +-R), each triangle split `subdivisions` times into four
/// (edge midpoints pushed out onto the sphere). `10 4^n + 2` nodes, `20 4^n` triangles, every
/// node on the sphere, triangles counter-clockwise seen from outside (outward normals). A
/// closed surface: its topology has no boundary edge.
pub fn icosphere(radius: f64, subdivisions: u32) -> Result<TriMesh, MeshError> {
    if !(radius > 0.0 && radius.is_finite()) {
        return Err(MeshError::Generator(format!("icosphere radius must be positive and finite, got {radius} m")));
    }
    if subdivisions > 7 {
        return Err(MeshError::Generator(format!("icosphere subdivisions must be at most 7, got {subdivisions}")));
    }
    use std::f64::consts::PI;
    let (z, r) = (1.0 / 5f64.sqrt(), 2.0 / 5f64.sqrt());
    let mut p: Vec<Vector3<f64>> = vec![Vector3::z(), -Vector3::z()];
    for k in 0..5 {
        let a = 2.0 * PI * k as f64 / 5.0;
        p.push(Vector3::new(r * a.cos(), r * a.sin(), z));
    }
    for k in 0..5 {
        let a = 2.0 * PI * k as f64 / 5.0 + PI / 5.0;
        p.push(Vector3::new(r * a.cos(), r * a.sin(), -z));
    }
    let (up, lo) = (|k: usize| 2 + k % 5, |k: usize| 7 + k % 5);
    let mut t: Vec<[usize; 3]> = Vec::with_capacity(20 * 4usize.pow(subdivisions));
    for k in 0..5 {
        t.push([0, up(k), up(k + 1)]);
        t.push([up(k), lo(k), up(k + 1)]);
        t.push([up(k + 1), lo(k), lo(k + 1)]);
        t.push([1, lo(k + 1), lo(k)]);
    }
    for _ in 0..subdivisions {
        let mut mid: std::collections::HashMap<(usize, usize), usize> = std::collections::HashMap::new();
        let mut next = Vec::with_capacity(4 * t.len());
        for tri in &t {
            let mut m = [0usize; 3];
            for i in 0..3 {
                let (a, b) = (tri[i], tri[(i + 1) % 3]);
                m[i] = *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    p.push((p[a] + p[b]).normalize());
                    p.len() - 1
                });
            }
            next.push([tri[0], m[0], m[2]]);
            next.push([m[0], tri[1], m[1]]);
            next.push([m[2], m[1], tri[2]]);
            next.push([m[0], m[1], m[2]]);
        }
        t = next;
    }
    // Outward: the normal of every triangle points away from the centre.
    for tri in &mut t {
        let n = (p[tri[1]] - p[tri[0]]).cross(&(p[tri[2]] - p[tri[0]]));
        if n.dot(&(p[tri[0]] + p[tri[1]] + p[tri[2]])) < 0.0 {
            tri.swap(1, 2);
        }
    }
    TriMesh::new(p.into_iter().map(|x| x * radius).collect(), t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zigzag_lattice_is_equilateral() {
        let mesh = zigzag_lattice(6, 3, 0.01).unwrap();
        assert_eq!((mesh.n_nodes(), mesh.triangles.len()), (24, 30));
        for t in &mesh.triangles {
            for k in 0..3 {
                let d = (mesh.positions[t[k]] - mesh.positions[t[(k + 1) % 3]]).norm();
                assert!((d - 0.01).abs() < 1e-15, "edge {d}");
            }
        }
        assert!(zigzag_lattice(1, 3, 0.01).is_err() && zigzag_lattice(3, 0, 0.01).is_err());
        assert!(zigzag_lattice(3, 2, f64::NAN).is_err());
    }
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

    /// Strip sizes of the regression tests: (length, width, edge) in m. The first three are
    /// the meshes of `CantileverStrip::new(l, 0.01, rows)` for (l, rows) = (0.05, 4) (width
    /// 4 x 2.5 mm x sqrt(3)/2), (0.05, 6) and (0.1, 32), whose triangles changed with the
    /// unit before the fix (4 at scale 1e3 and 1e-6, 6 and 32 at 1e-3); then the strip of
    /// 21 cells x 3 rows, the cantilever scene's (140 x 16) and the shell cap's (36 x 8).
    const STRIPS: [(f64, f64, f64); 6] = [
        (0.052500000000000005, 0.008660254037844387, 0.0025),
        (0.051923076923076926, 0.01, 0.0019230769230769232),
        (0.10036101083032492, 0.01, 0.0003610108303249098),
        (0.0525, 0.0075, 0.0025),
        (0.10071942446043167, 0.01, 0.0007194244604316547),
        (0.10285714285714287, 0.02, 0.002857142857142857),
    ];

    /// The triangles of a strip as sets of integer node coordinates: x in half cells
    /// (`2 nx x / length`), y in rows (`ny y / width`), checked to be whole numbers to 1e-9;
    /// `mirror` maps x to `length - x`.
    fn lattice_triangles(length: f64, width: f64, edge: f64, mirror: bool) -> Vec<[(i64, i64); 3]> {
        let m = equilateral_strip(length, width, edge).unwrap();
        let nx = (length / edge).round();
        let ny = (width / (edge * 3f64.sqrt() / 2.0)).round();
        let key = |i: usize| {
            let (x, y) = (2.0 * nx * m.positions[i].x / length, ny * m.positions[i].y / width);
            assert!((x - x.round()).abs() < 1e-9 && (y - y.round()).abs() < 1e-9, "node {i} at ({x}, {y})");
            let x = x.round() as i64;
            (if mirror { 2 * nx as i64 - x } else { x }, y.round() as i64)
        };
        let mut tris: Vec<[(i64, i64); 3]> = m
            .triangles
            .iter()
            .map(|t| {
                let mut k = t.map(key);
                k.sort();
                k
            })
            .collect();
        tris.sort();
        tris
    }

    /// The triangulation depends on the cell counts only: the same strip in mm-sized or
    /// km-sized units has the same triangle list (regression: the right end was decided
    /// by comparing two floating-point x that are equal in exact arithmetic).
    #[test]
    fn equilateral_strip_triangles_do_not_depend_on_the_unit() {
        for (l, w, e) in STRIPS {
            let m = equilateral_strip(l, w, e).unwrap();
            for s in [1e3, 1e-3, 1e-6] {
                let ms = equilateral_strip(l * s, w * s, e * s).unwrap();
                assert_eq!(ms.n_nodes(), m.n_nodes());
                let differ = m.triangles.iter().zip(&ms.triangles).filter(|(a, b)| a != b).count();
                assert_eq!((ms.triangles.len(), differ), (m.triangles.len(), 0), "{l} x {w} m, edge {e} m, scale {s}");
            }
        }
    }

    /// The two short ends mirror each other: x -> length - x maps the triangle set onto itself.
    #[test]
    fn equilateral_strip_ends_are_mirror_images() {
        for (l, w, e) in STRIPS {
            for s in [1.0, 1e3, 1e-6] {
                let (l, w, e) = (l * s, w * s, e * s);
                let (mirrored, own) = (lattice_triangles(l, w, e, true), lattice_triangles(l, w, e, false));
                let unmatched: Vec<_> = mirrored.iter().filter(|t| own.binary_search(t).is_err()).collect();
                assert_eq!((mirrored.len(), unmatched.len()), (own.len(), 0), "{l} x {w} m, edge {e} m: {unmatched:?}");
            }
        }
    }

    /// Counts: `ny + 1` rows of `nx + 1` (even) and `nx + 2` (odd) nodes, `2 nx + 1` triangles
    /// between two rows.
    #[test]
    fn equilateral_strip_counts() {
        // 21 cells, 3 rows: 2 x 22 + 2 x 23 nodes, 3 x 43 triangles.
        let m = equilateral_strip(0.0525, 0.0075, 0.0025).unwrap();
        assert_eq!((m.n_nodes(), m.triangles.len()), (90, 129));
        // The cantilever scene: 140 cells, 16 rows: 9 x 141 + 8 x 142 = 2405 nodes, 16 x 281.
        let m = equilateral_strip(0.10071942446043167, 0.01, 0.0007194244604316547).unwrap();
        assert_eq!((m.n_nodes(), m.triangles.len()), (2405, 4496));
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

    #[test]
    fn icosphere_is_a_closed_outward_sphere_with_the_expected_counts() {
        for n in 0..4u32 {
            let m = icosphere(0.2, n).unwrap();
            let k = 4usize.pow(n);
            assert_eq!((m.n_nodes(), m.triangles.len()), (10 * k + 2, 20 * k));
            let t = Topology::new(&m).unwrap();
            // Closed: every edge has two triangles (E = 3F/2), Euler characteristic 2.
            assert_eq!((t.boundary_edges().count(), t.edges.len()), (0, 30 * k));
            assert_eq!(m.n_nodes() + m.triangles.len() - t.edges.len(), 2);
            for x in &m.positions {
                assert!((x.norm() - 0.2).abs() < 1e-15, "node at radius {}", x.norm());
            }
            for tri in &m.triangles {
                let p = &m.positions;
                let nrm = (p[tri[1]] - p[tri[0]]).cross(&(p[tri[2]] - p[tri[0]]));
                assert!(nrm.dot(&p[tri[0]]) > 0.0, "inward triangle {tri:?}");
            }
        }
        assert_eq!(icosphere(1.0, 0).unwrap().positions[0], Vector3::new(0.0, 0.0, 1.0));
        assert!(icosphere(0.0, 1).is_err() && icosphere(1.0, 8).is_err());
    }
}
