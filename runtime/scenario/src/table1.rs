//! Paper Table I: the mode-switch scenario swept over the standing MPC's avoidance weight
//! W_avoid (override `stand.w_avoid`) and the switching threshold theta_ub, W_target 2500.
//!
//! The pure parts live here: the grid, the paper's table, a cell's scenario (built from the
//! parsed base scenario by setting its fields, not by editing its text), the comparison with
//! the paper, and the writers (`table1.csv`, `table1.json`, `table1.png`, one summary per cell).
//! Running the cells needs a simulator and lives in `cassie_sim::table1`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::Serialize;

use crate::log::Mode;
use crate::report::{FONT, ReportError, ensure_font, write_grid_files};
use crate::scenario::{MpcOverride, Scenario, Target};
use crate::summary::{Event, EventKind, Outcome, Summary};
use cassie_support::Tunable;

/// The table's columns: the standing MPC's avoidance weight.
pub const W_AVOID: [f64; 5] = [500.0, 1500.0, 2500.0, 3500.0, 4500.0];
/// The table's rows: the monitor's switching threshold, metres.
pub const THETA_UB: [f64; 4] = [0.01, 0.05, 0.1, 0.2];
/// The standing MPC's target weight in every cell.
pub const W_TARGET: f64 = 2500.0;

use Outcome::{F1Collision as F1, F2BalanceLost as F2, S1StanceAvoid as S1, S2StepAvoid as S2};
/// The paper's Table I, indexed `[theta_ub][w_avoid]` as [`THETA_UB`] x [`W_AVOID`].
pub const PAPER: [[Outcome; 5]; 4] = [
    [F1, S2, S2, S2, S2],
    [F1, S1, S2, S2, S2],
    [F1, S1, S2, S2, S2],
    [F1, S1, F2, F2, F2],
];

/// Tolerance for matching a cell's values to the paper's rows and columns.
const SAME: f64 = 1e-9;

/// The paper's outcome of a cell, if the cell is one of the paper's.
pub fn paper(cell: Cell) -> Option<Outcome> {
    let i = THETA_UB
        .iter()
        .position(|t| (t - cell.theta_ub).abs() < SAME)?;
    let j = W_AVOID
        .iter()
        .position(|w| (w - cell.w_avoid).abs() < SAME)?;
    Some(PAPER[i][j])
}

/// One cell of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Cell {
    pub theta_ub: f64,
    pub w_avoid: f64,
}

impl Cell {
    /// A file-name-safe id, e.g. `theta0.05_w1500`.
    pub fn id(self) -> String {
        format!("theta{}_w{}", self.theta_ub, self.w_avoid)
    }
}

/// The cells of `thetas` x [`W_AVOID`], row by row (theta outer), as the table reads.
pub fn grid(thetas: &[f64]) -> Vec<Cell> {
    thetas
        .iter()
        .flat_map(|&theta_ub| {
            W_AVOID
                .iter()
                .map(move |&w_avoid| Cell { theta_ub, w_avoid })
        })
        .collect()
}

/// A `--theta` list: comma-separated thresholds in (0, 1] m, each once, e.g. `0.01,0.05`.
pub fn parse_thetas(list: &str) -> Result<Vec<f64>, String> {
    crate::scenario::parse_number_list(
        list,
        "theta",
        "0.01,0.05,0.1,0.2",
        |item| format!("theta_ub {item}"),
        "a threshold in (0, 1] m",
        |x| x > 0.0 && x <= 1.0,
    )
}

