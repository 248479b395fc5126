//! `cassie-control` can be copied to the robot's computer: it does not link libmujoco (its
//! dynamic dependencies, by `ldd`, and its crate tree, by `cargo tree`).

use std::path::Path;
use std::process::Command;

#[test]
fn the_controller_binary_does_not_link_mujoco() {
    let bin = Path::new(env!("CARGO_BIN_EXE_cassie-control"));
    let out = Command::new("ldd")
        .arg(bin)
        .output()
        .unwrap_or_else(|e| panic!("cannot run ldd: {e}"));
    let libs = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "ldd failed: {libs}");
    assert!(
        libs.contains("libc.so"),
        "ldd output not understood: {libs}"
    );
    assert!(
        !libs.to_lowercase().contains("mujoco"),
        "cassie-control links MuJoCo:\n{libs}"
    );

    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../Cargo.toml");
    let tree = Command::new(&cargo)
        .args([
            "tree",
            "--offline",
            "--locked",
            "-e",
            "normal",
            "-p",
            "cassie-robot",
        ])
        .arg("--manifest-path")
        .arg(&manifest)
        .output()
        .unwrap_or_else(|e| panic!("cannot run cargo tree: {e}"));
    let text = String::from_utf8_lossy(&tree.stdout);
    assert!(
        tree.status.success() && text.contains("cassie-control"),
        "{text}"
    );
    assert!(
        !text.contains("mujoco"),
        "cassie-robot depends on MuJoCo:\n{text}"
    );
}
