//! Property tests for stencil energies, for lamina's own terms and for users' terms alike
//! (cargo feature `testing`, on by default).
//!
//! [`stencil_property_tests!`](crate::stencil_property_tests) instantiates, for one energy,
//! a module of `#[test]` functions, one per [`Property`]; each samples stencils from a
//! proptest strategy (deterministic seed, [`PropertyConfig::cases`] cases) and calls the
//! matching `check_*` function of this module. The same checks can be called directly
//! (`check_*`, [`run_property`], [`run_all_properties`]), e.g. from an example's `main`.
//!
//! proptest is re-exported ([`proptest`](mod@proptest)), so users need no dependency of their own.
//!
//! # Error measures
//!
//! All comparisons use max-norm relative errors, `max|a - b| / max(max|a|, max|b|)`
//! ([`rel_err`]); balance and null-space residuals are relative to the stencil's force
//! scale `max(max|g|, max|H| s)`, `s` = [`stencil_size`]. Finite differences use the step
//! `h = fd_step * s` (central differences: the gradient from energies, the Hessian from AD
//! gradients), truncation error `O((h/s)^2)` and round-off `O(eps / (h/s))`, both well
//! below `1e-6` for `fd_step = 1e-5`.
//!
//! # Example
//!
//! ```
//! use lamina::energy::stretch::Stretch;
//! use lamina::testing;
//! // Checks every property of the edge energy on 8 random edges of size 1 cm (this is what
//! // `stencil_property_tests!` does, one `#[test]` per property).
//! let mut config = testing::PropertyConfig::<_, 6>::new(&Stretch);
//! config.cases = 8;
//! config.rest_from = Some(testing::stretch_rest_from);
//! testing::run_all_properties::<_, _, 6>(&Stretch, &testing::stretch_cases(1e-2), &config);
//! ```

pub use proptest;

use crate::diff::{StencilDim, forward as ad, numdual};
use crate::energy::hinge::{HingeRest, dihedral_angle, wrap_angle};
use crate::energy::stretch::StretchRest;
use crate::energy::{Derivs, Stencil};
use nalgebra::{Const, Rotation3, SMatrix, SVector, Unit, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestError, TestRng, TestRunner};
use std::f64::consts::PI;
use std::fmt;

// ---------------------------------------------------------------------------------------
// Error measures
// ---------------------------------------------------------------------------------------

/// Largest absolute entry of `a` (0 for an empty slice; NaN if any entry is NaN).
pub fn max_abs(a: &[f64]) -> f64 {
    a.iter().fold(0.0f64, |m, v| if v.is_nan() || m.is_nan() { f64::NAN } else { m.max(v.abs()) })
}

/// Max-norm relative error `max|a - b| / max(max|a|, max|b|)` of two equally long slices;
/// 0 if both are all zeros, NaN if any entry is not finite, infinite if the lengths differ.
pub fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    if a.iter().chain(b).any(|v| !v.is_finite()) {
        return f64::NAN;
    }
    let scale = max_abs(a).max(max_abs(b));
    if scale == 0.0 {
        return 0.0;
    }
    a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

/// [`rel_err`] of two matrices (or vectors) of the same shape.
pub fn rel_err_matrix<const R: usize, const C: usize>(a: &SMatrix<f64, R, C>, b: &SMatrix<f64, R, C>) -> f64 {
    rel_err(a.as_slice(), b.as_slice())
}

/// Relative error of two scalars, `|a - b| / max(|a|, |b|)` (0 if both are 0).
pub fn rel_err_scalar(a: f64, b: f64) -> f64 {
    rel_err(&[a], &[b])
}

/// Asymmetry `max|H - H^T| / max|H|` of a square matrix (0 for the zero matrix).
pub fn asymmetry<const N: usize>(h: &SMatrix<f64, N, N>) -> f64 {
    let scale = max_abs(h.as_slice());
    if scale == 0.0 {
        return 0.0;
    }
    max_abs((h - h.transpose()).as_slice()) / scale
}

/// Size (m) of a stencil: the largest distance between two of its nodes; for a one-node
/// stencil the largest coordinate magnitude, or 1 if that is 0.
pub fn stencil_size<const N: usize>(x: &SVector<f64, N>) -> f64 {
    let k = N / 3;
    let mut size: f64 = 0.0;
    for a in 0..k {
        for b in a + 1..k {
            let d = crate::diff::real::node(x, a) - crate::diff::real::node(x, b);
            size = size.max(d.norm());
        }
    }
    if size > 0.0 {
        size
    } else {
        let m = max_abs(x.as_slice());
        if m > 0.0 { m } else { 1.0 }
    }
}

/// Centroid (m) of a stencil's nodes.
pub fn centroid<const N: usize>(x: &SVector<f64, N>) -> Vector3<f64> {
    let k = (N / 3).max(1);
    (0..N / 3).fold(Vector3::zeros(), |s, a| s + crate::diff::real::node(x, a)) / k as f64
}

