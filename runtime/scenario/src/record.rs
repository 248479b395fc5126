//! Collecting a run as it goes: the controller's telemetry (and, in simulation, the plant's
//! truth) into [`TickRecord`]s, with the run-level facts derived from them: footholds, switches,
//! solves, touchdowns, collisions.

use crate::log::{
    Foothold, MpcRecord, ObstacleInfo, OscStatus, RunLog, Side, TickRecord, WholeBodyRecord,
};
use crate::summary::RunResult;
use cassie_control::Mode;

/// The plant's true state at a tick's sampling instant (what a simulation knows and a robot
/// does not).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    pub com: [f64; 2],
    pub com_vel: [f64; 2],
    pub whole_body: Option<WholeBodyTruth>,
}

/// The full robot's true quantities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WholeBodyTruth {
    pub contact_forces: [[f64; 3]; 2],
    pub pelvis: [f64; 6],
    pub pelvis_vel: [f64; 3],
    pub com: [f64; 3],
}

/// Collects a run's records as it goes (preallocated for the run's ticks) and the run-level
/// facts derived from them: footholds, switches, solves, touchdowns, collisions.
#[derive(Debug)]
pub struct Recorder {
    scenario: String,
    theta_ub: f64,
    theta_lb: f64,
    obstacles: Vec<crate::scenario::Obstacle>,
    has_plant: bool,
    records: Vec<TickRecord>,
    footholds: Vec<Foothold>,
    switches: Vec<crate::summary::Switch>,
    solves: Vec<crate::summary::SolveRecord>,
    touchdowns: crate::summary::TouchdownCounts,
    /// The latest tick's (the counts are cumulative).
    estimator_rejects: cassie_control::estimator::RejectCounts,
    events: Vec<crate::summary::Event>,
    collided: Vec<bool>,
    whole_body: bool,
    safety: crate::summary::SafetyLog,
}

impl Recorder {
    /// For a run of `sc` of up to `n_ticks` ticks; `has_plant`: the records carry a plant's
    /// true state.
    pub fn new(sc: &crate::scenario::Scenario, n_ticks: usize, has_plant: bool) -> Self {
        Recorder {
            scenario: sc.name.clone(),
            theta_ub: sc.theta_ub,
            theta_lb: sc.theta_lb,
            obstacles: sc.obstacles.clone(),
            has_plant,
            records: Vec::with_capacity(n_ticks),
            footholds: Vec::new(),
            switches: Vec::new(),
            solves: Vec::new(),
            touchdowns: Default::default(),
            estimator_rejects: Default::default(),
            events: Vec::new(),
            collided: vec![false; sc.obstacles.len()],
            whole_body: false,
            safety: Default::default(),
        }
    }

    /// The supervisor's events of a tick. Without a plant (a robot run), the estimate's fall
    /// detector is the judge of a fall, so it is a failure event too.
    fn safety(&mut self, t: &cassie_control::Telemetry) {
        use cassie_control::supervisor::{SafetyMode, Trigger};
        let s = &t.safety;
        let log = &mut self.safety;
        for trigger in s.onsets.iter() {
            log.counts[trigger as usize] += 1;
            if log.events.len() < crate::summary::MAX_SAFETY_EVENTS {
                let fault = s.fault.filter(|_| {
                    matches!(
                        trigger,
                        Trigger::NonFiniteSensor | Trigger::SensorOutOfRange
                    )
                });
                log.events.push(crate::summary::SafetyEvent {
                    t_s: t.t_s,
                    trigger,
                    fault,
                    packet_age_s: s.packet_age_s,
                });
            } else {
                log.events_dropped += 1;
            }
            if trigger == Trigger::Fall && !self.has_plant {
                self.events.push(crate::summary::Event {
                    t_s: t.t_s,
                    kind: crate::summary::EventKind::Fall {
                        what: "the estimate's fall detector (pelvis tilt or height)",
                    },
                });
            }
        }
        if s.mode == SafetyMode::Damping {
            log.damping_ticks += 1;
            log.damping_since_s.get_or_insert(t.t_s);
        }
        log.clamped_torques += u64::from(s.clamped_mask.count_ones());
        log.nonfinite_torques += u64::from(s.nonfinite_mask.count_ones());
        log.final_mode = Some(s.mode);
    }

    pub fn records(&self) -> &[TickRecord] {
        &self.records
    }

    /// Records a failure event (fall, non-finite state, lost link).
    pub fn event(&mut self, e: crate::summary::Event) {
        self.events.push(e);
    }

