//! Property tests for stencil energies, for lamina's own terms and for users' terms alike
//! (cargo feature `testing`, on by default).
//!
//! [`stencil_property_tests!`](crate::stencil_property_tests) instantiates, for one energy,
//! a module of `#[test]` functions, one per [`Property`]; each samples stencils from a
//! proptest strategy (deterministic seed, [`PropertyConfig::cases`] cases) and calls the
//! matching `check_*` function of this module. The same checks can be called directly
//! (`check_*`, [`check_property`], [`evaluate_property`], [`run_property`],
//! [`run_all_properties`]), e.g. from an example's `main`.
//!
//! proptest is re-exported ([`proptest`](mod@proptest)), so users need no dependency of their own.
//!
//! # Outcomes: passed, skipped, failed
//!
//! Not every property applies to every stencil. A property that does not apply is
//! [`PropertyOutcome::Skipped`] with the reason, never reported as passed:
//! [`check_property`] (one sample) and [`evaluate_property`] (a sampled run) return a
//! [`PropertyOutcome`]; [`run_property`] and [`run_all_properties`] also return it, print
//! `term '<name>': property <P> skipped: <reason>` to stderr for a skipped property (shown by
//! `cargo test -- --nocapture`, or for a failing test) and panic for a failed one. What
//! applies is decided from what the [`Stencil`] trait and the [`PropertyConfig`] tell:
//!
//! | property | checked when | otherwise |
//! |---|---|---|
//! | [`Property::AdVsAnalytic`] | `has_analytic()` | skipped (still failed if `analytic()` returns `Some` at a sample) |
//! | [`Property::AdVsNumDual`], [`Property::AdVsFd`], [`Property::HessianSymmetry`] | always | |
//! | [`Property::RigidInvariance`] | `TRANSLATION_INVARIANT`: rotation + translation if [`PropertyConfig::frame_invariant`], translation only if not | skipped |
//! | [`Property::Balance`] | `TRANSLATION_INVARIANT`: net force; net torque too if `frame_invariant` | skipped |
//! | [`Property::RigidModes`] | `TRANSLATION_INVARIANT`: translations; rotations too if `frame_invariant` | skipped |
//! | [`Property::RestState`] | [`PropertyConfig::rest_from`] is set (rigid modes at rest as for `RigidModes`) | skipped |
//! | [`Property::StrainForm`] | `strain()` returns `Some` at the sample | skipped if it returns `None` at every sample |
//!
//! An energy that is translation invariant but not rotation invariant (one depending on a
//! fixed direction) sets `frame_invariant = false`; a stencil that is not translation
//! invariant (a node tied to a fixed point) gets no rigid-motion checks at all, since the
//! trait cannot tell whether it has any other symmetry.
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
//! use lamina::testing::{self, Property, PropertyOutcome};
//! // Checks every property of the edge energy on 8 random edges of size 1 cm (this is what
//! // `stencil_property_tests!` does, one `#[test]` per property).
//! let mut config = testing::PropertyConfig::<_, 6>::new(&Stretch);
//! config.cases = 8;
//! config.rest_from = Some(testing::stretch_rest_from);
//! let outcomes = testing::run_all_properties::<_, _, 6>(&Stretch, &testing::stretch_cases(1e-2), &config);
//! // The edge energy has a kernel, a strain form and rest data: every property applies.
//! assert!(outcomes.iter().all(|(_, o)| *o == PropertyOutcome::Passed));
//! assert_eq!(outcomes.len(), Property::ALL.len());
//! ```
//!
//! # Contact tests
//!
//! [`triangles_intersect`] decides exactly (orientation predicates in adaptive precision)
//! whether two triangles meet; [`mesh_self_intersections`] lists a mesh state's intersecting
//! pairs of triangles that share no node ("no accepted state intersects").

pub use proptest;

pub use crate::contact::intersect::{
    mesh_self_intersections, orient2d_sign, orient3d_sign, segment_meets_triangle, triangles_intersect,
};

use crate::diff::{StencilDim, forward as ad, numdual};
use crate::energy::hinge::{HingeRest, dihedral_angle, wrap_angle};
use crate::energy::stretch::StretchRest;
use crate::energy::{Derivs, Stencil};
use nalgebra::{Const, Rotation3, SMatrix, SVector, Unit, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestError, TestRng, TestRunner};
use std::cell::RefCell;
use std::f64::consts::PI;
use std::fmt;

