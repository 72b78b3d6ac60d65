//! The implicit time-integration schemes, each written as one Newton solve of the same
//! incremental potential.
//!
//! Every scheme's step from `(q, v)` at `t` to `(q', v')` at `t + dt` solves, on the free DOFs,
//!
//! `phi(y) = E(y) + sum m/(2 h^2) |y - y_tilde|^2 - f_ext . y`,
//! `grad phi = m/h^2 (y - y_tilde) + dE/dy - f_ext = 0`,
//!
//! for one unknown `y` with a scheme-specific effective step `h` and target `y_tilde`, then
//! updates the state from `y`:
//!
//! | scheme | unknown `y` | `h` | `y_tilde` | update |
//! |---|---|---|---|---|
//! | implicit Euler | `q'` | `dt` | `q + dt v` | `v' = (q' - q)/dt` |
//! | Newmark (beta, gamma) | `q'` | `sqrt(beta) dt` | `q + dt v + dt^2 (1/2 - beta) a` | `a' = (q' - y_tilde)/(beta dt^2)`, `v' = v + dt ((1 - gamma) a + gamma a')` |
//! | implicit midpoint | `q_mid = (q + q')/2` | `dt/2` | `q + dt/2 v` | `q' = 2 y - q`, `v' = 2 (q' - q)/dt - v` |
//! | BDF2 | `q'` | `2 dt/3` | `q_bar + h v_bar`, `q_bar = (4 q - q_prev)/3`, `v_bar = (4 v - v_prev)/3` | `v' = (q' - q_bar)/h` |
//!
//! so that `phi` is a true merit for the line search of every scheme, and a scheme is one
//! solve per step with the solver, the assembly and the Hessian shared.
//!
//! On the undamped linear oscillator `x'' = -omega^2 x` with `Omega = omega dt`, the
//! amplification `z` per step (the principal root) is:
//! - implicit Euler: `z = 1/(1 - i Omega)`: amplitude `(1 + Omega^2)^(-1/2)` per step,
//!   phase `atan(Omega)`;
//! - Newmark with `gamma = 1/2`: `|z| = 1`, `cos(arg z) = 1 - Omega^2 / (2 (1 + beta Omega^2))`
//!   (average acceleration `beta = 1/4`: the trapezoidal rule, `arg z = 2 atan(Omega/2)`);
//!   `gamma > 1/2` damps; unconditionally stable for `2 beta >= gamma >= 1/2`, otherwise
//!   stable for `Omega < 1/sqrt(gamma/2 - beta)` (with `gamma = 1/2`);
//! - implicit midpoint: identical to the trapezoidal rule on linear problems: `|z| = 1`,
//!   `arg z = 2 atan(Omega/2)`; on nonlinear problems it conserves momentum and (for
//!   quadratic energies) energy;
//! - BDF2: `z = (2 + sqrt(1 + 2 i Omega)) / (3 - 2 i Omega)`: second order, mildly damping.
//!
//! **Contact** (the terms that limit Newton's updates: barriers and their friction). Implicit
//! Euler and BDF2 evaluate every force at the end state. Implicit midpoint and Newmark with
//! `gamma = 2 beta` (the default `beta = 1/4, gamma = 1/2` among them) instead hold the
//! contact forces `F_c = -dB/dq` constant over the step at their value in the end state
//! `q'`, as IPC-style integrators treat non-smooth forces: the contact impulse of a step is
//! `dt F_c(q')`, its share of `q'` is `dt^2/2 F_c(q')/m` ([`Scheme::contact_at_end`]):
//! - implicit midpoint: `v' = v + dt/m (F(y) + F_c(q'))` with `q' = 2 y - q`; the merit holds
//!   the contact terms as `B(2 y - q)/2` (gradient `dB/dq(q')`, Hessian `2 d2B/dq2(q')`), the
//!   step limit guards the end state's path `q -> 2 y - q`, and they read the end time
//!   `t + dt` and the end state's velocity form `(q' - q)/dt` (the midpoint's own mean
//!   velocity);
//! - Newmark: the merit holds them as `B(q')/gamma`, `v'` gets `dt F_c(q')/m`, and the kept
//!   acceleration is that of the other forces (`a' - F_c(q')/(gamma m)`; a restart computes it
//!   without contact).
//!
//! Implicit midpoint and the trapezoidal rule (`beta = 1/4`) then satisfy `q' - q = dt (v +
//! v')/2`, so the contact's work over a step is `F_c(q') . (q' - q) <= B(q) - B(q')` for a
//! convex barrier: contact never adds energy, where
//! the midpoint's force at `y` (and the trapezoidal rule's contact acceleration carried into
//! the next step) let a stiff barrier return more than it took (the fold of
//! `tests/self_contact.rs` gained 11x, then failed). A state at rest on contact stays at rest
//! (`F_c = -F`). Without contact terms nothing changes: the order and the amplification
//! factors below are the schemes'. The rule is first order in the contact forces only.
//! (Newmark with `gamma != 2 beta` keeps contact in its acceleration: no constant-weight rule
//! keeps both a state at rest and `v'` affine in `q'` there.)
//!
//! Newmark keeps the acceleration between steps, BDF2 the previous state: both are taken from
//! the stepper's own history, which is restarted (Newmark: `a = (f_ext - dE/dq)/m` at the
//! state; BDF2: one implicit-Euler step) whenever the state was changed from outside or the
//! step size changes (BDF2 is the constant-step formula).

