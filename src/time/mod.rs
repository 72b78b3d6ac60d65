//! Time integration and static equilibrium: the only code that knows masses and `dt`.
//!
//! - [`stepper::Stepper`]: a dynamic run with one of the implicit [`Scheme`]s (implicit
//!   Euler, Newmark-beta, implicit midpoint, BDF2), one Newton solve per step on the scheme's
//!   incremental potential, with automatic step halving and re-growth.
//! - [`static_eq::StaticSolver`]: static equilibrium by Newton on the potential energy,
//!   optionally in load steps.
//!
//! Errors carry the step index, the time and Newton's residual history ([`SolveError`]).
//!
//! ```
//! use lamina::energy::TermSpec;
//! use lamina::mesh::generate;
//! use lamina::model::{MassSpec, Material, Model};
//! use lamina::time::{StaticSettings, StaticSolver, StepSettings, Stepper};
//! // A 2 cm x 1 cm plate clamped along x = 0 (two node columns), sagging under gravity.
//! let mesh = generate::rectangle(5, 3, 0.02, 0.01, generate::Diagonal::Alternating).unwrap();
//! let model = Model::builder(mesh, Material::new(1e7, 1e-3))
//!     .term(TermSpec::new("stretch"))
//!     .term(TermSpec::new("bend"))
//!     .mass(MassSpec::Density(1000.0))
//!     .gravity([0.0, 0.0, -9.81])
//!     .fix_nodes([0, 1, 5, 6, 10, 11])
//!     .build()
//!     .unwrap();
//! let settings = StepSettings { dt: 0.01, end_time: 0.5, ..Default::default() };
//! let mut stepper = Stepper::new(&model, settings).unwrap();
//! let mut state = model.initial_state();
//! let report = stepper.run(&model, &mut state, settings.steps(), |_state, _stats| {}).unwrap();
//! assert_eq!((report.steps, state.step), (50, 50));
//! // Implicit Euler damps the motion towards the static equilibrium.
//! let mut q = model.initial_positions().to_vec();
//! StaticSolver::new(&model, StaticSettings::default()).unwrap().solve(&model, &mut q).unwrap();
//! assert!(state.q[3 * 4 + 2] < 0.0 && (state.q[3 * 4 + 2] / q[3 * 4 + 2] - 1.0).abs() < 0.05);
//! ```

mod lag;
mod objective;
pub mod scheme;
pub mod static_eq;
pub mod stepper;

pub use scheme::Scheme;
pub use static_eq::{LoadStepObserver, StaticReport, StaticSolver};
pub use stepper::{Continuation, RunReport, StepStats, Stepper, Substep, SubstepObserver};

use crate::parallel::Parallelism;
use crate::solve::{NewtonError, NewtonFailure, NewtonSettings};
use serde::{Deserialize, Serialize};

/// The assembler (pattern computed once) and the Newton solver of `model`, with `parallel`
/// applied: what every solver sets up first.
fn solver_parts(
    model: &crate::model::Model,
    newton: NewtonSettings,
    parallel: Parallelism,
) -> (crate::assembly::Assembler, crate::solve::Newton) {
    let mut asm = crate::assembly::Assembler::new(model.terms(), model.n_dofs(), model.free_mask());
    asm.set_parallel(parallel.assembly);
    let mut solver = crate::solve::Newton::new(newton);
    solver.set_parallel_factorization(parallel.factorization);
    (asm, solver)
}

/// Initial guess of each implicit step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Predictor {
    /// `q_new = q` (the seed's guess).
    #[default]
    Previous,
    /// `q_new = q + dt v` (fewer iterations in smooth motion).
    Velocity,
}

