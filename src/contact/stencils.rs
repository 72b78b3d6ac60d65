//! The self-contact barrier stencils (12 coordinates each): `kappa b2(g^2, d_hat^2)` of the
//! gap `g = d - offset` of a point-triangle or an edge-edge distance `d` ([`super::distance`],
//! [`super::barrier::barrier_squared`]), the edge-edge one multiplied by IPC's mollifier
//! for nearly parallel edges. With `offset = 0` the barrier is of the squared distance
//! itself, `kappa b2(d^2, d_hat^2)` (smooth where `d` is not, at `d = 0`); with an offset
//! (the sheets' thickness) `g^2 = (sqrt(d^2) - offset)^2`, smooth wherever `g > 0`, and the
//! energy is `+inf` at `g <= 0`.
//!
//! Local node order: point-triangle `[p, t0, t1, t2]`, edge-edge `[a0, a1, b0, b1]`.
//! Pairs that share a node are never built (the broad phase, [`super::broad_phase`],
//! excludes them): their distance is 0 at every state.

use super::barrier::barrier_squared;
use super::distance::{edge_edge_mollifier, point_triangle_squared, segment_segment_squared};
use crate::diff::Stencil;
use crate::diff::real::{Real, node};
use nalgebra::SVector;

/// The squared gap `(d - offset)^2` (m^2) of a squared distance `s = d^2`; `None` (an
/// infinite energy) at `d <= offset`. `s` itself for `offset = 0` (bit for bit).
#[inline(always)]
fn squared_gap<T: Real>(s: T, offset: f64) -> Option<T> {
    if offset == 0.0 {
        return Some(s);
    }
    let g = s.sqrt() - T::from_f64(offset);
    (g.re() > 0.0).then(|| g * g)
}

/// A point-triangle barrier `kappa b2(g^2, d_hat^2)`, `g = d - offset`.
#[derive(Clone, Copy, Debug, Default)]
pub struct PointTriangleBarrier;

/// Rest data of a point-triangle barrier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointTriangleRest {
    /// Barrier stiffness `kappa` (J/m^4: the squared-distance barrier is in m^4).
    pub stiffness: f64,
    /// `d_hat^2` (m^2): the barrier is active below this squared gap.
    pub s_hat: f64,
    /// Subtracted from the distance (m, >= 0): the gap is `d - offset`.
    pub offset: f64,
}

impl Stencil<12> for PointTriangleBarrier {
    type Rest = PointTriangleRest;
    const TRANSLATION_INVARIANT: bool = true;

    fn name(&self) -> &'static str {
        "point_triangle"
    }

    /// `kappa b2(g^2, d_hat^2)` (J), `g = d(p, t) - offset`; `+inf` at `g <= 0`.
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 12>, rest: &PointTriangleRest) -> T {
        let (p, t0, t1, t2) = (node(x, 0), node(x, 1), node(x, 2), node(x, 3));
        let s = point_triangle_squared(&p, [&t0, &t1, &t2]);
        match squared_gap(s, rest.offset) {
            Some(g2) => barrier_squared(g2, rest.s_hat) * rest.stiffness,
            None => T::from_f64(f64::INFINITY),
        }
    }
}

/// An edge-edge barrier `e_k(x) kappa b2(g^2, d_hat^2)`, `g = d - offset`, with IPC's
/// mollifier `e_k`.
#[derive(Clone, Copy, Debug, Default)]
pub struct EdgeEdgeBarrier;

/// Rest data of an edge-edge barrier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeEdgeRest {
    /// Barrier stiffness `kappa` (J/m^4).
    pub stiffness: f64,
    /// `d_hat^2` (m^2).
    pub s_hat: f64,
    /// Subtracted from the distance (m, >= 0): the gap is `d - offset`.
    pub offset: f64,
    /// The mollifier threshold `eps_x = 1e-3 |e_a|^2 |e_b|^2` of the rest edges (m^4,
    /// [`super::distance::mollifier_threshold`]).
    pub eps_x: f64,
}

impl Stencil<12> for EdgeEdgeBarrier {
    type Rest = EdgeEdgeRest;
    const TRANSLATION_INVARIANT: bool = true;

