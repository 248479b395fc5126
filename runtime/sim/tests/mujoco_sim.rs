//! The MuJoCo simulator side (`cassie_sim::mujoco_sim`) and the contact-aided estimator
//! (`cassie_control::estimator`), run for real on `assets/agility_cassie/scene.xml`. These
//! tests never skip: without MuJoCo the binary does not link, without the model `load` fails
//! with a message saying where it looked.

#![allow(clippy::needless_range_loop)] // index loops over parallel arrays read clearer here

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Instant;

use cassie_control::estimator::{Estimator, EstimatorParams, quat_to_rpy};
use cassie_generated::cassie::{NQ, NV, Tick};
use cassie_sim::mujoco_sim::*;

// ------------------------------------------------------------------------------------------------
// Allocation counting on the current thread (tests run on several threads).
// ------------------------------------------------------------------------------------------------

struct CountingAlloc;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn allocs() -> u64 {
    ALLOCS.with(Cell::get)
}

// ------------------------------------------------------------------------------------------------

fn load() -> CassieSim {
    let path = default_scene_path();
    CassieSim::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn missing_model_is_a_typed_error_naming_the_path() {
    let err = CassieSim::load(std::path::Path::new("/nonexistent/scene.xml")).unwrap_err();
    assert!(matches!(err, SimError::NotFound { .. }));
    let text = err.to_string();
    assert!(text.contains("/nonexistent/scene.xml"), "{text}");
}

#[test]
fn ground_truth_at_home_matches_keyframe_and_generated_kinematics() {
    let sim = load();
    assert_eq!(sim.time(), 0.0);
    let (q, v) = sim.ground_truth();
    // MuJoCo's `home` against the importer's reading of the same keyframe, bit for bit.
    assert_eq!(cassie_generated::cassie::KEYFRAME, "home");
    assert_eq!(q, cassie_generated::cassie::KEYFRAME_Q);
    assert!(v.iter().all(|&x| x == 0.0));
    assert_eq!(sim.torque_limits(), TORQUE_LIMITS);
    assert_eq!(sim.actuated_dofs(), ACTUATED_DOFS);

    // The generated reduced model puts the contact points where MuJoCo has the foot bodies.
    let mut tick = Tick::new();
    tick.evaluate(&q, &v);
    let model = sim.model();
    let data = sim.data();
    let mut worst: f64 = 0.0;
    for (p, body) in [
        (0, "left-foot"),
        (1, "left-foot"),
        (2, "right-foot"),
        (3, "right-foot"),
    ] {
        let b = model
            .name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, body)
            .unwrap();
        let local = cassie_generated::cassie::CONTACT_POINTS[p].pos;
        let (x, r) = (data.xpos()[b], data.xmat()[b]);
        for k in 0..3 {
            let w = x[k] + r[3 * k] * local[0] + r[3 * k + 1] * local[1] + r[3 * k + 2] * local[2];
            worst = worst.max((w - tick.contact_pos[3 * p + k]).abs());
        }
    }
    eprintln!("generated vs MuJoCo contact point position at home: max error {worst:.2e} m");
    assert!(worst < 1e-9, "contact points differ by {worst} m");

    // Standing on its feet: no fall, four foot contacts carry the weight after a step.
    assert_eq!(sim.fall_check(), None);
    let mut sim = sim;
    sim.step_ms(&[0.0; NU]);
    let f = sim.contact_forces();
    let fz = f[0][2] + f[1][2];
    eprintln!(
        "contact forces after 1 ms: left {:?} right {:?} N",
        f[0], f[1]
    );
    assert!(fz > 0.0 && f[0][2] > 0.0 && f[1][2] > 0.0, "{f:?}");
}

