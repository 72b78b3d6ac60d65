//! Mesh file readers and writers: the DisMech/course text format and Wavefront OBJ.
//!
//! **DisMech text format** (as used by DisMech / Py-DiSMech and the course):
//! ```text
//! *Nodes
//! 0,0,0
//! 0.00125,0.0021650635094611,0
//! ...
//! *Triangles
//! 1,2,3
//! ...
//! ```
//! Node lines are `x,y,z` in m; triangle lines are three **1-based** node indices. Section
//! headers are case-insensitive; values may be separated by commas and/or spaces; blank
//! lines, `#` comment lines, trailing spaces and CRLF line ends are accepted.
//!
//! **OBJ**: `v x y z [w]` lines (m, `w` ignored) and `f` lines with 1-based indices, negative
//! (relative: `-1` is the last vertex so far) indices and the `v/vt`, `v//vn`, `v/vt/vn`
//! forms (texture and normal indices are ignored). A face with more than three vertices is
//! **fan-triangulated** from its first vertex (`[a, b, c, d] -> [a, b, c], [a, c, d]`),
//! which is exact for convex planar polygons. Other OBJ statements (`vt`, `vn`, `o`, `g`,
//! `s`, `usemtl`, `mtllib`, `l`, ...) are ignored; a line that is no OBJ statement at all is
//! an error.
//!
//! Both readers validate the result with [`TriMesh::new`]; a mesh error about a triangle or
//! node names its line in the file. They do not orient triangles consistently: that is
//! [`TriMesh::orient_consistently`]'s job (the scene builder calls it and reports flips).
//!
//! The OBJ reader is hand-written rather than `tobj`'s: tobj's `LoadError` variants
//! (`PositionParseError`, `FaceParseError`, `FaceVertexOutOfBounds`, ...) carry no line, text
//! or index, where every error here names the file, the line, its text and what was expected.

use super::{IoError, read_text};
use crate::mesh::{MeshError, TriMesh};
use nalgebra::Vector3;
use std::fmt::Write as _;
use std::path::Path;

/// The mesh file formats lamina reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// The DisMech/course text format (`*Nodes`, `*Triangles`, 1-based).
    Dismech,
    /// Wavefront OBJ.
    Obj,
}

impl MeshFormat {
    /// The format of a file: `.obj` by extension; otherwise by its first statement (`*...`
    /// for DisMech; `v`, `f`, `o`, ... for OBJ).
    pub fn detect(path: &Path, text: &str) -> Option<Self> {
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")) {
            return Some(MeshFormat::Obj);
        }
        let first = text.lines().map(str::trim).find(|l| !l.is_empty() && !l.starts_with('#'))?;
        if first.starts_with('*') {
            return Some(MeshFormat::Dismech);
        }
        let word = first.split_whitespace().next().unwrap_or("");
        matches!(word, "v" | "vt" | "vn" | "f" | "o" | "g" | "s" | "mtllib" | "usemtl").then_some(MeshFormat::Obj)
    }
}

/// Read a triangle mesh from a file, choosing the format with [`MeshFormat::detect`].
pub fn read_mesh(path: &Path) -> Result<TriMesh, IoError> {
    let text = read_text(path)?;
    if text.lines().all(|l| l.trim().is_empty() || l.trim().starts_with('#')) {
        return Err(IoError::Empty {
            path: path.to_path_buf(),
            expected: "a mesh: '*Nodes'/'*Triangles' blocks, or OBJ 'v'/'f' lines".into(),
        });
    }
    match MeshFormat::detect(path, &text) {
        Some(MeshFormat::Dismech) => parse_dismech(&text, path),
        Some(MeshFormat::Obj) => parse_obj(&text, path),
        None => Err(IoError::UnknownFormat { path: path.to_path_buf() }),
    }
}

