//! Prescribed motion: fixed nodes whose positions follow a rigid motion of time (a
//! translation or a rotation about an axis, scaled by a [`Profile`]).
//!
//! A [`Motion`] is resolved from a scene's [`MoveSpec`] (`[[boundary.move]]`) on the initial
//! mesh: the nodes it moves, their reference positions `X` (m) and the motion. At profile
//! value `s`:
//! - translation `d`: `x = X + s d`, velocity `s' d`;
//! - rotation by angle `a` about the unit axis `n` through `p`: `x = p + R(s a) (X - p)`
//!   (Rodrigues), velocity `s' a n x (x - p)`.
//!
//! The moved DOFs are fixed (eliminated) DOFs of the model. A run starts on the motion:
//! [`crate::model::Model::initial_state`] places the moved nodes at `s(0)` with the velocity
//! of `s'(0)` (so a profile with `s(0) != 0`, a `sin` with a phase or offset, a constant or a
//! table that does not start at 0, gives no jump in the first step; the other nodes start on
//! the mesh, so such a start is deformed where the motion has moved its nodes). The dynamic
//! stepper sets them to the motion at the end of each step (implicit midpoint: its unknown,
//! the midpoint, gets the mean of the start and end positions), with the motion's velocity
//! in the step's velocity form, after checking the jump with the contact terms' collision
//! detection ([`crate::time::Stepper`], *Prescribed motion and contact*); a static solve
//! places them at `s = lambda s(static.time)` in load step `lambda`.

use crate::bc::{MoveSpec, SelectorError};
use crate::mesh::TriMesh;
use crate::profile::Profile;
use nalgebra::Vector3;

/// The rigid motion of a [`Motion`] at profile value 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MotionKind {
    /// A translation by the vector (m).
    Translation(Vector3<f64>),
    /// A rotation by `angle` (rad) about the unit `axis` through `point` (m).
    Rotation {
        /// Unit axis.
        axis: Vector3<f64>,
        /// A point on the axis (m).
        point: Vector3<f64>,
        /// Angle (rad).
        angle: f64,
    },
}

/// A prescribed motion of a node set (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// The moved nodes (0-based), sorted.
    pub nodes: Vec<usize>,
    /// Their reference positions `X` (m), in the order of `nodes`.
    pub reference: Vec<Vector3<f64>>,
    /// The motion at profile value 1.
    pub kind: MotionKind,
    /// The factor `s(t)`.
    pub profile: Profile,
}

fn invalid(key: &str, message: impl Into<String>) -> SelectorError {
    SelectorError { key: key.to_string(), message: message.into() }
}

impl Motion {
    /// A motion of `nodes` (0-based) of `mesh` (reference positions: the mesh's).
    pub fn new(mesh: &TriMesh, mut nodes: Vec<usize>, kind: MotionKind, profile: Profile) -> Self {
        nodes.sort_unstable();
        nodes.dedup();
        let reference = nodes.iter().map(|&i| mesh.positions.get(i).copied().unwrap_or_default()).collect();
        Self { nodes, reference, kind, profile }
    }

    /// Resolve `spec` on `mesh`; `key` is its dotted scene key (`boundary.move.0`) for errors.
    pub fn resolve(spec: &MoveSpec, mesh: &TriMesh, key: &str) -> Result<Self, SelectorError> {
        if spec.select.axes.is_some() {
            return Err(invalid(&format!("{key}.select.axes"), "a motion moves all three coordinates: omit `axes`"));
        }
        let nodes = spec.select.select(mesh, &format!("{key}.select"))?;
        spec.profile.validate().map_err(|m| invalid(&format!("{key}.profile"), m))?;
        let finite = |k: &str, v: &[f64; 3]| {
            if v.iter().all(|c| c.is_finite()) {
                Ok(Vector3::from(*v))
            } else {
                Err(invalid(&format!("{key}.{k}"), format!("{v:?} is invalid: expected finite numbers")))
            }
        };
        let kind = match (&spec.translation, &spec.rotation) {
            (Some(d), None) => MotionKind::Translation(finite("translation", d)?),
            (None, Some(r)) => {
                let axis = finite("rotation.axis", &r.axis)?;
                let norm = axis.norm();
                if norm == 0.0 {
                    return Err(invalid(
                        &format!("{key}.rotation.axis"),
                        "[0, 0, 0] is invalid: expected a non-zero vector",
                    ));
                }
                if !r.angle.is_finite() {
                    return Err(invalid(
                        &format!("{key}.rotation.angle"),
                        format!("{} rad is invalid: expected a finite number", r.angle),
                    ));
                }
                MotionKind::Rotation { axis: axis / norm, point: finite("rotation.point", &r.point)?, angle: r.angle }
            }
            _ => {
                return Err(invalid(
                    key,
                    "give exactly one of `translation = [dx, dy, dz]` (m) and `rotation = { axis, point, angle }`",
                ));
            }
        };
        Ok(Self::new(mesh, nodes, kind, spec.profile.clone()))
    }

