//! Pressure: a uniform pressure `p(t) = p s(t)` (Pa) on the mesh's surface (kind
//! `pressure`, N = 9, one stencil per triangle), in one of two forms (`form`):
//!
//! - `volume`: the potential `E = -p(t) V(x)`, exact and conservative on a closed surface
//!   and on an open one whose boundary nodes are all held (fixed or moved);
//! - `follower`: the follower load `p(t) A n` of every face, shared equally by its three
//!   nodes, with `A n = (x1 - x0) x (x2 - x0) / 2` lagged at the start of the solve; valid on
//!   every surface;
//! - `auto` (default): `volume` on a closed surface or an open one whose boundary is held,
//!   else `follower`. `volume` on an open surface with a free boundary node is refused (the
//!   error names the free boundary nodes).
//!
//! Positive `p` pushes along the triangles' normals `(x1 - x0) x (x2 - x0)` (counter-clockwise
//! node order).
//!
//! # Volume form
//!
//! `V = sum over triangles of x0 . (x1 x x2) / 6` (m^3) is the signed volume of the cones
//! from the origin to the triangles; the stencil of a triangle is `-p x0 . (x1 x x2) / 6`
//! (J), exact (a cubic in the coordinates) and conservative.
//!
//! **Closed surface** (no boundary edge in the topology): `V` is the enclosed volume,
//! independent of the origin, and `E = -p V` is the exact potential of the pressure load.
//! Its gradient at node `i` is the follower load `-dE/dx_i = p sum_t A_t n_t / 3` over the
//! triangles `t` around the node (at the current positions): the pressure on each face,
//! shared equally by its three nodes. The total pressure force and torque vanish identically
//! (`V` is invariant under rigid motions). The build refuses a closed surface whose rest
//! volume is negative (triangles oriented inward: positive `p` would deflate it).
//!
//! **Open surface**: the gradient of one triangle's term is `-p (x1 x x2, x2 x x0, x0 x x1) /
//! 6`, and `x1 x x2 = (x1 - x0) x (x2 - x0) + x0 x (x2 - x1)`: node 0 gets `p A n / 3` plus
//! `p x0 x (x2 - x1) / 6`. Summed over the fan of triangles around a node `i` the extra parts
//! `x_i x (x_next - x_prev) / 6` telescope to zero when the fan is closed (an interior node),
//! so **every interior node receives exactly the follower load** `p sum_t A_t n_t / 3`; a
//! boundary node receives in addition `p x_i x (x_last - x_first) / 6` (the first and last
//! fan neighbours, both on the boundary), which depends on the origin. The form is therefore
//! exact (follower load, conservative, symmetric Hessian) when the boundary nodes are held
//! (a clamped membrane inflated from one side, the bulge test: the extra only enters their
//! reactions), and wrong at free boundary nodes, where `auto` takes the follower form.
//!
//! Newton: the Hessian `-p d2V/dx2` is symmetric (exact second derivatives of a potential)
//! but indefinite, and an unstressed membrane under pressure has an indefinite total Hessian
//! (a sphere inflated from rest: the first iteration falls back to the projected Hessian,
//! `newton.indefinite`); once the membrane is in tension Newton converges quadratically.
//!
//! # Follower form
//!
//! The follower load of an open surface with free edges is not the gradient of any
//! potential (its Jacobian is not symmetric at the boundary), and the solvers here minimize
//! a merit with symmetric Cholesky factorizations. As `drag` does with its normals, the form
//! lags the face vector `A n` at the positions the solve starts from
//! ([`StepData::start`]): within a solve the face load `F = p(t) A n` is a dead load, the
//! gradient of the linear potential `-F/3 . sum_a (x_a - x_a^start)` of the step, so Newton's
//! merit and line search stay exact (zero Hessian; the Jacobian of the stencil is the dual
//! numbers' one of that potential). The load follows the surface from step to step (first
//! order in the face rotation per step: a sheet that turns by `theta` in a step sees its
//! load off by `theta` in direction). It depends on position differences only: exactly
//! translation invariant, and a free flat sheet of density `rho` and thickness `h` (lumped
//! mass `rho h A / 3` per face and node) accelerates uniformly at `p(t) / (rho h)`. Its
//! energy is not a stored one (left out of `energy.csv` and the VTU energy densities, like
//! the dissipation potentials): a follower load has no potential. A static solve takes the
//! normals of the positions the solve starts from (a dead load normal to the starting shape;
//! for a follower equilibrium at large rotation, step in time with damping).
//!
//! # Time dependence
//!
//! `s(t)` is a [`Profile`] read at the solve's [`StepData::time`] (a static solve: at
//! `static.time`), and scaled by the solve's [`StepData::load_factor`] (a static solve's
//! load steps ramp the pressure with the other loads; 1 in a dynamic step); the potential of
//! each solve is `-lambda p s(t) V` (volume form), so Newton's merit and line search stay
//! exact in each step.
//!
//! Scene: `{ kind = "pressure", pressure = 2000.0 }`, with `form = "follower"` or
//! `profile = { kind = "ramp", end = 0.5 }`. The volume form is not translation invariant
//! per stencil (only the closed sum is): the AD backend differentiates all nine
//! coordinates.
//!
//! This file and one line in [`crate::energy::Registry::builtin`] ([`crate::kinds`]) are the whole term.

