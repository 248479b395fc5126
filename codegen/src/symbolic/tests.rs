//! Tests of the symbolic engine: construction rules, derivatives against known ones and finite
//! differences, the schedule, and emitted code (parsed back with `syn` and interpreted).

use super::*;
use crate::emit::format_file;
use std::collections::HashMap;

/// Deterministic pseudo-random numbers (splitmix64), so failures reproduce.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }

    fn vec(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn assert_close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            close(*g, *w, tol),
            "{what}[{k}]: got {g}, want {w}, tol {tol}"
        );
    }
}

fn scalar(g: &Graph, e: ExprId, vars: &[f64]) -> f64 {
    eval(g, &[e], vars)[0]
}

fn flat(rows: &[Vec<ExprId>]) -> Vec<ExprId> {
    rows.iter().flatten().copied().collect()
}

// ---------------------------------------------------------------- construction

#[test]
fn hash_consing_shares_structurally_equal_nodes() {
    let mut g = Graph::new();
    let (x, y) = (g.var("x"), g.var("y"));
    assert_eq!(g.var("x"), x, "a name is one variable");
    let build = |g: &mut Graph| {
        let s = g.add(x, y);
        let c = g.cos(s);
        let si = g.sin(s);
        let m = g.mul(si, c);
        g.add(m, si)
    };
    let first = build(&mut g);
    let len = g.len();
    assert_eq!(build(&mut g), first, "same expression, same id");
    assert_eq!(g.len(), len, "rebuilding adds no node");
    // Commutative operands are ordered canonically.
    assert_eq!(g.add(x, y), g.add(y, x));
    assert_eq!(g.mul(x, y), g.mul(y, x));
    assert_ne!(g.sub(x, y), g.sub(y, x));
    assert_ne!(g.div(x, y), g.div(y, x));
    // sin(x+y) cos(x+y) + sin(x+y): x, y, x+y, sin, cos, *, + = 7 distinct nodes; as a tree
    // x+y is spelled three times: 1 (+) + [1 (*) + 4 (sin) + 4 (cos)] + 4 (sin) = 14.
    assert_eq!(dag_size(&g, &[first]), 7);
    assert_eq!(tree_size(&g, &[first]), 14);
}

#[test]
fn simplification_at_construction() {
    let mut g = Graph::new();
    let (x, y) = (g.var("x"), g.var("y"));
    let c = |g: &mut Graph, v: f64| g.constant(v);
    let (zero, one, two, three) = (
        c(&mut g, 0.0),
        c(&mut g, 1.0),
        c(&mut g, 2.0),
        c(&mut g, 3.0),
    );
    let m1 = c(&mut g, -1.0);
    assert_eq!(c(&mut g, -0.0), zero, "-0.0 is normalised");
    // Constant folding.
    assert_eq!(g.add(two, three), c(&mut g, 5.0));
    assert_eq!(g.sub(two, three), m1);
    assert_eq!(g.mul(two, three), c(&mut g, 6.0));
    assert_eq!(g.div(three, two), c(&mut g, 1.5));
    assert_eq!(g.sin(zero), zero);
    assert_eq!(g.cos(zero), one);
    let nine = c(&mut g, 9.0);
    assert_eq!(g.sqrt(nine), three);
    assert_eq!(g.exp(zero), one);
    assert_eq!(g.tanh(zero), zero);
    assert_eq!(g.powi(two, 3), c(&mut g, 8.0));
    assert_eq!(g.neg(two), c(&mut g, -2.0));
    // Identities.
    assert_eq!(g.add(x, zero), x);
    assert_eq!(g.add(zero, x), x);
    assert_eq!(g.sub(x, zero), x);
    assert_eq!(g.sub(zero, x), g.neg(x));
    assert_eq!(g.sub(x, x), zero);
    assert_eq!(g.mul(x, one), x);
    assert_eq!(g.mul(one, x), x);
    assert_eq!(g.mul(x, zero), zero);
    assert_eq!(g.mul(x, m1), g.neg(x));
    assert_eq!(g.div(zero, x), zero);
    assert_eq!(g.div(x, one), x);
    assert_eq!(g.div(x, m1), g.neg(x));
    assert_eq!(g.div(x, x), one);
    assert_eq!(g.powi(x, 0), one);
    assert_eq!(g.powi(x, 1), x);
    // Negations.
    let nx = g.neg(x);
    let ny = g.neg(y);
    assert_eq!(g.neg(nx), x, "--x = x");
    assert_eq!(g.add(x, ny), g.sub(x, y), "x + -y = x - y");
    assert_eq!(g.add(nx, y), g.sub(y, x), "-x + y = y - x");
    assert_eq!(g.sub(x, ny), g.add(x, y), "x - -y = x + y");
    let xmy = g.sub(x, y);
    assert_eq!(g.neg(xmy), g.sub(y, x), "-(x - y) = y - x");
    assert_eq!(g.mul(nx, ny), g.mul(x, y));
    let xy = g.mul(x, y);
    assert_eq!(g.mul(nx, y), g.neg(xy));
    assert_eq!(g.div(nx, ny), g.div(x, y));
    assert_eq!(g.cos(nx), g.cos(x));
    let sx = g.sin(x);
    assert_eq!(g.sin(nx), g.neg(sx));
    assert_eq!(g.powi(nx, 2), g.powi(x, 2));
    // Canonical spellings shared between forms.
    let m2 = c(&mut g, -2.0);
    assert_eq!(g.sub(x, two), g.add(x, m2), "x - 2 = x + (-2)");
    assert_eq!(g.add(x, x), g.mul(two, x), "x + x = 2 x");
    assert_eq!(g.mul(x, x), g.powi(x, 2), "x x = x^2");
    let tx = g.mul(three, x);
    let six = c(&mut g, 6.0);
    assert_eq!(g.mul(two, tx), g.mul(six, x), "2 (3 x) = 6 x");
    let m3 = c(&mut g, -3.0);
    assert_eq!(g.neg(tx), g.mul(m3, x), "-(3 x) = -3 x");
    let x2 = g.powi(x, 2);
    assert_eq!(g.powi(x2, 3), g.powi(x, 6));
    // Non-finite folds are kept (and rejected at emission, see below).
    let inf = g.div(one, zero);
    assert!(g.const_value(inf).unwrap().is_infinite());
}

