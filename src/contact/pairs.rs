//! One pair machinery for the contact terms whose stencils are pairs of primitives
//! (self-contact, [`super::self_contact`]; mesh obstacles, spheres and boxes,
//! [`super::mesh_obstacle`]): a [`PairSet`] of candidate pairs valid within a margin of a
//! path, its refresh, the coverage check, the time-of-impact step limit, the energy /
//! gradient / derivative loops of [`ElasticTerm`] and the lagged pair friction list.
//!
//! A term says what its pairs are by implementing [`PairKinds`] (`D` the coordinates of
//! one stencil: 12 for self-contact's `[p, t0, t1, t2]` / `[a0, a1, b0, b1]`, 9 for an
//! obstacle's padded sheet nodes): how to search candidates, a pair's nodes, whether it is
//! within the barrier's reach, its barrier's value and derivatives, its conservative time
//! of impact, its closest points (for friction). Everything else is here, once.
//!
//! Validity: the candidates are found along the straight path `q_ref + s dq_ref`, `s` in
//! [0, 1] (a single state if `dq_ref` is empty), with the term's `frame` (an obstacle's
//! pose; `()` for self-contact) at `frame_ref`, and a margin `m`: they hold every pair
//! within the barrier's reach for every state whose nodes are within `m` of one point of
//! the path, less the frame's largest move from `frame_ref` ([`PairSet::covered`]).
//!
//! Stencils: the term's `len()` is the pairs' count plus the friction stencils' (stencils
//! `pairs..` are friction), the list version changes when either's nodes do.
//!
//! Friction ([`PairSet::lag_friction`]): per pair within `d_hat` at the step's start, the
//! lagged smoothed Coulomb potential of [`super::pair_friction`] on the pair's relative
//! closest-point motion `sum_i w_i x_i` (weights summing to 1 on one side against an
//! obstacle, to 0 between two sides of the sheet), normal force `lambda = -kappa b'(gap)`.

use super::broad_phase::{Aabb, max_motion};
use super::pair_friction::{PairFriction, PairFrictionRest};
use crate::diff::{self, Stencil, StencilDim};
use crate::energy::{Backend, Derivs, HessianMode, StencilNodes, StencilVisitor, StepData};
use nalgebra::{Const, SVector, Vector3};
use std::ops::Range;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{RwLock, RwLockReadGuard};

/// An update is swept by the broad phase over at most this many sheet sizes (bounding-box
/// diagonals) of relative node motion; a longer one is cut first ([`PairSet::step_limit`]).
pub const SWEEP_LIMIT: f64 = 2.0;

/// The swept broad phase's bound on candidate pairs per node and edge of the sheet (with at
/// least [`MIN_MAX_PAIRS`]); past it the update is halved ([`PairSet::step_limit`]).
pub const MAX_PAIRS_PER_PRIMITIVE: usize = 64;

/// The least bound on the swept broad phase's pairs.
pub const MIN_MAX_PAIRS: usize = 100_000;

/// Halvings of an update after which the swept broad phase is run without its bound.
const MAX_SWEEP_HALVINGS: usize = 40;

/// A pair's closest points at a state, for its lagged friction.
#[derive(Clone, Copy, Debug)]
pub struct ContactPoint {
    /// The distance (m) between the closest points.
    pub distance: f64,
    /// The gap (m): the distance less what the term subtracts (offset, radius).
    pub gap: f64,
    /// The closest points' weights on the stencil's node slots: `sum_i w_i x_i` is the
    /// sheet's closest point (against an obstacle: sum 1) or the vector from the second
    /// side's closest point to the first's (self-contact: sum 0); 0 on padding.
    pub weights: [f64; 4],
    /// The unit normal from the other side's closest point to this one.
    pub normal: Vector3<f64>,
}

