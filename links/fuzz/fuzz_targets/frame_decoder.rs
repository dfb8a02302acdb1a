//! Any bytes, in any chunking, through the frame decoder: it must never panic, every frame it
//! delivers must re-encode to bytes that decode to the same frame, and its counters must add
//! up.
#![no_main]

use libfuzzer_sys::fuzz_target;
use links::Decoder;
use links::frame::MAX_FRAME_LEN;

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk).max(1);
    let mut decoder = Decoder::new();
    let mut delivered = 0u64;
    let mut rejected = 0u64;
    for piece in bytes.chunks(chunk) {
        decoder.decode(piece, |r| match r {
            Ok(frame) => {
                delivered += 1;
                let mut buf = [0u8; MAX_FRAME_LEN];
                let n = frame.encode(&mut buf).expect("a frame fits MAX_FRAME_LEN");
                let mut again = Decoder::new();
                let mut out = None;
                again.decode(&buf[..n], |r| out = Some(r));
                assert_eq!(out, Some(Ok(frame)), "re-encoded frame decodes to itself");
            }
            Err(_) => rejected += 1,
        });
    }
    let stats = decoder.stats();
    assert_eq!(stats.frames_ok, delivered);
    assert_eq!(stats.errors(), rejected);
    assert!(stats.bytes_skipped + decoder.buffered() as u64 <= bytes.len() as u64);
});
