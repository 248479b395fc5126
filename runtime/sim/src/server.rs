//! The simulator server: MuJoCo Cassie on the robot side of Cassie's UDP protocol, served the
//! way Agility's simulator serves it (FACTS.md).
//!
//! - Lockstep (default): one 0.5 ms physics step per valid controller packet received, one reply
//!   to its sender. Time advances only with packets.
//! - Real time (`realtime`): a 2 kHz loop on the wall clock, each cycle taking the newest packet
//!   if one arrived (else reusing the last input), zeroing the input after 10 ms without packets,
//!   and sending the sample to the last sender.
//!
//! Either way the server starts on the first valid packet. Its robot interface defaults to
//! `cassie` (quantised encoders, filters, torque delay and limits). A scenario file, when given,
//! supplies the pushes, the obstacles (placed in the world: clearance and collisions are
//! recorded) and the model. The server records the plant's true state on every second packet
//! (the controller's 1 kHz ticks) and ends at `duration_s` of simulated time, on a fall, or when
//! `stop` is set (Ctrl-C).

use crate::backend::RunError;
use crate::mujoco_sim::{RenderView, default_scene_path};
use crate::robot_io::RobotIo;
use crate::whole_body::{CassiePlant, diverged, fall_event, obstacle_markers};
use cassie_abi::{CONTROLLER_PACKET_LEN, ROBOT_PACKET_LEN, decode_controller_packet};
use cassie_scenario::Scenario;
use cassie_scenario::record::Recorder;
use cassie_scenario::summary::RunResult;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Real time: the input is zeroed after this long without a packet (Agility's simulator).
pub const INPUT_TIMEOUT: Duration = Duration::from_millis(10);
/// Real time: one physics step per this (2 kHz).
pub const CYCLE: Duration = Duration::from_micros(500);

/// How to serve.
#[derive(Debug, Clone)]
pub struct ServerOptions {
    pub bind: SocketAddr,
    pub realtime: bool,
    /// End after this much simulated time (default: run until stopped or fallen).
    pub duration_s: Option<f64>,
    /// The MJCF to load (default: the scenario's, else the vendored Cassie).
    pub model: Option<PathBuf>,
    pub robot_io: RobotIo,
    /// Pushes, obstacles and model of a scenario file.
    pub scenario: Option<Scenario>,
    /// Render the robot (and the obstacles) at this simulated time into this PNG.
    pub snapshot: Option<(f64, PathBuf)>,
}

/// Why serving stopped before it started, or failed.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error("cannot bind {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("socket: {0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Run(#[from] RunError),
}

/// Why the server ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndReason {
    Duration,
    Fall,
    Stopped,
}

/// What a serving session did.
#[derive(Debug)]
pub struct ServerReport {
    pub end: EndReason,
    /// Physics steps (one per packet in lockstep, per cycle in real time).
    pub steps: u64,
    /// Datagrams received that were valid controller packets / that were not.
    pub valid_packets: u64,
    pub rejected_packets: u64,
    /// Lockstep: packets that repeated the last one's sequence number (answered with the last
    /// reply, no step).
    pub duplicate_packets: u64,
    /// Real time: cycles that started late by more than one cycle, and cycles run with the
    /// input zeroed by the timeout.
    pub late_cycles: u64,
    pub timed_out_cycles: u64,
    /// The plant's true state at the controller's ticks.
    pub result: RunResult,
    /// The torques held at the end (the last valid controller packet's).
    pub final_torque: [f64; 10],
    /// The snapshot asked for: written, or why not.
    pub robot_image: Option<Result<PathBuf, String>>,
    pub robot_io: RobotIo,
    pub realtime: bool,
}

/// What the server tells its caller while it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServerEvent {
    /// Listening on this address (port 0 in the options: the port chosen).
    Listening(SocketAddr),
    /// The first valid packet came from this controller.
    Started(SocketAddr),
}

