//! Side-by-side timing of the whole-body OSC: the OSC QP solve alone, and one
//! full control tick (estimation + OSC assembly + solve), generated solver against Clarabel.
//!
//! The QPs are realistic: MuJoCo Cassie runs closed loop for [`RECORD_S`] with the OSC on the
//! generated solver (as `cassie_control::controller` runs it, estimated state) on a lateral CoM sway of
//! +-5 cm at 0.5 Hz (amplitude faded in over `SWAY_FADE_S`, pelvis height ramped to 0.9 m) with
//! a lateral push on the pelvis; every tick's sensors, estimated state, reference and OSC QP
//! (`OscController::values`) are recorded.
//!
//! - *OSC solve alone*: every recorded QP, in order, solved by the generated active-set solver
//!   (what the controller runs; its "warm start retried cold" column counts its fallbacks to the
//!   IPM), the generated IPM warm-started and cold, and Clarabel with in-place updates; all
//!   interleaved QP by QP, each solve timed on its own, [`SOLVE_PASSES`] passes (fresh
//!   solvers per pass). Objectives are compared with Clarabel's (worst `|df| / max(1, |f|)`,
//!   and the largest motor-torque difference), and the generated solutions' primal residual and
//!   duality gap on the original data given. Two diagnostic rows: the warm IPM without Ruiz
//!   equilibration, and the warm IPM alone (the sequence again with nothing in between, hot
//!   caches). Where the time goes: the LDL' kernels (factorisation, solves) on the OSC KKT
//!   pattern timed in a tight loop, times the factorisation count, against the solve time.
//! - *Control tick*: the recorded sensors replayed through a fresh `Estimator` and
//!   `OscController::tick` (generated, and Clarabel, each with its own estimator, interleaved
//!   tick by tick), `estimator.update`, `osc.tick` and both together timed separately. The
//!   replay reproduces the recorded estimates and QPs (checked). `Tick::evaluate` and
//!   `osc::fill` alone are timed on the recorded states as the breakdown of the assembly.
//!
//! Other solvers on the same QPs: `OSC_EXPORT=DIR` writes the recorded sequence to
//! `DIR/osc.json` in the MPC bench's format ([`cassie_tests::qp_export`]), and `OSC_PEERS=1`
//! (default `DIR` `target/osc_peers`) runs `tests/benches/peers/peers.py` on it, DAQP and the
//! other peers beside this run's active-set rows (see [`export_and_peers`]).
//!
//! `cargo bench -p cassie-tests --bench osc` (release). Not a test: timings on shared machines
//! are noisy; the numbers go into notes, never into assertions (the 20 us target is reported,
//! not asserted).

#[path = "common/qp_metrics.rs"]
mod qp_metrics;
use cassie_control::controller::{self, CONTROL_DT_S, HEIGHT_RAMP_S};
use cassie_control::estimator::Estimator;
use cassie_control::osc::{OscController, OscReference};
use cassie_generated::cassie::{NQ, NV, Tick};
use cassie_generated::osc::{self, OscCommand};
use cassie_scenario::log::OscStatus;
use cassie_scenario::report::percentile_nearest_rank as percentile;
use cassie_scenario::scenario::SolverChoice;
use cassie_scenario::scenario::Sway;
use cassie_sim::mujoco_sim::{CassieSim, Sensors, default_scene_path};
use cassie_support::Limits;
use cassie_support::active_set::{ActiveSetPath, ActiveSetSolver};
use cassie_support::ipm::IpmSettings;
use cassie_support::ldl::Ldl;
use cassie_support::{ClarabelQp, IpmSolver, QpValues};
use cassie_tests::qp_export;
use qp_metrics::primal_and_gap;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Closed-loop recording length (one QP per 1 ms tick).
const RECORD_S: f64 = 3.0;
/// Sway: amplitude (m), frequency (Hz), lateral axis.
const SWAY_AMPLITUDE_M: f64 = 0.05;
const SWAY_HZ: f64 = 0.5;
const SWAY_AXIS: usize = 1;
/// Pelvis height command (as `specs/scenarios/mujoco/sway.toml`).
const PELVIS_HEIGHT_M: f64 = 0.9;
/// Lateral push on the pelvis: start, duration, force (world).
const PUSH_T_S: f64 = 2.0;
const PUSH_DURATION_S: f64 = 0.2;
const PUSH_N: [f64; 3] = [0.0, -50.0, 0.0];
/// Passes over the recorded sequence.
const SOLVE_PASSES: usize = 5;
const TICK_PASSES: usize = 5;
/// The target for the generated OSC solve median.
const TARGET_US: f64 = 20.0;

