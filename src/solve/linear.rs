//! Sparse symmetric positive-definite solves with a Cholesky (LLT) factorization: faer's
//! supernodal one after an AMD or nested-dissection ordering ([`super::ordering`]), or
//! lamina's banded one ([`super::band`]) after a
//! reverse Cuthill–McKee ordering, for narrow meshes ([`FactorKind`]).
//!
//! The symbolic analysis (ordering, elimination tree or band) is done once, on the first
//! matrix seen, and reused for every later matrix with the same pattern; each solve does
//! only the numeric factorization. The matrix is given as its lower triangle.
//!
//! Fallback when the matrix is not positive definite (a non-positive pivot; e.g. a static
//! solve past a buckling point, or a shell far from equilibrium): retry with the diagonal
//! shifted, `H + mu I`, `mu = shift x max_i |H_ii| x growth^k`, `k = 0, 1, ...,
//! max_shifts - 1`. The shifted system still gives a descent direction for Newton (at the
//! cost of quadratic convergence while the shift is active). Each retry is counted in the
//! statistics; when all fail the system is reported singular.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltError;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMat, SparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

use super::band::{BandCholesky, BandOrdering};
use super::ordering::{ND_MIN_UNKNOWNS, Ordering, nested_dissection};

/// Which Cholesky factorization the linear solver uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FactorKind {
    /// The banded one when it needs at most [`AUTO_BAND_FLOP_RATIO`] times the supernodal
    /// factorization's multiply-adds and at most [`AUTO_BAND_MAX_FLOPS`] (narrow meshes:
    /// strips, ribbons, small plates), else the supernodal one (default).
    #[default]
    Auto,
    /// faer's supernodal Cholesky after an AMD ordering (any mesh).
    Supernodal,
    /// lamina's banded Cholesky after a reverse Cuthill–McKee ordering ([`super::band`]).
    Band,
}

/// [`FactorKind::Auto`]'s bound on the band's multiply-adds relative to the supernodal
/// factorization's: the band kernel does more arithmetic at a higher rate, so it wins on
/// small systems and loses on large ones (the measurements that set the bound are in README,
/// "Factorization choice").
pub const AUTO_BAND_FLOP_RATIO: f64 = 2.5;

/// [`FactorKind::Auto`] takes the band only below this many multiply-adds (see
/// [`AUTO_BAND_FLOP_RATIO`]).
pub const AUTO_BAND_MAX_FLOPS: f64 = 3e7;

/// Multiply-adds of one supernodal factorization with the symbolic structure `sym`: per
/// supernode of `c` columns and `r` rows below its diagonal block, `c^3/6 + r c^2/2 + r^2 c/2`
/// (dense Cholesky, triangular solve, Schur-complement update).
pub fn supernodal_flops(sym: &SymbolicCholesky<usize>) -> f64 {
    use faer::sparse::linalg::cholesky::SymbolicCholeskyRaw;
    match sym.raw() {
        SymbolicCholeskyRaw::Supernodal(s) => {
            let (begin, end, ptr) = (s.supernode_begin(), s.supernode_end(), s.col_ptr_for_row_idx());
            (0..s.n_supernodes())
                .map(|k| {
                    let c = (end[k] - begin[k]) as f64;
                    let r = (ptr[k + 1] - ptr[k]) as f64;
                    c * c * c / 6.0 + r * c * c / 2.0 + r * r * c / 2.0
                })
                .sum()
        }
        SymbolicCholeskyRaw::Simplicial(s) => {
            let ptr = s.col_ptr();
            (0..s.ncols()).map(|j| (ptr[j + 1] - ptr[j]) as f64).map(|c| c * c / 2.0).sum()
        }
    }
}

/// The numeric factorization's data.
enum Factor {
    Supernodal { symbolic: Box<SymbolicCholesky<usize>>, l_values: Vec<f64>, work: MemBuffer },
    Band(BandCholesky),
}

