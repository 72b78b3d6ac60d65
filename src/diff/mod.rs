//! Differentiation: what a stencil energy is ([`Stencil`]), the scalar it is written over
//! ([`Real`]), and every way lamina differentiates it.
//!
//! An energy is one generic function `energy<T: Real>(x, rest) -> T` over the `N`
//! coordinates of a stencil. This module evaluates its value, gradient and Hessian by the
//! backend a term chooses ([`Backend`]), in the Hessian mode it chooses ([`HessianMode`]):
//!
//! | backend | how | module |
//! |---|---|---|
//! | `ad` | forward second-order duals below 9 variables, forward-over-reverse on a stack tape from 9 on | [`forward`], [`tape`] |
//! | `analytic` | the stencil's hand-derived kernel ([`Stencil::analytic`]) | the energy's own file |
//! | `num_dual` | num-dual's hyper-dual numbers, one Hessian entry per evaluation (slow reference) | [`numdual`] |
//! | `fd` | central finite differences of the energy (slow, inaccurate reference) | [`fd`] |
//!
//! [`evaluate`] (value, gradient, Hessian) and [`gradient`] (value, gradient) are the only
//! places a backend is dispatched; the assembler and the property tests go through them.
//!
//! Translation-invariant stencils ([`Stencil::TRANSLATION_INVARIANT`]) are differentiated
//! with respect to their `N - 3` relative coordinates `x_a - x_0`, which is markedly cheaper;
//! the count is supplied by [`StencilDim`] (implemented for `N = 3..=24`), so no caller names
//! it.
//!
//! Local index order: DOF `3a + c` of a stencil is coordinate `c` (x, y, z) of its node `a`.

#[macro_use]
mod ops;
pub mod fd;
pub mod forward;
pub mod numdual;
pub mod psd;
pub mod real;
pub mod tape;

pub use real::{Real, dot, node, norm};

use nalgebra::{Const, SMatrix, SVector};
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
/// respect to N - 3 relative coordinates only.
pub trait Stencil<const N: usize>: Send + Sync + 'static {
    /// Per-stencil rest data: rest length, rest angle, stiffness, ...
    type Rest: Copy + Send + Sync + fmt::Debug + 'static;

    /// True if `energy(x + t) == energy(x)` for every translation `t` of all nodes.
    const TRANSLATION_INVARIANT: bool = false;

    /// True if the rest data depend on the solve the stencil is evaluated in (time-varying
    /// magnitudes, the step's velocity, quantities lagged at the start of the step): the
    /// term then evaluates the stencil with [`Stencil::rest_in_step`] instead of its stored
    /// rest data.
    const STEP_DEPENDENT: bool = false;

    /// True if the energy is a dissipation potential of the step (a velocity-dependent force
    /// written as the gradient of a potential of the step's unknown, see
    /// [`crate::energy::step`]) rather than a stored energy: it is left out of
    /// [`crate::model::Model::elastic_energy`] and of energy outputs.
    const DISSIPATIVE: bool = false;

    /// Short name of the energy ("stretch", "bend", ...), used in outputs.
    fn name(&self) -> &'static str;

    /// The rest data of the stencil with nodes `nodes` (0-based) in the solve `step`, from
    /// its stored rest data (called only if [`Stencil::STEP_DEPENDENT`]; must not allocate).
    #[inline(always)]
    fn rest_in_step(&self, rest: &Self::Rest, _nodes: &[usize], _step: &crate::energy::StepData) -> Self::Rest {
        *rest
    }

    /// The energy (J) of one stencil at coordinates `x` (m), local DOF order.
    fn energy<T: Real>(&self, x: &SVector<T, N>, rest: &Self::Rest) -> T;

    /// Hand-derived value, gradient and Hessian, where one exists (the `analytic` backend).
    fn analytic(&self, _x: &SVector<f64, N>, _rest: &Self::Rest) -> Option<Derivs<N>> {
        None
    }

    /// A hand-derived value and gradient, where one is cheaper than [`Stencil::analytic`]'s
    /// full triple: what the `analytic` backend uses when only the gradient is asked for
    /// ([`gradient`]; line-search trials, reactions). Default `None`: the full kernel.
    fn analytic_gradient(&self, _x: &SVector<f64, N>, _rest: &Self::Rest) -> Option<(f64, SVector<f64, N>)> {
        None
    }

    /// For energies of the form `E = 1/2 k s(x)^2`: the strain `s` (dimensionless, or rad
    /// for angles) and the stiffness `k` (J). Enables [`HessianMode::GaussNewton`]; the
    /// property suite checks that it agrees with [`Stencil::energy`].
    fn strain<T: Real>(&self, _x: &SVector<T, N>, _rest: &Self::Rest) -> Option<(T, f64)> {
        None
    }

    /// Whether [`Stencil::analytic`] is implemented (so that the backend can be checked
    /// when it is chosen rather than at the first evaluation).
    fn has_analytic(&self) -> bool {
        false
    }
}

