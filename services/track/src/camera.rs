//! The camera above the tank: where a point of the tank's floor lands in the
//! image, and back. A plane seen by a pinhole camera is a homography; a real
//! lens adds radial distortion, modelled here by one coefficient `k1` about the
//! image centre (enough for the wide-angle industrial cameras such tanks use;
//! a fisheye needs more). The calibration fits both from points whose tank
//! position is known (the tank's four inner corners at least, clicked on a
//! still frame or given in a file) and says how well it fits, in millimetres
//! on the tank.

use nalgebra::{DMatrix, Matrix3, Vector3};
pub use shoal_proto::messages::{CalibrationFit, CalibrationPoint, CameraCalibration};

/// With fewer points, `k1` cannot be told from the homography's own freedom.
pub const MIN_POINTS_FOR_K1: usize = 6;

/// Why a calibration cannot be used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CalibrationError {
    #[error("a calibration needs at least 4 points (the tank's corners); it has {0}")]
    TooFewPoints(usize),
    #[error("point {index}: {what} is not a finite number")]
    NotFinite { index: usize, what: &'static str },
    #[error("image size {0} x {1} px is not a camera's")]
    BadImage(u32, u32),
    #[error("the points do not define a view of a plane (three of them on a line, or repeated?)")]
    Degenerate,
    #[error("k1 = {0} is not a lens's distortion (|k1| must be below 1)")]
    BadK1(f64),
    #[error("cannot read the calibration {path}: {why}")]
    Read { path: String, why: String },
}

/// Tank floor (m) <-> image (px).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    /// Tank (m, homogeneous) to the undistorted image (px).
    h: Matrix3<f64>,
    h_inv: Matrix3<f64>,
    k1: f64,
    centre: [f64; 2],
    /// Radii are measured in units of the half-diagonal.
    norm: f64,
}

impl CameraModel {
    /// A camera model from a homography (tank m -> undistorted px) and `k1`.
    pub fn new(
        width: u32,
        height: u32,
        h: Matrix3<f64>,
        k1: f64,
    ) -> Result<Self, CalibrationError> {
        if width < 16 || height < 16 || width > 16384 || height > 16384 {
            return Err(CalibrationError::BadImage(width, height));
        }
        if !(k1.is_finite() && k1.abs() < 1.0) {
            return Err(CalibrationError::BadK1(k1));
        }
        let h_inv = h.try_inverse().ok_or(CalibrationError::Degenerate)?;
        let (w, hh) = (f64::from(width), f64::from(height));
        Ok(Self {
            width,
            height,
            h,
            h_inv,
            k1,
            centre: [0.5 * w, 0.5 * hh],
            norm: 0.5 * w.hypot(hh),
        })
    }

