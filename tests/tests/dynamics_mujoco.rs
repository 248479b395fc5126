//! Cross-checks of the generated reduced Cassie model (`cassie_generated::cassie`, 20 velocity
//! DoF) against MuJoCo 3.17 on the full model (`agility_cassie/scene.xml`, 32 DoF), and
//! finite-difference checks of every J-dot-v of the generated code.
//!
//! States: reduced configurations sampled in a band around `home` (seeded ChaCha8), the tarsus
//! of each leg solved so the generated achilles loop closes (`loop_residual` = 0), velocities
//! with the tarsus rates solved so `loop_jac v` = 0. Each is mapped to a full MuJoCo state
//! (`common/cassie_full.rs`): the reduced coordinates copied, heel springs 0, the achilles-rod
//! ball and the foot-crank/plantar-rod angles placed by Gauss-Newton so all four `connect`
//! equalities hold, full `qvel = T v` with minimum-norm passive velocities (the rod's spin about
//! its own axis is the null direction), and `Tdot v`, the minimum-norm passive accelerations
//! that keep the equalities at zero reduced acceleration, computed by the second-order formula
//! `J_p a_p = -Jdot_c qvel` with `Jdot_c` from `mj_jacDot` (exact, no differencing).
//!
//! - Check A: a MuJoCo model whose inertials are the reduced model's (`BODIES` written into the
//!   same bodies, every other body massless, dropped dampings zeroed) must agree with the
//!   generated code to rounding on every quantity.
//! - Check B: on the unmodified model the kinematics still agree exactly; CoM, its Jacobian, M
//!   and h differ only through the lumped passive bodies (achilles rod, foot crank, plantar rod
//!   moving with their parents at their `home` pose) and the dropped dampings: the generated
//!   values equal the full model's once those bodies' own contributions are swapped for rigid
//!   copies (an identity checked to rounding), and the raw differences are bounded by the size
//!   of those contributions.
//!
//! Run with `--nocapture` to see the worst errors measured.

#[path = "common/cassie_full.rs"]
mod cassie_full;
#[path = "common/cassie_states.rs"]
mod cassie_states;

use cassie_full::{
    Layout, Sim, body_id, body_inertial, body_name, com_and_jac, inertia_matrix, load_scene,
    map_state, refresh_subtree_mass, select_columns, set_body_inertial,
};
use cassie_generated::cassie::{BODIES, CONTACT_POINTS, JOINT_NAMES, JOINTS, LOOPS, NQ, NV, Tick};
use cassie_states::{RedState, random_states, tick};
use mujoco_rs::prelude::*;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// Random states per check (the issue asks for at least 100).
const N_STATES: usize = 120;

fn mat(rows: usize, cols: usize, data: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, data)
}

/// Orthonormal basis (NV x (NV - 2)) of the null space of the 2 x NV loop Jacobian: the
/// eigenvectors of the projector I - L'(LL')^-1 L with eigenvalue 1.
fn null_basis(loop_jac: &DMatrix<f64>) -> DMatrix<f64> {
    let l = loop_jac;
    let gram = l * l.transpose();
    let proj = DMatrix::identity(NV, NV)
        - l.transpose() * gram.try_inverse().expect("loop Jacobian rank") * l;
    let eig = proj.symmetric_eigen();
    let cols: Vec<usize> = (0..NV).filter(|&i| eig.eigenvalues[i] > 0.5).collect();
    assert_eq!(cols.len(), NV - l.nrows(), "null space dimension");
    select_columns(&eig.eigenvectors, &cols)
}

/// An acceleration with `loop_jac vdot + loop_jdotv = 0` (minimum norm).
fn admissible_accel(loop_jac: &DMatrix<f64>, loop_jdotv: &[f64; 2]) -> DVector<f64> {
    let l = loop_jac;
    let gram = (l * l.transpose())
        .try_inverse()
        .expect("loop Jacobian rank");
    -(l.transpose() * gram * DVector::from_column_slice(loop_jdotv))
}

// ---------------------------------------------------------------------------------------------
// Error bookkeeping

struct Entry {
    name: String,
    worst: f64,
    state: usize,
    tol: f64,
    unit: &'static str,
}

/// Worst error per quantity over all states, with its tolerance; printed, then asserted.
#[derive(Default)]
struct Report {
    entries: Vec<Entry>,
}

impl Report {
    fn record(&mut self, name: &str, err: f64, state: usize, tol: f64, unit: &'static str) {
        assert!(err.is_finite(), "{name}: non-finite error at state {state}");
        match self.entries.iter_mut().find(|e| e.name == name) {
            Some(e) => {
                if err > e.worst {
                    e.worst = err;
                    e.state = state;
                }
            }
            None => self.entries.push(Entry {
                name: name.to_string(),
                worst: err,
                state,
                tol,
                unit,
            }),
        }
    }

    /// Prints the table and fails naming every quantity over its tolerance.
    fn finish(&self, title: &str, states: &[RedState]) {
        println!("\n{title}: worst over {} states", states.len());
        println!(
            "  {:<58} {:>11} {:>11}  unit",
            "quantity", "worst", "tolerance"
        );
        for e in &self.entries {
            println!(
                "  {:<58} {:>11.3e} {:>11.3e}  {}",
                e.name, e.worst, e.tol, e.unit
            );
        }
        let failures: Vec<String> = self
            .entries
            .iter()
            .filter(|e| e.worst > e.tol) // errors are finite (checked in `record`)
            .map(|e| {
                format!(
                    "{}: {:.3e} > {:.3e} {} at state {} (q = {:?}, v = {:?})",
                    e.name, e.worst, e.tol, e.unit, e.state, states[e.state].q, states[e.state].v
                )
            })
            .collect();
        assert!(
            failures.is_empty(),
            "{title}: {} quantities out of tolerance:\n{}",
            failures.len(),
            failures.join("\n")
        );
    }
}