    /// The position (m) of the `k`-th moved node at profile value `s` (the reference
    /// position itself, bit for bit, at `s = 0`).
    pub fn position(&self, k: usize, s: f64) -> Vector3<f64> {
        let x = self.reference[k];
        if s == 0.0 {
            return x;
        }
        match self.kind {
            MotionKind::Translation(d) => x + s * d,
            MotionKind::Rotation { axis, point, angle } => {
                let r = x - point;
                let (sin, cos) = (s * angle).sin_cos();
                // Rodrigues: r cos + (n x r) sin + n (n . r)(1 - cos).
                point + r * cos + axis.cross(&r) * sin + axis * axis.dot(&r) * (1.0 - cos)
            }
        }
    }

    /// The velocity (m/s) of the `k`-th moved node at profile value `s` and rate `ds` (1/s).
    pub fn velocity(&self, k: usize, s: f64, ds: f64) -> Vector3<f64> {
        match self.kind {
            MotionKind::Translation(d) => ds * d,
            MotionKind::Rotation { axis, point, angle } => ds * angle * axis.cross(&(self.position(k, s) - point)),
        }
    }

    /// Write the moved nodes' positions (m) at profile value `s` into `q` (3N entries; other
    /// entries untouched).
    pub fn write_positions(&self, s: f64, q: &mut [f64]) {
        for (k, &i) in self.nodes.iter().enumerate() {
            let x = self.position(k, s);
            q[3 * i..3 * i + 3].copy_from_slice(x.as_slice());
        }
    }

    /// Write the moved nodes' velocities (m/s) at time `t` (s) into `v` (3N entries; other
    /// entries untouched).
    pub fn write_velocities(&self, t: f64, v: &mut [f64]) {
        let (s, ds) = (self.profile.value(t), self.profile.rate(t));
        for (k, &i) in self.nodes.iter().enumerate() {
            let u = self.velocity(k, s, ds);
            v[3 * i..3 * i + 3].copy_from_slice(u.as_slice());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bc::{FixSelector, RotationSpec};
    use crate::mesh::generate;

    fn mesh() -> TriMesh {
        generate::rectangle(3, 2, 0.02, 0.01, generate::Diagonal::Alternating).unwrap()
    }

    /// A quarter turn about z through (0.01, 0, 0) takes (0.02, 0, 0) to (0.01, 0.01, 0);
    /// the velocity is the derivative of the position (central difference, 1e-9 relative).
    #[test]
    fn rotation_positions_and_velocities() {
        let spec = MoveSpec {
            select: FixSelector { x_min: Some(0.02), ..Default::default() },
            translation: None,
            rotation: Some(RotationSpec { axis: [0.0, 0.0, 2.0], point: [0.01, 0.0, 0.0], angle: 1.0 }),
            profile: Profile::Ramp { start: 0.0, end: 2.0, from: 0.0, to: std::f64::consts::PI },
        };
        let m = Motion::resolve(&spec, &mesh(), "boundary.move.0").unwrap();
        assert_eq!(m.nodes, vec![2, 5]);
        let x = m.position(0, std::f64::consts::FRAC_PI_2);
        assert!((x - Vector3::new(0.01, 0.01, 0.0)).norm() < 1e-17, "{x}");
        let (t, h) = (0.7, 1e-6);
        let mut v = vec![0.0; 18];
        m.write_velocities(t, &mut v);
        let p = &m.profile;
        let fd = (m.position(1, p.value(t + h)) - m.position(1, p.value(t - h))) / (2.0 * h);
        assert!((Vector3::new(v[15], v[16], v[17]) - fd).norm() < 1e-9 * fd.norm(), "{fd}");
    }

    #[test]
    fn bad_motions_name_the_key() {
        let mut spec = MoveSpec {
            select: FixSelector { x_max: Some(0.0), ..Default::default() },
            translation: Some([0.0, 0.0, 1e-3]),
            rotation: Some(RotationSpec { axis: [0.0, 0.0, 1.0], point: [0.0; 3], angle: 1.0 }),
            profile: Profile::ONE,
        };
        let e = Motion::resolve(&spec, &mesh(), "boundary.move.1").unwrap_err();
        assert!(e.key == "boundary.move.1" && e.message.starts_with("give exactly one of"), "{e}");
        spec.translation = None;
        spec.rotation.as_mut().unwrap().axis = [0.0; 3];
        let e = Motion::resolve(&spec, &mesh(), "boundary.move.1").unwrap_err();
        assert_eq!(e.to_string(), "boundary.move.1.rotation.axis: [0, 0, 0] is invalid: expected a non-zero vector");
        spec.rotation = None;
        spec.translation = Some([1.0, 0.0, 0.0]);
        spec.profile = Profile::Ramp { start: 1.0, end: 0.0, from: 0.0, to: 1.0 };
        let e = Motion::resolve(&spec, &mesh(), "boundary.move.1").unwrap_err();
        assert!(e.to_string().starts_with("boundary.move.1.profile: end = 0 is invalid"), "{e}");
        spec.select.axes = Some(vec![crate::bc::Axis::X]);
        let e = Motion::resolve(&spec, &mesh(), "boundary.move.1").unwrap_err();
        assert_eq!(e.key, "boundary.move.1.select.axes");
    }
}
