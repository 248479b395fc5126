//! A primal-dual active-set QP solver over the interior-point solver's generation-time KKT
//! tables, with that interior-point solver as its fallback.
//!
//! Problem: as [`crate::ipm`], `min 0.5 x'Px + q'x  s.t.  A x + s = b`, `s = 0` on the first
//! `n_eq` rows and `s >= 0` on the others.
//!
//! # Method
//! For a working set `W` (every equality row and the inequality rows guessed active), the
//! equality-constrained QP `min 0.5 x'Px + q'x  s.t.  A_W x = b_W` is one solve with the fixed
//! pattern of the generated KKT tables: `[[P + reg I, A_W'], [A_W, -reg I]]`. A row outside `W`
//! keeps its place in the pattern with its entries of `A` set to zero and `-1` on the diagonal,
//! so it decouples and its multiplier is exactly zero; no symbolic work is redone. Iterative
//! refinement against the unregularised matrix removes the `reg` perturbation.
//!
//! The working set is then updated as in the primal-dual active-set method (Hintermüller, Ito
//! and Kunisch, SIAM J. Optim. 13(3), 2002): rows of `W` with a negative multiplier leave, rows
//! outside `W` that the solution violates enter, all at once for the first
//! [`ActiveSetSettings::batch_iter`] iterations and then one (the most violated) per iteration,
//! because batch adds far from the solution oscillate. When nothing changes the point
//! satisfies the KKT conditions up to the KKT solve's accuracy; it is accepted only after
//! Clarabel's termination criteria hold on the original data (relative primal and dual
//! residuals and the gap, the tolerances of [`IpmSettings`]).
//!
//! The method needs no step lengths and converges in a few iterations when the working set is
//! nearly right, which is the case between consecutive MPC QPs of a closed loop: most warm
//! solves are a single factorisation. It can cycle on problems far from that, and it cannot
//! certify infeasibility. So a solve that has not passed the check after
//! [`ActiveSetSettings::max_iter`] factorisations (or whose factorisation fails) is handed to
//! the interior-point solver, which returns the outcome, infeasibility included, and whose
//! solution (rows with `z > s`) seeds the next working set. The active set changes the cost of
//! a solve, never its outcome class.
//!
//! # Start
//! Warm (the default of the runtime): the working set of the last usable solve, moved one node
//! forward after [`ActiveSetSolver::shift_horizon`]; a warm fallback starts the IPM from the
//! last usable solution. Cold: the equality rows alone (on the STAND MPC's recorded sequence
//! 1.2 % of the QPs end in the fallback; warm, 1 of 3200).
//!
//! The solve allocates nothing: every buffer is sized in [`ActiveSetSolver::with_settings`].

// Index loops run over the KKT permutation (`iperm[i]`, `iperm[n + r]`) beside several arrays.
#![allow(clippy::needless_range_loop)]

use crate::ipm::{IpmSettings, IpmSolver, KktTables, check_values, dot, inf_norm, inf_norm_finite};
use crate::ldl::Ldl;
use crate::qp::{QpStructure, QpValues};
use crate::solver::{Limits, QpSolver, SolveError, SolveInfo, SolveStatus};
use std::time::Instant;

/// Extra refinement steps for a converged point that fails the termination check, before
/// the fallback.
const POLISH_STEPS: u32 = 2;

/// Settings of the active-set phase; the fallback has its own [`IpmSettings`].
#[derive(Debug, Clone, Copy)]
pub struct ActiveSetSettings {
    /// Factorisations (working sets tried) before the interior-point fallback.
    pub max_iter: u32,
    /// Iterations that add every violated row at once; later ones add only the most violated
    /// row (drops stay all at once). Batch adds far from the solution build working sets that
    /// are inconsistent or dependent (on the STAND MPC: CoP box, its slack bound and
    /// reachability on one input node), whose multipliers are ~1e10 (residual / `reg`), and
    /// the iteration then swaps 30-50 rows per step without converging; one add per step does
    /// not (cold STAND QPs: 47 % fallbacks with batches only, 1.2 % with 2 batch iterations).
    pub batch_iter: u32,
    /// [`Self::batch_iter`] for a solve started from the previous working set, which is
    /// nearly right: one batch takes in what the new QP changed, a second one then mostly
    /// swaps rows that the first got right (STAND MPC, recorded warm sequence: a solve of 35
    /// factorisations with 2, at most 13 with 1; the step MPCs' counts unchanged).
    pub warm_batch_iter: u32,
    /// Start from the last usable solve's working set.
    pub warm_start: bool,
    /// Static regularisation of the KKT diagonal, relative to `max(1, max |P_ii|)`. Small,
    /// because refinement converges at about `reg |K^-1|` per step: on the MPC QPs (`P_ii` up to
    /// 5000) 1e-11 left 4 steps at a 0.07 ratio and residuals of 1e-8; 1e-15 needs 0-2.
    pub reg: f64,
    /// Refinement steps per KKT solve, and their stop rule, per block of the residual:
    /// stationarity `<= abstol + reltol max(1, |q|)`, constraints `<= abstol + reltol max(1, |b|)`.
    pub refine_max_iter: u32,
    pub refine_reltol: f64,
    pub refine_abstol: f64,
    /// A multiplier below `-tol_active max(1, |q|)` makes a row leave the working set; a slack
    /// below `-tol_active max(1, |b|)` makes it enter. Smaller violations are rounded to zero
    /// in the returned point (and must still pass the termination check).
    pub tol_active: f64,
    /// Termination criteria (Clarabel's, on the original data).
    pub tol_feas: f64,
    pub tol_gap_abs: f64,
    pub tol_gap_rel: f64,
    /// Wall-time budget of a whole solve, fallback included.
    pub time_limit_s: f64,
}