fn max_abs(m: &DMatrix<f64>) -> f64 {
    m.amax()
}

fn spectral_norm_sym(m: &DMatrix<f64>) -> f64 {
    m.clone().symmetric_eigen().eigenvalues.amax()
}

// ---------------------------------------------------------------------------------------------
// Models

/// Full-model body names merged into a reduced body (the `merged` entries are
/// "name (mass): how").
fn merged_names(b: &cassie_generated::cassie::BodyInertial) -> Vec<&'static str> {
    b.merged
        .iter()
        .map(|s| s.split(" (").next().unwrap_or(s).trim())
        .collect()
}

/// Full-model bodies merged into a reduced parent while their own joint moves in the full
/// model (a passive dof placed by the closure): (body, reduced parent). The heel spring (held at
/// 0 in both) and the knee spring (no joint) are rigid in the full model too.
fn moving_merged(m: &MjModel, layout: &Layout) -> Vec<(usize, usize)> {
    let mut out = vec![];
    for b in BODIES.iter() {
        let parent = body_id(m, b.name);
        for name in merged_names(b) {
            let id = body_id(m, name);
            let dofs = m.body_dofnum()[id] as usize;
            let adr = m.body_dofadr()[id];
            let moving = dofs > 0
                && (adr as usize..adr as usize + dofs).all(|d| layout.passive_dof.contains(&d));
            if moving {
                out.push((id, parent));
            }
        }
    }
    out
}

/// The `home` keyframe with the heel springs at 0: the pose at which the generator lumps.
fn home_sim(model: &MjModel, layout: &Layout) -> Sim {
    let mut sim = Sim::new(model.clone());
    let mut qpos = layout.home.clone();
    for &a in &layout.heel_qadr {
        qpos[a] = 0.0;
    }
    sim.set_state(&qpos, &vec![0.0; layout.nv]);
    sim.positions();
    sim
}

/// Inertial (mass, com, inertia about the com) of full-model body `b` expressed in the frame of
/// body `parent`, at the pose of `sim`.
fn inertial_in(sim: &Sim, b: usize, parent: usize) -> (f64, Vector3<f64>, Matrix3<f64>) {
    let rp = sim.xmat(parent);
    let xp = Vector3::from(sim.data.xpos()[parent]);
    let rb = sim.xmat(b);
    let xb = Vector3::from(sim.data.xpos()[b]);
    let (mass, com, inertia) = body_inertial(sim.model(), b);
    let r = rp.transpose() * rb;
    let c = rp.transpose() * (xb + rb * com - xp);
    (mass, c, r * inertia * r.transpose())
}

/// Sum of inertials (mass, com, inertia about the com) given in one frame.
fn lump(parts: &[(f64, Vector3<f64>, Matrix3<f64>)]) -> (f64, Vector3<f64>, Matrix3<f64>) {
    let mass: f64 = parts.iter().map(|p| p.0).sum();
    let com = parts.iter().map(|p| p.0 * p.1).sum::<Vector3<f64>>() / mass;
    let mut inertia = Matrix3::zeros();
    for (m, c, i) in parts {
        let d = c - com;
        inertia += i + *m * (Matrix3::identity() * d.dot(&d) - d * d.transpose());
    }
    (mass, com, inertia)
}

fn zero_all_masses(m: &mut MjModel) {
    let nbody = m.ffi().nbody as usize;
    for b in 1..nbody {
        m.body_mass_mut()[b] = 0.0;
        m.body_inertia_mut()[b] = [0.0; 3];
    }
}

fn zero_all_passive(m: &mut MjModel) {
    m.dof_damping_mut().fill(0.0);
    m.dof_armature_mut().fill(0.0);
    m.jnt_stiffness_mut().fill(0.0);
}

/// Check A's model: the reduced inertials in their MuJoCo bodies, every other body massless,
/// the dampings the reduced model drops (achilles rod, foot crank) zeroed and each kept joint's
/// damping the reduced model's own (the foot's includes the crank's, reflected by the importer).
fn reduced_inertial_model(base: &MjModel, layout: &Layout) -> MjModel {
    let mut m = base.clone();
    zero_all_masses(&mut m);
    for b in BODIES.iter() {
        let id = body_id(&m, b.name);
        set_body_inertial(
            &mut m,
            id,
            b.mass,
            &Vector3::from(b.com),
            &inertia_matrix(&b.inertia),
        );
    }
    for (body, _) in moving_merged(base, layout) {
        let adr = m.body_dofadr()[body] as usize;
        for d in adr..adr + m.body_dofnum()[body] as usize {
            m.dof_damping_mut()[d] = 0.0;
        }
    }
    for (j, joint) in JOINTS.iter().enumerate() {
        m.dof_damping_mut()[layout.red_dof[6 + j]] = joint.damping;
    }
    refresh_subtree_mass(&mut m);
    m
}

/// Damping the reduced model has beyond the MJCF joint's own, as a force at velocity `v`
/// (reduced coordinates): the lumped foot cranks' damping reflected onto the foot joints.
fn reflected_damping_force(base: &MjModel, layout: &Layout, v: &[f64; NV]) -> DVector<f64> {
    let mut f = DVector::zeros(NV);
    for (j, joint) in JOINTS.iter().enumerate() {
        f[6 + j] = (joint.damping - base.dof_damping()[layout.red_dof[6 + j]]) * v[6 + j];
    }
    f
}

/// Only the moving merged bodies, on their own joints, with only their own dampings: what the
/// full model has that the reduced one replaces.
fn moving_parts_model(base: &MjModel, layout: &Layout) -> MjModel {
    let mut m = base.clone();
    let moving = moving_merged(base, layout);
    zero_all_masses(&mut m);
    zero_all_passive(&mut m);
    for &(body, _) in &moving {
        m.body_mass_mut()[body] = base.body_mass()[body];
        m.body_inertia_mut()[body] = base.body_inertia()[body];
        let adr = m.body_dofadr()[body] as usize;
        for d in adr..adr + m.body_dofnum()[body] as usize {
            m.dof_damping_mut()[d] = base.dof_damping()[d];
        }
    }
    refresh_subtree_mass(&mut m);
    m
}

