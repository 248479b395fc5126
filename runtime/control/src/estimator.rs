//! Contact-aided pelvis state estimator: from what the robot measures ([`Sensors`]) to the
//! reduced-model state `(q, v)` of [`cassie_generated::cassie`].
//!
//! - Angular velocity: the gyro. Orientation: the gyro integrated, corrected by a 2-state
//!   Kalman filter on the tilt error (world x and y rotations) and, slowly, the heading. The
//!   tilt is measured by the floor: contact points on flat ground are at one height, so any
//!   height difference the kinematics put between two of them (toe and heel of a flat foot;
//!   the two feet in double support) is the estimate's tilt times their horizontal
//!   separation. The IMU's own attitude is a weak measurement of the tilt and pulls the heading
//!   with [`EstimatorParams::heading_tau_s`]; its error is correlated over seconds, and its
//!   roll error (0.35 degrees over the 0.57 m between the feet) read a landed foot as still
//!   3-5 mm up (MuJoCo walking sideways through Cassie's interface). The world frame's x axis
//!   is the robot's heading when the controller started; the IMU frame is the pelvis frame
//!   ([`crate::robot::IMU_OFFSET_IN_PELVIS`], no rotation).
//! - Joints: hip roll/yaw/pitch, knee and foot from the motor encoders (output side); shin and
//!   tarsus from the joint encoders, their rates by differencing the encoder angle between
//!   updates ([`SPRING_JOINTS`]: the joint encoders' own velocity is an IIR with milliseconds of
//!   lag, see below). In this model the foot motor drives the foot joint directly,
//!   so the foot-joint encoder measures the same angle as the foot motor; the motor (18-bit
//!   encoder on the real robot, against 13 bits for the foot joint) is used and the joint
//!   encoder is the fallback when the motor value is not finite.
//! - Pelvis position and linear velocity (world): a Kalman filter per world axis with state
//!   `[p, v]`. Predict with the accelerometer rotated into the world, gravity removed, less the
//!   change of the IMU's lever velocity `R (w x r)` (centripetal and angular-acceleration terms
//!   of the IMU offset). Update, for each foot in contact ([`SpringContact`]: the controller's
//!   schedule and the measured shin springs), with leg kinematics: the foot is assumed static,
//!   its world position is anchored at touchdown (the current estimate plus the kinematic foot
//!   offset), and then
//!   - position: `p = anchor - (foot - pelvis)` from the generated kinematics,
//!   - velocity: the `v` for which the foot's contact-point velocity `J [v; w; qdot]` is zero.
//!
//!   Per foot, the toe and heel contact points each have their own anchor and count only while
//!   on the ground (within [`LIFT_M`] of the foot's lowest point): a foot that rocks onto its
//!   heel keeps the heel static while the toe moves. The foot's measurement is the mean over
//!   its points on the ground, gated as a whole ([`INNOVATION_GATE`], [`VELOCITY_GATE`]).
//!
//! The three axes decouple exactly (same transition, isotropic process noise, diagonal
//! measurement noise and an identity measurement matrix), so the filter is three 2-state
//! filters with closed-form 2x2 algebra. No allocation after [`Estimator::new`].
//!
//! Robustness: every sensor group is checked before use; a NaN/inf (or a quaternion whose norm
//! is far from 1) is rejected, the last good value is kept and the rejection is counted in
//! [`RejectCounts`]. A non-finite kinematic measurement is skipped. The output is checked once
//! more and the last good estimate is returned if anything is non-finite: NaN never leaves this
//! module.

use cassie_generated::cassie::{NQ, NV, Tick};

use crate::robot::{CONTACT_POINT_HEIGHT_M, IMU_OFFSET_IN_PELVIS, SHIN_ENCODERS};
use crate::sensors::Sensors;

/// A contact point of a stance foot counts as on the ground when it is at most this much above
/// the foot's other point, m. A flat foot has its toe and heel points within about 1 mm; a foot
/// rocking onto its heel or toe (at impacts, or when the ankle is limp) lifts the other point,
/// which then moves and must not be assumed static. 3 mm is 1.6 degrees of foot pitch over the
/// 11 cm between the points, ten times the height jitter encoder noise causes.
pub const LIFT_M: f64 = 0.003;

/// Reduced-joint indices (`joint_q` order, 7 per leg) of the joints measured by the joint
/// encoders: shin and tarsus of each leg, which move with the shin and heel springs. Their rates
/// are the backward difference of the encoder angle over the update interval, not the encoder's
/// velocity field. On Cassie that field is an IIR on the quantised angle (b = 12.348 (1, 1, -1,
/// -1), a = (1, -1.7658, 0.79045) at 2 kHz: poles at radius 0.89, about 5 ms of lag), and the
/// springs ring faster than that. Fed to the kinematic velocity update and the OSC, the lagged
/// rate made standing on Cassie's interface unstable (MuJoCo, `robot_io = "cassie"`: pelvis
/// velocity error 0.43 m/s RMS, fall at 2.1 s; with the difference 0.004 m/s and 20 s standing).
/// The 18-bit encoders quantise the difference to 0.024 rad/s at 1 kHz.
pub const SPRING_JOINTS: [usize; 4] = [4, 5, 11, 12];

/// Innovation gate: chi-square with 2 degrees of freedom at 99.99 % (18.4). A foot that is
/// landing, bouncing or slipping violates the static-foot model by far more (0.3-3 m/s against a
/// 0.05 m/s measurement std, measured in MuJoCo stepping); a static one passes.
pub const INNOVATION_GATE: f64 = 18.4;

/// Shin-spring deflection (rad, the shin joint encoder; negative under load on both legs) at which
/// a foot counts as loaded, and above which it counts as unloaded again. The spring (1500 N m/rad)
/// deflects about -0.09 rad under one leg's share of the weight while stepping (MuJoCo: ground
/// force over deflection about 3400 N/rad), so -0.04 rad is about 140 N and -0.02 rad about 70 N.
/// In early swing the spring rings to either side by up to 0.12 rad while the foot carries
/// nothing, so a load alone never makes a swing foot a contact (see [`SpringContact`]).
pub const SHIN_LOADED_RAD: f64 = -0.04;
pub const SHIN_UNLOADED_RAD: f64 = -0.02;

/// Which feet the leg-kinematics update may use, from the controller's contact schedule and the
/// measured shin springs: a scheduled stance foot once it has settled (`settle_s` after its
/// touchdown) or as soon as its spring is loaded, and a foot the schedule has just lifted for as
/// long as its spring stays loaded. At a step the support passes from one foot to the other over
/// 10-30 ms; by the schedule alone neither foot is used in that window and the IMU alone carried
/// the estimate through the impact (MuJoCo walking sideways through Cassie's interface: velocity
/// errors of 0.2-0.3 m/s at every touchdown).
#[derive(Debug, Clone, Copy, Default)]
pub struct SpringContact {
    loaded: [bool; 2],
    used: [bool; 2],
}

