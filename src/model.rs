//! The model: mesh, rest state, lumped masses, elastic terms, boundary conditions and loads.
//!
//! A [`Model`] is built once by a [`ModelBuilder`] and is
//! read-only afterwards; the evolving unknowns live in a [`State`] (`q`, `v`). The model
//! holds only the terms it was asked for: no bending term in a membrane-only model, no
//! gravity without [`Loads::gravity`]. Terms are named by kind ([`TermSpec`]) and built by a
//! [`Registry`] (default: [`Registry::builtin`]); the builder names no concrete energy.
//!
//! Rest state: edge rest lengths and hinge rest angles `theta_bar` are measured on the rest
//! positions, which are the initial mesh unless [`ModelBuilder::rest_positions`] gives
//! others. A flat rest mesh gives `theta_bar = 0` (a plate); a curved one gives a shell whose
//! rest shape is stress-free.
//!
//! ```
//! use lamina::energy::TermSpec;
//! use lamina::mesh::{TriMesh, generate};
//! use lamina::model::{Material, MassSpec, Model};
//! let mesh = generate::rectangle(5, 3, 0.04, 0.02, generate::Diagonal::Alternating).unwrap();
//! let model = Model::builder(mesh, Material::new(1e7, 1e-3))
//!     .term(TermSpec::new("stretch"))
//!     .term(TermSpec::new("bend"))
//!     .mass(MassSpec::Density(1000.0))
//!     .gravity([0.0, 0.0, -9.81])
//!     .fix_nodes([0, 5, 10])
//!     .build()
//!     .unwrap();
//! assert_eq!(model.terms().len(), 2);
//! assert_eq!(model.n_free(), 3 * 15 - 9);
//! // 1000 kg/m^3 x 1 mm x 8e-4 m^2 = 0.8 g in total.
//! assert!((model.masses().iter().sum::<f64>() - 8e-4).abs() < 1e-15);
//! ```

use crate::assembly::{Assembler, NonFiniteError};
use crate::bc::{Boundary, BoundaryError};
use crate::dofs::DofLayout;
use crate::energy::{
    Backend, ElasticTerm, EnergyError, HessianMode, MaterialError, Registry, StepData, StepHandle, TermContext,
    TermSpec,
};
use crate::loads::{LoadError, LoadParts, Loads, PointForce};
use crate::mesh::{MeshError, Topology, TriMesh};
use crate::motion::Motion;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

pub use crate::energy::Material;

/// How node masses are lumped. Serde (externally tagged): `mass = { total = 0.01 }`,
/// `mass = { density = 1200.0 }` or `mass = { nodal = [0.1, 0.1, 0.1] }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MassSpec {
    /// Total mass (kg, >= 0) split equally over all nodes (the seed's 4-node example).
    Total(f64),
    /// Density (kg/m^3, >= 0): each triangle contributes `density x thickness x area / 3` to
    /// each of its vertices (area of the rest mesh).
    Density(f64),
    /// Explicit mass per node (kg, >= 0), one per node.
    Nodal(Vec<f64>),
}

/// The default terms of a scene: the seed's model, `stretch` and `bend`, AD backend.
pub fn default_terms() -> Vec<TermSpec> {
    vec![TermSpec::new("stretch"), TermSpec::new("bend")]
}

/// What the model keeps about each term for reports: how it was asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct TermRecord {
    /// The registered kind, `None` for a term handed over already built
    /// ([`ModelBuilder::elastic_term`]).
    pub kind: Option<String>,
    /// The kind's parameters with defaults filled in (JSON; `null` for a prebuilt term).
    pub params: serde_json::Value,
    /// Whether the term's constants depend on the material's Poisson ratio (false for a
    /// prebuilt term: unknown).
    pub reads_poisson_ratio: bool,
}

/// The mass (kg) of DOF `d` from node masses `masses` (kg, one per node): `masses[d / 3]` for
/// a position DOF, 0 past the position block (the other DOF groups are massless).
#[inline]
pub fn dof_mass(masses: &[f64], d: usize) -> f64 {
    masses.get(d / 3).copied().unwrap_or(0.0)
}

