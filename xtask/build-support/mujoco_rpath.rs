// The build script of every crate that links MuJoCo (`include!`d by their `build.rs`): bakes
// an rpath to the MuJoCo shared library into the crate's binaries and tests, so they run without
// LD_LIBRARY_PATH, and warns when `cargo xtask setup` has not provided it.

use std::path::Path;

/// Which targets get the rpath: `rustc-link-arg` (bins, tests, benches, examples) or
/// `rustc-link-arg-tests` (tests only: a crate whose binary must not know of MuJoCo).
fn mujoco_rpath(directive: &str) {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    // Set (absolute) by .cargo/config.toml; `cargo xtask setup` unpacks the library there.
    let dir = std::env::var("MUJOCO_DYNAMIC_LINK_DIR").unwrap_or_default();
    let lib = Path::new(&dir).join("libmujoco.so");
    // Rerun when the library appears or changes (a missing path makes cargo rerun every build).
    println!("cargo::rerun-if-changed={}", lib.display());
    if dir.is_empty() || !lib.is_file() {
        println!(
            "cargo::warning=MuJoCo not found ({} missing): run `cargo xtask setup`",
            lib.display()
        );
    }
    if !dir.is_empty() {
        println!("cargo::{directive}=-Wl,-rpath,{dir}");
    }
}
