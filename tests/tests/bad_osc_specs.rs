//! Malformed OSC specs get an error a person can act on (file:line:column, what was wrong, what is
//! allowed), and the OSC spec parser never panics on user input.
//!
//! Each fixture in `tests/fixtures/bad_osc_specs/` is `specs/osc/osc.toml` (as of commit d22dbf9,
//! frozen here so later edits of the real spec do not move the expected locations) with one line
//! replaced or removed; line 1, a comment, names the defect. The expected line and column are
//! those of the offending key or value. The fixtures are checked against the workspace's robot
//! specs (`robot` and `rigid_joints` name things in them), as the generator checks them.

mod common;

use cassie_codegen::osc::OscSpec;
use cassie_codegen::robot::RobotSpec;
use cassie_support::diag::{LocatedErrors, SourceFile};
use common::{Case, Fixtures, case, root};
use std::sync::OnceLock;

const FIXTURES: Fixtures = Fixtures::new("bad_osc_specs", CASES, OTHER_FIXTURES);

/// The workspace's robot specs, keyed by file stem.
fn robots() -> &'static [(String, RobotSpec)] {
    static ROBOTS: OnceLock<Vec<(String, RobotSpec)>> = OnceLock::new();
    ROBOTS.get_or_init(|| cassie_codegen::load_robot_specs(&root()).expect("robot specs load"))
}

fn parse(src: &SourceFile) -> Result<OscSpec, LocatedErrors> {
    OscSpec::parse_with_robots(src, robots()).map(|(spec, _)| spec)
}

fn parse_no_panic(src: &SourceFile) -> Result<OscSpec, LocatedErrors> {
    common::parse_no_panic("OscSpec::parse_with_robots", src, parse)
}

fn real_spec() -> SourceFile {
    common::real_file("specs/osc/osc.toml")
}

/// Malformed OSC specs and the first error each must produce.
const CASES: &[Case] = &[
    // The TOML/serde layer: syntax, unknown keys (listing the allowed ones), types, shapes.
    // `friction = 0.7.5`: the second `.` (column 15) is where the float stops parsing.
    case("syntax_error", 23, 15, "invalid float", None),
    case("empty", 1, 1, "missing field `name`", None),
    case(
        "unknown_top_key",
        10,
        1,
        "unknown field `colour`, expected one of `name`, `robot`",
        None,
    ),
    case(
        "unknown_nested_key",
        23,
        1,
        "unknown field `friction_coefficient`, expected one of `friction`",
        None,
    ),
    case(
        "wrong_type",
        49,
        6,
        "invalid type: string \"150.0\", expected f64",
        None,
    ),
    // A missing key is reported at the table that should hold it (`[contact]`, line 21).
    case("missing_key", 21, 1, "missing field `ramp_s`", None),
    case(
        "short_array",
        42,
        10,
        "invalid length 2, expected an array of length 3",
        None,
    ),
    // Ranges: every number finite and in its interval, the interval as the help.
    case(
        "negative_weight",
        64,
        10,
        "tasks.swing.weight = -5000 is out of range",
        Some("a number in [0, 1000000000]"),
    ),
    case(
        "nan_gain",
        54,
        14,
        "tasks.pelvis_orientation.kp[1] = NaN is out of range",
        Some("a number in [0, 1000000]"),
    ),
    case(
        "infinite_gain",
        44,
        19,
        "tasks.com.kd[2] = inf is out of range",
        Some("a number in [0, 10000]"),
    ),
    case(
        "friction_out_of_range",
        23,
        12,
        "contact.friction = 7.5 is out of range",
        Some("a number in [0, 2]"),
    ),
    case(
        "min_above_max_normal_force",
        30,
        20,
        "contact.min_normal_force = 500 is not below contact.max_normal_force = 450",
        Some("min_normal_force < max_normal_force"),
    ),
    case(
        "negative_ramp",
        35,
        10,
        "contact.ramp_s = -0.03 is out of range",
        Some("a number in [0, 1]"),
    ),
    case(
        "zero_regularization",
        79,
        14,
        "regularization.loop_force = 0 is out of range",
        Some("a number in (0, 1000]"),
    ),
    case(
        "huge_apex",
        18,
        17,
        "swing_trajectory.apex_height_m = 6 is out of range",
        Some("a number in [0, 1]"),
    ),
    // Names: the module name, and the names that refer to the robot spec.
    case(
        "bad_name",
        8,
        8,
        "name `OSC-1` is not a valid module name",
        Some("lower_snake_case"),
    ),
    case(
        "unknown_robot",
        9,
        9,
        "unknown robot `digit`",
        Some("the name of a robot spec in specs/robot/: `cassie`"),
    ),
    case(
        "unknown_rigid_joint",
        13,
        30,
        "robot `cassie` has no joint `right-knee-spring`",
        Some("a spring joint of robot `cassie`: `left-shin`, `right-shin`"),
    ),
    case(
        "rigid_joint_not_spring",
        13,
        30,
        "joint `right-knee` of robot `cassie` is not a spring joint",
        Some("a spring joint of robot `cassie`: `left-shin`, `right-shin`"),
    ),
    case(
        "duplicate_rigid_joint",
        13,
        30,
        "rigid joint `left-shin` listed twice",
        Some("each joint at most once"),
    ),
];

