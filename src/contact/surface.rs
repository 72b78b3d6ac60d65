//! Obstacles as triangulated surfaces, for outputs and reports: what a rigid obstacle term
//! tells the rest of lamina about itself ([`ObstacleView`], from
//! [`crate::energy::ElasticTerm::obstacle`]) and the triangles that show it.
//!
//! The surface at rest ([`rest_surface`], m):
//! - `half_space`: a square patch of the plane, side [`HALF_SPACE_PATCH`] x the rest sheet's
//!   bounding-box diagonal, centred on the projection of the box's centre onto the plane
//!   (two triangles, normal outward): the plane is infinite, the patch is what is drawn;
//! - `sphere`: the icosphere of [`SPHERE_SUBDIVISIONS`] subdivisions
//!   ([`crate::mesh::generate::icosphere`]: 642 vertices on the sphere, 1280 outward
//!   triangles, whose faces are chords at most 0.3 % of the radius inside it);
//! - `box`: its 8 corners and 12 outward triangles;
//! - `mesh`: the obstacle's own vertices and triangles.
//!
//! At time `t` (s) every vertex is moved by the obstacle's motion ([`ObstacleView::place`]:
//! `x -> Motion::pose(t)`), its velocity [`ObstacleView::velocity`]; the one place
//! that knows how an obstacle moves.

use super::obstacle::{Motion, Shape, Stiffness};
use crate::profile::Profile;
use nalgebra::Vector3;

/// Side of the half-space's drawn patch over the rest sheet's bounding-box diagonal (1).
pub const HALF_SPACE_PATCH: f64 = 2.0;

/// Subdivisions of the icosphere that shows a sphere (10 4^n + 2 vertices).
pub const SPHERE_SUBDIVISIONS: u32 = 3;

/// The shape of an obstacle (m, at rest).
#[derive(Clone, Copy, Debug)]
pub enum ObstacleShape<'a> {
    /// `half_space`, `sphere` or `box`.
    Analytic(Shape),
    /// A rigid triangle mesh.
    Mesh {
        /// Vertices (m).
        vertices: &'a [[f64; 3]],
        /// Triangles (0-based vertex indices).
        triangles: &'a [[usize; 3]],
        /// True if every edge has two triangles.
        closed: bool,
    },
}

/// What a rigid obstacle term tells outputs and reports ([`crate::energy::ElasticTerm::obstacle`]).
#[derive(Clone, Copy, Debug)]
pub struct ObstacleView<'a> {
    /// The shape at rest.
    pub shape: ObstacleShape<'a>,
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

/// Vertices and triangles of the surface that shows `shape` (module docs): `(vertices,
/// triangles)` without building it.
pub fn surface_counts(shape: &ObstacleShape<'_>) -> (usize, usize) {
    match shape {
        ObstacleShape::Analytic(Shape::HalfSpace { .. }) => (4, 2),
        ObstacleShape::Analytic(Shape::Sphere { .. }) => {
            let f = 4usize.pow(SPHERE_SUBDIVISIONS);
            (10 * f + 2, 20 * f)
        }
        ObstacleShape::Analytic(Shape::Box { .. }) => (8, 12),
        ObstacleShape::Mesh { vertices, triangles, .. } => (vertices.len(), triangles.len()),
    }
}

/// The surface of `shape` at rest (module docs); `sheet` places a half-space's patch.
pub fn rest_surface(shape: &ObstacleShape<'_>, sheet: &SheetExtent) -> Surface {
    match *shape {
        ObstacleShape::Analytic(Shape::HalfSpace { point, normal }) => {
            let n = Vector3::from(normal);
            let n = if n.norm() > 0.0 { n / n.norm() } else { Vector3::z() };
            // An orthonormal tangent basis (u, v) with u x v = n.
            let helper = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
            let u = helper.cross(&n).normalize();
            let v = n.cross(&u);
            let c = Vector3::from(sheet.center);
            let p = Vector3::from(point);
            let centre = c - n * n.dot(&(c - p));
            let a = 0.5 * HALF_SPACE_PATCH * sheet.diagonal.max(f64::MIN_POSITIVE);
            let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
            let vertices = corners.iter().flat_map(|&(i, j)| (centre + u * (i * a) + v * (j * a)).data.0[0]).collect();
            Surface { vertices, triangles: vec![[0, 1, 2], [0, 2, 3]] }
        }
        ObstacleShape::Analytic(Shape::Sphere { center, radius }) => {
            match crate::mesh::generate::icosphere(radius, SPHERE_SUBDIVISIONS) {
                Ok(m) => Surface {
                    vertices: m.positions.iter().flat_map(|x| [0, 1, 2].map(|k| center[k] + x[k])).collect(),
                    triangles: m.triangles,
                },
                // A validated sphere has a positive radius; nothing to draw otherwise.
                Err(_) => Surface::default(),
            }
        }
        ObstacleShape::Analytic(Shape::Box { min, max }) => {
            // Corner k has x = max if bit 0, y = max if bit 1, z = max if bit 2.
            let vertices =
                (0..8usize).flat_map(|k| [0, 1, 2].map(|c| if k >> c & 1 == 1 { max[c] } else { min[c] })).collect();
            let triangles = vec![
                [0, 2, 3], // z = min, normal -z
                [0, 3, 1],
                [4, 5, 7], // z = max, +z
                [4, 7, 6],
                [0, 1, 5], // y = min, -y
                [0, 5, 4],
                [2, 6, 7], // y = max, +y
                [2, 7, 3],
                [0, 4, 6], // x = min, -x
                [0, 6, 2],
                [1, 3, 7], // x = max, +x
                [1, 7, 5],
            ];
            Surface { vertices, triangles }
        }
        ObstacleShape::Mesh { vertices, triangles, .. } => {
            Surface { vertices: vertices.iter().flatten().copied().collect(), triangles: triangles.to_vec() }
        }
    }
}

