//! Scenario files: what to run (duration, backend, command, obstacles, overrides).
//!
//! Parsed with serde (unknown keys rejected) and validated with spans, so each mistake is
//! reported as `file:line:column: message` with what is allowed.

use cassie_control::command::{MAX_SCHEDULE, VelocitySchedule};
pub use cassie_control::controller::{MpcVelocity, StateSource, Sway};
use cassie_control::obstacles::{MAX_TRACKS, ObstacleTrack, Tracks};
pub use cassie_control::planner::{LateralReference, Linearization, SolverChoice};
use cassie_control::planner::{MpcOverride as ControlOverride, OverrideTarget, PlannerConfig};
use cassie_control::{ControllerConfig, Mode, MpcSchedule, PlannerError};
use cassie_support::Tunable;
use cassie_support::diag::{
    Checker, Interval, LocatedError, LocatedErrors, SourceFile, parse_toml,
};
use serde::Deserialize;
use serde_spanned::Spanned;
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Spanned<String>,
    duration_s: Spanned<f64>,
    backend: Spanned<String>,
    #[serde(default)]
    start_mode: Option<Spanned<String>>,
    command: Spanned<RawCommand>,
    #[serde(default)]
    obstacle: Vec<Spanned<RawObstacle>>,
    #[serde(default)]
    overrides: BTreeMap<String, Spanned<toml::Value>>,
    #[serde(default)]
    planner: Option<Spanned<RawPlanner>>,
    #[serde(default)]
    mujoco: Option<Spanned<RawMujoco>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMujoco {
    model: Option<Spanned<String>>,
    state: Option<Spanned<String>>,
    pelvis_height_m: Option<Spanned<f64>>,
    mpc_velocity: Option<Spanned<String>>,
    robot_io: Option<Spanned<String>>,
    sensor_seed: Option<Spanned<i64>>,
    #[serde(default)]
    push: Vec<Spanned<RawPush>>,
    sway: Option<Spanned<RawSway>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPush {
    t_s: Spanned<f64>,
    duration_s: Spanned<f64>,
    force_n: Spanned<[f64; 3]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSway {
    amplitude_m: Spanned<f64>,
    frequency_hz: Spanned<f64>,
    axis: Spanned<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCommand {
    kind: Spanned<String>,
    velocity: Option<Spanned<[f64; 2]>>,
    target: Option<Spanned<[f64; 2]>>,
    #[serde(default)]
    schedule: Vec<Spanned<RawScheduleEntry>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScheduleEntry {
    t_s: Spanned<f64>,
    velocity: Spanned<[f64; 2]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacle {
    position: Spanned<[f64; 2]>,
    #[serde(default)]
    velocity: Option<Spanned<[f64; 2]>>,
    radius: Spanned<f64>,
    danger_radius: Spanned<f64>,
    appear_s: Option<Spanned<f64>>,
    vanish_s: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlanner {
    linearization: Option<Spanned<String>>,
    solver: Option<Spanned<String>>,
    switch_hold_solves: Option<Spanned<i64>>,
    return_hold_solves: Option<Spanned<i64>>,
    stepping: Option<Spanned<bool>>,
    return_to_stand: Option<Spanned<bool>>,
    lateral_reference: Option<Spanned<String>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Lipm,
    Mujoco,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartMode {
    Stand,
    Step,
}

/// What the user asks the robot to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Stay at the start position.
    Hold,
    /// Walk with a CoM velocity (world frame, m/s), optionally changing over time.
    Velocity {
        velocity: [f64; 2],
        schedule: Vec<(f64, [f64; 2])>,
    },
    /// Go to a world position and stay there.
    Target { target: [f64; 2] },
}

impl Command {
    /// Commanded velocity at time `t_s` (zero for hold/target).
    pub fn velocity_at(&self, t_s: f64) -> [f64; 2] {
        match self {
            Command::Velocity { velocity, schedule } => schedule
                .iter()
                .rev()
                .find(|(t, _)| *t <= t_s)
                .map_or(*velocity, |(_, v)| *v),
            _ => [0.0, 0.0],
        }
    }
}

/// A disc obstacle moving at constant velocity while present.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    pub position: [f64; 2],
    pub velocity: [f64; 2],
    pub radius_m: f64,
    pub danger_radius_m: f64,
    pub appear_s: f64,
    pub vanish_s: f64,
}

impl Obstacle {
    pub fn present_at(&self, t_s: f64) -> bool {
        t_s >= self.appear_s && t_s < self.vanish_s
    }
    /// Centre at time `t_s` (extrapolated; presence is checked separately).
    pub fn centre_at(&self, t_s: f64) -> [f64; 2] {
        [
            self.position[0] + self.velocity[0] * t_s,
            self.position[1] + self.velocity[1] * t_s,
        ]
    }
}

/// What the simulated robot reports and how it takes torques (`[mujoco] robot_io`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotIo {
    /// Exact MuJoCo joint positions and velocities, IMU readings, torques applied at once
    /// (clamped to the motors' range), still through Cassie's packets.
    Ideal,
    /// What Cassie's hardware interface gives, as Agility's simulator models it: quantised
    /// encoders and the drives' and joints' velocity filters, safe torque off, the
    /// speed-dependent motor torque limit, and a 3 ms torque delay.
    Cassie,
}

impl RobotIo {
    pub fn as_str(self) -> &'static str {
        match self {
            RobotIo::Ideal => "ideal",
            RobotIo::Cassie => "cassie",
        }
    }
}

/// An external force on the pelvis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Push {
    pub t_s: f64,
    pub duration_s: f64,
    pub force_n: [f64; 3],
}

/// Options of the MuJoCo backend (`[mujoco]`).
#[derive(Debug, Clone, PartialEq)]
pub struct MujocoOptions {
    /// Scene file; `None`: the vendored `assets/agility_cassie/scene.xml`.
    pub model: Option<String>,
    pub state: StateSource,
    /// Commanded pelvis height while standing.
    pub pelvis_height_m: f64,
    pub pushes: Vec<Push>,
    pub sway: Option<Sway>,
    pub mpc_velocity: MpcVelocity,
    /// The simulated robot's interface: `cassie` (what the robot gives, the default) unless the
    /// file says `ideal`.
    pub robot_io: RobotIo,
    /// The file set `robot_io` (the simulator server's own default is `cassie`).
    pub robot_io_given: bool,
    /// Seed of the simulated sensors' random errors (the IMU's, on the `cassie` interface).
    pub sensor_seed: u64,
}

pub use cassie_control::controller::DEFAULT_PELVIS_HEIGHT_M;

impl Default for MujocoOptions {
    fn default() -> Self {
        MujocoOptions {
            model: None,
            state: StateSource::Estimated,
            pelvis_height_m: DEFAULT_PELVIS_HEIGHT_M,
            pushes: Vec::new(),
            sway: None,
            mpc_velocity: MpcVelocity::Com,
            robot_io: RobotIo::Cassie,
            robot_io_given: false,
            sensor_seed: 1,
        }
    }
}

/// Which MPC an override applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    Both,
    Stand,
    Step,
}

/// One weight/constant override of a generated MPC.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcOverride {
    pub target: Target,
    pub tunable: Tunable,
    pub value: [f64; 2],
    /// Where it was written, for errors raised later (e.g. not tunable in the compiled spec).
    pub key: String,
    pub span: Range<usize>,
}

