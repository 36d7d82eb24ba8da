//! The `rsnet` command line: one file per subcommand, each with its clap `Args` and `run`.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod bench_network;
pub mod common;
pub mod convert;
pub mod eval;
pub mod finetune;
pub mod gridworld;
pub mod infer;
pub mod map;
pub mod plan;
pub mod ros;

/// RS-Net engine: spectra, terrain and friction from RGB patches; terrain-aware MPPI planning.
#[derive(Parser, Debug)]
#[command(name = "rsnet", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Predict spectra (and terrain class, friction) for image patches: one JSON line each.
    Infer(infer::Args),
    /// Terrain, friction and OOD maps of an image (per segment), and a ground cost map for `plan`.
    Map(map::Args),
    /// Convert a PyTorch checkpoint or reference safetensors into the engine's weights file.
    Convert(convert::Args),
    /// Evaluate weights on a dataset directory: spectral MSE, terrain accuracy, friction MAE, OOD AUROC.
    Eval(eval::Args),
    /// Retrain the terrain or friction head on spectra from the frozen network (no PyTorch).
    Finetune(finetune::Args),
    /// Plan a trajectory over a cost map with Smooth MPPI.
    Plan(plan::Args),
    /// The paper's grid world: geometry-only vs terrain-aware MPPI.
    Gridworld(gridworld::Args),
    /// Benchmarks (`network`, `planner`); the last line printed is JSON.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Parses the arguments, runs the subcommand, prints any error to stderr; returns the exit code.
pub fn main() -> i32 {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Infer(a) => infer::run(a),
        Command::Map(a) => map::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Finetune(a) => finetune::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Gridworld(a) => gridworld::run(a),
        Command::Bench(b) => bench::run(b),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("rsnet: error: {e}");
            1
        }
    }
}

/// `--backend` values shared by every subcommand that computes.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BackendArg {
    /// The GPU when an adapter exists, else the CPU (and say so).
    #[default]
    Auto,
    /// The multi-threaded CPU path.
    Cpu,
    /// The wgpu/WGSL path; an error when no adapter exists.
    Gpu,
}

pub use crate::io::write_atomic;