#[test]
fn interpreter_matches_hand_computation() {
    let mut g = Graph::new();
    let (x, y) = (g.var("x"), g.var("y"));
    let xy = g.mul(x, y);
    let sx = g.sin(x);
    let q = g.div(sx, y);
    let f = g.add(xy, q);
    let r = g.sqrt(y);
    let e = g.exp(x);
    let t = g.tanh(y);
    let p = g.powi(x, -3);
    let h = g.sub(r, e);
    let h = g.mul(h, t);
    let h = g.add(h, p);
    let (xv, yv) = (0.5f64, 2.0f64);
    let got = eval(&g, &[f, h], &[xv, yv]);
    assert_eq!(got[0], xv * yv + xv.sin() / yv);
    assert_eq!(got[1], (yv.sqrt() - xv.exp()) * yv.tanh() + xv.powi(-3));
}

// ---------------------------------------------------------------- derivatives

#[test]
fn polynomial_derivatives() {
    // p = 3x^3 - 2x^2 + x - 5, p' = 9x^2 - 4x + 1, p'' = 18x - 4.
    let mut g = Graph::new();
    let x = g.var("x");
    let c = |g: &mut Graph, v: f64| g.constant(v);
    let x3 = g.powi(x, 3);
    let x2 = g.powi(x, 2);
    let (a, b, m5) = (c(&mut g, 3.0), c(&mut g, 2.0), c(&mut g, -5.0));
    let t3 = g.mul(a, x3);
    let t2 = g.mul(b, x2);
    let p = g.sub(t3, t2);
    let p = g.add(p, x);
    let p = g.add(p, m5);
    let d_rev = gradient(&mut g, p, &[x])[0];
    let one = g.one();
    let d_fwd = forward(&mut g, &[p], &[(x, one)])[0];
    let dd = gradient(&mut g, d_rev, &[x])[0];
    for xv in [-2.0, -0.5, 0.0, 0.3, 1.0, 4.0] {
        let want = 9.0 * xv * xv - 4.0 * xv + 1.0;
        assert!(
            close(scalar(&g, d_rev, &[xv]), want, 1e-14),
            "reverse at {xv}"
        );
        assert!(
            close(scalar(&g, d_fwd, &[xv]), want, 1e-14),
            "forward at {xv}"
        );
        assert!(
            close(scalar(&g, dd, &[xv]), 18.0 * xv - 4.0, 1e-14),
            "second at {xv}"
        );
    }
    // Multivariate: f = x^2 y + y^3, grad = (2xy, x^2 + 3y^2).
    let y = g.var("y");
    let x2y = g.mul(x2, y);
    let y3 = g.powi(y, 3);
    let f = g.add(x2y, y3);
    let gr = gradient(&mut g, f, &[x, y]);
    let (xv, yv) = (1.5, -0.7);
    assert_close(
        &eval(&g, &gr, &[xv, yv]),
        &[2.0 * xv * yv, xv * xv + 3.0 * yv * yv],
        1e-14,
        "grad",
    );
    // The derivative of a constant and of an unrelated variable is the zero node.
    let z = g.zero();
    assert_eq!(gradient(&mut g, x3, &[y]), vec![z]);
}

