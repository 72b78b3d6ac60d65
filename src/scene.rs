//! Scene files: the TOML schema of a simulation (serde structs, unknown keys rejected),
//! `--set key.path=value` overrides, and the resolution of a scene into a [`Model`].
//!
//! The scene is deserialized straight into the library's settings structs
//! ([`Material`], [`MassSpec`], [`TermSpec`], [`Loads`], [`StepSettings`],
//! [`StaticSettings`] with its [`crate::solve::NewtonSettings`]); the scene-only parts
//! (mesh source, boundary selectors, integrator choice, outputs) are defined here. All
//! values are SI (m, kg, s, N, Pa). A complete annotated example is in README.md; the
//! shipped scenes are in `scenes/`.
//!
//! ```
//! let text = r#"
//!     [mesh.four_node]
//!     [material]
//!     youngs_modulus = 1e7
//!     thickness = 1e-3
//!     [mass]
//!     total = 0.01
//!     [boundary]
//!     fixed_nodes = [0, 1, 2]
//!     [loads]
//!     gravity = [0.0, 0.0, -9.81]
//! "#;
//! let scene = lamina::scene::parse_scene(text, "plate.toml".as_ref(), &["stepper.dt=0.005".into()]).unwrap();
//! assert_eq!(scene.stepper.dt, 0.005);
//! assert_eq!(scene.terms.len(), 2); // default: stretch and bend
//! ```
//!
//! Overrides: `key.path=value` sets the value at the dotted path (creating tables as needed,
//! numeric parts index arrays: `terms.1.backend=analytic`) in the parsed TOML tree before
//! deserialization, so an override is validated exactly like the file. The value is parsed
//! as a TOML value (`1e-3`, `true`, `[1, 2]`, `"text"`), and taken as a string if that fails
//! (`mesh.path=other.txt`). Setting one mesh source (`mesh.path`, `mesh.rectangle...`)
//! replaces the scene's other mesh source, and setting `mass.total` / `mass.density` /
//! `mass.nodal` replaces the other mass lumping.
//!
//! Relative paths (`mesh.path`, `output.dir`) resolve against the scene file's folder, also
//! when given with `--set`.

use crate::bc::Boundary;
use crate::energy::{Registry, TermSpec};
use crate::io::{self, IoError};
use crate::loads::Loads;
use crate::mesh::{TriMesh, generate};
use crate::model::{MassSpec, Material, Model, ModelError, default_terms};
use crate::time::{StaticSettings, StepSettings};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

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
    /// What is written where.
    #[serde(default)]
    pub output: OutputSpec,
}

/// Where the mesh comes from: exactly one of the fields.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSpec {
    /// A mesh file: `.obj`, or the DisMech text format (`*Nodes` / `*Triangles`, 1-based);
    /// relative to the scene file's folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<PathBuf>,
    /// A structured rectangle of right triangles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rectangle: Option<RectangleSpec>,
    /// A strip of near-equilateral triangles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub equilateral_strip: Option<StripSpec>,
    /// The seed's 4-node, 2-triangle plate: nodes (0,0,0), (0.01,0,0), (0.005,0.01,0),
    /// (0.005,-0.01,0) m; triangles `[0, 1, 2]`, `[1, 0, 3]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub four_node: Option<FourNodeSpec>,
    /// An equilateral strip rolled onto a cylinder (axis along x).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cylinder_cap: Option<CapSpec>,
    /// An equilateral strip lifted onto a sphere touching z = 0 at the strip's centre.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sphere_cap: Option<CapSpec>,
    /// Nodes and triangles given in the scene (0-based indices).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inline: Option<InlineMesh>,
    /// A translation `[dx, dy, dz]` (m) applied to the mesh after it is read or generated
    /// (default none), e.g. to put a clamp at x = 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translate: Option<[f64; 3]>,
}

/// The names of the mesh sources, in [`MeshSpec`] field order.
pub const MESH_SOURCES: [&str; 7] =
    ["path", "rectangle", "equilateral_strip", "four_node", "cylinder_cap", "sphere_cap", "inline"];

/// `[mesh.rectangle]`: see [`generate::rectangle`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RectangleSpec {
    /// Nodes along x (>= 2).
    pub nx: usize,
    /// Nodes along y (>= 2).
    pub ny: usize,
    /// Size along x (m).
    pub lx: f64,
    /// Size along y (m).
    pub ly: f64,
    /// Cell diagonals: `parallel` (default; anisotropic, couples bending and twist),
    /// `alternating`, `union_jack` (isotropic).
    #[serde(default)]
    pub diagonal: generate::Diagonal,
}

/// `[mesh.equilateral_strip]`: see [`generate::equilateral_strip`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StripSpec {
    /// Length along x (m).
    pub length: f64,
    /// Width along y (m).
    pub width: f64,
    /// Target edge length (m).
    pub edge: f64,
}

