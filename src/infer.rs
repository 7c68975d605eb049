//! `dcomplete infer`: frames from image files and dataset folders (pipeline.md 5.2, 6.1)
//! through the shared frame pipeline, written under OUT with frames.jsonl (5.3-5.7).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use dcomplete_io::image::read_image;
use dcomplete_io::intrinsics::read_intrinsics;
use dcomplete_io::points::{read_points_csv, PointsFormat};
use dcomplete_net::DepthModel;

use crate::console::Console;
use crate::dataset::{folder_name, is_dataset, open_dataset, stem_of, Cameras, IntrinsicsSource};
use crate::frame::{ms_since, FramePipeline};
use crate::outputs::{write_frame, OutputOptions};
use crate::record::{read_ok_lines, FrameKey, FrameRecord, FramesLog};
use crate::signals;
use crate::{EXIT_FATAL, EXIT_FRAME_FAILED, EXIT_OK};

/// Everything `infer` needs besides the model.
pub struct InferOptions {
    pub inputs: Vec<PathBuf>,
    pub intrinsics: Option<PathBuf>,
    pub points: Option<PathBuf>,
    pub out: PathBuf,
    pub outputs: OutputOptions,
    pub skip_existing: bool,
    pub json: bool,
}

/// One frame of the run, as discovered.
struct FrameJob {
    image: PathBuf,
    stem: String,
    dataset: Option<String>,
    points: Option<PathBuf>,
    intrinsics: IntrinsicsSource,
    /// Output folder relative to OUT ("" or the dataset's folder name).
    subdir: String,
    /// A discovery error that fails the frame (ambiguous stem, stem collision).
    error: Option<String>,
}

/// A fatal error: exit status 2, no frame processed.
pub struct Fatal(pub String);

/// Discovers the frames of every INPUT (pipeline.md 5.2 and 6.1).
fn discover(options: &InferOptions) -> Result<Vec<FrameJob>, Fatal> {
    let run_wide = match &options.intrinsics {
        Some(path) => Some(Arc::new(
            read_intrinsics(path).map_err(|e| Fatal(format!("run-wide intrinsics: {e}")))?,
        )),
        None => None,
    };
    let datasets: Vec<&PathBuf> = options.inputs.iter().filter(|p| p.is_dir()).collect();
    let images: Vec<&PathBuf> = options.inputs.iter().filter(|p| !p.is_dir()).collect();
    if !images.is_empty() && run_wide.is_none() {
        return Err(Fatal("image file inputs need --intrinsics K.json".into()));
    }
    if let Some(points) = &options.points {
        if points.is_file() && (images.len() != 1 || !datasets.is_empty()) {
            return Err(Fatal("--points FILE needs exactly one image INPUT (use a folder of <stem>.csv for several)".into()));
        }
    }
    let mut names = BTreeMap::new();
    for dir in &datasets {
        if !is_dataset(dir) {
            return Err(Fatal(format!(
                "{}: not a dataset (no rgb/ folder)",
                dir.display()
            )));
        }
        let name = folder_name(dir);
        if let Some(other) = names.insert(name.clone(), dir.display().to_string()) {
            return Err(Fatal(format!(
                "two datasets named {name:?}: {other} and {}",
                dir.display()
            )));
        }
    }
    let nested = datasets.len() >= 2;

    let mut jobs = Vec::new();
    for input in &options.inputs {
        if input.is_dir() {
            let cameras = run_wide
                .clone()
                .map_or(Cameras::FromDataset, Cameras::Explicit);
            let dataset = open_dataset(input, cameras).map_err(Fatal)?;
            let subdir = if nested {
                dataset.folder_name.clone()
            } else {
                String::new()
            };
            jobs.extend(dataset.frames.into_iter().map(|frame| FrameJob {
                image: frame.image,
                stem: frame.stem,
                dataset: Some(dataset.folder_name.clone()),
                points: Some(frame.points),
                intrinsics: frame.intrinsics,
                subdir: subdir.clone(),
                error: frame.error,
            }));
        } else {
            let stem = stem_of(input);
            let points = options.points.as_ref().map(|p| {
                if p.is_dir() {
                    p.join(format!("{stem}.csv"))
                } else {
                    p.clone()
                }
            });
            jobs.push(FrameJob {
                image: input.clone(),
                stem,
                dataset: None,
                points,
                intrinsics: run_wide
                    .clone()
                    .map_or(IntrinsicsSource::Missing, IntrinsicsSource::Shared),
                subdir: String::new(),
                error: None,
            });
        }
    }
    if jobs.is_empty() {
        return Err(Fatal("no frame found in the inputs".into()));
    }
    let mut seen: HashMap<(String, String), String> = HashMap::new();
    for job in &mut jobs {
        let key = (job.subdir.clone(), job.stem.clone());
        if let Some(earlier) = seen.get(&key) {
            job.error
                .get_or_insert(format!("stem collision with {earlier}"));
        } else {
            seen.insert(key, job.image.display().to_string());
        }
    }
    Ok(jobs)
}

