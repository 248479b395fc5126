//! Side-by-side timing of the QP solvers, in one run: the generated active-set solver (the
//! runtime's default), the generated interior-point solver (its fallback) alone, Clarabel with
//! in-place data updates, and OSQP 0.6, each on the same instances, with medians, p95 and ratios
//! (other solver's median / the active-set solver's median) printed per group.
//!
//! Groups:
//! - the QP sequence of the mode-switch scenario (reduced model), one group per MPC instance;
//! - the `LIPMWALK` and `WHLIPBAL` families of `assets/qp-benchmarks` (structure built from
//!   the family's pattern, as the `qp-family` tool does).
//!
//! Each group is timed *cold* (every QP solved from scratch: OSQP without warm start; Clarabel
//! and the IPM always start cold) and as a *warm sequence* (QPs in order, each warm-started from
//! the previous solution where the method supports it: OSQP `warm_start`, the IPM's
//! `IpmSettings::warm_start`, the active set's previous working set, shifted by a node where the
//! closed loop told its solver the horizon advanced). Every pass over a sequence starts from
//! fresh solvers, so each pass sees what the closed loop sees (a cold first QP, then warm
//! ones); carrying the state over would add a jump from the sequence's last QP back to its
//! first, which made the step MPCs' worst warm solves (22-34 factorisations). Accuracy columns compare every solver's objective with
//! Clarabel's, and give the generated solution's primal residual and duality gap on the
//! original data (the 1e-6 bounds).
//!
//! `cargo bench -p cassie-tests --bench mpc_qp` (release). Not a test: timings on shared
//! machines are noisy; the numbers go into notes, never into assertions. For development,
//! `MPC_QP_ONLY=generated` times only the generated solvers (`=active` only the active set),
//! `MPC_QP_AS_MAX_ITER=k` caps the active-set iterations before the fallback
//! (`MPC_QP_AS_BATCH_ITER=k`: those that add every violated row at once; `=10` with a cap of 10
//! is the solver before one-row adds; `MPC_QP_AS_WARM_BATCH_ITER=k` the same for warm starts), and `MPC_QP_GROUPS=stand,LIPM`
//! keeps the groups whose name contains one of the comma-separated words; `MPC_QP_MARGIN=1e-3`
//! overrides the warm-start margin, `MPC_QP_WARM_EQUILIBRATE=0` the Ruiz passes of a warm solve, and `MPC_QP_MODES=warm` (or `cold`) times one mode only (for
//! profiling the generated solver under `valgrind --tool=callgrind`; `MPC_QP_PASSES=k` times
//! each MPC sequence k times over, for `perf record`).
//!
//! The generated solvers get each QP in one reused buffer, copied there before the timer
//! starts, as in the runtime, where the update kernels write the values in place right before
//! the solve (timing them from the 3200 recorded copies adds the cache misses of reading a QP
//! that was written milliseconds earlier, ~1.3 us on STAND).
//!
//! Other solvers on the same QPs: `MPC_QP_EXPORT=DIR` writes each selected MPC instance's
//! recorded sequence to `DIR/<instance>.json` ([`cassie_tests::qp_export`], OSQP-style
//! `l <= A x <= u`). `MPC_QP_PEERS=1` also writes this run's own timings and objectives
//! (`DIR/<instance>.project.json`; `DIR` defaults to `target/mpc_qp_peers`) and then runs
//! `tests/benches/peers/peers.py` in the project venv (`.deps/venv`, `cargo xtask setup`;
//! `MPC_QP_PYTHON` overrides the interpreter) on them: DAQP, ProxQP, PIQP, OSQP 1.x and
//! Clarabel from PyPI, with ratios to the active-set medians measured here. Off by default (it
//! takes minutes for all nine instances; `MPC_QP_GROUPS=STAND,...` narrows it).
//!
//! Those peers run in a second process after this one, minutes later, and this shared machine's
//! speed changes on that scale. `MPC_QP_DAQP=1` instead times DAQP (its C library, built from
//! the sdist that `cargo xtask setup` unpacks; `common/daqp.rs`) in this process, interleaved
//! with the warm active set: blocks of consecutive QPs (`MPC_QP_DAQP_BLOCK`, default 200, at
//! least 16 blocks), each solved by both, in alternating order, over `MPC_QP_PASSES` (default
//! 3) passes; it prints per-QP medians and the median and p10-p90 of the per-block ratios.
//! Only the MPC sequences, and only this comparison, run in that mode.