/// One recorded control tick.
struct Record {
    t_s: f64,
    sensors: Sensors,
    q: [f64; NQ],
    v: [f64; NV],
    reference: OscReference,
    values: QpValues,
    iterations: u32,
}

/// The sway reference `cassie_control::controller` builds for `specs/scenarios/mujoco/sway.toml`.
fn sway_reference(t_s: f64, com0: [f64; 2], z0: f64) -> OscReference {
    let sway = Sway {
        amplitude_m: SWAY_AMPLITUDE_M,
        frequency_hz: SWAY_HZ,
        axis: SWAY_AXIS,
    };
    let (com, com_vel, com_acc) = controller::sway_reference(&sway, com0, t_s);
    let (h, hd) = controller::ramp(z0, PELVIS_HEIGHT_M, t_s, HEIGHT_RAMP_S);
    OscReference::double_support(com, com_vel, com_acc, h, hd)
}

/// Runs the closed loop and records every tick. Returns the records and the start state.
fn record() -> (Vec<Record>, [f64; NQ], [f64; NV]) {
    let mut sim = CassieSim::load(&default_scene_path()).unwrap_or_else(|e| panic!("{e}"));
    sim.reset_home();
    let (q0, v0) = sim.ground_truth();
    let mut estimator = Estimator::new(&q0, &v0);
    let mut osc =
        OscController::new(SolverChoice::Generated, &q0).unwrap_or_else(|e| panic!("{e}"));
    let mut t_true = Tick::new();
    t_true.evaluate(&q0, &v0);
    let com0 = [t_true.com[0], t_true.com[1]];
    let z0 = t_true.pelvis_pos[2];

    let n_ticks = (RECORD_S / CONTROL_DT_S).round() as usize;
    let mut records = Vec::with_capacity(n_ticks);
    let (mut failures, mut sq_err, mut max_err) = (0usize, 0.0f64, 0.0f64);
    for tick in 0..n_ticks {
        let t_s = tick as f64 * CONTROL_DT_S;
        let sensors = sim.sensors();
        let dt = if tick == 0 { 0.0 } else { CONTROL_DT_S };
        let (q, v) = estimator.update(&sensors, [true, true], dt);
        let reference = sway_reference(t_s, com0, z0);
        let out = osc.tick(t_s, &q, &v, &reference);
        failures += usize::from(out.status != OscStatus::Solved);
        records.push(Record {
            t_s,
            sensors,
            q,
            v,
            reference,
            values: osc.values().clone(),
            iterations: out.iterations,
        });
        // CoM tracking (true state) on the sway axis, for the record's description.
        let (qt, vt) = sim.ground_truth();
        t_true.evaluate(&qt, &vt);
        let err = t_true.com[SWAY_AXIS] - reference.com[SWAY_AXIS];
        sq_err += err * err;
        max_err = max_err.max(err.abs());

        let pushing = (PUSH_T_S..PUSH_T_S + PUSH_DURATION_S).contains(&t_s);
        sim.push(if pushing { PUSH_N } else { [0.0; 3] });
        sim.step_ms(&out.tau);
        if let Some(fall) = sim.fall_check() {
            panic!(
                "the recording run fell at t = {:.3} s: {}",
                fall.t_s,
                sim.describe_fall(&fall)
            );
        }
    }
    let mut iters: Vec<u32> = records.iter().map(|r| r.iterations).collect();
    iters.sort_unstable();
    println!(
        "recording: MuJoCo Cassie closed loop {RECORD_S} s ({n_ticks} ticks, OSC on the generated active-set solver, estimated state),\n  \
         lateral CoM sway +-{:.0} cm at {SWAY_HZ} Hz (fade-in {} s), push {:?} N at {PUSH_T_S} s for {PUSH_DURATION_S} s;\n  \
         CoM sway-axis error (true) RMS {:.1} mm, max {:.1} mm; OSC failures {failures}; IPM iterations median {}, max {}",
        100.0 * SWAY_AMPLITUDE_M,
        controller::SWAY_FADE_S,
        PUSH_N,
        1e3 * (sq_err / n_ticks as f64).sqrt(),
        1e3 * max_err,
        iters[iters.len() / 2],
        iters.last().copied().unwrap_or(0),
    );
    (records, q0, v0)
}

