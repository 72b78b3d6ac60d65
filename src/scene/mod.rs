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
    /// The tracked nodes (0-based): `output.track` resolved, in its order.
    pub track: Vec<usize>,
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
    let located = |e: MeshSourceError| loc.invalid(e.key, e.message);
    let (mut mesh, file) = match (spec.generate().map_err(located)?, &spec.path) {
        (Some(mesh), _) => (mesh, None),
        (None, Some(p)) => {
            let full = dir.join(p);
            let mesh =
                io::read_mesh(&full).map_err(|source| SceneError::Mesh { scene: loc.path.to_path_buf(), source })?;
            (mesh, Some(full))
        }
        (None, None) => return Err(loc.invalid("mesh", "no mesh source given")),
    };
    spec.apply_translation(&mut mesh).map_err(located)?;
    Ok((mesh, file))
}

/// A selector used outside `boundary.fix` must not have `axes`.
fn no_axes(sel: &FixSelector, key: &str, loc: &KeyLocator<'_>) -> Result<(), SceneError> {
    match sel.axes {
        Some(_) => Err(loc.invalid(&format!("{key}.axes"), "`axes` applies to boundary.fix only")),
        None => Ok(()),
    }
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
            stepper.steps()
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
    let dt = (scene.integrator.kind == IntegratorKind::ImplicitEuler).then_some(stepper.dt);
    let initial = initial::resolve_initial(&scene.initial, &model, &dir, dt, scene.integrator.kind.is_dynamic(), &loc)?;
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
        track,
        stepper,
        steps,
        out_dir,
    })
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
    }
}
