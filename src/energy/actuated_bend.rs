//! Natural-curvature actuation: hinge bending whose rest angles follow a profile of time
//! (kind `actuated_bend`, used instead of `bend`; N = 12, the hinge stencil).
//!
//! `E = 1/2 k_b (theta - theta_bar(t))^2` per hinge, `k_b` and `theta` exactly as in
//! [`super::hinge`], with `theta_bar(t) = theta_0 + s(t) wrap(theta_target - theta_0)`:
//! `theta_0` the rest mesh's dihedral angle, `theta_target` the angle of the same hinge in a
//! target shape, `s(t)` a [`Profile`] read at the solve's [`StepData::time`] (a static solve:
//! at `static.time`, the change scaled by its load factor `lambda`, so its load steps ramp the
//! actuation with the loads). Only the selected hinges are actuated (both nodes of the shared edge picked by
//! `select`, a node selector of [`crate::bc::FixSelector`]: box, half-space, nodes, `near`;
//! default every hinge); the others keep `theta_bar = theta_0`, so the term is the whole
//! bending energy of the sheet. The hot `bend` kind is untouched (not step-dependent).
//!
//! Target shape `target = { cylinder_radius = R, axis = "x" | "y" }` on a flat rest mesh (all
//! nodes at one z): the rest mesh rolled onto the cylinder of radius `|R|` (m) whose axis is
//! parallel to `axis`, curving towards +z for `R > 0`, -z for `R < 0`. The roll is the
//! isometric polygon of the mesh's node lines: the nodes are grouped by their coordinate `u`
//! across the axis (y for axis x, x for axis y; equal to 1e-9 of the mesh size), and the
//! line `j` goes to the angle `phi_j = sum_{k < j} 2 asin((u_{k+1} - u_k) / (2 R))` on the
//! circle, so that every node lies on the cylinder and every edge joining nodes of the same
//! or adjacent lines keeps its length exactly (the strips of every generator with lines
//! along the axis: `rectangle` for both axes, `equilateral_strip` for axis x). The roll is
//! then a state of zero stretching and zero actuated bending energy: the sheet driven to
//! `s = 1` becomes that cylinder. An edge spanning several lines is shortened by the roll
//! (the target is then not stress-free). Lines closer than `2 |R|` are required.
//!
//! Scene: `{ kind = "actuated_bend", target = { cylinder_radius = 0.02, axis = "y" },
//! profile = { kind = "ramp", end = 1.0 }, select = { x_max = 0.05 } }`; needs the material
//! (`k_b`). AD backend only (no analytic kernel); `hessian = "gauss_newton"` works (strain
//! form `theta - theta_bar`).

use super::hinge::{HingeRest, dihedral_angle, wrap_angle};
use super::registry::{TermContext, TermKind};
use super::{ElasticTerm, EnergyError, HingeTerm, Stencil, StepData};
use crate::bc::{Axis, FixSelector};
use crate::diff::real::Real;
use crate::mesh::TriMesh;
use crate::profile::Profile;
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

/// The bending energy of one hinge with a time-dependent rest angle.
#[derive(Clone, Debug, PartialEq)]
pub struct ActuatedHinge {
    /// `s(t)`: 0 at the rest angles, 1 at the target's.
    pub profile: Profile,
}

/// Rest data of one actuated hinge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatedRest {
    /// `theta_0` (rad): the rest mesh's angle.
    pub angle0: f64,
    /// `wrap(theta_target - theta_0)` (rad); 0 for a hinge that is not actuated.
    pub change: f64,
    /// `theta_bar` (rad) in force in the solve: `theta_0 + s(t) change` (stored: `s(0)`).
    pub angle: f64,
    /// `k_b` (J).
    pub stiffness: f64,
}

impl Stencil<12> for ActuatedHinge {
    type Rest = ActuatedRest;
    const TRANSLATION_INVARIANT: bool = true;
    const STEP_DEPENDENT: bool = true;

