//! Numeric LDL' factorisation over a fixed, precomputed sparsity pattern.
//!
//! The ordering, the elimination tree and the pattern of `L` are computed once, at generation
//! time (`cassie_codegen::kkt`), and arrive here as constant index arrays ([`LdlPattern`]). The
//! numeric factorisation is a right-looking sparse LDL' whose every loop runs over those
//! arrays; it allocates nothing.
//!
//! The matrices factored are quasi-definite KKT matrices `[[P + eps I, A'], [A, -(W + eps I)]]`
//! (in a symmetric permutation). Such a matrix has an LDL' factorisation with a diagonal `D` of
//! known signs for *any* symmetric ordering (Vanderbei 1995), so the static ordering needs no
//! pivoting. Pivots that come out tiny or of the wrong sign anyway (rounding, or a regularisation
//! that was too small) are replaced by `sign * delta` ("dynamic regularisation", as in Clarabel
//! and QDLDL-based solvers); iterative refinement against the unregularised matrix, done by the
//! caller, removes the resulting error.
//!
//! Layout, all indices in the permuted ordering:
//! - `K` (the matrix) as a value array `[diagonal (n entries); off-diagonal entries]`, the
//!   off-diagonal entries of the upper triangle listed column-major in `k_row`/`k_col`
//!   (`k_row < k_col`);
//! - the factor in one value array `t = [D (n entries); L (nnz_l entries)]`, `L` the strict
//!   lower triangle in CSC (`l_colptr`/`l_rowind`, rows ascending); off-diagonal entry `q` of `K`,
//!   `(i, k)` with `i < k`, is `L[k, i]`, stored at `L` position `k_pos[q]`;
//! - the right-looking schedule: eliminating column `j` (entries at local indices `0..c`, rows
//!   `r_0 < r_1 < ...`) updates, for every pair `a <= b`, the entry `(r_b, r_a)` of the trailing
//!   matrix, at position `upd_target[u]` of `t`, the pairs of column `j` in row-major order at
//!   `upd_ptr[j]..upd_ptr[j + 1]`;
//! - `sign[k]`: the expected sign of pivot `k` (+1 for primal, -1 for dual rows).
//!
//! The kernels are flat loops over these lists. The columns of the MPC's KKT factors are short
//! (2.3 entries on average for the standing MPC), so nested per-column loops (an up-looking
//! factorisation, CSC triangular solves) spend their time in mispredicted loop exits and in
//! chains of dependent loads and stores through a work vector. [`Ldl::new`] turns the tables
//! into `u32` triples and pairs (one stream per kernel, a third of the bytes), and schedules
//! the columns by elimination-tree level, so that neighbouring columns are independent and
//! their pivot divisions and solve chains overlap. The right-looking updates use the unscaled
//! column (`w = d_j l`), `t[(r_b, r_a)] -= w_a w_b / d_j`, and each column is scaled right after
//! its updates. Long columns (dense parts of a factor, as in the benchmark families with dense
//! `A`) have runs of updates with consecutive targets, `t[tg + k] -= (w_a / d_j) w_{b + k}`:
//! those are stored as runs and done by a vectorisable loop; short columns (the MPC's) keep the
//! triples. One record per column in elimination order, `[j, end of triples, end of runs, end
//! of L]`, drives the loop (the starts are the previous column's ends).

/// The symbolic factorisation: constant index arrays (see the module documentation).
#[derive(Debug, Clone, Copy)]
pub struct LdlPattern<'a> {
    pub n: usize,
    pub k_row: &'a [usize],
    pub k_col: &'a [usize],
    pub k_pos: &'a [usize],
    pub l_colptr: &'a [usize],
    pub l_rowind: &'a [usize],
    pub upd_ptr: &'a [usize],
    pub upd_target: &'a [usize],
    pub sign: &'a [i8],
}

