//! Side-by-side timing of one control tick's dynamics evaluation: the generated reduced model
//! (`cassie_generated::cassie::Tick::evaluate`: M, h, CoM and its Jacobian, pelvis pose and
//! Jacobian, 4 contact points with Jacobians and J-dot-v, 2 loop closures with Jacobians and
//! J-dot-v) against MuJoCo 3.17 computing the same quantities on the full model (nq 35, nv 32):
//!
//! - `mj_forward` + extraction: the full forward pass (it also runs collision, the constraint
//!   solver for the four equalities and the actuators, which a tick does not need), then
//!   `mj_fullM`, `mj_jac` + `mj_jacDot` at the 4 contact points and at both ends of the 2
//!   achilles rods, `mj_jacSubtreeCom` and `mj_jacBody` for the pelvis;
//! - minimal pipeline + extraction: `mj_kinematics`, `mj_comPos`, `mj_crb`, `mj_makeM`,
//!   `mj_comVel`, `mj_passive`, `mj_rne` (zero acceleration, the bias), then the same extraction.
//!
//! Every evaluation is timed on its own over loop-consistent random states (the same seeded
//! generator as the MuJoCo cross-checks), the three interleaved state by state, several passes;
//! MuJoCo writes into preallocated buffers. Median, p95 and max are printed with ratios against
//! the generated code, and the contact positions of both are compared so the rows are known to
//! compute the same thing.
//!
//! `cargo bench -p cassie-tests --bench dynamics` (release). Not a test: timings on shared
//! machines are noisy; the numbers go into notes, never into assertions.

#[path = "../tests/common/cassie_full.rs"]
mod cassie_full;
#[path = "../tests/common/cassie_states.rs"]
mod cassie_states;

use cassie_full::{FullState, Layout, Sim, body_id, load_scene, map_state};
use cassie_generated::cassie::{CONTACT_POINTS, JOINT_NAMES, LOOPS, NV, Tick};
use cassie_scenario::report::percentile_nearest_rank as percentile;
use mujoco_rs::mujoco_c::{
    mj_comPos, mj_comVel, mj_crb, mj_forward, mj_fullM, mj_jac, mj_jacBody, mj_jacDot,
    mj_jacSubtreeCom, mj_kinematics, mj_makeM, mj_passive, mj_rne, mjData, mjModel,
};
use std::hint::black_box;
use std::time::Instant;

const N_STATES: usize = 500;
const PASSES: usize = 10;

/// A point of a body where MuJoCo evaluates a Jacobian and its derivative.
struct Site {
    body: i32,
    local: [f64; 3],
}

/// MuJoCo's side of a tick: preallocated outputs, raw calls.
struct MjTick {
    nv: usize,
    mass: Vec<f64>,
    bias: Vec<f64>,
    com_jac: Vec<f64>,
    pelvis_jacp: Vec<f64>,
    pelvis_jacr: Vec<f64>,
    /// Per site: world position, jacp, jac-dot (translational), jac-dot * qvel.
    pos: Vec<[f64; 3]>,
    jacp: Vec<Vec<f64>>,
    jdot: Vec<Vec<f64>>,
    jdotv: Vec<[f64; 3]>,
    sites: Vec<Site>,
    pelvis: i32,
}

