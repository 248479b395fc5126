//! The generated MPC QPs equal an independent dense assembly of the formulation (paper Sec.
//! II-B/C), written here from the description alone: only the generated `layout` index maps are
//! used to know where each variable sits; nothing of codegen's builder is reused.
//!
//! Dynamics: per axis `p+ = a11 p + a12 v + b1 u`, `v+ = a21 p + a22 v + b2 u`, with the
//! coefficients of forward Euler (`[1, h, 0, w2 h, 1, -w2 h]`, the paper's model) or of the exact
//! zero-order-hold solution, as the spec's `model.discretization` says; interval 0 takes its
//! coefficients from the input (`first_interval`, duration `first_dt_s`), intervals >= 1 use
//! `dt`. The exact coefficients are computed here independently, as the matrix exponential of the
//! augmented LIPM system by its Taylor series.
//!
//! The comparison is independent of row order: the objective `(P, q)` as dense matrices, the
//! constraints as a multiset of rows (dense coefficients, right-hand side, equality or not), each
//! generated row matched to exactly one reference row. Every row's spec key and name are checked
//! against what the reference says produced it.
//!
//! Tolerance: 1e-12 relative to the sum of the magnitudes of the terms an entry is made of. Both
//! sides compute the same products of the same inputs; they differ only in summation order (the
//! generator folds constants at generation time, e.g. `2 w` summed over 4 nodes becomes `8 w`,
//! the reference accumulates term by term). With at most a few dozen terms per entry that error
//! is below ~1e-14 of the term magnitudes, while any modelling error (missing term, wrong weight,
//! factor 2, sign) is of the order of the terms themselves.

// Index loops mirror the formulation's subscripts (node k, axis, row i, column j).
#![allow(clippy::needless_range_loop)]

use cassie_codegen::spec::MpcSpec;
use cassie_generated::mpc::{Input, MAX_OBSTACLES, MAX_STEPS, Mpc, NODES, STAND};
use cassie_support::Side;
use cassie_support::mpc::VariantKind;
use cassie_support::{Halfspace, QpValues, Tunable};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;

const REL_TOL: f64 = 1e-12;

fn instances() -> Vec<&'static Mpc> {
    std::iter::once(STAND)
        .chain(cassie_generated::mpc::step::INSTANCES.iter().copied())
        .collect()
}

/// `exp(M h)` of the augmented LIPM `d/dt [p, v, u] = [v, w2 (p - u), 0]`, by its Taylor series
/// (30 terms: `w2 h^2 <= 0.11` here, so the remainder is far below 1e-16). Rows 0 and 1 give
/// `[a11, a12, b1, a21, a22, b2]`.
fn zoh_by_series(w2: f64, h: f64) -> [f64; 6] {
    let m = [[0.0, h, 0.0], [w2 * h, 0.0, -w2 * h], [0.0, 0.0, 0.0]];
    let mut sum = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut term = sum;
    for n in 1..30 {
        let mut next = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                next[i][j] = (0..3).map(|k| term[i][k] * m[k][j]).sum::<f64>() / n as f64;
            }
        }
        term = next;
        for i in 0..3 {
            for j in 0..3 {
                sum[i][j] += term[i][j];
            }
        }
    }
    [
        sum[0][0], sum[0][1], sum[0][2], sum[1][0], sum[1][1], sum[1][2],
    ]
}

/// Transition coefficients of an interval of duration `h` under the instance's discretisation.
fn interval_coefficients(mpc: &Mpc, h: f64) -> [f64; 6] {
    let w2 = mpc.omega2;
    if mpc.exact_discretization {
        zoh_by_series(w2, h)
    } else {
        [1.0, h, 0.0, w2 * h, 1.0, -w2 * h]
    }
}

#[path = "common/mpc_spec.rs"]
mod mpc_spec;
use mpc_spec::spec_of;

// ---------------------------------------------------------------------------------------------
// Inputs.
// ---------------------------------------------------------------------------------------------

