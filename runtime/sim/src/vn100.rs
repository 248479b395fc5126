//! The errors of Cassie's IMU, a VectorNav VN-100, as the `cassie` robot interface reports it.
//!
//! The packet carries the VN-100's compensated angular rate and acceleration and the attitude
//! of its own onboard filter. Each channel is the true value plus white noise plus a slowly
//! wandering bias (a first-order Gauss-Markov process, started from its stationary
//! distribution), all drawn from one seeded generator, so a run is reproducible.
//!
//! The numbers and where they come from:
//! - Rate noise density 0.0035 deg/s/sqrt(Hz) and acceleration noise density 0.14 mg/sqrt(Hz):
//!   the VN-100 datasheet (also quoted in public VIO configurations of the sensor). The IMU
//!   samples at 800 Hz, so the white noise of one sample is the density times sqrt(400 Hz):
//!   1.2e-3 rad/s and 0.027 m/s^2. Drawn afresh for every 2 kHz packet (no correlation
//!   between repeated samples: slightly pessimistic).
//! - Bias: in-run bias stability 10 deg/h (rate) and 0.04 mg (acceleration), the datasheet's
//!   figures as remembered, not re-checked against the datasheet for this model; here the
//!   stationary standard deviation of the bias, with a 100 s correlation time (a modelling
//!   choice: the Allan minimum of MEMS parts of this class lies near 100 s).
//! - Attitude: the datasheet gives pitch/roll accuracy 0.5 deg and heading 2 deg (magnetic) as
//!   bounds, not a process. Modelled as a rotation error in the IMU frame, each axis a
//!   Gauss-Markov process: roll and pitch 0.25 deg with 5 s correlation, heading 1 deg with 30 s
//!   (so the roll/pitch error stays within the 0.5 deg bound about 95 % of the time). These
//!   three processes are this project's model of the onboard filter, not datasheet values.

use crate::mujoco_sim::Gaussian;

/// White noise per sample: rate (rad/s) and acceleration (m/s^2), see the module docs.
pub const GYRO_NOISE_STD: f64 = 0.0035 * DEG * 20.0;
pub const ACCEL_NOISE_STD: f64 = 0.14e-3 * G * 20.0;
/// Stationary bias standard deviations: 10 deg/h and 0.04 mg.
pub const GYRO_BIAS_STD: f64 = 10.0 * DEG / 3600.0;
pub const ACCEL_BIAS_STD: f64 = 0.04e-3 * G;
pub const BIAS_TAU_S: f64 = 100.0;
/// Attitude error of the onboard filter, per axis (roll, pitch, heading): std in rad and
/// correlation time in s.
pub const ATTITUDE_ERROR_STD: [f64; 3] = [0.25 * DEG, 0.25 * DEG, 1.0 * DEG];
pub const ATTITUDE_ERROR_TAU_S: [f64; 3] = [5.0, 5.0, 30.0];

const DEG: f64 = std::f64::consts::PI / 180.0;
const G: f64 = 9.80665;

/// A first-order Gauss-Markov process with stationary std `std` and correlation time `tau`.
#[derive(Debug, Clone, Copy)]
struct Markov {
    value: f64,
    std: f64,
    tau: f64,
}

impl Markov {
    fn new(std: f64, tau: f64, rng: &mut Gaussian) -> Self {
        Markov {
            value: std * rng.sample(),
            std,
            tau,
        }
    }

    /// Exact discretisation over `dt`: the stationary variance is kept for any step.
    fn step(&mut self, dt: f64, rng: &mut Gaussian) -> f64 {
        let phi = (-dt / self.tau).exp();
        self.value = phi * self.value + self.std * (1.0 - phi * phi).sqrt() * rng.sample();
        self.value
    }
}

/// The VN-100's error state: biases and attitude error per axis, and the generator.
#[derive(Debug, Clone)]
pub struct Vn100 {
    rng: Gaussian,
    gyro_bias: [Markov; 3],
    accel_bias: [Markov; 3],
    attitude: [Markov; 3],
}

