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

mod initial;
mod locate;
mod overrides;
mod schema;

pub use crate::bc::{Axis, BoundarySpec, FixSelector};
pub use crate::mesh::source::{CapSpec, FourNodeSpec, InlineMesh, MESH_SOURCES, MeshSpec, RectangleSpec, StripSpec};
pub use initial::{InitialSpec, Spin, VelocitySpec};
pub use locate::Location;
pub use overrides::apply_overrides;
pub use schema::{
    IntegratorKind, IntegratorSpec, NodeRef, OutputSpec, PlotComponent, Scene, SceneLoads, ScenePointForce,
};

use crate::energy::Registry;
use crate::io::{self, IoError};
use crate::loads::{Loads, PointForce};
use crate::mesh::TriMesh;
use crate::mesh::source::MeshSourceError;
use crate::model::{MassSpec, Model, ModelError};
use crate::time::StepSettings;
use locate::{KeyLocator, parse_error};
use serde::Deserialize;
use std::path::{Path, PathBuf};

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
    /// The state the run starts from (`[initial]`; default the model's initial state).
    pub initial: crate::model::State,
    /// What a dynamic run continued from a version-2 `initial.state` goes on with beyond
    /// `initial` (the stepper's history and dt-halving level; the adaptive contact stiffness
    /// is already restored into `model`).
    pub resume: Option<crate::io::state_file::Resume>,
    /// The tracked nodes (0-based): `output.track` resolved, in its order.
    pub track: Vec<usize>,
    /// The effective step settings (`end_time` from `integrator.steps` when given).
    pub stepper: StepSettings,
    /// Number of time steps (1 load solve for `static`).
    pub steps: usize,
    /// The output folder.
    pub out_dir: PathBuf,
    /// Parameters that are legal but implausible for this model (a thickness or barrier
    /// distance beyond the model's size): `lamina check` and `lamina run` print them on
    /// stderr, the run goes ahead.
    pub warnings: Vec<String>,
    /// What the run will write (steps, rows, frames, bytes), estimated before it runs.
    pub plan: OutputPlan,
}

impl LoadedScene {
    /// The scene's title as run: `title` (or the file stem) with a solver it names replaced
    /// by the one that runs (`--set integrator.kind=bdf2` turns "vibration, Newmark" into
    /// "vibration, BDF2"; a title naming none gets the solver appended when an override
    /// chose it).
    pub fn title(&self) -> String {
        let base = self.scene.title.clone().unwrap_or_else(|| stem(&self.path));
        as_run_title(&base, self.scene.integrator.kind, self.overrides.iter().any(|o| o.starts_with("integrator.")))
    }
}

/// The names titles use for the solvers, lower case, longest first within a kind.
const SOLVER_WORDS: [(&str, IntegratorKind); 7] = [
    ("implicit euler", IntegratorKind::ImplicitEuler),
    ("implicit_euler", IntegratorKind::ImplicitEuler),
    ("newmark", IntegratorKind::Newmark),
    ("implicit midpoint", IntegratorKind::ImplicitMidpoint),
    ("implicit_midpoint", IntegratorKind::ImplicitMidpoint),
    ("bdf2", IntegratorKind::Bdf2),
    ("static", IntegratorKind::Static),
];

/// How titles name a solver.
fn solver_title(kind: IntegratorKind) -> &'static str {
    match kind {
        IntegratorKind::ImplicitEuler => "implicit Euler",
        IntegratorKind::Newmark => "Newmark",
        IntegratorKind::ImplicitMidpoint => "implicit midpoint",
        IntegratorKind::Bdf2 => "BDF2",
        IntegratorKind::Static => "static",
    }
}

/// `title` with any solver it names (as a whole word) replaced by `kind`'s name; with none
/// named and `chosen` (an override set the integrator), `kind`'s name appended.
fn as_run_title(title: &str, kind: IntegratorKind, chosen: bool) -> String {
    let lower = title.to_ascii_lowercase();
    let is_word = |i: usize, len: usize| {
        let before = lower[..i].chars().next_back().is_none_or(|c| !c.is_alphanumeric());
        let after = lower[i + len..].chars().next().is_none_or(|c| !c.is_alphanumeric());
        before && after
    };
    for (word, named) in SOLVER_WORDS {
        if let Some(i) = lower.match_indices(word).map(|(i, _)| i).find(|&i| is_word(i, word.len())) {
            if named == kind {
                return title.to_string();
            }
            // ASCII lower-casing keeps the byte offsets.
            return format!("{}{}{}", &title[..i], solver_title(kind), &title[i + word.len()..]);
        }
    }
    if chosen { format!("{title}, {}", solver_title(kind)) } else { title.to_string() }
}