/// `[mesh.four_node]`: no parameters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FourNodeSpec {}

/// `[mesh.cylinder_cap]` / `[mesh.sphere_cap]`: an equilateral strip `length x width` with
/// edge `edge` mapped onto a cylinder (axis x, arc length along y kept) or a sphere of
/// `radius` (m), concave side up (+z).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CapSpec {
    /// Length along x (m).
    pub length: f64,
    /// Width along y (m), measured along the surface for the cylinder.
    pub width: f64,
    /// Target edge length (m).
    pub edge: f64,
    /// Radius of curvature (m).
    pub radius: f64,
}

/// `[mesh.inline]`: nodes (m) and triangles (0-based) written in the scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InlineMesh {
    /// Node positions `[x, y, z]` (m).
    pub nodes: Vec<[f64; 3]>,
    /// Triangles `[i, j, k]`, 0-based node indices.
    pub triangles: Vec<[usize; 3]>,
}

/// A coordinate axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// x.
    X,
    /// y.
    Y,
    /// z.
    Z,
}

impl Axis {
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// `[boundary]`: fixed nodes by index, fixed single DOFs, and selectors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoundarySpec {
    /// Nodes (0-based) with all three coordinates fixed.
    pub fixed_nodes: Vec<usize>,
    /// Single DOFs fixed by global index `3 i + c` (c = 0, 1, 2 for x, y, z).
    pub fixed_dofs: Vec<usize>,
    /// Selectors (`[[boundary.fix]]`), each fixing `axes` of the nodes it selects.
    pub fix: Vec<FixSelector>,
}

/// `[[boundary.fix]]`: the nodes in `nodes` (or all nodes) that satisfy every given
/// coordinate bound (an axis-aligned box; one bound is a half space such as `x_max = 0.01`
/// for x <= 0.01 m), each bound relaxed by `tol`. Selecting no node is an error.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FixSelector {
    /// Candidate nodes (0-based); default all nodes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nodes: Option<Vec<usize>>,
    /// x >= x_min (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_min: Option<f64>,
    /// x <= x_max (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_max: Option<f64>,
    /// y >= y_min (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub y_min: Option<f64>,
    /// y <= y_max (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub y_max: Option<f64>,
    /// z >= z_min (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub z_min: Option<f64>,
    /// z <= z_max (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub z_max: Option<f64>,
    /// Which coordinates to fix (default all three).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub axes: Option<Vec<Axis>>,
    /// Tolerance of the bounds (m, >= 0); default 1e-12 x the mesh's bounding-box diagonal.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tol: Option<f64>,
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

/// Where in the input a problem is: a file (with line and column when known), or an
/// override given on the command line.
#[derive(Clone, Debug, PartialEq)]
pub struct Location {
    /// The scene or mesh file.
    pub file: PathBuf,
    /// Line (1-based).
    pub line: Option<usize>,
    /// Column (1-based).
    pub column: Option<usize>,
    /// The `--set` argument the problem comes from.
    pub set: Option<String>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
            if let Some(c) = self.column {
                write!(f, ":{c}")?;
            }
        }
        if let Some(s) = &self.set {
            write!(f, " (--set {s})")?;
        }
        Ok(())
    }
}

/// Bad scene input. Every variant says where the problem is and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The scene file cannot be read (missing, unreadable).
    #[error("{0}")]
    File(IoError),
    /// TOML syntax error, unknown key, missing key or wrong type.
    #[error("{location}: {message}")]
    Parse {
        /// Where.
        location: Box<Location>,
        /// toml's explanation.
        message: String,
    },
    /// A malformed `--set` argument.
    #[error("--set {arg}: {message}")]
    Override {
        /// The argument.
        arg: String,
        /// What is wrong.
        message: String,
    },
    /// A value that parses but is not acceptable (a bound, a count, a node id...).
    #[error("{location}: {key}: {message}")]
    Invalid {
        /// Where.
        location: Box<Location>,
        /// The dotted key.
        key: String,
        /// What is wrong and what was expected.
        message: String,
    },
    /// The mesh file is bad (missing, empty, malformed, invalid mesh).
    #[error("{scene}: mesh.path: {source}")]
    Mesh {
        /// The scene file.
        scene: PathBuf,
        /// What is wrong with the mesh file.
        source: IoError,
    },
    /// The model could not be built from the scene.
    #[error("{location}: {key}: {source}")]
    Model {
        /// Where.
        location: Box<Location>,
        /// The dotted key the problem is about.
        key: String,
        /// The model's explanation.
        source: Box<ModelError>,
    },
}

