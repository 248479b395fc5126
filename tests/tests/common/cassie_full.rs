//! The full MuJoCo Cassie model (`agility_cassie/scene.xml`, nq 35, nv 32) seen from the reduced
//! model's coordinates: which full `qpos`/`qvel` entries the reduced coordinates are, the passive
//! joints the four `connect` equalities determine (achilles-rod ball, foot-crank, plantar-rod per
//! leg), the closure solve that places them, the velocity map `T` (full `qvel = T v`) and the
//! passive accelerations at zero reduced acceleration (`Tdot v`).
//!
//! Shared by `tests/dynamics_mujoco.rs` and `benches/dynamics.rs` through `#[path]`; it knows
//! nothing of the generated code except the reduced joint names it is given.

#![allow(dead_code)]

use mujoco_rs::mujoco_c::{mj_jac, mj_jacDot, mjData, mjModel};
use mujoco_rs::prelude::*;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use std::path::{Path, PathBuf};

/// The Cassie model folder: `CASSIE_MODEL_DIR` if set, else `<root>/assets/agility_cassie`
/// (as in `mujoco_smoke.rs`).
pub fn model_dir() -> PathBuf {
    match std::env::var_os("CASSIE_MODEL_DIR") {
        Some(dir) => PathBuf::from(dir),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/agility_cassie"),
    }
}

/// Loads `scene.xml` (the robot plus a floor; the floor adds no body).
pub fn load_scene() -> MjModel {
    let scene = model_dir().join("scene.xml");
    assert!(
        scene.is_file(),
        "Cassie model not found at {} (set CASSIE_MODEL_DIR; the repository vendors it under assets/)",
        scene.display()
    );
    MjModel::from_xml(&scene).unwrap_or_else(|e| panic!("loading {}: {e:?}", scene.display()))
}

pub fn body_id(m: &MjModel, name: &str) -> usize {
    m.name_to_id(MjtObjBase::mjOBJ_BODY, name)
        .unwrap_or_else(|| panic!("no body {name} in the MuJoCo model"))
}

pub fn joint_id(m: &MjModel, name: &str) -> usize {
    m.name_to_id(MjtObjBase::mjOBJ_JOINT, name)
        .unwrap_or_else(|| panic!("no joint {name} in the MuJoCo model"))
}

pub fn body_name(m: &MjModel, id: usize) -> String {
    m.id_to_name(MjtObjBase::mjOBJ_BODY, id)
        .unwrap_or("?")
        .to_string()
}

/// One `connect` equality: the point `anchor1` of `body1` coincides with `anchor2` of `body2`
/// (both in body coordinates; MuJoCo's compiler computes `anchor2` at `qpos0`).
#[derive(Clone, Debug)]
pub struct Connect {
    pub body1: usize,
    pub body2: usize,
    pub anchor1: [f64; 3],
    pub anchor2: [f64; 3],
}

/// Index bookkeeping between the reduced coordinates and the full model.
#[derive(Clone, Debug)]
pub struct Layout {
    pub nq: usize,
    pub nv: usize,
    /// Full `qpos` address of each reduced `q` entry (7 free-joint entries, then the joints).
    pub red_qadr: Vec<usize>,
    /// Full dof of each reduced `v` entry.
    pub red_dof: Vec<usize>,
    /// Dofs placed by the closure solve: per leg achilles-rod (3), foot-crank, plantar-rod.
    pub passive_dof: Vec<usize>,
    /// `qpos` addresses of the heel springs (held at 0) and their dofs.
    pub heel_qadr: Vec<usize>,
    pub heel_dof: Vec<usize>,
    pub connects: Vec<Connect>,
    /// The `home` keyframe.
    pub home: Vec<f64>,
    pub pelvis: usize,
}

