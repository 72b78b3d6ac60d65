//! Where each stencil's local derivatives go: the sparsity pattern of the free-DOF Hessian
//! and one scatter map per term, computed once from the stencils' node lists.

use super::FIXED;
use crate::energy::ElasticTerm;

/// Where each stencil's local entries go in a global array: the Hessian's value array, or
/// the gradient's DOFs. Only the entries kept are listed, so adding has no per-entry branch.
///
/// Stencil `k` owns the entries `offsets[k]..offsets[k + 1]` of `local` and `slot`: local
/// entry `local[e]` adds to element `slot[e]` of the global array. For a Hessian, `local[e]`
/// is the column-major index `b * N + a` of the local `N x N` Hessian's entry `(a, b)` and
/// entries not stored (fixed DOFs, upper triangle) are absent; for a gradient it is the local
/// DOF and `slot` the global DOF. Each slot occurs at most once per stencil.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ScatterMap {
    /// Per-stencil start offsets into `local` and `slot` (length: stencils + 1).
    pub offsets: Vec<u32>,
    /// Local entry indices.
    pub local: Vec<u16>,
    /// Global array indices.
    pub slot: Vec<u32>,
}

impl ScatterMap {
    /// The map of stencil `k`: (local entries, slots).
    #[inline(always)]
    pub fn stencil(&self, k: usize) -> (&[u16], &[u32]) {
        let (a, b) = (self.offsets[k] as usize, self.offsets[k + 1] as usize);
        (&self.local[a..b], &self.slot[a..b])
    }

    /// Heap bytes used.
    pub fn bytes(&self) -> usize {
        self.offsets.len() * 4 + self.local.len() * 2 + self.slot.len() * 4
    }
}

/// Add `local[l]` to `array[slot]` for every entry `(l, slot)` of stencil `i` of `map`: how a
/// contribution is added in place, serially and by a range of the parallel assembly.
#[inline(always)]
pub fn add_in_place(map: &ScatterMap, i: usize, local: &[f64], array: &mut [f64]) {
    let (entries, slots) = map.stencil(i);
    for (&l, &slot) in entries.iter().zip(slots) {
        array[slot as usize] += local[l as usize];
    }
}

/// The lower-triangular pattern of the free-DOF Hessian of `terms` (compressed sparse
/// columns) with each term's Hessian and gradient scatter maps.
pub(super) struct Pattern {
    /// Column starts (length: free DOFs + 1).
    pub col_ptr: Vec<usize>,
    /// Row indices, ascending within each column.
    pub row_idx: Vec<usize>,
    /// Value-array position of each diagonal entry, by free index.
    pub diagonal: Vec<usize>,
    /// Per term: local Hessian entries to value-array slots.
    pub hessian: Vec<ScatterMap>,
    /// Per term: local DOFs to global DOFs (every DOF, fixed ones too).
    pub gradient: Vec<ScatterMap>,
}

impl Pattern {
    /// The pattern of `terms`; `free_index[d]` is DOF `d`'s free index or [`FIXED`], `nf` the
    /// number of free DOFs.
    pub fn new(terms: &[Box<dyn ElasticTerm>], free_index: &[usize], nf: usize) -> Self {
        Self::with_seed(terms, free_index, nf, None)
    }

    /// As [`Pattern::new`], the pattern also holding every entry of `seed` (the column
    /// pointers and row indices of an earlier pattern over the same free DOFs): the union,
    /// for terms whose stencils change ([`ElasticTerm::pattern_version`]).
    pub fn with_seed(
        terms: &[Box<dyn ElasticTerm>],
        free_index: &[usize],
        nf: usize,
        seed: Option<(&[usize], &[usize])>,
    ) -> Self {
        // Column lists of row indices (lower triangle: row >= col), including the diagonal.
        let mut cols: Vec<Vec<usize>> = match seed {
            Some((col_ptr, row_idx)) => (0..nf).map(|c| row_idx[col_ptr[c]..col_ptr[c + 1]].to_vec()).collect(),
            None => (0..nf).map(|c| vec![c]).collect(),
        };
        for term in terms {
            for k in 0..term.len() {
                let dofs = term.stencil_dofs(k);
                for &a in dofs.as_slice() {
                    for &b in dofs.as_slice() {
                        let (r, c) = (free_index[a], free_index[b]);
                        if r != FIXED && c != FIXED && r >= c {
                            cols[c].push(r);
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
        let slot = |r: usize, c: usize| -> usize { slot(&col_ptr, &row_idx, r, c).expect("entry in pattern") };
        let diagonal: Vec<usize> = (0..nf).map(|c| slot(c, c)).collect();
        let mut hessian = Vec::with_capacity(terms.len());
        let mut gradient = Vec::with_capacity(terms.len());
        for term in terms {
            let (h, g) = term_maps(term.as_ref(), free_index, &col_ptr, &row_idx).expect("every entry in the pattern");
            hessian.push(h);
            gradient.push(g);
        }
        Self { col_ptr, row_idx, diagonal, hessian, gradient }
    }
}

/// The value-array position of entry `(r, c)` (`r >= c`) of the pattern (`col_ptr`,
/// `row_idx`), if it has one.
fn slot(col_ptr: &[usize], row_idx: &[usize], r: usize, c: usize) -> Option<usize> {
    let start = col_ptr[c];
    row_idx[start..col_ptr[c + 1]].binary_search(&r).ok().map(|k| start + k)
}

/// The Hessian and gradient scatter maps of `term` over the pattern (`col_ptr`, `row_idx`;
/// `free_index` as for [`Pattern::new`]); `None` if an entry of one of its stencils is not in
/// the pattern.
pub(super) fn term_maps(
    term: &dyn ElasticTerm,
    free_index: &[usize],
    col_ptr: &[usize],
    row_idx: &[usize],
) -> Option<(ScatterMap, ScatterMap)> {
    let n = term.dofs_per_stencil();
    let new_map = || ScatterMap { offsets: Vec::with_capacity(term.len() + 1), ..Default::default() };
    let (mut h, mut g) = (new_map(), new_map());
    h.offsets.push(0);
    g.offsets.push(0);
    for k in 0..term.len() {
        let dofs = term.stencil_dofs(k);
        let dof = |a: usize| dofs[a];
        for a in 0..n {
            g.local.push(a as u16);
            g.slot.push(dof(a) as u32);
            for b in 0..n {
                let (r, c) = (free_index[dof(a)], free_index[dof(b)]);
                if r != FIXED && c != FIXED && r >= c {
                    h.local.push((b * n + a) as u16);
                    h.slot.push(slot(col_ptr, row_idx, r, c)? as u32);
                }
            }
        }
        h.offsets.push(h.slot.len() as u32);
        g.offsets.push(g.slot.len() as u32);
    }
    Some((h, g))
}
