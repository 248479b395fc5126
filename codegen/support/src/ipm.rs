//! A primal-dual interior-point QP solver over generation-time KKT tables.
//!
//! Problem (the layout of [`QpStructure`]/[`QpValues`]):
//! `min 0.5 x'Px + q'x  s.t.  A x + s = b,  s in {0}^n_eq x R+^(m - n_eq)`.
//!
//! # Method
//! Mehrotra predictor-corrector on the homogeneous self-dual embedding, the formulation of
//! Clarabel (Goulart & Chen 2024) specialised to the zero and non-negative cones: iterates
//! `(x, s, z, tau, kappa)`, residuals `rx = -(Px + A'z + q tau)`, `rz = Ax + s - b tau`,
//! `r_tau = q'x + b'z + kappa + x'Px / tau`, centering `sigma = (1 - alpha_aff)^3`, step
//! fraction 0.99. The embedding gives infeasibility certificates for free: when `kappa / tau`
//! grows, `(x, z) / kappa` is a primal (`A'z = 0, b'z < 0`) or dual (`Px = 0, Ax + s = 0,
//! q'x < 0`) certificate. Termination uses Clarabel's criteria on the *original* (unscaled)
//! data: relative primal/dual residuals below `tol_feas`, and absolute or relative gap
//! `|primal - dual objective|` below `tol_gap_*`.
//!
//! Before iterating, the data are equilibrated (Ruiz scaling of `[[P, A'], [A, 0]]` plus a
//! cost scaling, Clarabel's scheme); the criteria above are evaluated in the original scaling.
//! Without it the embedding's `tau` collapses on the MPC QPs (weights up to 5000 make the
//! objective ~1e3 against O(1) constraints) and iterations rise from ~13 to up to 25.
//! A warm-started solve starts from the previous solve's scaling and makes one pass
//! ([`IpmSettings::equilibrate_warm_iter`]) instead of five from scratch: the equilibration
//! was a fifth of a warm solve's time.
//!
//! Every iteration factors one quasi-definite KKT matrix
//! `K = [[P + eps I, A'], [A, -(H + eps I)]]`, `H = diag(s / z)` on inequality rows and 0 on
//! equality rows, and solves with it three times: the constant right-hand side `[-q; b]` of the
//! embedding, the affine (predictor) and the combined (corrector) direction. The KKT matrix's
//! ordering, pattern and symbolic factorisation are tables ([`KktTables`]) computed at
//! generation time by `cassie_codegen::kkt`; per solve the `P`/`A` values are scattered into the
//! KKT value array through constant maps, per iteration only the `n + m` diagonal entries
//! change.
//!
//! Iterative refinement against the unregularised matrix (up to `refine_max_iter` steps, stop
//! rules of Clarabel) is switched on per solve when needed: the iteration starts without it (the
//! `eps = 1e-8` regularisation perturbs the directions by ~1e-8, which the predictor-corrector
//! absorbs: same iteration counts and accuracy on every test QP, at two thirds of the time) and,
//! as soon as an iteration fails (no usable step, a non-finite direction, residuals growing),
//! returns to the previous iterate and refines every solve from then on. `refine_always`
//! restores Clarabel's policy.
//!
//! # Start
//! Cold, like Clarabel: `x, z` from the KKT system with `H = I`, `s = -z`, both shifted into
//! the cone interior. With [`IpmSettings::warm_start`] a solve that follows a successful one
//! starts instead from the previous solution (mapped into this solve's scaling, slacks and
//! multipliers lifted to `warm_start_margin`), which skips the start's factorisation and, on
//! the MPC sequences of a closed loop (consecutive QPs differ little), cuts the iterations from
//! 13-14 to 3-6. A warm-started solve that does not end `Solved` is repeated cold, so warm
//! starting changes the cost of a solve, never its outcome; the solve is deterministic in its
//! data and the previous solution.
//!
//! # Per-iteration work
//! One factorisation (the off-diagonal part of `K` is loaded into the factor once per solve,
//! only the diagonal changes per iteration), one two-vector solve (the constant system and the
//! affine direction share a pass over `L`) and one single solve (the corrector). The vector
//! work around them is fused where that saves passes (each direction with its step length,
//! the reduced right-hand side with its `s z` term, the new iterate written into the previous
//! one's buffers, which are then swapped, so the fallback iterate costs no copy), and the
//! reductions (dot products, infinity norms, the finiteness test of a solve) run in independent
//! lanes: a single running sum or maximum is a chain of dependent floating-point operations,
//! one latency (4 cycles) per entry, which was the bound of those loops.
//!
//! The solve allocates nothing: every buffer is sized in [`IpmSolver::new`].

use crate::ldl::{Ldl, LdlPattern};
use crate::qp::{QpStructure, QpValues};
use crate::solver::{Limits, QpSolver, SolveError, SolveInfo, SolveStatus};
use std::time::Instant;

/// Generation-time tables of one QP structure: the KKT ordering and symbolic factorisation, and
/// where the entries of `P`, `A` and the diagonal live in the KKT value array.
///
/// KKT indices: `0..n` are the primal variables, `n..n + m` the constraint rows. `perm[k]` is
/// the KKT index at position `k` of the factored (permuted) matrix, `iperm` its inverse. The
/// KKT value array is `[diagonal, in permuted order; the off-diagonal entries ldl.k_row/k_col]`:
/// the diagonal entry of KKT index `i` is at `iperm[i]`.
#[derive(Debug)]
pub struct KktTables {
    /// Name of the QP these tables were generated for (`QpStructure::name`).
    pub qp_name: &'static str,
    pub n: usize,
    pub m: usize,
    pub n_eq: usize,
    /// [`pattern_fingerprint`] of the structure's `P` and `A` patterns.
    pub pattern_fingerprint: u64,
    /// Which ordering the generator chose (for reports).
    pub ordering: &'static str,
    pub perm: &'static [usize],
    pub iperm: &'static [usize],
    /// Position in the KKT value array of each stored entry of `P` (upper triangle).
    pub p_map: &'static [usize],
    /// Position of each stored entry of `A` (its transpose, in the upper triangle).
    pub a_map: &'static [usize],
    pub ldl: LdlPattern<'static>,
}

/// FNV-1a over the dimensions and patterns of a QP: tables built for another structure are
/// rejected at solver construction.
pub fn pattern_fingerprint(
    n: usize,
    m: usize,
    n_eq: usize,
    p_colptr: &[usize],
    p_rowval: &[usize],
    a_colptr: &[usize],
    a_rowval: &[usize],
) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |v: usize| {
        for b in (v as u64).to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for v in [n, m, n_eq] {
        eat(v);
    }
    for part in [p_colptr, p_rowval, a_colptr, a_rowval] {
        eat(part.len());
        part.iter().for_each(|&v| eat(v));
    }
    h
}

impl KktTables {
    /// Dimension of the KKT matrix.
    pub fn n_kkt(&self) -> usize {
        self.n + self.m
    }

