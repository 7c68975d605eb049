//! CameraInfo to the intrinsics of the decoded image (spec/io.md 2.9).

use super::msgs::CameraInfo;
use crate::camera::{Distortion, Intrinsics};

/// Why a camera_info cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraInfoError {
    /// fx, fy not finite and positive or cx, cy not finite.
    #[error("camera_info on {topic} is not calibrated (K = {k:?})")]
    NotCalibrated {
        /// The camera_info topic.
        topic: String,
        /// Its K.
        k: [f64; 9],
    },
    /// More coefficients than the model has, and not all zero.
    #[error(
        "camera_info on {topic}: distortion model {model} takes {max} coefficients, D = {d:?}"
    )]
    ExtraCoefficients {
        /// The camera_info topic.
        topic: String,
        /// Its distortion model.
        model: String,
        /// Coefficients the model takes.
        max: usize,
        /// Its D.
        d: Vec<f64>,
    },
    /// A model outside the supported list with a non-zero D.
    #[error("camera_info on {topic}: unsupported distortion model \"{model}\" with D = {d:?}")]
    UnknownModel {
        /// The camera_info topic.
        topic: String,
        /// Its distortion model.
        model: String,
        /// Its D.
        d: Vec<f64>,
    },
}

fn padded<const N: usize>(d: &[f64]) -> [f64; N] {
    let mut out = [0.0; N];
    for (o, v) in out.iter_mut().zip(d) {
        *o = *v;
    }
    out
}

/// The distortion of a camera_info; `Ok((d, true))` when the model is unknown but D is all
/// zero (no distortion; the caller warns once).
fn distortion(info: &CameraInfo, topic: &str) -> Result<(Distortion, bool), CameraInfoError> {
    let d = &info.d;
    let model = info.distortion_model.as_str();
    let max = match model {
        "plumb_bob" => 5,
        "rational_polynomial" => 8,
        "equidistant" | "fisheye" => 4,
        _ => 0,
    };
    let all_zero = d.iter().all(|&v| v == 0.0);
    let known = max > 0 || model.is_empty() || model == "none";
    if !known && !all_zero {
        return Err(CameraInfoError::UnknownModel {
            topic: topic.into(),
            model: model.into(),
            d: d.clone(),
        });
    }
    if d.iter().skip(max).any(|&v| v != 0.0) {
        return Err(CameraInfoError::ExtraCoefficients {
            topic: topic.into(),
            model: model.into(),
            max,
            d: d.clone(),
        });
    }
    if all_zero {
        return Ok((Distortion::None, !known));
    }
    Ok((
        match max {
            5 => Distortion::PlumbBob(padded(d)),
            8 => Distortion::RationalPolynomial(padded(d)),
            _ => Distortion::Equidistant(padded(d)),
        },
        false,
    ))
}

/// Notes for the caller to turn into once-per-run warnings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IntrinsicsNotes {
    /// The distortion model is unknown and D is all zero (used as no distortion).
    pub unknown_model: bool,
    /// The decoded image size differs from the camera_info's, intrinsics were rescaled.
    pub rescaled: bool,
    /// Binning, ROI or rescaling changed K (P can no longer be copied as is).
    pub k_changed: bool,
}

