//! Obstacles: rigid shapes a sheet cannot pass through (kind `obstacle`).
//!
//! The half-space holds the sheet's nodes: each node `i` carries one barrier stencil
//! (N = 3, a fixed sparsity pattern)
//!
//! `E_i = kappa b(d_i, d_hat)`, `d_i = sd(x_i - s(t)) - offset`,
//!
//! with `b` the IPC log barrier ([`super::barrier::barrier`]), `sd` the shape's signed
//! distance (m, positive outside), `s(t) = translation * profile(t)` the obstacle's
//! displacement at the solve's force time ([`crate::energy::StepData::time`]) and `offset`
//! (m) the half thickness of the sheet by default: `d` is the gap between the obstacle and
//! the sheet's *surface* (mid-surface node minus `h/2`), so a plate resting on the ground
//! has its mid-surface about `h/2` above it. A plane holds a triangle iff it holds its three
//! nodes, so node barriers are exact there.
//!
//! Every other shape holds the sheet's triangles and edges, not only its nodes (a feature
//! smaller than a mesh cell passes between nodes): it is a set of exact primitives built
//! as a [`super::mesh_obstacle::MeshObstacleTerm`] ([`super::shapes::Holding`]).
//!
//! Shapes (`shape = { kind = .., .. }`, one file each in [`super::shapes`]):
//! - `half_space`: `point` (m) on the plane and outward `normal` (any length): the solid is
//!   the side the normal points away from, `sd = n . (x - point)`;
//! - `sphere`: `center` (m), `radius` (m): one vertex of radius R;
//! - `box`: axis-aligned, corners `min` and `max` (m): its exact mesh;
//! - `rectangle`: a finite two-sided plate, `center` (m) and `axes` (two orthogonal
//!   half-edge vectors, m);
//! - `mesh`: `file` (a triangle mesh, relative to the scene file): node-face, face-node and
//!   edge-edge barriers.
//!
//! All shapes take the same `motion`, `d_hat`, `stiffness`, `offset`, `friction` and
//! adaptive keys.
//!
//! Defaults: `d_hat` = 1e-3 of the rest mesh's bounding-box diagonal (IPC's default);
//! `stiffness` (kappa, N/m) from [`super::barrier::initial_stiffness`] with the mean node
//! mass, the step's `dt` and the membrane stiffness `Y h` (N/m) of the material: kappa
//! `b''(d_hat/2)` matches the larger of `m/dt^2` and `Y h` (recomputed when `dt` changes).
//! At the first solve with nodes within `d_hat` that something pushes into the obstacle,
//! kappa is lowered to IPC's gradient balance with the rest of the incremental potential
//! (`balance_stiffness`, default on unless `stiffness` is given; bounded below by
//! `min_stiffness_factor`, default 1e-8, times the rule's value; [`super::adaptive`]), so a
//! sheet started inside `d_hat` is not launched.
//! Between solves kappa is doubled while the smallest gap is squeezed below
//! `adaptive_gap d_hat` (default 0.01) and does not recover, up to `max_stiffness_factor`
//! (default 100) times its start ([`super::adaptive`]; `adaptive_stiffness = false` turns it
//! off); never inside a solve.
//!
//! Output fields ([`ElasticTerm::output_fields`]): point data `contact_force` (N, minus the
//! barrier's gradient on each node: the normal contact force), `friction_force` (N, minus
//! the friction potential's gradient; only with friction), cell data `min_gap` (m, the
//! smallest gap of the triangle's three nodes, capped at `d_hat`: `d_hat` means no node of
//! the triangle within the barrier's reach).
//!
//! Never through: the term limits Newton's updates ([`crate::energy::ElasticTerm::step_limit`])
//! by a conservative continuous collision query of each node's straight motion `x -> x + dx`
//! against the obstacle at the solve's time: the update is cut at the first time the node's
//! gap would fall to [`SAFETY`]` min(d_0, d_hat)` (`d_0` its gap before the update), so every
//! accepted state keeps every node at a positive gap (exact for the half-space: a linear
//! equation). The rest mesh must be admissible (every gap > 0 at t = 0), else building the
//! term fails naming the node.
//!
//! Moving obstacles: within a solve the obstacle stands at its place at the solve's time;
//! its jump over the step is checked by the stepper on the relative motion of sheet and
//! obstacle ([`crate::energy::ElasticTerm::path_limit`]: each node's straight path in the
//! obstacle's frame), and the nodes within `d_hat` plus the jump that the obstacle
//! approaches are carried by its normal motion as Newton's start
//! ([`crate::energy::ElasticTerm::push_guess`]); a jump that is still not admissible is a
//! step failure (the sub-step is halved), never a pass-through.
//!
//! Friction (`friction` = mu > 0): lagged smoothed Coulomb friction, see
//! [`super::friction`] (half-space: one more node stencil per node) and
//! [`super::pair_friction`] (sphere, box, mesh: one stencil per contact pair).
//!
//! Scene: `{ kind = "obstacle", shape = { kind = "sphere", center = [0, 0, 0], radius = 0.05 } }`.

