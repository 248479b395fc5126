//! End-to-end checks of the `cassie-avoid` binary: a short run writes its log, summary and
//! plots; bad input gives a located message and a non-zero exit code, never a panic.
//!
//! Cargo builds the binary for this package's integration tests with the same features and
//! profile as the tests, and names it in `CARGO_BIN_EXE_cassie-avoid`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn binary() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_cassie-avoid"))
}

/// A fresh, empty directory for one test, removed when the guard drops.
fn temp_dir(test: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("cassie-cli-{test}-"))
        .tempdir()
        .unwrap_or_else(|e| panic!("a temporary directory for {test}: {e}"))
}

fn run(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(binary())
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", binary().display()))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn describe(out: &Output) -> String {
    format!(
        "exit {:?}\n--- stdout\n{}\n--- stderr\n{}",
        out.status.code(),
        text(&out.stdout),
        text(&out.stderr)
    )
}

fn assert_no_panic(out: &Output) {
    let all = format!("{}{}", text(&out.stdout), text(&out.stderr));
    assert!(
        !all.contains("panicked"),
        "the binary panicked:\n{}",
        describe(out)
    );
    // A panic exits with 101; a signal has no code.
    assert!(
        out.status.code().is_some_and(|c| c != 101),
        "abnormal exit:\n{}",
        describe(out)
    );
}

const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";

/// Standing still for 2 s with a static obstacle 3 m away: nothing should happen, and every
/// output is written.
const QUIET_SCENARIO: &str = r#"
name = "cli_quiet"
duration_s = 2.0
backend = "lipm"
start_mode = "stand"

[command]
kind = "hold"

[[obstacle]]
position = [3.0, 0.0]
radius = 0.3
danger_radius = 0.9
"#;

#[test]
fn run_writes_log_summary_and_plots() {
    let dir_tmp = temp_dir("run");
    let dir = dir_tmp.path();
    let scenario = dir.join("quiet.toml");
    std::fs::write(&scenario, QUIET_SCENARIO).unwrap();
    let out_dir = dir.join("out");
    let out = run(&[
        "run".as_ref(),
        scenario.as_os_str(),
        "--out".as_ref(),
        out_dir.as_os_str(),
        "-q".as_ref(),
    ]);
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("cli_quiet: outcome"), "{stdout}");

    // log.csv: a header and one row per 1 kHz tick, t_s = 0, 0.001, ..., 1.999.
    let csv = std::fs::read_to_string(out_dir.join("log.csv")).expect("log.csv written");
    let lines: Vec<&str> = csv.lines().collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(header[0], "t_s", "header: {}", lines[0]);
    for col in ["com_x", "cop_x", "rho_input_m", "mpc_solves", "obs0_x"] {
        assert!(header.contains(&col), "no column {col}: {}", lines[0]);
    }
    // The plant's truth and the timing have files of their own.
    let plant = std::fs::read_to_string(out_dir.join("plant.csv")).expect("plant.csv written");
    assert!(plant.starts_with("t_s,com_x,com_y,com_vx,com_vy,clearance_m"));
    assert_eq!(plant.lines().count(), 1 + 2000);
    let timing = std::fs::read_to_string(out_dir.join("timing.csv")).expect("timing.csv");
    assert_eq!(timing.lines().count(), 1 + 2000);
    assert_eq!(lines.len(), 1 + 2000, "header + 2000 rows at 1 kHz for 2 s");
    for (i, row) in lines[1..].iter().enumerate() {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells.len(), header.len(), "row {i}: {row}");
        let t: f64 = cells[0].parse().unwrap_or_else(|e| panic!("row {i}: {e}"));
        assert!((t - i as f64 * 1e-3).abs() < 1e-9, "row {i}: t_s = {t}");
    }

    // summary.json: the documented keys, with values that fit a quiet stand.
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out_dir.join("summary.json")).expect("summary.json written"),
    )
    .expect("summary.json is JSON");
    for key in [
        "outcome",
        "min_clearance_m",
        "mode_switches",
        "steps_taken",
        "max_rho_input",
        "velocity_tracking",
        "solve",
    ] {
        assert!(
            summary.get(key).is_some(),
            "summary lacks `{key}`: {summary}"
        );
    }
    for key in ["median_us", "p95_us", "max_us", "failures"] {
        assert!(
            summary["solve"].get(key).is_some(),
            "summary.solve lacks `{key}`: {}",
            summary["solve"]
        );
    }
    assert_eq!(summary["outcome"], "S1_stance_avoid", "{summary}");
    assert_eq!(summary["steps_taken"], 0, "{summary}");
    assert_eq!(summary["mode_switches"].as_array().map(Vec::len), Some(0));
    assert_eq!(summary["solve"]["failures"], 0, "{}", summary["solve"]);
    let clearance = summary["min_clearance_m"].as_f64().expect("a clearance");
    assert!((clearance - 2.7).abs() < 0.05, "min clearance {clearance}");
    let (median, p95, max) = (
        summary["solve"]["median_us"].as_f64().unwrap(),
        summary["solve"]["p95_us"].as_f64().unwrap(),
        summary["solve"]["max_us"].as_f64().unwrap(),
    );
    assert!(
        0.0 < median && median <= p95 && p95 <= max,
        "{}",
        summary["solve"]
    );

    // The three plots are PNG files, and stdout says where everything went.
    for png in ["top_down.png", "rho_input.png", "velocity.png"] {
        let path = out_dir.join(png);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(bytes.starts_with(PNG_MAGIC), "{png} is not a PNG");
        assert!(bytes.len() > 1000, "{png}: only {} bytes", bytes.len());
        assert!(stdout.contains(&path.display().to_string()), "{stdout}");
    }
}

