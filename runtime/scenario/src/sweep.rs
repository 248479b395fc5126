//! Robustness sweep: a scenario and a few nearby variants, run side by side.
//!
//! The closed loops here are chaotic: a change at the QP solver's tolerance can flip a single
//! MuJoCo run between walking and falling, so one passing run says little about a change. A
//! sweep runs the scenario as written and variants a user could plausibly have written instead
//! (the other QP solver, a pelvis 5 cm lower or higher, the other state source, a longer run)
//! and reports whether each ends as the nominal run does. On request it adds runs with other
//! seeds of the simulated IMU's errors: the same robot with another VN-100, whose attitude error
//! alone flipped whole sets of runs (README, "The attitude from the floor").

use crate::scenario::{Backend, Linearization, RobotIo, Scenario, SolverChoice, StateSource};
use crate::summary::{Outcome, Summary};

/// Pelvis height change of the height variants, metres.
pub const HEIGHT_STEP_M: f64 = 0.05;
/// Duration factor of the longer variant.
pub const LONGER: f64 = 1.3;

/// `x` rounded to `1 / per_unit` (a variant's value as a user would write it in the file: the
/// loops are chaotic enough that 0.9 + 0.05 = 0.9500000000000001 and 0.95 end differently).
fn as_written(x: f64, per_unit: f64) -> f64 {
    (x * per_unit).round() / per_unit
}

/// One scenario of a sweep, named for the table.
#[derive(Debug, Clone)]
pub struct Variant {
    pub name: String,
    pub scenario: Scenario,
}

/// Why a sweep cannot add sensor-seed variants to a scenario.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SeedsError {
    #[error("--seeds needs a MuJoCo scenario (the reduced model has no sensors)")]
    NotMujoco,
    #[error(
        "--seeds needs `[mujoco] robot_io = \"cassie\"`: the ideal interface's sensors are exact, so every seed runs the same"
    )]
    IdealSensors,
}

/// The nominal scenario first, then its variants (each differs from it in one setting), then
/// `seeds` runs with the IMU error seeds after the scenario's own (`[mujoco] sensor_seed`).
pub fn variants_with_seeds(sc: &Scenario, seeds: u64) -> Result<Vec<Variant>, SeedsError> {
    let mut out = variants(sc);
    if seeds == 0 {
        return Ok(out);
    }
    if sc.backend != Backend::Mujoco {
        return Err(SeedsError::NotMujoco);
    }
    if sc.mujoco.robot_io != RobotIo::Cassie {
        return Err(SeedsError::IdealSensors);
    }
    for k in 1..=seeds {
        let seed = sc.mujoco.sensor_seed.wrapping_add(k);
        let mut v = sc.clone();
        v.mujoco.sensor_seed = seed;
        out.push(Variant {
            name: format!("sensor seed {seed}"),
            scenario: v,
        });
    }
    Ok(out)
}

/// The nominal scenario first, then its variants (each differs from it in one setting).
pub fn variants(sc: &Scenario) -> Vec<Variant> {
    let mut out = vec![Variant {
        name: "nominal".into(),
        scenario: sc.clone(),
    }];
    let mut add = |name: String, f: &dyn Fn(&mut Scenario)| {
        let mut v = sc.clone();
        f(&mut v);
        out.push(Variant { name, scenario: v });
    };
    let other = match sc.solver {
        SolverChoice::Generated => SolverChoice::Clarabel,
        SolverChoice::Clarabel => SolverChoice::Generated,
    };
    add(format!("solver {}", solver_name(other)), &|v| {
        v.solver = other
    });
    match sc.backend {
        Backend::Mujoco => {
            for dz in [-HEIGHT_STEP_M, HEIGHT_STEP_M] {
                let h = as_written(sc.mujoco.pelvis_height_m + dz, 1e3);
                add(format!("pelvis {h} m"), &|v| v.mujoco.pelvis_height_m = h);
            }
            let state = match sc.mujoco.state {
                StateSource::GroundTruth => StateSource::Estimated,
                StateSource::Estimated => StateSource::GroundTruth,
            };
            let name = match state {
                StateSource::GroundTruth => "state ground_truth",
                StateSource::Estimated => "state estimated",
            };
            add(name.into(), &|v| v.mujoco.state = state);
        }
        Backend::Lipm => {
            let lin = match sc.linearization {
                Linearization::PreviousPlan => Linearization::CurrentCom,
                Linearization::CurrentCom => Linearization::PreviousPlan,
            };
            let name = match lin {
                Linearization::PreviousPlan => "linearization previous_plan",
                Linearization::CurrentCom => "linearization current_com",
            };
            add(name.into(), &|v| v.linearization = lin);
        }
    }
    let d = as_written(sc.duration_s * LONGER, 1e3);
    add(format!("duration {d:.1} s"), &|v| v.duration_s = d);
    out
}

