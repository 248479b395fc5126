//! `cassie-control <scenario.toml> --robot ADDR --out DIR`: the controller process on Cassie's
//! UDP protocol (see the crate docs).

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "cassie-control",
    version,
    about = "Cassie's avoidance controller over the robot's UDP protocol"
)]
struct Cli {
    #[command(flatten)]
    args: cassie_robot::cli::ControlArgs,
}

fn main() -> std::process::ExitCode {
    cassie_robot::cli::main_with(Cli::parse().args)
}
