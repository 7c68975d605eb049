//! The evaluation report (spec/pipeline.md 6.7, 6.8): `report.md`, `report.json`,
//! `frames.csv` and, with `--plot`, one PNG per dataset.
//!
//! The caller declares the methods (in command-line order), then per dataset adds every
//! frame of every method ([`Report::add_frame`]) or excludes a frame for all methods
//! ([`Report::exclude_frame`]), and finally [`Report::write`]s the directory.

use std::path::Path;

use serde_json::{json, Value};

use crate::metrics::{summarize, DatasetScore, FrameScore, Metrics};
use crate::rank::average_ranks;

/// How a method fared on one evaluated frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameStatus {
    /// Predicted and scored.
    Ok,
    /// No prediction (file missing or unreadable, a baseline that cannot predict).
    Missing,
    /// The frame failed in the per-frame pipeline (sections 1-4).
    Failed,
}

impl FrameStatus {
    fn label(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Missing => "missing",
            Self::Failed => "failed",
        }
    }
}

/// One (method, frame) result.
#[derive(Debug, Clone, PartialEq)]
struct FrameResult {
    stem: String,
    status: FrameStatus,
    score: FrameScore,
}

/// One dataset of the report.
#[derive(Debug, Clone, PartialEq)]
struct Dataset {
    name: String,
    folder: String,
    excluded: Vec<String>,
    /// Per method (report order), the evaluated frames in insertion order.
    frames: Vec<Vec<FrameResult>>,
}

impl Dataset {
    /// A method's dataset values; `None` when it has no evaluated frame.
    fn score(&self, method: usize) -> Option<DatasetScore> {
        summarize(self.frames[method].iter().map(|f| &f.score))
    }

    /// Number of evaluated frames (the most any method has; all have the same when the
    /// caller scores every method on every frame, as 6.3 requires).
    fn evaluated(&self) -> usize {
        self.frames.iter().map(Vec::len).max().unwrap_or(0)
    }
}

/// Handle of a dataset added to a [`Report`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DatasetId(usize);

/// Handle of a method of a [`Report`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MethodId(usize);

/// A method's entry in the final ranking.
#[derive(Debug, Clone, PartialEq)]
pub struct Ranked {
    /// The method's name.
    pub method: String,
    /// Mean rank over the ranked columns; `None` when no dataset had an evaluated frame.
    pub avg_rank: Option<f64>,
}

/// The results of one `eval` call.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Report {
    methods: Vec<String>,
    latencies: Vec<Option<f64>>,
    datasets: Vec<Dataset>,
}

impl Report {
    /// A report for `methods`, in the order they were given (the order of ties).
    pub fn new<S: Into<String>>(methods: impl IntoIterator<Item = S>) -> Self {
        let methods: Vec<String> = methods.into_iter().map(Into::into).collect();
        Self {
            latencies: vec![None; methods.len()],
            methods,
            datasets: Vec::new(),
        }
    }

    /// The handle of method `name`, if it was declared.
    pub fn method(&self, name: &str) -> Option<MethodId> {
        self.methods.iter().position(|m| m == name).map(MethodId)
    }

    /// Records a method's mean latency per frame in seconds (shown in the plots' scatter).
    pub fn set_latency(&mut self, method: MethodId, seconds: f64) {
        if let Some(l) = self.latencies.get_mut(method.0) {
            *l = Some(seconds);
        }
    }

    /// Adds a dataset: `name` from dataset.json or the folder name, `folder` the folder's
    /// own name (used for the plot's file name).
    pub fn add_dataset(&mut self, name: &str, folder: &str) -> DatasetId {
        self.datasets.push(Dataset {
            name: name.to_string(),
            folder: folder.to_string(),
            excluded: Vec::new(),
            frames: vec![Vec::new(); self.methods.len()],
        });
        DatasetId(self.datasets.len() - 1)
    }

    /// Excludes a frame from every method (GT missing, unreadable or without valid pixel).
    pub fn exclude_frame(&mut self, dataset: DatasetId, stem: &str) {
        if let Some(d) = self.datasets.get_mut(dataset.0) {
            d.excluded.push(stem.to_string());
        }
    }

    /// Adds a method's result on an evaluated frame: the score of its prediction, or for
    /// `Missing` / `Failed` the score of [`crate::metrics::score_missing`].
    pub fn add_frame(
        &mut self,
        dataset: DatasetId,
        method: MethodId,
        stem: &str,
        status: FrameStatus,
        score: FrameScore,
    ) {
        if let Some(frames) = self
            .datasets
            .get_mut(dataset.0)
            .and_then(|d| d.frames.get_mut(method.0))
        {
            frames.push(FrameResult {
                stem: stem.to_string(),
                status,
                score,
            });
        }
    }

