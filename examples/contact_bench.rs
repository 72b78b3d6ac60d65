//! lamina's self-contact per Newton iteration against IPC Toolkit (`ipctk`): this example
//! builds the folded sheets, writes them for `bench/ipctk_bench.py` and times lamina's parts.
//!
//! The state: a square sheet of n x n nodes (n = 101: 20 000 triangles; n = 201: 80 000), side
//! 0.1 m, alternating diagonals, folded along x into [`LAYERS`] flat layers joined by
//! semicircular turns (an accordion; each node placed by the arc length of its rest x along
//! the folded profile), neighbouring layers [`GAP`] x `d_hat` apart (so every node of a layer
//! is within `d_hat` of the next layer, and layers two apart are beyond `d_hat`), each layer
//! also sheared in y by a fraction of the spacing per layer so that nodes do not lie exactly
//! above the nodes and edges of the layer below. `d_hat` is lamina's default (0.1 x the mean
//! rest edge length); `kappa` lamina's default for Y = 10 kPa, h = 1 mm (`E h / f''(d_hat /
//! 2)`, `f(d) = b2(d^2, d_hat^2)`). The update `dq` (m) for the step limit is a smooth wave:
//! normal `d_hat sin(5 w x + 1.3 l) cos(5 w y)` (`w = 2 pi / side`, `l` the fractional layer
//! index: neighbouring layers move out of phase and meet in patches) and in-plane waves of
//! 0.3 `d_hat`.
//!
//! Timed, one thread (the contact code is serial; the assembler's parallel path is off by
//! default), median of `LAMINA_BENCH_REPEATS` (default 5) repeats each:
//! - `broad`: a full candidate refresh at the state ([`lamina::energy::ElasticTerm::prepare`]
//!   of a state outside the valid region: broad phase with boxes grown by `d_hat + 2 m`, margin
//!   `m = d_hat`, and the distance filter); forced by alternating the state with a rigid
//!   translation of 4 `d_hat` (which leaves every pair distance unchanged);
//! - `gradient`: [`lamina::energy::ElasticTerm::add_gradient`] over the candidates;
//! - `hessian`: [`lamina::assembly::Assembler::assemble`] (energy, gradient and the sparse
//!   Hessian scattered into the fixed pattern: lamina has no Hessian-only path);
//! - `step`: [`lamina::energy::ElasticTerm::step_limit`] along `dq` from the candidates at the
//!   state (the update leaves the margin, so it includes the swept-box broad phase), as a
//!   Newton iteration calls it.
//!
//! Writes `<out>/fold_<triangles>.json` (rest and current vertices, faces, edges, `dq`, `d_hat`,
//! `kappa` and lamina's energy, gradient, active pair counts and times) and appends one line per
//! part to `<out>/results.jsonl`. Normally run by `bench/contact_bench.sh`, which interleaves it
//! with the ipctk script; alone:
//!
//! `cargo run --release --example contact_bench -- [out_dir] [run_label]`
//! (`LAMINA_BENCH_SIZES=101,201` node counts per side).

use lamina::assembly::Assembler;
use lamina::contact::barrier::{barrier_curvature, barrier_slope};
use lamina::contact::distance::{point_triangle_squared, segment_segment_squared};
use lamina::energy::{Material, TermSpec};
use lamina::mesh::generate::{Diagonal, rectangle};
use lamina::model::Model;
use nalgebra::Vector3;
use serde_json::json;
use std::collections::HashSet;
use std::io::Write;
use std::time::Instant;

/// Number of flat layers of the fold.
const LAYERS: usize = 4;
/// Distance between neighbouring layers, as a fraction of `d_hat`.
const GAP: f64 = 0.55;
/// Side of the square sheet (m).
const SIDE: f64 = 0.1;
/// Young's modulus (Pa) and thickness (m) for the default stiffness.
const YOUNG: f64 = 1e4;
const THICKNESS: f64 = 1e-3;