#[cfg(daqp)]
#[path = "common/daqp.rs"]
mod daqp;
#[path = "common/qp_metrics.rs"]
mod qp_metrics;
use cassie_codegen::kkt::dense_values;
use cassie_scenario::report::percentile_nearest_rank as percentile;
use cassie_scenario::scenario::Scenario;
use cassie_support::Limits;
use cassie_support::active_set::{ActiveSetPath, ActiveSetSettings, ActiveSetSolver};
use cassie_support::ipm::IpmSettings;
use cassie_support::{ClarabelQp, IpmSolver, KktTables, QpStructure, QpValues};
use cassie_tests::{qp_export, qp_family};
use osqp::{CscMatrix, Problem, Settings, Status};
use qp_metrics::primal_and_gap;
use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// At most this many QPs per MPC instance are timed (the sequence is subsampled evenly).
const MAX_QPS: usize = 100_000;
/// Passes over a benchmark family's 15 instances (each pass is one warm sequence).
const FAMILY_PASSES: usize = 40;

/// Timings and objectives of one solver over a group (`passes` passes over `qps`).
struct Timing {
    name: String,
    us: Vec<f64>,
    objective: Vec<f64>,
    failures: usize,
    /// Generated solver only: worst primal residual and gap on the original data.
    primal: f64,
    gap: f64,
    iterations: Vec<u32>,
    /// Generated solver, warm sequence: solves whose warm start was retried cold.
    retried: usize,
    /// Active set: factorisations per solve (fallbacks included), and the fallbacks by reason.
    factorizations: Vec<u32>,
    /// Active set: iterative-refinement steps per solve (each one KKT solve and residual),
    /// and the solves that kept the previous solve's factor.
    refine_steps: Vec<u32>,
    factor_reused: usize,
    /// Active set: the slowest wall time among the solves of each working-set count (a slow
    /// solve of one working set did the median's work: the machine, not the solver).
    max_by_working_sets: std::collections::BTreeMap<u32, f64>,
    reasons: std::collections::BTreeMap<String, usize>,
}

impl Timing {
    fn new(name: &str) -> Self {
        Self {
            name: name.to_string(),
            us: vec![],
            objective: vec![],
            failures: 0,
            primal: 0.0,
            gap: 0.0,
            iterations: vec![],
            retried: 0,
            factorizations: vec![],
            refine_steps: vec![],
            factor_reused: 0,
            max_by_working_sets: Default::default(),
            reasons: Default::default(),
        }
    }
    fn median(&self) -> f64 {
        percentile(&self.us, 50.0)
    }
}

fn time_generated(
    s: &'static QpStructure,
    tables: &'static KktTables,
    qps: &[QpValues],
    passes: usize,
    warm: bool,
) -> Timing {
    let mut settings = IpmSettings {
        warm_start: warm,
        ..IpmSettings::from(Limits::default())
    };
    if let Some(m) = std::env::var("MPC_QP_MARGIN")
        .ok()
        .and_then(|m| m.parse().ok())
    {
        settings.warm_start_margin = m;
    }
    if let Some(k) = std::env::var("MPC_QP_WARM_EQUILIBRATE")
        .ok()
        .and_then(|k| k.parse().ok())
    {
        settings.equilibrate_warm_iter = k;
    }

    let mut t = Timing::new(if warm {
        "generated IPM, warm sequence"
    } else {
        "generated IPM, cold"
    });
    let mut buf = qps[0].clone();
    for pass in 0..passes {
        let mut solver = IpmSolver::with_settings(s, tables, settings).expect("ipm setup");
        for v in qps {
            buf.clone_from(v);
            let start = Instant::now();
            let info = solver.solve(&buf).expect("ipm solve");
            t.us.push(start.elapsed().as_secs_f64() * 1e6);
            t.objective.push(info.objective);
            t.failures += usize::from(!info.status.is_usable());
            t.iterations.push(info.iterations);
            t.retried += usize::from(warm && !solver.stats().warm_started);
            if pass == 0 {
                let (p, g) = primal_and_gap(s, v, solver.x(), solver.z());
                t.primal = t.primal.max(p);
                t.gap = t.gap.max(g);
            }
        }
    }
    t
}