#[test]
fn chains_of_elementary_functions() {
    let mut g = Graph::new();
    let x = g.var("x");
    let one = g.one();
    // f1 = sin(cos(x^2)); f1' = cos(cos(x^2)) (-sin(x^2)) 2x
    let x2 = g.powi(x, 2);
    let c = g.cos(x2);
    let f1 = g.sin(c);
    // f2 = sqrt(1 + x^2); f2' = x / sqrt(1 + x^2)
    let s = g.add(one, x2);
    let f2 = g.sqrt(s);
    // f3 = exp(tanh(x)); f3' = exp(tanh x) (1 - tanh^2 x)
    let t = g.tanh(x);
    let f3 = g.exp(t);
    let fs = [f1, f2, f3];
    let rev = flat(&jacobian(&mut g, &fs, &[x]));
    let fwd = forward(&mut g, &fs, &[(x, one)]);
    let mut rng = Rng(1);
    for _ in 0..50 {
        let xv = rng.uniform(-2.0, 2.0);
        let want = [
            (xv * xv).cos().cos() * -(xv * xv).sin() * 2.0 * xv,
            xv / (1.0 + xv * xv).sqrt(),
            xv.tanh().exp() * (1.0 - xv.tanh().powi(2)),
        ];
        assert_close(&eval(&g, &rev, &[xv]), &want, 1e-13, "reverse");
        assert_close(&eval(&g, &fwd, &[xv]), &want, 1e-13, "forward");
    }
}

#[test]
fn product_and_quotient_rules() {
    // u = sin x, v = 2 + cos x: (uv)' = u'v + uv', (u/v)' = (u'v - uv') / v^2.
    let mut g = Graph::new();
    let x = g.var("x");
    let two = g.constant(2.0);
    let u = g.sin(x);
    let cx = g.cos(x);
    let v = g.add(two, cx);
    let uv = g.mul(u, v);
    let q = g.div(u, v);
    let one = g.one();
    let rev = flat(&jacobian(&mut g, &[uv, q], &[x]));
    let fwd = forward(&mut g, &[uv, q], &[(x, one)]);
    for xv in [-3.0f64, -1.0, 0.0, 0.4, 2.5] {
        let (u, du, v, dv) = (xv.sin(), xv.cos(), 2.0 + xv.cos(), -xv.sin());
        let want = [du * v + u * dv, (du * v - u * dv) / (v * v)];
        assert_close(&eval(&g, &rev, &[xv]), &want, 1e-14, "reverse");
        assert_close(&eval(&g, &fwd, &[xv]), &want, 1e-14, "forward");
    }
}

/// A vector function R^4 -> R^3 that uses every node kind.
fn mixed_function(g: &mut Graph) -> (Vec<ExprId>, Vec<ExprId>) {
    let x = g.vars("x", 4);
    let c = |g: &mut Graph, v: f64| g.constant(v);
    let (one, half, c15, two) = (c(g, 1.0), c(g, 0.5), c(g, 1.5), c(g, 2.0));
    // f0 = sin(x0 x1) + x2^3 / (1.5 + cos x3)
    let a = g.mul(x[0], x[1]);
    let a = g.sin(a);
    let b = g.powi(x[2], 3);
    let d = g.cos(x[3]);
    let d = g.add(c15, d);
    let b = g.div(b, d);
    let f0 = g.add(a, b);
    // f1 = sqrt(1 + x0^2 + x1^2) tanh(x2 - x3) - exp(-x0 / 2)
    let s = g.dot(&x[..2], &x[..2]);
    let s = g.add(one, s);
    let s = g.sqrt(s);
    let t = g.sub(x[2], x[3]);
    let t = g.tanh(t);
    let p = g.mul(s, t);
    let e = g.mul(half, x[0]);
    let e = g.neg(e);
    let e = g.exp(e);
    let f1 = g.sub(p, e);
    // f2 = (x0 - x1)(x2 + x3) / (2 + sin x0) + (2 + x3^2)^-1
    let l = g.sub(x[0], x[1]);
    let r = g.add(x[2], x[3]);
    let n = g.mul(l, r);
    let sx = g.sin(x[0]);
    let den = g.add(two, sx);
    let q = g.div(n, den);
    let x32 = g.powi(x[3], 2);
    let w = g.add(two, x32);
    let w = g.powi(w, -1);
    let f2 = g.add(q, w);
    (x, vec![f0, f1, f2])
}

