//! The planner on bad input: a non-finite measured state must not panic, must be counted as a
//! failed solve, and must leave a finite CoP (the fallback follows the last good plan); a finite
//! state afterwards solves again. An obstacle centred exactly on the CoM (no direction to push
//! the CoM away along) must not break a run either.

use cassie_control::planner::{Planner, PlannerOutput, SolveRecord};
use cassie_control::{Command, Mode, Tracks};
use cassie_scenario::scenario::Scenario;
use cassie_support::diag::SourceFile;
use std::panic::{AssertUnwindSafe, catch_unwind};

/// Robot placement used by the `lipm` backend (`cassie_sim::lipm::run`).
const COM0: [f64; 2] = [0.0, 0.0];
const FEET: [[f64; 2]; 2] = [[0.0, 0.135], [0.0, -0.135]];
/// MPC period of the loop (200 Hz) and plant tick (1 kHz).
const MPC_DT_S: f64 = 0.005;
const PLANT_DT_S: f64 = 0.001;

fn scenario(name: &str, body: &str) -> Scenario {
    let text = format!("name = \"{name}\"\nbackend = \"lipm\"\n{body}");
    Scenario::parse(SourceFile {
        name: format!("{name}.toml"),
        text,
    })
    .unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Standing with an obstacle nearby (half-spaces active), and walking forward.
fn robustness_scenarios() -> Vec<Scenario> {
    vec![
        scenario(
            "stand_near_obstacle",
            "duration_s = 2.0\nstart_mode = \"stand\"\n[command]\nkind = \"hold\"\n\
             [[obstacle]]\nposition = [0.6, 0.0]\nradius = 0.2\ndanger_radius = 0.5\n",
        ),
        scenario(
            "walk_forward",
            "duration_s = 2.0\nstart_mode = \"step\"\n[command]\nkind = \"velocity\"\n\
             velocity = [0.5, 0.0]\n",
        ),
    ]
}

/// Runs the planner as the loop does (MPC every 5 ms, step clock every 1 ms) and returns the
/// output; the state is whatever the caller feeds, not a simulated plant.
struct Driver {
    planner: Planner,
    scenario: Scenario,
    command: Command,
    t_s: f64,
    /// The solves of the last tick.
    last: Vec<SolveRecord>,
}

impl Driver {
    fn new(sc: &Scenario) -> Self {
        let planner = Planner::new(&sc.planner_config(), COM0, FEET)
            .unwrap_or_else(|e| panic!("{}: {e}", sc.name));
        Self {
            planner,
            scenario: sc.clone(),
            command: sc.control_command(),
            t_s: 0.0,
            last: Vec::new(),
        }
    }

    /// One MPC tick at the current time, inside catch_unwind, then 5 ms of step clock.
    fn tick(&mut self, x0: [f64; 4]) -> PlannerOutput {
        let t_s = self.t_s;
        let mut tracks = Tracks::default();
        self.scenario.tracks_at(t_s, &mut tracks);
        let planner = &mut self.planner;
        let command = &self.command;
        let out = catch_unwind(AssertUnwindSafe(|| {
            planner.mpc_tick(t_s, x0, &tracks, command)
        }))
        .unwrap_or_else(|_| panic!("mpc_tick panicked at t = {t_s} on x0 = {x0:?}"));
        for _ in 0..(MPC_DT_S / PLANT_DT_S).round() as usize {
            self.planner.gait.advance_clock(PLANT_DT_S);
        }
        self.t_s += MPC_DT_S;
        self.last = out.solves.iter().copied().collect();
        out
    }
}

fn assert_finite_output(what: &str, o: &PlannerOutput) {
    assert!(
        o.cop.iter().all(|x| x.is_finite()),
        "{what}: non-finite CoP {:?}",
        o.cop
    );
    assert!(
        o.rho_input_m.is_finite(),
        "{what}: rho_input {}",
        o.rho_input_m
    );
}

/// A plausible measured state near `com`, moving with the command.
fn nominal_state(sc: &Scenario, t_s: f64) -> [f64; 4] {
    let v = sc.command.velocity_at(t_s);
    [v[0] * t_s, v[0], v[1] * t_s, v[1]]
}

#[test]
fn non_finite_state_counts_a_failure_keeps_a_finite_cop_and_recovers() {
    let bad_values = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    let mut modes_seen = Vec::new();
    for sc in robustness_scenarios() {
        for (bi, &bad) in bad_values.iter().enumerate() {
            for component in 0..4 {
                let mut d = Driver::new(&sc);
                // A few good ticks, so there is a last good plan to fall back on.
                let mut last_good = None;
                for _ in 0..10 {
                    let x = nominal_state(&sc, d.t_s);
                    let o = d.tick(x);
                    assert_finite_output(&format!("{} warm-up", sc.name), &o);
                    last_good = Some(o);
                }
                assert_eq!(d.planner.failures, 0, "{}: warm-up solves failed", sc.name);
                let mode_before = d.planner.gait.mode;
                modes_seen.push(mode_before);
                let last_good = last_good.unwrap();

                // Non-finite ticks: each one is a failed (not attempted) solve.
                for n in 0..3 {
                    let mut x = nominal_state(&sc, d.t_s);
                    x[component] = bad;
                    let failures_before = d.planner.failures;
                    let what = format!("{}: x0[{component}] = {bad} (tick {n})", sc.name);
                    let o = d.tick(x);
                    assert_finite_output(&what, &o);
                    assert!(
                        d.planner.failures > failures_before,
                        "{what}: no failure counted"
                    );
                    let new = &d.last;
                    assert!(
                        !new.is_empty() && new.iter().all(|s| !s.ok),
                        "{what}: solves recorded as ok: {new:?}"
                    );
                    // The fallback keeps following the last plan: no jump to a default CoP.
                    let jump = (o.cop[0] - last_good.cop[0]).hypot(o.cop[1] - last_good.cop[1]);
                    assert!(jump < 0.5, "{what}: CoP jumped {jump} m to {:?}", o.cop);
                    // No mode switch on garbage.
                    assert_eq!(d.planner.gait.mode, mode_before, "{what}: mode switched");
                }

                // Recovery: finite states solve again.
                let failures_after_bad = d.planner.failures;
                for n in 0..5 {
                    let x = nominal_state(&sc, d.t_s);
                    let o = d.tick(x);
                    let what = format!("{}: recovery tick {n} after {bad}", sc.name);
                    assert_finite_output(&what, &o);
                    let new = &d.last;
                    assert!(
                        !new.is_empty() && new.iter().all(|s| s.ok),
                        "{what}: {new:?}"
                    );
                }
                assert_eq!(
                    d.planner.failures, failures_after_bad,
                    "{}: failures after recovery",
                    sc.name
                );
                // Keep the matrix small where it adds nothing: inf/-inf on one component.
                if bi > 0 {
                    break;
                }
            }
        }
    }
    // Both fallbacks (standing plan, stepping plan) were exercised.
    assert!(
        modes_seen.contains(&Mode::Stand) && modes_seen.contains(&Mode::Step),
        "modes exercised: {modes_seen:?}"
    );
}

/// The very first tick is non-finite: there is no plan to fall back on, and the CoP must still
/// be finite (the initial feet centre), with the failure counted.
#[test]
fn non_finite_first_tick_without_a_previous_plan() {
    for sc in robustness_scenarios() {
        let mut d = Driver::new(&sc);
        let o = d.tick([f64::NAN; 4]);
        assert_finite_output(&sc.name, &o);
        assert!(d.planner.failures >= 1, "{}", sc.name);
        let o = d.tick(nominal_state(&sc, d.t_s));
        assert_finite_output(&sc.name, &o);
        assert!(
            d.last.last().is_some_and(|s| s.ok),
            "{}: {:?}",
            sc.name,
            d.last.last()
        );
    }
}

/// Huge but finite states (a diverged estimator) must not panic either, and keep the CoP finite.
#[test]
fn huge_finite_state_does_not_panic() {
    for sc in robustness_scenarios() {
        let mut d = Driver::new(&sc);
        for _ in 0..3 {
            let o = d.tick(nominal_state(&sc, d.t_s));
            assert_finite_output(&sc.name, &o);
        }
        for x in [
            [1e12, 0.0, 0.0, 0.0],
            [0.0, 1e12, 0.0, -1e12],
            [1e300, 1e300, -1e300, -1e300],
            [f64::MAX, 0.0, f64::MIN, 0.0],
        ] {
            let o = d.tick(x);
            assert_finite_output(&format!("{}: x0 = {x:?}", sc.name), &o);
        }
        for _ in 0..3 {
            let o = d.tick(nominal_state(&sc, d.t_s));
            assert_finite_output(&sc.name, &o);
        }
        assert!(
            d.last.last().is_some_and(|s| s.ok),
            "{}: no recovery after huge states: {:?}",
            sc.name,
            d.last.last()
        );
    }
}

/// An obstacle whose centre is exactly the CoM at t = 0: the linearisation direction
/// `(p_lin - o) / |p_lin - o|` is 0/0 and the planner must use its fallback direction. The run
/// must not panic and must log finite values throughout (collision events are expected).
#[test]
fn obstacle_on_the_com_at_start_runs_with_finite_logs() {
    let cases = [
        (
            "static_on_com_stand",
            "start_mode = \"stand\"\n[command]\nkind = \"hold\"\n\
             [[obstacle]]\nposition = [0.0, 0.0]\nradius = 0.3\ndanger_radius = 0.9\n",
        ),
        (
            "static_on_com_current_com",
            "start_mode = \"stand\"\n[command]\nkind = \"hold\"\n\
             [[obstacle]]\nposition = [0.0, 0.0]\nradius = 0.3\ndanger_radius = 0.9\n\
             [planner]\nlinearization = \"current_com\"\n",
        ),
        (
            "moving_on_com_step",
            "start_mode = \"step\"\n[command]\nkind = \"hold\"\n\
             [[obstacle]]\nposition = [0.0, 0.0]\nvelocity = [0.0, -0.25]\nradius = 0.3\n\
             danger_radius = 0.9\n",
        ),
        (
            "zero_radius_on_com",
            "start_mode = \"stand\"\n[command]\nkind = \"hold\"\n\
             [[obstacle]]\nposition = [0.0, 0.0]\nradius = 0.0\ndanger_radius = 0.0\n",
        ),
    ];
    for (name, body) in cases {
        let sc = scenario(name, &format!("duration_s = 1.0\n{body}"));
        let r = catch_unwind(AssertUnwindSafe(|| cassie_sim::simulate(&sc, |_| {})))
            .unwrap_or_else(|p| {
                panic!(
                    "{name}: simulate panicked: {:?}",
                    p.downcast_ref::<String>()
                        .map(String::as_str)
                        .or(p.downcast_ref::<&str>().copied())
                )
            });
        let (result, summary) = r.unwrap_or_else(|e| panic!("{name}: {e}"));
        let recs = &result.log.records;
        assert!(!recs.is_empty(), "{name}: no records");
        for rec in recs {
            let vals = [
                rec.com_in_world[0],
                rec.com_in_world[1],
                rec.com_vel_in_world[0],
                rec.com_vel_in_world[1],
                rec.cop_in_world[0],
                rec.cop_in_world[1],
                rec.rho_input_m,
                rec.left_foot_in_world[0],
                rec.left_foot_in_world[1],
                rec.right_foot_in_world[0],
                rec.right_foot_in_world[1],
            ];
            assert!(
                vals.iter().all(|v| v.is_finite()),
                "{name}: non-finite log at t = {}: {vals:?}",
                rec.t_s
            );
            // Clearance is finite while the obstacle is present (it is, for the whole run).
            assert!(
                rec.clearance_m.is_finite(),
                "{name}: clearance at {}",
                rec.t_s
            );
            if let Some(us) = rec.mpc.map(|m| m.time_us) {
                assert!(us.is_finite() && us >= 0.0, "{name}: solve time {us}");
            }
        }
        assert!(
            !result
                .events
                .iter()
                .any(|e| matches!(e.kind, cassie_scenario::summary::EventKind::NonFinite)),
            "{name}: non-finite state event: {:?}",
            result.events
        );
        // The fallback direction gives a well-posed QP: the solves succeed.
        let failures = result.solves.iter().filter(|s| !s.ok).count();
        assert_eq!(failures, 0, "{name}: {failures} failed solves");
        assert!(summary.max_rho_input.is_finite(), "{name}");
        if sc.obstacles[0].radius_m > 0.0 {
            // Inside the obstacle from the first tick: a collision (F1) is the right outcome.
            assert_eq!(
                summary.outcome.code(),
                "F1",
                "{name}: {:?}",
                summary.outcome
            );
        }
    }
}
