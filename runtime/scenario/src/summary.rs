//! Run outcome classification and `summary.json`.
//!
//! Outcomes follow the paper's Table I: F1 collision, F2 balance lost (in the reduced model: the
//! commanded CoP left the physical support region while standing), S1 avoided in stance,
//! S2 avoided by stepping; `OK_no_obstacle` for runs without obstacles.

use crate::log::{Mode, RunLog};
pub use crate::stats::Latency;
use crate::stats::{SolveStats, percentile_nearest_rank};
pub use cassie_control::planner::{SolveRecord, Switch};
use serde::{Serialize, Serializer};

fn mode_name<S: Serializer>(m: &Mode, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(m.as_str())
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EventKind {
    Collision {
        obstacle: usize,
    },
    SupportLeft {
        cop: [f64; 2],
        centre: [f64; 2],
    },
    NonFinite,
    /// Whole-body backend: the robot fell (pelvis too low, or a non-foot body hit the floor).
    Fall {
        what: &'static str,
    },
    /// Over UDP: the robot (or simulator) stopped answering.
    LinkLost,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    pub t_s: f64,
    pub kind: EventKind,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub log: RunLog,
    pub events: Vec<Event>,
    pub switches: Vec<Switch>,
    pub solves: Vec<SolveRecord>,
    pub steps_taken: usize,
    /// Backend `mujoco`: how the swing feet came down (None on the reduced model, whose feet
    /// land when and where placed).
    pub touchdowns: Option<TouchdownCounts>,
    /// Backend `mujoco`: the estimator's rejected inputs over the run.
    pub estimator_rejects: Option<EstimatorRejects>,
    /// Backend `mujoco` with a snapshot requested: the image written, or why not.
    pub robot_image: Option<Result<std::path::PathBuf, String>>,
    /// What the supervisor saw and did.
    pub safety: SafetyLog,
}

/// Safety events kept per run (counts go on beyond it).
pub const MAX_SAFETY_EVENTS: usize = 1000;

/// A supervisor trigger that became true, with the sensor value behind it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyEvent {
    pub t_s: f64,
    pub trigger: cassie_control::supervisor::Trigger,
    pub fault: Option<cassie_control::supervisor::SensorFault>,
    /// Age of the robot packet the tick used, s (for `stale_input`: the time since the last
    /// packet).
    pub packet_age_s: f64,
}

/// The supervisor's record of a run.
#[derive(Debug, Clone, Default)]
pub struct SafetyLog {
    pub events: Vec<SafetyEvent>,
    pub events_dropped: u64,
    /// Onsets per trigger, in `TRIGGERS` order.
    pub counts: [u64; cassie_control::supervisor::TRIGGERS.len()],
    pub damping_ticks: u64,
    pub damping_since_s: Option<f64>,
    pub clamped_torques: u64,
    pub nonfinite_torques: u64,
    pub final_mode: Option<cassie_control::supervisor::SafetyMode>,
}

