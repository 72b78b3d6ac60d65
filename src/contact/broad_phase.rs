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
//! axis (at most 8 entries per box, whatever the boxes: the grid's memory is O(n)); the
//! cells are hashed into a table of about twice the number of entries and the entries
//! sorted into it by a counting sort (no per-cell allocation). Boxes that are not finite
//! (a NaN or infinite coordinate) are entered nowhere and find nothing. The pair list is
//! the one output whose size depends on the geometry (every pair, n^2, when one long swept
//! box makes the cells as large as the sheet): [`candidates_bounded`] stops at a bound, and
//! the self-contact term then shortens the update it sweeps
//! ([`crate::contact::self_contact`]). Building and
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

    /// Grow to contain `p`; a NaN coordinate makes the box NaN along that axis for good (not
    /// finite: it overlaps nothing), where `f64::min` would skip it.
    #[inline]
    pub fn grow(&mut self, p: &[f64]) {
        for c in 0..3 {
            let v = p[c];
            if v < self.min[c] || v.is_nan() {
                self.min[c] = v;
            }
            if v > self.max[c] || v.is_nan() {
                self.max[c] = v;
            }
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

    /// True if every bound is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.min.iter().chain(&self.max).all(|v| v.is_finite())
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
    /// A grid over `boxes`; the cell size is their largest extent (at least `min_cell`, > 0),
    /// so each box is entered in at most 8 cells. Boxes that are not finite are not entered.
    pub fn new(boxes: &[Aabb], min_cell: f64) -> HashGrid {
        let mut cell = if min_cell.is_finite() && min_cell > 0.0 { min_cell } else { f64::MIN_POSITIVE };
        for b in boxes.iter().filter(|b| b.is_finite()) {
            for c in 0..3 {
                cell = cell.max(b.max[c] - b.min[c]);
            }
        }
        // A finite extent can still overflow (1e308 - -1e308): such boxes are not entered.
        if !cell.is_finite() {
            cell = f64::MAX;
        }
        let buckets = (2 * boxes.len()).next_power_of_two().max(16);
        let mask = buckets - 1;
        let mut starts = vec![0u32; buckets + 1];
        for b in boxes.iter().filter(|b| b.is_finite()) {
            for_cells(b, cell, |i, j, k| starts[hash(i, j, k, mask) + 1] += 1);
        }
        for h in 0..buckets {
            starts[h + 1] += starts[h];
        }
        let mut fill = starts.clone();
        let mut items = vec![0u32; starts[buckets] as usize];
        for (id, b) in boxes.iter().enumerate().filter(|(_, b)| b.is_finite()) {
            for_cells(b, cell, |i, j, k| {
                let h = hash(i, j, k, mask);
                items[fill[h] as usize] = id as u32;
                fill[h] += 1;
            });
        }
        HashGrid { cell, mask, starts, items }
    }

    /// Call `f(id)` for every entered box that may overlap `b` (a superset: with repeats
    /// and hash collisions; the caller tests the boxes). A box that is not finite, or that
    /// spans more than 4 cells along an axis (one larger than every entered box by far),
    /// is handed every entered box (with repeats) rather than walking its cells.
    #[inline]
    pub fn query(&self, b: &Aabb, mut f: impl FnMut(usize)) {
        if !b.is_finite() {
            return;
        }
        let (lo, hi) = cell_range(b, self.cell);
        if (0..3).any(|c| hi[c].saturating_sub(lo[c]) > 3) {
            self.items.iter().for_each(|&id| f(id as usize));
            return;
        }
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

/// The broad phase found more candidate pairs than its bound ([`candidates_bounded`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the self-contact broad phase found more than {0} candidate pairs")]
pub struct TooManyPairs(pub usize);

/// Every point-triangle and edge-edge pair of the sheet with `triangles` and `edges` (node
/// indices) that may come within `radius` (m) of each other at `q` (m, 3 per node) or, with
/// `dq`, anywhere along the linear motion `q -> q + dq`; pairs sharing a node excluded.
/// `nodes` lists the nodes that are points of point-triangle pairs (usually every node of
/// a triangle). Primitives with a non-finite coordinate are in no pair.
pub fn candidates(
    q: &[f64],
    dq: Option<&[f64]>,
    nodes: &[usize],
    edges: &[[usize; 2]],
    triangles: &[[usize; 3]],
    radius: f64,
) -> Candidates {
    match candidates_bounded(q, dq, nodes, edges, triangles, radius, usize::MAX) {
        Ok(c) => c,
        Err(TooManyPairs(_)) => unreachable!("no more than usize::MAX pairs fit in memory"),
    }
}

/// As [`candidates`], but stops with [`TooManyPairs`] as soon as more than `max_pairs`
/// pairs are found: the memory is O(n + max_pairs) whatever the motion `dq` (a huge or
/// absurd update sweeps every box over the whole sheet, and the pairs would be n^2).
pub fn candidates_bounded(
    q: &[f64],
    dq: Option<&[f64]>,
    nodes: &[usize],
    edges: &[[usize; 2]],
    triangles: &[[usize; 3]],
    radius: f64,
    max_pairs: usize,
) -> Result<Candidates, TooManyPairs> {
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
                if out.len() >= max_pairs {
                    return Err(TooManyPairs(max_pairs));
                }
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
                if out.len() >= max_pairs {
                    return Err(TooManyPairs(max_pairs));
                }
                out.edge_edge.push([ea[0], ea[1], eb[0], eb[1]]);
            }
        }
    }
    Ok(out)
}