/// A random input: tunable weights in [1, 5000], u_off in [0, 0.2], the rest from the spec.
fn random_input(mpc: &Mpc, rng: &mut ChaCha8Rng, inactive_prob: f64) -> Input {
    let mut i = mpc.default_input();
    mpc.set_first_dt(&mut i, rng.random_range(0.005..mpc.dt_s));
    let mut u = |lo: f64, hi: f64| rng.random_range(lo..hi);
    for x in &mut i.x0 {
        *x = u(-1.0, 1.0);
    }
    i.foot = [u(-1.0, 1.0), u(-1.0, 1.0)];
    for r in &mut i.com_ref {
        for x in r {
            *x = u(-1.0, 1.0);
        }
    }
    for s in &mut i.step_ref {
        *s = [u(-0.5, 0.5), u(-0.5, 0.5)];
    }
    for obs in &mut i.obstacles {
        for h in obs.iter_mut() {
            *h = if u(0.0, 1.0) < inactive_prob {
                Halfspace::default()
            } else {
                let th = u(-std::f64::consts::PI, std::f64::consts::PI);
                Halfspace {
                    normal: [th.cos(), th.sin()],
                    offset: u(-2.0, 2.0),
                }
            };
        }
    }
    let w = &mut i.weights;
    let t = |x| mpc.is_tunable(x);
    let mut rw = |on: bool, dst: &mut f64| {
        if on {
            *dst = u(1.0, 5000.0);
        }
    };
    rw(t(Tunable::TargetPosition), &mut w.target_position);
    rw(t(Tunable::TargetVelocity), &mut w.target_velocity);
    rw(t(Tunable::CopTracking), &mut w.cop_tracking);
    rw(t(Tunable::CopSlack), &mut w.cop_slack);
    rw(t(Tunable::AvoidanceSlack), &mut w.avoidance_slack);
    rw(t(Tunable::StepLength), &mut w.step_length[0]);
    rw(t(Tunable::StepLength), &mut w.step_length[1]);
    rw(t(Tunable::CrossStepSlack), &mut w.cross_step_slack);
    if t(Tunable::UOff) {
        i.u_off = [u(0.0, 0.2), u(0.0, 0.2)];
    }
    if t(Tunable::CrossMinWidth) {
        i.cross_min_width = u(0.0, 0.3);
    }
    i
}

/// Visits every scalar of an input with a name.
fn for_each_scalar(i: &mut Input, f: &mut dyn FnMut(String, &mut f64)) {
    for (j, x) in i.x0.iter_mut().enumerate() {
        f(format!("x0[{j}]"), x);
    }
    f("first_dt_s".into(), &mut i.first_dt_s);
    for (j, x) in i.first_interval.iter_mut().enumerate() {
        f(format!("first_interval[{j}]"), x);
    }
    for (j, x) in i.foot.iter_mut().enumerate() {
        f(format!("foot[{j}]"), x);
    }
    for (k, r) in i.com_ref.iter_mut().enumerate() {
        for (j, x) in r.iter_mut().enumerate() {
            f(format!("com_ref[{k}][{j}]"), x);
        }
    }
    for (s, r) in i.step_ref.iter_mut().enumerate() {
        for (j, x) in r.iter_mut().enumerate() {
            f(format!("step_ref[{s}][{j}]"), x);
        }
    }
    for (m, obs) in i.obstacles.iter_mut().enumerate() {
        for (k, h) in obs.iter_mut().enumerate() {
            for (j, x) in h.normal.iter_mut().enumerate() {
                f(format!("obstacles[{m}][{k}].normal[{j}]"), x);
            }
            f(format!("obstacles[{m}][{k}].offset"), &mut h.offset);
        }
    }
    let w = &mut i.weights;
    f("weights.target_position".into(), &mut w.target_position);
    f("weights.target_velocity".into(), &mut w.target_velocity);
    f("weights.cop_tracking".into(), &mut w.cop_tracking);
    f("weights.cop_slack".into(), &mut w.cop_slack);
    f("weights.avoidance_slack".into(), &mut w.avoidance_slack);
    f("weights.step_length[0]".into(), &mut w.step_length[0]);
    f("weights.step_length[1]".into(), &mut w.step_length[1]);
    f("weights.cross_step_slack".into(), &mut w.cross_step_slack);
    f("u_off[0]".into(), &mut i.u_off[0]);
    f("u_off[1]".into(), &mut i.u_off[1]);
    f("cross_min_width".into(), &mut i.cross_min_width);
}

// ---------------------------------------------------------------------------------------------
// The dense reference.
// ---------------------------------------------------------------------------------------------

/// One constraint row `coef . x (= or <=) rhs`, nonzero coefficients only, sorted by column.
#[derive(Debug, Clone)]
struct RefRow {
    coef: Vec<(usize, f64)>,
    rhs: f64,
    /// Sum of |terms| making up `rhs` (for the summation-order tolerance).
    rhs_mag: f64,
    eq: bool,
    spec_key: &'static str,
    name_prefix: &'static str,
    what: String,
}

struct RefQp {
    p: Vec<Vec<f64>>,
    p_mag: Vec<Vec<f64>>,
    q: Vec<f64>,
    q_mag: Vec<f64>,
    rows: Vec<RefRow>,
}

/// The weights and tunable constants in effect: the input's where tunable, else the spec's.
struct Params {
    w_pos: f64,
    w_vel: f64,
    w_cop: f64,
    w_cop_slack: f64,
    w_avoid: f64,
    w_step: [f64; 2],
    w_cross: f64,
    u_off: [f64; 2],
    width: f64,
}

