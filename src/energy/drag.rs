//! Fluid drag per face: a sheet moving through a fluid of density `rho_f` (kg/m^3) that
//! flows at `u_f` (m/s). On each triangle, with `v_face` the mean of its three node
//! velocities, `n` its unit normal and `A` its area, `u_n = (v_face - u_f) . n` (m/s) and
//!
//! - `law = "quadratic"` (default): `F = -1/2 rho_f C_d A u_n |u_n| n` (N), `C_d` the drag
//!   coefficient (dimensionless);
//! - `law = "linear"` (Stokes-like): `F = -c_l A u_n n` (N), `c_l` in Pa s/m = N s/m^3;
//!
//! distributed equally to the face's three nodes. Only the normal component of the relative
//! velocity is resisted (no skin friction).
//!
//! # As a potential of the step
//!
//! `n` and `A` are lagged at the start of the step ([`StepData::start`]: constant within a
//! solve). With the scheme's velocity form `v(y) = alpha (y - y_v)` of the unknown `y`,
//! `u_n = alpha w + b`, where `w = (mean(y) - mean(y_v)) . n` (m) and `b = -u_f . n` (m/s).
//! The face force is then `-dPsi/dy` of the incremental potential
//!
//! - quadratic: `Psi = k/3 (|u_n|^3 - |b|^3) / alpha`, `k = 1/2 rho_f C_d A` (kg/m);
//! - linear: `Psi = k/2 (u_n^2 - b^2) / alpha = k/2 w (alpha w + 2 b)`, `k = c_l A` (kg/s);
//!
//! (the velocity potentials `k |u|^3/3` and `k u^2/2`, divided by `alpha`, less their constant
//! part). Both are written without dividing by `alpha`: the quadratic one as
//! `k/3 w (u_n + b)(u_n^2 + |u_n||b| + b^2) / (|u_n| + |b|)` (`|s|^3 - |b|^3` factored;
//! `k/3 alpha^2 |w|^3` when `b = 0`), so a static solve (`alpha = 0`) sees the finite limit
//! `k b |b| w` (a dead load from the stream on the sheet at rest) and, without a stream,
//! nothing. Newton's merit and line search are exact: the force is the gradient of `Psi`,
//! the Hessian `2 k alpha |u_n|` (quadratic) or `k alpha` (linear) times `n n^T / 9` per node
//! pair is symmetric and positive semi-definite. The quadratic law's Hessian vanishes at
//! `u_n = 0`; the mass matrix keeps the step's Hessian definite. Like every dissipation
//! potential, the term is left out of the stored energies ([`Stencil::DISSIPATIVE`]).
//!
//! In a static solve the normals are those of the positions the solve starts from, and the
//! stream's load is not scaled by the load factor of the load steps.
//!
//! Scene: `{ kind = "drag", fluid_density = 1.2, drag_coefficient = 1.2, flow_velocity =
//! [5, 0, 0] }` or `{ kind = "drag", law = "linear", linear_coefficient = 0.5 }`. Stencil: one
//! triangle (N = 9), every triangle of the mesh; not translation invariant.
//!
//! This file and one line in [`crate::energy::Registry::builtin`] ([`crate::kinds`]) are the whole term.

use super::registry::{TermContext, TermKind};
use super::viscous_damping::{non_negative, param_error};
use super::{ElasticTerm, EnergyError, Stencil, StepData, TriangleTerm};
use crate::diff::real::{Real, node};
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

/// The drag of one triangle.
#[derive(Clone, Copy, Debug, Default)]
pub struct Drag;

/// The drag law (scene key `law`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DragLaw {
    /// `F = -1/2 rho_f C_d A u_n |u_n| n` (default).
    #[default]
    Quadratic,
    /// `F = -c_l A u_n n`.
    Linear,
}

