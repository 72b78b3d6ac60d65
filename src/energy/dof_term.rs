//! A stencil bound to lists of global DOFs: the term type of energies that gather DOFs
//! other than node coordinates ([`crate::dofs`]), such as the `midedge` bending term (three
//! triangles' worth of node coordinates and three edge scalars).
//!
//! Where a [`super::StencilTerm`] maps local DOF `3a + c` to coordinate `c` of its node `a`,
//! a [`DofTerm`] stores the global DOF of every local DOF, so a stencil can mix node
//! coordinates with entries of any DOF group. It keeps the nodes a stencil involves beside
//! (for messages and for the energy shares of outputs).

use super::term::{all_finite, derivs_finite};
use super::{
    Backend, Derivs, ElasticTerm, EnergyError, Field, HessianMode, Projection, Stencil, StencilDim, StencilDofs,
    StencilNodes, StencilVisitor,
};
use crate::diff;
use nalgebra::{Const, SVector};
use std::ops::Range;

/// A [`Stencil`] with `N` local DOFs applied to lists of global DOFs (`N` per stencil), with
/// per-stencil rest data.
pub struct DofTerm<S: Stencil<N>, const N: usize> {
    stencil: S,
    dofs: Vec<usize>,
    nodes: Vec<usize>,
    nodes_per: usize,
    rest: Vec<S::Rest>,
    backend: Backend,
    hessian_mode: HessianMode,
    name: String,
    fields: Option<FieldFn>,
}

/// A term's output fields at `q` (m and the other groups' units) for the mesh's triangles.
pub type FieldFn = Box<dyn Fn(&[f64], &[[usize; 3]]) -> Vec<Field> + Send + Sync>;

impl<S: Stencil<N>, const N: usize> DofTerm<S, N>
where
    Const<N>: StencilDim<N>,
{
    /// A term over stencils whose local DOF `i` is global DOF `dofs[N k + i]` (`n_dofs` the
    /// model's DOF count, for validation), involving the nodes `nodes[nodes_per k ..
    /// nodes_per (k + 1)]`, with `rest[k]` the rest data of stencil `k`.
    pub fn new(
        stencil: S,
        dofs: Vec<usize>,
        nodes: Vec<usize>,
        nodes_per: usize,
        rest: Vec<S::Rest>,
        n_dofs: usize,
    ) -> Result<Self, EnergyError> {
        let name = stencil.name().to_string();
        if dofs.len() != rest.len() * N || nodes.len() != rest.len() * nodes_per || nodes_per > StencilNodes::MAX {
            return Err(EnergyError::RestLength { term: name, stencils: dofs.len() / N, rest: rest.len() });
        }
        if N > StencilDofs::MAX {
            return Err(EnergyError::InvalidParameter {
                what: format!("term '{name}': DOFs per stencil"),
                value: N as f64,
                expected: format!("at most {}", StencilDofs::MAX),
            });
        }
        if let Some(pos) = dofs.iter().position(|&d| d >= n_dofs) {
            return Err(EnergyError::InvalidParameter {
                what: format!("term '{name}': stencil {} DOF", pos / N),
                value: dofs[pos] as f64,
                expected: format!("a DOF index below {n_dofs}"),
            });
        }
        Ok(Self {
            stencil,
            dofs,
            nodes,
            nodes_per,
            rest,
            backend: Backend::Ad,
            hessian_mode: HessianMode::Exact,
            name,
            fields: None,
        })
    }

    /// Output fields of the term ([`ElasticTerm::output_fields`]).
    pub fn with_fields(mut self, fields: FieldFn) -> Self {
        self.fields = Some(fields);
        self
    }

    /// The stencil.
    pub fn stencil(&self) -> &S {
        &self.stencil
    }

    /// Rest data of every stencil.
    pub fn rest(&self) -> &[S::Rest] {
        &self.rest
    }

    /// Local DOFs of stencil `k`.
    #[inline(always)]
    pub fn gather(&self, q: &[f64], k: usize) -> SVector<f64, N> {
        let dofs = &self.dofs[k * N..(k + 1) * N];
        SVector::from_fn(|i, _| q[dofs[i]])
    }

    /// Derivatives of stencil `k` at `q` in Hessian mode `mode`.
    #[inline(always)]
    pub fn local_in(&self, q: &[f64], k: usize, mode: HessianMode) -> Derivs<N> {
        diff::evaluate(&self.stencil, &self.gather(q, k), &self.rest[k], self.backend, mode)
    }
}

