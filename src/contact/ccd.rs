//! Continuous collision detection: a conservative time of impact of a point-triangle or
//! edge-edge pair under linear motion, by additive CCD (ACCD, Li et al. 2021,
//! "Codimensional Incremental Potential Contact").
//!
//! The pair moves from `x` to `x + t dx`, `t in [0, t_max]`. With the displacements taken
//! relative to their mean, `l_p` (the sum of the largest displacement on each side) bounds
//! how fast the pair's distance can shrink per unit `t`; advancing by `0.9 d / l_p` from a
//! state at distance `d` can therefore never reach contact. ACCD advances so until the
//! distance has fallen below [`RESCALE`] times its starting value `d_0` and returns the last
//! time before that: on `[0, toi]` the distance stays positive and at `toi` it is at least
//! `RESCALE d_0` (the stated minimum separation: 10 % of the pair's distance at the start
//! of the update). A pair that never closes that far returns `t_max`.

use super::distance::{point_triangle_squared, segment_segment_squared};
use nalgebra::Vector3;

/// The fraction of the starting distance ACCD keeps: the returned time of impact leaves the
/// pair at least `RESCALE d_0` apart.
pub const RESCALE: f64 = 0.1;

/// Advancement steps after which ACCD stops and returns the (safe) time reached.
pub const MAX_ITERATIONS: usize = 100_000;

/// Which pair a stencil of 4 nodes is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PairKind {
    /// `[p, t0, t1, t2]`.
    PointTriangle,
    /// `[a0, a1, b0, b1]`.
    EdgeEdge,
}

fn distance(kind: PairKind, x: &[Vector3<f64>; 4]) -> f64 {
    match kind {
        PairKind::PointTriangle => point_triangle_squared(&x[0], [&x[1], &x[2], &x[3]]),
        PairKind::EdgeEdge => segment_segment_squared([&x[0], &x[1]], [&x[2], &x[3]]),
    }
    .sqrt()
}

/// A conservative time of impact in `[0, t_max]` of the pair `x` (m) moving by `dx` (m per
/// unit `t`): the distance is positive on `[0, toi]` and at least [`RESCALE`] times the
/// starting distance at `toi`; `t_max` if the pair does not come that close by `t_max`.
/// 0 if the pair touches at the start.
pub fn additive_toi(kind: PairKind, x: &[Vector3<f64>; 4], dx: &[Vector3<f64>; 4], t_max: f64) -> f64 {
    let d0 = distance(kind, x);
    additive_toi_to(kind, x, dx, t_max, 0.0, RESCALE * d0)
}

