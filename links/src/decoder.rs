//! Finding and checking frames in a byte stream. No IO: bytes go in, frames and errors come
//! out, and counters say what happened.
//!
//! The stream may hold anything: garbage, idle `0x00` padding from SPI, frames cut short. The
//! decoder hunts for the sync word, reads the header, waits for the whole frame and checks its
//! CRC. After a bad CRC it drops **one** byte and hunts again, so a frame that starts inside a
//! broken one is still found. Nothing is allocated per frame.

use crate::frame::{
    CRC_LEN, CRC16, Frame, FrameKind, HEADER_LEN, MAX_FRAME_LEN, MAX_PAYLOAD_LEN, SYNC, VERSION,
};

/// A frame that was delimited but cannot be used. Each travels with the data and is counted;
/// none of them ends a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The CRC does not match: a damaged frame, or a false sync inside other bytes.
    #[error("bad frame CRC: frame says {expected:#06x}, bytes give {computed:#06x}")]
    BadCrc {
        /// The CRC the frame carries.
        expected: u16,
        /// The CRC of the bytes received.
        computed: u16,
    },
    /// The header's length exceeds the limit of every protocol version.
    #[error("frame length {len} exceeds the protocol limit of {MAX_PAYLOAD_LEN} bytes")]
    Oversized {
        /// The length byte.
        len: u8,
    },
    /// A good frame of a known kind whose length is not that kind's length.
    #[error("{kind:?} frame has a {len}-byte payload, protocol v{VERSION} defines {expected}")]
    BadLength {
        /// The frame's kind.
        kind: FrameKind,
        /// Its payload length.
        len: u8,
        /// The length this version defines.
        expected: u8,
    },
    /// A good frame of another protocol version.
    #[error(
        "sensor head speaks frame protocol v{got}, this gateway speaks v{expected}; update one of them"
    )]
    VersionMismatch {
        /// The version in the frame.
        got: u8,
        /// The version this decoder speaks.
        expected: u8,
    },
    /// A good frame of a kind this version does not know.
    #[error("unknown frame kind {kind:#04x}")]
    UnknownKind {
        /// The kind byte.
        kind: u8,
    },
}

/// What a decoder has seen since it was made. All counters only grow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Good frames delivered.
    pub frames_ok: u64,
    /// Frames with a bad CRC.
    pub bad_crc: u64,
    /// Frames with a length no version allows, or not their kind's length.
    pub bad_length: u64,
    /// Good frames of another protocol version.
    pub version_mismatch: u64,
    /// Good frames of an unknown kind.
    pub unknown_kind: u64,
    /// Bytes that were not part of a delivered frame (garbage, padding, broken frames).
    pub bytes_skipped: u64,
    /// Frames missing according to the sequence numbers (a jump of k counts k − 1).
    pub seq_gaps: u64,
    /// Frames that repeated the previous sequence number.
    pub seq_repeats: u64,
}

impl DecoderStats {
    /// All rejected frames together.
    pub fn errors(&self) -> u64 {
        self.bad_crc + self.bad_length + self.version_mismatch + self.unknown_kind
    }
}

/// The outcome of one look at the front of a buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Scan {
    /// No complete frame yet; drop `skip` leading bytes (garbage) and wait for more.
    NeedMore {
        /// Leading bytes that can never start a frame.
        skip: usize,
    },
    /// A frame: drop `consumed` bytes, of which `skipped` came before it.
    Frame {
        /// Bytes up to the end of the frame.
        consumed: usize,
        /// Garbage before the frame.
        skipped: usize,
        /// The frame.
        frame: Frame,
    },
    /// A broken frame: drop `skip` bytes and report `error`.
    Error {
        /// Bytes to drop.
        skip: usize,
        /// What was wrong.
        error: FrameError,
    },
}

/// Where the next possible frame starts: the first `A5 5A`, or a trailing `A5` that may become
/// one, or the end of the buffer.
fn find_sync(buf: &[u8]) -> usize {
    let mut from = 0;
    while let Some(i) = buf[from..].iter().position(|&b| b == SYNC[0]) {
        let at = from + i;
        match buf.get(at + 1) {
            None => return at,
            Some(&b) if b == SYNC[1] => return at,
            Some(_) => from = at + 1,
        }
    }
    buf.len()
}

