//! Export of a recorded QP sequence (e.g. the closed-loop MPC QPs that
//! `cassie_control::planner::Planner::record_qps` collects) as JSON in the OSQP-style two-sided
//! form, so other solvers can be run on exactly the same QPs.
//!
//! The project's form is `min 0.5 x'Px + q'x  s.t.  A x + s = b`, `s` in the zero cone for the
//! first `n_eq` rows (equalities) and in the nonnegative cone for the rest (`A x <= b`). The
//! export writes it as `min 0.5 x'Px + q'x  s.t.  l <= A x <= u` with `l = u = b` on the equality
//! rows and `l = -inf`, `u = b` on the others. One file per instance:
//!
//! ```text
//! { "format": "cassie-qp-sequence/1", "name": "STAND", "n": 164, "m": 292, "n_eq": 68,
//!   "P_pattern": { "colptr": [..n+1], "rowval": [..] },   // upper triangle, CSC, 0-based
//!   "A_pattern": { "colptr": [..n+1], "rowval": [..] },   // m x n, CSC, 0-based
//!   "var_names": [..n], "row_names": [..m],
//!   "qps": [ { "P": [..], "q": [..n], "A": [..], "l": [..m], "u": [..m],
//!              "horizon_shift": false }, .. ] }              // in solve order
//! ```
//!
//! `P` is the upper triangle (diagonal included) in compressed sparse columns; `P` and `A` of a QP
//! are the nonzero values in the order of the instance's pattern, which is the same for every QP
//! of the sequence and so stored once. JSON has no infinity: `l` holds `null` for `-inf`.
//! `horizon_shift` says that the closed loop told its solver the horizon advanced by one node
//! before this solve (a warm-start hint; other solvers may ignore it).

use cassie_support::{QpStructure, QpValues};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The `format` tag of the files written here.
pub const FORMAT: &str = "cassie-qp-sequence/1";

#[derive(Serialize)]
struct Pattern<'a> {
    colptr: &'a [usize],
    rowval: &'a [usize],
}

#[derive(Serialize)]
struct ExportedQp<'a> {
    #[serde(rename = "P")]
    p: &'a [f64],
    q: &'a [f64],
    #[serde(rename = "A")]
    a: &'a [f64],
    /// `None` (JSON `null`) is `-inf`.
    l: Vec<Option<f64>>,
    u: &'a [f64],
    horizon_shift: bool,
}

#[derive(Serialize)]
struct Sequence<'a> {
    format: &'static str,
    name: &'a str,
    n: usize,
    m: usize,
    n_eq: usize,
    #[serde(rename = "P_pattern")]
    p_pattern: Pattern<'a>,
    #[serde(rename = "A_pattern")]
    a_pattern: Pattern<'a>,
    var_names: &'a [&'a str],
    row_names: &'a [&'a str],
    qps: Vec<ExportedQp<'a>>,
}

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("QP {index} of {name} does not fit its structure ({what})")]
    Shape {
        name: String,
        index: usize,
        what: &'static str,
    },
    #[error("{len} horizon-shift flags for {qps} QPs")]
    Shifts { len: usize, qps: usize },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The JSON text of `qps` (in solve order) on structure `s`; `horizon_shift[i]` is QP `i`'s hint
/// (pass `&[]` for none).
pub fn sequence_json(
    s: &QpStructure,
    qps: &[QpValues],
    horizon_shift: &[bool],
) -> Result<String, ExportError> {
    if !horizon_shift.is_empty() && horizon_shift.len() != qps.len() {
        return Err(ExportError::Shifts {
            len: horizon_shift.len(),
            qps: qps.len(),
        });
    }
    let mut out = Vec::with_capacity(qps.len());
    for (index, v) in qps.iter().enumerate() {
        let bad = |what| ExportError::Shape {
            name: s.name.to_string(),
            index,
            what,
        };
        if v.p.len() != s.p_nnz() {
            return Err(bad("P values"));
        }
        if v.a.len() != s.a_nnz() {
            return Err(bad("A values"));
        }
        if v.q.len() != s.n {
            return Err(bad("q length"));
        }
        if v.b.len() != s.m {
            return Err(bad("b length"));
        }
        let l = (0..s.m).map(|i| (i < s.n_eq).then_some(v.b[i])).collect();
        out.push(ExportedQp {
            p: &v.p,
            q: &v.q,
            a: &v.a,
            l,
            u: &v.b,
            horizon_shift: horizon_shift.get(index).copied().unwrap_or(false),
        });
    }
    let seq = Sequence {
        format: FORMAT,
        name: s.name,
        n: s.n,
        m: s.m,
        n_eq: s.n_eq,
        p_pattern: Pattern {
            colptr: s.p_colptr,
            rowval: s.p_rowval,
        },
        a_pattern: Pattern {
            colptr: s.a_colptr,
            rowval: s.a_rowval,
        },
        var_names: s.var_names,
        row_names: s.row_names,
        qps: out,
    };
    Ok(serde_json::to_string(&seq).expect("plain data serialises"))
}

