//! frames.jsonl (io.md 1.7, pipeline.md 5.5): one JSON object per frame, kept in output
//! order and rewritten atomically at most once per second and at the end.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;
use serde_json::{Map, Value};

use crate::frame::Prediction;
use crate::points::DropCounts;

/// Per-phase wall times; a phase that did not run is null.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct PhaseRecord {
    pub read: Option<f64>,
    pub preprocess: Option<f64>,
    pub network: Option<f64>,
    pub postprocess: Option<f64>,
    pub write: Option<f64>,
}

/// One line of frames.jsonl, with the keys of io.md 1.7 and pipeline.md 5.5. Replay adds its
/// own keys through `extra`.
#[derive(Clone, Debug, Serialize)]
pub struct FrameRecord {
    pub file: Option<String>,
    pub points_used: Option<usize>,
    pub points_dropped: Option<usize>,
    pub latency_ms: f64,
    pub depth_min: Option<f64>,
    pub depth_median: Option<f64>,
    pub depth_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    pub image: Option<String>,
    pub stem: String,
    pub dataset: Option<String>,
    pub points_file: Option<String>,
    pub ok: bool,
    pub width: Option<usize>,
    pub height: Option<usize>,
    pub input_width: Option<usize>,
    pub input_height: Option<usize>,
    pub focal: Option<f64>,
    pub focal_reference: &'static str,
    pub points_format: Option<&'static str>,
    pub points_read: Option<usize>,
    pub drop_reasons: Option<DropCounts>,
    pub patches: Option<usize>,
    pub latency_phases_ms: PhaseRecord,
    pub outputs: BTreeMap<String, String>,
    pub warnings: Vec<String>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl FrameRecord {
    /// A record with every computed key null, for `stem`.
    pub fn empty(stem: &str, focal_reference: &'static str) -> FrameRecord {
        FrameRecord {
            file: None,
            points_used: None,
            points_dropped: None,
            latency_ms: 0.0,
            depth_min: None,
            depth_median: None,
            depth_max: None,
            error: None,
            image: None,
            stem: stem.to_string(),
            dataset: None,
            points_file: None,
            ok: false,
            width: None,
            height: None,
            input_width: None,
            input_height: None,
            focal: None,
            focal_reference,
            points_format: None,
            points_read: None,
            drop_reasons: None,
            patches: None,
            latency_phases_ms: PhaseRecord::default(),
            outputs: BTreeMap::new(),
            warnings: Vec::new(),
            extra: Map::new(),
        }
    }

    /// Sets depth_min / median / max over the valid (finite, > 0) pixels of `map`.
    pub fn set_depth_stats(&mut self, map: &[f32]) {
        let mut valid: Vec<f32> = map
            .iter()
            .copied()
            .filter(|d| d.is_finite() && *d > 0.0)
            .collect();
        if valid.is_empty() {
            return;
        }
        valid.sort_unstable_by(f32::total_cmp);
        let n = valid.len();
        let median = if n % 2 == 1 {
            f64::from(valid[n / 2])
        } else {
            (f64::from(valid[n / 2 - 1]) + f64::from(valid[n / 2])) / 2.0
        };
        self.depth_min = Some(f64::from(valid[0]));
        self.depth_median = Some(median);
        self.depth_max = Some(f64::from(valid[n - 1]));
    }

    /// Sets the keys computed by the frame pipeline (sizes, focal, points, drops, patches,
    /// warnings and the preprocess / network / postprocess times).
    pub fn set_prediction(&mut self, prediction: &Prediction) {
        self.input_width = Some(prediction.input_width);
        self.input_height = Some(prediction.input_height);
        self.focal = Some(prediction.focal);
        self.points_used = Some(prediction.points.len());
        self.points_dropped = Some(prediction.points_read - prediction.points.len());
        self.drop_reasons = Some(prediction.drops);
        self.patches = Some(prediction.patches);
        self.warnings.extend(prediction.warnings.iter().cloned());
        self.latency_phases_ms.preprocess = Some(prediction.phases.preprocess);
        self.latency_phases_ms.network = Some(prediction.phases.network);
        self.latency_phases_ms.postprocess = Some(prediction.phases.postprocess);
    }

    /// The record as one JSON line (without the line end).
    pub fn to_line(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }
}

/// The lines of frames.jsonl, kept sorted by a per-frame key (infer: the input index;
/// replay: stamp, then log time).
pub struct FramesLog<K = usize> {
    path: PathBuf,
    lines: BTreeMap<K, String>,
    last_write: Option<Instant>,
}

impl<K: Ord> FramesLog<K> {
    /// An empty log at `OUT/frames.jsonl`.
    pub fn new(out: &Path) -> FramesLog<K> {
        FramesLog {
            path: out.join("frames.jsonl"),
            lines: BTreeMap::new(),
            last_write: None,
        }
    }

    /// Sets the line of the frame with `key`.
    pub fn set(&mut self, key: K, line: String) {
        self.lines.insert(key, line);
    }

    /// Rewrites the file if the last rewrite is more than a second old.
    pub fn maybe_flush(&mut self) -> Result<(), String> {
        match self.last_write {
            Some(t) if t.elapsed() < Duration::from_secs(1) => Ok(()),
            _ => self.flush(),
        }
    }

    /// Rewrites the file atomically with every line set so far, in key order.
    pub fn flush(&mut self) -> Result<(), String> {
        let mut text = String::new();
        for line in self.lines.values() {
            text.push_str(line);
            text.push('\n');
        }
        self.last_write = Some(Instant::now());
        dcomplete_io::atomic::write_atomic(&self.path, text.as_bytes()).map_err(|e| e.to_string())
    }
}

/// A frame's identity across runs: its dataset (null outside datasets) and stem.
pub type FrameKey = (Option<String>, String);

/// The lines of an existing frames.jsonl that say `"ok": true`, by frame (for
/// `--skip-existing`), and warnings for lines that do not parse.
pub fn read_ok_lines(out: &Path) -> (BTreeMap<FrameKey, String>, Vec<String>) {
    let mut ok = BTreeMap::new();
    let mut warnings = Vec::new();
    let path = out.join("frames.jsonl");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return (ok, warnings);
    };
    for (i, line) in text.lines().enumerate() {
        match serde_json::from_str::<Value>(line) {
            Ok(Value::Object(map)) => {
                if map.get("ok") == Some(&Value::Bool(true)) {
                    if let Some(Value::String(stem)) = map.get("stem") {
                        let dataset = map
                            .get("dataset")
                            .and_then(Value::as_str)
                            .map(str::to_string);
                        ok.insert((dataset, stem.clone()), line.to_string());
                    }
                }
            }
            _ => warnings.push(format!(
                "{}: line {} does not parse as a JSON object; ignored",
                path.display(),
                i + 1
            )),
        }
    }
    (ok, warnings)
}