#[derive(Debug, Clone)]
pub struct Scenario {
    pub file: String,
    pub name: String,
    pub duration_s: f64,
    pub backend: Backend,
    pub start_mode: StartMode,
    pub command: Command,
    pub obstacles: Vec<Obstacle>,
    pub theta_ub: f64,
    pub theta_lb: f64,
    pub mpc_overrides: Vec<MpcOverride>,
    pub linearization: Linearization,
    pub solver: SolverChoice,
    /// Consecutive monitor solves above theta_ub before stepping starts.
    pub switch_hold_solves: usize,
    /// Consecutive monitor solves below theta_lb before standing resumes (at a step boundary).
    pub return_hold_solves: usize,
    /// `[planner] stepping = false`: stance only (the monitor still reports rho_input, but the
    /// planner never switches to stepping), as in the paper's stance-avoidance hardware runs.
    pub allow_stepping: bool,
    /// `[planner] return_to_stand = false`: once stepping, keep stepping (the user's "step in
    /// place" command; the monitor still reports rho_input).
    pub allow_return_to_stand: bool,
    /// `[planner] lateral_reference`: "line" (default) or "periodic_gait".
    pub lateral_reference: LateralReference,
    /// `[mujoco]` options (defaults when absent; only used by backend `mujoco`).
    pub mujoco: MujocoOptions,
    /// Kept to locate errors found after parsing.
    pub source: SourceFile,
}

