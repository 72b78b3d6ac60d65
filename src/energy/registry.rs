//! The term registry: every energy a scene can name, built-in or a user's, by its `kind`.
//!
//! A kind is a type implementing [`TermKind`]: its name, a serde parameter struct (unknown
//! keys rejected, defaults documented in the struct) and a constructor from those parameters
//! and the model's rest state ([`TermContext`]) to a `Box<dyn ElasticTerm>`. A scene's term
//! table is a [`TermSpec`]: the kind, the keys every term has (`backend`, `hessian`, `name`)
//! and the kind's own parameters in the same table:
//!
//! ```toml
//! terms = [{ kind = "stretch" }, { kind = "bend", backend = "analytic" }, { kind = "tether", stiffness = 1.0 }]
//! ```
//!
//! [`Registry::builtin`] ([`crate::kinds`]) holds lamina's own kinds, registered exactly as a user's are; a
//! program with kinds of its own adds them ([`Registry::add`]) and hands the registry to
//! [`crate::app::main_with`] to get the whole command line.

use super::material::Material;
use super::{Backend, ElasticTerm, EnergyError, HessianMode, StepHandle};
use crate::mesh::{Topology, TriMesh};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

std::thread_local! {
    /// Set by [`TermContext::poisson_ratio`] while [`Registry::build`] builds a term, so that
    /// the model summary can say which terms' constants depend on `nu`.
    static READS_POISSON_RATIO: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// What a term's constructor gets: the rest state of the model.
pub struct TermContext<'a> {
    /// The rest mesh (m): rest lengths, angles and areas are measured on it.
    pub mesh: &'a TriMesh,
    /// Its edges and hinges.
    pub topology: &'a Topology,
    /// The scene's material, if one was given.
    pub material: Option<&'a Material>,
    /// The lumped node masses (kg), one per node (zeros without a mass).
    pub masses: &'a [f64],
    /// The model's solve data: hand it to a step-dependent term
    /// ([`super::StencilTerm::with_step`]).
    pub step: &'a StepHandle,
    /// The kind being built (for messages).
    pub kind: &'a str,
    /// The folder relative file paths in parameters are relative to: the scene file's
    /// folder (the current folder, `""`, for a model built in code).
    pub dir: &'a std::path::Path,
    /// The model's DOF groups so far ([`crate::dofs`]); a term that gathers DOFs other than
    /// node coordinates asks for its group with [`TermContext::edge_dofs`].
    pub dofs: &'a std::cell::RefCell<crate::dofs::DofLayout>,
    /// The model's external loads ([`crate::loads::Loads`]): a term that acts with gravity
    /// (`buoyancy`) follows `loads.gravity` and `loads.gravity_profile`.
    pub loads: &'a crate::loads::Loads,
    /// Per node: all three of its coordinates are fixed or moved ([`crate::bc::Boundary`],
    /// `[[boundary.move]]`), so the solvers never move it freely (empty: unknown, e.g. a
    /// term built outside a model). `pressure`'s `form = "auto"` reads it.
    pub held: &'a [bool],
}

impl TermContext<'_> {
    /// The material, or an error naming the term that needs it.
    pub fn material(&self) -> Result<&Material, EnergyError> {
        self.material.ok_or_else(|| EnergyError::NeedsMaterial { kind: self.kind.to_string() })
    }

    /// The material's Poisson ratio `nu`, or an error naming the term that needs it (no
    /// material, or a material without `poisson_ratio`).
    pub fn poisson_ratio(&self) -> Result<f64, EnergyError> {
        READS_POISSON_RATIO.with(|r| r.set(true));
        self.material()?.require_poisson_ratio(self.kind)
    }

    /// The offset in `q` of the one-scalar-per-edge DOF group `name` (unit `unit`), created
    /// after the existing groups the first time it is asked for and shared by every term that
    /// asks for the same name: entry `offset + e` belongs to edge `e` of
    /// [`Topology::edges`].
    pub fn edge_dofs(&self, name: &str, unit: &'static str) -> usize {
        self.dofs.borrow_mut().edge_scalars(name, unit)
    }

    /// The number of DOFs of the model's groups so far.
    pub fn n_dofs(&self) -> usize {
        self.dofs.borrow().n_dofs()
    }
}

/// An energy a scene can name. Implement it once per term (usually on the stencil type) and
/// register it with [`Registry::add`].
pub trait TermKind: 'static {
    /// The name scenes use (`kind = "..."`), lower-case with underscores.
    const KIND: &'static str;
    /// One line saying what the term is, with its formula and units.
    const SUMMARY: &'static str;
    /// The term's own scene parameters; use `#[serde(deny_unknown_fields)]` and document
    /// each field's unit and default. `()`-like kinds use an empty struct.
    type Params: DeserializeOwned + Serialize;
    /// Build the term on the model's rest state.
    fn build(params: &Self::Params, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError>;
}

