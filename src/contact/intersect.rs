//! An exact triangle-triangle intersection test: the contact terms' start checks ("no start
//! has two intersecting triangles", [`crate::energy::ElasticTerm::check_start`]) and the
//! contact tests ("no accepted state has two intersecting triangles"; re-exported by
//! `lamina::testing`).
//!
//! Every decision is the sign of an orientation determinant of input points, evaluated
//! exactly by adaptive-precision arithmetic (Shewchuk's predicates, the `robust` crate):
//! no tolerance, no snapping; coplanar, touching and nearly touching configurations are
//! decided as exact arithmetic on the given `f64` coordinates decides them.
//!
//! Two closed, non-degenerate triangles meet iff an edge (closed segment) of one meets the
//! other (closed) triangle: the intersection is a convex set whose extreme points lie on the
//! boundary of one of them. A segment `pq` and a triangle `abc`:
//! - `p`, `q` strictly on one side of the plane `abc` (orient3d signs): no;
//! - both in the plane: the 2-D test in the coordinate plane (dropping one coordinate, which
//!   is exact) onto which `abc` projects non-degenerately;
//! - otherwise the segment meets the plane at one point, inside the closed triangle iff the
//!   three orientations `(p, q, a, b)`, `(p, q, b, c)`, `(p, q, c, a)` have no two opposite
//!   strict signs.
//!
//! Touching (a shared point, a vertex on the other's edge) counts as intersecting: callers
//! testing a mesh exclude pairs of triangles that share a node themselves.

use nalgebra::Vector3;
use robust::{Coord, Coord3D};

fn c3(v: &Vector3<f64>) -> Coord3D<f64> {
    Coord3D { x: v.x, y: v.y, z: v.z }
}

/// Exact sign (-1, 0, 1) of the orientation of `d` against the plane `abc` (the sign of
/// `det[a - d, b - d, c - d]`; only its consistency matters here).
pub fn orient3d_sign(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>) -> i8 {
    sign(robust::orient3d(c3(a), c3(b), c3(c), c3(d)))
}

