//! The control core links nothing a robot's computer would not run: `cargo tree` of the crate
//! (normal dependencies, default features) holds no simulator, parser, plotter, CLI or Clarabel.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;

/// Package names in the normal-dependency tree of `package` with `features`.
fn dependency_names(package: &str, features: &[&str]) -> BTreeSet<String> {
    let cargo = std::env::var("CARGO")
        .ok()
        .or_else(|| option_env!("CARGO").map(String::from))
        .unwrap_or_else(|| "cargo".into());
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../Cargo.toml");
    let mut cmd = Command::new(&cargo);
    cmd.args(["tree", "--offline", "--locked", "-e", "normal"])
        .args(["--prefix", "none", "--format", "{p}"])
        .arg("--manifest-path")
        .arg(&manifest)
        .args(["-p", package]);
    if !features.is_empty() {
        cmd.args(["--features", &features.join(",")]);
    }
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cargo} tree: {e}"));
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(String::from)
        .collect()
}

const FORBIDDEN: &[&str] = &[
    "mujoco-rs",
    "plotters",
    "clap",
    "indicatif",
    "toml",
    "miette",
    "clarabel",
    "serde",
    "serde_json",
];

#[test]
fn the_control_core_links_no_simulator_parser_plotter_cli_or_clarabel() {
    let deps = dependency_names("cassie-control", &[]);
    // The tree was read: the core's own dependencies are there.
    for expected in [
        "cassie-control",
        "cassie-generated",
        "cassie-abi",
        "cassie-support",
    ] {
        assert!(deps.contains(expected), "{expected} missing from {deps:?}");
    }
    let found: Vec<&&str> = FORBIDDEN.iter().filter(|f| deps.contains(**f)).collect();
    assert!(
        found.is_empty(),
        "cassie-control depends on {found:?}; its tree: {deps:?}"
    );
    // The check can fail: the `clarabel` feature brings Clarabel in.
    assert!(dependency_names("cassie-control", &["clarabel"]).contains("clarabel"));
}
