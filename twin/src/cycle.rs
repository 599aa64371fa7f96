//! Per-cycle swimming figures from the midline: the trailing edge's peak-to-peak
//! excursion and the speed of the body wave, both across and along the mean path
//! of one flapping cycle.
//!
//! The mean path of a cycle is the straight line from where O' was at the
//! cycle's start to where it is at its end, travelled at constant speed. Both
//! ends are at the same phase of the flap, so the head's yaw (which swings the
//! instantaneous heading by tens of degrees at 3 Hz) does not tilt it; a smoothed
//! heading does, and its wobble would move a point 0.2 m behind O' by
//! centimetres. Used live by [`crate::Twin`] and over whole runs by
//! [`crate::experiments::swim`], so both report the same quantities.

use serde::{Deserialize, Serialize};

/// One sample of a cycle, tank frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct CycleSample {
    pub t_s: f64,
    /// O' (the head / active body plate).
    pub head_m: [f64; 2],
    /// The tail base O (joint N of the active body).
    pub base_m: [f64; 2],
    /// The trailing edge.
    pub trailing_edge_m: [f64; 2],
}

/// What one cycle of samples gives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleFigures {
    /// Distance O' travelled over the cycle, over its duration.
    pub speed_m_s: f64,
    /// Peak-to-peak lateral excursion of the trailing edge across the mean path.
    pub tail_amplitude_pp_m: f64,
    /// Phase speed of the wave from the tail base to the trailing edge: their
    /// mean distance along the path over the lag of the trailing edge's first
    /// harmonic behind the base's. 0 when there is no wave to measure.
    pub body_wave_speed_m_s: f64,
}

/// Figures of `cycles` whole cycles: `samples` from the first cycle's start to
/// the last one's end (first and last sample at the same phase). None for fewer
/// than 3 samples or no time.
pub fn figures(samples: &[CycleSample], cycles: u32) -> Option<CycleFigures> {
    let (first, last) = (samples.first()?, samples.last()?);
    let period = last.t_s - first.t_s;
    if samples.len() < 3 || period.is_nan() || period <= 0.0 {
        return None;
    }
    let d = [
        last.head_m[0] - first.head_m[0],
        last.head_m[1] - first.head_m[1],
    ];
    let dist = d[0].hypot(d[1]);
    let dir = if dist > 1e-9 {
        [d[0] / dist, d[1] / dist]
    } else {
        [1.0, 0.0]
    };
    // (lateral, along) offset of `p` at time t from the point on the mean path.
    let offset = |t: f64, p: [f64; 2]| {
        let f = (t - first.t_s) / period;
        let rel = [
            p[0] - first.head_m[0] - f * d[0],
            p[1] - first.head_m[1] - f * d[1],
        ];
        [
            rel[0] * -dir[1] + rel[1] * dir[0],
            rel[0] * dir[0] + rel[1] * dir[1],
        ]
    };
    let w = 2.0 * std::f64::consts::PI * f64::from(cycles.max(1)) / period;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut base_bin, mut te_bin) = ([0.0; 2], [0.0; 2]);
    let mut along = 0.0;
    // The first and last samples are the same phase: count it once.
    for s in &samples[1..] {
        let te = offset(s.t_s, s.trailing_edge_m);
        let base = offset(s.t_s, s.base_m);
        lo = lo.min(te[0]);
        hi = hi.max(te[0]);
        let (sn, cs) = (w * (s.t_s - first.t_s)).sin_cos();
        base_bin[0] += base[0] * cs;
        base_bin[1] += base[0] * sn;
        te_bin[0] += te[0] * cs;
        te_bin[1] += te[0] * sn;
        along += base[1] - te[1];
    }
    let te0 = offset(first.t_s, first.trailing_edge_m)[0];
    lo = lo.min(te0);
    hi = hi.max(te0);
    along /= (samples.len() - 1) as f64;
    Some(CycleFigures {
        speed_m_s: dist / period,
        tail_amplitude_pp_m: hi - lo,
        body_wave_speed_m_s: wave_speed(base_bin, te_bin, along, w),
    })
}

