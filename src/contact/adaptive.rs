//! The barrier stiffness between solves (IPC, Li et al. 2020, sec. 4.3 and supplement; IPC
//! Toolkit's `initial_barrier_stiffness` and `update_barrier_stiffness`): a contact term's
//! `kappa` is first balanced against the rest of the incremental potential where contact
//! starts, then raised when its smallest gap is squeezed below a small fraction of `d_hat`
//! and does not recover.
//!
//! `kappa = doubling kappa_0`, `kappa_0 = balance kappa_rule`, with `kappa_rule` the
//! term's `stiffness` (given, or its default from the balance of the barrier's curvature
//! with the sheet's stiffness, [`super::barrier::initial_stiffness`], recomputed when `dt`
//! changes) and the two factors this module keeps (both 1 at the start; saved in
//! `state.json`). Both rules act only between Newton solves
//! ([`crate::energy::ElasticTerm::begin_solve`] and the solvers' balance, before each
//! (sub-)step's solve and each static load step), never inside a solve or its line search,
//! so every solve minimises one fixed objective.
//!
//! **Gradient balance** (IPC's initial stiffness; scene key `balance_stiffness`, default on
//! unless `stiffness` is given, which is then honoured as it is): at the first solve start
//! `q` at which the term has pairs within `d_hat` and the rest of the incremental potential
//! `E` (inertia, the other terms, minus the loads; contact terms left out) pushes into them,
//!
//! `kappa_0 = clamp(-grad_B . grad_E / |grad_B|^2, min_stiffness_factor kappa_rule, kappa_rule)`,
//!
//! `grad_B` the term's barrier gradient per unit stiffness at `q`, both over the free DOFs:
//! the stiffness whose barrier force balances, in the least-squares sense, what pushes the
//! sheet into the contact there. A sheet started inside `d_hat` at rest then starts in
//! equilibrium instead of being launched by a barrier force many times its weight (issue 22
//! item 6: 430 x for a 2 cm plate, Y h = 1e4 N/m, at `d_hat / 2`). Once balanced, never again (IPC: once
//! per simulation). The upper bound is the rule's stiffness (IPC: `kappa_max = 100
//! kappa_min`): an impact, whose first pairs lie near `d_hat` where the barrier's slope is
//! small, keeps the rule's value. The lower bound (default `min_stiffness_factor = 1e-8`) only
//! guards a push that is nearly zero; IPC's `kappa_min` (`1e11` x the mean mass over the
//! barrier's Hessian at `1e-8` of the bounding-box diagonal) is not used: in lamina's
//! scaling (the incremental potential over `h^2`) it is `h`-dependent and at `h` = 1 ms
//! exceeds the balance of a resting plate's weight tenfold, which launches it again. A
//! solve start with pairs but nothing pushing into them (`-grad_B . grad_E <= 0`) is
//! skipped: the next one is tried.
//!
//! **Adaptive doubling** (IPC doubles `kappa`, up to `kappa_max`, after a Newton iteration
//! whose minimum distance is below `eps_d`, 1e-9 of the bounding-box diagonal, and smaller
//! than the previous one); lamina's rule:
//!
//! - **rule**: with `d` the term's smallest gap (m) at the solve's start positions and
//!   `d_prev` the one at the previous solve's start (`+inf` before the first), `kappa` is
//!   doubled if `d < adaptive_gap d_hat` and `d <= (1 + GROWTH) d_prev` (squeezed and not
//!   recovering: IPC's "decreasing", extended to "stalled", so that a contact resting below
//!   the threshold keeps stiffening until it is lifted above it);
//!   a (sub-)step retried from the same state (dt halving) sees a stalled gap, so a squeezed
//!   contact that made a solve fail is stiffened too;
//! - **bound**: `kappa <= max_stiffness_factor kappa_0`, `kappa_0` the term's starting
//!   stiffness (the balanced one, or the rule's; IPC: `kappa_max = 100 kappa_min`, the
//!   default factor here).
//!
//! Defaults: on, `adaptive_gap = 0.01`, `max_stiffness_factor = 100`. On by default because
//! it only acts on contacts squeezed below 1 % of `d_hat` (no shipped scene reaches that:
//! `drop_on_ground` rests at 0.97 `d_hat`), where the barrier would otherwise let the
//! sheets come within round-off of each other.

