//! Closed-loop scenarios on the reduced-order model (backend `lipm`), asserting the paper's
//! qualitative results (Sec. III-C, Results 1-3) from the shipped scenario files.

use cassie_scenario::log::{Mode, TickRecord};
use cassie_scenario::scenario::Scenario;
use cassie_scenario::summary::{Outcome, Summary};
use std::path::Path;

fn run(name: &str) -> (Vec<TickRecord>, Summary) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../specs/scenarios")
        .join(name);
    let sc = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let (result, summary) = cassie_sim::simulate(&sc, |_| {}).unwrap_or_else(|e| panic!("{e}"));
    (result.log.records, summary)
}

/// Mean CoM x-velocity over `[t0, t1)` from displacement (exact for a sampled trajectory).
fn mean_vx(recs: &[TickRecord], t0: f64, t1: f64) -> f64 {
    let seg: Vec<_> = recs.iter().filter(|r| r.t_s >= t0 && r.t_s < t1).collect();
    let (a, b) = (seg[0], seg[seg.len() - 1]);
    (b.com_in_world[0] - a.com_in_world[0]) / (b.t_s - a.t_s)
}

#[test]
fn mode_switch_steps_away_and_returns_to_standing() {
    // Paper Result 3: obstacle from (0.25, 1.5) m moving -y at 0.25 m/s; start standing.
    let (recs, s) = run("mode_switch.toml");
    assert_eq!(s.outcome, Outcome::S2StepAvoid, "{s:#?}");
    assert!(
        s.min_clearance_m.unwrap() > 0.1,
        "clearance {:?}",
        s.min_clearance_m
    );
    let sw: Vec<_> = s.mode_switches.iter().map(|m| (m.from, m.to)).collect();
    assert_eq!(
        sw,
        vec![(Mode::Stand, Mode::Step), (Mode::Step, Mode::Stand)],
        "{:?}",
        s.mode_switches
    );
    let (t_up, t_down) = (s.mode_switches[0].t_s, s.mode_switches[1].t_s);
    // The switch to stepping happens while the obstacle approaches (it passes y = 0 at t = 6 s)
    // and is caused by rho_input crossing theta_ub.
    assert!(t_up > 1.0 && t_up < 6.0, "stepping started at {t_up} s");
    let at_switch = recs.iter().find(|r| r.t_s >= t_up).unwrap();
    assert!(
        at_switch.rho_input_m > s.theta_ub,
        "rho {} at switch",
        at_switch.rho_input_m
    );
    // Standing resumes after the obstacle has moved on, with rho_input below theta_lb.
    assert!(t_down > 6.0, "standing resumed at {t_down} s");
    let after = recs.iter().find(|r| r.t_s >= t_down).unwrap();
    assert!(
        after.rho_input_m < s.theta_lb,
        "rho {} at return",
        after.rho_input_m
    );
    assert_eq!(recs.last().unwrap().mode, Mode::Stand);
    // Standing where it stopped (`Command::Hold` holds where the robot stands again): at rest,
    // the CoM over the centre of its two feet, a standing width apart, and not far from the
    // start (measured: 0.17 m away, 5 mm off the centre).
    let last = recs.last().unwrap();
    let (l, r) = (last.left_foot_in_world, last.right_foot_in_world);
    let centre = [(l[0] + r[0]) / 2.0, (l[1] + r[1]) / 2.0];
    let off = (last.com_in_world[0] - centre[0]).hypot(last.com_in_world[1] - centre[1]);
    assert!(off < 0.02, "CoM {:?}, feet {l:?} {r:?}", last.com_in_world);
    assert!((l[1] - r[1]).abs() > 0.2, "feet {l:?} {r:?}");
    assert!(
        last.com_in_world[0].hypot(last.com_in_world[1]) < 0.3,
        "{:?}",
        last.com_in_world
    );
    assert!(last.com_vel_in_world[0].hypot(last.com_vel_in_world[1]) < 0.05);
    assert!(s.steps_taken >= 4);
    assert_eq!(s.solve.failures, 0);
}