impl SpringContact {
    /// `s`: this tick's sensors (the shin encoders); `scheduled`: the controller's stance
    /// feet; `settled`: each has been in stance for the settle time. A non-finite angle counts
    /// as unloaded.
    pub fn update(&mut self, s: &Sensors, scheduled: [bool; 2], settled: [bool; 2]) -> [bool; 2] {
        for k in 0..2 {
            let s = s.joint_pos[SHIN_ENCODERS[k]];
            self.loaded[k] = if self.loaded[k] {
                s.is_finite() && s < SHIN_UNLOADED_RAD
            } else {
                s.is_finite() && s < SHIN_LOADED_RAD
            };
            let loaded = self.loaded[k];
            self.used[k] = (scheduled[k] && (settled[k] || loaded)) || (self.used[k] && loaded);
        }
        self.used
    }
}

/// Velocity innovation gate (chi-square with 1 degree of freedom, 3 standard deviations). With
/// the spring contact, the IMU lever velocity and per-foot measurements, through Cassie's interface
/// (`cassie-avoid sweep` of six stepping scenarios, 30 runs on the estimate): 13 survive with this
/// gate, 11 with a 2-sigma gate (4), 9 with the estimator before all four changes.
pub const VELOCITY_GATE: f64 = 9.0;

/// Gate lock-out: after this many consecutive updates (1 kHz) in which a flat foot was in
/// contact but no foot's measurement passed the gate, a foot whose velocity innovation has
/// stayed steady is taken to be static and the estimate wrong: its covariance is widened by the
/// innovation and the measurement is taken. Without it, one corruption locks the filter out of
/// every correct measurement until the covariance grows to admit them: a foot lifting off
/// unnoticed in double support (MuJoCo, a 60 N forward push, weight shift before the first
/// step) moved the velocity 0.76 m/s in 30 ms, and the stance foot's correct measurements were
/// then rejected for 0.42 s, the error steady to 0.01 m/s throughout.
pub const LOCKOUT_UPDATES: u32 = 20;

/// The velocity innovation of a foot counts as steady over a lock-out when its standard
/// deviation over the updates is at most this, m/s, per axis: twice the kinematic velocity
/// noise ([`EstimatorParams::vel_std`] 0.05). A landing, bouncing or slipping foot's innovation
/// changes by 0.3-3 m/s within that time.
pub const LOCKOUT_STEADY_MPS: f64 = 0.1;

/// Running mean and spread (Welford) of one foot's velocity innovation per axis over a
/// lock-out.
#[derive(Debug, Clone, Copy, Default)]
struct Steady {
    n: u32,
    mean: [f64; 3],
    m2: [f64; 3],
}

impl Steady {
    fn add(&mut self, ev: [f64; 3]) {
        self.n += 1;
        let n = f64::from(self.n);
        for ((e, mean), m2) in ev.iter().zip(&mut self.mean).zip(&mut self.m2) {
            let d = e - *mean;
            *mean += d / n;
            *m2 += d * (e - *mean);
        }
    }

    fn steady(&self) -> bool {
        self.n >= LOCKOUT_UPDATES
            && self
                .m2
                .iter()
                .all(|m2| m2 / f64::from(self.n) <= LOCKOUT_STEADY_MPS.powi(2))
    }
}

/// Gravity, world frame, m/s^2 (the model's, `cassie::GRAVITY`).
const GRAVITY: [f64; 3] = cassie_generated::cassie::GRAVITY;

/// Noise parameters of the filter (standard deviations).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorParams {
    /// Process noise: white acceleration, m/s^2 per sqrt(Hz) (continuous-time). The
    /// accelerometer's own noise (the VN-100's 0.027 m/s^2 per sample) is negligible; what the
    /// prediction gets wrong is the lever-arm term between ticks (it is taken as the change of
    /// the lever velocity over the tick, from two gyro samples), the sensor's 157 m/s^2
    /// clipping at impacts and its sample being one tick stale. 0.5 lets a 1 m/s^2 model error for 0.1 s be absorbed by
    /// the kinematic measurements within a few ticks, while between contacts (no measurement)
    /// the accelerometer alone carries the estimate.
    pub accel_psd: f64,
    /// Leg-kinematics position measurement, m. Encoder noise (2e-4 rad on shin/tarsus over a
    /// ~1 m leg) is 0.2-0.5 mm; the model error is larger: the foot rolls on its capsule (2 cm
    /// radius) and the contact points are not exactly where the foot touches. 5 mm.
    pub pos_std: f64,
    /// Leg-kinematics velocity measurement, m/s: joint-rate noise plus spring (shin/heel)
    /// vibration and foot rocking, which the static-foot assumption ignores. 0.05 m/s.
    pub vel_std: f64,
    /// Horizontal leg-kinematics position / velocity measurement of a foot with only one point
    /// on the ground (rocking onto its heel or toe), m and m/s; at least `pos_std` / `vel_std`.
    /// 0.2 m/s is about the measured error of such feet (0.17 m/s RMS, MuJoCo walking); 15 mm
    /// is three times a flat foot's.
    pub rocking_pos_std: f64,
    pub rocking_vel_std: f64,
    /// Initial position / velocity uncertainty (the filter starts from a given true state).
    pub init_pos_std: f64,
    pub init_vel_std: f64,
    /// Flat, level ground: a contact point anchors at the height the first contact points had
    /// (the floor), not at the drifting estimate. Leg odometry alone lets the height error
    /// accumulate step by step (2-5 mm per step, measured in MuJoCo stepping); with flat
    /// ground the height is observable. Off for uneven terrain. Also switches the floor's tilt
    /// measurements (module docs).
    pub flat_ground: bool,
    /// Attitude random walk of the integrated gyro, rad per sqrt(s): the VN-100's 10 deg/h bias
    /// turns the attitude by 5e-5 rad/s; four times that covers its angle random walk
    /// (3e-5 rad per sqrt(s)) and the one-tick staleness of the sample at 10 rad/s impacts.
    pub gyro_drift_std: f64,
    /// Initial tilt uncertainty, rad: the VN-100's roll/pitch accuracy bound, 0.5 deg.
    pub init_tilt_std: f64,
    /// The IMU's attitude error, rad, and its correlation time, s (the `cassie` interface's
    /// model of the onboard filter: 0.25 deg, 5 s). Taken each tick with the variance of a white
    /// error carrying the same information, `std^2 2 tau / dt`.
    pub imu_tilt_std: f64,
    pub imu_tilt_tau_s: f64,
    /// Time constant of the heading's pull toward the IMU's heading, s. The integrated gyro
    /// drifts by its bias (10 deg/h); the IMU's heading wanders about 1 deg over 30 s. 300 s
    /// bounds the drift of a long run within about a degree and lets a 20 s run follow the gyro.
    pub heading_tau_s: f64,
    /// Height difference of two contact points both on the floor, m: the kinematics' noise
    /// (0.1-0.3 mm), the contacts' penetration under different loads and feet that are flat
    /// only within [`LIFT_M`]. 1 mm.
    pub floor_pair_std: f64,
}

impl Default for EstimatorParams {
    fn default() -> Self {
        EstimatorParams {
            accel_psd: 0.5,
            pos_std: 0.005,
            vel_std: 0.05,
            rocking_pos_std: 0.015,
            rocking_vel_std: 0.2,
            init_pos_std: 0.001,
            init_vel_std: 0.01,
            flat_ground: true,
            gyro_drift_std: 2e-4,
            init_tilt_std: 0.5f64.to_radians(),
            imu_tilt_std: 0.25f64.to_radians(),
            imu_tilt_tau_s: 5.0,
            heading_tau_s: 300.0,
            floor_pair_std: 1e-3,
        }
    }
}

