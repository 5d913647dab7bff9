//! `symoflow`: the daemon that lets a robot react to a person, and its command-line tools.
//!
//! Subcommands so far: `symoflow data synth` (the synthetic interaction dataset),
//! `symoflow data inspect` (a summary of any motion file or dataset folder), `symoflow retarget`
//! (a human motion onto a robot's joint trajectory), `symoflow train vq|flow`, `symoflow generate`
//! and `symoflow bench retarget`. Later issues add `eval` and `run` (the daemon itself).

use clap::{Parser, Subcommand};

mod cli;

#[derive(Debug, Parser)]
#[command(
    name = "symoflow",
    version,
    about = "React to a person with a robot: SyMoFlow motion generation, retargeting and actuator drivers"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Motion data: generate the synthetic dataset, inspect files and folders.
    #[command(subcommand)]
    Data(cli::data::DataCommand),
    /// Retarget a human motion file (.bvh, .npy, DeepMimic .txt) onto a robot (op3, g1) and
    /// write its joint trajectory (.csv or .npz) with a quality report.
    Retarget(cli::retarget::RetargetArgs),
    /// Train the model: `vq` (motion tokens), then `flow` (the transformer).
    #[command(subcommand)]
    Train(cli::train::TrainCommand),
    /// Generate an interaction from text, or the reaction to a partner's motion.
    Generate(cli::generate::GenerateArgs),
    /// Evaluate a model with the InterGen protocol; `eval train-evaluator` trains the evaluator.
    Eval(cli::eval::EvalArgs),
    /// Speed measurements, written as JSON.
    #[command(subcommand)]
    Bench(cli::bench::BenchCommand),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Data(cmd) => cli::data::run(cmd),
        Command::Retarget(args) => cli::retarget::run(args),
        Command::Train(cmd) => cli::train::run(cmd),
        Command::Generate(args) => cli::generate::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::Bench(cmd) => cli::bench::run(cmd),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
