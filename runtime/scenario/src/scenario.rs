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
use cassie_support::diag::{LocatedError, LocatedErrors, SourceFile};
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
    /// The simulated robot's interface (in process: `ideal` unless the file says otherwise).
    pub robot_io: RobotIo,
    /// The file set `robot_io` (the simulator server's own default is `cassie`).
    pub robot_io_given: bool,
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
            robot_io: RobotIo::Ideal,
            robot_io_given: false,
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
        let raw: RawScenario = toml::from_str(&src.text).map_err(|e| LocatedErrors {
            errors: vec![src.error(
                e.span().unwrap_or(0..0),
                e.message().trim().to_string(),
                None,
            )],
        })?;
        let mut v = V {
            src: &src,
            errors: Vec::new(),
        };
        let sc = v.scenario(raw);
        if v.errors.is_empty() {
            Ok(sc)
        } else {
            Err(LocatedErrors { errors: v.errors })
        }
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
        }
    }

    /// The whole-body controller's configuration, with the MPC adopted on `schedule`.
    pub fn controller_config(&self, schedule: MpcSchedule) -> ControllerConfig {
        ControllerConfig {
            planner: self.planner_config(),
            state: self.mujoco.state,
            pelvis_height_m: self.mujoco.pelvis_height_m,
            mpc_velocity: self.mujoco.mpc_velocity,
            sway: self.mujoco.sway,
            mpc_schedule: schedule,
            ..ControllerConfig::default()
        }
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

struct V<'a> {
    src: &'a SourceFile,
    errors: Vec<LocatedError>,
}

