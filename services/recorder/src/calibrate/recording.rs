//! One fish's recorded session, as calibration needs it: the servo samples it
//! commanded (one per tick), where the overhead tracker saw it, when each tick
//! happened on the tracker's clock, and the parameters and tank the session
//! ran with.

use std::collections::BTreeMap;
use std::path::PathBuf;

use shoal_proto::messages::{ObservedPose, ServoBatch};
use shoal_proto::stats::percentile;
use shoal_proto::{FishId, Keys, Tank, Topic};
use shoal_twin::FishParams;

use crate::read::{for_each_message, ReadError};

/// Estimated age of a batch's last sample when the recorder logs it: the
/// twin service's own figure (`TwinConfig::link_delay_s`), so calibration
/// pairs samples with observations as the live twin does.
pub const LINK_DELAY_S: f64 = shoal_proto::wire::REPORT_DELAY_S;

/// Ticks missing between two batches longer than this end the recording's
/// usable part: the fish was not heard for seconds (out of range, rebooted).
const MAX_GAP_S: f64 = 2.0;

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error(
        "fish {fish}: no servo samples in the log (is it the right fish, and the right key root?)"
    )]
    NoSamples { fish: FishId },
    #[error("fish {fish}: {count} observed poses in the log while it was heard; calibration needs a tracker (at least {need})")]
    TooFewObservations {
        fish: FishId,
        count: usize,
        need: usize,
    },
}

/// A pose the tracker saw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// UNIX seconds (the tracker's clock).
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
}

/// One fish's session.
#[derive(Debug, Clone)]
pub struct Recording {
    pub fish: FishId,
    /// Seconds between two servo samples.
    pub period_s: f64,
    /// The commanded servo angle of every tick from the first logged one, in
    /// order; ticks whose telemetry was lost hold the previous angle.
    pub servo_deg: Vec<f64>,
    /// How many of them were lost on the air and held.
    pub held_ticks: u64,
    /// Wall time (UNIX s) of the first sample, from the batches' arrival
    /// times: the earliest arrivals (the 10th percentile of each batch's
    /// implied start) less the link delay. A residual offset is fitted.
    pub start_wall_s: f64,
    /// The tracker's poses while the fish was heard, in time order.
    pub observations: Vec<Observation>,
    /// The parameters the twin service ran with (its `twin/params`), or the
    /// defaults; and which.
    pub params: FishParams,
    pub params_from: &'static str,
    /// The tank the missions service published (`config/tank`), if logged.
    pub tank: Option<Tank>,
}

impl Recording {
    /// Seconds of fish time the recording covers.
    pub fn duration_s(&self) -> f64 {
        self.servo_deg.len() as f64 * self.period_s
    }
}

/// Read `fish`'s session from the log files, in order.
pub fn load(files: &[PathBuf], keys: &Keys, fish: FishId) -> Result<Recording, RecordingError> {
    let mut batches: Vec<(f64, ServoBatch)> = Vec::new();
    let mut observations = Vec::new();
    let mut params = None;
    let mut tank = None;
    for f in files {
        // A file cut by a crash still gives everything before the cut.
        let _cut = for_each_message(f, |m| {
            let topic = m.channel.topic.as_str();
            match keys.parse_fish_key(topic) {
                Some((id, Topic::Servo)) if id == fish => {
                    if let Ok(b) = serde_json::from_slice::<ServoBatch>(&m.data) {
                        batches.push((m.log_time as f64 * 1e-9, b));
                    }
                }
                Some((id, Topic::Observed)) if id == fish => {
                    if let Ok(o) = serde_json::from_slice::<ObservedPose>(&m.data) {
                        if [o.t_s, o.x_m, o.y_m, o.heading_deg]
                            .iter()
                            .all(|v| v.is_finite())
                        {
                            observations.push(Observation {
                                t_s: o.t_s,
                                x_m: o.x_m,
                                y_m: o.y_m,
                                heading_deg: o.heading_deg,
                            });
                        }
                    }
                }
                _ => {
                    if keys.parse_twin_params(topic) == Some(fish) && params.is_none() {
                        params = serde_json::from_slice::<FishParams>(&m.data).ok();
                    } else if topic == keys.config_tank() && tank.is_none() {
                        tank = serde_json::from_slice::<Tank>(&m.data).ok();
                    }
                }
            }
        })?;
    }
    let (servo_deg, held_ticks, period_s, mut starts) = samples(&batches);
    if servo_deg.is_empty() {
        return Err(RecordingError::NoSamples { fish });
    }
    let start_wall_s = percentile(&mut starts, 0.1) - LINK_DELAY_S;
    let end_wall_s = start_wall_s + servo_deg.len() as f64 * period_s;
    observations.retain(|o| o.t_s >= start_wall_s && o.t_s <= end_wall_s);
    observations.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    const NEED: usize = 100;
    if observations.len() < NEED {
        return Err(RecordingError::TooFewObservations {
            fish,
            count: observations.len(),
            need: NEED,
        });
    }
    let (params, params_from) = match params {
        Some(p) => (p, "the logged twin/params"),
        None => (
            FishParams::default(),
            "the defaults: no twin/params in the log",
        ),
    };
    Ok(Recording {
        fish,
        period_s,
        servo_deg,
        held_ticks,
        start_wall_s,
        observations,
        params,
        params_from,
        tank,
    })
}

