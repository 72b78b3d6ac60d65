//! Pressure: a uniform pressure `p(t) = p s(t)` (Pa) on the mesh's surface, through the
//! potential `E = -p(t) V(x)` (kind `pressure`, N = 9, one stencil per triangle).
//!
//! `V = sum over triangles of x0 . (x1 x x2) / 6` (m^3) is the signed volume of the cones
//! from the origin to the triangles; the stencil of a triangle is `-p x0 . (x1 x x2) / 6`
//! (J), exact (a cubic in the coordinates) and conservative. Positive `p` pushes along the
//! triangles' normals `(x1 - x0) x (x2 - x0)` (counter-clockwise node order).
//!
//! **Closed surface** (no boundary edge in the topology): `V` is the enclosed volume,
//! independent of the origin, and `E = -p V` is the exact potential of the pressure load.
//! Its gradient at node `i` is the follower load `-dE/dx_i = p sum_t A_t n_t / 3` over the
//! triangles `t` around the node (`A_t n_t = (x1 - x0) x (x2 - x0) / 2` at the current
//! positions): the pressure on each face, shared equally by its three nodes. The total
//! pressure force and torque vanish identically (`V` is invariant under rigid motions). The
//! build refuses a closed surface whose rest volume is negative (triangles oriented inward:
//! positive `p` would deflate it).
//!
//! **Open surface**: the same stencils (the volume-potential form; chosen over a
//! non-conservative follower load, which Newton could only treat with a non-symmetric
//! Jacobian that the symmetric solvers here do not take). The gradient of one triangle's
//! term is `-p (x1 x x2, x2 x x0, x0 x x1) / 6`, and `x1 x x2 = (x1 - x0) x (x2 - x0) + x0 x
//! (x2 - x1)`: node 0 gets `p A n / 3` plus `p x0 x (x2 - x1) / 6`. Summed over the fan of triangles around a node `i` the extra parts
//! `x_i x (x_next - x_prev) / 6` telescope to zero when the fan is closed (an interior
//! node), so **every interior node receives exactly the follower load** `p sum_t A_t n_t /
//! 3`; a boundary node receives in addition `p x_i x (x_last - x_first) / 6` (the first and
//! last fan neighbours, both on the boundary), which depends on the origin. The term is
//! therefore exact (follower load, conservative, symmetric Hessian) when the boundary nodes
//! are fixed (a clamped membrane inflated from one side, the bulge test), and wrong at free
//! boundary nodes; close the surface (or fix its boundary) to use it.
//!
//! Newton: the Hessian `-p d2V/dx2` is symmetric (exact second derivatives of a potential)
//! but indefinite, and an unstressed membrane under pressure has an indefinite total Hessian
//! (a sphere inflated from rest: the first iteration falls back to the projected Hessian,
//! `newton.indefinite`); once the membrane is in tension Newton converges quadratically.
//!
//! Time dependence: `s(t)` is a [`Profile`] read at the solve's [`StepData::time`] (static
//! solves: `t = 0`); the potential of each solve is `-p s(t) V`, so Newton's merit and line
//! search stay exact in each step. The static solver's load stepping scales the external
//! loads only, not this term: a static solve applies `p s(0)` at once.
//!
//! Scene: `{ kind = "pressure", pressure = 2000.0 }` or with
//! `profile = { kind = "ramp", end = 0.5 }`. Not translation invariant per stencil (only the
//! closed sum is): the AD backend differentiates all nine coordinates.
//!
//! This file and one line in [`super::Registry::builtin`] are the whole term.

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

    /// The pressure at the solve's time: `p s(t)`.
    #[inline(always)]
    fn rest_in_step(&self, _rest: &PressureRest, _nodes: &[usize], step: &StepData) -> PressureRest {
        PressureRest { pressure: self.pressure * self.profile.value(step.time) }
    }

    /// `-p s(t) x0 . (x1 x x2) / 6` (J).
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 9>, rest: &PressureRest) -> T {
        cone_volume(x) * (-rest.pressure)
    }
}

/// `{ kind = "pressure", pressure = .., profile = { .. } }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressureParams {
    /// The pressure `p` (Pa), finite (required); positive pushes along the triangles'
    /// normals (outward on an outward-oriented closed surface: inflation).
    pub pressure: f64,
    /// Its time profile `s(t)` (default constant 1).
    #[serde(default)]
    pub profile: Profile,
}

impl TermKind for Pressure {
    const KIND: &'static str = "pressure";
    const SUMMARY: &'static str = "uniform pressure E = -p s(t) V, V = sum x0.(x1 x x2)/6 (exact on a closed surface; \
         follower load at interior nodes of an open one); pressure = p (Pa), profile = s(t) (default 1)";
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
        Ok(Box::new(TriangleTerm::new(stencil, &ctx.mesh.triangles, rest, ctx.mesh.n_nodes())?.with_step(ctx.step)))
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

    /// Open surface: at every interior node the force is the follower load p sum A n / 3 of
    /// the surrounding faces (to 1e-12 of it), whatever the origin (the surface translated by
    /// 1 m changes nothing there); boundary nodes get the origin-dependent extra.
    #[test]
    fn interior_nodes_of_an_open_surface_receive_the_follower_load() {
        let p = 500.0;
        let flat = generate::rectangle(6, 5, 0.05, 0.04, generate::Diagonal::Alternating).unwrap();
        let mesh = generate::bend_onto_sphere(&flat, 0.08, [0.02, 0.02]).unwrap();
        let topo = crate::mesh::Topology::new(&mesh).unwrap();
        let boundary = topo.boundary_nodes(mesh.n_nodes());
        let model = pressure_model(mesh.clone(), p);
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
}