impl MjTick {
    fn new(m: &mujoco_rs::prelude::MjModel, layout: &Layout) -> Self {
        let nv = m.ffi().nv as usize;
        let mut sites: Vec<Site> = CONTACT_POINTS
            .iter()
            .map(|p| Site {
                body: body_id(m, p.body) as i32,
                local: p.pos,
            })
            .collect();
        // Both ends of each achilles rod (the loop closures): MuJoCo's connect anchors.
        for l in LOOPS.iter() {
            let side = l.name.split('-').next().unwrap_or("");
            let rod = body_id(m, &format!("{side}-achilles-rod"));
            let c = layout
                .connects
                .iter()
                .find(|c| c.body1 == rod)
                .expect("achilles connect");
            sites.push(Site {
                body: c.body1 as i32,
                local: c.anchor1,
            });
            sites.push(Site {
                body: c.body2 as i32,
                local: c.anchor2,
            });
        }
        let n = sites.len();
        MjTick {
            nv,
            mass: vec![0.0; nv * nv],
            bias: vec![0.0; nv],
            com_jac: vec![0.0; 3 * nv],
            pelvis_jacp: vec![0.0; 3 * nv],
            pelvis_jacr: vec![0.0; 3 * nv],
            pos: vec![[0.0; 3]; n],
            jacp: vec![vec![0.0; 3 * nv]; n],
            jdot: vec![vec![0.0; 3 * nv]; n],
            jdotv: vec![[0.0; 3]; n],
            sites,
            pelvis: layout.pelvis as i32,
        }
    }

    /// Everything after the pipeline stages: M dense, Jacobians, J-dot-v.
    ///
    /// # Safety
    /// `m`, `d` valid, the position and velocity stages run for the current state.
    unsafe fn extract(&mut self, m: *const mjModel, d: *mut mjData) {
        let nv = self.nv;
        unsafe {
            mj_fullM(m, d, self.mass.as_mut_ptr());
            mj_jacSubtreeCom(m, d, self.com_jac.as_mut_ptr(), self.pelvis);
            mj_jacBody(
                m,
                d,
                self.pelvis_jacp.as_mut_ptr(),
                self.pelvis_jacr.as_mut_ptr(),
                self.pelvis,
            );
            let xpos = (*d).xpos;
            let xmat = (*d).xmat;
            let qvel = std::slice::from_raw_parts((*d).qvel, nv);
            for (k, s) in self.sites.iter().enumerate() {
                let b = s.body as usize;
                let x = std::slice::from_raw_parts(xpos.add(3 * b), 3);
                let r = std::slice::from_raw_parts(xmat.add(9 * b), 9);
                let p = &mut self.pos[k];
                for i in 0..3 {
                    p[i] = x[i]
                        + r[3 * i] * s.local[0]
                        + r[3 * i + 1] * s.local[1]
                        + r[3 * i + 2] * s.local[2];
                }
                mj_jac(
                    m,
                    d,
                    self.jacp[k].as_mut_ptr(),
                    std::ptr::null_mut(),
                    p,
                    s.body,
                );
                mj_jacDot(
                    m,
                    d,
                    self.jdot[k].as_mut_ptr(),
                    std::ptr::null_mut(),
                    p,
                    s.body,
                );
                for i in 0..3 {
                    let row = &self.jdot[k][i * nv..(i + 1) * nv];
                    self.jdotv[k][i] = row.iter().zip(qvel).map(|(a, b)| a * b).sum();
                }
            }
        }
    }

    /// `mj_forward` + extraction.
    ///
    /// # Safety
    /// `m`, `d` valid, the state set.
    unsafe fn forward(&mut self, m: *const mjModel, d: *mut mjData) {
        unsafe {
            mj_forward(m, d);
            // mj_forward leaves qfrc_bias; copy it as the minimal pipeline returns it.
            let bias = std::slice::from_raw_parts((*d).qfrc_bias, self.nv);
            self.bias.copy_from_slice(bias);
            self.extract(m, d);
        }
    }

    /// The stages a tick needs + extraction.
    ///
    /// # Safety
    /// `m`, `d` valid, the state set.
    unsafe fn minimal(&mut self, m: *const mjModel, d: *mut mjData) {
        unsafe {
            mj_kinematics(m, d);
            mj_comPos(m, d);
            mj_crb(m, d);
            mj_makeM(m, d);
            mj_comVel(m, d);
            mj_passive(m, d);
            mj_rne(m, d, 0, self.bias.as_mut_ptr());
            self.extract(m, d);
        }
    }
}

struct Timing {
    name: &'static str,
    us: Vec<f64>,
}