use crate::energy::EnergyError;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};

/// The relative growth of the smallest gap between two solves below which a squeezed
/// contact counts as not recovering (1 %).
pub const GROWTH: f64 = 0.01;

/// The default `adaptive_gap` (fraction of `d_hat`).
pub const DEFAULT_GAP: f64 = 0.01;

/// The default `max_stiffness_factor`.
pub const DEFAULT_MAX_FACTOR: f64 = 100.0;

/// The default `min_stiffness_factor`: the gradient balance's lower bound on
/// `kappa / kappa_rule`.
pub const DEFAULT_MIN_FACTOR: f64 = 1e-8;

/// The settings of the rule (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveSettings {
    /// Adapt at all (scene key `adaptive_stiffness`, default true).
    pub enabled: bool,
    /// The threshold `adaptive_gap` as a fraction of `d_hat` (1, in (0, 1); default 0.01).
    pub gap_fraction: f64,
    /// The bound `max_stiffness_factor` on `kappa / kappa_0` (1, >= 1; default 100).
    pub max_factor: f64,
    /// Balance the stiffness at the first solve with contact (scene key
    /// `balance_stiffness`; off here, the kinds default it to on unless `stiffness` is
    /// given; module docs).
    pub balance: bool,
    /// The gradient balance's lower bound `min_stiffness_factor` on `kappa / kappa_rule` (1,
    /// in (0, 1]; default 1e-8).
    pub min_factor: f64,
}

impl Default for AdaptiveSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            gap_fraction: DEFAULT_GAP,
            max_factor: DEFAULT_MAX_FACTOR,
            balance: false,
            min_factor: DEFAULT_MIN_FACTOR,
        }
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
            ..d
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

    /// With the gradient balance's keys (module docs): `balance_stiffness` (`None`: on
    /// unless `stiffness_given`) and `min_stiffness_factor` (`None`: 1e-8), checked.
    pub fn with_balance(
        self,
        balance: Option<bool>,
        min_factor: Option<f64>,
        stiffness_given: bool,
    ) -> Result<Self, EnergyError> {
        let min_factor = min_factor.unwrap_or(DEFAULT_MIN_FACTOR);
        if !(min_factor > 0.0 && min_factor <= 1.0) {
            return Err(EnergyError::InvalidParameter {
                what: "min_stiffness_factor (lowest kappa / kappa_rule of the gradient balance)".into(),
                value: min_factor,
                expected: "a value in (0, 1]".into(),
            });
        }
        Ok(Self { balance: balance.unwrap_or(!stiffness_given), min_factor, ..self })
    }
}

#[derive(Debug)]
struct State {
    settings: AdaptiveSettings,
    /// The doubling factor `kappa / kappa_0` (f64 bits), `kappa_0 = balance kappa_rule`.
    factor: AtomicU64,
    /// The gradient balance's `kappa_0 / kappa_rule` (f64 bits; 1 until balanced).
    balance: AtomicU64,
    /// The smallest gap (m) at the previous solve's start (f64 bits; `+inf` before).
    previous: AtomicU64,
    doublings: AtomicU32,
    /// The gradient balance is done (or off).
    balanced: AtomicBool,
}

