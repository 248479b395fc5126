//! The controller survives what a real network and a real robot do to it: the simulator server
//! injects seeded faults into its packets (loss, delay, corruption, a dead link, a NaN sensor,
//! the operator's e-stop) and the controller process runs against it on loopback, both ends in
//! real time (the controller asking for SCHED_FIFO, locked memory and a pinned core).
//!
//! The robot interface is `ideal` here: with the `cassie` interface the robot does not yet
//! stand on the estimate for long (the estimation issue), and these tests are about the link
//! and the supervisor. Every run is bounded by its simulated duration and the link timeout.
//! Each prints its tick latency distribution (packet received -> reply sent) for the record.

#[path = "common/udp.rs"]
mod udp;

use cassie_control::supervisor::SafetyMode;
use cassie_robot::ControlReport;
use cassie_scenario::Scenario;
use cassie_scenario::summary::Outcome;
use cassie_sim::faults::{FaultPlan, NanFault, TimeWindow, sensor_offset};
use cassie_sim::server::{EndReason, ServerReport};
use udp::{out_dir, over_udp_with};

#[path = "common/lockstep.rs"]
mod lockstep;

/// Standing still, real time, ideal robot interface.
fn stand(duration_s: f64) -> Scenario {
    lockstep::standing("stand_faults", duration_s)
}

fn run(test: &str, sc: &Scenario, faults: FaultPlan) -> (ControlReport, ServerReport) {
    let out = out_dir(test, "controller");
    let (c, s) = over_udp_with(sc, true, out.path(), faults);
    let link = c.summary.link.as_ref().expect("a link summary");
    let t = &link.tick_latency;
    eprintln!(
        "{test}: end {} | outcome {:?} | tick latency median {:.0} us, p99 {:.0}, p99.9 {:.0}, \
         max {:.0}, over 1 ms {} of {} | received {}, missed {}, reordered {}, rejected {} | \
         records dropped {} | {}",
        link.end,
        c.summary.outcome,
        t.median_us,
        t.p99_us,
        t.p999_us,
        t.max_us,
        t.over_deadline,
        t.count,
        link.packets_received,
        link.packets_missed,
        link.packets_reordered,
        link.packets_rejected,
        link.log_records_dropped,
        link.realtime_setup.line(),
    );
    eprintln!("{test}: server faults {:?}", s.faults);
    if let Some(safety) = &c.summary.safety {
        eprintln!(
            "{test}: supervisor {} since {:?}: {:?}",
            safety.final_mode,
            safety.damping_since_s,
            safety.events.iter().take(5).collect::<Vec<_>>()
        );
    }
    // Nothing is lost from the log: one record per tick run, none dropped by the ring.
    assert_eq!(link.log_records_dropped, 0, "{test}: records dropped");
    assert_eq!(
        c.result.log.records.len() as u64,
        link.ticks,
        "{test}: a record for every tick"
    );
    // Whatever the faults, the torques the robot received were finite and within the limits.
    assert_eq!(
        s.unsafe_torque_packets, 0,
        "{test}: unsafe torques on the wire"
    );
    assert!(s.max_torque_ratio <= 1.0, "{test}: {}", s.max_torque_ratio);
    (c, s)
}

fn assert_stood(test: &str, c: &ControlReport, s: &ServerReport, duration_s: f64) {
    assert_eq!(s.end, EndReason::Duration, "{test}: the plant stood");
    assert_eq!(c.summary.outcome, Outcome::OkNoObstacle, "{test}");
    assert_eq!(c.summary.link.as_ref().unwrap().end, "duration", "{test}");
    let safety = c.summary.safety.as_ref().unwrap();
    assert_eq!(safety.damping_since_s, None, "{test}: {:?}", safety.events);
    assert!(c.summary.simulated_s > duration_s - 0.01, "{test}");
}