/// How many inputs were rejected, per kind, since construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RejectCounts {
    /// IMU quaternion non-finite or with |q| outside [0.9, 1.1].
    pub quat: u64,
    /// Gyro vector with a non-finite component.
    pub gyro: u64,
    /// Accelerometer vector with a non-finite component.
    pub accel: u64,
    /// Individual joint positions or velocities that were non-finite (each counted).
    pub joints: u64,
    /// `dt` non-finite, negative or above 0.1 s (prediction skipped; `dt == 0` skips it too,
    /// without counting).
    pub dt: u64,
    /// Leg-kinematics measurements skipped because they were not finite.
    pub kinematics: u64,
    /// Updates whose output was non-finite and replaced by the last good estimate.
    pub output: u64,
    /// Foot-point measurements rejected by the innovation gate (a foot still landing, bouncing
    /// or slipping; the point is re-anchored). Not counted in `total`: it is filtering, not bad
    /// input.
    pub gated: u64,
    /// Gate lock-outs ended by a steady foot ([`LOCKOUT_UPDATES`]). Not counted in `total`.
    pub lockouts: u64,
    /// Updates whose integrated attitude disagreed with the IMU's by more than
    /// [`ATTITUDE_RESET_RAD`] and was replaced by it (a gyro or IMU fault).
    pub attitude_resets: u64,
}

impl RejectCounts {
    pub fn total(&self) -> u64 {
        self.quat
            + self.gyro
            + self.accel
            + self.joints
            + self.dt
            + self.kinematics
            + self.output
            + self.attitude_resets
    }
}

/// Per-axis 2-state covariance `[[pp, pv], [pv, vv]]`, stored as `[pp, pv, vv]`; also the tilt
/// error's `[[xx, xy], [xy, yy]]`.
type Cov2 = [f64; 3];

/// Largest disagreement between the integrated attitude and the IMU's that is an estimate's
/// error and not a fault, rad: tilt and heading. The VN-100 bounds its roll/pitch error by
/// 0.5 deg and its heading's by 2 deg, and the floor keeps the estimate's tilt within 0.1 deg;
/// six times the IMU's bounds is a gyro (or IMU) fault, and the IMU's attitude is taken.
pub const ATTITUDE_RESET_RAD: [f64; 2] = [
    3.0 * std::f64::consts::PI / 180.0,
    12.0 * std::f64::consts::PI / 180.0,
];

/// Chi-square with 1 degree of freedom at 99.9 %: the gate of a floor tilt measurement.
const FLOOR_GATE: f64 = 10.8;

/// Contact-aided pelvis state estimator. See the module docs.
#[derive(Debug, Clone)]
pub struct Estimator {
    params: EstimatorParams,
    tick: Box<Tick>,
    pos: [f64; 3],
    vel: [f64; 3],
    cov: [Cov2; 3],
    /// Pelvis orientation (w, x, y, z), the integrated and corrected gyro.
    quat: [f64; 4],
    /// Covariance of the tilt error `e` (world x, y), where true = exp(e) estimate.
    tilt_cov: Cov2,
    /// This tick's IMU attitude with the start heading removed, when it passed the checks.
    imu_att: Option<[f64; 4]>,
    /// The gyro passed its check this tick.
    gyro_fresh: bool,
    omega: [f64; 3],
    /// Hinge angles and rates, reduced-model order (`q[7..]`, `v[6..]`).
    joint_q: [f64; 14],
    joint_v: [f64; 14],
    /// Encoder angle of each [`SPRING_JOINTS`] entry at the previous update (`None` until one
    /// finite reading, and after a non-finite one).
    spring_prev: [Option<f64>; 4],
    accel: [f64; 3],
    /// [`Self::lever_velocity`] at the previous update.
    lever_prev: Option<[f64; 3]>,
    /// World anchor of each contact point (foot, then toe/heel) while it is on the ground.
    anchors: [[Option<[f64; 3]>; 2]; 2],
    /// Floor height per contact point (toe, heel of left, right foot), from the first anchors.
    ground_z: [Option<f64>; 4],
    rejects: RejectCounts,
    /// Per foot: its velocity innovation over the current lock-out, the updates in a row in
    /// which it was flat and gated and no foot's measurement was taken (so its count is the
    /// lock-out's length so far).
    steady: [Steady; 2],
    /// Rotation about world z that removes the IMU's heading at start (w, x, y, z).
    heading_offset: [f64; 4],
    q_out: [f64; NQ],
    v_out: [f64; NV],
}

impl Estimator {
    /// Starts from a known state with default noise parameters.
    pub fn new(q0: &[f64; NQ], v0: &[f64; NV]) -> Estimator {
        Estimator::with_params(q0, v0, EstimatorParams::default())
    }

    /// Starts from a known state. Non-finite entries of the initial state are replaced by the
    /// home-like defaults (zero, identity quaternion) so the filter never starts from NaN.
    pub fn with_params(q0: &[f64; NQ], v0: &[f64; NV], params: EstimatorParams) -> Estimator {
        let fin = |x: f64| if x.is_finite() { x } else { 0.0 };
        let mut quat = [fin(q0[3]), fin(q0[4]), fin(q0[5]), fin(q0[6])];
        if !normalize_quat(&mut quat) {
            quat = [1.0, 0.0, 0.0, 0.0];
        }
        let p0 = params.init_pos_std.powi(2);
        let v0var = params.init_vel_std.powi(2);
        let mut est = Estimator {
            params,
            tick: Box::new(Tick::new()),
            pos: [fin(q0[0]), fin(q0[1]), fin(q0[2])],
            vel: [fin(v0[0]), fin(v0[1]), fin(v0[2])],
            cov: [[p0, 0.0, v0var]; 3],
            quat,
            tilt_cov: [
                params.init_tilt_std.powi(2),
                0.0,
                params.init_tilt_std.powi(2),
            ],
            imu_att: None,
            gyro_fresh: false,
            omega: [fin(v0[3]), fin(v0[4]), fin(v0[5])],
            joint_q: std::array::from_fn(|k| fin(q0[7 + k])),
            joint_v: std::array::from_fn(|k| fin(v0[6 + k])),
            spring_prev: [None; 4],
            accel: [0.0; 3],
            lever_prev: None,
            anchors: [[None; 2]; 2],
            ground_z: [None; 4],
            rejects: RejectCounts::default(),
            steady: [Steady::default(); 2],
            heading_offset: [1.0, 0.0, 0.0, 0.0],
            q_out: [0.0; NQ],
            v_out: [0.0; NV],
        };
        // Gravity-only specific force in the pelvis frame as the "last good" accelerometer value.
        let r = quat_to_mat(est.quat);
        est.accel = mat_t_vec(&r, [-GRAVITY[0], -GRAVITY[1], -GRAVITY[2]]);
        est.write_output();
        est
    }

