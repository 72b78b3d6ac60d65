//! Energies: the extension point of lamina.
//!
//! An energy term is a [`Stencil`]: one generic `energy` function over the coordinates of a
//! small group of nodes (an edge: 2 nodes, N = 6; a triangle: N = 9; a hinge: N = 12) and
//! its rest data. Its gradient and Hessian come from dual numbers ([`ad`]), or from a
//! hand-derived kernel ([`Stencil::analytic`]) where one exists, or from finite differences
//! ([`fd`], a slow reference). [`StencilTerm`] binds a stencil to its node lists and rest data
//! and is what the assembler and the stepper see, through the object-safe [`ElasticTerm`].
//!
//! Local index order: DOF `3a + c` of a stencil is coordinate `c` (x, y, z) of its node `a`,
//! in the order of the node list (for a hinge: x0, x1 on the shared edge, x2 on the first
//! triangle, x3 on the second).

pub mod ad;
pub mod fd;
pub mod hinge;
mod hinge_analytic;
pub mod numdual;
pub mod stretch;
pub mod tape;
mod term;

pub use term::{EdgeTerm, ElasticTerm, HingeTerm, NodeTerm, ScatterMap, StencilTerm, StencilVisitor, TriangleTerm};

use crate::real::Real;
use nalgebra::{SMatrix, SVector};
use std::fmt;

/// Value, gradient and Hessian of one stencil's energy (J, J/m, J/m^2), local DOF order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Derivs<const N: usize> {
    /// Energy (J).
    pub value: f64,
    /// Gradient dE/dx (N = J/m).
    pub grad: SVector<f64, N>,
    /// Hessian d2E/dx2 (N/m), symmetric.
    pub hess: SMatrix<f64, N, N>,
}

impl<const N: usize> Derivs<N> {
    /// All zero.
    pub fn zeros() -> Self {
        Self { value: 0.0, grad: SVector::zeros(), hess: SMatrix::zeros() }
    }
}

/// One stencil of an energy over N = 3 x (nodes) coordinates.
///
/// Write [`Stencil::energy`] once, generic over [`Real`]; lamina differentiates it. Set
/// [`Stencil::TRANSLATION_INVARIANT`] when the energy depends only on differences of node
/// positions (every internal elastic energy does): the AD backend then differentiates with
/// respect to N - 3 relative coordinates only, which is markedly cheaper.
pub trait Stencil<const N: usize>: Send + Sync + 'static {
    /// Per-stencil rest data: rest length, rest angle, stiffness, ...
    type Rest: Copy + Send + Sync + fmt::Debug + 'static;

    /// True if `energy(x + t) == energy(x)` for every translation `t` of all nodes.
    const TRANSLATION_INVARIANT: bool = false;

    /// Short name of the term ("stretch", "bend", ...), used in outputs.
    fn name(&self) -> &'static str;

    /// The energy (J) of one stencil at coordinates `x` (m), local DOF order.
    fn energy<T: Real>(&self, x: &SVector<T, N>, rest: &Self::Rest) -> T;

    /// Hand-derived value, gradient and Hessian, where one exists (the `analytic` backend).
    fn analytic(&self, _x: &SVector<f64, N>, _rest: &Self::Rest) -> Option<Derivs<N>> {
        None
    }

    /// For energies of the form `E = 1/2 k s(x)^2`: the strain `s` (dimensionless, or rad
    /// for angles) and the stiffness `k` (J). Enables [`HessianMode::GaussNewton`].
    fn strain<T: Real>(&self, _x: &SVector<T, N>, _rest: &Self::Rest) -> Option<(T, f64)> {
        None
    }

    /// Whether [`Stencil::analytic`] is implemented (so that the backend can be checked
    /// when it is chosen rather than at the first evaluation).
    fn has_analytic(&self) -> bool {
        false
    }
}

/// How a term's gradient and Hessian are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// Automatic differentiation of the generic energy ([`ad_derivs`]: forward duals or the tape).
    #[default]
    Ad,
    /// The stencil's hand-derived kernel ([`Stencil::analytic`]).
    Analytic,
    /// Hyper-dual numbers from num-dual, one Hessian entry per evaluation (slow reference).
    NumDual,
    /// Central finite differences of the energy (slow, inaccurate reference).
    Fd,
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Backend::Ad => "ad",
            Backend::Analytic => "analytic",
            Backend::NumDual => "num_dual",
            Backend::Fd => "fd",
        })
    }
}

/// Which Hessian a term delivers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HessianMode {
    /// The exact Hessian.
    #[default]
    Exact,
    /// Gauss-Newton: for an energy `1/2 k s(x)^2` ([`Stencil::strain`]), `H = k grad(s)
    /// grad(s)^T`, from a first-order AD pass. Positive semi-definite and cheap; Newton then
    /// converges linearly rather than quadratically (the dropped term `k s Hess(s)` vanishes
    /// at zero strain).
    GaussNewton,
}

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
    /// A material or rest value is not physical.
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

/// Gradient and Hessian of a stencil by the chosen backend.
pub fn derivs<S: Stencil<N>, const N: usize, const R: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    backend: Backend,
) -> Derivs<N>
where
    nalgebra::Const<N>: ad::SizedDual2<N>,
    nalgebra::Const<R>: ad::SizedDual2<R>,
{
    match backend {
        Backend::Ad => ad_derivs::<S, N, R>(stencil, x, rest),
        Backend::Analytic => stencil.analytic(x, rest).unwrap_or_else(|| ad_derivs::<S, N, R>(stencil, x, rest)),
        Backend::NumDual => numdual::derivs(stencil, x, rest),
        Backend::Fd => fd::derivs(stencil, x, rest, fd::default_step(x)),
    }
}

/// The `ad` backend: forward-over-reverse on a tape ([`tape`]) for stencils with at least 9
/// variables (hinges and larger: the Hessian costs O(M) energy evaluations instead of
/// O(M^2)), forward second-order duals ([`ad`]) for smaller ones, where the tape's
/// bookkeeping costs more than it saves (measured: edge 22 ns forward vs 130 ns tape; hinge
/// 1.3 us forward vs 0.8 us tape, `cargo bench --bench kernels`).
#[inline]
pub fn ad_derivs<S: Stencil<N>, const N: usize, const R: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
) -> Derivs<N>
where
    nalgebra::Const<N>: ad::SizedDual2<N>,
    nalgebra::Const<R>: ad::SizedDual2<R>,
{
    let variables = if S::TRANSLATION_INVARIANT { R } else { N };
    if variables >= 9 { tape::derivs::<S, N, R>(stencil, x, rest) } else { ad::derivs::<S, N, R>(stencil, x, rest) }
}

/// Check Young's modulus (Pa) and thickness (m): both finite and positive.
pub fn check_material(youngs_modulus: f64, thickness: f64) -> Result<(), EnergyError> {
    for (what, v) in [("youngs_modulus (Pa)", youngs_modulus), ("thickness (m)", thickness)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(EnergyError::InvalidParameter {
                what: what.into(),
                value: v,
                expected: "a finite value > 0".into(),
            });
        }
    }
    Ok(())
}
