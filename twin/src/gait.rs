//! The gait generator: the one implementation of the tail waveforms, run by the
//! fish firmware (the simulated fish) to command its servo at the servo frame rate,
//! and by the twin to predict what a fish does while its telemetry is missing.
//! The gaits themselves, their waveforms and the hardware's limits are the
//! contract's (shoal-proto's `gait`, re-exported here).
//!
//! Changing gait never makes the servo jump: the old waveform keeps running and is
//! cross-faded into the new one with a smoothstep over a blend time, so position
//! and velocity stay continuous. The failsafe is "stop, with a blend".
//!
//! Outputs are quantised to [`SERVO_RESOLUTION_DEG`], the resolution of the servo
//! angle on the radio, so the firmware and the twin's prediction produce the very
//! same numbers.

use serde::{Deserialize, Serialize};

pub use shoal_proto::gait::{
    Gait, GaitError, TurnDirection, MAX_FREQUENCY_HZ, MAX_PHI_DEG, SERVO_RATE_HZ,
    SERVO_RESOLUTION_DEG, SERVO_STEPS_PER_DEG,
};

use crate::params::ActiveBodyParams;
use crate::reel;

/// Cross-fade time used by [`GaitGenerator::set`].
pub const DEFAULT_BLEND_S: f64 = 0.3;

/// The servo angle that bends `body` by [`MAX_PHI_DEG`] (eq. 4): the limit
/// [`Gait::validate`] holds a raw servo command to.
pub fn max_servo_deg(body: &ActiveBodyParams) -> f64 {
    reel::servo_deg_from_phi_deg(body, MAX_PHI_DEG)
}

/// The servo angle (deg, not quantised) `gait` asks for `t_s` into it.
fn servo_deg_at(gait: &Gait, body: &ActiveBodyParams, t_s: f64) -> f64 {
    match (gait, gait.phi_deg_at(t_s)) {
        (Gait::Servo { servo_deg }, _) => *servo_deg,
        (_, Some(phi)) => reel::servo_deg_from_phi_deg(body, phi),
        (_, None) => 0.0,
    }
}

/// A gait and the servo tick it started on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
struct Segment {
    gait: Gait,
    start_tick: u64,
}

/// Produces one quantised servo angle per servo frame. Deterministic: it counts
/// ticks, it never reads a clock. Serialisable, so a twin can carry it in its state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct GaitGenerator {
    /// Geometry for eq. (4).
    body: ActiveBodyParams,
    /// Seconds between servo frames.
    period_s: f64,
    /// Index of the next sample to produce.
    tick: u64,
    /// The gait being faded in (or running alone once the blend is over).
    current: Segment,
    /// The gait being faded out, while a blend lasts.
    previous: Option<Segment>,
    /// Length of the running blend, in ticks.
    blend_ticks: u64,
    /// Last output before quantisation, the start point if a blend is interrupted.
    last_servo_deg: f64,
}

impl GaitGenerator {
    /// A generator at rest (tail straight) at tick 0, at [`SERVO_RATE_HZ`].
    pub fn new(body: ActiveBodyParams) -> Self {
        Self::with_period(body, 1.0 / f64::from(SERVO_RATE_HZ))
    }

    pub fn with_period(body: ActiveBodyParams, period_s: f64) -> Self {
        Self {
            body,
            period_s,
            tick: 0,
            current: Segment {
                gait: Gait::Stop,
                start_tick: 0,
            },
            previous: None,
            blend_ticks: 0,
            last_servo_deg: 0.0,
        }
    }

    /// Switch gait from the next sample on, cross-fading over [`DEFAULT_BLEND_S`].
    /// The caller validates the gait first ([`Gait::validate`]).
    pub fn set(&mut self, gait: Gait) {
        self.set_with_blend(gait, DEFAULT_BLEND_S);
    }

    /// Switch gait, cross-fading over `blend_s` seconds (0 switches at once).
    pub fn set_with_blend(&mut self, gait: Gait, blend_s: f64) {
        let blend_ticks = (blend_s.max(0.0) / self.period_s).round() as u64;
        // If a blend is still running, fade out from where the output is now
        // rather than nesting blends.
        let outgoing = if self.is_blending() {
            Segment {
                gait: Gait::Servo {
                    servo_deg: self.last_servo_deg,
                },
                start_tick: self.tick,
            }
        } else {
            self.current
        };
        self.previous = Some(outgoing);
        self.current = Segment {
            gait,
            start_tick: self.tick,
        };
        self.blend_ticks = blend_ticks;
    }

    /// The servo angle (deg, quantised) for the next tick, and advance.
    pub fn next_servo_deg(&mut self) -> f64 {
        let raw = self.servo_deg_at_tick(self.tick);
        if !self.is_blending() {
            self.previous = None;
        }
        self.last_servo_deg = raw;
        self.tick += 1;
        quantize_servo_deg(raw)
    }

    fn servo_deg_at_tick(&self, tick: u64) -> f64 {
        let eval = |seg: &Segment| {
            let t_s = (tick - seg.start_tick) as f64 * self.period_s;
            servo_deg_at(&seg.gait, &self.body, t_s)
        };
        let new = eval(&self.current);
        match &self.previous {
            Some(old) if self.is_blending() => {
                let x = (tick - self.current.start_tick) as f64 / self.blend_ticks as f64;
                let s = x * x * (3.0 - 2.0 * x);
                (1.0 - s) * eval(old) + s * new
            }
            _ => new,
        }
    }