pub use cassie_control::planner::{DEFAULT_THETA_LB, DEFAULT_THETA_UB};

impl Scenario {
    pub fn load(path: &Path) -> Result<Scenario, LocatedErrors> {
        let name = path.display().to_string();
        let src = SourceFile::read(path, &name)?;
        Self::parse(src)
    }

    pub fn parse(src: SourceFile) -> Result<Scenario, LocatedErrors> {
        let raw: RawScenario = parse_toml(&src)?;
        let mut c = Checker::new(&src);
        let sc = validate(&mut c, raw);
        c.finish(sc)
    }

    /// An error located at an override, for checks that need the compiled MPCs.
    pub fn error_at(&self, span: Range<usize>, message: String, expected: String) -> LocatedError {
        self.source.error(span, message, Some(expected))
    }

    /// The command as the controller takes it (fixed size; the parser bounds the schedule).
    pub fn control_command(&self) -> cassie_control::Command {
        match &self.command {
            Command::Hold => cassie_control::Command::Hold,
            Command::Target { target } => cassie_control::Command::Target(*target),
            Command::Velocity { velocity, schedule } => cassie_control::Command::Velocity(
                VelocitySchedule::new(*velocity, schedule)
                    .unwrap_or_else(|_| VelocitySchedule::constant(*velocity)),
            ),
        }
    }

    /// The obstacles present at `t_s`, as tracks (centre and velocity now).
    pub fn tracks_at(&self, t_s: f64, out: &mut Tracks) {
        out.clear();
        for o in self.obstacles.iter().filter(|o| o.present_at(t_s)) {
            out.push(ObstacleTrack {
                position: o.centre_at(t_s),
                velocity: o.velocity,
                radius_m: o.radius_m,
                danger_radius_m: o.danger_radius_m,
            });
        }
    }

    /// The planner's configuration.
    pub fn planner_config(&self) -> PlannerConfig {
        PlannerConfig {
            solver: self.solver,
            start_mode: match self.start_mode {
                StartMode::Stand => Mode::Stand,
                StartMode::Step => Mode::Step,
            },
            linearization: self.linearization,
            theta_ub: self.theta_ub,
            theta_lb: self.theta_lb,
            switch_hold_solves: self.switch_hold_solves,
            return_hold_solves: self.return_hold_solves,
            allow_stepping: self.allow_stepping,
            allow_return_to_stand: self.allow_return_to_stand,
            lateral_reference: self.lateral_reference,
            overrides: self
                .mpc_overrides
                .iter()
                .map(|o| ControlOverride {
                    target: match o.target {
                        Target::Both => OverrideTarget::Both,
                        Target::Stand => OverrideTarget::Stand,
                        Target::Step => OverrideTarget::Step,
                    },
                    tunable: o.tunable,
                    value: o.value,
                })
                .collect(),
            ..PlannerConfig::default()
        }
    }

