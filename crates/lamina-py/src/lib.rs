//! lamina from Python (module `lamina._lamina`, re-exported by the `lamina` package): a
//! scene read from a TOML file or a dict with the CLI's keys and located errors, built into
//! a simulation stepped from Python, its state as numpy arrays (m, m/s, SI throughout).
//!
//! Nothing is implemented twice: scenes are read by [`lamina::scene::load_scene_text`],
//! steps are [`lamina::time::Stepper::step`] (static scenes [`lamina::time::StaticSolver`]),
//! output folders are [`lamina::app::run::run_scene`]'s. The GIL is released while the
//! physics runs; `run` checks for Ctrl-C between steps.

use lamina::energy::Registry;
use lamina::model::State;
use lamina::scene::IntegratorKind;
use lamina::scene::{LoadedScene, load_scene_text};
use lamina::time::{Continuation, StaticSolver, Stepper};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods, ToPyArray};
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::PathBuf;

pyo3::create_exception!(
    _lamina,
    SceneError,
    PyException,
    "A scene that cannot be read or built (the message says where)."
);
pyo3::create_exception!(
    _lamina,
    SolveError,
    PyException,
    "A step or static solve that failed (the message says what to try)."
);

/// A Python value (number, bool, string, list, dict) as a TOML value.
fn to_toml(v: &Bound<'_, PyAny>, key: &str) -> PyResult<toml::Value> {
    if let Ok(b) = v.extract::<bool>() {
        return Ok(toml::Value::Boolean(b));
    }
    if v.is_instance_of::<pyo3::types::PyInt>() {
        return Ok(toml::Value::Integer(v.extract::<i64>()?));
    }
    if let Ok(f) = v.extract::<f64>() {
        return Ok(toml::Value::Float(f));
    }
    if let Ok(s) = v.extract::<String>() {
        return Ok(toml::Value::String(s));
    }
    if let Ok(d) = v.downcast::<PyDict>() {
        return Ok(toml::Value::Table(to_table(d, key)?));
    }
    if let Ok(it) = v.try_iter() {
        let mut a = Vec::new();
        for (i, x) in it.enumerate() {
            a.push(to_toml(&x?, &format!("{key}[{i}]"))?);
        }
        return Ok(toml::Value::Array(a));
    }
    Err(SceneError::new_err(format!(
        "{key}: a {} is not a scene value (expected a number, bool, string, list or dict)",
        v.get_type().name()?
    )))
}

fn to_table(d: &Bound<'_, PyDict>, prefix: &str) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let k: String = k.extract().map_err(|_| SceneError::new_err(format!("{prefix}: keys must be strings")))?;
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        t.insert(k, to_toml(&v, &key)?);
    }
    Ok(t)
}