/// The pair kinds of a contact term, for [`PairSet`] (`D` coordinates per stencil).
pub trait PairKinds<const D: usize>: Send + Sync {
    /// The candidate pairs of a search, in the term's stencil order.
    type List: Default + Send + Sync;
    /// What the pairs depend on besides the sheet: an obstacle's placement (`()` if none).
    type Frame: Copy + Send + Sync;
    /// What every pair of one evaluation shares (stiffness, the obstacle's pose).
    type Solve: Copy;
    /// True if an update's pairs are searched along its path with swept boxes (its common
    /// translation taken out, the pair count bounded by cutting it); false: in a ball of
    /// the update's largest motion around its start.
    const SWEPT: bool;

    /// The sheet (its nodes: `q[3 n..3 n + 3]`, m).
    fn sheet(&self) -> &Sheet;
    /// The barrier's reach `d_hat` (m, of the gap): the margin of a refresh at a state.
    fn reach_margin(&self) -> f64;
    /// The frame of the solve now.
    fn frame(&self) -> Self::Frame;
    /// The largest distance (m) a point of the frame moves between `a` and `b`.
    fn frame_move(&self, a: &Self::Frame, b: &Self::Frame) -> f64;
    /// The number of pairs in `list`.
    fn count(list: &Self::List) -> usize;
    /// True if `a` and `b` hold the same pairs (their stencil lists agree).
    fn same(a: &Self::List, b: &Self::List) -> bool;
    /// The sheet nodes of pair `k` in its stencil's slot order (`D / 3` of them used).
    fn nodes(&self, list: &Self::List, k: usize) -> [usize; 4];
    /// The pairs that can come within the barrier's reach for states within `margin` (m)
    /// of the path `q + s dq` (`dq` `None`: at `q`), the frame at `frame`; `None` if the
    /// search found more than `max_pairs` (only for a swept search).
    fn search(
        &self,
        q: &[f64],
        dq: Option<&[f64]>,
        frame: &Self::Frame,
        margin: f64,
        max_pairs: usize,
    ) -> Option<Self::List>;
    /// Fill in what a new list's pairs carry besides their ids (rest data); default nothing.
    fn complete(&self, _list: &mut Self::List) {}
    /// The evaluation's shared data.
    fn solve(&self) -> Self::Solve;
    /// The barrier energy (J) of pair `k` at `q`.
    fn value(&self, list: &Self::List, s: &Self::Solve, q: &[f64], k: usize) -> f64;
    /// Energy (J) and gradient (N) of pair `k` at `q`; `None` if it is beyond the barrier's
    /// reach (energy and gradient 0: no AD).
    fn gradient(&self, list: &Self::List, s: &Self::Solve, q: &[f64], k: usize) -> Option<(f64, SVector<f64, D>)>;
    /// Energy, gradient and Hessian of pair `k` at `q` in Hessian mode `mode`; `None` if it
    /// is beyond the barrier's reach.
    fn derivs(&self, list: &Self::List, s: &Self::Solve, q: &[f64], k: usize, mode: HessianMode) -> Option<Derivs<D>>;
    /// The conservative time of impact of pair `k` (at most `t`, in units of the update)
    /// when the sheet moves by `cut dq` from `q` and the frame from `from` to `to`.
    #[allow(clippy::too_many_arguments)]
    fn toi(
        &self,
        list: &Self::List,
        k: usize,
        q: &[f64],
        dq: &[f64],
        cut: f64,
        from: &Self::Frame,
        to: &Self::Frame,
        t: f64,
    ) -> f64;
    /// Pair `k`'s closest points at `q` (friction); `None` if the term has no friction.
    fn contact_point(&self, list: &Self::List, k: usize, q: &[f64], frame: &Self::Frame) -> Option<ContactPoint>;
    /// The friction's normal force `lambda` (N) of a pair at gap `gap` (m), `-kappa b'(gap)`
    /// of the term's barrier (kappa `kappa`).
    fn normal_force(&self, gap: f64, kappa: f64) -> f64;
    /// The frame's velocity (m/s) at the point `p` (m) at time `t` (s): what the friction's
    /// relative velocity is taken against. Default zero.
    fn frame_velocity(&self, _p: [f64; 3], _t: f64) -> [f64; 3] {
        [0.0; 3]
    }
}

