//! Triangle-mesh obstacles: a rigid triangle mesh read from a file (kind `obstacle` with
//! `shape = { kind = "mesh", file = "ground.obj" }`), static or moving by a profile, that
//! a sheet never passes through.
//!
//! The obstacle's vertices `o_v(t) = o_v + s(t)` (m; `s(t) = translation * profile(t)`
//! at the solve's time, [`crate::energy::StepData::time`]) are data, not unknowns. Three
//! kinds of IPC barrier stencils couple the sheet to it, each `kappa b(d - offset, d_hat)`
//! of the primitives' distance `d` minus `offset` (the sheet's half thickness by default,
//! as for the analytic shapes; [`super::barrier::barrier`], `kappa` in N/m):
//!
//! - node-face: a sheet node against an obstacle triangle (3 unknowns);
//! - face-node: an obstacle vertex against a sheet triangle (9 unknowns);
//! - edge-edge: a sheet edge against an obstacle edge (6 unknowns), multiplied by IPC's
//!   mollifier `e_k` of nearly parallel edges ([`super::distance::edge_edge_mollifier`],
//!   `eps_x` of the rest edges).
//!
//! The distances are [`super::distance`]'s closest-feature squared distances, generic over
//! the scalar (AD differentiates them). Each stencil is its own static size (`Stencil<3>`,
//! `<9>`, `<6>`, the obstacle's points in the rest data); the term hands them to the
//! assembler as 3-node stencils (a node-face stencil as `[p, p, p]`, an edge-edge one as
//! `[a0, a1, a1]`, the padding's derivatives zero), so one scatter layout serves all three
//! and nothing is allocated per stencil. As in IPC (Li et al. 2020) the barriers are summed
//! over pairs: a sheet node within `d_hat` of an obstacle edge is held by both triangles
//! there and by the edge-edge pairs, so near the obstacle's edges the contact is somewhat
//! stiffer than a smooth surface's (over a triangle's interior it is the plane's barrier).
//!
//! Candidates: pairs whose boxes come within `d_hat + offset + 2 m` (a uniform hash grid,
//! [`super::broad_phase::HashGrid`]) at the sheet's positions `q_ref` and the obstacle's
//! pose `s_ref`, valid while `|q - q_ref|_max + |s - s_ref| <= m`; refreshed by
//! [`ElasticTerm::prepare`] (margin `d_hat`) and by [`ElasticTerm::step_limit`] (margin the
//! update's largest node motion). The pair set, its refresh and coverage, the step limit's
//! loop, the derivative loops and the lagged friction list are [`super::pairs`]'s, shared
//! with self-contact; this file says what the obstacle's pairs are ([`PairKinds`]).
//!
//! Never through: [`ElasticTerm::step_limit`] is the smallest additive-CCD time of impact
//! ([`super::ccd::additive_toi_to`]) over the three pair types for the sheet's update, the
//! obstacle standing at its solve-time position: no update brings a pair's gap below
//! [`super::obstacle::SAFETY`]` min(gap_0, d_hat)`, so every accepted state has every gap >
//! 0 and no crossing. The rest sheet must be outside at `t = 0`: a pair at gap <= 0, a sheet
//! edge through an obstacle triangle or an obstacle edge through a sheet triangle, or (for a
//! closed obstacle) a sheet node inside it (winding number) is a build error naming the
//! primitives.
//!
//! Moving obstacles: the jump between solves is checked by the stepper with
//! [`ElasticTerm::path_limit`] (the same CCD with the obstacle's vertices moving by the
//! jump), after [`ElasticTerm::push_guess`] carried the sheet's nodes of every approached
//! pair within `d_hat` plus the jump along with the obstacle (such a pair keeps its
//! distance); a jump still not admissible fails the sub-step (it is halved).
//!
//! Flat features: an obstacle edge between two coplanar triangles (a face diagonal, a
//! tessellated plane) and a vertex whose edges are all such have no pairs: a sheet can
//! first touch a flat region only at one of its own nodes (node-face) or across the
//! region's boundary edges, so the pairs left are exact and a plane made of triangles
//! pushes as the analytic half-space does over its triangles' interiors (a node over a
//! shared edge or vertex is held by each triangle there).
//!
//! Spheres ([`ObstacleMesh::sphere`]): one vertex of radius R and no triangles: face-node
//! pairs only, their gap the distance minus R and the offset.
//!
//! Friction (`friction` = mu > 0): one lagged friction stencil per pair within `d_hat` at
//! the step's start ([`super::pair_friction`]), rebuilt by [`ElasticTerm::begin_solve`].

use super::adaptive::AdaptiveStiffness;
use super::barrier::barrier;
use super::barrier::barrier_slope;
use super::broad_phase::{Aabb, HashGrid};
use super::ccd::{PairKind, additive_toi_to};
use super::distance::{edge_edge_mollifier, mollifier_threshold, point_triangle_squared, segment_segment_squared};
use super::obstacle::{Motion, Pose, SAFETY, Stiffness};
use super::pairs::{ContactPoint, PairKinds, PairSet, Sheet};
use crate::diff::real::{Real, node};
use crate::diff::{self, Stencil};
use crate::energy::{Backend, Derivs, ElasticTerm, EnergyError, Field, HessianMode, StepHandle};
use crate::mesh::{Topology, TriMesh};
use nalgebra::{SVector, Vector3};

/// Rest data of a mesh-obstacle barrier: the obstacle's primitive at the solve's time and
/// the barrier's constants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshContactRest {
    /// The obstacle's points (m): a triangle's corners (node-face), the vertex in `[0]`
    /// (face-node), an edge's ends in `[0]`, `[1]` (edge-edge).
    pub points: [[f64; 3]; 3],
    /// Barrier stiffness kappa (N/m).
    pub kappa: f64,
    /// Barrier activation distance (m).
    pub d_hat: f64,
    /// Subtracted from the distance (m).
    pub offset: f64,
    /// Mollifier threshold (m^4; edge-edge only).
    pub eps_x: f64,
}

#[inline(always)]
fn point<T: Real>(p: [f64; 3]) -> Vector3<T> {
    Vector3::new(T::from_f64(p[0]), T::from_f64(p[1]), T::from_f64(p[2]))
}

/// `kappa b(sqrt(s) - offset)` (J) of a squared distance `s` (m^2); 0 beyond `d_hat`.
#[inline(always)]
fn gap_barrier<T: Real>(s: T, r: &MeshContactRest) -> T {
    let reach = r.d_hat + r.offset;
    if s.re() >= reach * reach {
        return T::zero();
    }
    if s.re() <= r.offset * r.offset {
        return T::from_f64(f64::INFINITY);
    }
    barrier(s.sqrt() - T::from_f64(r.offset), r.d_hat) * r.kappa
}

/// A sheet node (3 unknowns) against an obstacle triangle.
#[derive(Clone, Copy, Debug, Default)]
pub struct NodeFaceBarrier;

impl Stencil<3> for NodeFaceBarrier {
    type Rest = MeshContactRest;
    fn name(&self) -> &'static str {
        "obstacle_node_face"
    }
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 3>, r: &MeshContactRest) -> T {
        let t = r.points.map(point::<T>);
        gap_barrier(point_triangle_squared(&node(x, 0), [&t[0], &t[1], &t[2]]), r)
    }
}

/// An obstacle vertex against a sheet triangle (9 unknowns).
#[derive(Clone, Copy, Debug, Default)]
pub struct FaceNodeBarrier;

impl Stencil<9> for FaceNodeBarrier {
    type Rest = MeshContactRest;
    fn name(&self) -> &'static str {
        "obstacle_face_node"
    }
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 9>, r: &MeshContactRest) -> T {
        let (t0, t1, t2) = (node(x, 0), node(x, 1), node(x, 2));
        gap_barrier(point_triangle_squared(&point::<T>(r.points[0]), [&t0, &t1, &t2]), r)
    }
}