/// Settings of a dynamic run. Serde: every field optional, unknown fields rejected.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StepSettings {
    /// Time step (s), > 0 (default 0.01, the seed's).
    pub dt: f64,
    /// End time of a run (s), >= 0 (default 1.0); a run takes `round(end_time / dt)` steps.
    pub end_time: f64,
    /// The scheme (default implicit Euler). Not a key of `[stepper]`: a scene chooses it in
    /// `[integrator]` (`kind`, Newmark's `beta` and `gamma`).
    #[serde(skip)]
    pub scheme: Scheme,
    /// How many times a failed sub-step may be halved: the smallest sub-step is
    /// `dt / 2^max_dt_halvings` (default 8, at most 40; 0: a failed step is an error). After
    /// two successes the sub-step doubles again; output times stay on the `dt` grid.
    pub max_dt_halvings: u32,
    /// Error-controlled sub-steps (default none: fixed `dt`, halved only on failure). With
    /// it, `dt` is the largest sub-step (and the output interval), and a sub-step whose
    /// estimated local position error exceeds `tol` is rejected and retried at half the size
    /// (down to `dt / 2^max_dt_halvings`); see [`AdaptiveSettings`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<AdaptiveSettings>,
    /// Mass-proportional viscous damping `c` (1/s, >= 0; default 0): a force `-c m_i v_i` on
    /// every free node, at the velocity where the scheme evaluates its forces. Written as the
    /// quadratic potential `c m alpha/2 |y - y_v|^2` of the step's unknown (see
    /// [`scheme::velocity_form`]), so Newton's merit and line search stay exact. A mode of
    /// frequency omega then decays as `exp(-c t / 2)`.
    pub damping: f64,
    /// Initial guess of Newton (default `previous`, as in the seed).
    pub predictor: Predictor,
    /// What runs on several threads (default: nothing). Not a key of `[stepper]`: a scene sets
    /// it once, in `[parallel]`, for whichever solver runs.
    #[serde(skip)]
    pub parallel: Parallelism,
    /// Start a step's Newton solve with what the previous step left (default true), when the
    /// guess is the previous solution (predictor `previous`, state unchanged since, bit for
    /// bit) and `dt` is the same: the step begins without an assembly and
    /// - criteria `relative`, `sum`: the Hessian, elastic gradient and energy evaluated at that
    ///   solution, which are exact: the iterates are a cold start's, bit for bit, with one
    ///   assembly fewer;
    /// - criterion `seed`: a gradient-only evaluation at the guess and the factorization of
    ///   the last update, made one small update before the solution, for the first update
    ///   (one modified-Newton update: the path changes within the tolerance, one Hessian
    ///   assembly and one factorization fewer per step).
    pub warm_start: bool,
    /// Lagged friction updates per (sub-)step (default 3; 0: the friction is lagged at the
    /// step's start only): after the step's solve, the friction's normal forces, normals and
    /// contact points are re-lagged at the converged state and the step is solved again from
    /// it, until the lagged normal forces change by at most `friction_tolerance`, a
    /// re-solve needs no Newton update, or this many times (IPC's lagged updates, see
    /// [`lag`]).
    pub friction_updates: u32,
    /// The lagged friction updates stop when the lagged normal forces change by at most
    /// this, relative to the largest (1, >= 0; default 1e-3).
    pub friction_tolerance: f64,
    /// Newton settings.
    pub newton: NewtonSettings,
}

impl Default for StepSettings {
    fn default() -> Self {
        Self {
            dt: 0.01,
            end_time: 1.0,
            scheme: Scheme::ImplicitEuler,
            max_dt_halvings: 8,
            adaptive: None,
            damping: 0.0,
            predictor: Predictor::Previous,
            parallel: Parallelism::default(),
            warm_start: true,
            friction_updates: 3,
            friction_tolerance: 1e-3,
            newton: NewtonSettings::default(),
        }
    }
}

impl StepSettings {
    /// Number of steps of a run: `round(end_time / dt)`.
    pub fn steps(&self) -> usize {
        (self.end_time / self.dt).round().max(0.0) as usize
    }

