//! `dcomplete replay` (io.md 3): every camera frame of an MCAP log through the frame pipeline
//! `infer` uses, written under OUT as `<stamp_ns>` with frames.jsonl (replay's keys, 3.8), the
//! `--save-points` CSVs and the `--out-mcap` file; interruption and `--skip-existing` work as
//! for `infer` (pipeline.md 5.7).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use dcomplete_io::depth::read_depth;
use dcomplete_io::mcap::{DepthMcapWriter, McapReplay, ReplayDrops, ReplayFrame};
use dcomplete_io::points::{PointsFile, PointsFormat};
use dcomplete_net::DepthModel;
use serde_json::{json, Map, Value};

use crate::console::Console;
use crate::frame::{ms_since, FramePipeline, Prediction};
use crate::infer::{all_outputs_exist, prepare_out, resume_state, Summary};
use crate::outputs::{write_frame_with, DepthFormat, ExtraFile, OutputOptions};
use crate::record::{FrameKey, FrameRecord, FramesLog};
use crate::signals;
use crate::{EXIT_FATAL, EXIT_FRAME_FAILED};

/// What a replay run writes, besides the model and the opened log.
pub struct ReplayRun {
    /// `-o OUT`.
    pub out: PathBuf,
    /// `--format`, `--preview`, `--pointcloud`.
    pub outputs: OutputOptions,
    /// `--save-points`: `points/<stem>.csv` per frame.
    pub save_points: bool,
    /// `--out-mcap FILE`.
    pub out_mcap: Option<PathBuf>,
    /// `--skip-existing`.
    pub skip_existing: bool,
    /// `--json`.
    pub json: bool,
    /// `--skip-bad` (as given to the log's [`ReplayOptions`](dcomplete_io::mcap::ReplayOptions)):
    /// an image message that does not decode fails its frame instead of stopping the run.
    pub skip_bad: bool,
}

/// Order of frames.jsonl lines: stamp, then log time, then log order (io.md 1.7).
type LineKey = (i64, i64, usize);

/// Counts of the run beyond infer's [`Summary`].
#[derive(Default)]
struct Tally {
    summary: Summary,
    /// Successful frames whose sparse encoder saw no point.
    without_points: usize,
    /// Frames processed without points because the tf lookup failed, and the first reason.
    tf_failures: usize,
    first_tf_error: Option<String>,
    /// Pixels clamped in the 16-bit PNGs.
    saturated: usize,
}

impl Tally {
    fn add(&mut self, record: &FrameRecord) {
        self.summary.add(record);
        if record.ok && record.points_used == Some(0) {
            self.without_points += 1;
        }
    }

    /// `<n> frames (<k> failed[, <s> skipped]), <w> without points, <p> points per frame,
    /// mean latency <x> ms, <m> messages skipped[ (interrupted)]` (io.md 3.8).
    fn line(&self, skipped_messages: usize, interrupted: bool) -> String {
        let s = &self.summary;
        let ok = s.frames - s.failed;
        let per_frame = if ok > 0 {
            s.points_used as f64 / ok as f64
        } else {
            0.0
        };
        let tail = if interrupted { " (interrupted)" } else { "" };
        format!(
            "{}, {} without points, {per_frame:.1} points per frame, mean latency {:.1} ms, \
             {skipped_messages} messages skipped{tail}",
            s.frames_part(),
            self.without_points,
            s.mean_latency_ms()
        )
    }
}