/// The six rigid modes of a stencil at `x`: three unit translations (per-node displacement
/// `e_c`, m) and three infinitesimal rotations about the centroid `c` with unit axes
/// (`omega_c x (x_a - c)`, m per rad).
pub fn rigid_modes<const N: usize>(x: &SVector<f64, N>) -> [SVector<f64, N>; 6] {
    let c = centroid(x);
    std::array::from_fn(|m| {
        SVector::from_fn(|i, _| {
            let (a, comp) = (i / 3, i % 3);
            if m < 3 {
                if comp == m { 1.0 } else { 0.0 }
            } else {
                let omega = Vector3::from_fn(|j, _| if j == m - 3 { 1.0 } else { 0.0 });
                omega.cross(&(crate::diff::real::node(x, a) - c))[comp]
            }
        })
    })
}

/// Force scale (N) of a stencil's derivatives: `max(max|g|, max|H| s)`.
pub fn force_scale<const N: usize>(d: &Derivs<N>, size: f64) -> f64 {
    max_abs(d.grad.as_slice()).max(max_abs(d.hess.as_slice()) * size)
}

/// Central finite differences around `x` with step `h` (m): the gradient from energies and
/// the Hessian from AD gradients ([`ad::gradient`]), symmetrized.
pub fn fd_derivs<S: Stencil<N>, const N: usize>(stencil: &S, x: &SVector<f64, N>, rest: &S::Rest, h: f64) -> Derivs<N>
where
    Const<N>: StencilDim<N>,
{
    let mut out = Derivs::<N>::zeros();
    out.value = stencil.energy(x, rest);
    let mut xp = *x;
    for j in 0..N {
        xp[j] = x[j] + h;
        let (ep, gp) = ad::gradient::<S, N>(stencil, &xp, rest);
        xp[j] = x[j] - h;
        let (em, gm) = ad::gradient::<S, N>(stencil, &xp, rest);
        xp[j] = x[j];
        out.grad[j] = (ep - em) / (2.0 * h);
        out.hess.set_column(j, &((gp - gm) / (2.0 * h)));
    }
    out.hess = (out.hess + out.hess.transpose()) * 0.5;
    out
}

// ---------------------------------------------------------------------------------------
// Rigid motions and strategies
// ---------------------------------------------------------------------------------------

/// A rigid motion `x -> R x + t` applied to every node of a stencil.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidMotion {
    /// The rotation `R`.
    pub rotation: Rotation3<f64>,
    /// The translation `t` (m).
    pub translation: Vector3<f64>,
}

impl RigidMotion {
    /// The identity.
    pub fn identity() -> Self {
        Self { rotation: Rotation3::identity(), translation: Vector3::zeros() }
    }
    /// The motion applied to every node of `x` (m).
    pub fn apply<const N: usize>(&self, x: &SVector<f64, N>) -> SVector<f64, N> {
        let mut y = *x;
        for a in 0..N / 3 {
            let p = self.rotation * crate::diff::real::node(x, a) + self.translation;
            y.fixed_rows_mut::<3>(3 * a).copy_from(&p);
        }
        y
    }
    /// The same rotation with the translation multiplied by `s`.
    pub fn scaled_translation(&self, s: f64) -> Self {
        Self { rotation: self.rotation, translation: self.translation * s }
    }
}

/// Uniformly random rotation axis and angle in [-pi, pi] (rad), translation with components
/// uniform in `[-translation, translation]` (m).
pub fn rigid_motion(translation: f64) -> impl Strategy<Value = RigidMotion> {
    let t = translation.abs();
    let axis = proptest::array::uniform::<_, 3>(-1.0..1.0f64)
        .prop_filter("axis too short", |a| Vector3::from(*a).norm() > 0.1);
    let shift = proptest::array::uniform::<_, 3>(-1.0..=1.0f64);
    (axis, -PI..PI, shift).prop_map(move |(axis, angle, shift)| RigidMotion {
        rotation: Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::from(axis)), angle),
        translation: Vector3::from(shift) * t,
    })
}

/// `10^e` with `e` uniform in `[log10 lo, log10 hi]`: a log-uniform value in `[lo, hi]`
/// (`0 < lo <= hi`).
pub fn log_uniform(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    let (a, b) = (lo.log10(), hi.log10().max(lo.log10()));
    (a..=b).prop_map(|e| 10f64.powf(e))
}

/// Random well-shaped stencils of `N / 3` nodes at length scale `scale` (m, > 0): nodes uniform
/// in the cube `[-scale, scale]^3`, kept only if every two nodes are at least `0.25 scale`
/// apart and every three span an area of at least `0.05 scale^2`.
pub fn well_shaped_coords<const N: usize>(scale: f64) -> impl Strategy<Value = SVector<f64, N>> {
    let s = scale.abs();
    proptest::array::uniform::<_, N>(-s..s).prop_map(SVector::from).prop_filter("badly shaped stencil", move |x| {
        let k = N / 3;
        let p = |a| crate::diff::real::node(x, a);
        for a in 0..k {
            for b in a + 1..k {
                if (p(a) - p(b)).norm() < 0.25 * s {
                    return false;
                }
                for c in b + 1..k {
                    if 0.5 * (p(b) - p(a)).cross(&(p(c) - p(a))).norm() < 0.05 * s * s {
                        return false;
                    }
                }
            }
        }
        true
    })
}