fn stem(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into())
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
            let message = e.message().trim().to_string();
            // Name the override that causes it (the first that gives the same error alone),
            // and its key where serde's message does not.
            let culprit = overrides.iter().find(|o| {
                let mut alone: toml::Table = toml::from_str(text).unwrap_or_default();
                apply_overrides(&mut alone, std::slice::from_ref(o)).is_ok()
                    && Scene::deserialize(toml::Value::Table(alone)).is_err_and(|e2| e2.message().trim() == message)
            });
            let (set, message) = match culprit {
                Some(o) => {
                    let key = o.split_once('=').map_or(o.as_str(), |(k, _)| k.trim());
                    let hint = match (message.contains("wanted exactly 1 element"), key.starts_with("mass")) {
                        (true, true) => {
                            " (expected exactly one of mass.total (kg), mass.density (kg/m^3), mass.nodal (kg per node))"
                        }
                        (true, false) => " (expected a table with exactly one of its alternatives)",
                        _ => "",
                    };
                    let message = if message.contains(key) { message } else { format!("{key}: {message}{hint}") };
                    (o.clone(), message)
                }
                None => (overrides.join(" --set "), message),
            };
            Err(SceneError::Parse {
                location: Box::new(Location { file: path.to_path_buf(), line: None, column: None, set: Some(set) }),
                message,
            })
        }
    }
}

fn finite_positive(loc: &KeyLocator<'_>, key: &str, v: f64, unit: &str) -> Result<(), SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(loc.invalid(key, format!("{v} {unit} is invalid: expected a finite value > 0")))
    }
}

/// The number of steps of a dynamic run: `end_time / dt`, which must be a whole number (to
/// 1e-9 of a step) so that the run ends at `end_time` exactly; otherwise a message with the
/// neighbouring end times (a run never stops short of, or past, the end time it was given).
fn whole_steps(s: &StepSettings) -> Result<usize, String> {
    let n = s.end_time / s.dt;
    let k = n.round();
    if (n - k).abs() <= 1e-9 * k.max(1.0) {
        return Ok(k as usize);
    }
    let (lo, hi) = (n.floor(), n.ceil());
    let lower =
        if lo >= 1.0 { format!("{} s ({lo} steps) or ", crate::time::format_number(lo * s.dt)) } else { String::new() };
    Err(format!(
        "{} s is not a whole number of steps of dt = {} s ({n:.6} steps): expected end_time = k dt, e.g. {lower}{} s ({hi} steps), or integrator.steps = k",
        crate::time::format_number(s.end_time),
        crate::time::format_number(s.dt),
        crate::time::format_number(hi * s.dt)
    ))
}

/// Build the mesh of a scene (`dir`: the scene's folder, for relative paths). Returns the
/// mesh and the file read, if any.
fn build_mesh(spec: &MeshSpec, dir: &Path, loc: &KeyLocator<'_>) -> Result<(TriMesh, Option<PathBuf>), SceneError> {
    let located = |e: MeshSourceError| loc.invalid(e.key, e.message);
    let (mut mesh, file) = match (spec.generate().map_err(located)?, &spec.path) {
        (Some(mesh), _) => (mesh, None),
        (None, Some(p)) => {
            let full = dir.join(p);
            let mesh = io::read_mesh(&full).map_err(|source| match (&source, external_mesh(&full)) {
                (IoError::NotFound { .. }, Some(hint)) => {
                    loc.invalid("mesh.path", format!("{}: file not found; {hint}", full.display()))
                }
                _ => SceneError::Mesh { scene: loc.path.to_path_buf(), source },
            })?;
            (mesh, Some(full))
        }
        (None, None) => return Err(loc.invalid("mesh", "no mesh source given")),
    };
    spec.apply_translation(&mut mesh).map_err(located)?;
    Ok((mesh, file))
}

