//! Validation of the `discrete_shell` bending term against the continuum plate energy
//! `1/2 D (k1^2 + k2^2 + 2 nu k1 k2) A`, `D = Y h^3 / (12 (1 - nu^2))`, beside the seed's
//! `bend` (k_b = 2/sqrt(3) Y h^3/12), on cylinders and spheres.
//!
//! Every test prints what it measured, tagged `[shell]`:
//! `cargo test --release --test shell -- --nocapture`.
//!
//! Estimator: the flat mesh is the rest state (theta_bar = 0), the curved one the current
//! state; the energy of a set of hinges is divided by the area they stand for, the sum of
//! their `A_bar` (a third of their two triangles' areas), and by the continuum density.
//!
//! Theory on the equilateral lattice (see src/energy/discrete_shell.rs): the secant
//! triangles fold by `theta = l/(2 sqrt 3) (4 m.K.m - tr K)`, so for any `theta^2` hinge
//! energy the density is `c (3 (k1^2 + k2^2) - 2 k1 k2)`, bending Poisson ratio -1/3.
//! discrete_shell (k_d = D/6): cylinder 1, sphere 2/(3 (1 + nu)) = 0.5128 (nu = 0.3) times
//! the continuum; bend: cylinder 1 - nu^2 = 0.91, sphere (2/3)(1 - nu) = 0.4667. On a
//! cylinder whose axis is along a lattice direction every hinge of one edge direction has
//! the same angle (the cylinder's symmetries map them onto each other), so the energy per
//! lattice cell, the sum over the three directions of the mean hinge energy, has no
//! boundary error; its error is O((l/R)^2).

use lamina::energy::TermSpec;
use lamina::mesh::{Topology, TriMesh, generate};
use lamina::model::{Material, Model};
use nalgebra::Vector3;

mod common;
use common::swap_xy;

const Y: f64 = 1e7;
const H: f64 = 1e-3;
const NU: f64 = 0.3;

fn material() -> Material {
    Material::new(Y, H).with_poisson_ratio(NU)
}

/// The continuum plate rigidity `D = Y h^3 / (12 (1 - nu^2))` (N m).
fn plate_d() -> f64 {
    Y * H.powi(3) / (12.0 * (1.0 - NU * NU))
}

/// Per-hinge energies (J) of `kind` built on the flat `rest` mesh and evaluated at the
/// positions of `curved`, with each hinge's `A_bar` (m^2) and rest edge midpoint.
fn hinge_energies(rest: &TriMesh, curved: &TriMesh, kind: &str) -> Vec<(f64, f64, Vector3<f64>, Vector3<f64>)> {
    let model = Model::builder(rest.clone(), material()).term(TermSpec::new(kind)).build().unwrap();
    let topo = Topology::new(rest).unwrap();
    let q = curved.dofs();
    let term = &model.terms()[0];
    assert_eq!(term.len(), topo.hinges.len());
    topo.hinges
        .iter()
        .enumerate()
        .map(|(k, h)| {
            let a_bar = (rest.triangle_area(h.triangles[0]) + rest.triangle_area(h.triangles[1])) / 3.0;
            let (a, b) = (rest.positions[h.nodes[0]], rest.positions[h.nodes[1]]);
            (term.stencil_energy(&q, k), a_bar, 0.5 * (a + b), b - a)
        })
        .collect()
}

/// Energy per lattice cell over its continuum value: the three edge directions' mean hinge
/// energies summed, over `1/2 D (k1^2 + k2^2 + 2 nu k1 k2)` times the cell area
/// `sqrt(3)/2 l^2`; only hinges with `keep(midpoint)`.
fn lattice_ratio(
    rest: &TriMesh,
    curved: &TriMesh,
    kind: &str,
    l: f64,
    k: (f64, f64),
    keep: impl Fn(&Vector3<f64>) -> bool,
) -> f64 {
    let mut sum = [0.0; 3];
    let mut count = [0usize; 3];
    let hinges = hinge_energies(rest, curved, kind);
    // Edge directions binned relative to the first hinge's (the lattice's three directions).
    let angle0 = hinges[0].3.y.atan2(hinges[0].3.x);
    for (e, _, mid, dir) in hinges {
        if !keep(&mid) {
            continue;
        }
        let turns = (dir.y.atan2(dir.x) - angle0) / (std::f64::consts::PI / 3.0);
        let bin = (turns.round() as i64).rem_euclid(3) as usize;
        sum[bin] += e;
        count[bin] += 1;
    }
    assert!(count.iter().all(|&c| c > 0), "{count:?}");
    let cell: f64 = (0..3).map(|b| sum[b] / count[b] as f64).sum();
    let w = 0.5 * plate_d() * (k.0 * k.0 + k.1 * k.1 + 2.0 * NU * k.0 * k.1);
    cell / (w * 3f64.sqrt() / 2.0 * l * l)
}