#[test]
fn no_plots_writes_log_and_summary_only() {
    let dir_tmp = temp_dir("no_plots");
    let dir = dir_tmp.path();
    let scenario = dir.join("short.toml");
    std::fs::write(
        &scenario,
        QUIET_SCENARIO.replace("duration_s = 2.0", "duration_s = 0.5"),
    )
    .unwrap();
    let out_dir = dir.join("out");
    let out = run(&[
        "run".as_ref(),
        scenario.as_os_str(),
        "--out".as_ref(),
        out_dir.as_os_str(),
        "--no-plots".as_ref(),
        "-q".as_ref(),
    ]);
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let csv = std::fs::read_to_string(out_dir.join("log.csv")).expect("log.csv");
    assert_eq!(csv.lines().count(), 1 + 500);
    assert!(out_dir.join("summary.json").is_file());
    let pngs: Vec<_> = std::fs::read_dir(&out_dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
        .collect();
    assert!(pngs.is_empty(), "--no-plots wrote {pngs:?}");
}

/// A malformed scenario: exit code 2, a `file:line:col: message` on stderr, nothing written.
#[test]
fn malformed_scenario_exits_2_with_a_located_message() {
    let dir_tmp = temp_dir("malformed");
    let dir = dir_tmp.path();
    let fixture = workspace_root().join("tests/fixtures/bad_scenarios/danger_below_radius.toml");
    let out_dir = dir.join("out");
    let out = run(&[
        "run".as_ref(),
        fixture.as_os_str(),
        "--out".as_ref(),
        out_dir.as_os_str(),
    ]);
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    let stderr = text(&out.stderr);
    let loc = format!(
        "{}:16:17: danger_radius is smaller than radius",
        fixture.display()
    );
    assert!(stderr.contains(&loc), "want `{loc}` in:\n{stderr}");
    assert!(
        stderr.contains("danger_radius >= radius"),
        "help missing:\n{stderr}"
    );
    assert!(!out_dir.exists(), "outputs written for a rejected scenario");

    // A TOML syntax error, through a relative path as a user would type it.
    let out = Command::new(binary())
        .current_dir(workspace_root().join("tests"))
        .args(["run", "fixtures/bad_scenarios/syntax_error.toml", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("fixtures/bad_scenarios/syntax_error.toml:3:17: invalid float"),
        "{stderr}"
    );
}

#[test]
fn missing_scenario_file_names_the_path() {
    let dir_tmp = temp_dir("missing");
    let dir = dir_tmp.path();
    let missing = dir.join("does_not_exist.toml");
    let out = run(&[
        "run".as_ref(),
        missing.as_os_str(),
        "--out".as_ref(),
        dir.join("out").as_os_str(),
    ]);
    assert_no_panic(&out);
    assert!(
        out.status.code().is_some_and(|c| c != 0),
        "{}",
        describe(&out)
    );
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains(&missing.display().to_string()) && stderr.contains("cannot read"),
        "{stderr}"
    );
    assert!(!dir.join("out").exists());
}

/// `backend = "mujoco"` with a model file that does not exist: a clear error naming the path,
/// not a panic, and no outputs.
#[test]
fn mujoco_backend_with_a_missing_model_names_the_path() {
    let dir_tmp = temp_dir("mujoco_missing");
    let dir = dir_tmp.path();
    let scenario = dir.join("mujoco.toml");
    let missing = dir.join("no_such_scene.xml");
    std::fs::write(
        &scenario,
        QUIET_SCENARIO.replace("backend = \"lipm\"", "backend = \"mujoco\"")
            + &format!("\n[mujoco]\nmodel = {:?}\n", missing.display().to_string()),
    )
    .unwrap();
    let out = run(&[
        "run".as_ref(),
        scenario.as_os_str(),
        "--out".as_ref(),
        dir.join("out").as_os_str(),
        "-q".as_ref(),
    ]);
    assert_no_panic(&out);
    assert!(
        out.status.code().is_some_and(|c| c != 0),
        "{}",
        describe(&out)
    );
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains(&missing.display().to_string()),
        "the message must name the model path:\n{stderr}"
    );
    assert!(!dir.join("out").join("log.csv").exists());
}

