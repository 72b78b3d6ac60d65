//! Global assembly: total energy, gradient (3N) and the sparse Hessian restricted to the free
//! DOFs, over a list of terms.
//!
//! The sparsity pattern (lower triangle, compressed sparse columns over the free DOFs) and
//! one scatter map per term are computed once in [`Assembler::new`]; [`Assembler::assemble`]
//! only zeroes and refills values, with no allocation.
//!
//! Terms whose stencil list changes with the state (contact pairs: [`ElasticTerm::prepare`],
//! [`ElasticTerm::pattern_version`]) are handled at the start of [`Assembler::assemble`]:
//! when a term's version changed, the scatter maps are rebuilt over a pattern that is the
//! union of the old one and the new stencils' entries, so the pattern (and the linear
//! solver's symbolic analysis, which is redone only when the pattern differs) changes only
//! when new DOF pairs couple; [`Assembler::pattern_updates`] counts both.
//!
//!
//! [`Assembler::set_parallel`] assembles on all cores with results bit-identical to the serial
//! assembly ([`parallel`] has the design and its proof). The serial assembly is its one-range
//! case: every entry of the single range is added in place ([`scatter::add_in_place`]).

mod parallel;
pub mod scatter;

pub use scatter::ScatterMap;

use crate::energy::{ElasticTerm, Projection};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use parallel::ParallelPlan;
use scatter::Pattern;

/// A stencil produced non-finite derivatives.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[error(
    "term '{term}', stencil {stencil} (nodes {nodes:?}): energy or derivatives are not finite (degenerate element: zero-length edge or collapsed triangle?)"
)]
pub struct NonFiniteError {
    /// The term's name.
    pub term: String,
    /// Stencil index.
    pub stencil: usize,
    /// Its nodes (0-based).
    pub nodes: Vec<usize>,
}

/// The most stencil ranges per term a parallel assembly uses ([`Assembler::set_ranges`]).
pub const MAX_THREADS: usize = 256;

/// Sentinel of [`Assembler::free_index`] for a fixed DOF.
pub const FIXED: usize = usize::MAX;

/// Sparsity pattern, scatter maps and the value storage of the free-DOF Hessian.
pub struct Assembler {
    n_dofs: usize,
    free_index: Vec<usize>,
    free_dofs: Vec<usize>,
    /// Per term: local Hessian entries to value slots.
    scatter: Vec<ScatterMap>,
    /// Per term: local DOFs to global DOFs.
    grad_scatter: Vec<ScatterMap>,
    diagonal: Vec<usize>,
    hessian: SparseColMat<usize, f64>,
    parallel: bool,
    threads: usize,
    plan: Option<ParallelPlan>,
    /// Parallel or serial, by measured time ([`crate::parallel::Adaptive`]).
    adaptive: crate::parallel::Adaptive,
    /// Each term's [`ElasticTerm::pattern_version`] the scatter maps were built for.
    versions: Vec<u64>,
    /// (scatter-map rebuilds, of which the pattern grew).
    updates: (usize, usize),
}

impl Assembler {
    /// Build the pattern for `terms` over `n_dofs` DOFs of which `free[i]` says which are free.
    pub fn new(terms: &[Box<dyn ElasticTerm>], n_dofs: usize, free: &[bool]) -> Self {
        assert_eq!(free.len(), n_dofs, "free mask length");
        let mut free_index = vec![FIXED; n_dofs];
        let mut free_dofs = Vec::new();
        for (d, &f) in free.iter().enumerate() {
            if f {
                free_index[d] = free_dofs.len();
                free_dofs.push(d);
            }
        }
        let nf = free_dofs.len();
        let Pattern { col_ptr, row_idx, diagonal, hessian: scatter, gradient: grad_scatter } =
            Pattern::new(terms, &free_index, nf);
        let nnz = row_idx.len();
        let symbolic = SymbolicSparseColMat::new_checked(nf, nf, col_ptr, None, row_idx);
        let hessian = SparseColMat::new(symbolic, vec![0.0; nnz]);
        let versions = terms.iter().map(|t| t.pattern_version()).collect();
        Self {
            versions,
            updates: (0, 0),
            n_dofs,
            free_index,
            free_dofs,
            scatter,
            grad_scatter,
            diagonal,
            hessian,
            parallel: false,
            threads: 0,
            plan: None,
            adaptive: crate::parallel::Adaptive::default(),
        }
    }

