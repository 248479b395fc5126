//! Reports built from a finished [`RunLog`]: a per-tick CSV, solve-time statistics and three PNG
//! plots in the style of the paper's figures (top-down path, Fig. 5B; `rho_input` monitor, Fig. 7D;
//! velocity tracking, Fig. 4C).
//!
//! Everything here reads the log only; nothing reaches into controller internals. Non-finite
//! samples (NaN obstacle centres, infinite clearance) are skipped, never plotted or ranked.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::log::*;

/// Why a report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot write {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("plotting {} failed: {message}", path.display())]
    Plot { path: PathBuf, message: String },
    #[error(
        "no usable plot font: {} not found (also tried {}); \
         run `cargo xtask setup` (installs fonts-dejavu-core)",
        path.display(),
        fallbacks.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    FontMissing {
        path: PathBuf,
        fallbacks: Vec<PathBuf>,
    },
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

// ------------------------------------------------------------------------------------------------
// CSV
// ------------------------------------------------------------------------------------------------

/// The three per-tick files of a run, in `dir`: `log.csv` (the controller: what it knew and
/// did), `plant.csv` (the simulated plant's true state, when the run has one) and `timing.csv`
/// (wall-clock costs). `log.csv` and `plant.csv` hold no wall-clock value, so a run repeated, or
/// run over UDP instead of in process, writes them byte for byte the same. Returns the paths.
pub fn write_logs(log: &RunLog, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let mut written = Vec::new();
    let mut write =
        |name: &str, f: &dyn Fn(&RunLog, &mut BufWriter<File>) -> std::io::Result<()>| {
            let path = dir.join(name);
            let file = File::create(&path).map_err(io_err(&path))?;
            let mut w = BufWriter::new(file);
            f(log, &mut w).map_err(io_err(&path))?;
            w.flush().map_err(io_err(&path))?;
            written.push(path);
            Ok::<(), ReportError>(())
        };
    write("log.csv", &|l, w| write_control_csv(l, w))?;
    if log.has_plant {
        write("plant.csv", &|l, w| write_plant_csv(l, w))?;
    }
    write("timing.csv", &|l, w| write_timing_csv(l, w))?;
    Ok(written)
}

/// `log.csv`: `t_s, mode, stance, rho_input_m, com_x, com_y, com_vx, com_vy` (the CoM of the
/// state the controller used), `cop_x, cop_y, cmd_vx, cmd_vy, left_x, left_y, right_x,
/// right_y, mpc_solves, mpc_failures, mpc_fallbacks` (empty on ticks without a plan), then
/// `obs{i}_x, obs{i}_y` per obstacle, then for the whole-body controller `tau_<motor>` (10),
/// `osc_f_<point>_<x|y|z>` (12), `pelvis_est_<x..yaw>`, `pelvis_est_v<x|y|z>`,
/// `pelvis_ref_<x|y|z>`, `com_ref_<x|y|z>`, `speed_trim_v<x|y>` (the offset the speed trim added
/// to the walking command the MPCs got), `osc_status`, `safety_mode`. Floats use Rust's shortest round-trip
/// formatting (NaN for an absent obstacle).
pub fn write_control_csv(log: &RunLog, w: &mut impl Write) -> std::io::Result<()> {
    let n_obs = obstacle_count(log);
    write!(
        w,
        "t_s,mode,stance,rho_input_m,com_x,com_y,com_vx,com_vy,cop_x,cop_y,cmd_vx,cmd_vy,\
         left_x,left_y,right_x,right_y,mpc_solves,mpc_failures,mpc_fallbacks"
    )?;
    for i in 0..n_obs {
        write!(w, ",obs{i}_x,obs{i}_y")?;
    }
    let whole_body = has_whole_body(log);
    if whole_body {
        let mut cols: Vec<String> = Vec::new();
        cols.extend(MOTOR_LABELS.iter().map(|m| format!("tau_{m}")));
        for p in CONTACT_POINT_LABELS {
            cols.extend(XYZ.iter().map(|a| format!("osc_f_{p}_{a}")));
        }
        cols.extend(POSE_LABELS.iter().map(|a| format!("pelvis_est_{a}")));
        cols.extend(XYZ.iter().map(|a| format!("pelvis_est_v{a}")));
        cols.extend(XYZ.iter().map(|a| format!("pelvis_ref_{a}")));
        cols.extend(XYZ.iter().map(|a| format!("com_ref_{a}")));
        cols.extend(["speed_trim_vx".into(), "speed_trim_vy".into()]);
        cols.push("osc_status".into());
        cols.push("safety_mode".into());
        write!(w, ",{}", cols.join(","))?;
    }
    writeln!(w)?;
    for r in &log.records {
        let stance = r.stance.map_or("double", Side::as_str);
        write!(
            w,
            "{},{},{stance},{},{},{},{},{},{},{},{},{},{},{},{},{},",
            r.t_s,
            r.mode.as_str(),
            r.rho_input_m,
            r.com_ctrl[0],
            r.com_ctrl[1],
            r.com_vel_ctrl[0],
            r.com_vel_ctrl[1],
            r.cop_in_world[0],
            r.cop_in_world[1],
            r.cmd_vel[0],
            r.cmd_vel[1],
            r.left_foot_in_world[0],
            r.left_foot_in_world[1],
            r.right_foot_in_world[0],
            r.right_foot_in_world[1],
        )?;
        match &r.mpc {
            Some(m) => write!(w, "{},{},{}", m.solves, m.failures, m.fallbacks)?,
            None => write!(w, ",,")?,
        }
        for i in 0..n_obs {
            // A record with fewer entries than the log has obstacles: absent, like NaN.
            let [x, y] = r
                .obstacles_in_world
                .get(i)
                .copied()
                .unwrap_or([f64::NAN; 2]);
            write!(w, ",{x},{y}")?;
        }
        if whole_body {
            match &r.whole_body {
                Some(wb) => {
                    for v in wb
                        .torques
                        .iter()
                        .chain(&wb.osc_contact_forces)
                        .chain(&wb.pelvis_est)
                        .chain(&wb.pelvis_vel_est)
                        .chain(&wb.pelvis_ref)
                        .chain(&wb.com_ref)
                        .chain(&wb.speed_trim)
                    {
                        write!(w, ",{v}")?;
                    }
                    write!(w, ",{}", wb.osc_status.as_str())?;
                    write!(w, ",{}", wb.safety_mode.map_or("", |m| m.as_str()))?;
                }
                None => write!(w, "{}", ",".repeat(CONTROL_WHOLE_BODY_COLUMNS))?,
            }
        }
        writeln!(w)?;
    }
    Ok(())
}

/// Whole-body columns of `log.csv`.
const CONTROL_WHOLE_BODY_COLUMNS: usize = 10 + 12 + 6 + 3 + 3 + 3 + 2 + 2;
/// Whole-body columns of `plant.csv`.
const PLANT_WHOLE_BODY_COLUMNS: usize = 6 + 6 + 3 + 3;

/// `plant.csv`: `t_s, com_x, com_y, com_vx, com_vy, clearance_m` (true CoM; clearance `inf`
/// without obstacles), then for the full robot `grf_<left|right>_<x|y|z>` (measured ground
/// reaction forces), `pelvis_<x..yaw>`, `pelvis_v<x|y|z>`, `com_true_<x|y|z>`.
pub fn write_plant_csv(log: &RunLog, w: &mut impl Write) -> std::io::Result<()> {
    write!(w, "t_s,com_x,com_y,com_vx,com_vy,clearance_m")?;
    let whole_body = has_whole_body(log);
    if whole_body {
        let mut cols: Vec<String> = Vec::new();
        for side in ["left", "right"] {
            cols.extend(XYZ.iter().map(|a| format!("grf_{side}_{a}")));
        }
        cols.extend(POSE_LABELS.iter().map(|a| format!("pelvis_{a}")));
        cols.extend(XYZ.iter().map(|a| format!("pelvis_v{a}")));
        cols.extend(XYZ.iter().map(|a| format!("com_true_{a}")));
        write!(w, ",{}", cols.join(","))?;
    }
    writeln!(w)?;
    for r in &log.records {
        write!(
            w,
            "{},{},{},{},{},{}",
            r.t_s,
            r.com_in_world[0],
            r.com_in_world[1],
            r.com_vel_in_world[0],
            r.com_vel_in_world[1],
            r.clearance_m
        )?;
        if whole_body {
            match &r.whole_body {
                Some(wb) => {
                    for v in wb
                        .contact_forces
                        .iter()
                        .flatten()
                        .chain(&wb.pelvis_true)
                        .chain(&wb.pelvis_vel_true)
                        .chain(&wb.com_true)
                    {
                        write!(w, ",{v}")?;
                    }
                }
                None => write!(w, "{}", ",".repeat(PLANT_WHOLE_BODY_COLUMNS))?,
            }
        }
        writeln!(w)?;
    }
    Ok(())
}

/// `timing.csv`: `t_s, mpc_solve_us` (ticks with a plan), `mpc_late` (lockstep: the plan was
/// late and the tick waited), `osc_us, estimator_us, tick_us` (whole-body controller).
pub fn write_timing_csv(log: &RunLog, w: &mut impl Write) -> std::io::Result<()> {
    writeln!(w, "t_s,mpc_solve_us,mpc_late,osc_us,estimator_us,tick_us")?;
    for r in &log.records {
        write!(w, "{},", r.t_s)?;
        match &r.mpc {
            Some(m) => write!(w, "{},{}", m.time_us, u8::from(m.late))?,
            None => write!(w, ",")?,
        }
        match &r.whole_body {
            Some(wb) => writeln!(w, ",{},{},{}", wb.osc_solve_us, wb.estimator_us, wb.tick_us)?,
            None => writeln!(w, ",,,")?,
        }
    }
    Ok(())
}

