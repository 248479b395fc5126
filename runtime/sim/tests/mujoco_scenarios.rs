//! The whole-body results on the full MuJoCo Cassie: each scenario under `specs/scenarios/mujoco/` is
//! run through `cassie_sim::simulate` exactly as `cassie-avoid run` runs it, and its outcome and
//! whole-body statistics are asserted. MuJoCo runs for real (a missing library fails to link).

use cassie_scenario::log::Mode;
use cassie_scenario::scenario::Scenario;
use cassie_scenario::summary::{Outcome, RunResult, Summary, WholeBodySummary};
use std::path::Path;

fn run(name: &str) -> Summary {
    run_full(name).1
}

fn run_full(name: &str) -> (RunResult, Summary) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../specs/scenarios/mujoco")
        .join(format!("{name}.toml"));
    let sc = Scenario::load(&path).unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
    let (result, summary) =
        cassie_sim::simulate(&sc, |_| {}).unwrap_or_else(|e| panic!("{name}: {e}"));
    println!(
        "{name}: {}",
        serde_json::to_string_pretty(&summary).unwrap_or_default()
    );
    (result, summary)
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

// Every MuJoCo scenario runs on the estimate through Cassie's interface (`robot_io =
// "cassie"`: quantised encoders, filtered velocities, the 3 ms torque delay, the VN-100's
// errors), as the robot would. The one exception is the diagnosis `step_in_place_ground_truth`,
// the same run on the true state (still through Cassie's interface).

#[test]
fn every_scenario_uses_the_robots_interface_and_its_estimate() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../specs/scenarios/mujoco");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).expect("the scenario directory") {
        let path = entry.expect("a directory entry").path();
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let sc = Scenario::load(&path).unwrap_or_else(|e| panic!("{name}: {e:?}"));
        assert_eq!(sc.mujoco.robot_io.as_str(), "cassie", "{name}");
        let expected = if name == "step_in_place_ground_truth" {
            cassie_scenario::scenario::StateSource::GroundTruth
        } else {
            cassie_scenario::scenario::StateSource::Estimated
        };
        assert_eq!(sc.mujoco.state, expected, "{name}");
        seen += 1;
    }
    assert_eq!(seen, 17, "scenario files in {}", dir.display());
}

#[test]
fn steps_in_place_for_20_s_on_the_estimate_through_cassies_interface() {
    let (r, s) = run_full("step_in_place");
    let wb = whole_body(&s);
    assert_eq!(s.state_source, "estimated");
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "fell: {:?}", wb.fall);
    assert!(s.simulated_s > 19.99, "ended at {} s", s.simulated_s);
    assert!(s.steps_taken >= 49, "{} steps", s.steps_taken);
    // Measured: the estimate's velocity is within 0.02 m/s RMS per axis of the truth
    // (0.012 / 0.017 / 0.010); bound 0.05 m/s, the walking target.
    for (k, e) in wb.estimator_vel_rms_error_mps.iter().enumerate() {
        assert!(*e < 0.05, "velocity RMS error axis {k}: {e} m/s");
    }
    let wander = max_wander_m(&r);
    assert!(wander < 0.5, "CoM wandered {wander} m");
}

/// Largest horizontal distance of the CoM from where it started.
fn max_wander_m(r: &RunResult) -> f64 {
    let c0 = r.log.records[0].com_in_world;
    r.log
        .records
        .iter()
        .map(|x| (x.com_in_world[0] - c0[0]).hypot(x.com_in_world[1] - c0[1]))
        .fold(0.0, f64::max)
}

#[test]
fn steps_in_place_for_20_s_on_the_true_state() {
    let (r, s) = run_full("step_in_place_ground_truth");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "fell: {:?}", wb.fall);
    assert!(s.simulated_s > 19.99, "ended at {} s", s.simulated_s);
    // 0.4 s steps: 50 step ends in 20 s (the first starts at t = 0).
    assert!(s.steps_taken >= 49, "{} steps", s.steps_taken);
    assert!(s.mode_switches.is_empty(), "{:?}", s.mode_switches);
    // Held in place: measured 0.30 m (the first step from rest moves the CoM sideways to the
    // new stance foot); bound 0.5 m, half the 1.4 m of the time-based schedule it replaced.
    let wander = max_wander_m(&r);
    assert!(wander < 0.5, "CoM wandered {wander} m");
    assert!(wb.osc_failures < 20, "{} OSC failures", wb.osc_failures);
    // Contact-driven swing: almost every foot lands by contact, none is forced down.
    assert!(
        wb.touchdowns.undetected <= 2,
        "touchdowns {:?}",
        wb.touchdowns
    );
}

