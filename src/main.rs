//! The `ucavlink` command line: the anyhow edge around the library.
use clap::{Parser, Subcommand};

mod cmd;

#[derive(Parser)]
#[command(
    name = "ucavlink",
    version,
    about = "MAVLink flight-link emulator with delay-compensated telemetry"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// The UDP gateway between ground stations and a vehicle (the main job; the default).
    Gateway(cmd::gateway::GatewayArgs),
    /// Offline simulation of the paper's scenario with every predictor.
    Sim(cmd::sim::SimArgs),
    /// Replay a captured tlog through the emulated link and score the predictors.
    Replay(cmd::replay::ReplayArgs),
    /// Inspect tlog files.
    Tlog(cmd::tlog::TlogArgs),
    /// Monte Carlo campaign over airframes × links × seeds (sharded, mergeable).
    Sweep(cmd::sweep::SweepArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        None => cmd::gateway::run(cmd::gateway::GatewayArgs::default()),
        Some(Command::Gateway(a)) => cmd::gateway::run(a),
        Some(Command::Sim(a)) => cmd::sim::run(a),
        Some(Command::Replay(a)) => cmd::replay::run(a),
        Some(Command::Tlog(a)) => cmd::tlog::run(a),
        Some(Command::Sweep(a)) => cmd::sweep::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ucavlink: error: {}", error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line, leaving out a cause its parent already quotes (many
/// library errors include their source in their own message).
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}