impl V<'_> {
    fn err(&mut self, span: Range<usize>, msg: impl Into<String>, expected: impl Into<String>) {
        self.errors
            .push(self.src.error(span, msg.into(), Some(expected.into())));
    }

    /// The option a string names, from `(name, value)` pairs; an unknown name is reported as
    /// `unknown {what}` with `expected` as help, and gives the first option (the default).
    fn choice<T: Copy>(
        &mut self,
        v: &Spanned<String>,
        what: &str,
        expected: &str,
        options: &[(&str, T)],
    ) -> T {
        let name = v.get_ref().as_str();
        match options.iter().find(|(n, _)| *n == name) {
            Some(&(_, x)) => x,
            None => {
                self.err(v.span(), format!("unknown {what} `{name}`"), expected);
                options[0].1
            }
        }
    }

    fn num(&mut self, what: &str, v: &Spanned<f64>, lo: f64, hi: f64) -> f64 {
        let x = *v.get_ref();
        if !(x.is_finite() && x >= lo && x <= hi) {
            self.err(
                v.span(),
                format!("{what} = {x} is out of range"),
                format!("a number in [{lo}, {hi}]"),
            );
        }
        x
    }

    fn pair(&mut self, what: &str, v: &Spanned<[f64; 2]>, lim: f64) -> [f64; 2] {
        let p = *v.get_ref();
        if p.iter().any(|x| !x.is_finite() || x.abs() > lim) {
            self.err(
                v.span(),
                format!("{what} = [{}, {}] is out of range", p[0], p[1]),
                format!("two finite numbers [x, y] with |value| <= {lim}"),
            );
        }
        p
    }

    fn scenario(&mut self, raw: RawScenario) -> Scenario {
        let name = raw.name.get_ref().clone();
        if name.trim().is_empty() {
            self.err(raw.name.span(), "empty scenario name", "a non-empty name");
        }
        let duration_s = self.num("duration_s", &raw.duration_s, 0.01, 3600.0);
        let backend = self.choice(
            &raw.backend,
            "backend",
            "\"lipm\" or \"mujoco\"",
            &[("lipm", Backend::Lipm), ("mujoco", Backend::Mujoco)],
        );
        let start_mode = match &raw.start_mode {
            None => StartMode::Stand,
            Some(m) => self.choice(
                m,
                "start_mode",
                "\"stand\" or \"step\"",
                &[("stand", StartMode::Stand), ("step", StartMode::Step)],
            ),
        };

        let c = raw.command.get_ref();
        let command = match c.kind.get_ref().as_str() {
            "hold" => Command::Hold,
            "velocity" => {
                let velocity = match &c.velocity {
                    Some(v) => self.pair("command.velocity", v, 3.0),
                    None => {
                        self.err(
                            raw.command.span(),
                            "kind = \"velocity\" needs `velocity`",
                            "velocity = [vx, vy] in m/s",
                        );
                        [0.0, 0.0]
                    }
                };
                let mut schedule = Vec::new();
                let mut last_t = f64::NEG_INFINITY;
                if c.schedule.len() > MAX_SCHEDULE {
                    self.err(
                        c.schedule[MAX_SCHEDULE].span(),
                        format!("{} schedule entries", c.schedule.len()),
                        format!("at most {MAX_SCHEDULE} (the controller's fixed-size command)"),
                    );
                }
                for e in &c.schedule {
                    let t = self.num("schedule.t_s", &e.get_ref().t_s, 0.0, 3600.0);
                    if t <= last_t {
                        self.err(
                            e.get_ref().t_s.span(),
                            "schedule times must increase",
                            "t_s strictly increasing",
                        );
                    }
                    last_t = t;
                    schedule.push((
                        t,
                        self.pair("schedule.velocity", &e.get_ref().velocity, 3.0),
                    ));
                }
                Command::Velocity { velocity, schedule }
            }
            "target" => {
                let target = match &c.target {
                    Some(t) => self.pair("command.target", t, 100.0),
                    None => {
                        self.err(
                            raw.command.span(),
                            "kind = \"target\" needs `target`",
                            "target = [x, y] in metres",
                        );
                        [0.0, 0.0]
                    }
                };
                Command::Target { target }
            }
            other => {
                self.err(
                    c.kind.span(),
                    format!("unknown command kind `{other}`"),
                    "\"hold\", \"velocity\" or \"target\"",
                );
                Command::Hold
            }
        };
        let kind_known = matches!(c.kind.get_ref().as_str(), "hold" | "velocity" | "target");
        if kind_known && !matches!(command, Command::Velocity { .. }) && !c.schedule.is_empty() {
            self.err(
                raw.command.span(),
                "`schedule` needs kind = \"velocity\"",
                "no schedule for hold/target",
            );
        }

        let mut obstacles = Vec::new();
        if raw.obstacle.len() > MAX_TRACKS {
            self.err(
                raw.obstacle[MAX_TRACKS].span(),
                format!("{} obstacles", raw.obstacle.len()),
                format!("at most {MAX_TRACKS} (the controller tracks that many at once)"),
            );
        }
        for o in &raw.obstacle {
            let r = o.get_ref();
            let position = self.pair("obstacle.position", &r.position, 100.0);
            let velocity = r
                .velocity
                .as_ref()
                .map_or([0.0, 0.0], |v| self.pair("obstacle.velocity", v, 10.0));
            let radius_m = self.num("obstacle.radius", &r.radius, 0.0, 10.0);
            let danger_radius_m = self.num("obstacle.danger_radius", &r.danger_radius, 0.0, 20.0);
            if danger_radius_m < radius_m {
                self.err(
                    r.danger_radius.span(),
                    "danger_radius is smaller than radius",
                    "danger_radius >= radius",
                );
            }
            let appear_s = r
                .appear_s
                .as_ref()
                .map_or(0.0, |v| self.num("obstacle.appear_s", v, 0.0, 3600.0));
            let vanish_s = r.vanish_s.as_ref().map_or(f64::INFINITY, |v| {
                self.num("obstacle.vanish_s", v, 0.0, 3600.0)
            });
            if vanish_s <= appear_s {
                let span = r.vanish_s.as_ref().map_or(o.span(), |v| v.span());
                self.err(
                    span,
                    "vanish_s is not after appear_s",
                    "vanish_s > appear_s",
                );
            }
            obstacles.push(Obstacle {
                position,
                velocity,
                radius_m,
                danger_radius_m,
                appear_s,
                vanish_s,
            });
        }

        let mut theta_ub = DEFAULT_THETA_UB;
        let mut theta_lb = DEFAULT_THETA_LB;
        let mut mpc_overrides = Vec::new();
        for (key, value) in &raw.overrides {
            match key.as_str() {
                "theta_ub" | "theta_lb" => {
                    let x = match value.get_ref() {
                        toml::Value::Float(f) => *f,
                        toml::Value::Integer(i) => *i as f64,
                        _ => {
                            self.err(
                                value.span(),
                                format!("{key} must be a number"),
                                "a number in [0, 1] (metres)",
                            );
                            continue;
                        }
                    };
                    if !(x.is_finite() && (0.0..=1.0).contains(&x)) {
                        self.err(
                            value.span(),
                            format!("{key} = {x} is out of range"),
                            "a number in [0, 1] (metres)",
                        );
                    }
                    if key == "theta_ub" {
                        theta_ub = x
                    } else {
                        theta_lb = x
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
                                self.mpc_override(
                                    &mut mpc_overrides,
                                    target,
                                    &format!("{key}.{k}"),
                                    k,
                                    v,
                                    value.span(),
                                );
                            }
                        }
                        _ => self.err(
                            value.span(),
                            format!("overrides.{key} must be a table"),
                            format!("[overrides.{key}] with weight overrides"),
                        ),
                    }
                }
                k => self.mpc_override(
                    &mut mpc_overrides,
                    Target::Both,
                    k,
                    k,
                    value.get_ref(),
                    value.span(),
                ),
            }
        }
        if theta_lb > theta_ub {
            let span = raw
                .overrides
                .get("theta_lb")
                .or_else(|| raw.overrides.get("theta_ub"))
                .map_or(0..0, |v| v.span());
            self.err(
                span,
                format!("theta_lb = {theta_lb} exceeds theta_ub = {theta_ub}"),
                "theta_lb <= theta_ub (hysteresis)",
            );
        }

        let mut linearization = Linearization::PreviousPlan;
        let mut solver = SolverChoice::Generated;
        let mut switch_hold_solves = 1;
        let mut return_hold_solves = 1;
        let mut allow_stepping = true;
        let mut allow_return_to_stand = true;
        let mut lateral_reference = LateralReference::Line;
        if let Some(p) = &raw.planner {
            let p = p.get_ref();
            if let Some(st) = &p.stepping {
                allow_stepping = *st.get_ref();
            }
            if let Some(r) = &p.return_to_stand {
                allow_return_to_stand = *r.get_ref();
            }
            if let Some(l) = &p.lateral_reference {
                lateral_reference = self.choice(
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
                linearization = self.choice(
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
                solver = self.choice(
                    l,
                    "solver",
                    "\"generated\" (default) or \"clarabel\"",
                    &[
                        ("generated", SolverChoice::Generated),
                        ("clarabel", SolverChoice::Clarabel),
                    ],
                );
            }
            for (what, field, slot) in [
                (
                    "switch_hold_solves",
                    &p.switch_hold_solves,
                    &mut switch_hold_solves,
                ),
                (
                    "return_hold_solves",
                    &p.return_hold_solves,
                    &mut return_hold_solves,
                ),
            ] {
                if let Some(n) = field {
                    let x = *n.get_ref();
                    if (1..=1000).contains(&x) {
                        *slot = x as usize;
                    } else {
                        self.err(
                            n.span(),
                            format!("planner.{what} = {x} is out of range"),
                            "an integer in [1, 1000]",
                        );
                    }
                }
            }
        }

        let mujoco = match &raw.mujoco {
            None => MujocoOptions::default(),
            Some(m) => self.mujoco(m.get_ref()),
        };

        Scenario {
            file: self.src.name.clone(),
            name,
            duration_s,
            backend,
            start_mode,
            command,
            obstacles,
            theta_ub,
            theta_lb,
            mpc_overrides,
            linearization,
            solver,
            switch_hold_solves,
            return_hold_solves,
            allow_stepping,
            allow_return_to_stand,
            lateral_reference,
            mujoco,
            source: self.src.clone(),
        }
    }

    fn mujoco(&mut self, m: &RawMujoco) -> MujocoOptions {
        let mut o = MujocoOptions {
            model: m.model.as_ref().map(|s| s.get_ref().clone()),
            ..MujocoOptions::default()
        };
        if let Some(st) = &m.state {
            o.state = self.choice(
                st,
                "mujoco.state",
                "\"estimated\" or \"ground_truth\"",
                &[
                    ("estimated", StateSource::Estimated),
                    ("ground_truth", StateSource::GroundTruth),
                ],
            );
        }
        if let Some(mv) = &m.mpc_velocity {
            o.mpc_velocity = self.choice(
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
            o.robot_io = self.choice(
                io,
                "mujoco.robot_io",
                "\"ideal\" (default in process) or \"cassie\" (the robot's interface)",
                &[("ideal", RobotIo::Ideal), ("cassie", RobotIo::Cassie)],
            );
        }
        if let Some(h) = &m.pelvis_height_m {
            o.pelvis_height_m = self.num("mujoco.pelvis_height_m", h, 0.6, 1.05);
        }
        for p in &m.push {
            let p = p.get_ref();
            let f = *p.force_n.get_ref();
            if f.iter().any(|x| !x.is_finite() || x.abs() > 2000.0) {
                self.err(
                    p.force_n.span(),
                    "mujoco.push.force_n is out of range",
                    "three finite numbers [fx, fy, fz] in N with |value| <= 2000",
                );
            }
            o.pushes.push(Push {
                t_s: self.num("mujoco.push.t_s", &p.t_s, 0.0, 3600.0),
                duration_s: self.num("mujoco.push.duration_s", &p.duration_s, 0.001, 60.0),
                force_n: f,
            });
        }
        if let Some(sw) = &m.sway {
            let sw = sw.get_ref();
            let axis = self.choice(
                &sw.axis,
                "mujoco.sway.axis",
                "\"x\" or \"y\"",
                &[("x", 0), ("y", 1)],
            );
            o.sway = Some(Sway {
                amplitude_m: self.num("mujoco.sway.amplitude_m", &sw.amplitude_m, 0.0, 0.1),
                frequency_hz: self.num("mujoco.sway.frequency_hz", &sw.frequency_hz, 0.0, 3.0),
                axis,
            });
        }
        o
    }

    fn mpc_override(
        &mut self,
        out: &mut Vec<MpcOverride>,
        target: Target,
        full_key: &str,
        key: &str,
        value: &toml::Value,
        span: Range<usize>,
    ) {
        let Some(tunable) = Tunable::from_override_key(key) else {
            let mut known: Vec<&str> = Tunable::ALL.iter().map(|t| t.override_key()).collect();
            known.extend([
                "theta_ub",
                "theta_lb",
                "[overrides.stand]",
                "[overrides.step]",
            ]);
            self.err(
                span,
                format!("unknown override `{full_key}`"),
                format!("one of {}", known.join(", ")),
            );
            return;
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
                    self.err(span, format!("{full_key} must hold two numbers"), "[x, y]");
                    return;
                }
            },
            (v, false) => match as_f(v) {
                Some(x) => [x, x],
                None => {
                    self.err(
                        span,
                        format!("{full_key} must be a number"),
                        "a non-negative number",
                    );
                    return;
                }
            },
            _ => {
                self.err(span, format!("{full_key} must be a pair"), "[x, y]");
                return;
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
            self.err(
                span,
                format!("{full_key} = {shown} is out of range"),
                format!("values in [0, {hi}]"),
            );
            return;
        }
        out.push(MpcOverride {
            target,
            tunable,
            value,
            key: full_key.to_string(),
            span,
        });
    }
}