impl Default for ActiveSetSettings {
    fn default() -> Self {
        let ipm = IpmSettings::default();
        Self {
            max_iter: 40,
            batch_iter: 2,
            warm_batch_iter: 1,
            warm_start: false,
            reg: 1e-15,
            refine_max_iter: 4,
            refine_reltol: 1e-12,
            refine_abstol: 1e-12,
            tol_active: 1e-11,
            tol_feas: ipm.tol_feas,
            tol_gap_abs: ipm.tol_gap_abs,
            tol_gap_rel: ipm.tol_gap_rel,
            time_limit_s: ipm.time_limit_s,
        }
    }
}

/// How the last solve ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ActiveSetPath {
    /// No solve yet.
    #[default]
    None,
    /// Solved by the active-set iteration.
    ActiveSet,
    /// Handed to the interior-point solver.
    Fallback,
}

/// Why the last solve went to the interior-point fallback.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum FallbackReason {
    /// It did not (or no solve yet).
    #[default]
    None,
    /// [`ActiveSetSettings::max_iter`] working sets tried without convergence.
    IterationLimit,
    /// The time budget ran out during the active-set iteration.
    TimeLimit,
    /// A factorisation failed or a working-set solution was not finite.
    Factorization,
    /// The working set stopped changing but the point failed the termination check.
    Check,
}

/// Details of the last solve beyond [`SolveInfo`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ActiveSetStats {
    pub path: ActiveSetPath,
    /// Working sets tried (one factorisation each, except a first one whose factor the last
    /// solve left: [`Self::factor_reused`]).
    pub factorizations: u32,
    /// The solve's first working set and matrix values were those of the last factorisation
    /// (bitwise), so its factor was used again.
    pub factor_reused: bool,
    pub refine_steps: u32,
    /// Rows that entered or left the working set.
    pub changes: u32,
    /// Whether the iteration started from the previous working set.
    pub warm_started: bool,
    /// Iterations of the interior-point fallback (0 without one).
    pub fallback_iterations: u32,
    /// Size of the final working set (equality rows included).
    pub active_rows: u32,
    /// Why the solve fell back ([`FallbackReason::None`] when it did not).
    pub fallback_reason: FallbackReason,
}

/// The active-set solver of one structure, with its interior-point fallback.
#[derive(Debug)]
pub struct ActiveSetSolver {
    structure: &'static QpStructure,
    tables: &'static KktTables,
    settings: ActiveSetSettings,
    ipm: IpmSolver,
    /// The factor, which holds this solve's off-diagonal KKT values: `P`'s, and `A`'s with the
    /// rows outside the working set zeroed (written by [`Self::load`], rows re-masked one by
    /// one as they enter or leave the set).
    ldl: Ldl,
    /// Off-diagonal KKT entry (`k_row/k_col` order) of each stored entry of `A`, and of `P`
    /// (`usize::MAX` for `P`'s diagonal).
    a_off: Vec<usize>,
    p_off: Vec<usize>,
    /// `P`'s off-diagonal entries as `(entry, row, column)`: `P x` is `p_diag .* x` plus these
    /// (most MPC costs are diagonal).
    p_upper: Vec<[usize; 3]>,
    /// The entries of `A` by row: `row_ent[row_ptr[r]..row_ptr[r + 1]]`, and each entry's
    /// column.
    row_ptr: Vec<usize>,
    row_ent: Vec<usize>,
    ent_col: Vec<usize>,
    /// Rows that entered or left the working set in the last update.
    changed_rows: Vec<usize>,
    /// Per variable in no equality row, the inequality rows that bound it alone (one entry),
    /// at most two.
    bound_rows: Vec<[usize; 2]>,
    /// The factor is that of the current off-diagonal values with the diagonal of
    /// `factored_p_diag` and the working set `factored_for` (cleared by any change of an
    /// off-diagonal value and by a failed factorisation).
    factor_valid: bool,
    factored_for: Vec<bool>,
    factored_p_diag: Vec<f64>,
    factored_reg: f64,
    /// The working set the factor's dead columns (the rows outside it) were last declared
    /// for ([`Ldl::set_dead_columns`]), if any, and those columns (permuted order).
    dead_for: Vec<bool>,
    dead_valid: bool,
    dead_cols: Vec<bool>,
    p_diag: Vec<f64>,
    diag: Vec<f64>,
    /// Infinity norms of the two blocks of `res` (stationarity, working-set rows).
    res_norms: (f64, f64),
    sol: Vec<f64>,
    res: Vec<f64>,
    /// The two blocks of `res` in the natural order (stationarity, rows), for their norms.
    rx: Vec<f64>,
    rz: Vec<f64>,
    px: Vec<f64>,
    ax: Vec<f64>,
    atz: Vec<f64>,
    x: Vec<f64>,
    z: Vec<f64>,
    s: Vec<f64>,
    active: Vec<bool>,
    /// Row each row takes its working-set membership from on a horizon shift (itself when it
    /// has no successor), and the scratch copy that shift reads.
    shift_src: Vec<usize>,
    shifted: Vec<bool>,
    /// `active` came from a usable solve and can seed the next one.
    warm_available: bool,
    /// The previous usable solution, kept while an iteration overwrites `x, z, s`: the
    /// fallback's warm start.
    prev_x: Vec<f64>,
    prev_z: Vec<f64>,
    prev_s: Vec<f64>,
    stats: ActiveSetStats,
}

