//! The state file `state.json`: the state a run ended in (positions, velocities, step and
//! time), written at the end of every run (completed, failed: the last converged step, or
//! interrupted), and read back by `initial.state` to continue from it.
//!
//! Format (JSON, one object): `{"format": "lamina-state", "version": 1, "step": k, "time": t,
//! "nodes": N, "q": [every DOF], "v": [their rates]}`: `q[3i + c]` = coordinate c of node i
//! (0-based, m; velocities m/s), then the model's other DOF groups ([`crate::dofs`], e.g. one
//! edge rotation per edge, rad). Numbers are written in shortest round-trip form and read back
//! exactly, so a state read back is the written one bit for bit.

use super::{IoError, read_text, write_atomic};
use crate::model::State;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The value of the file's `format` field.
pub const FORMAT: &str = "lamina-state";
/// The version this code writes and reads.
pub const VERSION: u32 = 1;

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
}

/// Write `state` to `path` (atomically).
pub fn write_state(path: &Path, state: &State, n_nodes: usize) -> Result<(), IoError> {
    let f = StateFile {
        format: FORMAT.into(),
        version: VERSION,
        step: state.step,
        time: state.time,
        nodes: n_nodes,
        q: state.q.clone(),
        v: state.v.clone(),
    };
    let mut text =
        serde_json::to_string(&f).map_err(|e| IoError::Write { path: path.to_path_buf(), message: e.to_string() })?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Read a state file written by [`write_state`], checking its format, version and that it
/// holds `n_nodes` nodes and `n_dofs` DOFs in all (positions and velocities).
pub fn read_state(path: &Path, n_nodes: usize, n_dofs: usize) -> Result<State, IoError> {
    let text = read_text(path)?;
    let bad = |message: String| IoError::Read { path: path.to_path_buf(), message };
    let f: StateFile = serde_json::from_str(&text)
        .map_err(|e| bad(format!("not a lamina state file ({e}); expected the state.json a run writes")))?;
    if f.format != FORMAT || f.version != VERSION {
        return Err(bad(format!("format {:?} version {}: expected {FORMAT:?} version {VERSION}", f.format, f.version)));
    }
    if f.nodes != n_nodes || f.q.len() != n_dofs || f.v.len() != n_dofs {
        return Err(bad(format!(
            "{} nodes ({} DOFs, {} rates), but the scene's model has {n_nodes} nodes and {n_dofs} DOFs",
            f.nodes,
            f.q.len(),
            f.v.len()
        )));
    }
    Ok(State { time: f.time, step: f.step, q: f.q, v: f.v })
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
        write_state(&p, &s, 2).unwrap();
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
}