fn assert_sensors_match_truth(sim: &CassieSim, label: &str) {
    let s = sim.sensors();
    let (q, v) = sim.ground_truth();
    assert_eq!(s.t_s, sim.time());
    let mut worst: f64 = 0.0;
    for i in 0..NU {
        let dof = ACTUATED_DOFS[i];
        worst = worst.max((s.motor_pos[i] - q[dof + 1]).abs());
        worst = worst.max((s.motor_vel[i] - v[dof]).abs());
    }
    for i in 0..6 {
        let dof = JOINT_ENCODER_DOFS[i];
        worst = worst.max((s.joint_pos[i] - q[dof + 1]).abs());
        worst = worst.max((s.joint_vel[i] - v[dof]).abs());
    }
    for k in 0..4 {
        worst = worst.max((s.imu_quat[k] - q[3 + k]).abs());
    }
    for k in 0..3 {
        worst = worst.max((s.gyro[k] - v[3 + k]).abs());
    }
    eprintln!("{label}: sensors vs ground truth max error {worst:.2e}");
    assert!(
        worst < 1e-9,
        "{label}: sensors differ from ground truth by {worst}"
    );
}

#[test]
fn sensors_are_consistent_with_ground_truth() {
    let mut sim = load();
    assert_sensors_match_truth(&sim, "home");
    let s = sim.sensors();
    // At home the feet barely press on the floor (13 N each): the robot starts in near free
    // fall, so the accelerometer (specific force) reads almost zero.
    eprintln!("accelerometer at home: {:?}", s.accel);
    assert!(s.accel.iter().all(|a| a.abs() < 1.0));
    for _ in 0..100 {
        sim.step_ms(&[0.0; NU]);
    }
    let (_, v) = sim.ground_truth();
    assert!(
        v.iter().map(|x| x.abs()).fold(0.0, f64::max) > 0.1,
        "should be moving"
    );
    assert_sensors_match_truth(&sim, "t = 0.1 s falling");

    // The accelerometer agrees with the pelvis acceleration: over 1 ms the IMU site velocity
    // changes by about (R a + g) dt. Compare with finite differences of the true state.
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        let (q0, v0) = sim.ground_truth();
        let s = sim.sensors();
        sim.step_ms(&[0.0; NU]);
        let (_, v1) = sim.ground_truth();
        let r = cassie_control::estimator::quat_to_mat([q0[3], q0[4], q0[5], q0[6]]);
        let mut a = [0.0; 3];
        for k in 0..3 {
            a[k] = (0..3).map(|j| r[3 * k + j] * s.accel[j]).sum::<f64>() - [0.0, 0.0, 9.81][k];
        }
        let fd: Vec<f64> = (0..3).map(|k| (v1[k] - v0[k]) / 1e-3).collect();
        // Lever arm of the IMU offset makes these differ slightly; compare loosely.
        for k in 0..3 {
            worst = worst.max((a[k] - fd[k]).abs());
        }
    }
    eprintln!(
        "accelerometer (world, gravity removed) vs finite-difference pelvis accel: {worst:.3} m/s^2"
    );
    assert!(worst < 2.0, "accelerometer inconsistent by {worst} m/s^2");

    // Noise is off by default, seeded and deterministic when on.
    sim.set_noise(Some(7));
    let a = sim.sensors();
    assert_eq!(a, sim.sensors(), "sensors() is idempotent within a tick");
    let (q, _) = sim.ground_truth();
    let shin_err = (a.joint_pos[0] - q[JOINT_ENCODER_DOFS[0] + 1]).abs();
    assert!(shin_err > 0.0 && shin_err < 2e-3, "shin noise {shin_err}");
    sim.set_noise(None);
    assert_sensors_match_truth(&sim, "noise off again");
}

/// Runs the robot from home without torque, feeding the estimator; both feet are marked in
/// contact for the first `stance_s`. Returns (max position error during stance, max position
/// error until `until_s`, max velocity error during stance).
/// The estimator's parameters for the simulated sensors: the defaults suit Cassie's quantised
/// encoders; with the model's declared 2e-4 rad of white noise on the shin and tarsus encoders,
/// their differenced rates put about 0.23 m/s of noise on a foot's kinematic velocity, and the
/// velocity measurement's std (and with it the velocity gate) must say so.
fn params_for(noise: Option<u64>) -> EstimatorParams {
    let defaults = EstimatorParams::default();
    match noise {
        Some(_) => EstimatorParams {
            vel_std: 0.25,
            ..defaults
        },
        None => defaults,
    }
}