/// A scene's term table: `{ kind = "...", backend = "...", hessian = "...", name = "...",
/// <the kind's parameters> }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TermSpec {
    /// The registered kind (required).
    pub kind: String,
    /// How gradient and Hessian are computed: `ad` (default), `analytic`, `num_dual`, `fd`.
    #[serde(default)]
    pub backend: Backend,
    /// Which Hessian: `exact` (default), `gauss_newton` or `projected` (each stencil's exact
    /// Hessian projected onto the positive semi-definite matrices).
    #[serde(default)]
    pub hessian: HessianMode,
    /// Name in outputs (energy.csv column, VTU field `<name>_energy_density`); default: the
    /// stencil's name (`stretch`, `bend`, ...). Give one when a scene uses a kind twice.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The kind's own parameters (checked by the kind's parameter struct).
    #[serde(flatten)]
    pub params: toml::Table,
}

impl TermSpec {
    /// A term of `kind` with default backend, Hessian and parameters.
    pub fn new(kind: impl Into<String>) -> Self {
        Self {
            kind: kind.into(),
            backend: Backend::Ad,
            hessian: HessianMode::Exact,
            name: None,
            params: toml::Table::new(),
        }
    }
    /// With `backend`.
    pub fn backend(mut self, backend: Backend) -> Self {
        self.backend = backend;
        self
    }
    /// With Hessian mode `mode`.
    pub fn hessian(mut self, mode: HessianMode) -> Self {
        self.hessian = mode;
        self
    }
    /// With parameter `key` = `value` (any TOML value: `1.0`, `"text"`, ...).
    pub fn param(mut self, key: &str, value: impl Into<toml::Value>) -> Self {
        self.params.insert(key.to_string(), value.into());
        self
    }
}

/// A term built from a [`TermSpec`], with what the summary reports about it.
pub struct BuiltTerm {
    /// The term.
    pub term: Box<dyn ElasticTerm>,
    /// The kind's parameters with defaults filled in (JSON).
    pub params: serde_json::Value,
    /// Whether the constructor read the material's Poisson ratio
    /// ([`TermContext::poisson_ratio`]): its constants (e.g. `D = Y h^3/(12 (1 - nu^2))`)
    /// depend on `nu`.
    pub reads_poisson_ratio: bool,
}

type BuildFn = fn(&toml::Table, &TermContext<'_>) -> Result<BuiltTerm, EnergyError>;

#[derive(Clone, Copy)]
struct Entry {
    kind: &'static str,
    summary: &'static str,
    build: BuildFn,
}

fn build_kind<K: TermKind>(params: &toml::Table, ctx: &TermContext<'_>) -> Result<BuiltTerm, EnergyError> {
    let p = K::Params::deserialize(toml::Value::Table(params.clone())).map_err(|e| {
        let message = e.message().trim().to_string();
        let field = message.strip_prefix("unknown field `").and_then(|r| r.split('`').next()).map(str::to_string);
        EnergyError::Params { kind: K::KIND.to_string(), field, message }
    })?;
    let term = K::build(&p, ctx)?;
    let params = serde_json::to_value(&p).unwrap_or(serde_json::Value::Null);
    Ok(BuiltTerm { term, params, reads_poisson_ratio: false })
}

/// The kinds a scene can name. Cheap to clone.
#[derive(Clone, Default)]
pub struct Registry {
    entries: Vec<Entry>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.kinds()).finish()
    }
}

impl Registry {
    /// No kinds at all.
    pub fn empty() -> Self {
        Self::default()
    }

    /// Register kind `K`; a kind of the same name registered earlier (a built-in one, say)
    /// is replaced.
    pub fn add<K: TermKind>(&mut self) -> &mut Self {
        self.entries.retain(|e| e.kind != K::KIND);
        self.entries.push(Entry { kind: K::KIND, summary: K::SUMMARY, build: build_kind::<K> });
        self
    }

