//! Backend `lipm`: a true linear inverted pendulum plant driven by the planned CoP.
//!
//! The plant is integrated exactly (closed-form hyperbolic solution for a CoP held constant over
//! each 1 ms tick), unlike the MPC's forward-Euler model at dt = 0.1 s, so model mismatch is
//! real. The MPC runs at 200 Hz on the measured (here: exact) state.

use crate::log::{Foothold, Mode, ObstacleInfo, RunLog, Side, TickRecord};
use crate::obstacles;
use crate::planner::{Planner, PlannerError, SUPPORT_HALF_EXTENT_M};
use crate::scenario::Scenario;
use crate::summary::{Event, EventKind, RunResult};

/// Plant tick, seconds (1 kHz).
pub const PLANT_DT_S: f64 = 0.001;
/// MPC period in plant ticks (200 Hz).
pub const MPC_EVERY_TICKS: usize = 5;
/// Standing foot placement of the reduced model: feet at y = +-0.135 m (Cassie's stance).
pub const STANCE_HALF_WIDTH_M: f64 = 0.135;

/// Initial CoM of a reduced-model run (the planner's hold point and the plant's start).
pub const START_COM: [f64; 2] = [0.0, 0.0];

/// LIPM state per axis `[p, v]` with `omega = sqrt(g / z0)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LipmPlant {
    pub omega: f64,
    /// `[px, vx, py, vy]`.
    pub x: [f64; 4],
}

impl LipmPlant {
    /// Exact propagation over `dt` with the CoP `u` held constant:
    /// `p(t) = u + (p0 - u) cosh(wt) + v0/w sinh(wt)`, `v(t) = (p0 - u) w sinh(wt) + v0 cosh(wt)`.
    pub fn step(&mut self, u: [f64; 2], dt: f64) {
        let (c, s) = ((self.omega * dt).cosh(), (self.omega * dt).sinh());
        for (axis, &ua) in u.iter().enumerate() {
            let (p, v) = (self.x[2 * axis], self.x[2 * axis + 1]);
            let e = p - ua;
            self.x[2 * axis] = ua + e * c + v / self.omega * s;
            self.x[2 * axis + 1] = e * self.omega * s + v * c;
        }
    }
}

/// Runs a scenario on the reduced-order plant. `progress` gets the fraction done.
pub fn run(sc: &Scenario, progress: impl FnMut(f64)) -> Result<RunResult, PlannerError> {
    let mut planner = start_planner(sc)?;
    Ok(run_with(sc, &mut planner, progress))
}

/// The planner of a reduced-model run: CoM at the origin between feet at y = +-0.135 m.
pub fn start_planner(sc: &Scenario) -> Result<Planner, PlannerError> {
    Planner::new(
        sc,
        [0.0, 0.0],
        [[0.0, STANCE_HALF_WIDTH_M], [0.0, -STANCE_HALF_WIDTH_M]],
    )
}