    /// The whole-body controller's configuration, with the MPC adopted on `schedule` (and the
    /// robot's solve budgets when that is real time).
    pub fn controller_config(&self, schedule: MpcSchedule) -> ControllerConfig {
        ControllerConfig {
            planner: self.planner_config(),
            state: self.mujoco.state,
            pelvis_height_m: self.mujoco.pelvis_height_m,
            mpc_velocity: self.mujoco.mpc_velocity,
            sway: self.mujoco.sway,
            mpc_schedule: schedule,
            cassie_drives: self.mujoco.robot_io == RobotIo::Cassie,
            ..ControllerConfig::default()
        }
        .with_schedule_budgets()
    }

    /// A planner error, with overrides of non-tunable quantities located in this file.
    pub fn locate_planner_error(&self, e: PlannerError) -> ScenarioError {
        match e {
            PlannerError::NotTunable(list) => {
                let mut errors: Vec<LocatedError> = list
                    .iter()
                    .map(|n| {
                        let o = self.mpc_overrides.get(n.override_index);
                        self.error_at(
                            o.map_or(0..0, |o| o.span.clone()),
                            format!(
                                "`{}` is not tunable in the compiled MPC `{}`",
                                o.map_or(n.key, |o| o.key.as_str()),
                                n.mpc
                            ),
                            format!(
                                "mark `{}` tunable = true in {} and rebuild",
                                n.spec_key, n.spec_path
                            ),
                        )
                    })
                    .collect();
                errors.dedup_by(|a, b| a.message == b.message);
                ScenarioError::Input(LocatedErrors { errors })
            }
            PlannerError::Solver(e) => ScenarioError::Setup(e.to_string()),
        }
    }
}

/// A scenario that cannot run: a located input error, or a failure to set up its solvers.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum ScenarioError {
    #[error(transparent)]
    #[diagnostic(transparent)]
    Input(#[from] LocatedErrors),
    #[error("solver setup failed: {0}")]
    Setup(String),
}

/// A velocity or target coordinate: |value| in m/s or m.
const MAX_SPEED_MPS: f64 = 3.0;
const MAX_DISTANCE_M: f64 = 100.0;
/// Any time in a scenario.
const TIME_S: Interval = Interval::closed(0.0, 3600.0);

/// The rules, one phase per table; each reports its own errors and returns usable values
/// (defaults where a value was bad) so that later phases are still checked.
fn validate(c: &mut Checker, raw: RawScenario) -> Scenario {
    let name = raw.name.get_ref().clone();
    if name.trim().is_empty() {
        c.err(raw.name.span(), "empty scenario name", "a non-empty name");
    }
    let duration_s = c.number(
        "duration_s",
        &raw.duration_s,
        Interval::closed(0.01, 3600.0),
    );
    let backend = c.choice(
        &raw.backend,
        "backend",
        "\"lipm\" or \"mujoco\"",
        &[("lipm", Backend::Lipm), ("mujoco", Backend::Mujoco)],
    );
    let start_mode = match &raw.start_mode {
        None => StartMode::Stand,
        Some(m) => c.choice(
            m,
            "start_mode",
            "\"stand\" or \"step\"",
            &[("stand", StartMode::Stand), ("step", StartMode::Step)],
        ),
    };
    let command = command(c, &raw.command);
    let obstacles = obstacles(c, &raw.obstacle);
    let o = overrides(c, &raw.overrides);
    let p = raw
        .planner
        .as_ref()
        .map_or_else(PlannerOptions::default, |p| planner(c, p.get_ref()));
    let mujoco = match &raw.mujoco {
        None => MujocoOptions::default(),
        Some(m) => mujoco(c, m.get_ref()),
    };
    Scenario {
        file: c.source().name.clone(),
        name,
        duration_s,
        backend,
        start_mode,
        command,
        obstacles,
        theta_ub: o.theta_ub,
        theta_lb: o.theta_lb,
        mpc_overrides: o.mpc,
        linearization: p.linearization,
        solver: p.solver,
        switch_hold_solves: p.switch_hold_solves,
        return_hold_solves: p.return_hold_solves,
        allow_stepping: p.allow_stepping,
        allow_return_to_stand: p.allow_return_to_stand,
        lateral_reference: p.lateral_reference,
        mujoco,
        source: c.source().clone(),
    }
}

