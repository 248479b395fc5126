//! The whole-body controller: one call per 1 kHz tick, the robot's measurements in, motor
//! torques and a fixed-size telemetry record out (paper Sec. II-D).
//!
//! Per tick: decode the measurements, estimate the state (contact-aided filter; the feet the
//! contact schedule loads), choose the state the controller uses (the estimate; the simulator's
//! true state only as a diagnosis, `StateSource::GroundTruth`), adopt the newest MPC plan, detect
//! touchdowns, build the OSC reference, solve the OSC, pass the torques through the supervisor.
//!
//! The MPCs run in their own thread ([`crate::mpc_worker`]) at 200 Hz: every fifth tick (and at
//! once after a touchdown) the tick posts the state and the gait; the answer is adopted by a later
//! tick. Under [`MpcSchedule::Lockstep`] (simulation, whose time is virtual) the answer to a
//! request made at tick k is adopted at exactly tick k + latency, waiting for it if need be, so
//! runs are deterministic; under [`MpcSchedule::Realtime`] the tick adopts whatever answer has
//! arrived and never waits. A plan is adopted only if no touchdown happened after it was asked
//! for (the gait's epoch), and its CoM reference segment starts at the request's state and time.
//!
//! CoM reference between MPC solves: the LIPM from the state at the request, under the CoP the
//! MPC commands, `p(tau) = u + (p0 - u) cosh(w tau) + v0/w sinh(w tau)`, with the LIPM
//! acceleration `w^2 (p - u)` as feed-forward, so the OSC realises the planned CoP. A
//! [`Sway`] replaces the MPC with a sinusoidal CoM reference (with its exact acceleration).
//!
//! Stepping: the step clock is the gait's (0.4 s steps); the swing foot's toe and heel track a
//! [`SwingTrajectory`] to the step MPC's foothold, refit at every adopted plan. The swing ends on
//! contact, the step on the clock: a swing foot detected on the ground (kinematic test,
//! [`swing_foot_down`]) before the period ends joins the support at once, and the robot is in
//! double support until the clock ends the step; one still in the air at the end keeps
//! descending and single support is extended until it is detected (or [`MAX_LATE_TOUCHDOWN_S`]
//! passes). At the step's end the foot's measured position becomes the new stance foot and the
//! MPC replans at once. In single support the CoM is tracked along x only: the line-contact
//! foot can move the CoP along itself (toe to heel) but not across.
//!
//! A run that starts stepping begins with a weight shift in double support
//! ([`GAIT_INITIATION_S`]) toward the first stance foot, which the planner fixes at rest; the
//! step clock starts after it. A switch from standing to stepping does the same when the CoM
//! would fall away from the chosen stance foot ([`SWITCH_SHIFT_COP_FRACTION`]): it lifts the
//! swing foot once the CoM's lateral capture point is where the stepping orbit has it.
//!
//! The first tick initialises (estimator from the first measurements, posture, the planner's
//! hold point and feet, the first stance) and may take a few milliseconds; every later tick
//! allocates nothing.

use crate::command::Command;
use crate::estimator::{Estimator, EstimatorParams, RejectCounts, SpringContact, pelvis_pose};
use crate::mpc_worker::{MpcRequest, MpcResponse, MpcWorker, PlannerGone, RequestKind};
use crate::obstacles::Tracks;
use crate::osc::{OscController, OscError, OscReference, OscStatus};
use crate::planner::{Gait, Planner, PlannerConfig, PlannerError, Switch, TickSolves};
use crate::robot::NU;
use crate::sensors::Sensors;
use crate::speed_trim::SpeedTrim;
use crate::supervisor::{PacketInfo, SafetyTelemetry, Supervisor, SupervisorConfig, TickSafety};
use crate::swing::SwingTrajectory;
use crate::types::{Mode, Side};
use cassie_abi::CassieOut;
use cassie_generated::cassie::{NQ, NV, Tick};
use cassie_generated::osc::COM_WEIGHT;
use cassie_support::mpc::lipm_flow;
use std::time::Instant;

/// Control period (1 kHz).
pub const CONTROL_DT_S: f64 = 0.001;
/// MPC period in control ticks (200 Hz).
pub const MPC_EVERY_TICKS: u64 = 5;
/// Time over which the pelvis height reference moves from the start height to the command.
pub const HEIGHT_RAMP_S: f64 = 1.0;
/// After a touchdown the new stance foot is kept out of the estimator's leg-kinematics update
/// for this long (s): at the scheduled touchdown the foot may still be landing or bouncing, and
/// anchoring a moving foot corrupts the pelvis velocity (the IMU bridges the gap).
pub const ESTIMATOR_SETTLE_S: f64 = 0.03;
/// Touchdown detection: the swing foot counts as down within this height of the stance foot.
pub const CONTACT_HEIGHT_M: f64 = 0.003;
/// A swing foot that has stopped descending also counts as down within this slope times its
/// horizontal distance from the stance foot, above [`CONTACT_HEIGHT_M`]. The relative height is
/// measured along the estimate's vertical, so a tilt between it and the ground (the IMU's roll
/// or pitch error, a floor's slope) reads as a height difference that grows with the feet's
/// separation. tan 1 degree: the estimator's roll/pitch error target. Measured (MuJoCo walking
/// sideways, on the estimate through Cassie's interface): a foot truly down read 3.1-5.3 mm
/// above the stance foot for 70 ms (roll error 0.35 degrees over 0.57 m), single support ran
/// 38 ms late and the CoM reached 1.08 m/s, past what the next step could catch.
pub const GROUND_TILT_TOLERANCE: f64 = 0.0175;
/// Descent speed below which a low swing foot has stopped, m/s. The swing reference still
/// descends at 0.1 m/s at (and after) the scheduled touchdown, so a foot tracking it in the air
/// moves faster than this until the ground stops it.
pub const STALLED_MPS: f64 = 0.03;
/// A touchdown is not detected before this fraction of the step period (lift-off transients).
pub const TOUCHDOWN_EARLIEST_PHASE: f64 = 0.6;
/// A step overdue by this long ends without a detected contact (the planner must go on).
pub const MAX_LATE_TOUCHDOWN_S: f64 = 0.1;
/// CoM x/y task weights in single support (see the reference construction).
pub const SINGLE_SUPPORT_COM_WEIGHT: [f64; 2] = [COM_WEIGHT[0], 0.0];
/// Gait initiation: a run that starts stepping first shifts its weight in double support for
/// this long, the CoM accelerating uniformly toward the first stance foot, and only then lifts
/// the other foot. Lifting at once from rest put the CoM 13 cm beside the lone stance foot: it
/// fell toward the swing side at up to 0.76 m/s and the first step had to land 0.3 m out.
pub const GAIT_INITIATION_S: f64 = 0.3;
/// CoM speed toward the first stance foot at the end of the weight shift, m/s.
pub const GAIT_INITIATION_SPEED_MPS: f64 = 0.15;
/// A switch from standing to stepping lifts the swing foot only once the CoM would not fall
/// away from the stance foot: otherwise it first shifts its weight in double support, the CoP
/// this fraction of the way from the stance foot to the swing foot, for at most
/// [`SWITCH_SHIFT_MAX_S`]. Lifting at once after a forward push (MuJoCo, 50 N x 0.2 s, on the
/// estimate) left the CoM 14 cm beside the lone stance foot at rest: it reached 0.9 m/s toward
/// the swing side within the first step, and the robot fell two steps later. With the CoP all
/// the way on the swing foot the light foot leaves the ground (Fig. 8B on the true state fell
/// in 5 of 6 sweep runs).
pub const SWITCH_SHIFT_COP_FRACTION: f64 = 0.75;
/// Longest weight shift at a switch, s. A push is what usually makes the switch, and the first
/// step must come soon: against 0.3 s, the largest push survived on the estimate through
/// Cassie's interface went forward 50 -> 70 N (sideways unchanged) and on the true state
/// backward 50 -> 90 N (forward 100 -> 60 N, 100 N still survived); a pelvis-height sweep of
/// nine scenarios on the estimate ended as they should in 49 of 72 runs against 48. With the
/// first step one node short ([`crate::planner::SWITCH_FIRST_STEP_NODES`]), 0.1 s against
/// 0.15 s: of 80 pushes (30-200 N, four directions, estimate and true state) 66 survived
/// against 60, backward on the estimate 50 -> 150 N and on the true state 90 -> 100 N, no
/// direction worse (0.05 s: 64). The seven switching scenarios over IMU seeds 1-4 x 7 pelvis
/// heights ended as they should in 196 of 196 runs, MuJoCo Table I 12 of 20 cells on the
/// estimate and 9 on the true state, as with 0.15 s.
pub const SWITCH_SHIFT_MAX_S: f64 = 0.1;
/// Time over which a sway's amplitude fades in (the reference starts at rest).
pub const SWAY_FADE_S: f64 = 2.0;
/// Plan requests remembered while unanswered (real time can post before the last is answered).
const IN_FLIGHT: usize = 4;
/// Longest tick-to-tick interval the estimator and the step clock accept, s (a longer gap is
/// a stalled loop; the clock does not jump).
pub const MAX_TICK_DT_S: f64 = 0.01;