/// Runs a scenario with a given planner (e.g. one recording its QPs).
pub fn run_with(sc: &Scenario, planner: &mut Planner, mut progress: impl FnMut(f64)) -> RunResult {
    let com0 = START_COM;
    let feet = planner.feet;
    let omega = cassie_generated::mpc::STAND.omega2.sqrt();
    let mut plant = LipmPlant {
        omega,
        x: [com0[0], 0.0, com0[1], 0.0],
    };
    let n_ticks = (sc.duration_s / PLANT_DT_S).round() as usize;
    let mut records = Vec::with_capacity(n_ticks);
    let mut footholds = vec![
        Foothold {
            t_s: 0.0,
            side: Side::Left,
            pos_in_world: feet[0],
        },
        Foothold {
            t_s: 0.0,
            side: Side::Right,
            pos_in_world: feet[1],
        },
    ];
    let mut events = Vec::new();
    let mut out = None;
    let mut n_solves_seen = 0;
    let mut collided = vec![false; sc.obstacles.len()];
    for tick in 0..n_ticks {
        let t_s = tick as f64 * PLANT_DT_S;
        let mut solve_time_us = None;
        if tick % MPC_EVERY_TICKS == 0 || out.is_none() {
            out = Some(planner.mpc_tick(t_s, plant.x));
            let new = &planner.solves[n_solves_seen..];
            solve_time_us = Some(new.iter().map(|s| s.time_us).sum());
            n_solves_seen = planner.solves.len();
        }
        let Some(o) = out else { break };
        let com = [plant.x[0], plant.x[2]];

        // Failure checks: collision (F1) with any present obstacle; balance lost (F2) when the
        // commanded CoP leaves the physical support of the standing feet.
        for (i, ob) in sc.obstacles.iter().enumerate() {
            if ob.present_at(t_s) && !collided[i] {
                let c = ob.centre_at(t_s);
                if (c[0] - com[0]).hypot(c[1] - com[1]) < ob.radius_m {
                    collided[i] = true;
                    events.push(Event {
                        t_s,
                        kind: EventKind::Collision { obstacle: i },
                    });
                }
            }
        }
        let mut fell = false;
        if o.mode == Mode::Stand {
            let c = planner.feet_centre();
            if (0..2).any(|a| (o.cop[a] - c[a]).abs() > SUPPORT_HALF_EXTENT_M[a] + 1e-9) {
                events.push(Event {
                    t_s,
                    kind: EventKind::SupportLeft {
                        cop: o.cop,
                        centre: c,
                    },
                });
                fell = true;
            }
        }
        if !plant.x.iter().all(|x| x.is_finite()) {
            events.push(Event {
                t_s,
                kind: EventKind::NonFinite,
            });
            fell = true;
        }

        records.push(TickRecord {
            t_s,
            mode: o.mode,
            com_in_world: com,
            com_vel_in_world: [plant.x[1], plant.x[3]],
            cop_in_world: o.cop,
            cmd_vel: sc.command.velocity_at(t_s),
            left_foot_in_world: planner.feet[0],
            right_foot_in_world: planner.feet[1],
            stance: o.stance,
            rho_input_m: o.rho_input_m,
            obstacles_in_world: sc
                .obstacles
                .iter()
                .map(|ob| {
                    if ob.present_at(t_s) {
                        ob.centre_at(t_s)
                    } else {
                        [f64::NAN; 2]
                    }
                })
                .collect(),
            clearance_m: obstacles::clearance(&sc.obstacles, t_s, com),
            solve_time_us,
            whole_body: None,
        });
        if fell {
            break;
        }

        plant.step(o.cop, PLANT_DT_S);
        if let Some((side, pos)) = planner.advance_clock(PLANT_DT_S) {
            footholds.push(Foothold {
                t_s: t_s + PLANT_DT_S,
                side,
                pos_in_world: pos,
            });
            // Re-plan at once on the new support (and let the planner decide to stand).
            out = None;
        }
        if tick % 500 == 0 {
            progress(tick as f64 / n_ticks as f64);
        }
    }
    progress(1.0);
    // Every foothold after the two initial placements is a touchdown.
    let steps_taken = footholds.len() - 2;
    let log = RunLog {
        scenario: sc.name.clone(),
        theta_ub: sc.theta_ub,
        theta_lb: sc.theta_lb,
        records,
        footholds,
        obstacles: sc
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
        events,
        switches: planner.switches.clone(),
        solves: planner.solves.clone(),
        steps_taken,
        touchdowns: None,
        robot_image: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_step_matches_fine_euler() {
        let mut a = LipmPlant {
            omega: 3.3,
            x: [0.1, -0.2, 0.05, 0.3],
        };
        let mut b = a;
        a.step([0.02, -0.01], 0.01);
        let n = 100_000;
        let h = 0.01 / n as f64;
        for _ in 0..n {
            for axis in 0..2 {
                let u = [0.02, -0.01][axis];
                let (p, v) = (b.x[2 * axis], b.x[2 * axis + 1]);
                b.x[2 * axis] = p + h * v;
                b.x[2 * axis + 1] = v + h * b.omega * b.omega * (p - u);
            }
        }
        // Euler with h = 1e-7 s has O(h) error ~1e-8 over the interval.
        for i in 0..4 {
            assert!(
                (a.x[i] - b.x[i]).abs() < 1e-7,
                "{i}: {} vs {}",
                a.x[i],
                b.x[i]
            );
        }
    }

    #[test]
    fn equilibrium_over_the_cop_is_kept() {
        let mut a = LipmPlant {
            omega: 3.3,
            x: [0.04, 0.0, -0.02, 0.0],
        };
        a.step([0.04, -0.02], 0.5);
        assert!(
            a.x.iter()
                .zip([0.04, 0.0, -0.02, 0.0])
                .all(|(x, y)| (x - y).abs() < 1e-12)
        );
    }
}
