//! Derivatives of the built-in energies: the property suite of `lamina::testing` for each
//! (one macro instance per energy), the hinge's sign convention and extreme configurations,
//! degenerate stencils, rest states, and the assembled gradient and Hessian.
//!
//! Every extreme configuration runs through every backend production uses ([`production`]:
//! the tape, the `ad` dispatcher, forward duals, the analytic kernel), each compared with
//! the same reference.
//!
//! Error measures are those of `lamina::testing` (max-norm relative errors); each test
//! states its tolerance and why.

use lamina::assembly::{Assembler, NonFiniteError};
use lamina::diff::{self, Real, StencilDim, forward as ad, numdual, tape};
use lamina::energy::hinge::{self, Hinge, HingeRest, dihedral_angle};
use lamina::energy::stretch::{self, Stretch, StretchRest};
use lamina::energy::{Backend, Derivs, EdgeTerm, ElasticTerm, HingeTerm, Material, Stencil};
use lamina::mesh::{Topology, TriMesh, generate};
use lamina::testing::{self, proptest::prelude::*, rel_err, rel_err_matrix, rel_err_scalar};
use nalgebra::{Const, SVector, Vector3};
use std::any::Any;
use std::cell::RefCell;
use std::f64::consts::PI;

// ---------------------------------------------------------------------------------------
// The property suite, per energy
// ---------------------------------------------------------------------------------------

lamina::stencil_property_tests!(
    stretch_props,
    Stretch,
    6,
    testing::stretch_cases(1e-2),
    rest_from = Some(testing::stretch_rest_from)
);

lamina::stencil_property_tests!(
    hinge_props,
    Hinge,
    12,
    testing::hinge_cases(1e-2),
    rest_from = Some(testing::hinge_rest_from)
);

// Hinges from unconstrained random points (any fold, any shape passing the quality filter)
// at the micrometre scale.
lamina::stencil_property_tests!(
    hinge_random_points_props,
    Hinge,
    12,
    (testing::well_shaped_coords::<12>(1e-6), -3.0..3.0f64)
        .prop_map(|(x, angle)| (x, HingeRest::for_material(angle, &Material::new(1e9, 1e-7))))
        .prop_filter("delta near 0 or pi", |(x, r)| {
            let d = hinge::wrap_angle(dihedral_angle(x) - r.angle).abs();
            (0.01..=PI - 0.01).contains(&d)
        }),
    cases = 32,
    rest_from = Some(testing::hinge_rest_from)
);

// ---------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------

fn pts<const N: usize>(p: &[[f64; 3]]) -> SVector<f64, N> {
    SVector::from_fn(|i, _| p[i / 3][i % 3])
}

/// A hinge along x of length `l` (m), tips at heights `h2`, `h3` (m) over the edge's midpoint,
/// second wing folded by `phi` (rad) so that `theta = -phi`.
fn hinge_x(l: f64, h2: f64, h3: f64, phi: f64) -> SVector<f64, 12> {
    let (s, c) = phi.sin_cos();
    pts(&[[0.0; 3], [l, 0.0, 0.0], [0.5 * l, h2, 0.0], [0.5 * l, -h3 * c, h3 * s]])
}

fn an_h(x: &SVector<f64, 12>, r: &HingeRest) -> Derivs<12> {
    Hinge.analytic(x, r).expect("hinge has a kernel")
}

