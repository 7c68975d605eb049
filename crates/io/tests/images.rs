//! Image decoding (spec/pipeline.md 1.1) against the OpenCV-decoded `input_rgb` tensors of
//! fixtures/preprocess, plus the bad-input cases.

mod common;

use common::{compare, preprocess, safetensor};
use dcomplete_io::image::{decode_image, read_image};
use dcomplete_io::Error;

/// (PNG, safetensors with `input_rgb`): every case of preprocess_cases.json that stores
/// `input_rgb` (all PNG kinds of 1.1); the JPEG case's tensor is that of its decoded PNG.
const PNG_CASES: [(&str, &str); 14] = [
    ("rgb_23x17", "rgb_23x17"),
    ("rgb_17x23", "rgb_17x23"),
    ("rgb_9x4", "rgb_9x4"),
    ("rgb_7x1", "rgb_7x1"),
    ("rgb_1x1", "rgb_1x1"),
    ("gray_48x36", "gray_48x36"),
    ("graya_30x20", "graya_30x20"),
    ("gray1_24x16", "gray1_24x16"),
    ("gray16_30x40", "gray16_30x40"),
    ("rgba_40x30", "rgba_40x30"),
    ("rgb16_40x30", "rgb16_40x30"),
    ("palette_30x20", "palette_30x20"),
    ("exif6_40x30", "exif6_40x30"),
    ("jpeg_64x48_decoded", "jpeg_64x48"),
];

/// CHW [3, H, W] -> HWC interleaved.
fn chw_to_hwc(shape: &[usize], chw: &[f64]) -> Vec<f64> {
    let (h, w) = (shape[1], shape[2]);
    let mut out = vec![0.0; 3 * h * w];
    for c in 0..3 {
        for i in 0..h * w {
            out[3 * i + c] = chw[c * h * w + i];
        }
    }
    out
}

#[test]
fn png_kinds_match_input_rgb_exactly() {
    for (case, tensors) in PNG_CASES {
        let image = read_image(&preprocess(&format!("{case}.png"))).unwrap();
        let (shape, chw) = safetensor(&preprocess(&format!("{tensors}.safetensors")), "input_rgb");
        assert_eq!(
            (image.height, image.width),
            (shape[1], shape[2]),
            "{case}: size"
        );
        compare(case, &image.rgb, &chw_to_hwc(&shape, &chw), 0.0);
        // 8-bit colour: the [0, 1] values times 255, or 16-bit values reduced by round(v / 257).
        let sixteen = case.contains("16");
        for (i, (&c8, &c)) in image.rgb8.iter().zip(&image.rgb).enumerate() {
            let want = if sixteen {
                (c * 65535.0 / 257.0).round()
            } else {
                (c * 255.0).round()
            };
            assert_eq!(f64::from(c8), want, "{case}: rgb8[{i}]");
        }
        let orientation = if case == "exif6_40x30" { Some(6) } else { None };
        assert_eq!(image.exif_orientation, orientation, "{case}: orientation");
    }
}

#[test]
fn jpeg_within_three_levels_of_libjpeg_turbo() {
    let jpeg = read_image(&preprocess("jpeg_64x48.jpg")).unwrap();
    let reference = read_image(&preprocess("jpeg_64x48_decoded.png")).unwrap();
    assert_eq!((jpeg.width, jpeg.height), (64, 48));
    let got: Vec<f64> = jpeg.rgb8.iter().map(|&v| f64::from(v)).collect();
    let want: Vec<f64> = reference.rgb8.iter().map(|&v| f64::from(v)).collect();
    let (max, mean) = compare("jpeg levels", &got, &want, 3.0);
    assert!(mean < 1.0, "mean level difference {mean} (max {max})");
    assert_eq!(jpeg.exif_orientation, None);
}

#[test]
fn format_comes_from_content_not_extension() {
    let bytes = std::fs::read(preprocess("rgb_9x4.png")).unwrap();
    let named_jpg = decode_image(&bytes, "looks_like.jpg").unwrap();
    assert_eq!((named_jpg.width, named_jpg.height), (9, 4));
}

/// A PNG chunk with its CRC.
fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
    let mut out = (data.len() as u32).to_be_bytes().to_vec();
    let body: Vec<u8> = kind.iter().chain(data).copied().collect();
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
    out
}