/// Random edges (N = 6): length uniform in `[0.5, 1.5] scale` (m), random direction and
/// position (within `scale` of the origin).
pub fn edge_coords(scale: f64) -> impl Strategy<Value = SVector<f64, 6>> {
    let s = scale.abs();
    (0.5..1.5f64, rigid_motion(s))
        .prop_map(move |(len, m)| m.apply(&SVector::<f64, 6>::from([0.0, 0.0, 0.0, len * s, 0.0, 0.0])))
}

/// Random well-shaped triangles (N = 9): base `l` uniform in `[0.5, 1.5] scale` (m), apex
/// above the base at a fraction in `[0.1, 0.9]` and height in `[0.4, 1.2] l`, then a random
/// rigid motion.
pub fn triangle_coords(scale: f64) -> impl Strategy<Value = SVector<f64, 9>> {
    let s = scale.abs();
    (0.5..1.5f64, 0.1..0.9f64, 0.4..1.2f64, rigid_motion(s)).prop_map(move |(len, a, h, m)| {
        let l = len * s;
        m.apply(&SVector::<f64, 9>::from([0.0, 0.0, 0.0, l, 0.0, 0.0, a * l, h * l, 0.0]))
    })
}

/// Random well-shaped hinges (N = 12, order x0, x1 | x2, x3): edge `l` uniform in
/// `[0.5, 1.5] scale` (m), each wing tip at a fraction in `[0.1, 0.9]` along the edge and a
/// height in `[0.4, 1.2] l`; the second wing folded by `phi` uniform in
/// `[-max_fold, max_fold]` (rad), so that the dihedral angle is `theta = -phi`; then a
/// random rigid motion.
pub fn hinge_coords(scale: f64, max_fold: f64) -> impl Strategy<Value = SVector<f64, 12>> {
    let s = scale.abs();
    let f = max_fold.abs().min(PI);
    (0.5..1.5f64, 0.1..0.9f64, 0.4..1.2f64, 0.1..0.9f64, 0.4..1.2f64, -f..=f, rigid_motion(s)).prop_map(
        move |(len, a2, h2, a3, h3, phi, m)| {
            let l = len * s;
            let (sn, cs) = phi.sin_cos();
            m.apply(&SVector::<f64, 12>::from([
                0.0,
                0.0,
                0.0,
                l,
                0.0,
                0.0,
                a2 * l,
                h2 * l,
                0.0,
                a3 * l,
                -h3 * l * cs,
                h3 * l * sn,
            ]))
        },
    )
}

/// Edges at scale `scale` (m) with rest data: strain `|e|/l - 1` of magnitude in
/// `[0.01, 0.5]` (either sign; kept away from 0 so that relative energy errors are
/// meaningful), `k_s` from Young's modulus log-uniform in `[1e5, 1e9]` Pa and thickness
/// log-uniform in `[1e-4, 1e-2]` m.
pub fn stretch_cases(scale: f64) -> impl Strategy<Value = (SVector<f64, 6>, StretchRest)> {
    (edge_coords(scale), 0.01..0.5f64, any::<bool>(), log_uniform(1e5, 1e9), log_uniform(1e-4, 1e-2)).prop_map(
        |(x, strain, compress, y, h)| {
            let len = (crate::diff::real::node(&x, 1) - crate::diff::real::node(&x, 0)).norm();
            let s = if compress { -strain } else { strain };
            (x, StretchRest::course(len / (1.0 + s), y, h))
        },
    )
}

/// Hinges at scale `scale` (m) with rest data: fold up to 3 rad ([`hinge_coords`]), rest
/// angle uniform in [-3, 3] rad, kept only if `|wrap(theta - theta_bar)|` is in
/// `[0.01, pi - 0.01]` (away from 0 for meaningful relative energy errors, away from the
/// wrap at pi where the gradient flips); `k_b` from Young's modulus log-uniform in
/// `[1e5, 1e9]` Pa and thickness log-uniform in `[1e-4, 1e-2]` m.
pub fn hinge_cases(scale: f64) -> impl Strategy<Value = (SVector<f64, 12>, HingeRest)> {
    (hinge_coords(scale, 3.0), -3.0..3.0f64, log_uniform(1e5, 1e9), log_uniform(1e-4, 1e-2))
        .prop_map(|(x, angle, y, h)| (x, HingeRest::course(angle, y, h)))
        .prop_filter("delta near 0 or pi", |(x, r)| {
            let d = wrap_angle(dihedral_angle(x) - r.angle).abs();
            (0.01..=PI - 0.01).contains(&d)
        })
}

