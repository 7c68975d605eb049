//! Points CSV files (spec/pipeline.md 1.3): `u,v,depth` pixels or `x,y,z` camera points.

use std::path::Path;

use crate::error::CsvColumn;
use crate::Error;

/// Which columns a points file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointsFormat {
    /// Pixel (u, v) of the image as read and z-depth in metres.
    Uvd,
    /// A point (x, y, z) in metres in the camera optical frame.
    Xyz,
}

impl PointsFormat {
    /// `uvd` or `xyz`, as frames.jsonl names it.
    pub fn as_str(self) -> &'static str {
        match self {
            PointsFormat::Uvd => "uvd",
            PointsFormat::Xyz => "xyz",
        }
    }

    /// The three column names, in value order.
    fn names(self) -> [&'static str; 3] {
        match self {
            PointsFormat::Uvd => ["u", "v", "depth"],
            PointsFormat::Xyz => ["x", "y", "z"],
        }
    }
}

/// A parsed points file: one row per data line, in file order, before any drop rule.
#[derive(Debug, Clone, PartialEq)]
pub struct PointsFile {
    /// The format the header (or its absence) selected.
    pub format: PointsFormat,
    /// (u, v, depth) or (x, y, z) per data row; any f64, NaN and infinities included.
    pub rows: Vec<[f64; 3]>,
}

/// Reads and parses the points CSV at `path`.
pub fn read_points_csv(path: &Path) -> Result<PointsFile, Error> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::io(&name, e))?;
    parse_points_csv(&bytes, &name)
}

/// Parses a points CSV; `name` is used in error messages.
pub fn parse_points_csv(bytes: &[u8], name: &str) -> Result<PointsFile, Error> {
    let error = |line: usize, column: Option<CsvColumn>, reason: String| Error::Points {
        file: name.to_string(),
        line,
        column,
        reason,
    };
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let valid = &bytes[..e.valid_up_to()];
        let line = 1 + valid.iter().filter(|&&b| b == b'\n').count();
        error(line, None, "invalid UTF-8".into())
    })?;

    let mut lines = text
        .split('\n')
        .enumerate()
        .map(|(i, line)| (i + 1, line.strip_suffix('\r').unwrap_or(line)))
        .filter(|(_, line)| {
            let content = line.trim_start_matches(|c: char| c.is_ascii_whitespace());
            !content.is_empty() && !content.starts_with('#')
        })
        .peekable();

    // Columns (0-based) of the three values, in value order.
    let mut format = PointsFormat::Uvd;
    let mut columns = [0, 1, 2];
    if let Some(&(number, line)) = lines.peek() {
        let cells = split_cells(line);
        if cells.first().is_some_and(|first| !is_number(first)) {
            (format, columns) =
                header(&cells).map_err(|(col, reason)| error(number, col, reason))?;
            lines.next();
        }
    }

    let names = format.names();
    let mut order: Vec<(usize, usize)> = columns.iter().copied().enumerate().collect();
    order.sort_by_key(|&(_, col)| col);
    let mut rows = Vec::new();
    for (number, line) in lines {
        let cells = split_cells(line);
        let mut row = [0.0; 3];
        for &(value, col) in &order {
            let column = Some(CsvColumn {
                number: col + 1,
                name: names[value],
            });
            let Some(cell) = cells.get(col) else {
                let reason = format!("missing, the row has only {} cell(s)", cells.len());
                return Err(error(number, column, reason));
            };
            row[value] = cell
                .parse()
                .map_err(|_| error(number, column, format!("\"{cell}\" is not a number")))?;
        }
        rows.push(row);
    }
    Ok(PointsFile { format, rows })
}

/// Splits a line into cells: separated by `,`, trimmed of ASCII whitespace, one pair of
/// surrounding double quotes removed (then trimmed again). Never empty.
fn split_cells(line: &str) -> Vec<&str> {
    fn trim(s: &str) -> &str {
        s.trim_matches(|c: char| c.is_ascii_whitespace())
    }
    line.split(',')
        .map(|cell| {
            let cell = trim(cell);
            match cell.strip_prefix('"').and_then(|c| c.strip_suffix('"')) {
                Some(inner) => trim(inner),
                None => cell,
            }
        })
        .collect()
}

/// True iff `cell` is a number in the grammar of Rust's `f64::from_str`, which is the
/// grammar spec/pipeline.md 1.3 defines.
fn is_number(cell: &str) -> bool {
    cell.parse::<f64>().is_ok()
}

/// The format and value columns a header selects, or the column and reason of its error.
type HeaderError = (Option<CsvColumn>, String);

fn header(cells: &[&str]) -> Result<(PointsFormat, [usize; 3]), HeaderError> {
    const NAMES: [&str; 6] = ["u", "v", "depth", "x", "y", "z"];
    let mut found: [Option<usize>; 6] = [None; 6];
    for (col, cell) in cells.iter().enumerate() {
        let Some(which) = NAMES.iter().position(|n| n.eq_ignore_ascii_case(cell)) else {
            continue;
        };
        if let Some(first) = found[which] {
            let column = CsvColumn {
                number: col + 1,
                name: NAMES[which],
            };
            let reason = format!(
                "the header names \"{}\" twice (also column {})",
                NAMES[which],
                first + 1
            );
            return Err((Some(column), reason));
        }
        found[which] = Some(col);
    }
    match found {
        [Some(u), Some(v), Some(d), ..] => Ok((PointsFormat::Uvd, [u, v, d])),
        [.., Some(x), Some(y), Some(z)] => Ok((PointsFormat::Xyz, [x, y, z])),
        _ => Err((
            None,
            format!(
                "the header names neither u, v, depth nor x, y, z (found {})",
                cells
                    .iter()
                    .map(|c| format!("\"{c}\""))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )),
    }
}
