//! A stencil bound to its node lists and rest data: the object the assembler sees.

use super::{Backend, Derivs, EnergyError, Field, HessianMode, Stencil, StencilDim, StepData, StepHandle};
use crate::diff;
use nalgebra::{Const, SVector};
use std::ops::Range;

/// True if every entry is finite; branch-free and vectorizable (`x * 0` is 0 for finite `x`,
/// NaN otherwise, and NaN survives the sums).
#[inline(always)]
pub(crate) fn all_finite(v: &[f64]) -> bool {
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
pub(crate) fn derivs_finite<const N: usize>(d: &Derivs<N>) -> bool {
    d.value.is_finite() && all_finite(d.grad.as_slice()) && all_finite(d.hess.as_slice())
}

/// Which local Hessians an assembly asks of a term ([`ElasticTerm::visit_derivatives`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Projection {
    /// The term's own Hessian mode.
    #[default]
    AsConfigured,
    /// Every stencil's Hessian positive semi-definite: a term in mode `exact` delivers its
    /// Hessians projected ([`HessianMode::Projected`]); `gauss_newton` and `projected` are
    /// PSD already and unchanged. Newton's fallback for indefinite Hessians uses it.
    Forced,
}

impl Projection {
    /// The Hessian mode a term configured with `mode` evaluates in under this projection.
    #[inline]
    pub fn mode_for(self, mode: HessianMode) -> HessianMode {
        match (self, mode) {
            (Projection::Forced, HessianMode::Exact) => HessianMode::Projected,
            (_, mode) => mode,
        }
    }
}

/// The callback of [`ElasticTerm::visit_derivatives`]: `(k, energy, grad, hess)` of stencil
/// `k` (J, N, N/m; local DOF order, `hess` column-major).
pub type StencilVisitor<'a> = dyn FnMut(usize, f64, &[f64], &[f64]) + 'a;

/// The node indices (0-based) of one stencil, by value (at most [`StencilNodes::MAX`]):
/// what [`ElasticTerm::stencil_nodes`] returns, so that a term whose stencil list changes
/// during a solve (behind a lock, e.g. contact pairs) can hand them out. Dereferences to
/// `&[usize]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StencilNodes {
    nodes: [usize; StencilNodes::MAX],
    len: usize,
}

impl StencilNodes {
    /// The most nodes of a stencil (N = 24 coordinates).
    pub const MAX: usize = 8;

    /// The nodes `nodes` (at most [`StencilNodes::MAX`]).
    #[inline]
    pub fn new(nodes: &[usize]) -> Self {
        let mut s = Self { nodes: [0; Self::MAX], len: nodes.len() };
        s.nodes[..nodes.len()].copy_from_slice(nodes);
        s
    }

    /// The nodes as a slice.
    #[inline]
    pub fn as_slice(&self) -> &[usize] {
        &self.nodes[..self.len]
    }
}

/// The global DOF indices (0-based) of one stencil in local DOF order, by value (at most
/// [`StencilDofs::MAX`]): what [`ElasticTerm::stencil_dofs`] returns. For a stencil of
/// nodes only, local DOF `3a + c` is global DOF `3 nodes[a] + c`; a stencil that gathers
/// other DOF groups ([`crate::dofs`]) lists them after its nodes' coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StencilDofs {
    dofs: [usize; StencilDofs::MAX],
    len: usize,
}

impl StencilDofs {
    /// The most DOFs of a stencil.
    pub const MAX: usize = 24;

    /// The DOFs `dofs` (at most [`StencilDofs::MAX`]).
    #[inline]
    pub fn new(dofs: &[usize]) -> Self {
        let mut s = Self { dofs: [0; Self::MAX], len: dofs.len() };
        s.dofs[..dofs.len()].copy_from_slice(dofs);
        s
    }