/// `[command]`: hold, a velocity (with its schedule) or a target.
fn command(c: &mut Checker, raw: &Spanned<RawCommand>) -> Command {
    let k = raw.get_ref();
    let command = match k.kind.get_ref().as_str() {
        "hold" => Command::Hold,
        "velocity" => {
            let velocity = match &k.velocity {
                Some(v) => c.pair("command.velocity", v, Interval::symmetric(MAX_SPEED_MPS)),
                None => {
                    c.err(
                        raw.span(),
                        "kind = \"velocity\" needs `velocity`",
                        "velocity = [vx, vy] in m/s",
                    );
                    [0.0, 0.0]
                }
            };
            let schedule = schedule(c, &k.schedule);
            Command::Velocity { velocity, schedule }
        }
        "target" => {
            let target = match &k.target {
                Some(t) => c.pair("command.target", t, Interval::symmetric(MAX_DISTANCE_M)),
                None => {
                    c.err(
                        raw.span(),
                        "kind = \"target\" needs `target`",
                        "target = [x, y] in metres",
                    );
                    [0.0, 0.0]
                }
            };
            Command::Target { target }
        }
        other => {
            c.err(
                k.kind.span(),
                format!("unknown command kind `{other}`"),
                "\"hold\", \"velocity\" or \"target\"",
            );
            return Command::Hold;
        }
    };
    if !matches!(command, Command::Velocity { .. }) && !k.schedule.is_empty() {
        c.err(
            raw.span(),
            "`schedule` needs kind = \"velocity\"",
            "no schedule for hold/target",
        );
    }
    command
}

/// A velocity schedule: increasing times, bounded length (the controller's command is fixed-size).
fn schedule(c: &mut Checker, raw: &[Spanned<RawScheduleEntry>]) -> Vec<(f64, [f64; 2])> {
    if raw.len() > MAX_SCHEDULE {
        c.err(
            raw[MAX_SCHEDULE].span(),
            format!("{} schedule entries", raw.len()),
            format!("at most {MAX_SCHEDULE} (the controller's fixed-size command)"),
        );
    }
    let mut schedule = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for e in raw {
        let e = e.get_ref();
        let t = c.number("schedule.t_s", &e.t_s, TIME_S);
        if t <= last_t {
            c.err(
                e.t_s.span(),
                "schedule times must increase",
                "t_s strictly increasing",
            );
        }
        last_t = t;
        let v = c.pair(
            "schedule.velocity",
            &e.velocity,
            Interval::symmetric(MAX_SPEED_MPS),
        );
        schedule.push((t, v));
    }
    schedule
}

/// `[[obstacle]]`: at most as many as the controller tracks.
fn obstacles(c: &mut Checker, raw: &[Spanned<RawObstacle>]) -> Vec<Obstacle> {
    if raw.len() > MAX_TRACKS {
        c.err(
            raw[MAX_TRACKS].span(),
            format!("{} obstacles", raw.len()),
            format!("at most {MAX_TRACKS} (the controller tracks that many at once)"),
        );
    }
    raw.iter().map(|o| obstacle(c, o)).collect()
}