/// Energy over continuum energy for an arbitrary mesh: hinges with `keep(midpoint)`, area
/// the sum of their `A_bar`.
fn area_ratio(
    rest: &TriMesh,
    curved: &TriMesh,
    kind: &str,
    k: (f64, f64),
    keep: impl Fn(&Vector3<f64>) -> bool,
) -> f64 {
    let (mut e, mut a) = (0.0, 0.0);
    for (eh, ah, mid, _) in hinge_energies(rest, curved, kind) {
        if keep(&mid) {
            e += eh;
            a += ah;
        }
    }
    e / (0.5 * plate_d() * (k.0 * k.0 + k.1 * k.1 + 2.0 * NU * k.0 * k.1) * a)
}

#[test]
fn discrete_shell_calibration_on_equilateral_cylinders_and_spheres() {
    // Cylinders of radius R = 0.1 m, axis along the rows and across them, l = 5, 2.5, 1.25 mm;
    // spheres of radius 0.5 m, hinges within 5 mm of the tangent point (mesh distortion of
    // the map (r/R)^2 = 1e-4), l = 1, 0.5 mm.
    // Measured: axis along the rows exact to 1e-14 at every l; across them 1 - 5.8e-5 at
    // l = 5 mm, an O((l/R)^2) error: the tolerance is (l/R)^2.
    let r = 0.1;
    for (m, rows, l) in [(9, 9, 5e-3), (17, 17, 2.5e-3), (33, 33, 1.25e-3)] {
        let flat = generate::zigzag_lattice(m, rows, l).unwrap();
        for (name, rest) in [("axis along rows", flat.clone()), ("axis across rows", swap_xy(&flat))] {
            let curved = generate::bend_onto_cylinder(&rest, r).unwrap();
            let ds = lattice_ratio(&rest, &curved, "discrete_shell", l, (1.0 / r, 0.0), |_| true);
            let bend = lattice_ratio(&rest, &curved, "bend", l, (1.0 / r, 0.0), |_| true);
            let lr2 = (l / r).powi(2);
            println!(
                "[shell] cylinder R = {r} m, l = {l} m ({name}): discrete_shell {ds:.6} (theory 1), bend {bend:.6} (theory {:.4}); (l/R)^2 = {lr2:.1e}",
                1.0 - NU * NU
            );
            assert!((ds - 1.0).abs() < lr2, "discrete_shell cylinder l = {l}: {ds}");
            assert!((bend / (1.0 - NU * NU) - 1.0).abs() < lr2, "bend cylinder l = {l}: {bend}");
        }
    }
    let r = 0.5;
    for (m, rows, l) in [(41, 47, 1e-3), (81, 93, 0.5e-3)] {
        let rest = generate::zigzag_lattice(m, rows, l).unwrap();
        let c = Vector3::new(0.5 * (m - 1) as f64 * l, 0.5 * rows as f64 * 3f64.sqrt() / 2.0 * l, 0.0);
        let curved = generate::bend_onto_sphere(&rest, r, [c.x, c.y]).unwrap();
        let near = |p: &Vector3<f64>| (p - c).norm() < 5e-3;
        let k = (1.0 / r, 1.0 / r);
        let ds = lattice_ratio(&rest, &curved, "discrete_shell", l, k, near);
        let bend = lattice_ratio(&rest, &curved, "bend", l, k, near);
        let (t_ds, t_bend) = (2.0 / (3.0 * (1.0 + NU)), 2.0 / 3.0 * (1.0 - NU));
        println!(
            "[shell] sphere R = {r} m, l = {l} m: discrete_shell {ds:.6} (theory {t_ds:.6}), bend {bend:.6} (theory {t_bend:.6})"
        );
        // Window statistics: the hinges within 5 mm are not a whole number of cells: 1 %.
        assert!((ds / t_ds - 1.0).abs() < 1e-2, "discrete_shell sphere l = {l}: {ds}");
        assert!((bend / t_bend - 1.0).abs() < 1e-2, "bend sphere l = {l}: {bend}");
    }
}

