//! Fill-reducing orderings for the supernodal Cholesky factorization: faer's approximate
//! minimum degree (AMD) and METIS's nested dissection ([`Ordering`]).
//!
//! Nested dissection (METIS `NodeND`, through the `metis-sys` crate, which builds METIS from
//! its C sources) cuts the graph of the matrix recursively along small separators and numbers
//! the separators last; on large 2D meshes its factor has fewer entries and multiply-adds
//! than AMD's, at the price of a longer analysis. The graph ordered is the one of the nodes
//! when the matrix's columns come in groups with one pattern (the three coordinates of a
//! mesh node: a 9x smaller graph for METIS), expanded back to columns afterwards.

use faer::sparse::SymbolicSparseColMatRef;
use serde::{Deserialize, Serialize};

/// The fill-reducing ordering of the supernodal factorization (`newton.ordering`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ordering {
    /// AMD below [`ND_MIN_UNKNOWNS`] unknowns; above, both orderings are analysed and the one
    /// whose factorization needs fewer multiply-adds is kept (default).
    #[default]
    Auto,
    /// Approximate minimum degree (faer's).
    Amd,
    /// METIS nested dissection.
    NestedDissection,
}

/// [`Ordering::Auto`] tries nested dissection from this many unknowns on: there one numeric
/// factorization takes tens of milliseconds or more, so the extra analysis (a few hundred
/// milliseconds at 10^5 unknowns, once per run) pays back within a few factorizations
/// (README, "Large meshes: the ordering").
pub const ND_MIN_UNKNOWNS: usize = 20_000;

/// A failure of METIS.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[error("METIS nested dissection failed (status {0}); set newton.ordering = \"amd\"")]
pub struct OrderingError(pub i32);

/// Nested-dissection permutation of the symmetric matrix whose lower triangle has the
/// pattern `pattern`: `perm[k]` is the column placed at position `k`.
pub fn nested_dissection(pattern: SymbolicSparseColMatRef<'_, usize>) -> Result<Vec<usize>, OrderingError> {
    let n = pattern.ncols();
    if n == 0 {
        return Ok(Vec::new());
    }
    let (ptr, rows) = (pattern.col_ptr(), pattern.row_idx());
    // Full adjacency (no diagonal) of the columns.
    let mut degree = vec![0usize; n];
    for c in 0..n {
        for &r in &rows[ptr[c]..ptr[c + 1]] {
            if r != c {
                degree[r] += 1;
                degree[c] += 1;
            }
        }
    }
    let mut start = vec![0usize; n + 1];
    for c in 0..n {
        start[c + 1] = start[c] + degree[c];
    }
    let mut adj = vec![0usize; start[n]];
    let mut fill = start.clone();
    for c in 0..n {
        for &r in &rows[ptr[c]..ptr[c + 1]] {
            if r != c {
                adj[fill[r]] = c;
                fill[r] += 1;
                adj[fill[c]] = r;
                fill[c] += 1;
            }
        }
    }
    for c in 0..n {
        adj[start[c]..start[c + 1]].sort_unstable();
    }
    // Groups of consecutive columns with the same closed neighbourhood (a node's coordinates).
    let closed = |c: usize| {
        let s = &adj[start[c]..start[c + 1]];
        let at = s.partition_point(|&x| x < c);
        s[..at].iter().copied().chain(std::iter::once(c)).chain(s[at..].iter().copied())
    };
    let mut group_of = vec![0usize; n];
    let mut first = vec![0usize];
    for c in 1..n {
        let same = degree[c] == degree[c - 1] && closed(c).eq(closed(c - 1));
        if !same {
            first.push(c);
        }
        group_of[c] = first.len() - 1;
    }
    first.push(n);
    let g = first.len() - 1;
    // The group graph, in METIS's CSR form.
    let mut xadj: Vec<metis_sys::idx_t> = Vec::with_capacity(g + 1);
    let mut adjncy: Vec<metis_sys::idx_t> = Vec::new();
    xadj.push(0);
    for k in 0..g {
        let c = first[k];
        let mut last = usize::MAX;
        for &r in &adj[start[c]..start[c + 1]] {
            let h = group_of[r];
            if h != k && h != last {
                adjncy.push(h as metis_sys::idx_t);
                last = h;
            }
        }
        xadj.push(adjncy.len() as metis_sys::idx_t);
    }
    let mut nv = g as metis_sys::idx_t;
    let mut perm: Vec<metis_sys::idx_t> = vec![0; g];
    let mut iperm: Vec<metis_sys::idx_t> = vec![0; g];
    let mut adjncy_buf = if adjncy.is_empty() { vec![0] } else { adjncy };
    // SAFETY: the arrays have the lengths METIS_NodeND reads and writes (xadj: g + 1, adjncy:
    // xadj[g] (at least one element), perm and iperm: g); null weights and options mean
    // METIS's defaults.
    let status = unsafe {
        metis_sys::METIS_NodeND(
            &mut nv,
            xadj.as_mut_ptr(),
            adjncy_buf.as_mut_ptr(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            perm.as_mut_ptr(),
            iperm.as_mut_ptr(),
        )
    };
    if status != metis_sys::rstatus_et_METIS_OK {
        return Err(OrderingError(status));
    }
    // METIS's `perm[k]` is the new position of group k (its `iperm` the group at position k).
    let mut out = Vec::with_capacity(n);
    for &k in &iperm {
        out.extend(first[k as usize]..first[k as usize + 1]);
    }
    adjncy_buf.clear();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid of `w x h` nodes with 3 coupled unknowns each (all 3x3 blocks between
    /// neighbours): the result is a permutation that keeps each node's unknowns together, in
    /// order; the empty matrix has the empty permutation.
    #[test]
    fn nested_dissection_permutes_whole_nodes() {
        let (w, h) = (9, 5);
        let node = |i: usize, j: usize| i * h + j;
        let mut entries = Vec::new();
        for i in 0..w {
            for j in 0..h {
                let mut nb = vec![node(i, j)];
                if i + 1 < w {
                    nb.push(node(i + 1, j));
                }
                if j + 1 < h {
                    nb.push(node(i, j + 1));
                }
                for &m in &nb {
                    for a in 0..3 {
                        for b in 0..3 {
                            let (r, c) = (3 * m + a, 3 * node(i, j) + b);
                            if r >= c {
                                entries.push(faer::sparse::Triplet::new(r, c, 1.0));
                            }
                        }
                    }
                }
            }
        }
        let n = 3 * w * h;
        let mat = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &entries).unwrap();
        let perm = nested_dissection(mat.symbolic()).unwrap();
        let mut seen = vec![false; n];
        for &p in &perm {
            assert!(!seen[p]);
            seen[p] = true;
        }
        assert!(seen.iter().all(|&s| s));
        for k in (0..n).step_by(3) {
            assert_eq!((perm[k] % 3, perm[k + 1], perm[k + 2]), (0, perm[k] + 1, perm[k] + 2), "{perm:?}");
        }
        assert_eq!(
            nested_dissection(
                faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(0, 0, &[]).unwrap().symbolic()
            )
            .unwrap(),
            Vec::<usize>::new()
        );
    }
}
