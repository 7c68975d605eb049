//! Dataset folders (pipeline.md 6.1): rgb/, sparse/, intrinsics, optional gt/, shared by
//! `infer`, `eval` and `sparsify`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use dcomplete_io::camera::Intrinsics;
use dcomplete_io::intrinsics::read_intrinsics;

/// Where a frame's intrinsics come from (6.1: first found).
#[derive(Clone, Debug)]
pub enum IntrinsicsSource {
    /// Run-wide (`--intrinsics` or a dataset's intrinsics.json), already validated.
    Shared(Arc<Intrinsics>),
    /// A per-frame file, read with the frame (an error fails the frame).
    PerFrame(PathBuf),
    Missing,
}

impl IntrinsicsSource {
    /// The frame's intrinsics; errors are frame errors naming `image`.
    pub fn load(&self, image: &str) -> Result<Intrinsics, String> {
        match self {
            IntrinsicsSource::Shared(k) => Ok(**k),
            IntrinsicsSource::PerFrame(path) => read_intrinsics(path).map_err(|e| e.to_string()),
            IntrinsicsSource::Missing => Err(format!("{image}: no intrinsics")),
        }
    }
}

/// One frame of a dataset.
#[derive(Clone, Debug)]
pub struct DatasetFrame {
    pub stem: String,
    pub image: PathBuf,
    pub points: PathBuf,
    pub intrinsics: IntrinsicsSource,
    /// gt/<stem>.exr|.png|.npy when exactly one exists.
    pub gt: Option<PathBuf>,
    /// Why the GT cannot be used (two files with the stem), when it cannot.
    pub gt_error: Option<String>,
    /// A frame error found by discovery (`ambiguous stem`).
    pub error: Option<String>,
}

/// A dataset folder and its frames, sorted by stem.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub dir: PathBuf,
    /// The folder's own name (output subfolders, `--pred DIR/<name>`).
    pub folder_name: String,
    /// dataset.json's `name`, else the folder name.
    pub name: String,
    pub frames: Vec<DatasetFrame>,
}

/// Image extensions of rgb/ (case-insensitive).
const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];
/// Depth file extensions of gt/ and of `--pred` folders (case-insensitive).
pub const DEPTH_EXTENSIONS: [&str; 3] = ["exr", "png", "npy"];

/// True when `dir` is a dataset (it has rgb/).
pub fn is_dataset(dir: &Path) -> bool {
    dir.join("rgb").is_dir()
}

/// Which cameras a command uses.
#[derive(Clone, Debug)]
pub enum Cameras {
    /// `--intrinsics`: wins over the dataset's files.
    Explicit(Arc<Intrinsics>),
    /// The dataset's intrinsics.json and intrinsics/<stem>.json.
    FromDataset,
    /// No camera is needed (`sparsify`): intrinsics files are not read.
    Unused,
}

/// Opens a dataset. Errors are fatal (no rgb/, invalid dataset-wide intrinsics).
pub fn open_dataset(dir: &Path, cameras: Cameras) -> Result<Dataset, String> {
    if !is_dataset(dir) {
        return Err(format!("{}: not a dataset (no rgb/ folder)", dir.display()));
    }
    let explicit = match &cameras {
        Cameras::Explicit(k) => Some(k.clone()),
        Cameras::FromDataset | Cameras::Unused => None,
    };
    let dataset_wide = dir.join("intrinsics.json");
    let from_dataset = matches!(cameras, Cameras::FromDataset);
    let dataset_wide = if from_dataset && dataset_wide.exists() {
        let k = read_intrinsics(&dataset_wide).map_err(|e| format!("run-wide intrinsics: {e}"))?;
        Some(Arc::new(k))
    } else {
        None
    };
    let images = files_by_stem(&dir.join("rgb"), &IMAGE_EXTENSIONS)?;
    let gts = if dir.join("gt").is_dir() {
        files_by_stem(&dir.join("gt"), &DEPTH_EXTENSIONS)?
    } else {
        BTreeMap::new()
    };
    let mut frames = Vec::with_capacity(images.len());
    for (stem, paths) in images {
        let per_frame = dir.join("intrinsics").join(format!("{stem}.json"));
        let intrinsics = match (&explicit, &dataset_wide) {
            (Some(k), _) => IntrinsicsSource::Shared(k.clone()),
            _ if from_dataset && per_frame.is_file() => IntrinsicsSource::PerFrame(per_frame),
            (None, Some(k)) => IntrinsicsSource::Shared(k.clone()),
            (None, None) => IntrinsicsSource::Missing,
        };
        let gt_paths = gts.get(&stem);
        frames.push(DatasetFrame {
            image: paths[0].clone(),
            points: dir.join("sparse").join(format!("{stem}.csv")),
            intrinsics,
            gt: gt_paths.filter(|p| p.len() == 1).map(|p| p[0].clone()),
            gt_error: gt_paths.filter(|p| p.len() > 1).map(|p| ambiguous(p)),
            error: (paths.len() > 1).then(|| ambiguous(&paths)),
            stem,
        });
    }
    Ok(Dataset {
        dir: dir.to_path_buf(),
        folder_name: folder_name(dir),
        name: dataset_name(dir),
        frames,
    })
}

fn ambiguous(paths: &[PathBuf]) -> String {
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    format!("ambiguous stem: {}", names.join(", "))
}

/// Files of `dir` with one of `extensions`, names starting with `.` ignored, grouped by stem
/// (sorted by the UTF-8 bytes of the stem).
pub fn files_by_stem(
    dir: &Path,
    extensions: &[&str],
) -> Result<BTreeMap<String, Vec<PathBuf>>, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut by_stem: BTreeMap<String, Vec<PathBuf>> = BTreeMap::new();
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().to_string();
        if name.starts_with('.') || !path.is_file() {
            continue;
        }
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase());
        if ext.is_some_and(|e| extensions.contains(&e.as_str())) {
            by_stem.entry(stem_of(&path)).or_default().push(path);
        }
    }
    for paths in by_stem.values_mut() {
        paths.sort();
    }
    Ok(by_stem)
}

/// dataset.json's `name` when it is a string, else the folder name.
fn dataset_name(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("dataset.json"))
        .ok()
        .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
        .and_then(|v| v.get("name").and_then(|n| n.as_str()).map(str::to_string))
        .unwrap_or_else(|| folder_name(dir))
}

/// The last path component of the folder (resolved, so `.` names the real folder).
pub fn folder_name(dir: &Path) -> String {
    let absolute = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    absolute
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "dataset".to_string())
}

/// The file name without its last extension, case kept (pipeline.md 5.2).
pub fn stem_of(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default()
}