/// The scenario of one cell: `base` with theta_ub set and the standing MPC's `w_avoid` and
/// `w_target` overridden (any `stand.` override of either in `base` is replaced; an override of
/// both MPCs stays for the stepping MPC and is overridden for the standing one, as overrides
/// apply in order). Errors when theta_ub falls below the base's theta_lb.
pub fn cell_scenario(base: &Scenario, cell: Cell) -> Result<Scenario, String> {
    if !(cell.theta_ub.is_finite() && cell.theta_ub > 0.0 && cell.theta_ub <= 1.0) {
        return Err(format!("theta_ub {} is not in (0, 1] m", cell.theta_ub));
    }
    if cell.theta_ub < base.theta_lb {
        return Err(format!(
            "theta_ub {} is below the scenario's theta_lb {} (hysteresis needs theta_lb <= theta_ub)",
            cell.theta_ub, base.theta_lb
        ));
    }
    if !(cell.w_avoid.is_finite() && cell.w_avoid >= 0.0) {
        return Err(format!("w_avoid {} is not a weight", cell.w_avoid));
    }
    let mut sc = base.clone();
    sc.name = format!(
        "{} theta_ub {} W_avoid {}",
        base.name, cell.theta_ub, cell.w_avoid
    );
    sc.theta_ub = cell.theta_ub;
    let set = [
        (Tunable::AvoidanceSlack, cell.w_avoid),
        (Tunable::TargetPosition, W_TARGET),
    ];
    sc.mpc_overrides
        .retain(|o| !(o.target == Target::Stand && set.iter().any(|(t, _)| *t == o.tunable)));
    for (tunable, value) in set {
        sc.mpc_overrides.push(MpcOverride {
            target: Target::Stand,
            tunable,
            value: [value; 2],
            key: format!("stand.{}", tunable.override_key()),
            // Not written in the file: an error about it is located at the file's start.
            span: 0..0,
        });
    }
    Ok(sc)
}

/// The name serde gives a unit variant (what the JSON files hold), if it is a string.
pub fn serde_name<T: Serialize>(v: &T) -> Option<String> {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => Some(s),
        _ => None,
    }
}

/// The name `summary.json` gives an outcome (`S1_stance_avoid`, ...).
pub fn outcome_name(o: Outcome) -> String {
    serde_name(&o).unwrap_or_else(|| o.code().to_string())
}

/// One line for a run's first failure event (the one that decides F1 / F2).
pub fn describe_event(e: &Event) -> String {
    let t = e.t_s;
    match e.kind {
        EventKind::Collision { obstacle } => {
            format!("collision with obstacle {obstacle} at {t:.3} s")
        }
        EventKind::SupportLeft { cop, centre } => format!(
            "CoP left the support region at {t:.3} s (CoP - centre ({:+.3} {:+.3}) m)",
            cop[0] - centre[0],
            cop[1] - centre[1]
        ),
        EventKind::NonFinite => format!("non-finite state at {t:.3} s"),
        EventKind::Fall { what } => format!("fall ({what}) at {t:.3} s"),
        EventKind::LinkLost => format!("link lost at {t:.3} s"),
    }
}

/// What one cell's run produced, beside the paper's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct CellResult {
    pub theta_ub: f64,
    pub w_avoid: f64,
    pub w_target: f64,
    pub outcome: Outcome,
    /// The paper's outcome (None for a cell outside the paper's grid).
    pub paper: Option<Outcome>,
    #[serde(rename = "match")]
    pub matches: Option<bool>,
    /// The first failure event, if any (it decides F1 / F2).
    pub first_event: Option<String>,
    pub min_clearance_m: Option<f64>,
    pub min_clearance_t_s: Option<f64>,
    pub max_rho_input: f64,
    /// When the robot first switched to stepping.
    pub first_step_t_s: Option<f64>,
    pub mode_switches: usize,
    pub steps_taken: usize,
    pub first_collision_t_s: Option<f64>,
    pub balance_lost_t_s: Option<f64>,
    pub simulated_s: f64,
    pub state_source: &'static str,
    /// Wall-clock time of the run, seconds (the only value that differs between repeated runs).
    pub wall_s: f64,
    /// The run's whole summary (written per cell, not into the table's files).
    #[serde(skip)]
    pub summary: Summary,
}