/// Rest data of an edge at rest in configuration `x`: rest length `|x1 - x0|`, stiffness
/// kept from `r` (for [`PropertyConfig::rest_from`]).
pub fn stretch_rest_from(x: &SVector<f64, 6>, r: &StretchRest) -> StretchRest {
    StretchRest { length: (crate::diff::real::node(x, 1) - crate::diff::real::node(x, 0)).norm(), ..*r }
}

/// Rest data of a hinge at rest in configuration `x`: rest angle `theta(x)`, stiffness kept
/// from `r` (for [`PropertyConfig::rest_from`]).
pub fn hinge_rest_from(x: &SVector<f64, 12>, r: &HingeRest) -> HingeRest {
    HingeRest { angle: dihedral_angle(x), ..*r }
}

// ---------------------------------------------------------------------------------------
// Checks
// ---------------------------------------------------------------------------------------

/// The properties checked for an energy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Property {
    /// AD value, gradient and Hessian equal the hand-derived kernel's
    /// ([`PropertyConfig::tol_analytic`]); without a kernel, `analytic` returns `None`
    /// consistently with `has_analytic() == false`.
    AdVsAnalytic,
    /// AD equals the independent num-dual hyper-dual reference ([`PropertyConfig::tol_reference`]).
    AdVsNumDual,
    /// AD equals central finite differences ([`PropertyConfig::tol_fd`]).
    AdVsFd,
    /// The energy is unchanged by a rigid rotation + translation ([`PropertyConfig::tol_rigid`]);
    /// translation-invariant, frame-invariant stencils only.
    RigidInvariance,
    /// The gradient sums to zero (translation invariance) and carries no net torque about
    /// the centroid (frame invariance) ([`PropertyConfig::tol_balance`]).
    Balance,
    /// AD and analytic Hessians are symmetric (`1e-12`).
    HessianSymmetry,
    /// Translations are in the Hessian's null space, and `H (omega x (x - c)) = omega x g`
    /// for rotations (exact for frame-invariant energies at any configuration)
    /// ([`PropertyConfig::tol_balance`]).
    RigidModes,
    /// With rest data from the configuration ([`PropertyConfig::rest_from`]): `E = 0`,
    /// `g = 0`, all six rigid modes in the Hessian's null space; skipped without `rest_from`.
    RestState,
}

impl Property {
    /// Every property, in the order above.
    pub const ALL: [Property; 8] = [
        Property::AdVsAnalytic,
        Property::AdVsNumDual,
        Property::AdVsFd,
        Property::RigidInvariance,
        Property::Balance,
        Property::HessianSymmetry,
        Property::RigidModes,
        Property::RestState,
    ];
}

impl fmt::Display for Property {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

/// Settings of the property checks for one energy; [`PropertyConfig::new`] gives the
/// defaults documented per field.
pub struct PropertyConfig<Rest, const N: usize> {
    /// Cases per property (default 64).
    pub cases: u32,
    /// Whether the energy is invariant under rotations too (default true; honoured only for
    /// [`Stencil::TRANSLATION_INVARIANT`] stencils). Set false for e.g. an energy that
    /// depends on a fixed direction.
    pub frame_invariant: bool,
    /// AD vs analytic, relative (default `1e-9`).
    pub tol_analytic: f64,
    /// AD vs num-dual, relative (default `1e-10`).
    pub tol_reference: f64,
    /// AD vs finite differences, relative to the force scale (gradient) and to `max|H|`
    /// (Hessian) (default `1e-6`).
    pub tol_fd: f64,
    /// Finite-difference step relative to [`stencil_size`] (default `1e-5`).
    pub fd_step: f64,
    /// Rigid-motion invariance of the energy, relative (default `1e-12`).
    pub tol_rigid: f64,
    /// Force/torque balance, null-space and rest-state residuals relative to the force
    /// scale (default `1e-10`).
    pub tol_balance: f64,
    /// Rest data for which the sampled configuration is the rest state, given the sampled
    /// rest data (to keep its stiffness); `None` skips [`Property::RestState`].
    pub rest_from: Option<fn(&SVector<f64, N>, &Rest) -> Rest>,
}

impl<Rest, const N: usize> PropertyConfig<Rest, N> {
    /// The defaults for stencil `_stencil` (its type fixes `Rest`).
    pub fn new<S: Stencil<N, Rest = Rest>>(_stencil: &S) -> Self {
        Self {
            cases: 64,
            frame_invariant: true,
            tol_analytic: 1e-9,
            tol_reference: 1e-10,
            tol_fd: 1e-6,
            fd_step: 1e-5,
            tol_rigid: 1e-12,
            tol_balance: 1e-10,
            rest_from: None,
        }
    }
}

fn within(what: &str, err: f64, tol: f64) -> Result<(), String> {
    // NaN fails the comparison, so it is reported too.
    if err <= tol { Ok(()) } else { Err(format!("{what}: relative error {err:e} exceeds {tol:e}")) }
}

/// Compare two derivative sets (value, gradient, Hessian) by [`rel_err`].
pub fn compare_derivs<const N: usize>(what: &str, a: &Derivs<N>, b: &Derivs<N>, tol: f64) -> Result<(), String> {
    within(&format!("{what}: value"), rel_err_scalar(a.value, b.value), tol)?;
    within(&format!("{what}: gradient"), rel_err_matrix(&a.grad, &b.grad), tol)?;
    within(&format!("{what}: Hessian"), rel_err_matrix(&a.hess, &b.hess), tol)
}

/// AD vs the stencil's analytic kernel (relative `tol`); if the stencil has no kernel,
/// checks that `analytic` returns `None`.
pub fn check_ad_vs_analytic<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    tol: f64,
) -> Result<(), String>
where
    Const<N>: StencilDim<N>,
{
    match (stencil.has_analytic(), stencil.analytic(x, rest)) {
        (true, Some(an)) => compare_derivs("AD vs analytic", &crate::diff::ad::<S, N>(stencil, x, rest), &an, tol),
        (false, None) => Ok(()),
        (h, a) => {
            Err(format!("has_analytic() = {h} but analytic() returned {}", if a.is_some() { "Some" } else { "None" }))
        }
    }
}

