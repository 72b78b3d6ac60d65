//! `[initial]`: the state a run starts from. By default the mesh at rest (zero velocity,
//! step 0), the nodes of `[[boundary.move]]` on their motion at t = 0 (position and velocity;
//! a static run starts from the mesh, its load factor 0); or a state file of an earlier run
//! (`initial.state`: positions, velocities, step and time, to continue that run, kept as
//! saved, with the scheme's history and the adaptive contact stiffness of a version-2 file,
//! [`resolve_continuation`]), or the positions of a VTU frame (`initial.vtu`, velocity zero,
//! step 0; in a dynamic run the moved nodes are then put on their motion at t = 0, whatever
//! the frame has); then velocities set by selector (`initial.velocities`, not with
//! `initial.state`), on free DOFs only.

use super::SceneError;
use super::locate::KeyLocator;
use crate::bc::FixSelector;
use crate::io::state_file::{Resume, read_saved, read_state};
use crate::io::vtu_read::read_vtu_positions;
use crate::model::{Model, State};
use crate::time::Scheme;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[initial]` (default: the mesh at rest).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitialSpec {
    /// A `state.json` of an earlier run (relative to the scene file's folder): positions (m),
    /// velocities (m/s), step and time, and (version 2) the scheme's history, the dt-halving
    /// level and the adaptive contact stiffness; the run continues from that step to the
    /// scene's end ([`resolve_continuation`], [`crate::io::state_file`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state: Option<PathBuf>,
    /// A VTU frame (relative to the scene file's folder): its points are the initial
    /// positions (m); velocity zero, step 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vtu: Option<PathBuf>,
    /// Initial velocities, applied in order (a later entry wins on a node both pick).
    pub velocities: Vec<VelocitySpec>,
}

/// `[[initial.velocities]]`: the velocity of the nodes a selector picks (all nodes without
/// `select`), either `uniform` or a `spin`. Fixed DOFs keep velocity zero.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocitySpec {
    /// The nodes (the keys of `boundary.fix` except `axes`); default every node.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub select: Option<FixSelector>,
    /// A uniform velocity (m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uniform: Option<[f64; 3]>,
    /// A rigid rotation: `v = rate * axis/|axis| x (x - center)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spin: Option<Spin>,
}

/// A rigid rotation's velocity field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spin {
    /// Rotation axis (any non-zero length; right-hand rule).
    pub axis: [f64; 3],
    /// A point on the axis (m); default the origin.
    #[serde(default)]
    pub center: [f64; 3],
    /// Angular velocity (rad/s).
    pub rate: f64,
}

/// The initial state of `model` per `spec` (paths relative to `dir`), checked against the
/// stepper's time step `dt` (s; `None` for a static run, which starts at step 0 from the
/// positions). `dynamic`: a time-stepping run, whose moved nodes start on their motion at
/// t = 0 (a static run starts from the mesh: load factor 0).
pub(super) fn resolve_initial(
    spec: &InitialSpec,
    model: &Model,
    dir: &Path,
    dt: Option<f64>,
    dynamic: bool,
    loc: &KeyLocator<'_>,
) -> Result<State, SceneError> {
    let n = model.n_nodes();
    let mut state = match (&spec.state, &spec.vtu) {
        (Some(_), Some(_)) => {
            return Err(loc.invalid("initial", "both state and vtu are given: expected at most one of them"));
        }
        (Some(p), None) => {
            let s =
                read_state(&dir.join(p), n, model.n_dofs()).map_err(|e| loc.invalid("initial.state", e.to_string()))?;
            match dt {
                Some(dt) if (s.time - s.step as f64 * dt).abs() > 1e-9 * dt.max(s.time.abs()) => {
                    return Err(loc.invalid(
                        "initial.state",
                        format!(
                            "the state is at step {} and t = {} s, which is not step x dt for this scene's dt = {dt} s (continue with the dt of the run that wrote it)",
                            s.step, s.time
                        ),
                    ));
                }
                Some(_) => s,
                None => State { step: 0, time: 0.0, ..s },
            }
        }
        (None, Some(p)) => {
            let q = read_vtu_positions(&dir.join(p)).map_err(|e| loc.invalid("initial.vtu", e.to_string()))?;
            if q.len() != 3 * n {
                return Err(loc.invalid(
                    "initial.vtu",
                    format!("the frame has {} points, the scene's mesh {n} nodes", q.len() / 3),
                ));
            }
            // A frame holds positions only: the other DOF groups start at 0.
            let mut q = q;
            q.resize(model.n_dofs(), 0.0);
            let mut v = vec![0.0; model.n_dofs()];
            if dynamic {
                // A dynamic run from a frame starts at t = 0: the moved nodes on their motion.
                model.prescribed_positions(0.0, 1.0, &mut q);
                model.prescribed_velocities(0.0, &mut v);
            }
            State { time: 0.0, step: 0, q, v }
        }
        // A static solve ramps from the mesh (load factor 0: the motions at profile value 0).
        (None, None) if !dynamic => {
            State { time: 0.0, step: 0, q: model.initial_positions().to_vec(), v: vec![0.0; model.n_dofs()] }
        }
        (None, None) => model.initial_state(),
    };
    if let Some(i) = state.q.iter().chain(&state.v).position(|x| !x.is_finite()) {
        let key = if spec.state.is_some() { "initial.state" } else { "initial.vtu" };
        return Err(loc.invalid(key, format!("value {i} is not finite")));
    }
    let free = model.free_mask();
    for (k, vel) in spec.velocities.iter().enumerate() {
        let key = format!("initial.velocities.{k}");
        let nodes: Vec<usize> = match &vel.select {
            Some(sel) => {
                if sel.axes.is_some() {
                    return Err(loc.invalid(&format!("{key}.select"), "axes is not a node selector key here"));
                }
                sel.select(model.mesh(), &format!("{key}.select")).map_err(|e| loc.invalid(&e.key, e.message))?
            }
            None => (0..n).collect(),
        };
        let field: Box<dyn Fn(usize) -> [f64; 3]> = match (&vel.uniform, &vel.spin) {
            (Some(u), None) if u.iter().all(|x| x.is_finite()) => {
                let u = *u;
                Box::new(move |_| u)
            }
            (None, Some(s)) => {
                let a = nalgebra::Vector3::from(s.axis);
                if !(a.norm() > 0.0
                    && a.norm().is_finite()
                    && s.rate.is_finite()
                    && s.center.iter().all(|x| x.is_finite()))
                {
                    return Err(loc.invalid(
                        &format!("{key}.spin"),
                        "expected a non-zero finite axis, a finite center and rate (rad/s)",
                    ));
                }
                let w = a.normalize() * s.rate;
                let c = nalgebra::Vector3::from(s.center);
                let q = state.q.clone();
                Box::new(move |i| {
                    let r = nalgebra::Vector3::new(q[3 * i], q[3 * i + 1], q[3 * i + 2]) - c;
                    w.cross(&r).into()
                })
            }
            (Some(_), None) => return Err(loc.invalid(&format!("{key}.uniform"), "expected finite numbers (m/s)")),
            _ => {
                return Err(
                    loc.invalid(&key, "expected exactly one of uniform = [vx, vy, vz] and spin = { axis, rate }")
                );
            }
        };
        for i in nodes {
            let v = field(i);
            for c in 0..3 {
                if free[3 * i + c] {
                    state.v[3 * i + c] = v[c];
                }
            }
        }
    }
    Ok(state)
}

