//! Pressure on a closed membrane: an icosphere inflates to the radius membrane theory
//! predicts for a uniformly stretched sphere.
//!
//! Theory. A sphere of radius R stretched uniformly by `lambda` has `C = lambda^2 I` in
//! every material direction. With the membrane energy `h W(C)` per rest area, the total
//! potential is `Pi(lambda) = 4 pi R^2 h W(lambda) - p 4/3 pi R^3 lambda^3`, so equilibrium is
//! `p = h W'(lambda) / (R lambda^2)`:
//! - St. Venant-Kirchhoff (`W = 2 (mu + l) E^2`, `E = (lambda^2 - 1)/2`, plane-stress
//!   `mu + l = Y / (2 (1 - nu))`): `p = h Y (lambda^2 - 1) / ((1 - nu) R lambda)`, which for
//!   small strain is `p R / (2 h) = sigma = Y eps / (1 - nu)`, the classical result;
//! - neo-Hookean (`W = mu (lambda^2 - 1) - 2 mu ln(lambda) + 2 l ln(lambda)^2`):
//!   `p = h (2 mu (lambda - 1/lambda) + 4 l ln(lambda) / lambda) / (R lambda^2)`.
//!
//! Discretisation bound. On the polyhedron the uniform dilation `x -> lambda x` gives every
//! triangle `C = lambda^2 I` exactly, so its potential is `A_h h W(lambda) - p V_h lambda^3`
//! with the polyhedron's rest area `A_h` and volume `V_h`: the same relation with `R`
//! replaced by `R_h = 3 V_h / A_h` (0.9984 R at 3 subdivisions). The discrete equilibrium is
//! not exactly a dilation (the icosphere's nodes are not all alike), but its
//! volume-equivalent stretch `(V / V_h)^(1/3)` is that of the dilation to within the
//! spread of the nodes' radii; so the measured strain `lambda - 1` must lie within
//! about `|R / R_h - 1|` (relative; times `f / ((lambda - 1) f')` for `p = h f(lambda) / R`:
//! 1.05 for St. Venant-Kirchhoff at 10 %, 1.54 for neo-Hookean at 14 %) of the continuum
//! value, and we assert `2 |R / R_h - 1|`; against the polyhedron's own dilation (`R_h`) the
//! strain must agree to 2e-4 relative (the node radii spread by 1.5e-3 about their mean).
//!
//! Measured (`cargo test --release --test pressure -- --nocapture`), 3 subdivisions (642
//! nodes), R = 0.1 m, Y = 1 MPa, h = 1 mm, nu = 0.3, p = 2727.27 Pa: R / R_h - 1 = 3.875e-3;
//! St. Venant-Kirchhoff lambda = 1.099599 (theory 1.1, strain error -4.01e-3; polyhedron
//! 1.099597, 2.4e-5), neo-Hookean 1.139599 (theory 1.140439, -5.98e-3; polyhedron 1.139596,
//! 2.3e-5); 6 Newton iterations each.

use lamina::energy::TermSpec;
use lamina::energy::pressure::enclosed_volume;
use lamina::mesh::generate;
use lamina::model::{Material, Model};
use lamina::time::{StaticSettings, StaticSolver};

const R: f64 = 0.1;
const Y: f64 = 1e6;
const H: f64 = 1e-3;
const NU: f64 = 0.3;

/// Solve `p(lambda) = p` for lambda by bisection on [1, 3].
fn stretch_for(p: f64, law: impl Fn(f64) -> f64) -> f64 {
    let (mut a, mut b) = (1.0, 3.0);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if law(m) < p { a = m } else { b = m }
    }
    0.5 * (a + b)
}

