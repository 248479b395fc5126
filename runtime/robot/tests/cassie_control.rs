//! The `cassie-control` binary end to end, against the simulator server run in this test
//! process on loopback: a lockstep run writes its logs and summary and exits 0; Ctrl-C stops a
//! run cleanly (zero torque sent, logs written); a ground-truth scenario and a silent robot are
//! clear errors, not hangs or panics.

use cassie_scenario::RobotIo;
use cassie_sim::server::{EndReason, ServerEvent, ServerOptions, ServerReport};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

fn binary() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_cassie-control"))
}

fn temp_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cassie-control-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const STAND: &str = r#"
name = "control_cli_stand"
duration_s = 1.0
backend = "mujoco"
[command]
kind = "hold"
[planner]
stepping = false
"#;

/// The simulator server in a thread: its address, its stop flag, its report.
fn server(duration_s: Option<f64>) -> (SocketAddr, Arc<AtomicBool>, JoinHandle<ServerReport>) {
    let opts = ServerOptions {
        bind: "127.0.0.1:0".parse().unwrap(),
        realtime: false,
        duration_s,
        model: None,
        robot_io: RobotIo::Ideal,
        scenario: None,
        snapshot: None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    let h = std::thread::spawn(move || {
        cassie_sim::server::serve(&opts, &flag, |e| {
            if let ServerEvent::Listening(a) = e {
                let _ = tx.send(a);
            }
        })
        .expect("server")
    });
    let addr = rx.recv_timeout(Duration::from_secs(30)).expect("listening");
    (addr, stop, h)
}

fn describe(o: &Output) -> String {
    format!(
        "exit {:?}\n--- stdout\n{}\n--- stderr\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn control(scenario: &Path, robot: SocketAddr, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(binary());
    c.arg(scenario)
        .args(["--robot", &robot.to_string(), "--bind", "127.0.0.1:0"])
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

#[test]
fn a_lockstep_run_writes_its_logs_and_summary() {
    let dir = temp_dir("lockstep");
    let scenario = dir.join("stand.toml");
    std::fs::write(&scenario, STAND).unwrap();
    let (addr, _stop, server) = server(Some(1.0));
    let out = control(&scenario, addr, &dir.join("out"), &["--no-plots"])
        .output()
        .expect("run cassie-control");
    assert!(out.status.success(), "{}", describe(&out));
    let report = server.join().unwrap();
    assert_eq!(report.end, EndReason::Duration);
    assert_eq!(report.valid_packets, 2000, "one controller packet per step");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("ended: duration"), "{stdout}");
    for f in ["log.csv", "timing.csv", "summary.json"] {
        assert!(dir.join("out").join(f).is_file(), "{f}: {}", describe(&out));
    }
    assert!(
        !dir.join("out/plant.csv").exists(),
        "a controller has no plant truth"
    );
    let log = std::fs::read_to_string(dir.join("out/log.csv")).unwrap();
    assert_eq!(log.lines().count(), 1 + 1000);
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/summary.json")).unwrap()).unwrap();
    assert_eq!(s["outcome"], "OK_no_obstacle", "{s}");
    assert_eq!(s["judged_on"], "controller");
    assert_eq!(s["link"]["mode"], "lockstep");
    assert_eq!(s["link"]["packets_received"], 2000);
    assert!(s["link"]["tick_latency"]["median_us"].as_f64().unwrap() > 0.0);
}

/// SIGINT (Ctrl-C) ends the run at once: exit 0, the logs of the ticks run, "ended: stopped",
/// and zero-torque packets sent last.
#[test]
fn ctrl_c_stops_cleanly_with_zero_torque() {
    let dir = temp_dir("sigint");
    let scenario = dir.join("stand.toml");
    std::fs::write(
        &scenario,
        STAND.replace("duration_s = 1.0", "duration_s = 600.0"),
    )
    .unwrap();
    let (addr, stop, server) = server(None);
    let child = control(&scenario, addr, &dir.join("out"), &["--no-plots"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn cassie-control");
    std::thread::sleep(Duration::from_millis(1500));
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill -INT");
    assert!(killed.success());
    let t0 = Instant::now();
    let out = child.wait_with_output().expect("wait");
    assert!(t0.elapsed() < Duration::from_secs(20), "slow to stop");
    assert!(out.status.success(), "{}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("ended: stopped"), "{stdout}");
    let log = std::fs::read_to_string(dir.join("out/log.csv")).unwrap();
    assert!(log.lines().count() > 100, "{} rows", log.lines().count());
    // The server saw the goodbye: its last input is zero torque.
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    let report = server.join().unwrap();
    assert_eq!(report.end, EndReason::Stopped);
    assert!(report.valid_packets > 200);
    assert_eq!(
        report.final_torque, [0.0; 10],
        "the last packets carry zero torque"
    );
}

#[test]
fn ground_truth_and_a_silent_robot_are_clear_errors() {
    let dir = temp_dir("errors");
    let gt = dir.join("gt.toml");
    std::fs::write(&gt, format!("{STAND}[mujoco]\nstate = \"ground_truth\"\n")).unwrap();
    let nobody: SocketAddr = {
        // A port with nobody behind it.
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        s.local_addr().unwrap()
    };
    let out = control(&gt, nobody, &dir.join("out"), &[])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", describe(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("ground_truth"),
        "{}",
        describe(&out)
    );

    let stand = dir.join("stand.toml");
    std::fs::write(&stand, STAND).unwrap();
    let t0 = Instant::now();
    let out = control(
        &stand,
        nobody,
        &dir.join("out2"),
        &["--link-timeout-s", "0.5", "--no-plots"],
    )
    .output()
    .unwrap();
    assert!(t0.elapsed() < Duration::from_secs(20));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("ended: link_lost"), "{}", describe(&out));
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out2/summary.json")).unwrap()).unwrap();
    assert_eq!(s["outcome"], "incomplete_link_lost", "{s}");

    for args in [
        &["--robot", "not-an-address"][..],
        &["--link-timeout-s", "-1"][..],
    ] {
        let out = Command::new(binary())
            .arg(&stand)
            .args(["--out", "/tmp/none"])
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", describe(&out));
        assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
    }
}