fn run_estimator(noise: Option<u64>, stance_s: f64, until_s: f64) -> (f64, f64, f64, Estimator) {
    let mut sim = load();
    sim.set_noise(noise);
    let (q0, v0) = sim.ground_truth();
    let mut est = Estimator::with_params(&q0, &v0, params_for(noise));
    let (mut pos_stance, mut pos_all, mut vel_stance) = (0.0f64, 0.0f64, 0.0f64);
    let steps = (until_s * 1000.0).round() as usize;
    for k in 0..steps {
        sim.step_ms(&[0.0; NU]);
        let t = sim.time();
        let stance = t <= stance_s;
        let (qe, ve) = est.update(&sim.sensors(), [stance; 2], 1e-3);
        let (q, v) = sim.ground_truth();
        assert!(
            qe.iter().chain(&ve).all(|x| x.is_finite()),
            "NaN at tick {k}"
        );
        let ep = (0..3).map(|i| (qe[i] - q[i]).powi(2)).sum::<f64>().sqrt();
        let ev = (0..3).map(|i| (ve[i] - v[i]).powi(2)).sum::<f64>().sqrt();
        pos_all = pos_all.max(ep);
        if stance {
            pos_stance = pos_stance.max(ep);
            vel_stance = vel_stance.max(ev);
        }
    }
    (pos_stance, pos_all, vel_stance, est)
}

#[test]
fn estimator_tracks_a_free_fall_with_feet_in_contact() {
    let (pos_stance, pos_all, vel_stance, est) = run_estimator(None, 0.2, 0.3);
    eprintln!(
        "estimator, no noise: pelvis position error max {:.2} mm over 0-0.2 s (feet in contact), \
         {:.2} mm over 0-0.3 s; velocity error max {:.3} m/s in contact; rejects {:?}",
        pos_stance * 1e3,
        pos_all * 1e3,
        vel_stance,
        est.rejects()
    );
    // Measured: 1.4 mm, 1.7 mm, 0.044 m/s. The velocity error peaks while a limp foot rocks
    // onto its heel and the toe point rises (before it is LIFT_M up and dropped).
    assert!(
        pos_stance < 0.003,
        "position error {pos_stance} m in contact"
    );
    assert!(pos_all < 0.003, "position error {pos_all} m until 0.3 s");
    assert!(
        vel_stance < 0.08,
        "velocity error {vel_stance} m/s in contact"
    );
    assert_eq!(est.rejects().total(), 0);

    let (pos_stance, pos_all, vel_stance, _) = run_estimator(Some(42), 0.2, 0.3);
    eprintln!(
        "estimator, model noise: position error max {:.2} mm (contact), {:.2} mm (0-0.3 s); \
         velocity error max {:.3} m/s",
        pos_stance * 1e3,
        pos_all * 1e3,
        vel_stance
    );
    // With the model's 2e-4 rad encoder noise and the estimator told of it (`params_for`):
    // measured 1.4 mm, 1.5 mm, 0.047 m/s (with the default 0.05 m/s velocity std the gates
    // reject most foot measurements: 4 mm, 0.16 m/s). Bounds: about twice that.
    assert!(pos_stance < 0.003 && pos_all < 0.003 && vel_stance < 0.1);
}