impl ObstacleView<'_> {
    /// The shape's kind as a scene names it (`half_space`, `sphere`, `box`, `mesh`).
    pub fn kind(&self) -> &'static str {
        match self.shape {
            ObstacleShape::Analytic(Shape::HalfSpace { .. }) => "half_space",
            ObstacleShape::Analytic(Shape::Sphere { .. }) => "sphere",
            ObstacleShape::Analytic(Shape::Box { .. }) => "box",
            ObstacleShape::Mesh { .. } => "mesh",
        }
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
        let v = |a: [f64; 3]| format!("[{}, {}, {}]", fmt(a[0]), fmt(a[1]), fmt(a[2]));
        match self.shape {
            ObstacleShape::Analytic(Shape::HalfSpace { point, normal }) => {
                format!("half_space, point {} m, outward normal {}", v(point), v(normal))
            }
            ObstacleShape::Analytic(Shape::Sphere { center, radius }) => {
                format!("sphere, center {} m, radius {} m", v(center), fmt(radius))
            }
            ObstacleShape::Analytic(Shape::Box { min, max }) => format!("box, min {} m, max {} m", v(min), v(max)),
            ObstacleShape::Mesh { vertices, triangles, closed } => format!(
                "mesh, {} vertices, {} triangles, {}",
                vertices.len(),
                triangles.len(),
                if closed { "closed" } else { "open (two-sided)" }
            ),
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn view(shape: Shape) -> ObstacleView<'static> {
        ObstacleView {
            shape: ObstacleShape::Analytic(shape),
            motion: None,
            d_hat: 1e-3,
            offset: 0.0,
            stiffness: Stiffness::Fixed(1.0),
            friction: None,
        }
    }

    /// Every triangle of a closed surface faces outward: the signed volume sum_t (a . (b x
    /// c)) / 6 is the solid's volume (box: exact; icosphere: the inscribed polyhedron, less
    /// than the ball's 4/3 pi R^3 and within 1 % of it at 3 subdivisions).
    #[test]
    fn closed_surfaces_are_outward_and_enclose_the_solid() {
        let sheet = SheetExtent { center: [0.0; 3], diagonal: 1.0 };
        let volume = |s: &Surface| {
            let p = |i: usize| Vector3::new(s.vertices[3 * i], s.vertices[3 * i + 1], s.vertices[3 * i + 2]);
            s.triangles.iter().map(|t| p(t[0]).dot(&p(t[1]).cross(&p(t[2])))).sum::<f64>() / 6.0
        };
        let b = view(Shape::Box { min: [0.1, -0.2, 0.3], max: [0.4, 0.3, 0.5] });
        let s = rest_surface(&b.shape, &sheet);
        assert_eq!((s.n_vertices(), s.triangles.len()), surface_counts(&b.shape));
        // 0.3 x 0.5 x 0.2 = 0.03 m^3.
        assert!((volume(&s) - 0.03).abs() < 1e-15, "{}", volume(&s));
        let r = 0.05;
        let sp = view(Shape::Sphere { center: [1.0, 2.0, 3.0], radius: r });
        let s = rest_surface(&sp.shape, &sheet);
        assert_eq!((s.n_vertices(), s.triangles.len()), surface_counts(&sp.shape));
        let ball = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let v = volume(&s);
        assert!(v < ball && v > 0.99 * ball, "{v} vs {ball}");
    }
}