fn main() {
    let model = load_scene();
    let layout = Layout::new(&model, &JOINT_NAMES);
    let states = cassie_states::random_states(&layout, N_STATES, 0xBE7C);
    let mut map_sim = Sim::new(model.clone());
    let full: Vec<FullState> = states
        .iter()
        .map(|s| map_state(&mut map_sim, &layout, &s.q, &s.v))
        .collect();
    let worst_closure = full.iter().map(|f| f.closure_residual).fold(0.0, f64::max);
    assert!(worst_closure < 1e-10, "closure residual {worst_closure}");

    let mut sim = Sim::new(model.clone());
    let mut mj = MjTick::new(&model, &layout);
    let mut tick = Tick::new();
    let mut timings = [
        Timing {
            name: "generated Tick::evaluate (nv 20)",
            us: vec![],
        },
        Timing {
            name: "mujoco minimal pipeline + extract",
            us: vec![],
        },
        Timing {
            name: "mujoco mj_forward + extract",
            us: vec![],
        },
    ];
    let mut max_pos_diff = 0.0f64;
    let mut max_jdotv_diff = 0.0f64;
    for _ in 0..PASSES {
        for (s, f) in states.iter().zip(&full) {
            let start = Instant::now();
            tick.evaluate(black_box(&s.q), black_box(&s.v));
            black_box(&tick);
            timings[0].us.push(start.elapsed().as_secs_f64() * 1e6);

            for (variant, timing) in timings[1..].iter_mut().enumerate() {
                sim.set_state(&f.qpos, &f.qvel);
                let m = sim.model().ffi() as *const mjModel;
                // SAFETY: the model and data are alive and belong together; the state is set.
                let d = unsafe { sim.data.ffi_mut() } as *mut mjData;
                let start = Instant::now();
                unsafe {
                    if variant == 0 {
                        mj.minimal(m, d);
                    } else {
                        mj.forward(m, d);
                    }
                }
                black_box(&mj.mass);
                timing.us.push(start.elapsed().as_secs_f64() * 1e6);
                for c in 0..CONTACT_POINTS.len() {
                    for i in 0..3 {
                        max_pos_diff =
                            max_pos_diff.max((mj.pos[c][i] - tick.contact_pos[3 * c + i]).abs());
                        max_jdotv_diff = max_jdotv_diff
                            .max((mj.jdotv[c][i] - tick.contact_jdotv[3 * c + i]).abs());
                    }
                }
            }
        }
    }
    println!(
        "one tick's dynamics, {} loop-consistent states x {PASSES} passes (closure residual <= {:.1e} m)",
        states.len(),
        worst_closure
    );
    println!(
        "  generated: M {NV}x{NV}, h, CoM + Jacobian, pelvis pose + Jacobian, 4 contacts (pos, J, Jdot v), 2 loops (residual, J, Jdot v)"
    );
    println!(
        "  mujoco (nv {}): same quantities on the full model, contact Jdot v from mj_jacDot, loops as the rod-end Jacobians",
        mj.nv
    );
    println!(
        "  agreement: max |contact_pos gen - mj| {max_pos_diff:.1e} m, max |contact_jdotv gen - mj| {max_jdotv_diff:.1e} m/s^2"
    );
    for t in timings.iter_mut() {
        t.us.sort_by(f64::total_cmp);
    }
    let reference = percentile(&timings[0].us, 50.0);
    println!(
        "\n  {:<36} {:>10} {:>10} {:>10} {:>8}",
        "evaluation", "median us", "p95 us", "max us", "ratio"
    );
    for t in &timings {
        let median = percentile(&t.us, 50.0);
        println!(
            "  {:<36} {:>10.2} {:>10.2} {:>10.2} {:>7.2}x",
            t.name,
            median,
            percentile(&t.us, 95.0),
            t.us.last().copied().unwrap_or(0.0),
            median / reference
        );
    }
    println!("  (ratio: median / the generated code's median)");
}
