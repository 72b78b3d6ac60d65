//! `plot.png`: line plots (tracked displacement vs time) and scatter plots (the speed-accuracy
//! trade, [`crate::app::tradeoff`]) drawn with [`super::raster`].

use super::raster::{Canvas, Rgb};

/// One line of a plot.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text (an empty label: not in the legend).
    pub label: String,
    /// Points `(x, y)` in plot units; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
}

/// Colours for successive series (Tableau 10).
pub const PALETTE: [Rgb; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// A length scale for axis labels: values of magnitude up to `max_abs` (m) are shown as
/// `value * factor` in `unit` (m, mm or um).
pub fn length_unit(max_abs: f64) -> (f64, &'static str) {
    if !(max_abs.is_finite()) || max_abs >= 1.0 {
        (1.0, "m")
    } else if max_abs >= 1e-3 {
        (1e3, "mm")
    } else {
        (1e6, "um")
    }
}

/// Tick positions between `lo` and `hi`: multiples of 1, 2 or 5 x 10^k, about `target` of them.
pub fn nice_ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, f64) {
    let span = hi - lo;
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    let step = mag
        * if f < 1.5 {
            1.0
        } else if f < 3.0 {
            2.0
        } else if f < 7.0 {
            5.0
        } else {
            10.0
        };
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    let ticks = (first..=last).take(100).map(|k| k as f64 * step).collect();
    (ticks, step)
}

fn tick_label(v: f64, step: f64) -> String {
    let big = v.abs().max(step);
    if big >= 1e5 || step < 1e-4 {
        return format!("{v:.1e}");
    }
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') { "0".into() } else { s }
}

/// How a series is drawn by [`xy_plot`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Style {
    /// Join successive points by a line.
    pub line: bool,
    /// Half-width (pixels) of a square marker at every point; 0: no markers.
    pub marker: i64,
    /// Colour; `None`: the series' [`PALETTE`] colour.
    pub colour: Option<Rgb>,
    /// Dash length (pixels) of the line, gaps as long; 0: solid.
    pub dash: f64,
    /// Line width (pixels); 0: 2.5.
    pub width: f64,
}

impl Style {
    /// A solid line of width 2.5 without markers.
    pub const LINE: Style = Style { line: true, marker: 0, colour: None, dash: 0.0, width: 0.0 };
    /// Markers of half-width 4 pixels, no line (a scatter plot).
    pub const MARKERS: Style = Style { line: false, marker: 4, colour: None, dash: 0.0, width: 0.0 };

    /// The style [`line_plot`] gives series `k` of `n`: solid, long dashes, short dashes in
    /// turn, earlier series wider (by 1.5 px a series, up to 4 steps), so that curves lying
    /// on top of each other all stay visible.
    pub fn distinct(k: usize, n: usize) -> Style {
        let wider = n.saturating_sub(1 + k).min(4) as f64;
        Style { dash: [0.0, 16.0, 6.0][k % 3], width: 2.5 + 1.5 * wider, ..Style::LINE }
    }
}

/// Draw a line plot of `series` with axis labels and a title, on a 1200 x 720 canvas; series
/// are told apart by colour, dash pattern and width ([`Style::distinct`]).
pub fn line_plot(series: &[Series], title: &str, x_label: &str, y_label: &str) -> Canvas {
    let styles: Vec<Style> = (0..series.len()).map(|k| Style::distinct(k, series.len())).collect();
    xy_plot(series, &styles, title, x_label, y_label)
}

/// Draw the polyline `pts` (pixels) with dashes of `dash` pixels (0: solid), the dash phase
/// running on across the vertices.
fn polyline(c: &mut Canvas, pts: &[(f64, f64)], width: f64, dash: f64, col: Rgb) {
    let mut phase = 0.0;
    for p in pts.windows(2) {
        let ((x0, y0), (x1, y1)) = (p[0], p[1]);
        let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
        if dash <= 0.0 || !len.is_finite() {
            c.line(x0, y0, x1, y1, width, col);
            continue;
        }
        let mut s = 0.0;
        while s < len {
            let in_dash = phase % (2.0 * dash) < dash;
            let step = (dash - phase % dash).min(len - s);
            if in_dash && len > 0.0 {
                let (a, b) = (s / len, (s + step) / len);
                c.line(x0 + a * (x1 - x0), y0 + a * (y1 - y0), x0 + b * (x1 - x0), y0 + b * (y1 - y0), width, col);
            }
            s += step;
            phase += step;
        }
    }
}

