//! Frames to poses: each fish's two dots found by their colour, measured to a
//! fraction of a pixel, and mapped onto the tank.
//!
//! Per frame and fish: pixels whose chroma points the fish's way (within
//! `hue_tolerance_deg`, stronger than `min_chroma`) are joined into blobs
//! (4-connected); the pair of blobs that looks like the fish's dots (their
//! distance on the tank within 20 % of the layout's, the front one larger,
//! each at least about the size a whole dot has at this scale) gives the
//! head's position and heading. Each blob's centre is weighted by how strongly
//! each pixel shows the colour, so the anti-aliased rim and the motion blur
//! count for what they cover. A fish seen in the last frame is searched near
//! where it should be now; one that was not, in the whole frame.
//!
//! A dot half hidden (by a hand, by another fish swimming over it) is smaller
//! than a dot: the fish is reported lost, never at a pose the tracker cannot
//! vouch for.

use serde::{Deserialize, Serialize};
use shoal_proto::FishId;

use crate::camera::CameraModel;
use crate::frame::Frame;
use crate::markers::{chroma, MarkerLayout};

/// One fish the tracker looks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FishMarkers {
    pub id: FishId,
    /// Its dots' colour (sRGB; one of [`crate::markers::PALETTE`] is best).
    pub colour: [u8; 3],
}

/// Tunables.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    pub layout: MarkerLayout,
    /// Chroma (0..~128) a pixel must show along the fish's colour.
    pub min_chroma: f64,
    /// How far from the fish's colour a pixel's may point (the palette is 48
    /// deg apart at its closest, cyan and blue: two cones of 22 deg do not meet).
    pub hue_tolerance_deg: f64,
    /// Around where a tracked fish should be, how far to look (m).
    pub search_radius_m: f64,
    /// A dot smaller than this fraction of a whole one is not trusted.
    pub min_dot_fraction: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            layout: MarkerLayout::default(),
            min_chroma: 22.0,
            hue_tolerance_deg: 22.0,
            search_radius_m: 0.2,
            min_dot_fraction: 0.7,
        }
    }
}

/// What the tracker made of one fish in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Seen {
    Found {
        id: FishId,
        x_m: f64,
        y_m: f64,
        heading_deg: f64,
        /// 0..1: how well the dots matched a whole, unblurred pair.
        quality: f64,
    },
    /// Not found: hidden, out of view, or its dots not whole.
    Lost { id: FishId, frames: u32 },
}

struct Track {
    fish: FishMarkers,
    /// The colour's chroma direction (unit) and the cone's half-angle tangent.
    dir: [f64; 2],
    last: Option<(f64, [f64; 2])>,
    velocity: [f64; 2],
    misses: u32,
}

/// A blob's sums, in chroma-plane pixels.
#[derive(Debug, Clone, Copy, Default)]
struct Blob {
    area: f64,
    w: f64,
    wx: f64,
    wy: f64,
}

pub struct Tracker {
    model: CameraModel,
    config: TrackerConfig,
    tracks: Vec<Track>,
    // Scratch, reused frame to frame.
    labels: Vec<u32>,
    weights: Vec<f32>,
    parent: Vec<u32>,
}

