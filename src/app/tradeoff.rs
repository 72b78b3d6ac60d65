//! The speed-accuracy trade, measured on this code: `lamina tradeoff` writes
//! `docs/tradeoff.md` (tables) and `docs/tradeoff.png` (error vs wall time, Pareto front).
//!
//! Three measurements, all on the equilateral cantilever strip of [`CantileverStrip`]
//! (L = 0.1 m, b = 0.01 m, h = 1 mm, Y = 1.5 GPa, rho = 1000 kg/m^3, clamped at x <= 0):
//!
//! 1. **Static** ([`static_table`]): the tip deflection under gravity (small deflection, tip/L
//!    ~ 1 %) over mesh refinement (rows of triangles across the width), Newton tolerance
//!    (loose / tight), derivative backend (analytic, ad, fd) and Hessian mode (exact,
//!    Gauss-Newton, projected onto PSD per stencil). Errors against Euler-Bernoulli `w L^4 / (8 D b)` (the discrete model
//!    bends with Poisson -1/3, so its tip is ~1.10-1.125 x that) and against the finest
//!    mesh solved with the analytic backend at the tight tolerance. The Pareto front of
//!    (wall time, error vs reference) is marked.
//! 2. **Dynamic** ([`dynamic_table`]): the strip released from flat under gravity vibrates
//!    about its static shape; a two-term linear-prediction fit (exact for one damped mode
//!    under implicit Euler) over the first period gives the numerical frequency and the
//!    amplitude kept per period, against implicit Euler's `atan(omega dt)/dt` and
//!    `(1 + omega^2 dt^2)^(-P/2)` (`P` = steps per numerical period).
//! 3. **Robustness** ([`robustness_table`]): exact vs Gauss-Newton vs projected Hessians on a thin (stiff)
//!    strip, on large time steps and from a strongly folded start; failures are rows too.
//! 4. **Integrators** ([`super::scheme_study`]): error against a converged reference vs wall
//!    time per time-integration scheme and step size.
//! 5. **Models** ([`super::model_study`]): each membrane + bending pair against theory
//!    (Euler-Bernoulli on the strip, Kirchhoff on a simply supported plate) vs wall time.
//!
//! Wall times are medians of repeated solves on the machine that runs the command (set-up of
//! the model excluded, the solver's symbolic analysis included); they are measurements, not
//! test assertions.

