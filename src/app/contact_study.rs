//! The contact axis of the trade study: the barrier's activation distance `d_hat` and its
//! stiffness `kappa` against accuracy and wall time, on a propped cantilever.
//!
//! The cantilever strip of [`super::tradeoff`] (seed model, self-weight) sags by `delta_free`
//! at its tip; a rigid ground (kind `obstacle`, half-space) is placed so that the strip's lower
//! surface meets it when the tip has sagged by `delta_0 = delta_free / 2`. The exact contact
//! solution of the discrete model is then the strip with its tip nodes held at `-delta_0`
//! (for a uniform load and `delta_0 >= delta_free / 9` the tip is the lowest point of the
//! propped beam, so the contact is at the tip only): the reference is that constrained static
//! solve, and its tip reaction `R_ref` (the sum of the vertical reactions at the tip nodes).
//! Euler-Bernoulli gives `R = 3/8 w L (1 - delta_0 / delta_free) = 3/16 w L` for a linear beam.
//!
//! Each row solves the same strip with the ground as a barrier instead and reports the total
//! contact force against `R_ref`, the tip's height above the constrained position (the
//! barrier's equilibrium gap: the price of a smooth contact), Newton iterations and wall time.
//! The barrier is stiffer and thinner as `d_hat` shrinks or `kappa` grows: more accurate,
//! and (it is more nonlinear) more iterations.

use super::tradeoff::{CantileverStrip, DENSITY, GRAVITY, LENGTH, MATERIAL, TradeoffError, WIDTH};
use crate::contact::barrier::initial_stiffness;
use crate::energy::{ElasticTerm, TermSpec};
use crate::model::{MassSpec, Model};
use crate::solve::NewtonSettings;
use crate::time::{StaticSettings, StaticSolver};
use std::fmt::Write as _;
use std::time::Instant;

/// The strip's rows of triangles across in the study.
pub const ROWS: usize = 4;

/// The ground's contact sag over the free sag: `delta_0 / delta_free`.
pub const PROP_FRACTION: f64 = 0.5;

/// One row of the contact table.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactRow {
    /// The barrier's activation distance (m).
    pub d_hat: f64,
    /// The barrier stiffness over the default ([`initial_stiffness`] for statics).
    pub stiffness_factor: f64,
    /// The barrier stiffness (N/m).
    pub stiffness: f64,
    /// Total contact force over the constrained reference's tip reaction.
    pub force_ratio: f64,
    /// The tip's mean height above its constrained position `-delta_0` (m).
    pub tip_gap: f64,
    /// The smallest node gap to the ground (m).
    pub min_gap: f64,
    /// Newton iterations of the static solve.
    pub iterations: usize,
    /// Median wall time of the static solve (s).
    pub wall: f64,
    /// The solver's error, if it failed.
    pub failure: Option<String>,
}

/// The contact study's reference: the free and the propped (constrained) strip.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactReference {
    /// Free tip sag (m, positive down).
    pub delta_free: f64,
    /// The sag at which the strip meets the ground (m).
    pub delta_0: f64,
    /// The constrained strip's tip reaction (N, upward).
    pub reaction: f64,
    /// The strip's weight on its free length `w L` (N).
    pub weight: f64,
    /// The constrained solve's wall time (s).
    pub wall: f64,
}

fn newton() -> NewtonSettings {
    NewtonSettings { rtol: 1e-12, step_tol: 1e-14, max_iterations: 200, ..Default::default() }
}

/// A static solve from the model's initial positions: positions, Newton iterations, median
/// wall time of `repeats` solves.
fn solve(model: &Model, repeats: usize) -> Result<(Vec<f64>, usize, f64), String> {
    let mut walls = Vec::new();
    let mut out = None;
    for _ in 0..repeats.max(1) {
        let mut x = model.initial_positions().to_vec();
        let t0 = Instant::now();
        let r = StaticSolver::new(model, StaticSettings { newton: newton(), ..Default::default() })
            .and_then(|mut s| s.solve(model, &mut x))
            .map_err(|e| e.to_string())?;
        walls.push(t0.elapsed().as_secs_f64());
        out = Some((x, r.iterations()));
    }
    walls.sort_by(f64::total_cmp);
    let (x, it) = out.unwrap_or_default();
    Ok((x, it, walls[walls.len() / 2]))
}

fn builder(strip: &CantileverStrip, mesh: crate::mesh::TriMesh) -> crate::model::ModelBuilder {
    Model::builder(mesh, MATERIAL)
        .rest_positions(strip.mesh.positions.clone())
        .term(TermSpec::new("stretch"))
        .term(TermSpec::new("bend"))
        .mass(MassSpec::Density(DENSITY))
        .gravity([0.0, 0.0, -GRAVITY])
        .fix_nodes(strip.clamped.clone())
}

