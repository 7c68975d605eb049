//! `dcomplete replay`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use dcomplete::model::ModelArgs;
use dcomplete::replay::{self, ReplayRun};
use dcomplete_io::intrinsics::read_intrinsics;
use dcomplete_io::mcap::{Extrinsic, McapReplay, ReplayOptions};

use super::{fatal, load, thread_pool, OutputArgs};

/// `--camera-model`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CameraModel {
    /// The distorted camera of K and D.
    Raw,
    /// A rectified image topic: intrinsics from P, no distortion.
    Rectified,
}

/// Depth completion over an MCAP robot log (ROS 1 or ROS 2).
///
/// Metric depth for every camera frame of an MCAP log (ROS 2 or ROS 1), with the radar or
/// lidar points paired by stamp: one EXR per image under OUT/depth/<stamp_ns>.exr, plus
/// frames.jsonl, and optionally an MCAP with /dcomplete/depth for Foxglove.
#[derive(Args)]
pub struct ReplayArgs {
    /// The MCAP log.
    #[arg(value_name = "LOG.mcap")]
    log: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    /// Image or CompressedImage topic [the only one in the log].
    #[arg(long, value_name = "TOPIC")]
    image_topic: Option<String>,
    /// CameraInfo topic [the only one, or the one in the image topic's namespace].
    #[arg(long, value_name = "TOPIC")]
    camera_info_topic: Option<String>,
    /// PointCloud2 or PointCloud topic [the only one in the log].
    #[arg(long, value_name = "TOPIC")]
    points_topic: Option<String>,
    /// Camera intrinsics JSON replacing camera_info entirely.
    #[arg(long, value_name = "K.json")]
    intrinsics: Option<PathBuf>,
    /// T_cam<-pts as x,y,z,qx,qy,qz,qw (points frame -> camera frame); /tf is then not read.
    #[arg(long, value_name = "x,y,z,qx,qy,qz,qw", allow_hyphen_values = true)]
    extrinsic: Option<String>,
    /// Largest |points stamp - image stamp| paired, seconds.
    #[arg(
        long,
        value_name = "SECONDS",
        default_value_t = 0.05,
        allow_hyphen_values = true
    )]
    max_dt: f64,
    /// How far past the first or last /tf sample a transform is extrapolated, seconds.
    #[arg(
        long,
        value_name = "SECONDS",
        default_value_t = 0.1,
        allow_hyphen_values = true
    )]
    tf_tolerance: f64,
    /// raw: K and D of camera_info; rectified: P, no distortion.
    #[arg(long, value_enum, default_value_t = CameraModel::Raw)]
    camera_model: CameraModel,
    /// Messages that do not decode become warnings (a bad image fails its frame) instead of
    /// stopping the run.
    #[arg(long)]
    skip_bad: bool,
    /// Also write the projected points of each frame to OUT/points/<stamp_ns>.csv.
    #[arg(long)]
    save_points: bool,
    /// Write an MCAP with /dcomplete/depth (32FC1) and /dcomplete/camera_info plus copies of
    /// the image, camera_info and tf topics.
    #[arg(long, value_name = "FILE")]
    out_mcap: Option<PathBuf>,
    #[command(flatten)]
    output: OutputArgs,
}

/// A duration option in seconds: finite and >= 0.
fn seconds(name: &str, value: f64) -> Result<f64, String> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(format!("{name} {value}: expected a number of seconds >= 0"))
    }
}

/// The log-reading options from the command line; errors are usage errors.
fn replay_options(args: &ReplayArgs) -> Result<ReplayOptions, String> {
    let extrinsic = match &args.extrinsic {
        Some(text) => Some(text.parse::<Extrinsic>().map_err(|e| e.to_string())?),
        None => None,
    };
    let intrinsics = match &args.intrinsics {
        Some(path) => Some(read_intrinsics(path).map_err(|e| e.to_string())?),
        None => None,
    };
    Ok(ReplayOptions {
        image_topic: args.image_topic.clone(),
        points_topic: args.points_topic.clone(),
        camera_info_topic: args.camera_info_topic.clone(),
        max_dt: seconds("--max-dt", args.max_dt)?,
        tf_tolerance: seconds("--tf-tolerance", args.tf_tolerance)?,
        extrinsic,
        intrinsics,
        rectified: args.camera_model == CameraModel::Rectified,
        skip_bad: args.skip_bad,
    })
}

/// Runs the command; returns the exit status.
pub fn run(args: ReplayArgs) -> i32 {
    let outputs = match args.output.options() {
        Ok(o) => o,
        Err(status) => return status,
    };
    if args.model.model.is_none() {
        return fatal("--model is required");
    }
    let options = match replay_options(&args) {
        Ok(o) => o,
        Err(e) => return fatal(e),
    };
    let pool = match thread_pool(args.output.threads) {
        Ok(p) => p,
        Err(status) => return status,
    };
    dcomplete::signals::install();
    // the log's checks are cheap beside loading a model: they come first
    let log = match McapReplay::open(&args.log, options) {
        Ok(log) => log,
        Err(e) => {
            eprintln!("error: {e}");
            return e.exit_code();
        }
    };
    let model = match load(&args.model) {
        Ok(m) => m,
        Err(status) => return status,
    };
    let run = ReplayRun {
        out: args.output.out,
        outputs,
        save_points: args.save_points,
        out_mcap: args.out_mcap,
        skip_existing: args.output.skip_existing,
        json: args.output.json,
        skip_bad: args.skip_bad,
    };
    pool.install(|| replay::run(&model, &log, &run))
}