    /// One whole-body controller tick, with the plant's truth where there is one.
    pub fn push_telemetry(&mut self, t: &cassie_control::Telemetry, truth: Option<Truth>) {
        let (com, com_vel) = match truth {
            Some(tr) => (tr.com, tr.com_vel),
            None => ([t.com[0], t.com[1]], [t.com_vel[0], t.com_vel[1]]),
        };
        let wt = truth.and_then(|tr| tr.whole_body);
        let nan3 = [f64::NAN; 3];
        let whole_body = WholeBodyRecord {
            torques: t.torque,
            contact_forces: wt.map_or([nan3; 2], |w| w.contact_forces),
            osc_contact_forces: t.osc_forces,
            pelvis_true: wt.map_or([f64::NAN; 6], |w| w.pelvis),
            pelvis_est: t.pelvis_est,
            pelvis_vel_true: wt.map_or(nan3, |w| w.pelvis_vel),
            pelvis_vel_est: t.pelvis_vel_est,
            pelvis_ref: t.pelvis_ref,
            com_true: wt.map_or(nan3, |w| w.com),
            // The CoM height is not tracked (the pelvis height is): no z reference.
            com_ref: [t.com_ref[0], t.com_ref[1], f64::NAN],
            speed_trim: t.speed_trim,
            osc_solve_us: t.timing.osc_us,
            estimator_us: t.timing.estimator_us,
            tick_us: t.timing.tick_us,
            osc_status: t.osc_status,
            safety_mode: Some(t.safety.mode),
        };
        self.safety(t);
        self.whole_body = true;
        self.estimator_rejects = t.estimator_rejects;
        let mpc = t.mpc.map(|m| {
            for s in m.solves.iter() {
                self.solves.push(*s);
            }
            mpc_record(&m.solves, m.late)
        });
        if let Some(s) = t.switch {
            self.switches.push(s);
        }
        if let Some(td) = t.touchdown {
            use cassie_control::controller::TouchdownKind as K;
            match td.kind {
                K::Early => self.touchdowns.early += 1,
                K::Late => self.touchdowns.late += 1,
                K::Undetected => self.touchdowns.undetected += 1,
            }
        }
        self.push(
            TickRecord {
                t_s: t.t_s,
                mode: t.mode,
                com_in_world: com,
                com_vel_in_world: com_vel,
                com_ctrl: [t.com[0], t.com[1]],
                com_vel_ctrl: [t.com_vel[0], t.com_vel[1]],
                cop_in_world: t.cop_in_world,
                cmd_vel: t.cmd_vel,
                left_foot_in_world: t.feet[0],
                right_foot_in_world: t.feet[1],
                stance: t.stance,
                rho_input_m: t.rho_input_m,
                obstacles_in_world: Vec::new(),
                clearance_m: f64::INFINITY,
                mpc,
                whole_body: Some(whole_body),
            },
            t.touchdown.map(|td| (td.side, td.pos_in_world)),
        );
    }

    /// One reduced-model tick: the planner's output in force and the plant's exact state (the
    /// planner's state too). `solved`: the planner solved this tick.
    pub fn push_lipm(
        &mut self,
        t_s: f64,
        out: &cassie_control::PlannerOutput,
        solved: bool,
        state: [f64; 4],
        gait: &cassie_control::Gait,
        cmd_vel: [f64; 2],
    ) {
        let mpc = solved.then(|| {
            for s in out.solves.iter() {
                self.solves.push(*s);
            }
            if let Some(s) = out.switch {
                self.switches.push(s);
            }
            mpc_record(&out.solves, false)
        });
        let com = [state[0], state[2]];
        let vel = [state[1], state[3]];
        self.push(
            TickRecord {
                t_s,
                mode: out.mode,
                com_in_world: com,
                com_vel_in_world: vel,
                com_ctrl: com,
                com_vel_ctrl: vel,
                cop_in_world: out.cop,
                cmd_vel,
                left_foot_in_world: gait.feet[0],
                right_foot_in_world: gait.feet[1],
                stance: out.stance,
                rho_input_m: out.rho_input_m,
                obstacles_in_world: Vec::new(),
                clearance_m: f64::INFINITY,
                mpc,
                whole_body: None,
            },
            None,
        );
    }