/// Whether any record carries whole-body data (MuJoCo backend).
fn has_whole_body(log: &RunLog) -> bool {
    log.records.iter().any(|r| r.whole_body.is_some())
}

/// Motor names for column labels, motor order.
const MOTOR_LABELS: [&str; 10] = [
    "left_hip_roll",
    "left_hip_yaw",
    "left_hip_pitch",
    "left_knee",
    "left_foot",
    "right_hip_roll",
    "right_hip_yaw",
    "right_hip_pitch",
    "right_knee",
    "right_foot",
];
const CONTACT_POINT_LABELS: [&str; 4] = ["left_toe", "left_heel", "right_toe", "right_heel"];
const POSE_LABELS: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];
const XYZ: [&str; 3] = ["x", "y", "z"];

/// Number of obstacle columns / paths: the widest of the static list and any record.
fn obstacle_count(log: &RunLog) -> usize {
    log.records
        .iter()
        .map(|r| r.obstacles_in_world.len())
        .max()
        .unwrap_or(0)
        .max(log.obstacles.len())
}

/// What a run wrote.
#[derive(Debug, Clone)]
pub struct Outputs {
    /// `log.csv`, `plant.csv` (with a plant), `timing.csv`.
    pub logs: Vec<PathBuf>,
    pub summary_json: PathBuf,
    pub plots: Vec<PathBuf>,
}

/// Writes the logs, `summary.json` and (unless `plots` is false) the plots into `out` (created
/// if missing).
pub fn write_outputs(
    out: &Path,
    result: &crate::summary::RunResult,
    summary: &crate::summary::Summary,
    plots: bool,
) -> Result<Outputs, ReportError> {
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let logs = write_logs(&result.log, out)?;
    let summary_json = out.join("summary.json");
    let text = serde_json::to_string_pretty(summary)
        .map_err(|e| io_err(&summary_json)(std::io::Error::other(e)))?;
    std::fs::write(&summary_json, text + "\n").map_err(io_err(&summary_json))?;
    let plots = if plots {
        write_plots(&result.log, out)?
    } else {
        Vec::new()
    };
    Ok(Outputs {
        logs,
        summary_json,
        plots,
    })
}

pub use crate::stats::{SolveStats, percentile_nearest_rank, solve_time_stats};

// ------------------------------------------------------------------------------------------------
// Fonts
// ------------------------------------------------------------------------------------------------

/// Searched in order; the first is what `cargo xtask setup` installs (Debian `fonts-dejavu-core`).
const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
];

/// The files of a grid of runs (Table I, the push table) in `dir` (created if missing):
/// `<stem>.csv` (`csv`), `<stem>.json` (`results`, a list) and `<sub>/<id>.json`, each run's
/// whole summary. Returns the paths, in that order.
pub fn write_grid_files<'a, T: serde::Serialize>(
    dir: &Path,
    stem: &str,
    csv: &str,
    results: &[T],
    sub: &str,
    summaries: impl IntoIterator<Item = (String, &'a crate::summary::Summary)>,
) -> Result<(PathBuf, PathBuf, Vec<PathBuf>), ReportError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let csv_path = dir.join(format!("{stem}.csv"));
    std::fs::write(&csv_path, csv).map_err(io_err(&csv_path))?;
    let json = dir.join(format!("{stem}.json"));
    let text = serde_json::to_string_pretty(results)
        .map_err(|e| io_err(&json)(std::io::Error::other(e)))?;
    std::fs::write(&json, text + "\n").map_err(io_err(&json))?;
    let each = dir.join(sub);
    std::fs::create_dir_all(&each).map_err(io_err(&each))?;
    let mut written = Vec::new();
    for (id, summary) in summaries {
        let p = each.join(format!("{id}.json"));
        let text = serde_json::to_string_pretty(summary)
            .map_err(|e| io_err(&p)(std::io::Error::other(e)))?;
        std::fs::write(&p, text + "\n").map_err(io_err(&p))?;
        written.push(p);
    }
    Ok((csv_path, json, written))
}

/// Family name of every text style in the plots (and the MuJoCo snapshot strip's labels).
pub const FONT: &str = "sans-serif";

/// Registers the first usable candidate with plotters, once per process (the outcome, including
/// failure, is cached; the font bytes are leaked because plotters needs `'static` data).
pub fn ensure_font() -> Result<(), ReportError> {
    static REGISTERED: OnceLock<Option<PathBuf>> = OnceLock::new();
    let found = REGISTERED.get_or_init(|| {
        FONT_CANDIDATES.iter().find_map(|candidate| {
            let bytes = std::fs::read(candidate).ok()?;
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            register_font(FONT, FontStyle::Normal, bytes).ok()?;
            Some(PathBuf::from(candidate))
        })
    });
    match found {
        Some(_) => Ok(()),
        None => Err(ReportError::FontMissing {
            path: PathBuf::from(FONT_CANDIDATES[0]),
            fallbacks: FONT_CANDIDATES[1..].iter().map(PathBuf::from).collect(),
        }),
    }
}

// ------------------------------------------------------------------------------------------------
// Plots
// ------------------------------------------------------------------------------------------------

const WIDTH: u32 = 1000;
const HEIGHT: u32 = 750;
// plotters' ab_glyph renderer drops sub-pixel glyph offsets, which makes small text look unevenly
// spaced; 18 px and up reads cleanly.
const TITLE_PX: u32 = 30;
const DESC_PX: u32 = 22;
const TICK_PX: u32 = 18;
const LEGEND_PX: u32 = 18;
const MARGIN_PX: u32 = 16;
const X_LABEL_AREA_PX: u32 = 60;
const Y_LABEL_AREA_PX: u32 = 90;

const COM_COLOR: RGBColor = RGBColor(20, 20, 20);
const LEFT_COLOR: RGBColor = RGBColor(31, 119, 180);
const RIGHT_COLOR: RGBColor = RGBColor(255, 127, 14);
const START_COLOR: RGBColor = RGBColor(44, 160, 44);
const ACTUAL_COLOR: RGBColor = RGBColor(31, 119, 180);
const CMD_COLOR: RGBColor = RGBColor(214, 39, 40);
const UB_COLOR: RGBColor = RGBColor(214, 39, 40);
const LB_COLOR: RGBColor = RGBColor(44, 160, 44);
const STEP_SHADE: RGBColor = RGBColor(255, 170, 60);
const GRID_COLOR: RGBColor = RGBColor(238, 238, 238);
const LEGEND_BORDER: RGBColor = RGBColor(160, 160, 160);
const OBSTACLE_COLORS: [RGBColor; 4] = [
    RGBColor(200, 30, 30),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];

type PlotResult = Result<(), Box<dyn std::error::Error>>;
type PlotFn = fn(&RunLog, &Path) -> PlotResult;
type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Writes `top_down.png`, `rho_input.png` and `velocity.png` into `dir` (created if missing) and
/// returns their paths in that order; when records carry whole-body data (MuJoCo backend) also
/// `torques.png`, `contact_forces.png` and, when the log has a plant's truth,
/// `pelvis_estimate_position.png`, `pelvis_estimate_velocity.png`,
/// `pelvis_estimate_attitude.png` and `com_tracking.png`, in that order. Works for any log,
/// including an empty one.
pub fn write_plots(log: &RunLog, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    ensure_font()?;
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let mut plots: Vec<(&str, PlotFn)> = vec![
        ("top_down.png", plot_top_down),
        ("rho_input.png", plot_rho_input),
        ("velocity.png", plot_velocity),
    ];
    if has_whole_body(log) {
        plots.extend([
            ("torques.png", plot_torques as PlotFn),
            ("contact_forces.png", plot_contact_forces),
        ]);
        // These compare with the plant's truth: nothing to compare without a plant.
        if log.has_plant {
            plots.extend([
                (
                    "pelvis_estimate_position.png",
                    plot_pelvis_position as PlotFn,
                ),
                ("pelvis_estimate_velocity.png", plot_pelvis_velocity),
                ("pelvis_estimate_attitude.png", plot_pelvis_attitude),
                ("com_tracking.png", plot_com_tracking),
            ]);
        }
    }
    let mut written = Vec::with_capacity(plots.len());
    for (name, plot) in plots {
        let path = dir.join(name);
        plot(log, &path).map_err(|e| ReportError::Plot {
            path: path.clone(),
            message: e.to_string(),
        })?;
        written.push(path);
    }
    Ok(written)
}

fn title_of(log: &RunLog, what: &str) -> String {
    if log.scenario.is_empty() {
        what.to_string()
    } else {
        format!("{what} — {}", log.scenario)
    }
}

/// A blank white canvas with `title` on top; returns the area below the title.
fn titled_canvas<'a>(path: &'a Path, title: &str) -> Result<Area<'a>, Box<dyn std::error::Error>> {
    titled_canvas_sized(path, title, HEIGHT)
}

/// [`titled_canvas`] with a given height in pixels.
fn titled_canvas_sized<'a>(
    path: &'a Path,
    title: &str,
    height: u32,
) -> Result<Area<'a>, Box<dyn std::error::Error>> {
    let root = BitMapBackend::new(path, (WIDTH, height)).into_drawing_area();
    root.fill(&WHITE)?;
    Ok(root.margin(10, 0, 0, 0).titled(title, (FONT, TITLE_PX))?)
}

/// One axis of a chart: its range and the most tick labels plotters may put on it.
#[derive(Clone, Copy, Debug)]
struct Axis {
    lo: f64,
    hi: f64,
    labels: usize,
}

