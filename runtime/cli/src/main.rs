//! `cassie-avoid`: the user's commands.
//!
//! - `run <scenario.toml> --out DIR`: simulate a scenario in process (MuJoCo Cassie or the
//!   reduced model); write `log.csv`, `plant.csv`, `timing.csv`, `summary.json` and plots.
//! - `sweep <scenario.toml>`: the scenario and nearby variants ([`cassie_scenario::sweep`]) side
//!   by side.
//! - `table1`: the paper's Table I grid (W_avoid x theta_ub on the mode-switch setup) in
//!   parallel, ours beside the paper's ([`cassie_scenario::table1`], [`cassie_sim::table1`]).
//! - `sim-server`: MuJoCo Cassie on the robot side of Cassie's UDP protocol.
//! - `control <scenario.toml> --robot ADDR --out DIR`: the controller process (as
//!   `cassie-control`), against the simulator server or the robot.

use cassie_scenario::{RobotIo, Scenario};
use cassie_sim::faults::{self, FaultPlan};
use cassie_sim::server::{EndReason, ServerEvent, ServerOptions};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::Write;
use std::net::ToSocketAddrs;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Parser)]
#[command(
    name = "cassie-avoid",
    version,
    about = "Real-time dynamic bipedal avoidance for Cassie"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scenario in simulation and write its logs, summary and plots.
    Run(RunArgs),
    /// Run a scenario and nearby variants (other QP solver, pelvis 5 cm lower and higher, the
    /// other state source, 30 % longer; with --seeds N also N other IMU error seeds) and print
    /// whether each ends as the scenario does.
    Sweep {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Also run the scenario with the next N seeds of the simulated IMU's errors
        /// (`[mujoco] sensor_seed`; MuJoCo with `robot_io = "cassie"` only).
        #[arg(long, value_name = "N", default_value_t = 0)]
        seeds: u64,
    },
    /// Run the paper's Table I: the mode-switch scenario for W_avoid (stand.w_avoid) in
    /// {500, 1500, 2500, 3500, 4500} x theta_ub in {0.01, 0.05, 0.1, 0.2}, W_target 2500, cells in
    /// parallel; print each cell as it finishes, then ours beside the paper's; write
    /// table1.csv, table1.json, table1.png and cells/<cell>.json (each cell's summary).
    Table1(Table1Args),
    /// Push the standing robot on the pelvis in each direction with each force (0.2 s at 3 s),
    /// pushes in parallel; print each as it finishes, then the table (stance, stepped and stood
    /// again, still stepping, fell) and the largest push survived per direction; write
    /// pushes.csv, pushes.json, pushes.png and pushes/<push>.json (each push's summary).
    Pushes(PushesArgs),
    /// Serve MuJoCo Cassie over Cassie's UDP protocol, as Agility's simulator does: lockstep by
    /// default (one 0.5 ms step per controller packet), or real time at 2 kHz.
    ///
    /// Fault injection (the options under "Fault injection") acts on the packets the server
    /// sends to the controller, drawn from a seeded generator: the same seed and options give
    /// the same faults on every run, packet by packet (a packet's draws depend on the seed, its
    /// physics step and, in lockstep, how often it was retransmitted; not on timing). Times are
    /// simulated seconds. Loss, duplicates, corruption, NaN, a frozen IMU and the e-stop work in
    /// both modes (in lockstep a lost reply is recovered by the controller's retransmission
    /// after 20 ms, which draws again); delay, jitter, reordering and link-down need
    /// --realtime. The server also checks every controller packet: a torque not finite or
    /// beyond its motor's limit is counted in server.json (`unsafe_torque_packets`).
    SimServer(Box<SimServerArgs>),
    /// Run a scenario's controller against a robot over UDP (the same as `cassie-control`).
    Control(cassie_robot::cli::ControlArgs),
}