/// Both AD drivers (forward second-order duals and the forward-over-reverse tape) vs
/// num-dual hyper-dual numbers (relative `tol`).
pub fn check_ad_vs_numdual<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    tol: f64,
) -> Result<(), String>
where
    Const<N>: StencilDim<N>,
{
    let reference = numdual::derivs(stencil, x, rest);
    compare_derivs("forward AD vs num-dual", &ad::derivs::<S, N>(stencil, x, rest), &reference, tol)?;
    compare_derivs("tape AD vs num-dual", &crate::diff::tape::derivs::<S, N>(stencil, x, rest), &reference, tol)
}

/// AD vs central finite differences ([`fd_derivs`], step `fd_step` times [`stencil_size`]):
/// gradient relative to the force scale, Hessian relative to `max|H|`, both within `tol`.
pub fn check_ad_vs_fd<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    tol: f64,
    fd_step: f64,
) -> Result<(), String>
where
    Const<N>: StencilDim<N>,
{
    let size = stencil_size(x);
    let d = crate::diff::ad::<S, N>(stencil, x, rest);
    let f = fd_derivs::<S, N>(stencil, x, rest, fd_step * size);
    let fs = force_scale(&d, size);
    let eg = if fs > 0.0 { max_abs((d.grad - f.grad).as_slice()) / fs } else { max_abs(f.grad.as_slice()) };
    within("AD vs FD: gradient (relative to the force scale)", eg, tol)?;
    within("AD vs FD: Hessian", rel_err_matrix(&d.hess, &f.hess), tol)
}

/// `E(R x + t) = E(x)` (relative `tol`) for `motion` with its translation scaled by the
/// stencil size.
pub fn check_rigid_invariance<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    motion: &RigidMotion,
    tol: f64,
) -> Result<(), String> {
    let y = motion.scaled_translation(stencil_size(x)).apply(x);
    let (e0, e1) = (stencil.energy(x, rest), stencil.energy(&y, rest));
    within(&format!("rigid invariance: E = {e0:e} J before, {e1:e} J after"), rel_err_scalar(e0, e1), tol)
}

/// The AD gradient sums to zero, and (if `torque`) carries no net torque about the
/// centroid, relative to `max|g|` (times the stencil size for the torque).
pub fn check_balance<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    tol: f64,
    torque: bool,
) -> Result<(), String>
where
    Const<N>: StencilDim<N>,
{
    let d = crate::diff::ad::<S, N>(stencil, x, rest);
    let gmax = max_abs(d.grad.as_slice());
    if !gmax.is_finite() {
        return Err(format!("gradient not finite: {:?}", d.grad));
    }
    if gmax == 0.0 {
        return Ok(());
    }
    let c = centroid(x);
    let (mut force, mut moment) = (Vector3::zeros(), Vector3::zeros());
    for a in 0..N / 3 {
        let g = crate::diff::real::node(&d.grad, a);
        force += g;
        moment += (crate::diff::real::node(x, a) - c).cross(&g);
    }
    within("net force / max|g|", max_abs(force.as_slice()) / gmax, tol)?;
    if torque {
        within("net torque / (max|g| size)", max_abs(moment.as_slice()) / (gmax * stencil_size(x)), tol)?;
    }
    Ok(())
}

/// AD (and, where it exists, analytic) Hessians are symmetric: [`asymmetry`] `<= tol`.
pub fn check_hessian_symmetry<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    tol: f64,
) -> Result<(), String>
where
    Const<N>: StencilDim<N>,
{
    within("AD Hessian asymmetry", asymmetry(&crate::diff::ad::<S, N>(stencil, x, rest).hess), tol)?;
    if let Some(an) = stencil.analytic(x, rest) {
        within("analytic Hessian asymmetry", asymmetry(&an.hess), tol)?;
    }
    Ok(())
}

