//! VTU frames read back by real readers: the `vtkio` crate (always) and Python's meshio (when
//! `python3 -c "import meshio"` works; skipped with a message otherwise). Each format
//! (`binary`, `compressed`, `ascii`) must give back the written positions, displacements,
//! velocities, cell fields and connectivity exactly (f64 bit for bit: all three encodings are
//! lossless).

use lamina::io::vtu::{VtuFormat, vtu_string};
use std::path::Path;
use vtkio::model::{Attribute, DataSet, IOBuffer, Piece, VertexNumbers};

/// A frame large enough that the point arrays span two zlib blocks (41 x 41 nodes: 40344
/// bytes of positions > 32768), with values that are not short decimals.
struct Frame {
    triangles: Vec<[usize; 3]>,
    q0: Vec<f64>,
    q: Vec<f64>,
    v: Vec<f64>,
    cells: Vec<(String, Vec<f64>)>,
}

fn frame() -> Frame {
    let m = lamina::mesh::generate::rectangle(41, 41, 0.2, 0.1, Default::default()).unwrap();
    let q0 = m.dofs();
    let q: Vec<f64> = q0.iter().enumerate().map(|(i, x)| x + 1e-3 * ((i as f64) * 0.37).sin()).collect();
    let v: Vec<f64> = (0..q.len()).map(|i| (i as f64 / 7.0).cos() / 3.0).collect();
    let cells = vec![
        ("stretch_energy_density".to_string(), (0..m.triangles.len()).map(|t| (t as f64).sqrt() * 1e-3).collect()),
        ("bend_energy_density".to_string(), (0..m.triangles.len()).map(|t| 1.0 / (t as f64 + 3.0)).collect()),
    ];
    Frame { triangles: m.triangles.clone(), q0, q, v, cells }
}

fn write(dir: &Path, f: &Frame, format: VtuFormat) -> std::path::PathBuf {
    let p = dir.join(format!("{format:?}.vtu").to_lowercase());
    std::fs::write(&p, vtu_string(&f.triangles, &f.q0, &f.q, &f.v, &f.cells, format)).unwrap();
    p
}

fn f64s(b: &IOBuffer) -> Vec<f64> {
    match b {
        IOBuffer::F64(v) => v.clone(),
        other => panic!("expected Float64, got {:?}", other.scalar_type()),
    }
}

#[test]
fn vtkio_reads_every_format_back_exactly() {
    let f = frame();
    let dir = tempfile::tempdir().unwrap();
    for format in [VtuFormat::Binary, VtuFormat::Compressed, VtuFormat::Ascii] {
        let path = write(dir.path(), &f, format);
        let vtk = vtkio::Vtk::import(&path).unwrap_or_else(|e| panic!("{format:?}: vtkio cannot read it: {e:?}"));
        let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else { panic!("{format:?}: not an unstructured grid") };
        let Piece::Inline(piece) = &pieces[0] else { panic!("{format:?}: not an inline piece") };
        assert_eq!(f64s(&piece.points), f.q, "{format:?}: points");
        let VertexNumbers::XML { connectivity, offsets } = &piece.cells.cell_verts else { panic!("not XML cells") };
        let conn: Vec<u64> = f.triangles.iter().flatten().map(|&i| i as u64).collect();
        assert_eq!(connectivity, &conn, "{format:?}: connectivity");
        assert_eq!(offsets.len(), f.triangles.len());
        assert_eq!(offsets.last().copied(), Some(3 * f.triangles.len() as u64));
        assert_eq!(piece.cells.types.len(), f.triangles.len());
        let by_name = |atts: &[Attribute], name: &str| -> Vec<f64> {
            atts.iter()
                .find_map(|a| match a {
                    Attribute::DataArray(d) if d.name == name => Some(f64s(&d.data)),
                    _ => None,
                })
                .unwrap_or_else(|| panic!("{format:?}: no array {name}"))
        };
        let u: Vec<f64> = f.q.iter().zip(&f.q0).map(|(a, b)| a - b).collect();
        assert_eq!(by_name(&piece.data.point, "displacement"), u, "{format:?}");
        assert_eq!(by_name(&piece.data.point, "velocity"), f.v, "{format:?}");
        for (name, vals) in &f.cells {
            assert_eq!(&by_name(&piece.data.cell, name), vals, "{format:?}: {name}");
        }
    }
}