/// Serves until the duration, a fall, or `stop`.
pub fn serve(
    opts: &ServerOptions,
    stop: &AtomicBool,
    mut on_event: impl FnMut(ServerEvent),
) -> Result<ServerReport, ServerError> {
    let mut sc = match &opts.scenario {
        Some(sc) => sc.clone(),
        None => Scenario::parse(cassie_support::diag::SourceFile {
            name: "(sim-server)".into(),
            text: DEFAULT_WORLD.into(),
        })
        .map_err(|e| RunError::Scenario(e.into()))?,
    };
    sc.mujoco.robot_io = opts.robot_io;
    let socket = UdpSocket::bind(opts.bind).map_err(|source| ServerError::Bind {
        addr: opts.bind,
        source,
    })?;
    socket.set_read_timeout(Some(Duration::from_millis(50)))?;
    on_event(ServerEvent::Listening(socket.local_addr()?));
    let model = opts
        .model
        .clone()
        .or_else(|| sc.mujoco.model.as_ref().map(PathBuf::from))
        .unwrap_or_else(default_scene_path);
    let mut plant = CassiePlant::with_model(&model, &sc)?;

    let max_packets = opts
        .duration_s
        .map(|d| (d / cassie_control::controller::CONTROL_DT_S).round() as u64 * 2);
    let n_ticks = max_packets.map_or(1 << 16, |p| (p / 2) as usize);
    let mut rec = Recorder::new(&sc, n_ticks, true);
    let mut buf = [0u8; 2048];
    let mut report = ServerReport {
        end: EndReason::Stopped,
        steps: 0,
        valid_packets: 0,
        rejected_packets: 0,
        duplicate_packets: 0,
        late_cycles: 0,
        timed_out_cycles: 0,
        result: Recorder::new(&sc, 0, true).finish(None),
        final_torque: [0.0; 10],
        robot_image: None,
        robot_io: opts.robot_io,
        realtime: opts.realtime,
    };
    // Start on the first valid packet.
    let (mut peer, first) = loop {
        if stop.load(Ordering::Relaxed) {
            report.result = rec.finish(None);
            return Ok(report);
        }
        match socket.recv_from(&mut buf) {
            Ok((n, addr)) if valid(&buf[..n]) => {
                report.valid_packets += 1;
                break (addr, buf[..n].to_vec());
            }
            Ok(_) => report.rejected_packets += 1,
            Err(e) if is_timeout(&e) => continue,
            Err(e) => return Err(e.into()),
        }
    };
    on_event(ServerEvent::Started(peer));
    let mut pending: Option<Vec<u8>> = Some(first);
    let mut last_reply: Option<[u8; ROBOT_PACKET_LEN]> = None;
    let mut snapshot = Snapshot {
        at: opts.snapshot.clone(),
        obstacles: sc.obstacles.clone(),
        image: None,
    };
    let end = if opts.realtime {
        socket.set_nonblocking(true)?;
        let mut next = Instant::now();
        let mut last_rx = Instant::now();
        let mut packet = [0u8; CONTROLLER_PACKET_LEN];
        loop {
            if stop.load(Ordering::Relaxed) {
                break EndReason::Stopped;
            }
            // The newest valid packet since the last cycle.
            let mut newest = pending.take().map(|p| {
                packet.copy_from_slice(&p);
                packet
            });
            loop {
                match socket.recv_from(&mut buf) {
                    Ok((n, addr)) if valid(&buf[..n]) => {
                        report.valid_packets += 1;
                        packet.copy_from_slice(&buf[..n]);
                        newest = Some(packet);
                        peer = addr;
                        last_rx = Instant::now();
                    }
                    Ok(_) => report.rejected_packets += 1,
                    Err(e) if is_timeout(&e) => break,
                    Err(e) => return Err(e.into()),
                }
            }
            if last_rx.elapsed() > INPUT_TIMEOUT {
                plant.robot_mut().zero_input();
                report.timed_out_cycles += 1;
            }
            let end = step(
                &mut plant,
                newest.as_ref().map(|p| &p[..]),
                &mut rec,
                &socket,
                peer,
                &mut last_reply,
            )?;
            snapshot.take(&mut plant);
            match end {
                Some(e) => break e,
                None if max_packets.is_some_and(|m| plant.packets() >= m) => {
                    break EndReason::Duration;
                }
                None => {}
            }
            next += CYCLE;
            let now = Instant::now();
            if now > next + CYCLE {
                report.late_cycles += 1;
                next = now;
            } else if next > now {
                std::thread::sleep(next - now);
            }
        }
    } else {
        // The sequence number of the last packet stepped on: a packet carrying it again is the
        // controller repeating itself (knocking before the server had started, or retransmitting
        // after a lost reply). It gets the last reply again and no step, so lockstep keeps one
        // step per controller packet whatever the start-up timing or a loss.
        let mut last_seq: Option<u8> = None;
        loop {
            if let Some(p) = pending.take() {
                let seq = decode_controller_packet(&p).ok().map(|(h, _)| h.seq);
                if seq.is_some() && seq == last_seq {
                    report.duplicate_packets += 1;
                    if let Some(r) = &last_reply {
                        let _ = socket.send_to(r, peer);
                    }
                    continue;
                }
                last_seq = seq.or(last_seq);
                let end = step(
                    &mut plant,
                    Some(&p),
                    &mut rec,
                    &socket,
                    peer,
                    &mut last_reply,
                )?;
                snapshot.take(&mut plant);
                if let Some(e) = end {
                    break e;
                }
                if max_packets.is_some_and(|m| plant.packets() >= m) {
                    break EndReason::Duration;
                }
            }
            if stop.load(Ordering::Relaxed) {
                break EndReason::Stopped;
            }
            match socket.recv_from(&mut buf) {
                Ok((n, addr)) => {
                    if valid(&buf[..n]) {
                        report.valid_packets += 1;
                    } else {
                        report.rejected_packets += 1;
                    }
                    // An invalid packet still takes its step (the last valid input is held):
                    // the controller is waiting for the answer.
                    peer = addr;
                    pending = Some(buf[..n].to_vec());
                }
                Err(e) if is_timeout(&e) => {}
                Err(e) => return Err(e.into()),
            }
        }
    };
    report.end = end;
    report.steps = plant.packets();
    report.robot_image = snapshot.image;
    report.final_torque = plant.robot().held_torque();
    report.result = rec.finish(None);
    Ok(report)
}

