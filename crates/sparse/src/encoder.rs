//! The sparse-depth channel (pipeline.md 3): canonical focal scaling, inversion, d_min
//! scaling, and the mean of the encoded values over each 14x14 patch.

use std::str::FromStr;

use crate::size::PATCH_SIZE;

/// One used point after the drop rules (pipeline.md 1.5): pixel `(u, v)` in the image as
/// read (column, row, pixel centres at integers) and its z-depth in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SparsePoint {
    /// Column in image pixels.
    pub u: f64,
    /// Row in image pixels.
    pub v: f64,
    /// Depth along the optical axis in metres.
    pub depth: f64,
}

/// Which focal length the canonical scaling uses (pipeline.md 3, step 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FocalReference {
    /// `fx'` at the image's own resolution (the default).
    Image,
    /// `fx' * W_in / W`: the camera as the network sees it after the resize.
    Network,
}

/// A focal reference name other than `image` or `network`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown focal reference \"{0}\" (expected \"image\" or \"network\")")]
pub struct UnknownFocalReference(pub String);

impl FromStr for FocalReference {
    type Err = UnknownFocalReference;

    /// Parses the spelling of `--focal-reference` and of the checkpoint metadata.
    fn from_str(name: &str) -> Result<Self, Self::Err> {
        match name {
            "image" => Ok(Self::Image),
            "network" => Ok(Self::Network),
            other => Err(UnknownFocalReference(other.to_owned())),
        }
    }
}

/// The focal length f of pipeline.md 3 step 1, from the resolution-scaled `fx` (fx' of 1.2)
/// of an image `width` pixels wide whose network input is `w_in` wide. The same f converts
/// the output back (pipeline.md 4).
pub fn focal_length(reference: FocalReference, fx: f64, width: usize, w_in: usize) -> f64 {
    match reference {
        FocalReference::Image => fx,
        FocalReference::Network => fx * w_in as f64 / width as f64,
    }
}

/// The model parameters the encoding depends on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SparseEncoder {
    /// Canonical focal length f_c in pixels (900 by default).
    pub canonical_focal: f64,
    /// Minimum depth d_min in metres (0.5 by default); the encoded value of d_c = d_min is 1.
    pub d_min: f64,
}

/// Channel 4 of the network input.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseChannel {
    /// `[H_in, W_in]` row major: the patch value on every pixel of a patch holding points,
    /// +0.0 elsewhere.
    pub data: Vec<f32>,
    /// How many patches hold at least one point.
    pub patches: usize,
}

impl SparseEncoder {
    /// The encoded value d_s = d_min * f / (f_c * d) of a point at `depth` metres (f64).
    fn encode_depth(&self, depth: f64, focal: f64) -> f64 {
        self.d_min * focal / (self.canonical_focal * depth)
    }

    /// Builds the sparse channel for the used `points` (in file order) of a `width` x
    /// `height` image whose network input is `w_in` x `h_in`, with the f of
    /// [`focal_length`]. Each patch holding n points gets the mean of their d_s, summed in
    /// f64 in file order and rounded to f32.
    ///
    /// The points are expected inside the image (1.5 drops the others); any other point is
    /// clamped to the nearest border patch, a NaN coordinate to patch 0.
    ///
    /// # Panics
    /// If `width` or `height` is 0, or `w_in` or `h_in` is not a positive multiple of 14.
    pub fn encode(
        &self,
        points: &[SparsePoint],
        focal: f64,
        width: usize,
        height: usize,
        w_in: usize,
        h_in: usize,
    ) -> SparseChannel {
        assert!(
            width > 0 && height > 0,
            "encode needs a positive image size, got {width}x{height}"
        );
        assert!(
            w_in > 0
                && h_in > 0
                && w_in.is_multiple_of(PATCH_SIZE)
                && h_in.is_multiple_of(PATCH_SIZE),
            "network input {w_in}x{h_in} is not a positive multiple of {PATCH_SIZE}"
        );
        let (grid_w, grid_h) = (w_in / PATCH_SIZE, h_in / PATCH_SIZE);
        let mut sums = vec![0.0_f64; grid_w * grid_h];
        let mut counts = vec![0_usize; grid_w * grid_h];
        for point in points {
            let col = patch_index(point.u, width, w_in);
            let row = patch_index(point.v, height, h_in);
            sums[row * grid_w + col] += self.encode_depth(point.depth, focal);
            counts[row * grid_w + col] += 1;
        }
        let mut data = vec![0.0_f32; w_in * h_in];
        let mut patches = 0;
        for (cell, (&sum, &count)) in sums.iter().zip(&counts).enumerate() {
            if count == 0 {
                continue;
            }
            patches += 1;
            let value = (sum / count as f64) as f32;
            let (row, col) = (cell / grid_w, cell % grid_w);
            for y in row * PATCH_SIZE..(row + 1) * PATCH_SIZE {
                let start = y * w_in + col * PATCH_SIZE;
                data[start..start + PATCH_SIZE].fill(value);
            }
        }
        SparseChannel { data, patches }
    }
}

