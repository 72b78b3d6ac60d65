//! ParaView output: one VTU file (VTK XML UnstructuredGrid) per frame and a PVD collection
//! listing the frames with their times.
//!
//! Data arrays are written in one of three encodings ([`VtuFormat`], `output.vtu_format`), all
//! inline (no appended section), as VTK itself writes them (`header_type="UInt64"`,
//! little-endian):
//! - `binary` (default): base64 of one stream holding the byte count as a `u64` followed by
//!   the raw little-endian values (exact: f64 values read back bit for bit);
//! - `compressed`: zlib (`compressor="vtkZLibDataCompressor"`), the values cut into blocks
//!   of 32768 bytes each compressed separately; the header `[blocks, block size, size of the
//!   last partial block (0 if full), compressed size of each block]` (all `u64`) is
//!   base64-encoded on its own, followed by the base64 of the concatenated compressed blocks;
//! - `ascii`: text, shortest round-trip decimals (exact too, but larger than binary).
//!
//! Written by hand (about 150 lines) rather than through the `vtkio` crate, which the tests
//! use as an independent reader: its latest stable release (0.6.3) reads inline compressed
//! arrays without decompressing them, only its release candidate 0.7.0-rc2 reads them, and
//! writing through it means copying every array of every frame into its owned model. Both
//! vtkio and Python's meshio read these frames back bit for bit (`tests/vtu_readers.rs`).
//!
//! A frame holds the current node positions (m) as points, the triangles as cells (VTK type
//! 5), point data `displacement` (m, from the rest positions) and `velocity` (m/s), and cell
//! data `<term>_energy_density` (J/m^2) for every elastic term: each stencil's energy is
//! shared equally among the triangles it touches (an edge's among its one or two triangles,
//! a hinge's between its two, a triangle term's to itself) and divided by the triangle's
//! rest area. Summing density x rest area over the cells gives back the term's energy.
//!
//! Every term's output fields ([`crate::energy::ElasticTerm::output_fields`], merged by name,
//! [`crate::energy::field`]) follow: point data after `velocity`, cell data after the energy
//! densities ([`vtu_frame`]). The contact kinds add `contact_force` (N, point),
//! `friction_force` (N, point; obstacles with friction) and `min_gap` (m, cell); frames of
//! scenes without such terms have none of them.

use super::{IoError, write_atomic};
use crate::energy::{ElasticTerm, Field, FieldLocation};
use crate::mesh::TriMesh;
use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// How each stencil of each term maps onto triangles, computed once per model.
#[derive(Clone, Debug)]
pub struct EnergyDensityMap {
    names: Vec<String>,
    /// Per term: for stencil k, `shares[offsets[k]..offsets[k + 1]]` are (triangle, weight).
    offsets: Vec<Vec<u32>>,
    shares: Vec<Vec<(u32, f64)>>,
    inv_area: Vec<f64>,
}

