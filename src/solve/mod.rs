//! Nonlinear and linear solvers, independent of FEM: Newton's method on an [`Objective`]
//! (a scalar merit with gradient and sparse Hessian over `n` unknowns) with a backtracking
//! line search, and the sparse Cholesky solve with its fallback.
//!
//! The time integrators ([`crate::time`]) build the objectives; this module never sees
//! masses, meshes or energies.

pub mod band;
pub mod linear;
pub mod newton;
pub mod ordering;

pub use linear::{AUTO_BAND_FLOP_RATIO, AUTO_BAND_MAX_FLOPS, FactorKind, LinearError, LinearSolver};
pub use newton::{ConvergedBy, EvalError, Newton, NewtonError, NewtonFailure, NewtonReport, Objective, Start};
pub use ordering::Ordering;

/// The largest `|v|` over `values` (0 if there is none), NaN if any value is NaN: unlike
/// `fold(0.0, crate::solve::max_nan)`, which skips NaN (`f64::max(0.0, NaN) = 0.0`), a NaN entry is never
/// hidden, so a step or residual check on the result fails at once. Infinite entries give
/// infinity.
pub fn max_abs(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().fold(0.0f64, |m, v| max_nan(m, v.abs()))
}

/// `max(a, b)`, NaN if either is NaN (`f64::max` returns the other one): the fold function
/// for a maximum that must not hide a NaN, `iter.fold(0.0, max_nan)`.
#[inline]
pub fn max_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) }
}

/// `min(a, b)`, NaN if either is NaN (`f64::min` returns the other one): the fold function
/// for a step limit that must not hide a NaN, `iter.fold(1.0, min_nan)`.
#[inline]
pub fn min_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() { f64::NAN } else { a.min(b) }
}

/// What Newton does when the Hessian is not positive definite (scene key
/// `newton.indefinite`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Indefinite {
    /// Diagonal shifts only: `H + mu I` with growing `mu` (`shift`, `shift_growth`,
    /// `max_shifts`).
    Shift,
    /// First re-evaluate the Hessian with every element's (stencil's) block projected onto
    /// the positive semi-definite matrices ([`Objective::evaluate_projected`]) and
    /// factorize that; only if it still fails (or the objective has no projected form), the
    /// diagonal shifts. The default: the update is then a descent direction built from the
    /// curvature that is there, not from an arbitrary shift.
    #[default]
    ProjectThenShift,
}

use serde::{Deserialize, Serialize};

/// Which convergence test Newton uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// The seed's Algorithm 1 exactly: stop when `sum_i |f_i| < tol` (N, 1-norm of the
    /// free residual) at the current iterate; as in the seed, the Newton update computed from
    /// that residual is still applied before returning. Absolute, so `tol` must suit the
    /// problem's force scale. Scene value `seed` (the seed notes' rule).
    #[serde(rename = "seed")]
    SumThenUpdate,
    /// The seed's norm, checked where it matters: converged when `sum_i |f_i| < tol` (N,
    /// 1-norm of the free residual) at the iterate that is returned. Unlike `seed`, no update
    /// is computed after the test holds (one factorization fewer per solve) and the returned
    /// state is the one whose residual was measured. Absolute, like `seed`.
    Sum,
    /// The robust default: converged when `max_i |f_i| <= max(tol, rtol x F, F_eps)` with
    /// - the force scale `F` = the largest magnitude among the forces balanced in the
    ///   residual (external loads, inertia, elastic forces; [`Objective::force_scale`]),
    /// - the round-off floor `F_eps = eps x max_i |H_ii| x max(|x|_inf, L)`: the residual of
    ///   a solution rounded to machine precision, below which no iteration can go (for thin
    ///   sheets it is set by the membrane stiffness and grows like (L/h)^2 relative to the
    ///   bending forces), L = [`Objective::length_scale`] (the model size);
    ///
    /// or when a full (uncut) Newton update is below `step_tol x L`: near the solution the
    /// update estimates the error of the iterate, which is then exact to that relative
    /// precision.
    #[default]
    Relative,
    /// DisMech's rule (Py-DiSMech's default): at each iterate, with `r` the 2-norm of the free
    /// residual (N), no update is made if `r < min_force`; otherwise the Newton update is
    /// computed and always applied, and the solve ends when `r < tol`, or `r < ftol x r_0`
    /// (`r_0`: the step's first residual), or the update's largest component divided by the
    /// step's `dt` is below `dtol` (m/s; statics: that test is off). The returned state's own
    /// residual is not measured: accepted residuals can be far above `tol` (see README).
    /// Scene value `dismech`.
    Dismech,
}

