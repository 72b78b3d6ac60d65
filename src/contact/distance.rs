//! Squared distances between mesh primitives, generic over [`Real`] so that barrier
//! energies built on them are differentiated by AD.
//!
//! Each distance is a minimum over closest-feature cases (as the IPC Toolkit's distance
//! types, Li et al. 2020): the case is chosen from the value parts ([`Real::re`]) and the
//! squared distance of that case is then evaluated as a smooth function of the coordinates,
//! so the derivatives are those of the active case.
//!
//! - point-segment ([`point_segment_squared`]): the segment's interior (point-line distance)
//!   or one of its endpoints (point-point);
//! - point-triangle ([`point_triangle_squared`]): the triangle's interior (point-plane) when
//!   the point projects inside it, else the nearest of its three edges as point-segment;
//! - segment-segment ([`segment_segment_squared`]): interior-interior (line-line) when the
//!   closest points lie inside both segments and the segments are not nearly parallel, else
//!   the nearest of the four endpoint-segment distances.
//!
//! Nearly parallel edges make the edge-edge barrier's derivatives ill-conditioned and its
//! distance type jump; [`edge_edge_mollifier`] (IPC's `e_k`) smoothly switches the
//! edge-edge barrier off as `|e_a x e_b|^2` goes to 0.
//!
//! All distances are in m^2 (squared metres); coordinates in m.

use crate::diff::real::{Real, dot};
use nalgebra::Vector3;

/// Closest feature of a segment to a point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointSegmentCase {
    /// The first endpoint.
    End0,
    /// The second endpoint.
    End1,
    /// The segment's interior.
    Interior,
}

/// Closest feature of a triangle to a point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointTriangleCase {
    /// The triangle's interior (the point projects inside it).
    Face,
    /// Edge `k` (from corner `k` to corner `k + 1 mod 3`) with that edge's case.
    Edge(usize, PointSegmentCase),
}

/// Closest features of two segments `a` and `b`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmentSegmentCase {
    /// Interior of both.
    Interior,
    /// Endpoint `k` of `a` (0 or 1) against segment `b` with that case.
    EndA(usize, PointSegmentCase),
    /// Endpoint `k` of `b` against segment `a` with that case.
    EndB(usize, PointSegmentCase),
}

/// Below this `|e_a x e_b|^2 / (|e_a|^2 |e_b|^2)` (the squared sine of their angle) two
/// segments are treated as parallel: the interior-interior case is not used.
pub const PARALLEL_SIN2: f64 = 1e-20;

#[inline(always)]
fn re3<T: Real>(v: &Vector3<T>) -> Vector3<f64> {
    Vector3::new(v.x.re(), v.y.re(), v.z.re())
}

/// The case of the point-segment distance from `p` to segment `e0 e1` (value parts only).
#[inline]
pub fn point_segment_case(p: &Vector3<f64>, e0: &Vector3<f64>, e1: &Vector3<f64>) -> PointSegmentCase {
    let e = e1 - e0;
    let ee = e.dot(&e);
    if ee <= 0.0 {
        return PointSegmentCase::End0;
    }
    let t = (p - e0).dot(&e) / ee;
    if t <= 0.0 {
        PointSegmentCase::End0
    } else if t >= 1.0 {
        PointSegmentCase::End1
    } else {
        PointSegmentCase::Interior
    }
}

/// `|p - q|^2`.
#[inline(always)]
pub fn point_point_squared<T: Real>(p: &Vector3<T>, q: &Vector3<T>) -> T {
    let d = p - q;
    dot(&d, &d)
}

/// Squared distance from `p` to the line through `e0 e1` (`e0 != e1`).
#[inline(always)]
pub fn point_line_squared<T: Real>(p: &Vector3<T>, e0: &Vector3<T>, e1: &Vector3<T>) -> T {
    let e = e1 - e0;
    let c = (p - e0).cross(&e);
    dot(&c, &c) / dot(&e, &e)
}

/// Squared distance of `p` to segment `e0 e1` in the given case.
#[inline(always)]
pub fn point_segment_squared_in<T: Real>(
    p: &Vector3<T>,
    e0: &Vector3<T>,
    e1: &Vector3<T>,
    case: PointSegmentCase,
) -> T {
    match case {
        PointSegmentCase::End0 => point_point_squared(p, e0),
        PointSegmentCase::End1 => point_point_squared(p, e1),
        PointSegmentCase::Interior => point_line_squared(p, e0, e1),
    }
}

