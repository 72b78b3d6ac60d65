//! Validation of the `membrane` term (constant-strain plane stress) against linear plane-stress
//! elasticity, beside the seed's spring net (`stretch`).
//!
//! Every test prints what it measured, tagged `[membrane]`:
//! `cargo test --release --test membrane -- --nocapture`.
//!
//! Why the answers are exact up to the nonlinearity: a constant-strain triangle mesh passes
//! the patch test, so under consistent edge loads of a uniform stress (each boundary segment's
//! force split half to each end node) the homogeneous deformation is an exact discrete
//! equilibrium, on any mesh. The laws are nonlinear (St. Venant-Kirchhoff, neo-Hookean), so
//! the measured moduli differ from the linear ones by relative O(strain): at strain 1e-6 by
//! ~1.5e-6 (uniaxial SVK: P = Y (u + 3/2 u^2)); the tolerance is 1e-5. Round-off in the
//! displacements (eps x L over a displacement of 1e-6 L) is ~2e-10, the solver's residual
//! floor smaller still.

use lamina::energy::TermSpec;
use lamina::mesh::{TriMesh, generate};
use lamina::model::{Material, Model};
use lamina::solve::NewtonSettings;
use lamina::time::{StaticSettings, StaticSolver};
use nalgebra::Vector3;

const Y: f64 = 1e7;
const H: f64 = 1e-3;

fn material(nu: f64) -> Material {
    Material::new(Y, H).with_poisson_ratio(nu)
}

fn solve(model: &Model) -> Vec<f64> {
    let mut q = model.initial_positions().to_vec();
    let settings =
        StaticSettings { newton: NewtonSettings { rtol: 1e-12, ..Default::default() }, ..Default::default() };
    StaticSolver::new(model, settings).unwrap().solve(model, &mut q).unwrap();
    q
}

fn u(model: &Model, q: &[f64], node: usize, c: usize) -> f64 {
    q[3 * node + c] - model.initial_positions()[3 * node + c]
}

/// Every z DOF (a flat membrane has no out-of-plane stiffness).
fn all_z(mesh: &TriMesh) -> Vec<usize> {
    (0..mesh.n_nodes()).map(|i| 3 * i + 2).collect()
}

/// A rectangle mesh `nx x ny` nodes on `lx x ly` with diagonals `d`; `mirror`: x -> lx - x
/// (so that "/" becomes "\"), triangles re-ordered to stay counter-clockwise.
fn rect(nx: usize, ny: usize, lx: f64, ly: f64, d: generate::Diagonal, mirror: bool) -> TriMesh {
    let m = generate::rectangle(nx, ny, lx, ly, d).unwrap();
    if !mirror {
        return m;
    }
    let p = m.positions.iter().map(|p| Vector3::new(lx - p.x, p.y, p.z)).collect();
    TriMesh::new(p, m.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect()).unwrap()
}

/// Uniaxial tension along x of an `lx x ly` rectangle (`nx x ny` nodes, "/" diagonals):
/// the edge x = 0 held in x (node 0 also in y), the edge x = lx pulled by the consistent
/// nodal forces of a membrane force `f` (N/m). Returns (Y_measured h / (Y h), nu_measured).
fn uniaxial_rect(term: TermSpec, nu: f64, strain: f64) -> (f64, f64) {
    let (nx, ny, lx, ly) = (6, 5, 0.05, 0.04);
    let mesh = rect(nx, ny, lx, ly, generate::Diagonal::Parallel, false);
    let f = Y * H * strain;
    let dy = ly / (ny - 1) as f64;
    let mut fixed = all_z(&mesh);
    fixed.extend((0..ny).map(|j| 3 * (j * nx)));
    fixed.push(1);
    let mut b = Model::builder(mesh, material(nu)).term(term).fix_dofs(fixed);
    for j in 0..ny {
        let w = if j == 0 || j == ny - 1 { 0.5 } else { 1.0 };
        b = b.point_force(j * nx + nx - 1, [f * dy * w, 0.0, 0.0]);
    }
    let model = b.build().unwrap();
    let q = solve(&model);
    let exx = u(&model, &q, nx * ny - 1, 0) / lx;
    let eyy = (u(&model, &q, (ny - 1) * nx, 1) - u(&model, &q, 0, 1)) / ly;
    (f / (H * exx) / Y, -eyy / exx)
}