    /// Starts from the first measurements of a robot at rest with both feet on flat ground:
    /// the world frame has its origin on the floor below the pelvis, its x axis along the
    /// robot's heading and z up; the pelvis height is the one that puts the lowest foot contact
    /// point [`CONTACT_POINT_HEIGHT_M`] above the floor. Velocities start at zero (the gyro's
    /// reading for the angular rate). Non-finite measurements fall back as in `update`.
    pub fn from_first_sample(s: &Sensors, params: EstimatorParams) -> Estimator {
        let mut est =
            Estimator::with_params(&cassie_generated::cassie::KEYFRAME_Q, &[0.0; NV], params);
        est.take_imu(s);
        if let Some(m) = est.imu_att {
            let yaw = quat_to_rpy(m)[2];
            est.heading_offset = [(-yaw / 2.0).cos(), 0.0, 0.0, (-yaw / 2.0).sin()];
            est.quat = quat_mul(est.heading_offset, m);
            est.imu_att = Some(est.quat);
        }
        est.take_joints(s);
        let mut q = [0.0; NQ];
        q[3..7].copy_from_slice(&est.quat);
        q[7..].copy_from_slice(&est.joint_q);
        est.tick.evaluate(&q, &[0.0; NV]);
        let lowest = (0..4)
            .map(|p| est.point_rel(p)[2])
            .filter(|z| z.is_finite())
            .fold(f64::INFINITY, f64::min);
        let z = if lowest.is_finite() {
            CONTACT_POINT_HEIGHT_M - lowest
        } else {
            cassie_generated::cassie::KEYFRAME_Q[2]
        };
        est.pos = [0.0, 0.0, z];
        est.vel = [0.0; 3];
        est.joint_v = [0.0; 14];
        est.write_output();
        est
    }

    pub fn params(&self) -> &EstimatorParams {
        &self.params
    }

    /// Inputs rejected so far.
    pub fn rejects(&self) -> RejectCounts {
        self.rejects
    }

    /// World anchors of the contact points on the ground (left foot toe, heel; right foot toe,
    /// heel), `None` in swing or while that point is lifted.
    pub fn anchors(&self) -> [[Option<[f64; 3]>; 2]; 2] {
        self.anchors
    }

    /// Position standard deviation per world axis, m.
    pub fn pos_std(&self) -> [f64; 3] {
        self.cov.map(|c| c[0].max(0.0).sqrt())
    }

    /// The latest estimate (as returned by the last `update`).
    pub fn state(&self) -> ([f64; NQ], [f64; NV]) {
        (self.q_out, self.v_out)
    }

    /// One estimator step: take the sensors of this tick, `stance` = (left, right) foot in
    /// contact as decided by the controller, `dt` since the previous update (s). Returns the
    /// reduced-model `(q, v)`; always finite.
    pub fn update(&mut self, s: &Sensors, stance: [bool; 2], dt: f64) -> ([f64; NQ], [f64; NV]) {
        self.take_imu(s);
        self.take_joints(s);
        self.spring_rates(s, dt);
        let dt_ok = dt.is_finite() && dt > 0.0 && dt <= 0.1;
        self.attitude_predict(dt_ok.then_some(dt));

        // Predict. The accelerometer measures the IMU point; the pelvis origin's velocity is
        // the IMU's less the lever velocity `R (w x r)`, so the origin's velocity change is the
        // IMU's less the lever velocity's change over the step. That change holds the
        // centripetal and the angular-acceleration terms; the latter is not measured and at a
        // touchdown (a few rad/s of pelvis rate change within 10 ms, times the 9 cm offset)
        // it was the largest error of the prediction.
        let lever = self.lever_velocity();
        let lever_prev = self.lever_prev.replace(lever);
        if dt_ok {
            let mut a = self.imu_accel_world();
            if let Some(prev) = lever_prev {
                for k in 0..3 {
                    a[k] -= (lever[k] - prev[k]) / dt;
                }
            }
            let q = self.params.accel_psd.powi(2);
            for (k, &ak) in a.iter().enumerate() {
                self.pos[k] += self.vel[k] * dt + 0.5 * ak * dt * dt;
                self.vel[k] += ak * dt;
                let [pp, pv, vv] = self.cov[k];
                // F = [[1, dt], [0, 1]]; Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]].
                let npp = pp + 2.0 * dt * pv + dt * dt * vv + q * dt.powi(3) / 3.0;
                let npv = pv + dt * vv + q * dt * dt / 2.0;
                let nvv = vv + q * dt;
                self.cov[k] = [npp, npv, nvv];
            }
        } else if dt != 0.0 {
            // dt == 0 (first tick) is a plain "no prediction", anything else is bad input.
            self.rejects.dt += 1;
        }

        // Leg kinematics relative to the pelvis (pelvis placed at the origin).
        let mut q = [0.0; NQ];
        let mut v = [0.0; NV];
        q[3..7].copy_from_slice(&self.quat);
        q[7..].copy_from_slice(&self.joint_q);
        v[3..6].copy_from_slice(&self.omega);
        v[6..].copy_from_slice(&self.joint_v);
        self.tick.evaluate(&q, &v);
        let rp = self.params.pos_std.powi(2);
        let rv = self.params.vel_std.powi(2);
        let mut taken = false;
        let mut flat_gated = [false; 2];
        // Per foot whose measurement was taken: its points on the ground (world axes, relative
        // to the pelvis), for the floor's tilt measurements.
        let mut floor: [[Option<[f64; 3]>; 2]; 2] = [[None; 2]; 2];
        for (foot, &in_contact) in stance.iter().enumerate() {
            if !in_contact {
                self.anchors[foot] = [None; 2];
                continue;
            }
            let rel = [self.point_rel(2 * foot), self.point_rel(2 * foot + 1)];
            let vel = [
                self.point_vel(2 * foot, &v),
                self.point_vel(2 * foot + 1, &v),
            ];
            if !(rel.iter().chain(&vel).flatten().all(|x| x.is_finite())) {
                self.rejects.kinematics += 1;
                continue;
            }
            // Points on the ground: within LIFT_M of the foot's lowest point.
            let z_min = rel[0][2].min(rel[1][2]);
            let down = [rel[0][2] - z_min <= LIFT_M, rel[1][2] - z_min <= LIFT_M];
            // The foot's measurement is the mean over its points on the ground: a line foot
            // pivots about a point between toe and heel (it yaws under the swing leg's moment:
            // MuJoCo sideways walking, toe and heel velocities 0.2 m/s apart in single
            // support), so neither point is static but their mean is close to it.
            let mut zp = [0.0; 3];
            let mut zv = [0.0; 3];
            let mut n_down = 0.0;
            for p in 0..2 {
                if !down[p] {
                    self.anchors[foot][p] = None;
                    continue;
                }
                let r = rel[p];
                let anchor = *self.anchors[foot][p].get_or_insert_with(|| {
                    // Touchdown of this point: where the (predicted) estimate puts it, at the
                    // floor's height when the ground is flat.
                    let mut a = [self.pos[0] + r[0], self.pos[1] + r[1], self.pos[2] + r[2]];
                    if self.params.flat_ground {
                        a[2] = *self.ground_z[2 * foot + p].get_or_insert(a[2]);
                    }
                    a
                });
                for k in 0..3 {
                    zp[k] += anchor[k] - r[k];
                    zv[k] -= vel[p][k];
                }
                n_down += 1.0;
            }
            if n_down == 0.0 {
                continue;
            }
            zp = zp.map(|x| x / n_down);
            zv = zv.map(|x| x / n_down);
            // A foot on one point is rocking onto its heel or toe (landing, pushing off): that
            // point rolls and slides, so its horizontal measurement is trusted less (MuJoCo walking
            // at 1.5 m/s through Cassie's interface: 8 % of ticks have only such feet, whose
            // kinematic x velocity is off by 0.17 m/s RMS against 0.03 for a flat foot). Its
            // vertical measurement stays: the floor holds the point's height either way.
            let rocking = n_down < 2.0;
            let params = self.params;
            let r_axis = |k: usize| {
                if rocking && k < 2 {
                    (
                        params.rocking_pos_std.max(params.pos_std).powi(2),
                        params.rocking_vel_std.max(params.vel_std).powi(2),
                    )
                } else {
                    (rp, rv)
                }
            };
            // A foot whose measurement is implausible on any axis is not static (landing,
            // bouncing, slipping): skip it and re-anchor it when it is.
            let ok = (0..3).all(|k| {
                let (rp, rv) = r_axis(k);
                self.innovation_ok(k, zp[k], zv[k], rp, rv)
            });
            // A flat foot gated for a whole lock-out with a steady innovation is static and
            // the estimate is off (see LOCKOUT_UPDATES): widen the covariance by the mean
            // innovation and take the measurement. (A gated foot is re-anchored where the
            // estimate puts it, so its position innovation is small: the velocity decides.)
            let ev: [f64; 3] = std::array::from_fn(|k| zv[k] - self.vel[k]);
            let recover = !ok && !rocking && {
                let mut st = self.steady[foot];
                st.add(ev);
                st.steady()
            };
            if recover {
                let mean = self.steady[foot].mean;
                for (k, m) in mean.iter().enumerate() {
                    let ep = zp[k] - self.pos[k];
                    self.cov[k][0] += ep * ep;
                    self.cov[k][2] += m * m + ev[k] * ev[k];
                }
                self.rejects.lockouts += 1;
            } else if !ok {
                self.rejects.gated += 1;
                self.anchors[foot] = [None; 2];
                if !rocking {
                    flat_gated[foot] = true;
                    self.steady[foot].add(ev);
                }
                continue;
            }
            for k in 0..3 {
                let (rp, rv) = r_axis(k);
                self.kf_update(k, zp[k], zv[k], rp, rv);
            }
            taken = true;
            for p in 0..2 {
                floor[foot][p] = down[p].then_some(rel[p]);
            }
        }
        if self.params.flat_ground {
            self.floor_tilt(&floor);
        }
        // The lock-out runs while flat feet are gated and nothing is taken; a foot's steadiness
        // is measured over the updates it was gated in a row.
        for (foot, &g) in flat_gated.iter().enumerate() {
            if taken || !g {
                self.steady[foot] = Steady::default();
            }
        }
        self.write_output();
        (self.q_out, self.v_out)
    }