/// V = w ds / lag, the lag wrapped to (-pi, pi]: the trailing edge lags the base
/// by less than half a cycle on any tail shorter than half a body wavelength.
fn wave_speed(base: [f64; 2], te: [f64; 2], along_m: f64, w: f64) -> f64 {
    if base[0].hypot(base[1]) == 0.0 || te[0].hypot(te[1]) == 0.0 {
        return 0.0;
    }
    let pi = std::f64::consts::PI;
    let mut lag = te[1].atan2(te[0]) - base[1].atan2(base[0]);
    if lag > pi {
        lag -= 2.0 * pi;
    } else if lag <= -pi {
        lag += 2.0 * pi;
    }
    if lag.abs() < 1e-6 {
        0.0
    } else {
        w * along_m / lag
    }
}

/// Lighthill's small-amplitude elongated-body Froude efficiency (1 + U/V) / 2 for
/// a body wave of speed V swimming at U, within 0..=1; 0 without a wave.
pub fn elongated_body_efficiency(speed_m_s: f64, wave_speed_m_s: f64) -> f64 {
    if speed_m_s > 1e-3 && wave_speed_m_s != 0.0 {
        (0.5 * (1.0 + speed_m_s / wave_speed_m_s)).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A travelling wave h = a sin(w t - k s) (s: distance behind the head) on a
    /// body swimming along +x at U: the figures must give back a, V = w / k.
    fn wave(u: f64, v: f64, a: f64, f: f64, n: usize) -> Vec<CycleSample> {
        let w = 2.0 * std::f64::consts::PI * f;
        let k = w / v;
        (0..=n)
            .map(|i| {
                let t = i as f64 / (n as f64 * f);
                let at = |s: f64| [u * t - s, a * (s / 0.2) * (w * t - k * s).sin()];
                CycleSample {
                    t_s: t,
                    head_m: [u * t, 0.0],
                    base_m: at(0.08),
                    trailing_edge_m: at(0.19),
                }
            })
            .collect()
    }

    #[test]
    fn a_travelling_wave_gives_back_its_speed_and_amplitude() {
        let fig = figures(&wave(0.6, 0.9, 0.05, 3.0, 200), 1).unwrap();
        assert!((fig.speed_m_s - 0.6).abs() < 1e-12, "{fig:?}");
        assert!((fig.body_wave_speed_m_s - 0.9).abs() < 1e-3, "{fig:?}");
        let want = 2.0 * 0.05 * 0.19 / 0.2;
        assert!(
            (fig.tail_amplitude_pp_m - want).abs() < 1e-3 * want,
            "{fig:?}"
        );
        // Lighthill: (1 + U/V) / 2 = (1 + 2/3) / 2.
        let eta = elongated_body_efficiency(fig.speed_m_s, fig.body_wave_speed_m_s);
        assert!((eta - 5.0 / 6.0).abs() < 1e-3, "{eta}");
    }

    #[test]
    fn a_tilted_path_changes_nothing() {
        let rot = |p: [f64; 2]| {
            let (s, c) = 0.7f64.sin_cos();
            [c * p[0] - s * p[1] + 1.0, s * p[0] + c * p[1] - 2.0]
        };
        let tilted: Vec<CycleSample> = wave(0.6, 0.9, 0.05, 3.0, 200)
            .into_iter()
            .map(|s| CycleSample {
                t_s: s.t_s,
                head_m: rot(s.head_m),
                base_m: rot(s.base_m),
                trailing_edge_m: rot(s.trailing_edge_m),
            })
            .collect();
        let a = figures(&wave(0.6, 0.9, 0.05, 3.0, 200), 1).unwrap();
        let b = figures(&tilted, 1).unwrap();
        assert!((a.body_wave_speed_m_s - b.body_wave_speed_m_s).abs() < 1e-9);
        assert!((a.tail_amplitude_pp_m - b.tail_amplitude_pp_m).abs() < 1e-9);
    }

    #[test]
    fn no_motion_no_wave_and_too_few_samples_are_not_figures() {
        assert!(figures(&[], 1).is_none());
        let still = CycleSample {
            t_s: 0.0,
            head_m: [0.0; 2],
            base_m: [-0.08, 0.0],
            trailing_edge_m: [-0.19, 0.0],
        };
        let samples: Vec<CycleSample> = (0..10)
            .map(|i| CycleSample {
                t_s: f64::from(i) * 0.1,
                ..still
            })
            .collect();
        let fig = figures(&samples, 1).unwrap();
        assert_eq!(fig.body_wave_speed_m_s, 0.0);
        assert_eq!(fig.tail_amplitude_pp_m, 0.0);
        assert_eq!(elongated_body_efficiency(0.0, 0.0), 0.0);
    }
}