/// The free and the constrained strip.
pub fn reference(strip: &CantileverStrip) -> Result<ContactReference, TradeoffError> {
    let model = |mesh| builder(strip, mesh).build();
    let free = model(strip.mesh.clone()).map_err(TradeoffError::from)?;
    let (x, _, _) = solve(&free, 1).map_err(TradeoffError::Reference)?;
    let delta_free = -strip.tip_z(&x);
    let delta_0 = PROP_FRACTION * delta_free;
    let mut lowered = strip.mesh.clone();
    for &i in &strip.tip {
        lowered.positions[i].z = -delta_0;
    }
    let propped =
        builder(strip, lowered).fix_dofs(strip.tip.iter().map(|&i| 3 * i + 2)).build().map_err(TradeoffError::from)?;
    let (x, _, wall) = solve(&propped, 3).map_err(TradeoffError::Reference)?;
    let reactions = propped.reactions(&x).map_err(|e| TradeoffError::Reference(e.to_string()))?;
    let reaction = strip.tip.iter().map(|&i| reactions[3 * i + 2]).sum();
    let weight = DENSITY * MATERIAL.thickness * WIDTH * LENGTH * GRAVITY;
    Ok(ContactReference { delta_free, delta_0, reaction, weight, wall })
}

/// The propped strip with the ground as a barrier of `d_hat` (m) and stiffness `factor` times
/// the default.
fn barrier_row(
    strip: &CantileverStrip,
    r: &ContactReference,
    d_hat: f64,
    factor: f64,
    repeats: usize,
) -> Result<ContactRow, TradeoffError> {
    let free = builder(strip, strip.mesh.clone()).build()?;
    let mean_mass = free.masses().iter().sum::<f64>() / free.n_nodes() as f64;
    let stiffness = factor * initial_stiffness(d_hat, mean_mass, 0.0, MATERIAL.youngs_modulus * MATERIAL.thickness);
    let ground = -(r.delta_0 + 0.5 * MATERIAL.thickness);
    let spec: TermSpec = toml::from_str(&format!(
        "kind = \"obstacle\"\nd_hat = {d_hat:e}\nstiffness = {stiffness:e}\nadaptive_stiffness = false\n\
         shape = {{ kind = \"half_space\", point = [0.0, 0.0, {ground:e}], normal = [0.0, 0.0, 1.0] }}"
    ))
    .map_err(|e| TradeoffError::Reference(format!("contact study: the obstacle spec: {e}")))?;
    let model = builder(strip, strip.mesh.clone()).term(spec).build()?;
    let mut row = ContactRow {
        d_hat,
        stiffness_factor: factor,
        stiffness,
        force_ratio: f64::NAN,
        tip_gap: f64::NAN,
        min_gap: f64::NAN,
        iterations: 0,
        wall: f64::NAN,
        failure: None,
    };
    match solve(&model, repeats) {
        Ok((x, iterations, wall)) => {
            let obstacle: &dyn ElasticTerm =
                model.terms().iter().find(|t| t.name() == "obstacle").map(|t| t.as_ref()).expect("built");
            let mut grad = vec![0.0; x.len()];
            match obstacle.add_gradient(&x, &mut grad) {
                Ok(_) => {
                    let force: f64 = -grad.iter().skip(2).step_by(3).sum::<f64>();
                    row.force_ratio = force / r.reaction;
                }
                Err(node) => row.failure = Some(format!("infinite contact energy at node {node}")),
            }
            row.tip_gap = strip.tip_z(&x) + r.delta_0;
            row.min_gap = x.chunks(3).map(|p| p[2] - 0.5 * MATERIAL.thickness - ground).fold(f64::INFINITY, f64::min);
            (row.iterations, row.wall) = (iterations, wall);
        }
        Err(e) => row.failure = Some(e),
    }
    Ok(row)
}

/// The `(d_hat, stiffness factor)` grid (quick: four rows).
pub fn grid(quick: bool) -> Vec<(f64, f64)> {
    let d_hats: &[f64] = if quick { &[1e-4, 1e-5] } else { &[1e-4, 1e-5, 1e-6, 1e-7] };
    let factors: &[f64] = if quick { &[1e-4, 1.0] } else { &[1e-6, 1e-4, 1e-2, 1.0] };
    d_hats.iter().flat_map(|&d| factors.iter().map(move |&f| (d, f))).collect()
}

/// The contact table and its reference.
pub fn contact_table(quick: bool) -> Result<(ContactReference, Vec<ContactRow>), TradeoffError> {
    let strip = CantileverStrip::new(LENGTH, WIDTH, ROWS)?;
    let r = reference(&strip)?;
    let repeats = if quick { 1 } else { 3 };
    let rows =
        grid(quick).into_iter().map(|(d, f)| barrier_row(&strip, &r, d, f, repeats)).collect::<Result<Vec<_>, _>>()?;
    Ok((r, rows))
}