/// How a term's gradient and Hessian are computed (scene key `backend`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// Automatic differentiation of the generic energy ([`ad`]: forward duals or the tape).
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

/// Which Hessian a term delivers (scene key `hessian`).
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
    /// The exact Hessian of each stencil projected onto the positive semi-definite matrices
    /// (negative eigenvalues clamped to 0, [`psd`]), by any backend: the assembled Hessian
    /// is then PSD whatever the state (a strongly folded hinge, a compressed edge), at the
    /// price of one small symmetric eigen decomposition per stencil. It equals the exact one
    /// only where every stencil's is PSD; at a bent or strained equilibrium many stencils'
    /// Hessians are indefinite (a hinge away from its rest angle, a compressed edge) while
    /// the global one is not, so Newton then converges linearly, not quadratically, and the
    /// step criterion (`step_tol`) may stop it before the residual tolerance is met (README,
    /// "Indefinite Hessians"). Newton's fallback (`newton.indefinite`) uses it only where
    /// the exact Hessian fails to factorize.
    Projected,
}

impl fmt::Display for HessianMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            HessianMode::Exact => "exact",
            HessianMode::GaussNewton => "gauss_newton",
            HessianMode::Projected => "projected",
        })
    }
}

/// The AD drivers of a stencil size `N` (implemented on `nalgebra::Const<N>` for
/// `N = 3..=24`): it supplies the relative-coordinate count `N - 3`, which stable Rust
/// cannot compute from `N` in a generic context. Bound generic code by
/// `Const<N>: StencilDim<N>`; call the free functions of this module, not these methods.
pub trait StencilDim<const N: usize> {
    /// Variables of a translation-invariant stencil: `N - 3`.
    const RELATIVE: usize;
    /// Forward second-order duals ([`forward`]).
    fn forward<S: Stencil<N>>(stencil: &S, x: &SVector<f64, N>, rest: &S::Rest) -> Derivs<N>;
    /// Forward-over-reverse on the stack tape ([`tape`]).
    fn tape<S: Stencil<N>>(stencil: &S, x: &SVector<f64, N>, rest: &S::Rest) -> Derivs<N>;
    /// Value and gradient by first-order forward duals.
    fn gradient<S: Stencil<N>>(stencil: &S, x: &SVector<f64, N>, rest: &S::Rest) -> (f64, SVector<f64, N>);
    /// The Gauss-Newton triple of a stencil with a strain form.
    fn gauss_newton<S: Stencil<N>>(stencil: &S, x: &SVector<f64, N>, rest: &S::Rest) -> Option<Derivs<N>>;
    /// Project the Hessian `h` onto the PSD matrices ([`psd::project`]; of its relative
    /// block if `translation_invariant`); true if it changed.
    fn project(h: &mut SMatrix<f64, N, N>, translation_invariant: bool) -> bool;
}

macro_rules! stencil_dim {
    ($($n:literal => $r:literal / $p:literal),* $(,)?) => {
        $(impl StencilDim<$n> for Const<$n> {
            const RELATIVE: usize = $r;
            #[inline(always)]
            fn forward<S: Stencil<$n>>(stencil: &S, x: &SVector<f64, $n>, rest: &S::Rest) -> Derivs<$n> {
                forward::derivs_in::<S, $n, $r>(stencil, x, rest)
            }
            #[inline(always)]
            fn tape<S: Stencil<$n>>(stencil: &S, x: &SVector<f64, $n>, rest: &S::Rest) -> Derivs<$n> {
                tape::derivs_in::<S, $n, $r>(stencil, x, rest)
            }
            #[inline(always)]
            fn gradient<S: Stencil<$n>>(
                stencil: &S,
                x: &SVector<f64, $n>,
                rest: &S::Rest,
            ) -> (f64, SVector<f64, $n>) {
                forward::gradient_in::<S, $n, $r>(stencil, x, rest)
            }
            #[inline(always)]
            fn gauss_newton<S: Stencil<$n>>(
                stencil: &S,
                x: &SVector<f64, $n>,
                rest: &S::Rest,
            ) -> Option<Derivs<$n>> {
                forward::gauss_newton_in::<S, $n, $r>(stencil, x, rest)
            }
            #[inline]
            fn project(h: &mut SMatrix<f64, $n, $n>, translation_invariant: bool) -> bool {
                if translation_invariant && $r > 0 { psd::project::<$n, $p>(h) } else { psd::project::<$n, $n>(h) }
            }
        })*
    };
}
// `N => N - 3 / the size of the block a translation-invariant stencil's projection clamps`
// (N - 3; the whole matrix for N = 3, whose relative block is empty).
stencil_dim!(3 => 0 / 3, 4 => 1 / 1, 5 => 2 / 2, 6 => 3 / 3, 7 => 4 / 4, 8 => 5 / 5, 9 => 6 / 6, 10 => 7 / 7,
    11 => 8 / 8, 12 => 9 / 9, 13 => 10 / 10, 14 => 11 / 11, 15 => 12 / 12, 16 => 13 / 13, 17 => 14 / 14,
    18 => 15 / 15, 19 => 16 / 16, 20 => 17 / 17, 21 => 18 / 18, 22 => 19 / 19, 23 => 20 / 20, 24 => 21 / 21);

