//! The simply supported square plate under a uniform load (Kirchhoff: w_c = 0.00406235 q a^4 / D,
//! D = Y h^3 / (12 (1 - nu^2)), nu = 0.3) with each membrane + bending pair on two mesh families
//! (near-equilateral and right-triangle) at two resolutions.
//!
//! `cargo test --release --test plate -- --nocapture` prints the table (tagged `[plate]`) that
//! README's "Continuum terms" section quotes.
//!
//! Simply supported: z fixed on every boundary node; in plane only the rigid motions removed
//! (node at (0, 0) held in x and y, node at (a, 0) in y). Small deflection (w_c ~ h/100), so the
//! membrane coupling is negligible. The Navier coefficient 0.00406235 holds for any nu (on straight
//! simply supported edges w_tt = 0, so the edge moment is -D w_nn): a bending term with the right
//! cylindrical rigidity D converges to it whatever its own bending Poisson ratio.

use lamina::energy::TermSpec;
use lamina::mesh::{TriMesh, generate};
use lamina::model::{Material, Model};
use lamina::time::StaticSolver;

const A: f64 = 0.1;
const Y: f64 = 1e7;
const H: f64 = 1e-3;
const NU: f64 = 0.3;

/// Kirchhoff's centre deflection (m) for load `q` (Pa).
fn kirchhoff(q: f64) -> f64 {
    0.00406235 * q * A.powi(4) / (Y * H.powi(3) / (12.0 * (1.0 - NU * NU)))
}

/// Centre deflection over Kirchhoff's for the terms `membrane` + `bending` on `mesh`.
fn centre_ratio(mesh: &TriMesh, membrane: &str, bending: &str) -> f64 {
    let q = 0.02;
    let tol = 1e-9;
    let on_boundary = |i: usize| {
        let p = mesh.positions[i];
        p.x < tol || p.y < tol || p.x > A - tol || p.y > A - tol
    };
    let nearest = |x: f64, y: f64| {
        (0..mesh.n_nodes())
            .min_by(|&i, &j| {
                let d = |k: usize| (mesh.positions[k].x - x).powi(2) + (mesh.positions[k].y - y).powi(2);
                d(i).total_cmp(&d(j))
            })
            .unwrap()
    };
    let (o, ax, c) = (nearest(0.0, 0.0), nearest(A, 0.0), nearest(A / 2.0, A / 2.0));
    let mut fixed: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| on_boundary(i)).map(|i| 3 * i + 2).collect();
    fixed.extend([3 * o, 3 * o + 1, 3 * ax + 1]);
    let model = Model::builder(mesh.clone(), Material::new(Y, H).with_poisson_ratio(NU))
        .term(TermSpec::new(membrane))
        .term(TermSpec::new(bending))
        .surface_load([0.0, 0.0, -q])
        .fix_dofs(fixed)
        .build()
        .unwrap();
    let mut x = model.initial_positions().to_vec();
    StaticSolver::new(&model, Default::default()).unwrap().solve(&model, &mut x).unwrap();
    let p = mesh.positions[c];
    // Exactly at the centre except on the random mesh (nearest node 1.2 mm off: w is flat
    // there, a bias of ~(pi 0.012)^2 / 2 = 0.07 %).
    assert!((p.x - A / 2.0).abs() < 0.02 * A && (p.y - A / 2.0).abs() < 0.02 * A, "centre node at {p:?}");
    -(x[3 * c + 2] - p.z) / kirchhoff(q)
}

fn meshes() -> Vec<(String, TriMesh)> {
    let mut v = Vec::new();
    for n in [10usize, 20] {
        // The first edge A / m, m >= n, whose strip has a node at the centre (rows and cells
        // of the right parity).
        let mesh = (n..n + 8)
            .map(|m| generate::equilateral_strip(A, A, A / m as f64).unwrap())
            .find(|mesh| mesh.positions.iter().any(|p| (p.x - A / 2.0).abs() < 1e-12 && (p.y - A / 2.0).abs() < 1e-12))
            .unwrap();
        v.push((format!("equilateral {n}"), mesh));
    }
    for n in [10usize, 20] {
        let m = generate::rectangle(n + 1, n + 1, A, A, generate::Diagonal::UnionJack).unwrap();
        v.push((format!("union jack {n}x{n}"), m));
    }
    // DisMech's random square mesh (0.1 x 0.1 m) when it is there (../shared/meshes/).
    if let Ok(m) = lamina::io::read_mesh(std::path::Path::new("../shared/meshes/random_mesh_30.txt")) {
        v.push(("random_mesh_30".into(), m));
    }
    v
}

#[test]
fn simply_supported_plate_against_kirchhoff() {
    let pairs =
        [("stretch", "bend"), ("membrane", "bend"), ("membrane", "discrete_shell"), ("stretch", "discrete_shell")];
    println!("[plate] w_c / Kirchhoff (nu = 0.3), simply supported square, uniform load");
    let mut best = (f64::INFINITY, String::new());
    for (name, mesh) in meshes() {
        for (m, b) in pairs {
            let r = centre_ratio(&mesh, m, b);
            println!("[plate] {name:>16} | {m:>8} + {b:<14} | {r:.4} | error {:+.2} %", 100.0 * (r - 1.0));
            if name.ends_with("20") && m == "membrane" && (r - 1.0).abs() < best.0 {
                best = ((r - 1.0).abs(), format!("{name}: {m} + {b}"));
            }
        }
    }
    println!("[plate] best: {} ({:.2} %)", best.1, 100.0 * best.0);
    // The best pair, membrane + discrete_shell on the near-equilateral meshes: within 1 % of
    // Kirchhoff at both resolutions (measured -0.63 %, -0.89 %).
    for (name, mesh) in meshes().into_iter().take(2) {
        let r = centre_ratio(&mesh, "membrane", "discrete_shell");
        assert!((r - 1.0).abs() < 1e-2, "{name}: membrane + discrete_shell w_c / Kirchhoff = {r}");
    }
    // The seed's model for contrast: its cylindrical rigidity is Y h^3/12 = (1 - nu^2) D, so on
    // the equilateral mesh it tends to 1 / (1 - nu^2) = 1.0989 x Kirchhoff (1.1044 at 20 cells).
    let r = centre_ratio(&meshes()[1].1, "stretch", "bend");
    assert!((r * (1.0 - NU * NU) - 1.0).abs() < 1e-2, "seed: w_c / Kirchhoff = {r}");
}
