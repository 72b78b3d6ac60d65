//! The scene schema: the top-level [`Scene`] and the scene-only tables (integrator choice,
//! outputs). Everything else is the library's own settings structs, deserialized as they are.

use super::initial::InitialSpec;
use crate::bc::{BoundarySpec, FixSelector};
use crate::energy::TermSpec;
use crate::io::vtu::VtuFormat;
use crate::mesh::source::MeshSpec;
use crate::model::{MassSpec, Material, default_terms};
use crate::parallel::Parallelism;
use crate::profile::Profile;
use crate::time::{Scheme, StaticSettings, StepSettings};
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
    /// Loads: gravity (m/s^2), point forces (N) on nodes by id or selector, surface load
    /// (Pa) (default: none).
    #[serde(default)]
    pub loads: SceneLoads,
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
    /// The initial state: the mesh at rest (default), a state file or a VTU frame, and
    /// initial velocities by selector.
    #[serde(default)]
    pub initial: InitialSpec,
    /// What is written where.
    #[serde(default)]
    pub output: OutputSpec,
}

/// Which solver a run uses: a dynamic scheme (settings in `[stepper]`) or statics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntegratorKind {
    /// Implicit (backward) Euler: first order, damps every mode.
    #[default]
    ImplicitEuler,
    /// Newmark-beta (`beta`, `gamma`; default 1/4, 1/2: average acceleration).
    Newmark,
    /// Implicit midpoint: second order, symplectic.
    ImplicitMidpoint,
    /// BDF2: second order, mildly damping.
    Bdf2,
    /// Static equilibrium, settings in `[static]`.
    Static,
}

impl IntegratorKind {
    /// Whether the kind is a time-stepping scheme (not `static`).
    pub fn is_dynamic(self) -> bool {
        self != IntegratorKind::Static
    }

    /// The scene name.
    pub fn name(self) -> &'static str {
        match self {
            IntegratorKind::ImplicitEuler => "implicit_euler",
            IntegratorKind::Newmark => "newmark",
            IntegratorKind::ImplicitMidpoint => "implicit_midpoint",
            IntegratorKind::Bdf2 => "bdf2",
            IntegratorKind::Static => "static",
        }
    }
}

/// `[integrator]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IntegratorSpec {
    /// `implicit_euler` (default), `newmark`, `implicit_midpoint`, `bdf2` or `static`.
    pub kind: IntegratorKind,
    /// Number of time steps; when given it wins over `stepper.end_time` (the run ends at
    /// `steps x dt`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steps: Option<usize>,
    /// Newmark's `beta` (default 1/4); only with `kind = "newmark"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub beta: Option<f64>,
    /// Newmark's `gamma` (default 1/2); only with `kind = "newmark"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f64>,
    /// Accept a conditionally stable Newmark pair (`2 beta < gamma`, stable only for
    /// `omega dt < 1/sqrt(gamma/2 - beta)` on every mode; default false: such a pair is
    /// refused, since a sheet's stiff bending and stretching modes break it at any usable dt).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub conditionally_stable: bool,
}

impl IntegratorSpec {
    /// The dynamic scheme (`None` for `static`), or the key that does not belong.
    pub fn scheme(&self) -> Result<Option<Scheme>, (&'static str, String)> {
        if self.kind != IntegratorKind::Newmark {
            if self.conditionally_stable {
                return Err((
                    "integrator.conditionally_stable",
                    format!("only `kind = \"newmark\"` takes it (kind is \"{}\")", self.kind.name()),
                ));
            }
            for (key, v) in [("integrator.beta", self.beta), ("integrator.gamma", self.gamma)] {
                if v.is_some() {
                    return Err((
                        key,
                        format!("only `kind = \"newmark\"` takes it (kind is \"{}\")", self.kind.name()),
                    ));
                }
            }
        }
        Ok(match self.kind {
            IntegratorKind::ImplicitEuler => Some(Scheme::ImplicitEuler),
            IntegratorKind::Newmark => {
                let (beta, gamma) = (self.beta.unwrap_or(0.25), self.gamma.unwrap_or(0.5));
                // Only for a valid pair (Scheme::validate reports the others) below 2 beta = gamma.
                if !self.conditionally_stable && beta > 0.0 && gamma >= 0.5 && 2.0 * beta < gamma {
                    return Err((
                        "integrator.beta",
                        format!(
                            "beta = {beta}, gamma = {gamma}: 2 beta < gamma, so Newmark is only conditionally stable (every mode needs omega dt < 1/sqrt(gamma/2 - beta) = {:.4}, and a sheet's stiff stretching and bending modes break that at any usable dt); expected 2 beta >= gamma >= 1/2 (e.g. beta = 0.25, gamma = 0.5), or set integrator.conditionally_stable = true to run it anyway",
                            1.0 / (0.5 * gamma - beta).sqrt()
                        ),
                    ));
                }
                Some(Scheme::Newmark { beta, gamma })
            }
            IntegratorKind::ImplicitMidpoint => Some(Scheme::ImplicitMidpoint),
            IntegratorKind::Bdf2 => Some(Scheme::Bdf2),
            IntegratorKind::Static => None,
        })
    }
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
    /// Encoding of the VTU frames' data arrays: `binary` (default, base64), `compressed`
    /// (zlib + base64) or `ascii`.
    pub vtu_format: VtuFormat,
    /// Write `trajectory.csv` (default true).
    pub trajectory: bool,
    /// Write `energy.csv` (default true).
    pub energy: bool,
    /// Write `plot.png` and `final.png` (default true).
    pub plots: bool,
    /// The displacement component `plot.png` shows for the tracked nodes: `auto` (default:
    /// the component x, y or z with the largest excursion), `x`, `y`, `z` or `magnitude`.
    pub plot_component: PlotComponent,
    /// Factor s on the displacements drawn in `final.png` (the picture shows
    /// `x0 + s (x - x0)` and says so when s != 1; default 1, must be > 0).
    pub displacement_scale: f64,
    /// Nodes whose positions are recorded in `trajectory.csv`, plotted and reported
    /// (default none): ids (0-based) or selectors (`{ x_min = 0.099 }`,
    /// `{ near = [0.1, 0.005, 0.0] }`), in the order given (a selector's nodes by id, or by
    /// distance for `near`).
    pub track: Vec<NodeRef>,
    /// The most VTU frames a run may plan (default 100 000): a scene that would write more
    /// is refused before it runs, with the frame count and size; raise it to ask for more.
    pub max_frames: usize,
    /// The most bytes (estimated) a run may plan to write (default 1e10, 10 GB): frames,
    /// CSV rows and the rest; raise it to ask for more.
    pub max_bytes: f64,
}