    /// Check the values; the message names the offending field.
    pub fn validate(&self) -> Result<(), SolveError> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(SolveError::Settings(format!("dt = {} s is invalid: expected a finite value > 0", self.dt)));
        }
        if !(self.end_time.is_finite() && self.end_time >= 0.0) {
            return Err(SolveError::Settings(format!(
                "end_time = {} s is invalid: expected a finite value >= 0",
                self.end_time
            )));
        }
        if self.max_dt_halvings > 40 {
            return Err(SolveError::Settings(format!(
                "max_dt_halvings = {} is invalid: expected at most 40 (dt / 2^40)",
                self.max_dt_halvings
            )));
        }
        self.scheme.validate().map_err(SolveError::Settings)?;
        if !(self.friction_tolerance.is_finite() && self.friction_tolerance >= 0.0) {
            return Err(SolveError::Settings(format!(
                "friction_tolerance = {} is invalid: expected a finite value >= 0 (relative change of the lagged \
                 normal forces; 0: re-lag until a re-solve needs no update)",
                self.friction_tolerance
            )));
        }
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Err(SolveError::Settings(format!(
                "damping = {} 1/s is invalid: expected a finite value >= 0",
                self.damping
            )));
        }
        if let Some(a) = self.adaptive
            && !(a.tol.is_finite() && a.tol > 0.0)
        {
            return Err(SolveError::Settings(format!(
                "adaptive.tol = {} m is invalid: expected a finite value > 0",
                a.tol
            )));
        }
        self.newton.validate().map_err(SolveError::Settings)
    }
}

/// `[stepper.adaptive]`: sub-steps chosen from a local error estimate.
///
/// After each sub-step of size `h` the local error of the positions is estimated from the
/// difference between the scheme's solution and the explicit Taylor predictor of the order
/// below it (implicit Euler: `q + h v`, error `1/2 |q' - q - h v|`; second-order schemes:
/// `q + h v + h^2/2 a`, error `c |q' - q - h v - h^2/2 a|` with `c = |beta - 1/6| / beta`
/// (Newmark; at least 1/12), 1/3 (midpoint), 4/7 (BDF2): the leading terms of their local
/// errors). A sub-step whose largest free-DOF estimate exceeds `tol` is rejected and retried
/// at half the size; after two accepted sub-steps whose estimate would stay below `tol / 2`
/// at twice the size, the size doubles where the `dt` grid allows.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveSettings {
    /// Local position error per sub-step (m), > 0 (required).
    pub tol: f64,
}

/// Settings of a static solve. Serde: every field optional, unknown fields rejected.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StaticSettings {
    /// Number of load steps (>= 1, default 1): the loads are ramped `k / load_steps`,
    /// `k = 1..=load_steps`, each solved to convergence from the previous solution.
    pub load_steps: usize,
    /// How many times a failed load increment may be halved: the smallest increment is
    /// `1 / (load_steps 2^max_load_cuts)` of the load (default 8, at most 40; 0: a failed
    /// increment is an error). After two successes the increment doubles again.
    pub max_load_cuts: u32,
    /// When even the smallest increment fails, solve the requested load step by proximal
    /// relaxation (default true; see [`static_eq`]).
    pub relaxation: bool,
    /// The time (s) at which the static solve evaluates load profiles and prescribed motions
    /// (default 0; see [`static_eq`]): the loads are `f_ext(time)` and each moved node goes
    /// to its motion at `time`, both ramped by the load factor.
    pub time: f64,
    /// What runs on several threads (default: nothing); a scene sets it in `[parallel]`.
    #[serde(skip)]
    pub parallel: Parallelism,
    /// Newton settings.
    pub newton: NewtonSettings,
}

impl Default for StaticSettings {
    fn default() -> Self {
        Self {
            load_steps: 1,
            max_load_cuts: 8,
            relaxation: true,
            time: 0.0,
            parallel: Parallelism::default(),
            newton: NewtonSettings::default(),
        }
    }
}

impl StaticSettings {
    /// Check the values; the message names the offending field.
    pub fn validate(&self) -> Result<(), SolveError> {
        if self.load_steps == 0 {
            return Err(SolveError::Settings("load_steps = 0 is invalid: expected >= 1".into()));
        }
        if self.max_load_cuts > 40 {
            return Err(SolveError::Settings(format!(
                "max_load_cuts = {} is invalid: expected at most 40",
                self.max_load_cuts
            )));
        }
        if !self.time.is_finite() {
            return Err(SolveError::Settings(format!("time = {} s is invalid: expected a finite number", self.time)));
        }
        self.newton.validate().map_err(SolveError::Settings)
    }
}