/// The active-set solver as the bench times it (settings from the `MPC_QP_AS_*` variables).
fn active_set_solver(
    s: &'static QpStructure,
    tables: &'static KktTables,
    warm: bool,
) -> ActiveSetSolver {
    let mut settings = ActiveSetSettings {
        warm_start: warm,
        ..ActiveSetSettings::default()
    };
    if let Some(k) = std::env::var("MPC_QP_AS_MAX_ITER")
        .ok()
        .and_then(|k| k.parse().ok())
    {
        settings.max_iter = k;
    }
    if let Some(k) = std::env::var("MPC_QP_AS_BATCH_ITER")
        .ok()
        .and_then(|k| k.parse().ok())
    {
        settings.batch_iter = k;
    }
    if let Some(k) = std::env::var("MPC_QP_AS_WARM_BATCH_ITER")
        .ok()
        .and_then(|k| k.parse().ok())
    {
        settings.warm_batch_iter = k;
    }
    let fallback = IpmSettings {
        warm_start: warm,
        ..IpmSettings::from(Limits::default())
    };
    ActiveSetSolver::with_settings(s, tables, settings, fallback).expect("active-set setup")
}

fn time_active_set(
    s: &'static QpStructure,
    tables: &'static KktTables,
    qps: &[QpValues],
    shifts: &[bool],
    passes: usize,
    warm: bool,
) -> Timing {
    let mut t = Timing::new(if warm {
        "generated active set, warm sequence"
    } else {
        "generated active set, cold"
    });
    let mut buf = qps[0].clone();
    for pass in 0..passes {
        // Each pass starts from a fresh solver, as the closed loop does: a warm start from
        // the sequence's last QP would add a jump the closed loop never makes.
        let mut solver = active_set_solver(s, tables, warm);
        for (v, &shift) in qps.iter().zip(shifts) {
            // As in the runtime, the QP arrives in one buffer just written (by the update
            // kernels there, by this copy here, untimed).
            buf.clone_from(v);
            let start = Instant::now();
            if shift {
                solver.shift_horizon();
            }
            let info = solver.solve(&buf).expect("active-set solve");
            let wall = start.elapsed().as_secs_f64() * 1e6;
            t.us.push(wall);
            let ws = solver.stats().factorizations;
            let m = t.max_by_working_sets.entry(ws).or_insert(0.0);
            *m = m.max(wall);
            t.objective.push(info.objective);
            t.failures += usize::from(!info.status.is_usable());
            t.iterations.push(info.iterations);
            let st = solver.stats();
            t.retried += usize::from(st.path == ActiveSetPath::Fallback);
            t.factorizations.push(st.factorizations);
            t.refine_steps.push(st.refine_steps);
            t.factor_reused += usize::from(st.factor_reused);
            if st.path == ActiveSetPath::Fallback {
                *t.reasons
                    .entry(format!("{:?}", st.fallback_reason))
                    .or_default() += 1;
            }
            if pass == 0 {
                let (p, g) = primal_and_gap(s, v, solver.x(), solver.z());
                t.primal = t.primal.max(p);
                t.gap = t.gap.max(g);
            }
        }
    }
    t
}

fn time_clarabel(s: &'static QpStructure, qps: &[QpValues], passes: usize) -> Timing {
    let mut solver = ClarabelQp::new(s, &qps[0], Limits::default()).expect("clarabel setup");
    let mut t = Timing::new("clarabel (in-place update)");
    for _ in 0..passes {
        for v in qps {
            let start = Instant::now();
            let info = solver.solve(v).expect("clarabel solve");
            t.us.push(start.elapsed().as_secs_f64() * 1e6);
            t.objective.push(info.objective);
            t.failures += usize::from(!info.status.is_usable());
        }
    }
    t
}

fn csc<'a>(
    nrows: usize,
    colptr: &'a [usize],
    rowval: &'a [usize],
    vals: &'a [f64],
) -> CscMatrix<'a> {
    CscMatrix {
        nrows,
        ncols: colptr.len() - 1,
        indptr: Cow::Borrowed(colptr),
        indices: Cow::Borrowed(rowval),
        data: Cow::Borrowed(vals),
    }
}

