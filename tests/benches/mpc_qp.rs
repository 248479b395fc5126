//! Side-by-side timing of the MPC QP solvers on the QP sequence of the mode-switch scenario
//! (reduced model): the generated interior-point solver, Clarabel with in-place data updates
//! and OSQP warm-started, each on the same instances, with medians, p95 and ratios printed in
//! one run (ratios are against the generated solver).
//!
//! `cargo bench -p cassie-tests --bench mpc_qp` (release). Not a test: timings on shared
//! machines are noisy; the numbers go into notes, never into assertions.

use cassie_support::clarabel_backend::Limits;
use cassie_support::{ClarabelQp, IpmSolver, QpStructure, QpValues};
use osqp::{CscMatrix, Problem, Settings, Status};
use runtime::scenario::Scenario;
use std::borrow::Cow;
use std::path::Path;
use std::time::Instant;

/// At most this many QPs per instance are timed (the sequence is subsampled evenly).
const MAX_QPS: usize = 600;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    sorted[((p / 100.0 * n as f64).ceil() as usize).clamp(1, n) - 1]
}

struct Timing {
    name: &'static str,
    us: Vec<f64>,
    objective: Vec<f64>,
    failures: usize,
}

impl Timing {
    fn median(&self) -> f64 {
        percentile(&self.us, 50.0)
    }
}

fn time_clarabel(s: &'static QpStructure, qps: &[QpValues]) -> Timing {
    let mut solver = ClarabelQp::new(s, &qps[0], Limits::default()).expect("clarabel setup");
    let mut t = Timing {
        name: "clarabel (in-place update)",
        us: vec![],
        objective: vec![],
        failures: 0,
    };
    for v in qps {
        let start = Instant::now();
        let info = solver.solve(v).expect("clarabel solve");
        t.us.push(start.elapsed().as_secs_f64() * 1e6);
        t.objective.push(info.objective);
        t.failures += usize::from(!info.status.is_usable());
    }
    t
}

fn time_generated(mpc: &'static cassie_generated::mpc::Mpc, qps: &[QpValues]) -> Timing {
    let tables = cassie_generated::mpc::solver_tables(mpc).expect("generated tables");
    let mut solver =
        IpmSolver::with_limits(&mpc.structure, tables, Limits::default()).expect("ipm setup");
    let mut t = Timing {
        name: "generated IPM (this project)",
        us: vec![],
        objective: vec![],
        failures: 0,
    };
    for v in qps {
        let start = Instant::now();
        let info = solver.solve(v).expect("ipm solve");
        t.us.push(start.elapsed().as_secs_f64() * 1e6);
        t.objective.push(info.objective);
        t.failures += usize::from(!info.status.is_usable());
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

fn time_osqp(s: &'static QpStructure, qps: &[QpValues], eps: f64) -> Timing {
    let settings = Settings::default()
        .verbose(false)
        .eps_abs(eps)
        .eps_rel(eps)
        .polish(true)
        .warm_start(true)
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
    let mut t = Timing {
        name: "osqp 0.6 (warm start)",
        us: vec![],
        objective: vec![],
        failures: 0,
    };
    for v in qps {
        let (l, u) = bounds(s, v);
        let start = Instant::now();
        prob.update_P_A(
            csc(s.n, s.p_colptr, s.p_rowval, &v.p),
            csc(s.m, s.a_colptr, s.a_rowval, &v.a),
        );
        prob.update_lin_cost(&v.q);
        prob.update_bounds(&l, &u);
        let status = prob.solve();
        t.us.push(start.elapsed().as_secs_f64() * 1e6);
        match status {
            Status::Solved(sol) => t.objective.push(sol.obj_val()),
            other => {
                t.failures += 1;
                t.objective
                    .push(other.solution().map_or(f64::NAN, |sol| sol.obj_val()));
            }
        }
    }
    t
}

fn report(instance: &str, n: usize, m: usize, timings: &mut [Timing]) {
    for t in timings.iter_mut() {
        t.us.sort_by(f64::total_cmp);
    }
    let reference = timings[0].median();
    println!(
        "\n{instance}: n = {n}, m = {m}, {} QPs",
        timings[0].us.len()
    );
    println!(
        "  {:<30} {:>10} {:>10} {:>10} {:>9} {:>8} {:>12}",
        "solver", "median us", "p95 us", "max us", "failures", "ratio", "max |df|/|f|"
    );
    for t in timings.iter() {
        let rel = t
            .objective
            .iter()
            .zip(&timings[0].objective)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
            .fold(0.0, f64::max);
        println!(
            "  {:<30} {:>10.1} {:>10.1} {:>10.1} {:>9} {:>7.2}x {:>12.2e}",
            t.name,
            t.median(),
            percentile(&t.us, 95.0),
            t.us.last().copied().unwrap_or(0.0),
            t.failures,
            t.median() / reference,
            rel
        );
    }
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let sc = Scenario::load(&root.join("specs/scenarios/mode_switch.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let mut planner = runtime::lipm::start_planner(&sc).unwrap_or_else(|e| panic!("{e}"));
    planner.record_qps();
    let result = runtime::lipm::run_with(&sc, &mut planner, |_| {});
    println!(
        "mode_switch (lipm): {} ticks, {} MPC solves recorded; ratios are median / first row's median",
        result.log.records.len(),
        result.solves.len()
    );
    for (mpc, qps) in planner.take_recorded() {
        let stride = qps.len().div_ceil(MAX_QPS);
        let qps: Vec<QpValues> = qps.into_iter().step_by(stride).collect();
        let s = &mpc.structure;
        let mut timings = vec![
            time_generated(mpc, &qps),
            time_clarabel(s, &qps),
            time_osqp(s, &qps, 1e-5),
            time_osqp(s, &qps, 1e-6),
        ];
        timings[2].name = "osqp 0.6 warm, eps 1e-5";
        timings[3].name = "osqp 0.6 warm, eps 1e-6";
        report(s.name, s.n, s.m, &mut timings);
    }
}
