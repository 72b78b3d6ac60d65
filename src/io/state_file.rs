//! The state file `state.json`: the state a run ended in (positions, velocities, step and
//! time) and what a continuation needs beyond it, written at the end of every run
//! (completed, failed: the last converged step, or interrupted), and read back by
//! `initial.state` to continue from it.
//!
//! Format (JSON, one object), version 2: `{"format": "lamina-state", "version": 2, "step": k,
//! "time": t, "nodes": N, "q": [every DOF], "v": [their rates], "continuation": {..}}`:
//! `q[3i + c]` = coordinate c of node i (0-based, m; velocities m/s), then the model's other
//! DOF groups ([`crate::dofs`], e.g. one edge rotation per edge, rad). `continuation` (dynamic
//! runs only) holds what the stepper and the terms carry from one step to the next, so that a
//! run continued from the file is the uninterrupted run bit for bit:
//!
//! - `dt` (s) and `integrator` (`{"kind": "newmark", "beta": .., "gamma": ..}` etc.): the
//!   step and the scheme the history is of (a continuation must use the same);
//! - `dt_level`: the dt halvings the next step starts with ([`crate::time::Stepper`]'s
//!   recovery and error control);
//! - `newmark_acceleration` (m/s^2, every DOF): Newmark's acceleration at the state;
//! - `bdf2_previous` (`{"q", "v", "dt"}`): BDF2's state one sub-step back and its size (s);
//! - `adaptive_stiffness` (`[{"term", "factor", "previous_gap", "doublings", "balance", "balanced"}]`, one per
//!   contact term in the model's order; `previous_gap` in m, `null` before the first solve):
//!   the adaptive barrier stiffness ([`crate::contact::adaptive`]).
//!
//! A history that does not belong to the state (e.g. none yet) is left out. Not saved: the
//! candidate pairs of `self_contact` and mesh obstacles and the assembly pattern they grew
//! (the pattern only grows), on which the last bits of their sums and factorizations
//! depend; a continuation of a scene with them agrees with the uninterrupted run to
//! round-off only.
//!
//! **Version 1** (`q`, `v`, `step`, `time` only) is still read: the run continues from that
//! step and time with what the file has, the scheme restarting its history at the state
//! (Newmark: the acceleration from the forces there; BDF2: one implicit-Euler step), the
//! contact stiffness at its start value and no dt halvings; so only the schemes without
//! history (implicit Euler, implicit midpoint), without adaptive contact stiffness and
//! without dt halving at the state, are the uninterrupted run bit for bit.
//!
//! Numbers are written in shortest round-trip form and read back exactly, so a state read
//! back is the written one bit for bit.

use super::{IoError, read_text, write_atomic};
use crate::contact::adaptive::AdaptiveMemory;
use crate::model::State;
use crate::time::{Continuation, Scheme};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The value of the file's `format` field.
pub const FORMAT: &str = "lamina-state";
/// The version this code writes (it reads 1 and 2).
pub const VERSION: u32 = 2;

/// What a dynamic run carries beyond the state, for a continuation (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Resume {
    /// The stepper's history and dt-halving level.
    pub stepper: Continuation,
    /// The adaptive stiffness of each contact term (its name, what it carries), in the
    /// model's term order.
    pub adaptive: Vec<(String, AdaptiveMemory)>,
}

