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
///
/// Long bands (`n >= SPLIT_MIN x b`) are factorized from both ends at once, on two threads
/// if [`BandCholesky::set_parallel`] ([`crate::parallel::join`]): with the permuted order split into a first part `0..s`, a separator
/// `s..s+b` and a second part `s+b..n`, the two parts do not couple. The "left" band holds
/// the first part and the separator, the "right" band the second part and the separator in
/// reversed order (also a band of width `b`); each is factorized up to its separator, which
/// leaves there the Schur-complement contributions of its part; their sum (the separator
/// block of the matrix is stored on the left only) is the separator's Schur complement,
/// factorized last. Solves run the same way. The arithmetic does not depend on the number
/// of threads: one thread runs the two halves one after the other.
#[derive(Clone, Debug)]
pub struct BandCholesky {
    n: usize,
    /// Half-bandwidth in the permuted order.
    bw: usize,
    /// `perm[new] = old` (old: the matrix's index).
    perm: Vec<usize>,
    /// End of the first part (`n` if not split).
    s: usize,
    /// Columns of the left band: `s + bw` (split) or `n`.
    n1: usize,
    /// For each stored entry of the input's value array: (its index there, its index in the
    /// left band), for the entries of the left band, in input order.
    map_left: Vec<(usize, usize)>,
    /// The same for the right band (index in the right band).
    map_right: Vec<(usize, usize)>,
    /// Stored entries of the input.
    nnz: usize,
    /// The left band's columns, then the right band's. Column-major band: column `j` holds
    /// rows `j ..= j + bw + PAD` at `l[j stride + (i - j)]`, `stride = bw + 1 + PAD`; rows
    /// past `j + bw` or the band's end are padding, always 0 (they let the blocked update run
    /// over whole blocks).
    l: Vec<f64>,
    /// Permuted right-hand sides of the left and the right band.
    work_left: Vec<f64>,
    work_right: Vec<f64>,
    /// Whether the AVX2 + FMA kernels run.
    simd: bool,
    /// Whether the two ends of a split band may run on two threads ([`BandCholesky::set_parallel`]).
    parallel: bool,
    /// Whether they do, by measured factorization time ([`crate::parallel::Adaptive`]).
    adaptive: crate::parallel::Adaptive,
}

/// Bands at least this many half-bandwidths long are factorized from both ends at once.
pub const SPLIT_MIN: usize = 8;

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

/// The band's ordering and width for a pattern, before any storage is allocated: what
/// [`FactorKind::Auto`](super::linear::FactorKind::Auto) compares with the supernodal
/// factorization ([`BandOrdering::flops`], [`BandOrdering::factor_bytes`]), so that a band
/// it does not choose is never allocated.
#[derive(Clone, Debug)]
pub struct BandOrdering {
    /// `perm[new] = old`.
    perm: Vec<usize>,
    /// `inv[old] = new`.
    inv: Vec<usize>,
    /// Half-bandwidth in the new order.
    bw: usize,
}

impl BandOrdering {
    /// The narrower of the identity and reverse Cuthill–McKee orderings of the lower-triangle
    /// pattern `pattern` (O(n + nnz) time and memory).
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
        Self { perm, inv, bw }
    }

    /// Half-bandwidth.
    pub fn bandwidth(&self) -> usize {
        self.bw
    }

    /// Multiply-adds of one factorization ([`BandCholesky::flops`]).
    pub fn flops(&self) -> f64 {
        band_flops(self.perm.len(), self.bw)
    }

    /// Bytes of the factor's storage ([`BandCholesky::len_val`] values of 8 bytes).
    pub fn factor_bytes(&self) -> f64 {
        let (n, bw) = (self.perm.len(), self.bw);
        let split = bw > 0 && n >= SPLIT_MIN * bw;
        let columns = if split { n + bw } else { n };
        8.0 * columns as f64 * stride(bw) as f64
    }
}

/// Multiply-adds of a band factorization of size `n` and half-bandwidth `bw`.
fn band_flops(n: usize, bw: usize) -> f64 {
    (0..n).map(|j| (bw.min(n - 1 - j) + 1) as f64).map(|m| m * (m - 1.0) / 2.0).sum()
}

/// The band's storage could not be allocated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandTooLarge {
    /// Bytes asked for.
    pub bytes: f64,
}