use crate::energy::TermSpec;
use crate::energy::{Backend, HessianMode};
use crate::io::IoError;
use crate::io::plot::{Legend, Series, Style, xy_plot_with_legend};
use crate::mesh::{MeshError, TriMesh, generate};
use crate::model::{MassSpec, Material, Model, ModelError};
use crate::solve::NewtonSettings;
use crate::time::{StaticSettings, StaticSolver, StepSettings, Stepper};
use nalgebra::Vector3;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Errors of the trade study's set-up and output (solver failures are table rows instead).
#[derive(Debug, thiserror::Error)]
pub enum TradeoffError {
    /// The strip mesh could not be generated.
    #[error("mesh: {0}")]
    Mesh(#[from] MeshError),
    /// The model could not be built.
    #[error("model: {0}")]
    Model(#[from] ModelError),
    /// An output file could not be written.
    #[error("{0}")]
    Io(#[from] IoError),
    /// A reference run of the study failed.
    #[error("the reference run failed: {0}")]
    Reference(String),
    /// The output folder could not be created.
    #[error("cannot create output folder {path}: {source}")]
    CreateDir {
        /// The folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

// ---------------------------------------------------------------------------------------
// The cantilever strip
// ---------------------------------------------------------------------------------------

/// A cantilever strip of free length `length` and width `width` (m), `rows` rows of
/// near-equilateral triangles across, extended by one cell behind x = 0; every node with
/// x <= 0 is clamped (two node layers: a clamp at x ~ 0).
#[derive(Clone, Debug)]
pub struct CantileverStrip {
    /// The mesh (flat, in the plane z = 0; x from `-cell` to `length`).
    pub mesh: TriMesh,
    /// Clamped nodes (x <= 0).
    pub clamped: Vec<usize>,
    /// Tip nodes (x = `length`).
    pub tip: Vec<usize>,
    /// Edge length along x (m), rounded so that `length` is a whole number of cells.
    pub cell: f64,
    /// Free length (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
    /// Rows of triangles across the width.
    pub rows: usize,
}

impl CantileverStrip {
    /// The strip `length x width` (m, both > 0) with `rows` (>= 1) rows across.
    pub fn new(length: f64, width: f64, rows: usize) -> Result<Self, MeshError> {
        if !(length.is_finite() && width.is_finite() && length > 0.0 && width > 0.0 && rows >= 1) {
            return Err(MeshError::Generator(format!(
                "cantilever strip needs positive length and width and >= 1 row, got {length} m, {width} m, {rows} rows"
            )));
        }
        let cell = width / (rows as f64 * 3f64.sqrt() / 2.0);
        let cell = length / (length / cell).round().max(1.0);
        let mut mesh = generate::equilateral_strip(length + cell, width, cell)?;
        for p in &mut mesh.positions {
            p.x -= cell;
        }
        let clamped = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x <= 1e-9 * length).collect();
        let tip = (0..mesh.n_nodes()).filter(|&i| mesh.positions[i].x >= length * (1.0 - 1e-9)).collect();
        Ok(Self { mesh, clamped, tip, cell, length, width, rows })
    }

    /// Springs + hinges with `backend`, density masses `rho` (kg/m^3), gravity `-g` (m/s^2)
    /// along z, clamped, on `mesh` (the strip's own mesh or a deformed copy of it as the
    /// initial shape; the rest shape is always the flat strip).
    pub fn model_on(
        &self,
        mesh: TriMesh,
        material: Material,
        rho: f64,
        g: f64,
        backend: Backend,
    ) -> Result<Model, ModelError> {
        Model::builder(mesh, material)
            .rest_positions(self.mesh.positions.clone())
            .term(TermSpec::new("stretch").backend(backend))
            .term(TermSpec::new("bend").backend(backend))
            .mass(MassSpec::Density(rho))
            .gravity([0.0, 0.0, -g])
            .fix_nodes(self.clamped.clone())
            .build()
    }

    /// [`CantileverStrip::model_on`] the flat strip.
    pub fn model(&self, material: Material, rho: f64, g: f64, backend: Backend) -> Result<Model, ModelError> {
        self.model_on(self.mesh.clone(), material, rho, g, backend)
    }

    /// The first eigenmode of `K phi = omega^2 M phi` of `model` (K: its Hessian at its
    /// initial positions, M: its lumped masses; free DOFs only) as positions: the initial
    /// positions displaced along the mode so that the tip moves by `tip_amplitude` (m) in z,
    /// and omega_1 (rad/s). Dense eigen-solve: for the study's small strips.
    pub fn first_mode(&self, model: &Model, tip_amplitude: f64) -> Result<(Vec<f64>, f64), TradeoffError> {
        let rest = model.initial_positions().to_vec();
        let mut asm = crate::assembly::Assembler::new(model.terms(), model.n_dofs(), model.free_mask());
        let mut grad = vec![0.0; model.n_dofs()];
        asm.assemble(model.terms(), &rest, &mut grad).map_err(|e| TradeoffError::Reference(e.to_string()))?;
        let free = asm.free_dofs().to_vec();
        let n = free.len();
        // A = M^-1/2 K M^-1/2 over the free DOFs (the Hessian is stored as its lower triangle).
        let h = asm.hessian();
        let (ptr, rows, vals) = (h.symbolic().col_ptr(), h.symbolic().row_idx(), h.val());
        let inv_sqrt_m: Vec<f64> = free.iter().map(|&d| 1.0 / model.dof_mass(d).sqrt()).collect();
        let mut a = nalgebra::DMatrix::<f64>::zeros(n, n);
        for c in 0..n {
            for k in ptr[c]..ptr[c + 1] {
                let r = rows[k];
                let v = vals[k] * inv_sqrt_m[r] * inv_sqrt_m[c];
                a[(r, c)] = v;
                a[(c, r)] = v;
            }
        }
        let eig = nalgebra::SymmetricEigen::new(a);
        let (k1, &lambda) = eig
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .ok_or_else(|| TradeoffError::Reference("no free DOF".into()))?;
        let mut shape = vec![0.0; model.n_dofs()];
        for (i, &d) in free.iter().enumerate() {
            shape[d] = eig.eigenvectors[(i, k1)] * inv_sqrt_m[i];
        }
        let tip = self.tip_z(&rest.iter().zip(&shape).map(|(r, s)| r + s).collect::<Vec<_>>()) - self.tip_z(&rest);
        let phi = rest.iter().zip(&shape).map(|(r, s)| r + tip_amplitude / tip * s).collect();
        Ok((phi, lambda.max(0.0).sqrt()))
    }

    /// Mean z (m) of the tip nodes in `q`.
    pub fn tip_z(&self, q: &[f64]) -> f64 {
        self.tip.iter().map(|&i| q[3 * i + 2]).sum::<f64>() / self.tip.len().max(1) as f64
    }

    /// Euler-Bernoulli tip deflection (m, positive down) under self-weight with
    /// `EI = D b`: `w L^4 / (8 D b)`, `w = rho h b g` (N/m).
    pub fn euler_bernoulli_tip(&self, material: Material, rho: f64, g: f64) -> f64 {
        let w = rho * material.thickness * self.width * g;
        w * self.length.powi(4) / (8.0 * material.bending_rigidity() * self.width)
    }

    /// A copy of the mesh folded about the line x = `at` (m): the band `[at, at + arc]` is
    /// bent isometrically onto a circular arc turning by `angle` (rad) about the y axis, the
    /// rest of the free part follows rigidly (z up for positive angles).
    pub fn folded(&self, at: f64, arc: f64, angle: f64) -> TriMesh {
        let mut mesh = self.mesh.clone();
        let r = arc / angle;
        for p in &mut mesh.positions {
            let s = p.x - at;
            if s <= 0.0 {
                continue;
            }
            let (x, z) = if s <= arc {
                (at + r * (s / r).sin(), r * (1.0 - (s / r).cos()))
            } else {
                let (sn, cs) = angle.sin_cos();
                let (x0, z0) = (at + r * sn, r * (1.0 - cs));
                (x0 + (s - arc) * cs, z0 + (s - arc) * sn)
            };
            *p = Vector3::new(x, p.y, z);
        }
        mesh
    }
}

/// The study's strip: L = 0.1 m, b = 0.01 m (L/b = 10).
pub const LENGTH: f64 = 0.1;
/// Width (m).
pub const WIDTH: f64 = 0.01;
/// Density (kg/m^3).
pub const DENSITY: f64 = 1000.0;
/// Gravity (m/s^2).
pub const GRAVITY: f64 = 9.81;
/// The study's material: Y = 1.5 GPa, h = 1 mm (tip/L ~ 1.1 %: small deflection).
pub const MATERIAL: Material = Material::new(1.5e9, 1e-3);
/// The discrete model's expected band of tip / Euler-Bernoulli on a narrow equilateral strip
/// (bending Poisson ratio -1/3: ~1.10, limit 1.125 for EI = (8/9) D b).
pub const EXPECTED_BAND: (f64, f64) = (1.10, 1.125);

// ---------------------------------------------------------------------------------------
// Settings of the study
// ---------------------------------------------------------------------------------------

/// A Newton tolerance of the study.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Tolerance {
    /// `max|f| <= 1e-3 F` (F: the force scale), no step test.
    Loose,
    /// `max|f| <= 1e-12 F` or an update below `1e-14 L` (in practice: the round-off floor).
    Tight,
}

impl Tolerance {
    /// The Newton settings (100 iterations at most, line search on).
    pub fn settings(self) -> NewtonSettings {
        let base = NewtonSettings { max_iterations: 100, ..Default::default() };
        match self {
            Tolerance::Loose => NewtonSettings { rtol: 1e-3, step_tol: 0.0, ..base },
            Tolerance::Tight => NewtonSettings { rtol: 1e-12, step_tol: 1e-14, ..base },
        }
    }
    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            Tolerance::Loose => "loose (rtol 1e-3)",
            Tolerance::Tight => "tight (rtol 1e-12)",
        }
    }
}

/// One solver configuration: derivative backend, Hessian mode, tolerance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Derivative backend of both terms.
    pub backend: Backend,
    /// Hessian mode of both terms.
    pub mode: HessianMode,
    /// Newton tolerance.
    pub tol: Tolerance,
}

