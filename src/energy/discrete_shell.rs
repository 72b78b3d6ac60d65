//! Discrete-shell hinge bending (kind `discrete_shell`; Grinspun, Hirani, Desbrun and
//! Schroeder 2003, "Discrete Shells"): per hinge
//! `E = k_d (theta - theta_bar)^2 |e_bar|^2 / A_bar`, with `|e_bar|` the rest length of the
//! shared edge (m), `A_bar` a third of the two rest triangles' areas (m^2) and `theta` the
//! signed dihedral angle of [`super::hinge`] (same stencil, N = 12, same conventions).
//!
//! Written as the hinge energy `1/2 k (theta - theta_bar)^2` with a per-hinge stiffness
//! `k = 2 k_d |e_bar|^2 / A_bar` (J): the stencil is [`Hinge`] (generic energy, analytic
//! kernel, strain form), only the rest data differ, so this file holds the calibration and
//! the constructor.
//!
//! Calibration, `k_d = D / 6`, `D = Y h^3 / (12 (1 - nu^2))` (N m). On a regular
//! equilateral mesh (edge `l`, `|e|^2 / A_bar = 2 sqrt(3)`) inscribed in a surface with
//! curvature tensor `K` (principal curvatures `k1, k2`, `H = (k1 + k2)/2`,
//! `Delta = (k1 - k2)/2`), the secant triangles fold at an edge with unit in-plane normal `m`
//! by `theta = l / (2 sqrt 3) (4 m.K.m - tr K)` to leading order (the fold sees the
//! curvature along the edge as well as across it). Summed over the three edge directions,
//! `sum theta^2 |e|^2 / A_bar` per unit area is `4 H^2 + 8 Delta^2 = 3 (k1^2 + k2^2) - 2 k1 k2`
//! for every orientation of the mesh: `3 kappa^2` for a cylinder, `4 kappa^2` for a sphere.
//! `k_d = D / 6` makes cylindrical bending `1/2 D kappa^2 A`. The same sum shows the limit of
//! any `theta^2` hinge energy on this lattice: its bending Poisson ratio is `-1/3`, so a
//! sphere (continuum `D kappa^2 (1 + nu) A`) gets `(2/3) D kappa^2 A`, a factor
//! `2 / (3 (1 + nu))` (0.513 at nu = 0.3) whatever `k_d` is. (The often quoted `k_d = D/2`
//! identifies the sum with `(2 H)^2`, i.e. `kappa^2` on a cylinder; on the equilateral
//! lattice that is 3x too stiff.) On this lattice the term equals the seed's `bend` with
//! `D -> D / (1 - nu^2)`; on other meshes the `|e|^2 / A_bar` weight adapts to the triangle
//! shapes and sizes where the seed's constant `k_b` does not (measured in tests/shell.rs).
//!
//! Scene: `{ kind = "discrete_shell" }`; needs `material.poisson_ratio`. Rest angles are the
//! rest mesh's (0 for a plate).

use super::hinge::{Hinge, HingeRest, dihedral_angle};
use super::material::Material;
use super::registry::{NoParams, TermContext, TermKind};
use super::{ElasticTerm, EnergyError, HingeTerm};
use crate::mesh::{Topology, TriMesh};
use nalgebra::SVector;

/// The `discrete_shell` kind (builds a [`Hinge`] term with discrete-shell stiffnesses).
#[derive(Clone, Copy, Debug, Default)]
pub struct DiscreteShell;

/// The calibration constant `k_d = D / 6` (J) for `material` with Poisson ratio `nu`,
/// `D = Y h^3 / (12 (1 - nu^2))` ([`Material::discrete_shell_constant`]; derivation in the
/// module docs).
pub fn calibration(material: &Material, nu: f64) -> f64 {
    material.discrete_shell_constant(nu)
}

