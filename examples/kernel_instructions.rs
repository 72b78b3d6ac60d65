//! Evaluates 10 000 hinge kernels with one driver, for instruction counting under callgrind
//! (repeatable on a shared machine, unlike wall time):
//!
//! `valgrind --tool=callgrind ./target/release/examples/kernel_instructions tape` (or `forward`,
//! `analytic`). Measured: analytic 21.3e6, tape 114.8e6, forward duals 198e6 instructions in total.

use lamina::diff::{Stencil, forward as ad, tape};
use lamina::energy::hinge::*;
use nalgebra::SVector;
use std::hint::black_box;
fn main() {
    let which = std::env::args().nth(1).unwrap_or_default();
    let x = SVector::<f64, 12>::from([0.0, 0.0, 0.0, 0.01, 0.001, 0.0, 0.005, 0.01, 0.002, 0.004, -0.01, 0.003]);
    let r = HingeRest { angle: 0.1, stiffness: 1e-3 };
    let mut s = 0.0;
    for i in 0..10000 {
        let mut y = x;
        y[5] += i as f64 * 1e-12;
        let d = match which.as_str() {
            "tape" => tape::derivs::<Hinge, 12>(&Hinge, black_box(&y), &r),
            "forward" => ad::derivs::<Hinge, 12>(&Hinge, black_box(&y), &r),
            _ => Hinge.analytic(black_box(&y), &r).unwrap(),
        };
        s += d.hess[(3, 4)];
    }
    println!("{s}");
}
