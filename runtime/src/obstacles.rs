//! Obstacle prediction and half-space linearisation (paper Sec. II-B.2, eq. 9-11).
//!
//! Each present obstacle is predicted over the horizon at constant velocity. For node k the
//! collision region is the danger disc around the predicted centre o_k; the tangent half-space
//! at the point of that disc nearest the linearisation point p_lin,k is
//! `d . (p_inter - p_k) - rho <= 0` with `d = (p_lin,k - o_k) / |p_lin,k - o_k|` and
//! `p_inter = o_k + r_danger d`, i.e. `Halfspace { normal: d, offset: d . o_k + r_danger }`.

use crate::scenario::Obstacle;
use cassie_support::Halfspace;

/// Distance below which the direction from an obstacle is ill-defined (metres).
const DEGENERATE_M: f64 = 1e-6;

/// Half-space of one obstacle at one node, or `None`-equivalent (inactive) when absent.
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

/// Indices of the obstacles present at `t_s`, nearest first, at most `k`.
pub fn nearest_present(
    obstacles: &[Obstacle],
    t_s: f64,
    com: [f64; 2],
    k: usize,
    out: &mut Vec<usize>,
) {
    out.clear();
    out.extend((0..obstacles.len()).filter(|&i| obstacles[i].present_at(t_s)));
    let dist = |i: usize| {
        let c = obstacles[i].centre_at(t_s);
        (c[0] - com[0]).hypot(c[1] - com[1]) - obstacles[i].radius_m
    };
    out.sort_by(|&a, &b| dist(a).total_cmp(&dist(b)));
    out.truncate(k);
}

/// Min over present obstacles of |com - centre| - radius (+inf when none is present).
pub fn clearance(obstacles: &[Obstacle], t_s: f64, com: [f64; 2]) -> f64 {
    obstacles
        .iter()
        .filter(|o| o.present_at(t_s))
        .map(|o| {
            let c = o.centre_at(t_s);
            (c[0] - com[0]).hypot(c[1] - com[1]) - o.radius_m
        })
        .fold(f64::INFINITY, f64::min)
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

    #[test]
    fn clearance_and_presence() {
        let o = Obstacle {
            position: [1.0, 0.0],
            velocity: [0.0, 1.0],
            radius_m: 0.3,
            danger_radius_m: 0.9,
            appear_s: 1.0,
            vanish_s: 2.0,
        };
        let obs = [o];
        assert_eq!(clearance(&obs, 0.5, [0.0, 0.0]), f64::INFINITY);
        let c = clearance(&obs, 1.0, [0.0, 1.0]);
        assert!((c - 0.7).abs() < 1e-12);
        let mut v = Vec::new();
        nearest_present(&obs, 1.5, [0.0, 0.0], 2, &mut v);
        assert_eq!(v, vec![0]);
    }
}
