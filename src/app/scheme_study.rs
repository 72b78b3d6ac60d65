//! The integrator axis of the trade study: accuracy against wall time per time-integration
//! scheme and step size, on the cantilever strip of [`super::tradeoff`] released from flat
//! under gravity (it oscillates about its static shape with the amplitude of its static
//! deflection, so the integrator's dispersion and damping decide the error).
//!
//! Each scheme runs two periods of the first bending mode at `omega dt = 2, 1, 1/2, ...,
//! 1/16` (`N` steps, `N` doubling; the quick table: 1/4 to 1/16 on the 4-row strip); the error is the largest tip deviation over all of a run's
//! steps from a converged reference (implicit midpoint with 8x the finest run's steps, so the
//! reference's own error is about 1/64 of the finest midpoint run's), relative to the static
//! deflection. Tight Newton tolerance, analytic kernels, exact Hessian; the wall time is one
//! run's.

use super::tradeoff::{CantileverStrip, DENSITY, GRAVITY, LENGTH, MATERIAL, TradeoffError, WIDTH};
use crate::energy::Backend;
use crate::model::Model;
use crate::solve::NewtonSettings;
use crate::time::{Scheme, StaticSettings, StaticSolver, StepSettings, Stepper};
use std::fmt::Write as _;
use std::time::Instant;

/// The schemes compared.
pub const SCHEMES: [Scheme; 4] = [Scheme::ImplicitEuler, Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2];

/// One run of the integrator table.
#[derive(Clone, Debug, PartialEq)]
pub struct SchemeRow {
    /// The scheme.
    pub scheme: Scheme,
    /// `omega dt` (omega: the strip's first bending frequency from its static EI).
    pub omega_dt: f64,
    /// Time step (s).
    pub dt: f64,
    /// Steps taken.
    pub steps: usize,
    /// Newton iterations.
    pub iterations: usize,
    /// Wall time of the run (s).
    pub wall: f64,
    /// Largest tip deviation from the reference over the run's steps, divided by the static
    /// tip deflection.
    pub error: f64,
    /// The solver's error, if the run failed.
    pub failure: Option<String>,
}

/// The integrator table and the first bending frequency (rad/s) it used.
pub fn scheme_table(quick: bool) -> Result<(Vec<SchemeRow>, f64), TradeoffError> {
    let rows = if quick { 4 } else { 8 };
    let strip = CantileverStrip::new(LENGTH, WIDTH, rows)?;
    let model = strip.model(MATERIAL, DENSITY, GRAVITY, Backend::Analytic)?;
    let newton = NewtonSettings { rtol: 1e-12, step_tol: 1e-14, ..Default::default() };
    let mut q = model.initial_positions().to_vec();
    let z_static = match StaticSolver::new(&model, StaticSettings { newton, ..Default::default() })
        .and_then(|mut s| s.solve(&model, &mut q))
    {
        Ok(_) => strip.tip_z(&q),
        Err(e) => {
            let failure = Some(format!("static solve: {e}"));
            let row = |scheme| SchemeRow {
                scheme,
                omega_dt: f64::NAN,
                dt: f64::NAN,
                steps: 0,
                iterations: 0,
                wall: f64::NAN,
                error: f64::NAN,
                failure: failure.clone(),
            };
            return Ok((SCHEMES.into_iter().map(row).collect(), f64::NAN));
        }
    };
    let w = DENSITY * MATERIAL.thickness * WIDTH * GRAVITY;
    let ei = w * LENGTH.powi(4) / (8.0 * -z_static);
    let omega = 1.8751f64.powi(2) * (ei / (DENSITY * MATERIAL.thickness * WIDTH * LENGTH.powi(4))).sqrt();
    let t_end = 2.0 * 2.0 * std::f64::consts::PI / omega;
    let n0 = (t_end * omega / 2.0).ceil() as usize;
    // omega dt = 2 / 2^level; the quick table keeps the three finest.
    let levels = if quick { 3..6 } else { 0..6 };
    let n_ref = n0 << (levels.end - 1 + 3);
    let reference = run(&model, &strip, Scheme::ImplicitMidpoint, t_end, n_ref, newton)
        .map_err(|e| TradeoffError::Reference(e.to_string()))?
        .0;
    let mut out = Vec::new();
    for scheme in SCHEMES {
        for level in levels.clone() {
            let n = n0 << level;
            let dt = t_end / n as f64;
            let mut row = SchemeRow {
                scheme,
                omega_dt: omega * dt,
                dt,
                steps: 0,
                iterations: 0,
                wall: f64::NAN,
                error: f64::NAN,
                failure: None,
            };
            let t0 = Instant::now();
            match run(&model, &strip, scheme, t_end, n, newton) {
                Ok((z, iterations)) => {
                    row.wall = t0.elapsed().as_secs_f64();
                    row.steps = n;
                    row.iterations = iterations;
                    let stride = n_ref / n;
                    let dev = z
                        .iter()
                        .enumerate()
                        .map(|(k, z)| (z - reference[k * stride]).abs())
                        .fold(0.0, crate::solve::max_nan);
                    row.error = dev / z_static.abs();
                }
                Err(e) => row.failure = Some(e.to_string()),
            }
            out.push(row);
        }
    }
    Ok((out, omega))
}