/// A time (s) as the decimal it stands for: at most 12 decimals, trailing zeros dropped, so
/// that `k dt` accumulated in floating point prints as `0.47`, not `0.47000000000000003`
/// (times below 1e-12 s print in exponent form).
pub fn format_time(t: f64) -> String {
    if t == 0.0 || !t.is_finite() {
        return format!("{t}");
    }
    let fixed = format!("{t:.12}");
    let trimmed = fixed.trim_end_matches('0').trim_end_matches('.');
    if trimmed == "0" || trimmed == "-0" { format!("{t:e}") } else { trimmed.to_string() }
}

/// A number for a message: the shortest decimal of `x` rounded to 12 significant digits, so
/// that a value computed from short decimals (`327 x 1e-6 s`) prints as the decimal it stands
/// for (`0.000327`, not `0.00032700000000000003`); values that are short already print as
/// Rust's shortest round trip, unchanged.
pub fn format_number(x: f64) -> String {
    if !x.is_finite() || x == 0.0 {
        return format!("{x}");
    }
    let rounded: f64 = format!("{x:.11e}").parse().unwrap_or(x);
    format!("{rounded}")
}

/// What to try after a singular system: no step size or load increment helps.
const SINGULAR_ADVICE: &str = "to try: support the structure (fix nodes, [[boundary.fix]] or boundary.fixed_nodes, or a tether term) so that no load moves it freely; smaller steps or increments cannot help";

/// The advice of a failed time step: for a singular system the supports, else smaller steps.
fn step_advice(source: &NewtonError, max_halvings: u32) -> String {
    if matches!(source.failure, NewtonFailure::SingularStep { .. }) {
        return SINGULAR_ADVICE.into();
    }
    format!(
        "to try: stepper.max_dt_halvings = {} (now {max_halvings}: smaller sub-steps), a smaller stepper.dt or PSD stencil Hessians (stepper.newton.indefinite = \"project_then_shift\", terms.K.hessian = \"projected\")",
        max_halvings + 4
    )
}

/// The advice of a failed static load step: for a singular system the supports, else
/// smaller increments.
fn static_advice(source: &NewtonError, max_cuts: u32, load_steps: usize) -> String {
    if matches!(source.failure, NewtonFailure::SingularStep { .. }) {
        return SINGULAR_ADVICE.into();
    }
    format!(
        "to try: static.max_load_cuts = {} (now {max_cuts}: smaller increments), more static.load_steps (e.g. {}), a larger static.newton.max_iterations or static.newton.max_shifts (diagonal-shift retries), or PSD stencil Hessians (static.newton.indefinite = \"project_then_shift\", terms.K.hessian = \"projected\")",
        max_cuts + 4,
        4 * load_steps
    )
}

/// A failed solve, with where it happened and Newton's history.
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    /// A time step did not converge (after any dt halvings allowed).
    #[error(
        "time step {step} (from t = {} s, sub-step dt = {dt} s, after {halvings} dt halvings): {source}; {}",
        format_time(*time), step_advice(source, *max_halvings)
    )]
    Step {
        /// Index of the failed step (0-based: the step from `time` to `time + dt`).
        step: usize,
        /// Time at the start of the step (s).
        time: f64,
        /// The sub-step size that failed last (s).
        dt: f64,
        /// dt halvings tried (failed sub-step solves).
        halvings: u32,
        /// The allowed depth ([`StepSettings::max_dt_halvings`]).
        max_halvings: u32,
        /// Newton's failure.
        source: Box<NewtonError>,
    },
    /// A static load step did not converge.
    #[error(
        "static solve, load step {load_step} of {load_steps} (from load factor {load_factor}, after {cuts} load cuts): {source}; {}",
        static_advice(source, *max_cuts, *load_steps)
    )]
    Static {
        /// Load step (1-based).
        load_step: usize,
        /// Number of load steps.
        load_steps: usize,
        /// The load factor reached (the last converged one).
        load_factor: f64,
        /// Increments that failed and were retried as halves.
        cuts: u32,
        /// The allowed depth ([`StaticSettings::max_load_cuts`]).
        max_cuts: u32,
        /// Newton's failure.
        source: Box<NewtonError>,
    },
    /// A start state that a term refuses ([`crate::model::Model::check_start`], checked by
    /// [`Stepper::run`] before the first step of a trajectory it did not produce).
    #[error("the start at t = {} s is not admissible: {source}", format_time(*time))]
    Start {
        /// The start's time (s).
        time: f64,
        /// The refusing term and why.
        source: Box<crate::model::StartError>,
    },
    /// Invalid settings.
    #[error("invalid settings: {0}")]
    Settings(String),
    /// The solver was built for another model or the state has the wrong size.
    #[error("model mismatch: {0}")]
    Mismatch(String),
}