    /// Checks that these tables belong to `s` and are internally consistent.
    pub fn validate(&self, s: &QpStructure) -> Result<(), String> {
        if (self.n, self.m, self.n_eq) != (s.n, s.m, s.n_eq) {
            return Err(format!(
                "KKT tables `{}` are for (n, m, n_eq) = ({}, {}, {}), the structure has \
                 ({}, {}, {})",
                self.qp_name, self.n, self.m, self.n_eq, s.n, s.m, s.n_eq
            ));
        }
        let fp = pattern_fingerprint(
            s.n, s.m, s.n_eq, s.p_colptr, s.p_rowval, s.a_colptr, s.a_rowval,
        );
        if fp != self.pattern_fingerprint {
            return Err(format!(
                "KKT tables `{}` were generated for another sparsity pattern (stale tables?)",
                self.qp_name
            ));
        }
        let nk = self.n_kkt();
        let l = &self.ldl;
        if l.n != nk {
            return Err("LDL pattern dimension".into());
        }
        l.validate()?;
        if self.perm.len() != nk || self.iperm.len() != nk {
            return Err("permutation length".into());
        }
        for (k, &i) in self.perm.iter().enumerate() {
            if i >= nk || self.iperm[i] != k {
                return Err("perm/iperm are not inverse permutations".into());
            }
        }
        for i in 0..nk {
            let want = if i < self.n { 1 } else { -1 };
            if l.sign[self.iperm[i]] != want {
                return Err(format!("pivot sign of KKT index {i}"));
            }
        }
        if self.p_map.len() != s.p_nnz() || self.a_map.len() != s.a_nnz() {
            return Err("map lengths".into());
        }
        // Every map entry points at the entry it claims, and no two entries share a position
        // (the diagonal of P shares the diagonal of the KKT matrix, which is not mapped).
        let mut used = vec![false; l.nnz_k()];
        let mut at = |pos: usize, r: usize, c: usize| -> Result<(), String> {
            let (pr, pc) = (self.iperm[r], self.iperm[c]);
            let want = if pr == pc {
                Some(pr)
            } else {
                let key = (pr.max(pc), pr.min(pc));
                let (mut lo, mut hi) = (0, l.k_row.len());
                while lo < hi {
                    let mid = (lo + hi) / 2;
                    if (l.k_col[mid], l.k_row[mid]) < key {
                        lo = mid + 1;
                    } else {
                        hi = mid;
                    }
                }
                (lo < l.k_row.len() && (l.k_col[lo], l.k_row[lo]) == key).then_some(nk + lo)
            };
            if want != Some(pos) {
                return Err(format!("map entry for KKT ({r}, {c}) points elsewhere"));
            }
            if pr != pc {
                if used[pos] {
                    return Err(format!("two entries map to KKT ({r}, {c})"));
                }
                used[pos] = true;
            }
            Ok(())
        };
        for c in 0..s.n {
            for e in s.p_colptr[c]..s.p_colptr[c + 1] {
                at(self.p_map[e], s.p_rowval[e], c)?;
            }
            for e in s.a_colptr[c]..s.a_colptr[c + 1] {
                at(self.a_map[e], s.n + s.a_rowval[e], c)?;
            }
        }
        Ok(())
    }
}

/// Settings of the interior-point solver (defaults: Clarabel's).
#[derive(Debug, Clone, Copy)]
pub struct IpmSettings {
    pub max_iter: u32,
    pub time_limit_s: f64,
    pub tol_gap_abs: f64,
    pub tol_gap_rel: f64,
    pub tol_feas: f64,
    pub tol_infeas_abs: f64,
    pub tol_infeas_rel: f64,
    pub tol_ktratio: f64,
    /// Reduced tolerances for `AlmostSolved` (and infeasibility) when a solve stops early.
    pub reduced_tol_gap_abs: f64,
    pub reduced_tol_gap_rel: f64,
    pub reduced_tol_feas: f64,
    pub reduced_tol_infeas_abs: f64,
    pub reduced_tol_infeas_rel: f64,
    pub reduced_tol_ktratio: f64,
    pub max_step_fraction: f64,
    pub min_terminate_step_length: f64,
    /// Static regularisation `eps` on the KKT diagonal (signed by block).
    pub static_reg: f64,
    /// Pivots `d` with `sign * d <= dyn_reg_eps` become `sign * dyn_reg_delta`.
    pub dyn_reg_eps: f64,
    pub dyn_reg_delta: f64,
    /// Refinement steps per KKT solve when refinement is on.
    pub refine_max_iter: u32,
    /// Refine every solve (Clarabel's policy). Off by default: the iteration runs without
    /// refinement (the static regularisation perturbs directions by ~1e-8, which the
    /// predictor-corrector absorbs) and switches refinement on, from the previous iterate, as
    /// soon as an iteration fails (no usable step, non-finite direction, residuals growing).
    pub refine_always: bool,
    pub refine_reltol: f64,
    pub refine_abstol: f64,
    pub refine_stop_ratio: f64,
    /// Ruiz equilibration passes (with cost scaling) before each solve; 0 disables it.
    /// Clarabel makes 10; on the MPC and benchmark QPs 3 give the same iteration counts, and a
    /// pass costs about as much as half an iteration, so the default is 5.
    pub equilibrate_max_iter: u32,
    /// Ruiz passes of a warm-started solve, which start from the previous solve's scaling
    /// instead of from scratch (0: reuse it unchanged; at most `equilibrate_max_iter`, so
    /// that 0 there switches equilibration off altogether). A cold retry of a failed warm start
    /// equilibrates from scratch, so this changes the cost of a solve, never its outcome.
    pub equilibrate_warm_iter: u32,
    pub equilibrate_min_scaling: f64,
    pub equilibrate_max_scaling: f64,
    /// Start from the previous solve's solution (pushed into the cone interior by
    /// `warm_start_margin`) when that solve succeeded; otherwise, and by default, cold.
    pub warm_start: bool,
    /// Smallest slack and multiplier (in the equilibrated scaling) of a warm start.
    pub warm_start_margin: f64,
}

impl Default for IpmSettings {
    fn default() -> Self {
        Self {
            max_iter: 100,
            time_limit_s: f64::INFINITY,
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            tol_feas: 1e-8,
            tol_infeas_abs: 1e-8,
            tol_infeas_rel: 1e-8,
            tol_ktratio: 1e-6,
            reduced_tol_gap_abs: 5e-5,
            reduced_tol_gap_rel: 5e-5,
            reduced_tol_feas: 1e-4,
            reduced_tol_infeas_abs: 5e-12,
            reduced_tol_infeas_rel: 5e-5,
            reduced_tol_ktratio: 1e-4,
            max_step_fraction: 0.99,
            min_terminate_step_length: 1e-4,
            static_reg: 1e-8,
            dyn_reg_eps: 1e-13,
            dyn_reg_delta: 2e-7,
            refine_max_iter: 3,
            refine_always: false,
            refine_reltol: 1e-13,
            refine_abstol: 1e-12,
            refine_stop_ratio: 5.0,
            equilibrate_max_iter: 5,
            equilibrate_warm_iter: 1,
            equilibrate_min_scaling: 1e-4,
            equilibrate_max_scaling: 1e4,
            warm_start: false,
            warm_start_margin: 1e-4,
        }
    }
}

impl From<Limits> for IpmSettings {
    /// The limits the Clarabel backend takes: iteration cap, time budget, and one tolerance for
    /// gap and feasibility.
    fn from(l: Limits) -> Self {
        Self {
            max_iter: l.max_iter,
            time_limit_s: l.time_limit_s,
            tol_gap_abs: l.tol,
            tol_gap_rel: l.tol,
            tol_feas: l.tol,
            ..Self::default()
        }
    }
}

/// Details of the last solve beyond [`SolveInfo`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IpmStats {
    pub cost_primal: f64,
    pub cost_dual: f64,
    pub gap_abs: f64,
    pub gap_rel: f64,
    /// Relative primal and dual residuals (what `tol_feas` bounds).
    pub res_primal: f64,
    pub res_dual: f64,
    pub ktratio: f64,
    pub mu: f64,
    pub factorizations: u32,
    /// Total iterative-refinement steps over all KKT solves.
    pub refine_steps: u32,
    /// Pivots replaced by dynamic regularisation, summed over factorisations.
    pub dynamic_regularizations: u32,
    /// Whether iterative refinement was on (always, or switched on after a failed iteration).
    pub refined: bool,
    /// Whether the solution came from a warm-started iteration (false when the warm start was
    /// retried cold).
    pub warm_started: bool,
}

/// The typed refusal of values that do not fit `s` or are not finite (shared by the generated
/// solvers' `solve`).
pub(crate) fn check_values(s: &QpStructure, values: &QpValues) -> Result<(), SolveError> {
    let qp = s.name;
    if values.p.len() != s.p_nnz()
        || values.q.len() != s.n
        || values.a.len() != s.a_nnz()
        || values.b.len() != s.m
    {
        return Err(SolveError::BadStructure {
            qp,
            reason: String::from("values do not match the structure's dimensions"),
        });
    }
    if !values.all_finite() {
        return Err(SolveError::NonFinite {
            qp,
            what: "QP data",
        });
    }
    Ok(())
}

/// The KKT matrix of one structure: values, factors and the refinement work space (all in the
/// permuted ordering).
#[derive(Debug)]
struct Kkt {
    t: &'static KktTables,
    ldl: Ldl,
    /// `[diagonal; off-diagonal entries]`: the off-diagonal part is written once per solve
    /// (and handed to the factor, which keeps it), the diagonal once per iteration.
    kval: Vec<f64>,
    /// The static regularisation currently on the diagonal.
    eps: f64,
    b: Vec<f64>,
    x: Vec<f64>,
    /// Second right-hand side of the two-vector solve.
    x_b: Vec<f64>,
    e: Vec<f64>,
    dx: Vec<f64>,
    refine_steps: u32,
}

