//! DAQP in the bench's own process, for timing it interleaved with the generated active set on
//! the same QPs (`MPC_QP_DAQP=1`, see `mpc_qp.rs`).
//!
//! DAQP's C sources come from the PyPI sdist pinned in `cargo xtask setup` (the same version as
//! the venv's wheel that `peers.py` times), built by `tests/build.rs` with the wheel's flags,
//! together with `benches/daqp/shim.c`, which owns one DAQP workspace behind an opaque pointer
//! (so no DAQP struct layout is mirrored here). Only this module's `#[link]` links it.
//!
//! The QPs are condensed as in `peers.py` ("DAQP, condensed"): the `n_eq` equality rows
//! `E x = e` eliminate `n_eq` dependent variables `D` -- the LIPM states (`px`, `vx`, `py`,
//! `vy`) when there are exactly `n_eq` of them and `E_D` is well conditioned on the first QP,
//! else the columns a greedy column-pivoted orthogonalisation of `E` picks -- so that
//! `x = x0 + Z y` with `Z = [-E_D^-1 E_F; I]`, `x0 = [E_D^-1 e; 0]`, and DAQP solves
//! `min 0.5 y'(Z'PZ)y + (Z'(P x0 + q))'y  s.t.  C Z y <= d - C x0` (`C x <= d` the inequality
//! rows). The condensing (nalgebra, per QP: the dynamics change) is never inside DAQP's times.

use cassie_support::{QpStructure, QpValues};
use nalgebra::{DMatrix, DVector};
use std::os::raw::c_int;

/// DAQP's workspace, as the shim hands it out (opaque).
#[repr(C)]
struct BenchDaqp {
    _private: [u8; 0],
}

#[link(name = "daqp_bench", kind = "static")]
unsafe extern "C" {
    fn bench_daqp_setup(
        n: c_int,
        m: c_int,
        h: *mut f64,
        f: *mut f64,
        a: *mut f64,
        bu: *mut f64,
        bl: *mut f64,
        setup_time: *mut f64,
        flag: *mut c_int,
    ) -> *mut BenchDaqp;
    fn bench_daqp_update(b: *mut BenchDaqp) -> c_int;
    fn bench_daqp_solve(
        b: *mut BenchDaqp,
        x: *mut f64,
        lam: *mut f64,
        solve_time: *mut f64,
        iterations: *mut c_int,
    ) -> c_int;
    fn bench_daqp_free(b: *mut BenchDaqp);
}

/// DAQP's "no bound" (its `DAQP_INF`), for the lower bounds of the one-sided rows.
const DAQP_INF: f64 = 1e30;

/// One condensed QP: `min 0.5 y'Hy + g'y  s.t.  G y <= h`, and the map back `x = x0 + Z y`.
pub struct Condensed {
    pub h: DMatrix<f64>,
    pub g: DVector<f64>,
    /// Row-major `G` (DAQP's layout): `gt` is `G'` in nalgebra's column-major storage.
    pub gt: DMatrix<f64>,
    pub hv: DVector<f64>,
    pub z: DMatrix<f64>,
    pub x0: DVector<f64>,
}

impl Condensed {
    /// `x = x0 + Z y`.
    pub fn expand(&self, y: &[f64]) -> DVector<f64> {
        &self.x0 + &self.z * DVector::from_column_slice(y)
    }
}

pub struct Condenser {
    n: usize,
    n_eq: usize,
    d: Vec<usize>,
    f: Vec<usize>,
    pub how: &'static str,
}

/// The dense symmetric `P` (from its upper-triangular CSC values) and the dense `A`.
fn dense(s: &QpStructure, v: &QpValues) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut p = DMatrix::zeros(s.n, s.n);
    let mut a = DMatrix::zeros(s.m, s.n);
    for c in 0..s.n {
        for k in s.p_colptr[c]..s.p_colptr[c + 1] {
            let r = s.p_rowval[k];
            p[(r, c)] = v.p[k];
            p[(c, r)] = v.p[k];
        }
        for k in s.a_colptr[c]..s.a_colptr[c + 1] {
            a[(s.a_rowval[k], c)] = v.a[k];
        }
    }
    (p, a)
}

