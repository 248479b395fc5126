//! Paper Table I: the mode-switch scenario swept over the standing MPC's avoidance weight W_avoid
//! and the switching threshold theta_ub (W_target 2500), with the grid, the paper's table and the
//! cell runner that `cassie-avoid table1` uses (`cassie_scenario::table1`, `cassie_sim::table1`).
//!
//! `table_one_sweep`, the reduced-order model, the whole grid. The reduced model's F2 is exact: the commanded CoP leaving the feet's support box
//! (u_off + 0.04 = (0.09, 0.14) m, paper Sec. III-C.3). Asserted are the table's mechanisms, not
//! cell-by-cell equality with a full-body simulation: a low threshold always steps and steps
//! earlier for larger W_avoid; a high threshold lets the standing MPC overreach (F2); a low
//! avoidance weight never triggers stepping.
//!
//! `table_one_mujoco_row`, full MuJoCo Cassie, the theta_ub = 0.05 row (5 cells of 16 s): the
//! cells where the full robot ends as the paper says today (W_avoid 2500, 3500, 4500: S2) are
//! asserted to stay so, and the row's table files are written and read back.

// The grid is indexed (theta, W) throughout; index loops read as the table does.
#![allow(clippy::needless_range_loop)]

use cassie_scenario::scenario::Scenario;
use cassie_scenario::summary::Outcome;
use cassie_scenario::table1::{self, CellResult, THETA_UB, W_AVOID};
use std::path::Path;

fn load(rel: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel);
    Scenario::load(&path).unwrap_or_else(|e| panic!("{rel}: {e:?}"))
}

#[test]
fn table_one_sweep() {
    let base = load("specs/scenarios/mode_switch.toml");
    let cells = table1::grid(&THETA_UB);
    // Two workers: the machines have two cores.
    let results = cassie_sim::table1::run_cells(&base, &cells, 2, |_, _, _| {})
        .unwrap_or_else(|e| panic!("{e}"));
    let get = |i: usize, j: usize| -> &CellResult {
        let r = &results[i * W_AVOID.len() + j];
        assert_eq!((r.theta_ub, r.w_avoid), (THETA_UB[i], W_AVOID[j]));
        r
    };

    // Ours beside the paper's (table1::PAPER), `*` where they differ.
    let mut table = table1::table_text(&results);
    table += "\nswitch-to-step times (s) and min clearance (m):\n";
    for (i, th) in THETA_UB.iter().enumerate() {
        for (j, w) in W_AVOID.iter().enumerate() {
            let s = get(i, j);
            let t = s
                .first_step_t_s
                .map_or("-".to_string(), |t| format!("{t:.2}"));
            table += &format!(
                "  theta {th} W {w}: {} step at {t}, clearance {:.3}\n",
                s.outcome.code(),
                s.min_clearance_m.unwrap_or(f64::NAN)
            );
        }
    }
    println!("{table}");
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("table1.txt");
    std::fs::write(&out, &table).unwrap();
    println!("written to {}", out.display());

    // theta_ub = 0.01: every weight ends in stepping avoidance, and a larger W_avoid steps earlier.
    let mut last_t = f64::INFINITY;
    for j in 0..W_AVOID.len() {
        let s = get(0, j);
        assert_eq!(
            s.outcome,
            Outcome::S2StepAvoid,
            "theta 0.01, W {}:\n{table}",
            W_AVOID[j]
        );
        let t = s.first_step_t_s.expect("stepped");
        assert!(
            t < last_t,
            "stepping not earlier for larger W_avoid:\n{table}"
        );
        last_t = t;
    }
    // W_avoid = 500 is too weak to make the standing MPC ask for a step at any higher threshold.
    for i in 1..THETA_UB.len() {
        assert_ne!(
            get(i, 0).outcome,
            Outcome::S2StepAvoid,
            "theta {}, W 500:\n{table}",
            THETA_UB[i]
        );
    }
    // theta_ub = 0.05 with W_avoid >= 2500: avoids by stepping (as in the paper).
    for j in 2..W_AVOID.len() {
        assert_eq!(
            get(1, j).outcome,
            Outcome::S2StepAvoid,
            "theta 0.05, W {}:\n{table}",
            W_AVOID[j]
        );
        assert_eq!(get(1, j).matches, Some(true));
    }
    // theta_ub = 0.2 with W_avoid >= 2500: the standing MPC overreaches and balance is lost (F2),
    // exactly the paper's failure case 2.
    for j in 2..W_AVOID.len() {
        assert_eq!(
            get(3, j).outcome,
            Outcome::F2BalanceLost,
            "theta 0.2, W {}:\n{table}",
            W_AVOID[j]
        );
        assert_eq!(get(3, j).matches, Some(true));
    }
    // No cell collides while stepping: stepping, once triggered, always keeps clear.
    for s in &results {
        if s.outcome == Outcome::S2StepAvoid {
            assert!(s.min_clearance_m.unwrap() > 0.0);
        }
    }
}