    fn name(&self) -> &'static str {
        "actuated_bend"
    }

    /// `theta_bar = theta_0 + lambda s(t) change` at the solve's time (`lambda`: a static
    /// solve's load factor, 1 in a dynamic step).
    #[inline(always)]
    fn rest_in_step(&self, rest: &ActuatedRest, _nodes: &[usize], step: &StepData) -> ActuatedRest {
        ActuatedRest { angle: rest.angle0 + step.load_factor * self.profile.value(step.time) * rest.change, ..*rest }
    }

    /// `1/2 k_b wrap(theta - theta_bar)^2` (J).
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 12>, rest: &ActuatedRest) -> T {
        let delta = wrap_angle(dihedral_angle(x) - rest.angle);
        delta * delta * (0.5 * rest.stiffness)
    }

    #[inline(always)]
    fn strain<T: Real>(&self, x: &SVector<T, 12>, rest: &ActuatedRest) -> Option<(T, f64)> {
        Some((wrap_angle(dihedral_angle(x) - rest.angle), rest.stiffness))
    }
}

/// `target = { cylinder_radius = R, axis = "x" | "y" }`: the rolled rest mesh.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderTarget {
    /// The radius `R` (m), finite and nonzero; its sign picks the side (+z for `R > 0`).
    pub cylinder_radius: f64,
    /// The cylinder's axis direction, `x` or `y` (required).
    pub axis: Axis,
}

/// `{ kind = "actuated_bend", target = { .. }, profile = { .. }, select = { .. } }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatedBendParams {
    /// The target shape (required).
    pub target: CylinderTarget,
    /// `s(t)` (default constant 1: the target's angles from the start).
    #[serde(default)]
    pub profile: Profile,
    /// The nodes whose hinges are actuated (both shared-edge nodes selected; `axes` is not
    /// used); default every hinge.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub select: Option<FixSelector>,
}

/// The rest mesh `mesh` (flat: every node at one z) rolled onto the cylinder `target`
/// (module docs): node positions (m) on the cylinder, same triangles.
pub fn roll_onto_cylinder(mesh: &TriMesh, target: &CylinderTarget) -> Result<TriMesh, EnergyError> {
    let r = target.cylinder_radius;
    if !(r.is_finite() && r != 0.0) {
        return Err(EnergyError::InvalidParameter {
            what: "actuated_bend: target.cylinder_radius (m)".into(),
            value: r,
            expected: "a finite, nonzero radius".into(),
        });
    }
    let across = match target.axis {
        Axis::X => 1,
        Axis::Y => 0,
        Axis::Z => {
            return Err(EnergyError::InvalidParameter {
                what: "actuated_bend: target.axis = \"z\" (index)".into(),
                value: 2.0,
                expected: "\"x\" or \"y\" (the rest mesh lies in a z = const plane)".into(),
            });
        }
    };
    let (lo, hi) = mesh.bounding_box();
    let tol = 1e-9 * (hi - lo).norm();
    let z0 = mesh.positions.first().map_or(0.0, |p| p.z);
    if let Some(i) = mesh.positions.iter().position(|p| (p.z - z0).abs() > tol) {
        return Err(EnergyError::InvalidParameter {
            what: format!("actuated_bend: a cylinder target needs a flat rest mesh; z (m) of node {i}"),
            value: mesh.positions[i].z,
            expected: format!("z = {z0} m, that of node 0"),
        });
    }
    // Lines of nodes across the axis: sorted distinct u, merged within tol.
    let mut order: Vec<usize> = (0..mesh.n_nodes()).collect();
    order.sort_by(|&a, &b| mesh.positions[a][across].total_cmp(&mesh.positions[b][across]));
    let mut phi = vec![0.0; mesh.n_nodes()];
    let (mut u_line, mut phi_line) = (f64::NAN, 0.0);
    for &i in &order {
        let u = mesh.positions[i][across];
        if u_line.is_nan() {
            u_line = u;
        } else if u - u_line > tol {
            let s = (u - u_line) / (2.0 * r.abs());
            if s > 1.0 {
                return Err(EnergyError::InvalidParameter {
                    what: "actuated_bend: target.cylinder_radius (m)".into(),
                    value: r,
                    expected: format!("|R| >= {} m, half the spacing of two node lines", 0.5 * (u - u_line)),
                });
            }
            phi_line += 2.0 * s.asin();
            u_line = u;
        }
        phi[i] = phi_line;
    }
    let positions = mesh
        .positions
        .iter()
        .zip(&phi)
        .map(|(p, &f)| {
            let (a, b) = (r.abs() * f.sin(), r * (1.0 - f.cos()));
            let mut x = *p;
            x[across] = lo[across] + a;
            x.z = z0 + b;
            x
        })
        .collect();
    TriMesh::new(positions, mesh.triangles.clone()).map_err(|e| EnergyError::InvalidParameter {
        what: format!("actuated_bend: rolled target mesh ({e})"),
        value: r,
        expected: "a valid mesh".into(),
    })
}

