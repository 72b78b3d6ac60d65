//! Obstacle shapes: one file per shape, one registration line in [`shape_kinds`].
//!
//! A shape says what the contact holds ([`Holding`]):
//! - [`Holding::Nodes`]: a half-space holds the sheet's nodes. A plane holds a triangle iff
//!   it holds its three nodes (the solid's outside is convex), so node barriers are exact
//!   there and need no pairs;
//! - [`Holding::Primitives`]: every other shape is a set of exact primitives, an
//!   [`ObstacleMesh`]: vertices (balls of a common radius, so a sphere is one vertex of
//!   radius R), edges and triangles. The pair machinery of
//!   [`super::mesh_obstacle::MeshObstacleTerm`] puts the barrier and the continuous
//!   collision query on the sheet's triangles, edges and nodes against them: the distance
//!   from a primitive to a sheet triangle is the smallest of its point-triangle and
//!   edge-edge distances, so nothing thinner than a mesh cell passes between nodes.
//!
//! A shape also says how it is drawn ([`ObstacleShape::surface`]) and described (`lamina
//! check`). A new shape (a capsule, a finite plane) is one file with a parameter struct,
//! a [`ShapeKind`] and an [`ObstacleShape`] implementation, plus its line in
//! [`shape_kinds`]; no other code names a shape. Signed distances and times of impact are
//! not part of the trait: the exact primitives carry both, for every shape alike.

pub mod cuboid;
pub mod half_space;
pub mod mesh_file;
pub mod rectangle;
pub mod sphere;

pub use half_space::HalfSpace;

use super::mesh_obstacle::ObstacleMesh;
use super::surface::{SheetExtent, Surface};
use crate::energy::{EnergyError, TermContext};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What the contact acts on for a shape (module docs).
#[derive(Clone, Debug)]
pub enum Holding {
    /// The sheet's nodes against the plane (exact for a half-space).
    Nodes(HalfSpace),
    /// The sheet's triangles, edges and nodes against these primitives (m, at rest).
    Primitives(ObstacleMesh),
}

/// A rigid obstacle's shape at rest (m); its motion is the obstacle's, not the shape's.
pub trait ObstacleShape: std::fmt::Debug + Send + Sync {
    /// The kind as a scene names it (`shape = { kind = ".." }`).
    fn kind(&self) -> &'static str;
    /// The shape and its parameters in one line (m), e.g. `sphere, center [0, 0, 0] m,
    /// radius 0.05 m`.
    fn describe(&self) -> String;
    /// What the contact holds (module docs).
    fn holding(&self) -> Holding;
    /// The triangles that draw it at rest (m; outward where it has an outside); `sheet`
    /// sizes what is infinite.
    fn surface(&self, sheet: &SheetExtent) -> Surface;
    /// `(vertices, triangles)` of [`ObstacleShape::surface`], without building it.
    fn surface_counts(&self) -> (usize, usize);
    /// True if the shape may be turned by `motion.rotation` (default true).
    fn may_turn(&self) -> bool {
        true
    }
}

