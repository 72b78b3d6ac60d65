//! What a term may know of the solve it is evaluated in ([`StepData`]): the time, the
//! velocity at which the step's forces act, and the positions at the start of the step.
//!
//! Velocity-dependent forces (damping, drag), time-varying magnitudes (pressure, actuation,
//! moving obstacles) and lagged quantities (normals at the start of the step) are written as
//! stencils whose rest data depend on the solve ([`crate::energy::Stencil::STEP_DEPENDENT`],
//! [`crate::energy::Stencil::rest_in_step`]): the stencil's energy stays a pure function of
//! the coordinates, differentiated by AD like any other.
//!
//! The solvers write the data before each solve: the dynamic stepper the scheme's time and
//! velocity form (`v(y) = alpha (y - velocity_origin)`, see
//! [`crate::time::scheme`]), a static solve `alpha = 0` (no velocity: every dissipation
//! potential vanishes) at [`StepData::time`] 0. A force `f(v)` with `f = -dpsi/dv` is then
//! the gradient of the potential `psi(alpha (y - y_v)) / alpha` of the unknown `y`, so
//! Newton's merit and line search stay exact.

use std::sync::{Arc, RwLock, RwLockReadGuard};

/// The solve a term is evaluated in.
#[derive(Clone, Debug, PartialEq)]
pub struct StepData {
    /// The time (s) at which the solve evaluates its forces: the end of the step for
    /// implicit Euler, BDF2 and Newmark, its middle for implicit midpoint; `static.time` in a
    /// static solve.
    pub time: f64,
    /// The step size (s); 0 in a static solve.
    pub dt: f64,
    /// `alpha` (1/s) of the velocity form `v(y) = alpha (y - velocity_origin)` of the
    /// scheme's unknown `y`, on every DOF; 0 in a static solve (no velocity).
    pub alpha: f64,
    /// `y_v` (m) of the velocity form, 3 per node; on fixed DOFs the unknown's own value
    /// (their velocity in the form is 0).
    pub velocity_origin: Vec<f64>,
    /// Positions at the start of the step (m), 3 per node (static: where the solve
    /// started): for quantities lagged at `q_n`, such as normals.
    pub start: Vec<f64>,
    /// Positions (m), 3 per node, at which lagged quantities are taken (friction's normal
    /// force, normal and contact points, [`crate::contact::friction`]); empty: `start`. The
    /// stepper sets them to a solve's converged state to re-lag the friction
    /// ([`crate::time::StepSettings::friction_updates`]) and clears them before each solve.
    pub lag: Vec<f64>,
    /// The load factor `lambda` in (0, 1] of a static solve's load step (its loads are
    /// `lambda f_ext`); 1 in a dynamic step. Terms that apply a load or a change of shape
    /// (pressure, actuation) scale it by `lambda`, so that static load steps ramp them too.
    pub load_factor: f64,
}

impl Default for StepData {
    /// Time 0, no velocity, load factor 1, no positions.
    fn default() -> Self {
        Self {
            time: 0.0,
            dt: 0.0,
            alpha: 0.0,
            velocity_origin: Vec::new(),
            start: Vec::new(),
            lag: Vec::new(),
            load_factor: 1.0,
        }
    }
}

impl StepData {
    /// The data of a static solve at `q` (every DOF at rest, time 0).
    pub fn at_rest(q: &[f64]) -> Self {
        Self { velocity_origin: q.to_vec(), start: q.to_vec(), ..Self::default() }
    }

    /// Node `i`'s `y_v` (m).
    #[inline(always)]
    pub fn velocity_origin_of(&self, i: usize) -> [f64; 3] {
        node3(&self.velocity_origin, i)
    }

    /// Node `i`'s position at the start of the step (m).
    #[inline(always)]
    pub fn start_of(&self, i: usize) -> [f64; 3] {
        node3(&self.start, i)
    }

    /// The positions (m) lagged quantities are taken at: [`StepData::lag`], or `start` if
    /// it is empty.
    #[inline(always)]
    pub fn lagged(&self) -> &[f64] {
        if self.lag.is_empty() { &self.start } else { &self.lag }
    }

    /// Node `i`'s position (m) in [`StepData::lagged`].
    #[inline(always)]
    pub fn lagged_of(&self, i: usize) -> [f64; 3] {
        node3(self.lagged(), i)
    }
}

#[inline(always)]
fn node3(v: &[f64], i: usize) -> [f64; 3] {
    match v.get(3 * i..3 * i + 3) {
        Some(s) => [s[0], s[1], s[2]],
        None => [0.0; 3],
    }
}

/// A model's [`StepData`], shared by the solvers that write it and the terms that read it.
/// Cheap to clone (one reference count).
#[derive(Clone, Debug, Default)]
pub struct StepHandle(Arc<RwLock<StepData>>);

impl StepHandle {
    /// A handle holding `data`.
    pub fn new(data: StepData) -> Self {
        Self(Arc::new(RwLock::new(data)))
    }

    /// Read the data (held for the duration of an evaluation).
    pub fn read(&self) -> RwLockReadGuard<'_, StepData> {
        self.0.read().unwrap_or_else(|e| e.into_inner())
    }

    /// Change the data (the solvers, between evaluations).
    pub fn update(&self, f: impl FnOnce(&mut StepData)) {
        let mut g = self.0.write().unwrap_or_else(|e| e.into_inner());
        f(&mut g);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_accessors_and_sharing() {
        let h = StepHandle::new(StepData::at_rest(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
        let h2 = h.clone();
        h.update(|d| {
            d.alpha = 100.0;
            d.velocity_origin[3] = -4.0;
        });
        let d = h2.read();
        assert_eq!((d.alpha, d.velocity_origin_of(1), d.start_of(1)), (100.0, [-4.0, 5.0, 6.0], [4.0, 5.0, 6.0]));
        assert_eq!(d.start_of(7), [0.0; 3]);
    }
}
