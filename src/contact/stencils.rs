//! The self-contact barrier stencils (12 coordinates each): `kappa b2(d^2, d_hat^2)` of a
//! point-triangle or an edge-edge squared distance ([`super::distance`],
//! [`super::barrier::barrier_squared`]), the edge-edge one multiplied by IPC's mollifier
//! for nearly parallel edges.
//!
//! Local node order: point-triangle `[p, t0, t1, t2]`, edge-edge `[a0, a1, b0, b1]`.
//! Pairs that share a node are never built (the broad phase, [`super::broad_phase`],
//! excludes them): their distance is 0 at every state.

use super::barrier::barrier_squared;
use super::distance::{edge_edge_mollifier, point_triangle_squared, segment_segment_squared};
use crate::diff::Stencil;
use crate::diff::real::{Real, node};
use nalgebra::SVector;

/// A point-triangle barrier `kappa b2(d^2, d_hat^2)`.
#[derive(Clone, Copy, Debug, Default)]
pub struct PointTriangleBarrier;

/// Rest data of a point-triangle barrier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointTriangleRest {
    /// Barrier stiffness `kappa` (J/m^4: the squared-distance barrier is in m^4).
    pub stiffness: f64,
    /// `d_hat^2` (m^2): the barrier is active below this squared distance.
    pub s_hat: f64,
}

impl Stencil<12> for PointTriangleBarrier {
    type Rest = PointTriangleRest;
    const TRANSLATION_INVARIANT: bool = true;

    fn name(&self) -> &'static str {
        "point_triangle"
    }

    /// `kappa b2(d^2(p, t), d_hat^2)` (J); `+inf` at contact.
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 12>, rest: &PointTriangleRest) -> T {
        let (p, t0, t1, t2) = (node(x, 0), node(x, 1), node(x, 2), node(x, 3));
        let s = point_triangle_squared(&p, [&t0, &t1, &t2]);
        barrier_squared(s, rest.s_hat) * rest.stiffness
    }
}

/// An edge-edge barrier `e_k(x) kappa b2(d^2, d_hat^2)` with IPC's mollifier `e_k`.
#[derive(Clone, Copy, Debug, Default)]
pub struct EdgeEdgeBarrier;

/// Rest data of an edge-edge barrier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeEdgeRest {
    /// Barrier stiffness `kappa` (J/m^4).
    pub stiffness: f64,
    /// `d_hat^2` (m^2).
    pub s_hat: f64,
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

    /// `e_k kappa b2(d^2(a, b), d_hat^2)` (J); 0 beyond `d_hat`, `+inf` at contact unless
    /// the edges are exactly parallel (where the mollifier vanishes).
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 12>, rest: &EdgeEdgeRest) -> T {
        let (a0, a1, b0, b1) = (node(x, 0), node(x, 1), node(x, 2), node(x, 3));
        let s = segment_segment_squared([&a0, &a1], [&b0, &b1]);
        if s.re() >= rest.s_hat {
            return T::zero();
        }
        barrier_squared(s, rest.s_hat) * edge_edge_mollifier([&a0, &a1], [&b0, &b1], rest.eps_x) * rest.stiffness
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
            (x, PointTriangleRest { stiffness, s_hat: s * f * f })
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
                (x, EdgeEdgeRest { stiffness, s_hat: s * f * f, eps_x })
            },
        )
    }

    crate::stencil_property_tests!(point_triangle_props, PointTriangleBarrier, 12, pt_cases());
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
        let rest = PointTriangleRest { stiffness: kappa, s_hat };
        assert!((PointTriangleBarrier.energy(&pt, &rest) / b - 1.0).abs() < 1e-12);
        let ee = SVector::<f64, 12>::from_column_slice(&[-1e-2, 0.0, 0.0, 1e-2, 0.0, 0.0, 0.0, -1e-2, h, 0.0, 1e-2, h]);
        let rest = EdgeEdgeRest { stiffness: kappa, s_hat, eps_x: 1e-3 * 4e-4 * 4e-4 };
        assert!((EdgeEdgeBarrier.energy(&ee, &rest) / b - 1.0).abs() < 1e-12);
        let mut far = ee;
        far[8] = d_hat;
        far[11] = d_hat;
        assert_eq!(EdgeEdgeBarrier.energy(&far, &rest), 0.0);
    }
}
