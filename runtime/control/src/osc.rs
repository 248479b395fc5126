//! The whole-body operational space controller (paper Sec. II-D): every 1 ms, the generated
//! dynamics at the estimated state, task accelerations from PD laws plus feed-forward, the
//! generated OSC QP filled in place and solved (the active-set solver over the generated KKT
//! tables with its interior-point fallback by default, Clarabel selectable).
//!
//! Tasks (weights and gains from `specs/osc/osc.toml`, see `cassie_generated::osc`): CoM x/y,
//! pelvis height, pelvis orientation, zero acceleration of stance contact points, and a weak
//! posture task. Contact forces are limited per point: a point in swing gets a force limit of
//! [`SWING_FORCE_N`] and no stance weight, a new stance point's limit ramps up over
//! `FORCE_RAMP_S`.
//!
//! Failure handling: a non-finite state or a failed solve never reaches the motors. The last
//! good torques are held for up to [`HOLD_TICKS`] ticks, then the output decays to zero torque
//! (the fall detector of the backend ends the run if balance is lost).

use crate::planner::SolverChoice;
use crate::robot::{ACTUATED_DOFS, NO_LOAD_SPEED_RAD_S, speed_torque_limit};
use cassie_generated::cassie::{NQ, NV, Tick};
use cassie_generated::osc::{self, OscCommand};
use cassie_support::{QpSolver, QpValues, SolveError, SolveStatus};

/// Outcome of the whole-body OSC QP on one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OscStatus {
    /// Solved to tolerance.
    Solved,
    /// Stopped early (iteration limit, reduced accuracy); the solution was used.
    Inaccurate,
    /// No usable solution; the controller fell back (held or decaying torques).
    Failed,
    /// Not solved this tick (before the first solve, or a reference replaced it).
    Skipped,
}

impl OscStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            OscStatus::Solved => "solved",
            OscStatus::Inaccurate => "inaccurate",
            OscStatus::Failed => "failed",
            OscStatus::Skipped => "skipped",
        }
    }
}
use nalgebra::{Matrix3, Rotation3};

/// Motors.
pub const NU: usize = osc::NU;
/// Force limit of a contact point in swing: small but positive, so the normal-force bounds keep
/// an interior (a zero-width box makes interior-point iterations degenerate).
pub const SWING_FORCE_N: f64 = 1.0;
/// Acceleration target of the rigid (spring) joints per unit of their velocity, 1/s: the QP
/// holds them rigid but asks their measured oscillation to decay at this rate.
pub const SPRING_DAMPING: f64 = 50.0;
/// Viscous damping across each shin spring, N m s/rad: the knee actuator in series with the
/// spring adds this times the spring's rate to the QP's torque. The knee rotor (armature 0.093
/// kg m^2) rings against the 1500 N m/rad spring at about 20 Hz, a mode the QP's rigid-spring
/// model cannot see. Through Cassie's interface the 3 ms torque delay and the speed-dependent
/// torque limit let it grow until the rotor passes its no-load speed, where the drive gives no
/// torque, and the stance knee folds. This damper (damping ratio about 0.16 on that mode) is
/// outside the QP on purpose: inside, the QP would cancel it. Only with Cassie's drives
/// ([`OscController::set_cassie_drives`]); ideal actuators keep the QP's torque. Measured on
/// the estimate through Cassie's interface, 10 stepping scenarios x 7 pelvis heights: 39 -> 54
/// of 70 end as they should (README, "Whole-body control").
pub const SPRING_MODE_DAMPING: f64 = 4.0;
/// Per rigid (shin spring) joint, the actuator in series with it: the one whose joint directly
/// precedes the spring in the leg's chain (the knee; the tests check the name). A spring with
/// no such actuator fails the build.
const SPRING_ACTUATORS: [usize; osc::NR] = {
    let mut out = [0; osc::NR];
    let mut k = 0;
    while k < osc::NR {
        let mut u = 0;
        while ACTUATED_DOFS[u] + 1 != osc::RIGID_DOFS[k] {
            u += 1; // Out of bounds (a compile error) if no actuator precedes the spring.
        }
        out[k] = u;
        k += 1;
    }
    out
};
/// Ticks a failed solve may reuse the last good torques before they decay.
pub const HOLD_TICKS: u32 = 20;