/// Squared distance (m^2) from `p` to segment `e0 e1`.
#[inline]
pub fn point_segment_squared<T: Real>(p: &Vector3<T>, e0: &Vector3<T>, e1: &Vector3<T>) -> T {
    let case = point_segment_case(&re3(p), &re3(e0), &re3(e1));
    point_segment_squared_in(p, e0, e1, case)
}

/// The case of the point-triangle distance from `p` to triangle `t0 t1 t2` (value parts).
#[inline]
pub fn point_triangle_case(p: &Vector3<f64>, t: [&Vector3<f64>; 3]) -> PointTriangleCase {
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let n = e1.cross(&e2);
    let nn = n.dot(&n);
    let scale = e1.dot(&e1) * e2.dot(&e2);
    if nn > PARALLEL_SIN2 * scale && nn > 0.0 {
        // Barycentric coordinates of the projection: the signed areas of the sub-triangles.
        let w = p - t[0];
        let b1 = w.cross(&e2).dot(&n) / nn;
        let b2 = e1.cross(&w).dot(&n) / nn;
        if b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0 {
            return PointTriangleCase::Face;
        }
    }
    let mut best = (f64::INFINITY, PointTriangleCase::Face);
    for k in 0..3 {
        let (a, b) = (t[k], t[(k + 1) % 3]);
        let c = point_segment_case(p, a, b);
        let d = point_segment_squared_in(p, a, b, c);
        if d < best.0 {
            best = (d, PointTriangleCase::Edge(k, c));
        }
    }
    best.1
}

/// Squared distance of `p` to triangle `t` in the given case.
#[inline(always)]
pub fn point_triangle_squared_in<T: Real>(p: &Vector3<T>, t: [&Vector3<T>; 3], case: PointTriangleCase) -> T {
    match case {
        PointTriangleCase::Face => {
            let n = (t[1] - t[0]).cross(&(t[2] - t[0]));
            let h = dot(&n, &(p - t[0]));
            h * h / dot(&n, &n)
        }
        PointTriangleCase::Edge(k, c) => point_segment_squared_in(p, t[k], t[(k + 1) % 3], c),
    }
}

/// Squared distance (m^2) from `p` to triangle `t0 t1 t2`.
#[inline]
pub fn point_triangle_squared<T: Real>(p: &Vector3<T>, t: [&Vector3<T>; 3]) -> T {
    let case = point_triangle_case(&re3(p), [&re3(t[0]), &re3(t[1]), &re3(t[2])]);
    point_triangle_squared_in(p, t, case)
}

/// The case of the segment-segment distance between `a0 a1` and `b0 b1` (value parts).
#[inline]
pub fn segment_segment_case(a: [&Vector3<f64>; 2], b: [&Vector3<f64>; 2]) -> SegmentSegmentCase {
    let (ea, eb) = (a[1] - a[0], b[1] - b[0]);
    let n = ea.cross(&eb);
    let (aa, bb) = (ea.dot(&ea), eb.dot(&eb));
    let nn = n.dot(&n);
    if nn > PARALLEL_SIN2 * aa * bb && nn > 0.0 {
        // Closest points of the two lines: a0 + s ea, b0 + t eb.
        let r = b[0] - a[0];
        let s = r.cross(&eb).dot(&n) / nn;
        let t = r.cross(&ea).dot(&n) / nn;
        if s > 0.0 && s < 1.0 && t > 0.0 && t < 1.0 {
            return SegmentSegmentCase::Interior;
        }
    }
    // Otherwise the minimum lies on the boundary of the parameter square: one endpoint
    // against the other segment.
    let mut best = (f64::INFINITY, SegmentSegmentCase::Interior);
    for k in 0..2 {
        let c = point_segment_case(a[k], b[0], b[1]);
        let d = point_segment_squared_in(a[k], b[0], b[1], c);
        if d < best.0 {
            best = (d, SegmentSegmentCase::EndA(k, c));
        }
        let c = point_segment_case(b[k], a[0], a[1]);
        let d = point_segment_squared_in(b[k], a[0], a[1], c);
        if d < best.0 {
            best = (d, SegmentSegmentCase::EndB(k, c));
        }
    }
    best.1
}

