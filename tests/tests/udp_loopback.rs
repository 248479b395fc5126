//! The controller over Cassie's UDP protocol on loopback, against the simulator server: the same
//! run in process and over UDP in lockstep logs the same bytes (the controller's `log.csv`, the
//! plant's `plant.csv`); the robot stands 10 s over UDP; the mode switch over UDP ends as it does
//! in process; and in real time (both ends on the wall clock) the robot stands with the link's
//! latency reported. Loopback addresses only, ports chosen by the OS; every run bounded by its
//! simulated duration and the link timeout.

#[path = "common/udp.rs"]
mod udp;

use cassie_control::StateSource;
use cassie_scenario::{RobotIo, Scenario};
use cassie_sim::server::EndReason;
use lockstep::parse;
use std::path::{Path, PathBuf};
use udp::{out_dir, over_udp, read};

#[path = "common/lockstep.rs"]
mod lockstep;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// In lockstep the in-process backend and the UDP pair run the same code on the same bytes: the
/// logs are identical, cell for cell, for both robot interfaces. 1.3 s walking past an obstacle
/// (MPC plans adopted, steps, half-spaces, a push), on the estimate. (At 1.41 s the `cassie`
/// interface run tips over, the estimate's fall detector fires, and the UDP controller ends
/// there while the in-process run goes on to its end: the comparison stops before.)
#[test]
fn lockstep_over_udp_logs_exactly_what_the_in_process_run_logs() {
    for io in [RobotIo::Ideal, RobotIo::Cassie] {
        let mut sc = parse(
            "udp_equivalence",
            r#"
name = "udp_equivalence"
duration_s = 1.3
backend = "mujoco"
start_mode = "step"
[command]
kind = "velocity"
velocity = [0.2, 0.0]
[[obstacle]]
position = [1.0, 0.4]
velocity = [0.0, -0.2]
radius = 0.2
danger_radius = 0.6
[mujoco]
push = [{ t_s = 0.8, duration_s = 0.1, force_n = [0.0, 20.0, 0.0] }]
"#,
        );
        sc.mujoco.robot_io = io;
        let name = io.as_str();
        let (result, summary) = cassie_sim::simulate(&sc, |_| {}).expect("in process");
        let in_process = out_dir("equivalence", &format!("{name}-in-process"));
        cassie_sim::write_outputs(in_process.path(), &result, &summary, false).expect("write");
        let udp = out_dir("equivalence", &format!("{name}-controller"));
        let (control, server) = over_udp(&sc, false, udp.path());
        let server_dir = out_dir("equivalence", &format!("{name}-server"));
        cassie_sim::server::write_outputs(server_dir.path(), &server).expect("server outputs");

        assert_eq!(server.end, EndReason::Duration, "{name}");
        assert_eq!(server.rejected_packets, 0, "{name}");
        let link = control.summary.link.as_ref().expect("a link summary");
        assert_eq!(link.end, "duration", "{name}");
        assert_eq!(
            (link.packets_rejected, link.packets_missed),
            (0, 0),
            "{name}"
        );
        assert_eq!(
            link.max_header_delay, 1,
            "{name}: lockstep answers every packet"
        );
        let (a, b) = (
            read(&in_process.path().join("log.csv")),
            read(&udp.path().join("log.csv")),
        );
        assert_eq!(a.lines().count(), 1 + 1300, "{name}");
        assert!(a == b, "{name}: controller logs differ (in process vs UDP)");
        let (a, b) = (
            read(&in_process.path().join("plant.csv")),
            read(&server_dir.path().join("plant.csv")),
        );
        assert_eq!(a.lines().count(), 1 + 1300, "{name}");
        assert!(
            a == b,
            "{name}: plant logs differ (in process vs the server)"
        );
        // Something happened in that run: steps were taken and MPC plans adopted.
        assert!(
            summary.steps_taken >= 2,
            "{name}: {} steps",
            summary.steps_taken
        );
        assert!(
            summary.solve.count > 250,
            "{name}: {} solves",
            summary.solve.count
        );
    }
}