/// The candidate pairs and the region they are valid in.
struct Region<L, F> {
    /// The path's start: the positions the candidates were found at (m).
    q_ref: Vec<f64>,
    /// The path's direction (m; empty: a path of length 0).
    dq_ref: Vec<f64>,
    /// The frame the candidates were found with.
    frame_ref: F,
    /// Valid for states whose every node is within this distance of one point of the path (m).
    margin: f64,
    list: L,
}

/// A lagged friction stencil: the pair's nodes (the first `D / 3` used) and rest data.
pub type FrictionStencil = ([usize; 4], PairFrictionRest);

/// The candidate pairs of a contact term, the region they are valid in and the lagged
/// friction stencils (module docs).
pub struct PairSet<L, F> {
    region: RwLock<Region<L, F>>,
    friction: RwLock<Vec<FrictionStencil>>,
    version: AtomicU64,
    refreshes: AtomicUsize,
}

/// A read guard on the candidates.
pub struct Pairs<'a, L, F>(RwLockReadGuard<'a, Region<L, F>>);

impl<L, F> std::ops::Deref for Pairs<'_, L, F> {
    type Target = L;
    fn deref(&self) -> &L {
        &self.0.list
    }
}

#[inline]
fn gather<const D: usize>(q: &[f64], n: &[usize; 4]) -> SVector<f64, D> {
    SVector::from_fn(|i, _| q[3 * n[i / 3] + i % 3])
}

/// The sheet side of a pair term.
#[derive(Clone, Debug)]
pub struct Sheet {
    /// Rest positions (m, 3 per node).
    pub rest: Vec<f64>,
    /// The nodes (ascending) that some triangle uses: those the pairs see.
    pub nodes: Vec<usize>,
    /// The edges.
    pub edges: Vec<[usize; 2]>,
    /// The triangles.
    pub triangles: Vec<[usize; 3]>,
}

impl Sheet {
    /// The sheet with rest positions `rest` (m), `edges` and `triangles`.
    pub fn new(rest: Vec<f64>, edges: Vec<[usize; 2]>, triangles: Vec<[usize; 3]>) -> Self {
        let mut used = vec![false; rest.len() / 3];
        for t in &triangles {
            for &v in t {
                used[v] = true;
            }
        }
        let nodes = (0..used.len()).filter(|&i| used[i]).collect();
        Self { rest, nodes, edges, triangles }
    }
}

/// The sheet's size at `q`: the diagonal of its `nodes`' bounding box (m).
pub fn extent(nodes: &[usize], q: &[f64]) -> f64 {
    let mut b = Aabb::EMPTY;
    for &n in nodes {
        b.grow(&q[3 * n..3 * n + 3]);
    }
    let d = (0..3).map(|c| (b.max[c] - b.min[c]).powi(2)).sum::<f64>().sqrt();
    if d.is_finite() { d } else { 0.0 }
}

/// `dq` less its common translation over `nodes` (the midpoint of the nodes' motions per
/// axis) and the largest node motion left (m): pair distances along `q + s dq` are those
/// along `q + s (dq - c)` for any uniform `c`, so the swept boxes need only the relative
/// motion (a sheet falling metres in one update sweeps nothing over its neighbours).
pub fn centred(nodes: &[usize], dq: &[f64]) -> (Vec<f64>, f64) {
    let mut b = Aabb::EMPTY;
    for &n in nodes {
        b.grow(&dq[3 * n..3 * n + 3]);
    }
    let c: [f64; 3] = std::array::from_fn(|k| if nodes.is_empty() { 0.0 } else { 0.5 * (b.min[k] + b.max[k]) });
    let out: Vec<f64> = dq.iter().enumerate().map(|(i, d)| d - c[i % 3]).collect();
    let m =
        crate::solve::max_abs(nodes.iter().map(|&n| Vector3::new(out[3 * n], out[3 * n + 1], out[3 * n + 2]).norm()));
    (out, m)
}

