//! Generation-time analysis of the interior-point solver's KKT system.
//!
//! For a QP sparsity (the `P` upper-triangle and `A` patterns, `n`, `m`, `n_eq`) this builds the
//! pattern of the quasi-definite KKT matrix
//!
//! ```text
//!     K = [ P + eps I      A'       ]      (n + m) x (n + m), indices 0..n primal,
//!         [ A          -(H + eps I) ]      n..n + m constraint rows, H diagonal
//! ```
//!
//! chooses a fill-reducing symmetric ordering, computes the elimination tree and the pattern
//! of `L` (symbolic factorisation), the right-looking update schedule the numeric
//! factorisation loops over (`cassie_support::ldl`), and the maps from `P`/`A`/diagonal entries to positions in `K`'s value array. The
//! result ([`KktSymbolic`]) is emitted as constant tables (`emit_solver`) or, for structures
//! known only at run time (QP families read from files), leaked into a `'static`
//! [`KktTables`] ([`KktSymbolic::leak`]).
//!
//! Why this KKT form: the full (augmented) system keeps `P` and `A` exactly as stored, so per
//! solve their values are scattered once through constant maps and per iteration only the
//! `n + m` diagonal entries change; it is quasi-definite, so *any* symmetric ordering has a
//! stable LDL' without pivoting, which is what lets the ordering be fixed at generation time.
//! The reduced (normal-equations) form `P + A_I' H^-1 A_I` is smaller but must be re-assembled
//! every iteration (a product per pair of entries in each inequality row), squares the
//! conditioning of the active rows, and becomes dense when a row couples many variables.
//! [`reduced_form_stats`] measures it for comparison.
//!
//! Ordering: exact minimum degree on the KKT graph (bit-set quotient-free elimination, fine for
//! the few hundred to few thousand nodes of these problems), with two tie-breaking rules, and
//! the natural order as a candidate; the candidate with the least factorisation work wins, so
//! the chosen ordering is never worse than the natural one.

use cassie_support::ipm::{KktTables, pattern_fingerprint};
use cassie_support::ldl::LdlPattern;
use cassie_support::{QpStructure, QpValues, RowBlock};

/// The sparsity of a QP, borrowed (from a `QpStructure` or from the generator's `BuiltQp`).
#[derive(Debug, Clone, Copy)]
pub struct QpPattern<'a> {
    pub n: usize,
    pub m: usize,
    pub n_eq: usize,
    pub p_colptr: &'a [usize],
    pub p_rowval: &'a [usize],
    pub a_colptr: &'a [usize],
    pub a_rowval: &'a [usize],
}

impl<'a> QpPattern<'a> {
    pub fn of(s: &'a QpStructure) -> Self {
        Self {
            n: s.n,
            m: s.m,
            n_eq: s.n_eq,
            p_colptr: s.p_colptr,
            p_rowval: s.p_rowval,
            a_colptr: s.a_colptr,
            a_rowval: s.a_rowval,
        }
    }

    fn check(&self) -> Result<(), String> {
        let col_ok = |colptr: &[usize], rowval: &[usize], rows: usize, upper: bool| {
            colptr.len() == self.n + 1
                && colptr[0] == 0
                && colptr[self.n] == rowval.len()
                && colptr.windows(2).all(|w| w[0] <= w[1])
                && (0..self.n).all(|c| {
                    let r = &rowval[colptr[c]..colptr[c + 1]];
                    r.windows(2).all(|w| w[0] < w[1])
                        && r.iter().all(|&i| i < rows && (!upper || i <= c))
                })
        };
        if !col_ok(self.p_colptr, self.p_rowval, self.n, true) {
            return Err("P is not an upper-triangular CSC pattern".into());
        }
        if !col_ok(self.a_colptr, self.a_rowval, self.m, false) {
            return Err("A is not a CSC pattern".into());
        }
        if self.n_eq > self.m {
            return Err("n_eq > m".into());
        }
        Ok(())
    }

    /// Off-diagonal adjacency of the KKT graph (KKT indices), sorted, without duplicates.
    fn kkt_adjacency(&self) -> Vec<Vec<usize>> {
        let nk = self.n + self.m;
        let mut adj = vec![Vec::new(); nk];
        for c in 0..self.n {
            for &r in &self.p_rowval[self.p_colptr[c]..self.p_colptr[c + 1]] {
                if r != c {
                    adj[r].push(c);
                    adj[c].push(r);
                }
            }
            for &i in &self.a_rowval[self.a_colptr[c]..self.a_colptr[c + 1]] {
                adj[self.n + i].push(c);
                adj[c].push(self.n + i);
            }
        }
        for a in &mut adj {
            a.sort_unstable();
            a.dedup();
        }
        adj
    }
}

