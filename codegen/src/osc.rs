//! The whole-body OSC QP (issue 5): from an OSC spec (`specs/osc/*.toml`) and the robot spec it
//! names, a QP of fixed structure over `x = [vdot, tau, f_contact, f_loop]`, emitted as
//! - a `QpStructure` whose sparsity comes from the robot's *structural* zeros (the generated
//!   dynamics know that the left foot's Jacobian has no right-leg columns, that M has no
//!   cross-leg entries, ...), so the pattern is exactly what the values can ever fill;
//! - one straight-line `fill` kernel writing every QP value from the tick's dynamics and the
//!   runtime command (task accelerations, weights, force limits), in place, no allocation;
//! - the interior-point solver's KKT tables for that pattern.
//!
//! QP (Clarabel's form, `A x + s = b`, zero cone first):
//! - dynamics `M vdot - B tau - Jc' f - Jl' lambda = -h` (NV rows);
//! - loop closure `Jl vdot = -Jl_dot v`;
//! - spring joints held rigid, `vdot_j = 0` (their torque is a constraint force);
//! - per contact point: friction pyramid `+-fx - mu fz <= 0`, `+-fy - mu fz <= 0`, `-fz <= 0`,
//!   `fz <= fz_max` (the runtime ramps fz_max; a swing point gets ~0);
//! - torque limits from the robot's actuators.
//!
//! Cost `sum_tasks w ||J vdot + Jdot v - a_des||^2 + regularisation`, i.e. `P = 2 J'WJ` and
//! `q = 2 J'W (Jdot v - a_des)`: CoM position, pelvis orientation, stance contact points
//! (zero acceleration, weight per point so swing points get 0) and a posture task on every hinge.

