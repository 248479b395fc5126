//! Smoke tests for the external components provisioned by `cargo xtask setup`: MuJoCo 3.17
//! (through mujoco-rs) with the Cassie model, and the CasADi venv. They fail, never skip, when
//! a component is missing: without MuJoCo this file does not even link.

use std::path::{Path, PathBuf};
use std::process::Command;

use mujoco_rs::prelude::*;

/// The workspace root (this crate lives one level below it).
fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ lives one level below the workspace root")
        .to_path_buf()
}

/// The Cassie model folder: `CASSIE_MODEL_DIR` if set, else `<root>/assets/agility_cassie`.
fn model_dir() -> PathBuf {
    match std::env::var_os("CASSIE_MODEL_DIR") {
        Some(dir) => PathBuf::from(dir),
        None => workspace_root().join("assets/agility_cassie"),
    }
}

/// Loads `scene.xml`, panicking with a message that says where it looked.
fn load_scene() -> MjModel {
    let scene = model_dir().join("scene.xml");
    assert!(
        scene.is_file(),
        "Cassie model not found at {} (set CASSIE_MODEL_DIR; the repository vendors it under assets/)",
        scene.display()
    );
    MjModel::from_xml(&scene).unwrap_or_else(|e| panic!("loading {}: {e:?}", scene.display()))
}

#[test]
fn cassie_model_loads_with_expected_dimensions_and_falls_without_control() {
    let model = load_scene();

    // Facts measured on this model with MuJoCo 3.17 (see the model's README).
    assert_eq!(model.nq(), 35, "nq");
    assert_eq!(model.nv(), 32, "nv");
    assert_eq!(model.nu(), 10, "nu");
    assert_eq!(
        model.opt().timestep,
        0.0005,
        "physics step should be 0.5 ms"
    );
    // The reference figure is quoted to the gram (33.312 kg), so 1e-3 kg is the precision it
    // carries; a real change to an inertial would move it by far more.
    let mass = model.totalmass();
    assert!(
        (mass - 33.312).abs() < 1e-3,
        "total mass {mass} kg, expected 33.312"
    );

    let pelvis = model
        .name_to_id(MjtObjBase::mjOBJ_BODY, "cassie-pelvis")
        .expect("body cassie-pelvis");
    let home = model
        .name_to_id(MjtObjBase::mjOBJ_KEY, "home")
        .expect("keyframe home");

    let mut data = model.make_data();
    data.reset_keyframe(home).expect("reset to home");
    data.forward(); // fill xpos for the keyframe pose
    let z0 = data.xpos()[pelvis][2];
    // Quoted to the millimetre as well.
    assert!(
        (z0 - 1.006).abs() < 1e-3,
        "pelvis z at home {z0} m, expected 1.006"
    );

    // One second with zero torque: nothing holds the legs, so the robot collapses.
    data.ctrl_mut().fill(0.0);
    for _ in 0..2000 {
        data.step();
    }
    assert!(
        (data.time() - 1.0).abs() < 1e-9,
        "simulated time {}",
        data.time()
    );
    let z1 = data.xpos()[pelvis][2];
    assert!(
        z1 < 0.5,
        "pelvis z after 1 s without control is {z1} m; it should have fallen"
    );
    let finite = data.qpos().iter().chain(data.qvel()).all(|x| x.is_finite());
    assert!(finite, "non-finite state after 1 s: qpos {:?}", data.qpos());
}

#[test]
fn casadi_venv_has_expected_version() {
    // `.cargo/config.toml` sets CASSIE_VENV (absolute); fall back to the default location.
    let venv = std::env::var_os("CASSIE_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".deps/venv"));
    let python = workspace_root().join(venv).join("bin/python");
    let output = Command::new(&python)
        .args(["-c", "import casadi; print(casadi.__version__)"])
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run {} ({e}); run `cargo xtask setup`",
                python.display()
            )
        });
    assert!(
        output.status.success(),
        "{} cannot import casadi (run `cargo xtask setup`):\n{}",
        python.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    let version = String::from_utf8_lossy(&output.stdout).trim().to_string();
    assert_eq!(version, "3.8.2", "CasADi version in {}", python.display());
}