/// Issue bound for walking: the mean velocity over the last 5 s within 10 % of the command's
/// speed, on each axis (so no drift across the command either).
fn assert_tracks_within_10_percent(s: &Summary, command: [f64; 2]) {
    let vt = &s.velocity_tracking;
    assert_eq!(vt.window_s, 5.0);
    assert_eq!(vt.mean_command_mps, command);
    let tol = 0.1 * command[0].hypot(command[1]);
    for a in 0..2 {
        assert!(
            (vt.mean_velocity_mps[a] - command[a]).abs() < tol,
            "mean velocity {:?} against {command:?}",
            vt.mean_velocity_mps
        );
    }
}

#[test]
fn walks_forward_at_1_5_m_s_within_10_percent() {
    let (r, s) = run_full("walk_forward");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "fell: {:?}", wb.fall);
    assert!(s.simulated_s > 11.99, "ended at {} s", s.simulated_s);
    // On the estimate through Cassie's interface: measured 1.50 m/s, lateral 0.009 m/s.
    assert_tracks_within_10_percent(&s, [1.5, 0.0]);
    // The estimator the controller runs on, in the heading frame: measured 0.020 / 0.031 /
    // 0.018 m/s RMS and 0.18 / 0.13 / 0.23 m/s at most. Bounds: the 0.05 m/s RMS;
    // 0.3 m/s at most, above the 0.2, which z does not meet (a 10 ms spike as the
    // trailing foot lifts off).
    for (k, (rms, max)) in wb
        .estimator_heading_vel_rms_error_mps
        .iter()
        .zip(&wb.estimator_heading_vel_max_error_mps)
        .enumerate()
    {
        assert!(*rms < 0.05, "velocity RMS error axis {k}: {rms} m/s");
        assert!(*max < 0.3, "velocity max error axis {k}: {max} m/s");
    }
    // The attitude: the floor keeps the tilt within the 1 degree (measured 0.02 / 0.07
    // deg RMS; the 0.31 deg maximum is the first sample's, the VN-100's), and the integrated
    // gyro the heading within 0.06 deg, with no attitude reset and no input rejected.
    for (k, max) in wb.estimator_tilt_max_error_deg.iter().enumerate() {
        assert!(*max < 1.0, "tilt error axis {k}: {max} deg");
    }
    assert!(
        wb.estimator_tilt_rms_error_deg.iter().all(|x| *x < 0.2),
        "{:?}",
        wb.estimator_tilt_rms_error_deg
    );
    assert!(
        wb.estimator_yaw_max_error_deg < 0.5,
        "{}",
        wb.estimator_yaw_max_error_deg
    );
    let rej = wb.estimator_rejects;
    assert_eq!(
        (
            rej.quat,
            rej.gyro,
            rej.accel,
            rej.joints,
            rej.attitude_resets
        ),
        (0, 0, 0, 0, 0),
        "{rej:?}"
    );
    // Gait initiation: the weight shift before the first lift-off keeps the start from falling
    // sideways (measured 0.32 m/s at most in the first second; 0.76 without the shift).
    let vy_start = r
        .log
        .records
        .iter()
        .take_while(|x| x.t_s < 1.0)
        .map(|x| x.com_vel_in_world[1].abs())
        .fold(0.0, f64::max);
    assert!(
        vy_start < 0.5,
        "lateral CoM speed {vy_start} m/s at the start"
    );
    // Reachability (specs/mpc/step.toml: |CoP - CoM| <= (0.8, 0.4) m at every node) holds for
    // the CoP applied at every tick of the walk. Both in the
    // controller's frame: the estimate's position drifts from the plant's (2 cm by 12 s here;
    // 0.2 m laterally by 8 s before the floor-corrected attitude), so the plant's CoM is not
    // comparable. Tolerance: the CoM moves up to ~5 mm
    // between 200 Hz solves.
    for x in r.log.records.iter().filter(|x| x.mode == Mode::Step) {
        let d = [
            (x.cop_in_world[0] - x.com_ctrl[0]).abs(),
            (x.cop_in_world[1] - x.com_ctrl[1]).abs(),
        ];
        assert!(
            d[0] <= 0.8 + 5e-3 && d[1] <= 0.4 + 5e-3,
            "t {} s: |CoP - CoM| = {d:?}",
            x.t_s
        );
    }
}