fn angle_of(q: &[f64], s: &[usize; 4]) -> f64 {
    dihedral_angle(&SVector::<f64, 12>::from_fn(|i, _| q[3 * s[i / 3] + i % 3]))
}

impl TermKind for ActuatedHinge {
    const KIND: &'static str = "actuated_bend";
    const SUMMARY: &'static str = "hinge bending with rest angles theta_0 + s(t) (theta_target - theta_0) on the \
         selected hinges (instead of bend; material k_b); target = { cylinder_radius = R (m), axis = \"x\"|\"y\" }, \
         profile = s(t) (default 1), select = node selector (default all)";
    type Params = ActuatedBendParams;

    fn build(p: &ActuatedBendParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        let material = ctx.material()?;
        material.validate()?;
        p.profile.validate().map_err(|message| EnergyError::Params {
            kind: Self::KIND.into(),
            field: Some("profile".into()),
            message: format!("profile: {message}"),
        })?;
        let n = ctx.mesh.n_nodes();
        let selected = match &p.select {
            None => vec![true; n],
            Some(sel) => {
                let picked = sel.select(ctx.mesh, "select").map_err(|e| EnergyError::Params {
                    kind: Self::KIND.into(),
                    field: Some("select".into()),
                    message: e.to_string(),
                })?;
                let mut on = vec![false; n];
                picked.into_iter().for_each(|i| on[i] = true);
                on
            }
        };
        let target = roll_onto_cylinder(ctx.mesh, &p.target)?.dofs();
        let q = ctx.mesh.dofs();
        let s0 = p.profile.value(0.0);
        let stencils: Vec<[usize; 4]> = ctx.topology.hinges.iter().map(|h| h.nodes).collect();
        let rest = stencils
            .iter()
            .map(|s| {
                let angle0 = angle_of(&q, s);
                let actuated = selected[s[0]] && selected[s[1]];
                let change = if actuated { wrap_angle(angle_of(&target, s) - angle0) } else { 0.0 };
                let stiffness = HingeRest::for_material(angle0, material).stiffness;
                ActuatedRest { angle0, change, angle: angle0 + s0 * change, stiffness }
            })
            .collect();
        let stencil = ActuatedHinge { profile: p.profile.clone() };
        Ok(Box::new(HingeTerm::new(stencil, &stencils, rest, n)?.with_step(ctx.step)))
    }
}

