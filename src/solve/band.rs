//! Banded Cholesky (LLT) for narrow meshes: strips, ribbons, cantilevers.
//!
//! After a reverse Cuthill–McKee ordering (or the matrix's own order, whichever has the
//! smaller half-bandwidth `b`), every non-zero of the lower triangle lies within `b` of the
//! diagonal, and so does every non-zero of the Cholesky factor. The factor is stored as
//! `n` dense columns of `b + 1` entries and computed right-looking, one rank-1 update of a
//! `b x b` triangle per column: `n b^2 / 2` multiply-adds in contiguous, vectorizable loops
//! with no index indirection. For a strip `W` nodes wide and `L` long, `b ~ 3 W`, so the
//! cost grows linearly with the length, as for a nested-dissection sparse factorization,
//! but with a much smaller constant. For wide meshes the band is too wide and the general
//! supernodal factorization wins; [`super::LinearSolver`] picks by storage size.
//!
//! The kernels are compiled twice, with and without AVX2 + FMA, and the variant is chosen at
//! run time (`is_x86_feature_detected!`); both give the same factor up to round-off.

use faer::sparse::SymbolicSparseColMatRef;

/// A banded Cholesky factorization of one sparsity pattern (lower triangle, CSC), reused
/// for every matrix with that pattern: analysis once, then numeric factorizations and
/// solves that allocate nothing.
#[derive(Clone, Debug)]
pub struct BandCholesky {
    n: usize,
    /// Half-bandwidth in the permuted order.
    bw: usize,
    /// `perm[new] = old` (old: the matrix's index).
    perm: Vec<usize>,
    /// For each stored entry of the input's value array, its index in `l`.
    map: Vec<usize>,
    /// Column-major band: column `j` holds rows `j ..= j + bw + PAD` at
    /// `l[j stride + (i - j)]`, `stride = bw + 1 + PAD`; rows past `j + bw` or `n - 1` are
    /// padding, always 0 (they let the blocked update run over whole blocks).
    l: Vec<f64>,
    /// Permuted right-hand side.
    work: Vec<f64>,
}

/// Zero rows stored below each column's band, so that a block of [`BLOCK`] source columns
/// can be read over one common row range.
const PAD: usize = BLOCK - 1;

/// Source columns per rank-`BLOCK` update.
const BLOCK: usize = 4;

/// Storage per column for half-bandwidth `bw`.
fn stride(bw: usize) -> usize {
    bw + 1 + PAD
}

/// Half-bandwidth of `pattern` under `inv` (`inv[old] = new`).
fn bandwidth(pattern: SymbolicSparseColMatRef<'_, usize>, inv: &[usize]) -> usize {
    let (ptr, rows) = (pattern.col_ptr(), pattern.row_idx());
    let mut bw = 0;
    for c in 0..pattern.ncols() {
        for &r in &rows[ptr[c]..ptr[c + 1]] {
            bw = bw.max(inv[r].abs_diff(inv[c]));
        }
    }
    bw
}

/// Reverse Cuthill–McKee ordering (`perm[new] = old`) of the symmetric graph whose lower
/// triangle is `pattern`; each connected component starts from a pseudo-peripheral vertex.
fn reverse_cuthill_mckee(pattern: SymbolicSparseColMatRef<'_, usize>) -> Vec<usize> {
    let n = pattern.ncols();
    let (ptr, rows) = (pattern.col_ptr(), pattern.row_idx());
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for c in 0..n {
        for &r in &rows[ptr[c]..ptr[c + 1]] {
            if r != c {
                adj[r].push(c);
                adj[c].push(r);
            }
        }
    }
    let degree: Vec<usize> = adj.iter().map(Vec::len).collect();
    for a in &mut adj {
        a.sort_by_key(|&v| (degree[v], v));
    }
    let mut visited = vec![false; n];
    let mut level = vec![usize::MAX; n];
    let mut order = Vec::with_capacity(n);
    // Breadth-first search from `start` over unvisited vertices; returns the last level's
    // vertex of smallest degree and the depth.
    let bfs = |start: usize, visited: &[bool], level: &mut Vec<usize>| -> (usize, usize) {
        let mut queue = vec![start];
        let mut touched = vec![start];
        level[start] = 0;
        let mut head = 0;
        while head < queue.len() {
            let v = queue[head];
            head += 1;
            for &w in &adj[v] {
                if !visited[w] && level[w] == usize::MAX {
                    level[w] = level[v] + 1;
                    queue.push(w);
                    touched.push(w);
                }
            }
        }
        let depth = level[*queue.last().expect("start")];
        let far = queue.iter().copied().filter(|&v| level[v] == depth).min_by_key(|&v| (degree[v], v)).expect("start");
        for v in touched {
            level[v] = usize::MAX;
        }
        (far, depth)
    };
    let mut by_degree: Vec<usize> = (0..n).collect();
    by_degree.sort_by_key(|&v| (degree[v], v));
    for &seed in &by_degree {
        if visited[seed] {
            continue;
        }
        // Pseudo-peripheral start: walk to the far end until the depth stops growing.
        let (mut start, mut depth) = (seed, 0);
        for _ in 0..8 {
            let (far, d) = bfs(start, &visited, &mut level);
            if d <= depth && depth > 0 {
                break;
            }
            (start, depth) = (far, d);
        }
        let first = order.len();
        order.push(start);
        visited[start] = true;
        let mut head = first;
        while head < order.len() {
            let v = order[head];
            head += 1;
            for &w in &adj[v] {
                if !visited[w] {
                    visited[w] = true;
                    order.push(w);
                }
            }
        }
    }
    order.reverse();
    order
}

