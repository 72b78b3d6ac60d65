//! Static equilibrium: `dE/dq(q) = lambda f_ext` on the free DOFs, by Newton with line search
//! on the potential energy `E(q) - lambda f_ext . (q - q_start)`, with the load factor
//! `lambda` ramped over [`StaticSettings::load_steps`] steps (each solved to convergence
//! from the previous solution). Masses and velocities play no part.
//!
//! **Profiles of time.** A static solve is at one time, [`StaticSettings::time`] (default 0):
//! the loads are `f_ext(time) = sum_k s_k(time) f_k`, and each prescribed motion places its
//! nodes at profile value `lambda s(time)` (load step `lambda`: the translation or angle is
//! ramped with the loads). Scenes without profiles and motions solve as before. To follow a
//! profile through a sequence of equilibria, solve at several `time`s (e.g. `--set
//! static.time=..`), each from the last solution.
//!
//! **Adaptive increments.** A load increment whose solve fails is retried as two halves, down
//! to `1 / (load_steps 2^max_load_cuts)` of the load ([`StaticSettings::max_load_cuts`],
//! default 8); after two successes in a row the increment doubles again where that lands on
//! the coarser grid, so every requested load step is still reached exactly.
//!
//! **Proximal relaxation.** When even the smallest increment fails (typically a mechanism: a
//! sheet hung from one line of pinned nodes must swing through 90 degrees whatever the load,
//! and its flat start has no stiffness against that swing), the requested load step is
//! solved by proximal steps instead: each minimizes `E(q) - lambda f_ext . q + sum m/(2 h^2)
//! |q - q_k|^2` from the last iterate `q_k` (well posed for small `h`; `m`: the model's masses,
//! 1 kg per node if it has none), `h` doubling after each success and quartered after a
//! failure, and a plain Newton solve is tried whenever the proximal steps have nearly stopped
//! moving; the equilibrium it converges to is the result. Counted in
//! [`StaticReport::relaxation_steps`].

use super::objective::{FemObjective, Inertia};
use super::{SolveError, StaticSettings};
use crate::assembly::Assembler;
use crate::model::Model;
use crate::solve::{Newton, NewtonFailure, NewtonReport, Start};
use std::time::{Duration, Instant};

/// Statistics of a static solve.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StaticReport {
    /// Newton statistics per load increment solved (a requested load step cut into smaller
    /// increments has one entry per increment, a relaxed one an entry per proximal step).
    pub load_steps: Vec<NewtonReport>,
    /// Load increments that failed and were retried as two halves.
    pub load_cuts: u32,
    /// Proximal relaxation steps (0 unless the smallest increment failed).
    pub relaxation_steps: usize,
    /// Potential energy at the solution (J), loads referenced to the initial positions of
    /// the model ([`Model::potential_energy`]).
    pub potential_energy: f64,
    /// Wall time.
    pub wall: Duration,
}

impl StaticReport {
    /// Newton iterations over all load steps.
    pub fn iterations(&self) -> usize {
        self.load_steps.iter().map(|r| r.iterations).sum()
    }
}

/// Static equilibrium solver of one model (pattern and symbolic factorization set up once).
pub struct StaticSolver {
    settings: StaticSettings,
    asm: Assembler,
    newton: Newton,
    n_terms: usize,
    q: Vec<f64>,
    grad: Vec<f64>,
    x: Vec<f64>,
    /// The last converged free positions (restored when an increment fails).
    x_save: Vec<f64>,
    /// The positions of the last converged load step (m), for the jump check.
    q_prev: Vec<f64>,
    /// `f_ext(time)` when loads vary in time.
    force: Vec<f64>,
    /// Called after every converged load increment ([`StaticSolver::set_load_step_observer`]).
    observer: Option<LoadStepObserver>,
}

/// What [`StaticSolver::set_load_step_observer`] calls: with the load factor reached and the
/// positions (m, every DOF) of the converged increment.
pub type LoadStepObserver = Box<dyn FnMut(f64, &[f64]) + Send + Sync>;

