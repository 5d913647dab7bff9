//! `symoflow`: the daemon that lets a robot react to a person, and its command-line tools.
//!
//! Subcommands so far: `symoflow data synth` (the synthetic interaction dataset) and
//! `symoflow data inspect` (a summary of any motion file or dataset folder). Later issues add
//! `train`, `generate`, `retarget`, `eval`, `bench` and `run` (the daemon itself).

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
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Data(cmd) => cli::data::run(cmd),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