/// The path of a mesh of another simulator kept beside the repository, in
/// `../shared/meshes/NAME` (Py-DiSMech's, GPL-3.0: not lamina's to ship; see that folder's
/// README), or `None` after saying on stderr `skipped: mesh not present: PATH` so that a test
/// needing it tells that it skipped rather than passing silently.
pub fn shared_mesh(name: &str) -> Option<std::path::PathBuf> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes").join(name);
    if path.exists() {
        return Some(path);
    }
    eprintln!(
        "skipped: mesh not present: {} (Py-DiSMech's tests/resources, GPL-3.0, kept outside the repository)",
        path.display()
    );
    None
}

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
            (x, StretchRest::for_material(len / (1.0 + s), &crate::energy::Material::new(y, h)))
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
        .prop_map(|(x, angle, y, h)| (x, HingeRest::for_material(angle, &crate::energy::Material::new(y, h))))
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
    /// ([`PropertyConfig::tol_analytic`]). Skipped without a kernel (`has_analytic()` false),
    /// after checking that `analytic` then returns `None`.
    AdVsAnalytic,
    /// AD equals the independent num-dual hyper-dual reference ([`PropertyConfig::tol_reference`]).
    AdVsNumDual,
    /// AD equals central finite differences ([`PropertyConfig::tol_fd`]).
    AdVsFd,
    /// The energy is unchanged by a rigid rotation + translation ([`PropertyConfig::tol_rigid`]);
    /// by a translation only if not [`PropertyConfig::frame_invariant`]. Skipped for a stencil
    /// that is not [`Stencil::TRANSLATION_INVARIANT`].
    RigidInvariance,
    /// The gradient sums to zero (translation invariance) and, if
    /// [`PropertyConfig::frame_invariant`], carries no net torque about the centroid
    /// ([`PropertyConfig::tol_balance`]). Skipped for a stencil that is not
    /// [`Stencil::TRANSLATION_INVARIANT`].
    Balance,
    /// AD and analytic Hessians are symmetric (`1e-12`).
    HessianSymmetry,
    /// Translations are in the Hessian's null space, and, if
    /// [`PropertyConfig::frame_invariant`], `H (omega x (x - c)) = omega x g` for rotations
    /// (exact for frame-invariant energies at any configuration)
    /// ([`PropertyConfig::tol_balance`]). Skipped for a stencil that is not
    /// [`Stencil::TRANSLATION_INVARIANT`].
    RigidModes,
    /// With rest data from the configuration ([`PropertyConfig::rest_from`]): `E = 0`,
    /// `g = 0`, and for a translation-invariant stencil the rigid modes (as for
    /// [`Property::RigidModes`]) in the Hessian's null space; skipped without `rest_from`.
    RestState,
    /// The strain form `E = 1/2 k s^2` ([`Stencil::strain`]) that the Gauss-Newton Hessian
    /// mode trusts agrees with [`Stencil::energy`], and the Gauss-Newton gradient `k s grad(s)`
    /// equals the exact AD gradient ([`check_strain_form`], [`PropertyConfig::tol_strain`]).
    /// Skipped if `strain` returns `None` at every sample.
    StrainForm,
}

impl Property {
    /// Every property, in the order above.
    pub const ALL: [Property; 9] = [
        Property::AdVsAnalytic,
        Property::AdVsNumDual,
        Property::AdVsFd,
        Property::RigidInvariance,
        Property::Balance,
        Property::HessianSymmetry,
        Property::RigidModes,
        Property::RestState,
        Property::StrainForm,
    ];
}

impl fmt::Display for Property {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

/// The outcome of checking one [`Property`] (at one sample, [`check_property`], or on a
/// sampled run, [`evaluate_property`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PropertyOutcome {
    /// The property applies and holds (at every sample checked).
    Passed,
    /// The property does not apply to this stencil or configuration (the reason); nothing
    /// was asserted.
    Skipped(String),
    /// The property applies and does not hold: the reason (and, from [`evaluate_property`],
    /// the shrunk failing sample).
    Failed(String),
}