impl Config {
    /// "analytic / exact", "ad / gauss_newton", ...
    pub fn label(&self) -> String {
        format!("{} / {}", self.backend, self.mode)
    }
}

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// A tiny subset that runs in seconds (for tests): 4 and 8 rows, two time steps, every
    /// robustness case on the 4-row strip.
    pub quick: bool,
    /// Repeats of each static solve for the median wall time (solves longer than 2 s run once).
    pub repeats: usize,
}

impl Options {
    /// The full study (`quick = false`) or the quick subset, 3 repeats.
    pub fn new(quick: bool) -> Self {
        Self { quick, repeats: 3 }
    }
    fn levels(&self) -> Vec<usize> {
        if self.quick { vec![4, 8] } else { vec![4, 8, 16, 32] }
    }
}

/// Build `strip`'s model with `cfg`'s backend and Hessian mode.
fn configured(strip: &CantileverStrip, mesh: TriMesh, g: f64, m: Material, cfg: Config) -> Result<Model, ModelError> {
    let mut model = strip.model_on(mesh, m, DENSITY, g, cfg.backend)?;
    for name in ["stretch", "bend"] {
        model.set_hessian_mode(name, cfg.mode)?;
    }
    Ok(model)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

// ---------------------------------------------------------------------------------------
// 1. Static table
// ---------------------------------------------------------------------------------------

/// One row of the static table.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticRow {
    /// Rows of triangles across the width.
    pub rows: usize,
    /// Free DOFs.
    pub free_dofs: usize,
    /// Solver configuration.
    pub config: Config,
    /// Median wall time of the solve (s).
    pub wall: f64,
    /// Solves timed.
    pub repeats: usize,
    /// Newton iterations.
    pub iterations: usize,
    /// Tip deflection (m, positive down); NaN on failure.
    pub tip: f64,
    /// Tip / Euler-Bernoulli (`w L^4 / (8 D b)`).
    pub ratio_eb: f64,
    /// |tip / tip_ref - 1| against the reference row (finest mesh, analytic, exact, tight).
    pub err_ref: f64,
    /// On the Pareto front of (wall, err_ref) among the converged rows.
    pub pareto: bool,
    /// The reference row itself.
    pub reference: bool,
    /// The solver's error message, if it failed.
    pub error: Option<String>,
}

impl StaticRow {
    /// Relative distance of [`StaticRow::ratio_eb`] to [`EXPECTED_BAND`]: 0 inside,
    /// `ratio / 1.125 - 1` above, `ratio / 1.10 - 1` below.
    pub fn band_deviation(&self) -> f64 {
        let (lo, hi) = EXPECTED_BAND;
        if self.ratio_eb > hi {
            self.ratio_eb / hi - 1.0
        } else if self.ratio_eb < lo {
            self.ratio_eb / lo - 1.0
        } else {
            0.0
        }
    }
}

/// The configurations of the static table, in table order.
pub fn static_configs() -> Vec<Config> {
    let mut v = Vec::new();
    for tol in [Tolerance::Loose, Tolerance::Tight] {
        for (backend, mode) in [
            (Backend::Analytic, HessianMode::Exact),
            (Backend::Ad, HessianMode::Exact),
            (Backend::Fd, HessianMode::Exact),
            (Backend::Analytic, HessianMode::GaussNewton),
            (Backend::Ad, HessianMode::GaussNewton),
            (Backend::Analytic, HessianMode::Projected),
        ] {
            v.push(Config { backend, mode, tol });
        }
    }
    v
}

/// A static solve's Newton iterations and solution (m), or its error message.
type Solved = Result<(usize, Vec<f64>), String>;

/// One static solve of `model` from its initial positions, timed `repeats` times (once if it
/// takes more than 2 s): (median wall s, repeats, iterations, solution) or the error message.
fn timed_static(model: &Model, settings: StaticSettings, repeats: usize) -> (f64, usize, Solved) {
    let mut times = Vec::new();
    let mut out = Err("not run".to_string());
    for _ in 0..repeats.max(1) {
        let t0 = Instant::now();
        let mut q = model.initial_positions().to_vec();
        let r = StaticSolver::new(model, settings).and_then(|mut s| s.solve(model, &mut q));
        times.push(t0.elapsed().as_secs_f64());
        out = r.map(|r| (r.iterations(), q)).map_err(|e| e.to_string());
        if out.is_err() || times.iter().sum::<f64>() > 2.0 {
            break;
        }
    }
    let n = times.len();
    (median(times), n, out)
}