/// Timings of one row.
struct Timing {
    name: &'static str,
    us: Vec<f64>,
    /// Row whose median is the ratio's denominator.
    reference: usize,
    /// Solver rows: per solve of the first pass.
    objective: Vec<f64>,
    tau: Vec<[f64; osc::NU]>,
    iterations: Vec<u32>,
    factorizations: Vec<u32>,
    failures: usize,
    /// Generated rows: solves that were refined / warm starts retried cold; worst residual, gap.
    refined: usize,
    retried_cold: usize,
    primal: f64,
    gap: f64,
}

impl Timing {
    fn new(name: &'static str, reference: usize) -> Self {
        Self {
            name,
            us: vec![],
            reference,
            objective: vec![],
            tau: vec![],
            iterations: vec![],
            factorizations: vec![],
            failures: 0,
            refined: 0,
            retried_cold: 0,
            primal: 0.0,
            gap: 0.0,
        }
    }
    fn median(&self) -> f64 {
        percentile(&self.us, 50.0)
    }
    fn sort(&mut self) {
        self.us.sort_by(f64::total_cmp);
    }
}

fn tau_of(x: &[f64]) -> [f64; osc::NU] {
    std::array::from_fn(|i| x[osc::IX_TAU + i])
}

fn median_u32(v: &[u32]) -> String {
    if v.is_empty() {
        return "-".into();
    }
    let mut s = v.to_vec();
    s.sort_unstable();
    s[s.len() / 2].to_string()
}

fn generated_solver(warm: bool, equilibrate: bool) -> IpmSolver {
    // As `cassie_control::osc::OscController::new` builds it (warm start on for the controller).
    let mut settings = IpmSettings {
        warm_start: warm,
        ..IpmSettings::from(Limits::default())
    };
    if !equilibrate {
        settings.equilibrate_max_iter = 0;
    }
    IpmSolver::with_settings(&osc::QP, &osc::solver::KKT, settings).expect("ipm setup")
}

/// The controller's OSC solver (`cassie_control::osc::OscController::new`): the active set, both
/// phases warm-started.
fn active_set_solver() -> ActiveSetSolver {
    ActiveSetSolver::warm_started(&osc::QP, &osc::solver::KKT, Limits::default())
        .expect("active-set setup")
}