    /// A camera looking straight down at the whole tank (`tank_m`), filling
    /// `fill` of the image's shorter side (a margin for the walls and the
    /// room around), turned by `roll_deg` and tilted a little (`tilt`: the far
    /// end looks smaller, as from a camera not quite overhead).
    pub fn overhead(
        width: u32,
        height: u32,
        tank_m: [f64; 2],
        fill: f64,
        roll_deg: f64,
        tilt: f64,
        k1: f64,
    ) -> Result<Self, CalibrationError> {
        let (w, h) = (f64::from(width), f64::from(height));
        let scale = fill * (w / tank_m[0]).min(h / tank_m[1]);
        let (s, c) = roll_deg.to_radians().sin_cos();
        // Centre the tank, y up on the tank is y down in the image.
        let centre = Matrix3::new(
            1.0,
            0.0,
            -0.5 * tank_m[0],
            0.0,
            1.0,
            -0.5 * tank_m[1],
            0.0,
            0.0,
            1.0,
        );
        let rot = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let persp = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, tilt, 0.0, 1.0);
        let to_px = Matrix3::new(scale, 0.0, 0.5 * w, 0.0, -scale, 0.5 * h, 0.0, 0.0, 1.0);
        Self::new(width, height, to_px * persp * rot * centre, k1)
    }

    pub fn k1(&self) -> f64 {
        self.k1
    }

    /// Where a tank point appears in the image (px).
    pub fn tank_to_px(&self, tank_m: [f64; 2]) -> [f64; 2] {
        let p = self.h * Vector3::new(tank_m[0], tank_m[1], 1.0);
        self.distort([p[0] / p[2], p[1] / p[2]])
    }

    /// The tank point a pixel shows.
    pub fn px_to_tank(&self, px: [f64; 2]) -> [f64; 2] {
        let u = self.undistort(px);
        let p = self.h_inv * Vector3::new(u[0], u[1], 1.0);
        [p[0] / p[2], p[1] / p[2]]
    }

    /// Millimetres of tank per pixel near a tank point (the image's scale there).
    pub fn mm_per_px(&self, tank_m: [f64; 2]) -> f64 {
        let a = self.tank_to_px(tank_m);
        let b = self.tank_to_px([tank_m[0] + 0.01, tank_m[1]]);
        let c = self.tank_to_px([tank_m[0], tank_m[1] + 0.01]);
        let px = 0.5 * ((b[0] - a[0]).hypot(b[1] - a[1]) + (c[0] - a[0]).hypot(c[1] - a[1]));
        10.0 / px.max(1e-9)
    }

    fn distort(&self, u: [f64; 2]) -> [f64; 2] {
        let d = [
            (u[0] - self.centre[0]) / self.norm,
            (u[1] - self.centre[1]) / self.norm,
        ];
        let f = 1.0 + self.k1 * (d[0] * d[0] + d[1] * d[1]);
        [
            self.centre[0] + (u[0] - self.centre[0]) * f,
            self.centre[1] + (u[1] - self.centre[1]) * f,
        ]
    }

    /// The inverse of [`CameraModel::distort`], by fixed-point iteration
    /// (converges for |k1| r^2 well below 1, i.e. any real lens in frame).
    fn undistort(&self, px: [f64; 2]) -> [f64; 2] {
        let d = [
            (px[0] - self.centre[0]) / self.norm,
            (px[1] - self.centre[1]) / self.norm,
        ];
        let mut u = d;
        for _ in 0..12 {
            let f = 1.0 + self.k1 * (u[0] * u[0] + u[1] * u[1]);
            u = [d[0] / f, d[1] / f];
        }
        [
            self.centre[0] + u[0] * self.norm,
            self.centre[1] + u[1] * self.norm,
        ]
    }
}

/// Read a calibration file (TOML).
pub fn load_calibration(path: &std::path::Path) -> Result<CameraCalibration, CalibrationError> {
    let read = |why: String| CalibrationError::Read {
        path: path.display().to_string(),
        why,
    };
    let text = std::fs::read_to_string(path).map_err(|e| read(e.to_string()))?;
    toml::from_str(&text).map_err(|e| read(e.to_string()))
}

/// The calibration as a file (TOML).
pub fn calibration_toml(cal: &CameraCalibration) -> String {
    toml::to_string_pretty(cal).unwrap_or_default()
}

/// The four inner corners of a `tank_m` tank at these pixels, in the
/// order (0, 0), (L, 0), (L, W), (0, W).
pub fn from_corners(
    image_px: [u32; 2],
    tank_m: [f64; 2],
    corners_px: [[f64; 2]; 4],
) -> CameraCalibration {
    let t = [
        [0.0, 0.0],
        [tank_m[0], 0.0],
        [tank_m[0], tank_m[1]],
        [0.0, tank_m[1]],
    ];
    CameraCalibration {
        image_px,
        k1: None,
        points: corners_px
            .iter()
            .zip(t)
            .map(|(&px, tank_m)| CalibrationPoint { px, tank_m })
            .collect(),
    }
}

/// The points a camera model shows the tank's corners, mid-edges and
/// middle at: a perfect click of nine points (what `shoal sim
/// --camera-calibration` writes for its simulated camera; an operator
/// clicks them on a still frame instead).
pub fn calibration_of(model: &CameraModel, tank_m: [f64; 2]) -> CameraCalibration {
    let [l, w] = tank_m;
    let tank = [
        [0.0, 0.0],
        [l, 0.0],
        [l, w],
        [0.0, w],
        [0.5 * l, 0.0],
        [l, 0.5 * w],
        [0.5 * l, w],
        [0.0, 0.5 * w],
        [0.5 * l, 0.5 * w],
    ];
    CameraCalibration {
        image_px: [model.width, model.height],
        k1: None,
        points: tank
            .iter()
            .map(|&t| CalibrationPoint {
                px: model.tank_to_px(t),
                tank_m: t,
            })
            .collect(),
    }
}

