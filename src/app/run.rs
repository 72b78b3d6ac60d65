//! Running a loaded scene and writing its outputs: the loop behind `lamina run`, kept in the
//! library so that it is testable; the binary only adds the progress bar and Ctrl-C.
//!
//! Outputs in the output folder (every file written atomically, see [`crate::io`]):
//!
//! | file | content |
//! |---|---|
//! | `series.pvd`, `frames/frame_NNNNN.vtu` | mesh, point data `displacement` (m), `velocity` (m/s), cell data `<term>_energy_density` (J/m^2) per stored energy, and every term's output fields (contact: point `contact_force`, `friction_force` (N), cell `min_gap` (m)) |
//! | `obstacles/<name>.pvd`, `obstacles/<name>/frame_NNNNN.vtu` or `surface.vtu` | per obstacle term, its surface at each frame's time: a VTU per frame when it moves, one when static ([`crate::io::obstacles`]) |
//! | `trajectory.csv` | `step,t,node,x,y,z`: tracked nodes' positions (m), node ids 0-based |
//! | `energy.csv` | `step,t,<term>...,kinetic,gravity_potential,load_potential,total,newton_iterations,residual` (J, N), one `<term>` column per stored energy (dissipation potentials such as `viscous_damping` and `drag` have none: `total` then falls by the energy they dissipate); the last two are the step's Newton iterations and final residual, an empty field for a row without a Newton solve (step 0, the initial state) |
//! | `reactions.csv` | `step,t,group,fx,fy,fz`: support reactions (N) per boundary group and in total, see below |
//! | `summary.json` | version, scene, effective settings, counts, backends, statistics, wall times, final positions and reactions |
//! | `plot.png`, `final.png` | tracked displacement vs time; a shaded picture of the final shape and the obstacles |
//! | `steps.png` | sub-steps, rejected sub-steps and failed solves per step vs time (only when a step needed more than one sub-step) |
//! | `state.json` | the last state (positions, velocities, step, time) and what a continuation needs beyond it (the scheme's history, the dt-halving level, the adaptive contact stiffness; [`crate::io::state_file`]), for `initial.state` |
//! | `.lamina-outputs` | the manifest of the files above that this run wrote ([`crate::io::manifest`]): a later run into the folder removes those it does not rewrite, and nothing else |
//!
//! For a `static` run, step 0 is the initial state and step 1 the equilibrium, with
//! `t` = the load factor (0 and 1); step 1's Newton columns sum the iterations of all load
//! steps and give the last one's residual.
//!
//! Reactions ([`Model::reactions_at_load`]): the force (N) each support exerts **on the sheet**
//! (positive along +x, +y, +z; equal and opposite to the load on the support), `R = grad E(q) -
//! f_ext` at the fixed DOFs (their acceleration is zero), summed per group: one group per
//! `[[boundary.fix]]` selector (`boundary.fix.K`, the DOFs it fixes: its `axes` of the nodes it
//! picked), `boundary.fixed_nodes` and `boundary.fixed_dofs` when given, and `total` (every
//! fixed DOF once; a DOF named by several groups counts in each of them). A group's row has
//! the sums over its DOFs of each component (a selector fixing only z has fx = fy = 0). For
//! a `static` run the loads are scaled by the load factor (step 0: no load, zero reactions).
//! Each `[[boundary.move]]` (prescribed motion) is a group `boundary.move.K` of its nodes'
//! three DOFs: the force the motion's driver exerts on the sheet at the row's time (loads at
//! that time; its own nodes' inertia not included, see [`Model::reactions_at`]).
//!
//! Rows are written every `output.every` steps, and the last state is always written (the
//! last converged step of a failed or interrupted run too, on the grid or not), with that
//! step's own Newton counts. Frame `frame_NNNNN.vtu` is step `NNNNN * output.frame_every`
//! (the last state off that grid: the next number).
//!
//! A run continued from a state file (`initial.state`) starts at the saved step and time:
//! its rows, frames (numbers and times) and `state.json` are those the uninterrupted run
//! would write from there (its first row is the saved state; its first frame too, unless it
//! is off the frame grid: then it is the earlier run's last frame), in its own `series.pvd`.
//!
//! A failed step stops the run: everything written up to the last converged step stays valid,
//! the summary records `"status": "failed"` and the error, and [`run_scene`] returns
//! [`RunError::Solve`]. Setting the cancel flag stops after the current step with
//! `"interrupted": true`.

use crate::io::obstacles::{ObstacleSeries, planned_obstacle_files};
use crate::io::plot::{Series, length_unit, line_plot};
use crate::io::render::{RenderOptions, render_mesh};
use crate::io::state_file::{Resume, adaptive_memories};
use crate::io::table::{Cell, CsvTable};
use crate::io::vtu::{EnergyDensityMap, PvdSeries, term_fields, vtu_frame};
use crate::io::{IoError, manifest, write_atomic};
use crate::model::{Model, State};
use crate::scene::{IntegratorKind, LoadedScene, PlotComponent};
use crate::solve::NewtonReport;
use crate::time::{SolveError, StaticSolver, Stepper, format_time};
use serde::Serialize;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// A run that did not complete.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The output folder cannot be created or written at the start (bad `--out`).
    #[error("output folder {path}: {message}")]
    OutputDir {
        /// The folder.
        path: PathBuf,
        /// The operating system's explanation.
        message: String,
    },
    /// Invalid solver settings (found when the solver is set up).
    #[error("{0}")]
    Settings(SolveError),
    /// The solver failed (the message has the step, time and residual); outputs up to the
    /// last converged step are valid.
    #[error("solver failed after {step} completed steps (t = {} s), residual {residual:e} N: {source}", format_time(*time))]
    Solve {
        /// Steps completed before the failure (the failed step started at `time`).
        step: usize,
        /// Time at the start of the failed step (s).
        time: f64,
        /// Newton's last residual (N).
        residual: f64,
        /// The solver's error.
        source: SolveError,
    },
    /// Writing an output failed mid-run.
    #[error("{0}")]
    Output(#[from] IoError),
    /// The run was interrupted (cancel flag); outputs up to the last step are valid.
    #[error("interrupted after step {step} (t = {} s); outputs so far are valid; state.json holds the last state (continue with --set initial.state=...)", format_time(*time))]
    Interrupted {
        /// Completed steps.
        step: usize,
        /// Time reached (s).
        time: f64,
    },
}

impl RunError {
    /// Exit code of the CLI: 2 for bad input (a singular system included: a load that no
    /// support resists, [`crate::solve::NewtonFailure::SingularStep`]), 1 for solver or output failure, 130
    /// for an interrupt.
    pub fn exit_code(&self) -> i32 {
        match self {
            RunError::OutputDir { .. } | RunError::Settings(_) => 2,
            RunError::Solve { source, .. } if source.is_singular() => 2,
            RunError::Solve { .. } | RunError::Output(_) => 1,
            RunError::Interrupted { .. } => 130,
        }
    }
}

/// Progress of a run, reported after each step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Completed steps.
    pub step: usize,
    /// Planned steps.
    pub total: usize,
    /// Simulated time (s).
    pub time: f64,
    /// Newton iterations of the last step.
    pub newton_iterations: usize,
    /// Final residual of the last step (N).
    pub residual: f64,
}

/// Position (m) of one node.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NodePosition {
    /// Node id (0-based).
    pub node: usize,
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// The reaction force (N) of one group of fixed DOFs: the force the supports exert on the sheet.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroupReaction {
    /// `boundary.fix.K` (selector K, 0-based), `boundary.fixed_nodes`, `boundary.fixed_dofs`
    /// or `total`.
    pub group: String,
    /// Fixed DOFs in the group.
    pub dofs: usize,
    /// Sum of the x components (N).
    pub fx: f64,
    /// Sum of the y components (N).
    pub fy: f64,
    /// Sum of the z components (N).
    pub fz: f64,
}

