//! Issue 22 item 5: friction between two sides of the sheet (`self_contact` with
//! `friction`, `src/contact/self_contact.rs` on `src/contact/pairs.rs`): lagged smoothed
//! Coulomb friction on the relative motion of each pair's closest points.

mod common;
use common::V;
use lamina::energy::TermSpec;
use lamina::mesh::TriMesh;
use lamina::model::{MassSpec, Material, Model, State};
use lamina::solve::NewtonSettings;
use lamina::time::{StepSettings, Stepper};

const H: f64 = 1e-3; // thickness (m): self-contact's default offset is H
const G: f64 = 9.81; // m/s^2

/// One sheet made of two parts: a large fixed triangle in z = 0 (nodes 0..3, the lower
/// side: its edges and corners stay more than 15 cm from the plate's path) and a 2 cm plate
/// of 3 x 3 nodes centred on the origin at height `z` (m).
fn lower_and_plate(z: f64) -> TriMesh {
    let mut p = vec![V::new(-0.3, -0.3, 0.0), V::new(1.5, 0.0, 0.0), V::new(-0.3, 0.3, 0.0)];
    let plate = common::sheet(3, 0.02, z);
    p.extend(plate.positions.iter().copied());
    let mut t = vec![[0, 1, 2]];
    t.extend(plate.triangles.iter().map(|tri| tri.map(|v| v + 3)));
    TriMesh::new(p, t).unwrap()
}

/// Two sheets sliding on each other on an incline (gravity tilted by theta, mu = 0.5,
/// eps_v = 1e-4 m/s, d_hat = 1e-4 m, the default offset h: surfaces touch), implicit Euler
/// dt = 1 ms, the lower side fixed, the plate started at a gap of 0.7 d_hat:
/// - tan theta = 0.7 > mu: once the contact has settled (after 0.15 s; the barrier's normal
///   oscillation is damped by implicit Euler in a few steps, the sliding speed is far above
///   eps_v, so f1 = 1), the plate's centre of mass accelerates along the slope at
///   a = g (sin theta - mu cos theta) (Coulomb: the internal forces cancel, the normal
///   forces sum to the weight's normal part m g cos theta at the settled gap, which the
///   lagged lambda = -kappa d/dg b2 sees exactly; implicit Euler with constant forces
///   integrates a constant acceleration exactly): least-squares slope of the mass-weighted
///   velocity over 0.15 .. 0.3 s within 1e-6 relative;
/// - tan theta = 0.3 < mu: it sticks: it creeps at the smoothed model's speed
///   eps_v (1 - sqrt(1 - tan theta / mu)) (mu lambda f1(v / eps_v) balancing the weight's
///   tangential part) within 1e-6 relative, below eps_v.
#[test]
fn two_sheets_slide_on_each_other_at_the_coulomb_acceleration_and_stick_below_mu() {
    let (mu, eps_v, d_hat) = (0.5, 1e-4, 1e-4);
    let dt = 1e-3;
    for tan in [0.7, 0.3] {
        let theta: f64 = f64::atan(tan);
        let spec =
            TermSpec::new("self_contact").param("d_hat", d_hat).param("friction", mu).param("friction_velocity", eps_v);
        let m = Model::builder(lower_and_plate(H + 1.5 * d_hat), Material::new(1e7, H))
            .terms(&[TermSpec::new("stretch"), TermSpec::new("bend"), spec])
            .mass(MassSpec::Density(1000.0))
            .gravity([G * theta.sin(), 0.0, -G * theta.cos()])
            .fix_dofs(0..9)
            .build()
            .unwrap();
        let mut st: State = m.initial_state();
        for n in 3..12 {
            st.q[3 * n + 2] = H + 0.7 * d_hat;
        }
        let masses = m.masses();
        let total: f64 = (3..12).map(|n| masses[n]).sum();
        let com_vx = |s: &State| (3..12).map(|n| masses[n] * s.v[3 * n]).sum::<f64>() / total;
        let newton = NewtonSettings { rtol: 1e-12, ..Default::default() };
        let mut stepper = Stepper::new(&m, StepSettings { dt, newton, ..Default::default() }).unwrap();
        let mut v = Vec::new();
        stepper
            .run(&m, &mut st, 300, |s, _| {
                let gap = (3..12).map(|n| s.q[3 * n + 2] - H).fold(f64::INFINITY, f64::min);
                assert!(gap > 0.0 && m.elastic_energy(&s.q).is_finite(), "step {}: gap {gap} m", s.step);
                v.push(com_vx(s));
            })
            .unwrap();
        if tan > mu {
            // Least-squares slope of v over steps 150..300.
            let pts: Vec<(f64, f64)> = (150..300).map(|k| (k as f64 * dt, v[k])).collect();
            let n = pts.len() as f64;
            let (mt, mv) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
            let num: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mv)).sum();
            let den: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
            let a = num / den;
            let want = G * (theta.sin() - mu * theta.cos());
            println!("slide: a = {a} m/s^2, expected {want}, relative {:e}", a / want - 1.0);
            assert!((a / want - 1.0).abs() < 1e-6, "a = {a} m/s^2, expected {want}");
        } else {
            let creep = eps_v * (1.0 - (1.0 - tan / mu).sqrt());
            println!("stick: v = {} m/s, expected creep {creep}, relative {:e}", v[299], v[299] / creep - 1.0);
            assert!((v[299] / creep - 1.0).abs() < 1e-6 && v[299] < eps_v, "v = {} m/s, creep {creep}", v[299]);
        }
    }
}
