//! `dcomplete eval` (pipeline.md 6): every frame of every dataset through every method, each
//! prediction scored against the frame's ground truth, and the report written.
//!
//! Per frame: the GT is read first (no usable GT: the frame is excluded for every method,
//! 6.5); the inputs the methods share (image, intrinsics, points and the used points of 1.5
//! with the run's d_min and d_max) are read once; then each method predicts or has no
//! prediction (6.3) and is scored. The network runs in the caller's rayon pool.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use dcomplete_eval::baselines::{dav2_ls, median_map, nearest_map};
use dcomplete_eval::metrics::{score_frame, score_missing, FrameScore};
use dcomplete_eval::report::{DatasetId, FrameStatus, MethodId, Report};
use dcomplete_io::camera::{Intrinsics, Projector};
use dcomplete_io::depth::{read_depth, DepthMap};
use dcomplete_io::image::{read_image, DecodedImage};
use dcomplete_io::points::{read_points_csv, PointsFile};
use dcomplete_net::DepthModel;
use dcomplete_sparse::SparsePoint;

use crate::console::Console;
use crate::dataset::{is_dataset, open_dataset, Cameras, Dataset, DatasetFrame};
use crate::frame::FramePipeline;
use crate::infer::prepare_out;
use crate::points::select_points;
use crate::{EXIT_FATAL, EXIT_OK};

/// A method of the run (6.8), named in the report by [`MethodSpec::name`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MethodSpec {
    /// `--method dc`: the depth-completion model of `--model`.
    Dc,
    /// `--method dav2-ls`: the relative model of `--relative-model`, fitted per frame (6.6).
    Dav2Ls,
    /// `--method median`: the median of the used depths as a constant map.
    Median,
    /// `--method nearest`: nearest-measurement fill.
    Nearest,
    /// `--pred NAME=DIR`: saved predictions.
    Pred { name: String, dir: PathBuf },
}

impl MethodSpec {
    /// The method's name in the report: its `--method` value, or NAME.
    pub fn name(&self) -> &str {
        match self {
            MethodSpec::Dc => "dc",
            MethodSpec::Dav2Ls => "dav2-ls",
            MethodSpec::Median => "median",
            MethodSpec::Nearest => "nearest",
            MethodSpec::Pred { name, .. } => name,
        }
    }

    /// True for the methods that need the frame's image, intrinsics and points.
    fn needs_inputs(&self) -> bool {
        !matches!(self, MethodSpec::Pred { .. })
    }
}

/// One command-line value with its position among all values of the command line, so that
/// `--method` and `--pred` values can be put in the order of first appearance (6.8).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Positioned {
    pub position: usize,
    pub value: String,
}

/// The methods of 6.8 in report order: the `--method` values (repeated and/or
/// comma-separated) and the `--pred NAME=DIR` values in order of first appearance, the
/// implicit `dc` first when `--model` is given without `--method`. Errors are usage errors:
/// an unknown method, an empty list item, a malformed `--pred`, two methods with one name,
/// no method at all.
pub fn method_list(
    methods: &[Positioned],
    preds: &[Positioned],
    model_given: bool,
) -> Result<Vec<MethodSpec>, String> {
    let mut given: Vec<(usize, MethodSpec)> = Vec::new();
    for arg in methods {
        for item in arg.value.split(',') {
            let spec = match item.trim() {
                "dc" => MethodSpec::Dc,
                "dav2-ls" => MethodSpec::Dav2Ls,
                "median" => MethodSpec::Median,
                "nearest" => MethodSpec::Nearest,
                other => {
                    return Err(format!(
                        "--method {:?}: unknown method {other:?} (expected dc, dav2-ls, median or nearest)",
                        arg.value
                    ))
                }
            };
            given.push((arg.position, spec));
        }
    }
    for arg in preds {
        let (name, dir) = arg
            .value
            .split_once('=')
            .filter(|(name, dir)| !name.is_empty() && !dir.is_empty())
            .ok_or_else(|| format!("--pred {:?}: expected NAME=DIR", arg.value))?;
        given.push((
            arg.position,
            MethodSpec::Pred {
                name: name.to_string(),
                dir: PathBuf::from(dir),
            },
        ));
    }
    // Stable: items of one comma-separated value keep their order.
    given.sort_by_key(|(position, _)| *position);
    let mut list: Vec<MethodSpec> = Vec::with_capacity(given.len() + 1);
    if methods.is_empty() && model_given {
        list.push(MethodSpec::Dc);
    }
    for (_, spec) in given {
        if let Some(earlier) = list.iter().find(|m| m.name() == spec.name()) {
            return Err(format!(
                "two methods named {:?} ({} and {})",
                spec.name(),
                describe(earlier),
                describe(&spec)
            ));
        }
        list.push(spec);
    }
    if list.is_empty() {
        return Err("no method to evaluate: give --model, --method or --pred NAME=DIR".into());
    }
    Ok(list)
}

