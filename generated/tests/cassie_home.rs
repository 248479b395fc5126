//! The generated Cassie model at the MJCF `home` keyframe, against facts measured on the full
//! MuJoCo model (its README): pelvis z 1.006 m, whole-body CoM z 0.877 m, feet on the floor.

use cassie_generated::cassie::{self, NV, Tick};

#[test]
fn home_pose_matches_the_full_model_facts() {
    // The importer's copy of the keyframe (reduced coordinates of the MJCF's qpos).
    assert_eq!(cassie::KEYFRAME, "home");
    let mut t = Tick::new();
    t.evaluate(&cassie::KEYFRAME_Q, &[0.0; NV]);
    // CoM z is quoted to the millimetre; the lumped linkage (0.4 kg per leg, moved by less
    // than its own size) shifts the CoM by well under that.
    assert!((t.com[2] - 0.877).abs() < 1.5e-3, "com {:?}", t.com);
    // The keyframe satisfies the full model's connect equalities to MuJoCo's solver tolerance;
    // the reduced rod is the same geometry, so the residual is small.
    for r in t.loop_residual {
        assert!(r.abs() < 1e-3, "loop residual {r}");
    }
    // The contact points lie on the sole (1.94 cm from the foot capsule's axis, whose radius is
    // 2 cm) and the feet stand on z = 0 at home, so they sit at the floor to a few millimetres.
    for k in 0..cassie::CONTACT_POINTS.len() {
        let z = t.contact_pos[3 * k + 2];
        assert!(z.abs() < 5e-3, "{}: z {z}", cassie::CONTACT_POINTS[k].name);
    }
    // Mass matrix: symmetric and positive definite (Cholesky succeeds).
    let m = &t.mass_matrix;
    for i in 0..NV {
        for j in 0..NV {
            assert_eq!(m[i * NV + j], m[j * NV + i]);
        }
    }
    let mut l = [0.0; NV * NV];
    for j in 0..NV {
        let mut d = m[j * NV + j];
        for k in 0..j {
            d -= l[j * NV + k] * l[j * NV + k];
        }
        assert!(d > 0.0, "M not positive definite at column {j}");
        l[j * NV + j] = d.sqrt();
        for i in j + 1..NV {
            let mut s = m[i * NV + j];
            for k in 0..j {
                s -= l[i * NV + k] * l[j * NV + k];
            }
            l[i * NV + j] = s / l[j * NV + j];
        }
    }
    // Total mass is the (0,0) entry and the gravity force on the base is m g.
    assert!((m[0] - cassie::TOTAL_MASS).abs() < 1e-12);
    assert!(
        (t.bias[2] - cassie::TOTAL_MASS * 9.81).abs() < 1e-9,
        "bias z {}",
        t.bias[2]
    );
}
