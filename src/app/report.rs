//! Text reports of `lamina check` (a scene's model summary), `lamina nodes` (node ids by
//! position) and `lamina info` (a mesh file).

use crate::app::run::{counts, term_infos};
use crate::io::{self, IoError, MeshFormat};
use crate::mesh::{MeshError, Topology};
use crate::scene::{IntegratorKind, LoadedScene};
use crate::solve::Criterion;
use std::fmt::Write as _;
use std::path::Path;

mod erased {
    /// Compact JSON of a value, for one-line reports.
    pub trait Json {
        fn json(&self) -> String;
    }
    impl<T: serde::Serialize> Json for T {
        fn json(&self) -> String {
            serde_json::to_string(self).unwrap_or_default()
        }
    }
}

fn kib(bytes: usize) -> String {
    if bytes >= 1 << 20 {
        format!("{:.1} MiB", bytes as f64 / (1u64 << 20) as f64)
    } else {
        format!("{:.1} KiB", bytes as f64 / 1024.0)
    }
}

/// The model summary of a loaded scene: counts, terms, boundary, loads, solver, outputs,
/// Hessian size and an estimate of the memory a run needs.
pub fn check_report(s: &LoadedScene) -> String {
    let m = &s.model;
    let asm = crate::assembly::Assembler::new(m.terms(), m.n_dofs(), m.free_mask());
    let c = counts(m, asm.nnz());
    let mut r = String::new();
    let _ = writeln!(r, "scene {}: {}", s.path.display(), s.title());
    for o in &s.overrides {
        let _ = writeln!(r, "  --set {o}");
    }
    match &s.mesh_file {
        Some(f) => {
            let _ = writeln!(r, "mesh: file {}", f.display());
        }
        None => {
            let spec = serde_json::to_string(&s.scene.mesh).unwrap_or_default();
            let _ = writeln!(r, "mesh: generated {spec}");
        }
    }
    if !s.flipped.is_empty() {
        let _ = writeln!(r, "  {} triangles flipped to orient the mesh consistently", s.flipped.len());
    }
    let _ = writeln!(
        r,
        "  {} nodes, {} triangles, {} edges, {} hinges; {} DOFs, {} fixed, {} free",
        c.nodes, c.triangles, c.edges, c.hinges, c.dofs, c.fixed_dofs, c.free_dofs
    );
    let layout = m.dof_layout();
    if layout.has_extra() {
        let free = m.free_mask();
        let groups: Vec<String> = layout
            .groups()
            .iter()
            .map(|g| {
                let fixed = g.range().filter(|&d| !free[d]).count();
                format!("{} {} ({}, {fixed} fixed)", g.len(), g.name, g.unit)
            })
            .collect();
        let _ = writeln!(r, "  DOF groups: {}", groups.join(", "));
    }
    let mat = &s.scene.material;
    let nu = mat.poisson_ratio.map(|nu| format!(", nu = {nu}")).unwrap_or_default();
    let _ = writeln!(r, "material: Y = {:e} Pa, h = {:e} m{nu}", mat.youngs_modulus, mat.thickness);
    // Each term's rigidity as that term uses it: with nu (plate rigidity) or the seed's hinge.
    let records = m.term_records();
    let names = |with_nu: bool| -> Vec<&str> {
        m.terms()
            .iter()
            .zip(records)
            .filter(|(_, rec)| rec.reads_poisson_ratio == with_nu)
            .map(|(t, _)| t.name())
            .collect()
    };
    if let (Some(nu), with) = (mat.poisson_ratio, names(true))
        && !with.is_empty()
    {
        let _ = writeln!(
            r,
            "  D = Y h^3/(12 (1 - nu^2)) = {:.6e} N m: the constants of {} (they read nu)",
            mat.plate_rigidity(nu),
            with.join(", ")
        );
    }
    let without = names(false);
    if !without.is_empty() {
        let _ = writeln!(
            r,
            "  D = Y h^3/12 = {:.6e} N m, k_b = {:.6e} J (the seed's hinge constants): for terms without nu ({})",
            mat.bending_rigidity(),
            mat.hinge_stiffness(),
            without.join(", ")
        );
    }
    let json = |v: &dyn erased::Json| v.json();
    let _ = writeln!(r, "mass: {}, total {:.6e} kg", json(&s.scene.mass), c.total_mass);
    let _ = writeln!(r, "terms:");
    for t in term_infos(m) {
        let kind = match (&t.kind, &t.params) {
            (Some(k), serde_json::Value::Object(p)) if !p.is_empty() => format!("kind {k}, {}", t.params),
            (Some(k), _) => format!("kind {k}"),
            (None, _) => "built by the caller".to_string(),
        };
        let _ = writeln!(
            r,
            "  {:<10} {:>8} stencils, backend {}, hessian {} ({kind})",
            t.name, t.stencils, t.backend, t.hessian
        );
    }
    let stems = crate::io::obstacles::obstacle_stems(m.terms());
    if !stems.is_empty() {
        let _ = writeln!(r, "obstacles:");
    }
    let dt = if s.scene.integrator.kind.is_dynamic() { s.stepper.dt } else { 0.0 };
    for (k, stem) in &stems {
        let Some(v) = m.terms()[*k].obstacle() else { continue };
        let file = records
            .get(*k)
            .and_then(|rec| rec.params.get("shape")?.get("file")?.as_str().map(|f| format!(" (file {f})")))
            .unwrap_or_default();
        let kappa = v.stiffness.kappa(v.d_hat, dt);
        let rule = match v.stiffness {
            crate::contact::obstacle::Stiffness::Fixed(_) => "given".to_string(),
            crate::contact::obstacle::Stiffness::Auto { .. } => {
                format!(
                    "default: kappa b''(d_hat/2) = max(mean node mass / dt^2, Y h) at dt = {} s",
                    crate::io::fmt_real(dt)
                )
            }
        };
        let friction = match v.friction {
            Some((mu, eps_v)) => format!("friction mu = {mu} (eps_v = {} m/s)", crate::io::fmt_real(eps_v)),
            None => "no friction".to_string(),
        };
        let series = if !s.scene.output.frames {
            "not written (output.frames = false)".to_string()
        } else if v.moves() {
            format!("{}/{stem}.pvd, a VTU per frame", crate::io::obstacles::OBSTACLE_DIR)
        } else {
            format!("{}/{stem}.pvd, one static surface", crate::io::obstacles::OBSTACLE_DIR)
        };
        let _ = writeln!(r, "  {}: {}{file}", m.terms()[*k].name(), v.describe_shape());
        let _ = writeln!(r, "    motion: {}", v.describe_motion());
        let _ = writeln!(
            r,
            "    d_hat = {:e} m, offset = {:e} m, stiffness kappa_0 = {kappa:.6e} N/m ({rule}), {friction}; series {series}",
            v.d_hat, v.offset
        );
    }
    let b = m.boundary();
    let _ = writeln!(r, "boundary: {} fixed nodes, {} single fixed DOFs", b.fixed_nodes.len(), b.fixed_dofs.len());
    for (k, sel) in s.selected.iter().enumerate() {
        let _ = writeln!(r, "  boundary.fix.{k} selects {} nodes", sel.len());
    }
    for (k, (spec, motion)) in s.scene.boundary.moves.iter().zip(m.motions()).enumerate() {
        let what = match (&spec.translation, &spec.rotation) {
            (Some(d), _) => format!("translation {} m", json(d)),
            (None, Some(rot)) => {
                format!("rotation {} rad about axis {} through {} m", rot.angle, json(&rot.axis), json(&rot.point))
            }
            (None, None) => "no motion".to_string(),
        };
        let _ = writeln!(
            r,
            "  boundary.move.{k} moves {} nodes: {what} x profile {}",
            motion.nodes.len(),
            json(&spec.profile)
        );
    }
    let l = m.loads();
    let _ = writeln!(
        r,
        "loads: gravity {} m/s^2, {} point forces, surface load {} Pa",
        json(&l.gravity),
        l.point_forces.len(),
        json(&l.surface_load)
    );
    for (key, p) in
        [("loads.gravity_profile", &l.gravity_profile), ("loads.surface_load_profile", &l.surface_load_profile)]
    {
        if let Some(p) = p {
            let _ = writeln!(r, "  {key}: {}", json(p));
        }
    }
    for (k, pf) in s.scene.loads.point_forces.iter().enumerate() {
        if let Some(p) = &pf.profile {
            let _ = writeln!(r, "  loads.point_forces.{k}.profile: {}", json(p));
        }
    }
    let init = &s.scene.initial;
    let from = match (&init.state, &init.vtu) {
        (Some(p), _) => format!(
            "state file {} (step {}, t = {} s)",
            p.display(),
            s.initial.step,
            crate::time::format_time(s.initial.time)
        ),
        (None, Some(p)) => format!("positions of VTU frame {}", p.display()),
        (None, None) => "the mesh at rest".to_string(),
    };
    let on_motion = if m.motions().is_empty() || !s.scene.integrator.kind.is_dynamic() || init.state.is_some() {
        ""
    } else {
        " (the moved nodes on their motion at t = 0: position and velocity)"
    };
    let _ = writeln!(r, "initial: {from}{on_motion}");
    for (k, v) in init.velocities.iter().enumerate() {
        let _ = writeln!(r, "  initial.velocities.{k}: {}", json(v));
    }
    let newton = match s.scene.integrator.kind {
        IntegratorKind::Static => {
            let _ = writeln!(r, "integrator: static, {} load steps", s.scene.statics.load_steps);
            s.scene.statics.newton
        }
        _ => {
            let st = &s.stepper;
            let params = match st.scheme {
                crate::time::Scheme::Newmark { beta, gamma } => format!(" (beta = {beta}, gamma = {gamma})"),
                _ => String::new(),
            };
            let _ = writeln!(
                r,
                "integrator: {}{params}, dt = {} s, {} steps, end_time = {} s, at most {} dt halvings",
                st.scheme.name(),
                crate::time::format_number(st.dt),
                s.steps,
                crate::time::format_number(st.end_time),
                st.max_dt_halvings
            );
            st.newton
        }
    };
    let _ = match newton.criterion {
        Criterion::SumThenUpdate => {
            writeln!(r, "newton: seed criterion sum|f| < {:e} N, max {} iterations", newton.tol, newton.max_iterations)
        }
        Criterion::Sum => writeln!(
            r,
            "newton: sum criterion sum|f| < {:e} N at the returned state, max {} iterations",
            newton.tol, newton.max_iterations
        ),
        Criterion::Relative => writeln!(
            r,
            "newton: relative criterion max|f| <= max({:e} N, {:e} x force scale) or step < {:e} x size, max {} iterations",
            newton.tol, newton.rtol, newton.step_tol, newton.max_iterations
        ),
        Criterion::Dismech => writeln!(
            r,
            "newton: dismech criterion |f|_2 < {:e} N or < {:e} x first, or max|update|/dt < {:e} m/s (update kept; none below {:e} N), max {} iterations",
            newton.tol, newton.ftol, newton.dtol, newton.min_force, newton.max_iterations
        ),
    };
    let o = &s.scene.output;
    let _ = writeln!(
        r,
        "output: {} (rows every {} steps, frames every {}), tracked nodes {:?}",
        s.out_dir.display(),
        o.every,
        o.frame_every,
        s.track
    );
    let _ = writeln!(
        r,
        "writes: {} (at most output.max_frames = {} frames, output.max_bytes = {:e} bytes)",
        s.plan.describe(),
        o.max_frames,
        o.max_bytes
    );
    let hess = c.hessian_nonzeros * (8 + 8) + (c.free_dofs + 1) * 8;
    let stencil_mem: usize =
        m.terms().iter().map(|t| t.len() * (t.dofs_per_stencil() * 8 / 3 + 16 + t.dofs_per_stencil().pow(2) * 4)).sum();
    let _ = writeln!(
        r,
        "memory: Hessian {} non-zeros (lower triangle) = {}; terms and scatter maps ~{}; the Cholesky factor typically needs 2-10x the Hessian",
        c.hessian_nonzeros,
        kib(hess),
        kib(stencil_mem)
    );
    r
}