impl From<Limits> for ActiveSetSettings {
    /// The time budget and tolerance of the Clarabel backend's limits (its iteration cap
    /// bounds the fallback: an active-set iteration is a different unit).
    fn from(l: Limits) -> Self {
        Self {
            time_limit_s: l.time_limit_s,
            tol_feas: l.tol,
            tol_gap_abs: l.tol,
            tol_gap_rel: l.tol,
            ..Self::default()
        }
    }
}

impl ActiveSetSolver {
    /// A solver with the time budget and tolerance of `limits` for both phases (the arguments
    /// of `ClarabelQp::new`, so callers can switch between the two).
    pub fn with_limits(
        structure: &'static QpStructure,
        tables: &'static KktTables,
        limits: Limits,
    ) -> Result<Self, SolveError> {
        Self::with_settings(structure, tables, limits.into(), limits.into())
    }

    /// The closed loops' solver: the time budget and tolerance of `limits`, both phases
    /// warm-started (the working set of the last solve; the fallback from its solution).
    /// Consecutive MPC or OSC QPs differ little, so most solves are one factorisation; warm
    /// starting changes the cost of a solve, never its outcome class.
    pub fn warm_started(
        structure: &'static QpStructure,
        tables: &'static KktTables,
        limits: Limits,
    ) -> Result<Self, SolveError> {
        let settings = ActiveSetSettings {
            warm_start: true,
            ..ActiveSetSettings::from(limits)
        };
        let fallback = IpmSettings {
            warm_start: true,
            ..IpmSettings::from(limits)
        };
        Self::with_settings(structure, tables, settings, fallback)
    }

    pub fn with_settings(
        structure: &'static QpStructure,
        tables: &'static KktTables,
        settings: ActiveSetSettings,
        fallback: IpmSettings,
    ) -> Result<Self, SolveError> {
        // Validates the structure and the tables.
        let ipm = IpmSolver::with_settings(structure, tables, fallback)?;
        let s = structure;
        let (n, m, nk) = (s.n, s.m, tables.n_kkt());
        let ldl = Ldl::new(&tables.ldl)
            .map_err(|reason| SolveError::BadStructure { qp: s.name, reason })?;
        let a_off: Vec<usize> = tables.a_map.iter().map(|&p| p - nk).collect();
        let mut p_off = vec![usize::MAX; s.p_nnz()];
        let mut p_upper = Vec::new();
        for c in 0..n {
            for e in s.p_colptr[c]..s.p_colptr[c + 1] {
                if s.p_rowval[e] != c {
                    p_off[e] = tables.p_map[e] - nk;
                    p_upper.push([e, s.p_rowval[e], c]);
                }
            }
        }
        let mut ent_col = vec![0usize; s.a_nnz()];
        for c in 0..n {
            ent_col[s.a_colptr[c]..s.a_colptr[c + 1]].fill(c);
        }
        let mut row_ptr = vec![0usize; m + 1];
        for &r in s.a_rowval {
            row_ptr[r + 1] += 1;
        }
        for r in 0..m {
            row_ptr[r + 1] += row_ptr[r];
        }
        let mut fill = row_ptr.clone();
        let mut row_ent = vec![0usize; s.a_nnz()];
        for (e, &r) in s.a_rowval.iter().enumerate() {
            row_ent[fill[r]] = e;
            fill[r] += 1;
        }
        // Slack-like variables only: those in no equality row (the MPCs' CoP, avoidance and
        // cross-step slacks; not the inputs, states, forces or torques, which the dynamics
        // couple and whose bounds a new row need not free: on the OSC, freeing the force
        // bounds made 22 of 200 solves of a test sequence fall back).
        let mut in_equality = vec![false; n];
        for (e, &r) in s.a_rowval.iter().enumerate() {
            if r < s.n_eq {
                in_equality[ent_col[e]] = true;
            }
        }
        let mut bound_rows = vec![[usize::MAX; 2]; n];
        for r in s.n_eq..m {
            if row_ptr[r + 1] - row_ptr[r] == 1 {
                let j = ent_col[row_ent[row_ptr[r]]];
                if in_equality[j] {
                    continue;
                }
                if let Some(slot) = bound_rows[j].iter_mut().find(|b| **b == usize::MAX) {
                    *slot = r;
                }
            }
        }
        let mut active = vec![false; m];
        active[..s.n_eq].fill(true);
        let shift_src = horizon_shift_map(s.row_names);
        Ok(Self {
            structure,
            tables,
            settings,
            ipm,
            ldl,
            a_off,
            p_off,
            p_upper,
            row_ptr,
            row_ent,
            ent_col,
            changed_rows: Vec::with_capacity(m),
            bound_rows,
            factor_valid: false,
            factored_for: vec![false; m],
            factored_p_diag: vec![0.0; n],
            factored_reg: 0.0,
            dead_for: vec![false; m],
            dead_valid: false,
            dead_cols: vec![false; nk],
            p_diag: vec![0.0; n],
            diag: vec![0.0; nk],
            res_norms: (0.0, 0.0),
            sol: vec![0.0; nk],
            res: vec![0.0; nk],
            rx: vec![0.0; n],
            rz: vec![0.0; m],
            px: vec![0.0; n],
            ax: vec![0.0; m],
            atz: vec![0.0; n],
            x: vec![0.0; n],
            z: vec![0.0; m],
            s: vec![0.0; m],
            active,
            shift_src,
            shifted: vec![false; m],
            warm_available: false,
            prev_x: vec![0.0; n],
            prev_z: vec![0.0; m],
            prev_s: vec![0.0; m],
            stats: ActiveSetStats::default(),
        })
    }