use super::adaptive::{AdaptiveSettings, AdaptiveStiffness};
use super::barrier::{barrier, barrier_slope, initial_stiffness};
use super::friction::{FrictionRest, ObstacleFriction};
use super::mesh_obstacle::{self, MeshObstacleSettings};
use super::shapes::half_space::v3;
use super::shapes::{HalfSpace, Holding, ShapeSpec};
use crate::diff::real::{Real, node};
use crate::energy::registry::{TermContext, TermKind};
use crate::energy::{
    Backend, ElasticTerm, EnergyError, Field, HessianMode, NodeTerm, Projection, Stencil, StencilVisitor, StepData,
    StepHandle,
};
use crate::profile::Profile;
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// The minimum separation of the continuous collision query, as a fraction of a node's
/// gap: no update brings a node with gap `d_0` (m) closer than `SAFETY min(d_0, d_hat)`
/// (for a straight approach to a plane, 0.8 of the time of first contact when
/// `d_0 <= d_hat`).
pub const SAFETY: f64 = 0.2;

/// `motion = { translation = [..], rotation = {..}, profile = {..} }`: at profile value
/// `p = profile(t)` the obstacle is turned by `rotation.angle p` (rad) about the axis
/// `rotation.axis` through `rotation.center` (m, at rest) and displaced by `translation p`
/// (m): `x -> c + R(angle p) (x - c) + translation p`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motion {
    /// The displacement (m) at profile value 1.
    pub translation: [f64; 3],
    /// The rotation at profile value 1 (default none; not for `half_space` shapes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<Rotation>,
    /// The profile of time (default the constant 1).
    #[serde(default)]
    pub profile: Profile,
}

/// `rotation = { axis = [..], angle = .., center = [..] }`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rotation {
    /// The axis (any non-zero length; right-handed).
    pub axis: [f64; 3],
    /// The angle (rad) at profile value 1.
    pub angle: f64,
    /// A point of the axis (m), at rest (default the origin).
    #[serde(default)]
    pub center: [f64; 3],
}

/// A rigid placement `x -> R x + t` (R a rotation, t in m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// The rotation.
    pub rotation: nalgebra::Matrix3<f64>,
    /// The translation (m).
    pub translation: Vector3<f64>,
}

impl Pose {
    /// No motion.
    pub fn identity() -> Self {
        Self { rotation: nalgebra::Matrix3::identity(), translation: Vector3::zeros() }
    }

    /// A pure translation by `t` (m).
    pub fn translation(t: [f64; 3]) -> Self {
        Self { rotation: nalgebra::Matrix3::identity(), translation: Vector3::from(t) }
    }

    /// The placed point (m) of the rest point `x` (m).
    #[inline]
    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        let y = self.rotation * Vector3::from(x) + self.translation;
        [y.x, y.y, y.z]
    }

    /// The rest point (m) placed at `y` (m).
    #[inline]
    pub fn inverse_apply(&self, y: [f64; 3]) -> [f64; 3] {
        let x = self.rotation.transpose() * (Vector3::from(y) - self.translation);
        [x.x, x.y, x.z]
    }

    /// The largest distance (m) any of `points` (at rest) moves between `self` and `other`.
    pub fn largest_move(&self, other: &Pose, points: &[[f64; 3]]) -> f64 {
        if self.rotation == other.rotation {
            return (self.translation - other.translation).norm();
        }
        points
            .iter()
            .map(|&p| (Vector3::from(self.apply(p)) - Vector3::from(other.apply(p))).norm())
            .fold(0.0, crate::solve::max_nan)
    }
}

impl Motion {
    /// The displacement (m) at time `t` (s) (the translation part).
    #[inline]
    pub fn shift(&self, t: f64) -> [f64; 3] {
        let s = self.profile.value(t);
        self.translation.map(|c| c * s)
    }

    /// The velocity (m/s) at time `t` (s) (the translation part).
    #[inline]
    pub fn velocity(&self, t: f64) -> [f64; 3] {
        let s = self.profile.rate(t);
        self.translation.map(|c| c * s)
    }

    /// The placement at time `t` (s).
    pub fn pose(&self, t: f64) -> Pose {
        let p = self.profile.value(t);
        let shift = Vector3::from(self.translation) * p;
        match &self.rotation {
            None => Pose { rotation: nalgebra::Matrix3::identity(), translation: shift },
            Some(r) => {
                let c = Vector3::from(r.center);
                let axis = nalgebra::Unit::new_normalize(Vector3::from(r.axis));
                let rot = *nalgebra::Rotation3::from_axis_angle(&axis, r.angle * p).matrix();
                Pose { rotation: rot, translation: c + shift - rot * c }
            }
        }
    }

    /// The velocity (m/s) at time `t` (s) of the obstacle's point now at `x` (m).
    pub fn point_velocity(&self, x: [f64; 3], t: f64) -> [f64; 3] {
        let rate = self.profile.rate(t);
        let mut v = Vector3::from(self.translation) * rate;
        if let Some(r) = &self.rotation {
            let omega = Vector3::from(r.axis).normalize() * (r.angle * rate);
            let centre = Vector3::from(r.center) + Vector3::from(self.translation) * self.profile.value(t);
            v += omega.cross(&(Vector3::from(x) - centre));
        }
        [v.x, v.y, v.z]
    }

