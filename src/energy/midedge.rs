//! Mid-edge shell bending: the stencil, its geometry and its rest data (Grinspun, Gingold,
//! Reisman and Zorin 2006, "Computing discrete shape operators on general meshes"; the model
//! of MAT-DiSMech / Py-DiSMech's `use_mid_edge`). One stencil per triangle; besides the node
//! coordinates, every edge carries one scalar `theta` (rad), the rotation of its mid-edge
//! normal, an unknown of the solve like a coordinate.
//!
//! # Stencil (N = 21)
//!
//! Triangle `(v0, v1, v2)` in mesh orientation. Local DOFs `0..9`: `v0, v1, v2`; `9..18`:
//! `o0, o1, o2`, `o_i` the node of the neighbour triangle across edge `i`; `18, 19, 20`:
//! `theta_0, theta_1, theta_2` (rad). Edge `i` is the edge opposite `v_i`, `(v_{i+1}, v_{i+2})`
//! (indices mod 3). On a boundary edge there is no `o_i`: [`layouts`] puts `v_i`'s node there
//! (a dummy) and the rest data flag the edge; the energy never reads those 3 coordinates.
//! Not translation invariant for the AD (the trailing scalars are no node). A degenerate
//! current triangle or neighbour, or a neighbour folded back onto the triangle (`n' = -n`),
//! has no averaged normal: the energy is NaN there (value and derivatives), so the assembly
//! reports the stencil as not finite instead of using a made-up normal.
//!
//! # Geometry (units: m, rad)
//!
//! - `e_i = v_{i+2} - v_{i+1}`, `l_i = |e_i|`; `Nf = (v1 - v0) x (v2 - v0)`, `A = |Nf| / 2`,
//!   `n = Nf / |Nf|`; `t_i = e_i x n` (in the face plane, pointing out of the triangle,
//!   `|t_i| = l_i`), `that_i = t_i / l_i`.
//! - Averaged normal of edge `i`: interior, `nbar_i = normalize(n + n'_i)` with `n'_i` the
//!   unit normal of the neighbour `(v_{i+2}, v_{i+1}, o_i)`,
//!   `(v_{i+1} - v_{i+2}) x (o_i - v_{i+2})` normalized (consistently oriented: `n'_i = n`
//!   for a flat pair); boundary, `nbar_i = n`. `nbar_i` is perpendicular to `e_i`.
//! - Global edge direction `g_i = s_i e_i / l_i`, `s_i = +1` if the face runs
//!   `v_{i+1} -> v_{i+2}` the way the topology's edge `[a, b]` (`a < b`) runs `a -> b`, else
//!   `-1`: both faces of an edge see the same `g`, so the same `theta` means the same normal.
//! - Mid-edge normal `m_i = cos(theta_i) nbar_i + sin(theta_i) (g_i x nbar_i)` (unit; `theta > 0`
//!   turns it about `g_i` by the right-hand rule), and `b_i = m_i . that_i` (dimensionless).
//! - Shape operator on the face plane `P`: `S = sum_i b_i t_i t_i^T / (A l_i)` (1/m; positive
//!   when the surface bends away from `n`: a sphere with outward normals has `S = P / R`).
//!   Check: an equilateral triangle inscribed in a sphere of radius `R` whose neighbours are
//!   its mirror images across the planes through the centre and each edge (so inscribed too),
//!   `theta = 0`: `nbar_i` is the radial direction at the edge midpoint, `b_i = r / R_m`
//!   (`r = l / (2 sqrt 3)` the inradius, `R_m = sqrt(R^2 - l^2/4)` the centre's distance to
//!   the midpoints), and with `sum_i that_i that_i^T = 3/2 P`, `l / A = 4 / (sqrt(3) l)`:
//!   `S = P / R_m` exactly, `P / R` up to `l^2 / (8 R^2)` (unit test).
//!
//! # Second fundamental form in barycentric coordinates
//!
//! Basis `E1 = v1 - v0 = e2`, `E2 = v2 - v0 = -e1`; `II_ab = E_a . S E_b` (m). Since
//! `e0 + e1 + e2 = 0`, `e_j x e_{j+1} = Nf = 2A n` for every `j`, so
//! `t_i . e_j = (e_i x n) . e_j = n . (e_j x e_i)` is `-2A` for `j = i+1`, `+2A` for
//! `j = i+2`, `0` for `j = i`. Hence `(t_i . E1, t_i . E2) = 2A sigma_i` with
//! `sigma_0 = (1, 1)`, `sigma_1 = (-1, 0)`, `sigma_2 = (0, -1)`, and with `w_i = b_i / l_i`
//! (1/m): `II = sum_i 4 A w_i sigma_i sigma_i^T = 4 A [[w0 + w1, w0], [w0, w0 + w2]]`.
//!
//! # Energy
//!
//! Rest data per triangle: the rest metric `abar = [[E1.E1, E1.E2], [E2.E1, E2.E2]]` (m^2)
//! and its inverse, `IIbar` = `II` at the rest coordinates with `theta = 0` (a curved rest
//! mesh is stress-free at `theta = 0`), the rest area `A_bar`, `D = Y h^3 / (12 (1 - nu^2))`
//! (N m, [`crate::energy::Material::plate_rigidity`]), `nu`, the boundary flags and the signs.
//! With `M = abar^-1 (II - IIbar)` (2x2, 1/m, self-adjoint for `abar`, so real eigenvalues,
//! the curvature changes):
//!
//! `E = A_bar D/2 [(1 - nu) tr(M M) + nu (tr M)^2]` (J).
//!
//! A flat rest bent onto a sphere of radius `R` has `M = I / R`: `E = D (1 + nu) A / R^2`, the
//! Kirchhoff energy `1/2 D (k1^2 + k2^2 + 2 nu k1 k2) A`; a cylinder `1/2 D A / R^2`.
//!
//! The thetas matter: one triangle's three thetas alone can give it any `II` (the map
//! `theta -> (b0, b1, b2)` is onto near 0), so its energy is 0 at its own best thetas. Each
//! theta is shared by the two triangles of its edge, and the solve's minimum over all of them
//! is the discrete bending energy (unit tests: a lattice rolled onto a cylinder).
//!
//! Boundary edges: `nbar_i = n`, and their theta belongs to one triangle only, so a boundary
//! triangle can relax the bending across its boundary edge. On a 12 x 10-row equilateral
//! lattice (l/R = 0.01) rolled onto a cylinder (unit test), the triangles near the centre are
//! within 4e-4 of `1/2 D A / R^2` at the minimum over the thetas (interior thetas 4e-6 rad,
//! 2e-3 rad at the rim), the whole lattice 6 - 10 % (theta = 0) and 10 - 14 % (minimum)
//! below it (axis at 45 - 0 deg to the lattice). On the 24 x 20 lattice (measured once, not a
//! test) the whole-lattice deficits halve (3 - 5 %, 5 - 7 %) and the centre thetas drop to
//! 2e-11 rad: a boundary layer whose share of the total is O(l / L); in an infinite
//! equilateral lattice the minimum is theta = 0 (a half-turn about an edge midpoint's normal
//! maps the lattice onto itself and every theta to minus itself).
//!
//! # Fast derivatives (the `analytic` backend)
//!
//! `E` depends on the state only through `u_i = 4 A b_i / l_i` (m, `i = 0, 1, 2`;
//! `II = [[u0 + u1, u0], [u0, u0 + u2]]`) and is exactly quadratic in `u`. Each `u_i`
//! depends on 13 of the 21 DOFs (`v0, v1, v2, o_i, theta_i`; 10 on a boundary edge, no
//! `o_i`) and is invariant under translations of its nodes: a function of the 10 (7)
//! relative variables `v_{i+1} - v_i, v_{i+2} - v_i, o_i - v_i, theta_i`. The `analytic`
//! backend evaluates each `u_i` with its gradient and Hessian by forward-over-reverse on the
//! stack tape ([`crate::diff::tape`]) on a private sub-stencil over those variables, built
//! from the same `face` and `edge` code as the energy, `f_i = dE/du_i` and the constant
//! `f_ij` by second-order duals over `(u0, u1, u2)` on the same `energy_of_ii`, and assembles
//! by the chain rule `grad E = sum_i f_i grad u_i`,
//! `Hess E = sum_ij f_ij grad u_i grad u_j^T + sum_i f_i Hess u_i`. "Analytic" means this
//! hand-derived chain rule over AD'd pieces: the energy is still written once and nothing is
//! differentiated by hand. It equals the `ad` backend to round-off (unit test, random bent
//! states with 0 to 3 boundary edges and the rest state: measured 3e-14 of max |H| for the
//! Hessian, 1e-15 for the gradient).
//!
//! Cost per triangle, value + gradient + Hessian (`cargo bench --bench kernels -- midedge`,
//! 2 cores, three runs; `midedge` 64 interior triangles, `midedge_rim` 30 with a boundary
//! edge): `analytic` 5.0 - 5.2 us (rim 4.4 us), against 44 - 46 us (38 us) by `ad`, which takes
//! the tape for 21 variables, and 39 - 41 us (35 us) by forward duals alone: `ad`'s tape is
//! the slower driver for this stencil (by 10 %), but the global rule (tape from 9 variables) is
//! kept. Forward duals instead of the tape on the sub-stencils: 10.3 us (interior; rim
//! 4.7 us with forward duals on the 7-variable boundary edge only). A value + gradient
//! evaluation by `analytic` runs this same kernel (5 us; `ad`'s first-order duals: 1.3 us).

