//! ParaView outputs of a run's rigid obstacles (the terms whose
//! [`crate::energy::ElasticTerm::obstacle`] is `Some`): per obstacle a PVD series
//! `obstacles/<name>.pvd` with one entry per frame of the sheet's `series.pvd`, at the same
//! times, listing the obstacle's surface ([`crate::contact::surface`]) at that time:
//!
//! - a moving obstacle: `obstacles/<name>/frame_NNNNN.vtu`, numbered as the sheet's frame of
//!   the same step;
//! - a static one: `obstacles/<name>/surface.vtu`, written once and listed at every time.
//!
//! Each VTU holds the surface's vertices at the frame's time (m) as points, its triangles as
//! cells, and point data `displacement` (m, from the rest shape: the motion's
//! `translation * profile(t)`) and `velocity` (m/s). `<name>` is the term's name with
//! characters other than ASCII letters, digits, `-` and `_` replaced by `_` (and `_2`,
//! `_3`, .. appended if two names then coincide).

use super::IoError;
use super::vtu::{PvdSeries, VtuFormat, vtu_frame};
use crate::contact::surface::{ObstacleView, SheetExtent, Surface};
use crate::energy::ElasticTerm;
use std::path::Path;

/// The folder (relative to the output folder) of the obstacles' series.
pub const OBSTACLE_DIR: &str = "obstacles";

/// File name of a static obstacle's surface, inside `obstacles/<name>/`.
const STATIC_FILE: &str = "surface.vtu";

/// The obstacle terms of `terms`: `(term index, file name stem)`, stems unique.
pub fn obstacle_stems(terms: &[Box<dyn ElasticTerm>]) -> Vec<(usize, String)> {
    let mut out: Vec<(usize, String)> = Vec::new();
    for (k, t) in terms.iter().enumerate().filter(|(_, t)| t.obstacle().is_some()) {
        let base: String =
            t.name().chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
        let base = if base.is_empty() { "obstacle".to_string() } else { base };
        let mut stem = base.clone();
        let mut n = 1;
        while out.iter().any(|(_, s)| *s == stem) {
            n += 1;
            stem = format!("{base}_{n}");
        }
        out.push((k, stem));
    }
    out
}

/// The files (relative to the output folder) that the obstacle series of `terms` may write
/// in a run of at most `frames` frames numbered `0..frames`.
pub fn planned_obstacle_files(terms: &[Box<dyn ElasticTerm>], frames: usize) -> Vec<String> {
    let mut f = Vec::new();
    for (k, stem) in obstacle_stems(terms) {
        f.push(format!("{OBSTACLE_DIR}/{stem}.pvd"));
        match terms[k].obstacle() {
            Some(v) if v.moves() => f.extend((0..frames).map(|n| format!("{OBSTACLE_DIR}/{stem}/frame_{n:05}.vtu"))),
            _ => f.push(format!("{OBSTACLE_DIR}/{stem}/{STATIC_FILE}")),
        }
    }
    f
}

/// Estimated bytes (text, as [`crate::scene::OutputPlan`] counts frames) that the obstacle
/// series of `terms` write in a run of `frames` frames: every frame of a moving obstacle,
/// one surface of a static one, and a PVD line per frame each.
pub fn planned_obstacle_bytes(terms: &[Box<dyn ElasticTerm>], frames: usize, format: VtuFormat) -> f64 {
    let text = match format {
        VtuFormat::Ascii => 2.5,
        _ => 4.0 / 3.0,
    };
    terms
        .iter()
        .filter_map(|t| t.obstacle())
        .map(|v| {
            let (nv, nt) = v.shape.surface_counts();
            // Positions, displacement, velocity: 9 doubles per vertex; 3 + 1 ids and a type
            // byte per triangle.
            let one = (nv as f64 * 72.0 + nt as f64 * 33.0) * text + 1024.0;
            let files = if v.moves() { frames as f64 } else { 1.0 };
            files * one + 90.0 * frames as f64
        })
        .sum()
}

