//! `rsnet bench …`: benchmarks whose last printed line is one JSON object.

use clap::Subcommand;

/// Which benchmark to run.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// One Smooth-MPPI planning cycle (K samples × T steps).
    Planner(crate::cli::plan::BenchArgs),
}

/// Runs the chosen benchmark.
pub fn run(cmd: BenchCommand) -> crate::Result<()> {
    match cmd {
        BenchCommand::Planner(a) => crate::cli::plan::bench(a),
    }
}