    /// Check the rotation's numbers (the profile and translation are checked by the
    /// builder).
    fn validate_rotation(&self) -> Result<(), EnergyError> {
        if let Some(r) = &self.rotation {
            let l = Vector3::from(r.axis).norm();
            if !(l.is_finite() && l > 0.0) {
                return Err(EnergyError::InvalidParameter {
                    what: "motion.rotation.axis (length)".into(),
                    value: l,
                    expected: "a finite non-zero axis".into(),
                });
            }
            if !(r.angle.is_finite() && r.center.iter().all(|c| c.is_finite())) {
                return Err(EnergyError::InvalidParameter {
                    what: "motion.rotation.angle (rad)".into(),
                    value: r.angle,
                    expected: "finite (and a finite center)".into(),
                });
            }
        }
        Ok(())
    }
}

/// How the barrier stiffness is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stiffness {
    /// A given kappa (N/m).
    Fixed(f64),
    /// [`initial_stiffness`] of the step: mean node mass (kg) and elastic stiffness (N/m).
    Auto {
        /// Mean node mass (kg).
        mass: f64,
        /// Elastic stiffness scale (N/m): `Y h`.
        elastic: f64,
    },
}

/// What both the barrier and the friction stencils of one obstacle know.
#[derive(Clone, Debug, PartialEq)]
pub struct ObstacleGeometry {
    /// The plane at rest.
    pub shape: HalfSpace,
    /// The motion (`None`: static).
    pub motion: Option<Motion>,
    /// Gap subtracted from the signed distance (m): the sheet's half thickness by default.
    pub offset: f64,
    /// Barrier activation distance (m).
    pub d_hat: f64,
    /// Barrier stiffness rule.
    pub stiffness: Stiffness,
    /// The adaptive factor on the rule's kappa (shared by the barrier and friction
    /// stencils; [`super::adaptive`]).
    pub adaptive: AdaptiveStiffness,
}

impl ObstacleGeometry {
    /// The obstacle's displacement (m) at time `t` (s).
    #[inline]
    pub fn shift(&self, t: f64) -> [f64; 3] {
        self.motion.as_ref().map_or([0.0; 3], |m| m.shift(t))
    }

    /// The obstacle's velocity (m/s) at time `t` (s).
    #[inline]
    pub fn velocity(&self, t: f64) -> [f64; 3] {
        self.motion.as_ref().map_or([0.0; 3], |m| m.velocity(t))
    }

    /// kappa (N/m) in steps of `dt` (s; 0 for statics): the rule's value times the
    /// adaptive factor.
    #[inline]
    pub fn kappa(&self, dt: f64) -> f64 {
        self.stiffness.kappa(self.d_hat, dt) * self.adaptive.factor()
    }

    /// The gap `d` (m) of a point `x` from the obstacle displaced by `shift`, and the
    /// outward normal there.
    #[inline]
    pub fn gap_and_normal(&self, x: [f64; 3], shift: [f64; 3]) -> (f64, [f64; 3]) {
        let (d, n) = self.shape.distance_and_normal([x[0] - shift[0], x[1] - shift[1], x[2] - shift[2]]);
        (d - self.offset, n)
    }

    /// The normal contact force magnitude `-kappa b'(d)` (N) at gap `d` (m).
    #[inline]
    pub fn normal_force(&self, d: f64, kappa: f64) -> f64 {
        -kappa * barrier_slope(d, self.d_hat)
    }
}

impl Stiffness {
    /// kappa (N/m) for a barrier of `d_hat` (m) in steps of `dt` (s; 0 for statics).
    #[inline]
    pub fn kappa(self, d_hat: f64, dt: f64) -> f64 {
        match self {
            Stiffness::Fixed(k) => k,
            Stiffness::Auto { mass, elastic } => initial_stiffness(d_hat, mass, dt, elastic),
        }
    }
}

/// Rest data of a node's barrier in a solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleRest {
    /// The obstacle's displacement (m) at the solve's time.
    pub shift: [f64; 3],
    /// kappa (N/m).
    pub kappa: f64,
}

/// The barrier of one node against one obstacle: `kappa b(sd(x - shift) - offset)`.
#[derive(Clone, Debug)]
pub struct ObstacleBarrier(pub ObstacleGeometry);

impl Stencil<3> for ObstacleBarrier {
    type Rest = ObstacleRest;
    const STEP_DEPENDENT: bool = true;

    fn name(&self) -> &'static str {
        "obstacle"
    }

    #[inline(always)]
    fn rest_in_step(&self, _: &ObstacleRest, _: &[usize], step: &StepData) -> ObstacleRest {
        ObstacleRest { shift: self.0.shift(step.time), kappa: self.0.kappa(step.dt) }
    }

    /// `kappa b(d)` (J), `d = sd(x - shift) - offset`; `+inf` at `d <= 0`.
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &ObstacleRest) -> T {
        let p = node(x, 0) - v3::<T>(r.shift);
        let d = self.0.shape.distance(&p) - T::from_f64(self.0.offset);
        barrier(d, self.0.d_hat) * r.kappa
    }
}

fn default_friction_velocity() -> f64 {
    1e-3
}