/// Reactions of the last converged state in the summary (`final.reactions`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reactions {
    /// One entry per group, in the order of `reactions.csv` (`total` excluded).
    pub groups: Vec<GroupReaction>,
    /// Every fixed DOF once.
    pub total: GroupReaction,
}

/// The fixed DOFs of each reaction group of a scene (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct ReactionGroups {
    /// (group name, its fixed DOFs `3 i + c`, sorted), the total last.
    pub groups: Vec<(String, Vec<usize>)>,
}

impl ReactionGroups {
    /// The groups of `scene`: its selectors, `fixed_nodes`, `fixed_dofs` (when non-empty)
    /// and `total`.
    pub fn new(scene: &LoadedScene) -> Self {
        let spec = &scene.scene.boundary;
        let mut groups = Vec::new();
        for (k, nodes) in scene.selected.iter().enumerate() {
            let axes: Vec<usize> = match spec.fix.get(k).and_then(|f| f.axes.as_ref()) {
                Some(a) => a.iter().map(|a| a.index()).collect(),
                None => vec![0, 1, 2],
            };
            groups.push((
                format!("boundary.fix.{k}"),
                nodes.iter().flat_map(|&i| axes.iter().map(move |&c| 3 * i + c)).collect(),
            ));
        }
        if !spec.fixed_nodes.is_empty() {
            groups.push((
                "boundary.fixed_nodes".to_string(),
                spec.fixed_nodes.iter().flat_map(|&i| 3 * i..3 * i + 3).collect(),
            ));
        }
        if !spec.fixed_dofs.is_empty() {
            groups.push(("boundary.fixed_dofs".to_string(), spec.fixed_dofs.clone()));
        }
        for (k, m) in scene.model.motions().iter().enumerate() {
            groups.push((format!("boundary.move.{k}"), m.nodes.iter().flat_map(|&i| 3 * i..3 * i + 3).collect()));
        }
        let free = scene.model.free_mask();
        // Forces only: the position DOFs (a fixed edge rotation's reaction is a moment, N m).
        let n_pos = scene.model.dof_layout().n_position_dofs();
        groups.push(("total".to_string(), (0..n_pos).filter(|&d| !free[d]).collect()));
        for (_, d) in &mut groups {
            d.retain(|&d| d < n_pos);
            d.sort_unstable();
            d.dedup();
        }
        Self { groups }
    }

    /// Sum the reaction vector `r` (N, [`Model::n_dofs`] entries; the groups hold position
    /// DOFs only) over each group, the total last.
    pub fn sums(&self, r: &[f64]) -> Vec<GroupReaction> {
        self.groups
            .iter()
            .map(|(name, dofs)| {
                let mut f = [0.0; 3];
                for &d in dofs {
                    f[d % 3] += r.get(d).copied().unwrap_or(0.0);
                }
                GroupReaction { group: name.clone(), dofs: dofs.len(), fx: f[0], fy: f[1], fz: f[2] }
            })
            .collect()
    }

    /// The reactions (N) of `scene`'s model at `q` (m) with the loads at time `t` (s) scaled
    /// by `load_factor`, per group; `None` if they cannot be computed (non-finite gradient).
    pub fn evaluate(&self, model: &Model, q: &[f64], t: f64, load_factor: f64) -> Option<Reactions> {
        let r = model.reactions_at(q, t, load_factor).ok()?;
        let mut groups = self.sums(&r);
        let total = groups.pop()?;
        Some(Reactions { groups, total })
    }
}

/// The final state in the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FinalState {
    /// Completed steps.
    pub step: usize,
    /// Time (s) (load factor for static runs).
    pub t: f64,
    /// Tracked nodes' positions.
    pub tracked: Vec<NodePosition>,
    /// Largest displacement of any node (m).
    pub max_displacement: f64,
    /// Support reactions (N) per group and in total (`null` if the gradient is not finite).
    pub reactions: Option<Reactions>,
}

/// Model size in the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Counts {
    /// Nodes.
    pub nodes: usize,
    /// Triangles.
    pub triangles: usize,
    /// Edges.
    pub edges: usize,
    /// Hinges (interior edges).
    pub hinges: usize,
    /// DOFs (3 per node).
    pub dofs: usize,
    /// Free DOFs (the size of the linear system).
    pub free_dofs: usize,
    /// Fixed DOFs.
    pub fixed_dofs: usize,
    /// Stored non-zeros of the free Hessian (lower triangle).
    pub hessian_nonzeros: usize,
    /// Total mass (kg).
    pub total_mass: f64,
}

/// A term in the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TermInfo {
    /// Name (the energy.csv column and the VTU field `<name>_energy_density`).
    pub name: String,
    /// The registered kind (`null` for a term handed to the model already built).
    pub kind: Option<String>,
    /// Stencils.
    pub stencils: usize,
    /// Derivative backend.
    pub backend: String,
    /// Hessian mode (`exact`, `gauss_newton`).
    pub hessian: String,
    /// The kind's parameters with defaults filled in.
    pub params: serde_json::Value,
}

/// Wall times (s).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct WallTimes {
    /// The whole run.
    pub total: f64,
    /// Objective evaluations (energy, gradient, Hessian assembly).
    pub assembly: f64,
    /// Numeric factorizations.
    pub factorization: f64,
    /// Triangular solves.
    pub solve: f64,
    /// Writing outputs.
    pub output: f64,
}

/// Solver statistics.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Statistics {
    /// Planned steps.
    pub steps_planned: usize,
    /// Completed steps.
    pub steps: usize,
    /// Newton iterations in all.
    pub newton_iterations: usize,
    /// Largest count in one step.
    pub max_newton_iterations: usize,
    /// Line-search step halvings.
    pub line_search_cuts: usize,
    /// Newton updates longer than `newton.max_step` x the model size (along directions the
    /// system resists) cut to that length ([`NewtonReport::long_steps`]).
    pub long_steps: usize,
    /// Shifted refactorizations (indefinite Hessians).
    pub factorization_fallbacks: usize,
    /// Hessians re-assembled with PSD-projected stencil blocks after a failed factorization
    /// (`newton.indefinite = "project_then_shift"`).
    pub projection_fallbacks: usize,
    /// Steps (implicit Euler) or load steps (static) whose Newton solve was accepted only
    /// through the round-off floor of some residual row, not by the requested tolerance
    /// ([`NewtonReport::floor_decided`]).
    pub floor_decided: usize,
    /// dt halvings: failed sub-step solves retried at half the size.
    pub dt_halvings: u32,
    /// Implicit solves that made the steps (more than `steps` after dt halvings).
    pub substeps: usize,
    /// Sub-steps rejected by the error control (`stepper.adaptive`).
    pub rejected_substeps: u32,
    /// Static: load increments that failed and were halved (`static.max_load_cuts`).
    pub load_cuts: u32,
    /// Static: proximal relaxation steps (`static.relaxation`).
    pub relaxation_steps: usize,
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// lamina's version.
    pub lamina_version: &'static str,
    /// The scene file.
    pub scene: PathBuf,
    /// `--set` overrides.
    pub overrides: Vec<String>,
    /// `running`, `completed`, `interrupted` or `failed`.
    pub status: &'static str,
    /// True if stopped by Ctrl-C.
    pub interrupted: bool,
    /// The error of a failed run.
    pub error: Option<String>,
    /// The effective scene (after overrides).
    pub settings: serde_json::Value,
    /// The mesh file, if any.
    pub mesh_file: Option<PathBuf>,
    /// Triangles flipped for consistent orientation.
    pub flipped_triangles: usize,
    /// Model size.
    pub counts: Counts,
    /// Terms and backends.
    pub terms: Vec<TermInfo>,
    /// Solver statistics.
    pub statistics: Statistics,
    /// Wall times (s).
    pub wall_time_s: WallTimes,
    /// The last converged state.
    #[serde(rename = "final")]
    pub final_state: FinalState,
    /// Files written (relative to the output folder).
    pub outputs: Vec<String>,
}