#[test]
fn static_obstacle_slows_passes_beside_and_recovers_speed() {
    // Paper Result 2a: forward at 1.0 m/s with a static obstacle ahead (x = 3 m).
    let (recs, s) = run("static_obstacle.toml");
    assert_eq!(s.outcome, Outcome::S2StepAvoid, "{s:#?}");
    assert!(
        s.min_clearance_m.unwrap() > 0.1,
        "clearance {:?}",
        s.min_clearance_m
    );
    // Slows while approaching: some 1 s window before the obstacle is >= 10 % below command.
    let slowest = (0..6)
        .map(|i| mean_vx(&recs, 1.0 + 0.5 * i as f64, 2.0 + 0.5 * i as f64))
        .fold(f64::INFINITY, f64::min);
    assert!(slowest < 0.9, "slowest 1 s mean vx {slowest}");
    // Passes beside it: when level with the obstacle, laterally off its centre by > radius.
    let level = recs
        .iter()
        .find(|r| r.com_in_world[0] >= 3.0)
        .expect("never reached the obstacle");
    assert!(
        (level.com_in_world[1] - 0.05).abs() > 0.3,
        "y {} when level",
        level.com_in_world[1]
    );
    // Speed recovers: last 3 s within 10 % of the command.
    let v_end = mean_vx(&recs, 7.0, 10.0);
    assert!((v_end - 1.0).abs() < 0.1, "final mean vx {v_end}");
}

#[test]
fn two_crossing_obstacles_are_avoided_and_the_target_reached() {
    // Paper Result 2b: stepping toward a target (1.5, 0) while two obstacles cross the path from
    // opposite sides.
    let (recs, s) = run("two_obstacles.toml");
    assert_eq!(s.outcome, Outcome::S2StepAvoid, "{s:#?}");
    let clearance = s.min_clearance_m.expect("obstacles were present");
    assert!(clearance > 0.1, "clearance {clearance}");
    // Both obstacles came within their danger radius (0.9 m) of the CoM: each forced avoidance.
    for k in 0..2 {
        let closest = recs
            .iter()
            .filter_map(|r| {
                let o = r.obstacles_in_world[k];
                o[0].is_finite()
                    .then(|| (o[0] - r.com_in_world[0]).hypot(o[1] - r.com_in_world[1]))
            })
            .fold(f64::INFINITY, f64::min);
        assert!(closest < 0.9, "obstacle {k} closest {closest} m");
    }
    let d = (s.final_com_m[0] - 1.5).hypot(s.final_com_m[1]);
    assert!(d < 0.1, "final CoM {:?}", s.final_com_m);
}

#[test]
fn walks_forward_at_1_5_mps() {
    // Paper Result 1: 1.5 m/s forward, no obstacle.
    let (_, s) = run("walk_forward.toml");
    assert_eq!(s.outcome, Outcome::OkNoObstacle);
    let v = s.velocity_tracking.mean_velocity_mps;
    assert!((v[0] - 1.5).abs() < 0.15, "mean velocity {v:?} (10 % band)");
    assert!(v[1].abs() < 0.05, "lateral drift {v:?}");
    assert!(s.steps_taken >= 20);
}

#[test]
fn walks_sideways_at_0_5_mps() {
    // Paper Result 1: 0.5 m/s sideways, no obstacle.
    let (_, s) = run("walk_sideways.toml");
    assert_eq!(s.outcome, Outcome::OkNoObstacle);
    let v = s.velocity_tracking.mean_velocity_mps;
    assert!((v[1] - 0.5).abs() < 0.05, "mean velocity {v:?} (10 % band)");
    assert!(v[0].abs() < 0.05, "forward drift {v:?}");
}

#[test]
fn clarabel_is_selectable_and_reaches_the_same_behaviour() {
    // The generated solver is the default; `[planner] solver = "clarabel"` selects the
    // reference solver. Both solve the same QPs to 1e-8, so the closed loop must agree.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../specs/scenarios/mode_switch.toml");
    let text = std::fs::read_to_string(path).unwrap() + "\n[planner]\nsolver = \"clarabel\"\n";
    let sc = Scenario::parse(cassie_support::diag::SourceFile {
        name: "mode_switch+clarabel".into(),
        text,
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(sc.solver, cassie_scenario::scenario::SolverChoice::Clarabel);
    let (_, with_clarabel) = cassie_sim::simulate(&sc, |_| {}).unwrap_or_else(|e| panic!("{e}"));
    let (_, generated) = run("mode_switch.toml");
    assert_eq!(with_clarabel.outcome, generated.outcome);
    assert_eq!(
        with_clarabel.mode_switches.len(),
        generated.mode_switches.len()
    );
    for (a, b) in with_clarabel
        .mode_switches
        .iter()
        .zip(&generated.mode_switches)
    {
        // Same 5 ms MPC tick, or the next one.
        assert!(
            (a.t_s - b.t_s).abs() <= 0.0051,
            "switch at {} vs {}",
            a.t_s,
            b.t_s
        );
    }
    assert_eq!(with_clarabel.steps_taken, generated.steps_taken);
    let dc = (with_clarabel.min_clearance_m.unwrap() - generated.min_clearance_m.unwrap()).abs();
    assert!(dc < 1e-3, "min clearance differs by {dc} m");
}
