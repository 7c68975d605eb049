//! Hand-drawn PNG plots for `eval --plot`: per-frame MAE over the sequence (one polyline
//! per method) and, when latencies are known, a latency-vs-MAE scatter beside it. Axes
//! start at 0 and carry 5 ticks; colours follow the method order (see [`COLOURS`]); there is
//! no text, the report tables give the numbers.

use image::{ImageEncoder, Rgb, RgbImage};

/// Method colours, in report order (cycled).
const COLOURS: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
];
const PANEL_W: u32 = 480;
const HEIGHT: u32 = 320;
const MARGIN: u32 = 30;

/// A plotting area: pixel rectangle and data ranges (both from 0).
struct Panel {
    x0: u32,
    x_max: f64,
    y_max: f64,
}

impl Panel {
    fn new(x0: u32, x_max: f64, y_max: f64) -> Self {
        let positive = |v: f64| if v.is_finite() && v > 0.0 { v } else { 1.0 };
        Self {
            x0,
            x_max: positive(x_max),
            y_max: positive(y_max * 1.05),
        }
    }

    /// Pixel of a data point (clamped into the area).
    fn pixel(&self, x: f64, y: f64) -> (i64, i64) {
        let w = f64::from(PANEL_W - 2 * MARGIN);
        let h = f64::from(HEIGHT - 2 * MARGIN);
        let fx = (x / self.x_max).clamp(0.0, 1.0);
        let fy = (y / self.y_max).clamp(0.0, 1.0);
        (
            (f64::from(self.x0 + MARGIN) + fx * w).round() as i64,
            (f64::from(HEIGHT - MARGIN) - fy * h).round() as i64,
        )
    }

    fn axes(&self, img: &mut RgbImage) {
        let black = [0, 0, 0];
        let (left, bottom) = self.pixel(0.0, 0.0);
        let (right, top) = self.pixel(self.x_max, self.y_max);
        line(img, (left, bottom), (right, bottom), black);
        line(img, (left, bottom), (left, top), black);
        for k in 1..=5 {
            let (tx, _) = self.pixel(self.x_max * f64::from(k) / 5.0, 0.0);
            let (_, ty) = self.pixel(0.0, self.y_max * f64::from(k) / 5.0);
            line(img, (tx, bottom), (tx, bottom + 4), black);
            line(img, (left - 4, ty), (left, ty), black);
        }
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, colour: [u8; 3]) {
    if let (Ok(x), Ok(y)) = (u32::try_from(x), u32::try_from(y)) {
        if x < img.width() && y < img.height() {
            img.put_pixel(x, y, Rgb(colour));
        }
    }
}

/// Bresenham line.
fn line(img: &mut RgbImage, (mut x, mut y): (i64, i64), (x1, y1): (i64, i64), colour: [u8; 3]) {
    let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
    let (sx, sy) = (if x < x1 { 1 } else { -1 }, if y < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        put(img, x, y, colour);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

fn colour(method: usize) -> [u8; 3] {
    COLOURS[method % COLOURS.len()]
}

/// Renders the plot: `series[m]` the per-frame MAE of method m in frame order,
/// `scatter` (method, latency in s, dataset MAE) for the methods with a known latency.
pub(crate) fn render(
    series: &[Vec<f64>],
    scatter: &[(usize, f64, f64)],
) -> Result<Vec<u8>, String> {
    let width = if scatter.is_empty() {
        PANEL_W
    } else {
        2 * PANEL_W
    };
    let mut img = RgbImage::from_pixel(width, HEIGHT, Rgb([255, 255, 255]));
    let frames = series.iter().map(Vec::len).max().unwrap_or(0);
    let finite_max =
        |v: &mut dyn Iterator<Item = f64>| v.filter(|v| v.is_finite()).fold(0.0, f64::max);
    let y_max = finite_max(&mut series.iter().flatten().copied());
    let panel = Panel::new(0, frames.saturating_sub(1).max(1) as f64, y_max);
    panel.axes(&mut img);
    for (m, values) in series.iter().enumerate() {
        let points: Vec<_> = values
            .iter()
            .enumerate()
            .map(|(i, &v)| panel.pixel(i as f64, v))
            .collect();
        for pair in points.windows(2) {
            line(&mut img, pair[0], pair[1], colour(m));
        }
        if let [only] = points.as_slice() {
            put(&mut img, only.0, only.1, colour(m));
        }
    }
    if !scatter.is_empty() {
        let x_max = finite_max(&mut scatter.iter().map(|s| s.1)) * 1.05;
        let y_max = finite_max(&mut scatter.iter().map(|s| s.2));
        let panel = Panel::new(PANEL_W, x_max, y_max);
        panel.axes(&mut img);
        for &(m, latency, mae) in scatter {
            let (cx, cy) = panel.pixel(latency, mae);
            for dy in -3..=3 {
                for dx in -3..=3 {
                    put(&mut img, cx + dx, cy + dy, colour(m));
                }
            }
        }
    }
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| e.to_string())?;
    Ok(png)
}