/// Rigid copies of the moving merged bodies, lumped (by this test, independently of the
/// generator) into their reduced parents at the `home` pose; nothing else has mass.
fn rigid_parts_model(base: &MjModel, layout: &Layout) -> MjModel {
    let home = home_sim(base, layout);
    let moving = moving_merged(base, layout);
    let mut m = base.clone();
    zero_all_masses(&mut m);
    zero_all_passive(&mut m);
    let mut parents: Vec<usize> = moving.iter().map(|p| p.1).collect();
    parents.dedup();
    for parent in parents {
        let parts: Vec<_> = moving
            .iter()
            .filter(|p| p.1 == parent)
            .map(|&(b, _)| inertial_in(&home, b, parent))
            .collect();
        let (mass, com, inertia) = lump(&parts);
        set_body_inertial(&mut m, parent, mass, &com, &inertia);
    }
    refresh_subtree_mass(&mut m);
    m
}

// ---------------------------------------------------------------------------------------------
// Shared comparisons

/// Max-norm of the difference of two slices.
fn diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn reduced_cols(m: &DMatrix<f64>, layout: &Layout) -> DMatrix<f64> {
    select_columns(m, &layout.red_dof)
}

fn non_reduced_max(m: &DMatrix<f64>, layout: &Layout) -> f64 {
    let others: Vec<usize> = (0..layout.nv)
        .filter(|d| !layout.red_dof.contains(d))
        .collect();
    max_abs(&select_columns(m, &others))
}

/// Kinematic quantities on chains without passive joints (contact points on the feet, the
/// pelvis): same chain in both models, so they must agree to rounding in check A and check B.
/// `sim` is at the mapped full state after `dynamics()` (mj_jacDot needs the velocities).
///
/// Tolerances: both sides evaluate the same rigid transforms from the same MJCF numbers in
/// double precision, chains of about ten frames with O(1) entries: rounding is ~1e-15. 1e-11
/// (m, m/s per unit rate, m/s^2) leaves four decades of margin and is still eight decades below
/// a wrong constant in the model (the MJCF carries 5-6 digits: a slip is >= 1e-6).
fn check_kinematics(
    rep: &mut Report,
    k: usize,
    sim: &Sim,
    layout: &Layout,
    t: &Tick,
    qvel: &DVector<f64>,
) {
    const TOL: f64 = 1e-11;
    let m = sim.model();
    for (c, point) in CONTACT_POINTS.iter().enumerate() {
        let body = body_id(m, point.body);
        let p = sim.world_point(body, &point.pos);
        rep.record(
            "contact_pos |gen - mj|",
            diff(&t.contact_pos[3 * c..3 * c + 3], p.as_slice()),
            k,
            TOL,
            "m",
        );
        let (jp, _) = sim.jac(body, &p);
        let gen_j = mat(3, NV, &t.contact_jac[3 * c * NV..3 * (c + 1) * NV]);
        rep.record(
            "contact_jac |gen - mj[:, reduced dofs]|",
            max_abs(&(gen_j - reduced_cols(&jp, layout))),
            k,
            TOL,
            "m",
        );
        // The passive joints are not ancestors of the feet: MuJoCo's columns there are exactly 0.
        rep.record(
            "contact_jac mj[:, passive dofs] (exactly 0)",
            non_reduced_max(&jp, layout),
            k,
            0.0,
            "m",
        );
        let (jd, _) = sim.jac_dot(body, &p);
        let mj_jdv = jd * qvel;
        rep.record(
            "contact_jdotv |gen - mj_jacDot qvel|",
            diff(&t.contact_jdotv[3 * c..3 * c + 3], mj_jdv.as_slice()),
            k,
            TOL * 10.0, // quadratic in the velocities (|v| up to ~3): one more decade of scale
            "m/s^2",
        );
    }
    let pelvis = layout.pelvis;
    rep.record(
        "pelvis_pos |gen - mj xpos|",
        diff(&t.pelvis_pos, &sim.data.xpos()[pelvis]),
        k,
        TOL,
        "m",
    );
    rep.record(
        "pelvis_rot |gen - mj xmat|",
        diff(&t.pelvis_rot, &sim.data.xmat()[pelvis]),
        k,
        TOL,
        "1",
    );
    let x = Vector3::from(sim.data.xpos()[pelvis]);
    let (jp, jr) = sim.jac(pelvis, &x);
    let gen_j = mat(6, NV, &t.pelvis_jac);
    let mut mj_j = DMatrix::zeros(6, NV);
    mj_j.rows_mut(0, 3).copy_from(&reduced_cols(&jp, layout));
    mj_j.rows_mut(3, 3).copy_from(&reduced_cols(&jr, layout));
    rep.record(
        "pelvis_jac |gen - mj_jacBody|",
        max_abs(&(gen_j - mj_j)),
        k,
        TOL,
        "m, 1",
    );
}