impl LdlPattern<'_> {
    /// Stored entries of `L` (strict lower triangle).
    pub fn nnz_l(&self) -> usize {
        self.l_rowind.len()
    }

    /// Length of the KKT value array (diagonal plus off-diagonal entries of the upper
    /// triangle).
    pub fn nnz_k(&self) -> usize {
        self.n + self.k_row.len()
    }

    /// Position in `t = [D; L]` of the entry `(row, col)` (`row >= col`) of the factor.
    fn t_pos(&self, row: usize, col: usize) -> Option<usize> {
        if row == col {
            return Some(col);
        }
        let (s, e) = (self.l_colptr[col], self.l_colptr[col + 1]);
        self.l_rowind[s..e]
            .binary_search(&row)
            .ok()
            .map(|k| self.n + s + k)
    }

    /// Checks the tables for internal consistency, so that a corrupt table is an error at
    /// construction rather than an out-of-bounds panic (or a wrong answer) in the solve.
    pub fn validate(&self) -> Result<(), String> {
        let n = self.n;
        let ptr_ok = |ptr: &[usize], len: usize, what: &str| {
            if ptr.len() != n + 1 || ptr[0] != 0 || ptr[n] != len {
                return Err(format!("{what}: pointer length/ends"));
            }
            if ptr.windows(2).any(|w| w[0] > w[1]) {
                return Err(format!("{what}: pointers decreasing"));
            }
            Ok(())
        };
        ptr_ok(self.l_colptr, self.l_rowind.len(), "L")?;
        ptr_ok(self.upd_ptr, self.upd_target.len(), "update schedule")?;
        if self.sign.len() != n || self.sign.iter().any(|&s| s != 1 && s != -1) {
            return Err("pivot signs".into());
        }
        for k in 0..n {
            let rows = &self.l_rowind[self.l_colptr[k]..self.l_colptr[k + 1]];
            if rows.iter().any(|&i| i <= k || i >= n) || rows.windows(2).any(|w| w[0] >= w[1]) {
                return Err(format!(
                    "L column {k}: rows not strictly below and ascending"
                ));
            }
        }
        let nk = self.k_row.len();
        if self.k_col.len() != nk || self.k_pos.len() != nk {
            return Err("K entry lists differ in length".into());
        }
        for q in 0..nk {
            let (i, k) = (self.k_row[q], self.k_col[q]);
            if i >= k || k >= n {
                return Err(format!("K entry ({i}, {k}) not strictly upper"));
            }
            if q > 0 && (self.k_col[q - 1], self.k_row[q - 1]) >= (k, i) {
                return Err("K entries not column-major without duplicates".into());
            }
            if self.t_pos(k, i) != Some(n + self.k_pos[q]) {
                return Err(format!("K entry ({i}, {k}) is not mapped to L[{k}, {i}]"));
            }
        }
        // Every update of column j must target the stored entry (r_b, r_a): this is also the
        // statement that the pattern of L is closed under elimination.
        for j in 0..n {
            let (s, e) = (self.l_colptr[j], self.l_colptr[j + 1]);
            let c = e - s;
            if self.upd_ptr[j + 1] - self.upd_ptr[j] != c * (c + 1) / 2 {
                return Err(format!("column {j}: wrong number of updates"));
            }
            let mut u = self.upd_ptr[j];
            for a in 0..c {
                for b in a..c {
                    let (ra, rb) = (self.l_rowind[s + a], self.l_rowind[s + b]);
                    if self.t_pos(rb, ra) != Some(self.upd_target[u]) {
                        return Err(format!(
                            "column {j}: update of ({rb}, {ra}) misplaced or missing from L"
                        ));
                    }
                    u += 1;
                }
            }
        }
        Ok(())
    }
}

/// Failure of the numeric factorisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LdlError {
    /// A pivot is not finite (non-finite matrix entries, or overflow).
    NonFinitePivot { index: usize },
}

/// Reads `v[i]` without a bounds check.
///
/// Every index the kernels below pass here comes from the flat tables built in [`Ldl::new`]
/// from a pattern that [`LdlPattern::validate`] accepted (which checks each index against `n`
/// and `nnz_l`), and the value arrays are allocated there with exactly those lengths, so the
/// indices are in range by construction (re-checked by `debug_assert` in test builds).
#[inline(always)]
fn ld(v: &[f64], i: u32) -> f64 {
    let i = i as usize;
    debug_assert!(i < v.len());
    // SAFETY: see above; `i < v.len()` is an invariant of the tables.
    unsafe { *v.get_unchecked(i) }
}

/// `v[i] = x` without a bounds check (same invariant as [`ld`]).
#[inline(always)]
fn st(v: &mut [f64], i: u32, x: f64) {
    let i = i as usize;
    debug_assert!(i < v.len());
    // SAFETY: see `ld`.
    unsafe { *v.get_unchecked_mut(i) = x }
}

/// Pivot `j` of the factor in `t`: a non-finite one is an error, one with `sign * d <= eps`
/// becomes `sign * delta` (counted in `n_reg`); the result is stored back in `t`.
#[inline(always)]
fn pivot(
    t: &mut [f64],
    sign: &[f64],
    j: u32,
    eps: f64,
    delta: f64,
    n_reg: &mut usize,
) -> Result<f64, LdlError> {
    let mut dj = ld(t, j);
    if !dj.is_finite() {
        return Err(LdlError::NonFinitePivot { index: j as usize });
    }
    let s = ld(sign, j);
    if s * dj <= eps {
        dj = s * delta;
        *n_reg += 1;
    }
    st(t, j, dj);
    Ok(dj)
}

/// Shortest average run of consecutive update targets for which a column's off-diagonal
/// updates are stored as runs rather than triples.
const MIN_RUN: usize = 4;