/// `set={"stepper.dt": 1e-3}` as the CLI's `--set key=value` overrides.
fn overrides(set: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<String>> {
    let mut out = Vec::new();
    if let Some(d) = set {
        for (k, v) in d.iter() {
            let k: String = k.extract().map_err(|_| SceneError::new_err("set: keys must be dotted strings"))?;
            out.push(format!("{k}={}", to_toml(&v, &k)?));
        }
    }
    Ok(out)
}

/// A scene: a TOML text with its name (for messages) and folder (for relative files), and
/// the `set` overrides. Checked when made; each [`Scene::build`] makes a fresh simulation.
#[pyclass(module = "lamina", frozen)]
#[derive(Clone)]
pub struct Scene {
    text: String,
    path: PathBuf,
    overrides: Vec<String>,
}

impl Scene {
    fn load(&self) -> PyResult<LoadedScene> {
        load_scene_text(&self.text, &self.path, &self.overrides, None, &Registry::builtin())
            .map_err(|e| SceneError::new_err(e.to_string()))
    }
}

#[pymethods]
impl Scene {
    /// The scene in the TOML file `path`, with `set` overrides (`{"stepper.dt": 1e-3}`, the
    /// CLI's `--set`). Raises `SceneError` with the CLI's located message.
    #[staticmethod]
    #[pyo3(signature = (path, set = None))]
    fn from_toml(path: PathBuf, set: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| SceneError::new_err(format!("{}: cannot read the scene: {e}", path.display())))?;
        let s = Self { text, path, overrides: overrides(set)? };
        s.load()?;
        Ok(s)
    }

    /// The scene given as a dict of the same keys as a TOML scene file; relative files are
    /// found in `dir` (default the current folder), messages name `<dict>`.
    #[staticmethod]
    #[pyo3(signature = (d, set = None, dir = None))]
    fn from_dict(d: &Bound<'_, PyDict>, set: Option<&Bound<'_, PyDict>>, dir: Option<PathBuf>) -> PyResult<Self> {
        let table = to_table(d, "")?;
        let text = toml::to_string(&table).map_err(|e| SceneError::new_err(format!("<dict>: {e}")))?;
        let path = dir.unwrap_or_default().join("<dict>");
        let s = Self { text, path, overrides: overrides(set)? };
        s.load()?;
        Ok(s)
    }

    /// The scene in the TOML file `path` started from the state file `state` (written by
    /// `Sim.write_state` or `lamina run`): `initial.state` set to it, so a dynamic run goes on
    /// with the scheme's history the file carries.
    #[staticmethod]
    #[pyo3(signature = (path, state, set = None))]
    fn from_state(path: PathBuf, state: PathBuf, set: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut s = Self::from_toml(path, set)?;
        let state = std::path::absolute(&state).unwrap_or(state);
        s.overrides.push(format!("initial.state={}", toml::Value::String(state.display().to_string())));
        s.load()?;
        Ok(s)
    }

    /// The scene as TOML text (after `from_dict`: what was read).
    #[getter]
    fn toml(&self) -> &str {
        &self.text
    }

    /// A new simulation at the scene's start state.
    fn build(&self) -> PyResult<Sim> {
        Sim::new(self.clone(), self.load()?)
    }

    /// Run the scene to its end as `lamina run` does, writing its output folder (`out`, default
    /// the scene's `output.dir`); returns `summary.json` as text. Raises `SolveError` if the run
    /// failed (the folder says so too).
    #[pyo3(signature = (out = None))]
    fn run_to_folder(&self, py: Python<'_>, out: Option<PathBuf>) -> PyResult<String> {
        let scene = load_scene_text(&self.text, &self.path, &self.overrides, out.as_deref(), &Registry::builtin())
            .map_err(|e| SceneError::new_err(e.to_string()))?;
        let cancel = std::sync::atomic::AtomicBool::new(false);
        struct Quiet;
        impl lamina::app::run::RunObserver for Quiet {}
        let r = py.allow_threads(|| lamina::app::run::run_scene(&scene, &cancel, &mut Quiet));
        let summary = scene.out_dir.join("summary.json");
        match r {
            Ok(_) => std::fs::read_to_string(&summary)
                .map_err(|e| SolveError::new_err(format!("{}: {e}", summary.display()))),
            Err(e) => Err(SolveError::new_err(e.to_string())),
        }
    }
}

enum Solver {
    Dynamic(Box<Stepper>),
    Static(Box<StaticSolver>),
}

/// A simulation: the model of a scene, its solver and its state.
#[pyclass(module = "lamina")]
pub struct Sim {
    source: Scene,
    scene: LoadedScene,
    state: State,
    solver: Solver,
}

/// The first `n` nodes' entries of `x` (3 per node) as a new `(n, 3)` array.
fn nodal_array<'py>(py: Python<'py>, x: &[f64], n: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
    x[..3 * n].to_pyarray(py).reshape([n, 3])
}

fn solve_error(e: impl std::fmt::Display) -> PyErr {
    SolveError::new_err(e.to_string())
}

impl Sim {
    fn new(source: Scene, scene: LoadedScene) -> PyResult<Self> {
        let state = scene.initial.clone();
        let solver = Self::solver(&scene, &state, scene.resume.as_ref().map(|r| &r.stepper))?;
        Ok(Self { source, scene, state, solver })
    }

    /// The scene's solver at `state`, going on with the scheme's history `resume` (that of
    /// `state`; it must have the stepper's scheme and `dt`).
    fn solver(scene: &LoadedScene, state: &State, resume: Option<&Continuation>) -> PyResult<Solver> {
        Ok(match scene.scene.integrator.kind {
            IntegratorKind::Static => {
                Solver::Static(Box::new(StaticSolver::new(&scene.model, scene.scene.statics).map_err(solve_error)?))
            }
            _ => {
                let mut s = Stepper::new(&scene.model, scene.stepper).map_err(solve_error)?;
                if let Some(c) = resume {
                    s.resume(state, c).map_err(solve_error)?;
                }
                Solver::Dynamic(Box::new(s))
            }
        })
    }