#[test]
fn uniaxial_tension_gives_y_h_and_lateral_contraction_nu() {
    for model in ["st_venant_kirchhoff", "neo_hookean"] {
        for nu in [0.0, 0.3, 0.45] {
            let (y, n) = uniaxial_rect(TermSpec::new("membrane").param("model", model), nu, 1e-6);
            println!("[membrane] {model} nu = {nu}: Y_2D / (Y h) = {y:.9}, lateral contraction {n:.9}");
            assert!((y - 1.0).abs() < 1e-5, "{model}, nu = {nu}: Y_2D / (Y h) = {y}");
            assert!((n - nu).abs() < 1e-5, "{model}, nu = {nu}: contraction {n}");
        }
    }
}

/// Uniaxial tension along the rows of the zig-zag lattice, pulled at both ends (row `j`'s
/// first node by `-F_j`, its last by `+F_j`), node 0 held in x and y, the last node of row
/// 0 in y. `F_j = f s`: for the membrane the consistent loads of the membrane force `f`
/// (N/m; half on the two outer rows); for the spring net every row carries `f s`, since
/// under the homogeneous strain only the springs along the rows are stretched (the 60
/// degree ones have strain eps cos^2 60 - eps/3 sin^2 60 = 0) and each row is a chain of
/// tension `k_s eps / l = Y h eps s` (the outer rows are as stiff as the inner ones: the
/// lattice's boundary excess). Returns (Y_2D / (Y h) of the lattice, nu).
fn uniaxial_lattice(term: TermSpec, springs: bool, strain: f64) -> (f64, f64) {
    let (m, rows, l) = (9, 6, 0.005);
    let s = 3f64.sqrt() / 2.0 * l;
    let mesh = generate::zigzag_lattice(m, rows, l).unwrap();
    let f = Y * H * strain;
    let mut fixed = all_z(&mesh);
    fixed.extend([0, 1, 3 * (m - 1) + 1]);
    let mut b = Model::builder(mesh, material(0.3)).term(term).fix_dofs(fixed);
    for j in 0..=rows {
        let w = if springs || (j > 0 && j < rows) { 1.0 } else { 0.5 };
        b = b.point_force(j * m, [-f * s * w, 0.0, 0.0]).point_force(j * m + m - 1, [f * s * w, 0.0, 0.0]);
    }
    let model = b.build().unwrap();
    let q = solve(&model);
    let exx = (u(&model, &q, m - 1, 0) - u(&model, &q, 0, 0)) / ((m - 1) as f64 * l);
    let eyy = (u(&model, &q, rows * m, 1) - u(&model, &q, 0, 1)) / (rows as f64 * s);
    (f / (H * exx) / Y, -eyy / exx)
}

#[test]
fn spring_net_contracts_by_one_third_where_the_membrane_contracts_by_nu() {
    let (ys, ns) = uniaxial_lattice(TermSpec::new("stretch"), true, 1e-6);
    let (ym, nm) = uniaxial_lattice(TermSpec::new("membrane"), false, 1e-6);
    println!("[membrane] equilateral lattice, uniaxial strain 1e-6:");
    println!("[membrane]   stretch (springs):  Y_2D / (Y h) = {ys:.9}, contraction {ns:.9} (theory 1, 1/3)");
    println!("[membrane]   membrane, nu = 0.3: Y_2D / (Y h) = {ym:.9}, contraction {nm:.9} (theory 1, 0.3)");
    assert!((ys - 1.0).abs() < 1e-5 && (ns - 1.0 / 3.0).abs() < 1e-5, "springs: {ys}, {ns}");
    assert!((ym - 1.0).abs() < 1e-5 && (nm - 0.3).abs() < 1e-5, "membrane: {ym}, {nm}");
}

