use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::*;
use faer::{Conj, Par, Side};
use lamina::assembly::Assembler;
use lamina::model::{MassSpec, Material, Model};
use std::time::Instant;
fn main() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes/equilateral_mesh_40.txt");
    let mesh = lamina::io::read_mesh(&path).unwrap();
    let clamped: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x <= 0.01).collect();
    let model = Model::builder(mesh, Material { youngs_modulus: 2e8, thickness: 1e-3 })
        .stretch()
        .bend()
        .mass(MassSpec::Density(1200.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes(clamped)
        .build()
        .unwrap();
    let mut asm = Assembler::new(model.terms(), model.n_dofs(), model.free_mask());
    let q = model.initial_positions().to_vec();
    let mut g = vec![0.0; q.len()];
    asm.assemble(model.terms(), &q, &mut g).unwrap();
    let diag = asm.diagonal_slots().to_vec();
    let free = asm.free_dofs().to_vec();
    let m = model.masses().to_vec();
    {
        let v = asm.hessian_mut().val_mut();
        for (i, &s) in diag.iter().enumerate() {
            v[s] += m[free[i] / 3] / 1e-4;
        }
    }
    let h = asm.hessian().clone();
    let n = h.nrows();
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
}