    /// The registered kind names, sorted.
    pub fn kinds(&self) -> Vec<&'static str> {
        let mut k: Vec<_> = self.entries.iter().map(|e| e.kind).collect();
        k.sort_unstable();
        k
    }

    /// `(kind, summary)` of every registered kind, sorted by kind.
    pub fn describe(&self) -> Vec<(&'static str, &'static str)> {
        let mut k: Vec<_> = self.entries.iter().map(|e| (e.kind, e.summary)).collect();
        k.sort_unstable();
        k
    }

    /// True if `kind` is registered.
    pub fn contains(&self, kind: &str) -> bool {
        self.entries.iter().any(|e| e.kind == kind)
    }

    /// Build the term `spec` describes on the rest state `ctx` (its `kind` field is ignored:
    /// `spec.kind` decides), with the spec's backend, Hessian mode and name applied.
    pub fn build(&self, spec: &TermSpec, ctx: &TermContext<'_>) -> Result<BuiltTerm, EnergyError> {
        let entry = self
            .entries
            .iter()
            .find(|e| e.kind == spec.kind)
            .ok_or_else(|| EnergyError::UnknownKind { kind: spec.kind.clone(), known: self.kinds().join(", ") })?;
        let ctx = TermContext { kind: entry.kind, ..*ctx };
        READS_POISSON_RATIO.with(|r| r.set(false));
        let mut built = (entry.build)(&spec.params, &ctx)?;
        built.reads_poisson_ratio = READS_POISSON_RATIO.with(|r| r.replace(false));
        built.term.set_backend(spec.backend)?;
        built.term.set_hessian_mode(spec.hessian)?;
        if let Some(name) = &spec.name {
            built.term.set_name(name);
        }
        Ok(built)
    }
}

/// An empty parameter table, for kinds that take no parameters (`{ kind = "stretch" }`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate;

    fn ctx_parts() -> (TriMesh, Topology, Material) {
        let mesh = generate::rectangle(3, 3, 0.02, 0.02, generate::Diagonal::Alternating).unwrap();
        let topo = Topology::new(&mesh).unwrap();
        (mesh, topo, Material::new(1e7, 1e-3))
    }

    #[test]
    fn builds_builtin_kinds_with_backend_hessian_and_name() {
        let (mesh, topology, m) = ctx_parts();
        let (masses, step) = (vec![0.0; mesh.n_nodes()], StepHandle::default());
        let dofs = std::cell::RefCell::new(crate::dofs::DofLayout::positions(mesh.n_nodes(), topology.edges.len()));
        let ctx = TermContext {
            mesh: &mesh,
            topology: &topology,
            material: Some(&m),
            masses: &masses,
            step: &step,
            kind: "",
            dir: std::path::Path::new(""),
            dofs: &dofs,
            loads: &crate::loads::Loads::default(),
            held: &[],
        };
        let r = Registry::builtin();
        assert_eq!(
            r.kinds(),
            vec![
                "actuated_bend",
                "bend",
                "buoyancy",
                "discrete_shell",
                "drag",
                "membrane",
                "midedge",
                "obstacle",
                "pressure",
                "self_contact",
                "stretch",
                "tether",
                "viscous_damping",
            ]
        );
        let spec = TermSpec::new("bend").backend(Backend::Analytic).hessian(HessianMode::GaussNewton);
        let b = r.build(&spec, &ctx).unwrap();
        assert_eq!(b.term.name(), "bend");
        assert_eq!(b.term.len(), topology.hinges.len());
        assert_eq!((b.term.backend(), b.term.hessian_mode()), (Backend::Analytic, HessianMode::GaussNewton));
        let mut spec = TermSpec::new("stretch");
        spec.name = Some("membrane_springs".into());
        assert_eq!(r.build(&spec, &ctx).unwrap().term.name(), "membrane_springs");
    }

    #[test]
    fn unknown_kinds_keys_and_missing_material_are_typed_errors() {
        let (mesh, topology, m) = ctx_parts();
        let (masses, step) = (vec![0.0; mesh.n_nodes()], StepHandle::default());
        let dofs = std::cell::RefCell::new(crate::dofs::DofLayout::positions(mesh.n_nodes(), topology.edges.len()));
        let ctx = TermContext {
            mesh: &mesh,
            topology: &topology,
            material: Some(&m),
            masses: &masses,
            step: &step,
            kind: "",
            dir: std::path::Path::new(""),
            dofs: &dofs,
            loads: &crate::loads::Loads::default(),
            held: &[],
        };
        let r = Registry::builtin();
        let e = r.build(&TermSpec::new("spring"), &ctx).err().unwrap();
        assert_eq!(
            e.to_string(),
            "unknown term kind \"spring\"; registered kinds: actuated_bend, bend, buoyancy, discrete_shell, drag, membrane, midedge, obstacle, pressure, self_contact, stretch, tether, viscous_damping"
        );
        let e = r.build(&TermSpec::new("stretch").param("stiffnes", 1.0), &ctx).err().unwrap();
        assert!(matches!(&e, EnergyError::Params { field: Some(f), .. } if f == "stiffnes"), "{e}");
        assert!(e.to_string().contains("unknown field `stiffnes`"), "{e}");
        let ctx = TermContext { material: None, ..ctx };
        let e = r.build(&TermSpec::new("bend"), &ctx).err().unwrap();
        assert_eq!(e.to_string(), "term kind \"bend\" needs a material (youngs_modulus, thickness)");
    }
}