/// The PVD series of one obstacle term.
pub struct ObstacleSeries {
    term: usize,
    stem: String,
    rest: Surface,
    moving: bool,
    pvd: PvdSeries,
    static_written: bool,
}

impl ObstacleSeries {
    /// One series per obstacle term of `terms`, written under `dir/obstacles/`; `sheet` (the
    /// rest sheet's extent) places a half-space's patch.
    pub fn for_terms(terms: &[Box<dyn ElasticTerm>], sheet: &SheetExtent, dir: &Path) -> Vec<Self> {
        obstacle_stems(terms)
            .into_iter()
            .filter_map(|(k, stem)| {
                let v = terms[k].obstacle()?;
                Some(Self {
                    term: k,
                    rest: v.shape.surface(sheet),
                    moving: v.moves(),
                    pvd: PvdSeries::with_prefix(
                        dir.join(OBSTACLE_DIR).join(format!("{stem}.pvd")),
                        &format!("{stem}/frame_"),
                    ),
                    stem,
                    static_written: false,
                })
            })
            .collect()
    }

    /// The index of the obstacle's term in the model's terms.
    pub fn term(&self) -> usize {
        self.term
    }

    /// The surface at rest.
    pub fn rest(&self) -> &Surface {
        &self.rest
    }

    /// The obstacle's view from its term (`None` if `terms` is not the list the series was
    /// made for).
    fn view<'t>(&self, terms: &'t [Box<dyn ElasticTerm>]) -> Option<ObstacleView<'t>> {
        terms.get(self.term)?.obstacle()
    }

    /// The surface's vertices (m, 3 per vertex) at time `t` (s).
    pub fn vertices_at(&self, terms: &[Box<dyn ElasticTerm>], t: f64) -> Vec<f64> {
        match self.view(terms) {
            Some(v) => v.surface_at(&self.rest, t).0,
            None => self.rest.vertices.clone(),
        }
    }

    /// List the surface at time `t` (s; where the solver has the obstacle: the time of the
    /// loads) in the series at PVD time `pvd_time` (s; the sheet frame's), as frame
    /// `number` (the sheet frame's number) if the obstacle moves, else the static surface
    /// (written the first time).
    pub fn add_frame(
        &mut self,
        terms: &[Box<dyn ElasticTerm>],
        number: usize,
        pvd_time: f64,
        t: f64,
        format: VtuFormat,
    ) -> Result<(), IoError> {
        let Some(v) = self.view(terms) else { return Ok(()) };
        let text = || {
            let (x, vel) = v.surface_at(&self.rest, t);
            vtu_frame(&self.rest.triangles, &self.rest.vertices, &x, &vel, &[], &[], format)
        };
        if self.moving {
            self.pvd.add_frame_numbered(number, pvd_time, &text())?;
        } else {
            let rel = format!("{}/{STATIC_FILE}", self.stem);
            let body = (!self.static_written).then(text);
            self.pvd.add_file(pvd_time, &rel, body.as_deref())?;
            self.static_written = true;
        }
        Ok(())
    }

    /// The files written so far, relative to the output folder.
    pub fn files(&self) -> impl Iterator<Item = String> + '_ {
        let pvd = (!self.pvd.is_empty()).then(|| format!("{OBSTACLE_DIR}/{}.pvd", self.stem));
        pvd.into_iter().chain(self.pvd.files().map(|f| format!("{OBSTACLE_DIR}/{f}")))
    }

    /// The PVD file, relative to the output folder.
    pub fn pvd_file(&self) -> String {
        format!("{OBSTACLE_DIR}/{}.pvd", self.stem)
    }

    /// True if the obstacle moves (a VTU per frame).
    pub fn moving(&self) -> bool {
        self.moving
    }

    /// Entries in the PVD.
    pub fn len(&self) -> usize {
        self.pvd.len()
    }

    /// True before the first entry.
    pub fn is_empty(&self) -> bool {
        self.pvd.is_empty()
    }
}
