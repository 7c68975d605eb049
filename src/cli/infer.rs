//! `dcomplete infer`.

use std::path::PathBuf;

use clap::Args;
use dcomplete::infer::{self, InferOptions};
use dcomplete::model::ModelArgs;

use super::{load, thread_pool, OutputArgs};

/// Images + sparse depth points -> metric depth maps.
///
/// Metric depth maps for images with sparse points: one EXR per image under OUT/depth/,
/// plus frames.jsonl. INPUT is an image file (with --intrinsics and --points) or a dataset
/// folder (rgb/, sparse/, intrinsics.json).
#[derive(Args)]
pub struct InferArgs {
    /// Image files and/or dataset folders.
    #[arg(required = true, value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
    /// Camera intrinsics JSON for every frame (wins over a dataset's own).
    #[arg(long, value_name = "K.json")]
    intrinsics: Option<PathBuf>,
    /// Points CSV (one image INPUT) or a folder of <stem>.csv (image-file INPUTs).
    #[arg(long, value_name = "FILE|DIR")]
    points: Option<PathBuf>,
    #[command(flatten)]
    output: OutputArgs,
}

/// Runs the command; returns the exit status.
pub fn run(args: InferArgs) -> i32 {
    let outputs = match args.output.options() {
        Ok(o) => o,
        Err(status) => return status,
    };
    let pool = match thread_pool(args.output.threads) {
        Ok(p) => p,
        Err(status) => return status,
    };
    dcomplete::signals::install();
    let model = match load(&args.model) {
        Ok(m) => m,
        Err(status) => return status,
    };
    let options = InferOptions {
        inputs: args.inputs,
        intrinsics: args.intrinsics,
        points: args.points,
        out: args.output.out,
        outputs,
        skip_existing: args.output.skip_existing,
        json: args.output.json,
    };
    pool.install(|| infer::run(&model, &options))
}