    pub fn structure(&self) -> &'static QpStructure {
        self.structure
    }

    pub fn settings(&self) -> &ActiveSetSettings {
        &self.settings
    }

    pub fn set_settings(&mut self, settings: ActiveSetSettings) {
        self.settings = settings;
    }

    /// The interior-point fallback (its settings and the details of its last solve).
    pub fn fallback(&self) -> &IpmSolver {
        &self.ipm
    }

    pub fn set_fallback_settings(&mut self, settings: IpmSettings) {
        self.ipm.set_settings(settings);
    }

    /// Primal solution (or, after an infeasible fallback, certificate) of the last solve.
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// Multipliers of `A x + s = b` of the last solve.
    pub fn z(&self) -> &[f64] {
        &self.z
    }

    /// Slacks of the last solve.
    pub fn s(&self) -> &[f64] {
        &self.s
    }

    /// Whether row `r` is in the working set the next warm solve starts from.
    pub fn is_active(&self, r: usize) -> bool {
        self.active[r]
    }

    /// Tells the solver that the next QP's horizon is the previous one's advanced by one node
    /// (an MPC whose nodes lie on a fixed time grid, when now passes a grid point): every
    /// inequality row named `…[k]` takes the working-set membership of its `…[k + 1]`
    /// counterpart (the last node keeps its own). Without it such a solve starts from a set
    /// that is wrong on almost every node, and the active-set iteration diverges.
    pub fn shift_horizon(&mut self) {
        if !self.warm_available {
            return;
        }
        let n_eq = self.structure.n_eq;
        self.shifted.copy_from_slice(&self.active);
        for r in n_eq..self.structure.m {
            self.active[r] = self.shifted[self.shift_src[r]];
        }
    }

    pub fn stats(&self) -> &ActiveSetStats {
        &self.stats
    }

    /// Spec constraints carrying the infeasibility certificate of the last solve. Allocates.
    pub fn infeasible_constraints(&self) -> Vec<&'static str> {
        self.structure.constraints_in_certificate(self.z())
    }

    /// Solves the QP with these values. Allocates nothing.
    pub fn solve(&mut self, values: &QpValues) -> Result<SolveInfo, SolveError> {
        let s = self.structure;
        check_values(s, values)?;
        let start = Instant::now();
        let warm = self.settings.warm_start && self.warm_available;
        if !warm {
            self.active[..s.n_eq].fill(true);
            self.active[s.n_eq..].fill(false);
        }
        self.stats = ActiveSetStats {
            warm_started: warm,
            ..ActiveSetStats::default()
        };
        if warm {
            self.prev_x.copy_from_slice(&self.x);
            self.prev_z.copy_from_slice(&self.z);
            self.prev_s.copy_from_slice(&self.s);
        }
        if let Some(mut info) = self.iterate(values, start) {
            info.time_s = start.elapsed().as_secs_f64();
            self.stats.path = ActiveSetPath::ActiveSet;
            self.stats.active_rows = self.active.iter().filter(|&&a| a).count() as u32;
            self.warm_available = true;
            return Ok(info);
        }
        // Fallback: the interior-point solver with what is left of the time budget, started
        // (if its settings warm-start) from the previous solution rather than its own last one,
        // which may be many solves old.
        if warm {
            self.ipm
                .set_warm_start(&self.prev_x, &self.prev_z, &self.prev_s);
        }
        let mut st = *self.ipm.settings();
        let budget = st.time_limit_s;
        st.time_limit_s = (self.settings.time_limit_s - start.elapsed().as_secs_f64()).max(0.0);
        self.ipm.set_settings(st);
        let r = self.ipm.solve(values);
        st.time_limit_s = budget;
        self.ipm.set_settings(st);
        let mut info = r?;
        self.stats.path = ActiveSetPath::Fallback;
        self.stats.fallback_iterations = info.iterations;
        self.x.copy_from_slice(self.ipm.x());
        self.z.copy_from_slice(self.ipm.z());
        self.s.copy_from_slice(self.ipm.s());
        self.warm_available = info.status.is_usable();
        if self.warm_available {
            for r in s.n_eq..s.m {
                self.active[r] = self.z[r] > self.s[r];
            }
        }
        self.stats.active_rows = self.active.iter().filter(|&&a| a).count() as u32;
        info.iterations += self.stats.factorizations;
        info.time_s = start.elapsed().as_secs_f64();
        Ok(info)
    }

    /// The active-set iteration: `Some` when it ends at a point that passes the termination
    /// check, `None` to fall back.
    fn iterate(&mut self, v: &QpValues, start: Instant) -> Option<SolveInfo> {
        let st = self.settings;
        self.load(v);
        let normq = inf_norm(&v.q);
        let normb = inf_norm(&v.b);
        let tol_z = st.tol_active * normq.max(1.0);
        let tol_s = st.tol_active * normb.max(1.0);
        let reg = st.reg * self.p_diag.iter().fold(1.0f64, |a, &d| a.max(d.abs()));
        'iteration: for _ in 0..st.max_iter {
            if start.elapsed().as_secs_f64() > st.time_limit_s {
                self.stats.fallback_reason = FallbackReason::TimeLimit;
                return None;
            }
            self.stats.factorizations += 1;
            let (scale_x, scale_z) = (normq.max(1.0), normb.max(1.0));
            if !self.solve_working_set(v, reg) {
                self.stats.fallback_reason = FallbackReason::Factorization;
                return None;
            }
            let mut changed = self.update_working_set(v, tol_z, tol_s);
            if changed == 0 {
                // Only a working set that looks final is refined: the updates of the others
                // need the signs of slacks and multipliers, not 1e-12 residuals (this saves a
                // solve and a residual per intermediate iteration). Refinement can still move
                // a borderline row, so the update runs again.
                if !self.refine(v, scale_x, scale_z, st.refine_max_iter, 0) {
                    self.stats.fallback_reason = FallbackReason::Factorization;
                    return None;
                }
                changed = self.update_working_set(v, tol_z, tol_s);
            }
            let mut polish = 0;
            loop {
                if changed > 0 {
                    self.stats.changes += changed;
                    self.apply_mask(v);
                    continue 'iteration;
                }
                // Converged: round the tolerated violations, then check on the original data.
                self.round_to_working_set(v);
                let info = self.check(v, normq, normb);
                if info.is_some() {
                    return info;
                }
                // A point can pass the refinement's residual bounds and still fail the gap
                // bound, which weighs the constraint residual by the multipliers (STAND MPC:
                // |z| 7e3, residuals 1e-12, gap 3.4e-8 against 1e-8). Such a point gets up to
                // `POLISH_STEPS` more refinement steps before the fallback.
                if polish == POLISH_STEPS {
                    self.stats.fallback_reason = FallbackReason::Check;
                    return None;
                }
                polish += 1;
                self.res_norms = self.residual(v);
                if !self.refine(v, scale_x, scale_z, 1, 1) {
                    self.stats.fallback_reason = FallbackReason::Factorization;
                    return None;
                }
                changed = self.update_working_set(v, tol_z, tol_s);
            }
        }
        self.stats.fallback_reason = FallbackReason::IterationLimit;
        None
    }

    /// Rounds the tolerated violations of a converged working set: slacks of its rows and
    /// negative multipliers to zero (`A'z` follows the rounded multipliers), the slacks of
    /// the other rows to `max(0, b - A x)` and their multipliers to zero.
    fn round_to_working_set(&mut self, v: &QpValues) {
        let (n_eq, m) = (self.structure.n_eq, self.structure.m);
        self.s[..n_eq].fill(0.0);
        for r in n_eq..m {
            if self.active[r] {
                self.s[r] = 0.0;
                let zr = self.z[r];
                if zr < 0.0 {
                    self.z[r] = 0.0;
                    for &e in &self.row_ent[self.row_ptr[r]..self.row_ptr[r + 1]] {
                        self.atz[self.ent_col[e]] -= v.a[e] * zr;
                    }
                }
            } else {
                self.s[r] = (v.b[r] - self.ax[r]).max(0.0);
                self.z[r] = 0.0;
            }
        }
    }

    /// Drops the working-set rows with a negative multiplier and adds violated rows: all of
    /// them in the first [`ActiveSetSettings::batch_iter`] iterations, then only the most
    /// violated one (smallest `b - A x`); an added row frees the one-variable bounds it
    /// pushes its variables off. Returns the number of rows that changed.
    fn update_working_set(&mut self, v: &QpValues, tol_z: f64, tol_s: f64) -> u32 {
        let (n_eq, m) = (self.structure.n_eq, self.structure.m);
        let batch_iter = if self.stats.warm_started {
            self.settings.warm_batch_iter
        } else {
            self.settings.batch_iter
        };
        let batch = self.stats.factorizations <= batch_iter;
        let (mut worst, mut worst_slack) = (m, -tol_s);
        self.changed_rows.clear();
        for r in n_eq..m {
            let slack = v.b[r] - self.ax[r];
            if self.active[r] {
                if self.z[r] < -tol_z {
                    self.active[r] = false;
                    self.changed_rows.push(r);
                }
            } else if slack < -tol_s {
                if batch {
                    self.active[r] = true;
                    self.changed_rows.push(r);
                } else if slack < worst_slack {
                    (worst, worst_slack) = (r, slack);
                }
            }
        }
        if worst < m {
            self.active[worst] = true;
            self.changed_rows.push(worst);
        }
        // A row that enters frees the bounds of its variables that it pushes off them: when a
        // soft constraint binds, its slack leaves zero (the slack costs are quadratic, so at
        // zero any pull past the constraint makes the slack positive). Without this the next
        // iteration finds the slack bound's multiplier negative and drops it then: on the
        // STAND MPC a CoP box row and its slack's `rho >= 0` took two iterations, one after
        // the other, in most multi-iteration warm solves (p95 3 -> 2 working sets, p99 4 -> 3).
        // A wrong guess (the slack is zero at the optimum) is added back by the next update.
        let added = self.changed_rows.len();
        for i in 0..added {
            let r = self.changed_rows[i];
            if !self.active[r] {
                continue;
            }
            for &e in &self.row_ent[self.row_ptr[r]..self.row_ptr[r + 1]] {
                for &b in &self.bound_rows[self.ent_col[e]] {
                    if b == usize::MAX || !self.active[b] || self.changed_rows.contains(&b) {
                        continue;
                    }
                    let eb = self.row_ent[self.row_ptr[b]];
                    if v.a[e] * v.a[eb] > 0.0 {
                        self.active[b] = false;
                        self.changed_rows.push(b);
                    }
                }
            }
        }
        self.changed_rows.len() as u32
    }

    /// Writes this solve's `P`, `A` (rows outside the working set zeroed) into the factor's
    /// off-diagonal values, and `P`'s diagonal; a changed value invalidates the factor.
    fn load(&mut self, v: &QpValues) {
        let s = self.structure;
        let mut changed = false;
        self.p_diag.fill(0.0);
        for c in 0..s.n {
            for e in s.p_colptr[c]..s.p_colptr[c + 1] {
                match self.p_off[e] {
                    usize::MAX => self.p_diag[c] += v.p[e],
                    o => changed |= self.ldl.replace_offdiagonal_entry(o, v.p[e]),
                }
            }
        }
        for (e, (&o, &a)) in self.a_off.iter().zip(&v.a).enumerate() {
            let a = if self.active[s.a_rowval[e]] { a } else { 0.0 };
            changed |= self.ldl.replace_offdiagonal_entry(o, a);
        }
        self.factor_valid &= !changed;
    }

    /// Re-applies the working set to the rows of the last update (rows that entered get their
    /// values of `A` back, rows that left are zeroed).
    fn apply_mask(&mut self, v: &QpValues) {
        self.factor_valid = false;
        for &r in &self.changed_rows {
            let keep = self.active[r];
            for &e in &self.row_ent[self.row_ptr[r]..self.row_ptr[r + 1]] {
                let a = if keep { v.a[e] } else { 0.0 };
                self.ldl.set_offdiagonal_entry(self.a_off[e], a);
            }
        }
    }

    /// Factors the working set's KKT matrix (unless the factor holds) and solves it
    /// (unrefined) into `x`, `z`; leaves `A x` in `ax`. False when the factorisation or the
    /// solution is not finite.
    fn solve_working_set(&mut self, v: &QpValues, reg: f64) -> bool {
        let s = self.structure;
        let (ip_x, ip_z) = self.tables.iperm.split_at(s.n);
        // The matrix is the last factorisation's, bitwise: its factor holds (on the STAND
        // MPC's recorded sequence about half the QPs: only the moving obstacle's rows change,
        // and they are mostly inactive).
        if self.factor_valid
            && self.factored_reg == reg
            && self.factored_for == self.active
            && self.factored_p_diag == self.p_diag
        {
            self.stats.factor_reused = true;
        } else if !self.factor(reg) {
            return false;
        }
        // Right-hand side `[-q; b_W]`, solved in place.
        let sol = &mut self.sol[..];
        for (&k, &q) in ip_x.iter().zip(&v.q) {
            sol[k] = -q;
        }
        for ((&k, &a), &b) in ip_z.iter().zip(&self.active).zip(&v.b) {
            sol[k] = if a { b } else { 0.0 };
        }
        self.ldl.solve(sol);
        for (x, &k) in self.x.iter_mut().zip(ip_x) {
            *x = sol[k];
        }
        for ((z, &k), &a) in self.z.iter_mut().zip(ip_z).zip(&self.active) {
            *z = if a { sol[k] } else { 0.0 };
        }
        // Residual of the unregularised system, each block against its own data: the
        // stationarity rows carry the cost's scale (|q| up to 1e4 on the MPCs), the constraint
        // rows that of b (O(1)); one joint bound would leave the constraint residual at 1e-8
        // relative, which the termination check rejects.
        self.res_norms = self.residual(v);
        self.res_norms.0.is_finite() && self.res_norms.1.is_finite()
    }

    /// Factors the working set's regularised KKT matrix; false when the factorisation fails.
    fn factor(&mut self, reg: f64) -> bool {
        self.factor_valid = false;
        let s = self.structure;
        let iperm = self.tables.iperm;
        let (n, m) = (s.n, s.m);
        let (ip_x, ip_z) = iperm.split_at(n);
        let diag = &mut self.diag[..];
        for (&k, &d) in ip_x.iter().zip(&self.p_diag) {
            diag[k] = d + reg;
        }
        for (&k, &a) in ip_z.iter().zip(&self.active) {
            diag[k] = if a { -reg } else { -1.0 };
        }
        // The rows outside the working set decouple (their entries of A are zero): the factor
        // can skip them, with the same result. Its restricted schedule is rebuilt (about a
        // factorisation's cost) for the first working set of a solve, which is the one the
        // following warm solves mostly keep; the later, changing sets of one solve are
        // factored whole.
        if self.dead_valid && self.dead_for == self.active {
            self.ldl.restore_dead_columns();
        } else if self.stats.factorizations == 1 {
            for r in 0..m {
                self.dead_cols[iperm[n + r]] = !self.active[r];
            }
            self.ldl.set_dead_columns(&self.dead_cols);
            self.dead_for.copy_from_slice(&self.active);
            self.dead_valid = true;
        } else {
            self.ldl.clear_dead_columns();
        }
        if self
            .ldl
            .factor_diagonal(&self.diag, 1e-13 * reg.max(1.0), reg.max(1e-8))
            .is_err()
        {
            return false;
        }
        self.factor_valid = true;
        self.factored_reg = reg;
        self.factored_for.copy_from_slice(&self.active);
        self.factored_p_diag.copy_from_slice(&self.p_diag);
        true
    }

    /// Iterative refinement of `x`, `z` against the unregularised working-set matrix, from
    /// the residual in `res` (that of the current point and working set): at most `max_steps`
    /// steps, stopping once both residual blocks are within the refinement tolerances
    /// (relative to `scale_x`, `scale_z`), and taking at least `min_steps`. Leaves `A x` of
    /// the final point in `ax`. False when the residual is not finite.
    fn refine(
        &mut self,
        v: &QpValues,
        scale_x: f64,
        scale_z: f64,
        max_steps: u32,
        min_steps: u32,
    ) -> bool {
        let iperm = self.tables.iperm;
        let n = self.structure.n;
        let st = self.settings;
        let (mut norm_x, mut norm_z) = self.res_norms;
        let mut k = 0;
        while k < max_steps
            && (k < min_steps
                || norm_x > st.refine_abstol + st.refine_reltol * scale_x
                || norm_z > st.refine_abstol + st.refine_reltol * scale_z)
        {
            self.ldl.solve(&mut self.res);
            let (ip_x, ip_z) = iperm.split_at(n);
            for (x, &k) in self.x.iter_mut().zip(ip_x) {
                *x += self.res[k];
            }
            for ((z, &k), &a) in self.z.iter_mut().zip(ip_z).zip(&self.active) {
                if a {
                    *z += self.res[k];
                }
            }
            k += 1;
            (norm_x, norm_z) = self.residual(v);
            if !(norm_x.is_finite() && norm_z.is_finite()) {
                return false;
            }
        }
        self.res_norms = (norm_x, norm_z);
        self.stats.refine_steps += k;
        true
    }

    /// `res = [-q; b_W] - K [x; z]` for the unregularised working-set matrix (permuted order); refreshes
    /// `ax` (all rows) and `px`, `atz`. Returns the infinity norms of its stationarity and
    /// constraint blocks.
    fn residual(&mut self, v: &QpValues) -> (f64, f64) {
        let s = self.structure;
        let (ip_x, ip_z) = self.tables.iperm.split_at(s.n);
        for ((px, &d), &x) in self.px.iter_mut().zip(&self.p_diag).zip(&self.x) {
            *px = d * x;
        }
        for &[e, r, c] in &self.p_upper {
            self.px[r] += v.p[e] * self.x[c];
            self.px[c] += v.p[e] * self.x[r];
        }
        // One pass over the columns of A: `A x` scattered by row, `A'z` gathered (local
        // slices, so the loop keeps its pointers in registers).
        let (ax, atz, x, z) = (
            &mut self.ax[..],
            &mut self.atz[..],
            &self.x[..],
            &self.z[..],
        );
        ax.fill(0.0);
        for ((c, &xc), out) in s.a_colptr.windows(2).zip(x).zip(atz.iter_mut()) {
            let (lo, hi) = (c[0], c[1]);
            let mut acc = 0.0;
            for (&r, &a) in s.a_rowval[lo..hi].iter().zip(&v.a[lo..hi]) {
                ax[r] += a * xc;
                acc += a * z[r];
            }
            *out = acc;
        }
        let res = &mut self.res[..];
        for ((((r, &k), &q), &px), &atz) in self
            .rx
            .iter_mut()
            .zip(ip_x)
            .zip(&v.q)
            .zip(&self.px)
            .zip(&self.atz)
        {
            *r = -q - px - atz;
            res[k] = *r;
        }
        for ((((e, &k), &a), &b), &ax) in self
            .rz
            .iter_mut()
            .zip(ip_z)
            .zip(&self.active)
            .zip(&v.b)
            .zip(&self.ax)
        {
            *e = if a { b - ax } else { 0.0 };
            res[k] = *e;
        }
        // Norms over the natural order (lane-parallel), NaN for a non-finite residual.
        (inf_norm_finite(&self.rx), inf_norm_finite(&self.rz))
    }

    /// Clarabel's termination criteria on the original data at `(x, s, z)`, from the
    /// products `P x`, `A x` and `A'z` (the rounded multipliers') left by the iteration.
    fn check(&mut self, v: &QpValues, normq: f64, normb: f64) -> Option<SolveInfo> {
        let st = self.settings;
        for (((r, &px), &atz), &q) in self.rx.iter_mut().zip(&self.px).zip(&self.atz).zip(&v.q) {
            *r = px + atz + q;
        }
        for (((r, &ax), &s), &b) in self.rz.iter_mut().zip(&self.ax).zip(&self.s).zip(&v.b) {
            *r = ax + s - b;
        }
        let (rd, rp) = (inf_norm(&self.rx), inf_norm(&self.rz));
        let (normx, normz, norms) = (inf_norm(&self.x), inf_norm(&self.z), inf_norm(&self.s));
        let xpx = dot(&self.x, &self.px);
        let qx = dot(&v.q, &self.x);
        let bz = dot(&v.b, &self.z);
        let cost_primal = 0.5 * xpx + qx;
        let cost_dual = -0.5 * xpx - bz;
        let res_primal = rp / (normb + normx + norms).max(1.0);
        let res_dual = rd / (normq + normx + normz).max(1.0);
        // The gap `x'Px + q'x + b'z` is evaluated as the identical `x'r_d + z's - z'r_p`
        // (`r_d = Px + q + A'z`, `r_p = Ax + s - b`): a sum of small terms instead of the
        // difference of two costs. With multipliers far above the cost (STAND MPC: |z| 7e3,
        // cost 1.1) the costs' rounding alone left a gap of 3.4e-8, and a point with
        // residuals of 1e-12 went to the fallback.
        let gap_abs =
            (dot(&self.x, &self.rx) + dot(&self.z, &self.s) - dot(&self.z, &self.rz)).abs();
        let gap_rel = gap_abs / cost_primal.abs().min(cost_dual.abs()).max(1.0);
        let ok = res_primal < st.tol_feas
            && res_dual < st.tol_feas
            && (gap_abs < st.tol_gap_abs || gap_rel < st.tol_gap_rel)
            && cost_primal.is_finite();
        ok.then_some(SolveInfo {
            status: SolveStatus::Solved,
            iterations: self.stats.factorizations,
            time_s: 0.0, // set by the caller
            objective: cost_primal,
            res_primal,
            res_dual,
        })
    }
}

