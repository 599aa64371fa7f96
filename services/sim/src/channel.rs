//! The radio channel emulator: what the APC220 pair does to bytes between the
//! ground's UART and the fish's UART, one direction per [`Channel`], both over
//! one [`Air`].
//!
//! - pacing: a byte takes 10 bit times on the UART (8N1), 1/960 s at 9600 baud, and
//!   bytes queue behind each other;
//! - half duplex: the two radios share one frequency and cannot send and receive
//!   at once, so a byte waits for the other direction's bytes on the air, plus a
//!   turnaround when the direction changes (listen before talk: the radios do
//!   not collide). `half_duplex: false` gives each direction its own line;
//! - latency: a fixed air delay on top;
//! - loss and bit flips: each byte is lost with probability `loss`, each bit of a
//!   surviving byte flipped with probability `flip`;
//! - bursts: a Gilbert-Elliott two-state channel; in the bad state bytes are lost
//!   with probability `burst.loss`;
//! - overflow: the radio buffers 256 bytes; bytes beyond that are dropped.
//!
//! Pure: time is passed in, the RNG is seeded, so a test can replay a channel.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::collections::VecDeque;
use std::time::Duration;
use tokio::time::Instant;

/// The APC220's buffer.
pub const RADIO_BUFFER_BYTES: usize = 256;

/// Bursts of loss: mean durations of the good and bad states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Burst {
    pub mean_good_s: f64,
    pub mean_bad_s: f64,
    /// Loss probability of a byte in the bad state.
    pub loss: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelConfig {
    pub baud: u32,
    pub latency: Duration,
    pub loss: f64,
    pub flip: f64,
    pub burst: Option<Burst>,
    /// One frequency for both directions (the APC220), or one line each.
    pub half_duplex: bool,
    /// Half duplex: the air idle between the last byte one way and the first
    /// byte the other way (the radios switching between receive and transmit).
    /// Assumed 2 ms; the APC220's data sheet gives no figure.
    pub turnaround: Duration,
}

impl Default for ChannelConfig {
    fn default() -> Self {
        Self {
            baud: 9600,
            latency: Duration::from_millis(5),
            loss: 0.0,
            flip: 0.0,
            burst: None,
            half_duplex: true,
            turnaround: Duration::from_millis(2),
        }
    }
}

/// Which way a byte goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Fish to ground.
    Up,
    /// Ground to fish.
    Down,
}

/// The frequency both directions of a half-duplex pair share: when it is free,
/// and which way the last byte on it went.
#[derive(Debug, Clone, Copy, Default)]
pub struct Air {
    free_at: Option<Instant>,
    last: Option<Direction>,
    busy: Duration,
    turnarounds: u64,
}

impl Air {
    /// Time the air has carried bytes or switched direction, in all. Every
    /// direction change counts its turnaround, also when the air was idle long
    /// enough that it delayed nothing: this is the air's time budget, what a
    /// fuller link would have to pay.
    pub fn busy(&self) -> Duration {
        self.busy
    }

    /// Direction changes so far.
    pub fn turnarounds(&self) -> u64 {
        self.turnarounds
    }

    /// Nothing on the air any more (the radios lost power); the counts stay.
    pub fn clear(&mut self) {
        self.free_at = None;
        self.last = None;
    }

    /// When a byte going `dir` handed over at `now` can start, given the air.
    fn start(&self, now: Instant, dir: Direction, turnaround: Duration) -> Instant {
        match (self.free_at, self.last) {
            (Some(t), Some(last)) if last != dir => (t + turnaround).max(now),
            (Some(t), _) => t.max(now),
            _ => now,
        }
    }
}

impl ChannelConfig {
    /// Time one byte occupies the line: start bit, 8 data bits, stop bit.
    pub fn byte_time(&self) -> Duration {
        Duration::from_secs_f64(10.0 / f64::from(self.baud.max(1)))
    }
}

/// Counters of what the channel did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChannelStats {
    pub bytes_in: u64,
    pub bytes_delivered: u64,
    pub bytes_lost: u64,
    pub bits_flipped: u64,
    pub bytes_overflowed: u64,
}

pub struct Channel {
    config: ChannelConfig,
    direction: Direction,
    rng: StdRng,
    /// Bytes in flight with their arrival times, in order.
    in_flight: VecDeque<(Instant, u8)>,
    /// When the line is free for the next byte.
    line_free_at: Option<Instant>,
    /// Gilbert-Elliott state.
    bad_state: bool,
    stats: ChannelStats,
}

impl Channel {
    pub fn new(config: ChannelConfig, direction: Direction, seed: u64) -> Self {
        Self {
            config,
            direction,
            rng: StdRng::seed_from_u64(seed),
            in_flight: VecDeque::new(),
            line_free_at: None,
            bad_state: false,
            stats: ChannelStats::default(),
        }
    }

    pub fn config(&self) -> &ChannelConfig {
        &self.config
    }

    pub fn set_config(&mut self, config: ChannelConfig) {
        self.config = config;
    }

    pub fn stats(&self) -> ChannelStats {
        self.stats
    }