/// Rest data of one face: the law's constants and the solve's data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DragRest {
    /// The law.
    pub law: DragLaw,
    /// Coefficient per unit area: `1/2 rho_f C_d` (kg/m^3) for the quadratic law, `c_l`
    /// (Pa s/m) for the linear one.
    pub per_area: f64,
    /// The fluid velocity `u_f` (m/s).
    pub flow: [f64; 3],
    /// `k` of the face: `per_area x A` (kg/m quadratic, kg/s linear), `A` (m^2) lagged.
    pub k: f64,
    /// `alpha` (1/s) of the solve's velocity form.
    pub alpha: f64,
    /// The face's unit normal `n`, lagged at the start of the step.
    pub normal: [f64; 3],
    /// `mean(y_v) . n` (m): the velocity origin of the face along `n`.
    pub origin_n: f64,
    /// `b = -u_f . n` (m/s).
    pub b: f64,
}

impl Stencil<9> for Drag {
    type Rest = DragRest;
    const STEP_DEPENDENT: bool = true;
    const DISSIPATIVE: bool = true;

    fn name(&self) -> &'static str {
        "drag"
    }

    /// The incremental potential `Psi` (J) of the module docs.
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 9>, r: &DragRest) -> T {
        let n = Vector3::new(T::from_f64(r.normal[0]), T::from_f64(r.normal[1]), T::from_f64(r.normal[2]));
        let w = (node(x, 0) + node(x, 1) + node(x, 2)).dot(&n) * (1.0 / 3.0) - r.origin_n;
        match r.law {
            DragLaw::Linear => w * (w * r.alpha + 2.0 * r.b) * (0.5 * r.k),
            DragLaw::Quadratic if r.b == 0.0 => w * w * w.abs() * (r.k * r.alpha * r.alpha / 3.0),
            DragLaw::Quadratic => {
                let (s, b) = (w * r.alpha + r.b, r.b.abs());
                let sa = s.abs();
                w * (s + r.b) * (s * s + sa * b + b * b) / (sa + b) * (r.k / 3.0)
            }
        }
    }

    #[inline(always)]
    fn rest_in_step(&self, rest: &DragRest, nodes: &[usize], step: &StepData) -> DragRest {
        let p = [0, 1, 2].map(|a| Vector3::from(step.start_of(nodes[a])));
        let o = [0, 1, 2].map(|a| Vector3::from(step.velocity_origin_of(nodes[a])));
        let c = (p[1] - p[0]).cross(&(p[2] - p[0]));
        let twice_area = c.norm();
        if !(twice_area > 0.0 && twice_area.is_finite()) {
            // A degenerate face at the start of the step: no normal, no drag.
            return DragRest { k: 0.0, alpha: 0.0, normal: [0.0; 3], origin_n: 0.0, b: 0.0, ..*rest };
        }
        let n = c / twice_area;
        DragRest {
            k: rest.per_area * 0.5 * twice_area,
            alpha: step.alpha,
            normal: [n.x, n.y, n.z],
            origin_n: (o[0] + o[1] + o[2]).dot(&n) / 3.0,
            b: -Vector3::from(rest.flow).dot(&n),
            ..*rest
        }
    }
}

/// `{ kind = "drag", law = .., fluid_density = .., drag_coefficient = .., linear_coefficient
/// = .., flow_velocity = [..] }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DragParams {
    /// `quadratic` (default) or `linear`.
    #[serde(default)]
    pub law: DragLaw,
    /// Fluid density `rho_f` (kg/m^3), finite and >= 0; required by the quadratic law.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid_density: Option<f64>,
    /// Drag coefficient `C_d` (dimensionless), finite and >= 0; required by the quadratic
    /// law.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drag_coefficient: Option<f64>,
    /// `c_l` (Pa s/m = N s/m^3), finite and >= 0; required by the linear law.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub linear_coefficient: Option<f64>,
    /// The fluid's velocity `u_f` (m/s), uniform and constant; default at rest.
    #[serde(default)]
    pub flow_velocity: [f64; 3],
}