    fn nodes(&self) -> usize {
        self.scene.model.n_nodes()
    }

    /// One step (dynamic) or the load steps to full load (static), GIL released.
    fn advance(&mut self, py: Python<'_>) -> PyResult<StepReport> {
        let Self { scene, state, solver, .. } = self;
        let model = &scene.model;
        match solver {
            Solver::Dynamic(stepper) => {
                let s = py.allow_threads(|| stepper.step(model, state)).map_err(solve_error)?;
                Ok(StepReport {
                    step: state.step,
                    time: state.time,
                    dt: s.dt,
                    substeps: s.substeps,
                    dt_halvings: s.dt_halvings,
                    newton_iterations: s.newton.iterations,
                    residual: s.newton.final_residual(),
                })
            }
            Solver::Static(solver) => {
                if state.step >= 1 {
                    return Err(SolveError::new_err("a static scene is solved in one step: it is solved already"));
                }
                let mut q = state.q.clone();
                let r = py.allow_threads(|| solver.solve(model, &mut q)).map_err(solve_error)?;
                state.q = q;
                state.step = 1;
                state.time = 1.0;
                Ok(StepReport {
                    step: 1,
                    time: 1.0,
                    dt: 1.0,
                    substeps: r.load_steps.len(),
                    dt_halvings: r.load_cuts,
                    newton_iterations: r.load_steps.iter().map(|l| l.iterations).sum(),
                    residual: r.load_steps.last().map_or(0.0, |l| l.final_residual()),
                })
            }
        }
    }

    /// The `(n_nodes, 3)` array `a` as 3N values, checked (shape, finite).
    fn nodal(&self, a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Vec<f64>> {
        let n = self.nodes();
        let shape = a.shape();
        if shape != [n, 3] {
            return Err(PyValueError::new_err(format!("{what}: shape {shape:?}, expected ({n}, 3)")));
        }
        let v: Vec<f64> = a.as_array().iter().copied().collect();
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "{what}: node {} coordinate {} is {}, expected finite",
                i / 3,
                i % 3,
                v[i]
            )));
        }
        Ok(v)
    }
}

/// What one step did.
#[derive(Clone, Copy)]
struct StepReport {
    step: usize,
    time: f64,
    dt: f64,
    substeps: usize,
    dt_halvings: u32,
    newton_iterations: usize,
    residual: f64,
}

impl StepReport {
    fn to_dict<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("step", self.step)?;
        d.set_item("time", self.time)?;
        d.set_item("dt", self.dt)?;
        d.set_item("substeps", self.substeps)?;
        d.set_item("dt_halvings", self.dt_halvings)?;
        d.set_item("newton_iterations", self.newton_iterations)?;
        d.set_item("residual", self.residual)?;
        Ok(d)
    }
}

#[pymethods]
impl Sim {
    /// Time (s; the load factor, 0 or 1, for a static scene).
    #[getter]
    fn t(&self) -> f64 {
        self.state.time
    }

    /// Steps completed.
    #[getter]
    fn step_index(&self) -> usize {
        self.state.step
    }

    /// The scene's end: its number of steps (1 for a static scene) and end time (s).
    #[getter]
    fn end(&self) -> (usize, f64) {
        (self.scene.steps, self.scene.stepper.end_time)
    }

    /// Number of nodes.
    #[getter]
    fn n_nodes(&self) -> usize {
        self.nodes()
    }