/// Which state the whole-body controller uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateSource {
    /// The contact-aided estimator fed with the robot's measurements (default; all a robot has).
    Estimated,
    /// The simulator's true state, passed in by an in-process simulation (a diagnosis, not a
    /// result; the estimate is still computed and logged).
    GroundTruth,
}

impl StateSource {
    /// Every source with its name in scenario files, summaries and command lines.
    pub const NAMED: [(&'static str, StateSource); 2] = [
        ("estimated", StateSource::Estimated),
        ("ground_truth", StateSource::GroundTruth),
    ];

    /// `estimated` or `ground_truth`.
    pub fn name(self) -> &'static str {
        match self {
            StateSource::Estimated => "estimated",
            StateSource::GroundTruth => "ground_truth",
        }
    }

    /// The source of a name of [`Self::NAMED`].
    pub fn from_name(name: &str) -> Option<StateSource> {
        Self::NAMED
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, s)| *s)
    }
}

/// The horizontal velocity the MPCs get as the LIPM state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpcVelocity {
    /// The whole-body CoM velocity (default).
    Com,
    /// The angular momentum about the point on the ground below the CoM, over `m H` (the ALIP
    /// state): the CoM velocity plus the centroidal angular momentum's share, `L_com / (m H)`.
    /// Gravity alone changes that momentum on a line foot, while the swing leg's motion moves
    /// the CoM velocity but not it, so it is the quantity the pendulum model predicts.
    AngularMomentum,
}

/// A sinusoidal CoM reference replacing the MPC's: `amplitude sin(2 pi f t)` along one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sway {
    pub amplitude_m: f64,
    pub frequency_hz: f64,
    /// 0 = x, 1 = y.
    pub axis: usize,
}

/// When an MPC answer is adopted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpcSchedule {
    /// The answer to a request made at tick k is adopted at tick k + `latency_ticks` (at least
    /// 1), waiting for it if it is late: deterministic, for simulation in lockstep. It models a
    /// robot whose MPC always finishes within that many ticks; late answers are counted.
    Lockstep { latency_ticks: u32 },
    /// The newest answer is adopted when it arrives; the tick never waits (the robot).
    Realtime,
}

impl Default for MpcSchedule {
    fn default() -> Self {
        MpcSchedule::Lockstep { latency_ticks: 1 }
    }
}

/// Wall-time budget of one MPC solve on the robot, s: within the 5 ms between the 200 Hz
/// requests, so an answer is never older than one period plus this. Measured (mode switch,
/// closed loop, generated solver): p99.9 1.0 ms.
pub const REALTIME_MPC_BUDGET_S: f64 = 0.004;
/// Wall-time budget of one OSC solve on the robot, s: half the 1 ms tick, which also
/// estimates, evaluates the dynamics and fills the QP (about 10 us together). Measured
/// (recorded closed-loop sequence): median 12 us, max 0.3 ms.
pub const REALTIME_OSC_BUDGET_S: f64 = 0.0005;

/// Everything the controller is configured with.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    pub planner: PlannerConfig,
    pub state: StateSource,
    /// Commanded pelvis height while standing, m.
    pub pelvis_height_m: f64,
    pub mpc_velocity: MpcVelocity,
    pub sway: Option<Sway>,
    pub mpc_schedule: MpcSchedule,
    pub estimator: EstimatorParams,
    pub supervisor: SupervisorConfig,
    /// The robot has Cassie's drives: a motor's torque falls with its speed (the drives clip to
    /// [`crate::robot::speed_torque_limit`]) and reaches the joint 3 ms late. The OSC then
    /// bounds each torque by that limit and damps the knee-spring mode the two let grow
    /// ([`crate::osc::SPRING_MODE_DAMPING`]). Off only for a simulated robot with ideal
    /// actuators.
    pub cassie_drives: bool,
    /// Wall-time budget of one OSC solve, s (see [`OscController::with_budget`]); the MPC's
    /// is [`PlannerConfig::solve_budget_s`]. Unbounded by default; [`Self::realtime_budgets`]
    /// sets the robot's.
    pub osc_budget_s: f64,
}

/// FACTS: pelvis height 0.9 m standing.
pub const DEFAULT_PELVIS_HEIGHT_M: f64 = 0.9;

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            planner: PlannerConfig::default(),
            state: StateSource::Estimated,
            pelvis_height_m: DEFAULT_PELVIS_HEIGHT_M,
            mpc_velocity: MpcVelocity::Com,
            sway: None,
            mpc_schedule: MpcSchedule::default(),
            estimator: EstimatorParams::default(),
            supervisor: SupervisorConfig::default(),
            cassie_drives: true,
            osc_budget_s: f64::INFINITY,
        }
    }
}

impl ControllerConfig {
    /// The robot's solve budgets ([`REALTIME_MPC_BUDGET_S`], [`REALTIME_OSC_BUDGET_S`]) when
    /// the MPC answers are adopted in real time; lockstep simulation stays unbounded, so that
    /// its runs do not depend on the load of the machine that simulates them.
    pub fn with_schedule_budgets(mut self) -> Self {
        if self.mpc_schedule == MpcSchedule::Realtime {
            self.planner.solve_budget_s = REALTIME_MPC_BUDGET_S;
            self.osc_budget_s = REALTIME_OSC_BUDGET_S;
        }
        self
    }
}