use super::registry::{TermContext, TermKind};
use super::{ElasticTerm, EnergyError, Stencil, StepData, TriangleTerm};
use crate::diff::real::{Real, node};
use crate::profile::Profile;
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// The pressure potential of one triangle, `-p s(t) x0 . (x1 x x2) / 6`.
#[derive(Clone, Debug, PartialEq)]
pub struct Pressure {
    /// `p` (Pa): the pressure at profile value 1.
    pub pressure: f64,
    /// `s(t)`, read at the solve's time.
    pub profile: Profile,
}

/// Rest data of one triangle: the pressure in force in the solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PressureRest {
    /// The pressure `p s(t)` (Pa) of the solve (stored: `p s(0)`).
    pub pressure: f64,
}

/// `x0 . (x1 x x2) / 6` (m^3): the signed volume of the cone from the origin to the
/// triangle `x` (m).
#[inline(always)]
pub fn cone_volume<T: Real>(x: &SVector<T, 9>) -> T {
    node(x, 0).dot(&node(x, 1).cross(&node(x, 2))) * (1.0 / 6.0)
}

/// The signed volume (m^3) enclosed by the triangles `triangles` at positions `q` (m, 3 per
/// node): the sum of their [`cone_volume`]s (the enclosed volume of a closed, outward
/// oriented surface).
pub fn enclosed_volume(q: &[f64], triangles: &[[usize; 3]]) -> f64 {
    triangles.iter().map(|t| cone_volume(&SVector::<f64, 9>::from_fn(|i, _| q[3 * t[i / 3] + i % 3]))).sum()
}

impl Stencil<9> for Pressure {
    type Rest = PressureRest;
    const STEP_DEPENDENT: bool = true;

    fn name(&self) -> &'static str {
        "pressure"
    }

    /// The pressure at the solve's time: `lambda p s(t)` (`lambda`: a static solve's load
    /// factor, 1 in a dynamic step).
    #[inline(always)]
    fn rest_in_step(&self, _rest: &PressureRest, _nodes: &[usize], step: &StepData) -> PressureRest {
        PressureRest { pressure: self.pressure * self.profile.value(step.time) * step.load_factor }
    }

    /// `-p s(t) x0 . (x1 x x2) / 6` (J).
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 9>, rest: &PressureRest) -> T {
        cone_volume(x) * (-rest.pressure)
    }
}

/// The follower load of one triangle: `p s(t) A n` with `A n` lagged at the solve's start
/// positions, a third on each node (module docs, *Follower form*).
#[derive(Clone, Debug, PartialEq)]
pub struct PressureFollower {
    /// `p` (Pa): the pressure at profile value 1.
    pub pressure: f64,
    /// `s(t)`, read at the solve's time.
    pub profile: Profile,
}

/// Rest data of one triangle's follower load in a solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FollowerRest {
    /// The force on each of the three nodes (N): `lambda p s(t) A n / 3` at the start
    /// positions (stored: zero, replaced in every solve).
    pub force: [f64; 3],
    /// The sum of the three nodes' start positions (m), where the potential is zero.
    pub start_sum: [f64; 3],
}

/// `(x1 - x0) x (x2 - x0) / 2` (m^2): the area vector `A n` of the triangle `x0, x1, x2` (m).
pub fn area_vector(x: [[f64; 3]; 3]) -> [f64; 3] {
    let [a, b, c] = x.map(nalgebra::Vector3::from);
    let an = (b - a).cross(&(c - a)) * 0.5;
    [an.x, an.y, an.z]
}