/// Which symmetric ordering of the KKT matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ordering {
    /// Primal variables, then constraint rows, as stored.
    Natural,
    /// Exact minimum degree, ties to the lowest index.
    MinDegree,
    /// Exact minimum degree, ties to the highest index.
    MinDegreeHighTies,
}

impl Ordering {
    pub const ALL: [Ordering; 3] = [
        Ordering::Natural,
        Ordering::MinDegree,
        Ordering::MinDegreeHighTies,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Ordering::Natural => "natural",
            Ordering::MinDegree => "minimum_degree",
            Ordering::MinDegreeHighTies => "minimum_degree_high_ties",
        }
    }
}

/// The symbolic analysis of one structure (owned; see the module documentation).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KktSymbolic {
    pub n: usize,
    pub m: usize,
    pub n_eq: usize,
    pub pattern_fingerprint: u64,
    pub ordering: Ordering,
    /// `perm[k]` = KKT index at permuted position `k`; `iperm` its inverse.
    pub perm: Vec<usize>,
    pub iperm: Vec<usize>,
    /// Off-diagonal entries of the permuted upper triangle of `K`, column-major: the KKT value
    /// array is `[diagonal (n_kkt, permuted order); these entries]`.
    pub k_row: Vec<usize>,
    pub k_col: Vec<usize>,
    /// Position in the KKT value array of each stored entry of `P` and of `A`.
    pub p_map: Vec<usize>,
    pub a_map: Vec<usize>,
    /// Elimination tree (`parent[k]`, `None` at roots), permuted indices.
    pub etree: Vec<Option<usize>>,
    /// Position in `L`'s value array of each off-diagonal entry of `K`.
    pub k_pos: Vec<usize>,
    pub l_colptr: Vec<usize>,
    pub l_rowind: Vec<usize>,
    /// Right-looking update schedule (see `cassie_support::ldl`).
    pub upd_ptr: Vec<usize>,
    pub upd_target: Vec<usize>,
    pub sign: Vec<i8>,
}

impl KktSymbolic {
    /// Analyses the KKT system of `pat`, choosing the cheapest of [`Ordering::ALL`].
    pub fn analyse(pat: &QpPattern<'_>) -> Result<Self, String> {
        pat.check()?;
        let mut best: Option<Self> = None;
        for o in Ordering::ALL {
            let cand = Self::with_ordering(pat, o)?;
            if best.as_ref().is_none_or(|b| cand.cost() < b.cost()) {
                best = Some(cand);
            }
        }
        best.ok_or_else(|| "no ordering".to_string())
    }

    /// Analyses with one ordering.
    pub fn with_ordering(pat: &QpPattern<'_>, o: Ordering) -> Result<Self, String> {
        pat.check()?;
        let adj = pat.kkt_adjacency();
        let perm = match o {
            Ordering::Natural => (0..pat.n + pat.m).collect(),
            Ordering::MinDegree => minimum_degree(&adj, false),
            Ordering::MinDegreeHighTies => minimum_degree(&adj, true),
        };
        Self::with_permutation(pat, o, perm)
    }

