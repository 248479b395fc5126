//! The interior-point solver over generation-time KKT tables (`cassie_support::ipm`) agrees
//! with Clarabel on the generated MPC instances and on every public benchmark instance in
//! `assets/qp-benchmarks`, reports infeasible instances as such, and allocates nothing.
//!
//! Accuracy is measured on the original data, for both solvers, as
//! - relative objective difference `|f - f_clarabel| / max(1, |f_clarabel|) <= 1e-6`;
//! - primal residual: equality residual and inequality violation `<= 1e-6 max(1, |b|_inf)`
//!   (the benchmark families have `|h|` up to 100; the MPC's `b` is O(1), so there it is
//!   absolute);
//! - duality gap `|x'Px + q'x + b'z| / max(1, |f|) <= 1e-6` (primal minus dual objective);
//! - and, for completeness, stationarity `|Px + q + A'z|_inf <= 1e-6 max(1, scale)` with `scale`
//!   the largest of `|Px|, |q|, |A'z|`, and multipliers of inequality rows `>= -1e-9`.
//!
//! Both solvers stop at 1e-8 (relative feasibility, absolute or relative gap).

// Index loops mirror the formulation's subscripts.
#![allow(clippy::needless_range_loop)]

use cassie_codegen::kkt::{
    KktSymbolic, Ordering, QpPattern, dense_values, leak_dense_structure, reduced_form_stats,
};
use cassie_generated::mpc::{Mpc, STAND};
use cassie_support::Limits;
use cassie_support::QpSolver;
use cassie_support::active_set::{
    ActiveSetPath, ActiveSetSettings, ActiveSetSolver, FallbackReason,
};
use cassie_support::ipm::{IpmSettings, IpmSolver, KktTables};
use cassie_support::{ClarabelQp, QpStructure, QpValues, SolveStatus};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

const INPUTS_PER_INSTANCE: usize = 6;

fn instances() -> Vec<&'static Mpc> {
    std::iter::once(STAND)
        .chain(cassie_generated::mpc::step::INSTANCES.iter().copied())
        .collect()
}

/// The generated KKT tables of an instance (`generated/src/mpc/<spec>_solver.rs`).
fn generated_tables(mpc: &Mpc) -> &'static KktTables {
    cassie_generated::mpc::solver_tables(mpc)
        .unwrap_or_else(|| panic!("{}: no generated solver tables", mpc.structure.name))
}