/// The tip z (m) at every step (the initial state first) and the Newton iterations.
fn run(
    model: &Model,
    strip: &CantileverStrip,
    scheme: Scheme,
    t_end: f64,
    n: usize,
    newton: NewtonSettings,
) -> Result<(Vec<f64>, usize), crate::time::SolveError> {
    let settings = StepSettings { dt: t_end / n as f64, scheme, newton, ..Default::default() };
    let mut stepper = Stepper::new(model, settings)?;
    let mut state = model.initial_state();
    let mut z = Vec::with_capacity(n + 1);
    z.push(strip.tip_z(&state.q));
    let r = stepper.run(model, &mut state, n, |s, _| z.push(strip.tip_z(&s.q)))?;
    Ok((z, r.iterations))
}

/// The markdown section of the integrator table.
pub fn markdown(rows: &[SchemeRow], omega: f64, s: &mut String) {
    let _ = writeln!(s, "## 4. Integrators: accuracy against wall time\n");
    let _ = writeln!(
        s,
        "The strip released from flat under gravity, two periods of its first bending mode (omega = {omega:.1} rad/s \
         from the static EI). Error: the largest tip deviation over the run from a converged reference (implicit \
         midpoint, 8x the finest run's steps), relative to the static tip deflection. Tight tolerance, analytic \
         kernels, exact Hessian; one run each.\n"
    );
    let _ = writeln!(s, "| scheme | omega dt | dt (s) | steps | Newton its | wall (s) | error / deflection |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    for r in rows {
        let name = match r.scheme {
            Scheme::Newmark { beta, gamma } => format!("newmark ({beta}, {gamma})"),
            other => other.name().to_string(),
        };
        match &r.failure {
            None => {
                let _ = writeln!(
                    s,
                    "| {name} | {:.4} | {:.3e} | {} | {} | {:.4} | {:.2e} |",
                    r.omega_dt, r.dt, r.steps, r.iterations, r.wall, r.error
                );
            }
            Some(e) => {
                let e = e.split(", history [").next().unwrap_or(e).replace('|', "/");
                let _ = writeln!(s, "| {name} | {:.4} | {:.3e} | - | - | - | failed: {e} |", r.omega_dt, r.dt);
            }
        }
    }
    // The comparison in words, from the rows: implicit Euler's finest run against the fewest
    // steps with which each second-order scheme does at least as well.
    let finest = |scheme: Scheme| rows.iter().rfind(|r| r.scheme == scheme && r.failure.is_none());
    if let Some(ie) = finest(Scheme::ImplicitEuler) {
        let mut parts = Vec::new();
        for scheme in [Scheme::NEWMARK, Scheme::ImplicitMidpoint, Scheme::Bdf2] {
            let best = rows
                .iter()
                .filter(|r| r.scheme == scheme && r.failure.is_none() && r.error <= ie.error)
                .min_by_key(|r| r.steps);
            if let Some(b) = best {
                parts.push(format!("{} with {} steps ({:.2e}, {:.3} s)", b.scheme.name(), b.steps, b.error, b.wall));
            }
        }
        let _ = writeln!(
            s,
            "\nImplicit Euler's error is its numerical damping and dispersion: with {} steps it is {:.2e} of the deflection \
             ({:.3} s); the second-order schemes do as well or better {}. Newmark (1/4, 1/2) and the midpoint rule \
             coincide on the linear part of the motion and differ only through the nonlinearity; BDF2 damps mildly.\n",
            ie.steps,
            ie.error,
            ie.wall,
            if parts.is_empty() {
                "only with more steps than were run".to_string()
            } else {
                format!("with fewer: {}", parts.join(", "))
            }
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quick table: every run converges and errors fall with dt for every scheme (by more
    /// than 1.3x per halving); Newmark and the midpoint rule at their order (ratio 4 between
    /// the two finest levels, within a factor 1.5). Implicit Euler's error here is its damping
    /// of the oscillation, pre-asymptotic over two periods (measured ratios 1.48 and 1.67), and
    /// BDF2 damps the strip's higher modes at the coarser steps (3.1 and 1.8). At the finest step the trapezoidal schemes beat implicit
    /// Euler by more than 5x.
    #[test]
    fn errors_fall_at_each_schemes_order() {
        let (rows, omega) = scheme_table(true).unwrap();
        assert!(omega > 0.0);
        for scheme in SCHEMES {
            let r: Vec<&SchemeRow> = rows.iter().filter(|r| r.scheme == scheme).collect();
            assert!(r.iter().all(|r| r.failure.is_none()), "{r:?}");
            assert!(r.windows(2).all(|w| w[1].error < w[0].error / 1.3), "{scheme:?}: {r:?}");
            if matches!(scheme, Scheme::Newmark { .. } | Scheme::ImplicitMidpoint) {
                let ratio = r[1].error / r[2].error;
                assert!(ratio > 4.0 / 1.5 && ratio < 4.0 * 1.5, "{scheme:?}: {ratio} ({r:?})");
            }
        }
        let at = |s: Scheme| rows.iter().rfind(|r| r.scheme == s).unwrap().error;
        assert!(at(Scheme::NEWMARK) < 0.2 * at(Scheme::ImplicitEuler));
        assert!(at(Scheme::ImplicitMidpoint) < 0.2 * at(Scheme::ImplicitEuler));
    }
}
