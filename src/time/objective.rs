//! The objectives of the solvers over the free DOFs: the incremental potential of a dynamic
//! scheme's step and the potential energy of statics.

use crate::assembly::Assembler;
use crate::energy::Projection;
use crate::model::Model;
use crate::solve::{EvalError, Objective};
use faer::sparse::SparseColMat;

/// Inertia data of one dynamic step: the term `sum_free m/(2 h^2) |q - target|^2`.
pub(crate) struct Inertia<'a> {
    /// The scheme's target `y_tilde` (m) (implicit Euler: `q_old + dt v_old`).
    pub target: &'a [f64],
    /// The scheme's effective step `h` (s) (implicit Euler: `dt`).
    pub h: f64,
    /// The step `dt` (s).
    pub dt: f64,
    /// Node masses (kg) of the inertia term instead of the model's (a static solve's
    /// proximal relaxation of a massless model).
    pub masses: Option<&'a [f64]>,
}

/// `phi(q) = E(q) + sum_free m/(2 h^2) |q - target|^2 - lambda f_ext . (q - q_ref)`
/// (dynamic), or without the inertia sum (static), over the free DOFs `x`; fixed DOFs are
/// held at `q_ref`'s values.
pub(crate) struct FemObjective<'a> {
    pub model: &'a Model,
    pub asm: &'a mut Assembler,
    /// Full positions buffer; fixed DOFs hold their prescribed values.
    pub q: &'a mut [f64],
    /// Full gradient buffer.
    pub grad: &'a mut [f64],
    /// Reference positions of the work term (m): `q_old` (dynamic) or the initial positions.
    pub q_ref: &'a [f64],
    /// Load factor.
    pub lambda: f64,
    /// The external force (N, 3N entries) of this solve (default the model's
    /// [`Model::external_force`]; the solvers set `f_ext(t)` when loads vary in time).
    pub f_ext: &'a [f64],
    pub inertia: Option<Inertia<'a>>,
    pub scale: f64,
    pub value_scale: f64,
    /// Elastic energy (J) at the last evaluation; `grad` holds its gradient.
    pub elastic: f64,
    /// The next [`Objective::evaluate_gradient`] is at the positions of the last evaluation
    /// (`q` unchanged since, as is `grad`): reuse `elastic` and `grad` (cleared when used).
    pub elastic_current: bool,
    /// The full update vector of [`Objective::step_limit`] (sized at its first use).
    update: Vec<f64>,
    /// The contact terms of a dynamic step evaluated at the step's end state (see
    /// [`EndState`]); `None`: every term at the unknown, weight 1.
    pub end_state: Option<EndState<'a>>,
    /// The end state `p = c q - (c - 1) q_ref` and its update `c dq` (full vectors).
    end: Vec<f64>,
    end_update: Vec<f64>,
}

/// The contact terms of a dynamic step at the step's end state (the scheme's rule,
/// [`super::scheme`]: contact forces held constant over the step at their end-state value).
///
/// The unknown `y` ends the step at `p = c y - (c - 1) q_ref` (implicit midpoint: `c = 2`,
/// `p = 2 y - q_n`; Newmark: `c = 1`, `p = y`); the contact terms enter the merit as
/// `w B(p)` (gradient `w c dB/dp`, Hessian `w c^2 d2B/dp2`), the other terms as `E(y)`.
pub(crate) struct EndState<'a> {
    /// The contact terms (by index in the model's list): the terms that limit Newton's
    /// updates (barriers, with their friction).
    pub contact: &'a [bool],
    /// The other terms (the complement of `contact`).
    pub others: &'a [bool],
    /// `c = dp/dy`.
    pub chain: f64,
    /// `w`, the contact terms' energy weight.
    pub weight: f64,
    /// The step data of the other terms (time of the forces, `alpha`, velocity origin),
    /// swapped into the model's step data while they are evaluated (the contact terms'
    /// data stays there otherwise); `None`: both groups read the same data.
    pub others_step: Option<StepSwap>,
}

/// The parts of [`crate::energy::StepData`] that differ between the two groups of
/// [`EndState`].
pub(crate) struct StepSwap {
    /// The time (s) of the forces.
    pub time: f64,
    /// `alpha` (1/s) of the velocity form.
    pub alpha: f64,
    /// `y_v` (m) of the velocity form.
    pub velocity_origin: Vec<f64>,
}

