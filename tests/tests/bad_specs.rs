//! Malformed MPC specs get an error a person can act on (file:line:column, what was wrong, what is
//! allowed), and the spec parser never panics on user input.
//!
//! Each fixture in `tests/fixtures/bad_specs/` is `specs/mpc/stand.toml` or `step.toml` (as of
//! commit a04113b, frozen here so later edits of the real specs do not move the expected
//! locations) with one line replaced; line 1, a comment, names the defect. The expected line and
//! column are those of the offending key or value.

use cassie_codegen::spec::{MpcSpec, Source, check_spec_set, parse_mpc_spec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/bad_specs")
}

fn fixture(name: &str) -> Source {
    let path = fixture_dir().join(format!("{name}.toml"));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read fixture {}: {e}", path.display()));
    Source {
        name: format!("{name}.toml"),
        text,
    }
}

fn real_spec(file: &str) -> Source {
    let rel = format!("specs/mpc/{file}");
    let text = std::fs::read_to_string(root().join(&rel)).expect("read real spec");
    Source { name: rel, text }
}

/// One malformed spec and the first error it must produce.
struct Case {
    fixture: &'static str,
    line: usize,
    column: usize,
    /// Substring of the message.
    message: &'static str,
    /// Substring of `expected` (the help line); `None` where the message itself says what is
    /// allowed (errors from the TOML/serde layer carry no separate help).
    expected: Option<&'static str>,
}

const fn case(
    fixture: &'static str,
    line: usize,
    column: usize,
    message: &'static str,
    expected: Option<&'static str>,
) -> Case {
    Case {
        fixture,
        line,
        column,
        message,
        expected,
    }
}

const CASES: &[Case] = &[
    // Unknown keys: the serde layer lists the allowed keys in the message.
    case(
        "unknown_top_key",
        7,
        1,
        "unknown field `colour`, expected one of `name`, `model`",
        None,
    ),
    case(
        "unknown_nested_key",
        17,
        1,
        "unknown field `dt_ms`, expected one of `steps`, `step_period_s`, `dt_s`",
        None,
    ),
    case(
        "wrong_type",
        16,
        8,
        "invalid type: string \"0.1\", expected f64",
        None,
    ),
    // A missing key is reported at the table that should hold it (`[horizon]`, line 13).
    case("missing_key", 13, 1, "missing field `dt_s`", None),
    case(
        "negative_weight",
        28,
        24,
        "costs.cop_slack.weight = -1 is out of range",
        Some("a number in [0, 1000000000]"),
    ),
    case(
        "dt_zero",
        16,
        8,
        "dt_s = 0 is out of range",
        Some("a number in (0, 1]"),
    ),
    case(
        "period_not_multiple",
        15,
        17,
        "is not a whole number of nodes",
        Some("integer multiple (>= 1) of dt_s"),
    ),
    case(
        "steps_zero",
        14,
        9,
        "steps = 0 is out of range",
        Some("an integer in [1, 20]"),
    ),
    case(
        "steps_fifty",
        14,
        9,
        "steps = 50 is out of range",
        Some("an integer in [1, 20]"),
    ),
    case(
        "unknown_variant_kind",
        19,
        8,
        "unknown variant kind `walk`",
        Some("\"stand\" or \"step\""),
    ),
    case(
        "stand_with_stance",
        20,
        10,
        "`stance` is only valid for kind = \"step\"",
        Some("no such key in a stand variant"),
    ),
    case(
        "phase_out_of_range",
        21,
        25,
        "phase node 4 is outside the step",
        Some("an integer in [0, 3]"),
    ),
    case(
        "duplicate_phase",
        21,
        22,
        "phase node 1 listed twice",
        Some("each phase at most once"),
    ),
    case(
        "unknown_slack_nodes",
        39,
        51,
        "unknown slack_nodes `some`",
        Some("\"all\", \"current_step\" or \"none\""),
    ),
    case(
        "step_only_key_in_stand",
        31,
        15,
        "`costs.step_length` is only valid for kind = \"step\"",
        Some("remove it from a stand spec"),
    ),
    case(
        "max_obstacles_nine",
        38,
        31,
        "max_obstacles = 9 is out of range",
        Some("an integer in [0, 8]"),
    ),
    // `dt_s = 0.1.2`: the second `.` (column 11) is where the float stops parsing.
    case("syntax_error", 16, 11, "invalid float", None),
    case(
        "nan_weight",
        26,
        27,
        "costs.cop_tracking.weight = NaN is out of range",
        Some("a number in [0, 1000000000]"),
    ),
    case("empty", 1, 1, "missing field `name`", None),
    case(
        "stand_current_step_slack",
        36,
        51,
        "a stand MPC needs CoP slack on every node",
        Some("slack_nodes = \"all\" for kind = \"stand\""),
    ),
    case(
        "unknown_model_kind",
        9,
        8,
        "unknown model kind `spring_mass`",
        Some("`lipm`"),
    ),
    case(
        "unknown_stance_side",
        20,
        19,
        "unknown stance side `middle`",
        Some("\"left\" or \"right\""),
    ),
    case(
        "unknown_discretization",
        12,
        18,
        "unknown discretization `rk4`",
        Some("\"euler\" (paper) or \"exact\""),
    ),
    case(
        "u_off_out_of_range",
        36,
        23,
        "constraints.cop_box.u_off_m = [0.05, 1.5] has an entry out of range",
        Some("each in [0, 1]"),
    ),
];