/// `{ kind = "obstacle", shape = {..}, motion = {..}, d_hat, stiffness, offset, friction,
/// friction_velocity }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleParams {
    /// The shape (required): `{ kind = "half_space", point, normal }`, `{ kind = "sphere",
    /// center, radius }`, `{ kind = "box", min, max }`, `{ kind = "rectangle", center, axes }`
    /// (m) or `{ kind = "mesh", file }` ([`super::shapes`]).
    pub shape: ShapeSpec,
    /// The motion: `{ translation = [..] (m), profile = {..} }`; default static.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<Motion>,
    /// Barrier activation distance (m), > 0; default 1e-3 x the rest mesh's bounding-box
    /// diagonal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_hat: Option<f64>,
    /// Barrier stiffness kappa (N/m), > 0; default from `barrier::initial_stiffness`
    /// (mean node mass, dt, `Y h`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<f64>,
    /// Gap (m) subtracted from the node's signed distance, >= 0; default half the material's
    /// thickness (0 without a material): contact with the sheet's surface.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
    /// Coulomb friction coefficient mu (1), >= 0; default 0 (frictionless).
    #[serde(default)]
    pub friction: f64,
    /// Smoothing velocity eps_v (m/s) of the friction, > 0; default 1e-3: sliding slower
    /// than this is resisted by a force proportional to the speed (the "stick" regime).
    #[serde(default = "default_friction_velocity")]
    pub friction_velocity: f64,
    /// Raise kappa between solves when the gap is squeezed ([`super::adaptive`]); default
    /// true.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive_stiffness: Option<bool>,
    /// The adaptive threshold as a fraction of `d_hat` (1), in (0, 1); default 0.01.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive_gap: Option<f64>,
    /// The bound on kappa over the rule's value (1), >= 1; default 100.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_stiffness_factor: Option<f64>,
    /// Balance kappa against the rest of the incremental potential at the first solve with
    /// contact (IPC's gradient balance, [`super::adaptive`]); default true unless
    /// `stiffness` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub balance_stiffness: Option<bool>,
    /// The gradient balance's lower bound on kappa over the rule's value (1), in (0, 1];
    /// default 1e-8.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_stiffness_factor: Option<f64>,
}

/// The `obstacle` kind.
pub struct Obstacle;

fn positive(what: &str, v: f64) -> Result<f64, EnergyError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(EnergyError::InvalidParameter { what: what.into(), value: v, expected: "a finite value > 0".into() })
    }
}

impl TermKind for Obstacle {
    const KIND: &'static str = "obstacle";
    const SUMMARY: &'static str = "rigid obstacle (half_space | sphere | box | rectangle | mesh file, static or moving): kappa b(d) \
         per node (half_space), per node-face, face-node and edge-edge pair (the others), \
         IPC log barrier of the gap d (m), never passed through; d_hat (m), stiffness (N/m), offset (m, default h/2), \
         friction (mu), friction_velocity (m/s), adaptive_stiffness, adaptive_gap (of d_hat), max_stiffness_factor, \
         balance_stiffness, min_stiffness_factor";
    type Params = ObstacleParams;

    fn build(p: &ObstacleParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        if let Some(m) = &p.motion {
            m.profile.validate().map_err(|e| EnergyError::InvalidParameter {
                what: format!("motion.profile ({e})"),
                value: f64::NAN,
                expected: "a valid profile".into(),
            })?;
            m.validate_rotation()?;
            if !m.translation.iter().all(|v| v.is_finite()) {
                return Err(EnergyError::InvalidParameter {
                    what: "motion.translation (m)".into(),
                    value: m.translation.iter().copied().find(|v| !v.is_finite()).unwrap_or(f64::NAN),
                    expected: "finite".into(),
                });
            }
        }
        let drawn = p.shape.build(ctx)?;
        if p.motion.as_ref().is_some_and(|m| m.rotation.is_some()) && !drawn.may_turn() {
            return Err(EnergyError::InvalidParameter {
                what: format!("motion.rotation with shape.kind = \"{}\"", drawn.kind()),
                value: f64::NAN,
                expected: "no rotation: a turning plane is a `rectangle` or a mesh plane (shape.kind = \"mesh\")"
                    .into(),
            });
        }
        let mesh = ctx.mesh;
        let n = mesh.n_nodes();
        let d_hat = match p.d_hat {
            Some(d) => positive("d_hat (m)", d)?,
            None => {
                let (mut lo, mut hi) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
                for x in &mesh.positions {
                    lo = lo.inf(x);
                    hi = hi.sup(x);
                }
                positive("d_hat (m) (default: 1e-3 x the mesh's bounding-box diagonal)", 1e-3 * (hi - lo).norm())?
            }
        };
        let thickness = ctx.material.map(|m| m.thickness).unwrap_or(0.0);
        let offset = p.offset.unwrap_or(0.5 * thickness);
        if !(offset.is_finite() && offset >= 0.0) {
            return Err(EnergyError::InvalidParameter {
                what: "offset (m)".into(),
                value: offset,
                expected: "a finite value >= 0".into(),
            });
        }
        let stiffness = match p.stiffness {
            Some(k) => Stiffness::Fixed(positive("stiffness (N/m)", k)?),
            None => {
                let elastic = ctx.material.map(|m| m.youngs_modulus * m.thickness).unwrap_or(0.0);
                let mass = if n > 0 { ctx.masses.iter().sum::<f64>() / n as f64 } else { 0.0 };
                if !(elastic > 0.0 || mass > 0.0) {
                    return Err(EnergyError::InvalidParameter {
                        what: "stiffness (N/m)".into(),
                        value: 0.0,
                        expected: "a given stiffness: without a material and masses there is no default".into(),
                    });
                }
                Stiffness::Auto { mass, elastic }
            }
        };
        if !(p.friction.is_finite() && p.friction >= 0.0) {
            return Err(EnergyError::InvalidParameter {
                what: "friction (mu)".into(),
                value: p.friction,
                expected: "a finite value >= 0".into(),
            });
        }
        positive("friction_velocity (m/s)", p.friction_velocity)?;
        let adaptive =
            AdaptiveStiffness::new(
                AdaptiveSettings::from_keys(p.adaptive_stiffness, p.adaptive_gap, p.max_stiffness_factor)?
                    .with_balance(p.balance_stiffness, p.min_stiffness_factor, p.stiffness.is_some())?,
            );
        let settings = || MeshObstacleSettings {
            motion: p.motion.clone(),
            offset,
            d_hat,
            stiffness,
            adaptive: adaptive.clone(),
            friction: p.friction,
            friction_velocity: p.friction_velocity,
        };
        let shape = match drawn.holding() {
            Holding::Nodes(plane) => plane,
            Holding::Primitives(mut primitives) => {
                primitives.analytic = Some(drawn.clone());
                return Ok(Box::new(mesh_obstacle::build_from(primitives, settings(), ctx)?));
            }
        };
        let geometry = ObstacleGeometry { shape, motion: p.motion.clone(), offset, d_hat, stiffness, adaptive };
        // The rest mesh must be admissible at t = 0.
        let shift = geometry.shift(0.0);
        for (i, x) in mesh.positions.iter().enumerate() {
            let (d, _) = geometry.gap_and_normal([x.x, x.y, x.z], shift);
            if d.is_nan() || d <= 0.0 {
                return Err(EnergyError::InvalidParameter {
                    what: format!("gap (m) of node {i} at ({}, {}, {}) m to the obstacle at t = 0", x.x, x.y, x.z),
                    value: d,
                    expected: format!("> 0: the sheet must start outside the obstacle (offset {offset} m included)"),
                });
            }
        }
        Ok(Box::new(ObstacleTerm::new(geometry, p.friction, p.friction_velocity, n, ctx.step)?))
    }
}