/// The DisMech random square mesh (0.1 x 0.1 m), flat.
fn random_mesh() -> Option<TriMesh> {
    Some(lamina::io::read_mesh(&lamina::testing::shared_mesh("random_mesh_30.txt")?).unwrap())
}

#[test]
fn irregular_mesh_cylinder_and_sphere_for_both_terms() {
    // Measured values (a regression: no closed form on an irregular mesh), hinges away from
    // the boundary (midpoint within 0.03 m of the centre), cylinder R = 0.1 m, sphere R = 0.5 m.
    let Some(rest) = random_mesh() else { return };
    let c = Vector3::new(0.05, 0.05, 0.0);
    let near = |p: &Vector3<f64>| (p - c).norm() < 0.03;
    let cyl = generate::bend_onto_cylinder(&rest, 0.1).unwrap();
    let sph = generate::bend_onto_sphere(&rest, 0.5, [0.05, 0.05]).unwrap();
    let cyl_rot = generate::bend_onto_cylinder(&swap_xy(&rest), 0.1).unwrap();
    let rest_rot = swap_xy(&rest);
    let mut results = Vec::new();
    for kind in ["discrete_shell", "bend"] {
        let c1 = area_ratio(&rest, &cyl, kind, (10.0, 0.0), near);
        let c2 = area_ratio(&rest_rot, &cyl_rot, kind, (10.0, 0.0), near);
        let s = area_ratio(&rest, &sph, kind, (2.0, 2.0), near);
        println!(
            "[shell] random_mesh_30 {kind}: cylinder (axis x) {c1:.4}, cylinder (axis y) {c2:.4}, sphere {s:.4} x continuum"
        );
        results.push([c1, c2, s]);
    }
    // Regression values (measured with this test), to 1e-3; beside them the equilateral-lattice
    // theory they scatter around: discrete_shell 1, 1, 0.5128; bend 0.91, 0.91, 0.4667.
    let measured = [[0.9991, 1.0111, 0.5160], [0.9010, 0.9247, 0.4753]];
    for (got, want) in results.iter().zip(&measured) {
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-3, "measured {got:?}, expected {want:?}");
        }
    }
    // The seed's hinge is 2.1 x too soft on the sphere (not the 3x of the issue text), and so is
    // discrete_shell (1.9x): the bending Poisson ratio -1/3 of theta^2 hinge energies, not
    // the calibration.
    assert!(results[0][2] < 0.52 && results[1][2] < 0.48);
}