/// Meshes of other simulators that lamina's scenes use but do not ship (their licence is not
/// lamina's): file name, where it comes from, its licence.
const EXTERNAL_MESHES: [(&str, &str, &str); 2] = [
    (
        "equilateral_mesh_40.txt",
        "tests/resources/shell_cantilever/equilateral_mesh_40.txt of Py-DiSMech (https://github.com/StructuresComp/dismech-python)",
        "GPL-3.0",
    ),
    (
        "random_mesh_30.txt",
        "tests/resources/square_plate/random_mesh_30.txt of Py-DiSMech (https://github.com/StructuresComp/dismech-python)",
        "GPL-3.0",
    ),
];

/// For a missing mesh file that is one of [`EXTERNAL_MESHES`]: where to get it and what to do.
fn external_mesh(path: &Path) -> Option<String> {
    let name = path.file_name()?.to_str()?;
    let (_, origin, licence) = EXTERNAL_MESHES.iter().find(|(n, _, _)| *n == name)?;
    Some(format!(
        "this mesh is not part of lamina: it is {origin}, under {licence}, and so is not copied into lamina's repository; download that file to {} (lamina's DisMech scenes look in ../shared/meshes/ beside the repository), or point mesh.path at your copy",
        path.display()
    ))
}

/// A selector used outside `boundary.fix` must not have `axes`.
fn no_axes(sel: &FixSelector, key: &str, loc: &KeyLocator<'_>) -> Result<(), SceneError> {
    match sel.axes {
        Some(_) => Err(loc.invalid(&format!("{key}.axes"), "`axes` applies to boundary.fix only")),
        None => Ok(()),
    }
}

/// What a run of a scene will write, estimated before it runs (`lamina check` prints it; a
/// plan past `output.max_frames` or `output.max_bytes` is refused).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutputPlan {
    /// Time steps (1 load solve for `static`).
    pub steps: usize,
    /// Rows of each CSV table (trajectory, energy, reactions): the initial state, every
    /// `output.every`-th step and the last.
    pub rows: usize,
    /// VTU frames (0 without `output.frames`): the initial state, every
    /// `output.frame_every`-th step and the last.
    pub frames: usize,
    /// Bytes of one frame (estimate: the positions, displacements and velocities of every
    /// node, the connectivity and one cell field per term, base64 or ASCII text).
    pub frame_bytes: f64,
    /// Bytes of the obstacles' series in all (estimate, [`crate::io::obstacles`]: every
    /// frame of a moving obstacle, one surface of a static one); 0 without obstacles or
    /// frames.
    pub obstacle_bytes: f64,
    /// Bytes in all (estimate).
    pub bytes: f64,
}

impl OutputPlan {
    /// The plan of a run of `steps` steps of `model` with outputs `out` and `tracked` nodes.
    pub fn new(out: &OutputSpec, model: &Model, steps: usize, tracked: usize) -> Self {
        let grid = |every: usize| steps / every.max(1) + 2;
        let rows = grid(out.every);
        let frames = if out.frames { grid(out.frame_every) } else { 0 };
        let (nodes, triangles) = (model.n_nodes() as f64, model.mesh().triangles.len() as f64);
        let fields = model.terms().len() as f64 + 3.0;
        // Raw bytes: 9 doubles per node, 3 + 1 ids and a type byte and the fields per triangle.
        let raw = nodes * 9.0 * 8.0 + triangles * (4.0 * 8.0 + 1.0 + fields * 8.0);
        let text = match out.vtu_format {
            crate::io::vtu::VtuFormat::Ascii => 2.5,
            _ => 4.0 / 3.0,
        };
        let frame_bytes = raw * text + 2048.0;
        // CSV rows: ~25 bytes a number.
        let row_bytes = 25.0
            * ((if out.trajectory { 6.0 * tracked as f64 } else { 0.0 })
                + (if out.energy { model.terms().len() as f64 + 8.0 } else { 0.0 })
                + 6.0 * 2.0);
        let obstacle_bytes = crate::io::obstacles::planned_obstacle_bytes(model.terms(), frames, out.vtu_format);
        let bytes = frames as f64 * frame_bytes + obstacle_bytes + rows as f64 * row_bytes;
        Self { steps, rows, frames, frame_bytes, obstacle_bytes, bytes }
    }

