//! The model: mesh, rest state, lumped masses, elastic terms, boundary conditions and loads.
//!
//! A [`Model`] is built once by a [`ModelBuilder`] (or from a serde [`ModelSpec`]) and is
//! read-only afterwards; the evolving unknowns live in a [`State`] (`q`, `v`). The model
//! holds only the terms it was asked for: no bending term in a membrane-only model, no
//! gravity without [`Loads::gravity`].
//!
//! Rest state: edge rest lengths and hinge rest angles `theta_bar` are measured on the rest
//! positions, which are the initial mesh unless [`ModelBuilder::rest_positions`] gives
//! others. A flat rest mesh gives `theta_bar = 0` (a plate); a curved one gives a shell whose
//! rest shape is stress-free.
//!
//! ```
//! use lamina::mesh::{TriMesh, generate};
//! use lamina::model::{Material, MassSpec, Model};
//! let mesh = generate::rectangle(5, 3, 0.04, 0.02, generate::Diagonal::Alternating).unwrap();
//! let model = Model::builder(mesh, Material { youngs_modulus: 1e7, thickness: 1e-3 })
//!     .stretch()
//!     .bend()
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

use crate::bc::Boundary;
use crate::energy::{self, Backend, ElasticTerm, EnergyError, HessianMode};
use crate::loads::{Loads, PointForce};
use crate::mesh::{MeshError, Topology, TriMesh};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Material of the sheet. Both fields are required in a scene file (no silent default
/// stiffness).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Young's modulus `Y` (Pa), finite and > 0.
    pub youngs_modulus: f64,
    /// Thickness `h` (m), finite and > 0.
    pub thickness: f64,
}

impl Material {
    /// Check that `Y` and `h` are finite and positive.
    pub fn validate(&self) -> Result<(), ModelError> {
        positive("youngs_modulus (Pa)", self.youngs_modulus)?;
        positive("thickness (m)", self.thickness)
    }

    /// Cylindrical bending rigidity `D = Y h^3 / 12` (N m) of a continuum plate; the hinge
    /// model on an equilateral mesh reproduces it for cylindrical bending.
    pub fn bending_rigidity(&self) -> f64 {
        self.youngs_modulus * self.thickness.powi(3) / 12.0
    }

    /// The hinge stiffness `k_b = 2/sqrt(3) Y h^3 / 12` (J).
    pub fn hinge_stiffness(&self) -> f64 {
        2.0 / 3f64.sqrt() * self.bending_rigidity()
    }
}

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

/// A built-in elastic term.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TermKind {
    /// Edge stretching springs, `k_s = sqrt(3)/2 Y h l^2` ([`energy::stretch`]).
    Stretch,
    /// Hinge bending, `k_b = 2/sqrt(3) Y h^3/12` ([`energy::hinge`]).
    Bend,
}

/// A built-in term and its derivative backend. Serde: `{ kind = "bend", backend = "analytic" }`
/// (`backend` optional, default `"ad"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TermSpec {
    /// Which energy.
    pub kind: TermKind,
    /// How its gradient and Hessian are computed.
    #[serde(default)]
    pub backend: Backend,
}

impl TermSpec {
    /// `kind` with the default (AD) backend.
    pub fn new(kind: TermKind) -> Self {
        Self { kind, backend: Backend::Ad }
    }
}

/// Everything but the mesh, as one serde struct (the model part of a scene file).
///
/// ```toml
/// material = { youngs_modulus = 1e7, thickness = 1e-3 }
/// mass = { total = 0.01 }
/// terms = [{ kind = "stretch" }, { kind = "bend", backend = "analytic" }]
/// boundary = { fixed_nodes = [0, 1, 2] }
/// loads = { gravity = [0.0, 0.0, -9.81] }
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Material (required).
    pub material: Material,
    /// Mass lumping; `None`: massless (static solves only).
    #[serde(default)]
    pub mass: Option<MassSpec>,
    /// The elastic terms; default: stretch and bend, both AD.
    #[serde(default = "default_terms")]
    pub terms: Vec<TermSpec>,
    /// Fixed nodes and DOFs; default none.
    #[serde(default)]
    pub boundary: Boundary,
    /// Loads; default none.
    #[serde(default)]
    pub loads: Loads,
}

