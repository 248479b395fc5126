//! One immutable record per control tick, plus the run-level facts plots need.
//!
//! The control loop produces `TickRecord`s; reports (CSV, summary, plots) are built from a
//! finished `RunLog` only, never from controller internals.

use serde::Serialize;

/// Locomotion mode of the planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    Stand,
    Step,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Stand => "stand",
            Mode::Step => "step",
        }
    }
}

/// Which foot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// Index of this foot in `[left, right]` arrays (feet, contact flags, contact points).
    pub fn index(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 1,
        }
    }

    pub fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

/// Per-tick record (1 kHz). Positions are world-frame metres, velocities m/s.
#[derive(Debug, Clone, Serialize)]
pub struct TickRecord {
    pub t_s: f64,
    pub mode: Mode,
    pub com_in_world: [f64; 2],
    pub com_vel_in_world: [f64; 2],
    /// Centre of pressure applied to the plant this tick.
    pub cop_in_world: [f64; 2],
    /// Commanded CoM velocity (zero for hold / target commands).
    pub cmd_vel: [f64; 2],
    pub left_foot_in_world: [f64; 2],
    pub right_foot_in_world: [f64; 2],
    /// `None` in double support (standing), else the stance foot.
    pub stance: Option<Side>,
    /// Standing-MPC rho_input of the current step (the mode-switch monitor), metres.
    pub rho_input_m: f64,
    /// Centre of each obstacle this tick (NaN when it has not appeared / has vanished).
    pub obstacles_in_world: Vec<[f64; 2]>,
    /// Min over present obstacles of |CoM - centre| - radius, metres (+inf with none).
    pub clearance_m: f64,
    /// Set on ticks where an MPC was solved: wall time of the solve(s) this tick, microseconds.
    pub solve_time_us: Option<f64>,
    /// Whole-body quantities (MuJoCo backend); `None` for the reduced-model backend.
    pub whole_body: Option<WholeBodyRecord>,
}

/// Outcome of the whole-body OSC QP on one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OscStatus {
    /// Solved to tolerance.
    Solved,
    /// Stopped early (iteration limit, reduced accuracy); the solution was used.
    Inaccurate,
    /// No usable solution; the controller fell back (e.g. previous torques or zero).
    Failed,
    /// Not solved this tick (e.g. before the first solve, or the run ended).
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

/// Per-tick whole-body record (MuJoCo backend). World frame, SI units; angles in radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WholeBodyRecord {
    /// Motor torques applied this tick (output side, N m), motor order: left hip-roll, hip-yaw,
    /// hip-pitch, knee, foot, then right.
    pub torques: [f64; 10],
    /// Measured ground reaction force on each foot (left, right), N.
    pub contact_forces: [[f64; 3]; 2],
    /// Contact forces commanded by the OSC, 3 per contact point (left toe, left heel, right
    /// toe, right heel), N.
    pub osc_contact_forces: [f64; 12],
    /// True pelvis pose `[x, y, z, roll, pitch, yaw]` (ZYX Euler angles).
    pub pelvis_true: [f64; 6],
    /// Estimated pelvis pose, same layout.
    pub pelvis_est: [f64; 6],
    /// True / estimated pelvis linear velocity, m/s.
    pub pelvis_vel_true: [f64; 3],
    pub pelvis_vel_est: [f64; 3],
    /// Pelvis position reference given to the OSC.
    pub pelvis_ref: [f64; 3],
    /// True whole-body centre of mass and its reference.
    pub com_true: [f64; 3],
    pub com_ref: [f64; 3],
    /// Wall time of the OSC this tick (dynamics, PD laws, QP fill and solve), microseconds.
    pub osc_solve_us: f64,
    pub osc_status: OscStatus,
}

/// A foot touchdown (or the initial foot placement at t = 0).
#[derive(Debug, Clone, Serialize)]
pub struct Foothold {
    pub t_s: f64,
    pub side: Side,
    pub pos_in_world: [f64; 2],
}

/// Static description of one obstacle, for plots.
#[derive(Debug, Clone, Serialize)]
pub struct ObstacleInfo {
    pub radius_m: f64,
    pub danger_radius_m: f64,
}

/// A finished run.
#[derive(Debug, Clone, Serialize)]
pub struct RunLog {
    pub scenario: String,
    pub theta_ub: f64,
    pub theta_lb: f64,
    pub records: Vec<TickRecord>,
    pub footholds: Vec<Foothold>,
    pub obstacles: Vec<ObstacleInfo>,
}