impl EnergyDensityMap {
    /// The map for the stored energies among `terms` on `mesh` (rest areas from
    /// `mesh.positions`; dissipation potentials, [`ElasticTerm::is_dissipative`], have no
    /// field: [`EnergyDensityMap::densities`] skips them too). A stencil of `m`
    /// nodes goes to the triangles holding `min(m, 3)` of its nodes; one that touches no
    /// triangle that way (an unusual custom term) goes to the triangles around its nodes.
    pub fn new(mesh: &TriMesh, terms: &[Box<dyn ElasticTerm>]) -> Self {
        let mut node_tris: Vec<Vec<u32>> = vec![Vec::new(); mesh.n_nodes()];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            for &v in tri {
                node_tris[v].push(t as u32);
            }
        }
        let mut names = Vec::new();
        let mut offsets = Vec::new();
        let mut shares = Vec::new();
        for term in terms.iter().filter(|t| !t.is_dissipative()) {
            names.push(term.name().to_string());
            let mut off = Vec::with_capacity(term.len() + 1);
            let mut sh = Vec::new();
            off.push(0u32);
            let mut cand: Vec<u32> = Vec::new();
            for k in 0..term.len() {
                let nodes = term.stencil_nodes(k);
                let nodes = nodes.as_slice();
                cand.clear();
                for &v in nodes {
                    if let Some(ts) = node_tris.get(v) {
                        cand.extend_from_slice(ts);
                    }
                }
                cand.sort_unstable();
                cand.dedup();
                let need = nodes.len().min(3);
                let hit: Vec<u32> = cand
                    .iter()
                    .copied()
                    .filter(|&t| mesh.triangles[t as usize].iter().filter(|v| nodes.contains(v)).count() >= need)
                    .collect();
                let chosen = if hit.is_empty() { cand.clone() } else { hit };
                let w = 1.0 / chosen.len().max(1) as f64;
                sh.extend(chosen.into_iter().map(|t| (t, w)));
                off.push(sh.len() as u32);
            }
            offsets.push(off);
            shares.push(sh);
        }
        let inv_area = (0..mesh.triangles.len()).map(|t| 1.0 / mesh.triangle_area(t).max(f64::MIN_POSITIVE)).collect();
        Self { names, offsets, shares, inv_area }
    }

    /// Cell field names, `<term>_energy_density`.
    pub fn field_names(&self) -> Vec<String> {
        self.names.iter().map(|n| format!("{n}_energy_density")).collect()
    }

    /// Per term, the energy density (J/m^2) of every triangle at positions `q` (m).
    pub fn densities(&self, terms: &[Box<dyn ElasticTerm>], q: &[f64]) -> Vec<Vec<f64>> {
        terms
            .iter()
            .filter(|t| !t.is_dissipative())
            .zip(self.offsets.iter().zip(&self.shares))
            .map(|(term, (off, sh))| {
                let mut d = vec![0.0; self.inv_area.len()];
                for k in 0..term.len().min(off.len().saturating_sub(1)) {
                    let e = term.stencil_energy(q, k);
                    for &(t, w) in &sh[off[k] as usize..off[k + 1] as usize] {
                        d[t as usize] += e * w;
                    }
                }
                for (x, ia) in d.iter_mut().zip(&self.inv_area) {
                    *x *= ia;
                }
                d
            })
            .collect()
    }
}

/// How the data arrays of a VTU frame are encoded (`output.vtu_format`); see the module docs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VtuFormat {
    /// Inline base64 of the raw little-endian values with a `u64` byte count (default).
    #[default]
    Binary,
    /// As `binary`, zlib-compressed in blocks of [`COMPRESSION_BLOCK`] bytes.
    Compressed,
    /// Decimal text.
    Ascii,
}

/// Uncompressed size (bytes) of one zlib block of a `compressed` frame (VTK's default).
pub const COMPRESSION_BLOCK: usize = 32768;

/// Values of one data array, in their VTK type.
enum Values<'a> {
    /// `Float64`.
    F64(&'a mut dyn Iterator<Item = f64>),
    /// `Int64`.
    I64(&'a mut dyn Iterator<Item = i64>),
    /// `UInt8`.
    U8(&'a mut dyn Iterator<Item = u8>),
}

impl Values<'_> {
    fn vtk_type(&self) -> &'static str {
        match self {
            Values::F64(_) => "Float64",
            Values::I64(_) => "Int64",
            Values::U8(_) => "UInt8",
        }
    }

    /// The values as text, one string each.
    fn texts(&mut self) -> Vec<String> {
        match self {
            Values::F64(it) => it.map(num).collect(),
            Values::I64(it) => it.map(|v| v.to_string()).collect(),
            Values::U8(it) => it.map(|v| v.to_string()).collect(),
        }
    }

    /// The values as little-endian bytes.
    fn bytes(&mut self) -> Vec<u8> {
        match self {
            Values::F64(it) => it.flat_map(f64::to_le_bytes).collect(),
            Values::I64(it) => it.flat_map(i64::to_le_bytes).collect(),
            Values::U8(it) => it.collect(),
        }
    }
}

/// The base64 text of a `binary` array: the byte count (u64) and the bytes, one stream.
fn encode_binary(bytes: &[u8]) -> String {
    let mut raw = Vec::with_capacity(8 + bytes.len());
    raw.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
    raw.extend_from_slice(bytes);
    BASE64.encode(raw)
}