/// One physics step with `packet`, the reply sent to `peer`, the plant's truth recorded.
/// `Some` ends the run.
fn step(
    plant: &mut CassiePlant,
    packet: Option<&[u8]>,
    rec: &mut Recorder,
    socket: &UdpSocket,
    peer: SocketAddr,
    last_reply: &mut Option<[u8; ROBOT_PACKET_LEN]>,
) -> Result<Option<EndReason>, ServerError> {
    let t_s = plant.next_time();
    let p = match plant.on_packet(packet) {
        Ok(p) => p,
        Err(_) => {
            rec.event(diverged(t_s));
            return Ok(Some(EndReason::Fall));
        }
    };
    // A controller that has gone away is not an error of the simulator.
    let _ = socket.send_to(&p.bytes, peer);
    *last_reply = Some(p.bytes);
    if let Some(truth) = p.truth {
        rec.push_plant(t_s, truth);
    }
    if let Some(f) = p.fall {
        rec.event(fall_event(&f));
        return Ok(Some(EndReason::Fall));
    }
    Ok(None)
}

/// A robot image to take once simulated time reaches `at`.
struct Snapshot {
    at: Option<(f64, PathBuf)>,
    obstacles: Vec<cassie_scenario::scenario::Obstacle>,
    image: Option<Result<PathBuf, String>>,
}

