//! The drop rules of pipeline.md 1.5: which rows of a points file reach the sparse encoder.

use dcomplete_io::camera::{inside_image, Projection, Projector};
use dcomplete_io::points::{PointsFile, PointsFormat};
use dcomplete_sparse::SparsePoint;
use serde::Serialize;

/// Points dropped per reason, in the order of the rule table (all keys always present in JSON).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DropCounts {
    pub non_finite: usize,
    pub nonpositive_depth: usize,
    pub behind_camera: usize,
    pub outside_image: usize,
    pub out_of_range: usize,
    pub duplicate: usize,
}

impl DropCounts {
    /// All drops together.
    pub fn total(&self) -> usize {
        self.reasons().iter().map(|(_, n)| n).sum()
    }

    /// `(reason, count)` in rule order, for warnings.
    pub fn reasons(&self) -> [(&'static str, usize); 6] {
        [
            ("non_finite", self.non_finite),
            ("nonpositive_depth", self.nonpositive_depth),
            ("behind_camera", self.behind_camera),
            ("outside_image", self.outside_image),
            ("out_of_range", self.out_of_range),
            ("duplicate", self.duplicate),
        ]
    }

    /// One `dropped_<reason>: <n> point(s)` warning per reason with a non-zero count.
    pub fn warnings(&self) -> Vec<String> {
        self.reasons()
            .iter()
            .filter(|(_, n)| *n > 0)
            .map(|(reason, n)| format!("dropped_{reason}: {n} point(s)"))
            .collect()
    }
}

/// Applies the rules of 1.5 in order to every row, in file order. `intrinsics` are the
/// intrinsics scaled to the image (1.2); `projector` is built from them once per frame.
pub fn select_points(
    file: &PointsFile,
    projector: &Projector,
    width: usize,
    height: usize,
    d_min: f64,
    d_max: f64,
) -> (Vec<SparsePoint>, DropCounts) {
    let mut drops = DropCounts::default();
    let mut used: Vec<SparsePoint> = Vec::with_capacity(file.rows.len());
    for row in &file.rows {
        match classify(file.format, *row, projector, width, height, d_min, d_max) {
            Ok(point) => {
                let seen = used
                    .iter()
                    .any(|p| p.u == point.u && p.v == point.v && p.depth == point.depth);
                if seen {
                    drops.duplicate += 1;
                } else {
                    used.push(point);
                }
            }
            Err(reason) => reason.count(&mut drops),
        }
    }
    (used, drops)
}

/// The first rule (1 to 4) that drops a row.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Drop {
    NonFinite,
    NonPositiveDepth,
    BehindCamera,
    OutsideImage,
    OutOfRange,
}

impl Drop {
    fn count(self, drops: &mut DropCounts) {
        let slot = match self {
            Drop::NonFinite => &mut drops.non_finite,
            Drop::NonPositiveDepth => &mut drops.nonpositive_depth,
            Drop::BehindCamera => &mut drops.behind_camera,
            Drop::OutsideImage => &mut drops.outside_image,
            Drop::OutOfRange => &mut drops.out_of_range,
        };
        *slot += 1;
    }
}

fn classify(
    format: PointsFormat,
    row: [f64; 3],
    projector: &Projector,
    width: usize,
    height: usize,
    d_min: f64,
    d_max: f64,
) -> Result<SparsePoint, Drop> {
    if row.iter().any(|x| !x.is_finite()) {
        return Err(Drop::NonFinite);
    }
    let point = match format {
        PointsFormat::Uvd => {
            if row[2] <= 0.0 {
                return Err(Drop::NonPositiveDepth);
            }
            SparsePoint { u: row[0], v: row[1], depth: row[2] }
        }
        PointsFormat::Xyz => {
            if row[2] <= 0.0 {
                return Err(Drop::BehindCamera);
            }
            match projector.project(row) {
                Projection::Pixel { u, v } => SparsePoint { u, v, depth: row[2] },
                Projection::Behind => return Err(Drop::BehindCamera),
                Projection::BeyondFold => return Err(Drop::OutsideImage),
            }
        }
    };
    if !inside_image(point.u, point.v, width, height) {
        return Err(Drop::OutsideImage);
    }
    if point.depth < d_min || point.depth > d_max {
        return Err(Drop::OutOfRange);
    }
    Ok(point)
}
