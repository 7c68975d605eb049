//! Average rank (6.7) and the report files (6.8).

use dcomplete_eval::metrics::{score_frame, score_missing, FrameScore};
use dcomplete_eval::rank::{average_ranks, ranks};
use dcomplete_eval::report::{FrameStatus, Report};

#[test]
fn tied_values_share_the_mean_of_their_places() {
    assert_eq!(ranks(&[3.0, 1.0, 2.0]), vec![3.0, 1.0, 2.0]);
    assert_eq!(ranks(&[1.0, 2.0, 2.0, 3.0]), vec![1.0, 2.5, 2.5, 4.0]);
    assert_eq!(ranks(&[5.0, 5.0, 5.0]), vec![2.0, 2.0, 2.0]);
    assert_eq!(ranks(&[]), Vec::<f64>::new());
}

#[test]
fn the_papers_average_rank_check() {
    // "Ours" (method 0) first in eight columns and second in two: 1.20.
    let columns: Vec<Vec<f64>> = (0..10)
        .map(|c| {
            if c == 4 || c == 5 {
                vec![0.2, 0.1, 0.3]
            } else {
                vec![0.1, 0.2, 0.3]
            }
        })
        .collect();
    let avg = average_ranks(&columns, 3);
    assert!((avg[0].expect("ranked") - 1.2).abs() < 1e-12, "{avg:?}");
    assert!((avg[1].expect("ranked") - 1.8).abs() < 1e-12);
    assert_eq!(average_ranks(&[], 2), vec![None, None]);
}

/// A one-pixel frame whose MAE is `err` (GT 10, prediction 10 + err).
fn frame(err: f32) -> FrameScore {
    score_frame(&[10.0 + err], 1, 1, &[10.0], 1, 1)
        .expect("shapes")
        .expect("valid")
}

fn sample_report() -> Report {
    let mut report = Report::new(["dc", "median", "theirs"]);
    let hall = report.add_dataset("Hall, \"A\"", "hall");
    let field = report.add_dataset("field", "field");
    let (dc, median, theirs) = (
        report.method("dc").expect("dc"),
        report.method("median").expect("m"),
        report.method("theirs").expect("t"),
    );
    for (stem, e) in [("b", 0.5), ("a", 0.25)] {
        report.add_frame(hall, dc, stem, FrameStatus::Ok, frame(e));
        report.add_frame(hall, median, stem, FrameStatus::Ok, frame(e * 4.0));
    }
    report.add_frame(hall, theirs, "b", FrameStatus::Ok, frame(0.5));
    report.add_frame(
        hall,
        theirs,
        "a",
        FrameStatus::Missing,
        score_missing(&[10.0]).expect("valid"),
    );
    report.exclude_frame(hall, "c");
    report.add_frame(field, dc, "x", FrameStatus::Ok, frame(1.0));
    report.add_frame(
        field,
        median,
        "x",
        FrameStatus::Failed,
        score_missing(&[10.0]).expect("valid"),
    );
    report.add_frame(field, theirs, "x", FrameStatus::Ok, frame(1.0));
    report
}

#[test]
fn ranking_is_sorted_with_ties_in_declaration_order() {
    let r = sample_report().ranking();
    // hall MAE/RMSE: dc 0.375, median 1.5, theirs (0.5 + 10) / 2 -> ranks 1, 2, 3 twice;
    // field: dc 1 = theirs 1 -> 1.5 each, median 10 -> 3.
    let got: Vec<(&str, f64)> = r
        .iter()
        .map(|r| (r.method.as_str(), r.avg_rank.expect("ranked")))
        .collect();
    assert_eq!(got, vec![("dc", 1.25), ("theirs", 2.25), ("median", 2.5)]);
    // Equal average ranks keep the order the methods were given.
    let mut tied = Report::new(["second", "first"]);
    let d = tied.add_dataset("d", "d");
    for name in ["second", "first"] {
        let m = tied.method(name).expect("declared");
        tied.add_frame(d, m, "s", FrameStatus::Ok, frame(1.0));
    }
    let order: Vec<String> = tied.ranking().into_iter().map(|r| r.method).collect();
    assert_eq!(order, vec!["second", "first"]);
}