/// A linear solve that failed.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum LinearError {
    /// Not positive definite even after the largest diagonal shift.
    #[error(
        "the {n} x {n} system matrix is not positive definite (pivot {pivot} non-positive) even with a diagonal shift of {shift:e} (largest |diagonal| {max_diag:e}): the system is singular or strongly indefinite (missing boundary conditions? massless free nodes?)"
    )]
    NotPositiveDefinite {
        /// System size.
        n: usize,
        /// Index of the failing pivot in the permuted order.
        pivot: usize,
        /// The last shift tried.
        shift: f64,
        /// Largest absolute diagonal entry.
        max_diag: f64,
    },
    /// The matrix has no stored diagonal entry in some column, so it cannot be shifted.
    #[error("column {0} of the system matrix has no diagonal entry")]
    MissingDiagonal(usize),
    /// faer failed for a non-numerical reason (out of memory, index overflow).
    #[error("sparse factorization failed: {0}")]
    Faer(String),
    /// The factor's storage could not be allocated.
    #[error(
        "the {what} Cholesky factor needs {:.3} GB ({bytes:e} bytes) and that much memory could not be allocated: {}",
        bytes / 1e9,
        if *what == "band" { "set stepper.newton.linear_solver = \"supernodal\" (a far smaller factor on 2-D meshes), or use a coarser mesh" } else { "use a coarser mesh or a machine with more memory" }
    )]
    OutOfMemory {
        /// Which factorization (`band` or `supernodal`).
        what: &'static str,
        /// Bytes asked for.
        bytes: f64,
    },
}

/// What one [`LinearSolver::solve`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinearReport {
    /// Shifted retries needed (0 if the matrix was positive definite).
    pub fallbacks: usize,
    /// The diagonal shift finally used (0 if none).
    pub shift: f64,
    /// Time spent in (numeric, plus the first symbolic) factorization.
    pub factorization: Duration,
    /// Time spent in the triangular solves.
    pub solve: Duration,
    /// The symbolic analysis was (re)done: the first solve, or a changed sparsity pattern.
    pub analyzed: bool,
}

/// Sparse LLT solver that keeps its symbolic analysis, the factor's storage and the work
/// space between solves: after the first solve, a solve allocates nothing.
///
/// The factorization ([`FactorKind`], default auto) is sequential, except the band's
/// two-ended variant ([`LinearSolver::set_parallel`]); timings are in README.
#[derive(Default)]
pub struct LinearSolver {
    kind: FactorKind,
    ordering: Ordering,
    /// The ordering the analysis chose (supernodal only).
    ordering_in_use: Option<Ordering>,
    parallel: bool,
    factor: Option<Factor>,
    pattern: (usize, usize),
    shifted: Option<SparseColMat<usize, f64>>,
    diagonal: Vec<usize>,
    /// Whether `l_values` holds a complete factorization (of the last matrix solved).
    factored: bool,
}

impl std::fmt::Debug for LinearSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinearSolver")
            .field("kind", &self.kind)
            .field("in_use", &self.kind_in_use())
            .field("pattern", &self.pattern)
            .finish()
    }
}

impl LinearSolver {
    /// A solver with no analysis yet (done on the first solve).
    pub fn new() -> Self {
        Self::default()
    }

    /// Choose the factorization (takes effect at the next analysis: call before the first
    /// solve).
    pub fn set_kind(&mut self, kind: FactorKind) {
        if kind != self.kind {
            self.kind = kind;
            self.factor = None;
            self.factored = false;
        }
    }

    /// Choose the supernodal factorization's ordering (takes effect at the next analysis).
    pub fn set_ordering(&mut self, ordering: Ordering) {
        if ordering != self.ordering {
            self.ordering = ordering;
            self.factor = None;
            self.factored = false;
        }
    }

