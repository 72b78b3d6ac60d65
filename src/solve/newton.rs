//! Newton's method with a backtracking line search on an [`Objective`].
//!
//! Each iteration: evaluate the merit `phi(x)`, its gradient `g` (the residual, N) and its
//! Hessian `H` (lower triangle); test convergence ([`Criterion`]); solve `H d = -g` with
//! [`LinearSolver`] (diagonal-shift fallback if `H` is not positive definite); then take
//! `x + alpha d` with `alpha = 1, 1/2, 1/4, ...` until the Armijo condition
//! `phi(x + alpha d) <= phi(x) + c alpha g.d` holds. Trial points where the merit is not
//! finite (degenerate elements) are cut back like any other failure.
//!
//! Near the solution the merit change of a Newton step (~ |g|^2 / |H|) falls below the
//! round-off of the merit itself (for a spring, `E = 1/2 k s^2` carries an absolute error
//! ~ `k |s| eps`), so a plain Armijo test rejects good steps. A full step that fails Armijo
//! is therefore also judged by the trapezoidal estimate of the merit change,
//! `1/2 (g(x) + g(x + d)) . d`, which has no cancellation: it is accepted if that estimate
//! shows sufficient decrease and the computed merit did not rise by more than `1e-6` of
//! the merit's magnitude ([`Objective::value_scale`]).
//!
//! The full-step trial is evaluated with derivatives ([`Objective::evaluate`]): it is
//! accepted in almost every iteration, and then that evaluation is the next iteration's
//! assembly and gives the trapezoidal test its end gradient, so an accepted full step costs
//! one assembly and no separate merit or gradient pass. Shorter trials use
//! [`Objective::value`].
//!
//! Watchdog (`NewtonSettings::watchdog = K > 0`, Chamberlain et al. 1982): a full step that
//! fails the line search is taken anyway, and so are the next `K` ones; if the merit is not
//! then below the Armijo bound of the iterate where this began, Newton returns there and
//! line-searches along the saved direction. On thin sheets the first update of a step often
//! raises the merit through membrane strain yet lands in the quadratic basin.
//!
//! Nothing here knows about meshes, masses or time: the integrators build the objective.

use super::linear::{LinearError, LinearSolver};
use super::{Criterion, Indefinite, NewtonSettings, max_abs};
use faer::sparse::SparseColMat;
use std::time::{Duration, Instant};

/// An objective evaluation that failed (non-finite energy or derivatives).
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[error("{0}")]
pub struct EvalError(pub String);

/// A smooth scalar merit over `dim()` unknowns whose gradient is the residual Newton
/// drives to zero.
pub trait Objective {
    /// Number of unknowns.
    fn dim(&self) -> usize;
    /// Merit value at `x` (J for lamina's integrators); `Err` or a non-finite value means
    /// `x` is not admissible. Used for the line search's shortened trials.
    fn value(&mut self, x: &[f64]) -> Result<f64, EvalError>;
    /// Merit value at `x`, its gradient (the residual, written into `grad`) and its Hessian
    /// (available from [`Objective::hessian`] afterwards).
    fn evaluate(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, EvalError>;
    /// Merit value and gradient at `x` only, leaving [`Objective::hessian`] as it is (used
    /// when the caller knows it already holds the Hessian at `x`, [`Start::HessianCurrent`]).
    /// The default evaluates the Hessian too.
    fn evaluate_gradient(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, EvalError> {
        self.evaluate(x, grad)
    }
    /// As [`Objective::evaluate`], with the Hessian's per-element blocks (the stencils'
    /// local Hessians) projected onto the positive semi-definite matrices before they are
    /// summed; merit and gradient are those of [`Objective::evaluate`]. Newton's fallback
    /// for an indefinite Hessian ([`Indefinite::ProjectThenShift`]). `Ok(None)` (the
    /// default): the objective has no such form.
    fn evaluate_projected(&mut self, _x: &[f64], _grad: &mut [f64]) -> Result<Option<f64>, EvalError> {
        Ok(None)
    }
    /// The Hessian of the last [`Objective::evaluate`]: lower triangle, the same sparsity
    /// pattern on every call.
    fn hessian(&self) -> &SparseColMat<usize, f64>;
    /// Magnitude (max norm, units of the residual) of the largest force balanced in the
    /// residual at the last evaluation; the `relative` criterion's scale.
    fn force_scale(&self) -> f64;
    /// The length scale (units of `x`) of the step criterion and the singular-step test.
    fn length_scale(&self) -> f64;
    /// Magnitude of the merit's parts at the last evaluation (same units as the merit), the
    /// scale of its round-off (default 0: the trapezoidal acceptance is then off).
    fn value_scale(&self) -> f64 {
        0.0
    }
    /// The time step (s) of a dynamic step's objective (`None`: static), for the `dismech`
    /// criterion's update test.
    fn time_step(&self) -> Option<f64> {
        None
    }
    /// The largest fraction `s` in (0, 1] of the update `dx` from `x` that the objective
    /// admits (e.g. what keeps every barrier's argument positive, from a continuous
    /// collision query); Newton shortens its update to `s dx` before the line search (and
    /// before the update-after-test criteria apply it). Default 1.
    fn step_limit(&mut self, _x: &[f64], _dx: &[f64]) -> f64 {
        1.0
    }
}

/// What a Newton solve may assume at its initial guess.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Start {
    /// Nothing: evaluate merit, gradient and Hessian at the guess.
    #[default]
    Cold,
    /// The objective's [`Objective::hessian`] already holds the Hessian at the guess (e.g.
    /// the guess is the previous solve's solution, [`NewtonReport::hessian_at_solution`],
    /// and the Hessian does not depend on what changed since): the first evaluation is
    /// gradient-only. A stale Hessian would slow convergence, never change the solution:
    /// the residual is always evaluated afresh.
    HessianCurrent,
    /// The linear solver's last factorization is of (nearly) the Hessian at the guess, e.g.
    /// the guess is a `seed` solve's solution, one small update past the iterate whose Hessian
    /// was factored ([`NewtonReport::factorization_at_solution`]): the first evaluation is
    /// gradient-only and the first update reuses that factorization (one modified-Newton
    /// update). Falls back to [`Start::Cold`] if there is no factorization of this size.
    FactorizationCurrent,
}

/// How a solve was judged converged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ConvergedBy {
    /// The residual test held.
    #[default]
    Residual,
    /// A full Newton update was below `step_tol x L`.
    Step,
    /// `dismech`: the update divided by `dt` was below `dtol`.
    Update,
}