/// Shorten a line for an error message.
fn excerpt(line: &str) -> String {
    let t = line.trim();
    if t.chars().count() > 80 { format!("{}...", t.chars().take(77).collect::<String>()) } else { t.to_string() }
}

/// A parsed triangle before index checks: the indices as written, and the line.
struct RawFace {
    indices: Vec<i64>,
    line: usize,
}

/// Parse a finite coordinate.
fn coordinate(tok: &str) -> Option<f64> {
    tok.parse::<f64>().ok().filter(|v| v.is_finite())
}

/// Parse the DisMech/course text format (see the module docs). `path` is only used in errors.
pub fn parse_dismech(text: &str, path: &Path) -> Result<TriMesh, IoError> {
    #[derive(PartialEq)]
    enum Section {
        None,
        Nodes,
        Triangles,
    }
    let mut section = Section::None;
    let mut positions = Vec::new();
    let mut node_lines = Vec::new();
    let mut faces: Vec<RawFace> = Vec::new();
    let malformed = |line: usize, raw: &str, expected: &str| IoError::Malformed {
        path: path.to_path_buf(),
        line,
        text: excerpt(raw),
        expected: expected.into(),
    };
    let mut any = false;
    for (i, raw) in text.lines().enumerate() {
        let lineno = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        any = true;
        if let Some(name) = l.strip_prefix('*') {
            section = match name.trim().to_ascii_lowercase().as_str() {
                "nodes" => Section::Nodes,
                "triangles" => Section::Triangles,
                _ => return Err(malformed(lineno, raw, "a section header '*Nodes' or '*Triangles'")),
            };
            continue;
        }
        let toks: Vec<&str> = l.split(|c: char| c == ',' || c.is_whitespace()).filter(|t| !t.is_empty()).collect();
        match section {
            Section::None => {
                return Err(malformed(lineno, raw, "a '*Nodes' section header before the first data line"));
            }
            Section::Nodes => {
                let xyz: Option<Vec<f64>> = toks.iter().map(|t| coordinate(t)).collect();
                match xyz {
                    Some(v) if v.len() == 3 => {
                        positions.push(Vector3::new(v[0], v[1], v[2]));
                        node_lines.push(lineno);
                    }
                    _ => return Err(malformed(lineno, raw, "a node line 'x,y,z': three finite numbers (m)")),
                }
            }
            Section::Triangles => {
                let idx: Option<Vec<i64>> = toks.iter().map(|t| t.parse::<i64>().ok()).collect();
                match idx {
                    Some(v) if v.len() == 3 => faces.push(RawFace { indices: v, line: lineno }),
                    _ => {
                        return Err(malformed(
                            lineno,
                            raw,
                            "a triangle line 'i,j,k': three 1-based integer node indices",
                        ));
                    }
                }
            }
        }
    }
    if !any {
        return Err(IoError::Empty { path: path.to_path_buf(), expected: "'*Nodes' and '*Triangles' blocks".into() });
    }
    let n = positions.len();
    let lines_of = |text: &str, line: usize| excerpt(text.lines().nth(line - 1).unwrap_or(""));
    let mut triangles = Vec::with_capacity(faces.len());
    let mut tri_lines = Vec::with_capacity(faces.len());
    for f in &faces {
        let mut tri = [0usize; 3];
        for (k, &ix) in f.indices.iter().enumerate() {
            if ix == 0 {
                return Err(IoError::ZeroIndex {
                    path: path.to_path_buf(),
                    line: f.line,
                    text: lines_of(text, f.line),
                    n_nodes: n,
                });
            }
            if ix < 0 || ix as u64 > n as u64 {
                return Err(IoError::IndexOutOfRange {
                    path: path.to_path_buf(),
                    line: f.line,
                    text: lines_of(text, f.line),
                    index: ix,
                    n_nodes: n,
                });
            }
            tri[k] = ix as usize - 1;
        }
        triangles.push(tri);
        tri_lines.push(f.line);
    }
    build(positions, triangles, path, &node_lines, &tri_lines)
}

