//! Sparse symmetric positive-definite solves with faer's Cholesky (LLT).
//!
//! The symbolic analysis (fill-reducing ordering, elimination tree) is done once, on the
//! first matrix seen, and reused for every later matrix with the same pattern; each solve
//! does only the numeric factorization. The matrix is given as its lower triangle.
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
use std::time::{Duration, Instant};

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
}

/// Sparse LLT solver that keeps its symbolic analysis, the factor's storage and the work
/// space between solves: after the first solve, a solve allocates nothing.
///
/// The factorization is faer's supernodal Cholesky after an AMD ordering, sequential.
/// Measured on the DisMech strip (1203 free DOF): 0.63 ms per factorization + solve, against
/// 2.1 ms for faer's default (`Llt::try_new_with_symbolic`, which picked the simplicial
/// variant and allocates per call): `cargo run --release --example factor_experiment` (0.63 ms vs 2.1 ms; forced simplicial: 1.8 ms`.
#[derive(Default)]
pub struct LinearSolver {
    symbolic: Option<SymbolicCholesky<usize>>,
    pattern: (usize, usize),
    l_values: Vec<f64>,
    work: Option<MemBuffer>,
    shifted: Option<SparseColMat<usize, f64>>,
    diagonal: Vec<usize>,
    /// Whether `l_values` holds a complete factorization (of the last matrix solved).
    factored: bool,
}

impl std::fmt::Debug for LinearSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinearSolver").field("pattern", &self.pattern).field("analyzed", &self.is_analyzed()).finish()
    }
}

impl LinearSolver {
    /// A solver with no analysis yet (done on the first solve).
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether the symbolic analysis exists (it is made on the first solve).
    pub fn is_analyzed(&self) -> bool {
        self.symbolic.is_some()
    }

    fn analyze(&mut self, h: &SparseColMat<usize, f64>) -> Result<(), LinearError> {
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        };
        let sym = factorize_symbolic_cholesky(h.symbolic(), Side::Lower, SymmetricOrdering::Amd, params)
            .map_err(|e| LinearError::Faer(format!("{e:?}")))?;
        let scratch = sym
            .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
            .or(sym.solve_in_place_scratch::<f64>(1, Par::Seq));
        self.work = Some(MemBuffer::try_new(scratch).map_err(|e| LinearError::Faer(format!("{e:?}")))?);
        self.l_values = vec![0.0; sym.len_val()];
        self.symbolic = Some(sym);
        self.factored = false;
        self.pattern = (h.nrows(), h.val().len());
        self.shifted = None;
        self.diagonal.clear();
        Ok(())
    }

    /// Factorize `mat` and, if it is positive definite, solve in place for `rhs` (left
    /// untouched otherwise).
    fn factor_and_solve(
        &mut self,
        mat: SparseColMatRef<'_, usize, f64>,
        rhs: &mut [f64],
        report: &mut LinearReport,
    ) -> Result<(), LltError> {
        let n = mat.nrows();
        let (Some(sym), Some(work)) = (self.symbolic.as_ref(), self.work.as_mut()) else {
            unreachable!("analysed before factorizing")
        };
        let t0 = Instant::now();
        self.factored = false;
        let llt = sym.factorize_numeric_llt(
            &mut self.l_values,
            mat,
            Side::Lower,
            Default::default(),
            Par::Seq,
            MemStack::new(work),
            Default::default(),
        )?;
        report.factorization += t0.elapsed();
        self.factored = true;
        let t1 = Instant::now();
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            Par::Seq,
            MemStack::new(work),
        );
        report.solve += t1.elapsed();
        Ok(())
    }

    /// Whether [`LinearSolver::resolve`] has a factorization for systems of size `n`.
    pub fn can_resolve(&self, n: usize) -> bool {
        self.factored && self.symbolic.is_some() && self.work.is_some() && self.pattern.0 == n
    }

    /// Solve in place with the factorization of the last successful [`LinearSolver::solve`]
    /// (no refactorization: the chord iterations of a modified Newton method). `None` if
    /// there is none, or it was made for another system size.
    pub fn resolve(&mut self, rhs: &mut [f64]) -> Option<LinearReport> {
        let (Some(sym), Some(work)) = (self.symbolic.as_ref(), self.work.as_mut()) else {
            return None;
        };
        if !self.factored || rhs.len() != self.pattern.0 {
            return None;
        }
        let t1 = Instant::now();
        let llt = faer::sparse::linalg::cholesky::LltRef::new(sym, &self.l_values);
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, self.pattern.0, 1),
            Par::Seq,
            MemStack::new(work),
        );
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
        if self.symbolic.is_none() || self.pattern != (n, h.val().len()) {
            self.analyze(h)?;
        }
        report.factorization = t0.elapsed();
        let pivot0 = match self.factor_and_solve(h.as_ref(), rhs, &mut report) {
            Ok(()) => return Ok(report),
            Err(e) => pivot_of(e),
        };
        if shift.is_nan() || shift <= 0.0 || max_shifts == 0 {
            return Err(LinearError::NotPositiveDefinite { n, pivot: pivot0, shift: 0.0, max_diag: 0.0 });
        }
        self.prepare_shift(h)?;
        let max_diag = self.diagonal.iter().map(|&s| h.val()[s].abs()).fold(0.0, f64::max);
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
                Err(e) => last_pivot = pivot_of(e),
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
