//! Arbitrary MAVLink messages into the vehicle, as the router hands them over: a record is
//! `[message, client, time step, payload length, payload…]`; the message byte picks one of the
//! messages the vehicle handles and the payload is decoded as MAVLink 2 would decode it (short
//! payloads zero-extended). The vehicle must never panic, must answer every COMMAND_LONG and
//! COMMAND_INT addressed to it with exactly one COMMAND_ACK for that command, and must keep
//! polling (its next poll time never goes backwards past the clock).
#![no_main]

use gateway::vehicle::{EndpointId, Vehicle, VehicleConfig};
use libfuzzer_sys::fuzz_target;
use mavlink::dialects::development::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

/// The messages the vehicle acts on (and a few it must ignore).
const IDS: [u32; 32] = [
    0,   // HEARTBEAT
    2,   // SYSTEM_TIME
    4,   // PING
    11,  // SET_MODE
    20,  // PARAM_REQUEST_READ
    21,  // PARAM_REQUEST_LIST
    23,  // PARAM_SET
    37,  // MISSION_REQUEST_PARTIAL_LIST
    38,  // MISSION_WRITE_PARTIAL_LIST
    39,  // MISSION_ITEM
    40,  // MISSION_REQUEST
    41,  // MISSION_SET_CURRENT
    43,  // MISSION_REQUEST_LIST
    44,  // MISSION_COUNT
    45,  // MISSION_CLEAR_ALL
    47,  // MISSION_ACK
    51,  // MISSION_REQUEST_INT
    66,  // REQUEST_DATA_STREAM
    69,  // MANUAL_CONTROL
    70,  // RC_CHANNELS_OVERRIDE
    73,  // MISSION_ITEM_INT
    75,  // COMMAND_INT
    76,  // COMMAND_LONG
    77,  // COMMAND_ACK
    109, // RADIO_STATUS
    110, // FILE_TRANSFER_PROTOCOL
    111, // TIMESYNC
    139, // SET_ACTUATOR_CONTROL_TARGET
    253, // STATUSTEXT
    256, // SETUP_SIGNING
    30,  // ATTITUDE (not for the vehicle)
    400, // PLAY_TUNE_V2
];

fuzz_target!(|data: &[u8]| {
    let Ok(mut vehicle) = Vehicle::new(VehicleConfig::default()) else {
        return;
    };
    let mut now_us = 0u64;
    let mut out = Vec::new();
    for id in 1..=3 {
        vehicle.endpoint_added(EndpointId(id), now_us);
    }
    // Client 3 reads only MAVLink 1 (`mavlink_version = 1`).
    vehicle.set_endpoint_mavlink1(EndpointId(3), now_us);
    let mut rest = data;
    while let [pick, client, step, len, tail @ ..] = rest {
        let n = usize::from(*len).min(tail.len());
        let (payload, next) = tail.split_at(n);
        rest = next;
        now_us += u64::from(*step) * 10_000;
        let msg_id = IDS[usize::from(*pick) % IDS.len()];
        let Ok(msg) = MavMessage::parse(MavlinkVersion::V2, msg_id, payload) else {
            continue;
        };
        let from = EndpointId(u32::from(*client % 3) + 1);
        let header = MavHeader {
            system_id: 250 + u32::from(*client % 3),
            component_id: 190,
            sequence: 0,
        };
        out.clear();
        vehicle.handle_message(from, &header, &msg, now_us, &mut out);
        let command = match &msg {
            MavMessage::COMMAND_LONG(c) => Some((c.command, c.target_system, c.target_component)),
            MavMessage::COMMAND_INT(c) => Some((c.command, c.target_system, c.target_component)),
            _ => None,
        };
        if let Some((command, sys, comp)) = command {
            if matches!(sys, 0 | 1) && matches!(comp, 0 | 1) {
                let acks = out
                    .iter()
                    .filter(
                        |o| matches!(&o.msg, MavMessage::COMMAND_ACK(a) if a.command == command),
                    )
                    .count();
                assert_eq!(acks, 1, "{command:?}: {acks} COMMAND_ACKs");
            }
        }
        out.clear();
        vehicle.poll(now_us, &mut out);
        assert!(
            vehicle.next_poll_us() > now_us,
            "the vehicle must poll again later"
        );
    }
});