    /// Attitude prediction over `dt` (none on the first tick or a bad `dt`): the gyro
    /// integrated (not on a tick whose gyro was rejected), then the IMU's attitude as a weak
    /// tilt measurement and a pull of the heading. Without a usable IMU attitude the gyro alone
    /// carries the orientation.
    fn attitude_predict(&mut self, dt: Option<f64>) {
        let Some(dt) = dt else { return };
        if self.gyro_fresh {
            let w = self.omega.map(|x| x * dt);
            self.quat = quat_mul(self.quat, quat_exp(w));
            normalize_quat(&mut self.quat);
        }
        let q = self.params.gyro_drift_std.powi(2) * dt;
        self.tilt_cov[0] += q;
        self.tilt_cov[2] += q;
        let Some(m) = self.imu_att else { return };
        // exp(e) = m q^-1: the rotation, world frame, that takes the estimate to the IMU's.
        let e = quat_log(quat_mul(m, quat_conj(self.quat)));
        if !e.iter().all(|x| x.is_finite()) {
            return;
        }
        // Without this tick's gyro, or far from the IMU (a fault), the IMU's attitude is taken
        // as it is.
        let fault = e[0].hypot(e[1]) > ATTITUDE_RESET_RAD[0] || e[2].abs() > ATTITUDE_RESET_RAD[1];
        if fault || !self.gyro_fresh {
            self.rejects.attitude_resets += u64::from(fault);
            self.quat = m;
            let v = self.params.imu_tilt_std.powi(2);
            self.tilt_cov = [v, 0.0, v];
            return;
        }
        let r = self.params.imu_tilt_std.powi(2) * 2.0 * self.params.imu_tilt_tau_s / dt;
        let mut corr = [0.0; 3];
        if let Some((cov, c)) = kalman2(self.tilt_cov, [r, r], [e[0], e[1]]) {
            self.tilt_cov = cov;
            corr[0] = c[0];
            corr[1] = c[1];
        }
        if self.params.heading_tau_s > 0.0 {
            corr[2] = e[2] * (dt / self.params.heading_tau_s).min(1.0);
        }
        self.rotate_world(corr);
    }

    /// The floor's tilt measurements: every two points on the floor (toe and heel of a taken
    /// foot, the feet's mean points when both were taken) are at one height, so their height
    /// difference `dz` in the estimate's world axes is `-(e_x dy - e_y dx)` for the tilt error
    /// `e`. Each is a scalar Kalman update, gated ([`FLOOR_GATE`]).
    fn floor_tilt(&mut self, floor: &[[Option<[f64; 3]>; 2]; 2]) {
        let r = self.params.floor_pair_std.powi(2);
        let mut mean: [Option<[f64; 3]>; 2] = [None; 2];
        for (foot, pts) in floor.iter().enumerate() {
            if let [Some(a), Some(b)] = pts {
                self.floor_pair(*a, *b, r);
            }
            mean[foot] = pts
                .iter()
                .flatten()
                .fold(Vec3Sum::default(), Vec3Sum::add)
                .mean();
        }
        if let [Some(a), Some(b)] = mean {
            self.floor_pair(a, b, 2.0 * r);
        }
    }

    fn floor_pair(&mut self, a: [f64; 3], b: [f64; 3], r: f64) {
        let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let h = [d[1], -d[0]];
        let [xx, xy, yy] = self.tilt_cov;
        let ph = [xx * h[0] + xy * h[1], xy * h[0] + yy * h[1]];
        let s = h[0] * ph[0] + h[1] * ph[1] + r;
        let nu = -d[2];
        if !(s.is_finite() && s > 0.0 && nu.is_finite()) || nu * nu > FLOOR_GATE * s {
            return;
        }
        let k = [ph[0] / s, ph[1] / s];
        self.tilt_cov = sym2([
            xx - k[0] * ph[0],
            xy - k[0] * ph[1],
            xy - k[1] * ph[0],
            yy - k[1] * ph[1],
        ]);
        self.rotate_world([k[0] * nu, k[1] * nu, 0.0]);
    }