fn solver_name(s: SolverChoice) -> &'static str {
    match s {
        SolverChoice::Generated => "generated",
        SolverChoice::Clarabel => "clarabel",
    }
}

/// Header of [`row`]'s table.
pub const HEADER: &str = "variant                       outcome  ran (s)  fell (s)  mean v (m/s)      min clearance  switches  steps";

/// One table row: the variant's outcome, how long it ran, when it fell, the mean velocity of the
/// summary's window, the minimum clearance, and its switch and step counts.
pub fn row(name: &str, s: &Summary) -> String {
    let v = s.velocity_tracking.mean_velocity_mps;
    format!(
        "{name:<29} {:<8} {:>7.2}  {:>8}  ({:>+6.3}, {:>+6.3})  {:>13}  {:>8}  {:>5}",
        s.outcome.code(),
        s.simulated_s,
        s.balance_lost_t_s.map_or("-".into(), |t| format!("{t:.2}")),
        v[0],
        v[1],
        s.min_clearance_m
            .map_or("-".into(), |c| format!("{c:.3} m")),
        s.mode_switches.len(),
        s.steps_taken,
    )
}

/// How many of `outcomes` (the variants, nominal excluded) end as the nominal run did.
pub fn agreeing(nominal: Outcome, outcomes: &[Option<Outcome>]) -> usize {
    outcomes.iter().filter(|o| **o == Some(nominal)).count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn load(rel: &str) -> Scenario {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(rel);
        Scenario::load(&p).unwrap_or_else(|e| panic!("{rel}: {e:?}"))
    }

    /// Each variant changes exactly the one setting it is named for.
    #[test]
    fn variants_change_one_setting_each() {
        let sc = load("specs/scenarios/mujoco/static_obstacle.toml");
        let vs = variants(&sc);
        let names: Vec<_> = vs.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "nominal",
                "solver clarabel",
                "pelvis 0.85 m",
                "pelvis 0.95 m",
                "state ground_truth",
                "duration 13.0 s"
            ]
        );
        let nominal = &vs[0].scenario;
        assert_eq!(vs[1].scenario.solver, SolverChoice::Clarabel);
        // Exactly the values the names show, as a user would write them.
        assert_eq!(vs[2].scenario.mujoco.pelvis_height_m, 0.85);
        assert_eq!(vs[3].scenario.mujoco.pelvis_height_m, 0.95);
        assert_eq!(vs[4].scenario.mujoco.state, StateSource::GroundTruth);
        assert_eq!(vs[5].scenario.duration_s, 13.0);
        for v in &vs[1..] {
            assert_eq!(v.scenario.command, nominal.command);
            assert_eq!(v.scenario.obstacles, nominal.obstacles);
        }
        let lipm = variants(&load("specs/scenarios/mode_switch.toml"));
        assert_eq!(lipm[2].name, "linearization current_com");
    }

    /// `--seeds`: the IMU seeds after the scenario's own, nothing else changed; refused where
    /// sensors have no errors to seed.
    #[test]
    fn seed_variants_change_only_the_sensor_seed() {
        let sc = load("specs/scenarios/mujoco/walk_forward.toml");
        let vs = variants_with_seeds(&sc, 2).unwrap();
        assert_eq!(vs.len(), variants(&sc).len() + 2);
        let tail: Vec<_> = vs[vs.len() - 2..].iter().collect();
        assert_eq!(tail[0].name, "sensor seed 2");
        assert_eq!(tail[1].name, "sensor seed 3");
        for (v, seed) in tail.iter().zip([2, 3]) {
            let mut back = v.scenario.clone();
            assert_eq!(back.mujoco.sensor_seed, seed);
            back.mujoco.sensor_seed = sc.mujoco.sensor_seed;
            assert_eq!(format!("{back:?}"), format!("{sc:?}"));
        }
        assert_eq!(
            variants_with_seeds(&sc, 0).unwrap().len(),
            variants(&sc).len()
        );
        let lipm = load("specs/scenarios/mode_switch.toml");
        assert_eq!(
            variants_with_seeds(&lipm, 1).unwrap_err(),
            SeedsError::NotMujoco
        );
        let mut ideal = sc.clone();
        ideal.mujoco.robot_io = RobotIo::Ideal;
        assert_eq!(
            variants_with_seeds(&ideal, 1).unwrap_err(),
            SeedsError::IdealSensors
        );
    }

    #[test]
    fn agreement_counts_only_the_nominal_outcome() {
        let o = [
            Some(Outcome::OkNoObstacle),
            Some(Outcome::F2BalanceLost),
            None,
            Some(Outcome::OkNoObstacle),
        ];
        assert_eq!(agreeing(Outcome::OkNoObstacle, &o), 2);
    }
}
