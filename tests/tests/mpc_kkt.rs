//! Solutions of the generated MPC QPs (solved with Clarabel) satisfy the KKT conditions of the
//! ORIGINAL, unscaled data `min 0.5 x'Px + q'x  s.t.  A x + s = b, s in {0}^n_eq x R+^(m-n_eq)`,
//! and the plans extracted from them obey the LIPM dynamics the spec declares: integrated as the
//! continuous ODE (RK4, fine steps) with the CoP held over each interval when
//! `model.discretization = "exact"`, the forward-Euler recursion otherwise.
//!
//! Tolerances. Clarabel stops at 1e-8 (feasibility and gap, `Limits::default()`), measured on
//! its internally equilibrated problem and relative to the norms of the data, so residuals of the
//! original problem may be larger by the scaling factors (weights here span 1..1e4):
//! - stationarity `||P x + q + A'z||_inf <= 1e-6 (1 + scale)`, `scale` = the largest of
//!   `||P x||_inf, ||q||_inf, ||A'z||_inf` (terms of size ~1e4 cancel in this sum);
//! - primal feasibility: equality residual and inequality violation <= 1e-7 (the data b is O(1),
//!   so this is ~10 x the solver tolerance in absolute terms);
//! - dual feasibility `z_ineq >= -1e-9` (an interior-point method keeps z strictly inside the
//!   cone; -1e-9 only allows for the final rounding);
//! - complementarity: per row `|z_i (b - A x)_i|` and in total `s'z` <= 1e-7 (1 + |objective|).
//!   Clarabel's gap criterion is relative (`tol_gap_rel` 1e-8 of the objective), and with the
//!   weights up to 5000 the objective is ~1e4 (constant terms are dropped), so the gap it accepts
//!   is ~1e-4 in absolute terms; an absolute per-row bound of 1e-6 fails on ~20 % of the
//!   instances (observed up to 8e-6) although the solver did exactly what it was asked to.
//!   10 x the solver's relative tolerance keeps margin for the unscaling.

// Index loops mirror the formulation's subscripts (node k, axis, row i, column j).
#![allow(clippy::needless_range_loop)]

use cassie_generated::mpc::{Mpc, Plan, STAND};
use cassie_support::Limits;
use cassie_support::{ClarabelQp, QpValues, SolveStatus};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const INPUTS_PER_INSTANCE: usize = 6;

fn instances() -> Vec<&'static Mpc> {
    std::iter::once(STAND)
        .chain(cassie_generated::mpc::step::INSTANCES.iter().copied())
        .collect()
}

#[path = "common/mpc_spec.rs"]
mod mpc_spec;
#[path = "common/random_mpc.rs"]
mod random_mpc;
use mpc_spec::spec_of;
use random_mpc::scenario;

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

struct Kkt {
    stationarity: f64,
    scale: f64,
    eq_residual: f64,
    ineq_violation: f64,
    min_z_ineq: f64,
    /// max_i |z_i (b - A x)_i| over inequality rows.
    complementarity: f64,
    /// sum_i z_i (b - A x)_i over inequality rows (the duality gap of the QP).
    gap: f64,
    objective: f64,
}

/// KKT residuals of `(x, z)` on the original data.
fn kkt(mpc: &Mpc, v: &QpValues, x: &[f64], z: &[f64]) -> Kkt {
    let s = &mpc.structure;
    let p = v.dense_p(s);
    let a = v.dense_a(s);
    let px: Vec<f64> = (0..s.n)
        .map(|i| (0..s.n).map(|j| p[i][j] * x[j]).sum())
        .collect();
    let atz: Vec<f64> = (0..s.n)
        .map(|j| (0..s.m).map(|i| a[i][j] * z[i]).sum())
        .collect();
    let r_dual: Vec<f64> = (0..s.n).map(|i| px[i] + v.q[i] + atz[i]).collect();
    let ax: Vec<f64> = (0..s.m)
        .map(|i| (0..s.n).map(|j| a[i][j] * x[j]).sum())
        .collect();
    let mut k = Kkt {
        stationarity: inf_norm(&r_dual),
        scale: inf_norm(&px).max(inf_norm(&v.q)).max(inf_norm(&atz)),
        eq_residual: 0.0,
        ineq_violation: 0.0,
        min_z_ineq: f64::INFINITY,
        complementarity: 0.0,
        gap: 0.0,
        objective: 0.5 * (0..s.n).map(|i| x[i] * px[i]).sum::<f64>()
            + (0..s.n).map(|i| v.q[i] * x[i]).sum::<f64>(),
    };
    for i in 0..s.m {
        let slack = v.b[i] - ax[i];
        if i < s.n_eq {
            k.eq_residual = k.eq_residual.max(slack.abs());
        } else {
            k.ineq_violation = k.ineq_violation.max(-slack);
            k.min_z_ineq = k.min_z_ineq.min(z[i]);
            k.complementarity = k.complementarity.max((z[i] * slack).abs());
            k.gap += z[i] * slack;
        }
    }
    k
}