/// The folded profile: rest x `u` (m) to `(x, z)` (m) and the (fractional) layer index.
fn fold(u: f64, lx: f64, gap: f64) -> (f64, f64, f64) {
    let r = 0.5 * gap;
    let turn = std::f64::consts::PI * r;
    let w = (lx - (LAYERS - 1) as f64 * turn) / LAYERS as f64;
    for k in 0..LAYERS {
        let s = k as f64 * (w + turn);
        let z0 = k as f64 * gap;
        if u <= s + w || k == LAYERS - 1 {
            let a = u - s;
            let x = if k % 2 == 0 { a } else { w - a };
            return (x, z0, k as f64 + a / (w + turn));
        }
        if u < s + w + turn {
            let th = (u - s - w) / r;
            let x = if k % 2 == 0 { w + r * th.sin() } else { -r * th.sin() };
            return (x, z0 + r - r * th.cos(), k as f64 + (u - s) / (w + turn));
        }
    }
    unreachable!("the last layer takes every u")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = std::path::PathBuf::from(args.first().map(String::as_str).unwrap_or("target/contact_bench"));
    let run = args.get(1).cloned().unwrap_or_else(|| "0".into());
    std::fs::create_dir_all(&out).expect("create the output directory");
    let repeats: usize = std::env::var("LAMINA_BENCH_REPEATS").ok().and_then(|s| s.parse().ok()).unwrap_or(5).max(1);
    let sizes: Vec<usize> = std::env::var("LAMINA_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![101, 201]);
    let mut results = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join("results.jsonl"))
        .expect("open results.jsonl");
    for n in sizes {
        let mesh = rectangle(n, n, SIDE, SIDE, Diagonal::Alternating).expect("mesh");
        let topo = lamina::mesh::Topology::new(&mesh).expect("topology");
        let mean_edge = topo.edges.iter().map(|e| (mesh.positions[e[0]] - mesh.positions[e[1]]).norm()).sum::<f64>()
            / topo.edges.len() as f64;
        let d_hat = 0.1 * mean_edge; // lamina's default d_hat
        let (s, s_hat) = ((0.5 * d_hat).powi(2), d_hat * d_hat);
        // lamina's default kappa (SelfContact::default_stiffness), J/m^4.
        let kappa = YOUNG * THICKNESS / (4.0 * s * barrier_curvature(s, s_hat) + 2.0 * barrier_slope(s, s_hat));
        let gap = GAP * d_hat;
        let dy = SIDE / (n - 1) as f64;
        let rest = mesh.dofs();
        let mut q = rest.clone();
        let mut layer = Vec::with_capacity(mesh.n_nodes());
        for p in q.chunks_exact_mut(3) {
            let (x, z, l) = fold(p[0], SIDE, gap);
            p[1] += 0.37 * dy * l;
            (p[0], p[2]) = (x, z);
            layer.push(l);
        }
        let dq: Vec<f64> = q
            .chunks_exact(3)
            .zip(&layer)
            .flat_map(|(p, l)| {
                let w = 2.0 * std::f64::consts::PI / SIDE;
                let phase = 1.3 * l;
                [
                    0.3 * d_hat * (w * p[1]).sin(),
                    0.3 * d_hat * (w * p[0]).cos(),
                    d_hat * (5.0 * w * p[0] + phase).sin() * (5.0 * w * p[1]).cos(),
                ]
            })
            .collect();

        // The term through the registry, as a scene builds it; offset 0 where the kind has one.
        let spec = |offset: bool| -> TermSpec {
            let extra = if offset { "offset = 0.0\n" } else { "" };
            toml::from_str(&format!(
                "kind = \"self_contact\"\nd_hat = {d_hat:e}\nstiffness = {kappa:e}\nadaptive_stiffness = false\n{extra}"
            ))
            .expect("self_contact spec")
        };
        let material = Material::new(YOUNG, THICKNESS);
        let model = Model::builder(mesh.clone(), material)
            .term(spec(true))
            .build()
            .or_else(|_| Model::builder(mesh.clone(), material).term(spec(false)).build())
            .expect("model");
        let terms = model.terms();
        let term = &terms[0];
        assert_eq!(model.n_dofs(), q.len(), "the model has position DOFs only");
        let shifted: Vec<f64> =
            q.iter().enumerate().map(|(i, v)| if i % 3 == 0 { v + 4.0 * d_hat } else { *v }).collect();

        // broad: full refreshes at q (each after one at the shifted state).
        let mut broad = Vec::new();
        for _ in 0..repeats {
            term.prepare(&shifted);
            let t = Instant::now();
            term.prepare(&q);
            broad.push(t.elapsed().as_secs_f64());
        }
        let candidates = term.len();
        // gradient.
        let mut grad = vec![0.0; q.len()];
        let mut gradient = Vec::new();
        let mut energy = 0.0;
        for _ in 0..repeats {
            grad.fill(0.0);
            let t = Instant::now();
            energy = term.add_gradient(&q, &mut grad).expect("finite gradient");
            gradient.push(t.elapsed().as_secs_f64());
        }
        // hessian: the assembler's pattern is built once (as in a run), then refilled.
        let mut assembler = Assembler::new(terms, model.n_dofs(), model.free_mask());
        let mut g2 = vec![0.0; q.len()];
        let mut hessian = Vec::new();
        for _ in 0..repeats {
            let t = Instant::now();
            assembler.assemble(terms, &q, &mut g2).expect("finite Hessian");
            hessian.push(t.elapsed().as_secs_f64());
        }
        let nnz = assembler.nnz();
        // Active pairs (closer than d_hat); point-triangle pairs come first in the list. Edge
        // pairs closer than d_hat between exactly parallel edges have a vanishing mollifier:
        // energy 0 (counted apart).
        let tris: HashSet<[usize; 3]> = mesh.triangles.iter().copied().collect();
        let mut pt_split = candidates;
        let (mut active_pt, mut active_ee, mut zero_energy) = (0usize, 0usize, 0usize);
        for k in 0..candidates {
            let nodes = term.stencil_nodes(k);
            let nodes = nodes.as_slice();
            if pt_split == candidates && !tris.contains(&[nodes[1], nodes[2], nodes[3]]) {
                pt_split = k;
            }
            let x = |i: usize| Vector3::new(q[3 * nodes[i]], q[3 * nodes[i] + 1], q[3 * nodes[i] + 2]);
            let d2 = if k < pt_split {
                point_triangle_squared(&x(0), [&x(1), &x(2), &x(3)])
            } else {
                segment_segment_squared([&x(0), &x(1)], [&x(2), &x(3)])
            };
            if d2 < d_hat * d_hat {
                if k < pt_split {
                    active_pt += 1;
                } else {
                    active_ee += 1;
                }
                if term.stencil_energy(&q, k) == 0.0 {
                    zero_energy += 1;
                }
            }
        }
        // step: from the candidates at q (margin d_hat) along dq.
        let mut step = Vec::new();
        let mut fraction = 0.0;
        for _ in 0..repeats {
            term.prepare(&shifted);
            term.prepare(&q);
            let t = Instant::now();
            fraction = term.step_limit(&q, &dq);
            step.push(t.elapsed().as_secs_f64());
        }
        let swept_candidates = term.len();

        let ntri = mesh.triangles.len();
        let gnorm = grad.iter().map(|v| v * v).sum::<f64>().sqrt();
        let times = [("broad", broad), ("gradient", gradient), ("hessian", hessian), ("step", step)];
        let mut medians = serde_json::Map::new();
        for (part, t) in times {
            let ms = 1e3 * median(t.clone());
            medians.insert(part.into(), json!(ms));
            let line = json!({"impl": "lamina", "run": run, "triangles": ntri, "part": part, "ms": ms,
                "samples_ms": t.iter().map(|v| v * 1e3).collect::<Vec<_>>()});
            writeln!(results, "{line}").expect("write results.jsonl");
        }
        eprintln!(
            "lamina {ntri} triangles: d_hat {d_hat:.4e} m, kappa {kappa:.4e} J/m^4, {candidates} candidates \
             ({active_pt} point-triangle + {active_ee} edge-edge within d_hat, {zero_energy} of them with energy 0), energy {energy:.6e} J, |grad| {gnorm:.6e} N, \
             Hessian nnz {nnz}, step fraction {fraction:.6} ({swept_candidates} swept candidates), ms {medians:?}"
        );
        let state = json!({
            "triangles": ntri,
            "d_hat": d_hat,
            "kappa": kappa,
            "rest": rest,
            "vertices": q,
            "dq": dq,
            "faces": mesh.triangles,
            "edges": topo.edges,
            "lamina": {
                "energy": energy,
                "gradient": grad,
                "gradient_norm": gnorm,
                "candidates": candidates,
                "active_point_triangle": active_pt,
                "active_edge_edge": active_ee,
                "active_zero_energy": zero_energy,
                "step_fraction": fraction,
                "ms": medians,
            },
        });
        let path = out.join(format!("fold_{ntri}.json"));
        std::fs::write(&path, serde_json::to_string(&state).expect("json")).expect("write the state file");
    }
}
