//! The synthetic overhead camera: top-view frames of the simulated world,
//! rendered from the sim's true poses through a [`CameraModel`] (a tilted,
//! rolled camera with lens distortion), so that the tracker is tested on frames
//! nobody drew by hand. Each frame has: the tank floor with a water texture and
//! a dark rim beyond the walls, light that changes over the frame and over time
//! (a slow global flicker and moving caustic bands), specular reflections that
//! drift, each fish's body (its midline from the physics, head and bending
//! tail) with its two marker dots, motion blur (the exposure is several poses
//! of the fish averaged: the tail at 3 Hz is a smear), occluders (a hand, a
//! floating leaf) over whatever is below, and sensor noise.
//!
//! Deterministic for a seed, so a failing test can be rerun frame for frame.

use crate::camera::CameraModel;
use crate::frame::Frame;
use crate::markers::MarkerLayout;

/// One instant of a fish within the exposure.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyPose {
    /// O' and the head's heading (rad, counter-clockwise from +x).
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    /// The midline in the tank frame, nose first (the twin's
    /// `TwinState::midline_m`: nose, O', the active body's joints, the tail).
    pub midline_m: Vec<[f64; 2]>,
}

/// A fish as the camera sees it during one exposure.
#[derive(Debug, Clone, PartialEq)]
pub struct FishPicture {
    /// Its markers' colour (sRGB).
    pub colour: [u8; 3],
    /// Its poses over the exposure (one: no motion blur).
    pub exposure: Vec<BodyPose>,
}

/// Something opaque over the water (a hand, a leaf): a disc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occluder {
    pub x_m: f64,
    pub y_m: f64,
    pub radius_m: f64,
}

/// How rough the world is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditions {
    /// Sensor noise, grey levels (sd).
    pub noise: f32,
    /// Global light flicker amplitude (fraction) and caustic bands' depth.
    pub flicker: f32,
    pub caustics: f32,
    /// Number of drifting specular reflections.
    pub reflections: usize,
}

impl Default for Conditions {
    fn default() -> Self {
        Self {
            noise: 3.0,
            flicker: 0.12,
            caustics: 0.10,
            reflections: 3,
        }
    }
}

const BODY_RGB: [f32; 3] = [70.0, 72.0, 78.0];
const RIM_RGB: [f32; 3] = [40.0, 40.0, 44.0];
const OCCLUDER_RGB: [f32; 3] = [120.0, 85.0, 60.0];
const HEAD_HALF_WIDTH_M: f64 = 0.02;
const TAIL_TIP_HALF_WIDTH_M: f64 = 0.004;

pub struct SyntheticCamera {
    model: CameraModel,
    layout: MarkerLayout,
    conditions: Conditions,
    tank_m: [f64; 2],
    /// Per pixel: the tank point it shows, and the floor's colour there.
    tank_of_px: Vec<[f32; 2]>,
    floor: Vec<[f32; 3]>,
    /// Metres of tank per pixel (about: for anti-aliasing).
    px_m: f64,
    rng: u64,
}

impl SyntheticCamera {
    pub fn new(
        model: CameraModel,
        tank_m: [f64; 2],
        layout: MarkerLayout,
        conditions: Conditions,
        seed: u64,
    ) -> Self {
        let (w, h) = (model.width as usize, model.height as usize);
        let mut tank_of_px = Vec::with_capacity(w * h);
        let mut floor = Vec::with_capacity(w * h);
        let noise = ValueNoise::new(seed);
        for row in 0..h {
            for col in 0..w {
                // Pixel centres.
                let q = model.px_to_tank([col as f64 + 0.5, row as f64 + 0.5]);
                tank_of_px.push([q[0] as f32, q[1] as f32]);
                let inside = (0.0..=tank_m[0]).contains(&q[0]) && (0.0..=tank_m[1]).contains(&q[1]);
                floor.push(if inside {
                    // Pale grey-green water over a light floor, mottled at
                    // two scales.
                    let m = 0.6 * noise.at(q[0] * 12.0, q[1] * 12.0)
                        + 0.4 * noise.at(q[0] * 45.0, q[1] * 45.0);
                    let l = 150.0 + 30.0 * (m as f32 - 0.5);
                    [l - 6.0, l + 4.0, l + 1.0]
                } else {
                    RIM_RGB
                });
            }
        }
        let px_m = model.mm_per_px([0.5 * tank_m[0], 0.5 * tank_m[1]]) / 1000.0;
        Self {
            model,
            layout,
            conditions,
            tank_m,
            tank_of_px,
            floor,
            px_m,
            rng: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
        }
    }

    pub fn model(&self) -> &CameraModel {
        &self.model
    }