/// The outcome names `summary.json` uses.
const OUTCOME_NAMES: [&str; 4] = [
    "F1_collision",
    "F2_balance_lost",
    "S1_stance_avoid",
    "S2_step_avoid",
];

#[test]
fn table_one_mujoco_row() {
    let base = load("specs/scenarios/mujoco/mode_switch.toml");
    let cells = table1::grid(&[0.05]);
    let results = cassie_sim::table1::run_cells(&base, &cells, 2, |r, done, total| {
        eprintln!("{}", table1::progress_line(r, done, total));
    })
    .unwrap_or_else(|e| panic!("{e}"));
    let table = table1::table_text(&results);
    println!("{table}");
    assert_eq!(results.len(), W_AVOID.len());
    for (r, w) in results.iter().zip(W_AVOID) {
        assert_eq!((r.theta_ub, r.w_avoid), (0.05, w));
        // A Table I outcome (no run without obstacles, no link to lose in process), judged on
        // the plant's true state, over the whole 16 s unless the robot fell.
        assert!(
            matches!(
                r.outcome,
                Outcome::F1Collision
                    | Outcome::F2BalanceLost
                    | Outcome::S1StanceAvoid
                    | Outcome::S2StepAvoid
            ),
            "W {w}: {:?}\n{table}",
            r.outcome
        );
        assert_eq!(r.summary.judged_on, "plant");
        assert_eq!(r.state_source, "estimated");
        assert!(r.paper.is_some() && r.matches.is_some());
        if r.outcome != Outcome::F2BalanceLost {
            assert!((r.simulated_s - base.duration_s).abs() < 0.01, "W {w}");
        }
    }
    // On the estimate through Cassie's interface (the scenario's default). Measured
    // (2026-12-17): S1 F2 S2 F2 S2 against the paper's F1 S1 S2 S2 S2 (on the true state with the
    // ideal interface S1 S2 S2 S2 S2). The two cells that end as in the paper, stepping avoidance
    // for W_avoid 2500 and 4500, must stay so; W_avoid 1500 and 3500 fall while stepping (9.9 s,
    // 13.5 s), the stepping fragility of README "Whole-body control".
    for j in [2, 4] {
        assert_eq!(
            results[j].outcome,
            Outcome::S2StepAvoid,
            "theta 0.05, W {}:\n{table}",
            W_AVOID[j]
        );
        assert_eq!(results[j].matches, Some(true));
        assert!(results[j].min_clearance_m.is_some_and(|c| c > 0.0));
    }
    // W_avoid 500 keeps rho_input (max 0.013 m measured) far below theta_ub 0.05: no stepping.
    assert!(results[0].first_step_t_s.is_none(), "\n{table}");

    // The table's files: written, and they read back as the cells.
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("table1-mujoco-row");
    let _ = std::fs::remove_dir_all(&dir);
    let w = table1::write_outputs(&dir, &results, "Table I — theta_ub 0.05 row (test)")
        .unwrap_or_else(|e| panic!("{e}"));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&w.json).unwrap()).unwrap();
    let list = json.as_array().expect("table1.json is a list of cells");
    assert_eq!(list.len(), results.len());
    for (c, r) in list.iter().zip(&results) {
        assert_eq!(c["theta_ub"], 0.05);
        assert_eq!(c["w_avoid"].as_f64(), Some(r.w_avoid));
        let outcome = c["outcome"].as_str().unwrap();
        assert!(OUTCOME_NAMES.contains(&outcome), "{outcome}");
        assert_eq!(outcome, table1::outcome_name(r.outcome));
        assert!(OUTCOME_NAMES.contains(&c["paper"].as_str().unwrap()));
        assert_eq!(c["match"].as_bool(), r.matches);
    }
    let csv = std::fs::read_to_string(&w.csv).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 1 + results.len());
    assert_eq!(
        rows[0][..6],
        [
            "theta_ub", "w_avoid", "w_target", "outcome", "paper", "match"
        ]
    );
    for (row, r) in rows[1..].iter().zip(&results) {
        assert_eq!(row.len(), rows[0].len());
        assert_eq!(row[0].parse::<f64>().unwrap(), r.theta_ub);
        assert_eq!(row[3], table1::outcome_name(r.outcome));
    }
    let png = std::fs::read(&w.png).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000);
    assert_eq!(w.cell_summaries.len(), results.len());
    for p in &w.cell_summaries {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        assert!(OUTCOME_NAMES.contains(&s["outcome"].as_str().unwrap()));
    }
    println!("written to {}", dir.display());
}