    /// True while the previous gait is still being faded out.
    pub fn is_blending(&self) -> bool {
        self.previous.is_some() && self.tick - self.current.start_tick < self.blend_ticks
    }

    /// The gait being run (or faded in).
    pub fn gait(&self) -> Gait {
        self.current.gait
    }

    /// Index of the next sample.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Seconds between samples.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Active-body bend (deg) of the last sample produced.
    pub fn phi_deg(&self) -> f64 {
        reel::phi_deg_from_servo_deg(&self.body, quantize_servo_deg(self.last_servo_deg))
    }
}

/// Round a servo angle to the resolution the radio carries.
/// Written as steps / 10 (not steps * 0.1) so it gives the very same f64 as a
/// receiver that divides the integer on the radio by 10.
pub fn quantize_servo_deg(servo_deg: f64) -> f64 {
    (servo_deg * SERVO_STEPS_PER_DEG).round() / SERVO_STEPS_PER_DEG
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(g: &mut GaitGenerator, n: usize) -> Vec<f64> {
        (0..n).map(|_| g.next_servo_deg()).collect()
    }

    #[test]
    fn swim_reaches_the_eq4_servo_amplitude() {
        let body = ActiveBodyParams::default();
        let mut g = GaitGenerator::new(body);
        g.set(Gait::Swim {
            frequency_hz: 1.0,
            amplitude_deg: 30.0,
            bias_deg: 0.0,
        });
        let s = run(&mut g, 200);
        let max = s[50..].iter().cloned().fold(f64::MIN, f64::max);
        // alpha(30 deg) = 14.99 deg; a sample lands on the crest (t = 0.25 s + k).
        assert!((max - 15.0).abs() < 0.051, "max {max}");
    }

    #[test]
    fn changing_gait_never_jumps() {
        let body = ActiveBodyParams::default();
        let mut g = GaitGenerator::new(body);
        g.set(Gait::Swim {
            frequency_hz: 1.0,
            amplitude_deg: 80.0,
            bias_deg: 0.0,
        });
        let mut prev = 0.0;
        for i in 0..500 {
            if i == 37 {
                g.set_with_blend(Gait::Stop, 0.5);
            }
            if i == 45 {
                // interrupt the blend
                g.set(Gait::paper_turn(TurnDirection::Right));
            }
            if i == 300 {
                g.set(Gait::Servo { servo_deg: -20.0 });
            }
            let s = g.next_servo_deg();
            // The swim itself moves the servo by at most 2 pi * 1 Hz * 40 deg * 20 ms
            // = 5.0 deg a sample, the turn's 80 deg beat (40 deg of servo in a
            // 167 ms half cosine) by pi/2 * 40 * 20/167 = 7.5 deg: a switch that
            // jumped would exceed that.
            assert!((s - prev).abs() < 8.0, "jump at {i}: {prev} -> {s}");
            prev = s;
        }
        assert_eq!(prev, -20.0);
    }

    #[test]
    fn stop_blend_reaches_straight_within_the_blend() {
        let body = ActiveBodyParams::default();
        let mut g = GaitGenerator::new(body);
        g.set(Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 60.0,
            bias_deg: 0.0,
        });
        run(&mut g, 113);
        g.set_with_blend(Gait::Stop, 0.5);
        let s = run(&mut g, 26);
        assert_eq!(*s.last().unwrap(), 0.0);
        assert!(!g.is_blending());
    }

    #[test]
    fn turn_beats_fast_and_restores_slowly() {
        let body = ActiveBodyParams::default();
        let mut g = GaitGenerator::with_period(body, 0.001);
        g.set_with_blend(Gait::paper_turn(TurnDirection::Left), 0.0);
        let s = run(&mut g, 708);
        let peak = s.iter().cloned().fold(f64::MIN, f64::max);
        // Quantisation flattens the crest; take the middle of the flat top.
        let first = s.iter().position(|&x| x == peak).unwrap();
        let last = s.iter().rposition(|&x| x == peak).unwrap();
        let peak_at = (first + last) / 2;
        assert!((160..=174).contains(&peak_at), "peak at {peak_at} ms");
        assert!(s[peak_at] > 29.0, "left beats to positive servo angles");
        assert!(s[707].abs() < 0.05);
    }

    #[test]
    fn a_servo_hold_is_limited_to_the_reach_of_eq4() {
        let body = ActiveBodyParams::default();
        let max = max_servo_deg(&body);
        assert!(Gait::Servo { servo_deg: 39.8 }.validate(max).is_ok());
        assert!(Gait::Servo { servo_deg: 45.0 }.validate(max).is_err());
    }

    #[test]
    fn same_commands_same_samples() {
        let body = ActiveBodyParams::default();
        let go = || {
            let mut g = GaitGenerator::new(body);
            g.set(Gait::Swim {
                frequency_hz: 2.5,
                amplitude_deg: 50.0,
                bias_deg: 5.0,
            });
            let mut v = run(&mut g, 77);
            g.set(Gait::paper_turn(TurnDirection::Left));
            v.extend(run(&mut g, 100));
            v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(go(), go());
    }
}
