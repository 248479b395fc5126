//! A symbolic QP under construction: named variables, weighted least-squares cost terms and
//! named constraint rows whose coefficients are parameter polynomials.
//!
//! The builder fixes the sparsity: an entry exists when some term touches it, whatever its value
//! at run time (structural zeros are kept).

use crate::poly::Poly;
use std::collections::BTreeMap;

/// One linear row `sum coeff_j x_j (+ s) = rhs`, `s` in the zero cone (equality) or `>= 0`.
#[derive(Debug, Clone)]
pub struct Row {
    pub name: String,
    pub spec_key: &'static str,
    pub equality: bool,
    pub coeffs: BTreeMap<usize, Poly>,
    pub rhs: Poly,
}

/// A linear combination of variables with constant coefficients.
pub type Lin = Vec<(usize, f64)>;

#[derive(Debug, Default)]
pub struct QpBuilder {
    pub vars: Vec<String>,
    /// Upper-triangle entries keyed by (column, row), row <= column.
    pub p: BTreeMap<(usize, usize), Poly>,
    pub q: BTreeMap<usize, Poly>,
    pub rows: Vec<Row>,
}

/// The finished QP in CSC form with one polynomial per stored value.
#[derive(Debug)]
pub struct BuiltQp {
    pub var_names: Vec<String>,
    pub row_names: Vec<String>,
    /// `(spec_key, start, end)`, contiguous, covering all rows.
    pub row_blocks: Vec<(&'static str, usize, usize)>,
    pub n_eq: usize,
    pub p_colptr: Vec<usize>,
    pub p_rowval: Vec<usize>,
    pub p_vals: Vec<Poly>,
    pub q: Vec<Poly>,
    pub a_colptr: Vec<usize>,
    pub a_rowval: Vec<usize>,
    pub a_vals: Vec<Poly>,
    pub b: Vec<Poly>,
}

impl QpBuilder {
    pub fn var(&mut self, name: String) -> usize {
        self.vars.push(name);
        self.vars.len() - 1
    }

    /// Adds `w * (a . x - r)^2`: P += 2 w a a', q -= 2 w r a (objective `0.5 x'Px + q'x`).
    pub fn square_cost(&mut self, w: &Poly, a: &Lin, r: &Poly) {
        // Merge repeated variables so each unordered pair is visited once below.
        let mut merged: BTreeMap<usize, f64> = BTreeMap::new();
        for &(i, c) in a {
            *merged.entry(i).or_insert(0.0) += c;
        }
        let a: Lin = merged.into_iter().collect();
        for (ia, &(i, ci)) in a.iter().enumerate() {
            for &(j, cj) in &a[ia..] {
                // Stored upper-triangle value is the full-matrix entry P_ij = 2 w a_i a_j.
                let e = self.p.entry((j.max(i), j.min(i))).or_default();
                e.add(&w.scaled(2.0 * ci * cj));
            }
            let e = self.q.entry(i).or_default();
            e.add(&w.mul(r).scaled(-2.0 * ci));
        }
    }

    /// Adds a row `sum coeffs x (<= or =) rhs`.
    pub fn row(
        &mut self,
        spec_key: &'static str,
        name: String,
        equality: bool,
        coeffs: Vec<(usize, Poly)>,
        rhs: Poly,
    ) {
        let mut map: BTreeMap<usize, Poly> = BTreeMap::new();
        for (j, c) in coeffs {
            map.entry(j).or_default().add(&c);
        }
        self.rows.push(Row {
            name,
            spec_key,
            equality,
            coeffs: map,
            rhs,
        });
    }

    /// Orders rows (equalities first, then by first appearance of their spec key, stable) and
    /// converts to CSC.
    pub fn build(self) -> BuiltQp {
        let n = self.vars.len();
        let mut key_order: Vec<&'static str> = Vec::new();
        for r in &self.rows {
            if !key_order.contains(&r.spec_key) {
                key_order.push(r.spec_key);
            }
        }
        let mut rows = self.rows;
        rows.sort_by_key(|r| {
            (
                !r.equality,
                key_order
                    .iter()
                    .position(|k| *k == r.spec_key)
                    .unwrap_or(usize::MAX),
            )
        });
        let n_eq = rows.iter().filter(|r| r.equality).count();
        let mut row_blocks: Vec<(&'static str, usize, usize)> = Vec::new();
        for (i, r) in rows.iter().enumerate() {
            match row_blocks.last_mut() {
                Some((k, _, end)) if *k == r.spec_key && *end == i => *end = i + 1,
                _ => row_blocks.push((r.spec_key, i, i + 1)),
            }
        }

        let mut p_cols: Vec<Vec<(usize, Poly)>> = vec![Vec::new(); n];
        for ((col, row), v) in self.p {
            p_cols[col].push((row, v));
        }
        let mut a_cols: Vec<Vec<(usize, Poly)>> = vec![Vec::new(); n];
        for (ri, r) in rows.iter().enumerate() {
            for (&j, c) in &r.coeffs {
                a_cols[j].push((ri, c.clone()));
            }
        }
        let csc = |cols: Vec<Vec<(usize, Poly)>>| {
            let mut colptr = vec![0];
            let mut rowval = Vec::new();
            let mut vals = Vec::new();
            for mut c in cols {
                c.sort_by_key(|(r, _)| *r);
                for (r, v) in c {
                    rowval.push(r);
                    vals.push(v);
                }
                colptr.push(rowval.len());
            }
            (colptr, rowval, vals)
        };
        let (p_colptr, p_rowval, p_vals) = csc(p_cols);
        let (a_colptr, a_rowval, a_vals) = csc(a_cols);
        let q = (0..n)
            .map(|i| self.q.get(&i).cloned().unwrap_or_default())
            .collect();
        BuiltQp {
            var_names: self.vars,
            row_names: rows.iter().map(|r| r.name.clone()).collect(),
            row_blocks,
            n_eq,
            p_colptr,
            p_rowval,
            p_vals,
            q,
            a_colptr,
            a_rowval,
            a_vals,
            b: rows.into_iter().map(|r| r.rhs).collect(),
        }
    }
}