/// Receives progress; the CLI draws a progress bar with it.
pub trait RunObserver {
    /// Called once before the first step.
    fn started(&mut self, _total_steps: usize) {}
    /// Called after every completed step.
    fn step(&mut self, _p: &Progress) {}
    /// Called once at the end (also on failure or interrupt).
    fn finished(&mut self) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl RunObserver for Silent {}

/// Model counts.
pub fn counts(model: &Model, hessian_nonzeros: usize) -> Counts {
    Counts {
        nodes: model.n_nodes(),
        triangles: model.mesh().triangles.len(),
        edges: model.topology().edges.len(),
        hinges: model.topology().hinges.len(),
        dofs: model.n_dofs(),
        free_dofs: model.n_free(),
        fixed_dofs: model.n_dofs() - model.n_free(),
        hessian_nonzeros,
        total_mass: model.masses().iter().sum(),
    }
}

/// The model's terms for reports.
pub fn term_infos(model: &Model) -> Vec<TermInfo> {
    model
        .terms()
        .iter()
        .zip(model.term_records())
        .map(|(t, r)| TermInfo {
            name: t.name().to_string(),
            kind: r.kind.clone(),
            stencils: t.len(),
            backend: t.backend().to_string(),
            hessian: t.hessian_mode().to_string(),
            params: r.params.clone(),
        })
        .collect()
}

/// The most points a plotted history keeps: past it, neighbouring points are merged in
/// pairs (the resolution halves), so a run's memory stays bounded by what it writes to disk
/// whatever its number of steps (a plot is some 2000 pixels wide).
const PLOT_POINTS: usize = 1 << 14;

/// A history for plots of at most [`PLOT_POINTS`] points (plus the latest): every
/// `stride`-th pushed point, pairs merged by `merge` when full.
struct PlotHistory<T> {
    kept: Vec<T>,
    /// The point pushed last, if not kept (so the plot ends at the run's last state).
    latest: Option<T>,
    stride: usize,
    pushed: usize,
    merge: fn(T, T) -> T,
}

impl<T: Clone> PlotHistory<T> {
    fn new(merge: fn(T, T) -> T) -> Self {
        Self { kept: Vec::new(), latest: None, stride: 1, pushed: 0, merge }
    }

    fn push(&mut self, p: T) {
        if self.pushed.is_multiple_of(self.stride) {
            if self.kept.len() == PLOT_POINTS {
                let old = std::mem::take(&mut self.kept);
                let mut it = old.into_iter();
                while let Some(a) = it.next() {
                    self.kept.push(match it.next() {
                        Some(b) => (self.merge)(a, b),
                        None => a,
                    });
                }
                self.stride *= 2;
            }
            self.kept.push(p);
            self.latest = None;
        } else {
            self.latest = Some(p);
        }
        self.pushed += 1;
    }

    fn iter(&self) -> impl Iterator<Item = &T> {
        self.kept.iter().chain(&self.latest)
    }
}

/// Writes the outputs of one run.
struct Outputs<'a> {
    scene: &'a LoadedScene,
    dir: PathBuf,
    density: EnergyDensityMap,
    pvd: Option<PvdSeries>,
    /// One series per obstacle term (written with the frames; drawn in final.png).
    obstacles: Vec<ObstacleSeries>,
    trajectory: Option<CsvTable>,
    energy: Option<CsvTable>,
    reactions: CsvTable,
    groups: ReactionGroups,
    /// Whether `t` is the static load factor (which scales the loads in the reactions).
    load_factor_is_t: bool,
    /// (t, displacement of each tracked node) per output step, or (t, max |u|) if none tracked.
    history: PlotHistory<(f64, Vec<[f64; 3]>)>,
    max_u_history: PlotHistory<(f64, f64)>,
    /// Per dynamic step: (end time s, sub-steps, rejected sub-steps, failed solves).
    step_history: PlotHistory<(f64, usize, u32, u32)>,
    /// Whether steps.png was written.
    steps_plot_written: bool,
    last_frame_step: Option<usize>,
    last_row_step: Option<usize>,
    /// (step, Newton iterations, final residual (N)) of the last step solved, so that a row
    /// written later for that step (the final state, off the output grid) has its counts.
    last_newton: Option<(usize, usize, f64)>,
    time: Duration,
    /// The files the output folder's manifest listed before this run.
    previous: BTreeSet<String>,
    /// Every file this run may write.
    planned: BTreeSet<String>,
    /// Whether plot.png and final.png were written.
    pictures_written: bool,
}

impl<'a> Outputs<'a> {
    fn new(scene: &'a LoadedScene) -> Result<Self, RunError> {
        let dir = scene.out_dir.clone();
        let out = &scene.scene.output;
        std::fs::create_dir_all(&dir).map_err(|e| RunError::OutputDir { path: dir.clone(), message: e.to_string() })?;
        // Outputs of an earlier run that this one will not rewrite go; nothing else does.
        let planned = planned_files(scene);
        let previous = manifest::begin(&dir, &planned)?;
        let model = &scene.model;
        let mut names: Vec<String> = vec!["step".into(), "t".into()];
        // Stored energies only: a dissipation potential (viscous_damping, drag) is a function
        // of the step, not of the state, and has no column.
        names.extend(model.terms().iter().filter(|t| !t.is_dissipative()).map(|t| t.name().to_string()));
        names.extend(
            ["kinetic", "gravity_potential", "load_potential", "total", "newton_iterations", "residual"]
                .map(String::from),
        );
        let header: Vec<&str> = names.iter().map(String::as_str).collect();
        Ok(Self {
            density: EnergyDensityMap::new(model.rest_mesh(), model.terms()),
            pvd: out.frames.then(|| PvdSeries::new(dir.join("series.pvd"))),
            obstacles: ObstacleSeries::for_terms(
                model.terms(),
                &crate::contact::surface::SheetExtent::of_positions(&model.rest_mesh().dofs()),
                &dir,
            ),
            trajectory: out
                .trajectory
                .then(|| CsvTable::new(dir.join("trajectory.csv"), &["step", "t", "node", "x", "y", "z"])),
            energy: out.energy.then(|| CsvTable::new(dir.join("energy.csv"), &header)),
            reactions: CsvTable::new(dir.join("reactions.csv"), &["step", "t", "group", "fx", "fy", "fz"]),
            groups: ReactionGroups::new(scene),
            load_factor_is_t: scene.scene.integrator.kind == IntegratorKind::Static,
            dir,
            scene,
            // Merged pairs keep the first point (a sample of the curve), the larger
            // displacement, and the larger counts (a spike stays visible).
            history: PlotHistory::new(|a, _| a),
            max_u_history: PlotHistory::new(|a, b| (a.0, a.1.max(b.1))),
            step_history: PlotHistory::new(|a, b| (a.0, a.1.max(b.1), a.2.max(b.2), a.3.max(b.3))),
            steps_plot_written: false,
            last_frame_step: None,
            last_row_step: None,
            last_newton: None,
            time: Duration::ZERO,
            previous,
            planned,
            pictures_written: false,
        })
    }

    /// The time (s) of the loads at `state` and their factor: `(t, 1)` for a dynamic run,
    /// `(static.time, load factor)` for a static one.
    fn load_time(&self, state: &State) -> (f64, f64) {
        if self.load_factor_is_t { (self.scene.scene.statics.time, state.time) } else { (state.time, 1.0) }
    }

