//! Scenario files and what a run makes of them.
//!
//! A scenario (`specs/scenarios/**.toml`) says what to run: duration, backend, command,
//! obstacles, overrides, the simulated robot. [`scenario`] parses and validates it (located
//! errors) and derives the controller's configuration, command and obstacle tracks; [`log`],
//! [`summary`] and [`report`] hold what a run produced and write it (`log.csv`, `plant.csv`,
//! `timing.csv`, `summary.json`, plots). The same files come out of a simulation and of a
//! controller run against a robot over UDP. [`sweep`] names the variants of a robustness sweep;
//! [`table1`] holds the paper's Table I grid, its cells' scenarios and the table's files;
//! [`pushes`] the push table's grid, scenarios and files.

pub mod log;
pub mod pushes;
pub mod record;
pub mod report;
pub mod scenario;
pub mod stats;
pub mod summary;
pub mod sweep;
pub mod table1;

pub use scenario::{Backend, RobotIo, Scenario, ScenarioError};