/// The markdown section of the contact table.
pub fn markdown((r, rows): &(ContactReference, Vec<ContactRow>), s: &mut String) {
    let _ = writeln!(s, "## 6. Contact: barrier distance and stiffness against accuracy and wall time\n");
    let _ = writeln!(
        s,
        "The strip ({ROWS} rows, seed model) under self-weight sags by delta_free = {:.4e} m at the tip; a rigid \
         ground (kind `obstacle`, half-space) meets its lower surface at delta_0 = delta_free/2. Reference: the \
         tip nodes held at -delta_0 (the exact contact of the discrete model; the propped beam's tip is its lowest \
         point), tip reaction R_ref = {:.6e} N = {:.4} w L (Euler-Bernoulli, linear: 3/16 = 0.1875), solved in \
         {:.2e} s. Each row replaces the constraint by the IPC barrier with `d_hat` and `stiffness` = factor x the \
         static default (kappa b''(d_hat/2) = Y h). `force / R_ref`: the total contact force; `tip gap`: the tip's \
         height above -delta_0 (the barrier's equilibrium gap). Static solve, tight tolerance, analytic kernels; \
         wall time: median of 3 solves.\n",
        r.delta_free,
        r.reaction,
        r.reaction / r.weight,
        r.wall
    );
    let _ = writeln!(
        s,
        "| d_hat (m) | stiffness (N/m) | factor | force / R_ref | force error | tip gap (m) | tip gap / d_hat | min gap (m) | Newton it | wall (s) |"
    );
    let _ = writeln!(s, "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for row in rows {
        match &row.failure {
            None => {
                let _ = writeln!(
                    s,
                    "| {:.0e} | {:.3e} | {} | {:.6} | {:.2e} | {:.3e} | {:.3} | {:.3e} | {} | {:.2e} |",
                    row.d_hat,
                    row.stiffness,
                    row.stiffness_factor,
                    row.force_ratio,
                    (row.force_ratio - 1.0).abs(),
                    row.tip_gap,
                    row.tip_gap / row.d_hat,
                    row.min_gap,
                    row.iterations,
                    row.wall
                );
            }
            Some(e) => {
                let e = e.split(", history [").next().unwrap_or(e).replace('|', "/");
                let _ = writeln!(
                    s,
                    "| {:.0e} | {:.3e} | {} | - | failed: {e} | - | - | - | - | - |",
                    row.d_hat, row.stiffness, row.stiffness_factor
                );
            }
        }
    }
    let _ = writeln!(
        s,
        "\nThe barrier holds the tip at a gap below d_hat whatever the stiffness, so the tip error is bounded by \
         d_hat. The load here is small against the default stiffness (factor 1), so the tip rests near the top of \
         the barrier (tip gap ~ d_hat); a softer barrier sits lower, a smaller fraction of d_hat, as long as it holds. \
         The contact force is the reaction of a support that is too high by the tip gap: for a linear beam its \
         error is tip gap / (delta_free - delta_0), which the rows follow. Accuracy is therefore set by d_hat (and \
         improved by a softer kappa), down to a floor of about 5e-6 of the reference at the smallest gaps; neither \
         costs much time here (3-26 Newton iterations, milliseconds).\n"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quick table: the reference reaction is Euler-Bernoulli's 3/16 w L to 3 % (the
    /// discrete strip's lumped masses and its 1.1 % sag are the difference); every barrier
    /// solve converges with every gap in (0, d_hat). A linear beam's tip reaction grows with
    /// the tip's height: `R / R_ref = 1 + tip gap / (delta_free - delta_0)`, which the barrier
    /// rows follow to 5 % of the excess (nodes next to the tip within d_hat share the force); so the force error is below `d_hat / (delta_free - delta_0)`.
    #[test]
    fn the_quick_contact_table_converges_to_the_constrained_solution() {
        let (r, rows) = contact_table(true).unwrap();
        assert!((r.reaction / r.weight / 0.1875 - 1.0).abs() < 0.03, "{r:?}");
        assert_eq!(rows.len(), 4);
        let span = r.delta_free - r.delta_0;
        for row in &rows {
            eprintln!("{row:?} predicted {}", 1.0 + row.tip_gap / span);
            assert!(row.failure.is_none(), "{row:?}");
            assert!(row.min_gap > 0.0 && row.min_gap < row.d_hat, "{row:?}");
            assert!(row.tip_gap > 0.0 && row.tip_gap < row.d_hat, "{row:?}");
            let excess = row.tip_gap / span;
            assert!((row.force_ratio - 1.0 - excess).abs() < 0.05 * excess + 1e-4, "{row:?}");
            assert!((row.force_ratio - 1.0).abs() < 1.05 * row.d_hat / span, "{row:?}");
        }
    }
}