#[derive(clap::Args)]
struct RunArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Skip the PNG plots.
    #[arg(long)]
    no_plots: bool,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
    /// Backend mujoco: render the robot at this time (s) into <out>/robot.png, where an
    /// offscreen renderer (EGL) is available.
    #[arg(long, value_name = "T_S")]
    robot_image: Option<f64>,
    /// Backend mujoco: write a video of the run (the robot and the obstacles, 30 frames per
    /// simulated second, 640x480, H.264) into <out>/video.mp4; needs ffmpeg (`cargo xtask
    /// setup`) and an offscreen renderer (EGL; without one the run goes on without video).
    #[arg(long)]
    video: bool,
    /// Backend mujoco: the robot at these simulated times (s, increasing, at most 8) side by
    /// side, each labelled with its time, into <out>/snapshots.png.
    #[arg(long, value_name = "T1,T2,...", value_parser = parse_snapshots)]
    snapshots: Option<SnapshotList>,
}

/// A `--snapshots` list (one value; clap would take a bare `Vec` as repeated arguments).
#[derive(Clone)]
struct SnapshotList(Vec<f64>);

fn parse_snapshots(s: &str) -> Result<SnapshotList, String> {
    cassie_sim::capture::parse_snapshot_times(s).map(SnapshotList)
}

#[derive(clap::Args)]
struct Table1Args {
    /// The plant: `mujoco` (full Cassie, specs/scenarios/mujoco/mode_switch.toml) or `lipm`
    /// (reduced model, specs/scenarios/mode_switch.toml).
    #[arg(long, default_value = "mujoco", value_parser = ["mujoco", "lipm"])]
    backend: String,
    /// Cells run at once (default: the available cores).
    #[arg(long, value_name = "N", value_parser = parse_jobs)]
    jobs: Option<usize>,
    /// The theta_ub rows, comma-separated (default: the paper's 0.01,0.05,0.1,0.2).
    #[arg(long, value_name = "LIST", value_parser = parse_theta_list)]
    theta: Option<ThetaList>,
    /// Backend mujoco: the state the controller uses, overriding the scenario's `[mujoco] state`.
    #[arg(long, value_parser = ["estimated", "ground_truth"])]
    state: Option<String>,
    /// Another base scenario instead of the backend's mode-switch file (its backend must be
    /// --backend's).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Output directory (default: out/table1-<backend>).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
struct PushesArgs {
    /// Forces, N, comma-separated (default 50,100,150,200).
    #[arg(long, value_name = "LIST", value_parser = parse_force_list)]
    forces: Option<ForceList>,
    /// Directions, comma-separated, of forward, backward, left, right (default all).
    #[arg(long, value_name = "LIST", value_parser = parse_direction_list)]
    directions: Option<DirectionList>,
    /// Pushes run at once (default: the available cores).
    #[arg(long, value_name = "N", value_parser = parse_jobs)]
    jobs: Option<usize>,
    /// The state the controller uses, overriding the scenario's `[mujoco] state`.
    #[arg(long, value_parser = ["estimated", "ground_truth"])]
    state: Option<String>,
    /// Stance only: the planner never steps (`[planner] stepping = false`).
    #[arg(long)]
    stance_only: bool,
    /// Another base scenario (MuJoCo, standing) instead of
    /// specs/scenarios/mujoco/push_step_lateral.toml; its own pushes are replaced.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Output directory (default: out/pushes).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Clone)]
struct ForceList(Vec<f64>);

fn parse_force_list(s: &str) -> Result<ForceList, String> {
    cassie_scenario::pushes::parse_forces(s).map(ForceList)
}

#[derive(Clone)]
struct DirectionList(Vec<cassie_scenario::pushes::Direction>);

fn parse_direction_list(s: &str) -> Result<DirectionList, String> {
    cassie_scenario::pushes::parse_directions(s).map(DirectionList)
}

/// A `--state` value (clap admits only the names of `StateSource::NAMED`).
fn state_arg(name: &str) -> cassie_scenario::scenario::StateSource {
    cassie_scenario::scenario::StateSource::from_name(name)
        .unwrap_or(cassie_scenario::scenario::StateSource::Estimated)
}

/// `--jobs`, or the available cores.
fn jobs_or_cores(jobs: Option<usize>) -> usize {
    jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    })
}