impl Kkt {
    fn new(t: &'static KktTables) -> Result<Self, String> {
        let nk = t.n_kkt();
        Ok(Self {
            t,
            ldl: Ldl::new(&t.ldl)?,
            kval: vec![0.0; t.ldl.nnz_k()],
            eps: 0.0,
            b: vec![0.0; nk],
            x: vec![0.0; nk],
            x_b: vec![0.0; nk],
            e: vec![0.0; nk],
            dx: vec![0.0; nk],
            refine_steps: 0,
        })
    }

    /// Scatters `P` and `A` into the value array (and the factor's constant part); returns
    /// `P`'s diagonal in `p_diag` (the diagonal is written per iteration by `set_diagonal`).
    fn load(&mut self, s: &QpStructure, v: &QpValues, p_diag: &mut [f64]) {
        self.kval.fill(0.0);
        for (&pos, &a) in self.t.a_map.iter().zip(&v.a) {
            self.kval[pos] = a;
        }
        p_diag.fill(0.0);
        for (c, (d, col)) in p_diag.iter_mut().zip(s.p_colptr.windows(2)).enumerate() {
            for e in col[0]..col[1] {
                if s.p_rowval[e] == c {
                    *d += v.p[e];
                } else {
                    self.kval[self.t.p_map[e]] = v.p[e];
                }
            }
        }
        let nk = self.t.n_kkt();
        self.ldl.set_offdiagonal(&self.kval[nk..]);
    }

    /// Writes the diagonal `P_ii + eps` and `-(h_i + eps)`.
    fn set_diagonal(&mut self, p_diag: &[f64], h: &[f64], eps: f64) {
        let (ix, iz) = self.t.iperm.split_at(p_diag.len());
        for (&pos, &d) in ix.iter().zip(p_diag) {
            self.kval[pos] = d + eps;
        }
        for (&pos, &d) in iz.iter().zip(h) {
            self.kval[pos] = -(d + eps);
        }
        self.eps = eps;
    }

    fn factor(&mut self, st: &IpmSettings) -> bool {
        let nk = self.t.n_kkt();
        self.ldl
            .factor_diagonal(&self.kval[..nk], st.dyn_reg_eps, st.dyn_reg_delta)
            .is_ok()
    }

    /// `e = b - K0 x` with `K0` the matrix without static regularisation; returns `|e|_inf`.
    fn residual(&self, x: &[f64], e: &mut [f64]) -> f64 {
        let p = &self.t.ldl;
        let n = p.n;
        for (k, ek) in e.iter_mut().enumerate() {
            *ek = self.b[k] - (self.kval[k] - f64::from(p.sign[k]) * self.eps) * x[k];
        }
        for ((&r, &c), &v) in p.k_row.iter().zip(p.k_col).zip(&self.kval[n..]) {
            e[r] -= v * x[c];
            e[c] -= v * x[r];
        }
        e.iter().fold(0.0, |m, v| m.max(v.abs()))
    }

    /// `dst[iperm[i]] = [bx; bz][i]`
    fn scatter(t: &KktTables, bx: &[f64], bz: &[f64], dst: &mut [f64]) {
        let (ix, iz) = t.iperm.split_at(t.n);
        for (&k, &v) in ix.iter().zip(bx) {
            dst[k] = v;
        }
        for (&k, &v) in iz.iter().zip(bz) {
            dst[k] = v;
        }
    }

    /// `[outx; outz][i] = src[iperm[i]]`; returns whether every entry is finite.
    fn gather(t: &KktTables, src: &[f64], outx: &mut [f64], outz: &mut [f64]) -> bool {
        // A flag rather than a running sum: a chain of dependent additions would cost an FP
        // add latency per entry.
        let mut bad = false;
        let (ix, iz) = t.iperm.split_at(t.n);
        for (o, &k) in outx.iter_mut().zip(ix) {
            *o = src[k];
            bad |= !o.is_finite();
        }
        for (o, &k) in outz.iter_mut().zip(iz) {
            *o = src[k];
            bad |= !o.is_finite();
        }
        !bad
    }

    /// Solves `K [x; z] = [bx; bz]` and `K [x'; z'] = [bx'; bz']` in one pass over the factor,
    /// without refinement. Returns false when a result is not finite.
    #[allow(clippy::too_many_arguments)]
    fn solve2_unrefined(
        &mut self,
        bx: &[f64],
        bz: &[f64],
        bx2: &[f64],
        bz2: &[f64],
        outx: &mut [f64],
        outz: &mut [f64],
        outx2: &mut [f64],
        outz2: &mut [f64],
    ) -> bool {
        let t = self.t;
        Self::scatter(t, bx, bz, &mut self.x);
        Self::scatter(t, bx2, bz2, &mut self.x_b);
        self.ldl.solve2(&mut self.x, &mut self.x_b);
        let ok = Self::gather(t, &self.x, outx, outz);
        Self::gather(t, &self.x_b, outx2, outz2) && ok
    }

    /// Solves `K0 [x; z] = [bx; bz]` with the factors of `K` and iterative refinement.
    /// Returns false when the result is not finite.
    fn solve(
        &mut self,
        st: &IpmSettings,
        refine_steps: u32,
        bx: &[f64],
        bz: &[f64],
        outx: &mut [f64],
        outz: &mut [f64],
    ) -> bool {
        let t = self.t;
        if refine_steps == 0 {
            Self::scatter(t, bx, bz, &mut self.x);
            self.ldl.solve(&mut self.x);
            return Self::gather(t, &self.x, outx, outz);
        }
        Self::scatter(t, bx, bz, &mut self.b);
        self.x.copy_from_slice(&self.b);
        self.ldl.solve(&mut self.x);
        let normb = self.b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut e = std::mem::take(&mut self.e);
        let mut dx = std::mem::take(&mut self.dx);
        let mut norme = self.residual(&self.x, &mut e);
        let mut finite = norme.is_finite();
        for _ in 0..refine_steps {
            if !finite || norme <= st.refine_abstol + st.refine_reltol * normb {
                break;
            }
            self.refine_steps += 1;
            let last = norme;
            dx.copy_from_slice(&e);
            self.ldl.solve(&mut dx);
            for (d, &x) in dx.iter_mut().zip(&self.x) {
                *d += x;
            }
            norme = self.residual(&dx, &mut e);
            if !norme.is_finite() {
                finite = false;
                break;
            }
            let ratio = last / norme;
            if ratio < st.refine_stop_ratio {
                if ratio > 1.0 {
                    std::mem::swap(&mut self.x, &mut dx);
                }
                break;
            }
            std::mem::swap(&mut self.x, &mut dx);
        }
        self.e = e;
        self.dx = dx;
        Self::gather(t, &self.x, outx, outz) && finite
    }
}

/// Internal outcome before mapping to [`SolveStatus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Status {
    Unsolved,
    Solved,
    PrimalInfeasible,
    DualInfeasible,
    MaxIterations,
    TimeLimit,
    InsufficientProgress,
    NumericalError,
    /// A factorisation met a non-finite pivot.
    FactorError,
}

/// Iterate of the embedding.
#[derive(Debug, Clone)]
struct Iterate {
    x: Vec<f64>,
    s: Vec<f64>,
    z: Vec<f64>,
    tau: f64,
    kappa: f64,
}

impl Iterate {
    fn new(n: usize, m: usize) -> Self {
        Self {
            x: vec![0.0; n],
            s: vec![0.0; m],
            z: vec![0.0; m],
            tau: 1.0,
            kappa: 1.0,
        }
    }
    fn copy_from(&mut self, o: &Self) {
        self.x.copy_from_slice(&o.x);
        self.s.copy_from_slice(&o.s);
        self.z.copy_from_slice(&o.z);
        self.tau = o.tau;
        self.kappa = o.kappa;
    }
}

/// Residuals of the embedding and the products they are built from.
#[derive(Debug)]
struct Residuals {
    px: Vec<f64>,
    /// `-A'z`
    rx_inf: Vec<f64>,
    /// `Ax + s`
    rz_inf: Vec<f64>,
    rx: Vec<f64>,
    rz: Vec<f64>,
    rtau: f64,
    dot_qx: f64,
    dot_bz: f64,
    dot_sz: f64,
    dot_xpx: f64,
    /// Infinity norms in the original scaling, computed with the residuals:
    /// `|D x|`, `|E z|` (before the cost unscaling `1 / c`), `|E^-1 s|`, `|D^-1 rx|`,
    /// `|E^-1 rz|`.
    norm_x: f64,
    norm_z: f64,
    norm_s: f64,
    norm_rx: f64,
    norm_rz: f64,
}

