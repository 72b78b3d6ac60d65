//! Edge stretching: `E_s = 1/2 k_s (|e| / l - 1)^2`, `k_s = sqrt(3)/2 Y h l^2`.
//!
//! Stencil: the two end nodes of an edge (N = 6), `e = x1 - x0`. `l` is the rest length (m),
//! `Y` Young's modulus (Pa), `h` the thickness (m); `k_s` has units of N m (J), so `E_s` is
//! in J. On an equilateral mesh this spring network has in-plane modulus `Y h` and Poisson
//! ratio 1/3.

use super::material::Material;
use super::registry::{NoParams, TermContext, TermKind};
use super::{Derivs, EdgeTerm, ElasticTerm, EnergyError, Stencil};
use crate::diff::real::{Real, node, norm};
use crate::mesh::{Topology, TriMesh};
use nalgebra::{Matrix3, SVector, Vector3};

/// The stretching energy of one edge.
#[derive(Clone, Copy, Debug, Default)]
pub struct Stretch;

/// Rest data of one edge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StretchRest {
    /// Rest length `l` (m), > 0.
    pub length: f64,
    /// Stiffness `k_s` (J).
    pub stiffness: f64,
}

impl StretchRest {
    /// Rest length `length` (m) with the material's spring stiffness
    /// `k_s = sqrt(3)/2 Y h l^2` ([`Material::edge_stiffness`]).
    pub fn for_material(length: f64, material: &Material) -> Self {
        Self { length, stiffness: material.edge_stiffness(length) }
    }
}

/// The edge strain `|x1 - x0| / l - 1` (dimensionless).
#[inline(always)]
pub fn edge_strain<T: Real>(x: &SVector<T, 6>, rest: &StretchRest) -> T {
    norm(&(node(x, 1) - node(x, 0))) / rest.length - 1.0
}

impl Stencil<6> for Stretch {
    type Rest = StretchRest;
    const TRANSLATION_INVARIANT: bool = true;

    fn name(&self) -> &'static str {
        "stretch"
    }

    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 6>, rest: &StretchRest) -> T {
        let s = edge_strain(x, rest);
        s * s * (0.5 * rest.stiffness)
    }

    #[inline(always)]
    fn strain<T: Real>(&self, x: &SVector<T, 6>, rest: &StretchRest) -> Option<(T, f64)> {
        Some((edge_strain(x, rest), rest.stiffness))
    }

    /// `g_1 = k_s s / l e_hat = -g_0`; `H_11 = k_s / l (e_hat e_hat^T / l + s (I - e_hat e_hat^T) / |e|)`,
    /// `H_00 = H_11 = -H_01`, with `s = |e|/l - 1`.
    #[inline]
    fn analytic(&self, x: &SVector<f64, 6>, rest: &StretchRest) -> Option<Derivs<6>> {
        let e: Vector3<f64> = node(x, 1) - node(x, 0);
        let len = e.norm();
        let inv_l = 1.0 / rest.length;
        let s = len * inv_l - 1.0;
        let u = e / len;
        let gd = rest.stiffness * s * inv_l;
        let uu = u * u.transpose();
        let k: Matrix3<f64> = uu * (rest.stiffness * inv_l * inv_l) + (Matrix3::identity() - uu) * (gd / len);
        let mut d = Derivs::<6>::zeros();
        d.value = 0.5 * rest.stiffness * s * s;
        for c in 0..3 {
            d.grad[3 + c] = gd * u[c];
            d.grad[c] = -gd * u[c];
            for r in 0..3 {
                d.hess[(r, c)] = k[(r, c)];
                d.hess[(3 + r, 3 + c)] = k[(r, c)];
                d.hess[(r, 3 + c)] = -k[(r, c)];
                d.hess[(3 + r, c)] = -k[(r, c)];
            }
        }
        Some(d)
    }

    fn has_analytic(&self) -> bool {
        true
    }
}

/// The stretching term of a mesh: one stencil per unique edge, rest lengths from the mesh's
/// current positions, `k_s` from the material.
pub fn term(mesh: &TriMesh, topology: &Topology, material: &Material) -> Result<EdgeTerm<Stretch>, EnergyError> {
    material.validate()?;
    let rest = topology
        .edges
        .iter()
        .map(|[a, b]| StretchRest::for_material((mesh.positions[*b] - mesh.positions[*a]).norm(), material))
        .collect();
    EdgeTerm::new(Stretch, &topology.edges, rest, mesh.n_nodes())
}

impl TermKind for Stretch {
    const KIND: &'static str = "stretch";
    const SUMMARY: &'static str =
        "edge springs E = 1/2 k_s (|e|/l - 1)^2, k_s = sqrt(3)/2 Y h l^2 (material); no parameters";
    type Params = NoParams;
    fn build(_: &NoParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        Ok(Box::new(term(ctx.mesh, ctx.topology, ctx.material()?)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn course_stiffness_and_energy_of_a_stretched_edge() {
        // l = 0.01 m, Y = 1e7 Pa, h = 1e-3 m: k_s = sqrt(3)/2 * 1e7 * 1e-3 * 1e-4 = 0.8660254 J.
        let rest = StretchRest::for_material(0.01, &Material::new(1e7, 1e-3));
        assert!((rest.stiffness - 0.866_025_403_784_438_6).abs() < 1e-12);
        // Stretched by 10 %: E = 1/2 * 0.8660254 * 0.01 = 4.330127e-3 J.
        let x = SVector::<f64, 6>::from([0.0, 0.0, 0.0, 0.011, 0.0, 0.0]);
        let e = Stretch.energy(&x, &rest);
        assert!((e - 4.330_127_018_922_193e-3).abs() < 1e-15);
    }
}