/// What `lamina nodes` looks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NodeQuery {
    /// The `count` nodes nearest to `point` (m).
    Near {
        /// The point (m).
        point: [f64; 3],
        /// How many nodes (>= 1; all nodes when the mesh has fewer).
        count: usize,
    },
    /// The nodes with `lo <= p <= hi` on every axis (m, inclusive).
    Box {
        /// Lower corner (m).
        lo: [f64; 3],
        /// Upper corner (m).
        hi: [f64; 3],
    },
}

/// The nodes of `mesh` matching `query`, one line each:
/// `node 17: x = ... m, y = ... m, z = ... m` (and `, distance = ... m` for
/// [`NodeQuery::Near`], sorted by distance, ties by id; sorted by id for [`NodeQuery::Box`]).
/// Empty when no node matches.
pub fn nodes_report(mesh: &crate::mesh::TriMesh, query: &NodeQuery) -> String {
    let p = &mesh.positions;
    let line = |i: usize| format!("node {i}: x = {:.9e} m, y = {:.9e} m, z = {:.9e} m", p[i].x, p[i].y, p[i].z);
    let mut r = String::new();
    match *query {
        NodeQuery::Near { point, count } => {
            let c = nalgebra::Vector3::from(point);
            let mut d: Vec<(f64, usize)> = (0..p.len()).map(|i| ((p[i] - c).norm(), i)).collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for &(dist, i) in d.iter().take(count) {
                let _ = writeln!(r, "{}, distance = {dist:.9e} m", line(i));
            }
        }
        NodeQuery::Box { lo, hi } => {
            for i in (0..p.len()).filter(|&i| (0..3).all(|a| lo[a] <= p[i][a] && p[i][a] <= hi[a])) {
                let _ = writeln!(r, "{}", line(i));
            }
        }
    }
    r
}

