//! External loads: gravity, point forces and a uniform surface load, all *dead* loads
//! (independent of `q`), so `df_ext/dq = 0` and, at a fixed time, they have the potential
//! `-f_ext . (q - q0)`.
//!
//! Each load `k` may be scaled by a [`Profile`] of time `s_k(t)` (default the constant 1):
//! `f_ext(t) = sum_k s_k(t) f_k`. The solvers evaluate it at the time their scheme evaluates
//! forces (the end of a step; implicit midpoint: its middle; a static solve: at
//! `static.time`, default 0). Loads whose profiles are all constant are summed once
//! ([`LoadParts::constant`]) and cost nothing per step.
//!
//! The assembled external force is a 3N vector (N): `f_ext[3i + c]` acts on coordinate `c`
//! of node `i`, positive along the axis.

use crate::mesh::TriMesh;
use crate::profile::Profile;
use serde::{Deserialize, Serialize};

/// A force on one node, optionally scaled by a profile of time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointForce {
    /// The node (0-based).
    pub node: usize,
    /// The force (N), global x, y, z components (at profile value 1).
    pub force: [f64; 3],
    /// The factor `s(t)` on `force` (default: the constant 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<Profile>,
}

/// The external force split by how it depends on time ([`Loads::parts`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadParts {
    /// The loads with constant profiles, summed (N, 3N entries).
    pub constant: Vec<f64>,
    /// Each time-varying load: its profile and its force at profile value 1 as sparse
    /// `(DOF, N)` entries.
    pub varying: Vec<(Profile, Vec<(usize, f64)>)>,
}

impl LoadParts {
    /// `f_ext(t)` (N) into `out` (3N entries).
    pub fn force_at(&self, t: f64, out: &mut [f64]) {
        let n = self.constant.len();
        out[..n].copy_from_slice(&self.constant);
        out[n..].fill(0.0); // DOF groups other than positions carry no load
        for (p, entries) in &self.varying {
            let s = p.value(t);
            for &(d, f) in entries {
                out[d] += s * f;
            }
        }
    }
}

/// The external loads of a model. Serde (all optional):
/// `gravity = [0, 0, -9.81]`, `surface_load = [0, 0, -1.0]`,
/// `point_forces = [{ node = 3, force = [0, 0, -0.1] }]`, and profiles of time
/// `gravity_profile = { kind = "ramp", end = 1.0 }`, `surface_load_profile = {..}`,
/// `point_forces = [{ node = 3, force = [..], profile = {..} }]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Loads {
    /// Gravitational acceleration (m/s^2), applied as `m_i g` on every node; `None`: no
    /// gravity.
    pub gravity: Option<[f64; 3]>,
    /// Constant point forces (N); several on one node add up.
    pub point_forces: Vec<PointForce>,
    /// A uniform load per unit area of the initial mesh (Pa = N/m^2, global components, e.g.
    /// `[0, 0, -q]` for a pressure `q` pushing down a horizontal plate), lumped as
    /// `area / 3` per triangle vertex. It keeps its direction as the mesh deforms (dead load).
    pub surface_load: Option<[f64; 3]>,
    /// The factor `s(t)` on gravity (default: the constant 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gravity_profile: Option<Profile>,
    /// The factor `s(t)` on the surface load (default: the constant 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surface_load_profile: Option<Profile>,
}

/// A load that is not acceptable.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LoadError {
    /// A component is not finite.
    #[error("{what} = {value} is invalid: expected a finite number")]
    NotFinite {
        /// The scene key: `loads.gravity`, `loads.surface_load` or `loads.point_forces`.
        key: &'static str,
        /// Which value, with its unit.
        what: String,
        /// The value.
        value: f64,
    },
    /// A profile with invalid parameters.
    #[error("{key}: {message}")]
    Profile {
        /// The profile's scene key (`loads.gravity_profile`, `loads.point_forces.profile`, ...).
        key: &'static str,
        /// What is wrong (names the profile's own key).
        message: String,
    },
    /// A point force on a node that does not exist.
    #[error("point force on node {node}, but the mesh has {n_nodes} nodes (ids 0 to {})", n_nodes.saturating_sub(1))]
    PointForceNodeOutOfRange {
        /// The node (0-based).
        node: usize,
        /// Node count.
        n_nodes: usize,
    },
}

impl LoadError {
    /// The scene key the error is about.
    pub fn key(&self) -> &'static str {
        match self {
            LoadError::NotFinite { key, .. } | LoadError::Profile { key, .. } => key,
            LoadError::PointForceNodeOutOfRange { .. } => "loads.point_forces",
        }
    }
}

impl Loads {
    /// No load.
    pub fn none() -> Self {
        Self::default()
    }