/// The largest node displacement `max_i |dq_i|` (m) of a motion `dq` (3 per node); NaN if
/// any component is NaN (never hidden, unlike `fold(0.0, crate::solve::max_nan)`).
pub fn max_motion(dq: &[f64]) -> f64 {
    crate::solve::max_abs(dq.chunks_exact(3).map(|d| Vector3::new(d[0], d[1], d[2]).norm()))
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

    /// Issue 21 item 6: `fold(0.0, f64::max)` dropped NaN (f64::max(0, NaN) = 0), so a NaN
    /// update had motion 0 and reached the time-of-impact loop; now it is NaN.
    #[test]
    fn max_motion_keeps_a_nan() {
        assert!(max_motion(&[3.0, 4.0, 0.0, f64::NAN, 0.0, 1.0]).is_nan());
        assert!(max_motion(&[f64::NAN, 0.0, 0.0, 3.0, 4.0, 0.0]).is_nan());
        assert_eq!(max_motion(&[0.0, 0.0, f64::INFINITY]), f64::INFINITY);
    }

    /// Every node moved 1e9 m, each its own way (an absurd update): the swept boxes span the
    /// grid, whose cells become 1e9 m, so every primitive shares one cell, and unbounded the
    /// pairs are nearly all of them (121 nodes, 200 triangles, 320 edges: over 5e4 pairs,
    /// against 812 at rest); bounded, the search stops at the bound (`TooManyPairs`). One
    /// node moved 1e9 m sweeps a thin column: the cell is as large, but only the column's
    /// neighbours pair (no pair beyond those at rest). A NaN or infinite coordinate puts its
    /// primitives in no pair and does not hang the grid (a box of infinite extent would walk
    /// 2^64 cells per axis).
    #[test]
    fn huge_swept_boxes_give_bounded_candidates() {
        let mesh = rectangle(11, 11, 0.1, 0.1, Diagonal::Alternating).unwrap();
        let topo = crate::mesh::Topology::new(&mesh).unwrap();
        let nodes: Vec<usize> = (0..mesh.n_nodes()).collect();
        let q = mesh.dofs();
        let at_rest = candidates(&q, None, &nodes, &topo.edges, &mesh.triangles, 1e-3).len();
        let all: Vec<f64> = (0..q.len()).map(|i| 1e9 * ((i as f64) * 0.731).sin()).collect();
        let r = candidates_bounded(&q, Some(&all), &nodes, &topo.edges, &mesh.triangles, 1e-3, 5000);
        assert_eq!(r, Err(TooManyPairs(5000)));
        let unbounded = candidates(&q, Some(&all), &nodes, &topo.edges, &mesh.triangles, 1e-3).len();
        let mut one = vec![0.0; q.len()];
        one[3 * 60 + 2] = 1e9;
        let column = candidates_bounded(&q, Some(&one), &nodes, &topo.edges, &mesh.triangles, 1e-3, 5000).unwrap();
        println!(
            "[broad phase] {at_rest} pairs at rest, {} with one node swept 1e9 m, {unbounded} with all",
            column.len()
        );
        assert!(unbounded > 50_000 && at_rest < 1000 && column.len() < 1000, "{unbounded} {at_rest} {}", column.len());
        for bad in [f64::NAN, f64::INFINITY] {
            let mut q2 = q.clone();
            q2[3 * 60] = bad;
            let c = candidates(&q2, None, &nodes, &topo.edges, &mesh.triangles, 1e-3);
            assert!(c.point_triangle.iter().chain(&c.edge_edge).all(|s| !s.contains(&60)), "{bad}");
            assert!(!c.is_empty() && c.len() < at_rest, "{bad}: {} pairs", c.len());
            let mut dq = vec![0.0; q.len()];
            dq[3 * 40 + 1] = bad;
            let c = candidates(&q, Some(&dq), &nodes, &topo.edges, &mesh.triangles, 1e-3);
            assert!(c.point_triangle.iter().chain(&c.edge_edge).all(|s| !s.contains(&40)), "{bad}");
        }
    }
}