fn parse_jobs(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("jobs must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(_) => Err(format!("`{s}` is not a number of threads")),
    }
}

/// A `--theta` list (one value; clap would take a bare `Vec` as repeated arguments).
#[derive(Clone)]
struct ThetaList(Vec<f64>);

fn parse_theta_list(s: &str) -> Result<ThetaList, String> {
    cassie_scenario::table1::parse_thetas(s).map(ThetaList)
}

#[derive(clap::Args)]
struct SimServerArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:25000")]
    bind: String,
    /// Run at 2 kHz on the wall clock, reusing the last input (zeroed after 10 ms without
    /// packets).
    #[arg(long)]
    realtime: bool,
    /// Stop after this much simulated time, seconds (default: until Ctrl-C or a fall).
    #[arg(long, value_name = "T")]
    duration_s: Option<f64>,
    /// MJCF of the robot (default: the scenario's, else the vendored Cassie).
    #[arg(long)]
    model: Option<PathBuf>,
    /// The robot's interface: `cassie` (quantised encoders, filters, torque delay and
    /// limits; the default unless the scenario file sets `[mujoco] robot_io`) or `ideal`.
    #[arg(long, value_parser = ["cassie", "ideal"])]
    robot_io: Option<String>,
    /// A scenario file whose pushes, obstacles and model to simulate.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Write the plant's true state (`plant.csv`) and `server.json` here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Render the robot and the obstacles at this simulated time (s) into <out>/robot.png
    /// (needs --out; offscreen EGL where available).
    #[arg(long, value_name = "T_S", requires = "out")]
    robot_image: Option<f64>,
    #[command(flatten)]
    faults: FaultArgs,
}

/// Faults on the robot -> controller packets (see `sim-server --help`).
#[derive(clap::Args)]
#[command(next_help_heading = "Fault injection (robot -> controller packets)")]
struct FaultArgs {
    /// Seed of every fault draw.
    #[arg(long, value_name = "N", default_value_t = 0)]
    fault_seed: u64,
    /// Drop each packet with probability P.
    #[arg(long, value_name = "P", value_parser = faults::parse_probability)]
    loss: Option<f64>,
    /// Delay every packet by D ms (needs --realtime; sent at the first 0.5 ms cycle after its
    /// time).
    #[arg(long, value_name = "D", value_parser = faults::parse_millis)]
    delay_ms: Option<f64>,
    /// Add a uniform 0..J ms delay per packet (needs --realtime; packets may then reorder).
    #[arg(long, value_name = "J", value_parser = faults::parse_millis)]
    jitter_ms: Option<f64>,
    /// Send each packet twice (back to back) with probability P.
    #[arg(long, value_name = "P", value_parser = faults::parse_probability)]
    duplicate: Option<f64>,
    /// With probability P hold a packet back and send it right after the next one (needs
    /// --realtime).
    #[arg(long, value_name = "P", value_parser = faults::parse_probability)]
    reorder: Option<f64>,
    /// With probability P flip exactly one random bit of the packet's cassie_out_t bytes (never
    /// the 2-byte header).
    #[arg(long, value_name = "P", value_parser = faults::parse_probability)]
    corrupt: Option<f64>,
    /// Send nothing while simulated time is in [T0, T1), seconds (needs --realtime); packets
    /// queued by a delay and due meanwhile are lost too. Repeatable.
    #[arg(long, value_name = "T0..T1", value_parser = faults::parse_window)]
    link_down: Vec<faults::TimeWindow>,
    /// From simulated time T on, NaN in one field of every packet. SENSOR: imu.gyro
    /// (vectorNav angularVelocity[0]), imu.accel (linearAcceleration[0]), imu.orientation
    /// (orientation[0]), imu.mag (magneticField[0]); <motor>.position|velocity|torque for a
    /// motor left-hip-roll, left-hip-yaw, left-hip-pitch, left-knee, left-foot, right-...;
    /// <joint>.position|velocity for a joint encoder left-shin, left-tarsus, left-foot-joint,
    /// right-... . Repeatable.
    #[arg(long, value_name = "SENSOR@T", value_parser = faults::parse_nan)]
    nan: Vec<faults::NanFault>,
    /// While simulated time is in [T0, T1), the whole pelvis.vectorNav block repeats its bytes
    /// of the first packet at/after T0. Repeatable.
    #[arg(long, value_name = "T0..T1", value_parser = faults::parse_window)]
    freeze_imu: Vec<faults::TimeWindow>,
    /// From simulated time T on, radio channel 8 is 0: the robot reports it and turns the
    /// torque off (safe torque off), as Cassie does on the operator's e-stop.
    #[arg(long, value_name = "T", value_parser = faults::parse_time)]
    radio_estop: Option<f64>,
}

