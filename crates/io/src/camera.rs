//! The camera model shared by `infer` (spec/pipeline.md 1.2, 1.4), `replay` (spec/io.md 3.6)
//! and the point cloud (spec/io.md 1.5): pinhole intrinsics with optional skew and lens
//! distortion, projection with the fold radius, and undistortion.

/// Lens distortion of normalised image coordinates (OpenCV conventions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    /// No distortion.
    None,
    /// Radial-tangential: k1, k2, p1, p2, k3.
    PlumbBob([f64; 5]),
    /// Rational radial-tangential: k1, k2, p1, p2, k3, k4, k5, k6.
    RationalPolynomial([f64; 8]),
    /// Kannala-Brandt fisheye: k1, k2, k3, k4.
    Equidistant([f64; 4]),
}

impl Distortion {
    /// The coefficients, in the model's order (empty for `None`).
    pub fn coeffs(&self) -> &[f64] {
        match self {
            Distortion::None => &[],
            Distortion::PlumbBob(c) => c,
            Distortion::RationalPolynomial(c) => c,
            Distortion::Equidistant(c) => c,
        }
    }

    /// The model with all-zero coefficients replaced by `None`: the specs treat the two as
    /// the same camera (an all-zero equidistant model is *not* the identity otherwise).
    pub fn normalised(self) -> Distortion {
        if self.coeffs().iter().all(|&c| c == 0.0) {
            Distortion::None
        } else {
            self
        }
    }
}

/// Pinhole intrinsics at a given resolution: u = fx * x_d + skew * y_d + cx,
/// v = fy * y_d + cy for distorted normalised coordinates (x_d, y_d); pixel centres at integers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point column, pixels.
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
    /// Skew (`K[0][1]`, multiplies y_d in u); 0 for `intrinsics.json`.
    pub skew: f64,
    /// The width the intrinsics hold for.
    pub width: u32,
    /// The height the intrinsics hold for.
    pub height: u32,
    /// Lens distortion (unchanged by resolution scaling).
    pub distortion: Distortion,
}

impl Intrinsics {
    /// The intrinsics for an image of `width` x `height` (spec/pipeline.md 1.2): per-axis
    /// scale s = new / old, f' = f * s, c' = (c + 0.5) * s - 0.5, skew scaled with the u axis.
    /// The same size returns `self` unchanged (no rounding).
    pub fn scaled_to(&self, width: u32, height: u32) -> Intrinsics {
        if (width, height) == (self.width, self.height) {
            return *self;
        }
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Intrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            skew: self.skew * sx,
            width,
            height,
            distortion: self.distortion,
        }
    }

    /// True iff `width` x `height` has another aspect ratio than the intrinsics' resolution
    /// (compared exactly as integers): the warning `intrinsics_aspect`.
    pub fn aspect_differs(&self, width: u32, height: u32) -> bool {
        u64::from(width) * u64::from(self.height) != u64::from(height) * u64::from(self.width)
    }
}

/// Where a camera-frame point lands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// z <= 0 (or NaN): in front of nothing.
    Behind,
    /// Beyond the distortion's fold radius: its pixel would not be unique.
    BeyondFold,
    /// The pixel (u, v); may still lie outside the image (see [`inside_image`]).
    Pixel {
        /// Column.
        u: f64,
        /// Row.
        v: f64,
    },
}

/// Stop rule of the undistortion iterations (spec/io.md 1.5).
const UNDISTORT_TOLERANCE: f64 = 1e-12;
const UNDISTORT_MAX_ITERATIONS: usize = 100;

/// Projects camera-frame points and unprojects pixels for one set of intrinsics, with the
/// fold radius computed once (spec/io.md 3.6).
#[derive(Debug, Clone)]
pub struct Projector {
    intr: Intrinsics,
    /// r_fold for the polynomial models, theta_fold for equidistant; +inf when none.
    fold: f64,
}

impl Projector {
    /// Prepares projection with `intr` (all-zero distortion counts as none).
    pub fn new(intr: &Intrinsics) -> Projector {
        let intr = Intrinsics {
            distortion: intr.distortion.normalised(),
            ..*intr
        };
        Projector {
            fold: fold_radius(&intr.distortion),
            intr,
        }
    }