#[test]
fn forward_and_reverse_agree_and_match_finite_differences() {
    let mut g = Graph::new();
    let (x, f) = mixed_function(&mut g);
    let jr = jacobian(&mut g, &f, &x);
    let jf = jacobian_forward(&mut g, &f, &x);
    // Directional derivative along symbolic tangents v (extra variables).
    let v = g.vars("v", 4);
    let pairs: Vec<(ExprId, ExprId)> = x.iter().copied().zip(v.iter().copied()).collect();
    let dir = forward(&mut g, &f, &pairs);
    let mut rng = Rng(7);
    for _ in 0..100 {
        let xv = rng.vec(4, -1.5, 1.5);
        let vv = rng.vec(4, -1.0, 1.0);
        let vars: Vec<f64> = xv.iter().chain(&vv).copied().collect();
        let jrv = eval(&g, &flat(&jr), &vars);
        let jfv = eval(&g, &flat(&jf), &vars);
        // Different expressions for the same numbers: agree to rounding.
        assert_close(&jfv, &jrv, 1e-13, "forward vs reverse Jacobian");
        let jv: Vec<f64> = (0..3)
            .map(|i| (0..4).map(|j| jrv[4 * i + j] * vv[j]).sum())
            .collect();
        assert_close(&eval(&g, &dir, &vars), &jv, 1e-13, "J v vs forward(v)");
        // Central differences, h = 1e-5: truncation h^2/6 |f'''| ~ 1e-10 for these unit-scale
        // functions, rounding ~ eps |f| / h ~ 2e-11, so 1e-8 leaves a margin of ~100.
        let h = 1e-5;
        for j in 0..4 {
            let mut xp = vars.clone();
            let mut xm = vars.clone();
            xp[j] += h;
            xm[j] -= h;
            let (fp, fm) = (eval(&g, &f, &xp), eval(&g, &f, &xm));
            for i in 0..3 {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                assert!(close(fd, jrv[4 * i + j], 1e-8), "J[{i}][{j}]: fd {fd}");
            }
        }
    }
}

/// 2-link planar arm: link lengths, joint angles q, joint rates qd, end-effector position.
struct Arm {
    g: Graph,
    q: Vec<ExprId>,
    qd: Vec<ExprId>,
    p: Vec<ExprId>,
}

const L1: f64 = 0.7;
const L2: f64 = 0.45;

fn arm() -> Arm {
    arm_in(Graph::new())
}

/// The arm built into `g` (which may already hold other nodes).
fn arm_in(mut g: Graph) -> Arm {
    let q = g.vars("q", 2);
    let qd = g.vars("qd", 2);
    let (l1, l2) = (g.constant(L1), g.constant(L2));
    let q01 = g.add(q[0], q[1]);
    let (c0, s0, c01, s01) = (g.cos(q[0]), g.sin(q[0]), g.cos(q01), g.sin(q01));
    let px = {
        let a = g.mul(l1, c0);
        let b = g.mul(l2, c01);
        g.add(a, b)
    };
    let py = {
        let a = g.mul(l1, s0);
        let b = g.mul(l2, s01);
        g.add(a, b)
    };
    Arm {
        g,
        q,
        qd,
        p: vec![px, py],
    }
}

/// `(J qd, Jdot qd)` of `p(q)` as two forward passes along `qd` (see `diff` module docs).
fn velocity_and_jdot_qd(a: &mut Arm) -> (Vec<ExprId>, Vec<ExprId>) {
    let pairs: Vec<(ExprId, ExprId)> = a.q.iter().copied().zip(a.qd.iter().copied()).collect();
    let v = forward(&mut a.g, &a.p, &pairs);
    let jdqd = forward(&mut a.g, &v, &pairs);
    (v, jdqd)
}

#[test]
fn two_link_arm_jacobian_and_jdot_qdot() {
    let mut a = arm();
    let q = a.q.clone();
    let j = jacobian(&mut a.g, &a.p, &q);
    let jf = jacobian_forward(&mut a.g, &a.p, &q);
    let (v, jdqd) = velocity_and_jdot_qd(&mut a);
    let g = &a.g;
    let mut rng = Rng(3);
    for _ in 0..100 {
        let s = rng.vec(4, -3.0, 3.0);
        let (q0, q1, qd0, qd1) = (s[0], s[1], s[2], s[3]);
        let (s0, c0, s01, c01) = (q0.sin(), q0.cos(), (q0 + q1).sin(), (q0 + q1).cos());
        let j_want = [-L1 * s0 - L2 * s01, -L2 * s01, L1 * c0 + L2 * c01, L2 * c01];
        assert_close(&eval(g, &flat(&j), &s), &j_want, 1e-14, "reverse J");
        assert_close(&eval(g, &flat(&jf), &s), &j_want, 1e-14, "forward J");
        let v_want = [
            j_want[0] * qd0 + j_want[1] * qd1,
            j_want[2] * qd0 + j_want[3] * qd1,
        ];
        assert_close(&eval(g, &v, &s), &v_want, 1e-14, "J qd");
        let w = qd0 + qd1;
        let jdqd_want = [
            -L1 * c0 * qd0 * qd0 - L2 * c01 * w * w,
            -L1 * s0 * qd0 * qd0 - L2 * s01 * w * w,
        ];
        assert_close(&eval(g, &jdqd, &s), &jdqd_want, 1e-13, "Jdot qd");
    }
}