/// Residual of the full model's equalities at the mapped state: positions, velocities
/// (`J_c T v`, the generated loop_jac against MuJoCo's achilles geometry), and accelerations for
/// a reduced acceleration the generated loop admits (`J_c (T vdot + Tdot v) + Jdot_c qvel`, the
/// generated loop_jdotv against MuJoCo's).
///
/// Tolerances: the closure solve stops at 1e-14 m (the issue asks < 1e-10 m); the velocity and
/// acceleration residuals are rounding (~1e-15 per unit rate) unless the generated loop differs
/// from MuJoCo's equality, where a 1e-6 slip in an anchor gives ~1e-6: 1e-11 m/s and 1e-10 m/s^2
/// (accelerations are quadratic in |v| ~ 3).
fn check_closure(
    rep: &mut Report,
    k: usize,
    sim: &mut Sim,
    layout: &Layout,
    s: &RedState,
) -> cassie_full::FullState {
    let fs = map_state(sim, layout, &s.q, &s.v);
    rep.record(
        "closure residual max|p1 - p2| (4 connects)",
        fs.closure_residual,
        k,
        1e-10,
        "m",
    );
    let t = tick(s);
    let v = DVector::from_column_slice(&s.v);
    rep.record(
        "J_c T v (velocity closure)",
        (&fs.jc * &fs.t * &v).amax(),
        k,
        1e-11,
        "m/s",
    );
    let vdot = admissible_accel(&mat(2, NV, &t.loop_jac), &t.loop_jdotv);
    let acc = &fs.t * vdot + &fs.tdot_v;
    rep.record(
        "J_c a + Jdot_c qvel (acceleration closure)",
        (&fs.jc * acc + &fs.jdot_qvel).amax(),
        k,
        1e-10,
        "m/s^2",
    );
    fs
}

fn sym_rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    max_abs(&(a - b)) / max_abs(b)
}

// ---------------------------------------------------------------------------------------------
// Tests

#[test]
fn reduced_inertials_are_the_lumped_full_model_bodies() {
    let model = load_scene();
    let layout = Layout::new(&model, &JOINT_NAMES);
    let home = home_sim(&model, &layout);
    let nbody = model.ffi().nbody as usize;
    // Every full-model body (but the world) is a reduced body or merged into exactly one.
    let mut owner = vec![None; nbody];
    for (i, b) in BODIES.iter().enumerate() {
        for name in std::iter::once(b.name).chain(merged_names(b)) {
            let id = body_id(&model, name);
            assert!(owner[id].is_none(), "{name} appears twice in BODIES/merged");
            owner[id] = Some(i);
        }
    }
    for (b, o) in owner.iter().enumerate().skip(1) {
        assert!(
            o.is_some(),
            "full-model body {} is neither a reduced body nor merged",
            body_name(&model, b)
        );
    }
    let total: f64 = BODIES.iter().map(|b| b.mass).sum();
    // Masses are sums of MJCF values (4-5 digits): 1e-12 kg is rounding.
    assert!(
        (total - model.totalmass()).abs() < 1e-12,
        "reduced total mass {total} kg, full model {} kg",
        model.totalmass()
    );
    // Lump independently: each reduced body plus its merged bodies at the home pose (heel
    // springs at 0). Entries agree to rounding (1e-12 kg, m, kg m^2: the parallel-axis sums
    // involve ~0.5 m offsets and 0.1 kg masses, rounding ~1e-17).
    let mut worst = [0.0f64; 3];
    for b in BODIES.iter() {
        let id = body_id(&model, b.name);
        let parts: Vec<_> = std::iter::once(b.name)
            .chain(merged_names(b))
            .map(|n| inertial_in(&home, body_id(&model, n), id))
            .collect();
        let (mass, com, inertia) = lump(&parts);
        let e = [
            (mass - b.mass).abs(),
            (com - Vector3::from(b.com)).amax(),
            (inertia - inertia_matrix(&b.inertia)).amax(),
        ];
        println!(
            "{:<16} mass {:.6} kg: |dm| {:.1e} kg, |dc| {:.1e} m, |dI| {:.1e} kg m^2",
            b.name, b.mass, e[0], e[1], e[2]
        );
        assert!(
            e[0] < 1e-12 && e[1] < 1e-12 && e[2] < 1e-12,
            "{}: lumped inertial differs from this test's lumping: mass {} vs {mass}, com {:?} vs \
             {:?}, inertia {:?} vs {inertia:?}",
            b.name,
            b.mass,
            b.com,
            com.as_slice(),
            b.inertia
        );
        for (w, x) in worst.iter_mut().zip(e) {
            *w = w.max(x);
        }
    }
    println!(
        "worst: mass {:.1e}, com {:.1e}, inertia {:.1e}",
        worst[0], worst[1], worst[2]
    );
}

/// The generated loop constants are MuJoCo's achilles `connect` equalities seen from the
/// reduced bodies (heel spring at 0), and the contact points sit on the feet.
#[test]
fn loops_are_the_mujoco_achilles_equalities() {
    let model = load_scene();
    let layout = Layout::new(&model, &JOINT_NAMES);
    let home = home_sim(&model, &layout);
    for l in LOOPS.iter() {
        let side = l.name.split('-').next().unwrap_or("");
        let rod = body_id(&model, &format!("{side}-achilles-rod"));
        let heel = body_id(&model, &format!("{side}-heel-spring"));
        let c = layout
            .connects
            .iter()
            .find(|c| c.body1 == rod && c.body2 == heel)
            .unwrap_or_else(|| panic!("no rod-heel connect for {}", l.name));
        let a = body_id(&model, l.body_a);
        let b = body_id(&model, l.body_b);
        assert_eq!(
            model.body_parentid()[rod] as usize,
            a,
            "{}: body_a is the rod's parent",
            l.name
        );
        // The pivot: the rod body's origin in its parent (the ball joint sits there).
        let pivot = Vector3::from(model.body_pos()[rod]);
        // The rod end: MuJoCo's anchor on the heel spring, in the tarsus frame at heel = 0.
        let end_world = home.world_point(heel, &c.anchor2);
        let end = home.xmat(b).transpose() * (end_world - Vector3::from(home.data.xpos()[b]));
        let length = Vector3::from(c.anchor1).norm();
        let e = [
            (Vector3::from(l.pos_a) - pivot).amax(),
            (Vector3::from(l.pos_b) - end).amax(),
            (l.length - length).abs(),
        ];
        println!(
            "{}: |d pos_a| {:.1e} m, |d pos_b| {:.1e} m, |d length| {:.1e} m",
            l.name, e[0], e[1], e[2]
        );
        // Same numbers through at most a few frame changes: 1e-12 m is rounding.
        assert!(
            e.iter().all(|&x| x < 1e-12),
            "{}: generated loop differs from MuJoCo's equality: pos_a {:?} vs {:?}, pos_b {:?} vs \
             {:?}, length {} vs {length}",
            l.name,
            l.pos_a,
            pivot.as_slice(),
            l.pos_b,
            end.as_slice(),
            l.length
        );
    }
    for p in CONTACT_POINTS.iter() {
        assert!(
            p.body.ends_with("-foot"),
            "contact point {} is on {}",
            p.name,
            p.body
        );
    }
}

