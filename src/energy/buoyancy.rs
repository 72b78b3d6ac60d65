//! Buoyancy of a sheet immersed in a fluid of density `rho_f` (kg/m^3): each node carries
//! the volume share `h A_i` (m^3: the thickness `h` of the material times the node's rest
//! area share `A_i`, area / 3 of each triangle around it) and feels the force
//! `f_i = -rho_f h A_i s(t) g` (N), `g` the gravitational acceleration (m/s^2) and `s(t)` its
//! profile: upward, against gravity. The sheet is taken fully immersed (no free surface).
//!
//! The gravity is the weight's: `loads.gravity` scaled by `loads.gravity_profile` (read at
//! the solve's time, like the weight) and, in a static solve, by the load factor `lambda` of
//! the load steps, so a sheet of density `rho` accelerates at `s(t) g (1 - rho_f / rho)` and
//! stays put at `rho_f = rho` whatever the profile, and a static solve's reactions balance
//! weight and buoyancy at every load step. The term's own `gravity` key is for a scene
//! without `loads.gravity` (default `[0, 0, -9.81]` m/s^2, constant); with `loads.gravity` it
//! may be omitted and must otherwise equal it.
//!
//! Within one solve the force is constant: the gradient of the linear potential `E_i =
//! rho_f h A_i lambda s(t) g . (x_i - X_i)` (J), zero at the rest positions `X_i`. It is a
//! stored energy (not dissipative), in the energy outputs like the other terms (with a
//! time-varying gravity profile, like `gravity_potential`, the potential at the row's
//! gravity, not a conserved quantity).
//!
//! Scene: `{ kind = "buoyancy", fluid_density = 1000.0 }`. Needs the material (its
//! thickness). Stencil: one node (N = 3), every node; step-dependent (it reads the solve's
//! time and load factor); not translation invariant.
//!
//! This file and one line in [`crate::energy::Registry::builtin`] ([`crate::kinds`]) are the whole term.

use super::registry::{TermContext, TermKind};
use super::viscous_damping::{node_area_shares, non_negative, param_error};
use super::{ElasticTerm, EnergyError, NodeTerm, Stencil, StepData};
use crate::diff::real::{Real, node};
use crate::profile::Profile;
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

/// The buoyancy of one node, its gravity scaled by `profile` (`loads.gravity_profile`).
#[derive(Clone, Debug, Default)]
pub struct Buoyancy {
    /// The gravity's profile `s(t)`, read at the solve's time.
    pub profile: Profile,
}

/// Rest data of one node's buoyancy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BuoyancyRest {
    /// The force `-rho_f h A_i g` (N) at profile value 1 (stored), or of the solve:
    /// `-rho_f h A_i lambda s(t) g` ([`Stencil::rest_in_step`]).
    pub force: [f64; 3],
    /// The node's rest position (m), where the potential is zero.
    pub anchor: [f64; 3],
}

impl Stencil<3> for Buoyancy {
    type Rest = BuoyancyRest;
    const STEP_DEPENDENT: bool = true;

    fn name(&self) -> &'static str {
        "buoyancy"
    }

    /// The force of the solve: the stored one times `lambda s(t)` (`lambda`: a static solve's
    /// load factor, 1 in a dynamic step), as the weight.
    #[inline(always)]
    fn rest_in_step(&self, rest: &BuoyancyRest, _nodes: &[usize], step: &StepData) -> BuoyancyRest {
        let k = self.profile.value(step.time) * step.load_factor;
        BuoyancyRest { force: rest.force.map(|f| f * k), anchor: rest.anchor }
    }

    /// `-f . (x - anchor)` (J).
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &BuoyancyRest) -> T {
        let a = Vector3::new(T::from_f64(r.anchor[0]), T::from_f64(r.anchor[1]), T::from_f64(r.anchor[2]));
        let f = Vector3::new(T::from_f64(r.force[0]), T::from_f64(r.force[1]), T::from_f64(r.force[2]));
        -(node(x, 0) - a).dot(&f)
    }
}

/// The default `gravity` (m/s^2).
pub const DEFAULT_GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// `{ kind = "buoyancy", fluid_density = .., gravity = [..] }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuoyancyParams {
    /// Fluid density `rho_f` (kg/m^3), finite and >= 0 (required).
    pub fluid_density: f64,
    /// Gravitational acceleration `g` (m/s^2), finite; default `loads.gravity` (with its
    /// profile), or `[0, 0, -9.81]` without it. With `loads.gravity` it must equal it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<[f64; 3]>,
}

