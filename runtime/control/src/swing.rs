//! Swing-foot trajectory (FACTS, paper Sec. II-D): x/y a quintic from the lift-off point to the
//! MPC's foothold with zero end velocity and acceleration, refit at every MPC update from the
//! trajectory's own state at that instant (so the reference never jumps); z a bell of the spec's
//! apex height with a small downward speed at touchdown.

/// Quintic `p(s) = sum c_k s^k` on `s = (t - t0) / duration` in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Quintic {
    c: [f64; 6],
}

impl Quintic {
    /// Position, velocity and acceleration (per unit `s`) boundary conditions at both ends.
    fn fit(p0: f64, v0: f64, a0: f64, p1: f64, v1: f64, a1: f64) -> Quintic {
        // Closed form of the quintic Hermite interpolant on [0, 1].
        let (c0, c1, c2) = (p0, v0, 0.5 * a0);
        let d = p1 - (c0 + c1 + c2);
        let dv = v1 - (c1 + 2.0 * c2);
        let da = a1 - 2.0 * c2;
        let c3 = 10.0 * d - 4.0 * dv + 0.5 * da;
        let c4 = -15.0 * d + 7.0 * dv - da;
        let c5 = 6.0 * d - 3.0 * dv + 0.5 * da;
        Quintic {
            c: [c0, c1, c2, c3, c4, c5],
        }
    }

    /// `(p, dp/ds, d2p/ds2)` at `s`.
    fn eval(&self, s: f64) -> (f64, f64, f64) {
        let c = &self.c;
        let p = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))));
        let v = c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])));
        let a = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]));
        (p, v, a)
    }
}

/// One swing phase of one foot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingTrajectory {
    t0: f64,
    t1: f64,
    /// Current x/y segments and the time they start (refits replace them).
    seg_t0: f64,
    xy: [Quintic; 2],
    z0: f64,
    apex_m: f64,
    touchdown_mps: f64,
}

/// Reference of a point: position, velocity, acceleration (world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointRef {
    pub p: [f64; 3],
    pub v: [f64; 3],
    pub a: [f64; 3],
}

impl SwingTrajectory {
    /// From the foot at `start` (at rest) at `t0` to `target` (x, y) at `t1 > t0`.
    pub fn new(
        t0: f64,
        t1: f64,
        start: [f64; 3],
        target: [f64; 2],
        apex_m: f64,
        touchdown_mps: f64,
    ) -> Self {
        let mut s = SwingTrajectory {
            t0,
            t1: t1.max(t0 + 1e-3),
            seg_t0: t0,
            xy: [Quintic { c: [0.0; 6] }; 2],
            z0: start[2],
            apex_m,
            touchdown_mps,
        };
        for a in 0..2 {
            s.xy[a] = Quintic::fit(start[a], 0.0, 0.0, target[a], 0.0, 0.0);
        }
        s
    }

    /// Refit x/y at `t` toward a new foothold, continuing from the current reference state.
    pub fn retarget(&mut self, t: f64, target: [f64; 2]) {
        if t >= self.t1 - 1e-3 {
            return;
        }
        let now = self.at(t);
        let d_new = self.t1 - t;
        for (a, &tg) in target.iter().enumerate() {
            // Rates per unit s of the new segment: d/ds = duration * d/dt.
            self.xy[a] = Quintic::fit(
                now.p[a],
                now.v[a] * d_new,
                now.a[a] * d_new * d_new,
                tg,
                0.0,
                0.0,
            );
        }
        self.seg_t0 = t;
    }