impl TermKind for Drag {
    const KIND: &'static str = "drag";
    const SUMMARY: &'static str = "per-face fluid drag F = -1/2 rho_f C_d A u_n|u_n| n (law = \"quadratic\": \
         fluid_density, drag_coefficient) or -c_l A u_n n (law = \"linear\": linear_coefficient, Pa s/m), \
         u_n = (v_face - flow_velocity) . n, n lagged at the step start; a dissipation potential of the step";
    type Params = DragParams;

    fn build(p: &DragParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        let kind = Self::KIND;
        for (c, v) in p.flow_velocity.iter().enumerate() {
            if !v.is_finite() {
                return Err(param_error(
                    kind,
                    "flow_velocity",
                    format!("flow_velocity[{c}] = {v} m/s is invalid: expected a finite number"),
                ));
            }
        }
        let needs = |key: &str, law: &str| param_error(kind, key, format!("law = \"{law}\" needs `{key}`"));
        let refuses =
            |key: &str, law: &str| param_error(kind, key, format!("`{key}` does not apply to law = \"{law}\""));
        let per_area = match p.law {
            DragLaw::Quadratic => {
                if p.linear_coefficient.is_some() {
                    return Err(refuses("linear_coefficient", "quadratic"));
                }
                let rho = p.fluid_density.ok_or_else(|| needs("fluid_density", "quadratic"))?;
                let cd = p.drag_coefficient.ok_or_else(|| needs("drag_coefficient", "quadratic"))?;
                0.5 * non_negative(kind, "fluid_density", "kg/m^3", rho)?
                    * non_negative(kind, "drag_coefficient", "", cd)?
            }
            DragLaw::Linear => {
                for key in ["fluid_density", "drag_coefficient"] {
                    let given = if key == "fluid_density" { p.fluid_density } else { p.drag_coefficient };
                    if given.is_some() {
                        return Err(refuses(key, "linear"));
                    }
                }
                let cl = p.linear_coefficient.ok_or_else(|| needs("linear_coefficient", "linear"))?;
                non_negative(kind, "linear_coefficient", "Pa s/m", cl)?
            }
        };
        let rest = DragRest {
            law: p.law,
            per_area,
            flow: p.flow_velocity,
            k: 0.0,
            alpha: 0.0,
            normal: [0.0; 3],
            origin_n: 0.0,
            b: 0.0,
        };
        let faces = &ctx.mesh.triangles;
        Ok(Box::new(TriangleTerm::new(Drag, faces, vec![rest; faces.len()], ctx.mesh.n_nodes())?.with_step(ctx.step)))
    }
}

#[cfg(all(test, feature = "testing"))]
mod tests {
    use super::*;
    use crate::energy::TermSpec;
    use crate::mesh::generate;
    use crate::model::{MassSpec, Material, Model};
    use crate::testing::proptest::prelude::*;

    /// A face within 1 cm, a unit normal, `k` log-uniform in [1e-4, 1e2], alpha in [0, 1e4]
    /// 1/s (0: a static solve), `b` in [-5, 5] m/s (exactly 0 in a quarter of the cases: the
    /// still-fluid branch), either law.
    fn cases() -> impl Strategy<Value = (SVector<f64, 9>, DragRest)> {
        (
            prop::array::uniform9(-1e-2..1e-2f64),
            prop::array::uniform3(-1.0..1.0f64),
            crate::testing::log_uniform(1e-4, 1e2),
            prop_oneof![Just(0.0), crate::testing::log_uniform(1.0, 1e4)],
            prop_oneof![Just(0.0), -5.0..5.0f64, Just(0.0), -5.0..5.0f64],
            -1e-2..1e-2f64,
            any::<bool>(),
        )
            .prop_filter("a normal", |c| Vector3::from(c.1).norm() > 0.1)
            .prop_map(|(x, n, k, alpha, b, origin_n, linear)| {
                let n = Vector3::from(n).normalize();
                let law = if linear { DragLaw::Linear } else { DragLaw::Quadratic };
                let rest =
                    DragRest { law, per_area: 0.0, flow: [0.0; 3], k, alpha, normal: [n.x, n.y, n.z], origin_n, b };
                (SVector::from(x), rest)
            })
    }