/// The bound on a swept search's pairs: [`MAX_PAIRS_PER_PRIMITIVE`] per node and edge, at
/// least [`MIN_MAX_PAIRS`].
pub fn max_pairs(nodes: usize, edges: usize) -> usize {
    (MAX_PAIRS_PER_PRIMITIVE * (nodes + edges)).max(MIN_MAX_PAIRS)
}

/// The largest node distance (m) between `q` and the point `q_ref + s dq_ref` of the path,
/// `s` in [0, 1] the least-squares projection of `q - q_ref` onto `dq_ref`.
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

const fn zeros<const N: usize>() -> [f64; N] {
    [0.0; N]
}

impl<L: Default, F: Copy> PairSet<L, F> {
    /// No pairs, valid nowhere (the first [`PairSet::prepare`] searches), the frame `frame`.
    pub fn new(frame: F) -> Self {
        Self {
            region: RwLock::new(Region {
                q_ref: Vec::new(),
                dq_ref: Vec::new(),
                frame_ref: frame,
                margin: 0.0,
                list: L::default(),
            }),
            friction: RwLock::new(Vec::new()),
            version: AtomicU64::new(0),
            refreshes: AtomicUsize::new(0),
        }
    }

    /// The candidates now.
    pub fn read(&self) -> Pairs<'_, L, F> {
        Pairs(self.region.read().unwrap_or_else(|e| e.into_inner()))
    }

    /// The friction stencils of the solve now.
    pub fn read_friction(&self) -> RwLockReadGuard<'_, Vec<FrictionStencil>> {
        self.friction.read().unwrap_or_else(|e| e.into_inner())
    }

    /// A counter that changes whenever the pairs or the friction stencils do.
    pub fn version(&self) -> u64 {
        self.version.load(Ordering::Relaxed)
    }

    /// How often the candidates were searched and how often the stencil list changed.
    pub fn refresh_counts(&self) -> (usize, u64) {
        (self.refreshes.load(Ordering::Relaxed), self.version.load(Ordering::Relaxed))
    }

    /// True if the candidates hold for `q` with the frame at `frame`, moved by up to `extra`
    /// (m) more.
    pub fn covered<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        q: &[f64],
        frame: &F,
        extra: f64,
    ) -> bool {
        let p = self.region.read().unwrap_or_else(|e| e.into_inner());
        p.q_ref.len() == q.len()
            && displacement(q, &p.q_ref, &p.dq_ref) + kinds.frame_move(frame, &p.frame_ref) + extra <= p.margin
    }

    /// Find the candidates along `q + s dq` (at `q` if `dq` is `None`) valid within `margin`
    /// of that path, the frame at `frame`; the list (and the version) changes only if the
    /// candidates did. With more than `max_pairs` pairs nothing changes and `false` is
    /// returned.
    pub fn refresh<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        q: &[f64],
        dq: Option<&[f64]>,
        frame: &F,
        margin: f64,
        max_pairs: usize,
    ) -> bool {
        let Some(mut c) = kinds.search(q, dq, frame, margin, max_pairs) else { return false };
        self.refreshes.fetch_add(1, Ordering::Relaxed);
        let mut p = self.region.write().unwrap_or_else(|e| e.into_inner());
        if !K::same(&c, &p.list) {
            kinds.complete(&mut c);
            p.list = c;
            self.version.fetch_add(1, Ordering::Relaxed);
        }
        p.q_ref.clear();
        p.q_ref.extend_from_slice(q);
        p.dq_ref.clear();
        p.dq_ref.extend_from_slice(dq.unwrap_or(&[]));
        p.frame_ref = *frame;
        p.margin = margin;
        true
    }

    /// Bring the candidates up to date for `q` (the frame at `frame`): searched again at
    /// `q` with the margin `d_hat` only if `q` leaves the region they hold in.
    pub fn prepare<K: PairKinds<D, List = L, Frame = F>, const D: usize>(&self, kinds: &K, q: &[f64], frame: &F) {
        if self.covered(kinds, q, frame, 0.0) {
            return;
        }
        self.refresh(kinds, q, None, frame, kinds.reach_margin(), usize::MAX);
    }

    /// The number of stencils: pairs, then friction stencils.
    pub fn stencil_count<K: PairKinds<D, List = L, Frame = F>, const D: usize>(&self) -> usize {
        K::count(&self.read()) + self.read_friction().len()
    }

    /// The nodes of stencil `k` (a pair, or a friction stencil past the pairs).
    pub fn stencil_nodes<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        k: usize,
    ) -> StencilNodes {
        let p = self.read();
        let n = K::count(&p);
        let nodes = if k >= n { self.read_friction()[k - n].0 } else { kinds.nodes(&p, k) };
        StencilNodes::new(&nodes[..D / 3])
    }

    /// The barriers' energy (J) at `q` (after [`PairSet::prepare`]).
    pub fn barrier_energy<K: PairKinds<D, List = L, Frame = F>, const D: usize>(&self, kinds: &K, q: &[f64]) -> f64 {
        let s = kinds.solve();
        let p = self.read();
        (0..K::count(&p)).map(|k| kinds.value(&p, &s, q, k)).sum()
    }

    /// The energy (J) of stencil `k` at `q`.
    pub fn stencil_energy<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        q: &[f64],
        k: usize,
    ) -> f64
    where
        PairFriction: Stencil<D, Rest = PairFrictionRest>,
    {
        let s = kinds.solve();
        let p = self.read();
        let n = K::count(&p);
        if k >= n {
            let (nodes, r) = self.read_friction()[k - n];
            return PairFriction.energy(&gather::<D>(q, &nodes), &r);
        }
        kinds.value(&p, &s, q, k)
    }

    /// Add the barriers' gradient at `q` to `grad` (after [`PairSet::prepare`]); their energy
    /// (J), or the first pair whose energy or gradient is not finite.
    pub fn add_barrier_gradient<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        q: &[f64],
        grad: &mut [f64],
    ) -> Result<f64, usize> {
        let s = kinds.solve();
        let p = self.read();
        let mut total = 0.0;
        for k in 0..K::count(&p) {
            // A pair beyond the barrier's reach has energy and gradient 0: no AD.
            let Some((e, g)) = kinds.gradient(&p, &s, q, k) else { continue };
            if !(e.is_finite() && g.iter().all(|v| v.is_finite())) {
                return Err(k);
            }
            total += e;
            let nodes = kinds.nodes(&p, k);
            for i in 0..D {
                grad[3 * nodes[i / 3] + i % 3] += g[i];
            }
        }
        Ok(total)
    }

    /// Re-lag the friction by `relag` (the term's own [`PairSet::lag_friction`] call) and
    /// return the relative change of the lagged normal forces per stencil node set
    /// ([`super::friction::lag_change_of_lists`]): what
    /// [`crate::energy::ElasticTerm::update_lag`] reports.
    pub fn update_lag(&self, relag: impl FnOnce()) -> f64 {
        let weights = |l: &[FrictionStencil]| -> Vec<([usize; 4], f64)> {
            l.iter().map(|(n, r)| (*n, r.friction.weight)).collect()
        };
        let old = weights(&self.read_friction());
        relag();
        super::friction::lag_change_of_lists(&old, &weights(&self.read_friction()))
    }

    /// The friction potential (J) at `q`.
    pub fn friction_energy<const D: usize>(&self, q: &[f64]) -> f64
    where
        PairFriction: Stencil<D, Rest = PairFrictionRest>,
    {
        self.read_friction().iter().map(|(n, r)| PairFriction.energy(&gather::<D>(q, n), r)).sum()
    }

    /// The barriers' and the friction's gradient at `q` added to `grad`, after
    /// [`PairSet::prepare`] at the frame `frame`: [`crate::energy::ElasticTerm::add_gradient`].
    pub fn add_gradient<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        q: &[f64],
        frame: &F,
        grad: &mut [f64],
        backend: Backend,
    ) -> Result<f64, usize>
    where
        PairFriction: Stencil<D, Rest = PairFrictionRest>,
        Const<D>: StencilDim<D>,
    {
        self.prepare(kinds, q, frame);
        let mut total = self.add_barrier_gradient(kinds, q, grad)?;
        let n = K::count(&self.read());
        for (j, (nodes, r)) in self.read_friction().iter().enumerate() {
            let (e, g) = diff::gradient(&PairFriction, &gather::<D>(q, nodes), r, backend);
            if !(e.is_finite() && g.iter().all(|v| v.is_finite())) {
                return Err(n + j);
            }
            total += e;
            for i in 0..D {
                grad[3 * nodes[i / 3] + i % 3] += g[i];
            }
        }
        Ok(total)
    }

    /// [`crate::energy::ElasticTerm::visit_derivatives`] of the stencils `stencils`: the
    /// pairs' barriers (zero beyond the reach), then the friction stencils.
    pub fn visit_derivatives<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        q: &[f64],
        stencils: Range<usize>,
        mode: HessianMode,
        backend: Backend,
        visit: &mut StencilVisitor<'_>,
    ) -> Result<(), usize>
    where
        PairFriction: Stencil<D, Rest = PairFrictionRest>,
        Const<D>: StencilDim<D>,
    {
        let s = kinds.solve();
        let p = self.read();
        let n = K::count(&p);
        let friction = self.read_friction();
        let finite = |d: &Derivs<D>| {
            d.value.is_finite() && d.grad.iter().all(|v| v.is_finite()) && d.hess.iter().all(|v| v.is_finite())
        };
        for k in stencils {
            if k >= n {
                let (nodes, r) = &friction[k - n];
                let d = diff::evaluate(&PairFriction, &gather::<D>(q, nodes), r, backend, mode);
                if !finite(&d) {
                    return Err(k);
                }
                visit(k, d.value, d.grad.as_slice(), d.hess.as_slice());
                continue;
            }
            let Some(d) = kinds.derivs(&p, &s, q, k, mode) else {
                visit(k, 0.0, &zeros::<D>(), &ZERO_H[..D * D]);
                continue;
            };
            if !finite(&d) {
                return Err(k);
            }
            visit(k, d.value, d.grad.as_slice(), d.hess.as_slice());
        }
        Ok(())
    }

    /// The largest fraction of the update `dq` (m) from `q` that keeps every pair apart
    /// while the frame goes from `from` to `to` (straight): the smallest conservative time
    /// of impact over the candidates ([`PairKinds::toi`]), after a refresh that covers the
    /// whole motion. A swept search ([`PairKinds::SWEPT`]) first cuts an update whose
    /// relative motion exceeds [`SWEEP_LIMIT`] sheet sizes, or whose swept boxes give more
    /// than [`max_pairs`] pairs (halved until they do not): the fraction is then at most the
    /// cut, and the broad phase's memory stays bounded whatever the update. A non-finite
    /// update gives NaN (not a fraction: Newton fails).
    pub fn step_limit<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        q: &[f64],
        dq: &[f64],
        from: &F,
        to: &F,
    ) -> f64 {
        let m = max_motion(dq) + kinds.frame_move(from, to);
        if !m.is_finite() {
            return f64::NAN;
        }
        let mut cut = 1.0f64;
        if !self.covered(kinds, q, from, m) {
            if K::SWEPT {
                cut = self.sweep(kinds, q, dq, from);
            } else {
                self.refresh(kinds, q, None, from, m, usize::MAX);
            }
        }
        let p = self.read();
        let mut t = 1.0f64;
        for k in 0..K::count(&p) {
            t = t.min(kinds.toi(&p, k, q, dq, cut, from, to, t));
        }
        (cut * t).max(f64::MIN_POSITIVE)
    }

    /// Refresh along the update `dq` with swept boxes ([`PairSet::step_limit`]); the cut
    /// (fraction of `dq`) the candidates cover.
    fn sweep<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        q: &[f64],
        dq: &[f64],
        frame: &F,
    ) -> f64 {
        let (nodes, edges) = (&kinds.sheet().nodes, kinds.sheet().edges.len());
        let mut cut = 1.0f64;
        let mut path = Vec::new();
        let (_, relative) = centred(nodes, dq);
        let size = extent(nodes, q).max(kinds.reach_margin());
        if relative > SWEEP_LIMIT * size {
            cut = SWEEP_LIMIT * size / relative;
        }
        let bound = max_pairs(nodes.len(), edges);
        for halvings in 0.. {
            // Past MAX_SWEEP_HALVINGS the path is as short as the pairs at q alone allow.
            let max_pairs = if halvings < MAX_SWEEP_HALVINGS { bound } else { usize::MAX };
            let motion: &[f64] = if cut < 1.0 {
                path.clear();
                path.extend(dq.iter().map(|d| cut * d));
                &path
            } else {
                dq
            };
            if self.refresh(kinds, q, Some(motion), frame, kinds.reach_margin(), max_pairs) {
                break;
            }
            cut *= 0.5;
        }
        cut
    }

    /// Rebuild the friction stencils at the step's start `step` (its `start` positions, or
    /// `rest` if it has none; the frame at `frame`): every pair within `d_hat` there
    /// ([`PairKinds::search`] with margin 0), with its weights, normal and normal force
    /// `lambda = -kappa b'(gap)` ([`PairKinds::normal_force`]; edge-edge mollifiers left out)
    /// at the start state, friction coefficient `mu`, smoothing velocity `eps_v` (m/s); the
    /// origin of the relative motion `sum_i w_i y_v,i + v_frame / alpha`. The version
    /// changes if the stencils' nodes do.
    #[allow(clippy::too_many_arguments)]
    pub fn lag_friction<K: PairKinds<D, List = L, Frame = F>, const D: usize>(
        &self,
        kinds: &K,
        step: &StepData,
        rest: &[f64],
        frame: &F,
        kappa: f64,
        mu: f64,
        eps_v: f64,
    ) {
        let st = step;
        // The lagged state: the step's start, or a converged solve's state when the stepper
        // re-lags ([`crate::energy::StepData::lagged`]).
        let start = if st.lagged().len() == rest.len() { st.lagged() } else { rest };
        let d_hat = kinds.reach_margin();
        let c = kinds.search(start, None, frame, 0.0, usize::MAX).unwrap_or_default();
        let mut list = Vec::new();
        for k in 0..K::count(&c) {
            let Some(cp) = kinds.contact_point(&c, k, start, frame) else { continue };
            let (gap, w, n) = (cp.gap, cp.weights, cp.normal);
            if !(gap > 0.0 && gap < d_hat && n.iter().all(|v| v.is_finite())) {
                continue;
            }
            let lambda = kinds.normal_force(gap, kappa);
            let nodes = kinds.nodes(&c, k);
            let mut origin = [0.0; 3];
            if st.alpha > 0.0 && st.velocity_origin.len() == rest.len() {
                for (slot, &node) in nodes.iter().enumerate().take(D / 3) {
                    let o = st.velocity_origin_of(node);
                    for c in 0..3 {
                        origin[c] += w[slot] * o[c];
                    }
                }
                // The frame's velocity at the contact point (the sheet's closest point).
                let mut p = [0.0; 3];
                for (slot, &node) in nodes.iter().enumerate().take(D / 3) {
                    let x = &start[3 * node..3 * node + 3];
                    for c in 0..3 {
                        p[c] += w[slot] * x[c];
                    }
                }
                let v_frame = kinds.frame_velocity(p, st.time);
                for c in 0..3 {
                    origin[c] += v_frame[c] / st.alpha;
                }
            }
            let friction = super::friction::FrictionRest {
                weight: mu * lambda,
                alpha: st.alpha,
                origin,
                normal: [n.x, n.y, n.z],
                eps_v,
            };
            list.push((nodes, PairFrictionRest { weights: w, friction }));
        }
        let mut f = self.friction.write().unwrap_or_else(|e| e.into_inner());
        if f.len() != list.len() || f.iter().zip(&list).any(|(a, b)| a.0 != b.0) {
            self.version.fetch_add(1, Ordering::Relaxed);
        }
        *f = list;
    }

    /// The friction force (N, minus the friction potential's gradient) on the first
    /// `n_coords` coordinates of `q`.
    pub fn friction_force<const D: usize>(&self, q: &[f64], n_coords: usize, backend: Backend) -> Vec<f64>
    where
        PairFriction: Stencil<D, Rest = PairFrictionRest>,
        Const<D>: StencilDim<D>,
    {
        let mut g = vec![0.0; q.len()];
        for (n, r) in self.read_friction().iter() {
            let (_, gr) = diff::gradient(&PairFriction, &gather::<D>(q, n), r, backend);
            for i in 0..D {
                g[3 * n[i / 3] + i % 3] -= gr[i];
            }
        }
        g.truncate(n_coords);
        g
    }
}

