//! Global assembly: total energy, gradient (3N) and the sparse Hessian restricted to the free
//! DOFs, over a list of terms.
//!
//! The sparsity pattern (lower triangle, compressed sparse columns over the free DOFs) and
//! one scatter map per term are computed once in [`Assembler::new`]; [`Assembler::assemble`]
//! only zeroes and refills values, with no allocation.

use crate::energy::ElasticTerm;
use crate::energy::ScatterMap;
use faer::sparse::{SparseColMat, SymbolicSparseColMat};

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

/// Sentinel of [`Assembler::free_index`] for a fixed DOF.
pub const FIXED: usize = usize::MAX;

/// Sparsity pattern, scatter maps and the value storage of the free-DOF Hessian.
pub struct Assembler {
    n_dofs: usize,
    free_index: Vec<usize>,
    free_dofs: Vec<usize>,
    scatter: Vec<ScatterMap>,
    diagonal: Vec<usize>,
    hessian: SparseColMat<usize, f64>,
    parallel: bool,
    scratch: Vec<f64>,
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
        // Column lists of row indices (lower triangle: row >= col), including the diagonal.
        let mut cols: Vec<Vec<usize>> = (0..nf).map(|c| vec![c]).collect();
        for term in terms {
            for k in 0..term.len() {
                let nodes = term.stencil_nodes(k);
                for &a in nodes {
                    for &b in nodes {
                        for ca in 0..3 {
                            for cb in 0..3 {
                                let (r, c) = (free_index[3 * a + ca], free_index[3 * b + cb]);
                                if r != FIXED && c != FIXED && r >= c {
                                    cols[c].push(r);
                                }
                            }
                        }
                    }
                }
            }
        }
        let mut col_ptr = Vec::with_capacity(nf + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0usize);
        for col in &mut cols {
            col.sort_unstable();
            col.dedup();
            row_idx.extend_from_slice(col);
            col_ptr.push(row_idx.len());
        }
        let slot = |r: usize, c: usize| -> usize {
            let start = col_ptr[c];
            start + row_idx[start..col_ptr[c + 1]].binary_search(&r).expect("entry in pattern")
        };
        let diagonal: Vec<usize> = (0..nf).map(|c| slot(c, c)).collect();
        let mut scatter = Vec::with_capacity(terms.len());
        for term in terms {
            let m = term.nodes_per_stencil();
            let n = 3 * m;
            let mut map = ScatterMap { offsets: Vec::with_capacity(term.len() + 1), ..Default::default() };
            map.offsets.push(0);
            for k in 0..term.len() {
                let nodes = term.stencil_nodes(k);
                for a in 0..n {
                    for b in 0..n {
                        let (r, c) = (free_index[3 * nodes[a / 3] + a % 3], free_index[3 * nodes[b / 3] + b % 3]);
                        if r != FIXED && c != FIXED && r >= c {
                            map.local.push((b * n + a) as u16);
                            map.slot.push(slot(r, c) as u32);
                        }
                    }
                }
                map.offsets.push(map.slot.len() as u32);
            }
            scatter.push(map);
        }
        let nnz = row_idx.len();
        let symbolic = SymbolicSparseColMat::new_checked(nf, nf, col_ptr, None, row_idx);
        let hessian = SparseColMat::new(symbolic, vec![0.0; nnz]);
        Self { n_dofs, free_index, free_dofs, scatter, diagonal, hessian, parallel: false, scratch: Vec::new() }
    }

    /// Compute per-stencil derivatives on rayon's thread pool (bit-identical results; see
    /// [`ElasticTerm::add_derivatives_parallel`]). Off by default.
    pub fn set_parallel(&mut self, parallel: bool) {
        self.parallel = parallel;
    }
    /// Whether assembly runs in parallel.
    pub fn parallel(&self) -> bool {
        self.parallel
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

    /// Total energy (J) of `terms` at `q`.
    pub fn energy(terms: &[Box<dyn ElasticTerm>], q: &[f64]) -> f64 {
        terms.iter().map(|t| t.energy(q)).sum()
    }

    /// Energy (J) and gradient (N, all `3N` DOFs, written into `grad`) without the Hessian.
    pub fn gradient(terms: &[Box<dyn ElasticTerm>], q: &[f64], grad: &mut [f64]) -> Result<f64, NonFiniteError> {
        grad.fill(0.0);
        let mut e = 0.0;
        for term in terms {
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
        assert_eq!(terms.len(), self.scatter.len(), "assembler built for another term list");
        grad.fill(0.0);
        let values = self.hessian.val_mut();
        values.fill(0.0);
        let mut e = 0.0;
        for (term, map) in terms.iter().zip(&self.scatter) {
            let result = if self.parallel {
                term.add_derivatives_parallel(q, grad, values, map, &mut self.scratch)
            } else {
                term.add_derivatives(q, grad, values, map)
            };
            e += result.map_err(|k| non_finite(term.as_ref(), k))?;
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
    use crate::energy::{Backend, hinge, stretch};
    use crate::mesh::generate::{Diagonal, rectangle};

    /// Parallel assembly must equal the serial one to the last bit (it computes the same
    /// locals and scatters them in the same order), for every backend, on a plate with more
    /// stencils than one parallel batch.
    #[test]
    fn parallel_assembly_is_bit_identical_to_serial() {
        let mesh = rectangle(30, 25, 0.3, 0.25, Diagonal::UnionJack).unwrap();
        let topo = crate::mesh::Topology::new(&mesh).unwrap();
        let mut q = mesh.dofs();
        for (i, v) in q.iter_mut().enumerate() {
            *v += 1e-3 * ((i as f64) * 0.7).sin();
        }
        let free: Vec<bool> = (0..mesh.n_dofs()).map(|d| d >= 6).collect();
        for backend in [Backend::Ad, Backend::Analytic] {
            let mut s = stretch::term(&mesh, &topo, 1e6, 1e-3).unwrap();
            let mut b = hinge::term(&mesh, &topo, 1e6, 1e-3).unwrap();
            s.set_backend(backend).unwrap();
            b.set_backend(backend).unwrap();
            let terms: Vec<Box<dyn ElasticTerm>> = vec![Box::new(s), Box::new(b)];
            assert!(terms[1].len() > 2 * crate::energy::PARALLEL_CHUNK, "{} hinges", terms[1].len());
            let mut serial = Assembler::new(&terms, mesh.n_dofs(), &free);
            let mut parallel = Assembler::new(&terms, mesh.n_dofs(), &free);
            parallel.set_parallel(true);
            let (mut g1, mut g2) = (vec![0.0; q.len()], vec![0.0; q.len()]);
            let e1 = serial.assemble(&terms, &q, &mut g1).unwrap();
            let e2 = parallel.assemble(&terms, &q, &mut g2).unwrap();
            assert_eq!(e1.to_bits(), e2.to_bits(), "{backend}: energy");
            assert!(g1.iter().zip(&g2).all(|(a, b)| a.to_bits() == b.to_bits()), "{backend}: gradient");
            let (h1, h2) = (serial.hessian().val(), parallel.hessian().val());
            assert!(h1.iter().zip(h2).all(|(a, b)| a.to_bits() == b.to_bits()), "{backend}: Hessian");
            assert!(e1 > 0.0 && h1.iter().any(|v| *v != 0.0));
        }
    }
}
