//! Self-contact (`self_contact` term): sheets never pass through each other.
//!
//! Every accepted state of every run here is checked for triangle-triangle intersections
//! (`intersections`: [`lamina::testing::mesh_self_intersections`], exact orientation
//! predicates, touching counts as intersecting, over every pair of triangles sharing no
//! node) and for a finite energy.

use lamina::energy::{ElasticTerm, TermSpec};
use lamina::mesh::TriMesh;
use lamina::mesh::generate::{self, Diagonal};
use lamina::model::{MassSpec, Material, Model};
use lamina::motion::{Motion, MotionKind};
use lamina::profile::Profile;
use lamina::time::{StaticSettings, StaticSolver, StepSettings, Stepper};

mod common;
use common::V;

/// The pairs of triangles sharing no node that intersect at `q` (exact predicates).
fn intersections(q: &[f64], triangles: &[[usize; 3]]) -> Vec<(usize, usize)> {
    lamina::testing::mesh_self_intersections(q, triangles)
}

/// A mesh of two `n x n`-node squares of side `a` (m), the second `gap` (m) above the
/// first; returns it and the node count of one square.
fn two_sheets(n: usize, a: f64, gap: f64) -> (TriMesh, usize) {
    let lower = generate::rectangle(n, n, a, a, Diagonal::Alternating).unwrap();
    let k = lower.n_nodes();
    let mut p = lower.positions.clone();
    p.extend(lower.positions.iter().map(|x| x + V::new(0.0, 0.0, gap)));
    let mut t = lower.triangles.clone();
    t.extend(lower.triangles.iter().map(|tri| tri.map(|v| v + k)));
    (TriMesh::new(p, t).unwrap(), k)
}

const D_HAT: f64 = 5e-4;

/// The self-contact term of the tests below that measure mid-surface heights against d_hat:
/// `offset = 0` (contact of the mid-surfaces, the behaviour before issue 22 item 7; the
/// default offset, the thickness, is tested in `tests/contact_starts.rs`), their gaps and
/// heights asserted in (0, d_hat) are the mid-surface distances.
fn mid_surface_contact() -> TermSpec {
    TermSpec::new("self_contact").param("d_hat", D_HAT).param("offset", 0.0)
}

fn model(mesh: TriMesh, fixed: impl IntoIterator<Item = usize>) -> Model {
    Model::builder(mesh, Material::new(1e6, 1e-3))
        .terms(&[TermSpec::new("stretch"), TermSpec::new("bend"), mid_surface_contact()])
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_dofs(fixed)
        .build()
        .unwrap()
}

/// The smallest distance (m) from the upper sheet's nodes to the lower sheet's plane z = 0
/// (the lower sheet is fixed and flat).
fn min_height(q: &[f64], k: usize) -> f64 {
    (k..2 * k).map(|n| q[3 * n + 2]).fold(f64::INFINITY, f64::min)
}

/// A sheet thrown at 3 m/s onto a fixed sheet 2 mm below it, in steps of 1 ms (3 mm per
/// step: a step without the CCD limit would pass straight through): at every accepted state
/// no two triangles intersect, the energy is finite and every upper node is above the lower
/// sheet; the sheet is stopped within d_hat of it (positive gap, below d_hat) and the step
/// limit was active.
#[test]
fn a_sheet_thrown_onto_another_never_passes_through() {
    let (mesh, k) = two_sheets(5, 0.02, 2e-3);
    let triangles = mesh.triangles.clone();
    let m = model(mesh, 0..3 * k);
    let mut state = m.initial_state();
    for n in k..2 * k {
        state.v[3 * n + 2] = -3.0;
    }
    let settings = StepSettings { dt: 1e-3, ..StepSettings::default() };
    let mut stepper = Stepper::new(&m, settings).unwrap();
    let mut limited = 0;
    let mut analyses = 0;
    for step in 0..20 {
        let stats = stepper.step(&m, &mut state).unwrap();
        limited += stats.newton.limited_steps;
        analyses += stats.newton.symbolic_analyses;
        let e = m.elastic_energy(&state.q);
        assert!(e.is_finite(), "step {step}: energy {e}");
        assert_eq!(intersections(&state.q, &triangles), vec![], "step {step}");
        let h = min_height(&state.q, k);
        assert!(h > 0.0, "step {step}: upper sheet at {h} m");
    }
    let h = min_height(&state.q, k);
    assert!(h > 0.0 && h < D_HAT, "final gap {h} m, d_hat {D_HAT} m");
    assert!(limited > 0, "the step limit never acted");
    let (updates, grown) = stepper.assembler().pattern_updates();
    eprintln!(
        "thrown sheet: final gap {h:.3e} m, {limited} limited updates, {analyses} symbolic analyses, \
         {updates} stencil-list changes of which {grown} grew the pattern"
    );
}

