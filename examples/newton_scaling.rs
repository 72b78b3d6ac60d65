//! Time per Newton iteration against the number of DOFs, on the square plates of
//! `benches/assembly.rs` (n x n nodes, union-jack triangles, 0.1 m side, h = 1 mm, Y = 1 MPa,
//! clamped along x = 0, gravity, one implicit-Euler step of dt = 1 ms from rest).
//!
//! For each size and backend: one warm-up step (it includes the symbolic analysis), then
//! `LAMINA_STEPS` measured steps (default 1); prints the Newton iterations, the time per
//! iteration split into assembly (energy, gradient, Hessian, line-search merits),
//! factorization and triangular solves, the share of assembly, and finally the least-squares
//! slope of log(time per iteration) against log(free DOFs) (the growth exponent).
//!
//! `LAMINA_SIZES=10,50,100,200` (default) and `LAMINA_BACKENDS=analytic,ad` choose the runs.
//! `LAMINA_PARALLEL=1` assembles (and factorizes a split band) on all cores.
//! `LAMINA_VERBOSE=1` also prints the Hessian's stored entries. Peak memory of one size:
//! `/usr/bin/time -v` around `LAMINA_SIZES=200`.
//!
//! Run: `cargo run --release --example newton_scaling`

use lamina::energy::Backend;
use lamina::energy::TermSpec;
use lamina::mesh::generate::{Diagonal, rectangle};
use lamina::model::{MassSpec, Material, Model};
use lamina::time::{StepSettings, Stepper};

fn env_list(name: &str, default: &str) -> Vec<String> {
    std::env::var(name).unwrap_or_else(|_| default.to_string()).split(',').map(|v| v.trim().to_string()).collect()
}

fn plate(n: usize, backend: Backend) -> Result<Model, Box<dyn std::error::Error>> {
    let mesh = rectangle(n, n, 0.1, 0.1, Diagonal::UnionJack)?;
    let fixed: Vec<usize> = (0..n).map(|j| j * n).collect();
    let mut model = Model::builder(mesh, Material { youngs_modulus: 1e6, thickness: 1e-3 })
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes(fixed)
        .build()?;
    for name in ["stretch", "bend"] {
        model.set_backend(name, backend)?;
    }
    Ok(model)
}

/// Least-squares slope of `y` against `x`.
fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    sxy / sxx
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let sizes: Vec<usize> = env_list("LAMINA_SIZES", "10,50,100,200").iter().filter_map(|s| s.parse().ok()).collect();
    let steps: usize = std::env::var("LAMINA_STEPS").ok().and_then(|v| v.parse().ok()).unwrap_or(1).max(1);
    println!(
        "| backend | n (free DOF) | Newton its | ms / iteration | assembly ms | factorization ms | solve ms | assembly share |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for name in env_list("LAMINA_BACKENDS", "analytic,ad") {
        let backend = match name.as_str() {
            "ad" => Backend::Ad,
            "analytic" => Backend::Analytic,
            other => return Err(format!("LAMINA_BACKENDS: unknown backend {other}").into()),
        };
        let (mut log_dof, mut log_t) = (Vec::new(), Vec::new());
        for &n in &sizes {
            let model = plate(n, backend)?;
            let parallel = std::env::var("LAMINA_PARALLEL").as_deref() == Ok("1");
            let settings = StepSettings {
                dt: 1e-3,
                parallel: lamina::parallel::Parallelism { assembly: parallel, factorization: parallel },
                ..Default::default()
            };
            let mut stepper = Stepper::new(&model, settings)?;
            let mut state = model.initial_state();
            stepper.step(&model, &mut state)?;
            let r = stepper.run(&model, &mut state, steps, |_, _| {})?;
            let its = r.iterations.max(1) as f64;
            let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3 / its;
            let (a, f, s) = (ms(r.time_assembly), ms(r.time_factorization), ms(r.time_solve));
            let per = r.wall.as_secs_f64() * 1e3 / its;
            let dof = stepper.assembler().n_free();
            if std::env::var("LAMINA_VERBOSE").is_ok() {
                eprintln!("n = {n}: Hessian {} stored entries (lower triangle)", stepper.assembler().nnz());
            }
            println!(
                "| {name} | {n} ({dof}) | {} | {per:.3} | {a:.3} | {f:.3} | {s:.3} | {:.0} % |",
                r.iterations,
                100.0 * a / per
            );
            log_dof.push((dof as f64).ln());
            log_t.push(per.ln());
        }
        if sizes.len() >= 2 {
            println!(
                "{name}: growth exponent (slope of log time per iteration vs log DOF) {:.2}",
                slope(&log_dof, &log_t)
            );
            if sizes.len() >= 3 {
                let k = sizes.len() - 2;
                println!("{name}: exponent over the two largest sizes {:.2}", slope(&log_dof[k..], &log_t[k..]));
            }
        }
    }
    Ok(())
}