/// `max(m, |x|)` for a running infinity norm: a NaN `x` is skipped, as by `f64::max`, without
/// its NaN handling in the loop.
#[inline(always)]
fn max_abs(m: f64, x: f64) -> f64 {
    let a = x.abs();
    if a > m { a } else { m }
}

/// `|v|_inf`, NaN entries skipped (as by `f64::max`), in four independent lanes (see
/// [`scaled_norm`]).
pub(crate) fn inf_norm(v: &[f64]) -> f64 {
    let mut m = [0.0f64; 4];
    let c = v.chunks_exact(4);
    let tail = c.remainder().iter().fold(0.0, |t, &x| max_abs(t, x));
    for x in c {
        for k in 0..4 {
            m[k] = max_abs(m[k], x[k]);
        }
    }
    m[0].max(m[1]).max(m[2].max(m[3])).max(tail)
}

/// `|v|_inf`, or NaN when an entry is not finite (a running maximum alone skips NaN).
pub(crate) fn inf_norm_finite(v: &[f64]) -> f64 {
    if all_finite(v) { inf_norm(v) } else { f64::NAN }
}

/// Whether every entry is finite, without short-circuiting (an `and` reduction vectorises; a
/// loop that exits early does not).
pub(crate) fn all_finite(v: &[f64]) -> bool {
    v.iter().fold(true, |ok, x| ok & x.is_finite())
}

/// `|v .* w|_inf`, in four independent lanes (a single running maximum is a chain of
/// dependent operations, one latency per entry).
fn scaled_norm(v: &[f64], w: &[f64]) -> f64 {
    let n = v.len().min(w.len());
    let (v, w) = (&v[..n], &w[..n]);
    let mut m = [0.0f64; 4];
    let (cv, cw) = (v.chunks_exact(4), w.chunks_exact(4));
    let mut tail = 0.0f64;
    for (&x, &y) in cv.remainder().iter().zip(cw.remainder()) {
        tail = max_abs(tail, x * y);
    }
    for (x, y) in cv.zip(cw) {
        for k in 0..4 {
            m[k] = max_abs(m[k], x[k] * y[k]);
        }
    }
    m[0].max(m[1]).max(m[2].max(m[3])).max(tail)
}

/// `a'b`, in four independent partial sums (see [`scaled_norm`]).
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let mut tail = 0.0;
    for (&x, &y) in ca.remainder().iter().zip(cb.remainder()) {
        tail += x * y;
    }
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `y = P x` with `P` symmetric, stored as its upper triangle (rows ascending, so a column's
/// diagonal entry is its last).
pub(crate) fn sym_mul(s: &QpStructure, p: &[f64], x: &[f64], y: &mut [f64]) {
    y.fill(0.0);
    for c in 0..s.n {
        let xc = x[c];
        let (lo, mut hi) = (s.p_colptr[c], s.p_colptr[c + 1]);
        if hi > lo && s.p_rowval[hi - 1] == c {
            hi -= 1;
            y[c] += p[hi] * xc;
        }
        let mut acc = 0.0;
        for (&r, &v) in s.p_rowval[lo..hi].iter().zip(&p[lo..hi]) {
            y[r] += v * xc;
            acc += v * x[r];
        }
        y[c] += acc;
    }
}

/// Moves the non-negative part of a cone vector into the interior (Clarabel's rule).
fn shift_to_interior(v: &mut [f64]) {
    if v.is_empty() {
        return;
    }
    let min = v.iter().fold(f64::INFINITY, |m, &x| m.min(x));
    let pos: f64 = v.iter().filter(|&&x| x > 0.0).sum();
    let target = (0.1 * pos / v.len() as f64).max(1.0);
    let shift = if min <= 0.0 {
        -min + target
    } else if min < target {
        target - min
    } else {
        0.0
    };
    v.iter_mut().for_each(|x| *x += shift);
}

/// The interior-point solver for one structure; every buffer is allocated here, once.
#[derive(Debug)]
pub struct IpmSolver {
    structure: &'static QpStructure,
    settings: IpmSettings,
    kkt: Kkt,
    p_diag: Vec<f64>,
    /// `s / z` on inequality rows, 0 on equality rows.
    h: Vec<f64>,
    /// `1 / z` on inequality rows (this iteration's).
    zinv: Vec<f64>,
    it: Iterate,
    prev: Iterate,
    step: Iterate,
    res: Residuals,
    /// `x` right-hand side of the corrector (the predictor's is `rx` itself).
    rhs_x: Vec<f64>,
    /// Solution of the constant system `K [x2; z2] = [-q; b]`.
    x2: Vec<f64>,
    z2: Vec<f64>,
    x1: Vec<f64>,
    z1: Vec<f64>,
    ds_const: Vec<f64>,
    /// `P x2` (scratch of `tau_denominator`).
    px2: Vec<f64>,
    /// `-q` of the (scaled) data of the current solve.
    neg_q: Vec<f64>,
    wz: Vec<f64>,
    x_out: Vec<f64>,
    z_out: Vec<f64>,
    s_out: Vec<f64>,
    stats: IpmStats,
    iterations: u32,
    /// Iterative refinement on for the current solve.
    refine: bool,
    /// Infinity norms of the original `q` and `b`.
    normq: f64,
    normb: f64,
    /// The equilibrated data the iteration runs on: `c D P D`, `c D q`, `E A D`, `E b`.
    scaled: QpValues,
    d: Vec<f64>,
    dinv: Vec<f64>,
    e: Vec<f64>,
    einv: Vec<f64>,
    c: f64,
    /// The last solve ended solved (or almost): `x_out, z_out, s_out` can seed a warm start.
    warm_available: bool,
}

impl IpmSolver {
    /// A solver with default settings ([`IpmSettings::default`], Clarabel's tolerances).
    pub fn new(
        structure: &'static QpStructure,
        tables: &'static KktTables,
    ) -> Result<Self, SolveError> {
        Self::with_settings(structure, tables, IpmSettings::default())
    }

    /// A solver with the iteration cap, time budget and tolerance of `limits` (the arguments
    /// of `ClarabelQp::new`, so callers can switch between the two).
    pub fn with_limits(
        structure: &'static QpStructure,
        tables: &'static KktTables,
        limits: Limits,
    ) -> Result<Self, SolveError> {
        Self::with_settings(structure, tables, limits.into())
    }

    pub fn with_settings(
        structure: &'static QpStructure,
        tables: &'static KktTables,
        settings: IpmSettings,
    ) -> Result<Self, SolveError> {
        let qp = structure.name;
        structure
            .validate()
            .and_then(|()| tables.validate(structure))
            .map_err(|reason| SolveError::BadStructure { qp, reason })?;
        let (n, m) = (structure.n, structure.m);
        Ok(Self {
            structure,
            settings,
            kkt: Kkt::new(tables).map_err(|reason| SolveError::BadStructure { qp, reason })?,
            p_diag: vec![0.0; n],
            h: vec![0.0; m],
            zinv: vec![0.0; m],
            it: Iterate::new(n, m),
            prev: Iterate::new(n, m),
            step: Iterate::new(n, m),
            res: Residuals {
                px: vec![0.0; n],
                rx_inf: vec![0.0; n],
                rz_inf: vec![0.0; m],
                rx: vec![0.0; n],
                rz: vec![0.0; m],
                rtau: 0.0,
                dot_qx: 0.0,
                dot_bz: 0.0,
                dot_sz: 0.0,
                dot_xpx: 0.0,
                norm_x: 0.0,
                norm_z: 0.0,
                norm_s: 0.0,
                norm_rx: 0.0,
                norm_rz: 0.0,
            },
            rhs_x: vec![0.0; n],
            x2: vec![0.0; n],
            z2: vec![0.0; m],
            x1: vec![0.0; n],
            z1: vec![0.0; m],
            ds_const: vec![0.0; m],
            px2: vec![0.0; n],
            neg_q: vec![0.0; n],
            wz: vec![0.0; m],
            x_out: vec![0.0; n],
            z_out: vec![0.0; m],
            s_out: vec![0.0; m],
            stats: IpmStats::default(),
            iterations: 0,
            refine: false,
            normq: 0.0,
            normb: 0.0,
            scaled: QpValues::zeros(structure),
            d: vec![1.0; n],
            dinv: vec![1.0; n],
            e: vec![1.0; m],
            einv: vec![1.0; m],
            c: 1.0,
            warm_available: false,
        })
    }

    pub fn structure(&self) -> &'static QpStructure {
        self.structure
    }

    pub fn tables(&self) -> &'static KktTables {
        self.kkt.t
    }

    pub fn settings(&self) -> &IpmSettings {
        &self.settings
    }

    pub fn set_settings(&mut self, settings: IpmSettings) {
        self.settings = settings;
    }

    /// Primal solution of the last solve (a certificate when dual infeasible).
    pub fn x(&self) -> &[f64] {
        &self.x_out
    }

    /// Multipliers of `A x + s = b` of the last solve (a certificate when primal infeasible).
    pub fn z(&self) -> &[f64] {
        &self.z_out
    }

    /// Slacks `s = b - A x` (as iterated) of the last solve.
    pub fn s(&self) -> &[f64] {
        &self.s_out
    }

    /// Makes `(x, z, s)` (a solution of a nearby QP, in the original scaling) the start of the
    /// next solve when [`IpmSettings::warm_start`] is on, in place of this solver's own last
    /// solution: the active-set solver hands over its previous solution this way. Slices of
    /// the wrong length are ignored.
    pub fn set_warm_start(&mut self, x: &[f64], z: &[f64], s: &[f64]) {
        if x.len() == self.x_out.len() && z.len() == self.z_out.len() && s.len() == self.s_out.len()
        {
            self.x_out.copy_from_slice(x);
            self.z_out.copy_from_slice(z);
            self.s_out.copy_from_slice(s);
            self.warm_available = true;
        }
    }

    /// Details of the last solve.
    pub fn stats(&self) -> &IpmStats {
        &self.stats
    }

    /// Spec constraints whose rows carry the infeasibility certificate of the last solve (rows
    /// with a non-negligible multiplier), deduplicated, in row order. Diagnostic; allocates.
    pub fn infeasible_constraints(&self) -> Vec<&'static str> {
        self.structure.constraints_in_certificate(self.z())
    }

    /// Solves the QP with these values. Allocates nothing.
    pub fn solve(&mut self, values: &QpValues) -> Result<SolveInfo, SolveError> {
        let s = self.structure;
        check_values(s, values)?;
        let start = Instant::now();
        self.normq = inf_norm(&values.q);
        self.normb = inf_norm(&values.b);
        let warm = self.settings.warm_start && self.warm_available;
        let st = self.settings;
        if warm {
            // (`equilibrate_max_iter = 0` switches equilibration off for warm solves too.)
            let passes = st.equilibrate_warm_iter.min(st.equilibrate_max_iter);
            self.equilibrate(values, passes, true);
        } else {
            self.equilibrate(values, st.equilibrate_max_iter, false);
        }
        let empty = || QpValues {
            p: Vec::new(),
            q: Vec::new(),
            a: Vec::new(),
            b: Vec::new(),
        };
        let mut scaled = std::mem::replace(&mut self.scaled, empty());
        let mut status = self.run(&scaled, start, warm);
        self.stats.warm_started = warm;
        if warm && status != Status::Solved && status != Status::TimeLimit {
            // A warm start that does not end solved (a jump in the data, a start too close to
            // the boundary) is retried cold, with the scaling computed afresh, so warm
            // starting never changes a solve's outcome, only its cost.
            let iters = self.iterations;
            self.scaled = scaled;
            self.equilibrate(values, st.equilibrate_max_iter, false);
            scaled = std::mem::replace(&mut self.scaled, empty());
            status = self.run(&scaled, start, false);
            self.iterations += iters;
            self.stats.warm_started = false;
        }
        self.scaled = scaled;
        let st = self.stats;
        let (status, objective) = match status {
            Status::Solved => (SolveStatus::Solved, st.cost_primal),
            Status::PrimalInfeasible => (SolveStatus::PrimalInfeasible, f64::NAN),
            Status::DualInfeasible => (SolveStatus::DualInfeasible, f64::NAN),
            other => {
                // Stopped early: usable at reduced accuracy?
                match self.check_convergence(true) {
                    Status::Solved => (SolveStatus::AlmostSolved, st.cost_primal),
                    Status::PrimalInfeasible => (SolveStatus::PrimalInfeasible, f64::NAN),
                    Status::DualInfeasible => (SolveStatus::DualInfeasible, f64::NAN),
                    _ => (
                        match other {
                            Status::MaxIterations => SolveStatus::MaxIterations,
                            Status::TimeLimit => SolveStatus::TimeLimit,
                            _ => SolveStatus::NumericalError,
                        },
                        st.cost_primal,
                    ),
                }
            }
        };
        // Unscale: by tau for solutions, by kappa for certificates.
        let infeasible = matches!(
            status,
            SolveStatus::PrimalInfeasible | SolveStatus::DualInfeasible
        );
        let scale = 1.0
            / if infeasible {
                self.it.kappa
            } else {
                self.it.tau
            };
        for ((o, &v), &d) in self.x_out.iter_mut().zip(&self.it.x).zip(&self.d) {
            *o = v * d * scale;
        }
        let zs = scale / self.c;
        for ((o, &v), &e) in self.z_out.iter_mut().zip(&self.it.z).zip(&self.e) {
            *o = v * e * zs;
        }
        for ((o, &v), &e) in self.s_out.iter_mut().zip(&self.it.s).zip(&self.einv) {
            *o = v * e * scale;
        }
        // Overflowing data (finite but huge) can end in a "converged" NaN iterate: never hand
        // that out as a solution.
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let status = if status.is_usable()
            && !(finite(&self.x_out) && finite(&self.z_out) && objective.is_finite())
        {
            SolveStatus::NumericalError
        } else {
            status
        };
        self.warm_available = status.is_usable();
        Ok(SolveInfo {
            status,
            iterations: self.iterations,
            time_s: start.elapsed().as_secs_f64(),
            objective,
            res_primal: st.res_primal,
            res_dual: st.res_dual,
        })
    }
}