/// The base64 text of a `compressed` array: the block header, then the compressed blocks,
/// each base64-encoded on its own (as VTK writes and reads them).
fn encode_compressed(bytes: &[u8]) -> String {
    use flate2::Compression;
    use flate2::write::ZlibEncoder;
    use std::io::Write as _;
    let blocks: Vec<Vec<u8>> = bytes
        .chunks(COMPRESSION_BLOCK)
        .map(|chunk| {
            let mut z = ZlibEncoder::new(Vec::with_capacity(chunk.len() / 2 + 64), Compression::default());
            // Writing into a Vec cannot fail.
            let _ = z.write_all(chunk);
            z.finish().unwrap_or_default()
        })
        .collect();
    let last = bytes.len() % COMPRESSION_BLOCK;
    let mut header: Vec<u8> = Vec::with_capacity(8 * (3 + blocks.len()));
    for v in [blocks.len(), COMPRESSION_BLOCK, last].into_iter().chain(blocks.iter().map(Vec::len)) {
        header.extend_from_slice(&(v as u64).to_le_bytes());
    }
    let mut s = BASE64.encode(header);
    s.push_str(&BASE64.encode(blocks.concat()));
    s
}

/// Append one data array of `comps` components in `format`.
fn push_array(s: &mut String, format: VtuFormat, name: &str, comps: usize, mut values: Values<'_>) {
    let per_line = if values.vtk_type() == "Int64" && comps == 1 && name == "connectivity" { 9 } else { 3 * comps };
    let _ = write!(s, "        <DataArray type=\"{}\" Name=\"{name}\"", values.vtk_type());
    if comps > 1 {
        let _ = write!(s, " NumberOfComponents=\"{comps}\"");
    }
    match format {
        VtuFormat::Ascii => {
            s.push_str(" format=\"ascii\">\n");
            for (i, v) in values.texts().iter().enumerate() {
                s.push_str(if i % per_line == 0 { "          " } else { " " });
                s.push_str(v);
                if (i + 1) % per_line == 0 {
                    s.push('\n');
                }
            }
            if !s.ends_with('\n') {
                s.push('\n');
            }
        }
        VtuFormat::Binary | VtuFormat::Compressed => {
            s.push_str(" format=\"binary\">\n          ");
            let bytes = values.bytes();
            s.push_str(&if format == VtuFormat::Binary { encode_binary(&bytes) } else { encode_compressed(&bytes) });
            s.push('\n');
        }
    }
    s.push_str("        </DataArray>\n");
}

/// A number as VTK reads it: shortest round-trip, exponent form.
fn num(v: f64) -> String {
    super::fmt_real(v)
}

/// The VTU text of one frame in `format`: points `q` (m), displacement `q - q_rest` (m),
/// velocity `v` (m/s), and the cell fields `(name, one value per triangle)`.
pub fn vtu_string(
    triangles: &[[usize; 3]],
    q_rest: &[f64],
    q: &[f64],
    v: &[f64],
    cells: &[(String, Vec<f64>)],
    format: VtuFormat,
) -> String {
    vtu_frame(triangles, q_rest, q, v, cells, &[], format)
}

/// The fields of every term of `terms` at `q` (m) on `triangles`, merged by name
/// ([`crate::energy::field::merge_fields`]).
pub fn term_fields(terms: &[Box<dyn ElasticTerm>], q: &[f64], triangles: &[[usize; 3]]) -> Vec<Field> {
    crate::energy::field::merge_fields(
        terms.iter().flat_map(|t| t.output_fields(q, triangles).into_iter().map(|f| (t.name().to_string(), f))),
    )
}

