//! `sparsify` grey conversion and Shi-Tomasi corners against OpenCV 5.1
//! (fixtures/eval/corners.json, made by tools/make_eval_fixtures.py).

use std::path::PathBuf;

use dcomplete_eval::sparsify::{corner_min_eigenvalues, good_features_to_track, read_grey};

fn fixtures() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/eval"))
}

fn corners_json() -> serde_json::Value {
    let text = std::fs::read_to_string(fixtures().join("corners.json"))
        .expect("fixtures/eval/corners.json");
    serde_json::from_str(&text).expect("corners.json parses")
}

/// Parses the binary PGM written by the generator: "P5\n<w> <h>\n255\n" + samples.
fn read_pgm(path: &std::path::Path) -> (usize, usize, Vec<u8>) {
    let bytes = std::fs::read(path).expect("pgm");
    let mut fields = Vec::new();
    let mut start = 0;
    while fields.len() < 4 {
        let end = start
            + bytes[start..]
                .iter()
                .position(|b| b.is_ascii_whitespace())
                .expect("pgm header");
        fields.push(String::from_utf8(bytes[start..end].to_vec()).expect("ascii"));
        start = end + 1;
    }
    assert_eq!(fields[0], "P5");
    let w: usize = fields[1].parse().expect("width");
    let h: usize = fields[2].parse().expect("height");
    assert_eq!(
        bytes.len() - start,
        w * h,
        "{}: sample count",
        path.display()
    );
    (w, h, bytes[start..].to_vec())
}

#[test]
fn grey_matches_opencv_imread_cvtcolor() {
    let doc = corners_json();
    let images = doc["images"].as_array().expect("images");
    assert!(images.len() >= 5);
    for entry in images {
        let image = entry["image"].as_str().expect("image");
        let grey = read_grey(&fixtures().join("images").join(image)).expect("decodes");
        let (w, h, expected) = read_pgm(
            &fixtures()
                .join("images")
                .join(entry["grey"].as_str().expect("grey")),
        );
        assert_eq!((grey.width, grey.height), (w, h), "{image}: size");
        let diffs: Vec<usize> = (0..expected.len())
            .filter(|&i| grey.data[i] != expected[i])
            .collect();
        if let Some(&first) = diffs.first() {
            panic!(
                "{image}: {} grey pixels differ from OpenCV; first at (u {}, v {}): {} vs {}",
                diffs.len(),
                first % w,
                first / w,
                grey.data[first],
                expected[first]
            );
        }
        // Decoder and detector together: the CLI defaults' corners of the decoded image.
        let run = &entry["runs"][0];
        assert_eq!(run["max_corners"], 100);
        let got = good_features_to_track(&grey.data, w, h, 100, 0.01, 10.0);
        let want: Vec<(u32, u32)> = run["corners"]
            .as_array()
            .expect("corners")
            .iter()
            .map(|c| {
                (
                    c[0].as_u64().expect("u") as u32,
                    c[1].as_u64().expect("v") as u32,
                )
            })
            .collect();
        assert_eq!(got, want, "{image}: corners of the decoded grey image");
    }
}

#[test]
fn corners_match_opencv_good_features_to_track() {
    let doc = corners_json();
    let mut runs_checked = 0;
    let mut corners_checked = 0;
    for entry in doc["images"].as_array().expect("images") {
        let image = entry["image"].as_str().expect("image");
        // The OpenCV grey image, so that this test isolates the corner detector.
        let (w, h, grey) = read_pgm(
            &fixtures()
                .join("images")
                .join(entry["grey"].as_str().expect("grey")),
        );
        for run in entry["runs"].as_array().expect("runs") {
            let max_corners = run["max_corners"].as_u64().expect("max_corners") as usize;
            let quality = run["quality"].as_f64().expect("quality");
            let min_distance = run["min_distance"].as_f64().expect("min_distance");
            let expected: Vec<(u32, u32)> = run["corners"]
                .as_array()
                .expect("corners")
                .iter()
                .map(|c| {
                    (
                        c[0].as_u64().expect("u") as u32,
                        c[1].as_u64().expect("v") as u32,
                    )
                })
                .collect();
            let got = good_features_to_track(&grey, w, h, max_corners, quality, min_distance);
            let first_diff = got.iter().zip(&expected).position(|(a, b)| a != b);
            assert!(
                got == expected,
                "{image} ({max_corners}, {quality}, {min_distance}): {} corners vs OpenCV's {}; first difference at index {:?}: {:?} vs {:?}",
                got.len(),
                expected.len(),
                first_diff,
                first_diff.map(|i| got[i]),
                first_diff.map(|i| expected[i])
            );
            runs_checked += 1;
            corners_checked += expected.len();
        }
    }
    assert!(
        runs_checked >= 30 && corners_checked > 1000,
        "{runs_checked} runs, {corners_checked} corners"
    );
}

#[test]
fn min_eigenvalues_match_opencv_bit_for_bit() {
    let doc = corners_json();
    let mut maps = 0;
    for entry in doc["images"].as_array().expect("images") {
        let Some(eig_file) = entry["eig"].as_str() else {
            continue;
        };
        let (w, h, grey) = read_pgm(
            &fixtures()
                .join("images")
                .join(entry["grey"].as_str().expect("grey")),
        );
        let bytes = std::fs::read(fixtures().join("images").join(eig_file)).expect("eig map");
        let want: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let got = corner_min_eigenvalues(&grey, w, h).expect("shape");
        assert_eq!(got.len(), want.len(), "{eig_file}: size");
        let differing: Vec<usize> = (0..got.len())
            .filter(|&i| got[i].to_bits() != want[i].to_bits())
            .collect();
        let max_abs = got
            .iter()
            .zip(&want)
            .map(|(g, w)| (g - w).abs())
            .fold(0f32, f32::max);
        if let Some(&i) = differing.first() {
            panic!(
                "{eig_file}: {} of {} values differ (max abs {max_abs:e}); first at (u {}, v {}): {:e} vs OpenCV {:e}",
                differing.len(),
                got.len(),
                i % w,
                i / w,
                got[i],
                want[i]
            );
        }
        maps += 1;
    }
    assert_eq!(maps, 3);
    assert_eq!(
        corner_min_eigenvalues(&[7], 1, 1).expect("1x1"),
        vec![0.0],
        "flat 1x1 image"
    );
    assert!(corner_min_eigenvalues(&[0; 3], 2, 2).is_err());
}
