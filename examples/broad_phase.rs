//! Measures the self-contact broad phase (`lamina::contact::broad_phase::candidates`) on
//! square sheets of 1k to 100k triangles, crumpled so that layers come close: each sheet
//! is folded by `z = 0.2 L sin(6 pi x / L)` and compressed along x to a quarter of its length
//! (neighbouring folds then lie a few mesh spacings apart), radius = 0.1 x the spacing.
//! Prints triangles, candidate pairs, the median time of 5 runs and the time per triangle.
//!
//! `cargo run --release --example broad_phase`

use lamina::contact::broad_phase::candidates;
use lamina::mesh::Topology;
use lamina::mesh::generate::{Diagonal, rectangle};
use std::time::Instant;

fn main() {
    println!("| triangles | edges | point-triangle pairs | edge-edge pairs | median time (ms) | per triangle (us) |");
    println!("|---|---|---|---|---|---|");
    for n in [23, 46, 91, 182, 224] {
        let l = 1.0;
        let mesh = rectangle(n, n, l, l, Diagonal::Alternating).unwrap();
        let topo = Topology::new(&mesh).unwrap();
        let h = l / (n - 1) as f64;
        let mut q = mesh.dofs();
        for v in q.chunks_exact_mut(3) {
            let x = v[0];
            v[2] = 0.2 * l * (6.0 * std::f64::consts::PI * x / l).sin();
            v[0] = 0.25 * x;
        }
        let nodes: Vec<usize> = (0..mesh.n_nodes()).collect();
        let mut times = Vec::new();
        let mut counts = (0, 0);
        for _ in 0..5 {
            let t = Instant::now();
            let c = candidates(&q, None, &nodes, &topo.edges, &mesh.triangles, 0.1 * h);
            times.push(t.elapsed().as_secs_f64());
            counts = (c.point_triangle.len(), c.edge_edge.len());
        }
        times.sort_by(f64::total_cmp);
        let med = times[2];
        let nt = mesh.triangles.len();
        println!(
            "| {nt} | {} | {} | {} | {:.2} | {:.3} |",
            topo.edges.len(),
            counts.0,
            counts.1,
            med * 1e3,
            med * 1e6 / nt as f64
        );
    }
}