/// `summary.json`'s `safety`: the supervisor's triggers and responses.
#[derive(Debug, Clone, Serialize)]
pub struct SafetySummary {
    /// The supervisor's mode at the end (`active`, `soft_start`, `damping`,
    /// `waiting_for_start`).
    pub final_mode: &'static str,
    /// When damping mode was first entered, s (controller time).
    pub damping_since_s: Option<f64>,
    pub damping_ticks: u64,
    /// How often each trigger became true, by name (every trigger listed, 0 included).
    pub counts: std::collections::BTreeMap<&'static str, u64>,
    /// The events in order (at most `MAX_SAFETY_EVENTS`; `events_dropped` beyond).
    pub events: Vec<SafetyEventOut>,
    pub events_dropped: u64,
    /// Torques the final clamp changed (beyond a drive's `torqueLimit`) or zeroed.
    pub clamped_torques: u64,
    pub nonfinite_torques: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SafetyEventOut {
    pub t_s: f64,
    pub trigger: &'static str,
    /// The packet field (C name) of a sensor trigger, and its value.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
    /// Age of the robot packet the tick used, s.
    pub packet_age_s: f64,
}

impl SafetySummary {
    pub fn of(log: &SafetyLog) -> SafetySummary {
        use cassie_control::supervisor::TRIGGERS;
        SafetySummary {
            final_mode: log.final_mode.map_or("none", |m| m.as_str()),
            damping_since_s: log.damping_since_s,
            damping_ticks: log.damping_ticks,
            counts: TRIGGERS
                .iter()
                .map(|t| (t.as_str(), log.counts[*t as usize]))
                .collect(),
            events: log
                .events
                .iter()
                .map(|e| SafetyEventOut {
                    t_s: e.t_s,
                    trigger: e.trigger.as_str(),
                    field: e.fault.map(|f| f.field.to_string()),
                    value: e.fault.map(|f| f.value).filter(|v| v.is_finite()),
                    packet_age_s: e.packet_age_s,
                })
                .collect(),
            events_dropped: log.events_dropped,
            clamped_torques: log.clamped_torques,
            nonfinite_torques: log.nonfinite_torques,
        }
    }
}

/// Touchdowns on the full robot, by when the swing foot was detected on the ground relative to
/// the end of the step period: before it (then double support until the step ends), after it
/// (single support extended), or not within the allowed delay (the step ended anyway).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct TouchdownCounts {
    pub early: usize,
    pub late: usize,
    pub undetected: usize,
}

/// The estimator's rejected inputs over a run ([`cassie_control::estimator::RejectCounts`]):
/// non-finite or implausible sensor groups (`quat`, `gyro`, `accel`, `joints`), bad `dt`,
/// skipped kinematics, replaced outputs, attitude resets (the integrated attitude far from the
/// IMU's: a gyro or IMU fault), and, as filtering rather than bad input, gated foot
/// measurements and gate lock-outs ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct EstimatorRejects {
    pub quat: u64,
    pub gyro: u64,
    pub accel: u64,
    pub joints: u64,
    pub dt: u64,
    pub kinematics: u64,
    pub output: u64,
    pub attitude_resets: u64,
    pub gated: u64,
    pub lockouts: u64,
}