    /// The fold radius: r_fold (in r = |(x/z, y/z)|) for plumb_bob and rational_polynomial,
    /// theta_fold (in atan(r)) for equidistant, +inf without distortion or fold.
    pub fn fold_radius(&self) -> f64 {
        self.fold
    }

    /// Projects `p_cam` (camera optical frame, metres) to a pixel, in f64 with the formulas
    /// of spec/pipeline.md 1.4 / spec/io.md 3.6 (OpenCV `projectPoints`).
    pub fn project(&self, p_cam: [f64; 3]) -> Projection {
        let [x, y, z] = p_cam;
        if z.is_nan() || z <= 0.0 {
            return Projection::Behind;
        }
        let (a, b) = (x / z, y / z);
        let r2 = a * a + b * b;
        let r = r2.sqrt();
        // Without a fold even an overflowing r (a, b = inf) is a pixel, not "beyond".
        let beyond = self.fold.is_finite()
            && match self.intr.distortion {
                Distortion::Equidistant(_) => r.atan() >= self.fold,
                _ => r >= self.fold,
            };
        if beyond {
            return Projection::BeyondFold;
        }
        let (xd, yd) = distort(&self.intr.distortion, a, b);
        let i = &self.intr;
        Projection::Pixel {
            u: i.fx * xd + i.skew * yd + i.cx,
            v: i.fy * yd + i.cy,
        }
    }

    /// The normalised (x_n, y_n) (undistorted, z = 1) seen at pixel (u, v): the inverse of
    /// [`Projector::project`] for points inside the fold radius (spec/io.md 1.5).
    pub fn unproject_normalised(&self, u: f64, v: f64) -> (f64, f64) {
        let i = &self.intr;
        let yd = (v - i.cy) / i.fy;
        let xd = (u - i.cx - i.skew * yd) / i.fx;
        match (i.distortion, Polynomial::of(&i.distortion)) {
            (Distortion::Equidistant(k), _) => undistort_equidistant(k, xd, yd),
            (_, Some(poly)) => undistort_polynomial(&poly, xd, yd),
            _ => (xd, yd),
        }
    }
}

/// True iff pixel (u, v) lies inside a `width` x `height` image:
/// -0.5 <= u < W - 0.5 and -0.5 <= v < H - 0.5 (false for NaN).
pub fn inside_image(u: f64, v: f64, width: usize, height: usize) -> bool {
    (-0.5..width as f64 - 0.5).contains(&u) && (-0.5..height as f64 - 0.5).contains(&v)
}

/// The radial-tangential model's coefficients as (k1..k6, p1, p2); k4..k6 = 0 for plumb_bob.
struct Polynomial {
    k: [f64; 6],
    p1: f64,
    p2: f64,
}

impl Polynomial {
    fn of(d: &Distortion) -> Option<Polynomial> {
        match *d {
            Distortion::PlumbBob([k1, k2, p1, p2, k3]) => Some(Polynomial {
                k: [k1, k2, k3, 0.0, 0.0, 0.0],
                p1,
                p2,
            }),
            Distortion::RationalPolynomial([k1, k2, p1, p2, k3, k4, k5, k6]) => Some(Polynomial {
                k: [k1, k2, k3, k4, k5, k6],
                p1,
                p2,
            }),
            _ => None,
        }
    }

    /// Numerator and denominator of the radial factor at r2.
    fn radial_parts(&self, r2: f64) -> (f64, f64) {
        let k = &self.k;
        let num = 1.0 + k[0] * r2 + k[1] * r2 * r2 + k[2] * r2 * r2 * r2;
        let den = 1.0 + k[3] * r2 + k[4] * r2 * r2 + k[5] * r2 * r2 * r2;
        (num, den)
    }

    /// Tangential offsets (dx, dy) at (a, b), as OpenCV's undistortion computes them.
    fn tangential(&self, a: f64, b: f64, r2: f64) -> (f64, f64) {
        (
            2.0 * self.p1 * a * b + self.p2 * (r2 + 2.0 * a * a),
            self.p1 * (r2 + 2.0 * b * b) + 2.0 * self.p2 * a * b,
        )
    }
}