    /// Reference at `t` (clamped to the phase).
    pub fn at(&self, t: f64) -> PointRef {
        let t_raw = t;
        let t = t.clamp(self.t0, self.t1);
        let d = self.t1 - self.seg_t0;
        let s = ((t - self.seg_t0) / d).clamp(0.0, 1.0);
        let mut r = PointRef {
            p: [0.0; 3],
            v: [0.0; 3],
            a: [0.0; 3],
        };
        for a in 0..2 {
            let (p, v, acc) = self.xy[a].eval(s);
            r.p[a] = p;
            r.v[a] = v / d;
            r.a[a] = acc / (d * d);
        }
        // z over the whole phase: bell 16 h u^2 (1-u)^2 plus -vT u^3 (u - 1), whose slope at
        // u = 1 is the touchdown speed and which is zero at both ends.
        let dz = self.t1 - self.t0;
        if t_raw > self.t1 {
            // Late: the foot has not landed at the scheduled time. It keeps descending at the
            // touchdown speed (below the lift-off height if it must) until contact is detected.
            r.p[2] = self.z0 - self.touchdown_mps * (t_raw - self.t1);
            r.v[2] = -self.touchdown_mps;
            r.a[2] = 0.0;
            return r;
        }
        let u = ((t - self.t0) / dz).clamp(0.0, 1.0);
        let (h, w) = (self.apex_m, self.touchdown_mps * dz);
        let z = 16.0 * h * u * u * (1.0 - u) * (1.0 - u) - w * u * u * u * (u - 1.0);
        let dzdu = 32.0 * h * u * (1.0 - u) * (1.0 - 2.0 * u) - w * (4.0 * u * u * u - 3.0 * u * u);
        let d2z = 32.0 * h * (1.0 - 6.0 * u + 6.0 * u * u) - w * (12.0 * u * u - 6.0 * u);
        r.p[2] = self.z0 + z;
        r.v[2] = dzdu / dz;
        r.a[2] = d2z / (dz * dz);
        r
    }

    pub fn end_time(&self) -> f64 {
        self.t1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quintic_meets_its_boundary_conditions() {
        let q = Quintic::fit(0.1, -0.3, 0.5, 0.7, 0.2, -0.4);
        let (p0, v0, a0) = q.eval(0.0);
        let (p1, v1, a1) = q.eval(1.0);
        for (x, y) in [
            (p0, 0.1),
            (v0, -0.3),
            (a0, 0.5),
            (p1, 0.7),
            (v1, 0.2),
            (a1, -0.4),
        ] {
            assert!((x - y).abs() < 1e-12, "{x} vs {y}");
        }
    }

    #[test]
    fn swing_ends_at_the_target_with_the_touchdown_speed_and_retargets_smoothly() {
        let mut s = SwingTrajectory::new(1.0, 1.4, [0.0, 0.1, 0.02], [0.3, 0.12], 0.06, 0.1);
        let mid = s.at(1.2);
        assert!(
            (mid.p[2] - (0.02 + 0.06 + 0.1 * 0.4 * 0.0625)).abs() < 1e-12,
            "apex {}",
            mid.p[2]
        );
        let before = s.at(1.25);
        s.retarget(1.25, [0.35, 0.1]);
        let after = s.at(1.25);
        for a in 0..3 {
            assert!((before.p[a] - after.p[a]).abs() < 1e-12);
            assert!((before.v[a] - after.v[a]).abs() < 1e-9);
            assert!((before.a[a] - after.a[a]).abs() < 1e-6);
        }
        let end = s.at(1.4);
        assert!((end.p[0] - 0.35).abs() < 1e-12 && (end.p[1] - 0.1).abs() < 1e-12);
        assert!((end.p[2] - 0.02).abs() < 1e-12);
        assert!((end.v[2] + 0.1).abs() < 1e-9, "touchdown vz {}", end.v[2]);
        assert!(end.v[0].abs() < 1e-9 && end.v[1].abs() < 1e-9);
        // Late: x/y hold the target, z keeps descending at the touchdown speed.
        let late = s.at(1.45);
        assert!((late.p[0] - 0.35).abs() < 1e-12 && late.v[0].abs() < 1e-9);
        assert!((late.p[2] - (0.02 - 0.1 * 0.05)).abs() < 1e-12);
        assert!((late.v[2] + 0.1).abs() < 1e-12 && late.a[2] == 0.0);
    }
}