/// A velocity estimate knocked 0.5 m/s off while both feet stand still (started wrong with a
/// tight covariance, as after an unnoticed lift-off) is rejected by every foot's gate; the
/// lock-out ends once a foot's innovation has been steady for `LOCKOUT_UPDATES`, not when the
/// covariance has grown enough to admit it.
#[test]
fn estimator_recovers_from_a_gate_lockout() {
    use cassie_control::estimator::LOCKOUT_UPDATES;
    let mut sim = load();
    let (q0, mut v0) = sim.ground_truth();
    v0[0] += 0.5;
    let params = EstimatorParams {
        init_vel_std: 0.01,
        ..EstimatorParams::default()
    };
    let mut est = Estimator::with_params(&q0, &v0, params);
    let mut err_at = Vec::new();
    for _ in 0..100 {
        sim.step_ms(&[0.0; NU]);
        let (_, ve) = est.update(&sim.sensors(), [true; 2], 1e-3);
        let (_, v) = sim.ground_truth();
        err_at.push((ve[0] - v[0]).abs());
    }
    let r = est.rejects();
    eprintln!(
        "lock-out: x velocity error at 1, 10, 20, 30, 50, 100 ms: {:.3} {:.3} {:.3} {:.3} {:.3} {:.3}; {r:?}",
        err_at[0], err_at[9], err_at[19], err_at[29], err_at[49], err_at[99]
    );
    // Locked out at first: the error stays (the gate admits 0.15 m/s at this covariance).
    assert!(err_at[9] > 0.4, "{err_at:?}");
    assert!(r.lockouts >= 1, "{r:?}");
    // Measured: 0.5 m/s until the lock-out ends after LOCKOUT_UPDATES, then under 0.03 m/s
    // (the feet of the limp robot slide a little). Without the recovery (LOCKOUT_UPDATES set
    // beyond the run) the error stays 0.5 m/s for all 0.1 s.
    let n = LOCKOUT_UPDATES as usize;
    assert!(err_at[n + 5..].iter().all(|&e| e < 0.08), "{err_at:?}");
}

#[test]
fn estimator_rejects_non_finite_sensors() {
    let mut sim = load();
    let (q0, v0) = sim.ground_truth();
    let mut est = Estimator::new(&q0, &v0);
    for _ in 0..50 {
        sim.step_ms(&[0.0; NU]);
        est.update(&sim.sensors(), [true; 2], 1e-3);
    }
    let (q_good, _) = est.state();
    let mut bad = sim.sensors();
    bad.imu_quat[0] = f64::NAN;
    bad.gyro[1] = f64::INFINITY;
    bad.accel = [f64::NAN; 3];
    bad.motor_pos[3] = f64::NAN;
    bad.motor_pos[4] = f64::NAN; // falls back to the foot-joint encoder
    bad.joint_vel[0] = f64::NEG_INFINITY;
    let (q, v) = est.update(&bad, [true; 2], 1e-3);
    assert!(q.iter().chain(&v).all(|x| x.is_finite()));
    let r = est.rejects();
    eprintln!("rejects after one bad sample: {r:?}");
    assert_eq!((r.quat, r.gyro, r.accel), (1, 1, 1));
    assert_eq!(r.joints, 3);
    assert_eq!(&q[3..7], &q_good[3..7], "orientation kept");
    assert_eq!(q[7 + 3], q_good[7 + 3], "knee kept");
    assert_eq!(q[7 + 6], bad.joint_pos[2], "foot from the joint encoder");
    // Everything NaN, and a NaN dt, for many ticks: still finite, still close.
    let all_nan = Sensors {
        t_s: f64::NAN,
        motor_pos: [f64::NAN; NU],
        motor_vel: [f64::NAN; NU],
        joint_pos: [f64::NAN; 6],
        joint_vel: [f64::NAN; 6],
        imu_quat: [f64::NAN; 4],
        gyro: [f64::NAN; 3],
        accel: [f64::NAN; 3],
    };
    for _ in 0..100 {
        let (q, v) = est.update(&all_nan, [true, false], f64::NAN);
        assert!(q.iter().chain(&v).all(|x| x.is_finite()));
    }
    assert!(est.rejects().dt >= 100);
    // Back to good data: tracks again.
    for _ in 0..50 {
        sim.step_ms(&[0.0; NU]);
        est.update(&sim.sensors(), [true; 2], 1e-3);
    }
    let (qe, _) = est.state();
    let (q, _) = sim.ground_truth();
    let err = (0..3).map(|i| (qe[i] - q[i]).powi(2)).sum::<f64>().sqrt();
    eprintln!(
        "position error after 100 all-NaN ticks and 50 good ones: {:.2} mm",
        err * 1e3
    );
    assert!(err < 0.05, "{err}");
}

