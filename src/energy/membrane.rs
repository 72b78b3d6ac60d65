//! Membrane: constant-strain plane stress on each triangle (kind `membrane`, N = 9).
//!
//! Rest frame: on the rest triangle `(X0, X1, X2)` an orthonormal in-plane basis
//! `u = (X1 - X0) / |X1 - X0|`, `v = n x u` (`n` the rest unit normal) gives the 2x2 rest
//! shape matrix `D_m = [[(X1 - X0).u, (X2 - X0).u], [0, (X2 - X0).v]]` (m). In the current
//! configuration `D_s = [x1 - x0, x2 - x0]` (3x2, m) and the deformation gradient is the
//! 3x2 matrix `F = D_s D_m^-1`, constant over the triangle; `C = F^T F` (2x2) is the right
//! Cauchy-Green tensor of the mid-surface, `E = (C - I) / 2` the Green strain.
//!
//! Energy `E_m = h A W(C)` (J), `A` the rest area (m^2), `h` the thickness (m), with the
//! plane-stress Lame constants `lambda = Y nu / (1 - nu^2)`, `mu = Y / (2 (1 + nu))` (Pa)
//! ([`Material::plane_stress_lame`]) and, by `model`:
//!
//! - `st_venant_kirchhoff` (default): `W = mu tr(E^2) + lambda/2 (tr E)^2`. At small strain
//!   this is linear plane-stress elasticity: uniaxial stress gives the in-plane modulus
//!   `Y h` with lateral contraction `nu`, shear gives `mu h`. It softens in compression
//!   (the energy of a triangle squeezed flat is finite) like every St. Venant-Kirchhoff law.
//! - `neo_hookean`: the compressible 2D neo-Hookean law on the same constants,
//!   `W = mu/2 (tr C - 2) - mu ln J + lambda/2 (ln J)^2`, `J = sqrt(det C)` (the area
//!   stretch). It has the same small-strain limit as `st_venant_kirchhoff`, and
//!   `W -> +infinity` as `J -> 0`.
//!
//! Degenerate and "inverted" triangles. A triangle in 3D has no orientation to invert: a
//! triangle folded through itself is its mirror image, which is a rigid rotation of it, so
//! both laws give it the same energy as the unfolded one. The only singular configuration
//! is a degenerate one (zero area, `det C = 0`). There the neo-Hookean energy is `+infinity`
//! (returned for `det C <= 0` in the value part, with zero derivatives): the assembly
//! reports the stencil as not finite, and Newton's line search rejects such a trial point
//! and cuts the step (src/solve/newton.rs), so no accepted state has a collapsed triangle.
//! St. Venant-Kirchhoff is finite and smooth there. Consequence for a plane problem (every z
//! fixed): a triangle pushed through one of its edges lands in its mirror image, which both
//! laws treat as a rotation of the unfolded one, so neither detects 2D inversion; a step that
//! lands exactly on the collapsed state is rejected, one that jumps over it is not.
//!
//! Scene: `{ kind = "membrane" }` or `{ kind = "membrane", model = "neo_hookean" }`; needs
//! `material.poisson_ratio`.

use super::material::Material;
use super::registry::{TermContext, TermKind};
use super::{ElasticTerm, EnergyError, Stencil, TriangleTerm};
use crate::diff::real::{Real, dot, node};
use crate::mesh::TriMesh;
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

/// The constitutive law of the membrane (scene key `model`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MembraneModel {
    /// `W = mu tr(E^2) + lambda/2 (tr E)^2` (default).
    #[default]
    StVenantKirchhoff,
    /// `W = mu/2 (tr C - 2) - mu ln J + lambda/2 (ln J)^2`, `+infinity` for `det C <= 0`.
    NeoHookean,
}

/// The membrane energy of one triangle with law `model`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Membrane {
    /// The constitutive law.
    pub model: MembraneModel,
}