/// The factors of one contact term's stiffness, `kappa = doubling balance kappa_rule`
/// (module docs), shared by the stencils that read it (cheap to clone: one reference count). Changed only by
/// [`AdaptiveStiffness::balance`] and [`AdaptiveStiffness::begin_solve`].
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
            balance: AtomicU64::new(1f64.to_bits()),
            previous: AtomicU64::new(f64::INFINITY.to_bits()),
            doublings: AtomicU32::new(0),
            balanced: AtomicBool::new(!settings.balance),
        }))
    }

    /// The settings.
    pub fn settings(&self) -> AdaptiveSettings {
        self.0.settings
    }

    /// `kappa / kappa_rule` (1): the balance times the doubling factor, in
    /// `[min_factor, max_factor]`.
    #[inline]
    pub fn factor(&self) -> f64 {
        self.balance_factor() * self.doubling()
    }

    /// The doubling factor `kappa / kappa_0` (1), in `[1, max_factor]`.
    #[inline]
    pub fn doubling(&self) -> f64 {
        f64::from_bits(self.0.factor.load(Ordering::Relaxed))
    }

    /// The gradient balance's `kappa_0 / kappa_rule` (1), in `[min_factor, 1]`; 1 before.
    #[inline]
    pub fn balance_factor(&self) -> f64 {
        f64::from_bits(self.0.balance.load(Ordering::Relaxed))
    }

    /// How often `kappa` was doubled.
    pub fn doublings(&self) -> u32 {
        self.0.doublings.load(Ordering::Relaxed)
    }

    /// What the rule carries between solves.
    pub fn memory(&self) -> AdaptiveMemory {
        AdaptiveMemory {
            factor: self.doubling(),
            balance: self.balance_factor(),
            previous_gap: f64::from_bits(self.0.previous.load(Ordering::Relaxed)),
            doublings: self.doublings(),
            balanced: self.0.balanced.load(Ordering::Relaxed),
        }
    }

    /// True while the gradient balance is still to be done (module docs).
    pub fn wants_balance(&self) -> bool {
        !self.0.balanced.load(Ordering::Relaxed)
    }

    /// The gradient balance (module docs) with `barrier` the term's barrier gradient (N) at
    /// the current stiffness and `rest` the gradient (N) of the rest of the incremental
    /// potential at the solve's start, both full DOF vectors, over the DOFs where `free` is
    /// true: the balance factor `b` becomes `clamp(b r, min_factor, b)`, `r = -barrier . rest
    /// / |barrier|^2` (the barrier's gradient is linear in kappa), and the balance is done. Nothing if it is done already, if `barrier`
    /// vanishes (no pair within `d_hat`) or if `r <= 0` (nothing pushes into the contact).
    /// True if the factor changed.
    pub fn balance(&self, barrier: &[f64], rest: &[f64], free: &[bool]) -> bool {
        if !self.wants_balance() {
            return false;
        }
        let (mut bb, mut br) = (0.0, 0.0);
        for ((b, r), _) in barrier.iter().zip(rest).zip(free).filter(|(_, f)| **f) {
            bb += b * b;
            br += b * r;
        }
        let ratio = -br / bb;
        if !(bb > 0.0 && ratio.is_finite() && ratio > 0.0) {
            return false;
        }
        let s = &self.0;
        s.balanced.store(true, Ordering::Relaxed);
        let b = self.balance_factor();
        let balanced = (b * ratio).clamp(s.settings.min_factor, b);
        s.balance.store(balanced.to_bits(), Ordering::Relaxed);
        balanced != b
    }

    /// Go on from `m` (a [`AdaptiveStiffness::memory`] of the same term in an earlier run);
    /// the message says what is wrong with it (a factor outside `[1, max_factor]`, a balance
    /// outside `[min_factor, 1]`, a NaN gap).
    pub fn restore(&self, m: &AdaptiveMemory) -> Result<(), String> {
        let (min, max) = (self.0.settings.min_factor, self.0.settings.max_factor);
        if !(m.factor >= 1.0 && m.factor <= max) {
            return Err(format!("adaptive stiffness factor {} is outside [1, {max}] (max_stiffness_factor)", m.factor));
        }
        if !(m.balance >= min && m.balance <= 1.0) {
            return Err(format!(
                "balanced stiffness factor {} is outside [{min}, 1] (min_stiffness_factor)",
                m.balance
            ));
        }
        if m.previous_gap.is_nan() {
            return Err("the previous smallest gap is NaN".into());
        }
        let s = &self.0;
        s.factor.store(m.factor.to_bits(), Ordering::Relaxed);
        s.balance.store(m.balance.to_bits(), Ordering::Relaxed);
        s.previous.store(m.previous_gap.to_bits(), Ordering::Relaxed);
        s.doublings.store(m.doublings, Ordering::Relaxed);
        s.balanced.store(m.balanced || !s.settings.balance, Ordering::Relaxed);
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
        let factor = self.doubling();
        let squeezed = gap < s.settings.gap_fraction * d_hat && gap <= (1.0 + GROWTH) * previous;
        if !squeezed || factor >= s.settings.max_factor {
            return false;
        }
        s.factor.store((2.0 * factor).min(s.settings.max_factor).to_bits(), Ordering::Relaxed);
        s.doublings.fetch_add(1, Ordering::Relaxed);
        true
    }
}