    /// Record an output step; `row` forces the rows (trajectory, energy, reactions), `frame`
    /// a VTU frame. Frame files are numbered by step: `frame_NNNNN.vtu` is the state of step
    /// `NNNNN * output.frame_every`, and a state off that grid (only ever the last of a run:
    /// an end that is no multiple of `frame_every`, a failure, an interrupt) has the next
    /// number, so that a continued run's frames have the numbers the uninterrupted run's have.
    fn record(&mut self, state: &State, newton: Option<&NewtonReport>, row: bool, frame: bool) -> Result<(), IoError> {
        let t0 = Instant::now();
        let model = &self.scene.model;
        let out = &self.scene.scene.output;
        let q0 = model.initial_positions();
        if let Some(n) = newton {
            self.last_newton = Some((state.step, n.iterations, n.final_residual()));
        }
        if (state.step.is_multiple_of(out.every) || row) && self.last_row_step != Some(state.step) {
            self.last_row_step = Some(state.step);
            if let Some(tr) = &mut self.trajectory {
                for &i in &self.scene.track {
                    let p = state.position(i);
                    tr.push(&[state.step.into(), state.time.into(), i.into(), p.x.into(), p.y.into(), p.z.into()]);
                }
            }
            let (lt, lf) = self.load_time(state);
            if let Some(en) = &mut self.energy {
                let mut row: Vec<Cell> = vec![state.step.into(), state.time.into()];
                let mut elastic = 0.0;
                for t in model.terms().iter().filter(|t| !t.is_dissipative()) {
                    let e = t.stored_energy(&state.q);
                    elastic += e;
                    row.push(e.into());
                }
                let kinetic = model.kinetic_energy(&state.v);
                let sg = lf * model.loads().gravity_profile.as_ref().map_or(1.0, |p| p.value(lt));
                let g = model.loads().gravity.unwrap_or([0.0; 3]).map(|c| sg * c);
                let gravity: f64 = -(0..model.n_nodes())
                    .map(|i| {
                        model.masses()[i] * (0..3).map(|c| g[c] * (state.q[3 * i + c] - q0[3 * i + c])).sum::<f64>()
                    })
                    .sum::<f64>();
                let loads = -lf * model.external_work_at(&state.q, lt) - gravity;
                row.extend([kinetic, gravity, loads, elastic + kinetic + gravity + loads].map(Cell::from));
                // Empty fields, not 0, for a state reached without a Newton solve.
                match self.last_newton.filter(|n| n.0 == state.step) {
                    Some((_, iterations, residual)) => row.extend([Cell::from(iterations), Cell::from(residual)]),
                    None => row.extend([Cell::Empty, Cell::Empty]),
                }
                en.push(&row);
            }
            match self.groups.evaluate(model, &state.q, lt, lf) {
                Some(r) => {
                    for g in r.groups.iter().chain([&r.total]) {
                        self.reactions.push(&[
                            state.step.into(),
                            state.time.into(),
                            Cell::Text(&g.group),
                            g.fx.into(),
                            g.fy.into(),
                            g.fz.into(),
                        ]);
                    }
                }
                None => {
                    for (name, _) in &self.groups.groups {
                        self.reactions.push(&[state.step.into(), state.time.into(), Cell::Text(name)]);
                    }
                }
            }
            let u: Vec<[f64; 3]> =
                self.scene.track.iter().map(|&i| [0, 1, 2].map(|c| state.q[3 * i + c] - q0[3 * i + c])).collect();
            self.history.push((state.time, u));
            let max_u = max_displacement(&state.q[..3 * model.n_nodes()], q0);
            self.max_u_history.push((state.time, max_u));
        }
        let (obstacle_time, _) = self.load_time(state);
        if let Some(pvd) = &mut self.pvd
            && (state.step.is_multiple_of(out.frame_every) || frame)
            && self.last_frame_step != Some(state.step)
        {
            let fields: Vec<(String, Vec<f64>)> =
                self.density.field_names().into_iter().zip(self.density.densities(model.terms(), &state.q)).collect();
            let triangles = &model.mesh().triangles;
            let extra = term_fields(model.terms(), &state.q, triangles);
            let np = 3 * model.n_nodes();
            let text = vtu_frame(triangles, &q0[..np], &state.q[..np], &state.v[..np], &fields, &extra, out.vtu_format);
            let fe = out.frame_every;
            let number = state.step / fe + usize::from(!state.step.is_multiple_of(fe));
            pvd.add_frame_numbered(number, state.time, &text)?;
            // The obstacles where the solver has them at this state: at the loads' time.
            for o in &mut self.obstacles {
                o.add_frame(model.terms(), number, state.time, obstacle_time, out.vtu_format)?;
            }
            self.last_frame_step = Some(state.step);
        }
        self.time += t0.elapsed();
        Ok(())
    }

    fn flush(&mut self) -> Result<(), IoError> {
        let t0 = Instant::now();
        if let Some(t) = &mut self.trajectory {
            t.flush()?;
        }
        if let Some(e) = &mut self.energy {
            e.flush()?;
        }
        self.reactions.flush()?;
        self.time += t0.elapsed();
        Ok(())
    }