    /// Check the values: every component finite, every point-force node in range.
    pub fn validate(&self, n_nodes: usize) -> Result<(), LoadError> {
        let finite3 = |key: &'static str, what: &str, v: &[f64; 3]| -> Result<(), LoadError> {
            match v.iter().find(|x| !x.is_finite()) {
                Some(&value) => Err(LoadError::NotFinite { key, what: what.to_string(), value }),
                None => Ok(()),
            }
        };
        if let Some(g) = &self.gravity {
            finite3("loads.gravity", "gravity (m/s^2)", g)?;
        }
        if let Some(p) = &self.surface_load {
            finite3("loads.surface_load", "surface_load (Pa)", p)?;
        }
        let profile = |key: &'static str, p: &Option<Profile>| match p {
            Some(p) => p.validate().map_err(|message| LoadError::Profile { key, message }),
            None => Ok(()),
        };
        profile("loads.gravity_profile", &self.gravity_profile)?;
        profile("loads.surface_load_profile", &self.surface_load_profile)?;
        for pf in &self.point_forces {
            profile("loads.point_forces.profile", &pf.profile)?;
            if pf.node >= n_nodes {
                return Err(LoadError::PointForceNodeOutOfRange { node: pf.node, n_nodes });
            }
            finite3("loads.point_forces", &format!("point force on node {} (N)", pf.node), &pf.force)?;
        }
        Ok(())
    }

    /// The external force vector (N, 3N entries) for node masses `masses` (kg) on `mesh`, with
    /// every profile at time `t` (s).
    pub fn force_vector(&self, mesh: &TriMesh, masses: &[f64], t: f64) -> Vec<f64> {
        let parts = self.parts(mesh, masses);
        let mut f = vec![0.0; mesh.n_dofs()];
        parts.force_at(t, &mut f);
        f
    }

    /// The loads split into the constant sum and the time-varying loads ([`LoadParts`]),
    /// for node masses `masses` (kg) on `mesh`. A constant profile of value `c` scales its
    /// load into the constant sum.
    pub fn parts(&self, mesh: &TriMesh, masses: &[f64]) -> LoadParts {
        let n = mesh.n_dofs();
        let mut parts = LoadParts { constant: vec![0.0; n], varying: Vec::new() };
        let mut add = |profile: &Option<Profile>, entries: &mut dyn Iterator<Item = (usize, f64)>| match profile {
            Some(p) if !p.is_constant() => parts.varying.push((p.clone(), entries.collect())),
            p => {
                let s = p.as_ref().map_or(1.0, |p| p.value(0.0));
                entries.for_each(|(d, f)| parts.constant[d] += s * f);
            }
        };
        if let Some(g) = self.gravity {
            let mut it = masses.iter().enumerate().flat_map(|(i, m)| (0..3).map(move |c| (3 * i + c, m * g[c])));
            add(&self.gravity_profile, &mut it);
        }
        if let Some(p) = self.surface_load {
            let mut it = mesh.triangles.iter().enumerate().flat_map(|(t, tri)| {
                let a3 = mesh.triangle_area(t) / 3.0;
                tri.iter().flat_map(move |&n| (0..3).map(move |c| (3 * n + c, a3 * p[c])))
            });
            add(&self.surface_load_profile, &mut it);
        }
        for pf in &self.point_forces {
            let mut it = (0..3).map(|c| (3 * pf.node + c, pf.force[c]));
            add(&pf.profile, &mut it);
        }
        parts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate;

    /// Constant profiles fold into the constant sum (scaled by their value); a varying
    /// profile keeps its load apart and scales it at each time: a ramped gravity is half on
    /// at the ramp's middle, a `sin` point force follows its sine.
    #[test]
    fn parts_split_constant_and_varying_loads() {
        let mesh = generate::rectangle(2, 2, 0.01, 0.01, generate::Diagonal::Alternating).unwrap();
        let masses = [1e-3; 4];
        let sin = Profile::Sin { amplitude: 2.0, frequency: 0.25, phase: 0.0, offset: 0.0 };
        let loads = Loads {
            gravity: Some([0.0, 0.0, -10.0]),
            gravity_profile: Some(Profile::Ramp { start: 0.0, end: 2.0, from: 0.0, to: 1.0 }),
            surface_load: Some([0.0, 0.0, -100.0]),
            surface_load_profile: Some(Profile::Constant { value: 2.0 }),
            point_forces: vec![
                PointForce { node: 3, force: [1.0, 0.0, 0.0], profile: Some(sin) },
                PointForce { node: 1, force: [0.0, 0.5, 0.0], profile: None },
            ],
        };
        assert!(loads.validate(4).is_ok());
        let parts = loads.parts(&mesh, &masses);
        assert_eq!(parts.varying.len(), 2);
        let f = loads.force_vector(&mesh, &masses, 1.0);
        // Node 0: a quarter of the 1e-4 m^2 at 2 x -100 Pa (it is a corner of one triangle
        // of two: area/3 of 5e-5 m^2), half its weight.
        let area0: f64 = mesh
            .triangles
            .iter()
            .enumerate()
            .filter(|(_, t)| t.contains(&0))
            .map(|(k, _)| mesh.triangle_area(k) / 3.0)
            .sum();
        assert!((f[2] - (-200.0 * area0 - 0.5 * 1e-2)).abs() < 1e-15, "{}", f[2]);
        // t = 1 s: a quarter period of the 0.25 Hz sine, 2 x 1 N on node 3.
        assert!((f[9] - 2.0).abs() < 1e-15 && f[4] == 0.5);
        let bad = Loads { gravity_profile: Some(Profile::Ramp { start: 1.0, end: 1.0, from: 0.0, to: 1.0 }), ..loads };
        let e = bad.validate(4).unwrap_err();
        assert_eq!(e.key(), "loads.gravity_profile");
        assert!(e.to_string().starts_with("loads.gravity_profile: end = 1 is invalid"), "{e}");
    }
}
