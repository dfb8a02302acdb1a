//! The decoder allocates nothing per frame: counted with a global allocator that counts.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use links::Decoder;
use links::frame::{Downlink, Frame, MAX_FRAME_LEN, Uplink};

struct Counting;

thread_local! {
    // Per thread, so the test harness's own threads do not count.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

fn count() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn decoding_and_encoding_allocate_nothing_per_frame() {
    // One stream with frames of both kinds, junk and a damaged frame, built before counting.
    let mut stream = Vec::new();
    let mut buf = [0u8; MAX_FRAME_LEN];
    for seq in 0..64u8 {
        let n = Frame::Uplink(Uplink {
            seq,
            ..Uplink::default()
        })
        .encode(&mut buf)
        .unwrap();
        stream.extend_from_slice(&buf[..n]);
        let n = Frame::Downlink(Downlink {
            seq,
            ..Downlink::default()
        })
        .encode(&mut buf)
        .unwrap();
        stream.extend_from_slice(&buf[..n]);
        stream.extend_from_slice(b"\x00\x13junk\xa5");
    }
    stream[300] ^= 0xFF;

    let mut decoder = Decoder::new();
    let mut delivered = 0u64;
    let before = allocations();
    for _ in 0..100 {
        for chunk in stream.chunks(61) {
            decoder.decode(chunk, |r| {
                if let Ok(frame) = r {
                    delivered += 1;
                    let mut out = [0u8; MAX_FRAME_LEN];
                    let _ = frame.encode(&mut out);
                }
            });
        }
    }
    let during = allocations() - before;
    assert!(delivered > 12_000, "{delivered} frames delivered");
    assert_eq!(during, 0, "{during} allocations for {delivered} frames");
    // The counter does count on this thread.
    let probe = std::hint::black_box(vec![1u8; 8]);
    assert!(allocations() > before, "{probe:?}");
}
