//! Running a scenario in simulation: the backend its file names, through the shared run loop
//! ([`crate::backend::run_loop`]), and its summary.

use crate::backend::{RunError, run_loop};
use crate::capture::{CaptureReport, CaptureRequest};
use crate::lipm::{LipmBackend, start_planner};
use crate::whole_body::CassieBackend;
use cassie_scenario::report;
pub use cassie_scenario::report::{Outputs, write_outputs};
use cassie_scenario::summary::{self, RunResult, Summary};
use cassie_scenario::{Backend as BackendKind, Scenario};
use std::path::Path;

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
    let (result, summary, _) =
        simulate_with_capture(sc, snapshot, &CaptureRequest::default(), progress)?;
    Ok((result, summary))
}

/// [`simulate_with_snapshot`], and the video and snapshot strip `capture` asks for (backend
/// `mujoco` only: asking for either on another backend is an error before the run). What
/// became of them is the [`CaptureReport`]; the run is the same with or without them.
pub fn simulate_with_capture(
    sc: &Scenario,
    snapshot: Option<(f64, &Path)>,
    capture: &CaptureRequest,
    progress: impl FnMut(f64),
) -> Result<(RunResult, Summary, CaptureReport), RunError> {
    capture.check(sc)?;
    let (result, report) = match sc.backend {
        BackendKind::Lipm => {
            let mut planner = start_planner(sc)?;
            let mut b = LipmBackend::new(&mut planner);
            let result = run_loop(sc, &mut b, true, progress)?.finish(None);
            (result, CaptureReport::default())
        }
        BackendKind::Mujoco => {
            let mut b = CassieBackend::new(sc, snapshot, capture)?;
            let rec = run_loop(sc, &mut b, true, progress)?;
            let report = b.finish_capture();
            (rec.finish(b.robot_image.take()), report)
        }
    };
    let summary = summarize(sc, &result);
    Ok((result, summary, report))
}

/// The summary of a finished run of `sc`.
pub fn summarize(sc: &Scenario, result: &RunResult) -> Summary {
    let per_tick = report::solve_time_stats(&result.log);
    let mut s = summary::summarize(result, sc.duration_s, !sc.obstacles.is_empty(), per_tick);
    if sc.backend == BackendKind::Mujoco {
        s.state_source = sc.mujoco.state.name();
        s.robot_io = Some(sc.mujoco.robot_io.as_str());
    } else {
        // The reduced model's planner reads the plant's exact state.
        s.state_source = "ground_truth";
    }
    s
}
