//! Feed arbitrary bytes, in arbitrary chunks, to the radio decoder. It must never
//! panic, and never accept a frame (no fuzzer finds a 48-bit MAC).
#![no_main]

use bytes::BytesMut;
use libfuzzer_sys::fuzz_target;
use shoal_proto::wire::{Direction, FrameOpener};
use shoal_proto::{FishId, FishKey};
use tokio_util::codec::Decoder;

fuzz_target!(|data: &[u8]| {
    let mut opener = FrameOpener::new(FishKey::from_bytes([1; 32]), FishId::new(1).unwrap(), Direction::ToGround);
    let mut buf = BytesMut::new();
    // The first byte picks the chunk size, as reads from a serial port vary.
    let chunk = usize::from(data.first().copied().unwrap_or(1).max(1));
    for part in data.chunks(chunk) {
        buf.extend_from_slice(part);
        while let Some(inbound) = opener.decode(&mut buf).expect("the decoder never fails") {
            assert!(inbound.verdict.is_err(), "a random frame was accepted");
        }
    }
});