impl<S: Stencil<N>, const N: usize> ElasticTerm for DofTerm<S, N>
where
    Const<N>: StencilDim<N>,
{
    super::term_settings!(stencil);
    fn set_hessian_mode(&mut self, mode: HessianMode) -> Result<(), EnergyError> {
        if mode == HessianMode::GaussNewton
            && let Some(r) = self.rest.first()
            && self.stencil.strain(&SVector::<f64, N>::zeros(), r).is_none()
        {
            return Err(EnergyError::NoStrainForm { term: self.name.clone() });
        }
        self.hessian_mode = mode;
        Ok(())
    }
    fn len(&self) -> usize {
        self.rest.len()
    }
    fn nodes_per_stencil(&self) -> usize {
        self.nodes_per
    }
    fn stencil_nodes(&self, k: usize) -> StencilNodes {
        StencilNodes::new(&self.nodes[k * self.nodes_per..(k + 1) * self.nodes_per])
    }
    fn dofs_per_stencil(&self) -> usize {
        N
    }
    fn stencil_dofs(&self, k: usize) -> StencilDofs {
        StencilDofs::new(&self.dofs[k * N..(k + 1) * N])
    }
    fn stencil_energy(&self, q: &[f64], k: usize) -> f64 {
        self.stencil.energy(&self.gather(q, k), &self.rest[k])
    }
    fn add_gradient(&self, q: &[f64], grad: &mut [f64]) -> Result<f64, usize> {
        let mut total = 0.0;
        for k in 0..self.len() {
            let (e, g) = diff::gradient(&self.stencil, &self.gather(q, k), &self.rest[k], self.backend);
            if !(e.is_finite() && all_finite(g.as_slice())) {
                return Err(k);
            }
            total += e;
            for (i, &d) in self.dofs[k * N..(k + 1) * N].iter().enumerate() {
                grad[d] += g[i];
            }
        }
        Ok(total)
    }
    fn visit_derivatives(
        &self,
        q: &[f64],
        stencils: Range<usize>,
        projection: Projection,
        visit: &mut StencilVisitor<'_>,
    ) -> Result<(), usize> {
        let mode = projection.mode_for(self.hessian_mode);
        for k in stencils {
            let d = self.local_in(q, k, mode);
            if !derivs_finite(&d) {
                return Err(k);
            }
            visit(k, d.value, d.grad.as_slice(), d.hess.as_slice());
        }
        Ok(())
    }
    fn is_dissipative(&self) -> bool {
        S::DISSIPATIVE
    }
    fn output_fields(&self, q: &[f64], triangles: &[[usize; 3]]) -> Vec<Field> {
        self.fields.as_ref().map(|f| f(q, triangles)).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Real;

    /// E = 1/2 k (s - (z1 - z0))^2 over two nodes' z and one extra scalar s.
    struct Coupled;
    impl Stencil<7> for Coupled {
        type Rest = f64;
        fn name(&self) -> &'static str {
            "coupled"
        }
        fn energy<T: Real>(&self, x: &SVector<T, 7>, k: &f64) -> T {
            let d = x[6] - (x[5] - x[2]);
            d * d * (0.5 * k)
        }
    }

    /// The gradient lands on the gathered global DOFs (an extra DOF at index 6 after two
    /// nodes), and the assembler's scatter map puts the Hessian's coupling entry at
    /// (extra, z1) with the analytic value -k.
    #[test]
    fn a_stencil_over_node_and_extra_dofs_scatters_where_it_gathers() {
        let term = DofTerm::new(Coupled, vec![0, 1, 2, 3, 4, 5, 6], vec![0, 1], 2, vec![2.0], 7).unwrap();
        let q = [0.0, 0.0, 0.1, 1.0, 0.0, 0.4, 0.5];
        let mut g = vec![0.0; 7];
        let e = term.add_gradient(&q, &mut g).unwrap();
        // d = 0.5 - 0.3 = 0.2: E = 0.04, dE/ds = 0.4, dE/dz1 = -0.4, dE/dz0 = 0.4.
        assert!((e - 0.04).abs() < 1e-15);
        for (i, want) in [(2, 0.4), (5, -0.4), (6, 0.4)] {
            assert!((g[i] - want).abs() < 1e-14, "{i}: {}", g[i]);
        }
        let terms: Vec<Box<dyn ElasticTerm>> = vec![Box::new(term)];
        let mut asm = crate::assembly::Assembler::new(&terms, 7, &[true; 7]);
        let mut grad = vec![0.0; 7];
        asm.assemble(&terms, &q, &mut grad).unwrap();
        let h = asm.hessian();
        let (cp, ri, v) = (h.symbolic().col_ptr(), h.symbolic().row_idx(), h.val());
        let entry = |r: usize, c: usize| (cp[c]..cp[c + 1]).find(|&s| ri[s] == r).map(|s| v[s]);
        assert_eq!((entry(6, 5), entry(6, 6), entry(6, 2)), (Some(-2.0), Some(2.0), Some(2.0)));
        assert!(DofTerm::new(Coupled, vec![0, 1, 2, 3, 4, 5, 9], vec![0, 1], 2, vec![2.0], 7).is_err());
    }
}