    /// Assemble on several threads (the calling thread and the helper threads), with results
    /// bit-identical to the serial assembly (see the module docs). Off by default. The split
    /// is precomputed at the first parallel [`Assembler::assemble`]. Each assembly then takes
    /// the parallel or the serial path, whichever is measured faster on the machine at the
    /// time ([`crate::parallel::Adaptive`]; a machine busy with other work gets the serial
    /// one).
    pub fn set_parallel(&mut self, parallel: bool) {
        self.parallel = parallel;
    }
    /// Whether assembly runs in parallel.
    pub fn parallel(&self) -> bool {
        self.parallel
    }
    /// Number of stencil ranges per term of the parallel assembly, each run by one thread: the
    /// calling thread and the helper threads (one fewer than the machine's cores, shared by all
    /// assemblers). 0 (the default) means one per core; 1 is the serial path; at most
    /// [`MAX_THREADS`] are used. More ranges than threads is allowed (some thread then runs
    /// several; the result is the same). An explicit count (not 0) keeps the adaptive choice
    /// but not the contention check ([`crate::parallel::contended`]): tests and experiments
    /// get the parallel path whatever else runs on the machine.
    pub fn set_ranges(&mut self, threads: usize) {
        self.threads = threads;
    }
    /// The number of ranges per term the parallel assembly uses ([`Assembler::set_ranges`]).
    pub fn threads(&self) -> usize {
        if self.threads == 0 { crate::parallel::cores().min(MAX_THREADS) } else { self.threads.min(MAX_THREADS) }
    }

    /// The share of scatter entries (Hessian and gradient) that the parallel plan defers to
    /// its second stage (module docs of `parallel`), `None` before the first parallel assembly.
    pub fn deferred_fraction(&self) -> Option<f64> {
        self.plan.as_ref().map(ParallelPlan::deferred_fraction)
    }

    /// Number of DOFs (3 per node).
    pub fn n_dofs(&self) -> usize {
        self.n_dofs
    }
    /// Number of free DOFs (the size of the linear system).
    pub fn n_free(&self) -> usize {
        self.free_dofs.len()
    }
    /// Global DOF of each free DOF, ascending.
    pub fn free_dofs(&self) -> &[usize] {
        &self.free_dofs
    }
    /// For each global DOF, its free index, or [`FIXED`].
    pub fn free_index(&self) -> &[usize] {
        &self.free_index
    }
    /// Stored non-zeros of the lower-triangular free Hessian.
    pub fn nnz(&self) -> usize {
        self.hessian.val().len()
    }
    /// Value-array positions of the diagonal entries, by free index.
    pub fn diagonal_slots(&self) -> &[usize] {
        &self.diagonal
    }
    /// The free-DOF Hessian (lower triangle) as last assembled.
    pub fn hessian(&self) -> &SparseColMat<usize, f64> {
        &self.hessian
    }
    /// Mutable access to the Hessian values (e.g. to add the inertia diagonal).
    pub fn hessian_mut(&mut self) -> &mut SparseColMat<usize, f64> {
        &mut self.hessian
    }

    /// How often the stencil lists changed since [`Assembler::new`] (scatter maps rebuilt),
    /// and how often of those the sparsity pattern grew (the linear solver then redoes its
    /// symbolic analysis).
    pub fn pattern_updates(&self) -> (usize, usize) {
        self.updates
    }

    /// Bring every term's stencil list up to date at `q` ([`ElasticTerm::prepare`]) and the
    /// scatter maps and pattern with them: the union of the current pattern and the terms'
    /// stencils (a pattern only grows). No work if no term's version changed.
    pub fn update_pattern(&mut self, terms: &[Box<dyn ElasticTerm>], q: &[f64]) {
        for t in terms {
            t.prepare(q);
        }
        self.sync_pattern(terms);
    }