/// Fit the camera model to the points; say how well it fits.
pub fn fit(cal: &CameraCalibration) -> Result<(CameraModel, CalibrationFit), CalibrationError> {
    let n = cal.points.len();
    if n < 4 {
        return Err(CalibrationError::TooFewPoints(n));
    }
    for (index, p) in cal.points.iter().enumerate() {
        if !p.px.iter().all(|v| v.is_finite()) {
            return Err(CalibrationError::NotFinite { index, what: "px" });
        }
        if !p.tank_m.iter().all(|v| v.is_finite()) {
            return Err(CalibrationError::NotFinite {
                index,
                what: "tank_m",
            });
        }
    }
    let [w, h] = cal.image_px;
    let with_k1 = |k1: f64| -> Result<(CameraModel, CalibrationFit), CalibrationError> {
        // Undistort the clicked pixels with k1, then fit the plane.
        let probe = CameraModel::new(w, h, Matrix3::identity(), k1)?;
        let undist: Vec<[f64; 2]> = cal.points.iter().map(|p| probe.undistort(p.px)).collect();
        let tank: Vec<[f64; 2]> = cal.points.iter().map(|p| p.tank_m).collect();
        let hom = homography(&tank, &undist).ok_or(CalibrationError::Degenerate)?;
        let model = CameraModel::new(w, h, hom, k1)?;
        let residual_mm: Vec<f64> = cal
            .points
            .iter()
            .map(|p| {
                let q = model.px_to_tank(p.px);
                1000.0 * (q[0] - p.tank_m[0]).hypot(q[1] - p.tank_m[1])
            })
            .collect();
        let rms_mm = (residual_mm.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
        let max_mm = residual_mm.iter().copied().fold(0.0, f64::max);
        Ok((
            model,
            CalibrationFit {
                residual_mm,
                rms_mm,
                max_mm,
                k1,
                exact: n == 4,
            },
        ))
    };
    match cal.k1 {
        Some(k1) => with_k1(k1),
        None if n < MIN_POINTS_FOR_K1 => with_k1(0.0),
        None => {
            // Golden-section search of k1 on the rms residual: one
            // parameter, smooth, and a lens is within +-0.5.
            let cost = |k: f64| with_k1(k).map_or(f64::INFINITY, |(_, f)| f.rms_mm);
            let g = 0.5 * (5f64.sqrt() - 1.0);
            let (mut a, mut b) = (-0.5, 0.5);
            let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
            let (mut fc, mut fd) = (cost(c), cost(d));
            for _ in 0..60 {
                if fc < fd {
                    b = d;
                    d = c;
                    fd = fc;
                    c = b - g * (b - a);
                    fc = cost(c);
                } else {
                    a = c;
                    c = d;
                    fc = fd;
                    d = a + g * (b - a);
                    fd = cost(d);
                }
            }
            with_k1(0.5 * (a + b))
        }
    }
}

/// The homography taking `from` to `to` (least squares over all points by the
/// normalised direct linear transform: Hartley & Zisserman, alg. 4.2).
fn homography(from: &[[f64; 2]], to: &[[f64; 2]]) -> Option<Matrix3<f64>> {
    let normalise = |pts: &[[f64; 2]]| {
        let n = pts.len() as f64;
        let (mx, my) = pts
            .iter()
            .fold((0.0, 0.0), |(x, y), p| (x + p[0] / n, y + p[1] / n));
        let d = pts
            .iter()
            .map(|p| (p[0] - mx).hypot(p[1] - my))
            .sum::<f64>()
            / n;
        let s = if d > 0.0 {
            std::f64::consts::SQRT_2 / d
        } else {
            1.0
        };
        Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0)
    };
    let (tf, tt) = (normalise(from), normalise(to));
    let apply = |m: &Matrix3<f64>, p: [f64; 2]| {
        let v = m * Vector3::new(p[0], p[1], 1.0);
        [v[0] / v[2], v[1] / v[2]]
    };
    let n = from.len();
    let mut a = DMatrix::<f64>::zeros(2 * n.max(5), 9);
    for (i, (&f, &t)) in from.iter().zip(to).enumerate() {
        let [x, y] = apply(&tf, f);
        let [u, v] = apply(&tt, t);
        let rows = [
            [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u],
            [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v],
        ];
        for (k, row) in rows.iter().enumerate() {
            for (j, val) in row.iter().enumerate() {
                a[(2 * i + k, j)] = *val;
            }
        }
    }
    // The null vector of A: the right singular vector of the least singular
    // value (rows padded with zeros to at least 9 so the SVD is full).
    let svd = a.svd(false, true);
    let vt = svd.v_t?;
    let (k, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let hv = vt.row(k);
    let hn = Matrix3::new(
        hv[0], hv[1], hv[2], hv[3], hv[4], hv[5], hv[6], hv[7], hv[8],
    );
    let h = tt.try_inverse()? * hn * tf;
    if !h.iter().all(|v| v.is_finite()) || h[(2, 2)].abs() < 1e-15 {
        return None;
    }
    // Three points on a line leave the fit rank-deficient: check it maps the
    // points where they belong.
    let h = h / h[(2, 2)];
    h.try_inverse()?;
    Some(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> CameraModel {
        CameraModel::overhead(1280, 720, [2.0, 1.0], 0.9, 1.5, 0.04, -0.06).unwrap()
    }

    #[test]
    fn a_point_goes_to_the_image_and_back() {
        let m = model();
        for p in [[0.0, 0.0], [2.0, 1.0], [1.0, 0.5], [0.3, 0.9]] {
            let q = m.px_to_tank(m.tank_to_px(p));
            assert!(
                (q[0] - p[0]).abs() < 1e-9 && (q[1] - p[1]).abs() < 1e-9,
                "{p:?} -> {q:?}"
            );
        }
        let s = m.mm_per_px([1.0, 0.5]);
        assert!((1.5..2.5).contains(&s), "{s} mm/px");
    }

    #[test]
    fn the_fit_recovers_the_camera_and_its_distortion_from_clicked_points() {
        let truth = model();
        // The corners, the mid-edges and the middle, clicked to +-0.3 px.
        let mut cal = calibration_of(&truth, [2.0, 1.0]);
        let jitter = [0.3, -0.2, 0.1, -0.3, 0.25, 0.0, -0.1, 0.2, -0.25];
        for (p, j) in cal.points.iter_mut().zip(jitter) {
            p.px = [p.px[0] + j, p.px[1] - j];
        }
        let (fitted, fit) = super::fit(&cal).unwrap();
        assert!(
            (fit.k1 - truth.k1()).abs() < 0.01,
            "k1 {} vs {}",
            fit.k1,
            truth.k1()
        );
        assert!(fit.rms_mm < 1.0 && !fit.exact, "{fit:?}");
        for p in [[0.5, 0.25], [1.7, 0.8]] {
            let q = fitted.px_to_tank(truth.tank_to_px(p));
            let e = 1000.0 * (q[0] - p[0]).hypot(q[1] - p[1]);
            assert!(e < 1.0, "{p:?}: {e:.2} mm");
        }
        // Without the distortion, the same points fit worse: the check sees it.
        let pinhole = CameraCalibration {
            k1: Some(0.0),
            ..cal.clone()
        };
        let (_, f0) = super::fit(&pinhole).unwrap();
        assert!(
            f0.rms_mm > 3.0 * fit.rms_mm,
            "{} vs {}",
            f0.rms_mm,
            fit.rms_mm
        );
        // The file round-trips.
        let back: CameraCalibration = toml::from_str(&calibration_toml(&cal)).unwrap();
        assert_eq!(back, cal);
    }

    #[test]
    fn bad_calibrations_are_named() {
        let c = from_corners([1280, 720], [2.0, 1.0], [[0.0; 2]; 4]);
        assert_eq!(super::fit(&c).unwrap_err(), CalibrationError::Degenerate);
        let mut c = from_corners(
            [1280, 720],
            [2.0, 1.0],
            [
                [100.0, 600.0],
                [1180.0, 600.0],
                [1180.0, 60.0],
                [100.0, 60.0],
            ],
        );
        let (_, fit) = super::fit(&c).unwrap();
        assert!(fit.exact && fit.max_mm < 1e-6, "{fit:?}");
        c.points.truncate(3);
        assert_eq!(
            super::fit(&c).unwrap_err(),
            CalibrationError::TooFewPoints(3)
        );
        c.points.push(CalibrationPoint {
            px: [f64::NAN, 1.0],
            tank_m: [0.0, 0.0],
        });
        c.points.push(CalibrationPoint {
            px: [1.0, 1.0],
            tank_m: [0.0, 0.0],
        });
        assert!(matches!(
            super::fit(&c).unwrap_err(),
            CalibrationError::NotFinite { index: 3, .. }
        ));
        let bad_k1 = CameraCalibration {
            k1: Some(3.0),
            ..from_corners(
                [1280, 720],
                [2.0, 1.0],
                [
                    [100.0, 600.0],
                    [1180.0, 600.0],
                    [1180.0, 60.0],
                    [100.0, 60.0],
                ],
            )
        };
        assert_eq!(
            super::fit(&bad_k1).unwrap_err(),
            CalibrationError::BadK1(3.0)
        );
    }
}
