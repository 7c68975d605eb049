//! Points CSV parsing (spec/pipeline.md 1.3): every case of fixtures/preprocess/csv_cases.json
//! and the exact error texts.

mod common;

use dcomplete_io::points::{parse_points_csv, read_points_csv, PointsFormat};
use dcomplete_io::{CsvColumn, Error};
use serde_json::Value;

/// A JSON number or one of the strings nan, inf, -inf.
fn value(v: &Value) -> f64 {
    match v {
        Value::String(s) => s.parse().unwrap(),
        other => other.as_f64().unwrap(),
    }
}

#[test]
fn every_fixture_case() {
    let text = std::fs::read_to_string(common::preprocess("csv_cases.json")).unwrap();
    let cases: Value = serde_json::from_str(&text).unwrap();
    let cases = cases["cases"].as_array().unwrap();
    assert!(cases.len() >= 26);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let csv = case["csv"].as_str().unwrap();
        let got = parse_points_csv(csv.as_bytes(), "p.csv");
        match &case["expected"] {
            Value::String(s) if s == "error" => {
                let e = got.expect_err(name);
                assert!(matches!(e, Error::Points { .. }), "{name}: {e:?}");
                assert!(e.to_string().starts_with("p.csv line "), "{name}: {e}");
            }
            expected => {
                let got = got.unwrap_or_else(|e| panic!("{name}: {e}"));
                let format = match expected["format"].as_str().unwrap() {
                    "uvd" => PointsFormat::Uvd,
                    _ => PointsFormat::Xyz,
                };
                assert_eq!(got.format, format, "{name}");
                let want: Vec<[f64; 3]> = expected["points"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| {
                        let p = p.as_array().unwrap();
                        [value(&p[0]), value(&p[1]), value(&p[2])]
                    })
                    .collect();
                assert_eq!(got.rows.len(), want.len(), "{name}: row count");
                for (g, w) in got.rows.iter().zip(&want) {
                    for (a, b) in g.iter().zip(w) {
                        // Bit-equal, NaN included: parsing is to the nearest f64.
                        assert!(
                            a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                            "{name}: {g:?} vs {w:?}"
                        );
                    }
                }
            }
        }
    }
}

fn error_text(csv: &str) -> String {
    parse_points_csv(csv.as_bytes(), "sparse/000123.csv")
        .unwrap_err()
        .to_string()
}

#[test]
fn exact_error_texts() {
    assert_eq!(
        error_text("u,v,depth\n# c\n\n1,2,3\n4,5,6\n\n7,8,abc\n"),
        r#"sparse/000123.csv line 7, column 3 ("depth"): "abc" is not a number"#
    );
    assert_eq!(
        error_text("1,2,abc\n"),
        r#"sparse/000123.csv line 1, column 3 ("depth"): "abc" is not a number"#
    );
    assert_eq!(
        error_text("u,v,depth\n1,,3\n"),
        r#"sparse/000123.csv line 2, column 2 ("v"): "" is not a number"#
    );
    assert_eq!(
        error_text("depth,v,u\n1,2\n"),
        r#"sparse/000123.csv line 2, column 3 ("u"): missing, the row has only 2 cell(s)"#
    );
    assert_eq!(
        error_text("u,v,depth\n1,2,\"3,5\"\n"),
        r#"sparse/000123.csv line 2, column 3 ("depth"): ""3" is not a number"#
    );
    assert_eq!(
        error_text("u,v,z\n1,2,3\n"),
        r#"sparse/000123.csv line 1: the header names neither u, v, depth nor x, y, z (found "u", "v", "z")"#
    );
    assert_eq!(
        error_text("# radar\nx,y,z,X\n"),
        r#"sparse/000123.csv line 2, column 4 ("x"): the header names "x" twice (also column 1)"#
    );
}

#[test]
fn invalid_utf8_names_its_line() {
    let e = parse_points_csv(b"u,v,depth\n1,2,3\n\xff,2,3\n", "p.csv").unwrap_err();
    assert_eq!(e.to_string(), "p.csv line 3: invalid UTF-8");
    assert!(matches!(
        e,
        Error::Points {
            line: 3,
            column: None,
            ..
        }
    ));
}