impl PropertyOutcome {
    /// True for [`PropertyOutcome::Passed`].
    pub fn is_passed(&self) -> bool {
        matches!(self, PropertyOutcome::Passed)
    }
    /// True for [`PropertyOutcome::Skipped`].
    pub fn is_skipped(&self) -> bool {
        matches!(self, PropertyOutcome::Skipped(_))
    }
    /// True for [`PropertyOutcome::Failed`].
    pub fn is_failed(&self) -> bool {
        matches!(self, PropertyOutcome::Failed(_))
    }
}

impl From<Result<(), String>> for PropertyOutcome {
    /// `Ok` is [`PropertyOutcome::Passed`], `Err` [`PropertyOutcome::Failed`].
    fn from(r: Result<(), String>) -> Self {
        match r {
            Ok(()) => PropertyOutcome::Passed,
            Err(e) => PropertyOutcome::Failed(e),
        }
    }
}

impl fmt::Display for PropertyOutcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PropertyOutcome::Passed => f.write_str("passed"),
            PropertyOutcome::Skipped(r) => write!(f, "skipped: {r}"),
            PropertyOutcome::Failed(r) => write!(f, "failed: {r}"),
        }
    }
}

/// Settings of the property checks for one energy; [`PropertyConfig::new`] gives the
/// defaults documented per field.
pub struct PropertyConfig<Rest, const N: usize> {
    /// Cases per property (default 64).
    pub cases: u32,
    /// Whether the energy is invariant under rotations too (default true; honoured only for
    /// [`Stencil::TRANSLATION_INVARIANT`] stencils). Set false for e.g. an energy that
    /// depends on a fixed direction: the rigid-motion checks then cover translations only.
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
    /// Strain form vs energy, relative to `max(|E|, f64::MIN_POSITIVE)`, and Gauss-Newton vs
    /// exact AD gradient, relative ([`rel_err`]) (default `1e-12`: both are the same
    /// function up to round-off).
    pub tol_strain: f64,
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
            tol_strain: 1e-12,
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

/// Rigid modes of the AD Hessian at any configuration: `H t = 0` for translations `t` and,
/// if `rotations`, `H v = omega x g` for the rotation modes `v` of [`rigid_modes`];
/// residuals relative to the force scale. Meaningful for translation-invariant stencils only
/// ([`check_property`] skips the others).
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

/// The strain form against the energy, where the stencil has one ([`Stencil::strain`]
/// returns `Some((s, k))`; an error if it returns `None`): `k` finite and non-negative (so
/// that the Gauss-Newton Hessian `k grad(s) grad(s)^T` is positive semi-definite);
/// `|E - 1/2 k s^2| <= tol max(|E|, f64::MIN_POSITIVE)`; and the Gauss-Newton gradient
/// `k s grad(s)` ([`crate::diff::gauss_newton`]) equal to the exact AD gradient
/// ([`crate::diff::ad`]) within [`rel_err`] `tol`, which holds exactly in exact arithmetic
/// since `grad(1/2 k s^2) = k s grad(s)`.
pub fn check_strain_form<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    tol: f64,
) -> Result<(), String>
where
    Const<N>: StencilDim<N>,
{
    let Some((s, k)) = stencil.strain(x, rest) else {
        return Err("strain() returned None: no strain form to check".into());
    };
    if !(k.is_finite() && k >= 0.0) {
        return Err(format!("strain form: stiffness k = {k:e} J is not finite and non-negative"));
    }
    let e = stencil.energy(x, rest);
    let es = 0.5 * k * s * s;
    within(
        &format!("strain form: E = {e:e} J but 1/2 k s^2 = {es:e} J (s = {s:e}, k = {k:e} J)"),
        (e - es).abs() / e.abs().max(f64::MIN_POSITIVE),
        tol,
    )?;
    let Some(gn) = crate::diff::gauss_newton::<S, N>(stencil, x, rest) else {
        return Err("strain() returned Some for f64 but None for dual numbers".into());
    };
    let exact = crate::diff::ad::<S, N>(stencil, x, rest);
    within(
        "strain form: Gauss-Newton gradient k s grad(s) vs exact AD gradient",
        rel_err_matrix(&gn.grad, &exact.grad),
        tol,
    )
}