/// A short MuJoCo run through the CLI writes the whole-body plots and summary section.
#[test]
fn mujoco_run_writes_whole_body_outputs() {
    let dir_tmp = temp_dir("mujoco_run");
    let dir = dir_tmp.path();
    let scenario = dir.join("mujoco.toml");
    std::fs::write(
        &scenario,
        QUIET_SCENARIO
            .replace("backend = \"lipm\"", "backend = \"mujoco\"")
            .replace("duration_s = 2.0", "duration_s = 0.3"),
    )
    .unwrap();
    let out = run(&[
        "run".as_ref(),
        scenario.as_os_str(),
        "--out".as_ref(),
        dir.join("out").as_os_str(),
        "-q".as_ref(),
    ]);
    assert!(out.status.success(), "{}", describe(&out));
    for f in [
        "log.csv",
        "summary.json",
        "torques.png",
        "contact_forces.png",
        "pelvis_estimate_attitude.png",
        "com_tracking.png",
    ] {
        assert!(
            dir.join("out").join(f).is_file(),
            "{f} missing: {}",
            describe(&out)
        );
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/summary.json")).unwrap()).unwrap();
    assert!(
        summary["whole_body"]["osc_solve_median_us"]
            .as_f64()
            .is_some_and(|x| x > 0.0),
        "{summary}"
    );
}

/// Command-line mistakes are clap's usage errors (exit 2), not panics.
#[test]
fn usage_errors_exit_2() {
    for args in [
        &[][..],
        &["run"][..],
        &["run", "x.toml"][..],
        &["fly", "x.toml", "--out", "o"][..],
    ] {
        let out = Command::new(binary()).args(args).output().unwrap();
        assert_no_panic(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", describe(&out));
        assert!(!out.stderr.is_empty(), "{args:?}: no message");
    }
}

/// `sweep` prints one row per variant (nominal first) and how many end as the nominal does; a
/// quiet stand ends `S1` in every variant. A bad file exits 2 with the located message.
#[test]
fn sweep_tabulates_the_variants_of_a_scenario() {
    let dir_tmp = temp_dir("sweep");
    let dir = dir_tmp.path();
    let scenario = dir.join("quiet.toml");
    std::fs::write(&scenario, QUIET_SCENARIO).unwrap();
    let out = run(&["sweep".as_ref(), scenario.as_os_str()]);
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let stdout = text(&out.stdout);
    let rows: Vec<&str> = stdout.lines().skip(2).collect();
    let names = [
        "nominal",
        "solver clarabel",
        "linearization current_com",
        "duration 2.6 s",
    ];
    assert_eq!(rows.len(), names.len() + 1, "{stdout}");
    for (row, name) in rows.iter().zip(names) {
        assert!(row.starts_with(name), "row `{row}` is not `{name}`");
        assert!(row.contains(" S1 "), "{row}");
    }
    assert_eq!(
        rows[names.len()],
        "3 of 3 variants end as the nominal run does (S1)"
    );

    // Sensor seeds need simulated sensors: the reduced model has none.
    let scenario = scenario.to_str().unwrap();
    assert_rejected(
        &["sweep", scenario, "--seeds", "2"],
        "--seeds needs a MuJoCo scenario",
    );

    let fixture = workspace_root().join("tests/fixtures/bad_scenarios/danger_below_radius.toml");
    assert_rejected(
        &["sweep", fixture.to_str().unwrap()],
        "danger_radius is smaller than radius",
    );
}

/// A free loopback UDP port (bound and released: the OS will not hand it out again at once).
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a loopback port")
}

/// The two-terminal use, as the README shows it: `cassie-avoid sim-server` in one process,
/// `cassie-avoid control` in another, over loopback in lockstep. Both exit 0 and write their
/// files; the server renders the robot with the scenario's obstacle where a renderer exists.
#[test]
fn sim_server_and_control_over_loopback() {
    let dir_tmp = temp_dir("udp");
    let dir = dir_tmp.path();
    let scenario = dir.join("avoid.toml");
    std::fs::write(
        &scenario,
        r#"
name = "cli_udp"
duration_s = 1.0
backend = "mujoco"
[command]
kind = "hold"
[[obstacle]]
position = [0.6, 0.0]
radius = 0.2
danger_radius = 0.3
[planner]
stepping = false
[mujoco]
robot_io = "ideal"
"#,
    )
    .unwrap();
    let port = free_port();
    let robot = format!("127.0.0.1:{port}");
    let server = Command::new(binary())
        .args(["sim-server", "--bind", &robot, "--duration-s", "1"])
        .arg("--scenario")
        .arg(&scenario)
        .arg("--out")
        .arg(dir.join("server"))
        .args(["--robot-image", "0.5"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start the sim-server");
    std::thread::sleep(std::time::Duration::from_millis(300));
    let control = run(&[
        "control".as_ref(),
        scenario.as_os_str(),
        "--robot".as_ref(),
        robot.as_ref(),
        "--bind".as_ref(),
        "127.0.0.1:0".as_ref(),
        "--out".as_ref(),
        dir.join("control").as_os_str(),
    ]);
    assert_no_panic(&control);
    assert!(control.status.success(), "{}", describe(&control));
    // Never hang the suite on a server that got no packets: bounded wait, then kill.
    let mut server = server;
    let t0 = std::time::Instant::now();
    while server.try_wait().expect("poll the server").is_none() {
        if t0.elapsed() > std::time::Duration::from_secs(60) {
            let _ = server.kill();
            panic!("the sim-server did not end: {}", describe(&control));
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let server = server.wait_with_output().expect("the server exits");
    assert_no_panic(&server);
    assert!(server.status.success(), "{}", describe(&server));
    let server_out = text(&server.stdout);
    assert!(
        server_out.contains("ended (duration)"),
        "{server_out}\ncontrol: {}",
        describe(&control)
    );
    for f in ["log.csv", "timing.csv", "summary.json", "top_down.png"] {
        assert!(dir.join("control").join(f).is_file(), "control/{f}");
    }
    for f in ["plant.csv", "server.json"] {
        assert!(dir.join("server").join(f).is_file(), "server/{f}");
    }
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("server/server.json")).unwrap()).unwrap();
    assert_eq!(s["robot_io"], "ideal", "the scenario's interface: {s}");
    assert_eq!(s["steps"], 2000);
    assert!(
        s["min_clearance_m"].as_f64().is_some_and(|c| c > 0.3),
        "{s}"
    );
    // The image where the machine can render (the message names why not otherwise).
    let png = dir.join("server/robot.png");
    assert!(
        png.is_file() || text(&server.stderr).contains("no robot image"),
        "{}",
        describe(&server)
    );
}

/// The command exits 2 (bad input), without a panic, saying `says` on stderr.
fn assert_rejected(args: &[&str], says: &str) {
    let out = Command::new(binary()).args(args).output().unwrap();
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {}", describe(&out));
    assert!(
        text(&out.stderr).contains(says),
        "{args:?}: {}",
        describe(&out)
    );
}

/// `table1` on the reduced model, one theta_ub row: a progress line per cell, the table beside
/// the paper's with the match count, and its files. Bad input exits 2 with a message: an
/// unknown backend, zero jobs, a theta list that does not parse or is below theta_lb, `--state`
/// on the reduced model.
#[test]
fn table1_runs_a_row_and_rejects_bad_input() {
    let dir_tmp = temp_dir("table1");
    let dir = dir_tmp.path();
    let out = run(&[
        "table1".as_ref(),
        "--backend".as_ref(),
        "lipm".as_ref(),
        "--theta".as_ref(),
        "0.05".as_ref(),
        "--jobs".as_ref(),
        "2".as_ref(),
        "--out".as_ref(),
        dir.as_os_str(),
    ]);
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let stdout = text(&out.stdout);
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("[ ")).count(),
        5,
        "{stdout}"
    );
    assert!(stdout.contains("matching cells: "), "{stdout}");
    for name in ["table1.csv", "table1.json", "table1.png"] {
        assert!(dir.join(name).is_file(), "{name} not written:\n{stdout}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("table1.json")).unwrap()).unwrap();
    assert_eq!(json.as_array().map(Vec::len), Some(5));
    assert!(
        std::fs::read(dir.join("table1.png"))
            .unwrap()
            .starts_with(PNG_MAGIC)
    );

    for (args, says) in [
        (&["table1", "--backend", "foo"][..], "--backend"),
        (&["table1", "--jobs", "0"][..], "jobs must be at least 1"),
        (&["table1", "--theta", "0.1,x"][..], "`x` in the theta list"),
        (
            &["table1", "--theta", "0.0001"][..],
            "below the scenario's theta_lb",
        ),
        (
            &["table1", "--backend", "lipm", "--state", "estimated"][..],
            "--state applies to --backend mujoco only",
        ),
    ] {
        assert_rejected(args, says);
    }
}

/// `pushes` on MuJoCo Cassie (on the estimate through Cassie's interface, as the default base
/// runs): 50 N forward and left, a progress line each, the table with the largest push survived,
/// and its files. Measured: forward steps and stands again (T), left is taken in stance (S),
/// as the scenario tests of those pushes assert. Bad input exits 2 with a message.
#[test]
fn pushes_runs_a_grid_and_rejects_bad_input() {
    let dir_tmp = temp_dir("pushes");
    let dir = dir_tmp.path();
    let out = run(&[
        "pushes".as_ref(),
        "--forces".as_ref(),
        "50".as_ref(),
        "--directions".as_ref(),
        "forward,left".as_ref(),
        "--jobs".as_ref(),
        "2".as_ref(),
        "--out".as_ref(),
        dir.as_os_str(),
    ]);
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let stdout = text(&out.stdout);
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("[ ")).count(),
        2,
        "{stdout}"
    );
    let row = |name: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with(name) && !l.contains("N s):"))
            .unwrap_or_else(|| panic!("no {name} row:\n{stdout}"))
            .split_whitespace()
            .nth(1)
            .map(str::to_owned)
    };
    assert_eq!(row("forward").as_deref(), Some("T"), "{stdout}");
    assert_eq!(row("left").as_deref(), Some("S"), "{stdout}");
    assert!(stdout.contains("50 N (10 N s)"), "{stdout}");
    for name in ["pushes.csv", "pushes.json", "pushes.png"] {
        assert!(dir.join(name).is_file(), "{name} not written:\n{stdout}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("pushes.json")).unwrap()).unwrap();
    let pushes = json.as_array().expect("a list of pushes");
    assert_eq!(pushes.len(), 2);
    assert_eq!(pushes[0]["direction"], "forward");
    assert_eq!(pushes[0]["recovery"], "stepped_stood_again");
    assert_eq!(pushes[0]["state_source"], "estimated");
    assert!(
        pushes[0]["time_to_stand_s"]
            .as_f64()
            .is_some_and(|t| t > 0.0)
    );
    assert!(
        std::fs::read(dir.join("pushes.png"))
            .unwrap()
            .starts_with(PNG_MAGIC)
    );
    for (args, says) in [
        (&["pushes", "--forces", "50,x"][..], "`x` in the force list"),
        (&["pushes", "--forces", "0"][..], "out of range"),
        (
            &["pushes", "--directions", "up"][..],
            "`up` is not a direction",
        ),
        (&["pushes", "--jobs", "0"][..], "jobs must be at least 1"),
    ] {
        assert_rejected(args, says);
    }
    // The reduced model takes no pushes: a clear error, before anything runs.
    let lipm = dir.join("lipm.toml");
    std::fs::write(
        &lipm,
        "name = \"lipm\"\nduration_s = 8.0\nbackend = \"lipm\"\nstart_mode = \"stand\"\n[command]\nkind = \"hold\"\n",
    )
    .unwrap();
    let lipm = lipm.to_str().expect("a UTF-8 temp path");
    assert_rejected(&["pushes", "--scenario", lipm], "backend = \"mujoco\"");
}

/// A short MuJoCo stand with an obstacle beside the robot, in view of the camera.
const CAPTURE_SCENARIO: &str = r#"
name = "cli_capture"
duration_s = 1.0
backend = "mujoco"
start_mode = "stand"

[command]
kind = "hold"

[[obstacle]]
position = [0.8, 0.5]
radius = 0.2
danger_radius = 0.5
"#;

/// Width and height from a PNG's IHDR chunk (it follows the 8-byte signature).
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.starts_with(PNG_MAGIC) && &bytes[12..16] == b"IHDR",
        "not a PNG"
    );
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