/// Where [`xy_plot`] puts the legend (inside the frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Legend {
    /// Top right corner.
    TopRight,
    /// Bottom left corner.
    BottomLeft,
}

/// As [`line_plot`] (legend top right), with a [`Style`] per series (`styles[k]` for series
/// `k`; missing entries: [`Style::LINE`]). Series are drawn in order, so later ones lie on top.
pub fn xy_plot(series: &[Series], styles: &[Style], title: &str, x_label: &str, y_label: &str) -> Canvas {
    xy_plot_with_legend(series, styles, Legend::TopRight, title, x_label, y_label)
}

/// As [`xy_plot`] with the legend at `legend`. With markers in any series, the x range is
/// padded by 4 % on both sides so that no marker sits on the frame.
pub fn xy_plot_with_legend(
    series: &[Series],
    styles: &[Style],
    legend: Legend,
    title: &str,
    x_label: &str,
    y_label: &str,
) -> Canvas {
    let style = |k: usize| styles.get(k).copied().unwrap_or(Style::LINE);
    let colour = |k: usize| style(k).colour.unwrap_or(PALETTE[k % PALETTE.len()]);
    let (w, h) = (1200usize, 720usize);
    let white = [255; 3];
    let black = [0; 3];
    let grey = [225; 3];
    let mut c = Canvas::new(w, h, white);
    let (left, right, top, bottom) = (180.0, 50.0, 60.0, 90.0);
    let (pw, ph) = (w as f64 - left - right, h as f64 - top - bottom);
    let finite = || series.iter().flat_map(|s| s.points.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in finite() {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 <= 1e-300 * x0.abs().max(1.0) {
        x0 -= 0.5;
        x1 += 0.5;
    }
    if styles.iter().any(|st| st.marker > 0) {
        let pad = (x1 - x0) * 0.04;
        x0 -= pad;
        x1 += pad;
    }
    let pad = (y1 - y0) * 0.05;
    if pad <= 1e-300 * y0.abs().max(1e-300) {
        let d = if y0 == 0.0 { 1.0 } else { 0.1 * y0.abs() };
        y0 -= d;
        y1 += d;
    } else {
        y0 -= pad;
        y1 += pad;
    }
    let sx = |x: f64| left + (x - x0) / (x1 - x0) * pw;
    let sy = |y: f64| top + (y1 - y) / (y1 - y0) * ph;
    let (xt, xs) = nice_ticks(x0, x1, 8);
    let (yt, ys) = nice_ticks(y0, y1, 7);
    for &t in &xt {
        let px = sx(t);
        c.line(px, top, px, top + ph, 1.0, grey);
        let lab = tick_label(t, xs);
        let lw = Canvas::text_width(&lab, 2) as f64;
        c.line(px, top + ph, px, top + ph + 8.0, 1.5, black);
        c.text((px - lw / 2.0) as i64, (top + ph + 14.0) as i64, &lab, 2, black);
    }
    for &t in &yt {
        let py = sy(t);
        c.line(left, py, left + pw, py, 1.0, grey);
        let lab = tick_label(t, ys);
        let lw = Canvas::text_width(&lab, 2) as f64;
        c.line(left - 8.0, py, left, py, 1.5, black);
        c.text((left - 14.0 - lw) as i64, (py - 8.0) as i64, &lab, 2, black);
    }
    if y0 < 0.0 && y1 > 0.0 {
        c.line(left, sy(0.0), left + pw, sy(0.0), 1.0, [160; 3]);
    }
    for (k, s) in series.iter().enumerate() {
        let (col, st) = (colour(k), style(k));
        let pts: Vec<(f64, f64)> = s.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).copied().collect();
        if st.line {
            let px: Vec<(f64, f64)> = pts.iter().map(|p| (sx(p.0), sy(p.1))).collect();
            polyline(&mut c, &px, if st.width > 0.0 { st.width } else { 2.5 }, st.dash, col);
        }
        let m = if st.marker > 0 {
            st.marker
        } else if pts.len() == 1 {
            3
        } else {
            0
        };
        if m > 0 {
            for p in &pts {
                let (px, py) = (sx(p.0) as i64, sy(p.1) as i64);
                c.rect(px - m, py - m, px + m + 1, py + m + 1, col);
            }
        }
    }
    // Frame.
    c.line(left, top, left + pw, top, 1.5, black);
    c.line(left, top + ph, left + pw, top + ph, 1.5, black);
    c.line(left, top, left, top + ph, 1.5, black);
    c.line(left + pw, top, left + pw, top + ph, 1.5, black);
    // Legend (top right, inside the frame).
    let shown: Vec<_> = series.iter().enumerate().filter(|(_, s)| !s.label.is_empty()).take(12).collect();
    if !shown.is_empty() {
        let lw = shown.iter().map(|(_, s)| Canvas::text_width(&s.label, 2)).max().unwrap_or(0) as i64 + 60;
        let lh = 24 * shown.len() as i64 + 8;
        let (lx, ly) = match legend {
            Legend::TopRight => ((left + pw) as i64 - lw - 12, top as i64 + 12),
            Legend::BottomLeft => (left as i64 + 12, (top + ph) as i64 - lh - 12),
        };
        c.rect(lx, ly, lx + lw, ly + lh, white);
        for (row, (k, s)) in shown.iter().enumerate() {
            let y = ly + 8 + 24 * row as i64;
            let (col, st) = (colour(*k), style(*k));
            if st.line || st.marker == 0 {
                let (y, w) = ((y + 8) as f64, if st.width > 0.0 { st.width.max(3.0) } else { 3.0 });
                polyline(&mut c, &[((lx + 4) as f64, y), ((lx + 44) as f64, y)], w, st.dash / 2.0, col);
            }
            if st.marker > 0 {
                let m = st.marker;
                c.rect(lx + 24 - m, y + 8 - m, lx + 24 + m + 1, y + 8 + m + 1, col);
            }
            c.text(lx + 48, y, &s.label, 2, black);
        }
    }
    let tw = Canvas::text_width(title, 2) as f64;
    c.text(((w as f64 - tw) / 2.0) as i64, 20, title, 2, black);
    let xw = Canvas::text_width(x_label, 2) as f64;
    c.text((left + (pw - xw) / 2.0) as i64, (h as f64 - 40.0) as i64, x_label, 2, black);
    let yw = Canvas::text_width(y_label, 2) as f64;
    c.text_vertical(16, (top + (ph + yw) / 2.0) as i64, y_label, 2, black);
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_numbers_inside_the_range() {
        let (t, s) = nice_ticks(-0.013, 0.002, 7);
        assert_eq!(s, 0.002);
        assert_eq!(t.len(), 8);
        assert!((t[0] + 0.012).abs() < 1e-15 && (t[7] - 0.002).abs() < 1e-15);
        assert_eq!(tick_label(-0.0120000001, 0.002), "-0.012");
        assert_eq!(tick_label(1e-18, 0.002), "0");
        assert_eq!(length_unit(0.004), (1e3, "mm"));
    }

    #[test]
    fn curves_on_top_of_each_other_stay_visible() {
        // Three identical series: each colour must cover a visible length of the line (the
        // plot is 970 px wide: the later, narrower and dashed lines leave the earlier ones'
        // margins and gaps), where a single solid width would show only the last colour.
        let pts: Vec<(f64, f64)> = (0..50).map(|k| (k as f64, (k as f64 / 8.0).sin())).collect();
        let s: Vec<Series> = (0..3).map(|k| Series { label: format!("node {k}"), points: pts.clone() }).collect();
        let c = line_plot(&s, "t", "x", "y");
        for (k, col) in PALETTE[..3].iter().enumerate() {
            let n = (0..c.height).flat_map(|y| (0..c.width).map(move |x| (x, y))).filter(|&(x, y)| c.get(x, y) == *col);
            assert!(n.count() > 1500, "series {k} hidden");
        }
    }

    #[test]
    fn a_line_is_drawn_in_the_series_colour() {
        let s = Series { label: "a".into(), points: vec![(0.0, 0.0), (1.0, 1.0)] };
        let c = line_plot(&[s], "t", "x", "y");
        let coloured =
            (0..c.height).flat_map(|y| (0..c.width).map(move |x| (x, y))).filter(|&(x, y)| c.get(x, y) == PALETTE[0]);
        assert!(coloured.count() > 500);
    }
}