/// Why the controller could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error(transparent)]
    Planner(#[from] PlannerError),
    #[error(transparent)]
    Osc(#[from] OscError),
    #[error("cannot start the MPC thread: {0}")]
    Thread(#[from] std::io::Error),
}

/// One tick's inputs.
#[derive(Debug, Clone, Copy)]
pub struct TickInput<'a> {
    /// Controller time, seconds (0 at the first tick).
    pub t_s: f64,
    /// The robot's latest packet, decoded.
    pub robot: &'a CassieOut,
    /// The obstacles now.
    pub tracks: &'a Tracks,
    /// The command in force (with its preview).
    pub command: &'a Command,
    /// Diagnosis only: the simulator's true `(q, v)`, used under `StateSource::GroundTruth`.
    pub ground_truth: Option<(&'a [f64; NQ], &'a [f64; NV])>,
    /// What the transport knows of the packet (its age, missed packets, header delay, a
    /// non-finite field): the supervisor's link checks.
    pub packet: PacketInfo,
}

/// How a swing foot came down, relative to the end of the step period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TouchdownKind {
    /// Detected before the period ended (double support until it ends).
    Early,
    /// Detected after it (single support was extended).
    Late,
    /// Not detected within [`MAX_LATE_TOUCHDOWN_S`]; the step ended anyway.
    Undetected,
}

/// A step's end: the foot that landed and where (world x/y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touchdown {
    pub side: Side,
    pub pos_in_world: [f64; 2],
    pub kind: TouchdownKind,
}

/// An MPC plan adopted this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcTelemetry {
    /// When it was asked for (controller time).
    pub t_request_s: f64,
    pub solves: TickSolves,
    /// Lockstep: the answer was not ready when the simulation reached its tick, and the tick
    /// waited for it (a lockstep simulation runs faster than real time, so this is not a missed
    /// real-time deadline). Always false in real time: the tick never waits.
    pub late: bool,
}

/// Wall-clock costs of the tick, microseconds (never in the deterministic log).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickTiming {
    /// Whole tick (decode to torques), less any lockstep wait for the MPC.
    pub tick_us: f64,
    /// OSC step (dynamics, PD laws, QP fill and solve).
    pub osc_us: f64,
    /// State estimator update.
    pub estimator_us: f64,
    /// Time the tick waited for a late MPC answer (lockstep only).
    pub mpc_wait_us: f64,
}

/// The fixed-size record of one tick: what the controller knew and did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Telemetry {
    pub t_s: f64,
    pub mode: Mode,
    /// Stance foot while stepping.
    pub stance: Option<Side>,
    /// Feet the contact schedule loads (left, right).
    pub support: [bool; 2],
    /// Standing-MPC rho_input of the current step (the mode-switch monitor), metres.
    pub rho_input_m: f64,
    /// CoP of the plan in force (NaN under a sway reference).
    pub cop_in_world: [f64; 2],
    pub cmd_vel: [f64; 2],
    /// The offset the speed trim adds to the walking command the MPCs get, m/s
    /// ([`crate::speed_trim`]; zero unless stepping under a velocity command).
    pub speed_trim: [f64; 2],
    /// The gait's footholds (left, right).
    pub feet: [[f64; 2]; 2],
    /// The estimator's rejected inputs so far (cumulative).
    pub estimator_rejects: RejectCounts,
    /// CoM position and velocity of the state the controller used.
    pub com: [f64; 3],
    pub com_vel: [f64; 3],
    /// CoM x/y reference and pelvis reference position (x, y from the CoM reference, z height).
    pub com_ref: [f64; 2],
    pub pelvis_ref: [f64; 3],
    /// The estimator's pelvis pose `[x, y, z, roll, pitch, yaw]` and linear velocity.
    pub pelvis_est: [f64; 6],
    pub pelvis_vel_est: [f64; 3],
    /// Torques sent, output side, motor order (after the supervisor).
    pub torque: [f64; NU],
    /// Contact forces the OSC commanded, 3 per contact point.
    pub osc_forces: [f64; 12],
    pub osc_status: OscStatus,
    pub osc_iterations: u32,
    /// A plan adopted this tick.
    pub mpc: Option<MpcTelemetry>,
    /// A mode switch the adopted plan made (timed at its request).
    pub switch: Option<Switch>,
    /// A step that ended this tick.
    pub touchdown: Option<Touchdown>,
    /// The supervisor's checks, mode and torque masks.
    pub safety: SafetyTelemetry,
    /// The planner thread has stopped; the last plan is kept.
    pub planner_lost: bool,
    pub timing: TickTiming,
}

/// What one tick returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    /// Output-side motor torques to send, N m, motor order: finite and within the limits.
    pub torque: [f64; NU],
    pub telemetry: Telemetry,
}

/// A plan request in flight.
#[derive(Debug, Clone, Copy)]
struct Pending {
    seq: u64,
    t_request_s: f64,
    /// Tick at which a lockstep schedule adopts it.
    due_tick: u64,
    /// CoM x/y state at the request (start of the reference segment).
    x0: [[f64; 2]; 2],
    gait_epoch: u64,
    /// The gait's clock when asked.
    t_in_step: f64,
    /// The request told the planner of a touchdown.
    reported_touchdown: bool,
}

/// The CoM reference segment of the plan in force: start time, start state per axis, CoP.
#[derive(Debug, Clone, Copy)]
struct Segment {
    t0: f64,
    x0: [[f64; 2]; 2],
    cop: [f64; 2],
}

/// Set at the first tick.
#[derive(Debug, Clone, Copy)]
struct Start {
    /// Controller time of the start-up (0, or a reset's tick): the ramps and the weight
    /// shift run from it.
    t0: f64,
    com0: [f64; 2],
    z0: f64,
    /// Gait initiation: the lateral direction toward the first stance foot.
    initiation: Option<f64>,
}

/// A weight shift in double support before the first step after a switch to stepping (see
/// [`SWITCH_SHIFT_COP_FRACTION`]): the step clock and the plan requests wait while it runs.
#[derive(Debug, Clone, Copy)]
struct WeightShift {
    t0: f64,
    /// Lateral stance and swing foot positions (y).
    stance_y: f64,
    swing_y: f64,
}

impl WeightShift {
    /// The lateral capture point's distance from the stance foot toward the swing foot that the
    /// periodic stepping gait has at lift-off: for the LIPM orbit with the CoM halfway between
    /// feet `w` apart at each touchdown, `d = w / 2` and `v = omega d tanh(omega T / 2)`, so
    /// `xi = d - v / omega = d (1 - tanh(omega T / 2))` (5.7 cm for 0.27 m, 0.4 s, 0.9 m).
    fn orbit_capture_offset(&self, omega: f64) -> f64 {
        let d = 0.5 * (self.swing_y - self.stance_y).abs();
        d * (1.0 - (0.5 * omega * Gait::step_period_s()).tanh())
    }

    /// The lateral capture point (`y + vy / omega`) from the stance foot toward the swing foot.
    fn capture_offset(&self, y: f64, vy: f64, omega: f64) -> f64 {
        (y + vy / omega - self.stance_y) * (self.swing_y - self.stance_y).signum()
    }

    /// The CoM would fall away from the stance foot faster than the gait's orbit does.
    fn needed(&self, y: f64, vy: f64, omega: f64) -> bool {
        self.capture_offset(y, vy, omega) > self.orbit_capture_offset(omega)
    }
}

/// The swing foot: side, trajectory of its centre, toe and heel offsets from the centre.
#[derive(Debug, Clone, Copy)]
struct Swing {
    side: Side,
    traj: SwingTrajectory,
    offsets: [[f64; 3]; 2],
}

