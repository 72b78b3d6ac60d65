//! Assembly, linear solve and implicit-Euler step benchmarks on square plates.
//!
//! Plates of n x n nodes (n = 10, 50, 100, 200; `LAMINA_BENCH_SIZES=10,50` to choose), union-jack
//! right triangles, 0.1 m side, h = 1 mm, Y = 1 MPa, clamped along x = 0, randomly perturbed
//! out of plane so that every hinge is bent. Measured:
//! - `assembly/{ad,analytic}/{serial,parallel}/n`: energy + gradient + sparse Hessian;
//! - `linear/{supernodal,band}/n`: numeric Cholesky factorization + solve (symbolic analysis
//!   done once, outside; the band only up to n = 100, where it is already far slower);
//! - `step/{ad,analytic}/n`: one implicit-Euler step (dt = 1 ms) under gravity.
//!
//! Run: `cargo bench --bench assembly` (smoke: `cargo test --release --benches`).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use lamina::assembly::Assembler;
use lamina::energy::Backend;
use lamina::energy::TermSpec;
use lamina::mesh::generate::{Diagonal, rectangle};
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::linear::{FactorKind, LinearSolver};
use lamina::time::{StepSettings, Stepper};
use std::hint::black_box;
use std::time::Duration;

fn sizes() -> Vec<usize> {
    std::env::var("LAMINA_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![10, 50, 100, 200])
}

fn plate(n: usize, backend: Backend) -> (Model, Vec<f64>) {
    let mesh = rectangle(n, n, 0.1, 0.1, Diagonal::UnionJack).expect("mesh");
    let fixed: Vec<usize> = (0..n).map(|j| j * n).collect();
    let mut model = Model::builder(mesh, Material { youngs_modulus: 1e6, thickness: 1e-3 })
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes(fixed)
        .build()
        .expect("model");
    for name in ["stretch", "bend"] {
        model.set_backend(name, backend).expect("backend");
    }
    // Deterministic pseudo-random out-of-plane perturbation of 1 % of the cell size.
    let mut q = model.initial_positions().to_vec();
    let mut seed = 12345u64;
    for i in 0..q.len() / 3 {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        q[3 * i + 2] += 1e-3 / n as f64 * ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5);
    }
    (model, q)
}

fn bench_assembly(c: &mut Criterion) {
    let mut group = c.benchmark_group("assembly");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(2));
    for n in sizes() {
        for backend in [Backend::Ad, Backend::Analytic] {
            let (model, q) = plate(n, backend);
            let mut grad = vec![0.0; q.len()];
            for parallel in [false, true] {
                let mut asm = Assembler::new(model.terms(), model.n_dofs(), model.free_mask());
                asm.set_parallel(parallel);
                let id = format!("{backend}/{}", if parallel { "parallel" } else { "serial" });
                group.bench_with_input(BenchmarkId::new(id, n), &n, |b, _| {
                    b.iter(|| black_box(asm.assemble(model.terms(), &q, &mut grad).expect("finite")))
                });
            }
        }
    }
    group.finish();
}

fn bench_linear(c: &mut Criterion) {
    let mut group = c.benchmark_group("linear");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(2));
    for n in sizes() {
        let (model, q) = plate(n, Backend::Analytic);
        let mut asm = Assembler::new(model.terms(), model.n_dofs(), model.free_mask());
        let mut grad = vec![0.0; q.len()];
        asm.assemble(model.terms(), &q, &mut grad).expect("finite");
        // Inertia diagonal as in a dynamic step (dt = 1 ms), which makes the matrix definite.
        let diag: Vec<usize> = asm.diagonal_slots().to_vec();
        let free: Vec<usize> = asm.free_dofs().to_vec();
        let masses = model.masses().to_vec();
        let vals = asm.hessian_mut().val_mut();
        for (i, &slot) in diag.iter().enumerate() {
            vals[slot] += masses[free[i] / 3] / 1e-6;
        }
        let h = asm.hessian().clone();
        let rhs: Vec<f64> = free.iter().map(|&d| grad[d]).collect();
        for kind in [FactorKind::Supernodal, FactorKind::Band] {
            // The band of an n x n plate is ~3n wide: past 100 x 100 it is far slower than
            // the supernodal factorization, which `auto` then picks.
            if kind == FactorKind::Band && n > 100 {
                continue;
            }
            let mut solver = LinearSolver::new();
            solver.set_kind(kind);
            let mut x = rhs.clone();
            solver.solve(&h, &mut x, 0.0, 10.0, 0).expect("analysis");
            let id = if kind == FactorKind::Band { "band" } else { "supernodal" };
            group.bench_with_input(BenchmarkId::new(id, n), &n, |b, _| {
                b.iter(|| {
                    x.copy_from_slice(&rhs);
                    black_box(solver.solve(&h, &mut x, 0.0, 10.0, 0).expect("definite"))
                })
            });
        }
    }
    group.finish();
}

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("step");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(3));
    for n in sizes() {
        for backend in [Backend::Ad, Backend::Analytic] {
            let (model, _) = plate(n, backend);
            let settings = StepSettings { dt: 1e-3, ..Default::default() };
            let mut stepper = Stepper::new(&model, settings).expect("stepper");
            let state0 = model.initial_state();
            group.bench_with_input(BenchmarkId::new(backend.to_string(), n), &n, |b, _| {
                b.iter(|| {
                    let mut state = state0.clone();
                    black_box(stepper.step(&model, &mut state).expect("converged"))
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_assembly, bench_linear, bench_step);
criterion_main!(benches);