use serde::{Deserialize, Serialize};

/// An implicit time-integration scheme. Scenes choose it in `[integrator]`
/// (`kind = "implicit_euler" | "newmark" | "implicit_midpoint" | "bdf2"`, Newmark's `beta`,
/// `gamma`).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Scheme {
    /// Backward Euler (first order, damps a mode by `(1 + omega^2 dt^2)^(-1/2)` per step).
    #[default]
    ImplicitEuler,
    /// Newmark-beta: `beta` in (0, 1], `gamma` in [1/2, 1]; `beta = 1/4, gamma = 1/2` (average
    /// acceleration, the default) is second order and conserves the energy of linear systems.
    /// With `gamma = 2 beta`, contact forces are held at their end-state value over the step
    /// and left out of the kept acceleration (module docs, *Contact*).
    Newmark {
        /// The displacement weight (default 1/4).
        beta: f64,
        /// The velocity weight (default 1/2; larger values add numerical damping and make
        /// the scheme first order).
        gamma: f64,
    },
    /// Implicit midpoint rule (second order, symplectic); contact forces act at the end state
    /// `2 y - q`, held constant over the step (module docs, *Contact*).
    ImplicitMidpoint,
    /// Second-order backward differentiation (constant step; its first step, and the step
    /// after any change of step size, is implicit Euler).
    Bdf2,
}

/// A stencil-free description of the work of one step of a scheme: the effective step `h`
/// of the inertia term and whether the unknown is the midpoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct StepForm {
    /// `h` (s): the inertia term is `m/(2 h^2) |y - y_tilde|^2`.
    pub h: f64,
    /// What the Newton unknown predicts from `(q, v)`: the guess `q + guess_dt v` of the
    /// `velocity` predictor.
    pub guess_dt: f64,
}

impl Scheme {
    /// Average-acceleration Newmark (`beta = 1/4`, `gamma = 1/2`).
    pub const NEWMARK: Scheme = Scheme::Newmark { beta: 0.25, gamma: 0.5 };

