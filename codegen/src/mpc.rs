//! The LIPM MPC of the paper (Sec. II-B/II-C) as a symbolic QP, one per generated instance.
//!
//! Decision vector, stage-wise so the KKT system stays banded (plus step columns at the end):
//! for node k = 0..=N: `px vx py vy`, then (k >= 1) the avoidance slacks of node k, then
//! (k < N) `ux uy` and the CoP slacks of node k; then per future step `dx dy`, then cross-step
//! slacks. Dynamics are forward Euler with step dt (the paper's and the authors' model) or the
//! exact zero-order-hold solution (spec `model.discretization`); the first interval's duration
//! is a runtime parameter (see `MpcInput::first_interval`).

use crate::poly::{Param, Poly, WeightParam};
use crate::qp::{BuiltQp, QpBuilder};
use crate::spec::{MpcSpec, Side, SlackNodes, Variant, Weight};

/// One generated QP: a stand MPC, or a step MPC for one stance side and phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InstanceKind {
    Stand,
    Step { stance: Side, phase_node: usize },
}

impl InstanceKind {
    /// Module name of the instance inside its spec's file (`None` for a single-instance spec).
    pub fn module_name(self) -> Option<String> {
        match self {
            InstanceKind::Stand => None,
            InstanceKind::Step { stance, phase_node } => {
                Some(format!("{stance}_phase{phase_node}"))
            }
        }
    }
}

/// Index maps of one instance (mirrors `cassie_support::MpcLayout`).
#[derive(Debug, Default)]
pub struct Layout {
    pub px: Vec<usize>,
    pub vx: Vec<usize>,
    pub py: Vec<usize>,
    pub vy: Vec<usize>,
    pub ux: Vec<usize>,
    pub uy: Vec<usize>,
    pub rho_x: Vec<Option<usize>>,
    pub rho_y: Vec<Option<usize>>,
    pub avoid: Vec<Vec<usize>>,
    pub step_dx: Vec<usize>,
    pub step_dy: Vec<usize>,
    pub cross: Vec<usize>,
    pub node_step: Vec<usize>,
    pub current_step_nodes: usize,
}

#[derive(Debug)]
pub struct MpcInstance {
    pub kind: InstanceKind,
    pub qp: BuiltQp,
    pub layout: Layout,
}

/// The instances a spec generates, in a fixed order.
pub fn instance_kinds(spec: &MpcSpec) -> Vec<InstanceKind> {
    match &spec.variant {
        Variant::Stand => vec![InstanceKind::Stand],
        Variant::Step {
            stances,
            phase_nodes,
        } => stances
            .iter()
            .flat_map(|&stance| {
                phase_nodes
                    .iter()
                    .map(move |&phase_node| InstanceKind::Step { stance, phase_node })
            })
            .collect(),
    }
}

fn weight(w: Weight<f64>, p: WeightParam) -> Poly {
    if w.tunable {
        Poly::param(Param::Weight(p))
    } else {
        Poly::constant(w.value)
    }
}

/// Step index (0 = current) of input node `k`.
fn node_step(kind: InstanceKind, nodes_per_step: usize, k: usize) -> usize {
    match kind {
        InstanceKind::Stand => 0,
        InstanceKind::Step { phase_node, .. } => {
            let remaining = nodes_per_step - phase_node;
            if k < remaining {
                0
            } else {
                1 + (k - remaining) / nodes_per_step
            }
        }
    }
}

/// Side of the foot placed by future step `j` (1-based) of a step instance.
pub fn placed_side(stance: Side, j: usize) -> Side {
    if j % 2 == 1 { stance.other() } else { stance }
}

