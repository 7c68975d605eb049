//! `dcomplete replay` (being written).

use clap::Args;

/// Placeholder arguments.
#[derive(Args)]
pub struct ReplayArgs {}

/// Runs the command; returns the exit status.
pub fn run(_args: ReplayArgs) -> i32 {
    super::fatal("not implemented yet")
}
