//! Node tethers: `E = 1/2 k |x - x_rest|^2` per tethered node, a linear spring of stiffness
//! `k` (N/m) tying the node to its rest position.
//!
//! A soft support: it removes the rigid-body modes of a free-floating sheet (a static solve
//! of an unsupported sheet is singular without it) and holds nodes near a place without
//! fixing their DOFs. Scene: `{ kind = "tether", stiffness = 10.0, nodes = [0, 4] }`
//! (`nodes` optional: every node). Stencil: one node (N = 3); not translation invariant.
//!
//! This file and one line in [`crate::energy::Registry::builtin`] ([`crate::kinds`]) are the whole term.

use super::registry::{TermContext, TermKind};
use super::{ElasticTerm, EnergyError, NodeTerm, Stencil};
use crate::diff::real::{Real, node};
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

/// The tether of one node.
#[derive(Clone, Copy, Debug, Default)]
pub struct Tether;

/// Rest data of one tether.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TetherRest {
    /// The anchor: the node's rest position (m).
    pub anchor: [f64; 3],
    /// Stiffness `k` (N/m).
    pub stiffness: f64,
}

impl Stencil<3> for Tether {
    type Rest = TetherRest;

    fn name(&self) -> &'static str {
        "tether"
    }

    /// `1/2 k |x - anchor|^2` (J).
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 3>, rest: &TetherRest) -> T {
        let a = rest.anchor;
        let d = node(x, 0) - Vector3::new(T::from_f64(a[0]), T::from_f64(a[1]), T::from_f64(a[2]));
        d.dot(&d) * (0.5 * rest.stiffness)
    }
}

/// `{ kind = "tether", stiffness = .., nodes = [..] }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TetherParams {
    /// Stiffness `k` (N/m) of every tether, finite and > 0 (required).
    pub stiffness: f64,
    /// The tethered nodes (0-based); default every node.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nodes: Option<Vec<usize>>,
}

impl TermKind for Tether {
    const KIND: &'static str = "tether";
    const SUMMARY: &'static str =
        "node tethers E = 1/2 k |x - x_rest|^2; stiffness = k (N/m), nodes = [...] (default all)";
    type Params = TetherParams;

    fn build(p: &TetherParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        if !(p.stiffness.is_finite() && p.stiffness > 0.0) {
            return Err(EnergyError::InvalidParameter {
                what: "stiffness (N/m)".into(),
                value: p.stiffness,
                expected: "a finite value > 0".into(),
            });
        }
        let n = ctx.mesh.n_nodes();
        let nodes: Vec<[usize; 1]> = match &p.nodes {
            Some(list) => list.iter().map(|&i| [i]).collect(),
            None => (0..n).map(|i| [i]).collect(),
        };
        // Out-of-range nodes are reported by NodeTerm::new (which node, which stencil).
        let rest = nodes
            .iter()
            .map(|[i]| {
                let x = ctx.mesh.positions.get(*i).copied().unwrap_or_else(Vector3::zeros);
                TetherRest { anchor: [x.x, x.y, x.z], stiffness: p.stiffness }
            })
            .collect();
        Ok(Box::new(NodeTerm::new(Tether, &nodes, rest, n)?))
    }
}

#[cfg(all(test, feature = "testing"))]
mod tests {
    use super::*;
    use crate::energy::TermSpec;
    use crate::mesh::generate;
    use crate::model::{Material, Model};
    use crate::testing::proptest::prelude::*;
    use crate::time::{StaticSettings, StaticSolver};

    /// A node within 1 cm of its anchor, k log-uniform in [1e-2, 1e4] N/m.
    fn cases() -> impl Strategy<Value = (SVector<f64, 3>, TetherRest)> {
        (
            prop::array::uniform3(-1e-2..1e-2f64),
            prop::array::uniform3(-1e-2..1e-2f64),
            crate::testing::log_uniform(1e-2, 1e4),
        )
            .prop_map(|(x, anchor, stiffness)| (SVector::from(x), TetherRest { anchor, stiffness }))
    }

    crate::stencil_property_tests!(
        tether_props,
        Tether,
        3,
        cases(),
        rest_from = Some(|x, r| TetherRest { anchor: [x[0], x[1], x[2]], ..*r })
    );

    #[test]
    fn a_tethered_node_under_a_point_force_moves_by_f_over_k() {
        // Tethers alone (k = 50 N/m on every node), F = (0.1, -0.2, 0.3) N on node 4:
        // u = F / k = (2, -4, 6) mm exactly (the energy is quadratic), every other node at rest.
        let mesh = generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
        let model = Model::builder(mesh, Material::new(1e7, 1e-3))
            .term(TermSpec::new("tether").param("stiffness", 50.0))
            .point_force(4, [0.1, -0.2, 0.3])
            .build()
            .unwrap();
        let mut q = model.initial_positions().to_vec();
        StaticSolver::new(&model, StaticSettings::default()).unwrap().solve(&model, &mut q).unwrap();
        let q0 = model.initial_positions();
        for (d, (q, q0)) in q.iter().zip(q0).enumerate() {
            let expected = if d / 3 == 4 { [2e-3, -4e-3, 6e-3][d % 3] } else { 0.0 };
            assert!((q - q0 - expected).abs() < 1e-14, "DOF {d}: {} m, expected {expected} m", q - q0);
        }
        // Energy 1/2 k |u|^2 = 25 * 5.6e-5 = 1.4e-3 J.
        assert!((model.elastic_energy(&q) - 1.4e-3).abs() < 1e-15);
    }

    #[test]
    fn bad_parameters_are_errors_naming_the_value() {
        let mesh = generate::rectangle(2, 2, 0.01, 0.01, generate::Diagonal::Parallel).unwrap();
        let build = |spec: TermSpec| Model::builder_without_material(mesh.clone()).term(spec).build().unwrap_err();
        let e = build(TermSpec::new("tether").param("stiffness", 0.0));
        assert_eq!(e.to_string(), "term 0 (tether): stiffness (N/m) = 0 is invalid: expected a finite value > 0");
        let e =
            build(TermSpec::new("tether").param("stiffness", 1.0).param("nodes", toml::Value::Array(vec![7.into()])));
        assert_eq!(
            e.to_string(),
            "term 0 (tether): term 'tether': stencil 0 refers to node 7, but there are only 4 nodes"
        );
        assert_eq!(e.key(), "terms.0");
        // The per-term keys are checked against what the kind has: no kernel, no strain form.
        let spec = TermSpec::new("tether").param("stiffness", 1.0);
        let e = build(spec.clone().backend(crate::energy::Backend::Analytic));
        assert_eq!(e.key(), "terms.0.backend");
        assert!(e.to_string().ends_with("term 'tether' has no analytic kernel; use backend = \"ad\""), "{e}");
        let e = build(spec.hessian(crate::energy::HessianMode::GaussNewton));
        assert_eq!(e.key(), "terms.0.hessian");
        assert!(e.to_string().ends_with("does not define a strain (E = 1/2 k s^2); use hessian = \"exact\""), "{e}");
        // Only the listed nodes are tethered.
        let m = Model::builder_without_material(mesh.clone())
            .term(
                TermSpec::new("tether")
                    .param("stiffness", 1.0)
                    .param("nodes", toml::Value::Array(vec![0.into(), 3.into()])),
            )
            .build()
            .unwrap();
        assert_eq!((m.terms()[0].len(), m.terms()[0].stencil_nodes(1).as_slice()), (2, &[3usize][..]));
    }
}