#[test]
fn clarabel_solutions_satisfy_kkt_on_original_data() {
    let mut failures = Vec::new();
    let mut active_avoid = 0;
    let mut active_cop_slack = 0;
    let mut solves = 0;
    let mut max_abs_compl: f64 = 0.0;
    // stationarity / (1 + scale), eq residual, ineq violation, min z_ineq, compl / (1 + |obj|)
    let mut worst = [0.0, 0.0, 0.0, f64::INFINITY, 0.0f64];
    for (ii, mpc) in instances().into_iter().enumerate() {
        let s = &mpc.structure;
        let mut rng = ChaCha8Rng::seed_from_u64(42 + ii as u64);
        let first = scenario(mpc, &mut rng);
        let mut solver =
            ClarabelQp::new(&mpc.structure, &mpc.values(&first), Limits::default()).unwrap();
        let mut values = mpc.values(&first);
        for trial in 0..INPUTS_PER_INSTANCE {
            let input = if trial == 0 {
                first.clone()
            } else {
                scenario(mpc, &mut rng)
            };
            (mpc.update)(&input, &mut values);
            let info = solver.solve(&values).unwrap();
            solves += 1;
            let tag = format!("{} trial {trial}", s.name);
            if info.status != SolveStatus::Solved {
                failures.push(format!("{tag}: status {:?}", info.status));
                continue;
            }
            let (x, z) = (solver.x().to_vec(), solver.z().to_vec());
            let k = kkt(mpc, &values, &x, &z);
            let mut check = |ok: bool, what: String| {
                if !ok {
                    failures.push(format!("{tag}: {what}"));
                }
            };
            check(
                k.stationarity <= 1e-6 * (1.0 + k.scale),
                format!(
                    "stationarity {:.3e} > 1e-6 (1 + {:.3e})",
                    k.stationarity, k.scale
                ),
            );
            check(
                k.eq_residual <= 1e-7,
                format!("equality residual {:.3e}", k.eq_residual),
            );
            check(
                k.ineq_violation <= 1e-7,
                format!("inequality violation {:.3e}", k.ineq_violation),
            );
            check(
                k.min_z_ineq >= -1e-9,
                format!("inequality multiplier {:.3e} < 0", k.min_z_ineq),
            );
            // Relative to the objective, like Clarabel's gap criterion (see the module doc).
            let gap_bound = 1e-7 * (1.0 + k.objective.abs());
            check(
                k.complementarity <= gap_bound,
                format!(
                    "complementarity {:.3e} > 1e-7 (1 + |obj| = {:.3e})",
                    k.complementarity,
                    k.objective.abs()
                ),
            );
            check(
                k.gap <= gap_bound,
                format!(
                    "total complementarity s'z = {:.3e} > {gap_bound:.3e}",
                    k.gap
                ),
            );
            max_abs_compl = max_abs_compl.max(k.complementarity);
            worst[0] = worst[0].max(k.stationarity / (1.0 + k.scale));
            worst[1] = worst[1].max(k.eq_residual);
            worst[2] = worst[2].max(k.ineq_violation);
            worst[3] = worst[3].min(k.min_z_ineq);
            worst[4] = worst[4].max(k.complementarity / (1.0 + k.objective.abs()));
            check(
                (k.objective - info.objective).abs() <= 1e-6 * (1.0 + k.objective.abs()),
                format!("objective {} vs Clarabel's {}", k.objective, info.objective),
            );
            // Coverage: the scenarios must make avoidance and CoP slack bind.
            for row in s.n_eq..s.m {
                if z[row] > 1e-6 {
                    match s.spec_constraint_of_row(row) {
                        Some("constraints.avoidance") => active_avoid += 1,
                        Some("constraints.cop_box") => active_cop_slack += 1,
                        _ => {}
                    }
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {solves} solves fail KKT:\n{}",
        failures.len(),
        failures.join("\n")
    );
    // Recorded for the report: the absolute per-row complementarity actually reached.
    println!("max |z_i s_i| over {solves} solves: {max_abs_compl:.3e}");
    println!(
        "worst: stationarity/(1+scale) {:.2e}, eq {:.2e}, ineq {:.2e}, min z {:.2e}, \
         compl/(1+|obj|) {:.2e}",
        worst[0], worst[1], worst[2], worst[3], worst[4]
    );
    assert!(
        active_avoid > solves,
        "avoidance rarely active ({active_avoid})"
    );
    assert!(active_cop_slack > solves, "CoP box rarely active");
}

/// `d/dt [p, v] = [v, w2 (p - u)]` with `u` held, integrated over `h` by RK4 in 400 steps
/// (truncation error ~(w h / 400)^5 per step: ~1e-17, far below the 1e-7 checked).
fn lipm_ode(w2: f64, p: f64, v: f64, u: f64, h: f64) -> (f64, f64) {
    let n = 400;
    let dt = h / n as f64;
    let f = |p: f64, v: f64| (v, w2 * (p - u));
    let (mut p, mut v) = (p, v);
    for _ in 0..n {
        let k1 = f(p, v);
        let k2 = f(p + 0.5 * dt * k1.0, v + 0.5 * dt * k1.1);
        let k3 = f(p + 0.5 * dt * k2.0, v + 0.5 * dt * k2.1);
        let k4 = f(p + dt * k3.0, v + dt * k3.1);
        p += dt / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
        v += dt / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
    }
    (p, v)
}

/// The extracted plan starts at the measured state and obeys the declared LIPM dynamics over
/// every interval (the first one `first_dt_s` long, the others `dt`): the exact solution of the
/// continuous model with the planned CoP held (ZOH), or the forward-Euler recursion
/// `p+ = p + h v`, `v+ = v + h g/z0 (p - u)`. Footholds are the support foot plus the steps.
#[test]
fn extracted_plans_obey_lipm_dynamics() {
    const TOL: f64 = 1e-7;
    for (ii, mpc) in instances().into_iter().enumerate() {
        let s = &mpc.structure;
        let mut rng = ChaCha8Rng::seed_from_u64(900 + ii as u64);
        let input = scenario(mpc, &mut rng);
        let values = mpc.values(&input);
        let mut solver = ClarabelQp::new(&mpc.structure, &values, Limits::default()).unwrap();
        let info = solver.solve(&values).unwrap();
        assert_eq!(info.status, SolveStatus::Solved, "{}", s.name);
        let mut plan = Plan::zeroed();
        mpc.extract(solver.x(), &input, &mut plan);
        let w2 = mpc.omega2;
        for j in 0..4 {
            assert!(
                (plan.com[0][j] - input.x0[j]).abs() <= TOL,
                "{}: com[0][{j}] = {} != x0 {}",
                s.name,
                plan.com[0][j],
                input.x0[j]
            );
        }
        let n_int = mpc.layout.ux.len();
        let mut worst: f64 = 0.0;
        for k in 0..n_int {
            let h = if k == 0 { input.first_dt_s } else { mpc.dt_s };
            let (c, c1, u) = (plan.com[k], plan.com[k + 1], plan.cop[k]);
            for axis in 0..2 {
                let (p, v) = (c[2 * axis], c[2 * axis + 1]);
                let (p1, v1) = (c1[2 * axis], c1[2 * axis + 1]);
                let (pe, ve) = if mpc.exact_discretization {
                    lipm_ode(w2, p, v, u[axis], h)
                } else {
                    (p + h * v, v + h * w2 * (p - u[axis]))
                };
                worst = worst.max((p1 - pe).abs()).max((v1 - ve).abs());
            }
        }
        assert!(
            worst <= TOL,
            "{} ({}): LIPM residual {worst:.3e}",
            s.name,
            if mpc.exact_discretization {
                "exact"
            } else {
                "euler"
            }
        );
        // Footholds: support foot plus the steps so far; n_steps matches the layout.
        assert_eq!(plan.n_steps, mpc.layout.step_dx.len());
        let mut foot = input.foot;
        for j in 0..plan.n_steps {
            foot[0] += solver.x()[mpc.layout.step_dx[j]];
            foot[1] += solver.x()[mpc.layout.step_dy[j]];
            assert_eq!(plan.footholds[j], foot, "{} foothold {j}", s.name);
        }
        // Plans respect reachability |u - p| <= r_max (from the spec) to the same tolerance.
        let r_max = spec_of(mpc).r_max_m;
        for k in 0..n_int {
            assert!((plan.cop[k][0] - plan.com[k][0]).abs() <= r_max[0] + TOL);
            assert!((plan.cop[k][1] - plan.com[k][2]).abs() <= r_max[1] + TOL);
        }
    }
}