fn default_terms() -> Vec<TermSpec> {
    vec![TermSpec::new(TermKind::Stretch), TermSpec::new(TermKind::Bend)]
}

/// Invalid model input; every message names the offending value.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A parameter out of its range (non-finite, non-positive, negative...).
    #[error("{what} = {value} is invalid: expected {expected}")]
    InvalidValue {
        /// Which parameter, with its unit.
        what: String,
        /// Its value.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// A fixed node that does not exist.
    #[error("fixed node {node} does not exist: the mesh has {n_nodes} nodes (0..{n_nodes})")]
    FixedNodeOutOfRange {
        /// The node (0-based).
        node: usize,
        /// Node count.
        n_nodes: usize,
    },
    /// A fixed DOF that does not exist.
    #[error(
        "fixed DOF {dof} does not exist: the model has {n_dofs} DOFs (0..{n_dofs}, DOF 3i+c = coordinate c of node i)"
    )]
    FixedDofOutOfRange {
        /// The DOF (0-based).
        dof: usize,
        /// DOF count.
        n_dofs: usize,
    },
    /// Every DOF is fixed: there is nothing to solve for.
    #[error("no free DOF: all {n_dofs} DOFs are fixed, nothing to solve for")]
    NoFreeDof {
        /// DOF count.
        n_dofs: usize,
    },
    /// A point force on a node that does not exist.
    #[error("point force on node {node}, but the mesh has {n_nodes} nodes (0..{n_nodes})")]
    PointForceNodeOutOfRange {
        /// The node (0-based).
        node: usize,
        /// Node count.
        n_nodes: usize,
    },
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
    /// A term could not be built (e.g. analytic backend requested for a term without one).
    #[error("term: {0}")]
    Energy(#[from] EnergyError),
}

impl ModelError {
    /// An [`ModelError::InvalidValue`].
    pub fn invalid(what: impl Into<String>, value: f64, expected: &'static str) -> Self {
        Self::InvalidValue { what: what.into(), value, expected }
    }
}

fn positive(what: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(ModelError::invalid(what, v, "a finite value > 0")) }
}

fn non_negative(what: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(ModelError::invalid(what, v, "a finite value >= 0")) }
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
    /// Velocities `v = dq/dt` (m/s), 3N entries, zero on fixed DOFs.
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
    terms: Vec<TermSpec>,
    user_terms: Vec<Box<dyn ElasticTerm>>,
    mass: Option<MassSpec>,
    boundary: Boundary,
    loads: Loads,
}

