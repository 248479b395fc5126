//! Backend `mujoco`: the full Cassie model in MuJoCo, in lockstep. Physics at 0.5 ms, the
//! whole-body OSC at 1 kHz, the standing MPC at 200 Hz (paper Sec. II-D).
//!
//! Per 1 ms tick: read the sensors, estimate the state (contact-aided filter; both feet are in
//! contact while standing), choose the state the controller uses (estimate by default, ground
//! truth with `[mujoco] state = "ground_truth"`), run the MPC every 5th tick, build the OSC
//! reference, solve the OSC, apply the torques for two physics steps, check for a fall.
//!
//! CoM reference between MPC solves: the LIPM from the state at the last solve, under the CoP the
//! MPC commands, `p(tau) = u + (p0 - u) cosh(w tau) + v0/w sinh(w tau)`, with the LIPM acceleration
//! `w^2 (p - u)` as feed-forward, so the OSC realises the planned CoP. A `[mujoco.sway]`
//! replaces the MPC with a sinusoidal CoM reference (with its exact acceleration).
//!
//! Stepping (issue 6): the step clock is the planner's (0.4 s steps); the swing foot's toe and
//! heel track a [`SwingTrajectory`] to the step MPC's foothold, refit at every MPC update. The
//! swing ends on contact, the step on the clock: a swing foot detected on the ground (kinematic
//! test, [`swing_foot_down`]) before the period ends joins the support at once, and the robot is
//! in double support until the clock ends the step; one still in the air at the end keeps
//! descending and single support is extended until it is detected (or [`MAX_LATE_TOUCHDOWN_S`]
//! passes). At the step's end the foot's measured position becomes the new stance foot and the
//! MPC replans at once. In single support the CoM is tracked along x only: the line-contact
//! foot can move the CoP along itself (toe to heel) but not across.
//!
//! A run that starts stepping begins with a weight shift in double support
//! ([`GAIT_INITIATION_S`]) toward the first stance foot, which the planner fixes at rest; the
//! step clock starts after it.
//!
//! The MPC's LIPM state is the CoM position with, by default, the CoM velocity; with
//! `[mujoco] mpc_velocity = "angular_momentum"` the ALIP velocity ([`alip_velocity`]), which
//! carries the swinging leg's centroidal angular momentum. The OSC's CoM reference segment
//! always starts from the CoM velocity (it is what the CoM task tracks).

use crate::estimator::{Estimator, pelvis_pose};
use crate::log::{Foothold, Mode, ObstacleInfo, RunLog, Side, TickRecord, WholeBodyRecord};
use crate::mujoco_sim::{CassieSim, FallKind, RenderView, SimError, default_scene_path};
use crate::obstacles;
use crate::osc::{OscController, OscError, OscReference};
use crate::planner::{Planner, PlannerError};
use crate::scenario::{MpcVelocity, Scenario, StateSource, Sway};
use crate::summary::{Event, EventKind, RunResult, TouchdownCounts};
use crate::swing::SwingTrajectory;
use cassie_generated::cassie::{NQ, NV, Tick};
use cassie_generated::osc::COM_WEIGHT;
use std::path::PathBuf;

/// Control period (1 kHz).
pub const CONTROL_DT_S: f64 = 0.001;
/// MPC period in control ticks (200 Hz).
pub const MPC_EVERY_TICKS: usize = 5;
/// Time over which the pelvis height reference moves from the start height to the command.
pub const HEIGHT_RAMP_S: f64 = 1.0;
/// After a touchdown the new stance foot is kept out of the estimator's leg-kinematics update
/// for this long (s): at the scheduled touchdown the foot may still be landing or bouncing, and
/// anchoring a moving foot corrupts the pelvis velocity (the IMU bridges the gap).
pub const ESTIMATOR_SETTLE_S: f64 = 0.03;
/// Touchdown detection: the swing foot counts as down within this height of the stance foot.
pub const CONTACT_HEIGHT_M: f64 = 0.003;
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
/// Time over which a sway's amplitude fades in (the reference starts at rest).
pub const SWAY_FADE_S: f64 = 2.0;

