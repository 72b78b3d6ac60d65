//! Files in and out: mesh readers (the DisMech/course text format and OBJ), and the writers
//! of a run's outputs (VTU frames + PVD series, CSV tables, JSON summary, PNG pictures).
//!
//! Every writer goes through [`write_atomic`]: the bytes are written to a temporary file in
//! the same folder and then renamed over the target, so a reader (or an interrupted run)
//! never sees a half-written file.
//!
//! Readers report problems as [`IoError`], always naming the file and, where it applies,
//! the 1-based line number, the offending text and what was expected.

pub mod manifest;
pub mod mesh_files;
pub mod obstacles;
pub mod plot;
pub mod raster;
pub mod render;
pub mod state_file;
pub mod table;
pub mod vtu;
pub mod vtu_read;

pub use mesh_files::{MeshFormat, parse_dismech, parse_obj, read_mesh};

use crate::mesh::MeshError;
use std::path::{Path, PathBuf};

/// Problems reading or writing a file. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The file does not exist.
    #[error("{path}: file not found")]
    NotFound {
        /// The file.
        path: PathBuf,
    },
    /// The file exists but could not be read (permissions, a folder, not UTF-8, ...).
    #[error("{path}: cannot read: {message}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's explanation.
        message: String,
    },
    /// The file holds nothing but blank lines and comments.
    #[error("{path}: file is empty (expected {expected})")]
    Empty {
        /// The file.
        path: PathBuf,
        /// What a valid file would hold.
        expected: String,
    },
    /// The extension and the content do not say which mesh format this is.
    #[error("{path}: unknown mesh format (expected a .obj file, or a DisMech text file starting with a '*Nodes' line)")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// A line that does not parse.
    #[error("{path}:{line}: malformed line '{text}': expected {expected}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Line number, 1-based.
        line: usize,
        /// The line's text (trimmed, shortened to 80 characters).
        text: String,
        /// What the line should have been.
        expected: String,
    },
    /// Node index 0 in a file whose indices are 1-based.
    #[error("{path}:{line}: node index 0 in '{text}', but indices in this file are 1-based (1..={n_nodes})")]
    ZeroIndex {
        /// The file.
        path: PathBuf,
        /// Line number, 1-based.
        line: usize,
        /// The line's text.
        text: String,
        /// Number of nodes read so far.
        n_nodes: usize,
    },
    /// A node index beyond the number of nodes.
    #[error(
        "{path}:{line}: node index {index} in '{text}' is out of range: the file has {n_nodes} nodes (1..={n_nodes})"
    )]
    IndexOutOfRange {
        /// The file.
        path: PathBuf,
        /// Line number, 1-based.
        line: usize,
        /// The line's text.
        text: String,
        /// The index as written in the file (1-based, or negative in OBJ).
        index: i64,
        /// Number of nodes.
        n_nodes: usize,
    },
    /// The mesh parsed but is not a valid triangle mesh. Node and triangle numbers in
    /// `source` are 1-based, as the file numbers its nodes (triangle k: the k-th read).
    #[error("{path}: invalid mesh: {source} (numbers 1-based, as in the file)")]
    Mesh {
        /// The file.
        path: PathBuf,
        /// What is wrong with it, numbered from 1 ([`MeshError::one_based`]).
        source: MeshError,
    },
    /// Writing an output failed.
    #[error("{path}: cannot write: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The operating system's explanation.
        message: String,
    },
}

impl IoError {
    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            IoError::NotFound { path }
            | IoError::Read { path, .. }
            | IoError::Empty { path, .. }
            | IoError::UnknownFormat { path }
            | IoError::Malformed { path, .. }
            | IoError::ZeroIndex { path, .. }
            | IoError::IndexOutOfRange { path, .. }
            | IoError::Mesh { path, .. }
            | IoError::Write { path, .. } => path,
        }
    }
}

/// Write `bytes` to `path` atomically: into a temporary file in the same folder (created if
/// missing), then renamed over `path`. A reader, or a run that is interrupted or fails,
/// sees the old file or the new one, never a part of one. (No fsync: a power loss may lose
/// the latest outputs, which a rerun recreates.)
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    write_atomic_impl(path, bytes)
}

/// Format a real number for text outputs: plain decimals for 1e-5 <= |v| < 1e15 (and 0),
/// exponent form otherwise; always the shortest form that reads back to the same `f64`.
pub fn fmt_real(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if (1e-5..1e15).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn write_atomic_impl(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    use std::io::Write;
    let err = |e: std::io::Error| IoError::Write { path: path.to_path_buf(), message: e.to_string() };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(err)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(e));
    }
    Ok(())
}

/// Read a whole (UTF-8) text file, mapping "not found" and other failures to [`IoError`].
pub fn read_text(path: &Path) -> Result<String, IoError> {
    match std::fs::read(path) {
        Ok(bytes) => String::from_utf8(bytes)
            .map_err(|e| IoError::Read { path: path.to_path_buf(), message: format!("not UTF-8 text ({e})") }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(IoError::NotFound { path: path.to_path_buf() }),
        Err(e) => Err(IoError::Read { path: path.to_path_buf(), message: e.to_string() }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_atomic_replaces_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub").join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn write_into_a_file_as_folder_fails_with_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("file");
        std::fs::write(&f, "x").unwrap();
        let e = write_atomic(&f.join("inner.txt"), b"y").unwrap_err();
        assert!(e.to_string().contains("inner.txt"), "{e}");
    }
}