impl Axis {
    fn new((lo, hi): (f64, f64), labels: usize) -> Self {
        Self { lo, hi, labels }
    }
}

/// Builds a chart over `x` and `y` in `area` with this module's margins, grid and tick labels.
fn build_chart<'a, 'b>(
    area: &'a Area<'b>,
    x: Axis,
    y: Axis,
    x_desc: Option<&str>,
    y_desc: &str,
) -> Result<Chart<'a, 'b>, Box<dyn std::error::Error>> {
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN_PX)
        .x_label_area_size(X_LABEL_AREA_PX)
        .y_label_area_size(Y_LABEL_AREA_PX)
        .build_cartesian_2d(x.lo..x.hi, y.lo..y.hi)?;
    let x_fmt = tick_formatter(x);
    let y_fmt = tick_formatter(y);
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(x.labels)
        .y_labels(y.labels)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .y_desc(y_desc)
        .axis_desc_style((FONT, DESC_PX))
        .label_style((FONT, TICK_PX))
        .max_light_lines(4)
        .light_line_style(GRID_COLOR);
    if let Some(desc) = x_desc {
        mesh.x_desc(desc);
    }
    mesh.draw()?;
    Ok(chart)
}

/// Plotting-area size in pixels that [`build_chart`] leaves inside `area`.
fn plot_area_px(area: &Area<'_>) -> (f64, f64) {
    let (w, h) = area.dim_in_pixel();
    let pw = w.saturating_sub(2 * MARGIN_PX + Y_LABEL_AREA_PX).max(1);
    let ph = h.saturating_sub(2 * MARGIN_PX + X_LABEL_AREA_PX).max(1);
    (f64::from(pw), f64::from(ph))
}

/// The tick spacing plotters picks for `axis`: the finest 1-2-5 step that yields at most
/// `axis.labels` ticks (mirrors `compute_f64_key_points`).
fn tick_step(axis: Axis) -> f64 {
    let span = axis.hi - axis.lo;
    if !(span.is_finite() && span > 0.0) {
        return 1.0;
    }
    let top = span.log10().floor() as i32 + 1;
    let mut best = 10f64.powi(top);
    for e in (top - 4..=top).rev() {
        for m in [5.0, 2.0, 1.0] {
            let step = m * 10f64.powi(e);
            let ticks = (axis.hi / step).floor() - (axis.lo / step).ceil() + 1.0;
            if ticks > axis.labels as f64 {
                return best;
            }
            best = step;
        }
    }
    best
}

/// Tick-label formatter with as many decimals as the tick step needs (one more, per value, if a
/// tick is finer than predicted), and no "-0".
fn tick_formatter(axis: Axis) -> impl Fn(&f64) -> String {
    let step = tick_step(axis);
    let decimals = (-(step.log10() + 1e-9).floor()).clamp(0.0, 9.0) as usize;
    move |v: &f64| {
        let exact = |d: usize| {
            let scale = 10f64.powi(d as i32);
            ((v * scale).round() / scale - v).abs() <= 1e-6 * step
        };
        let d = (decimals..decimals + 3)
            .find(|&d| exact(d))
            .unwrap_or(decimals);
        let s = format!("{v:.d$}");
        match s.strip_prefix('-') {
            Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
            _ => s,
        }
    }
}

/// Short human form of a parameter value: up to 6 significant digits, trailing zeros dropped.
fn compact(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (5 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Range `[min, max]` of the finite values, padded by `frac` of its width; a degenerate (constant)
/// or empty range is widened so that `min < max`.
fn padded_range(values: impl IntoIterator<Item = f64>, frac: f64) -> (f64, f64) {
    let (lo, hi) = values
        .into_iter()
        // Absurd magnitudes would overflow the span; treat them like non-finite samples.
        .filter(|v| v.is_finite() && v.abs() <= 1e12)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    if span <= 1e-9 * lo.abs().max(hi.abs()).max(1.0) {
        let half = (0.1 * lo.abs()).max(0.1);
        return (lo - half, hi + half);
    }
    (lo - frac * span, hi + frac * span)
}

/// Splits a sampled path at non-finite points, so gaps are not bridged by a straight line.
fn finite_segments(points: impl IntoIterator<Item = (f64, f64)>) -> Vec<Vec<(f64, f64)>> {
    let mut segments: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for (x, y) in points {
        let last = segments.len() - 1;
        if x.is_finite() && y.is_finite() {
            segments[last].push((x, y));
        } else if !segments[last].is_empty() {
            segments.push(Vec::new());
        }
    }
    segments.retain(|s| !s.is_empty());
    segments
}

/// Closed polygon approximating a circle, in data coordinates.
fn circle_points(centre: [f64; 2], radius: f64) -> Vec<(f64, f64)> {
    const N: usize = 90;
    (0..=N)
        .map(|k| {
            let a = k as f64 / N as f64 * std::f64::consts::TAU;
            (centre[0] + radius * a.cos(), centre[1] + radius * a.sin())
        })
        .collect()
}

/// `[t_start, t_end]` of each maximal run of `Mode::Step` ticks; a run ends at the first
/// non-stepping tick (or at the last tick).
fn step_intervals(records: &[TickRecord]) -> Vec<(f64, f64)> {
    let mut intervals = Vec::new();
    let mut start = None;
    for r in records {
        match (r.mode, start) {
            (Mode::Step, None) => start = Some(r.t_s),
            (Mode::Stand, Some(t0)) => {
                intervals.push((t0, r.t_s));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(t0), Some(last)) = (start, records.last()) {
        intervals.push((t0, last.t_s));
    }
    intervals
}

/// Time axis range of the log.
fn time_range(log: &RunLog) -> (f64, f64) {
    padded_range(log.records.iter().map(|r| r.t_s), 0.0)
}

/// Legend entries added while drawing. Plots measure their planned label text first
/// ([`Legend::size_px`]) so the axis ranges can leave room for the legend.
#[derive(Default)]
struct Legend {
    labels: Vec<String>,
}

/// plotters' legend box geometry (`SeriesLabelStyle`): glyph column and inner margin, plus the
/// 5 px it keeps from the plot edge and a few pixels of air.
const LEGEND_GLYPH_PX: f64 = 30.0;
const LEGEND_MARGIN_PX: f64 = 10.0;
const LEGEND_OFFSET_PX: f64 = 5.0 + 6.0;

impl Legend {
    /// Records `label` and hands it back for `SeriesAnno::label`.
    fn add(&mut self, label: impl Into<String>) -> String {
        let label = label.into();
        self.labels.push(label.clone());
        label
    }

    /// Pixel size of the legend box plus its offset from the plot corner.
    fn size_px(labels: &[String]) -> Result<(f64, f64), Box<dyn std::error::Error>> {
        if labels.is_empty() {
            return Ok((0.0, 0.0));
        }
        let font: TextStyle = (FONT, LEGEND_PX).into();
        let mut text = MultiLineText::<_, &str>::new((0, 0), &font);
        for l in labels {
            text.push_line(l.as_str());
        }
        let (w, h) = text.estimate_dimension()?;
        Ok((
            f64::from(w) + LEGEND_GLYPH_PX + 2.0 * LEGEND_MARGIN_PX + LEGEND_OFFSET_PX,
            f64::from(h) + 2.0 * LEGEND_MARGIN_PX + LEGEND_OFFSET_PX,
        ))
    }

    /// Draws the legend at `position`.
    fn draw_at<'a, 'b: 'a>(
        &self,
        chart: &mut Chart<'a, 'b>,
        position: SeriesLabelPosition,
    ) -> PlotResult {
        if self.labels.is_empty() {
            return Ok(());
        }
        chart
            .configure_series_labels()
            .position(position)
            .legend_area_size(LEGEND_GLYPH_PX as u32)
            .margin(LEGEND_MARGIN_PX as u32)
            .label_font((FONT, LEGEND_PX))
            .background_style(WHITE.mix(0.85))
            .border_style(LEGEND_BORDER)
            .draw()?;
        Ok(())
    }

    /// Draws the legend in the corner of the plot with the fewest `ink` points under it.
    fn draw<'a, 'b: 'a>(
        &self,
        chart: &mut Chart<'a, 'b>,
        ink: &[(f64, f64)],
        plot_px: (f64, f64),
    ) -> PlotResult {
        let (w, h) = Self::size_px(&self.labels)?;
        let xr = chart.plotting_area().get_x_range();
        let yr = chart.plotting_area().get_y_range();
        let frac = ((w / plot_px.0).min(1.0), (h / plot_px.1).min(1.0));
        let (position, _) = emptiest_corner(ink, (xr.start, xr.end), (yr.start, yr.end), frac);
        self.draw_at(chart, position)
    }
}

/// Corner whose legend-sized box (`frac` of the plot) covers the fewest of `points`, and how
/// many it covers; ties go to upper right, then upper left, lower right, lower left.
fn emptiest_corner(
    points: &[(f64, f64)],
    x: (f64, f64),
    y: (f64, f64),
    frac: (f64, f64),
) -> (SeriesLabelPosition, usize) {
    let covered = |left: bool, top: bool| {
        points
            .iter()
            .filter(|(px, py)| {
                let u = (px - x.0) / (x.1 - x.0);
                let v = (py - y.0) / (y.1 - y.0);
                let in_x = if left { u <= frac.0 } else { u >= 1.0 - frac.0 };
                let in_y = if top { v >= 1.0 - frac.1 } else { v <= frac.1 };
                in_x && in_y
            })
            .count()
    };
    [
        (SeriesLabelPosition::UpperRight, covered(false, true)),
        (SeriesLabelPosition::UpperLeft, covered(true, true)),
        (SeriesLabelPosition::LowerRight, covered(false, false)),
        (SeriesLabelPosition::LowerLeft, covered(true, false)),
    ]
    .into_iter()
    .min_by_key(|(_, n)| *n)
    .unwrap_or((SeriesLabelPosition::UpperRight, 0))
}

/// A short horizontal line, the legend glyph of a line series.
fn legend_line(style: ShapeStyle) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(px, py)| PathElement::new(vec![(px, py), (px + 22, py)], style)
}

/// Per-obstacle geometry for the top-down plot.
struct ObstacleTrack {
    /// `(record index, centre)` wherever the obstacle is present.
    present: Vec<(usize, [f64; 2])>,
    /// Centre path, split at absences.
    segments: Vec<Vec<(f64, f64)>>,
    /// Hard and danger radius, metres (NaN when the log has no `ObstacleInfo` for it).
    radius_m: f64,
    danger_radius_m: f64,
    /// Closest approach: record index, obstacle centre then, CoM clearance to the hard radius
    /// (to the centre when the radius is unknown).
    closest: Option<(usize, [f64; 2], f64)>,
    /// Legend text of the hard-radius disc, the closest-approach marker and the centre path, for
    /// whichever of them is drawn.
    labels: [Option<String>; 3],
}

/// Kinds of circle drawn for an obstacle.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Circ {
    /// Danger radius at closest approach (light disc).
    Danger,
    /// Hard radius at closest approach (solid disc).
    Hard,
    /// Hard radius where the obstacle is first / last seen (thin ring).
    Ring,
}

