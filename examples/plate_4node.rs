//! The seed's 4-node plate (Discrete Elastic Plates, Algorithm 1): nodes 1-3 fixed, node 4
//! hangs under gravity; implicit Euler with dt = 0.01 s for 5 s and the seed's convergence
//! test `sum |f| < k_b / 0.01 m x 1e-3`. Prints the free node at t = 0.1, 1 and 5 s, the
//! Newton iterations, and the static equilibrium.
//!
//! Run: `cargo run --release --example plate_4node`

use lamina::energy::TermSpec;
use lamina::model::{MassSpec, Material, Model};
use lamina::solve::NewtonSettings;
use lamina::time::{StaticSettings, StaticSolver, StepSettings, Stepper};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mesh = lamina::mesh::generate::four_node();
    let material = Material { youngs_modulus: 1e7, thickness: 1e-3 };
    let model = Model::builder(mesh, material)
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .mass(MassSpec::Total(0.01))
        .gravity([0.0, 0.0, -9.81])
        .fix_nodes([0, 1, 2])
        .build()?;
    let tol = material.hinge_stiffness() / 0.01 * 1e-3;
    let settings = StepSettings { dt: 0.01, end_time: 5.0, newton: NewtonSettings::seed(tol), ..Default::default() };
    let mut stepper = Stepper::new(&model, settings)?;
    let mut state = model.initial_state();
    let mut iterations = Vec::new();
    println!("seed tolerance sum|f| < {tol:.6e} N");
    let report = stepper.run(&model, &mut state, settings.steps(), |s, stats| {
        iterations.push(stats.newton.iterations);
        if [10, 100, 500].contains(&s.step) {
            let p = s.position(3);
            println!("t = {:4.2} s: node 4 = ({:.9e}, {:.9e}, {:.9e}) m", s.time, p.x, p.y, p.z);
        }
    })?;
    println!(
        "steps {}, Newton iterations per step: first {:?}, max {}, total {}",
        report.steps,
        &iterations[..5],
        report.max_iterations,
        report.iterations
    );
    let mut q = model.initial_positions().to_vec();
    let st = StaticSolver::new(&model, StaticSettings::default())?.solve(&model, &mut q)?;
    println!(
        "static equilibrium: node 4 = ({:.9e}, {:.9e}, {:.9e}) m in {} iterations",
        q[9],
        q[10],
        q[11],
        st.iterations()
    );
    Ok(())
}
