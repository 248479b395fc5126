//! The push table: a standing scenario pushed on the pelvis in each horizontal direction with a
//! range of forces, each push one run, and what the robot made of it: recovered in stance,
//! stepped and stood again, still stepping at the end, or fell.
//!
//! The pure parts live here: the grid, a push's scenario (the base scenario with its pushes
//! replaced by one, set as a field, not by editing its text), the outcome of a run, the largest
//! push survived per direction, and the writers (`pushes.csv`, `pushes.json`, `pushes.png`, one
//! summary per push). Running them needs a simulator and lives in `cassie_sim::pushes`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::Serialize;

use crate::log::Mode;
use crate::report::{FONT, ReportError, ensure_font, write_grid_files};
use crate::scenario::{Backend, Push, Scenario};
use crate::summary::{Event, Outcome, Summary};
use crate::table1::{describe_event, outcome_name, serde_name};

/// When each push starts (the robot has settled by then), s.
pub const PUSH_T_S: f64 = 3.0;
/// How long each push lasts, s (the 0.2 s: 50-200 N is 10-40 N s).
pub const PUSH_DURATION_S: f64 = 0.2;
/// The default forces, N.
pub const FORCES_N: [f64; 4] = [50.0, 100.0, 150.0, 200.0];
/// Largest force accepted, N (beyond it the scenario file's own check rejects a push).
const MAX_FORCE_N: f64 = 2000.0;

/// A horizontal push direction, in the world frame (the robot faces +x at the start).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    Forward,
    Backward,
    Left,
    Right,
}

/// Every direction, in the table's row order.
pub const DIRECTIONS: [Direction; 4] = [
    Direction::Forward,
    Direction::Backward,
    Direction::Left,
    Direction::Right,
];

impl Direction {
    pub fn name(self) -> &'static str {
        match self {
            Direction::Forward => "forward",
            Direction::Backward => "backward",
            Direction::Left => "left",
            Direction::Right => "right",
        }
    }

    /// Unit vector of the force (x forward, y left).
    pub fn unit(self) -> [f64; 2] {
        match self {
            Direction::Forward => [1.0, 0.0],
            Direction::Backward => [-1.0, 0.0],
            Direction::Left => [0.0, 1.0],
            Direction::Right => [0.0, -1.0],
        }
    }
}

/// One push of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PushCell {
    pub direction: Direction,
    pub force_n: f64,
}

impl PushCell {
    /// A file-name-safe id, e.g. `left_100N`.
    pub fn id(self) -> String {
        format!("{}_{}N", self.direction.name(), self.force_n)
    }
}

/// The pushes of `directions` x `forces`, direction outer (as the table reads).
pub fn grid(directions: &[Direction], forces: &[f64]) -> Vec<PushCell> {
    directions
        .iter()
        .flat_map(|&direction| {
            forces
                .iter()
                .map(move |&force_n| PushCell { direction, force_n })
        })
        .collect()
}

/// A `--forces` list: comma-separated forces in (0, 2000] N, each once, e.g. `50,100,150`;
/// returned in increasing order.
pub fn parse_forces(list: &str) -> Result<Vec<f64>, String> {
    let mut out = crate::scenario::parse_number_list(
        list,
        "force",
        "50,100,150,200",
        |item| format!("force {item} N"),
        &format!("(0, {MAX_FORCE_N}] N"),
        |x| x > 0.0 && x <= MAX_FORCE_N,
    )?;
    out.sort_by(f64::total_cmp);
    Ok(out)
}

/// A `--directions` list: comma-separated names, each once, e.g. `forward,left`.
pub fn parse_directions(list: &str) -> Result<Vec<Direction>, String> {
    let mut out = Vec::new();
    for item in list.split(',') {
        let item = item.trim();
        let d = DIRECTIONS
            .iter()
            .copied()
            .find(|d| d.name() == item)
            .ok_or_else(|| {
                format!("`{item}` is not a direction (expected forward, backward, left or right)")
            })?;
        if out.contains(&d) {
            return Err(format!("direction {item} is given twice"));
        }
        out.push(d);
    }
    Ok(out)
}