impl From<cassie_control::estimator::RejectCounts> for EstimatorRejects {
    fn from(r: cassie_control::estimator::RejectCounts) -> Self {
        EstimatorRejects {
            quat: r.quat,
            gyro: r.gyro,
            accel: r.accel,
            joints: r.joints,
            dt: r.dt,
            kinematics: r.kinematics,
            output: r.output,
            attitude_resets: r.attitude_resets,
            gated: r.gated,
            lockouts: r.lockouts,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Outcome {
    #[serde(rename = "F1_collision")]
    F1Collision,
    #[serde(rename = "F2_balance_lost")]
    F2BalanceLost,
    #[serde(rename = "S1_stance_avoid")]
    S1StanceAvoid,
    #[serde(rename = "S2_step_avoid")]
    S2StepAvoid,
    #[serde(rename = "OK_no_obstacle")]
    OkNoObstacle,
    /// A run over UDP whose robot stopped answering before the end.
    #[serde(rename = "incomplete_link_lost")]
    Incomplete,
}

impl Outcome {
    /// Table I code (`F1`, `F2`, `S1`, `S2`, `OK`).
    pub fn code(self) -> &'static str {
        match self {
            Outcome::F1Collision => "F1",
            Outcome::F2BalanceLost => "F2",
            Outcome::S1StanceAvoid => "S1",
            Outcome::S2StepAvoid => "S2",
            Outcome::OkNoObstacle => "OK",
            Outcome::Incomplete => "LL",
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct SwitchOut {
    pub t_s: f64,
    #[serde(serialize_with = "mode_name")]
    pub from: Mode,
    #[serde(serialize_with = "mode_name")]
    pub to: Mode,
}

#[derive(Debug, Clone, Serialize)]
pub struct VelocityTracking {
    /// Averaging window at the end of the run, seconds.
    pub window_s: f64,
    pub mean_velocity_mps: [f64; 2],
    pub mean_command_mps: [f64; 2],
    /// |mean velocity - mean command| per axis.
    pub mean_error_mps: [f64; 2],
    /// RMS of (velocity - command) over the whole run, per axis.
    pub rms_error_mps: [f64; 2],
}

#[derive(Debug, Clone, Serialize)]
pub struct SolveSummary {
    pub count: usize,
    pub failures: usize,
    pub median_us: f64,
    pub p95_us: f64,
    pub p99_us: f64,
    /// The tail that matters at 200 Hz over a long run (one solve in a thousand).
    pub p999_us: f64,
    pub max_us: f64,
    pub median_iterations: f64,
    /// Solves the generated active-set solver handed to its interior-point fallback.
    pub fallbacks: usize,
    /// Per MPC tick (monitor + stepping MPC), as measured in the loop.
    pub per_tick: SolveStats,
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub outcome: Outcome,
    /// What the outcome, clearance and velocities are judged on: `plant` (a simulated robot's
    /// true state) or `controller` (the controller's own state, all a robot run has).
    pub judged_on: &'static str,
    /// The state the controller used: `estimated` (all a robot has) or `ground_truth` (a
    /// simulator's diagnosis).
    pub state_source: &'static str,
    /// The simulated robot's interface (`ideal` or `cassie`; MuJoCo runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot_io: Option<&'static str>,
    pub duration_s: f64,
    /// Simulated time actually run (shorter than `duration_s` after a fall).
    pub simulated_s: f64,
    pub min_clearance_m: Option<f64>,
    pub min_clearance_t_s: Option<f64>,
    pub mode_switches: Vec<SwitchOut>,
    pub steps_taken: usize,
    pub max_rho_input: f64,
    pub theta_ub: f64,
    pub theta_lb: f64,
    pub first_collision_t_s: Option<f64>,
    pub balance_lost_t_s: Option<f64>,
    pub velocity_tracking: VelocityTracking,
    pub final_com_m: [f64; 2],
    pub solve: SolveSummary,
    /// Backend `mujoco` only: whole-body tracking, estimation and OSC timing.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub whole_body: Option<WholeBodySummary>,
    /// A controller run over UDP: the link and the loop's timing.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkSummary>,
    /// The supervisor's triggers and responses (runs with the whole-body controller).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub safety: Option<SafetySummary>,
}

impl Summary {
    /// When the run first switched to `mode`.
    pub fn first_switch_to(&self, mode: Mode) -> Option<f64> {
        self.mode_switches
            .iter()
            .find(|s| s.to == mode)
            .map(|s| s.t_s)
    }
}

/// What the OS granted the control thread (`cassie-control`).
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct RealtimeSetup {
    /// `SCHED_FIFO <priority>`, or why not.
    pub scheduler: String,
    pub fifo: bool,
    /// All current and future pages locked in memory (no page faults in the loop), or why not.
    pub memory: String,
    pub locked: bool,
    /// The core the control thread is pinned to, or why not.
    pub cpu: String,
    pub pinned: Option<usize>,
}

impl RealtimeSetup {
    /// One line for the log.
    pub fn line(&self) -> String {
        format!(
            "real time: scheduler {} | memory {} | cpu {}",
            self.scheduler, self.memory, self.cpu
        )
    }
}

impl From<cassie_control::rt::RtReport> for RealtimeSetup {
    fn from(r: cassie_control::rt::RtReport) -> Self {
        RealtimeSetup {
            scheduler: r.scheduler,
            fifo: r.fifo,
            memory: r.memory,
            locked: r.locked,
            cpu: r.cpu,
            pinned: r.pinned,
        }
    }
}

/// A controller run over Cassie's UDP protocol.
#[derive(Debug, Clone, Serialize)]
pub struct LinkSummary {
    /// `lockstep` (every robot packet answered) or `realtime` (the controller's own 1 kHz).
    pub mode: &'static str,
    /// The robot's (or simulator's) address.
    pub robot: String,
    /// Control ticks run.
    pub ticks: u64,
    pub packets_received: u64,
    /// Datagrams that were not valid robot packets.
    pub packets_rejected: u64,
    /// Robot packets missed, from the headers' sequence numbers.
    pub packets_missed: u64,
    /// Lockstep: robot packets that answered an earlier packet than the last sent (repeats,
    /// dropped) and packets sent again after 20 ms of silence.
    pub packets_stale: u64,
    pub packets_retransmitted: u64,
    pub max_header_delay: u8,
    /// Packet received -> reply sent, on control ticks, microseconds.
    pub tick_latency: Latency,
    /// Reply sent -> next robot packet received (lockstep: the robot's cycle), microseconds.
    pub round_trip: Latency,
    /// Real time: tick start against its 1 kHz deadline, microseconds late.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tick_lateness: Option<Latency>,
    /// Real time: robot packets older than one already used (reordered), dropped.
    pub packets_reordered: u64,
    /// Tick records the logger thread's ring had no room for (0 unless the logger stalls).
    pub log_records_dropped: u64,
    /// The control thread's scheduler, memory lock and core.
    pub realtime_setup: RealtimeSetup,
    /// `duration`, `fall` (the estimate's fall detector), `link_lost` (no packet for the
    /// timeout) or `stopped` (Ctrl-C).
    pub end: &'static str,
}

/// Whole-body run statistics, over the records after `settle_s` (the start transient: the
/// pelvis height ramp and the first second of balance) unless stated.
#[derive(Debug, Clone, Serialize)]
pub struct WholeBodySummary {
    pub settle_s: f64,
    /// Max and RMS of |pelvis z - reference|, metres.
    pub pelvis_height_max_error_m: f64,
    pub pelvis_height_rms_error_m: f64,
    /// RMS of CoM - reference per axis (x, y), metres.
    pub com_rms_error_m: [f64; 2],
    pub com_max_error_m: [f64; 2],
    /// Estimated minus true pelvis position (x, y, z): RMS and max over the whole run, metres.
    pub estimator_pos_rms_error_m: [f64; 3],
    pub estimator_pos_max_error_m: [f64; 3],
    /// Same for the pelvis linear velocity, m/s.
    pub estimator_vel_rms_error_mps: [f64; 3],
    pub estimator_vel_max_error_mps: [f64; 3],
    /// The velocity error in the heading frame: each velocity (x forward, y left, z up) in its
    /// own pelvis heading, the estimate's in the estimated heading. A heading (yaw) error is
    /// unobservable from encoders and an IMU and rotates every world-frame velocity with it (at
    /// 1.5 m/s, 1.7 deg of heading is 0.045 m/s of world-frame y velocity); the balance
    /// controller acts on the heading-frame velocity. RMS and max, m/s.
    pub estimator_heading_vel_rms_error_mps: [f64; 3],
    pub estimator_heading_vel_max_error_mps: [f64; 3],
    /// Estimated minus true heading (yaw): RMS and max, degrees.
    pub estimator_yaw_rms_error_deg: f64,
    pub estimator_yaw_max_error_deg: f64,
    /// Estimated minus true pelvis roll and pitch: RMS and max over the whole run, degrees.
    pub estimator_tilt_rms_error_deg: [f64; 2],
    pub estimator_tilt_max_error_deg: [f64; 2],
    /// Horizontal position error at the end over the horizontal distance the pelvis travelled
    /// (m per m walked); `None` below 1 m travelled, where the ratio says nothing.
    pub estimator_drift_per_m: Option<f64>,
    /// OSC wall time per tick (dynamics, PD laws, QP fill and solve), microseconds, and ticks
    /// whose solve failed.
    pub osc_solve_median_us: f64,
    pub osc_solve_p95_us: f64,
    pub osc_solve_p99_us: f64,
    pub osc_solve_p999_us: f64,
    pub osc_solve_max_us: f64,
    pub osc_failures: usize,
    /// State estimator update per tick, microseconds (its share of `tick`, against the same
    /// 1 kHz deadline).
    pub estimator: Latency,
    /// Ticks whose OSC solve stopped at reduced accuracy (used, but flagged).
    pub osc_inaccurate: usize,
    /// Whole control tick (decode to torques), microseconds: the 1 kHz deadline is 1000.
    pub tick: Latency,
    /// Lockstep schedule: plans not ready when the (faster than real time) simulation reached
    /// their tick, which then waited for them. Not deadline misses: see `tick` and the MPC
    /// solve times for those.
    pub mpc_waits: usize,
    /// Why the run ended early, if it did (fall detector).
    pub fall: Option<String>,
    pub touchdowns: TouchdownCounts,
    pub estimator_rejects: EstimatorRejects,
}

/// `a` wrapped into [-pi, pi].
pub(crate) fn wrap_angle(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Start transient excluded from the whole-body tracking statistics.
pub const WHOLE_BODY_SETTLE_S: f64 = 2.0;

fn whole_body_summary(r: &RunResult) -> Option<WholeBodySummary> {
    let all: Vec<(f64, &crate::log::WholeBodyRecord)> = r
        .log
        .records
        .iter()
        .filter_map(|x| x.whole_body.as_ref().map(|w| (x.t_s, w)))
        .collect();
    if all.is_empty() {
        return None;
    }
    let late: Vec<_> = all
        .iter()
        .filter(|(t, _)| *t >= WHOLE_BODY_SETTLE_S)
        .map(|(_, w)| *w)
        .collect();
    // Ticks without a reference (damping mode) have NaN errors: left out.
    let rms = |v: &[f64]| {
        let n = v.iter().filter(|x| x.is_finite()).count();
        if n == 0 {
            0.0
        } else {
            (v.iter()
                .filter(|x| x.is_finite())
                .map(|x| x * x)
                .sum::<f64>()
                / n as f64)
                .sqrt()
        }
    };
    let maxabs = |v: &[f64]| {
        v.iter()
            .filter(|x| x.is_finite())
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    let hz: Vec<f64> = late
        .iter()
        .map(|w| w.pelvis_true[2] - w.pelvis_ref[2])
        .collect();
    let com =
        |a: usize| -> Vec<f64> { late.iter().map(|w| w.com_true[a] - w.com_ref[a]).collect() };
    let est = |a: usize| -> Vec<f64> {
        all.iter()
            .map(|(_, w)| w.pelvis_est[a] - w.pelvis_true[a])
            .collect()
    };
    let estv = |a: usize| -> Vec<f64> {
        all.iter()
            .map(|(_, w)| w.pelvis_vel_est[a] - w.pelvis_vel_true[a])
            .collect()
    };
    // World velocity into the heading frame of `yaw`.
    let heading = |v: &[f64; 3], yaw: f64| {
        let (s, c) = yaw.sin_cos();
        [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
    };
    let esth = |a: usize| -> Vec<f64> {
        all.iter()
            .map(|(_, w)| {
                heading(&w.pelvis_vel_est, w.pelvis_est[5])[a]
                    - heading(&w.pelvis_vel_true, w.pelvis_true[5])[a]
            })
            .collect()
    };
    let yaw: Vec<f64> = all
        .iter()
        .map(|(_, w)| wrap_angle(w.pelvis_est[5] - w.pelvis_true[5]).to_degrees())
        .collect();
    let tilt = |a: usize| -> Vec<f64> {
        all.iter()
            .map(|(_, w)| wrap_angle(w.pelvis_est[3 + a] - w.pelvis_true[3 + a]).to_degrees())
            .collect()
    };
    let travelled: f64 = all
        .windows(2)
        .map(|p| {
            let (a, b) = (&p[0].1.pelvis_true, &p[1].1.pelvis_true);
            (b[0] - a[0]).hypot(b[1] - a[1])
        })
        .sum();
    let drift = all.last().and_then(|(_, w)| {
        let e = (w.pelvis_est[0] - w.pelvis_true[0]).hypot(w.pelvis_est[1] - w.pelvis_true[1]);
        (travelled >= 1.0 && e.is_finite()).then(|| e / travelled)
    });
    let mut times: Vec<f64> = all.iter().map(|(_, w)| w.osc_solve_us).collect();
    times.sort_by(f64::total_cmp);
    let fall = r.events.iter().find_map(|e| match e.kind {
        EventKind::Fall { what } => Some(format!("{what} at t = {:.3} s", e.t_s)),
        _ => None,
    });
    Some(WholeBodySummary {
        settle_s: WHOLE_BODY_SETTLE_S,
        pelvis_height_max_error_m: maxabs(&hz),
        pelvis_height_rms_error_m: rms(&hz),
        com_rms_error_m: [rms(&com(0)), rms(&com(1))],
        com_max_error_m: [maxabs(&com(0)), maxabs(&com(1))],
        estimator_pos_rms_error_m: [rms(&est(0)), rms(&est(1)), rms(&est(2))],
        estimator_pos_max_error_m: [maxabs(&est(0)), maxabs(&est(1)), maxabs(&est(2))],
        estimator_vel_rms_error_mps: [rms(&estv(0)), rms(&estv(1)), rms(&estv(2))],
        estimator_vel_max_error_mps: [maxabs(&estv(0)), maxabs(&estv(1)), maxabs(&estv(2))],
        estimator_heading_vel_rms_error_mps: [rms(&esth(0)), rms(&esth(1)), rms(&esth(2))],
        estimator_heading_vel_max_error_mps: [maxabs(&esth(0)), maxabs(&esth(1)), maxabs(&esth(2))],
        estimator_yaw_rms_error_deg: rms(&yaw),
        estimator_yaw_max_error_deg: maxabs(&yaw),
        estimator_tilt_rms_error_deg: [rms(&tilt(0)), rms(&tilt(1))],
        estimator_tilt_max_error_deg: [maxabs(&tilt(0)), maxabs(&tilt(1))],
        estimator_drift_per_m: drift,
        osc_solve_median_us: percentile_nearest_rank(&times, 50.0),
        osc_solve_p95_us: percentile_nearest_rank(&times, 95.0),
        osc_solve_p99_us: percentile_nearest_rank(&times, 99.0),
        osc_solve_p999_us: percentile_nearest_rank(&times, 99.9),
        osc_solve_max_us: times.last().copied().unwrap_or(0.0),
        osc_failures: all
            .iter()
            .filter(|(_, w)| w.osc_status == crate::log::OscStatus::Failed)
            .count(),
        estimator: Latency::of(all.iter().map(|(_, w)| w.estimator_us), 1000.0),
        osc_inaccurate: all
            .iter()
            .filter(|(_, w)| w.osc_status == crate::log::OscStatus::Inaccurate)
            .count(),
        tick: Latency::of(all.iter().map(|(_, w)| w.tick_us), 1000.0),
        mpc_waits: r
            .log
            .records
            .iter()
            .filter(|x| x.mpc.is_some_and(|m| m.late))
            .count(),
        fall,
        touchdowns: r.touchdowns.unwrap_or_default(),
        estimator_rejects: r.estimator_rejects.unwrap_or_default(),
    })
}

pub fn classify(r: &RunResult, has_obstacles: bool) -> Outcome {
    // Every event is a failure; the first one decides the outcome.
    let first_fail = r.events.first();
    match first_fail.map(|e| e.kind) {
        Some(EventKind::Collision { .. }) => Outcome::F1Collision,
        Some(EventKind::LinkLost) => Outcome::Incomplete,
        Some(_) => Outcome::F2BalanceLost,
        None if !has_obstacles => Outcome::OkNoObstacle,
        None if r.switches.iter().any(|s| s.to == Mode::Step)
            || r.log.records.first().is_some_and(|x| x.mode == Mode::Step) =>
        {
            Outcome::S2StepAvoid
        }
        None => Outcome::S1StanceAvoid,
    }
}

pub fn summarize(
    r: &RunResult,
    duration_s: f64,
    has_obstacles: bool,
    per_tick: SolveStats,
) -> Summary {
    let recs = &r.log.records;
    let simulated_s = recs.last().map_or(0.0, |x| x.t_s);
    let (min_clearance_m, min_clearance_t_s) = recs
        .iter()
        .filter(|x| x.clearance_m.is_finite())
        .min_by(|a, b| a.clearance_m.total_cmp(&b.clearance_m))
        .map_or((None, None), |x| (Some(x.clearance_m), Some(x.t_s)));
    let window_s = (duration_s / 2.0).min(5.0);
    let tail: Vec<_> = recs
        .iter()
        .filter(|x| x.t_s >= simulated_s - window_s)
        .collect();
    let mean = |f: &dyn Fn(&crate::log::TickRecord) -> f64, v: &[&crate::log::TickRecord]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().map(|x| f(x)).sum::<f64>() / v.len() as f64
        }
    };
    let mv = [
        mean(&|x| x.com_vel_in_world[0], &tail),
        mean(&|x| x.com_vel_in_world[1], &tail),
    ];
    let mc = [
        mean(&|x| x.cmd_vel[0], &tail),
        mean(&|x| x.cmd_vel[1], &tail),
    ];
    let all: Vec<_> = recs.iter().collect();
    let rms = |a: usize| mean(&|x| (x.com_vel_in_world[a] - x.cmd_vel[a]).powi(2), &all).sqrt();
    let mut times: Vec<f64> = r
        .solves
        .iter()
        .filter(|s| s.ok)
        .map(|s| s.time_us)
        .collect();
    times.sort_by(f64::total_cmp);
    let mut iters: Vec<f64> = r
        .solves
        .iter()
        .filter(|s| s.ok)
        .map(|s| f64::from(s.iterations))
        .collect();
    iters.sort_by(f64::total_cmp);
    Summary {
        scenario: r.log.scenario.clone(),
        outcome: classify(r, has_obstacles),
        judged_on: if r.log.has_plant {
            "plant"
        } else {
            "controller"
        },
        state_source: "estimated",
        robot_io: None,
        duration_s,
        simulated_s,
        min_clearance_m,
        min_clearance_t_s,
        mode_switches: r
            .switches
            .iter()
            .map(|s| SwitchOut {
                t_s: s.t_s,
                from: s.from,
                to: s.to,
            })
            .collect(),
        steps_taken: r.steps_taken,
        max_rho_input: recs.iter().map(|x| x.rho_input_m).fold(0.0, f64::max),
        theta_ub: r.log.theta_ub,
        theta_lb: r.log.theta_lb,
        first_collision_t_s: r
            .events
            .iter()
            .find(|e| matches!(e.kind, EventKind::Collision { .. }))
            .map(|e| e.t_s),
        balance_lost_t_s: r
            .events
            .iter()
            .find(|e| !matches!(e.kind, EventKind::Collision { .. }))
            .map(|e| e.t_s),
        velocity_tracking: VelocityTracking {
            window_s,
            mean_velocity_mps: mv,
            mean_command_mps: mc,
            mean_error_mps: [(mv[0] - mc[0]).abs(), (mv[1] - mc[1]).abs()],
            rms_error_mps: [rms(0), rms(1)],
        },
        final_com_m: recs.last().map_or([0.0; 2], |x| x.com_in_world),
        whole_body: whole_body_summary(r),
        link: None,
        safety: r.safety.final_mode.map(|_| SafetySummary::of(&r.safety)),
        solve: SolveSummary {
            count: r.solves.len(),
            failures: r.solves.iter().filter(|s| !s.ok).count(),
            median_us: percentile_nearest_rank(&times, 50.0),
            p95_us: percentile_nearest_rank(&times, 95.0),
            p99_us: percentile_nearest_rank(&times, 99.0),
            p999_us: percentile_nearest_rank(&times, 99.9),
            max_us: times.last().copied().unwrap_or(0.0),
            median_iterations: percentile_nearest_rank(&iters, 50.0),
            fallbacks: r.solves.iter().filter(|s| s.fallback).count(),
            per_tick,
        },
    }
}
