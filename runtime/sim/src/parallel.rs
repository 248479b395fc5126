//! Independent runs on a pool of threads: a grid of scenarios (Table I's cells, a push table)
//! simulated in parallel. Each run has its own plant, controller and MPC thread, and nothing is
//! shared, so the results do not depend on the number of jobs or on the order runs finish in.

use crate::RunError;
use cassie_scenario::Scenario;
use cassie_scenario::summary::{Event, Summary};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Why a grid could not be run.
#[derive(Debug, thiserror::Error)]
pub enum ParallelError {
    /// Run `index` (in the caller's order) failed to run (not: ended in a fall).
    #[error("{source}")]
    Run {
        index: usize,
        #[source]
        source: RunError,
    },
    #[error("cannot start {jobs} worker threads: {message}")]
    Pool { jobs: usize, message: String },
}

/// Stack of each worker thread: as much as a main thread gets.
const WORKER_STACK: usize = 8 << 20;

/// Simulates every scenario of `runs` on `jobs` threads (named `<name>-<i>`). `finish(index,
/// summary, events, wall_s)` turns each run into its result, and `on_done(result, done, total)`
/// is called as each finishes (from the worker that ran it). Results are in the order of `runs`.
pub fn run_all<R: Send>(
    runs: &[Scenario],
    jobs: usize,
    name: &'static str,
    finish: impl Fn(usize, Summary, &[Event], f64) -> R + Sync,
    on_done: impl Fn(&R, usize, usize) + Sync,
) -> Result<Vec<R>, ParallelError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .stack_size(WORKER_STACK)
        .thread_name(move |i| format!("{name}-{i}"))
        .build()
        .map_err(|e| ParallelError::Pool {
            jobs,
            message: e.to_string(),
        })?;
    let done = AtomicUsize::new(0);
    let total = runs.len();
    pool.install(|| {
        runs.par_iter()
            .enumerate()
            // One run per task: runs take seconds each, and their costs differ (falls end early).
            .with_max_len(1)
            .map(|(index, sc)| {
                let start = Instant::now();
                let (result, summary) = crate::simulate(sc, |_| {})
                    .map_err(|source| ParallelError::Run { index, source })?;
                let r = finish(
                    index,
                    summary,
                    &result.events,
                    start.elapsed().as_secs_f64(),
                );
                on_done(&r, done.fetch_add(1, Ordering::Relaxed) + 1, total);
                Ok(r)
            })
            .collect()
    })
}