/// How a method appears on the command line, for messages.
fn describe(spec: &MethodSpec) -> String {
    match spec {
        MethodSpec::Pred { name, dir } => format!("--pred {name}={}", dir.display()),
        other => format!("--method {}", other.name()),
    }
}

/// Everything `eval` needs besides the models.
pub struct EvalOptions {
    pub datasets: Vec<PathBuf>,
    /// In report order (from [`method_list`]).
    pub methods: Vec<MethodSpec>,
    /// The run's d_min and d_max (1.5, 6.6): the depth-completion model's, else the options'
    /// or the paper's defaults.
    pub d_min: f64,
    pub d_max: f64,
    pub out: PathBuf,
    pub plot: bool,
    pub json: bool,
}

/// The loaded models (`dc` needs `dc`, `dav2-ls` needs `relative`; the caller checks the kinds).
#[derive(Clone, Copy, Default)]
pub struct Models<'m> {
    pub dc: Option<&'m DepthModel>,
    pub relative: Option<&'m DepthModel>,
}

/// A fatal error of the run: exit status 2, no report.
struct Fatal(String);

/// Runs the evaluation and writes the report; returns the exit status (6.8): 0 when the
/// report was written, 2 for a fatal error.
pub fn run(models: Models, options: &EvalOptions) -> i32 {
    match evaluate(models, options) {
        Ok(()) => EXIT_OK,
        Err(Fatal(message)) => {
            eprintln!("error: {message}");
            EXIT_FATAL
        }
    }
}

fn evaluate(models: Models, options: &EvalOptions) -> Result<(), Fatal> {
    let datasets = open_datasets(&options.datasets)?;
    let runners = options
        .methods
        .iter()
        .map(|spec| Runner::new(spec, models, options))
        .collect::<Result<Vec<_>, _>>()?;
    let total: usize = datasets.iter().map(|d| d.frames.len()).sum();
    if total == 0 {
        return Err(Fatal(
            "no frame found in the datasets (rgb/ is empty)".into(),
        ));
    }
    prepare_out(&options.out, &[String::new()], &[""]).map_err(Fatal)?;

    let mut report = Report::new(options.methods.iter().map(MethodSpec::name));
    let ids: Vec<MethodId> = options
        .methods
        .iter()
        .filter_map(|m| report.method(m.name()))
        .collect();
    let console = Console::new(total as u64, options.json, "frames");
    let mut tally = Tally::new(options.methods.len());
    let mut done = 0;
    for dataset in &datasets {
        let id = report.add_dataset(&dataset.name, &dataset.folder_name);
        let predictions: Vec<PredIndex> = runners
            .iter()
            .map(|r| r.index_predictions(dataset, &console))
            .collect();
        for frame in &dataset.frames {
            let context = FrameContext {
                report: id,
                ids: &ids,
                options,
                console: &console,
            };
            evaluate_frame(
                frame,
                &runners,
                &predictions,
                &context,
                &mut report,
                &mut tally,
            );
            done += 1;
            console.progress(done);
        }
    }
    console.finish();
    for (id, latency) in ids.iter().zip(tally.mean_latencies(&runners)) {
        if let Some(seconds) = latency {
            report.set_latency(*id, seconds);
        }
    }
    report
        .write(&options.out, options.plot)
        .map_err(|e| Fatal(format!("cannot write the report: {e}")))?;
    if options.json {
        println!("{}", report_json_text(&report).trim_end());
    }
    eprintln!("{}", tally.summary(&report, &datasets, &options.out));
    Ok(())
}