#[test]
fn error_carries_line_and_column() {
    match parse_points_csv(b"x,y,z\n1,2,3\n1,2,1e\n", "p.csv") {
        Err(Error::Points { line, column, .. }) => {
            assert_eq!(line, 3);
            assert_eq!(
                column,
                Some(CsvColumn {
                    number: 3,
                    name: "z"
                })
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn number_grammar() {
    let numbers = [
        "1",
        "-1",
        "+1",
        "1.",
        ".5",
        "-.5",
        "1e3",
        "1E-3",
        "2.5e+2",
        "inf",
        "-Infinity",
        "NaN",
        "+nan",
        "INF",
        "007",
    ];
    for n in numbers {
        let csv = format!("u,v,depth\n1,2,{n}\n");
        let p = parse_points_csv(csv.as_bytes(), "p.csv").unwrap_or_else(|e| panic!("{n}: {e}"));
        let want: f64 = n.parse().unwrap();
        assert!(
            p.rows[0][2].to_bits() == want.to_bits() || want.is_nan(),
            "{n}"
        );
    }
    let not_numbers = [
        "", "abc", "0x10", "1_000", ".", "e5", "1e", "- 1", "1..2", "nan1", "infinit", "１",
    ];
    for n in not_numbers {
        let csv = format!("u,v,depth\n1,2,{n}\n");
        assert!(
            parse_points_csv(csv.as_bytes(), "p.csv").is_err(),
            "{n:?} parsed as a number"
        );
    }
}

#[test]
fn syntax_rules() {
    // Whitespace and quotes around cells, CRLF, comments after whitespace, quoted numbers.
    let p = parse_points_csv(
        b"\xEF\xBB\xBF  \"X\" , y,\" Z \"\r\n  # comment\r\n\t\r\n \" 1.5 \" ,2, 3 \r\n",
        "p.csv",
    )
    .unwrap();
    assert_eq!(p.format, PointsFormat::Xyz);
    assert_eq!(p.rows, vec![[1.5, 2.0, 3.0]]);
    // No header: columns 1-3 are u, v, depth, extra columns never parsed.
    let p = parse_points_csv(b"1,2,3,not a number,\n", "p.csv").unwrap();
    assert_eq!(
        (p.format, p.rows.clone()),
        (PointsFormat::Uvd, vec![[1.0, 2.0, 3.0]])
    );
    // A BOM with nothing else, whitespace-only and comment-only files are valid and empty.
    for empty in [&b"\xEF\xBB\xBF"[..], b"   \n\n", b"# a\n  # b"] {
        let p = parse_points_csv(empty, "p.csv").unwrap();
        assert!(p.rows.is_empty());
        assert_eq!(p.format, PointsFormat::Uvd);
    }
    // Duplicate names of the unused set are errors too; other columns may repeat.
    assert!(parse_points_csv(b"u,v,depth,z,Z\n", "p.csv").is_err());
    let p = parse_points_csv(b"id,u,id,v,depth\na,1,b,2,3\n", "p.csv").unwrap();
    assert_eq!(p.rows, vec![[1.0, 2.0, 3.0]]);
    // A header needs a non-number first cell: "1" starts a data file even if later cells are names.
    assert!(parse_points_csv(b"1,v,depth\n", "p.csv").is_err());
}

#[test]
fn reads_from_disk_and_missing_file_is_io_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("000001.csv");
    std::fs::write(&path, "u,v,depth\n10,20,3.5\n").unwrap();
    let p = read_points_csv(&path).unwrap();
    assert_eq!(p.rows, vec![[10.0, 20.0, 3.5]]);
    let missing = dir.path().join("000002.csv");
    let e = read_points_csv(&missing).unwrap_err();
    assert!(matches!(e, Error::Io { .. }));
    assert!(e.to_string().starts_with(&missing.display().to_string()));
}