/// Standing 10 s over UDP (lockstep, ideal robot interface, on the estimate): the plant's true
/// pelvis stays within 2 cm of the commanded 0.9 m after the 1 s height ramp and 1 s of
/// settling, as in process.
#[test]
fn stands_10_s_over_udp() {
    let sc = Scenario::load(&root().join("specs/scenarios/mujoco/stand.toml")).expect("stand");
    let mut sc = sc;
    sc.duration_s = 10.0;
    sc.mujoco.robot_io = RobotIo::Ideal;
    let out = out_dir("stand", "controller");
    let (control, server) = over_udp(&sc, false, out.path());
    assert_eq!(server.end, EndReason::Duration, "server ended early");
    assert_eq!(server.steps, 20_000);
    assert!(
        server.result.events.is_empty(),
        "{:?}",
        server.result.events
    );
    let z_err = server
        .result
        .log
        .records
        .iter()
        .filter(|r| r.t_s >= 2.0)
        .filter_map(|r| r.whole_body.map(|w| (w.pelvis_true[2] - 0.9).abs()))
        .fold(0.0, f64::max);
    assert!(z_err < 0.02, "true pelvis height error {z_err} m");
    let s = &control.summary;
    assert!(s.simulated_s > 9.99, "{}", s.simulated_s);
    assert_eq!(s.judged_on, "controller");
    assert_eq!(s.state_source, "estimated");
    let link = s.link.as_ref().expect("link");
    assert_eq!(
        link.packets_received - link.packets_stale,
        20_000,
        "{link:?}"
    );
    assert_eq!(link.packets_retransmitted, 0, "nothing is lost on loopback");
    assert_eq!(link.tick_latency.count, 10_000);
}

/// The paper's mode switch (Result 3) on MuJoCo over UDP, on the estimate: it switches and ends
/// as the same scenario does in process (the same switches, steps, end and clearance), with the
/// ideal interface so that only the link differs. Whether it ends standing is the controller's
/// business, not the link's.
#[test]
fn the_mode_switch_over_udp_ends_as_in_process() {
    let mut sc = Scenario::load(&root().join("specs/scenarios/mujoco/mode_switch.toml"))
        .expect("mode switch");
    sc.mujoco.state = StateSource::Estimated;
    sc.mujoco.robot_io = RobotIo::Ideal;
    let (_, in_process) = cassie_sim::simulate(&sc, |_| {}).expect("in process");
    let out = out_dir("mode_switch", "controller");
    let (control, server) = over_udp(&sc, false, out.path());
    let udp = &control.summary;
    let switches = |s: &cassie_scenario::summary::Summary| {
        s.mode_switches
            .iter()
            .map(|w| (w.t_s, w.from, w.to))
            .collect::<Vec<_>>()
    };
    assert_eq!(switches(udp), switches(&in_process));
    assert!(!switches(udp).is_empty(), "it stepped to avoid");
    assert_eq!(udp.steps_taken, in_process.steps_taken);
    // The outcome on the plant's truth, from the server's records, is the in-process one. (A
    // fall ends the controller at its own fall detector, before the plant's: the server then
    // stops with it.)
    if in_process.outcome == cassie_scenario::summary::Outcome::F2BalanceLost {
        assert_eq!(udp.outcome, in_process.outcome);
        assert_ne!(server.end, EndReason::Duration);
        return;
    }
    assert_eq!(server.end, EndReason::Duration);
    let server_clearance = server
        .result
        .log
        .records
        .iter()
        .map(|r| r.clearance_m)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(Some(server_clearance), in_process.min_clearance_m);
}

/// Both ends in real time (the server at 2 kHz on the wall clock, the controller at its own
/// 1 kHz on the newest packet): the robot stands 3 s, and the controller reports its tick
/// latency. Runs alone (`.config/nextest.toml`): it is timing on a shared machine.
#[test]
fn stands_in_real_time_over_udp() {
    let mut sc = Scenario::load(&root().join("specs/scenarios/mujoco/stand.toml")).expect("stand");
    sc.duration_s = 3.0;
    sc.mujoco.robot_io = RobotIo::Ideal;
    let out = out_dir("realtime", "controller");
    let (control, server) = over_udp(&sc, true, out.path());
    assert!(
        server.result.events.is_empty(),
        "{:?}",
        server.result.events
    );
    let link = control.summary.link.as_ref().expect("link");
    assert_eq!(link.mode, "realtime");
    assert_eq!(link.end, "duration");
    assert!(control.summary.simulated_s > 2.9);
    // About 2 robot packets per tick arrive (2 kHz against 1 kHz); the ticks read the newest.
    assert!(link.packets_received > 4000, "{link:?}");
    let lat = link.tick_latency;
    assert!(link.ticks > 2900, "{link:?}");
    // Latency is measured on ticks with a new packet: most of them (2 arrive per tick).
    assert!(lat.count > 2500, "{lat:?}");
    assert!(
        lat.median_us < 1000.0,
        "packet -> reply median {} us",
        lat.median_us
    );
    println!(
        "real time: {link:#?}\nserver: late cycles {}, timed-out cycles {}",
        server.late_cycles, server.timed_out_cycles
    );
}
