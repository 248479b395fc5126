//! Clarabel as the generic reference solver for generated QP structures.
//!
//! The solver is built once per structure; each solve overwrites its data in place
//! (`update_P/q/A/b`). This requires presolve off and structural zeros kept, which the
//! constructor enforces; otherwise Clarabel would reject updates.

use crate::qp::{QpStructure, QpValues};
use crate::solver::{Limits, QpSolver, SolveError, SolveInfo, SolveStatus};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus, SupportedConeT, ZeroConeT,
};
use std::time::Instant;

/// A Clarabel solver bound to one generated structure.
pub struct ClarabelQp {
    structure: &'static QpStructure,
    solver: DefaultSolver<f64>,
}

impl ClarabelQp {
    pub fn new(
        structure: &'static QpStructure,
        values: &QpValues,
        limits: Limits,
    ) -> Result<Self, SolveError> {
        let qp = structure.name;
        structure
            .validate()
            .map_err(|reason| SolveError::BadStructure { qp, reason })?;
        if !values.all_finite() {
            return Err(SolveError::NonFinite {
                qp,
                what: "initial QP data",
            });
        }
        let p = CscMatrix::new(
            structure.n,
            structure.n,
            structure.p_colptr.to_vec(),
            structure.p_rowval.to_vec(),
            values.p.clone(),
        );
        let a = CscMatrix::new(
            structure.m,
            structure.n,
            structure.a_colptr.to_vec(),
            structure.a_rowval.to_vec(),
            values.a.clone(),
        );
        let cones: Vec<SupportedConeT<f64>> = [
            (structure.n_eq > 0).then_some(ZeroConeT(structure.n_eq)),
            (structure.m > structure.n_eq)
                .then_some(NonnegativeConeT(structure.m - structure.n_eq)),
        ]
        .into_iter()
        .flatten()
        .collect();
        let settings: DefaultSettings<f64> = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(limits.max_iter)
            .time_limit(limits.time_limit_s)
            .tol_gap_abs(limits.tol)
            .tol_gap_rel(limits.tol)
            .tol_feas(limits.tol)
            .build()
            .map_err(|e| SolveError::Setup {
                qp,
                reason: e.to_string(),
            })?;
        let solver =
            DefaultSolver::new(&p, &values.q, &a, &values.b, &cones, settings).map_err(|e| {
                SolveError::Setup {
                    qp,
                    reason: e.to_string(),
                }
            })?;
        if !solver.is_data_update_allowed() {
            return Err(SolveError::Setup {
                qp,
                reason: "solver does not allow in-place data updates".into(),
            });
        }
        Ok(Self { structure, solver })
    }

    pub fn structure(&self) -> &'static QpStructure {
        self.structure
    }

    /// Overwrites the data in place and solves.
    pub fn solve(&mut self, values: &QpValues) -> Result<SolveInfo, SolveError> {
        let qp = self.structure.name;
        if !values.all_finite() {
            return Err(SolveError::NonFinite {
                qp,
                what: "QP data",
            });
        }
        let start = Instant::now();
        let upd = |e: clarabel::solver::DataUpdateError| SolveError::Update {
            qp,
            reason: e.to_string(),
        };
        self.solver.update_P(&values.p).map_err(upd)?;
        self.solver.update_q(&values.q).map_err(upd)?;
        self.solver.update_A(&values.a).map_err(upd)?;
        self.solver.update_b(&values.b).map_err(upd)?;
        self.solver.solve();
        let time_s = start.elapsed().as_secs_f64();
        let sol = &self.solver.solution;
        let status = match sol.status {
            SolverStatus::Solved => SolveStatus::Solved,
            SolverStatus::AlmostSolved => SolveStatus::AlmostSolved,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                SolveStatus::PrimalInfeasible
            }
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                SolveStatus::DualInfeasible
            }
            SolverStatus::MaxIterations => SolveStatus::MaxIterations,
            SolverStatus::MaxTime => SolveStatus::TimeLimit,
            _ => SolveStatus::NumericalError,
        };
        Ok(SolveInfo {
            status,
            iterations: sol.iterations,
            time_s,
            objective: sol.obj_val,
            res_primal: sol.r_prim,
            res_dual: sol.r_dual,
        })
    }

    /// Primal solution of the last solve.
    pub fn x(&self) -> &[f64] {
        &self.solver.solution.x
    }

    /// Dual solution (multipliers of `A x + s = b`) of the last solve.
    pub fn z(&self) -> &[f64] {
        &self.solver.solution.z
    }

    /// Spec constraints whose rows carry the infeasibility certificate of the last solve
    /// (rows with a non-negligible dual ray), deduplicated, in row order.
    pub fn infeasible_constraints(&self) -> Vec<&'static str> {
        self.structure.constraints_in_certificate(self.z())
    }
}