    /// One line for `check` (and `run`, for a large plan): steps, rows, frames and the
    /// estimated bytes.
    pub fn describe(&self) -> String {
        let mb = |b: f64| match b {
            b if b < 1e6 => format!("{:.1} kB", b / 1e3),
            b if b < 1e9 => format!("{:.1} MB", b / 1e6),
            b => format!("{:.2} GB", b / 1e9),
        };
        let obstacles =
            if self.obstacle_bytes > 0.0 { format!(", obstacles ~{}", mb(self.obstacle_bytes)) } else { String::new() };
        format!(
            "{} steps: {} rows per CSV table, {} VTU frames (~{} each){obstacles}, ~{} in all",
            self.steps,
            self.rows,
            self.frames,
            mb(self.frame_bytes),
            mb(self.bytes)
        )
    }

    /// Whether a run should say its plan before it starts (more than 10 000 frames or 1 GB).
    pub fn is_large(&self) -> bool {
        self.frames > 10_000 || self.bytes > 1e9
    }

    /// The refusal of a plan past the scene's bounds: `(key, message)`.
    fn check(&self, out: &OutputSpec) -> Result<(), (&'static str, String)> {
        let gb = |b: f64| format!("{:.3} GB", b / 1e9);
        if self.frames > out.max_frames {
            let every = (self.steps / out.max_frames.max(1)).max(1) + 1;
            return Err((
                "output.frame_every",
                format!(
                    "{} steps with a frame every {} steps plan {} VTU frames (~{}), more than output.max_frames = {}: expected output.frame_every >= {every}, output.frames = false, or a larger output.max_frames to ask for it",
                    self.steps,
                    out.frame_every,
                    self.frames,
                    gb(self.frames as f64 * self.frame_bytes),
                    out.max_frames
                ),
            ));
        }
        if self.bytes > out.max_bytes {
            return Err((
                "output.every",
                format!(
                    "{} steps plan {} frames{} and {} CSV rows, ~{} in all, more than output.max_bytes = {}: expected a larger output.frame_every or output.every (rows every N steps), fewer outputs (output.frames, output.trajectory, output.energy = false), or a larger output.max_bytes to ask for it",
                    self.steps,
                    self.frames,
                    if self.obstacle_bytes > 0.0 {
                        format!(" (and the obstacles' series, ~{})", gb(self.obstacle_bytes))
                    } else {
                        String::new()
                    },
                    self.rows,
                    gb(self.bytes),
                    gb(out.max_bytes)
                ),
            ));
        }
        Ok(())
    }
}

/// Warnings about legal but implausible length parameters of `model` (`thickness` its
/// material's): a thickness beyond half the model's size (the mesh's largest bounding-box
/// extent) or a barrier distance `d_hat` beyond a tenth of it.
fn plausibility_warnings(model: &Model, thickness: f64) -> Vec<String> {
    let (lo, hi) = model.mesh().bounding_box();
    let size = (hi - lo).max();
    let mut w = Vec::new();
    if size.is_nan() || size <= 0.0 {
        return w;
    }
    let size_text = crate::time::format_number(size);
    if thickness / size > 0.5 {
        w.push(format!(
            "material.thickness = {} m is {:.3} x the model's size ({size_text} m, its largest extent): a plate or shell model wants h much smaller than the size (h / size < 0.5; typical 1e-3 to 1e-1); is it in m?",
            crate::time::format_number(thickness),
            thickness / size
        ));
    }
    for (k, (t, rec)) in model.terms().iter().zip(model.term_records()).enumerate() {
        if let Some(d) = rec.params.get("d_hat").and_then(|v| v.as_f64())
            && d / size > 0.1
        {
            w.push(format!(
                "terms.{k}.d_hat = {} m ({}) is {:.3} x the model's size ({size_text} m): barriers act across most of the model (d_hat / size < 0.1 expected, IPC's default 1e-3 of the diagonal); is it in m?",
                crate::time::format_number(d),
                t.name(),
                d / size
            ));
        }
    }
    w
}

/// The first of `moved` that the boundary also fixes, as a message naming the node and the
/// fixing key (`boundary.fix.J`, `boundary.fixed_nodes` or `boundary.fixed_dofs`).
fn fixed_and_moved(spec: &BoundarySpec, selected: &[Vec<usize>], moved: &[usize]) -> Option<String> {
    for &i in moved {
        let by = if let Some(j) = selected.iter().position(|s| s.contains(&i)) {
            format!("boundary.fix.{j}")
        } else if spec.fixed_nodes.contains(&i) {
            "boundary.fixed_nodes".to_string()
        } else if (0..3).any(|c| spec.fixed_dofs.contains(&(3 * i + c))) {
            "boundary.fixed_dofs".to_string()
        } else {
            continue;
        };
        return Some(format!(
            "node {i} is both moved here and fixed by {by}: a moved node is already held on its path (and a fix would report a reaction that is not there); remove the node from one of the two selectors"
        ));
    }
    None
}

