// One build script for every crate that links MuJoCo: see the included file.
include!("../../xtask/build-support/mujoco_rpath.rs");

fn main() {
    mujoco_rpath("rustc-link-arg");
}
