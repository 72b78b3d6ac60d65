//! The dynamic stepper: one implicit scheme ([`Scheme`]) by Newton on the free DOFs, with
//! automatic step-size recovery.
//!
//! A step from `(q, v)` at `t` to `t + dt` is one Newton solve of the scheme's incremental
//! potential (see [`super::scheme`]); for implicit Euler, the seed's Algorithm 1:
//!
//! `f(q_new) = m/dt ((q_new - q)/dt - v) + dE/dq(q_new) - f_ext = 0`,
//! `J = m/dt^2 + d2E/dq2` (the loads are dead, `df_ext/dq = 0`),
//!
//! then `v_new = (q_new - q)/dt`. `f` is the gradient of the incremental potential, the
//! line-search merit. Fixed DOFs keep their value and zero velocity.
//!
//! **Time-varying loads** ([`crate::loads`]): `f_ext` is evaluated at the time the scheme
//! evaluates its forces (the end of the step; implicit midpoint: its middle) and held over
//! the solve; with constant profiles only, the model's force is used as it is. Contact terms
//! under implicit midpoint are evaluated at the end state and time ([`super::scheme`],
//! *Contact*): the model's step data holds their end form during the solve, and the other
//! terms' midpoint form is swapped in while those are evaluated.
//!
//! **Prescribed motion** ([`crate::motion`]): the moved (fixed) DOFs are set before each
//! solve to the motion at the end of the step (implicit midpoint: the unknown is the
//! midpoint, so they get the mean of the start and end positions), their velocity in the
//! step's velocity form is the motion's at the force time (so step-dependent terms see them
//! move), and after the solve the state gets the end positions and the motion's end
//! velocities ([`crate::profile::Profile::rate`]).
//!
//! **Prescribed motion and contact.** The jump of the moved DOFs to their prescribed values
//! is no Newton update, so Newton's step limit (contact's continuous collision detection)
//! never sees it. Before each solve the stepper checks the change from the sub-step's start
//! (all DOFs) to Newton's first iterate (moved DOFs prescribed, free DOFs predicted) with
//! every step-limiting term's [`crate::energy::ElasticTerm::step_limit`], along the
//! straight path (a rotation's chord over the sub-step). A predictor that would enter
//! contact falls back to the start positions; a motion that would is a failure of the
//! sub-step naming the motion, so the sub-step is halved like any other failure: the free
//! DOFs that the motion pushes are then carried by the barriers over smaller increments, and
//! a motion that drives nodes into something that cannot give way (a fixed sheet, an
//! obstacle) ends, at `max_dt_halvings`, in [`SolveError::Step`] with that message.
//!
//! **Recovery.** A sub-step whose Newton solve fails is retried at half the size, down to
//! `dt / 2^max_dt_halvings` ([`StepSettings::max_dt_halvings`], default 8); after two
//! successes in a row the size doubles again where that lands on the coarser grid, so output
//! times stay on the `dt` grid and a run that needed small steps through a hard passage
//! returns to `dt` after it. The next step starts at the size the last one ended with. A
//! step either converges or fails with [`SolveError::Step`]; the state is never advanced
//! with an unconverged solution.

use super::objective::{EndState, FemObjective, Inertia, StepSwap};
use super::scheme::{self, History, Scheme};
use super::{Predictor, SolveError, StepSettings};
use crate::assembly::Assembler;
use crate::model::{Model, State};
use crate::solve::{EvalError, Newton, NewtonError, NewtonFailure, NewtonReport, Start};
use std::time::{Duration, Instant};

/// A failure to evaluate the model outside a Newton solve, as Newton's error.
pub(super) fn evaluation_error(message: String) -> NewtonError {
    NewtonError {
        failure: NewtonFailure::Eval(EvalError(message)),
        iterations: 0,
        residual: f64::NAN,
        force_scale: f64::NAN,
        history: Vec::new(),
        report: Box::default(),
    }
}

/// Point the model's step data at the state `(q, v)` at time `t` (for evaluations outside a
/// solve: the forces of step-dependent terms at the state's own velocity), with the velocity
/// form `v = alpha (q - y_v)`, `alpha = 1/dt`, `y_v = q - dt v`.
fn set_state_data(model: &Model, q: &[f64], v: &[f64], t: f64, dt: f64) {
    if !model.depends_on_step() {
        return;
    }
    model.step_data().update(|s| {
        (s.time, s.dt, s.alpha, s.load_factor) = (t, dt, 1.0 / dt, 1.0);
        s.lag.clear();
        s.start.clear();
        s.start.extend_from_slice(q);
        s.velocity_origin.clear();
        s.velocity_origin.extend(q.iter().zip(v).map(|(q, v)| q - dt * v));
    });
}

/// `f_ext(t)` (N): the model's force when no load varies, else evaluated into `buf`.
fn force_at<'a>(model: &'a Model, buf: &'a mut Vec<f64>, t: f64) -> &'a [f64] {
    if model.loads_vary() {
        buf.resize(model.n_dofs(), 0.0);
        model.external_force_at(t, buf);
        buf
    } else {
        model.external_force()
    }
}

/// The moved DOFs of one solve: their end positions and velocities and their velocity at
/// the force time (full 3N vectors, meaningful on moved DOFs only).
#[derive(Default)]
struct Moved {
    end_q: Vec<f64>,
    end_v: Vec<f64>,
    force_v: Vec<f64>,
}

impl Moved {
    /// Evaluate the motions of `model` for the step from `t` to `t + dt` with forces at
    /// `force_time`.
    fn prepare(&mut self, model: &Model, t: f64, dt: f64, force_time: f64) {
        let n = model.n_dofs();
        for b in [&mut self.end_q, &mut self.end_v, &mut self.force_v] {
            b.resize(n, 0.0);
        }
        model.prescribed_positions(t + dt, 1.0, &mut self.end_q);
        model.prescribed_velocities(t + dt, &mut self.end_v);
        model.prescribed_velocities(force_time, &mut self.force_v);
    }

    /// The value of the scheme's unknown on moved DOF `d` for a step from `q`: the end
    /// position, or for implicit midpoint the mean of the start and end positions.
    fn unknown(&self, scheme: Scheme, q: &[f64], d: usize) -> f64 {
        if scheme == Scheme::ImplicitMidpoint { 0.5 * (q[d] + self.end_q[d]) } else { self.end_q[d] }
    }
}

/// Every moved DOF of `model` (3 per moved node).
fn moved_dofs(model: &Model) -> impl Iterator<Item = usize> + '_ {
    model.motions().iter().flat_map(|m| m.nodes.iter().flat_map(|&i| 3 * i..3 * i + 3))
}

/// Successes in a row after which a halved sub-step size doubles again.
const REGROW_AFTER: u32 = 2;