/// `n_eq` columns of `e` picked greedily by largest remaining norm after orthogonalising
/// against the columns already picked (a column-pivoted QR's pivots), sorted.
fn pivoted_columns(e: &DMatrix<f64>, count: usize) -> Vec<usize> {
    let mut rest = e.clone();
    let mut picked = Vec::with_capacity(count);
    for _ in 0..count {
        let (best, _) = (0..rest.ncols())
            .filter(|c| !picked.contains(c))
            .map(|c| (c, rest.column(c).norm_squared()))
            .fold((usize::MAX, -1.0), |b, x| if x.1 > b.1 { x } else { b });
        picked.push(best);
        let q = rest.column(best).normalize();
        for c in 0..rest.ncols() {
            if !picked.contains(&c) {
                let dot = q.dot(&rest.column(c));
                rest.column_mut(c).axpy(-dot, &q, 1.0);
            }
        }
    }
    picked.sort_unstable();
    picked
}

impl Condenser {
    pub fn new(s: &QpStructure, first: &QpValues) -> Self {
        let (_, a) = dense(s, first);
        let e = a.rows(0, s.n_eq).clone_owned();
        let states: Vec<usize> = (0..s.n)
            .filter(|&i| {
                let base = s
                    .var_names
                    .get(i)
                    .map_or("", |n| n.split('[').next().unwrap_or(""));
                ["px", "vx", "py", "vy"].contains(&base)
            })
            .collect();
        let well_conditioned = |d: &[usize]| {
            let sv = e.select_columns(d).singular_values();
            let (max, min) = (sv.max(), sv.min());
            min > 0.0 && max / min < 1e10
        };
        let (d, how) = if states.len() == s.n_eq && well_conditioned(&states) {
            (states, "the states px, vx, py, vy")
        } else {
            (
                pivoted_columns(&e, s.n_eq),
                "picked by column-pivoted orthogonalisation",
            )
        };
        let f = (0..s.n).filter(|i| !d.contains(i)).collect();
        Self {
            n: s.n,
            n_eq: s.n_eq,
            d,
            f,
            how,
        }
    }

    pub fn free_vars(&self) -> usize {
        self.f.len()
    }

    pub fn condense(&self, s: &QpStructure, v: &QpValues) -> Condensed {
        let (p, a) = dense(s, v);
        let (n, n_eq) = (self.n, self.n_eq);
        let e = a.rows(0, n_eq);
        let lu = e.select_columns(&self.d).lu();
        let zd = -lu
            .solve(&e.select_columns(&self.f))
            .expect("E_D singular on this QP");
        let x0d = lu
            .solve(&DVector::from_column_slice(&v.b[..n_eq]))
            .expect("E_D singular on this QP");
        let mut z = DMatrix::zeros(n, self.f.len());
        let mut x0 = DVector::zeros(n);
        for (i, &r) in self.d.iter().enumerate() {
            z.row_mut(r).copy_from(&zd.row(i));
            x0[r] = x0d[i];
        }
        for (j, &c) in self.f.iter().enumerate() {
            z[(c, j)] = 1.0;
        }
        let pz = &p * &z;
        let h = z.tr_mul(&pz);
        let h = (&h + h.transpose()) * 0.5;
        let g = z.tr_mul(&(&p * &x0 + DVector::from_column_slice(&v.q)));
        let c = a.rows(n_eq, s.m - n_eq);
        let gt = (c * &z).transpose();
        let hv = DVector::from_column_slice(&v.b[n_eq..]) - c * &x0;
        Condensed {
            h,
            g,
            gt,
            hv,
            z,
            x0,
        }
    }
}

/// One warm-started DAQP workspace on a fixed-size condensed QP. The data arrays are allocated
/// once and written in place (`load`); DAQP keeps pointers to them.
pub struct Daqp {
    ptr: *mut BenchDaqp,
    n: usize,
    m: usize,
    // Owned buffers (never reallocated; DAQP reads them through these pointers).
    bufs: [Vec<f64>; 7],
    pub setup_s: f64,
}

/// The outcome of one DAQP solve.
pub struct DaqpSolve {
    pub flag: i32,
    /// DAQP's own solve-phase timer, seconds.
    pub solve_s: f64,
    pub iterations: i32,
}

// Indices into `Daqp::bufs` (then the lower bounds, constant -DAQP_INF, and the multipliers).
const H: usize = 0;
const F: usize = 1;
const A: usize = 2;
const BU: usize = 3;
const X: usize = 5;

