//! `dcomplete convert`: any checkpoint to original-layout safetensors with metadata.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use dcomplete::model::ConfigArgs;
use dcomplete_net::HeadActivation;

use super::fatal;

/// `--head`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum HeadArg {
    Sigmoid,
    Relu,
}

/// Convert a checkpoint to safetensors with dcomplete metadata.
///
/// Converts a checkpoint as users have it (PyTorch .pth with the original DAV2 keys, a Hugging
/// Face folder, or safetensors) to safetensors in the original layout plus `dcomplete.*`
/// metadata (heads, layers, head, f_c, d_min, d_max, focal reference, input size, source
/// SHA-256), so `infer` and `eval` need no flags for it.
#[derive(Args)]
pub struct ConvertArgs {
    /// The checkpoint to read.
    #[arg(value_name = "IN")]
    input: PathBuf,
    /// The safetensors file to write (atomically).
    #[arg(value_name = "OUT.safetensors")]
    output: PathBuf,
    #[command(flatten)]
    config: ConfigArgs,
    /// Head activation: sigmoid (depth completion) or relu (relative DAV2) [from the checkpoint].
    #[arg(long, value_enum)]
    head: Option<HeadArg>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs the command; returns the exit status.
pub fn run(args: ConvertArgs) -> i32 {
    let mut overrides = args.config.overrides();
    overrides.head = args.head.map(|h| match h {
        HeadArg::Sigmoid => HeadActivation::Sigmoid,
        HeadArg::Relu => HeadActivation::Relu,
    });
    let summary = match dcomplete_checkpoint::convert(&args.input, &args.output, &overrides) {
        Ok(s) => s,
        Err(e) => return fatal(e),
    };
    for warning in &summary.warnings {
        eprintln!("warning: {}: {warning}", args.input.display());
    }
    if args.json {
        match serde_json::to_string(&summary) {
            Ok(line) => println!("{line}"),
            Err(e) => return fatal(e),
        }
    } else {
        println!(
            "{} -> {}: {:?} layout, {} tensors, {} parameters",
            summary.input.display(),
            summary.output.display(),
            summary.layout,
            summary.tensors,
            summary.parameters
        );
        for (key, value) in &summary.metadata {
            println!("  {key} = {value}");
        }
    }
    dcomplete::EXIT_OK
}