/// Statistics of one (outer) time step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepStats {
    /// Index of the step just completed (1-based: the state's new `step`).
    pub step: usize,
    /// Time at the end of the step (s).
    pub time: f64,
    /// The step size (s).
    pub dt: f64,
    /// Implicit sub-steps actually taken (1 without dt halving).
    pub substeps: usize,
    /// Sub-step solves that failed and were retried at half the size (0 if every attempt
    /// converged).
    pub dt_halvings: u32,
    /// The smallest sub-step taken (s).
    pub min_substep: f64,
    /// Sub-steps rejected by the error control ([`StepSettings::adaptive`]) and retried at
    /// half the size.
    pub rejected: u32,
    /// The largest local error estimate (m) of an accepted sub-step (error control only;
    /// above `tol` only where the smallest sub-step could not meet it).
    pub error_estimate: f64,
    /// Newton statistics summed over all attempts, failed ones included (residual histories
    /// concatenated).
    pub newton: NewtonReport,
    /// Wall time of the step.
    pub wall: Duration,
}

/// Totals of [`Stepper::run`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunReport {
    /// Steps taken.
    pub steps: usize,
    /// Newton iterations over all steps.
    pub iterations: usize,
    /// Largest iteration count of a step.
    pub max_iterations: usize,
    /// Line-search cuts over all steps.
    pub line_search_cuts: usize,
    /// Factorization fallbacks over all steps.
    pub factorization_fallbacks: usize,
    /// Projected re-assemblies over all steps ([`crate::solve::NewtonReport::projection_fallbacks`]).
    pub projection_fallbacks: usize,
    /// Updates that reused an earlier factorization (so `iterations - reused_factorizations`
    /// numeric factorizations were made).
    pub reused_factorizations: usize,
    /// Steps started from the previous step's evaluation ([`StepSettings::warm_start`]):
    /// with `relative` / `sum` nothing is assembled (the previous Hessian, gradient and energy
    /// are reused), with `seed` a gradient-only evaluation is made.
    pub gradient_only_evaluations: usize,
    /// dt halvings (failed sub-step solves) over all steps.
    pub dt_halvings: u32,
    /// Sub-steps over all steps.
    pub substeps: usize,
    /// Sub-steps rejected by the error control over all steps.
    pub rejected: u32,
    /// Time in assembly, factorization and solves.
    pub time_assembly: Duration,
    /// Time in factorization.
    pub time_factorization: Duration,
    /// Time in triangular solves.
    pub time_solve: Duration,
    /// Wall time of the run.
    pub wall: Duration,
}

/// What a run continued from a state needs of the stepper beyond the state itself
/// (positions, velocities, step, time): the scheme's history and the dt-halving level. Taken
/// with [`Stepper::continuation`] after a run, saved in `state.json`
/// ([`crate::io::state_file`]) and given to the next run's stepper with
/// [`Stepper::resume`], so that the continued run is the uninterrupted one bit for bit.
#[derive(Clone, Debug, PartialEq)]
pub struct Continuation {
    /// The scheme the history is of.
    pub scheme: Scheme,
    /// The time step (s).
    pub dt: f64,
    /// The dt halvings the next step starts with (sub-step `dt / 2^level`; with
    /// `stepper.adaptive` the error control's current size too).
    pub level: u32,
    /// Newmark: the accelerations at the state (m/s^2, every DOF; empty: none, the next
    /// step computes them from the forces at the state).
    pub acceleration: Vec<f64>,
    /// BDF2: positions (m) and velocities (m/s) one sub-step back and that sub-step's size
    /// (s; empty / 0: none, the next step is an implicit-Euler step).
    pub previous_q: Vec<f64>,
    /// See `previous_q`.
    pub previous_v: Vec<f64>,
    /// See `previous_q`.
    pub previous_dt: f64,
}

/// A converged sub-step, as [`Stepper::set_substep_observer`] hands it over.
#[derive(Clone, Copy, Debug)]
pub struct Substep<'a> {
    /// The time (s) at the end of the sub-step.
    pub time: f64,
    /// The sub-step's size (s).
    pub dt: f64,
    /// Whether the state is kept: false for a sub-step that the error control
    /// ([`super::StepSettings::adaptive`]) rejects (it is retried at half the size).
    pub accepted: bool,
    /// Positions (m) at the end of the sub-step (every DOF).
    pub q: &'a [f64],
    /// Velocities (m/s) at the end of the sub-step.
    pub v: &'a [f64],
}