impl Stencil<9> for PressureFollower {
    type Rest = FollowerRest;
    const STEP_DEPENDENT: bool = true;
    /// Not a stored energy: a follower load has no potential (the flag keeps the step's
    /// potential out of the energy outputs, as for the dissipation potentials).
    const DISSIPATIVE: bool = true;

    fn name(&self) -> &'static str {
        "pressure"
    }

    /// The face force at the start positions of the solve, `lambda p s(t) A n / 3` per node.
    #[inline(always)]
    fn rest_in_step(&self, _rest: &FollowerRest, nodes: &[usize], step: &StepData) -> FollowerRest {
        let x = [0, 1, 2].map(|a| step.start_of(nodes[a]));
        let p = self.pressure * self.profile.value(step.time) * step.load_factor;
        let an = area_vector(x);
        let force = an.map(|c| c * p / 3.0);
        let start_sum = [0, 1, 2].map(|c| x[0][c] + x[1][c] + x[2][c]);
        if force.iter().chain(&start_sum).all(|v| v.is_finite()) {
            FollowerRest { force, start_sum }
        } else {
            FollowerRest::default()
        }
    }

    /// `-F/3 . sum_a (x_a - x_a^start)` (J), `F/3` = [`FollowerRest::force`].
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 9>, rest: &FollowerRest) -> T {
        let work = |c: usize| (x[c] + x[3 + c] + x[6 + c] - rest.start_sum[c]) * rest.force[c];
        -(work(0) + work(1) + work(2))
    }
}

/// Which form of the pressure load (scene key `form`; module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PressureForm {
    /// `volume` on a closed surface or an open one whose boundary nodes are all held (fixed
    /// or moved), else `follower` (default).
    #[default]
    Auto,
    /// The potential `-p V` (closed surfaces and held boundaries only).
    Volume,
    /// The face loads `p A n`, lagged at the solve's start positions.
    Follower,
}

/// `{ kind = "pressure", pressure = .., profile = { .. }, form = ".." }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressureParams {
    /// The pressure `p` (Pa), finite (required); positive pushes along the triangles'
    /// normals (outward on an outward-oriented closed surface: inflation).
    pub pressure: f64,
    /// Its time profile `s(t)` (default constant 1).
    #[serde(default)]
    pub profile: Profile,
    /// `auto` (default), `volume` or `follower` ([`PressureForm`]).
    #[serde(default)]
    pub form: PressureForm,
}

