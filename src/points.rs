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
            SparsePoint {
                u: row[0],
                v: row[1],
                depth: row[2],
            }
        }
        PointsFormat::Xyz => {
            if row[2] <= 0.0 {
                return Err(Drop::BehindCamera);
            }
            match projector.project(row) {
                Projection::Pixel { u, v } => SparsePoint {
                    u,
                    v,
                    depth: row[2],
                },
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

#[cfg(test)]
mod tests {
    use super::*;
    use dcomplete_io::camera::{Distortion, Intrinsics};

    fn camera(distortion: Distortion) -> Projector {
        Projector::new(&Intrinsics {
            fx: 600.0,
            fy: 600.0,
            cx: 319.5,
            cy: 239.5,
            skew: 0.0,
            width: 640,
            height: 480,
            distortion,
        })
    }

    fn uvd(rows: &[[f64; 3]]) -> PointsFile {
        PointsFile {
            format: PointsFormat::Uvd,
            rows: rows.to_vec(),
        }
    }

    #[test]
    fn each_rule_counts_its_reason_in_order() {
        let nan = f64::NAN;
        let rows = [
            [320.0, 240.0, 5.0],       // used
            [nan, 240.0, 5.0],         // non_finite
            [1.0, 1.0, f64::INFINITY], // non_finite beats nonpositive / range
            [320.0, 240.0, 0.0],       // nonpositive_depth
            [320.0, 240.0, -2.0],      // nonpositive_depth
            [639.5, 100.0, 5.0],       // outside_image (right border is exclusive)
            [-0.5001, 10.0, 5.0],      // outside_image
            [100.0, 100.0, 0.49],      // out_of_range
            [100.0, 100.0, 80.01],     // out_of_range
            [100.0, 100.0, 0.5],       // d_min kept
            [100.0, 100.0, 80.0],      // d_max kept
            [320.0, 240.0, 5.0],       // duplicate
            [320.0, 240.0, 6.0],       // same pixel, other depth: used
            [-0.5, -0.5, 3.0],         // border corner: used
            [639.4999, 479.4999, 3.0],
        ];
        let (used, drops) =
            select_points(&uvd(&rows), &camera(Distortion::None), 640, 480, 0.5, 80.0);
        assert_eq!(
            drops,
            DropCounts {
                non_finite: 2,
                nonpositive_depth: 2,
                behind_camera: 0,
                outside_image: 2,
                out_of_range: 2,
                duplicate: 1
            }
        );
        assert_eq!(used.len(), 6);
        assert_eq!(
            used[0],
            SparsePoint {
                u: 320.0,
                v: 240.0,
                depth: 5.0
            }
        );
        assert_eq!(used[3].depth, 6.0);
        assert_eq!(drops.total() + used.len(), rows.len());
        assert_eq!(
            drops.warnings(),
            vec![
                "dropped_non_finite: 2 point(s)",
                "dropped_nonpositive_depth: 2 point(s)",
                "dropped_outside_image: 2 point(s)",
                "dropped_out_of_range: 2 point(s)",
                "dropped_duplicate: 1 point(s)",
            ]
        );
    }

    #[test]
    fn xyz_points_are_projected_with_the_scaled_camera() {
        // pipeline.md 3, worked example 7: (1, 0.5, 6) -> (419.5, 289.5).
        let file = PointsFile {
            format: PointsFormat::Xyz,
            rows: vec![
                [1.0, 0.5, 6.0],
                [0.0, 0.0, -1.0],
                [0.0, 0.0, 0.0],
                [100.0, 0.0, 1.0],
            ],
        };
        let (used, drops) = select_points(&file, &camera(Distortion::None), 640, 480, 0.5, 80.0);
        assert_eq!(used.len(), 1);
        assert!((used[0].u - 419.5).abs() < 1e-9 && (used[0].v - 289.5).abs() < 1e-9);
        assert_eq!(used[0].depth, 6.0);
        assert_eq!(drops.behind_camera, 2);
        assert_eq!(drops.outside_image, 1);
    }

    #[test]
    fn xyz_beyond_the_fold_radius_is_outside() {
        // Strong barrel distortion folds back near r = 1; r = 2.9 would land at a false pixel.
        let fold = camera(Distortion::PlumbBob([-0.21, 0.045, 0.0, 0.0, -0.004]));
        let file = PointsFile {
            format: PointsFormat::Xyz,
            rows: vec![[2.9, 0.0, 1.0], [0.1, 0.0, 1.0]],
        };
        let (used, drops) = select_points(&file, &fold, 640, 480, 0.5, 80.0);
        assert_eq!(drops.outside_image, 1);
        assert_eq!(used.len(), 1);
    }
}