/// ACCD for a pair with a thickness: the gap is the distance minus `offset` (m, >= 0), and
/// the returned time in `[0, t_max]` keeps the gap positive on `[0, toi]` and at least
/// `keep` (m, `0 <= keep <` the starting gap) at `toi`; `t_max` if the gap does not fall to
/// `keep` by `t_max`; 0 if the gap is not above `keep` at the start or any input is NaN or
/// infinite. [`additive_toi`] is
/// the case `offset = 0`, `keep = RESCALE d_0`.
pub fn additive_toi_to(
    kind: PairKind,
    x: &[Vector3<f64>; 4],
    dx: &[Vector3<f64>; 4],
    t_max: f64,
    offset: f64,
    keep: f64,
) -> f64 {
    let mean = (dx[0] + dx[1] + dx[2] + dx[3]) / 4.0;
    let p = dx.map(|d| d - mean);
    let n = p.map(|v| v.norm());
    let l_p = match kind {
        PairKind::PointTriangle => n[0] + n[1].max(n[2]).max(n[3]),
        PairKind::EdgeEdge => n[0].max(n[1]) + n[2].max(n[3]),
    };
    let mut gap = distance(kind, x) - offset;
    // A NaN or infinite motion or position has no safe advance (and would otherwise run
    // MAX_ITERATIONS advances of NaN): 0 at once.
    if !(gap > 0.0 && gap > keep && l_p.is_finite()) {
        return 0.0;
    }
    if l_p <= 0.0 {
        return t_max;
    }
    let mut y = *x;
    let mut t = 0.0;
    // The first advance cannot bring the gap below `keep`, the later ones not below a tenth
    // of the gap before them; one that ends below `keep` is undone.
    let mut t_l = (gap - keep) / l_p;
    for _ in 0..MAX_ITERATIONS {
        for (yi, pi) in y.iter_mut().zip(&p) {
            *yi += pi * t_l;
        }
        gap = distance(kind, &y) - offset;
        if t > 0.0 && gap < keep {
            return t;
        }
        t += t_l;
        if t >= t_max {
            return t_max;
        }
        t_l = 0.9 * gap / l_p;
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    /// A point falling onto a triangle from height 1 at unit speed hits at t = 1: the time of
    /// impact is below 1, leaves at least 10 % of the height (0.1), and is within 10 % of
    /// the exact time (ACCD stops once the gap falls below 10 %: toi in [0.8, 0.9]).
    #[test]
    fn a_falling_point_stops_short_of_the_triangle() {
        let x = [v(0.2, 0.2, 1.0), v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0)];
        let dx = [v(0.0, 0.0, -2.0), v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.0)];
        let t = additive_toi(PairKind::PointTriangle, &x, &dx, 1.0);
        let h = 1.0 - 2.0 * t;
        assert!((0.1 - 1e-12..0.2).contains(&h), "toi {t}, height left {h}");
        // Moving away or sideways beyond the triangle: no impact.
        let away = dx.map(|d| -d);
        assert_eq!(additive_toi(PairKind::PointTriangle, &x, &away, 1.0), 1.0);
        let short = [v(0.0, 0.0, -0.5), dx[1], dx[2], dx[3]];
        assert_eq!(additive_toi(PairKind::PointTriangle, &x, &short, 1.0), 1.0);
    }

    /// Issue 21 item 6: a NaN (or infinite) motion has no safe advance and returns 0 at once;
    /// before, each NaN advance ran the loop to MAX_ITERATIONS (100 000 per pair).
    #[test]
    fn a_non_finite_motion_returns_zero_at_once() {
        let x = [v(0.2, 0.2, 1.0), v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0)];
        for bad in [f64::NAN, f64::INFINITY] {
            let dx = [v(0.0, 0.0, bad), v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.0)];
            assert_eq!(additive_toi(PairKind::PointTriangle, &x, &dx, 1.0), 0.0);
            assert_eq!(additive_toi(PairKind::EdgeEdge, &x, &dx, 1.0), 0.0);
        }
    }

    /// Two crossing edges approaching along z (gap 1, closing speed 4 per unit t: contact at
    /// t = 0.25): the time of impact leaves between 10 % and 20 % of the gap; two edges that
    /// pass beside each other are not limited.
    #[test]
    fn approaching_edges_are_stopped_and_passing_ones_are_not() {
        let x = [v(-1.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.0, -1.0, 1.0), v(0.0, 1.0, 1.0)];
        let dx = [v(0.0, 0.0, 2.0), v(0.0, 0.0, 2.0), v(0.0, 0.0, -2.0), v(0.0, 0.0, -2.0)];
        let t = additive_toi(PairKind::EdgeEdge, &x, &dx, 1.0);
        let gap = 1.0 - 4.0 * t;
        assert!((0.1 - 1e-12..0.2).contains(&gap), "toi {t}, gap {gap}");
        // Edge b moves along x past the end of edge a at height 1: never closer than 1.
        let slide = [v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.0), v(5.0, 0.0, 0.0), v(5.0, 0.0, 0.0)];
        assert_eq!(additive_toi(PairKind::EdgeEdge, &x, &slide, 1.0), 1.0);
    }

    /// On random pairs and motions, the straight path to the returned time stays separated
    /// on a fine sampling (conservative), the distance at the returned time is at least
    /// RESCALE d_0, and many pairs are limited.
    #[test]
    fn random_motions_stay_separated_up_to_the_time_of_impact() {
        let mut s = 9u64;
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        let mut limited = 0;
        for i in 0..400 {
            let kind = if i % 2 == 0 { PairKind::PointTriangle } else { PairKind::EdgeEdge };
            let x = [0; 4].map(|_| v(r(), r(), r()));
            let dx = [0; 4].map(|_| v(r(), r(), r()) * 3.0);
            let d0 = distance(kind, &x);
            let t = additive_toi(kind, &x, &dx, 1.0);
            let at = |t: f64| {
                let y = [0, 1, 2, 3].map(|k| x[k] + dx[k] * t);
                distance(kind, &y)
            };
            for k in 0..=1000 {
                let dk = at(t * k as f64 / 1000.0);
                assert!(dk > 0.0, "pair {i}: contact at {} of toi {t}", k as f64 / 1000.0);
            }
            assert!(at(t) >= RESCALE * d0 * (1.0 - 1e-12), "pair {i}: {} < {}", at(t), RESCALE * d0);
            if t < 1.0 {
                limited += 1;
            }
        }
        assert!(limited > 40, "{limited} pairs limited");
    }
}