/// A scene resolved into a model: what `lamina run` and `lamina check` work on.
pub struct LoadedScene {
    /// The scene file.
    pub path: PathBuf,
    /// The `--set` overrides applied.
    pub overrides: Vec<String>,
    /// The effective scene (after overrides; mesh path resolved).
    pub scene: Scene,
    /// The mesh file read, if any.
    pub mesh_file: Option<PathBuf>,
    /// Triangles flipped to orient the mesh consistently (0-based).
    pub flipped: Vec<usize>,
    /// The model.
    pub model: Model,
    /// Nodes fixed by each `[[boundary.fix]]` selector.
    pub selected: Vec<Vec<usize>>,
    /// The effective step settings (`end_time` from `integrator.steps` when given).
    pub stepper: StepSettings,
    /// Number of time steps (1 load solve for `static`).
    pub steps: usize,
    /// The output folder.
    pub out_dir: PathBuf,
}

impl LoadedScene {
    /// The scene's title: `title`, or the file stem.
    pub fn title(&self) -> String {
        self.scene.title.clone().unwrap_or_else(|| stem(&self.path))
    }
}

fn stem(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into())
}

/// 1-based line and column of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

fn parse_error(text: &str, path: &Path, e: &toml::de::Error) -> SceneError {
    let (line, column) = match e.span() {
        Some(s) => {
            let (l, c) = line_col(text, s.start);
            (Some(l), Some(c))
        }
        None => (None, None),
    };
    SceneError::Parse {
        location: Box::new(Location { file: path.to_path_buf(), line, column, set: None }),
        message: e.message().trim().to_string(),
    }
}

fn missing_list(path: &[&str], index: &str) -> String {
    let here = path.join(".");
    format!("{here} is not in the scene, so {here}.{index} cannot be set: set the whole list ({here}=[...])")
}

/// Set `value` at the dotted `key` in `root`.
fn set_path(root: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("'{key}' is not a dotted key path (like stepper.dt)"));
    }
    // Alternatives replace each other: a mesh source, a mass lumping.
    if parts[0] == "mass"
        && parts.len() >= 2
        && let Some(toml::Value::Table(mass)) = root.get_mut("mass")
    {
        mass.retain(|k, _| k == parts[1]);
    }
    if parts[0] == "mesh"
        && parts.len() >= 2
        && MESH_SOURCES.contains(&parts[1])
        && let Some(toml::Value::Table(mesh)) = root.get_mut("mesh")
    {
        mesh.retain(|k, _| {
            let k: &str = k;
            k == parts[1] || !MESH_SOURCES.contains(&k)
        });
    }
    if parts.len() > 1 && !root.contains_key(parts[0]) && parts[1].parse::<usize>().is_ok() {
        return Err(missing_list(&parts[..1], parts[1]));
    }
    let mut cur: &mut toml::Value = root
        .entry(parts[0])
        .or_insert_with(|| if parts.len() == 1 { value.clone() } else { toml::Value::Table(Default::default()) });
    if parts.len() == 1 {
        *cur = value;
        return Ok(());
    }
    for (i, part) in parts.iter().enumerate().skip(1) {
        let last = i + 1 == parts.len();
        let so_far = parts[..i].join(".");
        cur = match cur {
            toml::Value::Table(t) => {
                if last {
                    t.insert(part.to_string(), value);
                    return Ok(());
                }
                if !t.contains_key(*part) && parts[i + 1].parse::<usize>().is_ok() {
                    return Err(missing_list(&parts[..=i], parts[i + 1]));
                }
                t.entry(*part).or_insert_with(|| toml::Value::Table(Default::default()))
            }
            toml::Value::Array(a) => {
                let idx: usize =
                    part.parse().map_err(|_| format!("{so_far} is an array: '{part}' must be an index (0-based)"))?;
                let n = a.len();
                let slot =
                    a.get_mut(idx).ok_or_else(|| format!("{so_far} has {n} entries, index {idx} is out of range"))?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            other => return Err(format!("{so_far} is a {}, not a table", other.type_str())),
        };
    }
    Ok(())
}

/// Parse the value of a `--set`: a TOML value, or else a string.
fn parse_value(text: &str) -> toml::Value {
    let t = text.trim();
    match toml::from_str::<toml::Table>(&format!("v = {t}")) {
        Ok(mut tab) => tab.remove("v").unwrap_or_else(|| toml::Value::String(t.into())),
        Err(_) => toml::Value::String(t.into()),
    }
}

/// Apply `--set` overrides (`key.path=value`) to a parsed TOML table.
pub fn apply_overrides(root: &mut toml::Table, overrides: &[String]) -> Result<(), SceneError> {
    for arg in overrides {
        let Some((key, value)) = arg.split_once('=') else {
            return Err(SceneError::Override {
                arg: arg.clone(),
                message: "expected KEY=VALUE, e.g. stepper.dt=0.001".into(),
            });
        };
        set_path(root, key.trim(), parse_value(value))
            .map_err(|message| SceneError::Override { arg: arg.clone(), message })?;
    }
    Ok(())
}