/// The [`crate::energy::ElasticTerm`] methods every pair term shares, used inside `impl
/// ElasticTerm for ..` of a type implementing [`PairKinds<D>`] (`D` the literal) with fields
/// `pairs` (its [`PairSet`]), `name`, `backend` and `hessian_mode`: the settings
/// (`term_settings!(ad_only)`), `len`, `nodes_per_stencil`, `stencil_nodes`,
/// `pattern_version`, `prepare`, `stencil_energy`, `energy` (barriers and friction),
/// `stored_energy` (the barriers), `add_gradient`, `visit_derivatives` and `limits_steps`.
macro_rules! pair_term_methods {
    ($d:literal) => {
        $crate::energy::term_settings!(ad_only);
        fn len(&self) -> usize {
            self.pairs.stencil_count::<Self, $d>()
        }
        fn nodes_per_stencil(&self) -> usize {
            $d / 3
        }
        fn stencil_nodes(&self, k: usize) -> $crate::energy::StencilNodes {
            self.pairs.stencil_nodes(self, k)
        }
        fn pattern_version(&self) -> u64 {
            self.pairs.version()
        }
        fn prepare(&self, q: &[f64]) {
            let frame = $crate::contact::pairs::PairKinds::<$d>::frame(self);
            self.pairs.prepare(self, q, &frame);
        }
        fn stencil_energy(&self, q: &[f64], k: usize) -> f64 {
            self.pairs.stencil_energy(self, q, k)
        }
        fn energy(&self, q: &[f64]) -> f64 {
            self.stored_energy(q) + self.pairs.friction_energy::<$d>(q)
        }
        fn stored_energy(&self, q: &[f64]) -> f64 {
            self.prepare(q);
            self.pairs.barrier_energy(self, q)
        }
        fn add_gradient(&self, q: &[f64], grad: &mut [f64]) -> Result<f64, usize> {
            let frame = $crate::contact::pairs::PairKinds::<$d>::frame(self);
            self.pairs.add_gradient(self, q, &frame, grad, self.backend)
        }
        fn visit_derivatives(
            &self,
            q: &[f64],
            stencils: std::ops::Range<usize>,
            projection: $crate::energy::Projection,
            visit: &mut $crate::energy::StencilVisitor<'_>,
        ) -> Result<(), usize> {
            let mode = projection.mode_for(self.hessian_mode);
            self.pairs.visit_derivatives(self, q, stencils, mode, self.backend, visit)
        }
        fn limits_steps(&self) -> bool {
            true
        }
    };
}
pub(crate) use pair_term_methods;

/// Zeros for a pair beyond the reach (the largest stencil: 12 coordinates).
static ZERO_H: [f64; 144] = [0.0; 144];