    /// Analyses with a given permutation (`perm[k]` = KKT index at position `k`).
    pub fn with_permutation(
        pat: &QpPattern<'_>,
        ordering: Ordering,
        perm: Vec<usize>,
    ) -> Result<Self, String> {
        pat.check()?;
        let (n, m) = (pat.n, pat.m);
        let nk = n + m;
        if perm.len() != nk {
            return Err("permutation length".into());
        }
        let mut iperm = vec![usize::MAX; nk];
        for (k, &i) in perm.iter().enumerate() {
            if i >= nk || iperm[i] != usize::MAX {
                return Err("not a permutation".into());
            }
            iperm[i] = k;
        }
        // Off-diagonal pattern of the permuted upper triangle of K.
        let mut cols: Vec<Vec<usize>> = vec![Vec::new(); nk];
        let mut put = |r: usize, c: usize| {
            let (pr, pc) = (iperm[r], iperm[c]);
            if pr != pc {
                cols[pr.max(pc)].push(pr.min(pc));
            }
        };
        for c in 0..n {
            for &r in &pat.p_rowval[pat.p_colptr[c]..pat.p_colptr[c + 1]] {
                put(r, c);
            }
            for &i in &pat.a_rowval[pat.a_colptr[c]..pat.a_colptr[c + 1]] {
                put(n + i, c);
            }
        }
        let mut off_colptr = vec![0];
        let mut k_row = Vec::new();
        let mut k_col = Vec::new();
        for (c, col) in cols.iter_mut().enumerate() {
            col.sort_unstable();
            col.dedup();
            k_row.extend_from_slice(col);
            k_col.extend(std::iter::repeat_n(c, col.len()));
            off_colptr.push(k_row.len());
        }
        let pos = |r: usize, c: usize| -> usize {
            let (pr, pc) = (iperm[r], iperm[c]);
            if pr == pc {
                return pr;
            }
            let (row, col) = (pr.min(pc), pr.max(pc));
            let s = off_colptr[col];
            nk + s
                + k_row[s..off_colptr[col + 1]]
                    .binary_search(&row)
                    .expect("entry is in the pattern by construction")
        };
        let mut p_map = Vec::with_capacity(pat.p_rowval.len());
        let mut a_map = Vec::with_capacity(pat.a_rowval.len());
        for c in 0..n {
            for &r in &pat.p_rowval[pat.p_colptr[c]..pat.p_colptr[c + 1]] {
                p_map.push(pos(r, c));
            }
            for &i in &pat.a_rowval[pat.a_colptr[c]..pat.a_colptr[c + 1]] {
                a_map.push(pos(n + i, c));
            }
        }
        let etree = elimination_tree(nk, &off_colptr, &k_row);
        let (l_colptr, l_rowind) = symbolic_factor(nk, &off_colptr, &k_row, &etree);
        let (k_pos, upd_ptr, upd_target) =
            update_schedule(nk, &off_colptr, &k_row, &l_colptr, &l_rowind);
        let sign = perm.iter().map(|&i| if i < n { 1 } else { -1 }).collect();
        Ok(Self {
            n,
            m,
            n_eq: pat.n_eq,
            pattern_fingerprint: pattern_fingerprint(
                n,
                m,
                pat.n_eq,
                pat.p_colptr,
                pat.p_rowval,
                pat.a_colptr,
                pat.a_rowval,
            ),
            ordering,
            perm,
            iperm,
            k_row,
            k_col,
            p_map,
            a_map,
            etree,
            k_pos,
            l_colptr,
            l_rowind,
            upd_ptr,
            upd_target,
            sign,
        })
    }

    pub fn n_kkt(&self) -> usize {
        self.n + self.m
    }

    /// Stored entries of `L` (strict lower triangle).
    pub fn nnz_l(&self) -> usize {
        self.l_rowind.len()
    }

    /// Multiply-adds of one numeric factorisation (right-looking: a column with `c` entries
    /// makes `c (c + 1) / 2` updates).
    pub fn factor_flops(&self) -> u64 {
        (0..self.n_kkt())
            .map(|j| {
                let c = (self.l_colptr[j + 1] - self.l_colptr[j]) as u64;
                c * (c + 1) / 2
            })
            .sum()
    }

    /// Cost model for choosing the ordering: one factorisation plus the triangular solves of
    /// an iteration (about five solves, four multiply-adds per entry of `L` each).
    pub fn cost(&self) -> u64 {
        self.factor_flops() + 20 * self.nnz_l() as u64
    }

