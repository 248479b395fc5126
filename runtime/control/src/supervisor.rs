//! The last stage before the wire: every torque sent is finite and within both the motor's
//! limit (the model's `ctrlrange x gear`) and the drive's `torqueLimit` from the robot's packet.
//! (The robot's own safety layer clamps to `torqueLimit` too; the controller never relies on it.)

use crate::robot::{NU, TORQUE_LIMITS};
use cassie_abi::CassieOut;

/// What the supervisor did to one tick's torques (bit `i` = motor `i`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SupervisorReport {
    /// Torques that were NaN or infinite and were replaced by zero.
    pub nonfinite_mask: u16,
    /// Torques clamped to the limit.
    pub clamped_mask: u16,
}

/// Torque checks, with running counts.
#[derive(Debug, Clone, Default)]
pub struct Supervisor {
    pub nonfinite_total: u64,
    pub clamped_total: u64,
}

impl Supervisor {
    /// The torques to send for `tau` (output side, motor order) given the robot's last packet.
    pub fn check_torques(
        &mut self,
        tau: &[f64; NU],
        robot: &CassieOut,
    ) -> ([f64; NU], SupervisorReport) {
        let mut out = [0.0; NU];
        let mut report = SupervisorReport::default();
        for i in 0..NU {
            // A drive limit that is not a positive number allows no torque.
            let drive = robot
                .drive(i)
                .map_or(0.0, |d| d.torque_limit)
                .max(0.0)
                .min(TORQUE_LIMITS[i]);
            let limit = if drive.is_nan() { 0.0 } else { drive };
            let t = tau[i];
            if !t.is_finite() {
                report.nonfinite_mask |= 1 << i;
                continue;
            }
            let c = t.clamp(-limit, limit);
            if c != t {
                report.clamped_mask |= 1 << i;
            }
            out[i] = c;
        }
        self.nonfinite_total += u64::from(report.nonfinite_mask.count_ones());
        self.clamped_total += u64::from(report.clamped_mask.count_ones());
        (out, report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torques_are_finite_and_within_both_limits() {
        let mut robot = CassieOut::default();
        for leg in robot.legs_mut() {
            for d in leg.drives_mut() {
                d.torque_limit = 140.63;
            }
        }
        robot.right_leg.knee_drive.torque_limit = 50.0;
        robot.left_leg.foot_drive.torque_limit = f64::NAN;
        let mut s = Supervisor::default();
        let mut tau = [10.0; NU];
        tau[0] = 500.0; // above the motor's 112.5
        tau[1] = f64::NAN;
        tau[8] = -100.0; // above the right knee drive's 50
        tau[4] = 1.0; // its drive limit is NaN: no torque
        let (out, r) = s.check_torques(&tau, &robot);
        assert_eq!(out[0], 112.5);
        assert_eq!(out[1], 0.0);
        assert_eq!(out[8], -50.0);
        assert_eq!(out[4], 0.0);
        assert_eq!(out[2], 10.0);
        assert_eq!(r.nonfinite_mask, 1 << 1);
        assert_eq!(r.clamped_mask, (1 << 0) | (1 << 8) | (1 << 4));
        assert_eq!((s.nonfinite_total, s.clamped_total), (1, 3));
    }
}
