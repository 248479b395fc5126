//! The paper's Table I run: every cell of a grid ([`cassie_scenario::table1`]) simulated on its
//! own, in parallel on a pool of `jobs` threads ([`crate::parallel`]).

use crate::RunError;
use crate::parallel::ParallelError;
use cassie_scenario::table1::{Cell, CellResult, cell_scenario};
use cassie_scenario::{Backend, Scenario};
use std::path::{Path, PathBuf};

/// Why the table could not be made.
#[derive(Debug, thiserror::Error)]
pub enum Table1Error {
    /// A cell the base scenario cannot take (e.g. theta_ub below its theta_lb).
    #[error("{0}")]
    Cell(String),
    #[error("theta_ub {theta_ub}, W_avoid {w_avoid}: {source}")]
    Run {
        theta_ub: f64,
        w_avoid: f64,
        #[source]
        source: RunError,
    },
    #[error("cannot start {jobs} worker threads: {message}")]
    Pool { jobs: usize, message: String },
}

/// The paper's setup for a backend: `specs/scenarios/mode_switch.toml` (reduced model) or
/// `specs/scenarios/mujoco/mode_switch.toml` (full Cassie), in this repository.
pub fn scenario_path(backend: Backend) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../specs/scenarios");
    match backend {
        Backend::Lipm => root.join("mode_switch.toml"),
        Backend::Mujoco => root.join("mujoco/mode_switch.toml"),
    }
}

/// Runs every cell of `cells` from `base` on `jobs` threads and returns the results in the
/// order of `cells`. `on_done(result, done, total)` is called as each cell finishes (from the
/// worker that ran it). Every cell's scenario is built before any runs, so a bad cell fails
/// fast.
pub fn run_cells(
    base: &Scenario,
    cells: &[Cell],
    jobs: usize,
    on_done: impl Fn(&CellResult, usize, usize) + Sync,
) -> Result<Vec<CellResult>, Table1Error> {
    let scenarios: Vec<Scenario> = cells
        .iter()
        .map(|&c| cell_scenario(base, c))
        .collect::<Result<_, _>>()
        .map_err(Table1Error::Cell)?;
    crate::parallel::run_all(
        &scenarios,
        jobs,
        "table1",
        |i, summary, events, wall_s| CellResult::new(cells[i], summary, events, wall_s),
        on_done,
    )
    .map_err(|e| match e {
        ParallelError::Run { index, source } => Table1Error::Run {
            theta_ub: cells[index].theta_ub,
            w_avoid: cells[index].w_avoid,
            source,
        },
        ParallelError::Pool { jobs, message } => Table1Error::Pool { jobs, message },
    })
}