/// The scenario of one push: `base` (a MuJoCo scenario long enough to see the robot settle
/// after the push) with its pushes replaced by this one, at [`PUSH_T_S`] for
/// [`PUSH_DURATION_S`].
pub fn push_scenario(base: &Scenario, cell: PushCell) -> Result<Scenario, String> {
    if base.backend != Backend::Mujoco {
        return Err(
            "pushes act on the MuJoCo Cassie: the base scenario must have backend = \"mujoco\""
                .into(),
        );
    }
    if !(cell.force_n.is_finite() && cell.force_n > 0.0 && cell.force_n <= MAX_FORCE_N) {
        return Err(format!("force {} N is out of range", cell.force_n));
    }
    if base.duration_s < PUSH_T_S + PUSH_DURATION_S + 2.0 {
        return Err(format!(
            "the base scenario runs {} s: a push at {PUSH_T_S} s needs at least {} s to see the robot recover",
            base.duration_s,
            PUSH_T_S + PUSH_DURATION_S + 2.0
        ));
    }
    let mut sc = base.clone();
    sc.name = format!("{} push {}", base.name, cell.id());
    let u = cell.direction.unit();
    sc.mujoco.pushes = vec![Push {
        t_s: PUSH_T_S,
        duration_s: PUSH_DURATION_S,
        force_n: [u[0] * cell.force_n, u[1] * cell.force_n, 0.0],
    }];
    Ok(sc)
}

/// What the robot made of a push.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Recovery {
    /// No step: the CoP within the feet took it.
    Stance,
    /// Stepped, then stood again and was standing at the end.
    SteppedStoodAgain,
    /// Stepped and was still stepping at the end (no fall).
    StillStepping,
    /// Lost its balance (or a collision or a non-finite state ended the run).
    Fell,
}

impl Recovery {
    /// One letter for the table.
    pub fn code(self) -> &'static str {
        match self {
            Recovery::Stance => "S",
            Recovery::SteppedStoodAgain => "T",
            Recovery::StillStepping => "W",
            Recovery::Fell => "F",
        }
    }

    pub fn survived(self) -> bool {
        self != Recovery::Fell
    }

    fn of(summary: &Summary) -> Recovery {
        let failed = matches!(
            summary.outcome,
            Outcome::F1Collision | Outcome::F2BalanceLost | Outcome::Incomplete
        );
        if failed {
            return Recovery::Fell;
        }
        match summary.mode_switches.last() {
            None => Recovery::Stance,
            Some(s) if s.to == Mode::Stand => Recovery::SteppedStoodAgain,
            Some(_) => Recovery::StillStepping,
        }
    }
}

/// What one push's run produced.
#[derive(Debug, Clone, Serialize)]
pub struct PushResult {
    pub direction: Direction,
    pub force_n: f64,
    pub duration_s: f64,
    pub impulse_ns: f64,
    pub recovery: Recovery,
    pub outcome: Outcome,
    pub steps_taken: usize,
    pub mode_switches: usize,
    /// When stepping started.
    pub first_step_t_s: Option<f64>,
    /// When the robot stood again (the last switch, if to standing).
    pub stood_again_t_s: Option<f64>,
    /// From the push's start to standing again, s.
    pub time_to_stand_s: Option<f64>,
    pub max_rho_input: f64,
    pub balance_lost_t_s: Option<f64>,
    /// The first failure event, if any.
    pub first_event: Option<String>,
    pub simulated_s: f64,
    pub state_source: &'static str,
    pub robot_io: Option<&'static str>,
    /// Wall-clock time of the run, seconds (the only value that differs between repeated runs).
    pub wall_s: f64,
    /// The run's whole summary (written per push, not into the table's files).
    #[serde(skip)]
    pub summary: Summary,
}

