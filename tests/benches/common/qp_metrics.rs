//! QP accuracy metrics shared by the solver benchmarks (included with `#[path]`).

use cassie_support::{QpStructure, QpValues};

/// `(primal residual / max(1, |b|), |x'Px + q'x + b'z| / max(1, |f|))` on the original data.
pub fn primal_and_gap(s: &QpStructure, v: &QpValues, x: &[f64], z: &[f64]) -> (f64, f64) {
    let mut px = vec![0.0; s.n];
    let mut ax = vec![0.0; s.m];
    for c in 0..s.n {
        for k in s.p_colptr[c]..s.p_colptr[c + 1] {
            let r = s.p_rowval[k];
            px[r] += v.p[k] * x[c];
            if r != c {
                px[c] += v.p[k] * x[r];
            }
        }
        for k in s.a_colptr[c]..s.a_colptr[c + 1] {
            ax[s.a_rowval[k]] += v.a[k] * x[c];
        }
    }
    let viol = (0..s.m)
        .map(|i| {
            let r = ax[i] - v.b[i];
            if i < s.n_eq { r.abs() } else { r.max(0.0) }
        })
        .fold(0.0, f64::max);
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let (xpx, qx, bz) = (dot(x, &px), dot(x, &v.q), dot(&v.b, z));
    let f = 0.5 * xpx + qx;
    let bmax = v.b.iter().fold(1.0f64, |m, x| m.max(x.abs()));
    (viol / bmax, (xpx + qx + bz).abs() / f.abs().max(1.0))
}
