//! The Cassie controller core: everything that runs on the robot's computer and nothing else.
//!
//! One call per tick ([`Controller::tick`]): the decoded robot packet, the time, the obstacle
//! tracks and the command in; motor torques and a fixed-size [`Telemetry`] record out. Inside:
//! the estimator, the planner (standing and stepping MPCs with automatic mode switching, in its
//! own thread), the gait clock and touchdown logic, swing trajectories, the OSC reference and
//! the OSC, and the supervisor before the wire. [`LockstepEndpoint`] speaks Cassie's lockstep
//! protocol over bytes (the same code answers the in-process simulator, the UDP simulator and the
//! robot).
//!
//! No I/O, no files, no simulator, no plotting, no parsing: those live in `cassie-sim`,
//! `cassie-scenario` and the binaries. Clarabel only with the `clarabel` feature. After the first
//! tick the control tick allocates nothing and never waits for an MPC solve (except under a
//! lockstep schedule, whose time is virtual).

pub mod command;
pub mod controller;
pub mod endpoint;
pub mod estimator;
mod mpc_worker;
pub mod obstacles;
pub mod osc;
pub mod planner;
pub mod robot;
pub mod rt;
pub mod sensors;
pub mod speed_trim;
pub mod supervisor;
pub mod swing;
pub mod types;

pub use command::{Command, VelocitySchedule};
pub use controller::{
    Controller, ControllerConfig, ControllerError, MpcSchedule, MpcVelocity, StateSource, Sway,
    Telemetry, TickInput, TickOutput,
};
pub use endpoint::LockstepEndpoint;
pub use mpc_worker::PlannerGone;
pub use obstacles::{ObstacleTrack, Tracks};
pub use planner::{Gait, Planner, PlannerConfig, PlannerError, PlannerOutput, SolverChoice};
pub use sensors::Sensors;
pub use types::{Mode, Side};