/// Minus the gradient (N) of `term` at `q`; zeros where the energy is not finite (a state
/// with no force to show).
/// Minus the gradient of `term` at `q` on the first `n_nodes` nodes (3 per node; the other
/// DOF groups left out), zeros where it is not finite: a term's nodal force.
pub(crate) fn minus_gradient(term: &dyn ElasticTerm, q: &[f64], n_nodes: usize) -> Vec<f64> {
    let mut g = vec![0.0; q.len()];
    match term.add_gradient(q, &mut g) {
        Ok(_) => g[..3 * n_nodes].iter().map(|v| -v).collect(),
        Err(_) => vec![0.0; 3 * n_nodes],
    }
}

/// The obstacle term: one barrier stencil per node (stencils `0..n`) and, with friction,
/// one friction stencil per node (stencils `n..2n`); limits Newton's updates by the
/// continuous collision query.
pub struct ObstacleTerm {
    barrier: NodeTerm<ObstacleBarrier>,
    friction: Option<NodeTerm<ObstacleFriction>>,
    geometry: ObstacleGeometry,
    step: StepHandle,
}

impl ObstacleTerm {
    /// The term on all `n` nodes, with friction coefficient `mu` (none if 0) and smoothing
    /// velocity `eps_v` (m/s), reading the solve's data from `step`.
    pub fn new(
        geometry: ObstacleGeometry,
        mu: f64,
        eps_v: f64,
        n: usize,
        step: &StepHandle,
    ) -> Result<Self, EnergyError> {
        let nodes: Vec<[usize; 1]> = (0..n).map(|i| [i]).collect();
        let rest = ObstacleRest { shift: geometry.shift(0.0), kappa: geometry.kappa(0.0) };
        let barrier = NodeTerm::new(ObstacleBarrier(geometry.clone()), &nodes, vec![rest; n], n)?.with_step(step);
        let friction = if mu > 0.0 {
            let f = ObstacleFriction { geometry: geometry.clone(), mu, eps_v };
            Some(NodeTerm::new(f, &nodes, vec![FrictionRest::default(); n], n)?.with_step(step))
        } else {
            None
        };
        Ok(Self { barrier, friction, geometry, step: step.clone() })
    }

    /// The obstacle's geometry.
    pub fn geometry(&self) -> &ObstacleGeometry {
        &self.geometry
    }

    /// The gap (m) of every node at `q` against the obstacle at time `t` (s).
    pub fn gaps(&self, q: &[f64], t: f64) -> Vec<f64> {
        let shift = self.geometry.shift(t);
        q[..3 * self.n()].chunks_exact(3).map(|x| self.geometry.gap_and_normal([x[0], x[1], x[2]], shift).0).collect()
    }

    fn n(&self) -> usize {
        self.barrier.len()
    }

    /// The smallest node gap (m) at `q` against the obstacle at time `t` (s).
    pub fn min_gap(&self, q: &[f64], t: f64) -> f64 {
        let shift = self.geometry.shift(t);
        q[..3 * self.n()]
            .chunks_exact(3)
            .map(|x| self.geometry.gap_and_normal([x[0], x[1], x[2]], shift).0)
            .fold(f64::INFINITY, f64::min)
    }
}

