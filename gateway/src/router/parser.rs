//! Incremental MAVLink v1/v2 frame parser: push bytes, pull frames. No IO.
//!
//! The parser scans for a start marker (0xFE for v1, 0xFD for v2), waits until the whole
//! frame is buffered, checks the CRC with the dialect's CRC_EXTRA and decodes the payload.
//! Anything that does not check out is counted and skipped **one byte** at a time, so a
//! good frame hidden inside garbage (or right after a truncated one) is still found.
//! Frames are kept as the raw bytes that arrived, so the router forwards them unchanged
//! (sender's sequence number and signature intact), as mavlink-router does.

use bytes::{Buf, Bytes, BytesMut};
use mavlink::dialects::development::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// Incompatibility flag: the frame is signed (13 trailing bytes).
const IFLAG_SIGNED: u8 = 0x01;
const SIGNATURE_LEN: usize = 13;

/// One received MAVLink frame, checked and decoded.
#[derive(Debug, Clone)]
pub struct RawFrame {
    /// The frame's bytes exactly as received (start marker to CRC, plus signature).
    pub bytes: Bytes,
    /// Protocol version of the frame.
    pub version: MavlinkVersion,
    /// Sender and sequence.
    pub header: MavHeader,
    /// The decoded message.
    pub msg: MavMessage,
}

impl RawFrame {
    /// The message's target system, if it is addressed (`Some(0)` = all systems).
    pub fn target_system(&self) -> Option<u8> {
        self.msg.target_system_id()
    }

    /// The message's target component, if it is addressed (`Some(0)` = all components).
    pub fn target_component(&self) -> Option<u8> {
        self.msg.target_component_id()
    }
}

/// A COMMAND_LONG or COMMAND_INT whose command number this dialect does not know: the
/// frame checks out but cannot be decoded (the command is an enum), yet the sender must get a
/// COMMAND_ACK (UNSUPPORTED) and the frame may be for someone else.
#[derive(Debug, Clone)]
pub struct UnknownCommand {
    /// The frame's bytes as received.
    pub bytes: Bytes,
    /// Sender and sequence.
    pub header: MavHeader,
    /// The command number.
    pub command: u16,
    /// Target system.
    pub target_system: u8,
    /// Target component.
    pub target_component: u8,
}

const MSG_ID_COMMAND_INT: u32 = 75;
const MSG_ID_COMMAND_LONG: u32 = 76;
const MSG_ID_COMMAND_ACK: u32 = 77;

/// A COMMAND_ACK from `header` answering `command` (any number, known or not) with `result`
/// (a `MAV_RESULT`) to `target_system`/`target_component`, as MAVLink 2 bytes.
pub fn command_ack_v2(
    header: MavHeader,
    command: u16,
    result: u8,
    target_system: u8,
    target_component: u8,
) -> Bytes {
    // Payload: command u16, result u8, progress u8, result_param2 i32, target sys, target comp.
    let mut payload = [0u8; 10];
    payload[..2].copy_from_slice(&command.to_le_bytes());
    payload[2] = result;
    payload[8] = target_system;
    payload[9] = target_component;
    let mut len = payload.len();
    while len > 1 && payload[len - 1] == 0 {
        len -= 1;
    }
    let mut out = Vec::with_capacity(12 + len);
    out.extend_from_slice(&[
        STX_V2,
        len as u8,
        0,
        0,
        header.sequence,
        header.system_id as u8,
        header.component_id,
    ]);
    out.extend_from_slice(&MSG_ID_COMMAND_ACK.to_le_bytes()[..3]);
    out.extend_from_slice(&payload[..len]);
    let crc = mavlink::calculate_crc(&out[1..], MavMessage::extra_crc(MSG_ID_COMMAND_ACK));
    out.extend_from_slice(&crc.to_le_bytes());
    Bytes::from(out)
}

/// What the parser threw away, by reason (all monotonic).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ParserCounters {
    /// Good frames delivered.
    pub frames: u64,
    /// Bytes skipped while looking for a start marker.
    pub garbage_bytes: u64,
    /// Frames whose CRC did not match.
    pub bad_crc: u64,
    /// Frames with a good-looking header but a message id this dialect does not know (the
    /// CRC cannot be checked without CRC_EXTRA, so they are not forwarded).
    pub unknown_id: u64,
    /// Frames whose CRC matched but whose payload did not decode (e.g. a bad enum value).
    pub bad_payload: u64,
    /// COMMAND_LONG / COMMAND_INT with a command number the dialect does not know (handed
    /// out as [`UnknownCommand`], not rejected).
    pub unknown_commands: u64,
    /// v2 frames with incompatibility flags this parser does not support.
    pub bad_flags: u64,
}