impl StaticSolver {
    /// Set up for `model`; checks the settings.
    pub fn new(model: &Model, settings: StaticSettings) -> Result<Self, SolveError> {
        settings.validate()?;
        let (asm, newton) = super::solver_parts(model, settings.newton, settings.parallel);
        let n = model.n_dofs();
        Ok(Self {
            settings,
            newton,
            n_terms: model.terms().len(),
            q: vec![0.0; n],
            q_prev: Vec::new(),
            grad: vec![0.0; n],
            x: vec![0.0; asm.n_free()],
            x_save: vec![0.0; asm.n_free()],
            force: Vec::new(),
            observer: None,
            asm,
        })
    }

    /// Call `observer` after every converged load increment of later solves (the cut ones
    /// and those of proximal relaxation's final solve too) with its load factor and
    /// positions; `None` removes it. For checks of every state the solver produced (tests:
    /// every load step collision-free).
    pub fn set_load_step_observer(&mut self, observer: Option<LoadStepObserver>) {
        self.observer = observer;
    }

    /// Hand the converged increment at load factor `lambda` to the observer.
    fn observe(&mut self, lambda: f64) {
        if let Some(observe) = self.observer.as_mut() {
            for (i, &d) in self.asm.free_dofs().iter().enumerate() {
                self.q[d] = self.x[i];
            }
            observe(lambda, &self.q);
        }
    }

    /// `Some(error)` if the jump of the moved DOFs from the last converged load step
    /// (`self.q_prev`) to their values at load factor `lambda` (in `self.q`) is not admitted
    /// by every step-limiting term along the straight path (it would push a moved node into
    /// or through another primitive or an obstacle).
    fn jump_error(&self, model: &Model, lambda: f64) -> Option<crate::solve::NewtonError> {
        let limiting: Vec<_> = model.terms().iter().filter(|t| t.limits_steps()).collect();
        if limiting.is_empty() || self.q_prev.len() != self.q.len() {
            return None;
        }
        let dq: Vec<f64> = self.q.iter().zip(&self.q_prev).map(|(a, b)| a - b).collect();
        let s = limiting.iter().map(|t| t.step_limit(&self.q_prev, &dq)).fold(1.0, crate::solve::min_nan);
        (s < 1.0).then(|| {
            super::stepper::evaluation_error(format!(
                "the prescribed motions' step to load factor {lambda} would move their nodes into contact \
                 ({s:.3} of it admitted by continuous collision detection); the load step is cut; to try: more \
                 static.load_steps or a motion that keeps the moved nodes clear"
            ))
        })
    }