/// A scheme as a scene writes it: `newmark (beta = 0.25, gamma = 0.5)`, `bdf2`.
fn scheme_text(s: &Scheme) -> String {
    match s {
        Scheme::Newmark { beta, gamma } => format!("newmark (beta = {beta}, gamma = {gamma})"),
        s => s.name().to_string(),
    }
}

/// What a dynamic run of `scheme` with step `dt` (s) continues with beyond the initial state
/// when `initial.state` is a version-2 file of a dynamic run: the stepper's part (checked:
/// the same scheme and dt as the run that wrote it) is returned, and the adaptive contact
/// stiffness is restored into `model`'s terms (checked: the same contact terms). `None`
/// without `initial.state`, for a static run (`scheme = None`), or for a file without it
/// (version 1, a static run's): the run continues with what the file has. If the run's
/// `initial` state is not the file's bit for bit, the scheme's history is dropped (it belongs
/// to the file's state): the scheme restarts there. `initial.velocities` with
/// `initial.state` is an error (they would overwrite the saved velocities).
pub(super) fn resolve_continuation(
    spec: &InitialSpec,
    model: &Model,
    dir: &Path,
    scheme: Option<(Scheme, f64)>,
    initial: &State,
    loc: &KeyLocator<'_>,
) -> Result<Option<Resume>, SceneError> {
    let key = "initial.state";
    if spec.state.is_some() && !spec.velocities.is_empty() {
        return Err(loc.invalid(
            "initial.velocities",
            "given together with initial.state: the state file holds the velocities of the run it continues, and these would overwrite them; for a continuation drop them (--set 'initial.velocities=[]'), or start from that run's positions with initial.vtu",
        ));
    }
    let (Some(p), Some((scheme, dt))) = (&spec.state, scheme) else { return Ok(None) };
    let (saved, resume) =
        read_saved(&dir.join(p), model.n_nodes(), model.n_dofs()).map_err(|e| loc.invalid(key, e.to_string()))?;
    let Some(mut resume) = resume else { return Ok(None) };
    let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    if bits(&saved.q) != bits(&initial.q) || bits(&saved.v) != bits(&initial.v) {
        let c = &mut resume.stepper;
        (c.acceleration, c.previous_q, c.previous_v, c.previous_dt) = (Vec::new(), Vec::new(), Vec::new(), 0.0);
    }
    let c = &resume.stepper;
    if c.scheme != scheme {
        return Err(loc.invalid(
            key,
            format!(
                "the state holds the history of integrator {} and this scene's integrator is {}: continue with the integrator of the run that wrote it, or start afresh from its positions (initial.vtu = a frame of that run)",
                scheme_text(&c.scheme),
                scheme_text(&scheme)
            ),
        ));
    }
    if c.dt != dt {
        return Err(loc.invalid(
            key,
            format!(
                "the state was stepped with dt = {} s and this scene's is {dt} s: continue with stepper.dt = {} (the dt of the run that wrote it)",
                c.dt, c.dt
            ),
        ));
    }
    let terms: Vec<_> =
        model.terms().iter().filter_map(|t| t.adaptive_stiffness().map(|a| (t.name().to_string(), a))).collect();
    let names = |v: Vec<&str>| if v.is_empty() { "none".to_string() } else { v.join(", ") };
    if terms.len() != resume.adaptive.len() || terms.iter().zip(&resume.adaptive).any(|(t, r)| t.0 != r.0) {
        return Err(loc.invalid(
            key,
            format!(
                "the state holds the adaptive stiffness of the contact terms [{}] and this scene's model has [{}]: continue with the terms of the run that wrote it",
                names(resume.adaptive.iter().map(|r| r.0.as_str()).collect()),
                names(terms.iter().map(|t| t.0.as_str()).collect())
            ),
        ));
    }
    for ((name, a), (_, m)) in terms.iter().zip(&resume.adaptive) {
        a.restore(m).map_err(|e| loc.invalid(key, format!("term {name}: {e}")))?;
    }
    Ok(Some(resume))
}
