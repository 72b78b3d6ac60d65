//! A small software rasterizer for the PNG outputs: an RGB canvas with lines, filled
//! depth-buffered triangles and text in an embedded 8x8 bitmap font (font8x8, public-domain
//! glyphs), encoded with the pure-Rust `png` crate. No system fonts, no GPU.
//!
//! Pixel coordinates: `(0, 0)` is the top-left corner, x to the right, y down.

use super::{IoError, write_atomic};
use std::path::Path;

/// An sRGB colour, 8 bits per channel.
pub type Rgb = [u8; 3];

/// An RGB image with an optional depth buffer.
pub struct Canvas {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    pixels: Vec<u8>,
    depth: Vec<f32>,
}

impl Canvas {
    /// A canvas filled with `background`.
    pub fn new(width: usize, height: usize, background: Rgb) -> Self {
        let mut pixels = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            pixels.extend_from_slice(&background);
        }
        Self { width, height, pixels, depth: vec![f32::INFINITY; width * height] }
    }

    /// The colour at `(x, y)`.
    pub fn get(&self, x: usize, y: usize) -> Rgb {
        let i = 3 * (y * self.width + x);
        [self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]]
    }

    /// Set pixel `(x, y)` if it is on the canvas.
    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = 3 * (y as usize * self.width + x as usize);
            self.pixels[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Fill the axis-aligned rectangle `[x0, x1) x [y0, y1)`.
    pub fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb) {
        for y in y0..y1 {
            for x in x0..x1 {
                self.set(x, y, c);
            }
        }
    }

    /// A straight line of about `width` pixels from `(x0, y0)` to `(x1, y1)`.
    pub fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, width: f64, c: Rgb) {
        if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
            return;
        }
        let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
        let n = (2.0 * len).ceil().clamp(1.0, 1e5) as usize;
        let r = (width / 2.0).max(0.5);
        let ri = r.ceil() as i64;
        for s in 0..=n {
            let t = s as f64 / n as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            let (cx, cy) = (x.round() as i64, y.round() as i64);
            for dy in -ri..=ri {
                for dx in -ri..=ri {
                    let (px, py) = (cx + dx, cy + dy);
                    if (px as f64 - x).powi(2) + (py as f64 - y).powi(2) <= r * r {
                        self.set(px, py, c);
                    }
                }
            }
        }
    }

    /// Fill a triangle given in pixel coordinates with depth `z` (smaller is nearer), keeping
    /// only the pixels nearer than what is already drawn.
    pub fn triangle(&mut self, p: [[f64; 3]; 3], c: Rgb) {
        self.triangle_with(p, |_| c);
    }

    /// As [`Canvas::triangle`], the colour of each pixel given by `shader` from the pixel's
    /// barycentric weights of the three corners.
    pub fn triangle_with(&mut self, p: [[f64; 3]; 3], shader: impl Fn([f64; 3]) -> Rgb) {
        let [a, b, d] = p;
        let area = (b[0] - a[0]) * (d[1] - a[1]) - (b[1] - a[1]) * (d[0] - a[0]);
        if !area.is_finite() || area.abs() < 1e-12 {
            return;
        }
        let xmin = a[0].min(b[0]).min(d[0]).floor().max(0.0) as i64;
        let xmax = a[0].max(b[0]).max(d[0]).ceil().min(self.width as f64 - 1.0) as i64;
        let ymin = a[1].min(b[1]).min(d[1]).floor().max(0.0) as i64;
        let ymax = a[1].max(b[1]).max(d[1]).ceil().min(self.height as f64 - 1.0) as i64;
        for y in ymin..=ymax {
            for x in xmin..=xmax {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((b[0] - px) * (d[1] - py) - (b[1] - py) * (d[0] - px)) / area;
                let w1 = ((d[0] - px) * (a[1] - py) - (d[1] - py) * (a[0] - px)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < -1e-9 || w1 < -1e-9 || w2 < -1e-9 {
                    continue;
                }
                let z = (w0 * a[2] + w1 * b[2] + w2 * d[2]) as f32;
                let i = y as usize * self.width + x as usize;
                if z < self.depth[i] {
                    self.depth[i] = z;
                    self.set(x, y, shader([w0, w1, w2]));
                }
            }
        }
    }

    /// A line between two points given with depth (pixel x, pixel y, z), drawn only where it is
    /// not behind what the depth buffer holds (with tolerance `eps` in z).
    pub fn line_depth(&mut self, a: [f64; 3], b: [f64; 3], width: f64, eps: f64, c: Rgb) {
        if !(a.iter().chain(b.iter()).all(|v| v.is_finite())) {
            return;
        }
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (2.0 * len).ceil().clamp(1.0, 1e5) as usize;
        let r = (width / 2.0).max(0.5);
        let ri = r.ceil() as i64;
        for s in 0..=n {
            let t = s as f64 / n as f64;
            let (x, y, z) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]));
            let (cx, cy) = (x.round() as i64, y.round() as i64);
            for dy in -ri..=ri {
                for dx in -ri..=ri {
                    let (px, py) = (cx + dx, cy + dy);
                    if px < 0 || py < 0 || px as usize >= self.width || py as usize >= self.height {
                        continue;
                    }
                    let d = self.depth[py as usize * self.width + px as usize] as f64;
                    if (px as f64 - x).powi(2) + (py as f64 - y).powi(2) <= r * r && z <= d + eps {
                        self.set(px, py, c);
                    }
                }
            }
        }
    }

    /// Width in pixels of `text` at `scale` (8 x scale per character).
    pub fn text_width(text: &str, scale: usize) -> usize {
        text.chars().count() * 8 * scale
    }

    /// Draw `text` (ASCII; other characters as '?') with its top-left corner at `(x, y)`,
    /// each font pixel `scale` x `scale` screen pixels.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: usize, c: Rgb) {
        let s = scale as i64;
        for (k, ch) in text.chars().enumerate() {
            let glyph = glyph(ch);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        let gx = x + (8 * k as i64 + col) * s;
                        let gy = y + row as i64 * s;
                        self.rect(gx, gy, gx + s, gy + s, c);
                    }
                }
            }
        }
    }

    /// Draw `text` rotated 90 degrees counter-clockwise (reading upwards), its glyphs'
    /// top edge at column `x`, the text ending at row `y` (its last character nearest the top).
    pub fn text_vertical(&mut self, x: i64, y: i64, text: &str, scale: usize, c: Rgb) {
        let s = scale as i64;
        for (k, ch) in text.chars().enumerate() {
            let glyph = glyph(ch);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        let gx = x + row as i64 * s;
                        let gy = y - (8 * k as i64 + col) * s;
                        self.rect(gx, gy - s, gx + s, gy, c);
                    }
                }
            }
        }
    }

    /// The image as PNG bytes (8-bit RGB).
    pub fn png_bytes(&self) -> Result<Vec<u8>, String> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(|e| e.to_string())?;
            w.write_image_data(&self.pixels).map_err(|e| e.to_string())?;
        }
        Ok(out)
    }

    /// Write the image as a PNG file, atomically.
    pub fn save(&self, path: &Path) -> Result<(), IoError> {
        let bytes = self.png_bytes().map_err(|message| IoError::Write { path: path.to_path_buf(), message })?;
        write_atomic(path, &bytes)
    }
}

