//! The avoidance planner: standing and stepping MPCs, obstacle half-spaces, and automatic
//! stand/step switching (paper Sec. II-C).
//!
//! Backend-agnostic: it consumes the measured CoM state, time, the obstacle tracks and the
//! command, and produces the CoP to apply, the stance, and the next foothold. The standing MPC is
//! solved at every MPC tick in every mode; its CoP slack over the current step (`rho_input`) is
//! the switching signal: stand -> step when it exceeds `theta_ub`, step -> stand when it stays
//! below `theta_lb` (checked over consecutive solves; the return happens at a touchdown).
//!
//! The gait (mode, stance, feet, step clock) is a [`Gait`] value: the reduced-model plant lets the
//! planner own it; the whole-body controller keeps its own copy on the 1 kHz tick, sends it with
//! each MPC request and adopts the planner's answer (see `controller`). Nothing here allocates
//! after [`Planner::new`] unless QP recording is switched on.

use crate::command::Command;
use crate::obstacles::{self, Tracks};
use crate::types::{Mode, Side};
use cassie_generated::mpc::{self, Input, MAX_OBSTACLES, MAX_STEPS, Mpc, NODES, Plan};
use cassie_support::mpc::VariantKind;
use cassie_support::{
    ActiveSetSolver, KktTables, Limits, MpcPlan, QpSolver, QpStructure, QpValues, SolveError,
    SolveInfo, Tunable,
};

/// Nominal lateral distance between the feet while stepping, metres (Cassie's stance width).
pub const NOMINAL_STEP_WIDTH_M: f64 = 0.25;

/// Nodes of the step grid that the first step after a stand-to-step switch skips: that step
/// starts one node into the step period (0.3 s instead of 0.4 s, planned by the phase-1
/// stepping MPC), because a push is what usually makes the switch and the capture point runs
/// away while the foot is in the air. MuJoCo pushes of 0.2 s at 30-100 N in 10 N steps, 150
/// and 200 N, forward, backward, left and right, one run each: 60 of 80 survived against 56
/// with a full first step (estimate 28 against 27, true state 32 against 29). The largest push
/// survived went up 10 N in four of the eight direction x state cells and 50 N in one (true
/// state forward, 100 -> 150 N); backward on the estimate it went down from 70 to 50 N (60 N
/// now falls, 70 N still survives). The seven switching scenarios over IMU seeds 1-4 x 7 pelvis
/// heights ended as they should in 196 of 196 runs. Skipping two nodes (a 0.2 s first step)
/// fell at 50 N backward.
pub const SWITCH_FIRST_STEP_NODES: usize = 1;

/// The step clock at a stand-to-step switch: the first step's time already elapsed, s.
fn switch_first_step_t_in() -> f64 {
    SWITCH_FIRST_STEP_NODES as f64 * mpc::STAND.dt_s
}

/// A support at most this much narrower than the starting stance counts as a standing stance;
/// a narrower one (stepping in place narrows the feet) is widened by a return step before the
/// robot stands on it, m.
pub const RETURN_WIDTH_TOLERANCE_M: f64 = 0.03;
/// How fast the hold point moves to the centre of the support after standing again (m/s).
pub const RECENTRE_SPEED_MPS: f64 = 0.05;
/// Half-extent of the real support region of Cassie's standing feet around their centre, m.
/// Paper Sec. III-C.3: u_off + theta_ub = (0.09, 0.14) "matches the actual contact region".
pub const SUPPORT_HALF_EXTENT_M: [f64; 2] = [0.09, 0.14];

/// One generated MPC bound to its own QP solver (generated or Clarabel) and preallocated data.
pub struct MpcSolver {
    pub mpc: &'static Mpc,
    qp: Box<dyn QpSolver + Send>,
    values: QpValues,
    pub input: Input,
    pub plan: Plan,
    /// QP data of every solve, when recording (benchmarks and solver cross-checks only: it
    /// allocates, so it is off in the control loop).
    recorded: Option<Vec<RecordedQp>>,
    /// Time and first interval of this instance's last solve: a solve one MPC period later
    /// whose first interval is longer again has its horizon advanced by one node.
    last_solve: Option<(f64, f64)>,
    /// The horizon of the coming solve is the last one's advanced by a node.
    horizon_shift: bool,
}

/// The data of one recorded MPC solve.
#[derive(Debug, Clone)]
pub struct RecordedQp {
    pub values: QpValues,
    /// The solver was told the horizon advanced by one node ([`QpSolver::shift_horizon`]).
    pub horizon_shift: bool,
}

impl MpcSolver {
    fn new(mpc: &'static Mpc, solver: SolverChoice, budget_s: f64) -> Result<Self, SolveError> {
        let input = mpc.default_input();
        let values = mpc.values(&input);
        let tables = mpc::solver_tables(mpc);
        let qp = solver.build(&mpc.structure, tables, &values, budget_s)?;
        Ok(Self {
            mpc,
            qp,
            values,
            input,
            plan: MpcPlan::zeroed(),
            recorded: None,
            last_solve: None,
            horizon_shift: false,
        })
    }

    /// Updates values from `self.input` in place, solves, extracts the plan.
    fn solve(&mut self) -> Result<SolveInfo, SolveError> {
        if let Some(what) = self.input.first_non_finite() {
            return Err(SolveError::NonFinite {
                qp: self.mpc.structure.name,
                what,
            });
        }
        (self.mpc.update)(&self.input, &mut self.values);
        let shift = std::mem::take(&mut self.horizon_shift);
        if shift {
            self.qp.shift_horizon();
        }
        if let Some(r) = &mut self.recorded {
            r.push(RecordedQp {
                values: self.values.clone(),
                horizon_shift: shift,
            });
        }
        let mut info = self.qp.solve(&self.values)?;
        if info.status.is_usable() {
            if self.qp.x().iter().all(|x| x.is_finite()) {
                self.mpc.extract(self.qp.x(), &self.input, &mut self.plan);
            } else {
                // Whatever the solver claims, a non-finite plan is a numerical failure.
                info.status = cassie_support::SolveStatus::NumericalError;
            }
        }
        Ok(info)
    }
}

/// Which QP solver the MPCs (and the OSC) use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolverChoice {
    /// The active-set solver over the generated KKT tables, with its interior-point fallback.
    Generated,
    /// Clarabel, the generic reference solver (builds with the `clarabel` feature only).
    Clarabel,
}

