//! Static equilibrium: `dE/dq(q) = lambda f_ext` on the free DOFs, by Newton with line search
//! on the potential energy `E(q) - lambda f_ext . (q - q_start)`, with the load factor
//! `lambda` ramped over [`StaticSettings::load_steps`] steps (each solved to convergence
//! from the previous solution). Masses and velocities play no part.

use super::objective::FemObjective;
use super::{SolveError, StaticSettings};
use crate::assembly::Assembler;
use crate::model::Model;
use crate::solve::{Newton, NewtonReport, Start};
use std::time::{Duration, Instant};

/// Statistics of a static solve.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StaticReport {
    /// Newton statistics per load step.
    pub load_steps: Vec<NewtonReport>,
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
}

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
            grad: vec![0.0; n],
            x: vec![0.0; asm.n_free()],
            asm,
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
        self.q.copy_from_slice(q);
        for (i, &d) in self.asm.free_dofs().iter().enumerate() {
            self.x[i] = q[d];
        }
        let n = self.settings.load_steps;
        let mut report = StaticReport::default();
        // Loads do not depend on the positions, so the Hessian at one load step's solution
        // is the next load step's at its guess (that solution).
        let mut start = Start::Cold;
        let mut elastic = 0.0;
        for k in 1..=n {
            let mut obj = FemObjective {
                model,
                asm: &mut self.asm,
                q: &mut self.q,
                grad: &mut self.grad,
                q_ref: &q_start,
                lambda: k as f64 / n as f64,
                inertia: None,
                scale: 0.0,
                value_scale: 0.0,
                elastic,
                elastic_current: start == Start::HessianCurrent,
            };
            let result = self.newton.solve_from(&mut obj, &mut self.x, start);
            elastic = obj.elastic;
            match result {
                Ok(r) => {
                    start = if r.hessian_at_solution { Start::HessianCurrent } else { Start::Cold };
                    report.load_steps.push(r);
                }
                Err(source) => {
                    return Err(SolveError::Static { load_step: k, load_steps: n, source: Box::new(source) });
                }
            }
        }
        for (i, &d) in self.asm.free_dofs().iter().enumerate() {
            q[d] = self.x[i];
        }
        report.potential_energy = model.potential_energy(q);
        report.wall = t0.elapsed();
        Ok(report)
    }
}