impl ElasticTerm for ObstacleTerm {
    fn name(&self) -> &str {
        self.barrier.name()
    }
    fn set_name(&mut self, name: &str) {
        self.barrier.set_name(name);
    }
    fn backend(&self) -> Backend {
        self.barrier.backend()
    }
    fn set_backend(&mut self, backend: Backend) -> Result<(), EnergyError> {
        self.barrier.set_backend(backend)?;
        if let Some(f) = &mut self.friction {
            f.set_backend(backend)?;
        }
        Ok(())
    }
    fn hessian_mode(&self) -> HessianMode {
        self.barrier.hessian_mode()
    }
    fn set_hessian_mode(&mut self, mode: HessianMode) -> Result<(), EnergyError> {
        self.barrier.set_hessian_mode(mode)?;
        if let Some(f) = &mut self.friction {
            f.set_hessian_mode(mode)?;
        }
        Ok(())
    }
    fn len(&self) -> usize {
        self.n() + self.friction.as_ref().map_or(0, |f| f.len())
    }
    fn nodes_per_stencil(&self) -> usize {
        1
    }
    fn stencil_nodes(&self, k: usize) -> crate::energy::StencilNodes {
        match &self.friction {
            Some(f) if k >= self.n() => f.stencil_nodes(k - self.n()),
            _ => self.barrier.stencil_nodes(k),
        }
    }
    fn stencil_energy(&self, q: &[f64], k: usize) -> f64 {
        match &self.friction {
            Some(f) if k >= self.n() => f.stencil_energy(q, k - self.n()),
            _ => self.barrier.stencil_energy(q, k),
        }
    }
    fn energy(&self, q: &[f64]) -> f64 {
        self.barrier.energy(q) + self.friction.as_ref().map_or(0.0, |f| f.energy(q))
    }
    fn stored_energy(&self, q: &[f64]) -> f64 {
        self.barrier.energy(q)
    }
    fn add_gradient(&self, q: &[f64], grad: &mut [f64]) -> Result<f64, usize> {
        let mut e = self.barrier.add_gradient(q, grad)?;
        if let Some(f) = &self.friction {
            e += f.add_gradient(q, grad).map_err(|k| k + self.n())?;
        }
        Ok(e)
    }
    fn visit_derivatives(
        &self,
        q: &[f64],
        stencils: Range<usize>,
        projection: Projection,
        visit: &mut StencilVisitor<'_>,
    ) -> Result<(), usize> {
        let n = self.n();
        let b = stencils.start.min(n)..stencils.end.min(n);
        if !b.is_empty() {
            self.barrier.visit_derivatives(q, b, projection, visit)?;
        }
        if let Some(f) = &self.friction {
            let r = stencils.start.max(n) - n..stencils.end.max(n) - n;
            if !r.is_empty() {
                f.visit_derivatives(q, r, projection, &mut |k, e, g, h| visit(k + n, e, g, h)).map_err(|k| k + n)?;
            }
        }
        Ok(())
    }
    fn depends_on_step(&self) -> bool {
        true
    }
    /// The adaptive stiffness rule ([`super::adaptive`]) with the smallest node gap at `q`
    /// against the obstacle at the solve's time.
    fn begin_solve(&self, q: &[f64]) -> bool {
        let gap = self.min_gap(q, self.step.read().time);
        self.geometry.adaptive.begin_solve(gap, self.geometry.d_hat)
    }
    fn adaptive_stiffness(&self) -> Option<&AdaptiveStiffness> {
        Some(&self.geometry.adaptive)
    }
    /// The friction reads its lagged state from the step data on every evaluation: nothing
    /// to rebuild; the change of each node's `mu lambda` between `previous` and the new
    /// lagged state, with friction.
    fn update_lag(&self, previous: &[f64]) -> Option<f64> {
        let f = self.friction.as_ref()?;
        let st = self.step.read();
        let (g, mu) = (&self.geometry, f.stencil().mu);
        let (shift, kappa) = (g.shift(st.time), g.kappa(st.dt));
        let force = |q: &[f64], i: usize| match q.get(3 * i..3 * i + 3) {
            Some(x) => {
                let (d, _) = g.gap_and_normal([x[0], x[1], x[2]], shift);
                if d > 0.0 { mu * g.normal_force(d, kappa) } else { 0.0 }
            }
            None => 0.0,
        };
        let lagged = st.lagged();
        let pairs = (0..self.n()).map(|i| (force(previous, i), force(lagged, i)));
        Some(super::friction::lag_change(pairs))
    }
    /// The barrier's gradient at `q` while the stiffness is to be balanced ([`super::adaptive`]).
    fn balance_gradient(&self, q: &[f64], grad: &mut [f64]) -> bool {
        super::adaptive::barrier_gradient_for_balance(&self.geometry.adaptive, grad, |g| {
            self.barrier.add_gradient(q, g).is_ok()
        })
    }
    /// Every node's gap > 0 against the obstacle at time `t` (issue 22 item 4).
    fn check_start(&self, q: &[f64], t: f64) -> Result<(), EnergyError> {
        let Some((i, gap)) = self.gaps(q, t).into_iter().enumerate().find(|(_, g)| g.is_nan() || *g <= 0.0) else {
            return Ok(());
        };
        let offset = self.geometry.offset;
        Err(EnergyError::Inadmissible {
            what: format!(
                "node {i} at ({}, {}, {}) m is inside the obstacle at t = {t} s (gap {gap:e} m, offset {offset:e} m included)",
                q[3 * i],
                q[3 * i + 1],
                q[3 * i + 2]
            ),
            advice: "the sheet must start outside every obstacle: move the start's nodes out, or the obstacle (its shape, or its motion at the start time), or lower offset".into(),
        })
    }
    /// `contact_force`, `friction_force` (with friction) and `min_gap` (module docs).
    fn obstacle(&self) -> Option<super::surface::ObstacleView<'_>> {
        let g = &self.geometry;
        Some(super::surface::ObstacleView {
            shape: &g.shape,
            motion: g.motion.as_ref(),
            d_hat: g.d_hat,
            offset: g.offset,
            stiffness: g.stiffness,
            friction: self.friction.as_ref().map(|f| (f.stencil().mu, f.stencil().eps_v)),
        })
    }
    fn output_fields(&self, q: &[f64], triangles: &[[usize; 3]]) -> Vec<Field> {
        let mut fields = vec![Field::nodal_force("contact_force", minus_gradient(&self.barrier, q, self.n()))];
        if let Some(f) = &self.friction {
            fields.push(Field::nodal_force("friction_force", minus_gradient(f, q, self.n())));
        }
        let d_hat = self.geometry.d_hat;
        let gaps: Vec<f64> = self.gaps(q, self.step.read().time).into_iter().map(|d| d.min(d_hat)).collect();
        let min_gap =
            triangles.iter().map(|t| t.iter().map(|&v| gaps.get(v).copied().unwrap_or(d_hat)).fold(d_hat, f64::min));
        fields.push(Field::min_gap(min_gap.map(|d| if d.is_nan() { 0.0 } else { d }).collect()));
        fields
    }
    fn limits_steps(&self) -> bool {
        true
    }
    /// The continuous collision query: the smallest over nodes of the first fraction of
    /// `dq` at which the node's gap reaches [`SAFETY`]` min(d_0, d_hat)`.
    fn step_limit(&self, q: &[f64], dq: &[f64]) -> f64 {
        self.limit_along(q, dq, self.geometry.shift(self.step.read().time), [0.0; 3])
    }
    fn moves_in_time(&self) -> bool {
        self.geometry.motion.is_some()
    }
    /// The query on the relative motion: each node moves by its `dq` while the obstacle
    /// goes from its place at `t_from` to its place at `t_to` (straight).
    fn path_limit(&self, q: &[f64], dq: &[f64], t_from: f64, t_to: f64) -> f64 {
        let (a, b) = (self.geometry.shift(t_from), self.geometry.shift(t_to));
        self.limit_along(q, dq, a, [b[0] - a[0], b[1] - a[1], b[2] - a[2]])
    }
    /// Every node within `d_hat` plus the obstacle's displacement `D` of it (at `t_from`)
    /// is carried by the normal part `(n . D)^+ n` of `D` (`n` its outward normal there):
    /// its gap to the moved obstacle is then about what it was.
    fn push_guess(&self, q: &[f64], t_from: f64, t_to: f64, dq: &mut [f64]) {
        let g = &self.geometry;
        let (a, b) = (g.shift(t_from), g.shift(t_to));
        let delta = Vector3::new(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
        let reach = g.d_hat + delta.norm();
        if delta.norm() == 0.0 {
            return;
        }
        for (i, x) in q[..3 * self.n()].chunks_exact(3).enumerate() {
            let (gap, n) = g.gap_and_normal([x[0], x[1], x[2]], a);
            let along = Vector3::from(n).dot(&delta);
            if gap < reach && along > 0.0 {
                for c in 0..3 {
                    dq[3 * i + c] += along * n[c];
                }
            }
        }
    }
}

