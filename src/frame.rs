//! The per-frame pipeline shared by `infer`, `replay` and `eval --method dc|dav2-ls`:
//! drop rules, preprocessing, sparse encoding, network, output conversion
//! (pipeline.md sections 1.5 to 4).

use std::time::Instant;

use dcomplete_io::camera::{Intrinsics, Projector};
use dcomplete_io::image::DecodedImage;
use dcomplete_io::points::PointsFile;
use dcomplete_net::{ops, DepthModel, ModelConfig, ModelKind, PhaseTimes, Tensor};
use dcomplete_sparse::{
    focal_length, network_input, network_input_size, preprocess, to_metric_depth, FocalReference,
    SparseEncoder, SparsePoint,
};

use crate::points::{select_points, DropCounts};

/// The constants of pipeline.md that the frame needs, resolved from the command line, the
/// checkpoint's metadata / config.json and the paper's defaults (by the model loader).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PipelineParams {
    pub canonical_focal: f64,
    pub d_min: f64,
    pub d_max: f64,
    pub input_size: usize,
    pub focal_reference: FocalReference,
}

impl PipelineParams {
    /// The parameters a loaded model was resolved with.
    pub fn of(config: &ModelConfig) -> PipelineParams {
        PipelineParams {
            canonical_focal: config.canonical_focal,
            d_min: config.d_min,
            d_max: config.d_max,
            input_size: config.input_size,
            focal_reference: match config.focal_reference {
                dcomplete_net::FocalReference::Image => FocalReference::Image,
                dcomplete_net::FocalReference::Network => FocalReference::Network,
            },
        }
    }

    /// `image` or `network`, as written in frames.jsonl.
    pub fn focal_reference_name(&self) -> &'static str {
        match self.focal_reference {
            FocalReference::Image => "image",
            FocalReference::Network => "network",
        }
    }
}

/// Wall time of the phases of one frame, in milliseconds.
#[derive(Clone, Copy, Debug, Default)]
pub struct Phases {
    pub preprocess: f64,
    pub network: f64,
    pub postprocess: f64,
}

/// Everything one frame produced, before anything is written.
pub struct Prediction {
    pub width: usize,
    pub height: usize,
    pub input_width: usize,
    pub input_height: usize,
    /// The focal length f of pipeline.md section 3 step 1.
    pub focal: f64,
    /// Intrinsics scaled to the image as read (pipeline.md 1.2).
    pub intrinsics: Intrinsics,
    /// H x W row-major: metric depth for a depth-completion model, the upsampled relative
    /// inverse depth for a relative model.
    pub map: Vec<f32>,
    pub points_read: usize,
    pub points: Vec<SparsePoint>,
    pub drops: DropCounts,
    pub patches: usize,
    pub warnings: Vec<String>,
    pub phases: Phases,
}

/// Largest network input accepted (16 Mpx, ~30x a 686x518 input): beyond it an extreme
/// aspect ratio would make the attention's cost and memory explode.
pub const MAX_NETWORK_PIXELS: usize = 4096 * 4096;

/// Runs frames through one model with fixed pipeline parameters.
pub struct FramePipeline<'m> {
    model: &'m DepthModel,
    params: PipelineParams,
}

impl<'m> FramePipeline<'m> {
    /// A pipeline for `model`; the network runs in the caller's current rayon pool.
    pub fn new(model: &'m DepthModel) -> FramePipeline<'m> {
        FramePipeline {
            model,
            params: PipelineParams::of(model.config()),
        }
    }

    /// The resolved parameters.
    pub fn params(&self) -> &PipelineParams {
        &self.params
    }

    /// Sections 1.2 (scaling), 1.5, 2, 3, the network and 4 for one frame. `intrinsics` are
    /// as given (at their calibration resolution); errors are frame errors.
    pub fn predict(
        &self,
        image: &DecodedImage,
        intrinsics: &Intrinsics,
        points: &PointsFile,
    ) -> Result<Prediction, String> {
        self.predict_timed(image, intrinsics, points, None)
    }

    /// [`predict`](Self::predict), adding the network's per-phase times to `phases`.
    pub fn predict_timed(
        &self,
        image: &DecodedImage,
        intrinsics: &Intrinsics,
        points: &PointsFile,
        phases: Option<&mut PhaseTimes>,
    ) -> Result<Prediction, String> {
        let (width, height) = (image.width, image.height);
        let mut warnings = Vec::new();
        if let Some(orientation) = image.exif_orientation {
            warnings.push(format!(
                "exif_orientation_ignored: EXIF orientation {orientation} ignored, pixels used as stored"
            ));
        }
        if intrinsics.aspect_differs(width as u32, height as u32) {
            warnings.push(format!(
                "intrinsics_aspect: intrinsics are for {}x{}, the image is {width}x{height}",
                intrinsics.width, intrinsics.height
            ));
        }
        let intrinsics = intrinsics.scaled_to(width as u32, height as u32);

        let start = Instant::now();
        let projector = Projector::new(&intrinsics);
        let p = &self.params;
        let (used, drops) = select_points(points, &projector, width, height, p.d_min, p.d_max);
        warnings.extend(drops.warnings());
        if used.is_empty() {
            warnings.push(
                "no_points: no point used; the network sees no measurement and its metric scale is unsupported"
                    .to_string(),
            );
        }
        let (input_width, input_height) = network_input_size(width, height, p.input_size);
        if input_width * input_height > MAX_NETWORK_PIXELS {
            return Err(format!(
                "network input {input_width}x{input_height} for a {width}x{height} image exceeds \
                 {MAX_NETWORK_PIXELS} pixels (extreme aspect ratio?); lower --input-size"
            ));
        }
        let focal = focal_length(p.focal_reference, intrinsics.fx, width, input_width);
        let image_tensor = preprocess(&image.rgb, width, height, input_width, input_height);
        let config = self.model.config();
        let (input, patches) = match config.kind {
            ModelKind::Dc => {
                let encoder = SparseEncoder {
                    canonical_focal: p.canonical_focal,
                    d_min: p.d_min,
                };
                let channel =
                    encoder.encode(&used, focal, width, height, input_width, input_height);
                (network_input(&image_tensor, &channel), channel.patches)
            }
            ModelKind::Relative => (image_tensor, 0),
        };
        let channels = input.len() / (input_width * input_height);
        let tensor = Tensor::new(vec![1, channels, input_height, input_width], input)
            .map_err(|e| format!("network input: {e}"))?;
        let preprocess_ms = ms_since(start);

        let start = Instant::now();
        let output = match phases {
            Some(phases) => self.model.forward_timed(&tensor, phases),
            None => self.model.forward(&tensor),
        }
        .map_err(|e| format!("network: {e}"))?;
        let network_ms = ms_since(start);

        let start = Instant::now();
        let upsampled = ops::upsample_bilinear_align_corners(
            output.data(),
            input_height,
            input_width,
            height,
            width,
        );
        let map = match config.kind {
            ModelKind::Dc => {
                to_metric_depth(&upsampled, focal, p.canonical_focal, p.d_min, p.d_max)
            }
            ModelKind::Relative => upsampled,
        };
        let postprocess_ms = ms_since(start);

        Ok(Prediction {
            width,
            height,
            input_width,
            input_height,
            focal,
            intrinsics,
            map,
            points_read: points.rows.len(),
            points: used,
            drops,
            patches,
            warnings,
            phases: Phases {
                preprocess: preprocess_ms,
                network: network_ms,
                postprocess: postprocess_ms,
            },
        })
    }
}

/// Milliseconds since `start`.
pub fn ms_since(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}