/// The static table (see the module docs); the reference is the finest level, analytic,
/// exact, tight.
pub fn static_table(opts: &Options) -> Result<Vec<StaticRow>, TradeoffError> {
    let mut rows = Vec::new();
    let levels = opts.levels();
    for &level in &levels {
        let strip = CantileverStrip::new(LENGTH, WIDTH, level)?;
        let eb = strip.euler_bernoulli_tip(MATERIAL, DENSITY, GRAVITY);
        for cfg in static_configs() {
            let model = configured(&strip, strip.mesh.clone(), GRAVITY, MATERIAL, cfg)?;
            let settings = StaticSettings { load_steps: 1, newton: cfg.tol.settings(), ..Default::default() };
            let (wall, repeats, out) = timed_static(&model, settings, opts.repeats);
            let (iterations, tip, error) = match out {
                Ok((it, q)) => (it, -strip.tip_z(&q), None),
                Err(e) => (0, f64::NAN, Some(e)),
            };
            rows.push(StaticRow {
                rows: level,
                free_dofs: model.n_free(),
                config: cfg,
                wall,
                repeats,
                iterations,
                tip,
                ratio_eb: tip / eb,
                err_ref: f64::NAN,
                pareto: false,
                reference: false,
                error,
            });
        }
    }
    let finest = *levels.last().unwrap_or(&0);
    let reference = rows.iter().position(|r| {
        r.rows == finest
            && r.config == Config { backend: Backend::Analytic, mode: HessianMode::Exact, tol: Tolerance::Tight }
    });
    if let Some(k) = reference {
        rows[k].reference = true;
        let tip_ref = rows[k].tip;
        for r in &mut rows {
            r.err_ref = (r.tip / tip_ref - 1.0).abs();
        }
    }
    mark_pareto(&mut rows);
    Ok(rows)
}

/// Mark the rows not dominated in (wall, err_ref): no other converged row is at least as fast
/// and at least as accurate, and strictly better in one.
fn mark_pareto(rows: &mut [StaticRow]) {
    let ok = |r: &StaticRow| r.error.is_none() && r.err_ref.is_finite() && r.wall.is_finite();
    let pts: Vec<(f64, f64, bool)> = rows.iter().map(|r| (r.wall, r.err_ref, ok(r))).collect();
    for (i, r) in rows.iter_mut().enumerate() {
        let (t, e, good) = pts[i];
        r.pareto = good
            && !pts
                .iter()
                .enumerate()
                .any(|(j, &(tj, ej, gj))| j != i && gj && tj <= t && ej <= e && (tj < t || ej < e));
    }
}

// ---------------------------------------------------------------------------------------
// 2. Dynamic table
// ---------------------------------------------------------------------------------------

/// One row of the dynamic table.
#[derive(Clone, Debug, PartialEq)]
pub struct DynamicRow {
    /// `omega dt` with `omega` the first bending frequency (rad/s) from the mesh's static EI.
    pub omega_dt: f64,
    /// Time step (s).
    pub dt: f64,
    /// Steps taken.
    pub steps: usize,
    /// Newton iterations over all steps.
    pub iterations: usize,
    /// Wall time of the run (s).
    pub wall: f64,
    /// Measured numerical angular frequency / `omega`.
    pub freq_measured: f64,
    /// Implicit Euler's prediction `atan(omega dt) / (omega dt)`.
    pub freq_predicted: f64,
    /// Measured amplitude kept per numerical period.
    pub decay_measured: f64,
    /// Predicted `(1 + omega^2 dt^2)^(-P/2)`, `P = 2 pi / atan(omega dt)` steps per period.
    pub decay_predicted: f64,
    /// Measured numerical frequency / that of the smallest `dt`, minus 1.
    pub freq_err_ref: f64,
    /// The solver's error message, if it failed.
    pub error: Option<String>,
}

/// The `omega dt` values of the dynamic table.
pub fn omega_dts(quick: bool) -> Vec<f64> {
    if quick { vec![0.1, 1.0] } else { vec![0.05, 0.1, 0.2, 0.5, 1.0, 2.0] }
}

/// Fit `y_{n+1} = p y_n + q y_{n-1}` (least squares) to `y`: for one damped mode `y_n =
/// Re(c mu^n)` this is exact with `p = 2 Re mu`, `q = -|mu|^2`. Returns `(|mu|, arg mu)`
/// (amplitude factor per step, phase per step in rad), or `None` if the fit is not an
/// oscillation.
pub fn damped_mode_fit(y: &[f64]) -> Option<(f64, f64)> {
    if y.len() < 4 {
        return None;
    }
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for n in 1..y.len() - 1 {
        let (u, v, w) = (y[n], y[n - 1], y[n + 1]);
        a11 += u * u;
        a12 += u * v;
        a22 += v * v;
        b1 += u * w;
        b2 += v * w;
    }
    let det = a11 * a22 - a12 * a12;
    if det.abs() <= 1e-300 || !det.is_finite() {
        return None;
    }
    let p = (b1 * a22 - b2 * a12) / det;
    let q = (a11 * b2 - a12 * b1) / det;
    if q >= 0.0 {
        return None;
    }
    let r = (-q).sqrt();
    let c = p / (2.0 * r);
    if c.abs() >= 1.0 {
        return None;
    }
    Some((r, c.acos()))
}

