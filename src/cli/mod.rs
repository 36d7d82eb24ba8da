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
pub mod navigate;
pub mod plan;
pub mod quadruped;
pub mod robot_args;
pub mod ros;
pub mod ros2;

/// RS-Net engine: spectra, terrain and friction from RGB patches; terrain-aware MPPI planning.
#[derive(Parser, Debug)]
#[command(
    name = "rsnet",
    version,
    about,
    after_help = "Exit status: 0 success; 1 an error while running (printed as `rsnet: error: …`); \
                  2 a usage error (unknown flag, bad value). Details: docs/cli.md."
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Predict spectra, terrain class, friction and OOD score for image patches: one line each
    /// (human on a terminal, JSON when piped or with --json).
    Infer(infer::Args),
    /// Terrain, friction and OOD maps of an image (per segment), and a ground cost map for `plan`.
    Map(map::Args),
    /// One camera frame to a plan: segments, terrain maps, ground grid, Smooth MPPI, pictures.
    Navigate(navigate::Args),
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
    /// The quadruped: a friction-cone MPC trotting in a simulator (one episode).
    #[command(subcommand)]
    Quadruped(quadruped::QuadrupedCommand),
    /// Paper Table III: fixed μ vs the network's μ̂ vs the true μ over many episodes.
    QuadrupedMc(quadruped::McArgs),
    /// Benchmarks (`network`, `planner`, `map`, `mpc`); the last line printed is JSON.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// A ROS 2 node: camera frames in; cost map, label image and (with odometry and a goal)
    /// velocity commands out. Needs the `ros2` build feature.
    Ros2(ros2::Args),
}

/// Parses the arguments, runs the subcommand, prints any error to stderr; returns the exit code.
pub fn main() -> i32 {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Infer(a) => infer::run(a),
        Command::Map(a) => map::run(a),
        Command::Navigate(a) => navigate::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Finetune(a) => finetune::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Gridworld(a) => gridworld::run(a),
        Command::Quadruped(q) => quadruped::run(q),
        Command::QuadrupedMc(a) => quadruped::run_mc(a),
        Command::Bench(b) => bench::run(b),
        Command::Ros2(a) => ros2::run(a),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("rsnet: error: {e}");
            1
        }
    }
}

/// `--backend` values shared by every subcommand that computes: the library's
/// [`crate::backend::BackendChoice`] (it derives clap's `ValueEnum` under the `cli` feature).
pub use crate::backend::BackendChoice as BackendArg;
