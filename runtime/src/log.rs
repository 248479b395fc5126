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