#[test]
fn a_pressurized_icosphere_inflates_to_the_membrane_theory_radius() {
    let mesh = generate::icosphere(R, 3).unwrap();
    let q0 = mesh.dofs();
    let v_h = enclosed_volume(&q0, &mesh.triangles);
    let a_h: f64 = (0..mesh.triangles.len()).map(|t| mesh.triangle_area(t)).sum();
    let r_h = 3.0 * v_h / a_h;
    let mesh_bound = (R / r_h - 1.0).abs();
    assert!(mesh_bound < 5e-3, "R / R_h - 1 = {mesh_bound}");
    // Rigid modes removed by six DOFs the uniform inflation does not move: the poles (nodes
    // 0, 1 at (0, 0, +-R)) in x and y, node 2 (azimuth 0, y = 0) in y, an equator node in z.
    let equator = (0..mesh.n_nodes()).find(|&i| mesh.positions[i].z.abs() < 1e-15).unwrap();
    assert!(mesh.positions[2].y.abs() < 1e-15);
    let fixed = [0, 1, 3, 4, 3 * 2 + 1, 3 * equator + 2];
    let (l, mu) = (Y * NU / (1.0 - NU * NU), Y / (2.0 * (1.0 + NU)));
    let svk = |lam: f64| H * Y * (lam * lam - 1.0) / ((1.0 - NU) * R * lam);
    let nh = |lam: f64| H * (2.0 * mu * (lam - 1.0 / lam) + 4.0 * l * lam.ln() / lam) / (R * lam * lam);
    // p R / (2 h) = sigma: the pressure of a 10 % stretch by St. Venant-Kirchhoff, 2727 Pa.
    let p = svk(1.1);
    for (model_name, law) in [("st_venant_kirchhoff", &svk as &dyn Fn(f64) -> f64), ("neo_hookean", &nh)] {
        let model = Model::builder(mesh.clone(), Material::new(Y, H).with_poisson_ratio(NU))
            .term(TermSpec::new("membrane").param("model", model_name))
            .term(TermSpec::new("pressure").param("pressure", p))
            .fix_dofs(fixed)
            .build()
            .unwrap();
        let mut q = q0.clone();
        let report = StaticSolver::new(&model, StaticSettings::default()).unwrap().solve(&model, &mut q).unwrap();
        let lam_theory = stretch_for(p, law);
        let lam_v = (enclosed_volume(&q, &mesh.triangles) / v_h).cbrt();
        let radii: Vec<f64> = (0..mesh.n_nodes())
            .map(|i| (q[3 * i] * q[3 * i] + q[3 * i + 1].powi(2) + q[3 * i + 2].powi(2)).sqrt())
            .collect();
        let mean = radii.iter().sum::<f64>() / radii.len() as f64;
        let spread = radii.iter().fold(0.0f64, |m, r| m.max((r / mean - 1.0).abs()));
        let err = (lam_v - 1.0) / (lam_theory - 1.0) - 1.0;
        // The polyhedron's own dilation: the same law with R_h.
        let lam_h = stretch_for(p, |lam| law(lam) * R / r_h);
        let err_h = (lam_v - 1.0) / (lam_h - 1.0) - 1.0;
        println!(
            "{model_name}: p = {p:.3} Pa, lambda theory {lam_theory:.6}, volume-equivalent {lam_v:.6} (strain error {err:.3e}; \
             dilation of the polyhedron {lam_h:.6}, error {err_h:.3e}), mean node radius / R = {:.6}, radius spread {spread:.2e}, R/R_h - 1 = {mesh_bound:.3e}, {} Newton iterations",
            mean / R,
            report.iterations()
        );
        assert!(err.abs() < 2.0 * mesh_bound, "{model_name}: strain error {err}, bound {}", 2.0 * mesh_bound);
        assert!(err_h.abs() < 2e-4, "{model_name}: strain error against the polyhedron's dilation {err_h}");
        assert!(spread < 1e-2, "{model_name}: radius spread {spread}");
        // The six fixed DOFs carry no reaction: the pressure's total force and torque vanish.
        let reactions = model.reactions(&q).unwrap();
        let rmax = fixed.iter().map(|&d| reactions[d].abs()).fold(0.0, f64::max);
        assert!(rmax < 1e-9 * p * R * R, "{model_name}: reaction {rmax} N");
    }
}

/// scenes/inflated_sphere.toml runs and its pole lands where its header says (regression
/// value measured with this scene, 1e-6 m), within the test's bound of the theory.
#[test]
fn the_inflated_sphere_scene_reaches_its_radius() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lamina"))
        .args(["run", "scenes/inflated_sphere.toml", "--quiet", "--out"])
        .arg(dir.path())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap()).unwrap();
    let z = s["final"]["tracked"][0]["z"].as_f64().unwrap();
    assert!((z - 0.1097944).abs() < 1e-6, "pole z = {z} m");
    // Theory: 1.1 R, less the mesh's 0.4 %.
    assert!((z / (1.1 * R) - 1.0).abs() < 2e-3, "pole z = {z} m");
}

/// The stepping schemes of the follower tests.
fn schemes() -> [lamina::time::Scheme; 4] {
    use lamina::time::Scheme;
    [Scheme::ImplicitEuler, Scheme::Newmark { beta: 0.25, gamma: 0.5 }, Scheme::Bdf2, Scheme::ImplicitMidpoint]
}

/// A free sheet under `pressure` (Pa; `form` auto: a free boundary, so the follower load),
/// rho = 1000 kg/m^3, h = 1 mm, Y = `y` Pa.
fn free_sheet(mesh: lamina::mesh::TriMesh, y: f64, pressure: f64) -> Model {
    Model::builder(mesh, Material::new(y, H))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .term(TermSpec::new("pressure").param("pressure", pressure))
        .mass(lamina::model::MassSpec::Density(1000.0))
        .build()
        .unwrap()
}