impl ObstacleTrack {
    /// Circles to draw, bottom layer first.
    fn circles(&self) -> Vec<([f64; 2], f64, Circ)> {
        let mut out = Vec::new();
        if let Some((_, c, _)) = self.closest {
            if positive_finite(self.danger_radius_m) {
                out.push((c, self.danger_radius_m, Circ::Danger));
            }
            if positive_finite(self.radius_m) {
                out.push((c, self.radius_m, Circ::Hard));
            }
        }
        if positive_finite(self.radius_m) {
            for (_, c) in [self.present.first(), self.present.last()]
                .into_iter()
                .flatten()
            {
                out.push((*c, self.radius_m, Circ::Ring));
            }
        }
        out
    }
}

fn obstacle_tracks(log: &RunLog) -> Vec<ObstacleTrack> {
    (0..obstacle_count(log))
        .map(|i| {
            let centre_at = |r: &TickRecord| r.obstacles_in_world.get(i).copied();
            let present: Vec<(usize, [f64; 2])> = log
                .records
                .iter()
                .enumerate()
                .filter_map(|(k, r)| centre_at(r).map(|c| (k, c)))
                .filter(|(_, c)| c[0].is_finite() && c[1].is_finite())
                .collect();
            let segments = finite_segments(log.records.iter().map(|r| {
                let c = centre_at(r).unwrap_or([f64::NAN; 2]);
                (c[0], c[1])
            }));
            let info = log.obstacles.get(i);
            let radius_m = info.map_or(f64::NAN, |o| o.radius_m);
            let danger_radius_m = info.map_or(f64::NAN, |o| o.danger_radius_m);
            let offset = if radius_m.is_finite() { radius_m } else { 0.0 };
            let closest = present
                .iter()
                .map(|&(k, c)| {
                    let com = log.records[k].com_in_world;
                    (k, c, (com[0] - c[0]).hypot(com[1] - c[1]) - offset)
                })
                .filter(|(_, _, d)| d.is_finite())
                .min_by(|a, b| a.2.total_cmp(&b.2));
            let disc = (closest.is_some() && positive_finite(radius_m)).then(|| {
                if positive_finite(danger_radius_m) {
                    format!(
                        "obs {i}: r = {} m, danger r = {} m",
                        compact(radius_m),
                        compact(danger_radius_m)
                    )
                } else {
                    format!("obs {i}: r = {} m", compact(radius_m))
                }
            });
            let closest_label = closest.map(|(k, _, d)| {
                format!(
                    "obs {i}: min clearance {} m at t = {} s",
                    compact_fixed(d, 3),
                    compact_fixed(log.records[k].t_s, 2)
                )
            });
            let path_label =
                (!segments.is_empty()).then(|| format!("obs {i}: path (rings: first / last seen)"));
            ObstacleTrack {
                present,
                segments,
                radius_m,
                danger_radius_m,
                closest,
                labels: [disc, closest_label, path_label],
            }
        })
        .collect()
}

fn foothold_points(log: &RunLog, side: Side) -> Vec<(f64, f64)> {
    log.footholds
        .iter()
        .filter(|f| f.side == side)
        .map(|f| (f.pos_in_world[0], f.pos_in_world[1]))
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect()
}

fn positive_finite(r: f64) -> bool {
    r.is_finite() && r > 0.0
}

/// Top-down x-y view (paper Fig. 5B): CoM path, footholds, obstacle centre paths, and each
/// obstacle's hard radius at first sight, closest approach and last sight, with its danger radius
/// at closest approach.
fn plot_top_down(log: &RunLog, path: &Path) -> PlotResult {
    let area = titled_canvas(path, &title_of(log, "Top-down view"))?;
    let tracks = obstacle_tracks(log);
    let com: Vec<(f64, f64)> = log
        .records
        .iter()
        .map(|r| (r.com_in_world[0], r.com_in_world[1]))
        .collect();
    let left = foothold_points(log, Side::Left);
    let right = foothold_points(log, Side::Right);
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let com_start = com.iter().find(finite).copied();
    let com_end = com.iter().rev().find(finite).copied();

    // Legend text first: its size decides the axis ranges.
    let mut labels: Vec<String> = Vec::new();
    for t in &tracks {
        labels.extend(t.labels.iter().flatten().cloned());
    }
    for (label, shown) in [
        ("CoM path", com_start.is_some()),
        ("left foothold", !left.is_empty()),
        ("right foothold", !right.is_empty()),
        ("CoM start", com_start.is_some()),
        ("CoM end", com_end.is_some()),
    ] {
        if shown {
            labels.push(label.to_string());
        }
    }

    // Everything drawn, for the axis extent.
    let mut ink: Vec<(f64, f64)> = com.clone();
    ink.extend(&left);
    ink.extend(&right);
    for t in &tracks {
        ink.extend(t.segments.iter().flatten());
        ink.extend(
            t.circles()
                .into_iter()
                .flat_map(|(c, r, _)| circle_points(c, r)),
        );
    }
    let x_data = padded_range(ink.iter().map(|p| p.0), 0.05);
    let y_data = padded_range(ink.iter().map(|p| p.1), 0.05);
    let (w_data, h_data) = (x_data.1 - x_data.0, y_data.1 - y_data.0);

    // Equal aspect (one metre spans as many pixels on x as on y), and room for the legend in the
    // upper right: either a strip to the right of the data or one above it, whichever keeps the
    // larger scale.
    let plot_px = plot_area_px(&area);
    let (pw, ph) = plot_px;
    let (lw, lh) = Legend::size_px(&labels)?;
    let m_plain = (w_data / pw).max(h_data / ph);
    let m_right = if lw < 0.6 * pw {
        (w_data / (pw - lw)).max(h_data / ph)
    } else {
        f64::INFINITY
    };
    let m_top = if lh < 0.6 * ph {
        (w_data / pw).max(h_data / (ph - lh))
    } else {
        f64::INFINITY
    };
    // Data centred in the part of the plot left free, per axis: (lo, free pixels, total pixels).
    let fit = |lo: f64, span: f64, free_px: f64, px: f64, m: f64| {
        let lo = lo - 0.5 * (free_px * m - span);
        (lo, lo + px * m)
    };
    let (x, y) = if labels.is_empty() || m_right.min(m_top).is_infinite() {
        (
            fit(x_data.0, w_data, pw, pw, m_plain),
            fit(y_data.0, h_data, ph, ph, m_plain),
        )
    } else if m_right <= m_top {
        (
            fit(x_data.0, w_data, pw - lw, pw, m_right),
            fit(y_data.0, h_data, ph, ph, m_right),
        )
    } else {
        (
            fit(x_data.0, w_data, pw, pw, m_top),
            fit(y_data.0, h_data, ph - lh, ph, m_top),
        )
    };
    let mut chart = build_chart(
        &area,
        Axis::new(x, 10),
        Axis::new(y, 10),
        Some("x [m]"),
        "y [m]",
    )?;
    let mut legend = Legend::default();

    for (i, t) in tracks.iter().enumerate() {
        let color = OBSTACLE_COLORS[i % OBSTACLE_COLORS.len()];
        let [disc_label, closest_label, path_label] = t.labels.clone();
        for (c, r, kind) in t.circles() {
            let rim = match kind {
                Circ::Danger => {
                    chart.draw_series([Polygon::new(
                        circle_points(c, r),
                        color.mix(0.07).filled(),
                    )])?;
                    color.mix(0.35).stroke_width(1)
                }
                Circ::Hard => {
                    chart.draw_series([Polygon::new(
                        circle_points(c, r),
                        color.mix(0.3).filled(),
                    )])?;
                    color.stroke_width(2)
                }
                Circ::Ring => color.mix(0.6).stroke_width(1),
            };
            let anno = chart.draw_series([PathElement::new(circle_points(c, r), rim)])?;
            if let (Circ::Hard, Some(label)) = (kind, &disc_label) {
                anno.label(legend.add(label.clone()))
                    .legend(move |(px, py)| {
                        EmptyElement::at((px + 11, py))
                            + Circle::new((0, 0), 10, color.mix(0.15).filled())
                            + Circle::new((0, 0), 5, color.mix(0.6).filled())
                    });
            }
        }
        // The CoM at closest approach, joined to the obstacle centre.
        if let (Some((k, c, _)), Some(label)) = (t.closest, closest_label) {
            let p = log.records[k].com_in_world;
            chart.draw_series([PathElement::new(
                vec![(p[0], p[1]), (c[0], c[1])],
                color.mix(0.7).stroke_width(1),
            )])?;
            chart
                .draw_series([Cross::new((p[0], p[1]), 7, color.stroke_width(2))])?
                .label(legend.add(label))
                .legend(move |(px, py)| Cross::new((px + 11, py), 6, color.stroke_width(2)));
        }
        // Centre path, dashed.
        let style = color.stroke_width(2);
        for (s, seg) in t.segments.iter().enumerate() {
            let anno =
                chart.draw_series(DashedLineSeries::new(seg.iter().copied(), 8, 5, style))?;
            if let (0, Some(label)) = (s, &path_label) {
                anno.label(legend.add(label.clone()))
                    .legend(legend_line(style));
            }
        }
    }

    let com_style = COM_COLOR.stroke_width(2);
    for (s, seg) in finite_segments(com.iter().copied()).into_iter().enumerate() {
        let anno = chart.draw_series(LineSeries::new(seg, com_style))?;
        if s == 0 {
            anno.label(legend.add("CoM path"))
                .legend(legend_line(com_style));
        }
    }
    if !left.is_empty() {
        chart
            .draw_series(left.iter().map(|&p| Circle::new(p, 5, LEFT_COLOR.filled())))?
            .label(legend.add("left foothold"))
            .legend(|(px, py)| Circle::new((px + 11, py), 5, LEFT_COLOR.filled()));
    }
    if !right.is_empty() {
        chart
            .draw_series(
                right
                    .iter()
                    .map(|&p| TriangleMarker::new(p, 6, RIGHT_COLOR.filled())),
            )?
            .label(legend.add("right foothold"))
            .legend(|(px, py)| TriangleMarker::new((px + 11, py), 6, RIGHT_COLOR.filled()));
    }
    if let Some(start) = com_start {
        chart
            .draw_series([Circle::new(start, 8, START_COLOR.filled())])?
            .label(legend.add("CoM start"))
            .legend(|(px, py)| Circle::new((px + 11, py), 7, START_COLOR.filled()));
    }
    if let Some(end) = com_end {
        let style = COM_COLOR.filled();
        chart
            .draw_series([EmptyElement::at(end) + Rectangle::new([(-6, -6), (6, 6)], style)])?
            .label(legend.add("CoM end"))
            .legend(move |(px, py)| Rectangle::new([(px + 5, py - 6), (px + 17, py + 6)], style));
    }

    if m_right.min(m_top).is_finite() {
        legend.draw_at(&mut chart, SeriesLabelPosition::UpperRight)?;
    } else {
        legend.draw(&mut chart, &ink, plot_px)?;
    }
    area.present()?;
    Ok(())
}