#[test]
fn pure_shear_gives_mu_h() {
    // Shear traction tau h = mu h gamma (N/m) on all four edges of a 5 x 5 cm square, node 0
    // held, node (lx, 0) held in y (the solution is then simple shear, u = (gamma y, 0), a
    // rigid rotation away from pure shear). gamma = du_x/dy + du_y/dx from the corners.
    let (nx, ny, lx, ly) = (6, 6, 0.05, 0.05);
    for nu in [0.0, 0.3, 0.45] {
        for model in ["st_venant_kirchhoff", "neo_hookean"] {
            let mesh = rect(nx, ny, lx, ly, generate::Diagonal::Alternating, false);
            let mu = Y / (2.0 * (1.0 + nu));
            let t = mu * H * 1e-6;
            let (dx, dy) = (lx / (nx - 1) as f64, ly / (ny - 1) as f64);
            let mut fixed = all_z(&mesh);
            fixed.extend([0, 1, 3 * (nx - 1) + 1]);
            let mut force = vec![[0.0; 3]; nx * ny];
            for j in 0..ny {
                let w = if j == 0 || j == ny - 1 { 0.5 } else { 1.0 };
                force[j * nx + nx - 1][1] += t * dy * w;
                force[j * nx][1] -= t * dy * w;
            }
            for i in 0..nx {
                let w = if i == 0 || i == nx - 1 { 0.5 } else { 1.0 };
                force[(ny - 1) * nx + i][0] += t * dx * w;
                force[i][0] -= t * dx * w;
            }
            let mut b = Model::builder(mesh, material(nu))
                .term(TermSpec::new("membrane").param("model", model))
                .fix_dofs(fixed);
            for (i, f) in force.iter().enumerate() {
                b = b.point_force(i, *f);
            }
            let m = b.build().unwrap();
            let q = solve(&m);
            let gamma =
                (u(&m, &q, (ny - 1) * nx, 0) - u(&m, &q, 0, 0)) / ly + (u(&m, &q, nx - 1, 1) - u(&m, &q, 0, 1)) / lx;
            let ratio = t / (H * gamma) / mu;
            println!("[membrane] {model} nu = {nu}: shear modulus / mu = {ratio:.9}");
            assert!((ratio - 1.0).abs() < 1e-5, "{model}, nu = {nu}: G / mu = {ratio}");
        }
    }
}

/// Energy of the homogeneous stretch `x -> (I + e d d^T) x` (d a unit in-plane direction)
/// imposed on every node, and the largest residual force on an interior node relative to
/// the largest nodal force.
fn imposed_stretch(mesh: &TriMesh, term: TermSpec, d: [f64; 2], e: f64) -> (f64, f64) {
    let model = Model::builder(mesh.clone(), material(0.3)).term(term).build().unwrap();
    let mut q = model.initial_positions().to_vec();
    for i in 0..mesh.n_nodes() {
        let p = mesh.positions[i];
        let s = e * (d[0] * p.x + d[1] * p.y);
        q[3 * i] += s * d[0];
        q[3 * i + 1] += s * d[1];
    }
    let energy = model.elastic_energy(&q);
    let mut g = vec![0.0; q.len()];
    for t in model.terms() {
        t.add_gradient(&q, &mut g).unwrap();
    }
    let (lo, hi) = mesh.bounding_box();
    let interior = |i: usize| {
        let p = mesh.positions[i];
        p.x > lo.x + 1e-9 && p.x < hi.x - 1e-9 && p.y > lo.y + 1e-9 && p.y < hi.y - 1e-9
    };
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let gint =
        (0..mesh.n_nodes()).filter(|&i| interior(i)).fold(0.0f64, |m, i| m.max(g[3 * i].abs()).max(g[3 * i + 1].abs()));
    (energy, gint / gmax)
}

