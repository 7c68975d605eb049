//! One module per subcommand: its arguments and how its results are printed.

pub mod bench;
pub mod convert;
pub mod eval;
pub mod infer;
pub mod inspect;
pub mod parity;
pub mod replay;
pub mod sparsify;

use std::path::PathBuf;

use clap::Args;
use dcomplete::model::{load_model, ModelArgs};
use dcomplete::outputs::OutputOptions;
use dcomplete::EXIT_FATAL;
use dcomplete_net::DepthModel;

/// The output options shared by `infer` and `replay`.
#[derive(Args)]
pub struct OutputArgs {
    /// Output folder.
    #[arg(
        short = 'o',
        long = "out",
        value_name = "OUT",
        default_value = "dcomplete-out"
    )]
    pub out: PathBuf,
    /// Depth formats: comma-separated subset of exr, npy, png16 (png16 = 16-bit millimetres).
    #[arg(long, value_name = "LIST")]
    pub format: Vec<String>,
    /// Also write a Turbo colour preview of inverse depth under OUT/preview/.
    #[arg(long)]
    pub preview: bool,
    /// Also write a binary PLY point cloud (camera optical frame, RGB) under OUT/pointcloud/.
    #[arg(long)]
    pub pointcloud: bool,
    /// Resume: skip frames whose ok line and files already exist in OUT.
    #[arg(long)]
    pub skip_existing: bool,
    /// Print one JSON line per frame on stdout.
    #[arg(long)]
    pub json: bool,
    /// Worker threads for the network [all cores].
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
}

impl OutputArgs {
    /// The files to write; a bad `--format` is a usage error.
    pub fn options(&self) -> Result<OutputOptions, i32> {
        OutputOptions::new(&self.format, self.preview, self.pointcloud).map_err(fatal)
    }
}

/// Loads the model `--model` names, printing the loader's warnings; errors are fatal.
pub fn load(args: &ModelArgs) -> Result<DepthModel, i32> {
    let Some(spec) = &args.model else {
        return Err(fatal("--model is required"));
    };
    let (model, warnings) = load_model(spec, args).map_err(fatal)?;
    for warning in warnings {
        eprintln!("warning: {spec}: {warning}");
    }
    Ok(model)
}

/// A rayon pool of `threads` threads (default: every core), so that thread counts are honest.
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, i32> {
    let n = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(n.max(1))
        .build()
        .map_err(|e| {
            eprintln!("error: cannot start {n} threads: {e}");
            EXIT_FATAL
        })
}

/// Prints the error and returns the fatal exit status.
pub fn fatal(message: impl std::fmt::Display) -> i32 {
    eprintln!("error: {message}");
    EXIT_FATAL
}