/// Looks at the front of `buf` once. Pure: the caller drops the bytes the result says.
pub(crate) fn scan(buf: &[u8]) -> Scan {
    let at = find_sync(buf);
    let rest = &buf[at..];
    if rest.len() < HEADER_LEN {
        return Scan::NeedMore { skip: at };
    }
    let len = rest[4];
    if usize::from(len) > MAX_PAYLOAD_LEN {
        return Scan::Error {
            skip: at + 1,
            error: FrameError::Oversized { len },
        };
    }
    let total = HEADER_LEN + usize::from(len) + CRC_LEN;
    if rest.len() < total {
        return Scan::NeedMore { skip: at };
    }
    let body_end = HEADER_LEN + usize::from(len);
    let expected = u16::from_le_bytes([rest[body_end], rest[body_end + 1]]);
    let computed = CRC16.checksum(&rest[2..body_end]);
    if expected != computed {
        return Scan::Error {
            skip: at + 1,
            error: FrameError::BadCrc { expected, computed },
        };
    }
    let whole = at + total;
    let (version, kind_code, seq) = (rest[2], rest[3], rest[5]);
    if version != VERSION {
        return Scan::Error {
            skip: whole,
            error: FrameError::VersionMismatch {
                got: version,
                expected: VERSION,
            },
        };
    }
    let Some(kind) = FrameKind::from_code(kind_code) else {
        return Scan::Error {
            skip: whole,
            error: FrameError::UnknownKind { kind: kind_code },
        };
    };
    if usize::from(len) != kind.payload_len() {
        return Scan::Error {
            skip: whole,
            error: FrameError::BadLength {
                kind,
                len,
                expected: kind.payload_len() as u8,
            },
        };
    }
    Scan::Frame {
        consumed: whole,
        skipped: at,
        frame: Frame::from_payload(kind, seq, &rest[HEADER_LEN..body_end]),
    }
}

/// Counts what [`scan`] found, and follows sequence numbers per direction.
#[derive(Debug, Clone, Default)]
pub(crate) struct Tally {
    pub(crate) stats: DecoderStats,
    last_seq: [Option<u8>; 2],
}

impl Tally {
    /// Records one scan result and turns it into what the caller hands on.
    pub(crate) fn record(&mut self, scan: Scan) -> (usize, Option<Result<Frame, FrameError>>) {
        match scan {
            Scan::NeedMore { skip } => {
                self.stats.bytes_skipped += skip as u64;
                (skip, None)
            }
            Scan::Error { skip, error } => {
                self.stats.bytes_skipped += skip as u64;
                match error {
                    FrameError::BadCrc { .. } => self.stats.bad_crc += 1,
                    FrameError::Oversized { .. } | FrameError::BadLength { .. } => {
                        self.stats.bad_length += 1;
                    }
                    FrameError::VersionMismatch { .. } => self.stats.version_mismatch += 1,
                    FrameError::UnknownKind { .. } => self.stats.unknown_kind += 1,
                }
                (skip, Some(Err(error)))
            }
            Scan::Frame {
                consumed,
                skipped,
                frame,
            } => {
                self.stats.bytes_skipped += skipped as u64;
                self.stats.frames_ok += 1;
                let slot = &mut self.last_seq[usize::from(frame.kind() == FrameKind::Downlink)];
                if let Some(prev) = *slot {
                    match frame.seq().wrapping_sub(prev) {
                        0 => self.stats.seq_repeats += 1,
                        1 => {}
                        jump => self.stats.seq_gaps += u64::from(jump - 1),
                    }
                }
                *slot = Some(frame.seq());
                (consumed, Some(Ok(frame)))
            }
        }
    }
}

/// Buffer size: room for several maximal frames, so a push after a drain always has space.
const BUF_LEN: usize = 4 * MAX_FRAME_LEN;