/// OSQP form `l <= A x <= u`: equality rows have l = u = b, inequality rows l = -inf, u = b.
fn bounds(s: &QpStructure, v: &QpValues) -> (Vec<f64>, Vec<f64>) {
    let l = (0..s.m)
        .map(|i| {
            if i < s.n_eq {
                v.b[i]
            } else {
                f64::NEG_INFINITY
            }
        })
        .collect();
    (l, v.b.clone())
}

/// OSQP at tolerance `eps`, `P`/`A` updated in place only when they change (the families'
/// matrices are constant, the MPC's are not), warm-started from the previous solution or not.
fn time_osqp(
    s: &'static QpStructure,
    qps: &[QpValues],
    passes: usize,
    eps: f64,
    warm: bool,
) -> Timing {
    let settings = Settings::default()
        .verbose(false)
        .eps_abs(eps)
        .eps_rel(eps)
        .polish(true)
        .warm_start(warm)
        .max_iter(20_000);
    let (l, u) = bounds(s, &qps[0]);
    let mut prob = Problem::new(
        csc(s.n, s.p_colptr, s.p_rowval, &qps[0].p),
        &qps[0].q,
        csc(s.m, s.a_colptr, s.a_rowval, &qps[0].a),
        &l,
        &u,
        &settings,
    )
    .expect("osqp setup");
    let mut t = Timing::new(&format!(
        "osqp 0.6 {}, eps {eps:.0e}",
        if warm { "warm sequence" } else { "cold" }
    ));
    let mut last = &qps[0];
    for _ in 0..passes {
        for v in qps {
            let (l, u) = bounds(s, v);
            let start = Instant::now();
            if v.p != last.p || v.a != last.a {
                prob.update_P_A(
                    csc(s.n, s.p_colptr, s.p_rowval, &v.p),
                    csc(s.m, s.a_colptr, s.a_rowval, &v.a),
                );
            }
            prob.update_lin_cost(&v.q);
            prob.update_bounds(&l, &u);
            let status = prob.solve();
            t.us.push(start.elapsed().as_secs_f64() * 1e6);
            last = v;
            match status {
                Status::Solved(sol) => t.objective.push(sol.obj_val()),
                other => {
                    t.failures += 1;
                    t.objective
                        .push(other.solution().map_or(f64::NAN, |sol| sol.obj_val()));
                }
            }
        }
    }
    t
}

fn report(group: &str, s: &QpStructure, count: usize, timings: &mut [Timing]) {
    for t in timings.iter_mut() {
        t.us.sort_by(f64::total_cmp);
        t.iterations.sort_unstable();
        t.factorizations.sort_unstable();
        t.refine_steps.sort_unstable();
    }
    // Ratios and objective differences are against the first row of each mode (the generated
    // solver) and against Clarabel respectively.
    let clarabel = timings.iter().position(|t| t.name.starts_with("clarabel"));
    println!(
        "\n{group}: n = {}, m = {}, {count} QPs x {} timed solves each",
        s.n,
        s.m,
        timings[0].us.len() / count.max(1)
    );
    println!(
        "  {:<34} {:>9} {:>9} {:>9} {:>9} {:>5} {:>5} {:>9} {:>12}",
        "solver", "median us", "p95 us", "p99 us", "max us", "iter", "fail", "ratio", "max|df|/|f|"
    );
    let reference = timings[0].median();
    for t in timings.iter() {
        let rel = clarabel.map_or(f64::NAN, |c| {
            t.objective
                .iter()
                .zip(&timings[c].objective)
                .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
                .fold(0.0, f64::max)
        });
        let iters = if t.iterations.is_empty() {
            "-".to_string()
        } else {
            t.iterations[t.iterations.len() / 2].to_string()
        };
        println!(
            "  {:<34} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>5} {:>5} {:>8.2}x {:>12.2e}",
            t.name,
            t.median(),
            percentile(&t.us, 95.0),
            percentile(&t.us, 99.0),
            t.us.last().copied().unwrap_or(0.0),
            iters,
            t.failures,
            t.median() / reference,
            rel
        );
        if t.name.starts_with("generated") {
            let mean_iter =
                t.iterations.iter().map(|&i| f64::from(i)).sum::<f64>() / t.us.len().max(1) as f64;
            let p95_iter =
                t.iterations[(t.iterations.len() * 95 / 100).min(t.iterations.len() - 1)];
            let retried = if t.name.contains("active set") {
                "fallbacks to the IPM"
            } else {
                "cold (re)starts"
            };
            println!(
                "  {:<34} primal residual {:.1e}, gap {:.1e} (worst); iter mean {mean_iter:.1}, \
                 p95 {p95_iter}; {} {retried}",
                "", t.primal, t.gap, t.retried
            );
            if let (Some(&max), false) = (t.factorizations.last(), t.factorizations.is_empty()) {
                let f = &t.factorizations;
                println!(
                    "  {:<34} factorisations p50 {}, p95 {}, p99 {}, max {max}; fallbacks by \
                     reason {:?}",
                    "",
                    f[f.len() / 2],
                    f[(f.len() * 95 / 100).min(f.len() - 1)],
                    f[(f.len() * 99 / 100).min(f.len() - 1)],
                    t.reasons
                );
                let r = &t.refine_steps;
                println!(
                    "  {:<34} refinement steps mean {:.2}, p50 {}, p95 {}, max {}; factor of \
                     the previous solve kept in {}",
                    "",
                    r.iter().map(|&k| f64::from(k)).sum::<f64>() / r.len() as f64,
                    r[r.len() / 2],
                    r[(r.len() * 95 / 100).min(r.len() - 1)],
                    r[r.len() - 1],
                    t.factor_reused
                );
                let by_ws: Vec<String> = t
                    .max_by_working_sets
                    .iter()
                    .map(|(k, us)| format!("{k}: {us:.0}"))
                    .collect();
                println!(
                    "  {:<34} max wall (us) by working sets {}",
                    "",
                    by_ws.join(", ")
                );
            }
        }
    }
}

