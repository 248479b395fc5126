//! The UDP loopback harness: the simulator server in a thread, the controller process's loop on
//! the calling thread, loopback addresses with ports chosen by the OS. Included with
//! `#[path = "common/udp.rs"] mod udp;`.

#![allow(dead_code)]

use cassie_robot::{ControlOptions, ControlReport};
use cassie_scenario::Scenario;
use cassie_sim::faults::FaultPlan;
use cassie_sim::server::{ServerEvent, ServerOptions, ServerReport};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// A fresh output directory, removed when the guard drops (each run writes megabytes of logs).
pub fn out_dir(test: &str, what: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("cassie-udp-{test}-{what}-"))
        .tempdir()
        .expect("a temporary directory")
}

/// Runs `sc` over UDP without faults (see [`over_udp_with`]).
pub fn over_udp(sc: &Scenario, realtime: bool, out: &Path) -> (ControlReport, ServerReport) {
    over_udp_with(sc, realtime, out, FaultPlan::default())
}

/// Runs `sc` over UDP with the server injecting `faults` into its packets: the server in a
/// thread (`realtime` both ends), the controller on this thread (asking for real-time
/// scheduling when `realtime`). Returns both reports.
pub fn over_udp_with(
    sc: &Scenario,
    realtime: bool,
    out: &Path,
    faults: FaultPlan,
) -> (ControlReport, ServerReport) {
    let server_opts = ServerOptions {
        bind: "127.0.0.1:0".parse().unwrap(),
        realtime,
        duration_s: Some(sc.duration_s),
        model: None,
        robot_io: sc.mujoco.robot_io,
        scenario: Some(sc.clone()),
        snapshot: None,
        faults,
    };
    let (tx, rx) = std::sync::mpsc::channel::<SocketAddr>();
    let stop = Arc::new(AtomicBool::new(false));
    let server_stop = stop.clone();
    let server = std::thread::spawn(move || {
        cassie_sim::server::serve(&server_opts, &server_stop, |e| {
            if let ServerEvent::Listening(a) = e {
                let _ = tx.send(a);
            }
        })
        .unwrap_or_else(|e| panic!("sim-server: {e}"))
    });
    let robot = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("the server listens");
    let opts = ControlOptions {
        robot,
        bind: "127.0.0.1:0".parse().unwrap(),
        realtime,
        rt: realtime && std::env::var_os("CASSIE_NO_RT").is_none(),
        radio_start_channel: None,
        link_timeout: Duration::from_secs(2),
        plots: false,
        out: out.to_path_buf(),
    };
    let control = cassie_robot::run(sc, &opts, &AtomicBool::new(false), |_| {})
        .unwrap_or_else(|e| panic!("controller: {e}"));
    // A controller that ended early (its fall detector) leaves a lockstep server waiting for
    // packets: stop it, as an operator would.
    // (A real-time server goes on simulating: give its own fall detector 3 s.)
    let t0 = std::time::Instant::now();
    while !server.is_finished() && t0.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
    }
    stop.store(true, Ordering::Relaxed);
    let server = server.join().expect("the server thread ends");
    (control, server)
}

pub fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}