    /// The scatter maps and pattern brought up to date with every term's stencil list as it
    /// is (after the terms' [`ElasticTerm::prepare`]).
    fn sync_pattern(&mut self, terms: &[Box<dyn ElasticTerm>]) {
        if terms.iter().zip(&self.versions).all(|(t, &v)| t.pattern_version() == v) {
            return;
        }
        // Usually the changed lists' entries are all in the pattern already: only their own
        // scatter maps are rebuilt, the other terms' maps and the pattern stay.
        let sym = self.hessian.symbolic();
        let mut rebuilt = Vec::new();
        for (i, t) in terms.iter().enumerate() {
            if t.pattern_version() != self.versions[i] {
                match scatter::term_maps(t.as_ref(), &self.free_index, sym.col_ptr(), sym.row_idx()) {
                    Some(maps) => rebuilt.push((i, maps)),
                    None => {
                        rebuilt.clear();
                        break;
                    }
                }
            }
        }
        if !rebuilt.is_empty() {
            for (i, (h, g)) in rebuilt {
                self.scatter[i] = h;
                self.grad_scatter[i] = g;
                self.versions[i] = terms[i].pattern_version();
            }
            self.updates.0 += 1;
            self.plan = None;
            return;
        }
        let nf = self.free_dofs.len();
        let Pattern { col_ptr, row_idx, diagonal, hessian: scatter, gradient: grad_scatter } =
            Pattern::with_seed(terms, &self.free_index, nf, Some((sym.col_ptr(), sym.row_idx())));
        self.updates.0 += 1;
        if row_idx.len() != sym.row_idx().len() {
            // The union only grows: same length, same pattern.
            let nnz = row_idx.len();
            let symbolic = SymbolicSparseColMat::new_checked(nf, nf, col_ptr, None, row_idx);
            self.hessian = SparseColMat::new(symbolic, vec![0.0; nnz]);
            self.diagonal = diagonal;
            self.updates.1 += 1;
        }
        self.scatter = scatter;
        self.grad_scatter = grad_scatter;
        self.versions = terms.iter().map(|t| t.pattern_version()).collect();
        self.plan = None;
    }

    /// Total energy (J) of `terms` at `q`.
    pub fn energy(terms: &[Box<dyn ElasticTerm>], q: &[f64]) -> f64 {
        terms.iter().map(|t| t.energy(q)).sum()
    }

    /// Energy (J) and gradient (N, all `3N` DOFs, written into `grad`) without the Hessian.
    pub fn gradient(terms: &[Box<dyn ElasticTerm>], q: &[f64], grad: &mut [f64]) -> Result<f64, NonFiniteError> {
        grad.fill(0.0);
        let mut e = 0.0;
        for term in terms {
            term.prepare(q);
            e += term.add_gradient(q, grad).map_err(|k| non_finite(term.as_ref(), k))?;
        }
        Ok(e)
    }

    /// Energy (J), gradient (N, written into `grad`, all DOFs) and the free-DOF Hessian
    /// (N/m, lower triangle, in [`Assembler::hessian`]) of `terms` at `q`. `terms` must be
    /// the list the assembler was built for.
    pub fn assemble(
        &mut self,
        terms: &[Box<dyn ElasticTerm>],
        q: &[f64],
        grad: &mut [f64],
    ) -> Result<f64, NonFiniteError> {
        self.assemble_with(terms, q, grad, Projection::AsConfigured)
    }

    /// As [`Assembler::assemble`], with every stencil Hessian made positive semi-definite if
    /// `projection` is [`Projection::Forced`] (energy and gradient are the same).
    pub fn assemble_with(
        &mut self,
        terms: &[Box<dyn ElasticTerm>],
        q: &[f64],
        grad: &mut [f64],
        projection: Projection,
    ) -> Result<f64, NonFiniteError> {
        assert_eq!(terms.len(), self.scatter.len(), "assembler built for another term list");
        self.update_pattern(terms, q);
        grad.fill(0.0);
        self.hessian.val_mut().fill(0.0);
        if self.parallel && self.threads() > 1 {
            // Both paths give the same bits; take the one that is faster on this machine now
            // (serial, untimed, while another process waits for a core).
            let contended = self.threads == 0 && crate::parallel::contended();
            let parallel = !contended && self.adaptive.parallel_next();
            let start = std::time::Instant::now();
            let r = if parallel {
                self.assemble_parallel(terms, q, grad, projection, None)
            } else {
                self.assemble_serial(terms, q, grad, projection)
            };
            // A projected assembly costs several times an ordinary one: it would skew the
            // timing of the path it took.
            if projection == Projection::AsConfigured && !contended {
                self.adaptive.record(parallel, start.elapsed());
            }
            r
        } else {
            self.assemble_serial(terms, q, grad, projection)
        }
    }

