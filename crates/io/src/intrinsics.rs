//! `intrinsics.json` (spec/pipeline.md 1.2).

use std::path::Path;

use serde_json::{Map, Value};

use crate::camera::{Distortion, Intrinsics};
use crate::Error;

/// Reads and checks the intrinsics file at `path`.
pub fn read_intrinsics(path: &Path) -> Result<Intrinsics, Error> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::io(&name, e))?;
    parse(&bytes).map_err(|reason| Error::Intrinsics { file: name, reason })
}

/// Parses and checks an intrinsics JSON text; `name` is used in error messages.
pub fn parse_intrinsics(text: &str, name: &str) -> Result<Intrinsics, Error> {
    parse(text.as_bytes()).map_err(|reason| Error::Intrinsics {
        file: name.to_string(),
        reason,
    })
}

fn parse(bytes: &[u8]) -> Result<Intrinsics, String> {
    let value: Value = serde_json::from_slice(bytes).map_err(|e| format!("not valid JSON: {e}"))?;
    let Value::Object(obj) = value else {
        return Err(format!("expected a JSON object, found {}", kind(&value)));
    };
    let focal = |key: &str| {
        let f = number(&obj, key)?;
        if f.is_finite() && f > 0.0 {
            Ok(f)
        } else {
            Err(format!("\"{key}\" must be finite and > 0, found {f}"))
        }
    };
    let centre = |key: &str| {
        let c = number(&obj, key)?;
        if c.is_finite() {
            Ok(c)
        } else {
            Err(format!("\"{key}\" must be finite, found {c}"))
        }
    };
    Ok(Intrinsics {
        fx: focal("fx")?,
        fy: focal("fy")?,
        cx: centre("cx")?,
        cy: centre("cy")?,
        skew: 0.0,
        width: size(&obj, "width")?,
        height: size(&obj, "height")?,
        distortion: distortion(obj.get("distortion"))?,
    })
}

/// The JSON type name of `v`, for messages.
fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// The number under a required `key`.
fn number(obj: &Map<String, Value>, key: &str) -> Result<f64, String> {
    match obj.get(key) {
        None => Err(format!("missing key \"{key}\"")),
        Some(Value::Number(n)) => n
            .as_f64()
            .ok_or_else(|| format!("\"{key}\" is not representable as a number")),
        Some(other) => Err(format!("\"{key}\" must be a number, found {}", kind(other))),
    }
}

/// A resolution: an integer >= 1 (a number with a zero fraction is accepted).
fn size(obj: &Map<String, Value>, key: &str) -> Result<u32, String> {
    let n = number(obj, key)?;
    if n >= 1.0 && n.fract() == 0.0 && n <= f64::from(u32::MAX) {
        Ok(n as u32)
    } else {
        Err(format!("\"{key}\" must be a positive integer, found {n}"))
    }
}

/// The optional `distortion` object; absent, `null` or all-zero coefficients = none.
fn distortion(value: Option<&Value>) -> Result<Distortion, String> {
    let obj = match value {
        None | Some(Value::Null) => return Ok(Distortion::None),
        Some(Value::Object(obj)) => obj,
        Some(other) => {
            return Err(format!(
                "\"distortion\" must be an object or null, found {}",
                kind(other)
            ))
        }
    };
    let model = match obj.get("model") {
        None => return Err("missing key \"distortion.model\"".into()),
        Some(Value::String(s)) => s.as_str(),
        Some(other) => {
            return Err(format!(
                "\"distortion.model\" must be a string, found {}",
                kind(other)
            ))
        }
    };
    let coeffs = coefficients(obj.get("coeffs"))?;
    let count_error = |expected: &str| {
        format!(
            "distortion model \"{model}\" needs {expected} coefficients, found {}",
            coeffs.len()
        )
    };
    let model = match model {
        "none" if coeffs.is_empty() => Distortion::None,
        "none" => return Err(count_error("0")),
        "plumb_bob" => match coeffs.len() {
            4 => Distortion::PlumbBob([coeffs[0], coeffs[1], coeffs[2], coeffs[3], 0.0]),
            5 => Distortion::PlumbBob(fixed(&coeffs)),
            _ => return Err(count_error("5 (or 4)")),
        },
        "rational_polynomial" if coeffs.len() == 8 => {
            Distortion::RationalPolynomial(fixed(&coeffs))
        }
        "rational_polynomial" => return Err(count_error("8")),
        "equidistant" if coeffs.len() == 4 => Distortion::Equidistant(fixed(&coeffs)),
        "equidistant" => return Err(count_error("4")),
        other => {
            return Err(format!(
                "unknown distortion model \"{other}\" (expected none, plumb_bob, \
                 rational_polynomial or equidistant)"
            ))
        }
    };
    Ok(model.normalised())
}

/// `coeffs`: absent = empty; otherwise an array of finite numbers.
fn coefficients(value: Option<&Value>) -> Result<Vec<f64>, String> {
    let items = match value {
        None => return Ok(Vec::new()),
        Some(Value::Array(items)) => items,
        Some(other) => {
            return Err(format!(
                "\"distortion.coeffs\" must be an array, found {}",
                kind(other)
            ))
        }
    };
    items
        .iter()
        .enumerate()
        .map(|(i, item)| match item.as_f64() {
            Some(c) if c.is_finite() => Ok(c),
            Some(c) => Err(format!(
                "distortion coefficient {} is not finite ({c})",
                i + 1
            )),
            None => Err(format!(
                "distortion coefficient {} must be a number, found {}",
                i + 1,
                kind(item)
            )),
        })
        .collect()
}

/// The first N coefficients as an array (the caller checked the count).
fn fixed<const N: usize>(coeffs: &[f64]) -> [f64; N] {
    let mut out = [0.0; N];
    out.copy_from_slice(&coeffs[..N]);
    out
}
