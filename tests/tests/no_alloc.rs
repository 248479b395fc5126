//! The generated value kernels allocate nothing: `(mpc.update)(&input, &mut values)` for the
//! stand MPC and every step instance, and plan extraction into a preallocated plan, run with
//! zero heap allocations (counted by a wrapping global allocator, only on the measuring thread
//! and only inside the measuring window, so the test harness's own threads do not interfere).

use cassie_generated::mpc::{Input, Mpc, Plan, STAND};
use cassie_support::Halfspace;

#[path = "common/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations_in;

fn instances() -> Vec<&'static Mpc> {
    std::iter::once(STAND)
        .chain(cassie_generated::mpc::step::INSTANCES.iter().copied())
        .collect()
}

/// A non-trivial input (every parameter non-zero), deterministic.
fn input(mpc: &Mpc, salt: f64) -> Input {
    let mut i = mpc.default_input();
    i.x0 = [0.1 + salt, -0.2, 0.05, 0.3];
    i.foot = [0.02, -0.01 + salt];
    for (k, r) in i.com_ref.iter_mut().enumerate() {
        *r = [0.01 * k as f64, 0.1, -0.02 * k as f64 + salt, 0.0];
    }
    for (j, s) in i.step_ref.iter_mut().enumerate() {
        *s = [0.1 + salt, if j % 2 == 0 { -0.2 } else { 0.2 }];
    }
    for (m, obs) in i.obstacles.iter_mut().enumerate() {
        for (k, h) in obs.iter_mut().enumerate() {
            let th = 0.3 * (m * 17 + k) as f64 + salt;
            *h = Halfspace {
                normal: [th.cos(), th.sin()],
                offset: 0.1 * k as f64 - 0.5,
            };
        }
    }
    i.weights.target_position *= 1.0 + salt;
    i.weights.cop_slack *= 1.0 + salt;
    i.u_off = [0.03 + salt, 0.04];
    i.cross_min_width = 0.12 + salt;
    i
}

#[test]
fn the_counter_counts() {
    // Self-test of the instrument: an allocation inside the window is seen.
    let n = allocations_in(|| {
        let v: Vec<u64> = Vec::with_capacity(16);
        std::hint::black_box(&v);
    });
    assert!(
        n >= 1,
        "the counting allocator saw {n} allocations of a Vec"
    );
    assert_eq!(allocations_in(|| ()), 0);
}

#[test]
fn update_kernels_do_not_allocate() {
    let insts = instances();
    assert_eq!(insts.len(), 9);
    for mpc in insts {
        let (a, b) = (input(mpc, 0.0), input(mpc, 0.07));
        // Everything that may allocate happens before the window.
        let mut values = mpc.values(&a);
        let n = allocations_in(|| {
            (mpc.update)(&b, &mut values);
            (mpc.update)(&a, &mut values);
            (mpc.init)(&mut values);
            (mpc.update)(&b, &mut values);
        });
        assert_eq!(
            n, 0,
            "{}: update/init kernels made {n} heap allocations",
            mpc.structure.name
        );
        // And the kernels did their work (so the window measured the real thing).
        assert_eq!(values, mpc.values(&b));
    }
}

#[test]
fn plan_extraction_does_not_allocate() {
    for mpc in instances() {
        let i = input(mpc, 0.01);
        let x: Vec<f64> = (0..mpc.structure.n).map(|k| 0.001 * k as f64).collect();
        let mut plan = Plan::zeroed();
        let n = allocations_in(|| mpc.extract(&x, &i, &mut plan));
        assert_eq!(
            n, 0,
            "{}: extract made {n} heap allocations",
            mpc.structure.name
        );
        assert_eq!(plan.com[1][0], x[mpc.layout.px[1]]);
    }
}