#[derive(Debug, thiserror::Error)]
pub enum WholeBodyError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Osc(#[from] OscError),
    #[error(transparent)]
    Planner(#[from] PlannerError),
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

/// Kinematic touchdown detection on flat ground: the swing foot's lower point (toe or heel) is
/// within [`CONTACT_HEIGHT_M`] of the stance foot's lower point and not rising. Relative heights
/// come from the leg kinematics and the pelvis orientation only, so the test holds on the
/// estimate as on the true state (the estimator's absolute height may drift).
fn swing_foot_down(t: &Tick, v: &[f64; NV], swing: usize) -> bool {
    let low = |k: usize| {
        let p = foot_points(t, k);
        p[0][2].min(p[1][2])
    };
    let rows = [3 * 2 * swing + 2, 3 * (2 * swing + 1) + 2];
    let vz = rows
        .iter()
        .map(|&r| dot(&t.contact_jac[r * NV..(r + 1) * NV], v))
        .fold(f64::INFINITY, f64::min);
    low(swing) - low(1 - swing) < CONTACT_HEIGHT_M && vz <= 0.05
}

/// The CoM reference of a `[mujoco.sway]` about `com0` at `t_s`: position, velocity and
/// acceleration. The amplitude fades in over [`SWAY_FADE_S`] (smooth envelope `e`), so the
/// reference starts at rest; the derivatives are exact.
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
    p[sw.axis] += a * e * sn;
    vel[sw.axis] = a * (de * sn + e * w * cs);
    acc[sw.axis] = a * (dde * sn + 2.0 * de * w * cs - e * w * w * sn);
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

/// Runs a scenario on the MuJoCo backend. `progress` gets the fraction done; `snapshot` asks for
/// an image of the robot at a time into a PNG file (offscreen rendering, where available).
pub fn run(
    sc: &Scenario,
    snapshot: Option<(f64, &std::path::Path)>,
    mut progress: impl FnMut(f64),
) -> Result<RunResult, WholeBodyError> {
    let path = sc
        .mujoco
        .model
        .as_ref()
        .map_or_else(default_scene_path, PathBuf::from);
    let mut sim = CassieSim::load(&path)?;
    sim.reset_home();
    let (q0, v0) = sim.ground_truth();
    let mut estimator = Estimator::new(&q0, &v0);
    let mut osc = OscController::new(sc.solver, &q0)?;

    // Where the feet and the CoM start (the planner's support and hold point).
    let mut t_start = Tick::new();
    t_start.evaluate(&q0, &v0);
    let foot = |k: usize| {
        let p = &t_start.contact_pos;
        [
            0.5 * (p[6 * k] + p[6 * k + 3]),
            0.5 * (p[6 * k + 1] + p[6 * k + 4]),
        ]
    };
    let feet = [foot(0), foot(1)];
    let com0 = [t_start.com[0], t_start.com[1]];
    let mut planner = Planner::new(sc, com0, feet)?;
    let omega = cassie_generated::mpc::STAND.omega2.sqrt();
    let z0 = t_start.pelvis_pos[2];

    let n_ticks = (sc.duration_s / CONTROL_DT_S).round() as usize;
    let mut records = Vec::with_capacity(n_ticks);
    let mut footholds = vec![
        Foothold {
            t_s: 0.0,
            side: Side::Left,
            pos_in_world: feet[0],
        },
        Foothold {
            t_s: 0.0,
            side: Side::Right,
            pos_in_world: feet[1],
        },
    ];
    let mut events = Vec::new();
    let mut collided = vec![false; sc.obstacles.len()];
    // LIPM reference segment: start time, start state [p, v] per axis, CoP.
    let mut segment: Option<(f64, [[f64; 2]; 2], [f64; 2])> = None;
    // The planner's: a run that starts stepping is stepping from the first tick (its weight shift
    // included).
    let mut mode = planner.mode;
    let mut rho = 0.0;
    let mut n_solves_seen = 0;
    let mut robot_image = None;
    // Feet carrying load this tick: both while standing, the stance foot while stepping.
    let mut stance = [true, true];
    let mut swing: Option<(Side, SwingTrajectory, [[f64; 3]; 2])> = None;
    let mut replan = false;
    let mut steps_taken = 0;
    // Last touchdown time per foot: the estimator trusts a new stance foot only once the impact
    // has settled.
    let mut touched_down_at = [f64::NEG_INFINITY; 2];
    // When the step clock reached the step period with the swing foot still in the air.
    let mut overdue_since: Option<f64> = None;
    // The swing foot detected on the ground before the step period ended (double support).
    let mut landed_early: Option<Side> = None;
    let mut touchdowns = TouchdownCounts::default();
    // Gait initiation (see GAIT_INITIATION_S): the lateral direction toward the first stance
    // foot, while the weight shift lasts.
    let initiation = if sc.mujoco.sway.is_none() {
        planner
            .choose_first_stance_now(0.0, [com0[0], 0.0, com0[1], 0.0])
            .map(|side| (feet[side.index()][1] - com0[1]).signum())
    } else {
        None
    };

    for tick in 0..n_ticks {
        let t_s = tick as f64 * CONTROL_DT_S;
        let sensors = sim.sensors();
        let dt = if tick == 0 { 0.0 } else { CONTROL_DT_S };
        let est_stance =
            std::array::from_fn(|k| stance[k] && t_s - touched_down_at[k] >= ESTIMATOR_SETTLE_S);
        let (qe, ve) = estimator.update(&sensors, est_stance, dt);
        let (qt, vt) = sim.ground_truth();
        let (q, v): (&[f64; NQ], &[f64; NV]) = match sc.mujoco.state {
            StateSource::Estimated => (&qe, &ve),
            StateSource::GroundTruth => (&qt, &vt),
        };
        // The OSC's evaluation at the controller's state, shared (it is reused by the OSC).
        let t_ctrl = osc.dynamics(q, v);
        let (com_c, comv_c) = com_state(t_ctrl, v);

        // Touchdown (contact-driven swing, clock-driven step): a swing foot detected on the
        // ground before the step period ends joins the support at once (double support until
        // the clock ends the step); one still in the air at the end keeps descending (single
        // support is extended) until detected or MAX_LATE_TOUCHDOWN_S. The step ends where the
        // foot landed, not where it was planned.
        let mut end_step = false;
        if let Some((side, _, _)) = &swing {
            let phase = planner.t_in_step / planner.step_period_s();
            let down =
                phase >= TOUCHDOWN_EARLIEST_PHASE && swing_foot_down(t_ctrl, v, side.index());
            let overdue_s = overdue_since.map_or(0.0, |t0| t_s - t0);
            if down && overdue_since.is_none() {
                landed_early = Some(*side);
                touchdowns.early += 1;
                touched_down_at[side.index()] = t_s;
                swing = None;
            } else if down || overdue_s > MAX_LATE_TOUCHDOWN_S {
                if down {
                    touchdowns.late += 1;
                } else {
                    touchdowns.undetected += 1;
                }
                touched_down_at[side.index()] = t_s;
                end_step = true;
            }
        } else if landed_early.is_some() && planner.step_overdue() {
            end_step = true;
        }
        if end_step && let Some((side, _planned)) = planner.touchdown() {
            let pts = foot_points(t_ctrl, side.index());
            let landed = mid(pts[0], pts[1]);
            planner.feet[side.index()] = [landed[0], landed[1]];
            footholds.push(Foothold {
                t_s,
                side,
                pos_in_world: [landed[0], landed[1]],
            });
            steps_taken += 1;
            swing = None;
            landed_early = None;
            replan = true;
            overdue_since = None;
        }
        if planner.step_overdue() && landed_early.is_none() {
            overdue_since.get_or_insert(t_s);
        }

        // Reference: sway, or the standing MPC's CoP through the LIPM.
        let mut solve_time_us = None;
        let initiating = initiation.is_some() && t_s < GAIT_INITIATION_S;
        let (com_ref, com_vel_ref, com_acc_ref, cop) = if let Some(dir) = initiation
            && initiating
        {
            // Reported CoP: the LIPM's for this acceleration, `p - a / w^2` (toward the swing
            // foot, pushing the CoM toward the stance foot).
            let a = dir * GAIT_INITIATION_SPEED_MPS / GAIT_INITIATION_S;
            let p = [com0[0], com0[1] + 0.5 * a * t_s * t_s];
            (
                p,
                [0.0, a * t_s],
                [0.0, a],
                [p[0], p[1] - a / (omega * omega)],
            )
        } else if let Some(sw) = &sc.mujoco.sway {
            let (p, vel, acc) = sway_reference(sw, com0, t_s);
            (p, vel, acc, [f64::NAN; 2])
        } else {
            // The MPC pauses between a detected or overdue touchdown and the end of the step:
            // its decision for this step (the foothold) is already executed or being executed,
            // and replanning it would move a foot that is down (measured: replanning during
            // the double support cost 10-20 % of the walking speed). The current segment, under
            // the stance foot, continues; the next MPC tick starts the next step.
            let paused = overdue_since.is_some() || landed_early.is_some();
            if (tick % MPC_EVERY_TICKS == 0 && !paused) || segment.is_none() || replan {
                replan = false;
                // The LIPM state's velocity (only MPC ticks need it).
                let comv_mpc = match sc.mujoco.mpc_velocity {
                    MpcVelocity::Com => [comv_c[0], comv_c[1]],
                    MpcVelocity::AngularMomentum => alip_velocity(t_ctrl, v, stance),
                };
                let o = planner.mpc_tick(t_s, [com_c[0], comv_mpc[0], com_c[1], comv_mpc[1]]);
                let new = &planner.solves[n_solves_seen..];
                solve_time_us = Some(new.iter().map(|s| s.time_us).sum());
                n_solves_seen = planner.solves.len();
                mode = o.mode;
                rho = o.rho_input_m;
                segment = Some((t_s, [[com_c[0], comv_c[0]], [com_c[1], comv_c[1]]], o.cop));
                if mode == Mode::Step && landed_early.is_none() {
                    let side = planner.stance.other();
                    let target = planner.next_foothold;
                    match &mut swing {
                        Some((s_side, traj, _)) if *s_side == side => {
                            if let Some(tg) = target {
                                traj.retarget(t_s, tg);
                            }
                        }
                        _ => {
                            // Lift-off: the swing foot's centre and each point's offset from it.
                            let k = side.index();
                            let pts = foot_points(t_ctrl, k);
                            let c = mid(pts[0], pts[1]);
                            let t1 = t_s + (planner.step_period_s() - planner.t_in_step);
                            let traj = SwingTrajectory::new(
                                t_s,
                                t1,
                                c,
                                target.unwrap_or([c[0], c[1]]),
                                cassie_generated::osc::SWING_APEX_M,
                                cassie_generated::osc::SWING_TOUCHDOWN_MPS,
                            );
                            let off = [sub(pts[0], c), sub(pts[1], c)];
                            swing = Some((side, traj, off));
                        }
                    }
                } else if mode != Mode::Step {
                    swing = None;
                    landed_early = None;
                }
            }
            let (ts, x0, u) = segment.unwrap_or((t_s, [[com_c[0], 0.0], [com_c[1], 0.0]], com0));
            let tau = t_s - ts;
            let (ch, sh) = ((omega * tau).cosh(), (omega * tau).sinh());
            let mut p = [0.0; 2];
            let mut vel = [0.0; 2];
            let mut acc = [0.0; 2];
            for a in 0..2 {
                let e = x0[a][0] - u[a];
                p[a] = u[a] + e * ch + x0[a][1] / omega * sh;
                vel[a] = e * omega * sh + x0[a][1] * ch;
                acc[a] = omega * omega * (p[a] - u[a]);
            }
            (p, vel, acc, u)
        };
        let (h_ref, hd_ref) = ramp(z0, sc.mujoco.pelvis_height_m, t_s, HEIGHT_RAMP_S);
        // Contact schedule (time-based, from the planner's step clock) and swing targets.
        stance = match (mode, &swing) {
            (Mode::Step, Some((side, _, _))) => {
                let k = side.index();
                [k != 0, k != 1]
            }
            _ => [true, true],
        };
        let mut contact_acc = [0.0; 12];
        if let Some((side, traj, off)) = &swing {
            let k = side.index();
            let r = traj.at(t_s);
            for (j, o) in off.iter().enumerate() {
                let row = 3 * (2 * k + j);
                for a in 0..3 {
                    let p = t_ctrl.contact_pos[row + a];
                    let vel = dot(&t_ctrl.contact_jac[(row + a) * NV..(row + a + 1) * NV], v);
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
            stance,
            contact_acc,
            // In single support the CoM is an inverted pendulum over a line-contact foot: its
            // horizontal motion is governed by where the MPC puts the next foot, not by
            // tracking (which would fight the stance foot); only the double-support phases
            // track the planned CoM.
            com_weight: if stance == [true, true] {
                [COM_WEIGHT[0], COM_WEIGHT[1]]
            } else {
                SINGLE_SUPPORT_COM_WEIGHT
            },
        };
        let out = osc.tick(t_s, q, v, &reference);

        // Disturbances, then physics for one control period.
        let push = sc
            .mujoco
            .pushes
            .iter()
            .filter(|p| t_s >= p.t_s && t_s < p.t_s + p.duration_s)
            .fold([0.0; 3], |acc, p| {
                [
                    acc[0] + p.force_n[0],
                    acc[1] + p.force_n[1],
                    acc[2] + p.force_n[2],
                ]
            });
        sim.push(push);

        // Log this tick (true state from the simulator).
        // On the true state the OSC's evaluation is this one: no second evaluation.
        let (com_t, comv_t) = com_state(osc.dynamics(&qt, &vt), &vt);
        // The pelvis pose is in q itself (the root coordinates): no dynamics evaluation needed.
        let (pose_t, vel_t) = (pelvis_pose(&qt), [vt[0], vt[1], vt[2]]);
        let (pose_e, vel_e) = (pelvis_pose(&qe), [ve[0], ve[1], ve[2]]);
        let com_xy = [com_t[0], com_t[1]];
        for (i, ob) in sc.obstacles.iter().enumerate() {
            if ob.present_at(t_s) && !collided[i] {
                let c = ob.centre_at(t_s);
                if (c[0] - com_xy[0]).hypot(c[1] - com_xy[1]) < ob.radius_m {
                    collided[i] = true;
                    events.push(Event {
                        t_s,
                        kind: EventKind::Collision { obstacle: i },
                    });
                }
            }
        }
        records.push(TickRecord {
            t_s,
            mode,
            com_in_world: com_xy,
            com_vel_in_world: [comv_t[0], comv_t[1]],
            cop_in_world: cop,
            cmd_vel: sc.command.velocity_at(t_s),
            left_foot_in_world: planner.feet[0],
            right_foot_in_world: planner.feet[1],
            stance: (mode == Mode::Step).then_some(planner.stance),
            rho_input_m: rho,
            obstacles_in_world: sc
                .obstacles
                .iter()
                .map(|ob| {
                    if ob.present_at(t_s) {
                        ob.centre_at(t_s)
                    } else {
                        [f64::NAN; 2]
                    }
                })
                .collect(),
            clearance_m: obstacles::clearance(&sc.obstacles, t_s, com_xy),
            solve_time_us,
            whole_body: Some(WholeBodyRecord {
                // Commanded; within the limits by construction (the QP bounds them).
                torques: out.tau,
                contact_forces: sim.contact_forces(),
                osc_contact_forces: out.forces,
                pelvis_true: pose_t,
                pelvis_est: pose_e,
                pelvis_vel_true: vel_t,
                pelvis_vel_est: vel_e,
                pelvis_ref: [com_ref[0], com_ref[1], h_ref],
                com_true: com_t,
                // The CoM height is not tracked (the pelvis height is): no z reference.
                com_ref: [com_ref[0], com_ref[1], f64::NAN],
                osc_solve_us: out.solve_us,
                osc_status: out.status,
            }),
        });

        sim.step_ms(&out.tau);
        // The step clock starts with the first step, after the weight shift.
        if !initiating {
            planner.advance_clock_until_touchdown(CONTROL_DT_S);
        }
        if let Some((at, path)) = snapshot
            && robot_image.is_none()
            && t_s + CONTROL_DT_S >= at.min(sc.duration_s - CONTROL_DT_S)
        {
            robot_image = Some(
                sim.render_png(path, 960, 720, RenderView::default())
                    .map(|()| path.to_path_buf())
                    .map_err(|e| e.to_string()),
            );
        }
        if let Some(fall) = sim.fall_check() {
            let what = match fall.kind {
                FallKind::PelvisLow { .. } => "pelvis below the fall height",
                FallKind::NonFootContact { .. } => "a non-foot body touched the floor",
                FallKind::Diverged => "the simulation diverged",
            };
            events.push(Event {
                t_s: fall.t_s,
                kind: EventKind::Fall { what },
            });
            break;
        }
        if tick % 500 == 0 {
            progress(tick as f64 / n_ticks as f64);
        }
    }
    progress(1.0);
    let log = RunLog {
        scenario: sc.name.clone(),
        theta_ub: sc.theta_ub,
        theta_lb: sc.theta_lb,
        records,
        footholds,
        obstacles: sc
            .obstacles
            .iter()
            .map(|o| ObstacleInfo {
                radius_m: o.radius_m,
                danger_radius_m: o.danger_radius_m,
            })
            .collect(),
    };
    Ok(RunResult {
        log,
        events,
        switches: planner.switches.clone(),
        solves: planner.solves.clone(),
        steps_taken,
        touchdowns: Some(touchdowns),
        robot_image,
    })
}