impl BandCholesky {
    /// Analyse the lower-triangle pattern of an `n x n` matrix (rows sorted or not): choose
    /// the ordering (identity or reverse Cuthill–McKee, the narrower band), the split, and
    /// size the storage.
    ///
    /// # Panics
    /// If the storage cannot be allocated ([`BandCholesky::try_with_ordering`] says so
    /// instead).
    pub fn new(pattern: SymbolicSparseColMatRef<'_, usize>) -> Self {
        let order = BandOrdering::new(pattern);
        let bytes = order.factor_bytes();
        Self::try_with_ordering(pattern, order)
            .unwrap_or_else(|_| panic!("the band factor's {bytes:e} bytes could not be allocated"))
    }

    /// [`BandCholesky::new`] with the ordering already chosen; `Err` (nothing kept) if the
    /// factor's storage cannot be allocated.
    pub fn try_with_ordering(
        pattern: SymbolicSparseColMatRef<'_, usize>,
        order: BandOrdering,
    ) -> Result<Self, BandTooLarge> {
        let n = pattern.ncols();
        let bytes = order.factor_bytes();
        let BandOrdering { perm, inv, bw } = order;
        let split = bw > 0 && n >= SPLIT_MIN * bw;
        let (s, n1) = if split { ((n - bw) / 2, (n - bw) / 2 + bw) } else { (n, n) };
        let n2 = n - s; // right band columns (0 if not split)
        let ld = stride(bw);
        let len = (n1 + if split { n2 } else { 0 }) * ld;
        let mut l: Vec<f64> = Vec::new();
        l.try_reserve_exact(len).map_err(|_| BandTooLarge { bytes })?;
        l.resize(len, 0.0);
        let (ptr, rows) = (pattern.col_ptr(), pattern.row_idx());
        let (mut map_left, mut map_right) = (Vec::with_capacity(rows.len()), Vec::new());
        let mut k = 0;
        for c in 0..n {
            for &r in &rows[ptr[c]..ptr[c + 1]] {
                let (i, j) = (inv[r].max(inv[c]), inv[r].min(inv[c]));
                // Second-part rows (i >= n1) go to the right band, local column n - 1 - i.
                if i < n1 {
                    map_left.push((k, j * ld + (i - j)));
                } else {
                    map_right.push((k, (n - 1 - i) * ld + (i - j)));
                }
                k += 1;
            }
        }
        #[cfg(target_arch = "x86_64")]
        let simd = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
        #[cfg(not(target_arch = "x86_64"))]
        let simd = false;
        Ok(Self {
            n,
            bw,
            perm,
            s,
            n1,
            map_left,
            map_right,
            nnz: rows.len(),
            l,
            work_left: vec![0.0; n1],
            work_right: vec![0.0; if split { n2 } else { 0 }],
            simd,
            parallel: false,
            adaptive: crate::parallel::Adaptive::default(),
        })
    }

    /// Matrix size.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Half-bandwidth after the ordering.
    pub fn bandwidth(&self) -> usize {
        self.bw
    }
    /// Run the two ends of a split band on two threads (default false: one after the other,
    /// with the same arithmetic, so the results do not change).
    pub fn set_parallel(&mut self, parallel: bool) {
        self.parallel = parallel;
    }
    /// Whether the band is factorized from both ends ([`SPLIT_MIN`]).
    pub fn is_split(&self) -> bool {
        self.s < self.n
    }
    /// Multiply-adds of one factorization, `sum_j m_j (m_j - 1) / 2` with `m_j` the stored
    /// rows of column `j` (of the unsplit band; the split adds the separator's
    /// `b^3 / 6`).
    pub fn flops(&self) -> f64 {
        band_flops(self.n, self.bw)
    }
    /// Stored factor entries, `(n + b) (b + 1 + PAD)` split, `n (b + 1 + PAD)` otherwise.
    pub fn len_val(&self) -> usize {
        self.l.len()
    }

