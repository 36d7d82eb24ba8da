//! `rsnet plan` and `rsnet bench planner` (stub: the planner issue replaces this file).

/// Arguments of `rsnet plan`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Arguments of `rsnet bench planner`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {}

/// Runs `rsnet plan`.
pub fn run(_a: Args) -> crate::Result<()> {
    Err(crate::Error::Other(
        "rsnet plan is not implemented yet".into(),
    ))
}

/// Runs `rsnet bench planner`.
pub fn bench(_a: BenchArgs) -> crate::Result<()> {
    Err(crate::Error::Other(
        "rsnet bench planner is not implemented yet".into(),
    ))
}