/// A sheet resting on a fixed sheet (statics, in-plane DOFs of the upper sheet fixed, start
/// 0.3 mm above, within d_hat = 0.5 mm): the self-contact forces on the upper sheet balance
/// its weight (sum within 1e-6 relative, Newton's tolerance) and the gap stays in (0, d_hat).
#[test]
fn a_resting_sheet_is_carried_by_contact_forces_equal_to_its_weight() {
    // Built 2 mm apart (the rest mesh must be free of contact), solved from 0.3 mm.
    let (mesh, k) = two_sheets(5, 0.02, 2e-3);
    let triangles = mesh.triangles.clone();
    let in_plane = (k..2 * k).flat_map(|n| [3 * n, 3 * n + 1]);
    let m = model(mesh, (0..3 * k).chain(in_plane));
    let mut q = m.initial_positions().to_vec();
    for n in k..2 * k {
        q[3 * n + 2] = 3e-4;
    }
    StaticSolver::new(&m, StaticSettings::default()).unwrap().solve(&m, &mut q).unwrap();
    assert_eq!(intersections(&q, &triangles), vec![]);
    let contact: &dyn ElasticTerm = m.terms().iter().find(|t| t.name() == "self_contact").map(|t| t.as_ref()).unwrap();
    let mut g = vec![0.0; q.len()];
    contact.add_gradient(&q, &mut g).unwrap();
    let lift: f64 = (k..2 * k).map(|n| -g[3 * n + 2]).sum();
    let weight: f64 = (k..2 * k).map(|n| m.masses()[n] * 9.81).sum();
    // rho h A g = 1000 * 1e-3 * 4e-4 * 9.81.
    assert!((weight - 3.924e-3).abs() < 1e-12, "{weight}");
    assert!((lift / weight - 1.0).abs() < 1e-6, "contact lift {lift} N vs weight {weight} N");
    let h = min_height(&q, k);
    assert!(h > 0.0 && h < D_HAT, "gap {h}");
    eprintln!("resting sheet: lift/weight - 1 = {:.2e}, gap {h:.3e} m", lift / weight - 1.0);
}

/// The fold strip of the two tests below: 0.1 m x 0.01 m, 21 x 3 nodes, h = 0.1 mm,
/// Y = 1 MPa, rho = 1000 kg/m^3, gravity, the left half (x <= 0.05 m) fixed. Returns the
/// model, its triangles and the nodes' rest x (m).
fn fold_strip() -> (Model, Vec<[usize; 3]>, Vec<f64>) {
    let mesh = generate::rectangle(21, 3, 0.1, 0.01, Diagonal::Alternating).unwrap();
    let triangles = mesh.triangles.clone();
    let x0: Vec<f64> = mesh.positions.iter().map(|p| p.x).collect();
    let fixed: Vec<usize> =
        (0..mesh.n_nodes()).filter(|&n| x0[n] <= 0.05 + 1e-12).flat_map(|n| [3 * n, 3 * n + 1, 3 * n + 2]).collect();
    // offset = 0: the tip height is asserted in (0, d_hat) (mid-surface contact).
    let m = Model::builder(mesh, Material::new(1e6, 1e-4))
        .terms(&[TermSpec::new("stretch"), TermSpec::new("bend"), mid_surface_contact()])
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_dofs(fixed)
        .build()
        .unwrap();
    (m, triangles, x0)
}