/// The dynamic table on the `rows`-row strip: tight tolerance, analytic backend, exact Hessian.
pub fn dynamic_table(opts: &Options) -> Result<(Vec<DynamicRow>, f64), TradeoffError> {
    let rows = if opts.quick { 4 } else { 8 };
    let strip = CantileverStrip::new(LENGTH, WIDTH, rows)?;
    let cfg = Config { backend: Backend::Analytic, mode: HessianMode::Exact, tol: Tolerance::Tight };
    let model = configured(&strip, strip.mesh.clone(), GRAVITY, MATERIAL, cfg)?;
    // Centre of the oscillation and the mesh's own EI from the static solution.
    let (_, _, st) =
        timed_static(&model, StaticSettings { load_steps: 1, newton: cfg.tol.settings(), ..Default::default() }, 1);
    let z_static = match st {
        Ok((_, q)) => strip.tip_z(&q),
        Err(e) => {
            let row = |omega_dt| DynamicRow {
                omega_dt,
                dt: f64::NAN,
                steps: 0,
                iterations: 0,
                wall: f64::NAN,
                freq_measured: f64::NAN,
                freq_predicted: omega_dt.atan() / omega_dt,
                decay_measured: f64::NAN,
                decay_predicted: f64::NAN,
                freq_err_ref: f64::NAN,
                error: Some(format!("static solve: {e}")),
            };
            return Ok((omega_dts(opts.quick).into_iter().map(row).collect(), f64::NAN));
        }
    };
    let w = DENSITY * MATERIAL.thickness * WIDTH * GRAVITY;
    let ei = w * LENGTH.powi(4) / (8.0 * -z_static);
    let omega = 1.8751f64.powi(2) * (ei / (DENSITY * MATERIAL.thickness * WIDTH * LENGTH.powi(4))).sqrt();
    let mut out = Vec::new();
    for wdt in omega_dts(opts.quick) {
        let dt = wdt / omega;
        let period_steps = 2.0 * std::f64::consts::PI / wdt.atan();
        let steps = (1.6 * period_steps).ceil() as usize + 12;
        let freq_predicted = wdt.atan() / wdt;
        let decay_predicted = (1.0 + wdt * wdt).powf(-0.5 * period_steps);
        let mut row = DynamicRow {
            omega_dt: wdt,
            dt,
            steps: 0,
            iterations: 0,
            wall: f64::NAN,
            freq_measured: f64::NAN,
            freq_predicted,
            decay_measured: f64::NAN,
            decay_predicted,
            freq_err_ref: f64::NAN,
            error: None,
        };
        let settings = StepSettings { dt, newton: cfg.tol.settings(), ..Default::default() };
        let mut y = vec![strip.tip_z(model.initial_positions()) - z_static];
        let t0 = Instant::now();
        let run = Stepper::new(&model, settings).and_then(|mut s| {
            let mut state = model.initial_state();
            s.run(&model, &mut state, steps, |st, _| y.push(strip.tip_z(&st.q) - z_static))
        });
        row.wall = t0.elapsed().as_secs_f64();
        match run {
            Ok(r) => {
                row.steps = r.steps;
                row.iterations = r.iterations;
                // From the first extreme (the higher modes have decayed by then) over one
                // numerical period (at least 6 samples).
                let start = ((0.25 * period_steps) as usize).max(1);
                let first =
                    (start..y.len() - 1).find(|&k| (y[k] - y[k - 1]) * (y[k + 1] - y[k]) <= 0.0).unwrap_or(start);
                let len = (period_steps.ceil() as usize + 1).max(6);
                let end = (first + len).min(y.len());
                match damped_mode_fit(&y[first..end]) {
                    Some((r, phase)) => {
                        row.freq_measured = phase / wdt;
                        row.decay_measured = r.powf(2.0 * std::f64::consts::PI / phase);
                    }
                    None => row.error = Some("no oscillation found in the tip signal".into()),
                }
            }
            Err(e) => row.error = Some(e.to_string()),
        }
        out.push(row);
    }
    if let Some(f_ref) = out.first().map(|r| r.freq_measured * r.omega_dt / r.dt) {
        for r in &mut out {
            r.freq_err_ref = r.freq_measured * r.omega_dt / r.dt / f_ref - 1.0;
        }
    }
    Ok((out, omega))
}

// ---------------------------------------------------------------------------------------
// 3. Robustness: exact vs Gauss-Newton
// ---------------------------------------------------------------------------------------

/// One row of the robustness table.
#[derive(Clone, Debug, PartialEq)]
pub struct RobustRow {
    /// Which case.
    pub case: String,
    /// The configuration (tight tolerance).
    pub config: Config,
    /// Converged.
    pub converged: bool,
    /// Newton iterations (up to the failure, if it failed).
    pub iterations: usize,
    /// Wall time (s).
    pub wall: f64,
    /// The case's result: tip z (m) at the end.
    pub tip_z: f64,
    /// The solver's error message, if it failed.
    pub error: Option<String>,
}