    /// The ordering the analysis chose for the supernodal factorization ([`Ordering::Amd`]
    /// or [`Ordering::NestedDissection`]); `None` before it or with the band.
    pub fn ordering_in_use(&self) -> Option<Ordering> {
        match self.factor {
            Some(Factor::Supernodal { .. }) => self.ordering_in_use,
            _ => None,
        }
    }

    /// Multiply-adds of one numeric factorization with the analysis in use (0 before it).
    pub fn factor_flops(&self) -> f64 {
        match &self.factor {
            Some(Factor::Supernodal { symbolic, .. }) => supernodal_flops(symbolic),
            Some(Factor::Band(b)) => b.flops(),
            None => 0.0,
        }
    }

    /// Factorize and solve on two threads where the factorization can (the two ends of a
    /// split band, [`BandCholesky::set_parallel`]); default false. Results do not change.
    pub fn set_parallel(&mut self, parallel: bool) {
        self.parallel = parallel;
        if let Some(Factor::Band(b)) = &mut self.factor {
            b.set_parallel(parallel);
        }
    }

    /// Whether the symbolic analysis exists (it is made on the first solve).
    pub fn is_analyzed(&self) -> bool {
        self.factor.is_some()
    }

    /// The factorization chosen at the analysis ([`FactorKind::Supernodal`] or
    /// [`FactorKind::Band`]), `None` before the first solve.
    pub fn kind_in_use(&self) -> Option<FactorKind> {
        match self.factor {
            Some(Factor::Supernodal { .. }) => Some(FactorKind::Supernodal),
            Some(Factor::Band(_)) => Some(FactorKind::Band),
            None => None,
        }
    }

    /// Whether the band factorization in use is split in two halves ([`BandCholesky::is_split`]).
    pub fn band_is_split(&self) -> bool {
        matches!(&self.factor, Some(Factor::Band(b)) if b.is_split())
    }

    /// Stored entries of the factor (0 before the first solve).
    pub fn factor_entries(&self) -> usize {
        match &self.factor {
            Some(Factor::Supernodal { l_values, .. }) => l_values.len(),
            Some(Factor::Band(b)) => b.len_val(),
            None => 0,
        }
    }

    fn analyze(&mut self, h: &SparseColMat<usize, f64>) -> Result<(), LinearError> {
        // The band's ordering and size first; its storage only once it is chosen (a band
        // `auto` turns down is never allocated: on a 1M-DOF plate it would be 27.6 GB).
        let order = match self.kind {
            FactorKind::Supernodal => None,
            FactorKind::Auto | FactorKind::Band => Some(BandOrdering::new(h.symbolic())),
        };
        let band = |order: BandOrdering| {
            BandCholesky::try_with_ordering(h.symbolic(), order)
                .map_err(|e| LinearError::OutOfMemory { what: "band", bytes: e.bytes })
        };
        let factor = match order {
            Some(o) if self.kind == FactorKind::Band => Factor::Band(band(o)?),
            order => {
                let params = CholeskySymbolicParams {
                    supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                    ..Default::default()
                };
                let (sym, ordering) = self.supernodal_analysis(h, params)?;
                self.ordering_in_use = Some(ordering);
                match order {
                    Some(o)
                        if o.flops() <= AUTO_BAND_MAX_FLOPS
                            && o.flops() <= AUTO_BAND_FLOP_RATIO * supernodal_flops(&sym) =>
                    {
                        Factor::Band(band(o)?)
                    }
                    _ => {
                        let bytes = 8.0 * sym.len_val() as f64;
                        let too_large = || LinearError::OutOfMemory { what: "supernodal", bytes };
                        let scratch = sym
                            .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                            .or(sym.solve_in_place_scratch::<f64>(1, Par::Seq));
                        let work = MemBuffer::try_new(scratch).map_err(|_| too_large())?;
                        let mut l_values: Vec<f64> = Vec::new();
                        l_values.try_reserve_exact(sym.len_val()).map_err(|_| too_large())?;
                        l_values.resize(sym.len_val(), 0.0);
                        Factor::Supernodal { l_values, symbolic: Box::new(sym), work }
                    }
                }
            }
        };
        let mut factor = factor;
        if let Factor::Band(b) = &mut factor {
            b.set_parallel(self.parallel);
        }
        self.factor = Some(factor);
        self.factored = false;
        self.pattern = (h.nrows(), h.val().len());
        self.shifted = None;
        self.diagonal.clear();
        Ok(())
    }