impl TermKind for Buoyancy {
    const KIND: &'static str = "buoyancy";
    const SUMMARY: &'static str = "buoyancy f_i = -rho_f h A_i s(t) g per node (fluid_density in kg/m^3; g, s(t): \
         loads.gravity and loads.gravity_profile, scaled by a static solve's load factor; without loads.gravity the \
         term's gravity, default [0, 0, -9.81] m/s^2; h: material thickness), potential rho_f h A_i s g . (x - X)";
    type Params = BuoyancyParams;

    fn build(p: &BuoyancyParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        let kind = Self::KIND;
        let rho = non_negative(kind, "fluid_density", "kg/m^3", p.fluid_density)?;
        for (c, g) in p.gravity.iter().flatten().enumerate() {
            if !g.is_finite() {
                return Err(param_error(
                    kind,
                    "gravity",
                    format!("gravity[{c}] = {g} m/s^2 is invalid: expected a finite number"),
                ));
            }
        }
        let gravity = match (p.gravity, ctx.loads.gravity) {
            (Some(g), Some(lg)) if g != lg => {
                return Err(param_error(
                    kind,
                    "gravity",
                    format!(
                        "gravity = {g:?} m/s^2 differs from loads.gravity = {lg:?} m/s^2: drop the term's `gravity` \
                         (buoyancy follows loads.gravity and loads.gravity_profile)"
                    ),
                ));
            }
            (Some(g), _) | (None, Some(g)) => g,
            (None, None) => DEFAULT_GRAVITY,
        };
        let profile = ctx.loads.gravity_profile.clone().unwrap_or_default();
        let h = ctx.material()?.thickness;
        let n = ctx.mesh.n_nodes();
        let nodes: Vec<[usize; 1]> = (0..n).map(|i| [i]).collect();
        let rest = node_area_shares(ctx.mesh)
            .into_iter()
            .zip(&ctx.mesh.positions)
            .map(|(a, x)| BuoyancyRest { force: gravity.map(|g| -rho * h * a * g), anchor: [x.x, x.y, x.z] })
            .collect();
        Ok(Box::new(NodeTerm::new(Buoyancy { profile }, &nodes, rest, n)?.with_step(ctx.step)))
    }
}

#[cfg(all(test, feature = "testing"))]
mod tests {
    use super::*;
    use crate::energy::TermSpec;
    use crate::mesh::generate;
    use crate::model::{MassSpec, Material, Model};
    use crate::testing::proptest::prelude::*;

    /// A node within 1 cm of its anchor, a force of up to 1 N per component.
    fn cases() -> impl Strategy<Value = (SVector<f64, 3>, BuoyancyRest)> {
        (
            prop::array::uniform3(-1e-2..1e-2f64),
            prop::array::uniform3(-1e-2..1e-2f64),
            prop::array::uniform3(-1.0..1.0f64),
        )
            .prop_map(|(x, anchor, force)| (SVector::from(x), BuoyancyRest { force, anchor }))
    }

    // A linear potential with a fixed direction: no rest state (the force is never zero),
    // no rigid-motion symmetry.
    crate::stencil_property_tests!(buoyancy_props, Buoyancy::default(), 3, cases());

    #[test]
    fn the_force_is_the_displaced_fluid_weight_per_node() {
        // 2 cm x 2 cm, h = 1 mm: 4e-7 m^3 of water (1000 kg/m^3) weighs 4e-4 kg x 9.81 m/s^2.
        let mesh = generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
        let m = Model::builder(mesh.clone(), Material::new(1e6, 1e-3))
            .mass(MassSpec::Density(500.0))
            .term(TermSpec::new("buoyancy").param("fluid_density", 1000.0))
            .build()
            .unwrap();
        let q = m.initial_positions().to_vec();
        let mut g = vec![0.0; q.len()];
        assert_eq!(m.terms()[0].add_gradient(&q, &mut g).unwrap(), 0.0);
        let up: f64 = -g.iter().skip(2).step_by(3).sum::<f64>();
        assert!((up - 4e-4 * 9.81).abs() < 1e-17, "{up}");
        // Twice the mass density's share per node (rho_f = 2 rho): f_i = 2 m_i |g|.
        for i in 0..9 {
            assert!((-g[3 * i + 2] - 2.0 * m.masses()[i] * 9.81).abs() < 1e-18);
            assert_eq!((g[3 * i], g[3 * i + 1]), (0.0, 0.0));
        }
        // Lifting the sheet by 1 cm stores rho_f V |g| x 0.01 m.
        let lifted: Vec<f64> = q.iter().enumerate().map(|(d, x)| if d % 3 == 2 { x + 0.01 } else { *x }).collect();
        assert!((m.elastic_energy(&lifted) + 4e-4 * 9.81 * 0.01).abs() < 1e-18);
    }