/// 10 % of the robot's packets lost: the controller ticks on the newest packet it has (two
/// arrive per tick, so a tick rarely has none new) and stands 10 s.
#[test]
fn stands_10_s_with_10_percent_packet_loss() {
    let sc = stand(10.0);
    let faults = FaultPlan {
        seed: 1,
        loss: 0.1,
        ..Default::default()
    };
    let (c, s) = run("loss", &sc, faults);
    assert_stood("loss", &c, &s, 10.0);
    // 10 % of about 20 000 packets, within 6 sigma of the binomial (sigma ~ 42).
    let dropped = s.faults.dropped_loss as f64;
    let sent = (s.faults.sent + s.faults.dropped_loss) as f64;
    assert!(
        (dropped / sent - 0.1).abs() < 6.0 * (0.09 / sent).sqrt(),
        "{dropped}/{sent}"
    );
    assert!(c.summary.link.as_ref().unwrap().packets_missed > 1000);
}

/// 5 ms added to every packet from the robot: the controller acts on 5 ms old measurements
/// (the header's round trip says so) and stands 10 s; the stale-input watchdog (10 ms) stays
/// quiet.
#[test]
fn stands_10_s_with_5_ms_added_delay() {
    let sc = stand(10.0);
    let faults = FaultPlan {
        seed: 2,
        delay_ms: 5.0,
        ..Default::default()
    };
    let (c, s) = run("delay", &sc, faults);
    assert_stood("delay", &c, &s, 10.0);
    let link = c.summary.link.as_ref().unwrap();
    assert!(
        link.max_header_delay >= 5,
        "the round trip shows the delay: {}",
        link.max_header_delay
    );
}

/// Random bit flips in 5 % of the robot's packets: a flip that makes a reading impossible (or
/// NaN) damps, and the robot, without its controller, falls (the server ends the run). Whatever
/// the flips do, every torque packet the server receives is finite and within the limits
/// (checked by the server on every packet, in `run`).
#[test]
fn corrupted_packets_never_yield_unsafe_torques() {
    let sc = stand(3.0);
    let faults = FaultPlan {
        seed: 3,
        corrupt: 0.05,
        ..Default::default()
    };
    let (c, s) = run("corrupt", &sc, faults);
    assert!(s.faults.corrupted > 20, "{:?}", s.faults);
    let safety = c.summary.safety.as_ref().unwrap();
    assert!(
        safety
            .events
            .iter()
            .any(|e| e.trigger == "sensor_out_of_range" || e.trigger == "nonfinite_sensor"),
        "a corrupted reading was caught: {:?}",
        safety.events
    );
    assert_eq!(safety.final_mode, "damping");
}

/// The link goes down at 1.0 s: the stale-input watchdog damps within 10 ms of its 10 ms
/// timeout (the packet's age at the damping tick), and the damping mode stays latched after
/// the link comes back at 1.5 s.
#[test]
fn link_down_damps_within_10_ms_of_the_timeout() {
    let sc = stand(2.0);
    let faults = FaultPlan {
        seed: 4,
        link_down: vec![TimeWindow {
            t0_s: 1.0,
            t1_s: 1.5,
        }],
        ..Default::default()
    };
    let (c, _) = run("link_down", &sc, faults);
    let safety = c.summary.safety.as_ref().unwrap();
    let stale = safety
        .events
        .iter()
        .find(|e| e.trigger == "stale_input")
        .unwrap_or_else(|| panic!("no stale_input event: {:?}", safety.events));
    let timeout = cassie_control::supervisor::SupervisorConfig::default().stale_input_s;
    let late = stale.packet_age_s - timeout;
    eprintln!(
        "link_down: damping at t = {:.4} s, {:.1} ms after the last packet ({:.1} ms after the \
         timeout)",
        stale.t_s,
        stale.packet_age_s * 1e3,
        late * 1e3
    );
    assert!(
        (0.0..=0.010).contains(&late),
        "damped {:.1} ms after the timeout",
        late * 1e3
    );
    // The controller's clock and the server's simulated time agree to the server's lost
    // cycles (tens of ms on a loaded machine): a sanity check that this is the injected gap.
    assert!((0.98..1.1).contains(&stale.t_s), "at {}", stale.t_s);
    assert_eq!(
        safety.damping_since_s,
        Some(stale.t_s),
        "damping in the same tick"
    );
    assert_eq!(
        safety.final_mode, "damping",
        "latched after the link returned"
    );
}