/// Runs every frame of `replay` through `model`; returns the exit status (io.md 3.1,
/// pipeline.md 5.6-5.7).
pub fn run(model: &DepthModel, replay: &McapReplay, run: &ReplayRun) -> i32 {
    let mut folders = run.outputs.subdirs();
    if run.save_points {
        folders.push("points");
    }
    let prepared = prepare_out(&run.out, &[String::new()], &folders).and_then(|()| {
        run.out_mcap
            .as_deref()
            .map_or(Ok(()), prepare_out_mcap_folder)
    });
    if let Err(message) = prepared {
        eprintln!("error: {message}");
        return EXIT_FATAL;
    }
    let (start, end) = replay.time_span();
    let console = Console::new(
        log_ms(end.saturating_sub(start)),
        run.json,
        "ms of log time",
    );
    let kept = if run.skip_existing {
        resume_state(&run.out, &[String::new()], &run.outputs, &console)
    } else {
        BTreeMap::new()
    };
    let mut writer = match &run.out_mcap {
        Some(path) => match DepthMcapWriter::new(path, replay) {
            Ok(w) => Some(w),
            Err(e) => {
                eprintln!("error: {e}");
                return e.exit_code();
            }
        },
        None => None,
    };
    let pipeline = FramePipeline::new(model);
    let mut log: FramesLog<LineKey> = FramesLog::new(&run.out);
    let mut tally = Tally::default();
    let mut failed_run = false;
    let mut interrupted = false;
    let mut frames = replay.frames();
    let mut log_times = replay.image_log_times();
    for index in 0.. {
        print_warnings(replay, &console);
        if signals::interrupted() {
            interrupted = true;
            break;
        }
        let read_start = Instant::now();
        let (Some(item), Some(log_time)) = (frames.next(), log_times.next()) else {
            break;
        };
        let read_ms = ms_since(read_start);
        console.progress(log_ms(log_time.saturating_sub(start)));
        let frame = match item {
            Ok(frame) => frame,
            Err(e) if run.skip_bad => {
                print_warnings(replay, &console);
                let record = undecodable_frame(replay, &pipeline, log_time, &e.to_string());
                console.error(&record.stem, &e.to_string());
                tally.add(&record);
                record_line(
                    &mut log,
                    (log_time, log_time, index),
                    &record,
                    &console,
                    run,
                );
                continue;
            }
            Err(e) => {
                print_warnings(replay, &console);
                console.eprint(&format!("error: {e}"));
                failed_run = true;
                break;
            }
        };
        let key = (frame.stamp_ns, frame.log_time_ns, index);
        if let Some(line) = kept.get(&(None, frame.stem.clone()) as &FrameKey) {
            if outputs_exist(&frame.stem, run) {
                match &mut writer {
                    None => {
                        log.set(key, line.clone());
                        tally.summary.skipped += 1;
                        continue;
                    }
                    Some(w) => {
                        if let Some((width, height, depth)) = stored_depth(&frame.stem, run) {
                            if let Err(e) = w.add_frame(&frame, width, height, &depth) {
                                console.eprint(&format!("error: {e}"));
                                failed_run = true;
                            }
                            log.set(key, line.clone());
                            tally.summary.skipped += 1;
                            continue;
                        }
                    }
                }
            }
        }
        let (record, prediction, saturated) =
            process(&pipeline, replay, &frame, read_ms, run, &console);
        tally.saturated += saturated;
        if frame.tf_error.is_some() {
            tally.tf_failures += 1;
            tally.first_tf_error = tally.first_tf_error.take().or(frame.tf_error.clone());
        }
        if let (Some(w), Some(p)) = (&mut writer, &prediction) {
            if let Err(e) = w.add_frame(&frame, p.width, p.height, &p.map) {
                console.eprint(&format!("error: {e}"));
                failed_run = true;
            }
        }
        tally.add(&record);
        record_line(&mut log, key, &record, &console, run);
    }
    interrupted |= signals::interrupted();
    console.finish();
    if let Err(message) = log.flush() {
        eprintln!("error: {message}");
        failed_run = true;
    }
    if let Some(w) = writer {
        if let Err(e) = w.finish() {
            eprintln!("error: {e}");
            failed_run = true;
        }
    }
    print_warnings(replay, &console);
    if tally.saturated > 0 {
        eprintln!(
            "warning: {} pixels saturated at 65.535 m in the 16-bit PNG output",
            tally.saturated
        );
    }
    if let Some(reason) = &tally.first_tf_error {
        eprintln!(
            "warning: tf lookup failed for {} frame(s), processed without points (first: {reason})",
            tally.tf_failures
        );
    }
    eprintln!("{}", tally.line(replay.skipped_messages(), interrupted));
    if interrupted {
        signals::EXIT_INTERRUPTED
    } else if failed_run {
        EXIT_FRAME_FAILED
    } else {
        tally.summary.exit_status()
    }
}

/// Creates the folder of `--out-mcap` and checks it is writable (io.md 1.8).
fn prepare_out_mcap_folder(path: &Path) -> Result<(), String> {
    if path.is_dir() {
        return Err(format!("--out-mcap {}: is a folder", path.display()));
    }
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("{}: cannot create output folder: {e}", dir.display()))?;
    prepare_out(dir, &[], &[])
}