impl Tracker {
    pub fn new(
        model: CameraModel,
        fish: &[FishMarkers],
        config: TrackerConfig,
    ) -> Result<Self, String> {
        config.layout.validate()?;
        if !(config.min_chroma > 0.0
            && config.hue_tolerance_deg > 0.0
            && config.hue_tolerance_deg < 60.0)
        {
            return Err(format!(
                "min_chroma {} and hue_tolerance_deg {} must be positive (the tolerance under 60 deg)",
                config.min_chroma, config.hue_tolerance_deg
            ));
        }
        let tracks = fish
            .iter()
            .map(|&f| {
                let c = chroma(f.colour);
                let n = c[0].hypot(c[1]);
                if n < 2.0 * config.min_chroma {
                    return Err(format!(
                        "fish {}: colour {:?} is too grey to be told from the water (chroma {n:.0}, needs {:.0})",
                        f.id,
                        f.colour,
                        2.0 * config.min_chroma
                    ));
                }
                Ok(Track {
                    fish: f,
                    dir: [c[0] / n, c[1] / n],
                    last: None,
                    velocity: [0.0; 2],
                    misses: 0,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        // Identity is colour: two fish whose colours the tolerance cannot
        // tell apart would be one fish to the tracker.
        let min_cos = (2.0 * config.hue_tolerance_deg).to_radians().cos();
        for (i, a) in tracks.iter().enumerate() {
            for b in &tracks[i + 1..] {
                if a.fish.id == b.fish.id {
                    return Err(format!("fish {} is listed twice", a.fish.id));
                }
                if a.dir[0] * b.dir[0] + a.dir[1] * b.dir[1] > min_cos {
                    return Err(format!(
                        "fish {} and fish {} wear colours the tracker cannot tell apart ({:?} and {:?}): one colour per fish, at most {} fish per camera",
                        a.fish.id,
                        b.fish.id,
                        a.fish.colour,
                        b.fish.colour,
                        crate::PALETTE.len()
                    ));
                }
            }
        }
        Ok(Self {
            model,
            config,
            tracks,
            labels: Vec::new(),
            weights: Vec::new(),
            parent: Vec::new(),
        })
    }

    pub fn model(&self) -> &CameraModel {
        &self.model
    }

    /// Find every fish in `frame`, taken at `t_s`.
    pub fn track(&mut self, frame: &Frame, t_s: f64) -> Result<Vec<Seen>, String> {
        if frame.width != self.model.width as usize || frame.height != self.model.height as usize {
            return Err(format!(
                "frame is {} x {} px, the calibration is for {} x {}",
                frame.width, frame.height, self.model.width, self.model.height
            ));
        }
        let (cw, ch) = frame.chroma_size();
        if frame.u.len() < cw * ch || frame.v.len() < cw * ch {
            return Err(format!(
                "frame's chroma planes are short: {} of {} samples",
                frame.u.len(),
                cw * ch
            ));
        }
        let mut out = Vec::with_capacity(self.tracks.len());
        for k in 0..self.tracks.len() {
            let found = self.find(frame, k, t_s);
            let t = &mut self.tracks[k];
            match found {
                Some((o, heading, quality)) => {
                    if let Some((t0, p0)) = t.last {
                        let dt = t_s - t0;
                        if dt > 1e-3 && dt < 1.0 {
                            t.velocity = [(o[0] - p0[0]) / dt, (o[1] - p0[1]) / dt];
                        }
                    }
                    t.last = Some((t_s, o));
                    t.misses = 0;
                    out.push(Seen::Found {
                        id: t.fish.id,
                        x_m: o[0],
                        y_m: o[1],
                        heading_deg: heading,
                        quality,
                    });
                }
                None => {
                    t.misses = t.misses.saturating_add(1);
                    out.push(Seen::Lost {
                        id: t.fish.id,
                        frames: t.misses,
                    });
                }
            }
        }
        Ok(out)
    }

    /// O', heading (deg) and quality of fish `k`, if its dots are found.
    fn find(&mut self, frame: &Frame, k: usize, t_s: f64) -> Option<([f64; 2], f64, f64)> {
        let (cw, ch) = frame.chroma_size();
        let scale = f64::from(1u32 << frame.chroma_shift);
        let t = &self.tracks[k];
        // The window: around the predicted position if recently seen.
        let window = match t.last {
            Some((t0, p)) if t.misses < 3 => {
                let dt = (t_s - t0).clamp(0.0, 0.5);
                let guess = [p[0] + t.velocity[0] * dt, p[1] + t.velocity[1] * dt];
                let c = self.model.tank_to_px(guess);
                let px_m = self.model.mm_per_px(guess) / 1000.0;
                let r = (self.config.search_radius_m / px_m) / scale;
                let (x, y) = (c[0] / scale, c[1] / scale);
                let x0 = (x - r).floor().max(0.0) as usize;
                let y0 = (y - r).floor().max(0.0) as usize;
                let x1 = ((x + r).ceil().max(0.0) as usize).min(cw);
                let y1 = ((y + r).ceil().max(0.0) as usize).min(ch);
                (x0 < x1 && y0 < y1).then_some((x0, y0, x1, y1))?
            }
            _ => (0, 0, cw, ch),
        };
        let blobs = self.blobs(frame, k, window);
        let l = self.config.layout;
        // Expected dot areas in chroma pixels, at the window's scale.
        let centre_px = [
            (0.5 * (window.0 + window.2) as f64) * scale,
            (0.5 * (window.1 + window.3) as f64) * scale,
        ];
        let px_m = self.model.mm_per_px(self.model.px_to_tank(centre_px)) / 1000.0 * scale;
        let area = |d: f64| std::f64::consts::PI * 0.25 * d * d / (px_m * px_m);
        let (front_area, rear_area) = (area(l.front_diameter_m), area(l.rear_diameter_m));
        let min = self.config.min_dot_fraction;
        let to_tank = |b: &Blob| {
            let c = [(b.wx / b.w + 0.5) * scale, (b.wy / b.w + 0.5) * scale];
            self.model.px_to_tank(c)
        };
        let mut best: Option<(f64, [f64; 2], f64, f64)> = None;
        for (i, a) in blobs.iter().enumerate() {
            if a.area < min * front_area {
                continue;
            }
            for (j, b) in blobs.iter().enumerate() {
                if i == j || b.area < min * rear_area || b.area >= a.area {
                    continue;
                }
                let (fa, rb) = (to_tank(a), to_tank(b));
                let sep = (fa[0] - rb[0]).hypot(fa[1] - rb[1]);
                let sep_err = (sep - l.separation_m()).abs() / l.separation_m();
                if sep_err > 0.2 {
                    continue;
                }
                let fit = |got: f64, want: f64| (got / want).min(want / got);
                let quality = (-(sep_err / 0.08).powi(2)).exp()
                    * fit(a.area, front_area).min(fit(b.area, rear_area));
                if best.is_none_or(|b| quality > b.0) {
                    let dir = [(fa[0] - rb[0]) / sep, (fa[1] - rb[1]) / sep];
                    let o = [
                        0.5 * (fa[0] - l.front_ahead_m * dir[0] + rb[0] - l.rear_ahead_m * dir[0]),
                        0.5 * (fa[1] - l.front_ahead_m * dir[1] + rb[1] - l.rear_ahead_m * dir[1]),
                    ];
                    best = Some((quality, o, dir[1].atan2(dir[0]).to_degrees(), sep));
                }
            }
        }
        best.map(|(q, o, h, _)| (o, h, q.clamp(0.0, 1.0)))
    }

    /// The blobs of fish `k`'s colour within `window` of the chroma plane.
    fn blobs(
        &mut self,
        frame: &Frame,
        k: usize,
        (x0, y0, x1, y1): (usize, usize, usize, usize),
    ) -> Vec<Blob> {
        let (cw, _) = frame.chroma_size();
        let dir = self.tracks[k].dir;
        let min = self.config.min_chroma;
        let tan = self.config.hue_tolerance_deg.to_radians().tan();
        let (w, h) = (x1 - x0, y1 - y0);
        self.labels.clear();
        self.labels.resize(w * h, 0);
        self.weights.clear();
        self.weights.resize(w * h, 0.0);
        self.parent.clear();
        self.parent.push(0);
        fn root(parent: &mut [u32], mut a: u32) -> u32 {
            while parent[a as usize] != a {
                parent[a as usize] = parent[parent[a as usize] as usize];
                a = parent[a as usize];
            }
            a
        }
        for y in 0..h {
            let row = (y0 + y) * cw + x0;
            for x in 0..w {
                let du = f64::from(frame.u[row + x]) - 128.0;
                let dv = f64::from(frame.v[row + x]) - 128.0;
                let along = du * dir[0] + dv * dir[1];
                if along <= min || (du * dir[1] - dv * dir[0]).abs() > along * tan {
                    continue;
                }
                let i = y * w + x;
                self.weights[i] = along as f32;
                let left = if x > 0 { self.labels[i - 1] } else { 0 };
                let up = if y > 0 { self.labels[i - w] } else { 0 };
                self.labels[i] = match (left, up) {
                    (0, 0) => {
                        let n = self.parent.len() as u32;
                        self.parent.push(n);
                        n
                    }
                    (a, 0) | (0, a) => a,
                    (a, b) => {
                        let (ra, rb) = (root(&mut self.parent, a), root(&mut self.parent, b));
                        if ra != rb {
                            self.parent[ra.max(rb) as usize] = ra.min(rb);
                        }
                        ra.min(rb)
                    }
                };
            }
        }
        let mut sums = vec![Blob::default(); self.parent.len()];
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let l = self.labels[i];
                if l == 0 {
                    continue;
                }
                let r = root(&mut self.parent, l) as usize;
                let wt = f64::from(self.weights[i]);
                let b = &mut sums[r];
                b.area += 1.0;
                b.w += wt;
                b.wx += wt * (x0 + x) as f64;
                b.wy += wt * (y0 + y) as f64;
            }
        }
        let mut blobs: Vec<Blob> = sums.into_iter().filter(|b| b.area >= 2.0).collect();
        blobs.sort_by(|a, b| b.area.total_cmp(&a.area));
        blobs.truncate(8);
        blobs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PALETTE;

    fn camera() -> CameraModel {
        CameraModel::overhead(640, 360, [2.0, 1.0], 0.9, 0.0, 0.0, 0.0).unwrap()
    }

    fn fish(id: u8, colour: [u8; 3]) -> FishMarkers {
        FishMarkers {
            id: FishId::new(id).unwrap(),
            colour,
        }
    }

    #[test]
    fn fish_the_tracker_could_confuse_are_refused_by_name() {
        let red = PALETTE[0].1;
        let e = Tracker::new(
            camera(),
            &[fish(1, red), fish(7, red)],
            TrackerConfig::default(),
        )
        .err()
        .unwrap();
        assert!(e.contains("fish 1 and fish 7 wear colours"), "{e}");
        let e = Tracker::new(
            camera(),
            &[fish(2, [120, 120, 125])],
            TrackerConfig::default(),
        )
        .err()
        .unwrap();
        assert!(e.contains("too grey"), "{e}");
        let e = Tracker::new(
            camera(),
            &[fish(3, red), fish(3, PALETTE[2].1)],
            TrackerConfig::default(),
        )
        .err()
        .unwrap();
        assert!(e.contains("listed twice"), "{e}");
        let all: Vec<_> = PALETTE
            .iter()
            .enumerate()
            .map(|(i, p)| fish(i as u8 + 1, p.1))
            .collect();
        assert!(Tracker::new(camera(), &all, TrackerConfig::default()).is_ok());
    }

    #[test]
    fn a_frame_of_the_wrong_size_or_an_empty_one_is_named_not_a_panic() {
        let mut t =
            Tracker::new(camera(), &[fish(1, PALETTE[0].1)], TrackerConfig::default()).unwrap();
        let f = Frame {
            width: 10,
            height: 10,
            y: vec![],
            u: vec![],
            v: vec![],
            chroma_shift: 0,
            t_s: None,
        };
        assert!(t.track(&f, 0.0).unwrap_err().contains("10 x 10 px"));
        let f = Frame {
            width: 640,
            height: 360,
            y: vec![0; 10],
            u: vec![128; 10],
            v: vec![128; 10],
            chroma_shift: 0,
            t_s: None,
        };
        assert!(t.track(&f, 0.0).unwrap_err().contains("short"));
        // A grey frame: nothing found, lost.
        let n = 640 * 360;
        let f = Frame {
            width: 640,
            height: 360,
            y: vec![90; n],
            u: vec![128; n],
            v: vec![128; n],
            chroma_shift: 0,
            t_s: None,
        };
        assert!(matches!(
            t.track(&f, 0.0).unwrap()[0],
            Seen::Lost { frames: 1, .. }
        ));
    }
}
