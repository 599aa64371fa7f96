//! The radio wire format: what travels over the APC220 serial radio between the
//! ground (the bridge) and one fish. Documented byte by byte in docs/protocol.md.
//!
//! A frame, before framing:
//!
//! ```text
//! offset  size  field
//! 0       1     control: version (bits 7-6, = 1) | direction (bit 5) | message type (bits 4-0)
//! 1       1     fish id, 1..=250
//! 2       6     seq: frame sequence number, u48 little-endian, strictly increasing per
//!               fish and direction; it is also the replay counter
//! 8       n     payload, n <= 40, layout per message type (see [`message`])
//! 8+n     6     MAC: HMAC-SHA256(fish key, bytes 0..8+n), first 6 bytes
//! 14+n    2     CRC-16/IBM-3740 (CCITT-FALSE) of bytes 0..14+n, little-endian
//! ```
//!
//! The frame is COBS-encoded and ends with one 0x00 byte, so a receiver that joins
//! mid-stream or sees garbage resynchronises at the next 0x00.
//!
//! # Layout
//! - [`message`]: the messages and their payloads.
//! - [`frame`]: sealing (MAC, CRC, COBS) and opening (the reverse, every check).
//! - [`seq`]: the sequence counter and the replay guard.
//! - [`codec`]: `tokio_util::codec` Decoder/Encoder over a byte stream.

pub mod codec;
pub mod frame;
pub mod message;
pub mod seq;

pub use codec::{Accepted, FrameOpener, FrameSealer, Inbound, RadioCodec};
pub use frame::{
    open, open_with, seal, seal_raw, seal_with, Frame, FrameError, MacKey, RejectKind,
};
pub use message::{AckCode, GaitKind, Hello, Message, TelemetryReport, WireGait};
pub use seq::{ReplayGuard, SeqCounter};

/// Protocol version carried in every frame's control byte.
pub const VERSION: u8 = 1;
/// control + fish id + seq.
pub const HEADER_LEN: usize = 8;
/// Largest payload of any message.
pub const MAX_PAYLOAD_LEN: usize = 40;
/// Truncated HMAC-SHA256 (as MAVLink 2 signing).
pub const MAC_LEN: usize = 6;
pub const CRC_LEN: usize = 2;
/// Shortest frame: a header, no payload, MAC and CRC.
pub const MIN_FRAME_LEN: usize = HEADER_LEN + MAC_LEN + CRC_LEN;
/// Longest frame before COBS.
pub const MAX_FRAME_LEN: usize = MIN_FRAME_LEN + MAX_PAYLOAD_LEN;
/// Longest frame on the wire after COBS, without the 0x00 delimiter (COBS adds one
/// byte for frames under 254 bytes).
pub const MAX_ENCODED_LEN: usize = MAX_FRAME_LEN + 1;
/// The largest sequence number (48 bits).
pub const SEQ_MAX: u64 = (1 << 48) - 1;

/// The age of a report's last servo sample when its frame has arrived: the
/// fish sends the report right after the sample, a 31-byte frame at 960 B/s
/// takes 32 ms, and the radio adds its latency. 34 ms is the median the
/// sim's radio model gives, measured against the sim's truth
/// (`scenarios/twin_now.toml`); a real radio's latency adds to it (set the
/// twin service's `link_delay_s`).
pub const REPORT_DELAY_S: f64 = 0.034;

/// Which way a frame travels. It is covered by the MAC, so a frame heard from a
/// fish cannot be reflected back at it as a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Ground (bridge) to fish.
    ToFish,
    /// Fish to ground.
    ToGround,
}

impl Direction {
    pub(crate) fn bit(self) -> u8 {
        match self {
            Direction::ToFish => 0,
            Direction::ToGround => 1,
        }
    }

    pub fn reverse(self) -> Direction {
        match self {
            Direction::ToFish => Direction::ToGround,
            Direction::ToGround => Direction::ToFish,
        }
    }
}