    /// The energy (J), gradient (N, added into `grad`, all DOFs) and free-DOF Hessian (N/m,
    /// added into [`Assembler::hessian`]) of the terms `select`ed (by index in `terms`, the
    /// list the assembler was built for) at `q`; `clear`: zero `grad` and the Hessian first.
    /// With it a solver evaluates parts of the term list at different positions into one
    /// system (implicit midpoint's contact terms at the step's end state,
    /// [`crate::time::scheme`]). Only the selected terms are prepared at `q`. With
    /// [`Assembler::set_parallel`] on several threads unless the machine is contended
    /// (bit-identical to the serial subset; untimed, as the parallel-or-serial measurement is
    /// of whole assemblies).
    #[allow(clippy::too_many_arguments)]
    pub fn assemble_subset(
        &mut self,
        terms: &[Box<dyn ElasticTerm>],
        select: &[bool],
        q: &[f64],
        grad: &mut [f64],
        projection: Projection,
        clear: bool,
    ) -> Result<f64, NonFiniteError> {
        assert_eq!(terms.len(), self.scatter.len(), "assembler built for another term list");
        assert_eq!(terms.len(), select.len(), "one selection flag per term");
        for (t, _) in terms.iter().zip(select).filter(|(_, s)| **s) {
            t.prepare(q);
        }
        self.sync_pattern(terms);
        if clear {
            grad.fill(0.0);
            self.hessian.val_mut().fill(0.0);
        }
        if self.parallel && self.threads() > 1 {
            let contended = self.threads == 0 && crate::parallel::contended();
            if !contended && self.adaptive.parallel_next() {
                return self.assemble_parallel(terms, q, grad, projection, Some(select));
            }
        }
        self.assemble_subset_serial(terms, select, q, grad, projection)
    }

    /// [`Assembler::assemble_subset`] on the calling thread, after the pattern update and
    /// the clearing.
    fn assemble_subset_serial(
        &mut self,
        terms: &[Box<dyn ElasticTerm>],
        select: &[bool],
        q: &[f64],
        grad: &mut [f64],
        projection: Projection,
    ) -> Result<f64, NonFiniteError> {
        self.assemble_serial_where(terms, q, grad, projection, |i| select[i])
    }

    /// Energy (J) of the terms `select`ed (by index) at `q`.
    pub fn energy_subset(terms: &[Box<dyn ElasticTerm>], select: &[bool], q: &[f64]) -> f64 {
        terms.iter().zip(select).filter(|(_, s)| **s).map(|(t, _)| t.energy(q)).sum()
    }

    /// Energy (J) of the terms `select`ed (by index) at `q`, their gradient (N) added into
    /// `grad` (not zeroed first).
    pub fn gradient_subset(
        terms: &[Box<dyn ElasticTerm>],
        select: &[bool],
        q: &[f64],
        grad: &mut [f64],
    ) -> Result<f64, NonFiniteError> {
        let mut e = 0.0;
        for (term, _) in terms.iter().zip(select).filter(|(_, s)| **s) {
            term.prepare(q);
            e += term.add_gradient(q, grad).map_err(|k| non_finite(term.as_ref(), k))?;
        }
        Ok(e)
    }

    /// [`Assembler::assemble`] on the calling thread; the Hessian values and `grad` are
    /// already zeroed.
    fn assemble_serial(
        &mut self,
        terms: &[Box<dyn ElasticTerm>],
        q: &[f64],
        grad: &mut [f64],
        projection: Projection,
    ) -> Result<f64, NonFiniteError> {
        self.assemble_serial_where(terms, q, grad, projection, |_| true)
    }

