//! `dcomplete eval` (pipeline.md 6.8): arguments, model loading and kind checks; the work is
//! in `dcomplete::eval`.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use clap::Args;
use dcomplete::eval::{self, method_list, EvalOptions, MethodSpec, Models, Positioned};
use dcomplete::model::{load_model, ModelArgs};
use dcomplete_net::{DepthModel, ModelKind};

use super::{fatal, thread_pool};

/// The paper's evaluation: ranked MAE/RMSE tables for models, baselines and predictions.
///
/// Scores methods against the ground truth of dataset folders (rgb/, sparse/, gt/,
/// intrinsics.json) with the paper's protocol: MAE, RMSE, AbsRel, delta1 per frame, averaged
/// over frames, plus pooled variants; writes report.md (ranked table), report.json and
/// frames.csv.
#[derive(Args)]
pub struct EvalArgs {
    /// Dataset folders; one MAE/RMSE column pair each.
    #[arg(required = true, value_name = "DATASET")]
    datasets: Vec<PathBuf>,
    /// The depth-completion checkpoint of `--method dc` (and the model options).
    #[command(flatten)]
    model: ModelArgs,
    /// The 3-channel relative DAV2 checkpoint of `--method dav2-ls`.
    #[arg(long, value_name = "REL")]
    relative_model: Option<String>,
    /// Methods: dc, dav2-ls, median, nearest (repeat it or give a comma-separated list)
    /// [dc when --model is given].
    #[arg(long, value_name = "M[,M...]", value_parser = positioned)]
    method: Vec<Positioned>,
    /// Saved predictions of another method: DIR/<stem>.{exr,png,npy} (with several datasets
    /// DIR/<dataset folder>/<stem>.*), scored under NAME.
    #[arg(long, value_name = "NAME=DIR", value_parser = positioned)]
    pred: Vec<Positioned>,
    /// Report folder.
    #[arg(
        short = 'o',
        long = "out",
        value_name = "REPORT_DIR",
        default_value = "dcomplete-eval"
    )]
    out: PathBuf,
    /// Also write <dataset folder>.png per dataset: per-frame MAE and latency vs MAE.
    #[arg(long)]
    plot: bool,
    /// Print report.json on stdout.
    #[arg(long)]
    json: bool,
    /// Worker threads for the networks [all cores].
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
}

/// Clap parses values in command-line order, so a counter gives each `--method` and
/// `--pred` value its place among both (6.8: methods in order of first appearance).
fn positioned(value: &str) -> Result<Positioned, String> {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    Ok(Positioned {
        position: NEXT.fetch_add(1, Ordering::Relaxed),
        value: value.to_string(),
    })
}

/// The paper's depth range, for a run without depth-completion model.
const DEFAULT_D_MIN: f64 = 0.5;
const DEFAULT_D_MAX: f64 = 80.0;

/// Runs the command; returns the exit status.
pub fn run(args: EvalArgs) -> i32 {
    let methods = match method_list(&args.method, &args.pred, args.model.model.is_some()) {
        Ok(m) => m,
        Err(e) => return fatal(e),
    };
    let pool = match thread_pool(args.threads) {
        Ok(p) => p,
        Err(status) => return status,
    };
    let uses = |spec: &MethodSpec| methods.contains(spec);
    if args.model.model.is_some() && !uses(&MethodSpec::Dc) {
        eprintln!("warning: --model is not used: dc is not among the methods");
    }
    if args.relative_model.is_some() && !uses(&MethodSpec::Dav2Ls) {
        eprintln!("warning: --relative-model is not used: dav2-ls is not among the methods");
    }
    let dc = if uses(&MethodSpec::Dc) {
        match load_checked(
            "dc",
            args.model.model.as_deref(),
            &args.model,
            ModelKind::Dc,
        ) {
            Ok(m) => Some(m),
            Err(e) => return fatal(e),
        }
    } else {
        None
    };
    // The run's depth range (6.6): the dc model's resolved values, else the options.
    let (d_min, d_max) = match &dc {
        Some(model) => (model.config().d_min, model.config().d_max),
        None => (
            args.model.config.d_min.unwrap_or(DEFAULT_D_MIN),
            args.model.config.d_max.unwrap_or(DEFAULT_D_MAX),
        ),
    };
    if !(d_min.is_finite() && d_max.is_finite() && d_min > 0.0 && d_min < d_max) {
        return fatal(format!(
            "--d-min {d_min} / --d-max {d_max}: need finite 0 < d_min < d_max"
        ));
    }
    let relative = if uses(&MethodSpec::Dav2Ls) {
        // --sha256 names the --model download, not this one.
        let relative_args = ModelArgs {
            sha256: None,
            ..args.model.clone()
        };
        let spec = args.relative_model.as_deref();
        match load_checked("dav2-ls", spec, &relative_args, ModelKind::Relative) {
            Ok(m) => Some(m),
            Err(e) => return fatal(e),
        }
    } else {
        None
    };
    let options = EvalOptions {
        datasets: args.datasets,
        methods,
        d_min,
        d_max,
        out: args.out,
        plot: args.plot,
        json: args.json,
    };
    let models = Models {
        dc: dc.as_ref(),
        relative: relative.as_ref(),
    };
    pool.install(|| eval::run(models, &options))
}

/// Loads the checkpoint of `method` and checks its kind; every failure is a usage error
/// naming the method.
fn load_checked(
    method: &str,
    spec: Option<&str>,
    args: &ModelArgs,
    kind: ModelKind,
) -> Result<DepthModel, String> {
    let (option, wanted) = match kind {
        ModelKind::Dc => ("--model", "a 4-channel depth-completion checkpoint"),
        ModelKind::Relative => ("--relative-model", "a 3-channel relative DAV2 checkpoint"),
    };
    let spec = spec.ok_or_else(|| format!("--method {method} needs {option} ({wanted})"))?;
    let (model, warnings) =
        load_model(spec, args).map_err(|e| format!("--method {method}: {option} {spec}: {e}"))?;
    for warning in warnings {
        eprintln!("warning: {spec}: {warning}");
    }
    if model.config().kind != kind {
        return Err(format!(
            "--method {method} needs {wanted} ({option}); {spec} is a {}-channel {} model",
            model.config().in_channels,
            match model.config().kind {
                ModelKind::Dc => "depth-completion",
                ModelKind::Relative => "relative",
            }
        ));
    }
    Ok(model)
}
