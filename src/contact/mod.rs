//! Contact: barrier potentials over distance stencils, written once over the scalar and
//! differentiated by AD like every other term.
//!
//! - [`barrier`]: the IPC log barrier `b(d)` of a distance, active below `d_hat`, and its
//!   starting stiffness; [`adaptive`]: the stiffness raised between solves (Li et al. 2020).
//! - [`distance`]: point-triangle and edge-edge squared distances (closest-feature cases)
//!   and the edge-edge mollifier, generic over the scalar.
//! - [`obstacle`]: rigid obstacles (static or moving), kind `obstacle`; [`shapes`]: their
//!   shapes (half-space, sphere, box, rectangle, mesh file), one file each behind a trait.
//! - [`mesh_obstacle`]: triangle-mesh obstacles read from a file (shape `mesh` of kind
//!   `obstacle`): node-face, face-node and edge-edge barriers, CCD over all three.
//! - [`friction`]: lagged smoothed Coulomb friction against an obstacle;
//!   [`pair_friction`]: the same at a contact pair's closest point (sphere, box, mesh).
//! - [`surface`]: obstacles as triangulated surfaces, for the outputs and `lamina check`.
//! - [`pairs`]: the one pair machinery of the pair-stencil terms (candidates within a
//!   margin of a path, refresh, CCD step limit, the derivative loops, lagged pair friction);
//!   [`self_contact`]: the sheet against itself (kind `self_contact`).
//! - [`intersect`]: an exact triangle-triangle intersection test and a mesh's intersecting
//!   triangle pairs (the start checks, [`crate::energy::ElasticTerm::check_start`]).

pub mod adaptive;
pub mod barrier;
pub mod broad_phase;
pub mod ccd;
pub mod distance;
pub mod friction;
pub mod intersect;
pub mod mesh_obstacle;
pub mod obstacle;
pub mod pair_friction;
pub mod pairs;
pub mod self_contact;
pub mod shapes;
pub mod stencils;
pub mod surface;