impl CellResult {
    pub fn new(cell: Cell, summary: Summary, events: &[Event], wall_s: f64) -> Self {
        let paper = paper(cell);
        CellResult {
            theta_ub: cell.theta_ub,
            w_avoid: cell.w_avoid,
            w_target: W_TARGET,
            outcome: summary.outcome,
            paper,
            matches: paper.map(|p| p == summary.outcome),
            first_event: events.first().map(describe_event),
            min_clearance_m: summary.min_clearance_m,
            min_clearance_t_s: summary.min_clearance_t_s,
            max_rho_input: summary.max_rho_input,
            first_step_t_s: summary.first_switch_to(Mode::Step),
            mode_switches: summary.mode_switches.len(),
            steps_taken: summary.steps_taken,
            first_collision_t_s: summary.first_collision_t_s,
            balance_lost_t_s: summary.balance_lost_t_s,
            simulated_s: summary.simulated_s,
            state_source: summary.state_source,
            wall_s,
            summary,
        }
    }

    pub fn cell(&self) -> Cell {
        Cell {
            theta_ub: self.theta_ub,
            w_avoid: self.w_avoid,
        }
    }
}

/// How many cells match the paper, of how many the paper has.
pub fn match_count(results: &[CellResult]) -> (usize, usize) {
    let compared = results.iter().filter(|r| r.matches.is_some()).count();
    let matching = results.iter().filter(|r| r.matches == Some(true)).count();
    (matching, compared)
}

/// One progress line for a finished cell.
pub fn progress_line(r: &CellResult, done: usize, total: usize) -> String {
    let vs = match (r.paper, r.matches) {
        (Some(p), Some(true)) => format!("= paper {}", p.code()),
        (Some(p), _) => format!("paper {} (differs)", p.code()),
        (None, _) => "not in the paper".into(),
    };
    format!(
        "[{done:>2}/{total}] theta_ub {:<5} W_avoid {:>4}: {} {vs} | clearance {} | max rho_input {:.4} m | switches {} (first step {}) | steps {}{} | {:.2} s",
        r.theta_ub,
        r.w_avoid,
        r.outcome.code(),
        r.min_clearance_m
            .map_or("-".into(), |c| format!("{c:.3} m")),
        r.max_rho_input,
        r.mode_switches,
        r.first_step_t_s
            .map_or("-".into(), |t| format!("at {t:.2} s")),
        r.steps_taken,
        r.first_event
            .as_ref()
            .map_or(String::new(), |e| format!(" | {e}")),
        r.wall_s,
    )
}

/// The table: ours beside the paper's, rows theta_ub, columns W_avoid; `*` marks a cell that
/// differs from the paper, `-` a cell the paper does not have. Then the match count.
pub fn table_text(results: &[CellResult]) -> String {
    let mut thetas: Vec<f64> = Vec::new();
    for r in results {
        if !thetas.iter().any(|t| (t - r.theta_ub).abs() < SAME) {
            thetas.push(r.theta_ub);
        }
    }
    let find = |th: f64, w: f64| {
        results
            .iter()
            .find(|r| (r.theta_ub - th).abs() < SAME && (r.w_avoid - w).abs() < SAME)
    };
    let cols = W_AVOID.len() * 6;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<18}  {:<cols$}    paper",
        "", "ours (* differs from the paper)"
    );
    let header: String = W_AVOID.iter().map(|w| format!("{w:>6}")).collect();
    let _ = writeln!(s, "{:<18}  {header}    {header}", "theta_ub \\ W_avoid");
    for th in thetas {
        let mut ours = String::new();
        let mut theirs = String::new();
        for w in W_AVOID {
            let cell = Cell {
                theta_ub: th,
                w_avoid: w,
            };
            let p = paper(cell);
            let o = match find(th, w) {
                Some(r) => {
                    let mark = if r.matches == Some(false) { "*" } else { " " };
                    format!("{}{mark}", r.outcome.code())
                }
                None => "  ".into(),
            };
            let _ = write!(ours, "{o:>6}");
            let _ = write!(theirs, "{:>6}", p.map_or("-", |p| p.code()));
        }
        let _ = writeln!(s, "{th:<18}  {ours}    {theirs}");
    }
    let (m, n) = match_count(results);
    let _ = writeln!(s, "matching cells: {m} of {n}");
    s
}