/// A strip (0.1 m x 0.01 m, 21 x 3 nodes, h = 0.1 mm, Y = 1 MPa) lies flat with its left half
/// fixed; its right half is flipped over the middle by an initial spin of 60 rad/s about the
/// y axis through x = 0.05 m (tip speed 3 m/s, 3 mm per 1 ms step against a 5 mm spacing)
/// and gravity: it folds onto the fixed half. At every accepted state no two triangles
/// intersect and the energy is finite; at the end the tip has passed over the fold line
/// (x < 0.05 m, measured 2.5e-3 m) and lies within d_hat above the fixed half, and every
/// free node over the fixed half stayed above it (z > 0, lowest measured 4.59e-4 m).
#[test]
fn a_strip_flipped_over_folds_onto_itself_without_crossing() {
    let (l, half) = (0.1, 0.05);
    let (m, triangles, x0) = fold_strip();
    let mut state = m.initial_state();
    let omega = 60.0;
    for (n, &x) in x0.iter().enumerate() {
        if x > half + 1e-12 {
            // v = omega e_y x (r - c), rotating +x towards +z: v_z = omega (x - c).
            state.v[3 * n + 2] = omega * (x - half);
        }
    }
    let tip = (0..x0.len()).find(|&n| (x0[n] - l).abs() < 1e-12).unwrap();
    let settings = StepSettings { dt: 1e-3, ..StepSettings::default() };
    let mut stepper = Stepper::new(&m, settings).unwrap();
    let (mut limited, mut min_gap) = (0, f64::INFINITY);
    for step in 0..120 {
        let stats = stepper.step(&m, &mut state).unwrap();
        limited += stats.newton.limited_steps;
        let e = m.elastic_energy(&state.q);
        assert!(e.is_finite(), "step {step}: energy {e}");
        assert_eq!(intersections(&state.q, &triangles), vec![], "step {step}");
        for (n, &x) in x0.iter().enumerate() {
            if x > half + 1e-12 && state.q[3 * n] < half - 1e-3 {
                min_gap = min_gap.min(state.q[3 * n + 2]);
            }
        }
    }
    let tip_x = state.q[3 * tip];
    let (updates, grown) = stepper.assembler().pattern_updates();
    eprintln!(
        "fold: tip at x = {tip_x:.4} m, z = {:.3e} m; smallest height of a folded node over the fixed half {min_gap:.3e} m; \
         {limited} limited updates, {updates} stencil-list changes, {grown} pattern growths",
        state.q[3 * tip + 2]
    );
    assert!(tip_x < half, "the strip did not fold: tip at x = {tip_x}");
    // The flap lies on the fixed half, within the barrier's range (measured 4.96e-4 m).
    let tip_z = state.q[3 * tip + 2];
    assert!(tip_z > 0.0 && tip_z < D_HAT, "tip height {tip_z}");
    assert!(min_gap > 0.0 && min_gap < f64::INFINITY, "{min_gap}");
}