/// A sheet edge (6 unknowns) against an obstacle edge, with the mollifier.
#[derive(Clone, Copy, Debug, Default)]
pub struct EdgeEdgeObstacleBarrier;

impl Stencil<6> for EdgeEdgeObstacleBarrier {
    type Rest = MeshContactRest;
    fn name(&self) -> &'static str {
        "obstacle_edge_edge"
    }
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 6>, r: &MeshContactRest) -> T {
        let (a0, a1) = (node(x, 0), node(x, 1));
        let (b0, b1) = (point::<T>(r.points[0]), point::<T>(r.points[1]));
        let e = gap_barrier(segment_segment_squared([&a0, &a1], [&b0, &b1]), r);
        if e.re() == 0.0 || !e.re().is_finite() {
            return e;
        }
        e * edge_edge_mollifier([&a0, &a1], [&b0, &b1], r.eps_x)
    }
}

/// A rigid triangle mesh with its edges (m, at rest), its vertices optionally balls of a
/// radius (a sphere is one vertex of radius R and no triangles).
#[derive(Clone, Debug)]
pub struct ObstacleMesh {
    /// Vertices (m).
    pub vertices: Vec<[f64; 3]>,
    /// Triangles (0-based vertex indices).
    pub triangles: Vec<[usize; 3]>,
    /// Unique edges.
    pub edges: Vec<[usize; 2]>,
    /// True if every edge has two triangles (the mesh bounds a solid).
    pub closed: bool,
    /// The radius (m) of every vertex: the obstacle is the set within `radius` of its
    /// vertices (and of its triangles when `radius` is 0).
    pub radius: f64,
    /// Per edge: true if it is interior to a flat region (two coplanar triangles, the same
    /// way round): a sheet never touches it first, so it has no edge-edge pairs.
    pub flat_edges: Vec<bool>,
    /// Per vertex: true if every edge at it is flat (an interior vertex of a flat region):
    /// no face-node pairs.
    pub flat_vertices: Vec<bool>,
    /// What the vertices are called in messages ("obstacle vertex", "box corner", "the
    /// sphere's center").
    pub vertex_label: &'static str,
    /// The shape this mesh holds for (a sphere, a box, ...), if any: what outputs
    /// draw and reports name.
    pub analytic: Option<std::sync::Arc<dyn super::shapes::ObstacleShape>>,
}

impl ObstacleMesh {
    /// From a validated triangle mesh (consistent orientation is not needed).
    pub fn new(mesh: &TriMesh) -> Result<Self, EnergyError> {
        let topo = Topology::new(mesh).map_err(|e| EnergyError::Input {
            what: "shape.file".into(),
            message: format!("the obstacle mesh is not usable: {}", e.one_based()),
        })?;
        let closed = topo.edge_triangles.iter().all(|t| t.len() == 2);
        let normal = |t: usize| {
            let [a, b, c] = mesh.triangles[t].map(|v| mesh.positions[v]);
            (b - a).cross(&(c - a)).normalize()
        };
        let flat_edges: Vec<bool> = topo
            .edge_triangles
            .iter()
            .map(|ts| {
                ts.len() == 2 && {
                    let (n0, n1) = (normal(ts[0]), normal(ts[1]));
                    n0.dot(&n1) > 1.0 - 1e-12
                }
            })
            .collect();
        let mut flat_vertices = vec![true; mesh.positions.len()];
        let mut on_edge = vec![false; mesh.positions.len()];
        for (e, &flat) in topo.edges.iter().zip(&flat_edges) {
            for v in *e {
                on_edge[v] = true;
                flat_vertices[v] &= flat;
            }
        }
        for (f, e) in flat_vertices.iter_mut().zip(&on_edge) {
            *f &= *e;
        }
        Ok(Self {
            vertices: mesh.positions.iter().map(|p| [p.x, p.y, p.z]).collect(),
            triangles: mesh.triangles.clone(),
            edges: topo.edges,
            closed,
            radius: 0.0,
            flat_edges,
            flat_vertices,
            vertex_label: "obstacle vertex",
            analytic: None,
        })
    }

    /// A solid ball: one vertex at `center` (m) of radius `radius` (m), no triangles.
    pub fn sphere(center: [f64; 3], radius: f64) -> Self {
        Self {
            vertices: vec![center],
            triangles: Vec::new(),
            edges: Vec::new(),
            closed: false,
            radius,
            flat_edges: Vec::new(),
            flat_vertices: vec![false],
            vertex_label: "the sphere's center",
            analytic: None,
        }
    }

    /// The axis-aligned box with corners `min` and `max` (m) as its exact mesh: 8 corners,
    /// 12 outward triangles (the face diagonals flat).
    pub fn cuboid(min: [f64; 3], max: [f64; 3]) -> Result<Self, EnergyError> {
        let corner = |k: usize| {
            let pick = |c: usize| if k & (1 << c) == 0 { min[c] } else { max[c] };
            Vector3::new(pick(0), pick(1), pick(2))
        };
        // Each face counter-clockwise seen from outside.
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let triangles = quads.iter().flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]).collect();
        let mesh = TriMesh::new((0..8).map(corner).collect(), triangles)
            .map_err(|e| EnergyError::Input { what: "shape (box)".into(), message: e.to_string() })?;
        let mut m = Self::new(&mesh)?;
        m.vertex_label = "box corner";
        Ok(m)
    }

    /// The generalized winding number of the point `p` (m) about the mesh placed by
    /// `pose`: +-1 inside a closed, consistently oriented mesh, 0 outside.
    pub fn winding_number(&self, p: [f64; 3], pose: &Pose) -> f64 {
        let p = Vector3::from(pose.inverse_apply(p));
        let mut w = 0.0;
        for t in &self.triangles {
            let [a, b, c] = t.map(|v| Vector3::from(self.vertices[v]) - p);
            let (la, lb, lc) = (a.norm(), b.norm(), c.norm());
            let num = a.dot(&b.cross(&c));
            let den = la * lb * lc + a.dot(&b) * lc + b.dot(&c) * la + c.dot(&a) * lb;
            w += 2.0 * num.atan2(den);
        }
        w / (4.0 * std::f64::consts::PI)
    }
}

/// The settings of a mesh obstacle shared with the analytic shapes.
#[derive(Clone, Debug)]
pub struct MeshObstacleSettings {
    /// The motion (`None`: static).
    pub motion: Option<Motion>,
    /// Subtracted from the distance (m).
    pub offset: f64,
    /// Barrier activation distance (m).
    pub d_hat: f64,
    /// Barrier stiffness rule.
    pub stiffness: Stiffness,
    /// The adaptive factor on kappa ([`super::adaptive`]), raised between solves.
    pub adaptive: AdaptiveStiffness,
    /// Coulomb coefficient mu (1), >= 0 (0: frictionless).
    pub friction: f64,
    /// Smoothing velocity eps_v (m/s) of the friction, > 0.
    pub friction_velocity: f64,
}

/// A mesh obstacle's candidate pairs, in stencil order: node-face, face-node, edge-edge.
#[derive(Default)]
pub struct MeshPairs {
    /// `[sheet node, obstacle triangle]`.
    nf: Vec<[usize; 2]>,
    /// `[obstacle vertex, sheet triangle]`.
    fv: Vec<[usize; 2]>,
    /// `[sheet edge, obstacle edge]`.
    ee: Vec<[usize; 2]>,
    /// Mollifier threshold of each edge-edge pair (m^4).
    ee_eps: Vec<f64>,
}

/// Which pair a stencil is.
#[derive(Clone, Copy)]
enum Pair {
    NodeFace(usize, usize),
    FaceNode(usize, usize),
    EdgeEdge(usize, usize, f64),
}

