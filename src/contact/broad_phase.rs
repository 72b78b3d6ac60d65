//! The self-contact broad phase: every point-triangle and edge-edge pair of a sheet whose
//! axis-aligned boxes, inflated by a radius, overlap, found with a uniform hash grid.
//!
//! A pair of primitives at distance `d` has boxes at most `d` apart along each axis, so
//! inflating every box by `r / 2` on each side finds every pair closer than `r` (and some
//! farther ones: a superset). With a motion `dq` the boxes span both ends of the linear
//! motion `q -> q + dq`, so the set also holds every pair that comes within `r` at any point
//! of the motion (what continuous collision detection and a line search along `dq` need).
//! Pairs that share a node are excluded.
//!
//! The grid: cell size = the largest box extent, so each box covers at most 2 cells per
//! axis; the cells are hashed into a table of about twice the number of entries and the
//! entries sorted into it by a counting sort (no per-cell allocation). Building and
//! querying cost O(n) for a sheet whose primitives are of similar size (n: primitives);
//! README "Self-contact" has the measurements. A small grid was preferred to a BVH crate:
//! a sheet's primitives are near-uniform in size (the case a grid is best at), the boxes
//! are rebuilt from scratch whenever positions change (no incremental updates needed), and
//! the crates checked (`bvh-arena`: f32 boxes, game-oriented insert/remove; `parry3d`: a
//! whole collision library) fit less well than 150 lines.

use nalgebra::Vector3;

/// An axis-aligned box (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl Aabb {
    /// The empty box (contains nothing; growing it by a point gives that point).
    pub const EMPTY: Aabb = Aabb { min: [f64::INFINITY; 3], max: [f64::NEG_INFINITY; 3] };

    /// Grow to contain `p`.
    #[inline]
    pub fn grow(&mut self, p: &[f64]) {
        for c in 0..3 {
            self.min[c] = self.min[c].min(p[c]);
            self.max[c] = self.max[c].max(p[c]);
        }
    }

    /// Inflated by `r` on every side.
    #[inline]
    pub fn inflated(mut self, r: f64) -> Aabb {
        for c in 0..3 {
            self.min[c] -= r;
            self.max[c] += r;
        }
        self
    }

    /// True if the boxes overlap (touching counts).
    #[inline]
    pub fn overlaps(&self, o: &Aabb) -> bool {
        (0..3).all(|c| self.min[c] <= o.max[c] && o.min[c] <= self.max[c])
    }

    /// The box of nodes `nodes` at `q` (and at `q + dq` if given), inflated by `r`.
    #[inline]
    pub fn of_nodes(nodes: &[usize], q: &[f64], dq: Option<&[f64]>, r: f64) -> Aabb {
        let mut b = Aabb::EMPTY;
        for &n in nodes {
            let p = &q[3 * n..3 * n + 3];
            b.grow(p);
            if let Some(dq) = dq {
                let d = &dq[3 * n..3 * n + 3];
                b.grow(&[p[0] + d[0], p[1] + d[1], p[2] + d[2]]);
            }
        }
        b.inflated(r)
    }
}

/// A uniform hash grid over boxes: each box is entered in every cell it overlaps.
pub struct HashGrid {
    cell: f64,
    mask: usize,
    /// Bucket `h`'s entries are `items[starts[h]..starts[h + 1]]`.
    starts: Vec<u32>,
    items: Vec<u32>,
}

#[inline]
fn cell_range(b: &Aabb, cell: f64) -> ([i64; 3], [i64; 3]) {
    let lo = [0, 1, 2].map(|c| (b.min[c] / cell).floor() as i64);
    let hi = [0, 1, 2].map(|c| (b.max[c] / cell).floor() as i64);
    (lo, hi)
}

#[inline]
fn hash(i: i64, j: i64, k: i64, mask: usize) -> usize {
    let h =
        (i as u64).wrapping_mul(73_856_093) ^ (j as u64).wrapping_mul(19_349_663) ^ (k as u64).wrapping_mul(83_492_791);
    (h ^ (h >> 29)) as usize & mask
}

#[inline]
fn for_cells(b: &Aabb, cell: f64, mut f: impl FnMut(i64, i64, i64)) {
    let (lo, hi) = cell_range(b, cell);
    for i in lo[0]..=hi[0] {
        for j in lo[1]..=hi[1] {
            for k in lo[2]..=hi[2] {
                f(i, j, k);
            }
        }
    }
}