    /// The supernodal symbolic analysis with the ordering of [`LinearSolver::set_ordering`]:
    /// AMD, nested dissection, or (auto, from [`ND_MIN_UNKNOWNS`] unknowns on) the one whose
    /// factorization needs fewer multiply-adds.
    fn supernodal_analysis(
        &self,
        h: &SparseColMat<usize, f64>,
        params: CholeskySymbolicParams<'_>,
    ) -> Result<(SymbolicCholesky<usize>, Ordering), LinearError> {
        let faer_err = |e: faer::sparse::FaerError| LinearError::Faer(format!("{e:?}"));
        let amd = || factorize_symbolic_cholesky(h.symbolic(), Side::Lower, SymmetricOrdering::Amd, params);
        let nd = || -> Result<SymbolicCholesky<usize>, LinearError> {
            // `order[k]`: the column at position k; faer's forward array is the inverse (each
            // column's new position), as for its own AMD.
            let order = nested_dissection(h.symbolic()).map_err(|e| LinearError::Faer(e.to_string()))?;
            let mut position = vec![0usize; order.len()];
            for (k, &c) in order.iter().enumerate() {
                position[c] = k;
            }
            let perm = faer::perm::PermRef::new_checked(&position, &order, order.len());
            factorize_symbolic_cholesky(h.symbolic(), Side::Lower, SymmetricOrdering::Custom(perm), params)
                .map_err(faer_err)
        };
        match self.ordering {
            Ordering::Amd => Ok((amd().map_err(faer_err)?, Ordering::Amd)),
            Ordering::NestedDissection => Ok((nd()?, Ordering::NestedDissection)),
            Ordering::Auto => {
                let a = amd().map_err(faer_err)?;
                if h.ncols() < ND_MIN_UNKNOWNS {
                    return Ok((a, Ordering::Amd));
                }
                let d = nd()?;
                if supernodal_flops(&d) < supernodal_flops(&a) {
                    Ok((d, Ordering::NestedDissection))
                } else {
                    Ok((a, Ordering::Amd))
                }
            }
        }
    }

    /// Factorize `mat` and, if it is positive definite, solve in place for `rhs` (left
    /// untouched otherwise).
    fn factor_and_solve(
        &mut self,
        mat: SparseColMatRef<'_, usize, f64>,
        rhs: &mut [f64],
        report: &mut LinearReport,
    ) -> Result<(), usize> {
        let n = mat.nrows();
        let t0 = Instant::now();
        self.factored = false;
        match self.factor.as_mut().expect("analysed before factorizing") {
            Factor::Supernodal { symbolic, l_values, work } => {
                let llt = symbolic
                    .factorize_numeric_llt(
                        l_values,
                        mat,
                        Side::Lower,
                        Default::default(),
                        Par::Seq,
                        MemStack::new(work),
                        Default::default(),
                    )
                    .map_err(pivot_of)?;
                report.factorization += t0.elapsed();
                let t1 = Instant::now();
                llt.solve_in_place_with_conj(
                    Conj::No,
                    MatMut::from_column_major_slice_mut(rhs, n, 1),
                    Par::Seq,
                    MemStack::new(work),
                );
                report.solve += t1.elapsed();
            }
            Factor::Band(band) => {
                band.factorize(mat.val())?;
                report.factorization += t0.elapsed();
                let t1 = Instant::now();
                band.solve_in_place(rhs);
                report.solve += t1.elapsed();
            }
        }
        self.factored = true;
        Ok(())
    }

