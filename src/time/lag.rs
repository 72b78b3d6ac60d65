//! What the solvers do for the contact terms between Newton solves (issue 22 item 6): the
//! barrier stiffness's gradient balance ([`crate::contact::adaptive`]) and the friction's
//! lagged updates.
//!
//! **Lagged friction updates** (IPC, Li et al. 2020, sec. 5: friction's normal forces and
//! tangent bases are lagged, and the lag is updated from the converged state, a few times
//! per step): a step's friction first takes its normal force `lambda`, normal and contact
//! points at the step's start. After the step's Newton solve has converged, the stepper
//! sets the lagged state ([`crate::energy::StepData::lag`]) to the converged positions,
//! every friction term re-lags ([`crate::energy::ElasticTerm::update_lag`]), and Newton
//! solves again from the converged state. It stops when the lagged normal forces changed by
//! at most [`crate::time::StepSettings::friction_tolerance`] (default 1e-3, relative to the
//! largest), when a re-solve needs no update (the re-lagged objective's residual is within
//! Newton's tolerance at the converged state), or after
//! [`crate::time::StepSettings::friction_updates`] re-solves (default 3): the lag is then
//! consistent, the step's friction impulse `mu` times the normal impulse it delivered. Without it, a contact whose normal force changes within the step (an impact, a start
//! inside `d_hat`) got a friction impulse of `mu` times the start's force: a plate on a
//! conveyor reached the belt's speed in its first step.

use crate::model::Model;

/// IPC's gradient balance of every contact term that still wants it at the solve start
/// `q` (m, full DOF vector): each term's barrier gradient
/// ([`crate::energy::ElasticTerm::balance_gradient`]) against the gradient of the rest of
/// the incremental potential, which `rest` writes (N, full DOF vector; called at most once,
/// only if some term has pairs within `d_hat`; false: not available, nothing balanced), over
/// the free DOFs; the contact terms enter the merit with `weight` (1; a scheme's contact rule,
/// implicit midpoint and Newmark: their force on the unknown is `weight` times the
/// barrier's gradient). After a change the friction terms re-lag (their lagged normal forces
/// use the new stiffness). True if some stiffness changed.
pub(crate) fn balance_stiffness(model: &Model, q: &[f64], weight: f64, rest: impl FnOnce(&mut [f64]) -> bool) -> bool {
    let terms = model.terms();
    if !terms.iter().any(|t| t.adaptive_stiffness().is_some_and(|a| a.wants_balance())) {
        return false;
    }
    let n = q.len();
    let (mut barrier, mut rest_grad) = (vec![0.0; n], None);
    let mut rest = Some(rest);
    let mut changed = false;
    for t in terms {
        let Some(adaptive) = t.adaptive_stiffness().filter(|a| a.wants_balance()) else { continue };
        barrier.fill(0.0);
        if !t.balance_gradient(q, &mut barrier) {
            continue;
        }
        if rest_grad.is_none() {
            let mut g = vec![0.0; n];
            if !rest.take().is_some_and(|f| f(&mut g)) {
                return changed;
            }
            rest_grad = Some(g);
        }
        if let Some(g) = &rest_grad {
            barrier.iter_mut().for_each(|b| *b *= weight);
            changed |= adaptive.balance(&barrier, g, model.free_mask());
        }
    }
    if changed {
        model.terms().iter().for_each(|t| {
            t.update_lag(q);
        });
    }
    changed
}

/// The gradient (N) of `model`'s terms that are not contact terms (no
/// [`crate::energy::ElasticTerm::adaptive_stiffness`]) at `q` (m) into `grad` (zeroed
/// first): the elastic and other potentials of the rest of the incremental potential. False
/// if it is not finite.
pub(crate) fn non_contact_gradient(model: &Model, q: &[f64], grad: &mut [f64]) -> bool {
    grad.fill(0.0);
    for t in model.terms().iter().filter(|t| t.adaptive_stiffness().is_none()) {
        t.prepare(q);
        if t.add_gradient(q, grad).is_err() {
            return false;
        }
    }
    grad.iter().all(|g| g.is_finite())
}

/// Set the lagged state of `model`'s step data to `q` (m, full DOF vector), keeping the
/// one before in `previous`, and re-lag every term
/// ([`crate::energy::ElasticTerm::update_lag`]): the largest relative change of a term's
/// lagged normal forces, or `None` if no term lags anything.
pub(crate) fn relag(model: &Model, q: &[f64], previous: &mut Vec<f64>) -> Option<f64> {
    if !model.depends_on_step() {
        return None;
    }
    model.step_data().update(|s| {
        previous.clear();
        previous.extend_from_slice(s.lagged());
        s.lag.clear();
        s.lag.extend_from_slice(q);
    });
    model.terms().iter().filter_map(|t| t.update_lag(previous)).reduce(f64::max)
}
