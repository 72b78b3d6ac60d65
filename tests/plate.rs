//! The simply supported square plate under a uniform load (Kirchhoff: w_c = 0.00406235 q a^4 / D,
//! D = Y h^3 / (12 (1 - nu^2)), nu = 0.3) with each membrane + bending pair on two mesh families
//! (near-equilateral and right-triangle) at two resolutions, and DisMech's random mesh when
//! it is there; `midedge` also with its boundary edge rotations fixed.
//!
//! `cargo test --release --test plate -- --nocapture` prints the table (tagged `[plate]`) that
//! README's "Continuum terms" section quotes.
//!
//! Simply supported: z fixed on every boundary node; in plane only the rigid motions removed
//! (node at (0, 0) held in x and y, node at (a, 0) in y). Small deflection (w_c ~ h/100), so the
//! membrane coupling is negligible. The Navier coefficient 0.00406235 holds for any nu (on straight
//! simply supported edges w_tt = 0, so the edge moment is -D w_nn): a bending term with the right
//! cylindrical rigidity D converges to it whatever its own bending Poisson ratio.

use lamina::app::model_study::SimplySupportedPlate;
use lamina::model::Material;
use lamina::time::StaticSolver;

const A: f64 = 0.1;
const NU: f64 = 0.3;

/// Centre deflection over Kirchhoff's for the terms `membrane` + `bending` on `plate`.
fn centre_ratio(plate: &SimplySupportedPlate, membrane: &str, bending: &str) -> f64 {
    centre_ratio_with(plate, membrane, bending, false)
}

/// As [`centre_ratio`]; with `fix_edge_dofs`, the edge DOFs of the boundary edges (midedge's
/// rotations) are fixed too (`edge_dofs = "fixed"` on the boundary selector).
fn centre_ratio_with(plate: &SimplySupportedPlate, membrane: &str, bending: &str, fix_edge_dofs: bool) -> f64 {
    let (q, material) = (0.02, Material::new(1e7, 1e-3).with_poisson_ratio(NU));
    let mut model = plate.model(membrane, bending, material, q).unwrap();
    if fix_edge_dofs {
        let topo = lamina::mesh::Topology::new(&plate.mesh).unwrap();
        let boundary = lamina::bc::Boundary {
            fixed_nodes: Vec::new(),
            fixed_dofs: plate.fixed_dofs.clone(),
            fixed_edges: topo.boundary_edges().collect(),
        };
        model = lamina::model::Model::builder(plate.mesh.clone(), material)
            .term(lamina::energy::TermSpec::new(membrane))
            .term(lamina::energy::TermSpec::new(bending))
            .surface_load([0.0, 0.0, -q])
            .boundary(boundary)
            .build()
            .unwrap();
    }
    let mut x = model.initial_positions().to_vec();
    StaticSolver::new(&model, Default::default()).unwrap().solve(&model, &mut x).unwrap();
    let p = plate.mesh.positions[plate.centre];
    // Exactly at the centre except on the random mesh (nearest node 1.2 mm off: w is flat
    // there, a bias of ~(pi 0.012)^2 / 2 = 0.07 %).
    assert!((p.x - A / 2.0).abs() < 0.02 * A && (p.y - A / 2.0).abs() < 0.02 * A, "centre node at {p:?}");
    plate.centre_deflection(&x) / plate.kirchhoff_centre(&material, NU, q)
}

fn meshes() -> Vec<(String, SimplySupportedPlate)> {
    let mut v = Vec::new();
    for n in [10usize, 20] {
        v.push((format!("equilateral {n}"), SimplySupportedPlate::near_equilateral(A, n).unwrap()));
    }
    for n in [10usize, 20] {
        v.push((format!("union jack {n}x{n}"), SimplySupportedPlate::union_jack(A, n).unwrap()));
    }
    // DisMech's random square mesh (0.1 x 0.1 m) when it is there (../shared/meshes/).
    if let Some(path) = lamina::testing::shared_mesh("random_mesh_30.txt") {
        let m = lamina::io::read_mesh(&path).unwrap();
        v.push(("random_mesh_30".into(), SimplySupportedPlate::on(m, A)));
    }
    v
}