/// Issue 22 item 3: the fold above under every dynamic scheme (a fresh model each: the
/// contact term's adaptive stiffness is state). Implicit midpoint guarded its midpoint
/// unknown only and finished the fold with crossings (4147 intersecting pairs in 65 frames,
/// exit 0); then, guarded, it failed at the landing (step 56: its contact force, taken at
/// the undamped midpoint, left an end state at a tiny gap: 6.5e8 N, and a total energy
/// about 11x the initial at step 55, kinetic 1.3e-5 J + stored 7.9e-4 J against 7.5e-5 J),
/// and Newmark (beta = 1/4) failed there too (kinetic energy 0.22 J at step 76, 3000x the
/// initial, no convergence at step 77). Now both hold contact forces constant over
/// the step at their end-state value (`src/time/scheme.rs`, *Contact*), which for a convex
/// barrier cannot add energy. Every scheme completes the 120 steps; every accepted state
/// has no intersecting triangle pair (the exact test) and finite energy, the collision
/// query shortened updates, and the total energy (kinetic + stored - work of gravity) never
/// exceeds its initial value by more than 5 % (measured 1.0020x for the midpoint, 1.00002x for Newmark: the midpoint and
/// trapezoidal rules conserve the energy of the smooth part to O(dt^2), the contact rule
/// only dissipates).
#[test]
fn the_fold_never_crosses_under_any_scheme() {
    use lamina::time::Scheme;
    let half = 0.05;
    for scheme in [Scheme::ImplicitEuler, Scheme::Bdf2, Scheme::ImplicitMidpoint, Scheme::NEWMARK] {
        let (m, triangles, x0) = fold_strip();
        let mut state = m.initial_state();
        for (n, &x) in x0.iter().enumerate() {
            if x > half + 1e-12 {
                state.v[3 * n + 2] = 60.0 * (x - half);
            }
        }
        let total = |s: &lamina::model::State| {
            let kinetic: f64 = s.v.iter().enumerate().map(|(d, v)| 0.5 * m.masses()[d / 3] * v * v).sum();
            kinetic + m.elastic_energy(&s.q) - m.external_work(&s.q)
        };
        let e0 = total(&state);
        let settings = StepSettings { dt: 1e-3, scheme, ..StepSettings::default() };
        let mut stepper = Stepper::new(&m, settings).unwrap();
        let (mut accepted, mut limited, mut highest) = (0, 0, 0.0f64);
        for step in 0..120 {
            let stats = stepper.step(&m, &mut state).unwrap_or_else(|e| panic!("{} step {step}: {e}", scheme.name()));
            limited += stats.newton.limited_steps;
            accepted += 1;
            let e = m.elastic_energy(&state.q);
            assert!(e.is_finite(), "{} step {step}: energy {e}", scheme.name());
            assert_eq!(intersections(&state.q, &triangles), vec![], "{} step {step}", scheme.name());
            highest = highest.max(total(&state) / e0);
        }
        eprintln!(
            "{}: {accepted} steps, {limited} limited updates, highest total energy {highest:.5} x the initial",
            scheme.name()
        );
        assert!(limited > 0, "{}: the collision query never acted", scheme.name());
        assert_eq!(accepted, 120, "{}", scheme.name());
        assert!(highest < 1.05, "{}: total energy {highest} x the initial", scheme.name());
    }
}

/// Two 5 x 5-node sheets 2 mm apart; the upper sheet's nodes `moved` are driven down by
/// 4 mm within the first 1 ms step (`[[boundary.move]]` translation, ramp over one step),
/// no gravity.
fn driven_sheets(moved: impl Fn(usize, usize) -> bool, lower_fixed: bool) -> (Model, Vec<[usize; 3]>, usize) {
    let (mesh, k) = two_sheets(5, 0.02, 2e-3);
    let triangles = mesh.triangles.clone();
    let nodes: Vec<usize> = (k..2 * k).filter(|&n| moved(n - k, k)).collect();
    let motion = Motion::new(
        &mesh,
        nodes,
        MotionKind::Translation(V::new(0.0, 0.0, -4e-3)),
        Profile::Ramp { start: 0.0, end: 1e-3, from: 0.0, to: 1.0 },
    );
    let fixed = if lower_fixed { 0..3 * k } else { 0..0 };
    let m = Model::builder(mesh, Material::new(1e6, 1e-3))
        .terms(&[TermSpec::new("stretch"), TermSpec::new("bend"), TermSpec::new("self_contact").param("d_hat", D_HAT)])
        .mass(MassSpec::Density(1000.0))
        .fix_dofs(fixed)
        .motion(motion)
        .build()
        .unwrap();
    (m, triangles, k)
}