    /// The tables as borrowed views (for tests and for run-time use without leaking).
    pub fn ldl_pattern(&self) -> LdlPattern<'_> {
        LdlPattern {
            n: self.n_kkt(),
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

    /// Leaks the tables into a `'static` [`KktTables`], for structures analysed at run time
    /// (QP families read from files). Done once per structure; the memory lives as long as the
    /// process, like generated tables do.
    pub fn leak(&self, qp_name: &str) -> &'static KktTables {
        fn l<T: Clone>(v: &[T]) -> &'static [T] {
            Box::leak(v.to_vec().into_boxed_slice())
        }
        Box::leak(Box::new(KktTables {
            qp_name: Box::leak(qp_name.to_string().into_boxed_str()),
            n: self.n,
            m: self.m,
            n_eq: self.n_eq,
            pattern_fingerprint: self.pattern_fingerprint,
            ordering: self.ordering.name(),
            perm: l(&self.perm),
            iperm: l(&self.iperm),
            p_map: l(&self.p_map),
            a_map: l(&self.a_map),
            ldl: LdlPattern {
                n: self.n_kkt(),
                k_row: l(&self.k_row),
                k_col: l(&self.k_col),
                k_pos: l(&self.k_pos),
                l_colptr: l(&self.l_colptr),
                l_rowind: l(&self.l_rowind),
                upd_ptr: l(&self.upd_ptr),
                upd_target: l(&self.upd_target),
                sign: l(&self.sign),
            },
        }))
    }
}

/// Exact minimum degree on the graph `adj` (symmetric, no self loops): repeatedly eliminates a
/// node of least current degree, turning its neighbours into a clique. Bit-set rows make an
/// elimination O(degree * n / 64). Ties go to the lowest (or, with `high_ties`, the highest)
/// index, so the result is deterministic.
pub fn minimum_degree(adj: &[Vec<usize>], high_ties: bool) -> Vec<usize> {
    let n = adj.len();
    let words = n.div_ceil(64).max(1);
    let mut bits = vec![0u64; n * words];
    for (v, nb) in adj.iter().enumerate() {
        for &u in nb {
            bits[v * words + u / 64] |= 1 << (u % 64);
        }
    }
    let count = |bits: &[u64], v: usize| -> usize {
        bits[v * words..(v + 1) * words]
            .iter()
            .map(|w| w.count_ones() as usize)
            .sum()
    };
    let mut degree: Vec<usize> = (0..n).map(|v| count(&bits, v)).collect();
    let mut alive = vec![true; n];
    let mut perm = Vec::with_capacity(n);
    let mut nbrs = Vec::new();
    let mut row = vec![0u64; words];
    for _ in 0..n {
        let pick = |v: &usize| (degree[*v], if high_ties { n - *v } else { *v });
        let v = (0..n)
            .filter(|&v| alive[v])
            .min_by_key(pick)
            .expect("a node is left");
        perm.push(v);
        alive[v] = false;
        row.copy_from_slice(&bits[v * words..(v + 1) * words]);
        nbrs.clear();
        for (w, &word) in row.iter().enumerate() {
            let mut x = word;
            while x != 0 {
                nbrs.push(w * 64 + x.trailing_zeros() as usize);
                x &= x - 1;
            }
        }
        for &u in &nbrs {
            let r = &mut bits[u * words..(u + 1) * words];
            for (a, &b) in r.iter_mut().zip(&row) {
                *a |= b;
            }
            r[u / 64] &= !(1 << (u % 64));
            r[v / 64] &= !(1 << (v % 64));
            degree[u] = count(&bits, u);
        }
    }
    perm
}

/// Elimination tree of a symmetric matrix from its upper-triangular CSC pattern (Liu's
/// algorithm with path compression).
pub fn elimination_tree(n: usize, colptr: &[usize], rowind: &[usize]) -> Vec<Option<usize>> {
    let mut parent = vec![None; n];
    let mut ancestor: Vec<Option<usize>> = vec![None; n];
    for k in 0..n {
        for &i in &rowind[colptr[k]..colptr[k + 1]] {
            let mut j = i;
            // Walk from i to the root of its current subtree, compressing the path to k.
            while j < k {
                match ancestor[j] {
                    Some(a) if a == k => break,
                    Some(a) => {
                        ancestor[j] = Some(k);
                        j = a;
                    }
                    None => {
                        ancestor[j] = Some(k);
                        parent[j] = Some(k);
                        break;
                    }
                }
            }
        }
    }
    parent
}