    fn name(&self) -> &'static str {
        "edge_edge"
    }

    /// `e_k kappa b2(g^2, d_hat^2)` (J), `g = d(a, b) - offset`; 0 beyond `g = d_hat`, `+inf`
    /// at `g <= 0` (with `offset = 0`: at contact unless the edges are exactly parallel,
    /// where the mollifier vanishes).
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 12>, rest: &EdgeEdgeRest) -> T {
        let (a0, a1, b0, b1) = (node(x, 0), node(x, 1), node(x, 2), node(x, 3));
        let s = segment_segment_squared([&a0, &a1], [&b0, &b1]);
        let reach = rest.offset + rest.s_hat.sqrt();
        let beyond = if rest.offset == 0.0 { s.re() >= rest.s_hat } else { s.re() >= reach * reach };
        if beyond {
            return T::zero();
        }
        let Some(g2) = squared_gap(s, rest.offset) else { return T::from_f64(f64::INFINITY) };
        barrier_squared(g2, rest.s_hat) * edge_edge_mollifier([&a0, &a1], [&b0, &b1], rest.eps_x) * rest.stiffness
    }
}

#[cfg(all(test, feature = "testing"))]
mod tests {
    use super::*;
    use crate::contact::distance::mollifier_threshold;
    use crate::testing::proptest::prelude::*;
    use nalgebra::Vector3;

    fn coords() -> impl Strategy<Value = SVector<f64, 12>> {
        prop::array::uniform12(-1e-2..1e-2f64).prop_map(SVector::from)
    }

