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
    /// Per pixel: sin a, cos a, sin b, cos b of the caustic bands' phases.
    waves: Vec<[f32; 4]>,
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
        let mut waves = Vec::with_capacity(w * h);
        let noise = ValueNoise::new(seed);
        for row in 0..h {
            for col in 0..w {
                // Pixel centres.
                let q = model.px_to_tank([col as f64 + 0.5, row as f64 + 0.5]);
                tank_of_px.push([q[0] as f32, q[1] as f32]);
                let (a, b) = (9.0 * q[0] + 4.0 * q[1], 5.0 * q[1] - 3.0 * q[0]);
                waves.push([
                    a.sin() as f32,
                    a.cos() as f32,
                    b.sin() as f32,
                    b.cos() as f32,
                ]);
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
            waves,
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
        // Caustic bands: sin(a + 0.8 t) sin(b - 0.5 t), from each pixel's
        // precomputed sin and cos of a and b (no trigonometry per pixel).
        let (spa, cpa) = (0.8 * t).sin_cos();
        let (spb, cpb) = (-0.5 * t).sin_cos();
        for (px, wv) in img.iter_mut().zip(&self.waves) {
            let band = (wv[0] * cpa + wv[1] * spa) * (wv[2] * cpb + wv[3] * spb);
            let g = gain0 * (1.0 + c.caustics * band);
            for ch in px.iter_mut() {
                *ch *= g;
            }
        }
        for &([rx, ry], r) in &reflections {
            self.add_glare(&mut img, [f64::from(rx), f64::from(ry)], f64::from(r));
        }
        for o in occluders {
            self.draw_disc(&mut img, [o.x_m, o.y_m], o.radius_m, OCCLUDER_RGB, 1.0);
        }
        // Noise, and to YUV, in one pass.
        let n = w * h;
        let (mut y, mut u, mut v) = (vec![0u8; n], vec![0u8; n], vec![0u8; n]);
        let sd = c.noise * 2.449 / 1024.0;
        for (i, p) in img.iter().enumerate() {
            let r = if c.noise > 0.0 { self.next() } else { 0 };
            // Six 10-bit uniforms: each channel's noise is the sum of two
            // (triangular: sd 1 once scaled), cheap and bounded.
            let tri = |k: u32| {
                ((((r >> (20 * k)) & 1023) + ((r >> (20 * k + 10)) & 1023)) as f32 - 1023.0) * sd
            };
            let [yy, uu, vv] = rgb_to_yuv_f32([p[0] + tri(0), p[1] + tri(1), p[2] + tri(2)]);
            y[i] = yy.clamp(0.0, 255.0) as u8;
            u[i] = uu.clamp(0.0, 255.0) as u8;
            v[i] = vv.clamp(0.0, 255.0) as u8;
        }
        Frame {
            width: w,
            height: h,
            y,
            u,
            v,
            chroma_shift: 0,
            t_s: Some(t_s),
        }
    }

    /// A specular reflection: a soft white glare around `c`, radius `r`.
    fn add_glare(&self, img: &mut [[f32; 3]], c: [f64; 2], r: f64) {
        let e = 3.0 * r;
        let pts = [
            [c[0] - e, c[1] - e],
            [c[0] + e, c[1] + e],
            [c[0] - e, c[1] + e],
            [c[0] + e, c[1] - e],
        ];
        let Some((c0, r0, c1, r1)) = self.bbox(pts.into_iter(), 0.0) else {
            return;
        };
        let w = self.model.width as usize;
        let (cx, cy, inv) = (c[0] as f32, c[1] as f32, 1.0 / (r * r) as f32);
        for row in r0..=r1 {
            for col in c0..=c1 {
                let i = row * w + col;
                let [x, y] = self.tank_of_px[i];
                let d2 = ((x - cx) * (x - cx) + (y - cy) * (y - cy)) * inv;
                if d2 < 9.0 {
                    let add = 110.0 * (-d2).exp();
                    for ch in img[i].iter_mut() {
                        *ch += add;
                    }
                }
            }
        }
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
                        let (ex, ey) = (q[0] - a[0] - t * dx, q[1] - a[1] - t * dy);
                        let d2 = ex * ex + ey * ey;
                        if d2 < best.0 {
                            best = (d2, s0 + t * len);
                        }
                    }
                    let (d, s) = (best.0.sqrt(), best.1);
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
                        let (ex, ey) = (q[0] - c[0], q[1] - c[1]);
                        m = m.max(aa(r - (ex * ex + ey * ey).sqrt()));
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
                let (ex, ey) = (f64::from(q[0]) - c[0], f64::from(q[1]) - c[1]);
                let d = (ex * ex + ey * ey).sqrt();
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

    /// xorshift64*: 64 random bits.
    fn next(&mut self) -> u64 {
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}

/// [`crate::frame::rgb_to_yuv`] in f32, rounded (+0.5) for truncation.
fn rgb_to_yuv_f32([r, g, b]: [f32; 3]) -> [f32; 3] {
    [
        0.299 * r + 0.587 * g + 0.114 * b + 0.5,
        128.5 - 0.168_736 * r - 0.331_264 * g + 0.5 * b,
        128.5 + 0.5 * r - 0.418_688 * g - 0.081_312 * b,
    ]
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
