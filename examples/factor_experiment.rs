//! Band vs supernodal Cholesky on generated plates (a table; `LAMINA_BAND_ONLY=1` prints only it),
//! then sparse Cholesky variants on the DisMech shell cantilever's Newton matrix (1203 free DOF,
//! stiffness plus the inertia diagonal of dt = 0.01 s): faer's default solver, forced
//! simplicial / supernodal, and for the supernodal factorization the ordering (AMD on the
//! DOFs, AMD on the 3x3 node-block graph expanded to the DOFs, the mesh's own numbering)
//! and the supernode relaxation. Prints the time per numeric factorization + solve and the
//! factor's stored entries. Also times one assembly (energy, gradient, Hessian) serial and
//! parallel (bit-identical, `Assembler::set_parallel`) for both backends.
//!
//! `LAMINA_ORDERING=40,100,200` prints only the ordering table instead: square plates of n x n
//! nodes (0.1 m, clamped along x = 0), lamina's supernodal solver with AMD and with nested
//! dissection: analysis time (first factorization minus a numeric one), time per numeric
//! factorization (median of 3), multiply-adds and factor entries, and what `auto` picks.
//!
//! Run: `cargo run --release --example factor_experiment`

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::*;
use faer::{Conj, Par, Side};
use lamina::assembly::Assembler;
use lamina::energy::TermSpec;
use lamina::model::{MassSpec, Material, Model};
use std::time::Instant;
/// The model (Y = 2e8 Pa, h = 1 mm, rho = 1200 kg/m^3, nodes with x <= `clamp_x` clamped,
/// gravity if asked) and its Newton matrix at the initial positions: stiffness plus the inertia
/// diagonal of dt = 0.01 s (lower triangle, free DOFs).
fn newton_matrix(
    mesh: lamina::mesh::TriMesh,
    clamp_x: f64,
    gravity: bool,
) -> (Model, faer::sparse::SparseColMat<usize, f64>) {
    let clamped: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x <= clamp_x).collect();
    let mut builder = Model::builder(mesh, Material::new(2e8, 1e-3))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .mass(MassSpec::Density(1200.0))
        .fix_nodes(clamped);
    if gravity {
        builder = builder.gravity([0.0, 0.0, -9.81]);
    }
    let model = builder.build().unwrap();
    let mut asm = Assembler::new(model.terms(), model.n_dofs(), model.free_mask());
    let q = model.initial_positions().to_vec();
    let mut g = vec![0.0; q.len()];
    asm.assemble(model.terms(), &q, &mut g).unwrap();
    let (diag, free, m) = (asm.diagonal_slots().to_vec(), asm.free_dofs().to_vec(), model.masses().to_vec());
    for (i, &s) in diag.iter().enumerate() {
        asm.hessian_mut().val_mut()[s] += m[free[i] / 3] / 1e-4;
    }
    (model, asm.hessian().clone())
}

/// faer's supernodal symbolic Cholesky of `h` after AMD (lamina's `supernodal` factorization).
fn supernodal_amd(h: &faer::sparse::SparseColMat<usize, f64>) -> SymbolicCholesky<usize> {
    factorize_symbolic_cholesky(
        h.symbolic(),
        Side::Lower,
        SymmetricOrdering::Amd,
        CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        },
    )
    .unwrap()
}