#[test]
fn compressed_frames_are_smaller_and_binary_ones_smaller_than_ascii() {
    // Size ratios of the encodings, not timings: base64 of 8-byte values is 10.7 characters a
    // value against ~20 for shortest round-trip decimals; zlib must at least not grow the data.
    let f = frame();
    let len = |format| vtu_string(&f.triangles, &f.q0, &f.q, &f.v, &f.cells, format).len();
    let (b, c, a) = (len(VtuFormat::Binary), len(VtuFormat::Compressed), len(VtuFormat::Ascii));
    assert!(b * 10 < a * 7, "binary {b} vs ascii {a} bytes");
    assert!(c < b, "compressed {c} vs binary {b} bytes");
}

#[test]
fn meshio_reads_every_format_back_exactly_when_available() {
    let probe = std::process::Command::new("python3").args(["-c", "import meshio"]).output();
    if !matches!(&probe, Ok(o) if o.status.success()) {
        eprintln!(
            "SKIPPED: meshio_reads_every_format_back_exactly_when_available: python3 with meshio not available (pip install meshio)"
        );
        return;
    }
    let f = frame();
    let dir = tempfile::tempdir().unwrap();
    // meshio prints every value as float.hex (exact), one array per line.
    let script = r#"
import sys, meshio
m = meshio.read(sys.argv[1])
print(" ".join(float(x).hex() for x in m.points.ravel()))
print(" ".join(str(int(x)) for x in m.cells_dict["triangle"].ravel()))
print(" ".join(float(x).hex() for x in m.point_data["displacement"].ravel()))
print(" ".join(float(x).hex() for x in m.point_data["velocity"].ravel()))
print(" ".join(float(x).hex() for x in m.cell_data["bend_energy_density"][0].ravel()))
"#;
    let hex = |v: &[f64]| -> String {
        // Python's float.hex of the same f64, via the Rust value's bits.
        v.iter().map(|x| py_hex(*x)).collect::<Vec<_>>().join(" ")
    };
    let u: Vec<f64> = f.q.iter().zip(&f.q0).map(|(a, b)| a - b).collect();
    let conn: Vec<String> = f.triangles.iter().flatten().map(|i| i.to_string()).collect();
    for format in [VtuFormat::Binary, VtuFormat::Compressed, VtuFormat::Ascii] {
        let path = write(dir.path(), &f, format);
        let out = std::process::Command::new("python3").args(["-c", script]).arg(&path).output().unwrap();
        assert!(out.status.success(), "{format:?}: meshio failed: {}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let same = |got: &str, want: &str, what: &str| {
            let (g, w): (Vec<&str>, Vec<&str>) = (got.split(' ').collect(), want.split(' ').collect());
            assert_eq!(g.len(), w.len(), "{format:?}: {what}: count");
            if let Some(k) = (0..g.len()).find(|&k| g[k] != w[k]) {
                panic!("{format:?}: {what}[{k}]: meshio {} vs written {}", g[k], w[k]);
            }
        };
        same(lines[0], &hex(&f.q), "points");
        same(lines[1], &conn.join(" "), "connectivity");
        same(lines[2], &hex(&u), "displacement");
        same(lines[3], &hex(&f.v), "velocity");
        same(lines[4], &hex(&f.cells[1].1), "bend_energy_density");
    }
}

/// Python's `float.hex()` of a finite f64: `[-]0x1.<13 hex digits>p<exp>`,
/// `0x0.0p+0` for zero, `0x0.<digits>p-1022` for subnormals.
fn py_hex(x: f64) -> String {
    let bits = x.to_bits();
    let sign = if bits >> 63 == 1 { "-" } else { "" };
    let exp = ((bits >> 52) & 0x7ff) as i64;
    let man = bits & ((1u64 << 52) - 1);
    if exp == 0 && man == 0 {
        return format!("{sign}0x0.0p+0");
    }
    let (lead, e) = if exp == 0 { (0, -1022) } else { (1, exp - 1023) };
    let digits = format!("{man:013x}");
    let es = if e >= 0 { format!("+{e}") } else { e.to_string() };
    format!("{sign}0x{lead}.{digits}p{es}")
}