impl PushResult {
    pub fn new(cell: PushCell, summary: Summary, events: &[Event], wall_s: f64) -> Self {
        let recovery = Recovery::of(&summary);
        // Stood again: the last switch was to standing.
        let stood_again_t_s = summary
            .mode_switches
            .last()
            .filter(|_| recovery == Recovery::SteppedStoodAgain)
            .map(|s| s.t_s);
        PushResult {
            direction: cell.direction,
            force_n: cell.force_n,
            duration_s: PUSH_DURATION_S,
            impulse_ns: cell.force_n * PUSH_DURATION_S,
            recovery,
            outcome: summary.outcome,
            steps_taken: summary.steps_taken,
            mode_switches: summary.mode_switches.len(),
            first_step_t_s: summary.first_switch_to(Mode::Step),
            stood_again_t_s,
            time_to_stand_s: stood_again_t_s.map(|t| t - PUSH_T_S),
            max_rho_input: summary.max_rho_input,
            balance_lost_t_s: summary.balance_lost_t_s,
            first_event: events.first().map(describe_event),
            simulated_s: summary.simulated_s,
            state_source: summary.state_source,
            robot_io: summary.robot_io,
            wall_s,
            summary,
        }
    }

    pub fn cell(&self) -> PushCell {
        PushCell {
            direction: self.direction,
            force_n: self.force_n,
        }
    }
}

/// Per direction: the largest force survived with every smaller force of the grid survived too,
/// and the largest survived at all (they differ where a larger push happened to be survived
/// after a smaller one fell: the loops are chaotic).
pub fn largest_survived(results: &[PushResult], d: Direction) -> (Option<f64>, Option<f64>) {
    let mut mine: Vec<&PushResult> = results.iter().filter(|r| r.direction == d).collect();
    mine.sort_by(|a, b| a.force_n.total_cmp(&b.force_n));
    let contiguous = mine
        .iter()
        .take_while(|r| r.recovery.survived())
        .last()
        .map(|r| r.force_n);
    let any = mine
        .iter()
        .rev()
        .find(|r| r.recovery.survived())
        .map(|r| r.force_n);
    (contiguous, any)
}

/// The directions and forces of `results`, in grid order.
fn axes(results: &[PushResult]) -> (Vec<Direction>, Vec<f64>) {
    let dirs: Vec<Direction> = DIRECTIONS
        .iter()
        .copied()
        .filter(|d| results.iter().any(|r| r.direction == *d))
        .collect();
    let mut forces: Vec<f64> = Vec::new();
    for r in results {
        if !forces.contains(&r.force_n) {
            forces.push(r.force_n);
        }
    }
    forces.sort_by(f64::total_cmp);
    (dirs, forces)
}

fn find(results: &[PushResult], d: Direction, f: f64) -> Option<&PushResult> {
    results.iter().find(|r| r.direction == d && r.force_n == f)
}

/// One progress line for a finished push.
pub fn progress_line(r: &PushResult, done: usize, total: usize) -> String {
    format!(
        "[{done:>2}/{total}] {:<8} {:>5} N ({:>4.1} N s): {:<19} | steps {} | first step {} | stood again {}{} | {:.2} s",
        r.direction.name(),
        r.force_n,
        r.impulse_ns,
        format!("{:?}", r.recovery),
        r.steps_taken,
        r.first_step_t_s
            .map_or("-".into(), |t| format!("at {t:.2} s")),
        r.time_to_stand_s
            .map_or("-".into(), |t| format!("{t:.2} s after the push")),
        r.first_event
            .as_ref()
            .map_or(String::new(), |e| format!(" | {e}")),
        r.wall_s,
    )
}