use super::material::Material;
use super::registry::{NoParams, TermContext, TermKind};
use super::{DofTerm, ElasticTerm, EnergyError, Field, FieldLocation, Merge};
use crate::diff::real::{Real, dot, node, norm};
use crate::diff::{Derivs, Stencil};
use crate::mesh::{Topology, TriMesh};
use nalgebra::{SVector, Vector3};

/// The mid-edge bending energy of one triangle (N = 21, name `midedge`).
#[derive(Clone, Copy, Debug, Default)]
pub struct MidEdge;

/// Where one triangle's stencil gathers its DOFs from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleLayout {
    /// Node indices (0-based) `[v0, v1, v2, o0, o1, o2]`; `o_i = v_i` (a dummy) on a boundary
    /// edge.
    pub nodes: [usize; 6],
    /// `edges[i]`: the index into [`Topology::edges`] of edge `i` = `(v_{i+1}, v_{i+2})`.
    pub edges: [usize; 3],
    /// `boundary[i]`: edge `i` has one triangle only.
    pub boundary: [bool; 3],
    /// `sign[i] = s_i`: `+1` if the face runs edge `i` the way its topology edge `[a, b]` runs
    /// (`v_{i+1} = a`), `-1` if not.
    pub sign: [f64; 3],
}

impl TriangleLayout {
    /// The global DOF of each local DOF when node `k`'s coordinates are DOFs `3k..3k+3` and
    /// edge `e`'s theta is DOF `edge_offset + e`. A boundary edge's dummy repeats `v_i`'s
    /// DOFs; the energy's derivatives there are exactly 0.
    pub fn dofs(&self, edge_offset: usize) -> [usize; 21] {
        std::array::from_fn(|k| if k < 18 { 3 * self.nodes[k / 3] + k % 3 } else { edge_offset + self.edges[k - 18] })
    }
}

/// One [`TriangleLayout`] per triangle of `mesh`, in triangle order; `topology` must be the
/// mesh's (`Topology::new(mesh)`, which also rejects non-manifold edges and inconsistent
/// orientations). An error (naming the triangle) if an edge of `mesh` is missing from it.
pub fn layouts(mesh: &TriMesh, topology: &Topology) -> Result<Vec<TriangleLayout>, EnergyError> {
    mesh.triangles
        .iter()
        .enumerate()
        .map(|(t, tri)| {
            let mut out = TriangleLayout {
                nodes: [tri[0], tri[1], tri[2], tri[0], tri[1], tri[2]],
                edges: [0; 3],
                boundary: [true; 3],
                sign: [1.0; 3],
            };
            for i in 0..3 {
                let (p, q) = (tri[(i + 1) % 3], tri[(i + 2) % 3]);
                let key = [p.min(q), p.max(q)];
                let missing = || EnergyError::Input {
                    what: format!("midedge: triangle {t} {tri:?}"),
                    message: format!(
                        "edge ({}, {}) is not in the topology (a topology of another mesh?)",
                        key[0], key[1]
                    ),
                };
                let e = topology.edges.binary_search(&key).map_err(|_| missing())?;
                let tris = topology.edge_triangles.get(e).ok_or_else(missing)?;
                if !tris.contains(&t) {
                    return Err(missing());
                }
                out.edges[i] = e;
                out.sign[i] = if p == key[0] { 1.0 } else { -1.0 };
                if let Some(&other) = tris.iter().find(|&&o| o != t) {
                    let opposite =
                        mesh.triangles.get(other).and_then(|o| o.iter().copied().find(|&v| v != p && v != q));
                    out.nodes[3 + i] = opposite.ok_or_else(missing)?;
                    out.boundary[i] = false;
                }
            }
            Ok(out)
        })
        .collect()
}

/// The stencil coordinates of `layout`: node positions from `q_nodes` (m, 3 per node, node
/// `k` at `3k..3k+3`) and the three edge scalars from `thetas` (rad, one per topology edge).
/// Panics if an index of `layout` is out of range of the slices (layouts come from
/// [`layouts`] of the same mesh).
pub fn stencil_coordinates(q_nodes: &[f64], thetas: &[f64], layout: &TriangleLayout) -> SVector<f64, 21> {
    SVector::from_fn(
        |k, _| {
            if k < 18 { q_nodes[3 * layout.nodes[k / 3] + k % 3] } else { thetas[layout.edges[k - 18]] }
        },
    )
}

/// The per-edge quantities of a stencil: `b_i = m_i . that_i` (dimensionless), `l_i` (m) and
/// the area `A` (m^2).
struct EdgeGeometry<T: Real> {
    b: [T; 3],
    l: [T; 3],
    area: T,
}

/// The unit normal `n` and `|Nf|` (m^2, twice the area) of the face with edge vectors
/// `e1 = v1 - v0`, `e2 = v2 - v0` (any cyclic relabelling gives the same `Nf`).
#[inline(always)]
fn face<T: Real>(e1: Vector3<T>, e2: Vector3<T>) -> (Vector3<T>, T) {
    let nf = e1.cross(&e2);
    let an = norm(&nf);
    (nf / an, an)
}

/// Edge `(p, q)` of a face with unit normal `n`: its mid-edge normal `m`, `b = m . that` and
/// `l = |q - p|` (m); `o` the neighbour's tip (`None` on a boundary edge), `th` its theta
/// (rad), `sign` its `s` (module docs). Translation invariant in `(p, q, o)`.
#[inline(always)]
fn edge<T: Real>(
    n: Vector3<T>,
    p: Vector3<T>,
    q: Vector3<T>,
    o: Option<Vector3<T>>,
    th: T,
    sign: f64,
) -> (Vector3<T>, T, T) {
    let e = q - p;
    let li = norm(&e);
    let that = e.cross(&n) / li;
    let nbar = match o {
        None => n,
        Some(o) => {
            let np = (p - q).cross(&(o - q));
            let s = n + np / norm(&np);
            s / norm(&s)
        }
    };
    let g = e * (li.recip() * sign);
    let m = nbar * th.cos() + g.cross(&nbar) * th.sin();
    let b = dot(&m, &that);
    (m, b, li)
}

/// `u = 4 A b / l = 2 |Nf| b / l` (m) of one edge: `II` depends on the state only through
/// the three `u_i` ([`ii_of_u`]).
#[inline(always)]
fn edge_u<T: Real>(an: T, b: T, l: T) -> T {
    an * 2.0 * (b / l)
}

/// `II = [[u0 + u1, u0], [u0, u0 + u2]]` (m) from the three edges' `u_i` ([`edge_u`]).
#[inline(always)]
fn ii_of_u<T: Real>(u: [T; 3]) -> [[T; 2]; 2] {
    [[u[0] + u[1], u[0]], [u[0], u[0] + u[2]]]
}

/// The energy (J) of a triangle with second fundamental form `ii` (m):
/// `A_bar D/2 [(1 - nu) tr(M M) + nu (tr M)^2]`, `M = abar^-1 (II - IIbar)`.
#[inline(always)]
fn energy_of_ii<T: Real>(ii: [[T; 2]; 2], rest: &MidEdgeRest) -> T {
    let dii = [
        [ii[0][0] - rest.ii_bar[0][0], ii[0][1] - rest.ii_bar[0][1]],
        [ii[1][0] - rest.ii_bar[1][0], ii[1][1] - rest.ii_bar[1][1]],
    ];
    let a = &rest.abar_inv;
    let m = |r: usize, c: usize| dii[0][c] * a[r][0] + dii[1][c] * a[r][1];
    let (m00, m01, m10, m11) = (m(0, 0), m(0, 1), m(1, 0), m(1, 1));
    let tr = m00 + m11;
    let tr_mm = m00 * m00 + m01 * m10 * 2.0 + m11 * m11;
    (tr_mm * (1.0 - rest.nu) + tr * tr * rest.nu) * (0.5 * rest.area * rest.d)
}