fn glyph(ch: char) -> [u8; 8] {
    let i = ch as usize;
    if i < 128 { font8x8::legacy::BASIC_LEGACY[i] } else { font8x8::legacy::BASIC_LEGACY[b'?' as usize] }
}

/// A perceptually ordered colour map (viridis-like) for `t` in [0, 1].
pub fn colormap(t: f64) -> [f64; 3] {
    const STOPS: [[f64; 3]; 5] = [
        [0.267, 0.005, 0.329],
        [0.230, 0.322, 0.546],
        [0.128, 0.567, 0.551],
        [0.369, 0.789, 0.383],
        [0.993, 0.906, 0.144],
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]
}

/// A colour from components in [0, 1].
pub fn rgb(c: [f64; 3]) -> Rgb {
    c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangles_respect_depth_and_text_draws_pixels() {
        let mut c = Canvas::new(20, 20, [255; 3]);
        c.triangle([[0.0, 0.0, 1.0], [20.0, 0.0, 1.0], [0.0, 20.0, 1.0]], [255, 0, 0]);
        c.triangle([[0.0, 0.0, 2.0], [20.0, 0.0, 2.0], [0.0, 20.0, 2.0]], [0, 0, 255]);
        assert_eq!(c.get(2, 2), [255, 0, 0], "the farther triangle is hidden");
        assert_eq!(c.get(18, 18), [255, 255, 255]);
        let mut t = Canvas::new(16, 8, [0; 3]);
        t.text(0, 0, "I", 1, [255; 3]);
        let lit = (0..8).flat_map(|y| (0..8).map(move |x| (x, y))).filter(|&(x, y)| t.get(x, y) == [255; 3]).count();
        assert!(lit > 8, "{lit}");
        let png = t.png_bytes().unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