/// The file's content.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StateFile {
    format: String,
    version: u32,
    step: usize,
    time: f64,
    nodes: usize,
    q: Vec<f64>,
    v: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    continuation: Option<ContinuationFile>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ContinuationFile {
    dt: f64,
    integrator: Scheme,
    dt_level: u32,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    newmark_acceleration: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    bdf2_previous: Option<Bdf2Previous>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    adaptive_stiffness: Vec<AdaptiveFile>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Bdf2Previous {
    q: Vec<f64>,
    v: Vec<f64>,
    dt: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct AdaptiveFile {
    term: String,
    factor: f64,
    /// `None`: `+inf` (no solve yet; JSON has no infinity).
    previous_gap: Option<f64>,
    doublings: u32,
    /// The gradient balance's factor (absent in older files: 1).
    #[serde(default = "one")]
    balance: f64,
    /// The gradient balance is done (absent in older files: false).
    #[serde(default)]
    balanced: bool,
}

fn one() -> f64 {
    1.0
}

impl ContinuationFile {
    fn new(r: &Resume) -> Self {
        let c = &r.stepper;
        Self {
            dt: c.dt,
            integrator: c.scheme,
            dt_level: c.level,
            newmark_acceleration: c.acceleration.clone(),
            bdf2_previous: (c.previous_dt > 0.0).then(|| Bdf2Previous {
                q: c.previous_q.clone(),
                v: c.previous_v.clone(),
                dt: c.previous_dt,
            }),
            adaptive_stiffness: r
                .adaptive
                .iter()
                .map(|(term, m)| AdaptiveFile {
                    term: term.clone(),
                    factor: m.factor,
                    previous_gap: m.previous_gap.is_finite().then_some(m.previous_gap),
                    doublings: m.doublings,
                    balance: m.balance,
                    balanced: m.balanced,
                })
                .collect(),
        }
    }

    fn resume(self) -> Resume {
        let (previous_q, previous_v, previous_dt) = match self.bdf2_previous {
            Some(b) => (b.q, b.v, b.dt),
            None => (Vec::new(), Vec::new(), 0.0),
        };
        Resume {
            stepper: Continuation {
                scheme: self.integrator,
                dt: self.dt,
                level: self.dt_level,
                acceleration: self.newmark_acceleration,
                previous_q,
                previous_v,
                previous_dt,
            },
            adaptive: self
                .adaptive_stiffness
                .into_iter()
                .map(|a| {
                    let m = AdaptiveMemory {
                        factor: a.factor,
                        previous_gap: a.previous_gap.unwrap_or(f64::INFINITY),
                        doublings: a.doublings,
                        balance: a.balance,
                        balanced: a.balanced,
                    };
                    (a.term, m)
                })
                .collect(),
        }
    }
}

/// The adaptive stiffness of `model`'s contact terms (name, what it carries), in term order:
/// [`Resume::adaptive`].
pub fn adaptive_memories(model: &crate::model::Model) -> Vec<(String, AdaptiveMemory)> {
    model.terms().iter().filter_map(|t| t.adaptive_stiffness().map(|a| (t.name().to_string(), a.memory()))).collect()
}

/// Write `state` to `path` (atomically), with what a continuation needs (`resume`; `None`
/// for a static run).
pub fn write_state(path: &Path, state: &State, n_nodes: usize, resume: Option<&Resume>) -> Result<(), IoError> {
    let f = StateFile {
        format: FORMAT.into(),
        version: VERSION,
        step: state.step,
        time: state.time,
        nodes: n_nodes,
        q: state.q.clone(),
        v: state.v.clone(),
        continuation: resume.map(ContinuationFile::new),
    };
    let mut text =
        serde_json::to_string(&f).map_err(|e| IoError::Write { path: path.to_path_buf(), message: e.to_string() })?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Read the state of a state file written by [`write_state`] (version 1 or 2), checking its
/// format, version and that it holds `n_nodes` nodes and `n_dofs` DOFs in all (positions
/// and velocities).
pub fn read_state(path: &Path, n_nodes: usize, n_dofs: usize) -> Result<State, IoError> {
    read_saved(path, n_nodes, n_dofs).map(|(s, _)| s)
}

/// [`read_state`], with what the file holds for a continuation (`None`: a version-1 file or
/// one of a static run).
pub fn read_saved(path: &Path, n_nodes: usize, n_dofs: usize) -> Result<(State, Option<Resume>), IoError> {
    let text = read_text(path)?;
    let bad = |message: String| IoError::Read { path: path.to_path_buf(), message };
    let f: StateFile = serde_json::from_str(&text)
        .map_err(|e| bad(format!("not a lamina state file ({e}); expected the state.json a run writes")))?;
    if f.format != FORMAT || !(1..=VERSION).contains(&f.version) {
        return Err(bad(format!(
            "format {:?} version {}: expected {FORMAT:?} version 1 or {VERSION}",
            f.format, f.version
        )));
    }
    if f.version == 1 && f.continuation.is_some() {
        return Err(bad("a version-1 file has no `continuation`".into()));
    }
    if f.nodes != n_nodes || f.q.len() != n_dofs || f.v.len() != n_dofs {
        return Err(bad(format!(
            "{} nodes ({} DOFs, {} rates), but the scene's model has {n_nodes} nodes and {n_dofs} DOFs",
            f.nodes,
            f.q.len(),
            f.v.len()
        )));
    }
    let resume = f.continuation.map(ContinuationFile::resume);
    Ok((State { time: f.time, step: f.step, q: f.q, v: f.v }, resume))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_reads_back_bit_for_bit() {
        // Values whose shortest decimals are long, subnormal, huge, negative zero.
        let q = vec![0.1 + 0.2, 1.0 / 3.0, -2.2250738585072014e-308, 5e-324, 1.7976931348623157e308, -0.0];
        let v = vec![std::f64::consts::PI, -1e-300, 123456789.12345679, 0.0, 2.0f64.sqrt(), 1e22];
        let s = State { time: 0.07, step: 7, q, v };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("state.json");
        write_state(&p, &s, 2, None).unwrap();
        let back = read_state(&p, 2, 6).unwrap();
        let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!((back.step, back.time.to_bits()), (7, 0.07f64.to_bits()));
        assert_eq!(bits(&back.q), bits(&s.q));
        assert_eq!(bits(&back.v), bits(&s.v));
        let e = read_state(&p, 3, 9).unwrap_err().to_string();
        assert!(e.contains("state.json") && e.contains("2 nodes") && e.contains("has 3 nodes"), "{e}");
        // A model with one extra DOF group (2 nodes, 6 positions, no room for more): refused.
        let e = read_state(&p, 2, 7).unwrap_err().to_string();
        assert!(e.contains("6 DOFs") && e.contains("7 DOFs"), "{e}");
    }

    /// Version 2 holds the continuation (scheme history, dt level, adaptive stiffness with a
    /// `+inf` previous gap as `null`) and reads it back exactly; version 1 (no continuation)
    /// still reads, as a state without one; other versions are refused.
    #[test]
    fn version_2_carries_the_continuation_and_version_1_still_reads() {
        let s = State { time: 0.03, step: 3, q: vec![0.1, -0.2, 1.0 / 3.0], v: vec![1e-300, 0.0, -2.5] };
        let r = Resume {
            stepper: Continuation {
                scheme: Scheme::Newmark { beta: 0.3, gamma: 0.6 },
                dt: 0.01,
                level: 2,
                acceleration: vec![9.81, -0.1 - 0.2, 0.0],
                previous_q: vec![1.0, 2.0, 3.0],
                previous_v: vec![0.5, 0.25, 1e-17],
                previous_dt: 0.0025,
            },
            adaptive: vec![
                (
                    "obstacle".into(),
                    AdaptiveMemory {
                        factor: 4.0,
                        previous_gap: 1.2345678901234567e-7,
                        doublings: 2,
                        balance: 0.25,
                        balanced: true,
                    },
                ),
                (
                    "self_contact".into(),
                    AdaptiveMemory {
                        factor: 1.0,
                        previous_gap: f64::INFINITY,
                        doublings: 0,
                        balance: 1.0,
                        balanced: false,
                    },
                ),
            ],
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("state.json");
        write_state(&p, &s, 1, Some(&r)).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("\"version\":2") && text.contains("\"previous_gap\":null"), "{text}");
        let (back, rb) = read_saved(&p, 1, 3).unwrap();
        assert_eq!(back, s);
        assert_eq!(rb.as_ref(), Some(&r));
        let gap = rb.unwrap().adaptive[0].1.previous_gap;
        assert_eq!(gap.to_bits(), 1.2345678901234567e-7f64.to_bits());
        // Version 1: the same state, no continuation.
        let v1 = r#"{"format":"lamina-state","version":1,"step":3,"time":0.03,"nodes":1,"q":[0.1,-0.2,0.3333333333333333],"v":[1e-300,0.0,-2.5]}"#;
        std::fs::write(&p, v1).unwrap();
        let (back, rb) = read_saved(&p, 1, 3).unwrap();
        assert_eq!((back, rb), (s, None));
        std::fs::write(&p, v1.replace("\"version\":1", "\"version\":3")).unwrap();
        let e = read_saved(&p, 1, 3).unwrap_err().to_string();
        assert!(e.contains("version 3: expected \"lamina-state\" version 1 or 2"), "{e}");
    }
}