/// The robustness table: (a) stiff: a thin strip (h = 0.2 mm, L/h = 500, tip/L ~ 0.2) solved
/// statically in one load step; (b) large dt: 3 implicit steps of 0.5 s (omega dt ~ 60) on the
/// h = 1 mm strip; (c) near-fold: the strip folded by 160 degrees over one cell at mid-length,
/// released (static solve back to equilibrium under gravity). Analytic vs AD backend with an
/// exact Hessian, Gauss-Newton and the projected Hessian; tight tolerance, 100 iterations at most.
pub fn robustness_table(opts: &Options) -> Result<Vec<RobustRow>, TradeoffError> {
    let rows = if opts.quick { 4 } else { 8 };
    let strip = CantileverStrip::new(LENGTH, WIDTH, rows)?;
    let thin = Material { thickness: 2e-4, ..MATERIAL };
    let configs = [
        Config { backend: Backend::Analytic, mode: HessianMode::Exact, tol: Tolerance::Tight },
        Config { backend: Backend::Ad, mode: HessianMode::GaussNewton, tol: Tolerance::Tight },
        Config { backend: Backend::Analytic, mode: HessianMode::Projected, tol: Tolerance::Tight },
    ];
    let fold = strip.folded(0.5 * LENGTH, strip.cell, 160f64.to_radians());
    let mut out = Vec::new();
    let cases: [(&str, TriMesh, Material, Option<f64>); 3] = [
        ("(a) stiff: h = 0.2 mm (L/h = 500), static, 1 load step", strip.mesh.clone(), thin, None),
        ("(b) large dt: 3 steps of dt = 0.5 s (omega dt ~ 60)", strip.mesh.clone(), MATERIAL, Some(0.5)),
        ("(c) near-fold: folded 160 deg at mid-length, static release", fold, MATERIAL, None),
    ];
    for (case, mesh, mat, dt) in cases {
        for cfg in configs {
            let model = configured(&strip, mesh.clone(), GRAVITY, mat, cfg)?;
            let newton = cfg.tol.settings();
            let t0 = Instant::now();
            let (iterations, result) = match dt {
                None => {
                    let mut q = model.initial_positions().to_vec();
                    match StaticSolver::new(&model, StaticSettings { load_steps: 1, newton, ..Default::default() })
                        .and_then(|mut s| s.solve(&model, &mut q))
                    {
                        Ok(r) => (r.iterations(), Ok(strip.tip_z(&q))),
                        Err(e) => (failed_iterations(&e), Err(e.to_string())),
                    }
                }
                Some(dt) => {
                    let mut state = model.initial_state();
                    let mut its = 0;
                    match Stepper::new(&model, StepSettings { dt, newton, ..Default::default() })
                        .and_then(|mut s| s.run(&model, &mut state, 3, |_, st| its += st.newton.iterations))
                    {
                        Ok(r) => (r.iterations, Ok(strip.tip_z(&state.q))),
                        Err(e) => (its + failed_iterations(&e), Err(e.to_string())),
                    }
                }
            };
            let wall = t0.elapsed().as_secs_f64();
            out.push(RobustRow {
                case: case.to_string(),
                config: cfg,
                converged: result.is_ok(),
                iterations,
                wall,
                tip_z: *result.as_ref().unwrap_or(&f64::NAN),
                error: result.err(),
            });
        }
    }
    Ok(out)
}

fn failed_iterations(e: &crate::time::SolveError) -> usize {
    match e {
        crate::time::SolveError::Step { source, .. } | crate::time::SolveError::Static { source, .. } => {
            source.iterations
        }
        _ => 0,
    }
}

// ---------------------------------------------------------------------------------------
// The report
// ---------------------------------------------------------------------------------------

/// Everything measured by [`run`].
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// The options used.
    pub options: Options,
    /// Static table.
    pub statics: Vec<StaticRow>,
    /// Dynamic table.
    pub dynamics: Vec<DynamicRow>,
    /// First bending frequency (rad/s) of the dynamic table's mesh, from its static EI.
    pub omega: f64,
    /// Robustness table.
    pub robust: Vec<RobustRow>,
    /// Integrator table ([`super::scheme_study`]) and the first bending frequency (rad/s) it
    /// used.
    pub schemes: (Vec<super::scheme_study::SchemeRow>, f64),
    /// Model table ([`super::model_study`]).
    pub models: Vec<super::model_study::ModelRow>,
    /// Contact table ([`super::contact_study`]) and its reference.
    pub contact: (super::contact_study::ContactReference, Vec<super::contact_study::ContactRow>),
    /// Machine: `nproc` and CPU model.
    pub machine: String,
    /// Total wall time of the study (s).
    pub wall: f64,
}

fn machine() -> String {
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    // The load when the study starts: timings on a shared machine are longer than on an idle one.
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(|l| format!(", load average {l} at the start")))
        .unwrap_or_default();
    format!("{cpus} CPUs available ({model}{load})")
}

/// Run the whole study.
pub fn run(options: &Options) -> Result<Report, TradeoffError> {
    let t0 = Instant::now();
    let statics = static_table(options)?;
    let (dynamics, omega) = dynamic_table(options)?;
    let robust = robustness_table(options)?;
    let schemes = super::scheme_study::scheme_table(options.quick)?;
    let models = super::model_study::model_table(options.quick)?;
    let contact = super::contact_study::contact_table(options.quick)?;
    Ok(Report {
        options: options.clone(),
        statics,
        dynamics,
        omega,
        robust,
        schemes,
        models,
        contact,
        machine: machine(),
        wall: t0.elapsed().as_secs_f64(),
    })
}

fn cell(v: f64, prec: usize) -> String {
    if v.is_finite() { format!("{v:.prec$}") } else { "-".into() }
}

fn sci(v: f64) -> String {
    if v.is_finite() { format!("{v:.2e}") } else { "-".into() }
}

/// An error message for a table cell: one line, no `|`, Newton's residual history cut off.
fn one_line(s: &str) -> String {
    let s = s.split(", history [").next().unwrap_or(s);
    s.replace('|', "/").replace('\n', " ")
}