    /// Node positions (m), a new `(n_nodes, 3)` float64 array.
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.nodes();
        nodal_array(py, &self.state.q, n)
    }

    /// Node velocities (m/s), a new `(n_nodes, 3)` float64 array.
    #[getter]
    fn v<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.nodes();
        nodal_array(py, &self.state.v, n)
    }

    /// The DOF groups beyond node positions (e.g. `edge_rotation`, rad), by name: new 1-D
    /// float64 arrays of their values.
    #[getter]
    fn dofs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for g in self.scene.model.dof_layout().groups().iter().skip(1) {
            d.set_item(g.name.as_str(), self.state.q[g.range()].to_pyarray(py))?;
        }
        Ok(d)
    }

    /// Set the node positions (m): an `(n_nodes, 3)` array of finite values that every
    /// contact term admits at the current time (else ValueError naming the node or pair).
    fn set_q(&mut self, q: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        let v = self.nodal(&q, "q")?;
        let mut full = self.state.q.clone();
        full[..v.len()].copy_from_slice(&v);
        self.scene.model.check_start(&full, self.state.time).map_err(|e| PyValueError::new_err(format!("q: {e}")))?;
        self.state.q = full;
        Ok(())
    }

    /// Set the node velocities (m/s): an `(n_nodes, 3)` array of finite values.
    fn set_v(&mut self, v: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        let v = self.nodal(&v, "v")?;
        self.state.v[..v.len()].copy_from_slice(&v);
        Ok(())
    }

    /// Change a scene key between steps, as `--set key=value` would have set it from the
    /// start (`sim.set("loads.gravity", [0, 0, -5])`, `sim.set("boundary.fixed_nodes", [0, 1])`,
    /// `sim.set("terms.2.p", 2e3)`): the model is rebuilt from the scene with the change and
    /// goes on from the current state (positions, velocities, time, step; the contact terms'
    /// adaptive stiffness and the scheme's history carried over; a change of scheme or `dt`
    /// starts the scheme afresh, as a restart with a new `dt` does). The mesh must keep its
    /// DOFs and the state must be admissible for the new model (else SceneError / ValueError,
    /// and nothing changes).
    fn set(&mut self, key: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut source = self.source.clone();
        source.overrides.push(format!("{key}={}", to_toml(value, key)?));
        let scene = source.load()?;
        let (old, new) = (&self.scene.model, &scene.model);
        if new.n_dofs() != old.n_dofs() {
            return Err(SceneError::new_err(format!(
                "{key}: the model would have {} DOFs instead of {}: a running simulation keeps its mesh",
                new.n_dofs(),
                old.n_dofs()
            )));
        }
        new.check_start(&self.state.q, self.state.time).map_err(|e| PyValueError::new_err(format!("{key}: {e}")))?;
        let memories = lamina::io::state_file::adaptive_memories(old);
        let adaptive = new.terms().iter().filter_map(|t| t.adaptive_stiffness().map(|a| (t.name().to_string(), a)));
        for ((name, a), (old_name, m)) in adaptive.zip(&memories) {
            if &name == old_name {
                a.restore(m).map_err(|e| PyValueError::new_err(format!("{key}: term {name}: {e}")))?;
            }
        }
        let history = match &self.solver {
            Solver::Dynamic(from) => Some(from.continuation(&self.state)),
            Solver::Static(_) => None,
        }
        .filter(|c| c.scheme == scene.stepper.scheme && c.dt == scene.stepper.dt);
        let solver = Self::solver(&scene, &self.state, history.as_ref())?;
        self.source = source;
        self.scene = scene;
        self.solver = solver;
        Ok(())
    }

    /// Change parameter `key` of the term named `term` (its `name`, or its kind when that is
    /// unique), e.g. `sim.set_param("pressure", "p", 2e3)`: [`Sim::set`] of `terms.K.key`.
    fn set_param(&mut self, term: &str, key: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let terms = self.scene.model.terms();
        let by_name: Vec<usize> = (0..terms.len()).filter(|&k| terms[k].name() == term).collect();
        let records = self.scene.model.term_records();
        let by_kind: Vec<usize> = (0..records.len()).filter(|&k| records[k].kind.as_deref() == Some(term)).collect();
        let k = match (by_name.as_slice(), by_kind.as_slice()) {
            ([k], _) | ([], [k]) => *k,
            _ => {
                let names: Vec<&str> = terms.iter().map(|t| t.name()).collect();
                return Err(SceneError::new_err(format!(
                    "set_param: no single term named or of kind \"{term}\"; the terms are {}",
                    names.join(", ")
                )));
            }
        };
        self.set(&format!("terms.{k}.{key}"), value)
    }

    /// One time step (the whole load path for a static scene); returns its report: `step`,
    /// `time` (s), `dt` (s), `substeps`, `dt_halvings`, `newton_iterations`, `residual` (N).
    /// Raises `SolveError` if it fails (the state is the last converged one).
    fn step<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.advance(py)?.to_dict(py)
    }

    /// Step until time `until` (s; default the scene's end), calling `before_step(sim)`
    /// before each step (a controller may set positions or velocities). Ctrl-C stops between
    /// steps with KeyboardInterrupt (the state is the last step's). Returns the last step's
    /// report (None if no step was taken).
    #[pyo3(signature = (until = None, before_step = None))]
    fn run<'py>(
        slf: &Bound<'py, Self>,
        until: Option<f64>,
        before_step: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let py = slf.py();
        let (steps, is_static, dt) = {
            let s = slf.borrow();
            (s.scene.steps, matches!(s.solver, Solver::Static(_)), s.scene.stepper.dt)
        };
        let mut last = None;
        loop {
            {
                let s = slf.borrow();
                let done = if is_static {
                    s.state.step >= 1
                } else {
                    match until {
                        // Within a millionth of a step of `until`: there.
                        Some(t) => s.state.time >= t - 1e-6 * dt,
                        None => s.state.step >= steps,
                    }
                };
                if done {
                    break;
                }
            }
            py.check_signals()?;
            if let Some(f) = &before_step {
                f.call1((slf,))?;
            }
            last = Some(slf.borrow_mut().advance(py)?);
        }
        last.map(|r| r.to_dict(py)).transpose()
    }

    /// The stored elastic energy (J) of every term at the current state (dissipation
    /// potentials left out).
    fn energy(&self) -> f64 {
        self.scene.model.elastic_energy(&self.state.q)
    }

    /// Energy (J) per term, by the term's name.
    fn term_energies<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for t in self.scene.model.terms() {
            d.set_item(t.name(), t.stored_energy(&self.state.q))?;
        }
        Ok(d)
    }

    /// The gradient (N, or N m for rotations) of the elastic energy over every DOF, a new
    /// 1-D float64 array (node coordinates first, 3 per node, then the other DOF groups).
    fn gradient<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = &self.state.q;
        let mut g = vec![0.0; q.len()];
        for t in self.scene.model.terms() {
            if t.is_dissipative() {
                continue;
            }
            t.add_gradient(q, &mut g).map_err(|k| {
                PyValueError::new_err(format!("term {}: stencil {k} has no finite energy at this state", t.name()))
            })?;
        }
        Ok(g.to_pyarray(py))
    }

    /// The Hessian (N/m) of the elastic energy on the free DOFs at the current state, each
    /// term in its Hessian mode (`exact` by default; dissipation potentials left out), as a
    /// `scipy.sparse` CSR matrix, and the DOF map: `dofs[i]` is the index in the full DOF
    /// vector (that of [`Sim::gradient`]) of row and column `i`.
    fn hessian<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyArray1<usize>>)> {
        let model = &self.scene.model;
        let q = &self.state.q;
        let free = model.free_mask();
        let mut index = vec![usize::MAX; free.len()];
        let dofs: Vec<usize> = (0..free.len()).filter(|&d| free[d]).collect();
        for (i, &d) in dofs.iter().enumerate() {
            index[d] = i;
        }
        let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
        for t in model.terms().iter().filter(|t| !t.is_dissipative()) {
            t.prepare(q);
            let mut visit = |k: usize, _e: f64, _g: &[f64], h: &[f64]| {
                let map = t.stencil_dofs(k);
                let n = map.len();
                for (a, &da) in map.iter().enumerate() {
                    for (b, &db) in map.iter().enumerate() {
                        let (i, j) = (index[da], index[db]);
                        if i != usize::MAX && j != usize::MAX && h[a * n + b] != 0.0 {
                            rows.push(i);
                            cols.push(j);
                            vals.push(h[a * n + b]);
                        }
                    }
                }
            };
            t.visit_derivatives(q, 0..t.len(), lamina::energy::Projection::AsConfigured, &mut visit).map_err(|k| {
                PyValueError::new_err(format!("term {}: stencil {k} has no finite energy at this state", t.name()))
            })?;
        }
        let n = dofs.len();
        let coo = py
            .import("scipy.sparse")?
            .getattr("coo_matrix")?
            .call1(((vals.to_pyarray(py), (rows.to_pyarray(py), cols.to_pyarray(py))), (n, n)))?;
        Ok((coo.call_method0("tocsr")?, dofs.to_pyarray(py)))
    }

    /// Reaction forces (N) on the fixed DOFs, an `(n_nodes, 3)` array (0 where free).
    fn reactions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.nodes();
        let r = self.scene.model.reactions(&self.state.q).map_err(|e| PyValueError::new_err(e.to_string()))?;
        nodal_array(py, &r, n)
    }

    /// Write the current state as a VTU file (ParaView), atomically: the frame `lamina run`
    /// writes (point data `displacement` (m) from the rest mesh, `velocity` (m/s) and the
    /// terms' output fields, cell data the energy densities, J/m^2).
    fn write_vtu(&self, path: PathBuf) -> PyResult<()> {
        use lamina::io::vtu::{EnergyDensityMap, term_fields, vtu_frame};
        let model = &self.scene.model;
        let q = &self.state.q;
        let density = EnergyDensityMap::new(model.mesh(), model.terms());
        let cells: Vec<(String, Vec<f64>)> =
            density.field_names().into_iter().zip(density.densities(model.terms(), q)).collect();
        let triangles = &model.mesh().triangles;
        let fields = term_fields(model.terms(), q, triangles);
        let np = 3 * model.n_nodes();
        let rest = &model.initial_positions()[..np];
        let text = vtu_frame(
            triangles,
            rest,
            &q[..np],
            &self.state.v[..np],
            &cells,
            &fields,
            self.scene.scene.output.vtu_format,
        );
        lamina::io::write_atomic(&path, text.as_bytes()).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Write the state (time, step, q, v) as a lamina state file (JSON), atomically; a
    /// scene's `initial.state` reads it.
    fn write_state(&self, path: PathBuf) -> PyResult<()> {
        lamina::io::state_file::write_state(&path, &self.state, self.nodes(), None)
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }
}

