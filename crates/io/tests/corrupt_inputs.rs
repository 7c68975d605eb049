//! Bad input is normal input: every reader gets truncated and byte-flipped copies of valid
//! files and must return Ok or Err, never panic.

mod common;

use common::{io_fixture, preprocess};
use dcomplete_io::depth::read_depth;
use dcomplete_io::image::decode_image;
use dcomplete_io::intrinsics::parse_intrinsics;
use dcomplete_io::points::parse_points_csv;

/// About 60 strict prefixes of `bytes`, from empty to all but the last byte.
fn truncations(bytes: &[u8]) -> Vec<Vec<u8>> {
    (0..bytes.len())
        .step_by((bytes.len() / 60).max(1))
        .chain([bytes.len() - 1])
        .map(|n| bytes[..n].to_vec())
        .collect()
}

/// Deterministic corruptions of `bytes`: its truncations, then random byte flips.
fn corruptions(bytes: &[u8], flips: usize) -> Vec<Vec<u8>> {
    let mut out = truncations(bytes);
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for _ in 0..flips {
        let mut copy = bytes.to_vec();
        for _ in 0..1 + next() % 4 {
            let at = (next() % bytes.len() as u64) as usize;
            copy[at] = next() as u8;
        }
        out.push(copy);
    }
    out
}

#[test]
fn images_never_panic() {
    for name in [
        "rgb_23x17.png",
        "palette_30x20.png",
        "gray16_30x40.png",
        "exif6_40x30.png",
        "jpeg_64x48.jpg",
    ] {
        let bytes = std::fs::read(preprocess(name)).unwrap();
        let cases = corruptions(&bytes, 300);
        let errors = cases
            .iter()
            .filter(|c| decode_image(c, name).is_err())
            .count();
        eprintln!(
            "{name}: {errors} of {} corrupted copies rejected",
            cases.len()
        );
    }
}

#[test]
fn depth_readers_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    for name in [
        "ref_y_f32_zip.exr",
        "ref_z_f16_piz.exr",
        "ref_depth_f32_zip_tiled.exr",
        "ref_rgb_f32_zips.exr",
        "ref_7x5_f32.npy",
        "ref_7x5_f64_fortran.npy",
        "ref_7x5_mm.png",
    ] {
        let bytes = std::fs::read(io_fixture(name)).unwrap();
        let path = dir.path().join(name);
        let mut errors = 0;
        let cases = corruptions(&bytes, 300);
        for case in &cases {
            std::fs::write(&path, case).unwrap();
            errors += usize::from(read_depth(&path, None).is_err());
        }
        eprintln!(
            "{name}: {errors} of {} corrupted copies rejected",
            cases.len()
        );
    }
}

#[test]
fn text_readers_never_panic() {
    let csv = b"# radar\nX,\"y\",z,label\n0.1,-0.2,4,rock\n1e3,.5,-inf,\"a\"\n";
    for case in corruptions(csv, 500) {
        let _ = parse_points_csv(&case, "p.csv");
    }
    let json = br#"{"fx": 600.0, "fy": 600.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480, "distortion": {"model": "plumb_bob", "coeffs": [-0.28, 0.09, 0.0012, -0.0008, -0.012]}}"#;
    for case in corruptions(json, 500) {
        if let Ok(text) = std::str::from_utf8(&case) {
            let _ = parse_intrinsics(text, "K.json");
        }
    }
}