/// Rigid modes of the AD Hessian at any configuration: `H t = 0` for translations `t`
/// (translation-invariant stencils) and, if `rotations`, `H v = omega x g` for the
/// rotation modes `v` of [`rigid_modes`]; residuals relative to the force scale.
pub fn check_rigid_modes<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    tol: f64,
    rotations: bool,
) -> Result<(), String>
where
    Const<N>: StencilDim<N>,
{
    if !S::TRANSLATION_INVARIANT {
        return Ok(());
    }
    let d = crate::diff::ad::<S, N>(stencil, x, rest);
    let size = stencil_size(x);
    let fs = force_scale(&d, size);
    if !fs.is_finite() {
        return Err("derivatives not finite".into());
    }
    if fs == 0.0 {
        return Ok(());
    }
    let modes = rigid_modes(x);
    for (m, v) in modes.iter().enumerate() {
        if m >= 3 && !rotations {
            break;
        }
        let mut r = d.hess * v;
        let norm = if m < 3 {
            fs / size
        } else {
            let omega = Vector3::from_fn(|j, _| if j == m - 3 { 1.0 } else { 0.0 });
            for a in 0..N / 3 {
                let w = omega.cross(&crate::diff::real::node(&d.grad, a));
                for c in 0..3 {
                    r[3 * a + c] -= w[c];
                }
            }
            fs
        };
        within(&format!("rigid mode {m} (0-2 translations, 3-5 rotations)"), max_abs(r.as_slice()) / norm, tol)?;
    }
    Ok(())
}

/// At rest (`rest` must make `x` the rest state): `E = 0` (relative to `max|H| s^2`),
/// `g = 0` and `H v = 0` for the rigid modes (relative to the force scale), for the AD and
/// (where it exists) the analytic backend. If the Hessian is exactly zero at rest, `E` and
/// `g` must be exactly zero.
pub fn check_rest_state<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    tol: f64,
    rotations: bool,
) -> Result<(), String>
where
    Const<N>: StencilDim<N>,
{
    let size = stencil_size(x);
    let mut backends = vec![("AD", crate::diff::ad::<S, N>(stencil, x, rest))];
    if let Some(an) = stencil.analytic(x, rest) {
        backends.push(("analytic", an));
    }
    for (name, d) in backends {
        let hmax = max_abs(d.hess.as_slice());
        if !hmax.is_finite() || !d.value.is_finite() {
            return Err(format!("{name}: derivatives not finite at rest"));
        }
        if hmax == 0.0 {
            // No stiffness scale to compare against (e.g. a quartic energy): exact zeros.
            if d.value == 0.0 && d.grad.iter().all(|g| *g == 0.0) {
                continue;
            }
            return Err(format!("{name}: zero Hessian at rest but E = {:e} J, g = {:?}", d.value, d.grad.as_slice()));
        }
        within(&format!("{name}: rest energy / (max|H| s^2)"), d.value.abs() / (hmax * size * size), tol)?;
        within(&format!("{name}: rest gradient / (max|H| s)"), max_abs(d.grad.as_slice()) / (hmax * size), tol)?;
        if S::TRANSLATION_INVARIANT {
            for (m, v) in rigid_modes(x).iter().enumerate() {
                if m >= 3 && !rotations {
                    break;
                }
                let scale = hmax * if m < 3 { 1.0 } else { size };
                within(&format!("{name}: rigid mode {m} at rest"), max_abs((d.hess * v).as_slice()) / scale, tol)?;
            }
        }
    }
    Ok(())
}

/// Check one property at one sample (`motion` is used by [`Property::RigidInvariance`]).
pub fn check_property<S: Stencil<N>, const N: usize>(
    property: Property,
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    motion: &RigidMotion,
    config: &PropertyConfig<S::Rest, N>,
) -> Result<(), String>
where
    Const<N>: StencilDim<N>,
{
    let frame = S::TRANSLATION_INVARIANT && config.frame_invariant;
    match property {
        Property::AdVsAnalytic => check_ad_vs_analytic::<S, N>(stencil, x, rest, config.tol_analytic),
        Property::AdVsNumDual => check_ad_vs_numdual::<S, N>(stencil, x, rest, config.tol_reference),
        Property::AdVsFd => check_ad_vs_fd::<S, N>(stencil, x, rest, config.tol_fd, config.fd_step),
        Property::RigidInvariance if frame => check_rigid_invariance(stencil, x, rest, motion, config.tol_rigid),
        Property::RigidInvariance => Ok(()),
        Property::Balance if S::TRANSLATION_INVARIANT => {
            check_balance::<S, N>(stencil, x, rest, config.tol_balance, frame)
        }
        Property::Balance => Ok(()),
        Property::HessianSymmetry => check_hessian_symmetry::<S, N>(stencil, x, rest, 1e-12),
        Property::RigidModes => check_rigid_modes::<S, N>(stencil, x, rest, config.tol_balance, frame),
        Property::RestState => match config.rest_from {
            Some(f) => check_rest_state::<S, N>(stencil, x, &f(x, rest), config.tol_balance, frame),
            None => Ok(()),
        },
    }
}