impl Layout {
    pub fn new(m: &MjModel, joint_names: &[&str]) -> Self {
        let nq = m.ffi().nq as usize;
        let nv = m.ffi().nv as usize;
        let qadr = |name: &str| m.jnt_qposadr()[joint_id(m, name)] as usize;
        let dof = |name: &str| m.jnt_dofadr()[joint_id(m, name)] as usize;
        let pelvis = body_id(m, "cassie-pelvis");
        let free = m.body_jntadr()[pelvis] as usize;
        assert_eq!(
            m.jnt_type()[free],
            MjtJoint::mjJNT_FREE,
            "pelvis joint is not free"
        );
        let q0 = m.jnt_qposadr()[free] as usize;
        let v0 = m.jnt_dofadr()[free] as usize;
        let mut red_qadr: Vec<usize> = (q0..q0 + 7).collect();
        let mut red_dof: Vec<usize> = (v0..v0 + 6).collect();
        for name in joint_names {
            let j = joint_id(m, name);
            assert_eq!(
                m.jnt_type()[j],
                MjtJoint::mjJNT_HINGE,
                "reduced joint {name} is not a hinge in MuJoCo"
            );
            red_qadr.push(qadr(name));
            red_dof.push(dof(name));
        }
        let mut passive_dof = vec![];
        let mut heel_qadr = vec![];
        let mut heel_dof = vec![];
        for side in ["left", "right"] {
            let rod = format!("{side}-achilles-rod");
            assert_eq!(m.jnt_type()[joint_id(m, &rod)], MjtJoint::mjJNT_BALL);
            passive_dof.extend(dof(&rod)..dof(&rod) + 3);
            passive_dof.push(dof(&format!("{side}-foot-crank")));
            passive_dof.push(dof(&format!("{side}-plantar-rod")));
            heel_qadr.push(qadr(&format!("{side}-heel-spring")));
            heel_dof.push(dof(&format!("{side}-heel-spring")));
        }
        let connects = (0..m.ffi().neq as usize)
            .map(|e| {
                assert_eq!(m.eq_type()[e], MjtEq::mjEQ_CONNECT, "equality {e} type");
                let data = m.eq_data()[e];
                Connect {
                    body1: m.eq_obj1id()[e] as usize,
                    body2: m.eq_obj2id()[e] as usize,
                    anchor1: [data[0], data[1], data[2]],
                    anchor2: [data[3], data[4], data[5]],
                }
            })
            .collect();
        let home_id = m
            .name_to_id(MjtObjBase::mjOBJ_KEY, "home")
            .expect("keyframe home");
        let home = m.key_qpos()[home_id * nq..(home_id + 1) * nq].to_vec();
        Layout {
            nq,
            nv,
            red_qadr,
            red_dof,
            passive_dof,
            heel_qadr,
            heel_dof,
            connects,
            home,
            pelvis,
        }
    }

    pub fn nv_reduced(&self) -> usize {
        self.red_dof.len()
    }
}

/// A model with its own data.
pub struct Sim {
    pub data: MjData<Box<MjModel>>,
}