    /// Solve for equilibrium under the full loads starting from `q` (m, 3N; fixed DOFs keep
    /// their values), overwritten with the solution. On error `q` is unchanged.
    pub fn solve(&mut self, model: &Model, q: &mut [f64]) -> Result<StaticReport, SolveError> {
        if q.len() != model.n_dofs()
            || model.n_free() != self.asm.n_free()
            || q.len() != self.q.len()
            || model.terms().len() != self.n_terms
        {
            return Err(SolveError::Mismatch(format!(
                "static solver built for {} DOFs ({} free, {} terms), model has {} ({} free, {} terms), q has {}",
                self.q.len(),
                self.asm.n_free(),
                self.n_terms,
                model.n_dofs(),
                model.n_free(),
                model.terms().len(),
                q.len()
            )));
        }
        let t0 = Instant::now();
        let q_start = q.to_vec();
        let time = self.settings.time;
        if model.depends_on_step() {
            // A static solve: at `time`, nothing moves (every dissipation potential vanishes).
            model.step_data().update(|s| {
                (s.time, s.dt, s.alpha) = (time, 0.0, 0.0);
                s.lag.clear();
                s.start.clone_from(&q_start);
                s.velocity_origin.clone_from(&q_start);
            });
        }
        self.q.copy_from_slice(q);
        for (i, &d) in self.asm.free_dofs().iter().enumerate() {
            self.x[i] = q[d];
        }
        let n = self.settings.load_steps;
        let levels = self.settings.max_load_cuts;
        let per_step = 1u64 << levels;
        let mut report = StaticReport::default();
        // Loads do not depend on the positions, so the Hessian at one increment's solution
        // is the next increment's at its guess (that solution).
        let mut start = Start::Cold;
        let mut elastic = 0.0;
        if model.loads_vary() {
            self.force.resize(q.len(), 0.0);
            model.external_force_at(time, &mut self.force);
        }
        let moving = model.has_motion();
        let stepped = model.depends_on_step();
        // Progress in units of 1 / (n 2^levels) of the load.
        let mut done = 0u64;
        let mut level = 0u32;
        let mut streak = 0;
        while done < n as u64 * per_step {
            let next = done + (1 << (levels - level));
            let lambda = next as f64 / (n as u64 * per_step) as f64;
            if moving {
                // The moved DOFs change with the load factor: no Hessian carries over.
                for (i, &d) in self.asm.free_dofs().iter().enumerate() {
                    self.q[d] = self.x[i];
                }
                self.q_prev.clone_from(&self.q);
                let reached = done as f64 / (n as u64 * per_step) as f64;
                model.prescribed_positions(time, reached, &mut self.q_prev);
                model.prescribed_positions(time, lambda, &mut self.q);
                start = Start::Cold;
            }
            if stepped {
                // Step-dependent terms (pressure, actuation) are ramped with the loads.
                model.step_data().update(|s| s.load_factor = lambda);
                start = Start::Cold;
            }
            // Terms may change their objective before the solve (adaptive contact stiffness).
            for (i, &d) in self.asm.free_dofs().iter().enumerate() {
                self.q[d] = self.x[i];
            }
            if model.begin_solve(&self.q) {
                start = Start::Cold;
            }
            // IPC's gradient balance of the contact stiffness against `E - lambda f_ext`.
            let f = if model.loads_vary() { &self.force[..] } else { model.external_force() };
            let (q_now, free) = (&self.q, self.asm.free_dofs());
            if super::lag::balance_stiffness(model, q_now, 1.0, |g| {
                super::lag::non_contact_gradient(model, q_now, g) && {
                    free.iter().for_each(|&d| g[d] -= lambda * f[d]);
                    true
                }
            }) {
                start = Start::Cold;
            }
            // The moved nodes' jump to this load level, checked by continuous collision
            // detection of every step-limiting term: a jump into contact is a failed load
            // step (cut, never relaxed through).
            let jump = if moving { self.jump_error(model, lambda) } else { None };
            let blocked = jump.is_some();
            let mut obj = FemObjective::new(model, &mut self.asm, &mut self.q, &mut self.grad, &q_start, lambda, None);
            if model.loads_vary() {
                obj.f_ext = &self.force;
            }
            obj.elastic = elastic;
            obj.elastic_current = start == Start::HessianCurrent;
            self.x_save.clone_from(&self.x);
            let result = match jump {
                Some(e) => Err(e),
                None => self.newton.solve_from(&mut obj, &mut self.x, start),
            };
            elastic = obj.elastic;
            match result {
                Ok(r) => {
                    start = if r.hessian_at_solution { Start::HessianCurrent } else { Start::Cold };
                    report.load_steps.push(r);
                    self.observe(lambda);
                    done = next;
                    streak += 1;
                    if streak >= 2 && level > 0 && done.is_multiple_of(1 << (levels - level + 1)) {
                        level -= 1;
                        streak = 0;
                    }
                }
                Err(source) => {
                    let singular = matches!(source.failure, NewtonFailure::SingularStep { .. });
                    if level >= levels && !singular && !blocked && self.settings.relaxation {
                        // The requested load step by proximal relaxation.
                        let target = done - done % per_step + per_step;
                        let lambda = target as f64 / (n as u64 * per_step) as f64;
                        self.x.clone_from(&self.x_save);
                        model.prescribed_positions(time, lambda, &mut self.q);
                        if stepped {
                            model.step_data().update(|s| s.load_factor = lambda);
                        }
                        if let Some(steps) = self.relax(model, &q_start, lambda, &mut report) {
                            self.observe(lambda);
                            report.relaxation_steps += steps;
                            done = target;
                            level = 0;
                            streak = 0;
                            start = Start::Cold;
                            continue;
                        }
                    }
                    // A singular system (a free rigid motion under load) is so at any load.
                    if level >= levels || singular {
                        self.x.clone_from(&self.x_save);
                        return Err(SolveError::Static {
                            load_step: (done / per_step) as usize + 1,
                            load_steps: n,
                            load_factor: done as f64 / (n as u64 * per_step) as f64,
                            cuts: report.load_cuts,
                            max_cuts: levels,
                            source: Box::new(source),
                        });
                    }
                    // Back to the last converged solution, half the increment.
                    self.x.clone_from(&self.x_save);
                    start = Start::Cold;
                    report.load_cuts += 1;
                    level += 1;
                    streak = 0;
                }
            }
        }
        for (i, &d) in self.asm.free_dofs().iter().enumerate() {
            q[d] = self.x[i];
        }
        model.prescribed_positions(time, 1.0, q);
        report.potential_energy = model.potential_energy(q);
        report.wall = t0.elapsed();
        Ok(report)
    }

