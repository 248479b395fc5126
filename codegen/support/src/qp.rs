//! Fixed-structure QP data: `min 0.5 x'Px + q'x  s.t.  A x + s = b`, with `s` in the zero cone
//! for the first `n_eq` rows and in the non-negative orthant for the rest.
//!
//! Sparsity is decided at generation time and never changes; structural zeros are kept so that
//! values can be overwritten in place (CSC, `P` upper triangle only).

/// A contiguous block of constraint rows that came from one spec constraint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowBlock {
    /// Dotted key of the spec constraint, e.g. `constraints.cop_box`.
    pub spec_key: &'static str,
    pub start: usize,
    pub end: usize,
}

/// Dimensions, sparsity and names of one generated QP. All `'static`: emitted as constants.
#[derive(Debug)]
pub struct QpStructure {
    pub name: &'static str,
    pub n: usize,
    pub m: usize,
    pub n_eq: usize,
    pub p_colptr: &'static [usize],
    pub p_rowval: &'static [usize],
    pub a_colptr: &'static [usize],
    pub a_rowval: &'static [usize],
    pub var_names: &'static [&'static str],
    pub row_names: &'static [&'static str],
    pub row_blocks: &'static [RowBlock],
}

impl QpStructure {
    pub fn p_nnz(&self) -> usize {
        self.p_rowval.len()
    }
    pub fn a_nnz(&self) -> usize {
        self.a_rowval.len()
    }

    /// The spec constraint that produced constraint row `row`.
    pub fn spec_constraint_of_row(&self, row: usize) -> Option<&'static str> {
        self.row_blocks
            .iter()
            .find(|b| (b.start..b.end).contains(&row))
            .map(|b| b.spec_key)
    }

    /// Spec constraints whose rows carry a dual certificate `z` (rows with a multiplier above
    /// 1e-6 of the largest), deduplicated, in row order. Diagnostic for infeasible solves;
    /// allocates.
    pub fn constraints_in_certificate(&self, z: &[f64]) -> Vec<&'static str> {
        let scale = z.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut names: Vec<&'static str> = Vec::new();
        for (row, v) in z.iter().enumerate() {
            if scale > 0.0
                && v.abs() > 1e-6 * scale
                && let Some(name) = self.spec_constraint_of_row(row)
                && !names.contains(&name)
            {
                names.push(name);
            }
        }
        names
    }

    /// Checks the internal consistency of the emitted tables (cheap; used by tests and at
    /// solver construction so a corrupt table is an error, not undefined indexing).
    pub fn validate(&self) -> Result<(), String> {
        let csc_ok = |colptr: &[usize], rowval: &[usize], nrows: usize, upper: bool| {
            if colptr.len() != self.n + 1 || colptr[0] != 0 || colptr[self.n] != rowval.len() {
                return Err("column pointer length/ends".to_string());
            }
            for c in 0..self.n {
                if colptr[c] > colptr[c + 1] {
                    return Err(format!("column pointer decreasing at {c}"));
                }
                let rows = &rowval[colptr[c]..colptr[c + 1]];
                if rows.windows(2).any(|w| w[0] >= w[1]) {
                    return Err(format!("rows not strictly increasing in column {c}"));
                }
                if rows.iter().any(|&r| r >= nrows || (upper && r > c)) {
                    return Err(format!("row index out of range in column {c}"));
                }
            }
            Ok(())
        };
        csc_ok(self.p_colptr, self.p_rowval, self.n, true).map_err(|e| format!("P: {e}"))?;
        csc_ok(self.a_colptr, self.a_rowval, self.m, false).map_err(|e| format!("A: {e}"))?;
        if self.var_names.len() != self.n || self.row_names.len() != self.m {
            return Err("name tables do not match dimensions".into());
        }
        if self.n_eq > self.m {
            return Err("n_eq > m".into());
        }
        let mut next = 0;
        for b in self.row_blocks {
            if b.start != next || b.end < b.start {
                return Err(format!("row blocks not contiguous at {}", b.spec_key));
            }
            next = b.end;
        }
        if next != self.m {
            return Err("row blocks do not cover all rows".into());
        }
        Ok(())
    }
}

