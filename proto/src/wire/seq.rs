//! Sequence numbers and replay protection.
//!
//! A sequence number is 48 bits: a 32-bit *epoch* and a 16-bit *index*. Every frame
//! sent takes the next number; when the index wraps, the epoch goes up by one. A
//! receiver accepts a frame only if its number is greater than the last one it
//! accepted from that sender, so a recorded frame can never be played back.
//!
//! Epochs make the numbers survive a restart without storing every frame's number:
//! - the ground starts each session at epoch = the current UNIX time in seconds (a
//!   session uses up an epoch per 65,536 frames, far slower than a second per
//!   epoch, so it never runs ahead of the clock);
//! - a fish keeps a boot counter in EEPROM, bumps it at each boot and at each index
//!   wrap, and uses it as its epoch.

use super::{FrameError, SEQ_MAX};

/// The sender side: hands out strictly increasing sequence numbers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeqCounter {
    epoch: u32,
    index: u16,
}

impl SeqCounter {
    pub fn new(epoch: u32) -> Self {
        Self { epoch, index: 0 }
    }

    /// The next sequence number to send.
    pub fn next_seq(&mut self) -> u64 {
        let seq = (u64::from(self.epoch) << 16) | u64::from(self.index);
        match self.index.checked_add(1) {
            Some(i) => self.index = i,
            None => {
                self.index = 0;
                // 2^32 epochs of 65,536 frames: unreachable in practice; saturate
                // rather than wrap so the numbers never go backwards.
                self.epoch = self.epoch.saturating_add(1);
            }
        }
        seq.min(SEQ_MAX)
    }

    /// The epoch in use; a fish persists it so its next boot starts above it.
    pub fn epoch(&self) -> u32 {
        self.epoch
    }
}

/// The receiver side: remembers the last accepted sequence number of one sender.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplayGuard {
    last: Option<u64>,
}

impl ReplayGuard {
    pub fn new() -> Self {
        Self::default()
    }

    /// Check `seq` without accepting it (call [`Self::accept`] only once the frame's
    /// MAC has been verified, so a forged frame cannot move the window).
    pub fn check(&self, seq: u64) -> Result<(), FrameError> {
        match self.last {
            Some(last) if seq <= last => Err(FrameError::Replay { seq, last }),
            _ => Ok(()),
        }
    }

    /// Accept `seq`; returns how many frames were skipped since the last accepted
    /// one within the same epoch (frames lost on the air), 0 across epochs.
    pub fn accept(&mut self, seq: u64) -> u64 {
        let missed = match self.last {
            Some(last) if last >> 16 == seq >> 16 && seq > last => seq - last - 1,
            _ => 0,
        };
        self.last = Some(seq);
        missed
    }

    pub fn last(&self) -> Option<u64> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_increase_across_an_index_wrap() {
        let mut c = SeqCounter::new(7);
        let mut prev = c.next_seq();
        for _ in 0..70_000 {
            let s = c.next_seq();
            assert!(s > prev);
            prev = s;
        }
        assert_eq!(c.epoch(), 8);
    }

    #[test]
    fn replays_are_refused_and_gaps_counted() {
        let mut g = ReplayGuard::new();
        assert!(g.check(10).is_ok());
        assert_eq!(g.accept(10), 0);
        assert!(matches!(
            g.check(10),
            Err(FrameError::Replay { seq: 10, last: 10 })
        ));
        assert!(g.check(9).is_err());
        assert_eq!(g.accept(13), 2);
        // A new epoch: the gap is unknown, not 65k frames lost.
        assert_eq!(g.accept(1 << 16), 0);
    }
}
