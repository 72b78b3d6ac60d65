//! Sphere and box obstacles hold the sheet's triangles, not only its nodes (issue 22
//! item 1): a feature smaller than a mesh cell used to pass between the nodes. Every
//! accepted state is checked with geometry written independently of lamina's contact code:
//! the exact closest point of each triangle to a sphere's centre, and for a box the exact
//! segment-triangle predicates (`lamina::testing`, orientation signs evaluated exactly)
//! of the box's edges against the sheet's triangles and the sheet's edges against the
//! box's faces, plus no node inside.

mod common;
use common::{V, sheet, triangle_distance};
use lamina::energy::TermSpec;
use lamina::model::{MassSpec, Material, Model, State};
use lamina::time::{StepSettings, Stepper};

const RHO: f64 = 1000.0; // kg/m^3
const G: f64 = 9.81; // m/s^2

/// A free 10 cm sheet (11 x 11 nodes: 1 cm cells, Y = 1e5 Pa, thickness `h`) at height `z`
/// under gravity with `obstacle`.
fn falling_sheet(h: f64, z: f64, obstacle: &str) -> Model {
    let spec: TermSpec = toml::from_str(&format!("kind = \"obstacle\"\n{obstacle}")).unwrap();
    Model::builder(sheet(11, 0.1, z), Material::new(1e5, h))
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .term(spec)
        .mass(MassSpec::Density(RHO))
        .gravity([0.0, 0.0, -G])
        .build()
        .unwrap()
}

/// Runs `steps` steps of 2 ms with damping 10 1/s, `check` on every accepted state.
fn run(model: &Model, steps: usize, mut check: impl FnMut(&State)) -> State {
    let settings = StepSettings { dt: 2e-3, damping: 10.0, ..Default::default() };
    let mut stepper = Stepper::new(model, settings).unwrap();
    let mut st = model.initial_state();
    stepper.run(model, &mut st, steps, |s, _| check(s)).unwrap();
    st
}

/// The reproduction: a sheet released 2 mm above a sphere of radius 3 mm whose
/// centre is inside a cell (at (3.3, 6.6) mm: within one triangle, 3+ mm from every node)
/// fell straight through it (a node ended at z = -6.9 cm). Now over 0.2 s no triangle
/// ever comes within R + h/2 of the centre, and the sheet did land on the sphere (its
/// smallest gap fell below 1 mm: the barrier held it).
#[test]
fn a_sheet_does_not_fall_through_a_sphere_smaller_than_a_cell() {
    let (h, r) = (1e-3, 3e-3);
    let c = V::new(3.3e-3, 6.6e-3, 0.0);
    let m = falling_sheet(
        h,
        r + 0.5 * h + 2e-3,
        &format!("shape = {{ kind = \"sphere\", center = [{}, {}, 0.0], radius = {r} }}", c.x, c.y),
    );
    let triangles = m.mesh().triangles.clone();
    let mut smallest = f64::INFINITY;
    run(&m, 100, |s| {
        let gap = triangle_distance(&s.q, &triangles, c) - r - 0.5 * h;
        assert!(gap > -1e-12, "t = {} s: a triangle {gap} m inside the sphere (with h/2)", s.time);
        smallest = smallest.min(gap);
    });
    println!("smallest triangle gap {smallest} m");
    assert!(smallest > 0.0 && smallest < 1e-3, "the sheet landed on the sphere: smallest gap {smallest} m");
}

/// True if the closed segment `p q` meets the axis-aligned box's surface or the segment
/// is inside it: checked by the 12 triangles of the box's faces (exact predicates).
fn box_triangles(min: V, max: V) -> Vec<[V; 3]> {
    let corner = |k: usize| {
        V::new(
            if k & 1 == 0 { min.x } else { max.x },
            if k & 2 == 0 { min.y } else { max.y },
            if k & 4 == 0 { min.z } else { max.z },
        )
    };
    let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    quads.iter().flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]).map(|t: [usize; 3]| t.map(corner)).collect()
}