impl Daqp {
    /// Sets DAQP up on `c` (factorises it; the first solve then starts cold).
    pub fn setup(c: &Condensed) -> Result<Self, i32> {
        let (n, m) = (c.h.nrows(), c.hv.len());
        let mut d = Self {
            ptr: std::ptr::null_mut(),
            n,
            m,
            bufs: [
                vec![0.0; n * n],
                vec![0.0; n],
                vec![0.0; m * n],
                vec![0.0; m],
                vec![-DAQP_INF; m],
                vec![0.0; n],
                vec![0.0; m],
            ],
            setup_s: 0.0,
        };
        d.load(c);
        let mut flag: c_int = 0;
        let [h, f, a, bu, bl, ..] = &mut d.bufs;
        // SAFETY: the buffers have the sizes the shim expects (n*n, n, m*n, m, m) and live
        // (unmoved: only the Vecs' headers move with `Self`) as long as the workspace.
        d.ptr = unsafe {
            bench_daqp_setup(
                n as c_int,
                m as c_int,
                h.as_mut_ptr(),
                f.as_mut_ptr(),
                a.as_mut_ptr(),
                bu.as_mut_ptr(),
                bl.as_mut_ptr(),
                &mut d.setup_s,
                &mut flag,
            )
        };
        if d.ptr.is_null() { Err(flag) } else { Ok(d) }
    }

    /// Writes `c` into DAQP's data arrays (same dimensions as at setup). Not timed.
    pub fn load(&mut self, c: &Condensed) {
        assert_eq!((c.h.nrows(), c.hv.len()), (self.n, self.m));
        self.bufs[H].copy_from_slice(c.h.as_slice());
        self.bufs[F].copy_from_slice(c.g.as_slice());
        self.bufs[A].copy_from_slice(c.gt.as_slice());
        self.bufs[BU].copy_from_slice(c.hv.as_slice());
    }

    /// DAQP's update of the loaded data (factorises `H`, forms `A R^-1`), keeping the working
    /// set of the previous solve. Returns DAQP's flag (negative: failure).
    pub fn update(&mut self) -> i32 {
        // SAFETY: `ptr` is a live workspace whose data arrays are `bufs`.
        unsafe { bench_daqp_update(self.ptr) }
    }

    pub fn solve(&mut self) -> DaqpSolve {
        let (mut solve_s, mut iterations) = (0.0, 0);
        let [.., x, lam] = &mut self.bufs;
        // SAFETY: `x` has n entries and `lam` m, as the shim writes.
        let flag = unsafe {
            bench_daqp_solve(
                self.ptr,
                x.as_mut_ptr(),
                lam.as_mut_ptr(),
                &mut solve_s,
                &mut iterations,
            )
        };
        DaqpSolve {
            flag,
            solve_s,
            iterations,
        }
    }

    /// The last solve's `y`.
    pub fn y(&self) -> &[f64] {
        &self.bufs[X]
    }
}

impl Drop for Daqp {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from `bench_daqp_setup` and is freed once.
        unsafe { bench_daqp_free(self.ptr) }
    }
}

/// `0.5 x'Px + q'x` on the original QP (`P` upper-triangular CSC).
pub fn objective(s: &QpStructure, v: &QpValues, x: &[f64]) -> f64 {
    let mut f: f64 = v.q.iter().zip(x).map(|(q, x)| q * x).sum();
    for c in 0..s.n {
        for k in s.p_colptr[c]..s.p_colptr[c + 1] {
            let r = s.p_rowval[k];
            let w = if r == c { 0.5 } else { 1.0 };
            f += w * v.p[k] * x[r] * x[c];
        }
    }
    f
}

/// Worst violation of `x` on the original rows (equalities both ways), relative to
/// `max(1, |b|_inf)`.
pub fn violation(s: &QpStructure, v: &QpValues, x: &[f64]) -> f64 {
    let mut ax = vec![0.0; s.m];
    for (c, &xc) in x.iter().enumerate() {
        for k in s.a_colptr[c]..s.a_colptr[c + 1] {
            ax[s.a_rowval[k]] += v.a[k] * xc;
        }
    }
    let worst = ax
        .iter()
        .zip(&v.b)
        .enumerate()
        .map(|(i, (ax, b))| {
            if i < s.n_eq {
                (ax - b).abs()
            } else {
                (ax - b).max(0.0)
            }
        })
        .fold(0.0, f64::max);
    worst / v.b.iter().fold(1.0f64, |m, b| m.max(b.abs()))
}