// The iteration proper.
impl IpmSolver {
    fn run(&mut self, v: &QpValues, start: Instant, warm: bool) -> Status {
        let s = self.structure;
        let (n_eq, m) = (s.n_eq, s.m);
        let st = self.settings;
        self.stats = IpmStats::default();
        self.kkt.refine_steps = 0;
        self.iterations = 0;
        self.refine = st.refine_always;
        self.stats.refined = self.refine;
        self.kkt.load(s, v, &mut self.p_diag);

        for (w, &q) in self.neg_q.iter_mut().zip(&v.q) {
            *w = -q;
        }
        if warm {
            // Warm: the previous solution in this solve's scaling (x / d, c z / e, e s), with
            // slacks and multipliers of inequality rows lifted to the margin so the start is
            // interior. The termination criteria are the same as cold.
            let (c, mg) = (self.c, st.warm_start_margin);
            for ((x, &xo), &d) in self.it.x.iter_mut().zip(&self.x_out).zip(&self.d) {
                *x = xo / d;
            }
            for ((z, &zo), &e) in self.it.z.iter_mut().zip(&self.z_out).zip(&self.e) {
                *z = zo * c / e;
            }
            for ((sv, &so), &e) in self.it.s.iter_mut().zip(&self.s_out).zip(&self.e) {
                *sv = so * e;
            }
            self.it.s[..n_eq].fill(0.0);
            for i in n_eq..m {
                self.it.s[i] = self.it.s[i].max(mg);
                self.it.z[i] = self.it.z[i].max(mg);
            }
        } else {
            // Cold: K(H = I) [x; z] = [-q; b], s = -z, shifted into the cone.
            self.h[..n_eq].fill(0.0);
            self.h[n_eq..].fill(1.0);
            self.kkt.set_diagonal(&self.p_diag, &self.h, st.static_reg);
            if !self.factor() {
                return Status::NumericalError;
            }
            let r = self.refine_steps();
            if !self
                .kkt
                .solve(&st, r, &self.neg_q, &v.b, &mut self.it.x, &mut self.it.z)
            {
                return Status::NumericalError;
            }
            self.it.s[..n_eq].fill(0.0);
            for i in n_eq..m {
                self.it.s[i] = -self.it.z[i];
            }
            shift_to_interior(&mut self.it.s[n_eq..]);
            shift_to_interior(&mut self.it.z[n_eq..]);
        }
        self.it.tau = 1.0;
        self.it.kappa = 1.0;
        self.prev.copy_from(&self.it);

        let degree = (m - n_eq) as f64 + 1.0;
        let mut iter: u32 = 0;
        let mut prev_res = (f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY);
        loop {
            self.update_residuals(v);
            let mu = (self.res.dot_sz + self.it.tau * self.it.kappa) / degree;
            self.stats.mu = mu;
            self.update_info();
            let mut status = self.check_convergence(false);
            // Poor progress (Clarabel's rules): residuals growing near or past convergence.
            let info = self.stats;
            if status == Status::Unsolved
                && iter > 1
                && (info.res_dual > prev_res.1 || info.res_primal > prev_res.0)
            {
                if info.ktratio < 100.0 * f64::EPSILON
                    && (prev_res.2 < st.tol_gap_abs || prev_res.3 < st.tol_gap_rel)
                {
                    status = Status::InsufficientProgress;
                }
                if info.ktratio < 1.0
                    && ((info.res_dual > 100.0 * st.tol_feas && info.res_dual > 100.0 * prev_res.1)
                        || (info.res_primal > 100.0 * st.tol_feas
                            && info.res_primal > 100.0 * prev_res.0))
                {
                    status = Status::InsufficientProgress;
                }
            }
            if status == Status::Unsolved {
                if iter == st.max_iter {
                    status = Status::MaxIterations;
                } else if st.time_limit_s.is_finite()
                    && start.elapsed().as_secs_f64() > st.time_limit_s
                {
                    status = Status::TimeLimit;
                }
            }
            if status == Status::InsufficientProgress {
                // Fall back to the previous iterate, which was better; retry with refinement.
                self.it.copy_from(&self.prev);
                self.update_residuals(v);
                self.update_info();
                if self.switch_refinement_on() {
                    prev_res = (f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY);
                    continue;
                }
            }
            if status != Status::Unsolved {
                return status;
            }
            prev_res = (info.res_primal, info.res_dual, info.gap_abs, info.gap_rel);
            iter += 1;
            self.iterations = iter;
            match self.iterate(v, mu, iter) {
                Ok(()) => {}
                Err(Status::NumericalError) if self.switch_refinement_on() => {
                    // The step was not taken: the iterate is unchanged; retry refined.
                    prev_res = (f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY);
                }
                Err(Status::InsufficientProgress) if self.switch_refinement_on() => {
                    prev_res = (f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY);
                }
                Err(e) => return e,
            }
        }
    }