/// The three mid-edge normals `m_i` and the per-edge geometry of stencil `x`.
#[inline(always)]
fn geometry<T: Real>(x: &SVector<T, 21>, boundary: &[bool; 3], sign: &[f64; 3]) -> ([Vector3<T>; 3], EdgeGeometry<T>) {
    let v = [node(x, 0), node(x, 1), node(x, 2)];
    let (n, an) = face(v[1] - v[0], v[2] - v[0]);
    let mut m = [n; 3];
    let mut b = [T::zero(); 3];
    let mut l = [T::zero(); 3];
    for i in 0..3 {
        let o = if boundary[i] { None } else { Some(node(x, 3 + i)) };
        (m[i], b[i], l[i]) = edge(n, v[(i + 1) % 3], v[(i + 2) % 3], o, x[18 + i], sign[i]);
    }
    (m, EdgeGeometry { b, l, area: an * 0.5 })
}

/// The mid-edge normals `[m0, m1, m2]` (unit) of stencil `x` with boundary flags `boundary`
/// and edge signs `sign` (module docs; the same for both faces of an interior edge).
pub fn mid_edge_normals<T: Real>(x: &SVector<T, 21>, boundary: &[bool; 3], sign: &[f64; 3]) -> [Vector3<T>; 3] {
    geometry(x, boundary, sign).0
}

/// The second fundamental form `II = 4 A [[w0 + w1, w0], [w0, w0 + w2]]` (m),
/// `w_i = b_i / l_i`, of stencil `x` in the barycentric basis `E1 = v1 - v0`, `E2 = v2 - v0`
/// (`II_ab = E_a . S E_b`; derivation in the module docs).
#[inline(always)]
pub fn second_fundamental_form<T: Real>(x: &SVector<T, 21>, boundary: &[bool; 3], sign: &[f64; 3]) -> [[T; 2]; 2] {
    let (_, g) = geometry(x, boundary, sign);
    let an = g.area * 2.0;
    ii_of_u([edge_u(an, g.b[0], g.l[0]), edge_u(an, g.b[1], g.l[1]), edge_u(an, g.b[2], g.l[2])])
}

/// The mean curvature `H = tr(S) / 2 = sum_i b_i l_i / (2 A)` (1/m) of stencil `x`:
/// `+1/R` on a sphere of radius `R` with outward normals (at `theta = 0`, fine mesh).
pub fn mean_curvature<T: Real>(x: &SVector<T, 21>, boundary: &[bool; 3], sign: &[f64; 3]) -> T {
    let (_, g) = geometry(x, boundary, sign);
    (g.b[0] * g.l[0] + g.b[1] * g.l[1] + g.b[2] * g.l[2]) / (g.area * 2.0)
}

/// Rest data of one triangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MidEdgeRest {
    /// Rest metric `abar = [[E1.E1, E1.E2], [E2.E1, E2.E2]]` (m^2).
    pub abar: [[f64; 2]; 2],
    /// Its inverse (1/m^2).
    pub abar_inv: [[f64; 2]; 2],
    /// `IIbar`: the second fundamental form at rest with `theta = 0` (m).
    pub ii_bar: [[f64; 2]; 2],
    /// Rest area `A_bar` (m^2).
    pub area: f64,
    /// Plate rigidity `D = Y h^3 / (12 (1 - nu^2))` (N m).
    pub d: f64,
    /// Poisson ratio `nu`.
    pub nu: f64,
    /// Boundary flags of the three edges ([`TriangleLayout::boundary`]).
    pub boundary: [bool; 3],
    /// Edge signs `s_i` ([`TriangleLayout::sign`]).
    pub sign: [f64; 3],
}

impl MidEdgeRest {
    /// The rest data of the triangle of `layout` at rest coordinates `x_rest` (m; its thetas
    /// are ignored: the rest state has `theta = 0`), plate rigidity `d` (N m, finite, > 0)
    /// and Poisson ratio `nu` (`-1 < nu <= 0.5`). An error naming the term and the triangle's
    /// nodes for a bad `d` or `nu`, a degenerate rest triangle or neighbour, or a rest
    /// neighbour folded back onto the triangle.
    pub fn new(x_rest: &SVector<f64, 21>, layout: &TriangleLayout, d: f64, nu: f64) -> Result<Self, EnergyError> {
        let tri = [layout.nodes[0], layout.nodes[1], layout.nodes[2]];
        let bad = |what: String, value: f64, expected: &str| EnergyError::InvalidParameter {
            what: format!("midedge: triangle {tri:?}: {what}"),
            value,
            expected: expected.into(),
        };
        if !(d.is_finite() && d > 0.0) {
            return Err(bad("plate rigidity D (N m)".into(), d, "a finite value > 0"));
        }
        if !(nu > -1.0 && nu <= 0.5) {
            return Err(bad("poisson_ratio".into(), nu, "-1 < nu <= 0.5"));
        }
        if let Some(&s) = layout.sign.iter().find(|s| s.abs() != 1.0) {
            return Err(bad("edge sign".into(), s, "+1 or -1"));
        }
        let mut x = *x_rest;
        x.fixed_rows_mut::<3>(18).fill(0.0);
        let area_of = |a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>| {
            let (e1, e2) = (b - a, c - a);
            let an = e1.cross(&e2).norm();
            let scale = e1.norm_squared().max(e2.norm_squared()).max((c - b).norm_squared());
            (0.5 * an, an > 1e-12 * scale && an.is_finite())
        };
        let v = [node(&x, 0), node(&x, 1), node(&x, 2)];
        let (area, ok) = area_of(v[0], v[1], v[2]);
        if !ok {
            return Err(bad("rest area (m^2)".into(), area, "a non-degenerate rest triangle"));
        }
        for i in 0..3 {
            if layout.boundary[i] {
                continue;
            }
            let (a, o) = (area_of(v[(i + 2) % 3], v[(i + 1) % 3], node(&x, 3 + i)), layout.nodes[3 + i]);
            if !a.1 {
                return Err(bad(
                    format!("neighbour across edge {i} (node {o}): rest area (m^2)"),
                    a.0,
                    "a non-degenerate rest neighbour triangle",
                ));
            }
        }
        let (e1, e2) = (v[1] - v[0], v[2] - v[0]);
        let abar = [[e1.dot(&e1), e1.dot(&e2)], [e1.dot(&e2), e2.dot(&e2)]];
        let det = abar[0][0] * abar[1][1] - abar[0][1] * abar[1][0];
        let abar_inv = [[abar[1][1] / det, -abar[0][1] / det], [-abar[1][0] / det, abar[0][0] / det]];
        let ii_bar = second_fundamental_form(&x, &layout.boundary, &layout.sign);
        if let Some(&val) = ii_bar.iter().flatten().find(|v| !v.is_finite()) {
            return Err(bad(
                "rest second fundamental form (m)".into(),
                val,
                "finite (no rest neighbour folded back onto the triangle)",
            ));
        }
        Ok(Self { abar, abar_inv, ii_bar, area, d, nu, boundary: layout.boundary, sign: layout.sign })
    }
}

impl Stencil<21> for MidEdge {
    type Rest = MidEdgeRest;
    const TRANSLATION_INVARIANT: bool = false;

    fn name(&self) -> &'static str {
        "midedge"
    }

    /// `A_bar D/2 [(1 - nu) tr(M M) + nu (tr M)^2]`, `M = abar^-1 (II - IIbar)` (J).
    #[inline(always)]
    fn energy<T: Real>(&self, x: &SVector<T, 21>, rest: &MidEdgeRest) -> T {
        energy_of_ii(second_fundamental_form(x, &rest.boundary, &rest.sign), rest)
    }

    /// The chain rule over AD'd pieces (module docs, "Fast derivatives").
    fn analytic(&self, x: &SVector<f64, 21>, rest: &MidEdgeRest) -> Option<Derivs<21>> {
        Some(fast::derivs(x, rest))
    }

    /// The same chain rule, gradient only (module docs, "Fast derivatives").
    fn analytic_gradient(&self, x: &SVector<f64, 21>, rest: &MidEdgeRest) -> Option<(f64, SVector<f64, 21>)> {
        Some(fast::gradient(x, rest))
    }

    fn has_analytic(&self) -> bool {
        true
    }
}

/// The name of the edge DOF group the term gathers (one rotation per edge, rad).
pub const EDGE_GROUP: &str = "edge_rotation";