impl BandCholesky {
    /// Analyse the lower-triangle pattern of an `n x n` matrix (rows sorted or not): choose
    /// the ordering (identity or reverse Cuthill–McKee, the narrower band) and size the
    /// storage.
    pub fn new(pattern: SymbolicSparseColMatRef<'_, usize>) -> Self {
        let n = pattern.ncols();
        let identity: Vec<usize> = (0..n).collect();
        let rcm = reverse_cuthill_mckee(pattern);
        let mut inv_rcm = vec![0; n];
        for (new, &old) in rcm.iter().enumerate() {
            inv_rcm[old] = new;
        }
        let (bw_id, bw_rcm) = (bandwidth(pattern, &identity), bandwidth(pattern, &inv_rcm));
        let (perm, inv, bw) = if bw_rcm < bw_id { (rcm, inv_rcm, bw_rcm) } else { (identity.clone(), identity, bw_id) };
        let ld = stride(bw);
        let (ptr, rows) = (pattern.col_ptr(), pattern.row_idx());
        let mut map = Vec::with_capacity(rows.len());
        for c in 0..n {
            for &r in &rows[ptr[c]..ptr[c + 1]] {
                let (i, j) = (inv[r].max(inv[c]), inv[r].min(inv[c]));
                map.push(j * ld + (i - j));
            }
        }
        Self { n, bw, perm, map, l: vec![0.0; n * ld], work: vec![0.0; n] }
    }

    /// Matrix size.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Half-bandwidth after the ordering.
    pub fn bandwidth(&self) -> usize {
        self.bw
    }
    /// Multiply-adds of one factorization, `sum_j m_j (m_j - 1) / 2` with `m_j` the stored
    /// rows of column `j`.
    pub fn flops(&self) -> f64 {
        (0..self.n).map(|j| (self.bw.min(self.n - 1 - j) + 1) as f64).map(|m| m * (m - 1.0) / 2.0).sum()
    }
    /// Stored factor entries, `n (b + 1 + PAD)`.
    pub fn len_val(&self) -> usize {
        self.l.len()
    }

    /// Factorize the matrix with the analysed pattern and `values` (its value array). `Err(k)`:
    /// pivot `k` (permuted order) is not positive, the matrix is not positive definite;
    /// the factor is then unusable until the next successful call.
    pub fn factorize(&mut self, values: &[f64]) -> Result<(), usize> {
        assert_eq!(values.len(), self.map.len(), "matrix pattern differs from the analysed one");
        self.l.fill(0.0);
        for (&k, &v) in self.map.iter().zip(values) {
            self.l[k] += v;
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { factor_avx2(&mut self.l, self.n, self.bw) };
        }
        factor_kernel::<false>(&mut self.l, self.n, self.bw)
    }

    /// Solve `A x = rhs` in place with the last successful factorization.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        assert_eq!(rhs.len(), self.n, "right-hand side size");
        for (w, &p) in self.work.iter_mut().zip(&self.perm) {
            *w = rhs[p];
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: as in `factorize`.
            unsafe { solve_avx2(&self.l, &mut self.work, self.n, self.bw) };
        } else {
            solve_kernel::<false>(&self.l, &mut self.work, self.n, self.bw);
        }
        #[cfg(not(target_arch = "x86_64"))]
        solve_kernel::<false>(&self.l, &mut self.work, self.n, self.bw);
        for (w, &p) in self.work.iter().zip(&self.perm) {
            rhs[p] = *w;
        }
    }
}