impl FaultArgs {
    fn plan(self) -> FaultPlan {
        FaultPlan {
            seed: self.fault_seed,
            loss: self.loss.unwrap_or(0.0),
            delay_ms: self.delay_ms.unwrap_or(0.0),
            jitter_ms: self.jitter_ms.unwrap_or(0.0),
            duplicate: self.duplicate.unwrap_or(0.0),
            reorder: self.reorder.unwrap_or(0.0),
            corrupt: self.corrupt.unwrap_or(0.0),
            link_down: self.link_down,
            nan: self.nan,
            freeze_imu: self.freeze_imu,
            radio_estop_s: self.radio_estop,
        }
    }
}

/// Runs shorter than this (simulated seconds) get no progress bar.
const PROGRESS_MIN_S: f64 = 3.0;

fn report(e: &dyn miette::Diagnostic) {
    let mut s = String::new();
    let h = miette::GraphicalReportHandler::new();
    if h.render_report(&mut s, e).is_err() {
        s = e.to_string();
    }
    eprintln!("{s}");
}

fn load(path: &std::path::Path) -> Result<Scenario, ExitCode> {
    Scenario::load(path).map_err(|e| {
        report(&e);
        ExitCode::from(2)
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Cmd::Run(args) => run(args),
        Cmd::Sweep { scenario, seeds } => sweep(&scenario, seeds),
        Cmd::Table1(args) => table1(args),
        Cmd::Pushes(args) => pushes(args),
        Cmd::SimServer(args) => sim_server(*args),
        Cmd::Control(args) => cassie_robot::cli::main_with(args),
    }
}

fn run(args: RunArgs) -> ExitCode {
    let sc = match load(&args.scenario) {
        Ok(sc) => sc,
        Err(code) => return code,
    };
    let out = &args.out;
    let capture = cassie_sim::capture::CaptureRequest {
        video: args.video.then(|| out.join("video.mp4")),
        snapshots: args
            .snapshots
            .map(|SnapshotList(times)| (times, out.join("snapshots.png"))),
    };
    // Mistakes in what to capture are reported before anything is run or written.
    if let Err(e) = capture.check(&sc) {
        report(&e);
        return ExitCode::from(2);
    }
    if (args.robot_image.is_some() || !capture.is_empty())
        && let Err(e) = std::fs::create_dir_all(out)
    {
        eprintln!("cannot create {}: {e}", out.display());
        return ExitCode::FAILURE;
    }
    let bar = (!args.quiet && sc.duration_s >= PROGRESS_MIN_S).then(|| {
        let b = ProgressBar::new(1000);
        b.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {percent:>3}% {elapsed}/{duration}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_message(format!("{} ({:.1} s simulated)", sc.name, sc.duration_s));
        b
    });
    let image_path = out.join("robot.png");
    let snapshot = args
        .robot_image
        .filter(|t| t.is_finite() && *t >= 0.0)
        .map(|t| (t, image_path.as_path()));
    let result = cassie_sim::simulate_with_capture(&sc, snapshot, &capture, |f| {
        if let Some(b) = &bar {
            b.set_position((f * 1000.0) as u64);
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let (result, summary, captured) = match result {
        Ok(r) => r,
        Err(e) => {
            report(&e);
            return ExitCode::from(2);
        }
    };
    match cassie_sim::write_outputs(out, &result, &summary, !args.no_plots) {
        Ok(o) => {
            print_run(&summary, &o);
            print_pictures(&result.robot_image, &captured);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The summary line of a run and the files it wrote.
fn print_run(summary: &cassie_scenario::summary::Summary, o: &cassie_sim::run::Outputs) {
    // stdout may be a closed pipe (`| head`): losing these lines is fine, panicking is not.
    let mut stdout = std::io::stdout().lock();
    let _ = writeln!(
        stdout,
        "{}: outcome {:?} | min clearance {} | switches {} | steps {} | max rho_input {:.4} m | solves {} (median {:.0} us, p95 {:.0} us, failures {}, fallbacks {})",
        summary.scenario,
        summary.outcome,
        summary
            .min_clearance_m
            .map_or("-".into(), |c| format!("{c:.3} m")),
        summary.mode_switches.len(),
        summary.steps_taken,
        summary.max_rho_input,
        summary.solve.count,
        summary.solve.median_us,
        summary.solve.p95_us,
        summary.solve.failures,
        summary.solve.fallbacks,
    );
    for p in o.logs.iter().chain([&o.summary_json]).chain(&o.plots) {
        let _ = writeln!(stdout, "wrote {}", p.display());
    }
}

/// Where the robot image, the video and the snapshot strip went, or why one is missing (the
/// run itself succeeded either way).
fn print_pictures(
    robot_image: &Option<Result<PathBuf, String>>,
    captured: &cassie_sim::capture::CaptureReport,
) {
    let mut stdout = std::io::stdout().lock();
    match robot_image {
        Some(Ok(p)) => {
            let _ = writeln!(stdout, "wrote {}", p.display());
        }
        Some(Err(why)) => eprintln!("no robot image: {why}"),
        None => {}
    }
    match &captured.video {
        Some(Ok(v)) => {
            let ms = |d: std::time::Duration| 1e3 * d.as_secs_f64() / f64::from(v.frames);
            let _ = writeln!(
                stdout,
                "wrote {}: {} frames, {:.2} s at {} fps (render {:.1} ms/frame, encode {:.1} ms/frame)",
                v.path.display(),
                v.frames,
                v.seconds(),
                v.fps,
                ms(v.render),
                ms(v.encode),
            );
        }
        Some(Err(why)) => eprintln!("no video: {why}"),
        None => {}
    }
    match &captured.snapshots {
        Some(Ok(s)) => {
            let times: Vec<String> = s.times_s.iter().map(|t| format!("{t}")).collect();
            let _ = writeln!(
                stdout,
                "wrote {}: {} of {} snapshots ({} s), {}x{}",
                s.path.display(),
                s.times_s.len(),
                s.requested,
                times.join(", "),
                s.size.0,
                s.size.1,
            );
        }
        Some(Err(why)) => eprintln!("no snapshots: {why}"),
        None => {}
    }
}

/// `cassie-avoid sweep`: each variant's row is printed as soon as it has run (a sweep of a
/// MuJoCo scenario takes several times its duration).
fn sweep(path: &std::path::Path, seeds: u64) -> ExitCode {
    let sc = match load(path) {
        Ok(sc) => sc,
        Err(code) => return code,
    };
    let variants = match cassie_scenario::sweep::variants_with_seeds(&sc, seeds) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::from(2);
        }
    };
    let mut stdout = std::io::stdout().lock();
    let _ = writeln!(stdout, "{}: sweep", sc.name);
    let _ = writeln!(stdout, "{}", cassie_scenario::sweep::HEADER);
    let mut nominal = None;
    let mut others = Vec::new();
    // variants() puts the nominal scenario first.
    for (i, v) in variants.into_iter().enumerate() {
        let outcome = match cassie_sim::simulate(&v.scenario, |_| {}) {
            Ok((_, s)) => {
                let _ = writeln!(stdout, "{}", cassie_scenario::sweep::row(&v.name, &s));
                Some(s.outcome)
            }
            Err(e) => {
                let _ = writeln!(stdout, "{:<29} error: {e}", v.name);
                None
            }
        };
        let _ = stdout.flush();
        if i == 0 {
            nominal = outcome;
        } else {
            others.push(outcome);
        }
    }
    match nominal {
        Some(n) => {
            let k = cassie_scenario::sweep::agreeing(n, &others);
            let _ = writeln!(
                stdout,
                "{k} of {} variants end as the nominal run does ({})",
                others.len(),
                n.code()
            );
            ExitCode::SUCCESS
        }
        None => ExitCode::FAILURE,
    }
}

/// `cassie-avoid table1`: each cell's line is printed as it finishes, then the table.
fn table1(args: Table1Args) -> ExitCode {
    use cassie_scenario::table1 as t1;
    let backend = match args.backend.as_str() {
        "lipm" => cassie_scenario::Backend::Lipm,
        _ => cassie_scenario::Backend::Mujoco,
    };
    let path = args
        .scenario
        .clone()
        .unwrap_or_else(|| cassie_sim::table1::scenario_path(backend));
    let mut base = match load(&path) {
        Ok(sc) => sc,
        Err(code) => return code,
    };
    if base.backend != backend {
        eprintln!(
            "error: {} is a scenario for the other backend than --backend {}",
            path.display(),
            args.backend
        );
        return ExitCode::from(2);
    }
    if let Some(state) = &args.state {
        if backend != cassie_scenario::Backend::Mujoco {
            eprintln!(
                "error: --state applies to --backend mujoco only (the reduced model reads its exact state)"
            );
            return ExitCode::from(2);
        }
        base.mujoco.state = state_arg(state);
    }
    let thetas = args.theta.map_or_else(|| t1::THETA_UB.to_vec(), |t| t.0);
    let cells = t1::grid(&thetas);
    if let Some(e) = cells
        .iter()
        .find_map(|&c| t1::cell_scenario(&base, c).err())
    {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let jobs = jobs_or_cores(args.jobs);
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from(format!("out/table1-{}", args.backend)));
    let state = match backend {
        cassie_scenario::Backend::Mujoco => base.mujoco.state.name(),
        cassie_scenario::Backend::Lipm => "exact",
    };
    let what = format!(
        "{} ({}, state {state}), {} cells",
        base.name,
        args.backend,
        cells.len()
    );
    println!(
        "table1: {what} on {jobs} threads, {:.0} s simulated each",
        base.duration_s
    );
    let start = std::time::Instant::now();
    let results = cassie_sim::table1::run_cells(&base, &cells, jobs, |r, done, total| {
        let mut stdout = std::io::stdout().lock();
        let _ = writeln!(stdout, "{}", t1::progress_line(r, done, total));
        let _ = stdout.flush();
    });
    let results = match results {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            if let cassie_sim::table1::Table1Error::Run { source, .. } = &e {
                report(source);
            }
            return ExitCode::FAILURE;
        }
    };
    let wall = start.elapsed().as_secs_f64();
    let mut stdout = std::io::stdout().lock();
    let _ = writeln!(stdout, "\nTable I, {what}:");
    let _ = write!(stdout, "{}", t1::table_text(&results));
    let _ = writeln!(stdout, "wall clock {wall:.1} s on {jobs} threads");
    let title = format!("Table I — {} ({}, state {state})", base.name, args.backend);
    match t1::write_outputs(&out, &results, &title) {
        Ok(w) => {
            for p in [&w.csv, &w.json, &w.png] {
                let _ = writeln!(stdout, "wrote {}", p.display());
            }
            let _ = writeln!(
                stdout,
                "wrote {} cell summaries in {}",
                w.cell_summaries.len(),
                out.join("cells").display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn pushes(args: PushesArgs) -> ExitCode {
    use cassie_scenario::pushes as p;
    let path = args
        .scenario
        .clone()
        .unwrap_or_else(cassie_sim::pushes::scenario_path);
    let mut base = match load(&path) {
        Ok(sc) => sc,
        Err(code) => return code,
    };
    if let Some(state) = &args.state {
        base.mujoco.state = state_arg(state);
    }
    if args.stance_only {
        base.allow_stepping = false;
    }
    let forces = args.forces.map_or_else(|| p::FORCES_N.to_vec(), |f| f.0);
    let dirs = args
        .directions
        .map_or_else(|| p::DIRECTIONS.to_vec(), |d| d.0);
    let cells = p::grid(&dirs, &forces);
    if let Some(e) = cells.iter().find_map(|&c| p::push_scenario(&base, c).err()) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let jobs = jobs_or_cores(args.jobs);
    let out = args.out.unwrap_or_else(|| PathBuf::from("out/pushes"));
    let state = base.mujoco.state.name();
    let what = format!(
        "{} (state {state}, robot I/O {}{}), {} pushes",
        base.name,
        base.mujoco.robot_io.as_str(),
        if base.allow_stepping {
            ""
        } else {
            ", stance only"
        },
        cells.len()
    );
    println!(
        "pushes: {what} on {jobs} threads, {:.0} s simulated each",
        base.duration_s
    );
    let start = std::time::Instant::now();
    let results = cassie_sim::pushes::run_pushes(&base, &cells, jobs, |r, done, total| {
        let mut stdout = std::io::stdout().lock();
        let _ = writeln!(stdout, "{}", p::progress_line(r, done, total));
        let _ = stdout.flush();
    });
    let results = match results {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            if let cassie_sim::pushes::PushesError::Run { source, .. } = &e {
                report(source);
            }
            return ExitCode::FAILURE;
        }
    };
    let wall = start.elapsed().as_secs_f64();
    let mut stdout = std::io::stdout().lock();
    let _ = writeln!(stdout, "\nPushes, {what}:");
    let _ = write!(stdout, "{}", p::table_text(&results));
    let _ = writeln!(stdout, "wall clock {wall:.1} s on {jobs} threads");
    let title = format!(
        "Pushes — {} (state {state}, robot I/O {})",
        base.name,
        base.mujoco.robot_io.as_str()
    );
    match p::write_outputs(&out, &results, &title) {
        Ok(w) => {
            for f in [&w.csv, &w.json, &w.png] {
                let _ = writeln!(stdout, "wrote {}", f.display());
            }
            let _ = writeln!(
                stdout,
                "wrote {} push summaries in {}",
                w.summaries.len(),
                out.join("pushes").display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn sim_server(args: SimServerArgs) -> ExitCode {
    let SimServerArgs {
        bind,
        realtime,
        duration_s,
        model,
        robot_io,
        scenario,
        out,
        robot_image,
        faults,
    } = args;
    let faults = faults.plan();
    if let Err(e) = faults.check(realtime) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let robot_io = robot_io.as_deref();
    let snapshot = match (robot_image, &out) {
        (Some(t), Some(dir)) if t.is_finite() && t >= 0.0 => {
            if let Err(e) = std::fs::create_dir_all(dir) {
                eprintln!("cannot create {}: {e}", dir.display());
                return ExitCode::FAILURE;
            }
            Some((t, dir.join("robot.png")))
        }
        (Some(t), _) => {
            eprintln!("error: --robot-image {t} is not a time in seconds");
            return ExitCode::from(2);
        }
        _ => None,
    };
    let bind = match bind.to_socket_addrs().map(|mut a| a.next()) {
        Ok(Some(a)) => a,
        _ => {
            eprintln!("error: --bind `{bind}` is not an address");
            return ExitCode::from(2);
        }
    };
    if duration_s.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
        eprintln!("error: --duration-s must be a positive number of seconds");
        return ExitCode::from(2);
    }
    let scenario = match scenario.map(|p| load(&p)).transpose() {
        Ok(s) => s,
        Err(code) => return code,
    };
    let opts = ServerOptions {
        bind,
        realtime,
        duration_s,
        model,
        robot_io: match robot_io {
            Some("ideal") => RobotIo::Ideal,
            Some(_) => RobotIo::Cassie,
            None => scenario
                .as_ref()
                .filter(|s| s.mujoco.robot_io_given)
                .map_or(RobotIo::Cassie, |s| s.mujoco.robot_io),
        },
        scenario,
        snapshot,
        faults,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("warning: Ctrl-C will not stop the server cleanly: {e}");
    }
    let mode = if realtime {
        "real time, 2 kHz"
    } else {
        "lockstep"
    };
    let io = opts.robot_io.as_str();
    let report_ = match cassie_sim::server::serve(&opts, &stop, |e| match e {
        ServerEvent::Listening(addr) => eprintln!(
            "sim-server: MuJoCo Cassie ({io} I/O, {mode}) on {addr}; waiting for the controller's first packet"
        ),
        ServerEvent::Started(peer) => eprintln!("sim-server: started by {peer}"),
    }) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let simulated = report_.steps as f64 * 0.0005;
    let end = match report_.end {
        EndReason::Duration => "duration",
        EndReason::Fall => "fall",
        EndReason::Stopped => "stopped",
        EndReason::Idle => "idle",
    };
    let fall = report_.result.events.iter().find_map(|e| match e.kind {
        cassie_scenario::summary::EventKind::Fall { what } => {
            Some(format!("{what} at {:.3} s", e.t_s))
        }
        _ => None,
    });
    println!(
        "sim-server: ended ({end}) after {simulated:.3} s simulated, {} steps; packets {} valid, {} rejected; late cycles {}, timed-out cycles {}{}",
        report_.steps,
        report_.valid_packets,
        report_.rejected_packets,
        report_.late_cycles,
        report_.timed_out_cycles,
        fall.as_ref()
            .map_or(String::new(), |f| format!("; fell: {f}")),
    );
    if report_.fault_plan.is_active() {
        let f = &report_.faults;
        println!(
            "sim-server: faults (seed {}): {} sent, dropped {} (loss) {} (link down), {} delayed, {} duplicated, {} reordered, {} corrupted, {} with NaN, {} with the IMU frozen{}",
            report_.fault_plan.seed,
            f.sent,
            f.dropped_loss,
            f.dropped_link_down,
            f.delayed,
            f.duplicated,
            f.reordered,
            f.corrupted,
            f.nan_injected,
            f.frozen_imu,
            f.estop_t_s
                .map_or(String::new(), |t| format!("; e-stop at {t:.4} s")),
        );
    }
    if report_.unsafe_torque_packets > 0 {
        println!(
            "sim-server: {} controller packets with a torque beyond its limit (max |tau| / limit {:.3})",
            report_.unsafe_torque_packets, report_.max_torque_ratio,
        );
    }
    match &report_.robot_image {
        Some(Ok(p)) => println!("wrote {}", p.display()),
        Some(Err(why)) => eprintln!("no robot image: {why}"),
        None => {}
    }
    if let Some(dir) = out {
        match cassie_sim::server::write_outputs(&dir, &report_) {
            Ok(paths) => {
                for p in paths {
                    println!("wrote {}", p.display());
                }
            }
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    ExitCode::SUCCESS
}