/// Numeric factors and work space for one pattern; built once, reused for every factorisation.
///
/// The pattern's tables are copied into flat `u32` arrays here (a third of the bytes of the
/// `usize` tables, so factor and solves stream through L1 instead of L2): per column, its update
/// triples `(target, a, b)` or runs; per entry of `L`, its `(row, column)`.
#[derive(Debug, Clone)]
pub struct Ldl {
    n: usize,
    /// `[D; L]`
    t: Vec<f64>,
    /// `[0; off-diagonal entries of K scattered to their L positions]`: the part of `t` that is
    /// the same in every factorisation of one matrix whose diagonal alone changes
    /// ([`Ldl::set_offdiagonal`]); copied into `t` at the start of [`Ldl::factor_diagonal`].
    t0: Vec<f64>,
    dinv: Vec<f64>,
    sign: Vec<f64>,
    /// Position in `t` of each off-diagonal entry of `K`.
    k_pos: Vec<u32>,
    /// The columns in elimination order (the wavefront schedule of [`Ldl::new`]), each
    /// `[j, upd_end, run_end, l_end]`: column `j`'s updates are the triples
    /// `upd[previous upd_end..upd_end]` (`t[tg] -= t[a] t[b] / d_j`) and the runs
    /// `runs[previous run_end..run_end]`, its entries of `L` are `t[previous l_end..l_end]`
    /// (triples, runs and `L` are all stored in elimination order, so one end per column
    /// suffices).
    sched: Vec<[u32; 4]>,
    /// Runs of updates with consecutive targets, for the long columns of dense parts of a
    /// factor: `[tg, a, b, len]` is `t[tg + k] -= t[a] t[b + k] / d_j` for `k < len`
    /// (vectorisable; a column uses runs when they average at least [`MIN_RUN`] updates).
    runs: Vec<[u32; 4]>,
    upd: Vec<[u32; 3]>,
    /// The rows of each update's two sources (`a`, `b` of `upd`).
    upd_rows: Vec<[u32; 2]>,
    /// `(row, column)` of each entry of `L`, in storage order (columns in elimination order).
    l_ij: Vec<[u32; 2]>,
    /// Storage offset of each entry of `L` in pattern order (`l_colptr/l_rowind`).
    new_pos: Vec<usize>,
    /// Pivots replaced by dynamic regularisation in the last factorisation.
    pub dynamic_regularizations: usize,
    /// The schedule restricted to live columns ([`Ldl::set_dead_columns`]), in the layout of
    /// `sched`/`upd`/`runs`, the dead columns, and the entries of `L` in live rows and columns
    /// as `(row, column, position in t)`; used when `masked`.
    masked: bool,
    m_sched: Vec<[u32; 4]>,
    m_upd: Vec<[u32; 3]>,
    m_runs: Vec<[u32; 4]>,
    m_dead: Vec<u32>,
    m_l: Vec<[u32; 3]>,
}