#[test]
fn fall_is_detected_within_one_second_without_control() {
    let mut sim = load();
    let mut fall = None;
    for _ in 0..1000 {
        sim.step_ms(&[0.0; NU]);
        if let Some(f) = sim.fall_check() {
            fall = Some(f);
            break;
        }
    }
    let fall = fall.expect("no fall detected within 1 s without torque");
    eprintln!("fall: {} ({fall:?})", sim.describe_fall(&fall));
    assert!(fall.t_s <= 1.0);
    // After the fall the robot keeps being detected as fallen and the state stays finite.
    for _ in 0..500 {
        sim.step_ms(&[0.0; NU]);
    }
    assert!(sim.fall_check().is_some());
    let (q, v) = sim.ground_truth();
    assert!(q.iter().chain(&v).all(|x| x.is_finite()));
    // reset_home brings it back.
    sim.reset_home();
    assert_eq!(sim.time(), 0.0);
    assert_eq!(sim.fall_check(), None);
    assert_eq!(sim.ground_truth().0[2], 1.0059301);
}

#[test]
fn non_finite_and_excessive_torques_are_handled() {
    let mut sim = load();
    let mut tau = [0.0; NU];
    tau[0] = f64::NAN;
    tau[4] = f64::INFINITY;
    tau[7] = f64::NEG_INFINITY;
    tau[2] = 1e6;
    tau[9] = -50.0;
    let r = sim.step_ms(&tau);
    assert_eq!(r.nonfinite_mask, 0b00_1001_0001);
    assert_eq!(r.clamped_mask, (1 << 2) | (1 << 9));
    assert_eq!(sim.nonfinite_torque_events(), 3);
    let applied = sim.applied_torques();
    assert_eq!(applied[0], 0.0);
    assert_eq!(applied[4], 0.0);
    assert_eq!(applied[7], 0.0);
    assert!((applied[2] - 195.2).abs() < 1e-9 && (applied[9] + 45.0).abs() < 1e-9);
    assert!(sim.data().ctrl().iter().all(|c| c.is_finite()));
    for _ in 0..100 {
        sim.step_ms(&[f64::NAN; NU]);
    }
    assert_eq!(sim.nonfinite_torque_events(), 3 + 1000);
    let (q, v) = sim.ground_truth();
    assert!(q.iter().chain(&v).all(|x| x.is_finite()));
}

#[test]
fn push_moves_the_pelvis_and_runs_are_deterministic() {
    let run = |push: [f64; 3]| {
        let mut sim = load();
        sim.push(push);
        for k in 0..200 {
            if k == 100 {
                sim.push([0.0; 3]);
            }
            sim.step_ms(&[0.0; NU]);
        }
        sim.ground_truth()
    };
    let (q_none, _) = run([0.0; 3]);
    let (q_push, _) = run([0.0, 200.0, 0.0]);
    let (q_push2, v_push2) = run([0.0, 200.0, 0.0]);
    eprintln!(
        "pelvis y after 0.2 s: unpushed {:.4} m, 200 N in +y for 0.1 s {:.4} m",
        q_none[1], q_push[1]
    );
    assert!(q_push[1] - q_none[1] > 0.02);
    assert_eq!(q_push, q_push2, "same inputs, same trajectory");
    assert!(v_push2.iter().all(|x| x.is_finite()));
}

