//! The manifest of an output folder: the list of files lamina wrote there, so that a later
//! run into the same folder can remove the outputs it will not rewrite (stale frames beyond
//! its own frame count, `plot.png` when plots are now off, ...) and never anything else.
//!
//! The manifest is the text file [`MANIFEST_NAME`] in the output folder: a comment line, then
//! one path per line, relative to the folder, `/`-separated. Only plain relative paths
//! without `..` are honoured (a hand-edited manifest cannot make lamina delete outside the
//! folder), and only regular files are removed (never folders or symlinks; an emptied
//! `frames/` folder, or any folder above an emptied one, is removed only when it is empty).
//!
//! A run lists, before writing anything, every file it may write together with the previous
//! manifest's files ([`begin`]), so that a run killed half-way still leaves a manifest that
//! covers everything; at its end it lists exactly the files it wrote ([`finish`]).

use super::{IoError, write_atomic};
use std::collections::BTreeSet;
use std::path::Path;

/// File name of the manifest in the output folder.
pub const MANIFEST_NAME: &str = ".lamina-outputs";

/// A path a manifest may name: relative, `/`-separated, no `..`, `.` or empty components.
fn is_safe(rel: &str) -> bool {
    !rel.is_empty()
        && !rel.starts_with('/')
        && !rel.contains('\\')
        && !rel.contains(':')
        && rel.split('/').all(|c| !c.is_empty() && c != "." && c != "..")
}

/// The files listed in `dir`'s manifest (empty if there is none or it cannot be read); unsafe
/// entries are dropped.
pub fn read(dir: &Path) -> BTreeSet<String> {
    let Ok(text) = std::fs::read_to_string(dir.join(MANIFEST_NAME)) else { return BTreeSet::new() };
    text.lines().map(str::trim).filter(|l| !l.starts_with('#') && is_safe(l)).map(String::from).collect()
}

/// Write `files` as `dir`'s manifest (atomically).
pub fn write(dir: &Path, files: &BTreeSet<String>) -> Result<(), IoError> {
    let mut s =
        String::from("# files written by lamina into this folder; a later run removes those it does not rewrite\n");
    for f in files.iter().filter(|f| is_safe(f)) {
        s.push_str(f);
        s.push('\n');
    }
    write_atomic(&dir.join(MANIFEST_NAME), s.as_bytes())
}

/// Remove from `dir` the regular files named in `remove` (safe paths only; missing files are
/// skipped), then the folders they were in if that left them empty. Returns the paths
/// removed.
pub fn remove(dir: &Path, remove: &BTreeSet<String>) -> Vec<String> {
    let mut removed = Vec::new();
    let mut parents = BTreeSet::new();
    for rel in remove.iter().filter(|r| is_safe(r)) {
        let p = dir.join(rel);
        let is_file = std::fs::symlink_metadata(&p).map(|m| m.file_type().is_file()).unwrap_or(false);
        if is_file && std::fs::remove_file(&p).is_ok() {
            removed.push(rel.clone());
            let mut rest = rel.as_str();
            while let Some((parent, _)) = rest.rsplit_once('/') {
                parents.insert(parent.to_string());
                rest = parent;
            }
        }
    }
    // Deeper folders first (`a/b` sorts after `a`).
    for parent in parents.iter().rev() {
        // Fails (and keeps the folder) unless it is empty.
        let _ = std::fs::remove_dir(dir.join(parent));
    }
    removed
}

/// Start of a run that may write the files `planned` into `dir`: list the previous
/// manifest's files and the planned ones, then remove the previous run's files that are not
/// planned. Returns the previous manifest's files.
pub fn begin(dir: &Path, planned: &BTreeSet<String>) -> Result<BTreeSet<String>, IoError> {
    let old = read(dir);
    write(dir, &old.union(planned).cloned().collect())?;
    remove(dir, &old.difference(planned).cloned().collect());
    Ok(old)
}

/// End of a run that wrote exactly `written` into `dir`, after [`begin`] returned `old` for
/// the files `planned`: remove the files of `old` and `planned` that were not written, and
/// list `written`.
pub fn finish(
    dir: &Path,
    old: &BTreeSet<String>,
    planned: &BTreeSet<String>,
    written: &BTreeSet<String>,
) -> Result<(), IoError> {
    let stale: BTreeSet<String> = old.union(planned).filter(|f| !written.contains(*f)).cloned().collect();
    remove(dir, &stale);
    write(dir, written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(v: &[&str]) -> BTreeSet<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn only_listed_regular_files_inside_the_folder_are_removed() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        std::fs::create_dir_all(dir.join("frames")).unwrap();
        for f in ["a.png", "frames/frame_00001.vtu", "mine.txt"] {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        std::fs::write(root.path().join("outside.txt"), "x").unwrap();
        std::fs::create_dir(dir.join("sub")).unwrap();
        // A hand-edited manifest naming the user's file's neighbours, a folder, a path out of
        // the folder and an absolute path: only the listed regular files inside go.
        std::fs::write(
            dir.join(MANIFEST_NAME),
            "# c\na.png\nframes/frame_00001.vtu\nsub\n../outside.txt\n/etc/passwd\n./mine.txt\n",
        )
        .unwrap();
        assert_eq!(read(&dir), set(&["a.png", "frames/frame_00001.vtu", "sub"]));
        let removed = remove(&dir, &read(&dir));
        assert_eq!(removed, vec!["a.png", "frames/frame_00001.vtu"]);
        assert!(dir.join("mine.txt").exists() && dir.join("sub").is_dir());
        assert!(root.path().join("outside.txt").exists());
        assert!(!dir.join("frames").exists(), "the emptied frames/ folder goes");
    }

    #[test]
    fn begin_and_finish_keep_the_written_files_and_list_them() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for f in ["plot.png", "keep.csv", "user.txt"] {
            std::fs::write(d.join(f), "old").unwrap();
        }
        write(d, &set(&["plot.png", "keep.csv"])).unwrap();
        let planned = set(&["keep.csv", "new.csv", "maybe.vtu"]);
        let old = begin(d, &planned).unwrap();
        assert!(!d.join("plot.png").exists(), "not planned: removed at the start");
        assert_eq!(read(d), set(&["plot.png", "keep.csv", "new.csv", "maybe.vtu"]));
        std::fs::write(d.join("new.csv"), "new").unwrap();
        std::fs::write(d.join("maybe.vtu"), "left by a run that was killed").unwrap();
        finish(d, &old, &planned, &set(&["keep.csv", "new.csv"])).unwrap();
        assert!(!d.join("maybe.vtu").exists());
        assert_eq!(read(d), set(&["keep.csv", "new.csv"]));
        assert_eq!(std::fs::read_to_string(d.join("user.txt")).unwrap(), "old");
    }
}