impl MeshPairs {
    fn len(&self) -> usize {
        self.nf.len() + self.fv.len() + self.ee.len()
    }
    #[inline]
    fn get(&self, k: usize) -> Pair {
        let (a, b) = (self.nf.len(), self.nf.len() + self.fv.len());
        if k < a {
            Pair::NodeFace(self.nf[k][0], self.nf[k][1])
        } else if k < b {
            Pair::FaceNode(self.fv[k - a][0], self.fv[k - a][1])
        } else {
            let j = k - b;
            Pair::EdgeEdge(self.ee[j][0], self.ee[j][1], self.ee_eps[j])
        }
    }
}

/// The mesh-obstacle term (module docs).
pub struct MeshObstacleTerm {
    name: String,
    backend: Backend,
    hessian_mode: HessianMode,
    obstacle: ObstacleMesh,
    settings: MeshObstacleSettings,
    /// The sheet: rest positions (m, for the mollifier thresholds), nodes, edges, triangles.
    sheet: Sheet,
    step: StepHandle,
    /// The candidate pairs and the friction stencils of the solve (lagged at its start,
    /// [`super::pair_friction`]; stencils `pairs..` of the term).
    pairs: PairSet<MeshPairs, Pose>,
}

#[inline]
fn p3(q: &[f64], n: usize) -> [f64; 3] {
    [q[3 * n], q[3 * n + 1], q[3 * n + 2]]
}

/// Local derivatives of `N` coordinates (the first `N / 3` of the 3 slots) in the
/// 9-coordinate layout.
#[inline]
fn embed<const N: usize>(d: &Derivs<N>) -> Derivs<9> {
    let mut out = Derivs::<9>::zeros();
    out.value = d.value;
    for a in 0..N {
        out.grad[a] = d.grad[a];
        for b in 0..N {
            out.hess[(a, b)] = d.hess[(a, b)];
        }
    }
    out
}

/// A gradient of `N` coordinates (the first `N / 3` of the 3 slots) in the 9-coordinate
/// layout.
#[inline]
fn padded<const N: usize>((e, g): (f64, SVector<f64, N>)) -> (f64, SVector<f64, 9>) {
    (e, SVector::from_fn(|i, _| if i < N { g[i] } else { 0.0 }))
}

/// The first `N / 3` nodes of `n` gathered from `q` (m).
#[inline]
fn gather<const N: usize>(q: &[f64], n: &[usize; 3]) -> SVector<f64, N> {
    SVector::from_fn(|i, _| q[3 * n[i / 3] + i % 3])
}

impl MeshObstacleTerm {
    /// The term between the sheet (rest positions `rest`, m; its `edges` and `triangles`)
    /// and `obstacle`, reading the solve's time and dt from `step`.
    pub fn new(
        obstacle: ObstacleMesh,
        settings: MeshObstacleSettings,
        rest: Vec<f64>,
        edges: Vec<[usize; 2]>,
        triangles: Vec<[usize; 3]>,
        step: &StepHandle,
    ) -> Self {
        let term = Self {
            name: "obstacle".into(),
            backend: Backend::Ad,
            hessian_mode: HessianMode::Exact,
            obstacle,
            settings,
            sheet: Sheet::new(rest, edges, triangles),
            step: step.clone(),
            pairs: PairSet::new(Pose::identity()),
        };
        let q = term.sheet.rest.clone();
        term.pairs.refresh(&term, &q, None, &term.pose(0.0), term.settings.d_hat, usize::MAX);
        term
    }

    /// The obstacle mesh (at rest).
    pub fn obstacle(&self) -> &ObstacleMesh {
        &self.obstacle
    }

    /// The settings (motion, offset, d_hat, stiffness).
    pub fn settings(&self) -> &MeshObstacleSettings {
        &self.settings
    }

    /// The obstacle's placement at time `t` (s).
    pub fn pose(&self, t: f64) -> Pose {
        self.settings.motion.as_ref().map_or(Pose::identity(), |m| m.pose(t))
    }

    /// The obstacle's vertices (m) at time `t` (s), 3 per vertex.
    pub fn vertices_at(&self, t: f64) -> Vec<f64> {
        let pose = self.pose(t);
        self.obstacle.vertices.iter().flat_map(|v| pose.apply(*v)).collect()
    }

    /// How often the candidates were searched and how often the stencil list changed.
    pub fn refresh_counts(&self) -> (usize, u64) {
        self.pairs.refresh_counts()
    }

    /// The number of node-face, face-node and edge-edge candidates now.
    pub fn candidate_counts(&self) -> [usize; 3] {
        let p = self.read();
        [p.nf.len(), p.fv.len(), p.ee.len()]
    }

    /// The smallest gap (m, distance minus offset) over every pair of sheet and obstacle
    /// primitives within `d_hat` at sheet positions `q` and time `t` (s), `None` if no pair
    /// is that close: the barrier's argument, > 0 at every admissible state.
    pub fn smallest_gap(&self, q: &[f64], t: f64) -> Option<f64> {
        let pose = self.pose(t);
        let c = self.search(q, pose, self.reach());
        let mut g = f64::INFINITY;
        for k in 0..c.len() {
            let pair = c.get(k);
            let r = self.rest_of(pair, pose, 0.0);
            g = crate::solve::min_nan(g, self.squared_distance(pair, q, &r).sqrt() - r.offset);
        }
        (g < self.settings.d_hat || g.is_nan()).then_some(g)
    }

    /// The distance (m) below which a pair is within the barrier's reach, plus `d_hat`:
    /// the offset and the vertices' radius.
    fn reach(&self) -> f64 {
        self.settings.d_hat + self.settings.offset
    }

    /// What is subtracted from the pair's distance (m) for its gap: the offset, plus the
    /// vertices' radius for a face-node pair.
    #[inline]
    fn pair_offset(&self, pair: Pair) -> f64 {
        match pair {
            Pair::FaceNode(..) => self.settings.offset + self.obstacle.radius,
            _ => self.settings.offset,
        }
    }