#[test]
fn jdot_qdot_matches_central_differences() {
    // Jdot qd = d/ds [J(q + s qd) qd] at s = 0, by central differences of the symbolic J qd.
    // h = 1e-5: truncation h^2/6 |d^3(J qd)/ds^3| <= ~2e-10 here (unit-scale links, |qd| <= 2),
    // rounding ~ eps |J qd| / h ~ 1e-10; tolerance 1e-7 (relative to 1 + |value|) keeps a margin
    // of ~100 against both while still failing on any wrong term (those are O(1)).
    let mut a = arm();
    // Add a third, nonlinear "point" so quotient, sqrt and powi rules are exercised too.
    {
        let g = &mut a.g;
        let (px, py) = (a.p[0], a.p[1]);
        let r2 = g.dot(&[px, py], &[px, py]);
        let one = g.one();
        let r = g.add(one, r2);
        let r = g.sqrt(r);
        let two = g.constant(2.0);
        let c1 = g.cos(a.q[1]);
        let den = g.add(two, c1);
        let z = g.div(r, den);
        let z3 = g.powi(px, 3);
        let z = g.add(z, z3);
        a.p.push(z);
    }
    let (v, jdqd) = velocity_and_jdot_qd(&mut a);
    let g = &a.g;
    let h = 1e-5;
    let mut rng = Rng(11);
    for _ in 0..100 {
        let mut s = rng.vec(2, -3.0, 3.0);
        s.extend(rng.vec(2, -2.0, 2.0));
        let shifted = |sign: f64| {
            let mut t = s.clone();
            t[0] += sign * h * s[2];
            t[1] += sign * h * s[3];
            eval(g, &v, &t)
        };
        let (vp, vm) = (shifted(1.0), shifted(-1.0));
        let fd: Vec<f64> = vp
            .iter()
            .zip(&vm)
            .map(|(p, m)| (p - m) / (2.0 * h))
            .collect();
        assert_close(
            &eval(g, &jdqd, &s),
            &fd,
            1e-7,
            "Jdot qd vs central difference",
        );
    }
}

#[test]
fn two_link_arm_node_counts() {
    let mut a = arm();
    let q = a.q.clone();
    let j = flat(&jacobian(&mut a.g, &a.p, &q));
    let (_, jdqd) = velocity_and_jdot_qd(&mut a);
    let g = &a.g;
    let sched = schedule(g, &j);
    println!(
        "2-link arm Jacobian: tree (no CSE) {} nodes, DAG (CSE) {} nodes, {} operations, {} temps",
        tree_size(g, &j),
        dag_size(g, &j),
        sched.num_ops(g),
        sched.temps.len()
    );
    let sched2 = schedule(g, &jdqd);
    println!(
        "2-link arm Jdot qd: tree (no CSE) {} nodes, DAG (CSE) {} nodes, {} operations, {} temps",
        tree_size(g, &jdqd),
        dag_size(g, &jdqd),
        sched2.num_ops(g),
        sched2.temps.len()
    );
    // J = [[-l1 s0 - l2 s01, -l2 s01], [l1 c0 + l2 c01, l2 c01]].
    // With sharing: q0, q1, 4 constants (0.7, 0.45, -0.7, -0.45), q0+q1, sin/cos of both
    // angles, 4 products and 2 sums = 17 nodes; spelled out as four separate trees, 34.
    assert_eq!(tree_size(g, &j), 34);
    assert_eq!(dag_size(g, &j), 17);
    assert_eq!(sched.num_ops(g), 11);
}

// ---------------------------------------------------------------- schedule

#[test]
fn temporaries_only_for_shared_expensive_or_large_nodes() {
    let mut g = Graph::new();
    let x = g.vars("x", 4);
    let s = g.add(x[0], x[1]);
    let a = g.mul(s, x[2]);
    let b = g.mul(s, x[3]);
    let c = g.sin(x[0]);
    let sched = schedule(&g, &[a, b, c]);
    assert_eq!(
        sched.temps,
        vec![s, c],
        "x0+x1 is shared, sin is a call; products inline"
    );
    assert_eq!(sched.num_ops(&g), 4);
    // The same node as two outputs is computed once.
    let sched = schedule(&g, &[a, a]);
    assert_eq!(sched.temps, vec![a]);
    // A long chain gets temporaries even though nothing is shared.
    let mut acc = g.zero();
    for k in 0..40 {
        let t = g.mul(x[k % 4], x[(k + 1) % 4]);
        let kc = g.constant(k as f64 + 0.5);
        let t = g.mul(kc, t);
        acc = g.add(acc, t);
    }
    let sched = schedule(&g, &[acc]);
    assert!(!sched.temps.is_empty());
}

// ---------------------------------------------------------------- emission