    /// The coordinates of `nodes`: `3 nodes[a] + c` at local DOF `3a + c`.
    #[inline]
    pub fn of_nodes(nodes: &[usize]) -> Self {
        let mut s = Self { dofs: [0; Self::MAX], len: 3 * nodes.len() };
        for (a, &n) in nodes.iter().enumerate() {
            for c in 0..3 {
                s.dofs[3 * a + c] = 3 * n + c;
            }
        }
        s
    }

    /// The DOFs as a slice.
    #[inline]
    pub fn as_slice(&self) -> &[usize] {
        &self.dofs[..self.len]
    }
}

impl std::ops::Deref for StencilDofs {
    type Target = [usize];
    #[inline]
    fn deref(&self) -> &[usize] {
        self.as_slice()
    }
}

impl std::ops::Deref for StencilNodes {
    type Target = [usize];
    #[inline]
    fn deref(&self) -> &[usize] {
        self.as_slice()
    }
}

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
    /// The node indices (0-based) of stencil `k` (for a stencil that gathers DOFs other than
    /// node coordinates, the nodes it involves: used for messages and output shares).
    fn stencil_nodes(&self, k: usize) -> StencilNodes;
    /// Local DOFs per stencil (the length of the local gradient): `3 x nodes_per_stencil` by
    /// default.
    fn dofs_per_stencil(&self) -> usize {
        3 * self.nodes_per_stencil()
    }
    /// The global DOF of each local DOF of stencil `k` (where the assembler scatters its
    /// gradient and Hessian): by default the coordinates of [`ElasticTerm::stencil_nodes`].
    fn stencil_dofs(&self, k: usize) -> StencilDofs {
        StencilDofs::of_nodes(&self.stencil_nodes(k))
    }
    /// A counter that changes whenever the term's stencil list changes (a term whose
    /// stencils depend on the state, e.g. contact pairs, [`ElasticTerm::prepare`]); the
    /// assembler rebuilds its scatter maps, and the sparsity pattern if it must, when it
    /// changes. Default 0 (a fixed list).
    fn pattern_version(&self) -> u64 {
        0
    }
    /// Bring the stencil list up to date for an evaluation at `q` (interior mutability:
    /// solvers hold the model by shared reference). The assembler calls it before it
    /// assembles at `q`; a term's own `energy` and `add_gradient` call it too. Default: nothing
    /// (a fixed list).
    fn prepare(&self, _q: &[f64]) {}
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
    /// term's backend and Hessian mode (made positive semi-definite if `projection` is
    /// [`Projection::Forced`]), and hand each to `visit(k, energy, grad, hess)`: `energy` in J, `grad` (N, length `n = 3 x
    /// nodes_per_stencil`) and `hess` (N/m, `n x n` column-major, the layout the
    /// [`crate::assembly::ScatterMap`] local indices refer to) in local DOF order. Stops at the first stencil
    /// whose energy or derivatives are not finite, without visiting it, and returns its index.
    /// `stencils` must lie within `0..len()`.
    ///
    /// This is what the assembly calls: once over all stencils serially, one contiguous range
    /// per thread in parallel ([`crate::assembly::Assembler::set_parallel`]); the caller does
    /// the scattering.
    fn visit_derivatives(
        &self,
        q: &[f64],
        stencils: Range<usize>,
        projection: Projection,
        visit: &mut StencilVisitor<'_>,
    ) -> Result<(), usize>;
    /// True if the term's energy is a dissipation potential of the step, not a stored
    /// energy ([`Stencil::DISSIPATIVE`]): left out of the model's elastic energy.
    fn is_dissipative(&self) -> bool {
        false
    }
    /// The stored (elastic) part of [`ElasticTerm::energy`] (J) at `q`: all of it, or 0 for
    /// a dissipative term. A term that mixes stored and dissipative stencils (an obstacle
    /// with friction) reports its stored part here; [`crate::model::Model::elastic_energy`]
    /// sums these.
    fn stored_energy(&self, q: &[f64]) -> f64 {
        if self.is_dissipative() { 0.0 } else { self.energy(q) }
    }
    /// True if the term reads the solve's [`StepData`] ([`Stencil::STEP_DEPENDENT`]).
    fn depends_on_step(&self) -> bool {
        false
    }
    /// True if the term limits Newton's updates ([`ElasticTerm::step_limit`]).
    fn limits_steps(&self) -> bool {
        false
    }
    /// The largest fraction `s` in (0, 1] of the update `dq` (m, full DOF vector) from `q`
    /// that the term admits, e.g. the fraction of the time of first contact that keeps a
    /// barrier's arguments positive; Newton shortens its update to `s dq` before the line
    /// search. Default 1 (no limit); only called if [`ElasticTerm::limits_steps`].
    fn step_limit(&self, _q: &[f64], _dq: &[f64]) -> f64 {
        1.0
    }
    /// True if the term has parts that move with time on their own (a moving obstacle):
    /// the stepper then checks each step's jump from the start state with
    /// [`ElasticTerm::path_limit`]. Default false.
    fn moves_in_time(&self) -> bool {
        false
    }
    /// [`ElasticTerm::step_limit`] of the update `dq` from `q` while the term's own moving
    /// parts go from where they are at time `t_from` (s) to where they are at `t_to` (s)
    /// (the relative motion over a step's jump to Newton's first iterate). Default: the
    /// term does not move, [`ElasticTerm::step_limit`].
    fn path_limit(&self, q: &[f64], dq: &[f64], _t_from: f64, _t_to: f64) -> f64 {
        self.step_limit(q, dq)
    }
    /// A start guess for a step whose moving parts go from their place at `t_from` (s) to
    /// their place at `t_to` (s): adds to `dq` (m, full DOF vector, zero on entry where no
    /// other term pushed) the displacement that carries the sheet's nodes in front of the
    /// moving part along with it (its normal motion), so that the jump to Newton's first
    /// iterate keeps contact admissible (checked by [`ElasticTerm::path_limit`]). Default:
    /// nothing.
    fn push_guess(&self, _q: &[f64], _t_from: f64, _t_to: f64, _dq: &mut [f64]) {}
    /// Called by the solvers once before each Newton solve (every (sub-)step of the
    /// stepper, every load step of a static solve) with the solve's start positions `q`
    /// (m, 3 per node), after the solve's [`StepData`] is written: the one point where a
    /// term may change its objective (e.g. the adaptive barrier stiffness of the contact
    /// kinds, [`crate::contact::adaptive`]). Returns true if it did, so that nothing of
    /// the last solve (a Hessian, a factorization) is reused. Default: nothing, false.
    fn begin_solve(&self, _q: &[f64]) -> bool {
        false
    }
    /// Re-lag the term's lagged quantities (friction's normal forces, normals and contact
    /// points) from [`StepData::lagged`], which the stepper has just set to a converged
    /// solve's state ([`crate::time::StepSettings::friction_updates`]); `previous` (m, full
    /// DOF vector) is the state they were lagged at before. Returns the change of the
    /// lagged normal forces, `max |mu lambda_new - mu lambda_old|` over the term's contacts
    /// relative to the largest of them ([`crate::contact::friction::lag_change`]; 0 if all
    /// vanish), or `None` if the term lags nothing. Default: `None`.
    fn update_lag(&self, _previous: &[f64]) -> Option<f64> {
        None
    }
    /// IPC's gradient balance of the barrier stiffness ([`crate::contact::adaptive`]): if
    /// the term's stiffness is still to be balanced and it has pairs within `d_hat` at the
    /// solve's start `q` (m), add its barrier's gradient there (N, the barrier alone: no
    /// friction) into `grad` (zero on entry) and return true; the solver then balances it
    /// against the rest of the incremental potential with the term's
    /// [`ElasticTerm::adaptive_stiffness`]. Default: false.
    fn balance_gradient(&self, _q: &[f64], _grad: &mut [f64]) -> bool {
        false
    }
    /// Check that the term admits a run starting at `q` (m, the full DOF vector) at time
    /// `t` (s): the start state of every run (the rest mesh, `initial.vtu`, `initial.state`)
    /// passes through it once before the first step or load step
    /// ([`crate::model::Model::check_start`]). A contact term refuses a start its barrier
    /// cannot hold: two of the sheet's triangles intersecting, a gap at or below 0 (a node
    /// inside an obstacle at its position at `t`, sheets closer than their offset), with
    /// [`EnergyError::Inadmissible`] naming the primitives. Default: every start admitted.
    fn check_start(&self, _q: &[f64], _t: f64) -> Result<(), EnergyError> {
        Ok(())
    }
    /// The term's adaptive barrier stiffness ([`crate::contact::adaptive`]), the state it
    /// carries between solves, if it has one: saved in `state.json` and restored by
    /// `initial.state`, so that a continued run is the uninterrupted one. Default: none.
    fn adaptive_stiffness(&self) -> Option<&crate::contact::adaptive::AdaptiveStiffness> {
        None
    }
    /// Named arrays on the nodes or triangles that show the term's state at `q` (m), added
    /// to every output frame ([`crate::energy::field`]; `triangles` the mesh's, for cell
    /// fields). Default: none.
    fn output_fields(&self, _q: &[f64], _triangles: &[[usize; 3]]) -> Vec<Field> {
        Vec::new()
    }
    /// If the term is a rigid obstacle: its shape, motion and contact settings, from which
    /// the outputs draw and write its surface ([`crate::contact::surface`]: a PVD series per
    /// obstacle, `final.png`) and `lamina check` lists it. Default: none.
    fn obstacle(&self) -> Option<crate::contact::surface::ObstacleView<'_>> {
        None
    }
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
    /// The solve's data, read by step-dependent stencils ([`Stencil::STEP_DEPENDENT`]).
    step: StepHandle,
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
        Ok(Self {
            stencil,
            nodes,
            rest,
            backend: Backend::Ad,
            hessian_mode: HessianMode::Exact,
            name,
            step: StepHandle::default(),
        })
    }

    /// Read the solve's data from `step` (a model's [`crate::energy::TermContext::step`]);
    /// needed by step-dependent stencils, ignored by the others. Without it a step-dependent
    /// stencil sees [`StepData::default`] (time 0, no velocity).
    pub fn with_step(mut self, step: &StepHandle) -> Self {
        self.step = step.clone();
        self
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

    /// Rest data of every stencil (as stored; see [`StencilTerm::rest_at`]).
    pub fn rest(&self) -> &[S::Rest] {
        &self.rest
    }

    /// The rest data stencil `k` is evaluated with in the solve `step` (`None`: the stored
    /// ones; only step-dependent stencils differ).
    #[inline(always)]
    pub fn rest_at(&self, k: usize, step: Option<&StepData>) -> S::Rest {
        match step {
            Some(d) if S::STEP_DEPENDENT => {
                self.stencil.rest_in_step(&self.rest[k], &self.nodes[k * (N / 3)..(k + 1) * (N / 3)], d)
            }
            _ => self.rest[k],
        }
    }

    /// The solve's data, held for one evaluation, if the stencil reads it.
    #[inline(always)]
    fn step_guard(&self) -> Option<std::sync::RwLockReadGuard<'_, StepData>> {
        S::STEP_DEPENDENT.then(|| self.step.read())
    }

    /// Local coordinates of stencil `k`.
    #[inline(always)]
    pub fn gather(&self, q: &[f64], k: usize) -> SVector<f64, N> {
        let nodes = &self.nodes[k * (N / 3)..(k + 1) * (N / 3)];
        SVector::from_fn(|i, _| q[3 * nodes[i / 3] + i % 3])
    }

    /// Derivatives of stencil `k` at `q` with the term's backend and Hessian mode.
    #[inline(always)]
    pub fn local(&self, q: &[f64], k: usize) -> Derivs<N> {
        self.local_in(q, k, self.hessian_mode)
    }

    /// Derivatives of stencil `k` at `q` with the term's backend in Hessian mode `mode`.
    #[inline(always)]
    pub fn local_in(&self, q: &[f64], k: usize, mode: HessianMode) -> Derivs<N> {
        let guard = self.step_guard();
        self.local_with(q, k, mode, guard.as_deref())
    }

    #[inline(always)]
    fn local_with(&self, q: &[f64], k: usize, mode: HessianMode, step: Option<&StepData>) -> Derivs<N> {
        let x = self.gather(q, k);
        diff::evaluate(&self.stencil, &x, &self.rest_at(k, step), self.backend, mode)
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
    super::term_settings!(stencil);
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
    fn stencil_nodes(&self, k: usize) -> StencilNodes {
        StencilNodes::new(&self.nodes[k * (N / 3)..(k + 1) * (N / 3)])
    }
    fn stencil_energy(&self, q: &[f64], k: usize) -> f64 {
        let guard = self.step_guard();
        self.stencil.energy(&self.gather(q, k), &self.rest_at(k, guard.as_deref()))
    }
    fn energy(&self, q: &[f64]) -> f64 {
        let guard = self.step_guard();
        (0..self.len()).map(|k| self.stencil.energy(&self.gather(q, k), &self.rest_at(k, guard.as_deref()))).sum()
    }
    fn add_gradient(&self, q: &[f64], grad: &mut [f64]) -> Result<f64, usize> {
        let guard = self.step_guard();
        let mut total = 0.0;
        for k in 0..self.len() {
            let x = self.gather(q, k);
            let (e, g) = diff::gradient(&self.stencil, &x, &self.rest_at(k, guard.as_deref()), self.backend);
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
        projection: Projection,
        visit: &mut StencilVisitor<'_>,
    ) -> Result<(), usize> {
        let mode = projection.mode_for(self.hessian_mode);
        let guard = self.step_guard();
        for k in stencils {
            let d = self.local_with(q, k, mode, guard.as_deref());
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
    fn depends_on_step(&self) -> bool {
        S::STEP_DEPENDENT
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::Material;
    use crate::energy::hinge::{Hinge, HingeRest, dihedral_angle};
    use crate::energy::stretch::{Stretch, StretchRest};
    use nalgebra::SMatrix;

    const MAT: Material = Material::new(1e7, 1e-3);

    fn min_eig<const N: usize>(h: &SMatrix<f64, N, N>) -> f64 {
        // Smallest eigenvalue by the Rayleigh quotient over a Jacobi-free route: nalgebra's
        // dynamic eigen solver (test only).
        let d = nalgebra::DMatrix::from_fn(N, N, |i, j| h[(i, j)]);
        d.symmetric_eigen().eigenvalues.min()
    }

    fn rand(s: &mut u64) -> f64 {
        *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// Hinges folded far from their rest angle (theta - theta_bar up to ~2.5 rad) and edges
    /// compressed to 40-90 % of their rest length have indefinite exact Hessians; in mode
    /// `projected` (every backend) the Hessian is PSD (min eigenvalue >= -1e-12 |H|), the
    /// energy and gradient are the exact ones (bit for bit), and where the exact Hessian is
    /// PSD (an edge in tension) it is returned unchanged.
    #[test]
    fn projected_hessians_are_psd_with_energy_and_gradient_unchanged() {
        let mut s = 5;
        let (mut hinges_indefinite, mut edges_indefinite) = (0, 0);
        for _ in 0..40 {
            let base = [0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.005, 0.01, 0.0, 0.005, -0.01, 0.0];
            let mut x = SVector::<f64, 12>::from_fn(|i, _| base[i] + 2e-3 * rand(&mut s));
            x[11] += 0.012 * rand(&mut s).abs(); // fold the second wing up
            let rest = HingeRest::for_material(dihedral_angle(&x) - 1.5 - rand(&mut s), &MAT);
            for backend in [Backend::Ad, Backend::Analytic] {
                let exact = diff::evaluate(&Hinge, &x, &rest, backend, HessianMode::Exact);
                let proj = diff::evaluate(&Hinge, &x, &rest, backend, HessianMode::Projected);
                assert_eq!((exact.value, exact.grad), (proj.value, proj.grad));
                let norm = exact.hess.norm();
                hinges_indefinite += usize::from(min_eig(&exact.hess) < -1e-6 * norm);
                assert!(min_eig(&proj.hess) >= -1e-12 * norm, "hinge: {} (|H| {norm:e})", min_eig(&proj.hess));
                assert!((proj.hess - proj.hess.transpose()).amax() <= 1e-15 * norm);
            }
            let xe = SVector::<f64, 6>::from_fn(|i, _| [0.0, 0.0, 0.0, 0.01, 0.0, 0.0][i] + 1e-3 * rand(&mut s));
            let len = (xe.fixed_rows::<3>(3) - xe.fixed_rows::<3>(0)).norm();
            for (factor, compressed) in [(1.0 / (0.4 + 0.5 * rand(&mut s).abs()), true), (0.8, false)] {
                let rest = StretchRest::for_material(len * factor, &MAT);
                let exact = diff::evaluate(&Stretch, &xe, &rest, Backend::Ad, HessianMode::Exact);
                let proj = diff::evaluate(&Stretch, &xe, &rest, Backend::Ad, HessianMode::Projected);
                assert_eq!((exact.value, exact.grad), (proj.value, proj.grad));
                let norm = exact.hess.norm();
                assert!(min_eig(&proj.hess) >= -1e-12 * norm, "edge: {}", min_eig(&proj.hess));
                if compressed {
                    edges_indefinite += usize::from(min_eig(&exact.hess) < -1e-6 * norm);
                    // Compressed edge: H = k/l0^2 [(1 - l0/l)(I - nn^T) + nn^T] (x) [[1,-1],[-1,1]]
                    // has the transverse eigenvalues clamped; the axial one 2 k / l0^2 stays.
                    let axial = 2.0 * rest.stiffness / (rest.length * rest.length);
                    let max = diff::psd::clamp(&mut proj.hess.clone_owned());
                    assert!(!max, "already PSD");
                    let top = nalgebra::DMatrix::from_fn(6, 6, |i, j| proj.hess[(i, j)]).symmetric_eigen();
                    assert!(
                        (top.eigenvalues.max() / axial - 1.0).abs() < 1e-12,
                        "{} vs {axial}",
                        top.eigenvalues.max()
                    );
                } else {
                    assert_eq!(exact.hess, proj.hess, "a stretched edge's Hessian is PSD: unchanged");
                }
            }
        }
        assert_eq!((hinges_indefinite, edges_indefinite), (80, 40), "every test state is indefinite");
    }

    /// `Projection::Forced` projects a term in mode `exact` and leaves energy and gradient alone.
    #[test]
    fn forced_projection_in_visit_derivatives() {
        let x = [0.0, 0.0, 0.0, 0.006, 0.0, 0.0];
        let rest = vec![StretchRest::for_material(0.01, &MAT)];
        let term = EdgeTerm::new(Stretch, &[[0usize, 1]], rest, 2).unwrap();
        let mut seen = Vec::new();
        for p in [Projection::AsConfigured, Projection::Forced] {
            term.visit_derivatives(&x, 0..1, p, &mut |_, e, g, h| {
                seen.push((e, g.to_vec(), SMatrix::<f64, 6, 6>::from_column_slice(h)));
            })
            .unwrap();
        }
        assert_eq!((seen[0].0, &seen[0].1), (seen[1].0, &seen[1].1));
        assert!(min_eig(&seen[0].2) < 0.0 && min_eig(&seen[1].2) >= -1e-12 * seen[1].2.norm());
        assert_eq!(seen[1].2, term.local_in(&x, 0, HessianMode::Projected).hess);
    }
}