    /// The ranked columns of 6.7: (dataset, MAE) and (dataset, RMSE) of every dataset with
    /// an evaluated frame; a method without value there ranks last.
    fn rank_columns(&self) -> Vec<Vec<f64>> {
        let mut columns = Vec::new();
        for d in self.datasets.iter().filter(|d| d.evaluated() > 0) {
            let scores: Vec<_> = (0..self.methods.len()).map(|m| d.score(m)).collect();
            let column = |f: fn(&Metrics) -> f64| {
                scores
                    .iter()
                    .map(|s| s.map_or(f64::INFINITY, |s| f(&s.mean)))
                    .collect()
            };
            columns.push(column(|m| m.mae));
            columns.push(column(|m| m.rmse));
        }
        columns
    }

    /// The methods sorted by average rank, ties in declaration order.
    pub fn ranking(&self) -> Vec<Ranked> {
        let ranks = average_ranks(&self.rank_columns(), self.methods.len());
        let mut out: Vec<Ranked> = self
            .methods
            .iter()
            .zip(ranks)
            .map(|(m, r)| Ranked {
                method: m.clone(),
                avg_rank: r,
            })
            .collect();
        out.sort_by(|a, b| {
            a.avg_rank
                .unwrap_or(f64::INFINITY)
                .total_cmp(&b.avg_rank.unwrap_or(f64::INFINITY))
        });
        out
    }

    /// `report.json`: the shape of issue 5 plus `folder`, `nonfinite`, `missing`, `failed`
    /// and `latency_s`; metrics are `null` for a dataset without evaluated frames.
    pub fn to_json(&self) -> Value {
        let metrics = |m: Option<Metrics>| match m {
            Some(m) => {
                json!({"mae": m.mae, "rmse": m.rmse, "absrel": m.absrel, "delta1": m.delta1})
            }
            None => json!({"mae": null, "rmse": null, "absrel": null, "delta1": null}),
        };
        let datasets: Vec<Value> = self
            .datasets
            .iter()
            .map(|d| {
                let methods: Vec<Value> = self
                    .methods
                    .iter()
                    .enumerate()
                    .map(|(i, name)| {
                        let score = d.score(i);
                        let stems = |status| {
                            let mut s: Vec<&str> =
                                d.frames[i].iter().filter(|f| f.status == status).map(|f| f.stem.as_str()).collect();
                            s.sort_unstable();
                            s
                        };
                        let mut entry = metrics(score.map(|s| s.mean));
                        entry["name"] = json!(name);
                        entry["pooled"] = metrics(score.map(|s| s.pooled));
                        entry["nonfinite"] = json!(score.map_or(0, |s| s.nonfinite));
                        entry["missing"] = json!(stems(FrameStatus::Missing));
                        entry["failed"] = json!(stems(FrameStatus::Failed));
                        entry["latency_s"] = json!(self.latencies[i]);
                        entry
                    })
                    .collect();
                let mut excluded = d.excluded.clone();
                excluded.sort_unstable();
                json!({"name": d.name, "folder": d.folder, "frames": d.evaluated(), "excluded": excluded, "methods": methods})
            })
            .collect();
        let ranking: Vec<Value> = self
            .ranking()
            .into_iter()
            .map(|r| json!({"method": r.method, "avg_rank": r.avg_rank}))
            .collect();
        json!({"datasets": datasets, "ranking": ranking})
    }

    /// `report.md`: the paper's table (methods as rows sorted by average rank, an MAE / RMSE
    /// column pair per dataset, average rank last), then the secondary metrics.
    pub fn to_markdown(&self) -> String {
        let ranking = self.ranking();
        let cell = |v: Option<f64>, digits: usize| {
            v.map_or_else(|| "–".to_string(), |v| format!("{v:.digits$}"))
        };
        let mut md = String::from("# dcomplete evaluation\n\nMAE and RMSE in metres, averaged over frames; rank over all MAE and RMSE columns.\n\n| Method |");
        let mut rule = String::from("|---|");
        for d in &self.datasets {
            let name = d.name.replace('|', "\\|");
            md.push_str(&format!(" {name} MAE | {name} RMSE |"));
            rule.push_str("---:|---:|");
        }
        md.push_str(" Avg. rank |\n");
        md.push_str(&rule);
        md.push_str("---:|\n");
        for r in &ranking {
            let Some(m) = self.method(&r.method) else {
                continue;
            };
            md.push_str(&format!("| {} |", r.method.replace('|', "\\|")));
            for d in &self.datasets {
                let s = d.score(m.0);
                md.push_str(&format!(
                    " {} | {} |",
                    cell(s.map(|s| s.mean.mae), 3),
                    cell(s.map(|s| s.mean.rmse), 3)
                ));
            }
            md.push_str(&format!(" {} |\n", cell(r.avg_rank, 2)));
        }
        for d in &self.datasets {
            md.push_str(&format!(
                "\n## {}\n\n{} evaluated frame(s), {} excluded.\n\n| Method | MAE | RMSE | AbsRel | δ1 | pooled MAE | pooled RMSE | pooled AbsRel | pooled δ1 | non-finite px | missing | failed |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
                d.name,
                d.evaluated(),
                d.excluded.len()
            ));
            for r in &ranking {
                let Some(m) = self.method(&r.method) else {
                    continue;
                };
                let s = d.score(m.0);
                let count = |status| d.frames[m.0].iter().filter(|f| f.status == status).count();
                let v = |f: fn(&DatasetScore) -> f64| cell(s.as_ref().map(f), 4);
                md.push_str(&format!(
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                    r.method.replace('|', "\\|"),
                    v(|s| s.mean.mae),
                    v(|s| s.mean.rmse),
                    v(|s| s.mean.absrel),
                    v(|s| s.mean.delta1),
                    v(|s| s.pooled.mae),
                    v(|s| s.pooled.rmse),
                    v(|s| s.pooled.absrel),
                    v(|s| s.pooled.delta1),
                    s.map_or(0, |s| s.nonfinite),
                    count(FrameStatus::Missing),
                    count(FrameStatus::Failed),
                ));
            }
        }
        md
    }

