//! The MJCF importer: the committed reduced spec is what the recipe produces today, the spec is
//! a faithful reduction (masses conserved), and bad recipes or MJCF get located, typed errors.

use cassie_codegen::robot::mjcf::{ImportError, import};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

const RECIPE: &str = "specs/robot/cassie.import.toml";

#[test]
fn committed_robot_spec_is_what_the_importer_writes() {
    let (spec, text, output) = import(&root(), RECIPE).expect("import succeeds");
    assert_eq!(output, "specs/robot/cassie.toml");
    let committed = std::fs::read_to_string(root().join(&output)).expect("committed spec");
    assert!(
        committed == text,
        "{output} is stale: run `cargo run -p cassie-codegen --bin cassie-codegen -- import {RECIPE}`"
    );
    // Lumping moves mass, never loses it: 33.312 kg is the full model's total (its README).
    let total: f64 = spec.body.iter().map(|b| b.mass).sum();
    assert!((total - 33.312).abs() < 1e-3, "total mass {total}");
    assert_eq!(spec.nv(), 20);
    assert_eq!(spec.distance.len(), 2);
    for d in &spec.distance {
        assert!(
            (d.length - 0.5012).abs() < 1e-12,
            "{}: length {}",
            d.name,
            d.length
        );
    }
    // The foot cranks' damping (1 N m s/rad each) is reflected onto the feet: the plantar
    // linkage is close to a parallelogram, so the velocity ratio is close to 1 and the foot's
    // damping close to 1 + 1.
    for side in ["left", "right"] {
        let foot = spec
            .body
            .iter()
            .filter_map(|b| b.joint.as_ref())
            .find(|j| j.name == format!("{side}-foot"))
            .expect("foot joint");
        let ratio_sq = foot.damping - 1.0;
        assert!(
            (0.98..1.04).contains(&ratio_sq),
            "{side}: damping {}",
            foot.damping
        );
        assert!(
            foot.notes
                .iter()
                .any(|n| n.contains(&format!("{side}-foot-crank"))),
            "{:?}",
            foot.notes
        );
    }
}

/// Writes a recipe (and optionally an MJCF) into a scratch workspace and imports it.
fn import_variant(
    name: &str,
    recipe_edit: impl Fn(&str) -> String,
    mjcf: Option<&str>,
) -> ImportError {
    let dir = root().join("target/tmp/robot_import").join(name);
    std::fs::create_dir_all(dir.join("specs/robot")).expect("scratch dir");
    let recipe = std::fs::read_to_string(root().join(RECIPE)).expect("recipe");
    let mut recipe = recipe.replace(
        "mjcf = \"assets/agility_cassie/cassie.xml\"",
        &format!(
            "mjcf = \"{}\"",
            if mjcf.is_some() {
                "model.xml".to_string()
            } else {
                root()
                    .join("assets/agility_cassie/cassie.xml")
                    .display()
                    .to_string()
            }
        ),
    );
    recipe = recipe_edit(&recipe);
    std::fs::write(dir.join(RECIPE), recipe).expect("write recipe");
    if let Some(m) = mjcf {
        std::fs::write(dir.join("model.xml"), m).expect("write mjcf");
    }
    match import(&dir, RECIPE) {
        Ok(_) => panic!("{name}: import should fail"),
        Err(e) => e,
    }
}

#[test]
fn every_joint_must_be_accounted_for() {
    let e = import_variant("unlisted", |r| r.replace("\"left-foot-crank\", ", ""), None);
    let msg = e.to_string();
    assert!(matches!(e, ImportError::Model { .. }), "{msg}");
    assert!(
        msg.contains("left-foot-crank") && msg.contains("neither kept"),
        "{msg}"
    );
}

#[test]
fn unknown_joint_and_dropped_loop_are_reported() {
    let e = import_variant(
        "unknown",
        |r| r.replace("\"left-hip-roll\",", "\"left-hip-rol\","),
        None,
    );
    assert!(e.to_string().contains("`left-hip-rol`"), "{e}");
    let e = import_variant(
        "undropped",
        |r| {
            r.replace(
                "drop_equalities = [\"left-plantar-rod\", \"right-plantar-rod\"]",
                "drop_equalities = []",
            )
        },
        None,
    );
    assert!(
        e.to_string()
            .contains("neither a distance loop nor in drop_equalities"),
        "{e}"
    );
}

#[test]
fn malformed_mjcf_gets_a_location() {
    let bad = "<mujoco>\n  <worldbody>\n    <body name=\"a\">\n  </worldbody>\n</mujoco>\n";
    let e = import_variant("malformed", |r| r.to_string(), Some(bad));
    let ImportError::Mjcf { line, .. } = e else {
        panic!("expected an MJCF error, got {e}");
    };
    assert!(line >= 3, "line {line}");
    let no_inertial = "<mujoco>\n <worldbody>\n  <body name=\"p\">\n   <freejoint/>\n  </body>\n </worldbody>\n</mujoco>\n";
    let e = import_variant("no_inertial", |r| r.to_string(), Some(no_inertial));
    assert!(
        matches!(&e, ImportError::Mjcf { line: 3, .. }) && e.to_string().contains("no <inertial>"),
        "{e}"
    );
    let nan = "<mujoco>\n <worldbody>\n  <body name=\"p\" pos=\"0 nan 0\">\n   <inertial mass=\"1\" diaginertia=\"1 1 1\"/>\n   <freejoint/>\n  </body>\n </worldbody>\n</mujoco>\n";
    let e = import_variant("nan", |r| r.to_string(), Some(nan));
    assert!(e.to_string().contains("not a finite number"), "{e}");
}

#[test]
fn reflected_damping_needs_a_lumped_crank_and_its_rod() {
    let e = import_variant(
        "reflect_kept",
        |r| r.replace("joint = \"left-foot-crank\"", "joint = \"left-knee\""),
        None,
    );
    assert!(e.to_string().contains("`left-knee` must be lumped"), "{e}");
    let e = import_variant(
        "reflect_via",
        |r| r.replace("via = \"left-plantar-rod\"", "via = \"left-achilles-rod\""),
        None,
    );
    assert!(e.to_string().contains("must be a rod on"), "{e}");
}