fn obstacle(c: &mut Checker, o: &Spanned<RawObstacle>) -> Obstacle {
    let r = o.get_ref();
    let position = c.pair(
        "obstacle.position",
        &r.position,
        Interval::symmetric(MAX_DISTANCE_M),
    );
    let velocity = r.velocity.as_ref().map_or([0.0, 0.0], |v| {
        c.pair("obstacle.velocity", v, Interval::symmetric(10.0))
    });
    let radius_m = c.number("obstacle.radius", &r.radius, Interval::closed(0.0, 10.0));
    let danger_radius_m = c.number(
        "obstacle.danger_radius",
        &r.danger_radius,
        Interval::closed(0.0, 20.0),
    );
    if danger_radius_m < radius_m {
        c.err(
            r.danger_radius.span(),
            "danger_radius is smaller than radius",
            "danger_radius >= radius",
        );
    }
    let appear_s = r
        .appear_s
        .as_ref()
        .map_or(0.0, |v| c.number("obstacle.appear_s", v, TIME_S));
    let vanish_s = r
        .vanish_s
        .as_ref()
        .map_or(f64::INFINITY, |v| c.number("obstacle.vanish_s", v, TIME_S));
    if vanish_s <= appear_s {
        let span = r.vanish_s.as_ref().map_or(o.span(), |v| v.span());
        c.err(
            span,
            "vanish_s is not after appear_s",
            "vanish_s > appear_s",
        );
    }
    Obstacle {
        position,
        velocity,
        radius_m,
        danger_radius_m,
        appear_s,
        vanish_s,
    }
}

struct Overrides {
    theta_ub: f64,
    theta_lb: f64,
    mpc: Vec<MpcOverride>,
}

/// `[overrides]`: the mode-switch thresholds and MPC weight overrides (for both MPCs, or one in
/// `[overrides.stand]` / `[overrides.step]`).
fn overrides(c: &mut Checker, raw: &BTreeMap<String, Spanned<toml::Value>>) -> Overrides {
    let mut o = Overrides {
        theta_ub: DEFAULT_THETA_UB,
        theta_lb: DEFAULT_THETA_LB,
        mpc: Vec::new(),
    };
    for (key, value) in raw {
        match key.as_str() {
            "theta_ub" | "theta_lb" => {
                let Some(x) = threshold(c, key, value) else {
                    continue;
                };
                if key == "theta_ub" {
                    o.theta_ub = x
                } else {
                    o.theta_lb = x
                }
            }
            "stand" | "step" => {
                let target = if key == "stand" {
                    Target::Stand
                } else {
                    Target::Step
                };
                match value.get_ref() {
                    toml::Value::Table(t) => {
                        for (k, v) in t {
                            let full_key = format!("{key}.{k}");
                            let span = value.span();
                            o.mpc.extend(mpc_override(c, target, &full_key, k, v, span));
                        }
                    }
                    _ => c.err(
                        value.span(),
                        format!("overrides.{key} must be a table"),
                        format!("[overrides.{key}] with weight overrides"),
                    ),
                }
            }
            k => o.mpc.extend(mpc_override(
                c,
                Target::Both,
                k,
                k,
                value.get_ref(),
                value.span(),
            )),
        }
    }
    if o.theta_lb > o.theta_ub {
        let span = raw
            .get("theta_lb")
            .or_else(|| raw.get("theta_ub"))
            .map_or(0..0, |v| v.span());
        c.err(
            span,
            format!(
                "theta_lb = {} exceeds theta_ub = {}",
                o.theta_lb, o.theta_ub
            ),
            "theta_lb <= theta_ub (hysteresis)",
        );
    }
    o
}

/// `theta_ub` / `theta_lb`: a number in [0, 1] m; `None` when it is not a number at all.
fn threshold(c: &mut Checker, key: &str, value: &Spanned<toml::Value>) -> Option<f64> {
    let x = match value.get_ref() {
        toml::Value::Float(f) => *f,
        toml::Value::Integer(i) => *i as f64,
        _ => {
            c.err(
                value.span(),
                format!("{key} must be a number"),
                "a number in [0, 1] (metres)",
            );
            return None;
        }
    };
    if !(x.is_finite() && (0.0..=1.0).contains(&x)) {
        c.err(
            value.span(),
            format!("{key} = {x} is out of range"),
            "a number in [0, 1] (metres)",
        );
    }
    Some(x)
}

/// `[planner]` options, with the defaults of a scenario that has none.
struct PlannerOptions {
    linearization: Linearization,
    solver: SolverChoice,
    switch_hold_solves: usize,
    return_hold_solves: usize,
    allow_stepping: bool,
    allow_return_to_stand: bool,
    lateral_reference: LateralReference,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        Self {
            linearization: Linearization::PreviousPlan,
            solver: SolverChoice::Generated,
            switch_hold_solves: 1,
            return_hold_solves: 1,
            allow_stepping: true,
            allow_return_to_stand: true,
            lateral_reference: LateralReference::Line,
        }
    }
}