/// Band vs supernodal on generated plates (`nx x ny` nodes, clamped along x = 0, flat, the
/// inertia diagonal of dt = 0.01 s): time per factorization + solve (median) and storage.
fn band_vs_supernodal() {
    use lamina::mesh::generate::{Diagonal, rectangle};
    println!(
        "| plate (nodes) | free DOF | band: half-bandwidth, entries, Mflop, ms | supernodal: entries, Mflop, ms | time ratio | flop ratio |"
    );
    println!("|---|---|---|---|---|---|");
    for (nx, ny) in [(41, 11), (100, 5), (200, 10), (400, 20), (20, 20), (30, 30), (40, 40), (80, 80)] {
        let mesh = rectangle(nx, ny, 0.1, 0.1 * ny as f64 / nx as f64, Diagonal::Alternating).unwrap();
        let (_, h) = newton_matrix(mesh, 1e-12, false);
        let n = h.nrows();
        let time = |f: &mut dyn FnMut()| {
            let mut t = Vec::new();
            for _ in 0..7 {
                let t0 = Instant::now();
                for _ in 0..5 {
                    f();
                }
                t.push(t0.elapsed().as_secs_f64() * 1e3 / 5.0);
            }
            t.sort_by(f64::total_cmp);
            t[3]
        };
        let mut band = lamina::solve::band::BandCholesky::new(h.symbolic());
        let mut rhs = vec![1.0; n];
        let tb = time(&mut || {
            band.factorize(h.val()).unwrap();
            band.solve_in_place(&mut rhs);
        });
        let mut lin = lamina::solve::LinearSolver::new();
        lin.set_kind(lamina::solve::FactorKind::Supernodal);
        let ts = time(&mut || {
            lin.solve(&h, &mut rhs, 0.0, 10.0, 0).unwrap();
        });
        let sym = supernodal_amd(&h);
        let fs = lamina::solve::linear::supernodal_flops(&sym);
        println!(
            "| {nx} x {ny} | {n} | {}, {}, {:.2}, {tb:.3} | {}, {:.2}, {ts:.3} | {:.2} | {:.2} |",
            band.bandwidth(),
            band.len_val(),
            band.flops() * 1e-6,
            lin.factor_entries(),
            fs * 1e-6,
            ts / tb,
            band.flops() / fs
        );
    }
}

/// The ordering table (`LAMINA_ORDERING=n1,n2,...`).
fn ordering_table(sizes: &str) {
    use lamina::mesh::generate::{Diagonal, rectangle};
    use lamina::solve::{FactorKind, LinearSolver, Ordering};
    println!(
        "| plate (nodes) | free DOF | ordering | analysis ms | numeric factorization ms (median of 3) | M multiply-adds | factor entries (M) | auto picks |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for n in sizes.split(',').filter_map(|s| s.trim().parse::<usize>().ok()) {
        let mesh = rectangle(n, n, 0.1, 0.1, Diagonal::Alternating).unwrap();
        let (_, h) = newton_matrix(mesh, 1e-12, false);
        let mut auto = LinearSolver::new();
        auto.set_kind(FactorKind::Supernodal);
        auto.solve(&h, &mut vec![1.0; h.ncols()], 1e-8, 10.0, 8).unwrap();
        for ordering in [Ordering::Amd, Ordering::NestedDissection] {
            let mut s = LinearSolver::new();
            s.set_kind(FactorKind::Supernodal);
            s.set_ordering(ordering);
            let first = s.solve(&h, &mut vec![1.0; h.ncols()], 1e-8, 10.0, 8).unwrap().factorization;
            let mut times: Vec<f64> = (0..3)
                .map(|_| s.solve(&h, &mut vec![1.0; h.ncols()], 1e-8, 10.0, 8).unwrap().factorization.as_secs_f64())
                .collect();
            times.sort_by(f64::total_cmp);
            println!(
                "| {n} x {n} | {} | {ordering:?} | {:.1} | {:.1} | {:.1} | {:.2} | {:?} |",
                h.ncols(),
                (first.as_secs_f64() - times[1]) * 1e3,
                times[1] * 1e3,
                s.factor_flops() * 1e-6,
                s.factor_entries() as f64 * 1e-6,
                auto.ordering_in_use().unwrap()
            );
        }
    }
}

