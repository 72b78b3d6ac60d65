//! A small software rasterizer for the PNG outputs: an RGB canvas with lines, filled
//! depth-buffered triangles and anti-aliased text, encoded with the pure-Rust `png` crate. No
//! system fonts, no GPU: the text is DejaVu Sans (the `dejavu` crate's embedded TTF, Bitstream
//! Vera licence) rasterized by `ab_glyph`.
//!
//! Why not a plotting crate: plotters 0.3.7 (evaluated with an embedded font) anti-aliases its
//! text but not its data lines, draws thick curves segment by segment with visible joints, and
//! has no depth-buffered triangles for [`super::render`]; it adds 10 crates against 5 for
//! `ab_glyph` + `dejavu`, which give the same text quality (numbers in README, "Plots").
//!
//! Pixel coordinates: `(0, 0)` is the top-left corner, x to the right, y down.

use super::{IoError, write_atomic};
use ab_glyph::{Font, ScaleFont};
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
        let all = [0, 0, self.width as i64 - 1, self.height as i64 - 1];
        self.triangle_clipped(p, all, shader);
    }

    /// As [`Canvas::triangle_with`], drawing only the pixels `(x, y)` with `clip[0] <= x <=
    /// clip[2]` and `clip[1] <= y <= clip[3]`.
    pub fn triangle_clipped(&mut self, p: [[f64; 3]; 3], clip: [i64; 4], shader: impl Fn([f64; 3]) -> Rgb) {
        let [a, b, d] = p;
        let area = (b[0] - a[0]) * (d[1] - a[1]) - (b[1] - a[1]) * (d[0] - a[0]);
        if !area.is_finite() || area.abs() < 1e-12 {
            return;
        }
        let (cx0, cy0) = (clip[0].max(0) as f64, clip[1].max(0) as f64);
        let cx1 = (clip[2] as f64).min(self.width as f64 - 1.0);
        let cy1 = (clip[3] as f64).min(self.height as f64 - 1.0);
        let xmin = a[0].min(b[0]).min(d[0]).floor().max(cx0) as i64;
        let xmax = a[0].max(b[0]).max(d[0]).ceil().min(cx1) as i64;
        let ymin = a[1].min(b[1]).min(d[1]).floor().max(cy0) as i64;
        let ymax = a[1].max(b[1]).max(d[1]).ceil().min(cy1) as i64;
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

    /// Width in pixels of `text` at `scale` (DejaVu Sans at [`TEXT_PX`]` x scale` pixels per em).
    pub fn text_width(text: &str, scale: usize) -> usize {
        let Some(font) = font() else { return text.chars().count() * 8 * scale };
        let f = font.as_scaled(TEXT_PX * scale as f32);
        text.chars().map(|ch| f.h_advance(f.glyph_id(ch))).sum::<f32>().ceil() as usize
    }

    /// Draw `text` with its top-left corner at `(x, y)` (a line `8 x scale` pixels tall, as the
    /// layout assumes), anti-aliased.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: usize, c: Rgb) {
        self.glyphs(text, scale, c, |u, v| (x + u, y + v));
    }

    /// Draw `text` rotated 90 degrees counter-clockwise (reading upwards), its glyphs'
    /// top edge at column `x`, the text ending at row `y` (its last character nearest the top).
    pub fn text_vertical(&mut self, x: i64, y: i64, text: &str, scale: usize, c: Rgb) {
        self.glyphs(text, scale, c, |u, v| (x + v, y - u));
    }

    /// Blend colour `c` over pixel `(x, y)` with coverage `a` in [0, 1] (outside: ignored).
    fn blend(&mut self, x: i64, y: i64, c: Rgb, a: f32) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = 3 * (y as usize * self.width + x as usize);
            let a = a.clamp(0.0, 1.0);
            for k in 0..3 {
                let v = self.pixels[i + k] as f32 * (1.0 - a) + c[k] as f32 * a;
                self.pixels[i + k] = v.round() as u8;
            }
        }
    }

    /// Rasterize `text` in text coordinates `(u, v)` (u along the line, v down from its top),
    /// mapped to pixels by `to`.
    fn glyphs(&mut self, text: &str, scale: usize, c: Rgb, to: impl Fn(i64, i64) -> (i64, i64)) {
        let Some(font) = font() else { return };
        let px = TEXT_PX * scale as f32;
        let f = font.as_scaled(px);
        let baseline = 0.8 * f.ascent();
        let mut pen = 0.0f32;
        for ch in text.chars() {
            let id = f.glyph_id(ch);
            let glyph = id.with_scale_and_position(px, ab_glyph::point(pen, baseline));
            if let Some(outline) = font.outline_glyph(glyph) {
                let bounds = outline.px_bounds();
                let (u0, v0) = (bounds.min.x as i64, bounds.min.y as i64);
                outline.draw(|gx, gy, a| {
                    let (sx, sy) = to(u0 + gx as i64, v0 + gy as i64);
                    self.blend(sx, sy, c, a);
                });
            }
            pen += f.h_advance(id);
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

/// Pixels per em of text at scale 1 (DejaVu's capitals are then about 7 pixels tall, as the
/// 8-pixel lines of the layout expect).
pub const TEXT_PX: f32 = 10.0;

/// The embedded font (`None` only if its bytes failed to parse: no text is drawn then).
fn font() -> Option<&'static ab_glyph::FontRef<'static>> {
    static FONT: std::sync::OnceLock<Option<ab_glyph::FontRef<'static>>> = std::sync::OnceLock::new();
    FONT.get_or_init(|| ab_glyph::FontRef::try_from_slice(dejavu::sans::regular()).ok()).as_ref()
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
        // Anti-aliased text: an "I" at scale 2 (20 px per em) is a stem about 14 pixels tall and
        // 1-2 wide, most of it fully covered (measured: 13 pixels above half, 11 full).
        let mut t = Canvas::new(24, 24, [0; 3]);
        t.text(0, 0, "I", 2, [255; 3]);
        let pixels = (0..24).flat_map(|y| (0..24).map(move |x| (x, y)));
        let lit = pixels.clone().filter(|&(x, y)| t.get(x, y)[0] > 128).count();
        let full = pixels.filter(|&(x, y)| t.get(x, y) == [255; 3]).count();
        assert!((10..=60).contains(&lit) && full >= 8, "{lit} lit, {full} full");
        let png = t.png_bytes().unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