/// The `midedge` term of a mesh: one stencil per triangle over its nodes, its neighbours
/// across its edges and the three edge rotations at `offset + e` of `q` (edge `e` of
/// `topology.edges`); `n_dofs` the model's DOF count. Rest data from the mesh's positions
/// (`theta = 0`), plate rigidity from `material` with Poisson ratio `nu`. Writes the cell
/// fields `mean_curvature` (1/m) and `edge_rotation` (rad, the three edges of each triangle).
pub fn term(
    mesh: &TriMesh,
    topology: &Topology,
    material: &Material,
    nu: f64,
    offset: usize,
    n_dofs: usize,
) -> Result<DofTerm<MidEdge, 21>, EnergyError> {
    material.validate()?;
    let d = material.plate_rigidity(nu);
    let layouts = layouts(mesh, topology)?;
    let q = mesh.dofs();
    let thetas = vec![0.0; topology.edges.len()];
    let (mut dofs, mut nodes, mut rest) =
        (Vec::with_capacity(21 * layouts.len()), Vec::with_capacity(3 * layouts.len()), Vec::new());
    for l in &layouts {
        dofs.extend_from_slice(&l.dofs(offset));
        nodes.extend_from_slice(&l.nodes[..3]);
        rest.push(MidEdgeRest::new(&stencil_coordinates(&q, &thetas, l), l, d, nu)?);
    }
    let n_nodes = mesh.n_nodes();
    let fields = move |q: &[f64], triangles: &[[usize; 3]]| {
        if triangles.len() != layouts.len() || q.len() < offset + thetas.len() {
            return Vec::new();
        }
        let (pos, th) = (&q[..3 * n_nodes], &q[offset..offset + thetas.len()]);
        let mut h = Vec::with_capacity(layouts.len());
        let mut rot = Vec::with_capacity(3 * layouts.len());
        for l in &layouts {
            h.push(mean_curvature(&stencil_coordinates(pos, th, l), &l.boundary, &l.sign));
            rot.extend(l.edges.iter().map(|&e| th[e]));
        }
        vec![
            Field {
                name: "mean_curvature".into(),
                unit: "1/m",
                location: FieldLocation::Cell,
                components: 1,
                merge: Merge::Sum,
                values: h,
            },
            Field {
                name: EDGE_GROUP.into(),
                unit: "rad",
                location: FieldLocation::Cell,
                components: 3,
                merge: Merge::Sum,
                values: rot,
            },
        ]
    };
    Ok(DofTerm::new(MidEdge, dofs, nodes, 3, rest, n_dofs)?.with_fields(Box::new(fields)))
}

impl TermKind for MidEdge {
    const KIND: &'static str = "midedge";
    const SUMMARY: &'static str = "mid-edge shell bending E = A_bar D/2 [(1-nu) tr M^2 + nu (tr M)^2] per triangle, \
         one rotation DOF per edge, D = Y h^3/(12(1-nu^2)) (material, needs poisson_ratio); no parameters";
    type Params = NoParams;
    fn build(_: &NoParams, ctx: &TermContext<'_>) -> Result<Box<dyn ElasticTerm>, EnergyError> {
        let nu = ctx.poisson_ratio()?;
        let offset = ctx.edge_dofs(EDGE_GROUP, "rad");
        Ok(Box::new(term(ctx.mesh, ctx.topology, ctx.material()?, nu, offset, ctx.n_dofs())?))
    }
}

/// The `analytic` backend: the chain rule over the three edges' `u_i` (module docs, "Fast
/// derivatives"), each differentiated on the tape on its own small stencil.
mod fast {
    use super::{MidEdgeRest, edge, edge_u, energy_of_ii, face, ii_of_u};
    use crate::diff::forward::{D2, Hess2};
    use crate::diff::real::{Real, node};
    use crate::diff::{Derivs, Stencil};
    use nalgebra::{SMatrix, SVector};

    /// `u` of an interior edge over its 10 relative variables `p - a, q - a, o - a` (m) and
    /// `theta` (rad), `a = v_i, p = v_{i+1}, q = v_{i+2}, o = o_i`; rest: the edge's sign.
    struct InteriorU;