/// Regression (issue 14): the prescribed displacement of a step is no Newton update, so
/// contact's CCD never saw it and a moved sheet jumped through a free one in one step (the
/// sheets' order swapped, no intersection left to see). Now the stepper checks the jump:
/// the step is split into sub-steps small enough for the barrier to push the free sheet
/// ahead. At every accepted state the moved sheet stays above the free one (a positive gap
/// between the lowest moved node and the highest free node, as both stay flat) and no
/// triangles intersect; the free sheet is carried at least 4 - 2 = 2 mm down.
#[test]
fn a_sheet_driven_onto_a_free_sheet_pushes_it_instead_of_passing_through() {
    let (m, triangles, k) = driven_sheets(|_, _| true, false);
    let mut state = m.initial_state();
    let mut stepper = Stepper::new(&m, StepSettings { dt: 1e-3, ..StepSettings::default() }).unwrap();
    let mut halvings = 0;
    for step in 0..4 {
        let stats = stepper.step(&m, &mut state).unwrap_or_else(|e| panic!("step {step}: {e}"));
        halvings += stats.dt_halvings;
        assert!(m.elastic_energy(&state.q).is_finite(), "step {step}");
        assert_eq!(intersections(&state.q, &triangles), vec![], "step {step}");
        let upper = (k..2 * k).map(|n| state.q[3 * n + 2]).fold(f64::INFINITY, f64::min);
        let lower = (0..k).map(|n| state.q[3 * n + 2]).fold(f64::NEG_INFINITY, f64::max);
        assert!(upper - lower > 0.0, "step {step}: moved sheet at z = {upper} m, free sheet at {lower} m");
        if step == 0 {
            assert!((upper + 2e-3).abs() < 1e-15, "the motion's end position: {upper}");
            assert!(lower < -2e-3, "carried down: {lower}");
        }
    }
    assert!(halvings > 0, "the first step should have been split");
    eprintln!("driven sheet: {halvings} dt halvings");
}

/// Regression (issue 14): a sheet whose rim is driven through a fixed sheet cannot be
/// stopped by the barrier (the moved DOFs are prescribed): the step fails, after the dt
/// halvings, with an error naming the motion, and the state is left unchanged.
#[test]
fn a_rim_driven_through_a_fixed_sheet_is_a_located_error() {
    let rim = |i: usize, k: usize| {
        let n = (k as f64).sqrt() as usize;
        let (x, y) = (i % n, i / n);
        x == 0 || y == 0 || x == n - 1 || y == n - 1
    };
    let (m, _, _) = driven_sheets(rim, true);
    let mut state = m.initial_state();
    let before = state.q.clone();
    let mut stepper = Stepper::new(&m, StepSettings { dt: 1e-3, ..StepSettings::default() }).unwrap();
    let e = stepper.step(&m, &mut state).unwrap_err().to_string();
    assert!(e.contains("prescribed motion boundary.move.0 (16 nodes"), "{e}");
    assert!(e.contains("would move its nodes into contact") && e.contains("after 8 dt halvings"), "{e}");
    assert!(e.contains("a slower motion"), "{e}");
    assert_eq!(state.q, before);
    eprintln!("rim driven through: {e}");
}