fn params(mpc: &Mpc, i: &Input) -> Params {
    let pick = |t: Tunable, from_input: f64, default: f64| {
        if mpc.is_tunable(t) {
            from_input
        } else {
            default
        }
    };
    let (w, d) = (&i.weights, &mpc.defaults);
    let ts = mpc.is_tunable(Tunable::StepLength);
    let tu = mpc.is_tunable(Tunable::UOff);
    Params {
        w_pos: pick(
            Tunable::TargetPosition,
            w.target_position,
            d.target_position,
        ),
        w_vel: pick(
            Tunable::TargetVelocity,
            w.target_velocity,
            d.target_velocity,
        ),
        w_cop: pick(Tunable::CopTracking, w.cop_tracking, d.cop_tracking),
        w_cop_slack: pick(Tunable::CopSlack, w.cop_slack, d.cop_slack),
        w_avoid: pick(
            Tunable::AvoidanceSlack,
            w.avoidance_slack,
            d.avoidance_slack,
        ),
        w_step: if ts { w.step_length } else { d.step_length },
        w_cross: pick(
            Tunable::CrossStepSlack,
            w.cross_step_slack,
            d.cross_step_slack,
        ),
        u_off: if tu { i.u_off } else { mpc.default_u_off },
        width: pick(
            Tunable::CrossMinWidth,
            i.cross_min_width,
            mpc.default_cross_min_width,
        ),
    }
}

impl RefQp {
    fn new(n: usize) -> Self {
        Self {
            p: vec![vec![0.0; n]; n],
            p_mag: vec![vec![0.0; n]; n],
            q: vec![0.0; n],
            q_mag: vec![0.0; n],
            rows: Vec::new(),
        }
    }

