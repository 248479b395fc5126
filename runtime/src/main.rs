//! `cassie-avoid run <scenario.toml> --out <dir>`: runs a scenario, writes a per-tick log
//! (`log.csv`), `summary.json` and PNG plots. `cassie-avoid sweep <scenario.toml>`: runs it and
//! nearby variants ([`runtime::sweep`]) and prints their outcomes side by side.

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use runtime::scenario::Scenario;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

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
    /// Run a scenario and write its log, summary and plots.
    Run {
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
    },
    /// Run a scenario and nearby variants (other QP solver, pelvis 5 cm lower and higher, the
    /// other state source, 30 % longer) and print whether each ends as the scenario does.
    Sweep {
        /// Scenario file (TOML).
        scenario: PathBuf,
    },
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    let (scenario, out, no_plots, quiet, robot_image) = match cli.command {
        Cmd::Run {
            scenario,
            out,
            no_plots,
            quiet,
            robot_image,
        } => (scenario, out, no_plots, quiet, robot_image),
        Cmd::Sweep { scenario } => return sweep(&scenario),
    };
    let sc = match Scenario::load(&scenario) {
        Ok(sc) => sc,
        Err(e) => {
            report(&e);
            return ExitCode::from(2);
        }
    };
    let bar = (!quiet && sc.duration_s >= PROGRESS_MIN_S).then(|| {
        let b = ProgressBar::new(1000);
        b.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {percent:>3}% {elapsed}/{duration}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_message(format!("{} ({:.1} s simulated)", sc.name, sc.duration_s));
        b
    });
    let image_path = out.join("robot.png");
    if robot_image.is_some()
        && let Err(e) = std::fs::create_dir_all(&out)
    {
        eprintln!("cannot create {}: {e}", out.display());
        return ExitCode::FAILURE;
    }
    let snapshot = robot_image
        .filter(|t| t.is_finite() && *t >= 0.0)
        .map(|t| (t, image_path.as_path()));
    let result = runtime::simulate_with_snapshot(&sc, snapshot, |f| {
        if let Some(b) = &bar {
            b.set_position((f * 1000.0) as u64);
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let (result, summary) = match result {
        Ok(r) => r,
        Err(e) => {
            report(&e);
            return ExitCode::from(2);
        }
    };
    match runtime::write_outputs(&out, &result, &summary, !no_plots) {
        Ok(o) => {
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
            for p in [&o.log_csv, &o.summary_json].into_iter().chain(&o.plots) {
                let _ = writeln!(stdout, "wrote {}", p.display());
            }
            match &result.robot_image {
                Some(Ok(p)) => {
                    let _ = writeln!(stdout, "wrote {}", p.display());
                }
                Some(Err(why)) => eprintln!("no robot image: {why}"),
                None => {}
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            report(&e);
            ExitCode::FAILURE
        }
    }
}

/// `cassie-avoid sweep`: each variant's row is printed as soon as it has run (a sweep of a
/// MuJoCo scenario takes several times its duration).
fn sweep(path: &std::path::Path) -> ExitCode {
    let sc = match Scenario::load(path) {
        Ok(sc) => sc,
        Err(e) => {
            report(&e);
            return ExitCode::from(2);
        }
    };
    let mut stdout = std::io::stdout().lock();
    let _ = writeln!(stdout, "{}: sweep", sc.name);
    let _ = writeln!(stdout, "{}", runtime::sweep::HEADER);
    let mut nominal = None;
    let mut others = Vec::new();
    // variants() puts the nominal scenario first.
    for (i, v) in runtime::sweep::variants(&sc).into_iter().enumerate() {
        let outcome = match runtime::simulate(&v.scenario, |_| {}) {
            Ok((_, s)) => {
                let _ = writeln!(stdout, "{}", runtime::sweep::row(&v.name, &s));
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
            let k = runtime::sweep::agreeing(n, &others);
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
