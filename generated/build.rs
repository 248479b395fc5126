//! Regenerates `src/mpc/` from `../specs/mpc/*.toml` when a spec (or the generator) changes.
//! Files are rewritten only when their bytes change, so the committed code is what compiles;
//! `cargo xtask codegen --check` (part of the test command) catches uncommitted changes.

use std::path::Path;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    if let Err(report) = cassie_codegen::run_build_script(&root) {
        eprintln!("{report}");
        println!("cargo:warning=MPC spec error; see the report above (file:line:column)");
        std::process::exit(1);
    }
}