/// Issue 21, item 4: a free flat sheet (2 cm square, 5 x 5 nodes, h = 1 mm, rho = 1000
/// kg/m^3) under p = 1 Pa accelerates as a whole at p / (rho h) = 1 m/s^2 (Newton's law for
/// the sheet: force p A, mass rho h A; the follower load shares each face's p A n equally
/// among its nodes, as the lumped mass shares rho h A): v_z = 0.01 m/s after 10 ms, every
/// node, to 1e-12 relative, in-plane velocities below 1e-15 m/s, for each scheme (10 steps
/// of 1 ms; the sheet stays flat, so the lagged normals are exact). The old volume form gave
/// the boundary nodes origin-dependent forces: on this sheet (implicit Euler) a corner at
/// 2.24e-2 m/s, the centre at 2.46e-3 m/s.
#[test]
fn a_free_sheet_under_pressure_accelerates_at_p_over_rho_h() {
    use lamina::time::{StepSettings, Stepper};
    let mesh = generate::rectangle(5, 5, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
    let model = free_sheet(mesh, Y, 1.0);
    assert!(model.terms()[2].is_dissipative(), "the follower form: no stored energy");
    for scheme in schemes() {
        let s = StepSettings { dt: 1e-3, scheme, ..Default::default() };
        let mut st = model.initial_state();
        Stepper::new(&model, s).unwrap().run(&model, &mut st, 10, |_, _| {}).unwrap();
        let expected = 1.0 / (1000.0 * H) * st.time;
        assert!((st.time - 0.01).abs() < 1e-15);
        for i in 0..model.n_nodes() {
            let v = &st.v[3 * i..3 * i + 3];
            assert!(v[0].abs() < 1e-15 && v[1].abs() < 1e-15, "{scheme:?} node {i}: {v:?}");
            assert!(
                (v[2] / expected - 1.0).abs() < 1e-12,
                "{scheme:?} node {i}: v_z = {} m/s, expected {expected}",
                v[2]
            );
        }
        println!("[pressure, free sheet] {scheme:?}: v_z = {:.15e} m/s (p t / (rho h) = {expected:e})", st.v[2]);
    }
}

/// Issue 21, item 4: the follower load depends on position differences only, so a free
/// curved sheet (6 x 5 nodes, 5 cm x 4 cm bent onto a sphere of radius 8 cm, Y = 1e5 Pa,
/// p = 5 Pa) moved 1 m sideways (+x) runs the same: after 20 steps of 5 ms the node
/// positions (less the shift) agree to 1e-12 m and the velocities to 1e-11 of their largest
/// (0.49 m/s), for each scheme. The shifted coordinates round differently (an ulp of 1 m is
/// 2.2e-16 m): measured position differences 7e-16 to 6e-15 m, velocity differences 5e-14
/// (implicit Euler) to 1.4e-12 m/s (implicit midpoint, whose `v_{n+1} = 2 (y - q_n)/dt - v_n`
/// carries every step's round-off on undamped). The old volume potential (`x0 . (x1 x x2) /
/// 6`, origin-dependent at free boundary nodes) moved the corner of the flat sheet of
/// [`a_free_sheet_under_pressure_accelerates_at_p_over_rho_h`] at 0.78 m/s instead of 0.022
/// m/s when the sheet was 1 m off the origin.
#[test]
fn the_follower_pressure_is_translation_invariant() {
    use lamina::time::{StepSettings, Stepper};
    let flat = generate::rectangle(6, 5, 0.05, 0.04, generate::Diagonal::Alternating).unwrap();
    let mesh = generate::bend_onto_sphere(&flat, 0.08, [0.02, 0.02]).unwrap();
    let mut shifted = mesh.clone();
    shifted.positions.iter_mut().for_each(|p| p.x += 1.0);
    let (a, b) = (free_sheet(mesh, 1e5, 5.0), free_sheet(shifted, 1e5, 5.0));
    for scheme in schemes() {
        let s = StepSettings { dt: 5e-3, scheme, ..Default::default() };
        let (mut sa, mut sb) = (a.initial_state(), b.initial_state());
        Stepper::new(&a, s).unwrap().run(&a, &mut sa, 20, |_, _| {}).unwrap();
        Stepper::new(&b, s).unwrap().run(&b, &mut sb, 20, |_, _| {}).unwrap();
        let (mut dq, mut dv, mut vmax) = (0.0f64, 0.0f64, 0.0f64);
        for d in 0..sa.q.len() {
            let shift = if d % 3 == 0 { 1.0 } else { 0.0 };
            dq = dq.max((sb.q[d] - shift - sa.q[d]).abs());
            dv = dv.max((sb.v[d] - sa.v[d]).abs());
            vmax = vmax.max(sa.v[d].abs());
        }
        println!("[pressure, shifted 1 m] {scheme:?}: |dq| = {dq:e} m, |dv| = {dv:e} m/s (|v| up to {vmax:e} m/s)");
        assert!(vmax > 1e-3, "{vmax}");
        assert!(dq < 1e-12 && dv < 1e-11 * vmax, "{scheme:?}: {dq:e} m, {dv:e} m/s");
    }
}