/// The batches laid out tick by tick from the first: the angles, how many
/// ticks were held, the period, and each batch's implied wall time of the
/// first tick (its arrival less its samples' duration).
fn samples(batches: &[(f64, ServoBatch)]) -> (Vec<f64>, u64, f64, Vec<f64>) {
    let mut by_tick: BTreeMap<u64, f64> = BTreeMap::new();
    let mut period_s = 0.02;
    let Some(first) = batches.iter().map(|(_, b)| b.first_tick).min() else {
        return (Vec::new(), 0, period_s, Vec::new());
    };
    for (_, b) in batches {
        if b.period_s > 0.0 && b.period_s <= 1.0 {
            period_s = b.period_s;
        }
        for (i, &s) in b.servo_deg.iter().enumerate() {
            if (-180.0..=180.0).contains(&s) {
                by_tick.insert(b.first_tick + i as u64, s);
            }
        }
    }
    // Tick by tick, holding across lost ticks, up to the first long silence.
    let max_gap = (MAX_GAP_S / period_s) as u64;
    let mut out = Vec::new();
    let mut held = 0u64;
    let mut next = first;
    for (&tick, &s) in &by_tick {
        let gap = tick - next;
        if gap > max_gap {
            break;
        }
        let hold = out.last().copied().unwrap_or(s);
        out.extend(std::iter::repeat_n(hold, gap as usize));
        held += gap;
        out.push(s);
        next = tick + 1;
    }
    let end = first + out.len() as u64;
    let starts = batches
        .iter()
        .filter(|(_, b)| !b.servo_deg.is_empty() && b.first_tick >= first)
        .filter_map(|(arrived, b)| {
            let last = b.first_tick + b.servo_deg.len() as u64 - 1;
            (last < end).then(|| arrived - (last - first) as f64 * period_s)
        })
        .collect();
    (out, held, period_s, starts)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(first_tick: u64, n: usize, angle: f64) -> ServoBatch {
        ServoBatch {
            fish: FishId::new(1).unwrap(),
            first_tick,
            period_s: 0.02,
            servo_deg: vec![angle; n],
            gap_ticks: 0,
        }
    }

    #[test]
    fn lost_ticks_are_held_and_a_long_silence_ends_the_recording() {
        let batches = vec![
            (10.0, batch(100, 5, 1.0)),
            (10.2, batch(110, 5, 2.0)),  // 105..110 lost: held at 1.0
            (99.0, batch(1000, 5, 3.0)), // 18 s later: not used
        ];
        let (deg, held, period, starts) = samples(&batches);
        assert_eq!(period, 0.02);
        assert_eq!(deg.len(), 15);
        assert_eq!(held, 5);
        assert_eq!(&deg[4..11], &[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.0]);
        // Batch 1's last tick 104 arrived at 10.0: tick 100 at 9.92.
        assert!((starts[0] - 9.92).abs() < 1e-9, "{starts:?}");
        assert_eq!(starts.len(), 2);
    }

    #[test]
    fn out_of_range_angles_are_not_samples() {
        let mut b = batch(0, 3, 10.0);
        b.servo_deg[1] = f64::NAN;
        let (deg, held, ..) = samples(&[(1.0, b)]);
        assert_eq!(deg, vec![10.0, 10.0, 10.0]);
        assert_eq!(held, 1);
    }
}
