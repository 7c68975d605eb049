//! `dcomplete infer`.

use std::path::PathBuf;

use clap::Args;
use dcomplete::infer::{self, InferOptions};
use dcomplete::model::{load_model, ModelArgs};
use dcomplete::outputs::OutputOptions;

use super::{fatal, thread_pool};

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
    /// Output folder.
    #[arg(
        short = 'o',
        long = "out",
        value_name = "OUT",
        default_value = "dcomplete-out"
    )]
    out: PathBuf,
    /// Depth formats: comma-separated subset of exr, npy, png16 (png16 = 16-bit millimetres).
    #[arg(long, value_name = "LIST")]
    format: Vec<String>,
    /// Also write a Turbo colour preview of inverse depth under OUT/preview/.
    #[arg(long)]
    preview: bool,
    /// Also write a binary PLY point cloud (camera optical frame, RGB) under OUT/pointcloud/.
    #[arg(long)]
    pointcloud: bool,
    /// Resume: skip frames whose ok line and files already exist in OUT.
    #[arg(long)]
    skip_existing: bool,
    /// Print one JSON line per frame on stdout.
    #[arg(long)]
    json: bool,
    /// Worker threads for the network [all cores].
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
}

/// Runs the command; returns the exit status.
pub fn run(args: InferArgs) -> i32 {
    let outputs = match OutputOptions::new(&args.format, args.preview, args.pointcloud) {
        Ok(o) => o,
        Err(e) => return fatal(e),
    };
    let Some(spec) = args.model.model.clone() else {
        return fatal("--model is required");
    };
    let pool = match thread_pool(args.threads) {
        Ok(p) => p,
        Err(status) => return status,
    };
    dcomplete::signals::install();
    let (model, warnings) = match load_model(&spec, &args.model) {
        Ok(m) => m,
        Err(e) => return fatal(e),
    };
    for warning in warnings {
        eprintln!("warning: {spec}: {warning}");
    }
    let options = InferOptions {
        inputs: args.inputs,
        intrinsics: args.intrinsics,
        points: args.points,
        out: args.out,
        outputs,
        skip_existing: args.skip_existing,
        json: args.json,
    };
    pool.install(|| infer::run(&model, &options))
}