impl<'a> FemObjective<'a> {
    /// The objective of `model` at load factor `lambda`, with nothing evaluated yet.
    pub fn new(
        model: &'a Model,
        asm: &'a mut Assembler,
        q: &'a mut [f64],
        grad: &'a mut [f64],
        q_ref: &'a [f64],
        lambda: f64,
        inertia: Option<Inertia<'a>>,
    ) -> Self {
        Self {
            model,
            asm,
            q,
            grad,
            q_ref,
            lambda,
            f_ext: model.external_force(),
            inertia,
            scale: 0.0,
            value_scale: 0.0,
            elastic: 0.0,
            elastic_current: false,
            update: Vec::new(),
            end_state: None,
            end: Vec::new(),
            end_update: Vec::new(),
        }
    }
}

impl FemObjective<'_> {
    fn scatter(&mut self, x: &[f64]) {
        for (&d, &xi) in self.asm.free_dofs().iter().zip(x) {
            self.q[d] = xi;
        }
        if let Some(es) = &self.end_state
            && es.chain != 1.0
        {
            let c = es.chain;
            self.end.clear();
            self.end.extend(self.q.iter().zip(self.q_ref).map(|(y, q0)| c * y - (c - 1.0) * q0));
        }
    }

    /// Exchange the model's step data with the other terms' ([`EndState::others_step`]).
    fn swap_step(&mut self) {
        let Some(s) = self.end_state.as_mut().and_then(|e| e.others_step.as_mut()) else { return };
        self.model.step_data().update(|d| {
            std::mem::swap(&mut d.time, &mut s.time);
            std::mem::swap(&mut d.alpha, &mut s.alpha);
            std::mem::swap(&mut d.velocity_origin, &mut s.velocity_origin);
        });
    }

    /// The energy (J) of the terms at the current `q` (the contact terms at the end state,
    /// weighted, with an [`EndState`]), their gradient into `self.grad` (`gradient`) and
    /// their Hessian into the assembler (`hessian`, with `projection`).
    fn terms_at(&mut self, gradient: bool, hessian: Option<Projection>) -> Result<f64, EvalError> {
        let terms = self.model.terms();
        let err = |e: crate::assembly::NonFiniteError| EvalError(e.to_string());
        let Some(es) = &self.end_state else {
            return match hessian {
                Some(p) => self.asm.assemble_with(terms, self.q, self.grad, p).map_err(err),
                None if gradient => Assembler::gradient(terms, self.q, self.grad).map_err(err),
                None => Ok(Assembler::energy(terms, self.q)),
            };
        };
        let (contact, others, c, w) = (es.contact, es.others, es.chain, es.weight);
        let p: &[f64] = if c != 1.0 { &self.end } else { self.q };
        let contact_energy = match hessian {
            Some(proj) => self.asm.assemble_subset(terms, contact, p, self.grad, proj, true).map_err(err)?,
            None if gradient => {
                self.grad.fill(0.0);
                Assembler::gradient_subset(terms, contact, p, self.grad).map_err(err)?
            }
            None => Assembler::energy_subset(terms, contact, p),
        };
        if gradient {
            self.grad.iter_mut().for_each(|g| *g *= w * c);
        }
        if hessian.is_some() {
            self.asm.hessian_mut().val_mut().iter_mut().for_each(|h| *h *= w * c * c);
        }
        self.swap_step();
        let rest = match hessian {
            Some(proj) => self.asm.assemble_subset(terms, others, self.q, self.grad, proj, false),
            None if gradient => Assembler::gradient_subset(terms, others, self.q, self.grad),
            None => Ok(Assembler::energy_subset(terms, others, self.q)),
        };
        self.swap_step();
        Ok(rest.map_err(err)? + w * contact_energy)
    }

    /// (inertia potential, work, their magnitudes) at the current `q`.
    fn extra(&self) -> (f64, f64) {
        let f = self.f_ext;
        let m = self.inertia.as_ref().and_then(|i| i.masses).unwrap_or(self.model.masses());
        let mut kin = 0.0;
        let mut work = 0.0;
        for &d in self.asm.free_dofs() {
            work += self.lambda * f[d] * (self.q[d] - self.q_ref[d]);
            if let Some(i) = &self.inertia {
                let r = self.q[d] - i.target[d];
                kin += 0.5 * crate::model::dof_mass(m, d) / (i.h * i.h) * r * r;
            }
        }
        (kin, work)
    }
}

