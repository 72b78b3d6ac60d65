//! What the contact kinds show and how they stiffen:
//!
//! - VTU frames of contact scenes carry point data `contact_force` (N) and cell data
//!   `min_gap` (m) ([`lamina::energy::ElasticTerm::output_fields`]), read back with vtkio: a
//!   plate resting on the ground (`scenes/drop_on_ground.toml` through the CLI) and a sheet
//!   resting on a fixed sheet (`self_contact`) have contact forces summing to their weight
//!   and gaps in (0, d_hat); frames of scenes without contact have neither array.
//! - The adaptive barrier stiffness ([`lamina::contact::adaptive`]): a triangle pressed onto
//!   the ground or onto a fixed triangle by its weight with a too-small kappa is squeezed to
//!   < 1 % of d_hat; between solves kappa doubles the number of times the force balance
//!   predicts and the gap ends above 1 % of d_hat, never past `max_stiffness_factor`.

use lamina::contact::barrier::{barrier, barrier_slope};
use lamina::energy::{ElasticTerm, TermSpec};
use lamina::io::vtu::{VtuFormat, term_fields, vtu_frame};
use lamina::mesh::{TriMesh, generate};
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::NewtonSettings;
use lamina::time::{StaticSettings, StaticSolver, StepSettings, Stepper};
use nalgebra::Vector3;
use std::path::Path;
use vtkio::model::{Attribute, DataSet, IOBuffer, Piece};

const G: f64 = 9.81; // m/s^2

/// Points (m), point arrays and cell arrays of a VTU frame, read by vtkio.
struct Frame {
    points: Vec<f64>,
    point: Vec<(String, Vec<f64>)>,
    cell: Vec<(String, Vec<f64>)>,
}

fn f64s(b: &IOBuffer) -> Vec<f64> {
    match b {
        IOBuffer::F64(v) => v.clone(),
        other => panic!("expected Float64, got {:?}", other.scalar_type()),
    }
}

fn read(path: &Path) -> Frame {
    let vtk = vtkio::Vtk::import(path).unwrap_or_else(|e| panic!("vtkio cannot read {path:?}: {e:?}"));
    let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else { panic!("not an unstructured grid") };
    let Piece::Inline(piece) = &pieces[0] else { panic!("not an inline piece") };
    let arrays = |atts: &[Attribute]| -> Vec<(String, Vec<f64>)> {
        atts.iter()
            .filter_map(|a| match a {
                Attribute::DataArray(d) => Some((d.name.clone(), f64s(&d.data))),
                _ => None,
            })
            .collect()
    };
    Frame { points: f64s(&piece.points), point: arrays(&piece.data.point), cell: arrays(&piece.data.cell) }
}

impl Frame {
    fn get(&self, name: &str) -> Option<&Vec<f64>> {
        self.point.iter().chain(&self.cell).find(|(n, _)| n == name).map(|(_, v)| v)
    }
    fn array(&self, name: &str) -> &Vec<f64> {
        self.get(name).unwrap_or_else(|| panic!("no array {name}"))
    }
}