#[test]
fn membrane_is_isotropic_on_right_triangle_meshes_and_the_spring_net_is_not() {
    // A 4 x 4 cm sheet (9 x 9 nodes) stretched by e = 1e-4 along x and along both diagonals.
    // SVK: C = (I + e dd)^2, E_Green = (e + e^2/2) dd, W = (mu + lambda/2) (e + e^2/2)^2:
    // the same for every mesh and direction, up to round-off (~1e-14 relative).
    let (n, a, e) = (9, 0.04, 1e-4);
    let nu = 0.3f64;
    let (lambda, mu) = (Y * nu / (1.0 - nu * nu), Y / (2.0 * (1.0 + nu)));
    let g = e + e * e / 2.0;
    let want = H * a * a * (mu + lambda / 2.0) * g * g;
    let r = 0.5f64.sqrt();
    let meshes = [
        ("/", rect(n, n, a, a, generate::Diagonal::Parallel, false)),
        ("\\", rect(n, n, a, a, generate::Diagonal::Parallel, true)),
        ("alternating", rect(n, n, a, a, generate::Diagonal::Alternating, false)),
        ("union jack", rect(n, n, a, a, generate::Diagonal::UnionJack, false)),
    ];
    for (name, mesh) in &meshes {
        for d in [[1.0, 0.0], [r, r], [r, -r]] {
            let (energy, imbalance) = imposed_stretch(mesh, TermSpec::new("membrane"), d, e);
            println!(
                "[membrane] mesh {name}, direction {d:?}: E / (h A W) - 1 = {:.2e}, interior imbalance {imbalance:.1e}",
                energy / want - 1.0
            );
            assert!((energy / want - 1.0).abs() < 1e-10, "{name} {d:?}: {energy} J vs {want} J");
            assert!(imbalance < 1e-10, "{name} {d:?}: interior nodes not in equilibrium ({imbalance:e})");
        }
    }
    // The spring net on "/": along the diagonal every diagonal spring has strain e, across it
    // none; the x and y edges have strain e/2 either way. With k_s = sqrt(3)/2 Y h l^2
    // (l^2 = 2 a^2 for a diagonal), E_along / E_across = 1 + 8 N_d / (N_x + N_y) for N_x x-edges,
    // N_y y-edges and N_d diagonals: 1 + 8 * 64 / 144 = 4.556 here (5 in the limit).
    let mesh = &meshes[0].1;
    // (Both are equilibria in the interior: "/" is a Bravais lattice, so a homogeneous strain
    // balances every interior node; the net is anisotropic, not inconsistent.)
    let (along, imbalance) = imposed_stretch(mesh, TermSpec::new("stretch"), [r, r], e);
    let (across, _) = imposed_stretch(mesh, TermSpec::new("stretch"), [r, -r], e);
    let want = 1.0 + 8.0 * 64.0 / 144.0;
    println!(
        "[membrane] springs on '/': E_along / E_across = {:.6} (theory {want:.6}), interior imbalance {imbalance:.1e}",
        along / across
    );
    assert!((along / across / want - 1.0).abs() < 1e-3, "springs: ratio {}", along / across);
    assert!(imbalance < 1e-10, "springs: interior imbalance {imbalance:e}");
}

#[test]
fn a_membrane_without_poisson_ratio_is_a_located_error() {
    let mesh = generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
    let e = Model::builder(mesh.clone(), Material::new(Y, H)).term(TermSpec::new("membrane")).build().unwrap_err();
    assert_eq!(e.key(), "material.poisson_ratio");
    assert_eq!(
        e.to_string(),
        "term 0 (membrane): term kind \"membrane\" needs material.poisson_ratio (-1 < nu <= 0.5)"
    );
    let e = Model::builder(mesh.clone(), material(0.7)).term(TermSpec::new("membrane")).build().unwrap_err();
    assert_eq!(e.key(), "material.poisson_ratio");
    let e = Model::builder(mesh, material(0.3))
        .term(TermSpec::new("membrane").param("model", "mooney"))
        .build()
        .unwrap_err();
    assert_eq!(e.key(), "terms.0");
    assert!(e.to_string().contains("unknown variant `mooney`"), "{e}");
}