impl HashGrid {
    /// A grid over `boxes` (finite); the cell size is their largest extent (at least
    /// `min_cell`, > 0).
    pub fn new(boxes: &[Aabb], min_cell: f64) -> HashGrid {
        let mut cell = min_cell;
        for b in boxes {
            for c in 0..3 {
                cell = cell.max(b.max[c] - b.min[c]);
            }
        }
        let buckets = (2 * boxes.len()).next_power_of_two().max(16);
        let mask = buckets - 1;
        let mut starts = vec![0u32; buckets + 1];
        for b in boxes {
            for_cells(b, cell, |i, j, k| starts[hash(i, j, k, mask) + 1] += 1);
        }
        for h in 0..buckets {
            starts[h + 1] += starts[h];
        }
        let mut fill = starts.clone();
        let mut items = vec![0u32; starts[buckets] as usize];
        for (id, b) in boxes.iter().enumerate() {
            for_cells(b, cell, |i, j, k| {
                let h = hash(i, j, k, mask);
                items[fill[h] as usize] = id as u32;
                fill[h] += 1;
            });
        }
        HashGrid { cell, mask, starts, items }
    }

    /// Call `f(id)` for every entered box that may overlap `b` (a superset: with repeats
    /// and hash collisions; the caller tests the boxes).
    #[inline]
    pub fn query(&self, b: &Aabb, mut f: impl FnMut(usize)) {
        for_cells(b, self.cell, |i, j, k| {
            let h = hash(i, j, k, self.mask);
            for &id in &self.items[self.starts[h] as usize..self.starts[h + 1] as usize] {
                f(id as usize);
            }
        });
    }
}

/// The candidate pairs of a sheet: `[p, t0, t1, t2]` point-triangle and `[a0, a1, b0, b1]`
/// edge-edge node lists, sorted, none sharing a node.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Candidates {
    /// Point-triangle pairs.
    pub point_triangle: Vec<[usize; 4]>,
    /// Edge-edge pairs (each unordered pair once, the lower edge index first).
    pub edge_edge: Vec<[usize; 4]>,
}

impl Candidates {
    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.point_triangle.len() + self.edge_edge.len()
    }
    /// True if there is no pair.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Every point-triangle and edge-edge pair of the sheet with `triangles` and `edges` (node
/// indices) that may come within `radius` (m) of each other at `q` (m, 3 per node) or, with
/// `dq`, anywhere along the linear motion `q -> q + dq`; pairs sharing a node excluded.
/// `nodes` lists the nodes that are points of point-triangle pairs (usually every node of
/// a triangle).
pub fn candidates(
    q: &[f64],
    dq: Option<&[f64]>,
    nodes: &[usize],
    edges: &[[usize; 2]],
    triangles: &[[usize; 3]],
    radius: f64,
) -> Candidates {
    let r = 0.5 * radius.max(0.0);
    let min_cell = radius.max(f64::MIN_POSITIVE);
    let mut out = Candidates::default();
    let mut seen: Vec<usize> = Vec::new();
    let tri_boxes: Vec<Aabb> = triangles.iter().map(|t| Aabb::of_nodes(t, q, dq, r)).collect();
    let grid = HashGrid::new(&tri_boxes, min_cell);
    for &p in nodes {
        let b = Aabb::of_nodes(&[p], q, dq, r);
        seen.clear();
        grid.query(&b, |t| seen.push(t));
        seen.sort_unstable();
        seen.dedup();
        for &t in &seen {
            let tri = triangles[t];
            if !tri.contains(&p) && b.overlaps(&tri_boxes[t]) {
                out.point_triangle.push([p, tri[0], tri[1], tri[2]]);
            }
        }
    }
    let edge_boxes: Vec<Aabb> = edges.iter().map(|e| Aabb::of_nodes(e, q, dq, r)).collect();
    let grid = HashGrid::new(&edge_boxes, min_cell);
    for (a, ea) in edges.iter().enumerate() {
        seen.clear();
        grid.query(&edge_boxes[a], |e| {
            if e > a {
                seen.push(e)
            }
        });
        seen.sort_unstable();
        seen.dedup();
        for &e in &seen {
            let eb = edges[e];
            if !(ea.contains(&eb[0]) || ea.contains(&eb[1])) && edge_boxes[a].overlaps(&edge_boxes[e]) {
                out.edge_edge.push([ea[0], ea[1], eb[0], eb[1]]);
            }
        }
    }
    out
}