impl Ldl {
    /// Work space for a pattern, which is validated here (the kernels rely on it).
    pub fn new(p: &LdlPattern<'_>) -> Result<Self, String> {
        p.validate()?;
        let n = p.n;
        let nt = n + p.nnz_l();
        if u32::try_from(nt).is_err() {
            return Err("factor too large for 32-bit indices".into());
        }
        let u = |x: usize| x as u32;
        // Wavefront schedule: columns by their height in the elimination tree (leaves first),
        // ties by index. Any order that eliminates children before parents gives the same
        // factor; this one puts independent columns next to each other, so the pivot
        // divisions and the solves' dependency chains of neighbouring columns overlap instead
        // of waiting on each other (the etree of the MPC KKT is ~64 high for 456 columns).
        let mut level = vec![0usize; n];
        for j in 0..n {
            if let Some(&parent) = p.l_rowind[p.l_colptr[j]..p.l_colptr[j + 1]].first() {
                level[parent] = level[parent].max(level[j] + 1);
            }
        }
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&j| (level[j], j));
        // L is stored column by column in that order: `new_pos[q]` is the storage offset of
        // pattern entry `q`.
        let mut new_pos = vec![0usize; p.nnz_l()];
        let mut l_colptr = vec![0u32; n + 1];
        let mut l_ij = Vec::with_capacity(p.nnz_l());
        let mut next = 0;
        for &j in &order {
            l_colptr[j] = u(next);
            let (s, e) = (p.l_colptr[j], p.l_colptr[j + 1]);
            for (pos, &row) in new_pos[s..e].iter_mut().zip(&p.l_rowind[s..e]) {
                *pos = next;
                l_ij.push([u(row), u(j)]);
                next += 1;
            }
        }
        let tpos = |x: usize| u(if x < n { x } else { n + new_pos[x - n] });
        let mut upd = Vec::with_capacity(p.upd_target.len());
        let mut runs = Vec::new();
        let mut sched = Vec::with_capacity(n);
        let mut run_buf: Vec<[u32; 4]> = Vec::new();
        for &j in &order {
            let (s, e) = (p.l_colptr[j], p.l_colptr[j + 1]);
            // The column's updates, pairs (a, b >= a) row-major; off-diagonal ones (b > a)
            // grouped into runs of consecutive targets.
            let mut k = p.upd_ptr[j];
            let (mut diag, mut off) = (Vec::new(), Vec::new());
            run_buf.clear();
            for a in s..e {
                for b in a..e {
                    let tr = [tpos(p.upd_target[k]), tpos(n + a), tpos(n + b)];
                    k += 1;
                    if b == a {
                        diag.push(tr);
                        continue;
                    }
                    off.push(tr);
                    match run_buf.last_mut() {
                        Some(r)
                            if r[1] == tr[1] && r[0] + r[3] == tr[0] && r[2] + r[3] == tr[2] =>
                        {
                            r[3] += 1
                        }
                        _ => run_buf.push([tr[0], tr[1], tr[2], 1]),
                    }
                }
            }
            let use_runs = !run_buf.is_empty() && off.len() >= MIN_RUN * run_buf.len();
            upd.extend_from_slice(&diag);
            if use_runs {
                runs.extend_from_slice(&run_buf);
            } else {
                upd.extend_from_slice(&off);
            }
            sched.push([
                u(j),
                u(upd.len()),
                u(runs.len()),
                u(n) + l_colptr[j] + u(e - s),
            ]);
        }
        let n_runs = runs.len();
        Ok(Self {
            n,
            t: vec![0.0; nt],
            t0: vec![0.0; nt],
            dinv: vec![0.0; n],
            sign: p.sign.iter().map(|&s| f64::from(s)).collect(),
            k_pos: p.k_pos.iter().map(|&q| tpos(n + q)).collect(),
            sched,
            runs,
            upd_rows: upd
                .iter()
                .map(|&[_, a, b]| [l_ij[a as usize - n][0], l_ij[b as usize - n][0]])
                .collect(),
            upd,
            l_ij,
            new_pos,
            dynamic_regularizations: 0,
            masked: false,
            m_sched: Vec::with_capacity(n),
            m_upd: Vec::with_capacity(p.upd_target.len()),
            m_runs: Vec::with_capacity(n_runs),
            m_dead: Vec::with_capacity(n),
            m_l: Vec::with_capacity(p.nnz_l()),
        })
    }

    /// Declares columns (permuted order) whose off-diagonal entries of `K`, in their row and
    /// their column, are zero in every following factorisation, until the next call:
    /// `dead[k]` (length `n`). Such a column decouples: its row and column of `L` are zero and
    /// its pivot is its diagonal entry, so [`Ldl::factor_diagonal`] and the solves skip every
    /// operation that reads them (they would subtract exact zeros) and give the same factor
    /// and the same solutions. No dead column turns the restriction off, as does
    /// [`Ldl::clear_dead_columns`]. Builds the restricted schedule (one pass over the tables,
    /// into buffers sized in [`Ldl::new`]: allocates nothing).
    pub fn set_dead_columns(&mut self, dead: &[bool]) {
        let n = self.n;
        assert_eq!(dead.len(), n, "one flag per column");
        self.m_sched.clear();
        self.m_upd.clear();
        self.m_runs.clear();
        self.m_dead.clear();
        self.m_l.clear();
        let (mut u, mut r, mut l) = (0usize, 0usize, n);
        for &[j, ue, re, le] in &self.sched {
            let (ue, re, le) = (ue as usize, re as usize, le as usize);
            if dead[j as usize] {
                self.m_dead.push(j);
            } else {
                // Updates whose sources lie in dead rows are zero (their entries of L are).
                for (&tr, &[ra, rb]) in self.upd[u..ue].iter().zip(&self.upd_rows[u..ue]) {
                    if !(dead[ra as usize] | dead[rb as usize]) {
                        self.m_upd.push(tr);
                    }
                }
                self.m_runs.extend_from_slice(&self.runs[r..re]);
                self.m_sched.push([
                    j,
                    self.m_upd.len() as u32,
                    self.m_runs.len() as u32,
                    le as u32,
                ]);
                for (q, &[i, _]) in (l..le).zip(&self.l_ij[l - n..le - n]) {
                    if !dead[i as usize] {
                        self.m_l.push([i, j, q as u32]);
                    }
                }
            }
            (u, r, l) = (ue, re, le);
        }
        self.masked = !self.m_dead.is_empty();
    }

    /// Turns off the restriction of [`Ldl::set_dead_columns`] (keeping its schedule for
    /// [`Ldl::restore_dead_columns`]).
    pub fn clear_dead_columns(&mut self) {
        self.masked = false;
    }

    /// Turns the last [`Ldl::set_dead_columns`] back on (the caller guarantees that the same
    /// columns are dead again).
    pub fn restore_dead_columns(&mut self) {
        self.masked = !self.m_dead.is_empty();
    }

    /// Dimension of the factored matrix.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Stores the off-diagonal values of `K` (`k_row/k_col` order) for the following
    /// [`Ldl::factor_diagonal`] calls. Extra or missing values are ignored / left zero.
    pub fn set_offdiagonal(&mut self, offdiag: &[f64]) {
        self.t0.fill(0.0);
        for (&pos, &v) in self.k_pos.iter().zip(offdiag) {
            st(&mut self.t0, pos, v);
        }
    }

    /// Sets one off-diagonal value of `K` (entry `q` in `k_row/k_col` order) for the following
    /// [`Ldl::factor_diagonal`] calls, leaving the others as they are: for callers that
    /// change a few entries between factorisations. Out-of-range `q` is ignored.
    #[inline]
    pub fn set_offdiagonal_entry(&mut self, q: usize, v: f64) {
        if let Some(&pos) = self.k_pos.get(q) {
            st(&mut self.t0, pos, v);
        }
    }

    /// [`Ldl::set_offdiagonal_entry`] that says whether the stored value changed (bitwise:
    /// a caller that finds no change can keep the last factorisation of the same diagonal).
    #[inline]
    pub fn replace_offdiagonal_entry(&mut self, q: usize, v: f64) -> bool {
        match self.k_pos.get(q) {
            Some(&pos) => {
                let old = ld(&self.t0, pos);
                st(&mut self.t0, pos, v);
                old.to_bits() != v.to_bits()
            }
            None => false,
        }
    }

    /// Factors `K = L D L'`, `K` the off-diagonal values of the last
    /// [`Ldl::set_offdiagonal`] with diagonal `diag` (permuted order, length `n`). A pivot `d`
    /// with `sign * d <= eps` becomes `sign * delta`.
    pub fn factor_diagonal(&mut self, diag: &[f64], eps: f64, delta: f64) -> Result<(), LdlError> {
        let n = self.n;
        let t = &mut self.t[..];
        t.copy_from_slice(&self.t0);
        let m = n.min(diag.len());
        t[..m].copy_from_slice(&diag[..m]);
        let mut n_reg = 0;
        let (sched, upd, runs) = if self.masked {
            (&self.m_sched[..], &self.m_upd[..], &self.m_runs[..])
        } else {
            (&self.sched[..], &self.upd[..], &self.runs[..])
        };
        let (sign, dinv) = (&self.sign[..], &mut self.dinv[..]);
        // Dead columns (none unless masked): their pivot is their diagonal entry.
        for &j in &self.m_dead[..if self.masked { self.m_dead.len() } else { 0 }] {
            let dj = pivot(t, sign, j, eps, delta, &mut n_reg)?;
            st(dinv, j, 1.0 / dj);
        }
        // (Masked: the scaling ranges below also cover the dead columns between two live
        // ones, whose entries are zero.)
        let (mut u, mut r, mut l) = (0usize, 0usize, n);
        for &[j, ue, re, le] in sched {
            let dj = pivot(t, sign, j, eps, delta, &mut n_reg)?;
            let di = 1.0 / dj;
            st(dinv, j, di);
            // Right-looking updates with the unscaled column, then the column is scaled: no
            // later update reads it (updates of column j only target its etree ancestors).
            // SAFETY (all unchecked accesses): the schedule's ends are cumulative and bounded
            // by the lengths of `upd`, `runs` and `t` (built in `new`).
            let ue = ue as usize;
            while u < ue {
                let [tg, a, b] = *unsafe { upd.get_unchecked(u) };
                let v = ld(t, tg) - ld(t, a) * ld(t, b) * di;
                st(t, tg, v);
                u += 1;
            }
            let re = re as usize;
            while r < re {
                let [tg, a, b, len] = *unsafe { runs.get_unchecked(r) };
                let (tg, b, len) = (tg as usize, b as usize, len as usize);
                let wa = ld(t, a) * di;
                // Targets lie in a later column (an ancestor, stored after column j), the
                // sources in column j: split there, so the loop vectorises.
                debug_assert!(b + len <= tg && tg + len <= t.len());
                let (src, dst) = t.split_at_mut(tg);
                for (x, &y) in dst[..len].iter_mut().zip(&src[b..b + len]) {
                    *x -= wa * y;
                }
                r += 1;
            }
            let le = le as usize;
            debug_assert!(le <= t.len());
            while l < le {
                let x = unsafe { t.get_unchecked_mut(l) };
                *x *= di;
                l += 1;
            }
        }
        self.dynamic_regularizations = n_reg;
        Ok(())
    }

    /// Factors `K = L D L'` with `K`'s values `kval` laid out as `[diagonal; k_row/k_col
    /// entries]` (`kval.len() == p.nnz_k()`, `p` the pattern this work space was built for).
    /// A pivot `d` with `sign * d <= eps` becomes `sign * delta`.
    pub fn factor(
        &mut self,
        p: &LdlPattern<'_>,
        kval: &[f64],
        eps: f64,
        delta: f64,
    ) -> Result<(), LdlError> {
        let n = p.n.min(kval.len());
        self.set_offdiagonal(&kval[n..]);
        self.factor_diagonal(&kval[..n], eps, delta)
    }

    /// Solves `L D L' x = b` in place (`b` in the permuted ordering, length `n`).
    pub fn solve(&self, b: &mut [f64]) {
        let b = &mut b[..self.n];
        if self.masked {
            let t = &self.t[..];
            for &[i, j, q] in &self.m_l {
                let v = ld(b, i) - ld(t, q) * ld(b, j);
                st(b, i, v);
            }
            for (bj, &d) in b.iter_mut().zip(&self.dinv) {
                *bj *= d;
            }
            for &[i, j, q] in self.m_l.iter().rev() {
                let v = ld(b, j) - ld(t, q) * ld(b, i);
                st(b, j, v);
            }
            return;
        }
        let lx = &self.t[self.n..];
        for (&[i, j], &l) in self.l_ij.iter().zip(lx) {
            let v = ld(b, i) - l * ld(b, j);
            st(b, i, v);
        }
        for (bj, &d) in b.iter_mut().zip(&self.dinv) {
            *bj *= d;
        }
        for (&[i, j], &l) in self.l_ij.iter().zip(lx).rev() {
            let v = ld(b, j) - l * ld(b, i);
            st(b, j, v);
        }
    }

    /// Solves `L D L' x = b` for two right-hand sides in one pass over the factor (shared
    /// index loads, two independent dependency chains).
    pub fn solve2(&self, b1: &mut [f64], b2: &mut [f64]) {
        if self.masked {
            self.solve(b1);
            self.solve(b2);
            return;
        }
        let (b1, b2) = (&mut b1[..self.n], &mut b2[..self.n]);
        let lx = &self.t[self.n..];
        for (&[i, j], &l) in self.l_ij.iter().zip(lx) {
            let v1 = ld(b1, i) - l * ld(b1, j);
            let v2 = ld(b2, i) - l * ld(b2, j);
            st(b1, i, v1);
            st(b2, i, v2);
        }
        for ((x1, x2), &d) in b1.iter_mut().zip(b2.iter_mut()).zip(&self.dinv) {
            *x1 *= d;
            *x2 *= d;
        }
        for (&[i, j], &l) in self.l_ij.iter().zip(lx).rev() {
            let v1 = ld(b1, j) - l * ld(b1, i);
            let v2 = ld(b2, j) - l * ld(b2, i);
            st(b1, j, v1);
            st(b2, j, v2);
        }
    }

    /// The pivots `D` of the last factorisation.
    pub fn d(&self) -> &[f64] {
        &self.t[..self.n]
    }

    /// The values of `L` in pattern order (`l_colptr/l_rowind`) of the last factorisation.
    /// Diagnostic; allocates.
    pub fn l_values(&self) -> Vec<f64> {
        self.new_pos.iter().map(|&q| self.t[self.n + q]).collect()
    }
}