impl SolveError {
    /// Whether Newton found the system singular ([`NewtonFailure::SingularStep`]): a load
    /// that nothing resists, a fault of the model (its supports), not of the step size.
    pub fn is_singular(&self) -> bool {
        match self {
            SolveError::Step { source, .. } | SolveError::Static { source, .. } => {
                matches!(source.failure, NewtonFailure::SingularStep { .. })
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::Criterion;

    /// Issue 21 item 13: `integrator.steps = 109` with `dt = 3e-6` makes `end_time =
    /// 3.2700000000000003e-4` s (Python: `repr(109 * 3e-6)`), which messages must print as
    /// 0.000327.
    #[test]
    fn numbers_in_messages_print_as_the_decimal_they_stand_for() {
        let derived = 109.0 * 3e-6;
        assert_ne!(derived, 3.27e-4, "the product is not the double nearest 3.27e-4");
        assert_eq!(format_number(derived), "0.000327");
        assert_eq!(format_number(0.1 + 0.2), "0.3");
        assert_eq!(format_number(1.0 / 3.0), "0.333333333333");
        assert_eq!(format_number(2.5e-13), "0.00000000000025");
        assert_eq!(format_number(1e7), "10000000");
        assert_eq!(format_number(-0.7), "-0.7");
        assert_eq!(format_number(f64::NAN), "NaN");
    }

    #[test]
    fn times_print_as_the_decimal_they_stand_for() {
        let t = (0..47).fold(0.0, |t, _| t + 0.01);
        assert_ne!(t, 0.47, "the accumulated sum is not 0.47 exactly");
        assert_eq!(format_time(t), "0.47");
        assert_eq!(format_time(0.2 + 0.01), "0.21");
        assert_eq!(format_time(5.0), "5");
        assert_eq!(format_time(0.0), "0");
        assert_eq!(format_time(7.0 * 1e-3), "0.007");
        assert_eq!(format_time(3.0 * 0.005), "0.015");
        assert_eq!(format_time(2.5e-13), "2.5e-13");
        assert_eq!(format_time(-0.25), "-0.25");
    }

    #[test]
    fn settings_from_toml_with_defaults_and_unknown_fields_rejected() {
        let s: StepSettings = toml::from_str(
            r#"
            dt = 0.005
            end_time = 2.0
            max_dt_halvings = 3
            warm_start = false
            [newton]
            criterion = "seed"
            tol = 9.6e-5
            line_search = false
            linear_solver = "band"
            "#,
        )
        .unwrap();
        assert_eq!((s.dt, s.steps(), s.max_dt_halvings), (0.005, 400, 3));
        assert_eq!((s.newton.criterion, s.newton.tol, s.newton.line_search), (Criterion::SumThenUpdate, 9.6e-5, false));
        assert_eq!(s.newton.max_iterations, NewtonSettings::default().max_iterations);
        assert_eq!(s.predictor, Predictor::Previous);
        assert!(!s.warm_start && StepSettings::default().warm_start);
        assert_eq!(s.newton.linear_solver, crate::solve::FactorKind::Band);
        let sum: NewtonSettings = toml::from_str("criterion = \"sum\"\ntol = 1e-4").unwrap();
        assert_eq!(sum.criterion, Criterion::Sum);
        assert!(NewtonSettings { tol: 0.0, ..sum }.validate().unwrap_err().contains("criterion = \"sum\""));
        let back: StepSettings = toml::from_str(&toml::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
        assert_eq!(toml::from_str::<StepSettings>("").unwrap(), StepSettings::default());
        assert!(toml::from_str::<StepSettings>("dtt = 0.1").is_err());
        assert!(toml::from_str::<StaticSettings>("[newton]\nrtl = 1e-9").is_err());
        let st: StaticSettings = toml::from_str("load_steps = 5").unwrap();
        assert_eq!(st.load_steps, 5);
        assert!(StaticSettings { load_steps: 0, ..st }.validate().is_err());
    }
}