/// A shape kind: its scene name, the parameters a scene gives and how they build it.
pub trait ShapeKind {
    /// The name in `shape = { kind = ".." }`.
    const KIND: &'static str;
    /// Its keys and units in one line (for `lamina kinds` and messages).
    const SUMMARY: &'static str;
    /// The scene's keys other than `kind` (serde, unknown keys refused).
    type Params: DeserializeOwned;
    /// The validated shape; `ctx` gives the scene's folder for files.
    fn build(p: Self::Params, ctx: &TermContext<'_>) -> Result<Arc<dyn ObstacleShape>, EnergyError>;
}

/// A registered shape kind ([`shape_kinds`]).
pub struct ShapeEntry {
    /// The scene name.
    pub kind: &'static str,
    /// Keys and units in one line.
    pub summary: &'static str,
    check: fn(toml::Value) -> Result<(), String>,
    build: BuildFn,
}

/// A shape kind's builder from its scene keys.
type BuildFn = fn(toml::Value, &TermContext<'_>) -> Result<Arc<dyn ObstacleShape>, EnergyError>;

fn entry<K: ShapeKind>() -> ShapeEntry {
    ShapeEntry {
        kind: K::KIND,
        summary: K::SUMMARY,
        check: |v| K::Params::deserialize(v).map(|_| ()).map_err(|e| e.to_string()),
        build: |v, ctx| {
            let p = K::Params::deserialize(v)
                .map_err(|e| EnergyError::Input { what: format!("shape ({})", K::KIND), message: e.to_string() })?;
            K::build(p, ctx)
        },
    }
}

/// Every shape kind: the one place a shape is registered.
pub fn shape_kinds() -> [ShapeEntry; 5] {
    [
        entry::<half_space::HalfSpaceKind>(),
        entry::<sphere::SphereKind>(),
        entry::<cuboid::CuboidKind>(),
        entry::<rectangle::RectangleKind>(),
        entry::<mesh_file::MeshFileKind>(),
    ]
}

/// The kinds' names, comma separated (for messages).
pub fn kind_names() -> String {
    shape_kinds().iter().map(|e| e.kind).collect::<Vec<_>>().join(", ")
}

/// `shape = { kind = "..", .. }` as a scene gives it: the kind and its keys, checked when
/// read (unknown kind or key, missing key) and built by [`ShapeSpec::build`].
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeSpec {
    /// The kind (a name of [`shape_kinds`]).
    pub kind: String,
    /// The keys other than `kind`.
    pub params: toml::Table,
}

impl ShapeSpec {
    fn entry(&self) -> Result<ShapeEntry, String> {
        shape_kinds()
            .into_iter()
            .find(|e| e.kind == self.kind)
            .ok_or_else(|| format!("unknown shape kind `{}`: expected one of {}", self.kind, kind_names()))
    }

    /// The shape; its parameters validated.
    pub fn build(&self, ctx: &TermContext<'_>) -> Result<Arc<dyn ObstacleShape>, EnergyError> {
        let e = self.entry().map_err(|message| EnergyError::Input { what: "shape.kind".into(), message })?;
        (e.build)(toml::Value::Table(self.params.clone()), ctx)
    }

    /// A shape from its kind and keys (the form a scene gives), e.g.
    /// `ShapeSpec::new("sphere", toml::toml! { center = [0.0, 0.0, 0.0] radius = 0.05 })`.
    pub fn new(kind: &str, params: toml::Table) -> Result<Self, String> {
        let s = Self { kind: kind.into(), params };
        (s.entry()?.check)(toml::Value::Table(s.params.clone()))?;
        Ok(s)
    }
}

impl<'de> Deserialize<'de> for ShapeSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut params = toml::Table::deserialize(d)?;
        let kind = match params.remove("kind") {
            Some(toml::Value::String(k)) => k,
            Some(v) => {
                return Err(D::Error::custom(format!("shape.kind = {v}: expected a string, one of {}", kind_names())));
            }
            None => return Err(D::Error::custom(format!("missing shape.kind: expected one of {}", kind_names()))),
        };
        Self::new(&kind, params).map_err(D::Error::custom)
    }
}

impl Serialize for ShapeSpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = self.params.clone();
        t.insert("kind".into(), toml::Value::String(self.kind.clone()));
        t.serialize(s)
    }
}

/// The triangles of a mesh's primitives, to draw it (m).
pub(crate) fn mesh_surface(m: &ObstacleMesh) -> Surface {
    Surface { vertices: m.vertices.iter().flatten().copied().collect(), triangles: m.triangles.clone() }
}

/// Check a point (m) is finite.
pub(crate) fn finite_point(what: &str, p: [f64; 3]) -> Result<[f64; 3], EnergyError> {
    match p.iter().find(|v| !v.is_finite()) {
        None => Ok(p),
        Some(&v) => Err(EnergyError::InvalidParameter {
            what: format!("shape.{what} (m)"),
            value: v,
            expected: "finite coordinates".into(),
        }),
    }
}