/// Check A: same mass distribution, so every quantity agrees to rounding.
#[test]
fn check_a_matches_mujoco_with_the_reduced_inertials() {
    let base = load_scene();
    let layout = Layout::new(&base, &JOINT_NAMES);
    // The premise of check A: no armature on the passive dofs (MuJoCo's M would carry it).
    for &d in layout.passive_dof.iter().chain(&layout.heel_dof) {
        assert_eq!(base.dof_armature()[d], 0.0, "armature on passive dof {d}");
    }
    let mut map_sim = Sim::new(base.clone());
    let mut sim = Sim::new(reduced_inertial_model(&base, &layout));
    let states = random_states(&layout, N_STATES, 0xA11CE);
    let mut rep = Report::default();
    for (k, s) in states.iter().enumerate() {
        let fs = check_closure(&mut rep, k, &mut map_sim, &layout, s);
        let t = tick(s);
        sim.set_state(&fs.qpos, &fs.qvel);
        let (m_full, h_full) = sim.dynamics();
        let qvel = DVector::from_column_slice(&fs.qvel);
        check_kinematics(&mut rep, k, &sim, &layout, &t, &qvel);

        // CoM: from xipos and body_mass; also MuJoCo's own subtree_com (subtree masses
        // refreshed after the edit). Same tolerance reasoning as the kinematics (1e-11 m).
        let (com, com_jac) = com_and_jac(&sim);
        rep.record(
            "com |gen - sum m x / sum m|",
            diff(&t.com, com.as_slice()),
            k,
            1e-11,
            "m",
        );
        rep.record(
            "com |gen - mj subtree_com[pelvis]|",
            diff(&t.com, &sim.data.subtree_com()[layout.pelvis]),
            k,
            1e-11,
            "m",
        );
        // With the passive bodies massless, com_jac_full T = com_jac_full[:, reduced] for every
        // v, so compare all columns, and also on null(loop_jac) as the issue words it.
        let n = null_basis(&mat(2, NV, &t.loop_jac));
        let gen_cj = mat(3, NV, &t.com_jac);
        rep.record(
            "com_jac |gen - mj T|",
            max_abs(&(&gen_cj - &com_jac * &fs.t)),
            k,
            1e-11,
            "m",
        );
        rep.record(
            "com_jac N |gen N - mj T N|",
            max_abs(&(&gen_cj * &n - &com_jac * &fs.t * &n)),
            k,
            1e-11,
            "m",
        );

        // M and h, relative to their largest entry (total mass 33 kg; |h| ~ m g = 327 N).
        // Rounding in both codes is ~1e-14 relative; 1e-9 is the target and six
        // decades below the smallest modelling effect (check B, ~1e-3).
        let gen_m = mat(NV, NV, &t.mass_matrix);
        let tmt = fs.t.transpose() * &m_full * &fs.t;
        rep.record(
            "M |gen - T'M T| / max|T'M T|  (all of R^20)",
            sym_rel(&gen_m, &tmt),
            k,
            1e-9,
            "1",
        );
        rep.record(
            "M |N'gen N - N'T'M T N| / max",
            sym_rel(&(n.transpose() * &gen_m * &n), &(n.transpose() * &tmt * &n)),
            k,
            1e-9,
            "1",
        );
        rep.record(
            "M asymmetry of gen",
            max_abs(&(&gen_m - gen_m.transpose())) / max_abs(&gen_m),
            k,
            1e-15,
            "1",
        );
        // Centroidal angular momentum (the runtime's ALIP velocity uses it) from the first six
        // rows of the generated M v, against MuJoCo's subtree angular momentum of the pelvis
        // (the whole robot about its CoM). Relative to |L| + 1 kg m^2/s; rounding only, as M.
        let l_gen = cassie_control::controller::centroidal_angular_momentum(&t, &s.v);
        sim.data.subtree_vel();
        let l_mj = sim.data.subtree_angmom()[layout.pelvis];
        rep.record(
            "L_com |gen - mj subtree_angmom[pelvis]| / (|L| + 1)",
            diff(&l_gen, &l_mj) / (l_mj.iter().map(|x| x * x).sum::<f64>().sqrt() + 1.0),
            k,
            1e-9,
            "1",
        );
        let gen_h = DVector::from_column_slice(&t.bias);
        let th = fs.t.transpose() * (&h_full + &m_full * &fs.tdot_v);
        let h_scale = th.amax();
        rep.record(
            "h |gen - T'(bias - passive + M Tdot v)| / max  (all rows)",
            (&gen_h - &th).amax() / h_scale,
            k,
            1e-9,
            "1",
        );
        rep.record(
            "h |N'gen - N'T'(...)| / max",
            (n.transpose() * (&gen_h - &th)).amax() / h_scale,
            k,
            1e-9,
            "1",
        );
    }
    rep.finish("check A (MuJoCo with the reduced inertials)", &states);
}