/// OSC QP solve alone: the active set (the controller's), generated IPM warm and cold, Clarabel,
/// interleaved QP by QP.
fn solve_alone(records: &[Record]) -> [Timing; 6] {
    let s = &osc::QP;
    let mut rows = [
        Timing::new("generated IPM, warm sequence", 0),
        Timing::new("generated IPM, cold", 0),
        Timing::new("clarabel (in-place update)", 0),
        Timing::new("diag: generated warm, no equil.", 0),
        Timing::new("diag: generated warm, alone", 0),
        Timing::new("active set (controller)", 0),
    ];
    for pass in 0..SOLVE_PASSES {
        let mut ipm = [
            generated_solver(true, true),
            generated_solver(false, true),
            generated_solver(true, false),
        ];
        let mut clarabel =
            ClarabelQp::new(s, &records[0].values, Limits::default()).expect("clarabel setup");
        let mut active = active_set_solver();
        for r in records {
            let v = &r.values;
            let start = Instant::now();
            let info = active.solve(black_box(v)).expect("active-set solve");
            let us = start.elapsed().as_secs_f64() * 1e6;
            let row = &mut rows[5];
            row.us.push(us);
            if pass == 0 {
                let st = active.stats();
                row.objective.push(info.objective);
                row.tau.push(tau_of(active.x()));
                row.iterations.push(info.iterations);
                row.factorizations.push(st.factorizations);
                row.failures += usize::from(!info.status.is_usable());
                // (For this row: solves handed to the interior-point fallback.)
                row.retried_cold += usize::from(st.path == ActiveSetPath::Fallback);
                let (p, g) = primal_and_gap(s, v, active.x(), active.z());
                row.primal = row.primal.max(p);
                row.gap = row.gap.max(g);
            }
            for (k, solver) in ipm.iter_mut().enumerate() {
                let start = Instant::now();
                let info = solver.solve(black_box(v)).expect("ipm solve");
                let us = start.elapsed().as_secs_f64() * 1e6;
                // Rows: warm, cold, (Clarabel), no equilibration.
                let row = &mut rows[if k == 2 { 3 } else { k }];
                row.us.push(us);
                if pass == 0 {
                    let st = solver.stats();
                    row.objective.push(info.objective);
                    row.tau.push(tau_of(solver.x()));
                    row.iterations.push(info.iterations);
                    row.factorizations.push(st.factorizations);
                    row.failures += usize::from(!info.status.is_usable());
                    row.refined += usize::from(st.refined);
                    row.retried_cold += usize::from(k != 1 && !st.warm_started);
                    let (p, g) = primal_and_gap(s, v, solver.x(), solver.z());
                    row.primal = row.primal.max(p);
                    row.gap = row.gap.max(g);
                }
            }
            let start = Instant::now();
            let info = clarabel.solve(black_box(v)).expect("clarabel solve");
            let us = start.elapsed().as_secs_f64() * 1e6;
            let row = &mut rows[2];
            row.us.push(us);
            if pass == 0 {
                row.objective.push(info.objective);
                row.tau.push(tau_of(clarabel.x()));
                row.iterations.push(info.iterations);
                row.failures += usize::from(!info.status.is_usable());
            }
        }
        // The warm sequence again with nothing in between (hot caches, as a tight loop
        // sees it), in the same pass so that machine drift affects both alike.
        let mut solver = generated_solver(true, true);
        let row = &mut rows[4];
        for r in records {
            let start = Instant::now();
            let info = solver.solve(black_box(&r.values)).expect("ipm solve");
            row.us.push(start.elapsed().as_secs_f64() * 1e6);
            if pass == 0 {
                row.objective.push(info.objective);
                row.tau.push(tau_of(solver.x()));
                row.iterations.push(info.iterations);
                row.factorizations.push(solver.stats().factorizations);
                row.failures += usize::from(!info.status.is_usable());
                row.refined += usize::from(solver.stats().refined);
                row.retried_cold += usize::from(!solver.stats().warm_started);
            }
        }
    }
    for r in rows.iter_mut() {
        r.sort();
    }
    println!(
        "\nOSC QP solve alone: `{}` n = {}, m = {} ({} equalities), {} recorded QPs x {SOLVE_PASSES} passes",
        s.name,
        s.n,
        s.m,
        s.n_eq,
        records.len()
    );
    println!(
        "  {:<30} {:>9} {:>9} {:>9} {:>5} {:>5} {:>7} {:>5} {:>8} {:>11} {:>10}",
        "solver",
        "median us",
        "p95 us",
        "max us",
        "iter",
        "fact",
        "us/iter",
        "fail",
        "ratio",
        "max|df|/|f|",
        "max|dtau|"
    );
    let clarabel = &rows[2];
    for r in &rows {
        let rel = r
            .objective
            .iter()
            .zip(&clarabel.objective)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
            .fold(0.0, f64::max);
        let dtau = r
            .tau
            .iter()
            .zip(&clarabel.tau)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f64::max);
        let mut iters = r.iterations.clone();
        iters.sort_unstable();
        let per_iter = r.median() / f64::from(iters[iters.len() / 2].max(1));
        println!(
            "  {:<30} {:>9.1} {:>9.1} {:>9.1} {:>5} {:>5} {:>7.2} {:>5} {:>7.2}x {:>11.1e} {:>7.1e} Nm",
            r.name,
            r.median(),
            percentile(&r.us, 95.0),
            r.us.last().copied().unwrap_or(0.0),
            median_u32(&r.iterations),
            median_u32(&r.factorizations),
            per_iter,
            r.failures,
            r.median() / rows[r.reference].median(),
            rel,
            dtau
        );
    }
    for r in rows[..4]
        .iter()
        .chain(&rows[5..])
        .filter(|r| !r.name.starts_with("clarabel"))
    {
        let mut iters = r.iterations.clone();
        iters.sort_unstable();
        println!(
            "  {:<30} iterations p95 {}, max {}; refined {}, warm start retried cold {}; primal residual {:.1e}, gap {:.1e} (worst)",
            r.name,
            percentile_u32(&iters, 95.0),
            iters.last().copied().unwrap_or(0),
            r.refined,
            r.retried_cold,
            r.primal,
            r.gap
        );
    }
    println!(
        "  (ratio: median / generated warm median; max|df|/|f| and max|dtau| (motor torques) against Clarabel, first pass)"
    );
    let [factor, factor_real, solve2, solve1] = ldl_kernels(records);
    let kkt = &osc::solver::KKT;
    let per_iter = factor + solve2 + solve1;
    let iters = |r: &Timing| {
        let mut v = r.factorizations.clone();
        v.sort_unstable();
        f64::from(v[v.len() / 2])
    };
    println!(
        "  where the generated solve's time goes: KKT {} (nnz L {}, {} multiply-adds per factorisation);\n    \
         LDL' factorisation {factor:.2} us (synthetic values; {factor_real:.2} us on the recorded cold-start KKTs), two-vector solve {solve2:.2} us, solve {solve1:.2} us (medians)\n    \
         = {per_iter:.2} us of LDL' work per iteration (1 factorisation + 1 two-vector + 1 single solve; kernels timed\n    \
         in a tight loop, hot caches: a lower bound for the same work inside a solve);\n    \
         warm median {:.1} us ~ {:.1} us LDL' ({:.0} factorisations) + at most {:.1} us rest (equilibration, KKT load, residuals, directions, steps)\n    \
         cold median {:.1} us ~ {:.1} us LDL' ({:.0} factorisations) + at most {:.1} us rest",
        kkt.n_kkt(),
        kkt.ldl.nnz_l(),
        kkt.ldl.upd_target.len(),
        rows[0].median(),
        iters(&rows[0]) * per_iter,
        iters(&rows[0]),
        rows[0].median() - iters(&rows[0]) * per_iter,
        rows[1].median(),
        iters(&rows[1]) * per_iter,
        iters(&rows[1]),
        rows[1].median() - iters(&rows[1]) * per_iter,
    );
    let (active, warm, cold) = (rows[5].median(), rows[0].median(), rows[1].median());
    let verdict = |t: f64| if t <= TARGET_US { "met" } else { "NOT met" };
    println!(
        "  target: OSC solve median <= {TARGET_US:.0} us with the generated solver: active set (controller) {active:.1} us -> {}; IPM warm {warm:.1} us -> {}; IPM cold {cold:.1} us -> {}",
        verdict(active),
        verdict(warm),
        verdict(cold),
    );
    rows
}