/// The markdown text of `docs/tradeoff.md`.
pub fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let cmd = if r.options.quick { "tradeoff --quick" } else { "tradeoff" };
    let _ = writeln!(s, "# Speed and accuracy of lamina's choices\n");
    let _ = writeln!(
        s,
        "Written by `lamina {cmd}` (`cargo run --release -- {cmd}`) on {}; the whole study took {:.1} s. \
         Wall times are medians of up to {} solves (solves over 2 s ran once), model set-up excluded.\n",
        r.machine, r.wall, r.options.repeats
    );
    let _ = writeln!(
        s,
        "Strip: L = {LENGTH} m, b = {WIDTH} m (L/b = 10), h = {} m, Y = {:.1e} Pa, rho = {DENSITY} kg/m^3, \
         equilateral mesh with `rows` rows of triangles across, clamped at x <= 0 (two node layers), gravity {GRAVITY} m/s^2.\n",
        MATERIAL.thickness, MATERIAL.youngs_modulus
    );
    // Static.
    let _ = writeln!(s, "## 1. Static cantilever: mesh, tolerance, backend, Hessian mode\n");
    let _ = writeln!(
        s,
        "Tip deflection under self-weight (tip/L ~ 1.1 %). `tip/EB` = tip / (w L^4 / (8 D b)); the discrete model bends \
         with Poisson ratio -1/3, so the expected value is 1.10-1.125 (`band dev.`: relative distance to that band, 0 inside). \
         `err vs ref` = |tip / tip_ref - 1| against the reference row (finest mesh, analytic, exact, tight; marked R). \
         `P` marks the Pareto front of (wall time, err vs ref): no other row is both faster and more accurate. \
         The Gauss-Newton Hessian comes from a first-order AD pass of the strain whatever the backend; the backend \
         then only sets the gradient of the line search. Loose: max|f| <= 1e-3 F; tight: max|f| <= 1e-12 F or the \
         round-off floor (F: the largest force in the balance).\n"
    );
    let _ = writeln!(
        s,
        "| rows | free DOFs | backend / Hessian | tolerance | wall (s) | Newton it | tip (m) | tip/EB | band dev. | err vs ref | front |"
    );
    let _ = writeln!(s, "|---:|---:|---|---|---:|---:|---:|---:|---:|---:|:---:|");
    for row in &r.statics {
        let mark = if row.reference {
            "R P"
        } else if row.pareto {
            "P"
        } else {
            ""
        };
        match &row.error {
            None => {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {mark} |",
                    row.rows,
                    row.free_dofs,
                    row.config.label(),
                    row.config.tol.name(),
                    sci(row.wall),
                    row.iterations,
                    if row.tip.is_finite() { format!("{:.6e}", row.tip) } else { "-".into() },
                    cell(row.ratio_eb, 4),
                    if row.band_deviation() == 0.0 {
                        "0".into()
                    } else {
                        format!("{:+.2} %", 100.0 * row.band_deviation())
                    },
                    sci(row.err_ref),
                );
            }
            Some(e) => {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | failed | - | - | - | - | {} |",
                    row.rows,
                    row.free_dofs,
                    row.config.label(),
                    row.config.tol.name(),
                    sci(row.wall),
                    one_line(e)
                );
            }
        }
    }
    let _ = writeln!(s, "\n![error vs wall time](tradeoff.png)\n");
    // Dynamic.
    let _ = writeln!(s, "## 2. Time step: implicit Euler's numerical damping and dispersion\n");
    let rows_dyn = if r.options.quick { 4 } else { 8 };
    let _ = writeln!(
        s,
        "The {rows_dyn}-row strip released from flat under gravity vibrates about its static shape (analytic, exact, tight). \
         omega = {:.2} rad/s ({:.2} Hz) is the first bending frequency with this mesh's static EI (1.8751^2 sqrt(EI / (rho h b L^4))). \
         A fit `y_(n+1) = p y_n + q y_(n-1)` of the tip displacement over the first period after the first extreme \
         (exact for one damped mode under implicit Euler) gives the numerical frequency `arg(mu)/dt` and the amplitude \
         kept per period `|mu|^P`; implicit Euler predicts `atan(omega dt)/dt` and `(1 + omega^2 dt^2)^(-P/2)`, \
         `P = 2 pi / atan(omega dt)` steps per period. `freq vs smallest dt`: numerical frequency / that of the smallest dt, minus 1.\n",
        r.omega,
        r.omega / (2.0 * std::f64::consts::PI)
    );
    let _ = writeln!(
        s,
        "| omega dt | dt (s) | steps | Newton it | wall (s) | omega_num/omega measured | atan(omega dt)/(omega dt) | amplitude kept per period, measured | predicted | freq vs smallest dt |"
    );
    let _ = writeln!(s, "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for row in &r.dynamics {
        let tail = match &row.error {
            None => format!(
                "{} | {} | {} | {} | {} |",
                cell(row.freq_measured, 4),
                cell(row.freq_predicted, 4),
                sci(row.decay_measured),
                sci(row.decay_predicted),
                if row.freq_err_ref.is_finite() { format!("{:+.2} %", 100.0 * row.freq_err_ref) } else { "-".into() }
            ),
            Some(e) => format!(
                "failed: {} | {} | - | {} | - |",
                one_line(e),
                cell(row.freq_predicted, 4),
                sci(row.decay_predicted)
            ),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {tail}",
            row.omega_dt,
            sci(row.dt),
            row.steps,
            row.iterations,
            sci(row.wall)
        );
    }
    // Robustness.
    let _ = writeln!(s, "\n## 3. Exact vs Gauss-Newton vs projected Hessian: robustness\n");
    let _ = writeln!(
        s,
        "Tight tolerance, at most 100 Newton iterations, line search, projection-then-shift fallback on (`newton.indefinite` default), on the {rows_dyn}-row strip. \
         Failures are reported as they happened.\n"
    );
    let _ = writeln!(s, "| case | backend / Hessian | converged | Newton it | wall (s) | tip z (m) |");
    let _ = writeln!(s, "|---|---|---|---:|---:|---:|");
    for row in &r.robust {
        let conv = match &row.error {
            None => "yes".to_string(),
            Some(e) => format!("no: {}", one_line(e)),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {conv} | {} | {} | {} |",
            row.case,
            row.config.label(),
            row.iterations,
            sci(row.wall),
            if row.tip_z.is_finite() { format!("{:.6e}", row.tip_z) } else { "-".into() }
        );
    }
    s.push('\n');
    super::scheme_study::markdown(&r.schemes.0, r.schemes.1, &mut s);
    super::model_study::markdown(&r.models, &mut s);
    super::contact_study::markdown(&r.contact, &mut s);
    s
}

