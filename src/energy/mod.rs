//! Energies: the extension point of lamina.
//!
//! An energy term is a [`Stencil`]: one generic `energy` function over the coordinates of a
//! small group of nodes (an edge: 2 nodes, N = 6; a triangle: N = 9; a hinge: N = 12) and
//! its rest data. Its gradient and Hessian come from [`crate::diff`]: dual numbers, or a
//! hand-derived kernel ([`Stencil::analytic`]) where one exists, or references (num-dual,
//! finite differences). [`StencilTerm`] binds a stencil to its node lists and rest data
//! and is what the assembler and the stepper see, through the object-safe [`ElasticTerm`].
//!
//! Local index order: DOF `3a + c` of a stencil is coordinate `c` (x, y, z) of its node `a`,
//! in the order of the node list (for a hinge: x0, x1 on the shared edge, x2 on the first
//! triangle, x3 on the second).

/// The [`ElasticTerm`] settings methods of a term with fields `name` (`String`), `backend` and
/// `hessian_mode`, used inside `impl ElasticTerm for ..`:
/// - `term_settings!(stencil)`: `name`, `set_name`, `backend`, `set_backend` and
///   `hessian_mode` of a term over one stencil type (field `stencil: S`; `analytic` refused
///   where the stencil has no kernel): [`StencilTerm`], [`DofTerm`];
/// - `term_settings!(ad_only)`: the same and `set_hessian_mode`, for a hand-written term with
///   no analytic kernel and no strain form (contact terms: `analytic` and `gauss_newton`
///   refused with the usual errors).
macro_rules! term_settings {
    (@accessors) => {
        fn name(&self) -> &str {
            &self.name
        }
        fn set_name(&mut self, name: &str) {
            self.name = name.to_string();
        }
        fn backend(&self) -> $crate::energy::Backend {
            self.backend
        }
        fn hessian_mode(&self) -> $crate::energy::HessianMode {
            self.hessian_mode
        }
    };
    (stencil) => {
        $crate::energy::term_settings!(@accessors);
        fn set_backend(&mut self, backend: $crate::energy::Backend) -> Result<(), $crate::energy::EnergyError> {
            if backend == $crate::energy::Backend::Analytic && !self.stencil.has_analytic() {
                return Err($crate::energy::EnergyError::NoAnalytic { term: self.name.clone() });
            }
            self.backend = backend;
            Ok(())
        }
    };
    (ad_only) => {
        $crate::energy::term_settings!(@accessors);
        fn set_backend(&mut self, backend: $crate::energy::Backend) -> Result<(), $crate::energy::EnergyError> {
            if backend == $crate::energy::Backend::Analytic {
                return Err($crate::energy::EnergyError::NoAnalytic { term: self.name.clone() });
            }
            self.backend = backend;
            Ok(())
        }
        fn set_hessian_mode(&mut self, mode: $crate::energy::HessianMode) -> Result<(), $crate::energy::EnergyError> {
            if mode == $crate::energy::HessianMode::GaussNewton {
                return Err($crate::energy::EnergyError::NoStrainForm { term: self.name.clone() });
            }
            self.hessian_mode = mode;
            Ok(())
        }
    };
}
pub(crate) use term_settings;

pub mod actuated_bend;
pub mod buoyancy;
pub mod discrete_shell;
pub mod dof_term;
pub mod drag;
pub mod field;
pub mod hinge;
pub mod material;
pub mod membrane;
pub mod midedge;
pub mod pressure;
pub mod registry;
pub mod step;
pub mod stretch;
mod term;
pub mod tether;
pub mod viscous_damping;

pub use crate::diff::{Backend, Derivs, HessianMode, Stencil, StencilDim};
pub use dof_term::DofTerm;
pub use field::{Field, FieldLocation, Merge};
pub use material::{Material, MaterialError, MaterialField};
pub use registry::{BuiltTerm, NoParams, Registry, TermContext, TermKind, TermSpec};
pub use step::{StepData, StepHandle};
pub use term::{
    EdgeTerm, ElasticTerm, HingeTerm, NodeTerm, Projection, StencilDofs, StencilNodes, StencilTerm, StencilVisitor,
    TriangleTerm,
};

/// Errors of energy set-up.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum EnergyError {
    /// The Gauss-Newton Hessian was asked for a term without a strain form.
    #[error("term '{term}' does not define a strain (E = 1/2 k s^2); use hessian = \"exact\"")]
    NoStrainForm {
        /// The term's name.
        term: String,
    },
    /// The analytic backend was asked for a term that has no hand-derived kernel.
    #[error("term '{term}' has no analytic kernel; use backend = \"ad\"")]
    NoAnalytic {
        /// The term's name.
        term: String,
    },
    /// A stencil refers to a node that does not exist.
    #[error("term '{term}': stencil {stencil} refers to node {node}, but there are only {n_nodes} nodes")]
    NodeOutOfRange {
        /// The term's name.
        term: String,
        /// Stencil index (0-based).
        stencil: usize,
        /// The offending node index (0-based).
        node: usize,
        /// Number of nodes.
        n_nodes: usize,
    },
    /// Rest data and stencil lists differ in length.
    #[error("term '{term}': {stencils} stencils but {rest} rest entries")]
    RestLength {
        /// The term's name.
        term: String,
        /// Number of stencils.
        stencils: usize,
        /// Number of rest entries.
        rest: usize,
    },
    /// A scene names a kind that is not registered.
    #[error("unknown term kind \"{kind}\"; registered kinds: {known}")]
    UnknownKind {
        /// The kind asked for.
        kind: String,
        /// The registered kinds, comma-separated.
        known: String,
    },
    /// A kind's parameters do not deserialize (unknown key, missing key, wrong type).
    #[error("term kind \"{kind}\": {message}")]
    Params {
        /// The kind.
        kind: String,
        /// The offending key, when the problem is an unknown key.
        field: Option<String>,
        /// serde's explanation.
        message: String,
    },
    /// A kind that needs the material was built without one.
    #[error("term kind \"{kind}\" needs a material (youngs_modulus, thickness)")]
    NeedsMaterial {
        /// The kind.
        kind: String,
    },
    /// A kind that needs the Poisson ratio was built with a material without one.
    #[error("term kind \"{kind}\" needs material.poisson_ratio (-1 < nu <= 0.5)")]
    NeedsPoissonRatio {
        /// The kind.
        kind: String,
    },
    /// The material is invalid.
    #[error(transparent)]
    Material(#[from] MaterialError),
    /// A term's input other than a number is not acceptable (a file it reads).
    #[error("{what}: {message}")]
    Input {
        /// Which parameter (`shape.file`, ...).
        what: String,
        /// What is wrong (the file's own error, with its path and line).
        message: String,
    },
    /// A start state (the rest mesh, an `initial.vtu` frame, an `initial.state`) that a
    /// contact term cannot hold ([`ElasticTerm::check_start`]): two triangles that intersect,
    /// a gap at or below 0.
    #[error("{what}; {advice}")]
    Inadmissible {
        /// What is wrong, naming the primitives (triangles and their nodes, nodes, 0-based)
        /// and the distances (m).
        what: String,
        /// What to do.
        advice: String,
    },
    /// A rest or stencil value is not acceptable.
    #[error("{what} = {value} is invalid: expected {expected}")]
    InvalidParameter {
        /// Which parameter.
        what: String,
        /// Its value.
        value: f64,
        /// What was expected.
        expected: String,
    },
}