/// The numeric values of one QP, laid out per its `QpStructure`. Allocated once; generated
/// update kernels overwrite entries in place.
#[derive(Debug, Clone, PartialEq)]
pub struct QpValues {
    pub p: Vec<f64>,
    pub q: Vec<f64>,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
}

impl QpValues {
    pub fn zeros(s: &QpStructure) -> Self {
        Self {
            p: vec![0.0; s.p_nnz()],
            q: vec![0.0; s.n],
            a: vec![0.0; s.a_nnz()],
            b: vec![0.0; s.m],
        }
    }

    /// Fixed-size views for generated kernels, so their constant indices need no bounds checks.
    ///
    /// # Panics
    /// If these values were built for another structure: a programming error, never input-driven
    /// (values come from `QpValues::zeros` of the same structure).
    #[allow(clippy::type_complexity)]
    pub fn arrays_mut<const NP: usize, const N: usize, const NA: usize, const M: usize>(
        &mut self,
    ) -> (&mut [f64; NP], &mut [f64; N], &mut [f64; NA], &mut [f64; M]) {
        const MSG: &str = "QpValues used with a structure it was not built for";
        (
            (&mut self.p[..]).try_into().expect(MSG),
            (&mut self.q[..]).try_into().expect(MSG),
            (&mut self.a[..]).try_into().expect(MSG),
            (&mut self.b[..]).try_into().expect(MSG),
        )
    }

    /// True when every value is finite (a NaN parameter must never reach a solver silently).
    pub fn all_finite(&self) -> bool {
        // An `and` reduction without short-circuiting, so the pass vectorises.
        [&self.p, &self.q, &self.a, &self.b]
            .iter()
            .fold(true, |ok, v| {
                ok & v.iter().fold(true, |ok, x| ok & x.is_finite())
            })
    }

    /// Dense `P` (full symmetric), for tests and diagnostics only.
    pub fn dense_p(&self, s: &QpStructure) -> Vec<Vec<f64>> {
        let mut d = vec![vec![0.0; s.n]; s.n];
        for (c, col) in s.p_colptr.windows(2).enumerate() {
            for k in col[0]..col[1] {
                let r = s.p_rowval[k];
                d[r][c] = self.p[k];
                d[c][r] = self.p[k];
            }
        }
        d
    }

    /// Dense `A`, for tests and diagnostics only.
    pub fn dense_a(&self, s: &QpStructure) -> Vec<Vec<f64>> {
        let mut d = vec![vec![0.0; s.n]; s.m];
        for (c, col) in s.a_colptr.windows(2).enumerate() {
            for k in col[0]..col[1] {
                d[s.a_rowval[k]][c] = self.a[k];
            }
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    static S: QpStructure = QpStructure {
        name: "t",
        n: 2,
        m: 2,
        n_eq: 1,
        p_colptr: &[0, 1, 3],
        p_rowval: &[0, 0, 1],
        a_colptr: &[0, 1, 2],
        a_rowval: &[0, 1],
        var_names: &["x0", "x1"],
        row_names: &["eq", "ineq"],
        row_blocks: &[
            RowBlock {
                spec_key: "a",
                start: 0,
                end: 1,
            },
            RowBlock {
                spec_key: "b",
                start: 1,
                end: 2,
            },
        ],
    };

    #[test]
    fn structure_validates_and_maps_rows() {
        S.validate().unwrap();
        assert_eq!(S.spec_constraint_of_row(1), Some("b"));
        assert_eq!(S.spec_constraint_of_row(2), None);
    }

    #[test]
    fn dense_views_are_symmetric_and_placed() {
        let mut v = QpValues::zeros(&S);
        v.p.copy_from_slice(&[1.0, 2.0, 3.0]);
        v.a.copy_from_slice(&[4.0, 5.0]);
        let p = v.dense_p(&S);
        assert_eq!(p, vec![vec![1.0, 2.0], vec![2.0, 3.0]]);
        assert_eq!(v.dense_a(&S), vec![vec![4.0, 0.0], vec![0.0, 5.0]]);
        v.q[0] = f64::NAN;
        assert!(!v.all_finite());
    }
}