    /// Proximal relaxation to equilibrium at load factor `lambda` from `self.x` (see the
    /// module docs); on success `self.x` is the equilibrium and the number of proximal steps
    /// is returned, on failure `self.x` is unchanged.
    fn relax(&mut self, model: &Model, q_start: &[f64], lambda: f64, report: &mut StaticReport) -> Option<usize> {
        const MAX_STEPS: usize = 400;
        let x0 = self.x.clone();
        let unit;
        let masses = if model.masses().iter().any(|&m| m > 0.0) {
            model.masses()
        } else {
            unit = vec![1.0; model.n_nodes()];
            &unit
        };
        let length = model.length_scale();
        let mut target = self.q.clone();
        let mut h = 1e-2;
        let mut since_try = 0;
        for step in 1..=MAX_STEPS {
            for (i, &d) in self.asm.free_dofs().iter().enumerate() {
                target[d] = self.x[i];
            }
            let before = self.x.clone();
            let inertia = Some(Inertia { target: &target, h, dt: h, masses: Some(masses) });
            let mut obj =
                FemObjective::new(model, &mut self.asm, &mut self.q, &mut self.grad, q_start, lambda, inertia);
            if model.loads_vary() {
                obj.f_ext = &self.force;
            }
            match self.newton.solve(&mut obj, &mut self.x) {
                Ok(r) => {
                    report.load_steps.push(r);
                    let moved = self.x.iter().zip(&before).map(|(a, b)| (a - b).abs()).fold(0.0, crate::solve::max_nan);
                    h = (2.0 * h).min(1e6);
                    since_try += 1;
                    if moved < 1e-4 * length || since_try >= 8 {
                        since_try = 0;
                        let mut obj =
                            FemObjective::new(model, &mut self.asm, &mut self.q, &mut self.grad, q_start, lambda, None);
                        if model.loads_vary() {
                            obj.f_ext = &self.force;
                        }
                        let from = self.x.clone();
                        match self.newton.solve(&mut obj, &mut self.x) {
                            Ok(r) => {
                                report.load_steps.push(r);
                                return Some(step);
                            }
                            Err(_) => self.x.copy_from_slice(&from),
                        }
                    }
                }
                Err(_) => {
                    self.x.copy_from_slice(&before);
                    h *= 0.25;
                    if h < 1e-10 {
                        break;
                    }
                }
            }
        }
        self.x.copy_from_slice(&x0);
        None
    }
}
