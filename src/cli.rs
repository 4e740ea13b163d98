//! The command line: one subcommand per job, each with its own `--help`.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

use crate::cmd;

/// PoseStreamer: real-time 6-DoF pose tracking of fast, previously unseen objects from stereo RGB and
/// stereo event cameras, on a CPU.
#[derive(Debug, Parser)]
#[command(name = "posestreamer", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// The job to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The main job: sensors (the simulated rig by default, or a replayed sequence) -> tracker -> pose
    /// stream over UDP or serial, paced in real time (or --fast), with a live status line and a summary.
    Run(cmd::run::RunArgs),
    /// Generate a simulated stereo RGB + event sequence directory (scenes a, b, c) with ground truth.
    Sim(cmd::sim::SimArgs),
    /// Track a recorded sequence directory and write the estimate as a TUM trajectory.
    Track(cmd::track::TrackArgs),
    /// Compare an estimated trajectory with the ground truth: every metric per speed bin, JSON.
    Eval(cmd::eval::EvalArgs),
    /// Run the simulated benchmark (scenes a, b, c and non-cube objects; Baseline vs PoseStreamer;
    /// the paper's ablations) and write results/bench.md, bench.json and plots. Build with --release.
    Bench(cmd::bench::BenchArgs),
    /// Inspect and convert event recordings (RPG text, EVT 2.0 / 3.0, AEDAT 4).
    #[command(subcommand)]
    Events(cmd::events::EventsCommand),
    /// Validate and print board profiles.
    #[command(subcommand)]
    Config(cmd::config::ConfigCommand),
}

/// Parses the arguments, runs the job and maps its error to a message and a non-zero exit code.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Config(c) => cmd::config::run(c),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Bench(a) => cmd::bench::run_bench(a),
        Command::Track(a) => cmd::track::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Events(c) => cmd::events::run(c),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let msg = e.to_string();
            eprintln!("error: {msg}");
            let mut source = e.source();
            while let Some(s) = source {
                let cause = s.to_string();
                // thiserror messages often embed their source already; do not repeat it.
                if !msg.contains(&cause) {
                    eprintln!("  caused by: {cause}");
                }
                source = s.source();
            }
            ExitCode::FAILURE
        }
    }
}