/// Interprets a function emitted by [`emit_function`] after formatting: the parsed text is what
/// would be compiled, so this checks precedence, parentheses and literals of the real output.
fn run_emitted(src: &str, inputs: &[(&str, &[f64])], outputs: &[(&str, usize)]) -> Vec<Vec<f64>> {
    let file = syn::parse_file(src).expect("emitted code parses");
    let [syn::Item::Fn(f)] = file.items.as_slice() else {
        panic!("expected exactly one fn item");
    };
    let mut arrays: HashMap<String, Vec<f64>> = HashMap::new();
    for (n, v) in inputs {
        arrays.insert(n.to_string(), v.to_vec());
    }
    for (n, len) in outputs {
        arrays.insert(n.to_string(), vec![f64::NAN; *len]);
    }
    let mut temps: HashMap<String, f64> = HashMap::new();
    for stmt in &f.block.stmts {
        match stmt {
            syn::Stmt::Local(l) => {
                let syn::Pat::Ident(p) = &l.pat else {
                    panic!("let of a non-identifier")
                };
                let init = l.init.as_ref().expect("let with a value");
                let v = eval_syn(&init.expr, &arrays, &temps);
                assert!(
                    temps.insert(p.ident.to_string(), v).is_none(),
                    "temp bound twice"
                );
            }
            syn::Stmt::Expr(syn::Expr::Assign(a), Some(_)) => {
                let (name, k) = index_of(&a.left);
                let v = eval_syn(&a.right, &arrays, &temps);
                arrays.get_mut(&name).expect("known output")[k] = v;
            }
            _ => panic!("unexpected statement"),
        }
    }
    outputs.iter().map(|(n, _)| arrays[*n].clone()).collect()
}

fn index_of(e: &syn::Expr) -> (String, usize) {
    let syn::Expr::Index(i) = e else {
        panic!("expected a[k]")
    };
    let syn::Expr::Path(p) = &*i.expr else {
        panic!("expected an array name")
    };
    let syn::Expr::Lit(syn::ExprLit {
        lit: syn::Lit::Int(k),
        ..
    }) = &*i.index
    else {
        panic!("expected a literal index")
    };
    (
        p.path.get_ident().expect("plain name").to_string(),
        k.base10_parse().expect("usize index"),
    )
}