#[test]
fn simply_supported_plate_against_kirchhoff() {
    let pairs = [
        ("stretch", "bend"),
        ("membrane", "bend"),
        ("membrane", "discrete_shell"),
        ("stretch", "discrete_shell"),
        ("membrane", "midedge"),
        ("stretch", "midedge"),
    ];
    println!("[plate] w_c / Kirchhoff (nu = 0.3), simply supported square, uniform load");
    let mut best = (f64::INFINITY, String::new());
    for (name, plate) in meshes() {
        for (m, b) in pairs {
            let r = centre_ratio(&plate, m, b);
            println!("[plate] {name:>16} | {m:>8} + {b:<14} | {r:.4} | error {:+.2} %", 100.0 * (r - 1.0));
            if name.ends_with("20") && m == "membrane" && (r - 1.0).abs() < best.0 {
                best = ((r - 1.0).abs(), format!("{name}: {m} + {b}"));
            }
        }
    }
    println!("[plate] best: {} ({:.2} %)", best.1, 100.0 * best.0);
    // The best pair, membrane + discrete_shell on the near-equilateral meshes: within 1 % of
    // Kirchhoff at both resolutions (measured -0.63 %, -0.89 %).
    for (name, plate) in meshes().into_iter().take(2) {
        let r = centre_ratio(&plate, "membrane", "discrete_shell");
        assert!((r - 1.0).abs() < 1e-2, "{name}: membrane + discrete_shell w_c / Kirchhoff = {r}");
    }
    // membrane + midedge: within 1 % of Kirchhoff at 20 cells on both mesh families and on
    // the random mesh (measured +0.44 % equilateral, +0.80 % union jack, +0.23 % random;
    // +2.5 % and +3.2 % at 10 cells: second order). Py-DiSMech's mid-edge model on the random
    // mesh: 1.002x with the boundary edge scalars free (the measurement).
    for (name, plate) in meshes() {
        if name.ends_with("20") || name.starts_with("random") {
            let r = centre_ratio(&plate, "membrane", "midedge");
            assert!((r - 1.0).abs() < 1e-2, "{name}: membrane + midedge w_c / Kirchhoff = {r}");
        }
    }
    // The boundary edges' rotations fixed (the mid-edge normal then follows the boundary
    // triangle's normal, which takes away the boundary triangles' bending across the edge):
    // a stiffer support. Measured 0.9896 (equilateral 20), 0.9729 (union jack 20), 1.0016
    // (random) against 1.0044, 1.0080, 1.0023 free. (Py-DiSMech's 1.051x with its boundary
    // scalars fixed is another constraint: its scalar is measured against a reference
    // direction lagged by a step, not against the current face normal.)
    for (name, plate) in meshes() {
        if name.ends_with("20") || name.starts_with("random") {
            let (free, fixed) =
                (centre_ratio(&plate, "membrane", "midedge"), centre_ratio_with(&plate, "membrane", "midedge", true));
            println!("[plate] {name:>16} | membrane + midedge, boundary edge DOFs free {free:.4}, fixed {fixed:.4}");
            assert!(fixed < free - 5e-4, "{name}: fixing the boundary rotations must stiffen: {fixed} vs {free}");
        }
    }
    // The seed's model for contrast: its cylindrical rigidity is Y h^3/12 = (1 - nu^2) D, so on
    // the equilateral mesh it tends to 1 / (1 - nu^2) = 1.0989 x Kirchhoff (1.1044 at 20 cells).
    let r = centre_ratio(&meshes()[1].1, "stretch", "bend");
    assert!((r * (1.0 - NU * NU) - 1.0).abs() < 1e-2, "seed: w_c / Kirchhoff = {r}");
}
