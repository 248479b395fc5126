//! Cassie's UDP protocol on loopback, measured (not a test: timings on shared machines vary):
//!
//! 1. The link alone: a controller packet out, a robot packet back, through the codec and two
//!    loopback sockets (an echo thread answers each packet with an encoded `cassie_out_t`).
//! 2. The controller against the simulator server in lockstep (MuJoCo standing, 5 s): per tick
//!    packet received -> reply sent, and the round trip reply -> next robot packet (which holds
//!    the server's 0.5 ms physics step).
//! 3. The same in real time (both ends on the wall clock): tick latency and the ticks' lateness
//!    against their 1 kHz deadlines.
//!
//! Medians, p99, p99.9 and max in microseconds. `cargo bench -p cassie-tests --bench udp`.

use cassie_abi::{
    CassieOut, CassieUserIn, Header, decode_controller_packet, decode_robot_packet,
    encode_controller_packet, encode_robot_packet,
};
use cassie_scenario::summary::Latency;
use cassie_scenario::{RobotIo, Scenario};
use cassie_sim::server::{ServerEvent, ServerOptions};
use std::net::UdpSocket;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

fn show(what: &str, l: &Latency) {
    println!(
        "{what:<46} n {:>6}  median {:>7.1}  p99 {:>7.1}  p99.9 {:>7.1}  max {:>8.1} us",
        l.count, l.median_us, l.p99_us, l.p999_us, l.max_us
    );
}

fn link_alone() {
    let robot = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = robot.local_addr().unwrap();
    let echo = std::thread::spawn(move || {
        let mut buf = [0u8; 128];
        let out = CassieOut::default();
        let mut seq = 0u8;
        loop {
            let Ok((n, from)) = robot.recv_from(&mut buf) else {
                return;
            };
            if n == 1 {
                return;
            }
            let Ok((h, _)) = decode_controller_packet(&buf[..n]) else {
                continue;
            };
            seq = seq.wrapping_add(1);
            let p = encode_robot_packet(Header { seq, ack: h.seq }, &out).unwrap();
            let _ = robot.send_to(&p, from);
        }
    });
    let ctrl = UdpSocket::bind("127.0.0.1:0").unwrap();
    ctrl.connect(addr).unwrap();
    let mut buf = [0u8; 1024];
    let input = CassieUserIn::default();
    let mut samples = Vec::with_capacity(50_000);
    for k in 0..50_000u32 {
        let t0 = Instant::now();
        let p = encode_controller_packet(
            Header {
                seq: k as u8,
                ack: 0,
            },
            &input,
        )
        .unwrap();
        ctrl.send(&p).unwrap();
        let n = ctrl.recv(&mut buf).unwrap();
        let _ = decode_robot_packet(&buf[..n]).unwrap();
        if k >= 1000 {
            samples.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    ctrl.send(&[0]).unwrap();
    echo.join().unwrap();
    show(
        "link alone: encode, send, echo, receive, decode",
        &Latency::of(samples, 1000.0),
    );
}

fn controller_against_server(realtime: bool) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut sc = Scenario::load(&root.join("specs/scenarios/mujoco/stand.toml")).unwrap();
    sc.duration_s = 5.0;
    sc.mujoco.robot_io = RobotIo::Ideal;
    let opts = ServerOptions {
        bind: "127.0.0.1:0".parse().unwrap(),
        realtime,
        duration_s: Some(sc.duration_s),
        model: None,
        robot_io: RobotIo::Ideal,
        scenario: Some(sc.clone()),
        snapshot: None,
        faults: Default::default(),
    };
    let (tx, rx) = std::sync::mpsc::channel();
    let server = std::thread::spawn(move || {
        cassie_sim::server::serve(&opts, &AtomicBool::new(false), |e| {
            if let ServerEvent::Listening(a) = e {
                let _ = tx.send(a);
            }
        })
        .unwrap()
    });
    let robot = rx.recv_timeout(Duration::from_secs(30)).unwrap();
    let out_guard = tempfile::Builder::new()
        .prefix("cassie-udp-bench-")
        .tempdir()
        .unwrap();
    let out = out_guard.path().to_path_buf();
    let report = cassie_robot::run(
        &sc,
        &cassie_robot::ControlOptions {
            robot,
            bind: "127.0.0.1:0".parse().unwrap(),
            realtime,
            rt: realtime,
            radio_start_channel: None,
            link_timeout: Duration::from_secs(2),
            plots: false,
            out: out.clone(),
        },
        &AtomicBool::new(false),
        |_| {},
    )
    .unwrap();
    let server = server.join().unwrap();
    let _ = std::fs::remove_dir_all(&out);
    let link = report.summary.link.unwrap();
    let mode = if realtime { "real time" } else { "lockstep" };
    show(
        &format!("{mode}: packet received -> reply sent (tick)"),
        &link.tick_latency,
    );
    if let Some(wb) = &report.summary.whole_body {
        show(&format!("{mode}: control tick compute"), &wb.tick);
    }
    if realtime {
        if let Some(l) = &link.tick_lateness {
            show("real time: tick start after its deadline", l);
        }
        println!(
            "real time: server late cycles {}, input timeouts {}, packets {} received",
            server.late_cycles, server.timed_out_cycles, link.packets_received
        );
    } else {
        show(
            "lockstep: reply -> next robot packet (server step)",
            &link.round_trip,
        );
    }
}

fn main() {
    link_alone();
    controller_against_server(false);
    controller_against_server(true);
}