    /// Factorize the matrix with the analysed pattern and `values` (its value array). `Err(k)`:
    /// pivot `k` (permuted order) is not positive, the matrix is not positive definite;
    /// the factor is then unusable until the next successful call.
    pub fn factorize(&mut self, values: &[f64]) -> Result<(), usize> {
        assert_eq!(values.len(), self.nnz, "matrix pattern differs from the analysed one");
        let (n, bw, s, n1, simd) = (self.n, self.bw, self.s, self.n1, self.simd);
        // Each band is zeroed and filled by the thread that factorizes it.
        let load = |band: &mut [f64], map: &[(usize, usize)]| {
            band.fill(0.0);
            for &(v, k) in map {
                band[k] += values[v];
            }
        };
        if !self.is_split() {
            load(&mut self.l, &self.map_left);
            return factor(simd, &mut self.l, n, bw, 0, n);
        }
        let ld = stride(bw);
        let n2 = n - s;
        let (left, right) = self.l.split_at_mut(n1 * ld);
        let (map_left, map_right) = (&self.map_left, &self.map_right);
        // Two threads only while that is measured faster (same arithmetic either way).
        let contended = self.parallel && crate::parallel::contended();
        let parallel = self.parallel && !contended && self.adaptive.parallel_next();
        let start = std::time::Instant::now();
        let (a, b) = crate::parallel::join(
            parallel,
            || {
                load(left, map_left);
                factor(simd, left, n1, bw, 0, s)
            },
            || {
                load(right, map_right);
                factor(simd, right, n2, bw, 0, n2 - bw)
            },
        );
        if self.parallel && !contended {
            self.adaptive.record(parallel, start.elapsed());
        }
        a?;
        b.map_err(|k| n - 1 - k)?;
        // Separator block: the left's Schur complement plus the right's (reversed order).
        for j in s..n1 {
            for i in j..n1 {
                left[j * ld + (i - j)] += right[(n - 1 - i) * ld + (i - j)];
            }
        }
        factor(simd, left, n1, bw, s, n1)
    }

    /// Solve `A x = rhs` in place with the last successful factorization.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        assert_eq!(rhs.len(), self.n, "right-hand side size");
        let parallel =
            self.parallel && !crate::parallel::contended() && self.adaptive.prefers_parallel().unwrap_or(true);
        let (n, bw, s, n1, simd) = (self.n, self.bw, self.s, self.n1, self.simd);
        let split = self.is_split();
        let ld = stride(bw);
        let (wl, wr) = (&mut self.work_left, &mut self.work_right);
        for (w, &p) in wl.iter_mut().zip(&self.perm) {
            *w = rhs[p];
        }
        if !split {
            forward(simd, &self.l, wl, n, bw, 0, n);
            backward(simd, &self.l, wl, n, bw, 0, n);
        } else {
            let n2 = n - s;
            let (left, right) = self.l.split_at(n1 * ld);
            for k in 0..n2 - bw {
                wr[k] = rhs[self.perm[n - 1 - k]];
            }
            wr[n2 - bw..].fill(0.0);
            crate::parallel::join(
                parallel,
                || forward(simd, left, wl, n1, bw, 0, s),
                || forward(simd, right, wr, n2, bw, 0, n2 - bw),
            );
            for t in 0..bw {
                wl[s + t] += wr[n2 - 1 - t];
            }
            forward(simd, left, wl, n1, bw, s, n1);
            backward(simd, left, wl, n1, bw, s, n1);
            for t in 0..bw {
                wr[n2 - 1 - t] = wl[s + t];
            }
            crate::parallel::join(
                parallel,
                || backward(simd, left, wl, n1, bw, 0, s),
                || backward(simd, right, wr, n2, bw, 0, n2 - bw),
            );
            for k in 0..n2 - bw {
                rhs[self.perm[n - 1 - k]] = wr[k];
            }
        }
        for (w, &p) in wl.iter().zip(&self.perm) {
            rhs[p] = *w;
        }
    }
}

/// [`factor_kernel`] with the fastest kernels the CPU runs.
fn factor(simd: bool, l: &mut [f64], n: usize, bw: usize, start: usize, stop: usize) -> Result<(), usize> {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: `simd` is set only when the CPU has AVX2 and FMA.
        return unsafe { factor_avx2(l, n, bw, start, stop) };
    }
    let _ = simd;
    factor_kernel::<false>(l, n, bw, start, stop)
}

/// [`forward_kernel`] with the fastest kernels the CPU runs.
fn forward(simd: bool, l: &[f64], x: &mut [f64], n: usize, bw: usize, start: usize, stop: usize) {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: as in `factor`.
        return unsafe { forward_avx2(l, x, n, bw, start, stop) };
    }
    let _ = simd;
    forward_kernel::<false>(l, x, n, bw, start, stop)
}

/// [`backward_kernel`] with the fastest kernels the CPU runs.
fn backward(simd: bool, l: &[f64], x: &mut [f64], n: usize, bw: usize, start: usize, stop: usize) {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: as in `factor`.
        return unsafe { backward_avx2(l, x, n, bw, start, stop) };
    }
    let _ = simd;
    backward_kernel::<false>(l, x, n, bw, start, stop)
}

