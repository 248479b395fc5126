//! Generated solvers for the Cassie avoidance toolchain.
//!
//! Everything under `mpc/` is written by `cassie-codegen` from `specs/mpc/*.toml` and committed;
//! it is never edited by hand (`generated/build.rs` would overwrite it, and the freshness check
//! in the test command fails on any difference). This file is the only hand-written part.

// Formatted by prettyplease at generation time; rustfmt must not touch it (byte freshness).
#[rustfmt::skip]
pub mod mpc;

/// The reduced Cassie model's kinematics and dynamics, from `specs/robot/cassie.toml`.
#[rustfmt::skip]
pub mod cassie;

/// The whole-body OSC QP (structure, fill kernel, solver tables), from `specs/osc/osc.toml`.
#[rustfmt::skip]
pub mod osc;