fn eval_syn(
    e: &syn::Expr,
    arrays: &HashMap<String, Vec<f64>>,
    temps: &HashMap<String, f64>,
) -> f64 {
    let ev = |e: &syn::Expr| eval_syn(e, arrays, temps);
    match e {
        syn::Expr::Paren(p) => ev(&p.expr),
        syn::Expr::Group(p) => ev(&p.expr),
        syn::Expr::Lit(l) => match &l.lit {
            syn::Lit::Float(f) => f.base10_parse().expect("f64 literal"),
            syn::Lit::Int(i) => i.base10_parse::<i64>().expect("int literal") as f64,
            _ => panic!("unexpected literal"),
        },
        syn::Expr::Path(p) => temps[&p.path.get_ident().expect("plain name").to_string()],
        syn::Expr::Index(_) => {
            let (n, k) = index_of(e);
            arrays[&n][k]
        }
        syn::Expr::Unary(u) => match u.op {
            syn::UnOp::Neg(_) => -ev(&u.expr),
            _ => panic!("unexpected unary operator"),
        },
        syn::Expr::Binary(b) => {
            let (l, r) = (ev(&b.left), ev(&b.right));
            match b.op {
                syn::BinOp::Add(_) => l + r,
                syn::BinOp::Sub(_) => l - r,
                syn::BinOp::Mul(_) => l * r,
                syn::BinOp::Div(_) => l / r,
                _ => panic!("unexpected binary operator"),
            }
        }
        syn::Expr::MethodCall(m) => {
            let x = ev(&m.receiver);
            match (m.method.to_string().as_str(), m.args.len()) {
                ("sin", 0) => x.sin(),
                ("cos", 0) => x.cos(),
                ("sqrt", 0) => x.sqrt(),
                ("tanh", 0) => x.tanh(),
                ("exp", 0) => x.exp(),
                ("powi", 1) => x.powi(ev(&m.args[0]) as i32),
                (other, _) => panic!("unexpected method {other}"),
            }
        }
        _ => panic!("unexpected expression {}", quote::quote!(#e)),
    }
}

fn emit_text(g: &Graph, name: &str, inputs: &[Arg], outputs: &[Arg]) -> String {
    format_file(emit_function(g, name, inputs, outputs).expect("emits")).expect("formats")
}

#[test]
fn emitted_code_is_exact_small_example() {
    let mut g = Graph::new();
    let x = g.vars("x", 2);
    let sx = g.sin(x[0]);
    let m = g.mul(sx, x[1]);
    let o0 = g.add(m, sx);
    let c = g.constant(2.5);
    let o1 = g.sub(x[0], c);
    let s = g.add(x[0], x[1]);
    let one = g.one();
    let o2 = g.div(one, s);
    let d = g.sub(x[1], x[0]);
    let d = g.sub(x[0], d);
    let o3 = g.neg(d);
    let src = format_file(emit_fn(&g, "small", &x, &[o0, o1, o2, o3]).unwrap()).unwrap();
    let want = "\
#[allow(clippy::approx_constant)]
pub fn small(x: &[f64; 2], out: &mut [f64; 4]) {
    let t0 = x[0].sin();
    out[0] = t0 + x[1] * t0;
    out[1] = x[0] - 2.5;
    out[2] = 1.0 / (x[0] + x[1]);
    out[3] = x[1] - x[0] - x[0];
}
";
    assert_eq!(src, want);
}

#[test]
fn emitted_code_matches_interpreter_bitwise() {
    let mut g = Graph::new();
    let (x, f) = mixed_function(&mut g);
    let jr = flat(&jacobian(&mut g, &f, &x));
    // Precedence-sensitive shapes: a - (b - c), a / (b * c), a / (b / c), -(a + b),
    // (a + b).sin(), (a b)^3, and a negative constant in every position.
    let extra = {
        let (a, b, c) = (x[0], x[1], x[2]);
        let m = g.constant(-1.25);
        let bc = g.sub(b, c);
        let e0 = g.sub(a, bc);
        let bm = g.mul(b, c);
        let e1 = g.div(a, bm);
        let bd = g.div(b, c);
        let e2 = g.div(a, bd);
        let ab = g.add(a, b);
        let e3 = g.neg(ab);
        let e4 = g.sin(ab);
        let abm = g.mul(a, b);
        let e5 = g.powi(abm, 3);
        let e6 = g.powi(ab, -2);
        let e7 = g.mul(m, e4);
        let e8 = g.sub(m, a);
        let e9 = g.div(a, m);
        let e10 = g.div(m, ab);
        vec![e0, e1, e2, e3, e4, e5, e6, e7, e8, e9, e10]
    };
    let src = emit_text(
        &g,
        "mixed",
        &[Arg {
            name: "x",
            exprs: &x,
        }],
        &[
            Arg {
                name: "f",
                exprs: &f,
            },
            Arg {
                name: "jac",
                exprs: &jr,
            },
            Arg {
                name: "extra",
                exprs: &extra,
            },
        ],
    );
    let mut rng = Rng(5);
    for _ in 0..20 {
        let xv = rng.vec(4, -1.5, 1.5);
        let got = run_emitted(
            &src,
            &[("x", &xv)],
            &[("f", 3), ("jac", 12), ("extra", extra.len())],
        );
        for (name, exprs, got) in [
            ("f", &f, &got[0]),
            ("jac", &jr, &got[1]),
            ("extra", &extra, &got[2]),
        ] {
            let want = eval(&g, exprs, &xv);
            for (k, (a, b)) in got.iter().zip(&want).enumerate() {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{name}[{k}]: emitted {a}, interpreter {b}"
                );
            }
        }
    }
}

#[test]
fn emitted_arm_function_with_two_inputs() {
    let mut a = arm();
    let q = a.q.clone();
    let j = flat(&jacobian(&mut a.g, &a.p, &q));
    let (_, jdqd) = velocity_and_jdot_qd(&mut a);
    let (qs, qds) = (a.q.clone(), a.qd.clone());
    let inputs = [
        Arg {
            name: "q",
            exprs: &qs,
        },
        Arg {
            name: "qd",
            exprs: &qds,
        },
    ];
    let outputs = [
        Arg {
            name: "pos",
            exprs: &a.p,
        },
        Arg {
            name: "jac",
            exprs: &j,
        },
        Arg {
            name: "jdot_qd",
            exprs: &jdqd,
        },
    ];
    let src = emit_text(&a.g, "arm_tick", &inputs, &outputs);
    println!("{src}");
    assert!(src.contains("pub fn arm_tick(\n    q: &[f64; 2],\n    qd: &[f64; 2],"));
    let (qv, qdv) = ([0.3, -1.1], [0.7, 0.2]);
    let vars = [qv[0], qv[1], qdv[0], qdv[1]];
    let got = run_emitted(
        &src,
        &[("q", &qv), ("qd", &qdv)],
        &[("pos", 2), ("jac", 4), ("jdot_qd", 2)],
    );
    assert_eq!(got[0], eval(&a.g, &a.p, &vars));
    assert_eq!(got[1], eval(&a.g, &j, &vars));
    assert_eq!(got[2], eval(&a.g, &jdqd, &vars));
    // Position-only function: qd is unused and marked so.
    let src = emit_text(&a.g, "arm_pos", &inputs, &outputs[..1]);
    assert!(src.contains("#[allow(unused_variables)]"));
}

#[test]
fn emission_is_deterministic() {
    let text = |junk: bool| {
        let mut g = Graph::new();
        if junk {
            // Unrelated nodes built first shift every id but must not change the text.
            let z = g.var("junk");
            let e = g.exp(z);
            let m = g.mul(e, z);
            let _ = gradient(&mut g, m, &[z]);
        }
        let mut a = arm_in(g);
        let q = a.q.clone();
        let j = flat(&jacobian(&mut a.g, &a.p, &q));
        let (_, jdqd) = velocity_and_jdot_qd(&mut a);
        let out: Vec<ExprId> = j.iter().chain(&jdqd).copied().collect();
        let x: Vec<ExprId> = a.q.iter().chain(&a.qd).copied().collect();
        let first = format_file(emit_fn(&a.g, "f", &x, &out).unwrap()).unwrap();
        let again = format_file(emit_fn(&a.g, "f", &x, &out).unwrap()).unwrap();
        assert_eq!(first, again, "emitting twice from one graph");
        first
    };
    assert_eq!(text(false), text(false), "two identical constructions");
    assert_eq!(text(false), text(true), "unrelated nodes built beforehand");
}

#[test]
fn float_literals_round_trip() {
    let mut g = Graph::new();
    let x = g.var("x");
    let values = [
        0.1,
        -1.0 / 3.0,
        5e-324,
        -1e-300,
        f64::MAX,
        f64::MIN_POSITIVE,
        std::f64::consts::PI,
        -std::f64::consts::FRAC_PI_2,
        1e21,
        123456789.0,
        -0.0,
        0.0,
    ];
    let mut outs: Vec<ExprId> = values.iter().map(|&v| g.constant(v)).collect();
    // Negative constants inside expressions, too.
    for &v in &values[..4] {
        let c = g.constant(v);
        let e = g.add(x, c);
        outs.push(e);
        let e = g.mul(c, x);
        outs.push(e);
    }
    let src = format_file(emit_fn(&g, "lits", &[x], &outs).unwrap()).unwrap();
    let xv = [0.75];
    let got = run_emitted(&src, &[("x", &xv)], &[("out", outs.len())]).remove(0);
    let want = eval(&g, &outs, &xv);
    for (k, (a, b)) in got.iter().zip(&want).enumerate() {
        assert_eq!(a.to_bits(), b.to_bits(), "out[{k}]: {a} vs {b}");
    }
    for (k, v) in values.iter().enumerate() {
        let v = if *v == 0.0 { 0.0 } else { *v };
        assert_eq!(got[k].to_bits(), v.to_bits(), "constant {v}");
    }
}

#[test]
fn emission_errors() {
    let mut g = Graph::new();
    let x = g.var("x");
    let y = g.var("y");
    let one = g.one();
    let zero = g.zero();
    let inf = g.div(one, zero);
    let bad_inf = g.add(x, inf);
    let m1 = g.constant(-1.0);
    let nan = g.sqrt(m1);
    let xy = g.add(x, y);
    let err = |r: Result<proc_macro2::TokenStream, EmitError>| r.expect_err("must fail");
    assert_eq!(
        err(emit_fn(&g, "f", &[x], &[x, bad_inf])),
        EmitError::NonFiniteConstant {
            output: "out[1]".into(),
            value: f64::INFINITY
        }
    );
    assert!(matches!(
        err(emit_fn(&g, "f", &[x], &[nan])),
        EmitError::NonFiniteConstant { value, .. } if value.is_nan()
    ));
    assert_eq!(
        err(emit_fn(&g, "f", &[x], &[xy])),
        EmitError::UnboundVariable {
            output: "out[0]".into(),
            var: "y".into()
        }
    );
    assert_eq!(
        err(emit_fn(&g, "f", &[x, xy], &[x])),
        EmitError::InputNotVariable {
            arg: "x".into(),
            index: 1
        }
    );
    assert_eq!(
        err(emit_fn(&g, "f", &[x, x], &[x])),
        EmitError::VariableBoundTwice {
            var: "x".into(),
            first: "x[0]".into(),
            second: "x[1]".into()
        }
    );
    assert_eq!(
        err(emit_fn(&g, "fn", &[x], &[x])),
        EmitError::BadIdent("fn".into())
    );
    let args = |n: &'static str| Arg {
        name: n,
        exprs: &[],
    };
    assert_eq!(
        err(emit_function(&g, "f", &[args("t3")], &[])),
        EmitError::BadArgName("t3".into())
    );
    assert_eq!(
        err(emit_function(&g, "f", &[args("a")], &[args("a")])),
        EmitError::BadArgName("a".into())
    );
    assert_eq!(
        err(emit_function(&g, "f", &[args("a b")], &[])),
        EmitError::BadIdent("a b".into())
    );
}