/// Exact sign (-1, 0, 1) of the 2-D orientation of `abc` (1: counter-clockwise).
pub fn orient2d_sign(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> i8 {
    let p = |v: [f64; 2]| Coord { x: v[0], y: v[1] };
    sign(robust::orient2d(p(a), p(b), p(c)))
}

fn sign(x: f64) -> i8 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

/// Closed 2-D segments `pq` and `ab` meet.
fn segments_meet_2d(p: [f64; 2], q: [f64; 2], a: [f64; 2], b: [f64; 2]) -> bool {
    let (d1, d2) = (orient2d_sign(a, b, p), orient2d_sign(a, b, q));
    let (d3, d4) = (orient2d_sign(p, q, a), orient2d_sign(p, q, b));
    if d1 == 0 && d2 == 0 {
        // On one line: the extents overlap on both axes (comparisons are exact).
        let overlap = |c: usize| p[c].min(q[c]) <= a[c].max(b[c]) && a[c].min(b[c]) <= p[c].max(q[c]);
        return overlap(0) && overlap(1);
    }
    d1 * d2 <= 0 && d3 * d4 <= 0
}

/// Point `x` in the closed 2-D triangle `t` (non-degenerate).
fn point_in_triangle_2d(x: [f64; 2], t: [[f64; 2]; 3]) -> bool {
    let s = [orient2d_sign(t[0], t[1], x), orient2d_sign(t[1], t[2], x), orient2d_sign(t[2], t[0], x)];
    !(s.contains(&1) && s.contains(&-1))
}

/// Closed 2-D segment `pq` meets the closed triangle `t` (non-degenerate).
fn segment_meets_triangle_2d(p: [f64; 2], q: [f64; 2], t: [[f64; 2]; 3]) -> bool {
    point_in_triangle_2d(p, t) || (0..3).any(|k| segments_meet_2d(p, q, t[k], t[(k + 1) % 3]))
}

/// Closed segment `pq` meets the closed triangle `t` (non-degenerate), exactly.
pub fn segment_meets_triangle(p: &Vector3<f64>, q: &Vector3<f64>, t: [&Vector3<f64>; 3]) -> bool {
    let (sp, sq) = (orient3d_sign(t[0], t[1], t[2], p), orient3d_sign(t[0], t[1], t[2], q));
    if sp * sq > 0 {
        return false;
    }
    if sp == 0 && sq == 0 {
        // Coplanar: a coordinate plane onto which the triangle projects non-degenerately
        // (one exists for a non-degenerate triangle; the projection keeps incidences).
        for drop in [2, 0, 1] {
            let (i, j) = ((drop + 1) % 3, (drop + 2) % 3);
            let f = |v: &Vector3<f64>| [v[i], v[j]];
            let tri = [f(t[0]), f(t[1]), f(t[2])];
            if orient2d_sign(tri[0], tri[1], tri[2]) != 0 {
                return segment_meets_triangle_2d(f(p), f(q), tri);
            }
        }
        return false; // degenerate triangle: outside this test's contract
    }
    let s = [orient3d_sign(p, q, t[0], t[1]), orient3d_sign(p, q, t[1], t[2]), orient3d_sign(p, q, t[2], t[0])];
    !(s.contains(&1) && s.contains(&-1))
}

/// Whether the closed triangles `a` and `b` (each non-degenerate: corners not collinear)
/// share a point, decided exactly (module docs). Touching counts.
pub fn triangles_intersect(a: [&Vector3<f64>; 3], b: [&Vector3<f64>; 3]) -> bool {
    (0..3).any(|k| segment_meets_triangle(a[k], a[(k + 1) % 3], b))
        || (0..3).any(|k| segment_meets_triangle(b[k], b[(k + 1) % 3], a))
}

/// The pairs `(i, j)`, `i < j`, of triangles of `triangles` (node indices into the
/// positions `q`, 3 per node, m) that share no node and intersect ([`triangles_intersect`]),
/// sorted. A hash grid over the triangles' boxes ([`crate::contact::broad_phase::HashGrid`])
/// finds the pairs whose closed boxes overlap (`O(T)` for a mesh of even triangle sizes: an
/// 80 000-triangle sheet in well under a second); only those are tested exactly. A triangle
/// with a coordinate that is not finite meets nothing.
pub fn mesh_self_intersections(q: &[f64], triangles: &[[usize; 3]]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for_each_intersection(q, triangles, |i, j| {
        out.push((i, j));
        true
    });
    out.sort_unstable();
    out
}

/// The first pair `(i, j)`, `i < j`, of [`mesh_self_intersections`] in the order the grid
/// finds them (the smallest `i` first): `None` if the mesh at `q` has no intersecting pair of
/// triangles that share no node. Stops at the first one found.
pub fn first_self_intersection(q: &[f64], triangles: &[[usize; 3]]) -> Option<(usize, usize)> {
    let mut found = None;
    for_each_intersection(q, triangles, |i, j| {
        found = Some((i, j));
        false
    });
    found
}

/// Calls `f(i, j)` (`i < j`, ascending `i`) for every intersecting pair of triangles sharing
/// no node, while `f` returns true.
fn for_each_intersection(q: &[f64], triangles: &[[usize; 3]], mut f: impl FnMut(usize, usize) -> bool) {
    use crate::contact::broad_phase::{Aabb, HashGrid};
    let v = |n: usize| Vector3::new(q[3 * n], q[3 * n + 1], q[3 * n + 2]);
    let corners: Vec<[Vector3<f64>; 3]> = triangles.iter().map(|t| t.map(v)).collect();
    let boxes: Vec<Aabb> = triangles.iter().map(|t| Aabb::of_nodes(t, q, None, 0.0)).collect();
    let grid = HashGrid::new(&boxes, f64::MIN_POSITIVE);
    let mut seen = Vec::new();
    for (i, a) in triangles.iter().enumerate() {
        seen.clear();
        grid.query(&boxes[i], |j| {
            if j > i {
                seen.push(j)
            }
        });
        seen.sort_unstable();
        seen.dedup();
        for &j in &seen {
            let b = &triangles[j];
            // Closed boxes that do not overlap: the triangles cannot meet (exact comparisons).
            if a.iter().any(|n| b.contains(n)) || !boxes[i].overlaps(&boxes[j]) {
                continue;
            }
            let (ca, cb) = (&corners[i], &corners[j]);
            if triangles_intersect([&ca[0], &ca[1], &ca[2]], [&cb[0], &cb[1], &cb[2]]) && !f(i, j) {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_rational::BigRational;
    use num_traits::{Signed, Zero};
    use proptest::prelude::*;

    type V = Vector3<f64>;
    type Q = BigRational;

    fn q3(v: &V) -> [Q; 3] {
        [v.x, v.y, v.z].map(|c| Q::from_float(c).unwrap())
    }
    fn sub(a: &[Q; 3], b: &[Q; 3]) -> [Q; 3] {
        [&a[0] - &b[0], &a[1] - &b[1], &a[2] - &b[2]]
    }
    fn cross(a: &[Q; 3], b: &[Q; 3]) -> [Q; 3] {
        [&a[1] * &b[2] - &a[2] * &b[1], &a[2] * &b[0] - &a[0] * &b[2], &a[0] * &b[1] - &a[1] * &b[0]]
    }
    fn dot(a: &[Q; 3], b: &[Q; 3]) -> Q {
        &a[0] * &b[0] + &a[1] * &b[1] + &a[2] * &b[2]
    }

    /// The reference: the separating axis theorem in exact rational arithmetic (an
    /// independent algorithm). Closed convex sets are disjoint iff some axis separates their
    /// projections strictly; for two triangles the axes `n_a`, `n_b`, `e_i x f_j` and the
    /// in-plane `n_a x e_i`, `n_b x f_j` (the coplanar case) are enough.
    fn reference(a: [&V; 3], b: [&V; 3]) -> bool {
        let (a, b) = (a.map(q3), b.map(q3));
        let ea: Vec<[Q; 3]> = (0..3).map(|k| sub(&a[(k + 1) % 3], &a[k])).collect();
        let eb: Vec<[Q; 3]> = (0..3).map(|k| sub(&b[(k + 1) % 3], &b[k])).collect();
        let (na, nb) = (cross(&ea[0], &ea[1]), cross(&eb[0], &eb[1]));
        let mut axes = vec![na.clone(), nb.clone()];
        for e in &ea {
            axes.extend(eb.iter().map(|f| cross(e, f)));
            axes.push(cross(&na, e));
        }
        axes.extend(eb.iter().map(|f| cross(&nb, f)));
        let separated = |n: &[Q; 3]| {
            if n.iter().all(Zero::is_zero) {
                return false;
            }
            let pa: Vec<Q> = a.iter().map(|x| dot(n, x)).collect();
            let pb: Vec<Q> = b.iter().map(|x| dot(n, x)).collect();
            let (lo_a, hi_a) = (pa.iter().min().unwrap(), pa.iter().max().unwrap());
            let (lo_b, hi_b) = (pb.iter().min().unwrap(), pb.iter().max().unwrap());
            hi_a < lo_b || hi_b < lo_a
        };
        !axes.iter().any(separated)
    }

    /// The orientation in plain floating point (what the old test helper's determinants did).
    fn orient3d_float(a: &V, b: &V, c: &V, d: &V) -> f64 {
        (a - d).dot(&(b - d).cross(&(c - d)))
    }
    fn orient3d_exact(a: &V, b: &V, c: &V, d: &V) -> i8 {
        let (a, b, c, d) = (q3(a), q3(b), q3(c), q3(d));
        let v = dot(&sub(&a, &d), &cross(&sub(&b, &d), &sub(&c, &d)));
        if v.is_positive() {
            1
        } else if v.is_negative() {
            -1
        } else {
            0
        }
    }

    fn check(a: [V; 3], b: [V; 3], expected: bool, what: &str) {
        let (ra, rb) = ([&a[0], &a[1], &a[2]], [&b[0], &b[1], &b[2]]);
        assert_eq!(reference(ra, rb), expected, "reference, {what}");
        assert_eq!(triangles_intersect(ra, rb), expected, "{what}");
        assert_eq!(triangles_intersect(rb, ra), expected, "{what}, swapped");
    }

    fn v(x: f64, y: f64, z: f64) -> V {
        V::new(x, y, z)
    }

    #[test]
    fn the_orientation_sign_is_exact_where_floating_point_is_not() {
        // d on the plane z = x + y (exactly, small integers) and nudged by one ulp-scale step.
        let (a, b, c) = (v(0.0, 0.0, 0.0), v(1.0, 0.0, 1.0), v(0.0, 1.0, 1.0));
        assert_eq!(orient3d_sign(&a, &b, &c, &v(0.5, 0.25, 0.75)), 0);
        let up = orient3d_sign(&a, &b, &c, &v(0.5, 0.25, 0.75 + 1e-15));
        let down = orient3d_sign(&a, &b, &c, &v(0.5, 0.25, 0.75 - 1e-15));
        assert_eq!(up, -down);
        assert_ne!(up, 0);
        // d on the plane of random a, b, c up to its rounding (~1e-16 m off it): the float
        // determinant's round-off is as large as its value, so plain floating point gets
        // the sign wrong in a fair share of the cases, the predicate never.
        let mut rng = 0x2545f4914f6cdd1du64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut wrong, mut n) = (0, 0);
        for _ in 0..2000 {
            let (a, b, c) = (v(next(), next(), next()), v(next(), next(), next()), v(next(), next(), next()));
            let (s, t) = (next(), next());
            let d = a + (b - a) * s + (c - a) * t;
            let exact = orient3d_exact(&a, &b, &c, &d);
            assert_eq!(orient3d_sign(&a, &b, &c, &d), exact);
            let f = orient3d_float(&a, &b, &c, &d);
            if (f > 0.0) as i8 - ((f < 0.0) as i8) != exact {
                wrong += 1;
            }
            n += 1;
        }
        eprintln!("plain floating point: {wrong} of {n} orientation signs wrong");
        assert!(wrong > n / 20, "the cases should be hard for floating point: {wrong} of {n} wrong");
    }

    #[test]
    fn coplanar_triangles_overlapping_touching_and_apart() {
        let t = [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0)];
        check(t, [v(0.1, 0.1, 0.0), v(0.3, 0.1, 0.0), v(0.1, 0.3, 0.0)], true, "inside");
        check(t, [v(0.5, 0.5, 0.0), v(1.0, 1.0, 0.0), v(0.5, 1.0, 0.0)], true, "vertex on the hypotenuse");
        check(t, [v(0.5, 0.5 + 1e-15, 0.0), v(1.0, 1.0, 0.0), v(0.5, 1.0, 0.0)], false, "vertex 1e-15 off it");
        check(t, [v(1.0, 0.0, 0.0), v(2.0, 0.0, 0.0), v(2.0, 1.0, 0.0)], true, "shared vertex");
        check(t, [v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), v(1.0, 1.0, 0.0)], true, "shared edge");
        check(t, [v(2.0, 0.0, 0.0), v(3.0, 0.0, 0.0), v(2.0, 1.0, 0.0)], false, "on the same line, apart");
        check(t, [v(-0.5, 0.2, 0.0), v(1.5, 0.2, 0.0), v(0.5, -1.0, 0.0)], true, "crossing edges");
        // A tilted plane: x + y + z = 1 with dyadic coordinates (exactly coplanar).
        let s = [v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), v(0.0, 0.0, 1.0)];
        check(s, [v(0.25, 0.25, 0.5), v(0.5, 0.25, 0.25), v(0.25, 0.5, 0.25)], true, "tilted, inside");
        check(s, [v(0.5, 0.5, 0.0), v(1.0, 0.5, -0.5), v(0.5, 1.0, -0.5)], true, "tilted, touching at a point");
    }

    #[test]
    fn crossing_touching_and_nearly_touching_in_space() {
        let t = [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0)];
        check(t, [v(0.2, 0.2, -1.0), v(0.2, 0.2, 1.0), v(0.3, 0.25, 1.0)], true, "edge through");
        check(t, [v(0.2, 0.2, 0.5), v(0.2, 0.2, 1.0), v(0.3, 0.25, 1.0)], false, "above");
        check(t, [v(0.2, 0.2, 0.0), v(0.2, 0.2, 1.0), v(0.3, 0.25, 1.0)], true, "vertex on the face");
        check(t, [v(0.2, 0.2, 1e-15), v(0.2, 0.2, 1.0), v(0.3, 0.25, 1.0)], false, "vertex 1e-15 above");
        check(t, [v(0.0, 0.0, 0.0), v(-1.0, 0.0, 1.0), v(0.0, -1.0, 1.0)], true, "shared vertex, out of plane");
        check(t, [v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), v(0.5, 0.5, 1.0)], true, "shared edge, folded");
        // An edge through the face's edge line at 1e-15 m either side (segment crossing an
        // edge of t, from below to above the plane).
        check(t, [v(0.5, -1e-15, -1.0), v(0.5, -1e-15, 1.0), v(0.5, -1.0, 0.0)], false, "edge 1e-15 outside");
        check(t, [v(0.5, 1e-15, -1.0), v(0.5, 1e-15, 1.0), v(0.5, -1.0, 0.0)], true, "edge 1e-15 inside");
        // Through a tilted face: the plane x + y + z = 1, edge from (a, a, -1) up, offset
        // along the face's edge direction by 1e-15.
        let s = [v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), v(0.0, 0.0, 1.0)];
        let e = 1e-15;
        check(s, [v(0.5 + e, 0.5, -1.0), v(0.5 + e, 0.5, 1.0), v(3.0, 3.0, 0.0)], false, "just past the edge");
        check(s, [v(0.5 - e, 0.5, -1.0), v(0.5 - e, 0.5, 1.0), v(3.0, 3.0, 0.0)], true, "just inside the edge");
    }

    fn grid_point() -> impl Strategy<Value = V> {
        // Small-integer grid: exact coplanarities and collinearities are frequent.
        (-3i32..=3, -3i32..=3, -3i32..=3).prop_map(|(x, y, z)| v(x as f64 * 0.25, y as f64 * 0.25, z as f64 * 0.25))
    }
    fn near_point() -> impl Strategy<Value = V> {
        (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0).prop_map(|(x, y, z)| v(x, y, z))
    }
    fn nondegenerate(t: &[V; 3]) -> bool {
        (t[1] - t[0]).cross(&(t[2] - t[0])).norm_squared() > 0.0
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

        /// Grid triangles (many exactly coplanar, touching or sharing points).
        #[test]
        fn grid_triangles_match_the_exact_reference(a in [grid_point(), grid_point(), grid_point()],
                                                    b in [grid_point(), grid_point(), grid_point()]) {
            prop_assume!(nondegenerate(&a) && nondegenerate(&b));
            let (ra, rb) = ([&a[0], &a[1], &a[2]], [&b[0], &b[1], &b[2]]);
            prop_assert_eq!(triangles_intersect(ra, rb), reference(ra, rb));
        }

        /// Random triangles, and a second one whose corner is put on the first's plane up to
        /// round-off and then nudged by up to 1e-15 m.
        #[test]
        fn nearly_touching_triangles_match_the_exact_reference(a in [near_point(), near_point(), near_point()],
                                                               b in [near_point(), near_point(), near_point()],
                                                               s in 0.0f64..1.0, t in 0.0f64..1.0,
                                                               nudge in -1e-15f64..1e-15) {
            prop_assume!(nondegenerate(&a) && nondegenerate(&b));
            let (ra, rb) = ([&a[0], &a[1], &a[2]], [&b[0], &b[1], &b[2]]);
            prop_assert_eq!(triangles_intersect(ra, rb), reference(ra, rb));
            let p = a[0] + (a[1] - a[0]) * (s * (1.0 - t)) + (a[2] - a[0]) * t + v(0.0, 0.0, nudge);
            let c = [p, b[1], b[2]];
            prop_assume!(nondegenerate(&c));
            let rc = [&c[0], &c[1], &c[2]];
            prop_assert_eq!(triangles_intersect(ra, rc), reference(ra, rc));
        }
    }

    /// The grid broad phase finds the pairs every-pair testing finds: a crumpled 12 x 12
    /// sheet (1 cm cells, every coordinate moved by up to 7.5 mm: many crossings) and the same sheet folded through
    /// itself; the first pair is the smallest.
    #[test]
    fn the_grid_finds_every_pair_the_brute_force_finds() {
        let mesh =
            crate::mesh::generate::rectangle(12, 12, 0.11, 0.11, crate::mesh::generate::Diagonal::Alternating).unwrap();
        let mut s = 0x9e3779b97f4a7c15u64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut q = mesh.dofs();
        for x in q.iter_mut() {
            *x += 0.015 * (next() - 0.5);
        }
        let mut folded = mesh.dofs();
        for c in folded.chunks_exact_mut(3) {
            if c[0] > 0.055 {
                (c[0], c[2]) = (0.11 - c[0] + 0.003, 0.004 - 0.1 * (c[0] - 0.055));
            }
        }
        for q in [q, folded] {
            let brute: Vec<(usize, usize)> = (0..mesh.triangles.len())
                .flat_map(|i| (i + 1..mesh.triangles.len()).map(move |j| (i, j)))
                .filter(|&(i, j)| {
                    let (a, b) = (mesh.triangles[i], mesh.triangles[j]);
                    let v = |n: usize| V::new(q[3 * n], q[3 * n + 1], q[3 * n + 2]);
                    !a.iter().any(|n| b.contains(n))
                        && triangles_intersect([&v(a[0]), &v(a[1]), &v(a[2])], [&v(b[0]), &v(b[1]), &v(b[2])])
                })
                .collect();
            assert!(brute.len() > 10, "{}", brute.len());
            assert_eq!(mesh_self_intersections(&q, &mesh.triangles), brute);
            assert_eq!(first_self_intersection(&q, &mesh.triangles), Some(brute[0]));
        }
        assert_eq!(first_self_intersection(&mesh.dofs(), &mesh.triangles), None);
    }

    #[test]
    fn mesh_pairs_skip_neighbours_and_find_a_crossing() {
        // Two triangles sharing an edge (skipped) and a third crossing the first.
        let q =
            [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.2, 0.2, -1.0, 0.2, 0.2, 1.0, 0.3, 0.25, 1.0];
        let tris = [[0, 1, 2], [1, 3, 2], [4, 5, 6]];
        assert_eq!(mesh_self_intersections(&q, &tris), vec![(0, 2)]);
    }
}
