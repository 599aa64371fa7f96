//! Sealing a message into a frame on the wire, and opening one, with every check.

use crc::{Crc, CRC_16_IBM_3740};
use hmac::{Hmac, Mac};
use sha2::Sha256;
use subtle::ConstantTimeEq;

use super::message::Message;
use super::{
    Direction, CRC_LEN, HEADER_LEN, MAC_LEN, MAX_ENCODED_LEN, MAX_FRAME_LEN, MAX_PAYLOAD_LEN,
    MIN_FRAME_LEN, SEQ_MAX, VERSION,
};
use crate::ids::FishId;
use crate::secret::FishKey;

/// CRC-16/IBM-3740 (a.k.a. CCITT-FALSE): poly 0x1021, init 0xFFFF; a few lines of C
/// on the fish.
const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// One frame's content, as sealed or as opened and verified.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    pub direction: Direction,
    pub fish: FishId,
    /// Sequence number and replay counter (48 bits), see [`super::seq`].
    pub seq: u64,
    pub message: Message,
}

/// Why a frame was not accepted. Each maps to a counter on the link.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("COBS framing is broken")]
    Cobs,
    #[error("frame of {0} bytes is shorter than the {MIN_FRAME_LEN}-byte minimum")]
    TooShort(usize),
    #[error("frame of {0} bytes (or more) is longer than the {MAX_ENCODED_LEN}-byte maximum")]
    TooLong(usize),
    #[error("CRC mismatch")]
    Crc,
    #[error("protocol version {0} is not {VERSION}")]
    Version(u8),
    #[error("frame travels the wrong way (from {0:?})")]
    Direction(Direction),
    #[error("frame is for fish {got}, this link is fish {expected}")]
    WrongFish { got: u8, expected: FishId },
    #[error("MAC mismatch: wrong key or forged frame")]
    Mac,
    #[error("sequence number {seq} is not above the last accepted {last}: replay")]
    Replay { seq: u64, last: u64 },
    #[error("sequence number {0} exceeds 48 bits")]
    SeqOverflow(u64),
    #[error("unknown message type {0}")]
    UnknownType(u8),
    #[error("message type {type_code}: {reason}")]
    Payload { type_code: u8, reason: &'static str },
    /// An authenticated, fresh command whose payload cannot be applied: the
    /// receiver knows its `cmd_id`, so it answers with an Ack of `code`
    /// (Unsupported for a gait kind it does not know, Malformed for a payload it
    /// cannot read) rather than staying silent while the ground retries.
    #[error("command {cmd_id} (message type {type_code}): {reason}")]
    Command {
        type_code: u8,
        cmd_id: u8,
        code: super::message::AckCode,
        reason: &'static str,
        /// The frame's sequence number: it is authentic, so it moves the replay
        /// window like an accepted frame (a replay of it is not answered again).
        seq: u64,
    },
}

impl FrameError {
    /// The Ack a command that cannot be applied is answered with.
    pub fn command_ack(&self) -> Option<(u8, super::message::AckCode)> {
        match self {
            FrameError::Command { cmd_id, code, .. } => Some((*cmd_id, *code)),
            _ => None,
        }
    }

    /// The counter this rejection goes into.
    pub fn kind(&self) -> RejectKind {
        match self {
            FrameError::Cobs | FrameError::TooShort(_) | FrameError::TooLong(_) => {
                RejectKind::Framing
            }
            FrameError::Crc => RejectKind::Crc,
            FrameError::Mac => RejectKind::Mac,
            FrameError::Replay { .. } => RejectKind::Replay,
            _ => RejectKind::Malformed,
        }
    }
}

/// Rejection classes, for link counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectKind {
    /// Not a frame at all: broken COBS, too short, too long (line noise).
    Framing,
    /// Intact framing but a CRC mismatch (bit errors).
    Crc,
    /// Authentic-looking frame with a bad MAC (wrong key, forgery).
    Mac,
    /// Authentic frame with an old sequence number (replay).
    Replay,
    /// Authentic and fresh but unreadable (version, direction, fish, payload).
    Malformed,
}

/// HMAC-SHA256 keyed once: the inner and outer pads are hashed when the key is
/// set, so each frame costs two SHA-256 compressions instead of four.
#[derive(Clone)]
pub struct MacKey(Hmac<Sha256>);

impl MacKey {
    pub fn new(key: &FishKey) -> Self {
        // HMAC accepts keys of any length, so this cannot fail.
        Self(
            <Hmac<Sha256> as Mac>::new_from_slice(key.as_bytes())
                .expect("HMAC takes any key length"),
        )
    }

    fn tag(&self, bytes: &[u8]) -> [u8; MAC_LEN] {
        let mut m = self.0.clone();
        m.update(bytes);
        let full = m.finalize().into_bytes();
        let mut out = [0u8; MAC_LEN];
        out.copy_from_slice(&full[..MAC_LEN]);
        out
    }
}

impl std::fmt::Debug for MacKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("MacKey(<redacted>)")
    }
}

/// Seal `frame` with `key` and append it to `out`: COBS-encoded, then 0x00.
pub fn seal(frame: &Frame, key: &FishKey, out: &mut Vec<u8>) -> Result<(), FrameError> {
    seal_with(frame, &MacKey::new(key), out)
}