/// `output.track` as node ids, in order (a selector's nodes in its own order).
fn resolve_track(track: &[NodeRef], mesh: &TriMesh, loc: &KeyLocator<'_>) -> Result<Vec<usize>, SceneError> {
    let n = mesh.n_nodes();
    let mut ids = Vec::new();
    for (k, r) in track.iter().enumerate() {
        match r {
            NodeRef::Id(i) if *i >= n => {
                return Err(loc.invalid(
                    "output.track",
                    format!(
                        "tracked node {i} does not exist: the mesh has {n} nodes (0-based ids 0 to {})",
                        n.saturating_sub(1)
                    ),
                ));
            }
            NodeRef::Id(i) => ids.push(*i),
            NodeRef::Select(sel) => {
                let key = format!("output.track.{k}");
                no_axes(sel, &key, loc)?;
                ids.extend(sel.select(mesh, &key).map_err(|e| loc.invalid(&e.key, e.message))?);
            }
        }
    }
    Ok(ids)
}

/// The scene's loads with each point force's selector resolved into one force per node.
fn resolve_loads(l: &SceneLoads, mesh: &TriMesh, loc: &KeyLocator<'_>) -> Result<Loads, SceneError> {
    let mut point_forces = Vec::new();
    for (k, pf) in l.point_forces.iter().enumerate() {
        let key = format!("loads.point_forces.{k}");
        let nodes = match (pf.node, &pf.select) {
            (Some(i), None) => vec![i],
            (None, Some(sel)) => {
                let key = format!("{key}.select");
                no_axes(sel, &key, loc)?;
                sel.select(mesh, &key).map_err(|e| loc.invalid(&e.key, e.message))?
            }
            _ => return Err(loc.invalid(&key, "give exactly one of `node` (an id) and `select` (a selector)")),
        };
        if let Some(p) = &pf.profile {
            p.validate().map_err(|m| loc.invalid(&format!("{key}.profile"), m))?;
        }
        point_forces.extend(nodes.into_iter().map(|node| PointForce {
            node,
            force: pf.force,
            profile: pf.profile.clone(),
        }));
    }
    for (key, p) in
        [("loads.gravity_profile", &l.gravity_profile), ("loads.surface_load_profile", &l.surface_load_profile)]
    {
        if let Some(p) = p {
            p.validate().map_err(|m| loc.invalid(key, m))?;
        }
    }
    Ok(Loads {
        gravity: l.gravity,
        point_forces,
        surface_load: l.surface_load,
        gravity_profile: l.gravity_profile.clone(),
        surface_load_profile: l.surface_load_profile.clone(),
    })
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
    load_scene_text(&text, path, overrides, out, registry)
}