impl Sim {
    pub fn new(model: MjModel) -> Self {
        Sim {
            data: MjData::new(Box::new(model)),
        }
    }

    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    pub fn nv(&self) -> usize {
        self.model().ffi().nv as usize
    }

    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
    }

    /// Positions, frames and com-based quantities (what `mj_jac` needs).
    pub fn positions(&mut self) {
        self.data.kinematics();
        self.data.com_pos();
    }

    /// The minimal pipeline for M and h at the current state: kinematics, com positions,
    /// composite inertias, M, com velocities, passive forces and RNE with zero acceleration.
    /// Returns the dense M (row-major, with armature) and h = qfrc_bias - qfrc_passive.
    pub fn dynamics(&mut self) -> (DMatrix<f64>, DVector<f64>) {
        let nv = self.nv();
        self.positions();
        self.data.crb_comp();
        self.data.make_m();
        self.data.com_vel();
        self.data.passive();
        let mut bias = vec![0.0; nv];
        self.data.rne_into(false, &mut bias);
        let mut full = vec![0.0; nv * nv];
        // SAFETY: `full` holds nv * nv entries, what mj_fullM writes; M is current (mj_makeM).
        unsafe {
            mujoco_rs::mujoco_c::mj_fullM(self.model().ffi(), self.data.ffi(), full.as_mut_ptr())
        };
        let h = DVector::from_iterator(
            nv,
            bias.iter()
                .zip(self.data.qfrc_passive())
                .map(|(b, p)| b - p),
        );
        (DMatrix::from_row_slice(nv, nv, &full), h)
    }

    /// World position of a point given in `body` coordinates (after `positions`).
    pub fn world_point(&self, body: usize, local: &[f64; 3]) -> Vector3<f64> {
        let r = self.xmat(body);
        Vector3::from(self.data.xpos()[body]) + r * Vector3::from(*local)
    }

    /// World rotation of a body frame.
    pub fn xmat(&self, body: usize) -> Matrix3<f64> {
        Matrix3::from_row_slice(&self.data.xmat()[body])
    }

    /// Translational and rotational Jacobians (3 x nv each) of the world point `p` moving with
    /// `body` (after `positions`).
    pub fn jac(&self, body: usize, p: &Vector3<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
        self.jac_with(mj_jac, body, p)
    }

    /// Time derivatives of those Jacobians along the current `qvel` (needs `mj_comVel`, e.g.
    /// through `dynamics`).
    pub fn jac_dot(&self, body: usize, p: &Vector3<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
        self.jac_with(mj_jacDot, body, p)
    }

    fn jac_with(
        &self,
        f: unsafe extern "C" fn(
            *const mjModel,
            *const mjData,
            *mut f64,
            *mut f64,
            *const [f64; 3],
            i32,
        ),
        body: usize,
        p: &Vector3<f64>,
    ) -> (DMatrix<f64>, DMatrix<f64>) {
        let nv = self.nv();
        let mut jp = vec![0.0; 3 * nv];
        let mut jr = vec![0.0; 3 * nv];
        let point = [p.x, p.y, p.z];
        // SAFETY: both buffers hold 3 * nv entries; body is a valid id (checked by the caller's
        // lookups), and the stages the function reads have run.
        unsafe {
            f(
                self.model().ffi(),
                self.data.ffi(),
                jp.as_mut_ptr(),
                jr.as_mut_ptr(),
                &point,
                body as i32,
            )
        };
        (
            DMatrix::from_row_slice(3, nv, &jp),
            DMatrix::from_row_slice(3, nv, &jr),
        )
    }

    /// Residuals p1 - p2 of all connect equalities (3 rows each, world frame) and their
    /// Jacobian (after `positions`).
    pub fn connect_residual(&self, layout: &Layout) -> (DVector<f64>, DMatrix<f64>) {
        let n = layout.connects.len();
        let nv = self.nv();
        let mut r = DVector::zeros(3 * n);
        let mut jac = DMatrix::zeros(3 * n, nv);
        for (k, c) in layout.connects.iter().enumerate() {
            let p1 = self.world_point(c.body1, &c.anchor1);
            let p2 = self.world_point(c.body2, &c.anchor2);
            r.rows_mut(3 * k, 3).copy_from(&(p1 - p2));
            let (j1, _) = self.jac(c.body1, &p1);
            let (j2, _) = self.jac(c.body2, &p2);
            jac.rows_mut(3 * k, 3).copy_from(&(j1 - j2));
        }
        (r, jac)
    }

    /// d/dt(J_c) qvel of the connect equalities (after `dynamics` at the current state).
    pub fn connect_jdot_qvel(&self, layout: &Layout) -> DVector<f64> {
        let n = layout.connects.len();
        let qvel = DVector::from_column_slice(self.data.qvel());
        let mut out = DVector::zeros(3 * n);
        for (k, c) in layout.connects.iter().enumerate() {
            let p1 = self.world_point(c.body1, &c.anchor1);
            let p2 = self.world_point(c.body2, &c.anchor2);
            let (d1, _) = self.jac_dot(c.body1, &p1);
            let (d2, _) = self.jac_dot(c.body2, &p2);
            out.rows_mut(3 * k, 3).copy_from(&((d1 - d2) * &qvel));
        }
        out
    }
}

/// Columns `cols` of `m`.
pub fn select_columns(m: &DMatrix<f64>, cols: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(m.nrows(), cols.len(), |i, j| m[(i, cols[j])])
}

/// Minimum-norm least-squares pseudo-inverse (n x m of an m x n matrix, n <= m) from the
/// symmetric eigen-decomposition of `J'J`; eigenvalues below `1e-9 * max` count as zero (the
/// rod's spin about its own axis gives exact zeros there; every other singular value of the
/// passive Jacobian is >= ~0.03 m, so its square is >= 1e-3 of the largest).
///
/// Not nalgebra's SVD: on the 12 x 10 passive Jacobian it reconstructs the matrix only to
/// ~2e-9 (measured), which left the parallelogram plantar loop violated at ~1e-9 m/s; the
/// eigen-decomposition route is exact to ~1e-16 here (cond(J) ~ 15, squared ~ 200).
pub fn pinv(m: &DMatrix<f64>) -> DMatrix<f64> {
    assert!(
        m.ncols() <= m.nrows(),
        "pinv: wide matrices not needed here"
    );
    let gram = m.transpose() * m;
    let eig = gram.symmetric_eigen();
    let lmax = eig.eigenvalues.amax();
    let n = m.ncols();
    let mut inv = DMatrix::zeros(n, n);
    for k in 0..n {
        let l = eig.eigenvalues[k];
        if l > 1e-9 * lmax {
            let v = eig.eigenvectors.column(k);
            inv += (v * v.transpose()) / l;
        }
    }
    inv * m.transpose()
}

