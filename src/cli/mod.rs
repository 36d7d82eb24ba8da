//! The `rsnet` command line: one file per subcommand, each with its clap `Args` and `run`.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod gridworld;
pub mod plan;

/// RS-Net engine: spectra, terrain and friction from RGB patches; terrain-aware MPPI planning.
#[derive(Parser, Debug)]
#[command(name = "rsnet", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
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

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename, so a
/// reader never sees a half-written file and a failure leaves the old file intact.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> crate::Result<()> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let res = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(crate::Error::io(path, e));
    }
    Ok(())
}