/// [`load_scene`] of a scene's `text` (TOML) given in memory: `path` names it in messages
/// (`path:line:column`) and its folder is where relative files (mesh, initial state,
/// output folder) are found, as for a file at `path`.
pub fn load_scene_text(
    text: &str,
    path: &Path,
    overrides: &[String],
    out: Option<&Path>,
    registry: &Registry,
) -> Result<LoadedScene, SceneError> {
    let text = text.to_string();
    let mut scene = parse_scene(&text, path, overrides)?;
    let loc = KeyLocator::new(path, &text, overrides);
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();

    // Settings that need no mesh.
    if let Err(e) = scene.material.validate() {
        let value = match e.field.unit() {
            "" => e.value.to_string(),
            unit => format!("{} {unit}", e.value),
        };
        return Err(loc.invalid(e.field.key(), format!("{value} is invalid: expected {}", e.field.expected())));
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
    scene.stepper.parallel = scene.parallel;
    scene.statics.parallel = scene.parallel;
    let mut stepper = scene.stepper;
    match scene.integrator.scheme() {
        Ok(scheme) => stepper.scheme = scheme.unwrap_or_default(),
        Err((key, msg)) => return Err(loc.invalid(key, msg)),
    }
    scene.stepper.scheme = stepper.scheme;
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
        } else if msg.contains("integrator.beta") {
            "integrator.beta"
        } else if msg.contains("integrator.gamma") {
            "integrator.gamma"
        } else if msg.contains("damping =") {
            "stepper.damping"
        } else if msg.contains("adaptive.tol") {
            "stepper.adaptive.tol"
        } else if msg.contains("max_dt_halvings") {
            "stepper.max_dt_halvings"
        } else if msg.contains("newton") {
            "stepper.newton"
        } else {
            "stepper"
        };
        loc.invalid(key, msg)
    })?;
    scene.statics.validate().map_err(|e| {
        let msg = e.to_string();
        let key = if msg.contains("newton") {
            "static.newton"
        } else if msg.contains("max_load_cuts") {
            "static.max_load_cuts"
        } else if msg.contains("time =") {
            "static.time"
        } else {
            "static.load_steps"
        };
        loc.invalid(key, msg)
    })?;
    let steps = match scene.integrator.kind {
        IntegratorKind::Static => 1,
        kind => {
            if scene.mass.is_none() {
                return Err(loc.invalid(
                    "mass",
                    format!("{} needs a mass: give [mass] total = .. (kg) or density = .. (kg/m^3)", kind.name()),
                ));
            }
            whole_steps(&stepper).map_err(|m| loc.invalid("stepper.end_time", m))?
        }
    };
    if scene.output.every == 0 {
        return Err(loc.invalid("output.every", "0 is invalid: expected >= 1"));
    }
    if !(scene.output.displacement_scale.is_finite() && scene.output.displacement_scale > 0.0) {
        return Err(loc.invalid(
            "output.displacement_scale",
            format!("{} is invalid: expected a finite number > 0", scene.output.displacement_scale),
        ));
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
        Some(f) => SceneError::Mesh {
            scene: path.to_path_buf(),
            source: IoError::Mesh { path: f.clone(), source: e.one_based() },
        },
        None => loc.invalid("mesh", e.to_string()),
    })?;
    let track = resolve_track(&scene.output.track, &mesh, &loc)?;
    let (boundary, selected) = scene.boundary.resolve(&mesh).map_err(|e| loc.invalid(&e.key, e.message))?;
    let loads = resolve_loads(&scene.loads, &mesh, &loc)?;
    let mut motions = Vec::new();
    for (k, spec) in scene.boundary.moves.iter().enumerate() {
        let m = crate::motion::Motion::resolve(spec, &mesh, &format!("boundary.move.{k}"))
            .map_err(|e| loc.invalid(&e.key, e.message))?;
        if let Some(clash) = fixed_and_moved(&scene.boundary, &selected, &m.nodes) {
            return Err(loc.invalid(&format!("boundary.move.{k}"), clash));
        }
        motions.push(m);
    }

    // The model.
    let mut b = Model::builder(mesh, scene.material)
        .registry(registry.clone())
        .dir(&dir)
        .terms(&scene.terms)
        .boundary(boundary)
        .loads(loads);
    for m in motions {
        b = b.motion(m);
    }
    if let Some(mass) = &scene.mass {
        b = b.mass(mass.clone());
    }
    let model = b.build().map_err(|source| {
        let key = source.key();
        SceneError::Model { location: Box::new(loc.locate(&key)), key, source: Box::new(source) }
    })?;
    if !(scene.output.max_bytes.is_finite() && scene.output.max_bytes > 0.0) {
        return Err(loc.invalid(
            "output.max_bytes",
            format!("{} is invalid: expected a finite number of bytes > 0", scene.output.max_bytes),
        ));
    }
    let plan = OutputPlan::new(&scene.output, &model, steps, track.len());
    plan.check(&scene.output).map_err(|(k, m)| loc.invalid(k, m))?;
    let dt = scene.integrator.kind.is_dynamic().then_some(stepper.dt);
    let initial = initial::resolve_initial(&scene.initial, &model, &dir, dt, scene.integrator.kind.is_dynamic(), &loc)?;
    check_start(&scene, &model, &initial, dt.is_some(), &loc)?;
    let dynamic = dt.map(|dt| (stepper.scheme, dt));
    let resume = initial::resolve_continuation(&scene.initial, &model, &dir, dynamic, &initial, &loc)?;
    let warnings = plausibility_warnings(&model, scene.material.thickness);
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
        initial,
        resume,
        track,
        stepper,
        steps,
        out_dir,
        warnings,
        plan,
    })
}