/// Creates OUT and every subfolder the run writes, and checks OUT is writable by creating
/// and removing a temporary file (pipeline.md 5.1).
pub fn prepare_out(out: &Path, subdirs: &[String], folders: &[&str]) -> Result<(), String> {
    for subdir in subdirs {
        for folder in folders {
            let dir = out.join(subdir).join(folder);
            std::fs::create_dir_all(&dir)
                .map_err(|e| format!("{}: cannot create output folder: {e}", dir.display()))?;
        }
    }
    let probe = out.join(format!(".dcomplete-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"")
        .map_err(|e| format!("{}: output folder is not writable: {e}", out.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Counts for the summary line (pipeline.md 5.6).
#[derive(Default)]
pub struct Summary {
    pub frames: usize,
    pub failed: usize,
    pub skipped: usize,
    pub points_used: usize,
    pub points_dropped: usize,
    latency_sum: f64,
    ok_frames: usize,
}

impl Summary {
    /// Adds one finished frame.
    pub fn add(&mut self, record: &FrameRecord) {
        self.frames += 1;
        if record.ok {
            self.ok_frames += 1;
            self.latency_sum += record.latency_ms;
        } else {
            self.failed += 1;
        }
        self.points_used += record.points_used.unwrap_or(0);
        self.points_dropped += record.points_dropped.unwrap_or(0);
    }

    /// Mean `latency_ms` over the successful frames (0 without one).
    pub fn mean_latency_ms(&self) -> f64 {
        if self.ok_frames > 0 {
            self.latency_sum / self.ok_frames as f64
        } else {
            0.0
        }
    }

    /// `<n> frames (<k> failed[, <s> skipped])`, the head of every summary line.
    pub fn frames_part(&self) -> String {
        let skipped = if self.skipped > 0 {
            format!(", {} skipped", self.skipped)
        } else {
            String::new()
        };
        format!(
            "{} frames ({} failed{skipped})",
            self.frames + self.skipped,
            self.failed
        )
    }

    /// `<n> frames (<k> failed[, <s> skipped]), <u> points used, <d> dropped, mean latency <x> ms[ (interrupted)]`.
    pub fn line(&self, interrupted: bool) -> String {
        let tail = if interrupted { " (interrupted)" } else { "" };
        format!(
            "{}, {} points used, {} dropped, mean latency {:.1} ms{tail}",
            self.frames_part(),
            self.points_used,
            self.points_dropped,
            self.mean_latency_ms()
        )
    }

    /// 0, or 1 when a frame failed.
    pub fn exit_status(&self) -> i32 {
        if self.failed > 0 {
            EXIT_FRAME_FAILED
        } else {
            EXIT_OK
        }
    }
}

/// Runs `infer` with a loaded model; returns the exit status (pipeline.md 5.6).
pub fn run(model: &DepthModel, options: &InferOptions) -> i32 {
    let jobs = match discover(options) {
        Ok(jobs) => jobs,
        Err(Fatal(message)) => {
            eprintln!("error: {message}");
            return EXIT_FATAL;
        }
    };
    let mut subdirs: Vec<String> = jobs.iter().map(|j| j.subdir.clone()).collect();
    subdirs.dedup();
    if let Err(message) = prepare_out(&options.out, &subdirs, &options.outputs.subdirs()) {
        eprintln!("error: {message}");
        return EXIT_FATAL;
    }
    let console = Console::new(jobs.len() as u64, options.json, "frames");
    let kept = if options.skip_existing {
        resume_state(&options.out, &subdirs, &options.outputs, &console)
    } else {
        BTreeMap::new()
    };
    let pipeline = FramePipeline::new(model);
    let mut log = FramesLog::new(&options.out);
    let mut summary = Summary::default();
    let mut saturated = 0;
    let mut interrupted = false;
    for (index, job) in jobs.iter().enumerate() {
        if signals::interrupted() {
            interrupted = true;
            break;
        }
        if let Some(line) = kept.get(&(job.dataset.clone(), job.stem.clone())) {
            if all_outputs_exist(&options.out.join(&job.subdir), &job.stem, &options.outputs) {
                log.set(index, line.clone());
                summary.skipped += 1;
                console.progress(index as u64 + 1);
                continue;
            }
        }
        let (record, frame_saturated) = process(&pipeline, job, options, &console);
        saturated += frame_saturated;
        summary.add(&record);
        let line = record.to_line();
        console.json_line(&line);
        log.set(index, line);
        if let Err(message) = log.maybe_flush() {
            console.error(&options.out.display().to_string(), &message);
        }
        console.progress(index as u64 + 1);
    }
    interrupted |= signals::interrupted();
    console.finish();
    let mut status = summary.exit_status();
    if let Err(message) = log.flush() {
        eprintln!("error: {message}");
        status = EXIT_FRAME_FAILED;
    }
    if saturated > 0 {
        eprintln!("warning: {saturated} pixels saturated at 65.535 m in the 16-bit PNG output");
    }
    eprintln!("{}", summary.line(interrupted));
    if interrupted {
        signals::EXIT_INTERRUPTED
    } else {
        status
    }
}

/// For `--skip-existing`: removes stale temporaries and returns the ok lines of the old
/// frames.jsonl keyed by (dataset, stem).
pub fn resume_state(
    out: &Path,
    subdirs: &[String],
    outputs: &OutputOptions,
    console: &Console,
) -> BTreeMap<FrameKey, String> {
    let _ = dcomplete_io::atomic::remove_stale_temps(out);
    for subdir in subdirs {
        for folder in outputs.subdirs() {
            let _ = dcomplete_io::atomic::remove_stale_temps(&out.join(subdir).join(folder));
        }
    }
    let (lines, warnings) = read_ok_lines(out);
    for warning in warnings {
        console.eprint(&format!("warning: {warning}"));
    }
    lines
}

/// True when every file this run would write for `stem` exists under its final name.
pub fn all_outputs_exist(dir: &Path, stem: &str, outputs: &OutputOptions) -> bool {
    outputs
        .files_for(stem)
        .iter()
        .all(|(_, relative)| dir.join(relative).is_file())
}

/// Runs one frame and builds its record; prints its warnings and error. Returns the record
/// and the number of saturated 16-bit PNG pixels.
fn process(
    pipeline: &FramePipeline,
    job: &FrameJob,
    options: &InferOptions,
    console: &Console,
) -> (FrameRecord, usize) {
    let start = Instant::now();
    let image_name = job.image.display().to_string();
    let mut record = FrameRecord::empty(&job.stem, pipeline.params().focal_reference_name());
    record.image = Some(image_name.clone());
    record.dataset = job.dataset.clone();
    record.points_file = job.points.as_ref().map(|p| p.display().to_string());
    let mut saturated = 0;
    let result = (|| -> Result<(), String> {
        if let Some(error) = &job.error {
            return Err(format!("{image_name}: {error}"));
        }
        let read_start = Instant::now();
        let image = read_image(&job.image).map_err(|e| e.to_string())?;
        record.width = Some(image.width);
        record.height = Some(image.height);
        let intrinsics = job.intrinsics.load(&image_name)?;
        let points_path = job
            .points
            .as_ref()
            .ok_or_else(|| format!("{image_name}: no points file (give --points)"))?;
        let points = read_points_csv(points_path).map_err(|e| e.to_string())?;
        record.points_format = Some(match points.format {
            PointsFormat::Uvd => "uvd",
            PointsFormat::Xyz => "xyz",
        });
        record.points_read = Some(points.rows.len());
        record.latency_phases_ms.read = Some(ms_since(read_start));

        let prediction = pipeline
            .predict(&image, &intrinsics, &points)
            .map_err(|e| format!("{image_name}: {e}"))?;
        record.set_prediction(&prediction);

        let write_start = Instant::now();
        let dir = options.out.join(&job.subdir);
        let written = write_frame(&dir, &job.stem, &options.outputs, &prediction, &image.rgb8)
            .map_err(|e| format!("{image_name}: {e}"))?;
        record.latency_phases_ms.write = Some(ms_since(write_start));
        saturated = written.saturated;
        let prefix = |p: &String| {
            if job.subdir.is_empty() {
                p.clone()
            } else {
                format!("{}/{p}", job.subdir)
            }
        };
        record.file = written.depth_file().as_ref().map(prefix);
        record.outputs = written
            .outputs
            .iter()
            .map(|(k, p)| (k.clone(), prefix(p)))
            .collect();
        record.set_depth_stats(&prediction.map);
        Ok(())
    })();
    record.latency_ms = ms_since(start);
    for warning in &record.warnings {
        console.warn(&image_name, warning);
    }
    match result {
        Ok(()) => record.ok = true,
        Err(error) => {
            console.eprint(&format!("error: {error}"));
            record.ok = false;
            record.error = Some(error);
            record.file = None;
            record.outputs.clear();
        }
    }
    (record, saturated)
}
