//! Incremental MAVLink v1/v2 frame parser: push bytes, pull frames. No IO.
//!
//! The parser scans for a start marker (0xFE for v1, 0xFD for v2), waits until the whole
//! frame is buffered, checks the CRC with the dialect's CRC_EXTRA and decodes the payload.
//! Anything that does not check out is counted and skipped **one byte** at a time, so a
//! good frame hidden inside garbage (or right after a truncated one) is still found. A frame
//! whose CRC checks out but whose payload does not decode is handed out undecoded
//! ([`Parsed::Undecoded`]) for the router to forward.
//! Frames are kept as the raw bytes that arrived, so the router forwards them unchanged
//! (sender's sequence number and signature intact), as mavlink-router does.

use bytes::{Buf, Bytes, BytesMut};
use mavlink::dialects::development::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

pub(crate) const STX_V1: u8 = 0xFE;
pub(crate) const STX_V2: u8 = 0xFD;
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

/// A frame whose CRC checks out but whose payload this dialect cannot decode: a
/// COMMAND_LONG or COMMAND_INT with a command number it does not know, an enum value from a
/// newer MAVLink, a COMMAND_ACK for an unknown command, ... It is routed by its header and its
/// target bytes, as mavlink-router routes every frame without decoding it. The vehicle cannot
/// act on it, but a command addressed to it still gets COMMAND_ACK UNSUPPORTED.
#[derive(Debug, Clone)]
pub struct UndecodedFrame {
    /// The frame's bytes as received.
    pub bytes: Bytes,
    /// Sender and sequence.
    pub header: MavHeader,
    /// The message id.
    pub msg_id: u32,
    /// Target system and component read at the message's target offsets (0 where a v2
    /// payload was truncated before them); `None` for a message without a target system.
    pub target: Option<(u8, u8)>,
    /// For COMMAND_LONG and COMMAND_INT, the command number.
    pub command: Option<u16>,
}

/// What [`MavParser::next`] found.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // short-lived: handed on at once
pub enum Parsed {
    /// A frame that decoded.
    Frame(RawFrame),
    /// A frame with a good CRC whose payload does not decode.
    Undecoded(UndecodedFrame),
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

/// The same COMMAND_ACK as MAVLink 1 bytes: `command` and `result` only (the targets are
/// MAVLink 2 extensions).
pub fn command_ack_v1(header: MavHeader, command: u16, result: u8) -> Bytes {
    let mut out = Vec::with_capacity(8 + 3);
    out.extend_from_slice(&[
        STX_V1,
        3,
        header.sequence,
        header.system_id as u8,
        header.component_id,
        MSG_ID_COMMAND_ACK as u8,
    ]);
    out.extend_from_slice(&command.to_le_bytes());
    out.push(result);
    let crc = mavlink::calculate_crc(&out[1..], MavMessage::extra_crc(MSG_ID_COMMAND_ACK));
    out.extend_from_slice(&crc.to_le_bytes());
    Bytes::from(out)
}

/// Offsets of a message's target system and component in its payload, bytes.
type TargetOffsets = (Option<usize>, Option<usize>);

/// Where each message's target system and component sit in its payload, bytes; found once by
/// serialising the dialect's default message with two different values in each field.
fn target_offsets(msg_id: u32) -> TargetOffsets {
    static TABLE: std::sync::OnceLock<std::collections::HashMap<u32, TargetOffsets>> =
        std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let offset = |id: u32, set: fn(&mut MavMessage) -> Option<&mut u8>| {
            let mut bytes = [[0u8; 255]; 2];
            for (value, out) in [0xA5u8, 0x5A].into_iter().zip(bytes.iter_mut()) {
                let mut msg = MavMessage::default_message_from_id(id)?;
                *set(&mut msg)? = value;
                msg.ser(MavlinkVersion::V2, out);
            }
            bytes[0].iter().zip(&bytes[1]).position(|(a, b)| a != b)
        };
        (0..=u32::from(u16::MAX))
            .filter(|&id| MavMessage::default_message_from_id(id).is_some())
            .map(|id| {
                let sys = offset(id, MavMessage::target_system_id_mut);
                let comp = offset(id, MavMessage::target_component_id_mut);
                (id, (sys, comp))
            })
            .collect()
    });
    table.get(&msg_id).copied().unwrap_or((None, None))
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
    /// Frames whose CRC matched but whose payload did not decode (e.g. an enum value the
    /// dialect does not know): handed out as [`UndecodedFrame`] and routed, not rejected.
    pub undecoded: u64,
    /// v2 frames with incompatibility flags this parser does not support.
    pub bad_flags: u64,
}

impl ParserCounters {
    /// Every rejected unit of input, bytes and frames together (for "is anything wrong").
    pub fn rejected(&self) -> u64 {
        self.garbage_bytes + self.bad_crc + self.unknown_id + self.bad_flags
    }
}

/// The incremental parser of one byte stream (one per endpoint client).
#[derive(Debug, Default)]
pub struct MavParser {
    buf: BytesMut,
    counters: ParserCounters,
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

    /// Bytes waiting for the rest of a frame.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// Gives up on an unfinished frame that stalled (on a stream, a truncated frame would
    /// otherwise swallow the next good one until more bytes come): skips its start marker and
    /// returns every good frame found in the rest; what remains unfinished is dropped as
    /// garbage.
    pub fn resync(&mut self) -> Vec<Parsed> {
        let mut frames = Vec::new();
        while !self.buf.is_empty() {
            self.buf.advance(1);
            self.counters.garbage_bytes += 1;
            while let Some(f) = self.next() {
                frames.push(f);
            }
        }
        frames
    }

    /// Counters so far.
    pub fn counters(&self) -> ParserCounters {
        self.counters
    }