use crate::emit::format_file;
use crate::emit_solver::tables_tokens;
use crate::kkt::{KktSymbolic, QpPattern};
use crate::robot::{RobotSpec, dynamics};
use crate::symbolic::{Arg, ExprId, Graph, emit_function};
use proc_macro2::Literal;
use quote::{format_ident, quote};
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OscSpec {
    pub name: String,
    pub robot: String,
    /// Swing-foot trajectory shape.
    pub swing_trajectory: SwingTrajectory,
    /// Passive spring joints held rigid in the QP (`vdot = 0`, the spring torque becomes a
    /// constraint force): a spring at its rest angle transmits no torque, so an OSC that let it
    /// move would fold the leg instead of carrying load through it.
    #[serde(default)]
    pub rigid_joints: Vec<String>,
    pub contact: ContactSpec,
    pub tasks: Tasks,
    pub regularization: Regularization,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactSpec {
    pub friction: f64,
    /// Per stance contact point: keeps toe and heel loaded, so the foot cannot tip about one
    /// of them (Cassie's foot is a line contact; an unloaded end lifts).
    pub min_normal_force: f64,
    pub max_normal_force: f64,
    pub ramp_s: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tasks {
    pub com: Task3,
    pub pelvis_height: Task1,
    /// Swing-foot contact points: track their trajectory (weight, PD gains).
    pub swing: Task1,
    pub pelvis_orientation: Task3,
    pub contact: ContactTask,
    pub posture: PostureTask,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task3 {
    pub weight: [f64; 3],
    pub kp: [f64; 3],
    pub kd: [f64; 3],
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwingTrajectory {
    /// Height of the swing foot above its lift-off height at mid-step, metres.
    pub apex_height_m: f64,
    /// Downward speed of the swing foot at touchdown, m/s (a small one makes contact certain).
    pub touchdown_velocity_mps: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task1 {
    pub weight: f64,
    pub kp: f64,
    pub kd: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactTask {
    pub weight: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PostureTask {
    pub weight: f64,
    pub kp: f64,
    pub kd: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Regularization {
    pub vdot: f64,
    pub torque: f64,
    pub contact_force: f64,
    pub loop_force: f64,
}

impl OscSpec {
    /// Parses and checks ranges; errors carry the file and (from TOML) line and column.
    pub fn parse(text: &str, file: &str) -> Result<OscSpec, String> {
        let s: OscSpec = toml::from_str(text).map_err(|e| format!("{file}: {e}"))?;
        let nonneg = |what: &str, x: f64| {
            if x.is_finite() && x >= 0.0 {
                Ok(())
            } else {
                Err(format!(
                    "{file}: {what} must be finite and >= 0 (found {x})"
                ))
            }
        };
        nonneg("contact.friction", s.contact.friction)?;
        nonneg("contact.max_normal_force", s.contact.max_normal_force)?;
        nonneg("contact.min_normal_force", s.contact.min_normal_force)?;
        if s.contact.min_normal_force >= s.contact.max_normal_force {
            return Err(format!(
                "{file}: contact.min_normal_force must be below max_normal_force"
            ));
        }
        nonneg("contact.ramp_s", s.contact.ramp_s)?;
        for (n, t) in [
            ("com", &s.tasks.com),
            ("pelvis_orientation", &s.tasks.pelvis_orientation),
        ] {
            for k in 0..3 {
                nonneg(&format!("tasks.{n}.weight"), t.weight[k])?;
                nonneg(&format!("tasks.{n}.kp"), t.kp[k])?;
                nonneg(&format!("tasks.{n}.kd"), t.kd[k])?;
            }
        }
        nonneg("tasks.pelvis_height.weight", s.tasks.pelvis_height.weight)?;
        nonneg("tasks.pelvis_height.kp", s.tasks.pelvis_height.kp)?;
        nonneg("tasks.pelvis_height.kd", s.tasks.pelvis_height.kd)?;
        nonneg("tasks.contact.weight", s.tasks.contact.weight)?;
        nonneg("tasks.swing.weight", s.tasks.swing.weight)?;
        nonneg("tasks.swing.kp", s.tasks.swing.kp)?;
        nonneg("tasks.swing.kd", s.tasks.swing.kd)?;
        nonneg(
            "swing_trajectory.apex_height_m",
            s.swing_trajectory.apex_height_m,
        )?;
        nonneg(
            "swing_trajectory.touchdown_velocity_mps",
            s.swing_trajectory.touchdown_velocity_mps,
        )?;
        nonneg("tasks.posture.weight", s.tasks.posture.weight)?;
        nonneg("tasks.posture.kp", s.tasks.posture.kp)?;
        nonneg("tasks.posture.kd", s.tasks.posture.kd)?;
        let r = &s.regularization;
        for (n, x) in [
            ("vdot", r.vdot),
            ("torque", r.torque),
            ("contact_force", r.contact_force),
            ("loop_force", r.loop_force),
        ] {
            if !(x.is_finite() && x > 0.0) {
                return Err(format!(
                    "{file}: regularization.{n} must be > 0 (it keeps the QP strictly convex)"
                ));
            }
        }
        Ok(s)
    }
}

/// Layout of the runtime command vector the fill kernel reads (`OscCommand::as_array`).
struct Cmd {
    com_acc: usize,
    height_acc: usize,
    w_height: usize,
    ori_acc: usize,
    posture_acc: usize,
    w_com: usize,
    w_ori: usize,
    w_contact: usize,
    w_posture: usize,
    fz_max: usize,
    fz_min: usize,
    contact_acc: usize,
    rigid_acc: usize,
    len: usize,
}

impl Cmd {
    fn new(nj: usize, np: usize, nr: usize) -> Cmd {
        let mut at = 0;
        let mut take = |n: usize| {
            let s = at;
            at += n;
            s
        };
        let c = Cmd {
            com_acc: take(3),
            height_acc: take(1),
            w_height: take(1),
            ori_acc: take(3),
            posture_acc: take(nj),
            w_com: take(3),
            w_ori: take(3),
            w_contact: take(np),
            w_posture: take(1),
            fz_max: take(np),
            fz_min: take(np),
            contact_acc: take(3 * np),
            rigid_acc: take(nr),
            len: 0,
        };
        Cmd { len: at, ..c }
    }
}

/// Generated `generated/src/<name>/mod.rs` and `solver.rs` (without headers).
pub fn files(osc: &OscSpec, robot: &RobotSpec) -> Result<Vec<(String, String)>, String> {
    let nv = robot.nv();
    let nj = nv - 6;
    let np = robot.point.len();
    let nl = robot.distance.len();
    let nu = robot.actuator.len();
    let rigid: Vec<usize> = osc
        .rigid_joints
        .iter()
        .map(|j| {
            robot
                .dof_of_joint(j)
                .ok_or_else(|| format!("rigid_joints: robot `{}` has no hinge `{j}`", robot.name))
        })
        .collect::<Result<_, _>>()?;
    let nr = rigid.len();
    let n = nv + nu + 3 * np + nl + nr;
    let (ix_tau, ix_f, ix_l) = (nv, nv + nu, nv + nu + 3 * np);
    let ix_r = ix_l + nl;

    // Structural zeros of the robot's quantities: which entries can ever be nonzero.
    let mut rg = Graph::new();
    let d = dynamics::build(&mut rg, robot);
    let rz = rg.zero();
    let nz = |v: &[ExprId]| -> Vec<bool> { v.iter().map(|&e| e != rz).collect() };

    let mut g = Graph::new();
    let zero = g.zero();
    // Inputs: tick quantities (structural zeros become constant 0) and the command.
    let input = |g: &mut Graph, name: &str, pattern: &[bool]| -> (Vec<ExprId>, Vec<ExprId>) {
        let vars = g.vars(name, pattern.len());
        let used = vars
            .iter()
            .zip(pattern)
            .map(|(&v, &p)| if p { v } else { g.zero() })
            .collect();
        (vars, used)
    };
    let (m_vars, m) = input(&mut g, "m", &nz(&d.mass_matrix));
    let (h_vars, h) = input(&mut g, "h", &nz(&d.bias));
    let (jc_vars, jc) = input(&mut g, "jc", &nz(&d.contact_jac));
    let (jcd_vars, jcd) = input(&mut g, "jcd", &nz(&d.contact_jdotv));
    let (jl_vars, jl) = input(&mut g, "jl", &nz(&d.loop_jac));
    let (jld_vars, jld) = input(&mut g, "jld", &nz(&d.loop_jdotv));
    let (jcom_vars, jcom) = input(&mut g, "jcom", &nz(&d.com_jac));
    let (jcomd_vars, jcomd) = input(&mut g, "jcomd", &nz(&d.com_jdotv));
    let (jp_vars, jp) = input(&mut g, "jp", &nz(&d.pelvis_jac));
    let cmd = Cmd::new(nj, np, nr);
    let c_vars = g.vars("c", cmd.len);
    let c = |k: usize| c_vars[k];

    // Dense P (upper triangle used) and q, accumulated task by task.
    let mut p = vec![vec![zero; n]; n];
    let mut q = vec![zero; n];
    let two = g.constant(2.0);
    // Adds w ||J x + d - a||^2 for one row (J over vdot columns).
    let add_row = |g: &mut Graph,
                   p: &mut Vec<Vec<ExprId>>,
                   q: &mut Vec<ExprId>,
                   w: ExprId,
                   jrow: &[ExprId],
                   dmina: ExprId| {
        let w2 = g.mul(two, w);
        for a in 0..nv {
            if jrow[a] == zero {
                continue;
            }
            let wa = g.mul(w2, jrow[a]);
            let qa = g.mul(wa, dmina);
            q[a] = g.add(q[a], qa);
            for b in a..nv {
                if jrow[b] == zero {
                    continue;
                }
                let t = g.mul(wa, jrow[b]);
                p[a][b] = g.add(p[a][b], t);
            }
        }
    };
    for r in 0..3 {
        let dm = g.sub(jcomd[r], c(cmd.com_acc + r));
        add_row(
            &mut g,
            &mut p,
            &mut q,
            c(cmd.w_com + r),
            &jcom[r * nv..(r + 1) * nv],
            dm,
        );
    }
    {
        // Pelvis height: the root's linear rows have zero J-dot-v (v holds the world velocity of
        // the root origin itself).
        let dm = g.neg(c(cmd.height_acc));
        add_row(
            &mut g,
            &mut p,
            &mut q,
            c(cmd.w_height),
            &jp[2 * nv..3 * nv],
            dm,
        );
    }
    for r in 0..3 {
        // Pelvis angular acceleration: J-dot-v of the world angular velocity is zero (the
        // root's body-frame rate rotated by R: d/dt (R w) = R wdot since Rdot w = R [w]x w = 0).
        let dm = g.neg(c(cmd.ori_acc + r));
        add_row(
            &mut g,
            &mut p,
            &mut q,
            c(cmd.w_ori + r),
            &jp[(3 + r) * nv..(4 + r) * nv],
            dm,
        );
    }
    for k in 0..np {
        for r in 0..3 {
            // Stance points: zero acceleration; swing points: their trajectory's (PD) target.
            let row = 3 * k + r;
            let dm = g.sub(jcd[row], c(cmd.contact_acc + row));
            add_row(
                &mut g,
                &mut p,
                &mut q,
                c(cmd.w_contact + k),
                &jc[row * nv..(row + 1) * nv],
                dm,
            );
        }
    }
    for j in 0..nj {
        let mut row = vec![zero; nv];
        row[6 + j] = g.one();
        let dm = g.neg(c(cmd.posture_acc + j));
        add_row(&mut g, &mut p, &mut q, c(cmd.w_posture), &row, dm);
    }
    let reg = &osc.regularization;
    for (i, prow) in p.iter_mut().enumerate() {
        let w = if i < ix_tau {
            reg.vdot
        } else if i < ix_f {
            reg.torque
        } else if i < ix_l {
            reg.contact_force
        } else {
            // Loop and rigid-joint forces.
            reg.loop_force
        };
        let r = g.constant(2.0 * w);
        prow[i] = g.add(prow[i], r);
    }

    // Constraints, dense, then compressed.
    let mut a_rows: Vec<Vec<ExprId>> = Vec::new();
    let mut b_rows: Vec<ExprId> = Vec::new();
    let mut names: Vec<String> = Vec::new();
    let mut blocks: Vec<(&'static str, usize, usize)> = Vec::new();
    let block = |blocks: &mut Vec<(&'static str, usize, usize)>,
                 key: &'static str,
                 start: usize,
                 end: usize| {
        blocks.push((key, start, end));
    };
    let start = a_rows.len();
    for i in 0..nv {
        let mut row = vec![zero; n];
        row[..nv].copy_from_slice(&m[i * nv..(i + 1) * nv]);
        for (u, act) in robot.actuator.iter().enumerate() {
            if robot.dof_of_joint(&act.joint) == Some(i) {
                row[ix_tau + u] = g.constant(-1.0);
            }
        }
        for k in 0..3 * np {
            row[ix_f + k] = g.neg(jc[k * nv + i]);
        }
        for l in 0..nl {
            row[ix_l + l] = g.neg(jl[l * nv + i]);
        }
        for (k, &d) in rigid.iter().enumerate() {
            if d == i {
                row[ix_r + k] = g.constant(-1.0);
            }
        }
        a_rows.push(row);
        b_rows.push(g.neg(h[i]));
        names.push(format!("dynamics[{i}]"));
    }
    block(&mut blocks, "dynamics", start, a_rows.len());
    let start = a_rows.len();
    for (l, lp) in robot.distance.iter().enumerate() {
        let mut row = vec![zero; n];
        row[..nv].copy_from_slice(&jl[l * nv..(l + 1) * nv]);
        a_rows.push(row);
        b_rows.push(g.neg(jld[l]));
        names.push(format!("loop.{}", lp.name));
    }
    block(&mut blocks, "loop_closure", start, a_rows.len());
    let start = a_rows.len();
    for (k, &d) in rigid.iter().enumerate() {
        // vdot_j = a_j: zero holds the spring rigid; a damping target (runtime) bleeds off the
        // spring's oscillation, which the rigid model cannot see.
        let mut row = vec![zero; n];
        row[d] = g.one();
        a_rows.push(row);
        b_rows.push(c(cmd.rigid_acc + k));
        names.push(format!("rigid.{}", osc.rigid_joints[k]));
    }
    block(&mut blocks, "rigid_joints", start, a_rows.len());
    let n_eq = a_rows.len();
    let mu = g.constant(osc.contact.friction);
    let neg_mu = g.neg(mu);
    let start = a_rows.len();
    for (k, pt) in robot.point.iter().enumerate() {
        for (axis, label) in [(0, "x"), (1, "y")] {
            for sign in [1.0, -1.0] {
                let mut row = vec![zero; n];
                row[ix_f + 3 * k + axis] = g.constant(sign);
                row[ix_f + 3 * k + 2] = neg_mu;
                a_rows.push(row);
                b_rows.push(zero);
                names.push(format!(
                    "friction.{}.{}{label}",
                    pt.name,
                    if sign > 0.0 { "+" } else { "-" }
                ));
            }
        }
    }
    block(&mut blocks, "contact.friction", start, a_rows.len());
    let start = a_rows.len();
    for (k, pt) in robot.point.iter().enumerate() {
        let mut row = vec![zero; n];
        row[ix_f + 3 * k + 2] = g.constant(-1.0);
        a_rows.push(row);
        b_rows.push(g.neg(c(cmd.fz_min + k)));
        names.push(format!("normal_force.{}.min", pt.name));
        let mut row = vec![zero; n];
        row[ix_f + 3 * k + 2] = g.one();
        a_rows.push(row);
        b_rows.push(c(cmd.fz_max + k));
        names.push(format!("normal_force.{}.max", pt.name));
    }
    block(&mut blocks, "contact.max_normal_force", start, a_rows.len());
    let start = a_rows.len();
    for (u, act) in robot.actuator.iter().enumerate() {
        let (lo, hi) = {
            let (a, b) = (act.gear * act.ctrl_range[0], act.gear * act.ctrl_range[1]);
            (a.min(b), a.max(b))
        };
        let mut row = vec![zero; n];
        row[ix_tau + u] = g.one();
        a_rows.push(row);
        b_rows.push(g.constant(hi));
        names.push(format!("torque.{}.max", act.name));
        let mut row = vec![zero; n];
        row[ix_tau + u] = g.constant(-1.0);
        a_rows.push(row);
        b_rows.push(g.constant(-lo));
        names.push(format!("torque.{}.min", act.name));
    }
    block(&mut blocks, "torque_limits", start, a_rows.len());
    let mrows = a_rows.len();

    // CSC compression; structural zeros of the symbolic values are dropped, everything else is
    // kept even if a runtime value happens to be zero (fixed pattern).
    let mut p_colptr = vec![0usize];
    let mut p_rowval = Vec::new();
    let mut p_vals = Vec::new();
    for col in 0..n {
        for (row, prow) in p.iter().enumerate().take(col + 1) {
            if prow[col] != zero {
                p_rowval.push(row);
                p_vals.push(prow[col]);
            }
        }
        p_colptr.push(p_rowval.len());
    }
    let mut a_colptr = vec![0usize];
    let mut a_rowval = Vec::new();
    let mut a_vals = Vec::new();
    for col in 0..n {
        for (row, arow) in a_rows.iter().enumerate() {
            if arow[col] != zero {
                a_rowval.push(row);
                a_vals.push(arow[col]);
            }
        }
        a_colptr.push(a_rowval.len());
    }

    let tick_args = [
        ("m", &m_vars),
        ("h", &h_vars),
        ("jc", &jc_vars),
        ("jcd", &jcd_vars),
        ("jl", &jl_vars),
        ("jld", &jld_vars),
        ("jcom", &jcom_vars),
        ("jcomd", &jcomd_vars),
        ("jp", &jp_vars),
        ("c", &c_vars),
    ];
    let inputs: Vec<Arg> = tick_args
        .iter()
        .map(|(nm, e)| Arg { name: nm, exprs: e })
        .collect();
    let fill = emit_function(
        &g,
        "fill_arrays",
        &inputs,
        &[
            Arg {
                name: "p",
                exprs: &p_vals,
            },
            Arg {
                name: "q",
                exprs: &q,
            },
            Arg {
                name: "a",
                exprs: &a_vals,
            },
            Arg {
                name: "b",
                exprs: &b_rows,
            },
        ],
    )
    .map_err(|e| format!("emitting the OSC fill kernel: {e}"))?;

    let mut var_names: Vec<String> = (0..nv).map(|i| format!("vdot[{i}]")).collect();
    var_names.extend(robot.actuator.iter().map(|a| format!("tau.{}", a.name)));
    for pt in &robot.point {
        for ax in ["x", "y", "z"] {
            var_names.push(format!("f.{}.{ax}", pt.name));
        }
    }
    var_names.extend(robot.distance.iter().map(|l| format!("lambda.{}", l.name)));
    var_names.extend(osc.rigid_joints.iter().map(|j| format!("lambda_rigid.{j}")));

    let sym = KktSymbolic::analyse(&QpPattern {
        n,
        m: mrows,
        n_eq,
        p_colptr: &p_colptr,
        p_rowval: &p_rowval,
        a_colptr: &a_colptr,
        a_rowval: &a_rowval,
    })
    .map_err(|e| format!("{}: KKT analysis: {e}", osc.name))?;
    let tables = tables_tokens(&osc.name, &sym);
    let solver_doc = format!(
        " Interior-point solver tables of the OSC QP `{}`: KKT {}, nnz(L) {}.",
        osc.name,
        sym.n_kkt(),
        sym.nnz_l()
    );
    let solver_file = format_file(quote! {
        #![doc = #solver_doc]
        #![allow(clippy::unreadable_literal)]
        #tables
    })?;

    let lit = Literal::usize_unsuffixed;
    let f = |x: f64| Literal::f64_unsuffixed(x);
    let arr3 = |a: [f64; 3]| {
        let v = a.map(f);
        quote!([#(#v),*])
    };
    let usz = |v: &[usize]| {
        let l = v.iter().map(|&x| lit(x));
        quote!([#(#l),*])
    };
    let nr_ = lit(nr);
    let rigid_dofs = usz(&rigid);
    let (nl_, np_, nu_, nj_, n_, m_, neq_) = (
        lit(nl),
        lit(np),
        lit(nu),
        lit(nj),
        lit(n),
        lit(mrows),
        lit(n_eq),
    );
    let (nnzp, nnza, ncmd) = (lit(p_vals.len()), lit(a_vals.len()), lit(cmd.len));
    let (pcp, prv, acp, arv) = (
        usz(&p_colptr),
        usz(&p_rowval),
        usz(&a_colptr),
        usz(&a_rowval),
    );
    let vnames = var_names.iter();
    let rnames = names.iter();
    let blocks_t = blocks.iter().map(|(k, s, e)| {
        let (s, e) = (lit(*s), lit(*e));
        quote!(cassie_support::RowBlock { spec_key: #k, start: #s, end: #e })
    });
    let qp_name = &osc.name;
    let nblocks = lit(blocks.len());
    let robot_mod = format_ident!("{}", robot.name);
    let t = &osc.tasks;
    let (wc, kpc, kdc) = (arr3(t.com.weight), arr3(t.com.kp), arr3(t.com.kd));
    let (wo, kpo, kdo) = (
        arr3(t.pelvis_orientation.weight),
        arr3(t.pelvis_orientation.kp),
        arr3(t.pelvis_orientation.kd),
    );
    let (wh, kph, kdh) = (
        f(t.pelvis_height.weight),
        f(t.pelvis_height.kp),
        f(t.pelvis_height.kd),
    );
    let (wsw, kpsw, kdsw) = (f(t.swing.weight), f(t.swing.kp), f(t.swing.kd));
    let (apex, tdv) = (
        f(osc.swing_trajectory.apex_height_m),
        f(osc.swing_trajectory.touchdown_velocity_mps),
    );
    let (wct, wp, kpp, kdp) = (
        f(t.contact.weight),
        f(t.posture.weight),
        f(t.posture.kp),
        f(t.posture.kd),
    );
    let fmin = f(osc.contact.min_normal_force);
    let (mu_l, fmax, ramp) = (
        f(osc.contact.friction),
        f(osc.contact.max_normal_force),
        f(osc.contact.ramp_s),
    );
    let offs = [
        cmd.com_acc,
        cmd.ori_acc,
        cmd.posture_acc,
        cmd.w_com,
        cmd.w_ori,
        cmd.w_contact,
        cmd.w_posture,
        cmd.fz_max,
    ]
    .map(lit);
    let [o_ca, o_oa, o_pa, o_wc, o_wo, o_wct, o_wp, o_fz] = offs;
    let (o_ha, o_wh) = (lit(cmd.height_acc), lit(cmd.w_height));
    let (o_fmin, e_fmin) = (lit(cmd.fz_min), lit(cmd.fz_min + np));
    let (o_cacc, e_cacc) = (lit(cmd.contact_acc), lit(cmd.contact_acc + 3 * np));
    let (o_racc, e_racc) = (lit(cmd.rigid_acc), lit(cmd.rigid_acc + nr));
    let ends = [
        cmd.com_acc + 3,
        cmd.ori_acc + 3,
        cmd.posture_acc + nj,
        cmd.w_com + 3,
        cmd.w_ori + 3,
        cmd.w_contact + np,
        cmd.fz_max + np,
    ]
    .map(lit);
    let [e_ca, e_oa, e_pa, e_wc, e_wo, e_wct, e_fz] = ends;
    let doc = format!(
        " Generated OSC QP `{}` for robot `{}`: n {n}, m {mrows} ({n_eq} equalities), nnz(P) {}, \
         nnz(A) {}.",
        osc.name,
        robot.name,
        p_vals.len(),
        a_vals.len()
    );
    let mod_file = format_file(quote! {
        #![doc = #doc]
        #![allow(clippy::unreadable_literal, clippy::excessive_precision, clippy::approx_constant)]
        mod fill;
        pub mod solver;

        use crate::#robot_mod::{NV, Tick};

        /// Motors (decision variables `tau`).
        pub const NU: usize = #nu_;
        /// Contact points (3 force components each).
        pub const NP: usize = #np_;
        /// Loop closures (one force each).
        pub const NL: usize = #nl_;
        /// Hinges (posture task rows).
        pub const NJ: usize = #nj_;
        /// Joints held rigid in the QP (spring joints), one constraint force each.
        pub const NR: usize = #nr_;
        /// Their velocity indices.
        pub const RIGID_DOFS: [usize; NR] = #rigid_dofs;
        /// Decision variables: `[vdot (NV), tau (NU), f (3 NP), lambda (NL), lambda_rigid (NR)]`.
        pub const N: usize = #n_;
        /// Constraint rows (the first `N_EQ` are equalities).
        pub const M: usize = #m_;
        pub const N_EQ: usize = #neq_;
        pub const NNZ_P: usize = #nnzp;
        pub const NNZ_A: usize = #nnza;
        /// First index of each block of `x`.
        pub const IX_TAU: usize = NV;
        pub const IX_F: usize = NV + NU;
        pub const IX_LAMBDA: usize = NV + NU + 3 * NP;
        pub const IX_RIGID: usize = NV + NU + 3 * NP + NL;
        const NCMD: usize = #ncmd;

        /// Spec defaults.
        pub const FRICTION: f64 = #mu_l;
        pub const MAX_NORMAL_FORCE: f64 = #fmax;
        pub const MIN_NORMAL_FORCE: f64 = #fmin;
        pub const FORCE_RAMP_S: f64 = #ramp;
        pub const COM_WEIGHT: [f64; 3] = #wc;
        pub const COM_KP: [f64; 3] = #kpc;
        pub const COM_KD: [f64; 3] = #kdc;
        pub const HEIGHT_WEIGHT: f64 = #wh;
        pub const HEIGHT_KP: f64 = #kph;
        pub const HEIGHT_KD: f64 = #kdh;
        pub const ORIENTATION_WEIGHT: [f64; 3] = #wo;
        pub const ORIENTATION_KP: [f64; 3] = #kpo;
        pub const ORIENTATION_KD: [f64; 3] = #kdo;
        pub const CONTACT_WEIGHT: f64 = #wct;
        pub const SWING_WEIGHT: f64 = #wsw;
        pub const SWING_KP: f64 = #kpsw;
        pub const SWING_KD: f64 = #kdsw;
        /// Swing-foot apex above lift-off height (m) and touchdown speed (m/s).
        pub const SWING_APEX_M: f64 = #apex;
        pub const SWING_TOUCHDOWN_MPS: f64 = #tdv;
        pub const POSTURE_WEIGHT: f64 = #wp;
        pub const POSTURE_KP: f64 = #kpp;
        pub const POSTURE_KD: f64 = #kdp;

        static P_COLPTR: [usize; N + 1] = #pcp;
        static P_ROWVAL: [usize; NNZ_P] = #prv;
        static A_COLPTR: [usize; N + 1] = #acp;
        static A_ROWVAL: [usize; NNZ_A] = #arv;
        static VAR_NAMES: [&str; N] = [#(#vnames),*];
        static ROW_NAMES: [&str; M] = [#(#rnames),*];
        static ROW_BLOCKS: [cassie_support::RowBlock; #nblocks] = [#(#blocks_t),*];

        /// The QP's fixed structure.
        pub static QP: cassie_support::QpStructure = cassie_support::QpStructure {
            name: #qp_name,
            n: N,
            m: M,
            n_eq: N_EQ,
            p_colptr: &P_COLPTR,
            p_rowval: &P_ROWVAL,
            a_colptr: &A_COLPTR,
            a_rowval: &A_ROWVAL,
            var_names: &VAR_NAMES,
            row_names: &ROW_NAMES,
            row_blocks: &ROW_BLOCKS,
        };

        /// What the controller asks of one tick: task accelerations (PD + feed-forward, computed
        /// by the caller), task weights and contact force limits.
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct OscCommand {
            /// Desired CoM acceleration, world.
            pub com_acc: [f64; 3],
            /// Desired pelvis height acceleration (world z of the root origin).
            pub height_acc: f64,
            pub height_weight: f64,
            /// Desired pelvis angular acceleration, world.
            pub orientation_acc: [f64; 3],
            /// Desired hinge accelerations (posture task).
            pub posture_acc: [f64; NJ],
            pub com_weight: [f64; 3],
            pub orientation_weight: [f64; 3],
            /// Per contact point: stance weight (0 when the point is in swing).
            pub contact_weight: [f64; NP],
            pub posture_weight: f64,
            /// Per contact point: normal-force upper limit (ramped at touchdown, ~0 in swing).
            pub max_normal_force: [f64; NP],
            /// Per contact point: normal-force lower limit (0 in swing and while ramping).
            pub min_normal_force: [f64; NP],
            /// Per contact point (3 each): target acceleration, world (0 in stance; the swing
            /// trajectory's PD target in swing).
            pub contact_acc: [f64; 3 * NP],
            /// Per rigid joint: its acceleration in the QP (0 = rigid; a damping target).
            pub rigid_acc: [f64; NR],
        }

        impl OscCommand {
            /// The spec's weights, zero accelerations, every contact loaded.
            pub fn defaults() -> Self {
                OscCommand {
                    com_acc: [0.0; 3],
                    height_acc: 0.0,
                    height_weight: HEIGHT_WEIGHT,
                    orientation_acc: [0.0; 3],
                    posture_acc: [0.0; NJ],
                    com_weight: COM_WEIGHT,
                    orientation_weight: ORIENTATION_WEIGHT,
                    contact_weight: [CONTACT_WEIGHT; NP],
                    posture_weight: POSTURE_WEIGHT,
                    max_normal_force: [MAX_NORMAL_FORCE; NP],
                    min_normal_force: [MIN_NORMAL_FORCE; NP],
                    contact_acc: [0.0; 3 * NP],
                    rigid_acc: [0.0; NR],
                }
            }

            fn as_array(&self) -> [f64; NCMD] {
                let mut c = [0.0; NCMD];
                c[#o_ca..#e_ca].copy_from_slice(&self.com_acc);
                c[#o_oa..#e_oa].copy_from_slice(&self.orientation_acc);
                c[#o_pa..#e_pa].copy_from_slice(&self.posture_acc);
                c[#o_wc..#e_wc].copy_from_slice(&self.com_weight);
                c[#o_wo..#e_wo].copy_from_slice(&self.orientation_weight);
                c[#o_wct..#e_wct].copy_from_slice(&self.contact_weight);
                c[#o_wp] = self.posture_weight;
                c[#o_ha] = self.height_acc;
                c[#o_wh] = self.height_weight;
                c[#o_fz..#e_fz].copy_from_slice(&self.max_normal_force);
                c[#o_fmin..#e_fmin].copy_from_slice(&self.min_normal_force);
                c[#o_cacc..#e_cacc].copy_from_slice(&self.contact_acc);
                c[#o_racc..#e_racc].copy_from_slice(&self.rigid_acc);
                c
            }
        }

        /// Writes every value of the QP for this tick, in place (no allocation).
        ///
        /// # Panics
        /// If `values` was not built for [`QP`] (a programming error, not input-driven).
        pub fn fill(t: &Tick, cmd: &OscCommand, values: &mut cassie_support::QpValues) {
            let (p, q, a, b) = values.arrays_mut::<NNZ_P, N, NNZ_A, M>();
            fill::fill_arrays(
                &t.mass_matrix,
                &t.bias,
                &t.contact_jac,
                &t.contact_jdotv,
                &t.loop_jac,
                &t.loop_jdotv,
                &t.com_jac,
                &t.com_jdotv,
                &t.pelvis_jac,
                &cmd.as_array(),
                p,
                q,
                a,
                b,
            );
        }
    })?;
    let fill_doc = format!(" Generated value kernel of the OSC QP `{}`.", osc.name);
    let fill_file = format_file(quote! {
        #![doc = #fill_doc]
        #![allow(clippy::all, clippy::pedantic, unused_parens)]
        #fill
    })?;
    let dir = format!("generated/src/{}", osc.name);
    Ok(vec![
        (format!("{dir}/mod.rs"), mod_file),
        (format!("{dir}/fill.rs"), fill_file),
        (format!("{dir}/solver.rs"), solver_file),
    ])
}