/// `scenes/drop_on_ground.toml` through the CLI: the plate (1.6 g) rests on the ground at
/// the end. Its last frame's `contact_force` sums to the weight rho h A g = 1.569600e-2 N
/// (1e-6 relative; no horizontal resultant) and every triangle's `min_gap` is the smallest
/// surface gap of its nodes (z - h/2, from the frame's points), in (0, d_hat = 5.657e-5 m).
/// The first frame (released 1.5 mm up) has no contact force and `min_gap` = d_hat
/// everywhere (the cap: nothing within the barrier's reach).
#[test]
fn drop_on_ground_frames_show_the_contact_forces_and_gaps() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/drop_on_ground.toml");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_lamina"))
        .args(["run", scene.to_str().unwrap(), "--out", out, "--quiet"])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let mut frames: Vec<_> = std::fs::read_dir(dir.path().join("frames")).unwrap().map(|e| e.unwrap().path()).collect();
    frames.sort();
    assert_eq!(frames.len(), 31, "300 steps, a frame every 10 and the initial one");
    let (h, d_hat) = (1e-3, 1e-3 * 0.04 * 2f64.sqrt());
    let weight = 1000.0 * h * 0.04 * 0.04 * G;
    let mesh = generate::rectangle(9, 9, 0.04, 0.04, generate::Diagonal::Alternating).unwrap();

    let first = read(&frames[0]);
    assert!(first.array("contact_force").iter().all(|&f| f == 0.0));
    assert!(first.array("min_gap").iter().all(|&g| (g / d_hat - 1.0).abs() < 1e-15), "capped at d_hat");

    let last = read(frames.last().unwrap());
    let f = last.array("contact_force");
    assert_eq!(f.len(), 3 * 81);
    let sum = |c: usize| f.chunks(3).map(|v| v[c]).sum::<f64>();
    let (fx, fy, fz) = (sum(0), sum(1), sum(2));
    println!("drop_on_ground: contact {fz:.9e} N, weight {weight:.9e} N, fz/W - 1 = {:.2e}", fz / weight - 1.0);
    assert!((fz / weight - 1.0).abs() < 1e-6, "contact {fz} N vs weight {weight} N");
    assert!(fx.abs() < 1e-9 * weight && fy.abs() < 1e-9 * weight, "horizontal {fx} {fy}");
    let gaps = last.array("min_gap");
    assert_eq!(gaps.len(), mesh.triangles.len());
    let node_gap = |v: usize| last.points[3 * v + 2] - 0.5 * h;
    let mut touching = 0;
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let expected = tri.iter().map(|&v| node_gap(v)).fold(f64::INFINITY, f64::min);
        if expected < d_hat {
            assert!((gaps[t] - expected).abs() < 1e-15, "triangle {t}: {} vs {expected}", gaps[t]);
            touching += 1;
            assert!(gaps[t] > 0.0 && gaps[t] < d_hat, "triangle {t}: {}", gaps[t]);
        }
    }
    let lo = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    println!("drop_on_ground: {touching} of 128 triangles within d_hat, smallest gap {lo:.4e} m");
    assert_eq!(touching, 128, "the plate lies flat: every triangle touches");
    assert!(last.get("friction_force").is_none(), "frictionless ground");
}

/// Two `n x n`-node squares of side `a` (m), the second `gap` (m) above the first.
fn two_sheets(n: usize, a: f64, gap: f64) -> (TriMesh, usize) {
    let lower = generate::rectangle(n, n, a, a, generate::Diagonal::Alternating).unwrap();
    let k = lower.n_nodes();
    let mut p = lower.positions.clone();
    p.extend(lower.positions.iter().map(|x| x + Vector3::new(0.0, 0.0, gap)));
    let mut t = lower.triangles.clone();
    t.extend(lower.triangles.iter().map(|tri| tri.map(|v| v + k)));
    (TriMesh::new(p, t).unwrap(), k)
}

