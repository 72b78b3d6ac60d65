//! A stencil bound to its node lists and rest data: the object the assembler sees.

use super::{Backend, Derivs, EnergyError, HessianMode, Stencil, StencilDim};
use crate::diff;
use nalgebra::{Const, SVector};
use std::ops::Range;

/// True if every entry is finite; branch-free and vectorizable (`x * 0` is 0 for finite `x`,
/// NaN otherwise, and NaN survives the sums).
#[inline(always)]
fn all_finite(v: &[f64]) -> bool {
    let mut acc = [0.0f64; 8];
    let chunks = v.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            acc[i] += c[i] * 0.0;
        }
    }
    for (i, &x) in rest.iter().enumerate() {
        acc[i] += x * 0.0;
    }
    acc.iter().sum::<f64>() == 0.0
}

/// True if the energy, gradient and Hessian of `d` are all finite.
#[inline(always)]
fn derivs_finite<const N: usize>(d: &Derivs<N>) -> bool {
    d.value.is_finite() && all_finite(d.grad.as_slice()) && all_finite(d.hess.as_slice())
}

/// The callback of [`ElasticTerm::visit_derivatives`]: `(k, energy, grad, hess)` of stencil
/// `k` (J, N, N/m; local DOF order, `hess` column-major).
pub type StencilVisitor<'a> = dyn FnMut(usize, f64, &[f64], &[f64]) + 'a;

