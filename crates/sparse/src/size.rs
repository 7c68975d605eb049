//! Network input size (pipeline.md 2.2): DAV2's `Resize` with `keep_aspect_ratio`,
//! `ensure_multiple_of = 14` and `resize_method = "lower_bound"`.

/// Side of one ViT patch in network-input pixels; every network-input side is a multiple of it.
pub const PATCH_SIZE: usize = 14;

/// `(W_in, H_in)` for an image of `width` x `height` pixels and input size `input_size` (S).
///
/// The side that needs the larger scale is fitted to S; each side is then snapped to a
/// multiple of 14 by rounding half to even, or by rounding up when that would fall below S.
/// Both results are multiples of [`PATCH_SIZE`] and at least S (rounded up to a multiple of 14).
///
/// # Panics
/// If `width`, `height` or `input_size` is 0 (the image reader and the parameter checks
/// reject those before this point).
pub fn network_input_size(width: usize, height: usize, input_size: usize) -> (usize, usize) {
    assert!(
        width > 0 && height > 0 && input_size > 0,
        "network_input_size needs positive sizes, got {width}x{height}, S = {input_size}"
    );
    let s = input_size as f64;
    let (w, h) = (width as f64, height as f64);
    let sw = s / w;
    let sh = s / h;
    let scale = if sw > sh { sw } else { sh };
    (snap(scale * w, input_size), snap(scale * h, input_size))
}

/// Multiple of 14 nearest to `x` (ties to even), or the next one up when that is below `min`.
fn snap(x: f64, min: usize) -> usize {
    let patch = PATCH_SIZE as f64;
    // Both values are positive and far below 2^53, so the casts are exact.
    let nearest = (x / patch).round_ties_even() as usize * PATCH_SIZE;
    if nearest < min {
        (x / patch).ceil() as usize * PATCH_SIZE
    } else {
        nearest
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{fixture_json, json_usize};

    #[test]
    fn spec_table_2_2() {
        // (W, H, S, W_in, H_in) from the table of pipeline.md 2.2.
        let table = [
            (640, 480, 518, 686, 518),
            (480, 640, 518, 518, 686),
            (1920, 1080, 518, 924, 518),
            (1280, 720, 518, 924, 518),
            (1280, 1024, 518, 644, 518),
            (17, 23, 518, 518, 700),
            (23, 17, 518, 700, 518),
            (77, 74, 518, 532, 518),
            (518, 518, 518, 518, 518),
            (1, 1, 518, 518, 518),
            (640, 480, 505, 672, 518),
        ];
        for (w, h, s, w_in, h_in) in table {
            assert_eq!(
                network_input_size(w, h, s),
                (w_in, h_in),
                "{w}x{h}, S = {s}"
            );
        }
    }

    #[test]
    fn sizes_fixture() {
        let sizes = fixture_json("sizes.json");
        let cases = sizes["cases"].as_array().expect("sizes.json: cases");
        assert!(cases.len() >= 30, "sizes.json has {} cases", cases.len());
        for case in cases {
            let [w, h, s, w_in, h_in] = [
                "width",
                "height",
                "input_size",
                "input_width",
                "input_height",
            ]
            .map(|key| json_usize(case, key));
            assert_eq!(
                network_input_size(w, h, s),
                (w_in, h_in),
                "{w}x{h}, S = {s}"
            );
        }
    }

    #[test]
    fn tie_rounds_to_even() {
        // 77 x 74: 7 * 77 = 539, 539 / 14 = 38.5 -> 38 (half away from zero would give 39).
        assert_eq!(snap(539.0, 518), 532);
        // 4.5 patches -> 4, but 5.5 -> 6.
        assert_eq!(snap(63.0, 14), 56);
        assert_eq!(snap(77.0, 14), 84);
    }

    #[test]
    fn ceil_branch_only_below_s() {
        // 36.07 patches round to 504 < 505, so ceil gives 518.
        assert_eq!(snap(505.0, 505), 518);
        assert_eq!(snap(505.0, 504), 504);
    }
}