impl ObstacleTerm {
    /// The largest fraction of `dq` (m) from `q` keeping every node's gap above
    /// [`SAFETY`]` min(d_0, d_hat)` while the obstacle goes from `shift` (m) to
    /// `shift + obstacle_dx` (m).
    fn limit_along(&self, q: &[f64], dq: &[f64], shift: [f64; 3], obstacle_dx: [f64; 3]) -> f64 {
        let g = &self.geometry;
        let mut s = 1.0f64;
        let np = 3 * self.n(); // node coordinates only: other DOF groups are not positions
        for (x, dx) in q[..np].chunks_exact(3).zip(dq[..np].chunks_exact(3)) {
            let x = [x[0] - shift[0], x[1] - shift[1], x[2] - shift[2]];
            let d0 = g.shape.distance::<f64>(&Vector3::from(x)) - g.offset;
            if d0.is_nan() || d0 <= 0.0 {
                continue; // not admissible already: the energy says so
            }
            let level = g.offset + SAFETY * d0.min(g.d_hat);
            let rel = [dx[0] - obstacle_dx[0], dx[1] - obstacle_dx[1], dx[2] - obstacle_dx[2]];
            s = s.min(g.shape.time_to_level(x, rel, level));
        }
        // A node already at its level cannot move closer at all: keep a tiny step.
        s.max(1e-12)
    }
}

#[cfg(all(test, feature = "testing"))]
mod tests {
    use super::*;
    use crate::testing::proptest::prelude::*;

    const D_HAT: f64 = 1e-3;