/// Log time in whole milliseconds, for the progress bar.
fn log_ms(ns: i64) -> u64 {
    u64::try_from(ns / 1_000_000).unwrap_or(0)
}

fn print_warnings(replay: &McapReplay, console: &Console) {
    for warning in replay.take_warnings() {
        console.eprint(&format!("warning: {warning}"));
    }
}

/// Prints the record with `--json` and files it in frames.jsonl.
fn record_line(
    log: &mut FramesLog<LineKey>,
    key: LineKey,
    record: &FrameRecord,
    console: &Console,
    run: &ReplayRun,
) {
    let line = record.to_line();
    console.json_line(&line);
    log.set(key, line);
    if let Err(message) = log.maybe_flush() {
        console.error(&run.out.display().to_string(), &message);
    }
}

/// `points/<stem>.csv`.
fn points_relative(stem: &str) -> String {
    format!("points/{stem}.csv")
}

/// True when every file this run would write for `stem` exists (pipeline.md 5.7).
fn outputs_exist(stem: &str, run: &ReplayRun) -> bool {
    all_outputs_exist(&run.out, stem, &run.outputs)
        && (!run.save_points || run.out.join(points_relative(stem)).is_file())
}

/// The f32 depth map of an earlier run, from its EXR or npy (bit-exact, unlike png16), so
/// that a skipped frame still reaches `--out-mcap`; None if neither can be read.
fn stored_depth(stem: &str, run: &ReplayRun) -> Option<(usize, usize, Vec<f32>)> {
    [DepthFormat::Exr, DepthFormat::Npy]
        .into_iter()
        .filter(|f| run.outputs.formats.contains(f))
        .find_map(|f| {
            let relative = run
                .outputs
                .files_for(stem)
                .into_iter()
                .find_map(|(kind, path)| {
                    (kind == crate::outputs::OutputFile::Depth(f)).then_some(path)
                })?;
            let map = read_depth(&run.out.join(relative), None).ok()?;
            Some((map.width, map.height, map.data))
        })
}

/// The CSV of `--save-points` (io.md 3.8): header, then the kept points in message order,
/// each number in Rust's shortest round-trip form.
fn points_csv(points: &[[f64; 3]]) -> Vec<u8> {
    let mut text = String::from("u,v,depth\n");
    for [u, v, depth] in points {
        text.push_str(&format!("{u},{v},{depth}\n"));
    }
    text.into_bytes()
}

/// The `dropped` object and its warnings (`dropped_<reason>: <n> point(s)`).
fn replay_drops(drops: &ReplayDrops) -> (Value, Vec<String>) {
    let reasons = [
        ("nonfinite", drops.nonfinite),
        ("zero", drops.zero),
        ("behind", drops.behind),
        ("fold", drops.fold),
        ("outside", drops.outside),
    ];
    let object: Map<String, Value> = reasons
        .iter()
        .map(|(k, n)| (k.to_string(), json!(n)))
        .collect();
    let warnings = reasons
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(k, n)| format!("dropped_{k}: {n} point(s)"))
        .collect();
    (Value::Object(object), warnings)
}

/// The keys replay adds to a frames.jsonl line (io.md 3.8).
fn replay_keys(replay: &McapReplay, frame: &ReplayFrame) -> Map<String, Value> {
    let (dropped, _) = replay_drops(&frame.dropped);
    let mut keys = Map::new();
    keys.insert("stamp_ns".into(), json!(frame.stamp_ns));
    keys.insert("log_time_ns".into(), json!(frame.log_time_ns));
    keys.insert("image_topic".into(), json!(replay.image_topic()));
    keys.insert("points_topic".into(), json!(replay.points_topic()));
    keys.insert("radar_stamp_ns".into(), json!(frame.radar_stamp_ns));
    keys.insert("dt_ms".into(), json!(frame.dt_ms.filter(|d| d.is_finite())));
    keys.insert(
        "pairing_unambiguous".into(),
        json!(frame.pairing_unambiguous),
    );
    keys.insert("points_in".into(), json!(frame.points_in));
    keys.insert("dropped".into(), dropped);
    if let Some(reason) = &frame.tf_error {
        keys.insert("tf_error".into(), json!(reason));
    }
    keys
}