    fn pictures(&mut self, state: &State, time_label: &str, status: &str) -> Result<(), IoError> {
        let t0 = Instant::now();
        let scene = self.scene;
        let model = &scene.model;
        let track = &scene.track;
        let out = &scene.scene.output;
        let title = scene.title();
        let (series, ylabel) = if track.is_empty() {
            let m = self.max_u_history.iter().map(|p| p.1).fold(0.0, crate::solve::max_nan);
            let (f, unit) = length_unit(m);
            let s = Series {
                label: "max displacement".into(),
                points: self.max_u_history.iter().map(|&(t, u)| (t, u * f)).collect(),
            };
            (vec![s], format!("max displacement ({unit})"))
        } else {
            let component = plot_component(out.plot_component, self.history.iter());
            let value = |d: &[f64; 3]| match component {
                Some(c) => d[c],
                None => (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
            };
            let m = self
                .history
                .iter()
                .flat_map(|(_, u)| u.iter().map(|d| value(d).abs()))
                .fold(0.0, crate::solve::max_nan);
            let (f, unit) = length_unit(m);
            let series = track
                .iter()
                .enumerate()
                .map(|(k, node)| Series {
                    label: format!("node {node}"),
                    points: self.history.iter().map(|(t, u)| (*t, value(&u[k]) * f)).collect(),
                })
                .collect();
            let name = match component {
                Some(c) => format!("u_{}", ["x", "y", "z"][c]),
                None => "|u|".to_string(),
            };
            (series, format!("{name} ({unit})"))
        };
        let plot_title = run_title(&format!("{title}: tracked displacement"), status, state);
        line_plot(&series, &plot_title, time_label, &ylabel).save(&self.dir.join("plot.png"))?;
        let q0 = model.initial_positions();
        let u: Vec<f64> = (0..model.n_nodes())
            .map(|i| (0..3).map(|c| (state.q[3 * i + c] - q0[3 * i + c]).powi(2)).sum::<f64>().sqrt())
            .collect();
        let when = if time_label.starts_with('t') {
            format!("t = {} s, {} step{}", format_time(state.time), state.step, if state.step == 1 { "" } else { "s" })
        } else {
            format!("static equilibrium, load factor {}", state.time)
        };
        let caption = run_title(&format!("{title}: {when}"), status, state);
        let s = out.displacement_scale;
        let drawn: Vec<f64> =
            if s == 1.0 { state.q.clone() } else { state.q.iter().zip(q0).map(|(x, x0)| x0 + s * (x - x0)).collect() };
        let drawn = &drawn[..3 * model.n_nodes()];
        let subtitle = if s == 1.0 {
            String::new()
        } else {
            format!(
                "displacements drawn x {} (output.displacement_scale); colours: the true displacement",
                crate::io::fmt_real(s)
            )
        };
        // The obstacles where they are at the loads' time (not scaled).
        let (lt, _) = self.load_time(state);
        let placed: Vec<Vec<f64>> = self.obstacles.iter().map(|o| o.vertices_at(model.terms(), lt)).collect();
        let obstacles: Vec<(&[f64], &[[usize; 3]])> =
            placed.iter().zip(&self.obstacles).map(|(x, o)| (x.as_slice(), o.rest().triangles.as_slice())).collect();
        let opts = RenderOptions {
            title: &caption,
            node_values: Some((&u, "displacement")),
            markers: track,
            subtitle: &subtitle,
            obstacles: &obstacles,
        };
        render_mesh(&model.mesh().triangles, drawn, &opts).save(&self.dir.join("final.png"))?;
        self.pictures_written = true;
        if self.step_history.iter().any(|&(_, n, r, f)| n > 1 || r > 0 || f > 0) {
            let series = |label: &str, pick: fn(&(f64, usize, u32, u32)) -> f64| Series {
                label: label.into(),
                points: self.step_history.iter().map(|h| (h.0, pick(h))).collect(),
            };
            let series = [
                series("sub-steps taken", |h| h.1 as f64),
                series("rejected by the error control", |h| h.2 as f64),
                series("failed solves (dt halved)", |h| h.3 as f64),
            ];
            let plot_title = run_title(&format!("{title}: sub-steps per step"), status, state);
            line_plot(&series, &plot_title, time_label, "count per step").save(&self.dir.join("steps.png"))?;
            self.steps_plot_written = true;
        }
        self.time += t0.elapsed();
        Ok(())
    }

    /// The files this run wrote (relative to the output folder, `/`-separated).
    fn written(&self) -> BTreeSet<String> {
        let out = &self.scene.scene.output;
        let mut f: BTreeSet<String> = ["reactions.csv", "summary.json", "state.json"].map(String::from).into();
        if let Some(p) = &self.pvd {
            f.insert("series.pvd".into());
            f.extend(p.files().map(String::from));
        }
        for o in &self.obstacles {
            f.extend(o.files());
        }
        if out.trajectory {
            f.insert("trajectory.csv".into());
        }
        if out.energy {
            f.insert("energy.csv".into());
        }
        if self.pictures_written {
            f.extend(["plot.png", "final.png"].map(String::from));
        }
        if self.steps_plot_written {
            f.insert("steps.png".into());
        }
        f
    }

    /// Remove what the manifest listed and this run did not write, and list what it wrote.
    fn finish_manifest(&self) -> Result<(), IoError> {
        manifest::finish(&self.dir, &self.previous, &self.planned, &self.written())
    }

    fn files(&self) -> Vec<String> {
        let out = &self.scene.scene.output;
        let mut f = Vec::new();
        if let Some(p) = &self.pvd {
            f.push("series.pvd".into());
            f.push(format!("frames/ ({} frames)", p.len()));
        }
        for o in self.obstacles.iter().filter(|o| !o.is_empty()) {
            let what = if o.moving() { "moving: a VTU per frame" } else { "static: one surface" };
            f.push(format!("{} ({} entries, {what})", o.pvd_file(), o.len()));
        }
        if out.trajectory {
            f.push("trajectory.csv".into());
        }
        if out.energy {
            f.push("energy.csv".into());
        }
        f.push("reactions.csv".into());
        if out.plots {
            f.push("plot.png".into());
            f.push("final.png".into());
        }
        if self.steps_plot_written {
            f.push("steps.png".into());
        }
        f.push("state.json".into());
        f.push("summary.json".into());
        f
    }
}

/// The component index (0, 1, 2) `plot.png` shows for `choice`, `None` for the magnitude;
/// `auto`: the one with the largest excursion in `history` (x if all are zero).
fn plot_component<'h>(choice: PlotComponent, history: impl Iterator<Item = &'h (f64, Vec<[f64; 3]>)>) -> Option<usize> {
    match choice {
        PlotComponent::X => Some(0),
        PlotComponent::Y => Some(1),
        PlotComponent::Z => Some(2),
        PlotComponent::Magnitude => None,
        PlotComponent::Auto => {
            let mut best = (0usize, 0.0f64);
            for d in history.flat_map(|(_, u)| u) {
                for (c, x) in d.iter().enumerate() {
                    if x.abs() > best.1 {
                        best = (c, x.abs());
                    }
                }
            }
            Some(best.0)
        }
    }
}

/// A picture's title: `base`, and for a run that did not complete, what stopped it.
fn run_title(base: &str, status: &str, state: &State) -> String {
    match status {
        "failed" => format!("{base} - FAILED after step {}", state.step),
        "interrupted" => format!("{base} - INTERRUPTED after step {}", state.step),
        _ => base.to_string(),
    }
}

/// The path of frame `k` (relative to the output folder), as [`PvdSeries`] writes it.
fn frame_file(k: usize) -> String {
    format!("frames/frame_{k:05}.vtu")
}

/// Every file a run of `scene` may write: its outputs, and as many frames as a complete run
/// writes plus one (the last state of a failed run, off the frame grid).
fn planned_files(scene: &LoadedScene) -> BTreeSet<String> {
    let out = &scene.scene.output;
    let mut f: BTreeSet<String> = ["reactions.csv", "summary.json", "state.json"].map(String::from).into();
    if out.frames {
        f.insert("series.pvd".into());
        let frames = scene.steps.max(1) / out.frame_every.max(1) + 3;
        f.extend((0..frames).map(frame_file));
        f.extend(planned_obstacle_files(scene.model.terms(), frames));
    }
    if out.trajectory {
        f.insert("trajectory.csv".into());
    }
    if out.energy {
        f.insert("energy.csv".into());
    }
    if out.plots {
        f.extend(["plot.png", "final.png", "steps.png"].map(String::from));
    }
    f
}

fn max_displacement(q: &[f64], q0: &[f64]) -> f64 {
    q.chunks(3)
        .zip(q0.chunks(3))
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt())
        .fold(0.0, crate::solve::max_nan)
}

