//! Where in the input a problem is: file, line and column of a dotted key, or the `--set`
//! override it came from.

use super::SceneError;
use std::fmt;
use std::path::{Path, PathBuf};

/// Where in the input a problem is: a file (with line and column when known), or an
/// override given on the command line.
#[derive(Clone, Debug, PartialEq)]
pub struct Location {
    /// The scene or mesh file.
    pub file: PathBuf,
    /// Line (1-based).
    pub line: Option<usize>,
    /// Column (1-based).
    pub column: Option<usize>,
    /// The `--set` argument the problem comes from.
    pub set: Option<String>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
            if let Some(c) = self.column {
                write!(f, ":{c}")?;
            }
        }
        if let Some(s) = &self.set {
            write!(f, " (--set {s})")?;
        }
        Ok(())
    }
}

/// 1-based line and column of byte `offset` in `text`.
pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

pub(super) fn parse_error(text: &str, path: &Path, e: &toml::de::Error) -> SceneError {
    let (line, column) = match e.span() {
        Some(s) => {
            let (l, c) = line_col(text, s.start);
            (Some(l), Some(c))
        }
        None => (None, None),
    };
    SceneError::Parse {
        location: Box::new(Location { file: path.to_path_buf(), line, column, set: None }),
        message: e.message().trim().to_string(),
    }
}

/// Finds where a dotted key is in the scene text (for messages about values).
pub(super) struct KeyLocator<'a> {
    pub(super) path: &'a Path,
    text: &'a str,
    doc: Option<toml_edit::ImDocument<&'a str>>,
    overrides: &'a [String],
}

impl<'a> KeyLocator<'a> {
    pub(super) fn new(path: &'a Path, text: &'a str, overrides: &'a [String]) -> Self {
        Self { path, text, doc: toml_edit::ImDocument::parse(text).ok(), overrides }
    }

    pub(super) fn locate(&self, key: &str) -> Location {
        let mut loc = Location { file: self.path.to_path_buf(), line: None, column: None, set: None };
        // The most specific override that set this key or a parent of it.
        if let Some(o) = self.overrides.iter().rev().find(|o| {
            let k = o.split_once('=').map(|(k, _)| k.trim()).unwrap_or("");
            key == k || key.starts_with(&format!("{k}.")) || k.starts_with(&format!("{key}."))
        }) {
            loc.set = Some(o.clone());
            return loc;
        }
        let Some(doc) = &self.doc else { return loc };
        use toml_edit::{Item, Value};
        enum Node<'d> {
            Table(&'d toml_edit::Table),
            Item(&'d Item),
            Value(&'d Value),
        }
        let mut node = Node::Table(doc.as_table());
        let mut best: Option<std::ops::Range<usize>> = None;
        for part in key.split('.') {
            let table = match &node {
                Node::Table(t) => Some(*t),
                Node::Item(Item::Table(t)) => Some(t),
                _ => None,
            };
            let value = match &node {
                Node::Value(v) => Some(*v),
                Node::Item(Item::Value(v)) => Some(v),
                _ => None,
            };
            let next = if let Some(t) = table {
                if let Some(r) = t.key(part).and_then(|k| k.span()) {
                    best = Some(r);
                }
                t.get(part).map(Node::Item)
            } else if let Some(Value::InlineTable(t)) = value {
                if let Some(r) = t.key(part).and_then(|k| k.span()) {
                    best = Some(r);
                }
                t.get(part).map(Node::Value)
            } else if let Some(Value::Array(a)) = value {
                part.parse::<usize>().ok().and_then(|i| a.get(i)).map(|v| {
                    best = v.span().or(best.clone());
                    Node::Value(v)
                })
            } else if let Node::Item(Item::ArrayOfTables(a)) = &node {
                part.parse::<usize>().ok().and_then(|i| a.get(i)).map(|t| {
                    best = t
                        .span()
                        .or_else(|| t.iter().next().and_then(|(k, _)| t.key(k)).and_then(|k| k.span()))
                        .or(best.clone());
                    Node::Table(t)
                })
            } else {
                None
            };
            match next {
                Some(n) => node = n,
                None => break,
            }
        }
        if let Some(r) = best {
            let (l, c) = line_col(self.text, r.start);
            loc.line = Some(l);
            loc.column = Some(c);
        }
        loc
    }

    pub(super) fn invalid(&self, key: &str, message: impl Into<String>) -> SceneError {
        SceneError::Invalid { location: Box::new(self.locate(key)), key: key.into(), message: message.into() }
    }
}