    fn refine_steps(&self) -> u32 {
        if self.refine {
            self.settings.refine_max_iter
        } else {
            0
        }
    }

    /// Turns iterative refinement on for the rest of this solve; false if it already was.
    fn switch_refinement_on(&mut self) -> bool {
        if self.refine || self.settings.refine_max_iter == 0 {
            return false;
        }
        self.refine = true;
        self.stats.refined = true;
        true
    }

    /// One predictor-corrector iteration from the current iterate (residuals up to date).
    /// On error the iterate is unchanged. A failed factorisation (non-finite pivot) is
    /// `FactorError`: refinement cannot help it.
    fn iterate(&mut self, v: &QpValues, mu: f64, iter: u32) -> Result<(), Status> {
        let s = self.structure;
        let (n_eq, m) = (s.n_eq, s.m);
        let st = self.settings;
        let r = self.refine_steps();
        {
            let (z, sl) = (&self.it.z[..m], &self.it.s[..m]);
            let (zinv, h) = (&mut self.zinv[..m], &mut self.h[..m]);
            for i in n_eq..m {
                let zi = 1.0 / z[i];
                zinv[i] = zi;
                h[i] = sl[i] * zi;
            }
        }
        self.kkt.set_diagonal(&self.p_diag, &self.h, st.static_reg);
        if !self.factor() {
            return Err(Status::FactorError);
        }
        // Affine (predictor) right-hand side: rx, rz, s.z.
        self.reduced_rhs(1.0, |s, z, _, _| s * z);
        // The constant system K [x2; z2] = [-q; b] and the affine one, in one pass over the
        // factor when unrefined.
        let solved = if r == 0 {
            self.kkt.solve2_unrefined(
                &self.neg_q,
                &v.b,
                &self.res.rx,
                &self.wz,
                &mut self.x2,
                &mut self.z2,
                &mut self.x1,
                &mut self.z1,
            )
        } else {
            self.kkt
                .solve(&st, r, &self.neg_q, &v.b, &mut self.x2, &mut self.z2)
                && self
                    .kkt
                    .solve(&st, r, &self.res.rx, &self.wz, &mut self.x1, &mut self.z1)
        };
        if !solved {
            return Err(Status::NumericalError);
        }
        let tau_den = self.tau_denominator(v);
        let rhs_tau = self.res.rtau;
        let rhs_kappa = self.it.tau * self.it.kappa;
        let Some(alpha_aff) = self.direction_finish(v, rhs_tau, rhs_kappa, tau_den) else {
            return Err(Status::NumericalError);
        };
        let sigma = (1.0 - alpha_aff).powi(3);
        // Reduced Mehrotra correction in the first iteration (badly centred start).
        let mcorr = if iter > 1 { 1.0 } else { alpha_aff };

        // Combined (corrector) direction: (1 - sigma) (rx, rz), s.z + ds.dz - sigma mu.
        let sm = sigma * mu;
        for (r, &x) in self.rhs_x.iter_mut().zip(&self.res.rx) {
            *r = (1.0 - sigma) * x;
        }
        self.reduced_rhs(1.0 - sigma, |s, z, ds, dz| s * z + mcorr * ds * dz - sm);
        let rhs_tau = (1.0 - sigma) * self.res.rtau;
        let rhs_kappa = -sm + mcorr * self.step.tau * self.step.kappa + self.it.tau * self.it.kappa;
        if !self
            .kkt
            .solve(&st, r, &self.rhs_x, &self.wz, &mut self.x1, &mut self.z1)
        {
            return Err(Status::NumericalError);
        }
        let Some(alpha) = self.direction_finish(v, rhs_tau, rhs_kappa, tau_den) else {
            return Err(Status::NumericalError);
        };
        let alpha = st.max_step_fraction * alpha;
        if alpha < st.min_terminate_step_length {
            // No usable step: keep the current iterate.
            return Err(Status::InsufficientProgress);
        }
        // The new iterate goes into `prev`'s buffers, then the two swap: `prev` keeps the
        // current iterate without a copy.
        let (it, d, new) = (&self.it, &self.step, &mut self.prev);
        for ((a, &x), &b) in new.x.iter_mut().zip(&it.x).zip(&d.x) {
            *a = x + alpha * b;
        }
        for ((a, &x), &b) in new.s.iter_mut().zip(&it.s).zip(&d.s) {
            *a = x + alpha * b;
        }
        for ((a, &x), &b) in new.z.iter_mut().zip(&it.z).zip(&d.z) {
            *a = x + alpha * b;
        }
        new.tau = it.tau + alpha * d.tau;
        new.kappa = it.kappa + alpha * d.kappa;
        std::mem::swap(&mut self.it, &mut self.prev);
        Ok(())
    }