/// Run `property` on `config.cases` samples of `strategy` (deterministic seed, no failure
/// files) and panic with the failing (shrunk) sample and the reason if any fails: this is
/// a test assertion, meant for `#[test]` functions and examples.
pub fn run_property<S, St, const N: usize>(
    property: Property,
    stencil: &S,
    strategy: &St,
    config: &PropertyConfig<S::Rest, N>,
) where
    S: Stencil<N>,
    St: Strategy<Value = (SVector<f64, N>, S::Rest)>,
    Const<N>: StencilDim<N>,
{
    let runner_config = Config {
        cases: config.cases,
        failure_persistence: None,
        max_global_rejects: 64 * config.cases.max(16),
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(runner_config, TestRng::deterministic_rng(RngAlgorithm::ChaCha));
    let with_motion = (strategy, rigid_motion(1.0));
    let result = runner.run(&with_motion, |((x, rest), motion)| {
        check_property::<S, N>(property, stencil, &x, &rest, &motion, config).map_err(TestCaseError::fail)
    });
    match result {
        Ok(()) => {}
        Err(TestError::Fail(reason, ((x, rest), motion))) => panic!(
            "term '{}': property {property} failed: {reason}\n  x = {:?}\n  rest = {rest:?}\n  motion = {motion:?}",
            stencil.name(),
            x.as_slice()
        ),
        Err(TestError::Abort(reason)) => {
            panic!("term '{}': property {property}: sampling aborted: {reason}", stencil.name())
        }
    }
}

/// [`run_property`] for every [`Property`].
pub fn run_all_properties<S, St, const N: usize>(stencil: &S, strategy: &St, config: &PropertyConfig<S::Rest, N>)
where
    S: Stencil<N>,
    St: Strategy<Value = (SVector<f64, N>, S::Rest)>,
    Const<N>: StencilDim<N>,
{
    for p in Property::ALL {
        run_property::<S, St, N>(p, stencil, strategy, config);
    }
}

/// Instantiate the property tests of one energy: a module `$name` with one `#[test]` per
/// [`Property`](crate::testing::Property).
///
/// Arguments: the module name, the stencil value, `N` (3 x nodes), `R = N - 3`, a proptest
/// strategy of `(coordinates, rest data)` (see [`crate::testing`] for ready ones), then
/// optional `field = value` settings of [`PropertyConfig`](crate::testing::PropertyConfig).
/// Usable from any crate that depends on lamina with the `testing` feature (the default):
/// paths are `$crate::`-qualified and proptest is re-exported.
///
/// ```
/// use lamina::energy::hinge::Hinge;
/// use lamina::testing;
/// lamina::stencil_property_tests!(hinge_props, Hinge, 12, testing::hinge_cases(1e-2),
///     cases = 16, rest_from = Some(testing::hinge_rest_from));
/// # fn main() {}
/// ```
#[macro_export]
macro_rules! stencil_property_tests {
    ($name:ident, $stencil:expr, $n:expr, $strategy:expr $(, $key:ident = $val:expr)* $(,)?) => {
        #[allow(unused_imports)]
        mod $name {
            use super::*;

            fn run(property: $crate::testing::Property) {
                let stencil = $stencil;
                #[allow(unused_mut)]
                let mut config = $crate::testing::PropertyConfig::<_, { $n }>::new(&stencil);
                $( config.$key = $val; )*
                let strategy = $strategy;
                $crate::testing::run_property::<_, _, { $n }>(property, &stencil, &strategy, &config);
            }

            #[test]
            fn ad_vs_analytic() {
                run($crate::testing::Property::AdVsAnalytic)
            }
            #[test]
            fn ad_vs_num_dual() {
                run($crate::testing::Property::AdVsNumDual)
            }
            #[test]
            fn ad_vs_finite_differences() {
                run($crate::testing::Property::AdVsFd)
            }
            #[test]
            fn rigid_motion_invariance() {
                run($crate::testing::Property::RigidInvariance)
            }
            #[test]
            fn force_and_torque_balance() {
                run($crate::testing::Property::Balance)
            }
            #[test]
            fn hessian_symmetry() {
                run($crate::testing::Property::HessianSymmetry)
            }
            #[test]
            fn rigid_modes() {
                run($crate::testing::Property::RigidModes)
            }
            #[test]
            fn rest_state() {
                run($crate::testing::Property::RestState)
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::hinge::Hinge;
    use proptest::strategy::ValueTree;

    #[test]
    fn relative_errors_of_slices_matrices_and_symmetry() {
        assert_eq!(rel_err(&[1.0, -2.0], &[1.0, -2.0]), 0.0);
        assert_eq!(rel_err(&[0.0, 0.0], &[0.0, 0.0]), 0.0);
        assert!((rel_err(&[1.0, 4.0], &[1.0, 3.0]) - 0.25).abs() < 1e-16);
        assert!(rel_err(&[1.0], &[f64::NAN]).is_nan());
        assert_eq!(rel_err(&[1.0], &[1.0, 2.0]), f64::INFINITY);
        assert!((rel_err_scalar(2.0, -2.0) - 2.0).abs() < 1e-16);
        let h = SMatrix::<f64, 2, 2>::new(2.0, 1.0, 0.5, 4.0);
        assert!((asymmetry(&h) - 0.125).abs() < 1e-16);
        assert_eq!(max_abs(&[1.0, -3.0, 2.0]), 3.0);
    }

    #[test]
    fn rigid_modes_are_translations_and_rotations_about_the_centroid() {
        let x = SVector::<f64, 6>::from([0.0, 0.0, 0.0, 2.0, 0.0, 0.0]);
        let m = rigid_modes(&x);
        assert_eq!(m[0].as_slice(), &[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        // Rotation about z through the centroid (1, 0, 0): node 0 moves by -y, node 1 by +y.
        assert_eq!(m[5].as_slice(), &[0.0, -1.0, 0.0, 0.0, 1.0, 0.0]);
        assert_eq!(stencil_size(&x), 2.0);
        assert_eq!(centroid(&x), Vector3::new(1.0, 0.0, 0.0));
    }

    #[test]
    fn strategies_produce_what_they_promise() {
        let mut runner = TestRunner::deterministic();
        for _ in 0..200 {
            // hinge_coords: theta = -phi with |phi| <= 0.5; a rigid motion keeps theta.
            let x = hinge_coords(1e-2, 0.5).new_tree(&mut runner).unwrap().current();
            assert!(dihedral_angle(&x).abs() <= 0.5 + 1e-12);
            let s = stencil_size(&x);
            assert!((0.005..0.03).contains(&s), "size {s}");
            let (x, r) = hinge_cases(1e-2).new_tree(&mut runner).unwrap().current();
            let d = wrap_angle(dihedral_angle(&x) - r.angle).abs();
            assert!((0.01..=PI - 0.01).contains(&d));
            let (e, r) = stretch_cases(1e-2).new_tree(&mut runner).unwrap().current();
            let strain = (crate::diff::real::node(&e, 1) - crate::diff::real::node(&e, 0)).norm() / r.length - 1.0;
            assert!((0.01 - 1e-12..=0.5 + 1e-12).contains(&strain.abs()), "strain {strain}");
            let m = rigid_motion(2.0).new_tree(&mut runner).unwrap().current();
            assert!((m.rotation.matrix().determinant() - 1.0).abs() < 1e-12);
            assert!(max_abs(m.translation.as_slice()) <= 2.0);
            let y = log_uniform(1e3, 1e12).new_tree(&mut runner).unwrap().current();
            assert!((1e3 * (1.0 - 1e-12)..=1e12 * (1.0 + 1e-12)).contains(&y));
            let t = triangle_coords(1.0).new_tree(&mut runner).unwrap().current();
            let area = 0.5
                * (crate::diff::real::node(&t, 1) - crate::diff::real::node(&t, 0))
                    .cross(&(crate::diff::real::node(&t, 2) - crate::diff::real::node(&t, 0)))
                    .norm();
            assert!(area >= 0.5 * 0.25 * 0.4 - 1e-12, "area {area}");
        }
    }

    #[test]
    fn a_wrong_kernel_is_reported_with_its_sample() {
        // A hinge whose "analytic" kernel is off by 1e-6 must fail the AD-vs-analytic check.
        struct Skewed;
        impl Stencil<12> for Skewed {
            type Rest = HingeRest;
            const TRANSLATION_INVARIANT: bool = true;
            fn name(&self) -> &'static str {
                "skewed"
            }
            fn energy<T: crate::diff::real::Real>(&self, x: &SVector<T, 12>, r: &HingeRest) -> T {
                Hinge.energy(x, r)
            }
            fn analytic(&self, x: &SVector<f64, 12>, r: &HingeRest) -> Option<Derivs<12>> {
                Hinge.analytic(x, r).map(|mut d| {
                    d.hess *= 1.0 + 1e-6;
                    d
                })
            }
            fn has_analytic(&self) -> bool {
                true
            }
        }
        let x = SVector::<f64, 12>::from([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.5, 1.0, 0.0, 0.5, -1.0, 0.3]);
        let r = HingeRest { angle: 0.1, stiffness: 1.0 };
        let err = check_ad_vs_analytic::<Skewed, 12>(&Skewed, &x, &r, 1e-9).unwrap_err();
        assert!(err.contains("Hessian"), "{err}");
        assert!(check_ad_vs_analytic::<Hinge, 12>(&Hinge, &x, &r, 1e-9).is_ok());
        let mut config = PropertyConfig::<_, 12>::new(&Skewed);
        config.cases = 4;
        let panic = std::panic::catch_unwind(|| {
            run_property::<_, _, 12>(Property::AdVsAnalytic, &Skewed, &hinge_cases(1.0), &config)
        });
        assert!(panic.is_err());
    }
}