pub struct Controller {
    config: ControllerConfig,
    estimator: Estimator,
    osc: OscController,
    mpc: MpcWorker,
    supervisor: Supervisor,
    omega: f64,
    start: Option<Start>,
    ticks: u64,
    last_t: f64,
    gait: Gait,
    rho: f64,
    segment: Option<Segment>,
    /// Requests not yet answered, by `seq % IN_FLIGHT` (real time may post a new one before the
    /// last is answered; a late answer is still adopted if it is the newest).
    in_flight: [Option<Pending>; IN_FLIGHT],
    /// The newest request posted and not yet answered.
    latest: Option<u64>,
    /// The newest request whose answer was adopted.
    adopted_seq: u64,
    planner_lost: bool,
    /// Feet carrying load this tick: both while standing, the stance foot while stepping.
    stance: [bool; 2],
    swing: Option<Swing>,
    replan: bool,
    /// Last touchdown time per foot: the estimator trusts a new stance foot only once the
    /// impact has settled.
    touched_down_at: [f64; 2],
    /// The feet the estimator's leg kinematics use (schedule and measured springs).
    contact: SpringContact,
    /// When the step clock reached the step period with the swing foot still in the air.
    overdue_since: Option<f64>,
    /// The swing foot detected on the ground before the step period ended (double support).
    landed_early: Option<Side>,
    /// The weight shift under way after a switch to stepping.
    shift: Option<WeightShift>,
    /// The walking command's integral trim (stepping under a velocity command only).
    speed_trim: SpeedTrim,
}

impl Controller {
    /// Builds the planner (every MPC solver, in its own thread), the OSC and the estimator.
    /// Allocates; the first [`Controller::tick`] finishes the start-up.
    pub fn new(config: ControllerConfig) -> Result<Controller, ControllerError> {
        let k = cassie_generated::cassie::KEYFRAME_Q;
        // Placeholder support until the first measurements (`restart` at the first tick).
        let feet = [[0.0, 0.135], [0.0, -0.135]];
        let planner = Planner::new(&config.planner, [0.0, 0.0], feet)?;
        let gait = planner.gait;
        let mut osc = OscController::with_budget(config.planner.solver, &k, config.osc_budget_s)?;
        osc.set_cassie_drives(config.cassie_drives);
        let mpc = MpcWorker::spawn(planner)?;
        Ok(Controller {
            estimator: Estimator::with_params(&k, &[0.0; NV], config.estimator),
            osc,
            mpc,
            supervisor: Supervisor::new(config.supervisor),
            omega: cassie_generated::mpc::STAND.omega2.sqrt(),
            start: None,
            ticks: 0,
            last_t: 0.0,
            gait,
            rho: 0.0,
            segment: None,
            in_flight: [None; IN_FLIGHT],
            latest: None,
            adopted_seq: 0,
            planner_lost: false,
            stance: [true, true],
            swing: None,
            replan: false,
            touched_down_at: [f64::NEG_INFINITY; 2],
            contact: SpringContact::default(),
            overdue_since: None,
            landed_early: None,
            speed_trim: SpeedTrim::default(),
            shift: None,
            config,
        })
    }

    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The estimator (for its rejection counts and diagnostics).
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// The gait as the tick sees it.
    pub fn gait(&self) -> &Gait {
        &self.gait
    }

    /// First tick: the estimator from the first measurements, the OSC's posture, the planner's
    /// hold point and support, and (when starting to step) the first stance, asked of the planner
    /// thread and waited for (the robot is at rest; this is start-up, not the loop).
    fn start_up(&mut self, s: &Sensors, input: &TickInput) {
        self.estimator = Estimator::from_first_sample(s, self.config.estimator);
        let (q0, v0) = match (self.config.state, input.ground_truth) {
            (StateSource::GroundTruth, Some((q, v))) => (*q, *v),
            _ => self.estimator.state(),
        };
        self.osc.set_posture(&q0);
        let t = self.osc.dynamics(&q0, &v0);
        let foot = |k: usize| {
            let p = &t.contact_pos;
            [
                0.5 * (p[6 * k] + p[6 * k + 3]),
                0.5 * (p[6 * k + 1] + p[6 * k + 4]),
            ]
        };
        let feet = [foot(0), foot(1)];
        let com0 = [t.com[0], t.com[1]];
        let z0 = t.pelvis_pos[2];
        let seq = self.mpc.post(MpcRequest {
            seq: 0,
            kind: RequestKind::Start { com0, feet },
            t_s: input.t_s,
            x0: [com0[0], 0.0, com0[1], 0.0],
            gait: self.gait,
            tracks: *input.tracks,
            command: *input.command,
        });
        let mut initiation = None;
        match self.mpc.wait_for(seq) {
            Ok(r) => {
                self.gait = r.gait;
                if self.config.sway.is_none()
                    && let Some(side) = r.first_stance
                {
                    initiation = Some((feet[side.index()][1] - com0[1]).signum());
                }
            }
            Err(PlannerGone) => self.planner_lost = true,
        }
        self.start = Some(Start {
            t0: input.t_s,
            com0,
            z0,
            initiation,
        });
    }

