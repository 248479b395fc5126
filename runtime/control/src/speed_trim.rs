//! Integral trim of a walking command: the MPCs are asked for the command plus an offset that
//! removes the robot's steady speed error, measured stride by stride.
//!
//! The LIPM the MPCs plan with does not see everything that accelerates the robot. Through
//! Cassie's interface on the true state (MuJoCo, 4 pelvis heights), walking forward at 1.5 m/s
//! ran at 1.58-1.61 m/s, against 1.48-1.52 on the ideal interface: the 3 ms torque delay and
//! the knee-spring damper each add about 0.08 m/s, and removing both brought it back to
//! 1.50-1.52. The MPCs replan from the measured state every 5 ms, but with no integral action
//! such a bias stays. A robot has more of these than a simulator, so the trim measures the
//! error instead of modelling its causes.
//!
//! A stride is two steps, touchdown to touchdown, so that the lateral sway of the gait cancels.
//! Its mean speed is the controller's CoM displacement over its duration, against the mean of
//! the command over the same ticks. Each stride removes [`TRIM_GAIN`] of its error from the
//! offset, which is bounded by [`TRIM_MAX_MPS`]. Two kinds of stride do not count: one that
//! passed within [`TRIM_FREEZE_CLEARANCE_M`] of an obstacle (avoiding it slows the robot on
//! purpose), and one over which the command changed (the LIPM lags a ramp by design; counting
//! the lag wound the offset up during walk_forward's ramp, and the robot then ran fast). The
//! trim resets whenever the robot is not stepping under a velocity command.

/// Fraction of a stride's mean speed error removed from the offset per stride.
pub const TRIM_GAIN: f64 = 0.5;
/// Largest offset per axis, m/s.
pub const TRIM_MAX_MPS: f64 = 0.2;
/// A stride that came this close to an obstacle's surface (m) leaves the offset as it is.
pub const TRIM_FREEZE_CLEARANCE_M: f64 = 1.5;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Stride {
    t0: f64,
    com0: [f64; 2],
    /// Integral of the command over the stride so far (m).
    cmd_integral: [f64; 2],
    /// Touchdowns since the stride began.
    steps: u32,
    /// The command at the stride's first tick.
    cmd0: Option<[f64; 2]>,
    /// An obstacle came within the freeze clearance, or the command changed.
    frozen: bool,
}

/// The offset and the stride being measured. Fixed size, no allocation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpeedTrim {
    offset: [f64; 2],
    stride: Option<Stride>,
}

impl SpeedTrim {
    /// The offset to add to the command, m/s per axis (world).
    pub fn offset(&self) -> [f64; 2] {
        self.offset
    }

    /// Not stepping under a velocity command: no offset, no stride.
    pub fn reset(&mut self) {
        *self = SpeedTrim::default();
    }

    /// One tick of `dt` s while stepping under the command `cmd`; `clearance` to the nearest
    /// obstacle's surface (m, infinite with none).
    pub fn tick(&mut self, dt: f64, cmd: [f64; 2], clearance: f64) {
        if let Some(s) = &mut self.stride {
            for (i, c) in s.cmd_integral.iter_mut().enumerate() {
                *c += cmd[i] * dt;
            }
            let cmd0 = *s.cmd0.get_or_insert(cmd);
            s.frozen |= clearance < TRIM_FREEZE_CLEARANCE_M || cmd != cmd0;
        }
    }

    /// A touchdown at `t_s` with the controller's CoM at `com`: closes a stride every second
    /// touchdown and starts the next.
    pub fn touchdown(&mut self, t_s: f64, com: [f64; 2]) {
        let start = Stride {
            t0: t_s,
            com0: com,
            cmd_integral: [0.0; 2],
            steps: 0,
            cmd0: None,
            frozen: false,
        };
        let Some(mut s) = self.stride else {
            self.stride = Some(start);
            return;
        };
        s.steps += 1;
        if s.steps < 2 {
            self.stride = Some(s);
            return;
        }
        let dt = t_s - s.t0;
        let finite = com.iter().all(|x| x.is_finite());
        if !s.frozen && dt > 1e-3 && finite {
            for (a, o) in self.offset.iter_mut().enumerate() {
                let error = (com[a] - s.com0[a] - s.cmd_integral[a]) / dt;
                *o = (*o - TRIM_GAIN * error).clamp(-TRIM_MAX_MPS, TRIM_MAX_MPS);
            }
        }
        self.stride = Some(start);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `strides` strides of a robot that walks `bias` faster than it is asked (0.4 s
    /// steps, 1 ms ticks, command `cmd`), the command trimmed each stride.
    fn walk(trim: &mut SpeedTrim, cmd: [f64; 2], bias: [f64; 2], strides: usize, clearance: f64) {
        let mut com = [0.0; 2];
        let mut t = 0.0;
        trim.touchdown(t, com);
        for _ in 0..2 * strides {
            for _ in 0..400 {
                let asked = [cmd[0] + trim.offset()[0], cmd[1] + trim.offset()[1]];
                trim.tick(1e-3, cmd, clearance);
                t += 1e-3;
                for a in 0..2 {
                    com[a] += (asked[a] + bias[a]) * 1e-3;
                }
            }
            trim.touchdown(t, com);
        }
    }

    #[test]
    fn the_offset_cancels_a_steady_bias_within_a_few_strides() {
        let mut trim = SpeedTrim::default();
        walk(&mut trim, [1.5, 0.0], [0.1, -0.05], 8, f64::INFINITY);
        let o = trim.offset();
        assert!(
            (o[0] + 0.1).abs() < 1e-3 && (o[1] - 0.05).abs() < 1e-3,
            "{o:?}"
        );
    }

    #[test]
    fn the_offset_is_bounded_and_frozen_near_an_obstacle() {
        let mut trim = SpeedTrim::default();
        walk(&mut trim, [1.0, 0.0], [1.0, 0.0], 10, f64::INFINITY);
        assert_eq!(trim.offset(), [-TRIM_MAX_MPS, 0.0]);
        let mut near = SpeedTrim::default();
        walk(&mut near, [1.0, 0.0], [0.3, 0.0], 10, 1.0);
        assert_eq!(near.offset(), [0.0, 0.0]);
        trim.reset();
        assert_eq!(trim, SpeedTrim::default());
    }

    #[test]
    fn a_stride_over_a_command_change_does_not_count() {
        let mut trim = SpeedTrim::default();
        trim.touchdown(0.0, [0.0, 0.0]);
        trim.tick(0.4, [1.0, 0.0], f64::INFINITY);
        trim.tick(0.4, [1.1, 0.0], f64::INFINITY);
        trim.touchdown(0.4, [0.3, 0.0]);
        trim.touchdown(0.8, [0.6, 0.0]);
        assert_eq!(trim.offset(), [0.0, 0.0]);
    }

    #[test]
    fn a_non_finite_com_leaves_the_offset_alone() {
        let mut trim = SpeedTrim::default();
        trim.touchdown(0.0, [0.0, 0.0]);
        trim.tick(0.4, [1.0, 0.0], f64::INFINITY);
        trim.touchdown(0.4, [0.4, 0.0]);
        trim.touchdown(0.8, [f64::NAN, 0.0]);
        assert_eq!(trim.offset(), [0.0, 0.0]);
    }
}