#[cfg(test)]
// Dense test oracles index by subscript, as the formulas do.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    /// A tiny deterministic generator (tests only; keeps this crate free of dev-dependencies).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
        }
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next()
        }
        fn below(&mut self, n: usize) -> usize {
            ((self.next() * n as f64) as usize).min(n - 1)
        }
    }

    /// An owned pattern built by brute-force symbolic elimination on a dense boolean matrix
    /// (an oracle independent of the generator's etree-based analysis).
    struct Owned {
        n: usize,
        k_row: Vec<usize>,
        k_col: Vec<usize>,
        k_pos: Vec<usize>,
        l_colptr: Vec<usize>,
        l_rowind: Vec<usize>,
        upd_ptr: Vec<usize>,
        upd_target: Vec<usize>,
        sign: Vec<i8>,
    }

    impl Owned {
        fn from_dense(a: &[Vec<f64>], sign: Vec<i8>) -> Self {
            let n = a.len();
            let mut nz: Vec<Vec<bool>> = (0..n)
                .map(|i| (0..n).map(|j| i == j || a[i][j] != 0.0).collect())
                .collect();
            for k in 0..n {
                for i in k + 1..n {
                    if nz[i][k] {
                        for j in k + 1..n {
                            if nz[j][k] {
                                nz[i][j] = true;
                                nz[j][i] = true;
                            }
                        }
                    }
                }
            }
            let (mut k_row, mut k_col) = (vec![], vec![]);
            for c in 0..n {
                for r in 0..c {
                    if a[r][c] != 0.0 {
                        k_row.push(r);
                        k_col.push(c);
                    }
                }
            }
            let (mut l_colptr, mut l_rowind) = (vec![0], vec![]);
            for c in 0..n {
                for (r, row) in nz.iter().enumerate().skip(c + 1) {
                    if row[c] {
                        l_rowind.push(r);
                    }
                }
                l_colptr.push(l_rowind.len());
            }
            // Position in t = [D; L] of the stored entry (r, c), r >= c.
            let t_pos = |r: usize, c: usize| -> usize {
                if r == c {
                    c
                } else {
                    n + (l_colptr[c]..l_colptr[c + 1])
                        .find(|&q| l_rowind[q] == r)
                        .unwrap()
                }
            };
            let k_pos: Vec<usize> = k_row
                .iter()
                .zip(&k_col)
                .map(|(&r, &c)| t_pos(c, r) - n)
                .collect();
            let (mut upd_ptr, mut upd_target) = (vec![0], vec![]);
            for j in 0..n {
                let rows = &l_rowind[l_colptr[j]..l_colptr[j + 1]];
                for a in 0..rows.len() {
                    for b in a..rows.len() {
                        upd_target.push(t_pos(rows[b], rows[a]));
                    }
                }
                upd_ptr.push(upd_target.len());
            }
            Self {
                n,
                k_row,
                k_col,
                k_pos,
                l_colptr,
                l_rowind,
                upd_ptr,
                upd_target,
                sign,
            }
        }
        fn pattern(&self) -> LdlPattern<'_> {
            LdlPattern {
                n: self.n,
                k_row: &self.k_row,
                k_col: &self.k_col,
                k_pos: &self.k_pos,
                l_colptr: &self.l_colptr,
                l_rowind: &self.l_rowind,
                upd_ptr: &self.upd_ptr,
                upd_target: &self.upd_target,
                sign: &self.sign,
            }
        }
        fn values(&self, a: &[Vec<f64>]) -> Vec<f64> {
            let mut v: Vec<f64> = (0..self.n).map(|i| a[i][i]).collect();
            for (&r, &c) in self.k_row.iter().zip(&self.k_col) {
                v.push(a[r][c]);
            }
            v
        }
    }

    /// A random sparse quasi-definite matrix `[[H, B'], [B, -G]]` (H, G positive definite),
    /// symmetrically permuted at random. Returns the dense matrix and the pivot signs.
    fn random_quasi_definite(rng: &mut Lcg, n1: usize, n2: usize) -> (Vec<Vec<f64>>, Vec<i8>) {
        let n = n1 + n2;
        let mut k = vec![vec![0.0; n]; n];
        let density = 0.15;
        for i in 0..n1 {
            k[i][i] = rng.range(0.5, 3.0);
            for j in 0..i {
                if rng.next() < density {
                    let v = rng.range(-0.4, 0.4);
                    k[i][j] = v;
                    k[j][i] = v;
                    // Keep H diagonally dominant (positive definite).
                    k[i][i] += v.abs();
                    k[j][j] += v.abs();
                }
            }
        }
        for i in n1..n {
            k[i][i] = -rng.range(1e-6, 1.0);
            for j in 0..n1 {
                if rng.next() < density {
                    let v = rng.range(-2.0, 2.0);
                    k[i][j] = v;
                    k[j][i] = v;
                }
            }
        }
        // Random permutation (Fisher-Yates).
        let mut perm: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            perm.swap(i, rng.below(i + 1));
        }
        let pk: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..n).map(|j| k[perm[i]][perm[j]]).collect())
            .collect();
        let sign = (0..n).map(|i| if perm[i] < n1 { 1 } else { -1 }).collect();
        (pk, sign)
    }

    /// Dense solve by Gaussian elimination with partial pivoting (the reference).
    fn dense_solve(a: &[Vec<f64>], b: &[f64]) -> Vec<f64> {
        let n = a.len();
        let mut m: Vec<Vec<f64>> = a.to_vec();
        let mut x = b.to_vec();
        for c in 0..n {
            let p = (c..n)
                .max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))
                .unwrap();
            m.swap(c, p);
            x.swap(c, p);
            for r in c + 1..n {
                let f = m[r][c] / m[c][c];
                for k in c..n {
                    m[r][k] -= f * m[c][k];
                }
                x[r] -= f * x[c];
            }
        }
        for c in (0..n).rev() {
            let mut s = x[c];
            for k in c + 1..n {
                s -= m[c][k] * x[k];
            }
            x[c] = s / m[c][c];
        }
        x
    }

    #[test]
    fn factors_random_quasi_definite_matrices_like_a_dense_solve() {
        let mut rng = Lcg(7);
        for trial in 0..40 {
            let n1 = 1 + rng.below(30);
            let n2 = rng.below(30);
            let (a, sign) = random_quasi_definite(&mut rng, n1, n2);
            let o = Owned::from_dense(&a, sign.clone());
            let p = o.pattern();
            p.validate().unwrap();
            let mut ldl = Ldl::new(&p).unwrap();
            ldl.factor(&p, &o.values(&a), 0.0, 1e-7).unwrap();
            assert_eq!(ldl.dynamic_regularizations, 0, "trial {trial}");
            // Inertia: the pivots have the signs of the blocks.
            for (k, &d) in ldl.d().iter().enumerate() {
                assert_eq!(d > 0.0, sign[k] > 0, "trial {trial}: pivot {k} = {d}");
            }
            let n = n1 + n2;
            let b: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
            let mut x = b.clone();
            ldl.solve(&mut x);
            let reference = dense_solve(&a, &b);
            let scale = reference.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for i in 0..n {
                assert!(
                    (x[i] - reference[i]).abs() <= 1e-9 * scale,
                    "trial {trial}: x[{i}] = {} vs {}",
                    x[i],
                    reference[i]
                );
            }
            // The two-vector solve gives both solutions exactly as two single solves do.
            let c: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
            let (mut y1, mut y2, mut yc) = (b.clone(), c.clone(), c.clone());
            ldl.solve2(&mut y1, &mut y2);
            ldl.solve(&mut yc);
            assert_eq!((&y1, &y2), (&x, &yc), "trial {trial}");
            // Refactoring with other values over the same pattern reuses the work space.
            let scaled: Vec<Vec<f64>> = a
                .iter()
                .map(|r| r.iter().map(|v| 2.0 * v).collect())
                .collect();
            ldl.factor(&p, &o.values(&scaled), 0.0, 1e-7).unwrap();
            let mut x2 = b.clone();
            ldl.solve(&mut x2);
            for i in 0..n {
                assert!((2.0 * x2[i] - reference[i]).abs() <= 1e-9 * scale);
            }
        }
    }

    #[test]
    fn dead_columns_give_the_same_factor_and_solutions() {
        // Zeroing the off-diagonal values of some dual columns (inactive rows of an active-set
        // solve) and declaring them dead must reproduce the whole factorisation bit for bit.
        let mut rng = Lcg(11);
        for trial in 0..60 {
            let n1 = 1 + rng.below(25);
            let n2 = rng.below(25);
            let dense = trial % 4 == 3;
            let (a, sign) = if dense {
                let mut a = vec![vec![0.0; n1 + n2]; n1 + n2];
                for i in 0..n1 + n2 {
                    for j in 0..i {
                        let v = rng.range(-0.3, 0.3);
                        a[i][j] = v;
                        a[j][i] = v;
                    }
                }
                for i in 0..n1 {
                    a[i][i] = 1.0 + 0.3 * (n1 + n2) as f64;
                }
                for i in n1..n1 + n2 {
                    a[i][i] = -1.0 - 0.3 * (n1 + n2) as f64;
                    for j in n1..i {
                        a[i][j] = 0.0;
                        a[j][i] = 0.0;
                    }
                }
                let sign = (0..n1 + n2).map(|i| if i < n1 { 1 } else { -1 }).collect();
                (a, sign)
            } else {
                random_quasi_definite(&mut rng, n1, n2)
            };
            let n = n1 + n2;
            let o = Owned::from_dense(&a, sign.clone());
            let p = o.pattern();
            // Kill about half the dual columns: zero their off-diagonal values.
            let dead: Vec<bool> = (0..n).map(|k| sign[k] < 0 && rng.next() < 0.5).collect();
            let mut ak = a.clone();
            for k in (0..n).filter(|&k| dead[k]) {
                for j in (0..n).filter(|&j| j != k) {
                    ak[k][j] = 0.0;
                    ak[j][k] = 0.0;
                }
            }
            let vals = o.values(&ak);
            let mut whole = Ldl::new(&p).unwrap();
            whole.factor(&p, &vals, 1e-300, 1e-7).unwrap();
            let mut masked = Ldl::new(&p).unwrap();
            masked.set_dead_columns(&dead);
            masked.factor(&p, &vals, 1e-300, 1e-7).unwrap();
            assert_eq!(whole.d(), masked.d(), "trial {trial}");
            let b: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
            let (mut xw, mut xm) = (b.clone(), b.clone());
            whole.solve(&mut xw);
            masked.solve(&mut xm);
            assert_eq!(xw, xm, "trial {trial}");
            let (mut y1, mut y2) = (b.clone(), b.clone());
            masked.solve2(&mut y1, &mut y2);
            assert_eq!((&y1, &y2), (&xm, &xm), "trial {trial}");
            // Entries of L in live rows and columns agree; the others are zero in both.
            for (lw, lm) in whole.l_values().iter().zip(masked.l_values()) {
                assert!(*lw == lm || (*lw == 0.0 && lm == 0.0), "trial {trial}");
            }
            // Off again: the whole schedule, same result.
            masked.clear_dead_columns();
            masked.factor(&p, &vals, 1e-300, 1e-7).unwrap();
            let mut xc = b.clone();
            masked.solve(&mut xc);
            assert_eq!(xc, xw, "trial {trial}");
        }
    }

    #[test]
    fn dense_columns_update_in_runs_like_a_dense_solve() {
        // A dense quasi-definite matrix: its long columns take the run path.
        let mut rng = Lcg(19);
        let (n1, n2) = (12, 20);
        let n = n1 + n2;
        let mut a = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in 0..i {
                let v = rng.range(-0.5, 0.5);
                if i < n1 || j < n1 {
                    a[i][j] = v;
                    a[j][i] = v;
                }
            }
        }
        for i in 0..n {
            let off: f64 = a[i].iter().map(|v| v.abs()).sum();
            a[i][i] = if i < n1 {
                1.0 + off
            } else {
                -rng.range(0.1, 1.0)
            };
        }
        let sign = (0..n).map(|i| if i < n1 { 1 } else { -1 }).collect();
        let o = Owned::from_dense(&a, sign);
        let p = o.pattern();
        let mut ldl = Ldl::new(&p).unwrap();
        assert!(!ldl.runs.is_empty(), "no column took the run path");
        ldl.factor(&p, &o.values(&a), 0.0, 1e-7).unwrap();
        let b: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
        let mut x = b.clone();
        ldl.solve(&mut x);
        let reference = dense_solve(&a, &b);
        let scale = reference.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for i in 0..n {
            assert!((x[i] - reference[i]).abs() <= 1e-10 * scale, "x[{i}]");
        }
    }

    #[test]
    fn wrong_sign_and_tiny_pivots_are_regularised() {
        // [[1, 1], [1, 0]] with signs (+, -): the second pivot is -1 (fine). With signs (+, +)
        // it is wrong-signed and replaced; with a zero first pivot it is tiny.
        let a = vec![vec![0.0, 1.0], vec![1.0, 0.0]];
        let o = Owned::from_dense(&a, vec![1, -1]);
        let p = o.pattern();
        let mut ldl = Ldl::new(&p).unwrap();
        ldl.factor(&p, &o.values(&a), 1e-13, 1e-7).unwrap();
        assert_eq!(ldl.dynamic_regularizations, 1);
        assert_eq!(ldl.d()[0], 1e-7);
        assert!(ldl.d()[1] < 0.0);
        let mut bad = o.values(&a);
        bad[0] = f64::NAN;
        assert_eq!(
            ldl.factor(&p, &bad, 1e-13, 1e-7),
            Err(LdlError::NonFinitePivot { index: 0 })
        );
        // The work vector was left clean: a valid factorisation still works.
        ldl.factor(&p, &o.values(&a), 1e-13, 1e-7).unwrap();
        assert_eq!(ldl.dynamic_regularizations, 1);
    }

    #[test]
    fn validation_rejects_corrupt_tables() {
        let a = vec![
            vec![2.0, 1.0, 0.0],
            vec![1.0, 2.0, 1.0],
            vec![0.0, 1.0, -2.0],
        ];
        let o = Owned::from_dense(&a, vec![1, 1, -1]);
        o.pattern().validate().unwrap();
        let mut bad = o.pattern();
        let pos: Vec<usize> = o.upd_target.iter().map(|&p| p + 1).collect();
        bad.upd_target = &pos;
        assert!(bad.validate().is_err());
        let mut bad = o.pattern();
        let sign = [1i8, 0, -1];
        bad.sign = &sign;
        assert!(bad.validate().is_err());
        // A pattern of L missing fill is rejected: eliminating the hub of an arrow matrix
        // fills (2, 1).
        let arrow = vec![
            vec![2.0, 1.0, 1.0],
            vec![1.0, 2.0, 0.0],
            vec![1.0, 0.0, -2.0],
        ];
        let o = Owned::from_dense(&arrow, vec![1, 1, -1]);
        o.pattern().validate().unwrap();
        assert_eq!(o.l_rowind, [1, 2, 2]);
        let mut bad = o.pattern();
        bad.l_colptr = &[0, 2, 2, 2];
        bad.l_rowind = &[1, 2];
        bad.upd_ptr = &[0, 3, 3, 3];
        bad.upd_target = &[1, 5, 2];
        assert!(bad.validate().is_err());
    }
}