/// A full MuJoCo state built from a reduced one.
#[derive(Clone, Debug)]
pub struct FullState {
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    /// Full `qvel = T v` (nv x nv_reduced).
    pub t: DMatrix<f64>,
    /// Full acceleration at zero reduced acceleration that keeps the equalities (passive dofs only).
    pub tdot_v: DVector<f64>,
    /// Max |p1 - p2| over the four connect equalities after the solve, metres.
    pub closure_residual: f64,
    /// Connect-equality Jacobian at the solution (12 x nv).
    pub jc: DMatrix<f64>,
    /// `Jdot_c qvel` of the connect equalities (from `mj_jacDot`).
    pub jdot_qvel: DVector<f64>,
    /// Newton iterations used.
    pub iterations: usize,
}

/// Places the passive joints so that every connect equality holds: Gauss-Newton with
/// minimum-norm steps over the passive dofs, from the `home` keyframe's passive values. Returns
/// the final max residual and the iteration count.
pub fn solve_closure(sim: &mut Sim, layout: &Layout, qpos: &mut [f64]) -> (f64, usize) {
    let nv = layout.nv;
    let mut iterations = 0;
    loop {
        sim.data.qpos_mut().copy_from_slice(qpos);
        sim.positions();
        let (r, jac) = sim.connect_residual(layout);
        let res = r.amax();
        // Quadratic convergence reaches rounding (~1e-16 m) in a handful of steps; stop there.
        if res < 1e-14 || iterations >= 40 {
            return (res, iterations);
        }
        let jp = select_columns(&jac, &layout.passive_dof);
        let step = -pinv(&jp) * r;
        let mut dq = vec![0.0; nv];
        for (k, &d) in layout.passive_dof.iter().enumerate() {
            dq[d] = step[k];
        }
        sim.model().integrate_pos(qpos, &dq, 1.0);
        iterations += 1;
    }
}

/// The full state for reduced `q` (free joint + joints, MuJoCo's convention) and `v`: reduced
/// coordinates copied, heel springs 0, passive joints from `solve_closure`, then
/// `qvel = T v` with the passive velocities the minimum-norm solution of `J_c qvel = 0`, and
/// `tdot_v` the minimum-norm passive accelerations with `J_c a + Jdot_c qvel = 0` at zero reduced
/// acceleration (`Jdot_c qvel` from `mj_jacDot`, exact, no differencing).
pub fn map_state(sim: &mut Sim, layout: &Layout, q: &[f64], v: &[f64]) -> FullState {
    let nvr = layout.nv_reduced();
    assert_eq!(q.len(), layout.red_qadr.len());
    assert_eq!(v.len(), nvr);
    let mut qpos = layout.home.clone();
    for (k, &a) in layout.red_qadr.iter().enumerate() {
        qpos[a] = q[k];
    }
    for &a in &layout.heel_qadr {
        qpos[a] = 0.0;
    }
    let (closure_residual, iterations) = solve_closure(sim, layout, &mut qpos);
    // Jacobians at the solved configuration (solve_closure left the data there).
    let (_, jc) = sim.connect_residual(layout);
    let jp = select_columns(&jc, &layout.passive_dof);
    let jp_pinv = pinv(&jp);
    let ja = select_columns(&jc, &layout.red_dof);
    let passive_part = -&jp_pinv * ja;
    let mut t = DMatrix::zeros(layout.nv, nvr);
    for (k, &d) in layout.red_dof.iter().enumerate() {
        t[(d, k)] = 1.0;
    }
    for (i, &d) in layout.passive_dof.iter().enumerate() {
        for k in 0..nvr {
            t[(d, k)] = passive_part[(i, k)];
        }
    }
    let qvel_vec = &t * DVector::from_column_slice(v);
    let qvel: Vec<f64> = qvel_vec.iter().copied().collect();
    sim.set_state(&qpos, &qvel);
    sim.dynamics();
    let jdot = sim.connect_jdot_qvel(layout);
    let acc = -&jp_pinv * &jdot;
    let mut tdot_v = DVector::zeros(layout.nv);
    for (i, &d) in layout.passive_dof.iter().enumerate() {
        tdot_v[d] = acc[i];
    }
    FullState {
        qpos,
        qvel,
        t,
        tdot_v,
        closure_residual,
        jc,
        jdot_qvel: jdot,
        iterations,
    }
}

