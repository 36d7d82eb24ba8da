//! `rsnet gridworld` (stub: the planner issue replaces this file).

/// Arguments of `rsnet gridworld`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs the grid world.
pub fn run(_a: Args) -> crate::Result<()> {
    Err(crate::Error::Other(
        "rsnet gridworld is not implemented yet".into(),
    ))
}