    /// One control tick. Never panics and never allocates after the first; see the module docs.
    pub fn tick(&mut self, input: &TickInput) -> TickOutput {
        let t_clock = Instant::now();
        let t_s = input.t_s;
        let (mut safety, restart) = self.supervisor.begin_tick(t_s, input.robot, &input.packet);
        if restart {
            self.restart();
        }
        let sensors = Sensors::from_packet(input.robot, t_s);
        if self.supervisor.passive() {
            return self.passive_tick(input, &sensors, safety, t_clock);
        }
        let first = self.start.is_none();
        if first {
            self.start_up(&sensors, input);
        }
        let start = self.start.unwrap_or(Start {
            t0: 0.0,
            com0: [0.0; 2],
            z0: DEFAULT_PELVIS_HEIGHT_M,
            initiation: None,
        });
        let dt = if first {
            0.0
        } else {
            (t_s - self.last_t).clamp(0.0, MAX_TICK_DT_S)
        };
        let tick = self.ticks;
        self.ticks += 1;
        self.last_t = t_s;

        let settled = std::array::from_fn(|k| t_s - self.touched_down_at[k] >= ESTIMATOR_SETTLE_S);
        let est_stance = self.contact.update(&sensors, self.stance, settled);
        let t_est = Instant::now();
        let (qe, ve) = if first {
            self.estimator.state()
        } else {
            self.estimator.update(&sensors, est_stance, dt)
        };
        let estimator_us = t_est.elapsed().as_secs_f64() * 1e6;
        let (q, v): ([f64; NQ], [f64; NV]) = match (self.config.state, input.ground_truth) {
            (StateSource::GroundTruth, Some((q, v))) => (*q, *v),
            _ => (qe, ve),
        };
        let t_ctrl = self.osc.dynamics(&q, &v);
        let (com_c, comv_c) = com_state(t_ctrl, &v);

        // 1. The plan asked for earlier, if it is due (lockstep) or has arrived (real time).
        let (mpc_telemetry, switch, mpc_wait_us) = self.adopt_plan(t_s, tick, &q, &v);

        // 2. Touchdown (contact-driven swing, clock-driven step): a swing foot detected on the
        // ground before the step period ends joins the support at once (double support until
        // the clock ends the step); one still in the air at the end keeps descending (single
        // support is extended) until detected or MAX_LATE_TOUCHDOWN_S. The step ends where the
        // foot landed, not where it was planned.
        let t_ctrl = self.osc.dynamics(&q, &v);
        let mut end_step = None;
        if let Some(sw) = &self.swing {
            let side = sw.side;
            let phase = self.gait.t_in_step / Gait::step_period_s();
            let down =
                phase >= TOUCHDOWN_EARLIEST_PHASE && swing_foot_down(t_ctrl, &v, side.index());
            let overdue_s = self.overdue_since.map_or(0.0, |t0| t_s - t0);
            if down && self.overdue_since.is_none() {
                self.landed_early = Some(side);
                self.touched_down_at[side.index()] = t_s;
                self.swing = None;
            } else if down || overdue_s > MAX_LATE_TOUCHDOWN_S {
                self.touched_down_at[side.index()] = t_s;
                end_step = Some(if down {
                    TouchdownKind::Late
                } else {
                    TouchdownKind::Undetected
                });
            }
        } else if self.landed_early.is_some() && self.gait.step_overdue() {
            end_step = Some(TouchdownKind::Early);
        }
        let mut touchdown = None;
        if let Some(kind) = end_step
            && let Some((side, _planned)) = self.gait.touchdown()
        {
            let pts = foot_points(t_ctrl, side.index());
            let landed = mid(pts[0], pts[1]);
            self.gait.feet[side.index()] = [landed[0], landed[1]];
            touchdown = Some(Touchdown {
                side,
                pos_in_world: [landed[0], landed[1]],
                kind,
            });
            self.swing = None;
            self.landed_early = None;
            self.replan = true;
            self.overdue_since = None;
        }
        if self.gait.step_overdue() && self.landed_early.is_none() {
            self.overdue_since.get_or_insert(t_s);
        }
        if self.gait.mode == Mode::Step && matches!(input.command, Command::Velocity(_)) {
            let com = [com_c[0], com_c[1]];
            self.speed_trim.tick(
                dt,
                input.command.velocity_at(t_s),
                input.tracks.clearance(com),
            );
            if touchdown.is_some() {
                self.speed_trim.touchdown(t_s, com);
            }
        } else {
            self.speed_trim.reset();
        }

        // A weight shift after a switch ends once the CoM would stay with the stance foot (or
        // at its time limit): the reference goes on from the measured state under the shift's
        // CoP until the plan asked for now lifts the swing foot.
        let omega = self.omega;
        if let Some(sh) = self.shift
            && (!sh.needed(com_c[1], comv_c[1], omega) || t_s - sh.t0 >= SWITCH_SHIFT_MAX_S)
        {
            self.shift = None;
            self.replan = true;
            if let Some(seg) = &mut self.segment {
                seg.t0 = t_s;
                seg.x0 = [[com_c[0], comv_c[0]], [com_c[1], comv_c[1]]];
            }
        }

        // 3. Reference: gait initiation, sway, or the MPC's CoP through the LIPM; a new plan is
        // asked for every MPC period and after a touchdown.
        let t_run = t_s - start.t0;
        let initiating = start.initiation.is_some() && t_run < GAIT_INITIATION_S;
        let (com_ref, com_vel_ref, com_acc_ref, cop) = if let Some(dir) = start.initiation
            && initiating
        {
            // Reported CoP: the LIPM's for this acceleration, `p - a / w^2` (toward the swing
            // foot, pushing the CoM toward the stance foot).
            let a = dir * GAIT_INITIATION_SPEED_MPS / GAIT_INITIATION_S;
            let p = [start.com0[0], start.com0[1] + 0.5 * a * t_run * t_run];
            (
                p,
                [0.0, a * t_run],
                [0.0, a],
                [p[0], p[1] - a / (omega * omega)],
            )
        } else if let Some(sw) = &self.config.sway {
            let (p, vel, acc) = sway_reference(sw, start.com0, t_run);
            (p, vel, acc, [f64::NAN; 2])
        } else {
            // The MPC pauses between a detected or overdue touchdown and the end of the step:
            // its decision for this step (the foothold) is already executed or being executed,
            // and replanning it would move a foot that is down (measured: replanning during the
            // double support cost 10-20 % of the walking speed). The current segment, under the
            // stance foot, continues; the next MPC tick starts the next step.
            let paused =
                self.overdue_since.is_some() || self.landed_early.is_some() || self.shift.is_some();
            let due = tick.is_multiple_of(MPC_EVERY_TICKS) && !paused;
            if (due || (self.segment.is_none() && self.latest.is_none()) || self.replan)
                && !self.planner_lost
            {
                self.replan = false;
                let comv_mpc = match self.config.mpc_velocity {
                    MpcVelocity::Com => [comv_c[0], comv_c[1]],
                    MpcVelocity::AngularMomentum => alip_velocity(t_ctrl, &v, self.stance),
                };
                self.request_plan(
                    t_s,
                    tick,
                    [com_c[0], comv_mpc[0], com_c[1], comv_mpc[1]],
                    [[com_c[0], comv_c[0]], [com_c[1], comv_c[1]]],
                    input,
                );
            }
            let seg = self.segment.unwrap_or(Segment {
                t0: t_s,
                x0: [[com_c[0], 0.0], [com_c[1], 0.0]],
                cop: start.com0,
            });
            let tau = t_s - seg.t0;
            let mut p = [0.0; 2];
            let mut vel = [0.0; 2];
            let mut acc = [0.0; 2];
            for a in 0..2 {
                (p[a], vel[a]) = lipm_flow(omega, tau, seg.x0[a][0], seg.x0[a][1], seg.cop[a]);
                acc[a] = omega * omega * (p[a] - seg.cop[a]);
            }
            (p, vel, acc, seg.cop)
        };
        let (h_ref, hd_ref) = ramp(start.z0, self.config.pelvis_height_m, t_run, HEIGHT_RAMP_S);

        // 4. Contact schedule (time-based, from the step clock) and swing targets; the OSC.
        self.stance = match (self.gait.mode, &self.swing) {
            (Mode::Step, Some(sw)) => {
                let k = sw.side.index();
                [k != 0, k != 1]
            }
            _ => [true, true],
        };
        let t_ctrl = self.osc.dynamics(&q, &v);
        let mut contact_acc = [0.0; 12];
        if let Some(sw) = &self.swing {
            let k = sw.side.index();
            let r = sw.traj.at(t_s);
            for (j, o) in sw.offsets.iter().enumerate() {
                let row = 3 * (2 * k + j);
                for a in 0..3 {
                    let p = t_ctrl.contact_pos[row + a];
                    let vel = dot(&t_ctrl.contact_jac[(row + a) * NV..(row + a + 1) * NV], &v);
                    contact_acc[row + a] = r.a[a]
                        + cassie_generated::osc::SWING_KP * (r.p[a] + o[a] - p)
                        + cassie_generated::osc::SWING_KD * (r.v[a] - vel);
                }
            }
        }
        let reference = OscReference {
            com: com_ref,
            com_vel: com_vel_ref,
            com_acc: com_acc_ref,
            pelvis_height: h_ref,
            pelvis_height_vel: hd_ref,
            yaw: 0.0,
            stance: self.stance,
            contact_acc,
            // In single support the CoM is an inverted pendulum over a line-contact foot: its
            // horizontal motion is governed by where the MPC puts the next foot, not by tracking
            // (which would fight the stance foot); only double support tracks the planned CoM.
            com_weight: if self.stance == [true, true] {
                [COM_WEIGHT[0], COM_WEIGHT[1]]
            } else {
                SINGLE_SUPPORT_COM_WEIGHT
            },
        };
        let out = self.osc.tick(t_s, &q, &v, &reference);
        let plan_ok = mpc_telemetry.map(|m| m.solves.iter().all(|r| r.ok));
        self.supervisor.check_solves(
            &mut safety,
            out.status == OscStatus::Failed,
            plan_ok,
            self.planner_lost,
        );
        let (tilt, height) = fall_measures(self.osc.dynamics(&qe, &ve));
        self.supervisor.check_fall(&mut safety, tilt, height);
        let (torque, safety) = self
            .supervisor
            .finish_tick(safety, Some(&out.tau), input.robot);

        // The step clock starts with the first step, after the weight shift.
        if !initiating && self.shift.is_none() {
            self.gait.advance_clock_until_touchdown(dt);
        }

        let telemetry = Telemetry {
            t_s,
            mode: self.gait.mode,
            stance: (self.gait.mode == Mode::Step).then_some(self.gait.stance),
            support: self.stance,
            rho_input_m: self.rho,
            cop_in_world: cop,
            cmd_vel: input.command.velocity_at(t_s),
            speed_trim: self.speed_trim.offset(),
            feet: self.gait.feet,
            estimator_rejects: self.estimator.rejects(),
            com: com_c,
            com_vel: comv_c,
            com_ref,
            pelvis_ref: [com_ref[0], com_ref[1], h_ref],
            pelvis_est: pelvis_pose(&qe),
            pelvis_vel_est: [ve[0], ve[1], ve[2]],
            torque,
            osc_forces: out.forces,
            osc_status: out.status,
            osc_iterations: out.iterations,
            mpc: mpc_telemetry,
            switch,
            touchdown,
            safety,
            planner_lost: self.planner_lost,
            timing: TickTiming {
                // A lockstep wait is virtual time (the simulation waits, a robot would adopt the
                // plan later): not the tick's cost.
                tick_us: (t_clock.elapsed().as_secs_f64() * 1e6 - mpc_wait_us).max(0.0),
                osc_us: out.solve_us,
                estimator_us,
                mpc_wait_us,
            },
        };
        TickOutput { torque, telemetry }
    }