/// As [`vtu_string`], with the term fields `fields` added: point fields after `velocity`,
/// cell fields after `cells`. A field whose length is not its location's count times its
/// components is left out (a term's bug must not corrupt the frame).
pub fn vtu_frame(
    triangles: &[[usize; 3]],
    q_rest: &[f64],
    q: &[f64],
    v: &[f64],
    cells: &[(String, Vec<f64>)],
    fields: &[Field],
    format: VtuFormat,
) -> String {
    let fits =
        |f: &&Field, loc: FieldLocation, count: usize| f.location == loc && f.values.len() == f.components * count;
    let n = q.len() / 3;
    let mut s = String::with_capacity(64 * (n + triangles.len()) + 1024);
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str("<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\"");
    if format == VtuFormat::Compressed {
        s.push_str(" compressor=\"vtkZLibDataCompressor\"");
    }
    s.push_str(">\n  <UnstructuredGrid>\n");
    let _ = writeln!(s, "    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{}\">", triangles.len());
    s.push_str("      <PointData Vectors=\"displacement\">\n");
    let mut disp = (0..3 * n).map(|i| q[i] - q_rest.get(i).copied().unwrap_or(q[i]));
    push_array(&mut s, format, "displacement", 3, Values::F64(&mut disp));
    let mut vel = (0..3 * n).map(|i| v.get(i).copied().unwrap_or(0.0));
    push_array(&mut s, format, "velocity", 3, Values::F64(&mut vel));
    for f in fields.iter().filter(|f| fits(f, FieldLocation::Point, n)) {
        push_array(&mut s, format, &f.name, f.components, Values::F64(&mut f.values.iter().copied()));
    }
    s.push_str("      </PointData>\n");
    match cells.first() {
        Some((first, _)) => {
            let _ = writeln!(s, "      <CellData Scalars=\"{first}\">");
        }
        None => s.push_str("      <CellData>\n"),
    }
    for (name, vals) in cells {
        push_array(&mut s, format, name, 1, Values::F64(&mut vals.iter().copied()));
    }
    for f in fields.iter().filter(|f| fits(f, FieldLocation::Cell, triangles.len())) {
        push_array(&mut s, format, &f.name, f.components, Values::F64(&mut f.values.iter().copied()));
    }
    s.push_str("      </CellData>\n");
    s.push_str("      <Points>\n");
    push_array(&mut s, format, "position", 3, Values::F64(&mut q.iter().copied()));
    s.push_str("      </Points>\n");
    s.push_str("      <Cells>\n");
    let mut conn = triangles.iter().flatten().map(|&i| i as i64);
    push_array(&mut s, format, "connectivity", 1, Values::I64(&mut conn));
    let mut offsets = (1..=triangles.len()).map(|k| 3 * k as i64);
    push_array(&mut s, format, "offsets", 1, Values::I64(&mut offsets));
    push_array(&mut s, format, "types", 1, Values::U8(&mut triangles.iter().map(|_| 5u8)));
    s.push_str("      </Cells>\n");
    s.push_str("    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    s
}

/// A PVD collection: frames (time in s, path relative to the PVD's folder) written so far.
#[derive(Clone, Debug)]
pub struct PvdSeries {
    path: PathBuf,
    /// Frame `k` is `{prefix}{k:05}.vtu`, relative to the PVD's folder.
    prefix: String,
    frames: Vec<(f64, String)>,
}

impl PvdSeries {
    /// A series written to `path` (e.g. `out/series.pvd`); frames go under `frames/` next to it.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self::with_prefix(path, "frames/frame_")
    }

    /// A series written to `path` whose frame `k` is `{prefix}{k:05}.vtu` (relative to the
    /// PVD's folder, `/`-separated).
    pub fn with_prefix(path: impl Into<PathBuf>, prefix: &str) -> Self {
        Self { path: path.into(), prefix: prefix.into(), frames: Vec::new() }
    }

    /// The file of frame `number`, relative to the PVD's folder.
    pub fn frame_file(&self, number: usize) -> String {
        format!("{}{number:05}.vtu", self.prefix)
    }

    /// Number of frames written.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True before the first frame.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The frame files written, relative to the PVD's folder, in order.
    pub fn files(&self) -> impl Iterator<Item = &str> {
        self.frames.iter().map(|(_, f)| f.as_str())
    }

    /// Write frame number `self.len()` at time `t` (s) as `frames/frame_NNNNN.vtu` with
    /// the given VTU text, then rewrite the PVD so that it lists it. Both atomically.
    pub fn add_frame(&mut self, t: f64, vtu: &str) -> Result<PathBuf, IoError> {
        self.add_frame_numbered(self.frames.len(), t, vtu)
    }

    /// [`PvdSeries::add_frame`] as frame number `number` (`frames/frame_NNNNN.vtu`; a
    /// continued run numbers its frames on from the run it continues).
    pub fn add_frame_numbered(&mut self, number: usize, t: f64, vtu: &str) -> Result<PathBuf, IoError> {
        let rel = self.frame_file(number);
        let file = self.dir().join(&rel);
        write_atomic(&file, vtu.as_bytes())?;
        self.list(t, rel)?;
        Ok(file)
    }

    /// The PVD's folder.
    fn dir(&self) -> PathBuf {
        self.path.parent().map(Path::to_path_buf).unwrap_or_default()
    }

    /// Write `vtu` as the file `rel` (relative to the PVD's folder) if `vtu` is given, list
    /// it at time `t` (s) and rewrite the PVD, atomically: an entry for a file that several
    /// times share (a static obstacle's surface, written once).
    pub fn add_file(&mut self, t: f64, rel: &str, vtu: Option<&str>) -> Result<(), IoError> {
        if let Some(text) = vtu {
            write_atomic(&self.dir().join(rel), text.as_bytes())?;
        }
        self.list(t, rel.to_string())
    }

    fn list(&mut self, t: f64, rel: String) -> Result<(), IoError> {
        self.frames.push((t, rel));
        write_atomic(&self.path, self.pvd_string().as_bytes())
    }

    /// The PVD text.
    pub fn pvd_string(&self) -> String {
        let mut s = String::from("<?xml version=\"1.0\"?>\n");
        s.push_str("<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n");
        for (t, f) in &self.frames {
            let _ = writeln!(s, "    <DataSet timestep=\"{}\" group=\"\" part=\"0\" file=\"{f}\"/>", num(*t));
        }
        s.push_str("  </Collection>\n</VTKFile>\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::hinge::{Hinge, HingeRest};
    use crate::energy::stretch::{Stretch, StretchRest};
    use crate::energy::{EdgeTerm, HingeTerm};
    use crate::mesh::Topology;

    fn plate() -> (TriMesh, Vec<Box<dyn ElasticTerm>>) {
        let m = crate::mesh::generate::rectangle(3, 3, 0.02, 0.01, Default::default()).unwrap();
        let topo = Topology::new(&m).unwrap();
        let rest: Vec<_> = topo
            .edges
            .iter()
            .map(|[a, b]| {
                StretchRest::for_material(
                    (m.positions[*a] - m.positions[*b]).norm(),
                    &crate::energy::Material::new(1e7, 1e-3),
                )
            })
            .collect();
        let s = EdgeTerm::new(Stretch, &topo.edges, rest, m.n_nodes()).unwrap();
        let hn: Vec<[usize; 4]> = topo.hinges.iter().map(|h| h.nodes).collect();
        let hr = vec![HingeRest::for_material(0.0, &crate::energy::Material::new(1e7, 1e-3)); hn.len()];
        let b = HingeTerm::new(Hinge, &hn, hr, m.n_nodes()).unwrap();
        (m, vec![Box::new(s), Box::new(b)])
    }

    #[test]
    fn energy_densities_integrate_to_the_term_energies() {
        let (m, terms) = plate();
        let mut q = m.dofs();
        for (i, x) in q.iter_mut().enumerate() {
            *x += 1e-4 * ((i * 7 % 5) as f64 - 2.0);
        }
        let map = EnergyDensityMap::new(&m, &terms);
        assert_eq!(map.field_names(), vec!["stretch_energy_density", "bend_energy_density"]);
        let d = map.densities(&terms, &q);
        for (term, dens) in terms.iter().zip(&d) {
            let integral: f64 = dens.iter().enumerate().map(|(t, x)| x * m.triangle_area(t)).sum();
            let e = term.energy(&q);
            assert!(e > 0.0);
            assert!((integral - e).abs() < 1e-12 * e, "{} {integral} vs {e}", term.name());
        }
    }

    #[test]
    fn vtu_and_pvd_list_what_was_written() {
        let (m, terms) = plate();
        let q0 = m.dofs();
        let mut q = q0.clone();
        q[2] = 0.5e-3;
        let v = vec![1.0; q.len()];
        let map = EnergyDensityMap::new(&m, &terms);
        let cells: Vec<(String, Vec<f64>)> = map.field_names().into_iter().zip(map.densities(&terms, &q)).collect();
        let s = vtu_string(&m.triangles, &q0, &q, &v, &cells, VtuFormat::Ascii);
        assert!(s.contains("NumberOfPoints=\"9\" NumberOfCells=\"8\""));
        assert!(s.contains("Name=\"bend_energy_density\""));
        assert!(s.contains("\n          0 0 0.0005 0 0 0 0 0 0\n"), "displacement of node 0:\n{s}");
        assert_eq!(s.matches("<DataArray").count(), s.matches("</DataArray>").count());
        assert!(
            s.contains(
                "<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n          0 1 4 0 4 3 1 2 5\n"
            ),
            "{s}"
        );
        let dir = tempfile::tempdir().unwrap();
        let mut pvd = PvdSeries::new(dir.path().join("series.pvd"));
        pvd.add_frame(0.0, &s).unwrap();
        pvd.add_frame(0.01, &s).unwrap();
        let text = std::fs::read_to_string(dir.path().join("series.pvd")).unwrap();
        assert!(text.contains("timestep=\"0.01\" group=\"\" part=\"0\" file=\"frames/frame_00001.vtu\""), "{text}");
        assert!(dir.path().join("frames/frame_00001.vtu").exists());
    }
}