/// A term of the total energy, object-safe so the stepper never names a concrete energy.
///
/// Index conventions: `q` is the global DOF vector (3 per node, DOF `3i + c` is coordinate
/// `c` of node `i`, m). The assembler ([`crate::assembly`]) owns where each stencil's local
/// entries go in the global arrays.
pub trait ElasticTerm: Send + Sync {
    /// Short name ("stretch", "bend", ...), used in outputs.
    fn name(&self) -> &str;
    /// Rename the term (outputs use the name).
    fn set_name(&mut self, name: &str);
    /// The derivative backend in use.
    fn backend(&self) -> Backend;
    /// Choose the derivative backend; `Analytic` fails for terms without a kernel.
    fn set_backend(&mut self, backend: Backend) -> Result<(), EnergyError>;
    /// The Hessian mode in use.
    fn hessian_mode(&self) -> HessianMode;
    /// Choose the Hessian mode; `GaussNewton` fails for terms without a strain form.
    fn set_hessian_mode(&mut self, mode: HessianMode) -> Result<(), EnergyError>;
    /// Number of stencils.
    fn len(&self) -> usize;
    /// True if the term has no stencil.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Nodes per stencil (2 for an edge, 4 for a hinge, ...).
    fn nodes_per_stencil(&self) -> usize;
    /// The node indices (0-based) of stencil `k`.
    fn stencil_nodes(&self, k: usize) -> &[usize];
    /// Energy (J) of stencil `k` at `q`.
    fn stencil_energy(&self, q: &[f64], k: usize) -> f64;
    /// Total energy (J) of the term at `q`.
    fn energy(&self, q: &[f64]) -> f64 {
        (0..self.len()).map(|k| self.stencil_energy(q, k)).sum()
    }
    /// Add the gradient (N) into `grad` (length 3 x nodes); return the energy (J), or the
    /// first stencil whose gradient is not finite.
    fn add_gradient(&self, q: &[f64], grad: &mut [f64]) -> Result<f64, usize>;
    /// Compute the local derivatives of the stencils `stencils`, in ascending order, with the
    /// term's backend and Hessian mode, and hand each to `visit(k, energy, grad, hess)`: `energy` in J, `grad` (N, length `n = 3 x
    /// nodes_per_stencil`) and `hess` (N/m, `n x n` column-major, the layout the
    /// [`crate::assembly::ScatterMap`] local indices refer to) in local DOF order. Stops at the first stencil
    /// whose energy or derivatives are not finite, without visiting it, and returns its index.
    /// `stencils` must lie within `0..len()`.
    ///
    /// This is what the assembly calls: once over all stencils serially, one contiguous range
    /// per thread in parallel ([`crate::assembly::Assembler::set_parallel`]); the caller does
    /// the scattering.
    fn visit_derivatives(&self, q: &[f64], stencils: Range<usize>, visit: &mut StencilVisitor<'_>)
    -> Result<(), usize>;
}

/// A [`Stencil`] with `N` coordinates applied to a list of node tuples with per-stencil rest
/// data.
pub struct StencilTerm<S: Stencil<N>, const N: usize> {
    stencil: S,
    nodes: Vec<usize>,
    rest: Vec<S::Rest>,
    backend: Backend,
    hessian_mode: HessianMode,
    name: String,
}

/// A two-node term (edges).
pub type EdgeTerm<S> = StencilTerm<S, 6>;
/// A three-node term (triangles).
pub type TriangleTerm<S> = StencilTerm<S, 9>;
/// A four-node term (hinges).
pub type HingeTerm<S> = StencilTerm<S, 12>;
/// A one-node term (anchors, per-node potentials; not translation invariant).
pub type NodeTerm<S> = StencilTerm<S, 3>;

impl<S: Stencil<N>, const N: usize> StencilTerm<S, N>
where
    Const<N>: StencilDim<N>,
{
    /// A term over `stencils` (each the `N / 3` node indices, 0-based) with `rest[k]` the rest
    /// data of stencil `k`. `n_nodes` is the mesh's node count, for validation.
    pub fn new<A: AsRef<[usize]>>(
        stencil: S,
        stencils: &[A],
        rest: Vec<S::Rest>,
        n_nodes: usize,
    ) -> Result<Self, EnergyError> {
        let k = N / 3;
        let mut flat = Vec::with_capacity(stencils.len() * k);
        for (i, s) in stencils.iter().enumerate() {
            let s = s.as_ref();
            if s.len() != k {
                return Err(EnergyError::InvalidParameter {
                    what: format!("term '{}': stencil {i} node count", stencil.name()),
                    value: s.len() as f64,
                    expected: format!("{k} nodes"),
                });
            }
            flat.extend_from_slice(s);
        }
        Self::from_flat(stencil, flat, rest, n_nodes)
    }

    /// As [`StencilTerm::new`] with the node lists concatenated (`N / 3` per stencil).
    pub fn from_flat(stencil: S, nodes: Vec<usize>, rest: Vec<S::Rest>, n_nodes: usize) -> Result<Self, EnergyError> {
        let k = N / 3;
        let name = stencil.name().to_string();
        if nodes.len() != rest.len() * k {
            return Err(EnergyError::RestLength { term: name, stencils: nodes.len() / k.max(1), rest: rest.len() });
        }
        if let Some(pos) = nodes.iter().position(|&n| n >= n_nodes) {
            return Err(EnergyError::NodeOutOfRange { term: name, stencil: pos / k, node: nodes[pos], n_nodes });
        }
        Ok(Self { stencil, nodes, rest, backend: Backend::Ad, hessian_mode: HessianMode::Exact, name })
    }

    /// Rename the term (outputs use the name).
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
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

    /// Local coordinates of stencil `k`.
    #[inline(always)]
    pub fn gather(&self, q: &[f64], k: usize) -> SVector<f64, N> {
        let nodes = &self.nodes[k * (N / 3)..(k + 1) * (N / 3)];
        SVector::from_fn(|i, _| q[3 * nodes[i / 3] + i % 3])
    }

    /// Derivatives of stencil `k` at `q` with the term's backend.
    #[inline(always)]
    pub fn local(&self, q: &[f64], k: usize) -> Derivs<N> {
        let x = self.gather(q, k);
        diff::evaluate(&self.stencil, &x, &self.rest[k], self.backend, self.hessian_mode)
    }

    /// Coordinates of a unit reference stencil (node a at (a, a^2, a^3)), for probing the
    /// stencil's optional methods.
    fn gather_first(&self) -> SVector<f64, N> {
        SVector::from_fn(|i, _| ((i / 3) as f64 + 1.0).powi(i as i32 % 3 + 1))
    }

    #[inline(always)]
    fn scatter_gradient(&self, k: usize, g: &SVector<f64, N>, grad: &mut [f64]) {
        let nodes = &self.nodes[k * (N / 3)..(k + 1) * (N / 3)];
        for i in 0..N {
            grad[3 * nodes[i / 3] + i % 3] += g[i];
        }
    }
}

impl<S: Stencil<N>, const N: usize> ElasticTerm for StencilTerm<S, N>
where
    Const<N>: StencilDim<N>,
{
    fn name(&self) -> &str {
        &self.name
    }
    fn set_name(&mut self, name: &str) {
        self.name = name.to_string();
    }
    fn backend(&self) -> Backend {
        self.backend
    }
    fn set_backend(&mut self, backend: Backend) -> Result<(), EnergyError> {
        if backend == Backend::Analytic && !self.stencil.has_analytic() {
            return Err(EnergyError::NoAnalytic { term: self.name.clone() });
        }
        self.backend = backend;
        Ok(())
    }
    fn hessian_mode(&self) -> HessianMode {
        self.hessian_mode
    }
    fn set_hessian_mode(&mut self, mode: HessianMode) -> Result<(), EnergyError> {
        if mode == HessianMode::GaussNewton && !self.rest.is_empty() {
            let x = self.gather_first();
            if self.stencil.strain(&x, &self.rest[0]).is_none() {
                return Err(EnergyError::NoStrainForm { term: self.name.clone() });
            }
        }
        self.hessian_mode = mode;
        Ok(())
    }
    fn len(&self) -> usize {
        self.rest.len()
    }
    fn nodes_per_stencil(&self) -> usize {
        N / 3
    }
    fn stencil_nodes(&self, k: usize) -> &[usize] {
        &self.nodes[k * (N / 3)..(k + 1) * (N / 3)]
    }
    fn stencil_energy(&self, q: &[f64], k: usize) -> f64 {
        self.stencil.energy(&self.gather(q, k), &self.rest[k])
    }
    fn add_gradient(&self, q: &[f64], grad: &mut [f64]) -> Result<f64, usize> {
        let mut total = 0.0;
        for k in 0..self.len() {
            let x = self.gather(q, k);
            let (e, g) = diff::gradient(&self.stencil, &x, &self.rest[k], self.backend);
            if !(e.is_finite() && all_finite(g.as_slice())) {
                return Err(k);
            }
            total += e;
            self.scatter_gradient(k, &g, grad);
        }
        Ok(total)
    }
    fn visit_derivatives(
        &self,
        q: &[f64],
        stencils: Range<usize>,
        visit: &mut StencilVisitor<'_>,
    ) -> Result<(), usize> {
        for k in stencils {
            let d = self.local(q, k);
            if !derivs_finite(&d) {
                return Err(k);
            }
            visit(k, d.value, d.grad.as_slice(), d.hess.as_slice());
        }
        Ok(())
    }
}