impl SolverChoice {
    /// The solver of this choice for one QP structure of a controller, with a wall-time
    /// budget per solve (`budget_s`, seconds): Clarabel set up on `values`, or the active set
    /// over the generated KKT `tables`, warm-started (consecutive QPs of a controller differ
    /// little).
    pub fn build(
        self,
        structure: &'static QpStructure,
        tables: Option<&'static KktTables>,
        values: &QpValues,
        budget_s: f64,
    ) -> Result<Box<dyn QpSolver + Send>, SolveError> {
        let limits = Limits {
            time_limit_s: budget_s,
            ..Limits::default()
        };
        match self {
            #[cfg(feature = "clarabel")]
            SolverChoice::Clarabel => Ok(Box::new(cassie_support::ClarabelQp::new(
                structure, values, limits,
            )?)),
            #[cfg(not(feature = "clarabel"))]
            SolverChoice::Clarabel => {
                let _ = (tables, values, limits);
                Err(SolveError::Setup {
                    qp: structure.name,
                    reason: "this build has no Clarabel (enable the `clarabel` feature)".into(),
                })
            }
            SolverChoice::Generated => {
                let tables = tables.ok_or_else(|| SolveError::BadStructure {
                    qp: structure.name,
                    reason: "no generated solver tables for this instance".into(),
                })?;
                Ok(Box::new(ActiveSetSolver::warm_started(
                    structure, tables, limits,
                )?))
            }
        }
    }
}

/// How avoidance half-spaces are linearised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Linearization {
    /// About the previous MPC plan, shifted in time (paper Sec. II-B.2).
    PreviousPlan,
    /// About the current CoM for every node (authors' code).
    CurrentCom,
}

/// The lateral CoM reference of the stepping MPC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LateralReference {
    /// The commanded path itself (paper): the reference asks for no lateral sway, so the MPC
    /// narrows the steps to reduce it (measured on MuJoCo: feet 8-10 cm apart in place).
    Line,
    /// The commanded path plus the lateral sway of the periodic LIPM gait with the nominal step
    /// width, in phase with the step clock: the reference is a gait the LIPM can keep.
    PeriodicGait,
}

/// Which generated MPCs an override applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverrideTarget {
    Both,
    Stand,
    Step,
}

/// One runtime value of a tunable MPC quantity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcOverride {
    pub target: OverrideTarget,
    pub tunable: Tunable,
    pub value: [f64; 2],
}

/// Everything the planner is configured with (scenario parsing happens outside the core).
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerConfig {
    pub solver: SolverChoice,
    pub start_mode: Mode,
    pub linearization: Linearization,
    /// Stand -> step above, step -> stand below (paper 0.04 / 0.001 m).
    pub theta_ub: f64,
    pub theta_lb: f64,
    /// Consecutive monitor solves above `theta_ub` before stepping starts.
    pub switch_hold_solves: usize,
    /// Consecutive monitor solves below `theta_lb` before standing resumes (at a touchdown).
    pub return_hold_solves: usize,
    /// False: stance only (the monitor still reports rho_input; the planner never steps).
    pub allow_stepping: bool,
    /// False: once stepping, keep stepping (a commanded step in place).
    pub allow_return_to_stand: bool,
    pub lateral_reference: LateralReference,
    pub overrides: Vec<MpcOverride>,
    /// Wall-time budget of one MPC solve, s: a solve that runs out of it fails, and a failed
    /// solve keeps the previous plan. Unbounded by default (lockstep simulation, where wall
    /// time is the simulating machine's, not the robot's); the robot runtime sets
    /// [`crate::controller::REALTIME_MPC_BUDGET_S`].
    pub solve_budget_s: f64,
}

impl Default for PlannerConfig {
    /// The paper's settings with the generated solver.
    fn default() -> Self {
        PlannerConfig {
            solver: SolverChoice::Generated,
            start_mode: Mode::Stand,
            linearization: Linearization::PreviousPlan,
            theta_ub: DEFAULT_THETA_UB,
            theta_lb: DEFAULT_THETA_LB,
            switch_hold_solves: 1,
            return_hold_solves: 1,
            allow_stepping: true,
            allow_return_to_stand: true,
            lateral_reference: LateralReference::Line,
            overrides: Vec::new(),
            solve_budget_s: f64::INFINITY,
        }
    }
}

/// Paper Sec. III-C.3: theta_ub = 0.04 m, theta_lb = 0.001 m.
pub const DEFAULT_THETA_UB: f64 = 0.04;
pub const DEFAULT_THETA_LB: f64 = 0.001;

/// The gait: mode, stance, footholds and the step clock. Plain data, copied between the 1 kHz
/// tick and the MPC thread.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gait {
    pub mode: Mode,
    /// Stance foot while stepping.
    pub stance: Side,
    /// Foot positions (left, right), world x/y.
    pub feet: [[f64; 2]; 2],
    /// Time since the current step began, seconds.
    pub t_in_step: f64,
    /// Next foothold of the swing foot from the latest stepping plan.
    pub next_foothold: Option<[f64; 2]>,
    /// Set at a touchdown; the next MPC tick may return to standing (it clears this).
    pub just_touched_down: bool,
    /// Touchdowns so far: a plan made before the latest one is stale.
    pub epoch: u64,
}

impl Gait {
    pub fn new(mode: Mode, feet: [[f64; 2]; 2]) -> Self {
        Gait {
            mode,
            stance: Side::Left,
            feet,
            t_in_step: 0.0,
            next_foothold: None,
            just_touched_down: false,
            epoch: 0,
        }
    }

    pub fn step_period_s() -> f64 {
        mpc::STAND.step_period_s
    }

    pub fn feet_centre(&self) -> [f64; 2] {
        [
            (self.feet[0][0] + self.feet[1][0]) / 2.0,
            (self.feet[0][1] + self.feet[1][1]) / 2.0,
        ]
    }

    /// Advances the step clock by `dt_s`; at the end of the step period places the swing foot at
    /// the planned foothold and swaps stance. Returns the touchdown, if one happened.
    /// Time-based: the step ends exactly at the step period (the reduced-order plant, whose foot
    /// lands where and when it is placed).
    pub fn advance_clock(&mut self, dt_s: f64) -> Option<(Side, [f64; 2])> {
        if self.mode != Mode::Step {
            return None;
        }
        self.t_in_step += dt_s;
        if self.t_in_step + 1e-9 < Self::step_period_s() {
            return None;
        }
        self.touchdown()
    }

    /// Advances the step clock by `dt_s` without ending the step: the clock stops at the end of
    /// the step period ([`Gait::step_overdue`]) and the caller reports the touchdown with
    /// [`Gait::touchdown`] when the foot is detected on the ground (the full robot, whose swing
    /// foot may land early or late).
    pub fn advance_clock_until_touchdown(&mut self, dt_s: f64) {
        if self.mode == Mode::Step {
            self.t_in_step = (self.t_in_step + dt_s).min(Self::step_period_s());
        }
    }

    /// The step clock has reached the step period and the swing foot has not been reported down.
    pub fn step_overdue(&self) -> bool {
        self.mode == Mode::Step && self.t_in_step + 1e-9 >= Self::step_period_s()
    }