/// Pattern of `L` (strict lower, CSC, rows ascending): the nonzeros of row `k` of `L` are the
/// nodes on the etree paths from each `i` with `K[i, k] != 0` (`i < k`) up to `k`.
pub fn symbolic_factor(
    n: usize,
    colptr: &[usize],
    rowind: &[usize],
    parent: &[Option<usize>],
) -> (Vec<usize>, Vec<usize>) {
    let mut mark = vec![usize::MAX; n];
    let mut rows: Vec<Vec<usize>> = vec![Vec::new(); n];
    for k in 0..n {
        mark[k] = k;
        for &i in &rowind[colptr[k]..colptr[k + 1]] {
            let mut j = i;
            while j < k && mark[j] != k {
                rows[k].push(j);
                mark[j] = k;
                j = parent[j].expect("a node below k has a parent");
            }
        }
    }
    let mut count = vec![0usize; n];
    for r in &rows {
        for &j in r {
            count[j] += 1;
        }
    }
    let mut l_colptr = vec![0; n + 1];
    for j in 0..n {
        l_colptr[j + 1] = l_colptr[j] + count[j];
    }
    // Rows k visited in ascending order: each column's rows come out ascending.
    let mut next = l_colptr.clone();
    let mut l_rowind = vec![0; l_colptr[n]];
    for (k, r) in rows.iter().enumerate() {
        for &j in r {
            l_rowind[next[j]] = k;
            next[j] += 1;
        }
    }
    (l_colptr, l_rowind)
}

/// Where each off-diagonal entry of `K` (pattern `k_colptr/k_rowind`, strictly upper) lives in
/// `L`'s value array, and the right-looking update targets, positions in `[D; L]`, of every
/// column (pairs `a <= b` of its entries, row-major).
pub fn update_schedule(
    n: usize,
    k_colptr: &[usize],
    k_rowind: &[usize],
    l_colptr: &[usize],
    l_rowind: &[usize],
) -> (Vec<usize>, Vec<usize>, Vec<usize>) {
    let t_pos = |r: usize, c: usize| -> usize {
        if r == c {
            return c;
        }
        let (s, e) = (l_colptr[c], l_colptr[c + 1]);
        n + s
            + l_rowind[s..e]
                .binary_search(&r)
                .expect("the pattern of L holds K and is closed under elimination")
    };
    let mut k_pos = Vec::with_capacity(k_rowind.len());
    for c in 0..n {
        for &r in &k_rowind[k_colptr[c]..k_colptr[c + 1]] {
            k_pos.push(t_pos(c, r) - n);
        }
    }
    let (mut upd_ptr, mut upd_target) = (vec![0], Vec::new());
    for j in 0..n {
        let rows = &l_rowind[l_colptr[j]..l_colptr[j + 1]];
        for (a, &ra) in rows.iter().enumerate() {
            for &rb in &rows[a..] {
                upd_target.push(t_pos(rb, ra));
            }
        }
        upd_ptr.push(upd_target.len());
    }
    (k_pos, upd_ptr, upd_target)
}

/// Size and work of the reduced (normal-equations) form `[[P + A_I' H^-1 A_I, A_E'],
/// [A_E, -eps I]]` under minimum degree, for comparison with the full form: `(dimension,
/// nnz(L), factorisation multiply-adds)`.
pub fn reduced_form_stats(pat: &QpPattern<'_>) -> (usize, usize, u64) {
    let (n, ne) = (pat.n, pat.n_eq);
    let nk = n + ne;
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); nk];
    let mut rows: Vec<Vec<usize>> = vec![Vec::new(); pat.m];
    for c in 0..n {
        for &r in &pat.p_rowval[pat.p_colptr[c]..pat.p_colptr[c + 1]] {
            if r != c {
                adj[r].push(c);
                adj[c].push(r);
            }
        }
        for &i in &pat.a_rowval[pat.a_colptr[c]..pat.a_colptr[c + 1]] {
            rows[i].push(c);
        }
    }
    for (i, cols) in rows.iter().enumerate() {
        if i < ne {
            for &c in cols {
                adj[n + i].push(c);
                adj[c].push(n + i);
            }
        } else {
            for &a in cols {
                for &b in cols {
                    if a != b {
                        adj[a].push(b);
                    }
                }
            }
        }
    }
    for a in &mut adj {
        a.sort_unstable();
        a.dedup();
    }
    let perm = minimum_degree(&adj, false);
    let mut iperm = vec![0; nk];
    for (k, &i) in perm.iter().enumerate() {
        iperm[i] = k;
    }
    let mut cols: Vec<Vec<usize>> = (0..nk).map(|k| vec![k]).collect();
    for (v, nb) in adj.iter().enumerate() {
        for &u in nb {
            let (a, b) = (iperm[v], iperm[u]);
            if a < b {
                cols[b].push(a);
            }
        }
    }
    let mut colptr = vec![0];
    let mut rowind = Vec::new();
    for c in &mut cols {
        c.sort_unstable();
        c.dedup();
        rowind.extend_from_slice(c);
        colptr.push(rowind.len());
    }
    let parent = elimination_tree(nk, &colptr, &rowind);
    let (l_colptr, l_rowind) = symbolic_factor(nk, &colptr, &rowind, &parent);
    let flops = (0..nk)
        .map(|j| {
            let c = (l_colptr[j + 1] - l_colptr[j]) as u64;
            c * (c + 1) / 2
        })
        .sum();
    (nk, l_rowind.len(), flops)
}