impl TermKind for Pressure {
    const KIND: &'static str = "pressure";
    const SUMMARY: &'static str = "uniform pressure p s(t) on the faces: pressure = p (Pa), profile = s(t) (default 1), \
         form = auto (default: volume on a closed surface or a held boundary, else follower), volume (E = -p s V, \
         V = sum x0.(x1 x x2)/6) or follower (p s A n per face, lagged at the solve's start)";
    type Params = PressureParams;

    fn build(p: &PressureParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        if !p.pressure.is_finite() {
            return Err(EnergyError::InvalidParameter {
                what: "pressure (Pa)".into(),
                value: p.pressure,
                expected: "a finite number".into(),
            });
        }
        p.profile.validate().map_err(|message| EnergyError::Params {
            kind: Self::KIND.into(),
            field: Some("profile".into()),
            message: format!("profile: {message}"),
        })?;
        let closed = ctx.topology.boundary_edges().next().is_none();
        let n = ctx.mesh.n_nodes();
        let on_boundary = ctx.topology.boundary_nodes(n);
        let free_boundary: Vec<usize> =
            (0..n).filter(|&i| on_boundary[i] && !ctx.held.get(i).copied().unwrap_or(false)).collect();
        let volume = match p.form {
            PressureForm::Auto => closed || free_boundary.is_empty(),
            PressureForm::Volume if !closed && !free_boundary.is_empty() => {
                let shown: Vec<String> = free_boundary.iter().take(10).map(|i| i.to_string()).collect();
                let more = if free_boundary.len() > 10 { ", ..." } else { "" };
                return Err(EnergyError::Params {
                    kind: Self::KIND.into(),
                    field: Some("form".into()),
                    message: format!(
                        "form = \"volume\" on an open surface needs every boundary node fixed or moved, but {} are \
                         free (nodes {}{more}): the volume potential is origin-dependent there; use form = \
                         \"follower\" or \"auto\", or fix the boundary",
                        free_boundary.len(),
                        shown.join(", ")
                    ),
                });
            }
            PressureForm::Volume => true,
            PressureForm::Follower => false,
        };
        if !volume {
            let stencil = PressureFollower { pressure: p.pressure, profile: p.profile.clone() };
            let rest = vec![FollowerRest::default(); ctx.mesh.triangles.len()];
            return Ok(Box::new(TriangleTerm::new(stencil, &ctx.mesh.triangles, rest, n)?.with_step(ctx.step)));
        }
        if closed {
            let v = enclosed_volume(&ctx.mesh.dofs(), &ctx.mesh.triangles);
            if v <= 0.0 {
                return Err(EnergyError::InvalidParameter {
                    what: "pressure: enclosed volume of the closed rest surface (m^3)".into(),
                    value: v,
                    expected: "a positive volume: triangles counter-clockwise seen from outside".into(),
                });
            }
        }
        let stencil = Pressure { pressure: p.pressure, profile: p.profile.clone() };
        let rest = vec![PressureRest { pressure: p.pressure * p.profile.value(0.0) }; ctx.mesh.triangles.len()];
        Ok(Box::new(TriangleTerm::new(stencil, &ctx.mesh.triangles, rest, n)?.with_step(ctx.step)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::TermSpec;
    use crate::mesh::generate;
    use crate::model::Model;
    use nalgebra::Vector3;

    fn pressure_model(mesh: crate::mesh::TriMesh, p: f64) -> Model {
        Model::builder_without_material(mesh).term(TermSpec::new("pressure").param("pressure", p)).build().unwrap()
    }

    fn gradient(model: &Model, q: &[f64]) -> Vec<f64> {
        let mut g = vec![0.0; q.len()];
        model.terms()[0].add_gradient(q, &mut g).unwrap();
        g
    }

    /// Closed-surface volume: the icosphere's enclosed volume (each node on the sphere of
    /// radius R) converges to 4/3 pi R^3 from below at second order in the edge length:
    /// the error ratio between successive subdivisions tends to 4 (measured 3.12, 3.74, 3.93,
    /// 3.98 from 0 to 4 subdivisions), and at 4 subdivisions (5120 triangles) the error is
    /// 2.16e-3 relative.
    #[test]
    fn icosphere_volume_converges_to_the_sphere_at_second_order() {
        let r = 0.1;
        let exact = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let errs: Vec<f64> = (0..5)
            .map(|n| {
                let m = generate::icosphere(r, n).unwrap();
                1.0 - enclosed_volume(&m.dofs(), &m.triangles) / exact
            })
            .collect();
        assert!(errs.iter().all(|&e| e > 0.0), "{errs:?}");
        for w in errs.windows(2).skip(2) {
            assert!((w[0] / w[1] - 4.0).abs() < 0.1, "ratio {} ({errs:?})", w[0] / w[1]);
        }
        assert!(errs[4] < 2.5e-3, "{errs:?}");
        // The icosahedron itself: V = (5/12)(3 + sqrt 5) a^3 with edge a = R / sin(2 pi / 5).
        let a = r / (2.0 * std::f64::consts::PI / 5.0).sin();
        let v20 = 5.0 / 12.0 * (3.0 + 5f64.sqrt()) * a * a * a;
        assert!((1.0 - errs[0]) * exact / v20 - 1.0 < 1e-14 && (1.0 - errs[0]) * exact / v20 - 1.0 > -1e-14);
    }

    /// On a closed surface, however deformed, the pressure forces sum to zero and have no
    /// net torque (to round-off: 1e-14 of p x area), and their work on a uniform dilation
    /// is p dV: -grad E . x = 3 p V (Euler's theorem for the cubic V).
    #[test]
    fn total_pressure_force_and_torque_on_a_closed_surface_vanish() {
        let p = 1234.5;
        let mesh = generate::icosphere(0.05, 2).unwrap();
        let model = pressure_model(mesh, p);
        let mut s = 7u64;
        let mut rand = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        // Every node moved by up to 1 cm (20 % of R), then the whole translated off the origin.
        let q: Vec<f64> = model
            .initial_positions()
            .iter()
            .enumerate()
            .map(|(d, x)| x + 0.02 * rand() + [0.3, -0.2, 0.1][d % 3])
            .collect();
        let g = gradient(&model, &q);
        let (mut f, mut tq) = (Vector3::zeros(), Vector3::zeros());
        for i in 0..model.n_nodes() {
            let fi = -Vector3::new(g[3 * i], g[3 * i + 1], g[3 * i + 2]);
            f += fi;
            tq += Vector3::new(q[3 * i], q[3 * i + 1], q[3 * i + 2]).cross(&fi);
        }
        let scale: f64 = g.iter().map(|x| x.abs()).sum();
        assert!(f.norm() < 1e-14 * scale && tq.norm() < 1e-14 * scale * 0.4, "force {f}, torque {tq}, scale {scale} N");
        let v = enclosed_volume(&q, &model.mesh().triangles);
        let work: f64 = -g.iter().zip(&q).map(|(g, x)| g * x).sum::<f64>();
        assert!((work / (3.0 * p * v) - 1.0).abs() < 1e-12, "{work} vs {}", 3.0 * p * v);
        // The energy is -p V, whatever the translation.
        assert!((model.terms()[0].energy(&q) / (-p * v) - 1.0).abs() < 1e-13);
    }

    /// Open surface, volume form (the boundary held: `auto` takes it): at every interior
    /// node the force is the follower load p sum A n / 3 of the surrounding faces (to 1e-12
    /// of it), whatever the origin (the surface translated by 1 m changes nothing there);
    /// boundary nodes get the origin-dependent extra.
    #[test]
    fn interior_nodes_of_an_open_surface_receive_the_follower_load() {
        let p = 500.0;
        let flat = generate::rectangle(6, 5, 0.05, 0.04, generate::Diagonal::Alternating).unwrap();
        let mesh = generate::bend_onto_sphere(&flat, 0.08, [0.02, 0.02]).unwrap();
        let topo = crate::mesh::Topology::new(&mesh).unwrap();
        let boundary = topo.boundary_nodes(mesh.n_nodes());
        let held: Vec<usize> = (0..mesh.n_nodes()).filter(|&i| boundary[i]).collect();
        let model = Model::builder_without_material(mesh.clone())
            .term(TermSpec::new("pressure").param("pressure", p))
            .fix_nodes(held)
            .build()
            .unwrap();
        assert!(!model.terms()[0].is_dissipative(), "the volume form");
        for shift in [0.0, 1.0] {
            let q: Vec<f64> = mesh.dofs().iter().map(|x| x + shift).collect();
            let g = gradient(&model, &q);
            let mut follower = vec![Vector3::zeros(); mesh.n_nodes()];
            for t in &mesh.triangles {
                let x = |a: usize| Vector3::new(q[3 * t[a]], q[3 * t[a] + 1], q[3 * t[a] + 2]);
                let an = (x(1) - x(0)).cross(&(x(2) - x(0))) * 0.5;
                for &i in t {
                    follower[i] += an * (p / 3.0);
                }
            }
            let mut checked = 0;
            for i in (0..mesh.n_nodes()).filter(|&i| !boundary[i]) {
                let f = -Vector3::new(g[3 * i], g[3 * i + 1], g[3 * i + 2]);
                assert!((f - follower[i]).norm() < 1e-12 * follower[i].norm(), "node {i}: {f} vs {}", follower[i]);
                checked += 1;
            }
            assert_eq!(checked, 12);
        }
    }

    /// The form `auto` takes: follower on an open surface with a free boundary node (and
    /// `volume` is refused there, naming the free nodes), volume on a closed one; the
    /// follower force is p A n / 3 per face and node at the solve's start positions, the same
    /// when the surface is translated (1e-12 of it), and zero at the start itself.
    #[test]
    fn the_follower_form_on_a_free_open_surface() {
        let p = 500.0;
        let flat = generate::rectangle(6, 5, 0.05, 0.04, generate::Diagonal::Alternating).unwrap();
        let mesh = generate::bend_onto_sphere(&flat, 0.08, [0.02, 0.02]).unwrap();
        let model = pressure_model(mesh.clone(), p);
        assert!(model.terms()[0].is_dissipative(), "the follower form: no stored energy");
        for shift in [0.0, 1.0] {
            let q: Vec<f64> = mesh.dofs().iter().map(|x| x + shift).collect();
            model.step_data().update(|s| s.start.clone_from(&q));
            let mut follower = vec![Vector3::zeros(); mesh.n_nodes()];
            for t in &mesh.triangles {
                let x = |a: usize| Vector3::new(q[3 * t[a]], q[3 * t[a] + 1], q[3 * t[a] + 2]);
                let an = (x(1) - x(0)).cross(&(x(2) - x(0))) * 0.5;
                for &i in t {
                    follower[i] += an * (p / 3.0);
                }
            }
            // Anywhere within the solve (here 1 mm off the start) the force is the start's.
            let moved: Vec<f64> = q.iter().enumerate().map(|(d, x)| x + 1e-3 * ((d % 7) as f64 - 3.0)).collect();
            let g = gradient(&model, &moved);
            for i in 0..mesh.n_nodes() {
                let f = -Vector3::new(g[3 * i], g[3 * i + 1], g[3 * i + 2]);
                assert!((f - follower[i]).norm() < 1e-12 * follower[i].norm(), "node {i}: {f} vs {}", follower[i]);
            }
            assert!(model.terms()[0].energy(&q).abs() < 1e-18);
        }
        let e = Model::builder_without_material(mesh)
            .term(TermSpec::new("pressure").param("pressure", p).param("form", "volume"))
            .build()
            .unwrap_err();
        assert_eq!(e.key(), "terms.0.form");
        assert!(e.to_string().contains("but 18 are free (nodes 0, 1, 2, 3, 4, 5, 6, 11, 12, 17, ...)"), "{e}");
        let closed = pressure_model(generate::icosphere(0.1, 1).unwrap(), p);
        assert!(!closed.terms()[0].is_dissipative(), "the volume form on a closed surface");
    }

    #[test]
    fn the_profile_scales_the_pressure_at_the_solve_time_and_bad_input_is_located() {
        let mesh = generate::icosphere(0.1, 1).unwrap();
        let v = enclosed_volume(&mesh.dofs(), &mesh.triangles);
        let ramp = toml::Value::Table(toml::toml! { kind = "ramp"
        end = 2.0 });
        let model = Model::builder_without_material(mesh.clone())
            .term(TermSpec::new("pressure").param("pressure", 100.0).param("profile", ramp))
            .build()
            .unwrap();
        let q = model.initial_positions().to_vec();
        model.step_data().update(|s| s.time = 0.5);
        assert!((model.terms()[0].energy(&q) / (-25.0 * v) - 1.0).abs() < 1e-14);
        // Inward-oriented closed surface: refused.
        let mut inward = mesh.clone();
        inward.triangles.iter_mut().for_each(|t| t.swap(1, 2));
        let e = Model::builder_without_material(inward)
            .term(TermSpec::new("pressure").param("pressure", 1.0))
            .build()
            .unwrap_err();
        assert!(e.to_string().contains("enclosed volume of the closed rest surface (m^3) = -"), "{e}");
        let bad = toml::Value::Table(toml::toml! { kind = "ramp"
        start = 1.0
        end = 1.0 });
        let e = Model::builder_without_material(mesh.clone())
            .term(TermSpec::new("pressure").param("pressure", 1.0).param("profile", bad))
            .build()
            .unwrap_err();
        assert!(e.to_string().contains("profile: end = 1 is invalid"), "{e}");
        let e = Model::builder_without_material(mesh)
            .term(TermSpec::new("pressure").param("pressure", f64::NAN))
            .build()
            .unwrap_err();
        assert!(e.to_string().contains("pressure (Pa) = NaN is invalid"), "{e}");
    }
}

#[cfg(all(test, feature = "testing"))]
mod property_tests {
    use super::*;
    use crate::testing::proptest::prelude::*;

    /// Random well-shaped triangles of size 1 cm up to 5 cm from the origin, p in
    /// [-1e5, 1e5] Pa. Not translation invariant: AD against num-dual and finite differences
    /// and Hessian symmetry apply; rigid-motion properties are skipped.
    fn cases() -> impl Strategy<Value = (SVector<f64, 9>, PressureRest)> {
        (crate::testing::triangle_coords(1e-2), prop::array::uniform3(-5e-2..5e-2f64), -1e5..1e5f64)
            .prop_map(|(x, o, pressure)| (SVector::from_fn(|i, _| x[i] + o[i % 3]), PressureRest { pressure }))
    }

    crate::stencil_property_tests!(pressure_props, Pressure { pressure: 1.0, profile: Profile::ONE }, 9, cases());

    /// The follower form's step potential: a triangle within 5 cm of the origin, node forces
    /// of up to 1 N per component, the start positions' sum within 15 cm (a linear potential
    /// with a fixed direction: no rest state, no rigid-motion symmetry).
    fn follower_cases() -> impl Strategy<Value = (SVector<f64, 9>, FollowerRest)> {
        (
            prop::array::uniform9(-5e-2..5e-2f64),
            prop::array::uniform3(-1.0..1.0f64),
            prop::array::uniform3(-0.15..0.15f64),
        )
            .prop_map(|(x, force, start_sum)| (SVector::from(x), FollowerRest { force, start_sum }))
    }

    crate::stencil_property_tests!(
        follower_props,
        PressureFollower { pressure: 1.0, profile: Profile::ONE },
        9,
        follower_cases()
    );
}