/// Times one group: cold (generated, Clarabel, OSQP cold) and warm sequence (generated, OSQP
/// warm); Clarabel has no warm start, so its row serves both modes. Returns every timing, cold
/// rows first (times sorted by the report, objectives in solve order).
fn run_group(
    group: &str,
    s: &'static QpStructure,
    tables: &'static KktTables,
    qps: &[QpValues],
    shifts: &[bool],
    passes: usize,
) -> Vec<Timing> {
    let mut all = Vec::new();
    let only = std::env::var("MPC_QP_ONLY").unwrap_or_default();
    let only_generated = only == "generated" || only == "active";
    let modes = std::env::var("MPC_QP_MODES").unwrap_or_default();
    let mode = |m: &str| modes.is_empty() || modes.split(',').any(|w| w == m);
    if mode("cold") {
        let mut cold = vec![
            time_active_set(s, tables, qps, shifts, passes, false),
            time_generated(s, tables, qps, passes, false),
        ];
        if !only_generated {
            cold.push(time_clarabel(s, qps, passes));
            for eps in [1e-5, 1e-6] {
                cold.push(time_osqp(s, qps, passes, eps, false));
            }
        }
        report(&format!("{group} [cold]"), s, qps.len(), &mut cold);
        all.extend(cold);
    }
    if mode("warm") {
        let mut warm = vec![time_active_set(s, tables, qps, shifts, passes, true)];
        if only != "active" {
            warm.push(time_generated(s, tables, qps, passes, true));
        }
        if !only_generated {
            warm.push(time_clarabel(s, qps, passes));
            for eps in [1e-5, 1e-6] {
                warm.push(time_osqp(s, qps, passes, eps, true));
            }
        }
        report(&format!("{group} [warm sequence]"), s, qps.len(), &mut warm);
        all.extend(warm);
    }
    all
}

/// Sorted copy, for percentiles.
#[cfg(daqp)]
fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// The 1-minute load average (`/proc/loadavg`), for the report.
#[cfg(daqp)]
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".to_string())
}