    /// The serial assembly of the terms `keep` accepts (by index), every entry in place.
    fn assemble_serial_where(
        &mut self,
        terms: &[Box<dyn ElasticTerm>],
        q: &[f64],
        grad: &mut [f64],
        projection: Projection,
        keep: impl Fn(usize) -> bool,
    ) -> Result<f64, NonFiniteError> {
        let values = self.hessian.val_mut();
        let mut e = 0.0;
        for (i, ((term, hess_map), grad_map)) in terms.iter().zip(&self.scatter).zip(&self.grad_scatter).enumerate() {
            if !keep(i) {
                continue;
            }
            // One range over all stencils, every entry in place.
            let mut total = 0.0;
            term.visit_derivatives(q, 0..term.len(), projection, &mut |k, energy, g, h| {
                total += energy;
                scatter::add_in_place(grad_map, k, g, grad);
                scatter::add_in_place(hess_map, k, h, values);
            })
            .map_err(|k| non_finite(term.as_ref(), k))?;
            e += total;
        }
        Ok(e)
    }
}

fn non_finite(term: &dyn ElasticTerm, k: usize) -> NonFiniteError {
    NonFiniteError { term: term.name().to_string(), stencil: k, nodes: term.stencil_nodes(k).to_vec() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::{Backend, EdgeTerm, Material, hinge, stretch};
    use crate::mesh::TriMesh;
    use crate::mesh::generate::{Diagonal, rectangle};

    /// A plate with its nodes in their generated (row by row) order, or with shuffled node
    /// labels, as in meshes from some meshers: then the (node-sorted) edges and hinges are
    /// not ordered in space, every contiguous range of them is spread over the whole plate,
    /// and the ranges share most Hessian slots and gradient DOFs.
    fn plate(shuffled: bool) -> TriMesh {
        let mut mesh = rectangle(30, 25, 0.3, 0.25, Diagonal::UnionJack).unwrap();
        if shuffled {
            let n = mesh.n_nodes();
            let mut label: Vec<usize> = (0..n).collect();
            let mut seed = 7u64;
            for i in (1..n).rev() {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                label.swap(i, (seed >> 33) as usize % (i + 1));
            }
            let mut positions = mesh.positions.clone();
            for (old, &new) in label.iter().enumerate() {
                positions[new] = mesh.positions[old];
            }
            let triangles = mesh.triangles.iter().map(|t| t.map(|v| label[v])).collect();
            mesh = TriMesh::new(positions, triangles).unwrap();
        }
        mesh
    }

    /// Out-of-plane perturbed positions, so that every hinge is bent.
    fn perturbed(mesh: &TriMesh) -> Vec<f64> {
        let mut q = mesh.dofs();
        for (i, v) in q.iter_mut().enumerate() {
            *v += 1e-3 * ((i as f64) * 0.7).sin();
        }
        q
    }

    /// Stretch then bend, both with `backend`.
    fn terms(mesh: &TriMesh, backend: Backend) -> Vec<Box<dyn ElasticTerm>> {
        let topo = crate::mesh::Topology::new(mesh).unwrap();
        let mut s = stretch::term(mesh, &topo, &Material::new(1e6, 1e-3)).unwrap();
        let mut b = hinge::term(mesh, &topo, &Material::new(1e6, 1e-3)).unwrap();
        s.set_backend(backend).unwrap();
        b.set_backend(backend).unwrap();
        vec![Box::new(s), Box::new(b)]
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn deferred_fraction(asm: &Assembler) -> f64 {
        asm.deferred_fraction().unwrap()
    }

    /// Subsets assembled in two passes (the second onto the first, as implicit midpoint's
    /// contact terms and the others are) give the parallel assembly's bits on every thread
    /// count, and the two passes sum to the whole assembly's energy and gradient.
    #[test]
    fn parallel_subset_assembly_is_bit_identical_to_serial() {
        for shuffled in [false, true] {
            let mesh = plate(shuffled);
            let q = perturbed(&mesh);
            let q2: Vec<f64> = q.iter().map(|x| 1.01 * x).collect();
            let free: Vec<bool> = (0..mesh.n_dofs()).map(|d| d >= 6).collect();
            let terms = terms(&mesh, Backend::Analytic);
            let (first, second) = ([false, true], [true, false]);
            let two_passes = |asm: &mut Assembler, g: &mut Vec<f64>| {
                let a = asm.assemble_subset(&terms, &first, &q2, g, Projection::AsConfigured, true).unwrap();
                let b = asm.assemble_subset(&terms, &second, &q, g, Projection::AsConfigured, false).unwrap();
                (a, b, asm.hessian().val().to_vec())
            };
            let mut serial = Assembler::new(&terms, mesh.n_dofs(), &free);
            let mut g1 = vec![0.0; q.len()];
            let (a1, b1, h1) = two_passes(&mut serial, &mut g1);
            for threads in [2, 3, 7] {
                let mut parallel = Assembler::new(&terms, mesh.n_dofs(), &free);
                parallel.set_parallel(true);
                parallel.set_ranges(threads);
                for _ in 0..2 {
                    let mut g2 = vec![f64::NAN; q.len()];
                    let (a2, b2, h2) = two_passes(&mut parallel, &mut g2);
                    let what = format!("{threads} threads, shuffled {shuffled}");
                    assert_eq!((a1.to_bits(), b1.to_bits()), (a2.to_bits(), b2.to_bits()), "{what}: energies");
                    assert_eq!(bits(&g1), bits(&g2), "{what}: gradient");
                    assert_eq!(bits(&h1), bits(&h2), "{what}: Hessian");
                }
            }
            // At one position the passes make up the whole assembly (to round-off: the sums'
            // order differs).
            let mut whole = Assembler::new(&terms, mesh.n_dofs(), &free);
            let mut g = vec![0.0; q.len()];
            let e = whole.assemble(&terms, &q, &mut g).unwrap();
            let mut parts = Assembler::new(&terms, mesh.n_dofs(), &free);
            let mut gp = vec![0.0; q.len()];
            let ep = parts.assemble_subset(&terms, &first, &q, &mut gp, Projection::AsConfigured, true).unwrap()
                + parts.assemble_subset(&terms, &second, &q, &mut gp, Projection::AsConfigured, false).unwrap();
            assert!((e - ep).abs() <= 1e-14 * e.abs(), "{e} vs {ep}");
            let scale = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(g.iter().zip(&gp).all(|(a, b)| (a - b).abs() <= 1e-12 * scale));
        }
    }

    /// Parallel assembly must equal the serial one to the last bit (energy, gradient and
    /// Hessian), for every backend, every thread count (more ranges than rayon threads too),
    /// on a plate whose ranges share few slots and on one whose ranges share most of them,
    /// repeatedly (buffers reused).
    #[test]
    fn parallel_assembly_is_bit_identical_to_serial() {
        for shuffled in [false, true] {
            let mesh = plate(shuffled);
            let q = perturbed(&mesh);
            let free: Vec<bool> = (0..mesh.n_dofs()).map(|d| d >= 6).collect();
            for backend in [Backend::Ad, Backend::Analytic] {
                let terms = terms(&mesh, backend);
                let mut serial = Assembler::new(&terms, mesh.n_dofs(), &free);
                let mut g1 = vec![0.0; q.len()];
                let e1 = serial.assemble(&terms, &q, &mut g1).unwrap();
                let h1 = serial.hessian().val().to_vec();
                assert!(e1 > 0.0 && h1.iter().any(|v| *v != 0.0));
                for threads in [1, 2, 3, 4, 7] {
                    let mut parallel = Assembler::new(&terms, mesh.n_dofs(), &free);
                    parallel.set_parallel(true);
                    parallel.set_ranges(threads);
                    assert_eq!(parallel.threads(), threads);
                    for _ in 0..2 {
                        let mut g2 = vec![f64::NAN; q.len()];
                        let e2 = parallel.assemble(&terms, &q, &mut g2).unwrap();
                        let what = format!("{backend}, {threads} threads, shuffled {shuffled}");
                        assert_eq!(e1.to_bits(), e2.to_bits(), "{what}: energy");
                        assert_eq!(bits(&g1), bits(&g2), "{what}: gradient");
                        assert_eq!(bits(&h1), bits(parallel.hessian().val()), "{what}: Hessian");
                    }
                    if threads > 1 {
                        let f = deferred_fraction(&parallel);
                        assert!(if shuffled { f > 0.4 } else { f < 0.3 }, "{threads} threads: {f} deferred");
                    }
                }
            }
        }
    }

    /// A non-finite stencil gives the serial path's error (term and smallest stencil index)
    /// for every thread count, whichever range it falls in; the next assembly is again exact.
    #[test]
    fn parallel_assembly_reports_the_first_non_finite_stencil() {
        let mesh = plate(true);
        let q = perturbed(&mesh);
        let free = vec![true; mesh.n_dofs()];
        let topo = crate::mesh::Topology::new(&mesh).unwrap();
        let bend = hinge::term(&mesh, &topo, &Material::new(1e6, 1e-3)).unwrap();
        let n_edges = topo.edges.len();
        let last = topo.edges[n_edges - 1][0];
        let early = topo.edges[n_edges / 5][1];
        // A stretch term that avoids `last`, so that a NaN there fails only in the bending term.
        let edges: Vec<[usize; 2]> = topo.edges.iter().copied().filter(|e| !e.contains(&last)).collect();
        let rest = vec![stretch::StretchRest::for_material(0.01, &Material::new(1e6, 1e-3)); edges.len()];
        let s = EdgeTerm::new(stretch::Stretch, &edges, rest, mesh.n_nodes()).unwrap();
        let terms: Vec<Box<dyn ElasticTerm>> = vec![Box::new(s), Box::new(bend)];
        let mut serial = Assembler::new(&terms, mesh.n_dofs(), &free);
        let mut g = vec![0.0; q.len()];
        for nan_nodes in [vec![last], vec![early], vec![last, early]] {
            let mut bad = q.clone();
            for &n in &nan_nodes {
                bad[3 * n + 2] = f64::NAN;
            }
            let expected = serial.assemble(&terms, &bad, &mut g).unwrap_err();
            assert_eq!(expected.term, if nan_nodes == [last] { "bend" } else { "stretch" });
            for threads in [2, 3, 4, 7] {
                let mut parallel = Assembler::new(&terms, mesh.n_dofs(), &free);
                parallel.set_parallel(true);
                parallel.set_ranges(threads);
                assert_eq!(parallel.assemble(&terms, &bad, &mut g).unwrap_err(), expected, "{threads} threads");
                let e1 = serial.assemble(&terms, &q, &mut g).unwrap();
                let g1 = g.clone();
                let e2 = parallel.assemble(&terms, &q, &mut g).unwrap();
                assert_eq!((e1.to_bits(), bits(&g1)), (e2.to_bits(), bits(&g)));
                assert_eq!(bits(serial.hessian().val()), bits(parallel.hessian().val()));
            }
        }
    }

    /// A spring that panics at a chosen coordinate value (a bug in a user's energy).
    struct Panicky;

    impl crate::energy::Stencil<6> for Panicky {
        type Rest = ();
        fn name(&self) -> &'static str {
            "panicky"
        }
        fn energy<T: crate::diff::real::Real>(&self, x: &nalgebra::SVector<T, 6>, _: &()) -> T {
            assert!(x.iter().all(|v| v.re() != 1234.5), "energy bug");
            let d = x[3] - x[0];
            d * d
        }
    }

    /// A panic in a term on any thread reaches the caller (no hang), for every thread count,
    /// and the assembler still works afterwards.
    #[test]
    fn parallel_assembly_propagates_panics() {
        let mesh = plate(true);
        let topo = crate::mesh::Topology::new(&mesh).unwrap();
        let edges = &topo.edges;
        let term = EdgeTerm::new(Panicky, edges, vec![(); edges.len()], mesh.n_nodes()).unwrap();
        let terms: Vec<Box<dyn ElasticTerm>> = vec![Box::new(term)];
        let q = mesh.dofs();
        let free = vec![true; mesh.n_dofs()];
        for threads in [2, 3, 7] {
            for at in [0, edges.len() / 2, edges.len() - 1] {
                let mut bad = q.clone();
                bad[3 * edges[at][0]] = 1234.5;
                let mut asm = Assembler::new(&terms, mesh.n_dofs(), &free);
                asm.set_parallel(true);
                asm.set_ranges(threads);
                let mut g = vec![0.0; q.len()];
                let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| asm.assemble(&terms, &bad, &mut g)));
                assert!(r.is_err(), "{threads} threads, edge {at}: no panic");
                assert!(asm.assemble(&terms, &q, &mut g).is_ok());
            }
        }
    }
}
