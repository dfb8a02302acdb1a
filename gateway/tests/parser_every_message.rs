//! Every message of the dialect, with arbitrary payloads of every length and a correct CRC,
//! through the router's parser as a client's bytes reach it: it must never panic, and every
//! frame comes back whole, decoded or not (the router forwards both), none is lost.

use gateway::router::{MavParser, Parsed};
use mavlink::Message as _;
use mavlink::dialects::development::MavMessage;

/// Deterministic pseudo-random bytes (xorshift).
struct Bytes(u32);

impl Bytes {
    fn next(&mut self) -> u8 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 17;
        self.0 ^= self.0 << 5;
        (self.0 >> 24) as u8
    }
}

fn frame_v2(msgid: u32, payload: &[u8], seq: u8) -> Vec<u8> {
    let id = msgid.to_le_bytes();
    let mut f = vec![
        0xFD,
        payload.len() as u8,
        0,
        0,
        seq,
        255,
        190,
        id[0],
        id[1],
        id[2],
    ];
    f.extend_from_slice(payload);
    let crc = mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(msgid));
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

fn frame_v1(msgid: u8, payload: &[u8], seq: u8) -> Vec<u8> {
    let mut f = vec![0xFE, payload.len() as u8, seq, 255, 190, msgid];
    f.extend_from_slice(payload);
    let crc = mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(u32::from(msgid)));
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

/// Feeds one frame to a parser with an empty buffer: it must come back first, decoded or (a
/// payload the dialect cannot decode, e.g. an enum value outside its range) undecoded but
/// whole, for the router to forward. Returns whether it decoded.
fn feed(parser: &mut MavParser, frame: &[u8]) -> bool {
    parser.push(frame);
    let first = parser.next();
    while parser.next().is_some() {}
    // What the parser kept back is the start of a frame it could not finish.
    parser.reset();
    match first {
        Some(Parsed::Frame(f)) if f.bytes[..] == *frame => true,
        Some(Parsed::Undecoded(u)) if u.bytes[..] == *frame => false,
        other => panic!("frame {frame:02x?} came back as {other:?}"),
    }
}

#[test]
fn every_message_with_arbitrary_payloads_comes_back_whole() {
    let ids: Vec<u32> = (0..=u32::from(u16::MAX))
        .filter(|&id| MavMessage::default_message_from_id(id).is_some())
        .collect();
    assert!(ids.len() > 200, "{} message ids", ids.len());
    let mut rng = Bytes(0x9E37_79B9);
    let mut parser = MavParser::new();
    let (mut decoded, mut undecoded) = (0u64, 0u64);
    for &id in &ids {
        for len in 0..=255usize {
            for fill in 0..3 {
                let payload: Vec<u8> = (0..len)
                    .map(|_| match fill {
                        0 => rng.next(),
                        1 => 0xFF,
                        _ => 0,
                    })
                    .collect();
                let mut frames = vec![frame_v2(id, &payload, len as u8)];
                if let Ok(id) = u8::try_from(id) {
                    frames.push(frame_v1(id, &payload, len as u8));
                }
                for frame in frames {
                    if feed(&mut parser, &frame) {
                        decoded += 1;
                    } else {
                        undecoded += 1;
                    }
                }
            }
        }
    }
    // Most frames decode (every length of every message: v2 zero-extends short payloads).
    // Some do not, for an enum value outside its range (random bytes, 0xFF, or zeros where an
    // enum has no zero: PARAM_VALUE's type, COMMAND_ACK's command, ...).
    assert!(
        decoded > 2 * undecoded,
        "{decoded} decoded, {undecoded} not"
    );
    assert_eq!(parser.counters().undecoded, undecoded);
}