    /// Ends the current step now: the swing foot becomes the stance foot (at the planned
    /// foothold; the caller overwrites `feet` with where it actually landed) and the clock
    /// restarts. None when not stepping.
    pub fn touchdown(&mut self) -> Option<(Side, [f64; 2])> {
        if self.mode != Mode::Step {
            return None;
        }
        self.t_in_step = 0.0;
        let swing = self.stance.other();
        let landed = self.next_foothold.unwrap_or(self.feet[swing.index()]);
        self.feet[swing.index()] = landed;
        self.next_foothold = None;
        self.stance = swing;
        self.just_touched_down = true;
        self.epoch += 1;
        Some((swing, landed))
    }
}

/// Statistics of one MPC solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveRecord {
    pub qp: &'static str,
    pub time_us: f64,
    pub iterations: u32,
    pub ok: bool,
    /// The result came from the generated solver's interior-point fallback.
    pub fallback: bool,
}

/// Most solves one MPC tick makes: the monitor and, choosing a first stance, both stepping MPCs.
pub const MAX_SOLVES_PER_TICK: usize = 3;

/// The solves of one MPC tick, in order (fixed size: no allocation per tick).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickSolves {
    records: [Option<SolveRecord>; MAX_SOLVES_PER_TICK],
}

impl TickSolves {
    fn push(&mut self, r: SolveRecord) {
        if let Some(slot) = self.records.iter_mut().find(|s| s.is_none()) {
            *slot = Some(r);
        }
    }

    pub fn iter(&self) -> impl Iterator<Item = &SolveRecord> {
        self.records.iter().flatten()
    }

    pub fn count(&self) -> usize {
        self.iter().count()
    }

    /// Wall time of all solves of the tick, microseconds.
    pub fn time_us(&self) -> f64 {
        self.iter().map(|s| s.time_us).sum()
    }
}

/// A mode switch decided by the planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Switch {
    pub t_s: f64,
    pub from: Mode,
    pub to: Mode,
}

/// What the planner asks of the plant until the next MPC tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerOutput {
    pub cop: [f64; 2],
    pub mode: Mode,
    pub stance: Option<Side>,
    pub rho_input_m: f64,
    /// The solves this tick made.
    pub solves: TickSolves,
    /// The mode switch this tick decided, if any.
    pub switch: Option<Switch>,
}

pub struct Planner {
    stand: MpcSolver,
    steps: Vec<MpcSolver>,
    linearization: Linearization,
    theta_ub: f64,
    theta_lb: f64,
    switch_hold: usize,
    allow_stepping: bool,
    allow_return_to_stand: bool,
    lateral_reference: LateralReference,
    return_hold: usize,
    /// Position `Command::Hold` holds: the start CoM; after stepping, the point where the robot
    /// stood again, moving to its support's centre (`recentre`).
    hold_point: [f64; 2],
    /// After standing again: the support centre the hold point moves to, and the time of the
    /// last move.
    recentre: Option<([f64; 2], f64)>,
    /// The standing MPC's CoP box half-size for the starting stance (spec or override) and that
    /// stance's lateral foot separation: the box shrinks with a narrower support.
    stand_u_off: [f64; 2],
    start_width_m: f64,
    pub gait: Gait,
    above_count: usize,
    below_count: usize,
    /// The step under way is a return step (its foothold, and the gait epoch of the step): the
    /// swing foot goes to the standing stance width beside the stance foot, whatever the stepping
    /// MPC plans, and the touchdown that ends it returns to standing.
    return_step: Option<(u64, [f64; 2])>,
    /// Started in stepping mode and no stepping plan made yet: the first MPC tick chooses the
    /// stance side, as a stand -> step switch does (e.g. walking sideways to +y must start on
    /// the right foot, or the first step falls the wrong way).
    choose_first_stance: bool,
    /// CoP applied until the next MPC tick.
    cop: [f64; 2],
    pub rho_input_m: f64,
    /// Latest plan of the active MPC, and when it was made (for linearisation / fallback).
    last_plan: Option<(f64, f64, Plan)>,
    /// Solves of the current tick (reset by each `mpc_tick`).
    tick_solves: TickSolves,
    /// Solves and failed solves since construction.
    pub solve_count: u64,
    pub failures: u64,
    nearest: [usize; MAX_OBSTACLES],
}

/// Why the planner could not be built.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    #[error("solver setup failed: {0}")]
    Solver(#[from] SolveError),
    #[error("{} override(s) of quantities the compiled MPCs do not take at run time", .0.len())]
    NotTunable(Vec<NotTunable>),
}

/// An override of a quantity a compiled MPC did not mark tunable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "`{key}` is not tunable in the compiled MPC `{mpc}`: mark `{spec_key}` tunable = true in {spec_path} and rebuild"
)]
pub struct NotTunable {
    /// Index into `PlannerConfig::overrides`.
    pub override_index: usize,
    pub key: &'static str,
    pub mpc: &'static str,
    pub spec_key: &'static str,
    pub spec_path: &'static str,
}

impl Planner {
    /// Builds every solver once and applies the overrides (an override of a quantity the compiled
    /// spec did not mark tunable is an error naming the spec to change). `com0` is the point
    /// `Command::Hold` holds, `feet` the standing feet.
    pub fn new(
        config: &PlannerConfig,
        com0: [f64; 2],
        feet: [[f64; 2]; 2],
    ) -> Result<Self, PlannerError> {
        let budget = config.solve_budget_s;
        let mut stand = MpcSolver::new(mpc::STAND, config.solver, budget)?;
        let mut steps = Vec::new();
        for m in mpc::step::INSTANCES.iter() {
            steps.push(MpcSolver::new(m, config.solver, budget)?);
        }
        let mut errors = Vec::new();
        for (index, o) in config.overrides.iter().enumerate() {
            let targets: Vec<&mut MpcSolver> = match o.target {
                OverrideTarget::Both => std::iter::once(&mut stand)
                    .chain(steps.iter_mut())
                    .collect(),
                OverrideTarget::Stand => vec![&mut stand],
                OverrideTarget::Step => steps.iter_mut().collect(),
            };
            for s in targets {
                // A top-level override of a stepping-only quantity means the stepping MPCs.
                if o.target == OverrideTarget::Both && !has_quantity(s.mpc.kind, o.tunable) {
                    continue;
                }
                if !s.mpc.is_tunable(o.tunable) {
                    errors.push(NotTunable {
                        override_index: index,
                        key: o.tunable.override_key(),
                        mpc: s.mpc.structure.name,
                        spec_key: o.tunable.spec_key(),
                        spec_path: s.mpc.spec_path,
                    });
                    break;
                }
                apply_override(&mut s.input, o.tunable, o.value);
            }
        }
        if !errors.is_empty() {
            return Err(PlannerError::NotTunable(errors));
        }
        let stand_u_off = stand.input.u_off;
        let mut planner = Self {
            stand,
            steps,
            linearization: config.linearization,
            theta_ub: config.theta_ub,
            theta_lb: config.theta_lb,
            switch_hold: config.switch_hold_solves,
            allow_stepping: config.allow_stepping,
            allow_return_to_stand: config.allow_return_to_stand,
            lateral_reference: config.lateral_reference,
            return_hold: config.return_hold_solves,
            hold_point: com0,
            recentre: None,
            stand_u_off,
            start_width_m: 0.0,
            gait: Gait::new(config.start_mode, feet),
            above_count: 0,
            below_count: 0,
            return_step: None,
            choose_first_stance: config.start_mode == Mode::Step,
            cop: [0.0; 2],
            rho_input_m: 0.0,
            last_plan: None,
            tick_solves: TickSolves::default(),
            solve_count: 0,
            failures: 0,
            nearest: [0; MAX_OBSTACLES],
        };
        planner.restart(com0, feet);
        Ok(planner)
    }