    /// Random point-triangle configurations of cm size, `d_hat` between 1.1 and 3 times the
    /// distance (the barrier active), kappa log-uniform in [1e2, 1e8] J/m^4.
    fn pt_cases() -> impl Strategy<Value = (SVector<f64, 12>, PointTriangleRest)> {
        (coords(), 1.1..3.0f64, crate::testing::log_uniform(1e2, 1e8)).prop_map(|(x, f, stiffness)| {
            let v = |k: usize| Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]);
            let s = point_triangle_squared(&v(0), [&v(1), &v(2), &v(3)]);
            (x, PointTriangleRest { stiffness, s_hat: s * f * f, offset: 0.0 })
        })
    }

    /// Random edge pairs, half of them nearly parallel (b = a's direction plus a small
    /// perturbation, so the mollifier is active), `d_hat` as for point-triangle.
    fn ee_cases() -> impl Strategy<Value = (SVector<f64, 12>, EdgeEdgeRest)> {
        (coords(), 1.1..3.0f64, crate::testing::log_uniform(1e2, 1e8), any::<bool>(), 0.3..1.5f64).prop_map(
            |(mut x, f, stiffness, parallel, k)| {
                if parallel {
                    for c in 0..3 {
                        x[9 + c] = x[6 + c] + k * (x[3 + c] - x[c]) + 0.02 * x[9 + c];
                    }
                }
                let v = |k: usize| Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]);
                let s = segment_segment_squared([&v(0), &v(1)], [&v(2), &v(3)]);
                let eps_x = mollifier_threshold([&v(0), &v(1)], [&v(2), &v(3)]);
                (x, EdgeEdgeRest { stiffness, s_hat: s * f * f, offset: 0.0, eps_x })
            },
        )
    }

    /// As [`pt_cases`] with an offset of 10 to 50 % of the distance (a thickness), `d_hat`
    /// 1.1 to 3 times the gap. (Larger offsets leave gaps so small against the coordinates'
    /// scale that central differences' truncation error, not AD, exceeds the tolerance near
    /// the distance's case boundaries; as for the plain pairs, sampled far more often such
    /// boundaries are hit.)
    fn pt_offset_cases() -> impl Strategy<Value = (SVector<f64, 12>, PointTriangleRest)> {
        (pt_cases(), 0.1..0.5f64, 1.1..3.0f64).prop_map(|((x, r), o, f)| {
            let d = pt_distance(&x);
            let offset = o * d;
            (x, PointTriangleRest { offset, s_hat: ((d - offset) * f).powi(2), ..r })
        })
    }

    fn pt_distance(x: &SVector<f64, 12>) -> f64 {
        let v = |k: usize| Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]);
        point_triangle_squared(&v(0), [&v(1), &v(2), &v(3)]).sqrt()
    }

    /// As [`ee_cases`] with an offset of 10 to 50 % of the distance.
    fn ee_offset_cases() -> impl Strategy<Value = (SVector<f64, 12>, EdgeEdgeRest)> {
        (ee_cases(), 0.1..0.5f64, 1.1..3.0f64).prop_map(|((x, r), o, f)| {
            let v = |k: usize| Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]);
            let d = segment_segment_squared([&v(0), &v(1)], [&v(2), &v(3)]).sqrt();
            let offset = o * d;
            (x, EdgeEdgeRest { offset, s_hat: ((d - offset) * f).powi(2), ..r })
        })
    }

    crate::stencil_property_tests!(point_triangle_props, PointTriangleBarrier, 12, pt_cases());
    crate::stencil_property_tests!(point_triangle_offset_props, PointTriangleBarrier, 12, pt_offset_cases());
    crate::stencil_property_tests!(edge_edge_offset_props, EdgeEdgeBarrier, 12, ee_offset_cases(), tol_fd = 2e-5);
    // The edge-edge derivatives grow like 1/sin of the edges' angle (the line-line case) and
    // the mollifier's like 1/eps_x: on the nearly parallel half of the cases central
    // differences' truncation error reaches a few 1e-6 of the Hessian's scale.
    crate::stencil_property_tests!(edge_edge_props, EdgeEdgeBarrier, 12, ee_cases(), tol_fd = 2e-5);

    /// Closed form: a point at height h above a triangle's interior has energy
    /// `kappa b2(h^2, d_hat^2)`; a crossing pair of edges at distance h likewise (mollifier
    /// 1 for perpendicular edges); 0 at and beyond d_hat.
    #[test]
    fn energies_match_the_barrier_of_the_closed_form_distance() {
        let (h, d_hat, kappa) = (2e-4, 1e-3, 1e6);
        let s_hat = d_hat * d_hat;
        let b = -(h * h - s_hat).powi(2) * (h * h / s_hat).ln() * kappa;
        let pt =
            SVector::<f64, 12>::from_column_slice(&[0.2e-2, 0.2e-2, h, 0.0, 0.0, 0.0, 1e-2, 0.0, 0.0, 0.0, 1e-2, 0.0]);
        let rest = PointTriangleRest { stiffness: kappa, s_hat, offset: 0.0 };
        assert!((PointTriangleBarrier.energy(&pt, &rest) / b - 1.0).abs() < 1e-12);
        let ee = SVector::<f64, 12>::from_column_slice(&[-1e-2, 0.0, 0.0, 1e-2, 0.0, 0.0, 0.0, -1e-2, h, 0.0, 1e-2, h]);
        let rest = EdgeEdgeRest { stiffness: kappa, s_hat, offset: 0.0, eps_x: 1e-3 * 4e-4 * 4e-4 };
        assert!((EdgeEdgeBarrier.energy(&ee, &rest) / b - 1.0).abs() < 1e-12);
        let mut far = ee;
        far[8] = d_hat;
        far[11] = d_hat;
        assert_eq!(EdgeEdgeBarrier.energy(&far, &rest), 0.0);
        // With an offset o the barrier is of the gap h - o: the point at height h + o has the
        // energy of the point at h without it; at h <= o it is infinite, at h + o >= d_hat + o 0.
        let o = 3e-4;
        let mut up = pt;
        up[2] = h + o;
        let rest = PointTriangleRest { stiffness: kappa, s_hat, offset: o };
        assert!((PointTriangleBarrier.energy(&up, &rest) / b - 1.0).abs() < 1e-9);
        up[2] = o;
        assert_eq!(PointTriangleBarrier.energy(&up, &rest), f64::INFINITY);
        up[2] = d_hat + o;
        assert_eq!(PointTriangleBarrier.energy(&up, &rest), 0.0);
        let mut ee_up = ee;
        ee_up[8] = h + o;
        ee_up[11] = h + o;
        let rest = EdgeEdgeRest { stiffness: kappa, s_hat, offset: o, eps_x: 1e-3 * 4e-4 * 4e-4 };
        assert!((EdgeEdgeBarrier.energy(&ee_up, &rest) / b - 1.0).abs() < 1e-9);
        ee_up[8] = 0.5 * o;
        ee_up[11] = 0.5 * o;
        assert_eq!(EdgeEdgeBarrier.energy(&ee_up, &rest), f64::INFINITY);
    }
}