/// What the controller tracks this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OscReference {
    /// CoM x, y (world) with velocity and feed-forward acceleration.
    pub com: [f64; 2],
    pub com_vel: [f64; 2],
    pub com_acc: [f64; 2],
    /// Pelvis origin height (world z) and its rate.
    pub pelvis_height: f64,
    pub pelvis_height_vel: f64,
    /// Desired pelvis heading (yaw about world z); roll and pitch are held at zero.
    pub yaw: f64,
    /// Which feet carry load: [left, right].
    pub stance: [bool; 2],
    /// Target acceleration of each contact point (3 per point, world), used for points of a
    /// foot in swing (stance points are held at zero acceleration).
    pub contact_acc: [f64; 3 * osc::NP],
    /// CoM x/y task weights (the spec's unless overridden, e.g. lowered in single support).
    pub com_weight: [f64; 2],
}

impl OscReference {
    /// Both feet in stance (contacts at zero acceleration), the spec's CoM weights, heading 0.
    pub fn double_support(
        com: [f64; 2],
        com_vel: [f64; 2],
        com_acc: [f64; 2],
        pelvis_height: f64,
        pelvis_height_vel: f64,
    ) -> Self {
        OscReference {
            com,
            com_vel,
            com_acc,
            pelvis_height,
            pelvis_height_vel,
            yaw: 0.0,
            stance: [true, true],
            contact_acc: [0.0; 3 * osc::NP],
            com_weight: [osc::COM_WEIGHT[0], osc::COM_WEIGHT[1]],
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct OscOutput {
    /// Output-side joint torques, actuator order.
    pub tau: [f64; NU],
    /// Commanded contact forces, 3 per contact point (world).
    pub forces: [f64; 3 * osc::NP],
    pub status: OscStatus,
    /// Wall time of the whole OSC step: dynamics evaluation, task PD laws, QP fill and solve.
    pub solve_us: f64,
    pub iterations: u32,
    /// CoM of the state the controller used (world), for logs.
    pub com: [f64; 3],
}

#[derive(Debug, thiserror::Error)]
pub enum OscError {
    #[error("setting up the OSC QP solver: {0}")]
    Setup(#[from] SolveError),
}

pub struct OscController {
    solver: Box<dyn QpSolver + Send>,
    values: QpValues,
    tick: Tick,
    /// The state `tick` was last evaluated at: a repeated evaluation at the same state (the
    /// backend reads the CoM and contact points before the OSC runs) is skipped.
    tick_at: Option<([f64; NQ], [f64; NV])>,
    cmd: OscCommand,
    posture: [f64; osc::NJ],
    /// Time each foot last became stance (for the force ramp); None while in swing.
    loaded_since: [Option<f64>; 2],

    last_tau: [f64; NU],
    last_forces: [f64; 3 * osc::NP],
    /// Cassie's drives (the default): bound the torques by the motors' speed-dependent limit
    /// and damp the knee-spring mode; else the constant limits and no damper (ideal actuators).
    cassie_drives: bool,
    failures: u32,
    pub total_failures: u64,
}

/// Contact points per foot (toe, heel), in `CONTACT_POINTS` order: left points first.
const POINTS_PER_FOOT: usize = osc::NP / 2;

impl OscController {
    /// `posture` is the hinge configuration the posture task pulls toward (the start pose).
    /// No time budget per solve (see [`Self::with_budget`]).
    pub fn new(solver: SolverChoice, q0: &[f64; NQ]) -> Result<Self, OscError> {
        Self::with_budget(solver, q0, f64::INFINITY)
    }

    /// [`Self::new`] with a wall-time budget per solve, seconds: a solve that runs out of it
    /// fails, and the tick's safe result is that of any failed solve (the last good torques for
    /// [`HOLD_TICKS`] ticks, then decaying).
    pub fn with_budget(
        solver: SolverChoice,
        q0: &[f64; NQ],
        budget_s: f64,
    ) -> Result<Self, OscError> {
        let mut tick = Tick::new();
        tick.evaluate(q0, &[0.0; NV]);
        let cmd = OscCommand::defaults();
        let mut values = QpValues::zeros(&osc::QP);
        osc::fill(&tick, &cmd, &mut values);
        let solver = solver.build(&osc::QP, Some(&osc::solver::KKT), &values, budget_s)?;
        let mut posture = [0.0; osc::NJ];
        posture.copy_from_slice(&q0[7..]);
        Ok(OscController {
            solver,
            values,
            tick,
            tick_at: None,
            cmd,
            posture,
            loaded_since: [Some(f64::NEG_INFINITY); 2],

            last_tau: [0.0; NU],
            last_forces: [0.0; 3 * osc::NP],
            cassie_drives: true,
            failures: 0,
            total_failures: 0,
        })
    }

    /// Whether the robot has Cassie's drives (the default: the torque bounds follow the motors'
    /// speed and the knees damp the spring mode) or ideal actuators (constant bounds, no
    /// damper).
    pub fn set_cassie_drives(&mut self, on: bool) {
        self.cassie_drives = on;
        if !on {
            self.cmd.torque_limit = osc::TORQUE_LIMIT;
        }
    }

    /// The hinge configuration the posture task pulls toward (`q[7..]` of the start pose).
    pub fn set_posture(&mut self, q0: &[f64; NQ]) {
        self.posture.copy_from_slice(&q0[7..]);
    }

    /// The QP values of the last tick (for recording and benchmarks).
    pub fn values(&self) -> &QpValues {
        &self.values
    }

    /// The generated dynamics at `(q, v)`, evaluated unless the last evaluation was at an equal
    /// state: callers that need kinematics of the controller's state share the OSC's
    /// evaluation instead of making their own (5 us each).
    pub fn dynamics(&mut self, q: &[f64; NQ], v: &[f64; NV]) -> &Tick {
        if self
            .tick_at
            .as_ref()
            .is_none_or(|(q0, v0)| q0 != q || v0 != v)
        {
            self.tick.evaluate(q, v);
            self.tick_at = Some((*q, *v));
        }
        &self.tick
    }

    /// One control tick at time `t_s` for state `(q, v)`. Never panics; see the module docs.
    pub fn tick(&mut self, t_s: f64, q: &[f64; NQ], v: &[f64; NV], r: &OscReference) -> OscOutput {
        let finite = q.iter().chain(v).all(|x| x.is_finite())
            && [r.com[0], r.com[1], r.pelvis_height, r.yaw]
                .iter()
                .all(|x| x.is_finite());
        let t0 = std::time::Instant::now();
        let result = if finite {
            self.solve(t_s, q, v, r)
        } else {
            None
        };
        let solve_us = t0.elapsed().as_secs_f64() * 1e6;
        let com = [self.tick.com[0], self.tick.com[1], self.tick.com[2]];
        match result {
            Some((iterations, solve_status)) => {
                self.failures = 0;
                let x = self.solver.x();
                self.last_tau
                    .copy_from_slice(&x[osc::IX_TAU..osc::IX_TAU + NU]);
                self.last_forces
                    .copy_from_slice(&x[osc::IX_F..osc::IX_F + 3 * osc::NP]);
                let mut tau = self.last_tau;
                if self.cassie_drives {
                    for (&u, &d) in SPRING_ACTUATORS.iter().zip(&osc::RIGID_DOFS) {
                        let limit = self.cmd.torque_limit[u];
                        tau[u] = (tau[u] + SPRING_MODE_DAMPING * v[d]).clamp(-limit, limit);
                    }
                }
                OscOutput {
                    tau,
                    forces: self.last_forces,
                    status: if solve_status == SolveStatus::Solved {
                        OscStatus::Solved
                    } else {
                        OscStatus::Inaccurate
                    },
                    solve_us,
                    iterations,
                    com,
                }
            }
            None => {
                self.failures = self.failures.saturating_add(1);
                self.total_failures += 1;
                if self.failures > HOLD_TICKS {
                    // Halve per tick: zero within ~50 ms, no step change.
                    self.last_tau.iter_mut().for_each(|t| *t *= 0.5);
                }
                let status = OscStatus::Failed;
                OscOutput {
                    tau: self.last_tau,
                    forces: self.last_forces,
                    status,
                    solve_us,
                    iterations: 0,
                    com,
                }
            }
        }
    }

    /// Fills and solves; `Some((iterations, status))` for a usable solve with finite torques.
    fn solve(
        &mut self,
        t_s: f64,
        q: &[f64; NQ],
        v: &[f64; NV],
        r: &OscReference,
    ) -> Option<(u32, SolveStatus)> {
        self.dynamics(q, v);
        let t = &self.tick;
        let dot = |row: &[f64]| row.iter().zip(v).map(|(a, b)| a * b).sum::<f64>();

        // CoM x, y: PD about the reference plus its feed-forward acceleration.
        for a in 0..2 {
            let vel = dot(&t.com_jac[a * NV..(a + 1) * NV]);
            self.cmd.com_acc[a] = r.com_acc[a]
                + osc::COM_KP[a] * (r.com[a] - t.com[a])
                + osc::COM_KD[a] * (r.com_vel[a] - vel);
        }
        self.cmd.com_acc[2] = 0.0;
        self.cmd.com_weight[..2].copy_from_slice(&r.com_weight);
        let zdot = dot(&t.pelvis_jac[2 * NV..3 * NV]);
        self.cmd.height_acc = osc::HEIGHT_KP * (r.pelvis_height - t.pelvis_pos[2])
            + osc::HEIGHT_KD * (r.pelvis_height_vel - zdot);

        // Orientation: rotation vector of R_des R' (world), damped toward zero rate.
        let rot = Matrix3::from_row_slice(&t.pelvis_rot);
        let des = Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), r.yaw);
        let err = (des * Rotation3::from_matrix_unchecked(rot).inverse()).scaled_axis();
        for a in 0..3 {
            let w = dot(&t.pelvis_jac[(3 + a) * NV..(4 + a) * NV]);
            self.cmd.orientation_acc[a] =
                osc::ORIENTATION_KP[a] * err[a] - osc::ORIENTATION_KD[a] * w;
        }
        // The motors give less torque as they speed up (the drives clip to it): bound the QP's
        // torques by what each motor can give at its present speed, so that the plan is one the
        // robot can execute.
        if self.cassie_drives {
            for (i, &d) in ACTUATED_DOFS.iter().enumerate() {
                self.cmd.torque_limit[i] =
                    speed_torque_limit(osc::TORQUE_LIMIT[i], v[d], NO_LOAD_SPEED_RAD_S[i]);
            }
        }
        for (k, &d) in osc::RIGID_DOFS.iter().enumerate() {
            self.cmd.rigid_acc[k] = -SPRING_DAMPING * v[d];
        }
        for j in 0..osc::NJ {
            self.cmd.posture_acc[j] =
                osc::POSTURE_KP * (self.posture[j] - q[7 + j]) - osc::POSTURE_KD * v[6 + j];
        }

        // Contacts: stance weight and ramped force limit per point.
        for foot in 0..2 {
            if r.stance[foot] {
                let since = *self.loaded_since[foot].get_or_insert(t_s);
                let ramp = if osc::FORCE_RAMP_S > 0.0 {
                    ((t_s - since) / osc::FORCE_RAMP_S).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                for k in 0..POINTS_PER_FOOT {
                    let p = foot * POINTS_PER_FOOT + k;
                    self.cmd.contact_weight[p] = osc::CONTACT_WEIGHT;
                    self.cmd.contact_acc[3 * p..3 * p + 3].fill(0.0);
                    self.cmd.max_normal_force[p] = SWING_FORCE_N.max(ramp * osc::MAX_NORMAL_FORCE);
                    // The floor rises with the ramp, staying below the ceiling.
                    self.cmd.min_normal_force[p] =
                        (ramp * osc::MIN_NORMAL_FORCE).min(0.5 * self.cmd.max_normal_force[p]);
                }
            } else {
                self.loaded_since[foot] = None;
                for k in 0..POINTS_PER_FOOT {
                    let p = foot * POINTS_PER_FOOT + k;
                    self.cmd.contact_weight[p] = osc::SWING_WEIGHT;
                    self.cmd.max_normal_force[p] = SWING_FORCE_N;
                    self.cmd.min_normal_force[p] = 0.0;
                    self.cmd.contact_acc[3 * p..3 * p + 3]
                        .copy_from_slice(&r.contact_acc[3 * p..3 * p + 3]);
                }
            }
        }

        osc::fill(&self.tick, &self.cmd, &mut self.values);
        if !self.values.all_finite() {
            return None;
        }
        let info = self.solver.solve(&self.values).ok()?;
        if !info.status.is_usable() {
            return None;
        }
        let x = self.solver.x();
        x[osc::IX_TAU..osc::IX_TAU + NU]
            .iter()
            .all(|t| t.is_finite())
            .then_some((info.iterations, info.status))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cassie_generated::cassie::TOTAL_MASS;

    fn reference(q: &[f64; NQ]) -> OscReference {
        let mut t = Tick::new();
        t.evaluate(q, &[0.0; NV]);
        OscReference::double_support(
            [t.com[0], t.com[1]],
            [0.0; 2],
            [0.0; 2],
            t.pelvis_pos[2],
            0.0,
        )
    }

    /// The shared evaluation is never stale: after other states it is re-evaluated, and it is
    /// exactly a fresh evaluation of the state asked for.
    #[test]
    fn dynamics_are_those_of_the_state_asked_for() {
        let q0 = cassie_generated::cassie::KEYFRAME_Q;
        let mut q1 = q0;
        q1[7] += 0.1;
        let v = [0.2; NV];
        let mut c = OscController::new(SolverChoice::Generated, &q0).unwrap();
        for q in [q0, q1, q1, q0] {
            let mut fresh = Tick::new();
            fresh.evaluate(&q, &v);
            assert_eq!(c.dynamics(&q, &v), &fresh);
        }
        c.tick(0.0, &q1, &v, &reference(&q1));
        let mut fresh = Tick::new();
        fresh.evaluate(&q1, &v);
        assert_eq!(c.dynamics(&q1, &v), &fresh);
    }

    /// A solve that runs out of its budget is a failed solve: with a zero budget every tick
    /// fails and gives the failed-solve torques (none good yet: zero); unbounded, it solves.
    #[test]
    fn a_solve_out_of_budget_gives_the_failed_solve_result() {
        let q = cassie_generated::cassie::KEYFRAME_Q;
        let mut c = OscController::with_budget(SolverChoice::Generated, &q, 0.0).unwrap();
        for k in 0..3 {
            let out = c.tick(k as f64 * 1e-3, &q, &[0.0; NV], &reference(&q));
            assert_eq!(out.status, OscStatus::Failed);
            assert_eq!(out.tau, [0.0; NU]);
        }
        let mut c = OscController::with_budget(SolverChoice::Generated, &q, 1.0).unwrap();
        let out = c.tick(0.0, &q, &[0.0; NV], &reference(&q));
        assert_eq!(out.status, OscStatus::Solved);
    }

    #[test]
    fn at_rest_the_contact_forces_carry_the_weight() {
        let choices: &[SolverChoice] = if cfg!(feature = "clarabel") {
            &[SolverChoice::Generated, SolverChoice::Clarabel]
        } else {
            &[SolverChoice::Generated]
        };
        for &choice in choices {
            let q = cassie_generated::cassie::KEYFRAME_Q;
            let mut c = OscController::new(choice, &q).unwrap();
            let out = c.tick(0.0, &q, &[0.0; NV], &reference(&q));
            assert_eq!(out.status, OscStatus::Solved, "{choice:?}");
            let fz: f64 = (0..osc::NP).map(|k| out.forces[3 * k + 2]).sum();
            let w = TOTAL_MASS * 9.81;
            println!(
                "{choice:?}: sum fz {fz:.2} N (weight {w:.2}), tau {:?}",
                out.tau
            );
            // Holding still at zero velocity, vertical momentum balance makes the feet carry
            // the weight exactly (measured: to 1e-9); 5 % would catch a sign or a missing term.
            assert!(
                (fz - w).abs() < 0.05 * w,
                "{choice:?}: sum fz {fz} vs weight {w}"
            );
        }
    }

    /// Each spring's damping actuator is the knee in series with it: the actuator's joint is
    /// the one just before the spring in the chain, and its name says knee.
    #[test]
    fn the_spring_dampers_act_through_the_knees() {
        assert_eq!(SPRING_ACTUATORS, [3, 8]);
        for (&u, &d) in SPRING_ACTUATORS.iter().zip(&osc::RIGID_DOFS) {
            assert_eq!(ACTUATED_DOFS[u] + 1, d);
            let name = cassie_generated::cassie::JOINT_NAMES[ACTUATED_DOFS[u] - 6];
            assert!(name.ends_with("knee"), "{name}");
        }
    }

    /// The damper adds `SPRING_MODE_DAMPING` times the spring rate to the knee's QP torque and
    /// nothing to any other torque: its power on the rotor-against-spring mode (knee rate minus
    /// the spring's) is negative, so it only takes energy out; and it stays within the limit.
    #[test]
    fn the_spring_damper_opposes_the_spring_mode_within_the_limit() {
        let q = cassie_generated::cassie::KEYFRAME_Q;
        let mut c = OscController::new(SolverChoice::Generated, &q).unwrap();
        let rest = c.tick(0.0, &q, &[0.0; NV], &reference(&q));
        assert_eq!(rest.tau, c.last_tau);
        let mut c = OscController::new(SolverChoice::Generated, &q).unwrap();
        let mut v = [0.0; NV];
        // The left rotor moves one way and its spring the other (the 20 Hz mode).
        v[osc::RIGID_DOFS[0]] = 2.0;
        v[osc::RIGID_DOFS[0] - 1] = -2.0;
        let out = c.tick(0.0, &q, &v, &reference(&q));
        assert_eq!(out.status, OscStatus::Solved);
        for (u, (&with, &qp)) in out.tau.iter().zip(&c.last_tau).enumerate() {
            let added = with - qp;
            if u == SPRING_ACTUATORS[0] {
                // Exact up to rounding of one addition.
                assert!((added - SPRING_MODE_DAMPING * 2.0).abs() < 1e-9, "{added}");
                assert!(added * v[osc::RIGID_DOFS[0] - 1] < 0.0);
            } else {
                assert_eq!(added, 0.0, "actuator {u}");
            }
        }
        // A spring rate whose damping torque alone (4 x 60 = 240 N m) exceeds the knee's
        // 195 N m limit saturates at the limit, not beyond (the QP still solves there).
        v[osc::RIGID_DOFS[0]] = 60.0;
        let out = c.tick(0.001, &q, &v, &reference(&q));
        let u = SPRING_ACTUATORS[0];
        assert_ne!(out.status, OscStatus::Failed);
        assert_eq!(out.tau[u], osc::TORQUE_LIMIT[u]);
        // Ideal actuators: no damper, the QP's torque as it is.
        let mut c = OscController::new(SolverChoice::Generated, &q).unwrap();
        c.set_cassie_drives(false);
        v[osc::RIGID_DOFS[0]] = 2.0;
        let out = c.tick(0.0, &q, &v, &reference(&q));
        assert_eq!(out.status, OscStatus::Solved);
        assert_eq!(out.tau, c.last_tau);
    }
}
