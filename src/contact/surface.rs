//! Obstacles as triangulated surfaces, for outputs and reports: what a rigid obstacle term
//! tells the rest of lamina about itself ([`ObstacleView`], from
//! [`crate::energy::ElasticTerm::obstacle`]) and the triangles that show it.
//!
//! The surface at rest is the shape's ([`super::shapes::ObstacleShape::surface`]: each shape
//! file says how it is drawn).
//!
//! At time `t` (s) every vertex is moved by the obstacle's motion ([`ObstacleView::place`]:
//! `x -> Motion::pose(t)`), its velocity [`ObstacleView::velocity`]; the one place
//! that knows how an obstacle moves.

use super::obstacle::{Motion, Stiffness};
use super::shapes::ObstacleShape;
use crate::profile::Profile;

/// What a rigid obstacle term tells outputs and reports ([`crate::energy::ElasticTerm::obstacle`]).
#[derive(Clone, Copy, Debug)]
pub struct ObstacleView<'a> {
    /// The shape at rest.
    pub shape: &'a dyn ObstacleShape,
    /// The motion (`None`: static).
    pub motion: Option<&'a Motion>,
    /// Barrier activation distance (m).
    pub d_hat: f64,
    /// Gap subtracted from the distance (m).
    pub offset: f64,
    /// The barrier stiffness rule (kappa_0 in N/m).
    pub stiffness: Stiffness,
    /// Coulomb coefficient mu (1) and smoothing velocity eps_v (m/s), if the term has friction.
    pub friction: Option<(f64, f64)>,
}

/// The rest sheet's bounding box, which places and sizes a half-space's patch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SheetExtent {
    /// The box's centre (m).
    pub center: [f64; 3],
    /// The box's diagonal (m).
    pub diagonal: f64,
}

impl SheetExtent {
    /// The bounding box of `positions` (m, 3 per node; non-finite entries skipped).
    pub fn of_positions(positions: &[f64]) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in positions.chunks_exact(3).filter(|p| p.iter().all(|v| v.is_finite())) {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        if lo[0] > hi[0] {
            return Self { center: [0.0; 3], diagonal: 1.0 };
        }
        let center = [0, 1, 2].map(|c| 0.5 * (lo[c] + hi[c]));
        let diagonal = (0..3).map(|c| (hi[c] - lo[c]).powi(2)).sum::<f64>().sqrt();
        Self { center, diagonal }
    }
}

/// A triangulated surface (m): vertices 3 per vertex, triangles 0-based.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Surface {
    /// Vertex coordinates (m), 3 per vertex.
    pub vertices: Vec<f64>,
    /// Triangles (0-based vertex indices), outward where the shape has an outside.
    pub triangles: Vec<[usize; 3]>,
}

impl Surface {
    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.vertices.len() / 3
    }
}

impl ObstacleView<'_> {
    /// The shape's kind as a scene names it (`half_space`, `sphere`, `box`, ...).
    pub fn kind(&self) -> &'static str {
        self.shape.kind()
    }

    /// True if the obstacle moves: a motion with a non-zero translation or rotation and a
    /// profile that is not constant (a constant profile only displaces it).
    pub fn moves(&self) -> bool {
        self.motion.is_some_and(|m| {
            (m.translation.iter().any(|&c| c != 0.0) || m.rotation.is_some_and(|r| r.angle != 0.0))
                && !matches!(m.profile, Profile::Constant { .. })
        })
    }

    /// The point `x` (m) of the obstacle at rest, at time `t` (s).
    #[inline]
    pub fn place(&self, t: f64, x: [f64; 3]) -> [f64; 3] {
        self.motion.map_or(x, |m| m.pose(t).apply(x))
    }

    /// The velocity (m/s) at time `t` (s) of the obstacle's point that is `x` (m) at rest.
    #[inline]
    pub fn velocity(&self, t: f64, x: [f64; 3]) -> [f64; 3] {
        self.motion.map_or([0.0; 3], |m| m.point_velocity(m.pose(t).apply(x), t))
    }

    /// The vertices (m, 3 per vertex) of `rest` (the obstacle's surface at rest) at time `t`
    /// (s), and their velocities (m/s).
    pub fn surface_at(&self, rest: &Surface, t: f64) -> (Vec<f64>, Vec<f64>) {
        let mut x = Vec::with_capacity(rest.vertices.len());
        let mut v = Vec::with_capacity(rest.vertices.len());
        for p in rest.vertices.chunks_exact(3) {
            let p = [p[0], p[1], p[2]];
            x.extend(self.place(t, p));
            v.extend(self.velocity(t, p));
        }
        (x, v)
    }

    /// The shape and its parameters in one line (m), e.g. `sphere, center [0, 0, 0] m,
    /// radius 0.05 m`.
    pub fn describe_shape(&self) -> String {
        self.shape.describe()
    }

    /// The motion in one line: `static`, or `translation [..] m[, rotation ..] x profile {..}`.
    pub fn describe_motion(&self) -> String {
        match self.motion {
            None => "static".into(),
            Some(m) => format!(
                "translation [{}, {}, {}] m{} x profile {}{}",
                fmt(m.translation[0]),
                fmt(m.translation[1]),
                fmt(m.translation[2]),
                m.rotation.map_or(String::new(), |r| format!(
                    ", rotation {} rad about [{}, {}, {}] through [{}, {}, {}] m",
                    fmt(r.angle),
                    fmt(r.axis[0]),
                    fmt(r.axis[1]),
                    fmt(r.axis[2]),
                    fmt(r.center[0]),
                    fmt(r.center[1]),
                    fmt(r.center[2])
                )),
                serde_json::to_string(&m.profile).unwrap_or_default(),
                if self.moves() { "" } else { " (does not move)" }
            ),
        }
    }
}

fn fmt(v: f64) -> String {
    crate::io::fmt_real(v)
}