/// Statements of the OBJ format that carry nothing lamina uses.
const OBJ_IGNORED: &[&str] = &[
    "vt",
    "vn",
    "vp",
    "o",
    "g",
    "s",
    "usemtl",
    "mtllib",
    "l",
    "p",
    "cstype",
    "deg",
    "bmat",
    "step",
    "curv",
    "curv2",
    "surf",
    "parm",
    "trim",
    "hole",
    "scrv",
    "sp",
    "end",
    "con",
    "mg",
    "bevel",
    "c_interp",
    "d_interp",
    "lod",
    "usemap",
    "maplib",
    "shadow_obj",
    "trace_obj",
    "ctech",
    "stech",
];

/// Parse Wavefront OBJ (see the module docs). `path` is only used in errors.
pub fn parse_obj(text: &str, path: &Path) -> Result<TriMesh, IoError> {
    let mut positions = Vec::new();
    let mut node_lines = Vec::new();
    let mut triangles = Vec::new();
    let mut tri_lines = Vec::new();
    // Faces are resolved at the end (positive indices may refer to later vertices).
    let mut faces: Vec<RawFace> = Vec::new();
    let malformed = |line: usize, raw: &str, expected: &str| IoError::Malformed {
        path: path.to_path_buf(),
        line,
        text: excerpt(raw),
        expected: expected.into(),
    };
    for (i, raw) in text.lines().enumerate() {
        let lineno = i + 1;
        let l = raw.split('#').next().unwrap_or("").trim();
        if l.is_empty() {
            continue;
        }
        let mut toks = l.split_whitespace();
        let word = toks.next().unwrap_or("");
        match word {
            "v" => {
                let xyz: Option<Vec<f64>> = toks.map(coordinate).collect();
                match xyz {
                    Some(v) if v.len() == 3 || v.len() == 4 => {
                        positions.push(Vector3::new(v[0], v[1], v[2]));
                        node_lines.push(lineno);
                    }
                    _ => return Err(malformed(lineno, raw, "a vertex 'v x y z [w]' with finite numbers (m)")),
                }
            }
            "f" => {
                let mut idx = Vec::new();
                for t in toks {
                    let first = t.split('/').next().unwrap_or("");
                    let Ok(mut ix) = first.parse::<i64>() else {
                        return Err(malformed(
                            lineno,
                            raw,
                            "a face 'f a b c ...' of integer vertex indices (forms a, a/t, a//n, a/t/n)",
                        ));
                    };
                    if ix < 0 {
                        // Relative to the vertices defined so far; keep the written value on error.
                        let abs = positions.len() as i64 + ix + 1;
                        if abs < 1 {
                            return Err(IoError::IndexOutOfRange {
                                path: path.to_path_buf(),
                                line: lineno,
                                text: excerpt(raw),
                                index: ix,
                                n_nodes: positions.len(),
                            });
                        }
                        ix = abs;
                    }
                    idx.push(ix);
                }
                if idx.len() < 3 {
                    return Err(malformed(lineno, raw, "a face with at least 3 vertices"));
                }
                faces.push(RawFace { indices: idx, line: lineno });
            }
            w if OBJ_IGNORED.contains(&w) => {}
            _ => return Err(malformed(lineno, raw, "an OBJ statement ('v x y z', 'f a b c', 'vt', 'vn', 'o', ...)")),
        }
    }
    if positions.is_empty() && faces.is_empty() {
        return Err(IoError::Empty { path: path.to_path_buf(), expected: "OBJ 'v' and 'f' lines".into() });
    }
    let n = positions.len();
    for f in &faces {
        let mut v = Vec::with_capacity(f.indices.len());
        for &ix in &f.indices {
            let text = excerpt(text.lines().nth(f.line - 1).unwrap_or(""));
            if ix == 0 {
                return Err(IoError::ZeroIndex { path: path.to_path_buf(), line: f.line, text, n_nodes: n });
            }
            if ix as u64 > n as u64 {
                return Err(IoError::IndexOutOfRange {
                    path: path.to_path_buf(),
                    line: f.line,
                    text,
                    index: ix,
                    n_nodes: n,
                });
            }
            v.push(ix as usize - 1);
        }
        for k in 1..v.len() - 1 {
            triangles.push([v[0], v[k], v[k + 1]]);
            tri_lines.push(f.line);
        }
    }
    build(positions, triangles, path, &node_lines, &tri_lines)
}