    /// Ruiz equilibration of `[[P, A'], [A, 0]]` with cost scaling (Clarabel's scheme):
    /// `scaled = (c D P D, c D q, E A D, E b)`, `passes` passes. From scratch (`D = E = I`,
    /// `c = 1`) unless `from_previous`, which starts from the scaling of the previous solve (a
    /// warm solve: consecutive QPs of a sequence differ little, so the previous scaling is
    /// nearly the fixed point for this data, and a pass or two keep it adapted).
    fn equilibrate(&mut self, v: &QpValues, passes: u32, from_previous: bool) {
        let s = self.structure;
        let st = self.settings;
        let (lo, hi) = (st.equilibrate_min_scaling, st.equilibrate_max_scaling);
        // Split borrows: the loops below keep every slice in registers.
        let Self {
            scaled: sv,
            d,
            e,
            dinv: dw,
            einv: ew,
            c,
            ..
        } = self;
        let (pc, pr, ac, ar) = (s.p_colptr, s.p_rowval, s.a_colptr, s.a_rowval);
        if from_previous {
            let cs = *c;
            for col in 0..s.n {
                let dc = d[col];
                for k in pc[col]..pc[col + 1] {
                    sv.p[k] = v.p[k] * (cs * d[pr[k]] * dc);
                }
                for k in ac[col]..ac[col + 1] {
                    sv.a[k] = v.a[k] * (e[ar[k]] * dc);
                }
                sv.q[col] = v.q[col] * (cs * dc);
            }
            for ((b, &vb), &ei) in sv.b.iter_mut().zip(&v.b).zip(e.iter()) {
                *b = vb * ei;
            }
        } else {
            sv.p.copy_from_slice(&v.p);
            sv.q.copy_from_slice(&v.q);
            sv.a.copy_from_slice(&v.a);
            sv.b.copy_from_slice(&v.b);
            d.fill(1.0);
            e.fill(1.0);
            *c = 1.0;
        }
        // dinv/einv serve as the work vectors of each pass. The data are finite (checked by
        // the caller), so plain comparisons give the same maxima as `f64::max`.
        for _ in 0..passes {
            dw.fill(0.0);
            ew.fill(0.0);
            for col in 0..s.n {
                let mut mc = 0.0f64;
                let (pk, ak) = (pc[col]..pc[col + 1], ac[col]..ac[col + 1]);
                for (&r, &x) in pr[pk.clone()].iter().zip(&sv.p[pk]) {
                    let a = x.abs();
                    mc = if a > mc { a } else { mc };
                    if a > dw[r] {
                        dw[r] = a;
                    }
                }
                for (&r, &x) in ar[ak.clone()].iter().zip(&sv.a[ak]) {
                    let a = x.abs();
                    mc = if a > mc { a } else { mc };
                    if a > ew[r] {
                        ew[r] = a;
                    }
                }
                if mc > dw[col] {
                    dw[col] = mc;
                }
            }
            // Pass factor 1/sqrt(norm) (1 for empty rows/columns), with the cumulative scaling
            // kept in [lo, hi] (divides only when a bound is hit).
            let factor = |w: &mut f64, d: f64| {
                let x = if *w == 0.0 { 1.0 } else { 1.0 / w.sqrt() };
                let dn = d * x;
                *w = if dn < lo {
                    lo / d
                } else if dn > hi {
                    hi / d
                } else {
                    x
                };
            };
            for (w, &di) in dw.iter_mut().zip(d.iter()) {
                factor(w, di);
            }
            for (w, &ei) in ew.iter_mut().zip(e.iter()) {
                factor(w, ei);
            }
            // Scale, and the cost scaling's mean column norm of the scaled P on the way.
            let mut mean = 0.0;
            for col in 0..s.n {
                let dc = dw[col];
                let mut mcol = 0.0f64;
                for k in pc[col]..pc[col + 1] {
                    let x = sv.p[k] * (dw[pr[k]] * dc);
                    sv.p[k] = x;
                    let a = x.abs();
                    mcol = if a > mcol { a } else { mcol };
                }
                mean += mcol;
                for k in ac[col]..ac[col + 1] {
                    sv.a[k] *= ew[ar[k]] * dc;
                }
                sv.q[col] *= dc;
                d[col] *= dc;
            }
            for ((b, ei), &w) in sv.b.iter_mut().zip(e.iter_mut()).zip(ew.iter()) {
                *b *= w;
                *ei *= w;
            }
            // Cost scaling: the larger of |q|_inf and the mean column norm of P to one.
            mean /= s.n.max(1) as f64;
            let nq = inf_norm(&sv.q);
            if mean != 0.0 && nq != 0.0 {
                let ct = (1.0 / nq.max(mean)).clamp(lo / *c, hi / *c);
                sv.p.iter_mut().for_each(|x| *x *= ct);
                sv.q.iter_mut().for_each(|x| *x *= ct);
                *c *= ct;
            }
        }
        for (i, &di) in dw.iter_mut().zip(d.iter()) {
            *i = 1.0 / di;
        }
        for (i, &ei) in ew.iter_mut().zip(e.iter()) {
            *i = 1.0 / ei;
        }
    }

    fn factor(&mut self) -> bool {
        let ok = self.kkt.factor(&self.settings);
        self.stats.factorizations += 1;
        self.stats.dynamic_regularizations += self.kkt.ldl.dynamic_regularizations as u32;
        ok
    }

    /// Residuals, the products they are built from, and the norms of `update_info`.
    fn update_residuals(&mut self, v: &QpValues) {
        let s = self.structure;
        let Self {
            it,
            res: r,
            d,
            dinv,
            e,
            einv,
            ..
        } = self;
        sym_mul(s, &v.p, &it.x, &mut r.px);
        r.rz_inf.copy_from_slice(&it.s);
        let tau = it.tau;
        let (n, m, n_eq) = (s.n, s.m, s.n_eq);
        // Slices of exactly n (m) entries: the indexing below needs no bounds checks.
        let (x, q, px, d, dinv) = (&it.x[..n], &v.q[..n], &r.px[..n], &d[..n], &dinv[..n]);
        let (rx_inf, rxv) = (&mut r.rx_inf[..n], &mut r.rx[..n]);
        let (z, sv, b, e, einv) = (&it.z[..m], &it.s[..m], &v.b[..m], &e[..m], &einv[..m]);
        let (rz_inf, rzv) = (&mut r.rz_inf[..m], &mut r.rz[..m]);
        for c in 0..n {
            let xc = x[c];
            let mut acc = 0.0;
            let col = s.a_colptr[c]..s.a_colptr[c + 1];
            for (&row, &a) in s.a_rowval[col.clone()].iter().zip(&v.a[col]) {
                rz_inf[row] += a * xc;
                acc += a * z[row];
            }
            rx_inf[c] = -acc;
            rxv[c] = -px[c] - tau * q[c] + rx_inf[c];
        }
        for i in 0..m {
            rzv[i] = rz_inf[i] - tau * b[i];
        }
        // Dot products and norms in lane-parallel passes (see `scaled_norm`).
        r.dot_qx = dot(q, x);
        r.dot_xpx = dot(x, px);
        r.dot_bz = dot(b, z);
        r.dot_sz = dot(&sv[n_eq..], &z[n_eq..]);
        (r.norm_x, r.norm_z, r.norm_s, r.norm_rx, r.norm_rz) = (
            scaled_norm(x, d),
            scaled_norm(z, e),
            scaled_norm(sv, einv),
            scaled_norm(rxv, dinv),
            scaled_norm(rzv, einv),
        );
        r.rtau = r.dot_qx + r.dot_bz + it.kappa + r.dot_xpx / it.tau;
        self.stats.refine_steps = self.kkt.refine_steps;
    }

    /// Costs, relative residuals and gaps of the normalised iterate (Clarabel's definitions,
    /// on the unscaled data, infinity norms).
    fn update_info(&mut self) {
        let (it, r, info) = (&self.it, &self.res, &mut self.stats);
        let tinv = 1.0 / it.tau;
        let cinv = 1.0 / self.c;
        let xpx_half = 0.5 * r.dot_xpx * tinv * tinv;
        info.cost_primal = (r.dot_qx * tinv + xpx_half) * cinv;
        info.cost_dual = (-r.dot_bz * tinv - xpx_half) * cinv;
        let (normx, normz, norms) = (r.norm_x, r.norm_z * cinv, r.norm_s);
        info.res_primal = r.norm_rz * tinv / (1.0f64).max(self.normb + (normx + norms) * tinv);
        info.res_dual = r.norm_rx * tinv * cinv / (1.0f64).max(self.normq + (normx + normz) * tinv);
        info.gap_abs = (info.cost_primal - info.cost_dual).abs();
        info.gap_rel =
            info.gap_abs / (1.0f64).max(info.cost_primal.abs().min(info.cost_dual.abs()));
        info.ktratio = it.kappa * tinv;
    }

    /// Optimality or infeasibility at full (`reduced = false`) or reduced tolerances.
    fn check_convergence(&self, reduced: bool) -> Status {
        let st = &self.settings;
        let (gap_abs, gap_rel, feas, inf_abs, inf_rel, ktr) = if reduced {
            (
                st.reduced_tol_gap_abs,
                st.reduced_tol_gap_rel,
                st.reduced_tol_feas,
                st.reduced_tol_infeas_abs,
                st.reduced_tol_infeas_rel,
                st.reduced_tol_ktratio,
            )
        } else {
            (
                st.tol_gap_abs,
                st.tol_gap_rel,
                st.tol_feas,
                st.tol_infeas_abs,
                st.tol_infeas_rel,
                st.tol_ktratio,
            )
        };
        let (info, r, it) = (&self.stats, &self.res, &self.it);
        if info.ktratio <= 1.0
            && (info.gap_abs < gap_abs || info.gap_rel < gap_rel)
            && info.res_primal < feas
            && info.res_dual < feas
        {
            return Status::Solved;
        }
        if info.ktratio > 1000.0 / ktr {
            // Certificates in the original scaling (Clarabel's measures).
            let cinv = 1.0 / self.c;
            let (normx, normz, norms) = (
                scaled_norm(&it.x, &self.d),
                scaled_norm(&it.z, &self.e) * cinv,
                scaled_norm(&it.s, &self.einv),
            );
            let res_primal_inf = scaled_norm(&r.rx_inf, &self.dinv) * cinv / normz.max(1.0);
            if r.dot_bz < -inf_abs && res_primal_inf < -inf_rel * r.dot_bz {
                return Status::PrimalInfeasible;
            }
            let res_dual_inf = (scaled_norm(&r.px, &self.dinv) * cinv / normx.max(1.0))
                .max(scaled_norm(&r.rz_inf, &self.einv) / (normx + norms).max(1.0));
            if r.dot_qx < -inf_abs && res_dual_inf < -inf_rel * r.dot_qx {
                return Status::DualInfeasible;
            }
        }
        Status::Unsolved
    }