/// Parse scene text (from `path`, used in messages) with overrides; no files are read.
pub fn parse_scene(text: &str, path: &Path, overrides: &[String]) -> Result<Scene, SceneError> {
    if overrides.is_empty() {
        return toml::from_str::<Scene>(text).map_err(|e| parse_error(text, path, &e));
    }
    let mut table: toml::Table = toml::from_str(text).map_err(|e| parse_error(text, path, &e))?;
    apply_overrides(&mut table, overrides)?;
    match Scene::deserialize(toml::Value::Table(table)) {
        Ok(s) => Ok(s),
        Err(e) => {
            // Same error in the file alone: report it there, with line and column.
            if let Err(orig) = toml::from_str::<Scene>(text)
                && orig.message().trim() == e.message().trim()
            {
                return Err(parse_error(text, path, &orig));
            }
            Err(SceneError::Parse {
                location: Box::new(Location {
                    file: path.to_path_buf(),
                    line: None,
                    column: None,
                    set: Some(overrides.join(" --set ")),
                }),
                message: e.message().trim().to_string(),
            })
        }
    }
}

/// Finds where a dotted key is in the scene text (for messages about values).
struct KeyLocator<'a> {
    path: &'a Path,
    text: &'a str,
    doc: Option<toml_edit::ImDocument<&'a str>>,
    overrides: &'a [String],
}

impl<'a> KeyLocator<'a> {
    fn new(path: &'a Path, text: &'a str, overrides: &'a [String]) -> Self {
        Self { path, text, doc: toml_edit::ImDocument::parse(text).ok(), overrides }
    }

