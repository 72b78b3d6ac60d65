//! `final.png`: a shaded software render of a triangle mesh.
//!
//! Orthographic projection from a fixed oblique view (azimuth -60 degrees about +z from the
//! +x axis, elevation 25 degrees, z up on screen), a depth buffer for hidden surfaces,
//! triangle edges on small meshes, and either the faces coloured by a per-node value (e.g.
//! displacement magnitude) exactly as the colour bar shows it (no lighting on the colours,
//! so a colour reads the same value on every face; the shape shows through the edges), or,
//! without values, a uniform colour with flat two-sided Lambert shading.
//!
//! Rigid obstacles ([`RenderOptions::obstacles`]: triangulated surfaces, m) are drawn in
//! [`OBSTACLE_COLOUR`] with the same shading, hidden by and hiding the sheet through the one
//! depth buffer (a surface within one pixel of depth behind the sheet, as a plate resting on
//! the ground, loses to it), and clipped to the drawing area. The view is fitted to the
//! sheet and the obstacles, each obstacle's extent cut to the sheet's widened by half its
//! size on every side, so that a large obstacle (a half-space's patch) does not shrink the
//! sheet.

use super::plot::length_unit;
use super::raster::{Canvas, colormap, rgb};
use nalgebra::Vector3;

/// What to draw besides the shaded surface.
#[derive(Clone, Debug, Default)]
pub struct RenderOptions<'a> {
    /// Title line at the top.
    pub title: &'a str,
    /// Per-node values (m) colouring the faces, and their legend (e.g. "|u|"); `None` for a
    /// uniform colour.
    pub node_values: Option<(&'a [f64], &'a str)>,
    /// Nodes marked with a red square (e.g. the tracked nodes).
    pub markers: &'a [usize],
    /// A second line under the title (e.g. the displacement scale); empty: none.
    pub subtitle: &'a str,
    /// Rigid obstacles: `(vertices (m, 3 per vertex), triangles (0-based))` each.
    pub obstacles: &'a [(&'a [f64], &'a [[usize; 3]])],
}

/// The colour (components in [0, 1]) of the obstacles, before shading (x 0.45 to 1): an
/// orange no colour of the colour bar has.
pub const OBSTACLE_COLOUR: [f64; 3] = [0.90, 0.55, 0.25];