/// `a - b c`, fused when `FMA` (only call with `FMA` inside an FMA-enabled function).
#[inline(always)]
fn mul_sub<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { (-b).mul_add(c, a) } else { a - b * c }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn factor_avx2(l: &mut [f64], n: usize, bw: usize) -> Result<(), usize> {
    factor_kernel::<true>(l, n, bw)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn solve_avx2(l: &[f64], x: &mut [f64], n: usize, bw: usize) {
    solve_kernel::<true>(l, x, n, bw)
}

/// Right-looking banded Cholesky in place (storage as in [`BandCholesky`]), blocked: the
/// columns of a block of [`BLOCK`] are factorized among themselves, then the later columns
/// they reach get one rank-`BLOCK` update (`BLOCK` multiply-adds per load and store of a
/// target entry, where a rank-1 update does one).
#[inline(always)]
fn factor_kernel<const FMA: bool>(l: &mut [f64], n: usize, bw: usize) -> Result<(), usize> {
    let ld = stride(bw);
    let mut jb = 0;
    while jb < n {
        let nb = BLOCK.min(n - jb);
        for j in jb..jb + nb {
            let m = bw.min(n - 1 - j) + 1; // rows j .. j + m - 1
            let (head, tail) = l.split_at_mut((j + 1) * ld);
            let col = &mut head[j * ld..j * ld + m];
            let d = col[0];
            if !(d > 0.0 && d.is_finite()) {
                return Err(j);
            }
            let d = d.sqrt();
            col[0] = d;
            let inv = 1.0 / d;
            for v in &mut col[1..] {
                *v *= inv;
            }
            // The block's later columns j + t, rows j + t .. j + m - 1.
            for t in 1..(jb + nb - j).min(m) {
                let s = col[t];
                let target = &mut tail[(t - 1) * ld..(t - 1) * ld + (m - t)];
                for (y, &x) in target.iter_mut().zip(&col[t..m]) {
                    *y = mul_sub::<FMA>(*y, s, x);
                }
            }
        }
        // Columns c reached by the block: c <= jb + nb - 1 + bw; rows up to the same bound.
        let last = (jb + nb - 1 + bw).min(n - 1);
        let (head, tail) = l.split_at_mut((jb + nb) * ld);
        let src = &head[jb * ld..];
        let mut c = jb + nb;
        while c <= last {
            let len = last - c + 1;
            // Row c of source column jb + t is at offset c - jb - t (padding 0 past the band).
            if nb == BLOCK && len >= 2 {
                // Two target columns c, c + 1 at once: each source entry loaded once for both.
                let a0 = &src[c - jb..][..len];
                let a1 = &src[ld + c - jb - 1..][..len];
                let a2 = &src[2 * ld + c - jb - 2..][..len];
                let a3 = &src[3 * ld + c - jb - 3..][..len];
                let (t0, t1) = tail[(c - jb - nb) * ld..].split_at_mut(ld);
                let (t0, t1) = (&mut t0[..len], &mut t1[..len - 1]);
                let (s0, s1, s2, s3) = (a0[0], a1[0], a2[0], a3[0]);
                let (u0, u1, u2, u3) = (a0[1], a1[1], a2[1], a3[1]);
                let y = mul_sub::<FMA>(t0[0], s0, a0[0]);
                let y = mul_sub::<FMA>(y, s1, a1[0]);
                let y = mul_sub::<FMA>(y, s2, a2[0]);
                t0[0] = mul_sub::<FMA>(y, s3, a3[0]);
                let (b0, b1, b2, b3) = (&a0[1..], &a1[1..], &a2[1..], &a3[1..]);
                let t0 = &mut t0[1..];
                for r in 0..len - 1 {
                    let (x0, x1, x2, x3) = (b0[r], b1[r], b2[r], b3[r]);
                    let y = mul_sub::<FMA>(t0[r], s0, x0);
                    let y = mul_sub::<FMA>(y, s1, x1);
                    let y = mul_sub::<FMA>(y, s2, x2);
                    t0[r] = mul_sub::<FMA>(y, s3, x3);
                    let z = mul_sub::<FMA>(t1[r], u0, x0);
                    let z = mul_sub::<FMA>(z, u1, x1);
                    let z = mul_sub::<FMA>(z, u2, x2);
                    t1[r] = mul_sub::<FMA>(z, u3, x3);
                }
                c += 2;
            } else {
                let target = &mut tail[(c - jb - nb) * ld..][..len];
                for t in 0..nb {
                    let a = &src[t * ld + c - jb - t..][..len];
                    let s = a[0];
                    for (y, &x) in target.iter_mut().zip(a) {
                        *y = mul_sub::<FMA>(*y, s, x);
                    }
                }
                c += 1;
            }
        }
        jb += nb;
    }
    Ok(())
}

/// Forward and backward substitution with the band factor.
#[inline(always)]
fn solve_kernel<const FMA: bool>(l: &[f64], x: &mut [f64], n: usize, bw: usize) {
    let ld = stride(bw);
    for j in 0..n {
        let m = bw.min(n - 1 - j) + 1;
        let col = &l[j * ld..j * ld + m];
        let xj = x[j] / col[0];
        x[j] = xj;
        for (y, &c) in x[j + 1..j + m].iter_mut().zip(&col[1..]) {
            *y = mul_sub::<FMA>(*y, xj, c);
        }
    }
    for j in (0..n).rev() {
        let m = bw.min(n - 1 - j) + 1;
        let col = &l[j * ld..j * ld + m];
        let mut acc = [0.0f64; 4];
        let (a, b) = (&col[1..], &x[j + 1..j + m]);
        let chunks = a.len() / 4;
        for k in 0..chunks {
            for i in 0..4 {
                acc[i] = mul_sub::<FMA>(acc[i], -a[4 * k + i], b[4 * k + i]);
            }
        }
        let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
        for k in 4 * chunks..a.len() {
            s = mul_sub::<FMA>(s, -a[k], b[k]);
        }
        x[j] = (x[j] - s) / col[0];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::{SparseColMat, Triplet};

    /// The lower triangle of a random SPD matrix with the graph of a `w x len` grid
    /// (scrambled numbering), and the full dense matrix.
    fn grid_matrix(w: usize, len: usize, seed: u64) -> (SparseColMat<usize, f64>, Vec<Vec<f64>>) {
        let n = w * len;
        let mut s = seed;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / (1u64 << 53) as f64 - 0.5
        };
        // A scrambled numbering, so that RCM has to find the band.
        let mut label: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let k = ((rnd() + 0.5) * (i + 1) as f64) as usize % (i + 1);
            label.swap(i, k);
        }
        let mut dense = vec![vec![0.0; n]; n];
        for y in 0..w {
            for x in 0..len {
                let a = label[y + w * x];
                for (dx, dy) in [(1, 0), (0, 1), (1, 1)] {
                    if x + dx < len && y + dy < w {
                        let b = label[y + dy + w * (x + dx)];
                        let v = rnd();
                        dense[a][b] += v;
                        dense[b][a] += v;
                        dense[a][a] += v.abs() + 0.1;
                        dense[b][b] += v.abs() + 0.1;
                    }
                }
            }
        }
        let mut trip = Vec::new();
        for c in 0..n {
            for r in c..n {
                if dense[r][c] != 0.0 {
                    trip.push(Triplet::new(r, c, dense[r][c]));
                }
            }
        }
        (SparseColMat::try_new_from_triplets(n, n, &trip).unwrap(), dense)
    }

    #[test]
    fn band_solve_matches_the_matrix_and_rcm_finds_the_band() {
        let (a, dense) = grid_matrix(4, 30, 7);
        let n = a.nrows();
        let mut band = BandCholesky::new(a.symbolic());
        // RCM recovers a band of about the grid width (the scrambled numbering spans n).
        assert!(band.bandwidth() <= 2 * 4 + 2, "bandwidth {}", band.bandwidth());
        band.factorize(a.val()).unwrap();
        let x_true: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut b: Vec<f64> = (0..n).map(|i| (0..n).map(|j| dense[i][j] * x_true[j]).sum()).collect();
        band.solve_in_place(&mut b);
        let err = b.iter().zip(&x_true).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-12, "max error {err}");
        // The portable kernel gives the same solution to round-off.
        let mut l = band.l.clone();
        l.fill(0.0);
        for (&k, &v) in band.map.iter().zip(a.val()) {
            l[k] += v;
        }
        factor_kernel::<false>(&mut l, n, band.bw).unwrap();
        let mut y: Vec<f64> = (0..n).map(|i| (0..n).map(|j| dense[band.perm[i]][j] * x_true[j]).sum()).collect();
        solve_kernel::<false>(&l, &mut y, n, band.bw);
        let err2 = (0..n).map(|i| (y[i] - x_true[band.perm[i]]).abs()).fold(0.0, f64::max);
        assert!(err2 < 1e-12, "portable kernel: max error {err2}");
    }

    #[test]
    fn indefinite_matrix_reports_its_pivot() {
        let trip = [Triplet::new(0, 0, 1.0), Triplet::new(1, 0, 2.0), Triplet::new(1, 1, 1.0)];
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(2, 2, &trip).unwrap();
        let mut band = BandCholesky::new(a.symbolic());
        assert_eq!(band.factorize(a.val()), Err(1));
        let trip = [Triplet::new(0, 0, f64::NAN), Triplet::new(1, 1, 1.0)];
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(2, 2, &trip).unwrap();
        let mut band = BandCholesky::new(a.symbolic());
        assert_eq!(band.factorize(a.val()), Err(0));
    }
}