    fn locate(&self, key: &str) -> Location {
        let mut loc = Location { file: self.path.to_path_buf(), line: None, column: None, set: None };
        // The most specific override that set this key or a parent of it.
        if let Some(o) = self.overrides.iter().rev().find(|o| {
            let k = o.split_once('=').map(|(k, _)| k.trim()).unwrap_or("");
            key == k || key.starts_with(&format!("{k}.")) || k.starts_with(&format!("{key}."))
        }) {
            loc.set = Some(o.clone());
            return loc;
        }
        let Some(doc) = &self.doc else { return loc };
        use toml_edit::{Item, Value};
        enum Node<'d> {
            Table(&'d toml_edit::Table),
            Item(&'d Item),
            Value(&'d Value),
        }
        let mut node = Node::Table(doc.as_table());
        let mut best: Option<std::ops::Range<usize>> = None;
        for part in key.split('.') {
            let table = match &node {
                Node::Table(t) => Some(*t),
                Node::Item(Item::Table(t)) => Some(t),
                _ => None,
            };
            let value = match &node {
                Node::Value(v) => Some(*v),
                Node::Item(Item::Value(v)) => Some(v),
                _ => None,
            };
            let next = if let Some(t) = table {
                if let Some(r) = t.key(part).and_then(|k| k.span()) {
                    best = Some(r);
                }
                t.get(part).map(Node::Item)
            } else if let Some(Value::InlineTable(t)) = value {
                if let Some(r) = t.key(part).and_then(|k| k.span()) {
                    best = Some(r);
                }
                t.get(part).map(Node::Value)
            } else if let Some(Value::Array(a)) = value {
                part.parse::<usize>().ok().and_then(|i| a.get(i)).map(|v| {
                    best = v.span().or(best.clone());
                    Node::Value(v)
                })
            } else if let Node::Item(Item::ArrayOfTables(a)) = &node {
                part.parse::<usize>().ok().and_then(|i| a.get(i)).map(|t| {
                    best = t
                        .span()
                        .or_else(|| t.iter().next().and_then(|(k, _)| t.key(k)).and_then(|k| k.span()))
                        .or(best.clone());
                    Node::Table(t)
                })
            } else {
                None
            };
            match next {
                Some(n) => node = n,
                None => break,
            }
        }
        if let Some(r) = best {
            let (l, c) = line_col(self.text, r.start);
            loc.line = Some(l);
            loc.column = Some(c);
        }
        loc
    }

    fn invalid(&self, key: &str, message: impl Into<String>) -> SceneError {
        SceneError::Invalid { location: Box::new(self.locate(key)), key: key.into(), message: message.into() }
    }
}

fn finite_positive(loc: &KeyLocator<'_>, key: &str, v: f64, unit: &str) -> Result<(), SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(loc.invalid(key, format!("{v} {unit} is invalid: expected a finite value > 0")))
    }
}

/// Build the mesh of a scene (`dir`: the scene's folder, for relative paths). Returns the
/// mesh and the file read, if any.
fn build_mesh(spec: &MeshSpec, dir: &Path, loc: &KeyLocator<'_>) -> Result<(TriMesh, Option<PathBuf>), SceneError> {
    let given: Vec<&str> = MESH_SOURCES
        .iter()
        .zip([
            spec.path.is_some(),
            spec.rectangle.is_some(),
            spec.equilateral_strip.is_some(),
            spec.four_node.is_some(),
            spec.cylinder_cap.is_some(),
            spec.sphere_cap.is_some(),
            spec.inline.is_some(),
        ])
        .filter(|(_, g)| *g)
        .map(|(n, _)| *n)
        .collect();
    if given.len() != 1 {
        return Err(loc.invalid(
            "mesh",
            format!(
                "give exactly one mesh source ({}), found {}",
                MESH_SOURCES.join(", "),
                if given.is_empty() { "none".to_string() } else { given.join(" and ") }
            ),
        ));
    }
    let gen_err = |key: &str, e: crate::mesh::MeshError| loc.invalid(key, e.to_string());
    let mut file = None;
    let mut mesh = if let Some(p) = &spec.path {
        let full = dir.join(p);
        let m = io::read_mesh(&full).map_err(|source| SceneError::Mesh { scene: loc.path.to_path_buf(), source })?;
        file = Some(full);
        m
    } else if let Some(r) = &spec.rectangle {
        if r.nx.saturating_mul(r.ny) > 50_000_000 {
            return Err(loc.invalid("mesh.rectangle", format!("{} x {} nodes is too large", r.nx, r.ny)));
        }
        generate::rectangle(r.nx, r.ny, r.lx, r.ly, r.diagonal).map_err(|e| gen_err("mesh.rectangle", e))?
    } else if let Some(s) = &spec.equilateral_strip {
        generate::equilateral_strip(s.length, s.width, s.edge).map_err(|e| gen_err("mesh.equilateral_strip", e))?
    } else if spec.four_node.is_some() {
        four_node_mesh()
    } else if let Some(c) = &spec.cylinder_cap {
        let flat =
            generate::equilateral_strip(c.length, c.width, c.edge).map_err(|e| gen_err("mesh.cylinder_cap", e))?;
        generate::bend_onto_cylinder(&flat, c.radius).map_err(|e| gen_err("mesh.cylinder_cap", e))?
    } else if let Some(c) = &spec.sphere_cap {
        let flat = generate::equilateral_strip(c.length, c.width, c.edge).map_err(|e| gen_err("mesh.sphere_cap", e))?;
        generate::bend_onto_sphere(&flat, c.radius, [0.5 * c.length, 0.5 * c.width])
            .map_err(|e| gen_err("mesh.sphere_cap", e))?
    } else if let Some(m) = &spec.inline {
        let p = m.nodes.iter().map(|n| Vector3::new(n[0], n[1], n[2])).collect();
        TriMesh::new(p, m.triangles.clone()).map_err(|e| gen_err("mesh.inline", e))?
    } else {
        return Err(loc.invalid("mesh", "no mesh source given"));
    };
    if let Some(t) = spec.translate {
        if let Some(bad) = t.iter().find(|v| !v.is_finite()) {
            return Err(loc.invalid("mesh.translate", format!("{bad} m is invalid: expected finite numbers")));
        }
        for p in &mut mesh.positions {
            *p += Vector3::new(t[0], t[1], t[2]);
        }
    }
    Ok((mesh, file))
}

/// The seed's 4-node plate.
pub fn four_node_mesh() -> TriMesh {
    let p = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(0.01, 0.0, 0.0),
        Vector3::new(0.005, 0.01, 0.0),
        Vector3::new(0.005, -0.01, 0.0),
    ];
    TriMesh { positions: p, triangles: vec![[0, 1, 2], [1, 0, 3]] }
}