/// [`seal`] with a key already set up (what a link does for every frame).
pub fn seal_with(frame: &Frame, key: &MacKey, out: &mut Vec<u8>) -> Result<(), FrameError> {
    if frame.seq > SEQ_MAX {
        return Err(FrameError::SeqOverflow(frame.seq));
    }
    let mut raw = Vec::with_capacity(MAX_FRAME_LEN);
    raw.push((VERSION << 6) | (frame.direction_bit() << 5) | frame.message.type_code());
    raw.push(frame.fish.get());
    raw.extend_from_slice(&frame.seq.to_le_bytes()[..6]);
    frame.message.encode_payload(&mut raw)?;
    debug_assert!(raw.len() - HEADER_LEN <= MAX_PAYLOAD_LEN);
    let tag = key.tag(&raw);
    raw.extend_from_slice(&tag);
    let crc = CRC16.checksum(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());

    let start = out.len();
    out.resize(start + cobs::max_encoding_length(raw.len()), 0);
    let n = cobs::encode(&raw, &mut out[start..]);
    out.truncate(start + n);
    out.push(0);
    Ok(())
}

/// Seal a frame with any payload bytes under message type `type_code`: for test
/// vectors of payloads the typed [`Message`] cannot express (an unknown gait
/// kind, a short payload), as an independent implementation would send them.
pub fn seal_raw(
    type_code: u8,
    direction: Direction,
    fish: FishId,
    seq: u64,
    payload: &[u8],
    key: &FishKey,
) -> Vec<u8> {
    let mut raw = Vec::with_capacity(MAX_FRAME_LEN);
    raw.push((VERSION << 6) | (direction.bit() << 5) | (type_code & 0b1_1111));
    raw.push(fish.get());
    raw.extend_from_slice(&seq.to_le_bytes()[..6]);
    raw.extend_from_slice(payload);
    let tag = MacKey::new(key).tag(&raw);
    raw.extend_from_slice(&tag);
    let crc = CRC16.checksum(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut out = vec![0; cobs::max_encoding_length(raw.len())];
    let n = cobs::encode(&raw, &mut out);
    out.truncate(n);
    out.push(0);
    out
}

impl Frame {
    fn direction_bit(&self) -> u8 {
        self.direction.bit()
    }
}

/// Open one encoded frame (the bytes between two 0x00 delimiters) received on the
/// link of fish `fish`, travelling `direction`. Checks, in order: length, COBS,
/// CRC, version, direction, fish id, MAC, payload. Replay is the caller's check
/// ([`super::ReplayGuard`]), done after this returns Ok.
pub fn open(
    encoded: &[u8],
    key: &FishKey,
    fish: FishId,
    direction: Direction,
) -> Result<Frame, FrameError> {
    open_with(encoded, &MacKey::new(key), fish, direction)
}

/// [`open`] with a key already set up.
pub fn open_with(
    encoded: &[u8],
    key: &MacKey,
    fish: FishId,
    direction: Direction,
) -> Result<Frame, FrameError> {
    if encoded.len() > MAX_ENCODED_LEN {
        return Err(FrameError::TooLong(encoded.len()));
    }
    let mut raw = [0u8; MAX_ENCODED_LEN];
    let report = cobs::decode(encoded, &mut raw).map_err(|_| FrameError::Cobs)?;
    let raw = &raw[..report.frame_size()];
    if raw.len() < MIN_FRAME_LEN {
        return Err(FrameError::TooShort(raw.len()));
    }
    if raw.len() > MAX_FRAME_LEN {
        return Err(FrameError::TooLong(raw.len()));
    }
    let (body, crc) = raw.split_at(raw.len() - CRC_LEN);
    if CRC16.checksum(body).to_le_bytes() != [crc[0], crc[1]] {
        return Err(FrameError::Crc);
    }
    let control = body[0];
    if control >> 6 != VERSION {
        return Err(FrameError::Version(control >> 6));
    }
    let sent = if control & (1 << 5) == 0 {
        Direction::ToFish
    } else {
        Direction::ToGround
    };
    if sent != direction {
        return Err(FrameError::Direction(sent));
    }
    if body[1] != fish.get() {
        return Err(FrameError::WrongFish {
            got: body[1],
            expected: fish,
        });
    }
    let (signed, tag) = body.split_at(body.len() - MAC_LEN);
    if !bool::from(key.tag(signed).ct_eq(tag)) {
        return Err(FrameError::Mac);
    }
    let mut seq_bytes = [0u8; 8];
    seq_bytes[..6].copy_from_slice(&signed[2..HEADER_LEN]);
    let seq = u64::from_le_bytes(seq_bytes);
    let message =
        Message::decode(control & 0b1_1111, &signed[HEADER_LEN..]).map_err(|e| match e {
            FrameError::Command {
                type_code,
                cmd_id,
                code,
                reason,
                ..
            } => FrameError::Command {
                type_code,
                cmd_id,
                code,
                reason,
                seq,
            },
            other => other,
        })?;
    Ok(Frame {
        direction,
        fish,
        seq,
        message,
    })
}