/// The patch column (or row) of image coordinate `coord` along an axis of `image_len`
/// pixels mapped to `input_len` network pixels: floor((coord + 0.5) * input_len /
/// image_len / 14), evaluated left to right, clamped to the grid.
fn patch_index(coord: f64, image_len: usize, input_len: usize) -> usize {
    let last = (input_len / PATCH_SIZE - 1) as f64;
    let patch = ((coord + 0.5) * input_len as f64 / image_len as f64 / PATCH_SIZE as f64).floor();
    // A NaN survives the clamp and the cast turns it into 0.
    patch.clamp(0.0, last) as usize
}

#[cfg(test)]
mod tests {
    use serde_json::Value;

    use super::*;
    use crate::network_input_size;
    use crate::test_support::{fixture_json, json_f64, json_str, json_usize, Diff};

    const PAPER: SparseEncoder = SparseEncoder {
        canonical_focal: 900.0,
        d_min: 0.5,
    };

    fn point(u: f64, v: f64, depth: f64) -> SparsePoint {
        SparsePoint { u, v, depth }
    }

    /// The non-zero patches of a channel as (row, col, value), checking that each is uniform.
    fn nonzero_patches(channel: &SparseChannel, w_in: usize) -> Vec<(usize, usize, f32)> {
        let h_in = channel.data.len() / w_in;
        let mut found = Vec::new();
        for row in 0..h_in / PATCH_SIZE {
            for col in 0..w_in / PATCH_SIZE {
                let value = channel.data[row * PATCH_SIZE * w_in + col * PATCH_SIZE];
                for y in row * PATCH_SIZE..(row + 1) * PATCH_SIZE {
                    for x in col * PATCH_SIZE..(col + 1) * PATCH_SIZE {
                        assert_eq!(
                            channel.data[y * w_in + x].to_bits(),
                            value.to_bits(),
                            "patch ({row}, {col}) at ({x}, {y})"
                        );
                    }
                }
                if value.to_bits() != 0 {
                    found.push((row, col, value));
                }
            }
        }
        assert_eq!(found.len(), channel.patches, "reported patch count");
        found
    }

    /// Independent reference: every network pixel looks up its patch and averages the d_s of
    /// the points whose patch, in the form ((u + 0.5) * G_w) / W, is that one.
    fn naive_channel(
        points: &[SparsePoint],
        focal: f64,
        width: usize,
        height: usize,
        w_in: usize,
        h_in: usize,
    ) -> Vec<f32> {
        let (gw, gh) = (w_in / PATCH_SIZE, h_in / PATCH_SIZE);
        let patch_of = |p: &SparsePoint| {
            let col = ((p.u + 0.5) * gw as f64 / width as f64)
                .floor()
                .clamp(0.0, (gw - 1) as f64) as usize;
            let row = ((p.v + 0.5) * gh as f64 / height as f64)
                .floor()
                .clamp(0.0, (gh - 1) as f64) as usize;
            (row, col)
        };
        let mut data = Vec::with_capacity(w_in * h_in);
        for y in 0..h_in {
            for x in 0..w_in {
                let here = (y / PATCH_SIZE, x / PATCH_SIZE);
                let inside: Vec<f64> = points
                    .iter()
                    .filter(|p| patch_of(p) == here)
                    .map(|p| 0.5 * focal / (900.0 * p.depth))
                    .collect();
                let mean = if inside.is_empty() {
                    0.0
                } else {
                    inside.iter().sum::<f64>() / inside.len() as f64
                };
                data.push(mean as f32);
            }
        }
        data
    }