    /// `frames.csv` (6.8): one row per (dataset, method, frame), in dataset, method, then
    /// stem order (byte order), excluded frames with empty metrics.
    pub fn to_frames_csv(&self) -> String {
        let mut csv =
            String::from("dataset,method,stem,status,n_valid,nonfinite,mae,rmse,absrel,delta1\n");
        for d in &self.datasets {
            for (m, method) in self.methods.iter().enumerate() {
                let mut rows: Vec<(&str, String)> = d.frames[m]
                    .iter()
                    .map(|f| {
                        let s = &f.score;
                        let mt = &s.metrics;
                        let values = format!(
                            "{},{},{},{},{},{},{}",
                            f.status.label(),
                            s.n_valid,
                            s.nonfinite,
                            mt.mae,
                            mt.rmse,
                            mt.absrel,
                            mt.delta1
                        );
                        (f.stem.as_str(), values)
                    })
                    .chain(
                        d.excluded
                            .iter()
                            .map(|s| (s.as_str(), "excluded,,,,,,".to_string())),
                    )
                    .collect();
                rows.sort_by(|a, b| a.0.cmp(b.0));
                for (stem, values) in rows {
                    csv.push_str(&format!(
                        "{},{},{},{values}\n",
                        csv_field(&d.name),
                        csv_field(method),
                        csv_field(stem)
                    ));
                }
            }
        }
        csv
    }

    /// Writes `report.md`, `report.json`, `frames.csv` and, with `plot`, one
    /// `<dataset folder>.png` per dataset into `dir`, each atomically.
    pub fn write(&self, dir: &Path, plot: bool) -> Result<(), crate::Error> {
        use dcomplete_io::atomic::write_atomic;
        let mut json = serde_json::to_string_pretty(&self.to_json()).unwrap_or_default();
        json.push('\n');
        write_atomic(&dir.join("report.json"), json.as_bytes())?;
        write_atomic(&dir.join("report.md"), self.to_markdown().as_bytes())?;
        write_atomic(&dir.join("frames.csv"), self.to_frames_csv().as_bytes())?;
        if plot {
            for (i, d) in self.datasets.iter().enumerate() {
                let path = dir.join(format!("{}.png", d.folder));
                let png = self.plot(i).map_err(|reason| crate::Error::Plot {
                    file: path.display().to_string(),
                    reason,
                })?;
                write_atomic(&path, &png)?;
            }
        }
        Ok(())
    }

    /// The PNG of dataset `i`: per-frame MAE over the frames (stem order) of every method,
    /// and the latency-vs-MAE scatter of the methods whose latency is known.
    fn plot(&self, i: usize) -> Result<Vec<u8>, String> {
        let d = &self.datasets[i];
        let series: Vec<Vec<f64>> = d
            .frames
            .iter()
            .map(|frames| {
                let mut f: Vec<&FrameResult> = frames.iter().collect();
                f.sort_by(|a, b| a.stem.cmp(&b.stem));
                f.iter().map(|f| f.score.metrics.mae).collect()
            })
            .collect();
        let scatter: Vec<(usize, f64, f64)> = (0..self.methods.len())
            .filter_map(|m| Some((m, self.latencies[m]?, d.score(m)?.mean.mae)))
            .collect();
        crate::plot::render(&series, &scatter)
    }
}

/// An RFC 4180 field: quoted (quotes doubled) when it holds a comma, quote or line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}
