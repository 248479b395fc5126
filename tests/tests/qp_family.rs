//! The `qp-family` tool's library: every public benchmark instance is solved by the
//! structure-specialised solver to the 1e-6 bounds against Clarabel, and malformed family files
//! get typed errors naming the file.

use cassie_tests::qp_family::{self, FamilyError};
use std::path::{Path, PathBuf};

fn bench_dir() -> PathBuf {
    qp_family::default_benchmark_dir(&Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
}

/// A fresh directory, removed when the guard drops.
fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("cassie-qpfam-{name}-"))
        .tempdir()
        .unwrap()
}

#[test]
fn every_benchmark_instance_meets_the_accuracy_bounds() {
    let families = qp_family::load(&[bench_dir()]).unwrap();
    let names: Vec<&str> = families.iter().map(|(f, _)| f.as_str()).collect();
    assert_eq!(names, ["LIPMWALK", "WHLIPBAL"]);
    assert!(families.iter().all(|(_, v)| v.len() == 15));
    let (table, ok) = qp_family::run(&[bench_dir()], 1).unwrap();
    assert!(ok, "{table}");
    assert_eq!(table.matches(" solved ").count(), 30, "{table}");
}

#[test]
fn malformed_family_files_get_typed_errors() {
    let d_tmp = temp_dir("bad");
    let d = d_tmp.path();
    let json = |name: &str, body: &str| {
        let p = d.join(name);
        std::fs::write(&p, body).unwrap();
        p
    };
    let not_json = json("broken.json", "{ \"name\": ");
    assert!(
        matches!(qp_family::load(std::slice::from_ref(&not_json)), Err(FamilyError::Json { path, .. }) if path == not_json)
    );
    let bad_p = json(
        "badp.json",
        r#"{"name": "T0", "P": [[1.0]], "q": [0.0, 0.0], "G": [[1.0, 0.0]], "h": [1.0]}"#,
    );
    let e = qp_family::load(&[bad_p]).unwrap_err();
    assert!(
        matches!(e, FamilyError::Shape { .. }) && e.to_string().contains("P must be 2 x 2"),
        "{e}"
    );
    let ok1 = json(
        "T1.json",
        r#"{"name": "T1", "P": [[1.0]], "q": [0.0], "G": [[1.0]], "h": [1.0]}"#,
    );
    let other = json(
        "T2.json",
        r#"{"name": "T2", "P": [[1.0, 0.0], [0.0, 1.0]], "q": [0.0, 0.0], "G": [[1.0, 0.0]], "h": [1.0]}"#,
    );
    let e = qp_family::load(&[ok1, other]).unwrap_err();
    assert!(
        e.to_string()
            .contains("dimensions differ from the rest of family T"),
        "{e}"
    );
    let empty_tmp = temp_dir("empty");
    let empty = empty_tmp.path();
    assert!(matches!(
        qp_family::load(&[empty.to_path_buf()]),
        Err(FamilyError::Empty(_))
    ));
    let missing = d.join("missing.json");
    assert!(matches!(
        qp_family::load(&[missing]),
        Err(FamilyError::Io { .. })
    ));
}

/// `--json` carries each instance's solution: the objective it reports is the one its `x` gives,
/// and agrees with Clarabel's to the tool's 1e-6 bound.
#[test]
fn json_records_carry_checkable_solutions() {
    let one = bench_dir().join("LIPMWALK0.json");
    let (text, ok) = qp_family::run_json(std::slice::from_ref(&one), 1).unwrap();
    assert!(ok, "{text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let records = v.as_array().unwrap();
    assert_eq!(records.len(), 1);
    let r = &records[0];
    assert_eq!(r["name"], "LIPMWALK0");
    assert_eq!(r["status"], "solved");
    let inst = &qp_family::load(&[one]).unwrap()[0].1[0];
    let x: Vec<f64> = r["x"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(x.len(), inst.q.len());
    let px = |i: usize| (0..x.len()).map(|j| inst.p[i][j] * x[j]).sum::<f64>();
    let f: f64 = (0..x.len())
        .map(|i| 0.5 * x[i] * px(i) + inst.q[i] * x[i])
        .sum();
    let reported = r["objective"].as_f64().unwrap();
    // The same arithmetic in another order: rounding only.
    assert!(
        (f - reported).abs() <= 1e-9 * f.abs().max(1.0),
        "{f} vs {reported}"
    );
    let fc = r["clarabel_objective"].as_f64().unwrap();
    assert!((f - fc).abs() <= 1e-6 * fc.abs().max(1.0));
    assert!(r["iterations"].as_u64().unwrap() >= 1);
    assert!(r["generated_us"].as_f64().unwrap() > 0.0);
}
