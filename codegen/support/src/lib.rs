//! Runtime-free support code shared by every generated solver.
//!
//! Generated modules hold only what is specific to one spec (dimensions, sparsity patterns,
//! index maps, unrolled value kernels). Everything that is the same for every spec lives here
//! and is unit-tested here: the QP data layout, the MPC input/plan types, plan extraction and
//! the Clarabel backend.

pub mod active_set; // primal-dual active-set QP solver with IPM fallback (issue 4)
pub mod clarabel_backend;
pub mod diag;
pub mod ipm; // generated-table interior-point QP solver (issue 4)
pub mod ldl; // fixed-pattern sparse LDL' (issue 4)
pub mod mpc;
pub mod qp;
pub mod robot; // issue 3: descriptions exposed by generated robot models

pub use active_set::{ActiveSetSettings, ActiveSetSolver};
pub use clarabel_backend::{ClarabelQp, SolveError, SolveInfo, SolveStatus};
pub use ipm::{IpmSolver, KktTables, QpSolver};
pub use mpc::{GeneratedMpc, Halfspace, MpcInput, MpcLayout, MpcPlan, Tunable, Weights};
pub use qp::{QpStructure, QpValues, RowBlock};
