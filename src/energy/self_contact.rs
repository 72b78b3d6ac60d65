//! Self-contact: IPC barriers between the sheet's own primitives, a term whose stencil set
//! changes with the state.
//!
//! `E = sum_pt kappa b2(g^2_pt, d_hat^2) + sum_ee e_k kappa b2(g^2_ee, d_hat^2)` over the
//! point-triangle and edge-edge pairs that share no node and whose gap `g = d - offset` (the
//! distance less the offset) is below `d_hat` ([`crate::contact::stencils`]; `b2` the
//! squared-distance log barrier, `e_k` IPC's mollifier of nearly parallel edges). Scene:
//! `{ kind = "self_contact", d_hat = 1e-3, stiffness = 1e8, offset = 1e-4 }`, all optional:
//!
//! - `offset` (m, >= 0): default the thickness `h` (`h/2` per side, as an obstacle's `h/2`:
//!   the sheets' surfaces touch, not their mid-surfaces), 0 without a material; `offset = 0`
//!   is the mid-surface contact of before (issue 22 item 7), bit for bit. Pairs of one layer
//!   of the rest mesh are left out ([`SelfContact::with_offset`]). The broad phase, the
//!   time of impact (ACCD on the gap, [`crate::contact::ccd::additive_toi_to`]), the adaptive
//!   stiffness and `min_gap` all use the gap;
//! - `d_hat` (m, > 0, of the gap): default 0.1 x the mean rest edge length;
//! - `stiffness` `kappa` (J/m^4, > 0): default `E h / f''(d_hat / 2)` with `f(d) =
//!   b2(d^2, d_hat^2)`: the barrier's stiffness at half `d_hat` equals the sheet's in-plane
//!   stiffness `E h` (N/m); required without a material;
//! - `adaptive_stiffness` (default true), `adaptive_gap` (fraction of `d_hat`, default 0.01),
//!   `max_stiffness_factor` (default 100): between solves kappa is doubled while the smallest
//!   pair distance is squeezed below `adaptive_gap d_hat` and does not recover, up to
//!   `max_stiffness_factor` times its start ([`crate::contact::adaptive`]);
//! - `balance_stiffness` (default false: opt-in for self-contact), `min_stiffness_factor`
//!   (default 1e-8): at the first solve with pairs within `d_hat` that the rest of the
//!   incremental potential pushes together, kappa is lowered to IPC's gradient balance
//!   ([`crate::contact::adaptive`]).
//!
//! Starts (issue 22 item 4): the rest mesh is refused at build, and every start state by
//! [`ElasticTerm::check_start`], if two triangles sharing no node intersect (exact
//! predicates, [`crate::contact::intersect`], behind a hash grid: an 80 000-triangle sheet
//! in 0.6 s with h = 0.1 mm) or a pair's gap is <= 0, naming the triangles and their nodes
//! or the pair; the rest mesh also if a gap is below `d_hat` (it would start in contact).
//!
//! Output fields ([`ElasticTerm::output_fields`]): point data `contact_force` (N, minus the
//! term's gradient on each node), cell data `min_gap` (m): the smallest gap over the
//! pairs with a gap below `d_hat` that involve the triangle (a point-triangle pair involves the
//! triangle and every triangle around the point; an edge-edge pair every triangle on either
//! edge), `d_hat` where there is none.
//!
//! The candidate pairs (every pair whose boxes come within `d_hat + 2 m`,
//! [`crate::contact::broad_phase`], and whose distance, less the largest relative motion of
//! their nodes along the path, is below `d_hat + 2 m`) are found along a straight path `q_ref + s dq_ref`,
//! `s` in [0, 1], with a margin `m`, and are valid for every state whose nodes are within `m`
//! of one point of that path (their pairs closer than `d_hat` are all among them, so the
//! energy is exact there). [`ElasticTerm::prepare`] rebuilds them at a state (a path of
//! length 0, margin `d_hat`) only when a state leaves that region; [`ElasticTerm::step_limit`]
//! rebuilds them along the update `dq` with *swept* boxes (each primitive's box over `q` and
//! `q + dq`), so the line search along the update uses one list, and a long update of the
//! whole sheet (a falling sheet moving centimetres per iteration) adds only the pairs that
//! its motion brings together, not every pair within the update's length. The step limit is
//! the smallest conservative time of impact over the candidates ([`crate::contact::ccd`]):
//! no update passes a primitive through another. The stencil list changes only when the
//! candidate set does ([`ElasticTerm::pattern_version`]).
//!
//! The swept boxes follow the update less its common translation (pair distances do not
//! change under one, so a sheet falling metres in one update sweeps nothing over its
//! neighbours). An update whose relative motion exceeds [`SWEEP_LIMIT`] sheet sizes, or
//! whose swept boxes give more than [`MAX_PAIRS_PER_PRIMITIVE`] pairs per node and edge, is
//! shortened first (the step limit is then at most that fraction): the broad phase's memory
//! is bounded whatever the update (issue 21: an unsupported strip's 1e9 m update had put
//! every primitive in one grid cell, n^2 pairs, gigabytes).
//!
//! Measured (`cargo bench --bench contact`, 10 082 triangles draped over a sphere): ball
//! margins of the update's largest motion made a Newton iteration 75x slower than without
//! self-contact (hundreds of thousands of pairs in the pattern); swept boxes fixed it (numbers
//! in README).
//!
//! This file and one line in [`super::Registry::builtin`] are the term; the house gained
//! [`ElasticTerm::prepare`] / [`ElasticTerm::pattern_version`] (the assembler rebuilds its
//! maps when the list changes) and by-value [`super::StencilNodes`] for it.

use super::registry::{TermContext, TermKind};
use super::{Backend, Derivs, ElasticTerm, EnergyError, Field, HessianMode, Projection, StencilNodes, StencilVisitor};
use crate::contact::adaptive::{AdaptiveSettings, AdaptiveStiffness};
use crate::contact::barrier::{barrier_curvature, barrier_slope};
use crate::contact::broad_phase::{Aabb, candidates_bounded, max_motion};
use crate::contact::ccd::{PairKind, RESCALE, additive_toi_to};
use crate::contact::distance::{mollifier_threshold, point_triangle_squared, segment_segment_squared};
use crate::contact::stencils::{EdgeEdgeBarrier, EdgeEdgeRest, PointTriangleBarrier, PointTriangleRest};
use crate::diff::{self, Stencil};
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::sync::RwLock;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

/// An update is swept by the broad phase over at most this many sheet sizes (bounding-box
/// diagonals) of relative node motion; a longer one is cut first ([`ElasticTerm::step_limit`]).
pub const SWEEP_LIMIT: f64 = 2.0;

/// The swept broad phase's bound on candidate pairs per node and edge of the sheet (with at
/// least [`MIN_MAX_PAIRS`]); past it the update is halved ([`ElasticTerm::step_limit`]).
pub const MAX_PAIRS_PER_PRIMITIVE: usize = 64;