/// The text of report.json (as [`Report::write`] writes it).
fn report_json_text(report: &Report) -> String {
    serde_json::to_string_pretty(&report.to_json()).unwrap_or_default()
}

/// Opens every DATASET; a folder that is not a dataset, invalid run-wide intrinsics and two
/// datasets with one folder name (their `--pred` subfolders and plots would collide) are
/// fatal.
fn open_datasets(dirs: &[PathBuf]) -> Result<Vec<Dataset>, Fatal> {
    let mut datasets: Vec<Dataset> = Vec::with_capacity(dirs.len());
    for dir in dirs {
        if !is_dataset(dir) {
            return Err(Fatal(format!(
                "{}: not a dataset (no rgb/ folder)",
                dir.display()
            )));
        }
        let dataset = open_dataset(dir, Cameras::FromDataset)
            .map_err(|e| Fatal(format!("{}: {e}", dir.display())))?;
        if let Some(other) = datasets
            .iter()
            .find(|d| d.folder_name == dataset.folder_name)
        {
            return Err(Fatal(format!(
                "two datasets named {:?}: {} and {}",
                dataset.folder_name,
                other.dir.display(),
                dir.display()
            )));
        }
        datasets.push(dataset);
    }
    Ok(datasets)
}

/// The per-frame state shared by [`evaluate_frame`] calls of one dataset.
struct FrameContext<'a> {
    report: DatasetId,
    ids: &'a [MethodId],
    options: &'a EvalOptions,
    console: &'a Console,
}

/// Scores one frame with every method (or excludes it).
fn evaluate_frame(
    frame: &DatasetFrame,
    runners: &[Runner],
    predictions: &[PredIndex],
    context: &FrameContext,
    report: &mut Report,
    tally: &mut Tally,
) {
    let console = context.console;
    let gt = match read_gt(frame) {
        Ok(gt) => gt,
        Err((file, reason)) => {
            console.warn(&file, &format!("excluded: {reason}"));
            report.exclude_frame(context.report, &frame.stem);
            tally.excluded += 1;
            return;
        }
    };
    if let Some(path) = &frame.gt {
        for warning in &gt.warnings {
            console.warn(&path.display().to_string(), warning);
        }
    }
    tally.evaluated += 1;
    let image_name = frame.image.display().to_string();
    let inputs = if runners.iter().any(|r| r.spec.needs_inputs()) {
        let inputs = FrameInputs::read(frame, context.options.d_min, context.options.d_max);
        match &inputs {
            Ok(inputs) => {
                for warning in &inputs.warnings {
                    console.warn(&image_name, warning);
                }
            }
            Err(error) => console.eprint(&format!("error: {error}")),
        }
        Some(inputs)
    } else {
        None
    };
    for (m, runner) in runners.iter().enumerate() {
        let start = Instant::now();
        let outcome = match (&runner.spec, &inputs) {
            (MethodSpec::Pred { .. }, _) => predictions[m].read(&frame.stem),
            (_, Some(Ok(inputs))) => runner.predict(inputs),
            (_, Some(Err(error))) => Outcome::Failed(error.clone()),
            (_, None) => Outcome::Failed("internal: frame inputs were not read".into()),
        };
        let seconds = start.elapsed().as_secs_f64();
        let (status, score) = match outcome {
            Outcome::Predicted { map, width, height } => {
                match score_frame(&map, width, height, &gt.data, gt.width, gt.height) {
                    Ok(Some(score)) => {
                        tally.latency(m, seconds);
                        (FrameStatus::Ok, score)
                    }
                    Ok(None) => (FrameStatus::Failed, missing_score(&gt)),
                    Err(e) => {
                        console.error(&image_name, &format!("{}: {e}", runner.spec.name()));
                        (FrameStatus::Failed, missing_score(&gt))
                    }
                }
            }
            Outcome::Missing { file, warning } => {
                console.warn(&file, &warning);
                (FrameStatus::Missing, missing_score(&gt))
            }
            Outcome::Failed(error) => {
                // A failure of the shared inputs was reported once above.
                if !matches!(&inputs, Some(Err(e)) if *e == error) {
                    console.error(&image_name, &format!("{}: {error}", runner.spec.name()));
                }
                (FrameStatus::Failed, missing_score(&gt))
            }
        };
        tally.status(status);
        report.add_frame(context.report, context.ids[m], &frame.stem, status, score);
    }
}

