// The build script of every crate that links MuJoCo (`include!`d by their `build.rs`): bakes
// an rpath to the MuJoCo shared library into every binary and test of the crate, so they run
// without LD_LIBRARY_PATH, and warns when `cargo xtask setup` has not provided it.

use std::path::Path;

fn main() {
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
        // Applies to bins, tests, benches and examples of this package.
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
