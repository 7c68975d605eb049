//! `dcomplete eval` (being written).

use clap::Args;

/// Placeholder arguments.
#[derive(Args)]
pub struct EvalArgs {}

/// Runs the command; returns the exit status.
pub fn run(_args: EvalArgs) -> i32 {
    super::fatal("not implemented yet")
}