/// The failed line of an image message that did not decode (`--skip-bad`): without a
/// header its stamp is the log time (the fallback of io.md 3.3), and it has no pairing.
fn undecodable_frame(
    replay: &McapReplay,
    pipeline: &FramePipeline,
    log_time: i64,
    error: &str,
) -> FrameRecord {
    let mut record = FrameRecord::empty(
        &log_time.to_string(),
        pipeline.params().focal_reference_name(),
    );
    let (dropped, _) = replay_drops(&ReplayDrops::default());
    let keys = [
        ("stamp_ns", json!(log_time)),
        ("log_time_ns", json!(log_time)),
        ("image_topic", json!(replay.image_topic())),
        ("points_topic", json!(replay.points_topic())),
        ("radar_stamp_ns", Value::Null),
        ("dt_ms", Value::Null),
        ("pairing_unambiguous", json!(false)),
        ("points_in", json!(0)),
        ("dropped", dropped),
    ];
    record.extra = keys.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    record.error = Some(error.to_string());
    record
}

/// Runs one frame through the pipeline and writes its files; returns its record, the
/// prediction when it succeeded (for `--out-mcap`) and the saturated png16 pixels.
fn process(
    pipeline: &FramePipeline,
    replay: &McapReplay,
    frame: &ReplayFrame,
    read_ms: f64,
    run: &ReplayRun,
    console: &Console,
) -> (FrameRecord, Option<Prediction>, usize) {
    let start = Instant::now();
    let mut record = FrameRecord::empty(&frame.stem, pipeline.params().focal_reference_name());
    record.width = Some(frame.image.width);
    record.height = Some(frame.image.height);
    record.points_read = Some(frame.points.len());
    record.latency_phases_ms.read = Some(read_ms);
    record.extra = replay_keys(replay, frame);
    let (_, drop_warnings) = replay_drops(&frame.dropped);
    record.warnings = drop_warnings;
    let mut saturated = 0;
    let result = (|| -> Result<Prediction, String> {
        let points = PointsFile {
            format: PointsFormat::Uvd,
            rows: frame.points.clone(),
        };
        let prediction = pipeline.predict(&frame.image, &frame.intrinsics, &points)?;
        record.set_prediction(&prediction);
        record.points_dropped = record.points_dropped.map(|n| n + frame.dropped.total());

        let write_start = Instant::now();
        let extra: Vec<ExtraFile> = if run.save_points {
            vec![ExtraFile {
                key: "points",
                relative: points_relative(&frame.stem),
                bytes: points_csv(&frame.points),
            }]
        } else {
            Vec::new()
        };
        let written = write_frame_with(
            &run.out,
            &frame.stem,
            &run.outputs,
            &prediction,
            &frame.image.rgb8,
            &extra,
        )?;
        record.latency_phases_ms.write = Some(ms_since(write_start));
        saturated = written.saturated;
        record.file = written.depth_file();
        record.outputs = written.outputs;
        record.set_depth_stats(&prediction.map);
        Ok(prediction)
    })();
    record.latency_ms = read_ms + ms_since(start);
    for warning in &record.warnings {
        console.warn(&frame.stem, warning);
    }
    match result {
        Ok(prediction) => {
            record.ok = true;
            (record, Some(prediction), saturated)
        }
        Err(error) => {
            console.error(&frame.stem, &error);
            record.ok = false;
            record.error = Some(error);
            record.file = None;
            record.outputs.clear();
            (record, None, 0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_csv_round_trips_every_value() {
        let points = [
            [0.1, 239.49999999999997, 1e-7],
            [-0.5, 3.0, 35.123456789012345],
        ];
        let text = String::from_utf8(points_csv(&points)).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("u,v,depth"));
        for (line, want) in lines.zip(&points) {
            let got: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(got, want.to_vec(), "{line}");
            assert!(!line.contains('e'), "no exponent: {line}");
        }
        assert_eq!(points_csv(&[]), b"u,v,depth\n");
    }

    #[test]
    fn drops_object_has_every_reason_and_warns_for_nonzero_ones() {
        let drops = ReplayDrops {
            nonfinite: 1,
            zero: 0,
            behind: 2,
            fold: 0,
            outside: 3,
        };
        let (object, warnings) = replay_drops(&drops);
        assert_eq!(
            object,
            json!({"nonfinite": 1, "zero": 0, "behind": 2, "fold": 0, "outside": 3})
        );
        assert_eq!(
            warnings,
            vec![
                "dropped_nonfinite: 1 point(s)",
                "dropped_behind: 2 point(s)",
                "dropped_outside: 3 point(s)"
            ]
        );
    }
}