/// A QP structure built at run time (a family read from a file), leaked to `'static` like the
/// generated ones. The pattern is the union of the nonzeros of the given dense matrices (the
/// family's instances), `P` upper triangle; rows are named `row{i}`, variables `x{j}`.
pub fn leak_dense_structure(
    name: &str,
    n_eq: usize,
    p_instances: &[&[Vec<f64>]],
    a_instances: &[&[Vec<f64>]],
) -> Result<&'static QpStructure, String> {
    let n = p_instances
        .first()
        .map(|p| p.len())
        .ok_or("no instance given")?;
    let m = a_instances.first().map_or(0, |a| a.len());
    if p_instances
        .iter()
        .any(|p| p.len() != n || p.iter().any(|r| r.len() != n))
        || a_instances
            .iter()
            .any(|a| a.len() != m || a.iter().any(|r| r.len() != n))
    {
        return Err("instances of the family differ in dimensions".into());
    }
    if n_eq > m {
        return Err("n_eq > m".into());
    }
    let (mut p_colptr, mut p_rowval) = (vec![0], Vec::new());
    let (mut a_colptr, mut a_rowval) = (vec![0], Vec::new());
    for c in 0..n {
        for r in 0..=c {
            if p_instances.iter().any(|p| p[r][c] != 0.0 || p[c][r] != 0.0) {
                p_rowval.push(r);
            }
        }
        p_colptr.push(p_rowval.len());
        for r in 0..m {
            if a_instances.iter().any(|a| a[r][c] != 0.0) {
                a_rowval.push(r);
            }
        }
        a_colptr.push(a_rowval.len());
    }
    fn l<T>(v: Vec<T>) -> &'static [T] {
        Box::leak(v.into_boxed_slice())
    }
    fn ls(s: String) -> &'static str {
        Box::leak(s.into_boxed_str())
    }
    let name = ls(name.to_string());
    let mut blocks = Vec::new();
    if n_eq > 0 {
        blocks.push(RowBlock {
            spec_key: "equalities",
            start: 0,
            end: n_eq,
        });
    }
    if m > n_eq {
        blocks.push(RowBlock {
            spec_key: "inequalities",
            start: n_eq,
            end: m,
        });
    }
    let s: &'static QpStructure = Box::leak(Box::new(QpStructure {
        name,
        n,
        m,
        n_eq,
        p_colptr: l(p_colptr),
        p_rowval: l(p_rowval),
        a_colptr: l(a_colptr),
        a_rowval: l(a_rowval),
        var_names: l((0..n).map(|j| ls(format!("x{j}"))).collect()),
        row_names: l((0..m).map(|i| ls(format!("row{i}"))).collect()),
        row_blocks: l(blocks),
    }));
    s.validate()?;
    Ok(s)
}

/// Values of one dense instance laid out for `s` (from [`leak_dense_structure`]). `P` must be
/// symmetric; its upper triangle is read.
pub fn dense_values(
    s: &QpStructure,
    p: &[Vec<f64>],
    q: &[f64],
    a: &[Vec<f64>],
    b: &[f64],
) -> Result<QpValues, String> {
    if p.len() != s.n || q.len() != s.n || a.len() != s.m || b.len() != s.m {
        return Err("instance dimensions differ from the structure".into());
    }
    let mut v = QpValues::zeros(s);
    for c in 0..s.n {
        for e in s.p_colptr[c]..s.p_colptr[c + 1] {
            v.p[e] = p[s.p_rowval[e]][c];
        }
        for e in s.a_colptr[c]..s.a_colptr[c + 1] {
            v.a[e] = a[s.a_rowval[e]][c];
        }
    }
    // Every nonzero must be in the pattern (the structure is the union over the family).
    let in_p = (0..s.n).all(|c| {
        (0..=c).all(|r| p[r][c] == 0.0 || s.p_rowval[s.p_colptr[c]..s.p_colptr[c + 1]].contains(&r))
    });
    let in_a = (0..s.n).all(|c| {
        (0..s.m)
            .all(|r| a[r][c] == 0.0 || s.a_rowval[s.a_colptr[c]..s.a_colptr[c + 1]].contains(&r))
    });
    if !in_p || !in_a {
        return Err("instance has a nonzero outside the family's pattern".into());
    }
    v.q.copy_from_slice(q);
    v.b.copy_from_slice(b);
    Ok(v)
}