/// The score of a frame without prediction; the GT was checked to have a valid pixel.
fn missing_score(gt: &DepthMap) -> FrameScore {
    score_missing(&gt.data).unwrap_or_else(|| unreachable!("read_gt checked a valid pixel"))
}

/// The frame's GT when it has a valid pixel; else the file to name and the reason (6.5).
fn read_gt(frame: &DatasetFrame) -> Result<DepthMap, (String, String)> {
    let image = frame.image.display().to_string();
    if let Some(error) = &frame.gt_error {
        return Err((image, error.clone()));
    }
    let Some(path) = &frame.gt else {
        return Err((
            image,
            format!("no ground truth gt/{}.exr|png|npy", frame.stem),
        ));
    };
    let file = path.display().to_string();
    let gt = read_depth(path, None).map_err(|e| (file.clone(), e.to_string()))?;
    if !gt
        .data
        .iter()
        .any(|&g| dcomplete_eval::metrics::is_valid_gt(g))
    {
        return Err((file, "no valid ground-truth pixel".into()));
    }
    Ok(gt)
}

/// What the methods of a frame share: the inputs of sections 1.1-1.5.
struct FrameInputs {
    /// The image path, naming the frame in messages.
    name: String,
    image: DecodedImage,
    /// As read (the frame pipeline scales them itself).
    intrinsics: Intrinsics,
    points: PointsFile,
    /// The used points (1.5) with the run's d_min and d_max, in file order.
    used: Vec<(f64, f64, f64)>,
    warnings: Vec<String>,
}

impl FrameInputs {
    /// Reads the image, intrinsics and points; errors fail the frame (1.6) and name the file.
    fn read(frame: &DatasetFrame, d_min: f64, d_max: f64) -> Result<FrameInputs, String> {
        let name = frame.image.display().to_string();
        if let Some(error) = &frame.error {
            return Err(format!("{name}: {error}"));
        }
        let image = read_image(&frame.image).map_err(|e| e.to_string())?;
        let intrinsics = frame.intrinsics.load(&name)?;
        let points = read_points_csv(&frame.points).map_err(|e| e.to_string())?;
        let (width, height) = (image.width, image.height);
        let projector = Projector::new(&intrinsics.scaled_to(width as u32, height as u32));
        let (used, drops) = select_points(&points, &projector, width, height, d_min, d_max);
        let mut warnings = drops.warnings();
        if used.is_empty() {
            warnings.push(
                "no_points: no point used; dc has no metric scale, the baselines no prediction"
                    .into(),
            );
        }
        Ok(FrameInputs {
            name,
            used: used
                .iter()
                .map(|p: &SparsePoint| (p.u, p.v, p.depth))
                .collect(),
            image,
            intrinsics,
            points,
            warnings,
        })
    }
}

/// What one method made of one frame.
enum Outcome {
    Predicted {
        map: Vec<f32>,
        width: usize,
        height: usize,
    },
    /// No prediction (6.3): reported as a warning on `file`.
    Missing { file: String, warning: String },
    /// The frame failed for this method (sections 1-4).
    Failed(String),
}