/// KKT tables analysed at run time from a structure (benchmark families, random QPs).
fn tables_of(s: &'static QpStructure) -> &'static KktTables {
    KktSymbolic::analyse(&QpPattern::of(s))
        .unwrap_or_else(|e| panic!("{}: {e}", s.name))
        .leak(s.name)
}

#[path = "common/random_mpc.rs"]
mod random_mpc;
use random_mpc::scenario;

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Optimality measures of `(x, z)` on the original data.
#[derive(Debug, Clone, Copy)]
struct Quality {
    objective: f64,
    primal: f64,
    gap: f64,
    stationarity: f64,
    min_z: f64,
}

fn quality(s: &QpStructure, v: &QpValues, x: &[f64], z: &[f64]) -> Quality {
    let mut px = vec![0.0; s.n];
    let mut ax = vec![0.0; s.m];
    let mut atz = vec![0.0; s.n];
    for c in 0..s.n {
        for e in s.p_colptr[c]..s.p_colptr[c + 1] {
            let r = s.p_rowval[e];
            px[r] += v.p[e] * x[c];
            if r != c {
                px[c] += v.p[e] * x[r];
            }
        }
        for e in s.a_colptr[c]..s.a_colptr[c + 1] {
            let r = s.a_rowval[e];
            ax[r] += v.a[e] * x[c];
            atz[c] += v.a[e] * z[r];
        }
    }
    let xpx: f64 = (0..s.n).map(|i| x[i] * px[i]).sum();
    let qx: f64 = (0..s.n).map(|i| v.q[i] * x[i]).sum();
    let bz: f64 = (0..s.m).map(|i| v.b[i] * z[i]).sum();
    let objective = 0.5 * xpx + qx;
    let mut primal: f64 = 0.0;
    let mut min_z = f64::INFINITY;
    for i in 0..s.m {
        let r = ax[i] - v.b[i];
        if i < s.n_eq {
            primal = primal.max(r.abs());
        } else {
            primal = primal.max(r);
            min_z = min_z.min(z[i]);
        }
    }
    let stat: Vec<f64> = (0..s.n).map(|i| px[i] + v.q[i] + atz[i]).collect();
    let scale = inf_norm(&px).max(inf_norm(&v.q)).max(inf_norm(&atz));
    Quality {
        objective,
        primal: primal / inf_norm(&v.b).max(1.0),
        gap: (xpx + qx + bz).abs() / objective.abs().max(1.0),
        stationarity: inf_norm(&stat) / scale.max(1.0),
        min_z,
    }
}

/// Checks one instance: both solvers solved, the generated solver's solution meets every bound,
/// and the objectives agree. Returns (its iterations, Clarabel's, its quality, rel. objective
/// difference).
fn compare(
    tag: &str,
    s: &QpStructure,
    v: &QpValues,
    ipm: &mut dyn QpSolver,
    clarabel: &mut ClarabelQp,
    failures: &mut Vec<String>,
) -> (u32, u32, Quality, f64) {
    let ci = clarabel.solve(v).unwrap();
    let ii = ipm.solve(v).unwrap();
    let qc = quality(s, v, clarabel.x(), clarabel.z());
    let qi = quality(s, v, ipm.x(), ipm.z());
    let rel_obj = (qi.objective - qc.objective).abs() / qc.objective.abs().max(1.0);
    let mut check = |ok: bool, what: String| {
        if !ok {
            failures.push(format!("{tag}: {what}"));
        }
    };
    check(
        ci.status == SolveStatus::Solved,
        format!("Clarabel status {:?}", ci.status),
    );
    check(
        ii.status == SolveStatus::Solved,
        format!(
            "generated solver status {:?} after {} iterations",
            ii.status, ii.iterations
        ),
    );
    check(
        rel_obj <= 1e-6,
        format!(
            "objective {} vs Clarabel's {} (rel {rel_obj:.2e})",
            qi.objective, qc.objective
        ),
    );
    check(
        qi.primal <= 1e-6,
        format!("primal residual {:.2e}", qi.primal),
    );
    check(qi.gap <= 1e-6, format!("duality gap {:.2e}", qi.gap));
    check(
        qi.stationarity <= 1e-6,
        format!("stationarity {:.2e}", qi.stationarity),
    );
    check(
        qi.min_z >= -1e-9,
        format!("multiplier {:.2e} < 0", qi.min_z),
    );
    check(
        (ii.objective - qi.objective).abs() <= 1e-9 * qi.objective.abs().max(1.0),
        format!("reported objective {} != {}", ii.objective, qi.objective),
    );
    (ii.iterations, ci.iterations, qi, rel_obj)
}

/// Worst values over a set of solves, for the printed report.
#[derive(Default)]
struct Worst {
    rel_obj: f64,
    primal: f64,
    gap: f64,
    stationarity: f64,
    ipm_iters: Vec<u32>,
    clarabel_iters: Vec<u32>,
}

impl Worst {
    fn add(&mut self, (ii, ci, q, rel): (u32, u32, Quality, f64)) {
        self.rel_obj = self.rel_obj.max(rel);
        self.primal = self.primal.max(q.primal);
        self.gap = self.gap.max(q.gap);
        self.stationarity = self.stationarity.max(q.stationarity);
        self.ipm_iters.push(ii);
        self.clarabel_iters.push(ci);
    }
    fn report(&mut self, what: &str) {
        let stats = |v: &mut Vec<u32>| {
            v.sort_unstable();
            (v[0], v[v.len() / 2], v[v.len() - 1])
        };
        let (a, b, c) = stats(&mut self.ipm_iters);
        let (d, e, f) = stats(&mut self.clarabel_iters);
        println!(
            "{what}: {} solves; iterations IPM min/median/max {a}/{b}/{c}, Clarabel {d}/{e}/{f}; \
             worst rel. objective diff {:.1e}, primal {:.1e}, gap {:.1e}, stationarity {:.1e}",
            self.ipm_iters.len(),
            self.rel_obj,
            self.primal,
            self.gap,
            self.stationarity
        );
    }
}

#[test]
fn ordering_beats_natural_order_on_every_mpc_instance() {
    for mpc in instances() {
        let s = &mpc.structure;
        let pat = QpPattern::of(s);
        let chosen = KktSymbolic::analyse(&pat).unwrap();
        let natural = KktSymbolic::with_ordering(&pat, Ordering::Natural).unwrap();
        assert!(chosen.nnz_l() <= natural.nnz_l() && chosen.cost() <= natural.cost());
        let (nr, lr, fr) = reduced_form_stats(&pat);
        println!(
            "{:>18}: n {} m {} KKT {} | {}: nnz(L) {} flops {} | natural: nnz(L) {} | \
             reduced form: dim {nr} nnz(L) {lr} flops {fr}",
            s.name,
            s.n,
            s.m,
            s.n + s.m,
            chosen.ordering.name(),
            chosen.nnz_l(),
            chosen.factor_flops(),
            natural.nnz_l()
        );
    }
}

#[test]
fn matches_clarabel_on_the_mpc_instances() {
    let mut failures = Vec::new();
    let mut worst = Worst::default();
    for (ii, mpc) in instances().into_iter().enumerate() {
        let s = &mpc.structure;
        let mut rng = ChaCha8Rng::seed_from_u64(4242 + ii as u64);
        let first = scenario(mpc, &mut rng);
        let mut values = mpc.values(&first);
        let mut clarabel = ClarabelQp::new(s, &values, Limits::default()).unwrap();
        let mut ipm = IpmSolver::new(s, generated_tables(mpc)).unwrap();
        for trial in 0..INPUTS_PER_INSTANCE {
            if trial > 0 {
                (mpc.update)(&scenario(mpc, &mut rng), &mut values);
            }
            let tag = format!("{} trial {trial}", s.name);
            worst.add(compare(
                &tag,
                s,
                &values,
                &mut ipm,
                &mut clarabel,
                &mut failures,
            ));
        }
    }
    worst.report("MPC instances");
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// One benchmark instance: `min 0.5 x'Px + q'x  s.t.  G x <= h` with dense `P`, `G`.
type Bench = cassie_tests::qp_family::Instance;

/// The public benchmark instances, grouped by family (the `qp-family` command's loader).
fn benchmark_families() -> Vec<(String, Vec<Bench>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let families =
        cassie_tests::qp_family::load(&[cassie_tests::qp_family::default_benchmark_dir(&root)])
            .unwrap_or_else(|e| panic!("{e}"));
    let count: usize = families.iter().map(|(_, v)| v.len()).sum();
    assert!(
        count >= 30,
        "expected the 30 benchmark instances, found {count}"
    );
    families
}

/// The family's structure (union pattern of its instances) and tables, analysed at run time.
fn family_solver(family: &str, inst: &[Bench]) -> (&'static QpStructure, &'static KktTables) {
    cassie_tests::qp_family::family_solver(family, inst).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn matches_clarabel_on_every_benchmark_instance() {
    let mut failures = Vec::new();
    let mut total = 0;
    for (family, inst) in benchmark_families() {
        let (s, tables) = family_solver(&family, &inst);
        println!(
            "{family}: n {} m {} nnz(P) {} nnz(G) {}; KKT {}: nnz(L) {}",
            s.n,
            s.m,
            s.p_nnz(),
            s.a_nnz(),
            tables.ordering,
            tables.ldl.nnz_l()
        );
        let v0 = dense_values(s, &inst[0].p, &inst[0].q, &inst[0].g, &inst[0].h).unwrap();
        let mut clarabel = ClarabelQp::new(s, &v0, Limits::default()).unwrap();
        let mut ipm = IpmSolver::new(s, tables).unwrap();
        let mut worst = Worst::default();
        for b in &inst {
            let v = dense_values(s, &b.p, &b.q, &b.g, &b.h).unwrap();
            worst.add(compare(
                &b.name,
                s,
                &v,
                &mut ipm,
                &mut clarabel,
                &mut failures,
            ));
            total += 1;
        }
        worst.report(&family);
    }
    assert_eq!(total, 30);
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn contradictory_bounds_are_reported_primal_infeasible() {
    // MPC: make a reachability pair contradictory, |u - p| <= r becomes u - p <= r1 and
    // p - u <= -r1 - c (c > 0).
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    for (ii, mpc) in instances().into_iter().enumerate() {
        let s = &mpc.structure;
        let mut ipm = IpmSolver::new(s, generated_tables(mpc)).unwrap();
        let upper: Vec<usize> = (0..s.m)
            .filter(|&r| {
                s.row_names[r].starts_with("reachability.") && s.row_names[r].contains(".upper[")
            })
            .collect();
        assert!(!upper.is_empty());
        for trial in 0..2 {
            let mut values = mpc.values(&scenario(mpc, &mut rng));
            let row = upper[rng.random_range(0..upper.len())];
            let lower = row + 1;
            assert_eq!(
                s.row_names[lower],
                s.row_names[row].replace(".upper[", ".lower["),
                "reachability rows come in upper/lower pairs"
            );
            let r1 = rng.random_range(-0.5..0.5);
            values.b[row] = r1;
            values.b[lower] = -r1 - rng.random_range(1e-3..0.5);
            let info = ipm.solve(&values).unwrap();
            assert_eq!(
                info.status,
                SolveStatus::PrimalInfeasible,
                "{} (instance {ii}) trial {trial}: row {}",
                s.name,
                s.row_names[row]
            );
            assert!(
                ipm.infeasible_constraints()
                    .contains(&"constraints.reachability"),
                "{}: certificate names {:?}",
                s.name,
                ipm.infeasible_constraints()
            );
        }
    }
    // Benchmark families: a pair of opposite rows of G with h_i + h_j < 0.
    for (family, inst) in benchmark_families() {
        let (s, tables) = family_solver(&family, &inst);
        let mut ipm = IpmSolver::new(s, tables).unwrap();
        let g = &inst[0].g;
        let pairs: Vec<(usize, usize)> = (0..s.m)
            .flat_map(|i| (i + 1..s.m).map(move |j| (i, j)))
            .filter(|&(i, j)| {
                (0..s.n).all(|c| g[i][c] == -g[j][c]) && g[i].iter().any(|&x| x != 0.0)
            })
            .collect();
        assert!(!pairs.is_empty(), "{family}: no opposite rows");
        for b in inst.iter().take(3) {
            let (i, j) = pairs[rng.random_range(0..pairs.len())];
            let mut h = b.h.clone();
            h[i] = rng.random_range(-1.0..1.0);
            h[j] = -h[i] - rng.random_range(1e-3..1.0);
            let v = dense_values(s, &b.p, &b.q, &b.g, &h).unwrap();
            let info = ipm.solve(&v).unwrap();
            assert_eq!(info.status, SolveStatus::PrimalInfeasible, "{}", b.name);
        }
    }
    // Random small QPs with a contradictory box on one variable.
    for trial in 0..20 {
        let n = rng.random_range(2..8);
        let m = rng.random_range(2..10);
        let f: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let p: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| (0..n).map(|k| f[k][i] * f[k][j]).sum())
                    .collect()
            })
            .collect();
        let mut g: Vec<Vec<f64>> = (0..m)
            .map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let mut h: Vec<f64> = (0..m).map(|_| rng.random_range(0.1..2.0)).collect();
        let k = rng.random_range(0..n);
        let mut e = vec![0.0; n];
        e[k] = 1.0;
        g.push(e.clone());
        e[k] = -1.0;
        g.push(e);
        let lo = rng.random_range(-2.0..2.0);
        h.push(lo - rng.random_range(1e-2..1.0)); // x_k <= lo - c
        h.push(-lo); // x_k >= lo
        let q: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let s = leak_dense_structure(&format!("random{trial}"), 0, &[&p], &[&g]).unwrap();
        let mut ipm = IpmSolver::new(s, tables_of(s)).unwrap();
        let v = dense_values(s, &p, &q, &g, &h).unwrap();
        let info = ipm.solve(&v).unwrap();
        assert_eq!(info.status, SolveStatus::PrimalInfeasible, "trial {trial}");
        // The certificate: A'z ~ 0, b'z < 0, z >= 0.
        let z = ipm.z();
        let bz: f64 = (0..s.m).map(|i| v.b[i] * z[i]).sum();
        assert!(bz < 0.0 && z.iter().all(|&zi| zi >= -1e-9), "trial {trial}");
        // And an equality-constrained variant: x_k = lo fixed, x_k <= lo - c.
        let s_eq =
            leak_dense_structure(&format!("random_eq{trial}"), 1, &[&p], &[&g[m..]]).unwrap();
        let mut ipm = IpmSolver::new(s_eq, tables_of(s_eq)).unwrap();
        let mut geq = g[m..].to_vec();
        geq.swap(0, 1);
        let v = dense_values(s_eq, &p, &q, &geq, &[-lo, lo - 0.1]).unwrap();
        let info = ipm.solve(&v).unwrap();
        assert_eq!(
            info.status,
            SolveStatus::PrimalInfeasible,
            "eq trial {trial}"
        );
    }
}

#[test]
fn unbounded_problems_are_reported_dual_infeasible() {
    // min x0^2 - x1 s.t. x0 <= 1, x0 + ... (x1 unbounded above, no row limits it).
    let p = vec![vec![2.0, 0.0], vec![0.0, 0.0]];
    let g = vec![vec![1.0, 0.0], vec![-1.0, 0.0], vec![0.0, -1.0]];
    let s = leak_dense_structure("unbounded", 0, &[&p], &[&g]).unwrap();
    let mut ipm = IpmSolver::new(s, tables_of(s)).unwrap();
    let v = dense_values(s, &p, &[0.0, -1.0], &g, &[1.0, 1.0, 0.0]).unwrap();
    let info = ipm.solve(&v).unwrap();
    assert_eq!(info.status, SolveStatus::DualInfeasible);
    // Certificate: P x = 0, A x <= 0, q'x < 0.
    let x = ipm.x();
    assert!(x[1] > 0.0 && x[0].abs() <= 1e-6 * x[1]);
}

#[test]
fn generated_tables_are_the_analysis_of_their_structure() {
    for mpc in instances() {
        let s = &mpc.structure;
        let t = generated_tables(mpc);
        t.validate(s).unwrap();
        let sym = KktSymbolic::analyse(&QpPattern::of(s)).unwrap();
        assert_eq!(t.qp_name, s.name);
        assert_eq!(t.ordering, sym.ordering.name());
        assert_eq!(t.perm, sym.perm, "{}", s.name);
        assert_eq!(t.ldl.l_rowind, sym.l_rowind, "{}", s.name);
        assert_eq!(t.ldl.upd_target, sym.upd_target, "{}", s.name);
        assert_eq!(t.ldl.k_pos, sym.k_pos, "{}", s.name);
        assert_eq!((t.p_map, t.a_map), (&sym.p_map[..], &sym.a_map[..]));
    }
}

#[test]
fn tables_of_another_structure_are_rejected() {
    let stand = &STAND.structure;
    let step = cassie_generated::mpc::step::INSTANCES[0];
    let err = IpmSolver::new(stand, generated_tables(step)).unwrap_err();
    assert!(err.to_string().contains("tables"), "{err}");
    let values = STAND.values(&STAND.default_input());
    let mut ipm = IpmSolver::new(stand, generated_tables(STAND)).unwrap();
    let mut bad = values.clone();
    bad.q[3] = f64::NAN;
    assert!(ipm.solve(&bad).is_err());
    assert_eq!(ipm.solve(&values).unwrap().status, SolveStatus::Solved);
}

// Allocation counting: the same instrument as no_alloc.rs.
#[path = "common/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations_in;

#[test]
fn the_solve_allocates_nothing() {
    let n = allocations_in(|| {
        let v: Vec<u64> = Vec::with_capacity(16);
        std::hint::black_box(&v);
    });
    assert!(
        n >= 1,
        "the counting allocator saw {n} allocations of a Vec"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for mpc in instances() {
        let s = &mpc.structure;
        let mut ipm = IpmSolver::new(s, generated_tables(mpc)).unwrap();
        let a = mpc.values(&scenario(mpc, &mut rng));
        let mut b = mpc.values(&scenario(mpc, &mut rng));
        // An infeasible variant exercises the other exits.
        b.b[s.m - 1] = -1e3;
        b.b[s.m - 2] = -1e3;
        let mut statuses = Vec::with_capacity(8);
        let count = allocations_in(|| {
            for v in [&a, &b] {
                let info = ipm.solve(v).unwrap();
                statuses.push(info.status);
            }
        });
        assert_eq!(count, 0, "{}: solve made {count} heap allocations", s.name);
        assert_eq!(statuses[0], SolveStatus::Solved, "{}", s.name);
        // Warm-started: the warm path, and its cold retry on the infeasible variant.
        ipm.set_settings(IpmSettings {
            warm_start: true,
            ..IpmSettings::default()
        });
        ipm.solve(&a).unwrap();
        let count = allocations_in(|| {
            for v in [&a, &b, &a] {
                let info = ipm.solve(v).unwrap();
                statuses.push(info.status);
            }
        });
        assert_eq!(count, 0, "{}: warm solves allocated {count} times", s.name);
        assert_eq!(
            statuses[statuses.len() - 1],
            SolveStatus::Solved,
            "{}",
            s.name
        );
        // And with iterative refinement on every solve.
        ipm.set_settings(IpmSettings {
            refine_always: true,
            ..IpmSettings::default()
        });
        let count = allocations_in(|| {
            let info = ipm.solve(&a).unwrap();
            statuses.push(info.status);
        });
        assert_eq!(
            count, 0,
            "{}: refined solve allocated {count} times",
            s.name
        );
        assert!(ipm.stats().refine_steps > 0);
    }
}

/// Median wall time of the STAND QP over repeated solves, IPM vs Clarabel, printed (no timed
/// assertion). 1000 solves in an optimised build (`--release`), a few otherwise.
#[test]
fn timing_of_the_stand_qp() {
    let solves = if cfg!(debug_assertions) { 20 } else { 1000 };
    let s = &STAND.structure;
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let inputs: Vec<QpValues> = (0..50)
        .map(|_| STAND.values(&scenario(STAND, &mut rng)))
        .collect();
    let mut ipm = IpmSolver::new(s, generated_tables(STAND)).unwrap();
    let mut clarabel = ClarabelQp::new(s, &inputs[0], Limits::default()).unwrap();
    let (mut ti, mut tc, mut iters) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..solves {
        let v = &inputs[k % inputs.len()];
        let t = std::time::Instant::now();
        let info = ipm.solve(v).unwrap();
        ti.push(t.elapsed().as_secs_f64());
        iters.push(info.iterations);
        let t = std::time::Instant::now();
        clarabel.solve(v).unwrap();
        tc.push(t.elapsed().as_secs_f64());
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[v.len() * 95 / 100])
    };
    let ((mi, pi), (mc, pc)) = (med(&mut ti), med(&mut tc));
    iters.sort_unstable();
    println!(
        "STAND QP, {solves} solves ({} build): IPM median {:.1} us (p95 {:.1} us, median {} \
         iterations), Clarabel median {:.1} us (p95 {:.1} us); ratio {:.1}x",
        if cfg!(debug_assertions) {
            "test profile"
        } else {
            "release"
        },
        mi * 1e6,
        pi * 1e6,
        iters[iters.len() / 2],
        mc * 1e6,
        pc * 1e6,
        mc / mi
    );
}

/// Every MPC and benchmark instance under other settings: with refinement always on
/// (Clarabel's policy), and with a regularisation too small to go unrefined (1e-11: without
/// refinement four instances miss the tolerances), where the solver must switch refinement on
/// by itself. Returns how many solves switched.
fn all_instances_with(st: IpmSettings) -> (Vec<String>, usize) {
    let mut failures = Vec::new();
    let mut switched = 0;
    for (ii, mpc) in instances().into_iter().enumerate() {
        let s = &mpc.structure;
        let mut rng = ChaCha8Rng::seed_from_u64(4242 + ii as u64);
        let mut values = mpc.values(&scenario(mpc, &mut rng));
        let mut clarabel = ClarabelQp::new(s, &values, Limits::default()).unwrap();
        let mut ipm = IpmSolver::with_settings(s, generated_tables(mpc), st).unwrap();
        for trial in 0..INPUTS_PER_INSTANCE {
            if trial > 0 {
                (mpc.update)(&scenario(mpc, &mut rng), &mut values);
            }
            let tag = format!("{} trial {trial}", s.name);
            compare(&tag, s, &values, &mut ipm, &mut clarabel, &mut failures);
            switched += usize::from(ipm.stats().refined);
        }
    }
    for (family, inst) in benchmark_families() {
        let (s, tables) = family_solver(&family, &inst);
        let v0 = dense_values(s, &inst[0].p, &inst[0].q, &inst[0].g, &inst[0].h).unwrap();
        let mut clarabel = ClarabelQp::new(s, &v0, Limits::default()).unwrap();
        let mut ipm = IpmSolver::with_settings(s, tables, st).unwrap();
        for b in &inst {
            let v = dense_values(s, &b.p, &b.q, &b.g, &b.h).unwrap();
            compare(&b.name, s, &v, &mut ipm, &mut clarabel, &mut failures);
            switched += usize::from(ipm.stats().refined);
        }
    }
    (failures, switched)
}

#[test]
fn refinement_is_switched_on_when_an_iteration_fails() {
    let (failures, switched) = all_instances_with(IpmSettings {
        static_reg: 1e-11,
        ..IpmSettings::default()
    });
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(
        switched > 0,
        "no solve needed refinement: the test lost its point"
    );
    let (failures, switched) = all_instances_with(IpmSettings {
        refine_always: true,
        ..IpmSettings::default()
    });
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert_eq!(switched, 84);
}

#[test]
fn iteration_cap_and_time_budget_are_typed_outcomes() {
    let s = &STAND.structure;
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let values = STAND.values(&scenario(STAND, &mut rng));
    let limits = |max_iter, time_limit_s| Limits {
        max_iter,
        time_limit_s,
        tol: 1e-8,
    };
    let mut ipm =
        IpmSolver::with_limits(s, generated_tables(STAND), limits(3, f64::INFINITY)).unwrap();
    let info = ipm.solve(&values).unwrap();
    assert_eq!(
        (info.status, info.iterations),
        (SolveStatus::MaxIterations, 3)
    );
    ipm.set_settings(limits(100, 0.0).into());
    let info = ipm.solve(&values).unwrap();
    assert_eq!((info.status, info.iterations), (SolveStatus::TimeLimit, 0));
    // A gap tolerance no iterate meets (the gap can reach exactly 0), but the reduced one:
    // AlmostSolved at the iteration cap.
    let mut st: IpmSettings = limits(100, f64::INFINITY).into();
    st.tol_gap_abs = -1.0;
    st.tol_gap_rel = -1.0;
    st.max_iter = 30;
    ipm.set_settings(st);
    let info = ipm.solve(&values).unwrap();
    assert_eq!(
        info.status,
        SolveStatus::AlmostSolved,
        "{info:?} {:?}",
        ipm.stats()
    );
    ipm.set_settings(IpmSettings::default());
    assert_eq!(ipm.solve(&values).unwrap().status, SolveStatus::Solved);
}

// ---------------------------------------------------------------------------------------------
// Property tests on random instances of each structure (fixed seeds, so a failure reproduces).

/// Random MPC parameters: every instance, solved cold and as a warm-started sequence (each
/// draw a small drift of the previous one, as between two 200 Hz solves, with an occasional
/// fresh draw as a jump), matches Clarabel to the 1e-6 bounds; warm starting changes neither
/// status nor solution beyond the tolerance.
#[test]
fn property_random_mpc_parameters_cold_and_warm() {
    let mut failures = Vec::new();
    let (mut warm_used, mut warm_iters) = (0, 0);
    for (ii, mpc) in instances().into_iter().enumerate() {
        let s = &mpc.structure;
        let mut rng = ChaCha8Rng::seed_from_u64(0x5eed + ii as u64);
        let mut input = scenario(mpc, &mut rng);
        let mut values = mpc.values(&input);
        let mut clarabel = ClarabelQp::new(s, &values, Limits::default()).unwrap();
        let mut cold = IpmSolver::new(s, generated_tables(mpc)).unwrap();
        let mut warm = IpmSolver::with_settings(
            s,
            generated_tables(mpc),
            IpmSettings {
                warm_start: true,
                ..IpmSettings::default()
            },
        )
        .unwrap();
        for trial in 0..4 {
            if trial == 3 {
                input = scenario(mpc, &mut rng);
            } else if trial > 0 {
                // Drift: the state moves a little, the references shift with it.
                for x in &mut input.x0 {
                    *x += rng.random_range(-0.01..0.01);
                }
            }
            (mpc.update)(&input, &mut values);
            let tag = format!("{} draw {trial}", s.name);
            compare(&tag, s, &values, &mut cold, &mut clarabel, &mut failures);
            let (iw, _, _, _) = compare(
                &format!("{tag} (warm)"),
                s,
                &values,
                &mut warm,
                &mut clarabel,
                &mut failures,
            );
            if trial > 0 && warm.stats().warm_started {
                warm_used += 1;
                warm_iters += iw;
            }
            let dx = cold
                .x()
                .iter()
                .zip(warm.x())
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            if dx > 1e-3 * inf_norm(cold.x()).max(1.0) {
                failures.push(format!("{tag}: warm and cold solutions differ by {dx:.1e}"));
            }
        }
    }
    println!("{warm_used} draws solved from a warm start, {warm_iters} iterations in total");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // The drifts are small: most must have been solved warm (else the warm path went untested).
    assert!(
        warm_used >= 18,
        "only {warm_used} of 27 draws were solved warm"
    );
}

/// Random MPC parameters with one random hard constraint made contradictory (a reachability
/// upper/lower pair, x or y, any node): always reported primal infeasible, cold and warm (the
/// warm solver has just solved a feasible draw), with a certificate naming reachability.
#[test]
fn property_random_infeasible_mpc_instances_are_reported() {
    for (ii, mpc) in instances().into_iter().enumerate() {
        let s = &mpc.structure;
        let mut rng = ChaCha8Rng::seed_from_u64(0xbad + ii as u64);
        let upper: Vec<usize> = (0..s.m)
            .filter(|&r| {
                s.row_names[r].starts_with("reachability.") && s.row_names[r].contains(".upper[")
            })
            .collect();
        let mut warm = IpmSolver::with_settings(
            s,
            generated_tables(mpc),
            IpmSettings {
                warm_start: true,
                ..IpmSettings::default()
            },
        )
        .unwrap();
        for trial in 0..3 {
            let mut values = mpc.values(&scenario(mpc, &mut rng));
            assert_eq!(warm.solve(&values).unwrap().status, SolveStatus::Solved);
            let row = upper[rng.random_range(0..upper.len())];
            let r1 = rng.random_range(-0.5..0.5);
            values.b[row] = r1;
            values.b[row + 1] = -r1 - rng.random_range(1e-3..0.5);
            let info = warm.solve(&values).unwrap();
            assert_eq!(
                info.status,
                SolveStatus::PrimalInfeasible,
                "{} trial {trial}: {}",
                s.name,
                s.row_names[row]
            );
            assert!(
                warm.infeasible_constraints()
                    .contains(&"constraints.reachability"),
                "{}: {:?}",
                s.name,
                warm.infeasible_constraints()
            );
        }
    }
}

/// Random perturbations of the benchmark families (values only, the family's pattern kept):
/// `q`, `h` and the stored entries of `G` perturbed, `P` made larger by a random non-negative
/// diagonal (stays positive semidefinite). Feasible ones match Clarabel; ones with a pair of
/// opposite rows made contradictory are reported primal infeasible.
#[test]
fn property_random_family_perturbations() {
    let mut failures = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0xfa11);
    for (family, inst) in benchmark_families() {
        let (s, tables) = family_solver(&family, &inst);
        let v0 = dense_values(s, &inst[0].p, &inst[0].q, &inst[0].g, &inst[0].h).unwrap();
        let mut clarabel = ClarabelQp::new(s, &v0, Limits::default()).unwrap();
        let mut ipm = IpmSolver::new(s, tables).unwrap();
        let g0 = &inst[0].g;
        let pairs: Vec<(usize, usize)> = (0..s.m)
            .flat_map(|i| (i + 1..s.m).map(move |j| (i, j)))
            .filter(|&(i, j)| {
                (0..s.n).all(|c| g0[i][c] == -g0[j][c]) && g0[i].iter().any(|&x| x != 0.0)
            })
            .collect();
        for trial in 0..6 {
            let b = &inst[rng.random_range(0..inst.len())];
            let mut p = b.p.clone();
            for (k, row) in p.iter_mut().enumerate() {
                row[k] += rng.random_range(0.0..0.1) * row[k].abs().max(1e-3);
            }
            let q: Vec<f64> =
                b.q.iter()
                    .map(|x| x * rng.random_range(0.8..1.2) + rng.random_range(-0.1..0.1))
                    .collect();
            let g: Vec<Vec<f64>> =
                b.g.iter()
                    .map(|r| r.iter().map(|x| x * rng.random_range(0.95..1.05)).collect())
                    .collect();
            // Slack added to h keeps the perturbed instance feasible (the original is).
            let h: Vec<f64> =
                b.h.iter()
                    .map(|x| x + rng.random_range(0.0..0.05))
                    .collect();
            let v = dense_values(s, &p, &q, &g, &h).unwrap();
            compare(
                &format!("{family} perturbed {trial}"),
                s,
                &v,
                &mut ipm,
                &mut clarabel,
                &mut failures,
            );
            if !pairs.is_empty() {
                // The same perturbation made infeasible: opposite rows (of the unperturbed G)
                // with h_i + h_j < 0.
                let (i, j) = pairs[rng.random_range(0..pairs.len())];
                let mut h = h.clone();
                h[i] = rng.random_range(-1.0..1.0);
                h[j] = -h[i] - rng.random_range(1e-3..1.0);
                let v = dense_values(s, &p, &q, &b.g, &h).unwrap();
                let status = ipm.solve(&v).unwrap().status;
                if status != SolveStatus::PrimalInfeasible {
                    failures.push(format!("{family} infeasible {trial}: {status:?}"));
                }
            }
        }
        assert!(
            !pairs.is_empty(),
            "{family}: no opposite rows to contradict"
        );
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

// ---------------------------------------------------------------------------------------------
// The active-set solver (`cassie_support::active_set`), the runtime's default MPC solver: the
// same accuracy bounds, on the same instances, cold and warm; infeasibility through its
// interior-point fallback.

fn active_set(s: &'static QpStructure, tables: &'static KktTables, warm: bool) -> ActiveSetSolver {
    ActiveSetSolver::with_settings(
        s,
        tables,
        ActiveSetSettings {
            warm_start: warm,
            ..ActiveSetSettings::default()
        },
        IpmSettings {
            warm_start: warm,
            ..IpmSettings::default()
        },
    )
    .unwrap()
}

/// Random MPC parameters, cold and as a drifting warm sequence (as in
/// `property_random_mpc_parameters_cold_and_warm`): every solve matches Clarabel to the 1e-6
/// bounds, and the drifts are solved by the active-set iteration itself, not its fallback,
/// mostly from the previous working set in one or two factorisations.
#[test]
fn active_set_matches_clarabel_on_random_mpc_parameters_cold_and_warm() {
    let mut failures = Vec::new();
    let (mut drifts, mut drift_active_set, mut drift_factorizations) = (0, 0, 0);
    let mut worst = Worst::default();
    for (ii, mpc) in instances().into_iter().enumerate() {
        let s = &mpc.structure;
        let tables = generated_tables(mpc);
        let mut rng = ChaCha8Rng::seed_from_u64(0xac7 + ii as u64);
        let mut input = scenario(mpc, &mut rng);
        let mut values = mpc.values(&input);
        let mut clarabel = ClarabelQp::new(s, &values, Limits::default()).unwrap();
        let mut cold = active_set(s, tables, false);
        let mut warm = active_set(s, tables, true);
        for trial in 0..8 {
            if trial % 4 == 0 {
                input = scenario(mpc, &mut rng);
            } else {
                for x in &mut input.x0 {
                    *x += rng.random_range(-0.01..0.01);
                }
            }
            (mpc.update)(&input, &mut values);
            let tag = format!("{} draw {trial}", s.name);
            worst.add(compare(
                &tag,
                s,
                &values,
                &mut cold,
                &mut clarabel,
                &mut failures,
            ));
            compare(
                &format!("{tag} (warm)"),
                s,
                &values,
                &mut warm,
                &mut clarabel,
                &mut failures,
            );
            if trial % 4 != 0 {
                drifts += 1;
                let st = warm.stats();
                if st.path == ActiveSetPath::ActiveSet && st.warm_started {
                    drift_active_set += 1;
                    drift_factorizations += st.factorizations;
                }
            }
        }
    }
    worst.report("active set, MPC instances (cold)");
    println!(
        "{drift_active_set} of {drifts} drifts solved warm by the active set, \
         {drift_factorizations} factorisations in total"
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(
        drift_active_set * 10 >= drifts * 9,
        "only {drift_active_set} of {drifts} drifts were solved warm by the active set"
    );
    assert!(
        drift_factorizations <= 2 * drift_active_set,
        "{drift_factorizations} factorisations for {drift_active_set} warm drifts"
    );
}

#[test]
fn active_set_matches_clarabel_on_every_benchmark_instance() {
    let mut failures = Vec::new();
    let mut by_active_set = 0;
    let mut total = 0;
    for (family, inst) in benchmark_families() {
        let (s, tables) = family_solver(&family, &inst);
        let v0 = dense_values(s, &inst[0].p, &inst[0].q, &inst[0].g, &inst[0].h).unwrap();
        let mut clarabel = ClarabelQp::new(s, &v0, Limits::default()).unwrap();
        // Cold, then the family in order as a warm sequence.
        for warm in [false, true] {
            let mut solver = active_set(s, tables, warm);
            let mut worst = Worst::default();
            for b in &inst {
                let v = dense_values(s, &b.p, &b.q, &b.g, &b.h).unwrap();
                let tag = format!("{} ({})", b.name, if warm { "warm" } else { "cold" });
                worst.add(compare(
                    &tag,
                    s,
                    &v,
                    &mut solver,
                    &mut clarabel,
                    &mut failures,
                ));
                by_active_set += usize::from(solver.stats().path == ActiveSetPath::ActiveSet);
                total += 1;
            }
            worst.report(&format!("active set, {family}, warm {warm}"));
        }
    }
    println!("{by_active_set} of {total} solves ended in the active-set iteration");
    assert_eq!(total, 60);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(
        by_active_set * 2 >= total,
        "only {by_active_set} of {total} solves avoided the fallback"
    );
}

/// Infeasible instances, cold and right after a feasible warm solve: the active-set iteration
/// cannot certify infeasibility, its fallback does, so the status and the certificate are the
/// interior-point solver's.
#[test]
fn active_set_reports_infeasible_instances() {
    let mut rng = ChaCha8Rng::seed_from_u64(0xdead);
    for mpc in instances() {
        let s = &mpc.structure;
        let upper: Vec<usize> = (0..s.m)
            .filter(|&r| {
                s.row_names[r].starts_with("reachability.") && s.row_names[r].contains(".upper[")
            })
            .collect();
        for warm in [false, true] {
            let mut solver = active_set(s, generated_tables(mpc), warm);
            for trial in 0..2 {
                let mut values = mpc.values(&scenario(mpc, &mut rng));
                assert_eq!(solver.solve(&values).unwrap().status, SolveStatus::Solved);
                let row = upper[rng.random_range(0..upper.len())];
                let r1 = rng.random_range(-0.5..0.5);
                values.b[row] = r1;
                values.b[row + 1] = -r1 - rng.random_range(1e-3..0.5);
                let info = solver.solve(&values).unwrap();
                let tag = format!("{} warm {warm} trial {trial}", s.name);
                assert_eq!(info.status, SolveStatus::PrimalInfeasible, "{tag}");
                assert_eq!(solver.stats().path, ActiveSetPath::Fallback, "{tag}");
                assert!(
                    solver
                        .infeasible_constraints()
                        .contains(&"constraints.reachability"),
                    "{tag}: {:?}",
                    solver.infeasible_constraints()
                );
            }
        }
    }
    // Unbounded: dual infeasible.
    let p = vec![vec![2.0, 0.0], vec![0.0, 0.0]];
    let g = vec![vec![1.0, 0.0], vec![-1.0, 0.0], vec![0.0, -1.0]];
    let s = leak_dense_structure("unbounded_as", 0, &[&p], &[&g]).unwrap();
    let mut solver = active_set(s, tables_of(s), false);
    let v = dense_values(s, &p, &[0.0, -1.0], &g, &[1.0, 1.0, 0.0]).unwrap();
    assert_eq!(
        solver.solve(&v).unwrap().status,
        SolveStatus::DualInfeasible
    );
}

/// The QP sequence of a closed loop (the reduced-model mode-switch run, recorded), solved in
/// order as the runtime does (warm, with the horizon-shift hints): every 10th QP against
/// Clarabel to the 1e-6 bounds, and at most 5 % of the solves handed to the fallback. Every
/// 10th QP is also solved cold (equality rows only), where the all-at-once adds of the plain
/// primal-dual iteration fell back on 47 % of the STAND QPs: at most 3 % may now.
#[test]
fn active_set_on_the_recorded_mode_switch_sequence() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let sc =
        cassie_scenario::scenario::Scenario::load(&root.join("specs/scenarios/mode_switch.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
    let mut planner = cassie_sim::lipm::start_planner(&sc).unwrap_or_else(|e| panic!("{e}"));
    planner.record_qps();
    cassie_sim::lipm::run_with(&sc, &mut planner, |_| {}).unwrap_or_else(|e| panic!("{e}"));
    let mut failures = Vec::new();
    let (mut solves, mut fallbacks, mut shifts) = (0usize, 0usize, 0usize);
    let (mut warm_fallbacks, mut fallback_iterations) = (0usize, 0u32);
    let (mut cold_solves, mut cold_fallbacks) = (0usize, 0usize);
    for (mpc, qps) in planner.take_recorded() {
        let s = &mpc.structure;
        let mut solver = active_set(s, generated_tables(mpc), true);
        let mut clarabel = ClarabelQp::new(s, &qps[0].values, Limits::default()).unwrap();
        let mut worst = Worst::default();
        for (k, r) in qps.iter().enumerate() {
            if r.horizon_shift {
                solver.shift_horizon();
                shifts += 1;
            }
            if k % 10 == 0 {
                let tag = format!("{} solve {k}", s.name);
                worst.add(compare(
                    &tag,
                    s,
                    &r.values,
                    &mut solver,
                    &mut clarabel,
                    &mut failures,
                ));
            } else {
                let info = solver.solve(&r.values).unwrap();
                if info.status != SolveStatus::Solved {
                    failures.push(format!("{} solve {k}: {:?}", s.name, info.status));
                }
            }
            solves += 1;
            if solver.stats().path == ActiveSetPath::Fallback {
                fallbacks += 1;
                // Started from the previous solution the active set handed over.
                warm_fallbacks += usize::from(solver.fallback().stats().warm_started);
                fallback_iterations += solver.stats().fallback_iterations;
            }
        }
        worst.report(&format!("active set, recorded {}", s.name));
        let mut cold = active_set(s, generated_tables(mpc), false);
        let mut worst = Worst::default();
        for (k, r) in qps.iter().enumerate().step_by(10) {
            let tag = format!("{} cold solve {k}", s.name);
            worst.add(compare(
                &tag,
                s,
                &r.values,
                &mut cold,
                &mut clarabel,
                &mut failures,
            ));
            cold_solves += 1;
            cold_fallbacks += usize::from(cold.stats().path == ActiveSetPath::Fallback);
        }
        worst.report(&format!("active set, recorded {} cold", s.name));
    }
    println!(
        "{solves} solves, {shifts} horizon shifts, {fallbacks} fallbacks ({warm_fallbacks} \
         warm-started, {fallback_iterations} IPM iterations)"
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // (The standing MPC's horizon is continuous while standing; shifts come from stepping: 12
    // steps since the monitor holds the capture point, 48 shifts.)
    assert!(
        solves > 3000 && shifts > 40,
        "{solves} solves, {shifts} shifts"
    );
    assert!(
        fallbacks * 20 <= solves,
        "{fallbacks} of {solves} solves fell back to the interior-point solver"
    );
    assert!(
        warm_fallbacks * 2 >= fallbacks,
        "only {warm_fallbacks} of {fallbacks} fallbacks were warm-started"
    );
    println!("cold: {cold_fallbacks} of {cold_solves} solves fell back");
    assert!(
        cold_fallbacks * 100 <= 3 * cold_solves,
        "cold: {cold_fallbacks} of {cold_solves} solves fell back to the interior-point solver"
    );
}

#[test]
fn the_active_set_solve_allocates_nothing() {
    let mut rng = ChaCha8Rng::seed_from_u64(55);
    for mpc in instances() {
        let s = &mpc.structure;
        let mut solver = active_set(s, generated_tables(mpc), true);
        let a = mpc.values(&scenario(mpc, &mut rng));
        // An infeasible variant (a contradictory reachability pair) exercises the fallback.
        let mut b = a.clone();
        let row = (0..s.m)
            .find(|&r| s.row_names[r].starts_with("reachability.x.upper["))
            .unwrap();
        b.b[row] = 0.1;
        b.b[row + 1] = -0.2;
        solver.solve(&a).unwrap();
        let mut statuses = Vec::with_capacity(8);
        let mut paths = Vec::with_capacity(8);
        let count = allocations_in(|| {
            for v in [&a, &b, &a] {
                solver.shift_horizon();
                statuses.push(solver.solve(v).unwrap().status);
                paths.push(solver.stats().path);
            }
        });
        assert_eq!(count, 0, "{}: solves allocated {count} times", s.name);
        assert_eq!(statuses[0], SolveStatus::Solved, "{}", s.name);
        assert_eq!(statuses[1], SolveStatus::PrimalInfeasible, "{}", s.name);
        assert_eq!(paths[1], ActiveSetPath::Fallback, "{}", s.name);
        assert_eq!(statuses[2], SolveStatus::Solved, "{}", s.name);
    }
}

/// A warm solve keeps the last factor only when the matrix is bitwise the one it factored
/// (same working set, `P` and `A`): a new cost or right-hand side keeps it, one changed entry
/// of `A` in the working set refactors; every solve matches Clarabel to the 1e-6 bound.
#[test]
fn active_set_keeps_its_factor_only_for_the_same_matrix() {
    let s = &STAND.structure;
    let mut rng = ChaCha8Rng::seed_from_u64(0xfac7);
    let mut values = STAND.values(&scenario(STAND, &mut rng));
    let mut solver = active_set(s, generated_tables(STAND), true);
    let mut clarabel = ClarabelQp::new(s, &values, Limits::default()).unwrap();
    let mut check = |solver: &mut ActiveSetSolver, v: &QpValues, tag: &str| {
        let info = solver.solve(v).unwrap();
        let reference = clarabel.solve(v).unwrap().objective;
        let rel = (info.objective - reference).abs() / reference.abs().max(1.0);
        assert!(
            rel < 1e-6,
            "{tag}: objective {} vs {reference}",
            info.objective
        );
        assert_eq!(solver.stats().path, ActiveSetPath::ActiveSet, "{tag}");
        solver.stats().factor_reused
    };
    assert!(!check(&mut solver, &values, "first"), "nothing to keep yet");
    let x = solver.x().to_vec();
    assert!(check(&mut solver, &values, "same QP"));
    assert_eq!(
        solver.x(),
        &x[..],
        "the same factor gives the same solution"
    );
    for q in &mut values.q {
        *q *= 1.0 + 1e-6;
    }
    // The warm start's first working set is the one the last solve ended (and factored) in.
    assert!(check(&mut solver, &values, "new cost"));
    // One entry of an equality row (always in the working set).
    let e = (0..s.a_nnz()).find(|&e| s.a_rowval[e] < s.n_eq && values.a[e] != 0.0);
    let e = e.expect("an equality row with an entry");
    values.a[e] *= 1.0 + 1e-3;
    assert!(!check(&mut solver, &values, "changed A"));
}

/// The time budget covers both phases (a zero budget ends `TimeLimit` without a factorisation),
/// and the active-set iteration cap hands the solve to the fallback, which still solves it.
#[test]
fn active_set_time_budget_and_iteration_cap() {
    let s = &STAND.structure;
    let mut rng = ChaCha8Rng::seed_from_u64(81);
    let values = STAND.values(&scenario(STAND, &mut rng));
    let limits = Limits {
        max_iter: 100,
        time_limit_s: 0.0,
        tol: 1e-8,
    };
    let mut solver = ActiveSetSolver::with_limits(s, generated_tables(STAND), limits).unwrap();
    let info = solver.solve(&values).unwrap();
    assert_eq!(info.status, SolveStatus::TimeLimit, "{:?}", solver.stats());
    assert_eq!(solver.stats().factorizations, 0);
    assert_eq!(solver.stats().fallback_reason, FallbackReason::TimeLimit);
    // One working set only: the cold start (equality rows alone) is not the optimum here.
    let mut solver = active_set(s, generated_tables(STAND), false);
    solver.set_settings(ActiveSetSettings {
        max_iter: 1,
        ..*solver.settings()
    });
    let info = solver.solve(&values).unwrap();
    assert_eq!(info.status, SolveStatus::Solved);
    assert_eq!(solver.stats().path, ActiveSetPath::Fallback);
    assert_eq!(solver.stats().factorizations, 1);
    assert_eq!(
        solver.stats().fallback_reason,
        FallbackReason::IterationLimit
    );
    assert_eq!(info.iterations, 1 + solver.stats().fallback_iterations);
    // Uncapped, the same QP ends in the active-set iteration.
    solver.set_settings(ActiveSetSettings::default());
    let again = solver.solve(&values).unwrap();
    assert_eq!(
        solver.stats().path,
        ActiveSetPath::ActiveSet,
        "{:?}",
        solver.stats()
    );
    assert_eq!(solver.stats().fallback_reason, FallbackReason::None);
    assert!((again.objective - info.objective).abs() <= 1e-6 * info.objective.abs().max(1.0));
}

/// The OSC QP (the controller's solver is the active set too): a drifting 1 kHz-like sequence of
/// states near the keyframe, double support then single support with a swing acceleration, as
/// `OscController` assembles it; every QP solved warm in order and compared with Clarabel to
/// the 1e-6 bounds, with at most 5 % handed to the fallback.
#[test]
fn active_set_on_an_osc_qp_sequence() {
    use cassie_control::osc::{OscController, OscReference};
    use cassie_generated::cassie::{KEYFRAME_Q, NQ, NV, Tick};
    use cassie_scenario::scenario::SolverChoice;
    let s = &cassie_generated::osc::QP;
    let tables = &cassie_generated::osc::solver::KKT;
    let q0 = KEYFRAME_Q;
    let mut osc = OscController::new(SolverChoice::Clarabel, &q0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0x05c);
    let mut dq = [0.0f64; NQ];
    let mut v = [0.0f64; NV];
    let mut t0 = Tick::new();
    t0.evaluate(&q0, &[0.0; NV]);
    let (mut solver, mut clarabel) = (active_set(s, tables, true), None);
    let (mut failures, mut fallbacks) = (Vec::new(), 0);
    let mut worst = Worst::default();
    let ticks = 200;
    for k in 0..ticks {
        // Joint angles (not the floating base's quaternion) and velocities drift.
        for i in 7..NQ {
            dq[i] = (dq[i] + rng.random_range(-2e-3..2e-3)).clamp(-0.05, 0.05);
        }
        for x in v.iter_mut() {
            *x = (*x + rng.random_range(-0.02..0.02)).clamp(-0.3, 0.3);
        }
        let q: [f64; NQ] = std::array::from_fn(|i| q0[i] + dq[i]);
        let t = k as f64 * 1e-3;
        let a = 0.5 * (6.0 * t).sin();
        let mut r = OscReference::double_support(
            [t0.com[0], t0.com[1] + 0.01 * a],
            [0.0, 0.06 * a],
            [0.0, a],
            t0.pelvis_pos[2],
            0.0,
        );
        if k >= ticks / 2 {
            // Right foot in swing, lifting.
            r.stance = [true, false];
            for p in 2..4 {
                r.contact_acc[3 * p + 2] = 2.0;
            }
        }
        osc.tick(t, &q, &v, &r);
        let values = osc.values().clone();
        let cl =
            clarabel.get_or_insert_with(|| ClarabelQp::new(s, &values, Limits::default()).unwrap());
        worst.add(compare(
            &format!("osc tick {k}"),
            s,
            &values,
            &mut solver,
            cl,
            &mut failures,
        ));
        fallbacks += usize::from(solver.stats().path == ActiveSetPath::Fallback);
    }
    worst.report("active set, OSC sequence");
    println!("{fallbacks} of {ticks} OSC solves fell back");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(fallbacks * 20 <= ticks, "{fallbacks} of {ticks} fell back");
}