/// Issue 22 item 7: self-contact honours the thickness. Two 1 mm sheets (5 x 5 nodes, 2 cm,
/// the lower fixed) with the default offset (the thickness h: h/2 per side): the upper one,
/// dropped from its rest 2 mm above (mid-surface to mid-surface) under gravity (implicit
/// Euler, 150 steps of 1 ms), and, in statics (in-plane DOFs fixed), solved from 1.3 mm,
/// rests with its mid-surface at least h above the lower one's and less than h + d_hat:
/// the barrier is infinite at a gap (distance less h) <= 0 and 0 at a gap >= d_hat, so a
/// carried sheet's gap lies in (0, d_hat); the contact forces carry its weight (statics,
/// 1e-6 relative, Newton's tolerance); measured 1.498e-3 m (gap 0.498 mm: the default
/// stiffness carries the light sheet near d_hat). Before, the sheets' 1 mm thickness was
/// ignored (the issue: mid-surfaces 0.47 mm apart); `offset = 0` keeps that behaviour: the
/// drop ends with the mid-surfaces below d_hat = 0.5 mm apart (measured 4.97e-4 m).
#[test]
fn resting_sheets_stay_a_thickness_apart() {
    let h = 1e-3;
    let build = |offset: Option<f64>, fixed: &mut dyn Iterator<Item = usize>| {
        let (mesh, k) = two_sheets(5, 0.02, 2e-3);
        let mut contact = TermSpec::new("self_contact").param("d_hat", D_HAT);
        if let Some(o) = offset {
            contact = contact.param("offset", o);
        }
        let m = Model::builder(mesh, Material::new(1e6, h))
            .terms(&[TermSpec::new("stretch"), TermSpec::new("bend"), contact])
            .mass(MassSpec::Density(1000.0))
            .gravity([0.0, 0.0, -9.81])
            .fix_dofs(fixed.collect::<Vec<_>>())
            .build()
            .unwrap();
        (m, k)
    };
    let drop = |offset: Option<f64>| {
        let (m, k) = build(offset, &mut (0..75));
        let triangles = m.mesh().triangles.clone();
        let mut state = m.initial_state();
        let mut stepper = Stepper::new(&m, StepSettings { dt: 1e-3, ..StepSettings::default() }).unwrap();
        for step in 0..150 {
            stepper.step(&m, &mut state).unwrap_or_else(|e| panic!("step {step}: {e}"));
            assert_eq!(intersections(&state.q, &triangles), vec![], "step {step}");
        }
        let top = (k..2 * k).map(|n| state.q[3 * n + 2]).fold(f64::NEG_INFINITY, f64::max);
        let speed = (k..2 * k).map(|n| state.v[3 * n + 2].abs()).fold(0.0, f64::max);
        (min_height(&state.q, k), top, speed)
    };
    let (low, top, speed) = drop(None);
    eprintln!(
        "dropped 1 mm sheet, default offset: mid-surfaces {low:.4e} to {top:.4e} m apart, |v_z| <= {speed:.1e} m/s"
    );
    assert!(low > h && top < h + D_HAT, "mid-surface separation {low} to {top} m, h = {h} m");
    assert!(speed < 1e-3, "not at rest: {speed} m/s");
    let (low0, top0, _) = drop(Some(0.0));
    eprintln!("dropped 1 mm sheet, offset = 0: mid-surfaces {low0:.4e} to {top0:.4e} m apart");
    assert!(low0 > 0.0 && top0 < D_HAT, "offset 0: {low0} to {top0} m");

    let k = 25;
    let (m, _) = build(None, &mut (0..3 * k).chain((k..2 * k).flat_map(|n| [3 * n, 3 * n + 1])));
    let mut q = m.initial_positions().to_vec();
    for n in k..2 * k {
        q[3 * n + 2] = 1.3e-3;
    }
    StaticSolver::new(&m, StaticSettings::default()).unwrap().solve(&m, &mut q).unwrap();
    let contact = m.terms().iter().find(|t| t.name() == "self_contact").unwrap();
    let mut g = vec![0.0; q.len()];
    contact.add_gradient(&q, &mut g).unwrap();
    let lift: f64 = (k..2 * k).map(|n| -g[3 * n + 2]).sum();
    let weight: f64 = (k..2 * k).map(|n| m.masses()[n] * 9.81).sum();
    let sep = min_height(&q, k);
    eprintln!(
        "resting 1 mm sheet (statics): mid-surfaces {sep:.4e} m apart, lift/weight - 1 = {:.2e}",
        lift / weight - 1.0
    );
    assert!((lift / weight - 1.0).abs() < 1e-6, "lift {lift} N, weight {weight} N");
    assert!(sep > h && sep < h + D_HAT, "mid-surface separation {sep} m");
}