/// Newton settings. Serde: every field optional (`#[serde(default)]`), unknown fields
/// rejected; defaults in the field docs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NewtonSettings {
    /// Convergence test (default `relative`).
    pub criterion: Criterion,
    /// Absolute tolerance (N). `seed`, `sum`: the threshold on `sum |f|` (must be > 0); `relative`:
    /// a floor on `max |f|` (default 0: purely relative).
    pub tol: f64,
    /// Relative residual tolerance of the `relative` criterion (default 1e-8).
    pub rtol: f64,
    /// Step tolerance of the `relative` criterion, relative to the model size (default 1e-10).
    pub step_tol: f64,
    /// Maximum Newton updates per solve (default 50).
    pub max_iterations: usize,
    /// Backtracking line search on the merit (incremental potential for dynamics, potential
    /// energy for statics) when the full step does not decrease it (default true). Off: every
    /// full step is taken, as in the seed.
    pub line_search: bool,
    /// Maximum step halvings in one line search before failing (default 30).
    pub max_line_search_cuts: usize,
    /// Sufficient-decrease (Armijo) constant (default 1e-4).
    pub armijo: f64,
    /// Watchdog (Chamberlain et al.) iterations `K` (default 2; 0: off, the plain monotone
    /// line search): a full Newton step that
    /// fails the line search is taken anyway, and so are the next ones, for up to `K` more
    /// iterations; if the merit is not then below the Armijo bound of the iterate where this
    /// started, Newton goes back there and does the line search it skipped. On thin sheets
    /// the first update of a step often raises the merit (membrane strain) yet lands in the
    /// quadratic basin, where cutting it back costs several updates (the trade study's
    /// robustness table, docs/tradeoff.md, has the counts).
    pub watchdog: usize,
    /// What to do when the Hessian is not positive definite (default `project_then_shift`:
    /// re-assemble with per-stencil PSD projection, then shift; `shift`: shifts only).
    pub indefinite: Indefinite,
    /// Relative diagonal shift first tried when the Hessian is not positive definite:
    /// `H + mu I`, `mu = shift x max_i |H_ii|` (default 1e-8); 0 disables the fallback.
    pub shift: f64,
    /// Factor by which the shift grows on each retry (default 10).
    pub shift_growth: f64,
    /// Maximum shifted retries before reporting a singular system (default 8).
    pub max_shifts: usize,
    /// A Newton update longer than `max_step x L` means a (nearly) singular system, e.g. a
    /// missing support under a static load, and is reported as such (default 1e3).
    pub max_step: f64,
    /// Modified Newton (default 0: off, every iteration factorizes the current Hessian): when
    /// the last update reduced the residual to at most `reuse_factorization` times the one
    /// before, the next update reuses that factorization (a solve only, ~10x cheaper than a
    /// factorization here). Convergence then becomes linear, but each iteration is cheap;
    /// results differ from full Newton within the tolerance. 0 < value < 1.
    pub reuse_factorization: f64,
    /// The Cholesky factorization of the linear solves (default `auto`: banded for narrow
    /// meshes, supernodal otherwise; [`FactorKind`]).
    pub linear_solver: FactorKind,
    /// The supernodal factorization's fill-reducing ordering (default `auto`: AMD below
    /// 20 000 unknowns, else whichever of AMD and nested dissection needs fewer
    /// multiply-adds; [`Ordering`]).
    pub ordering: Ordering,
    /// `dismech` criterion: the residual relative to the step's first one (default 1e-4).
    pub ftol: f64,
    /// `dismech` criterion: the update's largest component divided by `dt` (m/s, default
    /// 1e-2).
    pub dtol: f64,
    /// `dismech` criterion: below this 2-norm of the residual (N) no update is made (default
    /// 1e-8).
    pub min_force: f64,
}

impl Default for NewtonSettings {
    fn default() -> Self {
        Self {
            criterion: Criterion::Relative,
            tol: 0.0,
            rtol: 1e-8,
            step_tol: 1e-10,
            max_iterations: 50,
            line_search: true,
            max_line_search_cuts: 30,
            armijo: 1e-4,
            watchdog: 2,
            indefinite: Indefinite::ProjectThenShift,
            shift: 1e-8,
            shift_growth: 10.0,
            max_shifts: 8,
            max_step: 1e3,
            reuse_factorization: 0.0,
            linear_solver: FactorKind::Auto,
            ordering: Ordering::Auto,
            ftol: 1e-4,
            dtol: 1e-2,
            min_force: 1e-8,
        }
    }
}