#[cfg(test)]
// Dense test oracles index by subscript, as the formulas do.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use cassie_support::ldl::Ldl;

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
        }
    }

    /// A random QP pattern (P upper with diagonal, A sparse).
    fn random_pattern(
        rng: &mut Lcg,
        n: usize,
        m: usize,
    ) -> (Vec<usize>, Vec<usize>, Vec<usize>, Vec<usize>) {
        let (mut pc, mut pr, mut ac, mut ar) = (vec![0], vec![], vec![0], vec![]);
        for c in 0..n {
            for r in 0..=c {
                if r == c || rng.next() < 0.1 {
                    pr.push(r);
                }
            }
            pc.push(pr.len());
            for r in 0..m {
                if rng.next() < 0.15 {
                    ar.push(r);
                }
            }
            ac.push(ar.len());
        }
        (pc, pr, ac, ar)
    }

    /// Dense LDL' without pivoting; returns L (strict lower) and D.
    fn dense_ldl(a: &[Vec<f64>]) -> (Vec<Vec<f64>>, Vec<f64>) {
        let n = a.len();
        let mut l = vec![vec![0.0; n]; n];
        let mut d = vec![0.0; n];
        for j in 0..n {
            let mut dj = a[j][j];
            for k in 0..j {
                dj -= l[j][k] * l[j][k] * d[k];
            }
            d[j] = dj;
            for i in j + 1..n {
                let mut v = a[i][j];
                for k in 0..j {
                    v -= l[i][k] * l[j][k] * d[k];
                }
                l[i][j] = v / dj;
            }
        }
        (l, d)
    }

    /// The dense permuted KKT matrix with random values on the pattern (quasi-definite).
    fn dense_kkt(sym: &KktSymbolic, rng: &mut Lcg) -> Vec<Vec<f64>> {
        let nk = sym.n_kkt();
        let mut k = vec![vec![0.0; nk]; nk];
        for c in 0..nk {
            k[c][c] = f64::from(sym.sign[c]) * (5.0 + rng.next());
        }
        for (&r, &c) in sym.k_row.iter().zip(&sym.k_col) {
            let v = rng.next() - 0.5;
            k[r][c] = v;
            k[c][r] = v;
        }
        k
    }

    #[test]
    fn symbolic_pattern_is_the_nonzeros_of_a_dense_ldl() {
        let mut rng = Lcg(11);
        for trial in 0..20 {
            let n = 3 + (trial * 7) % 20;
            let m = (trial * 5) % 25;
            let (pc, pr, ac, ar) = random_pattern(&mut rng, n, m);
            let pat = QpPattern {
                n,
                m,
                n_eq: m / 3,
                p_colptr: &pc,
                p_rowval: &pr,
                a_colptr: &ac,
                a_rowval: &ar,
            };
            for o in Ordering::ALL {
                let sym = KktSymbolic::with_ordering(&pat, o).unwrap();
                sym.ldl_pattern().validate().unwrap();
                let k = dense_kkt(&sym, &mut rng);
                let (l, d) = dense_ldl(&k);
                let nk = sym.n_kkt();
                for j in 0..nk {
                    let rows = &sym.l_rowind[sym.l_colptr[j]..sym.l_colptr[j + 1]];
                    for i in j + 1..nk {
                        assert_eq!(
                            l[i][j] != 0.0,
                            rows.contains(&i),
                            "trial {trial} {o:?}: L[{i}][{j}] = {}",
                            l[i][j]
                        );
                    }
                }
                // And the numeric factorisation over the pattern reproduces the dense one.
                let p = sym.ldl_pattern();
                let mut kval: Vec<f64> = (0..nk).map(|i| k[i][i]).collect();
                for (&r, &c) in sym.k_row.iter().zip(&sym.k_col) {
                    kval.push(k[r][c]);
                }
                let mut f = Ldl::new(&p).unwrap();
                f.factor(&p, &kval, 0.0, 1e-7).unwrap();
                for j in 0..nk {
                    assert!((f.d()[j] - d[j]).abs() <= 1e-10 * d[j].abs());
                    for q in sym.l_colptr[j]..sym.l_colptr[j + 1] {
                        let i = sym.l_rowind[q];
                        assert!((f.l_values()[q] - l[i][j]).abs() <= 1e-10 * (1.0 + l[i][j].abs()));
                    }
                }
            }
        }
    }

    #[test]
    fn orderings_are_permutations_and_maps_point_at_their_entries() {
        let mut rng = Lcg(3);
        let (pc, pr, ac, ar) = random_pattern(&mut rng, 30, 40);
        let pat = QpPattern {
            n: 30,
            m: 40,
            n_eq: 10,
            p_colptr: &pc,
            p_rowval: &pr,
            a_colptr: &ac,
            a_rowval: &ar,
        };
        let s: &'static QpStructure = Box::leak(Box::new(QpStructure {
            name: "random",
            n: 30,
            m: 40,
            n_eq: 10,
            p_colptr: Box::leak(pc.clone().into_boxed_slice()),
            p_rowval: Box::leak(pr.clone().into_boxed_slice()),
            a_colptr: Box::leak(ac.clone().into_boxed_slice()),
            a_rowval: Box::leak(ar.clone().into_boxed_slice()),
            var_names: Box::leak(vec![""; 30].into_boxed_slice()),
            row_names: Box::leak(vec![""; 40].into_boxed_slice()),
            row_blocks: Box::leak(
                vec![RowBlock {
                    spec_key: "all",
                    start: 0,
                    end: 40,
                }]
                .into_boxed_slice(),
            ),
        }));
        for o in Ordering::ALL {
            let sym = KktSymbolic::with_ordering(&pat, o).unwrap();
            let mut seen = sym.perm.clone();
            seen.sort_unstable();
            assert_eq!(seen, (0..70).collect::<Vec<_>>(), "{o:?}");
            // The run-time validation of the tables (maps, signs, fingerprint) accepts them.
            sym.leak("random").validate(s).unwrap();
        }
        let best = KktSymbolic::analyse(&pat).unwrap();
        let natural = KktSymbolic::with_ordering(&pat, Ordering::Natural).unwrap();
        assert!(best.cost() <= natural.cost());
    }

    #[test]
    fn minimum_degree_eliminates_a_star_centre_last() {
        // Star graph: eliminating the centre first fills everything; minimum degree leaves it
        // for last and produces no fill.
        let n = 6;
        let mut adj = vec![Vec::new(); n];
        for v in 1..n {
            adj[0].push(v);
            adj[v].push(0);
        }
        // (With two nodes left both have degree 1; the tie goes to the lower index.)
        assert_eq!(minimum_degree(&adj, false), [1, 2, 3, 4, 0, 5]);
        assert_eq!(minimum_degree(&adj, true), [5, 4, 3, 2, 1, 0]);
    }

    #[test]
    fn dense_family_structure_is_the_union_pattern() {
        let p1 = vec![vec![2.0, 0.0], vec![0.0, 1.0]];
        let p2 = vec![vec![2.0, 0.5], vec![0.5, 0.0]];
        let a1 = vec![vec![1.0, 0.0]];
        let a2 = vec![vec![0.0, 1.0]];
        let s = leak_dense_structure("fam", 0, &[&p1, &p2], &[&a1, &a2]).unwrap();
        assert_eq!(s.p_rowval, [0, 0, 1]);
        assert_eq!(s.a_rowval, [0, 0]);
        let v = dense_values(s, &p2, &[1.0, 2.0], &a2, &[3.0]).unwrap();
        assert_eq!(v.p, [2.0, 0.5, 0.0]);
        assert_eq!(v.a, [0.0, 1.0]);
        let outside = vec![vec![1.0, 1.0]];
        assert!(dense_values(s, &p1, &[0.0; 2], &outside, &[0.0]).is_ok());
        let s1 = leak_dense_structure("fam1", 0, &[&p1], &[&a1]).unwrap();
        assert!(dense_values(s1, &p1, &[0.0; 2], &outside, &[0.0]).is_err());
    }
}