impl Snapshot {
    fn take(&mut self, plant: &mut CassiePlant) {
        let t_s = plant.next_time();
        let Some((_, path)) = self.at.as_ref().filter(|(at, _)| t_s >= *at) else {
            return;
        };
        // The obstacles where they are at the state rendered (its time, not the one asked for).
        let now = plant.robot().sim().time();
        let markers = obstacle_markers(&self.obstacles, now);
        self.image = Some(
            plant
                .robot_mut()
                .sim_mut()
                .render_png_with(path, 960, 720, RenderView::default(), &markers)
                .map(|()| path.clone())
                .map_err(|e| e.to_string()),
        );
        self.at = None;
    }
}

fn valid(bytes: &[u8]) -> bool {
    decode_controller_packet(bytes).is_ok()
}

/// No datagram now: a timeout, or a signal (Ctrl-C) interrupting the wait.
fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::Interrupted
    )
}

/// The world without a scenario file: MuJoCo Cassie alone.
const DEFAULT_WORLD: &str = r#"
name = "sim-server"
duration_s = 3600.0
backend = "mujoco"
[command]
kind = "hold"
"#;

/// `server.json`: how a serving session went, judged on the plant's true state.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ServerSummary {
    /// `duration`, `fall` or `stopped`.
    pub end: &'static str,
    pub realtime: bool,
    pub robot_io: &'static str,
    pub steps: u64,
    pub simulated_s: f64,
    pub valid_packets: u64,
    pub rejected_packets: u64,
    pub duplicate_packets: u64,
    pub late_cycles: u64,
    pub timed_out_cycles: u64,
    /// The fall detector's finding, if the robot fell.
    pub fall: Option<String>,
    pub first_collision_t_s: Option<f64>,
    pub min_clearance_m: Option<f64>,
}

impl ServerSummary {
    pub fn of(r: &ServerReport) -> ServerSummary {
        use cassie_scenario::summary::EventKind;
        let records = &r.result.log.records;
        ServerSummary {
            end: match r.end {
                EndReason::Duration => "duration",
                EndReason::Fall => "fall",
                EndReason::Stopped => "stopped",
            },
            realtime: r.realtime,
            robot_io: r.robot_io.as_str(),
            steps: r.steps,
            simulated_s: r.steps as f64 * 0.0005,
            valid_packets: r.valid_packets,
            rejected_packets: r.rejected_packets,
            duplicate_packets: r.duplicate_packets,
            late_cycles: r.late_cycles,
            timed_out_cycles: r.timed_out_cycles,
            fall: r.result.events.iter().find_map(|e| match e.kind {
                EventKind::Fall { what } => Some(format!("{what} at t = {:.3} s", e.t_s)),
                _ => None,
            }),
            first_collision_t_s: r
                .result
                .events
                .iter()
                .find(|e| matches!(e.kind, EventKind::Collision { .. }))
                .map(|e| e.t_s),
            min_clearance_m: records
                .iter()
                .map(|x| x.clearance_m)
                .filter(|c| c.is_finite())
                .min_by(f64::total_cmp),
        }
    }
}

/// Writes `plant.csv` (the plant's true state at the controller's ticks, as an in-process run
/// writes it) and `server.json` into `dir` (created if missing).
pub fn write_outputs(
    dir: &std::path::Path,
    r: &ServerReport,
) -> Result<Vec<PathBuf>, std::io::Error> {
    use std::io::Write;
    std::fs::create_dir_all(dir)?;
    let plant = dir.join("plant.csv");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&plant)?);
    cassie_scenario::report::write_plant_csv(&r.result.log, &mut w)?;
    w.flush()?;
    let json = dir.join("server.json");
    let text =
        serde_json::to_string_pretty(&ServerSummary::of(r)).map_err(std::io::Error::other)?;
    std::fs::write(&json, text + "\n")?;
    Ok(vec![plant, json])
}