impl ParserCounters {
    /// Every rejected unit of input, bytes and frames together (for "is anything wrong").
    pub fn rejected(&self) -> u64 {
        self.garbage_bytes + self.bad_crc + self.unknown_id + self.bad_payload + self.bad_flags
    }
}

/// The incremental parser of one byte stream (one per endpoint client).
#[derive(Debug, Default)]
pub struct MavParser {
    buf: BytesMut,
    counters: ParserCounters,
    unknown_commands: Vec<UnknownCommand>,
}

/// Largest frame: v2 header 10 + payload 255 + CRC 2 + signature 13.
const MAX_FRAME: usize = 10 + 255 + 2 + SIGNATURE_LEN;

impl MavParser {
    /// A parser with an empty buffer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, data: &[u8]) {
        self.buf.extend_from_slice(data);
    }

    /// Drops buffered bytes (after a disconnect, or at a datagram boundary); what was left
    /// of an unfinished frame is counted as garbage.
    pub fn reset(&mut self) {
        self.counters.garbage_bytes += self.buf.len() as u64;
        self.buf.clear();
    }

    /// Takes the commands with unknown numbers found so far.
    pub fn take_unknown_commands(&mut self) -> Vec<UnknownCommand> {
        std::mem::take(&mut self.unknown_commands)
    }

    /// Bytes waiting for the rest of a frame.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// Gives up on an unfinished frame that stalled (on a stream, a truncated frame would
    /// otherwise swallow the next good one until more bytes come): skips its start marker and
    /// returns every good frame found in the rest; what remains unfinished is dropped as
    /// garbage.
    pub fn resync(&mut self) -> Vec<RawFrame> {
        let mut frames = Vec::new();
        while !self.buf.is_empty() {
            self.buf.advance(1);
            self.counters.garbage_bytes += 1;
            while let Some(f) = self.next_frame() {
                frames.push(f);
            }
        }
        frames
    }

    /// Counters so far.
    pub fn counters(&self) -> ParserCounters {
        self.counters
    }

    /// The next good frame in the buffer, or `None` when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<RawFrame> {
        loop {
            // Skip to a start marker.
            let start = self.buf.iter().position(|&b| b == STX_V1 || b == STX_V2);
            match start {
                Some(0) => {}
                Some(n) => {
                    self.counters.garbage_bytes += n as u64;
                    self.buf.advance(n);
                }
                None => {
                    self.counters.garbage_bytes += self.buf.len() as u64;
                    self.buf.clear();
                    return None;
                }
            }
            match self.try_frame() {
                Step::NeedMore => return None,
                Step::Frame(f) => return Some(f),
                Step::NeedMoreOrNext => {}
                Step::Skip => {
                    // Not a frame here; move on one byte and look again.
                    self.buf.advance(1);
                }
            }
        }
    }

    /// Tries to read a frame at the start of the buffer (which holds a start marker).
    fn try_frame(&mut self) -> Step {
        let b = &self.buf;
        let v2 = b[0] == STX_V2;
        let header_len = if v2 { 10 } else { 6 };
        if b.len() < header_len {
            return Step::NeedMore;
        }
        let payload_len = usize::from(b[1]);
        let (signed, msgid, sys, comp, seq) = if v2 {
            let incompat = b[2];
            if incompat & !IFLAG_SIGNED != 0 {
                self.counters.bad_flags += 1;
                return Step::Skip;
            }
            let msgid = u32::from_le_bytes([b[7], b[8], b[9], 0]);
            (incompat & IFLAG_SIGNED != 0, msgid, b[5], b[6], b[4])
        } else {
            (false, u32::from(b[5]), b[3], b[4], b[2])
        };
        let crc_at = header_len + payload_len;
        let total = crc_at + 2 + if signed { SIGNATURE_LEN } else { 0 };
        debug_assert!(total <= MAX_FRAME);
        if b.len() < total {
            return Step::NeedMore;
        }
        let extra = MavMessage::extra_crc(msgid);
        let known = MavMessage::default_message_from_id(msgid).is_some();
        if !known {
            self.counters.unknown_id += 1;
            return Step::Skip;
        }
        let crc = mavlink::calculate_crc(&b[1..crc_at], extra);
        if crc != u16::from_le_bytes([b[crc_at], b[crc_at + 1]]) {
            self.counters.bad_crc += 1;
            return Step::Skip;
        }
        let version = if v2 {
            MavlinkVersion::V2
        } else {
            MavlinkVersion::V1
        };
        match MavMessage::parse(version, msgid, &b[header_len..crc_at]) {
            Ok(msg) => {
                self.counters.frames += 1;
                let bytes = self.buf.split_to(total).freeze();
                Step::Frame(RawFrame {
                    bytes,
                    version,
                    header: MavHeader {
                        system_id: u32::from(sys),
                        component_id: comp,
                        sequence: seq,
                    },
                    msg,
                })
            }
            Err(_) if msgid == MSG_ID_COMMAND_LONG || msgid == MSG_ID_COMMAND_INT => {
                // Both messages have command, target system, target component at 28..32
                // (v2 may truncate trailing zeros).
                let mut p = [0u8; 32];
                let payload = &b[header_len..crc_at];
                let n = payload.len().min(32);
                p[..n].copy_from_slice(&payload[..n]);
                self.counters.unknown_commands += 1;
                let bytes = self.buf.split_to(total).freeze();
                self.unknown_commands.push(UnknownCommand {
                    bytes,
                    header: MavHeader {
                        system_id: u32::from(sys),
                        component_id: comp,
                        sequence: seq,
                    },
                    command: u16::from_le_bytes([p[28], p[29]]),
                    target_system: p[30],
                    target_component: p[31],
                });
                Step::NeedMoreOrNext
            }
            Err(_) => {
                self.counters.bad_payload += 1;
                Step::Skip
            }
        }
    }
}