/// `MPC_QP_DAQP=1`: the warm active set and DAQP's warm condensed solve interleaved in this
/// process, on the same QPs. The sequence (`passes` times over) is cut into blocks of `block`
/// consecutive QPs; each block is solved by one solver, then by the other (who goes first
/// alternates from block to block), each solver continuing its own warm sequence. Per block,
/// the ratio of the two medians; the report gives per-QP medians over all blocks and the median
/// and p10-p90 of the block ratios. Both solvers' objectives are checked against Clarabel's
/// (1e-6 relative, as `peers.py`).
#[cfg(daqp)]
fn interleave_daqp(
    group: &str,
    s: &'static QpStructure,
    tables: &'static KktTables,
    qps: &[QpValues],
    shifts: &[bool],
    passes: usize,
    block: usize,
) {
    let load_start = load_average();
    let mut clarabel = ClarabelQp::new(s, &qps[0], Limits::default()).expect("clarabel setup");
    let reference: Vec<f64> = qps
        .iter()
        .map(|v| clarabel.solve(v).expect("clarabel solve").objective)
        .collect();
    let cond = daqp::Condenser::new(s, &qps[0]);
    let first = cond.condense(s, &qps[0]);
    let mut dq = daqp::Daqp::setup(&first).unwrap_or_else(|f| panic!("DAQP setup: flag {f}"));
    let mut solver = active_set_solver(s, tables, true);
    let mut buf = qps[0].clone();
    let order: Vec<usize> = (0..passes).flat_map(|_| 0..qps.len()).collect();
    let (mut ours, mut phase, mut call, mut upd_solve, mut condense) =
        (vec![], vec![], vec![], vec![], vec![]);
    let (mut ratio_phase, mut ratio_call) = (vec![], vec![]);
    let (mut ratio_ours_first, mut ratio_daqp_first) = (vec![], vec![]);
    let (mut df_ours, mut df_daqp, mut viol_daqp) = (0.0f64, 0.0f64, 0.0f64);
    let (mut miss_ours, mut miss_daqp, mut fail_daqp, mut fallbacks) = (0, 0, 0, 0);
    let mut iterations = vec![];
    let rel = |f: f64, k: usize| (f - reference[k]).abs() / reference[k].abs().max(1.0);
    for (b, chunk) in order.chunks(block).enumerate() {
        let (mut ours_b, mut phase_b, mut call_b) = (vec![], vec![], vec![]);
        for turn in 0..2 {
            if (turn == 0) == (b % 2 == 0) {
                for &k in chunk {
                    if k == 0 {
                        // A pass starts from a fresh solver (see `time_active_set`).
                        solver = active_set_solver(s, tables, true);
                    }
                    buf.clone_from(&qps[k]);
                    let start = Instant::now();
                    if shifts[k] {
                        solver.shift_horizon();
                    }
                    let info = solver.solve(&buf).expect("active-set solve");
                    ours_b.push(start.elapsed().as_secs_f64() * 1e6);
                    let d = if info.status.is_usable() {
                        rel(daqp::objective(s, &qps[k], solver.x()), k)
                    } else {
                        f64::INFINITY
                    };
                    df_ours = df_ours.max(d);
                    miss_ours += usize::from(d > 1e-6);
                    fallbacks += usize::from(solver.stats().path == ActiveSetPath::Fallback);
                }
            } else {
                for &k in chunk {
                    if k == 0 {
                        dq = daqp::Daqp::setup(&first)
                            .unwrap_or_else(|f| panic!("DAQP setup: flag {f}"));
                    }
                    let t0 = Instant::now();
                    let c = cond.condense(s, &qps[k]);
                    dq.load(&c);
                    condense.push(t0.elapsed().as_secs_f64() * 1e6);
                    let start = Instant::now();
                    let update = dq.update();
                    let mid = Instant::now();
                    let r = dq.solve();
                    let end = Instant::now();
                    phase_b.push(r.solve_s * 1e6);
                    call_b.push((end - mid).as_secs_f64() * 1e6);
                    upd_solve.push((end - start).as_secs_f64() * 1e6);
                    iterations.push(f64::from(r.iterations));
                    let ok = update >= 0 && r.flag >= 1;
                    fail_daqp += usize::from(!ok);
                    let x = c.expand(dq.y());
                    let d = rel(daqp::objective(s, &qps[k], x.as_slice()), k);
                    df_daqp = df_daqp.max(d);
                    miss_daqp += usize::from(d > 1e-6);
                    viol_daqp = viol_daqp.max(daqp::violation(s, &qps[k], x.as_slice()));
                }
            }
        }
        let med = |v: &[f64]| percentile(&sorted(v), 50.0);
        if b % 2 == 0 {
            ratio_ours_first.push(med(&ours_b) / med(&phase_b));
        } else {
            ratio_daqp_first.push(med(&ours_b) / med(&phase_b));
        }
        ratio_phase.push(med(&ours_b) / med(&phase_b));
        ratio_call.push(med(&ours_b) / med(&call_b));
        ours.extend(ours_b);
        phase.extend(phase_b);
        call.extend(call_b);
    }
    let load_end = load_average();
    println!(
        "\n{group} [warm, interleaved with DAQP in this process]: {} QPs x {passes} passes in {} \
         blocks of {block} (solver order alternating per block); load average {load_start} -> \
         {load_end}",
        qps.len(),
        ratio_phase.len()
    );
    println!(
        "  DAQP on the condensed QP: {} variables, {} inequalities; eliminated {} variables: {}",
        cond.free_vars(),
        s.m - s.n_eq,
        s.n_eq,
        cond.how
    );
    println!(
        "  {:<46} {:>9} {:>9} {:>9} {:>9}",
        "per QP, us", "median", "p95", "p99", "max"
    );
    for (name, v) in [
        ("generated active set, warm (wall)", &ours),
        ("DAQP condensed warm, solve phase (own timer)", &phase),
        ("DAQP condensed warm, solve call (wall)", &call),
        ("DAQP condensed warm, update + solve (wall)", &upd_solve),
        ("condensing (nalgebra; outside DAQP's times)", &condense),
    ] {
        let v = sorted(v);
        println!(
            "  {name:<46} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            percentile(&v, 50.0),
            percentile(&v, 95.0),
            percentile(&v, 99.0),
            v.last().copied().unwrap_or(f64::NAN)
        );
    }
    for (name, r) in [("solve phase", &ratio_phase), ("solve call", &ratio_call)] {
        let r = sorted(r);
        println!(
            "  block ratio active set / DAQP {name}: median {:.2}x, p10 {:.2}x, p90 {:.2}x \
             (min {:.2}x, max {:.2}x)",
            percentile(&r, 50.0),
            percentile(&r, 10.0),
            percentile(&r, 90.0),
            r[0],
            r[r.len() - 1]
        );
    }
    println!(
        "  block ratio to the solve phase by order: active set first {:.2}x, DAQP first {:.2}x \
         (medians)",
        percentile(&sorted(&ratio_ours_first), 50.0),
        percentile(&sorted(&ratio_daqp_first), 50.0)
    );
    println!(
        "  accuracy vs Clarabel (|df|/max(1,|f|), bound 1e-6): active set max {df_ours:.1e}, \
         {miss_ours} misses, {fallbacks} fallbacks to the IPM; DAQP max {df_daqp:.1e}, {miss_daqp} \
         misses, {fail_daqp} failure flags, worst violation {viol_daqp:.1e}; DAQP iterations \
         median {}",
        percentile(&sorted(&iterations), 50.0)
    );
}

