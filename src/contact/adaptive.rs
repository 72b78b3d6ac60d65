//! Adaptive barrier stiffness (IPC, Li et al. 2020, sec. 4.3 and supplement; IPC Toolkit's
//! `update_barrier_stiffness`): a contact term's `kappa` is raised when its smallest gap is
//! squeezed below a small fraction of `d_hat` and does not recover.
//!
//! IPC doubles `kappa` (up to `kappa_max`) after a Newton iteration whose minimum distance
//! is below `eps_d` (1e-9 of the bounding-box diagonal) and smaller than the previous one.
//! lamina's documented alternative, shared by the kinds `obstacle` and `self_contact`:
//!
//! - **when**: only between Newton solves ([`crate::energy::ElasticTerm::begin_solve`],
//!   called by the stepper before each (sub-)step's solve and by the static solver before
//!   each load step), never inside a solve or its line search, so every solve minimises one
//!   fixed objective;
//! - **rule**: with `d` the term's smallest gap (m) at the solve's start positions and
//!   `d_prev` the one at the previous solve's start (`+inf` before the first), `kappa` is
//!   doubled if `d < adaptive_gap d_hat` and `d <= (1 + GROWTH) d_prev` (squeezed and not
//!   recovering: IPC's "decreasing", extended to "stalled", so that a contact resting below
//!   the threshold keeps stiffening until it is lifted above it);
//!   a (sub-)step retried from the same state (dt halving) sees a stalled gap, so a squeezed
//!   contact that made a solve fail is stiffened too;
//! - **bound**: `kappa <= max_stiffness_factor kappa_0`, `kappa_0` the term's starting
//!   stiffness (IPC: `kappa_max = 100 kappa_min`, the default factor here);
//! - **start**: `kappa_0` is the term's `stiffness` (given, or its default from the balance of
//!   the barrier's curvature with the sheet's stiffness, [`super::barrier::initial_stiffness`]).
//!   IPC's gradient balance `-grad_B . grad_E / |grad_B|^2` at the start needs a contact
//!   force at the start state, which the kinds' admissibility checks (no pair within `d_hat`
//!   at rest for `self_contact`) make rare; it is not used.
//!
//! Defaults: on, `adaptive_gap = 0.01`, `max_stiffness_factor = 100`. On by default because
//! it only acts on contacts squeezed below 1 % of `d_hat` (no shipped scene reaches that:
//! `drop_on_ground` rests at 0.97 `d_hat`), where the barrier would otherwise let the
//! sheets come within round-off of each other.

use crate::energy::EnergyError;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

/// The relative growth of the smallest gap between two solves below which a squeezed
/// contact counts as not recovering (1 %).
pub const GROWTH: f64 = 0.01;

/// The default `adaptive_gap` (fraction of `d_hat`).
pub const DEFAULT_GAP: f64 = 0.01;

/// The default `max_stiffness_factor`.
pub const DEFAULT_MAX_FACTOR: f64 = 100.0;

/// The settings of the rule (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveSettings {
    /// Adapt at all (scene key `adaptive_stiffness`, default true).
    pub enabled: bool,
    /// The threshold `adaptive_gap` as a fraction of `d_hat` (1, in (0, 1); default 0.01).
    pub gap_fraction: f64,
    /// The bound `max_stiffness_factor` on `kappa / kappa_0` (1, >= 1; default 100).
    pub max_factor: f64,
}

impl Default for AdaptiveSettings {
    fn default() -> Self {
        Self { enabled: true, gap_fraction: DEFAULT_GAP, max_factor: DEFAULT_MAX_FACTOR }
    }
}

impl AdaptiveSettings {
    /// The settings from a kind's scene keys (`None`: the default), checked.
    pub fn from_keys(
        enabled: Option<bool>,
        gap_fraction: Option<f64>,
        max_factor: Option<f64>,
    ) -> Result<Self, EnergyError> {
        let d = Self::default();
        let s = Self {
            enabled: enabled.unwrap_or(d.enabled),
            gap_fraction: gap_fraction.unwrap_or(d.gap_fraction),
            max_factor: max_factor.unwrap_or(d.max_factor),
        };
        if !(s.gap_fraction > 0.0 && s.gap_fraction < 1.0) {
            return Err(EnergyError::InvalidParameter {
                what: "adaptive_gap (fraction of d_hat)".into(),
                value: s.gap_fraction,
                expected: "a value in (0, 1)".into(),
            });
        }
        if !(s.max_factor.is_finite() && s.max_factor >= 1.0) {
            return Err(EnergyError::InvalidParameter {
                what: "max_stiffness_factor (kappa_max / kappa_0)".into(),
                value: s.max_factor,
                expected: "a finite value >= 1".into(),
            });
        }
        Ok(s)
    }
}

#[derive(Debug)]
struct State {
    settings: AdaptiveSettings,
    /// `kappa / kappa_0` (f64 bits).
    factor: AtomicU64,
    /// The smallest gap (m) at the previous solve's start (f64 bits; `+inf` before).
    previous: AtomicU64,
    doublings: AtomicU32,
}

/// The adaptive factor `kappa / kappa_0` of one contact term, shared by the stencils that
/// read it (cheap to clone: one reference count). Changed only by
/// [`AdaptiveStiffness::begin_solve`].
#[derive(Clone, Debug)]
pub struct AdaptiveStiffness(Arc<State>);