/// For each row, the row named like it with the last `[k]` index one higher, or itself: names
/// `prefix[k]` (the generated MPC's row names end in their node index).
fn horizon_shift_map(names: &[&str]) -> Vec<usize> {
    let split = |name: &str| -> Option<(usize, usize)> {
        let body = name.strip_suffix(']')?;
        let open = body.rfind('[')?;
        Some((open, body[open + 1..].parse().ok()?))
    };
    let mut by_name = std::collections::HashMap::new();
    for (r, &name) in names.iter().enumerate() {
        by_name.insert(name, r);
    }
    names
        .iter()
        .enumerate()
        .map(|(r, &name)| {
            split(name)
                .and_then(|(open, k)| {
                    let next = format!("{}[{}]", &name[..open], k + 1);
                    by_name.get(next.as_str()).copied()
                })
                .unwrap_or(r)
        })
        .collect()
}

impl QpSolver for ActiveSetSolver {
    fn shift_horizon(&mut self) {
        ActiveSetSolver::shift_horizon(self)
    }
    fn fell_back(&self) -> bool {
        self.stats.path == ActiveSetPath::Fallback
    }
    fn structure(&self) -> &'static QpStructure {
        ActiveSetSolver::structure(self)
    }
    fn solve(&mut self, values: &QpValues) -> Result<SolveInfo, SolveError> {
        ActiveSetSolver::solve(self, values)
    }
    fn x(&self) -> &[f64] {
        ActiveSetSolver::x(self)
    }
    fn z(&self) -> &[f64] {
        ActiveSetSolver::z(self)
    }
}

#[cfg(test)]
mod tests {
    use super::horizon_shift_map;

    #[test]
    fn the_shift_map_pairs_each_node_with_its_successor() {
        let names = [
            "initial_state.px",
            "cop_box.x.lower[0]",
            "cop_box.x.lower[1]",
            "cop_box.x.lower[2]",
            "avoidance.rho_nonneg[0][1]",
            "avoidance.rho_nonneg[0][2]",
            "avoidance.rho_nonneg[1][1]",
            "odd[x]",
            "odd]",
        ];
        // Last nodes, unindexed and malformed names map to themselves; obstacle 1's node 1
        // has no node 2.
        assert_eq!(horizon_shift_map(&names), [0, 2, 3, 3, 5, 5, 6, 7, 8]);
    }
}