/// `v` with `decimals` decimals ("inf"/"NaN" as is).
fn compact_fixed(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        format!("{v}")
    }
}

/// Where a time-series legend goes: the emptiest corner if one is free of `ink`, else the upper
/// right with the y range raised so the data stays below the legend. Returns the y range to use.
fn legend_headroom(
    labels: &[String],
    ink: &[(f64, f64)],
    x: (f64, f64),
    y: (f64, f64),
    plot_px: (f64, f64),
) -> Result<((f64, f64), SeriesLabelPosition), Box<dyn std::error::Error>> {
    let (w, h) = Legend::size_px(labels)?;
    let frac = ((w / plot_px.0).min(1.0), (h / plot_px.1).min(1.0));
    let (position, covered) = emptiest_corner(ink, x, y, frac);
    if covered == 0 || labels.is_empty() || frac.1 > 0.5 {
        return Ok((y, position));
    }
    let hi = y.0 + (y.1 - y.0) / (1.0 - frac.1);
    Ok(((y.0, hi), SeriesLabelPosition::UpperRight))
}

/// `rho_input` against time, with the switching thresholds and the stepping intervals shaded
/// (paper Fig. 7D).
fn plot_rho_input(log: &RunLog, path: &Path) -> PlotResult {
    let area = titled_canvas(path, &title_of(log, "Standing-MPC slack ρ_input"))?;
    let plot_px = plot_area_px(&area);
    let t = time_range(log);
    let steps = step_intervals(&log.records);
    let thresholds: Vec<(f64, &str, RGBColor)> = [
        (log.theta_ub, "θ_ub", UB_COLOR),
        (log.theta_lb, "θ_lb", LB_COLOR),
    ]
    .into_iter()
    .filter(|(v, _, _)| v.is_finite())
    .collect();
    let rho = finite_segments(log.records.iter().map(|r| (r.t_s, r.rho_input_m)));

    let mut labels = Vec::new();
    if !steps.is_empty() {
        labels.push("stepping".to_string());
    }
    for (value, name, _) in &thresholds {
        labels.push(format!("{name} = {} m", compact(*value)));
    }
    if !rho.is_empty() {
        labels.push("ρ_input".to_string());
    }
    let mut ink: Vec<(f64, f64)> = rho.iter().flatten().copied().collect();
    for (value, _, _) in &thresholds {
        ink.extend((0..=40).map(|k| (t.0 + (t.1 - t.0) * f64::from(k) / 40.0, *value)));
    }
    let y = padded_range(ink.iter().map(|p| p.1).chain([0.0]), 0.08);
    let (y, position) = legend_headroom(&labels, &ink, t, y, plot_px)?;

    let mut chart = build_chart(
        &area,
        Axis::new(t, 12),
        Axis::new(y, 10),
        Some("time [s]"),
        "ρ_input [m]",
    )?;
    let mut legend = Legend::default();
    if !steps.is_empty() {
        let shade = STEP_SHADE.mix(0.25).filled();
        chart
            .draw_series(
                steps
                    .iter()
                    .map(|&(t0, t1)| Rectangle::new([(t0, y.0), (t1, y.1)], shade)),
            )?
            .label(legend.add("stepping"))
            .legend(move |(px, py)| Rectangle::new([(px, py - 8), (px + 22, py + 8)], shade));
    }
    for (value, name, color) in thresholds {
        let style = color.stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                [(t.0, value), (t.1, value)],
                10,
                6,
                style,
            ))?
            .label(legend.add(format!("{name} = {} m", compact(value))))
            .legend(legend_line(style));
    }
    let style = ACTUAL_COLOR.stroke_width(2);
    for (s, seg) in rho.into_iter().enumerate() {
        let anno = chart.draw_series(LineSeries::new(seg, style))?;
        if s == 0 {
            anno.label(legend.add("ρ_input")).legend(legend_line(style));
        }
    }
    legend.draw_at(&mut chart, position)?;
    area.present()?;
    Ok(())
}

/// CoM velocity against the command, one panel per axis (paper Fig. 4C).
fn plot_velocity(log: &RunLog, path: &Path) -> PlotResult {
    let area = titled_canvas(path, &title_of(log, "CoM velocity vs command"))?;
    let panels = area.split_evenly((2, 1));
    let t = time_range(log);
    for (axis, panel) in panels.iter().enumerate() {
        let plot_px = plot_area_px(panel);
        let name = ["x", "y"][axis];
        let cmd = finite_segments(log.records.iter().map(|r| (r.t_s, r.cmd_vel[axis])));
        let actual = finite_segments(
            log.records
                .iter()
                .map(|r| (r.t_s, r.com_vel_in_world[axis])),
        );
        let cmd_label = format!("commanded v_{name}");
        let actual_label = format!("CoM v_{name}");
        let labels: Vec<String> = [(&cmd, &cmd_label), (&actual, &actual_label)]
            .into_iter()
            .filter(|(segs, _)| !segs.is_empty())
            .map(|(_, l)| l.clone())
            .collect();
        let ink: Vec<(f64, f64)> = cmd.iter().chain(&actual).flatten().copied().collect();
        let v = padded_range(ink.iter().map(|p| p.1), 0.1);
        let (v, position) = legend_headroom(&labels, &ink, t, v, plot_px)?;

        // The time label only under the bottom panel; both share the time axis.
        let x_desc = (axis == 1).then_some("time [s]");
        let y_desc = format!("v_{name} [m/s]");
        let mut chart = build_chart(panel, Axis::new(t, 12), Axis::new(v, 6), x_desc, &y_desc)?;
        let mut legend = Legend::default();
        let cmd_style = CMD_COLOR.stroke_width(2);
        for (s, seg) in cmd.into_iter().enumerate() {
            let anno = chart.draw_series(DashedLineSeries::new(seg, 10, 6, cmd_style))?;
            if s == 0 {
                anno.label(legend.add(cmd_label.clone()))
                    .legend(legend_line(cmd_style));
            }
        }
        let actual_style = ACTUAL_COLOR.stroke_width(2);
        for (s, seg) in actual.into_iter().enumerate() {
            let anno = chart.draw_series(LineSeries::new(seg, actual_style))?;
            if s == 0 {
                anno.label(legend.add(actual_label.clone()))
                    .legend(legend_line(actual_style));
            }
        }
        legend.draw_at(&mut chart, position)?;
    }
    area.present()?;
    Ok(())
}

// ------------------------------------------------------------------------------------------------
// Whole-body plots (MuJoCo backend)
// ------------------------------------------------------------------------------------------------

