//! A researcher's own energy, run from a scene file through lamina's whole command line.
//!
//! The energy is area preservation per triangle, `E = 1/2 k (A / A0 - 1)^2`, with `A` the
//! current and `A0` the rest area (m^2) and `k` a stiffness (J). It takes three pieces:
//!
//! 1. the energy, one function generic over the scalar ([`AreaPreservation::energy`]); no
//!    derivative is written anywhere;
//! 2. its kind ([`TermKind`]): the name scenes use (`area`), its parameters ([`AreaParams`],
//!    serde, unknown keys rejected) and how to build it on the rest mesh;
//! 3. `main`: lamina's built-in kinds plus this one, handed to [`lamina::app::main_with`],
//!    which gives `run`, `check`, `info`, `kinds` exactly as the `lamina` binary has them.
//!
//! Run the example scene (a square of two triangles pulled open; the closed-form answer is in
//! the scene's header):
//!
//! ```sh
//! cargo run --release --example custom_energy -- run examples/area_square.toml
//! ```
//!
//! `cargo test --release` runs the property suite on the energy (the `#[cfg(test)]` module
//! below, compiled into `tests/custom_energy.rs`) and `tests/cli.rs` runs the scene through
//! this program.

use lamina::energy::{ElasticTerm, EnergyError, Registry, Stencil, TermContext, TermKind, TriangleTerm};
use lamina::{Real, node, norm};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};
use std::process::ExitCode;

/// Area preservation of one triangle (nodes x0, x1, x2; N = 9).
#[derive(Clone, Copy, Debug, Default)]
pub struct AreaPreservation;

/// Rest data of one triangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AreaRest {
    /// Rest area `A0` (m^2), > 0.
    pub area: f64,
    /// Stiffness `k` (J).
    pub stiffness: f64,
}

impl Stencil<9> for AreaPreservation {
    type Rest = AreaRest;
    // Depends on node differences only: AD works on the 6 relative coordinates.
    const TRANSLATION_INVARIANT: bool = true;

    fn name(&self) -> &'static str {
        "area"
    }

    /// `E = 1/2 k (A / A0 - 1)^2`, `A = |(x1 - x0) x (x2 - x0)| / 2` (J).
    fn energy<T: Real>(&self, x: &SVector<T, 9>, rest: &AreaRest) -> T {
        let x0 = node(x, 0);
        let area = norm(&(node(x, 1) - x0).cross(&(node(x, 2) - x0))) * 0.5;
        let s = area / rest.area - 1.0;
        s * s * (0.5 * rest.stiffness)
    }
}

/// The scene parameters of kind `area`: `{ kind = "area", stiffness = 0.5 }`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AreaParams {
    /// Stiffness `k` (J), finite and > 0 (required).
    pub stiffness: f64,
}

impl TermKind for AreaPreservation {
    const KIND: &'static str = "area";
    const SUMMARY: &'static str = "area preservation E = 1/2 k (A/A0 - 1)^2 per triangle; stiffness = k (J)";
    type Params = AreaParams;

    fn build(p: &AreaParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        if !(p.stiffness.is_finite() && p.stiffness > 0.0) {
            return Err(EnergyError::InvalidParameter {
                what: "stiffness (J)".into(),
                value: p.stiffness,
                expected: "a finite value > 0".into(),
            });
        }
        let mesh = ctx.mesh;
        let rest = (0..mesh.triangles.len()).map(|t| AreaRest { area: mesh.triangle_area(t), stiffness: p.stiffness });
        Ok(Box::new(TriangleTerm::new(AreaPreservation, &mesh.triangles, rest.collect(), mesh.n_nodes())?))
    }
}

