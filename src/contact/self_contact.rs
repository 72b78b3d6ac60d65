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
//!   ([`crate::contact::adaptive`]);
//! - `friction` (mu, >= 0, default 0) and `friction_velocity` (eps_v in m/s, > 0, default
//!   1e-3): lagged smoothed Coulomb friction per pair within `d_hat` at the step's start on
//!   the relative motion of its two closest points, equal and opposite on the two sides
//!   ([`SelfContact::with_friction`], [`super::pairs::PairSet::lag_friction`]); output
//!   field `friction_force` (N).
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
//! The pair machinery (candidates along a path, refresh, coverage, step limit, the
//! energy and derivative loops) is [`super::pairs`]'s, shared with the mesh obstacles;
//! this file says what self-contact's pairs are ([`PairKinds`]). The kind is registered in
//! [`crate::kinds`].

use super::adaptive::{AdaptiveSettings, AdaptiveStiffness};
use super::barrier::{barrier_curvature, barrier_slope};
use super::broad_phase::candidates_bounded;
use super::ccd::{PairKind, RESCALE, additive_toi_to};
use super::distance::{mollifier_threshold, point_triangle_squared, segment_segment_squared};
use super::pairs::{ContactPoint, PairKinds, PairSet, Sheet};
pub use super::pairs::{MAX_PAIRS_PER_PRIMITIVE, MIN_MAX_PAIRS, SWEEP_LIMIT};
use super::stencils::{EdgeEdgeBarrier, EdgeEdgeRest, PointTriangleBarrier, PointTriangleRest};
use crate::diff::{self, Stencil};
use crate::energy::{Backend, Derivs, ElasticTerm, EnergyError, Field, HessianMode, StepHandle, TermContext, TermKind};
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