/// Full inertia matrix about the com, body axes, from [ixx iyy izz ixy ixz iyz].
pub fn inertia_matrix(i: &[f64; 6]) -> Matrix3<f64> {
    Matrix3::new(i[0], i[3], i[4], i[3], i[1], i[5], i[4], i[5], i[2])
}

/// A body's inertial in MuJoCo's storage (principal axes) as (mass, com, full inertia about the
/// com in body axes).
pub fn body_inertial(m: &MjModel, b: usize) -> (f64, Vector3<f64>, Matrix3<f64>) {
    let mut r = [0.0; 9];
    // SAFETY: plain math on stack arrays.
    unsafe { mujoco_rs::mujoco_c::mju_quat2Mat(&mut r, &m.body_iquat()[b]) };
    let r = Matrix3::from_row_slice(&r);
    let d = Matrix3::from_diagonal(&Vector3::from(m.body_inertia()[b]));
    (
        m.body_mass()[b],
        Vector3::from(m.body_ipos()[b]),
        r * d * r.transpose(),
    )
}

/// Writes an inertial (mass, com, full inertia about the com in body axes) into a MuJoCo body:
/// principal axes by a symmetric eigen-decomposition, a proper rotation, `body_sameframe` cleared
/// so MuJoCo recomputes the inertia frame.
pub fn set_body_inertial(
    m: &mut MjModel,
    b: usize,
    mass: f64,
    com: &Vector3<f64>,
    inertia: &Matrix3<f64>,
) {
    let eig = inertia.symmetric_eigen();
    let mut r = eig.eigenvectors;
    if r.determinant() < 0.0 {
        r.column_mut(2).neg_mut();
    }
    let rm: [f64; 9] = [
        r[(0, 0)],
        r[(0, 1)],
        r[(0, 2)],
        r[(1, 0)],
        r[(1, 1)],
        r[(1, 2)],
        r[(2, 0)],
        r[(2, 1)],
        r[(2, 2)],
    ];
    let mut quat = [0.0; 4];
    // SAFETY: plain math on stack arrays.
    unsafe { mujoco_rs::mujoco_c::mju_mat2Quat(&mut quat, &rm) };
    m.body_mass_mut()[b] = mass;
    m.body_ipos_mut()[b] = [com.x, com.y, com.z];
    m.body_iquat_mut()[b] = quat;
    m.body_inertia_mut()[b] = [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]];
    m.body_sameframe_mut()[b] = MjtSameFrame::mjSAMEFRAME_NONE;
}

/// Recomputes `body_subtreemass` after masses changed (MuJoCo's `subtree_com` divides by it).
pub fn refresh_subtree_mass(m: &mut MjModel) {
    let nbody = m.ffi().nbody as usize;
    let parent: Vec<usize> = m.body_parentid().iter().map(|&p| p as usize).collect();
    let mut sub: Vec<f64> = m.body_mass().to_vec();
    for b in (1..nbody).rev() {
        let s = sub[b];
        sub[parent[b]] += s;
    }
    m.body_subtreemass_mut().copy_from_slice(&sub);
}

/// Whole-body CoM and its Jacobian (3 x nv) from `xipos`, `body_mass` and `mj_jac`, independent
/// of `body_subtreemass` (after `positions`).
pub fn com_and_jac(sim: &Sim) -> (Vector3<f64>, DMatrix<f64>) {
    let m = sim.model();
    let nbody = m.ffi().nbody as usize;
    let mut total = 0.0;
    let mut c = Vector3::zeros();
    let mut jac = DMatrix::zeros(3, sim.nv());
    for b in 1..nbody {
        let mass = m.body_mass()[b];
        if mass == 0.0 {
            continue;
        }
        let x = Vector3::from(sim.data.xipos()[b]);
        total += mass;
        c += mass * x;
        jac += mass * sim.jac(b, &x).0;
    }
    (c / total, jac / total)
}