fn main() {
    if let Ok(sizes) = std::env::var("LAMINA_ORDERING") {
        ordering_table(&sizes);
        return;
    }
    if std::env::var("LAMINA_BAND_ONLY").is_ok() {
        band_vs_supernodal();
        return;
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes/equilateral_mesh_40.txt");
    let mesh = lamina::io::read_mesh(&path).unwrap();
    let (model, h) = newton_matrix(mesh, 0.01, true);
    let q = model.initial_positions().to_vec();
    let n = h.nrows();
    if let Some(reps) = std::env::var("LAMINA_BAND_REPS").ok().and_then(|v| v.parse::<usize>().ok()) {
        // Only the band factorization of this matrix, `reps` times (for `perf stat`).
        let mut band = lamina::solve::band::BandCholesky::new(h.symbolic());
        let t = Instant::now();
        for _ in 0..reps {
            band.factorize(h.val()).unwrap();
        }
        println!("band factorization: {:?} each (split: {})", t.elapsed() / reps as u32, band.is_split());
        return;
    }
    band_vs_supernodal();
    println!("n = {n}, nnz(lower) = {}", h.val().len());
    let reps = 200;
    let sym = faer::sparse::linalg::solvers::SymbolicLlt::try_new(h.symbolic(), Side::Lower).unwrap();
    let t = Instant::now();
    for _ in 0..reps {
        let llt =
            faer::sparse::linalg::solvers::Llt::try_new_with_symbolic(sym.clone(), h.as_ref(), Side::Lower).unwrap();
        std::hint::black_box(&llt);
    }
    println!("default Llt::try_new_with_symbolic: {:?}", t.elapsed() / reps);
    {
        let mut band = lamina::solve::band::BandCholesky::new(h.symbolic());
        let mut rhs: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let mut times = Vec::new();
        for _ in 0..5 {
            let t = Instant::now();
            for _ in 0..reps / 5 {
                band.factorize(h.val()).unwrap();
                band.solve_in_place(&mut rhs);
            }
            times.push(t.elapsed() / (reps / 5));
        }
        times.sort();
        let sym = supernodal_amd(&h);
        println!(
            "band (half-bandwidth {}): factor+solve median {:?}, L entries {}, {:.2} M multiply-adds (supernodal {:.2} M)",
            band.bandwidth(),
            times[2],
            band.len_val(),
            band.flops() * 1e-6,
            lamina::solve::linear::supernodal_flops(&sym) * 1e-6
        );
    }
    for (name, thr) in [
        ("simplicial", SupernodalThreshold::FORCE_SIMPLICIAL),
        ("supernodal", SupernodalThreshold::FORCE_SUPERNODAL),
        ("auto", SupernodalThreshold::AUTO),
    ] {
        let params = CholeskySymbolicParams { supernodal_flop_ratio_threshold: thr, ..Default::default() };
        let s = factorize_symbolic_cholesky(h.symbolic(), Side::Lower, SymmetricOrdering::Amd, params).unwrap();
        let mut lv = vec![0.0f64; s.len_val()];
        let mut mem = MemBuffer::new(
            s.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                .or(s.solve_in_place_scratch::<f64>(1, Par::Seq)),
        );
        let mut rhs = faer::Mat::<f64>::from_fn(n, 1, |i, _| i as f64);
        let t = Instant::now();
        for _ in 0..reps {
            let llt = s
                .factorize_numeric_llt(
                    &mut lv,
                    h.as_ref(),
                    Side::Lower,
                    Default::default(),
                    Par::Seq,
                    MemStack::new(&mut mem),
                    Default::default(),
                )
                .unwrap();
            llt.solve_in_place_with_conj(Conj::No, rhs.as_mut(), Par::Seq, MemStack::new(&mut mem));
        }
        println!("{name}: factor+solve {:?}, L nnz {}", t.elapsed() / reps, s.len_val());
    }
    // Assembly serial vs parallel, both backends (the parallel result must be bit-identical).
    for backend in [lamina::energy::Backend::Analytic, lamina::energy::Backend::Ad] {
        let mut m2 = Model::builder(model.mesh().clone(), Material::new(2e8, 1e-3))
            .term(TermSpec::new("stretch"))
            .term(TermSpec::new("bend"))
            .mass(MassSpec::Density(1200.0))
            .fix_nodes((0..model.n_dofs() / 3).filter(|&i| !model.free_mask()[3 * i]))
            .build()
            .unwrap();
        m2.set_backend("stretch", backend).unwrap();
        m2.set_backend("bend", backend).unwrap();
        let mut serial_vals = Vec::new();
        for parallel in [false, true] {
            let mut a = Assembler::new(m2.terms(), m2.n_dofs(), m2.free_mask());
            a.set_parallel(parallel);
            let mut g = vec![0.0; q.len()];
            let mut times = Vec::new();
            for _ in 0..5 {
                let t = Instant::now();
                for _ in 0..reps / 5 {
                    a.assemble(m2.terms(), &q, &mut g).unwrap();
                }
                times.push(t.elapsed() / (reps / 5));
            }
            times.sort();
            if parallel {
                assert_eq!(serial_vals, a.hessian().val(), "parallel assembly differs from serial");
            } else {
                serial_vals = a.hessian().val().to_vec();
            }
            println!("assembly {backend} {}: median {:?}", if parallel { "parallel" } else { "serial" }, times[2]);
        }
    }
    // Orderings and supernode relaxation, supernodal, same matrix.
    let node_perm = {
        // AMD on the node graph (3x3 blocks), expanded to the DOFs.
        let free: Vec<usize> = (0..model.n_dofs()).filter(|&d| model.free_mask()[d]).collect();
        let mut node_of = vec![usize::MAX; model.n_dofs() / 3];
        let mut nodes = Vec::new();
        for &d in &free {
            if node_of[d / 3] == usize::MAX {
                node_of[d / 3] = nodes.len();
                nodes.push(d / 3);
            }
        }
        let nn = nodes.len();
        let sym = h.symbolic();
        let mut cols: Vec<Vec<usize>> = vec![Vec::new(); nn];
        for c in 0..n {
            for &r in &sym.row_idx()[sym.col_ptr()[c]..sym.col_ptr()[c + 1]] {
                let (a, b) = (node_of[free[r] / 3], node_of[free[c] / 3]);
                cols[b.min(a)].push(a.max(b));
            }
        }
        let mut ptr = vec![0usize];
        let mut idx = Vec::new();
        for col in &mut cols {
            col.sort_unstable();
            col.dedup();
            idx.extend_from_slice(col);
            ptr.push(idx.len());
        }
        let nnz = idx.len();
        let g = faer::sparse::SymbolicSparseColMat::new_checked(nn, nn, ptr, None, idx);
        let mut p = vec![0usize; nn];
        let mut pi = vec![0usize; nn];
        let mut mem = MemBuffer::new(faer::sparse::linalg::amd::order_scratch::<usize>(nn, nnz));
        faer::sparse::linalg::amd::order(&mut p, &mut pi, g.as_ref(), Default::default(), MemStack::new(&mut mem))
            .unwrap();
        // DOFs of each node, in node order.
        let mut dofs_of: Vec<Vec<usize>> = vec![Vec::new(); nn];
        for (i, &d) in free.iter().enumerate() {
            dofs_of[node_of[d / 3]].push(i);
        }
        let fwd: Vec<usize> = p.iter().flat_map(|&k| dofs_of[k].iter().copied()).collect();
        let mut inv = vec![0usize; n];
        for (i, &f) in fwd.iter().enumerate() {
            inv[f] = i;
        }
        (fwd, inv)
    };
    let identity_fwd: Vec<usize> = (0..n).collect();
    type Relax<'a> = Option<&'a [(usize, f64)]>;
    let relax_variants: [(&str, Relax); 4] = [
        ("default relax", None),
        ("no relax", Some(&[])),
        ("relax more", Some(&[(8, 1.0), (32, 0.8), (96, 0.2), (usize::MAX, 0.1)])),
        ("relax much more", Some(&[(16, 1.0), (64, 0.8), (192, 0.4), (usize::MAX, 0.2)])),
    ];
    for order_name in ["amd", "node amd", "identity"] {
        for (rname, relax) in relax_variants {
            let ordering = match order_name {
                "amd" => SymmetricOrdering::Amd,
                "node amd" => {
                    SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(&node_perm.0, &node_perm.1, n))
                }
                _ => SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(&identity_fwd, &identity_fwd, n)),
            };
            let mut sp = faer::sparse::linalg::SymbolicSupernodalParams::default();
            if let Some(r) = relax {
                sp.relax = Some(r);
            }
            let params = CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                supernodal_params: sp,
                ..Default::default()
            };
            let s = factorize_symbolic_cholesky(h.symbolic(), Side::Lower, ordering, params).unwrap();
            let mut lv = vec![0.0f64; s.len_val()];
            let mut mem = MemBuffer::new(
                s.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                    .or(s.solve_in_place_scratch::<f64>(1, Par::Seq)),
            );
            let mut rhs = faer::Mat::<f64>::from_fn(n, 1, |i, _| i as f64);
            let mut times = Vec::new();
            for _ in 0..5 {
                let t = Instant::now();
                for _ in 0..reps / 5 {
                    let llt = s
                        .factorize_numeric_llt(
                            &mut lv,
                            h.as_ref(),
                            Side::Lower,
                            Default::default(),
                            Par::Seq,
                            MemStack::new(&mut mem),
                            Default::default(),
                        )
                        .unwrap();
                    llt.solve_in_place_with_conj(Conj::No, rhs.as_mut(), Par::Seq, MemStack::new(&mut mem));
                }
                times.push(t.elapsed() / (reps / 5));
            }
            times.sort();
            println!("{order_name}, {rname}: factor+solve median {:?}, L nnz {}", times[2], s.len_val());
        }
    }
}