/// Self-contact's candidate pairs.
#[derive(Default)]
pub struct SelfPairs {
    /// Point-triangle pairs `[p, t0, t1, t2]` (stencils `0..pt.len()`).
    pub pt: Vec<[usize; 4]>,
    /// Edge-edge pairs `[a0, a1, b0, b1]` (the stencils after them).
    pub ee: Vec<[usize; 4]>,
    /// The mollifier threshold of each edge-edge pair (m^4).
    pub ee_eps: Vec<f64>,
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
    /// The sheet: rest positions (m, for the mollifier thresholds), nodes, edges, triangles.
    sheet: Sheet,
    pairs: PairSet<SelfPairs, ()>,
    /// The area-weighted normals (m^2) of the rest mesh at its nodes, for
    /// [`SelfContact::same_layer`].
    normals: Vec<Vector3<f64>>,
    /// Coulomb coefficient mu (1), >= 0 (0: frictionless).
    friction: f64,
    /// Smoothing velocity eps_v (m/s) of the friction, > 0.
    friction_velocity: f64,
    /// The solve's data (the step's start and velocity form), read by the friction.
    step: StepHandle,
}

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
        let s = Self {
            name: "self_contact".into(),
            backend: Backend::Ad,
            hessian_mode: HessianMode::Exact,
            d_hat,
            offset: 0.0,
            stiffness,
            adaptive: AdaptiveStiffness::default(),
            sheet: Sheet::new(rest, edges, triangles),
            pairs: PairSet::new(()),
            normals: Vec::new(),
            friction: 0.0,
            friction_velocity: 1e-3,
            step: StepHandle::default(),
        };
        let q = s.sheet.rest.clone();
        s.pairs.refresh(&s, &q, None, &(), s.d_hat, usize::MAX);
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
        let r = &self.sheet.rest;
        let x = |i: usize| Vector3::new(r[3 * i], r[3 * i + 1], r[3 * i + 2]);
        let mut normals = vec![Vector3::zeros(); r.len() / 3];
        for t in &self.sheet.triangles {
            let n = (x(t[1]) - x(t[0])).cross(&(x(t[2]) - x(t[0])));
            t.iter().for_each(|&v| normals[v] += n);
        }
        self.normals = normals;
        let q = self.sheet.rest.clone();
        self.pairs.refresh(&self, &q, None, &(), self.d_hat, usize::MAX);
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
        let x = points(&gather(&self.sheet.rest, s));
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

    /// With lagged smoothed Coulomb friction of coefficient `mu` (1, >= 0; 0: none) and
    /// smoothing velocity `eps_v` (m/s, > 0) between the two sides of every pair within
    /// `d_hat` at the step's start (read from `step`; issue 22 item 5): the friction of
    /// [`super::pair_friction`] on the relative motion of the pair's two closest points
    /// (point-triangle: the node against its barycentric point; edge-edge: the two segment
    /// points), normal from one closest point to the other, normal force `lambda = -kappa
    /// d/dg b2(g^2, d_hat^2)` at the step's start (the edge-edge mollifier left out, as IPC
    /// does), equal and opposite on the two sides.
    pub fn with_friction(mut self, mu: f64, eps_v: f64, step: &StepHandle) -> Self {
        self.friction = mu;
        self.friction_velocity = eps_v;
        self.step = step.clone();
        self
    }

    /// The lagged friction's `(mu, eps_v)` (1, m/s), if any.
    pub fn friction(&self) -> Option<(f64, f64)> {
        (self.friction > 0.0).then_some((self.friction, self.friction_velocity))
    }

    /// Rebuild the friction stencils at the step's lagged state ([`PairSet::lag_friction`]).
    fn lag_friction(&self) {
        let st = self.step.read();
        self.pairs.lag_friction(
            self,
            &st,
            &self.sheet.rest,
            &(),
            self.stiffness(),
            self.friction,
            self.friction_velocity,
        );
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
    fn pair_distance(p: &SelfPairs, q: &[f64], k: usize) -> f64 {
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
        self.pairs.refresh_counts()
    }

    /// The default stiffness for `d_hat` (m) and a target stiffness `k` (N/m): `k /
    /// f''(d_hat / 2)`, `f(d) = b2(d^2, d_hat^2)` (J/m^4).
    pub fn default_stiffness(d_hat: f64, k: f64) -> f64 {
        let d = 0.5 * d_hat;
        let (s, s_hat) = (d * d, d_hat * d_hat);
        k / (4.0 * s * barrier_curvature(s, s_hat) + 2.0 * barrier_slope(s, s_hat))
    }

    fn read(&self) -> super::pairs::Pairs<'_, SelfPairs, ()> {
        self.pairs.read()
    }

    /// The bound on the swept broad phase's pairs ([`super::pairs::max_pairs`]).
    #[cfg(test)]
    fn max_pairs(&self) -> usize {
        super::pairs::max_pairs(self.sheet.nodes.len(), self.sheet.edges.len())
    }

    /// The sheet's size at `q` ([`super::pairs::extent`]).
    #[cfg(test)]
    fn extent(&self, q: &[f64]) -> f64 {
        super::pairs::extent(&self.sheet.nodes, q)
    }

    /// `dq` less its common translation ([`super::pairs::centred`]).
    #[cfg(test)]
    fn centred(&self, dq: &[f64]) -> (Vec<f64>, f64) {
        super::pairs::centred(&self.sheet.nodes, dq)
    }

    /// The first reason the sheet at `q` cannot start with this term (issue 22 items 4 and
    /// 7): two triangles that share no node intersect (exact predicates,
    /// [`crate::contact::intersect`], behind a hash-grid broad phase), or a pair's gap
    /// (distance less the offset) is at or below 0 (searched afresh at `q` within the
    /// offset). `where_` prefixes the message ("the rest mesh: ", or nothing).
    fn check_state(&self, q: &[f64], where_: &str) -> Result<(), EnergyError> {
        if let Some((i, j)) = crate::contact::intersect::first_self_intersection(q, &self.sheet.triangles) {
            let (a, b) = (self.sheet.triangles[i], self.sheet.triangles[j]);
            return Err(EnergyError::Inadmissible {
                what: format!("{where_}triangles {i} (nodes {a:?}) and {j} (nodes {b:?}) intersect (they share no node)"),
                advice: "self-contact keeps the sheet from crossing itself but never undoes a crossing: start from positions without crossings (untangle or move apart the triangles named)".into(),
            });
        }
        let c = candidates_bounded(
            q,
            None,
            &self.sheet.nodes,
            &self.sheet.edges,
            &self.sheet.triangles,
            self.offset,
            usize::MAX,
        )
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

    fn nodes_of(p: &SelfPairs, k: usize) -> [usize; 4] {
        if k < p.pt.len() { p.pt[k] } else { p.ee[k - p.pt.len()] }
    }

    /// The squared distance (m^2) of pair `k` at `q`.
    #[inline]
    fn squared_distance(p: &SelfPairs, q: &[f64], k: usize) -> f64 {
        let v = points(&gather(q, &Self::nodes_of(p, k)));
        if k < p.pt.len() {
            point_triangle_squared(&v[0], [&v[1], &v[2], &v[3]])
        } else {
            segment_segment_squared([&v[0], &v[1]], [&v[2], &v[3]])
        }
    }
}