/// The plot of `docs/tradeoff.png`: log10 error vs reference against log10 wall time, one
/// marker series per backend / Hessian mode, the Pareto front joined and highlighted.
/// Errors below 1e-12 (round-off) are drawn at 1e-12; the reference row (error 0 by
/// definition) is not drawn.
pub fn plot(r: &Report) -> crate::io::raster::Canvas {
    let mut series = Vec::new();
    let mut styles = Vec::new();
    let point = |row: &StaticRow| (row.wall.log10(), row.err_ref.max(1e-12).log10());
    let configs = static_configs();
    let n_kinds = configs.len() / 2;
    for (k, cfg) in configs.iter().enumerate() {
        let pts: Vec<(f64, f64)> = r
            .statics
            .iter()
            .filter(|row| row.error.is_none() && !row.reference && row.config == *cfg)
            .map(point)
            .collect();
        // One legend entry per backend / Hessian mode (the tight series); loose: small markers.
        let loose = cfg.tol == Tolerance::Loose;
        let label = if loose { String::new() } else { cfg.label() };
        series.push(Series { label, points: pts });
        let colour = crate::io::plot::PALETTE[(k % n_kinds) * 2 % 10];
        styles.push(Style { line: false, marker: if loose { 3 } else { 5 }, colour: Some(colour), ..Style::LINE });
    }
    let mut front: Vec<(f64, f64)> = r.statics.iter().filter(|row| row.pareto && !row.reference).map(point).collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Drawn first, so that the front's points show as their own colour in a black frame.
    series.insert(0, Series { label: "Pareto front (black frame)".into(), points: front });
    styles.insert(0, Style { line: true, marker: 8, colour: Some([0, 0, 0]), ..Style::LINE });
    xy_plot_with_legend(
        &series,
        &styles,
        Legend::BottomLeft,
        "Cantilever: error vs wall time (large marker: tight tol.)",
        "log10 wall time (s)",
        "log10 |tip/tip_ref - 1|",
    )
}

/// Write `tradeoff.md` and `tradeoff.png` into `dir` (created if missing); returns the paths.
pub fn write(r: &Report, dir: &Path) -> Result<Vec<PathBuf>, TradeoffError> {
    std::fs::create_dir_all(dir).map_err(|source| TradeoffError::CreateDir { path: dir.to_path_buf(), source })?;
    let md = dir.join("tradeoff.md");
    crate::io::write_atomic(&md, markdown(r).as_bytes())?;
    let png = dir.join("tradeoff.png");
    plot(r).save(&png)?;
    Ok(vec![md, png])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damped_mode_fit_recovers_implicit_euler_on_an_oscillator() {
        // Implicit Euler on x'' = -w^2 x: mu = 1 / (1 - i w dt), |mu| = (1 + w^2 dt^2)^(-1/2),
        // arg mu = atan(w dt); the recurrence is exactly two-term, so the fit is exact.
        for wdt in [0.05f64, 0.5, 2.0] {
            let (mut x, mut v) = (1.0f64, 0.3f64);
            let mut y = vec![x];
            for _ in 0..20 {
                // (x1 - x)/dt = v1, (v1 - v)/dt = -w^2 x1 with w = 1, dt = wdt.
                let x1 = (x + wdt * v) / (1.0 + wdt * wdt);
                v = (x1 - x) / wdt;
                x = x1;
                y.push(x);
            }
            let (r, phase) = damped_mode_fit(&y).unwrap();
            assert!((r - (1.0 + wdt * wdt).powf(-0.5)).abs() < 1e-10, "{wdt}: {r}");
            assert!((phase - wdt.atan()).abs() < 1e-10, "{wdt}: {phase}");
        }
        assert_eq!(damped_mode_fit(&[1.0, 2.0, 3.0]), None);
        // Pure exponential decay is not an oscillation.
        assert_eq!(damped_mode_fit(&[1.0, 0.5, 0.25, 0.125, 0.0625]), None);
    }

    #[test]
    fn pareto_front_keeps_only_undominated_rows() {
        let row = |wall: f64, err: f64| StaticRow {
            rows: 4,
            free_dofs: 1,
            config: Config { backend: Backend::Ad, mode: HessianMode::Exact, tol: Tolerance::Tight },
            wall,
            repeats: 1,
            iterations: 1,
            tip: 1.0,
            ratio_eb: 1.1,
            err_ref: err,
            pareto: false,
            reference: false,
            error: None,
        };
        let mut rows = vec![row(1.0, 1e-2), row(2.0, 1e-3), row(3.0, 1e-2), row(0.5, 1.0), row(2.0, 1e-3)];
        rows[4].error = Some("failed".into());
        mark_pareto(&mut rows);
        assert_eq!(rows.iter().map(|r| r.pareto).collect::<Vec<_>>(), [true, true, false, true, false]);
    }

    #[test]
    fn strip_geometry_clamp_tip_and_fold() {
        let s = CantileverStrip::new(0.1, 0.01, 4).unwrap();
        assert!((s.length / s.cell - (s.length / s.cell).round()).abs() < 1e-9);
        // Clamp: two node layers (x = -cell and x = 0 on the even rows, the odd rows' ends).
        assert!(s.clamped.iter().all(|&i| s.mesh.positions[i].x <= 1e-12));
        assert_eq!(s.tip.len(), 5);
        // The fold is isometric along x: the tip lies `L - at - arc` beyond the arc's end.
        let phi = 160f64.to_radians();
        let f = s.folded(0.05, s.cell, phi);
        let r = s.cell / phi;
        let end = Vector3::new(0.05 + r * phi.sin(), 0.0, r * (1.0 - phi.cos()));
        for &i in &s.tip {
            let p = f.positions[i];
            let d = Vector3::new(p.x - end.x, 0.0, p.z - end.z).norm();
            assert!((d - (0.05 - s.cell)).abs() < 1e-12, "{d}");
            assert!((p.y - s.mesh.positions[i].y).abs() < 1e-15);
        }
        // The clamped part does not move.
        assert!(s.clamped.iter().all(|&i| f.positions[i] == s.mesh.positions[i]));
        assert!(CantileverStrip::new(0.0, 0.01, 4).is_err());
        assert!(CantileverStrip::new(0.1, 0.01, 0).is_err());
    }
}
