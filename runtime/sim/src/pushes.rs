//! The push table run: every push of a grid ([`cassie_scenario::pushes`]) simulated on its own,
//! in parallel on a pool of `jobs` threads ([`crate::parallel`]).

use crate::RunError;
use crate::parallel::ParallelError;
use cassie_scenario::Scenario;
use cassie_scenario::pushes::{PushCell, PushResult, push_scenario};
use std::path::{Path, PathBuf};

/// Why the table could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PushesError {
    /// A push the base scenario cannot take (e.g. the reduced model, or too short a run).
    #[error("{0}")]
    Cell(String),
    #[error("push {push}: {source}")]
    Run {
        push: String,
        #[source]
        source: RunError,
    },
    #[error("cannot start {jobs} worker threads: {message}")]
    Pool { jobs: usize, message: String },
}

/// The default base: standing on the estimate through Cassie's interface with stepping allowed
/// (`specs/scenarios/mujoco/push_step_lateral.toml`, whose own push is replaced).
pub fn scenario_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../specs/scenarios/mujoco/push_step_lateral.toml")
}

/// Runs every push of `cells` from `base` on `jobs` threads, results in the order of `cells`;
/// `on_done(result, done, total)` as each finishes. Every push's scenario is built before any
/// runs, so a bad one fails fast.
pub fn run_pushes(
    base: &Scenario,
    cells: &[PushCell],
    jobs: usize,
    on_done: impl Fn(&PushResult, usize, usize) + Sync,
) -> Result<Vec<PushResult>, PushesError> {
    let scenarios: Vec<Scenario> = cells
        .iter()
        .map(|&c| push_scenario(base, c))
        .collect::<Result<_, _>>()
        .map_err(PushesError::Cell)?;
    crate::parallel::run_all(
        &scenarios,
        jobs,
        "pushes",
        |i, summary, events, wall_s| PushResult::new(cells[i], summary, events, wall_s),
        on_done,
    )
    .map_err(|e| match e {
        ParallelError::Run { index, source } => PushesError::Run {
            push: cells[index].id(),
            source,
        },
        ParallelError::Pool { jobs, message } => PushesError::Pool { jobs, message },
    })
}