    /// The next decoded frame in the buffer, or `None` when more bytes are needed; frames that
    /// do not decode are skipped (and counted in [`ParserCounters::undecoded`]).
    pub fn next_frame(&mut self) -> Option<RawFrame> {
        loop {
            match self.next()? {
                Parsed::Frame(f) => return Some(f),
                Parsed::Undecoded(_) => {}
            }
        }
    }

    /// The next frame with a good CRC in the buffer, decoded or not, or `None` when more bytes
    /// are needed.
    #[allow(clippy::should_implement_trait)] // not an iterator: `None` means "push more bytes"
    pub fn next(&mut self) -> Option<Parsed> {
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
                Step::Frame(Parsed::Frame(RawFrame {
                    bytes,
                    version,
                    header: MavHeader {
                        system_id: u32::from(sys),
                        component_id: comp,
                        sequence: seq,
                    },
                    msg,
                }))
            }
            Err(_) => {
                let payload = &b[header_len..crc_at];
                // v2 drops trailing zero bytes: what is missing reads as 0.
                let byte_at = |at: usize| payload.get(at).copied().unwrap_or(0);
                let (sys_at, comp_at) = target_offsets(msgid);
                let target = sys_at.map(|s| (byte_at(s), comp_at.map_or(0, byte_at)));
                // COMMAND_LONG and COMMAND_INT both have the command at 28..30.
                let command = (msgid == MSG_ID_COMMAND_LONG || msgid == MSG_ID_COMMAND_INT)
                    .then(|| u16::from_le_bytes([byte_at(28), byte_at(29)]));
                self.counters.undecoded += 1;
                let bytes = self.buf.split_to(total).freeze();
                Step::Frame(Parsed::Undecoded(UndecodedFrame {
                    bytes,
                    header: MavHeader {
                        system_id: u32::from(sys),
                        component_id: comp,
                        sequence: seq,
                    },
                    msg_id: msgid,
                    target,
                    command,
                }))
            }
        }
    }
}

#[allow(clippy::large_enum_variant)] // short-lived, never stored
enum Step {
    NeedMore,
    Frame(Parsed),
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

    /// For a command the dialect knows, the hand-built ACKs (which also answer numbers it
    /// does not know) are rust-mavlink's, byte for byte, in both versions.
    #[test]
    fn the_hand_built_acks_are_rust_mavlinks_byte_for_byte() {
        use mavlink::dialects::development::{COMMAND_ACK_DATA, MavCmd, MavResult};
        let known = MavCmd::MAV_CMD_DO_SET_SERVO;
        let unsupported = MavResult::MAV_RESULT_UNSUPPORTED;
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: known,
            result: unsupported,
            target_system: 255,
            target_component: 190,
            ..Default::default()
        });
        let v2 = command_ack_v2(header(1, 42), known as u16, unsupported as u8, 255, 190);
        assert_eq!(v2, encode_v2(header(1, 42), &ack));
        let v1 = command_ack_v1(header(1, 42), known as u16, unsupported as u8);
        assert_eq!(
            v1,
            encode_v1(header(1, 42), &ack),
            "the targets are MAVLink 2 extensions"
        );
    }

    #[test]
    fn unknown_command_is_handed_out_in_order_with_its_target() {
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
        let Some(Parsed::Undecoded(u)) = p.next() else {
            panic!("the command first")
        };
        assert_eq!(
            (u.msg_id, u.command, u.target, &u.bytes[..]),
            (76, Some(31337), Some((1, 1)), &raw[..])
        );
        assert!(matches!(p.next(), Some(Parsed::Frame(_))));
        assert_eq!(p.counters().undecoded, 1);
        assert_eq!(p.counters().rejected(), 0);
        // An ACK for an unknown number has a good CRC (only the enum fails to decode here):
        // handed out with its target, not dropped.
        let mut q = MavParser::new();
        q.push(&command_ack_v2(header(1, 0), 31337, 3, 255, 190));
        let Some(Parsed::Undecoded(u)) = q.next() else {
            panic!("an undecoded ACK")
        };
        assert_eq!(
            (u.msg_id, u.command, u.target),
            (77, None, Some((255, 190)))
        );
        assert_eq!(q.counters().bad_crc, 0);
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
    fn target_offsets_are_where_the_dialect_puts_the_targets() {
        // Fields sorted by size: COMMAND_LONG's seven floats and its command come first.
        assert_eq!(target_offsets(76), (Some(30), Some(31)));
        assert_eq!(target_offsets(23), (Some(4), Some(5))); // PARAM_SET, after its float
        assert_eq!(target_offsets(0), (None, None)); // HEARTBEAT
        assert_eq!(target_offsets(9_999_999), (None, None));
        // Every message with a target: the offset found reads the field back.
        for id in 0..=u32::from(u16::MAX) {
            let Some(mut msg) = MavMessage::default_message_from_id(id) else {
                continue;
            };
            let (sys, comp) = target_offsets(id);
            assert_eq!(sys.is_some(), msg.target_system_id().is_some(), "{id}");
            if let Some(t) = msg.target_system_id_mut() {
                *t = 0x77;
            }
            if let Some(t) = msg.target_component_id_mut() {
                *t = 0x99;
            }
            let mut payload = [0u8; 255];
            msg.ser(MavlinkVersion::V2, &mut payload);
            if let Some(at) = sys {
                assert_eq!(payload[at], 0x77, "{id}");
            }
            if let Some(at) = comp {
                assert_eq!(payload[at], 0x99, "{id}");
            }
        }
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
        let Parsed::Frame(f) = &frames[0] else {
            panic!("{frames:?}")
        };
        assert_eq!(f.bytes, good);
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
