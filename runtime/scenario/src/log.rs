//! One record per control tick, plus the run-level facts plots need.
//!
//! A run produces the controller's records (what it knew and did; the same whether it ran in
//! process or over UDP) and, where a simulated plant exists, the plant's true state at the same
//! instant. [`TickRecord`] joins both for summaries and plots; `report` writes them as separate
//! files (`log.csv` controller, `plant.csv` truth, `timing.csv` wall-clock costs), so the
//! controller's log of a run is reproducible byte for byte.

pub use cassie_control::osc::OscStatus;
pub use cassie_control::{Mode, Side};

/// Per-tick record (1 kHz). Positions are world-frame metres, velocities m/s.
#[derive(Debug, Clone)]
pub struct TickRecord {
    pub t_s: f64,
    pub mode: Mode,
    /// The CoM the run is judged on: the plant's true CoM where the run has a plant
    /// ([`RunLog::has_plant`]), else the controller's.
    pub com_in_world: [f64; 2],
    pub com_vel_in_world: [f64; 2],
    /// The CoM of the state the controller used (its estimate, or the diagnosis' truth).
    pub com_ctrl: [f64; 2],
    pub com_vel_ctrl: [f64; 2],
    /// Centre of pressure the controller applies this tick.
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
    /// Min over present obstacles of |CoM - centre| - radius, metres (+inf with none), on
    /// [`Self::com_in_world`].
    pub clearance_m: f64,
    /// Set on ticks where an MPC plan arrived (or, on the reduced model, was solved).
    pub mpc: Option<MpcRecord>,
    /// Whole-body quantities (MuJoCo backend); `None` for the reduced-model backend.
    pub whole_body: Option<WholeBodyRecord>,
}

/// The MPC solves behind a plan adopted on a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcRecord {
    pub solves: u8,
    pub failures: u8,
    pub fallbacks: u8,
    /// Wall time of the solves, microseconds (timing: not in the deterministic log).
    pub time_us: f64,
    /// Lockstep schedule: the plan was not ready at its tick and the tick waited.
    pub late: bool,
}

/// Per-tick whole-body record (MuJoCo backend). World frame, SI units; angles in radians.
/// Fields marked "true" are the plant's (NaN without a plant).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WholeBodyRecord {
    /// Motor torques sent this tick (output side, N m), motor order: left hip-roll, hip-yaw,
    /// hip-pitch, knee, foot, then right.
    pub torques: [f64; 10],
    /// True ground reaction force on each foot (left, right), N.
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
    /// The speed trim's offset to the walking command the MPCs got, m/s (x, y).
    pub speed_trim: [f64; 2],
    /// Wall time of the OSC this tick (dynamics, PD laws, QP fill and solve), microseconds.
    pub osc_solve_us: f64,
    /// Wall time of the state estimator's update this tick, microseconds.
    pub estimator_us: f64,
    /// Wall time of the whole control tick, microseconds.
    pub tick_us: f64,
    pub osc_status: OscStatus,
    /// The supervisor's mode after the tick (`None`: not a controller record).
    pub safety_mode: Option<cassie_control::supervisor::SafetyMode>,
}

/// A foot touchdown (or the initial foot placement at t = 0).
#[derive(Debug, Clone)]
pub struct Foothold {
    pub t_s: f64,
    pub side: Side,
    pub pos_in_world: [f64; 2],
}

/// Static description of one obstacle, for plots.
#[derive(Debug, Clone)]
pub struct ObstacleInfo {
    pub radius_m: f64,
    pub danger_radius_m: f64,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct RunLog {
    pub scenario: String,
    pub theta_ub: f64,
    pub theta_lb: f64,
    /// Whether the records carry a simulated plant's true state (in-process runs and the
    /// simulator server); false for a controller that only saw a robot's packets.
    pub has_plant: bool,
    pub records: Vec<TickRecord>,
    pub footholds: Vec<Foothold>,
    pub obstacles: Vec<ObstacleInfo>,
}

impl RunLog {
    /// A log with no records (the paper's thresholds), for tests of what reads logs.
    #[cfg(test)]
    pub(crate) fn empty() -> RunLog {
        RunLog {
            scenario: String::new(),
            theta_ub: 0.04,
            theta_lb: 0.001,
            has_plant: true,
            records: vec![],
            footholds: vec![],
            obstacles: vec![],
        }
    }
}