    /// Starts over from rest at `com0` on `feet` (the hold point, the standing support and the
    /// CoP), keeping the solvers and overrides. Allocates nothing.
    pub fn restart(&mut self, com0: [f64; 2], feet: [[f64; 2]; 2]) {
        self.hold_point = com0;
        self.start_width_m = (feet[0][1] - feet[1][1]).abs();
        self.gait = Gait::new(self.gait_start_mode(), feet);
        self.cop = self.gait.feet_centre();
        self.above_count = 0;
        self.below_count = 0;
        self.return_step = None;
        self.rho_input_m = 0.0;
        self.last_plan = None;
        self.recentre = None;
    }

    fn gait_start_mode(&self) -> Mode {
        if self.choose_first_stance {
            Mode::Step
        } else {
            self.gait.mode
        }
    }

    pub fn step_period_s(&self) -> f64 {
        mpc::STAND.step_period_s
    }

    pub fn feet_centre(&self) -> [f64; 2] {
        self.gait.feet_centre()
    }

    fn step_solver_index(&self, stance: Side, phase_node: usize) -> Option<usize> {
        let want = VariantKind::Step { stance, phase_node };
        self.steps.iter().position(|s| s.mpc.kind == want)
    }

    /// Duration of the first MPC interval: up to the next node of the step grid, so every
    /// later node (and every planned touchdown) falls on a step-grid time.
    fn first_dt(&self) -> f64 {
        let dt = mpc::STAND.dt_s;
        let into_node = self.gait.t_in_step % dt;
        // Within a microsecond of a node: take a full interval rather than a vanishing one.
        if dt - into_node < 1e-6 {
            dt
        } else {
            dt - into_node
        }
    }

    /// Time offset of node `k` from now.
    fn node_offset(first_dt: f64, k: usize) -> f64 {
        if k == 0 {
            0.0
        } else {
            first_dt + (k - 1) as f64 * mpc::STAND.dt_s
        }
    }

    /// Fills the inputs both MPCs share: state, references, obstacles. `gait`: for a stepping
    /// MPC, its stance and the time into the current step (the phase of the periodic-gait
    /// reference).
    fn fill_common(
        &mut self,
        which: Which,
        t_s: f64,
        x0: [f64; 4],
        gait: Option<(Side, f64)>,
        tracks: &Tracks,
        command: &Command,
    ) {
        let dt = mpc::STAND.dt_s;
        let first_dt = if self.gait.mode == Mode::Step {
            self.first_dt()
        } else {
            dt
        };
        let lin_plan = match self.linearization {
            Linearization::PreviousPlan => self.last_plan.as_ref(),
            Linearization::CurrentCom => None,
        };
        let com = [x0[0], x0[2]];
        // Stepping with a periodic-gait reference: the line's reference plus the gait's sway
        // at each node; the line itself passes through the current CoM less the current sway.
        let periodic = self.lateral_reference == LateralReference::PeriodicGait;
        let orbit_at = |k: usize| -> [f64; 2] {
            match gait {
                Some((stance, t_in)) if periodic => {
                    lateral_orbit(stance, t_in + Self::node_offset(first_dt, k))
                }
                _ => [0.0, 0.0],
            }
        };
        let n_near = tracks.nearest(com, &mut self.nearest);
        let nearest = &self.nearest[..n_near];
        let hold = self.hold_reference(which, x0);
        let solver = match which {
            Which::Stand => &mut self.stand,
            Which::Step(i) => &mut self.steps[i],
        };
        solver.mpc.set_first_dt(&mut solver.input, first_dt);
        // The grid passed a node since this instance's last solve (at most one node ago).
        solver.horizon_shift = solver
            .last_solve
            .is_some_and(|(t, h)| t_s - t < dt && first_dt > h + 1e-9);
        solver.last_solve = Some((t_s, first_dt));
        let input = &mut solver.input;
        input.x0 = x0;
        let mut p_ref = [com[0], com[1] - orbit_at(0)[0]];
        for k in 0..NODES {
            let tk = t_s + Self::node_offset(first_dt, k);
            let hk = if k == 1 { first_dt } else { dt };
            let r = match command {
                Command::Hold => [hold[0], 0.0, hold[1], 0.0],
                Command::Target(target) => [target[0], 0.0, target[1], 0.0],
                Command::Velocity(_) => {
                    let v = command.velocity_at(tk);
                    if k > 0 {
                        p_ref[0] += v[0] * hk;
                        p_ref[1] += v[1] * hk;
                    }
                    [p_ref[0], v[0], p_ref[1], v[1]]
                }
            };
            let o = orbit_at(k);
            input.com_ref[k] = [r[0], r[1], r[2] + o[0], r[3] + o[1]];
        }
        for m in 0..MAX_OBSTACLES {
            for k in 0..NODES {
                input.obstacles[m][k] = Default::default();
            }
            let Some(&oi) = nearest.get(m) else { continue };
            let o = &tracks.as_slice()[oi];
            let centre_now = o.position;
            // Fallback direction on a degenerate linearisation: away from the obstacle's motion.
            let sp = o.velocity[0].hypot(o.velocity[1]);
            let fallback = if sp > 1e-9 {
                [-o.velocity[1] / sp, o.velocity[0] / sp]
            } else {
                [1.0, 0.0]
            };
            for k in 1..NODES {
                let tk = Self::node_offset(first_dt, k);
                // Predicted from the current position and velocity only (what a sensor gives).
                let centre = [
                    centre_now[0] + o.velocity[0] * tk,
                    centre_now[1] + o.velocity[1] * tk,
                ];
                let p_lin = match lin_plan {
                    Some((t_plan, plan_first_dt, plan)) => {
                        // Previous plan at the same absolute time (nearest node), clamped to
                        // its horizon.
                        let t_abs = t_s + tk - t_plan;
                        let j = if t_abs <= *plan_first_dt {
                            usize::from(t_abs > plan_first_dt / 2.0)
                        } else {
                            1 + ((t_abs - plan_first_dt) / dt).round() as usize
                        };
                        let j = j.min(NODES - 1);
                        [plan.com[j][0], plan.com[j][2]]
                    }
                    None => com,
                };
                input.obstacles[m][k] =
                    obstacles::halfspace(centre, o.danger_radius_m, p_lin, fallback);
            }
        }
    }