/// The frame decoder: push bytes in, pull frames out.
///
/// ```
/// use links::decoder::Decoder;
/// use links::frame::{Frame, Uplink, MAX_FRAME_LEN};
///
/// let mut wire = [0u8; MAX_FRAME_LEN];
/// let n = Frame::Uplink(Uplink { seq: 3, ..Uplink::default() }).encode(&mut wire).unwrap();
///
/// let mut decoder = Decoder::new();
/// let mut frames = Vec::new();
/// decoder.decode(b"garbage", |r| frames.push(r));
/// decoder.decode(&wire[..n], |r| frames.push(r));
/// assert_eq!(frames.len(), 1);
/// assert_eq!(frames[0].as_ref().unwrap().seq(), 3);
/// assert_eq!(decoder.stats().bytes_skipped, 7);
/// ```
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; BUF_LEN],
    start: usize,
    end: usize,
    tally: Tally,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Decoder {
            buf: [0; BUF_LEN],
            start: 0,
            end: 0,
            tally: Tally::default(),
        }
    }

    /// Copies as many of `bytes` into the decoder as fit and returns how many it took. After
    /// [`Decoder::next_frame`] has returned `None`, at least `3 × MAX_FRAME_LEN` bytes fit.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        if self.end + bytes.len() > BUF_LEN && self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        let n = bytes.len().min(BUF_LEN - self.end);
        self.buf[self.end..self.end + n].copy_from_slice(&bytes[..n]);
        self.end += n;
        n
    }

    /// The next frame or frame error in the bytes pushed so far, or `None` when more bytes are
    /// needed.
    pub fn next_frame(&mut self) -> Option<Result<Frame, FrameError>> {
        let (drop, out) = self.tally.record(scan(&self.buf[self.start..self.end]));
        self.start += drop;
        if self.start == self.end {
            self.start = 0;
            self.end = 0;
        }
        out
    }

    /// Pushes all of `bytes`, handing every frame and frame error to `sink` in stream order.
    pub fn decode(&mut self, mut bytes: &[u8], mut sink: impl FnMut(Result<Frame, FrameError>)) {
        loop {
            let n = self.push(bytes);
            bytes = &bytes[n..];
            while let Some(r) = self.next_frame() {
                sink(r);
            }
            if bytes.is_empty() {
                return;
            }
        }
    }

    /// Bytes held while waiting for the rest of a frame.
    pub fn buffered(&self) -> usize {
        self.end - self.start
    }

    /// The counters.
    pub fn stats(&self) -> &DecoderStats {
        &self.tally.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Downlink, Uplink};

    fn wire(frame: Frame) -> Vec<u8> {
        let mut b = [0u8; MAX_FRAME_LEN];
        let n = frame.encode(&mut b).unwrap();
        b[..n].to_vec()
    }

    fn decode_all(d: &mut Decoder, bytes: &[u8]) -> Vec<Result<Frame, FrameError>> {
        let mut out = Vec::new();
        d.decode(bytes, |r| out.push(r));
        out
    }

    #[test]
    fn a_trailing_sync_byte_is_kept() {
        assert_eq!(find_sync(&[1, 2, 0xA5]), 2);
        assert_eq!(find_sync(&[1, 0xA5, 0x00, 0xA5, 0x5A]), 3);
        assert_eq!(find_sync(&[1, 2, 3]), 3);
    }

    #[test]
    fn bad_crc_skips_one_byte_and_finds_the_next_frame() {
        let mut bytes = wire(Frame::Uplink(Uplink::default()));
        bytes[40] ^= 0x10;
        let good = Frame::Downlink(Downlink {
            seq: 9,
            ..Downlink::default()
        });
        bytes.extend(wire(good));
        let mut d = Decoder::new();
        let out = decode_all(&mut d, &bytes);
        assert!(matches!(out[0], Err(FrameError::BadCrc { .. })));
        assert_eq!(out.last(), Some(&Ok(good)));
        assert_eq!(d.stats().bad_crc, 1);
        assert_eq!(d.stats().frames_ok, 1);
    }

    #[test]
    fn oversized_length_is_rejected_without_waiting() {
        let mut d = Decoder::new();
        let out = decode_all(&mut d, &[0xA5, 0x5A, 1, 1, 250, 0]);
        assert_eq!(out, vec![Err(FrameError::Oversized { len: 250 })]);
        assert_eq!(d.buffered(), 0);
        assert_eq!(d.stats().bytes_skipped, 6);
    }

    #[test]
    fn sequence_gaps_and_repeats_are_counted_per_direction() {
        let mut d = Decoder::new();
        for seq in [250u8, 251, 255, 3, 3] {
            decode_all(
                &mut d,
                &wire(Frame::Uplink(Uplink {
                    seq,
                    ..Uplink::default()
                })),
            );
            decode_all(
                &mut d,
                &wire(Frame::Downlink(Downlink {
                    seq: seq.wrapping_add(100),
                    ..Downlink::default()
                })),
            );
        }
        // 251 → 255 loses 3, 255 → 3 loses 3: 6 per direction.
        assert_eq!(d.stats().seq_gaps, 12);
        assert_eq!(d.stats().seq_repeats, 2);
    }
}