    /// A tick without the controller's output (waiting for the radio's start, or damping): the
    /// estimator goes on while its input is sound, the fall measures are taken, and the
    /// supervisor's damping torques are sent. No plan is asked for.
    fn passive_tick(
        &mut self,
        input: &TickInput,
        sensors: &Sensors,
        mut safety: TickSafety,
        t_clock: Instant,
    ) -> TickOutput {
        let t_s = input.t_s;
        let dt = (t_s - self.last_t).clamp(0.0, MAX_TICK_DT_S);
        self.ticks += 1;
        self.last_t = t_s;
        let started = self.start.is_some();
        let (qe, ve) = if started && !safety.input_bad() {
            self.estimator.update(sensors, [true, true], dt)
        } else {
            self.estimator.state()
        };
        let t_est = self.osc.dynamics(&qe, &ve);
        let (com, com_vel) = com_state(t_est, &ve);
        if started {
            let (tilt, height) = fall_measures(t_est);
            self.supervisor.check_fall(&mut safety, tilt, height);
        }
        let (torque, safety) = self.supervisor.finish_tick(safety, None, input.robot);
        let nan2 = [f64::NAN; 2];
        let telemetry = Telemetry {
            t_s,
            mode: self.gait.mode,
            stance: None,
            support: self.stance,
            rho_input_m: self.rho,
            cop_in_world: nan2,
            cmd_vel: input.command.velocity_at(t_s),
            speed_trim: self.speed_trim.offset(),
            feet: self.gait.feet,
            estimator_rejects: self.estimator.rejects(),
            com,
            com_vel,
            com_ref: nan2,
            pelvis_ref: [f64::NAN; 3],
            pelvis_est: pelvis_pose(&qe),
            pelvis_vel_est: [ve[0], ve[1], ve[2]],
            torque,
            osc_forces: [0.0; 12],
            osc_status: OscStatus::Skipped,
            osc_iterations: 0,
            mpc: None,
            switch: None,
            touchdown: None,
            safety,
            planner_lost: self.planner_lost,
            timing: TickTiming {
                tick_us: t_clock.elapsed().as_secs_f64() * 1e6,
                osc_us: 0.0,
                estimator_us: 0.0,
                mpc_wait_us: 0.0,
            },
        };
        TickOutput { torque, telemetry }
    }

    /// Asks the supervisor to leave damping mode: the next tick starts up again from the
    /// measurements (estimator, posture, planner) with a soft start. A trigger still true then
    /// damps again at once.
    pub fn request_reset(&mut self) {
        self.supervisor.request_reset();
    }

    /// The supervisor (its configuration, mode and counts).
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// Forgets the run so far: the next active tick is a start-up.
    fn restart(&mut self) {
        self.start = None;
        self.segment = None;
        self.in_flight = [None; IN_FLIGHT];
        self.latest = None;
        self.stance = [true, true];
        self.swing = None;
        self.replan = false;
        self.touched_down_at = [f64::NEG_INFINITY; 2];
        self.contact = SpringContact::default();
        self.speed_trim.reset();
        self.overdue_since = None;
        self.landed_early = None;
        self.shift = None;
        self.rho = 0.0;
    }

    /// Posts a plan request with the current gait.
    fn request_plan(
        &mut self,
        t_s: f64,
        tick: u64,
        x0_mpc: [f64; 4],
        x0_segment: [[f64; 2]; 2],
        input: &TickInput,
    ) {
        let seq = self.mpc.post(MpcRequest {
            seq: 0,
            kind: RequestKind::Plan,
            t_s,
            x0: x0_mpc,
            gait: self.gait,
            tracks: *input.tracks,
            command: input.command.shifted(self.speed_trim.offset()),
        });
        let latency = match self.config.mpc_schedule {
            MpcSchedule::Lockstep { latency_ticks } => u64::from(latency_ticks.max(1)),
            MpcSchedule::Realtime => 1,
        };
        self.latest = Some(seq);
        self.in_flight[(seq % IN_FLIGHT as u64) as usize] = Some(Pending {
            seq,
            t_request_s: t_s,
            due_tick: tick + latency,
            x0: x0_segment,
            gait_epoch: self.gait.epoch,
            t_in_step: self.gait.t_in_step,
            reported_touchdown: self.gait.just_touched_down,
        });
    }