#[test]
fn walks_sideways_at_0_5_m_s_within_10_percent() {
    // With the ALIP velocity and the periodic-gait lateral reference (see the scenario file;
    // with the CoM velocity it overshoots to 0.6-1.0 m/s and falls at 8.2 s), on the estimate
    // through Cassie's interface. Measured 0.495 m/s, forward drift -0.022 m/s.
    let s = run("walk_sideways");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "fell: {:?}", wb.fall);
    assert!(s.simulated_s > 9.99, "ended at {} s", s.simulated_s);
    assert_tracks_within_10_percent(&s, [0.0, 0.5]);
    assert_eq!(wb.touchdowns.undetected, 0, "{:?}", wb.touchdowns);
}

#[test]
fn passes_beside_a_static_obstacle_at_1_m_s() {
    let (r, s) = run_full("static_obstacle");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::S2StepAvoid, "fell: {:?}", wb.fall);
    assert!(s.simulated_s > 9.99, "ended at {} s", s.simulated_s);
    // On the estimate through Cassie's interface: clear of the 0.3 m body (measured 0.20 m;
    // 0.27 on the true state: the estimate is within 1.5 cm of it here, the difference is the
    // loop's), beside it, not stopped in front of it.
    let clearance = s.min_clearance_m.expect("an obstacle was present");
    assert!(clearance > 0.15, "min clearance {clearance} m");
    let last = r.log.records.last().expect("records");
    assert!(
        last.com_in_world[0] > 5.0,
        "ended at {:?}",
        last.com_in_world
    );
    let side = r
        .log
        .records
        .iter()
        .filter(|x| (x.com_in_world[0] - 3.0).abs() < 0.3)
        .map(|x| (x.com_in_world[1] - 0.05).abs())
        .fold(f64::INFINITY, f64::min);
    // Measured 0.41 m (its CoM is nearest the centre line just after it passes the body).
    assert!(side > 0.35, "passed {side} m beside the obstacle centre");
    // Speed recovers after the obstacle: last 5 s within 10 % of 1 m/s (measured 0.98).
    let v = s.velocity_tracking.mean_velocity_mps[0];
    assert!((v - 1.0).abs() < 0.1, "mean velocity {v}");
}

#[test]
fn steps_around_two_crossing_obstacles_and_back_to_the_target() {
    let s = run("two_obstacles");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::S2StepAvoid, "fell: {:?}", wb.fall);
    assert!(s.simulated_s > 15.99, "ended at {} s", s.simulated_s);
    // On the estimate through Cassie's interface: clearance measured 0.28 m.
    let clearance = s.min_clearance_m.expect("obstacles were present");
    assert!(clearance > 0.1, "min clearance {clearance} m");
    // Back at the target (1.5, 0) once both have passed: the plant's CoM, which the estimate's
    // drift (0.9 cm per metre here) also moves; measured within 0.11 m.
    let d = (s.final_com_m[0] - 1.5).hypot(s.final_com_m[1]);
    assert!(d < 0.35, "final CoM {:?}", s.final_com_m);
}

/// Stand -> step once rho_input crosses theta_ub (within `step_from_s`), then step -> stand
/// (within `stand_from_s`), and nothing more: the run ends standing, with no second stepping
/// episode. On the estimate through Cassie's interface.
fn assert_steps_and_stands_again(
    s: &Summary,
    step_from_s: std::ops::Range<f64>,
    stand_from_s: std::ops::Range<f64>,
) {
    let sw = &s.mode_switches;
    assert_eq!(sw.len(), 2, "{}: {sw:?}", s.scenario);
    assert_eq!((sw[0].from, sw[0].to), (Mode::Stand, Mode::Step), "{sw:?}");
    assert!(step_from_s.contains(&sw[0].t_s), "{sw:?}");
    assert_eq!((sw[1].from, sw[1].to), (Mode::Step, Mode::Stand), "{sw:?}");
    assert!(stand_from_s.contains(&sw[1].t_s), "{sw:?}");
    assert!(s.max_rho_input > s.theta_ub);
    assert!(
        s.simulated_s > s.duration_s - 0.01,
        "ended at {} s",
        s.simulated_s
    );
    assert_eq!(s.state_source, "estimated");
    assert_eq!(s.robot_io, Some("cassie"));
}