    /// `w (a . x - r)^2`: P += 2 w a a', q += -2 w r a.
    fn square(&mut self, w: f64, a: &[(usize, f64)], r: f64) {
        for &(i, ci) in a {
            for &(j, cj) in a {
                let t = 2.0 * w * ci * cj;
                self.p[i][j] += t;
                self.p_mag[i][j] += t.abs();
            }
            let t = -2.0 * w * r * ci;
            self.q[i] += t;
            self.q_mag[i] += t.abs();
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn row(
        &mut self,
        spec_key: &'static str,
        name_prefix: &'static str,
        what: String,
        eq: bool,
        coef: &[(usize, f64)],
        rhs_terms: &[f64],
    ) {
        let mut c: Vec<(usize, f64)> = Vec::new();
        for &(j, v) in coef {
            match c.iter_mut().find(|(k, _)| *k == j) {
                Some(e) => e.1 += v,
                None => c.push((j, v)),
            }
        }
        c.retain(|&(_, v)| v != 0.0);
        c.sort_by_key(|&(j, _)| j);
        self.rows.push(RefRow {
            coef: c,
            rhs: rhs_terms.iter().sum(),
            rhs_mag: rhs_terms.iter().map(|x| x.abs()).sum(),
            eq,
            spec_key,
            name_prefix,
            what,
        });
    }
}

/// The formulation, assembled densely from the layout.
fn reference(mpc: &Mpc, spec: &MpcSpec, i: &Input) -> RefQp {
    let l = &mpc.layout;
    let s = &mpc.structure;
    let n_int = NODES - 1;
    let later = interval_coefficients(mpc, mpc.dt_s);
    let r_max = spec.r_max_m;
    let pr = params(mpc, i);
    let mut r = RefQp::new(s.n);
    let n_steps = l.step_dx.len();
    let pos = |k: usize| [l.px[k], l.py[k]];
    let vel = |k: usize| [l.vx[k], l.vy[k]];
    let inp = |k: usize| [l.ux[k], l.uy[k]];
    let steps = [l.step_dx, l.step_dy];
    let rho = |k: usize| [l.rho_x[k], l.rho_y[k]];

    // Tracking of the reference state, nodes 1..=N.
    for k in 1..=n_int {
        let c = i.com_ref[k];
        r.square(pr.w_pos, &[(l.px[k], 1.0)], c[0]);
        r.square(pr.w_vel, &[(l.vx[k], 1.0)], c[1]);
        r.square(pr.w_pos, &[(l.py[k], 1.0)], c[2]);
        r.square(pr.w_vel, &[(l.vy[k], 1.0)], c[3]);
    }
    // CoP tracking of foot_k = foot + sum_{j < step(k)} s_j, and the CoP slack.
    // `u_k - (foot_k - foot)` as a linear form, per node and axis.
    let cop_lin = |k: usize, axis: usize| {
        let mut a = vec![(inp(k)[axis], 1.0)];
        for j in 0..l.node_step[k] {
            a.push((steps[axis][j], -1.0));
        }
        a
    };
    for k in 0..n_int {
        for axis in 0..2 {
            r.square(pr.w_cop, &cop_lin(k, axis), i.foot[axis]);
            if let Some(v) = rho(k)[axis] {
                r.square(pr.w_cop_slack, &[(v, 1.0)], 0.0);
            }
        }
    }
    for slot in l.avoid {
        for &v in *slot {
            r.square(pr.w_avoid, &[(v, 1.0)], 0.0);
        }
    }
    for j in 0..n_steps {
        for axis in 0..2 {
            r.square(
                pr.w_step[axis],
                &[(steps[axis][j], 1.0)],
                i.step_ref[j][axis],
            );
        }
        r.square(pr.w_cross, &[(l.cross[j], 1.0)], 0.0);
    }

    // Equalities.
    let x0_vars = [l.px[0], l.vx[0], l.py[0], l.vy[0]];
    for j in 0..4 {
        r.row(
            "model.initial_state",
            "initial_state.",
            format!("x0[{j}]"),
            true,
            &[(x0_vars[j], 1.0)],
            &[i.x0[j]],
        );
    }
    for k in 0..n_int {
        // Interval 0: the input's coefficients; later intervals: those of dt.
        let [a11, a12, b1, a21, a22, b2] = if k == 0 { i.first_interval } else { later };
        // Forward Euler has no CoP term in the position update (b1 = 0 by construction).
        let b1 = if mpc.exact_discretization { b1 } else { 0.0 };
        for axis in 0..2 {
            r.row(
                "model.dynamics",
                "dynamics.",
                format!("pos axis {axis} node {k}"),
                true,
                &[
                    (pos(k + 1)[axis], 1.0),
                    (pos(k)[axis], -a11),
                    (vel(k)[axis], -a12),
                    (inp(k)[axis], -b1),
                ],
                &[0.0],
            );
            r.row(
                "model.dynamics",
                "dynamics.",
                format!("vel axis {axis} node {k}"),
                true,
                &[
                    (vel(k + 1)[axis], 1.0),
                    (pos(k)[axis], -a21),
                    (vel(k)[axis], -a22),
                    (inp(k)[axis], -b2),
                ],
                &[0.0],
            );
        }
    }

    // CoP box with slack where it exists.
    for k in 0..n_int {
        for axis in 0..2 {
            let lin = cop_lin(k, axis);
            let slack = rho(k)[axis];
            for sign in [1.0, -1.0] {
                let mut c: Vec<(usize, f64)> = lin.iter().map(|&(j, v)| (j, sign * v)).collect();
                if let Some(v) = slack {
                    c.push((v, -1.0));
                }
                r.row(
                    "constraints.cop_box",
                    "cop_box.",
                    format!("cop box axis {axis} sign {sign} node {k}"),
                    false,
                    &c,
                    &[pr.u_off[axis], sign * i.foot[axis]],
                );
            }
            if let Some(v) = slack {
                r.row(
                    "constraints.cop_box",
                    "cop_box.",
                    format!("cop slack >= 0 axis {axis} node {k}"),
                    false,
                    &[(v, -1.0)],
                    &[0.0],
                );
            }
        }
    }
    // Reachability.
    for k in 0..n_int {
        for axis in 0..2 {
            for sign in [1.0, -1.0] {
                r.row(
                    "constraints.reachability",
                    "reachability.",
                    format!("reach axis {axis} sign {sign} node {k}"),
                    false,
                    &[(inp(k)[axis], sign), (pos(k)[axis], -sign)],
                    &[r_max[axis]],
                );
            }
        }
    }
    // Avoidance, nodes 1..=N.
    for (m, slot) in l.avoid.iter().enumerate() {
        for k in 1..=n_int {
            let v = slot[k - 1];
            let h = i.obstacles[m][k];
            r.row(
                "constraints.avoidance",
                "avoidance",
                format!("avoid obstacle {m} node {k}"),
                false,
                &[(l.px[k], -h.normal[0]), (l.py[k], -h.normal[1]), (v, -1.0)],
                &[-h.offset],
            );
            r.row(
                "constraints.avoidance",
                "avoidance",
                format!("avoid slack >= 0 obstacle {m} node {k}"),
                false,
                &[(v, -1.0)],
                &[0.0],
            );
        }
    }
    // Cross step: step j (1-based) places the swing foot, i.e. the side opposite the stance
    // when j is odd and the stance side when j is even.
    if let VariantKind::Step { stance, .. } = mpc.kind {
        for j in 0..n_steps {
            let jj = j + 1;
            let placed_left = match (stance, jj % 2 == 1) {
                (Side::Left, true) | (Side::Right, false) => false,
                (Side::Right, true) | (Side::Left, false) => true,
            };
            let sign = if placed_left { -1.0 } else { 1.0 };
            r.row(
                "constraints.cross_step",
                "cross_step",
                format!("cross step {jj}"),
                false,
                &[(l.step_dy[j], sign), (l.cross[j], -1.0)],
                &[-pr.width],
            );
            r.row(
                "constraints.cross_step",
                "cross_step",
                format!("cross slack >= 0 step {jj}"),
                false,
                &[(l.cross[j], -1.0)],
                &[0.0],
            );
        }
    }
    r
}

// ---------------------------------------------------------------------------------------------
// Comparison.
// ---------------------------------------------------------------------------------------------

fn close(a: f64, b: f64, mag: f64) -> bool {
    (a - b).abs() <= REL_TOL * mag.max(a.abs()).max(b.abs())
}

/// A generated row in the reference's form: nonzero coefficients, rhs, equality.
type GenRow = (Vec<(usize, f64)>, f64, bool);

/// Generated constraint rows in the reference's form.
fn generated_rows(mpc: &Mpc, v: &QpValues) -> Vec<GenRow> {
    let s = &mpc.structure;
    let a = v.dense_a(s);
    (0..s.m)
        .map(|i| {
            let c: Vec<(usize, f64)> = a[i]
                .iter()
                .enumerate()
                .filter(|(_, x)| **x != 0.0)
                .map(|(j, x)| (j, *x))
                .collect();
            (c, v.b[i], i < s.n_eq)
        })
        .collect()
}

/// Compares generated values with the reference; returns, per generated row, the index of the
/// reference row it matched.
fn compare(mpc: &Mpc, v: &QpValues, r: &RefQp) -> Result<Vec<usize>, String> {
    let s = &mpc.structure;
    let name = s.name;
    let mut errs: Vec<String> = Vec::new();
    let p = v.dense_p(s);
    for i in 0..s.n {
        for j in 0..s.n {
            if !close(p[i][j], r.p[i][j], r.p_mag[i][j]) {
                errs.push(format!(
                    "P[{}][{}] = {} (reference {})",
                    s.var_names[i], s.var_names[j], p[i][j], r.p[i][j]
                ));
            }
        }
        if !close(v.q[i], r.q[i], r.q_mag[i]) {
            errs.push(format!(
                "q[{}] = {} (reference {})",
                s.var_names[i], v.q[i], r.q[i]
            ));
        }
    }
    if r.rows.len() != s.m {
        errs.push(format!(
            "{} generated rows, {} reference rows",
            s.m,
            r.rows.len()
        ));
    }
    // Candidates by (equality, support).
    let mut by_support: HashMap<(bool, Vec<usize>), Vec<usize>> = HashMap::new();
    for (ri, row) in r.rows.iter().enumerate() {
        by_support
            .entry((row.eq, row.coef.iter().map(|c| c.0).collect()))
            .or_default()
            .push(ri);
    }
    let mut used = vec![false; r.rows.len()];
    let mut perm = vec![usize::MAX; s.m];
    for (gi, (coef, rhs, eq)) in generated_rows(mpc, v).into_iter().enumerate() {
        let key = (eq, coef.iter().map(|c| c.0).collect::<Vec<_>>());
        let gen_key = s.spec_constraint_of_row(gi);
        let gen_name = s.row_names[gi];
        let found = by_support.get(&key).and_then(|cands| {
            cands.iter().copied().find(|&ri| {
                let rr = &r.rows[ri];
                !used[ri]
                    && close(rhs, rr.rhs, rr.rhs_mag)
                    && coef
                        .iter()
                        .zip(&rr.coef)
                        .all(|(g, e)| close(g.1, e.1, e.1.abs()))
                    && gen_key == Some(rr.spec_key)
                    && gen_name.starts_with(rr.name_prefix)
            })
        });
        match found {
            Some(ri) => {
                used[ri] = true;
                perm[gi] = ri;
            }
            None => {
                let near: Vec<String> = by_support
                    .get(&key)
                    .map(|c| {
                        c.iter()
                            .filter(|&&ri| !used[ri])
                            .take(2)
                            .map(|&ri| {
                                let rr = &r.rows[ri];
                                format!(
                                    "{} [{}]: {:?} <= {}",
                                    rr.what, rr.spec_key, rr.coef, rr.rhs
                                )
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                errs.push(format!(
                    "row {gi} `{gen_name}` [{gen_key:?}] eq={eq}: {coef:?} rhs {rhs} matches no \
                     reference row; unused reference rows with that support: {near:?}"
                ));
            }
        }
    }
    for (ri, u) in used.iter().enumerate() {
        if !u {
            let rr = &r.rows[ri];
            errs.push(format!(
                "reference row `{}` [{}] has no generated counterpart",
                rr.what, rr.spec_key
            ));
        }
    }
    if errs.is_empty() {
        Ok(perm)
    } else {
        let n = errs.len();
        errs.truncate(12);
        Err(format!("{name}: {n} mismatches:\n  {}", errs.join("\n  ")))
    }
}

// ---------------------------------------------------------------------------------------------
// Tests.
// ---------------------------------------------------------------------------------------------

/// The index maps are consistent with the spec and cover every variable exactly once.
#[test]
fn layouts_are_consistent() {
    let insts = instances();
    assert_eq!(insts.len(), 1 + 2 * 4, "stand + 2 sides x 4 phases");
    for mpc in insts {
        let s = &mpc.structure;
        let l = &mpc.layout;
        let spec = spec_of(mpc);
        s.validate()
            .unwrap_or_else(|e| panic!("{}: invalid structure: {e}", s.name));
        let nr = spec.nodes_per_step;
        let n_int = spec.intervals();
        assert_eq!(NODES, n_int + 1);
        assert_eq!(mpc.dt_s, spec.dt_s);
        assert_eq!(mpc.omega2, spec.gravity_mps2 / spec.com_height_m);
        assert_eq!(mpc.nodes_per_step, nr);
        assert_eq!(mpc.exact_discretization, spec.exact_discretization);
        assert_eq!(mpc.default_u_off, spec.u_off_m.value);
        assert_eq!(
            mpc.defaults.target_position,
            spec.costs.target_position.value
        );
        assert_eq!(mpc.defaults.cop_slack, spec.costs.cop_slack.value);
        for (v, len) in [
            (l.px, NODES),
            (l.vx, NODES),
            (l.py, NODES),
            (l.vy, NODES),
            (l.ux, n_int),
            (l.uy, n_int),
        ] {
            assert_eq!(v.len(), len, "{}", s.name);
        }
        assert_eq!(l.rho_x.len(), n_int);
        assert_eq!(l.node_step.len(), n_int);
        assert_eq!(l.avoid.len(), MAX_OBSTACLES);
        for a in l.avoid {
            assert_eq!(a.len(), n_int, "avoidance slack on nodes 1..=N");
        }
        // Node-to-step assignment from the variant: `phase_node` nodes of the current step have
        // elapsed, so `nr - phase_node` input nodes remain in step 0, then `nr` per step.
        let expect_step = |k: usize| match mpc.kind {
            VariantKind::Stand => 0,
            VariantKind::Step { phase_node, .. } => {
                let rem = nr - phase_node;
                if k < rem { 0 } else { 1 + (k - rem) / nr }
            }
        };
        for k in 0..n_int {
            assert_eq!(l.node_step[k], expect_step(k), "{} node {k}", s.name);
            let want_slack = match mpc.kind {
                VariantKind::Stand => true,
                VariantKind::Step { .. } => l.node_step[k] == 0,
            };
            assert_eq!(l.rho_x[k].is_some(), want_slack, "{} node {k}", s.name);
            assert_eq!(l.rho_y[k].is_some(), want_slack, "{} node {k}", s.name);
        }
        let n_steps = l.node_step[n_int - 1];
        assert_eq!(l.step_dx.len(), n_steps);
        assert_eq!(l.step_dy.len(), n_steps);
        assert_eq!(l.cross.len(), n_steps);
        assert!(n_steps <= MAX_STEPS);
        assert_eq!(
            l.current_step_nodes,
            l.node_step.iter().filter(|&&x| x == 0).count()
        );
        // Every variable appears exactly once, and its name says what it is.
        let mut seen = vec![0u32; s.n];
        let mut mark = |idx: usize, prefix: &str| {
            seen[idx] += 1;
            assert!(
                s.var_names[idx].starts_with(prefix),
                "{}: variable {idx} is `{}`, layout says {prefix}",
                s.name,
                s.var_names[idx]
            );
        };
        for (v, p) in [
            (l.px, "px["),
            (l.vx, "vx["),
            (l.py, "py["),
            (l.vy, "vy["),
            (l.ux, "ux["),
            (l.uy, "uy["),
            (l.step_dx, "dx["),
            (l.step_dy, "dy["),
            (l.cross, "rho_cross["),
        ] {
            v.iter().for_each(|&i| mark(i, p));
        }
        l.rho_x.iter().flatten().for_each(|&i| mark(i, "rho_x["));
        l.rho_y.iter().flatten().for_each(|&i| mark(i, "rho_y["));
        l.avoid
            .iter()
            .flat_map(|a| a.iter())
            .for_each(|&i| mark(i, "rho_avoid["));
        assert!(
            seen.iter().all(|&c| c == 1),
            "{}: variables not covered exactly once by the layout",
            s.name
        );
        // Row bookkeeping: names unique, equalities first, every row from a known spec key.
        let mut names: Vec<&str> = s.row_names.to_vec();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), s.m, "{}: duplicate row names", s.name);
        let keys = [
            "model.initial_state",
            "model.dynamics",
            "constraints.cop_box",
            "constraints.reachability",
            "constraints.avoidance",
            "constraints.cross_step",
        ];
        for row in 0..s.m {
            let key = s
                .spec_constraint_of_row(row)
                .unwrap_or_else(|| panic!("{}: row {row} has no spec constraint", s.name));
            assert!(keys.contains(&key), "{}: row {row} from {key}", s.name);
            assert_eq!(
                key.starts_with("model."),
                row < s.n_eq,
                "{}: row {row} ({key}) vs n_eq {}",
                s.name,
                s.n_eq
            );
        }
    }
}

/// 20 random inputs per instance: generated values equal the dense reference.
#[test]
fn generated_values_match_dense_reference() {
    let mut failures = Vec::new();
    for (ii, mpc) in instances().into_iter().enumerate() {
        let spec = spec_of(mpc);
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + ii as u64);
        for trial in 0..20 {
            let input = random_input(mpc, &mut rng, 0.3);
            let v = mpc.values(&input);
            assert!(v.all_finite());
            let r = reference(mpc, &spec, &input);
            if let Err(e) = compare(mpc, &v, &r) {
                failures.push(format!("trial {trial}: {e}"));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The default input (spec weights, zero references) too, and updating in place over values of
/// a previous input gives the same as fresh values (the kernel overwrites every entry it owns).
#[test]
fn default_input_and_in_place_update() {
    for mpc in instances() {
        let spec = spec_of(mpc);
        let d = mpc.default_input();
        compare(mpc, &mpc.values(&d), &reference(mpc, &spec, &d)).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let a = random_input(mpc, &mut rng, 0.0);
        let b = random_input(mpc, &mut rng, 0.5);
        let mut v = mpc.values(&a);
        (mpc.update)(&b, &mut v);
        assert_eq!(
            v,
            mpc.values(&b),
            "{}: stale entries after update",
            mpc.structure.name
        );
    }
}

/// Mutation check: perturbing one input scalar changes the generated values exactly where it
/// changes the reference (same entries of P and q; same coefficients and right-hand sides of
/// matched rows), and the perturbed values still equal the reference. Guards against a kernel
/// that ignores a parameter, reads the wrong one, or reads a non-tunable one.
#[test]
fn each_parameter_changes_exactly_what_it_should() {
    for (ii, mpc) in instances().into_iter().enumerate() {
        let s = &mpc.structure;
        let spec = spec_of(mpc);
        let mut rng = ChaCha8Rng::seed_from_u64(5000 + ii as u64);
        // All obstacles active: no two rows coincide, so the row matching is unique.
        let base = random_input(mpc, &mut rng, 0.0);
        let v0 = mpc.values(&base);
        let r0 = reference(mpc, &spec, &base);
        let perm = compare(mpc, &v0, &r0).unwrap();
        let (p0, a0) = (v0.dense_p(s), v0.dense_a(s));
        let dense_ref_row = |r: &RefQp, ri: usize| {
            let mut d = vec![0.0; s.n];
            for &(j, c) in &r.rows[ri].coef {
                d[j] = c;
            }
            d
        };
        let mut n_fields = 0;
        for_each_scalar(&mut base.clone(), &mut |_, _| n_fields += 1);
        let mut unread: Vec<String> = Vec::new();
        for target in 0..n_fields {
            let mut input = base.clone();
            let mut field = String::new();
            let mut idx = 0;
            for_each_scalar(&mut input, &mut |name, x| {
                if idx == target {
                    *x = if name.starts_with("weights.") {
                        *x * 1.5 + 1.0
                    } else {
                        *x + 0.0625
                    };
                    field = name;
                }
                idx += 1;
            });
            let v1 = mpc.values(&input);
            let r1 = reference(mpc, &spec, &input);
            if let Err(e) = compare(mpc, &v1, &r1) {
                panic!("after perturbing {field}: {e}");
            }
            let (p1, a1) = (v1.dense_p(s), v1.dense_a(s));
            let mut gen_changed = Vec::new();
            let mut ref_changed = Vec::new();
            for i in 0..s.n {
                for j in 0..s.n {
                    if p1[i][j] != p0[i][j] {
                        gen_changed.push(format!("P[{i}][{j}]"));
                    }
                    if r1.p[i][j] != r0.p[i][j] {
                        ref_changed.push(format!("P[{i}][{j}]"));
                    }
                }
                if v1.q[i] != v0.q[i] {
                    gen_changed.push(format!("q[{i}]"));
                }
                if r1.q[i] != r0.q[i] {
                    ref_changed.push(format!("q[{i}]"));
                }
            }
            for gi in 0..s.m {
                let ri = perm[gi];
                let (e0, e1) = (dense_ref_row(&r0, ri), dense_ref_row(&r1, ri));
                for j in 0..s.n {
                    if a1[gi][j] != a0[gi][j] {
                        gen_changed.push(format!("A[{}][{j}]", s.row_names[gi]));
                    }
                    if e1[j] != e0[j] {
                        ref_changed.push(format!("A[{}][{j}]", s.row_names[gi]));
                    }
                }
                if v1.b[gi] != v0.b[gi] {
                    gen_changed.push(format!("b[{}]", s.row_names[gi]));
                }
                if r1.rows[ri].rhs != r0.rows[ri].rhs {
                    ref_changed.push(format!("b[{}]", s.row_names[gi]));
                }
            }
            assert_eq!(
                gen_changed, ref_changed,
                "{}: perturbing {field} changed generated entries (left) vs reference (right)",
                s.name
            );
            if ref_changed.is_empty() {
                unread.push(field);
            }
        }
        // What legitimately has no effect: node-0 references and half-spaces, and quantities
        // that are not tunable or have no variables in this instance.
        let n_steps = mpc.layout.step_dx.len();
        for f in &unread {
            // `first_dt_s` is documentation for the coefficients `set_first_dt` derives from it;
            // the kernels read the coefficients. Euler has no `b1`.
            let ok = f.starts_with("com_ref[0]")
                || f == "first_dt_s"
                || (f == "first_interval[2]" && !mpc.exact_discretization)
                || (f.starts_with("obstacles[") && f.contains("][0]."))
                || f.starts_with("weights.")
                || f.starts_with("u_off")
                || f == "cross_min_width"
                || f.starts_with("step_ref[") && f[9..10].parse::<usize>().unwrap() >= n_steps;
            assert!(ok, "{}: input field {f} has no effect on the QP", s.name);
        }
        // And every tunable quantity does have an effect.
        for t in mpc.tunable {
            let field = match t {
                Tunable::TargetPosition => "weights.target_position",
                Tunable::TargetVelocity => "weights.target_velocity",
                Tunable::CopTracking => "weights.cop_tracking",
                Tunable::CopSlack => "weights.cop_slack",
                Tunable::AvoidanceSlack => "weights.avoidance_slack",
                Tunable::StepLength => "weights.step_length[0]",
                Tunable::CrossStepSlack => "weights.cross_step_slack",
                Tunable::UOff => "u_off[0]",
                Tunable::CrossMinWidth => "cross_min_width",
            };
            assert!(
                !unread.iter().any(|f| f == field),
                "{}: tunable {t:?} ({field}) has no effect",
                s.name
            );
        }
    }
}

/// The first interval's coefficients that `set_first_dt` derives are the discretised LIPM of
/// that duration (exact: the matrix exponential, computed here by its series; Euler: `[1, h, 0,
/// w2 h, 1, -w2 h]`), and a full-length first interval reproduces the later intervals' rows.
#[test]
fn first_interval_coefficients_are_the_discretised_lipm() {
    for mpc in instances() {
        for h in [1e-3, 0.005, 0.0375, 0.05, mpc.dt_s] {
            let mut i = mpc.default_input();
            mpc.set_first_dt(&mut i, h);
            assert_eq!(i.first_dt_s, h);
            let want = interval_coefficients(mpc, h);
            for j in 0..6 {
                // b1 = 1 - cosh(w h) is formed (in `cassie_support::mpc::lipm_interval`) as a
                // difference of O(1) numbers, so it is accurate to ~1e-16 absolute, not relative
                // (5e-12 relative at h = 1 ms); `-2 sinh^2(w h / 2)` would be exact to the last
                // bit. Physically irrelevant; the tolerance is relative to those O(1) terms.
                let mag = if j == 2 { 1.0 } else { want[j].abs() };
                assert!(
                    close(i.first_interval[j], want[j], mag),
                    "{} h = {h}: coefficient {j} = {} (independent: {})",
                    mpc.structure.name,
                    i.first_interval[j],
                    want[j]
                );
            }
        }
        // The default input has a full first interval.
        let d = mpc.default_input();
        assert_eq!(d.first_dt_s, mpc.dt_s);
    }
}