    /// Adopts a plan when its time has come (lockstep: the newest request's due tick; real time:
    /// any newer answer as it arrives): returns its telemetry, the switch it made and how long
    /// the tick waited for it.
    fn adopt_plan(
        &mut self,
        t_s: f64,
        tick: u64,
        q: &[f64; NQ],
        v: &[f64; NV],
    ) -> (Option<MpcTelemetry>, Option<Switch>, f64) {
        let Some(latest) = self.latest else {
            return (None, None, 0.0);
        };
        let mut waited_us = 0.0;
        let mut late = false;
        let response: MpcResponse = match self.config.mpc_schedule {
            MpcSchedule::Lockstep { .. } => {
                let due = self.in_flight[(latest % IN_FLIGHT as u64) as usize]
                    .is_none_or(|p| tick >= p.due_tick);
                if !due {
                    return (None, None, 0.0);
                }
                let t0 = Instant::now();
                match self.mpc.poll().filter(|r| r.seq >= latest) {
                    Some(r) => r,
                    None => match self.mpc.wait_for(latest) {
                        Ok(r) => {
                            late = true;
                            waited_us = t0.elapsed().as_secs_f64() * 1e6;
                            r
                        }
                        Err(PlannerGone) => {
                            self.planner_lost = true;
                            self.latest = None;
                            return (None, None, 0.0);
                        }
                    },
                }
            }
            MpcSchedule::Realtime => match self.mpc.poll() {
                Some(r) if r.seq > self.adopted_seq => r,
                _ => {
                    if !self.mpc.is_alive() {
                        self.planner_lost = true;
                        self.latest = None;
                    }
                    return (None, None, 0.0);
                }
            },
        };
        // The request this answers (an answer older than the ring holds is dropped).
        let slot = (response.seq % IN_FLIGHT as u64) as usize;
        let Some(p) = self.in_flight[slot].filter(|p| p.seq == response.seq) else {
            return (None, None, waited_us);
        };
        self.adopted_seq = response.seq;
        for f in &mut self.in_flight {
            if f.is_some_and(|x| x.seq <= response.seq) {
                *f = None;
            }
        }
        if response.seq >= latest {
            self.latest = None;
        }
        let Some(out) = response.output else {
            return (None, None, waited_us);
        };
        let telemetry = MpcTelemetry {
            t_request_s: p.t_request_s,
            solves: out.solves,
            late,
        };
        // A touchdown since the request makes the plan stale: the touchdown has asked for a new
        // one already.
        // So does a weight shift under way: the request was made before it began (none is
        // made during it).
        if p.gait_epoch != self.gait.epoch || self.shift.is_some() {
            return (Some(telemetry), None, waited_us);
        }
        let g = response.gait;
        self.gait.mode = g.mode;
        self.gait.stance = g.stance;
        self.gait.next_foothold = g.next_foothold;
        if p.reported_touchdown {
            self.gait.just_touched_down = false;
        }
        if g.mode == Mode::Step {
            // The planner's clock at the request (a switch's first-step offset after a
            // switch) plus the time since.
            let elapsed = (self.gait.t_in_step - p.t_in_step).max(0.0);
            let since_request = if out.switch.is_some() {
                t_s - p.t_request_s
            } else {
                elapsed
            };
            self.gait.t_in_step = (g.t_in_step + since_request).min(Gait::step_period_s());
        }
        self.rho = out.rho_input_m;
        self.segment = Some(Segment {
            t0: p.t_request_s,
            x0: p.x0,
            cop: out.cop,
        });
        let t_ctrl = self.osc.dynamics(q, v);
        if let Some(sw) = out.switch
            && sw.from == Mode::Stand
            && sw.to == Mode::Step
            && self.swing.is_none()
        {
            let (com, comv) = com_state(t_ctrl, v);
            let stance = self.gait.stance;
            let shift = WeightShift {
                t0: t_s,
                stance_y: self.gait.feet[stance.index()][1],
                swing_y: self.gait.feet[stance.other().index()][1],
            };
            if shift.needed(com[1], comv[1], self.omega) {
                // Double support under a CoP toward the swing foot (the CoM accelerates toward
                // the stance foot) and at the capture point along x (the CoM comes to rest).
                self.shift = Some(shift);
                // The clock holds the planner's first-step offset through the shift.
                self.gait.t_in_step = g.t_in_step;
                self.segment = Some(Segment {
                    t0: t_s,
                    x0: [[com[0], comv[0]], [com[1], comv[1]]],
                    cop: [
                        com[0] + comv[0] / self.omega,
                        shift.stance_y
                            + SWITCH_SHIFT_COP_FRACTION * (shift.swing_y - shift.stance_y),
                    ],
                });
                return (Some(telemetry), out.switch, waited_us);
            }
        }
        if self.gait.mode == Mode::Step && self.landed_early.is_none() {
            let side = self.gait.stance.other();
            let target = self.gait.next_foothold;
            match &mut self.swing {
                Some(sw) if sw.side == side => {
                    if let Some(tg) = target {
                        sw.traj.retarget(t_s, tg);
                    }
                }
                _ => {
                    // Lift-off: the swing foot's centre and each point's offset from it.
                    let k = side.index();
                    let pts = foot_points(t_ctrl, k);
                    let c = mid(pts[0], pts[1]);
                    let t1 = t_s + (Gait::step_period_s() - self.gait.t_in_step);
                    let traj = SwingTrajectory::new(
                        t_s,
                        t1,
                        c,
                        target.unwrap_or([c[0], c[1]]),
                        cassie_generated::osc::SWING_APEX_M,
                        cassie_generated::osc::SWING_TOUCHDOWN_MPS,
                    );
                    self.swing = Some(Swing {
                        side,
                        traj,
                        offsets: [sub(pts[0], c), sub(pts[1], c)],
                    });
                }
            }
        } else if self.gait.mode != Mode::Step {
            self.swing = None;
            self.landed_early = None;
        }
        (Some(telemetry), out.switch, waited_us)
    }
}

/// The estimate's fall measures: pelvis tilt from vertical (rad) and the pelvis height above
/// the lowest foot contact point (m), from the IMU orientation and the leg kinematics.
fn fall_measures(t: &Tick) -> (f64, f64) {
    // World z of the pelvis z axis: the (z, z) entry of world_R_pelvis.
    let tilt = t.pelvis_rot[8].clamp(-1.0, 1.0).acos();
    let lowest = (0..4)
        .map(|k| t.contact_pos[3 * k + 2])
        .fold(f64::INFINITY, f64::min);
    (tilt, t.pelvis_pos[2] - lowest)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// CoM position and velocity of a tick.
fn com_state(t: &Tick, v: &[f64; NV]) -> ([f64; 3], [f64; 3]) {
    let vel = std::array::from_fn(|a| dot(&t.com_jac[a * NV..(a + 1) * NV], v));
    (t.com, vel)
}

/// Centroidal angular momentum (about the CoM, world) of a tick at velocity `v`. The first six
/// rows of `M v` are the momentum conjugate to the root velocity: rows 0..3 the linear momentum
/// (world), rows 3..6 the angular momentum about the root origin in the root frame (the root
/// angular velocity is in the root frame). Armature sits on hinge rows only, so it does not
/// enter.
pub fn centroidal_angular_momentum(t: &Tick, v: &[f64; NV]) -> [f64; 3] {
    let h: [f64; 6] = std::array::from_fn(|r| dot(&t.mass_matrix[r * NV..(r + 1) * NV], v));
    let r = &t.pelvis_rot;
    let l_o: [f64; 3] =
        std::array::from_fn(|i| r[3 * i] * h[3] + r[3 * i + 1] * h[4] + r[3 * i + 2] * h[5]);
    let d = sub(t.com, t.pelvis_pos);
    let lin = [h[0], h[1], h[2]];
    [
        l_o[0] - (d[1] * lin[2] - d[2] * lin[1]),
        l_o[1] - (d[2] * lin[0] - d[0] * lin[2]),
        l_o[2] - (d[0] * lin[1] - d[1] * lin[0]),
    ]
}

/// The ALIP velocity of a tick (see [`MpcVelocity::AngularMomentum`]): the angular momentum
/// about the ground point below the CoM, `L = L_com + m H e_z x v_com`, over `m H`, as a
/// horizontal velocity: `v + (L_com,y, -L_com,x) / (m H)`. `H` is the CoM height over the
/// loaded feet's contact points (relative, so it holds on the estimate as on the true state).
fn alip_velocity(t: &Tick, v: &[f64; NV], stance: [bool; 2]) -> [f64; 2] {
    let (com, vel) = com_state(t, v);
    let l = centroidal_angular_momentum(t, v);
    let (mut z, mut n) = (0.0, 0.0);
    for k in (0..2).filter(|&k| stance[k]) {
        for p in foot_points(t, k) {
            z += p[2];
            n += 1.0;
        }
    }
    let h = com[2] - if n > 0.0 { z / n } else { 0.0 };
    let mh = cassie_generated::cassie::TOTAL_MASS * h.max(0.1);
    [vel[0] + l[1] / mh, vel[1] - l[0] / mh]
}

/// Toe and heel of foot `k` (0 left, 1 right), world, from a tick (CONTACT_POINTS order).
fn foot_points(t: &Tick, k: usize) -> [[f64; 3]; 2] {
    let p = &t.contact_pos;
    let o = 6 * k;
    [[p[o], p[o + 1], p[o + 2]], [p[o + 3], p[o + 4], p[o + 5]]]
}

fn mid(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| 0.5 * (a[i] + b[i]))
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| a[i] - b[i])
}