/// Where the recorded sequences are exported (`MPC_QP_EXPORT`, or a default when the peers run).
fn export_dir(root: &Path, peers: bool) -> Option<PathBuf> {
    match std::env::var_os("MPC_QP_EXPORT") {
        Some(d) if !d.is_empty() => Some(PathBuf::from(d)),
        _ => peers.then(|| root.join("target/mpc_qp_peers")),
    }
}

/// This run's timings of one instance for the peers script.
fn write_project_results(dir: &Path, name: &str, timings: &[Timing]) -> PathBuf {
    let rows: Vec<qp_export::ProjectRow> = timings
        .iter()
        .map(|t| qp_export::ProjectRow {
            name: &t.name,
            us: &t.us,
            objective: &t.objective,
            failures: t.failures,
        })
        .collect();
    qp_export::write_project_results(dir, name, &rows).unwrap_or_else(|e| panic!("{e}"))
}

/// Runs `tests/benches/peers/peers.py` on the exported sequences (the project venv's Python).
fn run_peers(root: &Path, sequences: &[PathBuf]) {
    let python = std::env::var_os("MPC_QP_PYTHON").map(PathBuf::from);
    qp_export::run_peers(root, python, &[], sequences);
}

fn selected(group: &str) -> bool {
    std::env::var("MPC_QP_GROUPS").map_or(true, |g| g.split(',').any(|w| group.contains(w)))
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    println!(
        "ratios: solver median / generated active-set median of the same mode; max|df|/|f| vs \
         Clarabel; active-set iterations are factorisations (the fallback's IPM iterations \
         added)"
    );
    // The closed loop that records the MPC QPs runs only when an MPC group is selected.
    let mpc_names = std::iter::once(cassie_generated::mpc::STAND)
        .chain(cassie_generated::mpc::step::INSTANCES.iter().copied())
        .map(|m| m.structure.name);
    let peers = std::env::var("MPC_QP_PEERS").is_ok_and(|v| !v.is_empty() && v != "0");
    let export = export_dir(&root, peers);
    let daqp_mode = std::env::var("MPC_QP_DAQP").is_ok_and(|v| !v.is_empty() && v != "0");
    if daqp_mode && cfg!(not(daqp)) {
        eprintln!(
            "MPC_QP_DAQP=1: this bench was built without DAQP's C sources (DAQP_SOURCE_DIR, \
             .deps/daqp-*/csrc); run `cargo xtask setup`, then the bench again"
        );
        std::process::exit(2);
    }
    let mut exported = Vec::new();
    if mpc_names.into_iter().any(selected) {
        let sc = Scenario::load(&root.join("specs/scenarios/mode_switch.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
        let mut planner = cassie_sim::lipm::start_planner(&sc).unwrap_or_else(|e| panic!("{e}"));
        planner.record_qps();
        let result =
            cassie_sim::lipm::run_with(&sc, &mut planner, |_| {}).unwrap_or_else(|e| panic!("{e}"));
        println!(
            "mode_switch (lipm): {} ticks, {} MPC solves recorded",
            result.log.records.len(),
            result.solves.len()
        );
        for (mpc, qps) in planner.take_recorded() {
            let s = &mpc.structure;
            if !selected(s.name) {
                continue;
            }
            // Subsampled sequences lose the horizon-shift hints (they describe consecutive
            // solves).
            let stride = qps.len().div_ceil(MAX_QPS);
            let shifts: Vec<bool> = qps
                .iter()
                .step_by(stride)
                .map(|r| stride == 1 && r.horizon_shift)
                .collect();
            let qps: Vec<QpValues> = qps.into_iter().step_by(stride).map(|r| r.values).collect();
            if let Some(dir) = &export {
                let path = qp_export::write_sequence(dir, s, &qps, &shifts)
                    .unwrap_or_else(|e| panic!("{e}"));
                println!("exported {} QPs to {}", qps.len(), path.display());
                exported.push(path);
            }
            let tables = cassie_generated::mpc::solver_tables(mpc).expect("generated tables");
            // The interleave defaults to 3 passes (48 blocks on STAND); the timings to one.
            let passes = std::env::var("MPC_QP_PASSES")
                .ok()
                .and_then(|k| k.parse().ok())
                .unwrap_or(if daqp_mode { 3 } else { 1 });
            if daqp_mode {
                #[cfg(daqp)]
                interleave_daqp(
                    &format!("mode_switch {}", s.name),
                    s,
                    tables,
                    &qps,
                    &shifts,
                    passes,
                    // 200 QPs per block, fewer on short sequences so that there are at
                    // least 16 blocks (step.left_phase0 has 181 QPs).
                    std::env::var("MPC_QP_DAQP_BLOCK")
                        .ok()
                        .and_then(|k| k.parse().ok())
                        .unwrap_or((qps.len() * passes / 16).clamp(1, 200)),
                );
                continue;
            }
            let timings = run_group(
                &format!("mode_switch {}", s.name),
                s,
                tables,
                &qps,
                &shifts,
                passes,
            );
            if peers && let Some(dir) = &export {
                write_project_results(dir, s.name, &timings);
            }
        }
    }
    let families = qp_family::load(&[qp_family::default_benchmark_dir(&root)])
        .unwrap_or_else(|e| panic!("{e}"));
    for (family, inst) in families {
        // The DAQP interleave is for the MPC sequences only.
        if daqp_mode || !selected(&family) {
            continue;
        }
        let (s, tables) =
            qp_family::family_solver(&family, &inst).unwrap_or_else(|e| panic!("{e}"));
        let qps: Vec<QpValues> = inst
            .iter()
            .map(|b| dense_values(s, &b.p, &b.q, &b.g, &b.h).unwrap_or_else(|e| panic!("{e}")))
            .collect();
        let shifts = vec![false; qps.len()];
        run_group(&family, s, tables, &qps, &shifts, FAMILY_PASSES);
    }
    if peers && !exported.is_empty() {
        run_peers(&root, &exported);
    }
}