impl PartialEq for AdaptiveStiffness {
    fn eq(&self, other: &Self) -> bool {
        self.0.settings == other.0.settings && self.factor() == other.factor()
    }
}

impl Default for AdaptiveStiffness {
    fn default() -> Self {
        Self::new(AdaptiveSettings::default())
    }
}

impl AdaptiveStiffness {
    /// A factor of 1 under `settings`.
    pub fn new(settings: AdaptiveSettings) -> Self {
        Self(Arc::new(State {
            settings,
            factor: AtomicU64::new(1f64.to_bits()),
            previous: AtomicU64::new(f64::INFINITY.to_bits()),
            doublings: AtomicU32::new(0),
        }))
    }

    /// The settings.
    pub fn settings(&self) -> AdaptiveSettings {
        self.0.settings
    }

    /// `kappa / kappa_0` (1), in `[1, max_factor]`.
    #[inline]
    pub fn factor(&self) -> f64 {
        f64::from_bits(self.0.factor.load(Ordering::Relaxed))
    }

    /// How often `kappa` was doubled.
    pub fn doublings(&self) -> u32 {
        self.0.doublings.load(Ordering::Relaxed)
    }

    /// What the rule carries between solves.
    pub fn memory(&self) -> AdaptiveMemory {
        AdaptiveMemory {
            factor: self.factor(),
            previous_gap: f64::from_bits(self.0.previous.load(Ordering::Relaxed)),
            doublings: self.doublings(),
        }
    }

    /// Go on from `m` (a [`AdaptiveStiffness::memory`] of the same term in an earlier run);
    /// the message says what is wrong with it (a factor outside `[1, max_factor]`, a NaN gap).
    pub fn restore(&self, m: &AdaptiveMemory) -> Result<(), String> {
        let max = self.0.settings.max_factor;
        if !(m.factor >= 1.0 && m.factor <= max) {
            return Err(format!("adaptive stiffness factor {} is outside [1, {max}] (max_stiffness_factor)", m.factor));
        }
        if m.previous_gap.is_nan() {
            return Err("the previous smallest gap is NaN".into());
        }
        let s = &self.0;
        s.factor.store(m.factor.to_bits(), Ordering::Relaxed);
        s.previous.store(m.previous_gap.to_bits(), Ordering::Relaxed);
        s.doublings.store(m.doublings, Ordering::Relaxed);
        Ok(())
    }

    /// The rule at the start of a solve whose start state has smallest gap `gap` (m; `+inf`
    /// or NaN if there is none) with activation distance `d_hat` (m): true if `kappa` changed.
    pub fn begin_solve(&self, gap: f64, d_hat: f64) -> bool {
        let s = &self.0;
        let gap = if gap.is_nan() { f64::INFINITY } else { gap };
        let previous = f64::from_bits(s.previous.swap(gap.to_bits(), Ordering::Relaxed));
        if !s.settings.enabled {
            return false;
        }
        let factor = self.factor();
        let squeezed = gap < s.settings.gap_fraction * d_hat && gap <= (1.0 + GROWTH) * previous;
        if !squeezed || factor >= s.settings.max_factor {
            return false;
        }
        s.factor.store((2.0 * factor).min(s.settings.max_factor).to_bits(), Ordering::Relaxed);
        s.doublings.fetch_add(1, Ordering::Relaxed);
        true
    }
}

/// What the rule carries from one solve to the next (module docs): the factor, the smallest
/// gap at the previous solve's start and the doublings so far; saved in `state.json` so
/// that a continued run goes on with the stiffness it had ([`crate::io::state_file`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveMemory {
    /// `kappa / kappa_0` (1).
    pub factor: f64,
    /// The smallest gap (m) at the previous solve's start (`+inf` before the first solve).
    pub previous_gap: f64,
    /// How often `kappa` was doubled.
    pub doublings: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Doubles while squeezed and not recovering, never past the bound; off does nothing.
    #[test]
    fn doubling_rule_and_bound() {
        let a = AdaptiveStiffness::new(AdaptiveSettings { max_factor: 6.0, ..Default::default() });
        let d_hat = 1.0;
        assert!(!a.begin_solve(0.5, d_hat), "above the threshold");
        assert!(a.begin_solve(0.004, d_hat), "squeezed and decreasing");
        assert!(!a.begin_solve(0.008, d_hat), "recovering (grew by 100 %)");
        assert!(a.begin_solve(0.008, d_hat), "stalled below the threshold");
        assert_eq!(a.factor(), 4.0);
        assert!(a.begin_solve(0.0080001, d_hat), "grew by less than 1 %");
        assert_eq!((a.factor(), a.doublings()), (6.0, 3), "capped at the bound");
        assert!(!a.begin_solve(0.001, d_hat));
        assert_eq!(a.factor(), 6.0);
        let off = AdaptiveStiffness::new(AdaptiveSettings { enabled: false, ..Default::default() });
        assert!(!off.begin_solve(1e-9, d_hat) && off.factor() == 1.0);
        assert!(AdaptiveSettings::from_keys(None, Some(1.5), None).is_err());
        assert!(AdaptiveSettings::from_keys(None, None, Some(0.5)).is_err());
    }
}
