//! What the operator asks of the robot, in a fixed-size form the 1 kHz tick can copy without
//! allocating (and hand to the MPC thread).

/// Most entries a velocity schedule may have.
pub const MAX_SCHEDULE: usize = 64;

/// A piecewise-constant CoM velocity command: `initial` until the first entry's time, then each
/// entry's velocity from its time on (world frame, m/s; times in controller seconds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocitySchedule {
    initial: [f64; 2],
    len: usize,
    entries: [(f64, [f64; 2]); MAX_SCHEDULE],
}

/// Why a schedule was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    #[error("a velocity schedule holds at most {MAX_SCHEDULE} entries, got {0}")]
    TooLong(usize),
    #[error("schedule entry {0}: times must be finite and strictly increasing")]
    Times(usize),
    #[error("schedule entry {0}: velocity must be finite")]
    Velocity(usize),
}

impl VelocitySchedule {
    /// One velocity for all time.
    pub fn constant(velocity: [f64; 2]) -> Self {
        VelocitySchedule {
            initial: velocity,
            len: 0,
            entries: [(0.0, [0.0; 2]); MAX_SCHEDULE],
        }
    }

    pub fn new(initial: [f64; 2], entries: &[(f64, [f64; 2])]) -> Result<Self, ScheduleError> {
        if entries.len() > MAX_SCHEDULE {
            return Err(ScheduleError::TooLong(entries.len()));
        }
        let mut s = Self::constant(initial);
        let mut last = f64::NEG_INFINITY;
        for (i, &(t, v)) in entries.iter().enumerate() {
            if !(t.is_finite() && t > last) {
                return Err(ScheduleError::Times(i));
            }
            if !v.iter().all(|x| x.is_finite()) {
                return Err(ScheduleError::Velocity(i));
            }
            last = t;
            s.entries[i] = (t, v);
        }
        s.len = entries.len();
        Ok(s)
    }

    /// The same schedule with `dv` added to every velocity (same times).
    pub fn shifted(&self, dv: [f64; 2]) -> Self {
        let add = |v: [f64; 2]| [v[0] + dv[0], v[1] + dv[1]];
        let mut s = *self;
        s.initial = add(s.initial);
        for e in &mut s.entries[..s.len] {
            e.1 = add(e.1);
        }
        s
    }

    /// The velocity in force at `t_s`.
    pub fn velocity_at(&self, t_s: f64) -> [f64; 2] {
        self.entries[..self.len]
            .iter()
            .rev()
            .find(|(t, _)| *t <= t_s)
            .map_or(self.initial, |(_, v)| *v)
    }
}

/// The command in force, with its preview (a scripted schedule the MPC looks ahead into).
/// Fixed size on purpose (copied to the MPC thread with each request, never allocated), so the
/// variants differ in size.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Stand still: where the robot started and, after stepping (to avoid an obstacle, or after
    /// a push), where it stands again.
    Hold,
    /// Walk with a CoM velocity.
    Velocity(VelocitySchedule),
    /// Go to a world position (x, y) and stay there.
    Target([f64; 2]),
}

impl Command {
    /// Commanded velocity at `t_s` (zero for hold and target).
    pub fn velocity_at(&self, t_s: f64) -> [f64; 2] {
        match self {
            Command::Velocity(s) => s.velocity_at(t_s),
            _ => [0.0, 0.0],
        }
    }

    /// A velocity command with `dv` added throughout; the others as they are.
    pub fn shifted(&self, dv: [f64; 2]) -> Command {
        match self {
            Command::Velocity(s) => Command::Velocity(s.shifted(dv)),
            other => *other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_steps_at_entry_times_and_refuses_bad_ones() {
        let s = VelocitySchedule::new([0.1, 0.0], &[(1.0, [0.5, 0.0]), (2.0, [1.0, 0.2])]).unwrap();
        assert_eq!(s.velocity_at(0.5), [0.1, 0.0]);
        assert_eq!(s.velocity_at(1.0), [0.5, 0.0]);
        assert_eq!(s.velocity_at(7.0), [1.0, 0.2]);
        assert_eq!(
            VelocitySchedule::new([0.0; 2], &[(1.0, [0.0; 2]), (1.0, [0.0; 2])]),
            Err(ScheduleError::Times(1))
        );
        let long = vec![(0.0, [0.0; 2]); MAX_SCHEDULE + 1];
        assert!(VelocitySchedule::new([0.0; 2], &long).is_err());
        assert_eq!(Command::Hold.velocity_at(3.0), [0.0, 0.0]);
    }

    #[test]
    fn a_shifted_schedule_adds_to_every_velocity_and_keeps_the_times() {
        let s = VelocitySchedule::new([0.1, 0.0], &[(1.0, [0.5, 0.0]), (2.0, [1.0, 0.2])]).unwrap();
        let c = Command::Velocity(s).shifted([-0.1, 0.05]);
        for (t, v) in [(0.5, [0.0, 0.05]), (1.5, [0.4, 0.05]), (2.5, [0.9, 0.25])] {
            let got = c.velocity_at(t);
            assert!(
                (got[0] - v[0]).abs() < 1e-12 && (got[1] - v[1]).abs() < 1e-12,
                "{got:?}"
            );
        }
        assert_eq!(Command::Hold.shifted([1.0, 1.0]), Command::Hold);
    }
}