/// Resolve the boundary selectors into fixed nodes and DOFs; returns the boundary and the
/// nodes each selector picked.
fn resolve_boundary(
    spec: &BoundarySpec,
    mesh: &TriMesh,
    loc: &KeyLocator<'_>,
) -> Result<(Boundary, Vec<Vec<usize>>), SceneError> {
    let mut b = Boundary { fixed_nodes: spec.fixed_nodes.clone(), fixed_dofs: spec.fixed_dofs.clone() };
    let n = mesh.n_nodes();
    let (lo, hi) = mesh.bounding_box();
    let diag = (hi - lo).norm();
    let mut picked = Vec::new();
    for (k, sel) in spec.fix.iter().enumerate() {
        let key = format!("boundary.fix.{k}");
        let bounds = [
            (0, false, sel.x_min, "x_min"),
            (0, true, sel.x_max, "x_max"),
            (1, false, sel.y_min, "y_min"),
            (1, true, sel.y_max, "y_max"),
            (2, false, sel.z_min, "z_min"),
            (2, true, sel.z_max, "z_max"),
        ];
        if sel.nodes.is_none() && bounds.iter().all(|b| b.2.is_none()) {
            return Err(loc.invalid(&key, "a selector needs `nodes` or a coordinate bound (x_min, x_max, y_min, ...)"));
        }
        for (_, _, v, name) in &bounds {
            if let Some(v) = v
                && !v.is_finite()
            {
                return Err(
                    loc.invalid(&format!("{key}.{name}"), format!("{v} m is invalid: expected a finite number"))
                );
            }
        }
        let tol = sel.tol.unwrap_or(1e-12 * diag);
        if !(tol.is_finite() && tol >= 0.0) {
            return Err(loc.invalid(&format!("{key}.tol"), format!("{tol} m is invalid: expected a finite value >= 0")));
        }
        let candidates: Vec<usize> = match &sel.nodes {
            Some(list) => {
                if let Some(&bad) = list.iter().find(|&&i| i >= n) {
                    return Err(loc.invalid(
                        &format!("{key}.nodes"),
                        format!("node {bad} does not exist: the mesh has {n} nodes (0..{n})"),
                    ));
                }
                list.clone()
            }
            None => (0..n).collect(),
        };
        let chosen: Vec<usize> = candidates
            .into_iter()
            .filter(|&i| {
                let p = mesh.positions[i];
                bounds.iter().all(|&(axis, upper, v, _)| match v {
                    None => true,
                    Some(v) if upper => p[axis] <= v + tol,
                    Some(v) => p[axis] >= v - tol,
                })
            })
            .collect();
        if chosen.is_empty() {
            let desc: Vec<String> = bounds
                .iter()
                .filter_map(|&(axis, upper, v, _)| {
                    v.map(|v| format!("{} {} {v}", ["x", "y", "z"][axis], if upper { "<=" } else { ">=" }))
                })
                .collect();
            return Err(loc.invalid(
                &key,
                format!(
                    "selector ({}) selects no node; the mesh spans x [{:.6e}, {:.6e}], y [{:.6e}, {:.6e}], z [{:.6e}, {:.6e}] m",
                    if desc.is_empty() { "nodes list".into() } else { desc.join(", ") },
                    lo.x,
                    hi.x,
                    lo.y,
                    hi.y,
                    lo.z,
                    hi.z
                ),
            ));
        }
        match &sel.axes {
            None => b.fixed_nodes.extend_from_slice(&chosen),
            Some(axes) if axes.is_empty() => {
                return Err(
                    loc.invalid(&format!("{key}.axes"), "empty list: give some of \"x\", \"y\", \"z\" or omit it")
                );
            }
            Some(axes) => {
                for &i in &chosen {
                    b.fixed_dofs.extend(axes.iter().map(|a| 3 * i + a.index()));
                }
            }
        }
        picked.push(chosen);
    }
    b.fixed_nodes.sort_unstable();
    b.fixed_nodes.dedup();
    b.fixed_dofs.sort_unstable();
    b.fixed_dofs.dedup();
    Ok((b, picked))
}