    /// Worked example 1 of pipeline.md 3.
    #[test]
    fn example_1_one_point() {
        let (w_in, h_in) = network_input_size(640, 480, 518);
        let focal = focal_length(FocalReference::Image, 600.0, 640, w_in);
        let channel = PAPER.encode(&[point(320.0, 240.0, 5.0)], focal, 640, 480, w_in, h_in);
        assert_eq!(nonzero_patches(&channel, w_in), [(18, 24, 0.066_666_67)]);
        for y in 0..h_in {
            for x in 0..w_in {
                let inside = (252..=265).contains(&y) && (336..=349).contains(&x);
                let want = if inside { 0.066_666_67 } else { 0.0 };
                assert_eq!(channel.data[y * w_in + x], want, "({x}, {y})");
            }
        }
    }

    /// Example 2: the network focal reference.
    #[test]
    fn example_2_network_focal() {
        let (w_in, h_in) = network_input_size(640, 480, 518);
        let focal = focal_length(FocalReference::Network, 600.0, 640, w_in);
        assert_eq!(focal, 643.125);
        let channel = PAPER.encode(&[point(320.0, 240.0, 5.0)], focal, 640, 480, w_in, h_in);
        let patches = nonzero_patches(&channel, w_in);
        assert_eq!(patches.len(), 1);
        assert_eq!((patches[0].0, patches[0].1), (18, 24));
        assert!(
            (f64::from(patches[0].2) - 0.071_458_3).abs() < 1e-7,
            "{patches:?}"
        );
    }

    /// Example 3: the mean of d_s, not the encoding of the mean depth.
    #[test]
    fn example_3_several_points_in_one_patch() {
        let points = [
            point(92.0, 40.0, 2.0),
            point(95.5, 45.25, 4.0),
            point(101.0, 51.0, 8.0),
        ];
        let channel = PAPER.encode(&points, 600.0, 640, 480, 686, 518);
        let patches = nonzero_patches(&channel, 686);
        assert_eq!(patches.len(), 1);
        assert_eq!((patches[0].0, patches[0].1), (3, 7));
        // (1/6 + 1/12 + 1/24) / 3 = 7/72.
        assert_eq!(patches[0].2, (7.0_f64 / 72.0) as f32);
        assert!((f64::from(patches[0].2) - 0.097_222_2).abs() < 1e-7);
        let mean_depth = PAPER.encode(&[point(95.0, 45.0, 14.0 / 3.0)], 600.0, 640, 480, 686, 518);
        assert!((f64::from(nonzero_patches(&mean_depth, 686)[0].2) - 0.0714).abs() < 1e-4);
    }

    /// Example 4: points exactly on patch boundaries.
    #[test]
    fn example_4_patch_borders() {
        assert_eq!(patch_index(13.4999, 518, 518), 0);
        assert_eq!(patch_index(13.5, 518, 518), 1);
        assert_eq!(patch_index(-0.5, 518, 518), 0);
        assert_eq!(patch_index(517.4999, 518, 518), 36);
        assert_eq!(patch_index(27.49, 1036, 518), 0);
        assert_eq!(patch_index(27.5, 1036, 518), 1);
        let points = [
            point(13.4999, 13.5, 3.0),
            point(-0.5, -0.5, 3.0),
            point(517.4999, 517.4999, 3.0),
        ];
        let channel = PAPER.encode(&points, 450.0, 518, 518, 518, 518);
        let where_: Vec<_> = nonzero_patches(&channel, 518)
            .iter()
            .map(|p| (p.0, p.1))
            .collect();
        assert_eq!(where_, [(0, 0), (1, 0), (36, 36)]);
    }