    fn record(&mut self, which: Which, res: &Result<SolveInfo, SolveError>) -> bool {
        let solver = match which {
            Which::Stand => &self.stand,
            Which::Step(i) => &self.steps[i],
        };
        // A refused solve (`Err`) ran no solver: the fallback flag would be the previous one's.
        let (qp, fallback) = (
            solver.mpc.structure.name,
            res.is_ok() && solver.qp.fell_back(),
        );
        let (ok, time_us, iterations) = match res {
            Ok(info) => (info.status.is_usable(), info.time_s * 1e6, info.iterations),
            Err(_) => (false, 0.0, 0),
        };
        self.solve_count += 1;
        if !ok {
            self.failures += 1;
        }
        self.tick_solves.push(SolveRecord {
            qp,
            time_us,
            iterations,
            ok,
            fallback,
        });
        ok
    }

    /// The two feet of the support the standing MPC evaluates: the standing feet, or while
    /// stepping the stance foot and the swing foot at its planned foothold ("the current foot
    /// placement" once the step completes).
    fn monitor_feet(&self) -> [[f64; 2]; 2] {
        let g = &self.gait;
        if g.mode == Mode::Step {
            let swing = self
                .return_foothold()
                .or(g.next_foothold)
                .unwrap_or(g.feet[g.stance.other().index()]);
            [g.feet[g.stance.index()], swing]
        } else {
            g.feet
        }
    }

    /// The standing CoP box for a support whose feet are `width_m` apart laterally. Paper
    /// Sec. III-C.3: `u_off + theta_ub` matches the contact region of the standing stance; a
    /// narrower support (feet left close together by stepping) has a proportionally narrower
    /// region, so the lateral half-size scales with the separation (never above the spec's).
    /// Without this the box promised CoPs up to 6 cm outside the real feet after a step-in-place
    /// phase, and the full robot could not realise them.
    fn stand_cop_box(&self, width_m: f64) -> [f64; 2] {
        let scale = if self.start_width_m > 1e-6 {
            (width_m / self.start_width_m).clamp(0.0, 1.0)
        } else {
            1.0
        };
        [self.stand_u_off[0], self.stand_u_off[1] * scale]
    }

    /// The width of the standing stance: the starting one (the nominal width when the planner
    /// was given no stance, e.g. both feet at one point).
    fn standing_width_m(&self) -> f64 {
        if self.start_width_m > 1e-6 {
            self.start_width_m
        } else {
            NOMINAL_STEP_WIDTH_M
        }
    }