/// Run `scene`, writing its outputs into `scene.out_dir`; `cancel` stops the run after the
/// current step. Returns the summary (also written to `summary.json`).
pub fn run_scene(
    scene: &LoadedScene,
    cancel: &AtomicBool,
    observer: &mut dyn RunObserver,
) -> Result<Summary, RunError> {
    let t_start = Instant::now();
    let model = &scene.model;
    let mut out = Outputs::new(scene)?;
    let mut stats = Statistics { steps_planned: scene.steps, ..Default::default() };
    let mut wall = WallTimes::default();
    let mut state = scene.initial.clone();
    let mut failure: Option<RunError> = None;
    let mut interrupted = false;
    // What a run continued from the last state needs beyond it (dynamic runs).
    let mut resume = None;
    let absorb = |stats: &mut Statistics, wall: &mut WallTimes, n: &NewtonReport| {
        stats.newton_iterations += n.iterations;
        stats.max_newton_iterations = stats.max_newton_iterations.max(n.iterations);
        stats.line_search_cuts += n.line_search_cuts;
        stats.long_steps += n.long_steps;
        stats.factorization_fallbacks += n.factorization_fallbacks;
        stats.projection_fallbacks += n.projection_fallbacks;
        wall.assembly += n.time_assembly.as_secs_f64();
        wall.factorization += n.time_factorization.as_secs_f64();
        wall.solve += n.time_solve.as_secs_f64();
    };
    let time_label;
    let nnz;
    let summary_path = out.dir.join("summary.json");
    match scene.scene.integrator.kind {
        IntegratorKind::ImplicitEuler
        | IntegratorKind::Newmark
        | IntegratorKind::ImplicitMidpoint
        | IntegratorKind::Bdf2 => {
            time_label = "t (s)";
            let mut stepper = Stepper::new(model, scene.stepper).map_err(RunError::Settings)?;
            nnz = stepper.assembler().nnz();
            let summary = make_summary(scene, &out, &stats, &wall, &state, "running", None, nnz);
            write_summary(&summary_path, &summary)?;
            if let Some(r) = &scene.resume {
                stepper.resume(&state, &r.stepper).map_err(RunError::Settings)?;
            }
            // A continued run's start off the frame grid is the last frame of the run it
            // continues: no frame here (it would take the number of the next one).
            out.record(&state, None, true, false)?;
            out.flush()?;
            observer.started(scene.steps);
            for k in state.step..scene.steps {
                if cancel.load(Ordering::SeqCst) {
                    interrupted = true;
                    break;
                }
                match stepper.step(model, &mut state) {
                    Ok(s) => {
                        stats.steps += 1;
                        stats.dt_halvings += s.dt_halvings;
                        stats.substeps += s.substeps;
                        stats.rejected_substeps += s.rejected;
                        out.step_history.push((state.time, s.substeps, s.rejected, s.dt_halvings));
                        absorb(&mut stats, &mut wall, &s.newton);
                        stats.floor_decided += usize::from(s.newton.floor_decided);
                        let last = k + 1 == scene.steps;
                        out.record(&state, Some(&s.newton), last, last)?;
                        if state.step.is_multiple_of(scene.scene.output.frame_every) || last {
                            out.flush()?;
                        }
                        observer.step(&Progress {
                            step: state.step,
                            total: scene.steps,
                            time: state.time,
                            newton_iterations: s.newton.iterations,
                            residual: s.newton.final_residual(),
                        });
                    }
                    Err(e) => {
                        let residual = match &e {
                            SolveError::Step { source, .. } | SolveError::Static { source, .. } => source.residual,
                            _ => f64::NAN,
                        };
                        failure = Some(RunError::Solve { step: state.step, time: state.time, residual, source: e });
                        break;
                    }
                }
            }
            resume = Some(Resume { stepper: stepper.continuation(&state), adaptive: adaptive_memories(model) });
        }
        IntegratorKind::Static => {
            time_label = "load factor";
            let mut solver = StaticSolver::new(model, scene.scene.statics).map_err(RunError::Settings)?;
            nnz = crate::assembly::Assembler::new(model.terms(), model.n_dofs(), model.free_mask()).nnz();
            let summary = make_summary(scene, &out, &stats, &wall, &state, "running", None, nnz);
            write_summary(&summary_path, &summary)?;
            out.record(&state, None, true, true)?;
            observer.started(1);
            let mut q = state.q.clone();
            match solver.solve(model, &mut q) {
                Ok(r) => {
                    let mut all = NewtonReport::default();
                    for l in &r.load_steps {
                        all.absorb(l);
                        stats.max_newton_iterations = stats.max_newton_iterations.max(l.iterations);
                    }
                    absorb(&mut stats, &mut wall, &all);
                    stats.max_newton_iterations = r.load_steps.iter().map(|l| l.iterations).max().unwrap_or(0);
                    stats.floor_decided = r.load_steps.iter().filter(|l| l.floor_decided).count();
                    stats.load_cuts = r.load_cuts;
                    stats.relaxation_steps = r.relaxation_steps;
                    state.q = q;
                    state.step = 1;
                    state.time = 1.0;
                    stats.steps = 1;
                    out.record(&state, Some(&all), true, true)?;
                    observer.step(&Progress {
                        step: 1,
                        total: 1,
                        time: 1.0,
                        newton_iterations: all.iterations,
                        residual: all.final_residual(),
                    });
                }
                Err(e) => {
                    let residual = match &e {
                        SolveError::Static { source, .. } => source.residual,
                        _ => f64::NAN,
                    };
                    failure = Some(RunError::Solve { step: 0, time: 0.0, residual, source: e });
                }
            }
        }
    }
    observer.finished();
    // The last converged state is always a frame (an interrupted or failed run too).
    out.record(&state, None, true, true)?;
    out.flush()?;
    if scene.scene.output.plots {
        let status = match (&failure, interrupted) {
            (Some(_), _) => "failed",
            (None, true) => "interrupted",
            (None, false) => "completed",
        };
        out.pictures(&state, time_label, status)?;
    }
    wall.output = out.time.as_secs_f64();
    wall.total = t_start.elapsed().as_secs_f64();
    let (status, err) = match (&failure, interrupted) {
        (Some(e), _) => ("failed", Some(e.to_string())),
        (None, true) => ("interrupted", None),
        (None, false) => ("completed", None),
    };
    crate::io::state_file::write_state(&out.dir.join("state.json"), &state, scene.model.n_nodes(), resume.as_ref())?;
    let mut summary = make_summary(scene, &out, &stats, &wall, &state, status, err, nnz);
    summary.interrupted = interrupted;
    write_summary(&summary_path, &summary)?;
    out.finish_manifest()?;
    match failure {
        Some(e) => Err(e),
        None if interrupted => Err(RunError::Interrupted { step: state.step, time: state.time }),
        None => Ok(summary),
    }
}

#[allow(clippy::too_many_arguments)]
fn make_summary(
    scene: &LoadedScene,
    out: &Outputs<'_>,
    stats: &Statistics,
    wall: &WallTimes,
    state: &State,
    status: &'static str,
    error: Option<String>,
    nnz: usize,
) -> Summary {
    let model = &scene.model;
    let mut settings = serde_json::to_value(&scene.scene).unwrap_or(serde_json::Value::Null);
    if let Some(e) = settings.get_mut("stepper").and_then(|s| s.get_mut("end_time")) {
        *e = serde_json::json!(scene.stepper.end_time);
    }
    let q0 = model.initial_positions();
    Summary {
        lamina_version: env!("CARGO_PKG_VERSION"),
        scene: scene.path.clone(),
        overrides: scene.overrides.clone(),
        status,
        interrupted: false,
        error,
        settings,
        mesh_file: scene.mesh_file.clone(),
        flipped_triangles: scene.flipped.len(),
        counts: counts(model, nnz),
        terms: term_infos(model),
        statistics: stats.clone(),
        wall_time_s: wall.clone(),
        final_state: FinalState {
            step: state.step,
            t: state.time,
            tracked: scene
                .track
                .iter()
                .map(|&i| {
                    let p = state.position(i);
                    NodePosition { node: i, x: p.x, y: p.y, z: p.z }
                })
                .collect(),
            max_displacement: max_displacement(&state.q[..3 * model.n_nodes()], q0),
            reactions: {
                let (lt, lf) = out.load_time(state);
                out.groups.evaluate(model, &state.q, lt, lf)
            },
        },
        outputs: out.files(),
    }
}