/// Render the mesh `triangles` (0-based) at positions `q` (m, 3 per node) on a 1200 x 900
/// canvas.
pub fn render_mesh(triangles: &[[usize; 3]], q: &[f64], opts: &RenderOptions<'_>) -> Canvas {
    let (w, h) = (1200usize, 900usize);
    let mut c = Canvas::new(w, h, [250, 250, 250]);
    let n = q.len() / 3;
    let (az, el) = (-60f64.to_radians(), 25f64.to_radians());
    let eye = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    let right = Vector3::new(-az.sin(), az.cos(), 0.0);
    let up = eye.cross(&right);
    let light = (eye + up * 0.6 - right * 0.4).normalize();
    let pos = |i: usize| Vector3::new(q[3 * i], q[3 * i + 1], q[3 * i + 2]);
    let proj: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let p = pos(i);
            [p.dot(&right), p.dot(&up), -p.dot(&eye)]
        })
        .collect();
    let ok = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
    let (mut x0, mut x1, mut y0, mut y1, mut z0, mut z1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in proj.iter().filter(|p| ok(p)) {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
        z0 = z0.min(p[2]);
        z1 = z1.max(p[2]);
    }
    if x0 > x1 {
        return c;
    }
    let project = |x: &[f64]| {
        let p = Vector3::new(x[0], x[1], x[2]);
        [p.dot(&right), p.dot(&up), -p.dot(&eye)]
    };
    let pad = 0.5 * (x1 - x0).max(y1 - y0);
    let (bx0, bx1, by0, by1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    for (verts, _) in opts.obstacles {
        for p in verts.chunks_exact(3).map(project).filter(|p| ok(p)) {
            x0 = x0.min(p[0].max(bx0));
            x1 = x1.max(p[0].min(bx1));
            y0 = y0.min(p[1].max(by0));
            y1 = y1.max(p[1].min(by1));
        }
    }
    let bar = opts.node_values.is_some();
    let (left, right_m, top, bottom) = (40.0, if bar { 260.0 } else { 40.0 }, 70.0, 40.0);
    let (aw, ah) = (w as f64 - left - right_m, h as f64 - top - bottom);
    let extent = (x1 - x0).max(y1 - y0).max(1e-300);
    let scale = (aw / (x1 - x0).max(1e-9 * extent)).min(ah / (y1 - y0).max(1e-9 * extent));
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let to_screen =
        |p: [f64; 3]| [left + aw / 2.0 + (p[0] - cx) * scale, top + ah / 2.0 - (p[1] - cy) * scale, p[2] * scale];
    let screen: Vec<[f64; 3]> = proj.iter().map(|&p| to_screen(p)).collect();
    let (vmin, vmax) = match opts.node_values {
        Some((v, _)) => {
            let f = v.iter().copied().filter(|x| x.is_finite());
            (f.clone().fold(f64::INFINITY, f64::min), f.fold(f64::NEG_INFINITY, f64::max))
        }
        None => (0.0, 0.0),
    };
    let clip = [left as i64, top as i64, (w as f64 - right_m) as i64, (h as f64 - bottom) as i64];
    for (verts, tris) in opts.obstacles {
        let nv = verts.len() / 3;
        let at = |i: usize| Vector3::new(verts[3 * i], verts[3 * i + 1], verts[3 * i + 2]);
        // One pixel of depth behind: a sheet resting on the obstacle stays in front.
        let sc: Vec<[f64; 3]> = verts
            .chunks_exact(3)
            .map(|x| {
                let s = to_screen(project(x));
                [s[0], s[1], s[2] + 1.0]
            })
            .collect();
        for t in tris.iter().filter(|t| t.iter().all(|&i| i < nv)) {
            let [a, b, d] = *t;
            if !(ok(&sc[a]) && ok(&sc[b]) && ok(&sc[d])) {
                continue;
            }
            let normal = (at(b) - at(a)).cross(&(at(d) - at(a)));
            let len = normal.norm();
            let lambert = if len > 0.0 { (normal.dot(&light) / len).abs() } else { 0.0 };
            let col = rgb(OBSTACLE_COLOUR.map(|x| x * (0.45 + 0.55 * lambert)));
            c.triangle_clipped([sc[a], sc[b], sc[d]], clip, |_| col);
        }
    }
    let base = [0.55, 0.70, 0.90];
    for t in triangles {
        let [a, b, d] = *t;
        if a >= n || b >= n || d >= n || !(ok(&screen[a]) && ok(&screen[b]) && ok(&screen[d])) {
            continue;
        }
        let normal = (pos(b) - pos(a)).cross(&(pos(d) - pos(a)));
        let len = normal.norm();
        let lambert = if len > 0.0 { (normal.dot(&light) / len).abs() } else { 0.0 };
        let shade = 0.25 + 0.75 * lambert;
        let vals = match opts.node_values {
            Some((v, _)) if v.len() >= n && vmax > vmin => Some([a, b, d].map(|i| (v[i] - vmin) / (vmax - vmin))),
            _ => None,
        };
        c.triangle_with([screen[a], screen[b], screen[d]], |w| match vals {
            Some(t) => rgb(colormap(w[0] * t[0] + w[1] * t[1] + w[2] * t[2])),
            None => rgb(base.map(|x| x * shade)),
        });
    }
    if triangles.len() <= 4000 {
        // Depth slack in screen units: a tilted face changes depth by ~1 per pixel.
        let eps = (1e-3 * ((z1 - z0) * scale).abs()).max(2.0);
        for t in triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                if a < n && b < n {
                    c.line_depth(screen[a], screen[b], 1.0, eps, [70, 70, 70]);
                }
            }
        }
    }
    for &m in opts.markers {
        if m < n && ok(&screen[m]) {
            let (px, py) = (screen[m][0] as i64, screen[m][1] as i64);
            c.rect(px - 5, py - 5, px + 6, py + 6, [0, 0, 0]);
            c.rect(px - 4, py - 4, px + 5, py + 5, [220, 30, 30]);
        }
    }
    let tw = Canvas::text_width(opts.title, 2) as f64;
    c.text(((w as f64 - tw) / 2.0).max(4.0) as i64, 24, opts.title, 2, [0; 3]);
    if !opts.subtitle.is_empty() {
        let sw = Canvas::text_width(opts.subtitle, 2) as f64;
        c.text(((w as f64 - sw) / 2.0).max(4.0) as i64, 46, opts.subtitle, 2, [0; 3]);
    }
    if let Some((_, label)) = opts.node_values {
        let (bx, by, bw, bh) = (w as i64 - 190, 140i64, 30i64, 500i64);
        for y in 0..bh {
            let col = rgb(colormap(1.0 - y as f64 / (bh - 1) as f64));
            c.rect(bx, by + y, bx + bw, by + y + 1, col);
        }
        let (f, unit) = length_unit(vmin.abs().max(vmax.abs()));
        let fmt = |v: f64| if v.is_finite() { format!("{:.3}", v * f) } else { "-".into() };
        for (k, line) in [label.to_string(), format!("({unit})")].iter().enumerate() {
            let lx = (bx - 10).min(w as i64 - 8 - Canvas::text_width(line, 2) as i64);
            c.text(lx, by - 60 + 22 * k as i64, line, 2, [0; 3]);
        }
        c.text(bx + bw + 8, by - 8, &fmt(vmax), 2, [0; 3]);
        c.text(bx + bw + 8, by + bh - 8, &fmt(vmin), 2, [0; 3]);
    }
    // Axis triad, bottom left: x red, y green, z blue.
    let (ox, oy) = (w as f64 - 130.0, h as f64 - 90.0);
    for (axis, col, name) in
        [(Vector3::x(), [200, 40, 40], "x"), (Vector3::y(), [40, 150, 40], "y"), (Vector3::z(), [40, 40, 200], "z")]
    {
        let (dx, dy) = (axis.dot(&right) * 40.0, -axis.dot(&up) * 40.0);
        c.line(ox, oy, ox + dx, oy + dy, 2.5, col);
        c.text((ox + 1.25 * dx - 4.0) as i64, (oy + 1.25 * dy - 4.0) as i64, name, 1, col);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_covers_the_middle_of_the_picture() {
        let q = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0];
        let v = [0.0, 1.0, 2.0, 3.0];
        let opts = RenderOptions {
            title: "square",
            node_values: Some((&v, "|u|")),
            markers: &[2],
            subtitle: "",
            obstacles: &[],
        };
        let c = render_mesh(&[[0, 1, 2], [0, 2, 3]], &q, &opts);
        let bg = [250, 250, 250];
        let covered = (0..c.height).flat_map(|y| (0..c.width).map(move |x| (x, y))).filter(|&(x, y)| c.get(x, y) != bg);
        let frac = covered.count() as f64 / (c.width * c.height) as f64;
        assert!(frac > 0.1 && frac < 0.9, "covered fraction {frac}");
    }

    /// An obstacle square 1e-3 of the sheet's size above it (a fraction of a pixel in depth:
    /// a sheet resting on the ground) shows only around it (the sheet hides it in the middle
    /// of the picture: the depth bias of one pixel), well above it hides
    /// the sheet; its pixels are the obstacle colour's shades (g / r = 0.55 / 0.90).
    #[test]
    fn obstacles_share_the_depth_buffer_with_the_sheet() {
        let q = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0];
        let tris = [[0, 1, 2], [0, 2, 3]];
        let is_obstacle = |p: [u8; 3]| p[0] > 60 && (p[1] as f64 / p[0] as f64 - 0.55 / 0.90).abs() < 0.02;
        for (z, in_front) in [(1e-3, false), (0.3, true)] {
            let big: Vec<f64> =
                [-1.0, -1.0, 2.0, -1.0, 2.0, 2.0, -1.0, 2.0].chunks(2).flat_map(|p| [p[0], p[1], z]).collect();
            let obstacles = [(big.as_slice(), tris.as_slice())];
            let opts = RenderOptions { title: "", obstacles: &obstacles, ..Default::default() };
            let c = render_mesh(&tris, &q, &opts);
            // A window about the centre of the drawing area, inside the sheet's picture.
            let (x0, y0) = (40 + (1200 - 80) / 2 - 50, 70 + (900 - 110) / 2 - 50);
            let window = (0..100).flat_map(|y| (0..100).map(move |x| (x0 + x, y0 + y)));
            let share = window.filter(|&(x, y)| is_obstacle(c.get(x, y))).count() as f64 / 1e4;
            assert!(if in_front { share > 0.9 } else { share == 0.0 }, "z = {z}: obstacle share {share}");
            let count = (0..c.height)
                .flat_map(|y| (0..c.width).map(move |x| (x, y)))
                .filter(|&(x, y)| is_obstacle(c.get(x, y)))
                .count();
            assert!(count > 10_000, "z = {z}: {count} obstacle pixels");
        }
    }

    #[test]
    fn face_colours_are_colour_bar_colours_whatever_the_tilt() {
        // A square tilted steeply away from the light, coloured by a value ramp: every pixel
        // inside it (edges, markers and text aside) must be a colour of the bar, to within
        // the rounding of one channel step, whatever the face's angle to the light.
        let bar: Vec<[u8; 3]> = (0..=2000).map(|k| rgb(colormap(k as f64 / 2000.0))).collect();
        for tilt in [0.0f64, 1.2, 3.0] {
            let (cz, sz) = (tilt.cos(), tilt.sin());
            let q = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, cz, sz, 0.0, cz, sz];
            let v = [0.0, 1.0, 2.0, 3.0];
            let opts =
                RenderOptions { title: "", node_values: Some((&v, "|u|")), markers: &[], subtitle: "", obstacles: &[] };
            let c = render_mesh(&[[0, 1, 2], [0, 2, 3]], &q, &opts);
            let mut checked = 0;
            for y in 80..c.height - 50 {
                for x in 50..c.width - 270 {
                    let p = c.get(x, y);
                    if p == [250, 250, 250] || p == [70, 70, 70] {
                        continue;
                    }
                    let d = bar.iter().map(|b| (0..3).map(|i| (b[i] as i32 - p[i] as i32).abs()).max().unwrap()).min();
                    // Anti-aliased edge pixels blend with grey: only pixels far from it count.
                    if (0..3).all(|i| (p[i] as i32 - 70).abs() > 12) {
                        assert!(d.unwrap() <= 1, "tilt {tilt}: pixel {p:?} at ({x}, {y}) is no bar colour");
                        checked += 1;
                    }
                }
            }
            assert!(checked > 1000, "tilt {tilt}: only {checked} face pixels");
        }
    }
}