    /// Whether [`LinearSolver::resolve`] has a factorization for systems of size `n`.
    pub fn can_resolve(&self, n: usize) -> bool {
        self.factored && self.factor.is_some() && self.pattern.0 == n
    }

    /// Solve in place with the factorization of the last successful [`LinearSolver::solve`]
    /// (no refactorization: the chord iterations of a modified Newton method). `None` if
    /// there is none, or it was made for another system size.
    pub fn resolve(&mut self, rhs: &mut [f64]) -> Option<LinearReport> {
        if !self.can_resolve(rhs.len()) {
            return None;
        }
        let t1 = Instant::now();
        match self.factor.as_mut()? {
            Factor::Supernodal { symbolic, l_values, work } => {
                let llt = faer::sparse::linalg::cholesky::LltRef::new(symbolic, l_values);
                llt.solve_in_place_with_conj(
                    Conj::No,
                    MatMut::from_column_major_slice_mut(rhs, self.pattern.0, 1),
                    Par::Seq,
                    MemStack::new(work),
                );
            }
            Factor::Band(band) => band.solve_in_place(rhs),
        }
        Some(LinearReport { solve: t1.elapsed(), ..Default::default() })
    }

    /// Solve `H x = rhs` in place (`rhs` becomes `x`), `H` given by its lower triangle.
    /// `shift`, `growth`, `max_shifts`: the fallback (module docs); `shift = 0` disables it.
    pub fn solve(
        &mut self,
        h: &SparseColMat<usize, f64>,
        rhs: &mut [f64],
        shift: f64,
        growth: f64,
        max_shifts: usize,
    ) -> Result<LinearReport, LinearError> {
        let mut report = LinearReport::default();
        let n = h.nrows();
        let t0 = Instant::now();
        if self.factor.is_none() || self.pattern != (n, h.val().len()) {
            self.analyze(h)?;
            report.analyzed = true;
        }
        report.factorization = t0.elapsed();
        let pivot0 = match self.factor_and_solve(h.as_ref(), rhs, &mut report) {
            Ok(()) => return Ok(report),
            Err(pivot) => pivot,
        };
        if shift.is_nan() || shift <= 0.0 || max_shifts == 0 {
            return Err(LinearError::NotPositiveDefinite { n, pivot: pivot0, shift: 0.0, max_diag: 0.0 });
        }
        self.prepare_shift(h)?;
        let max_diag = self.diagonal.iter().map(|&s| h.val()[s].abs()).fold(0.0, crate::solve::max_nan);
        let base = if max_diag > 0.0 { max_diag } else { 1.0 };
        let mut mu = shift * base;
        let mut last_pivot = pivot0;
        let mut shifted = self.shifted.take().expect("prepared");
        for _ in 0..max_shifts {
            report.fallbacks += 1;
            let vals = shifted.val_mut();
            vals.copy_from_slice(h.val());
            for &s in &self.diagonal {
                vals[s] += mu;
            }
            match self.factor_and_solve(shifted.as_ref(), rhs, &mut report) {
                Ok(()) => {
                    report.shift = mu;
                    self.shifted = Some(shifted);
                    return Ok(report);
                }
                Err(pivot) => last_pivot = pivot,
            }
            mu *= growth;
        }
        self.shifted = Some(shifted);
        Err(LinearError::NotPositiveDefinite { n, pivot: last_pivot, shift: mu / growth, max_diag })
    }

    fn prepare_shift(&mut self, h: &SparseColMat<usize, f64>) -> Result<(), LinearError> {
        if self.shifted.is_some() {
            return Ok(());
        }
        let sym = h.symbolic();
        let (ptr, idx) = (sym.col_ptr(), sym.row_idx());
        let mut diag = Vec::with_capacity(h.ncols());
        for c in 0..h.ncols() {
            let (a, b) = (ptr[c], ptr[c + 1]);
            match idx[a..b].iter().position(|&r| r == c) {
                Some(k) => diag.push(a + k),
                None => return Err(LinearError::MissingDiagonal(c)),
            }
        }
        self.diagonal = diag;
        self.shifted = Some(h.clone());
        Ok(())
    }
}