/// A method ready to run: its spec and, for the networks, the frame pipeline.
struct Runner<'m> {
    spec: MethodSpec,
    pipeline: Option<FramePipeline<'m>>,
    /// The run's d_min and d_max (the relative model's own are always the defaults).
    d_min: f64,
    d_max: f64,
    /// Several datasets in the call: `--pred` files sit in `DIR/<dataset folder>/`.
    nested: bool,
}

impl<'m> Runner<'m> {
    fn new(
        spec: &MethodSpec,
        models: Models<'m>,
        options: &EvalOptions,
    ) -> Result<Runner<'m>, Fatal> {
        let model = match spec {
            MethodSpec::Dc => Some(
                models
                    .dc
                    .ok_or_else(|| Fatal("--method dc needs --model".into()))?,
            ),
            MethodSpec::Dav2Ls => Some(
                models
                    .relative
                    .ok_or_else(|| Fatal("--method dav2-ls needs --relative-model".into()))?,
            ),
            MethodSpec::Median | MethodSpec::Nearest => None,
            MethodSpec::Pred { name, dir } => {
                if !dir.is_dir() {
                    return Err(Fatal(format!(
                        "--pred {name}={}: not a folder",
                        dir.display()
                    )));
                }
                None
            }
        };
        Ok(Runner {
            spec: spec.clone(),
            pipeline: model.map(FramePipeline::new),
            d_min: options.d_min,
            d_max: options.d_max,
            nested: options.datasets.len() > 1,
        })
    }

    /// A model or baseline prediction from the shared inputs (6.3, 6.6).
    fn predict(&self, inputs: &FrameInputs) -> Outcome {
        let (width, height) = (inputs.image.width, inputs.image.height);
        let predicted = |map| Outcome::Predicted { map, width, height };
        let no_prediction = |warning: String| Outcome::Missing {
            file: inputs.name.clone(),
            warning,
        };
        let no_points = |method: &str| {
            no_prediction(format!(
                "no_prediction: {method}: the frame has no used point"
            ))
        };
        let network = || {
            let pipeline = self.pipeline.as_ref().ok_or("internal: no model loaded")?;
            pipeline
                .predict(&inputs.image, &inputs.intrinsics, &inputs.points)
                .map(|p| p.map)
        };
        match &self.spec {
            MethodSpec::Dc => network().map_or_else(Outcome::Failed, predicted),
            MethodSpec::Dav2Ls => {
                let relative = match network() {
                    Ok(r) => r,
                    Err(e) => return Outcome::Failed(e),
                };
                match dav2_ls(
                    &relative,
                    width,
                    height,
                    &inputs.used,
                    self.d_min,
                    self.d_max,
                ) {
                    Ok(Some(map)) => predicted(map),
                    Ok(None) => no_prediction(
                        "no_fit: dav2-ls: no used point, or the relative depth is 0 at every point"
                            .into(),
                    ),
                    Err(e) => Outcome::Failed(e.to_string()),
                }
            }
            MethodSpec::Median => median_map(&inputs.used, width, height)
                .map_or_else(|| no_points("median"), predicted),
            MethodSpec::Nearest => nearest_map(&inputs.used, width, height)
                .map_or_else(|| no_points("nearest"), predicted),
            MethodSpec::Pred { .. } => {
                Outcome::Failed("internal: --pred is read, not predicted".into())
            }
        }
    }

    /// The prediction files of a `--pred` method for one dataset (empty for other methods).
    fn index_predictions(&self, dataset: &Dataset, console: &Console) -> PredIndex {
        let MethodSpec::Pred { name, dir } = &self.spec else {
            return PredIndex::default();
        };
        let sub = dir.join(&dataset.folder_name);
        let mut folders = vec![sub.clone()];
        if !self.nested {
            folders.push(dir.clone());
        }
        let mut files: BTreeMap<String, Vec<PathBuf>> = BTreeMap::new();
        for folder in folders.iter().filter(|f| f.is_dir()) {
            match crate::dataset::files_by_stem(folder, &crate::dataset::DEPTH_EXTENSIONS) {
                Ok(found) => {
                    for (stem, paths) in found {
                        // DIR/<folder>/ comes first and wins over DIR itself.
                        files.entry(stem).or_insert(paths);
                    }
                }
                Err(e) => console.eprint(&format!("warning: {e}")),
            }
        }
        PredIndex {
            name: name.clone(),
            folder: if self.nested || sub.is_dir() {
                sub
            } else {
                dir.clone()
            },
            files,
        }
    }
}