    /// `quat <- exp(e) quat`: the orientation turned by the small world-frame rotation `e`.
    fn rotate_world(&mut self, e: [f64; 3]) {
        self.quat = quat_mul(quat_exp(e), self.quat);
        normalize_quat(&mut self.quat);
    }

    /// Contact point `p` (CONTACT_POINTS order) relative to the pelvis origin, world axes.
    fn point_rel(&self, p: usize) -> [f64; 3] {
        std::array::from_fn(|k| self.tick.contact_pos[3 * p + k])
    }

    /// Velocity of contact point `p` with the pelvis linear velocity excluded:
    /// `J[:, 3..] v[3..]` (the columns of the pelvis linear velocity are the identity).
    fn point_vel(&self, p: usize, v: &[f64; NV]) -> [f64; 3] {
        std::array::from_fn(|k| {
            let row = 3 * p + k;
            let jac = &self.tick.contact_jac[row * NV..(row + 1) * NV];
            (3..NV).map(|c| jac[c] * v[c]).sum()
        })
    }

    /// Whether `z = [p, v]` on axis `k` is consistent with the prediction: squared Mahalanobis
    /// distance of the innovation below [`INNOVATION_GATE`].
    fn innovation_ok(&self, k: usize, zp: f64, zv: f64, rp: f64, rv: f64) -> bool {
        let [pp, pv, vv] = self.cov[k];
        let (s11, s12, s22) = (pp + rp, pv, vv + rv);
        let det = s11 * s22 - s12 * s12;
        if !(det.is_finite() && det > 0.0) {
            return false;
        }
        let (ep, ev) = (zp - self.pos[k], zv - self.vel[k]);
        let d2 = (s22 * ep * ep - 2.0 * s12 * ep * ev + s11 * ev * ev) / det;
        // The velocity alone, against one static point's noise: a foot dragging the estimate
        // along slowly (a landing foot still sliding at 0.2-0.3 m/s) stays inside the joint
        // gate, whose position term is small, but not inside this one.
        let v_ok = ev * ev <= VELOCITY_GATE * (vv + self.params.vel_std.powi(2));
        d2 <= INNOVATION_GATE && v_ok
    }

    /// Measurement update of axis `k` with `z = [p, v]`, `H = I`, `R = diag(rp, rv)`.
    fn kf_update(&mut self, k: usize, zp: f64, zv: f64, rp: f64, rv: f64) {
        let innovation = [zp - self.pos[k], zv - self.vel[k]];
        let Some((cov, corr)) = kalman2(self.cov[k], [rp, rv], innovation) else {
            self.rejects.kinematics += 1;
            return;
        };
        self.pos[k] += corr[0];
        self.vel[k] += corr[1];
        self.cov[k] = cov;
    }

    fn take_imu(&mut self, s: &Sensors) {
        let mut quat = s.imu_quat;
        if quat.iter().all(|x| x.is_finite())
            && {
                let n = quat.iter().map(|x| x * x).sum::<f64>().sqrt();
                (0.9..=1.1).contains(&n)
            }
            && normalize_quat(&mut quat)
        {
            self.imu_att = Some(quat_mul(self.heading_offset, quat));
        } else {
            self.imu_att = None;
            self.rejects.quat += 1;
        }
        self.gyro_fresh = s.gyro.iter().all(|x| x.is_finite());
        if self.gyro_fresh {
            self.omega = s.gyro;
        } else {
            self.rejects.gyro += 1;
        }
        if s.accel.iter().all(|x| x.is_finite()) {
            self.accel = s.accel;
        } else {
            self.rejects.accel += 1;
        }
    }

    fn take_joints(&mut self, s: &Sensors) {
        // Reduced joint k of a leg: 0 hip-roll, 1 hip-yaw, 2 hip-pitch, 3 knee (motors 0..4),
        // 4 shin, 5 tarsus (joint encoders 0, 1), 6 foot (motor 4, else foot-joint encoder).
        for leg in 0..2 {
            let (m, e, j) = (5 * leg, 3 * leg, 7 * leg);
            let sources: [(f64, f64, f64, f64); 7] = [
                (s.motor_pos[m], s.motor_vel[m], f64::NAN, f64::NAN),
                (s.motor_pos[m + 1], s.motor_vel[m + 1], f64::NAN, f64::NAN),
                (s.motor_pos[m + 2], s.motor_vel[m + 2], f64::NAN, f64::NAN),
                (s.motor_pos[m + 3], s.motor_vel[m + 3], f64::NAN, f64::NAN),
                (s.joint_pos[e], s.joint_vel[e], f64::NAN, f64::NAN),
                (s.joint_pos[e + 1], s.joint_vel[e + 1], f64::NAN, f64::NAN),
                (
                    s.motor_pos[m + 4],
                    s.motor_vel[m + 4],
                    s.joint_pos[e + 2],
                    s.joint_vel[e + 2],
                ),
            ];
            for (k, (pos, vel, pos_fallback, vel_fallback)) in sources.into_iter().enumerate() {
                if pos.is_finite() {
                    self.joint_q[j + k] = pos;
                } else if pos_fallback.is_finite() {
                    self.joint_q[j + k] = pos_fallback;
                    self.rejects.joints += 1;
                } else {
                    self.rejects.joints += 1;
                }
                if vel.is_finite() {
                    self.joint_v[j + k] = vel;
                } else if vel_fallback.is_finite() {
                    self.joint_v[j + k] = vel_fallback;
                    self.rejects.joints += 1;
                } else {
                    self.rejects.joints += 1;
                }
            }
        }
    }

    /// Rates of the [`SPRING_JOINTS`] by differencing their encoder angles over `dt`; the
    /// encoder's own (lagged) velocity stays in use where there is no previous angle or no
    /// usable `dt`.
    fn spring_rates(&mut self, s: &Sensors, dt: f64) {
        for (slot, &j) in SPRING_JOINTS.iter().enumerate() {
            let (leg, k) = (j / 7, j % 7);
            let angle = s.joint_pos[3 * leg + (k - 4)];
            if !angle.is_finite() {
                self.spring_prev[slot] = None;
                continue;
            }
            if let Some(prev) = self.spring_prev[slot]
                && dt.is_finite()
                && dt > 0.0
                && dt <= 0.1
            {
                self.joint_v[j] = (angle - prev) / dt;
            }
            self.spring_prev[slot] = Some(angle);
        }
    }

    /// The IMU point's acceleration, world frame: the specific force rotated, plus gravity.
    fn imu_accel_world(&self) -> [f64; 3] {
        let aw = mat_vec(&quat_to_mat(self.quat), self.accel);
        [aw[0] + GRAVITY[0], aw[1] + GRAVITY[1], aw[2] + GRAVITY[2]]
    }

    /// Velocity of the IMU relative to the pelvis origin, world frame: `R (w x r)`.
    fn lever_velocity(&self) -> [f64; 3] {
        mat_vec(
            &quat_to_mat(self.quat),
            cross(self.omega, IMU_OFFSET_IN_PELVIS),
        )
    }