    /// Bytes handed to the radio at `now`, sent over `air` (shared with the
    /// other direction when the pair is half duplex).
    pub fn push(&mut self, air: &mut Air, now: Instant, bytes: &[u8]) {
        let byte_time = self.config.byte_time();
        for &b in bytes {
            self.stats.bytes_in += 1;
            if self.in_flight.len() >= RADIO_BUFFER_BYTES {
                self.stats.bytes_overflowed += 1;
                continue;
            }
            let own = self.line_free_at.map_or(now, |t| t.max(now));
            let start = if self.config.half_duplex {
                own.max(air.start(now, self.direction, self.config.turnaround))
            } else {
                own
            };
            let done = start + byte_time;
            self.line_free_at = Some(done);
            if self.config.half_duplex {
                air.busy += byte_time;
                if air.last.is_some_and(|d| d != self.direction) {
                    air.busy += self.config.turnaround;
                    air.turnarounds += 1;
                }
                air.free_at = Some(done);
                air.last = Some(self.direction);
            }
            if self.lose_byte(byte_time) {
                self.stats.bytes_lost += 1;
                continue;
            }
            let b = self.flip_bits(b);
            self.in_flight.push_back((done + self.config.latency, b));
        }
    }

    fn lose_byte(&mut self, byte_time: Duration) -> bool {
        if let Some(burst) = self.config.burst {
            let mean = if self.bad_state {
                burst.mean_bad_s
            } else {
                burst.mean_good_s
            };
            let p_switch = (byte_time.as_secs_f64() / mean.max(1e-6)).min(1.0);
            if self.rng.gen_bool(p_switch) {
                self.bad_state = !self.bad_state;
            }
            if self.bad_state && self.rng.gen_bool(burst.loss.clamp(0.0, 1.0)) {
                return true;
            }
        }
        self.config.loss > 0.0 && self.rng.gen_bool(self.config.loss.clamp(0.0, 1.0))
    }

    fn flip_bits(&mut self, mut b: u8) -> u8 {
        if self.config.flip > 0.0 {
            for bit in 0..8 {
                if self.rng.gen_bool(self.config.flip.clamp(0.0, 1.0)) {
                    b ^= 1 << bit;
                    self.stats.bits_flipped += 1;
                }
            }
        }
        b
    }

    /// When the next byte arrives, if any is in flight.
    pub fn next_arrival(&self) -> Option<Instant> {
        self.in_flight.front().map(|(t, _)| *t)
    }

    /// Every byte that has arrived by `now`.
    pub fn take_arrived(&mut self, now: Instant) -> Vec<u8> {
        let mut out = Vec::new();
        while let Some(&(t, b)) = self.in_flight.front() {
            if t > now {
                break;
            }
            self.in_flight.pop_front();
            out.push(b);
        }
        self.stats.bytes_delivered += out.len() as u64;
        out
    }

    /// Drop everything in flight (the radio lost power, the port vanished).
    pub fn clear(&mut self) {
        self.in_flight.clear();
        self.line_free_at = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_are_paced_at_the_baud_rate() {
        let t0 = Instant::now();
        let mut ch = Channel::new(
            ChannelConfig {
                latency: Duration::ZERO,
                ..Default::default()
            },
            Direction::Up,
            1,
        );
        ch.push(&mut Air::default(), t0, &[1; 96]);
        // 96 bytes at 960 B/s: 100 ms.
        // Byte k arrives at k * 1.0417 ms.
        assert_eq!(ch.take_arrived(t0 + Duration::from_millis(51)).len(), 48);
        assert_eq!(ch.take_arrived(t0 + Duration::from_millis(101)).len(), 48);
    }

    #[test]
    fn loss_rate_is_about_what_was_asked() {
        let t0 = Instant::now();
        let mut ch = Channel::new(
            ChannelConfig {
                loss: 0.1,
                ..Default::default()
            },
            Direction::Up,
            7,
        );
        let mut air = Air::default();
        for _ in 0..100 {
            ch.push(&mut air, t0, &[0; 100]);
            ch.take_arrived(t0 + Duration::from_secs(3600));
        }
        let lost = ch.stats().bytes_lost as f64 / 10_000.0;
        assert!((0.08..0.12).contains(&lost), "lost {lost}");
    }

    #[test]
    fn the_radio_buffer_overflows_at_256_bytes() {
        let t0 = Instant::now();
        let mut ch = Channel::new(ChannelConfig::default(), Direction::Down, 1);
        ch.push(&mut Air::default(), t0, &[0; 300]);
        assert_eq!(ch.stats().bytes_overflowed, 44);
    }

    #[test]
    fn half_duplex_directions_take_turns_on_the_air() {
        let t0 = Instant::now();
        let cfg = ChannelConfig {
            latency: Duration::ZERO,
            ..Default::default()
        };
        let byte = cfg.byte_time();
        let mut air = Air::default();
        let mut up = Channel::new(cfg, Direction::Up, 1);
        let mut down = Channel::new(cfg, Direction::Down, 2);
        // 31 bytes up, then (handed over at the same instant) 10 bytes down: the
        // downlink waits for the uplink's last byte and the turnaround.
        up.push(&mut air, t0, &[1; 31]);
        down.push(&mut air, t0, &[2; 10]);
        let up_done = t0 + byte * 31;
        assert_eq!(up.take_arrived(up_done).len(), 31);
        let down_first = up_done + cfg.turnaround + byte;
        assert_eq!(
            down.take_arrived(down_first - Duration::from_micros(1))
                .len(),
            0
        );
        assert_eq!(down.take_arrived(down_first).len(), 1);
        assert_eq!(down.take_arrived(down_first + byte * 9).len(), 9);
        assert_eq!(air.turnarounds(), 1);
        assert_eq!(air.busy(), byte * 41 + cfg.turnaround);
        // Full duplex: each direction has its own line.
        let full = ChannelConfig {
            half_duplex: false,
            ..cfg
        };
        let mut air = Air::default();
        let mut up = Channel::new(full, Direction::Up, 1);
        let mut down = Channel::new(full, Direction::Down, 2);
        up.push(&mut air, t0, &[1; 31]);
        down.push(&mut air, t0, &[2; 10]);
        assert_eq!(down.take_arrived(t0 + byte * 10).len(), 10);
    }
}