    fn geometry(shape: HalfSpace) -> ObstacleGeometry {
        ObstacleGeometry {
            shape,
            motion: None,
            offset: 2e-4,
            d_hat: D_HAT,
            stiffness: Stiffness::Fixed(1.0),
            adaptive: Default::default(),
        }
    }
    fn half_space() -> ObstacleBarrier {
        ObstacleBarrier(geometry(HalfSpace { point: [0.0, 0.0, 0.01], normal: [0.6, 0.0, 0.8] }))
    }
    /// A node at a gap in [0.05, 0.95] d_hat (the barrier active) from the plane: chosen by a
    /// surface point (through the obstacle's shift) and the normal there.
    fn cases(b: ObstacleBarrier) -> impl Strategy<Value = (SVector<f64, 3>, ObstacleRest)> {
        (
            prop::array::uniform3(-8e-3..8e-3f64),
            0.05..0.95f64,
            prop::array::uniform3(-1e-2..1e-2f64),
            crate::testing::log_uniform(1e-2, 1e4),
        )
            .prop_map(move |(p, frac, shift, kappa)| {
                let g = &b.0;
                // Project p onto the surface: walk along the normal to the gap wanted.
                let (sd, n) = g.shape.distance_and_normal(p);
                let target = g.offset + frac * D_HAT;
                let mut x = Vector3::from(p) + Vector3::from(n) * (target - sd);
                for _ in 0..20 {
                    let (sd, n) = g.shape.distance_and_normal([x.x, x.y, x.z]);
                    x += Vector3::from(n) * (target - sd);
                }
                (SVector::from([x.x + shift[0], x.y + shift[1], x.z + shift[2]]), ObstacleRest { shift, kappa })
            })
    }

    // The barrier varies on the scale of the gap (>= 5e-5 m): finite differences need a
    // step well below it.
    crate::stencil_property_tests!(
        half_space_props,
        half_space(),
        3,
        cases(half_space()),
        fd_step = 1e-6,
        tol_fd = 1e-5
    );

    /// The output fields of a term with friction: node 0 and 1 at gap 5e-4 m (d_hat 1e-3,
    /// kappa 1 N/m) sliding at 1 m/s along x (1000 eps_v: Coulomb), node 2 far above:
    /// `contact_force` = -kappa b'(d) along the normal on nodes 0 and 1, 0 on node 2;
    /// `friction_force` = -mu lambda along x; `min_gap` of the triangle = 5e-4 m, exactly.
    #[test]
    fn output_fields_show_contact_friction_and_gaps() {
        let g = geometry(HalfSpace { point: [0.0; 3], normal: [0.0, 0.0, 1.0] });
        let z = 2e-4 + 5e-4;
        let q = [0.0, 0.0, z, 0.01, 0.0, z, 0.0, 0.01, 0.5];
        let alpha = 100.0;
        let mut origin = q.to_vec();
        origin[0] -= 1.0 / alpha;
        origin[3] -= 1.0 / alpha;
        let data = StepData { dt: 0.01, alpha, velocity_origin: origin, start: q.to_vec(), ..StepData::default() };
        let term = ObstacleTerm::new(g.clone(), 0.5, 1e-3, 3, &StepHandle::new(data)).unwrap();
        let fields = term.output_fields(&q, &[[0, 1, 2]]);
        let names: Vec<&str> = fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["contact_force", "friction_force", "min_gap"]);
        let lambda = g.normal_force(5e-4, 1.0);
        assert!(lambda > 0.0);
        let (fc, ff) = (&fields[0].values, &fields[1].values);
        for n in 0..2 {
            assert!((fc[3 * n + 2] / lambda - 1.0).abs() < 1e-9, "{fc:?}");
            assert!((ff[3 * n] / (-0.5 * lambda) - 1.0).abs() < 1e-9, "{ff:?}");
            assert!(fc[3 * n].abs() + fc[3 * n + 1].abs() + ff[3 * n + 1].abs() + ff[3 * n + 2].abs() < 1e-12 * lambda);
        }
        assert!(fc[6..].iter().chain(&ff[6..]).all(|&v| v == 0.0));
        assert!((fields[2].values[0] - 5e-4).abs() < 1e-15, "{:?}", fields[2].values);
    }

    /// The query over a term: no node's gap falls below 0.2 min(d0, d_hat) at the limited
    /// update, and a node already near the surface limits a large step.
    #[test]
    fn step_limit_keeps_the_gap() {
        let g = geometry(HalfSpace { point: [0.0; 3], normal: [0.0, 0.0, 1.0] });
        let term = ObstacleTerm::new(g, 0.0, 1e-3, 2, &StepHandle::default()).unwrap();
        let q = [0.0, 0.0, 0.5, 0.0, 0.0, 2e-4 + 5e-4];
        let dq = [0.0, 0.0, -0.1, 1.0, 0.0, -1e-3];
        let s = term.step_limit(&q, &dq);
        // Node 1: gap 5e-4 < d_hat, level 1e-4: t = 4e-4 / 1e-3.
        assert!((s - 0.4).abs() < 1e-12, "{s}");
        let after: Vec<f64> = q.iter().zip(&dq).map(|(x, d)| x + s * d).collect();
        assert!((term.gaps(&after, 0.0)[1] - 1e-4).abs() < 1e-15);
    }
}