/// The circle `(center (a, b), radius)` (m) fitted through the points `(u_i, v_i)` (m) by
/// algebraic least squares (`u^2 + v^2 + D u + E v + F = 0`, Kasa's fit): exact for points
/// on a circle; `None` for fewer than 3 points or collinear ones.
pub fn fit_circle(points: &[[f64; 2]]) -> Option<([f64; 2], f64)> {
    if points.len() < 3 {
        return None;
    }
    // Centred for conditioning.
    let m = points.len() as f64;
    let (cu, cv) = points.iter().fold((0.0, 0.0), |(a, b), p| (a + p[0] / m, b + p[1] / m));
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    let mut rhs = Vector3::<f64>::zeros();
    for p in points {
        let (u, v) = (p[0] - cu, p[1] - cv);
        let row = Vector3::new(u, v, 1.0);
        a += row * row.transpose();
        rhs -= row * (u * u + v * v);
    }
    let sol = a.lu().solve(&rhs)?;
    let (ca, cb) = (-0.5 * sol[0], -0.5 * sol[1]);
    let r2 = ca * ca + cb * cb - sol[2];
    (r2 > 0.0 && r2.is_finite()).then(|| ([ca + cu, cb + cv], r2.sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::TermSpec;
    use crate::mesh::generate;
    use crate::model::{Material, Model};

    fn target(r: f64, axis: &str) -> toml::Value {
        let mut t = toml::Table::new();
        t.insert("cylinder_radius".into(), r.into());
        t.insert("axis".into(), axis.into());
        toml::Value::Table(t)
    }

    /// The roll keeps every node on the cylinder (distance to the axis |R| to 1e-15 m
    /// relative) and every edge of a rectangle mesh (lines along both axes) its length to
    /// 1e-15 relative; the equilateral strip keeps its edges for axis x.
    #[test]
    fn the_roll_is_isometric_and_on_the_cylinder() {
        let rect = generate::rectangle(9, 4, 0.08, 0.03, generate::Diagonal::Alternating).unwrap();
        let strip = generate::equilateral_strip(0.06, 0.02, 0.005).unwrap();
        for (mesh, axis, r) in [(&rect, Axis::Y, 0.02), (&rect, Axis::X, -0.01), (&strip, Axis::X, 0.008)] {
            let rolled = roll_onto_cylinder(mesh, &CylinderTarget { cylinder_radius: r, axis }).unwrap();
            let across = if axis == Axis::X { 1 } else { 0 };
            for p in &rolled.positions {
                let d = ((p[across] - mesh.bounding_box().0[across]).powi(2) + (p.z - r).powi(2)).sqrt();
                assert!((d / r.abs() - 1.0).abs() < 1e-14, "{axis:?}: node at {d} m from the axis");
            }
            let topo = crate::mesh::Topology::new(mesh).unwrap();
            for [a, b] in &topo.edges {
                let (l0, l1) = (
                    (mesh.positions[*a] - mesh.positions[*b]).norm(),
                    (rolled.positions[*a] - rolled.positions[*b]).norm(),
                );
                assert!((l1 / l0 - 1.0).abs() < 1e-14, "{axis:?}: edge {a}-{b} {l0} -> {l1} m");
            }
        }
    }

    #[test]
    fn the_rest_angle_follows_the_profile_and_bad_input_is_located() {
        let mesh = generate::rectangle(5, 3, 0.04, 0.02, generate::Diagonal::Alternating).unwrap();
        let ramp = toml::Value::Table(toml::toml! { kind = "ramp"
        end = 2.0 });
        let build = |spec: TermSpec| Model::builder(mesh.clone(), Material::new(1e6, 1e-3)).term(spec).build();
        let spec = TermSpec::new("actuated_bend").param("target", target(0.02, "y")).param("profile", ramp);
        let model = build(spec).unwrap();
        let q = model.initial_positions().to_vec();
        let rolled = roll_onto_cylinder(&mesh, &CylinderTarget { cylinder_radius: 0.02, axis: Axis::Y }).unwrap();
        // At t = 1 (s = 1/2) the flat sheet's energy is 1/2 k_b sum (theta_target / 2)^2.
        let kb = Material::new(1e6, 1e-3).hinge_stiffness();
        let topo = crate::mesh::Topology::new(&mesh).unwrap();
        let want: f64 = topo.hinges.iter().map(|h| 0.5 * kb * (angle_of(&rolled.dofs(), &h.nodes) / 2.0).powi(2)).sum();
        model.step_data().update(|s| s.time = 1.0);
        let e = model.terms()[0].energy(&q);
        assert!(want > 0.0 && (e / want - 1.0).abs() < 1e-14, "{e} vs {want} J");
        // The rolled shape at t >= 2 has zero energy.
        model.step_data().update(|s| s.time = 3.0);
        assert!(model.terms()[0].energy(&rolled.dofs()) < 1e-28);
        // Errors name the key.
        let e = build(TermSpec::new("actuated_bend").param("target", target(0.0, "y"))).unwrap_err();
        assert!(e.to_string().contains("target.cylinder_radius (m) = 0 is invalid"), "{e}");
        let e = build(TermSpec::new("actuated_bend").param("target", target(0.004, "y"))).unwrap_err();
        assert!(e.to_string().contains("expected |R| >= 0.005 m"), "{e}");
        let e = build(TermSpec::new("actuated_bend").param("target", target(0.1, "z"))).unwrap_err();
        assert!(e.to_string().contains("target.axis = \"z\""), "{e}");
        let mut sel = toml::Table::new();
        sel.insert("x_min".into(), 1.0.into());
        let e = build(
            TermSpec::new("actuated_bend").param("target", target(0.1, "y")).param("select", toml::Value::Table(sel)),
        )
        .unwrap_err();
        assert!(e.to_string().contains("select: selector (x >= 1) selects no node"), "{e}");
        let curved = generate::bend_onto_cylinder(&mesh, 0.05).unwrap();
        let e = Model::builder(curved, Material::new(1e6, 1e-3))
            .term(TermSpec::new("actuated_bend").param("target", target(0.1, "y")))
            .build()
            .unwrap_err();
        assert!(e.to_string().contains("needs a flat rest mesh; z (m) of node"), "{e}");
        let e = Model::builder_without_material(mesh.clone())
            .term(TermSpec::new("actuated_bend").param("target", target(0.1, "y")))
            .build()
            .unwrap_err();
        assert!(e.to_string().contains("needs a material"), "{e}");
    }

    #[test]
    fn circle_fit_is_exact_on_a_circle() {
        let pts: Vec<[f64; 2]> =
            (0..7).map(|k| 0.3 * k as f64).map(|a| [1.0 + 0.02 * a.cos(), -2.0 + 0.02 * a.sin()]).collect();
        let (c, r) = fit_circle(&pts).unwrap();
        assert!((r / 0.02 - 1.0).abs() < 1e-10 && (c[0] - 1.0).abs() < 1e-12 && (c[1] + 2.0).abs() < 1e-12);
        assert!(fit_circle(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]).is_none());
    }
}

#[cfg(all(test, feature = "testing"))]
mod property_tests {
    use super::*;
    use crate::testing::proptest::prelude::*;

    /// The hinge cases of [`crate::testing::hinge_cases`] (folds up to the suite's limit),
    /// with a rest-angle change in [-1, 1] rad at s = 1: the properties of `bend` (rigid
    /// invariance, balance, rigid modes, strain form, rest state) hold for every theta_bar.
    fn cases() -> impl Strategy<Value = (SVector<f64, 12>, ActuatedRest)> {
        (crate::testing::hinge_cases(1e-2), -1.0..1.0f64).prop_map(|((x, r), change)| {
            (x, ActuatedRest { angle0: r.angle - change, change, angle: r.angle, stiffness: r.stiffness })
        })
    }

    fn rest_from(x: &SVector<f64, 12>, r: &ActuatedRest) -> ActuatedRest {
        ActuatedRest { angle: dihedral_angle(x), ..*r }
    }

    crate::stencil_property_tests!(
        actuated_props,
        ActuatedHinge { profile: Profile::ONE },
        12,
        cases(),
        rest_from = Some(rest_from)
    );
}
