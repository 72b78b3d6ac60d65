//! Hinge bending: `E_b = 1/2 k_b (theta - theta_bar)^2`, `k_b = 2/sqrt(3) Y h^3 / 12`.
//!
//! Stencil (N = 12): `x0, x1` the shared edge, `x2` the opposite node of the first triangle,
//! `x3` that of the second. `e0 = x1 - x0`, `e1 = x2 - x0`, `e2 = x3 - x0`,
//! `n0 = e0 x e1`, `n1 = e2 x e0`; `theta` is the signed angle from `n0` to `n1` about `e0`,
//! `theta = atan2((n0 x n1) . e0 / |e0|, n0 . n1)` in (-pi, pi] rad, 0 for a flat,
//! consistently oriented pair. The generic energy evaluates it as
//! `atan2(-(e2 . n0) |e0|, n0 . n1)`, the same angle (`(n0 x n1) . e0 = -(e2 . n0) |e0|^2`)
//! with fewer operations (12 % off the AD hinge); the analytic kernel keeps the first form
//! (the second made the kernel benchmark's compiled loop 3.4x slower, `cargo bench --bench
//! kernels`). `theta_bar` (rad) is the rest angle: 0 for a plate, the rest mesh's angle for
//! a shell.
//!
//! The energy uses `delta = theta - theta_bar` wrapped into (-pi, pi], so it is continuous
//! when a hinge folds through `theta = pi` (its gradient flips there: a fold that far has
//! the two triangles on top of each other, and no physical scene should reach it).
//!
//! A degenerate stencil in the current configuration (a triangle of zero area, which
//! includes a zero-length shared edge) has no dihedral angle: [`dihedral_angle`] returns
//! NaN there (value and every derivative), in all backends, so that
//! [`crate::assembly::Assembler::assemble`] reports the stencil as a
//! [`crate::assembly::NonFiniteError`] instead of using a made-up angle.

mod analytic;
pub mod geometry;

pub use geometry::{HingeFrame, HingeRest, dihedral_angle, wrap_angle};

use super::material::Material;
use super::registry::{NoParams, TermContext, TermKind};
use super::{Derivs, ElasticTerm, EnergyError, HingeTerm, Stencil};
use crate::diff::real::Real;
use crate::mesh::{Topology, TriMesh};
use nalgebra::SVector;

/// The bending energy of one hinge.
#[derive(Clone, Copy, Debug, Default)]
pub struct Hinge;

impl Stencil<12> for Hinge {
    type Rest = HingeRest;
    const TRANSLATION_INVARIANT: bool = true;

    fn name(&self) -> &'static str {
        "bend"
    }

    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 12>, rest: &HingeRest) -> T {
        let delta = wrap_angle(dihedral_angle(x) - rest.angle);
        delta * delta * (0.5 * rest.stiffness)
    }

    #[inline(always)]
    fn strain<T: Real>(&self, x: &SVector<T, 12>, rest: &HingeRest) -> Option<(T, f64)> {
        Some((wrap_angle(dihedral_angle(x) - rest.angle), rest.stiffness))
    }

    fn analytic(&self, x: &SVector<f64, 12>, rest: &HingeRest) -> Option<Derivs<12>> {
        Some(analytic::derivs(x, rest))
    }

    fn has_analytic(&self) -> bool {
        true
    }
}

/// The bending term of a mesh: one stencil per hinge, rest angles `theta_bar` measured on
/// the mesh's current positions (0 for a flat mesh: a plate; the rest curvature of a
/// shell), `k_b` from the material.
pub fn term(mesh: &TriMesh, topology: &Topology, material: &Material) -> Result<HingeTerm<Hinge>, EnergyError> {
    material.validate()?;
    let q = mesh.dofs();
    let stencils: Vec<[usize; 4]> = topology.hinges.iter().map(|h| h.nodes).collect();
    let rest = stencils
        .iter()
        .map(|s| {
            let x = SVector::<f64, 12>::from_fn(|i, _| q[3 * s[i / 3] + i % 3]);
            HingeRest::for_material(dihedral_angle(&x), material)
        })
        .collect();
    HingeTerm::new(Hinge, &stencils, rest, mesh.n_nodes())
}

impl TermKind for Hinge {
    const KIND: &'static str = "bend";
    const SUMMARY: &'static str =
        "hinge bending E = 1/2 k_b (theta - theta_bar)^2, k_b = 2/sqrt(3) Y h^3/12 (material); no parameters";
    type Params = NoParams;
    fn build(_: &NoParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        Ok(Box::new(term(ctx.mesh, ctx.topology, ctx.material()?)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stencil(z3: f64) -> SVector<f64, 12> {
        SVector::from([0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.005, 0.01, 0.0, 0.005, -0.01, z3])
    }

    #[test]
    fn sign_convention_of_the_course_example() {
        // Raising x3 by 1 mm: theta = -atan(0.1) = -0.0996687 rad; lowering it: +0.0996687.
        assert!((dihedral_angle(&stencil(0.001)) + 0.1f64.atan()).abs() < 1e-15);
        assert!((dihedral_angle(&stencil(-0.001)) - 0.1f64.atan()).abs() < 1e-15);
        assert!((0.1f64.atan() - 0.099_668_652_491_162).abs() < 1e-12);
        assert_eq!(dihedral_angle(&stencil(0.0)), 0.0);
    }

    #[test]
    fn course_bending_stiffness() {
        // Y = 1e7 Pa, h = 1e-3 m: k_b = 2/sqrt(3) * 1e7 * 1e-9 / 12 = 9.6225045e-4 J.
        let r = HingeRest::for_material(0.0, &Material::new(1e7, 1e-3));
        assert!((r.stiffness - 9.622_504_486_493_763e-4).abs() < 1e-16);
    }
}