#[test]
fn control_path_does_not_allocate_and_timing() {
    let mut sim = load();
    let (q0, v0) = sim.ground_truth();
    let mut est = Estimator::new(&q0, &v0);
    // Warm up (MuJoCo's arena is allocated by make_data, not here).
    sim.step_ms(&[0.0; NU]);
    let before = allocs();
    let start = Instant::now();
    let n = 300;
    let mut est_time = 0.0;
    for _ in 0..n {
        sim.step_ms(&[1.0; NU]);
        let s = sim.sensors();
        let t0 = Instant::now();
        let (q, v): ([f64; NQ], [f64; NV]) = est.update(&s, [true; 2], 1e-3);
        est_time += t0.elapsed().as_secs_f64();
        std::hint::black_box((q, v, sim.contact_forces(), sim.fall_check()));
    }
    let elapsed = start.elapsed().as_secs_f64();
    let after = allocs();
    eprintln!(
        "per tick: {:.1} us total (step_ms + sensors + estimator + contact_forces + fall_check), \
         estimator {:.1} us",
        elapsed / n as f64 * 1e6,
        est_time / n as f64 * 1e6
    );
    assert_eq!(after - before, 0, "allocations in the control path");
    let _ = quat_to_rpy(est.state().0[3..7].try_into().unwrap());
}

/// A joint-space PD to the home pose (not a balance controller: the robot tips forward and falls
/// after about 1.3 s) loads both feet with 100-240 N each; the estimator, with both feet marked
/// in contact, tracks the pelvis over the first 0.8 s.
#[test]
fn estimator_tracks_the_pelvis_under_joint_pd_on_loaded_feet() {
    // Without noise (the encoders as Cassie's interface quantises them, exact here), and with
    // the model's declared sensor noise.
    let (ep, ev, tilt) = joint_pd_estimate_errors(None);
    // Measured: 5.3 mm, 0.019 m/s, 0.18 deg. The IMU is exact here, and the feet tip forward
    // with the robot while both points stay within LIFT_M of the floor: the floor's toe-heel
    // measurements read the feet's pitch as the pelvis's (0.01 deg without them, 3.5 mm). In
    // walking the OSC holds the stance foot flat and they halve the pitch error (0.13 -> 0.07
    // deg RMS walking sideways through Cassie's interface).
    assert!(ep < 0.007, "position error {ep} m");
    assert!(ev < 0.05, "velocity error {ev} m/s");
    assert!(tilt < 0.3f64.to_radians(), "tilt error {tilt} rad");
    // The model declares 2e-4 rad of white noise on the shin and tarsus encoders (16 times the
    // 18-bit resolution). Their rates are the difference of the angle over 1 ms, which carries
    // that noise as 0.28 rad/s per joint; with the estimator told of it (`params_for`) measured
    // 5.4 mm, 0.032 m/s (3.6 mm without the toe-heel tilt). Bounds: about 1.5 and 2 times that.
    let (ep, ev, _) = joint_pd_estimate_errors(Some(3));
    assert!(ep < 0.008, "position error {ep} m");
    assert!(ev < 0.06, "velocity error {ev} m/s");
}

/// Max pelvis position and velocity errors of the estimator over 0.8 s of the joint PD.
fn joint_pd_estimate_errors(noise: Option<u64>) -> (f64, f64, f64) {
    let mut sim = load();
    sim.set_noise(noise);
    let (q0, v0) = sim.ground_truth();
    let mut est = Estimator::with_params(&q0, &v0, params_for(noise));
    let kp = [
        400.0, 400.0, 400.0, 400.0, 50.0, 400.0, 400.0, 400.0, 400.0, 50.0,
    ];
    let kd = [10.0, 10.0, 10.0, 10.0, 2.0, 10.0, 10.0, 10.0, 10.0, 2.0];
    let (mut ep, mut ev, mut fz_min) = (0.0f64, 0.0f64, f64::INFINITY);
    let mut tilt = 0.0f64;
    for k in 0..800 {
        let s = sim.sensors();
        let tau: [f64; NU] = std::array::from_fn(|i| {
            kp[i] * (q0[ACTUATED_DOFS[i] + 1] - s.motor_pos[i]) - kd[i] * s.motor_vel[i]
        });
        sim.step_ms(&tau);
        let (qe, ve) = est.update(&sim.sensors(), [true; 2], 1e-3);
        let (q, v) = sim.ground_truth();
        ep = ep.max((0..3).map(|i| (qe[i] - q[i]).powi(2)).sum::<f64>().sqrt());
        ev = ev.max((0..3).map(|i| (ve[i] - v[i]).powi(2)).sum::<f64>().sqrt());
        let (te, tt) = (
            quat_to_rpy(qe[3..7].try_into().unwrap()),
            quat_to_rpy(q[3..7].try_into().unwrap()),
        );
        tilt = tilt.max((te[0] - tt[0]).abs().max((te[1] - tt[1]).abs()));
        if k > 200 {
            let f = sim.contact_forces();
            fz_min = fz_min.min(f[0][2].min(f[1][2]));
        }
    }
    eprintln!(
        "joint PD, 0.8 s, noise {noise:?}: position error max {:.2} mm, velocity error max \
         {:.3} m/s, tilt error max {:.3} deg, min foot fz after 0.2 s {fz_min:.0} N",
        ep * 1e3,
        ev,
        tilt.to_degrees()
    );
    assert_eq!(sim.fall_check(), None);
    assert!(fz_min > 50.0, "feet should be loaded ({fz_min} N)");
    (ep, ev, tilt)
}