    #[test]
    fn bad_parameters_are_located_errors() {
        let mesh = generate::rectangle(2, 2, 0.01, 0.01, generate::Diagonal::Parallel).unwrap();
        let e = Model::builder(mesh.clone(), Material::new(1e6, 1e-3))
            .term(TermSpec::new("buoyancy").param("fluid_density", -1.0))
            .build()
            .unwrap_err();
        assert_eq!(e.key(), "terms.0.fluid_density");
        let e =
            Model::builder(mesh.clone(), Material::new(1e6, 1e-3)).term(TermSpec::new("buoyancy")).build().unwrap_err();
        assert!(e.to_string().contains("missing field `fluid_density`"), "{e}");
        let g = toml::Value::Array(vec![0.0.into(), 0.0.into(), f64::NAN.into()]);
        let e = Model::builder(mesh.clone(), Material::new(1e6, 1e-3))
            .term(TermSpec::new("buoyancy").param("fluid_density", 1.0).param("gravity", g))
            .build()
            .unwrap_err();
        assert_eq!(e.key(), "terms.0.gravity");
        let e = Model::builder_without_material(mesh.clone())
            .term(TermSpec::new("buoyancy").param("fluid_density", 1.0))
            .build()
            .unwrap_err();
        assert_eq!(e.key(), "material");
        // A term gravity other than loads.gravity: refused (the same one is accepted).
        let g = |z: f64| toml::Value::Array(vec![0.0.into(), 0.0.into(), z.into()]);
        let build = |z: f64| {
            Model::builder(mesh.clone(), Material::new(1e6, 1e-3))
                .mass(MassSpec::Density(500.0))
                .gravity([0.0, 0.0, -9.8])
                .term(TermSpec::new("buoyancy").param("fluid_density", 1.0).param("gravity", g(z)))
                .build()
        };
        let e = build(-9.81).unwrap_err();
        assert_eq!(e.key(), "terms.0.gravity");
        assert!(e.to_string().contains("differs from loads.gravity = [0.0, 0.0, -9.8] m/s^2"), "{e}");
        assert!(build(-9.8).is_ok());
    }

    /// The force follows the solve's time through the gravity profile and a static solve's
    /// load factor: `-rho_f h A_i lambda s(t) g` (a ramp over 2 s at t = 0.5 s, lambda = 0.5:
    /// an eighth of the full force, to 1e-15 relative).
    #[test]
    fn the_force_follows_the_gravity_profile_and_the_load_factor() {
        let mesh = generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
        let loads = crate::loads::Loads {
            gravity: Some([0.0, 0.0, -9.81]),
            gravity_profile: Some(crate::profile::Profile::Ramp { start: 0.0, end: 2.0, from: 0.0, to: 1.0 }),
            ..Default::default()
        };
        let m = Model::builder(mesh, Material::new(1e6, 1e-3))
            .mass(MassSpec::Density(500.0))
            .loads(loads)
            .term(TermSpec::new("buoyancy").param("fluid_density", 1000.0))
            .build()
            .unwrap();
        let q = m.initial_positions().to_vec();
        m.step_data().update(|s| (s.time, s.load_factor) = (0.5, 0.5));
        let mut g = vec![0.0; q.len()];
        m.terms()[0].add_gradient(&q, &mut g).unwrap();
        let up: f64 = -g.iter().skip(2).step_by(3).sum::<f64>();
        let full = 4e-4 * 9.81;
        assert!((up / (full / 8.0) - 1.0).abs() < 1e-15, "{up} vs {}", full / 8.0);
    }
}
