//! Helpers shared by the contact test binaries: a floating-point triangle-triangle
//! intersection test (segment-plane crossings tested in the plane, orientations snapped to
//! 0 within round-off; touching counts as intersecting).
#![allow(dead_code)]

use nalgebra::Vector3;

pub type V = Vector3<f64>;

/// Relative size below which an orientation is taken as 0 (collinear, coplanar): round-off
/// of the determinant of coordinates on a grid, which would otherwise give random signs.
pub const SNAP: f64 = 1e-12;

/// The 2-D orientation of `abc`, 0 within round-off.
pub fn orient2(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let (t1, t2) = ((b[0] - a[0]) * (c[1] - a[1]), (b[1] - a[1]) * (c[0] - a[0]));
    if (t1 - t2).abs() <= SNAP * (t1.abs() + t2.abs()) { 0.0 } else { t1 - t2 }
}

/// 2-D segment `pq` against triangle `t` (touching counts).
pub fn segment_hits_triangle_2d(p: [f64; 2], q: [f64; 2], t: [[f64; 2]; 3]) -> bool {
    let inside = |x: [f64; 2]| {
        let s = [orient2(t[0], t[1], x), orient2(t[1], t[2], x), orient2(t[2], t[0], x)];
        s.iter().all(|&v| v >= 0.0) || s.iter().all(|&v| v <= 0.0)
    };
    if inside(p) || inside(q) {
        return true;
    }
    (0..3).any(|k| {
        let (a, b) = (t[k], t[(k + 1) % 3]);
        let (d1, d2) = (orient2(a, b, p), orient2(a, b, q));
        let (d3, d4) = (orient2(p, q, a), orient2(p, q, b));
        if d1 == 0.0 && d2 == 0.0 {
            // Collinear: the segments meet if their extents overlap on both axes.
            let overlap = |c: usize| p[c].min(q[c]) <= a[c].max(b[c]) && a[c].min(b[c]) <= p[c].max(q[c]);
            return overlap(0) && overlap(1);
        }
        d1 * d2 <= 0.0 && d3 * d4 <= 0.0
    })
}

/// Segment `pq` against triangle `t` in 3-D (touching counts): from the endpoints' heights
/// over `t`'s plane, the point where the segment meets the plane is tested against `t` in
/// the plane; a segment within round-off of the plane is tested in 2-D. (Orientation
/// determinants of four points would be ill-conditioned for nearly coplanar triangles, as
/// in a sheet's flat parts.)
pub fn segment_hits_triangle(p: &V, q: &V, t: [&V; 3]) -> bool {
    let n = (t[1] - t[0]).cross(&(t[2] - t[0]));
    let nn = n.norm();
    let scale = (q - p).norm().max((t[1] - t[0]).norm()).max((t[2] - t[0]).norm());
    let tol = SNAP * scale;
    let (hp, hq) = (n.dot(&(p - t[0])) / nn, n.dot(&(q - t[0])) / nn);
    let ax = n.iamax();
    let (i, j) = ((ax + 1) % 3, (ax + 2) % 3);
    let f = |v: &V| [v[i], v[j]];
    let tri = [f(t[0]), f(t[1]), f(t[2])];
    if hp.abs() <= tol && hq.abs() <= tol {
        return segment_hits_triangle_2d(f(p), f(q), tri);
    }
    let x = if hp.abs() <= tol {
        *p
    } else if hq.abs() <= tol {
        *q
    } else if hp * hq > 0.0 {
        return false;
    } else {
        p + (q - p) * (hp / (hp - hq))
    };
    segment_hits_triangle_2d(f(&x), f(&x), tri)
}

/// Whether triangles `a` and `b` intersect: an edge of one meets the other.
pub fn triangles_intersect(a: [&V; 3], b: [&V; 3]) -> bool {
    (0..3).any(|k| segment_hits_triangle(a[k], a[(k + 1) % 3], b))
        || (0..3).any(|k| segment_hits_triangle(b[k], b[(k + 1) % 3], a))
}