/// Check B: the unmodified full model.
#[test]
fn check_b_full_model_differs_only_by_the_lumped_bodies() {
    let base = load_scene();
    let layout = Layout::new(&base, &JOINT_NAMES);
    let moving = moving_merged(&base, &layout);
    let moving_names: Vec<String> = moving.iter().map(|&(b, _)| body_name(&base, b)).collect();
    println!("moving merged bodies: {moving_names:?}");
    assert_eq!(
        moving.len(),
        6,
        "achilles rod, foot crank, plantar rod per leg"
    );
    let total_mass = base.totalmass();
    let home = home_sim(&base, &layout);
    // Each moving merged body's com in its reduced parent's frame at home.
    let rigid_com: Vec<Vector3<f64>> = moving
        .iter()
        .map(|&(b, p)| inertial_in(&home, b, p).1)
        .collect();
    let mut sim_b = Sim::new(base.clone());
    let mut sim_act = Sim::new(moving_parts_model(&base, &layout));
    let mut sim_rig = Sim::new(rigid_parts_model(&base, &layout));
    let states = random_states(&layout, N_STATES, 0xB0B);
    let mut rep = Report::default();
    let mut raw_rel_m = 0.0f64;
    let mut raw_rel_h = 0.0f64;
    for (k, s) in states.iter().enumerate() {
        let fs = check_closure(&mut rep, k, &mut sim_b, &layout, s);
        let t = tick(s);
        let qvel = DVector::from_column_slice(&fs.qvel);
        sim_b.set_state(&fs.qpos, &fs.qvel);
        let (m_b, h_b) = sim_b.dynamics();
        check_kinematics(&mut rep, k, &sim_b, &layout, &t, &qvel);
        sim_act.set_state(&fs.qpos, &fs.qvel);
        let (m_act, h_act) = sim_act.dynamics();
        sim_rig.set_state(&fs.qpos, &fs.qvel);
        let (m_rig, h_rig) = sim_rig.dynamics();

        let loop_jac = mat(2, NV, &t.loop_jac);
        let n = null_basis(&loop_jac);
        let tt = &fs.t;

        // CoM. Identity: gen = full + sum_i m_i (x_rigid_i - x_i) / M over the moving merged
        // bodies, x_rigid_i their com rigidly carried by the parent from home (checked to
        // rounding, 1e-11 m as for the kinematics). Raw difference: bounded per state by
        // sum_i m_i |x_rigid_i - x_i| / M (triangle inequality), and a priori: the rod (0.157 kg,
        // com 0.25 m from its pivot) turns against the hip-pitch by at most ~0.3 rad in the
        // sampling band (knee +-0.3, tarsus solved), <= 7.5 cm; crank and plantar rod (0.245 kg)
        // follow the foot (+-0.4 rad) on a 5.5 cm crank, <= 3 cm. Both legs:
        // (2 * 0.157 * 0.075 + 2 * 0.245 * 0.03) / 33.3 kg = 1.1e-3 m; asserted < 2e-3 m.
        let (com_b, cj_b) = com_and_jac(&sim_b);
        let mut shift = Vector3::zeros();
        let mut bound = 0.0;
        let mut cj_shift = DMatrix::zeros(3, NV);
        let mut cj_bound = 0.0;
        for (&(b, p), rc) in moving.iter().zip(&rigid_com) {
            let mass = base.body_mass()[b];
            let x_rig = sim_b.world_point(p, &[rc.x, rc.y, rc.z]);
            let x_act = Vector3::from(sim_b.data.xipos()[b]);
            shift += mass * (x_rig - x_act) / total_mass;
            bound += mass * (x_rig - x_act).norm() / total_mass;
            let dj = (reduced_cols(&sim_b.jac(p, &x_rig).0, &layout) - sim_b.jac(b, &x_act).0 * tt)
                * (mass / total_mass);
            cj_bound += max_abs(&(&dj * &n));
            cj_shift += dj;
        }
        let raw = diff(&t.com, com_b.as_slice());
        rep.record("com raw |gen - full|", raw, k, 2e-3, "m");
        rep.record(
            "com raw / bound sum m_i|x_rig_i - x_i|/M",
            raw / bound,
            k,
            1.0 + 1e-6,
            "1",
        );
        rep.record(
            "com identity |gen - (full + shift)|",
            diff(&t.com, (com_b + shift).as_slice()),
            k,
            1e-11,
            "m",
        );
        // com_jac on null(loop_jac) (orthonormal N, so per unit rate): the same bodies' velocity
        // errors, r * (rate difference) with r <= 0.25 m and rate differences of order the joint
        // rates: (2 * 0.157 * 0.25 + 2 * 0.245 * 0.2) / 33.3 = 5e-3 m per unit rate; a column of
        // N mixes a few joints of a leg: asserted < 1e-2 m.
        let gen_cj = mat(3, NV, &t.com_jac);
        let raw_cj = max_abs(&(&gen_cj * &n - &cj_b * tt * &n));
        rep.record("com_jac N raw |gen N - full T N|", raw_cj, k, 1e-2, "m");
        rep.record(
            "com_jac N raw / bound",
            raw_cj / cj_bound,
            k,
            1.0 + 1e-6,
            "1",
        );
        rep.record(
            "com_jac identity |gen - (full T + shift)|",
            max_abs(&(&gen_cj - (&cj_b * tt + cj_shift))),
            k,
            1e-11,
            "m",
        );

        // M. Identity (kinetic energy is additive over bodies): T'M_full T = M_gen - M_rigid +
        // T'M_moving T for every v (checked to the 1e-9 relative of check A). Raw difference on
        // null(loop_jac): both swapped parts are positive semi-definite, so
        // ||N'(M_gen - T'M_full T)N||_2 <= max of their norms (asserted per state). A priori:
        // the largest effect is on the base rotation, where 0.4 kg per leg sits ~0.8 m from the
        // pelvis and is displaced by <= 7.5 cm: 2 * 0.4 * 2 * 0.8 * 0.075 = 0.1 kg m^2; asserted
        // < 0.2. Relative to ||N'T'M T N||_2 >= 33.3 kg (the base translations lie in the null
        // space, the loops do not involve the base): < 0.2 / 33.3 = 6e-3.
        let gen_m = mat(NV, NV, &t.mass_matrix);
        let mb = tt.transpose() * &m_b * tt;
        let ma = tt.transpose() * &m_act * tt;
        let mr = tt.transpose() * &m_rig * tt;
        rep.record(
            "M identity |gen - (T'M T - T'M_moving T + M_rigid)| / max",
            sym_rel(&gen_m, &(&mb - &ma + &mr)),
            k,
            1e-9,
            "1",
        );
        let nt = n.transpose();
        let raw_m = spectral_norm_sym(&(&nt * (&gen_m - &mb) * &n));
        let bound_m =
            spectral_norm_sym(&(&nt * &ma * &n)).max(spectral_norm_sym(&(&nt * &mr * &n)));
        let rel_m = raw_m / spectral_norm_sym(&(&nt * &mb * &n));
        raw_rel_m = raw_rel_m.max(rel_m);
        rep.record(
            "M raw ||N'(gen - T'M T)N||_2",
            raw_m,
            k,
            0.2,
            "kg, kg m, kg m^2",
        );
        rep.record(
            "M raw / bound max(||moving||, ||rigid||)",
            raw_m / bound_m,
            k,
            1.0 + 1e-6,
            "1",
        );
        rep.record(
            "M raw relative ||.||_2 / ||N'T'M T N||_2",
            rel_m,
            k,
            6e-3,
            "1",
        );

        // h at an admissible acceleration (loop_jac vdot + loop_jdotv = 0): the equations of
        // motion projected on null(loop_jac) are N'(M vdot + h) = N'tau in both models. The
        // identity (same additivity, plus the dropped rod/crank dampings, which the moving-parts
        // model carries) is checked to 1e-9 relative; the raw difference, in 2-norm, is bounded
        // per state by the swapped parts' norms (triangle inequality). A priori: the foot-crank
        // damping, 1 N m s/rad times the crank rate, is carried by the reduced foot joint at
        // ratio^2 (the plantar linkage is nearly a parallelogram, ratio 1.005), so what remains
        // is its variation with the pose, far below the 2 N m per leg of dropping it; the rod's
        // damping (achilles) is still dropped, <= 1 N m per leg; the moving parts'
        // Coriolis terms m r w^2 <= 0.4 kg * 0.25 m * (4 rad/s)^2 = 1.6 N per leg; gravity on the
        // displaced com, 33.3 kg * 9.81 * 1.1e-3 m = 0.4 N m: ~8 N in all; asserted < 15 N.
        // Relative to ||N'(M vdot + h)||_2 >= the vertical base force ~ M g = 327 N: < 5e-2.
        let vp = admissible_accel(&loop_jac, &t.loop_jdotv);
        let gen_h = DVector::from_column_slice(&t.bias);
        let hb = tt.transpose() * (&h_b + &m_b * &fs.tdot_v);
        let ha = tt.transpose() * (&h_act + &m_act * &fs.tdot_v);
        let hr = tt.transpose() * (&h_rig + &m_rig * &fs.tdot_v);
        let scale = hb.amax();
        // The reflected crank damping replaces (approximately) the moving crank's own damping,
        // which `ha` carries: the identity adds it explicitly.
        let hd = reflected_damping_force(&base, &layout, &s.v);
        rep.record(
            "h identity |gen - (T'(h + M Tdot v) - moving + rigid + reflected)| / max",
            (&gen_h - (&hb - &ha + &hr + &hd)).amax() / scale,
            k,
            1e-9,
            "1",
        );
        let raw_h = (&nt * ((&gen_m * &vp + &gen_h) - (&mb * &vp + &hb))).norm();
        let bound_h = (&nt * (&ma * &vp + &ha)).norm()
            + (&nt * (&mr * &vp + &hr)).norm()
            + (&nt * &hd).norm();
        let rel_h = raw_h / (&nt * (&mb * &vp + &hb)).norm();
        // For the report: the dropped dampings' share.
        let damping =
            &nt * (tt.transpose() * DVector::from_column_slice(sim_act.data.qfrc_passive()));
        rep.record(
            "h share of dropped damping ||N'T' qfrc_passive(rod, crank)||_2",
            damping.norm(),
            k,
            f64::INFINITY,
            "N, N m",
        );
        raw_rel_h = raw_rel_h.max(rel_h);
        rep.record(
            "h raw ||N'(M vdot + h)||_2 difference",
            raw_h,
            k,
            15.0,
            "N, N m",
        );
        rep.record(
            "h raw / bound |moving| + |rigid|",
            raw_h / bound_h,
            k,
            1.0 + 1e-6,
            "1",
        );
        rep.record("h raw relative / ||N'(M vdot + h)||_2", rel_h, k, 5e-2, "1");
    }
    println!(
        "check B: worst relative M error {raw_rel_m:.3e}, worst relative h error {raw_rel_h:.3e}"
    );
    rep.finish("check B (unmodified full model)", &states);
}

