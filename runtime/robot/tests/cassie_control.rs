//! The `cassie-control` binary end to end, against the simulator server run in this test
//! process on loopback: a lockstep run writes its logs and summary and exits 0; Ctrl-C stops a
//! run cleanly (zero torque sent, logs written); a ground-truth scenario and a silent robot are
//! clear errors, not hangs or panics.

use cassie_scenario::RobotIo;
use cassie_sim::server::{EndReason, ServerEvent, ServerOptions, ServerReport};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Command, Output};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

fn binary() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_cassie-control"))
}

/// A fresh directory for one test, removed when the guard drops.
fn temp_dir(test: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("cassie-control-{test}-"))
        .tempdir()
        .unwrap()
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
        faults: Default::default(),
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
    let dir_tmp = temp_dir("lockstep");
    let dir = dir_tmp.path();
    let scenario = dir.join("stand.toml");
    std::fs::write(&scenario, STAND).unwrap();
    let (addr, _stop, server) = server(Some(1.0));
    let out = control(&scenario, addr, &dir.join("out"), &["--no-plots"])
        .output()
        .expect("run cassie-control");
    assert!(out.status.success(), "{}", describe(&out));
    let report = server.join().unwrap();
    assert_eq!(report.end, EndReason::Duration);
    // One step per controller packet; knocks before the server started are repeats of the
    // first packet (answered again, no step).
    assert_eq!(report.steps, 2000);
    assert_eq!(
        report.valid_packets - report.duplicate_packets,
        2000,
        "one controller packet per step"
    );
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
    // Every robot packet answered once; repeats of the first answer (to knocks) are dropped.
    let received = s["link"]["packets_received"].as_u64().unwrap();
    let stale = s["link"]["packets_stale"].as_u64().unwrap();
    assert_eq!(received - stale, 2000, "{}", s["link"]);
    assert!(s["link"]["tick_latency"]["median_us"].as_f64().unwrap() > 0.0);
}

/// SIGINT (Ctrl-C) ends the run at once: exit 0, the logs of the ticks run, "ended: stopped",
/// and zero-torque packets sent last.
#[test]
fn ctrl_c_stops_cleanly_with_zero_torque() {
    let dir_tmp = temp_dir("sigint");
    let dir = dir_tmp.path();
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
    let dir_tmp = temp_dir("errors");
    let dir = dir_tmp.path();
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

/// A lost packet in lockstep is not a deadlock: a robot that swallows one controller packet gets
/// it again 20 ms later (the same bytes), and the run goes on to its end. The robot here is a
/// stand-in that answers with a fixed, valid `cassie_out_t` (the controller's state is nonsense,
/// the link is what is tested).
#[test]
fn a_lost_packet_is_sent_again_and_lockstep_goes_on() {
    use cassie_abi::{CassieOut, Header, decode_controller_packet, encode_robot_packet};
    let dir_tmp = temp_dir("retransmit");
    let dir = dir_tmp.path();
    let scenario = dir.join("stand.toml");
    std::fs::write(
        &scenario,
        STAND.replace("duration_s = 1.0", "duration_s = 0.2"),
    )
    .unwrap();
    let robot = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = robot.local_addr().unwrap();
    // The stand-in ends 1 s after the controller has gone quiet.
    robot
        .set_read_timeout(Some(Duration::from_secs(1)))
        .unwrap();
    let fake = std::thread::spawn(move || {
        let mut out = CassieOut::default();
        out.pelvis.vector_nav.orientation = [1.0, 0.0, 0.0, 0.0];
        for leg in out.legs_mut() {
            for d in leg.drives_mut() {
                d.torque_limit = 100.0;
            }
        }
        let (mut buf, mut seq, mut answered, mut swallowed) = ([0u8; 128], 0u8, 0u32, None);
        while let Ok((n, from)) = robot.recv_from(&mut buf) {
            let Ok((h, _)) = decode_controller_packet(&buf[..n]) else {
                continue;
            };
            if answered == 100 && swallowed.is_none() {
                swallowed = Some(h.seq); // "lost"
                continue;
            }
            seq = seq.wrapping_add(1);
            let p = encode_robot_packet(Header { seq, ack: h.seq }, &out).unwrap();
            let _ = robot.send_to(&p, from);
            answered += 1;
        }
        (answered, swallowed)
    });
    let out = control(&scenario, addr, &dir.join("out"), &["--no-plots"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", describe(&out));
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/summary.json")).unwrap()).unwrap();
    assert_eq!(s["link"]["end"], "duration", "{}", s["link"]);
    assert!(
        s["link"]["packets_retransmitted"].as_u64().unwrap() >= 1,
        "{}",
        s["link"]
    );
    let (answered, swallowed) = fake.join().unwrap();
    assert!(swallowed.is_some());
    assert!(answered >= 400, "the robot answered {answered} packets");
    let log = std::fs::read_to_string(dir.join("out/log.csv")).unwrap();
    assert_eq!(log.lines().count(), 1 + 200);
}