#[test]
fn cantilever_strip_against_euler_bernoulli_for_both_bending_terms() {
    // The strip of scenes/cantilever.toml (L = 0.1 m, b = 0.01 m, 16 rows of near-equilateral
    // triangles, clamped at x <= 0), Y = 1.5 GPa, h = 1 mm, rho = 1000 kg/m^3, g = 9.81 m/s^2,
    // static; Euler-Bernoulli with the beam rigidity EI = Y b h^3 / 12: tip = w L^4 / (8 EI).
    // Theory: a narrow strip of a plate with cylindrical rigidity D_c and bending Poisson ratio
    // nu_b has EI = D_c (1 - nu_b^2) b (free anticlastic curvature). Both hinge terms have
    // nu_b = -1/3 on this mesh; D_c = Y h^3/12 for bend (tip -> 9/8 EB), D_c = Y h^3/(12 (1 -
    // nu^2)) for discrete_shell (tip -> 9/8 (1 - nu^2) EB = 1.02375 EB at nu = 0.3). The mesh
    // is ~0.5 % short of the limit (the seed measures 1.1197 / 1.125): tolerance 1 %. The
    // in-plane terms (stretch, membrane) barely matter at tip / L = 1e-2.
    let strip = lamina::app::tradeoff::CantileverStrip::new(0.1, 0.01, 16).unwrap();
    let mat = Material::new(1.5e9, 1e-3).with_poisson_ratio(NU);
    let eb = strip.euler_bernoulli_tip(mat, 1000.0, 9.81);
    let mut tips = Vec::new();
    for (membrane, bending, limit) in
        [("stretch", "bend", 9.0 / 8.0), ("membrane", "discrete_shell", 9.0 / 8.0 * (1.0 - NU * NU))]
    {
        let model = Model::builder(strip.mesh.clone(), mat)
            .term(TermSpec::new(membrane))
            .term(TermSpec::new(bending))
            .mass(lamina::model::MassSpec::Density(1000.0))
            .gravity([0.0, 0.0, -9.81])
            .fix_nodes(strip.clamped.clone())
            .build()
            .unwrap();
        let mut q = model.initial_positions().to_vec();
        lamina::time::StaticSolver::new(&model, Default::default()).unwrap().solve(&model, &mut q).unwrap();
        let tip = -strip.tip.iter().map(|&i| q[3 * i + 2]).sum::<f64>() / strip.tip.len() as f64;
        println!(
            "[shell] cantilever {membrane} + {bending}: tip {tip:.6e} m = {:.5} x EB (limit {limit:.5})",
            tip / eb
        );
        assert!((tip / eb / limit - 1.0).abs() < 1e-2, "{bending}: tip {} x EB, limit {limit}", tip / eb);
        tips.push(tip);
    }
    // On this mesh discrete_shell is bend with D -> D / (1 - nu^2): tip ratio 1 - nu^2.
    let ratio = tips[1] / tips[0];
    println!("[shell] cantilever tip discrete_shell / bend = {ratio:.6} (theory {:.6})", 1.0 - NU * NU);
    assert!((ratio / (1.0 - NU * NU) - 1.0).abs() < 2e-3, "ratio {ratio}");
}

#[test]
fn right_triangle_meshes_cylinder_and_sphere_for_both_terms() {
    // Union-jack and alternating 41 x 41 meshes of the 0.1 x 0.1 m square, the estimator and
    // shapes of the random-mesh test. Measured values (a regression); the lattice theory does
    // not apply. Cylinders are close (discrete_shell +0.3 %), spheres not, and the plate (whose
    // twist these meshes get wrong) is far off: tests/plate.rs.
    let c = Vector3::new(0.05, 0.05, 0.0);
    let near = |p: &Vector3<f64>| (p - c).norm() < 0.03;
    for (name, d) in [("union jack", generate::Diagonal::UnionJack), ("alternating", generate::Diagonal::Alternating)] {
        let rest = generate::rectangle(41, 41, 0.1, 0.1, d).unwrap();
        let cyl = generate::bend_onto_cylinder(&rest, 0.1).unwrap();
        let sph = generate::bend_onto_sphere(&rest, 0.5, [0.05, 0.05]).unwrap();
        let rest_rot = swap_xy(&rest);
        let cyl_rot = generate::bend_onto_cylinder(&rest_rot, 0.1).unwrap();
        for kind in ["discrete_shell", "bend"] {
            let c1 = area_ratio(&rest, &cyl, kind, (10.0, 0.0), near);
            let c2 = area_ratio(&rest_rot, &cyl_rot, kind, (10.0, 0.0), near);
            let s = area_ratio(&rest, &sph, kind, (2.0, 2.0), near);
            println!(
                "[shell] {name} 40x40 {kind}: cylinder (axis x) {c1:.4}, cylinder (axis y) {c2:.4}, sphere {s:.4} x continuum"
            );
            // Measured: discrete_shell 1.0030, 1.0030, 0.7713; bend 1.0539, 1.0539, 0.8104 (both
            // meshes alike); to 1e-3.
            let want = if kind == "bend" { [1.0539, 1.0539, 0.8104] } else { [1.0030, 1.0030, 0.7713] };
            for (g, w) in [c1, c2, s].iter().zip(want) {
                assert!((g - w).abs() < 1e-3, "{name} {kind}: {c1}, {c2}, {s}; expected {want:?}");
            }
        }
    }
}