/// `a - b c`, fused when `FMA` (only call with `FMA` inside an FMA-enabled function).
#[inline(always)]
fn mul_sub<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { (-b).mul_add(c, a) } else { a - b * c }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn factor_avx2(l: &mut [f64], n: usize, bw: usize, start: usize, stop: usize) -> Result<(), usize> {
    factor_kernel::<true>(l, n, bw, start, stop)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn forward_avx2(l: &[f64], x: &mut [f64], n: usize, bw: usize, start: usize, stop: usize) {
    forward_kernel::<true>(l, x, n, bw, start, stop)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn backward_avx2(l: &[f64], x: &mut [f64], n: usize, bw: usize, start: usize, stop: usize) {
    backward_kernel::<true>(l, x, n, bw, start, stop)
}

/// Right-looking banded Cholesky in place (storage as in [`BandCholesky`]) of columns
/// `start..stop` of an `n`-column band (earlier columns done; later ones receive their
/// updates but are not factorized), blocked: the
/// columns of a block of [`BLOCK`] are factorized among themselves, then the later columns
/// they reach get one rank-`BLOCK` update (`BLOCK` multiply-adds per load and store of a
/// target entry, where a rank-1 update does one).
#[inline(always)]
fn factor_kernel<const FMA: bool>(l: &mut [f64], n: usize, bw: usize, start: usize, stop: usize) -> Result<(), usize> {
    let ld = stride(bw);
    let mut jb = start;
    while jb < stop {
        let nb = BLOCK.min(stop - jb);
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

/// Forward substitution `L y = x` over columns `start..stop` in place (right-looking: later
/// rows receive the updates).
#[inline(always)]
fn forward_kernel<const FMA: bool>(l: &[f64], x: &mut [f64], n: usize, bw: usize, start: usize, stop: usize) {
    let ld = stride(bw);
    for j in start..stop {
        let m = bw.min(n - 1 - j) + 1;
        let col = &l[j * ld..j * ld + m];
        let xj = x[j] / col[0];
        x[j] = xj;
        for (y, &c) in x[j + 1..j + m].iter_mut().zip(&col[1..]) {
            *y = mul_sub::<FMA>(*y, xj, c);
        }
    }
}

/// Backward substitution `L^T x = y` over columns `stop - 1` down to `start` in place
/// (later rows already solved).
#[inline(always)]
fn backward_kernel<const FMA: bool>(l: &[f64], x: &mut [f64], n: usize, bw: usize, start: usize, stop: usize) {
    let ld = stride(bw);
    for j in (start..stop).rev() {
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

    /// Split (two-ended) and single bands, SIMD and portable kernels: all solve the system
    /// to round-off; RCM recovers the band of a scrambled grid.
    #[test]
    fn band_solve_matches_the_matrix_and_rcm_finds_the_band() {
        for (w, len, split) in [(4, 30, true), (4, 6, false), (6, 50, true), (3, 2, false)] {
            let (a, dense) = grid_matrix(w, len, 7 + len as u64);
            let n = a.nrows();
            let x_true: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
            let b: Vec<f64> = (0..n).map(|i| (0..n).map(|j| dense[i][j] * x_true[j]).sum()).collect();
            let mut solutions = Vec::new();
            for simd in [true, false] {
                let mut band = BandCholesky::new(a.symbolic());
                band.simd &= simd;
                // The scrambled numbering spans n; RCM finds a band of about the grid width.
                assert!(band.bandwidth() <= 2 * w + 2, "{w} x {len}: bandwidth {}", band.bandwidth());
                assert_eq!(band.is_split(), split, "{w} x {len}");
                band.factorize(a.val()).unwrap();
                let mut x = b.clone();
                band.solve_in_place(&mut x);
                let err = x.iter().zip(&x_true).map(|(a, b)| (a - b).abs()).fold(0.0, crate::solve::max_nan);
                assert!(err < 1e-12, "{w} x {len}, simd {simd}: max error {err}");
                solutions.push(x);
            }
            let diff =
                solutions[0].iter().zip(&solutions[1]).map(|(a, b)| (a - b).abs()).fold(0.0, crate::solve::max_nan);
            assert!(diff < 1e-13, "{w} x {len}: SIMD vs portable {diff}");
            // Two threads: the same arithmetic, bit for bit.
            let mut band = BandCholesky::new(a.symbolic());
            band.set_parallel(true);
            band.factorize(a.val()).unwrap();
            let mut x = b.clone();
            band.solve_in_place(&mut x);
            assert!(x.iter().zip(&solutions[0]).all(|(p, q)| p.to_bits() == q.to_bits()), "{w} x {len}: parallel");
        }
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
