//! `tokio_util::codec` adapters: a byte stream in, verified frames out.
//!
//! [`FrameOpener`] splits the stream at 0x00 delimiters, opens each frame and runs
//! the replay guard. It never fails on the bytes it is given: every rejected frame
//! comes out as an [`Inbound`] whose verdict says why, so the link can count it
//! and carry on. [`FrameSealer`] numbers and seals outgoing messages.

use bytes::{Buf, Bytes, BytesMut};
use tokio_util::codec::{Decoder, Encoder};

use super::frame::{open_with, seal_with, Frame, FrameError, MacKey};
use super::message::Message;
use super::seq::{ReplayGuard, SeqCounter};
use super::{Direction, MAX_ENCODED_LEN};
use crate::ids::FishId;
use crate::secret::FishKey;

/// A frame accepted by the opener.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Accepted {
    pub frame: Frame,
    /// Frames of the sender skipped since the previous accepted one (lost on the air).
    pub missed: u64,
}

/// One delimited chunk of the byte stream and what became of it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Inbound {
    /// The bytes as received, without the delimiter (for forensics, `radio/rx`).
    pub raw: Bytes,
    pub verdict: Result<Accepted, FrameError>,
}

/// Receiving side of one fish's link.
#[derive(Debug, Clone)]
pub struct FrameOpener {
    key: MacKey,
    fish: FishId,
    /// The direction frames arriving here travel.
    direction: Direction,
    replay: ReplayGuard,
    /// Inside an overlong run of non-delimiter bytes, already reported.
    discarding: bool,
}

impl FrameOpener {
    pub fn new(key: FishKey, fish: FishId, direction: Direction) -> Self {
        Self {
            key: MacKey::new(&key),
            fish,
            direction,
            replay: ReplayGuard::new(),
            discarding: false,
        }
    }

    /// Open one encoded frame and, if it is authentic, run the replay guard.
    pub fn open_frame(&mut self, encoded: &[u8]) -> Result<Accepted, FrameError> {
        let frame = match open_with(encoded, &self.key, self.fish, self.direction) {
            Ok(frame) => frame,
            Err(e @ FrameError::Command { seq, .. }) => {
                // Authentic: it is subject to, and moves, the replay window.
                self.replay.check(seq)?;
                self.replay.accept(seq);
                return Err(e);
            }
            Err(e) => return Err(e),
        };
        self.replay.check(frame.seq)?;
        let missed = self.replay.accept(frame.seq);
        Ok(Accepted { frame, missed })
    }

    /// Forget the last accepted sequence number of the peer. Never needed for a
    /// running link; for tests of what a fresh receiver accepts.
    pub fn replay_guard(&self) -> &ReplayGuard {
        &self.replay
    }
}

impl Decoder for FrameOpener {
    type Item = Inbound;
    type Error = std::io::Error;

    fn decode(&mut self, buf: &mut BytesMut) -> Result<Option<Inbound>, std::io::Error> {
        loop {
            let Some(end) = buf.iter().position(|&b| b == 0) else {
                if buf.len() > MAX_ENCODED_LEN {
                    // No delimiter in sight and already too long for a frame:
                    // line noise. Drop it, report it once, resynchronise at the next 0x00.
                    let raw = buf.split().freeze();
                    let first = !self.discarding;
                    self.discarding = true;
                    if first {
                        let len = raw.len();
                        return Ok(Some(Inbound {
                            raw,
                            verdict: Err(FrameError::TooLong(len)),
                        }));
                    }
                }
                return Ok(None);
            };
            let chunk = buf.split_to(end).freeze();
            buf.advance(1); // the delimiter
            if std::mem::take(&mut self.discarding) {
                continue; // the tail of a run already reported
            }
            if chunk.is_empty() {
                continue; // back-to-back delimiters: idle line, not an error
            }
            let verdict = self.open_frame(&chunk);
            return Ok(Some(Inbound {
                raw: chunk,
                verdict,
            }));
        }
    }
}

/// Sending side of one fish's link.
#[derive(Debug, Clone)]
pub struct FrameSealer {
    key: MacKey,
    fish: FishId,
    direction: Direction,
    seq: SeqCounter,
}

impl FrameSealer {
    /// `epoch`: see [`super::seq`] (UNIX seconds on the ground, boot count on a fish).
    pub fn new(key: FishKey, fish: FishId, direction: Direction, epoch: u32) -> Self {
        Self {
            key: MacKey::new(&key),
            fish,
            direction,
            seq: SeqCounter::new(epoch),
        }
    }

    /// Number and seal `message`, appending the wire bytes (with delimiter) to `out`.
    /// Returns the sequence number used.
    pub fn seal_into(&mut self, message: Message, out: &mut Vec<u8>) -> Result<u64, FrameError> {
        let seq = self.seq.next_seq();
        let frame = Frame {
            direction: self.direction,
            fish: self.fish,
            seq,
            message,
        };
        seal_with(&frame, &self.key, out)?;
        Ok(seq)
    }

    /// Number and seal `message` into a fresh buffer.
    pub fn seal(&mut self, message: Message) -> Result<Vec<u8>, FrameError> {
        let mut out = Vec::with_capacity(MAX_ENCODED_LEN + 1);
        self.seal_into(message, &mut out)?;
        Ok(out)
    }

    pub fn epoch(&self) -> u32 {
        self.seq.epoch()
    }
}

impl Encoder<Message> for FrameSealer {
    type Error = std::io::Error;

    fn encode(&mut self, message: Message, dst: &mut BytesMut) -> Result<(), std::io::Error> {
        let bytes = self
            .seal(message)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        dst.extend_from_slice(&bytes);
        Ok(())
    }
}

/// Both sides of one link, for `tokio_util::codec::Framed`.
#[derive(Debug, Clone)]
pub struct RadioCodec {
    pub opener: FrameOpener,
    pub sealer: FrameSealer,
}

impl RadioCodec {
    /// The ground's end of fish `fish`'s link.
    pub fn ground(key: FishKey, fish: FishId, epoch: u32) -> Self {
        Self {
            opener: FrameOpener::new(key.clone(), fish, Direction::ToGround),
            sealer: FrameSealer::new(key, fish, Direction::ToFish, epoch),
        }
    }

    /// The fish's end of its link.
    pub fn fish(key: FishKey, fish: FishId, boot_epoch: u32) -> Self {
        Self {
            opener: FrameOpener::new(key.clone(), fish, Direction::ToFish),
            sealer: FrameSealer::new(key, fish, Direction::ToGround, boot_epoch),
        }
    }
}

impl Decoder for RadioCodec {
    type Item = Inbound;
    type Error = std::io::Error;
    fn decode(&mut self, buf: &mut BytesMut) -> Result<Option<Inbound>, std::io::Error> {
        self.opener.decode(buf)
    }
}

impl Encoder<Message> for RadioCodec {
    type Error = std::io::Error;
    fn encode(&mut self, message: Message, dst: &mut BytesMut) -> Result<(), std::io::Error> {
        self.sealer.encode(message, dst)
    }
}