/// The number of sheet-box crossings at `q`: box edges through sheet triangles, sheet
/// edges through box faces, sheet nodes strictly inside.
fn box_crossings(q: &[f64], triangles: &[[usize; 3]], min: V, max: V) -> usize {
    let x = |n: usize| V::new(q[3 * n], q[3 * n + 1], q[3 * n + 2]);
    let faces = box_triangles(min, max);
    let mut n = 0;
    for t in triangles {
        let p = t.map(x);
        for f in &faces {
            for k in 0..3 {
                if lamina::testing::segment_meets_triangle(&f[k], &f[(k + 1) % 3], [&p[0], &p[1], &p[2]]) {
                    n += 1;
                }
                if lamina::testing::segment_meets_triangle(&p[k], &p[(k + 1) % 3], [&f[0], &f[1], &f[2]]) {
                    n += 1;
                }
            }
        }
    }
    for p in q.chunks(3) {
        if (0..3).all(|c| p[c] > min[c] && p[c] < max[c]) {
            n += 1;
        }
    }
    n
}

/// The reproduction: a sheet released 2 mm above a 2 x 2 mm post (5 cm tall, top at
/// z = 0) standing inside a cell fell straight through it. Now over 0.2 s the sheet's
/// mid-surface never meets the post (0 crossings by the exact test at every accepted state)
/// and the post holds it: its mean height ends above -5 cm (free fall: -19.6 cm).
#[test]
fn a_sheet_does_not_fall_through_a_post_thinner_than_a_cell() {
    let h = 1e-3;
    let (min, max) = (V::new(2.0e-3, 4.0e-3, -0.05), V::new(4.0e-3, 6.0e-3, 0.0));
    let m = falling_sheet(
        h,
        0.5 * h + 2e-3,
        &format!(
            "shape = {{ kind = \"box\", min = [{}, {}, {}], max = [{}, {}, {}] }}",
            min.x, min.y, min.z, max.x, max.y, max.z
        ),
    );
    let triangles = m.mesh().triangles.clone();
    let mut worst = 0;
    let end = run(&m, 100, |s| {
        let n = box_crossings(&s.q, &triangles, min, max);
        worst = worst.max(n);
        assert_eq!(n, 0, "t = {} s: the sheet crosses the post", s.time);
    });
    // Free fall for 0.2 s would take the sheet 0.196 m down; held by the post, it tents over it.
    let mean_z = end.q.chunks(3).map(|p| p[2]).sum::<f64>() / end.q.len() as f64 * 3.0;
    let lowest = end.q.chunks(3).map(|p| p[2]).fold(f64::INFINITY, f64::min);
    println!("crossings {worst}, mean z {mean_z} m, lowest node z {lowest} m");
    assert!(mean_z > -0.05, "the sheet is held by the post: mean z {mean_z} m");
}

/// A start with a triangle through the sphere (the sphere of radius 3 mm inside a cell, the
/// sheet lowered to the sphere's centre: every node outside, the triangle above the centre
/// cut through) is refused by `Stepper::run` before any step, naming the term and the sheet
/// triangle (the contact benchmark's draped start did this, and its first step failed after
/// 8 dt halvings as "energy not finite ... degenerate element?").
#[test]
fn a_start_with_a_triangle_through_the_sphere_is_refused_by_run() {
    let (h, r) = (1e-3, 3e-3);
    let m = falling_sheet(
        h,
        r + 0.5 * h + 2e-3,
        &format!("shape = {{ kind = \"sphere\", center = [3.3e-3, 6.6e-3, 0.0], radius = {r} }}"),
    );
    let mut st = m.initial_state();
    for z in st.q.iter_mut().skip(2).step_by(3) {
        *z = 0.0;
    }
    let mut stepper = Stepper::new(&m, StepSettings { dt: 2e-3, ..Default::default() }).unwrap();
    let e = stepper.run(&m, &mut st, 1, |_, _| {}).unwrap_err().to_string();
    println!("{e}");
    assert!(e.contains("the start at t = 0 s is not admissible") && e.contains("'obstacle'"), "{e}");
    assert!(e.contains("the sphere's center to sheet triangle"), "{e}");
}