#[test]
fn switches_to_stepping_to_avoid_and_back_to_standing() {
    let s = run("mode_switch");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::S2StepAvoid, "fell: {:?}", wb.fall);
    let clearance = s.min_clearance_m.expect("an obstacle was present");
    assert!(clearance > 0.1, "min clearance {clearance} m");
    // Measured: stepping from 4.0 s (reduced model 4.4 s), standing again from 9.6 s after 14
    // steps (reduced 9.2 s); `cassie-avoid sweep`: 6 of 6 variants switch exactly twice.
    assert_steps_and_stands_again(&s, 3.0..6.0, 7.0..13.0);
    // Measured 0.005 / 0.007 m/s RMS; bound 0.05 m/s, the walking target.
    assert!(
        wb.estimator_heading_vel_rms_error_mps[0] < 0.05
            && wb.estimator_heading_vel_rms_error_mps[1] < 0.05,
        "{:?}",
        wb.estimator_heading_vel_rms_error_mps
    );
}

#[test]
fn the_mirrored_mode_switch_stands_again_too() {
    let s = run("mode_switch_mirror");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::S2StepAvoid, "fell: {:?}", wb.fall);
    let clearance = s.min_clearance_m.expect("an obstacle was present");
    assert!(clearance > 0.1, "min clearance {clearance} m");
    // Measured: stepping from 3.9 s, standing again from 9.5 s after 14 steps; sweep 6 of 6.
    assert_steps_and_stands_again(&s, 3.0..6.0, 7.0..13.0);
}

/// Paper Fig. 8A: with the small danger radius (0.6 m) Cassie avoids in stance, never stepping.
#[test]
fn the_hardware_setup_with_the_small_radius_avoids_in_stance() {
    let s = run("hardware_small_radius");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::S1StanceAvoid, "fell: {:?}", wb.fall);
    assert!(s.simulated_s > 15.99);
    assert_eq!(s.steps_taken, 0);
    assert!(s.mode_switches.is_empty(), "{:?}", s.mode_switches);
    // The obstacle's surface passes within 0.2 m of the start CoM (its danger region overlaps
    // the robot); measured 0.244 m.
    let clearance = s.min_clearance_m.expect("an obstacle was present");
    assert!(clearance > 0.21, "min clearance {clearance} m");
    assert_eq!(s.state_source, "estimated");
}

/// Paper Fig. 8B: with the larger danger radius (0.8 m) stepping is triggered, and Cassie stands
/// again once the obstacle has moved away.
#[test]
fn the_hardware_setup_with_the_large_radius_steps_and_stands_again() {
    let s = run("hardware_large_radius");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::S2StepAvoid, "fell: {:?}", wb.fall);
    let clearance = s.min_clearance_m.expect("an obstacle was present");
    assert!(clearance > 0.1, "min clearance {clearance} m");
    // Measured: stepping from 5.4 s, standing again from 7.8 s after 6 steps; sweep 5 of 6
    // (the true state falls at 10.5 s).
    assert_steps_and_stands_again(&s, 4.0..7.0, 6.5..12.0);
}

/// A lateral push the stance alone does not survive (70 N x 0.2 s; with stepping off it falls)
/// is taken by stepping, and Cassie stands again.
#[test]
fn a_lateral_push_beyond_the_stance_is_recovered_by_stepping() {
    let s = run("push_step_lateral");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "fell: {:?}", wb.fall);
    // Measured: stepping from 3.17 s (the push starts at 3.0 s), 2 steps, standing from 3.97 s;
    // sweep 6 of 6.
    assert_steps_and_stands_again(&s, 3.0..3.5, 3.5..8.0);
    assert!(s.steps_taken >= 1, "{} steps", s.steps_taken);
}

/// A forward push (50 N x 0.2 s) makes rho_input cross theta_ub: Cassie shifts its weight onto
/// the stance foot, steps and stands again.
#[test]
fn a_forward_push_steps_and_stands_again() {
    let s = run("push_step_forward");
    let wb = whole_body(&s);
    assert_eq!(s.outcome, Outcome::OkNoObstacle, "fell: {:?}", wb.fall);
    // Measured (60 N): stepping from 3.16 s, 6 steps, standing from 5.7 s; sweep 6 of 6, and
    // 28 of 28 over IMU seeds 1-4 x pelvis heights 0.87-0.93 m.
    assert_steps_and_stands_again(&s, 3.0..3.5, 3.5..9.0);
}
