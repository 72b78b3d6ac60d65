//! Reading the node positions back from a VTU frame lamina wrote (any `output.vtu_format`),
//! for `initial.vtu`. Only what lamina writes is understood: one piece, the `Points` array
//! as `Float64` with 3 components, inline `ascii` or `binary` (UInt64 or UInt32 header,
//! little-endian), optionally zlib-compressed.

use super::{IoError, read_text};
use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64;
use std::path::Path;

/// The value of attribute `name` in the tag text `tag` (`name="value"`).
fn attr<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let start = tag.find(&key)? + key.len();
    Some(&tag[start..start + tag[start..].find('"')?])
}

/// The positions (m, 3 per point) of the VTU file at `path`.
pub fn read_vtu_positions(path: &Path) -> Result<Vec<f64>, IoError> {
    let text = read_text(path)?;
    let bad = |m: &str| IoError::Read { path: path.to_path_buf(), message: m.to_string() };
    let head = text
        .find("<VTKFile")
        .map(|i| &text[i..i + text[i..].find('>').unwrap_or(0)])
        .ok_or_else(|| bad("not a VTK XML file (no <VTKFile> element)"))?;
    if attr(head, "byte_order").is_some_and(|b| b != "LittleEndian") {
        return Err(bad("byte_order is not LittleEndian"));
    }
    let header_bytes = if attr(head, "header_type") == Some("UInt64") { 8 } else { 4 };
    let compressed = match attr(head, "compressor") {
        None => false,
        Some("vtkZLibDataCompressor") => true,
        Some(c) => return Err(bad(&format!("compressor {c}: only vtkZLibDataCompressor is read"))),
    };
    let points = text.find("<Points>").ok_or_else(|| bad("no <Points> element"))?;
    let da = points + text[points..].find("<DataArray").ok_or_else(|| bad("no DataArray in <Points>"))?;
    let tag_end = da + text[da..].find('>').ok_or_else(|| bad("unterminated DataArray"))?;
    let tag = &text[da..tag_end];
    let body_end = tag_end + text[tag_end..].find("</DataArray>").ok_or_else(|| bad("unterminated DataArray"))?;
    let body = text[tag_end + 1..body_end].trim();
    if attr(tag, "type") != Some("Float64") || attr(tag, "NumberOfComponents") != Some("3") {
        return Err(bad("the Points array is not Float64 with 3 components"));
    }
    let n: usize = text
        .find("<Piece")
        .and_then(|i| attr(&text[i..], "NumberOfPoints"))
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| bad("no NumberOfPoints"))?;
    let values: Vec<f64> = match attr(tag, "format") {
        Some("ascii") => body
            .split_whitespace()
            .map(|v| v.parse::<f64>().map_err(|_| bad(&format!("'{v}' in Points is not a number"))))
            .collect::<Result<_, _>>()?,
        Some("binary") => {
            let bytes = if compressed { decompress(body, header_bytes) } else { plain(body, header_bytes) }
                .ok_or_else(|| bad("the Points array's binary data is malformed"))?;
            bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect()
        }
        other => return Err(bad(&format!("Points format {other:?}: expected ascii or binary (inline)"))),
    };
    if values.len() != 3 * n {
        return Err(bad(&format!("{} point coordinates for NumberOfPoints = {n}", values.len())));
    }
    Ok(values)
}

fn header_num(b: &[u8], k: usize, hb: usize) -> Option<usize> {
    let s = b.get(k * hb..(k + 1) * hb)?;
    Some(if hb == 8 {
        u64::from_le_bytes(s.try_into().ok()?) as usize
    } else {
        u32::from_le_bytes(s.try_into().ok()?) as usize
    })
}

/// Uncompressed inline binary: one base64 stream of the byte count and the bytes.
fn plain(body: &str, hb: usize) -> Option<Vec<u8>> {
    let raw = BASE64.decode(body.as_bytes()).ok()?;
    let n = header_num(&raw, 0, hb)?;
    raw.get(hb..hb + n).map(<[u8]>::to_vec)
}

/// zlib-compressed inline binary: the header `[blocks, block size, last size, sizes...]`
/// base64-encoded on its own, then the compressed blocks.
fn decompress(body: &str, hb: usize) -> Option<Vec<u8>> {
    use std::io::Read as _;
    let b64_len = |bytes: usize| bytes.div_ceil(3) * 4;
    let first = BASE64.decode(body.get(..b64_len(hb))?).ok()?;
    let blocks = header_num(&first, 0, hb)?;
    let head_len = b64_len(hb * (3 + blocks));
    let head = BASE64.decode(body.get(..head_len)?).ok()?;
    let data = BASE64.decode(body.get(head_len..)?.trim()).ok()?;
    let mut out = Vec::new();
    let mut at = 0;
    for k in 0..blocks {
        let size = header_num(&head, 3 + k, hb)?;
        flate2::read::ZlibDecoder::new(data.get(at..at + size)?).read_to_end(&mut out).ok()?;
        at += size;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::vtu::{VtuFormat, vtu_string};

    #[test]
    fn positions_read_back_exactly_from_every_format() {
        let m = crate::mesh::generate::rectangle(41, 41, 0.2, 0.1, Default::default()).unwrap();
        let q0 = m.dofs();
        let q: Vec<f64> = q0.iter().enumerate().map(|(i, x)| x + 1e-3 * (i as f64 * 0.37).sin()).collect();
        let dir = tempfile::tempdir().unwrap();
        for format in [VtuFormat::Binary, VtuFormat::Compressed, VtuFormat::Ascii] {
            let p = dir.path().join("f.vtu");
            std::fs::write(&p, vtu_string(&m.triangles, &q0, &q, &q, &[], format)).unwrap();
            let back = read_vtu_positions(&p).unwrap();
            assert_eq!(
                back.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                q.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                "{format:?}"
            );
        }
        std::fs::write(dir.path().join("x.vtu"), "hello").unwrap();
        let e = read_vtu_positions(&dir.path().join("x.vtu")).unwrap_err().to_string();
        assert!(e.contains("x.vtu") && e.contains("not a VTK XML file"), "{e}");
    }
}