/// What the table's writers produced.
#[derive(Debug, Clone)]
pub struct Written {
    pub csv: PathBuf,
    pub json: PathBuf,
    pub png: PathBuf,
    /// `cells/<id>.json`: each cell's full `summary.json`.
    pub cell_summaries: Vec<PathBuf>,
}

const CSV_HEADER: &str = "theta_ub,w_avoid,w_target,outcome,paper,match,first_event,min_clearance_m,\
min_clearance_t_s,max_rho_input,first_step_t_s,mode_switches,steps_taken,first_collision_t_s,\
balance_lost_t_s,simulated_s,state_source,wall_s";

/// `table1.csv`: one row per cell, outcomes by their `summary.json` names, empty for none.
pub fn csv_text(results: &[CellResult]) -> String {
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| v.to_string());
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    for r in results {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3}",
            r.theta_ub,
            r.w_avoid,
            r.w_target,
            outcome_name(r.outcome),
            r.paper.map_or(String::new(), outcome_name),
            r.matches.map_or(String::new(), |m| m.to_string()),
            // Descriptions hold no commas; keep it so should one ever.
            r.first_event.as_deref().unwrap_or("").replace(',', ";"),
            opt(r.min_clearance_m),
            opt(r.min_clearance_t_s),
            r.max_rho_input,
            opt(r.first_step_t_s),
            r.mode_switches,
            r.steps_taken,
            opt(r.first_collision_t_s),
            opt(r.balance_lost_t_s),
            r.simulated_s,
            r.state_source,
            r.wall_s,
        );
    }
    s
}

/// Writes `table1.csv`, `table1.json` (a list of cells), `table1.png` and `cells/<id>.json`
/// (each cell's summary) into `dir` (created if missing). `title` heads the picture.
pub fn write_outputs(
    dir: &Path,
    results: &[CellResult],
    title: &str,
) -> Result<Written, ReportError> {
    let (csv, json, cell_summaries) = write_grid_files(
        dir,
        "table1",
        &csv_text(results),
        results,
        "cells",
        results.iter().map(|r| (r.cell().id(), &r.summary)),
    )?;
    let png = dir.join("table1.png");
    write_png(&png, results, title)?;
    Ok(Written {
        csv,
        json,
        png,
        cell_summaries,
    })
}

// ------------------------------------------------------------------------------------------------
// Heat map
// ------------------------------------------------------------------------------------------------

const PNG_WIDTH: u32 = 1400;
const TITLE_PX: u32 = 28;
const PANEL_TITLE_PX: u32 = 24;
const LABEL_PX: u32 = 20;
const CODE_PX: u32 = 30;
const CELL_W: i32 = 110;
const CELL_H: i32 = 80;
/// Width of the theta_ub labels left of each panel's grid.
const ROW_LABEL_W: i32 = 110;
const MISMATCH: RGBColor = RGBColor(20, 20, 20);
const ABSENT: RGBColor = RGBColor(235, 235, 235);

/// Fill colour of an outcome: failures warm, successes green/blue.
fn outcome_color(o: Outcome) -> RGBColor {
    match o {
        Outcome::F1Collision => RGBColor(214, 39, 40),
        Outcome::F2BalanceLost => RGBColor(255, 150, 60),
        Outcome::S1StanceAvoid => RGBColor(110, 170, 230),
        Outcome::S2StepAvoid => RGBColor(90, 190, 100),
        Outcome::OkNoObstacle | Outcome::Incomplete => RGBColor(180, 180, 180),
    }
}

