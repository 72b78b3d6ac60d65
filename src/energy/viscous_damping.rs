//! Viscous damping per node: the force `f_i = -c_i v_i` (N) on node `i` moving at `v_i`
//! (m/s), with either `c_i = eta A_i` (a viscous medium: `eta` in Pa s/m = N s/m^3 per unit
//! area, `A_i` the node's rest area share, area / 3 of each triangle around it) or
//! `c_i = c m_i` (mass-proportional: `c` in 1/s, `m_i` the lumped node mass in kg).
//!
//! Written as the dissipation potential of the step ([`crate::energy::step`]): with the
//! scheme's velocity form `v(y) = alpha (y - y_v)` of the step's unknown `y`, the force is
//! the gradient of `psi(y) = c_i alpha / 2 |y_i - y_v,i|^2` (J), which vanishes in a static
//! solve (`alpha = 0`) and is left out of the stored energies ([`Stencil::DISSIPATIVE`]).
//! Newton's merit and line search stay exact. Mass-proportional damping reproduces
//! `stepper.damping = c` exactly (the same potential, assembled as a term); a node's modal
//! damping ratio is then `zeta = c / (2 omega)`, and every mode's amplitude decays as
//! `exp(-c t / 2)`.
//!
//! Scene: `{ kind = "viscous_damping", eta = 0.5 }` or `{ kind = "viscous_damping", c = 3.0,
//! select = { x_min = 0.05 } }` (exactly one of `eta` and `c`; `select` optional, the node
//! selector of `boundary.fix` without `axes`: default every node). Stencil: one node (N = 3);
//! not translation invariant.
//!
//! This file and one line in [`crate::energy::Registry::builtin`] ([`crate::kinds`]) are the whole term.

use super::registry::{TermContext, TermKind};
use super::{ElasticTerm, EnergyError, NodeTerm, Stencil, StepData};
use crate::bc::FixSelector;
use crate::diff::real::{Real, node};
use crate::mesh::TriMesh;
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

/// The damper of one node.
#[derive(Clone, Copy, Debug, Default)]
pub struct ViscousDamping;

/// Rest data of one node's damper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViscousDampingRest {
    /// The damping coefficient `c_i` (kg/s = N s/m) of the node.
    pub coefficient: f64,
    /// `alpha` (1/s) of the solve's velocity form (0 until a solve sets it).
    pub alpha: f64,
    /// `y_v` (m) of the node's velocity form.
    pub origin: [f64; 3],
}

impl Stencil<3> for ViscousDamping {
    type Rest = ViscousDampingRest;
    const STEP_DEPENDENT: bool = true;
    const DISSIPATIVE: bool = true;

    fn name(&self) -> &'static str {
        "viscous_damping"
    }

    /// `c_i alpha / 2 |x - y_v|^2` (J): its gradient is `c_i v` (N), the force `-c_i v`.
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &ViscousDampingRest) -> T {
        let o = Vector3::new(T::from_f64(r.origin[0]), T::from_f64(r.origin[1]), T::from_f64(r.origin[2]));
        let d = node(x, 0) - o;
        d.dot(&d) * (0.5 * r.coefficient * r.alpha)
    }

    #[inline(always)]
    fn rest_in_step(&self, rest: &ViscousDampingRest, nodes: &[usize], step: &StepData) -> ViscousDampingRest {
        ViscousDampingRest { alpha: step.alpha, origin: step.velocity_origin_of(nodes[0]), ..*rest }
    }
}

/// `{ kind = "viscous_damping", eta = .. | c = .., select = {..} }`: exactly one of `eta` and
/// `c`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViscousDampingParams {
    /// Viscous coefficient per unit area `eta` (Pa s/m = N s/m^3), finite and >= 0: the
    /// force on node `i` is `-eta A_i v_i`, `A_i` its rest area share (m^2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta: Option<f64>,
    /// Mass-proportional coefficient `c` (1/s), finite and >= 0: the force on node `i` is
    /// `-c m_i v_i`, `m_i` its lumped mass (kg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c: Option<f64>,
    /// The damped nodes (a selector as in `boundary.fix`, without `axes`); default every
    /// node.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub select: Option<FixSelector>,
}

/// Each node's rest area share (m^2): area / 3 of every triangle of `mesh` around it.
pub fn node_area_shares(mesh: &TriMesh) -> Vec<f64> {
    let mut a = vec![0.0; mesh.n_nodes()];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let third = mesh.triangle_area(t) / 3.0;
        for &v in tri {
            a[v] += third;
        }
    }
    a
}