    // A dissipation potential with a fixed direction: no rest state, no rigid-motion
    // symmetry; AD against num-dual and finite differences and Hessian symmetry apply.
    crate::stencil_property_tests!(drag_props, Drag, 9, cases());

    /// The potential's gradient is the law's force for both laws, with and without a stream,
    /// dynamic and static: one face, `k = 0.7`, `n = e_z`.
    #[test]
    fn the_gradient_is_the_face_force_of_the_law() {
        let x = SVector::<f64, 9>::from([0.0, 0.0, 0.002, 0.01, 0.0, 0.001, 0.0, 0.01, -0.0015]);
        for law in [DragLaw::Quadratic, DragLaw::Linear] {
            for (alpha, b) in [(500.0, 0.0), (500.0, 1.3), (500.0, -2.0), (0.0, 1.3), (0.0, 0.0)] {
                let rest = DragRest {
                    law,
                    per_area: 0.0,
                    flow: [0.0; 3],
                    k: 0.7,
                    alpha,
                    normal: [0.0, 0.0, 1.0],
                    origin_n: -0.004,
                    b,
                };
                let (_, g) = crate::diff::gradient(&Drag, &x, &rest, crate::diff::Backend::Ad);
                let w = (0.002 + 0.001 - 0.0015) / 3.0 + 0.004;
                let u = alpha * w + b;
                let f = match law {
                    DragLaw::Quadratic => -0.7 * u * u.abs(),
                    DragLaw::Linear => -0.7 * u,
                };
                for a in 0..3 {
                    let (gx, gy, gz) = (g[3 * a], g[3 * a + 1], g[3 * a + 2]);
                    assert!(gx == 0.0 && gy == 0.0, "{law:?}");
                    assert!((-gz - f / 3.0).abs() <= 1e-14 * f.abs().max(1e-12), "{law:?} {alpha} {b}: {gz} vs {f}");
                }
            }
        }
    }

    #[test]
    fn bad_parameters_are_located_errors() {
        let mesh = generate::rectangle(2, 2, 0.01, 0.01, generate::Diagonal::Parallel).unwrap();
        let build = |spec: TermSpec| {
            Model::builder(mesh.clone(), Material::new(1e6, 1e-3))
                .mass(MassSpec::Density(1000.0))
                .term(spec)
                .build()
                .unwrap_err()
        };
        let e = build(TermSpec::new("drag").param("fluid_density", 1.2));
        assert_eq!(e.key(), "terms.0.drag_coefficient");
        assert!(e.to_string().ends_with("law = \"quadratic\" needs `drag_coefficient`"), "{e}");
        let e = build(TermSpec::new("drag").param("law", "linear").param("fluid_density", 1.2));
        assert_eq!(e.key(), "terms.0.fluid_density");
        let e = build(TermSpec::new("drag").param("law", "linear"));
        assert_eq!(e.key(), "terms.0.linear_coefficient");
        let e = build(TermSpec::new("drag").param("fluid_density", -1.0).param("drag_coefficient", 1.0));
        assert_eq!(e.key(), "terms.0.fluid_density");
        assert!(e.to_string().ends_with("fluid_density = -1 kg/m^3 is invalid: expected a finite value >= 0"), "{e}");
        let e = build(TermSpec::new("drag").param("law", "cubic"));
        assert!(e.to_string().contains("unknown variant `cubic`"), "{e}");
        let e = build(TermSpec::new("drag").param("fluid_density", 1.0).param("drag_coefficient", -1.0));
        assert!(e.to_string().ends_with("drag_coefficient = -1 is invalid: expected a finite value >= 0"), "{e}");
        let flow = toml::Value::Array(vec![0.0.into(), f64::INFINITY.into(), 0.0.into()]);
        let e = build(
            TermSpec::new("drag").param("law", "linear").param("linear_coefficient", 1.0).param("flow_velocity", flow),
        );
        assert_eq!(e.key(), "terms.0.flow_velocity");
    }
}
