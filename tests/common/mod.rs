//! Helpers shared by the contact test binaries: the exact triangle-triangle intersection
//! test ([`lamina::testing::triangles_intersect`]: orientation predicates evaluated exactly,
//! touching counts as intersecting).
#![allow(dead_code, unused_imports)]

use nalgebra::Vector3;

pub type V = Vector3<f64>;

pub use lamina::testing::triangles_intersect;