#[allow(clippy::large_enum_variant)] // short-lived, never stored
enum Step {
    NeedMore,
    /// A frame was consumed but not returned; look for the next.
    NeedMoreOrNext,
    Frame(RawFrame),
    Skip,
}

/// Serialises `msg` as a MAVLink 2 frame from `header`.
pub fn encode_v2(header: MavHeader, msg: &MavMessage) -> Bytes {
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, msg);
    Bytes::copy_from_slice(raw.raw_bytes())
}

/// Serialises `msg` as a MAVLink 1 frame (tests use it to check v1 input is accepted).
pub fn encode_v1(header: MavHeader, msg: &MavMessage) -> Bytes {
    let mut raw = mavlink::MAVLinkV1MessageRaw::new();
    raw.serialize_message(header, msg);
    Bytes::copy_from_slice(raw.raw_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::development::{HEARTBEAT_DATA, MavMessage, PARAM_REQUEST_READ_DATA};

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    fn header(sys: u8, seq: u8) -> MavHeader {
        MavHeader {
            system_id: u32::from(sys),
            component_id: 190,
            sequence: seq,
        }
    }

    fn drain(p: &mut MavParser) -> Vec<RawFrame> {
        std::iter::from_fn(|| p.next_frame()).collect()
    }

    #[test]
    fn v1_and_v2_at_every_split() {
        let mut stream = Vec::new();
        stream.extend_from_slice(&encode_v2(header(255, 1), &hb()));
        stream.extend_from_slice(&encode_v1(header(254, 2), &hb()));
        let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            target_system: 1,
            target_component: 1,
            param_index: -1,
            param_id: mavlink::types::CharArray::new(*b"ATT_FILTER\0\0\0\0\0\0"),
        });
        stream.extend_from_slice(&encode_v2(header(255, 3), &read));
        for split in 0..=stream.len() {
            let mut p = MavParser::new();
            p.push(&stream[..split]);
            let mut frames = drain(&mut p);
            p.push(&stream[split..]);
            frames.extend(drain(&mut p));
            assert_eq!(frames.len(), 3, "split {split}");
            assert_eq!(frames[0].version, MavlinkVersion::V2);
            assert_eq!(frames[1].version, MavlinkVersion::V1);
            assert_eq!(frames[1].header.system_id, 254);
            assert_eq!(frames[2].target_system(), Some(1));
            assert_eq!(frames[2].msg, read);
            assert_eq!(p.counters().rejected(), 0);
        }
    }

    #[test]
    fn forwarded_bytes_are_the_received_bytes() {
        let bytes = encode_v2(header(7, 42), &hb());
        let mut p = MavParser::new();
        p.push(&bytes);
        let f = p.next_frame().unwrap();
        assert_eq!(f.bytes, bytes);
        assert_eq!(f.header.sequence, 42);
    }

    #[test]
    fn frame_behind_garbage_and_bad_crc_is_found() {
        let good = encode_v2(header(9, 0), &hb());
        let mut bad = good.to_vec();
        let n = bad.len();
        bad[n - 1] ^= 0x55;
        let mut p = MavParser::new();
        p.push(b"\x00\x01hello\xfd");
        p.push(&bad);
        p.push(&good[..5]); // truncated
        p.push(&good);
        let frames = drain(&mut p);
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].bytes, good);
        let c = p.counters();
        assert!(c.bad_crc >= 1, "{c:?}");
        assert!(c.garbage_bytes >= 7, "{c:?}");
    }

    #[test]
    fn unknown_command_is_handed_out_and_acked() {
        let known = MavMessage::COMMAND_LONG(mavlink::dialects::development::COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command: mavlink::dialects::development::MavCmd::MAV_CMD_REQUEST_MESSAGE,
            ..Default::default()
        });
        let mut raw = encode_v2(header(255, 5), &known).to_vec();
        // Patch the command to 31337 and fix the CRC.
        let len = usize::from(raw[1]);
        raw[10 + 28..10 + 30].copy_from_slice(&31337u16.to_le_bytes());
        let crc = mavlink::calculate_crc(&raw[1..10 + len], MavMessage::extra_crc(76));
        raw[10 + len..10 + len + 2].copy_from_slice(&crc.to_le_bytes());
        let mut p = MavParser::new();
        p.push(&raw);
        p.push(&encode_v2(header(255, 6), &hb()));
        assert_eq!(drain(&mut p).len(), 1);
        let u = p.take_unknown_commands();
        assert_eq!(u.len(), 1);
        assert_eq!(
            (u[0].command, u[0].target_system, u[0].target_component),
            (31337, 1, 1)
        );
        // An ACK for an unknown number has a good CRC (only the enum fails to decode here).
        let mut q = MavParser::new();
        q.push(&command_ack_v2(header(1, 0), 31337, 3, 255, 190));
        assert!(q.next_frame().is_none());
        assert_eq!((q.counters().bad_crc, q.counters().bad_payload), (0, 1));
        // For a known number it decodes to what was asked.
        q.push(&command_ack_v2(header(1, 0), 512, 3, 255, 190));
        let f = q.next_frame().expect("the crafted ACK parses");
        let MavMessage::COMMAND_ACK(a) = f.msg else {
            panic!("{:?}", f.msg)
        };
        assert_eq!(
            a.command,
            mavlink::dialects::development::MavCmd::MAV_CMD_REQUEST_MESSAGE
        );
        assert_eq!(
            a.result,
            mavlink::dialects::development::MavResult::MAV_RESULT_UNSUPPORTED
        );
        assert_eq!((a.target_system, a.target_component), (255, 190));
    }

    #[test]
    fn resync_recovers_a_frame_swallowed_by_a_truncated_one() {
        let good = encode_v2(header(9, 0), &hb());
        let long = encode_v2(
            header(9, 1),
            &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                target_system: 1,
                target_component: 1,
                param_index: -1,
                param_id: mavlink::types::CharArray::new(*b"ABCDEFGHIJKLMNOP"),
            }),
        );
        let mut p = MavParser::new();
        p.push(&long[..6]); // a truncated frame longer than the good one
        p.push(&good);
        // The good frame is inside what the truncated one still waits for.
        assert!(drain(&mut p).is_empty());
        let frames = p.resync();
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].bytes, good);
        assert_eq!(p.pending(), 0);
    }

    #[test]
    fn random_noise_never_panics_and_is_counted() {
        let mut x: u32 = 12345;
        let mut noise = Vec::new();
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            noise.push((x >> 24) as u8);
        }
        let mut p = MavParser::new();
        for chunk in noise.chunks(37) {
            p.push(chunk);
            drain(&mut p);
        }
        p.push(&encode_v2(header(3, 0), &hb()));
        let frames = drain(&mut p);
        // The noise may hold a partial frame start that swallows the good one; a second copy
        // must then come through.
        let c = p.counters();
        assert!(c.rejected() > 10_000, "{c:?}");
        if frames.is_empty() {
            p.reset();
            p.push(&encode_v2(header(3, 0), &hb()));
            assert_eq!(drain(&mut p).len(), 1);
        }
    }
}