    impl Stencil<10> for InteriorU {
        type Rest = f64;
        fn name(&self) -> &'static str {
            "midedge_u_interior"
        }
        #[inline(always)]
        fn energy<T: Real>(&self, x: &SVector<T, 10>, sign: &f64) -> T {
            let (p, q) = (node(x, 0), node(x, 1));
            let (n, an) = face(p, q);
            let (_, b, l) = edge(n, p, q, Some(node(x, 2)), x[9], *sign);
            edge_u(an, b, l)
        }
    }

    /// `u` of a boundary edge over its 7 relative variables `p - a, q - a` (m), `theta` (rad).
    struct BoundaryU;

    impl Stencil<7> for BoundaryU {
        type Rest = f64;
        fn name(&self) -> &'static str {
            "midedge_u_boundary"
        }
        #[inline(always)]
        fn energy<T: Real>(&self, x: &SVector<T, 7>, sign: &f64) -> T {
            let (p, q) = (node(x, 0), node(x, 1));
            let (n, an) = face(p, q);
            let (_, b, l) = edge(n, p, q, None, x[6], *sign);
            edge_u(an, b, l)
        }
    }

    /// Value, gradient and Hessian of [`super::MidEdge`] at `x`: `E(u)` is quadratic, so
    /// `grad E = sum_i f_i grad u_i`, `Hess E = sum_ij f_ij grad u_i grad u_j^T +
    /// sum_i f_i Hess u_i`, with `f_i, f_ij` from second-order duals over `(u0, u1, u2)` on
    /// the same [`energy_of_ii`]. No heap allocation.
    pub(super) fn derivs(x: &SVector<f64, 21>, rest: &MidEdgeRest) -> Derivs<21> {
        // Per edge: relative gradient and Hessian in the interior layout (10 variables;
        // a boundary edge's o-block stays 0 and is skipped below).
        let mut u = [0.0; 3];
        let mut gr = [[0.0; 10]; 3];
        let mut hr = [SMatrix::<f64, 10, 10>::zeros(); 3];
        for i in 0..3 {
            let (a, p, q) = (node(x, i), node(x, (i + 1) % 3), node(x, (i + 2) % 3));
            let (dp, dq) = (p - a, q - a);
            if rest.boundary[i] {
                let y = SVector::<f64, 7>::from_fn(|k, _| {
                    if k < 3 {
                        dp[k]
                    } else if k < 6 {
                        dq[k - 3]
                    } else {
                        x[18 + i]
                    }
                });
                let d = crate::diff::tape::derivs::<BoundaryU, 7>(&BoundaryU, &y, &rest.sign[i]);
                let at = |k: usize| if k < 6 { k } else { 9 };
                u[i] = d.value;
                for k in 0..7 {
                    gr[i][at(k)] = d.grad[k];
                    for l in 0..7 {
                        hr[i][(at(k), at(l))] = d.hess[(k, l)];
                    }
                }
            } else {
                let dob = node(x, 3 + i) - a;
                let y = SVector::<f64, 10>::from_fn(|k, _| match k {
                    0..3 => dp[k],
                    3..6 => dq[k - 3],
                    6..9 => dob[k - 6],
                    _ => x[18 + i],
                });
                let d = crate::diff::tape::derivs::<InteriorU, 10>(&InteriorU, &y, &rest.sign[i]);
                u[i] = d.value;
                gr[i] = d.grad.into();
                hr[i] = d.hess;
            }
        }
        // E as a function of u: value, f_i, f_ij (exact: E is quadratic in u).
        let ud: [D2<3>; 3] = std::array::from_fn(|i| D2::<3>::variable(u[i], i));
        let e = energy_of_ii(ii_of_u(ud), rest);
        let (f, fij) = (e.gradient(), e.full_hessian());
        let mut out = Derivs::<21> { value: e.value(), ..Derivs::zeros() };
        // Scatter: relative variable r of edge i is `x[node] - x[a]` (r < 9) or theta_i.
        let mut gu = [SVector::<f64, 21>::zeros(); 3];
        for i in 0..3 {
            let nodes = [(i + 1) % 3, (i + 2) % 3, 3 + i];
            let vars: &[usize] =
                if rest.boundary[i] { &[0, 1, 2, 3, 4, 5, 9] } else { &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9] };
            // Each relative variable's local DOFs with coefficients +1 / -1.
            let target = |r: usize| -> ([usize; 2], [f64; 2], usize) {
                if r == 9 {
                    ([18 + i, 0], [1.0, 0.0], 1)
                } else {
                    ([3 * nodes[r / 3] + r % 3, 3 * i + r % 3], [1.0, -1.0], 2)
                }
            };
            for &r in vars {
                let (t, c, n) = target(r);
                for k in 0..n {
                    gu[i][t[k]] += c[k] * gr[i][r];
                }
                for &s in vars {
                    let h = f[i] * hr[i][(r, s)];
                    let (ts, cs, ns) = target(s);
                    for k in 0..n {
                        for l in 0..ns {
                            out.hess[(t[k], ts[l])] += c[k] * cs[l] * h;
                        }
                    }
                }
            }
        }
        for i in 0..3 {
            out.grad += gu[i] * f[i];
            let w = gu[0] * fij[(i, 0)] + gu[1] * fij[(i, 1)] + gu[2] * fij[(i, 2)];
            out.hess.ger(1.0, &gu[i], &w, 1.0);
        }
        out
    }

    /// Value and gradient of [`super::MidEdge`] at `x` by the same chain rule, `grad E =
    /// sum_i f_i grad u_i`, each `grad u_i` by first-order forward duals on its sub-stencil (the
    /// `analytic` backend's gradient-only path). No heap allocation.
    pub(super) fn gradient(x: &SVector<f64, 21>, rest: &MidEdgeRest) -> (f64, SVector<f64, 21>) {
        let mut u = [0.0; 3];
        let mut gr = [[0.0; 10]; 3];
        for i in 0..3 {
            let (a, p, q) = (node(x, i), node(x, (i + 1) % 3), node(x, (i + 2) % 3));
            let (dp, dq) = (p - a, q - a);
            if rest.boundary[i] {
                let y = SVector::<f64, 7>::from_fn(|k, _| match k {
                    0..3 => dp[k],
                    3..6 => dq[k - 3],
                    _ => x[18 + i],
                });
                let (v, g) = crate::diff::forward::gradient::<BoundaryU, 7>(&BoundaryU, &y, &rest.sign[i]);
                u[i] = v;
                gr[i][..6].copy_from_slice(&g.as_slice()[..6]);
                gr[i][9] = g[6];
            } else {
                let dob = node(x, 3 + i) - a;
                let y = SVector::<f64, 10>::from_fn(|k, _| match k {
                    0..3 => dp[k],
                    3..6 => dq[k - 3],
                    6..9 => dob[k - 6],
                    _ => x[18 + i],
                });
                let (v, g) = crate::diff::forward::gradient::<InteriorU, 10>(&InteriorU, &y, &rest.sign[i]);
                u[i] = v;
                gr[i] = g.into();
            }
        }
        let ud: [D2<3>; 3] = std::array::from_fn(|i| D2::<3>::variable(u[i], i));
        let e = energy_of_ii(ii_of_u(ud), rest);
        let f = e.gradient();
        let mut grad = SVector::<f64, 21>::zeros();
        for i in 0..3 {
            let nodes = [(i + 1) % 3, (i + 2) % 3, 3 + i];
            for r in 0..9 {
                let c = f[i] * gr[i][r]; // 0 for a boundary edge's o-block
                grad[3 * nodes[r / 3] + r % 3] += c;
                grad[3 * i + r % 3] -= c;
            }
            grad[18 + i] += f[i] * gr[i][9];
        }
        (e.value(), grad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diff::{Backend, Derivs, HessianMode, evaluate, numdual};
    use crate::testing::{check_ad_vs_fd, compare_derivs, max_abs, rel_err_scalar, stencil_size};
    use nalgebra::{DMatrix, DVector, Rotation3, Unit};

    const S3: f64 = 1.732_050_807_568_877_2;

    fn layout(boundary: [bool; 3], sign: [f64; 3]) -> TriangleLayout {
        TriangleLayout { nodes: [0, 1, 2, 3, 4, 5], edges: [0, 1, 2], boundary, sign }
    }

    fn set_node(x: &mut SVector<f64, 21>, k: usize, p: Vector3<f64>) {
        x.fixed_rows_mut::<3>(3 * k).copy_from(&p);
    }

    /// The flat equilateral patch of edge `l` (m) centred at the origin in z = 0, normal +z:
    /// `v_i` at angle 90 + 120 i deg, `o_i = v_{i+1} + v_{i+2} - v_i` (the mirror image of
    /// `v_i` across edge i), thetas 0.
    fn patch(l: f64) -> SVector<f64, 21> {
        let mut x = SVector::zeros();
        let v: [Vector3<f64>; 3] = std::array::from_fn(|i| {
            let a = std::f64::consts::FRAC_PI_2 + 2.0 * std::f64::consts::PI / 3.0 * i as f64;
            Vector3::new(a.cos(), a.sin(), 0.0) * (l / S3)
        });
        for i in 0..3 {
            set_node(&mut x, i, v[i]);
            set_node(&mut x, 3 + i, v[(i + 1) % 3] + v[(i + 2) % 3] - v[i]);
        }
        x
    }

    /// `x` with `f` applied to its six nodes (thetas kept).
    fn map_nodes(x: &SVector<f64, 21>, f: impl Fn(Vector3<f64>) -> Vector3<f64>) -> SVector<f64, 21> {
        let mut y = *x;
        for k in 0..6 {
            set_node(&mut y, k, f(node(x, k)));
        }
        y
    }

    /// A skewed triangle with neighbours folded by `folds` (rad, about each edge, towards +n),
    /// each neighbour's tip at fraction `frac` along its edge and height `h` times its length.
    fn bent_patch(folds: [f64; 3], thetas: [f64; 3]) -> SVector<f64, 21> {
        let v = [
            Vector3::new(0.001, -0.002, 0.0005),
            Vector3::new(0.011, 0.001, -0.001),
            Vector3::new(0.004, 0.009, 0.002),
        ];
        let n = (v[1] - v[0]).cross(&(v[2] - v[0])).normalize();
        let (frac, h) = ([0.4, 0.55, 0.7], [0.8, 0.95, 0.7]);
        let mut x = SVector::zeros();
        for i in 0..3 {
            set_node(&mut x, i, v[i]);
            let (p, q) = (v[(i + 1) % 3], v[(i + 2) % 3]);
            let e = q - p;
            let u = e.cross(&n).normalize();
            let d = u * folds[i].cos() + n * folds[i].sin();
            set_node(&mut x, 3 + i, p + e * frac[i] + d * (h[i] * e.norm()));
            x[18 + i] = thetas[i];
        }
        x
    }

    fn ad(x: &SVector<f64, 21>, r: &MidEdgeRest) -> Derivs<21> {
        evaluate(&MidEdge, x, r, Backend::Ad, HessianMode::Exact)
    }

    /// Max relative differences (value, gradient, Hessian) of two triples, scaled by
    /// `max|H| s^2`, `max|H| s` and `max|H|` where those exceed the entries (a rest state).
    fn scaled_errs(a: &Derivs<21>, b: &Derivs<21>, s: f64) -> [f64; 3] {
        let hs = max_abs(a.hess.as_slice());
        let ev = (a.value - b.value).abs() / a.value.abs().max(hs * s * s);
        let eg = max_abs((a.grad - b.grad).as_slice()) / max_abs(a.grad.as_slice()).max(hs * s);
        [ev, eg, max_abs((a.hess - b.hess).as_slice()) / hs]
    }

    #[test]
    fn analytic_chain_rule_equals_the_generic_ad() {
        // Random bent states (folds +-0.6 rad, nodes jittered by 20 % of the edge, thetas
        // +-0.3 rad), curved rest, 0 to 3 boundary edges, both signs; and the rest state.
        // Value, gradient and Hessian of the analytic backend equal Backend::Ad to 1e-10.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let rest_x = bent_patch([0.3, -0.2, 0.5], [0.0; 3]);
        let mut worst = [0.0f64; 3];
        for boundary in [[false; 3], [false, true, false], [true, false, true], [true; 3]] {
            for sign in [[1.0, -1.0, 1.0], [-1.0, 1.0, -1.0]] {
                let r = MidEdgeRest::new(&rest_x, &layout(boundary, sign), 1e-3, 0.3).unwrap();
                for case in 0..12 {
                    let mut x = if case == 0 {
                        rest_x
                    } else {
                        bent_patch([rnd() * 0.6, rnd() * 0.6, rnd() * 0.6], [rnd() * 0.3, rnd() * 0.3, rnd() * 0.3])
                    };
                    if case > 1 {
                        for k in 0..18 {
                            x[k] += 0.002 * rnd();
                        }
                    }
                    let (a, f) = (ad(&x, &r), MidEdge.analytic(&x, &r).unwrap());
                    let e = scaled_errs(&a, &f, stencil_size(&x));
                    // The gradient-only path: the same value bit for bit, the same gradient
                    // to round-off.
                    let (v, g) = MidEdge.analytic_gradient(&x, &r).unwrap();
                    let gmax = max_abs(a.hess.as_slice()) * stencil_size(&x);
                    assert_eq!(v, f.value, "{boundary:?} {sign:?} case {case}");
                    assert!((g - f.grad).amax() <= 1e-12 * gmax.max(f.grad.amax()), "case {case}: gradient path");
                    for k in 0..3 {
                        worst[k] = worst[k].max(e[k]);
                    }
                    assert!(e.iter().all(|&v| v <= 1e-10), "{boundary:?} {sign:?} case {case}: {e:?}");
                }
            }
        }
        eprintln!(
            "analytic vs ad: max relative error value {:e}, gradient {:e}, Hessian {:e}",
            worst[0], worst[1], worst[2]
        );
    }

    #[test]
    fn layouts_of_the_four_node_plate() {
        // Triangles [0, 1, 2], [1, 0, 3]; edges [0,1], [0,2], [0,3], [1,2], [1,3]; the shared
        // edge 0-1 is edge 2 of both, run 0 -> 1 by the first (s = +1), 1 -> 0 by the second.
        let m = crate::mesh::generate::four_node();
        let l = layouts(&m, &Topology::new(&m).unwrap()).unwrap();
        let want0 = TriangleLayout {
            nodes: [0, 1, 2, 0, 1, 3],
            edges: [3, 1, 0],
            boundary: [true, true, false],
            sign: [1.0, -1.0, 1.0],
        };
        let want1 = TriangleLayout {
            nodes: [1, 0, 3, 1, 0, 2],
            edges: [2, 4, 0],
            boundary: [true, true, false],
            sign: [1.0, -1.0, -1.0],
        };
        assert_eq!(l, vec![want0, want1]);
        let q = m.dofs();
        let x = stencil_coordinates(&q, &[0.1, 0.2, 0.3, 0.4, 0.5], &l[1]);
        assert_eq!((x[18], x[19], x[20]), (0.3, 0.5, 0.1));
        assert_eq!((x[15], x[16], x[17]), (q[6], q[7], q[8]));
        let d = l[1].dofs(12);
        assert_eq!((d[0], d[5], d[15], d[18], d[19], d[20]), (3, 2, 6, 14, 16, 12));
        let other = Topology::new(&crate::mesh::generate::zigzag_lattice(3, 1, 1.0).unwrap()).unwrap();
        let e = layouts(&m, &other).unwrap_err();
        assert!(e.to_string().starts_with("midedge: triangle 0 [0, 1, 2]: edge (1, 2) is not in the topology"), "{e}");
    }

    #[test]
    fn both_faces_of_an_edge_see_the_same_mid_edge_normal() {
        // The four-node plate folded, theta 0.3 on the shared edge: m from each face agrees.
        let mut m = crate::mesh::generate::four_node();
        m.positions[3].z = 0.004;
        m.positions[2].z = -0.002;
        let l = layouts(&m, &Topology::new(&m).unwrap()).unwrap();
        let thetas = [0.0, 0.0, 0.0, 0.0, 0.0];
        let mut th = thetas;
        th[0] = 0.3;
        let ms: Vec<Vector3<f64>> = l
            .iter()
            .map(|t| mid_edge_normals(&stencil_coordinates(&m.dofs(), &th, t), &t.boundary, &t.sign)[2])
            .collect();
        assert!((ms[0] - ms[1]).norm() < 1e-15, "{} vs {}", ms[0], ms[1]);
        assert!((ms[0].norm() - 1.0).abs() < 1e-15);
        // theta turns m about g = (x1 - x0)/l = +x by the right-hand rule: from nbar towards x x nbar.
        let m0 = mid_edge_normals(&stencil_coordinates(&m.dofs(), &thetas, &l[0]), &l[0].boundary, &l[0].sign)[2];
        let want = m0 * 0.3f64.cos() + Vector3::x().cross(&m0) * 0.3f64.sin();
        assert!((ms[0] - want).norm() < 1e-15);
    }

    #[test]
    fn inscribed_equilateral_triangle_has_the_exact_sphere_shape_operator() {
        // Vertices on a sphere of radius R = 0.05 m at polar angle 0.1; neighbours mirrored across
        // the planes through the centre and each edge. II = a / R_m exactly, a the metric,
        // R_m = |edge midpoint| (module docs), relative 1e-12.
        let (r, beta) = (0.05, 0.1f64);
        let v: [Vector3<f64>; 3] = std::array::from_fn(|i| {
            let a = std::f64::consts::FRAC_PI_2 + 2.0 * std::f64::consts::PI / 3.0 * i as f64;
            Vector3::new(beta.sin() * a.cos(), beta.sin() * a.sin(), beta.cos()) * r
        });
        let mut x = SVector::zeros();
        for i in 0..3 {
            set_node(&mut x, i, v[i]);
            let k = v[(i + 1) % 3].cross(&v[(i + 2) % 3]).normalize();
            set_node(&mut x, 3 + i, v[i] - k * (2.0 * v[i].dot(&k)));
        }
        let rm = ((v[1] + v[2]) * 0.5).norm();
        let (e1, e2) = (v[1] - v[0], v[2] - v[0]);
        let a = [[e1.dot(&e1), e1.dot(&e2)], [e1.dot(&e2), e2.dot(&e2)]];
        let ii = second_fundamental_form(&x, &[false; 3], &[1.0, -1.0, 1.0]);
        for (p, q) in ii.iter().flatten().zip(a.iter().flatten()) {
            assert!((p - q / rm).abs() < 1e-12 * a[0][0] / rm, "{ii:?} vs {a:?} / {rm}");
        }
        let h = mean_curvature(&x, &[false; 3], &[1.0; 3]);
        assert!((h * rm - 1.0).abs() < 1e-12, "{h}");
    }

    #[test]
    fn rest_state_has_zero_energy_and_gradient() {
        // A curved rest patch (folds 0.3, -0.2, 0.5 rad), all interior and with edge 1 on the
        // boundary: E = 0 exactly in f64; by AD |E| <= 1e-12 max|H| s^2, |g| <= 1e-12 max|H| s.
        let x = bent_patch([0.3, -0.2, 0.5], [0.0; 3]);
        for boundary in [[false; 3], [false, true, false]] {
            let r = MidEdgeRest::new(&x, &layout(boundary, [1.0, -1.0, 1.0]), 1e-3, 0.3).unwrap();
            let d = ad(&x, &r);
            assert_eq!(MidEdge.energy(&x, &r), 0.0);
            // The tape evaluates II in another order: its value is 0 up to round-off.
            let s = stencil_size(&x);
            let scale = max_abs(d.hess.as_slice()) * s;
            assert!(d.value.abs() <= 1e-12 * scale * s, "{}", d.value);
            assert!(scale > 0.0 && max_abs(d.grad.as_slice()) <= 1e-12 * scale, "{:?}", d.grad);
        }
    }

    #[test]
    fn rigid_motions_leave_the_energy_unchanged_and_dummies_do_not_enter() {
        let rest_x = bent_patch([0.3, -0.2, 0.5], [0.0; 3]);
        let x = bent_patch([-0.1, 0.4, 0.2], [0.05, -0.1, 0.2]);
        let r = MidEdgeRest::new(&rest_x, &layout([false, true, false], [1.0, 1.0, -1.0]), 1e-3, 0.3).unwrap();
        let e = MidEdge.energy(&x, &r);
        assert!(e > 0.0);
        let rot = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.3, -1.0, 0.7)), 2.1);
        let t = Vector3::new(0.5, -0.2, 1.3);
        let y = map_nodes(&x, |p| rot * p + t);
        let ey = MidEdge.energy(&y, &r);
        assert!(rel_err_scalar(ey, e) < 1e-12, "{ey} vs {e}");
        // Edge 1 is a boundary edge: its dummy o1 (DOFs 12..15) does not enter, exactly.
        let mut z = x;
        set_node(&mut z, 4, Vector3::new(7.0, -3.0, 2.0));
        assert_eq!(MidEdge.energy(&z, &r), e);
        let d = ad(&x, &r);
        assert!(d.grad.fixed_rows::<3>(12).iter().all(|g| *g == 0.0));
        assert!(d.hess.fixed_rows::<3>(12).iter().all(|g| *g == 0.0));
    }

    /// `E / E_continuum - 1` of the flat equilateral patch of edge `l` mapped radially onto
    /// the surface by `f`, theta 0, all interior, D = 1e-3 N m.
    fn patch_ratio(l: f64, nu: f64, f: impl Fn(Vector3<f64>) -> Vector3<f64>, e_cont: f64) -> f64 {
        let x0 = patch(l);
        let r = MidEdgeRest::new(&x0, &layout([false; 3], [1.0, -1.0, 1.0]), 1e-3, nu).unwrap();
        MidEdge.energy(&map_nodes(&x0, f), &r) / (e_cont * 1e-3 * r.area) - 1.0
    }

    #[test]
    fn sphere_gives_the_kirchhoff_energy() {
        // Flat patch, l = 1 cm, projected radially onto a sphere of radius R touching z = 0 at
        // the centroid (centre (0, 0, -R)): E = D (1 + nu) A_bar / R^2 to O((l/R)^2).
        // Measured -1.417e-4 (l/R = 0.01) and -5.664e-4 (0.02) for both nu: second order.
        let l = 0.01;
        for nu in [0.0, 0.3] {
            let errs = [0.01, 0.02].map(|lr| {
                let rad = l / lr;
                let c = Vector3::new(0.0, 0.0, -rad);
                let err = patch_ratio(l, nu, |p| c + (p - c) * (rad / (p - c).norm()), (1.0 + nu) / (rad * rad));
                eprintln!("sphere l/R = {lr}, nu = {nu}: E / (D (1 + nu) A / R^2) - 1 = {err:e}");
                assert!(err.abs() < 1e-3, "{err}");
                err
            });
            assert!((errs[1] / errs[0] - 4.0).abs() < 0.05, "{errs:?}");
        }
    }

    /// Roll the plane z = 0 onto the cylinder of radius `rad` (m) with axis through
    /// (0, 0, -R) along `(cos a, sin a, 0)`, arc length across the axis preserved (an isometry
    /// of the surface: the secant triangles' edges shrink by O((l/R)^2) only).
    fn onto_cylinder(p: Vector3<f64>, rad: f64, a: f64) -> Vector3<f64> {
        let (axis, perp) = (Vector3::new(a.cos(), a.sin(), 0.0), Vector3::new(-a.sin(), a.cos(), 0.0));
        let (u, w) = (p.dot(&axis), p.dot(&perp));
        axis * u + perp * (rad * (w / rad).sin()) + Vector3::z() * (rad * ((w / rad).cos() - 1.0))
    }

    #[test]
    fn cylinder_single_patch_at_theta_zero() {
        // theta = 0: the secant faces tilt (a 3-fold term) and nbar averages the tilt away, so
        // S = K to leading order and E = 1/2 D A / R^2 (any nu) to O(l/R).
        let l = 0.01;
        for deg in [0.0, 20.0, 45.0] {
            for nu in [0.0, 0.3] {
                let rad = l / 0.01;
                let a = f64::to_radians(deg);
                let err = patch_ratio(l, nu, |p| onto_cylinder(p, rad, a), 0.5 / (rad * rad));
                eprintln!(
                    "cylinder single stencil, axis {deg} deg, nu = {nu}, theta = 0: E / (D A / (2 R^2)) - 1 = {err:e}"
                );
                // Measured -1.25e-5, -1.09e-5 (nu 0) / -1.14e-5 (nu 0.3), -1.15e-5 / -1.18e-5.
                assert!(err.abs() < 2e-5, "{err}");
            }
        }
    }

    /// Newton on `thetas` (rad) for the energy `total(thetas)` of `stencils`: returns the
    /// minimizer after `iters` steps and the final max |dE/dtheta|.
    fn minimize_thetas(
        stencils: &[(SVector<f64, 21>, MidEdgeRest, [usize; 3])],
        n_thetas: usize,
        iters: usize,
    ) -> (DVector<f64>, f64) {
        let mut th = DVector::zeros(n_thetas);
        let mut gmax = f64::INFINITY;
        for _ in 0..=iters {
            let mut g = DVector::zeros(n_thetas);
            let mut h = DMatrix::zeros(n_thetas, n_thetas);
            for (x, r, e) in stencils {
                let mut x = *x;
                for i in 0..3 {
                    x[18 + i] = th[e[i]];
                }
                let d = ad(&x, r);
                for i in 0..3 {
                    g[e[i]] += d.grad[18 + i];
                    for j in 0..3 {
                        h[(e[i], e[j])] += d.hess[(18 + i, 18 + j)];
                    }
                }
            }
            gmax = g.amax();
            if gmax == 0.0 {
                break;
            }
            let step = h.cholesky().expect("theta Hessian positive definite").solve(&g);
            th -= step;
        }
        (th, gmax)
    }

    #[test]
    fn one_triangle_alone_relaxes_all_bending_through_its_thetas() {
        // The patch on a cylinder (axis 20 deg): Newton on its own three thetas drives E to 0
        // (why the thetas must be shared: tested on a lattice below).
        let x0 = patch(0.01);
        let r = MidEdgeRest::new(&x0, &layout([false; 3], [1.0; 3]), 1e-3, 0.3).unwrap();
        let x = map_nodes(&x0, |p| onto_cylinder(p, 1.0, 0.35));
        let e0 = MidEdge.energy(&x, &r);
        let (th, _) = minimize_thetas(&[(x, r, [0, 1, 2])], 3, 8);
        let mut y = x;
        y.fixed_rows_mut::<3>(18).copy_from(&th);
        let e = MidEdge.energy(&y, &r);
        eprintln!("one triangle: E(theta = 0) = {e0:e} J, E(best thetas {:?}) = {e:e} J", th.as_slice());
        assert!(e < 1e-20 * e0.max(1.0), "{e} vs {e0}");
    }

    #[test]
    fn rolled_lattice_with_shared_thetas_gives_the_cylinder_energy() {
        // A 12 x 10-row equilateral lattice (l = 1 cm), centred, rotated by the axis angle and
        // rolled onto a cylinder of R = 1 m (l/R = 0.01); thetas shared between
        // the two faces of each edge, minimised by Newton (boundary thetas free). The triangles
        // within 2 l of the centre (flat centroids) then have E / (1/2 D A / R^2) = 1 to 1e-2.
        let (l, rad, nu) = (0.01, 1.0, 0.3);
        let mut mesh = crate::mesh::generate::zigzag_lattice(12, 10, l).unwrap();
        let c = mesh.positions.iter().sum::<Vector3<f64>>() / mesh.n_nodes() as f64;
        for p in &mut mesh.positions {
            *p -= c;
        }
        let topo = Topology::new(&mesh).unwrap();
        let lay = layouts(&mesh, &topo).unwrap();
        let zero = vec![0.0; topo.edges.len()];
        let flat = mesh.dofs();
        for deg in [0.0, 20.0, 45.0] {
            let a = f64::to_radians(deg);
            let bent: Vec<f64> = mesh
                .positions
                .iter()
                .flat_map(|p| {
                    let q = onto_cylinder(*p, rad, a);
                    [q.x, q.y, q.z]
                })
                .collect();
            let mut stencils = Vec::new();
            let mut centre = Vec::new();
            for (t, tl) in lay.iter().enumerate() {
                let r = MidEdgeRest::new(&stencil_coordinates(&flat, &zero, tl), tl, 1e-3, nu).unwrap();
                stencils.push((stencil_coordinates(&bent, &zero, tl), r, tl.edges));
                let tri = mesh.triangles[t];
                let cen = (mesh.positions[tri[0]] + mesh.positions[tri[1]] + mesh.positions[tri[2]]) / 3.0;
                if cen.norm() < 2.0 * l {
                    centre.push(t);
                }
            }
            let (th, gmax) = minimize_thetas(&stencils, topo.edges.len(), 6);
            let ratio = |thetas: &DVector<f64>, set: &[usize]| {
                let (mut e, mut ec) = (0.0, 0.0);
                for &t in set {
                    let (x, r, ed) = &stencils[t];
                    let mut x = *x;
                    for i in 0..3 {
                        x[18 + i] = thetas[ed[i]];
                    }
                    e += MidEdge.energy(&x, r);
                    ec += 0.5 * 1e-3 * r.area / (rad * rad);
                }
                e / ec - 1.0
            };
            let all: Vec<usize> = (0..stencils.len()).collect();
            let th0 = DVector::zeros(topo.edges.len());
            let (r0, r1) = (ratio(&th0, &centre), ratio(&th, &centre));
            let (t0, t1) = (ratio(&th0, &all), ratio(&th, &all));
            eprintln!(
                "  whole lattice ({} triangles): E/(D A/(2R^2)) - 1 = {t0:e} at theta = 0, {t1:e} at the minimum",
                all.len()
            );
            let inner: f64 =
                centre.iter().flat_map(|&t| stencils[t].2).map(|e| th[e].abs()).fold(0.0, crate::solve::max_nan);
            eprintln!(
                "lattice on cylinder, axis {deg} deg: {} centre triangles, E/(D A/(2R^2)) - 1 = {r0:e} at theta = 0, \
                 {r1:e} at the minimum (max|dE/dtheta| {gmax:e} J, max centre |theta| {inner:e} rad, max |theta| {:e})",
                centre.len(),
                th.amax()
            );
            // Measured: r0 = -1.25e-5, -1.14e-5, -1.18e-5 (about -(l/R)^2 / 8); r1 = -4.2e-4,
            // -3.6e-4, -1.9e-4 (the boundary thetas' field, 2e-3 rad at the rim, 4e-6 rad here).
            assert!(r0.abs() < 2e-5, "{r0}");
            assert!(r1.abs() < 1e-3, "{r1}");
            assert!(t1 <= t0, "{t1} > {t0}");
        }
    }

    #[test]
    fn ad_agrees_with_num_dual_and_finite_differences_at_a_bent_state() {
        // Nonzero thetas, edge 2 on the boundary, edges 0 and 1 interior; curved rest.
        let rest_x = bent_patch([0.3, -0.2, 0.5], [0.0; 3]);
        let x = bent_patch([-0.1, 0.4, 0.2], [0.05, -0.1, 0.2]);
        let r = MidEdgeRest::new(&rest_x, &layout([false, false, true], [-1.0, 1.0, 1.0]), 1e-3, 0.3).unwrap();
        let (a, n) = (ad(&x, &r), numdual::derivs(&MidEdge, &x, &r));
        compare_derivs("AD vs num-dual", &a, &n, 1e-9).unwrap();
        let fwd = crate::diff::forward::derivs::<MidEdge, 21>(&MidEdge, &x, &r);
        compare_derivs("forward vs num-dual", &fwd, &n, 1e-9).unwrap();
        check_ad_vs_fd::<MidEdge, 21>(&MidEdge, &x, &r, 1e-6, 1e-5).unwrap();
    }

    #[test]
    fn one_theta_on_a_flat_patch_costs_two_over_sqrt3_d_sin_squared() {
        // Flat rest, flat state, theta_0 only: b_0 = s_0 sin(theta), II = 4 A w0 [[1, 1], [1, 1]],
        // M = (2/sqrt 3) w0 [[1, 1], [1, 1]] (rank one, tr(MM) = (tr M)^2 = 16/3 w0^2, so nu
        // drops out): E = A D 8/3 sin^2(theta) / l^2 = (2/sqrt 3) D sin^2(theta), exact on the
        // flat patch; E = 1/2 k theta^2 with k = 4 D / sqrt 3 to leading order.
        let (d, th) = (1e-3, 1e-4);
        for nu in [0.0, 0.3] {
            let x0 = patch(0.01);
            let r = MidEdgeRest::new(&x0, &layout([false; 3], [-1.0, 1.0, 1.0]), d, nu).unwrap();
            let mut x = x0;
            x[18] = th;
            let e = MidEdge.energy(&x, &r);
            let k = 4.0 * d / S3;
            assert!(rel_err_scalar(e, 0.5 * k * th * th) < 1e-6, "{e}");
            assert!(rel_err_scalar(e, 2.0 / S3 * d * th.sin() * th.sin()) < 1e-12, "{e}");
            let kh = ad(&x0, &r).hess[(18, 18)];
            assert!(rel_err_scalar(kh, k) < 1e-12, "{kh} vs {k}");
        }
    }

    #[test]
    fn degenerate_current_states_are_nan() {
        let x0 = patch(0.01);
        let r = MidEdgeRest::new(&x0, &layout([false; 3], [1.0; 3]), 1e-3, 0.3).unwrap();
        let mut flat_tri = x0;
        set_node(&mut flat_tri, 2, (node(&x0, 0) + node(&x0, 1)) * 0.5);
        let mut folded = x0;
        set_node(&mut folded, 3, node(&x0, 0));
        for x in [flat_tri, folded] {
            assert!(MidEdge.energy(&x, &r).is_nan());
            let d = ad(&x, &r);
            assert!(d.value.is_nan() && d.grad.iter().any(|g| g.is_nan()));
        }
    }

    #[test]
    fn bad_rest_data_are_located_errors() {
        let mut x = patch(0.01);
        let lay = TriangleLayout { nodes: [7, 8, 9, 1, 2, 3], ..layout([false; 3], [1.0; 3]) };
        let e = MidEdgeRest::new(&x, &lay, 1e-3, 0.6).unwrap_err();
        assert_eq!(
            e.to_string(),
            "midedge: triangle [7, 8, 9]: poisson_ratio = 0.6 is invalid: expected -1 < nu <= 0.5"
        );
        assert!(MidEdgeRest::new(&x, &lay, 1e-3, 0.5).is_ok());
        let e = MidEdgeRest::new(&x, &lay, 0.0, 0.3).unwrap_err();
        assert!(e.to_string().starts_with("midedge: triangle [7, 8, 9]: plate rigidity D (N m) = 0"), "{e}");
        // The neighbour across edge 1 = (v2, v0) folded back onto the triangle: n' = -n.
        let mut folded = x;
        set_node(&mut folded, 4, node(&x, 1));
        let e = MidEdgeRest::new(&folded, &lay, 1e-3, 0.3).unwrap_err();
        assert!(
            e.to_string().starts_with("midedge: triangle [7, 8, 9]: rest second fundamental form (m) = NaN"),
            "{e}"
        );
        // Its tip on the edge: a degenerate neighbour.
        let mid = (node(&x, 0) + node(&x, 2)) * 0.5;
        set_node(&mut x, 4, mid);
        let e = MidEdgeRest::new(&x, &lay, 1e-3, 0.3).unwrap_err();
        assert!(e.to_string().starts_with("midedge: triangle [7, 8, 9]: neighbour across edge 1 (node 2)"), "{e}");
        let v0 = node(&x, 0);
        set_node(&mut x, 1, v0);
        let e = MidEdgeRest::new(&x, &lay, 1e-3, 0.3).unwrap_err();
        assert_eq!(
            e.to_string(),
            "midedge: triangle [7, 8, 9]: rest area (m^2) = 0 is invalid: expected a non-degenerate rest triangle"
        );
    }
}