/// `OSC_EXPORT=DIR` writes the recorded OSC QP sequence to `DIR/osc.json` (the MPC bench's
/// format, [`qp_export`]); `OSC_PEERS=1` (`DIR` defaulting to `target/osc_peers`) also writes
/// this run's rows beside it (the active set as `generated active set, warm sequence`, the warm
/// IPM, Clarabel; times of all passes, objectives of the first) and runs
/// `tests/benches/peers/peers.py` on it (`OSC_PYTHON` overrides the venv's interpreter).
fn export_and_peers(records: &[Record], rows: &[Timing; 6]) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let peers = std::env::var("OSC_PEERS").is_ok_and(|v| !v.is_empty() && v != "0");
    let dir = match std::env::var_os("OSC_EXPORT") {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ if peers => root.join("target/osc_peers"),
        _ => return,
    };
    let s = &osc::QP;
    let qps: Vec<QpValues> = records.iter().map(|r| r.values.clone()).collect();
    let path = qp_export::write_sequence(&dir, s, &qps, &[]).unwrap_or_else(|e| panic!("{e}"));
    println!("\nexported {} OSC QPs to {}", qps.len(), path.display());
    if !peers {
        return;
    }
    let out = [
        (&rows[5], "generated active set, warm sequence"),
        (&rows[0], "generated IPM, warm sequence"),
        (&rows[2], "clarabel (in-place update)"),
    ]
    .map(|(t, name)| qp_export::ProjectRow {
        name,
        us: &t.us,
        objective: &t.objective,
        failures: t.failures,
    });
    qp_export::write_project_results(&dir, s.name, &out).unwrap_or_else(|e| panic!("{e}"));
    let python = std::env::var_os("OSC_PYTHON").map(PathBuf::from);
    qp_export::run_peers(&root, python, &[], &[path]);
}