/// The hinge stiffness `k = 2 k_d |e|^2 / A_bar` (J) of a hinge at rest coordinates `x` (m),
/// `A_bar` a third of the two triangles' areas; an error if a rest triangle is degenerate.
pub fn hinge_stiffness(x: &SVector<f64, 12>, k_d: f64) -> Result<f64, EnergyError> {
    let f = super::hinge::HingeFrame::new(x);
    let (a0, a1) = (f.n0.norm(), f.n1.norm());
    let a_bar = (a0 + a1) / 6.0;
    let e2 = f.e0.norm_squared();
    if a0.min(a1) <= 1e-12 * e2 || !a_bar.is_finite() || a0.is_nan() || a1.is_nan() {
        return Err(EnergyError::InvalidParameter {
            what: "discrete_shell: rest hinge area A_bar (m^2)".into(),
            value: a_bar,
            expected: "two non-degenerate rest triangles".into(),
        });
    }
    Ok(2.0 * k_d * e2 / a_bar)
}

/// The discrete-shell term of a mesh: one stencil per hinge, rest angles and stiffnesses
/// from the mesh's positions, `k_d` from `material` with Poisson ratio `nu`. Named
/// `discrete_shell` in outputs.
pub fn term(
    mesh: &TriMesh,
    topology: &Topology,
    material: &Material,
    nu: f64,
) -> Result<HingeTerm<Hinge>, EnergyError> {
    material.validate()?;
    let k_d = calibration(material, nu);
    let q = mesh.dofs();
    let stencils: Vec<[usize; 4]> = topology.hinges.iter().map(|h| h.nodes).collect();
    let rest = stencils
        .iter()
        .map(|s| {
            let x = SVector::<f64, 12>::from_fn(|i, _| q[3 * s[i / 3] + i % 3]);
            Ok(HingeRest { angle: dihedral_angle(&x), stiffness: hinge_stiffness(&x, k_d)? })
        })
        .collect::<Result<Vec<_>, EnergyError>>()?;
    Ok(HingeTerm::new(Hinge, &stencils, rest, mesh.n_nodes())?.with_name("discrete_shell"))
}

impl TermKind for DiscreteShell {
    const KIND: &'static str = "discrete_shell";
    const SUMMARY: &'static str = "discrete-shell hinges E = k_d (theta - theta_bar)^2 |e|^2 / A_bar, k_d = D/6, \
         D = Y h^3/(12(1-nu^2)) (material, needs poisson_ratio); no parameters";
    type Params = NoParams;
    fn build(_: &NoParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        let nu = ctx.poisson_ratio()?;
        Ok(Box::new(term(ctx.mesh, ctx.topology, ctx.material()?, nu)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equilateral_hinges_get_the_seed_stiffness_over_one_minus_nu_squared() {
        // |e|^2 / A_bar = l^2 / (sqrt(3)/6 l^2) = 2 sqrt(3): k = 2 (D/6) 2 sqrt(3) = 2/sqrt(3) D.
        let s = 3f64.sqrt() / 2.0;
        let x = SVector::<f64, 12>::from([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.5, s, 0.0, 0.5, -s, 0.0]) * 0.01;
        let m = Material::new(1e7, 1e-3).with_poisson_ratio(0.3);
        let k = hinge_stiffness(&x, calibration(&m, 0.3)).unwrap();
        assert!((k / (m.hinge_stiffness() / 0.91) - 1.0).abs() < 1e-12, "{k}");
        let flat = SVector::<f64, 12>::from([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.5, -s, 0.0]);
        assert!(hinge_stiffness(&flat, 1.0).is_err());
    }
}

#[cfg(all(test, feature = "testing"))]
mod property_tests {
    use super::*;
    use crate::testing::proptest::prelude::*;

    /// The hinge suite's samples ([`crate::testing::hinge_cases`]) with the discrete-shell
    /// stiffness of the sampled (rest-shaped) hinge, nu = 0.3.
    fn cases() -> impl Strategy<Value = (SVector<f64, 12>, HingeRest)> {
        crate::testing::hinge_cases(1e-2).prop_map(|(x, r)| {
            let k_d = calibration(&Material::new(1e7, 1e-3).with_poisson_ratio(0.3), 0.3);
            (x, HingeRest { stiffness: hinge_stiffness(&x, k_d).unwrap_or(r.stiffness), ..r })
        })
    }

    crate::stencil_property_tests!(
        discrete_shell_props,
        Hinge,
        12,
        cases(),
        rest_from = Some(crate::testing::hinge_rest_from)
    );
}