fn planner(c: &mut Checker, p: &RawPlanner) -> PlannerOptions {
    let mut o = PlannerOptions::default();
    if let Some(st) = &p.stepping {
        o.allow_stepping = *st.get_ref();
    }
    if let Some(r) = &p.return_to_stand {
        o.allow_return_to_stand = *r.get_ref();
    }
    if let Some(l) = &p.lateral_reference {
        o.lateral_reference = c.choice(
            l,
            "lateral_reference",
            "\"line\" (default) or \"periodic_gait\"",
            &[
                ("line", LateralReference::Line),
                ("periodic_gait", LateralReference::PeriodicGait),
            ],
        );
    }
    if let Some(l) = &p.linearization {
        o.linearization = c.choice(
            l,
            "linearization",
            "\"previous_plan\" or \"current_com\"",
            &[
                ("previous_plan", Linearization::PreviousPlan),
                ("current_com", Linearization::CurrentCom),
            ],
        );
    }
    if let Some(l) = &p.solver {
        o.solver = c.choice(
            l,
            "solver",
            "\"generated\" (default) or \"clarabel\"",
            &[
                ("generated", SolverChoice::Generated),
                ("clarabel", SolverChoice::Clarabel),
            ],
        );
    }
    if let Some(n) = &p.switch_hold_solves {
        o.switch_hold_solves = c.count("planner.switch_hold_solves", n, 1, 1000);
    }
    if let Some(n) = &p.return_hold_solves {
        o.return_hold_solves = c.count("planner.return_hold_solves", n, 1, 1000);
    }
    o
}

/// `[mujoco]`: state source, robot I/O, pushes, sway.
fn mujoco(c: &mut Checker, m: &RawMujoco) -> MujocoOptions {
    let mut o = MujocoOptions {
        model: m.model.as_ref().map(|s| s.get_ref().clone()),
        ..MujocoOptions::default()
    };
    if let Some(st) = &m.state {
        o.state = c.choice(
            st,
            "mujoco.state",
            "\"estimated\" or \"ground_truth\"",
            &StateSource::NAMED,
        );
    }
    if let Some(mv) = &m.mpc_velocity {
        o.mpc_velocity = c.choice(
            mv,
            "mujoco.mpc_velocity",
            "\"com\" (default) or \"angular_momentum\"",
            &[
                ("com", MpcVelocity::Com),
                ("angular_momentum", MpcVelocity::AngularMomentum),
            ],
        );
    }
    if let Some(io) = &m.robot_io {
        o.robot_io_given = true;
        o.robot_io = c.choice(
            io,
            "mujoco.robot_io",
            "\"cassie\" (default: the robot's interface) or \"ideal\" (exact sensors, ideal motors)",
            &[("ideal", RobotIo::Ideal), ("cassie", RobotIo::Cassie)],
        );
    }
    if let Some(n) = &m.sensor_seed {
        o.sensor_seed = c.count("mujoco.sensor_seed", n, 0, u32::MAX as usize) as u64;
    }
    if let Some(h) = &m.pelvis_height_m {
        o.pelvis_height_m = c.number("mujoco.pelvis_height_m", h, Interval::closed(0.6, 1.05));
    }
    for p in &m.push {
        let p = p.get_ref();
        let f = *p.force_n.get_ref();
        if f.iter().any(|x| !x.is_finite() || x.abs() > 2000.0) {
            c.err(
                p.force_n.span(),
                "mujoco.push.force_n is out of range",
                "three finite numbers [fx, fy, fz] in N with |value| <= 2000",
            );
        }
        o.pushes.push(Push {
            t_s: c.number("mujoco.push.t_s", &p.t_s, TIME_S),
            duration_s: c.number(
                "mujoco.push.duration_s",
                &p.duration_s,
                Interval::closed(0.001, 60.0),
            ),
            force_n: f,
        });
    }
    if let Some(sw) = &m.sway {
        let sw = sw.get_ref();
        let axis = c.choice(
            &sw.axis,
            "mujoco.sway.axis",
            "\"x\" or \"y\"",
            &[("x", 0), ("y", 1)],
        );
        o.sway = Some(Sway {
            amplitude_m: c.number(
                "mujoco.sway.amplitude_m",
                &sw.amplitude_m,
                Interval::closed(0.0, 0.1),
            ),
            frequency_hz: c.number(
                "mujoco.sway.frequency_hz",
                &sw.frequency_hz,
                Interval::closed(0.0, 3.0),
            ),
            axis,
        });
    }
    o
}