/// The cold-start KKT matrix of a QP as the IPM assembles it (`[P + eps I, A'; A, -(H + eps I)]`,
/// `H` = 0 on equality rows, 1 on inequality rows; no equilibration), in the layout of
/// [`Ldl::set_offdiagonal`] / [`Ldl::factor_diagonal`]: `(diagonal, off-diagonal)`.
fn cold_kkt(v: &QpValues) -> (Vec<f64>, Vec<f64>) {
    let (s, t) = (&osc::QP, &osc::solver::KKT);
    let nk = t.n_kkt();
    let mut kval = vec![0.0; t.ldl.nnz_k()];
    for (&pos, &a) in t.a_map.iter().zip(&v.a) {
        kval[pos] = a;
    }
    let mut p_diag = vec![0.0; s.n];
    for (c, d) in p_diag.iter_mut().enumerate() {
        for e in s.p_colptr[c]..s.p_colptr[c + 1] {
            if s.p_rowval[e] == c {
                *d += v.p[e];
            } else {
                kval[t.p_map[e]] = v.p[e];
            }
        }
    }
    let eps = IpmSettings::default().static_reg;
    for (i, &pos) in t.iperm.iter().enumerate() {
        kval[pos] = if i < s.n {
            p_diag[i] + eps
        } else if i - s.n < s.n_eq {
            -eps
        } else {
            -(1.0 + eps)
        };
    }
    let off = kval.split_off(nk);
    (kval, off)
}

