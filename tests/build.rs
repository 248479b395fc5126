// One build script for every crate that links MuJoCo: see the included file.
include!("../xtask/build-support/mujoco_rpath.rs");

fn main() {
    mujoco_rpath("rustc-link-arg");
    daqp_for_bench();
}

/// DAQP's C sources (`cargo xtask setup` unpacks them from the pinned PyPI sdist into
/// `DAQP_SOURCE_DIR`, set by .cargo/config.toml) and the bench's shim over its C API
/// (`benches/daqp/shim.c`), built into a static library that only the `mpc_qp` bench links (its
/// `#[link]`), with `cfg(daqp)` set. Without the sources everything else builds as before and the
/// bench says how to get them when asked to time DAQP.
fn daqp_for_bench() {
    println!("cargo::rustc-check-cfg=cfg(daqp)");
    println!("cargo::rerun-if-env-changed=DAQP_SOURCE_DIR");
    println!("cargo::rerun-if-changed=benches/daqp/shim.c");
    let dir = std::path::PathBuf::from(std::env::var("DAQP_SOURCE_DIR").unwrap_or_default());
    // Rerun when the sources appear (a missing path makes cargo rerun every build).
    let api = dir.join("src/api.c");
    println!("cargo::rerun-if-changed={}", api.display());
    if !api.is_file() {
        println!(
            "cargo::warning=DAQP sources not found ({} missing): the mpc_qp bench's in-process \
             DAQP timing (MPC_QP_DAQP=1) is disabled; run `cargo xtask setup`",
            api.display()
        );
        return;
    }
    const SOURCES: &[&str] = &[
        "api.c",
        "avi.c",
        "auxiliary.c",
        "bnb.c",
        "daqp.c",
        "daqp_prox.c",
        "eq_elim.c",
        "factorization.c",
        "hierarchical.c",
        "presolve.c",
        "utils.c",
    ];
    let mut build = cc::Build::new();
    build
        .include(dir.join("include"))
        .files(SOURCES.iter().map(|f| dir.join("src").join(f)))
        .file("benches/daqp/shim.c")
        // The flags of the PyPI wheel's build (its setup.py), so this is the DAQP that
        // peers.py times: its solve timer on, -O3 and its floating-point relaxations.
        .define("PROFILING", None)
        .opt_level(3)
        .flag("-fassociative-math")
        .flag("-fno-signed-zeros")
        .flag("-fno-trapping-math")
        .warnings(false)
        .cargo_warnings(false)
        .cargo_metadata(false);
    build.compile("daqp_bench");
    let out = std::env::var("OUT_DIR").expect("OUT_DIR");
    println!("cargo::rustc-link-search=native={out}");
    println!("cargo::rustc-cfg=daqp");
}