impl QpSolver for ClarabelQp {
    fn structure(&self) -> &'static QpStructure {
        ClarabelQp::structure(self)
    }
    fn solve(&mut self, values: &QpValues) -> Result<SolveInfo, SolveError> {
        ClarabelQp::solve(self, values)
    }
    fn x(&self) -> &[f64] {
        ClarabelQp::x(self)
    }
    fn z(&self) -> &[f64] {
        ClarabelQp::z(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::RowBlock;

    // min 0.5 (x0^2 + x1^2) - x0  s.t. x0 + x1 = 1, x0 <= b1.
    static S: QpStructure = QpStructure {
        name: "tiny",
        n: 2,
        m: 2,
        n_eq: 1,
        p_colptr: &[0, 1, 3],
        p_rowval: &[0, 0, 1],
        a_colptr: &[0, 2, 3],
        a_rowval: &[0, 1, 0],
        var_names: &["x0", "x1"],
        row_names: &["sum", "cap"],
        row_blocks: &[
            RowBlock {
                spec_key: "constraints.sum",
                start: 0,
                end: 1,
            },
            RowBlock {
                spec_key: "constraints.cap",
                start: 1,
                end: 2,
            },
        ],
    };

    fn values(cap: f64) -> QpValues {
        QpValues {
            p: vec![1.0, 0.0, 1.0],
            q: vec![-1.0, 0.0],
            a: vec![1.0, 1.0, 1.0],
            b: vec![1.0, cap],
        }
    }

    #[test]
    fn solves_and_updates_in_place() {
        let mut s = ClarabelQp::new(&S, &values(10.0), Limits::default()).unwrap();
        let info = s.solve(&values(10.0)).unwrap();
        assert_eq!(info.status, SolveStatus::Solved);
        // Unconstrained optimum on the line: x0 = 1, x1 = 0.
        assert!((s.x()[0] - 1.0).abs() < 1e-7 && s.x()[1].abs() < 1e-7);
        // Tighten the cap through an in-place update: x0 = 0.25, x1 = 0.75.
        s.solve(&values(0.25)).unwrap();
        assert!((s.x()[0] - 0.25).abs() < 1e-7 && (s.x()[1] - 0.75).abs() < 1e-7);
    }

    #[test]
    fn rejects_nan() {
        let mut s = ClarabelQp::new(&S, &values(10.0), Limits::default()).unwrap();
        let mut v = values(1.0);
        v.b[1] = f64::NAN;
        assert!(matches!(s.solve(&v), Err(SolveError::NonFinite { .. })));
    }

    #[test]
    fn infeasibility_is_reported_and_named() {
        // x0 + x1 = 1 with x0 <= cap and an extra row forcing x1 <= -5: infeasible.
        static S2: QpStructure = QpStructure {
            name: "infeasible",
            n: 2,
            m: 3,
            n_eq: 1,
            p_colptr: &[0, 1, 3],
            p_rowval: &[0, 0, 1],
            a_colptr: &[0, 2, 4],
            a_rowval: &[0, 1, 0, 2],
            var_names: &["x0", "x1"],
            row_names: &["sum", "cap", "floor"],
            row_blocks: &[
                RowBlock {
                    spec_key: "constraints.sum",
                    start: 0,
                    end: 1,
                },
                RowBlock {
                    spec_key: "constraints.cap",
                    start: 1,
                    end: 2,
                },
                RowBlock {
                    spec_key: "constraints.floor",
                    start: 2,
                    end: 3,
                },
            ],
        };
        let v = QpValues {
            p: vec![1.0, 0.0, 1.0],
            q: vec![0.0, 0.0],
            a: vec![1.0, 1.0, 1.0, 1.0],
            b: vec![1.0, 0.0, -5.0],
        };
        let mut s = ClarabelQp::new(&S2, &v, Limits::default()).unwrap();
        let info = s.solve(&v).unwrap();
        assert_eq!(info.status, SolveStatus::PrimalInfeasible);
        let names = s.infeasible_constraints();
        assert!(names.contains(&"constraints.cap") && names.contains(&"constraints.floor"));
    }
}