#[cfg(all(test, feature = "testing"))]
mod property_tests {
    use super::*;
    use crate::testing::proptest::prelude::*;

    /// A random triangle (size 1 m, [`crate::testing::triangle_coords`]) with neighbours at
    /// fractions in [0.2, 0.8] along their edges, heights [0.5, 1.2] l, folded by up to
    /// +-0.8 rad; rest folds up to +-0.5 rad on the same base; thetas in [-0.3, 0.3] rad; a
    /// random boundary pattern and signs; D log-uniform in [1e-4, 1e2] N m, nu in (-0.9, 0.5).
    fn cases() -> impl Strategy<Value = (SVector<f64, 21>, MidEdgeRest)> {
        (
            crate::testing::triangle_coords(1.0),
            prop::array::uniform3((0.2..0.8f64, 0.5..1.2f64, -0.8..0.8f64, -0.5..0.5f64)),
            prop::array::uniform3(-0.3..0.3f64),
            0..8usize,
            0..8usize,
            crate::testing::log_uniform(1e-4, 1e2),
            -0.9..0.5f64,
        )
            .prop_map(|(tri, nb, thetas, bmask, smask, d, nu)| {
                let v = [node(&tri, 0), node(&tri, 1), node(&tri, 2)];
                let n = (v[1] - v[0]).cross(&(v[2] - v[0])).normalize();
                let (mut x, mut xr) = (SVector::<f64, 21>::zeros(), SVector::<f64, 21>::zeros());
                for i in 0..3 {
                    x.fixed_rows_mut::<3>(3 * i).copy_from(&v[i]);
                    let (p, q) = (v[(i + 1) % 3], v[(i + 2) % 3]);
                    let e = q - p;
                    let u = e.cross(&n).normalize();
                    let (f, h, fold, rest_fold) = nb[i];
                    let tip = |a: f64| p + e * f + (u * a.cos() + n * a.sin()) * (h * e.norm());
                    x.fixed_rows_mut::<3>(9 + 3 * i).copy_from(&tip(fold));
                    xr.fixed_rows_mut::<3>(9 + 3 * i).copy_from(&tip(rest_fold));
                    x[18 + i] = thetas[i];
                }
                xr.fixed_rows_mut::<9>(0).copy_from(&x.fixed_rows::<9>(0));
                let lay = TriangleLayout {
                    nodes: [0, 1, 2, 3, 4, 5],
                    edges: [0, 1, 2],
                    boundary: std::array::from_fn(|i| bmask & (1 << i) != 0),
                    sign: std::array::from_fn(|i| if smask & (1 << i) != 0 { -1.0 } else { 1.0 }),
                };
                (x, MidEdgeRest::new(&xr, &lay, d, nu).expect("well-shaped rest patch"))
            })
    }

    /// Rest data for which `x` (thetas included) is the rest state, constants kept from `r`.
    fn rest_from(x: &SVector<f64, 21>, r: &MidEdgeRest) -> MidEdgeRest {
        let lay = TriangleLayout { nodes: [0, 1, 2, 3, 4, 5], edges: [0, 1, 2], boundary: r.boundary, sign: r.sign };
        let base = MidEdgeRest::new(x, &lay, r.d, r.nu).expect("well-shaped patch");
        MidEdgeRest { ii_bar: second_fundamental_form(x, &r.boundary, &r.sign), ..base }
    }

    crate::stencil_property_tests!(midedge_props, MidEdge, 21, cases(), rest_from = Some(rest_from));
}
