// One build script for every crate that links MuJoCo: see the included file.
// Only the tests link MuJoCo (the simulator server they run against); `cassie-control` itself
// must not, so only they get the rpath.

include!("../../xtask/build-support/mujoco_rpath.rs");

fn main() {
    mujoco_rpath("rustc-link-arg-tests");
}