/// Rest data of one triangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MembraneRest {
    /// `D_m^-1 = [[p, q], [0, r]]` as `[p, q, r]` (1/m): `F = [(x1 - x0) p, (x1 - x0) q + (x2 - x0) r]`.
    pub inv_shape: [f64; 3],
    /// `h A lambda` (J): thickness x rest area x plane-stress `lambda`.
    pub lambda_ha: f64,
    /// `h A mu` (J).
    pub mu_ha: f64,
}

impl MembraneRest {
    /// The rest data of the triangle `x` (rest coordinates, m) for `material` with Poisson
    /// ratio `nu`; an error if the rest triangle has (nearly) zero area.
    pub fn new(x: &SVector<f64, 9>, material: &Material, nu: f64) -> Result<Self, EnergyError> {
        let e1: Vector3<f64> = node(x, 1) - node(x, 0);
        let e2: Vector3<f64> = node(x, 2) - node(x, 0);
        let n = e1.cross(&e2);
        let (l1, an) = (e1.norm(), n.norm());
        if an <= 1e-12 * e1.norm_squared().max(e2.norm_squared()) || !an.is_finite() {
            return Err(EnergyError::InvalidParameter {
                what: "membrane: rest triangle area (m^2)".into(),
                value: 0.5 * an,
                expected: "a non-degenerate rest triangle".into(),
            });
        }
        // D_m = [[a, b], [0, c]]: a = |e1|, b = e2.u, c = |e1 x e2| / |e1|.
        let (a, b, c) = (l1, e2.dot(&e1) / l1, an / l1);
        let area = 0.5 * an;
        let (lambda, mu) = material.plane_stress_lame(nu);
        let ha = material.thickness * area;
        Ok(Self { inv_shape: [1.0 / a, -b / (a * c), 1.0 / c], lambda_ha: lambda * ha, mu_ha: mu * ha })
    }
}

/// The right Cauchy-Green tensor `C = F^T F` of triangle `x` as `(C11, C12, C22)`.
#[inline(always)]
pub fn cauchy_green<T: Real>(x: &SVector<T, 9>, rest: &MembraneRest) -> (T, T, T) {
    let [p, q, r] = rest.inv_shape;
    let x0 = node(x, 0);
    let d1 = node(x, 1) - x0;
    let d2 = node(x, 2) - x0;
    let f1 = d1 * T::from_f64(p);
    let f2 = d1 * T::from_f64(q) + d2 * T::from_f64(r);
    (dot(&f1, &f1), dot(&f1, &f2), dot(&f2, &f2))
}

impl Stencil<9> for Membrane {
    type Rest = MembraneRest;
    const TRANSLATION_INVARIANT: bool = true;

    fn name(&self) -> &'static str {
        "membrane"
    }

    /// `h A W(C)` (J), `W` as in the module docs.
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 9>, rest: &MembraneRest) -> T {
        let (c11, c12, c22) = cauchy_green(x, rest);
        match self.model {
            MembraneModel::StVenantKirchhoff => {
                let e11 = (c11 - 1.0) * 0.5;
                let e22 = (c22 - 1.0) * 0.5;
                let e12 = c12 * 0.5;
                let tr = e11 + e22;
                (e11 * e11 + e22 * e22 + e12 * e12 * 2.0) * rest.mu_ha + tr * tr * (0.5 * rest.lambda_ha)
            }
            MembraneModel::NeoHookean => {
                let det = c11 * c22 - c12 * c12;
                if det.re() <= 0.0 {
                    return T::from_f64(f64::INFINITY);
                }
                let ln_j = det.ln() * 0.5;
                (c11 + c22 - 2.0) * (0.5 * rest.mu_ha) - ln_j * rest.mu_ha + ln_j * ln_j * (0.5 * rest.lambda_ha)
            }
        }
    }
}