/// ffprobe's view of a video's first stream (frames counted by decoding them all) and
/// container; ffprobe comes with ffmpeg, which `cargo xtask setup` installs.
fn ffprobe(path: &Path) -> serde_json::Value {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args([
            "-show_entries",
            "stream=codec_name,width,height,pix_fmt,nb_read_frames",
        ])
        .args([
            "-show_entries",
            "format=duration,format_name",
            "-of",
            "json",
        ])
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("ffprobe: {e} (`cargo xtask setup` installs ffmpeg)"));
    assert!(out.status.success(), "ffprobe: {}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("ffprobe prints JSON")
}

/// `--video` and `--snapshots` on a short MuJoCo run: the MP4 is H.264 in yuv420p with one
/// frame per 1/30 s of simulated time, the strip is the snapshots side by side, and the run is
/// byte for byte the run without them.
#[test]
fn mujoco_run_writes_video_and_snapshots_without_changing_the_run() {
    use cassie_sim::capture::{SNAPSHOT_SIZE, VIDEO_FPS, VIDEO_SIZE};
    let dir_tmp = temp_dir("capture");
    let dir = dir_tmp.path();
    let scenario = dir.join("capture.toml");
    std::fs::write(&scenario, CAPTURE_SCENARIO).unwrap();
    let run_to = |out: &Path, extra: &[&str]| {
        let mut args = vec!["run".as_ref(), scenario.as_os_str(), "--out".as_ref()];
        args.extend([out.as_os_str(), "-q".as_ref(), "--no-plots".as_ref()]);
        args.extend(extra.iter().map(std::ffi::OsStr::new));
        let o = run(&args);
        assert_no_panic(&o);
        assert!(o.status.success(), "{}", describe(&o));
        o
    };
    let (with, without) = (dir.join("with"), dir.join("without"));
    let out = run_to(&with, &["--video", "--snapshots", "0,0.5,1"]);
    run_to(&without, &[]);

    // 1 s at 30 fps: frames at 0, 1/30, ..., 30/30 s.
    let frames = VIDEO_FPS + 1;
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains(&format!("video.mp4: {frames} frames")),
        "{stdout}"
    );
    let video = with.join("video.mp4");
    let bytes = std::fs::read(&video).expect("video.mp4 written");
    assert_eq!(&bytes[4..8], b"ftyp", "not an MP4");
    let probe = ffprobe(&video);
    let stream = &probe["streams"][0];
    assert_eq!(stream["codec_name"], "h264", "{probe}");
    assert_eq!(stream["pix_fmt"], "yuv420p", "{probe}");
    assert_eq!(stream["width"], VIDEO_SIZE.0, "{probe}");
    assert_eq!(stream["height"], VIDEO_SIZE.1, "{probe}");
    assert_eq!(stream["nb_read_frames"], frames.to_string(), "{probe}");
    let duration: f64 = probe["format"]["duration"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    let expected = f64::from(frames) / f64::from(VIDEO_FPS);
    assert!((duration - expected).abs() < 0.05, "{duration} s: {probe}");

    let strip = with.join("snapshots.png");
    assert_eq!(png_size(&strip), (3 * SNAPSHOT_SIZE.0, SNAPSHOT_SIZE.1));
    assert!(stdout.contains("3 of 3 snapshots"), "{stdout}");

    for f in ["log.csv", "plant.csv"] {
        let (a, b) = (std::fs::read(with.join(f)), std::fs::read(without.join(f)));
        assert!(a.unwrap() == b.unwrap(), "{f} differs with --video");
    }
    let outcome = |d: &Path| {
        let s: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("summary.json")).unwrap()).unwrap();
        s["outcome"].clone()
    };
    assert_eq!(outcome(&with), outcome(&without));
}