/// Invalid model input; every message names the offending value, every variant the setting.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A parameter out of its range (non-finite, non-positive, negative...).
    #[error("{what} = {value} is invalid: expected {expected}")]
    InvalidValue {
        /// The setting, as its dotted scene key (`mass.density`, ...).
        key: &'static str,
        /// Which parameter, with its unit.
        what: String,
        /// Its value.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// The material is invalid.
    #[error(transparent)]
    Material(#[from] MaterialError),
    /// Fixed nodes or DOFs that do not fit the mesh.
    #[error(transparent)]
    Boundary(#[from] BoundaryError),
    /// A load that is not acceptable.
    #[error(transparent)]
    Loads(#[from] LoadError),
    /// A per-node list of the wrong length.
    #[error("{what}: {got} entries given, the mesh has {expected} nodes")]
    WrongLength {
        /// Which list.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The node count.
        expected: usize,
    },
    /// Gravity without masses.
    #[error("gravity is set but the model has no mass: give a mass (total, density or nodal)")]
    GravityWithoutMass,
    /// The mesh is invalid.
    #[error("mesh: {0}")]
    Mesh(#[from] MeshError),
    /// Term number `index` (0-based, in the order given) could not be built.
    #[error("term {index} ({kind}): {source}")]
    Term {
        /// Position in the term list (0-based): `terms.<index>` in a scene.
        index: usize,
        /// Its kind.
        kind: String,
        /// What went wrong.
        source: EnergyError,
    },
    /// A term handed over already built is inconsistent with the mesh.
    #[error("term: {0}")]
    Energy(#[from] EnergyError),
    /// Two terms with the same name (their energy.csv columns and VTU fields would merge).
    #[error(
        "terms {first} and {second} are both named \"{name}\": outputs are keyed by the name (energy.csv column, VTU field); give terms.{second}.name a name of its own (e.g. name = \"{name}_2\")"
    )]
    DuplicateName {
        /// The first term with the name (0-based position in the term list).
        first: usize,
        /// The later one.
        second: usize,
        /// The shared name.
        name: String,
    },
    /// A node moved by two prescribed motions, or a moved node that does not exist.
    #[error("boundary.move.{motion}: {message}")]
    Motion {
        /// The motion (0-based, in the order given).
        motion: usize,
        /// What is wrong.
        message: String,
    },
}

impl ModelError {
    /// An [`ModelError::InvalidValue`] about the setting `key`.
    pub fn invalid(key: &'static str, what: impl Into<String>, value: f64, expected: &'static str) -> Self {
        Self::InvalidValue { key, what: what.into(), value, expected }
    }

    /// The dotted scene key the error is about (`material.thickness`, `terms.1.backend`, ...).
    pub fn key(&self) -> String {
        match self {
            ModelError::InvalidValue { key, .. } => key.to_string(),
            ModelError::Material(e) => e.field.key().to_string(),
            ModelError::Boundary(e) => e.key().to_string(),
            ModelError::Loads(e) => e.key().to_string(),
            ModelError::WrongLength { .. } => "mass.nodal".into(),
            ModelError::GravityWithoutMass => "loads.gravity".into(),
            ModelError::Mesh(_) => "mesh".into(),
            ModelError::Term { index, source, .. } => match source {
                EnergyError::NoAnalytic { .. } => format!("terms.{index}.backend"),
                EnergyError::NoStrainForm { .. } => format!("terms.{index}.hessian"),
                EnergyError::UnknownKind { .. } => format!("terms.{index}.kind"),
                EnergyError::Params { field: Some(f), .. } => format!("terms.{index}.{f}"),
                EnergyError::Material(e) => e.field.key().to_string(),
                EnergyError::NeedsMaterial { .. } => "material".into(),
                EnergyError::NeedsPoissonRatio { .. } => "material.poisson_ratio".into(),
                _ => format!("terms.{index}"),
            },
            ModelError::Energy(_) => "terms".into(),
            ModelError::Motion { motion, .. } => format!("boundary.move.{motion}"),
            ModelError::DuplicateName { second, .. } => format!("terms.{second}"),
        }
    }
}

fn non_negative(key: &'static str, what: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(ModelError::invalid(key, what, v, "a finite value >= 0")) }
}

/// Reaction forces that cannot be computed ([`Model::reactions`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReactionError {
    /// The positions do not have one entry per DOF.
    #[error("positions: {got} entries given, the model has {expected} DOFs")]
    WrongLength {
        /// Entries given.
        got: usize,
        /// DOFs of the model (3 per node).
        expected: usize,
    },
    /// A load factor that is not finite.
    #[error("load factor {0} is invalid: expected a finite number")]
    LoadFactor(f64),
    /// The elastic gradient is not finite at these positions.
    #[error(transparent)]
    NonFinite(#[from] NonFiniteError),
}

/// A start state that a term refuses ([`Model::check_start`]).
#[derive(Debug, thiserror::Error)]
#[error("term {index} ('{name}'): {error}")]
pub struct StartError {
    /// The term's index in [`Model::terms`] (0-based: `terms.K` of a scene).
    pub index: usize,
    /// The term's name.
    pub name: String,
    /// What the term refuses ([`EnergyError::Inadmissible`] for the contact terms).
    pub error: EnergyError,
}

/// The evolving state: positions and velocities of all DOFs.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// Time (s).
    pub time: f64,
    /// Number of completed time steps.
    pub step: usize,
    /// Positions `q` (m), 3N entries, `q[3i + c]` = coordinate `c` of node `i`.
    pub q: Vec<f64>,
    /// Velocities `v = dq/dt` (m/s), 3N entries: zero on fixed DOFs, the motion's on moved ones.
    pub v: Vec<f64>,
}

impl State {
    /// Position (m) of node `i`.
    pub fn position(&self, i: usize) -> Vector3<f64> {
        Vector3::new(self.q[3 * i], self.q[3 * i + 1], self.q[3 * i + 2])
    }
    /// Velocity (m/s) of node `i`.
    pub fn velocity(&self, i: usize) -> Vector3<f64> {
        Vector3::new(self.v[3 * i], self.v[3 * i + 1], self.v[3 * i + 2])
    }
}

/// Builds a [`Model`]; see the module example.
pub struct ModelBuilder {
    mesh: TriMesh,
    rest: Option<Vec<Vector3<f64>>>,
    material: Option<Material>,
    registry: Registry,
    terms: Vec<TermSpec>,
    user_terms: Vec<Box<dyn ElasticTerm>>,
    mass: Option<MassSpec>,
    boundary: Boundary,
    loads: Loads,
    motions: Vec<Motion>,
    dir: std::path::PathBuf,
}

impl ModelBuilder {
    /// The folder relative file paths in term parameters are relative to (a mesh
    /// obstacle's `shape.file`); default the current folder. A scene sets its own folder.
    pub fn dir(mut self, dir: impl Into<std::path::PathBuf>) -> Self {
        self.dir = dir.into();
        self
    }
    /// Use `material` for the built-in terms and for density-based masses.
    pub fn material(mut self, material: Material) -> Self {
        self.material = Some(material);
        self
    }
    /// Build terms with `registry` instead of [`Registry::builtin`].
    pub fn registry(mut self, registry: Registry) -> Self {
        self.registry = registry;
        self
    }
    /// Add a term by kind ([`TermSpec`]: kind, backend, Hessian mode, parameters).
    pub fn term(mut self, spec: TermSpec) -> Self {
        self.terms.push(spec);
        self
    }
    /// Add terms by kind.
    pub fn terms(mut self, specs: &[TermSpec]) -> Self {
        self.terms.extend_from_slice(specs);
        self
    }
    /// Add a term built already (any [`ElasticTerm`], e.g. a [`crate::energy::StencilTerm`]
    /// of one's own stencil). Its node indices must refer to this mesh. It comes after the
    /// terms added by kind.
    pub fn elastic_term(mut self, term: Box<dyn ElasticTerm>) -> Self {
        self.user_terms.push(term);
        self
    }
    /// Node masses.
    pub fn mass(mut self, mass: MassSpec) -> Self {
        self.mass = Some(mass);
        self
    }
    /// Rest positions (m) differing from the initial mesh (same node order): rest lengths and
    /// rest angles are measured on them, and density masses use their areas.
    pub fn rest_positions(mut self, rest: Vec<Vector3<f64>>) -> Self {
        self.rest = Some(rest);
        self
    }
    /// Replace the boundary conditions.
    pub fn boundary(mut self, boundary: Boundary) -> Self {
        self.boundary = boundary;
        self
    }
    /// Fix all coordinates of `nodes` (0-based).
    pub fn fix_nodes(mut self, nodes: impl IntoIterator<Item = usize>) -> Self {
        self.boundary.fixed_nodes.extend(nodes);
        self
    }
    /// Fix single DOFs `3i + c` (0-based).
    pub fn fix_dofs(mut self, dofs: impl IntoIterator<Item = usize>) -> Self {
        self.boundary.fixed_dofs.extend(dofs);
        self
    }
    /// Add a prescribed motion ([`crate::motion`]): its nodes become fixed DOFs whose values
    /// the solvers set.
    pub fn motion(mut self, motion: Motion) -> Self {
        self.motions.push(motion);
        self
    }
    /// Replace the loads.
    pub fn loads(mut self, loads: Loads) -> Self {
        self.loads = loads;
        self
    }
    /// Gravity `g` (m/s^2), applied as `m_i g`.
    pub fn gravity(mut self, g: [f64; 3]) -> Self {
        self.loads.gravity = Some(g);
        self
    }
    /// A constant force `force` (N) on `node` (0-based).
    pub fn point_force(mut self, node: usize, force: [f64; 3]) -> Self {
        self.loads.point_forces.push(PointForce { node, force, profile: None });
        self
    }
    /// A uniform dead load per unit area (Pa), lumped by area / 3 per vertex.
    pub fn surface_load(mut self, p: [f64; 3]) -> Self {
        self.loads.surface_load = Some(p);
        self
    }

    /// Validate everything and build the model.
    pub fn build(self) -> Result<Model, ModelError> {
        let mesh = self.mesh;
        mesh.validate()?;
        let n = mesh.n_nodes();
        let rest_mesh = match self.rest {
            None => mesh.clone(),
            Some(p) => {
                if p.len() != n {
                    return Err(ModelError::WrongLength { what: "rest positions", got: p.len(), expected: n });
                }
                TriMesh::new(p, mesh.triangles.clone())?
            }
        };
        let topology = Topology::new(&rest_mesh)?;
        if let Some(m) = &self.material {
            m.validate()?;
        }
        let masses = match &self.mass {
            None => vec![0.0; n],
            Some(MassSpec::Total(m)) => {
                non_negative("mass.total", "total mass (kg)", *m)?;
                vec![m / n as f64; n]
            }
            Some(MassSpec::Density(rho)) => {
                non_negative("mass.density", "density (kg/m^3)", *rho)?;
                let h = self
                    .material
                    .ok_or_else(|| {
                        ModelError::invalid("material", "material for the density-based mass", f64::NAN, "a material")
                    })?
                    .thickness;
                let mut masses = vec![0.0; n];
                for (t, tri) in rest_mesh.triangles.iter().enumerate() {
                    let m3 = rho * h * rest_mesh.triangle_area(t) / 3.0;
                    for &i in tri {
                        masses[i] += m3;
                    }
                }
                masses
            }
            Some(MassSpec::Nodal(m)) => {
                if m.len() != n {
                    return Err(ModelError::WrongLength { what: "nodal masses", got: m.len(), expected: n });
                }
                for (i, &mi) in m.iter().enumerate() {
                    non_negative("mass.nodal", &format!("mass of node {i} (kg)"), mi)?;
                }
                m.clone()
            }
        };
        // The nodes whose three coordinates are fixed or moved (for terms whose form depends
        // on the supports); ids out of range are left to the boundary's own checks below.
        let mut held = vec![false; n];
        let mut fixed_coords = vec![0u8; n];
        for &i in self.boundary.fixed_nodes.iter().chain(self.motions.iter().flat_map(|m| &m.nodes)) {
            if i < n {
                held[i] = true;
            }
        }
        for &d in &self.boundary.fixed_dofs {
            if d < 3 * n {
                fixed_coords[d / 3] |= 1 << (d % 3);
            }
        }
        for (h, c) in held.iter_mut().zip(&fixed_coords) {
            *h |= *c == 0b111;
        }
        let step = StepHandle::new(StepData::at_rest(&mesh.dofs()));
        let dofs = std::cell::RefCell::new(DofLayout::positions(n, topology.edges.len()));
        let mut terms: Vec<Box<dyn ElasticTerm>> = Vec::new();
        let mut records = Vec::new();
        let ctx = TermContext {
            mesh: &rest_mesh,
            topology: &topology,
            material: self.material.as_ref(),
            masses: &masses,
            step: &step,
            kind: "",
            dir: &self.dir,
            dofs: &dofs,
            loads: &self.loads,
            held: &held,
        };
        for (index, spec) in self.terms.iter().enumerate() {
            let built = self.registry.build(spec, &ctx).map_err(|source| ModelError::Term {
                index,
                kind: spec.kind.clone(),
                source,
            })?;
            terms.push(built.term);
            records.push(TermRecord {
                kind: Some(spec.kind.clone()),
                params: built.params,
                reads_poisson_ratio: built.reads_poisson_ratio,
            });
        }
        for (k, t) in self.user_terms.into_iter().enumerate() {
            for s in 0..t.len() {
                if let Some(&bad) = t.stencil_nodes(s).iter().find(|&&i| i >= n) {
                    return Err(EnergyError::NodeOutOfRange {
                        term: format!("{} (user term {k})", t.name()),
                        stencil: s,
                        node: bad,
                        n_nodes: n,
                    }
                    .into());
                }
            }
            let n_dofs = dofs.borrow().n_dofs();
            for s in 0..t.len() {
                if let Some(&bad) = t.stencil_dofs(s).iter().find(|&&d| d >= n_dofs) {
                    return Err(EnergyError::InvalidParameter {
                        what: format!("{} (user term {k}): stencil {s} DOF", t.name()),
                        value: bad as f64,
                        expected: format!("a DOF index below {n_dofs}"),
                    }
                    .into());
                }
            }
            terms.push(t);
            records.push(TermRecord { kind: None, params: serde_json::Value::Null, reads_poisson_ratio: false });
        }
        // Names key the outputs (energy.csv columns, VTU fields): two terms may not share one.
        for (second, t) in terms.iter().enumerate() {
            if let Some(first) = terms[..second].iter().position(|u| u.name() == t.name()) {
                return Err(ModelError::DuplicateName { first, second, name: t.name().to_string() });
            }
        }
        let layout = dofs.into_inner();
        let n_dofs = layout.n_dofs();
        let mut boundary = self.boundary.clone();
        let mut mover = vec![usize::MAX; n];
        for (k, m) in self.motions.iter().enumerate() {
            for &i in &m.nodes {
                if i >= n {
                    return Err(ModelError::Motion {
                        motion: k,
                        message: format!("node {i} does not exist: the mesh has {n} nodes"),
                    });
                }
                if mover[i] != usize::MAX {
                    return Err(ModelError::Motion {
                        motion: k,
                        message: format!("node {i} is moved by boundary.move.{} already", mover[i]),
                    });
                }
                mover[i] = k;
            }
        }
        // A moved node is held on its path already: also fixing it is a contradiction (which
        // one wins would be arbitrary, and a reaction would be reported for a fix that is not).
        for (k, m) in self.motions.iter().enumerate() {
            let fixed = |i: usize| {
                self.boundary.fixed_nodes.contains(&i)
                    || (0..3).any(|c| self.boundary.fixed_dofs.contains(&(3 * i + c)))
            };
            if let Some(&i) = m.nodes.iter().find(|&&i| fixed(i)) {
                return Err(ModelError::Motion {
                    motion: k,
                    message: format!(
                        "node {i} is moved by boundary.move.{k} and also fixed by the boundary: a moved node is held on its path; remove it from one of them"
                    ),
                });
            }
            boundary.fixed_nodes.extend_from_slice(&m.nodes);
        }
        let edge_of: std::collections::HashMap<[usize; 2], usize> =
            topology.edges.iter().enumerate().map(|(e, &[a, b])| ([a.min(b), a.max(b)], e)).collect();
        let free = boundary.free_mask_over(&layout, |pair| edge_of.get(&pair).copied())?;
        self.loads.validate(n)?;
        if self.loads.gravity.is_some_and(|g| g.iter().any(|&c| c != 0.0)) && masses.iter().all(|&m| m == 0.0) {
            return Err(ModelError::GravityWithoutMass);
        }
        let load_parts = self.loads.parts(&rest_mesh, &masses);
        let mut f_ext = vec![0.0; n_dofs];
        load_parts.force_at(0.0, &mut f_ext);
        let mut q0 = mesh.dofs();
        q0.resize(n_dofs, 0.0); // other DOF groups start at 0
        let (lo, hi) = mesh.bounding_box();
        let length_scale = (hi - lo).norm();
        Ok(Model {
            mesh,
            rest_mesh,
            topology,
            material: self.material,
            terms,
            records,
            masses,
            free,
            boundary: self.boundary,
            loads: self.loads,
            f_ext,
            load_parts,
            motions: self.motions,
            q0,
            length_scale,
            step,
            layout,
        })
    }
}

/// A built model (read-only). See the module docs.
pub struct Model {
    mesh: TriMesh,
    rest_mesh: TriMesh,
    topology: Topology,
    material: Option<Material>,
    terms: Vec<Box<dyn ElasticTerm>>,
    records: Vec<TermRecord>,
    masses: Vec<f64>,
    free: Vec<bool>,
    boundary: Boundary,
    loads: Loads,
    f_ext: Vec<f64>,
    load_parts: LoadParts,
    motions: Vec<Motion>,
    q0: Vec<f64>,
    length_scale: f64,
    step: StepHandle,
    layout: DofLayout,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("nodes", &self.mesh.n_nodes())
            .field("triangles", &self.mesh.triangles.len())
            .field(
                "terms",
                &self.terms.iter().map(|t| (t.name().to_string(), t.len(), t.backend())).collect::<Vec<_>>(),
            )
            .field("free_dofs", &self.n_free())
            .field("loads", &self.loads)
            .finish()
    }
}

impl Model {
    /// Start building a model on `mesh` (initial positions, m) with `material`.
    pub fn builder(mesh: TriMesh, material: Material) -> ModelBuilder {
        Self::builder_without_material(mesh).material(material)
    }

    /// Start building a model without a material (only user terms and explicit masses).
    pub fn builder_without_material(mesh: TriMesh) -> ModelBuilder {
        ModelBuilder {
            mesh,
            rest: None,
            material: None,
            registry: Registry::builtin(),
            terms: Vec::new(),
            user_terms: Vec::new(),
            mass: None,
            boundary: Boundary::default(),
            loads: Loads::default(),
            motions: Vec::new(),
            dir: std::path::PathBuf::new(),
        }
    }

    /// The initial mesh.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }
    /// The rest mesh (rest lengths and angles are measured on it).
    pub fn rest_mesh(&self) -> &TriMesh {
        &self.rest_mesh
    }
    /// Edges and hinges.
    pub fn topology(&self) -> &Topology {
        &self.topology
    }
    /// The material, if one was given.
    pub fn material(&self) -> Option<&Material> {
        self.material.as_ref()
    }
    /// The elastic terms, in assembly order (terms by kind in the order given, then terms
    /// handed over built).
    pub fn terms(&self) -> &[Box<dyn ElasticTerm>] {
        &self.terms
    }
    /// How each term was asked for (same order as [`Model::terms`]).
    pub fn term_records(&self) -> &[TermRecord] {
        &self.records
    }
    /// Choose the derivative backend of every term named `name`; returns how many changed.
    pub fn set_backend(&mut self, name: &str, backend: Backend) -> Result<usize, ModelError> {
        let mut n = 0;
        for t in self.terms.iter_mut().filter(|t| t.name() == name) {
            t.set_backend(backend)?;
            n += 1;
        }
        Ok(n)
    }
    /// Choose the Hessian mode of every term named `name`; returns how many changed
    /// (`GaussNewton` fails for terms without a strain form).
    pub fn set_hessian_mode(&mut self, name: &str, mode: HessianMode) -> Result<usize, ModelError> {
        let mut n = 0;
        for t in self.terms.iter_mut().filter(|t| t.name() == name) {
            t.set_hessian_mode(mode)?;
            n += 1;
        }
        Ok(n)
    }
    /// Lumped node masses (kg), one per node.
    pub fn masses(&self) -> &[f64] {
        &self.masses
    }
    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.mesh.n_nodes()
    }
    /// Number of DOFs: 3 per node, then the other DOF groups ([`Model::dof_layout`]).
    pub fn n_dofs(&self) -> usize {
        self.free.len()
    }
    /// The DOF groups: what each entry of `q` is ([`crate::dofs`]).
    pub fn dof_layout(&self) -> &DofLayout {
        &self.layout
    }
    /// The mass (kg) that DOF `d` carries: its node's for a position DOF, 0 for the other DOF
    /// groups (massless: the steppers solve their equilibrium at every step).
    #[inline]
    pub fn dof_mass(&self, d: usize) -> f64 {
        dof_mass(&self.masses, d)
    }
    /// Free-DOF mask ([`Model::n_dofs`] entries, `true` = free).
    pub fn free_mask(&self) -> &[bool] {
        &self.free
    }
    /// Number of free DOFs.
    pub fn n_free(&self) -> usize {
        self.free.iter().filter(|&&f| f).count()
    }
    /// The boundary conditions as given.
    pub fn boundary(&self) -> &Boundary {
        &self.boundary
    }
    /// The loads as given.
    pub fn loads(&self) -> &Loads {
        &self.loads
    }
    /// The external (dead) force vector (N, 3N entries), gravity + surface load + point
    /// forces, with every load profile at t = 0 (the force at every time when
    /// [`Model::loads_vary`] is false).
    pub fn external_force(&self) -> &[f64] {
        &self.f_ext
    }
    /// Whether some load has a time-varying profile (otherwise [`Model::external_force`] is
    /// the force at every time).
    pub fn loads_vary(&self) -> bool {
        !self.load_parts.varying.is_empty()
    }
    /// The external force `f_ext(t) = sum_k s_k(t) f_k` (N) at time `t` (s) into `out` (3N
    /// entries).
    pub fn external_force_at(&self, t: f64, out: &mut [f64]) {
        self.load_parts.force_at(t, out);
    }
    /// The prescribed motions ([`crate::motion`]), in the order given.
    pub fn motions(&self) -> &[Motion] {
        &self.motions
    }
    /// Whether some node follows a prescribed motion.
    pub fn has_motion(&self) -> bool {
        !self.motions.is_empty()
    }
    /// Write the moved nodes' positions (m) at time `t` (s) into `q` (3N entries; other
    /// entries untouched). With `load_factor` `lambda`, each motion is at profile value
    /// `lambda s(t)` (1 for dynamics; a static solve's load factor).
    pub fn prescribed_positions(&self, t: f64, load_factor: f64, q: &mut [f64]) {
        for m in &self.motions {
            m.write_positions(load_factor * m.profile.value(t), q);
        }
    }
    /// Write the moved nodes' velocities (m/s) at time `t` (s) into `v` (3N entries; other
    /// entries untouched).
    pub fn prescribed_velocities(&self, t: f64, v: &mut [f64]) {
        for m in &self.motions {
            m.write_velocities(t, v);
        }
    }
    /// Initial positions (m), 3N entries.
    pub fn initial_positions(&self) -> &[f64] {
        &self.q0
    }
    /// Diagonal of the initial mesh's bounding box (m): the length scale of convergence tests.
    pub fn length_scale(&self) -> f64 {
        self.length_scale
    }
    /// The initial state at t = 0: the mesh positions at rest, except the nodes of the
    /// prescribed motions, which start on their motion: at its position and velocity at
    /// t = 0 ([`Model::prescribed_positions`], [`Model::prescribed_velocities`]).
    pub fn initial_state(&self) -> State {
        let mut q = self.q0.clone();
        let mut v = vec![0.0; q.len()];
        self.prescribed_positions(0.0, 1.0, &mut q);
        self.prescribed_velocities(0.0, &mut v);
        State { time: 0.0, step: 0, q, v }
    }
    /// Check that every term admits a run starting at `q` (m, the full DOF vector) at time
    /// `t` (s) ([`ElasticTerm::check_start`]: the contact terms refuse intersecting
    /// triangles and gaps at or below 0, obstacles at their position at `t`); the first term
    /// that refuses, with its reason. The scene loader calls it on every start (the rest
    /// mesh, `initial.vtu`, `initial.state`) before the first step; a program building its
    /// own start state should call it too (a start the barriers cannot hold otherwise fails
    /// in the first solve, or runs on with the crossing).
    pub fn check_start(&self, q: &[f64], t: f64) -> Result<(), StartError> {
        for (index, term) in self.terms.iter().enumerate() {
            term.check_start(q, t).map_err(|error| StartError { index, name: term.name().to_string(), error })?;
        }
        Ok(())
    }
    /// Elastic energy (J) at `q` (m): the stored energies of the terms (dissipation potentials
    /// left out, [`ElasticTerm::is_dissipative`]).
    pub fn elastic_energy(&self, q: &[f64]) -> f64 {
        self.terms.iter().map(|t| t.stored_energy(q)).sum()
    }
    /// The data of the solve the terms are evaluated in (written by the solvers before each
    /// solve, read by step-dependent terms; see [`crate::energy::step`]).
    pub fn step_data(&self) -> &StepHandle {
        &self.step
    }
    /// Tell every term that a Newton solve starts at `q` (m, 3N;
    /// [`ElasticTerm::begin_solve`]); true if some term changed its objective.
    pub fn begin_solve(&self, q: &[f64]) -> bool {
        self.terms.iter().fold(false, |changed, t| t.begin_solve(q) | changed)
    }
    /// True if some term reads the solve's data ([`ElasticTerm::depends_on_step`]).
    pub fn depends_on_step(&self) -> bool {
        self.terms.iter().any(|t| t.depends_on_step())
    }
    /// Work (J) done by the external loads at time `t` (s), held constant, from the initial
    /// positions to `q`: `f_ext(t) . (q - q0)` (a potential only for constant profiles).
    pub fn external_work_at(&self, q: &[f64], t: f64) -> f64 {
        if !self.loads_vary() {
            return self.external_work(q);
        }
        let mut f = vec![0.0; self.n_dofs()];
        self.external_force_at(t, &mut f);
        f.iter().zip(q).zip(&self.q0).map(|((f, q), q0)| f * (q - q0)).sum()
    }
    /// Work (J) done by the external loads from the initial positions to `q`:
    /// `f_ext . (q - q0)` (loads at t = 0).
    pub fn external_work(&self, q: &[f64]) -> f64 {
        self.f_ext.iter().zip(q).zip(&self.q0).map(|((f, q), q0)| f * (q - q0)).sum()
    }
    /// Potential energy (J): elastic energy minus the work of the loads, zero-referenced at
    /// the initial positions for the load part.
    pub fn potential_energy(&self, q: &[f64]) -> f64 {
        self.elastic_energy(q) - self.external_work(q)
    }
    /// Reaction forces (N) at positions `q` (m, 3N entries) under the full loads:
    /// [`Model::reactions_at_load`] with load factor 1.
    pub fn reactions(&self, q: &[f64]) -> Result<Vec<f64>, ReactionError> {
        self.reactions_at_load(q, 1.0)
    }

    /// Reaction forces (N), 3N entries, at positions `q` (m, 3N entries) with the external
    /// loads scaled by `load_factor` (1 for dynamics; the static solver's load factor).
    ///
    /// Entry `3 i + c` is, at a fixed DOF, the force component `c` that the support exerts
    /// **on the sheet** (sign convention: positive along +x, +y, +z; it is equal and opposite to
    /// the force the sheet puts on the support), and 0 at a free DOF. From the equation of
    /// motion of a fixed DOF, `M a = f_ext - grad E + R`, with `a = 0` (fixed DOFs do not
    /// move): `R = grad E(q) - load_factor f_ext`. Under gravity on a clamped sheet at rest the
    /// vertical reactions sum to `+m g` (upward), the weight of the whole sheet, including the
    /// fixed nodes' own weight, which goes straight into their supports.
    ///
    /// In equilibrium the sum of all reactions balances the total external load, up to the
    /// residual of the free DOFs: `sum_fixed R = -sum_all f_ext - sum_free (grad E - f_ext)`
    /// for translation-invariant terms (a `tether` is a support of its own and is not counted).
    pub fn reactions_at_load(&self, q: &[f64], load_factor: f64) -> Result<Vec<f64>, ReactionError> {
        self.reactions_at(q, 0.0, load_factor)
    }

    /// Reaction forces (N), 3N entries, at positions `q` (m) with the external loads at time
    /// `t` (s) scaled by `load_factor`: `R = grad E(q) - load_factor f_ext(t)` at the fixed
    /// and moved DOFs, 0 at free ones ([`Model::reactions_at_load`] is `t = 0`). At a moved
    /// node this is the force the motion's driver exerts on the sheet, less the node's own
    /// inertia `m a` (not included: with lumped masses it is the moved nodes' mass share
    /// times their prescribed acceleration).
    pub fn reactions_at(&self, q: &[f64], t: f64, load_factor: f64) -> Result<Vec<f64>, ReactionError> {
        let n = self.n_dofs();
        if q.len() != n {
            return Err(ReactionError::WrongLength { got: q.len(), expected: n });
        }
        if !load_factor.is_finite() {
            return Err(ReactionError::LoadFactor(load_factor));
        }
        let mut r = vec![0.0; n];
        Assembler::gradient(&self.terms, q, &mut r)?;
        let mut f_t = Vec::new();
        let f_ext = if self.loads_vary() {
            f_t.resize(n, 0.0);
            self.external_force_at(t, &mut f_t);
            &f_t
        } else {
            &self.f_ext
        };
        for ((r, &free), f) in r.iter_mut().zip(&self.free).zip(f_ext) {
            *r = if free { 0.0 } else { *r - load_factor * f };
        }
        Ok(r)
    }

    /// Kinetic energy (J) `1/2 sum m_i |v_i|^2` at velocities `v` (m/s).
    pub fn kinetic_energy(&self, v: &[f64]) -> f64 {
        v.iter().enumerate().map(|(d, v)| 0.5 * self.dof_mass(d) * v * v).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate;

    fn mesh() -> TriMesh {
        generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap()
    }
    fn mat() -> Material {
        Material::new(1e7, 1e-3)
    }

    #[test]
    fn invalid_inputs_name_the_value() {
        let e = Model::builder(mesh(), Material::new(-1.0, 1e-3)).term(TermSpec::new("stretch")).build();
        assert!(e.unwrap_err().to_string().contains("youngs_modulus (Pa) = -1"));
        let e = Model::builder(mesh(), Material::new(1e7, 0.0)).build();
        assert!(e.unwrap_err().to_string().contains("thickness (m) = 0"));
        let e = Model::builder(mesh(), Material::new(f64::NAN, 1e-3)).build();
        assert!(e.unwrap_err().to_string().contains("NaN"));
        let e = Model::builder(mesh(), mat()).mass(MassSpec::Density(-2.0)).build().unwrap_err();
        assert!(e.to_string().contains("density (kg/m^3) = -2"), "{e}");
        let e = Model::builder(mesh(), mat()).mass(MassSpec::Total(-0.1)).build().unwrap_err();
        assert!(e.to_string().contains("total mass (kg) = -0.1"), "{e}");
        let e = Model::builder(mesh(), mat()).fix_nodes([9]).build().unwrap_err();
        assert!(matches!(e, ModelError::Boundary(BoundaryError::FixedNodeOutOfRange { node: 9, n_nodes: 9 })), "{e}");
        let e = Model::builder(mesh(), mat()).fix_dofs([27]).build().unwrap_err();
        assert!(matches!(e, ModelError::Boundary(BoundaryError::FixedDofOutOfRange { dof: 27, n_dofs: 27 })), "{e}");
        let e = Model::builder(mesh(), mat()).fix_nodes(0..9).build().unwrap_err();
        assert_eq!(e.to_string(), "no free DOF: all 27 DOFs are fixed, nothing to solve for");
        let e = Model::builder(mesh(), mat()).point_force(12, [0.0, 0.0, 1.0]).build().unwrap_err();
        assert!(matches!(e, ModelError::Loads(LoadError::PointForceNodeOutOfRange { node: 12, .. })), "{e}");
        let e = Model::builder(mesh(), mat()).gravity([0.0, 0.0, -9.81]).build().unwrap_err();
        assert!(matches!(e, ModelError::GravityWithoutMass));
        let e = Model::builder(mesh(), mat()).point_force(0, [0.0, f64::INFINITY, 1.0]).build().unwrap_err();
        assert!(e.to_string().contains("point force on node 0 (N) = inf"), "{e}");
    }

    #[test]
    fn masses_loads_and_free_mask() {
        let m = Model::builder(mesh(), mat())
            .term(TermSpec::new("stretch"))
            .mass(MassSpec::Total(0.009))
            .gravity([0.0, 0.0, -10.0])
            .point_force(4, [1.0, 0.0, 0.0])
            .fix_nodes([0])
            .fix_dofs([5])
            .build()
            .unwrap();
        assert_eq!(m.terms().len(), 1);
        assert_eq!(m.terms()[0].name(), "stretch");
        assert!(m.masses().iter().all(|&x| (x - 0.001).abs() < 1e-18));
        let f = m.external_force();
        assert!((f[3 * 4] - 1.0).abs() < 1e-15 && (f[3 * 4 + 2] + 0.01).abs() < 1e-15);
        assert_eq!(m.n_free(), 27 - 4);
        assert!(!m.free_mask()[5] && m.free_mask()[4]);
        // Density masses sum to rho h A.
        let m = Model::builder(mesh(), mat()).mass(MassSpec::Density(1000.0)).surface_load([0.0, 0.0, -2.0]).build();
        let m = m.unwrap();
        assert!((m.masses().iter().sum::<f64>() - 1000.0 * 1e-3 * 4e-4).abs() < 1e-16);
        let fz: f64 = m.external_force().iter().skip(2).step_by(3).sum();
        assert!((fz + 2.0 * 4e-4).abs() < 1e-16);
    }

    #[test]
    fn reactions_reject_bad_input_and_are_minus_the_load_at_rest() {
        let m = Model::builder(mesh(), mat())
            .term(TermSpec::new("stretch"))
            .mass(MassSpec::Total(0.009))
            .gravity([0.0, 0.0, -10.0])
            .fix_nodes([0])
            .build()
            .unwrap();
        assert_eq!(m.reactions(&[0.0; 5]), Err(ReactionError::WrongLength { got: 5, expected: 27 }));
        let q0 = m.initial_positions().to_vec();
        let e = m.reactions_at_load(&q0, f64::NAN).unwrap_err();
        assert!(matches!(e, ReactionError::LoadFactor(x) if x.is_nan()), "{e}");
        assert_eq!(e.to_string(), "load factor NaN is invalid: expected a finite number");
        // At rest the springs are unstretched: R = -f_ext at node 0 (its weight 1 g x 10
        // m/s^2 = 0.01 N, upward), 0 elsewhere.
        let r = m.reactions(&q0).unwrap();
        assert_eq!(&r[..3], &[0.0, 0.0, 0.01]);
        assert!(r[3..].iter().all(|&x| x == 0.0));
        let r = m.reactions_at_load(&q0, 0.5).unwrap();
        assert_eq!(r[2], 0.005);
    }

    #[test]
    fn term_specs_round_trip_through_toml_and_build() {
        #[derive(Debug, PartialEq, Serialize, Deserialize)]
        struct Part {
            material: Material,
            mass: MassSpec,
            terms: Vec<TermSpec>,
        }
        let text = r#"
            material = { youngs_modulus = 1e7, thickness = 1e-3 }
            mass = { total = 0.01 }
            terms = [{ kind = "stretch" }, { kind = "bend", backend = "analytic" }]
        "#;
        let part: Part = toml::from_str(text).unwrap();
        assert_eq!(part.terms[1], TermSpec::new("bend").backend(Backend::Analytic));
        assert_eq!(part.mass, MassSpec::Total(0.01));
        let back: Part = toml::from_str(&toml::to_string(&part).unwrap()).unwrap();
        assert_eq!(back, part);
        let model = Model::builder(mesh(), part.material).terms(&part.terms).mass(part.mass).build().unwrap();
        assert_eq!(model.terms()[1].backend(), Backend::Analytic);
        assert_eq!(model.term_records()[1].kind.as_deref(), Some("bend"));
        assert!(toml::from_str::<Material>("youngs_modulus = 1.0\nthickness = 1.0\nnu = 0.3").is_err());
    }

    #[test]
    fn id_ranges_in_messages_name_the_last_valid_id() {
        let e = Model::builder(mesh(), mat()).fix_nodes([9]).build().unwrap_err();
        assert_eq!(e.to_string(), "fixed node 9 does not exist: the mesh has 9 nodes (ids 0 to 8)");
        let e = Model::builder(mesh(), mat()).fix_dofs([27]).build().unwrap_err();
        assert!(e.to_string().starts_with("fixed DOF 27 does not exist: the model has 27 DOFs (ids 0 to 26,"), "{e}");
        let e = Model::builder(mesh(), mat()).point_force(12, [0.0, 0.0, 1.0]).build().unwrap_err();
        assert_eq!(e.to_string(), "point force on node 12, but the mesh has 9 nodes (ids 0 to 8)");
    }

    #[test]
    fn term_errors_carry_the_index_and_the_scene_key() {
        let e = Model::builder(mesh(), mat()).term(TermSpec::new("spring")).build().unwrap_err();
        assert_eq!(e.key(), "terms.0.kind");
        assert_eq!(
            e.to_string(),
            format!(
                "term 0 (spring): unknown term kind \"spring\"; registered kinds: {}",
                Registry::builtin().kinds().join(", ")
            )
        );
        let spec = TermSpec::new("bend").hessian(HessianMode::GaussNewton);
        let e = Model::builder(mesh(), mat()).term(TermSpec::new("stretch")).term(spec.clone()).build();
        assert!(e.is_ok(), "the hinge has a strain form");
        let e = Model::builder_without_material(mesh()).term(TermSpec::new("stretch")).build().unwrap_err();
        assert_eq!(e.key(), "material");
        let e = Model::builder(mesh(), mat()).term(TermSpec::new("bend").param("k", 1.0)).build().unwrap_err();
        assert_eq!(e.key(), "terms.0.k");
    }
}
