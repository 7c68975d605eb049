//! The files of one frame (pipeline.md 5.1, 5.3): encoded in memory, staged as temporaries,
//! renamed together only when every one was written.

use std::collections::BTreeMap;
use std::path::Path;
use std::str::FromStr;

use dcomplete_io::atomic::StagedFiles;
use dcomplete_io::depth;

use crate::frame::Prediction;

/// A depth file format of `--format`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthFormat {
    Exr,
    Npy,
    Png16,
}

impl DepthFormat {
    /// The key used in frames.jsonl `outputs` and on the command line.
    pub fn key(self) -> &'static str {
        match self {
            DepthFormat::Exr => "exr",
            DepthFormat::Npy => "npy",
            DepthFormat::Png16 => "png16",
        }
    }

    fn extension(self) -> &'static str {
        match self {
            DepthFormat::Exr => "exr",
            DepthFormat::Npy => "npy",
            DepthFormat::Png16 => "png",
        }
    }
}

impl FromStr for DepthFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "exr" => Ok(DepthFormat::Exr),
            "npy" => Ok(DepthFormat::Npy),
            "png16" => Ok(DepthFormat::Png16),
            other => Err(format!(
                "unknown format {other:?} (expected exr, npy or png16)"
            )),
        }
    }
}

/// What `--format`, `--preview` and `--pointcloud` ask for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OutputOptions {
    /// Listed formats, each once, in the order exr, npy, png16.
    pub formats: Vec<DepthFormat>,
    pub preview: bool,
    pub pointcloud: bool,
}

impl OutputOptions {
    /// Builds the options from the (possibly repeated, comma-separated) `--format` values.
    pub fn new(format_args: &[String], preview: bool, pointcloud: bool) -> Result<Self, String> {
        let mut listed = Vec::new();
        for arg in format_args {
            for part in arg.split(',') {
                listed.push(part.parse::<DepthFormat>()?);
            }
        }
        let formats = if listed.is_empty() {
            vec![DepthFormat::Exr]
        } else {
            [DepthFormat::Exr, DepthFormat::Npy, DepthFormat::Png16]
                .into_iter()
                .filter(|f| listed.contains(f))
                .collect()
        };
        Ok(OutputOptions {
            formats,
            preview,
            pointcloud,
        })
    }

    /// The subfolders of OUT this run writes into.
    pub fn subdirs(&self) -> Vec<&'static str> {
        let mut dirs = vec!["depth"];
        if self.preview {
            dirs.push("preview");
        }
        if self.pointcloud {
            dirs.push("pointcloud");
        }
        dirs
    }

    /// Every file this run writes for `stem`, with its path relative to OUT.
    pub fn files_for(&self, stem: &str) -> Vec<(OutputFile, String)> {
        let mut files: Vec<(OutputFile, String)> = self
            .formats
            .iter()
            .map(|&f| {
                (
                    OutputFile::Depth(f),
                    format!("depth/{stem}.{}", f.extension()),
                )
            })
            .collect();
        if self.preview {
            files.push((OutputFile::Preview, format!("preview/{stem}.png")));
        }
        if self.pointcloud {
            files.push((OutputFile::PointCloud, format!("pointcloud/{stem}.ply")));
        }
        files
    }
}

/// One kind of file a frame writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputFile {
    Depth(DepthFormat),
    Preview,
    PointCloud,
}

impl OutputFile {
    /// The key of frames.jsonl `outputs`.
    pub fn key(self) -> &'static str {
        match self {
            OutputFile::Depth(format) => format.key(),
            OutputFile::Preview => "preview",
            OutputFile::PointCloud => "pointcloud",
        }
    }
}

/// What was written for a frame.
#[derive(Debug, Default)]
pub struct WrittenFiles {
    /// outputs key -> path relative to OUT.
    pub outputs: BTreeMap<String, String>,
    /// Pixels clamped to 65535 mm in the 16-bit PNG.
    pub saturated: usize,
}

impl WrittenFiles {
    /// frames.jsonl `file`: the first of exr, npy, png16 that was written.
    pub fn depth_file(&self) -> Option<String> {
        ["exr", "npy", "png16"]
            .iter()
            .find_map(|k| self.outputs.get(*k).cloned())
    }
}

/// Encodes every requested file of the frame, stages them under OUT and renames them into
/// place together. On error nothing of the frame is left under OUT.
pub fn write_frame(
    out: &Path,
    stem: &str,
    options: &OutputOptions,
    prediction: &Prediction,
    rgb8: &[u8],
) -> Result<WrittenFiles, String> {
    write_frame_with(out, stem, options, prediction, rgb8, &[])
}

/// A file of a frame besides the depth outputs (replay's `--save-points` CSV), written and
/// renamed together with them.
pub struct ExtraFile {
    /// The frames.jsonl `outputs` key.
    pub key: &'static str,
    /// Path relative to OUT.
    pub relative: String,
    /// The whole file.
    pub bytes: Vec<u8>,
}

/// [`write_frame`] plus `extra` files, all renamed into place together.
pub fn write_frame_with(
    out: &Path,
    stem: &str,
    options: &OutputOptions,
    prediction: &Prediction,
    rgb8: &[u8],
    extra: &[ExtraFile],
) -> Result<WrittenFiles, String> {
    let (w, h, map) = (prediction.width, prediction.height, &prediction.map);
    let mut staged = StagedFiles::new();
    let mut written = WrittenFiles::default();
    for file in extra {
        staged
            .stage(&out.join(&file.relative), &file.bytes)
            .map_err(|e| e.to_string())?;
        written
            .outputs
            .insert(file.key.to_string(), file.relative.clone());
    }
    for (kind, relative) in options.files_for(stem) {
        let bytes = match kind {
            OutputFile::Depth(DepthFormat::Exr) => {
                depth::encode_exr(w, h, map).map_err(|e| e.to_string())?
            }
            OutputFile::Depth(DepthFormat::Npy) => depth::encode_npy(w, h, map),
            OutputFile::Depth(DepthFormat::Png16) => {
                let (bytes, saturated) =
                    depth::encode_png16(w, h, map).map_err(|e| e.to_string())?;
                written.saturated = saturated;
                bytes
            }
            OutputFile::Preview => depth::encode_preview(w, h, map).map_err(|e| e.to_string())?,
            OutputFile::PointCloud => depth::encode_ply(w, h, map, &prediction.intrinsics, rgb8),
        };
        staged
            .stage(&out.join(&relative), &bytes)
            .map_err(|e| e.to_string())?;
        written.outputs.insert(kind.key().to_string(), relative);
    }
    staged.commit().map_err(|e| e.to_string())?;
    Ok(written)
}