/// The table: rows direction, columns force; S stance, T stepped and stood again, W still
/// stepping, F fell; then the largest push survived per direction.
pub fn table_text(results: &[PushResult]) -> String {
    let (dirs, forces) = axes(results);
    let mut s = String::new();
    let header: String = forces
        .iter()
        .map(|f| format!("{:>8}", format!("{f} N")))
        .collect();
    let _ = writeln!(s, "{:<10}{header}    largest survived", "");
    for d in dirs {
        let cells: String = forces
            .iter()
            .map(|&f| {
                let c = find(results, d, f).map_or("", |r| r.recovery.code());
                format!("{c:>8}")
            })
            .collect();
        let (contiguous, any) = largest_survived(results, d);
        let best = match (contiguous, any) {
            (Some(c), Some(a)) if a > c => {
                format!("{c} N ({} N s); {a} N once", c * PUSH_DURATION_S)
            }
            (Some(c), _) => format!("{c} N ({} N s)", c * PUSH_DURATION_S),
            (None, Some(a)) => format!("none in order; {a} N once"),
            (None, None) => "none".into(),
        };
        let _ = writeln!(s, "{:<10}{cells}    {best}", d.name());
    }
    let _ = writeln!(
        s,
        "S stance, T stepped and stood again, W still stepping at the end, F fell; pushes {PUSH_DURATION_S} s at {PUSH_T_S} s"
    );
    s
}

/// What the table's writers produced.
#[derive(Debug, Clone)]
pub struct Written {
    pub csv: PathBuf,
    pub json: PathBuf,
    pub png: PathBuf,
    /// `pushes/<id>.json`: each push's full `summary.json`.
    pub summaries: Vec<PathBuf>,
}

const CSV_HEADER: &str = "direction,force_n,duration_s,impulse_ns,recovery,outcome,steps_taken,\
mode_switches,first_step_t_s,stood_again_t_s,time_to_stand_s,max_rho_input,balance_lost_t_s,\
first_event,simulated_s,state_source,robot_io,wall_s";

/// `pushes.csv`: one row per push, empty for none.
pub fn csv_text(results: &[PushResult]) -> String {
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| v.to_string());
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    for r in results {
        let recovery = serde_name(&r.recovery).unwrap_or_default();
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3}",
            r.direction.name(),
            r.force_n,
            r.duration_s,
            r.impulse_ns,
            recovery,
            outcome_name(r.outcome),
            r.steps_taken,
            r.mode_switches,
            opt(r.first_step_t_s),
            opt(r.stood_again_t_s),
            opt(r.time_to_stand_s),
            r.max_rho_input,
            opt(r.balance_lost_t_s),
            r.first_event.as_deref().unwrap_or("").replace(',', ";"),
            r.simulated_s,
            r.state_source,
            r.robot_io.unwrap_or(""),
            r.wall_s,
        );
    }
    s
}

/// Writes `pushes.csv`, `pushes.json` (a list of pushes), `pushes.png` and `pushes/<id>.json`
/// (each push's summary) into `dir` (created if missing). `title` heads the picture.
pub fn write_outputs(
    dir: &Path,
    results: &[PushResult],
    title: &str,
) -> Result<Written, ReportError> {
    let (csv, json, summaries) = write_grid_files(
        dir,
        "pushes",
        &csv_text(results),
        results,
        "pushes",
        results.iter().map(|r| (r.cell().id(), &r.summary)),
    )?;
    let png = dir.join("pushes.png");
    ensure_font()?;
    draw_png(&png, results, title).map_err(|e| ReportError::Plot {
        path: png.clone(),
        message: e.to_string(),
    })?;
    Ok(Written {
        csv,
        json,
        png,
        summaries,
    })
}

fn recovery_color(r: Recovery) -> RGBColor {
    match r {
        Recovery::Stance => RGBColor(110, 170, 230),
        Recovery::SteppedStoodAgain => RGBColor(90, 190, 100),
        Recovery::StillStepping => RGBColor(240, 210, 80),
        Recovery::Fell => RGBColor(214, 39, 40),
    }
}

const CELL_W: i32 = 130;
const CELL_H: i32 = 80;
const ROW_LABEL_W: i32 = 140;

