//! Paper Table I in the reduced-order model: the mode-switch scenario swept over the standing
//! MPC's avoidance weight W_avoid and the switching threshold theta_ub (W_target 2500).
//!
//! The reduced model's F2 is exact: the commanded CoP leaving the feet's support box
//! (u_off + 0.04 = (0.09, 0.14) m, paper Sec. III-C.3). Asserted are the table's mechanisms, not
//! cell-by-cell equality with a full-body simulation: a low threshold always steps and steps
//! earlier for larger W_avoid; a high threshold lets the standing MPC overreach (F2); a low
//! avoidance weight never triggers stepping.

// The grid is indexed (theta, W) throughout; index loops read as the table does.
#![allow(clippy::needless_range_loop)]

use cassie_scenario::scenario::Scenario;
use cassie_scenario::summary::{Outcome, Summary};
use std::path::Path;

const W_AVOID: [f64; 5] = [500.0, 1500.0, 2500.0, 3500.0, 4500.0];
const THETA_UB: [f64; 4] = [0.01, 0.05, 0.1, 0.2];
const PAPER: [[&str; 5]; 4] = [
    ["F1", "S2", "S2", "S2", "S2"],
    ["F1", "S1", "S2", "S2", "S2"],
    ["F1", "S1", "S2", "S2", "S2"],
    ["F1", "S1", "F2", "F2", "F2"],
];

fn run_cell(base: &str, theta: f64, w: f64) -> Summary {
    let text = base.replace(
        "theta_ub = 0.04",
        &format!("theta_ub = {theta}\nstand.w_avoid = {w}"),
    );
    assert!(
        text.contains("stand.w_avoid"),
        "scenario lost its theta_ub line"
    );
    let src = cassie_support::diag::SourceFile {
        name: format!("table1[{theta},{w}]"),
        text,
    };
    let sc = Scenario::parse(src).unwrap_or_else(|e| panic!("{e}"));
    cassie_sim::simulate(&sc, |_| {})
        .unwrap_or_else(|e| panic!("{e}"))
        .1
}

#[test]
fn table_one_sweep() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../specs/scenarios/mode_switch.toml");
    let base = std::fs::read_to_string(path).unwrap();
    let cells: Vec<(usize, usize)> = (0..THETA_UB.len())
        .flat_map(|i| (0..W_AVOID.len()).map(move |j| (i, j)))
        .collect();
    // Two workers: the machines have two cores.
    let results: Vec<((usize, usize), Summary)> = std::thread::scope(|s| {
        let chunks: Vec<_> = cells.chunks(cells.len().div_ceil(2)).collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|chunk| {
                let base = &base;
                s.spawn(move || {
                    chunk
                        .iter()
                        .map(|&(i, j)| ((i, j), run_cell(base, THETA_UB[i], W_AVOID[j])))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    let get = |i: usize, j: usize| {
        &results
            .iter()
            .find(|((a, b), _)| (*a, *b) == (i, j))
            .unwrap()
            .1
    };

    let mut table = String::from("theta_ub \\ W_avoid |");
    for w in W_AVOID {
        table += &format!(" {w:>6} |");
    }
    table += "   paper\n";
    for (i, th) in THETA_UB.iter().enumerate() {
        table += &format!("{th:>18} |");
        for j in 0..W_AVOID.len() {
            let s = get(i, j);
            table += &format!(" {:>6} |", s.outcome.code());
        }
        table += &format!("   {}\n", PAPER[i].join(" "));
    }
    table += "\nswitch-to-step times (s) and min clearance (m):\n";
    for (i, th) in THETA_UB.iter().enumerate() {
        for (j, w) in W_AVOID.iter().enumerate() {
            let s = get(i, j);
            let t = s
                .mode_switches
                .first()
                .map_or("-".to_string(), |m| format!("{:.2}", m.t_s));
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
        let t = s.mode_switches[0].t_s;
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
    }
    // No cell collides while stepping: stepping, once triggered, always keeps clear.
    for ((_, _), s) in &results {
        if s.outcome == Outcome::S2StepAvoid {
            assert!(s.min_clearance_m.unwrap() > 0.0);
        }
    }
}