/// What cannot be captured is refused with a clear message (exit 2) before anything runs:
/// bad `--snapshots` lists, a snapshot after the end, a reduced-model scenario, no ffmpeg.
#[test]
fn bad_capture_requests_are_refused_before_the_run() {
    let dir_tmp = temp_dir("capture_bad");
    let dir = dir_tmp.path();
    let scenario = dir.join("capture.toml");
    std::fs::write(&scenario, CAPTURE_SCENARIO).unwrap();
    let lipm = dir.join("lipm.toml");
    std::fs::write(&lipm, QUIET_SCENARIO).unwrap();
    let out_dir = dir.join("out");
    let cases: &[(&Path, &[&str], &str)] = &[
        (
            &scenario,
            &["--snapshots", "1,x"],
            "`x` is not a time in seconds",
        ),
        (
            &scenario,
            &["--snapshots=-1"],
            "not a finite, non-negative time",
        ),
        (
            &scenario,
            &["--snapshots", "0.2,inf"],
            "not a finite, non-negative time",
        ),
        (
            &scenario,
            &["--snapshots", "0.5,0.2"],
            "times must increase",
        ),
        (
            &scenario,
            &["--snapshots", "0,.1,.2,.3,.4,.5,.6,.7,.8"],
            "at most 8",
        ),
        (
            &scenario,
            &["--snapshots", "0.5,2"],
            "2 s is after the end of the scenario",
        ),
        (&lipm, &["--video"], "backend `lipm`"),
        (&lipm, &["--snapshots", "1"], "backend `lipm`"),
    ];
    for (file, extra, says) in cases {
        let o = Command::new(binary())
            .arg("run")
            .arg(file)
            .arg("--out")
            .arg(&out_dir)
            .args(*extra)
            .output()
            .unwrap();
        assert_no_panic(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {}", describe(&o));
        assert!(
            text(&o.stderr).contains(says),
            "{extra:?}: {}",
            describe(&o)
        );
        assert!(!out_dir.join("log.csv").exists(), "{extra:?} ran");
    }
    // ffmpeg not on PATH: the message says how to get it.
    let o = Command::new(binary())
        .env("PATH", dir.join("no-such-dir"))
        .arg("run")
        .arg(&scenario)
        .arg("--out")
        .arg(&out_dir)
        .arg("--video")
        .output()
        .unwrap();
    assert_no_panic(&o);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains("ffmpeg not found") && stderr.contains("cargo xtask setup"),
        "{stderr}"
    );
    assert!(!out_dir.join("log.csv").exists(), "ran without ffmpeg");
}