/// Squared distance between segments `a` and `b` in the given case.
#[inline(always)]
pub fn segment_segment_squared_in<T: Real>(a: [&Vector3<T>; 2], b: [&Vector3<T>; 2], case: SegmentSegmentCase) -> T {
    match case {
        SegmentSegmentCase::Interior => {
            let n = (a[1] - a[0]).cross(&(b[1] - b[0]));
            let h = dot(&n, &(b[0] - a[0]));
            h * h / dot(&n, &n)
        }
        SegmentSegmentCase::EndA(k, c) => point_segment_squared_in(a[k], b[0], b[1], c),
        SegmentSegmentCase::EndB(k, c) => point_segment_squared_in(b[k], a[0], a[1], c),
    }
}

/// Squared distance (m^2) between segments `a0 a1` and `b0 b1`.
#[inline]
pub fn segment_segment_squared<T: Real>(a: [&Vector3<T>; 2], b: [&Vector3<T>; 2]) -> T {
    let case = segment_segment_case([&re3(a[0]), &re3(a[1])], [&re3(b[0]), &re3(b[1])]);
    segment_segment_squared_in(a, b, case)
}

/// IPC's mollifier threshold `eps_x = 1e-3 |e_a|^2 |e_b|^2` (m^4) of two edges at rest.
#[inline]
pub fn mollifier_threshold(a: [&Vector3<f64>; 2], b: [&Vector3<f64>; 2]) -> f64 {
    1e-3 * (a[1] - a[0]).norm_squared() * (b[1] - b[0]).norm_squared()
}