/// Why `property` does not apply to `stencil` with `config`, decided from the trait and the
/// configuration alone (the table in the [module docs](self)); `None` if it applies.
/// [`Property::StrainForm`] depends on the sample (`strain` may return `None`) and is
/// decided by [`check_property`].
pub fn skip_reason<S: Stencil<N>, const N: usize>(
    property: Property,
    stencil: &S,
    config: &PropertyConfig<S::Rest, N>,
) -> Option<String> {
    match property {
        Property::AdVsAnalytic if !stencil.has_analytic() => Some("no analytic kernel (has_analytic() = false)".into()),
        Property::RigidInvariance | Property::Balance | Property::RigidModes if !S::TRANSLATION_INVARIANT => {
            Some("not translation invariant (TRANSLATION_INVARIANT = false): no rigid motions to check".into())
        }
        Property::RestState if config.rest_from.is_none() => {
            Some("no rest data from the configuration (PropertyConfig::rest_from = None)".into())
        }
        _ => None,
    }
}

/// Check one property at one sample (`motion` is used by [`Property::RigidInvariance`]):
/// [`PropertyOutcome::Skipped`] if it does not apply ([`skip_reason`]; for
/// [`Property::StrainForm`], if `strain` returns `None` here), otherwise passed or failed.
/// A skipped [`Property::AdVsAnalytic`] is still failed if `analytic` returns `Some`
/// although `has_analytic()` is false.
#[must_use]
pub fn check_property<S: Stencil<N>, const N: usize>(
    property: Property,
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    motion: &RigidMotion,
    config: &PropertyConfig<S::Rest, N>,
) -> PropertyOutcome
where
    Const<N>: StencilDim<N>,
{
    if let Some(reason) = skip_reason(property, stencil, config) {
        if property == Property::AdVsAnalytic
            && let Err(e) = check_ad_vs_analytic::<S, N>(stencil, x, rest, config.tol_analytic)
        {
            return PropertyOutcome::Failed(e);
        }
        return PropertyOutcome::Skipped(reason);
    }
    let frame = S::TRANSLATION_INVARIANT && config.frame_invariant;
    match property {
        Property::AdVsAnalytic => check_ad_vs_analytic::<S, N>(stencil, x, rest, config.tol_analytic),
        Property::AdVsNumDual => check_ad_vs_numdual::<S, N>(stencil, x, rest, config.tol_reference),
        Property::AdVsFd => check_ad_vs_fd::<S, N>(stencil, x, rest, config.tol_fd, config.fd_step),
        Property::RigidInvariance if frame => check_rigid_invariance(stencil, x, rest, motion, config.tol_rigid),
        Property::RigidInvariance => {
            let shift = RigidMotion { rotation: Rotation3::identity(), translation: motion.translation };
            check_rigid_invariance(stencil, x, rest, &shift, config.tol_rigid)
        }
        Property::Balance => check_balance::<S, N>(stencil, x, rest, config.tol_balance, frame),
        Property::HessianSymmetry => check_hessian_symmetry::<S, N>(stencil, x, rest, 1e-12),
        Property::RigidModes => check_rigid_modes::<S, N>(stencil, x, rest, config.tol_balance, frame),
        Property::RestState => match config.rest_from {
            Some(f) => check_rest_state::<S, N>(stencil, x, &f(x, rest), config.tol_balance, frame),
            None => unreachable!("skip_reason skips RestState without rest_from"),
        },
        Property::StrainForm => {
            if stencil.strain(x, rest).is_none() {
                return PropertyOutcome::Skipped("no strain form (strain() returns None)".into());
            }
            check_strain_form::<S, N>(stencil, x, rest, config.tol_strain)
        }
    }
    .into()
}