/// Read, override, validate and resolve a scene file into a model, building its terms with
/// `registry`. `out` (from the command line) overrides `output.dir`.
pub fn load_scene(
    path: &Path,
    overrides: &[String],
    out: Option<&Path>,
    registry: &Registry,
) -> Result<LoadedScene, SceneError> {
    let text = io::read_text(path).map_err(SceneError::File)?;
    let mut scene = parse_scene(&text, path, overrides)?;
    let loc = KeyLocator::new(path, &text, overrides);
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();

    // Settings that need no mesh.
    if let Err(e) = scene.material.validate() {
        return Err(loc.invalid(
            e.field.key(),
            format!("{} {} is invalid: expected a finite value > 0", e.value, e.field.unit()),
        ));
    }
    match &scene.mass {
        Some(MassSpec::Density(rho)) if !(rho.is_finite() && *rho >= 0.0) => {
            return Err(loc.invalid("mass.density", format!("{rho} kg/m^3 is invalid: expected a finite value >= 0")));
        }
        Some(MassSpec::Total(t)) if !(t.is_finite() && *t >= 0.0) => {
            return Err(loc.invalid("mass.total", format!("{t} kg is invalid: expected a finite value >= 0")));
        }
        _ => {}
    }
    let mut stepper = scene.stepper;
    // Both solvers' settings are checked, whichever runs, so that a bad value never waits
    // for the day the integrator is switched.
    finite_positive(&loc, "stepper.dt", stepper.dt, "s")?;
    if let Some(n) = scene.integrator.steps {
        stepper.end_time = n as f64 * stepper.dt;
    }
    stepper.validate().map_err(|e| {
        let msg = e.to_string();
        let key = if msg.contains("end_time") {
            "stepper.end_time"
        } else if msg.contains("newton") {
            "stepper.newton"
        } else {
            "stepper"
        };
        loc.invalid(key, msg)
    })?;
    scene.statics.validate().map_err(|e| {
        let msg = e.to_string();
        loc.invalid(if msg.contains("newton") { "static.newton" } else { "static.load_steps" }, msg)
    })?;
    let steps = match scene.integrator.kind {
        IntegratorKind::ImplicitEuler => {
            if scene.mass.is_none() {
                return Err(loc.invalid(
                    "mass",
                    "implicit_euler needs a mass: give [mass] total = .. (kg) or density = .. (kg/m^3)",
                ));
            }
            stepper.steps()
        }
        IntegratorKind::Static => 1,
    };
    if scene.output.every == 0 {
        return Err(loc.invalid("output.every", "0 is invalid: expected >= 1"));
    }
    if scene.output.frame_every == 0 {
        return Err(loc.invalid("output.frame_every", "0 is invalid: expected >= 1"));
    }

    // The mesh.
    let (mut mesh, mesh_file) = build_mesh(&scene.mesh, &dir, &loc)?;
    if let (Some(p), Some(f)) = (&mut scene.mesh.path, &mesh_file) {
        *p = f.clone();
    }
    let flipped = mesh.orient_consistently().map_err(|e| match &mesh_file {
        Some(f) => SceneError::Mesh { scene: path.to_path_buf(), source: IoError::Mesh { path: f.clone(), source: e } },
        None => loc.invalid("mesh", e.to_string()),
    })?;
    let n = mesh.n_nodes();
    if let Some(&bad) = scene.output.track.iter().find(|&&i| i >= n) {
        return Err(loc.invalid(
            "output.track",
            format!("tracked node {bad} does not exist: the mesh has {n} nodes (0-based ids 0..{n})"),
        ));
    }
    let (boundary, selected) = resolve_boundary(&scene.boundary, &mesh, &loc)?;

    // The model.
    let mut b = Model::builder(mesh, scene.material)
        .registry(registry.clone())
        .terms(&scene.terms)
        .boundary(boundary)
        .loads(scene.loads.clone());
    if let Some(mass) = &scene.mass {
        b = b.mass(mass.clone());
    }
    let model = b.build().map_err(|source| {
        let key = source.key();
        SceneError::Model { location: Box::new(loc.locate(&key)), key, source: Box::new(source) }
    })?;
    let out_dir = match (out, &scene.output.dir) {
        (Some(o), _) => o.to_path_buf(),
        (None, Some(d)) => dir.join(d),
        (None, None) => Path::new("out").join(stem(path)),
    };
    Ok(LoadedScene {
        path: path.to_path_buf(),
        overrides: overrides.to_vec(),
        scene,
        mesh_file,
        flipped,
        model,
        selected,
        stepper,
        steps,
        out_dir,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLATE: &str = r#"
[mesh.four_node]

[material]
youngs_modulus = 1e7
thickness = 1e-3

[mass]
total = 0.01

[boundary]
fixed_nodes = [0, 1, 2]

[loads]
gravity = [0.0, 0.0, -9.81]

[stepper]
dt = 0.01
end_time = 5.0

[output]
track = [3]
"#;

    fn p() -> &'static Path {
        Path::new("s.toml")
    }

    #[test]
    fn parses_with_defaults_and_overrides() {
        let s = parse_scene(PLATE, p(), &[]).unwrap();
        assert_eq!(s.material.youngs_modulus, 1e7);
        assert_eq!(s.terms, default_terms());
        assert_eq!(s.stepper.steps(), 500);
        assert_eq!(s.output.track, vec![3]);
        let o = vec![
            "stepper.dt=0.001".to_string(),
            "terms=[{kind=\"bend\", backend=\"analytic\"}]".into(),
            "output.dir=results".into(),
            "integrator.steps=7".into(),
            "stepper.newton.criterion=seed".into(),
        ];
        let s = parse_scene(PLATE, p(), &o).unwrap();
        assert_eq!(s.stepper.dt, 0.001);
        assert_eq!(s.terms.len(), 1);
        assert_eq!(s.output.dir, Some(PathBuf::from("results")));
        assert_eq!(s.integrator.steps, Some(7));
        assert_eq!(s.stepper.newton.criterion, crate::solve::Criterion::Seed);
        // Setting a mesh source replaces the other one.
        let s = parse_scene(PLATE, p(), &["mesh.path=m.obj".into()]).unwrap();
        assert_eq!(s.mesh.path, Some(PathBuf::from("m.obj")));
        assert!(s.mesh.four_node.is_none());
        // Array index.
        let s = parse_scene(PLATE, p(), &["boundary.fixed_nodes.2=3".into()]).unwrap();
        assert_eq!(s.boundary.fixed_nodes, vec![0, 1, 3]);
    }

    #[test]
    fn errors_have_file_line_and_column() {
        let bad = PLATE.replace("end_time = 5.0", "end_tme = 5.0");
        let e = parse_scene(&bad, p(), &[]).unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("s.toml:19:1: unknown field `end_tme`"), "{s}");
        let bad = PLATE.replace("thickness = 1e-3\n", "");
        let s = parse_scene(&bad, p(), &[]).unwrap_err().to_string();
        assert!(s.contains("s.toml:4:1") && s.contains("missing field `thickness`"), "{s}");
        let bad = PLATE.replace("dt = 0.01", "dt = \"fast\"");
        let s = parse_scene(&bad, p(), &[]).unwrap_err().to_string();
        assert!(s.starts_with("s.toml:18:6: invalid type: string \"fast\", expected f64"), "{s}");
        // The same error reached with overrides is still located in the file.
        let s = parse_scene(&bad, p(), &["material.thickness=2e-3".into()]).unwrap_err().to_string();
        assert!(s.starts_with("s.toml:18:6: invalid type"), "{s}");
        // An error made by an override names it.
        let s = parse_scene(PLATE, p(), &["stepper.dtt=1".into()]).unwrap_err().to_string();
        assert!(s.contains("(--set stepper.dtt=1)") && s.contains("unknown field `dtt`"), "{s}");
        let s = parse_scene(PLATE, p(), &["stepper.dt".into()]).unwrap_err().to_string();
        assert!(s.contains("expected KEY=VALUE"), "{s}");
        let s = parse_scene(PLATE, p(), &["terms.0.backend=fd".into()]).unwrap_err().to_string();
        assert!(s.contains("terms is not in the scene, so terms.0 cannot be set"), "{s}");
        let s = parse_scene(PLATE, p(), &["stepper.dt.x=1".into()]).unwrap_err().to_string();
        assert!(s.contains("stepper.dt is a float, not a table"), "{s}");
    }

    fn load(text: &str, overrides: &[&str]) -> Result<LoadedScene, SceneError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(&path, text).unwrap();
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        load_scene(&path, &o, Some(dir.path()), &Registry::builtin())
    }

    #[test]
    fn loads_the_seed_plate() {
        let s = load(PLATE, &[]).unwrap();
        assert_eq!(s.model.n_nodes(), 4);
        assert_eq!(s.model.n_free(), 3);
        assert_eq!(s.steps, 500);
        assert!(s.flipped.is_empty());
        assert!((s.model.masses()[3] - 0.0025).abs() < 1e-18);
    }

    #[test]
    fn selectors_fix_boxes_bounds_and_single_axes() {
        let text = PLATE.replace("[mesh.four_node]", "[mesh.rectangle]\nnx = 5\nny = 3\nlx = 0.04\nly = 0.02").replace(
            "[boundary]\nfixed_nodes = [0, 1, 2]",
            "[[boundary.fix]]\nx_max = 0.0\n[[boundary.fix]]\nx_min = 0.03\ny_min = 0.01\naxes = [\"z\"]",
        );
        let s = load(&text, &[]).unwrap();
        assert_eq!(s.selected, vec![vec![0, 5, 10], vec![8, 9, 13, 14]]);
        assert_eq!(s.model.n_free(), 45 - 9 - 4);
        assert_eq!(s.model.boundary().fixed_dofs, vec![26, 29, 41, 44]);
        let e = load(&text.replace("x_max = 0.0", "x_max = -0.001"), &[]).err().unwrap();
        assert!(e.to_string().contains("selects no node"), "{e}");
        assert!(e.to_string().contains("s.toml:") && e.to_string().contains("boundary.fix.0"), "{e}");
    }

    #[test]
    fn invalid_values_name_the_key_and_its_line() {
        let e = load(PLATE, &["material.youngs_modulus=-1"]).err().unwrap().to_string();
        assert!(e.contains("material.youngs_modulus: -1 Pa is invalid") && e.contains("--set"), "{e}");
        let e = load(&PLATE.replace("thickness = 1e-3", "thickness = 0.0"), &[]).err().unwrap().to_string();
        assert!(e.contains("s.toml:6:1: material.thickness: 0 m is invalid"), "{e}");
        let e = load(&PLATE.replace("dt = 0.01", "dt = nan"), &[]).err().unwrap().to_string();
        assert!(e.contains("stepper.dt: NaN s is invalid"), "{e}");
        let e = load(&PLATE.replace("total = 0.01", "density = -5.0"), &[]).err().unwrap().to_string();
        assert!(e.contains("mass.density: -5 kg/m^3"), "{e}");
        let e = load(PLATE, &["output.track=[4]"]).err().unwrap().to_string();
        assert!(e.contains("tracked node 4 does not exist"), "{e}");
        let e = load(PLATE, &["boundary.fixed_nodes=[0,1,2,3]"]).err().unwrap().to_string();
        assert!(e.contains("no free DOF"), "{e}");
        let e =
            load(&PLATE.replace("[mesh.four_node]", "[mesh]\npath = \"m.txt\"\nfour_node = {}"), &[]).err().unwrap();
        assert!(e.to_string().contains("give exactly one mesh source"), "{e}");
        let e = load(PLATE, &["mesh.path=nope.txt"]).err().unwrap().to_string();
        assert!(e.contains("nope.txt: file not found"), "{e}");
    }
}