    /// The scene name of the scheme.
    pub fn name(&self) -> &'static str {
        match self {
            Scheme::ImplicitEuler => "implicit_euler",
            Scheme::Newmark { .. } => "newmark",
            Scheme::ImplicitMidpoint => "implicit_midpoint",
            Scheme::Bdf2 => "bdf2",
        }
    }

    /// Order of accuracy in `dt` (1 or 2).
    pub fn order(&self) -> u32 {
        match self {
            Scheme::ImplicitEuler => 1,
            Scheme::Newmark { gamma, .. } if *gamma != 0.5 => 1,
            _ => 2,
        }
    }

    /// Check the parameters; the message names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        if let Scheme::Newmark { beta, gamma } = *self {
            if !(beta.is_finite() && beta > 0.0 && beta <= 1.0) {
                return Err(format!(
                    "integrator.beta = {beta} is invalid: expected 0 < beta <= 1 (1/4: average acceleration; beta = 0 is explicit and not supported)"
                ));
            }
            if !(gamma.is_finite() && (0.5..=1.0).contains(&gamma)) {
                return Err(format!(
                    "integrator.gamma = {gamma} is invalid: expected 1/2 <= gamma <= 1 (gamma < 1/2 amplifies every mode)"
                ));
            }
        }
        Ok(())
    }

    /// The amplification factor per step (complex: `(re, im)`) of the scheme's principal
    /// root on the undamped oscillator `x'' = -omega^2 x`, `omega_dt = omega dt`: the closed
    /// forms of the module docs (Newmark for `gamma = 1/2` only: `None` otherwise).
    pub fn oscillator_amplification(&self, omega_dt: f64) -> Option<(f64, f64)> {
        let w = omega_dt;
        match *self {
            Scheme::ImplicitEuler => {
                let d = 1.0 + w * w;
                Some((1.0 / d, w / d))
            }
            Scheme::Newmark { beta, gamma: 0.5 } => {
                let c = 1.0 - w * w / (2.0 * (1.0 + beta * w * w));
                if c.abs() > 1.0 {
                    return None;
                }
                Some((c, (1.0 - c * c).sqrt()))
            }
            Scheme::Newmark { .. } => None,
            Scheme::ImplicitMidpoint => {
                let p = 2.0 * (0.5 * w).atan();
                Some((p.cos(), p.sin()))
            }
            Scheme::Bdf2 => {
                // sqrt(1 + 2 i w), principal branch.
                let (a, b) = (1.0, 2.0 * w);
                let r = (a * a + b * b).sqrt();
                let (sr, si) = (((r + a) / 2.0).sqrt(), b.signum() * ((r - a) / 2.0).sqrt());
                let (nr, ni) = (2.0 + sr, si);
                let (dr, di) = (3.0, -2.0 * w);
                let d = dr * dr + di * di;
                Some(((nr * dr + ni * di) / d, (ni * dr - nr * di) / d))
            }
        }
    }

    /// How the scheme integrates contact (the terms that limit Newton's updates: barriers and
    /// their friction): `Some((c, w))` if their forces are held constant over the step at
    /// their value in the end state `p = c y - (c - 1) q_n` of the unknown `y`, entering the
    /// merit as `w B(p)` (module docs, *Contact*): implicit midpoint `(2, 1/2)`, Newmark with
    /// `gamma = 2 beta` `(1, 1/gamma)`. `None`: contact is a force like any other (implicit
    /// Euler and BDF2 evaluate every force at the end state already; Newmark with `gamma !=
    /// 2 beta` keeps it in its acceleration).
    pub(crate) fn contact_at_end(&self) -> Option<(f64, f64)> {
        match *self {
            Scheme::ImplicitMidpoint => Some((2.0, 0.5)),
            Scheme::Newmark { beta, gamma } if gamma == 2.0 * beta => Some((1.0, 1.0 / gamma)),
            _ => None,
        }
    }

    /// The form of a step of size `dt`; `bdf_history`: BDF2 has the previous state of a step
    /// of the same size (otherwise it takes an implicit-Euler step).
    pub(crate) fn form(&self, dt: f64, bdf_history: bool) -> StepForm {
        match *self {
            Scheme::ImplicitEuler => StepForm { h: dt, guess_dt: dt },
            Scheme::Newmark { beta, .. } => StepForm { h: beta.sqrt() * dt, guess_dt: dt },
            Scheme::ImplicitMidpoint => StepForm { h: 0.5 * dt, guess_dt: 0.5 * dt },
            Scheme::Bdf2 if bdf_history => StepForm { h: 2.0 * dt / 3.0, guess_dt: dt },
            Scheme::Bdf2 => StepForm { h: dt, guess_dt: dt },
        }
    }
}

/// What a scheme keeps between steps beyond `(q, v)`, for the state it belongs to.
#[derive(Clone, Debug, Default)]
pub(crate) struct History {
    /// Newmark: the accelerations (m/s^2) at the state.
    pub a: Vec<f64>,
    /// BDF2: positions (m) and velocities (m/s) one step back, and that step's size (s; 0:
    /// no previous step).
    pub q_prev: Vec<f64>,
    pub v_prev: Vec<f64>,
    pub dt_prev: f64,
    /// The state (positions, velocities) the history belongs to; empty: none.
    pub q_at: Vec<f64>,
    pub v_at: Vec<f64>,
}

