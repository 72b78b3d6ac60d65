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
//! Gradients and Hessians come from second-order dual numbers ([`energy::ad`]) or from
//! hand-derived kernels, chosen per term at run time ([`energy::Backend`]); the
//! [`assembly::Assembler`] sums them into a gradient and a sparse Hessian whose pattern is
//! computed once.
//!
//! ## Adding an energy
//!
//! One type, one generic function; no derivative code:
//!
//! ```
//! use lamina::energy::{Stencil, NodeTerm, ElasticTerm, ad};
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
//! let d = ad::derivs::<Anchor, 3, 0>(&Anchor, &x, &([0.0; 3], 10.0));
//! assert!((d.value - 70.0).abs() < 1e-12);
//! assert!((d.grad[2] - 30.0).abs() < 1e-12 && (d.hess[(1, 1)] - 10.0).abs() < 1e-12);
//! // Bind it to nodes and hand it to the model like any built-in term:
//! let term = NodeTerm::new(Anchor, &[[0usize]], vec![([0.0; 3], 10.0)], 1).unwrap();
//! assert_eq!(term.len(), 1);
//! ```
//!
//! Energies that depend only on node differences set `const TRANSLATION_INVARIANT: bool = true`,
//! which lets the AD backend work on N - 3 relative coordinates. `examples/custom_energy.rs`
//! shows a complete term and runs the same property checks on it as on the built-in ones
//! (`lamina::testing`).

#![allow(clippy::needless_range_loop)] // index loops are the clearest form of stencil algebra

pub mod assembly;
pub mod bc;
pub mod energy;
pub mod io;
pub mod loads;
pub mod mesh;
pub mod model;
pub mod real;
pub mod solve;
#[cfg(feature = "testing")]
pub mod testing;
pub mod time;

pub use real::{Real, node, norm};
