//! Seeded random states of the generated reduced Cassie model that satisfy its achilles loop
//! closure at position and velocity level: joints in a band around `home`, the tarsus of each
//! leg solved so `loop_residual` = 0, velocities with the tarsus rates solved so
//! `loop_jac v` = 0. Shared by `tests/dynamics_mujoco.rs` and `benches/dynamics.rs` (`#[path]`).

#![allow(dead_code)]

use super::cassie_full::Layout;
use cassie_generated::cassie::{JOINT_NAMES, JOINTS, NQ, NV, Tick};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Clone, Debug)]
pub struct RedState {
    pub q: [f64; NQ],
    pub v: [f64; NV],
}

pub fn tick(s: &RedState) -> Tick {
    let mut t = Tick::new();
    t.evaluate(&s.q, &s.v);
    t
}

pub fn joint_index(name: &str) -> usize {
    JOINT_NAMES
        .iter()
        .position(|n| *n == name)
        .unwrap_or_else(|| panic!("{name} is not a reduced joint"))
}

/// Half-width of the sampling band around `home` per joint (rad), by joint kind. Wide enough to
/// move every joint well away from `home` (so the lumped bodies' home poses are really wrong),
/// inside the joint ranges and the plantar linkage's assembly range.
pub fn band(name: &str) -> f64 {
    let kind = name
        .trim_start_matches("left-")
        .trim_start_matches("right-");
    match kind {
        "hip-roll" => 0.12,
        "hip-yaw" => 0.2,
        "hip-pitch" => 0.4,
        "knee" => 0.3,
        "shin" => 0.05,
        "tarsus" => 0.0, // solved from the loop
        "foot" => 0.4,
        other => panic!("unexpected joint kind {other}"),
    }
}

/// `n` seeded states satisfying the generated loop closure at position and velocity level.
pub fn random_states(layout: &Layout, n: usize, seed: u64) -> Vec<RedState> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tarsus = [joint_index("left-tarsus"), joint_index("right-tarsus")];
    let home: Vec<f64> = layout.red_qadr.iter().map(|&a| layout.home[a]).collect();
    let mut out = Vec::with_capacity(n);
    let mut t = Tick::new();
    while out.len() < n {
        let mut q = [0.0; NQ];
        q[0] = rng.random_range(-0.5..0.5);
        q[1] = rng.random_range(-0.5..0.5);
        q[2] = rng.random_range(0.7..1.2);
        let quat: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let norm = quat.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm < 0.2 {
            continue;
        }
        for k in 0..4 {
            q[3 + k] = quat[k] / norm;
        }
        for (j, name) in JOINT_NAMES.iter().enumerate() {
            let w = band(name);
            q[7 + j] = home[7 + j]
                + if w > 0.0 {
                    rng.random_range(-w..w)
                } else {
                    0.0
                };
        }
        // Newton on the two tarsus angles (loop_jac's tarsus columns; the legs are decoupled
        // but the 2 x 2 solve does not rely on it).
        let zero_v = [0.0; NV];
        let mut converged = false;
        for _ in 0..30 {
            t.evaluate(&q, &zero_v);
            let r = t.loop_residual;
            if r[0].abs().max(r[1].abs()) < 1e-14 {
                converged = true;
                break;
            }
            let a = nalgebra::Matrix2::from_fn(|i, j| t.loop_jac[i * NV + 6 + tarsus[j]]);
            let d = a
                .lu()
                .solve(&nalgebra::Vector2::new(-r[0], -r[1]))
                .expect("tarsus columns of loop_jac are singular");
            q[7 + tarsus[0]] += d[0];
            q[7 + tarsus[1]] += d[1];
        }
        assert!(
            converged,
            "tarsus Newton did not close the loops at q = {q:?}"
        );
        for &k in &tarsus {
            let [lo, hi] = JOINTS[k].range;
            assert!(
                (lo..=hi).contains(&q[7 + k]),
                "solved {} = {} outside its range",
                JOINT_NAMES[k],
                q[7 + k]
            );
        }
        let mut v = [0.0; NV];
        for (k, x) in v.iter_mut().enumerate() {
            let w = match k {
                0..3 => 1.0,
                3..6 => 1.5,
                _ => 2.0,
            };
            *x = rng.random_range(-w..w);
        }
        for &k in &tarsus {
            v[6 + k] = 0.0;
        }
        t.evaluate(&q, &v);
        let lv: [f64; 2] =
            std::array::from_fn(|i| (0..NV).map(|c| t.loop_jac[i * NV + c] * v[c]).sum());
        let a = nalgebra::Matrix2::from_fn(|i, j| t.loop_jac[i * NV + 6 + tarsus[j]]);
        let d = a
            .lu()
            .solve(&nalgebra::Vector2::new(-lv[0], -lv[1]))
            .expect("tarsus columns of loop_jac are singular");
        v[6 + tarsus[0]] = d[0];
        v[6 + tarsus[1]] = d[1];
        out.push(RedState { q, v });
    }
    out
}