impl PairKinds<12> for SelfContact {
    type List = SelfPairs;
    type Frame = ();
    type Solve = f64;
    const SWEPT: bool = true;

    fn sheet(&self) -> &Sheet {
        &self.sheet
    }
    fn frame(&self) {}
    fn reach_margin(&self) -> f64 {
        self.d_hat
    }
    fn frame_move(&self, _: &(), _: &()) -> f64 {
        0.0
    }
    fn count(list: &SelfPairs) -> usize {
        list.pt.len() + list.ee.len()
    }
    fn same(a: &SelfPairs, b: &SelfPairs) -> bool {
        a.pt == b.pt && a.ee == b.ee
    }
    fn nodes(&self, list: &SelfPairs, k: usize) -> [usize; 4] {
        Self::nodes_of(list, k)
    }
    /// Broad phase on boxes within `d_hat + offset + 2 margin` (swept along the update less
    /// its common translation), then a narrow phase that keeps a pair only if its distance,
    /// less the largest relative motion of its nodes along the path, is below that; pairs of
    /// one layer of the rest mesh are left out.
    fn search(&self, q: &[f64], dq: Option<&[f64]>, _: &(), margin: f64, max_pairs: usize) -> Option<SelfPairs> {
        let centred = dq.map(|dq| super::pairs::centred(&self.sheet.nodes, dq).0);
        let found = candidates_bounded(
            q,
            centred.as_deref(),
            &self.sheet.nodes,
            &self.sheet.edges,
            &self.sheet.triangles,
            self.d_hat + self.offset + 2.0 * margin,
            max_pairs,
        );
        let Ok(mut c) = found else { return None };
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
        Some(SelfPairs { pt: c.point_triangle, ee: c.edge_edge, ee_eps: Vec::new() })
    }
    /// The mollifier thresholds of the edge-edge pairs (rest edges).
    fn complete(&self, list: &mut SelfPairs) {
        let r = &self.sheet.rest;
        let v = |n: usize| Vector3::new(r[3 * n], r[3 * n + 1], r[3 * n + 2]);
        list.ee_eps = list.ee.iter().map(|s| mollifier_threshold([&v(s[0]), &v(s[1])], [&v(s[2]), &v(s[3])])).collect();
    }
    fn solve(&self) -> f64 {
        self.s_reach()
    }
    fn value(&self, p: &SelfPairs, _: &f64, q: &[f64], k: usize) -> f64 {
        if k < p.pt.len() {
            PointTriangleBarrier.energy(&gather(q, &p.pt[k]), &self.pt_rest())
        } else {
            let j = k - p.pt.len();
            EdgeEdgeBarrier.energy(&gather(q, &p.ee[j]), &self.ee_rest(p.ee_eps[j]))
        }
    }
    fn gradient(&self, p: &SelfPairs, s_reach: &f64, q: &[f64], k: usize) -> Option<(f64, SVector<f64, 12>)> {
        if Self::squared_distance(p, q, k) >= *s_reach {
            return None;
        }
        let x = gather(q, &Self::nodes_of(p, k));
        Some(if k < p.pt.len() {
            diff::gradient(&PointTriangleBarrier, &x, &self.pt_rest(), self.backend)
        } else {
            diff::gradient(&EdgeEdgeBarrier, &x, &self.ee_rest(p.ee_eps[k - p.pt.len()]), self.backend)
        })
    }
    fn derivs(&self, p: &SelfPairs, s_reach: &f64, q: &[f64], k: usize, mode: HessianMode) -> Option<Derivs<12>> {
        if Self::squared_distance(p, q, k) >= *s_reach {
            return None;
        }
        let x = gather(q, &Self::nodes_of(p, k));
        Some(if k < p.pt.len() {
            diff::evaluate(&PointTriangleBarrier, &x, &self.pt_rest(), self.backend, mode)
        } else {
            let rest = self.ee_rest(p.ee_eps[k - p.pt.len()]);
            diff::evaluate(&EdgeEdgeBarrier, &x, &rest, self.backend, mode)
        })
    }
    /// ACCD on the gap: it keeps RESCALE of the starting gap (additive_toi for offset 0).
    fn toi(&self, p: &SelfPairs, k: usize, q: &[f64], dq: &[f64], cut: f64, _: &(), _: &(), t: f64) -> f64 {
        let s = Self::nodes_of(p, k);
        let kind = if k < p.pt.len() { PairKind::PointTriangle } else { PairKind::EdgeEdge };
        let x = points(&gather(q, &s));
        let dx = points(&gather(dq, &s)).map(|d| cut * d);
        let gap0 = match kind {
            PairKind::PointTriangle => point_triangle_squared(&x[0], [&x[1], &x[2], &x[3]]),
            PairKind::EdgeEdge => segment_segment_squared([&x[0], &x[1]], [&x[2], &x[3]]),
        }
        .sqrt()
            - self.offset;
        additive_toi_to(kind, &x, &dx, t, self.offset, RESCALE * gap0)
    }
    /// The closest points by forward AD of the squared distance `s` in the pair's 12
    /// coordinates: `ds/dx_i = 2 w_i d n` with `n` the unit vector from the second side's
    /// closest point (triangle, edge b) to the first's (node, edge a) and `w_i` the signed
    /// weights (`+1` on the node and `-b_i` on the triangle's corners; `1 - s, s` on edge a
    /// and `-(1 - t), -t` on edge b), so `n` is the first side's gradient sum over `2 d` and
    /// `w_i = ds/dx_i . n / (2 d)`. The second side's weights are scaled to sum to minus the
    /// first's: the pair's friction forces sum to zero.
    fn contact_point(&self, p: &SelfPairs, k: usize, q: &[f64], _: &()) -> Option<ContactPoint> {
        use crate::diff::forward::Dual1;
        type D = Dual1<12>;
        let s = Self::nodes_of(p, k);
        let x: [Vector3<D>; 4] = std::array::from_fn(|a| {
            let v = |c: usize| D::variable(q[3 * s[a] + c], 3 * a + c);
            Vector3::new(v(0), v(1), v(2))
        });
        let (d2, first) = if k < p.pt.len() {
            (point_triangle_squared(&x[0], [&x[1], &x[2], &x[3]]), 1)
        } else {
            (segment_segment_squared([&x[0], &x[1]], [&x[2], &x[3]]), 2)
        };
        let d = d2.re.sqrt();
        let g = |a: usize| Vector3::new(d2.g[3 * a], d2.g[3 * a + 1], d2.g[3 * a + 2]);
        let n = (0..first).map(g).sum::<Vector3<f64>>() / (2.0 * d);
        let mut w: [f64; 4] = std::array::from_fn(|a| g(a).dot(&n) / (2.0 * d));
        let (sa, sb) = (w[..first].iter().sum::<f64>(), w[first..].iter().sum::<f64>());
        if sb != 0.0 {
            w[first..].iter_mut().for_each(|v| *v *= -sa / sb);
        }
        Some(ContactPoint { distance: d, gap: d - self.offset, weights: w, normal: n })
    }
    /// `-kappa d/dg b2(g^2, d_hat^2) = -2 kappa g b2'(g^2)`.
    fn normal_force(&self, gap: f64, kappa: f64) -> f64 {
        -2.0 * kappa * gap * barrier_slope(gap * gap, self.d_hat * self.d_hat)
    }
}