const SERIES_COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
];
const TRUE_COLOR: RGBColor = RGBColor(20, 20, 20);
const EST_COLOR: RGBColor = RGBColor(31, 119, 180);
const REF_COLOR: RGBColor = RGBColor(214, 39, 40);

/// One line of a time-series panel.
struct Series {
    label: String,
    color: RGBColor,
    dashed: bool,
    /// `(t, value)`; non-finite samples split the line.
    points: Vec<(f64, f64)>,
}

/// One panel: its y-axis description and lines.
struct Panel {
    y_desc: String,
    series: Vec<Series>,
}

/// `(t, f(whole_body))` for every record, NaN where a record has no whole-body data.
fn wb_series(log: &RunLog, f: impl Fn(&WholeBodyRecord) -> f64) -> Vec<(f64, f64)> {
    log.records
        .iter()
        .map(|r| (r.t_s, r.whole_body.as_ref().map_or(f64::NAN, &f)))
        .collect()
}

fn series(
    label: impl Into<String>,
    color: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
) -> Series {
    Series {
        label: label.into(),
        color,
        dashed,
        points,
    }
}

/// Panels stacked vertically over a shared time axis, each with its own legend.
fn plot_time_panels(log: &RunLog, path: &Path, title: &str, panels: Vec<Panel>) -> PlotResult {
    // Panels with many lines get more height, so their legend fits above the data.
    let most = panels.iter().map(|p| p.series.len()).max().unwrap_or(0);
    let per_panel: u32 = if most >= 4 { 500 } else { 375 };
    let height = HEIGHT.max(per_panel * panels.len() as u32);
    let area = titled_canvas_sized(path, &title_of(log, title), height)?;
    let areas = area.split_evenly((panels.len().max(1), 1));
    let t = time_range(log);
    let last = panels.len().saturating_sub(1);
    for (i, (panel, sub)) in panels.iter().zip(&areas).enumerate() {
        let plot_px = plot_area_px(sub);
        let segs: Vec<Vec<Vec<(f64, f64)>>> = panel
            .series
            .iter()
            .map(|s| finite_segments(s.points.iter().copied()))
            .collect();
        let labels: Vec<String> = panel
            .series
            .iter()
            .zip(&segs)
            .filter(|(_, sg)| !sg.is_empty())
            .map(|(s, _)| s.label.clone())
            .collect();
        let ink: Vec<(f64, f64)> = segs.iter().flatten().flatten().copied().collect();
        let y = padded_range(ink.iter().map(|p| p.1), 0.1);
        let (y, position) = legend_headroom(&labels, &ink, t, y, plot_px)?;
        let x_desc = (i == last).then_some("time [s]");
        let mut chart = build_chart(
            sub,
            Axis::new(t, 12),
            Axis::new(y, 5),
            x_desc,
            &panel.y_desc,
        )?;
        let mut legend = Legend::default();
        for (s, sg) in panel.series.iter().zip(segs) {
            let style = s.color.stroke_width(2);
            for (k, seg) in sg.into_iter().enumerate() {
                let anno = if s.dashed {
                    chart.draw_series(DashedLineSeries::new(seg, 10, 6, style))?
                } else {
                    chart.draw_series(LineSeries::new(seg, style))?
                };
                if k == 0 {
                    anno.label(legend.add(s.label.clone()))
                        .legend(legend_line(style));
                }
            }
        }
        legend.draw_at(&mut chart, position)?;
    }
    area.present()?;
    Ok(())
}

/// Motor torques, one panel per leg.
fn plot_torques(log: &RunLog, path: &Path) -> PlotResult {
    let joints = ["hip roll", "hip yaw", "hip pitch", "knee", "foot"];
    let panels = ["left", "right"]
        .iter()
        .enumerate()
        .map(|(leg, side)| Panel {
            y_desc: format!("{side} leg torque [N m]"),
            series: joints
                .iter()
                .enumerate()
                .map(|(j, name)| {
                    let m = 5 * leg + j;
                    series(
                        *name,
                        SERIES_COLORS[j],
                        false,
                        wb_series(log, |w| w.torques[m]),
                    )
                })
                .collect(),
        })
        .collect();
    plot_time_panels(log, path, "Motor torques", panels)
}

/// Vertical ground reaction force per foot: measured (MuJoCo) and commanded by the OSC (toe +
/// heel point).
fn plot_contact_forces(log: &RunLog, path: &Path) -> PlotResult {
    let panels = ["left", "right"]
        .iter()
        .enumerate()
        .map(|(foot, side)| Panel {
            y_desc: format!("{side} foot f_z [N]"),
            series: vec![
                series(
                    "measured",
                    TRUE_COLOR,
                    false,
                    wb_series(log, |w| w.contact_forces[foot][2]),
                ),
                series(
                    "OSC command (toe + heel)",
                    REF_COLOR,
                    true,
                    wb_series(log, |w| {
                        w.osc_contact_forces[6 * foot + 2] + w.osc_contact_forces[6 * foot + 5]
                    }),
                ),
            ],
        })
        .collect();
    plot_time_panels(log, path, "Ground reaction forces", panels)
}

/// Estimated against true pelvis position, one panel per axis.
fn plot_pelvis_position(log: &RunLog, path: &Path) -> PlotResult {
    let panels = XYZ
        .iter()
        .enumerate()
        .map(|(k, a)| Panel {
            y_desc: format!("pelvis {a} [m]"),
            series: vec![
                series(
                    "true",
                    TRUE_COLOR,
                    false,
                    wb_series(log, |w| w.pelvis_true[k]),
                ),
                series(
                    "estimated",
                    EST_COLOR,
                    true,
                    wb_series(log, |w| w.pelvis_est[k]),
                ),
            ],
        })
        .collect();
    plot_time_panels(log, path, "Pelvis position: estimate vs truth", panels)
}

/// Estimated against true pelvis linear velocity, one panel per axis.
fn plot_pelvis_velocity(log: &RunLog, path: &Path) -> PlotResult {
    let panels = XYZ
        .iter()
        .enumerate()
        .map(|(k, a)| Panel {
            y_desc: format!("pelvis v_{a} [m/s]"),
            series: vec![
                series(
                    "true",
                    TRUE_COLOR,
                    false,
                    wb_series(log, |w| w.pelvis_vel_true[k]),
                ),
                series(
                    "estimated",
                    EST_COLOR,
                    true,
                    wb_series(log, |w| w.pelvis_vel_est[k]),
                ),
            ],
        })
        .collect();
    plot_time_panels(log, path, "Pelvis velocity: estimate vs truth", panels)
}

/// The estimate's attitude error (estimate minus truth: roll, pitch, yaw), degrees, one panel per
/// angle: a few hundredths of a degree against a pelvis that sways by degrees, so the error is
/// drawn, not the two angles.
fn plot_pelvis_attitude(log: &RunLog, path: &Path) -> PlotResult {
    let panels = ["roll", "pitch", "yaw"]
        .iter()
        .enumerate()
        .map(|(k, a)| Panel {
            y_desc: format!("{a} error [deg]"),
            series: vec![series(
                "estimate - truth",
                EST_COLOR,
                false,
                // Wrapped: a yaw near +-pi must not read as 360 degrees.
                wb_series(log, |w| {
                    crate::summary::wrap_angle(w.pelvis_est[3 + k] - w.pelvis_true[3 + k])
                        .to_degrees()
                }),
            )],
        })
        .collect();
    plot_time_panels(log, path, "Pelvis attitude: estimate minus truth", panels)
}