/// theta_d = theta * (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8).
fn equidistant_theta_d(k: [f64; 4], theta: f64) -> f64 {
    let t2 = theta * theta;
    theta * (1.0 + k[0] * t2 + k[1] * t2 * t2 + k[2] * t2 * t2 * t2 + k[3] * t2 * t2 * t2 * t2)
}

/// Distorted normalised coordinates of the undistorted (a, b).
fn distort(d: &Distortion, a: f64, b: f64) -> (f64, f64) {
    let r2 = a * a + b * b;
    match (*d, Polynomial::of(d)) {
        (Distortion::Equidistant(k), _) => {
            let r = r2.sqrt();
            if r < 1e-12 {
                return (a, b);
            }
            let scale = equidistant_theta_d(k, r.atan()) / r;
            (a * scale, b * scale)
        }
        (_, Some(poly)) => {
            let (num, den) = poly.radial_parts(r2);
            let radial = num / den;
            let (p1, p2) = (poly.p1, poly.p2);
            // Summed left to right as spec/pipeline.md 1.4 writes it.
            (
                a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a),
                b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b,
            )
        }
        _ => (a, b),
    }
}

/// The fold radius of spec/io.md 3.6: the first sample where g(r) = r * radial(r^2) stops
/// increasing (or a rational denominator is <= 0), r_k = 0.001 k, k = 1..10000; for
/// equidistant the first theta_k = 0.001 k, k = 1..1570, where theta_d stops increasing.
fn fold_radius(d: &Distortion) -> f64 {
    match (*d, Polynomial::of(d)) {
        (Distortion::Equidistant(k), _) => first_fold(1570, |t| Some(equidistant_theta_d(k, t))),
        (_, Some(poly)) => first_fold(10000, |r| {
            let (num, den) = poly.radial_parts(r * r);
            (den > 0.0).then(|| r * (num / den))
        }),
        _ => f64::INFINITY,
    }
}

/// The first 0.001 k (k = 1..=steps) where `g` is undefined (`None`) or not above its value
/// at the previous sample (g(0) = 0); +inf if there is none.
fn first_fold(steps: u32, g: impl Fn(f64) -> Option<f64>) -> f64 {
    let mut previous = 0.0;
    for k in 1..=steps {
        let r = 0.001 * f64::from(k);
        match g(r) {
            Some(value) if value > previous => previous = value,
            _ => return r,
        }
    }
    f64::INFINITY
}

/// OpenCV `undistortPoints` fixed-point iteration for the polynomial models.
fn undistort_polynomial(poly: &Polynomial, xd: f64, yd: f64) -> (f64, f64) {
    let (mut x, mut y) = (xd, yd);
    for _ in 0..UNDISTORT_MAX_ITERATIONS {
        let r2 = x * x + y * y;
        let (num, den) = poly.radial_parts(r2);
        let (dx, dy) = poly.tangential(x, y, r2);
        let inverse_radial = den / num;
        let (nx, ny) = ((xd - dx) * inverse_radial, (yd - dy) * inverse_radial);
        let update = (nx - x).abs().max((ny - y).abs());
        (x, y) = (nx, ny);
        // Also stops on NaN: no fixed point to approach.
        if update < UNDISTORT_TOLERANCE || update.is_nan() {
            break;
        }
    }
    (x, y)
}

/// Equidistant undistortion: Newton on theta_d(theta) = |(x_d, y_d)| from theta = theta_d,
/// then (x_d, y_d) scaled by tan(theta) / theta_d.
fn undistort_equidistant(k: [f64; 4], xd: f64, yd: f64) -> (f64, f64) {
    let theta_d = (xd * xd + yd * yd).sqrt();
    if theta_d < 1e-12 {
        return (xd, yd);
    }
    let mut theta = theta_d;
    for _ in 0..UNDISTORT_MAX_ITERATIONS {
        let t2 = theta * theta;
        let derivative = 1.0
            + 3.0 * k[0] * t2
            + 5.0 * k[1] * t2 * t2
            + 7.0 * k[2] * t2 * t2 * t2
            + 9.0 * k[3] * t2 * t2 * t2 * t2;
        let step = (equidistant_theta_d(k, theta) - theta_d) / derivative;
        theta -= step;
        if step.abs() < UNDISTORT_TOLERANCE || step.is_nan() {
            break;
        }
    }
    let scale = theta.tan() / theta_d;
    (xd * scale, yd * scale)
}