/// The registered term kinds: a list of `(kind, summary)` (keys with units).
#[pyfunction]
fn kinds<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
    PyList::new(py, Registry::builtin().describe())
}

/// Run each scene to its end in `threads` threads (GIL released) and return their final
/// node positions (m) as `(n_nodes, 3)` arrays, in order; raises the first failure.
#[pyfunction]
#[pyo3(signature = (scenes, threads = 2))]
fn run_many<'py>(py: Python<'py>, scenes: Vec<Scene>, threads: usize) -> PyResult<Vec<Bound<'py, PyArray2<f64>>>> {
    let loaded: Vec<LoadedScene> = scenes.iter().map(Scene::load).collect::<PyResult<_>>()?;
    let threads = threads.max(1);
    let results: Vec<Result<State, String>> = py.allow_threads(|| {
        let next = std::sync::atomic::AtomicUsize::new(0);
        let slots: Vec<std::sync::Mutex<Option<Result<State, String>>>> =
            loaded.iter().map(|_| std::sync::Mutex::new(None)).collect();
        std::thread::scope(|s| {
            for _ in 0..threads.min(loaded.len()) {
                s.spawn(|| {
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                        let Some(scene) = loaded.get(k) else { break };
                        let r = run_to_end(scene);
                        *slots[k].lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
                    }
                });
            }
        });
        slots
            .into_iter()
            .map(|m| m.into_inner().unwrap_or_else(|e| e.into_inner()).unwrap_or_else(|| Err("not run".into())))
            .collect()
    });
    results
        .into_iter()
        .zip(&loaded)
        .map(|(r, s)| {
            let st = r.map_err(SolveError::new_err)?;
            let n = s.model.n_nodes();
            nodal_array(py, &st.q, n)
        })
        .collect()
}