    /// A tick of the plant alone (the simulator server, which sees the controller only through
    /// its torques): the controller's fields are NaN, the mode is not known (`Stand`).
    pub fn push_plant(&mut self, t_s: f64, truth: Truth) {
        let nan2 = [f64::NAN; 2];
        let nan3 = [f64::NAN; 3];
        let wt = truth.whole_body;
        let whole_body = wt.map(|w| WholeBodyRecord {
            torques: [f64::NAN; 10],
            contact_forces: w.contact_forces,
            osc_contact_forces: [f64::NAN; 12],
            pelvis_true: w.pelvis,
            pelvis_est: [f64::NAN; 6],
            pelvis_vel_true: w.pelvis_vel,
            pelvis_vel_est: nan3,
            pelvis_ref: nan3,
            com_true: w.com,
            com_ref: nan3,
            speed_trim: nan2,
            osc_solve_us: f64::NAN,
            estimator_us: f64::NAN,
            tick_us: f64::NAN,
            osc_status: OscStatus::Skipped,
            safety_mode: None,
        });
        self.whole_body |= whole_body.is_some();
        self.push(
            TickRecord {
                t_s,
                mode: Mode::Stand,
                com_in_world: truth.com,
                com_vel_in_world: truth.com_vel,
                com_ctrl: nan2,
                com_vel_ctrl: nan2,
                cop_in_world: nan2,
                cmd_vel: nan2,
                left_foot_in_world: nan2,
                right_foot_in_world: nan2,
                stance: None,
                rho_input_m: f64::NAN,
                obstacles_in_world: Vec::new(),
                clearance_m: f64::INFINITY,
                mpc: None,
                whole_body,
            },
            None,
        );
    }

    /// A reduced-model touchdown (the foot lands where and when it is placed).
    pub fn touchdown(&mut self, t_s: f64, side: Side, pos: [f64; 2]) {
        self.footholds.push(Foothold {
            t_s,
            side,
            pos_in_world: pos,
        });
    }

    /// Adds the world's view (obstacle centres, clearance on the record's CoM, collisions) and
    /// stores the record; the first record also places the starting feet.
    fn push(&mut self, mut r: TickRecord, touchdown: Option<(Side, [f64; 2])>) {
        if self.records.is_empty() {
            for (side, pos) in [
                (Side::Left, r.left_foot_in_world),
                (Side::Right, r.right_foot_in_world),
            ] {
                self.footholds.push(Foothold {
                    t_s: 0.0,
                    side,
                    pos_in_world: pos,
                });
            }
        }
        if let Some((side, pos)) = touchdown {
            self.touchdown(r.t_s, side, pos);
        }
        let t = r.t_s;
        r.obstacles_in_world = self
            .obstacles
            .iter()
            .map(|o| {
                if o.present_at(t) {
                    o.centre_at(t)
                } else {
                    [f64::NAN; 2]
                }
            })
            .collect();
        let com = r.com_in_world;
        r.clearance_m = f64::INFINITY;
        for (i, o) in self.obstacles.iter().enumerate() {
            if !o.present_at(t) {
                continue;
            }
            let c = o.centre_at(t);
            let d = (c[0] - com[0]).hypot(c[1] - com[1]) - o.radius_m;
            r.clearance_m = r.clearance_m.min(d);
            if d < 0.0 && !self.collided[i] {
                self.collided[i] = true;
                self.events.push(crate::summary::Event {
                    t_s: t,
                    kind: crate::summary::EventKind::Collision { obstacle: i },
                });
            }
        }
        self.records.push(r);
    }

    /// The finished run.
    pub fn finish(self, robot_image: Option<Result<std::path::PathBuf, String>>) -> RunResult {
        // Every foothold after the two initial placements is a touchdown.
        let steps_taken = self.footholds.len().saturating_sub(2);
        let log = RunLog {
            scenario: self.scenario,
            theta_ub: self.theta_ub,
            theta_lb: self.theta_lb,
            has_plant: self.has_plant,
            records: self.records,
            footholds: self.footholds,
            obstacles: self
                .obstacles
                .iter()
                .map(|o| ObstacleInfo {
                    radius_m: o.radius_m,
                    danger_radius_m: o.danger_radius_m,
                })
                .collect(),
        };
        RunResult {
            log,
            events: self.events,
            switches: self.switches,
            solves: self.solves,
            steps_taken,
            touchdowns: self.whole_body.then_some(self.touchdowns),
            estimator_rejects: self.whole_body.then_some(self.estimator_rejects.into()),
            robot_image,
            safety: self.safety,
        }
    }
}

fn mpc_record(solves: &cassie_control::planner::TickSolves, late: bool) -> MpcRecord {
    let n = |f: &dyn Fn(&crate::summary::SolveRecord) -> bool| {
        u8::try_from(solves.iter().filter(|s| f(s)).count()).unwrap_or(u8::MAX)
    };
    MpcRecord {
        solves: n(&|_| true),
        failures: n(&|s| !s.ok),
        fallbacks: n(&|s| s.fallback),
        time_us: solves.time_us(),
        late,
    }
}