fn main() -> ExitCode {
    let mut registry = Registry::builtin();
    registry.add::<AreaPreservation>();
    lamina::app::main_with(registry)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lamina::assembly::Assembler;
    use lamina::energy::TermSpec;
    use lamina::mesh::generate::{self, Diagonal};
    use lamina::model::{Material, Model};
    use lamina::testing::{self, proptest::prelude::*};

    /// The rest data that makes configuration `x` the rest state (stiffness kept from `r`).
    fn area_rest_from(x: &SVector<f64, 9>, r: &AreaRest) -> AreaRest {
        let x0 = node(x, 0);
        AreaRest { area: 0.5 * (node(x, 1) - x0).cross(&(node(x, 2) - x0)).norm(), ..*r }
    }

    /// Random triangles at the 1 cm scale with an area strain `|A/A0 - 1|` in [0.01, 0.5]
    /// (either sign) and `k` log-uniform in [1e-3, 1e3] J.
    fn area_cases() -> impl Strategy<Value = (SVector<f64, 9>, AreaRest)> {
        (testing::triangle_coords(1e-2), 0.01..0.5f64, any::<bool>(), testing::log_uniform(1e-3, 1e3)).prop_map(
            |(x, strain, shrink, k)| {
                let a = area_rest_from(&x, &AreaRest { area: 1.0, stiffness: k }).area;
                (x, AreaRest { area: a / (1.0 + if shrink { -strain } else { strain }), stiffness: k })
            },
        )
    }

    lamina::stencil_property_tests!(area_props, AreaPreservation, 9, area_cases(), rest_from = Some(area_rest_from));

    #[test]
    fn properties_without_a_kernel_or_a_strain_form_are_skipped_not_passed() {
        let mut config = testing::PropertyConfig::<_, 9>::new(&AreaPreservation);
        config.cases = 16;
        config.rest_from = Some(area_rest_from);
        for (property, outcome) in testing::run_all_properties::<_, _, 9>(&AreaPreservation, &area_cases(), &config) {
            match property {
                testing::Property::AdVsAnalytic | testing::Property::StrainForm => {
                    assert!(matches!(outcome, testing::PropertyOutcome::Skipped(_)), "{property:?}: {outcome:?}")
                }
                _ => assert_eq!(outcome, testing::PropertyOutcome::Passed, "{property:?}"),
            }
        }
    }

    #[test]
    fn the_kind_builds_from_a_spec_and_assembles_the_closed_form_energy() {
        // A 4 x 3 node plate, 3 cm x 2 cm (12 triangles), k = 1 J, built by kind as a scene would.
        let mesh = generate::rectangle(4, 3, 0.03, 0.02, Diagonal::Alternating).unwrap();
        let mut registry = Registry::builtin();
        registry.add::<AreaPreservation>();
        let model = Model::builder(mesh.clone(), Material::new(1e7, 1e-3))
            .registry(registry)
            .term(TermSpec::new("area").param("stiffness", 1.0))
            .build()
            .unwrap();
        assert_eq!(model.terms()[0].name(), "area");
        assert_eq!(model.term_records()[0].params["stiffness"], 1.0);
        // Stretch the plate by 10 % in x: every area grows by 10 %, E = 12 * 1/2 * 0.1^2 = 0.06 J.
        let q: Vec<f64> = mesh.dofs().chunks(3).flat_map(|p| [1.1 * p[0], p[1], p[2]]).collect();
        let mut assembler = Assembler::new(model.terms(), mesh.n_dofs(), &vec![true; mesh.n_dofs()]);
        let mut grad = vec![0.0; mesh.n_dofs()];
        let energy = assembler.assemble(model.terms(), &q, &mut grad).unwrap();
        assert!((energy - 0.06).abs() < 1e-12, "energy {energy}");
        // The net force of an internal energy vanishes (relative to the force scale).
        let grad_norm = grad.iter().map(|g| g * g).sum::<f64>().sqrt();
        let net: f64 = (0..3).map(|c| grad.iter().skip(c).step_by(3).sum::<f64>().abs()).fold(0.0, f64::max);
        assert!(net < 1e-10 * grad_norm, "net force {net}");
    }

    #[test]
    fn a_non_positive_stiffness_is_refused_with_its_value() {
        let mesh = generate::rectangle(2, 2, 0.01, 0.01, Diagonal::Parallel).unwrap();
        let mut registry = Registry::empty();
        registry.add::<AreaPreservation>();
        let e = Model::builder_without_material(mesh)
            .registry(registry)
            .term(TermSpec::new("area").param("stiffness", -2.0))
            .build()
            .unwrap_err();
        assert_eq!(e.key(), "terms.0");
        assert_eq!(e.to_string(), "term 0 (area): stiffness (J) = -2 is invalid: expected a finite value > 0");
    }
}