/// A located parameter error of kind `kind`: key `field`, what is wrong.
pub(crate) fn param_error(kind: &str, field: &str, message: String) -> EnergyError {
    EnergyError::Params { kind: kind.to_string(), field: Some(field.to_string()), message }
}

/// `value` (unit `unit`, empty for a dimensionless key) of key `field` must be finite and
/// >= 0.
pub(crate) fn non_negative(kind: &str, field: &str, unit: &str, value: f64) -> Result<f64, EnergyError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        let unit = if unit.is_empty() { String::new() } else { format!(" {unit}") };
        Err(param_error(kind, field, format!("{field} = {value}{unit} is invalid: expected a finite value >= 0")))
    }
}

/// The nodes a term's optional `select` picks on `mesh` (every node without one), or a
/// located error (`select`, `select.tol`, ...).
pub(crate) fn selected_nodes(
    kind: &str,
    select: Option<&FixSelector>,
    mesh: &TriMesh,
) -> Result<Vec<usize>, EnergyError> {
    match select {
        None => Ok((0..mesh.n_nodes()).collect()),
        Some(s) if s.axes.is_some() => {
            Err(param_error(kind, "select.axes", "`axes` applies to boundary.fix only".into()))
        }
        Some(s) => s.select(mesh, "select").map_err(|e| EnergyError::Params {
            kind: kind.to_string(),
            message: format!("{}: {}", e.key, e.message),
            field: Some(e.key),
        }),
    }
}

impl TermKind for ViscousDamping {
    const KIND: &'static str = "viscous_damping";
    const SUMMARY: &'static str = "viscous damping f = -eta A_i v_i (eta in Pa s/m) or -c m_i v_i (c in 1/s), \
         a dissipation potential of the step; select = {..} (default all nodes)";
    type Params = ViscousDampingParams;

    fn build(p: &ViscousDampingParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        let kind = Self::KIND;
        let per_node: Vec<f64> = match (p.eta, p.c) {
            (Some(eta), None) => {
                let eta = non_negative(kind, "eta", "Pa s/m", eta)?;
                node_area_shares(ctx.mesh).into_iter().map(|a| eta * a).collect()
            }
            (None, Some(c)) => {
                let c = non_negative(kind, "c", "1/s", c)?;
                ctx.masses.iter().map(|m| c * m).collect()
            }
            (Some(_), Some(_)) => {
                return Err(param_error(
                    kind,
                    "c",
                    "give exactly one of `eta` (Pa s/m, per area) and `c` (1/s, per mass), not both".into(),
                ));
            }
            (None, None) => {
                return Err(EnergyError::Params {
                    kind: kind.to_string(),
                    field: None,
                    message: "give exactly one of `eta` (Pa s/m, per area) and `c` (1/s, per mass)".into(),
                });
            }
        };
        let nodes: Vec<[usize; 1]> =
            selected_nodes(kind, p.select.as_ref(), ctx.mesh)?.into_iter().map(|i| [i]).collect();
        let rest = nodes
            .iter()
            .map(|[i]| ViscousDampingRest {
                coefficient: per_node.get(*i).copied().unwrap_or(0.0),
                alpha: 0.0,
                origin: [0.0; 3],
            })
            .collect();
        Ok(Box::new(NodeTerm::new(ViscousDamping, &nodes, rest, ctx.mesh.n_nodes())?.with_step(ctx.step)))
    }
}

#[cfg(all(test, feature = "testing"))]
mod tests {
    use super::*;
    use crate::energy::TermSpec;
    use crate::mesh::generate;
    use crate::model::{MassSpec, Material, Model};
    use crate::testing::proptest::prelude::*;

    /// A node within 1 cm of its velocity origin, c_i log-uniform in [1e-4, 1e2] kg/s, alpha
    /// in [1, 1e4] 1/s.
    fn cases() -> impl Strategy<Value = (SVector<f64, 3>, ViscousDampingRest)> {
        (
            prop::array::uniform3(-1e-2..1e-2f64),
            prop::array::uniform3(-1e-2..1e-2f64),
            crate::testing::log_uniform(1e-4, 1e2),
            crate::testing::log_uniform(1.0, 1e4),
        )
            .prop_map(|(x, origin, coefficient, alpha)| {
                (SVector::from(x), ViscousDampingRest { coefficient, alpha, origin })
            })
    }

    // A dissipation potential of a moving node: no rest state, no rigid-motion symmetry;
    // AD against num-dual and finite differences and Hessian symmetry apply.
    crate::stencil_property_tests!(viscous_damping_props, ViscousDamping, 3, cases());

    /// A TOML table from its text.
    pub(crate) fn table(text: &str) -> toml::Value {
        toml::Value::Table(text.parse().unwrap())
    }