#[test]
fn frames_csv_is_exactly_as_specified() {
    let csv = sample_report().to_frames_csv();
    let want = "dataset,method,stem,status,n_valid,nonfinite,mae,rmse,absrel,delta1\n\
\"Hall, \"\"A\"\"\",dc,a,ok,1,0,0.25,0.25,0.025,1\n\
\"Hall, \"\"A\"\"\",dc,b,ok,1,0,0.5,0.5,0.05,1\n\
\"Hall, \"\"A\"\"\",dc,c,excluded,,,,,,\n\
\"Hall, \"\"A\"\"\",median,a,ok,1,0,1,1,0.1,1\n\
\"Hall, \"\"A\"\"\",median,b,ok,1,0,2,2,0.2,1\n\
\"Hall, \"\"A\"\"\",median,c,excluded,,,,,,\n\
\"Hall, \"\"A\"\"\",theirs,a,missing,1,1,10,10,1,0\n\
\"Hall, \"\"A\"\"\",theirs,b,ok,1,0,0.5,0.5,0.05,1\n\
\"Hall, \"\"A\"\"\",theirs,c,excluded,,,,,,\n\
field,dc,x,ok,1,0,1,1,0.1,1\n\
field,median,x,failed,1,1,10,10,1,0\n\
field,theirs,x,ok,1,0,1,1,0.1,1\n";
    assert_eq!(csv, want);
}

#[test]
fn report_json_has_the_issue_shape() {
    let json = sample_report().to_json();
    let hall = &json["datasets"][0];
    assert_eq!(hall["name"], "Hall, \"A\"");
    assert_eq!(hall["frames"], 2);
    assert_eq!(hall["excluded"], serde_json::json!(["c"]));
    let theirs = &hall["methods"][2];
    assert_eq!(theirs["name"], "theirs");
    assert_eq!(theirs["mae"], 5.25);
    assert_eq!(theirs["pooled"]["mae"], 5.25);
    assert_eq!(theirs["pooled"]["delta1"], 0.5);
    assert_eq!(theirs["nonfinite"], 1);
    assert_eq!(theirs["missing"], serde_json::json!(["a"]));
    for key in ["mae", "rmse", "absrel", "delta1", "pooled"] {
        assert!(!hall["methods"][0][key].is_null(), "{key}");
    }
    let ranking: Vec<(String, f64)> = json["ranking"]
        .as_array()
        .expect("ranking")
        .iter()
        .map(|r| {
            (
                r["method"].as_str().expect("method").to_string(),
                r["avg_rank"].as_f64().expect("avg_rank"),
            )
        })
        .collect();
    assert_eq!(
        ranking,
        vec![
            ("dc".into(), 1.25),
            ("theirs".into(), 2.25),
            ("median".into(), 2.5)
        ]
    );
}

#[test]
fn markdown_table_has_the_papers_layout() {
    let md = sample_report().to_markdown();
    eprintln!("{md}");
    let table: Vec<&str> = md.lines().filter(|l| l.starts_with('|')).take(5).collect();
    assert_eq!(
        table[0],
        "| Method | Hall, \"A\" MAE | Hall, \"A\" RMSE | field MAE | field RMSE | Avg. rank |"
    );
    assert_eq!(table[2], "| dc | 0.375 | 0.375 | 1.000 | 1.000 | 1.25 |");
    assert!(
        table[3].starts_with("| theirs |") && table[4].starts_with("| median |"),
        "{md}"
    );
}

#[test]
fn write_creates_all_files_and_decodable_plots() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut report = sample_report();
    report.set_latency(report.method("dc").expect("dc"), 0.12);
    report.write(dir.path(), true).expect("written");
    for name in [
        "report.md",
        "report.json",
        "frames.csv",
        "hall.png",
        "field.png",
    ] {
        assert!(dir.path().join(name).is_file(), "{name}");
    }
    let png = image::open(dir.path().join("hall.png")).expect("png decodes");
    assert_eq!(
        (png.width(), png.height()),
        (960, 320),
        "series panel + latency scatter"
    );
    let rgb = png.to_rgb8();
    assert!(
        rgb.pixels().any(|p| p.0 == [31, 119, 180]),
        "the first method's colour is drawn"
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .expect("dir")
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "no temporaries left");
}