impl FemObjective<'_> {
    /// The free residual into `g` from the full elastic gradient in `self.grad`; returns the
    /// force scale (largest |elastic|, |external| or |inertial| force component).
    fn residual(&self, g: &mut [f64]) -> f64 {
        let f = self.f_ext;
        let m = self.inertia.as_ref().and_then(|i| i.masses).unwrap_or(self.model.masses());
        let mut scale = 0.0f64;
        for (i, &d) in self.asm.free_dofs().iter().enumerate() {
            let fe = self.lambda * f[d];
            let mut gi = self.grad[d] - fe;
            let mut s = self.grad[d].abs().max(fe.abs());
            if let Some(inr) = &self.inertia {
                let a = crate::model::dof_mass(m, d) / (inr.h * inr.h) * (self.q[d] - inr.target[d]);
                gi += a;
                s = s.max(a.abs());
            }
            g[i] = gi;
            scale = scale.max(s);
        }
        scale
    }
}

impl FemObjective<'_> {
    /// [`Objective::evaluate`] with the stencil Hessians as `projection` asks.
    fn evaluate_as(&mut self, x: &[f64], g: &mut [f64], projection: Projection) -> Result<f64, EvalError> {
        self.scatter(x);
        let e = self.terms_at(true, Some(projection))?;
        self.elastic = e;
        self.elastic_current = false;
        self.scale = self.residual(g);
        let m = self.inertia.as_ref().and_then(|i| i.masses).unwrap_or(self.model.masses());
        if let Some(inr) = &self.inertia {
            let inv = 1.0 / (inr.h * inr.h);
            let n = self.asm.n_free();
            for i in 0..n {
                let d = self.asm.free_dofs()[i];
                let slot = self.asm.diagonal_slots()[i];
                self.asm.hessian_mut().val_mut()[slot] += crate::model::dof_mass(m, d) * inv;
            }
        }
        let (kin, work) = self.extra();
        self.value_scale = e.abs() + kin + work.abs();
        Ok(e + kin - work)
    }
}

impl Objective for FemObjective<'_> {
    fn dim(&self) -> usize {
        self.asm.n_free()
    }

    fn value(&mut self, x: &[f64]) -> Result<f64, EvalError> {
        self.elastic_current = false;
        self.scatter(x);
        let e = self.terms_at(false, None)?;
        let (kin, work) = self.extra();
        Ok(e + kin - work)
    }

    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalError> {
        self.evaluate_as(x, g, Projection::AsConfigured)
    }

    fn evaluate_projected(&mut self, x: &[f64], g: &mut [f64]) -> Result<Option<f64>, EvalError> {
        self.evaluate_as(x, g, Projection::Forced).map(Some)
    }

    fn evaluate_gradient(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalError> {
        let e = if std::mem::take(&mut self.elastic_current) {
            // Same positions as the last evaluation: its elastic energy and gradient hold.
            debug_assert!(self.asm.free_dofs().iter().zip(x).all(|(&d, &xi)| self.q[d] == xi));
            self.elastic
        } else {
            self.scatter(x);
            self.terms_at(true, None)?
        };
        self.elastic = e;
        self.scale = self.residual(g);
        let (kin, work) = self.extra();
        self.value_scale = e.abs() + kin + work.abs();
        Ok(e + kin - work)
    }

    fn hessian(&self) -> &SparseColMat<usize, f64> {
        self.asm.hessian()
    }

    fn force_scale(&self) -> f64 {
        self.scale
    }

    fn length_scale(&self) -> f64 {
        self.model.length_scale()
    }

    fn value_scale(&self) -> f64 {
        self.value_scale
    }

    fn time_step(&self) -> Option<f64> {
        self.inertia.as_ref().map(|i| i.dt)
    }

    fn step_limit(&mut self, x: &[f64], dx: &[f64]) -> f64 {
        let terms = self.model.terms();
        if !terms.iter().any(|t| t.limits_steps()) {
            return 1.0;
        }
        self.scatter(x);
        self.update.resize(self.q.len(), 0.0);
        for (&d, &di) in self.asm.free_dofs().iter().zip(dx) {
            self.update[d] = di;
        }
        let limit = |q: &[f64], dq: &[f64]| {
            terms.iter().filter(|t| t.limits_steps()).map(|t| t.step_limit(q, dq)).fold(1.0, crate::solve::min_nan)
        };
        let Some(es) = self.end_state.as_ref().filter(|e| e.chain != 1.0) else {
            return limit(self.q, &self.update);
        };
        // The contact terms (every term that limits steps) see the end state p = c y - (c - 1)
        // q_n only, which moves by c dy: its path stays clear (implicit midpoint: issue 22 item
        // 3, guarding the midpoint alone accepted end states through an obstacle).
        let c = es.chain;
        self.end_update.clear();
        self.end_update.extend(self.update.iter().map(|d| c * d));
        limit(&self.end, &self.end_update)
    }
}