/// A contact term's [`crate::energy::ElasticTerm::balance_gradient`]: if `adaptive` still
/// wants its balance, `add` adds the term's barrier gradient (N) into `grad` (false: not
/// finite), and true is returned if it is not zero (some pair within `d_hat`).
pub fn barrier_gradient_for_balance(
    adaptive: &AdaptiveStiffness,
    grad: &mut [f64],
    add: impl FnOnce(&mut [f64]) -> bool,
) -> bool {
    adaptive.wants_balance() && add(grad) && grad.iter().any(|&g| g != 0.0)
}

/// What the rule carries from one solve to the next (module docs): the factor, the smallest
/// gap at the previous solve's start and the doublings so far; saved in `state.json` so
/// that a continued run goes on with the stiffness it had ([`crate::io::state_file`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveMemory {
    /// The doubling factor `kappa / kappa_0` (1).
    pub factor: f64,
    /// The gradient balance's `kappa_0 / kappa_rule` (1; 1 before it or without it).
    pub balance: f64,
    /// The smallest gap (m) at the previous solve's start (`+inf` before the first solve).
    pub previous_gap: f64,
    /// How often `kappa` was doubled.
    pub doublings: u32,
    /// The gradient balance is done (or off).
    pub balanced: bool,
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

    /// The gradient balance on two free DOFs (and a fixed one, ignored): barrier gradient
    /// `b = (-2, -1)` at the current kappa, rest `r = (3, 0.5)`: `-b.r / |b|^2 = 6.5 / 5 =
    /// 1.3 > 1`: kappa stays (the rule's value bounds it) but the balance is done; with
    /// `r = (0.02, 0.01)`: 0.05 / 5 = 0.01, the balance factor; with `r` pulling away, or no
    /// barrier gradient, nothing happens and it is tried again; never below `min_factor`;
    /// off (a given stiffness) never. The doubling then multiplies the balanced kappa_0.
    #[test]
    fn gradient_balance_lowers_kappa_once() {
        let on = AdaptiveSettings::default().with_balance(None, None, false).unwrap();
        let free = [true, true, false];
        let a = AdaptiveStiffness::new(on);
        assert!(!a.balance(&[-2.0, -1.0, -9.0], &[3.0, 0.5, 1e9], &free) && !a.wants_balance());
        assert_eq!(a.factor(), 1.0);
        let a = AdaptiveStiffness::new(on);
        assert!(!a.balance(&[0.0; 3], &[1.0; 3], &free) && a.wants_balance(), "no pair");
        assert!(!a.balance(&[-2.0, -1.0, 0.0], &[-1.0, 0.0, 0.0], &free) && a.wants_balance(), "pulling away");
        assert!(a.balance(&[-2.0, -1.0, 0.0], &[0.02, 0.01, 0.0], &free) && !a.wants_balance());
        assert!((a.factor() - 0.01).abs() < 1e-15 && a.doubling() == 1.0);
        assert!(!a.balance(&[-2.0, -1.0, 0.0], &[0.002, 0.001, 0.0], &free), "once");
        assert!(a.begin_solve(1e-3, 1.0) && (a.factor() - 0.02).abs() < 1e-15 && a.memory().factor == 2.0);
        let floor = AdaptiveStiffness::new(on.with_balance(None, Some(0.1), false).unwrap());
        assert!(floor.balance(&[-2.0, -1.0, 0.0], &[0.02, 0.01, 0.0], &free) && floor.factor() == 0.1);
        let given = AdaptiveStiffness::new(AdaptiveSettings::default().with_balance(None, None, true).unwrap());
        assert!(!given.wants_balance() && !given.balance(&[-2.0, -1.0, 0.0], &[0.02, 0.01, 0.0], &free));
        assert!(on.with_balance(None, Some(0.0), false).is_err() && on.with_balance(None, Some(2.0), false).is_err());
        // Restored as saved, balance included.
        let b = AdaptiveStiffness::new(on);
        b.restore(&a.memory()).unwrap();
        assert_eq!((b.factor(), b.wants_balance()), (a.factor(), false));
    }
}