impl NewtonSettings {
    /// DisMech's rule with Py-DiSMech's defaults (tol 1e-4 N, ftol 1e-4, dtol 1e-2 m/s,
    /// min_force 1e-8 N), without line search, as Py-DiSMech runs it.
    pub fn dismech() -> Self {
        Self { criterion: Criterion::Dismech, tol: 1e-4, line_search: false, ..Self::default() }
    }

    /// The seed's criterion `sum |f| < tol` (N), without line search, as in Algorithm 1.
    pub fn seed(tol: f64) -> Self {
        Self { criterion: Criterion::SumThenUpdate, tol, line_search: false, ..Self::default() }
    }

    /// Check the values; the message names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        let check = |name: &str, v: f64, ok: bool, expected: &str| -> Result<(), String> {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(format!("newton.{name} = {v} is invalid: expected {expected}"))
            }
        };
        match self.criterion {
            Criterion::SumThenUpdate => check("tol", self.tol, self.tol > 0.0, "> 0 (N) with criterion = \"seed\"")?,
            Criterion::Sum => check("tol", self.tol, self.tol > 0.0, "> 0 (N) with criterion = \"sum\"")?,
            Criterion::Relative => check("tol", self.tol, self.tol >= 0.0, ">= 0 (N)")?,
            Criterion::Dismech => {
                check("tol", self.tol, self.tol >= 0.0, ">= 0 (N) with criterion = \"dismech\"")?;
                check("ftol", self.ftol, self.ftol >= 0.0, ">= 0 with criterion = \"dismech\"")?;
                check("dtol", self.dtol, self.dtol >= 0.0, ">= 0 (m/s) with criterion = \"dismech\"")?;
                check("min_force", self.min_force, self.min_force >= 0.0, ">= 0 (N)")?;
                if self.tol == 0.0 && self.ftol == 0.0 && self.dtol == 0.0 {
                    return Err("newton: tol, ftol and dtol are all 0, the dismech criterion could never stop".into());
                }
            }
        }
        check("rtol", self.rtol, self.rtol >= 0.0, ">= 0")?;
        check("step_tol", self.step_tol, self.step_tol >= 0.0, ">= 0")?;
        if self.criterion == Criterion::Relative && self.rtol == 0.0 && self.tol == 0.0 && self.step_tol == 0.0 {
            return Err("newton: rtol, tol and step_tol are all 0, Newton could never converge".into());
        }
        check("armijo", self.armijo, self.armijo >= 0.0 && self.armijo < 0.5, "in [0, 0.5)")?;
        check("shift", self.shift, self.shift >= 0.0, ">= 0")?;
        check("shift_growth", self.shift_growth, self.shift_growth > 1.0, "> 1")?;
        check("max_step", self.max_step, self.max_step > 0.0, "> 0")?;
        check(
            "reuse_factorization",
            self.reuse_factorization,
            self.reuse_factorization >= 0.0 && self.reuse_factorization < 1.0,
            "in [0, 1) (0: off)",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 21 item 6: `fold(0.0, f64::max)` returns the other operand for NaN, so a NaN
    /// entry vanished from step and residual checks; `max_abs` / `max_nan` keep it, wherever
    /// it is.
    #[test]
    fn max_abs_and_max_nan_keep_a_nan() {
        assert_eq!([1.0, -3.0, 2.0].into_iter().fold(0.0, f64::max), 2.0);
        assert_eq!([f64::NAN, 1.0].into_iter().fold(0.0, f64::max), 1.0, "the old fold hides it");
        assert_eq!(max_abs([1.0, -3.0, 2.0]), 3.0);
        assert_eq!(max_abs([]), 0.0);
        assert_eq!(max_abs([1.0, f64::NEG_INFINITY]), f64::INFINITY);
        for v in [[f64::NAN, 1.0, 2.0], [1.0, f64::NAN, 2.0], [1.0, 2.0, f64::NAN]] {
            assert!(max_abs(v).is_nan(), "{v:?}");
            assert!(v.into_iter().fold(0.0, max_nan).is_nan(), "{v:?}");
        }
        assert_eq!(max_nan(1.0, 2.0), 2.0);
    }
}