/// `{ kind = "membrane", model = "st_venant_kirchhoff" | "neo_hookean" }`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MembraneParams {
    /// The constitutive law; default `st_venant_kirchhoff`.
    #[serde(default)]
    pub model: MembraneModel,
}

/// The membrane term of a mesh: one stencil per triangle (its node order), rest shapes from
/// the mesh's positions, Lame constants from `material` with Poisson ratio `nu`.
pub fn term(
    mesh: &TriMesh,
    material: &Material,
    nu: f64,
    model: MembraneModel,
) -> Result<TriangleTerm<Membrane>, EnergyError> {
    material.validate()?;
    let q = mesh.dofs();
    let rest = mesh
        .triangles
        .iter()
        .map(|t| MembraneRest::new(&SVector::<f64, 9>::from_fn(|i, _| q[3 * t[i / 3] + i % 3]), material, nu))
        .collect::<Result<Vec<_>, _>>()?;
    TriangleTerm::new(Membrane { model }, &mesh.triangles, rest, mesh.n_nodes())
}

impl TermKind for Membrane {
    const KIND: &'static str = "membrane";
    const SUMMARY: &'static str = "constant-strain plane-stress membrane E = h A W(C), lambda = Y nu/(1-nu^2), \
         mu = Y/(2(1+nu)) (material, needs poisson_ratio); model = \"st_venant_kirchhoff\" (default) | \"neo_hookean\"";
    type Params = MembraneParams;
    fn build(p: &MembraneParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        let nu = ctx.poisson_ratio()?;
        Ok(Box::new(term(ctx.mesh, ctx.material()?, nu, p.model)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rest_triangle() -> SVector<f64, 9> {
        SVector::from([0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.003, 0.008, 0.0])
    }
    fn material() -> Material {
        Material::new(1e7, 1e-3).with_poisson_ratio(0.3)
    }

    /// A homogeneous deformation `x -> G x` (G 3x3) of the rest triangle.
    fn deformed(g: [[f64; 3]; 3]) -> SVector<f64, 9> {
        let x = rest_triangle();
        SVector::from_fn(|i, _| (0..3).map(|k| g[i % 3][k] * x[3 * (i / 3) + k]).sum())
    }

    #[test]
    fn energy_of_homogeneous_strains_is_the_continuum_density_times_h_a() {
        // A = 0.5 * 0.01 * 0.008 = 4e-5 m^2, h = 1e-3 m: h A = 4e-8 m^3.
        let rest = MembraneRest::new(&rest_triangle(), &material(), 0.3).unwrap();
        let (lambda, mu) = (3e6 / 0.91, 1e7 / 2.6);
        assert!((rest.lambda_ha / 4e-8 - lambda).abs() < 1e-6 * lambda);
        // Stretch 1 + s along x: E11 = ((1+s)^2 - 1)/2, W = (mu + lambda/2) E11^2.
        let s = 0.1;
        let e11 = ((1.0 + s) * (1.0f64 + s) - 1.0) / 2.0;
        let svk = Membrane::default();
        let x = deformed([[1.0 + s, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let want = 4e-8 * (mu + lambda / 2.0) * e11 * e11;
        assert!((svk.energy(&x, &rest) / want - 1.0).abs() < 1e-12);
        // Neo-Hookean: C = diag((1+s)^2, 1), J = 1 + s.
        let nh = Membrane { model: MembraneModel::NeoHookean };
        let lj = (1.0f64 + s).ln();
        let want = 4e-8 * (mu / 2.0 * ((1.0 + s) * (1.0 + s) - 1.0) - mu * lj + lambda / 2.0 * lj * lj);
        assert!((nh.energy(&x, &rest) / want - 1.0).abs() < 1e-12);
        // Simple shear x += g y: E12 = g/2, E22 = g^2/2; W = mu (2 E12^2 + E22^2) + lambda/2 E22^2.
        let g = 0.05;
        let x = deformed([[1.0, g, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let (e12, e22) = (g / 2.0, g * g / 2.0);
        let want = 4e-8 * (mu * (2.0 * e12 * e12 + e22 * e22) + lambda / 2.0 * e22 * e22);
        assert!((svk.energy(&x, &rest) / want - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_degenerate_triangle_has_infinite_neo_hookean_energy() {
        let rest = MembraneRest::new(&rest_triangle(), &material(), 0.3).unwrap();
        let nh = Membrane { model: MembraneModel::NeoHookean };
        // Apex on the base line: det C = 0.
        let flat = deformed([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]);
        assert_eq!(nh.energy(&flat, &rest), f64::INFINITY);
        let d = crate::diff::evaluate(&nh, &flat, &rest, crate::energy::Backend::Ad, Default::default());
        assert_eq!(d.value, f64::INFINITY);
        // St. Venant-Kirchhoff: finite, E22 = -1/2: W = (mu + lambda/2) / 4.
        let svk = Membrane::default().energy(&flat, &rest);
        let (lambda, mu) = (3e6 / 0.91, 1e7 / 2.6);
        assert!((svk / (4e-8 * (mu + lambda / 2.0) / 4.0) - 1.0).abs() < 1e-12);
        // Folded through (the mirror image y -> -y): a rigid rotation, the rest energy 0.
        let mirror = deformed([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert!(nh.energy(&mirror, &rest).abs() < 1e-20);
    }

    #[test]
    fn a_degenerate_rest_triangle_is_an_error() {
        let x = SVector::<f64, 9>::from([0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.02, 0.0, 0.0]);
        let e = MembraneRest::new(&x, &material(), 0.3).unwrap_err();
        assert!(e.to_string().starts_with("membrane: rest triangle area (m^2) = 0 is invalid"), "{e}");
    }
}

#[cfg(all(test, feature = "testing"))]
mod property_tests {
    use super::*;
    use crate::testing::proptest::prelude::*;

    /// Random well-shaped rest triangles of size 1 cm ([`crate::testing::triangle_coords`]),
    /// deformed by a random homogeneous map `I + G` (entries of `G` in [-0.3, 0.3]) plus a
    /// random rigid motion, Y log-uniform in [1e5, 1e9] Pa, h in [1e-4, 1e-2] m, nu in
    /// (-0.9, 0.49).
    fn cases() -> impl Strategy<Value = (SVector<f64, 9>, MembraneRest)> {
        (
            crate::testing::triangle_coords(1e-2),
            prop::array::uniform9(-0.3..0.3f64),
            crate::testing::log_uniform(1e5, 1e9),
            crate::testing::log_uniform(1e-4, 1e-2),
            -0.9..0.49f64,
        )
            .prop_map(|(x, g, y, h, nu)| {
                let rest = MembraneRest::new(&x, &Material::new(y, h).with_poisson_ratio(nu), nu).unwrap();
                let xd = SVector::<f64, 9>::from_fn(|i, _| {
                    let (a, c) = (i / 3, i % 3);
                    x[i] + (0..3).map(|k| g[3 * c + k] * x[3 * a + k]).sum::<f64>()
                });
                (xd, rest)
            })
    }

    /// Rest data of the triangle at rest in configuration `x`, constants kept from `r`.
    fn rest_from(x: &SVector<f64, 9>, r: &MembraneRest) -> MembraneRest {
        let m = Material::new(1.0, 1.0).with_poisson_ratio(0.0);
        MembraneRest { inv_shape: MembraneRest::new(x, &m, 0.0).unwrap().inv_shape, ..*r }
    }

    crate::stencil_property_tests!(svk_props, Membrane::default(), 9, cases(), rest_from = Some(rest_from));
    crate::stencil_property_tests!(
        neo_hookean_props,
        Membrane { model: MembraneModel::NeoHookean },
        9,
        cases(),
        rest_from = Some(rest_from)
    );
}