/// Validate, attaching the file and, for element errors, the line of the element.
fn build(
    positions: Vec<Vector3<f64>>,
    triangles: Vec<[usize; 3]>,
    path: &Path,
    node_lines: &[usize],
    tri_lines: &[usize],
) -> Result<TriMesh, IoError> {
    TriMesh::new(positions, triangles).map_err(|source| {
        let line = match &source {
            MeshError::NonFiniteCoordinate { node, .. } => node_lines.get(*node).copied(),
            MeshError::RepeatedNode { triangle, .. }
            | MeshError::Degenerate { triangle, .. }
            | MeshError::NodeOutOfRange { triangle, .. } => tri_lines.get(*triangle).copied(),
            MeshError::DuplicateTriangle { second, .. } => tri_lines.get(*second).copied(),
            MeshError::NonManifoldEdge { triangles, .. } => triangles.get(2).and_then(|t| tri_lines.get(*t)).copied(),
            _ => None,
        };
        let path = match line {
            Some(l) => std::path::PathBuf::from(format!("{}:{l}", path.display())),
            None => path.to_path_buf(),
        };
        IoError::Mesh { path, source: source.one_based() }
    })
}

/// The mesh with positions `q` (m, 3 per node; `None` for the mesh's own) in the DisMech text
/// format (1-based indices).
pub fn to_dismech_string(mesh: &TriMesh, q: Option<&[f64]>) -> String {
    let mut s = String::from("*Nodes\n");
    for i in 0..mesh.n_nodes() {
        let p = node_position(mesh, q, i);
        let _ = writeln!(s, "{},{},{}", p[0], p[1], p[2]);
    }
    s.push_str("*Triangles\n");
    for t in &mesh.triangles {
        let _ = writeln!(s, "{},{},{}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

/// The mesh with positions `q` (m; `None` for the mesh's own) as OBJ text.
pub fn to_obj_string(mesh: &TriMesh, q: Option<&[f64]>) -> String {
    let mut s = String::from("# written by lamina\n");
    for i in 0..mesh.n_nodes() {
        let p = node_position(mesh, q, i);
        let _ = writeln!(s, "v {} {} {}", p[0], p[1], p[2]);
    }
    for t in &mesh.triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

fn node_position(mesh: &TriMesh, q: Option<&[f64]>, i: usize) -> [f64; 3] {
    match q {
        Some(q) if q.len() >= 3 * (i + 1) => [q[3 * i], q[3 * i + 1], q[3 * i + 2]],
        _ => mesh.positions[i].into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Topology;
    use std::path::PathBuf;

    fn shared(name: &str) -> Option<PathBuf> {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes").join(name);
        if p.exists() {
            Some(p)
        } else {
            eprintln!("skipped: mesh not present: {} (kept outside the repository)", p.display());
            None
        }
    }

    fn p() -> &'static Path {
        Path::new("m.txt")
    }

    #[test]
    fn reads_the_dismech_shell_cantilever_mesh() {
        let Some(path) = shared("equilateral_mesh_40.txt") else { return };
        let mut m = read_mesh(&path).unwrap();
        assert_eq!(m.n_nodes(), 451);
        assert_eq!(m.triangles.len(), 809);
        assert_eq!(m.triangles[0], [65, 53, 64]);
        assert_eq!(m.positions[1], Vector3::new(0.00125, 0.0021650635094611, 0.0));
        let xmax = m.positions.iter().map(|p| p.x).fold(f64::MIN, f64::max);
        assert_eq!(xmax, 0.10125);
        m.orient_consistently().unwrap();
        let t = Topology::new(&m).unwrap();
        assert_eq!(t.edges.len(), 451 + 809 - 1, "a disk: V - E + F = 1");
    }

    #[test]
    fn reads_the_random_square_plate_mesh() {
        let Some(path) = shared("random_mesh_30.txt") else { return };
        let m = read_mesh(&path).unwrap();
        assert_eq!(m.n_nodes(), 1094);
        assert_eq!(m.triangles.len(), 2066);
        let area: f64 = (0..m.triangles.len()).map(|t| m.triangle_area(t)).sum();
        assert!((area - 0.01).abs() < 1e-12, "area {area}");
    }

    #[test]
    fn dismech_tolerates_crlf_blank_lines_spaces_and_comments() {
        let text = "\r\n# plate\r\n*nodes\r\n 0, 0, 0 \r\n1 0 0\r\n\r\n0,1,0\r\n*TRIANGLES\r\n1, 2,3\r\n\r\n";
        let m = parse_dismech(text, p()).unwrap();
        assert_eq!(m.positions[1], Vector3::new(1.0, 0.0, 0.0));
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn dismech_errors_name_the_line_and_what_was_expected() {
        let e = parse_dismech("*Nodes\n0,0,0\n1,0\n", p()).unwrap_err();
        assert!(matches!(e, IoError::Malformed { line: 3, .. }), "{e}");
        assert!(e.to_string().contains("m.txt:3: malformed line '1,0'"), "{e}");
        let e = parse_dismech("*Nodes\n0,0,nan\n", p()).unwrap_err();
        assert!(matches!(e, IoError::Malformed { line: 2, .. }), "{e}");
        let e = parse_dismech("0,0,0\n", p()).unwrap_err();
        assert!(e.to_string().contains("'*Nodes' section header"), "{e}");
        let e = parse_dismech("*Nodes\n*Edges\n", p()).unwrap_err();
        assert!(matches!(e, IoError::Malformed { line: 2, .. }), "{e}");
        let e = parse_dismech("*Nodes\n0,0,0\n1,0,0\n0,1,0\n*Triangles\n0,1,2\n", p()).unwrap_err();
        assert!(matches!(e, IoError::ZeroIndex { line: 6, n_nodes: 3, .. }), "{e}");
        assert!(e.to_string().contains("1-based"), "{e}");
        let e = parse_dismech("*Nodes\n0,0,0\n1,0,0\n0,1,0\n*Triangles\n1,2,4\n", p()).unwrap_err();
        assert!(matches!(e, IoError::IndexOutOfRange { line: 6, index: 4, n_nodes: 3, .. }), "{e}");
        let e = parse_dismech("*Nodes\n0,0,0\n1,0,0\n0,1,0\n*Triangles\n1,2,2.5\n", p()).unwrap_err();
        assert!(matches!(e, IoError::Malformed { line: 6, .. }), "{e}");
        let e = parse_dismech("\n  \n", p()).unwrap_err();
        assert!(matches!(e, IoError::Empty { .. }), "{e}");
    }

    #[test]
    fn mesh_validation_errors_carry_the_file_and_line() {
        // Degenerate (collinear) triangle on line 7.
        let text = "*Nodes\n0,0,0\n1,0,0\n0,1,0\n2,0,0\n*Triangles\n1,2,3\n1,2,4\n";
        let e = parse_dismech(text, p()).unwrap_err();
        assert!(matches!(e, IoError::Mesh { source: MeshError::Degenerate { triangle: 2, .. }, .. }), "{e}");
        // Numbered as in the file: the second triangle, nodes 1, 2, 4 as written on line 8.
        assert!(e.to_string().starts_with("m.txt:8: invalid mesh: triangle 2 = [1, 2, 4] is degenerate"), "{e}");
        assert!(e.to_string().ends_with("(numbers 1-based, as in the file)"), "{e}");
        // Three triangles on edge (1, 2).
        let text = "*Nodes\n0,0,0\n1,0,0\n0,1,0\n0,-1,0\n0.5,0.5,1\n*Triangles\n1,2,3\n2,1,4\n1,2,5\n";
        let e = parse_dismech(text, p()).unwrap_err();
        assert!(matches!(e, IoError::Mesh { source: MeshError::NonManifoldEdge { a: 1, b: 2, .. }, .. }), "{e}");
        assert!(e.to_string().contains("non-manifold"), "{e}");
    }

    #[test]
    fn obj_forms_negative_indices_and_polygons() {
        let text = "# square\nmtllib x.mtl\no sq\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0\nvt 0 0\nvn 0 0 1\n\
                    s off\nf 1/1/1 2/1/1 3//1 4/1\n";
        let m = parse_obj(text, Path::new("a.obj")).unwrap();
        assert_eq!(m.n_nodes(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]], "fan-triangulated quad");
        let m = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n", Path::new("a.obj")).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
        let e = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 -2 -1\n", Path::new("a.obj")).unwrap_err();
        assert!(matches!(e, IoError::IndexOutOfRange { line: 4, index: -4, .. }), "{e}");
        let e = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", Path::new("a.obj")).unwrap_err();
        assert!(matches!(e, IoError::ZeroIndex { line: 4, .. }), "{e}");
        let e = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", Path::new("a.obj")).unwrap_err();
        assert!(matches!(e, IoError::IndexOutOfRange { line: 4, index: 9, n_nodes: 3, .. }), "{e}");
        let e = parse_obj("v 0 0 0\nv 1 x 0\n", Path::new("a.obj")).unwrap_err();
        assert!(matches!(e, IoError::Malformed { line: 2, .. }), "{e}");
        let e = parse_obj("v 0 0 0\nhello\n", Path::new("a.obj")).unwrap_err();
        assert!(matches!(e, IoError::Malformed { line: 2, .. }), "{e}");
        let e = parse_obj("v 0 0 0\nv 1 0 0\nf 1 2\n", Path::new("a.obj")).unwrap_err();
        assert!(matches!(e, IoError::Malformed { line: 3, .. }), "{e}");
    }

    #[test]
    fn read_mesh_dispatches_and_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let m = crate::mesh::generate::rectangle(3, 3, 0.2, 0.1, Default::default()).unwrap();
        let a = dir.path().join("m.obj");
        std::fs::write(&a, to_obj_string(&m, None)).unwrap();
        assert_eq!(read_mesh(&a).unwrap(), m);
        let b = dir.path().join("m.dat");
        std::fs::write(&b, to_dismech_string(&m, None)).unwrap();
        assert_eq!(read_mesh(&b).unwrap(), m);
        // OBJ content without the extension is recognised too.
        let c = dir.path().join("m.mesh");
        std::fs::write(&c, to_obj_string(&m, None).replace("# written by lamina\n", "")).unwrap();
        assert_eq!(read_mesh(&c).unwrap(), m);
        let d = dir.path().join("junk.txt");
        std::fs::write(&d, "hello\n").unwrap();
        assert!(matches!(read_mesh(&d).unwrap_err(), IoError::UnknownFormat { .. }));
        let e = read_mesh(&dir.path().join("nope.txt")).unwrap_err();
        assert!(matches!(e, IoError::NotFound { .. }) && e.to_string().contains("nope.txt: file not found"), "{e}");
        let f = dir.path().join("empty.obj");
        std::fs::write(&f, "").unwrap();
        assert!(matches!(read_mesh(&f).unwrap_err(), IoError::Empty { .. }));
    }
}