/// Every start is checked once before the first step (issue 22 item 4): the terms' start
/// checks ([`Model::check_start`]: intersecting triangles, gaps at or below 0, obstacles
/// at their start time: `initial.time` for a dynamic run, `static.time` for a static one)
/// at the initial state, reported as a scene error (exit 2) under the key of where the start
/// came from: `initial.state`, `initial.vtu`, or `mesh` (the mesh at rest, moved nodes at
/// t = 0).
fn check_start(
    scene: &Scene,
    model: &Model,
    initial: &crate::model::State,
    dynamic: bool,
    loc: &KeyLocator<'_>,
) -> Result<(), SceneError> {
    let t = if dynamic { initial.time } else { scene.statics.time };
    let Err(e) = model.check_start(&initial.q, t) else { return Ok(()) };
    let (key, what) = match (&scene.initial.state, &scene.initial.vtu) {
        (Some(p), _) => ("initial.state", format!("the state {}", p.display())),
        (None, Some(p)) => ("initial.vtu", format!("the frame {}", p.display())),
        (None, None) => ("mesh", "the mesh".to_string()),
    };
    Err(loc.invalid(key, format!("{what} is not an admissible start at t = {t} s: {e}")))
}

/// The seed's 4-node plate as a scene (5 s of implicit Euler, node 3 tracked): the fixture
/// of the scene and run tests.
#[cfg(test)]
pub(crate) const SEED_PLATE_SCENE: &str = r#"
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::default_terms;

    const PLATE: &str = SEED_PLATE_SCENE;

    fn p() -> &'static Path {
        Path::new("s.toml")
    }

    /// Issue 21 item 16: titles name the solver that runs.
    #[test]
    fn titles_name_the_solver_as_run() {
        let t = |title: &str, kind, chosen| as_run_title(title, kind, chosen);
        assert_eq!(t("vibration, Newmark", IntegratorKind::Bdf2, true), "vibration, BDF2");
        assert_eq!(t("Implicit Euler drop", IntegratorKind::Newmark, true), "Newmark drop");
        assert_eq!(t("vibration, Newmark", IntegratorKind::Newmark, false), "vibration, Newmark");
        // Whole words only: "statics lab" names no solver.
        assert_eq!(t("statics lab", IntegratorKind::Bdf2, true), "statics lab, BDF2");
        assert_eq!(t("plate", IntegratorKind::Bdf2, false), "plate");
    }

    #[test]
    fn whole_steps_refuses_a_remainder_and_accepts_rounding() {
        let s = |dt: f64, end_time: f64| StepSettings { dt, end_time, ..StepSettings::default() };
        assert_eq!(whole_steps(&s(0.1, 0.3)), Ok(3));
        assert_eq!(whole_steps(&s(0.01, 0.0)), Ok(0));
        let e = whole_steps(&s(0.7, 1.0)).unwrap_err();
        assert!(e.contains("0.7 s (1 steps) or 1.4 s (2 steps)"), "{e}");
    }

    #[test]
    fn parses_with_defaults_and_overrides() {
        let s = parse_scene(PLATE, p(), &[]).unwrap();
        assert_eq!(s.material.youngs_modulus, 1e7);
        assert_eq!(s.terms, default_terms());
        assert_eq!(s.stepper.steps(), 500);
        assert_eq!(s.output.track, vec![NodeRef::Id(3)]);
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
        assert_eq!(s.stepper.newton.criterion, crate::solve::Criterion::SumThenUpdate);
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

    /// The seed plate on a 5 x 3 rectangle (0.04 x 0.02 m: node j 5 + i at (0.01 i, 0.01 j)),
    /// with `track`, `point_forces` and an extra `[[boundary.fix]]` block.
    fn rectangle_with(track: &str, point_forces: &str, fix: &str) -> String {
        PLATE
            .replace("[mesh.four_node]", "[mesh.rectangle]\nnx = 5\nny = 3\nlx = 0.04\nly = 0.02")
            .replace("[boundary]\nfixed_nodes = [0, 1, 2]", &format!("[boundary]\nfixed_nodes = [0]\n{fix}"))
            .replace(
                "gravity = [0.0, 0.0, -9.81]",
                &format!("gravity = [0.0, 0.0, -9.81]\npoint_forces = {point_forces}"),
            )
            .replace("track = [3]", &format!("track = {track}"))
    }

    #[test]
    fn track_point_forces_and_fix_take_selectors() {
        let text = rectangle_with(
            "[3, { x_min = 0.04 }, { near = [0.022, 0.011, 0.0], count = 2 }]",
            "[{ node = 2, force = [0.0, 0.0, -1e-3] }, { select = { x_min = 0.04 }, force = [0.0, 0.0, -2e-3] }]",
            "[[boundary.fix]]\nnear = [0.0, 0.0, 0.0]\ncount = 3",
        );
        let s = load(&text, &[]).unwrap();
        // Ids first, a box by id, `near` by distance: 7 at 2.2 mm, 8 at 8.1 mm.
        assert_eq!(s.track, vec![3, 4, 9, 14, 7, 8]);
        // Nodes 1 and 5 tie at 10 mm from the origin: ties by id.
        assert_eq!(s.selected, vec![vec![0, 1, 5]]);
        assert_eq!(s.model.boundary().fixed_nodes, vec![0, 1, 5]);
        // The selected force is applied to each selected node, not split.
        let pf: Vec<(usize, [f64; 3])> = s.model.loads().point_forces.iter().map(|p| (p.node, p.force)).collect();
        assert_eq!(
            pf,
            vec![(2, [0.0, 0.0, -1e-3]), (4, [0.0, 0.0, -2e-3]), (9, [0.0, 0.0, -2e-3]), (14, [0.0, 0.0, -2e-3])]
        );
    }

    #[test]
    fn bad_selectors_in_track_and_point_forces_are_located() {
        let none = "[{ node = 1, force = [0.0, 0.0, -1e-3] }]";
        let e = load(&rectangle_with("[3, { x_min = 1.0 }]", none, ""), &[]).err().unwrap().to_string();
        assert!(e.contains("s.toml:28:13: output.track.1: selector (x >= 1) selects no node"), "{e}");
        let e = load(&rectangle_with("[{ x_mn = 0.1 }]", none, ""), &[]).err().unwrap().to_string();
        assert!(e.contains("s.toml:28:12: unknown field `x_mn`"), "{e}");
        let e = load(&rectangle_with("[{ x_min = 0.01, axes = [\"z\"] }]", none, ""), &[]).err().unwrap().to_string();
        assert!(e.contains("output.track.0.axes: `axes` applies to boundary.fix only"), "{e}");
        let e = load(&rectangle_with("[3]", "[{ select = { y_min = 0.5 }, force = [0.0, 0.0, 1.0] }]", ""), &[])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("s.toml:21:19: loads.point_forces.0.select: selector (y >= 0.5) selects no node"), "{e}");
        let both = "[{ node = 1, select = { x_min = 0.0 }, force = [0.0, 0.0, 1.0] }]";
        let e = load(&rectangle_with("[3]", both, ""), &[]).err().unwrap().to_string();
        assert!(
            e.contains("s.toml:21:17: loads.point_forces.0: give exactly one of `node` (an id) and `select`"),
            "{e}"
        );
        let e = load(&rectangle_with("[{ near = [0.0, 0.0, 0.0], count = 0 }]", none, ""), &[]).err().unwrap();
        assert!(e.to_string().contains("output.track.0.count: 0 is invalid: expected >= 1"), "{e}");
        let e = load(&rectangle_with("[{ x_min = 0.0, count = 2 }]", none, ""), &[]).err().unwrap();
        assert!(e.to_string().contains("output.track.0.count: `count` goes with `near = [x, y, z]`"), "{e}");
    }

    #[test]
    fn invalid_values_name_the_key_and_its_line() {
        let e = load(PLATE, &["material.poisson_ratio=0.6"]).err().unwrap().to_string();
        assert!(
            e.contains("material.poisson_ratio: 0.6 is invalid: expected a finite value with -1 < nu <= 0.5"),
            "{e}"
        );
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
        // Issue 21 item 19: a DisMech mesh that is not there says where it comes from.
        let e = load(PLATE, &["mesh.path=\"elsewhere/equilateral_mesh_40.txt\""]).err().unwrap().to_string();
        assert!(e.contains("equilateral_mesh_40.txt: file not found"), "{e}");
        assert!(e.contains("StructuresComp/dismech-python") && e.contains("GPL-3.0"), "{e}");
        assert!(e.contains("mesh.path"), "{e}");
    }
}
