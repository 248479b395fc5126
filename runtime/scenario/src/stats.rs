//! Statistics of per-tick quantities: nearest-rank percentiles, solve times, latencies.

use crate::log::RunLog;
use serde::Serialize;

/// Wall-time statistics of a per-tick quantity, microseconds (all zero when there were none).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SolveStats {
    /// Samples (finite).
    pub count: usize,
    /// Nearest-rank 50th percentile (the lower middle value for an even count).
    pub median_us: f64,
    /// Nearest-rank 95th percentile.
    pub p95_us: f64,
    pub max_us: f64,
}

/// Statistics over the MPC solve time of every tick with a plan; non-finite times are ignored.
pub fn solve_time_stats(log: &RunLog) -> SolveStats {
    let mut times: Vec<f64> = log
        .records
        .iter()
        .filter_map(|r| r.mpc.map(|m| m.time_us))
        .filter(|t| t.is_finite())
        .collect();
    times.sort_by(f64::total_cmp);
    SolveStats {
        count: times.len(),
        median_us: percentile_nearest_rank(&times, 50.0),
        p95_us: percentile_nearest_rank(&times, 95.0),
        max_us: times.last().copied().unwrap_or(0.0),
    }
}

/// Nearest-rank percentile of an ascending slice: the smallest value such that at least `p`
/// percent of the samples are <= it, i.e. `sorted[ceil(p / 100 * n) - 1]` (clamped to the slice).
/// No interpolation, so the result is always one of the samples. Returns 0 for an empty slice.
pub fn percentile_nearest_rank(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let n = sorted.len();
    let rank = (p.clamp(0.0, 100.0) / 100.0 * n as f64).ceil() as usize;
    sorted[rank.clamp(1, n) - 1]
}

/// A latency distribution, microseconds (nearest-rank percentiles).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Latency {
    pub count: usize,
    pub median_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// Samples above `deadline_us`.
    pub deadline_us: f64,
    pub over_deadline: usize,
}

impl Latency {
    /// The distribution of `samples` (non-finite ones ignored) against a deadline.
    pub fn of(samples: impl IntoIterator<Item = f64>, deadline_us: f64) -> Latency {
        let mut v: Vec<f64> = samples.into_iter().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        Latency {
            count: v.len(),
            median_us: percentile_nearest_rank(&v, 50.0),
            p99_us: percentile_nearest_rank(&v, 99.0),
            p999_us: percentile_nearest_rank(&v, 99.9),
            max_us: v.last().copied().unwrap_or(0.0),
            deadline_us,
            over_deadline: v.iter().filter(|&&x| x > deadline_us).count(),
        }
    }
}