/// Integrates the reduced configuration along constant `v` for time `dt`: position along the
/// world linear velocity, orientation by the body-frame angular velocity (exact exponential),
/// joints linearly. MuJoCo's convention, so `d/dt (J v)` along it is what J-dot-v means.
fn integrate(q: &[f64; NQ], v: &[f64; NV], dt: f64) -> [f64; NQ] {
    let mut out = *q;
    for i in 0..3 {
        out[i] += dt * v[i];
    }
    let w = Vector3::new(v[3], v[4], v[5]) * dt;
    let angle = w.norm();
    let (s, c) = (0.5 * angle).sin_cos();
    let axis = if angle > 0.0 {
        w / angle
    } else {
        Vector3::zeros()
    };
    let dq = [c, s * axis.x, s * axis.y, s * axis.z];
    let p = [q[3], q[4], q[5], q[6]];
    // out = p * dq (body-frame increment)
    out[3] = p[0] * dq[0] - p[1] * dq[1] - p[2] * dq[2] - p[3] * dq[3];
    out[4] = p[0] * dq[1] + p[1] * dq[0] + p[2] * dq[3] - p[3] * dq[2];
    out[5] = p[0] * dq[2] - p[1] * dq[3] + p[2] * dq[0] + p[3] * dq[1];
    out[6] = p[0] * dq[3] + p[1] * dq[2] - p[2] * dq[1] + p[3] * dq[0];
    for i in 7..NQ {
        out[i] += dt * v[i - 1];
    }
    out
}