    fn mesh() -> TriMesh {
        generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap()
    }

    #[test]
    fn coefficients_from_area_or_mass_on_the_selected_nodes() {
        // 2 cm square, 3 x 3 nodes, alternating diagonals: 8 triangles of 5e-5 m^2. Node 4 (the
        // centre) touches 4 of them: A_4 = 4 x 5e-5 / 3; the total area share is the area.
        let a = node_area_shares(&mesh());
        assert!((a.iter().sum::<f64>() - 4e-4).abs() < 1e-18, "{a:?}");
        let build = |spec: TermSpec| {
            Model::builder(mesh(), Material::new(1e6, 1e-3)).mass(MassSpec::Density(1000.0)).term(spec).build().unwrap()
        };
        let m = build(TermSpec::new("viscous_damping").param("eta", 2.0));
        assert!(m.terms()[0].is_dissipative() && m.terms()[0].depends_on_step());
        assert_eq!(m.terms()[0].len(), 9);
        // The static data (alpha = 0): no force, no energy.
        let q = m.initial_positions().to_vec();
        assert_eq!(m.terms()[0].energy(&q), 0.0);
        // Velocity form alpha = 100 1/s, node 4 moving at v = alpha (q - y_v) = (0, 0, 1) m/s:
        // force -eta A_4 v on node 4, energy c alpha/2 |dy|^2 = eta A_4 |v|^2 / (2 alpha).
        m.step_data().update(|s| {
            *s = StepData::at_rest(&q);
            s.alpha = 100.0;
            s.velocity_origin[3 * 4 + 2] -= 0.01;
        });
        let mut g = vec![0.0; q.len()];
        let e = m.terms()[0].add_gradient(&q, &mut g).unwrap();
        let expected = 2.0 * a[4];
        assert!((g[14] - expected).abs() < 1e-15 * expected, "{} vs {expected}", g[14]);
        assert!((e - expected / 200.0).abs() < 1e-15 * expected);
        assert_eq!(g.iter().filter(|x| **x != 0.0).count(), 1);
        // Mass-proportional, on the nodes with x >= 0.01 m only (6 of 9).
        let m = build(TermSpec::new("viscous_damping").param("c", 3.0).param("select", table("x_min = 0.01")));
        assert_eq!(m.terms()[0].len(), 6);
        m.step_data().update(|s| {
            *s = StepData::at_rest(&q);
            s.alpha = 100.0;
            for y in s.velocity_origin.iter_mut() {
                *y -= 0.01;
            }
        });
        let mut g = vec![0.0; q.len()];
        m.terms()[0].add_gradient(&q, &mut g).unwrap();
        for i in 0..9 {
            let expected = if mesh().positions[i].x >= 0.01 - 1e-12 { 3.0 * m.masses()[i] } else { 0.0 };
            assert!((g[3 * i] - expected).abs() < 1e-15, "node {i}: {} vs {expected}", g[3 * i]);
        }
    }

    #[test]
    fn bad_parameters_are_located_errors() {
        let build = |spec: TermSpec| {
            Model::builder(mesh(), Material::new(1e6, 1e-3))
                .mass(MassSpec::Density(1000.0))
                .term(spec)
                .build()
                .unwrap_err()
        };
        let e = build(TermSpec::new("viscous_damping"));
        assert_eq!(e.key(), "terms.0");
        assert!(e.to_string().ends_with("give exactly one of `eta` (Pa s/m, per area) and `c` (1/s, per mass)"), "{e}");
        let e = build(TermSpec::new("viscous_damping").param("eta", 1.0).param("c", 1.0));
        assert_eq!(e.key(), "terms.0.c");
        let e = build(TermSpec::new("viscous_damping").param("eta", -1.0));
        assert_eq!(e.key(), "terms.0.eta");
        assert!(e.to_string().ends_with("eta = -1 Pa s/m is invalid: expected a finite value >= 0"), "{e}");
        let e = build(TermSpec::new("viscous_damping").param("c", f64::NAN));
        assert_eq!(e.key(), "terms.0.c");
        let e = build(TermSpec::new("viscous_damping").param("c", 1.0).param("select", table("x_min = 1.0")));
        assert_eq!(e.key(), "terms.0.select");
        assert!(e.to_string().contains("select: selector (x >= 1) selects no node"), "{e}");
        let e = build(
            TermSpec::new("viscous_damping").param("c", 1.0).param("select", table("x_min = 0.0\naxes = [\"z\"]")),
        );
        assert_eq!(e.key(), "terms.0.select.axes");
        let e = build(TermSpec::new("viscous_damping").param("etta", 1.0));
        assert_eq!(e.key(), "terms.0.etta");
    }
}
