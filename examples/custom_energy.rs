//! Adding an energy lamina does not ship: area preservation per triangle,
//! `E = 1/2 k (A / A0 - 1)^2`, with `A` the current and `A0` the rest area (m^2) and `k` a
//! stiffness (J).
//!
//! The whole term is [`AreaPreservation::energy`], one function generic over the scalar;
//! gradients and Hessians come from lamina's dual numbers. `main` binds it to the triangles
//! of a small plate, evaluates energy and gradient through the assembler, and runs the same
//! property checks lamina runs on its built-in energies (`lamina::testing`), asserting
//! that they pass. `cargo test --release` runs the `#[cfg(test)]` suite at the bottom (this
//! example has `test = true` in Cargo.toml).
//!
//! Run: `cargo run --release --example custom_energy`

use lamina::assembly::Assembler;
use lamina::energy::{ElasticTerm, Stencil, TriangleTerm};
use lamina::mesh::generate::{self, Diagonal};
use lamina::testing::{self, proptest::prelude::*};
use lamina::{Real, node, norm};
use nalgebra::SVector;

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

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // A 4 x 3 node plate, 3 cm x 2 cm, rest areas from the flat mesh, k = 1 J.
    let mesh = generate::rectangle(4, 3, 0.03, 0.02, Diagonal::Alternating)?;
    let rest = (0..mesh.triangles.len()).map(|t| AreaRest { area: mesh.triangle_area(t), stiffness: 1.0 }).collect();
    let term = TriangleTerm::new(AreaPreservation, &mesh.triangles, rest, mesh.n_nodes())?;
    println!("term '{}': {} triangles", term.name(), term.len());

    // Stretch the plate by 10 % in x: every area grows by 10 %, E = 12 * 1/2 * 0.1^2 = 0.06 J.
    let q: Vec<f64> = mesh.dofs().chunks(3).flat_map(|p| [1.1 * p[0], p[1], p[2]]).collect();
    let terms: Vec<Box<dyn ElasticTerm>> = vec![Box::new(term)];
    let mut assembler = Assembler::new(&terms, mesh.n_dofs(), &vec![true; mesh.n_dofs()]);
    let mut grad = vec![0.0; mesh.n_dofs()];
    let energy = assembler.assemble(&terms, &q, &mut grad)?;
    let grad_norm = grad.iter().map(|g| g * g).sum::<f64>().sqrt();
    println!("energy {energy:.6e} J, |gradient| {grad_norm:.6e} N, Hessian non-zeros {}", assembler.nnz());
    assert!((energy - 0.06).abs() < 1e-12, "energy {energy}");
    // The net force of an internal energy vanishes.
    let net: f64 = (0..3).map(|c| grad.iter().skip(c).step_by(3).sum::<f64>().abs()).fold(0.0, f64::max);
    assert!(net < 1e-10 * grad_norm, "net force {net}");

    // The same property checks as for lamina's own energies (16 cases each here; the test
    // suite below runs 64). `run_all_properties` panics with the failing sample if one fails
    // and returns every property's outcome: this term has no analytic kernel and no strain
    // form, so those two properties are skipped, not passed.
    let mut config = testing::PropertyConfig::<_, 9>::new(&AreaPreservation);
    config.cases = 16;
    config.rest_from = Some(area_rest_from);
    let outcomes = testing::run_all_properties::<_, _, 9>(&AreaPreservation, &area_cases(), &config);
    for (property, outcome) in &outcomes {
        println!("property {property}: {outcome}");
        let skipped = matches!(property, testing::Property::AdVsAnalytic | testing::Property::StrainForm);
        assert_eq!(outcome.is_skipped(), skipped, "{property}: {outcome}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    lamina::stencil_property_tests!(area_props, AreaPreservation, 9, area_cases(), rest_from = Some(area_rest_from));

    #[test]
    fn main_runs_and_its_assertions_hold() {
        main().unwrap();
    }
}
