//! Per-stencil kernel cost: value + gradient + Hessian of one edge (stretch) and one hinge
//! (bend) with the `ad`, `analytic` and `num_dual` backends, and the gradient-only AD pass
//! (`ad::gradient`); the PSD projection of the local Hessian (`psd/...`): alone on the
//! exact Hessians of the batch (`relative`: the (N-3)-block form lamina uses for
//! translation-invariant stencils; `full`: the N x N eigen decomposition), and the whole
//! `analytic` kernel in Hessian mode `projected`.
//!
//! Run: `cargo bench --bench kernels` (short: 1 s warm-up, 2 s measurement per kernel).
//! Each iteration evaluates a batch of 64 distinct stencils, so the reported time divided
//! by 64 is the cost per stencil (the group's throughput is set to 64 elements, so
//! criterion also prints stencils per second).

use criterion::{BenchmarkId, Criterion, Throughput, black_box, criterion_group, criterion_main};
use lamina::diff::{Backend, HessianMode, Stencil, derivs, evaluate, forward as ad, psd};
use lamina::energy::hinge::{Hinge, HingeRest, dihedral_angle};
use lamina::energy::midedge::{self, MidEdge, MidEdgeRest};
use lamina::energy::stretch::{Stretch, StretchRest};
use nalgebra::SVector;
use std::time::Duration;

const BATCH: usize = 64;

/// A deterministic pseudo-random number in [-1, 1).
fn rand(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
    (*state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// 64 edges of ~1 cm, strained by up to 10 %.
fn edges() -> Vec<(SVector<f64, 6>, StretchRest)> {
    let mut s = 1;
    (0..BATCH)
        .map(|_| {
            let base = [0.0, 0.0, 0.0, 0.01, 0.0, 0.0];
            let x = SVector::<f64, 6>::from_fn(|i, _| base[i] + 1e-3 * rand(&mut s));
            let len = (x.fixed_rows::<3>(3) - x.fixed_rows::<3>(0)).norm();
            (x, StretchRest::for_material(len * (1.0 + 0.1 * rand(&mut s)), &lamina::energy::Material::new(1e7, 1e-3)))
        })
        .collect()
}

/// 64 hinges of ~1 cm, folded by up to ~0.3 rad, rest angle off by up to 0.1 rad.
fn hinges() -> Vec<(SVector<f64, 12>, HingeRest)> {
    let mut s = 2;
    let base = [0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.005, 0.01, 0.0, 0.005, -0.01, 0.0];
    (0..BATCH)
        .map(|_| {
            let x = SVector::<f64, 12>::from_fn(|i, _| base[i] + 2e-3 * rand(&mut s));
            let theta = dihedral_angle(&x);
            (x, HingeRest::for_material(theta + 0.1 * rand(&mut s), &lamina::energy::Material::new(1e7, 1e-3)))
        })
        .collect()
}

fn bench_kernel<S: Stencil<N>, const N: usize>(
    c: &mut Criterion,
    group: &str,
    stencil: &S,
    cases: &[(SVector<f64, N>, S::Rest)],
) where
    nalgebra::Const<N>: lamina::diff::StencilDim<N>,
{
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(cases.len() as u64));
    g.warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(2)).sample_size(50);
    for backend in [Backend::Ad, Backend::Analytic, Backend::NumDual] {
        g.bench_function(BenchmarkId::new("value_grad_hess", backend), |b| {
            b.iter(|| {
                let mut acc = 0.0;
                for (x, r) in cases {
                    let d = derivs::<S, N>(stencil, black_box(x), r, backend);
                    acc += d.value + d.grad[N - 1] + d.hess[(N - 1, N - 2)];
                }
                acc
            })
        });
    }
    type Driver<S, const N: usize> = fn(&S, &SVector<f64, N>, &<S as Stencil<N>>::Rest) -> lamina::energy::Derivs<N>;
    let drivers: [(&str, Driver<S, N>); 2] =
        [("forward", ad::derivs::<S, N>), ("tape", lamina::diff::tape::derivs::<S, N>)];
    for (name, driver) in drivers {
        g.bench_function(BenchmarkId::new("ad_driver", name), |b| {
            b.iter(|| {
                let mut acc = 0.0;
                for (x, r) in cases {
                    let d = driver(stencil, black_box(x), r);
                    acc += d.value + d.grad[N - 1] + d.hess[(N - 1, N - 2)];
                }
                acc
            })
        });
    }
    g.bench_function(BenchmarkId::new("value_grad", "ad"), |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for (x, r) in cases {
                let (e, gr) = ad::gradient::<S, N>(stencil, black_box(x), r);
                acc += e + gr[N - 1];
            }
            acc
        })
    });
    g.finish();
}