/// `[x, y, z]` in the shortest form that reads back exactly.
pub(crate) fn fmt_point(a: [f64; 3]) -> String {
    let f = crate::io::fmt_real;
    format!("[{}, {}, {}]", f(a[0]), f(a[1]), f(a[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kind reads from its scene form; unknown kinds and keys are refused with the
    /// list of kinds / the key named.
    #[test]
    fn shapes_read_from_scene_tables() {
        let ok = |s: &str| toml::from_str::<toml::Table>(s).unwrap()["shape"].clone().try_into::<ShapeSpec>();
        for s in [
            "shape = { kind = 'half_space', point = [0, 0, 0], normal = [0, 0, 1] }",
            "shape = { kind = 'sphere', center = [0, 0, 0], radius = 0.1 }",
            "shape = { kind = 'box', min = [0, 0, 0], max = [1, 1, 1] }",
            "shape = { kind = 'rectangle', center = [0, 0, 0], axes = [[1, 0, 0], [0, 1, 0]] }",
            "shape = { kind = 'mesh', file = 'ground.obj' }",
        ] {
            assert!(ok(s).is_ok(), "{s}: {:?}", ok(s));
        }
        let e = ok("shape = { kind = 'cone', radius = 1 }").unwrap_err().to_string();
        assert!(
            e.contains("unknown shape kind `cone`") && e.contains("half_space, sphere, box, rectangle, mesh"),
            "{e}"
        );
        let e = ok("shape = { kind = 'sphere', center = [0, 0, 0], radius = 1, colour = 2 }").unwrap_err().to_string();
        assert!(e.contains("colour"), "{e}");
        let e = ok("shape = { center = [0, 0, 0] }").unwrap_err().to_string();
        assert!(e.contains("missing shape.kind"), "{e}");
        // Written back as it was read.
        let s = ok("shape = { kind = 'sphere', center = [0.0, 0.0, 0.0], radius = 0.1 }").unwrap();
        let back: ShapeSpec = toml::Value::try_from(&s).unwrap().try_into().unwrap();
        assert_eq!(back, s);
    }

    /// Every triangle of a closed surface faces outward: the signed volume sum_t (a . (b x
    /// c)) / 6 is the solid's volume (box: exact; icosphere: the inscribed polyhedron, less
    /// than the ball's 4/3 pi R^3 and within 1 % of it at 3 subdivisions); the counts are
    /// the surfaces'.
    #[test]
    fn closed_surfaces_are_outward_and_enclose_the_solid() {
        let sheet = SheetExtent { center: [0.0; 3], diagonal: 1.0 };
        let volume = |s: &Surface| {
            let p = |i: usize| nalgebra::Vector3::new(s.vertices[3 * i], s.vertices[3 * i + 1], s.vertices[3 * i + 2]);
            s.triangles.iter().map(|t| p(t[0]).dot(&p(t[1]).cross(&p(t[2])))).sum::<f64>() / 6.0
        };
        let b = cuboid::Cuboid::new(cuboid::CuboidParams { min: [0.1, -0.2, 0.3], max: [0.4, 0.3, 0.5] }).unwrap();
        let s = b.surface(&sheet);
        assert_eq!((s.n_vertices(), s.triangles.len()), b.surface_counts());
        // 0.3 x 0.5 x 0.2 = 0.03 m^3.
        assert!((volume(&s) - 0.03).abs() < 1e-15, "{}", volume(&s));
        let r = 0.05;
        let sp = sphere::Sphere { center: [1.0, 2.0, 3.0], radius: r };
        let s = sp.surface(&sheet);
        assert_eq!((s.n_vertices(), s.triangles.len()), sp.surface_counts());
        let ball = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let v = volume(&s);
        assert!(v < ball && v > 0.99 * ball, "{v} vs {ball}");
        let h = HalfSpace { point: [0.0; 3], normal: [0.0, 0.0, 1.0] };
        let s = h.surface(&sheet);
        assert_eq!((s.n_vertices(), s.triangles.len()), h.surface_counts());
    }

    /// A rectangle's corners are `center +- a +- b`; non-orthogonal axes are refused.
    #[test]
    fn a_rectangle_is_its_four_corners() {
        let p = rectangle::RectangleParams { center: [1.0, 2.0, 3.0], axes: [[0.5, 0.0, 0.0], [0.0, 0.0, 0.25]] };
        let r = rectangle::Rectangle::new(p).unwrap();
        let s = r.surface(&SheetExtent { center: [0.0; 3], diagonal: 1.0 });
        assert_eq!(s.vertices, [0.5, 2.0, 2.75, 1.5, 2.0, 2.75, 1.5, 2.0, 3.25, 0.5, 2.0, 3.25]);
        assert_eq!(s.triangles.len(), 2);
        let skew = rectangle::RectangleParams { axes: [[0.5, 0.0, 0.0], [0.1, 0.0, 0.25]], ..p };
        let e = rectangle::Rectangle::new(skew).unwrap_err().to_string();
        assert!(e.contains("orthogonal"), "{e}");
    }
}