/// Medians (us) of the LDL' kernels one iteration runs on the OSC KKT pattern: a numeric
/// factorisation (`factor_diagonal`, the per-iteration part) on synthetic values
/// (quasi-definite, diagonally dominant) and on the recorded QPs' cold-start KKT matrices, a
/// two-vector solve and a solve. The kernels are loops over constant tables; the two
/// factorisation rows differ only by the values (denormals, regularised pivots).
fn ldl_kernels(records: &[Record]) -> [f64; 4] {
    const REPS: usize = 10_000;
    let p = &osc::solver::KKT.ldl;
    let st = IpmSettings::default();
    let mut ldl = Ldl::new(p).expect("ldl pattern");
    let n = p.n;
    let diag: Vec<f64> = (0..n)
        .map(|k| f64::from(p.sign[k]) * (10.0 + (k % 7) as f64))
        .collect();
    let off: Vec<f64> = (0..p.k_row.len())
        .map(|k| 0.01 * ((k % 13) as f64 - 6.0))
        .collect();
    ldl.set_offdiagonal(&off);
    let rhs: Vec<f64> = (0..n).map(|k| ((k % 5) as f64) - 2.0).collect();
    let (mut b1, mut b2) = (rhs.clone(), rhs.clone());
    let mut us = [vec![], vec![], vec![], vec![]];
    for _ in 0..REPS {
        let t0 = Instant::now();
        ldl.factor_diagonal(black_box(&diag), st.dyn_reg_eps, st.dyn_reg_delta)
            .expect("factor");
        let t1 = Instant::now();
        b1.copy_from_slice(&rhs);
        b2.copy_from_slice(&rhs);
        let t2 = Instant::now();
        ldl.solve2(black_box(&mut b1), black_box(&mut b2));
        let t3 = Instant::now();
        b1.copy_from_slice(&rhs);
        let t4 = Instant::now();
        ldl.solve(black_box(&mut b1));
        let t5 = Instant::now();
        us[0].push((t1 - t0).as_secs_f64() * 1e6);
        us[2].push((t3 - t2).as_secs_f64() * 1e6);
        us[3].push((t5 - t4).as_secs_f64() * 1e6);
    }
    for r in records {
        let (d, o) = cold_kkt(&r.values);
        ldl.set_offdiagonal(&o);
        for _ in 0..2 {
            let t0 = Instant::now();
            let ok = ldl
                .factor_diagonal(black_box(&d), st.dyn_reg_eps, st.dyn_reg_delta)
                .is_ok();
            us[1].push((t0.elapsed()).as_secs_f64() * 1e6);
            assert!(ok, "cold-start KKT factorisation failed");
        }
    }
    us.map(|mut v| {
        v.sort_by(f64::total_cmp);
        percentile(&v, 50.0)
    })
}

fn percentile_u32(sorted: &[u32], p: f64) -> u32 {
    let n = sorted.len();
    sorted[((p / 100.0 * n as f64).ceil() as usize).clamp(1, n) - 1]
}