/// The `ad` backend: forward-over-reverse on the tape ([`tape`]) for stencils with at least 9
/// variables (hinges and larger: the Hessian costs O(M) energy evaluations instead of
/// O(M^2)), forward second-order duals ([`forward`]) for smaller ones, where the tape's
/// bookkeeping costs more than it saves (README, kernel benchmarks).
#[inline]
pub fn ad<S: Stencil<N>, const N: usize>(stencil: &S, x: &SVector<f64, N>, rest: &S::Rest) -> Derivs<N>
where
    Const<N>: StencilDim<N>,
{
    let variables = if S::TRANSLATION_INVARIANT { <Const<N> as StencilDim<N>>::RELATIVE } else { N };
    if variables >= 9 {
        <Const<N> as StencilDim<N>>::tape(stencil, x, rest)
    } else {
        <Const<N> as StencilDim<N>>::forward(stencil, x, rest)
    }
}

/// Value, gradient and (exact) Hessian of `stencil` at `x` by `backend`. `Analytic` on a
/// stencil without a kernel uses AD (terms refuse that backend when it is chosen).
#[inline]
pub fn derivs<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    backend: Backend,
) -> Derivs<N>
where
    Const<N>: StencilDim<N>,
{
    match backend {
        Backend::Ad => ad(stencil, x, rest),
        Backend::Analytic => stencil.analytic(x, rest).unwrap_or_else(|| ad(stencil, x, rest)),
        Backend::NumDual => numdual::derivs(stencil, x, rest),
        Backend::Fd => fd::derivs(stencil, x, rest, fd::default_step(x)),
    }
}

/// Value, gradient and Hessian by `backend` in Hessian mode `mode`: the one entry point of
/// the assembly. `GaussNewton` on a stencil without a strain form gives the exact Hessian
/// (terms refuse that mode when it is chosen). `Projected`: the backend's Hessian projected
/// onto the PSD matrices ([`project_psd`]); value and gradient are the backend's.
#[inline(always)]
pub fn evaluate<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    backend: Backend,
    mode: HessianMode,
) -> Derivs<N>
where
    Const<N>: StencilDim<N>,
{
    match mode {
        HessianMode::Exact => derivs(stencil, x, rest, backend),
        HessianMode::GaussNewton => <Const<N> as StencilDim<N>>::gauss_newton(stencil, x, rest)
            .unwrap_or_else(|| derivs(stencil, x, rest, backend)),
        HessianMode::Projected => {
            let mut d = derivs(stencil, x, rest, backend);
            project_psd::<S, N>(&mut d.hess);
            d
        }
    }
}

/// Project the local Hessian `h` of a stencil of type `S` onto the positive semi-definite
/// matrices (negative eigenvalues clamped to 0; for a translation-invariant stencil, of its
/// relative block; [`psd`]). Returns true if `h` changed (false: it was PSD up to
/// round-off, or not finite). No heap allocation.
#[inline]
pub fn project_psd<S: Stencil<N>, const N: usize>(h: &mut SMatrix<f64, N, N>) -> bool
where
    Const<N>: StencilDim<N>,
{
    <Const<N> as StencilDim<N>>::project(h, S::TRANSLATION_INVARIANT)
}

/// Value (J) and gradient (N) of `stencil` at `x` by `backend`, without a Hessian: AD by
/// first-order duals, `analytic` by the kernel, `num_dual` and `fd` by their references.
#[inline]
pub fn gradient<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
    backend: Backend,
) -> (f64, SVector<f64, N>)
where
    Const<N>: StencilDim<N>,
{
    match backend {
        Backend::Ad => <Const<N> as StencilDim<N>>::gradient(stencil, x, rest),
        Backend::Analytic => match stencil.analytic_gradient(x, rest) {
            Some(g) => g,
            None => match stencil.analytic(x, rest) {
                Some(d) => (d.value, d.grad),
                None => <Const<N> as StencilDim<N>>::gradient(stencil, x, rest),
            },
        },
        Backend::NumDual => {
            let d = numdual::derivs(stencil, x, rest);
            (d.value, d.grad)
        }
        Backend::Fd => (stencil.energy(x, rest), fd::gradient(stencil, x, rest, fd::default_step(x))),
    }
}

/// The Gauss-Newton approximation `(E, k s grad(s), k grad(s) grad(s)^T)` for a stencil with a
/// strain form ([`Stencil::strain`]), from one first-order AD pass; `None` without one.
#[inline]
pub fn gauss_newton<S: Stencil<N>, const N: usize>(
    stencil: &S,
    x: &SVector<f64, N>,
    rest: &S::Rest,
) -> Option<Derivs<N>>
where
    Const<N>: StencilDim<N>,
{
    <Const<N> as StencilDim<N>>::gauss_newton(stencil, x, rest)
}