/// Facts about a mesh file: counts, boundary loops, edge lengths, triangle quality,
/// orientation.
pub fn mesh_report(path: &Path) -> Result<String, IoError> {
    let mut mesh = io::read_mesh(path)?;
    let text = io::read_text(path)?;
    let format = match MeshFormat::detect(path, &text) {
        Some(MeshFormat::Obj) => "OBJ",
        _ => "DisMech text",
    };
    let mut r = String::new();
    let _ = writeln!(r, "{} ({format})", path.display());
    let orientation = match mesh.orient_consistently() {
        Ok(f) if f.is_empty() => "consistent".to_string(),
        Ok(f) => format!(
            "inconsistent: {} of {} triangles must be flipped (lamina does this on load)",
            f.len(),
            mesh.triangles.len()
        ),
        Err(e @ MeshError::NonOrientable { .. }) => format!("not orientable ({e})"),
        Err(e) => return Err(IoError::Mesh { path: path.to_path_buf(), source: e.one_based() }),
    };
    let topo = Topology::new(&mesh).map_err(|e| IoError::Mesh { path: path.to_path_buf(), source: e.one_based() })?;
    let n = mesh.n_nodes();
    let nt = mesh.triangles.len();
    let boundary = topo.boundary_edges().count();
    let _ = writeln!(
        r,
        "{n} nodes, {nt} triangles, {} edges ({} interior = hinges, {boundary} boundary), {} boundary loops, Euler characteristic {}",
        topo.edges.len(),
        topo.hinges.len(),
        topo.boundary_loops(n),
        n as i64 - topo.edges.len() as i64 + nt as i64
    );
    let (lo, hi) = mesh.bounding_box();
    let _ = writeln!(
        r,
        "bounding box: x [{:e}, {:e}], y [{:e}, {:e}], z [{:e}, {:e}] m",
        lo.x, hi.x, lo.y, hi.y, lo.z, hi.z
    );
    let area: f64 = (0..nt).map(|t| mesh.triangle_area(t)).sum();
    let _ = writeln!(r, "area {area:.6e} m^2");
    let lens: Vec<f64> = topo.edges.iter().map(|[a, b]| (mesh.positions[*a] - mesh.positions[*b]).norm()).collect();
    let (lmin, lmax) = lens.iter().fold((f64::MAX, 0.0f64), |(a, b), &l| (a.min(l), b.max(l)));
    let mean = lens.iter().sum::<f64>() / lens.len() as f64;
    let _ = writeln!(r, "edge length: min {lmin:.6e}, mean {mean:.6e}, max {lmax:.6e} m");
    // Quality 4 sqrt(3) A / (l1^2 + l2^2 + l3^2): 1 for equilateral, -> 0 for slivers.
    let mut worst = (f64::MAX, 0usize);
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let p = &mesh.positions;
        let s2 = (p[tri[1]] - p[tri[0]]).norm_squared()
            + (p[tri[2]] - p[tri[1]]).norm_squared()
            + (p[tri[0]] - p[tri[2]]).norm_squared();
        let q = 4.0 * 3f64.sqrt() * mesh.triangle_area(t) / s2;
        if q < worst.0 {
            worst = (q, t);
        }
    }
    let _ = writeln!(
        r,
        "worst triangle quality 4 sqrt(3) A / sum l^2 = {:.4} (1 = equilateral) at triangle {} (0-based) {:?}",
        worst.0, worst.1, mesh.triangles[worst.1]
    );
    let _ = writeln!(r, "orientation: {orientation}");
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mesh_report_counts_a_rectangle() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.obj");
        let m = crate::mesh::generate::rectangle(3, 2, 0.2, 0.1, Default::default()).unwrap();
        std::fs::write(&p, crate::io::mesh_files::to_obj_string(&m, None)).unwrap();
        let r = mesh_report(&p).unwrap();
        assert!(r.contains("6 nodes, 4 triangles, 9 edges (3 interior = hinges, 6 boundary), 1 boundary loops"), "{r}");
        assert!(r.contains("area 2.000000e-2 m^2"), "{r}");
        assert!(r.contains("orientation: consistent"), "{r}");
        // Right isosceles triangle: 4 sqrt(3) (1/2) / (1 + 1 + 2) = 0.8660.
        assert!(r.contains("quality 4 sqrt(3) A / sum l^2 = 0.8660"), "{r}");
    }
}