fn mat_vec(rows: usize, jac: &[f64], v: &[f64; NV]) -> Vec<f64> {
    (0..rows)
        .map(|i| (0..NV).map(|c| jac[i * NV + c] * v[c]).sum())
        .collect()
}

/// Finite differences on the generated code only: every J-dot-v against d/dt (J v) along the
/// motion, and every Jacobian against d/dt of its position.
///
/// Central differences with eps = 1e-5 s: truncation eps^2/6 |d^3 f/dt^3| with |v| <= ~3 per
/// coordinate, chains of ~0.5 m and up to ~8 rad/s of relative rotation gives <~ 1e-8; rounding
/// 1e-16 |f| / eps ~ 1e-10. Tolerance 1e-6 (m/s^2, m/s) keeps a factor 100 and is far below a
/// missing or wrong term (the J-dot-v are O(1-50) m/s^2 here).
#[test]
fn jdotv_and_jacobians_match_finite_differences() {
    let model = load_scene();
    let layout = Layout::new(&model, &JOINT_NAMES);
    let states = random_states(&layout, N_STATES, 0xFD);
    const EPS: f64 = 1e-5;
    const TOL: f64 = 1e-6;
    let mut rep = Report::default();
    let mut scale = [0.0f64; 2];
    for (k, s) in states.iter().enumerate() {
        let t0 = tick(s);
        let tp = tick(&RedState {
            q: integrate(&s.q, &s.v, EPS),
            v: s.v,
        });
        let tm = tick(&RedState {
            q: integrate(&s.q, &s.v, -EPS),
            v: s.v,
        });
        let fd = |a: &[f64], b: &[f64]| -> Vec<f64> {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y) / (2.0 * EPS))
                .collect()
        };
        // J-dot-v
        let jv_p = mat_vec(12, &tp.contact_jac, &s.v);
        let jv_m = mat_vec(12, &tm.contact_jac, &s.v);
        rep.record(
            "contact_jdotv vs (J(q+)v - J(q-)v)/2eps",
            diff(&t0.contact_jdotv, &fd(&jv_p, &jv_m)),
            k,
            TOL,
            "m/s^2",
        );
        let lv_p = mat_vec(2, &tp.loop_jac, &s.v);
        let lv_m = mat_vec(2, &tm.loop_jac, &s.v);
        rep.record(
            "loop_jdotv vs (L(q+)v - L(q-)v)/2eps",
            diff(&t0.loop_jdotv, &fd(&lv_p, &lv_m)),
            k,
            TOL,
            "m/s^2",
        );
        scale[0] = scale[0].max(t0.contact_jdotv.iter().fold(0.0, |a, x| a.max(x.abs())));
        scale[1] = scale[1].max(t0.loop_jdotv.iter().fold(0.0, |a, x| a.max(x.abs())));
        // Jacobians against positions
        rep.record(
            "contact_jac v vs d/dt contact_pos",
            diff(
                &mat_vec(12, &t0.contact_jac, &s.v),
                &fd(&tp.contact_pos, &tm.contact_pos),
            ),
            k,
            TOL,
            "m/s",
        );
        rep.record(
            "loop_jac v vs d/dt loop_residual",
            diff(
                &mat_vec(2, &t0.loop_jac, &s.v),
                &fd(&tp.loop_residual, &tm.loop_residual),
            ),
            k,
            TOL,
            "m/s",
        );
        rep.record(
            "com_jac v vs d/dt com",
            diff(&mat_vec(3, &t0.com_jac, &s.v), &fd(&tp.com, &tm.com)),
            k,
            TOL,
            "m/s",
        );
        let pj = mat_vec(6, &t0.pelvis_jac, &s.v);
        rep.record(
            "pelvis_jac[0..3] v vs d/dt pelvis_pos",
            diff(&pj[0..3], &fd(&tp.pelvis_pos, &tm.pelvis_pos)),
            k,
            TOL,
            "m/s",
        );
        // World angular velocity from the rotation: skew part of Rdot R'.
        let rp = Matrix3::from_row_slice(&tp.pelvis_rot);
        let rm = Matrix3::from_row_slice(&tm.pelvis_rot);
        let r0 = Matrix3::from_row_slice(&t0.pelvis_rot);
        let w = (rp - rm) / (2.0 * EPS) * r0.transpose();
        let omega = [
            0.5 * (w[(2, 1)] - w[(1, 2)]),
            0.5 * (w[(0, 2)] - w[(2, 0)]),
            0.5 * (w[(1, 0)] - w[(0, 1)]),
        ];
        rep.record(
            "pelvis_jac[3..6] v vs vee(Rdot R')",
            diff(&pj[3..6], &omega),
            k,
            TOL,
            "rad/s",
        );
    }
    println!(
        "largest |contact_jdotv| {:.2} m/s^2, largest |loop_jdotv| {:.2} m/s^2 over the states",
        scale[0], scale[1]
    );
    // The check has teeth only if the terms are large against the tolerance.
    assert!(
        scale[0] > 1.0 && scale[1] > 0.1,
        "J-dot-v too small to test: {scale:?}"
    );
    rep.finish("finite differences (generated code only)", &states);
}