/// Writes the sequence to `dir/<name>.json` (creating `dir`) and returns the path.
pub fn write_sequence(
    dir: &Path,
    s: &QpStructure,
    qps: &[QpValues],
    horizon_shift: &[bool],
) -> Result<PathBuf, ExportError> {
    let text = sequence_json(s, qps, horizon_shift)?;
    let path = dir.join(format!("{}.json", s.name));
    let io = |source| ExportError::Io {
        path: path.clone(),
        source,
    };
    std::fs::create_dir_all(dir).map_err(io)?;
    std::fs::write(&path, text).map_err(io)?;
    Ok(path)
}

/// One solver's results from a bench run, for the peers script: per-solve times (us, wall clock
/// around the solve call) and objectives in solve order.
pub struct ProjectRow<'a> {
    pub name: &'a str,
    pub us: &'a [f64],
    pub objective: &'a [f64],
    pub failures: usize,
}

/// Writes a bench run's own results beside its exported sequence, `dir/<name>.project.json`
/// (`tests/benches/peers/peers.py` reads them: its ratios divide by the row named
/// `generated active set, warm sequence` (and `..., cold`), and its objective reference is the
/// row `clarabel (in-place update)`).
pub fn write_project_results(
    dir: &Path,
    name: &str,
    rows: &[ProjectRow<'_>],
) -> Result<PathBuf, ExportError> {
    let rows: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| {
            serde_json::json!({
                "name": r.name,
                "us": r.us,
                "objective": r.objective,
                "failures": r.failures,
            })
        })
        .collect();
    let path = dir.join(format!("{name}.project.json"));
    let text = serde_json::json!({ "name": name, "solvers": rows }).to_string();
    std::fs::write(&path, text).map_err(|source| ExportError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// Runs `tests/benches/peers/peers.py` on exported sequences with the project venv's Python
/// (`root/.deps/venv`, or `python` when given), passing `extra` arguments first. Reports a
/// failure on stderr rather than panicking (the bench's own rows are already printed).
pub fn run_peers(root: &Path, python: Option<PathBuf>, extra: &[&str], sequences: &[PathBuf]) {
    let python = python.unwrap_or_else(|| root.join(".deps/venv/bin/python"));
    let script = root.join("tests/benches/peers/peers.py");
    println!(
        "\npeers: {} {} ({} sequences)",
        python.display(),
        script.display(),
        sequences.len()
    );
    let status = std::process::Command::new(&python)
        .arg(&script)
        .args(extra)
        .args(sequences)
        .status();
    match status {
        Ok(s) if s.success() => {}
        // peers.py exits 1 when a peer fails or misses the objective bound (its own rows are
        // printed all the same): the peer's result, not this bench's.
        Ok(s) if s.code() == Some(1) => eprintln!(
            "peers: a peer failed or missed the accuracy bound (the ACCURACY/STATUS lines \
             above); {} exited with {s}",
            script.display()
        ),
        Ok(s) => eprintln!("peers: {} exited with {s}", script.display()),
        Err(e) => eprintln!(
            "peers: cannot run {} ({e}); `cargo xtask setup` installs the venv",
            python.display()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // min 0.5 (x0^2 + x1^2) s.t. x0 + x1 = 1, x0 <= 0.25 (P upper triangle: diagonal only).
    static S: QpStructure = QpStructure {
        name: "TINY",
        n: 2,
        m: 2,
        n_eq: 1,
        p_colptr: &[0, 1, 2],
        p_rowval: &[0, 1],
        a_colptr: &[0, 2, 3],
        a_rowval: &[0, 1, 0],
        var_names: &["x0", "x1"],
        row_names: &["sum", "cap"],
        row_blocks: &[],
    };

    fn values() -> QpValues {
        QpValues {
            p: vec![1.0, 1.0],
            q: vec![0.0, 0.0],
            a: vec![1.0, 1.0, 1.0],
            b: vec![1.0, 0.25],
        }
    }

    #[test]
    fn two_sided_form_and_pattern() {
        let text = sequence_json(&S, &[values(), values()], &[false, true]).unwrap();
        let j: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(j["format"], FORMAT);
        assert_eq!(j["name"], "TINY");
        assert_eq!((j["n"].as_u64(), j["m"].as_u64()), (Some(2), Some(2)));
        assert_eq!(j["n_eq"], 1);
        assert_eq!(j["A_pattern"]["rowval"], serde_json::json!([0, 1, 0]));
        let qps = j["qps"].as_array().unwrap();
        assert_eq!(qps.len(), 2);
        // Equality row: l = u = b; inequality row: l = -inf (null), u = b.
        assert_eq!(qps[0]["l"], serde_json::json!([1.0, null]));
        assert_eq!(qps[0]["u"], serde_json::json!([1.0, 0.25]));
        assert_eq!(qps[1]["horizon_shift"], true);
        assert_eq!(qps[0]["P"], serde_json::json!([1.0, 1.0]));
    }

    #[test]
    fn shape_errors() {
        let mut v = values();
        v.b.pop();
        assert!(matches!(
            sequence_json(&S, &[values(), v], &[]),
            Err(ExportError::Shape { index: 1, .. })
        ));
        assert!(matches!(
            sequence_json(&S, &[values()], &[true, false]),
            Err(ExportError::Shifts { .. })
        ));
    }
}