/// The least bound on the swept broad phase's pairs.
pub const MIN_MAX_PAIRS: usize = 100_000;

/// Halvings of an update after which the swept broad phase is run without its bound.
const MAX_SWEEP_HALVINGS: usize = 40;

/// The candidate pairs and the region they are valid in.
#[derive(Default)]
struct Pairs {
    /// The path's start: the positions the candidates were found at (m).
    q_ref: Vec<f64>,
    /// The path's direction (m; empty: a path of length 0).
    dq_ref: Vec<f64>,
    /// Valid for states whose every node is within this distance of one point of the path (m).
    margin: f64,
    /// Point-triangle pairs `[p, t0, t1, t2]`, then edge-edge pairs `[a0, a1, b0, b1]`.
    pt: Vec<[usize; 4]>,
    ee: Vec<[usize; 4]>,
    /// The mollifier threshold of each edge-edge pair (m^4).
    ee_eps: Vec<f64>,
}

/// The closest points (m) of the segments `a` and `b` (Ericson, Real-Time Collision
/// Detection, 5.1.9; a degenerate segment is a point).
fn closest_points(a: [&Vector3<f64>; 2], b: [&Vector3<f64>; 2]) -> (Vector3<f64>, Vector3<f64>) {
    let (d1, d2, r) = (a[1] - a[0], b[1] - b[0], a[0] - b[0]);
    let (aa, ee, f) = (d1.dot(&d1), d2.dot(&d2), d2.dot(&r));
    let (s, t) = if aa <= f64::MIN_POSITIVE && ee <= f64::MIN_POSITIVE {
        (0.0, 0.0)
    } else if aa <= f64::MIN_POSITIVE {
        (0.0, (f / ee).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if ee <= f64::MIN_POSITIVE {
            ((-c / aa).clamp(0.0, 1.0), 0.0)
        } else {
            let bb = d1.dot(&d2);
            let den = aa * ee - bb * bb;
            let mut s = if den > 0.0 { ((bb * f - c * ee) / den).clamp(0.0, 1.0) } else { 0.0 };
            let mut t = (bb * s + f) / ee;
            if t < 0.0 {
                t = 0.0;
                s = (-c / aa).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((bb - c) / aa).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    (a[0] + d1 * s, b[0] + d2 * t)
}

/// The self-contact term of a sheet.
pub struct SelfContact {
    name: String,
    backend: Backend,
    hessian_mode: HessianMode,
    /// `d_hat` (m).
    d_hat: f64,
    /// Subtracted from the pair distances (m): the gap is `d - offset`.
    offset: f64,
    /// `kappa_0` (J/m^4): the stiffness before adaptation.
    stiffness: f64,
    /// The adaptive factor on `kappa_0`.
    adaptive: AdaptiveStiffness,
    /// Rest positions (m), for the mollifier thresholds.
    rest: Vec<f64>,
    nodes: Vec<usize>,
    edges: Vec<[usize; 2]>,
    triangles: Vec<[usize; 3]>,
    pairs: RwLock<Pairs>,
    /// The area-weighted normals (m^2) of the rest mesh at its nodes, for
    /// [`SelfContact::same_layer`].
    normals: Vec<Vector3<f64>>,
    version: AtomicU64,
    refreshes: AtomicUsize,
}

const ZERO_G: [f64; 12] = [0.0; 12];
const ZERO_H: [f64; 144] = [0.0; 144];

#[inline]
fn gather(q: &[f64], s: &[usize; 4]) -> SVector<f64, 12> {
    SVector::from_fn(|i, _| q[3 * s[i / 3] + i % 3])
}

#[inline]
fn points(x: &SVector<f64, 12>) -> [Vector3<f64>; 4] {
    [0, 1, 2, 3].map(|k| Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]))
}

impl SelfContact {
    /// The term on a sheet with rest positions `rest` (m, 3 per node), its `edges` and
    /// `triangles`, with `d_hat` (m) and `stiffness` (J/m^4).
    pub fn new(rest: Vec<f64>, edges: Vec<[usize; 2]>, triangles: Vec<[usize; 3]>, d_hat: f64, stiffness: f64) -> Self {
        let mut used = vec![false; rest.len() / 3];
        for t in &triangles {
            for &v in t {
                used[v] = true;
            }
        }
        let nodes = (0..used.len()).filter(|&i| used[i]).collect();
        let s = Self {
            name: "self_contact".into(),
            backend: Backend::Ad,
            hessian_mode: HessianMode::Exact,
            d_hat,
            offset: 0.0,
            stiffness,
            adaptive: AdaptiveStiffness::default(),
            nodes,
            edges,
            triangles,
            pairs: RwLock::new(Pairs::default()),
            normals: Vec::new(),
            version: AtomicU64::new(0),
            refreshes: AtomicUsize::new(0),
            rest,
        };
        let q = s.rest.clone();
        s.refresh(&q, None, s.d_hat, usize::MAX);
        s
    }

    /// `d_hat` (m).
    pub fn d_hat(&self) -> f64 {
        self.d_hat
    }

    /// The gap of a pair is its distance less `offset` (m, finite, >= 0; default 0 here, the
    /// scene kind's default is the thickness): the barrier acts on the gap, the candidates
    /// reach `d_hat + offset`.
    ///
    /// With `offset > 0`, pairs of one layer of the rest mesh are left out
    /// ([`SelfContact::same_layer`]): on a mesh finer than the thickness (edges below about
    /// 1.7 h) a flat sheet's own non-adjacent primitives are closer than the offset; a
    /// barrier on them would push the sheet apart within itself and a gap <= 0 would refuse
    /// every such mesh. With `offset = 0` nothing is left out (the behaviour before offsets,
    /// bit for bit). The candidates are searched again at the rest positions.
    pub fn with_offset(mut self, offset: f64) -> Self {
        self.offset = offset;
        let r = &self.rest;
        let x = |i: usize| Vector3::new(r[3 * i], r[3 * i + 1], r[3 * i + 2]);
        let mut normals = vec![Vector3::zeros(); r.len() / 3];
        for t in &self.triangles {
            let n = (x(t[1]) - x(t[0])).cross(&(x(t[2]) - x(t[0])));
            t.iter().for_each(|&v| normals[v] += n);
        }
        self.normals = normals;
        let q = self.rest.clone();
        self.refresh(&q, None, self.d_hat, usize::MAX);
        self
    }

    /// True if the pair `s` (point-triangle if `pt`, else edge-edge) lies in one layer of the
    /// rest mesh, and is never a candidate: with `offset > 0`, closer than `2 (d_hat +
    /// offset)` (twice the barrier's reach) at rest, along a direction within 45 degrees of
    /// the sheet there (the closest points' direction `u` has `|n . u| < cos 45` for the
    /// triangle's normal, for an edge-edge pair for the rest normals of both edges). Two
    /// layers of a folded or stacked rest mesh face each other along their normals and are
    /// kept (their rest gap <= 0 is refused); a sheet's own neighbours in its flat or gently
    /// curved rest state lie along it. They can meet only through a fold of radius about
    /// `d_hat + offset`, which the bending energy resists. A mesh coarser than `3 (d_hat +
    /// offset)` (its non-adjacent primitives all farther apart at rest) leaves nothing out.
    fn same_layer(&self, pt: bool, s: &[usize; 4]) -> bool {
        if self.offset == 0.0 || self.normals.is_empty() {
            return false;
        }
        let x = points(&gather(&self.rest, s));
        let reach = 2.0 * (self.d_hat + self.offset);
        let cos = std::f64::consts::FRAC_1_SQRT_2;
        if pt {
            let d = point_triangle_squared(&x[0], [&x[1], &x[2], &x[3]]).sqrt();
            let n = (x[2] - x[1]).cross(&(x[3] - x[1]));
            // The closest point lies in the triangle's plane: n . u = n . (p - t0) / d.
            d > 0.0 && d < reach && n.dot(&(x[0] - x[1])).abs() < cos * d * n.norm()
        } else {
            let (ca, cb) = closest_points([&x[0], &x[1]], [&x[2], &x[3]]);
            let u = ca - cb;
            let d = u.norm();
            let along = |a: usize, b: usize| {
                let n = self.normals[s[a]] + self.normals[s[b]];
                n.dot(&u).abs() < cos * d * n.norm()
            };
            d > 0.0 && d < reach && along(0, 1) && along(2, 3)
        }
    }

    /// The offset (m) subtracted from the pair distances ([`SelfContact::with_offset`]).
    pub fn offset(&self) -> f64 {
        self.offset
    }

    #[inline]
    fn pt_rest(&self) -> PointTriangleRest {
        PointTriangleRest { stiffness: self.stiffness(), s_hat: self.d_hat * self.d_hat, offset: self.offset }
    }

    #[inline]
    fn ee_rest(&self, eps_x: f64) -> EdgeEdgeRest {
        EdgeEdgeRest { stiffness: self.stiffness(), s_hat: self.d_hat * self.d_hat, offset: self.offset, eps_x }
    }

    /// The squared distance (m^2) below which a pair's barrier is active: `(d_hat +
    /// offset)^2` (`d_hat^2` exactly for offset 0).
    #[inline]
    fn s_reach(&self) -> f64 {
        if self.offset == 0.0 { self.d_hat * self.d_hat } else { (self.d_hat + self.offset).powi(2) }
    }

    /// The barrier stiffness `kappa` (J/m^4) in use: `kappa_0` times the adaptive factor.
    #[inline]
    pub fn stiffness(&self) -> f64 {
        self.stiffness * self.adaptive.factor()
    }

    /// Adapt the stiffness under `settings` ([`crate::contact::adaptive`]; the default is on).
    pub fn with_adaptive(mut self, settings: AdaptiveSettings) -> Self {
        self.adaptive = AdaptiveStiffness::new(settings);
        self
    }

    /// The adaptive factor `kappa / kappa_0`.
    pub fn adaptive(&self) -> &AdaptiveStiffness {
        &self.adaptive
    }

    /// The distance (m) of candidate pair `k` at `q`.
    fn pair_distance(p: &Pairs, q: &[f64], k: usize) -> f64 {
        let v = points(&gather(q, &Self::nodes_of(p, k)));
        let s = if k < p.pt.len() {
            point_triangle_squared(&v[0], [&v[1], &v[2], &v[3]])
        } else {
            segment_segment_squared([&v[0], &v[1]], [&v[2], &v[3]])
        };
        s.sqrt()
    }

    /// The smallest distance (m) over the candidate pairs at `q` (`+inf` if none), after
    /// [`ElasticTerm::prepare`]: every pair closer than `d_hat + offset` is among them.
    pub fn min_distance(&self, q: &[f64]) -> f64 {
        self.prepare(q);
        let p = self.read();
        (0..p.pt.len() + p.ee.len()).map(|k| Self::pair_distance(&p, q, k)).fold(f64::INFINITY, f64::min)
    }

    /// The smallest gap (m: distance less the offset) over the candidate pairs at `q`
    /// (`+inf` if none): what the barrier and the adaptive stiffness see.
    pub fn min_gap(&self, q: &[f64]) -> f64 {
        self.min_distance(q) - self.offset
    }

    /// How often the candidate pairs were searched (broad-phase runs) and how often the
    /// stencil list changed since the term was built.
    pub fn refresh_counts(&self) -> (usize, u64) {
        (self.refreshes.load(Ordering::Relaxed), self.version.load(Ordering::Relaxed))
    }

    /// The default stiffness for `d_hat` (m) and a target stiffness `k` (N/m): `k /
    /// f''(d_hat / 2)`, `f(d) = b2(d^2, d_hat^2)` (J/m^4).
    pub fn default_stiffness(d_hat: f64, k: f64) -> f64 {
        let d = 0.5 * d_hat;
        let (s, s_hat) = (d * d, d_hat * d_hat);
        k / (4.0 * s * barrier_curvature(s, s_hat) + 2.0 * barrier_slope(s, s_hat))
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, Pairs> {
        self.pairs.read().unwrap_or_else(|e| e.into_inner())
    }

    /// The bound on the swept broad phase's pairs ([`ElasticTerm::step_limit`]):
    /// [`MAX_PAIRS_PER_PRIMITIVE`] per node and edge, at least [`MIN_MAX_PAIRS`].
    fn max_pairs(&self) -> usize {
        (MAX_PAIRS_PER_PRIMITIVE * (self.nodes.len() + self.edges.len())).max(MIN_MAX_PAIRS)
    }

    /// The sheet's size at `q`: the diagonal of its nodes' bounding box (m).
    fn extent(&self, q: &[f64]) -> f64 {
        let mut b = Aabb::EMPTY;
        for &n in &self.nodes {
            b.grow(&q[3 * n..3 * n + 3]);
        }
        let d = (0..3).map(|c| (b.max[c] - b.min[c]).powi(2)).sum::<f64>().sqrt();
        if d.is_finite() { d } else { 0.0 }
    }

    /// `dq` less its common translation (the midpoint of the nodes' motions per axis) and the
    /// largest node motion left (m): pair distances along `q + s dq` are those along `q + s
    /// (dq - c)` for any uniform `c`, so the swept boxes need only the relative motion (a
    /// sheet falling metres in one update sweeps nothing over its neighbours).
    fn centred(&self, dq: &[f64]) -> (Vec<f64>, f64) {
        let mut b = Aabb::EMPTY;
        for &n in &self.nodes {
            b.grow(&dq[3 * n..3 * n + 3]);
        }
        let c: [f64; 3] =
            std::array::from_fn(|k| if self.nodes.is_empty() { 0.0 } else { 0.5 * (b.min[k] + b.max[k]) });
        let out: Vec<f64> = dq.iter().enumerate().map(|(i, d)| d - c[i % 3]).collect();
        let m = crate::solve::max_abs(
            self.nodes.iter().map(|&n| Vector3::new(out[3 * n], out[3 * n + 1], out[3 * n + 2]).norm()),
        );
        (out, m)
    }

    /// Find the candidates along `q + s dq` (at `q` if `dq` is `None`) valid within `margin` of
    /// that path; the list (and the version) changes only if the candidates did. With more
    /// than `max_pairs` broad-phase pairs nothing changes and `false` is returned.
    fn refresh(&self, q: &[f64], dq: Option<&[f64]>, margin: f64, max_pairs: usize) -> bool {
        let centred = dq.map(|dq| self.centred(dq).0);
        let found = candidates_bounded(
            q,
            centred.as_deref(),
            &self.nodes,
            &self.edges,
            &self.triangles,
            self.d_hat + self.offset + 2.0 * margin,
            max_pairs,
        );
        let Ok(mut c) = found else { return false };
        // Narrow phase: keep the pairs that can come within d_hat + offset. Along `q + s dq` a
        // pair's distance falls by at most its largest relative node motion (the primitives
        // move affinely), and within `margin` of the path by at most 2 margin more.
        let reach = self.d_hat + self.offset + 2.0 * margin;
        let relative = |s: &[usize; 4], split: usize| -> f64 {
            let Some(dq) = dq else { return 0.0 };
            let d = |n: usize| Vector3::new(dq[3 * n], dq[3 * n + 1], dq[3 * n + 2]);
            let mut m = 0.0f64;
            for &a in &s[..split] {
                for &b in &s[split..] {
                    m = m.max((d(a) - d(b)).norm());
                }
            }
            m
        };
        c.point_triangle.retain(|s| {
            let x = points(&gather(q, s));
            point_triangle_squared(&x[0], [&x[1], &x[2], &x[3]]).sqrt() - relative(s, 1) < reach
        });
        c.edge_edge.retain(|s| {
            let x = points(&gather(q, s));
            segment_segment_squared([&x[0], &x[1]], [&x[2], &x[3]]).sqrt() - relative(s, 2) < reach
        });
        // Pairs of one layer of the rest mesh are never candidates (with_offset).
        c.point_triangle.retain(|s| !self.same_layer(true, s));
        c.edge_edge.retain(|s| !self.same_layer(false, s));
        self.refreshes.fetch_add(1, Ordering::Relaxed);
        let mut p = self.pairs.write().unwrap_or_else(|e| e.into_inner());
        if c.point_triangle != p.pt || c.edge_edge != p.ee {
            let r = &self.rest;
            let v = |n: usize| Vector3::new(r[3 * n], r[3 * n + 1], r[3 * n + 2]);
            p.ee_eps =
                c.edge_edge.iter().map(|s| mollifier_threshold([&v(s[0]), &v(s[1])], [&v(s[2]), &v(s[3])])).collect();
            p.pt = c.point_triangle;
            p.ee = c.edge_edge;
            self.version.fetch_add(1, Ordering::Relaxed);
        }
        p.q_ref.clear();
        p.q_ref.extend_from_slice(q);
        p.dq_ref.clear();
        p.dq_ref.extend_from_slice(dq.unwrap_or(&[]));
        p.margin = margin;
        true
    }

    /// The largest node distance (m) between `q` and the point `q_ref + s dq_ref` of the
    /// path, `s` in [0, 1] the least-squares projection of `q - q_ref` onto `dq_ref`.
    fn displacement(q: &[f64], q_ref: &[f64], dq_ref: &[f64]) -> f64 {
        let s = if dq_ref.len() == q.len() {
            let (num, den) =
                q.iter().zip(q_ref).zip(dq_ref).fold((0.0, 0.0), |(n, d), ((a, b), c)| (n + (a - b) * c, d + c * c));
            if den > 0.0 { (num / den).clamp(0.0, 1.0) } else { 0.0 }
        } else {
            0.0
        };
        let along = |k: usize| if dq_ref.len() == q.len() { s * dq_ref[k] } else { 0.0 };
        let mut m = 0.0f64;
        for (i, (a, b)) in q.chunks_exact(3).zip(q_ref.chunks_exact(3)).enumerate() {
            let d = (0..3).map(|c| (a[c] - b[c] - along(3 * i + c)).powi(2)).sum::<f64>();
            m = m.max(d);
        }
        m.sqrt()
    }

    fn covered(p: &Pairs, q: &[f64], extra: f64) -> bool {
        p.q_ref.len() == q.len() && Self::displacement(q, &p.q_ref, &p.dq_ref) + extra <= p.margin
    }

    /// Value, gradient and Hessian of stencil `k` (0 if the pair is beyond `d_hat`).
    #[inline]
    fn derivs(&self, p: &Pairs, q: &[f64], k: usize, mode: HessianMode) -> Option<Derivs<12>> {
        let s_reach = self.s_reach();
        if k < p.pt.len() {
            let x = gather(q, &p.pt[k]);
            let v = points(&x);
            if point_triangle_squared(&v[0], [&v[1], &v[2], &v[3]]) >= s_reach {
                return None;
            }
            Some(diff::evaluate(&PointTriangleBarrier, &x, &self.pt_rest(), self.backend, mode))
        } else {
            let j = k - p.pt.len();
            let x = gather(q, &p.ee[j]);
            let v = points(&x);
            if segment_segment_squared([&v[0], &v[1]], [&v[2], &v[3]]) >= s_reach {
                return None;
            }
            Some(diff::evaluate(&EdgeEdgeBarrier, &x, &self.ee_rest(p.ee_eps[j]), self.backend, mode))
        }
    }

    fn value(&self, p: &Pairs, q: &[f64], k: usize) -> f64 {
        if k < p.pt.len() {
            PointTriangleBarrier.energy(&gather(q, &p.pt[k]), &self.pt_rest())
        } else {
            let j = k - p.pt.len();
            EdgeEdgeBarrier.energy(&gather(q, &p.ee[j]), &self.ee_rest(p.ee_eps[j]))
        }
    }

    /// The first reason the sheet at `q` cannot start with this term (issue 22 items 4 and
    /// 7): two triangles that share no node intersect (exact predicates,
    /// [`crate::contact::intersect`], behind a hash-grid broad phase), or a pair's gap
    /// (distance less the offset) is at or below 0 (searched afresh at `q` within the
    /// offset). `where_` prefixes the message ("the rest mesh: ", or nothing).
    fn check_state(&self, q: &[f64], where_: &str) -> Result<(), EnergyError> {
        if let Some((i, j)) = crate::contact::intersect::first_self_intersection(q, &self.triangles) {
            let (a, b) = (self.triangles[i], self.triangles[j]);
            return Err(EnergyError::Inadmissible {
                what: format!("{where_}triangles {i} (nodes {a:?}) and {j} (nodes {b:?}) intersect (they share no node)"),
                advice: "self-contact keeps the sheet from crossing itself but never undoes a crossing: start from positions without crossings (untangle or move apart the triangles named)".into(),
            });
        }
        let c = candidates_bounded(q, None, &self.nodes, &self.edges, &self.triangles, self.offset, usize::MAX)
            .unwrap_or_default();
        let pairs = c.point_triangle.iter().map(|s| (true, s)).chain(c.edge_edge.iter().map(|s| (false, s)));
        for (pt, s) in pairs {
            if self.same_layer(pt, s) {
                continue;
            }
            let x = points(&gather(q, s));
            let d = if pt {
                point_triangle_squared(&x[0], [&x[1], &x[2], &x[3]])
            } else {
                segment_segment_squared([&x[0], &x[1]], [&x[2], &x[3]])
            }
            .sqrt();
            let gap = d - self.offset;
            if gap.is_nan() || gap <= 0.0 {
                let pair = if pt {
                    format!("node {} and triangle (nodes {:?})", s[0], [s[1], s[2], s[3]])
                } else {
                    format!("edges ({}, {}) and ({}, {})", s[0], s[1], s[2], s[3])
                };
                return Err(EnergyError::Inadmissible {
                    what: format!(
                        "{where_}{pair} are {d:e} m apart, not more than the offset {:e} m (gap {gap:e} m <= 0: the sheets' surfaces overlap)",
                        self.offset
                    ),
                    advice: "lower the term's offset (m; default the thickness: h/2 per side) or material.thickness, or move the sheets apart".into(),
                });
            }
        }
        Ok(())
    }

    fn nodes_of(p: &Pairs, k: usize) -> [usize; 4] {
        if k < p.pt.len() { p.pt[k] } else { p.ee[k - p.pt.len()] }
    }
}

impl ElasticTerm for SelfContact {
    super::term_settings!(ad_only);
    fn len(&self) -> usize {
        let p = self.read();
        p.pt.len() + p.ee.len()
    }
    fn nodes_per_stencil(&self) -> usize {
        4
    }
    fn stencil_nodes(&self, k: usize) -> StencilNodes {
        StencilNodes::new(&Self::nodes_of(&self.read(), k))
    }
    fn pattern_version(&self) -> u64 {
        self.version.load(Ordering::Relaxed)
    }
    fn prepare(&self, q: &[f64]) {
        if Self::covered(&self.read(), q, 0.0) {
            return;
        }
        self.refresh(q, None, self.d_hat, usize::MAX);
    }
    fn stencil_energy(&self, q: &[f64], k: usize) -> f64 {
        self.value(&self.read(), q, k)
    }
    fn energy(&self, q: &[f64]) -> f64 {
        self.prepare(q);
        let p = self.read();
        (0..p.pt.len() + p.ee.len()).map(|k| self.value(&p, q, k)).sum()
    }
    fn add_gradient(&self, q: &[f64], grad: &mut [f64]) -> Result<f64, usize> {
        self.prepare(q);
        let p = self.read();
        let s_reach = self.s_reach();
        let mut total = 0.0;
        for k in 0..p.pt.len() + p.ee.len() {
            let nodes = Self::nodes_of(&p, k);
            // A pair beyond the barrier's reach has energy and gradient 0: skip its AD.
            let v = points(&gather(q, &nodes));
            let s2 = if k < p.pt.len() {
                point_triangle_squared(&v[0], [&v[1], &v[2], &v[3]])
            } else {
                segment_segment_squared([&v[0], &v[1]], [&v[2], &v[3]])
            };
            if s2 >= s_reach {
                continue;
            }
            let (e, g) = if k < p.pt.len() {
                diff::gradient(&PointTriangleBarrier, &gather(q, &nodes), &self.pt_rest(), self.backend)
            } else {
                let rest = self.ee_rest(p.ee_eps[k - p.pt.len()]);
                diff::gradient(&EdgeEdgeBarrier, &gather(q, &nodes), &rest, self.backend)
            };
            if !(e.is_finite() && g.iter().all(|v| v.is_finite())) {
                return Err(k);
            }
            total += e;
            for i in 0..12 {
                grad[3 * nodes[i / 3] + i % 3] += g[i];
            }
        }
        Ok(total)
    }
    fn visit_derivatives(
        &self,
        q: &[f64],
        stencils: Range<usize>,
        projection: Projection,
        visit: &mut StencilVisitor<'_>,
    ) -> Result<(), usize> {
        let mode = projection.mode_for(self.hessian_mode);
        let p = self.read();
        for k in stencils {
            match self.derivs(&p, q, k, mode) {
                None => visit(k, 0.0, &ZERO_G, &ZERO_H),
                Some(d) => {
                    let finite = d.value.is_finite()
                        && d.grad.iter().all(|v| v.is_finite())
                        && d.hess.iter().all(|v| v.is_finite());
                    if !finite {
                        return Err(k);
                    }
                    visit(k, d.value, d.grad.as_slice(), d.hess.as_slice());
                }
            }
        }
        Ok(())
    }
    fn begin_solve(&self, q: &[f64]) -> bool {
        self.adaptive.begin_solve(self.min_gap(q), self.d_hat)
    }
    fn adaptive_stiffness(&self) -> Option<&AdaptiveStiffness> {
        Some(&self.adaptive)
    }
    /// The barriers' gradient at `q` while the stiffness is to be balanced
    /// ([`crate::contact::adaptive`]).
    fn balance_gradient(&self, q: &[f64], grad: &mut [f64]) -> bool {
        crate::contact::adaptive::barrier_gradient_for_balance(&self.adaptive, grad, |g| {
            self.add_gradient(q, g).is_ok()
        })
    }
    /// No two triangles sharing no node intersect, every gap > 0 ([`SelfContact::check_state`]).
    fn check_start(&self, q: &[f64], _t: f64) -> Result<(), EnergyError> {
        self.check_state(&q[..self.rest.len()], "")
    }
    /// `contact_force` and `min_gap` (module docs).
    fn output_fields(&self, q: &[f64], triangles: &[[usize; 3]]) -> Vec<Field> {
        let mut g = vec![0.0; q.len()];
        let np = self.rest.len(); // node coordinates only: other DOF groups are not positions
        let force = match self.add_gradient(q, &mut g) {
            Ok(_) => g[..np].iter().map(|v| -v).collect(),
            Err(_) => vec![0.0; np],
        };
        let mut node_tris: Vec<Vec<usize>> = vec![Vec::new(); np / 3];
        for (t, tri) in triangles.iter().enumerate() {
            for &v in tri {
                if let Some(l) = node_tris.get_mut(v) {
                    l.push(t);
                }
            }
        }
        let has = |t: usize, nodes: &[usize]| nodes.iter().all(|v| triangles[t].contains(v));
        let mut gap = vec![self.d_hat; triangles.len()];
        let p = self.read();
        for k in 0..p.pt.len() + p.ee.len() {
            let d = Self::pair_distance(&p, q, k) - self.offset;
            if d.is_nan() || d >= self.d_hat {
                continue;
            }
            let s = Self::nodes_of(&p, k);
            let mut touch = |t: usize| gap[t] = gap[t].min(d);
            let empty = Vec::new();
            let around = |v: usize| node_tris.get(v).unwrap_or(&empty);
            if k < p.pt.len() {
                around(s[0]).iter().for_each(|&t| touch(t));
                around(s[1]).iter().filter(|&&t| has(t, &s[1..4])).for_each(|&t| touch(t));
            } else {
                around(s[0]).iter().filter(|&&t| has(t, &s[0..2])).for_each(|&t| touch(t));
                around(s[2]).iter().filter(|&&t| has(t, &s[2..4])).for_each(|&t| touch(t));
            }
        }
        vec![Field::nodal_force("contact_force", force), Field::min_gap(gap)]
    }
    fn limits_steps(&self) -> bool {
        true
    }
    /// The smallest conservative time of impact (ACCD) of the candidate pairs along `dq`;
    /// the candidates are first refreshed (swept boxes) to cover the update. An update whose
    /// relative motion exceeds [`SWEEP_LIMIT`] sheet sizes, or whose swept boxes give more
    /// than [`SelfContact::max_pairs`] pairs, is first cut (halved until they do not): the
    /// fraction returned is then at most the cut, and the broad phase's memory stays bounded
    /// whatever the update. A non-finite update gives NaN (not a fraction: Newton fails).
    fn step_limit(&self, q: &[f64], dq: &[f64]) -> f64 {
        let m = max_motion(dq);
        if !m.is_finite() {
            return f64::NAN;
        }
        let mut cut = 1.0f64;
        let mut path = Vec::new();
        if !Self::covered(&self.read(), q, m) {
            let (_, relative) = self.centred(dq);
            let size = self.extent(q).max(self.d_hat);
            if relative > SWEEP_LIMIT * size {
                cut = SWEEP_LIMIT * size / relative;
            }
            for halvings in 0.. {
                // Past MAX_SWEEP_HALVINGS the path is as short as the pairs at q alone allow.
                let max_pairs = if halvings < MAX_SWEEP_HALVINGS { self.max_pairs() } else { usize::MAX };
                let motion: &[f64] = if cut < 1.0 {
                    path.clear();
                    path.extend(dq.iter().map(|d| cut * d));
                    &path
                } else {
                    dq
                };
                if self.refresh(q, Some(motion), self.d_hat, max_pairs) {
                    break;
                }
                cut *= 0.5;
            }
        }
        let p = self.read();
        let mut t = 1.0f64;
        let pairs =
            p.pt.iter().map(|s| (PairKind::PointTriangle, s)).chain(p.ee.iter().map(|s| (PairKind::EdgeEdge, s)));
        for (kind, s) in pairs {
            let x = points(&gather(q, s));
            let dx = points(&gather(dq, s)).map(|d| cut * d);
            // ACCD on the gap: it keeps RESCALE of the starting gap (additive_toi for offset 0).
            let gap0 = match kind {
                PairKind::PointTriangle => point_triangle_squared(&x[0], [&x[1], &x[2], &x[3]]),
                PairKind::EdgeEdge => segment_segment_squared([&x[0], &x[1]], [&x[2], &x[3]]),
            }
            .sqrt()
                - self.offset;
            t = t.min(additive_toi_to(kind, &x, &dx, t, self.offset, RESCALE * gap0));
        }
        (cut * t).max(f64::MIN_POSITIVE)
    }
}

/// `{ kind = "self_contact", d_hat = .., stiffness = .. }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelfContactParams {
    /// Barrier distance `d_hat` (m), > 0; default 0.1 x the mean rest edge length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_hat: Option<f64>,
    /// Barrier stiffness `kappa` (J/m^4), > 0; default from the material (module docs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<f64>,
    /// Subtracted from every pair distance (m), >= 0: the barrier acts on the gap `d -
    /// offset`; default the thickness `h` (`h/2` per side: the sheets' surfaces, not their
    /// mid-surfaces, touch), 0 without a material.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
    /// Raise kappa between solves when a pair is squeezed ([`crate::contact::adaptive`]);
    /// default true.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive_stiffness: Option<bool>,
    /// The adaptive threshold as a fraction of `d_hat` (1), in (0, 1); default 0.01.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive_gap: Option<f64>,
    /// The bound on kappa over its start value (1), >= 1; default 100.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_stiffness_factor: Option<f64>,
    /// IPC's gradient balance of kappa at the first solve with pairs within `d_hat`
    /// ([`crate::contact::adaptive`]); default false (opt-in for self-contact).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub balance_stiffness: Option<bool>,
    /// The balance's lower bound on kappa over the default's (1), in (0, 1]; default 1e-8.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_stiffness_factor: Option<f64>,
}

impl TermKind for SelfContact {
    const KIND: &'static str = "self_contact";
    const SUMMARY: &'static str = "self-contact IPC barriers (point-triangle, edge-edge) of the gap d - offset within d_hat (m, default 0.1 x mean edge); offset (m, default the thickness h: h/2 per side); stiffness (J/m^4, default from E h); adaptive_stiffness, adaptive_gap (of d_hat), max_stiffness_factor, balance_stiffness, min_stiffness_factor";
    type Params = SelfContactParams;

    fn build(p: &SelfContactParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        let bad = |what: &str, value: f64| EnergyError::InvalidParameter {
            what: what.into(),
            value,
            expected: "a finite value > 0".into(),
        };
        let edges = ctx.topology.edges.clone();
        let rest = ctx.mesh.dofs();
        let mean_edge = if edges.is_empty() {
            0.0
        } else {
            let len = |e: &[usize; 2]| (ctx.mesh.positions[e[0]] - ctx.mesh.positions[e[1]]).norm();
            edges.iter().map(len).sum::<f64>() / edges.len() as f64
        };
        let d_hat = p.d_hat.unwrap_or(0.1 * mean_edge);
        if !(d_hat.is_finite() && d_hat > 0.0) {
            return Err(bad("d_hat (m)", d_hat));
        }
        let stiffness = match p.stiffness {
            Some(k) => k,
            None => {
                let m = ctx.material()?;
                SelfContact::default_stiffness(d_hat, m.youngs_modulus * m.thickness)
            }
        };
        if !(stiffness.is_finite() && stiffness > 0.0) {
            return Err(bad("stiffness (J/m^4)", stiffness));
        }
        let offset = p.offset.unwrap_or(ctx.material.map(|m| m.thickness).unwrap_or(0.0));
        if !(offset.is_finite() && offset >= 0.0) {
            return Err(EnergyError::InvalidParameter {
                what: "offset (m)".into(),
                value: offset,
                expected: "a finite value >= 0".into(),
            });
        }
        let adaptive = AdaptiveSettings::from_keys(p.adaptive_stiffness, p.adaptive_gap, p.max_stiffness_factor)?
            .with_balance(Some(p.balance_stiffness.unwrap_or(false)), p.min_stiffness_factor, p.stiffness.is_some())?;
        let term = SelfContact::new(rest, edges, ctx.mesh.triangles.clone(), d_hat, stiffness)
            .with_offset(offset)
            .with_adaptive(adaptive);
        // The rest state must be free of crossings and of overlapping surfaces (a gap <= 0,
        // an infinite energy), and free of contact: a pair with a gap below d_hat there would
        // start with a contact force.
        let q = ctx.mesh.dofs();
        term.check_state(&q, "the rest mesh: ")?;
        let pairs = term.read();
        for k in 0..pairs.pt.len() + pairs.ee.len() {
            if term.value(&pairs, &q, k) != 0.0 {
                let nodes = SelfContact::nodes_of(&pairs, k);
                let gap = SelfContact::pair_distance(&pairs, &q, k) - offset;
                return Err(EnergyError::InvalidParameter {
                    what: format!(
                        "d_hat (m): the rest mesh has nodes {nodes:?} at a gap of {gap:e} m (distance less the offset {offset:e} m), closer than d_hat; d_hat"
                    ),
                    value: d_hat,
                    expected: "a d_hat below every non-adjacent primitive gap of the rest mesh".into(),
                });
            }
        }
        drop(pairs);
        Ok(Box::new(term))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assembly::Assembler;
    use crate::mesh::TriMesh;

    /// Two parallel unit-ish squares (2 triangles each) at height gap `h`.
    fn two_squares(h: f64) -> TriMesh {
        let a = 0.01;
        let mut p = Vec::new();
        for z in [0.0, h] {
            p.extend([
                Vector3::new(0.0, 0.0, z),
                Vector3::new(a, 0.0, z),
                Vector3::new(a, a, z),
                Vector3::new(0.0, a, z),
            ]);
        }
        TriMesh::new(p, vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]).unwrap()
    }

    fn term(mesh: &TriMesh, d_hat: f64) -> SelfContact {
        let topo = crate::mesh::Topology::new(mesh).unwrap();
        SelfContact::new(mesh.dofs(), topo.edges.clone(), mesh.triangles.clone(), d_hat, 1e6)
    }

    /// Issue 21 item 6: an absurd update (1e9 m per node, every node a different way) is cut
    /// before its boxes are swept: the step limit is at most SWEEP_LIMIT sheet sizes over the
    /// relative motion, and the candidate list stays within the bound (before, every pair of
    /// the sheet: n^2). A rigid translation of 1e3 m (a sheet falling far in one update) sweeps
    /// nothing over a neighbour (the common motion is taken out): fraction 1, no new pair.
    #[test]
    fn a_huge_update_is_cut_before_the_sweep_and_a_translation_is_not() {
        let mesh =
            crate::mesh::generate::rectangle(21, 21, 0.1, 0.1, crate::mesh::generate::Diagonal::Alternating).unwrap();
        let t = term(&mesh, 1e-3);
        let q = mesh.dofs();
        let at_rest = {
            let p = t.read();
            p.pt.len() + p.ee.len()
        };
        let dq: Vec<f64> = (0..q.len()).map(|i| 1e9 * ((i as f64) * 0.731).sin()).collect();
        let relative = t.centred(&dq).1;
        let size = t.extent(&q);
        let s = t.step_limit(&q, &dq);
        let pairs = {
            let p = t.read();
            p.pt.len() + p.ee.len()
        };
        assert!(s > 0.0 && s <= SWEEP_LIMIT * size / relative, "fraction {s}, bound {}", SWEEP_LIMIT * size / relative);
        assert!(pairs <= t.max_pairs(), "{pairs} pairs, bound {}", t.max_pairs());
        let translation: Vec<f64> = (0..q.len()).map(|i| [1e3, -2e3, 5e2][i % 3]).collect();
        let t2 = term(&mesh, 1e-3);
        assert_eq!(t2.step_limit(&q, &translation), 1.0);
        let p = t2.read();
        assert_eq!(p.pt.len() + p.ee.len(), at_rest, "a rigid translation brought new pairs");
        // A NaN in the update is not a fraction: Newton's check fails at once (no ACCD loop).
        let mut nan = translation.clone();
        nan[7] = f64::NAN;
        assert!(t2.step_limit(&q, &nan).is_nan());
    }

    /// Two squares 2 cm apart with d_hat = 1 mm: no active pair; moved to 0.5 mm apart the
    /// energy is the sum over the 8 point-triangle pairs of the point-plane barrier
    /// (each corner above or below the other square's 2 triangles: the corner lies on both,
    /// so 2 pairs per corner at distance h) plus the edge-edge pairs; the gradient matches
    /// central differences of the energy, and the assembler's pattern grew once.
    #[test]
    fn energy_and_gradient_of_two_approaching_squares() {
        let mesh = two_squares(0.02);
        let t = term(&mesh, 1e-3);
        let terms: Vec<Box<dyn ElasticTerm>> = vec![Box::new(t)];
        let mut q = mesh.dofs();
        assert_eq!(terms[0].energy(&q), 0.0);
        let free = vec![true; q.len()];
        let mut asm = Assembler::new(&terms, q.len(), &free);
        let nnz0 = asm.nnz();
        for i in 12..24 {
            if i % 3 == 2 {
                q[i] = 5e-4;
            }
        }
        let mut g = vec![0.0; q.len()];
        let e = asm.assemble(&terms, &q, &mut g).unwrap();
        assert!(e > 0.0 && e.is_finite());
        assert_eq!(asm.pattern_updates().1, 1, "{:?}", asm.pattern_updates());
        assert!(asm.nnz() > nnz0);
        // Central differences of the energy.
        for i in [2, 5, 14, 20, 0, 13] {
            let h = 1e-9;
            let (mut a, mut b) = (q.clone(), q.clone());
            a[i] += h;
            b[i] -= h;
            let fd = (terms[0].energy(&a) - terms[0].energy(&b)) / (2.0 * h);
            assert!(
                (fd - g[i]).abs() < 1e-5 * g.iter().fold(0.0f64, |m, v| m.max(v.abs())),
                "DOF {i}: {fd} vs {}",
                g[i]
            );
        }
        // The forces push the squares apart and balance (a sum of internal forces).
        let fz_top: f64 = (4..8).map(|n| -g[3 * n + 2]).sum();
        let fz_all: f64 = (0..8).map(|n| -g[3 * n + 2]).sum();
        assert!(fz_top > 0.0 && fz_all.abs() < 1e-9 * fz_top, "{fz_top} {fz_all}");
    }

    /// Regression (a 10 082-triangle drape took 3.3 s per Newton iteration): a long update
    /// that moves a whole sheet together adds no pairs. A 20 x 20 sheet (1 cm cells, d_hat
    /// 1 mm) translated by 5 cm in one update: with the update's length as a ball margin
    /// every pair within 10 cm would have become a stencil; swept boxes and the relative-motion
    /// bound keep none (no two non-adjacent primitives come within d_hat), and the step is
    /// not limited.
    #[test]
    fn a_sheet_moving_as_a_whole_gets_no_pairs() {
        let mesh =
            crate::mesh::generate::rectangle(20, 20, 0.19, 0.19, crate::mesh::generate::Diagonal::Alternating).unwrap();
        let t = term(&mesh, 1e-3);
        let q = mesh.dofs();
        let dq: Vec<f64> = (0..q.len()).map(|i| if i % 3 == 2 { -0.05 } else { 0.02 }).collect();
        assert_eq!(t.step_limit(&q, &dq), 1.0);
        assert_eq!(t.len(), 0);
        let moved: Vec<f64> = q.iter().zip(&dq).map(|(a, b)| a + 0.5 * b).collect();
        t.prepare(&moved);
        assert_eq!(t.refresh_counts().0, 2, "the half-way state is on the covered path: no new search");
    }

    /// A pair list that changes within the pattern rebuilds only the changed term's scatter
    /// maps (the pattern and the other terms' maps stay): the assembly equals a fresh
    /// assembler's at the new list, bit for bit.
    #[test]
    fn a_changed_list_within_the_pattern_keeps_the_pattern() {
        let mesh = two_squares(0.02);
        let model = crate::model::Model::builder(mesh.clone(), crate::model::Material::new(1e6, 1e-4))
            .term(crate::energy::TermSpec::new("self_contact"))
            .term(crate::energy::TermSpec::new("stretch"))
            .build()
            .unwrap();
        let terms = model.terms();
        let mut q = mesh.dofs();
        let free = vec![true; q.len()];
        let mut asm = Assembler::new(terms, q.len(), &free);
        let mut g = vec![0.0; q.len()];
        for n in 4..8 {
            q[3 * n + 2] = 5e-4;
        }
        asm.assemble(terms, &q, &mut g).unwrap();
        assert_eq!(asm.pattern_updates(), (1, 1));
        // Apart and back: the list empties (maps rebuilt within the pattern), then refills.
        for (z, updates) in [(0.02, (2, 1)), (4e-4, (3, 1))] {
            for n in 4..8 {
                q[3 * n + 2] = z;
            }
            asm.assemble(terms, &q, &mut g).unwrap();
            assert_eq!(asm.pattern_updates(), updates);
        }
        let mut fresh = Assembler::new(terms, q.len(), &free);
        let mut g2 = vec![0.0; q.len()];
        let e2 = fresh.assemble(terms, &q, &mut g2).unwrap();
        let e = asm.assemble(terms, &q, &mut g).unwrap();
        assert_eq!(e, e2);
        assert_eq!(g, g2);
        // The same matrix on the (larger) union pattern: compare as dense.
        let dense = |a: &Assembler| {
            let h = a.hessian();
            let mut d = vec![0.0; q.len() * q.len()];
            let (cp, ri, v) = (h.symbolic().col_ptr(), h.symbolic().row_idx(), h.val());
            for c in 0..q.len() {
                for k in cp[c]..cp[c + 1] {
                    d[ri[k] * q.len() + c] = v[k];
                }
            }
            d
        };
        assert_eq!(dense(&asm), dense(&fresh));
    }

    /// The step limit stops the upper square, falling by 1 cm onto the lower one from 2 mm,
    /// with at least 10 % of the gap left (ACCD's separation), and does not limit a motion
    /// away.
    #[test]
    fn the_step_limit_stops_a_falling_square_short_of_the_other() {
        let mesh = two_squares(2e-3);
        let t = term(&mesh, 1e-3);
        let q = mesh.dofs();
        let mut dq = vec![0.0; q.len()];
        for n in 4..8 {
            dq[3 * n + 2] = -1e-2;
        }
        let s = t.step_limit(&q, &dq);
        let gap = 2e-3 - 1e-2 * s;
        assert!((2e-4 - 1e-15..4e-4).contains(&gap), "limit {s}, gap {gap}");
        let up: Vec<f64> = dq.iter().map(|d| -d).collect();
        assert_eq!(t.step_limit(&q, &up), 1.0);
    }

    /// Issue 22 item 7: with an offset o the barrier acts on the gap d - o. Two squares
    /// 1.5 mm apart with o = 1 mm have the energy and forces of the same squares 0.5 mm apart
    /// without an offset (to round-off: the pairs' distances differ by o exactly in z); at
    /// 1 mm apart (gap 0) the energy is infinite. The step limit for the upper square falling
    /// by 1 cm from 3 mm keeps a gap of at least 10 % of the starting gap 2 mm (ACCD's
    /// separation, on the gap): the squares stay at least o + 0.2 mm apart.
    #[test]
    fn the_offset_shifts_the_barrier_and_the_step_limit() {
        let o = 1e-3;
        let (near, far) = (two_squares(5e-4), two_squares(1.5e-3));
        let plain = term(&near, 1e-3);
        let shifted = term(&far, 1e-3).with_offset(o);
        assert_eq!(shifted.offset(), o);
        let (qa, qb) = (near.dofs(), far.dofs());
        let (ea, eb) = (plain.energy(&qa), shifted.energy(&qb));
        assert!(ea > 0.0 && (eb / ea - 1.0).abs() < 1e-9, "{ea} vs {eb}");
        let (mut ga, mut gb) = (vec![0.0; qa.len()], vec![0.0; qb.len()]);
        plain.add_gradient(&qa, &mut ga).unwrap();
        shifted.add_gradient(&qb, &mut gb).unwrap();
        let scale = ga.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(ga.iter().zip(&gb).all(|(a, b)| (a - b).abs() < 1e-8 * scale), "{ga:?} vs {gb:?}");
        assert!((shifted.min_gap(&qb) - 5e-4).abs() < 1e-15);
        let mut touching = qb.clone();
        for n in 4..8 {
            touching[3 * n + 2] = o;
        }
        assert_eq!(shifted.energy(&touching), f64::INFINITY);
        let start = two_squares(3e-3);
        let t = term(&start, 1e-3).with_offset(o);
        let q = start.dofs();
        let mut dq = vec![0.0; q.len()];
        for n in 4..8 {
            dq[3 * n + 2] = -1e-2;
        }
        let s = t.step_limit(&q, &dq);
        let sep = 3e-3 - 1e-2 * s;
        assert!(sep >= o + 0.1 * 2e-3 - 1e-15 && sep < o + 0.2 * 2e-3, "limit {s}, separation {sep}");
    }

    /// The default stiffness makes f''(d_hat/2) kappa = E h.
    #[test]
    fn the_default_stiffness_matches_the_target_curvature() {
        let (d_hat, k) = (1e-3, 1e4);
        let kappa = SelfContact::default_stiffness(d_hat, k);
        let f = |d: f64| crate::contact::barrier::barrier_squared(d * d, d_hat * d_hat) * kappa;
        let (d, h) = (0.5 * d_hat, 1e-6);
        let curv = (f(d + h) - 2.0 * f(d) + f(d - h)) / (h * h);
        assert!((curv / k - 1.0).abs() < 1e-5, "{curv}");
    }
}