/// The gyro reads NaN from 1.0 s: damping in the tick that uses the first such packet.
#[test]
fn nan_imu_damps_within_one_tick() {
    let sc = stand(2.0);
    let faults = FaultPlan {
        seed: 5,
        nan: vec![NanFault {
            sensor: "imu.gyro".into(),
            offset: sensor_offset("imu.gyro").expect("a sensor"),
            t_s: 1.0,
        }],
        ..Default::default()
    };
    let (c, _) = run("nan_imu", &sc, faults);
    let safety = c.summary.safety.as_ref().unwrap();
    let first = safety.events.first().expect("an event");
    assert_eq!(first.trigger, "nonfinite_sensor", "{:?}", safety.events);
    assert_eq!(
        first.field.as_deref(),
        Some("pelvis.vectorNav.angularVelocity[0]")
    );
    assert_eq!(
        safety.damping_since_s,
        Some(first.t_s),
        "damping in that tick"
    );
    assert_within_one_tick_of_arrival(first.packet_age_s);
    assert!((0.98..1.1).contains(&first.t_s), "at {}", first.t_s);
    assert_records_damp_from(&c, first.t_s);
}

/// The operator's e-stop at 1.0 s: damping within one tick; the robot (safe torque off, as a
/// real Cassie) then falls, the estimate's fall detector ends the run, and the outcome says so.
#[test]
fn radio_estop_damps_and_the_fall_ends_the_run() {
    let sc = stand(6.0);
    let faults = FaultPlan {
        seed: 6,
        radio_estop_s: Some(1.0),
        ..Default::default()
    };
    let (c, s) = run("estop", &sc, faults);
    let safety = c.summary.safety.as_ref().unwrap();
    let estop = safety
        .events
        .iter()
        .find(|e| e.trigger == "radio_estop")
        .unwrap_or_else(|| panic!("no e-stop event: {:?}", safety.events));
    assert!((0.98..1.1).contains(&estop.t_s), "at {}", estop.t_s);
    assert_within_one_tick_of_arrival(estop.packet_age_s);
    assert_eq!(safety.damping_since_s, Some(estop.t_s));
    assert_records_damp_from(&c, estop.t_s);
    let fall = safety
        .events
        .iter()
        .find(|e| e.trigger == "fall")
        .unwrap_or_else(|| panic!("no fall: {:?}", safety.events));
    assert!(fall.t_s > estop.t_s);
    assert_eq!(c.summary.link.as_ref().unwrap().end, "fall");
    assert_eq!(c.summary.outcome, Outcome::F2BalanceLost);
    assert_eq!(s.end, EndReason::Fall, "the plant fell too");
}

/// The packet that fired the trigger had arrived less than a tick before the tick that damped.
/// Packets arrive in order and every tick uses the newest, so no earlier packet carried the
/// fault (an earlier tick would have damped): damping came within one tick of the first faulty
/// packet's arrival. (Comparing with the fault's simulated time is only good to the server's
/// lost cycles.)
fn assert_within_one_tick_of_arrival(packet_age_s: f64) {
    assert!(
        packet_age_s < cassie_control::controller::CONTROL_DT_S,
        "the packet was {:.2} ms old",
        packet_age_s * 1e3
    );
}

/// Every record from `t_s` on is in damping mode (latched).
fn assert_records_damp_from(c: &ControlReport, t_s: f64) {
    for r in c.result.log.records.iter().filter(|r| r.t_s >= t_s) {
        let mode = r.whole_body.as_ref().and_then(|w| w.safety_mode);
        assert_eq!(mode, Some(SafetyMode::Damping), "at {}", r.t_s);
    }
}