/// A PNG signature and IHDR claiming `width` x `height` 8-bit RGB, then a tiny IDAT and IEND.
fn png_claiming(width: u32, height: u32) -> Vec<u8> {
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    // zlib stream of a few zero bytes: far too little data for the claimed size.
    png.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x63, 0x00, 0x00, 0x00, 0x01, 0x00, 0x01],
    ));
    png.extend(chunk(b"IEND", &[]));
    png
}

fn image_error(bytes: &[u8]) -> String {
    match decode_image(bytes, "frame.png") {
        Err(e @ Error::Image { .. }) => e.to_string(),
        other => panic!("expected an image error, got {other:?}"),
    }
}

#[test]
fn decompression_bomb_fails_fast() {
    let start = std::time::Instant::now();
    let message = image_error(&png_claiming(100_000, 100_000));
    assert!(
        start.elapsed().as_millis() < 500,
        "took {:?}",
        start.elapsed()
    );
    assert!(message.starts_with("frame.png: "), "{message}");
    assert!(message.contains("100000x100000"), "{message}");
}

#[test]
fn truncated_png_is_an_error() {
    let bytes = std::fs::read(preprocess("rgb_200x150.png")).unwrap();
    for keep in [bytes.len() / 2, bytes.len() - 20, 40, 8] {
        let message = image_error(&bytes[..keep]);
        assert!(message.starts_with("frame.png: "), "{keep}: {message}");
    }
}

#[test]
fn truncated_jpeg_is_an_error() {
    let bytes = std::fs::read(preprocess("jpeg_64x48.jpg")).unwrap();
    for keep in [bytes.len() / 2, bytes.len() - 2, 200, 3] {
        let message = image_error(&bytes[..keep]);
        assert!(message.starts_with("frame.png: "), "{keep}: {message}");
    }
    // Trailing bytes after the end-of-image marker are accepted.
    let mut padded = bytes.clone();
    padded.extend_from_slice(b"trailer");
    assert_eq!(decode_image(&padded, "x.jpg").unwrap().width, 64);
}

/// A file of crates/io/tests/data (made by tools/make_io_jpegs.py).
fn data(name: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data")).join(name)
}

#[test]
fn progressive_and_exif_thumbnail_jpegs() {
    let progressive = read_image(&data("progressive_40x30.jpg")).unwrap();
    assert_eq!(
        (
            progressive.width,
            progressive.height,
            progressive.exif_orientation
        ),
        (40, 30, None)
    );
    let rotated = read_image(&data("exif3_thumb_40x30.jpg")).unwrap();
    assert_eq!(
        (rotated.width, rotated.height),
        (40, 30),
        "orientation is not applied"
    );
    assert_eq!(rotated.exif_orientation, Some(3));
    // Same gradient, quality 90 both: the two encodings decode within a few levels.
    let diff = progressive
        .rgb8
        .iter()
        .zip(&rotated.rgb8)
        .map(|(a, b)| a.abs_diff(*b))
        .max();
    assert!(diff <= Some(12), "{diff:?}");
    // Truncations inside the main image fail although the thumbnail has its own end marker.
    for name in ["progressive_40x30.jpg", "exif3_thumb_40x30.jpg"] {
        let bytes = std::fs::read(data(name)).unwrap();
        for keep in [bytes.len() - 3, bytes.len() * 3 / 4] {
            let message = image_error(&bytes[..keep]);
            assert!(
                message.contains("truncated JPEG"),
                "{name} {keep}: {message}"
            );
        }
    }
}

#[test]
fn zero_size_and_non_images_are_errors() {
    let zero = image_error(&png_claiming(0, 10));
    assert!(zero.starts_with("frame.png: "), "{zero}");
    for junk in [&b""[..], b"u,v,depth\n1,2,3\n", b"\x89PNG\r\n"] {
        let message = image_error(junk);
        assert!(message.starts_with("frame.png: "), "{message}");
    }
}

#[test]
fn missing_file_names_the_path() {
    let path = preprocess("no_such_image.png");
    let message = read_image(&path).unwrap_err().to_string();
    assert!(
        message.starts_with(&format!("{}: ", path.display())),
        "{message}"
    );
}