/// Without an offscreen renderer the run completes and says why there are no pictures. glvnd's
/// libEGL (Debian's) finds no EGL driver when pointed at a vendor file that does not exist.
#[test]
fn mujoco_run_without_a_renderer_completes_without_pictures() {
    let dir_tmp = temp_dir("capture_no_egl");
    let dir = dir_tmp.path();
    let scenario = dir.join("capture.toml");
    std::fs::write(
        &scenario,
        CAPTURE_SCENARIO.replace("duration_s = 1.0", "duration_s = 0.3"),
    )
    .unwrap();
    let out_dir = dir.join("out");
    let o = Command::new(binary())
        .env("__EGL_VENDOR_LIBRARY_FILENAMES", dir.join("none.json"))
        .arg("run")
        .arg(&scenario)
        .arg("--out")
        .arg(&out_dir)
        .args(["-q", "--no-plots", "--video", "--snapshots", "0.1"])
        .output()
        .unwrap();
    assert_no_panic(&o);
    assert!(o.status.success(), "{}", describe(&o));
    let stderr = text(&o.stderr);
    for what in [
        "no video: offscreen rendering unavailable",
        "no snapshots: offscreen",
    ] {
        assert!(stderr.contains(what), "{what}: {}", describe(&o));
    }
    assert!(out_dir.join("summary.json").is_file());
    assert!(!out_dir.join("video.mp4").exists() && !out_dir.join("snapshots.png").exists());
}