/// One control tick replayed: estimator + OscController::tick, generated and Clarabel.
fn control_tick(records: &[Record], q0: &[f64; NQ], v0: &[f64; NV]) {
    const EST: usize = 0;
    const GEN_TICK: usize = 1;
    const GEN_FULL: usize = 2;
    const CL_TICK: usize = 3;
    const CL_FULL: usize = 4;
    const EVAL: usize = 5;
    const FILL: usize = 6;
    let mut rows = [
        Timing::new("estimator.update", EST),
        Timing::new("osc.tick, generated", GEN_TICK),
        Timing::new("full tick, generated", GEN_FULL),
        Timing::new("osc.tick, clarabel", GEN_TICK),
        Timing::new("full tick, clarabel", GEN_FULL),
        Timing::new("  of osc.tick: Tick::evaluate", GEN_TICK),
        Timing::new("  of osc.tick: osc::fill", GEN_TICK),
    ];
    let (mut max_dq, mut max_dqp, mut max_dtau) = (0.0f64, 0.0f64, 0.0f64);
    let mut failures = [0usize; 2];
    for pass in 0..TICK_PASSES {
        let mut est = [Estimator::new(q0, v0), Estimator::new(q0, v0)];
        let mut gen_osc =
            OscController::new(SolverChoice::Generated, q0).unwrap_or_else(|e| panic!("{e}"));
        let mut cl_osc =
            OscController::new(SolverChoice::Clarabel, q0).unwrap_or_else(|e| panic!("{e}"));
        for (k, r) in records.iter().enumerate() {
            let dt = if k == 0 { 0.0 } else { CONTROL_DT_S };

            let t0 = Instant::now();
            let (q, v) = est[0].update(black_box(&r.sensors), [true, true], dt);
            let t1 = Instant::now();
            let out_g = gen_osc.tick(r.t_s, &q, &v, black_box(&r.reference));
            let t2 = Instant::now();
            rows[EST].us.push((t1 - t0).as_secs_f64() * 1e6);
            rows[GEN_TICK].us.push((t2 - t1).as_secs_f64() * 1e6);
            rows[GEN_FULL].us.push((t2 - t0).as_secs_f64() * 1e6);

            let t0 = Instant::now();
            let (qc, vc) = est[1].update(black_box(&r.sensors), [true, true], dt);
            let t1 = Instant::now();
            let out_c = cl_osc.tick(r.t_s, &qc, &vc, black_box(&r.reference));
            let t2 = Instant::now();
            rows[EST].us.push((t1 - t0).as_secs_f64() * 1e6);
            rows[CL_TICK].us.push((t2 - t1).as_secs_f64() * 1e6);
            rows[CL_FULL].us.push((t2 - t0).as_secs_f64() * 1e6);

            if pass == 0 {
                // The replay must reproduce the recording: same estimates, same QPs.
                for (a, b) in q.iter().chain(&v).zip(r.q.iter().chain(&r.v)) {
                    max_dq = max_dq.max((a - b).abs());
                }
                let vals = gen_osc.values();
                for (a, b) in [
                    (&vals.p, &r.values.p),
                    (&vals.q, &r.values.q),
                    (&vals.a, &r.values.a),
                    (&vals.b, &r.values.b),
                ] {
                    for (x, y) in a.iter().zip(b) {
                        max_dqp = max_dqp.max((x - y).abs());
                    }
                }
                for (a, b) in out_g.tau.iter().zip(&out_c.tau) {
                    max_dtau = max_dtau.max((a - b).abs());
                }
                failures[0] += usize::from(out_g.status != OscStatus::Solved);
                failures[1] += usize::from(out_c.status != OscStatus::Solved);
                rows[GEN_TICK].iterations.push(out_g.iterations);
                rows[CL_TICK].iterations.push(out_c.iterations);
            }
        }
    }
    // Breakdown of the assembly on the recorded states (the command's values do not change
    // the cost of the straight-line fill kernel).
    let mut tick = Tick::new();
    let cmd = OscCommand::defaults();
    let mut values = QpValues::zeros(&osc::QP);
    for _ in 0..TICK_PASSES {
        for r in records {
            let t0 = Instant::now();
            tick.evaluate(black_box(&r.q), black_box(&r.v));
            let t1 = Instant::now();
            osc::fill(black_box(&tick), black_box(&cmd), &mut values);
            let t2 = Instant::now();
            black_box(&values);
            rows[EVAL].us.push((t1 - t0).as_secs_f64() * 1e6);
            rows[FILL].us.push((t2 - t1).as_secs_f64() * 1e6);
        }
    }
    rows[GEN_FULL].failures = failures[0];
    rows[CL_FULL].failures = failures[1];
    rows[GEN_TICK].failures = failures[0];
    rows[CL_TICK].failures = failures[1];
    for r in rows.iter_mut() {
        r.sort();
    }
    println!(
        "\none control tick: {} recorded ticks replayed x {TICK_PASSES} passes (sensors -> estimator -> Tick::evaluate + OSC fill + solve)",
        records.len()
    );
    println!(
        "  replay agreement: max |(q, v) - recorded| {max_dq:.1e}, max |QP values - recorded| {max_dqp:.1e}; max |tau generated - clarabel| {max_dtau:.1e} Nm"
    );
    println!(
        "  {:<32} {:>9} {:>9} {:>9} {:>5} {:>5} {:>8}",
        "evaluation", "median us", "p95 us", "max us", "iter", "fail", "ratio"
    );
    for r in &rows {
        let fail = if r.iterations.is_empty() {
            "-".to_string()
        } else {
            r.failures.to_string()
        };
        println!(
            "  {:<32} {:>9.2} {:>9.2} {:>9.2} {:>5} {:>5} {:>7.2}x",
            r.name,
            r.median(),
            percentile(&r.us, 95.0),
            r.us.last().copied().unwrap_or(0.0),
            median_u32(&r.iterations),
            fail,
            r.median() / rows[r.reference].median()
        );
    }
    println!(
        "  (ratio: clarabel rows / the generated row of the same kind; breakdown rows / generated osc.tick)"
    );
}

fn main() {
    let (records, q0, v0) = record();
    let rows = solve_alone(&records);
    export_and_peers(&records, &rows);
    control_tick(&records, &q0, &v0);
}