pub fn build_instance(spec: &MpcSpec, kind: InstanceKind) -> MpcInstance {
    let n = spec.intervals();
    let nr = spec.nodes_per_step;
    let dt = spec.dt_s;
    let w2 = spec.gravity_mps2 / spec.com_height_m;
    let k_obs = spec.max_obstacles;
    let c = &spec.costs;
    let mut b = QpBuilder::default();
    let mut l = Layout::default();

    let node_steps: Vec<usize> = (0..n).map(|k| node_step(kind, nr, k)).collect();
    let n_steps = node_steps.last().copied().unwrap_or(0);
    l.current_step_nodes = node_steps.iter().filter(|&&s| s == 0).count();
    let has_slack = |k: usize| match spec.slack_nodes {
        SlackNodes::All => true,
        SlackNodes::CurrentStep => node_steps[k] == 0,
        SlackNodes::None => false,
    };

    // Variables.
    l.avoid = vec![Vec::new(); k_obs];
    for k in 0..=n {
        l.px.push(b.var(format!("px[{k}]")));
        l.vx.push(b.var(format!("vx[{k}]")));
        l.py.push(b.var(format!("py[{k}]")));
        l.vy.push(b.var(format!("vy[{k}]")));
        if k >= 1 {
            for (m, slot) in l.avoid.iter_mut().enumerate() {
                slot.push(b.var(format!("rho_avoid[{m}][{k}]")));
            }
        }
        if k < n {
            l.ux.push(b.var(format!("ux[{k}]")));
            l.uy.push(b.var(format!("uy[{k}]")));
            if has_slack(k) {
                l.rho_x.push(Some(b.var(format!("rho_x[{k}]"))));
                l.rho_y.push(Some(b.var(format!("rho_y[{k}]"))));
            } else {
                l.rho_x.push(None);
                l.rho_y.push(None);
            }
        }
    }
    for j in 1..=n_steps {
        l.step_dx.push(b.var(format!("dx[{j}]")));
        l.step_dy.push(b.var(format!("dy[{j}]")));
    }
    for j in 1..=n_steps {
        l.cross.push(b.var(format!("rho_cross[{j}]")));
    }
    l.node_step = node_steps.clone();

    // Costs.
    let w_pos = weight(c.target_position, WeightParam::TargetPosition);
    let w_vel = weight(c.target_velocity, WeightParam::TargetVelocity);
    for k in 1..=n {
        let kk = k as u16;
        let states = [l.px[k], l.vx[k], l.py[k], l.vy[k]];
        for (j, &v) in states.iter().enumerate() {
            let w = if j % 2 == 0 { &w_pos } else { &w_vel };
            b.square_cost(w, &vec![(v, 1.0)], &Poly::param(Param::ComRef(kk, j as u8)));
        }
    }
    // CoP reference of node k: the support's centre plus the steps taken so far (paper eq. 5).
    let cop_lin = |l: &Layout, k: usize, axis: usize| {
        let u = if axis == 0 { l.ux[k] } else { l.uy[k] };
        let steps = if axis == 0 { &l.step_dx } else { &l.step_dy };
        let mut a = vec![(u, 1.0)];
        for &s in &steps[..node_steps[k]] {
            a.push((s, -1.0));
        }
        a
    };
    let w_cop = weight(c.cop_tracking, WeightParam::CopTracking);
    let w_slack = weight(c.cop_slack, WeightParam::CopSlack);
    for k in 0..n {
        for axis in 0..2 {
            b.square_cost(
                &w_cop,
                &cop_lin(&l, k, axis),
                &Poly::param(Param::Foot(axis as u8)),
            );
        }
        for r in [l.rho_x[k], l.rho_y[k]].into_iter().flatten() {
            b.square_cost(&w_slack, &vec![(r, 1.0)], &Poly::zero());
        }
    }
    let w_avoid = weight(c.avoidance_slack, WeightParam::AvoidanceSlack);
    for slot in &l.avoid {
        for &r in slot {
            b.square_cost(&w_avoid, &vec![(r, 1.0)], &Poly::zero());
        }
    }
    for axis in 0..2 {
        let w = if c.step_length.tunable {
            Poly::param(Param::Weight(WeightParam::StepLength(axis as u8)))
        } else {
            Poly::constant(c.step_length.value[axis])
        };
        let vars = if axis == 0 { &l.step_dx } else { &l.step_dy };
        for (j, &s) in vars.iter().enumerate() {
            b.square_cost(
                &w,
                &vec![(s, 1.0)],
                &Poly::param(Param::StepRef(j as u16, axis as u8)),
            );
        }
    }
    let w_cross = weight(c.cross_step_slack, WeightParam::CrossStepSlack);
    for &r in &l.cross {
        b.square_cost(&w_cross, &vec![(r, 1.0)], &Poly::zero());
    }

    // Equalities: initial state and dynamics (Clarabel zero cone: A x = b).
    let one = || Poly::constant(1.0);
    let k_init = "model.initial_state";
    let states0 = [l.px[0], l.vx[0], l.py[0], l.vy[0]];
    for (j, name) in ["px", "vx", "py", "vy"].iter().enumerate() {
        b.row(
            k_init,
            format!("initial_state.{name}"),
            true,
            vec![(states0[j], one())],
            Poly::param(Param::X0(j as u8)),
        );
    }
    let k_dyn = "model.dynamics";
    let exact = spec.exact_discretization;
    let interval = cassie_support::mpc::lipm_interval(exact, w2, dt);
    for k in 0..n {
        // Transition coefficients: constants for interval k >= 1; runtime parameters for the
        // first interval, whose duration varies (`MpcInput::first_interval`).
        let coef = |j: usize| {
            if k == 0 {
                Poly::param(Param::FirstInterval(j as u8))
            } else {
                Poly::constant(interval[j])
            }
        };
        for (axis, (p, v, u)) in [(&l.px, &l.vx, &l.ux), (&l.py, &l.vy, &l.uy)]
            .into_iter()
            .enumerate()
        {
            let ax = ["x", "y"][axis];
            // p+ = a11 p + a12 v + b1 u (b1 = 0 under forward Euler: no entry).
            let mut row = vec![
                (p[k + 1], one()),
                (p[k], coef(0).scaled(-1.0)),
                (v[k], coef(1).scaled(-1.0)),
            ];
            if exact {
                row.push((u[k], coef(2).scaled(-1.0)));
            }
            b.row(
                k_dyn,
                format!("dynamics.p{ax}[{k}]"),
                true,
                row,
                Poly::zero(),
            );
            // v+ = a21 p + a22 v + b2 u
            b.row(
                k_dyn,
                format!("dynamics.v{ax}[{k}]"),
                true,
                vec![
                    (v[k + 1], one()),
                    (p[k], coef(3).scaled(-1.0)),
                    (v[k], coef(4).scaled(-1.0)),
                    (u[k], coef(5).scaled(-1.0)),
                ],
                Poly::zero(),
            );
        }
    }

    // CoP box |u - ref| <= u_off + rho (paper eq. 13), rho >= 0.
    let k_cop = "constraints.cop_box";
    let u_off = |axis: usize| {
        if spec.u_off_m.tunable {
            Poly::param(Param::UOff(axis as u8))
        } else {
            Poly::constant(spec.u_off_m.value[axis])
        }
    };
    for k in 0..n {
        for axis in 0..2 {
            let ax = ["x", "y"][axis];
            let rho = if axis == 0 { l.rho_x[k] } else { l.rho_y[k] };
            let lin = cop_lin(&l, k, axis);
            let foot = Poly::param(Param::Foot(axis as u8));
            for (sign, bound) in [(1.0, "upper"), (-1.0, "lower")] {
                let mut coeffs: Vec<(usize, Poly)> = lin
                    .iter()
                    .map(|&(j, cj)| (j, Poly::constant(sign * cj)))
                    .collect();
                if let Some(r) = rho {
                    coeffs.push((r, Poly::constant(-1.0)));
                }
                let mut rhs = u_off(axis);
                rhs.add(&foot.scaled(sign));
                b.row(
                    k_cop,
                    format!("cop_box.{ax}.{bound}[{k}]"),
                    false,
                    coeffs,
                    rhs,
                );
            }
            if let Some(r) = rho {
                b.row(
                    k_cop,
                    format!("cop_box.rho_{ax}_nonneg[{k}]"),
                    false,
                    vec![(r, Poly::constant(-1.0))],
                    Poly::zero(),
                );
            }
        }
    }

    // Reachability |u_k - p_k| <= r_max (paper eq. 8).
    let k_reach = "constraints.reachability";
    for k in 0..n {
        for axis in 0..2 {
            let ax = ["x", "y"][axis];
            let (u, p) = if axis == 0 {
                (l.ux[k], l.px[k])
            } else {
                (l.uy[k], l.py[k])
            };
            for (sign, bound) in [(1.0, "upper"), (-1.0, "lower")] {
                b.row(
                    k_reach,
                    format!("reachability.{ax}.{bound}[{k}]"),
                    false,
                    vec![(u, Poly::constant(sign)), (p, Poly::constant(-sign))],
                    Poly::constant(spec.r_max_m[axis]),
                );
            }
        }
    }

    // Avoidance half-spaces d . (p_inter - p_k) - rho <= 0 (paper eq. 11), rho >= 0.
    let k_avoid = "constraints.avoidance";
    for (m, slot) in l.avoid.iter().enumerate() {
        for (idx, &r) in slot.iter().enumerate() {
            let k = idx + 1;
            let (mm, kk) = (m as u8, k as u16);
            b.row(
                k_avoid,
                format!("avoidance[{m}][{k}]"),
                false,
                vec![
                    (
                        l.px[k],
                        Poly::param(Param::ObsNormal(mm, kk, 0)).scaled(-1.0),
                    ),
                    (
                        l.py[k],
                        Poly::param(Param::ObsNormal(mm, kk, 1)).scaled(-1.0),
                    ),
                    (r, Poly::constant(-1.0)),
                ],
                Poly::param(Param::ObsOffset(mm, kk)).scaled(-1.0),
            );
            b.row(
                k_avoid,
                format!("avoidance.rho_nonneg[{m}][{k}]"),
                false,
                vec![(r, Poly::constant(-1.0))],
                Poly::zero(),
            );
        }
    }

    // Cross-step (paper eq. 4): a step placing the left foot lands >= width left of the stance
    // foot, mirrored for the right foot; softened by rho_cross >= 0.
    if let InstanceKind::Step { stance, .. } = kind {
        let k_cross = "constraints.cross_step";
        let width = if spec.cross_min_width_m.tunable {
            Poly::param(Param::CrossMinWidth)
        } else {
            Poly::constant(spec.cross_min_width_m.value)
        };
        for j in 1..=n_steps {
            let dy = l.step_dy[j - 1];
            let r = l.cross[j - 1];
            let sign = match placed_side(stance, j) {
                Side::Left => -1.0,
                Side::Right => 1.0,
            };
            b.row(
                k_cross,
                format!("cross_step[{j}]"),
                false,
                vec![(dy, Poly::constant(sign)), (r, Poly::constant(-1.0))],
                width.scaled(-1.0),
            );
            b.row(
                k_cross,
                format!("cross_step.rho_nonneg[{j}]"),
                false,
                vec![(r, Poly::constant(-1.0))],
                Poly::zero(),
            );
        }
    }

    MpcInstance {
        kind,
        qp: b.build(),
        layout: l,
    }
}
