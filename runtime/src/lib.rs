//! Cassie avoidance runtime: planner (stand/step MPCs with automatic switching), backends,
//! per-tick logs, summaries and plots. The CLI `cassie-avoid` is a thin layer over [`run`].

pub mod estimator;
pub mod lipm;
pub mod log;
pub mod mujoco_sim;
pub mod obstacles;
pub mod osc;
pub mod planner;
pub mod report;
pub mod scenario;
pub mod summary;
pub mod sweep;
pub mod swing;
pub mod whole_body;

use scenario::{Backend, Scenario};
use std::path::{Path, PathBuf};
use summary::{RunResult, Summary};

#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum RunError {
    #[error(transparent)]
    #[diagnostic(transparent)]
    Scenario(#[from] cassie_support::diag::LocatedErrors),
    #[error(transparent)]
    #[diagnostic(transparent)]
    Planner(#[from] planner::PlannerError),
    #[error(transparent)]
    WholeBody(#[from] whole_body::WholeBodyError),
    #[error(transparent)]
    Report(#[from] report::ReportError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Runs a scenario (no files written).
pub fn simulate(
    sc: &Scenario,
    progress: impl FnMut(f64),
) -> Result<(RunResult, Summary), RunError> {
    simulate_with_snapshot(sc, None, progress)
}

/// [`simulate`], and for backend `mujoco` an image of the robot at `snapshot.0` seconds into the
/// PNG `snapshot.1` (the outcome is in `RunResult::robot_image`; no renderer is not an error).
pub fn simulate_with_snapshot(
    sc: &Scenario,
    snapshot: Option<(f64, &Path)>,
    progress: impl FnMut(f64),
) -> Result<(RunResult, Summary), RunError> {
    let result = match sc.backend {
        Backend::Lipm => lipm::run(sc, progress)?,
        Backend::Mujoco => whole_body::run(sc, snapshot, progress)?,
    };
    let per_tick = report::solve_time_stats(&result.log);
    let summary = summary::summarize(&result, sc.duration_s, !sc.obstacles.is_empty(), per_tick);
    Ok((result, summary))
}

/// What a run wrote.
#[derive(Debug, Clone)]
pub struct Outputs {
    pub log_csv: PathBuf,
    pub summary_json: PathBuf,
    pub plots: Vec<PathBuf>,
}

/// Writes `log.csv`, `summary.json` and the plots into `out`.
pub fn write_outputs(
    out: &Path,
    result: &RunResult,
    summary: &Summary,
    plots: bool,
) -> Result<Outputs, RunError> {
    std::fs::create_dir_all(out).map_err(|source| RunError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let log_csv = out.join("log.csv");
    report::write_csv(&result.log, &log_csv)?;
    let summary_json = out.join("summary.json");
    let text = serde_json::to_string_pretty(summary).map_err(|e| RunError::Io {
        path: summary_json.clone(),
        source: std::io::Error::other(e),
    })?;
    std::fs::write(&summary_json, text + "\n").map_err(|source| RunError::Io {
        path: summary_json.clone(),
        source,
    })?;
    let plots = if plots {
        report::write_plots(&result.log, out)?
    } else {
        Vec::new()
    };
    Ok(Outputs {
        log_csv,
        summary_json,
        plots,
    })
}
