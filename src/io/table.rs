//! CSV tables (`trajectory.csv`, `energy.csv`, `reactions.csv`) kept in memory and rewritten atomically on
//! [`CsvTable::flush`], so the file on disk always holds whole rows.

use super::{IoError, write_atomic};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A CSV file with a fixed header.
#[derive(Clone, Debug)]
pub struct CsvTable {
    path: PathBuf,
    columns: usize,
    text: String,
    rows: usize,
    dirty: bool,
}

/// One CSV cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Cell<'a> {
    /// An integer (step, node id, iteration count).
    Int(u64),
    /// A real number, written in shortest round-trip form.
    Real(f64),
    /// A label (a group name), written as is: it must not contain commas, quotes or line
    /// breaks (those are replaced by `_`).
    Text(&'a str),
    /// No value (a quantity that does not exist for this row): an empty field.
    Empty,
}

impl From<usize> for Cell<'_> {
    fn from(v: usize) -> Self {
        Cell::Int(v as u64)
    }
}

impl From<f64> for Cell<'_> {
    fn from(v: f64) -> Self {
        Cell::Real(v)
    }
}

impl CsvTable {
    /// A table for `path` with the given column names (written on the first flush).
    pub fn new(path: impl Into<PathBuf>, header: &[&str]) -> Self {
        let mut text = header.join(",");
        text.push('\n');
        Self { path: path.into(), columns: header.len(), text, rows: 0, dirty: true }
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of data rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Append a row (its length should match the header; extra cells are dropped, missing
    /// ones left empty).
    pub fn push(&mut self, cells: &[Cell]) {
        for i in 0..self.columns {
            if i > 0 {
                self.text.push(',');
            }
            match cells.get(i) {
                Some(Cell::Int(v)) => {
                    let _ = write!(self.text, "{v}");
                }
                Some(Cell::Real(v)) => self.text.push_str(&super::fmt_real(*v)),
                Some(Cell::Text(s)) => {
                    self.text.extend(s.chars().map(|c| if matches!(c, ',' | '"' | '\n' | '\r') { '_' } else { c }))
                }
                Some(Cell::Empty) | None => {}
            }
        }
        self.text.push('\n');
        self.rows += 1;
        self.dirty = true;
    }

    /// The CSV text.
    pub fn as_str(&self) -> &str {
        &self.text
    }

    /// Write the table to its file (atomically) if rows were added since the last flush.
    pub fn flush(&mut self) -> Result<(), IoError> {
        if self.dirty {
            write_atomic(&self.path, self.text.as_bytes())?;
            self.dirty = false;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_through_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = CsvTable::new(dir.path().join("trajectory.csv"), &["step", "t", "node", "x", "y", "z"]);
        t.push(&[1usize.into(), 0.01.into(), 3usize.into(), 0.005.into(), (-1e-20).into(), (-0.25).into()]);
        t.flush().unwrap();
        let s = std::fs::read_to_string(dir.path().join("trajectory.csv")).unwrap();
        assert_eq!(s, "step,t,node,x,y,z\n1,0.01,3,0.005,-1e-20,-0.25\n");
        let back: Vec<f64> = s.lines().nth(1).unwrap().split(',').map(|x| x.parse().unwrap()).collect();
        assert_eq!(back, vec![1.0, 0.01, 3.0, 0.005, -1e-20, -0.25]);
    }

    #[test]
    fn empty_cells_are_empty_fields() {
        let mut t = CsvTable::new("unused.csv", &["step", "newton_iterations", "residual"]);
        t.push(&[0usize.into(), Cell::Empty, Cell::Empty]);
        t.push(&[1usize.into(), 4usize.into(), 1e-9.into()]);
        assert_eq!(t.as_str(), "step,newton_iterations,residual\n0,,\n1,4,1e-9\n");
    }

    #[test]
    fn text_cells_are_written_as_is_without_separators() {
        let mut t = CsvTable::new("unused.csv", &["step", "group", "fz"]);
        t.push(&[3usize.into(), Cell::Text("boundary.fix.0"), 0.5.into()]);
        t.push(&[4usize.into(), Cell::Text("a,b\"c\nd"), Cell::Empty]);
        assert_eq!(t.as_str(), "step,group,fz\n3,boundary.fix.0,0.5\n4,a_b_c_d,\n");
    }
}
