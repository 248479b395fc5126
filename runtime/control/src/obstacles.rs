//! Obstacle tracks as the controller sees them, and the half-space linearisation (paper
//! Sec. II-B.2, eq. 9-11).
//!
//! A track is an obstacle's current centre and velocity (what a perception system, or the
//! scenario file on the paper's hardware runs, gives); the planner predicts it over the horizon
//! at constant velocity. For node k the collision region is the danger disc around the predicted
//! centre o_k; the tangent half-space at the point of that disc nearest the linearisation point
//! p_lin,k is `d . (p_inter - p_k) - rho <= 0` with `d = (p_lin,k - o_k) / |p_lin,k - o_k|` and
//! `p_inter = o_k + r_danger d`, i.e. `Halfspace { normal: d, offset: d . o_k + r_danger }`.

use cassie_support::Halfspace;

/// Most obstacles tracked at once (the MPC takes the nearest of them).
pub const MAX_TRACKS: usize = 16;

/// Distance below which the direction from an obstacle is ill-defined (metres).
const DEGENERATE_M: f64 = 1e-6;

/// One obstacle now: centre and velocity (world, m and m/s), collision and danger radii.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObstacleTrack {
    pub position: [f64; 2],
    pub velocity: [f64; 2],
    pub radius_m: f64,
    pub danger_radius_m: f64,
}

impl ObstacleTrack {
    fn is_finite(&self) -> bool {
        self.position
            .iter()
            .chain(&self.velocity)
            .chain([&self.radius_m, &self.danger_radius_m])
            .all(|x| x.is_finite())
    }
}

/// The obstacles present now, at most [`MAX_TRACKS`] (fixed size: copied per tick).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracks {
    items: [ObstacleTrack; MAX_TRACKS],
    len: usize,
}

impl Default for Tracks {
    fn default() -> Self {
        Tracks {
            items: [ObstacleTrack::default(); MAX_TRACKS],
            len: 0,
        }
    }
}

impl Tracks {
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Adds a track; false (and nothing added) when full or when a value is not finite.
    pub fn push(&mut self, t: ObstacleTrack) -> bool {
        if self.len == MAX_TRACKS || !t.is_finite() {
            return false;
        }
        self.items[self.len] = t;
        self.len += 1;
        true
    }

    pub fn as_slice(&self) -> &[ObstacleTrack] {
        &self.items[..self.len]
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Indices of the `out.len()` nearest tracks (by surface distance from `com`), nearest
    /// first; returns how many were written.
    pub fn nearest(&self, com: [f64; 2], out: &mut [usize]) -> usize {
        let dist =
            |t: &ObstacleTrack| (t.position[0] - com[0]).hypot(t.position[1] - com[1]) - t.radius_m;
        let mut n = 0;
        for (i, t) in self.as_slice().iter().enumerate() {
            // Insertion into the sorted prefix `out[..n]` (at most a few entries).
            let d = dist(t);
            let mut k = n.min(out.len());
            while k > 0 && dist(&self.items[out[k - 1]]) > d {
                if k < out.len() {
                    out[k] = out[k - 1];
                }
                k -= 1;
            }
            if k < out.len() {
                out[k] = i;
                n = (n + 1).min(out.len());
            }
        }
        n
    }

    /// Min over tracks of |com - centre| - radius (+inf with none).
    pub fn clearance(&self, com: [f64; 2]) -> f64 {
        self.as_slice()
            .iter()
            .map(|t| (t.position[0] - com[0]).hypot(t.position[1] - com[1]) - t.radius_m)
            .fold(f64::INFINITY, f64::min)
    }
}

/// Half-space of one obstacle at one node.
pub fn halfspace(
    centre: [f64; 2],
    danger_radius_m: f64,
    p_lin: [f64; 2],
    fallback_dir: [f64; 2],
) -> Halfspace {
    let dx = p_lin[0] - centre[0];
    let dy = p_lin[1] - centre[1];
    let dist = dx.hypot(dy);
    let d = if dist > DEGENERATE_M {
        [dx / dist, dy / dist]
    } else {
        // On top of the centre: push along the given fallback (unit) direction.
        fallback_dir
    };
    Halfspace {
        normal: d,
        offset: d[0] * centre[0] + d[1] * centre[1] + danger_radius_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tangent_halfspace_touches_the_danger_disc() {
        let h = halfspace([1.0, 0.0], 0.5, [0.0, 0.0], [1.0, 0.0]);
        assert_eq!(h.normal, [-1.0, 0.0]);
        // Boundary point p_inter = (0.5, 0): normal . p_inter == offset.
        assert!((h.normal[0] * 0.5 - h.offset).abs() < 1e-12);
        // The origin is on the safe side: normal . p >= offset.
        assert!(h.normal[0] * 0.0 >= h.offset);
    }

    #[test]
    fn degenerate_direction_uses_fallback() {
        let h = halfspace([0.0, 0.0], 0.3, [0.0, 0.0], [0.0, 1.0]);
        assert_eq!(h.normal, [0.0, 1.0]);
        assert!((h.offset - 0.3).abs() < 1e-12);
    }

    fn track(x: f64, r: f64) -> ObstacleTrack {
        ObstacleTrack {
            position: [x, 0.0],
            velocity: [0.0; 2],
            radius_m: r,
            danger_radius_m: r,
        }
    }

    #[test]
    fn nearest_orders_by_surface_distance_and_keeps_k() {
        let mut t = Tracks::default();
        for (x, r) in [(3.0, 0.1), (1.0, 0.1), (2.0, 1.5), (5.0, 0.1)] {
            assert!(t.push(track(x, r)));
        }
        let mut out = [0usize; 2];
        assert_eq!(t.nearest([0.0, 0.0], &mut out), 2);
        // Surface distances: 2.9, 0.9, 0.5, 4.9.
        assert_eq!(out, [2, 1]);
        let mut one = [9usize; 8];
        assert_eq!(t.nearest([0.0, 0.0], &mut one), 4);
        assert_eq!(&one[..4], &[2, 1, 0, 3]);
        assert!((t.clearance([0.0, 0.0]) - 0.5).abs() < 1e-12);
        assert!(!t.push(ObstacleTrack {
            position: [f64::NAN, 0.0],
            ..track(0.0, 0.1)
        }));
        for _ in t.len()..MAX_TRACKS {
            assert!(t.push(track(9.0, 0.1)));
        }
        assert!(!t.push(track(9.0, 0.1)), "full");
        assert_eq!(Tracks::default().clearance([0.0; 2]), f64::INFINITY);
    }
}