fn pivot_of(e: LltError) -> usize {
    match e {
        LltError::NonPositivePivot { index } => index,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::Triplet;

    fn lower(n: usize, entries: &[(usize, usize, f64)]) -> SparseColMat<usize, f64> {
        let t: Vec<_> = entries.iter().map(|&(r, c, v)| Triplet::new(r, c, v)).collect();
        SparseColMat::try_new_from_triplets(n, n, &t).unwrap()
    }

    #[test]
    fn spd_solve_and_reuse_of_the_analysis() {
        // [[4, 1], [1, 3]] x = [1, 2] -> x = [1/11, 7/11].
        let h = lower(2, &[(0, 0, 4.0), (1, 0, 1.0), (1, 1, 3.0)]);
        let mut s = LinearSolver::new();
        let mut b = [1.0, 2.0];
        let r = s.solve(&h, &mut b, 1e-8, 10.0, 8).unwrap();
        assert_eq!(r.fallbacks, 0);
        assert!((b[0] - 1.0 / 11.0).abs() < 1e-15 && (b[1] - 7.0 / 11.0).abs() < 1e-15);
        let h2 = lower(2, &[(0, 0, 2.0), (1, 0, 0.0), (1, 1, 5.0)]);
        let mut b = [2.0, 5.0];
        s.solve(&h2, &mut b, 1e-8, 10.0, 8).unwrap();
        assert!((b[0] - 1.0).abs() < 1e-15 && (b[1] - 1.0).abs() < 1e-15);
    }

    /// The 5-point Laplacian of a `w x len` grid plus `c` on the diagonal (lower triangle).
    fn grid(w: usize, len: usize, c: f64) -> SparseColMat<usize, f64> {
        let id = |x: usize, y: usize| y + w * x;
        let mut e = Vec::new();
        for x in 0..len {
            for y in 0..w {
                e.push((id(x, y), id(x, y), 4.0 + c));
                if y + 1 < w {
                    e.push((id(x, y + 1), id(x, y), -1.0));
                }
                if x + 1 < len {
                    e.push((id(x + 1, y), id(x, y), -1.0));
                }
            }
        }
        lower(w * len, &e)
    }

    /// Auto takes the band for a strip and the supernodal factorization for a wide grid; both
    /// kinds solve the same system to round-off, shift fallback included.
    #[test]
    fn auto_choice_and_both_kinds_agree() {
        let strip = grid(5, 200, 0.01);
        let mut s = LinearSolver::new();
        s.solve(&strip, &mut vec![1.0; 1000], 1e-8, 10.0, 8).unwrap();
        assert_eq!(s.kind_in_use(), Some(FactorKind::Band));
        let mut wide = LinearSolver::new();
        wide.solve(&grid(200, 200, 0.01), &mut vec![1.0; 40_000], 1e-8, 10.0, 8).unwrap();
        assert_eq!(wide.kind_in_use(), Some(FactorKind::Supernodal));
        let b: Vec<f64> = (0..1000).map(|i| (i as f64 * 0.1).cos()).collect();
        // Smallest eigenvalue of the 5 x 200 Laplacian: 2 (1 - cos(pi/6)) + 2 (1 - cos(pi/201))
        // = 0.268193; with -0.27 on the diagonal it is -1.8e-3, and the first shift
        // (1e-3 x 3.73) makes the matrix positive definite.
        let indefinite = grid(5, 200, -0.27);
        let mut x = Vec::new();
        for kind in [FactorKind::Band, FactorKind::Supernodal] {
            for h in [&strip, &indefinite] {
                let mut s = LinearSolver::new();
                s.set_kind(kind);
                let mut v = b.clone();
                let r = s.solve(h, &mut v, 1e-3, 10.0, 8).unwrap();
                assert_eq!(s.kind_in_use(), Some(kind));
                x.push((v, r.fallbacks));
            }
        }
        assert_eq!((x[0].1, x[1].1), (0, 1), "the shift is needed for the second matrix");
        for k in 0..2 {
            let (a, b) = (&x[k].0, &x[k + 2].0);
            let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let diff = a.iter().zip(b).map(|(p, q)| (p - q).abs()).fold(0.0, crate::solve::max_nan);
            assert!(diff < 1e-12 * scale, "matrix {k}: band vs supernodal differ by {diff} (scale {scale})");
            assert_eq!(x[k].1, x[k + 2].1);
        }
    }

    /// Nested dissection: the same solution as AMD (to 1e-12 relative) on a 200 x 200 grid
    /// Laplacian, with fewer factor multiply-adds there (a 2D mesh, where nested dissection's
    /// O(n^1.5) beats minimum degree), and `auto` keeps the cheaper of the two at this size;
    /// below 20 000 unknowns `auto` is AMD.
    #[test]
    fn nested_dissection_solves_like_amd_with_less_work_on_a_large_grid() {
        let h = grid(200, 200, 0.01);
        let b: Vec<f64> = (0..40_000).map(|i| (i as f64 * 0.01).sin()).collect();
        let mut out = Vec::new();
        for ordering in [Ordering::Amd, Ordering::NestedDissection, Ordering::Auto] {
            let mut s = LinearSolver::new();
            s.set_kind(FactorKind::Supernodal);
            s.set_ordering(ordering);
            let mut v = b.clone();
            s.solve(&h, &mut v, 1e-8, 10.0, 8).unwrap();
            out.push((v, s.factor_flops(), s.ordering_in_use()));
        }
        let scale = out[0].0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let diff = out[0].0.iter().zip(&out[1].0).map(|(p, q)| (p - q).abs()).fold(0.0, crate::solve::max_nan);
        assert!(diff < 1e-12 * scale, "AMD vs ND differ by {diff} (scale {scale})");
        println!("[ordering] 200 x 200 grid: AMD {:.3e}, ND {:.3e} multiply-adds", out[0].1, out[1].1);
        assert!(out[1].1 < out[0].1, "ND {} vs AMD {}", out[1].1, out[0].1);
        assert_eq!(out[2].2, Some(Ordering::NestedDissection));
        let mut small = LinearSolver::new();
        small.set_kind(FactorKind::Supernodal);
        small.solve(&grid(20, 20, 0.01), &mut vec![1.0; 400], 1e-8, 10.0, 8).unwrap();
        assert_eq!(small.ordering_in_use(), Some(Ordering::Amd));
    }

    #[test]
    fn indefinite_matrix_is_shifted_and_counted() {
        // diag(1, -1e-9): one shift of 1e-8 x 1 makes it positive definite.
        let h = lower(2, &[(0, 0, 1.0), (1, 1, -1e-9)]);
        let mut s = LinearSolver::new();
        let mut b = [1.0, 1.0];
        let r = s.solve(&h, &mut b, 1e-8, 10.0, 8).unwrap();
        assert_eq!(r.fallbacks, 1);
        assert!((r.shift - 1e-8).abs() < 1e-20);
        assert!((b[1] - 1.0 / (1e-8 - 1e-9)).abs() < 1e-3);
        // Strongly indefinite: every shift fails, a clear error.
        let h = lower(2, &[(0, 0, 1.0), (1, 1, -1.0)]);
        let e = s.solve(&h, &mut [1.0, 1.0], 1e-8, 10.0, 3).unwrap_err();
        assert!(matches!(e, LinearError::NotPositiveDefinite { n: 2, .. }), "{e}");
        assert!(e.to_string().contains("not positive definite"));
    }
}