/// Statistics of one Newton solve (or, summed, of several).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NewtonReport {
    /// Newton updates taken (linear solves).
    pub iterations: usize,
    /// Residual at each evaluation, in the criterion's norm (N): `sum |f|` for `seed`,
    /// `max |f|` for `relative`. The last entry is the final residual (for `seed`, the
    /// residual before the last update, as the seed checks it).
    pub residuals: Vec<f64>,
    /// The force scale (N) at the final evaluation.
    pub force_scale: f64,
    /// The largest per-row round-off floor of the residual (N) at the final evaluation:
    /// `max_i F_eps,i`, `F_eps,i = eps x max(|x|_inf, L) x sum_j |H_ij|`, the bound on row
    /// `i` of the residual of a solution rounded to machine precision (see
    /// [`Criterion::Relative`]). The `relative` criterion accepts a residual `|f_i|` below
    /// its own row's floor, not below this maximum.
    pub force_floor: f64,
    /// The `relative` criterion held only through the round-off floor: some free row's
    /// residual `|f_i|` was above `max(tol, rtol x F)` and accepted because it was within its
    /// floor `F_eps,i`, so the solution is as exact as round-off allows but not to the
    /// requested tolerance. False when the tolerance itself was met, for the step test and
    /// for the `seed` / `sum` criteria (summed reports: true if it held for any of them).
    pub floor_decided: bool,
    /// Line-search step halvings.
    pub line_search_cuts: usize,
    /// Updates shortened by the objective's step limit ([`Objective::step_limit`]).
    pub limited_steps: usize,
    /// Updates longer than `max_step x L` along a direction of nonzero stiffness, cut to that
    /// length before the step limit and the line search (see [`NewtonFailure::SingularStep`]).
    pub long_steps: usize,
    /// Symbolic analyses of the linear solver: the first solve's, and one per change of the
    /// Hessian's sparsity pattern (terms with changing stencils, e.g. self-contact).
    pub symbolic_analyses: usize,
    /// Shifted refactorizations (non-positive-definite Hessians).
    pub factorization_fallbacks: usize,
    /// Hessians re-evaluated with PSD-projected stencil blocks after a failed factorization
    /// ([`Indefinite::ProjectThenShift`]).
    pub projection_fallbacks: usize,
    /// Updates that reused an earlier factorization (`reuse_factorization`, or a
    /// [`Start::FactorizationCurrent`] start).
    pub reused_factorizations: usize,
    /// Which test was met.
    pub converged_by: ConvergedBy,
    /// The objective's Hessian (after a successful solve) is the one at the returned
    /// solution: true when the solve ended at an evaluated iterate (`relative`, `sum`), false
    /// for `seed`, which applies one more update. A next solve from that solution with an
    /// unchanged Hessian can then start with [`Start::HessianCurrent`].
    pub hessian_at_solution: bool,
    /// The linear solver's last factorization is of the Hessian at (`seed`: one update before)
    /// the returned solution; a next solve from there can start with
    /// [`Start::FactorizationCurrent`].
    pub factorization_at_solution: bool,
    /// Watchdog restarts: relaxed full steps that did not pay off and were undone.
    pub watchdog_restarts: usize,
    /// Gradient-only evaluations ([`Start::HessianCurrent`], [`Start::FactorizationCurrent`]).
    pub gradient_only_evaluations: usize,
    /// Time in objective evaluation (energy, gradient, Hessian assembly, line-search values).
    pub time_assembly: Duration,
    /// Time in numeric (and the first symbolic) factorization.
    pub time_factorization: Duration,
    /// Time in triangular solves.
    pub time_solve: Duration,
}

impl NewtonReport {
    /// Add the counts and times of `other` (residuals appended).
    pub fn absorb(&mut self, other: &NewtonReport) {
        self.iterations += other.iterations;
        self.residuals.extend_from_slice(&other.residuals);
        self.force_scale = other.force_scale;
        self.force_floor = other.force_floor;
        self.floor_decided |= other.floor_decided;
        self.line_search_cuts += other.line_search_cuts;
        self.limited_steps += other.limited_steps;
        self.long_steps += other.long_steps;
        self.symbolic_analyses += other.symbolic_analyses;
        self.factorization_fallbacks += other.factorization_fallbacks;
        self.projection_fallbacks += other.projection_fallbacks;
        self.reused_factorizations += other.reused_factorizations;
        self.converged_by = other.converged_by;
        self.hessian_at_solution = other.hessian_at_solution;
        self.factorization_at_solution = other.factorization_at_solution;
        self.gradient_only_evaluations += other.gradient_only_evaluations;
        self.watchdog_restarts += other.watchdog_restarts;
        self.time_assembly += other.time_assembly;
        self.time_factorization += other.time_factorization;
        self.time_solve += other.time_solve;
    }

    /// The final residual (N), or NaN if none was computed.
    pub fn final_residual(&self) -> f64 {
        self.residuals.last().copied().unwrap_or(f64::NAN)
    }
}

/// Why Newton failed.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum NewtonFailure {
    /// The iteration limit was reached.
    #[error("no convergence in {0} iterations")]
    MaxIterations(usize),
    /// No step length gave sufficient decrease of the merit.
    #[error("line search failed after {0} step halvings (the Newton direction does not decrease the merit)")]
    LineSearch(usize),
    /// The linear system could not be solved.
    #[error("{0}")]
    Linear(#[from] LinearError),
    /// The Hessian was not positive definite, even after the fallbacks.
    #[error("{source}{}", if *.projected {
        "; also with every stencil's Hessian projected onto positive semi-definite matrices, so the system itself is singular"
    } else {
        "; if the energy's Hessian is indefinite (a strongly bent or compressed thin sheet), to try: newton.indefinite = \"project_then_shift\" or terms.K.hessian = \"projected\" (each stencil's Hessian made positive semi-definite; K the term's index)"
    })]
    Indefinite {
        /// The factorization's failure.
        source: LinearError,
        /// Whether the Hessian had been re-evaluated with projected stencil blocks.
        projected: bool,
    },
    /// The Newton update was longer than `max_step x L` and the system matrix has no
    /// stiffness along it: its curvature `d.H d / d.d` is within round-off of 0 (or, after a
    /// diagonal shift `mu`, below `1e-2 mu`: the shift, not the matrix, held the update). The
    /// system is singular, a load drives a motion that nothing resists. (A long update along
    /// a stiff direction is cut to `max_step x L` instead, [`NewtonReport::long_steps`].)
    #[error(
        "the system is singular: the Newton update of length {step:e} (over max_step x model size = {limit:e}) lies along a direction the system matrix does not resist (curvature {curvature:e}, below {noise:e}: round-off or 1e-2 of the diagonal shift), so a load drives a free motion: missing boundary conditions (fix nodes, [[boundary.fix]]) or a support (a tether term, mass in a dynamic run)?"
    )]
    SingularStep {
        /// Max-norm of the update (units of the unknowns, m).
        step: f64,
        /// The limit `max_step x L`.
        limit: f64,
        /// The curvature `d.H d / d.d` of the system matrix along the update (N/m).
        curvature: f64,
        /// The bound it is compared with: its round-off, `1e3 x eps x max_i sum_j |H_ij|`, or
        /// `1e-2` of the diagonal shift if larger (N/m).
        noise: f64,
    },
    /// The objective could not be evaluated at an accepted iterate.
    #[error("evaluation failed: {0}")]
    Eval(#[from] EvalError),
    /// The linear solve produced a non-finite update.
    #[error("the Newton update is not finite")]
    NonFiniteStep,
}

