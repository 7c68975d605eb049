//! Library-level end to end: GT and predictions written as files by dcomplete-io, read
//! back with `read_depth`, scored (with a resize and a missing file), reported; and the
//! scoring throughput at 640x480.

use dcomplete_eval::baselines::{median_map, nearest_map};
use dcomplete_eval::metrics::{score_frame, score_missing};
use dcomplete_eval::report::{FrameStatus, Report};
use dcomplete_io::depth::{encode_npy, encode_png16, read_depth};

fn ramp(w: usize, h: usize, scale: f32) -> Vec<f32> {
    (0..w * h)
        .map(|i| scale * (1.0 + (i % w) as f32 / w as f32 + (i / w) as f32 / h as f32))
        .collect()
}

#[test]
fn files_to_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (w, h) = (64, 48);
    let stems = ["000", "001", "002"];
    for (k, stem) in stems.iter().enumerate() {
        let gt = ramp(w, h, 2.0 + k as f32);
        std::fs::write(
            dir.path().join(format!("gt_{stem}.npy")),
            encode_npy(w, h, &gt),
        )
        .expect("gt");
        if k < 2 {
            // A half-size 16-bit PNG prediction (mm): resized to the GT size when scored.
            let pred = ramp(w / 2, h / 2, 2.0 + k as f32);
            let (png, _) = encode_png16(w / 2, h / 2, &pred).expect("png");
            std::fs::write(dir.path().join(format!("pred_{stem}.png")), png).expect("pred");
        }
    }
    let mut report = Report::new(["theirs", "median"]);
    let ds = report.add_dataset("files", "files");
    let (theirs, median) = (
        report.method("theirs").expect("t"),
        report.method("median").expect("m"),
    );
    for stem in stems {
        let gt = read_depth(&dir.path().join(format!("gt_{stem}.npy")), None).expect("gt reads");
        match read_depth(&dir.path().join(format!("pred_{stem}.png")), None) {
            Ok(p) => {
                let s = score_frame(&p.data, p.width, p.height, &gt.data, gt.width, gt.height)
                    .expect("shapes")
                    .expect("valid");
                assert_eq!(s.n_valid, w * h);
                assert!(
                    s.metrics.mae < 0.1,
                    "{stem}: a half-size ramp resizes close to the GT: {}",
                    s.metrics.mae
                );
                report.add_frame(ds, theirs, stem, FrameStatus::Ok, s);
            }
            Err(_) => report.add_frame(
                ds,
                theirs,
                stem,
                FrameStatus::Missing,
                score_missing(&gt.data).expect("valid"),
            ),
        }
        let m = median_map(&[(1.0, 1.0, 3.0)], gt.width, gt.height).expect("point");
        let s = score_frame(&m, gt.width, gt.height, &gt.data, gt.width, gt.height)
            .expect("shapes")
            .expect("valid");
        report.add_frame(ds, median, stem, FrameStatus::Ok, s);
    }
    let out = dir.path().join("report");
    report.write(&out, false).expect("report written");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("json"))
            .expect("parses");
    assert_eq!(json["datasets"][0]["frames"], 3);
    assert_eq!(
        json["datasets"][0]["methods"][0]["missing"],
        serde_json::json!(["002"])
    );
    assert_eq!(json["datasets"][0]["methods"][0]["nonfinite"], w * h);
    let csv = std::fs::read_to_string(out.join("frames.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 1 + 2 * 3);
    assert!(csv.contains("files,theirs,002,missing,3072,3072,"), "{csv}");
}

#[test]
fn scoring_throughput_at_640x480() {
    let (w, h) = (640, 480);
    let gt = ramp(w, h, 3.0);
    let points = [
        (10.0, 20.0, 3.5),
        (600.0, 400.0, 5.0),
        (320.0, 240.0, 4.0),
        (50.0, 450.0, 6.0),
        (630.0, 5.0, 3.1),
    ];
    let pred_small = ramp(w / 2, h / 2, 3.0);
    let frames = 20;
    let start = std::time::Instant::now();
    let mut mae = 0.0;
    for _ in 0..frames {
        let nearest = nearest_map(&points, w, h).expect("points");
        mae += score_frame(&nearest, w, h, &gt, w, h)
            .expect("shapes")
            .expect("valid")
            .metrics
            .mae;
        mae += score_frame(&pred_small, w / 2, h / 2, &gt, w, h)
            .expect("shapes")
            .expect("valid")
            .metrics
            .mae;
    }
    let per_frame = start.elapsed().as_secs_f64() / frames as f64;
    eprintln!(
        "640x480: nearest map + score + resized score: {:.2} ms/frame ({:.0} frames/s, 1 thread)",
        per_frame * 1e3,
        1.0 / per_frame
    );
    assert!(mae.is_finite() && mae > 0.0);
    assert!(per_frame < 0.5, "scoring must not dominate evaluation");
}