fn write_summary(path: &Path, s: &Summary) -> Result<(), IoError> {
    let mut text = serde_json::to_string_pretty(s)
        .map_err(|e| IoError::Write { path: path.to_path_buf(), message: e.to_string() })?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::load_scene;

    /// The seed plate, shortened to 5 steps, rows every 2 steps, frames every 3.
    const SHORTEN: [&str; 3] = ["stepper.end_time=0.05", "output.every=2", "output.frame_every=3"];

    fn loaded(dir: &Path, overrides: &[&str]) -> LoadedScene {
        let path = dir.join("s.toml");
        std::fs::write(&path, crate::scene::SEED_PLATE_SCENE).unwrap();
        let o: Vec<String> = SHORTEN.iter().chain(overrides).map(|s| s.to_string()).collect();
        load_scene(&path, &o, Some(&dir.join("out")), &crate::energy::Registry::builtin()).unwrap()
    }

    /// The last two fields (`newton_iterations`, `residual`) of each energy.csv row, by step.
    fn newton_columns(dir: &Path) -> Vec<(String, String, String)> {
        let text = std::fs::read_to_string(dir.join("out/energy.csv")).unwrap();
        let mut lines = text.lines();
        assert!(lines.next().unwrap().ends_with(",total,newton_iterations,residual"));
        lines
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (f[0].to_string(), f[f.len() - 2].to_string(), f[f.len() - 1].to_string())
            })
            .collect()
    }

    struct Count(Vec<usize>, usize);
    impl RunObserver for Count {
        fn started(&mut self, total: usize) {
            self.1 = total;
        }
        fn step(&mut self, p: &Progress) {
            self.0.push(p.step);
        }
    }

    #[test]
    fn rows_and_frames_follow_every_and_the_last_step_is_always_written() {
        let dir = tempfile::tempdir().unwrap();
        let scene = loaded(dir.path(), &[]);
        let mut obs = Count(Vec::new(), 0);
        let s = run_scene(&scene, &AtomicBool::new(false), &mut obs).unwrap();
        assert_eq!((obs.0.clone(), obs.1), (vec![1, 2, 3, 4, 5], 5));
        assert_eq!(s.status, "completed");
        let traj = std::fs::read_to_string(dir.path().join("out/trajectory.csv")).unwrap();
        let steps: Vec<&str> = traj.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
        assert_eq!(steps, vec!["0", "2", "4", "5"]);
        let pvd = std::fs::read_to_string(dir.path().join("out/series.pvd")).unwrap();
        let frames: Vec<&str> = pvd.lines().filter_map(|l| l.split("timestep=\"").nth(1)?.split('"').next()).collect();
        assert_eq!(frames, vec!["0", "0.03", "0.05"]);
        // Summary positions are those of the last trajectory row.
        let last = traj.lines().last().unwrap();
        let z: f64 = last.rsplit(',').next().unwrap().parse().unwrap();
        assert_eq!(s.final_state.tracked[0].z, z);
        assert_eq!(s.final_state.t, 0.05);
    }

    #[test]
    fn a_cancelled_run_stops_and_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let scene = loaded(dir.path(), &[]);
        let e = run_scene(&scene, &AtomicBool::new(true), &mut Silent).unwrap_err();
        assert!(matches!(e, RunError::Interrupted { step: 0, .. }), "{e}");
        assert_eq!(e.exit_code(), 130);
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("out/summary.json")).unwrap()).unwrap();
        assert_eq!(summary["interrupted"], true);
        assert_eq!(summary["status"], "interrupted");
        assert_eq!(summary["final"]["step"], 0);
        assert!(dir.path().join("out/frames/frame_00000.vtu").exists());
        assert!(dir.path().join("out/final.png").exists());
        // The only row is the initial state, reached without a Newton solve: empty fields.
        let rows = newton_columns(dir.path());
        assert_eq!(rows, vec![("0".to_string(), String::new(), String::new())]);
    }

    /// Sets the cancel flag after step `at` and keeps the progress reports.
    struct CancelAt<'a>(usize, &'a AtomicBool, Vec<Progress>);
    impl RunObserver for CancelAt<'_> {
        fn step(&mut self, p: &Progress) {
            self.2.push(*p);
            if p.step == self.0 {
                self.1.store(true, Ordering::SeqCst);
            }
        }
    }

    #[test]
    fn a_run_interrupted_off_the_output_grid_writes_that_steps_newton_counts() {
        // every = 2: rows for steps 0 and 2 on the grid, then step 3, the last state of the
        // interrupted run, off the grid. Steps 2 and 3 were Newton solves: their rows carry
        // exactly the counts the progress reports gave (residual in round-trip form); step 0
        // had none: empty fields.
        let dir = tempfile::tempdir().unwrap();
        let scene = loaded(dir.path(), &[]);
        let cancel = AtomicBool::new(false);
        let mut obs = CancelAt(3, &cancel, Vec::new());
        let e = run_scene(&scene, &cancel, &mut obs).unwrap_err();
        assert!(matches!(e, RunError::Interrupted { step: 3, .. }), "{e}");
        let rows = newton_columns(dir.path());
        let steps: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
        assert_eq!(steps, vec!["0", "2", "3"]);
        assert_eq!((rows[0].1.as_str(), rows[0].2.as_str()), ("", ""));
        for (row, p) in rows[1..].iter().zip([&obs.2[1], &obs.2[2]]) {
            assert_eq!(row.0, p.step.to_string());
            let iterations: usize = row.1.parse().unwrap();
            let residual: f64 = row.2.parse().unwrap();
            assert!(iterations > 0, "step {}: {iterations} iterations", p.step);
            assert_eq!((iterations, residual), (p.newton_iterations, p.residual), "step {}", p.step);
        }
    }

    #[test]
    fn overlapping_reaction_groups_count_a_dof_in_each_and_the_total_once() {
        // fixed_nodes [0, 1, 2] (the seed's) and a selector picking nodes 0 and 1 again, all
        // axes: the selector's group has 6 DOFs, fixed_nodes 9, the total 9 (DOFs 0..9).
        let dir = tempfile::tempdir().unwrap();
        let scene = loaded(dir.path(), &["boundary.fix=[{ nodes = [0, 1] }]"]);
        let g = ReactionGroups::new(&scene);
        let names: Vec<&str> = g.groups.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, vec!["boundary.fix.0", "boundary.fixed_nodes", "total"]);
        assert_eq!(g.groups[0].1, (0..6).collect::<Vec<_>>());
        assert_eq!(g.groups[2].1, (0..9).collect::<Vec<_>>());
        // r_d = d + 1 on the fixed DOFs (integers: exact sums), nonsense on the free ones
        // (never read).
        let r: Vec<f64> = (0..12).map(|d| if d < 9 { d as f64 + 1.0 } else { f64::NAN }).collect();
        let sums = g.sums(&r);
        let f = |k: usize| [sums[k].fx, sums[k].fy, sums[k].fz];
        assert_eq!(f(0), [1.0 + 4.0, 2.0 + 5.0, 3.0 + 6.0]);
        assert_eq!(f(1), [12.0, 15.0, 18.0]);
        assert_eq!(f(2), f(1));
        assert_eq!((sums[0].dofs, sums[1].dofs, sums[2].dofs), (6, 9, 9));
    }

    /// With edge DOFs fixed (midedge, `edge_dofs = "fixed"`), the groups sum forces over
    /// position DOFs only: the fixed rotations' moments never land in fx, fy, fz.
    #[test]
    fn reaction_groups_leave_out_fixed_edge_rotations() {
        let dir = tempfile::tempdir().unwrap();
        let scene = loaded(
            dir.path(),
            &[
                "terms=[{ kind = \"stretch\" }, { kind = \"midedge\" }]",
                "material.poisson_ratio=0.3",
                "boundary.fix=[{ nodes = [0, 1, 2], edge_dofs = \"fixed\" }]",
            ],
        );
        let (layout, free) = (scene.model.dof_layout(), scene.model.free_mask());
        assert!(layout.has_extra() && (12..free.len()).any(|d| !free[d]), "some rotation fixed");
        let g = ReactionGroups::new(&scene);
        assert!(g.groups.iter().all(|(_, d)| d.iter().all(|&d| d < 12)), "{:?}", g.groups);
        assert_eq!(g.groups.last().unwrap().1, (0..9).collect::<Vec<_>>());
    }

    #[test]
    fn a_rerun_removes_the_stale_outputs_of_the_earlier_run_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        // Run 1: 5 steps, frames every step (frames 0..=5), plots on.
        let first = loaded(dir.path(), &["output.frame_every=1"]);
        run_scene(&first, &AtomicBool::new(false), &mut Silent).unwrap();
        for f in ["plot.png", "final.png", "trajectory.csv", "frames/frame_00005.vtu"] {
            assert!(out.join(f).exists(), "{f} after run 1");
        }
        // The user's own files, beside and among lamina's, and a frame lamina never wrote.
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        std::fs::write(out.join("frames/frame_00099.vtu"), "mine too").unwrap();
        // Run 2: 2 steps (frames 0..=2), no plots, no trajectory.
        let second = loaded(
            dir.path(),
            &["stepper.end_time=0.02", "output.frame_every=1", "output.plots=false", "output.trajectory=false"],
        );
        run_scene(&second, &AtomicBool::new(false), &mut Silent).unwrap();
        for gone in ["plot.png", "final.png", "trajectory.csv", "frames/frame_00003.vtu", "frames/frame_00005.vtu"] {
            assert!(!out.join(gone).exists(), "{gone} is stale after run 2");
        }
        for kept in ["frames/frame_00002.vtu", "energy.csv", "summary.json", "series.pvd"] {
            assert!(out.join(kept).exists(), "{kept} written by run 2");
        }
        assert_eq!(std::fs::read_to_string(out.join("notes.txt")).unwrap(), "mine");
        assert_eq!(std::fs::read_to_string(out.join("frames/frame_00099.vtu")).unwrap(), "mine too");
        let listed: Vec<String> = manifest::read(&out).into_iter().collect();
        assert_eq!(
            listed,
            [
                "energy.csv",
                "frames/frame_00000.vtu",
                "frames/frame_00001.vtu",
                "frames/frame_00002.vtu",
                "reactions.csv",
                "series.pvd",
                "state.json",
                "summary.json"
            ]
        );
    }

    /// Issue 21 item 7: a plot's history stays bounded whatever the number of steps, keeps
    /// the run's last point and merges pairs as told (here: the larger value).
    #[test]
    fn plot_histories_stay_bounded_and_end_at_the_last_point() {
        let mut h = PlotHistory::new(|a: (f64, f64), b: (f64, f64)| (a.0, a.1.max(b.1)));
        let n = 4 * PLOT_POINTS + 3;
        for k in 0..n {
            h.push((k as f64, if k == 12_345 { 1e9 } else { 0.0 }));
        }
        let kept: Vec<(f64, f64)> = h.iter().copied().collect();
        assert!(kept.len() <= PLOT_POINTS + 1, "{} points", kept.len());
        assert!(kept.len() > PLOT_POINTS / 2, "{} points", kept.len());
        assert_eq!(kept.last().unwrap().0, (n - 1) as f64);
        assert_eq!(kept.first().unwrap().0, 0.0);
        // The spike survives the merging.
        assert_eq!(kept.iter().filter(|p| p.1 == 1e9).count(), 1);
        assert!(kept.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn the_plotted_component_is_the_chosen_one_and_titles_say_how_the_run_ended() {
        let h = [(0.0, vec![[0.0, 0.0, 0.0]]), (1.0, vec![[3e-3, -4e-3, 1e-3]])];
        assert_eq!(plot_component(PlotComponent::Auto, h.iter()), Some(1));
        assert_eq!(plot_component(PlotComponent::X, h.iter()), Some(0));
        assert_eq!(plot_component(PlotComponent::Z, h.iter()), Some(2));
        assert_eq!(plot_component(PlotComponent::Magnitude, h.iter()), None);
        let s = State { time: 0.07, step: 7, q: Vec::new(), v: Vec::new() };
        assert_eq!(run_title("p", "failed", &s), "p - FAILED after step 7");
        assert_eq!(run_title("p", "interrupted", &s), "p - INTERRUPTED after step 7");
        assert_eq!(run_title("p", "completed", &s), "p");
    }

    /// The seed plate (5 steps, frames every step) loaded with output folder `dir/out`.
    fn loaded_into(dir: &Path, out: &str, overrides: &[&str]) -> LoadedScene {
        let path = dir.join("s.toml");
        std::fs::write(&path, crate::scene::SEED_PLATE_SCENE).unwrap();
        let o: Vec<String> =
            ["stepper.end_time=0.05", "output.frame_every=1"].iter().chain(overrides).map(|s| s.to_string()).collect();
        load_scene(&path, &o, Some(&dir.join(out)), &crate::energy::Registry::builtin()).unwrap()
    }

    fn final_bits(dir: &Path, out: &str) -> (usize, Vec<u64>) {
        let s = crate::io::state_file::read_state(&dir.join(out).join("state.json"), 4, 12).unwrap();
        (s.step, s.q.iter().chain(&s.v).map(|x| x.to_bits()).collect())
    }

    #[test]
    fn a_run_continued_from_its_state_file_is_the_uninterrupted_run_bit_for_bit() {
        // Step k + 1 depends only on the state after step k (positions, velocities, t = k dt);
        // with the default criterion (`relative`) the warm start is exact too (it reuses the
        // evaluation a cold start would make, see `StepSettings::warm_start`). A run
        // interrupted after step 2 and continued from its state.json ends in exactly the
        // state of the run that went through, and its trajectory rows for steps 3..5 are the
        // same text.
        for warm in ["stepper.warm_start=false", "stepper.warm_start=true"] {
            let dir = tempfile::tempdir().unwrap();
            let d = dir.path();
            run_scene(&loaded_into(d, "full", &[warm]), &AtomicBool::new(false), &mut Silent).unwrap();
            let cancel = AtomicBool::new(false);
            let e = run_scene(&loaded_into(d, "part", &[warm]), &cancel, &mut CancelAt(2, &cancel, Vec::new()))
                .unwrap_err();
            assert!(matches!(e, RunError::Interrupted { step: 2, .. }), "{e}");
            assert_eq!(final_bits(d, "part").0, 2);
            let more = loaded_into(d, "more", &[warm, "initial.state=\"part/state.json\""]);
            assert_eq!(more.initial.step, 2);
            run_scene(&more, &AtomicBool::new(false), &mut Silent).unwrap();
            let (full, cont) = (final_bits(d, "full"), final_bits(d, "more"));
            assert_eq!(full.0, 5);
            assert_eq!(full, cont, "{warm}: the continued run differs from the uninterrupted one");
            let rows = |out: &str| -> Vec<String> {
                let t = std::fs::read_to_string(d.join(out).join("trajectory.csv")).unwrap();
                t.lines().filter(|l| ["3,", "4,", "5,"].iter().any(|p| l.starts_with(p))).map(String::from).collect()
            };
            assert_eq!(rows("full").len(), 3);
            assert_eq!(rows("full"), rows("more"), "{warm}");
        }
    }

    #[test]
    fn initial_velocities_by_selector_and_positions_from_a_frame() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        // Node 3 of the seed plate is the free one: a spin about z through the origin gives it
        // v = rate * z x r; the fixed nodes keep v = 0.
        let s = loaded_into(d, "o", &["initial.velocities=[{ spin = { axis = [0, 0, 2], rate = 3.0 } }]"]);
        let r = s.model.mesh().positions[3];
        let want = [-3.0 * r.y, 3.0 * r.x, 0.0];
        assert_eq!(&s.initial.v[9..12], &want);
        assert!(s.initial.v[..9].iter().all(|&v| v == 0.0));
        let s = loaded_into(d, "o", &["initial.velocities=[{ select = { nodes = [3] }, uniform = [0, 0, 0.5] }]"]);
        assert_eq!(&s.initial.v[9..12], &[0.0, 0.0, 0.5]);
        // Positions from the last frame of a run (binary VTU) are that run's final positions.
        run_scene(&s, &AtomicBool::new(false), &mut Silent).unwrap();
        let s2 = loaded_into(d, "p", &["initial.vtu=\"o/frames/frame_00005.vtu\""]);
        let end = crate::io::state_file::read_state(&d.join("o/state.json"), 4, 12).unwrap();
        assert_eq!(s2.initial.q, end.q);
        assert_eq!((s2.initial.step, s2.initial.v.iter().all(|&v| v == 0.0)), (0, true));
    }

    #[test]
    fn a_failed_step_is_a_solve_error_with_exit_code_1() {
        let dir = tempfile::tempdir().unwrap();
        let scene = loaded(dir.path(), &["stepper.newton.max_iterations=1"]);
        let e = run_scene(&scene, &AtomicBool::new(false), &mut Silent).unwrap_err();
        assert!(matches!(e, RunError::Solve { step: 0, .. }), "{e}");
        assert_eq!(e.exit_code(), 1);
        assert!(e.to_string().contains("no convergence in 1 iterations"), "{e}");
        // The first step failed: the last (only) row is the initial state, which had no
        // Newton solve: empty fields, not 0 iterations and a residual of 0 N.
        let rows = newton_columns(dir.path());
        assert_eq!(rows, vec![("0".to_string(), String::new(), String::new())]);
    }
}