/// IPC's edge-edge mollifier `e_k = (c / eps_x) (2 - c / eps_x)` for `c = |e_a x e_b|^2 <
/// eps_x`, 1 otherwise (dimensionless; C1 at `c = eps_x`, 0 for parallel edges).
/// `eps_x` from [`mollifier_threshold`] of the rest shape.
#[inline(always)]
pub fn edge_edge_mollifier<T: Real>(a: [&Vector3<T>; 2], b: [&Vector3<T>; 2], eps_x: f64) -> T {
    let n = (a[1] - a[0]).cross(&(b[1] - b[0]));
    let c = dot(&n, &n);
    if c.re() >= eps_x {
        T::one()
    } else {
        let r = c / eps_x;
        r * (-r + 2.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diff::{Stencil, ad, fd, node};
    use nalgebra::SVector;

    fn rng(s: &mut u64) -> f64 {
        *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*s >> 11) as f64) / ((1u64 << 53) as f64)
    }
    fn rv(s: &mut u64, scale: f64) -> Vector3<f64> {
        Vector3::new(rng(s) - 0.5, rng(s) - 0.5, rng(s) - 0.5) * scale
    }

    /// Brute-force point-triangle squared distance: the minimum over a fine barycentric grid,
    /// refined by golden-section-free local sampling (an upper bound converging from above).
    fn brute_pt(p: &Vector3<f64>, t: [&Vector3<f64>; 3]) -> f64 {
        let m = 400;
        let mut best = f64::INFINITY;
        let mut arg = (0.0, 0.0);
        for i in 0..=m {
            for j in 0..=(m - i) {
                let (u, v) = (i as f64 / m as f64, j as f64 / m as f64);
                let x = t[0] + (t[1] - t[0]) * u + (t[2] - t[0]) * v;
                let d = (p - x).norm_squared();
                if d < best {
                    best = d;
                    arg = (u, v);
                }
            }
        }
        // Local refinement on a finer grid around the best sample.
        let h = 1.0 / m as f64;
        for i in -50..=50 {
            for j in -50..=50 {
                let (u, v) = (arg.0 + i as f64 * h / 50.0, arg.1 + j as f64 * h / 50.0);
                if u < 0.0 || v < 0.0 || u + v > 1.0 {
                    continue;
                }
                let x = t[0] + (t[1] - t[0]) * u + (t[2] - t[0]) * v;
                best = best.min((p - x).norm_squared());
            }
        }
        best
    }

    /// Brute-force segment-segment squared distance: for each of many `s`, the exact
    /// point-segment distance (closed form: clamp of the projection) of `a(s)` to `b`.
    fn brute_ss(a: [&Vector3<f64>; 2], b: [&Vector3<f64>; 2]) -> f64 {
        let eb = b[1] - b[0];
        let f = |s: f64| {
            let x = a[0] + (a[1] - a[0]) * s;
            let t = ((x - b[0]).dot(&eb) / eb.norm_squared()).clamp(0.0, 1.0);
            (x - b[0] - eb * t).norm_squared()
        };
        // f is convex in s: ternary search.
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..200 {
            let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
            if f(m1) < f(m2) { hi = m2 } else { lo = m1 }
        }
        f(0.5 * (lo + hi)).min(f(0.0)).min(f(1.0))
    }

    /// On random configurations (points above, beside and beyond triangles: every case),
    /// the point-triangle squared distance equals the brute-force minimum over the triangle
    /// to 1e-9 of the triangle's squared size, and every case occurs.
    #[test]
    fn point_triangle_matches_brute_force() {
        let mut s = 11u64;
        let mut seen = std::collections::HashSet::new();
        for _ in 0..300 {
            let t = [rv(&mut s, 1.0), rv(&mut s, 1.0), rv(&mut s, 1.0)];
            let p = rv(&mut s, 2.0);
            let tr = [&t[0], &t[1], &t[2]];
            let d = point_triangle_squared(&p, tr);
            let c = point_triangle_case(&p, tr);
            seen.insert(match c {
                PointTriangleCase::Face => "face",
                PointTriangleCase::Edge(_, PointSegmentCase::Interior) => "edge",
                PointTriangleCase::Edge(..) => "corner",
            });
            let b = brute_pt(&p, tr);
            assert!(b >= d - 1e-12, "{c:?}: {d} above the brute force {b}");
            assert!((b - d).abs() < 1e-9, "{c:?}: {d} vs brute force {b}");
        }
        assert_eq!(seen.len(), 3, "cases seen: {seen:?}");
    }

    /// Closed forms: a point above a triangle's interior is at its height; beside an edge, at
    /// the edge's perpendicular distance; beyond a corner, at the corner distance.
    #[test]
    fn point_triangle_closed_forms() {
        let t = [Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)];
        let tr = [&t[0], &t[1], &t[2]];
        let cases = [
            (Vector3::new(0.2, 0.2, 0.3), 0.09, PointTriangleCase::Face),
            (Vector3::new(0.5, -0.4, 0.3), 0.25, PointTriangleCase::Edge(0, PointSegmentCase::Interior)),
            (Vector3::new(-1.0, -2.0, 2.0), 9.0, PointTriangleCase::Edge(0, PointSegmentCase::End0)),
            (Vector3::new(1.0, 1.0, 0.0), 0.5, PointTriangleCase::Edge(1, PointSegmentCase::Interior)),
        ];
        for (p, d, c) in cases {
            assert!((point_triangle_squared(&p, tr) - d).abs() < 1e-15, "{p:?}");
            let got = point_triangle_case(&p, tr);
            // The corner case may be named by either edge that ends there.
            if !matches!(c, PointTriangleCase::Edge(_, PointSegmentCase::End0)) {
                assert_eq!(got, c, "{p:?}");
            }
        }
    }

    /// Random segment pairs (including nearly parallel and exactly parallel ones): the
    /// segment-segment squared distance equals a ternary-search minimum to 1e-12.
    #[test]
    fn segment_segment_matches_brute_force() {
        let mut s = 5u64;
        let mut interior = 0;
        for i in 0..600 {
            let a = [rv(&mut s, 1.0), rv(&mut s, 1.0)];
            let mut b = [rv(&mut s, 1.0), rv(&mut s, 1.0)];
            if i % 5 == 0 {
                // Parallel (exactly or nearly) to a, shifted.
                let off = rv(&mut s, 0.5);
                let k = 0.3 + rng(&mut s);
                b = [a[0] + off, a[0] + off + (a[1] - a[0]) * k + rv(&mut s, 1e-9 * (i % 2) as f64)];
            }
            let (ar, br) = ([&a[0], &a[1]], [&b[0], &b[1]]);
            let d = segment_segment_squared(ar, br);
            if segment_segment_case(ar, br) == SegmentSegmentCase::Interior {
                interior += 1;
            }
            let bf = brute_ss(ar, br);
            assert!((bf - d).abs() < 1e-12, "pair {i}: {d} vs brute force {bf}");
        }
        assert!(interior > 50, "{interior} interior cases");
    }

    /// The squared distance of a stencil of 4 nodes: point-triangle (node 0 against 1 2 3) or
    /// edge-edge (0 1 against 2 3), to differentiate the generic functions by AD.
    struct Dist(bool);
    impl Stencil<12> for Dist {
        type Rest = ();
        fn name(&self) -> &'static str {
            "distance"
        }
        fn energy<T: Real>(&self, x: &SVector<T, 12>, _: &()) -> T {
            let v = [node(x, 0), node(x, 1), node(x, 2), node(x, 3)];
            if self.0 {
                point_triangle_squared(&v[0], [&v[1], &v[2], &v[3]])
            } else {
                segment_segment_squared([&v[0], &v[1]], [&v[2], &v[3]])
            }
        }
    }

    /// AD gradient and Hessian of each case's squared distance agree with central finite
    /// differences (relative 1e-5: the line-line case's derivatives grow like 1/sin of the
    /// edges' angle, and with them the differences' truncation error) on random configurations away from case boundaries
    /// (the case is the same at every FD sample).
    #[test]
    fn squared_distance_derivatives_match_finite_differences() {
        let mut s = 3u64;
        let mut checked = std::collections::HashSet::new();
        for pt in [true, false] {
            let mut n = 0;
            while n < 200 {
                let x = SVector::<f64, 12>::from_fn(|_, _| rng(&mut s) - 0.5);
                let v = |x: &SVector<f64, 12>| [node(x, 0), node(x, 1), node(x, 2), node(x, 3)];
                let case = |x: &SVector<f64, 12>| {
                    let v = v(x);
                    if pt {
                        format!("{:?}", point_triangle_case(&v[0], [&v[1], &v[2], &v[3]]))
                    } else {
                        format!("{:?}", segment_segment_case([&v[0], &v[1]], [&v[2], &v[3]]))
                    }
                };
                let c = case(&x);
                let h = 1e-5;
                // Skip configurations whose case changes within the FD stencil.
                let stable = (0..12).all(|i| {
                    let mut y = x;
                    y[i] += 2.0 * h;
                    let mut z = x;
                    z[i] -= 2.0 * h;
                    case(&y) == c && case(&z) == c
                });
                if !stable {
                    continue;
                }
                n += 1;
                checked.insert(c.clone());
                let a = ad(&Dist(pt), &x, &());
                let f = fd::derivs(&Dist(pt), &x, &(), h);
                let gs = a.grad.amax().max(1e-3);
                let hs = a.hess.amax().max(1e-3);
                assert!((a.grad - f.grad).amax() < 1e-5 * gs, "{c}: gradient {:e}", (a.grad - f.grad).amax());
                assert!((a.hess - f.hess).amax() < 1e-5 * hs, "{c}: Hessian {:e}", (a.hess - f.hess).amax());
            }
        }
        // Face, edge interiors and corners; interior and endpoint edge-edge cases.
        assert!(checked.iter().any(|c| c == "Face") && checked.iter().any(|c| c == "Interior"), "{checked:?}");
        assert!(checked.iter().any(|c| c.contains("End0") || c.contains("End1")), "{checked:?}");
    }

    /// The mollifier is 0 for parallel edges, 1 beyond eps_x, continuous and C1 at eps_x.
    #[test]
    fn mollifier_is_c1_and_vanishes_for_parallel_edges() {
        let a = [Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0)];
        let eps = mollifier_threshold([&a[0], &a[1]], [&a[0], &a[1]]);
        assert!((eps - 1e-3).abs() < 1e-18);
        let at = |theta: f64| {
            let b = [Vector3::new(0.0, 0.0, 1.0), Vector3::new(theta.cos(), theta.sin(), 1.0)];
            edge_edge_mollifier([&a[0], &a[1]], [&b[0], &b[1]], eps)
        };
        assert_eq!(at(0.0), 0.0);
        assert_eq!(at(0.5), 1.0);
        // c = sin^2(theta) = eps at theta_c; slope in c is (2 - 2c/eps)/eps = 0 there.
        let tc = eps.sqrt().asin();
        assert!((at(tc * (1.0 - 1e-9)) - 1.0).abs() < 1e-12);
        // Small angles: e_k = (c/eps)(2 - c/eps) with c = sin^2.
        let t = 0.3 * tc;
        let c = t.sin().powi(2) / eps;
        assert!((at(t) - c * (2.0 - c)).abs() < 1e-14);
    }
}