/// A failed Newton solve, with its history.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[error("Newton failed after {iterations} iterations: {failure}; residual {residual:e} N (force scale {force_scale:e} N, round-off floor {:e} N), history [{}]", .report.force_floor, fmt_history(.history))]
pub struct NewtonError {
    /// What went wrong.
    pub failure: NewtonFailure,
    /// Updates taken.
    pub iterations: usize,
    /// Last residual (criterion norm, N).
    pub residual: f64,
    /// The force scale at the last evaluation (N).
    pub force_scale: f64,
    /// Residual history (criterion norm, N).
    pub history: Vec<f64>,
    /// Statistics up to the failure.
    pub report: Box<NewtonReport>,
}

/// Within this factor of its round-off floor a row's residual carries no information; when
/// every row is there, the Newton update is itself of round-off size (`|d_i| ~ |f_i| /
/// |H_ii|`) and so is the merit change: the line search is skipped.
const NOISE_REGIME: f64 = 1e3;

/// A long update from a shifted solve `(H + mu I) d = -g` whose curvature `d.H d / d.d` is
/// below this fraction of `mu` lies where the shift, not `H`, balances the load: singular.
/// (An indefinite `H` that needed the shift has curvature ~ its negative eigenvalue along
/// the update, at least `mu / shift_growth` in size.)
const SHIFT_FRACTION: f64 = 1e-2;

/// The per-row round-off floors (N) of the residual: `floors[i] = eps x size x sum_j |H_ij|`
/// for the lower-triangular `h` (an off-diagonal entry counts in its row and its column), the
/// bound on `|sum_j H_ij dx_j|` when every unknown is rounded, `|dx_j| <= eps x size` (size:
/// the coordinate magnitude, m). Entries outside `floors` are ignored.
fn row_floors(h: &SparseColMat<usize, f64>, size: f64, floors: &mut [f64]) {
    floors.fill(0.0);
    let sym = h.symbolic();
    let (ptr, rows, vals) = (sym.col_ptr(), sym.row_idx(), h.val());
    let n = floors.len();
    for c in 0..h.ncols() {
        // Column c's off-diagonal entries also count in row c: summed here, added once.
        let mut column = 0.0;
        for k in ptr[c]..ptr[c + 1] {
            let (r, v) = (rows[k], vals[k].abs());
            if r < n {
                floors[r] += v;
            }
            if r != c {
                column += v;
            }
        }
        if c < n {
            floors[c] += column;
        }
    }
    let unit = f64::EPSILON * size;
    for f in floors.iter_mut() {
        *f *= unit;
    }
}

/// How the residual `g` compares with the tolerance `target` (N) and the per-row floors:
/// (every row within `max(target, floor_i)`, some row above `target`, every row within
/// `NOISE_REGIME x floor_i`). A NaN row is within nothing.
fn judge_rows(g: &[f64], floors: &[f64], target: f64) -> (bool, bool, bool) {
    let (mut converged, mut above_target, mut noise) = (true, false, true);
    for (g, &f) in g.iter().zip(floors) {
        let a = g.abs();
        converged &= a <= target.max(f);
        above_target |= a > target || a.is_nan();
        noise &= a <= NOISE_REGIME * f;
    }
    (converged, above_target, noise)
}

fn fmt_history(h: &[f64]) -> String {
    h.iter().map(|r| format!("{r:.3e}")).collect::<Vec<_>>().join(", ")
}

/// Newton's method; keeps the linear solver's symbolic analysis between solves, so use one
/// `Newton` per simulation.
#[derive(Debug)]
pub struct Newton {
    /// The settings.
    pub settings: NewtonSettings,
    linear: LinearSolver,
    grad: Vec<f64>,
    dir: Vec<f64>,
    trial: Vec<f64>,
    trial_grad: Vec<f64>,
    /// The per-row round-off floors at the current iterate (N).
    floors: Vec<f64>,
    /// The watchdog's saved iterate and direction.
    saved_x: Vec<f64>,
    saved_dir: Vec<f64>,
}

/// An active watchdog: the merit and slope at the saved iterate, iterations left.
#[derive(Clone, Copy, Debug)]
struct Watch {
    phi: f64,
    slope: f64,
    left: usize,
}

impl Newton {
    /// A solver with `settings` (validate them first with [`NewtonSettings::validate`]).
    pub fn new(settings: NewtonSettings) -> Self {
        let mut linear = LinearSolver::new();
        linear.set_kind(settings.linear_solver);
        linear.set_ordering(settings.ordering);
        Self {
            settings,
            linear,
            grad: Vec::new(),
            dir: Vec::new(),
            trial: Vec::new(),
            trial_grad: Vec::new(),
            floors: Vec::new(),
            saved_x: Vec::new(),
            saved_dir: Vec::new(),
        }
    }

    /// The factorization in use ([`LinearSolver::kind_in_use`]), `None` before the first solve.
    pub fn linear_kind(&self) -> Option<super::FactorKind> {
        self.linear.kind_in_use()
    }

    /// Whether the band factorization in use is split in two halves ([`super::band`]).
    pub fn band_is_split(&self) -> bool {
        self.linear.band_is_split()
    }

    /// Factorize on two threads where possible ([`LinearSolver::set_parallel`]).
    pub fn set_parallel_factorization(&mut self, parallel: bool) {
        self.linear.set_parallel(parallel);
    }

    /// The curvature `d.H d / d.d` of the lower-triangle-stored symmetric `h` along the update
    /// `self.dir`, and its round-off bound `NOISE_REGIME x eps x max_i sum_j |H_ij|`: a
    /// computed `H d` carries an error up to `eps sum_j |H_ij| |d|_inf` per row, so a
    /// curvature within that bound is indistinguishable from 0 (a null direction of `H`, as a
    /// free rigid motion of an unsupported structure). Uses `self.trial` as scratch.
    fn curvature_along_dir(&mut self, h: &SparseColMat<usize, f64>) -> (f64, f64) {
        let hd = &mut self.trial;
        hd.iter_mut().for_each(|v| *v = 0.0);
        let sym = h.symbolic();
        let (ptr, rows, vals) = (sym.col_ptr(), sym.row_idx(), h.val());
        let n = self.dir.len().min(h.ncols());
        let mut row_sum = vec![0.0f64; n];
        for c in 0..n {
            for k in ptr[c]..ptr[c + 1] {
                let (r, v) = (rows[k], vals[k]);
                if r >= n {
                    continue;
                }
                hd[r] += v * self.dir[c];
                row_sum[r] += v.abs();
                if r != c {
                    hd[c] += v * self.dir[r];
                    row_sum[c] += v.abs();
                }
            }
        }
        let dd: f64 = self.dir.iter().map(|d| d * d).sum();
        let dhd: f64 = self.dir.iter().zip(hd.iter()).map(|(d, v)| d * v).sum();
        let noise = NOISE_REGIME * f64::EPSILON * row_sum.iter().fold(0.0f64, |m, &v| m.max(v));
        (dhd / dd, noise)
    }