    /// Render the frame taken at `t_s`.
    pub fn render(&mut self, t_s: f64, fish: &[FishPicture], occluders: &[Occluder]) -> Frame {
        let (w, h) = (self.model.width as usize, self.model.height as usize);
        let c = self.conditions;
        let mut img = self.floor.clone();
        // Fish first (over the floor), then light, occluders, noise.
        for f in fish {
            self.draw_fish(&mut img, f);
        }
        let t = t_s as f32;
        let gain0 = 1.0 + c.flicker * (0.7 * (1.3 * t).sin() + 0.3 * (7.1 * t).sin());
        let reflections: Vec<([f32; 2], f32)> = (0..c.reflections)
            .map(|k| {
                let k = k as f32;
                let x = (0.5 + 0.4 * (0.11 * t + 1.7 * k).sin()) * self.tank_m[0] as f32;
                let y = (0.5 + 0.4 * (0.07 * t + 2.3 * k).cos()) * self.tank_m[1] as f32;
                ([x, y], 0.03 + 0.02 * k)
            })
            .collect();
        for (i, px) in img.iter_mut().enumerate() {
            let [x, y] = self.tank_of_px[i];
            let caustic = 1.0
                + c.caustics
                    * ((9.0 * x + 4.0 * y + 0.8 * t).sin() * (5.0 * y - 3.0 * x - 0.5 * t).sin());
            let g = gain0 * caustic;
            let mut add = 0.0;
            for &([rx, ry], r) in &reflections {
                let d2 = ((x - rx) * (x - rx) + (y - ry) * (y - ry)) / (r * r);
                if d2 < 9.0 {
                    add += 110.0 * (-d2).exp();
                }
            }
            for ch in px.iter_mut() {
                *ch = *ch * g + add;
            }
        }
        for o in occluders {
            self.draw_disc(&mut img, [o.x_m, o.y_m], o.radius_m, OCCLUDER_RGB, 1.0);
        }
        if c.noise > 0.0 {
            for px in img.iter_mut() {
                for ch in px.iter_mut() {
                    *ch += c.noise * self.gaussian();
                }
            }
        }
        Frame::from_rgb(w, h, &img, Some(t_s))
    }

    /// The image box (col0, row0, col1, row1) around tank points, padded.
    fn bbox(
        &self,
        pts: impl Iterator<Item = [f64; 2]>,
        pad_m: f64,
    ) -> Option<(usize, usize, usize, usize)> {
        let (w, h) = (self.model.width as f64, self.model.height as f64);
        let pad = pad_m / self.px_m + 2.0;
        let mut b = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in pts {
            let q = self.model.tank_to_px(p);
            b = (b.0.min(q[0]), b.1.min(q[1]), b.2.max(q[0]), b.3.max(q[1]));
        }
        let (c0, r0) = ((b.0 - pad).max(0.0), (b.1 - pad).max(0.0));
        let (c1, r1) = ((b.2 + pad).min(w - 1.0), (b.3 + pad).min(h - 1.0));
        (c0 <= c1 && r0 <= r1).then(|| (c0 as usize, r0 as usize, c1 as usize, r1 as usize))
    }