/// A scene's final state, stepped as [`Sim::run`] steps it.
fn run_to_end(scene: &LoadedScene) -> Result<State, String> {
    let mut state = scene.initial.clone();
    let model = &scene.model;
    match scene.scene.integrator.kind {
        IntegratorKind::Static => {
            let mut solver = StaticSolver::new(model, scene.scene.statics).map_err(|e| e.to_string())?;
            let mut q = state.q.clone();
            solver.solve(model, &mut q).map_err(|e| e.to_string())?;
            state.q = q;
            state.step = 1;
            state.time = 1.0;
        }
        _ => {
            let mut stepper = Stepper::new(model, scene.stepper).map_err(|e| e.to_string())?;
            if let Some(r) = &scene.resume {
                stepper.resume(&state, &r.stepper).map_err(|e| e.to_string())?;
            }
            while state.step < scene.steps {
                stepper.step(model, &mut state).map_err(|e| e.to_string())?;
            }
        }
    }
    Ok(state)
}

/// The version of the lamina build.
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[pymodule]
fn _lamina(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Scene>()?;
    m.add_class::<Sim>()?;
    m.add("SceneError", m.py().get_type::<SceneError>())?;
    m.add("SolveError", m.py().get_type::<SolveError>())?;
    m.add_function(wrap_pyfunction!(kinds, m)?)?;
    m.add_function(wrap_pyfunction!(run_many, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    Ok(())
}
