//! `rsnet bench …`: benchmarks whose last printed line is one JSON object.

use clap::Subcommand;

/// Which benchmark to run.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// The spectral network: patches per second at a batch size.
    Network(crate::cli::bench_network::Args),
    /// One Smooth-MPPI planning cycle (K samples × T steps).
    Planner(crate::cli::plan::BenchArgs),
    /// One camera frame through perception (segment, crops + network, fusion, projection).
    Map(crate::cli::map::BenchArgs),
    /// The robot loop per frame (frame → control): the GPU loop against the host
    /// round-trip path, milliseconds and bytes read back.
    Navigate(crate::cli::navigate::BenchArgs),
    /// One quadruped MPC solve (condensed QP build and Clarabel solve, timed separately).
    Mpc(crate::cli::quadruped::BenchArgs),
}

/// Runs the chosen benchmark.
pub fn run(cmd: BenchCommand) -> crate::Result<()> {
    match cmd {
        BenchCommand::Network(a) => crate::cli::bench_network::run(a),
        BenchCommand::Planner(a) => crate::cli::plan::bench(a),
        BenchCommand::Map(a) => crate::cli::map::bench(a),
        BenchCommand::Navigate(a) => crate::cli::navigate::bench(a),
        BenchCommand::Mpc(a) => crate::cli::quadruped::bench(a),
    }
}