    /// Solve `grad phi(x) = 0` from the initial guess `x` (overwritten by the solution). On
    /// failure `x` holds the last accepted iterate; callers must not use it as a solution.
    pub fn solve<O: Objective>(&mut self, obj: &mut O, x: &mut [f64]) -> Result<NewtonReport, NewtonError> {
        self.solve_from(obj, x, Start::Cold)
    }

    /// As [`Newton::solve`], with what may be assumed at the guess (see [`Start`]).
    pub fn solve_from<O: Objective>(
        &mut self,
        obj: &mut O,
        x: &mut [f64],
        start: Start,
    ) -> Result<NewtonReport, NewtonError> {
        let s = self.settings;
        let n = obj.dim();
        self.grad.resize(n, 0.0);
        self.dir.resize(n, 0.0);
        self.trial.resize(n, 0.0);
        self.floors.resize(n, 0.0);
        let mut report = NewtonReport::default();
        let length = obj.length_scale();
        let mut last_full_step: Option<f64> = None;
        let fail = |failure: NewtonFailure, report: &NewtonReport| NewtonError {
            failure,
            iterations: report.iterations,
            residual: report.final_residual(),
            force_scale: report.force_scale,
            history: report.residuals.clone(),
            report: Box::new(report.clone()),
        };
        self.trial_grad.resize(n, 0.0);
        // The merit at `x` when the line search's full-step trial was evaluated with
        // derivatives and accepted: `self.grad` and the objective's Hessian are then at `x`.
        let mut pending: Option<f64> = None;
        let start =
            if start == Start::FactorizationCurrent && !self.linear.can_resolve(n) { Start::Cold } else { start };
        let mut gradient_only = start != Start::Cold;
        let mut watch: Option<Watch> = None;
        let mut carried_factorization = start == Start::FactorizationCurrent;
        loop {
            let phi = match pending.take() {
                Some(p) => Ok(p),
                None if gradient_only => {
                    gradient_only = false;
                    report.gradient_only_evaluations += 1;
                    let t = Instant::now();
                    let phi = obj.evaluate_gradient(x, &mut self.grad);
                    report.time_assembly += t.elapsed();
                    phi
                }
                None => {
                    let t = Instant::now();
                    let phi = obj.evaluate(x, &mut self.grad);
                    report.time_assembly += t.elapsed();
                    phi
                }
            };
            let phi = match phi {
                Ok(p) if p.is_finite() => p,
                Ok(p) => return Err(fail(EvalError(format!("merit is {p}")).into(), &report)),
                Err(e) => return Err(fail(e.into(), &report)),
            };
            report.force_scale = obj.force_scale();
            let x_size = x.iter().fold(length, |m, v| m.max(v.abs()));
            row_floors(obj.hessian(), x_size, &mut self.floors);
            report.force_floor = self.floors.iter().fold(0.0f64, |m, &f| m.max(f));
            let (rows_converged, above_target, noise) =
                judge_rows(&self.grad, &self.floors, s.tol.max(s.rtol * report.force_scale));
            let (residual, converged_now) = match s.criterion {
                Criterion::SumThenUpdate | Criterion::Sum => {
                    let r: f64 = self.grad.iter().map(|g| g.abs()).sum();
                    (r, r < s.tol)
                }
                Criterion::Relative => (max_abs(self.grad.iter().copied()), rows_converged),
                Criterion::Dismech => {
                    let r = self.grad.iter().map(|g| g * g).sum::<f64>().sqrt();
                    let r0 = report.residuals.first().copied().unwrap_or(r);
                    (r, r < s.tol || r < s.ftol * r0)
                }
            };
            if !residual.is_finite() {
                return Err(fail(EvalError(format!("residual is {residual}")).into(), &report));
            }
            report.residuals.push(residual);
            if s.criterion == Criterion::Dismech && residual < s.min_force {
                report.converged_by = ConvergedBy::Residual;
                return Ok(report);
            }
            if !matches!(s.criterion, Criterion::SumThenUpdate | Criterion::Dismech) && converged_now {
                report.converged_by = ConvergedBy::Residual;
                report.floor_decided = s.criterion == Criterion::Relative && above_target;
                report.hessian_at_solution = true;
                return Ok(report);
            }
            if s.criterion == Criterion::Relative && last_full_step.is_some_and(|st| st <= s.step_tol * length) {
                report.converged_by = ConvergedBy::Step;
                report.hessian_at_solution = true;
                return Ok(report);
            }
            let update_after_test = matches!(s.criterion, Criterion::SumThenUpdate | Criterion::Dismech);
            if report.iterations >= s.max_iterations && !(update_after_test && converged_now) {
                return Err(fail(NewtonFailure::MaxIterations(report.iterations), &report));
            }
            // A watchdog whose relaxed steps did not pay off: back to the saved iterate and the
            // line search it skipped (from the half step; the full one was rejected there).
            let mut restart = None;
            if let Some(w) = watch.as_mut() {
                if phi <= w.phi + s.armijo * w.slope {
                    watch = None; // the relaxed steps paid off
                } else if w.left == 0 {
                    restart = watch.take();
                    report.watchdog_restarts += 1;
                } else {
                    w.left -= 1;
                }
            }
            let (phi, slope, step, mut alpha, mut cuts) = match restart {
                Some(w) => {
                    x.copy_from_slice(&self.saved_x);
                    self.dir.copy_from_slice(&self.saved_dir);
                    report.line_search_cuts += 1;
                    (w.phi, w.slope, f64::NAN, 0.5, 1)
                }
                None => {
                    // Newton direction: H d = -g.
                    for (d, g) in self.dir.iter_mut().zip(&self.grad) {
                        *d = -g;
                    }
                    let k = report.residuals.len();
                    let contracting = s.reuse_factorization > 0.0
                        && report.iterations > 0
                        && k >= 2
                        && report.residuals[k - 1] <= s.reuse_factorization * report.residuals[k - 2];
                    let carried = std::mem::take(&mut carried_factorization);
                    let reused = if contracting || carried { self.linear.resolve(&mut self.dir) } else { None };
                    let was_reused = reused.is_some();
                    if was_reused {
                        report.reused_factorizations += 1;
                    }
                    let project = s.indefinite == Indefinite::ProjectThenShift;
                    let mut projected = false;
                    let lin = match reused {
                        Some(l) => Ok(l),
                        None if project => match self.linear.solve(obj.hessian(), &mut self.dir, 0.0, 1.0, 0) {
                            Err(LinearError::NotPositiveDefinite { .. }) => {
                                // Re-evaluate at x with PSD stencil blocks, then shifts if need be.
                                let t = Instant::now();
                                let r = obj.evaluate_projected(x, &mut self.grad);
                                report.time_assembly += t.elapsed();
                                match r {
                                    Ok(Some(_)) => {
                                        projected = true;
                                        report.projection_fallbacks += 1;
                                    }
                                    Ok(None) => {}
                                    Err(e) => return Err(fail(e.into(), &report)),
                                }
                                for (d, g) in self.dir.iter_mut().zip(&self.grad) {
                                    *d = -g;
                                }
                                self.linear.solve(obj.hessian(), &mut self.dir, s.shift, s.shift_growth, s.max_shifts)
                            }
                            other => other,
                        },
                        None => self.linear.solve(obj.hessian(), &mut self.dir, s.shift, s.shift_growth, s.max_shifts),
                    };
                    let lin = match lin {
                        Ok(l) => l,
                        Err(source @ LinearError::NotPositiveDefinite { .. }) => {
                            return Err(fail(NewtonFailure::Indefinite { source, projected }, &report));
                        }
                        Err(e) => return Err(fail(e.into(), &report)),
                    };
                    report.factorization_fallbacks += lin.fallbacks;
                    report.symbolic_analyses += usize::from(lin.analyzed);
                    report.time_factorization += lin.factorization;
                    report.time_solve += lin.solve;
                    // Finite and not absurdly long before anything (a contact step limit's
                    // swept boxes) sees the update.
                    let full = max_abs(self.dir.iter().copied());
                    if !full.is_finite() {
                        return Err(fail(NewtonFailure::NonFiniteStep, &report));
                    }
                    // Singular: a long update along a direction the matrix does not resist.
                    let max_len = s.max_step * length;
                    if full > max_len {
                        let (curvature, noise) = self.curvature_along_dir(obj.hessian());
                        // With a diagonal shift mu, a null direction's weight g/mu swamps the
                        // others' g/lambda, and the curvature is ~ mu^2/lambda, not 0.
                        let noise = noise.max(SHIFT_FRACTION * lin.shift);
                        if !curvature.is_finite() || !noise.is_finite() || curvature.abs() <= noise {
                            return Err(fail(
                                NewtonFailure::SingularStep { step: full, limit: max_len, curvature, noise },
                                &report,
                            ));
                        }
                        // A long update the system resists (a far predictor, a large dt, a soft
                        // structure's linearized deflection): a line search from max_step x L.
                        let scale = max_len / full;
                        self.dir.iter_mut().for_each(|d| *d *= scale);
                        report.long_steps += 1;
                    }
                    let limit = obj.step_limit(x, &self.dir);
                    if !(limit > 0.0 && limit <= 1.0) {
                        return Err(fail(
                            EvalError(format!("step limit {limit} of the update: expected a fraction in (0, 1]"))
                                .into(),
                            &report,
                        ));
                    }
                    if limit < 1.0 {
                        self.dir.iter_mut().for_each(|d| *d *= limit);
                        report.limited_steps += 1;
                    }
                    let step = max_abs(self.dir.iter().copied());
                    report.iterations += 1;
                    let small_update =
                        s.criterion == Criterion::Dismech && obj.time_step().is_some_and(|dt| step / dt < s.dtol);
                    if update_after_test && (converged_now || small_update) {
                        // The seed (and DisMech) apply the update computed from the residual
                        // they checked.
                        for (xi, d) in x.iter_mut().zip(&self.dir) {
                            *xi += d;
                        }
                        report.converged_by = if converged_now { ConvergedBy::Residual } else { ConvergedBy::Update };
                        // Only the seed's warm start continues from this factorization
                        // (DisMech's rule starts every step afresh).
                        report.factorization_at_solution = !was_reused && s.criterion == Criterion::SumThenUpdate;
                        return Ok(report);
                    }
                    let slope: f64 = self.grad.iter().zip(&self.dir).map(|(g, d)| g * d).sum();
                    (phi, slope, step, 1.0, 0)
                }
            };
            let value_scale = obj.value_scale();
            loop {
                for ((t, xi), d) in self.trial.iter_mut().zip(x.iter()).zip(&self.dir) {
                    *t = xi + alpha * d;
                }
                if !s.line_search || noise {
                    break;
                }
                // The full step is usually accepted, so it is evaluated with derivatives
                // (the next iteration's assembly, and the trapezoidal test's gradient);
                // shorter trials need the merit only.
                let t = Instant::now();
                let (trial_phi, trial_ok) = if cuts == 0 {
                    match obj.evaluate(&self.trial, &mut self.trial_grad) {
                        Ok(p) => (p, true),
                        Err(_) => (f64::INFINITY, false),
                    }
                } else {
                    (obj.value(&self.trial).unwrap_or(f64::INFINITY), false)
                };
                report.time_assembly += t.elapsed();
                let trial_phi = if trial_phi.is_nan() { f64::INFINITY } else { trial_phi };
                if trial_phi <= phi + s.armijo * alpha * slope {
                    if trial_ok {
                        pending = Some(trial_phi);
                    }
                    break;
                }
                if trial_ok && trial_phi.is_finite() && trial_phi - phi <= 1e-6 * value_scale {
                    let end_slope: f64 = self.trial_grad.iter().zip(&self.dir).map(|(g, d)| g * d).sum();
                    if 0.5 * (slope + end_slope) <= s.armijo * slope {
                        pending = Some(trial_phi);
                        break;
                    }
                }
                // Watchdog: take the full step anyway, remembering where we were; the next
                // `watchdog` iterations must bring the merit below this point's Armijo bound.
                if trial_ok && trial_phi.is_finite() && (watch.is_some() || s.watchdog > 0) {
                    if watch.is_none() {
                        self.saved_x.clear();
                        self.saved_x.extend_from_slice(x);
                        self.saved_dir.clear();
                        self.saved_dir.extend_from_slice(&self.dir);
                        watch = Some(Watch { phi, slope, left: s.watchdog });
                    }
                    pending = Some(trial_phi);
                    break;
                }
                cuts += 1;
                report.line_search_cuts += 1;
                if cuts > s.max_line_search_cuts {
                    return Err(fail(NewtonFailure::LineSearch(cuts - 1), &report));
                }
                alpha *= 0.5;
            }
            x.copy_from_slice(&self.trial);
            if pending.is_some() {
                std::mem::swap(&mut self.grad, &mut self.trial_grad);
            }
            last_full_step = if cuts == 0 { Some(step) } else { None };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::{SparseColMat, SymbolicSparseColMat};

    /// The floors are eps x size x the absolute row sums of the symmetric matrix whose lower
    /// triangle is stored (by hand: rows 2 + 1, 1 + 3 + 4, 4 + 5), and rows beyond `floors` are
    /// ignored (a floor vector shorter than the matrix).
    #[test]
    fn row_floors_are_absolute_row_sums_of_the_symmetric_matrix() {
        use faer::sparse::Triplet;
        let t = [
            Triplet::new(0, 0, 2.0),
            Triplet::new(1, 0, -1.0),
            Triplet::new(1, 1, 3.0),
            Triplet::new(2, 1, 4.0),
            Triplet::new(2, 2, -5.0),
        ];
        let h = SparseColMat::<usize, f64>::try_new_from_triplets(3, 3, &t).unwrap();
        let mut floors = vec![f64::NAN; 3];
        row_floors(&h, 2.0, &mut floors);
        let unit = 2.0 * f64::EPSILON;
        assert_eq!(floors, vec![3.0 * unit, 8.0 * unit, 9.0 * unit]);
        let mut short = vec![0.0; 2];
        row_floors(&h, 2.0, &mut short);
        assert_eq!(short, vec![3.0 * unit, 8.0 * unit]);
    }

    /// A separable objective `phi(x) = sum_i k_i p(x_i - c_i)` with `p` giving (value, first,
    /// second derivative) of one coordinate and stiffness weights `k_i` (default 1).
    struct Separable {
        c: Vec<f64>,
        k: Vec<f64>,
        p: fn(f64) -> (f64, f64, f64),
        h: SparseColMat<usize, f64>,
    }
    impl Separable {
        fn new(c: Vec<f64>, p: fn(f64) -> (f64, f64, f64)) -> Self {
            let k = vec![1.0; c.len()];
            Self::weighted(c, k, p)
        }
        fn weighted(c: Vec<f64>, k: Vec<f64>, p: fn(f64) -> (f64, f64, f64)) -> Self {
            let n = c.len();
            let sym = SymbolicSparseColMat::new_checked(n, n, (0..=n).collect(), None, (0..n).collect());
            Self { c, k, p, h: SparseColMat::new(sym, vec![0.0; n]) }
        }
    }
    impl Objective for Separable {
        fn dim(&self) -> usize {
            self.c.len()
        }
        fn value(&mut self, x: &[f64]) -> Result<f64, EvalError> {
            Ok(x.iter().zip(&self.c).zip(&self.k).map(|((x, c), k)| k * (self.p)(x - c).0).sum())
        }
        fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalError> {
            for i in 0..x.len() {
                let (_, d1, d2) = (self.p)(x[i] - self.c[i]);
                g[i] = self.k[i] * d1;
                self.h.val_mut()[i] = self.k[i] * d2;
            }
            self.value(x)
        }
        fn hessian(&self) -> &SparseColMat<usize, f64> {
            &self.h
        }
        fn force_scale(&self) -> f64 {
            1.0
        }
        fn length_scale(&self) -> f64 {
            1.0
        }
    }

    /// `phi(x) = (x - 2)^2/2 - mu ln(1 - x)` (mu = 0.1), admissible for x < 1 only, from
    /// x = 0: the full Newton update (to x = 1.9/1.1 = 1.73, beyond the wall) would leave the
    /// domain; with a step limit of 0.9 of the distance to the wall (a continuous collision
    /// query's conservative fraction) no trial point ever leaves it, and Newton converges to
    /// the root of (x - 2)(1 - x) + mu = 0, x = (3 - sqrt(1.4))/2, to 1e-12, for every criterion.
    #[test]
    fn the_step_limit_keeps_every_trial_admissible() {
        struct Walled {
            inner: Separable,
            worst: f64,
        }
        impl Objective for Walled {
            fn dim(&self) -> usize {
                1
            }
            fn value(&mut self, x: &[f64]) -> Result<f64, EvalError> {
                self.worst = self.worst.max(x[0]);
                self.inner.value(x)
            }
            fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalError> {
                self.worst = self.worst.max(x[0]);
                self.inner.evaluate(x, g)
            }
            fn hessian(&self) -> &SparseColMat<usize, f64> {
                self.inner.hessian()
            }
            fn force_scale(&self) -> f64 {
                1.0
            }
            fn length_scale(&self) -> f64 {
                1.0
            }
            fn step_limit(&mut self, x: &[f64], dx: &[f64]) -> f64 {
                if x[0] + dx[0] < 1.0 { 1.0 } else { 0.9 * (1.0 - x[0]) / dx[0] }
            }
        }
        const BARRIER: fn(f64) -> (f64, f64, f64) = |x| {
            let mu = 0.1;
            (0.5 * (x - 2.0).powi(2) - mu * (1.0 - x).ln(), x - 2.0 + mu / (1.0 - x), 1.0 + mu / (1.0 - x).powi(2))
        };
        let root = (3.0 - 1.4f64.sqrt()) / 2.0;
        for settings in [
            NewtonSettings { rtol: 1e-13, ..Default::default() },
            NewtonSettings { criterion: Criterion::Sum, tol: 1e-13, line_search: false, ..Default::default() },
        ] {
            let mut obj = Walled { inner: Separable::new(vec![0.0], BARRIER), worst: f64::NEG_INFINITY };
            let mut x = vec![0.0];
            let r = Newton::new(settings).solve(&mut obj, &mut x).unwrap();
            assert!((x[0] - root).abs() < 1e-12, "x = {}, root {root}: {r:?}", x[0]);
            assert!(obj.worst < 1.0 && r.limited_steps >= 1, "worst trial {}: {r:?}", obj.worst);
        }
    }

    /// Issue 21 item 5: phi = (x - 3000)^2 / 2 (1 N/m, L = 1 m, max_step 1e3): the Newton
    /// update 3000 m is longer than max_step x L but the system resists it (curvature 1 N/m):
    /// before, "singular" at once; now it is cut to 1000 m twice (Armijo holds) and the third
    /// update, 1000 m, is the exact remainder: x = 3000 exactly, 3 updates, 2 cut.
    #[test]
    fn a_long_update_the_system_resists_is_cut_not_singular() {
        let mut obj = Separable::new(vec![3000.0], |y| (0.5 * y * y, y, 1.0));
        let mut x = vec![0.0];
        let r = Newton::new(NewtonSettings::default()).solve(&mut obj, &mut x).unwrap();
        assert_eq!((x[0], r.iterations, r.long_steps, r.line_search_cuts), (3000.0, 3, 2, 0), "{r:?}");
    }

    /// A load along a direction without stiffness (phi = x_0^2 / 2 - x_1: H = diag(1, 0)):
    /// Cholesky fails at the zero pivot, the shift 1e-8 N/m gives x_1 += 1e8 m along a
    /// direction of curvature 0: singular, named with the supports; the step limit never
    /// sees that update.
    #[test]
    fn a_load_nothing_resists_is_singular_before_the_step_limit() {
        /// (x_0 - 1/2)^2 / 2 (k = 1) + 0 x_1^2 (k = 0), loaded by -x_1.
        struct Loaded {
            inner: Separable,
            limited: usize,
        }
        impl Objective for Loaded {
            fn dim(&self) -> usize {
                2
            }
            fn value(&mut self, x: &[f64]) -> Result<f64, EvalError> {
                Ok(self.inner.value(x)? - x[1])
            }
            fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalError> {
                let v = self.inner.evaluate(x, g)?;
                g[1] -= 1.0;
                Ok(v - x[1])
            }
            fn hessian(&self) -> &SparseColMat<usize, f64> {
                self.inner.hessian()
            }
            fn force_scale(&self) -> f64 {
                1.0
            }
            fn length_scale(&self) -> f64 {
                1.0
            }
            fn step_limit(&mut self, _x: &[f64], _dx: &[f64]) -> f64 {
                self.limited += 1;
                1.0
            }
        }
        let inner = Separable::weighted(vec![0.5, 0.0], vec![1.0, 0.0], |y| (0.5 * y * y, y, 1.0));
        let mut obj = Loaded { inner, limited: 0 };
        let mut x = vec![0.0, 0.0];
        let e = Newton::new(NewtonSettings::default()).solve(&mut obj, &mut x).unwrap_err();
        match e.failure {
            NewtonFailure::SingularStep { step, curvature, .. } => {
                assert!((step / 1e8 - 1.0).abs() < 1e-6 && curvature.abs() < 1e-15, "{e}");
            }
            _ => panic!("{e}"),
        }
        assert_eq!(obj.limited, 0, "the step limit saw the singular update");
        assert!(e.to_string().contains("missing boundary conditions"), "{e}");
    }

    /// Issue 21 item 6: an update with a NaN (here from 0 x inf in the solve: g_0 = 1e300 N on
    /// a 1e-300 N/m pivot) is a failure at once, before the step limit sees it (before, the
    /// step limit ran first, and a contact term's time-of-impact loop ran on NaN).
    #[test]
    fn a_non_finite_update_fails_before_the_step_limit() {
        struct Overflow {
            h: SparseColMat<usize, f64>,
            limited: usize,
        }
        impl Objective for Overflow {
            fn dim(&self) -> usize {
                2
            }
            fn value(&mut self, x: &[f64]) -> Result<f64, EvalError> {
                Ok(1e300 * x[0] + x[1] * x[1])
            }
            fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalError> {
                g[0] = 1e300;
                g[1] = 2.0 * x[1] + 1.0;
                self.value(x)
            }
            fn hessian(&self) -> &SparseColMat<usize, f64> {
                &self.h
            }
            fn force_scale(&self) -> f64 {
                1.0
            }
            fn length_scale(&self) -> f64 {
                1.0
            }
            fn step_limit(&mut self, _x: &[f64], _dx: &[f64]) -> f64 {
                self.limited += 1;
                1.0
            }
        }
        use faer::sparse::Triplet;
        let t = [Triplet::new(0, 0, 1e-300), Triplet::new(1, 0, 0.0), Triplet::new(1, 1, 2.0)];
        let h = SparseColMat::<usize, f64>::try_new_from_triplets(2, 2, &t).unwrap();
        let mut obj = Overflow { h, limited: 0 };
        let mut x = vec![0.0, 0.0];
        let e = Newton::new(NewtonSettings::default()).solve(&mut obj, &mut x).unwrap_err();
        assert_eq!(e.failure, NewtonFailure::NonFiniteStep, "{e}");
        assert_eq!((obj.limited, e.iterations), (0, 0), "{e}");
    }

    /// phi(x) = sum_i (cosh(x_i - c_i) - 1): convex, Newton converges quadratically; a full
    /// step from far away overshoots, exercising the line search.
    fn cosh(c: Vec<f64>) -> Separable {
        Separable::new(c, COSH)
    }
    const COSH: fn(f64) -> (f64, f64, f64) = |y| (y.cosh() - 1.0, y.sinh(), y.cosh());

    /// One stiff row (k = 1e14 N/m, at its solution) beside a soft one (k = 1 N/m, 1 m off):
    /// the stiff row's round-off floor, eps x 1 m x 1e14 N/m = 2.2e-2 N, must not accept the
    /// soft row's residual. Newton on cosh from y = 1: y = 0.238, 4.43e-3, 2.9e-8, ~1e-23. The
    /// old global floor (eps x max_i |H_ii| x size for every row) stopped at y = 4.43e-3 m
    /// (residual 4.43e-3 N < 2.2e-2 N); per row, the soft row's floor is eps x 1 m x 1 N/m
    /// = 2.2e-16 N, so Newton goes on until |f| <= rtol x F = 1e-12 N, i.e. |y| <= 1e-12 m.
    #[test]
    fn a_stiff_row_does_not_loosen_the_test_of_a_soft_one() {
        let mut obj = Separable::weighted(vec![0.5, 0.25], vec![1e14, 1.0], COSH);
        let mut newton = Newton::new(NewtonSettings { rtol: 1e-12, step_tol: 0.0, ..Default::default() });
        let mut x = vec![0.5, 1.25];
        let r = newton.solve(&mut obj, &mut x).unwrap();
        assert_eq!(x[0], 0.5, "the stiff row starts and stays at its solution");
        assert!((x[1] - 0.25).abs() <= 1e-12, "soft row off its solution by {:e} m: {r:?}", x[1] - 0.25);
        // Converged by its own tolerance, not by a floor: y = 2.9e-8 m needed one more update.
        assert_eq!((r.converged_by, r.floor_decided, r.iterations), (ConvergedBy::Residual, false, 4), "{r:?}");
        // The reported floor is the stiff row's: eps x max(|x|_inf, L = 1 m) x 1e14 N/m.
        assert!((r.force_floor / (f64::EPSILON * 1e14) - 1.0).abs() < 1e-15, "floor {:e} N", r.force_floor);
    }

    /// `floor_decided`: phi = cosh(x) - 1 (1 N/m, L = 1 m, floor eps x 1 N = 2.2e-16 N) from
    /// x = 3.1e-6 m: one update lands at x = x0 - tanh(x0) ~ x0^3 / 3 = 9.9e-18 m, residual
    /// 9.9e-18 N. With rtol = 1e-8 the tolerance (1e-8 N) accepts it; with rtol = 1e-20 only
    /// the floor does (9.9e-18 N > 1e-20 N but <= 2.2e-16 N): the iterate is exact to within
    /// the rounding of a 1 m model, not to the requested 1e-20 N.
    #[test]
    fn floor_decided_is_set_only_when_the_floor_accepts_a_row() {
        let mut obj = cosh(vec![0.0]);
        for (rtol, floor_decided) in [(1e-8, false), (1e-20, true)] {
            let mut newton = Newton::new(NewtonSettings { rtol, step_tol: 0.0, ..Default::default() });
            let mut x = vec![3.1e-6];
            let r = newton.solve(&mut obj, &mut x).unwrap();
            let expected = 3.1e-6f64.powi(3) / 3.0;
            assert!((x[0] / expected - 1.0).abs() < 1e-3, "x = {:e} m, expected {expected:e} m", x[0]);
            assert_eq!((r.iterations, r.converged_by, r.floor_decided), (1, ConvergedBy::Residual, floor_decided));
            assert!((r.force_floor / f64::EPSILON - 1.0).abs() < 1e-15, "floor {:e} N", r.force_floor);
            assert!(r.final_residual() > 1e-20 && r.final_residual() <= r.force_floor, "{r:?}");
        }
        // The absolute criteria never set it: `sum` with tol = 1e-20 N takes a second update,
        // to x = 9.9e-18 - tanh(9.9e-18) = 0 exactly.
        let mut newton = Newton::new(NewtonSettings { criterion: Criterion::Sum, tol: 1e-20, ..Default::default() });
        let mut x = vec![3.1e-6];
        let r = newton.solve(&mut obj, &mut x).unwrap();
        assert_eq!((x[0], r.iterations, r.floor_decided), (0.0, 2, false), "{r:?}");
    }

    /// phi(x) = sum_i sqrt(1 + x_i^2): convex, but a full Newton step from |x| > 1 overshoots
    /// to a larger merit, and the next one further still.
    fn hyperbola() -> Separable {
        Separable::new(vec![0.0], |y| {
            let r = (1.0 + y * y).sqrt();
            (r, y / r, 1.0 / (r * r * r))
        })
    }

    /// From x = 2 the full step goes to -8 and the next to 520: the watchdog takes them, sees
    /// the merit grow, goes back to x = 2 and line-searches (x = -0.5), then converges to 0.
    #[test]
    fn watchdog_undoes_relaxed_steps_that_do_not_pay_off() {
        let mut obj = hyperbola();
        let mut results = Vec::new();
        for watchdog in [0, 1] {
            let mut newton = Newton::new(NewtonSettings { rtol: 1e-12, watchdog, ..Default::default() });
            let mut x = [2.0];
            let r = newton.solve(&mut obj, &mut x).unwrap();
            assert!(x[0].abs() < 1e-10, "watchdog {watchdog}: x = {}", x[0]);
            results.push(r);
        }
        assert_eq!((results[0].watchdog_restarts, results[1].watchdog_restarts), (0, 1));
        // Monotone: x = 2 -> -0.5 (one update, two cuts) -> ...; watchdog: 2 -> -8 -> 520 (two
        // relaxed updates), back to 2 and along the saved direction to -0.5 (two cuts, no new
        // solve), then the same iterates as the monotone solve: one update more in all.
        assert_eq!(results[1].iterations, results[0].iterations + 1, "{:?} vs {:?}", results[1], results[0]);
        assert_eq!(results[1].residuals[3..], results[0].residuals[1..]);
        assert_eq!(results[1].line_search_cuts, results[0].line_search_cuts);
    }

    /// A barrier: phi(y) = (1 + y) - ln(1 + y), minimum at y = 0, +infinity at y = -1 and NaN
    /// below (as a neo-Hookean membrane at a collapsed triangle). The Newton update is
    /// d = -y (1 + y): from y = 1 the full step lands on y = -1 (phi = +inf), from y = 3 on
    /// y = -9 (phi = NaN); both must be cut back (to y = 0 and y = -3 -> 0: alpha = 1/2,
    /// then 1/4), never accepted, with and without the watchdog.
    #[test]
    fn non_finite_trial_merits_are_rejected_by_the_line_search() {
        const BARRIER: fn(f64) -> (f64, f64, f64) =
            |y| (1.0 + y - (1.0 + y).ln(), 1.0 - 1.0 / (1.0 + y), (1.0 + y).powi(-2));
        for watchdog in [0, 2] {
            for (start, cuts) in [(1.0, 1), (3.0, 2)] {
                let mut obj = Separable::new(vec![0.0], BARRIER);
                let mut newton = Newton::new(NewtonSettings { rtol: 1e-12, watchdog, ..Default::default() });
                let mut x = [start];
                let r = newton.solve(&mut obj, &mut x).unwrap();
                assert!(x[0].abs() < 1e-10, "from {start}: x = {}", x[0]);
                assert!(r.residuals.iter().all(|g| g.is_finite()), "{r:?}");
                assert_eq!((r.line_search_cuts, r.watchdog_restarts), (cuts, 0), "from {start}: {r:?}");
            }
        }
    }

    #[test]
    fn converges_quadratically_and_line_searches_from_far() {
        let mut obj = cosh(vec![1.0, -2.0, 0.5]);
        let mut newton = Newton::new(NewtonSettings { rtol: 1e-14, step_tol: 0.0, ..Default::default() });
        let mut x = vec![0.0; 3];
        let r = newton.solve(&mut obj, &mut x).unwrap();
        for (x, c) in x.iter().zip(&obj.c) {
            assert!((x - c).abs() < 1e-13);
        }
        // Far start: the full step overshoots (sinh grows fast), so the line search cuts.
        let mut x = vec![8.0, 8.0, 8.0];
        let r2 = newton.solve(&mut obj, &mut x).unwrap();
        assert!(r2.line_search_cuts == 0 || r2.iterations > r.iterations);
        assert!((x[1] + 2.0).abs() < 1e-13);
        // Quadratic convergence: r_{k+1} / r_k^2 stays bounded (for cosh: -> 1/2 of the
        // cubic term, here ~ 1/3); check on the last two ratios.
        let res = &r.residuals;
        let k = res.len() - 1;
        let ratio = res[k - 1] / (res[k - 2] * res[k - 2]);
        assert!(ratio < 1.0, "residuals {res:?}");
    }

    #[test]
    fn seed_criterion_applies_the_last_update_and_reports_max_iterations() {
        let mut obj = cosh(vec![0.3]);
        let mut newton = Newton::new(NewtonSettings::seed(1e-6));
        let mut x = vec![0.0];
        let r = newton.solve(&mut obj, &mut x).unwrap();
        assert!(r.final_residual() < 1e-6);
        // The final update after the check makes x much better than the checked residual.
        assert!((x[0] - 0.3).abs() < 1e-12);
        let mut newton = Newton::new(NewtonSettings { max_iterations: 1, rtol: 1e-14, ..Default::default() });
        let mut x = vec![3.0];
        let e = newton.solve(&mut obj, &mut x).unwrap_err();
        assert_eq!(e.failure, NewtonFailure::MaxIterations(1));
        assert_eq!(e.history.len(), 2);
        assert!(e.to_string().contains("no convergence in 1 iterations"), "{e}");
    }

    #[test]
    fn reusing_the_factorization_converges_to_the_same_solution() {
        let mut obj = cosh(vec![0.4, -0.3, 0.2]);
        let settings = NewtonSettings { rtol: 1e-13, step_tol: 0.0, ..Default::default() };
        let mut exact = Newton::new(settings);
        let mut x_exact = vec![0.0; 3];
        let r_exact = exact.solve(&mut obj, &mut x_exact).unwrap();
        assert_eq!(r_exact.reused_factorizations, 0);
        let mut modified = Newton::new(NewtonSettings { reuse_factorization: 0.5, ..settings });
        let mut x = vec![0.0; 3];
        let r = modified.solve(&mut obj, &mut x).unwrap();
        // Chord iterations: some updates reuse the factorization, convergence is linear, so
        // more iterations, but the solution is the same to the tolerance (1e-13 in sinh).
        assert!(r.reused_factorizations >= 1, "{r:?}");
        assert!(r.iterations >= r_exact.iterations);
        for (a, b) in x.iter().zip(&x_exact) {
            assert!((a - b).abs() < 1e-12, "{x:?} vs {x_exact:?}");
        }
        // Out-of-range values are rejected by validation.
        assert!(NewtonSettings { reuse_factorization: 1.0, ..settings }.validate().is_err());
    }
}