/// What [`Stepper::set_substep_observer`] calls.
pub type SubstepObserver = Box<dyn FnMut(&Substep<'_>) + Send + Sync>;

/// The dynamic stepper of one model: owns the sparsity pattern, the symbolic factorization
/// (through [`Newton`]), the scheme's history and the work buffers, all set up once.
pub struct Stepper {
    settings: StepSettings,
    asm: Assembler,
    newton: Newton,
    n_dofs: usize,
    n_terms: usize,
    q: Vec<f64>,
    grad: Vec<f64>,
    x: Vec<f64>,
    q_work: Vec<f64>,
    v_work: Vec<f64>,
    /// The scheme's target `y_tilde` of the current solve.
    target: Vec<f64>,
    /// With damping: the velocity form's `y_v` and the target of inertia and damping together.
    velocity_zero: Vec<f64>,
    combined_target: Vec<f64>,
    /// The scheme's history, for the state of the last completed step.
    hist: History,
    hist_work: History,
    /// Halvings the next step starts with (sub-step `dt / 2^level`).
    level: u32,
    /// Error control: the state before the sub-step (restored on rejection), the explicit
    /// predictor and the accelerations at the sub-step's start.
    q_save: Vec<f64>,
    v_save: Vec<f64>,
    hist_save: History,
    predictor: Vec<f64>,
    accel: Vec<f64>,
    grad_aux: Vec<f64>,
    /// `h` of the last solve and what the next solve may assume if it starts from that
    /// solve's solution, held in `q`: its Hessian (with the inertia diagonal) is in the
    /// assembler, or (`seed`) its factorization in Newton's linear solver.
    warm: Option<(f64, Start)>,
    /// Elastic energy (J) at the last evaluation of the last solve (its gradient is in `grad`).
    elastic: f64,
    /// `f_ext(t)` of the current solve when loads vary in time.
    force: Vec<f64>,
    /// The moved DOFs of the current solve.
    moved: Moved,
    /// The change checked by [`Stepper::check_start`] (full DOF vector, m).
    start_dq: Vec<f64>,
    /// The contact terms (those that limit Newton's updates) and the others, by index: the
    /// groups of [`Scheme::contact_at_end`].
    contact: Vec<bool>,
    others: Vec<bool>,
    /// Called after every converged sub-step solve ([`Stepper::set_substep_observer`]).
    substep_observer: Option<SubstepObserver>,
}

impl Stepper {
    /// Set up the stepper for `model` (pattern and buffers); checks the settings.
    pub fn new(model: &Model, settings: StepSettings) -> Result<Self, SolveError> {
        settings.validate()?;
        let (asm, newton) = super::solver_parts(model, settings.newton, settings.parallel);
        let n = model.n_dofs();
        Ok(Self {
            settings,
            newton,
            n_dofs: n,
            n_terms: model.terms().len(),
            q: vec![0.0; n],
            grad: vec![0.0; n],
            x: vec![0.0; asm.n_free()],
            q_work: vec![0.0; n],
            v_work: vec![0.0; n],
            target: vec![0.0; n],
            velocity_zero: Vec::new(),
            combined_target: Vec::new(),
            hist: History::default(),
            hist_work: History::default(),
            level: 0,
            q_save: Vec::new(),
            v_save: Vec::new(),
            hist_save: History::default(),
            predictor: vec![0.0; n],
            accel: vec![0.0; n],
            grad_aux: vec![0.0; n],
            warm: None,
            elastic: 0.0,
            force: Vec::new(),
            moved: Moved::default(),
            start_dq: Vec::new(),
            contact: model.terms().iter().map(|t| t.limits_steps()).collect(),
            others: model.terms().iter().map(|t| !t.limits_steps()).collect(),
            substep_observer: None,
            asm,
        })
    }

    /// Call `observer` after every converged sub-step solve of every later step: those of
    /// dt halving and of the error control, the rejected ones too (flagged), with the
    /// sub-step's end state, before the step is complete (a failed step's earlier sub-steps
    /// included, though the state handed back is the step's start). `None` removes it. For
    /// checks of every state the solver produced (tests: every sub-step collision-free).
    pub fn set_substep_observer(&mut self, observer: Option<SubstepObserver>) {
        self.substep_observer = observer;
    }

    /// The settings.
    pub fn settings(&self) -> &StepSettings {
        &self.settings
    }

    /// The assembler (pattern size, free DOFs).
    pub fn assembler(&self) -> &Assembler {
        &self.asm
    }

    /// The sub-step size (s) the next step starts with: `dt`, or `dt / 2^k` after a hard
    /// passage that has not been left yet.
    pub fn next_substep(&self) -> f64 {
        self.settings.dt / (1u64 << self.level) as f64
    }

    /// What a run continued from `state` (the state this stepper's last step ended in) needs
    /// of the stepper: its history (if it belongs to `state`, bit for bit) and the
    /// dt-halving level.
    pub fn continuation(&self, state: &State) -> Continuation {
        let h = &self.hist;
        let own = h.belongs_to(&state.q, &state.v);
        let bdf = own && h.dt_prev > 0.0 && h.q_prev.len() == state.q.len();
        Continuation {
            scheme: self.settings.scheme,
            dt: self.settings.dt,
            level: self.level,
            acceleration: if own && h.a.len() == state.q.len() { h.a.clone() } else { Vec::new() },
            previous_q: if bdf { h.q_prev.clone() } else { Vec::new() },
            previous_v: if bdf { h.v_prev.clone() } else { Vec::new() },
            previous_dt: if bdf { h.dt_prev } else { 0.0 },
        }
    }

    /// Go on from `state` with what an earlier run's stepper left ([`Stepper::continuation`]
    /// at that state): its scheme history and dt-halving level. The scheme and `dt` must be
    /// this stepper's (the history is that scheme's, of that step size) and the vectors the
    /// model's size: [`SolveError::Mismatch`] otherwise, naming both.
    pub fn resume(&mut self, state: &State, c: &Continuation) -> Result<(), SolveError> {
        let s = &self.settings;
        if c.scheme != s.scheme {
            return Err(SolveError::Mismatch(format!(
                "the saved history is of integrator {:?}, this run's is {:?}",
                c.scheme, s.scheme
            )));
        }
        if c.dt != s.dt {
            return Err(SolveError::Mismatch(format!(
                "the saved state was stepped with dt = {} s, this run's dt is {} s",
                c.dt, s.dt
            )));
        }
        let n = self.n_dofs;
        let sizes = [c.acceleration.len(), c.previous_q.len(), c.previous_v.len()];
        if state.q.len() != n || sizes.iter().any(|&l| l != 0 && l != n) {
            return Err(SolveError::Mismatch(format!(
                "the saved history has {sizes:?} entries (acceleration, previous positions, previous velocities), the model {n} DOFs"
            )));
        }
        let bdf = c.previous_dt > 0.0 && c.previous_q.len() == n && c.previous_v.len() == n;
        self.hist = History {
            a: c.acceleration.clone(),
            q_prev: if bdf { c.previous_q.clone() } else { Vec::new() },
            v_prev: if bdf { c.previous_v.clone() } else { Vec::new() },
            dt_prev: if bdf { c.previous_dt } else { 0.0 },
            ..History::default()
        };
        self.hist.mark(&state.q, &state.v);
        self.level = c.level.min(s.max_dt_halvings);
        Ok(())
    }

    /// Advance `state` by one step of `settings.dt`. On error `state` is unchanged.
    pub fn step(&mut self, model: &Model, state: &mut State) -> Result<StepStats, SolveError> {
        self.check(model, state)?;
        let t0 = Instant::now();
        let dt = self.settings.dt;
        let mut stats = StepStats { dt, min_substep: f64::INFINITY, ..Default::default() };
        // Work copies (buffers reused between steps: no allocation per step).
        let mut q = std::mem::take(&mut self.q_work);
        let mut v = std::mem::take(&mut self.v_work);
        let mut hist = std::mem::take(&mut self.hist_work);
        q.clone_from(&state.q);
        v.clone_from(&state.v);
        if !self.hist.belongs_to(&state.q, &state.v) {
            self.hist.clear();
        }
        hist.clone_from(&self.hist);
        let result = self.advance(model, &mut q, &mut v, &mut hist, state.time, &mut stats);
        if result.is_ok() {
            std::mem::swap(&mut state.q, &mut q);
            std::mem::swap(&mut state.v, &mut v);
            hist.mark(&state.q, &state.v);
            std::mem::swap(&mut self.hist, &mut hist);
        }
        self.q_work = q;
        self.v_work = v;
        self.hist_work = hist;
        match result {
            Ok(()) => {
                state.step += 1;
                state.time = (state.step as f64) * dt;
                stats.step = state.step;
                stats.time = state.time;
                stats.wall = t0.elapsed();
                Ok(stats)
            }
            Err((source, failed_dt)) => Err(SolveError::Step {
                step: state.step,
                time: state.time,
                dt: failed_dt,
                halvings: stats.dt_halvings,
                max_halvings: self.settings.max_dt_halvings,
                source: Box::new(source),
            }),
        }
    }

    /// Take `steps` steps, calling `observer` after each; stops at the first failure.
    pub fn run(
        &mut self,
        model: &Model,
        state: &mut State,
        steps: usize,
        mut observer: impl FnMut(&State, &StepStats),
    ) -> Result<RunReport, SolveError> {
        let t0 = Instant::now();
        let mut r = RunReport::default();
        // A start that a term refuses (a sheet inside an obstacle, crossing itself) is an
        // error before any step, not a failed first step.
        if steps > 0 && !self.hist.belongs_to(&state.q, &state.v) {
            self.check(model, state)?;
            model
                .check_start(&state.q, state.time)
                .map_err(|e| SolveError::Start { time: state.time, source: Box::new(e) })?;
        }
        for _ in 0..steps {
            let s = self.step(model, state)?;
            r.steps += 1;
            r.iterations += s.newton.iterations;
            r.max_iterations = r.max_iterations.max(s.newton.iterations);
            r.line_search_cuts += s.newton.line_search_cuts;
            r.factorization_fallbacks += s.newton.factorization_fallbacks;
            r.projection_fallbacks += s.newton.projection_fallbacks;
            r.reused_factorizations += s.newton.reused_factorizations;
            r.gradient_only_evaluations += s.newton.gradient_only_evaluations;
            r.dt_halvings += s.dt_halvings;
            r.substeps += s.substeps;
            r.rejected += s.rejected;
            r.time_assembly += s.newton.time_assembly;
            r.time_factorization += s.newton.time_factorization;
            r.time_solve += s.newton.time_solve;
            observer(state, &s);
        }
        r.wall = t0.elapsed();
        Ok(r)
    }

    fn check(&self, model: &Model, state: &State) -> Result<(), SolveError> {
        if model.n_dofs() != self.n_dofs || model.terms().len() != self.n_terms || model.n_free() != self.asm.n_free() {
            return Err(SolveError::Mismatch(format!(
                "stepper built for {} DOFs / {} terms / {} free DOFs, model has {} / {} / {}",
                self.n_dofs,
                self.n_terms,
                self.asm.n_free(),
                model.n_dofs(),
                model.terms().len(),
                model.n_free()
            )));
        }
        if state.q.len() != self.n_dofs || state.v.len() != self.n_dofs {
            return Err(SolveError::Mismatch(format!(
                "state has {} positions and {} velocities, the model {} DOFs",
                state.q.len(),
                state.v.len(),
                self.n_dofs
            )));
        }
        Ok(())
    }

    /// Advance `(q, v)` by `dt` in sub-steps of `dt / 2^level`: halved on failure (down to
    /// `max_dt_halvings`), doubled after [`REGROW_AFTER`] successes where the coarser grid
    /// allows.
    fn advance(
        &mut self,
        model: &Model,
        q: &mut [f64],
        v: &mut [f64],
        hist: &mut History,
        t0: f64,
        stats: &mut StepStats,
    ) -> Result<(), (NewtonError, f64)> {
        let dt = self.settings.dt;
        let levels = self.settings.max_dt_halvings;
        let total = 1u64 << levels;
        let mut done = 0u64;
        let mut level = self.level.min(levels);
        let mut streak = 0;
        while done < total {
            let h = dt / (1u64 << level) as f64;
            let control = self.settings.adaptive.map(|a| a.tol);
            if control.is_some() {
                self.q_save.clear();
                self.q_save.extend_from_slice(q);
                self.v_save.clear();
                self.v_save.extend_from_slice(v);
                self.hist_save.clone_from(hist);
                self.predict(model, q, v, hist, t0 + dt * done as f64 / total as f64, h).map_err(|e| (e, h))?;
            }
            let t = t0 + dt * done as f64 / total as f64;
            match self.solve_one(model, q, v, hist, t, h) {
                Ok(report) => {
                    stats.newton.absorb(&report);
                    let mut may_grow = true;
                    let est = control.map(|_| self.error_estimate(q, h));
                    let rejected = match (control, est) {
                        (Some(tol), Some(est)) => (est.is_nan() || est > tol) && level < levels,
                        _ => false,
                    };
                    if let Some(observe) = self.substep_observer.as_mut() {
                        observe(&Substep { time: t + h, dt: h, accepted: !rejected, q, v });
                    }
                    if rejected {
                        q.copy_from_slice(&self.q_save);
                        v.copy_from_slice(&self.v_save);
                        hist.clone_from(&self.hist_save);
                        stats.rejected += 1;
                        level += 1;
                        streak = 0;
                        continue;
                    }
                    if let (Some(tol), Some(est)) = (control, est) {
                        stats.error_estimate = stats.error_estimate.max(est);
                        let p = self.settings.scheme.order() as i32 + 1;
                        may_grow = est * 2f64.powi(p) < 0.5 * tol;
                    }
                    stats.substeps += 1;
                    stats.min_substep = stats.min_substep.min(h);
                    done += 1 << (levels - level);
                    streak += 1;
                    if may_grow && streak >= REGROW_AFTER && level > 0 && done.is_multiple_of(1 << (levels - level + 1))
                    {
                        level -= 1;
                        streak = 0;
                    }
                }
                Err(e) => {
                    stats.newton.absorb(&e.report);
                    // A singular system (a free rigid motion under load: a long update the system
                    // matrix does not resist) is so at any size; long updates it resists are cut
                    // in Newton, and their failures retried here with halved sub-steps.
                    if level >= levels || matches!(e.failure, NewtonFailure::SingularStep { .. }) {
                        return Err((e, h));
                    }
                    stats.dt_halvings += 1;
                    level += 1;
                    streak = 0;
                }
            }
        }
        self.level = level;
        Ok(())
    }

    /// The scheme's contact rule ([`Scheme::contact_at_end`]) if the model has contact terms.
    fn contact_rule(&self) -> Option<(f64, f64)> {
        self.settings.scheme.contact_at_end().filter(|_| self.contact.iter().any(|&c| c))
    }

    /// The explicit Taylor predictor of a sub-step of size `h` from `(q, v)` (error control):
    /// `q + h v` for first-order steps, `q + h v + h^2/2 a` for second-order ones, with the
    /// accelerations `a = (f_ext - dE/dq)/m` at `q` (Newmark: its own).
    fn predict(
        &mut self,
        model: &Model,
        q: &[f64],
        v: &[f64],
        hist: &mut History,
        t: f64,
        h: f64,
    ) -> Result<(), NewtonError> {
        let second = self.second_order_step(q, hist, h);
        self.start_history(model, q, v, hist, t, h)?;
        if second {
            set_state_data(model, q, v, t, h);
            if let Scheme::Newmark { .. } = self.settings.scheme {
                self.accel.copy_from_slice(&hist.a);
                if self.contact_rule().is_some() {
                    // The kept acceleration leaves contact out: add its acceleration at `q`.
                    self.grad_aux.fill(0.0);
                    Assembler::gradient_subset(model.terms(), &self.contact, q, &mut self.grad_aux)
                        .map_err(|e| evaluation_error(format!("error estimate: {e}")))?;
                    let m = model.masses();
                    for &d in self.asm.free_dofs() {
                        let mass = crate::model::dof_mass(m, d);
                        if mass > 0.0 {
                            self.accel[d] -= self.grad_aux[d] / mass;
                        }
                    }
                }
            } else {
                Assembler::gradient(model.terms(), q, &mut self.grad_aux)
                    .map_err(|e| evaluation_error(format!("error estimate: {e}")))?;
                let (f, m) = (force_at(model, &mut self.force, t), model.masses());
                for &d in self.asm.free_dofs() {
                    let mass = crate::model::dof_mass(m, d);
                    self.accel[d] =
                        if mass > 0.0 { (f[d] - self.grad_aux[d]) / mass - self.settings.damping * v[d] } else { 0.0 };
                }
            }
        }
        for &d in self.asm.free_dofs() {
            let a = if second { 0.5 * h * h * self.accel[d] } else { 0.0 };
            self.predictor[d] = q[d] + h * v[d] + a;
        }
        Ok(())
    }

    /// Whether a sub-step of size `h` from this history is of second order (BDF2 without its
    /// history takes an implicit-Euler step).
    fn second_order_step(&self, q: &[f64], hist: &History, h: f64) -> bool {
        match self.settings.scheme {
            Scheme::ImplicitEuler => false,
            Scheme::Bdf2 => hist.dt_prev == h && hist.q_prev.len() == q.len(),
            _ => true,
        }
    }

    /// The local error estimate (m) of the sub-step just taken, from its solution `q` and
    /// the predictor (see [`super::AdaptiveSettings`]).
    fn error_estimate(&self, q: &[f64], h: f64) -> f64 {
        // The order is that of the step taken: read from the history it started from.
        let second = self.second_order_step(q, &self.hist_save, h);
        let c = match self.settings.scheme {
            _ if !second => 0.5,
            Scheme::Newmark { beta, .. } => ((beta - 1.0 / 6.0).abs() / beta).max(1.0 / 12.0),
            Scheme::ImplicitMidpoint => 1.0 / 3.0,
            Scheme::Bdf2 => 4.0 / 7.0,
            Scheme::ImplicitEuler => 0.5,
        };
        c * self.asm.free_dofs().iter().map(|&d| (q[d] - self.predictor[d]).abs()).fold(0.0, crate::solve::max_nan)
    }

    /// Restart the scheme's history at `(q, v)` at time `t` where it needs it (Newmark: the
    /// accelerations `(f_ext - dE/dq)/m - c v` of the free DOFs, the step-dependent terms
    /// evaluated at the state's own velocity; zero where `m = 0`).
    fn start_history(
        &mut self,
        model: &Model,
        q: &[f64],
        v: &[f64],
        hist: &mut History,
        t: f64,
        dt: f64,
    ) -> Result<(), NewtonError> {
        if let Scheme::Newmark { .. } = self.settings.scheme {
            if hist.a.len() == q.len() {
                return Ok(());
            }
            set_state_data(model, q, v, t, dt);
            hist.a = vec![0.0; q.len()];
            // With contact at the end state, the acceleration kept is that of the other
            // forces (module docs of `scheme`, *Contact*).
            let r = if self.contact_rule().is_some() {
                self.grad.fill(0.0);
                Assembler::gradient_subset(model.terms(), &self.others, q, &mut self.grad)
            } else {
                Assembler::gradient(model.terms(), q, &mut self.grad)
            };
            r.map_err(|e| evaluation_error(format!("initial acceleration: {e}")))?;
            self.warm = None;
            let (f, m) = (force_at(model, &mut self.force, t), model.masses());
            for &d in self.asm.free_dofs() {
                let mass = crate::model::dof_mass(m, d);
                hist.a[d] = if mass > 0.0 { (f[d] - self.grad[d]) / mass - self.settings.damping * v[d] } else { 0.0 };
            }
        }
        Ok(())
    }

    /// IPC's gradient balance of the contact terms' stiffness at the solve start `q`
    /// ([`super::lag::balance_stiffness`]): the rest of the incremental potential's gradient
    /// is that of the other terms, the inertia `m/h^2 (q - target)` (`h`, with damping the
    /// combined target of inertia and damping) and minus the loads at `force_time`; the
    /// contact terms enter the merit with `weight` (the scheme's contact rule: `c w`).
    fn balance_stiffness(
        &mut self,
        model: &Model,
        q: &[f64],
        damped: bool,
        h: f64,
        force_time: f64,
        weight: f64,
    ) -> bool {
        let target = if damped { &self.combined_target } else { &self.target };
        let f = force_at(model, &mut self.force, force_time);
        let (free, masses) = (self.asm.free_dofs(), model.masses());
        super::lag::balance_stiffness(model, q, weight, |g| {
            if !super::lag::non_contact_gradient(model, q, g) {
                return false;
            }
            for &d in free {
                g[d] += crate::model::dof_mass(masses, d) / (h * h) * (q[d] - target[d]) - f[d];
            }
            true
        })
    }

    /// The largest fraction (in (0, 1]) of the change `self.start_dq` from `q` that every
    /// step-limiting term admits (1 without such terms).
    ///
    /// Moving terms (obstacles) are checked on the relative motion: their parts go from
    /// their place at `t_from` (s) to their place at `t_to` (s) meanwhile
    /// ([`crate::energy::ElasticTerm::path_limit`]).
    fn start_limit(&self, model: &Model, q: &[f64], t_from: f64, t_to: f64) -> f64 {
        model
            .terms()
            .iter()
            .filter(|t| t.limits_steps())
            .map(|t| t.path_limit(q, &self.start_dq, t_from, t_to))
            .fold(1.0, crate::solve::min_nan)
    }

    /// Continuous collision detection of the jump to Newton's first iterate (see the module
    /// docs, *Prescribed motion and contact*): the change from the sub-step's start `q` (all
    /// DOFs) to the moved DOFs' prescribed values (in `self.q`) and the predicted free DOFs
    /// (in `self.x`), checked by every step-limiting term along the straight path. A
    /// predictor that would pass through contact falls back to the start positions; a
    /// prescribed motion that would is an error naming it (the sub-step is then retried at
    /// half the size).
    ///
    /// `ends_at_twice`: the unknown is implicit midpoint's `y`, whose step ends at `2 y - q`:
    /// the path checked is then `q -> 2 y - q`, the one its contact terms see. Moving
    /// obstacles go from their place at `t` to their place at `contact_time` (s), the time
    /// the contact terms are evaluated at (the end of the step, [`Scheme::contact_at_end`]).
    fn check_start(
        &mut self,
        model: &Model,
        q: &[f64],
        t: f64,
        dt: f64,
        contact_time: f64,
        ends_at_twice: bool,
    ) -> Result<(), NewtonError> {
        if !model.terms().iter().any(|t| t.limits_steps()) {
            return Ok(());
        }
        self.start_dq.clear();
        self.start_dq.resize(q.len(), 0.0);
        for d in moved_dofs(model) {
            self.start_dq[d] = self.q[d] - q[d];
        }
        let free = self.asm.free_dofs();
        for (i, &d) in free.iter().enumerate() {
            self.start_dq[d] = self.x[i] - q[d];
        }
        let twice = if ends_at_twice { 2.0 } else { 1.0 };
        self.start_dq.iter_mut().for_each(|d| *d *= twice);
        if self.start_limit(model, q, t, contact_time) >= 1.0 {
            return Ok(());
        }
        // The predictor's share: start the free DOFs where they are.
        if free.iter().any(|&d| self.start_dq[d] != 0.0) {
            for (i, &d) in free.iter().enumerate() {
                self.x[i] = q[d];
                self.start_dq[d] = 0.0;
            }
            if self.start_limit(model, q, t, contact_time) >= 1.0 {
                return Ok(());
            }
        }
        // Moving obstacles: carry the free nodes in front of them along.
        let movers: Vec<&dyn crate::energy::ElasticTerm> =
            model.terms().iter().map(|t| t.as_ref()).filter(|t| t.moves_in_time() && t.limits_steps()).collect();
        if !movers.is_empty() {
            let mut push = vec![0.0; q.len()];
            for m in &movers {
                m.push_guess(q, t, contact_time, &mut push);
            }
            if free.iter().any(|&d| push[d] != 0.0) {
                // The end state is carried by the push (the obstacle's motion up to the time
                // of the contact terms, the end of the step): the midpoint unknown by half.
                for (i, &d) in free.iter().enumerate() {
                    self.x[i] = q[d] + push[d] / twice;
                    self.start_dq[d] = push[d];
                }
                if self.start_limit(model, q, t, contact_time) >= 1.0 {
                    return Ok(());
                }
                for (i, &d) in free.iter().enumerate() {
                    self.x[i] = q[d];
                    self.start_dq[d] = 0.0;
                }
            }
        }
        // Name the motion (the first that is inadmissible on its own, else all together).
        let all = std::mem::take(&mut self.start_dq);
        self.start_dq.resize(all.len(), 0.0);
        let mut culprit = None;
        for (k, m) in model.motions().iter().enumerate() {
            self.start_dq.iter_mut().for_each(|x| *x = 0.0);
            for d in m.nodes.iter().flat_map(|&i| 3 * i..3 * i + 3) {
                self.start_dq[d] = all[d];
            }
            let s = self.start_limit(model, q, t, contact_time);
            if s < 1.0 {
                culprit = Some((k, m.nodes.len(), s));
                break;
            }
        }
        self.start_dq = all;
        let limit = self.start_limit(model, q, t, contact_time);
        let mover = movers.iter().find(|m| m.path_limit(q, &self.start_dq, t, contact_time) < 1.0);
        let which = match (culprit, mover) {
            (Some((k, n, s)), _) => format!(
                "prescribed motion boundary.move.{k} ({n} nodes; {s:.3} of its displacement admitted) would move \
                 its nodes into contact"
            ),
            (None, Some(m)) => format!(
                "the motion of obstacle term '{}' ({:.3} of it admitted, the sheet's nodes in front of it carried \
                 along) would move it into the sheet",
                m.name(),
                m.path_limit(q, &self.start_dq, t, contact_time)
            ),
            (None, None) => format!(
                "the prescribed motions together ({limit:.3} of their displacement admitted) would move their \
                 nodes into contact"
            ),
        };
        Err(evaluation_error(format!(
            "{which} between t = {} s and {} s (continuous collision detection of the step-limiting terms: a \
             moved node or a moving obstacle pushed into or through another primitive); the sub-step is retried \
             at half the size; to try: a smaller dt, a slower motion (a longer profile ramp) or a motion that \
             keeps clear of the sheet",
            super::format_time(t),
            super::format_time(t + dt)
        )))
    }

    /// One solve of the scheme, of size `dt` from `(q, v)` at time `t`, written back on
    /// success.
    fn solve_one(
        &mut self,
        model: &Model,
        q: &mut [f64],
        v: &mut [f64],
        hist: &mut History,
        t: f64,
        dt: f64,
    ) -> Result<NewtonReport, NewtonError> {
        let scheme = self.settings.scheme;
        self.start_history(model, q, v, hist, t, dt)?;
        let bdf = hist.dt_prev == dt && hist.q_prev.len() == q.len();
        let form = scheme.form(dt, bdf);
        scheme::target(scheme, hist, bdf, q, v, dt, self.asm.free_dofs(), &mut self.target);
        // Damping: m/(2 h^2) |y - y_tilde|^2 + c m alpha/2 |y - y_v|^2 is one quadratic
        // m/(2 h_eff^2) |y - y_hat|^2 (+ a constant).
        let c = self.settings.damping;
        let stepped = model.depends_on_step();
        let alpha = if c > 0.0 || stepped {
            let n = q.len();
            self.velocity_zero.resize(n, 0.0);
            self.combined_target.resize(n, 0.0);
            scheme::velocity_form(
                scheme,
                hist,
                bdf,
                q,
                v,
                &self.target,
                dt,
                self.asm.free_dofs(),
                &mut self.velocity_zero,
            )
        } else {
            0.0
        };
        let force_time = t + if scheme == Scheme::ImplicitMidpoint { 0.5 * dt } else { dt };
        // Contact at the end state (`Scheme::contact_at_end`): the contact terms read the end
        // time and, for the midpoint, the velocity form of the end state, v = (p - q)/dt.
        let rule = self.contact_rule();
        let end_form = rule.is_some_and(|(c, _)| c != 1.0);
        let contact_time = if rule.is_some() { t + dt } else { force_time };
        let moving = model.has_motion();
        if moving {
            self.moved.prepare(model, t, dt, force_time);
        }
        if stepped {
            // Step-dependent terms read the time of the forces and the velocity form (fixed
            // DOFs at rest in it, moved DOFs at their prescribed velocity) from the model's
            // step data.
            for (d, &free) in model.free_mask().iter().enumerate() {
                if !free {
                    self.velocity_zero[d] = q[d];
                }
            }
            for d in moved_dofs(model) {
                self.velocity_zero[d] = self.moved.unknown(scheme, q, d) - self.moved.force_v[d] / alpha;
            }
            model.step_data().update(|s| {
                (s.time, s.dt, s.alpha, s.load_factor) = (force_time, dt, alpha, 1.0);
                s.lag.clear();
                s.velocity_origin.clone_from(&self.velocity_zero);
                if end_form {
                    // The end state's form: p - q over dt on every DOF (the mean velocity, which
                    // the midpoint's own form gives too, alpha (y - q) = (p - q)/dt).
                    (s.time, s.alpha) = (contact_time, 1.0 / dt);
                    s.velocity_origin.clear();
                    s.velocity_origin.extend_from_slice(q);
                }
                s.start.clear();
                s.start.extend_from_slice(q);
            });
        }
        let h_eff = if c > 0.0 {
            let (k1, k2) = (1.0 / (form.h * form.h), c * alpha);
            for &d in self.asm.free_dofs() {
                self.combined_target[d] = (k1 * self.target[d] + k2 * self.velocity_zero[d]) / (k1 + k2);
            }
            1.0 / (k1 + k2).sqrt()
        } else {
            form.h
        };
        // `self.q` still holds the fixed DOFs of the last solve and `self.x` its solution.
        for (i, &d) in self.asm.free_dofs().iter().enumerate() {
            self.q[d] = self.x[i];
        }
        // Terms may change their objective before the solve (adaptive contact stiffness).
        let changed = model.begin_solve(q);
        let weight = rule.map_or(1.0, |(chain, w)| chain * w);
        let changed = self.balance_stiffness(model, q, c > 0.0, h_eff, force_time, weight) | changed;
        // Step-dependent terms change between steps: nothing of the last solve carries over.
        let warm = self.settings.warm_start
            && !stepped
            && !changed
            && !moving
            && self.settings.predictor == Predictor::Previous
            && self.warm.is_some_and(|(h, _)| h == h_eff)
            && self.q.as_slice() == &*q;
        let start = match self.warm.take() {
            Some((_, start)) if warm => start,
            _ => Start::Cold,
        };
        self.q.copy_from_slice(q);
        for d in moved_dofs(model) {
            self.q[d] = self.moved.unknown(scheme, q, d);
        }
        for (i, &d) in self.asm.free_dofs().iter().enumerate() {
            self.x[i] = match self.settings.predictor {
                Predictor::Previous => q[d],
                Predictor::Velocity => q[d] + form.guess_dt * v[d],
            };
        }
        if moving || self.settings.predictor == Predictor::Velocity || model.terms().iter().any(|t| t.moves_in_time()) {
            self.check_start(model, q, t, dt, contact_time, scheme == Scheme::ImplicitMidpoint)?;
        }
        let inertia =
            Inertia { target: if c > 0.0 { &self.combined_target } else { &self.target }, h: h_eff, dt, masses: None };
        let others_step = (end_form && stepped).then(|| StepSwap {
            time: force_time,
            alpha,
            velocity_origin: std::mem::take(&mut self.velocity_zero),
        });
        let end_state = rule.map(|(chain, weight)| EndState {
            contact: &self.contact,
            others: &self.others,
            chain,
            weight,
            others_step,
        });
        let mut obj = FemObjective::new(model, &mut self.asm, &mut self.q, &mut self.grad, q, 1.0, Some(inertia));
        obj.end_state = end_state;
        obj.f_ext = force_at(model, &mut self.force, force_time);
        obj.elastic = self.elastic;
        // After a solve that ended at an evaluated iterate, `grad` and `elastic` are that
        // iterate's, and the guess is that iterate.
        obj.elastic_current = start == Start::HessianCurrent;
        let result = self.newton.solve_from(&mut obj, &mut self.x, start);
        let (updates, tol) = (self.settings.friction_updates, self.settings.friction_tolerance);
        let result = result.and_then(|r| lagged_updates(&mut self.newton, &mut obj, &mut self.x, r, updates, tol));
        self.elastic = obj.elastic;
        if let Some(StepSwap { velocity_origin, .. }) = obj.end_state.take().and_then(|e| e.others_step) {
            self.velocity_zero = velocity_origin;
        }
        let report = result?;
        if report.hessian_at_solution {
            self.warm = Some((h_eff, Start::HessianCurrent));
        } else if report.factorization_at_solution {
            self.warm = Some((h_eff, Start::FactorizationCurrent));
        }
        if let (Scheme::Newmark { .. }, Some(_)) = (scheme, rule) {
            for (i, &d) in self.asm.free_dofs().iter().enumerate() {
                self.q[d] = self.x[i];
            }
            // Newmark keeps the acceleration of the other forces: its `a' = (q' - y_tilde) /
            // (beta dt^2)` holds `w` times the contact's, taken out after the update.
            self.grad_aux.fill(0.0);
            Assembler::gradient_subset(model.terms(), &self.contact, &self.q, &mut self.grad_aux)
                .map_err(|e| evaluation_error(format!("contact force at the solution: {e}")))?;
        }
        scheme::update(scheme, hist, bdf, q, v, &self.x, &self.target, dt, self.asm.free_dofs());
        if let (Scheme::Newmark { .. }, Some((_, w))) = (scheme, rule) {
            let m = model.masses();
            for &d in self.asm.free_dofs() {
                let mass = crate::model::dof_mass(m, d);
                if mass > 0.0 {
                    hist.a[d] += w * self.grad_aux[d] / mass;
                }
            }
        }
        for d in moved_dofs(model) {
            (q[d], v[d]) = (self.moved.end_q[d], self.moved.end_v[d]);
        }
        Ok(report)
    }
}

/// The lagged friction updates after a converged solve ([`super::lag`]): up to `updates`
/// times, re-lag at the solution in `x` (with the fixed DOFs of `obj.q`) and, if the lagged
/// normal forces changed by more than `tol` (relative), solve again from it; stops when a
/// solve needs no update. The reports are summed into `report`.
fn lagged_updates(
    newton: &mut Newton,
    obj: &mut FemObjective<'_>,
    x: &mut [f64],
    mut report: NewtonReport,
    updates: u32,
    tol: f64,
) -> Result<NewtonReport, NewtonError> {
    let mut previous = Vec::new();
    let mut lag = Vec::new();
    for _ in 0..updates {
        for (&d, &xi) in obj.asm.free_dofs().iter().zip(x.iter()) {
            obj.q[d] = xi;
        }
        // The contact terms see the end state p = c y - (c - 1) q_n under the scheme's
        // contact rule (implicit midpoint): their lag is taken there.
        lag.clear();
        match obj.end_state.as_ref().map(|e| e.chain).filter(|&c| c != 1.0) {
            Some(c) => lag.extend(obj.q.iter().zip(obj.q_ref).map(|(y, q0)| c * y - (c - 1.0) * q0)),
            None => lag.extend_from_slice(obj.q),
        }
        match super::lag::relag(obj.model, &lag, &mut previous) {
            Some(change) if change > tol => {}
            _ => break,
        }
        obj.elastic_current = false;
        let again = newton.solve_from(obj, x, Start::Cold)?;
        let done = again.iterations == 0;
        report.absorb(&again);
        if done {
            break;
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::TermSpec;
    use crate::mesh::generate;
    use crate::model::{MassSpec, Material};

    fn model() -> Model {
        let mesh = generate::rectangle(4, 3, 0.03, 0.02, generate::Diagonal::UnionJack).unwrap();
        Model::builder(mesh, Material::new(1e7, 1e-3))
            .term(TermSpec::new("stretch"))
            .term(TermSpec::new("bend"))
            .mass(MassSpec::Total(0.01))
            .gravity([0.0, 0.0, -9.81])
            .fix_nodes([0, 4, 8])
            .fix_dofs([4]) // y of node 1
            .build()
            .unwrap()
    }

    #[test]
    fn predictors_reach_the_same_solution_and_fixed_dofs_stay() {
        let m = model();
        let mut finals = Vec::new();
        for predictor in [Predictor::Previous, Predictor::Velocity] {
            let newton = crate::solve::NewtonSettings { rtol: 1e-13, ..Default::default() };
            let s = StepSettings { dt: 0.005, predictor, newton, ..Default::default() };
            let mut stepper = Stepper::new(&m, s).unwrap();
            let mut st = m.initial_state();
            stepper.run(&m, &mut st, 20, |_, _| {}).unwrap();
            assert_eq!(st.q[3 * 4..3 * 4 + 3], m.initial_positions()[3 * 4..3 * 4 + 3]);
            assert_eq!((st.q[4], st.v[4]), (m.initial_positions()[4], 0.0));
            assert!((st.time - 0.1).abs() < 1e-15);
            finals.push(st.q);
        }
        let scale =
            finals[0].iter().zip(m.initial_positions()).map(|(a, b)| (a - b).abs()).fold(0.0, crate::solve::max_nan);
        let diff = finals[0].iter().zip(&finals[1]).map(|(a, b)| (a - b).abs()).fold(0.0, crate::solve::max_nan);
        assert!(scale > 1e-4 && diff < 1e-10 * scale, "diff {diff}, scale {scale}");
    }

    /// Reusing the previous step's Hessian (`relative`, `sum`) or factorization (`seed`)
    /// saves one assembly per step and keeps the trajectory: to round-off where the Hessian
    /// is exact, within the tolerance for the seed's modified first update. Touching the
    /// state between steps, or changing nothing, is detected.
    #[test]
    fn reusing_the_previous_hessian_keeps_the_trajectory() {
        let m = model();
        let criteria = [
            crate::solve::NewtonSettings { rtol: 1e-12, ..Default::default() },
            crate::solve::NewtonSettings { criterion: crate::solve::Criterion::Sum, tol: 1e-9, ..Default::default() },
            crate::solve::NewtonSettings {
                criterion: crate::solve::Criterion::SumThenUpdate,
                tol: 1e-9,
                ..Default::default()
            },
        ];
        for (c, newton) in criteria.into_iter().enumerate() {
            let mut runs = Vec::new();
            for warm_start in [false, true] {
                let s = StepSettings { dt: 0.005, newton, warm_start, ..Default::default() };
                let mut stepper = Stepper::new(&m, s).unwrap();
                let mut st = m.initial_state();
                let r = stepper.run(&m, &mut st, 20, |_, _| {}).unwrap();
                runs.push((st.q, r));
            }
            let (cold, warm) = (&runs[0].1, &runs[1].1);
            assert_eq!(cold.gradient_only_evaluations, 0);
            assert_eq!(warm.gradient_only_evaluations, 19, "criterion {c}: {warm:?}");
            if c == 2 {
                assert_eq!(warm.reused_factorizations, 19, "{warm:?}");
            } else {
                assert_eq!(warm.reused_factorizations, 0);
                assert_eq!(warm.iterations, cold.iterations);
            }
            let scale = runs[0]
                .0
                .iter()
                .zip(m.initial_positions())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, crate::solve::max_nan);
            let diff = runs[0].0.iter().zip(&runs[1].0).map(|(a, b)| (a - b).abs()).fold(0.0, crate::solve::max_nan);
            // Relative: the reused Hessian, gradient and energy are the cold start's, bit for bit.
            let tol = if c == 0 { 0.0 } else { 1e-8 };
            assert!(scale > 1e-4 && diff <= tol * scale, "criterion {c}: diff {diff}, scale {scale}");
        }
        // A state changed between steps (here: nudged) is not the previous solution: cold start.
        let mut stepper = Stepper::new(&m, StepSettings { dt: 0.005, ..Default::default() }).unwrap();
        let mut st = m.initial_state();
        let a = stepper.step(&m, &mut st).unwrap();
        st.q[5] += 1e-9;
        let b = stepper.step(&m, &mut st).unwrap();
        let c = stepper.step(&m, &mut st).unwrap();
        let g = |s: &StepStats| s.newton.gradient_only_evaluations;
        assert_eq!((g(&a), g(&b), g(&c)), (0, 0, 1));
    }

    /// Two threads (parallel assembly, two-ended band factorization) give the serial
    /// trajectory bit for bit, on a strip long enough for the band to be split.
    #[test]
    fn parallel_steps_are_bit_identical_to_serial() {
        let mesh = generate::rectangle(40, 3, 0.2, 0.01, generate::Diagonal::Alternating).unwrap();
        let clamped: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x <= 1e-12).collect();
        let m = Model::builder(mesh, Material::new(1e7, 1e-3))
            .term(TermSpec::new("stretch"))
            .term(TermSpec::new("bend"))
            .mass(MassSpec::Total(0.01))
            .gravity([0.0, 0.0, -9.81])
            .fix_nodes(clamped)
            .build()
            .unwrap();
        let mut finals = Vec::new();
        for parallel in [false, true] {
            let s = StepSettings {
                dt: 0.005,
                parallel: crate::parallel::Parallelism { assembly: parallel, factorization: parallel },
                ..Default::default()
            };
            let mut stepper = Stepper::new(&m, s).unwrap();
            let mut st = m.initial_state();
            stepper.run(&m, &mut st, 10, |_, _| {}).unwrap();
            assert_eq!(stepper.newton.linear_kind(), Some(crate::solve::FactorKind::Band));
            assert!(stepper.newton.band_is_split(), "the strip's band should be split");
            finals.push(st.q);
        }
        let moved =
            finals[0].iter().zip(m.initial_positions()).map(|(a, b)| (a - b).abs()).fold(0.0, crate::solve::max_nan);
        assert!(moved > 1e-4, "the strip sags: {moved} m");
        assert!(finals[0].iter().zip(&finals[1]).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn mismatched_state_and_bad_settings_are_errors() {
        let m = model();
        let e = Stepper::new(&m, StepSettings { dt: 0.0, ..Default::default() }).err().unwrap();
        assert!(e.to_string().contains("dt = 0 s is invalid"), "{e}");
        let mut s = StepSettings::default();
        s.newton.criterion = crate::solve::Criterion::SumThenUpdate;
        assert!(Stepper::new(&m, s).err().unwrap().to_string().contains("newton.tol = 0"));
        let mut stepper = Stepper::new(&m, StepSettings::default()).unwrap();
        let mut st = m.initial_state();
        st.v.pop();
        assert!(matches!(stepper.step(&m, &mut st), Err(SolveError::Mismatch(_))));
    }
}
