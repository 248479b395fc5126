//! Issue 5 results on the full MuJoCo Cassie: each scenario under `specs/scenarios/mujoco/` is
//! run through `runtime::simulate` exactly as `cassie-avoid run` runs it, and its outcome and
//! whole-body statistics are asserted. MuJoCo runs for real (a missing library fails to link).

use runtime::scenario::Scenario;
use runtime::summary::{Outcome, Summary, WholeBodySummary};
use std::path::Path;

fn run(name: &str) -> Summary {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../specs/scenarios/mujoco")
        .join(format!("{name}.toml"));
    let sc = Scenario::load(&path).unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
    let (_, summary) = runtime::simulate(&sc, |_| {}).unwrap_or_else(|e| panic!("{name}: {e}"));
    println!(
        "{name}: {}",
        serde_json::to_string_pretty(&summary).unwrap_or_default()
    );
    summary
}

fn whole_body(s: &Summary) -> &WholeBodySummary {
    s.whole_body
        .as_ref()
        .expect("a mujoco run has whole-body statistics")
}

#[test]
fn stands_for_20_s_with_the_pelvis_within_2_cm_of_the_command() {
    let s = run("stand");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "{:?}", wb.fall);
    assert!(s.simulated_s > 19.99, "ended at {} s", s.simulated_s);
    // Issue bound: 2 cm (after the 1 s height ramp and 1 s of settling).
    assert!(
        wb.pelvis_height_max_error_m < 0.02,
        "pelvis height error {} m",
        wb.pelvis_height_max_error_m
    );
    assert_eq!(wb.osc_failures, 0);
    assert_eq!(s.steps_taken, 0);
}

#[test]
fn tracks_a_5_cm_lateral_sway_within_1_cm_rms() {
    let s = run("sway");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "{:?}", wb.fall);
    assert!(s.simulated_s > 9.99);
    // Issue bound: 1 cm RMS on the swayed axis (y), on the estimated state the OSC used.
    assert!(
        wb.com_rms_error_m[1] < 0.01,
        "sway RMS error {} m",
        wb.com_rms_error_m[1]
    );
    assert_eq!(wb.osc_failures, 0);
}

#[test]
fn recovers_from_a_lateral_push_without_stepping() {
    let s = run("push");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "fell: {:?}", wb.fall);
    assert!(s.simulated_s > 7.99);
    assert_eq!(s.steps_taken, 0);
    assert!(s.mode_switches.is_empty());
    // Back near the start CoM (x -0.0165 m at `home`) within 2 cm, 4.8 s after the push.
    let back = (s.final_com_m[0] + 0.0165).hypot(s.final_com_m[1]);
    assert!(back < 0.02, "final CoM {:?}", s.final_com_m);
}

#[test]
fn leans_away_from_an_approaching_obstacle_in_stance() {
    let s = run("stance_avoid");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::S1StanceAvoid, "fell: {:?}", wb.fall);
    assert_eq!(s.steps_taken, 0);
    let clearance = s.min_clearance_m.expect("an obstacle was present");
    // The obstacle's surface comes to 0.2 m of the start CoM; leaning away keeps more.
    assert!(clearance > 0.21, "min clearance {clearance} m");
}

#[test]
fn an_unrecoverable_shove_ends_the_run_as_a_fall() {
    let s = run("fall");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::F2BalanceLost);
    assert!(
        s.simulated_s < s.duration_s - 1.0,
        "ran {} of {} s",
        s.simulated_s,
        s.duration_s
    );
    let fall = wb
        .fall
        .as_deref()
        .expect("the fall detector names the cause");
    assert!(
        fall.contains("pelvis") || fall.contains("non-foot"),
        "{fall}"
    );
}

/// Issue 6, partial: stepping in place on the true state for 20 s (time-based schedule,
/// swing trajectories to the step MPC's footholds, force-ramped contact switching). On the
/// estimated state it still falls (see `specs/scenarios/mujoco/step_in_place.toml`).
#[test]
fn steps_in_place_for_20_s_on_the_true_state() {
    let s = run("step_in_place_ground_truth");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "fell: {:?}", wb.fall);
    assert!(s.simulated_s > 19.99, "ended at {} s", s.simulated_s);
    // 0.4 s steps: 50 touchdowns in 20 s.
    assert!(s.steps_taken >= 49, "{} steps", s.steps_taken);
    assert!(wb.osc_failures < 20, "{} OSC failures", wb.osc_failures);
}