/// Headless rendering through EGL (Mesa surfaceless). On a machine without libEGL the typed
/// `Unavailable` error is the expected outcome; where libEGL is installed (as here) the image
/// must be a real PNG.
#[test]
fn renders_the_robot_headless_or_says_why_not() {
    let mut sim = load();
    let tmp = tempfile::Builder::new()
        .prefix("runtime-mujoco-render-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let path = dir.join("cassie_home.png");
    let start = Instant::now();
    match sim.render_png(&path, 640, 480, RenderView::default()) {
        Ok(()) => {
            let bytes = std::fs::read(&path).unwrap();
            eprintln!(
                "rendered {} ({} bytes) in {:.2} s",
                path.display(),
                bytes.len(),
                start.elapsed().as_secs_f64()
            );
            assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 10_000);
        }
        Err(RenderError::Unavailable(why)) => {
            let egl_installed = [
                "/usr/lib/x86_64-linux-gnu/libEGL.so.1",
                "/usr/lib/libEGL.so.1",
            ]
            .iter()
            .any(|p| std::path::Path::new(p).exists());
            assert!(
                !egl_installed,
                "libEGL is installed but rendering is unavailable: {why}"
            );
            eprintln!("rendering unavailable here: {why}");
        }
        Err(e) => panic!("rendering failed: {e}"),
    }
}

/// A stance foot whose kinematics suddenly imply a 3 m/s slip (a tarsus turning fast, as at an
/// impact or a slip) is rejected by the innovation gate instead of dragging the pelvis
/// velocity estimate; at rest the flat-ground anchors keep the height exact.
#[test]
fn estimator_gates_implausible_foot_motion() {
    let sim = load();
    let (q0, v0) = sim.ground_truth();
    let mut est = Estimator::new(&q0, &v0);
    let good = sim.sensors();
    for _ in 0..50 {
        est.update(&good, [true, true], 0.001);
    }
    let mut bad = good;
    let before = est.rejects().gated;
    for _ in 0..5 {
        // Left tarsus (joint encoders: shin, tarsus, foot per leg) turning at 8 rad/s, which
        // moves the left foot at ~3 m/s relative to the pelvis (its rate is the angle's
        // difference).
        bad.joint_pos[1] += 0.008;
        let (_, v) = est.update(&bad, [true, true], 0.001);
        let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        // The right foot still measures rest; the left one must not pull the estimate.
        assert!(
            speed < 0.1,
            "pelvis speed estimate {speed} m/s from a slipping foot"
        );
    }
    assert!(
        est.rejects().gated > before,
        "the slipping foot was not gated"
    );
    let (q, _) = est.update(&good, [true, true], 0.001);
    assert!((q[2] - q0[2]).abs() < 2e-3, "height {} vs {}", q[2], q0[2]);
}
