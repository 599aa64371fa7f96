//! The controllers' tunables.

/// Tunables of the controllers. Defaults were tuned in closed loop against the
/// calibrated twin (see the tests in `turn.rs` and `goto.rs`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlParams {
    /// Turns longer than this start with full-strength cycles back to back.
    pub turn_coarse_above_deg: f64,
    /// A turn has succeeded once settled within this of the target.
    pub turn_tolerance_deg: f64,
    /// Settled: the heading stayed within this band over the window.
    pub settle_band_deg: f64,
    pub settle_window_s: f64,
    /// Longest wait for the fish to settle.
    pub settle_max_s: f64,
    /// Sized beats allowed beyond what the angle needs.
    pub max_beats: u32,
    /// Goto: swim gait, and steering: the bias that swims a path of curvature
    /// 1/m is `goto_bias_deg_m` deg (measured on the calibrated twin at 1.5 Hz:
    /// radius 0.54 m at 25 deg, 0.37 m at 40, 0.17 m at 60; `cargo run -p
    /// shoal-twin --example steering`). The controller steers on the arc through
    /// the target (pure pursuit), curvature 2 sin(error) / distance.
    pub goto_frequency_hz: f64,
    pub goto_amplitude_deg: f64,
    pub goto_bias_deg_m: f64,
    pub goto_max_bias_deg: f64,
    /// Goto: heading error beyond which the fish turns on the spot first.
    pub goto_turn_above_deg: f64,
    /// Goto: arrived within this distance of the point...
    pub goto_arrive_m: f64,
    /// ...or on passing its closest point within this distance (its
    /// tightest steady turn has a radius of ~0.17 m, so a point beside the
    /// fish's path is passed, not hit; circling back takes ~25 s slowed)...
    pub goto_pass_m: f64,
    /// ...and slower than this (over the last second): a fish that passes
    /// the point faster comes round again. What "slowed down" means: a
    /// third of the goto's cruising speed (0.18 m/s). Arrived, the fish
    /// still coasts on, ~0.3 m on the twin (its drag is quadratic: from
    /// 0.07 m/s it takes ~10 s to fall below 0.02 m/s).
    pub goto_arrived_below_m_s: f64,
    /// Goto: the speed it arrives at. The approach slows the fish on a glide
    /// profile, v(d) = this x exp((d - goto_arrive_m) / goto_glide_m), so it
    /// swims (and steers) all the way in and reaches the point this slow.
    pub goto_arrive_speed_m_s: f64,
    /// Goto: how far the twin glides while its speed falls by a factor e (its
    /// drag is quadratic: a glide from v to v' is ln(v / v') x this).
    pub goto_glide_m: f64,
    /// Goto: steady speed per hertz at `goto_amplitude_deg` (calibrated
    /// twin at 40 deg: 0.5 Hz 0.056 m/s, 1 Hz 0.105, 1.5 Hz 0.179), to
    /// choose the frequency that swims the profile's speed. It slows by
    /// frequency, not amplitude: the amplitude is what steers (a biased
    /// swim's radius is 0.29 m at 40 deg amplitude, 0.48 m at 10).
    pub goto_speed_per_hz_m_s: f64,
    /// Goto: the least frequency it swims at on the approach (0.3 Hz at
    /// 40 deg holds ~0.035 m/s).
    pub goto_min_frequency_hz: f64,
    /// Goto: the frequency is the one for the profile's speed this much
    /// nearer the point: a fish takes ~0.2 m to reach a new frequency's
    /// speed, so one that starts near its point from rest would otherwise
    /// still be speeding up when it gets there.
    pub goto_profile_lead_m: f64,
    /// Goto: faster than this, steer on the course over the ground (the last
    /// second's displacement), not the heading.
    pub goto_course_above_m_s: f64,
    /// Goto: do not resend a steering change smaller than this (radio airtime).
    pub goto_bias_step_deg: f64,
    /// Goto: at most one steering change per this period. Each new gait restarts
    /// the stroke's blend, so steering faster than a stroke stalls the fish.
    pub goto_steer_period_s: f64,
    /// Goto: closer than this, never turn on the spot (the bearing swings
    /// wildly), and steer at most `goto_near_max_bias_deg`: the fish is
    /// slow there, and a bent tail then yaws it on the spot rather than
    /// curving its path; swerving onto the point at the last moment also
    /// sends its coast (above) off sideways, towards a wall.
    pub goto_near_m: f64,
    pub goto_near_max_bias_deg: f64,
    /// Goto: a fish slower than this whose heading is more than
    /// `goto_line_up_above_deg` (and at most `goto_turn_above_deg`) off the
    /// point's bearing lines up first with the turn controller's sized
    /// beats, each from a settled fish. The approach slows the fish, and a
    /// slow tail barely steers (a biased swim's radius is 0.29 m at 40 deg
    /// and 1.5 Hz, wider slower), so a fish that starts off the line passes
    /// the point wide and circles. Facing further away it turns as before.
    pub goto_line_up_below_m_s: f64,
    pub goto_line_up_above_deg: f64,
    /// Goto: at most this many line-up turns (then it only steers).
    pub goto_max_line_ups: u32,
    /// Goto: a turn cycle travels ~0.3 m while it turns 40 deg, so a fish that
    /// turns with the target closer than this orbits it. Facing away from a
    /// target this close, it swims straight on to open the distance, then turns.
    pub goto_turn_room_m: f64,
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            turn_coarse_above_deg: 90.0,
            turn_tolerance_deg: 5.0,
            settle_band_deg: 4.0,
            settle_window_s: 0.3,
            settle_max_s: 1.2,
            max_beats: 5,
            goto_frequency_hz: 1.5,
            goto_amplitude_deg: 40.0,
            goto_bias_deg_m: 14.0,
            goto_max_bias_deg: 60.0,
            goto_turn_above_deg: 75.0,
            goto_arrive_m: 0.07,
            goto_pass_m: 0.1,
            goto_arrived_below_m_s: 0.1,
            goto_arrive_speed_m_s: 0.05,
            goto_glide_m: 0.33,
            goto_speed_per_hz_m_s: 0.115,
            goto_min_frequency_hz: 0.3,
            goto_profile_lead_m: 0.15,
            goto_course_above_m_s: 0.05,
            goto_bias_step_deg: 3.0,
            goto_steer_period_s: 0.6,
            goto_near_m: 0.25,
            goto_near_max_bias_deg: 0.0,
            goto_line_up_below_m_s: 0.04,
            goto_line_up_above_deg: 25.0,
            goto_max_line_ups: 3,
            goto_turn_room_m: 0.6,
        }
    }
}