/// A 2 cm sheet (5 x 5 nodes, h = 1 mm, rho = 1000 kg/m^3) resting on a fixed one (statics,
/// its in-plane DOFs fixed, started 0.3 mm above it, d_hat = 0.5 mm): the frame written by
/// `vtu_frame` with the terms' fields, read back with vtkio, has `contact_force` on the upper
/// sheet summing to its weight 3.924e-3 N (1e-6 relative) and the opposite on the lower
/// one (the pair forces balance, 1e-9), and `min_gap` in (0, d_hat) on every triangle, its
/// smallest the smallest upper-node height (the lower sheet is flat at z = 0). A model
/// without contact terms has no fields.
#[test]
fn self_contact_frames_show_the_contact_forces_and_gaps() {
    const D_HAT: f64 = 5e-4;
    let (mesh, k) = two_sheets(5, 0.02, 2e-3);
    let triangles = mesh.triangles.clone();
    let in_plane = (k..2 * k).flat_map(|n| [3 * n, 3 * n + 1]);
    let m = Model::builder(mesh, Material::new(1e6, 1e-3))
        // offset = 0 (mid-surface contact, as before issue 22 item 7): the sheet is solved from
        // 0.3 mm, less than its 1 mm thickness, and min_gap is compared with the heights.
        .terms(&[
            TermSpec::new("stretch"),
            TermSpec::new("bend"),
            TermSpec::new("self_contact").param("d_hat", D_HAT).param("offset", 0.0),
        ])
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -G])
        .fix_dofs((0..3 * k).chain(in_plane))
        .build()
        .unwrap();
    let mut q = m.initial_positions().to_vec();
    for n in k..2 * k {
        q[3 * n + 2] = 3e-4;
    }
    StaticSolver::new(&m, StaticSettings::default()).unwrap().solve(&m, &mut q).unwrap();
    let fields = term_fields(m.terms(), &q, &triangles);
    let v = vec![0.0; q.len()];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frame.vtu");
    let q0 = m.initial_positions();
    std::fs::write(&path, vtu_frame(&triangles, q0, &q, &v, &[], &fields, VtuFormat::Compressed)).unwrap();
    let frame = read(&path);
    let f = frame.array("contact_force");
    let lift: f64 = (k..2 * k).map(|n| f[3 * n + 2]).sum();
    let down: f64 = (0..k).map(|n| f[3 * n + 2]).sum();
    let weight = 1000.0 * 1e-3 * 0.02 * 0.02 * G;
    println!("self_contact: lift {lift:.9e} N, weight {weight:.9e} N, lift/W - 1 = {:.2e}", lift / weight - 1.0);
    assert!((lift / weight - 1.0).abs() < 1e-6, "lift {lift} N vs weight {weight} N");
    assert!((lift + down).abs() < 1e-9 * weight, "pair forces balance: {lift} + {down}");
    let gaps = frame.array("min_gap");
    assert_eq!(gaps.len(), triangles.len());
    assert!(gaps.iter().all(|&g| g > 0.0 && g < D_HAT), "{gaps:?}");
    let lowest = (k..2 * k).map(|n| q[3 * n + 2]).fold(f64::INFINITY, f64::min);
    let smallest = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    println!("self_contact: smallest min_gap {smallest:.6e} m, lowest upper node {lowest:.6e} m");
    assert!((smallest - lowest).abs() < 1e-12 * lowest, "{smallest} vs {lowest}");

    let plain =
        Model::builder(generate::rectangle(3, 3, 0.01, 0.01, Default::default()).unwrap(), Material::new(1e6, 1e-3))
            .mass(MassSpec::Density(1000.0))
            .build()
            .unwrap();
    assert!(term_fields(plain.terms(), plain.initial_positions(), &plain.mesh().triangles).is_empty());
}