    /// Example 5: the image borders (the drop of points outside is the reader's, 1.5).
    #[test]
    fn example_5_image_borders() {
        let points = [point(-0.5, -0.5, 1.0), point(639.4999, 479.4999, 2.0)];
        let channel = PAPER.encode(&points, 600.0, 640, 480, 686, 518);
        let where_: Vec<_> = nonzero_patches(&channel, 686)
            .iter()
            .map(|p| (p.0, p.1))
            .collect();
        assert_eq!(where_, [(0, 0), (36, 48)]);
        // The clamp only guards rounding: a point past the border lands in the border patch.
        assert_eq!(patch_index(639.5, 640, 686), 48);
        assert_eq!(patch_index(-3.0, 640, 686), 0);
        assert_eq!(patch_index(f64::NAN, 640, 686), 0);
    }

    /// Example 6: a 16:9 image.
    #[test]
    fn example_6_hd() {
        let (w_in, h_in) = network_input_size(1920, 1080, 518);
        assert_eq!((w_in / PATCH_SIZE, h_in / PATCH_SIZE), (66, 37));
        let channel = PAPER.encode(&[point(959.5, 539.5, 12.0)], 1400.0, 1920, 1080, w_in, h_in);
        let patches = nonzero_patches(&channel, w_in);
        assert_eq!((patches[0].0, patches[0].1), (18, 33));
        assert!(
            (f64::from(patches[0].2) - 0.064_814_8).abs() < 1e-7,
            "{patches:?}"
        );
    }

    /// Example 7: intrinsics calibrated at 1280x960 used at 640x480 (scaled by the reader:
    /// fx' = 600), x,y,z = (1, 0.5, 6) projected to (419.5, 289.5).
    #[test]
    fn example_7_resized_intrinsics() {
        let fx = 1200.0 * (640.0 / 1280.0);
        let focal = focal_length(FocalReference::Image, fx, 640, 686);
        let channel = PAPER.encode(&[point(419.5, 289.5, 6.0)], focal, 640, 480, 686, 518);
        let patches = nonzero_patches(&channel, 686);
        assert_eq!((patches[0].0, patches[0].1), (22, 32));
        assert!(
            (f64::from(patches[0].2) - 0.055_555_6).abs() < 1e-7,
            "{patches:?}"
        );
    }

    #[test]
    fn no_points_gives_positive_zeros() {
        let channel = PAPER.encode(&[], 600.0, 640, 480, 686, 518);
        assert_eq!(channel.patches, 0);
        assert_eq!(channel.data.len(), 686 * 518);
        assert!(channel.data.iter().all(|v| v.to_bits() == 0));
    }

    #[test]
    fn matches_naive_reference_on_odd_sizes() {
        // Deterministic pseudo-random points inside odd-sized images, several per patch.
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for (width, height, s) in [
            (23, 17, 42),
            (17, 23, 70),
            (200, 150, 56),
            (7, 1, 14),
            (1, 1, 28),
            (77, 74, 98),
        ] {
            let (w_in, h_in) = network_input_size(width, height, s);
            let points: Vec<SparsePoint> = (0..40)
                .map(|_| {
                    point(
                        next() * width as f64 - 0.5,
                        next() * height as f64 - 0.5,
                        0.5 + next() * 79.5,
                    )
                })
                .collect();
            let focal = 0.9 * width as f64;
            let channel = PAPER.encode(&points, focal, width, height, w_in, h_in);
            let want = naive_channel(&points, focal, width, height, w_in, h_in);
            let to_f64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<_>>();
            Diff::new(&to_f64(&channel.data), &to_f64(&want), 0.0, false)
                .check(&format!("naive {width}x{height}"));
            nonzero_patches(&channel, w_in);
        }
    }

    #[test]
    fn focal_reference_names() {
        assert_eq!("image".parse(), Ok(FocalReference::Image));
        assert_eq!("network".parse(), Ok(FocalReference::Network));
        let err = "Image".parse::<FocalReference>().unwrap_err();
        assert_eq!(
            err.to_string(),
            "unknown focal reference \"Image\" (expected \"image\" or \"network\")"
        );
    }