/// Issue 22 item 7 on a mesh finer than the thickness: two 11 x 11-node sheets of 5 mm
/// (edges 0.5 mm, diagonals 0.71 mm) with h = 1 mm, 3 mm apart, default offset (h) and
/// d_hat (0.1 x the mean edge). In one flat sheet, non-adjacent primitives are 0.35 - 0.5 mm
/// apart, less than the offset: those pairs are the sheet's own neighbours (along the sheet
/// at rest) and are left out, so the rest mesh is accepted (a gap <= 0 would be
/// refused otherwise). Across the two sheets nothing is left out: the upper sheet, dropped
/// (implicit Euler, 150 steps of 1 ms), rests with its mid-surface at least h and at most
/// h + d_hat above the lower one (the barrier's reach), without any crossing.
#[test]
fn a_sheet_finer_than_its_thickness_rests_a_thickness_above_another() {
    let h = 1e-3;
    let (mesh, k) = two_sheets(11, 0.005, 3e-3);
    let triangles = mesh.triangles.clone();
    let m = Model::builder(mesh, Material::new(1e6, h))
        .terms(&[TermSpec::new("stretch"), TermSpec::new("bend"), TermSpec::new("self_contact")])
        .mass(MassSpec::Density(1000.0))
        .gravity([0.0, 0.0, -9.81])
        .fix_dofs(0..3 * k)
        .build()
        .unwrap();
    let term = m.terms().iter().find(|t| t.name() == "self_contact").unwrap();
    // Independently (every pair): the flat lower sheet's closest non-adjacent point-triangle
    // pair is closer than h, so the model was built only because its neighbours are left out.
    let q0 = m.initial_positions();
    let v = |n: usize| V::new(q0[3 * n], q0[3 * n + 1], q0[3 * n + 2]);
    let closest = (0..k)
        .flat_map(|p| triangles[..triangles.len() / 2].iter().filter(move |t| !t.contains(&p)).map(move |t| (p, t)))
        .map(|(p, t)| lamina::contact::distance::point_triangle_squared(&v(p), [&v(t[0]), &v(t[1]), &v(t[2])]).sqrt())
        .fold(f64::INFINITY, f64::min);
    assert!(closest < 0.5 * h, "closest non-adjacent pair in one sheet {closest} m");
    let mut state = m.initial_state();
    // d_hat: 0.1 x the mean rest edge length (220 edges of 0.5 mm, 100 diagonals of 0.71 mm
    // per sheet: 5.647e-5 m).
    let edges = &m.topology().edges;
    let d_hat = 0.1 * edges.iter().map(|e| (v(e[0]) - v(e[1])).norm()).sum::<f64>() / edges.len() as f64;
    assert!((d_hat - 0.1 * (220.0 * 0.5e-3 + 100.0 * 0.5e-3 * 2f64.sqrt()) / 320.0).abs() < 1e-15, "{d_hat}");
    let mut stepper = Stepper::new(&m, StepSettings { dt: 1e-3, ..StepSettings::default() }).unwrap();
    for step in 0..150 {
        stepper.step(&m, &mut state).unwrap_or_else(|e| panic!("step {step}: {e}"));
        assert_eq!(intersections(&state.q, &triangles), vec![], "step {step}");
    }
    let (low, top) =
        (min_height(&state.q, k), (k..2 * k).map(|n| state.q[3 * n + 2]).fold(f64::NEG_INFINITY, f64::max));
    eprintln!(
        "fine sheets: {} candidate pairs, mid-surfaces {low:.5e} to {top:.5e} m apart (d_hat {d_hat:.3e} m)",
        term.len()
    );
    // Measured 1.05642e-3 m: the light sheet (2.5e-6 N per node) is carried near d_hat.
    assert!(low > h && top < h + d_hat, "mid-surface separation {low} to {top} m");
}