impl ModelBuilder {
    /// Use `material` for the built-in terms and for density-based masses.
    pub fn material(mut self, material: Material) -> Self {
        self.material = Some(material);
        self
    }
    /// Add the stretching term with the AD backend.
    pub fn stretch(self) -> Self {
        self.with_term(TermSpec::new(TermKind::Stretch))
    }
    /// Add the bending term with the AD backend.
    pub fn bend(self) -> Self {
        self.with_term(TermSpec::new(TermKind::Bend))
    }
    /// Add a built-in term with a chosen backend.
    pub fn with_term(mut self, spec: TermSpec) -> Self {
        self.terms.push(spec);
        self
    }
    /// Add built-in terms.
    pub fn terms(mut self, specs: &[TermSpec]) -> Self {
        self.terms.extend_from_slice(specs);
        self
    }
    /// Add a user term (any [`ElasticTerm`], e.g. a [`energy::StencilTerm`] of one's own
    /// stencil). Its node indices must refer to this mesh.
    pub fn term(mut self, term: Box<dyn ElasticTerm>) -> Self {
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
        self.loads.point_forces.push(PointForce { node, force });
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
        let need_material = |what: &str| -> Result<Material, ModelError> {
            self.material.ok_or_else(|| {
                ModelError::invalid(format!("material for the {what} (Young's modulus, Pa)"), f64::NAN, "a material")
            })
        };
        let mut terms: Vec<Box<dyn ElasticTerm>> = Vec::new();
        for spec in &self.terms {
            let mut term: Box<dyn ElasticTerm> = match spec.kind {
                TermKind::Stretch => {
                    let m = need_material("stretch term")?;
                    Box::new(energy::stretch::term(&rest_mesh, &topology, m.youngs_modulus, m.thickness)?)
                }
                TermKind::Bend => {
                    let m = need_material("bend term")?;
                    Box::new(energy::hinge::term(&rest_mesh, &topology, m.youngs_modulus, m.thickness)?)
                }
            };
            term.set_backend(spec.backend)?;
            terms.push(term);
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
            terms.push(t);
        }
        let masses = match &self.mass {
            None => vec![0.0; n],
            Some(MassSpec::Total(m)) => {
                non_negative("total mass (kg)", *m)?;
                vec![m / n as f64; n]
            }
            Some(MassSpec::Density(rho)) => {
                non_negative("density (kg/m^3)", *rho)?;
                let h = need_material("density-based mass")?.thickness;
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
                    non_negative(&format!("mass of node {i} (kg)"), mi)?;
                }
                m.clone()
            }
        };
        let free = self.boundary.free_mask(n)?;
        self.loads.validate(n)?;
        if self.loads.gravity.is_some_and(|g| g.iter().any(|&c| c != 0.0)) && masses.iter().all(|&m| m == 0.0) {
            return Err(ModelError::GravityWithoutMass);
        }
        let f_ext = self.loads.force_vector(&rest_mesh, &masses);
        let q0 = mesh.dofs();
        let (mut lo, mut hi) = (mesh.positions[0], mesh.positions[0]);
        for p in &mesh.positions {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let length_scale = (hi - lo).norm();
        Ok(Model {
            mesh,
            rest_mesh,
            topology,
            material: self.material,
            terms,
            masses,
            free,
            boundary: self.boundary,
            loads: self.loads,
            f_ext,
            q0,
            length_scale,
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
    masses: Vec<f64>,
    free: Vec<bool>,
    boundary: Boundary,
    loads: Loads,
    f_ext: Vec<f64>,
    q0: Vec<f64>,
    length_scale: f64,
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
            terms: Vec::new(),
            user_terms: Vec::new(),
            mass: None,
            boundary: Boundary::default(),
            loads: Loads::default(),
        }
    }

    /// Build a model from its serde description.
    pub fn from_spec(mesh: TriMesh, spec: &ModelSpec) -> Result<Model, ModelError> {
        let mut b = Self::builder(mesh, spec.material).terms(&spec.terms).boundary(spec.boundary.clone());
        b = b.loads(spec.loads.clone());
        if let Some(m) = &spec.mass {
            b = b.mass(m.clone());
        }
        b.build()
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
    /// The elastic terms, in assembly order (built-in terms first, then user terms).
    pub fn terms(&self) -> &[Box<dyn ElasticTerm>] {
        &self.terms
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
    /// Number of DOFs (3 per node).
    pub fn n_dofs(&self) -> usize {
        self.free.len()
    }
    /// Free-DOF mask (3N entries, `true` = free).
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
    /// The external (dead) force vector (N, 3N entries), gravity + surface load + point forces.
    pub fn external_force(&self) -> &[f64] {
        &self.f_ext
    }
    /// Initial positions (m), 3N entries.
    pub fn initial_positions(&self) -> &[f64] {
        &self.q0
    }
    /// Diagonal of the initial mesh's bounding box (m): the length scale of convergence tests.
    pub fn length_scale(&self) -> f64 {
        self.length_scale
    }
    /// The initial state: mesh positions, zero velocity, t = 0.
    pub fn initial_state(&self) -> State {
        State { time: 0.0, step: 0, q: self.q0.clone(), v: vec![0.0; self.q0.len()] }
    }
    /// Elastic energy (J) at `q` (m).
    pub fn elastic_energy(&self, q: &[f64]) -> f64 {
        self.terms.iter().map(|t| t.energy(q)).sum()
    }
    /// Work (J) done by the external loads from the initial positions to `q`:
    /// `f_ext . (q - q0)`.
    pub fn external_work(&self, q: &[f64]) -> f64 {
        self.f_ext.iter().zip(q).zip(&self.q0).map(|((f, q), q0)| f * (q - q0)).sum()
    }
    /// Potential energy (J): elastic energy minus the work of the loads, zero-referenced at
    /// the initial positions for the load part.
    pub fn potential_energy(&self, q: &[f64]) -> f64 {
        self.elastic_energy(q) - self.external_work(q)
    }
    /// Kinetic energy (J) `1/2 sum m_i |v_i|^2` at velocities `v` (m/s).
    pub fn kinetic_energy(&self, v: &[f64]) -> f64 {
        v.iter().enumerate().map(|(d, v)| 0.5 * self.masses[d / 3] * v * v).sum()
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
        Material { youngs_modulus: 1e7, thickness: 1e-3 }
    }

    #[test]
    fn invalid_inputs_name_the_value() {
        let e = Model::builder(mesh(), Material { youngs_modulus: -1.0, thickness: 1e-3 }).stretch().build();
        assert!(e.unwrap_err().to_string().contains("youngs_modulus (Pa) = -1"));
        let e = Model::builder(mesh(), Material { youngs_modulus: 1e7, thickness: 0.0 }).build();
        assert!(e.unwrap_err().to_string().contains("thickness (m) = 0"));
        let e = Model::builder(mesh(), Material { youngs_modulus: f64::NAN, thickness: 1e-3 }).build();
        assert!(e.unwrap_err().to_string().contains("NaN"));
        let e = Model::builder(mesh(), mat()).mass(MassSpec::Density(-2.0)).build().unwrap_err();
        assert!(e.to_string().contains("density (kg/m^3) = -2"), "{e}");
        let e = Model::builder(mesh(), mat()).mass(MassSpec::Total(-0.1)).build().unwrap_err();
        assert!(e.to_string().contains("total mass (kg) = -0.1"), "{e}");
        let e = Model::builder(mesh(), mat()).fix_nodes([9]).build().unwrap_err();
        assert!(matches!(e, ModelError::FixedNodeOutOfRange { node: 9, n_nodes: 9 }), "{e}");
        let e = Model::builder(mesh(), mat()).fix_dofs([27]).build().unwrap_err();
        assert!(matches!(e, ModelError::FixedDofOutOfRange { dof: 27, n_dofs: 27 }), "{e}");
        let e = Model::builder(mesh(), mat()).fix_nodes(0..9).build().unwrap_err();
        assert_eq!(e.to_string(), "no free DOF: all 27 DOFs are fixed, nothing to solve for");
        let e = Model::builder(mesh(), mat()).point_force(12, [0.0, 0.0, 1.0]).build().unwrap_err();
        assert!(matches!(e, ModelError::PointForceNodeOutOfRange { node: 12, .. }), "{e}");
        let e = Model::builder(mesh(), mat()).gravity([0.0, 0.0, -9.81]).build().unwrap_err();
        assert!(matches!(e, ModelError::GravityWithoutMass));
        let e = Model::builder(mesh(), mat()).point_force(0, [0.0, f64::INFINITY, 1.0]).build().unwrap_err();
        assert!(e.to_string().contains("point force on node 0 (N) = inf"), "{e}");
    }

    #[test]
    fn masses_loads_and_free_mask() {
        let m = Model::builder(mesh(), mat())
            .stretch()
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
    fn spec_round_trips_through_toml() {
        let text = r#"
            material = { youngs_modulus = 1e7, thickness = 1e-3 }
            mass = { total = 0.01 }
            terms = [{ kind = "stretch" }, { kind = "bend", backend = "analytic" }]
            boundary = { fixed_nodes = [0, 1, 2] }
            loads = { gravity = [0.0, 0.0, -9.81] }
        "#;
        let spec: ModelSpec = toml::from_str(text).unwrap();
        assert_eq!(spec.terms[1], TermSpec { kind: TermKind::Bend, backend: Backend::Analytic });
        assert_eq!(spec.mass, Some(MassSpec::Total(0.01)));
        let back: ModelSpec = toml::from_str(&toml::to_string(&spec).unwrap()).unwrap();
        assert_eq!(back, spec);
        let model = Model::from_spec(mesh(), &spec).unwrap();
        assert_eq!(model.terms()[1].backend(), Backend::Analytic);
        assert!(toml::from_str::<ModelSpec>("material = { youngs_modulus = 1.0, thickness = 1.0, nu = 0.3 }").is_err());
    }
}