/// Check `property` on `config.cases` samples of `strategy` (deterministic seed, no failure
/// files) without panicking: [`PropertyOutcome::Failed`] with the reason and the failing
/// (shrunk) sample if any sample fails; [`PropertyOutcome::Skipped`] if the property does
/// not apply (decided without sampling, from [`skip_reason`]; for [`Property::AdVsAnalytic`]
/// after checking every sample's `analytic` is `None`; for [`Property::StrainForm`] if no
/// sample has a strain form); [`PropertyOutcome::Passed`] otherwise.
#[must_use]
pub fn evaluate_property<S, St, const N: usize>(
    property: Property,
    stencil: &S,
    strategy: &St,
    config: &PropertyConfig<S::Rest, N>,
) -> PropertyOutcome
where
    S: Stencil<N>,
    St: Strategy<Value = (SVector<f64, N>, S::Rest)>,
    Const<N>: StencilDim<N>,
{
    if property != Property::AdVsAnalytic
        && let Some(reason) = skip_reason(property, stencil, config)
    {
        return PropertyOutcome::Skipped(reason);
    }
    let runner_config = Config {
        cases: config.cases,
        failure_persistence: None,
        max_global_rejects: 64 * config.cases.max(16),
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(runner_config, TestRng::deterministic_rng(RngAlgorithm::ChaCha));
    let with_motion = (strategy, rigid_motion(1.0));
    // What the samples that did not fail said: (any passed, the first skip reason).
    let seen = RefCell::new((false, None::<String>));
    let result = runner.run(&with_motion, |((x, rest), motion)| {
        match check_property::<S, N>(property, stencil, &x, &rest, &motion, config) {
            PropertyOutcome::Passed => seen.borrow_mut().0 = true,
            PropertyOutcome::Skipped(r) => {
                seen.borrow_mut().1.get_or_insert(r);
            }
            PropertyOutcome::Failed(e) => return Err(TestCaseError::fail(e)),
        }
        Ok(())
    });
    match result {
        Ok(()) => match seen.into_inner() {
            (false, Some(reason)) => PropertyOutcome::Skipped(reason),
            (false, None) => PropertyOutcome::Skipped("no samples (cases = 0)".into()),
            (true, _) => PropertyOutcome::Passed,
        },
        Err(TestError::Fail(reason, ((x, rest), motion))) => PropertyOutcome::Failed(format!(
            "term '{}': property {property} failed: {reason}\n  x = {:?}\n  rest = {rest:?}\n  motion = {motion:?}",
            stencil.name(),
            x.as_slice()
        )),
        Err(TestError::Abort(reason)) => PropertyOutcome::Failed(format!(
            "term '{}': property {property}: sampling aborted: {reason}",
            stencil.name()
        )),
    }
}

/// [`evaluate_property`] as a test assertion, meant for `#[test]` functions and examples:
/// panics with the reason and the failing (shrunk) sample if the property fails, prints
/// `term '<name>': property <P> skipped: <reason>` to stderr if it does not apply, and
/// returns the outcome ([`PropertyOutcome::Passed`] or [`PropertyOutcome::Skipped`]).
pub fn run_property<S, St, const N: usize>(
    property: Property,
    stencil: &S,
    strategy: &St,
    config: &PropertyConfig<S::Rest, N>,
) -> PropertyOutcome
where
    S: Stencil<N>,
    St: Strategy<Value = (SVector<f64, N>, S::Rest)>,
    Const<N>: StencilDim<N>,
{
    let outcome = evaluate_property::<S, St, N>(property, stencil, strategy, config);
    match &outcome {
        PropertyOutcome::Failed(message) => panic!("{message}"),
        PropertyOutcome::Skipped(reason) => {
            eprintln!("term '{}': property {property} skipped: {reason}", stencil.name())
        }
        PropertyOutcome::Passed => {}
    }
    outcome
}

/// [`run_property`] for every [`Property`], in the order of [`Property::ALL`]: panics at the
/// first failure, prints the skipped ones, and returns every property's outcome.
pub fn run_all_properties<S, St, const N: usize>(
    stencil: &S,
    strategy: &St,
    config: &PropertyConfig<S::Rest, N>,
) -> Vec<(Property, PropertyOutcome)>
where
    S: Stencil<N>,
    St: Strategy<Value = (SVector<f64, N>, S::Rest)>,
    Const<N>: StencilDim<N>,
{
    Property::ALL.iter().map(|&p| (p, run_property::<S, St, N>(p, stencil, strategy, config))).collect()
}

/// Instantiate the property tests of one energy: a module `$name` with one `#[test]` per
/// [`Property`](crate::testing::Property), each a [`run_property`](crate::testing::run_property):
/// it fails with the failing sample if the property fails; a property that does not apply to
/// the stencil (see the table in [`crate::testing`]) is not asserted, and its test prints
/// `term '<name>': property <P> skipped: <reason>` to stderr (`cargo test -- --nocapture`
/// shows it) instead of silently passing.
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

            fn run(property: $crate::testing::Property) -> $crate::testing::PropertyOutcome {
                let stencil = $stencil;
                #[allow(unused_mut)]
                let mut config = $crate::testing::PropertyConfig::<_, { $n }>::new(&stencil);
                $( config.$key = $val; )*
                let strategy = $strategy;
                // Panics on failure; prints "skipped: <reason>" for a property that does not apply.
                $crate::testing::run_property::<_, _, { $n }>(property, &stencil, &strategy, &config)
            }

            #[test]
            fn ad_vs_analytic() {
                run($crate::testing::Property::AdVsAnalytic);
            }
            #[test]
            fn ad_vs_num_dual() {
                run($crate::testing::Property::AdVsNumDual);
            }
            #[test]
            fn ad_vs_finite_differences() {
                run($crate::testing::Property::AdVsFd);
            }
            #[test]
            fn rigid_motion_invariance() {
                run($crate::testing::Property::RigidInvariance);
            }
            #[test]
            fn force_and_torque_balance() {
                run($crate::testing::Property::Balance);
            }
            #[test]
            fn hessian_symmetry() {
                run($crate::testing::Property::HessianSymmetry);
            }
            #[test]
            fn rigid_modes() {
                run($crate::testing::Property::RigidModes);
            }
            #[test]
            fn rest_state() {
                run($crate::testing::Property::RestState);
            }
            #[test]
            fn strain_form() {
                run($crate::testing::Property::StrainForm);
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diff::real::Real;
    use crate::energy::hinge::Hinge;
    use crate::energy::stretch::{Stretch, edge_strain};
    use proptest::strategy::ValueTree;

    /// A spring tying a node to a fixed anchor point, `E = 1/2 k |x - a|^2` (N = 3): not
    /// translation invariant, no kernel, no strain form.
    struct Anchor;
    impl Stencil<3> for Anchor {
        type Rest = ([f64; 3], f64); // anchor point (m), stiffness (N/m)
        fn name(&self) -> &'static str {
            "anchor"
        }
        fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &Self::Rest) -> T {
            let d = crate::diff::real::node(x, 0)
                - Vector3::new(T::from_f64(r.0[0]), T::from_f64(r.0[1]), T::from_f64(r.0[2]));
            crate::diff::real::dot(&d, &d) * (0.5 * r.1)
        }
    }

    /// A node within 1 m of its anchor, k in [1, 100] N/m.
    fn anchor_cases() -> impl Strategy<Value = (SVector<f64, 3>, ([f64; 3], f64))> {
        (prop::array::uniform3(-1.0..1.0f64), prop::array::uniform3(-1.0..1.0f64), 1.0..100.0f64)
            .prop_map(|(x, a, k)| (SVector::from(x), (a, k)))
    }

    fn anchor_rest_from(x: &SVector<f64, 3>, r: &([f64; 3], f64)) -> ([f64; 3], f64) {
        ([x[0], x[1], x[2]], r.1)
    }

    #[test]
    fn properties_that_do_not_apply_to_a_stencil_are_skipped_not_passed() {
        let mut config = PropertyConfig::<_, 3>::new(&Anchor);
        config.cases = 16;
        config.rest_from = Some(anchor_rest_from);
        let strategy = anchor_cases();
        // Not translation invariant: no rigid-motion property applies, whatever the sample.
        for p in [Property::Balance, Property::RigidInvariance, Property::RigidModes] {
            let o = evaluate_property::<_, _, 3>(p, &Anchor, &strategy, &config);
            match &o {
                PropertyOutcome::Skipped(r) => assert!(r.contains("TRANSLATION_INVARIANT = false"), "{p}: {r}"),
                _ => panic!("{p} of a non-translation-invariant stencil: {o}, expected skipped"),
            }
            // One sample, directly: skipped too (it used to be Ok).
            let (x, r) = (SVector::<f64, 3>::new(1.0, 2.0, 3.0), ([0.0; 3], 10.0));
            assert!(check_property::<_, 3>(p, &Anchor, &x, &r, &RigidMotion::identity(), &config).is_skipped());
        }
        // No kernel, no strain form: skipped; the rest are checked and hold.
        let outcomes = run_all_properties::<_, _, 3>(&Anchor, &strategy, &config);
        assert_eq!(outcomes.len(), 9);
        for (p, o) in &outcomes {
            let skipped = matches!(
                p,
                Property::AdVsAnalytic
                    | Property::Balance
                    | Property::RigidInvariance
                    | Property::RigidModes
                    | Property::StrainForm
            );
            assert_eq!(o.is_skipped(), skipped, "{p}: {o}");
            assert_eq!(o.is_passed(), !skipped, "{p}: {o}");
        }
        // Without rest data from the configuration, the rest state is skipped as well.
        config.rest_from = None;
        let o = evaluate_property::<_, _, 3>(Property::RestState, &Anchor, &strategy, &config);
        assert!(matches!(&o, PropertyOutcome::Skipped(r) if r.contains("rest_from")), "{o}");

        // The hinge (translation and frame invariant, kernel, strain form, rest data):
        // every property applies and passes.
        let mut config = PropertyConfig::<_, 12>::new(&Hinge);
        config.cases = 16;
        config.rest_from = Some(hinge_rest_from);
        for (p, o) in run_all_properties::<_, _, 12>(&Hinge, &hinge_cases(1e-2), &config) {
            assert_eq!(o, PropertyOutcome::Passed, "hinge {p}");
        }
    }

    #[test]
    fn a_translation_but_not_rotation_invariant_energy_gets_the_translation_checks() {
        // E = 1/2 k ((z1 - z0) - l)^2: a spring along the fixed direction z. Translation
        // invariant, not frame invariant; l in [2, 3] m keeps |z1 - z0 - l| >= 0.5 m.
        struct Vertical;
        impl Stencil<6> for Vertical {
            type Rest = (f64, f64); // rest height l (m), stiffness k (N/m)
            const TRANSLATION_INVARIANT: bool = true;
            fn name(&self) -> &'static str {
                "vertical"
            }
            fn energy<T: Real>(&self, x: &SVector<T, 6>, r: &(f64, f64)) -> T {
                let d = x[5] - x[2] - r.0;
                d * d * (0.5 * r.1)
            }
        }
        let strategy = (edge_coords(1.0), 2.0..3.0f64, 1.0..10.0f64).prop_map(|(x, l, k)| (x, (l, k)));
        let mut config = PropertyConfig::<_, 6>::new(&Vertical);
        config.cases = 16;
        config.frame_invariant = false;
        for p in [Property::RigidInvariance, Property::Balance, Property::RigidModes] {
            let o = evaluate_property::<_, _, 6>(p, &Vertical, &strategy, &config);
            assert_eq!(o, PropertyOutcome::Passed, "{p} (translations only)");
        }
        // Claimed frame invariant, the rotation checks are made, and they fail.
        config.frame_invariant = true;
        for p in [Property::RigidInvariance, Property::Balance, Property::RigidModes] {
            let o = evaluate_property::<_, _, 6>(p, &Vertical, &strategy, &config);
            assert!(o.is_failed(), "{p} with rotations: {o}");
        }
    }

    #[test]
    fn analytic_returning_some_without_has_analytic_fails_rather_than_skips() {
        struct Undeclared;
        impl Stencil<12> for Undeclared {
            type Rest = HingeRest;
            const TRANSLATION_INVARIANT: bool = true;
            fn name(&self) -> &'static str {
                "undeclared"
            }
            fn energy<T: Real>(&self, x: &SVector<T, 12>, r: &HingeRest) -> T {
                Hinge.energy(x, r)
            }
            fn analytic(&self, x: &SVector<f64, 12>, r: &HingeRest) -> Option<Derivs<12>> {
                Hinge.analytic(x, r)
            }
        }
        let mut config = PropertyConfig::<_, 12>::new(&Undeclared);
        config.cases = 4;
        let o = evaluate_property::<_, _, 12>(Property::AdVsAnalytic, &Undeclared, &hinge_cases(1e-2), &config);
        assert!(matches!(&o, PropertyOutcome::Failed(m) if m.contains("has_analytic() = false")), "{o}");
    }

    /// The edge energy `1/2 k s^2` with a strain form that is off: `wrong` gives `(2 s, k)`,
    /// `!wrong` gives the right value with its derivatives dropped (a constant).
    struct BadStrain {
        wrong: bool,
    }
    impl Stencil<6> for BadStrain {
        type Rest = StretchRest;
        const TRANSLATION_INVARIANT: bool = true;
        fn name(&self) -> &'static str {
            "bad_strain"
        }
        fn energy<T: Real>(&self, x: &SVector<T, 6>, r: &StretchRest) -> T {
            Stretch.energy(x, r)
        }
        fn strain<T: Real>(&self, x: &SVector<T, 6>, r: &StretchRest) -> Option<(T, f64)> {
            let s = edge_strain(x, r);
            Some((if self.wrong { s * 2.0 } else { T::from_f64(s.re()) }, r.stiffness))
        }
    }

    #[test]
    fn a_strain_form_that_disagrees_with_the_energy_is_reported_with_its_sample() {
        // |e| = 2 m, l = 1 m, k = 2 J: s = 1, E = 1 J; the wrong form gives 1/2 k (2 s)^2 = 4 J,
        // relative error |1 - 4| / 1 = 3 (exact in floating point).
        let x = SVector::<f64, 6>::from([0.0, 0.0, 0.0, 2.0, 0.0, 0.0]);
        let r = StretchRest { length: 1.0, stiffness: 2.0 };
        let err = check_strain_form::<_, 6>(&BadStrain { wrong: true }, &x, &r, 1e-12).unwrap_err();
        assert!(err.contains("E = 1e0 J but 1/2 k s^2 = 4e0 J") && err.contains("relative error 3e0"), "{err}");
        // Right value, no derivatives: the Gauss-Newton gradient is 0 while grad E = k s grad s
        // = (-1, 0, 0, 1, 0, 0) N, so the relative gradient error is exactly 1.
        let err = check_strain_form::<_, 6>(&BadStrain { wrong: false }, &x, &r, 1e-12).unwrap_err();
        assert!(err.contains("Gauss-Newton gradient") && err.contains("relative error 1e0"), "{err}");
        // The real edge energy's form is exact here: E = 1/2 k s^2 and k s grad s agree.
        check_strain_form::<_, 6>(&Stretch, &x, &r, 1e-12).unwrap();
        assert!(check_strain_form::<_, 3>(&Anchor, &SVector::zeros(), &([1.0; 3], 1.0), 1e-12).is_err());

        // Sampled: failed with the (shrunk) sample, not passed or skipped.
        let mut config = PropertyConfig::<_, 6>::new(&Stretch);
        config.cases = 16;
        for wrong in [true, false] {
            let o =
                evaluate_property::<_, _, 6>(Property::StrainForm, &BadStrain { wrong }, &stretch_cases(1e-2), &config);
            match &o {
                PropertyOutcome::Failed(m) => {
                    assert!(m.contains("property StrainForm failed: strain form") && m.contains("x = ["), "{m}")
                }
                _ => panic!("wrong = {wrong}: {o}, expected failed"),
            }
        }
        let panic = std::panic::catch_unwind(|| {
            run_property::<_, _, 6>(Property::StrainForm, &BadStrain { wrong: true }, &stretch_cases(1e-2), &config)
        });
        assert!(panic.is_err());
        // The built-in forms pass; a stencil without one is skipped.
        let o = evaluate_property::<_, _, 6>(Property::StrainForm, &Stretch, &stretch_cases(1e-2), &config);
        assert_eq!(o, PropertyOutcome::Passed);
        let mut config = PropertyConfig::<_, 3>::new(&Anchor);
        config.cases = 4;
        let o = evaluate_property::<_, _, 3>(Property::StrainForm, &Anchor, &anchor_cases(), &config);
        assert!(matches!(&o, PropertyOutcome::Skipped(r) if r.contains("strain() returns None")), "{o}");
    }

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