/// The prediction files of one `--pred` method for one dataset, by stem.
#[derive(Default)]
struct PredIndex {
    name: String,
    /// The folder named in messages about missing files.
    folder: PathBuf,
    files: BTreeMap<String, Vec<PathBuf>>,
}

impl PredIndex {
    /// Reads the prediction of `stem` like GT (6.2, 6.3); missing, ambiguous or unreadable
    /// files are "no prediction".
    fn read(&self, stem: &str) -> Outcome {
        let missing = |file: String, why: String| Outcome::Missing {
            file,
            warning: format!("no_prediction: {}: {why}", self.name),
        };
        match self.files.get(stem).map(Vec::as_slice) {
            None | Some([]) => missing(
                self.folder.join(stem).display().to_string(),
                format!("no {stem}.exr|png|npy"),
            ),
            Some([path]) => match read_depth(path, None) {
                Ok(map) => Outcome::Predicted {
                    map: map.data,
                    width: map.width,
                    height: map.height,
                },
                Err(e) => missing(path.display().to_string(), e.to_string()),
            },
            Some(paths) => missing(
                self.folder.join(stem).display().to_string(),
                format!(
                    "ambiguous stem: {}",
                    paths
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ),
        }
    }
}

/// Counts for the summary line and the per-method latencies.
struct Tally {
    evaluated: usize,
    excluded: usize,
    missing: usize,
    failed: usize,
    /// Per method: seconds summed over its scored predictions, and their count.
    latency: Vec<(f64, usize)>,
}

impl Tally {
    fn new(methods: usize) -> Tally {
        Tally {
            evaluated: 0,
            excluded: 0,
            missing: 0,
            failed: 0,
            latency: vec![(0.0, 0); methods],
        }
    }

    fn latency(&mut self, method: usize, seconds: f64) {
        if let Some((sum, n)) = self.latency.get_mut(method) {
            *sum += seconds;
            *n += 1;
        }
    }

    fn status(&mut self, status: FrameStatus) {
        match status {
            FrameStatus::Ok => {}
            FrameStatus::Missing => self.missing += 1,
            FrameStatus::Failed => self.failed += 1,
        }
    }

    /// Mean seconds per predicted frame of each method that computes its prediction
    /// (unknown for `--pred`, whose time was spent elsewhere).
    fn mean_latencies(&self, runners: &[Runner]) -> Vec<Option<f64>> {
        runners
            .iter()
            .zip(&self.latency)
            .map(|(r, &(sum, n))| (r.spec.needs_inputs() && n > 0).then(|| sum / n as f64))
            .collect()
    }

    /// `<n> frames evaluated (<e> excluded) in <d> dataset(s), <m> method(s), <k> missing,
    /// <f> failed; best <method> (avg rank <r>); report in <dir>`.
    fn summary(&self, report: &Report, datasets: &[Dataset], out: &Path) -> String {
        let best = report
            .ranking()
            .into_iter()
            .next()
            .and_then(|r| Some(format!("; best {} (avg rank {:.2})", r.method, r.avg_rank?)))
            .unwrap_or_default();
        format!(
            "{} frames evaluated ({} excluded) in {} dataset(s), {} method(s), {} missing, {} failed{best}; report in {}",
            self.evaluated,
            self.excluded,
            datasets.len(),
            self.latency.len(),
            self.missing,
            self.failed,
            out.display()
        )
    }
}