impl History {
    /// Whether the history belongs to `(q, v)`, bit for bit.
    pub fn belongs_to(&self, q: &[f64], v: &[f64]) -> bool {
        !self.q_at.is_empty() && self.q_at == q && self.v_at == v
    }

    /// Forget everything (the next step restarts the scheme).
    pub fn clear(&mut self) {
        self.a.clear();
        self.dt_prev = 0.0;
        self.q_at.clear();
        self.v_at.clear();
    }

    /// Record that the history now belongs to `(q, v)`.
    pub fn mark(&mut self, q: &[f64], v: &[f64]) {
        self.q_at.clear();
        self.q_at.extend_from_slice(q);
        self.v_at.clear();
        self.v_at.extend_from_slice(v);
    }
}

/// The target `y_tilde` of a step of `scheme` from `(q, v)` (free DOFs `free`; the other
/// entries are left as they are).
#[allow(clippy::too_many_arguments)]
pub(crate) fn target(
    scheme: Scheme,
    hist: &History,
    bdf: bool,
    q: &[f64],
    v: &[f64],
    dt: f64,
    free: &[usize],
    out: &mut [f64],
) {
    match scheme {
        Scheme::ImplicitEuler => free.iter().for_each(|&d| out[d] = q[d] + dt * v[d]),
        Scheme::Newmark { beta, .. } => {
            let c = dt * dt * (0.5 - beta);
            free.iter().for_each(|&d| out[d] = q[d] + dt * v[d] + c * hist.a[d]);
        }
        Scheme::ImplicitMidpoint => free.iter().for_each(|&d| out[d] = q[d] + 0.5 * dt * v[d]),
        Scheme::Bdf2 if bdf => {
            let h = 2.0 * dt / 3.0;
            for &d in free {
                let qb = (4.0 * q[d] - hist.q_prev[d]) / 3.0;
                let vb = (4.0 * v[d] - hist.v_prev[d]) / 3.0;
                out[d] = qb + h * vb;
            }
        }
        Scheme::Bdf2 => free.iter().for_each(|&d| out[d] = q[d] + dt * v[d]),
    }
}

/// The velocity at which a step's forces act, as an affine function of the unknown: `v(y) =
/// alpha (y - y_v)` on every free DOF (implicit Euler and BDF2: the end velocity; Newmark:
/// `v'`; implicit midpoint: the mean velocity `(q' - q)/dt`). Writes `y_v` into `out` and
/// returns `alpha` (1/s). A force `-c m v` is then the gradient of `c m alpha/2 |y - y_v|^2`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn velocity_form(
    scheme: Scheme,
    hist: &History,
    bdf: bool,
    q: &[f64],
    v: &[f64],
    y_tilde: &[f64],
    dt: f64,
    free: &[usize],
    out: &mut [f64],
) -> f64 {
    match scheme {
        Scheme::ImplicitEuler => {
            free.iter().for_each(|&d| out[d] = q[d]);
            1.0 / dt
        }
        Scheme::Newmark { beta, gamma } => {
            // v' = v + dt ((1 - gamma) a + gamma a'), a' = (y - y_tilde)/(beta dt^2).
            let alpha = gamma / (beta * dt);
            for &d in free {
                out[d] = y_tilde[d] - (v[d] + dt * (1.0 - gamma) * hist.a[d]) / alpha;
            }
            alpha
        }
        Scheme::ImplicitMidpoint => {
            // (q' - q)/dt = 2 (y - q)/dt.
            free.iter().for_each(|&d| out[d] = q[d]);
            2.0 / dt
        }
        Scheme::Bdf2 if bdf => {
            for &d in free {
                out[d] = (4.0 * q[d] - hist.q_prev[d]) / 3.0;
            }
            1.5 / dt
        }
        Scheme::Bdf2 => {
            free.iter().for_each(|&d| out[d] = q[d]);
            1.0 / dt
        }
    }
}