/// Every backend production uses, by name: the tape (`lamina::diff::tape`), the `ad`
/// dispatcher (`lamina::diff::ad`: the tape for hinges, forward duals for edges), forward
/// second-order duals (`lamina::diff::forward`), and the analytic kernel as the assembly
/// calls it (`lamina::diff::derivs` with `Backend::Analytic`).
fn production<S: Stencil<N>, const N: usize>(s: &S, x: &SVector<f64, N>, r: &S::Rest) -> [(&'static str, Derivs<N>); 4]
where
    Const<N>: StencilDim<N>,
{
    assert!(s.has_analytic(), "{}: the analytic backend would fall back to AD", s.name());
    [
        ("tape", tape::derivs::<S, N>(s, x, r)),
        ("ad", diff::ad::<S, N>(s, x, r)),
        ("forward", ad::derivs::<S, N>(s, x, r)),
        ("analytic", diff::derivs::<S, N>(s, x, r, Backend::Analytic)),
    ]
}

/// [`production`] for a hinge.
fn all_h(x: &SVector<f64, 12>, r: &HingeRest) -> [(&'static str, Derivs<12>); 4] {
    production(&Hinge, x, r)
}

fn all_finite<const N: usize>(d: &Derivs<N>) -> bool {
    d.value.is_finite() && d.grad.iter().all(|v| v.is_finite()) && d.hess.iter().all(|v| v.is_finite())
}

fn all_nan<const N: usize>(d: &Derivs<N>) -> bool {
    d.value.is_nan() && d.grad.iter().all(|v| v.is_nan()) && d.hess.iter().all(|v| v.is_nan())
}

/// Every production backend vs num-dual and vs the analytic kernel for one stencil: all
/// finite, each within `tol` of both; returns the backends' results.
fn agree<S: Stencil<N>, const N: usize>(
    s: &S,
    x: &SVector<f64, N>,
    r: &S::Rest,
    tol: f64,
) -> [(&'static str, Derivs<N>); 4]
where
    Const<N>: StencilDim<N>,
{
    let (a, n) = (s.analytic(x, r).expect("a kernel"), numdual::derivs(s, x, r));
    let all = production(s, x, r);
    for (name, d) in &all {
        assert!(all_finite(d), "{name}: not finite: {d:?}");
        testing::compare_derivs(&format!("{name} vs analytic"), d, &a, tol).unwrap();
        testing::compare_derivs(&format!("{name} vs num-dual"), d, &n, tol).unwrap();
    }
    all
}

/// [`agree`] for a hinge.
fn agree_h(x: &SVector<f64, 12>, r: &HingeRest, tol: f64) -> [(&'static str, Derivs<12>); 4] {
    agree(&Hinge, x, r, tol)
}

/// Every production backend vs central finite differences, by the measure of
/// `testing::check_ad_vs_fd` (gradient relative to the force scale, Hessian relative to
/// `max|H|`, both within `tol`; step `fd_step` times the stencil size).
fn agree_fd_h(x: &SVector<f64, 12>, r: &HingeRest, tol: f64, fd_step: f64) {
    let size = testing::stencil_size(x);
    let f = testing::fd_derivs::<Hinge, 12>(&Hinge, x, r, fd_step * size);
    for (name, d) in all_h(x, r) {
        let fs = testing::force_scale(&d, size);
        assert!(fs > 0.0, "{name}: zero force scale");
        let eg = testing::max_abs((d.grad - f.grad).as_slice()) / fs;
        assert!(eg < tol, "{name} vs FD: gradient error {eg:e} of the force scale");
        let eh = rel_err_matrix(&d.hess, &f.hess);
        assert!(eh < tol, "{name} vs FD: Hessian error {eh:e}");
    }
}

/// A deterministic pseudo-random number in [-1, 1) (xorshift64*).
fn rand(state: &mut u64) -> f64 {
    *state ^= *state >> 12;
    *state ^= *state << 25;
    *state ^= *state >> 27;
    let v = state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
    v as f64 / (1u64 << 52) as f64 - 1.0
}

// ---------------------------------------------------------------------------------------
// Sign convention, special angles, extremes
// ---------------------------------------------------------------------------------------

#[test]
fn sign_convention_of_the_course_example() {
    // x3 raised by 1 mm above the plane of a 1 cm hinge: theta = -atan(0.1) = -0.0996687 rad.
    let up = pts::<12>(&[[0.0; 3], [0.01, 0.0, 0.0], [0.005, 0.01, 0.0], [0.005, -0.01, 0.001]]);
    let down = pts::<12>(&[[0.0; 3], [0.01, 0.0, 0.0], [0.005, 0.01, 0.0], [0.005, -0.01, -0.001]]);
    assert!((dihedral_angle(&up) + 0.099_668_7).abs() < 1e-7);
    assert!((dihedral_angle(&up) + 0.1f64.atan()).abs() < 1e-15);
    assert!((dihedral_angle(&down) - 0.1f64.atan()).abs() < 1e-15);
    // The same sign through the AD path: E = theta^2 / 2 with k = 1, so dE/dz3 = theta dtheta/dz3,
    // dtheta/dz3 = -(1/0.01) / (1 + 0.1^2) = -99.00990 1/m (closed form, relative 1e-12).
    let r = HingeRest { angle: 0.0, stiffness: 1.0 };
    for (x, sign) in [(up, -1.0), (down, 1.0)] {
        for (name, d) in agree_h(&x, &r, 1e-12) {
            let theta = sign * 0.1f64.atan();
            assert!(rel_err_scalar(d.value, 0.5 * theta * theta) < 1e-14, "{name}: {}", d.value);
            assert!(rel_err_scalar(d.grad[11], theta * -100.0 / 1.01) < 1e-12, "{name}: {}", d.grad[11]);
        }
    }
}

#[test]
fn ninety_degree_fold_on_grid_coordinates_has_finite_exact_derivatives() {
    // n0 = (0, 0, 1e-4), n1 = (0, +-1e-4, 0): n0 . n1 = 0 exactly, where num-dual's own atan2
    // (atan(y/x)) would be NaN. theta = -+pi/2.
    for (z3, theta) in [(0.01, -PI / 2.0), (-0.01, PI / 2.0)] {
        let x = pts::<12>(&[[0.0; 3], [0.01, 0.0, 0.0], [0.005, 0.01, 0.0], [0.005, 0.0, z3]]);
        assert_eq!(dihedral_angle(&x), theta);
        let r = HingeRest { angle: 0.2, stiffness: 3.0 };
        // Exact arithmetic on grid values: every backend, analytic and num-dual to 1e-12.
        for (name, d) in agree_h(&x, &r, 1e-12) {
            assert!(rel_err_scalar(d.value, 1.5 * (theta - 0.2) * (theta - 0.2)) < 1e-14, "{name}");
            // |dtheta/dx3| = 1 / h3 = 100 1/m along -+y... (the tip's normal direction).
            let g3 = Vector3::new(d.grad[9], d.grad[10], d.grad[11]) / (3.0 * (theta - 0.2));
            assert!((g3.norm() - 100.0).abs() < 1e-10, "{name}: {g3}");
        }
        testing::check_ad_vs_fd::<Hinge, 12>(&Hinge, &x, &r, 1e-6, 1e-5).unwrap();
        agree_fd_h(&x, &r, 1e-6, 1e-5);
    }
}

#[test]
fn theta_within_1e8_of_zero_is_smooth_and_accurate() {
    // Tip raised by 1e-10 m on a 1 cm hinge: theta = -1e-8 rad. The generic energy evaluates
    // theta as atan2(-(e2 . n0)|e0|, n0 . n1), the analytic kernel as atan2((n0 x n1) . e0,
    // (n0 . n1)|e0|): the same angle, each accurate to an absolute ~1e-16 rad (relative 1e-8
    // for rotated coordinates, where the products cancel), checked at 1e-14 rad (a few ulps
    // of the O(1) normals). So the backends agree to 1e-12 on the axis-aligned hinge and, for
    // theta_bar = 0 where E ~ theta^2 doubles theta's relative error, to ~2e-8 once rotated
    // (measured 1.9e-8; checked at 1e-7).
    let motion = testing::RigidMotion {
        rotation: nalgebra::Rotation3::from_euler_angles(0.3, -1.1, 2.0),
        translation: Vector3::new(0.01, -0.02, 0.03),
    };
    for z in [1e-10, -1e-10] {
        let x = pts::<12>(&[[0.0; 3], [0.01, 0.0, 0.0], [0.005, 0.01, 0.0], [0.005, -0.01, z]]);
        let exact = -(z / 0.01f64).atan();
        assert!((dihedral_angle(&x) - exact).abs() < 1e-20);
        assert!((dihedral_angle(&motion.apply(&x)) - exact).abs() < 1e-14);
        for angle in [0.0, 0.5] {
            let r = HingeRest { angle, stiffness: 2.0 };
            agree_h(&x, &r, 1e-12);
            agree_h(&motion.apply(&x), &r, 1e-7);
        }
    }
    // Smooth through 0: with theta_bar = 0.5 the gradient is k (theta - 0.5) grad theta and
    // changes only by O(1e-8) relative between theta = -1e-8 and +1e-8.
    let r = HingeRest { angle: 0.5, stiffness: 2.0 };
    let plus = all_h(&hinge_x(0.01, 0.01, 0.01, 1e-8), &r);
    let minus = all_h(&hinge_x(0.01, 0.01, 0.01, -1e-8), &r);
    for ((name, p), (_, m)) in plus.iter().zip(&minus) {
        assert!(rel_err_matrix(&p.grad, &m.grad) < 1e-7, "{name}");
    }
}

#[test]
fn theta_within_1e3_of_pi_agrees_across_backends() {
    // Folded to |theta| = pi - 5e-4: n0 and n1 almost antiparallel. The formulas have no
    // singularity there: AD = analytic = num-dual to 1e-10, FD to 1e-6 (the FD step moves
    // theta by ~1e-5 rad, far from the wrap at delta = pi).
    for phi in [PI - 5e-4, -(PI - 5e-4)] {
        let x = hinge_x(0.01, 0.008, 0.012, phi);
        assert!((dihedral_angle(&x).abs() - (PI - 5e-4)).abs() < 1e-12);
        for angle in [0.0, 0.4, -0.4] {
            let r = HingeRest { angle, stiffness: 1.5 };
            agree_h(&x, &r, 1e-10);
            testing::check_ad_vs_fd::<Hinge, 12>(&Hinge, &x, &r, 1e-6, 1e-5).unwrap();
            agree_fd_h(&x, &r, 1e-6, 1e-5);
        }
    }
}

#[test]
fn folding_through_pi_keeps_the_energy_continuous() {
    // theta jumps from -pi to +pi when the second wing folds past the first (phi crosses pi).
    // With theta_bar = 0 the wrapped delta jumps from -pi to +pi: the energy 1/2 k delta^2 is
    // continuous (a maximum, with a kink) and the gradient k delta grad theta flips sign.
    // With theta_bar = 0.4 the wrap of theta is compensated by the wrap of delta: energy and
    // gradient are continuous at theta = pi (the kink is at theta = theta_bar + pi instead).
    let (before, after) = (hinge_x(0.01, 0.01, 0.01, PI - 1e-6), hinge_x(0.01, 0.01, 0.01, PI + 1e-6));
    assert!(dihedral_angle(&before) < -PI + 2e-6 && dihedral_angle(&after) > PI - 2e-6);

    let r0 = HingeRest { angle: 0.0, stiffness: 1.0 };
    let (all_a, all_b) = (agree_h(&before, &r0, 1e-10), agree_h(&after, &r0, 1e-10));
    for ((name, a), (_, b)) in all_a.iter().zip(&all_b) {
        // |E(after) - E(before)| <= k pi |dtheta| = pi * 2e-6: checked as relative 1e-5.
        assert!(rel_err_scalar(a.value, b.value) < 1e-5, "{name}: {} {}", a.value, b.value);
        assert!(rel_err_matrix(&a.grad, &(-b.grad)) < 1e-5, "{name}");
    }

    let r1 = HingeRest { angle: 0.4, stiffness: 1.0 };
    let (all_a, all_b) = (agree_h(&before, &r1, 1e-10), agree_h(&after, &r1, 1e-10));
    for ((name, a), (_, b)) in all_a.iter().zip(&all_b) {
        assert!(rel_err_scalar(a.value, b.value) < 1e-5, "{name}");
        assert!(rel_err_matrix(&a.grad, &b.grad) < 1e-5, "{name}");
        assert!(rel_err_matrix(&a.hess, &b.hess) < 1e-5, "{name}");
    }
    // And along a sweep through pi the energy never jumps by more than k |delta| dtheta.
    let mut last: Option<f64> = None;
    for i in -50..=50 {
        let phi = PI + 2e-4 * i as f64;
        let e = Hinge.energy(&hinge_x(0.01, 0.01, 0.01, phi), &r1);
        if let Some(prev) = last {
            assert!((e - prev).abs() <= PI * 2e-4 * 1.01, "jump {prev} -> {e} at phi = {phi}");
        }
        last = Some(e);
    }
}

#[test]
fn sliver_triangles_with_aspect_ratio_1e4() {
    // (a) a wing of height 1e-4 l over the 1 cm edge; (b) a needle: shared edge 1e-4 of the
    // tips' heights. grad theta ~ 1/h and Hess theta ~ 1/h^2 grow by 1e4 and 1e8, and the
    // cross products lose up to ~4 digits to cancellation once rotated: AD vs analytic vs
    // num-dual within 1e-9 (observed <= 3e-12: all evaluate n0, n1 from the same differences).
    let r = HingeRest { angle: 0.1, stiffness: 1.0 };
    let motion = testing::RigidMotion {
        rotation: nalgebra::Rotation3::from_euler_angles(0.3, 1.0, -2.0),
        translation: Vector3::new(0.1, 0.2, 0.3),
    };
    let cases = [
        hinge_x(0.01, 1e-6, 0.01, 0.3),
        hinge_x(0.01, 0.01, 1e-6, -0.3),
        hinge_x(0.01, 1e-6, 1e-6, 0.3),
        hinge_x(1e-6, 0.01, 0.01, 0.3),
    ];
    for x in cases.iter().flat_map(|x| [*x, motion.apply(x)]) {
        for (name, d) in agree_h(&x, &r, 1e-9) {
            // Stiffness scale: |H| ~ k / h_min^2 = 1e12 N/m here, and finite.
            assert!(testing::max_abs(d.hess.as_slice()) > 1e9, "{name}");
        }
    }
    // The same for an edge of length 1e-4 of its rest length (strain -0.9999): every
    // backend vs the analytic kernel and num-dual to 1e-12.
    let rs = StretchRest { length: 0.01, stiffness: 1.0 };
    let xs = pts::<6>(&[[0.0; 3], [1e-6, 0.0, 0.0]]);
    agree(&Stretch, &xs, &rs, 1e-12);
}

#[test]
fn coordinates_scaled_by_1e_minus6_and_1e3() {
    // theta is scale free: E(s x) = E(x), grad scales as 1/s, Hess as 1/s^2. No absolute
    // epsilons are involved, so the scaled results match to round-off (relative 1e-12), and
    // AD = analytic to 1e-10 at every scale.
    let x = hinge_x(1.0, 0.8, 1.1, 0.7);
    let motion = testing::RigidMotion {
        rotation: nalgebra::Rotation3::from_euler_angles(1.0, 0.2, -0.5),
        translation: Vector3::new(0.3, 0.1, -0.2),
    };
    let x = motion.apply(&x);
    let r = HingeRest { angle: -0.2, stiffness: 1e-3 };
    let base = agree_h(&x, &r, 1e-10);
    for s in [1e-6, 1e3] {
        for ((name, d), (_, base)) in agree_h(&(x * s), &r, 1e-10).iter().zip(&base) {
            assert!(rel_err_scalar(d.value, base.value) < 1e-12, "{name}");
            assert!(rel_err_matrix(&(d.grad * s), &base.grad) < 1e-12, "{name}");
            assert!(rel_err_matrix(&(d.hess * (s * s)), &base.hess) < 1e-12, "{name}");
        }
        // Stretch, with the rest length scaled too: every backend vs the analytic kernel and
        // num-dual to 1e-12, and scaled like the hinge.
        let e = pts::<6>(&[[0.1, 0.2, 0.3], [1.0, -0.4, 0.5]]);
        let rs = StretchRest { length: 0.9, stiffness: 1e-3 };
        let rss = StretchRest { length: 0.9 * s, ..rs };
        let all_b = production(&Stretch, &e, &rs);
        for ((name, d), (_, b)) in agree(&Stretch, &(e * s), &rss, 1e-12).iter().zip(&all_b) {
            assert!(rel_err_scalar(d.value, b.value) < 1e-12, "{name}");
            assert!(rel_err_matrix(&(d.grad * s), &b.grad) < 1e-12, "{name}");
            assert!(rel_err_matrix(&(d.hess * (s * s)), &b.hess) < 1e-12, "{name}");
        }
    }
}

#[test]
fn youngs_modulus_1e3_to_1e12_and_thickness_1e6_to_1e1() {
    // The energies are linear in the stiffness (k_b ~ Y h^3 spans 1e-15..1e9 J): every
    // combination is finite, AD = analytic to 1e-10, and E / k is the same to 1e-14.
    let x = hinge_x(0.01, 0.008, 0.012, 0.6);
    let e = pts::<6>(&[[0.0; 3], [0.011, 0.001, -0.002]]);
    let unit_h = Hinge.energy(&x, &HingeRest { angle: 0.1, stiffness: 1.0 });
    let unit_s = Stretch.energy(&e, &StretchRest { length: 0.01, stiffness: 1.0 });
    for y in [1e3, 1e6, 1e9, 1e12] {
        for h in [1e-6, 1e-4, 1e-2, 1e-1] {
            let r = HingeRest::for_material(0.1, &Material::new(y, h));
            for (name, d) in agree_h(&x, &r, 1e-10) {
                assert!(rel_err_scalar(d.value / r.stiffness, unit_h) < 1e-14, "{name}");
            }
            let rs = StretchRest::for_material(0.01, &Material::new(y, h));
            // Every backend finite (checked by `agree`) and within 1e-10 of the kernel and num-dual.
            for (name, ds) in agree(&Stretch, &e, &rs, 1e-10) {
                assert!(rel_err_scalar(ds.value / rs.stiffness, unit_s) < 1e-14, "{name}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Degenerate stencils
// ---------------------------------------------------------------------------------------

#[test]
fn degenerate_stencils_give_nan_in_every_backend() {
    // Documented result: a zero-length edge has no direction, a zero-area triangle no normal.
    // The stretch energy stays finite (1/2 k_s at |e| = 0) but its gradient and Hessian are
    // NaN; the hinge's theta is undefined, so value, gradient and Hessian are all NaN.
    let rs = StretchRest { length: 0.01, stiffness: 1.0 };
    let xs = pts::<6>(&[[0.1, 0.2, 0.3], [0.1, 0.2, 0.3]]);
    assert_eq!(Stretch.energy(&xs, &rs), 0.5);
    for (name, d) in production(&Stretch, &xs, &rs) {
        assert!(d.grad.iter().all(|v| v.is_nan()) && d.hess.iter().any(|v| v.is_nan()), "{name}: {d:?}");
    }
    let a = Stretch.analytic(&xs, &rs).unwrap();
    assert!(a.grad.iter().all(|v| v.is_nan()));
    assert!(ad::gradient::<Stretch, 6>(&Stretch, &xs, &rs).1.iter().all(|v| v.is_nan()));

    let r = HingeRest { angle: 0.1, stiffness: 1.0 };
    let zero_edge = pts::<12>(&[[0.0; 3], [0.0; 3], [0.005, 0.01, 0.0], [0.005, -0.01, 0.0]]);
    let collinear = pts::<12>(&[[0.0; 3], [0.01, 0.0, 0.0], [0.02, 0.0, 0.0], [0.005, -0.01, 0.0]]);
    let collinear2 = pts::<12>(&[[0.0; 3], [0.01, 0.0, 0.0], [0.005, 0.01, 0.0], [0.005, 0.0, 0.0]]);
    for x in [zero_edge, collinear, collinear2] {
        assert!(dihedral_angle(&x).is_nan());
        assert!(Hinge.energy(&x, &r).is_nan());
        for (name, d) in all_h(&x, &r) {
            assert!(all_nan(&d), "{name}: {d:?}");
        }
        assert!(all_nan(&an_h(&x, &r)));
        assert!(all_nan(&numdual::derivs(&Hinge, &x, &r)));
        let (e, g) = ad::gradient::<Hinge, 12>(&Hinge, &x, &r);
        assert!(e.is_nan() && g.iter().all(|v| v.is_nan()));
    }
}

/// The course's four-node plate: stretch and bend terms (Y = 1e7 Pa, h = 1e-3 m).
fn course_plate() -> (TriMesh, Vec<Box<dyn ElasticTerm>>) {
    let mesh = lamina::mesh::generate::four_node();
    let topo = Topology::new(&mesh).unwrap();
    let terms: Vec<Box<dyn ElasticTerm>> = vec![
        Box::new(stretch::term(&mesh, &topo, &Material::new(1e7, 1e-3)).unwrap()),
        Box::new(hinge::term(&mesh, &topo, &Material::new(1e7, 1e-3)).unwrap()),
    ];
    (mesh, terms)
}

#[test]
fn assembler_reports_degenerate_stencils_by_term_stencil_and_nodes() {
    for backend in [Backend::Ad, Backend::Analytic] {
        let (mesh, mut terms) = course_plate();
        for t in &mut terms {
            t.set_backend(backend).unwrap();
        }
        let mut asm = Assembler::new(&terms, mesh.n_dofs(), &vec![true; mesh.n_dofs()]);
        let mut grad = vec![0.0; mesh.n_dofs()];
        // Intact: finite.
        let q = mesh.dofs();
        assert!(asm.assemble(&terms, &q, &mut grad).unwrap().abs() < 1e-20);

        // Node 1 moved onto node 0: edge 0 = (0, 1) has zero length; the stretch term (first
        // in the list) is reported.
        let mut q1 = q.clone();
        q1[3..6].copy_from_slice(&[0.0, 0.0, 0.0]);
        let err = asm.assemble(&terms, &q1, &mut grad).unwrap_err();
        assert_eq!(err, NonFiniteError { term: "stretch".into(), stencil: 0, nodes: vec![0, 1] });
        assert_eq!(Assembler::gradient(&terms, &q1, &mut grad).unwrap_err(), err);

        // Node 2 moved onto the line of the shared edge: every edge has a length, but the
        // first triangle has zero area, so the hinge is reported.
        let mut q2 = q.clone();
        q2[6..9].copy_from_slice(&[0.02, 0.0, 0.0]);
        let err = asm.assemble(&terms, &q2, &mut grad).unwrap_err();
        assert_eq!(err, NonFiniteError { term: "bend".into(), stencil: 0, nodes: vec![0, 1, 2, 3] });
        assert!(err.to_string().contains("term 'bend', stencil 0 (nodes [0, 1, 2, 3])"), "{err}");
        assert_eq!(Assembler::gradient(&terms, &q2, &mut grad).unwrap_err(), err);
    }
}

// ---------------------------------------------------------------------------------------
// Rest states and assembly
// ---------------------------------------------------------------------------------------

fn terms_for(mesh: &TriMesh, backend: Backend) -> (EdgeTerm<Stretch>, HingeTerm<Hinge>) {
    let topo = Topology::new(mesh).unwrap();
    let mut s = stretch::term(mesh, &topo, &Material::new(1e7, 1e-3)).unwrap();
    let mut b = hinge::term(mesh, &topo, &Material::new(1e7, 1e-3)).unwrap();
    s.set_backend(backend).unwrap();
    b.set_backend(backend).unwrap();
    (s, b)
}

fn boxed(t: (EdgeTerm<Stretch>, HingeTerm<Hinge>)) -> Vec<Box<dyn ElasticTerm>> {
    vec![Box::new(t.0), Box::new(t.1)]
}

/// A 6 x 5 node plate (5 x 4 cm) and the same rolled onto a cylinder of radius 3 cm.
fn plate_and_shell() -> [TriMesh; 2] {
    let plate = generate::rectangle(6, 5, 0.05, 0.04, generate::Diagonal::Alternating).unwrap();
    let shell = generate::bend_onto_cylinder(&plate, 0.03).unwrap();
    [plate, shell]
}

#[test]
fn rest_state_of_plate_and_cylindrical_shell_has_zero_energy_and_gradient() {
    // Rest data from the configuration itself: E = 0 and g = 0 up to the round-off of the
    // rest lengths (nalgebra's norm vs the energy's sqrt(dot)): |g| <= 1e-12 of the force
    // scale max|H| * 1 cm, E <= 1e-24 of max|H| (1 cm)^2.
    for (i, mesh) in plate_and_shell().iter().enumerate() {
        let (s, b) = terms_for(mesh, Backend::Ad);
        if i == 1 {
            let max_angle = b.rest().iter().fold(0.0f64, |m, r| m.max(r.angle.abs()));
            assert!(max_angle > 0.1, "the shell is curved: max theta_bar = {max_angle}");
        }
        for backend in [Backend::Ad, Backend::Analytic] {
            let mut terms = boxed(terms_for(mesh, backend));
            for t in &mut terms {
                t.set_backend(backend).unwrap();
            }
            let mut asm = Assembler::new(&terms, mesh.n_dofs(), &vec![true; mesh.n_dofs()]);
            let mut grad = vec![0.0; mesh.n_dofs()];
            let e = asm.assemble(&terms, &mesh.dofs(), &mut grad).unwrap();
            let hmax = testing::max_abs(asm.hessian().val());
            assert!(hmax > 1.0, "{hmax}");
            assert!(e.abs() <= 1e-24 * hmax * 1e-4, "mesh {i} {backend}: E = {e:e} J");
            assert!(testing::max_abs(&grad) <= 1e-12 * hmax * 1e-2, "mesh {i} {backend}: |g| = {:e}", {
                testing::max_abs(&grad)
            });
        }
        // 30 nodes, 40 triangles: 69 edges, 51 of them interior (hinges).
        assert_eq!((s.len(), b.len()), (69, 51));
    }
}

/// The mesh's DOFs perturbed: in-plane by up to 0.5 mm, out of plane by up to 2 mm.
fn perturbed(mesh: &TriMesh, seed: u64) -> Vec<f64> {
    let mut state = seed;
    let mut q = mesh.dofs();
    for (i, v) in q.iter_mut().enumerate() {
        *v += rand(&mut state) * if i % 3 == 2 { 2e-3 } else { 5e-4 };
    }
    q
}

/// Free mask: the nodes on x = 0 clamped.
fn clamped_left(mesh: &TriMesh) -> Vec<bool> {
    mesh.positions.iter().flat_map(|p| [p.x > 1e-12; 3]).collect()
}

/// Sparse lower-triangular free Hessian as (row, col, value) triples.
fn entries(asm: &Assembler) -> Vec<(usize, usize, f64)> {
    let h = asm.hessian();
    let (cp, ri, v) = (h.symbolic().col_ptr(), h.symbolic().row_idx(), h.val());
    let mut out = Vec::with_capacity(v.len());
    for c in 0..asm.n_free() {
        for p in cp[c]..cp[c + 1] {
            out.push((ri[p], c, v[p]));
        }
    }
    out
}

#[test]
fn assembled_ad_equals_analytic_entry_for_entry_on_plate_and_shell() {
    // Entry for entry: |H_ad - H_an| <= 1e-10 |H_an| for every stored entry whose magnitude is
    // above 1e-8 of max|H| (smaller entries are sums that cancel to round-off level; they
    // are compared against 1e-18 max|H| absolute). Gradient relative 1e-10 (max norm),
    // energy relative 1e-12.
    for (i, mesh) in plate_and_shell().iter().enumerate() {
        let q = perturbed(mesh, 7 + i as u64);
        let free = clamped_left(mesh);
        let ad_terms = boxed(terms_for(mesh, Backend::Ad));
        let an_terms = boxed(terms_for(mesh, Backend::Analytic));
        let mut asm_ad = Assembler::new(&ad_terms, mesh.n_dofs(), &free);
        let mut asm_an = Assembler::new(&an_terms, mesh.n_dofs(), &free);
        assert_eq!(asm_ad.n_free(), 3 * 25);
        let (mut g_ad, mut g_an) = (vec![0.0; mesh.n_dofs()], vec![0.0; mesh.n_dofs()]);
        let e_ad = asm_ad.assemble(&ad_terms, &q, &mut g_ad).unwrap();
        let e_an = asm_an.assemble(&an_terms, &q, &mut g_an).unwrap();
        assert!(e_ad > 0.0);
        assert!(rel_err_scalar(e_ad, e_an) < 1e-12, "{e_ad} {e_an}");
        assert!(rel_err(&g_ad, &g_an) < 1e-10);
        let (a, b) = (entries(&asm_ad), entries(&asm_an));
        assert_eq!(a.len(), b.len());
        let hmax = testing::max_abs(asm_an.hessian().val());
        let mut worst: f64 = 0.0;
        for (x, y) in a.iter().zip(&b) {
            assert_eq!((x.0, x.1), (y.0, y.1));
            if y.2.abs() > 1e-8 * hmax {
                worst = worst.max((x.2 - y.2).abs() / y.2.abs());
            } else {
                assert!((x.2 - y.2).abs() <= 1e-18 * hmax, "entry {:?}: {} vs {}", (x.0, x.1), x.2, y.2);
            }
        }
        assert!(worst < 1e-10, "mesh {i}: worst entry relative error {worst:e}");
    }
}

#[test]
fn assembled_hessian_equals_dense_sum_of_stencil_locals() {
    // The scatter maps against a hand-written dense assembly of the per-stencil locals:
    // both sum the same numbers in the same order, so they agree to 1e-14 relative.
    for (i, mesh) in plate_and_shell().iter().enumerate() {
        let q = perturbed(mesh, 11 + i as u64);
        let free = clamped_left(mesh);
        let (s, b) = terms_for(mesh, Backend::Ad);
        let n = mesh.n_dofs();
        let mut dense = vec![0.0; n * n];
        let mut grad = vec![0.0; n];
        let mut energy = 0.0;
        let mut add = |nodes: &[usize], value: f64, g: &[f64], h: &dyn Fn(usize, usize) -> f64| {
            energy += value;
            let dof = |a: usize| 3 * nodes[a / 3] + a % 3;
            for a in 0..3 * nodes.len() {
                grad[dof(a)] += g[a];
                for c in 0..3 * nodes.len() {
                    dense[dof(a) * n + dof(c)] += h(a, c);
                }
            }
        };
        for k in 0..s.len() {
            let d = s.local(&q, k);
            add(&s.stencil_nodes(k), d.value, d.grad.as_slice(), &|a, c| d.hess[(a, c)]);
        }
        for k in 0..b.len() {
            let d = b.local(&q, k);
            add(&b.stencil_nodes(k), d.value, d.grad.as_slice(), &|a, c| d.hess[(a, c)]);
        }
        let terms = boxed((s, b));
        let mut asm = Assembler::new(&terms, n, &free);
        let mut g = vec![0.0; n];
        let e = asm.assemble(&terms, &q, &mut g).unwrap();
        assert!(rel_err_scalar(e, energy) < 1e-14);
        assert!(rel_err(&g, &grad) < 1e-14);
        // Sparse (lower, mirrored) to dense over the free DOFs.
        let nf = asm.n_free();
        let fd = asm.free_dofs().to_vec();
        let mut from_sparse = vec![0.0; nf * nf];
        for (r, c, v) in entries(&asm) {
            assert!(r >= c, "lower triangle only");
            from_sparse[r * nf + c] = v;
            from_sparse[c * nf + r] = v;
        }
        let reference: Vec<f64> = (0..nf * nf).map(|p| dense[fd[p / nf] * n + fd[p % nf]]).collect();
        assert!(rel_err(&from_sparse, &reference) < 1e-14, "mesh {i}");
        // The dense matrix is symmetric and nothing outside the pattern is non-zero.
        let nonzero_dense = reference.iter().filter(|v| **v != 0.0).count();
        let nonzero_sparse = from_sparse.iter().filter(|v| **v != 0.0).count();
        assert_eq!(nonzero_dense, nonzero_sparse);
    }
}

// ---------------------------------------------------------------------------------------
// Tape values stay inside their evaluation
// ---------------------------------------------------------------------------------------
//
// An energy cannot send a tape value to another thread or put it in a `static` (compile-fail
// doctests in `lamina::diff::tape`), but `Real: 'static` lets it park one in a
// `thread_local!`. Using a parked value in a later or a nested evaluation must panic with
// `tape::FOREIGN_VALUE`; before, the value's raw tape pointer dangled (or named the wrong
// tape) and the tape silently recorded garbage or read out of bounds.

thread_local! {
    /// Where the misbehaving energies below park a scalar between evaluations.
    static PARKED: RefCell<Option<Box<dyn Any>>> = const { RefCell::new(None) };
}

fn park<T: Real>(v: T) {
    PARKED.with(|p| *p.borrow_mut() = Some(Box::new(v)));
}

fn unpark<T: Real>() -> Option<T> {
    PARKED.with(|p| p.borrow_mut().take()).and_then(|b| b.downcast::<T>().ok()).map(|b| *b)
}

/// `E = 1/2 |x|^2` (gradient `x`, Hessian `I`), plus the scalar parked by the previous
/// evaluation if there is one; parks `x_3`. 12 variables: `ad` uses the tape.
struct Keeper;
impl Stencil<12> for Keeper {
    type Rest = ();
    fn name(&self) -> &'static str {
        "keeper"
    }
    fn energy<T: Real>(&self, x: &SVector<T, 12>, _: &()) -> T {
        let e = (0..12).fold(T::zero(), |s, i| s + x[i] * x[i]) * 0.5;
        let kept = unpark::<T>();
        park(x[3]);
        match kept {
            Some(k) => e + k,
            None => e,
        }
    }
}

/// Returns the scalar parked by the previous evaluation if there is one, else parks and
/// returns its own `E = x_0^2`.
struct Returner;
impl Stencil<3> for Returner {
    type Rest = ();
    fn name(&self) -> &'static str {
        "returner"
    }
    fn energy<T: Real>(&self, x: &SVector<T, 3>, _: &()) -> T {
        unpark::<T>().unwrap_or_else(|| {
            let e = x[0] * x[0];
            park(e);
            e
        })
    }
}

/// `E = x_0^2` times the parked scalar if there is one.
struct Inner;
impl Stencil<3> for Inner {
    type Rest = ();
    fn name(&self) -> &'static str {
        "inner"
    }
    fn energy<T: Real>(&self, x: &SVector<T, 3>, _: &()) -> T {
        let e = x[0] * x[0];
        match unpark::<T>() {
            Some(k) => e * k,
            None => e,
        }
    }
}

/// `E = x_0^2 c`, `c = Inner` at (2, 0, 0) (= 4) by the tape inside this evaluation; parks
/// `x_0` for `Inner` first if `Rest` is true.
struct Outer;
impl Stencil<3> for Outer {
    type Rest = bool;
    fn name(&self) -> &'static str {
        "outer"
    }
    fn energy<T: Real>(&self, x: &SVector<T, 3>, leak: &bool) -> T {
        if *leak {
            park(x[0]);
        }
        let c = tape::derivs::<Inner, 3>(&Inner, &SVector::from([2.0, 0.0, 0.0]), &()).value;
        x[0] * x[0] * c
    }
}

/// Runs `f`, which must panic with `tape::FOREIGN_VALUE`.
fn assert_foreign_value_panic(f: impl FnOnce() -> Derivs<12> + std::panic::UnwindSafe) {
    let payload = std::panic::catch_unwind(f).expect_err("a foreign tape value must panic");
    let msg = payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
        .unwrap_or_default();
    assert_eq!(msg, tape::FOREIGN_VALUE);
    PARKED.with(|p| p.borrow_mut().take());
}

/// After a panic inside an evaluation the tape still works: a hinge by the tape and by `ad`
/// within 1e-12 of num-dual (the tolerance of the agreement tests above).
fn assert_tape_still_sound() {
    let x = hinge_x(0.01, 0.008, 0.012, 0.6);
    let r = HingeRest { angle: 0.1, stiffness: 1.0 };
    let n = numdual::derivs(&Hinge, &x, &r);
    testing::compare_derivs("tape after a panic", &tape::derivs::<Hinge, 12>(&Hinge, &x, &r), &n, 1e-12).unwrap();
    testing::compare_derivs("ad after a panic", &diff::ad::<Hinge, 12>(&Hinge, &x, &r), &n, 1e-12).unwrap();
}

#[test]
fn a_tape_value_kept_from_an_earlier_evaluation_panics_when_used() {
    PARKED.with(|p| p.borrow_mut().take());
    let x = SVector::<f64, 12>::from_fn(|i, _| 0.1 * i as f64 - 0.3);
    // First evaluation, nothing parked: E = 1/2 |x|^2, g = x, H = I exactly (each product
    // x_i x_i has partials x_i, x_i and adjoint 1/2), checked to 1e-15.
    let d = diff::ad::<Keeper, 12>(&Keeper, &x, &());
    assert!(rel_err_scalar(d.value, 0.5 * x.norm_squared()) < 1e-15);
    assert!(rel_err_matrix(&d.grad, &x) < 1e-15);
    assert!(rel_err_matrix(&d.hess, &nalgebra::SMatrix::<f64, 12, 12>::identity()) < 1e-15);
    // Second: adds the x_3 of the first evaluation, whose tape is gone.
    assert_foreign_value_panic(|| diff::ad::<Keeper, 12>(&Keeper, &x, &()));
    assert_foreign_value_panic(|| {
        park(diff::tape::Rev::<12>::constant(0.0)); // a constant is no tape value: fine
        let d = tape::derivs::<Keeper, 12>(&Keeper, &x, &());
        assert!(rel_err_scalar(d.value, 0.5 * x.norm_squared()) < 1e-15);
        tape::derivs::<Keeper, 12>(&Keeper, &x, &())
    });
    assert_tape_still_sound();
}

#[test]
fn an_energy_returning_a_kept_tape_value_panics() {
    PARKED.with(|p| p.borrow_mut().take());
    let x = SVector::<f64, 3>::from([3.0, 0.0, 0.0]);
    // E = x_0^2: 9 J, dE/dx_0 = 6, d2E/dx_0^2 = 2, exact.
    let d = tape::derivs::<Returner, 3>(&Returner, &x, &());
    assert_eq!((d.value, d.grad[0], d.hess[(0, 0)]), (9.0, 6.0, 2.0));
    // Returned as is, without any operation: caught by the sweep.
    assert_foreign_value_panic(|| {
        let d = tape::derivs::<Returner, 3>(&Returner, &x, &());
        Derivs { value: d.value, grad: SVector::zeros(), hess: nalgebra::SMatrix::zeros() }
    });
    assert_tape_still_sound();
}

#[test]
fn nested_evaluations_work_and_do_not_mix_their_tapes() {
    PARKED.with(|p| p.borrow_mut().take());
    let x = SVector::<f64, 3>::from([3.0, 0.0, 0.0]);
    // A nested evaluation that keeps to itself: E = 4 x_0^2 = 36 J, dE/dx_0 = 24 N,
    // d2E/dx_0^2 = 8 N/m, exact in floating point; the outer tape records on after it.
    let d = tape::derivs::<Outer, 3>(&Outer, &x, &false);
    assert_eq!((d.value, d.grad[0], d.hess[(0, 0)]), (36.0, 24.0, 8.0));
    assert!(d.grad.iter().skip(1).chain(d.hess.iter().skip(1)).all(|v| *v == 0.0));
    // The inner energy multiplies by the outer evaluation's x_0: values of two tapes meet.
    assert_foreign_value_panic(|| {
        let d = tape::derivs::<Outer, 3>(&Outer, &x, &true);
        Derivs { value: d.value, grad: SVector::zeros(), hess: nalgebra::SMatrix::zeros() }
    });
    assert_tape_still_sound();
}
