//! `dcomplete sparsify` (being written).

use clap::Args;

/// Placeholder arguments.
#[derive(Args)]
pub struct SparsifyArgs {}

/// Runs the command; returns the exit status.
pub fn run(_args: SparsifyArgs) -> i32 {
    super::fatal("not implemented yet")
}