/// `table1.png`: two panels, ours and the paper's, rows theta_ub (top: smallest) and columns
/// W_avoid, each cell coloured by outcome and labelled with its code; a cell that differs from
/// the paper has a thick black frame (in both panels) and a `≠` beside the code in ours.
pub fn write_png(path: &Path, results: &[CellResult], title: &str) -> Result<(), ReportError> {
    ensure_font()?;
    draw_png(path, results, title).map_err(|e| ReportError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

fn draw_png(
    path: &Path,
    results: &[CellResult],
    title: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut thetas: Vec<f64> = Vec::new();
    for r in results {
        if !thetas.iter().any(|t| (t - r.theta_ub).abs() < SAME) {
            thetas.push(r.theta_ub);
        }
    }
    thetas.sort_by(f64::total_cmp);
    let rows = thetas.len().max(1) as i32;
    let top = 170;
    let legend_h = 90;
    let height = (top + rows * CELL_H + legend_h) as u32;
    let root = BitMapBackend::new(path, (PNG_WIDTH, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let centred =
        |px: u32| TextStyle::from((FONT, px).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    let left =
        |px: u32| TextStyle::from((FONT, px).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    root.draw(&Text::new(
        title.to_string(),
        (PNG_WIDTH as i32 / 2, 24),
        centred(TITLE_PX),
    ))?;
    let (m, n) = match_count(results);
    root.draw(&Text::new(
        format!(
            "{m} of {n} cells as in the paper; a black frame marks a cell that differs (W_target {W_TARGET})"
        ),
        (PNG_WIDTH as i32 / 2, 56),
        centred(LABEL_PX),
    ))?;
    let grid_w = CELL_W * W_AVOID.len() as i32;
    let panel_w = PNG_WIDTH as i32 / 2;
    let find = |th: f64, w: f64| {
        results
            .iter()
            .find(|r| (r.theta_ub - th).abs() < SAME && (r.w_avoid - w).abs() < SAME)
    };
    for (panel, name) in ["ours", "paper (Table I)"].iter().enumerate() {
        let x0 = panel as i32 * panel_w + ROW_LABEL_W;
        root.draw(&Text::new(
            name.to_string(),
            (x0 + grid_w / 2, top - 72),
            centred(PANEL_TITLE_PX),
        ))?;
        root.draw(&Text::new(
            "W_avoid".to_string(),
            (x0 + grid_w / 2, top - 44),
            centred(LABEL_PX),
        ))?;
        root.draw(&Text::new(
            "θ_ub (m)".to_string(),
            (x0 - ROW_LABEL_W / 2, top - 18),
            centred(LABEL_PX),
        ))?;
        for (j, w) in W_AVOID.iter().enumerate() {
            root.draw(&Text::new(
                format!("{w}"),
                (x0 + j as i32 * CELL_W + CELL_W / 2, top - 18),
                centred(LABEL_PX),
            ))?;
        }
        for (i, &th) in thetas.iter().enumerate() {
            let y = top + i as i32 * CELL_H;
            root.draw(&Text::new(
                format!("{th}"),
                (x0 - ROW_LABEL_W / 2, y + CELL_H / 2),
                centred(LABEL_PX),
            ))?;
            for (j, &w) in W_AVOID.iter().enumerate() {
                let x = x0 + j as i32 * CELL_W;
                let r = find(th, w);
                let p = paper(Cell {
                    theta_ub: th,
                    w_avoid: w,
                });
                let shown = if panel == 0 { r.map(|r| r.outcome) } else { p };
                let fill = shown.map_or(ABSENT, outcome_color);
                root.draw(&Rectangle::new(
                    [(x + 2, y + 2), (x + CELL_W - 2, y + CELL_H - 2)],
                    fill.filled(),
                ))?;
                let differs = r.is_some_and(|r| r.matches == Some(false));
                if differs {
                    root.draw(&Rectangle::new(
                        [(x + 3, y + 3), (x + CELL_W - 3, y + CELL_H - 3)],
                        MISMATCH.stroke_width(5),
                    ))?;
                }
                let label = match shown {
                    Some(o) if differs && panel == 0 => format!("{} ≠", o.code()),
                    Some(o) => o.code().to_string(),
                    None => "-".into(),
                };
                root.draw(&Text::new(
                    label,
                    (x + CELL_W / 2, y + CELL_H / 2),
                    centred(CODE_PX),
                ))?;
            }
        }
    }
    // Legend.
    let legend = [
        Outcome::F1Collision,
        Outcome::F2BalanceLost,
        Outcome::S1StanceAvoid,
        Outcome::S2StepAvoid,
    ];
    let y = top + rows * CELL_H + legend_h / 2;
    let item_w = PNG_WIDTH as i32 / legend.len() as i32;
    for (k, o) in legend.iter().enumerate() {
        let x = k as i32 * item_w + 60;
        root.draw(&Rectangle::new(
            [(x, y - 14), (x + 28, y + 14)],
            outcome_color(*o).filled(),
        ))?;
        root.draw(&Text::new(outcome_name(*o), (x + 40, y), left(LABEL_PX)))?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Scenario {
        let p =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../specs/scenarios/mode_switch.toml");
        Scenario::load(&p).unwrap_or_else(|e| panic!("{e:?}"))
    }

    #[test]
    fn grid_is_the_papers() {
        let g = grid(&THETA_UB);
        assert_eq!(g.len(), 20);
        assert_eq!(
            g[6],
            Cell {
                theta_ub: 0.05,
                w_avoid: 1500.0
            }
        );
        assert_eq!(paper(g[6]), Some(Outcome::S1StanceAvoid));
        assert_eq!(paper(g[17]), Some(Outcome::F2BalanceLost));
        assert_eq!(
            paper(Cell {
                theta_ub: 0.03,
                w_avoid: 500.0
            }),
            None
        );
    }

    #[test]
    fn cell_scenario_sets_fields_and_overrides() {
        let b = base();
        let c = Cell {
            theta_ub: 0.2,
            w_avoid: 3500.0,
        };
        let sc = cell_scenario(&b, c).unwrap();
        assert_eq!(sc.theta_ub, 0.2);
        assert_eq!(sc.theta_lb, b.theta_lb);
        let stand: Vec<_> = sc
            .mpc_overrides
            .iter()
            .filter(|o| o.target == Target::Stand)
            .map(|o| (o.tunable, o.value[0]))
            .collect();
        assert!(stand.contains(&(Tunable::AvoidanceSlack, 3500.0)));
        assert!(stand.contains(&(Tunable::TargetPosition, W_TARGET)));
        // Applied twice: still one override of each.
        let again = cell_scenario(&sc, c).unwrap();
        assert_eq!(again.mpc_overrides.len(), sc.mpc_overrides.len());
        // The planner accepts them (both are tunable in the compiled standing MPC).
        assert!(sc.planner_config().overrides.len() >= 2);
        let err = cell_scenario(
            &b,
            Cell {
                theta_ub: 0.0005,
                w_avoid: 500.0,
            },
        )
        .unwrap_err();
        assert!(err.contains("theta_lb"), "{err}");
    }

    #[test]
    fn theta_lists() {
        assert_eq!(parse_thetas("0.01, 0.05").unwrap(), vec![0.01, 0.05]);
        for bad in ["", "0.01,x", "0", "-0.1", "2", "nan", "0.05,0.05"] {
            assert!(parse_thetas(bad).is_err(), "{bad}");
        }
        assert!(parse_thetas("abc").unwrap_err().contains("`abc`"));
    }

    #[test]
    fn outcome_names_are_the_summarys() {
        assert_eq!(outcome_name(Outcome::S1StanceAvoid), "S1_stance_avoid");
        assert_eq!(outcome_name(Outcome::F2BalanceLost), "F2_balance_lost");
    }
}