impl Vn100 {
    pub fn new(seed: u64) -> Self {
        let mut rng = Gaussian::new(seed);
        let gyro_bias = std::array::from_fn(|_| Markov::new(GYRO_BIAS_STD, BIAS_TAU_S, &mut rng));
        let accel_bias = std::array::from_fn(|_| Markov::new(ACCEL_BIAS_STD, BIAS_TAU_S, &mut rng));
        let attitude = std::array::from_fn(|k| {
            Markov::new(ATTITUDE_ERROR_STD[k], ATTITUDE_ERROR_TAU_S[k], &mut rng)
        });
        Vn100 {
            rng,
            gyro_bias,
            accel_bias,
            attitude,
        }
    }

    /// One sample `dt` after the previous: the true orientation (w, x, y, z), rate and
    /// acceleration (IMU frame) with the sensor's errors added.
    pub fn measure(
        &mut self,
        quat: [f64; 4],
        gyro: [f64; 3],
        accel: [f64; 3],
        dt: f64,
    ) -> ([f64; 4], [f64; 3], [f64; 3]) {
        let rng = &mut self.rng;
        let gyro = std::array::from_fn(|k| {
            gyro[k] + self.gyro_bias[k].step(dt, rng) + GYRO_NOISE_STD * rng.sample()
        });
        let accel = std::array::from_fn(|k| {
            accel[k] + self.accel_bias[k].step(dt, rng) + ACCEL_NOISE_STD * rng.sample()
        });
        let err: [f64; 3] = std::array::from_fn(|k| self.attitude[k].step(dt, rng));
        (rotate_body(quat, err), gyro, accel)
    }
}

/// `q * exp(e / 2)`: `q` turned by the small rotation vector `e` in its own (IMU) frame.
fn rotate_body(q: [f64; 4], e: [f64; 3]) -> [f64; 4] {
    use cassie_control::estimator::{quat_exp, quat_mul};
    quat_mul(q, quat_exp(e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        (mean, var.sqrt())
    }

    /// Over 60 s at 2 kHz the sample-to-sample noise has the datasheet's per-sample std (to
    /// 3 %: 120 000 samples give a 0.2 % standard error, the bias drift adds less than 1e-3 of
    /// the std), and two generators with one seed agree exactly.
    #[test]
    fn white_noise_has_the_datasheet_level_and_is_reproducible() {
        let (mut a, mut b) = (Vn100::new(3), Vn100::new(3));
        let (mut gyro, mut accel) = (Vec::new(), Vec::new());
        for _ in 0..120_000 {
            let (qa, ga, aa) = a.measure([1.0, 0.0, 0.0, 0.0], [0.0; 3], [0.0, 0.0, G], 5e-4);
            let (qb, gb, ab) = b.measure([1.0, 0.0, 0.0, 0.0], [0.0; 3], [0.0, 0.0, G], 5e-4);
            assert_eq!((qa, ga, aa), (qb, gb, ab));
            gyro.push(ga[0]);
            accel.push(aa[2] - G);
        }
        let (_, sg) = stats(&gyro);
        let (_, sa) = stats(&accel);
        assert!((sg / GYRO_NOISE_STD - 1.0).abs() < 0.03, "{sg}");
        assert!((sa / ACCEL_NOISE_STD - 1.0).abs() < 0.03, "{sa}");
    }

    /// The attitude error keeps its stationary std: over many independent seeds, the roll error
    /// after 20 s (four correlation times) has std 0.25 deg to 10 % (400 seeds: 3.5 % standard
    /// error), and the output stays a unit quaternion.
    #[test]
    fn attitude_error_is_stationary_at_its_std() {
        let mut roll = Vec::new();
        for seed in 0..400 {
            let mut s = Vn100::new(seed);
            let mut q = [1.0, 0.0, 0.0, 0.0];
            for _ in 0..2000 {
                q = s.measure([1.0, 0.0, 0.0, 0.0], [0.0; 3], [0.0; 3], 0.01).0;
            }
            let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-12);
            roll.push(2.0 * q[1]);
        }
        let (_, sr) = stats(&roll);
        assert!((sr / ATTITUDE_ERROR_STD[0] - 1.0).abs() < 0.1, "{sr}");
    }
}