    fn write_output(&mut self) {
        let mut q = [0.0; NQ];
        let mut v = [0.0; NV];
        q[..3].copy_from_slice(&self.pos);
        q[3..7].copy_from_slice(&self.quat);
        q[7..].copy_from_slice(&self.joint_q);
        v[..3].copy_from_slice(&self.vel);
        v[3..6].copy_from_slice(&self.omega);
        v[6..].copy_from_slice(&self.joint_v);
        let cov_ok = self.cov.iter().flatten().all(|x| x.is_finite());
        if q.iter().chain(&v).all(|x| x.is_finite()) && cov_ok {
            self.q_out = q;
            self.v_out = v;
        } else {
            // Restore the filter to the last good output (never propagate NaN).
            self.rejects.output += 1;
            self.pos.copy_from_slice(&self.q_out[..3]);
            self.vel.copy_from_slice(&self.v_out[..3]);
            let p0 = self.params.init_pos_std.powi(2).max(1e-8);
            let v0 = self.params.init_vel_std.powi(2).max(1e-6);
            if !cov_ok {
                self.cov = [[p0, 0.0, v0]; 3];
            }
            self.quat.copy_from_slice(&self.q_out[3..7]);
            self.omega.copy_from_slice(&self.v_out[3..6]);
            self.joint_q.copy_from_slice(&self.q_out[7..]);
            self.joint_v.copy_from_slice(&self.v_out[6..]);
            if !self.quat.iter().all(|x| x.is_finite()) || !normalize_quat(&mut self.quat) {
                self.quat = [1.0, 0.0, 0.0, 0.0];
            }
        }
    }
}

/// Normalises in place; false (unchanged) when the norm is zero or not finite.
fn normalize_quat(q: &mut [f64; 4]) -> bool {
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(n.is_finite() && n > 1e-12) {
        return false;
    }
    for x in q.iter_mut() {
        *x /= n;
    }
    true
}

/// Hamilton product `a b` of quaternions (w, x, y, z): the rotation `b` then `a`.
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Rotation matrix (row-major) of a unit quaternion (w, x, y, z).
pub fn quat_to_mat(q: [f64; 4]) -> [f64; 9] {
    let [w, x, y, z] = q;
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
}

