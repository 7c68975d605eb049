//! The `dcomplete` command line: parsing and printing; the work is in the library.

mod cli;

use clap::{Parser, Subcommand};

/// Dense metric depth from one camera image and a handful of sparse depth points
/// (Depth Anything V2 ViT-S + DPT with a sparse-depth input channel).
#[derive(Parser)]
#[command(name = "dcomplete", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Infer(cli::infer::InferArgs),
    Replay(cli::replay::ReplayArgs),
    Parity(cli::parity::ParityArgs),
    Bench(cli::bench::BenchArgs),
    Convert(cli::convert::ConvertArgs),
    Inspect(cli::inspect::InspectArgs),
    Eval(cli::eval::EvalArgs),
    Sparsify(cli::sparsify::SparsifyArgs),
}

fn main() {
    let cli = Cli::parse();
    let status = match cli.command {
        Command::Infer(args) => cli::infer::run(args),
        Command::Replay(args) => cli::replay::run(args),
        Command::Parity(args) => cli::parity::run(args),
        Command::Bench(args) => cli::bench::run(args),
        Command::Convert(args) => cli::convert::run(args),
        Command::Inspect(args) => cli::inspect::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::Sparsify(args) => cli::sparsify::run(args),
    };
    std::process::exit(status);
}