/// The projection benches of `bench_kernel` for a stencil of size `N` (relative block `P`).
fn bench_projection<S: Stencil<N>, const N: usize, const P: usize>(
    c: &mut Criterion,
    group: &str,
    stencil: &S,
    cases: &[(SVector<f64, N>, S::Rest)],
) where
    nalgebra::Const<N>: lamina::diff::StencilDim<N> + psd::Clamp<N>,
    nalgebra::Const<P>: psd::Clamp<P>,
{
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(cases.len() as u64));
    g.warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(2)).sample_size(50);
    let hessians: Vec<_> = cases.iter().map(|(x, r)| derivs::<S, N>(stencil, x, r, Backend::Analytic).hess).collect();
    let indefinite = hessians.iter().filter(|h| psd::project::<N, P>(&mut h.clone_owned())).count();
    println!("{group}: {indefinite} of {} exact Hessians are indefinite", hessians.len());
    g.bench_function(BenchmarkId::new("psd", "relative"), |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for h in &hessians {
                let mut h = *black_box(h);
                psd::project::<N, P>(&mut h);
                acc += h[(N - 1, N - 2)];
            }
            acc
        })
    });
    g.bench_function(BenchmarkId::new("psd", "full"), |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for h in &hessians {
                let mut h = *black_box(h);
                psd::project::<N, N>(&mut h);
                acc += h[(N - 1, N - 2)];
            }
            acc
        })
    });
    g.bench_function(BenchmarkId::new("value_grad_hess_projected", "analytic"), |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for (x, r) in cases {
                let d = evaluate::<S, N>(stencil, black_box(x), r, Backend::Analytic, HessianMode::Projected);
                acc += d.value + d.grad[N - 1] + d.hess[(N - 1, N - 2)];
            }
            acc
        })
    });
    g.finish();
}

/// 64 mid-edge stencils (triangle, 3 neighbours, 3 edge rotations) of a 1 cm-cell sheet,
/// bent by up to ~2 mm out of plane, rotations up to 0.05 rad: interior triangles, or
/// (`rim`) the 30 triangles with a boundary edge.
fn midedges(rim: bool) -> Vec<(SVector<f64, 21>, MidEdgeRest)> {
    let mut s = 3;
    let mesh =
        lamina::mesh::generate::rectangle(9, 9, 0.08, 0.08, lamina::mesh::generate::Diagonal::Alternating).unwrap();
    let topo = lamina::mesh::Topology::new(&mesh).unwrap();
    let layouts = midedge::layouts(&mesh, &topo).unwrap();
    let rest_q = mesh.dofs();
    let q: Vec<f64> =
        rest_q.iter().enumerate().map(|(i, &v)| if i % 3 == 2 { 2e-3 * rand(&mut s) } else { v }).collect();
    let zero = vec![0.0; topo.edges.len()];
    let thetas: Vec<f64> = zero.iter().map(|_| 0.05 * rand(&mut s)).collect();
    layouts
        .iter()
        .filter(|l| l.boundary.iter().any(|&b| b) == rim)
        .take(BATCH)
        .map(|l| {
            let rest = MidEdgeRest::new(&midedge::stencil_coordinates(&rest_q, &zero, l), l, 0.01, 0.3).unwrap();
            (midedge::stencil_coordinates(&q, &thetas, l), rest)
        })
        .collect()
}

fn kernels(c: &mut Criterion) {
    bench_kernel::<MidEdge, 21>(c, "midedge", &MidEdge, &midedges(false));
    bench_kernel::<MidEdge, 21>(c, "midedge_rim", &MidEdge, &midedges(true));
    bench_kernel::<Stretch, 6>(c, "edge", &Stretch, &edges());
    bench_kernel::<Hinge, 12>(c, "hinge", &Hinge, &hinges());
    bench_projection::<Stretch, 6, 3>(c, "edge", &Stretch, &edges());
    bench_projection::<Hinge, 12, 9>(c, "hinge", &Hinge, &hinges());
}

criterion_group!(benches, kernels);
criterion_main!(benches);