/// Kinematic touchdown detection on flat ground ([`foot_down`]) from the swing foot's lower point
/// (toe or heel) against the stance foot's. Relative heights come from the leg kinematics and
/// the pelvis orientation only, so the test holds on the estimate as on the true state (the
/// estimator's absolute height may drift).
fn swing_foot_down(t: &Tick, v: &[f64; NV], swing: usize) -> bool {
    let (sw, st) = (foot_points(t, swing), foot_points(t, 1 - swing));
    let rows = [3 * 2 * swing + 2, 3 * (2 * swing + 1) + 2];
    let vz = rows
        .iter()
        .map(|&r| dot(&t.contact_jac[r * NV..(r + 1) * NV], v))
        .fold(f64::INFINITY, f64::min);
    let (a, b) = (mid(sw[0], sw[1]), mid(st[0], st[1]));
    foot_down(
        sw[0][2].min(sw[1][2]) - st[0][2].min(st[1][2]),
        (a[0] - b[0]).hypot(a[1] - b[1]),
        vz,
    )
}

/// The swing foot is down: `dz` above the stance foot (m), `apart` from it horizontally (m),
/// its points' fastest vertical velocity `vz` (m/s, up positive). Within [`CONTACT_HEIGHT_M`]
/// and not rising; or, once stopped ([`STALLED_MPS`]), within the tilt allowance
/// ([`GROUND_TILT_TOLERANCE`]) for that separation.
fn foot_down(dz: f64, apart: f64, vz: f64) -> bool {
    let not_rising = vz <= 0.05;
    let stalled = vz >= -STALLED_MPS;
    not_rising
        && (dz < CONTACT_HEIGHT_M
            || (stalled && dz < CONTACT_HEIGHT_M + GROUND_TILT_TOLERANCE * apart))
}

/// The CoM reference of a [`Sway`] about `com0` at `t_s`: position, velocity and acceleration.
/// The amplitude fades in over [`SWAY_FADE_S`] (smooth envelope `e`), so the reference starts at
/// rest; the derivatives are exact.
pub fn sway_reference(sw: &Sway, com0: [f64; 2], t_s: f64) -> ([f64; 2], [f64; 2], [f64; 2]) {
    let w = std::f64::consts::TAU * sw.frequency_hz;
    let (e, de, dde) = if t_s < SWAY_FADE_S {
        let k = std::f64::consts::PI / SWAY_FADE_S;
        (
            0.5 * (1.0 - (k * t_s).cos()),
            0.5 * k * (k * t_s).sin(),
            0.5 * k * k * (k * t_s).cos(),
        )
    } else {
        (1.0, 0.0, 0.0)
    };
    let (sn, cs) = ((w * t_s).sin(), (w * t_s).cos());
    let a = sw.amplitude_m;
    let mut p = com0;
    let mut vel = [0.0; 2];
    let mut acc = [0.0; 2];
    let axis = sw.axis.min(1);
    p[axis] += a * e * sn;
    vel[axis] = a * (de * sn + e * w * cs);
    acc[axis] = a * (dde * sn + 2.0 * de * w * cs - e * w * w * sn);
    (p, vel, acc)
}

/// Smooth (cosine) ramp from `a` to `b` over `duration`: value and rate at `t`.
pub fn ramp(a: f64, b: f64, t: f64, duration: f64) -> (f64, f64) {
    if t >= duration || duration <= 0.0 {
        return (b, 0.0);
    }
    let s = std::f64::consts::PI * t / duration;
    (
        a + (b - a) * 0.5 * (1.0 - s.cos()),
        (b - a) * 0.5 * s.sin() * std::f64::consts::PI / duration,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Real-time adoption gets the robot's solve budgets; lockstep simulation none.
    #[test]
    fn only_real_time_bounds_the_solves() {
        let rt = ControllerConfig {
            mpc_schedule: MpcSchedule::Realtime,
            ..ControllerConfig::default()
        }
        .with_schedule_budgets();
        assert_eq!(rt.planner.solve_budget_s, REALTIME_MPC_BUDGET_S);
        assert_eq!(rt.osc_budget_s, REALTIME_OSC_BUDGET_S);
        let lockstep = ControllerConfig::default().with_schedule_budgets();
        assert!(
            lockstep.planner.solve_budget_s.is_infinite() && lockstep.osc_budget_s.is_infinite()
        );
    }

    /// A descending foot counts as down only within the flat-ground band; a stopped one also
    /// within the tilt allowance for its separation, never a rising one.
    #[test]
    fn touchdown_tolerates_a_tilted_ground_only_once_the_foot_stops() {
        // The measured case: 4 mm above the stance foot, 0.57 m away, bouncing near rest.
        assert!(foot_down(0.004, 0.57, -0.01));
        assert!(
            foot_down(0.002, 0.57, -0.3),
            "the flat band holds while descending"
        );
        assert!(
            !foot_down(0.004, 0.57, -0.1),
            "still descending: in the air"
        );
        assert!(
            !foot_down(0.004, 0.05, 0.0),
            "close feet leave no room for a tilt"
        );
        assert!(!foot_down(0.002, 0.57, 0.2), "rising");
        let band = CONTACT_HEIGHT_M + GROUND_TILT_TOLERANCE * 0.57;
        assert!(foot_down(band - 1e-4, 0.57, 0.0) && !foot_down(band + 1e-4, 0.57, 0.0));
    }

    /// The lift-off state the weight shift aims for is on the LIPM's stepping-in-place orbit:
    /// from it, one step period over the stance foot brings the CoM back to where it lifted,
    /// moving the other way (the mirror image), so each step repeats the last.
    #[test]
    fn the_shift_aims_at_the_stepping_orbit() {
        let omega = cassie_generated::mpc::STAND.omega2.sqrt();
        let shift = WeightShift {
            t0: 0.0,
            stance_y: -0.135,
            swing_y: 0.135,
        };
        let d = 0.135;
        let t = Gait::step_period_s();
        let v = omega * d * (0.5 * omega * t).tanh();
        // Stance foot at the origin, swing side +y: the CoM halfway, moving toward the stance.
        let (y, vy) = lipm_flow(omega, t, d, -v, 0.0);
        assert!((y - d).abs() < 1e-12 && (vy - v).abs() < 1e-12, "{y} {vy}");
        let xi = shift.capture_offset(shift.stance_y + d, -v, omega);
        assert!((xi - shift.orbit_capture_offset(omega)).abs() < 1e-12);
        // At rest halfway between the feet the CoM would fall away: a shift is needed; moving
        // toward the stance foot faster than the orbit does, none is.
        assert!(shift.needed(0.0, 0.0, omega));
        assert!(!shift.needed(0.0, -1.1 * omega * d, omega));
        // Mirrored (stance on the left) the same.
        let m = WeightShift {
            t0: 0.0,
            stance_y: 0.135,
            swing_y: -0.135,
        };
        assert!(m.needed(0.0, 0.0, omega) && !m.needed(0.0, 1.1 * omega * d, omega));
    }
}