impl Default for OutputSpec {
    fn default() -> Self {
        Self {
            dir: None,
            every: 1,
            frame_every: 1,
            frames: true,
            vtu_format: VtuFormat::default(),
            trajectory: true,
            energy: true,
            plots: true,
            plot_component: PlotComponent::default(),
            displacement_scale: 1.0,
            track: Vec::new(),
            max_frames: 100_000,
            max_bytes: 1e10,
        }
    }
}

/// `output.plot_component`: which displacement component `plot.png` shows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlotComponent {
    /// x, y or z, whichever has the largest excursion over the run and the tracked nodes.
    #[default]
    Auto,
    /// u_x.
    X,
    /// u_y.
    Y,
    /// u_z.
    Z,
    /// |u|.
    Magnitude,
}

/// A node given by id (`3`) or by a selector (`{ x_min = 0.099 }`, `{ near = [x, y, z] }`;
/// the keys of [`FixSelector`] except `axes`).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum NodeRef {
    /// A node id (0-based).
    Id(usize),
    /// The nodes a selector picks.
    Select(Box<FixSelector>),
}

impl From<usize> for NodeRef {
    fn from(i: usize) -> Self {
        NodeRef::Id(i)
    }
}

impl<'de> Deserialize<'de> for NodeRef {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = NodeRef;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a node id (0-based) or a selector table such as { x_min = 0.1 } or { near = [x, y, z] }")
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<NodeRef, E> {
                usize::try_from(v).map(NodeRef::Id).map_err(|_| E::custom(format!("node id {v} is too large")))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<NodeRef, E> {
                match u64::try_from(v) {
                    Ok(u) => self.visit_u64(u),
                    Err(_) => Err(E::invalid_value(serde::de::Unexpected::Signed(v), &self)),
                }
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<NodeRef, A::Error> {
                FixSelector::deserialize(serde::de::value::MapAccessDeserializer::new(map))
                    .map(|s| NodeRef::Select(Box::new(s)))
            }
        }
        d.deserialize_any(V)
    }
}

/// `[loads]` of a scene: [`crate::loads::Loads`] with point forces on nodes by id or
/// selector.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneLoads {
    /// Gravitational acceleration (m/s^2) on every node's mass; `None`: no gravity.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gravity: Option<[f64; 3]>,
    /// Constant point forces (N); several on one node add up.
    pub point_forces: Vec<ScenePointForce>,
    /// A uniform dead load per unit area of the initial mesh (Pa), lumped as area / 3 per
    /// triangle vertex.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surface_load: Option<[f64; 3]>,
    /// The factor `s(t)` on gravity (a [`Profile`]; default the constant 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gravity_profile: Option<Profile>,
    /// The factor `s(t)` on the surface load (a [`Profile`]; default the constant 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surface_load_profile: Option<Profile>,
}

/// `point_forces = [{ node = 2, force = [...] }, { select = { x_min = 0.099 }, force = [...] }]`:
/// a constant force on one node, or the same force on *each* node a selector picks (per
/// node, not split: a selector of 3 nodes applies 3 x `force` in total). Exactly one of
/// `node` and `select`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenePointForce {
    /// The node (0-based).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub node: Option<usize>,
    /// The nodes, by selector (the keys of [`FixSelector`] except `axes`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub select: Option<FixSelector>,
    /// The force on each node (N), global x, y, z components.
    pub force: [f64; 3],
    /// The factor `s(t)` on the force (a [`Profile`]; default the constant 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<Profile>,
}
