//! The radio channel emulator: what the APC220 pair does to bytes between the
//! ground's UART and the fish's UART, one direction per [`Channel`].
//!
//! - pacing: a byte takes 10 bit times on the UART (8N1), 1/960 s at 9600 baud, and
//!   bytes queue behind each other;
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
}

impl Default for ChannelConfig {
    fn default() -> Self {
        Self {
            baud: 9600,
            latency: Duration::from_millis(5),
            loss: 0.0,
            flip: 0.0,
            burst: None,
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
    pub fn new(config: ChannelConfig, seed: u64) -> Self {
        Self {
            config,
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

    /// Bytes handed to the radio at `now`.
    pub fn push(&mut self, now: Instant, bytes: &[u8]) {
        let byte_time = self.config.byte_time();
        for &b in bytes {
            self.stats.bytes_in += 1;
            if self.in_flight.len() >= RADIO_BUFFER_BYTES {
                self.stats.bytes_overflowed += 1;
                continue;
            }
            let start = self.line_free_at.map_or(now, |t| t.max(now));
            let done = start + byte_time;
            self.line_free_at = Some(done);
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
            1,
        );
        ch.push(t0, &[1; 96]);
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
            7,
        );
        for _ in 0..100 {
            ch.push(t0, &[0; 100]);
            ch.take_arrived(t0 + Duration::from_secs(3600));
        }
        let lost = ch.stats().bytes_lost as f64 / 10_000.0;
        assert!((0.08..0.12).contains(&lost), "lost {lost}");
    }

    #[test]
    fn the_radio_buffer_overflows_at_256_bytes() {
        let t0 = Instant::now();
        let mut ch = Channel::new(ChannelConfig::default(), 1);
        ch.push(t0, &[0; 300]);
        assert_eq!(ch.stats().bytes_overflowed, 44);
    }
}