/// The intrinsics of a `image_width` x `image_height` decoded image from its camera_info:
/// raw K and D (or P without distortion when `rectified`), then binning, ROI and rescaling
/// as ROS image_geometry does.
pub fn intrinsics_for_image(
    info: &CameraInfo,
    topic: &str,
    rectified: bool,
    image_width: u32,
    image_height: u32,
) -> Result<(Intrinsics, IntrinsicsNotes), CameraInfoError> {
    let (fx, skew, cx, fy, cy) = if rectified {
        (info.p[0], info.p[1], info.p[2], info.p[5], info.p[6])
    } else {
        (info.k[0], info.k[1], info.k[2], info.k[4], info.k[5])
    };
    let calibrated = fx.is_finite()
        && fx > 0.0
        && fy.is_finite()
        && fy > 0.0
        && cx.is_finite()
        && cy.is_finite();
    if !calibrated {
        return Err(CameraInfoError::NotCalibrated {
            topic: topic.into(),
            k: info.k,
        });
    }
    let mut notes = IntrinsicsNotes::default();
    let distortion = if rectified {
        Distortion::None
    } else {
        let (d, unknown) = distortion(info, topic)?;
        notes.unknown_model = unknown;
        d
    };

    let bx = f64::from(info.binning_x.max(1));
    let by = f64::from(info.binning_y.max(1));
    let roi = info.roi;
    let roi_numbers = [roi.x_offset, roi.y_offset, roi.width, roi.height];
    let full_image = roi.x_offset == 0
        && roi.y_offset == 0
        && roi.width == info.width
        && roi.height == info.height;
    let roi_used = roi_numbers.iter().any(|&v| v != 0) && !full_image;
    let (ox, oy) = if roi_used {
        (f64::from(roi.x_offset), f64::from(roi.y_offset))
    } else {
        (0.0, 0.0)
    };
    let (mut fx, mut skew, mut cx, mut fy, mut cy) =
        (fx / bx, skew / bx, (cx - ox) / bx, fy / by, (cy - oy) / by);
    notes.k_changed = bx != 1.0 || by != 1.0 || roi_used;

    let (full_w, full_h) = if roi_used {
        (roi.width, roi.height)
    } else {
        (info.width, info.height)
    };
    let expected_w = full_w / info.binning_x.max(1);
    let expected_h = full_h / info.binning_y.max(1);
    let unset = info.width == 0 && info.height == 0;
    if !unset
        && (expected_w, expected_h) != (image_width, image_height)
        && expected_w > 0
        && expected_h > 0
    {
        let sx = f64::from(image_width) / f64::from(expected_w);
        let sy = f64::from(image_height) / f64::from(expected_h);
        fx *= sx;
        skew *= sx;
        cx = (cx + 0.5) * sx - 0.5;
        fy *= sy;
        cy = (cy + 0.5) * sy - 0.5;
        notes.rescaled = true;
        notes.k_changed = true;
    }
    let intrinsics = Intrinsics {
        fx,
        fy,
        cx,
        cy,
        skew,
        width: image_width,
        height: image_height,
        distortion,
    };
    Ok((intrinsics, notes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::{Header, RegionOfInterest};

    fn info(model: &str, d: &[f64]) -> CameraInfo {
        CameraInfo {
            header: Header::default(),
            height: 240,
            width: 320,
            distortion_model: model.into(),
            d: d.to_vec(),
            k: [262.5, 0.5, 158.7, 0.0, 261.8, 121.3, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                250.0, 0.0, 160.0, 3.0, 0.0, 251.0, 120.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        }
    }

    #[test]
    fn plain_k_and_models() {
        let (i, n) =
            intrinsics_for_image(&info("plumb_bob", &[0.1, 0.2]), "/c", false, 320, 240).unwrap();
        assert_eq!(
            (i.fx, i.skew, i.cx, i.fy, i.cy),
            (262.5, 0.5, 158.7, 261.8, 121.3)
        );
        assert!(
            matches!(i.distortion, Distortion::PlumbBob([a, b, 0.0, 0.0, 0.0]) if a == 0.1 && b == 0.2)
        );
        assert_eq!(n, IntrinsicsNotes::default());
        let (i, _) = intrinsics_for_image(
            &info("fisheye", &[0.1, 0.0, 0.0, 0.2]),
            "/c",
            false,
            320,
            240,
        )
        .unwrap();
        assert!(matches!(i.distortion, Distortion::Equidistant(_)));
        let rp = [0.1, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0];
        let (i, _) =
            intrinsics_for_image(&info("rational_polynomial", &rp), "/c", false, 320, 240).unwrap();
        assert!(matches!(i.distortion, Distortion::RationalPolynomial(_)));
        let (i, _) =
            intrinsics_for_image(&info("plumb_bob", &[0.0; 5]), "/c", false, 320, 240).unwrap();
        assert!(matches!(i.distortion, Distortion::None));
        let (i, n) =
            intrinsics_for_image(&info("weird", &[0.0; 3]), "/c", false, 320, 240).unwrap();
        assert!(matches!(i.distortion, Distortion::None) && n.unknown_model);
        assert!(intrinsics_for_image(&info("weird", &[0.1]), "/c", false, 320, 240).is_err());
        assert!(intrinsics_for_image(&info("", &[0.1]), "/c", false, 320, 240).is_err());
        let e = intrinsics_for_image(
            &info("plumb_bob", &[0.1, 0.0, 0.0, 0.0, 0.0, 0.2]),
            "/c",
            false,
            320,
            240,
        );
        assert!(matches!(e, Err(CameraInfoError::ExtraCoefficients { .. })));
    }

    #[test]
    fn uncalibrated_is_an_error_naming_the_topic() {
        let mut c = info("", &[]);
        c.k[0] = 0.0;
        let e = intrinsics_for_image(&c, "/cam/info", false, 320, 240).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("camera_info on /cam/info is not calibrated (K = "),
            "{e}"
        );
        c.k[0] = 100.0;
        c.k[5] = f64::NAN;
        assert!(intrinsics_for_image(&c, "/c", false, 320, 240).is_err());
    }

    #[test]
    fn rectified_uses_p_without_distortion() {
        let (i, _) =
            intrinsics_for_image(&info("plumb_bob", &[0.1]), "/c", true, 320, 240).unwrap();
        assert_eq!(
            (i.fx, i.skew, i.cx, i.fy, i.cy),
            (250.0, 0.0, 160.0, 251.0, 120.0)
        );
        assert!(matches!(i.distortion, Distortion::None));
    }

    #[test]
    fn binning_roi_and_rescale() {
        let mut c = info("", &[]);
        c.binning_x = 2;
        c.binning_y = 2;
        c.roi = RegionOfInterest {
            x_offset: 10,
            y_offset: 20,
            width: 200,
            height: 100,
            do_rectify: false,
        };
        let (i, n) = intrinsics_for_image(&c, "/c", false, 100, 50).unwrap();
        let want = (
            131.25,
            0.25,
            (158.7 - 10.0) / 2.0,
            130.9,
            (121.3 - 20.0) / 2.0,
        );
        assert_eq!((i.fx, i.skew, i.cx, i.fy, i.cy), want);
        assert!(n.k_changed && !n.rescaled);
        // full-image ROI is not an ROI; a half-size image rescales K about pixel centres
        let mut c = info("", &[]);
        c.roi = RegionOfInterest {
            x_offset: 0,
            y_offset: 0,
            width: 320,
            height: 240,
            do_rectify: false,
        };
        let (i, n) = intrinsics_for_image(&c, "/c", false, 160, 120).unwrap();
        assert_eq!(
            (i.fx, i.cx, i.cy),
            (131.25, (158.7 + 0.5) * 0.5 - 0.5, (121.3 + 0.5) * 0.5 - 0.5)
        );
        assert!(n.rescaled);
        // width = height = 0: unset, the decoded size is taken
        let mut c = info("", &[]);
        c.width = 0;
        c.height = 0;
        let (i, n) = intrinsics_for_image(&c, "/c", false, 640, 480).unwrap();
        assert_eq!((i.fx, i.width, i.height), (262.5, 640, 480));
        assert!(!n.rescaled);
    }
}
