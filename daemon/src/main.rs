//! `symoflow`: the daemon that lets a robot react to a person, and its command-line tools.
//!
//! Subcommands so far: `symoflow data synth` (the synthetic interaction dataset),
//! `symoflow data inspect` (a summary of any motion file or dataset folder), `symoflow retarget`
//! (a human motion onto a robot's joint trajectory), `symoflow train vq|flow`, `symoflow generate`
//! `symoflow bench retarget|model`, `symoflow eval`, and the daemon itself: `symoflow run`
//! (with `check-config`, `config schema`, `status`, `estop` and `reset`), `symoflow replay` and
//! `symoflow render` (a `run --record` recording re-run and checked, or rendered). The daemon is the library
//! `symoflow_daemon`; this binary only parses arguments.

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
    /// Retarget a human motion file (.bvh, .npy, DeepMimic .txt, Xsens .mvnx) onto a robot (op3, g1) and
    /// write its joint trajectory (.csv or .npz) with a quality report.
    Retarget(cli::retarget::RetargetArgs),
    /// Train the model: `vq` (motion tokens), then `flow` (the transformer).
    #[command(subcommand)]
    Train(cli::train::TrainCommand),
    /// Generate an interaction from text, or the reaction to a partner's motion.
    Generate(cli::generate::GenerateArgs),
    /// Evaluate a model with the InterGen protocol; `eval train-evaluator` trains the evaluator.
    Eval(Box<cli::eval::EvalArgs>),
    /// The daemon: the partner in, the reaction, the control loop, the robot out.
    Run(cli::run::RunArgs),
    /// Check a daemon config file (and the robot files it names).
    CheckConfig(cli::run::CheckConfigArgs),
    /// The daemon config's JSON Schema.
    #[command(subcommand)]
    Config(cli::run::ConfigCommand),
    /// Every clip of a dataset split through the daemon and the MuJoCo sidecar in lock-step,
    /// faster than real time: a per-clip table and a summary.
    Experiment(cli::experiment::ExperimentArgs),
    /// Re-run a recording's engine and control loop from its inputs and check that they
    /// reproduce its plans and commands (exit 3 where they differ).
    Replay(cli::replay::ReplayArgs),
    /// Render a recording (the robot's measured joints and the partner) to MP4 or GIF.
    Render(cli::replay::RenderArgs),
    /// Read a running daemon's status from its zenoh status topic.
    Status(cli::run::StatusArgs),
    /// Latch the e-stop of the running daemons on this machine (or on a zenoh e-stop topic).
    Estop(cli::estop::EstopArgs),
    /// Release a latched e-stop (local only; refused while a cause is still present).
    Reset(cli::estop::ResetArgs),
    /// Speed measurements, written as JSON.
    #[command(subcommand)]
    Bench(cli::bench::BenchCommand),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => {
            return match cli::run::run(args) {
                Ok(code) => std::process::ExitCode::from(code),
                Err(e) => {
                    eprintln!("error: {e:#}");
                    std::process::ExitCode::FAILURE
                }
            };
        }
        Command::Replay(args) => {
            return match cli::replay::run(&args) {
                Ok(code) => std::process::ExitCode::from(code),
                Err(e) => {
                    eprintln!("error: {e:#}");
                    std::process::ExitCode::FAILURE
                }
            };
        }
        Command::Render(args) => cli::replay::render(&args),
        Command::Experiment(args) => cli::experiment::run(&args),
        Command::CheckConfig(args) => cli::run::check_config(args),
        Command::Config(cmd) => cli::run::config(cmd),
        Command::Status(args) => cli::run::status(args),
        Command::Estop(args) => cli::estop::estop(args),
        Command::Reset(args) => cli::estop::reset(args),
        Command::Data(cmd) => cli::data::run(cmd),
        Command::Retarget(args) => cli::retarget::run(args),
        Command::Train(cmd) => cli::train::run(cmd),
        Command::Generate(args) => cli::generate::run(args),
        Command::Eval(args) => cli::eval::run(*args),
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