/// The largest node displacement `max_i |dq_i|` (m) of a motion `dq` (3 per node).
pub fn max_motion(dq: &[f64]) -> f64 {
    dq.chunks_exact(3).map(|d| Vector3::new(d[0], d[1], d[2]).norm()).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::distance::{point_triangle_squared, segment_segment_squared};
    use crate::mesh::generate::{Diagonal, rectangle};

    fn v(q: &[f64], n: usize) -> Vector3<f64> {
        Vector3::new(q[3 * n], q[3 * n + 1], q[3 * n + 2])
    }

    /// A crumpled sheet (a plate folded by a sine in z): the broad phase's pairs are a
    /// superset of the brute-force pairs within the radius (every pair of primitives tested),
    /// with and without motion, and no pair shares a node.
    #[test]
    fn candidates_contain_every_pair_within_the_radius() {
        let mesh = rectangle(9, 7, 0.08, 0.06, Diagonal::Alternating).unwrap();
        let topo = crate::mesh::Topology::new(&mesh).unwrap();
        let mut q = mesh.dofs();
        for n in 0..mesh.n_nodes() {
            let x = q[3 * n];
            q[3 * n + 2] = 0.01 * (x * 200.0).sin();
            q[3 * n] = 0.01 * (x * 60.0).cos();
        }
        let dq: Vec<f64> = (0..q.len()).map(|i| 2e-3 * ((i as f64) * 0.37).sin()).collect();
        let nodes: Vec<usize> = (0..mesh.n_nodes()).collect();
        let radius = 4e-3;
        for motion in [None, Some(&dq[..])] {
            let c = candidates(&q, motion, &nodes, &topo.edges, &mesh.triangles, radius);
            let mut want_pt = 0;
            for &p in &nodes {
                for t in &mesh.triangles {
                    if t.contains(&p) {
                        continue;
                    }
                    let d = point_triangle_squared(&v(&q, p), [&v(&q, t[0]), &v(&q, t[1]), &v(&q, t[2])]).sqrt();
                    if d < radius {
                        want_pt += 1;
                        assert!(c.point_triangle.contains(&[p, t[0], t[1], t[2]]), "missing {p} {t:?} at {d}");
                    }
                }
            }
            let mut want_ee = 0;
            for (i, a) in topo.edges.iter().enumerate() {
                for b in &topo.edges[i + 1..] {
                    if a.contains(&b[0]) || a.contains(&b[1]) {
                        continue;
                    }
                    let d = segment_segment_squared([&v(&q, a[0]), &v(&q, a[1])], [&v(&q, b[0]), &v(&q, b[1])]).sqrt();
                    if d < radius {
                        want_ee += 1;
                        assert!(c.edge_edge.contains(&[a[0], a[1], b[0], b[1]]), "missing {a:?} {b:?}");
                    }
                }
            }
            assert!(want_pt > 20 && want_ee > 20, "{want_pt} {want_ee}: the scene has no contact");
            assert!(c.point_triangle.iter().all(|s| !s[1..].contains(&s[0])));
            assert!(c.edge_edge.iter().all(|s| !s[2..].contains(&s[0]) && !s[2..].contains(&s[1])));
            let mut sorted = c.edge_edge.clone();
            sorted.sort();
            sorted.dedup();
            assert_eq!(sorted.len(), c.edge_edge.len(), "repeated edge-edge pairs");
        }
    }

    /// A flat sheet: the broad phase's boxes overlap near neighbours (a superset), but no
    /// candidate is closer than half the mesh spacing (0.01 m): a conforming sheet at rest has
    /// a finite barrier.
    #[test]
    fn a_flat_sheet_has_no_candidate_closer_than_half_its_spacing() {
        let mesh = rectangle(6, 6, 0.05, 0.05, Diagonal::Parallel).unwrap();
        let topo = crate::mesh::Topology::new(&mesh).unwrap();
        let nodes: Vec<usize> = (0..mesh.n_nodes()).collect();
        let q = mesh.dofs();
        let c = candidates(&q, None, &nodes, &topo.edges, &mesh.triangles, 1e-3);
        assert!(!c.is_empty());
        for s in &c.point_triangle {
            let d = point_triangle_squared(&v(&q, s[0]), [&v(&q, s[1]), &v(&q, s[2]), &v(&q, s[3])]).sqrt();
            assert!(d > 0.005, "{s:?} at {d}");
        }
        for s in &c.edge_edge {
            let d = segment_segment_squared([&v(&q, s[0]), &v(&q, s[1])], [&v(&q, s[2]), &v(&q, s[3])]).sqrt();
            assert!(d > 0.005, "{s:?} at {d}");
        }
        assert!((max_motion(&[3.0, 4.0, 0.0, 0.0, 0.0, 1.0]) - 5.0).abs() < 1e-15);
    }
}
