//! What contact costs per Newton iteration: a sheet draped over a sphere.
//!
//! A square sheet of n x n nodes (n = 72: 10 082 triangles; `LAMINA_BENCH_SIZES=10,72` to
//! choose), 0.1 m side, h = 1 mm, Y = 10 kPa, rho = 1000 kg/m^3 (the drape scene's sheet,
//! scenes/drape_sphere.toml, refined), shaped as if half draped over a sphere of radius 3 cm:
//! nodes within 2.4 cm of the axis rest on the sphere's cap at half of `d_hat` above its surface
//! (about a fifth of the nodes in contact), the rest continue along the cap's tangent cone.
//! One implicit-Euler step (dt = 2 ms, gravity, damping 20 1/s) is solved from that state,
//! and the benchmark reports the wall time **per Newton iteration** (the step's time over its
//! iterations) for:
//! - `newton_iteration/no_contact/n`: stretch + bend only (the sheet passes the sphere);
//! - `newton_iteration/obstacle/n`: + kind `obstacle` (the sphere, friction mu = 0.5): the drape
//!   scene's contact;
//! - `newton_iteration/obstacle_self_contact/n`: + kind `self_contact` as well (broad phase
//!   and point-triangle / edge-edge barriers on the sheet's own surface every iteration).
//!
//! Run: `cargo bench --bench contact` (smoke: `cargo test --release --benches`).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use lamina::energy::TermSpec;
use lamina::mesh::generate::{Diagonal, rectangle};
use lamina::model::{MassSpec, Material, Model, State};
use lamina::solve::NewtonSettings;
use lamina::time::{StepSettings, Stepper};
use std::time::Duration;

const RADIUS: f64 = 0.03;
const H: f64 = 1e-3;
const SIDE: f64 = 0.1;

fn sizes() -> Vec<usize> {
    std::env::var("LAMINA_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![72])
}

/// The draped position of a flat node at `(x, y)` (m): within `r_c` of the axis on the cap,
/// projected radially onto the sphere grown by `h/2 + lift`; beyond, on the cap's tangent cone
/// at `r_c`, offset by the same along the cone's normal (outside the sphere: a tangent cone
/// of a sphere does not enter it).
fn draped(x: f64, y: f64, lift: f64) -> [f64; 3] {
    let r_c = 0.8 * RADIUS;
    let out = 0.5 * H + lift;
    let r = (x * x + y * y).sqrt();
    let (cr, sr) = if r > 0.0 { (x / r, y / r) } else { (1.0, 0.0) };
    if r <= r_c {
        let z = (RADIUS * RADIUS - r * r).sqrt();
        let k = (RADIUS + out) / RADIUS;
        [k * x, k * y, k * z]
    } else {
        let z_c = (RADIUS * RADIUS - r_c * r_c).sqrt();
        let (nr, nz) = (r_c / RADIUS, z_c / RADIUS);
        let (rr, zz) = (r + out * nr, z_c - (r_c / z_c) * (r - r_c) + out * nz);
        [rr * cr, rr * sr, zz]
    }
}

/// The model (`contact`: none, "obstacle" or "obstacle_self_contact") and the draped state.
fn model(n: usize, contact: &str) -> (Model, State) {
    let mut mesh = rectangle(n, n, SIDE, SIDE, Diagonal::Alternating).expect("mesh");
    for p in &mut mesh.positions {
        p.x -= 0.5 * SIDE;
        p.y -= 0.5 * SIDE;
        p.z = RADIUS + H;
    }
    let rest = mesh.positions.clone();
    let d_hat = 1e-3 * (2f64.sqrt() * SIDE);
    // The sphere holds the triangles (issue 22): the nodes are lifted until every triangle
    // (not only every node) is at least d_hat / 2 off the sphere's surface.
    let drape = |lift: f64| {
        let mut m = mesh.clone();
        for p in &mut m.positions {
            let [x, y, z] = draped(p.x, p.y, lift);
            (p.x, p.y, p.z) = (x, y, z);
        }
        m
    };
    let triangle_gap = |m: &lamina::mesh::TriMesh| {
        let o = nalgebra::Vector3::zeros();
        m.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| m.positions[v]);
                lamina::contact::distance::point_triangle_squared(&o, [&a, &b, &c]).sqrt() - RADIUS - 0.5 * H
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut lift = 0.5 * d_hat;
    let mut draped_mesh = drape(lift);
    while triangle_gap(&draped_mesh) < 0.5 * d_hat {
        lift += 0.5 * d_hat;
        draped_mesh = drape(lift);
    }
    let mut builder = Model::builder(draped_mesh, Material::new(1e4, H))
        .rest_positions(rest)
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81]);
    if contact != "no_contact" {
        let sphere: TermSpec = toml::from_str(&format!(
            "kind = \"obstacle\"\nd_hat = {d_hat:e}\nfriction = 0.5\nfriction_velocity = 1e-3\n\
             shape = {{ kind = \"sphere\", center = [0.0, 0.0, 0.0], radius = {RADIUS:e} }}"
        ))
        .expect("obstacle spec");
        builder = builder.term(sphere);
    }
    if contact == "obstacle_self_contact" {
        builder = builder.term(TermSpec::new("self_contact"));
    }
    let model = builder.build().expect("model");
    let state = model.initial_state();
    let near = state
        .q
        .chunks(3)
        .filter(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - RADIUS - 0.5 * H < lift + 0.5 * d_hat)
        .count();
    eprintln!(
        "{n} x {n} nodes, {} triangles, {near} nodes within d_hat = {d_hat:.3e} m of the sphere",
        model.mesh().triangles.len()
    );
    (model, state)
}

fn bench_contact(c: &mut Criterion) {
    let mut group = c.benchmark_group("newton_iteration");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(5));
    for n in sizes() {
        for contact in ["no_contact", "obstacle", "obstacle_self_contact"] {
            let (model, start) = model(n, contact);
            let settings = StepSettings {
                dt: 2e-3,
                damping: 20.0,
                warm_start: false,
                newton: NewtonSettings { rtol: 1e-9, ..Default::default() },
                ..Default::default()
            };
            group.bench_with_input(BenchmarkId::new(contact, n), &n, |b, _| {
                // One stepper: its symbolic analysis is made once, as in a run.
                let mut stepper = Stepper::new(&model, settings).expect("stepper");
                b.iter_custom(|iters| {
                    let mut total = Duration::ZERO;
                    for _ in 0..iters {
                        let mut state = start.clone();
                        let t0 = std::time::Instant::now();
                        let stats = stepper.step(&model, &mut state).expect("step converges");
                        total += t0.elapsed() / stats.newton.iterations.max(1) as u32;
                    }
                    total
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_contact);
criterion_main!(benches);
