//! The scene schema: the top-level [`Scene`] and the scene-only tables (integrator choice,
//! outputs). Everything else is the library's own settings structs, deserialized as they are.

use crate::bc::BoundarySpec;
use crate::energy::TermSpec;
use crate::loads::Loads;
use crate::mesh::source::MeshSpec;
use crate::model::{MassSpec, Material, default_terms};
use crate::parallel::Parallelism;
use crate::time::{StaticSettings, StepSettings};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A simulation scene: everything `lamina run` needs. See the module docs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Title used in plots and the summary (default: the scene file's name).
    #[serde(default)]
    pub title: Option<String>,
    /// The mesh: a file or a generator (required).
    pub mesh: MeshSpec,
    /// Young's modulus (Pa) and thickness (m) (required).
    pub material: Material,
    /// Mass lumping: `total` (kg), `density` (kg/m^3) or `nodal` (kg each). Required for
    /// `implicit_euler`; default none (massless, static only).
    #[serde(default)]
    pub mass: Option<MassSpec>,
    /// Elastic terms by registered kind, each with its own parameters; only those listed are
    /// built (default: `stretch` and `bend`, AD backend).
    #[serde(default = "default_terms")]
    pub terms: Vec<TermSpec>,
    /// Fixed nodes and DOFs (default: none).
    #[serde(default)]
    pub boundary: BoundarySpec,
    /// Loads: gravity (m/s^2), point forces (N), surface load (Pa) (default: none).
    #[serde(default)]
    pub loads: Loads,
    /// Which solver runs and for how many steps.
    #[serde(default)]
    pub integrator: IntegratorSpec,
    /// Implicit Euler settings: `dt` (s), `end_time` (s), `max_dt_halvings`, `predictor`,
    /// `newton` (defaults in [`StepSettings`]).
    #[serde(default)]
    pub stepper: StepSettings,
    /// Static solve settings: `load_steps`, `newton` (defaults in [`StaticSettings`]).
    #[serde(default, rename = "static")]
    pub statics: StaticSettings,
    /// What runs on several threads, for whichever solver runs (`assembly`, `factorization`;
    /// default none; results are bit-identical either way).
    #[serde(default)]
    pub parallel: Parallelism,
    /// What is written where.
    #[serde(default)]
    pub output: OutputSpec,
}

/// Which solver a run uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntegratorKind {
    /// Implicit (backward) Euler, settings in `[stepper]`.
    #[default]
    ImplicitEuler,
    /// Static equilibrium, settings in `[static]`.
    Static,
}

/// `[integrator]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IntegratorSpec {
    /// `implicit_euler` (default) or `static`.
    pub kind: IntegratorKind,
    /// Number of time steps; when given it wins over `stepper.end_time` (the run ends at
    /// `steps x dt`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steps: Option<usize>,
}

/// `[output]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputSpec {
    /// Output folder; default `out/<scene file stem>` in the current directory. Relative to
    /// the scene file's folder when given here; `lamina run --out` overrides it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dir: Option<PathBuf>,
    /// Write trajectory and energy rows every this many steps (>= 1, default 1).
    pub every: usize,
    /// Write a VTU frame every this many steps (>= 1, default 1); the first and last states
    /// are always written.
    pub frame_every: usize,
    /// Write `series.pvd` + `frames/` (default true).
    pub frames: bool,
    /// Write `trajectory.csv` (default true).
    pub trajectory: bool,
    /// Write `energy.csv` (default true).
    pub energy: bool,
    /// Write `plot.png` and `final.png` (default true).
    pub plots: bool,
    /// Nodes (0-based) whose positions are recorded in `trajectory.csv`, plotted and
    /// reported (default none).
    pub track: Vec<usize>,
}

impl Default for OutputSpec {
    fn default() -> Self {
        Self {
            dir: None,
            every: 1,
            frame_every: 1,
            frames: true,
            trajectory: true,
            energy: true,
            plots: true,
            track: Vec::new(),
        }
    }
}