/// Whole-body CoM against its reference per axis; the z panel also shows the pelvis height and
/// its reference.
fn plot_com_tracking(log: &RunLog, path: &Path) -> PlotResult {
    let panels = XYZ
        .iter()
        .enumerate()
        .map(|(k, a)| {
            let mut s = vec![
                series("CoM", TRUE_COLOR, false, wb_series(log, |w| w.com_true[k])),
                series(
                    "CoM reference",
                    REF_COLOR,
                    true,
                    wb_series(log, |w| w.com_ref[k]),
                ),
            ];
            if k == 2 {
                s.push(series(
                    "pelvis z",
                    SERIES_COLORS[0],
                    false,
                    wb_series(log, |w| w.pelvis_true[2]),
                ));
                s.push(series(
                    "pelvis z reference",
                    SERIES_COLORS[1],
                    true,
                    wb_series(log, |w| w.pelvis_ref[2]),
                ));
            }
            Panel {
                y_desc: format!("{a} [m]"),
                series: s,
            }
        })
        .collect();
    plot_time_panels(log, path, "CoM tracking", panels)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory under the system temp dir, removed when the guard drops.
    fn test_dir(name: &str) -> tempfile::TempDir {
        tempfile::Builder::new()
            .prefix(&format!("runtime-report-test-{name}-"))
            .tempdir()
            .expect("create test dir")
    }

    /// 6 s at 1 kHz: CoM on a circle, one obstacle sweeping in -y (present 1..5 s), stepping from
    /// 2 s to 4 s with footholds, a solve every 5 ticks.
    fn synthetic_log() -> RunLog {
        let dt = 1e-3;
        let n = 6000;
        let obstacle_at = |t: f64| {
            if (1.0..5.0).contains(&t) {
                [0.1, 1.0 - 0.5 * (t - 1.0)]
            } else {
                [f64::NAN; 2]
            }
        };
        let radius = 0.15;
        let records = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                let w = 0.9 * std::f64::consts::TAU / 6.0;
                let com = [-0.3 + 0.3 * (w * t).cos(), 0.3 * (w * t).sin()];
                let vel = [-0.3 * w * (w * t).sin(), 0.3 * w * (w * t).cos()];
                let obs = obstacle_at(t);
                let clearance = if obs[0].is_finite() {
                    (com[0] - obs[0]).hypot(com[1] - obs[1]) - radius
                } else {
                    f64::INFINITY
                };
                let stepping = (2.0..4.0).contains(&t);
                TickRecord {
                    t_s: t,
                    mode: if stepping { Mode::Step } else { Mode::Stand },
                    com_in_world: com,
                    com_vel_in_world: vel,
                    com_ctrl: [com[0] + 0.001, com[1]],
                    com_vel_ctrl: vel,
                    cop_in_world: com,
                    cmd_vel: [if t < 3.0 { 0.0 } else { -0.2 }, 0.1],
                    left_foot_in_world: [com[0], com[1] + 0.1],
                    right_foot_in_world: [com[0], com[1] - 0.1],
                    stance: if stepping {
                        Some(if ((t * 2.5) as usize).is_multiple_of(2) {
                            Side::Left
                        } else {
                            Side::Right
                        })
                    } else {
                        None
                    },
                    rho_input_m: 0.08 * (-((t - 2.5) / 0.7).powi(2)).exp(),
                    obstacles_in_world: vec![obs],
                    clearance_m: clearance,
                    mpc: (k % 5 == 0).then_some(MpcRecord {
                        solves: 1,
                        failures: 0,
                        fallbacks: u8::from(k % 10 == 0),
                        time_us: 20.0 + (k % 17) as f64,
                        late: false,
                    }),
                    whole_body: None,
                }
            })
            .collect::<Vec<_>>();
        let footholds = (0..12)
            .map(|j| {
                let t = 2.0 + j as f64 * 0.2;
                let side = if j % 2 == 0 { Side::Left } else { Side::Right };
                let r = &records[(t / dt) as usize];
                let pos = match side {
                    Side::Left => r.left_foot_in_world,
                    Side::Right => r.right_foot_in_world,
                };
                Foothold {
                    t_s: t,
                    side,
                    pos_in_world: pos,
                }
            })
            .collect();
        RunLog {
            scenario: "synthetic_circle".into(),
            theta_ub: 0.04,
            theta_lb: 0.001,
            has_plant: true,
            records,
            footholds,
            obstacles: vec![ObstacleInfo {
                radius_m: radius,
                danger_radius_m: 0.4,
            }],
        }
    }

    fn empty_log() -> RunLog {
        RunLog::empty()
    }

    fn assert_png(path: &Path) {
        let bytes = std::fs::read(path).expect("png written");
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{} is not a PNG",
            path.display()
        );
        assert!(
            bytes.len() > 10_000,
            "{} is only {} bytes",
            path.display(),
            bytes.len()
        );
    }

    fn read_csv(dir: &Path, name: &str) -> Vec<Vec<String>> {
        std::fs::read_to_string(dir.join(name))
            .unwrap()
            .lines()
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect()
    }

    #[test]
    fn logs_have_headers_and_one_row_per_record() {
        let log = synthetic_log();
        let dir_tmp = test_dir("csv");
        let dir = dir_tmp.path();
        let written = write_logs(&log, dir).unwrap();
        assert_eq!(written.len(), 3);
        let c = read_csv(dir, "log.csv");
        assert_eq!(
            c[0].join(","),
            "t_s,mode,stance,rho_input_m,com_x,com_y,com_vx,com_vy,cop_x,cop_y,cmd_vx,cmd_vy,\
             left_x,left_y,right_x,right_y,mpc_solves,mpc_failures,mpc_fallbacks,obs0_x,obs0_y"
        );
        assert_eq!(c.len(), 1 + log.records.len());
        assert!(c.iter().all(|r| r.len() == c[0].len()));
        // First tick: standing, a plan, obstacle absent; the controller's CoM, not the plant's.
        assert_eq!(c[1][1], "stand");
        assert_eq!(c[1][2], "double");
        assert_eq!(c[1][16..19], ["1", "0", "1"]);
        assert_eq!(c[1][19..], ["NaN", "NaN"]);
        assert_eq!(c[2][16], "");
        assert_eq!(c[2][4].parse::<f64>().unwrap(), log.records[1].com_ctrl[0]);
        assert!(c[2501][2] == "left" || c[2501][2] == "right");
        // The plant's file: true CoM and clearance.
        let p = read_csv(dir, "plant.csv");
        assert_eq!(p[0].join(","), "t_s,com_x,com_y,com_vx,com_vy,clearance_m");
        assert_eq!(p[1][5], "inf");
        assert_eq!(
            p[2][1].parse::<f64>().unwrap(),
            log.records[1].com_in_world[0]
        );
        // Timing: only there.
        let t = read_csv(dir, "timing.csv");
        assert_eq!(
            t[0].join(","),
            "t_s,mpc_solve_us,mpc_late,osc_us,estimator_us,tick_us"
        );
        assert_eq!(t[1][1], "20");
        assert_eq!(t[2][1], "");
        assert!(!c[0].iter().any(|h| h.ends_with("_us")));
    }

    #[test]
    fn logs_of_a_run_without_plant_have_no_plant_file() {
        let mut log = empty_log();
        log.has_plant = false;
        let dir_tmp = test_dir("csv-empty");
        let dir = dir_tmp.path();
        let written = write_logs(&log, dir).unwrap();
        let names: Vec<_> = written
            .iter()
            .map(|p| p.file_name().unwrap().to_str().unwrap())
            .collect();
        assert_eq!(names, ["log.csv", "timing.csv"]);
        assert_eq!(read_csv(dir, "log.csv").len(), 1);
    }

    #[test]
    fn logs_into_missing_dir_is_io_error() {
        let dir_tmp = test_dir("csv-missing");
        let dir = dir_tmp.path().join("no/such/dir");
        let err = write_logs(&empty_log(), &dir).unwrap_err();
        assert!(matches!(err, ReportError::Io { .. }));
        assert!(err.to_string().contains("log.csv"));
    }

    #[test]
    fn plots_of_synthetic_log_are_pngs() {
        let dir_tmp = test_dir("plots");
        let dir = dir_tmp.path();
        let paths = write_plots(&synthetic_log(), dir).unwrap();
        let names: Vec<_> = paths
            .iter()
            .map(|p| p.file_name().unwrap().to_str().unwrap())
            .collect();
        assert_eq!(names, ["top_down.png", "rho_input.png", "velocity.png"]);
        for p in &paths {
            assert_png(p);
        }
        eprintln!("plots written to {}", dir.display());
    }

    /// 10 s walking forward past two obstacles, one static and one crossing.
    fn walking_log() -> RunLog {
        let mut log = synthetic_log();
        log.scenario = "walk_forward_two_obstacles".into();
        log.records = (0..10_000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let mut r = log.records[k % 6000].clone();
                r.t_s = t;
                r.com_in_world = [t, 0.05 * (t * 9.0).sin() + 0.3 * (-(t - 5.0).powi(2)).exp()];
                r.com_vel_in_world = [1.0 + 0.1 * (t * 9.0).cos(), 0.45 * (t * 9.0).cos()];
                r.cmd_vel = [1.0, 0.0];
                r.obstacles_in_world = vec![
                    [5.0, -0.3],
                    if t > 2.0 {
                        [8.0, 1.5 - 0.4 * (t - 2.0)]
                    } else {
                        [f64::NAN; 2]
                    },
                ];
                r
            })
            .collect();
        log.footholds = (0..28)
            .map(|j| {
                let t = j as f64 * 0.35;
                let side = if j % 2 == 0 { Side::Left } else { Side::Right };
                let dy = if side == Side::Left { 0.12 } else { -0.12 };
                Foothold {
                    t_s: t,
                    side,
                    pos_in_world: [
                        t + 0.1,
                        log.records[(t * 1e3) as usize].com_in_world[1] + dy,
                    ],
                }
            })
            .collect();
        log.obstacles = vec![
            ObstacleInfo {
                radius_m: 0.3,
                danger_radius_m: 0.6,
            },
            ObstacleInfo {
                radius_m: 0.2,
                danger_radius_m: 0.5,
            },
        ];
        log
    }

    /// The synthetic log with whole-body data on every tick but the first (a standing sway).
    fn whole_body_log() -> RunLog {
        let mut log = synthetic_log();
        log.scenario = "whole_body_sway".into();
        log.records.truncate(3000);
        for (k, r) in log.records.iter_mut().enumerate().skip(1) {
            let t = r.t_s;
            let sway = 0.05 * (std::f64::consts::TAU * 0.5 * t).sin();
            let fz = [163.0 + 800.0 * sway, 163.0 - 800.0 * sway];
            let mut osc = [0.0; 12];
            for foot in 0..2 {
                osc[6 * foot + 2] = 0.5 * fz[foot] + 3.0;
                osc[6 * foot + 5] = 0.5 * fz[foot] - 3.0;
            }
            r.whole_body = Some(WholeBodyRecord {
                torques: std::array::from_fn(|m| 20.0 * (m as f64 + 1.0) * (t + m as f64).sin()),
                contact_forces: [[1.0, sway * 10.0, fz[0]], [-1.0, sway * 10.0, fz[1]]],
                osc_contact_forces: osc,
                pelvis_true: [0.0, sway, 0.9, 0.01 * sway, 0.0, 0.0],
                pelvis_est: [0.001, sway + 0.002, 0.899, 0.01 * sway, 0.0, 0.0],
                pelvis_vel_true: [
                    0.0,
                    0.05 * std::f64::consts::PI * (std::f64::consts::PI * t).cos(),
                    0.0,
                ],
                pelvis_vel_est: [
                    0.01,
                    0.05 * std::f64::consts::PI * (std::f64::consts::PI * t).cos() + 0.01,
                    0.0,
                ],
                pelvis_ref: [0.0, sway, 0.9],
                com_true: [0.02, sway * 0.98, 0.85],
                com_ref: [0.02, sway, 0.85],
                speed_trim: [0.0; 2],
                osc_solve_us: 15.0 + (k % 7) as f64,
                estimator_us: 2.0,
                tick_us: 25.0 + (k % 7) as f64,
                osc_status: if k % 1000 == 999 {
                    OscStatus::Inaccurate
                } else {
                    OscStatus::Solved
                },
                safety_mode: Some(cassie_control::supervisor::SafetyMode::Active),
            });
        }
        log
    }

    #[test]
    fn logs_with_whole_body_have_extra_columns() {
        let log = whole_body_log();
        let dir_tmp = test_dir("csv-wb");
        let dir = dir_tmp.path();
        write_logs(&log, dir).unwrap();
        let c = read_csv(dir, "log.csv");
        let header = &c[0];
        assert_eq!(header.len(), 21 + CONTROL_WHOLE_BODY_COLUMNS);
        assert_eq!(header[21], "tau_left_hip_roll");
        assert_eq!(header.last().unwrap(), "safety_mode");
        assert!(c.iter().all(|r| r.len() == header.len()));
        // First record has no whole-body data: empty cells.
        assert!(c[1][21..].iter().all(String::is_empty));
        assert_eq!(c[2][c[2].len() - 2], "solved");
        assert_eq!(c[2].last().unwrap(), "active");
        let col = |h: &[String], name: &str| h.iter().position(|x| x == name).unwrap();
        let wb = log.records[1].whole_body.unwrap();
        assert_eq!(
            c[2][col(header, "pelvis_est_y")].parse::<f64>().unwrap(),
            wb.pelvis_est[1]
        );
        assert_eq!(
            c[2][col(header, "osc_f_right_heel_z")]
                .parse::<f64>()
                .unwrap(),
            wb.osc_contact_forces[11]
        );
        assert_eq!(
            c[2][col(header, "com_ref_y")].parse::<f64>().unwrap(),
            wb.com_ref[1]
        );
        let p = read_csv(dir, "plant.csv");
        assert_eq!(p[0].len(), 6 + PLANT_WHOLE_BODY_COLUMNS);
        assert_eq!(
            p[2][col(&p[0], "grf_right_z")].parse::<f64>().unwrap(),
            wb.contact_forces[1][2]
        );
        assert_eq!(
            p[2][col(&p[0], "com_true_y")].parse::<f64>().unwrap(),
            wb.com_true[1]
        );
        let t = read_csv(dir, "timing.csv");
        assert_eq!(t[2][4].parse::<f64>().unwrap(), wb.estimator_us);
        assert_eq!(t[2][5].parse::<f64>().unwrap(), wb.tick_us);
    }

    #[test]
    fn whole_body_plots_are_written_and_deterministic() {
        let log = whole_body_log();
        let dir_tmp = test_dir("plots-wb");
        let dir = dir_tmp.path();
        let paths = write_plots(&log, dir).unwrap();
        let names: Vec<_> = paths
            .iter()
            .map(|p| p.file_name().unwrap().to_str().unwrap().to_string())
            .collect();
        assert_eq!(
            names,
            [
                "top_down.png",
                "rho_input.png",
                "velocity.png",
                "torques.png",
                "contact_forces.png",
                "pelvis_estimate_position.png",
                "pelvis_estimate_velocity.png",
                "pelvis_estimate_attitude.png",
                "com_tracking.png"
            ]
        );
        for p in &paths {
            assert_png(p);
        }
        let again_tmp = test_dir("plots-wb-again");
        let again = again_tmp.path();
        for (a, b) in paths.iter().zip(write_plots(&log, again).unwrap()) {
            assert_eq!(
                std::fs::read(a).unwrap(),
                std::fs::read(&b).unwrap(),
                "{}",
                b.display()
            );
        }
        eprintln!("plots written to {}", dir.display());
    }

    #[test]
    fn plots_of_walking_log_are_pngs() {
        let dir_tmp = test_dir("plots-walking");
        let dir = dir_tmp.path();
        for p in write_plots(&walking_log(), dir).unwrap() {
            assert_png(&p);
        }
        eprintln!("plots written to {}", dir.display());
    }

    #[test]
    fn plots_of_degenerate_logs_do_not_panic() {
        // Empty log.
        for p in write_plots(&empty_log(), test_dir("plots-empty").path()).unwrap() {
            assert!(std::fs::read(&p).unwrap().starts_with(b"\x89PNG"));
        }
        // A single constant tick, NaN-only obstacle with no info, inf clearance, NaN thresholds.
        let mut log = synthetic_log();
        log.records.truncate(1);
        log.records[0].obstacles_in_world = vec![[f64::NAN; 2], [f64::NAN; 2]];
        log.records[0].rho_input_m = f64::NAN;
        log.footholds.clear();
        log.theta_ub = f64::NAN;
        log.theta_lb = f64::INFINITY;
        log.records.push(log.records[0].clone());
        log.records[1].t_s = f64::NAN;
        log.records[1].com_in_world = [f64::NAN, 1e300];
        log.records[1].mode = Mode::Step;
        for p in write_plots(&log, test_dir("plots-single").path()).unwrap() {
            assert!(std::fs::read(&p).unwrap().starts_with(b"\x89PNG"));
        }
        // Constant series over time, stepping to the end.
        let mut log = synthetic_log();
        for r in &mut log.records {
            r.com_in_world = [1.0, 1.0];
            r.com_vel_in_world = [0.0, 0.0];
            r.cmd_vel = [0.0, 0.0];
            r.rho_input_m = 0.0;
            r.mode = Mode::Step;
        }
        for p in write_plots(&log, test_dir("plots-constant").path()).unwrap() {
            assert_png(&p);
        }
    }

    #[test]
    fn equal_aspect_uses_the_real_plot_area() {
        ensure_font().unwrap();
        let mut buf = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        let area = root.titled("title", (FONT, TITLE_PX)).unwrap();
        let axis = Axis::new((0.0, 1.0), 10);
        let chart = build_chart(&area, axis, axis, Some("x"), "y").unwrap();
        let (w, h) = chart.plotting_area().dim_in_pixel();
        let (pw, ph) = plot_area_px(&area);
        assert!((f64::from(w) - pw).abs() <= 1.0 && (f64::from(h) - ph).abs() <= 1.0);
    }

    #[test]
    fn tick_labels_and_ranges() {
        let fmt = tick_formatter(Axis::new((-0.006, 0.086), 10));
        assert_eq!(fmt(&0.08), "0.08");
        assert_eq!(fmt(&-0.0), "0.00");
        let fmt = tick_formatter(Axis::new((0.0, 5.999), 12));
        assert_eq!((fmt(&1.0), fmt(&1.5)), ("1.0".into(), "1.5".into()));
        assert_eq!(padded_range([2.0, 2.0], 0.1), (1.8, 2.2));
        assert_eq!(padded_range([f64::NAN, f64::INFINITY], 0.1), (0.0, 1.0));
        assert_eq!(compact(0.1 + 0.2), "0.3");
        assert_eq!(compact(0.001), "0.001");
        let segs = finite_segments([(0.0, 0.0), (1.0, f64::NAN), (2.0, 2.0), (3.0, 3.0)]);
        assert_eq!(segs, vec![vec![(0.0, 0.0)], vec![(2.0, 2.0), (3.0, 3.0)]]);
    }

    #[test]
    fn font_error_names_the_fix() {
        let err = ReportError::FontMissing {
            path: PathBuf::from(FONT_CANDIDATES[0]),
            fallbacks: vec![],
        };
        let text = err.to_string();
        assert!(text.contains("DejaVuSans.ttf") && text.contains("cargo xtask setup"));
        assert!(text.contains("fonts-dejavu-core"));
    }

    #[test]
    fn nearest_rank_percentile() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile_nearest_rank(&v, 50.0), 10.0);
        assert_eq!(percentile_nearest_rank(&v, 95.0), 19.0);
        assert_eq!(percentile_nearest_rank(&v, 100.0), 20.0);
        assert_eq!(percentile_nearest_rank(&v, 0.0), 1.0);
        assert_eq!(percentile_nearest_rank(&[3.0, 1.0, 2.0][..1], 50.0), 3.0);
        assert_eq!(percentile_nearest_rank(&[], 50.0), 0.0);
        let odd = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(percentile_nearest_rank(&odd, 50.0), 3.0);
    }

    #[test]
    fn solve_stats_of_logs() {
        let stats = solve_time_stats(&empty_log());
        assert_eq!(
            stats,
            SolveStats {
                count: 0,
                median_us: 0.0,
                p95_us: 0.0,
                max_us: 0.0
            }
        );
        let mut log = synthetic_log();
        log.records.truncate(10);
        for (k, r) in log.records.iter_mut().enumerate() {
            let time = match k {
                0 => Some(f64::NAN),
                1..=4 => None,
                _ => Some(k as f64 * 10.0), // 50, 60, 70, 80, 90
            };
            r.mpc = time.map(|time_us| MpcRecord {
                solves: 1,
                failures: 0,
                fallbacks: 0,
                time_us,
                late: false,
            });
        }
        let stats = solve_time_stats(&log);
        assert_eq!(stats.count, 5);
        assert_eq!(stats.median_us, 70.0);
        assert_eq!(stats.p95_us, 90.0);
        assert_eq!(stats.max_us, 90.0);
        let json = serde_json::to_value(stats).unwrap();
        assert_eq!(json["count"], 5);
    }
}