/// Fixtures not in `CASES` (checked by their own tests).
const OTHER_FIXTURES: &[&str] = &["tiny_dt"];

fn parse_no_panic(src: &Source) -> Result<MpcSpec, cassie_codegen::spec::SpecErrors> {
    catch_unwind(AssertUnwindSafe(|| parse_mpc_spec(src)))
        .unwrap_or_else(|_| panic!("parse_mpc_spec panicked on {}", src.name))
}

#[test]
fn every_fixture_is_covered() {
    let mut on_disk: Vec<String> = std::fs::read_dir(fixture_dir())
        .expect("fixture dir")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .map(|n| n.trim_end_matches(".toml").to_string())
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = CASES
        .iter()
        .map(|c| c.fixture.to_string())
        .chain(OTHER_FIXTURES.iter().map(|s| s.to_string()))
        .collect();
    listed.sort();
    assert_eq!(on_disk, listed, "fixtures on disk vs. cases in this test");
    assert!(CASES.len() >= 14);
}

#[test]
fn bad_specs_report_located_actionable_errors() {
    let mut failures = Vec::new();
    for c in CASES {
        let src = fixture(c.fixture);
        let errs = match parse_no_panic(&src) {
            Ok(_) => {
                failures.push(format!("{}: parsed OK, expected an error", c.fixture));
                continue;
            }
            Err(e) => e,
        };
        let Some(first) = errs.errors.first() else {
            failures.push(format!("{}: Err with no errors", c.fixture));
            continue;
        };
        let shown = first.to_string();
        let loc = format!("{}.toml:{}:{}: ", c.fixture, c.line, c.column);
        let ok_loc = shown.starts_with(&loc)
            && (first.line, first.column) == (c.line, c.column)
            && first.file == format!("{}.toml", c.fixture);
        let ok_msg = first.message.contains(c.message) && shown.contains(c.message);
        let ok_help = match c.expected {
            None => true,
            Some(x) => first.expected.as_deref().is_some_and(|e| e.contains(x)),
        };
        if !(ok_loc && ok_msg && ok_help) {
            failures.push(format!(
                "{}: got `{shown}` (expected: {:?}); want `{loc}...{}...` with help containing {:?}",
                c.fixture, first.expected, c.message, c.expected
            ));
        }
        // The aggregate message lists every error, each with its location.
        let all = errs.to_string();
        assert!(
            all.contains(&shown),
            "{}: SpecErrors display lacks the first error",
            c.fixture
        );
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

/// `dt_s = 1e-300` is inside the allowed range (0, 1], so validation goes on to compute
/// `nodes_per_step = round(step_period_s / dt_s)` = 4e299, saturated to `usize::MAX` by `as`,
/// and then `steps * nodes_per_step` overflows: a panic (debug) or a wrapped, bogus horizon
/// (release) on user input. It must instead be reported as a too-long horizon. The same happens
/// with an out-of-range `step_period_s = 1e300` (its range error is recorded, then the ratio is
/// still used), which the mutation test found.
#[test]
fn huge_step_ratio_is_an_error_not_a_panic() {
    let tiny_dt = fixture("tiny_dt");
    let huge_period = Source {
        name: "huge_period.toml".into(),
        text: tiny_dt
            .text
            .replacen("dt_s = 1e-300", "dt_s = 0.1", 1)
            .replacen("step_period_s = 0.4", "step_period_s = 1e300", 1),
    };
    assert_ne!(huge_period.text, tiny_dt.text);
    let mut bugs = Vec::new();
    for src in [tiny_dt, huge_period] {
        match catch_unwind(AssertUnwindSafe(|| parse_mpc_spec(&src))) {
            Err(p) => bugs.push(format!("{}: panicked ({})", src.name, panic_message(&*p))),
            Ok(Ok(_)) => bugs.push(format!(
                "{}: a ~1e300-interval horizon was accepted",
                src.name
            )),
            Ok(Err(e)) => assert!(
                e.errors[0]
                    .to_string()
                    .starts_with(&format!("{}:", src.name)),
                "unlocated error: {}",
                e.errors[0]
            ),
        }
    }
    assert!(
        bugs.is_empty(),
        "BUG in codegen/src/spec.rs (`steps * nodes_per_step` after a saturating `as usize` \
         cast of step_period_s / dt_s):\n{}",
        bugs.join("\n")
    );
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "<non-string panic>".into())
}

/// Tokens spliced into specs by the mutation test: TOML punctuation, extreme and non-finite
/// numbers, multi-byte characters (span/column arithmetic), and valid-looking keys.
const TOKENS: &[&str] = &[
    "0",
    "-1",
    "1e308",
    "1e309",
    "-0.0",
    "nan",
    "inf",
    "-inf",
    "99999999999999999999",
    "9223372036854775807",
    "-9223372036854775808",
    "0.0000001",
    "\"",
    "'",
    "[",
    "]",
    "{",
    "}",
    "=",
    ",",
    "\n",
    "#",
    "\t",
    "é",
    "€",
    "🦀",
    "\u{0}",
    "\r\n",
    "[[",
    "]]",
    "true",
    "\"left\"",
    "\"right\"",
    "\"step\"",
    "\"stand\"",
    "[]",
    "{}",
    "kind = \"step\"\n",
    "stance = [\"left\"]\n",
    "phase_nodes = [0, 3]\n",
    "steps = 20\n",
    "[variant]\n",
    "[costs]\n",
    "step_length = { weight = [1.0, 2.0] }\n",
    "cross_step = { min_width_m = 0.1 }\n",
];

fn char_boundary(s: &str, mut i: usize) -> usize {
    i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn mutate(text: &str, rng: &mut ChaCha8Rng) -> String {
    let mut s = text.to_string();
    for _ in 0..rng.random_range(1..=3) {
        let len = s.len();
        let at = char_boundary(&s, rng.random_range(0..=len));
        match rng.random_range(0..8) {
            0 => s.truncate(at),
            1 => {
                let end = char_boundary(&s, at + rng.random_range(1..24));
                s.replace_range(at..end, "");
            }
            2 | 3 => {
                let t = TOKENS[rng.random_range(0..TOKENS.len())];
                s.insert_str(at, t);
            }
            4 => {
                // Replace one character by a token.
                let end = char_boundary(&s, at + 1);
                let end = if end == at && at < s.len() {
                    at + s[at..].chars().next().map_or(0, char::len_utf8)
                } else {
                    end
                };
                let t = TOKENS[rng.random_range(0..TOKENS.len())];
                s.replace_range(at..end, t);
            }
            5 => {
                // Duplicate or drop a line.
                let lines: Vec<&str> = s.split('\n').collect();
                let i = rng.random_range(0..lines.len());
                let mut out: Vec<&str> = lines.clone();
                if rng.random_bool(0.5) {
                    out.insert(i, lines[i]);
                } else {
                    out.remove(i);
                }
                s = out.join("\n");
            }
            6 => {
                // Raw byte flip, made valid UTF-8 again the way a lossy reader would.
                let mut b = s.clone().into_bytes();
                if !b.is_empty() {
                    let i = rng.random_range(0..b.len());
                    b[i] ^= 1 << rng.random_range(0..8);
                }
                s = String::from_utf8_lossy(&b).into_owned();
            }
            _ => {
                // Replace the next number with an extreme one.
                if let Some(off) = s[at..].find(|c: char| c.is_ascii_digit()) {
                    let start = at + off;
                    let end = s[start..]
                        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e'))
                        .map_or(s.len(), |e| start + e);
                    let t = ["0", "-3", "1e-9", "1e300", "4294967296", "nan", "0.3333"]
                        [rng.random_range(0..7)];
                    s.replace_range(start..end, t);
                }
            }
        }
    }
    s
}

/// 200 seeded mutations of every fixture and of both real specs: parsing (and rendering the
/// resulting errors, which slices the source by span) must never panic.
#[test]
fn parser_never_panics_on_mutated_specs() {
    // `tiny_dt` is left out: it panics unmutated (see `tiny_dt_is_an_error_not_a_panic`), and
    // its mutants would drown any other finding.
    let mut seeds: Vec<Source> = CASES.iter().map(|c| fixture(c.fixture)).collect();
    seeds.push(real_spec("stand.toml"));
    seeds.push(real_spec("step.toml"));
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_ba5e);
    let mut panics: Vec<String> = Vec::new();
    let mut n_ok = 0;
    let mut n_err = 0;
    for seed in &seeds {
        for i in 0..200 {
            let text = mutate(&seed.text, &mut rng);
            let src = Source {
                name: format!("{}#{i}", seed.name),
                text,
            };
            let r = catch_unwind(AssertUnwindSafe(|| match parse_mpc_spec(&src) {
                Ok(_) => true,
                Err(e) => {
                    // Display, per-error locations and the miette rendering must hold up too.
                    let _ = e.to_string();
                    for x in &e.errors {
                        assert!(x.line >= 1 && x.column >= 1);
                    }
                    let _ = cassie_codegen::render(&e);
                    false
                }
            }));
            match r {
                Ok(true) => n_ok += 1,
                Ok(false) => n_err += 1,
                Err(p) => panics.push(format!(
                    "{}: {} -- input:\n{}\n",
                    src.name,
                    panic_message(&*p),
                    src.text
                )),
            }
        }
    }
    assert!(
        panics.is_empty(),
        "{} of {} mutated specs panicked; first:\n{}",
        panics.len(),
        n_ok + n_err + panics.len(),
        panics
            .iter()
            .take(2)
            .cloned()
            .collect::<Vec<_>>()
            .join("\n")
    );
    // The mutations must exercise both outcomes (otherwise the test tests nothing).
    assert!(n_err > 1000, "only {n_err} mutated specs were rejected");
    assert!(n_ok > 10, "only {n_ok} mutated specs parsed");
}

#[test]
fn real_specs_parse_and_agree() {
    let stand_src = real_spec("stand.toml");
    let step_src = real_spec("step.toml");
    let stand = parse_mpc_spec(&stand_src).expect("stand.toml parses");
    let step = parse_mpc_spec(&step_src).expect("step.toml parses");
    assert_eq!((stand.name.as_str(), step.name.as_str()), ("stand", "step"));
    assert_eq!(stand.intervals(), 16);
    assert_eq!(step.intervals(), 16);
    check_spec_set(&[(stand, stand_src), (step, step_src)]).expect("real specs agree");
}

#[test]
fn spec_set_rejects_mismatched_horizons() {
    let stand_src = real_spec("stand.toml");
    let stand = parse_mpc_spec(&stand_src).unwrap();
    let step_text = real_spec("step.toml").text;
    let variants = [
        (
            "steps = 4\n",
            "steps = 3\n",
            "horizon/model differ from the stand spec",
        ),
        (
            "dt_s = 0.1\n",
            "dt_s = 0.05\n",
            "horizon/model differ from the stand spec",
        ),
        (
            "com_height_m = 0.9\n",
            "com_height_m = 1.0\n",
            "horizon/model differ from the stand spec",
        ),
        (
            "avoidance = { max_obstacles = 2 }",
            "avoidance = { max_obstacles = 1 }",
            "max_obstacles 1 differs from the stand spec's 2",
        ),
    ];
    let mut variants = variants.to_vec();
    for (a, b) in [
        ("discretization = \"exact\"", "discretization = \"euler\""),
        ("discretization = \"euler\"", "discretization = \"exact\""),
    ] {
        if step_text.contains(a) {
            variants.push((a, b, "horizon/model differ from the stand spec"));
        }
    }
    assert_eq!(variants.len(), 5, "step.toml states no discretization");
    // The error is located at the step spec's `[horizon]` table.
    let horizon_line = step_text
        .lines()
        .position(|l| l.trim() == "[horizon]")
        .expect("[horizon] in step.toml")
        + 1;
    let at = format!("specs/mpc/step.toml:{horizon_line}:1: ");
    for (from, to, message) in variants {
        assert!(
            step_text.contains(from),
            "step.toml no longer contains {from:?}"
        );
        let src = Source {
            name: "specs/mpc/step.toml".into(),
            text: step_text.replacen(from, to, 1),
        };
        let step = parse_mpc_spec(&src).unwrap_or_else(|e| panic!("{to:?}: {e}"));
        let err = check_spec_set(&[(stand.clone(), stand_src.clone()), (step, src)])
            .expect_err(&format!("a step spec with {to:?} must be rejected"));
        let first = &err.errors[0];
        assert!(
            first.message.contains(message),
            "{to:?}: got `{first}`, want {message:?}"
        );
        assert!(
            first.to_string().starts_with(&at),
            "{to:?}: got `{first}`, want it at {at}"
        );
        assert!(first.expected.is_some());
    }
    // Two stand specs and no step spec.
    let err = check_spec_set(&[
        (stand.clone(), stand_src.clone()),
        (stand.clone(), stand_src.clone()),
    ])
    .expect_err("two stand specs must be rejected");
    assert!(
        err.errors[0]
            .message
            .contains("found 2 stand and 0 step MPC specs"),
        "{}",
        err.errors[0]
    );
}