/// `pushes.png`: rows direction, columns force, each cell coloured by what the robot did and
/// labelled with its code, the steps and the time to stand again.
fn draw_png(
    path: &Path,
    results: &[PushResult],
    title: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    let (dirs, forces) = axes(results);
    let width = (ROW_LABEL_W + CELL_W * forces.len().max(4) as i32 + 40) as u32;
    let top = 130;
    let legend_h = 120;
    let height = (top + dirs.len().max(1) as i32 * CELL_H + legend_h) as u32;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let centred =
        |px: u32| TextStyle::from((FONT, px).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    let left =
        |px: u32| TextStyle::from((FONT, px).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    root.draw(&Text::new(
        title.to_string(),
        (width as i32 / 2, 24),
        centred(24),
    ))?;
    root.draw(&Text::new(
        format!("pelvis push for {PUSH_DURATION_S} s at {PUSH_T_S} s; force (impulse)"),
        (width as i32 / 2, 56),
        centred(18),
    ))?;
    let x0 = ROW_LABEL_W;
    for (j, f) in forces.iter().enumerate() {
        root.draw(&Text::new(
            format!("{f} N ({} N s)", f * PUSH_DURATION_S),
            (x0 + j as i32 * CELL_W + CELL_W / 2, top - 20),
            centred(16),
        ))?;
    }
    for (i, &d) in dirs.iter().enumerate() {
        let y = top + i as i32 * CELL_H;
        root.draw(&Text::new(
            d.name().to_string(),
            (x0 / 2, y + CELL_H / 2),
            centred(20),
        ))?;
        for (j, &f) in forces.iter().enumerate() {
            let x = x0 + j as i32 * CELL_W;
            let Some(r) = find(results, d, f) else {
                continue;
            };
            root.draw(&Rectangle::new(
                [(x + 2, y + 2), (x + CELL_W - 2, y + CELL_H - 2)],
                recovery_color(r.recovery).filled(),
            ))?;
            root.draw(&Text::new(
                r.recovery.code().to_string(),
                (x + CELL_W / 2, y + CELL_H / 2 - 12),
                centred(28),
            ))?;
            let detail = match (r.recovery, r.time_to_stand_s) {
                (Recovery::Fell, _) => r
                    .balance_lost_t_s
                    .map_or(String::new(), |t| format!("fell at {t:.1} s")),
                (_, Some(t)) => format!("{} steps, {t:.1} s", r.steps_taken),
                _ => format!("{} steps", r.steps_taken),
            };
            root.draw(&Text::new(
                detail,
                (x + CELL_W / 2, y + CELL_H / 2 + 20),
                centred(15),
            ))?;
        }
    }
    let legend = [
        Recovery::Stance,
        Recovery::SteppedStoodAgain,
        Recovery::StillStepping,
        Recovery::Fell,
    ];
    let names = [
        "S: in stance",
        "T: stepped, stood again",
        "W: still stepping",
        "F: fell",
    ];
    let y = top + dirs.len().max(1) as i32 * CELL_H + 40;
    for (k, (o, name)) in legend.iter().zip(names).enumerate() {
        let x = 30 + (k as i32 % 2) * (width as i32 / 2);
        let yk = y + (k as i32 / 2) * 36;
        root.draw(&Rectangle::new(
            [(x, yk - 12), (x + 24, yk + 12)],
            recovery_color(*o).filled(),
        ))?;
        root.draw(&Text::new(name.to_string(), (x + 34, yk), left(18)))?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Scenario {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../specs/scenarios/mujoco/push_step_lateral.toml");
        Scenario::load(&p).unwrap_or_else(|e| panic!("{e:?}"))
    }

    #[test]
    fn a_push_replaces_the_base_pushes() {
        let b = base();
        let c = PushCell {
            direction: Direction::Backward,
            force_n: 120.0,
        };
        let sc = push_scenario(&b, c).unwrap();
        assert_eq!(sc.mujoco.pushes.len(), 1);
        let p = &sc.mujoco.pushes[0];
        assert_eq!(p.force_n, [-120.0, 0.0, 0.0]);
        assert_eq!((p.t_s, p.duration_s), (PUSH_T_S, PUSH_DURATION_S));
        assert!(sc.name.ends_with("backward_120N"), "{}", sc.name);
        let mut short = b.clone();
        short.duration_s = 4.0;
        assert!(
            push_scenario(&short, c)
                .unwrap_err()
                .contains("needs at least")
        );
        let lipm = Scenario::load(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../specs/scenarios/stand.toml"),
        );
        if let Ok(l) = lipm {
            assert!(push_scenario(&l, c).unwrap_err().contains("mujoco"));
        }
    }

    #[test]
    fn lists_parse_or_say_why_not() {
        assert_eq!(parse_forces("100, 50").unwrap(), vec![50.0, 100.0]);
        for bad in ["", "x", "0", "-5", "3000", "nan", "50,50"] {
            assert!(parse_forces(bad).is_err(), "{bad}");
        }
        assert_eq!(
            parse_directions("left,forward").unwrap(),
            vec![Direction::Left, Direction::Forward]
        );
        assert!(parse_directions("up").unwrap_err().contains("`up`"));
        assert!(parse_directions("left,left").is_err());
        assert_eq!(grid(&DIRECTIONS, &FORCES_N).len(), 16);
    }

    /// A push's result from a run summarised as a real one is: `fell` adds a fall event, and
    /// each switch `(t, to)` is the planner's.
    fn result(d: Direction, f: f64, fell: bool, switches: &[(f64, Mode)]) -> PushResult {
        use crate::log::RunLog;
        use crate::summary::{EventKind, RunResult, SafetyLog, Switch, summarize};
        let log = RunLog::empty();
        let r = RunResult {
            log: log.clone(),
            events: if fell {
                vec![Event {
                    t_s: 4.0,
                    kind: EventKind::Fall { what: "pelvis" },
                }]
            } else {
                vec![]
            },
            switches: switches
                .iter()
                .map(|&(t_s, to)| Switch {
                    t_s,
                    from: if to == Mode::Step {
                        Mode::Stand
                    } else {
                        Mode::Step
                    },
                    to,
                })
                .collect(),
            solves: vec![],
            steps_taken: switches.len(),
            touchdowns: None,
            estimator_rejects: None,
            robot_image: None,
            safety: SafetyLog::default(),
        };
        let stats = crate::stats::solve_time_stats(&log);
        let summary = summarize(&r, 12.0, false, stats);
        let cell = PushCell {
            direction: d,
            force_n: f,
        };
        PushResult::new(cell, summary, &r.events, 0.0)
    }

    #[test]
    fn recovery_and_the_largest_push_survived() {
        use Direction::*;
        let rs = vec![
            result(Left, 50.0, false, &[]),
            result(Left, 100.0, false, &[(3.2, Mode::Step), (4.1, Mode::Stand)]),
            result(Left, 150.0, true, &[(3.1, Mode::Step)]),
            result(Left, 200.0, false, &[(3.1, Mode::Step)]),
            result(Forward, 50.0, true, &[]),
        ];
        let codes: Vec<_> = rs.iter().map(|r| r.recovery.code()).collect();
        assert_eq!(codes, ["S", "T", "F", "W", "F"]);
        assert!((rs[1].time_to_stand_s.unwrap() - 1.1).abs() < 1e-12);
        assert_eq!(rs[3].stood_again_t_s, None);
        assert_eq!(largest_survived(&rs, Left), (Some(100.0), Some(200.0)));
        assert_eq!(largest_survived(&rs, Forward), (None, None));
        let t = table_text(&rs);
        assert!(t.contains("100 N (20 N s); 200 N once"), "{t}");
        let csv = csv_text(&rs);
        assert_eq!(csv.lines().count(), 6);
        assert!(
            csv.contains("left,100,0.2,20,stepped_stood_again,OK_no_obstacle"),
            "{csv}"
        );
    }
}