    fn draw_fish(&self, img: &mut [[f32; 3]], f: &FishPicture) {
        let n = f.exposure.len().max(1) as f32;
        let all = f.exposure.iter().flat_map(|p| p.midline_m.iter().copied());
        let Some((c0, r0, c1, r1)) = self.bbox(all, HEAD_HALF_WIDTH_M) else {
            return;
        };
        let w = self.model.width as usize;
        let marker_rgb = f.colour.map(f32::from);
        let l = self.layout;
        // Per pose: the midline's segments with arc length, and the dots.
        struct Shape {
            segs: Vec<([f64; 2], [f64; 2], f64, f64)>,
            head_len: f64,
            total: f64,
            dots: [([f64; 2], f64); 2],
        }
        let shapes: Vec<Shape> = f
            .exposure
            .iter()
            .map(|p| {
                let mut segs = Vec::new();
                let mut s = 0.0;
                for win in p.midline_m.windows(2) {
                    let len = (win[1][0] - win[0][0]).hypot(win[1][1] - win[0][1]);
                    segs.push((win[0], win[1], s, len));
                    s += len;
                }
                let head_len = segs.first().map_or(0.1, |s| s.3);
                let (sn, cs) = p.heading_rad.sin_cos();
                let at = |ahead: f64| [p.x_m + cs * ahead, p.y_m + sn * ahead];
                Shape {
                    segs,
                    head_len,
                    total: s,
                    dots: [
                        (at(l.front_ahead_m), 0.5 * l.front_diameter_m),
                        (at(l.rear_ahead_m), 0.5 * l.rear_diameter_m),
                    ],
                }
            })
            .collect();
        let aa = |signed_m: f64| ((signed_m / self.px_m) + 0.5).clamp(0.0, 1.0) as f32;
        for row in r0..=r1 {
            for col in c0..=c1 {
                let i = row * w + col;
                let q = self.tank_of_px[i];
                let q = [f64::from(q[0]), f64::from(q[1])];
                let (mut body, mut dot) = (0.0f32, 0.0f32);
                for sh in &shapes {
                    // Nearest point of the midline, and the body's half-width there.
                    let mut best = (f64::MAX, 0.0);
                    for &(a, b, s0, len) in &sh.segs {
                        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                        let t = if len > 0.0 {
                            (((q[0] - a[0]) * dx + (q[1] - a[1]) * dy) / (len * len))
                                .clamp(0.0, 1.0)
                        } else {
                            0.0
                        };
                        let d = (q[0] - a[0] - t * dx).hypot(q[1] - a[1] - t * dy);
                        if d < best.0 {
                            best = (d, s0 + t * len);
                        }
                    }
                    let (d, s) = best;
                    let half = if s < sh.head_len {
                        let u = s / sh.head_len;
                        HEAD_HALF_WIDTH_M * (1.0 - (1.0 - u) * (1.0 - u)).sqrt().max(0.15)
                    } else {
                        let u = ((s - sh.head_len) / (sh.total - sh.head_len).max(1e-6))
                            .clamp(0.0, 1.0);
                        HEAD_HALF_WIDTH_M + (TAIL_TIP_HALF_WIDTH_M - HEAD_HALF_WIDTH_M) * u
                    };
                    body += aa(half - d);
                    let mut m = 0.0f32;
                    for &(c, r) in &sh.dots {
                        m = m.max(aa(r - (q[0] - c[0]).hypot(q[1] - c[1])));
                    }
                    dot += m;
                }
                let (body, dot) = (body / n, dot / n);
                if body > 0.0 || dot > 0.0 {
                    let p = &mut img[i];
                    for k in 0..3 {
                        let under = p[k] + (BODY_RGB[k] - p[k]) * body;
                        p[k] = under + (marker_rgb[k] - under) * dot;
                    }
                }
            }
        }
    }

    fn draw_disc(&self, img: &mut [[f32; 3]], c: [f64; 2], r: f64, rgb: [f32; 3], alpha: f32) {
        let pts = [
            [c[0] - r, c[1] - r],
            [c[0] + r, c[1] + r],
            [c[0] - r, c[1] + r],
            [c[0] + r, c[1] - r],
        ];
        let Some((c0, r0, c1, r1)) = self.bbox(pts.into_iter(), 0.0) else {
            return;
        };
        let w = self.model.width as usize;
        for row in r0..=r1 {
            for col in c0..=c1 {
                let i = row * w + col;
                let q = self.tank_of_px[i];
                let d = (f64::from(q[0]) - c[0]).hypot(f64::from(q[1]) - c[1]);
                let a = alpha * ((r - d) / self.px_m + 0.5).clamp(0.0, 1.0) as f32;
                if a > 0.0 {
                    let p = &mut img[i];
                    for k in 0..3 {
                        p[k] += (rgb[k] - p[k]) * a;
                    }
                }
            }
        }
    }

    /// xorshift64*, two uniforms summed and scaled: sd 1, cheap.
    fn gaussian(&mut self) -> f32 {
        let mut next = || {
            self.rng ^= self.rng >> 12;
            self.rng ^= self.rng << 25;
            self.rng ^= self.rng >> 27;
            (self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32 / (1u64 << 24) as f32
        };
        (next() + next() - 1.0) * 2.449
    }
}

/// Smooth value noise in 0..1 on a hashed lattice.
struct ValueNoise {
    seed: u64,
}

impl ValueNoise {
    fn new(seed: u64) -> Self {
        Self { seed }
    }

    fn lattice(&self, i: i64, j: i64) -> f64 {
        let mut z = self.seed
            ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn at(&self, x: f64, y: f64) -> f64 {
        let (i, j) = (x.floor(), y.floor());
        let (fx, fy) = (x - i, y - j);
        let s = |t: f64| t * t * (3.0 - 2.0 * t);
        let (i, j) = (i as i64, j as i64);
        let a = self.lattice(i, j) + s(fx) * (self.lattice(i + 1, j) - self.lattice(i, j));
        let b =
            self.lattice(i, j + 1) + s(fx) * (self.lattice(i + 1, j + 1) - self.lattice(i, j + 1));
        a + s(fy) * (b - a)
    }
}