impl ElasticTerm for SelfContact {
    super::pairs::pair_term_methods!(12);
    /// The adaptive stiffness on the smallest gap at the solve's start; with friction, then
    /// the friction stencils lagged at the step's start.
    fn begin_solve(&self, q: &[f64]) -> bool {
        let changed = self.adaptive.begin_solve(self.min_gap(q), self.d_hat);
        if self.friction > 0.0 {
            self.lag_friction();
        }
        changed
    }
    /// With friction: it reads the step's start and velocity form.
    fn depends_on_step(&self) -> bool {
        self.friction > 0.0
    }
    fn adaptive_stiffness(&self) -> Option<&AdaptiveStiffness> {
        Some(&self.adaptive)
    }
    /// The barriers' gradient at `q` while the stiffness is to be balanced
    /// ([`crate::contact::adaptive`]).
    fn balance_gradient(&self, q: &[f64], grad: &mut [f64]) -> bool {
        crate::contact::adaptive::barrier_gradient_for_balance(&self.adaptive, grad, |g| {
            self.prepare(q);
            self.pairs.add_barrier_gradient(self, q, g).is_ok()
        })
    }
    /// The friction stencils re-lagged at [`crate::energy::StepData::lagged`], and the
    /// change of their normal forces.
    fn update_lag(&self, _previous: &[f64]) -> Option<f64> {
        (self.friction > 0.0).then(|| self.pairs.update_lag(|| self.lag_friction()))
    }
    /// No two triangles sharing no node intersect, every gap > 0 ([`SelfContact::check_state`]).
    fn check_start(&self, q: &[f64], _t: f64) -> Result<(), EnergyError> {
        self.check_state(&q[..self.sheet.rest.len()], "")
    }
    /// `contact_force` and `min_gap` (module docs).
    fn output_fields(&self, q: &[f64], triangles: &[[usize; 3]]) -> Vec<Field> {
        let mut g = vec![0.0; q.len()];
        let np = self.sheet.rest.len(); // node coordinates only: other DOF groups are not positions
        self.prepare(q);
        let force = match self.pairs.add_barrier_gradient(self, q, &mut g) {
            Ok(_) => g[..np].iter().map(|v| -v).collect(),
            Err(_) => vec![0.0; np],
        };
        let friction_force = (self.friction > 0.0).then(|| self.pairs.friction_force::<12>(q, np, self.backend));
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
        let mut fields = vec![Field::nodal_force("contact_force", force)];
        if let Some(f) = friction_force {
            fields.push(Field::nodal_force("friction_force", f));
        }
        fields.push(Field::min_gap(gap));
        fields
    }
    /// The smallest conservative time of impact (ACCD) of the candidate pairs along `dq`;
    /// the candidates are first refreshed (swept boxes) to cover the update
    /// ([`PairSet::step_limit`]).
    fn step_limit(&self, q: &[f64], dq: &[f64]) -> f64 {
        self.pairs.step_limit(self, q, dq, &(), &())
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
    /// Coulomb friction coefficient mu (1), >= 0; default 0 (frictionless)
    /// ([`SelfContact::with_friction`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<f64>,
    /// Smoothing velocity eps_v (m/s) of the friction, > 0; default 1e-3: sliding slower
    /// than this is resisted by a force proportional to the speed (the "stick" regime).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction_velocity: Option<f64>,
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
    const SUMMARY: &'static str = "self-contact IPC barriers (point-triangle, edge-edge) of the gap d - offset within d_hat (m, default 0.1 x mean edge); offset (m, default the thickness h: h/2 per side); stiffness (J/m^4, default from E h); adaptive_stiffness, adaptive_gap (of d_hat), max_stiffness_factor, balance_stiffness, min_stiffness_factor; friction (mu, default 0), friction_velocity (m/s, default 1e-3): lagged smoothed Coulomb friction between the pair's closest points";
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
        let mu = p.friction.unwrap_or(0.0);
        if !(mu.is_finite() && mu >= 0.0) {
            return Err(EnergyError::InvalidParameter {
                what: "friction (mu)".into(),
                value: mu,
                expected: "a finite value >= 0".into(),
            });
        }
        let eps_v = p.friction_velocity.unwrap_or(1e-3);
        if !(eps_v.is_finite() && eps_v > 0.0) {
            return Err(bad("friction_velocity (m/s)", eps_v));
        }
        let term = SelfContact::new(rest, edges, ctx.mesh.triangles.clone(), d_hat, stiffness)
            .with_offset(offset)
            .with_adaptive(adaptive)
            .with_friction(mu, eps_v, ctx.step);
        // The rest state must be free of crossings and of overlapping surfaces (a gap <= 0,
        // an infinite energy), and free of contact: a pair with a gap below d_hat there would
        // start with a contact force.
        let q = ctx.mesh.dofs();
        term.check_state(&q, "the rest mesh: ")?;
        let pairs = term.read();
        for k in 0..pairs.pt.len() + pairs.ee.len() {
            if term.value(&pairs, &term.solve(), &q, k) != 0.0 {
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

    /// Issue 22 item 5, Newton's third law: the lagged friction of every self-contact pair
    /// (two 1 cm squares 0.5 mm apart, the upper shifted by (3, 2) mm so that nodes lie over
    /// triangle interiors and edges cross: point-triangle pairs with barycentric weights and
    /// edge-edge pairs; the upper sliding at (1, 0.3) m/s, the lower at (0, -0.5) m/s) acts
    /// with weights summing to 0 (+1 / -b_i, 1 - s, s / -(1 - t), -t), so its forces on the
    /// pair's four nodes sum to zero: to 1e-12 of the pair's largest force (round-off of the
    /// weights). Each pair's force on its first side has the Coulomb magnitude mu lambda
    /// (sliding at 1e3 eps_v: f1 = 1), lambda = -kappa d/dg b2 at the start (to 1e-12).
    #[test]
    fn self_contact_friction_forces_of_each_pair_sum_to_zero() {
        let mut mesh = two_squares(5e-4);
        for p in &mut mesh.positions[4..] {
            p.x += 3e-3;
            p.y += 2e-3;
        }
        let step = crate::energy::StepHandle::default();
        let (mu, eps_v, dt) = (0.5, 1e-3, 1e-3);
        let t = term(&mesh, 1e-3).with_friction(mu, eps_v, &step);
        let q = mesh.dofs();
        let v: Vec<f64> =
            (0..q.len()).map(|i| if i >= 12 { [1.0, 0.3, 0.0][i % 3] } else { [0.0, -0.5, 0.0][i % 3] }).collect();
        step.update(|s| {
            (s.time, s.dt, s.alpha) = (0.0, dt, 1.0 / dt);
            s.start = q.clone();
            s.velocity_origin = q.iter().zip(&v).map(|(x, v)| x - dt * v).collect();
        });
        t.begin_solve(&q);
        let friction = t.pairs.read_friction();
        let p = t.read();
        assert!(!p.pt.is_empty() && !p.ee.is_empty() && friction.len() > 4, "{} friction pairs", friction.len());
        for (nodes, r) in friction.iter() {
            let x = gather(&q, nodes);
            let (_, g) = diff::gradient(&super::super::pair_friction::PairFriction, &x, r, Backend::Ad);
            let largest = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for c in 0..3 {
                let sum: f64 = (0..4).map(|a| g[3 * a + c]).sum();
                assert!(
                    sum.abs() <= 1e-12 * largest,
                    "pair {nodes:?}: component {c} sums to {sum} (largest {largest})"
                );
            }
            // The first side's force (its weights sum to 1): mu lambda along the sliding.
            let first = if p.pt.contains(nodes) { 1 } else { 2 };
            let f = (0..3).map(|c| (0..first).map(|a| g[3 * a + c]).sum::<f64>()).map(|v| v * v).sum::<f64>().sqrt();
            let want = r.friction.weight;
            assert!(want > 0.0 && (f / want - 1.0).abs() < 1e-12, "pair {nodes:?}: |f| {f} N, mu lambda {want} N");
            let lambda = t.normal_force(pair_gap(&q, nodes, first, t.offset()), t.stiffness());
            assert!(
                (want / (mu * lambda) - 1.0).abs() < 1e-12,
                "pair {nodes:?}: mu lambda {want} N, lambda {lambda} N"
            );
        }
    }

    /// The gap (m) of the pair `nodes` at `q` (point-triangle if `first` is 1).
    fn pair_gap(q: &[f64], nodes: &[usize; 4], first: usize, offset: f64) -> f64 {
        let x = points(&gather(q, nodes));
        let s = if first == 1 {
            point_triangle_squared(&x[0], [&x[1], &x[2], &x[3]])
        } else {
            segment_segment_squared([&x[0], &x[1]], [&x[2], &x[3]])
        };
        s.sqrt() - offset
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
