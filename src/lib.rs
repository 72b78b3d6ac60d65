//! # lamina: Discrete Elastic Plates and Shells
//!
//! A plate or shell is a triangle mesh ([`mesh::TriMesh`]); the unknowns `q` are the 3N node
//! coordinates (m), DOF `3i + c` being coordinate `c` of node `i` (0-based), followed by the
//! DOF groups terms ask for ([`dofs`]: one rotation per edge for the `midedge` bending term).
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
//! Five steps, no derivative code; `examples/custom_energy.rs` is all of them in one file.
//!
//! **1. The energy**: one type, one function generic over the scalar.
//!
//! ```
//! use lamina::energy::Stencil;
//! use lamina::{Real, node};
//! use nalgebra::{SVector, Vector3};
//!
//! /// A spring tying a node to a fixed point a: E = 1/2 k |x - a|^2.
//! struct Anchor;
//! impl Stencil<3> for Anchor {
//!     type Rest = ([f64; 3], f64); // anchor point (m), stiffness k (N/m)
//!     fn name(&self) -> &'static str { "anchor" }
//!     fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &Self::Rest) -> T {
//!         let a = Vector3::new(T::from_f64(r.0[0]), T::from_f64(r.0[1]), T::from_f64(r.0[2]));
//!         let d = node(x, 0) - a;
//!         d.dot(&d) * (0.5 * r.1)
//!     }
//! }
//! // Value, gradient and Hessian by AD (`lamina::diff` has every backend):
//! let d = lamina::diff::ad(&Anchor, &SVector::<f64, 3>::new(1.0, 2.0, 3.0), &([0.0; 3], 10.0));
//! assert!((d.value - 70.0).abs() < 1e-12 && (d.grad[2] - 30.0).abs() < 1e-12);
//! assert!((d.hess[(1, 1)] - 10.0).abs() < 1e-12);
//! ```
//!
//! **2. Its kind**: the name a scene uses, its parameters (serde, unknown keys rejected) and
//! how it is built on the rest state ([`energy::TermKind`], [`energy::TermContext`]: rest
//! mesh, topology, material). Bind the stencil to node lists with a
//! [`energy::StencilTerm`] (`NodeTerm`, `EdgeTerm`, `TriangleTerm`, `HingeTerm`):
//!
//! ```
//! # use lamina::energy::Stencil; use lamina::{Real, node}; use nalgebra::{SVector, Vector3};
//! # struct Anchor;
//! # impl Stencil<3> for Anchor {
//! #     type Rest = ([f64; 3], f64);
//! #     fn name(&self) -> &'static str { "anchor" }
//! #     fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &Self::Rest) -> T {
//! #         let d = node(x, 0) - Vector3::new(T::from_f64(r.0[0]), T::from_f64(r.0[1]), T::from_f64(r.0[2]));
//! #         d.dot(&d) * (0.5 * r.1)
//! #     }
//! # }
//! use lamina::energy::{ElasticTerm, EnergyError, NodeTerm, Registry, TermContext, TermKind};
//!
//! /// `{ kind = "anchor", point = [0.0, 0.0, 0.1], stiffness = 1.0 }`: every node tied to
//! /// one point.
//! #[derive(serde::Serialize, serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct AnchorParams {
//!     /// The point a (m), required.
//!     point: [f64; 3],
//!     /// k (N/m), required.
//!     stiffness: f64,
//! }
//! impl TermKind for Anchor {
//!     const KIND: &'static str = "anchor";
//!     const SUMMARY: &'static str = "nodes tied to a point E = 1/2 k |x - a|^2; point = a (m), stiffness = k (N/m)";
//!     type Params = AnchorParams;
//!     fn build(p: &AnchorParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
//!         let nodes: Vec<[usize; 1]> = (0..ctx.mesh.n_nodes()).map(|i| [i]).collect();
//!         let rest = vec![(p.point, p.stiffness); nodes.len()];
//!         Ok(Box::new(NodeTerm::new(Anchor, &nodes, rest, ctx.mesh.n_nodes())?))
//!     }
//! }
//! // 3. Register it beside lamina's own kinds; `main_with` is the whole `lamina` command
//! //    line (run, check, info, kinds) with the kind added.
//! let mut registry = Registry::builtin();
//! registry.add::<Anchor>();
//! assert!(registry.contains("anchor") && registry.contains("stretch"));
//! assert_eq!(registry.kinds().len(), Registry::builtin().kinds().len() + 1);
//! // fn main() -> std::process::ExitCode { lamina::app::main_with(registry) }
//! ```
//!
//! **4. A scene names it** (`terms = [{ kind = "stretch" }, { kind = "bend" }, { kind = "anchor",
//! point = [0.0, 0.0, 0.1], stiffness = 1.0 }]`, each term with optional `backend`, `hessian` and `name`), and the
//! program runs it: `my_program run my_scene.toml`. Its energy is a column of `energy.csv`, a
//! cell field `anchor_energy_density` of the VTU frames, and an entry of `summary.json` with
//! its kind, parameters and backend.
//!
//! **5. The property suite** checks it like every built-in energy (feature `testing`, on by
//! default): [`stencil_property_tests!`] instantiates one `#[test]` per [`testing::Property`]
//! (AD vs analytic kernel, vs num-dual, vs finite differences, rigid-motion invariance, force
//! and torque balance, Hessian symmetry, rigid modes, the rest state, the strain form) from a
//! proptest strategy of `(coordinates, rest data)`; `lamina::testing` re-exports proptest and
//! has ready strategies (`triangle_coords`, `hinge_coords`, `rigid_motion`, ...). A property
//! that does not apply is skipped, with the reason printed, not passed: the tether is not
//! translation invariant, so its rigid-motion, balance and rigid-mode tests are skipped, as
//! are the analytic-kernel and strain-form tests (it has neither):
//!
//! ```
//! # use lamina::energy::Stencil; use lamina::{Real, node}; use nalgebra::{SVector, Vector3};
//! # struct Anchor;
//! # impl Stencil<3> for Anchor {
//! #     type Rest = ([f64; 3], f64);
//! #     fn name(&self) -> &'static str { "anchor" }
//! #     fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &Self::Rest) -> T {
//! #         let d = node(x, 0) - Vector3::new(T::from_f64(r.0[0]), T::from_f64(r.0[1]), T::from_f64(r.0[2]));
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
//! A built-in term is the same: one file in `src/energy/` and one line in
//! [`energy::Registry::builtin`] ([`energy::tether`] is such a term: node tethers).

#![allow(clippy::needless_range_loop)] // index loops are the clearest form of stencil algebra

pub mod app;
pub mod assembly;
pub mod bc;
pub mod contact;
pub mod diff;
pub mod dofs;
pub mod energy;
pub mod io;
pub mod kinds;
pub mod loads;
pub mod mesh;
pub mod model;
pub mod motion;
pub mod parallel;
pub mod profile;
pub mod scene;
pub mod solve;
#[cfg(feature = "testing")]
pub mod testing;
pub mod time;

pub use diff::{Real, dot, node, norm};