    /// `kappa/tau - q'x2 - b'z2 + (xi - x2)'P(xi - x2) - x2'P x2`, `xi = x / tau`: the pivot of
    /// the embedding's tau equation (Clarabel's form), the same for both directions.
    fn tau_denominator(&mut self, v: &QpValues) -> f64 {
        let s = self.structure;
        let tinv = 1.0 / self.it.tau;
        // P x2 once; P (xi - x2) = (P x) / tau - P x2 from the residuals' P x.
        sym_mul(s, &v.p, &self.x2, &mut self.px2);
        let (mut q1, mut q2) = (0.0, 0.0);
        for (((&x, &x2), &px), &px2) in self
            .it
            .x
            .iter()
            .zip(&self.x2)
            .zip(&self.res.px)
            .zip(&self.px2)
        {
            q1 += (x * tinv - x2) * (px * tinv - px2);
            q2 += x2 * px2;
        }
        self.it.kappa * tinv - dot(&v.q, &self.x2) - dot(&v.b, &self.z2) + q1 - q2
    }

    /// The reduced right-hand side of a step (Clarabel's reduced solve) with `rhs_z = w rz`
    /// and `rhs_s[i] = rhs_s(s_i, z_i, ds_i, dz_i)` on inequality rows (`ds, dz`: the current
    /// `step`): `ds_const = rhs_s / z`, `wz = ds_const - rhs_z`; the system is
    /// `K [x1; z1] = [rhs_x; wz]`.
    fn reduced_rhs(&mut self, w: f64, rhs_s: impl Fn(f64, f64, f64, f64) -> f64) {
        let (n_eq, m) = (self.structure.n_eq, self.structure.m);
        let (sl, z, zinv, rz) = (
            &self.it.s[..m],
            &self.it.z[..m],
            &self.zinv[..m],
            &self.res.rz[..m],
        );
        let (ds, dz) = (&self.step.s[..m], &self.step.z[..m]);
        let (dc, wz) = (&mut self.ds_const[..m], &mut self.wz[..m]);
        for i in 0..n_eq {
            dc[i] = 0.0;
            wz[i] = -(w * rz[i]);
        }
        for i in n_eq..m {
            let c = rhs_s(sl[i], z[i], ds[i], dz[i]) * zinv[i];
            dc[i] = c;
            wz[i] = c - w * rz[i];
        }
    }

    /// The step `step` from the solution `(x1, z1)` of the reduced system and `(x2, z2)`,
    /// and its length: the largest in (0, 1] keeping `s, z` (inequality rows), `tau` and
    /// `kappa` non-negative (computed with the step's rows). `None` when the step is not
    /// finite.
    fn direction_finish(
        &mut self,
        v: &QpValues,
        rhs_tau: f64,
        rhs_kappa: f64,
        tau_den: f64,
    ) -> Option<f64> {
        let s = self.structure;
        let n_eq = s.n_eq;
        let (it, r) = (&self.it, &self.res);
        let tinv = 1.0 / it.tau;
        // 2 xi'P x1 = 2 (P x)'x1 / tau.
        let (qx1, pxx1) = (dot(&v.q, &self.x1), dot(&r.px, &self.x1));
        let tau_num = rhs_tau - rhs_kappa * tinv + qx1 + dot(&v.b, &self.z1) + 2.0 * tinv * pxx1;
        let dtau = tau_num / tau_den;
        if !dtau.is_finite() {
            return None;
        }
        let d = &mut self.step;
        d.tau = dtau;
        d.kappa = -(rhs_kappa + it.kappa * dtau) * tinv;
        for ((dx, &x1), &x2) in d.x.iter_mut().zip(&self.x1).zip(&self.x2) {
            *dx = x1 + dtau * x2;
        }
        let mut a: f64 = 1.0;
        if d.tau < 0.0 {
            a = a.min(-it.tau / d.tau);
        }
        if d.kappa < 0.0 {
            a = a.min(-it.kappa / d.kappa);
        }
        let m = s.m;
        let (z1, z2, h, dc) = (
            &self.z1[..m],
            &self.z2[..m],
            &self.h[..m],
            &self.ds_const[..m],
        );
        let (dz, ds, z, sl) = (&mut d.z[..m], &mut d.s[..m], &it.z[..m], &it.s[..m]);
        for i in 0..n_eq {
            dz[i] = z1[i] + dtau * z2[i];
            ds[i] = 0.0;
        }
        for i in n_eq..m {
            let dzi = z1[i] + dtau * z2[i];
            let dsi = -(h[i] * dzi + dc[i]);
            dz[i] = dzi;
            ds[i] = dsi;
            // Divide only where the component limits the current step.
            if z[i] + a * dzi < 0.0 {
                a = -z[i] / dzi;
            }
            if sl[i] + a * dsi < 0.0 {
                a = -sl[i] / dsi;
            }
        }
        Some(a)
    }
}

impl QpSolver for IpmSolver {
    fn structure(&self) -> &'static QpStructure {
        self.structure
    }
    fn solve(&mut self, values: &QpValues) -> Result<SolveInfo, SolveError> {
        IpmSolver::solve(self, values)
    }
    fn x(&self) -> &[f64] {
        &self.x_out
    }
    fn z(&self) -> &[f64] {
        &self.z_out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shift_to_interior_follows_clarabel() {
        // Negative entries: shift by -min, then by the target max(1, 0.1 sum(pos) / len).
        let mut v = [-2.0, 1.0, 3.0];
        shift_to_interior(&mut v);
        assert_eq!(v, [1.0, 4.0, 6.0]);
        // Positive but below the target: lifted to it.
        let mut v = [0.5, 100.0];
        shift_to_interior(&mut v);
        let target = 0.1 * 100.5 / 2.0;
        assert!((v[0] - target).abs() < 1e-12);
        // Well inside: unchanged; empty: nothing to do.
        let mut v = [10.0, 20.0];
        shift_to_interior(&mut v);
        assert_eq!(v, [10.0, 20.0]);
        shift_to_interior(&mut []);
    }

    #[test]
    fn fingerprint_sees_every_part_of_the_pattern() {
        let base = pattern_fingerprint(2, 1, 0, &[0, 1, 2], &[0, 1], &[0, 1, 1], &[0]);
        assert_eq!(
            base,
            pattern_fingerprint(2, 1, 0, &[0, 1, 2], &[0, 1], &[0, 1, 1], &[0])
        );
        for other in [
            pattern_fingerprint(2, 1, 1, &[0, 1, 2], &[0, 1], &[0, 1, 1], &[0]),
            pattern_fingerprint(2, 1, 0, &[0, 1, 2], &[0, 0], &[0, 1, 1], &[0]),
            pattern_fingerprint(2, 1, 0, &[0, 1, 2], &[0, 1], &[0, 0, 1], &[0]),
            // The same numbers split differently between the arrays.
            pattern_fingerprint(2, 1, 0, &[0, 1, 2, 0], &[1], &[0, 1, 1], &[0]),
        ] {
            assert_ne!(base, other);
        }
    }

    #[test]
    fn limits_map_onto_settings() {
        let st: IpmSettings = Limits {
            max_iter: 7,
            time_limit_s: 0.5,
            tol: 1e-6,
        }
        .into();
        assert_eq!((st.max_iter, st.time_limit_s), (7, 0.5));
        assert_eq!(
            (st.tol_gap_abs, st.tol_gap_rel, st.tol_feas),
            (1e-6, 1e-6, 1e-6)
        );
        assert!(!st.refine_always && st.refine_max_iter > 0);
    }
}
