//! The interface every QP solver of the project shares: outcome classes, statistics, typed
//! errors, limits, and the [`QpSolver`] trait the runtime switches on. Nothing here depends on a
//! particular solver, so generated code and the control core link it without Clarabel.

use crate::qp::{QpStructure, QpValues};

/// Outcome class of a solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    Solved,
    /// Converged to reduced accuracy: usable, but flagged.
    AlmostSolved,
    MaxIterations,
    TimeLimit,
    PrimalInfeasible,
    DualInfeasible,
    NumericalError,
}

impl SolveStatus {
    pub fn is_usable(self) -> bool {
        matches!(self, SolveStatus::Solved | SolveStatus::AlmostSolved)
    }
    pub fn as_str(self) -> &'static str {
        match self {
            SolveStatus::Solved => "solved",
            SolveStatus::AlmostSolved => "almost_solved",
            SolveStatus::MaxIterations => "max_iterations",
            SolveStatus::TimeLimit => "time_limit",
            SolveStatus::PrimalInfeasible => "primal_infeasible",
            SolveStatus::DualInfeasible => "dual_infeasible",
            SolveStatus::NumericalError => "numerical_error",
        }
    }
}

/// Statistics of one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveInfo {
    pub status: SolveStatus,
    pub iterations: u32,
    /// Wall time of `solve` including the data update, seconds.
    pub time_s: f64,
    pub objective: f64,
    pub res_primal: f64,
    pub res_dual: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    #[error("QP `{qp}`: non-finite value in {what}; solve refused")]
    NonFinite {
        qp: &'static str,
        what: &'static str,
    },
    #[error("QP `{qp}`: generated structure is inconsistent: {reason}")]
    BadStructure { qp: &'static str, reason: String },
    #[error("QP `{qp}`: solver setup failed: {reason}")]
    Setup { qp: &'static str, reason: String },
    #[error("QP `{qp}`: in-place data update rejected: {reason}")]
    Update { qp: &'static str, reason: String },
}

/// Solver limits.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub max_iter: u32,
    pub time_limit_s: f64,
    pub tol: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_iter: 100,
            time_limit_s: f64::INFINITY,
            tol: 1e-8,
        }
    }
}

/// A QP solver bound to one structure, with the interface the runtime switches on.
pub trait QpSolver {
    fn structure(&self) -> &'static QpStructure;
    /// Overwrites the data and solves.
    fn solve(&mut self, values: &QpValues) -> Result<SolveInfo, SolveError>;
    /// Primal solution (or certificate) of the last solve.
    fn x(&self) -> &[f64];
    /// Multipliers of `A x + s = b` of the last solve.
    fn z(&self) -> &[f64];
    /// The next QP is the last one's horizon advanced by one node: a hint for solvers whose
    /// warm start is index-aligned ([`crate::ActiveSetSolver::shift_horizon`]); the others
    /// ignore it.
    fn shift_horizon(&mut self) {}
    /// Whether the last solve's result came from a fallback method (the active-set solver's
    /// interior-point fallback); false for single-method solvers.
    fn fell_back(&self) -> bool {
        false
    }
}