/// Update `(q, v)` and the history from the solved unknown `y` (values on the free DOFs, in
/// the order of `free`) of a step of size `dt`; `y_tilde` is that step's target.
#[allow(clippy::too_many_arguments)]
pub(crate) fn update(
    scheme: Scheme,
    hist: &mut History,
    bdf: bool,
    q: &mut [f64],
    v: &mut [f64],
    y: &[f64],
    y_tilde: &[f64],
    dt: f64,
    free: &[usize],
) {
    match scheme {
        Scheme::ImplicitEuler => {
            for (&d, &yi) in free.iter().zip(y) {
                v[d] = (yi - q[d]) / dt;
                q[d] = yi;
            }
        }
        Scheme::Newmark { beta, gamma } => {
            let inv = 1.0 / (beta * dt * dt);
            for (&d, &yi) in free.iter().zip(y) {
                let a_new = (yi - y_tilde[d]) * inv;
                v[d] += dt * ((1.0 - gamma) * hist.a[d] + gamma * a_new);
                hist.a[d] = a_new;
                q[d] = yi;
            }
        }
        Scheme::ImplicitMidpoint => {
            for (&d, &yi) in free.iter().zip(y) {
                let q_new = 2.0 * yi - q[d];
                v[d] = 2.0 * (q_new - q[d]) / dt - v[d];
                q[d] = q_new;
            }
        }
        Scheme::Bdf2 => {
            if hist.q_prev.len() != q.len() {
                hist.q_prev = vec![0.0; q.len()];
                hist.v_prev = vec![0.0; q.len()];
            }
            let h = 2.0 * dt / 3.0;
            for (&d, &yi) in free.iter().zip(y) {
                let (qo, vo) = (q[d], v[d]);
                v[d] = if bdf { (yi - (4.0 * qo - hist.q_prev[d]) / 3.0) / h } else { (yi - qo) / dt };
                q[d] = yi;
                hist.q_prev[d] = qo;
                hist.v_prev[d] = vo;
            }
            hist.dt_prev = dt;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed forms agree with the textbook limits: implicit Euler and BDF2 damp, the
    /// trapezoidal family does not, and all phases tend to `omega dt` as `dt -> 0`.
    #[test]
    fn oscillator_amplifications_have_the_textbook_limits() {
        for s in [Scheme::ImplicitEuler, Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2] {
            let (re, im) = s.oscillator_amplification(1e-3).unwrap();
            let phase = im.atan2(re);
            assert!((phase / 1e-3 - 1.0).abs() < 1e-6, "{s:?}: {phase}");
            let (re, im) = s.oscillator_amplification(1.0).unwrap();
            let m = (re * re + im * im).sqrt();
            match s {
                Scheme::ImplicitEuler => assert!((m - 0.5f64.sqrt()).abs() < 1e-15),
                Scheme::Bdf2 => assert!(m < 1.0 && m > 0.5, "{m}"),
                _ => assert!((m - 1.0).abs() < 1e-15),
            }
        }
        // Newmark 1/4 is the trapezoidal rule: the same phase as the midpoint rule.
        let (a, b) =
            (Scheme::NEWMARK.oscillator_amplification(0.7), Scheme::ImplicitMidpoint.oscillator_amplification(0.7));
        let (a, b) = (a.unwrap(), b.unwrap());
        assert!((a.0 - b.0).abs() < 1e-15 && (a.1 - b.1).abs() < 1e-15);
        // Linear acceleration (beta = 1/6) is unstable beyond Omega = sqrt(12).
        let lin = Scheme::Newmark { beta: 1.0 / 6.0, gamma: 0.5 };
        assert!(lin.oscillator_amplification(3.4).is_some() && lin.oscillator_amplification(3.5).is_none());
    }

    #[test]
    fn newmark_parameters_are_checked() {
        assert!(Scheme::NEWMARK.validate().is_ok());
        let e = Scheme::Newmark { beta: 0.0, gamma: 0.5 }.validate().unwrap_err();
        assert!(e.contains("integrator.beta = 0 is invalid"), "{e}");
        let e = Scheme::Newmark { beta: 0.25, gamma: 0.4 }.validate().unwrap_err();
        assert!(e.contains("integrator.gamma = 0.4 is invalid"), "{e}");
        assert_eq!((Scheme::NEWMARK.order(), Scheme::Newmark { beta: 0.3, gamma: 0.6 }.order()), (2, 1));
    }
}