    fn read(&self) -> super::pairs::Pairs<'_, MeshPairs, Pose> {
        self.pairs.read()
    }

    /// The boxes (m) of the sheet's nodes, edges and triangles at `q` and of the obstacle's
    /// vertices, edges and triangles placed by `pose`, inflated by `r`.
    fn boxes(&self, q: &[f64], pose: Pose, r: f64) -> [Vec<Aabb>; 6] {
        let obox = |vs: &[usize]| {
            let mut b = Aabb::EMPTY;
            for &v in vs {
                b.grow(&pose.apply(self.obstacle.vertices[v]));
            }
            b.inflated(r)
        };
        let sbox = |ns: &[usize]| Aabb::of_nodes(ns, q, None, r);
        [
            self.sheet.nodes.iter().map(|&n| sbox(&[n])).collect(),
            self.sheet.edges.iter().map(|e| sbox(e)).collect(),
            self.sheet.triangles.iter().map(|t| sbox(t)).collect(),
            (0..self.obstacle.vertices.len()).map(|v| obox(&[v]).inflated(self.obstacle.radius)).collect(),
            self.obstacle.edges.iter().map(|e| obox(e)).collect(),
            self.obstacle.triangles.iter().map(|t| obox(t)).collect(),
        ]
    }

    /// Every pair whose boxes (sheet at `q`, obstacle placed by `pose`) come within
    /// `radius` (m).
    fn search(&self, q: &[f64], pose: Pose, radius: f64) -> MeshPairs {
        let [nodes, edges, tris, overts, oedges, otris] = self.boxes(q, pose, 0.5 * radius);
        let min_cell = radius.max(f64::MIN_POSITIVE);
        let nf = box_pairs(&nodes, &otris, min_cell).into_iter().map(|[i, t]| [self.sheet.nodes[i], t]).collect();
        let ob = &self.obstacle;
        let ee: Vec<[usize; 2]> =
            box_pairs(&edges, &oedges, min_cell).into_iter().filter(|p| !ob.flat_edges[p[1]]).collect();
        let fv = box_pairs(&overts, &tris, min_cell).into_iter().filter(|p| !ob.flat_vertices[p[0]]).collect();
        let r = &self.sheet.rest;
        let v = |n: usize| Vector3::new(r[3 * n], r[3 * n + 1], r[3 * n + 2]);
        let o = |n: usize| Vector3::from(self.obstacle.vertices[n]);
        let ee_eps = ee
            .iter()
            .map(|[a, b]| {
                let (ea, eb) = (self.sheet.edges[*a], self.obstacle.edges[*b]);
                mollifier_threshold([&v(ea[0]), &v(ea[1])], [&o(eb[0]), &o(eb[1])])
            })
            .collect();
        MeshPairs { nf, fv, ee, ee_eps }
    }

    /// The solve's obstacle pose (m) and kappa (N/m).
    fn solve_data(&self) -> (Pose, f64) {
        let st = self.step.read();
        let kappa = self.settings.stiffness.kappa(self.settings.d_hat, st.dt) * self.settings.adaptive.factor();
        (self.pose(st.time), kappa)
    }

    fn rest_of(&self, pair: Pair, pose: Pose, kappa: f64) -> MeshContactRest {
        let o = |v: usize| pose.apply(self.obstacle.vertices[v]);
        let (points, eps_x) = match pair {
            Pair::NodeFace(_, t) => (self.obstacle.triangles[t].map(o), 0.0),
            Pair::FaceNode(v, _) => ([o(v), [0.0; 3], [0.0; 3]], 0.0),
            Pair::EdgeEdge(_, e, eps) => {
                let e = self.obstacle.edges[e];
                ([o(e[0]), o(e[1]), [0.0; 3]], eps)
            }
        };
        MeshContactRest { points, kappa, d_hat: self.settings.d_hat, offset: self.pair_offset(pair), eps_x }
    }

    fn nodes_of(&self, pair: Pair) -> [usize; 3] {
        match pair {
            Pair::NodeFace(p, _) => [p; 3],
            Pair::FaceNode(_, t) => self.sheet.triangles[t],
            Pair::EdgeEdge(a, _, _) => {
                let e = self.sheet.edges[a];
                [e[0], e[1], e[1]]
            }
        }
    }

    fn value(&self, pair: Pair, q: &[f64], r: &MeshContactRest) -> f64 {
        let n = self.nodes_of(pair);
        match pair {
            Pair::NodeFace(..) => NodeFaceBarrier.energy(&gather(q, &n), r),
            Pair::FaceNode(..) => FaceNodeBarrier.energy(&gather(q, &n), r),
            Pair::EdgeEdge(..) => EdgeEdgeObstacleBarrier.energy(&gather(q, &n), r),
        }
    }

    /// True if the pair at `q` is within the barrier's reach `d_hat` (of the gap).
    fn within_reach(&self, pair: Pair, q: &[f64], r: &MeshContactRest) -> bool {
        let reach = r.d_hat + r.offset;
        self.squared_distance(pair, q, r) < reach * reach
    }

    /// The pair's squared distance (m^2) at `q`.
    fn squared_distance(&self, pair: Pair, q: &[f64], r: &MeshContactRest) -> f64 {
        let s = |n: usize| Vector3::from(p3(q, n));
        let o = |k: usize| Vector3::from(r.points[k]);
        match pair {
            Pair::NodeFace(p, _) => point_triangle_squared(&s(p), [&o(0), &o(1), &o(2)]),
            Pair::FaceNode(_, t) => {
                let t = self.sheet.triangles[t];
                point_triangle_squared(&o(0), [&s(t[0]), &s(t[1]), &s(t[2])])
            }
            Pair::EdgeEdge(a, _, _) => {
                let e = self.sheet.edges[a];
                segment_segment_squared([&s(e[0]), &s(e[1])], [&o(0), &o(1)])
            }
        }
    }

    /// Energy, gradient and Hessian of a pair in the 9-coordinate layout; `None` if beyond
    /// `d_hat`.
    fn pair_derivs(&self, pair: Pair, q: &[f64], r: &MeshContactRest, mode: HessianMode) -> Option<Derivs<9>> {
        let (n, b) = (self.nodes_of(pair), self.backend);
        self.within_reach(pair, q, r).then(|| match pair {
            Pair::NodeFace(..) => embed(&diff::evaluate(&NodeFaceBarrier, &gather(q, &n), r, b, mode)),
            Pair::FaceNode(..) => diff::evaluate(&FaceNodeBarrier, &gather(q, &n), r, b, mode),
            Pair::EdgeEdge(..) => embed(&diff::evaluate(&EdgeEdgeObstacleBarrier, &gather(q, &n), r, b, mode)),
        })
    }

    /// Energy and gradient of a pair in the 9-coordinate layout; `None` if beyond `d_hat`.
    fn pair_gradient(&self, pair: Pair, q: &[f64], r: &MeshContactRest) -> Option<(f64, SVector<f64, 9>)> {
        let (n, b) = (self.nodes_of(pair), self.backend);
        self.within_reach(pair, q, r).then(|| match pair {
            Pair::NodeFace(..) => padded(diff::gradient(&NodeFaceBarrier, &gather(q, &n), r, b)),
            Pair::FaceNode(..) => diff::gradient(&FaceNodeBarrier, &gather(q, &n), r, b),
            Pair::EdgeEdge(..) => padded(diff::gradient(&EdgeEdgeObstacleBarrier, &gather(q, &n), r, b)),
        })
    }

    /// The pair's 4 points at `q` and their motions, the sheet's `dq` and the obstacle's
    /// from `pose` to `to` (straight), in the CCD's order (point-triangle `[p, t0, t1, t2]`, edge-edge
    /// `[a0, a1, b0, b1]`).
    fn ccd_points(
        &self,
        pair: Pair,
        q: &[f64],
        dq: &[f64],
        pose: Pose,
        to: Pose,
    ) -> (PairKind, [Vector3<f64>; 4], [Vector3<f64>; 4]) {
        let s = |n: usize| Vector3::from(p3(q, n));
        let d = |n: usize| Vector3::from(p3(dq, n));
        let o = |v: usize| Vector3::from(pose.apply(self.obstacle.vertices[v]));
        let z = |v: usize| Vector3::from(to.apply(self.obstacle.vertices[v])) - o(v);
        match pair {
            Pair::NodeFace(p, t) => {
                let t = self.obstacle.triangles[t];
                (PairKind::PointTriangle, [s(p), o(t[0]), o(t[1]), o(t[2])], [d(p), z(t[0]), z(t[1]), z(t[2])])
            }
            Pair::FaceNode(v, t) => {
                let t = self.sheet.triangles[t];
                (PairKind::PointTriangle, [o(v), s(t[0]), s(t[1]), s(t[2])], [z(v), d(t[0]), d(t[1]), d(t[2])])
            }
            Pair::EdgeEdge(a, b, _) => {
                let (a, b) = (self.sheet.edges[a], self.obstacle.edges[b]);
                (PairKind::EdgeEdge, [s(a[0]), s(a[1]), o(b[0]), o(b[1])], [d(a[0]), d(a[1]), z(b[0]), z(b[1])])
            }
        }
    }

    /// Check that the sheet at `q` is admissible against the obstacle at time `t` (s):
    /// every gap > 0, no sheet edge through an obstacle triangle or obstacle edge through a
    /// sheet triangle, no sheet node inside a closed obstacle. `Err` names the primitives
    /// (nodes, edges, triangles 0-based in the sheet, 1-based in the obstacle file).
    pub fn check_admissible(&self, q: &[f64], t: f64) -> Result<(), EnergyError> {
        let pose = self.pose(t);
        let bad = |what: String, value: f64, expected: &str| EnergyError::InvalidParameter {
            what,
            value,
            expected: expected.into(),
        };
        let c = self.search(q, pose, self.reach());
        for k in 0..c.len() {
            let pair = c.get(k);
            let r = self.rest_of(pair, pose, 0.0);
            let gap = self.squared_distance(pair, q, &r).sqrt() - r.offset;
            if gap.is_nan() || gap <= 0.0 {
                let what = match pair {
                    Pair::NodeFace(p, tri) => format!("gap (m) of sheet node {p} to obstacle triangle {}", tri + 1),
                    Pair::FaceNode(v, tri) => {
                        let which = if self.obstacle.vertices.len() == 1 {
                            self.obstacle.vertex_label.to_string()
                        } else {
                            format!("{} {}", self.obstacle.vertex_label, v + 1)
                        };
                        format!("gap (m) of {which} to sheet triangle {tri} {:?}", self.sheet.triangles[tri])
                    }
                    Pair::EdgeEdge(a, b, _) => format!(
                        "gap (m) of sheet edge {:?} to obstacle edge ({}, {})",
                        self.sheet.edges[a],
                        self.obstacle.edges[b][0] + 1,
                        self.obstacle.edges[b][1] + 1
                    ),
                };
                return Err(bad(
                    format!("{what} at t = {t} s"),
                    gap,
                    &format!(
                        "> 0: the sheet must start outside the obstacle (offset {} m included)",
                        self.settings.offset
                    ),
                ));
            }
        }
        // Crossings without a close pair: an edge through a triangle's interior.
        let [_, edges, tris, _, oedges, otris] = self.boxes(q, pose, 0.0);
        let o = |v: usize| Vector3::from(pose.apply(self.obstacle.vertices[v]));
        let s = |n: usize| Vector3::from(p3(q, n));
        for [e, tri] in box_pairs(&oedges, &tris, f64::MIN_POSITIVE) {
            let (e, st) = (self.obstacle.edges[e], self.sheet.triangles[tri]);
            if segment_crosses_triangle(&o(e[0]), &o(e[1]), [&s(st[0]), &s(st[1]), &s(st[2])]) {
                return Err(EnergyError::Input {
                    what: format!(
                        "obstacle edge ({}, {}) through sheet triangle {tri} {st:?} at t = {t} s",
                        e[0] + 1,
                        e[1] + 1
                    ),
                    message: CROSSING.into(),
                });
            }
        }
        for [e, tri] in box_pairs(&edges, &otris, f64::MIN_POSITIVE) {
            let (e, ot) = (self.sheet.edges[e], self.obstacle.triangles[tri]);
            if segment_crosses_triangle(&s(e[0]), &s(e[1]), [&o(ot[0]), &o(ot[1]), &o(ot[2])]) {
                return Err(EnergyError::Input {
                    what: format!("sheet edge {e:?} through obstacle triangle {} at t = {t} s", tri + 1),
                    message: CROSSING.into(),
                });
            }
        }
        if self.obstacle.closed {
            for &n in &self.sheet.nodes {
                let w = self.obstacle.winding_number(p3(q, n), &pose);
                if w.abs() > 0.5 {
                    let x = p3(q, n);
                    return Err(bad(
                        format!(
                            "winding number of sheet node {n} at ({}, {}, {}) m about the closed obstacle at t = {t} s",
                            x[0], x[1], x[2]
                        ),
                        w,
                        "0: the sheet must start outside the obstacle",
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The term of `obstacle` (a mesh, a sphere or a box, [`ObstacleMesh`]) against the sheet
/// of `ctx`, checked admissible at t = 0 ([`MeshObstacleTerm::check_admissible`]).
pub fn build_from(
    obstacle: ObstacleMesh,
    settings: MeshObstacleSettings,
    ctx: &crate::energy::TermContext<'_>,
) -> Result<MeshObstacleTerm, EnergyError> {
    let term = MeshObstacleTerm::new(
        obstacle,
        settings,
        ctx.mesh.dofs(),
        ctx.topology.edges.clone(),
        ctx.mesh.triangles.clone(),
        ctx.step,
    );
    term.check_admissible(&ctx.mesh.dofs(), 0.0)?;
    Ok(term)
}

/// True if the segment `p q` meets the triangle `t` (m), touching included: the segment's
/// ends on opposite sides of (or on) the triangle's plane and the crossing point inside the
/// triangle (signed volumes).
pub fn segment_crosses_triangle(p: &Vector3<f64>, q: &Vector3<f64>, t: [&Vector3<f64>; 3]) -> bool {
    let vol =
        |a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>| (b - a).dot(&(c - a).cross(&(d - a)));
    let (sp, sq) = (vol(t[0], t[1], t[2], p), vol(t[0], t[1], t[2], q));
    if (sp > 0.0 && sq > 0.0) || (sp < 0.0 && sq < 0.0) || (sp == 0.0 && sq == 0.0) {
        return false;
    }
    let s = [vol(p, q, t[0], t[1]), vol(p, q, t[1], t[2]), vol(p, q, t[2], t[0])];
    s.iter().all(|&v| v >= 0.0) || s.iter().all(|&v| v <= 0.0)
}

/// Every pair `[i, j]` of a box `a[i]` overlapping a box `b[j]`, sorted: a hash grid
/// ([`HashGrid`], cells at least `min_cell`) over the set with the larger boxes, so that
/// each query of the other set covers at most 2 cells per axis.
pub fn box_pairs(a: &[Aabb], b: &[Aabb], min_cell: f64) -> Vec<[usize; 2]> {
    let extent = |s: &[Aabb]| {
        s.iter()
            .map(|x| (0..3).map(|c| x.max[c] - x.min[c]).fold(0.0, crate::solve::max_nan))
            .fold(0.0, crate::solve::max_nan)
    };
    let swap = extent(a) > extent(b);
    let (grid_set, queries) = if swap { (a, b) } else { (b, a) };
    let grid = HashGrid::new(grid_set, min_cell);
    let (mut out, mut seen) = (Vec::new(), Vec::new());
    for (i, bi) in queries.iter().enumerate() {
        seen.clear();
        grid.query(bi, |j| seen.push(j));
        seen.sort_unstable();
        seen.dedup();
        for &j in seen.iter().filter(|&&j| bi.overlaps(&grid_set[j])) {
            out.push(if swap { [j, i] } else { [i, j] });
        }
    }
    if swap {
        out.sort_unstable();
    }
    out
}

const CROSSING: &str = "a crossing: the sheet must start intersection-free";

impl MeshObstacleTerm {
    /// The pair's distance (m) at `q`, its closest point's weights on the pair's three node
    /// slots and the unit normal from the obstacle's closest point to the sheet's, with the
    /// obstacle shifted by `pose` (m): by forward AD of the squared distance in the sheet's
    /// coordinates and the obstacle's pose (`d(d^2)/dx_i = 2 w_i d n`, `d(d^2)/ds = -2 d n`).
    fn closest(&self, pair: Pair, q: &[f64], pose: Pose) -> (f64, [f64; 3], Vector3<f64>) {
        use crate::diff::forward::Dual1;
        type D = Dual1<12>;
        let nodes = self.nodes_of(pair);
        let s = |slot: usize| {
            let x = p3(q, nodes[slot]);
            Vector3::new(D::variable(x[0], 3 * slot), D::variable(x[1], 3 * slot + 1), D::variable(x[2], 3 * slot + 2))
        };
        let var = Vector3::new(D::variable(0.0, 9), D::variable(0.0, 10), D::variable(0.0, 11));
        let o = |v: usize| point::<D>(pose.apply(self.obstacle.vertices[v])) + var;
        let d2: D = match pair {
            Pair::NodeFace(_, t) => {
                let t = self.obstacle.triangles[t];
                point_triangle_squared(&s(0), [&o(t[0]), &o(t[1]), &o(t[2])])
            }
            Pair::FaceNode(v, _) => point_triangle_squared(&o(v), [&s(0), &s(1), &s(2)]),
            Pair::EdgeEdge(_, f, _) => {
                let f = self.obstacle.edges[f];
                segment_segment_squared([&s(0), &s(1)], [&o(f[0]), &o(f[1])])
            }
        };
        let d = d2.re.sqrt();
        let n = Vector3::new(d2.g[9], d2.g[10], d2.g[11]) / (-2.0 * d);
        let mut w = [0.0; 3];
        for (slot, w) in w.iter_mut().enumerate() {
            *w = Vector3::new(d2.g[3 * slot], d2.g[3 * slot + 1], d2.g[3 * slot + 2]).dot(&n) / (2.0 * d);
        }
        // The padding slots (a node-face pair's [p, p, p], an edge-edge pair's [a0, a1, a1])
        // repeat a node: its weight is the first slot's.
        match pair {
            Pair::NodeFace(..) => w = [1.0, 0.0, 0.0],
            Pair::EdgeEdge(..) => w[2] = 0.0,
            Pair::FaceNode(..) => {}
        }
        (d, w, n)
    }

    /// Rebuild the friction stencils from the step's lagged state
    /// ([`crate::energy::StepData::lagged`]: its start, or a converged solve's state):
    /// the obstacle at the solve's time ([`PairSet::lag_friction`]).
    fn lag_friction(&self) {
        let st = self.step.read();
        let (pose, kappa) = (self.pose(st.time), self.settings.stiffness.kappa(self.settings.d_hat, st.dt));
        let kappa = kappa * self.settings.adaptive.factor();
        let (mu, eps_v) = (self.settings.friction, self.settings.friction_velocity);
        self.pairs.lag_friction(self, &st, &self.sheet.rest, &pose, kappa, mu, eps_v);
    }
}

impl PairKinds<9> for MeshObstacleTerm {
    type List = MeshPairs;
    type Frame = Pose;
    type Solve = (Pose, f64);
    const SWEPT: bool = false;

    fn sheet(&self) -> &Sheet {
        &self.sheet
    }
    fn frame(&self) -> Pose {
        self.solve_data().0
    }
    fn reach_margin(&self) -> f64 {
        self.settings.d_hat
    }
    fn frame_move(&self, a: &Pose, b: &Pose) -> f64 {
        a.largest_move(b, &self.obstacle.vertices)
    }
    fn count(list: &MeshPairs) -> usize {
        list.len()
    }
    fn same(a: &MeshPairs, b: &MeshPairs) -> bool {
        a.nf == b.nf && a.fv == b.fv && a.ee == b.ee
    }
    fn nodes(&self, list: &MeshPairs, k: usize) -> [usize; 4] {
        let n = self.nodes_of(list.get(k));
        [n[0], n[1], n[2], n[2]]
    }
    /// Every pair whose boxes come within `d_hat + offset + 2 margin` (at `q`: the search is
    /// not swept).
    fn search(&self, q: &[f64], _: Option<&[f64]>, pose: &Pose, margin: f64, _: usize) -> Option<MeshPairs> {
        let s = &self.settings;
        Some(self.search(q, *pose, s.d_hat + s.offset + 2.0 * margin))
    }
    fn solve(&self) -> (Pose, f64) {
        self.solve_data()
    }
    fn value(&self, p: &MeshPairs, &(pose, kappa): &(Pose, f64), q: &[f64], k: usize) -> f64 {
        let pair = p.get(k);
        self.value(pair, q, &self.rest_of(pair, pose, kappa))
    }
    fn gradient(
        &self,
        p: &MeshPairs,
        &(pose, kappa): &(Pose, f64),
        q: &[f64],
        k: usize,
    ) -> Option<(f64, SVector<f64, 9>)> {
        let pair = p.get(k);
        self.pair_gradient(pair, q, &self.rest_of(pair, pose, kappa))
    }
    fn derivs(
        &self,
        p: &MeshPairs,
        &(pose, kappa): &(Pose, f64),
        q: &[f64],
        k: usize,
        mode: HessianMode,
    ) -> Option<Derivs<9>> {
        let pair = p.get(k);
        self.pair_derivs(pair, q, &self.rest_of(pair, pose, kappa), mode)
    }
    /// Additive CCD to a gap of [`SAFETY`]` min(gap_0, d_hat)`; a pair not admissible
    /// already is left to the energy.
    fn toi(&self, p: &MeshPairs, k: usize, q: &[f64], dq: &[f64], cut: f64, pose: &Pose, to: &Pose, t: f64) -> f64 {
        let pair = p.get(k);
        let offset = self.pair_offset(pair);
        let (kind, x, dx) = self.ccd_points(pair, q, dq, *pose, *to);
        let d0 = match kind {
            PairKind::PointTriangle => point_triangle_squared(&x[0], [&x[1], &x[2], &x[3]]),
            PairKind::EdgeEdge => segment_segment_squared([&x[0], &x[1]], [&x[2], &x[3]]),
        }
        .sqrt();
        let gap0 = d0 - offset;
        if gap0.is_nan() || gap0 <= 0.0 {
            return t; // not admissible already: the energy says so
        }
        let dx = dx.map(|d| cut * d);
        additive_toi_to(kind, &x, &dx, t, offset, SAFETY * gap0.min(self.settings.d_hat))
    }
    fn contact_point(&self, p: &MeshPairs, k: usize, q: &[f64], pose: &Pose) -> Option<ContactPoint> {
        let pair = p.get(k);
        let (d, w, n) = self.closest(pair, q, *pose);
        Some(ContactPoint { distance: d, gap: d - self.pair_offset(pair), weights: [w[0], w[1], w[2], 0.0], normal: n })
    }
    fn normal_force(&self, gap: f64, kappa: f64) -> f64 {
        -kappa * barrier_slope(gap, self.settings.d_hat)
    }
    /// The obstacle's velocity at the contact point (the sheet's closest point).
    fn frame_velocity(&self, p: [f64; 3], t: f64) -> [f64; 3] {
        self.settings.motion.as_ref().map_or([0.0; 3], |m| m.point_velocity(p, t))
    }
}

impl ElasticTerm for MeshObstacleTerm {
    super::pairs::pair_term_methods!(9);
    fn depends_on_step(&self) -> bool {
        true
    }
    /// The adaptive stiffness ([`super::adaptive`]) on the smallest gap at the solve's start.
    /// With friction, then the friction stencils lagged at the step's start.
    fn begin_solve(&self, q: &[f64]) -> bool {
        let gap = self.smallest_gap(q, self.step.read().time).unwrap_or(f64::INFINITY);
        let changed = self.settings.adaptive.begin_solve(gap, self.settings.d_hat);
        if self.settings.friction > 0.0 {
            self.lag_friction();
        }
        changed
    }
    fn adaptive_stiffness(&self) -> Option<&AdaptiveStiffness> {
        Some(&self.settings.adaptive)
    }
    /// The friction stencils re-lagged at [`crate::energy::StepData::lagged`], and the
    /// change of their weights.
    fn update_lag(&self, _previous: &[f64]) -> Option<f64> {
        (self.settings.friction > 0.0).then(|| self.pairs.update_lag(|| self.lag_friction()))
    }
    /// The barriers' gradient at `q` while the stiffness is to be balanced ([`super::adaptive`]).
    fn balance_gradient(&self, q: &[f64], grad: &mut [f64]) -> bool {
        super::adaptive::barrier_gradient_for_balance(&self.settings.adaptive, grad, |g| {
            self.prepare(q);
            self.pairs.add_barrier_gradient(self, q, g).is_ok()
        })
    }
    fn obstacle(&self) -> Option<super::surface::ObstacleView<'_>> {
        let (o, s) = (&self.obstacle, &self.settings);
        let shape: &dyn super::shapes::ObstacleShape = match &o.analytic {
            Some(shape) => shape.as_ref(),
            None => o,
        };
        Some(super::surface::ObstacleView {
            shape,
            motion: s.motion.as_ref(),
            d_hat: s.d_hat,
            offset: s.offset,
            stiffness: s.stiffness,
            friction: (s.friction > 0.0).then_some((s.friction, s.friction_velocity)),
        })
    }
    /// [`MeshObstacleTerm::check_admissible`] at the start's time `t` (issue 22 item 4).
    fn check_start(&self, q: &[f64], t: f64) -> Result<(), EnergyError> {
        self.check_admissible(q, t)
    }
    /// `contact_force` (N, point data: minus the barriers' gradient), `friction_force` (N,
    /// with friction) and `min_gap` (m, cell data: the smallest gap of the pairs of the
    /// triangle itself, its edges and its nodes, capped at `d_hat`).
    fn output_fields(&self, q: &[f64], triangles: &[[usize; 3]]) -> Vec<Field> {
        self.prepare(q);
        let n_nodes = self.sheet.rest.len() / 3;
        let mut force = vec![0.0; q.len()];
        let barrier_ok = self.pairs.add_barrier_gradient(self, q, &mut force).is_ok();
        let force: Vec<f64> = force[..3 * n_nodes].iter().map(|g| if barrier_ok { -g } else { 0.0 }).collect();
        let friction_force =
            (self.settings.friction > 0.0).then(|| self.pairs.friction_force::<9>(q, 3 * n_nodes, self.backend));
        let (pose, kappa) = self.solve_data();
        let d_hat = self.settings.d_hat;
        let mut node_gap = vec![d_hat; self.sheet.rest.len() / 3];
        let mut tri_gap = vec![d_hat; self.sheet.triangles.len()];
        let p = self.read();
        for k in 0..p.len() {
            let pair = p.get(k);
            let r = self.rest_of(pair, pose, kappa);
            let g = (self.squared_distance(pair, q, &r).sqrt() - r.offset).min(d_hat);
            match pair {
                Pair::NodeFace(n, _) => node_gap[n] = node_gap[n].min(g),
                Pair::FaceNode(_, t) => tri_gap[t] = tri_gap[t].min(g),
                Pair::EdgeEdge(e, _, _) => {
                    for n in self.sheet.edges[e] {
                        node_gap[n] = node_gap[n].min(g);
                    }
                }
            }
        }
        // The sheet's own triangles carry the face-node gaps; `triangles` are the mesh's.
        let own = triangles.len() == tri_gap.len();
        let min_gap = triangles.iter().enumerate().map(|(i, t)| {
            let g = t.iter().map(|&v| node_gap.get(v).copied().unwrap_or(d_hat)).fold(d_hat, f64::min);
            let g = if own { g.min(tri_gap[i]) } else { g };
            if g.is_nan() { 0.0 } else { g }
        });
        let mut fields = vec![Field::nodal_force("contact_force", force)];
        if let Some(f) = friction_force {
            fields.push(Field::nodal_force("friction_force", f));
        }
        fields.push(Field::min_gap(min_gap.collect()));
        fields
    }
    /// The smallest conservative time of impact of the candidates along `dq` (the obstacle
    /// at its solve-time position), to a gap of [`SAFETY`]` min(gap_0, d_hat)`; the
    /// candidates are first refreshed to cover the whole update.
    fn step_limit(&self, q: &[f64], dq: &[f64]) -> f64 {
        let (pose, _) = self.solve_data();
        self.limit_along(q, dq, pose, pose)
    }
    fn moves_in_time(&self) -> bool {
        self.settings.motion.is_some()
    }
    /// The time of impact on the relative motion: the sheet moves by `dq` while the
    /// obstacle's vertices go from their places at `t_from` to their places at `t_to`
    /// (straight: a rotation's chord).
    fn path_limit(&self, q: &[f64], dq: &[f64], t_from: f64, t_to: f64) -> f64 {
        self.limit_along(q, dq, self.pose(t_from), self.pose(t_to))
    }
    /// The sheet's nodes of every pair within `d_hat` plus the obstacle's largest vertex
    /// move `l` (at `t_from`) that the move brings closer (`n . u > 0`, `n` the pair's unit
    /// direction from the obstacle's closest point to the sheet's, `u` that point's move)
    /// are carried rigidly with the obstacle (`x -> P_to(P_from^-1(x))`): such a pair keeps
    /// its distance, and a pair beyond that reach cannot come within `d_hat`.
    fn push_guess(&self, q: &[f64], t_from: f64, t_to: f64, dq: &mut [f64]) {
        let (a, b) = (self.pose(t_from), self.pose(t_to));
        let l = a.largest_move(&b, &self.obstacle.vertices);
        if l == 0.0 {
            return;
        }
        let d_hat = self.settings.d_hat;
        let c = self.search(q, a, self.reach() + 2.0 * l);
        let mut carried = vec![false; self.sheet.rest.len() / 3];
        for k in 0..c.len() {
            let pair = c.get(k);
            let (d, w, n) = self.closest(pair, q, a);
            if d - self.pair_offset(pair) >= d_hat + l {
                continue;
            }
            // The obstacle's closest point: the sheet's minus d n.
            let nodes = self.nodes_of(pair);
            let mut p = Vector3::zeros();
            for (slot, &node) in nodes.iter().enumerate() {
                p += Vector3::from(p3(q, node)) * w[slot];
            }
            let o = p - n * d;
            let u = Vector3::from(b.apply(a.inverse_apply([o.x, o.y, o.z]))) - o;
            if n.dot(&u) > 0.0 {
                for node in nodes {
                    carried[node] = true;
                }
            }
        }
        for (i, _) in carried.iter().enumerate().filter(|(_, c)| **c) {
            let x = p3(q, i);
            let y = b.apply(a.inverse_apply(x));
            for c in 0..3 {
                dq[3 * i + c] += y[c] - x[c];
            }
        }
    }
}

impl MeshObstacleTerm {
    /// The smallest conservative time of impact of the candidates when the sheet moves by
    /// `dq` (m) from `q` and the obstacle's vertices go from their places by `pose` to
    /// those by `to` (straight), to a gap of [`SAFETY`]` min(gap_0, d_hat)`; the candidates
    /// are first refreshed to cover the whole relative motion ([`PairSet::step_limit`]).
    fn limit_along(&self, q: &[f64], dq: &[f64], pose: Pose, to: Pose) -> f64 {
        self.pairs.step_limit(self, q, dq, &pose, &to)
    }
}

#[cfg(all(test, feature = "testing"))]
mod props {
    use super::*;
    use crate::testing::proptest::prelude::*;

    /// Random sheet coordinates and obstacle points of cm size, the offset 0.3 of the
    /// pair's distance and `d_hat` such that the gap is 0.1 ... 0.9 `d_hat` (the barrier
    /// active), kappa log-uniform in [1e-2, 1e4] N/m. `dist` is the pair's distance.
    fn cases<const N: usize>(
        dist: fn(&SVector<f64, N>, &[[f64; 3]; 3]) -> f64,
    ) -> impl Strategy<Value = (SVector<f64, N>, MeshContactRest)> {
        (
            prop::collection::vec(-1e-2..1e-2f64, N),
            prop::array::uniform9(-1e-2..1e-2f64),
            0.1..0.9f64,
            crate::testing::log_uniform(1e-2, 1e4),
        )
            .prop_map(move |(x, o, frac, kappa)| {
                let x = SVector::<f64, N>::from_column_slice(&x);
                let points = [[o[0], o[1], o[2]], [o[3], o[4], o[5]], [o[6], o[7], o[8]]];
                let d = dist(&x, &points);
                let rest = MeshContactRest { points, kappa, d_hat: 0.7 * d / frac, offset: 0.3 * d, eps_x: 0.0 };
                (x, rest)
            })
    }

    fn v(x: &[f64], k: usize) -> Vector3<f64> {
        Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2])
    }
    fn nf(x: &SVector<f64, 3>, o: &[[f64; 3]; 3]) -> f64 {
        let o = o.map(Vector3::from);
        point_triangle_squared(&v(x.as_slice(), 0), [&o[0], &o[1], &o[2]]).sqrt()
    }
    fn fv(x: &SVector<f64, 9>, o: &[[f64; 3]; 3]) -> f64 {
        let x = x.as_slice();
        point_triangle_squared(&Vector3::from(o[0]), [&v(x, 0), &v(x, 1), &v(x, 2)]).sqrt()
    }
    fn ee(x: &SVector<f64, 6>, o: &[[f64; 3]; 3]) -> f64 {
        let x = x.as_slice();
        segment_segment_squared([&v(x, 0), &v(x, 1)], [&Vector3::from(o[0]), &Vector3::from(o[1])]).sqrt()
    }
    /// Edge-edge cases with the mollifier active on some (eps_x of the current edges x 2).
    fn ee_cases() -> impl Strategy<Value = (SVector<f64, 6>, MeshContactRest)> {
        (cases::<6>(ee), any::<bool>()).prop_map(|((x, mut r), mollified)| {
            if mollified {
                let xs = x.as_slice();
                let (a, b) = ([v(xs, 0), v(xs, 1)], [Vector3::from(r.points[0]), Vector3::from(r.points[1])]);
                r.eps_x = 2.0 * (a[1] - a[0]).cross(&(b[1] - b[0])).norm_squared();
            }
            (x, r)
        })
    }

    // The barrier varies on the scale of the gap (>= 1e-4 of a cm): finite differences need
    // a small step; the distance's derivatives grow near the closest-feature boundaries.
    crate::stencil_property_tests!(node_face_props, NodeFaceBarrier, 3, cases::<3>(nf), fd_step = 1e-7, tol_fd = 1e-4);
    crate::stencil_property_tests!(face_node_props, FaceNodeBarrier, 9, cases::<9>(fv), fd_step = 1e-7, tol_fd = 1e-4);
    crate::stencil_property_tests!(
        edge_edge_props,
        EdgeEdgeObstacleBarrier,
        6,
        ee_cases(),
        fd_step = 1e-7,
        tol_fd = 1e-4
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diff::Backend;

    fn ground() -> ObstacleMesh {
        let mesh = TriMesh::new(
            vec![
                Vector3::new(-1.0, -1.0, 0.0),
                Vector3::new(1.0, -1.0, 0.0),
                Vector3::new(1.0, 1.0, 0.0),
                Vector3::new(-1.0, 1.0, 0.0),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap();
        ObstacleMesh::new(&mesh).unwrap()
    }

    /// Over a triangle's interior the node-face barrier is the plane's, `kappa b(z - offset)`,
    /// and its AD gradient matches central differences; an obstacle vertex under a sheet
    /// triangle and two crossing edges give the same value at the same gap.
    #[test]
    fn barriers_are_the_closed_form_at_known_gaps() {
        let (kappa, d_hat, offset, z) = (10.0, 1e-3, 2e-4, 2e-4 + 4e-4);
        let want = kappa * barrier(z - offset, d_hat);
        let tri = [[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]];
        let r = MeshContactRest { points: tri, kappa, d_hat, offset, eps_x: 0.0 };
        let x = SVector::from([0.1, 0.0, z]);
        assert!((NodeFaceBarrier.energy(&x, &r) / want - 1.0).abs() < 1e-12);
        let d = diff::evaluate(&NodeFaceBarrier, &x, &r, Backend::Ad, HessianMode::Exact);
        let h = 1e-8;
        let (mut a, mut b) = (x, x);
        a[2] += h;
        b[2] -= h;
        let fd = (NodeFaceBarrier.energy(&a, &r) - NodeFaceBarrier.energy(&b, &r)) / (2.0 * h);
        assert!((d.grad[2] / fd - 1.0).abs() < 1e-6, "{} vs {fd}", d.grad[2]);
        let r = MeshContactRest { points: [[0.0, 0.0, -z], [0.0; 3], [0.0; 3]], ..r };
        let t = SVector::<f64, 9>::from_column_slice(&[-1.0, -1.0, 0.0, 1.0, -1.0, 0.0, 0.0, 1.0, 0.0]);
        assert!((FaceNodeBarrier.energy(&t, &r) / want - 1.0).abs() < 1e-12);
        let r = MeshContactRest { points: [[0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0; 3]], eps_x: 1e-6, ..r };
        let e = SVector::<f64, 6>::from_column_slice(&[-1.0, 0.0, z, 1.0, 0.0, z]);
        assert!((EdgeEdgeObstacleBarrier.energy(&e, &r) / want - 1.0).abs() < 1e-12);
    }

    /// A sheet triangle falling by 1 cm onto the ground plane from 2 mm (d_hat = 1 mm, no
    /// offset): the step limit's target gap is 0.2 min(gap_0, d_hat) = 0.2 mm, and ACCD's
    /// last accepted advance stops short of it by less than a factor 2 (each advance covers
    /// at most 0.9 of the gap left): the gap reached is in [0.2, 0.4) mm. Also: the
    /// admissibility check and the winding number of a closed mesh.
    #[test]
    fn the_step_limit_stops_a_falling_sheet_above_the_ground() {
        let sheet = TriMesh::new(
            vec![Vector3::new(0.1, 0.1, 2e-3), Vector3::new(0.2, 0.1, 2e-3), Vector3::new(0.1, 0.2, 2e-3)],
            vec![[0, 1, 2]],
        )
        .unwrap();
        let topo = Topology::new(&sheet).unwrap();
        let settings = MeshObstacleSettings {
            motion: None,
            offset: 0.0,
            d_hat: 1e-3,
            stiffness: Stiffness::Fixed(1.0),
            adaptive: AdaptiveStiffness::new(Default::default()),
            friction: 0.0,
            friction_velocity: 1e-3,
        };
        let term = MeshObstacleTerm::new(
            ground(),
            settings,
            sheet.dofs(),
            topo.edges,
            sheet.triangles.clone(),
            &StepHandle::default(),
        );
        term.check_admissible(&sheet.dofs(), 0.0).unwrap();
        let q = sheet.dofs();
        let dq: Vec<f64> = (0..9).map(|i| if i % 3 == 2 { -1e-2 } else { 0.0 }).collect();
        let s = term.step_limit(&q, &dq);
        let gap = 2e-3 - 1e-2 * s;
        assert!((0.2e-3 * (1.0 - 1e-9)..0.4e-3).contains(&gap), "limit {s}, gap {gap}");
        // A sheet all below the (two-sided, open) ground is admissible; one node through it
        // is a crossing, named.
        let below: Vec<f64> = q.iter().zip(&dq).map(|(x, d)| x + 0.5 * d).collect();
        term.check_admissible(&below, 0.0).unwrap();
        let mut through = q.clone();
        through[2] = -1e-3;
        let e = term.check_admissible(&through, 0.0).unwrap_err().to_string();
        assert!(e.contains(" through ") && e.contains("a crossing: the sheet must start intersection-free"), "{e}");
        // A winding number of 1 inside a closed tetrahedron, 0 outside.
        let tet = TriMesh::new(
            vec![Vector3::zeros(), Vector3::x(), Vector3::y(), Vector3::z()],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
        .unwrap();
        let tet = ObstacleMesh::new(&tet).unwrap();
        assert!(tet.closed);
        assert!((tet.winding_number([0.1, 0.1, 0.1], &Pose::identity()).abs() - 1.0).abs() < 1e-12);
        assert!(tet.winding_number([1.0, 1.0, 1.0], &Pose::identity()).abs() < 1e-12);
    }
}
