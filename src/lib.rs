//! # lamina: Discrete Elastic Plates and Shells
//!
//! A plate or shell is a triangle mesh ([`mesh::TriMesh`]); the unknowns are the 3N node
//! coordinates `q` (m), DOF `3i + c` being coordinate `c` of node `i` (0-based).
//! The elastic energy is a sum of terms, each a [`energy::Stencil`] written once over a
//! generic scalar ([`Real`]):
//!
//! - stretching per edge, `E_s = 1/2 k_s (|e|/l - 1)^2`, `k_s = sqrt(3)/2 Y h l^2`
//!   ([`energy::stretch`]);
//! - bending per hinge, `E_b = 1/2 k_b (theta - theta_bar)^2`, `k_b = 2/sqrt(3) Y h^3/12`
//!   ([`energy::hinge`]).
//!
//! Gradients and Hessians come from automatic differentiation of that one function (forward
//! second-order dual numbers, [`diff::forward`], for small stencils; forward-over-reverse on a
//! stack tape, [`diff::tape`], for hinges and larger; [`diff::ad`] picks) or from
//! hand-derived kernels, chosen per term at run time ([`energy::Backend`]); the
//! [`assembly::Assembler`] sums them into a gradient and a sparse Hessian whose pattern is
//! computed once.
//!
//! ## Adding an energy
//!
//! One type, one generic function; no derivative code:
//!
//! ```
//! use lamina::energy::{Stencil, NodeTerm, ElasticTerm};
//! use lamina::diff::forward as ad;
//! use lamina::{Real, node};
//! use nalgebra::SVector;
//!
//! /// A spring tying a node to a fixed anchor point: E = 1/2 k |x - a|^2.
//! struct Anchor;
//! impl Stencil<3> for Anchor {
//!     type Rest = ([f64; 3], f64); // anchor point (m), stiffness (N/m)
//!     fn name(&self) -> &'static str { "anchor" }
//!     fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &Self::Rest) -> T {
//!         let d = node(x, 0) - nalgebra::Vector3::new(T::from_f64(r.0[0]), T::from_f64(r.0[1]), T::from_f64(r.0[2]));
//!         d.dot(&d) * (0.5 * r.1)
//!     }
//! }
//! let x = SVector::<f64, 3>::new(1.0, 2.0, 3.0);
//! let d = ad::derivs::<Anchor, 3>(&Anchor, &x, &([0.0; 3], 10.0));
//! assert!((d.value - 70.0).abs() < 1e-12);
//! assert!((d.grad[2] - 30.0).abs() < 1e-12 && (d.hess[(1, 1)] - 10.0).abs() < 1e-12);
//! // Bind it to nodes and hand it to the model like any built-in term:
//! let term = NodeTerm::new(Anchor, &[[0usize]], vec![([0.0; 3], 10.0)], 1).unwrap();
//! assert_eq!(term.len(), 1);
//! ```
//!
//! Energies that depend only on node differences set `const TRANSLATION_INVARIANT: bool = true`,
//! which lets the AD backend work on N - 3 relative coordinates. A term is the stencil bound
//! to node lists and rest data ([`energy::StencilTerm`]: `NodeTerm`, `EdgeTerm`,
//! `TriangleTerm`, `HingeTerm`); as a `Box<dyn ElasticTerm>` it goes to the assembler or the
//! model builder like the built-in terms. A hand-derived kernel is optional
//! ([`energy::Stencil::analytic`] with `has_analytic`); AD is the default backend.
//!
//! Then check it with the same property suite as the built-in energies (feature `testing`,
//! on by default): [`stencil_property_tests!`] instantiates one `#[test]` per
//! [`testing::Property`] (AD vs analytic kernel, vs num-dual, vs finite differences,
//! rigid-motion invariance, force and torque balance, Hessian symmetry, rigid modes, the
//! rest state, the strain form) from a proptest strategy of `(coordinates, rest data)`;
//! `lamina::testing` re-exports proptest and has ready strategies (`triangle_coords`,
//! `hinge_coords`, `rigid_motion`, ...). A property that does not apply is skipped, with the
//! reason printed, not passed: the anchor below is not translation invariant, so its
//! rigid-motion, balance and rigid-mode tests are skipped, as are the analytic-kernel and
//! strain-form tests (it has neither):
//!
//! ```
//! # use lamina::energy::Stencil; use lamina::{Real, node}; use nalgebra::SVector;
//! # struct Anchor;
//! # impl Stencil<3> for Anchor {
//! #     type Rest = ([f64; 3], f64);
//! #     fn name(&self) -> &'static str { "anchor" }
//! #     fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &Self::Rest) -> T {
//! #         let d = node(x, 0) - nalgebra::Vector3::new(T::from_f64(r.0[0]), T::from_f64(r.0[1]), T::from_f64(r.0[2]));
//! #         d.dot(&d) * (0.5 * r.1)
//! #     }
//! # }
//! use lamina::testing::proptest::prelude::*;
//! /// A node within 1 m of its anchor, k in [1, 100] N/m.
//! fn cases() -> impl Strategy<Value = (SVector<f64, 3>, ([f64; 3], f64))> {
//!     (prop::array::uniform3(-1.0..1.0f64), prop::array::uniform3(-1.0..1.0f64), 1.0..100.0f64)
//!         .prop_map(|(x, a, k)| (SVector::from(x), (a, k)))
//! }
//! // In a test file (tests/my_energy.rs) or a #[cfg(test)] module:
//! lamina::stencil_property_tests!(anchor_props, Anchor, 3, cases(),
//!     rest_from = Some(|x, r| ([x[0], x[1], x[2]], r.1)));
//! # fn main() {}
//! ```
//!
//! `examples/custom_energy.rs` walks through a complete term (area preservation per
//! triangle): the energy function, binding it to a mesh, assembling it, and the property
//! suite, both from `main` and as tests that `cargo test` runs.

#![allow(clippy::needless_range_loop)] // index loops are the clearest form of stencil algebra

pub mod assembly;
pub mod bc;
pub mod diff;
pub mod energy;
pub mod io;
pub mod loads;
pub mod mesh;
pub mod model;
pub mod parallel;
pub mod report;
pub mod run;
pub mod scene;
pub mod solve;
#[cfg(feature = "testing")]
pub mod testing;
pub mod time;
pub mod tradeoff;

pub use diff::{Real, dot, node, norm};