/// Fixtures not in `CASES` (checked by their own tests).
const OTHER_FIXTURES: &[&str] = &[];

#[test]
fn every_fixture_is_covered() {
    FIXTURES.assert_every_fixture_is_covered(12);
}

#[test]
fn bad_osc_specs_report_located_actionable_errors() {
    // One defect, one error: a bad value must not also be reported as something else.
    FIXTURES.assert_located_actionable_errors(parse_no_panic, common::one_error_per_defect);
}

/// The robot names are checked only against robot specs: on its own, a spec naming an unknown
/// robot or joint parses (the generator always checks with the robots).
#[test]
fn robot_names_need_the_robot_specs() {
    for name in [
        "unknown_robot",
        "unknown_rigid_joint",
        "rigid_joint_not_spring",
        "duplicate_rigid_joint",
    ] {
        let src = FIXTURES.load(name);
        assert!(
            OscSpec::parse(&src).is_ok(),
            "{name}: {:?}",
            OscSpec::parse(&src)
        );
    }
}

#[test]
fn real_spec_parses_with_its_robot() {
    let (spec, robot) = OscSpec::parse_with_robots(&real_spec(), robots()).expect("osc.toml");
    assert_eq!((spec.name.as_str(), robot.name.as_str()), ("osc", "cassie"));
    assert_eq!(spec.rigid_joints, ["left-shin", "right-shin"]);
    assert_eq!(spec.tasks.com.weight, [3000.0, 3000.0, 0.0]);
    assert_eq!(spec.contact.min_normal_force, 20.0);
    assert_eq!(OscSpec::parse(&real_spec()).expect("osc.toml alone"), spec);
}

/// The generator reports a bad OSC spec as `CodegenError::Osc`, located in `specs/osc/`: a
/// workspace copy (MPC and robot specs) whose OSC spec names an unknown robot.
#[test]
fn generator_reports_located_osc_errors() {
    let guard = tempfile::Builder::new()
        .prefix("bad_osc_specs-")
        .tempdir()
        .expect("temp dir");
    let tmp = guard.path();
    for dir in ["specs/mpc", "specs/robot", "specs/osc"] {
        std::fs::create_dir_all(tmp.join(dir)).expect("temp dir");
    }
    for f in [
        "specs/mpc/stand.toml",
        "specs/mpc/step.toml",
        "specs/robot/cassie.toml",
    ] {
        std::fs::copy(root().join(f), tmp.join(f)).expect("copy spec");
    }
    let bad = FIXTURES.load("unknown_robot");
    std::fs::write(tmp.join("specs/osc/osc.toml"), &bad.text).expect("write OSC spec");
    let result = cassie_codegen::generate(tmp);
    match result {
        Err(cassie_codegen::CodegenError::Osc(e)) => {
            let first = &e.errors[0];
            assert_eq!(
                (first.file.as_str(), first.line, first.column),
                ("specs/osc/osc.toml", 9, 9),
                "{first}"
            );
            assert!(first.message.contains("unknown robot `digit`"), "{first}");
        }
        Err(e) => panic!("want CodegenError::Osc, got {e}"),
        Ok(_) => panic!("an OSC spec naming an unknown robot generated code"),
    }
}

/// Tokens spliced into specs by the mutation test after `common::tokens`' (TOML punctuation,
/// extreme and non-finite numbers, multi-byte characters): valid-looking values and keys.
const OSC_TOKENS: &[&str] = &[
    "\"left-shin\"",
    "\"right-knee\"",
    "\"cassie\"",
    "[1.0, 2.0, 3.0]",
    "[1.0, 2.0]",
    "rigid_joints = []\n",
    "rigid_joints = [\"left-shin\", \"left-shin\"]\n",
    "robot = \"osc\"\n",
    "[tasks.com]\n",
    "[contact]\n",
    "weight = 1.0\n",
    "kp = [1.0, 2.0, 3.0]\n",
];

/// Replacements for a number in the mutation test.
const EXTREMES: &[&str] = &["0", "-3", "1e-9", "1e300", "4294967296", "nan", "0.3333"];

/// 200 seeded mutations of every fixture and of the real spec: parsing with the robot specs
/// (and rendering the resulting errors, which slices the source by span) must never panic.
#[test]
fn parser_never_panics_on_mutated_osc_specs() {
    let mut seeds: Vec<SourceFile> = CASES.iter().map(|c| FIXTURES.load(c.fixture)).collect();
    seeds.push(real_spec());
    let tokens = common::tokens(&[], OSC_TOKENS);
    let outcomes = common::assert_mutants_never_panic(
        "OSC specs",
        &seeds,
        0x05c5_eed5,
        &tokens,
        EXTREMES,
        |src| common::parsed_or_sound_error(parse(src)),
    );
    let n_ok = outcomes.iter().filter(|&&parsed| parsed).count();
    let n_err = outcomes.len() - n_ok;
    // The mutations must exercise both outcomes (otherwise the test tests nothing).
    assert!(n_err > 1000, "only {n_err} mutated specs were rejected");
    assert!(n_ok > 10, "only {n_ok} mutated specs parsed");
}