/// One MPC weight override: a known tunable, a number (or pair) in its range.
fn mpc_override(
    c: &mut Checker,
    target: Target,
    full_key: &str,
    key: &str,
    value: &toml::Value,
    span: Range<usize>,
) -> Option<MpcOverride> {
    let Some(tunable) = Tunable::from_override_key(key) else {
        let mut known: Vec<&str> = Tunable::ALL.iter().map(|t| t.override_key()).collect();
        known.extend([
            "theta_ub",
            "theta_lb",
            "[overrides.stand]",
            "[overrides.step]",
        ]);
        c.err(
            span,
            format!("unknown override `{full_key}`"),
            format!("one of {}", known.join(", ")),
        );
        return None;
    };
    let as_f = |v: &toml::Value| match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    };
    let pair_valued = matches!(tunable, Tunable::UOff | Tunable::StepLength);
    let value = match (value, pair_valued) {
        (toml::Value::Array(a), true) if a.len() == 2 => match (as_f(&a[0]), as_f(&a[1])) {
            (Some(x), Some(y)) => [x, y],
            _ => {
                c.err(span, format!("{full_key} must hold two numbers"), "[x, y]");
                return None;
            }
        },
        (v, false) => match as_f(v) {
            Some(x) => [x, x],
            None => {
                c.err(
                    span,
                    format!("{full_key} must be a number"),
                    "a non-negative number",
                );
                return None;
            }
        },
        _ => {
            c.err(span, format!("{full_key} must be a pair"), "[x, y]");
            return None;
        }
    };
    let hi = match tunable {
        Tunable::UOff | Tunable::CrossMinWidth => 1.0,
        _ => 1e9,
    };
    if value.iter().any(|x| !x.is_finite() || *x < 0.0 || *x > hi) {
        let shown = if pair_valued {
            format!("[{}, {}]", value[0], value[1])
        } else {
            value[0].to_string()
        };
        c.err(
            span,
            format!("{full_key} = {shown} is out of range"),
            format!("values in [0, {hi}]"),
        );
        return None;
    }
    Some(MpcOverride {
        target,
        tunable,
        value,
        key: full_key.to_string(),
        span,
    })
}

/// A command-line list of numbers: comma-separated, each finite, `valid` and given once, in
/// the order given. `name` names the list in errors ("theta", "force"), `one(item)` one of its
/// values ("theta_ub 0.05"), `expected` the valid range; `example` is a valid list.
pub fn parse_number_list(
    list: &str,
    name: &str,
    example: &str,
    one: impl Fn(&str) -> String,
    expected: &str,
    valid: impl Fn(f64) -> bool,
) -> Result<Vec<f64>, String> {
    let mut out: Vec<f64> = Vec::new();
    for item in list.split(',') {
        let item = item.trim();
        let x: f64 = item.parse().map_err(|_| {
            format!("`{item}` in the {name} list is not a number (expected e.g. {example})")
        })?;
        if !(x.is_finite() && valid(x)) {
            return Err(format!(
                "{} is out of range (expected {expected})",
                one(item)
            ));
        }
        if out.contains(&x) {
            return Err(format!("{} is given twice", one(item)));
        }
        out.push(x);
    }
    Ok(out)
}