/// Roll, pitch, yaw (ZYX Euler: R = Rz(yaw) Ry(pitch) Rx(roll)) of a unit quaternion.
pub fn quat_to_rpy(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

/// `[x, y, z, roll, pitch, yaw]` of a reduced-model configuration's pelvis.
pub fn pelvis_pose(q: &[f64; NQ]) -> [f64; 6] {
    let [r, p, y] = quat_to_rpy([q[3], q[4], q[5], q[6]]);
    [q[0], q[1], q[2], r, p, y]
}

/// A 2x2 matrix (row-major) as a symmetric covariance `[xx, xy, yy]`, diagonal kept >= 0.
fn sym2(m: [f64; 4]) -> Cov2 {
    [m[0].max(0.0), 0.5 * (m[1] + m[2]), m[3].max(0.0)]
}

/// One Kalman update of a 2-state `x` with covariance `p`, `H = I`, `R = diag(r)`, and the
/// innovation `z - x`: the posterior covariance (symmetrised, diagonal kept >= 0) and the
/// correction to add to `x`. `None` when `S = P + R` is not positive definite.
fn kalman2(p: Cov2, r: [f64; 2], innovation: [f64; 2]) -> Option<(Cov2, [f64; 2])> {
    let [p11, p12, p22] = p;
    // S = P + R, K = P S^-1.
    let (s11, s12, s22) = (p11 + r[0], p12, p22 + r[1]);
    let det = s11 * s22 - s12 * s12;
    if !(det.is_finite() && det > 0.0) {
        return None;
    }
    let (i11, i12, i22) = (s22 / det, -s12 / det, s11 / det);
    let k11 = p11 * i11 + p12 * i12;
    let k12 = p11 * i12 + p12 * i22;
    let k21 = p12 * i11 + p22 * i12;
    let k22 = p12 * i12 + p22 * i22;
    let [e1, e2] = innovation;
    let corr = [k11 * e1 + k12 * e2, k21 * e1 + k22 * e2];
    // P+ = (I - K) P, symmetrised.
    let n11 = (1.0 - k11) * p11 - k12 * p12;
    let n12_a = (1.0 - k11) * p12 - k12 * p22;
    let n12_b = -k21 * p11 + (1.0 - k22) * p12;
    let n22 = -k21 * p12 + (1.0 - k22) * p22;
    Some(([n11.max(0.0), 0.5 * (n12_a + n12_b), n22.max(0.0)], corr))
}

/// Sum and count of points, for a mean without allocation.
#[derive(Default, Clone, Copy)]
struct Vec3Sum {
    sum: [f64; 3],
    n: u32,
}

impl Vec3Sum {
    fn add(mut self, p: &[f64; 3]) -> Self {
        for (s, x) in self.sum.iter_mut().zip(p) {
            *s += x;
        }
        self.n += 1;
        self
    }

    fn mean(self) -> Option<[f64; 3]> {
        (self.n > 0).then(|| self.sum.map(|x| x / f64::from(self.n)))
    }
}

/// The unit quaternion of the rotation vector `v` (angle |v| about v).
pub fn quat_exp(v: [f64; 3]) -> [f64; 4] {
    let angle = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let h = 0.5 * angle;
    // sin(h) / angle, with its limit 1/2 at zero.
    let s = if angle > 1e-9 { h.sin() / angle } else { 0.5 };
    [h.cos(), s * v[0], s * v[1], s * v[2]]
}

/// The rotation vector of a unit quaternion (the shorter way round).
fn quat_log(q: [f64; 4]) -> [f64; 3] {
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    let (w, x, y, z) = (sign * q[0], sign * q[1], sign * q[2], sign * q[3]);
    let n = (x * x + y * y + z * z).sqrt();
    // angle / sin(angle / 2), with its limit 2 at zero.
    let f = if n > 1e-9 { 2.0 * n.atan2(w) / n } else { 2.0 };
    [f * x, f * y, f * z]
}

fn quat_conj(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn mat_vec(m: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    [
        m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
        m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
        m[6] * v[0] + m[7] * v[1] + m[8] * v[2],
    ]
}

fn mat_t_vec(m: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    [
        m[0] * v[0] + m[3] * v[1] + m[6] * v[2],
        m[1] * v[0] + m[4] * v[1] + m[7] * v[2],
        m[2] * v[0] + m[5] * v[1] + m[8] * v[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpy_of_known_rotations() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let [r, p, y] = quat_to_rpy([h, 0.0, 0.0, h]);
        assert!(
            r.abs() < 1e-12 && p.abs() < 1e-12 && (y - std::f64::consts::FRAC_PI_2).abs() < 1e-12
        );
        let [r, _, _] = quat_to_rpy([h, h, 0.0, 0.0]);
        assert!((r - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let m = quat_to_mat([h, 0.0, 0.0, h]);
        let v = mat_vec(&m, [1.0, 0.0, 0.0]);
        assert!((v[1] - 1.0).abs() < 1e-12);
    }

    /// The first-sample start removes the IMU's heading: a robot yawed by 0.7 rad starts with
    /// zero yaw and keeps its roll/pitch; later samples are rotated by the same offset.
    #[test]
    fn first_sample_zeroes_the_heading() {
        let yaw: f64 = 0.7;
        let roll: f64 = 0.05;
        let qz = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
        let qx = [(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0];
        let s = keyframe_sensors(quat_mul(qz, qx));
        let k = cassie_generated::cassie::KEYFRAME_Q;
        let mut est = Estimator::from_first_sample(&s, EstimatorParams::default());
        let (q, _) = est.state();
        let rpy = quat_to_rpy([q[3], q[4], q[5], q[6]]);
        assert!(rpy[2].abs() < 1e-12, "yaw {}", rpy[2]);
        assert!((rpy[0] - roll).abs() < 1e-12);
        assert_eq!((q[0], q[1]), (0.0, 0.0));
        // At the keyframe's joint angles the pelvis starts at the keyframe's height (the
        // contact points on the floor) but for the roll, which lowers one foot by
        // 0.05 rad x 0.135 m: 7 mm; 1 cm bounds it.
        assert!((q[2] - k[2]).abs() < 0.01, "pelvis z {} vs {}", q[2], k[2]);
        // The next update keeps the heading: the floor's tilt corrections (world x and y
        // rotations; the feet here say the robot is level, 3 degrees from the IMU's roll)
        // move the yaw only at second order.
        let (q, _) = est.update(&s, [true, true], 0.001);
        let yaw = quat_to_rpy([q[3], q[4], q[5], q[6]])[2];
        assert!(yaw.abs() < 1e-5, "yaw {yaw}");
    }

    #[test]
    fn non_finite_initial_state_is_sanitised() {
        let mut q = [0.0; NQ];
        q[3] = f64::NAN;
        let est = Estimator::new(&q, &[f64::INFINITY; NV]);
        let (q, v) = est.state();
        assert!(q.iter().chain(&v).all(|x| x.is_finite()));
        assert_eq!(&q[3..7], &[1.0, 0.0, 0.0, 0.0]);
    }

    /// Sensors of the robot at rest at the keyframe's joint angles, the IMU reporting `quat`.
    fn keyframe_sensors(quat: [f64; 4]) -> Sensors {
        let mut s = Sensors {
            imu_quat: quat,
            accel: [0.0, 0.0, 9.81],
            ..Sensors::default()
        };
        let k = cassie_generated::cassie::KEYFRAME_Q;
        for leg in 0..2 {
            for j in 0..4 {
                s.motor_pos[5 * leg + j] = k[7 + 7 * leg + j];
            }
            s.joint_pos[3 * leg] = k[7 + 7 * leg + 4];
            s.joint_pos[3 * leg + 1] = k[7 + 7 * leg + 5];
            s.motor_pos[5 * leg + 4] = k[7 + 7 * leg + 6];
        }
        s
    }

    fn roll_quat(roll: f64) -> [f64; 4] {
        [(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0]
    }

    /// Roll and pitch after 2 s standing on both feet with the IMU reporting `imu_roll`.
    fn standing_tilt(imu_roll: f64, params: EstimatorParams) -> [f64; 2] {
        let s = keyframe_sensors(roll_quat(imu_roll));
        let mut est = Estimator::from_first_sample(&keyframe_sensors(roll_quat(0.0)), params);
        let mut q = [0.0; NQ];
        for _ in 0..2000 {
            q = est.update(&s, [true, true], 0.001).0;
        }
        let [r, p, _] = quat_to_rpy([q[3], q[4], q[5], q[6]]);
        [r, p]
    }

    /// The floor, not the IMU, decides the tilt of a robot standing on it: an IMU that reports
    /// 0.4 deg of roll the robot does not have (the VN-100's roll/pitch error is 0.25 deg, its
    /// bound 0.5) moves the estimate by less than 0.02 deg, the kinematics' resolution; without
    /// the floor (uneven ground) the estimate follows the IMU.
    #[test]
    fn the_floor_corrects_the_imu_tilt() {
        let level = standing_tilt(0.0, EstimatorParams::default());
        let biased = standing_tilt(0.4f64.to_radians(), EstimatorParams::default());
        for k in 0..2 {
            assert!(
                (biased[k] - level[k]).abs() < 0.02f64.to_radians(),
                "axis {k}: {} vs {} deg",
                biased[k].to_degrees(),
                level[k].to_degrees()
            );
        }
        let uneven = EstimatorParams {
            flat_ground: false,
            ..EstimatorParams::default()
        };
        // Without the floor the IMU's attitude is a weak measurement (its error is correlated
        // over seconds): the estimate moves toward its roll, not to it, within 2 s.
        let followed = standing_tilt(0.4f64.to_radians(), uneven)[0].to_degrees();
        assert!((0.1..0.39).contains(&followed), "roll {followed} deg");
    }

    /// A gyro that fails finite (a wrong rate) turns the estimate away from the IMU's attitude
    /// until [`ATTITUDE_RESET_RAD`], where the IMU's is taken; a non-finite gyro leaves the
    /// attitude to the IMU.
    #[test]
    fn a_failed_gyro_falls_back_to_the_imu_attitude() {
        let level = keyframe_sensors([1.0, 0.0, 0.0, 0.0]);
        let params = EstimatorParams {
            flat_ground: false,
            ..EstimatorParams::default()
        };
        let mut est = Estimator::from_first_sample(&level, params);
        let mut s = level;
        s.gyro = [0.5, 0.0, 0.0];
        let mut worst = 0.0f64;
        for _ in 0..1000 {
            let (q, _) = est.update(&s, [false, false], 0.001);
            worst = worst.max(quat_to_rpy([q[3], q[4], q[5], q[6]])[0].abs());
        }
        assert!(worst < ATTITUDE_RESET_RAD[0] + 0.001, "roll {worst} rad");
        // 0.5 rad/s crosses 3 deg every ~0.1 s.
        assert!(est.rejects().attitude_resets >= 9, "{:?}", est.rejects());
        s.gyro = [f64::NAN; 3];
        s.imu_quat = roll_quat(0.2);
        let (q, _) = est.update(&s, [false, false], 0.001);
        let roll = quat_to_rpy([q[3], q[4], q[5], q[6]])[0];
        assert!((roll - 0.2).abs() < 1e-9, "roll {roll}");
    }

    /// The orientation is the integrated gyro: with the IMU's attitude rejected (NaN), a
    /// constant 0.5 rad/s yaw rate for 1 s turns the estimate by 0.5 rad.
    #[test]
    fn the_gyro_is_integrated_when_the_imu_attitude_is_bad() {
        let mut s = keyframe_sensors([1.0, 0.0, 0.0, 0.0]);
        let mut est = Estimator::from_first_sample(&s, EstimatorParams::default());
        s.imu_quat = [f64::NAN; 4];
        s.gyro = [0.0, 0.0, 0.5];
        let mut q = [0.0; NQ];
        for _ in 0..1000 {
            q = est.update(&s, [false, false], 0.001).0;
        }
        let yaw = quat_to_rpy([q[3], q[4], q[5], q[6]])[2];
        assert!((yaw - 0.5).abs() < 1e-9, "yaw {yaw}");
        assert_eq!(est.rejects().quat, 1000);
    }
}