/// The gap `d` (m) at which `force(d) = target` for a force decreasing in `d` on (0, d_hat):
/// bisection to round-off.
fn balance(force: impl Fn(f64) -> f64, target: f64, d_hat: f64) -> f64 {
    let (mut lo, mut hi) = (1e-30, d_hat);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if force(mid) > target { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

/// An equilateral triangle of side `a` (m) at height `z` (m), centred on the origin.
fn triangle(a: f64, z: f64) -> Vec<Vector3<f64>> {
    let r = a / 3f64.sqrt();
    (0..3)
        .map(|k| {
            let phi = 2.0 * std::f64::consts::PI * k as f64 / 3.0;
            Vector3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

const H: f64 = 1e-3; // thickness (m)
const RHO: f64 = 1000.0; // kg/m^3
const D_HAT: f64 = 1e-4; // m
const KAPPA0: f64 = 1e-3; // N/m: too soft for the weight

/// A 1 cm triangle (h = 1 mm, its in-plane DOFs fixed) on the ground with kappa = KAPPA0
/// and the adaptive keys `extra`; returns the model and the node force m g (N).
fn triangle_on_ground(extra: &str) -> (Model, f64) {
    let mesh = TriMesh::new(triangle(0.01, 0.5 * H + 0.5 * D_HAT), vec![[0, 1, 2]]).unwrap();
    let text = format!(
        "kind = \"obstacle\"\nshape = {{ kind = \"half_space\", point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }}\n\
         d_hat = {D_HAT:e}\nstiffness = {KAPPA0:e}\n{extra}"
    );
    let m = Model::builder(mesh, Material::new(1e7, H))
        .term(TermSpec::new("stretch"))
        .term(toml::from_str(&text).unwrap())
        .mass(MassSpec::Density(RHO))
        .gravity([0.0, 0.0, -G])
        .fix_dofs([0, 1, 3, 4, 6, 7])
        .build()
        .unwrap();
    let node_force = m.masses()[0] * G;
    (m, node_force)
}

fn obstacle(m: &Model) -> &dyn ElasticTerm {
    m.terms().iter().find(|t| t.name() == "obstacle").unwrap().as_ref()
}

/// Repeated static solves of one model (each a solve the rule runs before); returns the
/// smallest surface gap (m) and the barrier's kappa (N/m), measured as E / sum b(d_i).
fn settle_on_ground(m: &Model, solves: usize) -> (f64, f64) {
    let mut q = m.initial_positions().to_vec();
    let newton = NewtonSettings { rtol: 1e-12, max_iterations: 400, ..Default::default() };
    let mut solver = StaticSolver::new(m, StaticSettings { newton, ..Default::default() }).unwrap();
    for _ in 0..solves {
        solver.solve(m, &mut q).unwrap();
    }
    let gaps: Vec<f64> = q.chunks(3).map(|x| x[2] - 0.5 * H).collect();
    let kappa = obstacle(m).energy(&q) / gaps.iter().map(|&d| barrier(d, D_HAT)).sum::<f64>();
    (gaps.iter().copied().fold(f64::INFINITY, f64::min), kappa)
}

/// The triangle's weight (4.33e-5 kg, m g = 1.416e-4 N per node) against kappa = 1e-3 N/m:
/// the balance kappa |b'(d)| = m g squeezes the gap to 7.13e-4 d_hat (< 1 % of d_hat).
/// Adaptive (the default: threshold 0.01 d_hat, bound 100): kappa doubles in every second
/// solve (squeezed, then recovering, then stalled) until the balance gap clears 0.01 d_hat;
/// the balance predicts the count, 4 doublings (16 kappa_0: gap 1.22e-2 d_hat; 8 kappa_0
/// would leave about 6e-3 d_hat), and 12 solves reach it and stay there. Off: the gap is
/// the kappa_0 balance. Capped at `max_stiffness_factor = 4`: 2 doublings, kappa = 4
/// kappa_0 (gap 2.90e-3 d_hat).
/// Gaps agree with the balance to 1e-6 relative (Newton's tolerance).
#[test]
fn adaptive_stiffness_lifts_a_squeezed_obstacle_contact() {
    let (m, f) = triangle_on_ground("");
    let gap_of = |factor: f64| balance(|d| -factor * KAPPA0 * barrier_slope(d, D_HAT), f, D_HAT);
    let needed = (0..).find(|&k| gap_of(2f64.powi(k)) >= 0.01 * D_HAT).unwrap();
    assert_eq!(needed, 4, "the balance's count");
    let (gap, kappa) = settle_on_ground(&m, 12);
    println!(
        "obstacle adaptive: kappa {:.6e} N/m = {} kappa_0, gap {:.4e} d_hat (balance {:.4e}; kappa_0 balance {:.4e})",
        kappa,
        kappa / KAPPA0,
        gap / D_HAT,
        gap_of(16.0) / D_HAT,
        gap_of(1.0) / D_HAT
    );
    assert!((kappa / KAPPA0 - 16.0).abs() < 1e-9, "kappa {kappa}");
    assert!(gap >= 0.01 * D_HAT, "gap {gap}");
    assert!((gap / gap_of(16.0) - 1.0).abs() < 1e-6);

    let (off, _) = triangle_on_ground("adaptive_stiffness = false");
    let (gap_off, kappa_off) = settle_on_ground(&off, 12);
    println!("obstacle fixed: kappa {kappa_off:.6e} N/m, gap {:.4e} d_hat", gap_off / D_HAT);
    assert!((kappa_off / KAPPA0 - 1.0).abs() < 1e-9);
    assert!(gap_off < 0.01 * D_HAT && gap_off < gap / 10.0, "{gap_off} vs {gap}");
    assert!((gap_off / gap_of(1.0) - 1.0).abs() < 1e-6);

    let (capped, _) = triangle_on_ground("max_stiffness_factor = 4.0");
    let (gap_cap, kappa_cap) = settle_on_ground(&capped, 12);
    println!("obstacle capped: kappa {} kappa_0, gap {:.4e} d_hat", kappa_cap / KAPPA0, gap_cap / D_HAT);
    assert!((kappa_cap / KAPPA0 - 4.0).abs() < 1e-9, "kappa {kappa_cap}");
    assert!((gap_cap / gap_of(4.0) - 1.0).abs() < 1e-6);
}

/// The same triangle dropped from 0.5 d_hat in dynamics (implicit Euler, dt = 1 ms, damping
/// 200 1/s, 300 steps): the stepper runs the rule before every step; kappa ends at the
/// balance's minimal count, 4 doublings (16 kappa_0; half of it balances below 0.01 d_hat),
/// and the resting gap above 0.01 d_hat (measured 1.22e-2 d_hat; smallest gap over the run,
/// during the landing, 3.06e-4 d_hat > 0).
#[test]
fn adaptive_stiffness_acts_between_time_steps() {
    let (m, f) = triangle_on_ground("");
    let settings = StepSettings { dt: 1e-3, damping: 200.0, ..Default::default() };
    let mut stepper = Stepper::new(&m, settings).unwrap();
    let mut st = m.initial_state();
    let mut smallest = f64::INFINITY;
    stepper
        .run(&m, &mut st, 300, |s, _| {
            smallest = smallest.min(s.q.chunks(3).map(|x| x[2] - 0.5 * H).fold(f64::INFINITY, f64::min));
        })
        .unwrap();
    let gaps: Vec<f64> = st.q.chunks(3).map(|x| x[2] - 0.5 * H).collect();
    let gap = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    let factor = obstacle(&m).energy(&st.q) / gaps.iter().map(|&d| KAPPA0 * barrier(d, D_HAT)).sum::<f64>();
    let gap_of = |factor: f64| balance(|d| -factor * KAPPA0 * barrier_slope(d, D_HAT), f, D_HAT);
    println!(
        "dynamic adaptive: kappa {factor} kappa_0, gap {:.4e} d_hat, smallest over the run {:.4e} d_hat",
        gap / D_HAT,
        smallest / D_HAT
    );
    assert!((factor / 16.0 - 1.0).abs() < 1e-9, "{factor}");
    assert!(gap >= 0.01 * D_HAT && smallest > 0.0, "gap {gap}");
    assert!(gap_of(0.5 * factor) < 0.01 * D_HAT, "kappa overshot: {factor}");
}

/// A 2 mm triangle (its in-plane DOFs fixed) over a fixed 2 cm one, `self_contact` with
/// d_hat = 1e-4 m and kappa_0 = 2000 J/m^4: its three point-triangle pairs (the only pairs
/// within d_hat) carry the weight, `2 kappa d |b2'(d^2)| = m g` per node, which squeezes
/// the gap to 7.06e-4 d_hat. Adaptive: the balance's count of doublings, 4 (16 kappa_0: gap
/// 1.13e-2 d_hat), lifts it above 0.01 d_hat; off, it stays at the kappa_0 balance. kappa is measured as the energy
/// over 3 b2(d^2) and gaps agree with the balance to 1e-6.
#[test]
fn adaptive_stiffness_lifts_a_squeezed_self_contact() {
    const KAPPA: f64 = 2000.0;
    let build = |extra: &str| -> (Model, f64) {
        let mut p = triangle(0.02, 0.0);
        p.extend(triangle(0.002, 2e-3));
        let mesh = TriMesh::new(p, vec![[0, 1, 2], [3, 4, 5]]).unwrap();
        // offset = 0 (mid-surface contact, as before issue 22 item 7): the balance below is
        // of the mid-surface distance d, the triangle started at d_hat / 2 < h.
        let text = format!("kind = \"self_contact\"\nd_hat = {D_HAT:e}\nstiffness = {KAPPA:e}\noffset = 0.0\n{extra}");
        let m = Model::builder(mesh, Material::new(1e7, H))
            .term(TermSpec::new("stretch"))
            .term(toml::from_str(&text).unwrap())
            .mass(MassSpec::Density(RHO))
            .gravity([0.0, 0.0, -G])
            .fix_dofs((0..9).chain([9, 10, 12, 13, 15, 16]))
            .build()
            .unwrap();
        let f = m.masses()[3] * G;
        (m, f)
    };
    let s_hat = D_HAT * D_HAT;
    let settle = |m: &Model| -> (f64, f64) {
        let mut q = m.initial_positions().to_vec();
        for n in 3..6 {
            q[3 * n + 2] = 0.5 * D_HAT;
        }
        let newton = NewtonSettings { rtol: 1e-12, max_iterations: 400, ..Default::default() };
        let mut solver = StaticSolver::new(m, StaticSettings { newton, ..Default::default() }).unwrap();
        for _ in 0..12 {
            solver.solve(m, &mut q).unwrap();
        }
        let gap = (3..6).map(|n| q[3 * n + 2]).fold(f64::INFINITY, f64::min);
        let term = m.terms().iter().find(|t| t.name() == "self_contact").unwrap();
        let b: f64 = (3..6).map(|n| barrier(q[3 * n + 2].powi(2), s_hat)).sum();
        (gap, term.energy(&q) / b)
    };
    let (m, f) = build("");
    let gap_of = |factor: f64| balance(|d| -2.0 * factor * KAPPA * d * barrier_slope(d * d, s_hat), f, D_HAT);
    let needed = (0..).find(|&k| gap_of(2f64.powi(k)) >= 0.01 * D_HAT).unwrap();
    let (gap, kappa) = settle(&m);
    println!(
        "self_contact adaptive: kappa {} kappa_0 (balance needs 2^{needed}), gap {:.4e} d_hat (kappa_0 balance {:.4e})",
        kappa / KAPPA,
        gap / D_HAT,
        gap_of(1.0) / D_HAT
    );
    assert_eq!(needed, 4, "the balance's count");
    assert!((kappa / KAPPA - 16.0).abs() < 1e-9, "kappa {kappa}");
    assert!(gap >= 0.01 * D_HAT && (gap / gap_of(16.0) - 1.0).abs() < 1e-6, "gap {gap}");
    let (off, _) = build("adaptive_stiffness = false");
    let (gap_off, kappa_off) = settle(&off);
    println!("self_contact fixed: gap {:.4e} d_hat", gap_off / D_HAT);
    assert!((kappa_off / KAPPA - 1.0).abs() < 1e-9);
    assert!(gap_off < 0.01 * D_HAT && (gap_off / gap_of(1.0) - 1.0).abs() < 1e-6, "{gap_off}");
}