    /// The monitor's support: the centre of [`Self::monitor_feet`] and its CoP box half-size.
    fn monitor_support(&self) -> ([f64; 2], [f64; 2]) {
        let [a, b] = self.monitor_feet();
        (
            [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
            self.stand_cop_box((a[1] - b[1]).abs()),
        )
    }

    /// The point a `Command::Hold` reference holds for solver `which` from state `x0`. While
    /// stepping, the monitor judges whether the robot can stop on *its* support, so it holds the
    /// point where the CoM would come to rest there: the capture point `p + v / omega`, clamped
    /// into the support's CoP box. Held to the start point instead, it needs CoP slack merely
    /// because avoidance (or a push) moved the robot away from it, and standing never resumed
    /// (MuJoCo mode switch on the estimate through Cassie's interface: rho_input 5-25 mm against
    /// theta_lb 1 mm for the last 6 s, the CoM 10 cm beside the start point laterally). Held to
    /// the support's centre, the quadratic slack still reads the pull toward it as rho_input
    /// (the same run stands again at 15.9 s instead of 8-9 s). The stepping MPCs still walk
    /// toward the start point until standing resumes.
    fn hold_reference(&self, which: Which, x0: [f64; 4]) -> [f64; 2] {
        if !(matches!(which, Which::Stand) && self.gait.mode == Mode::Step) {
            return self.hold_point;
        }
        let (c, bx) = self.monitor_support();
        let w = mpc::STAND.omega2.sqrt();
        let cp = [x0[0] + x0[1] / w, x0[2] + x0[3] / w];
        [
            cp[0].clamp(c[0] - bx[0], c[0] + bx[0]),
            cp[1].clamp(c[1] - bx[1], c[1] + bx[1]),
        ]
    }

    /// The foothold of the return step under way, if the current step is one.
    fn return_foothold(&self) -> Option<[f64; 2]> {
        self.return_step
            .filter(|(epoch, _)| *epoch == self.gait.epoch)
            .map(|(_, f)| f)
    }

    /// Where a return step from the current stance puts the swing foot: beside the stance foot
    /// (same x) at the standing stance's width, on the swing foot's side.
    fn return_target(&self) -> [f64; 2] {
        let g = &self.gait;
        let st = g.feet[g.stance.index()];
        let w = self.standing_width_m();
        let dy = if g.stance == Side::Left { -w } else { w };
        [st[0], st[1] + dy]
    }

    /// The support is narrower than a standing stance.
    fn support_is_narrow(&self) -> bool {
        let [l, r] = self.gait.feet;
        (l[1] - r[1]).abs() < self.standing_width_m() - RETURN_WIDTH_TOLERANCE_M
    }

    fn solve_stand(&mut self, t_s: f64, x0: [f64; 4], tracks: &Tracks, command: &Command) -> bool {
        self.fill_common(Which::Stand, t_s, x0, None, tracks, command);
        (self.stand.input.foot, self.stand.input.u_off) = self.monitor_support();
        let res = self.stand.solve();
        self.record(Which::Stand, &res)
    }

    fn solve_step(
        &mut self,
        t_s: f64,
        x0: [f64; 4],
        stance: Side,
        phase_node: usize,
        tracks: &Tracks,
        command: &Command,
    ) -> Option<(usize, f64)> {
        let i = self.step_solver_index(stance, phase_node)?;
        let t_in = if self.gait.mode == Mode::Step {
            self.gait.t_in_step
        } else {
            phase_node as f64 * mpc::STAND.dt_s
        };
        self.fill_common(
            Which::Step(i),
            t_s,
            x0,
            Some((stance, t_in)),
            tracks,
            command,
        );
        let s = &mut self.steps[i];
        s.input.foot = self.gait.feet[stance.index()];
        let tstep = s.mpc.step_period_s;
        let sw = |j: usize| {
            if places_left_foot(stance, j) {
                NOMINAL_STEP_WIDTH_M
            } else {
                -NOMINAL_STEP_WIDTH_M
            }
        };
        for j in 0..MAX_STEPS {
            let v = command.velocity_at(t_s + tstep * (j as f64 + 1.0));
            s.input.step_ref[j] = [v[0] * tstep, v[1] * tstep + sw(j + 1)];
        }
        let res = s.solve();
        let obj = res.as_ref().map(|r| r.objective).unwrap_or(f64::INFINITY);
        self.record(Which::Step(i), &res).then_some((i, obj))
    }

    /// One MPC tick: solve the monitor (and the stepping MPC when stepping), switch modes, and
    /// choose the CoP to apply. Never panics: a failed solve keeps the previous plan.
    pub fn mpc_tick(
        &mut self,
        t_s: f64,
        x0: [f64; 4],
        tracks: &Tracks,
        command: &Command,
    ) -> PlannerOutput {
        self.tick_solves = TickSolves::default();
        if let Some((c, t_last)) = self.recentre {
            let max = RECENTRE_SPEED_MPS * (t_s - t_last).max(0.0);
            let d = [c[0] - self.hold_point[0], c[1] - self.hold_point[1]];
            let n = d[0].hypot(d[1]);
            if n <= max {
                self.hold_point = c;
                self.recentre = None;
            } else {
                self.hold_point = [
                    self.hold_point[0] + d[0] * max / n,
                    self.hold_point[1] + d[1] * max / n,
                ];
                self.recentre = Some((c, t_s));
            }
        }
        let nr = mpc::STAND.nodes_per_step;
        let dt = mpc::STAND.dt_s;
        let stand_ok = self.solve_stand(t_s, x0, tracks, command);
        if stand_ok {
            self.rho_input_m = self.stand.plan.rho_input_current;
        }
        match self.gait.mode {
            Mode::Stand => {
                if stand_ok && self.rho_input_m > self.theta_ub {
                    self.above_count += 1;
                } else {
                    self.above_count = 0;
                }
                if self.allow_stepping
                    && self.above_count >= self.switch_hold
                    && let Some((side, i)) =
                        self.cheaper_first_step(t_s, x0, SWITCH_FIRST_STEP_NODES, tracks, command)
                {
                    let g = &mut self.gait;
                    g.mode = Mode::Step;
                    g.stance = side;
                    g.t_in_step = switch_first_step_t_in();
                    self.above_count = 0;
                    self.below_count = 0;
                    self.adopt_step_plan(t_s, i);
                    return self.output(Some(Switch {
                        t_s,
                        from: Mode::Stand,
                        to: Mode::Step,
                    }));
                }
                if stand_ok {
                    self.cop = [self.stand.plan.cop[0][0], self.stand.plan.cop[0][1]];
                    self.last_plan =
                        Some((t_s, self.stand.input.first_dt_s, self.stand.plan.clone()));
                } else {
                    self.fallback_cop(t_s);
                }
            }
            Mode::Step => {
                if stand_ok && self.rho_input_m < self.theta_lb {
                    self.below_count += 1;
                } else {
                    self.below_count = 0;
                }
                let touchdown = self.allow_return_to_stand && self.gait.just_touched_down;
                self.gait.just_touched_down = false;
                if std::mem::take(&mut self.choose_first_stance)
                    && let Some((side, i)) = self.cheaper_first_step(t_s, x0, 0, tracks, command)
                {
                    self.gait.stance = side;
                    self.adopt_step_plan(t_s, i);
                    return self.output(None);
                }
                let phase = ((self.gait.t_in_step / dt + 1e-6).floor() as usize).min(nr - 1);
                // Standing resumes only at a touchdown (both feet down), when the monitor, solved
                // on exactly that support, has rho_input below theta_lb. A support narrower than a
                // standing stance (stepping in place narrows the feet, and on a narrow stance the
                // contact force floor leaves the OSC too little CoP range) never stands as it is:
                // the monitor's verdict there starts a return step, which widens it, and that
                // step's touchdown stands unless the monitor would step again at once (rho_input
                // at or above theta_ub; then stepping goes on). Measured on the MuJoCo mode switch
                // through Cassie's interface, on the estimate: standing on a 6-8 cm support drifted
                // off it within 1.5 s and stepped again. An earlier rule also started a return
                // step when the monitor, solved on the wide support from the state the stepping
                // plan predicted for the step's end, allowed standing; the LIPM misses the
                // reaction of the 27 cm lateral swing, and on the paper's hardware setup (danger
                // radius 0.8 m) the return touchdown found the CoM moving off the new support at
                // 0.1 m/s and fell.
                let finished_return = touchdown
                    && self
                        .return_step
                        .is_some_and(|(epoch, _)| epoch + 1 == self.gait.epoch)
                    && stand_ok
                    && self.rho_input_m < self.theta_ub;
                let narrow = touchdown && !finished_return && self.support_is_narrow();
                if narrow {
                    self.return_step = (self.below_count >= self.return_hold)
                        .then(|| (self.gait.epoch, self.return_target()));
                }
                if finished_return || (touchdown && !narrow && self.below_count >= self.return_hold)
                {
                    // Hold where the robot stands again: the monitor just judged this support
                    // with that reference, and the old point would make the standing MPC push
                    // the CoM off it (and step again). From there the hold point moves to the
                    // support's centre at RECENTRE_SPEED_MPS (the capture point may be at the
                    // edge of the CoP box).
                    self.hold_point = self.hold_reference(Which::Stand, x0);
                    self.recentre = Some((self.gait.feet_centre(), t_s));
                    self.gait.mode = Mode::Stand;
                    self.return_step = None;
                    self.below_count = 0;
                    self.above_count = 0;
                    self.cop = [self.stand.plan.cop[0][0], self.stand.plan.cop[0][1]];
                    self.last_plan =
                        Some((t_s, self.stand.input.first_dt_s, self.stand.plan.clone()));
                    return self.output(Some(Switch {
                        t_s,
                        from: Mode::Step,
                        to: Mode::Stand,
                    }));
                }
                match self.solve_step(t_s, x0, self.gait.stance, phase, tracks, command) {
                    Some((i, _)) => self.adopt_step_plan(t_s, i),
                    None => self.fallback_cop(t_s),
                }
                if let Some(f) = self.return_foothold() {
                    self.gait.next_foothold = Some(f);
                }
            }
        }
        self.output(None)
    }

    /// A run that starts stepping: fixes the first stance now, from the state at rest (the
    /// cheaper first plan, as [`Self::mpc_tick`] would choose it), so a backend can shift the
    /// CoM toward that foot before the other one lifts. `None` when not about to take a first
    /// step, or when neither plan solves (the first MPC tick then chooses).
    pub fn choose_first_stance_now(
        &mut self,
        t_s: f64,
        x0: [f64; 4],
        tracks: &Tracks,
        command: &Command,
    ) -> Option<Side> {
        if self.gait.mode != Mode::Step || !self.choose_first_stance {
            return None;
        }
        self.tick_solves = TickSolves::default();
        let (side, _) = self.cheaper_first_step(t_s, x0, 0, tracks, command)?;
        self.gait.stance = side;
        self.choose_first_stance = false;
        Some(side)
    }

    /// The stance side whose first stepping plan (at `phase_node`) is cheaper, and that plan's
    /// solver.
    fn cheaper_first_step(
        &mut self,
        t_s: f64,
        x0: [f64; 4],
        phase_node: usize,
        tracks: &Tracks,
        command: &Command,
    ) -> Option<(Side, usize)> {
        let mut best: Option<(Side, usize, f64)> = None;
        for s in [Side::Left, Side::Right] {
            if let Some((i, o)) = self.solve_step(t_s, x0, s, phase_node, tracks, command)
                && best.is_none_or(|b| o.total_cmp(&b.2).is_lt())
            {
                best = Some((s, i, o));
            }
        }
        best.map(|(s, i, _)| (s, i))
    }

    fn adopt_step_plan(&mut self, t_s: f64, i: usize) {
        let s = &self.steps[i];
        self.cop = [s.plan.cop[0][0], s.plan.cop[0][1]];
        self.gait.next_foothold = (s.plan.n_steps > 0).then(|| s.plan.footholds[0]);
        self.last_plan = Some((t_s, s.input.first_dt_s, s.plan.clone()));
    }

    /// Keeps following the last good plan at the interval matching the elapsed time.
    fn fallback_cop(&mut self, t_s: f64) {
        if let Some((t_plan, first_dt, plan)) = &self.last_plan {
            let el = t_s - t_plan;
            let k = if el < *first_dt {
                0
            } else {
                1 + ((el - first_dt) / mpc::STAND.dt_s) as usize
            };
            self.cop = plan.cop[k.min(NODES - 2)];
        }
    }

    fn output(&self, switch: Option<Switch>) -> PlannerOutput {
        PlannerOutput {
            cop: self.cop,
            mode: self.gait.mode,
            stance: (self.gait.mode == Mode::Step).then_some(self.gait.stance),
            rho_input_m: self.rho_input_m,
            solves: self.tick_solves,
            switch,
        }
    }

    /// Starts recording the QP data of every solve (for benchmarks and solver cross-checks).
    pub fn record_qps(&mut self) {
        for s in std::iter::once(&mut self.stand).chain(self.steps.iter_mut()) {
            s.recorded = Some(Vec::new());
        }
    }

    /// The recorded QP data per generated instance (instances without solves omitted).
    pub fn take_recorded(&mut self) -> Vec<(&'static Mpc, Vec<RecordedQp>)> {
        std::iter::once(&mut self.stand)
            .chain(self.steps.iter_mut())
            .filter_map(|s| {
                s.recorded
                    .take()
                    .filter(|r| !r.is_empty())
                    .map(|r| (s.mpc, r))
            })
            .collect()
    }

    /// The standing MPC's current inputs (tests and diagnostics).
    pub fn stand_input(&self) -> &Input {
        &self.stand.input
    }
}

/// Lateral CoM offset from the walking line and its rate on the symmetric period-two LIPM gait
/// with the feet alternately [`NOMINAL_STEP_WIDTH_M`]/2 either side of the line, `tau` after the
/// start of a step on `stance` (later steps alternate). In stance on a foot at `f`, the LIPM
/// orbit symmetric about mid-step and crossing the line at both step ends is
/// `y = f (1 - cosh(w (s - T/2)) / cosh(w T/2))`, `s` the time into that step.
fn lateral_orbit(stance: Side, tau: f64) -> [f64; 2] {
    let t = mpc::STAND.step_period_s;
    let w = mpc::STAND.omega2.sqrt();
    let j = (tau / t + 1e-9).floor().max(0.0);
    let s = tau - j * t;
    // Step j stands on the foot that future step j placed.
    let f = if places_left_foot(stance, j as usize) {
        NOMINAL_STEP_WIDTH_M / 2.0
    } else {
        -NOMINAL_STEP_WIDTH_M / 2.0
    };
    let c = (w * t / 2.0).cosh();
    let a = w * (s - t / 2.0);
    [f * (1.0 - a.cosh() / c), -f * w * a.sinh() / c]
}

/// Side of the foot placed by future step `j` (1-based) from a stance, as the generator
/// orders steps (`codegen::mpc::placed_side`): odd steps place the other foot.
fn places_left_foot(stance: Side, j: usize) -> bool {
    let placed = if j % 2 == 1 { stance.other() } else { stance };
    placed == Side::Left
}

#[derive(Debug, Clone, Copy)]
enum Which {
    Stand,
    Step(usize),
}

/// Whether an MPC of this kind has the quantity at all (stand MPCs plan no steps).
fn has_quantity(kind: VariantKind, t: Tunable) -> bool {
    use Tunable as T;
    !(kind == VariantKind::Stand
        && matches!(t, T::StepLength | T::CrossStepSlack | T::CrossMinWidth))
}

fn apply_override(input: &mut Input, t: Tunable, v: [f64; 2]) {
    use Tunable as T;
    let w = &mut input.weights;
    match t {
        T::TargetPosition => w.target_position = v[0],
        T::TargetVelocity => w.target_velocity = v[0],
        T::CopTracking => w.cop_tracking = v[0],
        T::CopSlack => w.cop_slack = v[0],
        T::AvoidanceSlack => w.avoidance_slack = v[0],
        T::StepLength => w.step_length = v,
        T::CrossStepSlack => w.cross_step_slack = v[0],
        T::UOff => input.u_off = v,
        T::CrossMinWidth => input.cross_min_width = v[0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An MPC solve that runs out of its budget fails and keeps the previous plan: with a zero
    /// budget every solve fails, the CoP stays finite and inside the standing support, and
    /// nothing switches; unbounded, the same tick solves.
    #[test]
    fn a_solve_out_of_budget_fails_and_keeps_the_plan() {
        let start = [[0.0, 0.135], [0.0, -0.135]];
        let x = [0.0, 0.2, 0.0, 0.1];
        let config = PlannerConfig {
            solve_budget_s: 0.0,
            ..PlannerConfig::default()
        };
        let mut p = Planner::new(&config, [0.0, 0.0], start).unwrap();
        for k in 0..5 {
            let o = p.mpc_tick(k as f64 * 0.005, x, &Tracks::default(), &Command::Hold);
            assert!(o.switch.is_none());
            assert!(
                o.cop.iter().all(|c| c.is_finite() && c.abs() <= 0.2),
                "{:?}",
                o.cop
            );
        }
        assert!(
            p.solve_count >= 5 && p.failures == p.solve_count,
            "{} of {}",
            p.failures,
            p.solve_count
        );
        let mut p = Planner::new(&PlannerConfig::default(), [0.0, 0.0], start).unwrap();
        p.mpc_tick(0.0, x, &Tracks::default(), &Command::Hold);
        assert_eq!(p.failures, 0);
    }

    /// A push that makes the planner step (the CoM at 0.6 m/s, on the LIPM): the first step
    /// starts one node into the step period, planned by the phase-1 stepping MPCs (both sides
    /// solved, no phase-0 one), and touches down 0.3 s after the switch, not 0.4 s.
    #[test]
    fn the_first_step_after_a_switch_is_one_node_short() {
        let start = [[0.0, 0.135], [0.0, -0.135]];
        let mut p = Planner::new(&PlannerConfig::default(), [0.0, 0.0], start).unwrap();
        let w = mpc::STAND.omega2.sqrt();
        let (mut x, mut cop) = ([0.0, 0.6, 0.0, 0.0], [0.0; 2]);
        let dt = 0.001;
        let mut switched = None;
        for k in 0..1000 {
            let t = k as f64 * dt;
            if k % 5 == 0 {
                let o = p.mpc_tick(t, x, &Tracks::default(), &Command::Hold);
                cop = o.cop;
                if let Some(s) = o.switch {
                    if s.to == Mode::Step {
                        assert!(switched.is_none());
                        switched = Some(t);
                        assert!((p.gait.t_in_step - 0.1).abs() < 1e-12);
                        for st in &p.steps {
                            let VariantKind::Step { phase_node, .. } = st.mpc.kind else {
                                continue;
                            };
                            assert_eq!(
                                st.last_solve.is_some(),
                                phase_node == 1,
                                "{:?}",
                                st.mpc.kind
                            );
                        }
                    } else {
                        break;
                    }
                }
            }
            for a in 0..2 {
                (x[2 * a], x[2 * a + 1]) =
                    cassie_support::mpc::lipm_flow(w, dt, x[2 * a], x[2 * a + 1], cop[a]);
            }
            if p.gait.advance_clock(dt).is_some() {
                let t_switch = switched.expect("a touchdown only after the switch");
                let first = t + dt - t_switch;
                assert!((first - 0.3).abs() < 1.5 * dt, "first step {first} s");
                return;
            }
        }
        panic!("no touchdown (switched at {switched:?})");
    }

    /// Stepping in place on a narrow support near the held point (the state stepping in place
    /// leaves in MuJoCo: feet 9 cm apart, CoM swaying 0.09 m/s at touchdown), on the LIPM: the
    /// planner widens the support with one return step (the swing foot lands beside the stance
    /// foot at the starting width) and stands at that touchdown, and only there.
    #[test]
    fn a_narrow_support_is_widened_by_one_return_step_before_standing() {
        let start = [[0.0, 0.135], [0.0, -0.135]];
        let mut p = Planner::new(&PlannerConfig::default(), [0.0, 0.0], start).unwrap();
        let mut g = Gait::new(Mode::Step, [[0.0, 0.045], [0.0, -0.045]]);
        g.stance = Side::Right;
        p.gait = g;
        let w = mpc::STAND.omega2.sqrt();
        let (mut x, mut cop) = ([0.0, 0.0, -0.01, -0.05], [0.0; 2]);
        let dt = 0.001;
        let mut touchdowns = Vec::new();
        let mut switch = None;
        for k in 0..4000 {
            let t = k as f64 * dt;
            if p.gait.t_in_step < 1e-9 || k % 5 == 0 {
                let o = p.mpc_tick(t, x, &Tracks::default(), &Command::Hold);
                cop = o.cop;
                if let Some(s) = o.switch {
                    switch = Some((s, p.gait.feet));
                    break;
                }
            }
            for a in 0..2 {
                (x[2 * a], x[2 * a + 1]) =
                    cassie_support::mpc::lipm_flow(w, dt, x[2 * a], x[2 * a + 1], cop[a]);
            }
            if let Some(td) = p.gait.advance_clock(dt) {
                touchdowns.push((td, p.gait.feet));
            }
        }
        let (s, feet) = switch.expect("returned to standing");
        assert_eq!((s.from, s.to), (Mode::Step, Mode::Stand));
        let width = |f: [[f64; 2]; 2]| (f[0][1] - f[1][1]).abs();
        // Standing on the starting width (the return foot lands exactly there on the LIPM).
        assert!((width(feet) - 0.27).abs() < 1e-9, "feet {feet:?}");
        // Every earlier touchdown was on a narrow support: one return step, not a wide gait.
        let (_, before) = touchdowns.split_last().expect("touchdowns");
        assert!(
            before.iter().all(|(_, f)| width(*f) < 0.2),
            "{touchdowns:?}"
        );
        // The return step's foot is beside the stance foot (same x).
        assert!((feet[0][0] - feet[1][0]).abs() < 1e-9, "feet {feet:?}");
    }

    /// The periodic-gait reference is a LIPM trajectory: `y'' = w^2 (y - f)` in every step (by
    /// central differences; 1e-6 is their truncation error at h = 1e-4 s), zero offset at every
    /// step boundary, and a velocity continuous across it (the sway does not jump at a
    /// touchdown: 1e-6 across 2e-9 s). A left stance sways toward +y.
    #[test]
    fn lateral_orbit_is_a_continuous_lipm_gait() {
        let t = mpc::STAND.step_period_s;
        let w2 = mpc::STAND.omega2;
        for stance in [Side::Left, Side::Right] {
            let f0 = if stance == Side::Left { 0.5 } else { -0.5 } * NOMINAL_STEP_WIDTH_M;
            assert!(lateral_orbit(stance, 0.5 * t)[0] * f0 > 0.0);
            for j in 0..4 {
                let tb = j as f64 * t;
                assert!(lateral_orbit(stance, tb)[0].abs() < 1e-12);
                if j > 0 {
                    let (a, b) = (
                        lateral_orbit(stance, tb - 1e-9),
                        lateral_orbit(stance, tb + 1e-9),
                    );
                    assert!(
                        (a[1] - b[1]).abs() < 1e-6,
                        "velocity jumps at {tb}: {a:?} {b:?}"
                    );
                }
                let f = if j % 2 == 0 { f0 } else { -f0 };
                for s in [0.05, 0.2, 0.33] {
                    let h = 1e-4;
                    let y = |x: f64| lateral_orbit(stance, tb + x)[0];
                    let acc = (y(s + h) - 2.0 * y(s) + y(s - h)) / (h * h);
                    assert!((acc - w2 * (y(s) - f)).abs() < 1e-6, "{acc} at {}", tb + s);
                    let vel = (y(s + h) - y(s - h)) / (2.0 * h);
                    assert!((vel - lateral_orbit(stance, tb + s)[1]).abs() < 1e-6);
                }
            }
        }
    }
}