    /// Every case of sparse_cases.json from its used points (projected by the reader).
    #[test]
    fn fixture_cases() {
        let cases = fixture_json("sparse_cases.json");
        let cases = cases["cases"].as_array().expect("sparse_cases.json: cases");
        assert_eq!(cases.len(), 21, "number of sparse cases");
        let (mut max_ds, mut max_value, mut used_total) = (0.0_f64, 0.0_f64, 0);
        for case in cases {
            let name = json_str(case, "name");
            let expected = &case["expected"];
            let [width, height, s] =
                ["image_width", "image_height", "input_size"].map(|k| json_usize(case, k));
            let (w_in, h_in) = network_input_size(width, height, s);
            assert_eq!(
                (w_in, h_in),
                (
                    json_usize(expected, "input_width"),
                    json_usize(expected, "input_height")
                ),
                "{name}"
            );
            assert_eq!(
                (w_in / PATCH_SIZE, h_in / PATCH_SIZE),
                (
                    json_usize(expected, "grid_width"),
                    json_usize(expected, "grid_height")
                ),
                "{name}"
            );
            let reference: FocalReference = json_str(case, "focal_reference")
                .parse()
                .expect("focal reference");
            let fx = json_f64(&expected["scaled_intrinsics"], "fx");
            let focal = focal_length(reference, fx, width, w_in);
            assert_eq!(focal, json_f64(expected, "focal"), "{name}: focal");
            let encoder = SparseEncoder {
                canonical_focal: json_f64(case, "canonical_focal"),
                d_min: json_f64(case, "d_min"),
            };

            let used: Vec<&Value> = expected["points"]
                .as_array()
                .expect("points")
                .iter()
                .filter(|p| json_str(p, "status") == "used")
                .collect();
            assert_eq!(
                used.len(),
                json_usize(expected, "points_used"),
                "{name}: used points"
            );
            used_total += used.len();
            let points: Vec<SparsePoint> = used
                .iter()
                .map(|p| point(json_f64(p, "u"), json_f64(p, "v"), json_f64(p, "depth")))
                .collect();
            for (p, record) in points.iter().zip(&used) {
                let line = json_usize(record, "line");
                assert_eq!(
                    patch_index(p.u, width, w_in),
                    json_usize(record, "patch_col"),
                    "{name} line {line}: col"
                );
                assert_eq!(
                    patch_index(p.v, height, h_in),
                    json_usize(record, "patch_row"),
                    "{name} line {line}: row"
                );
                let d_s = encoder.encode_depth(p.depth, focal);
                let want = json_f64(record, "d_s");
                max_ds = max_ds.max((d_s - want).abs());
                assert_eq!(d_s, want, "{name} line {line}: d_s");
            }

            let channel = encoder.encode(&points, focal, width, height, w_in, h_in);
            assert_eq!(
                channel.patches,
                json_usize(expected, "nonzero_patches"),
                "{name}: patches"
            );
            let mut want = vec![0.0_f32; w_in * h_in];
            for patch in expected["patches"].as_array().expect("patches") {
                let value = json_f64(patch, "value") as f32;
                assert_eq!(
                    json_f64(patch, "value_f64") as f32,
                    value,
                    "{name}: value vs value_f64"
                );
                let (row, col) = (
                    json_usize(patch, "patch_row"),
                    json_usize(patch, "patch_col"),
                );
                for y in row * PATCH_SIZE..(row + 1) * PATCH_SIZE {
                    want[y * w_in + col * PATCH_SIZE..][..PATCH_SIZE].fill(value);
                }
            }
            let nonzero = channel.data.iter().filter(|v| **v != 0.0).count();
            assert_eq!(
                nonzero,
                json_usize(expected, "nonzero_pixels"),
                "{name}: non-zero pixels"
            );
            let to_f64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<_>>();
            let diff = Diff::new(&to_f64(&channel.data), &to_f64(&want), 0.0, false);
            diff.check(&format!("{name} channel"));
            max_value = max_value.max(diff.max);
            assert!(
                channel
                    .data
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{name}: bit patterns"
            );
        }
        println!("sparse fixtures: {used_total} used points, max |d_s| error {max_ds:e}, max channel error {max_value:e}");
    }
}
