//! Everything the vehicle sends survives MAVLink 2 encoding and decoding unchanged.
#![allow(deprecated)]

mod vehicle_support;

use mavlink::dialects::development::{self as dialect, MavCmd, MavMessage};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};
use vehicle_support::*;

fn encode(msg: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        },
        msg,
    );
    raw.raw_bytes().to_vec()
}

#[test]
fn every_outgoing_message_round_trips() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut sent: Vec<MavMessage> = run_with_head(&mut v, 0, 3_000_000)
        .into_iter()
        .map(|(_, o)| o.msg)
        .collect();
    for (command, p1, p2) in [
        (MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0, 0.0),
        (MavCmd::MAV_CMD_REQUEST_MESSAGE, 435.0, 0.0),
        (MavCmd::MAV_CMD_REQUEST_MESSAGE, 436.0, 0.0),
        (MavCmd::MAV_CMD_REQUEST_MESSAGE, 300.0, 0.0),
        (MavCmd::MAV_CMD_REQUEST_MESSAGE, 244.0, 30.0),
        (MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL, 30.0, 0.0),
        (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0),
        (MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 10.0),
    ] {
        let out = send(
            &mut v,
            A,
            command_long(command, [p1, p2, 0.0, 0.0, 0.0, 0.0, 0.0]),
            0,
        );
        sent.extend(out.into_iter().map(|o| o.msg));
    }
    sent.extend(
        send(
            &mut v,
            A,
            MavMessage::PARAM_REQUEST_LIST(dialect::PARAM_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
            }),
            0,
        )
        .into_iter()
        .map(|o| o.msg),
    );
    let mut kinds = std::collections::BTreeSet::new();
    for msg in &sent {
        let bytes = encode(msg);
        let payload_len = usize::from(bytes[1]);
        let payload = &bytes[10..10 + payload_len];
        let back = MavMessage::parse(MavlinkVersion::V2, msg.message_id(), payload)
            .unwrap_or_else(|e| panic!("{} does not decode: {e:?}", msg.message_name()));
        assert_eq!(encode(&back), bytes, "{}", msg.message_name());
        kinds.insert(msg.message_name());
    }
    for expected in [
        "HEARTBEAT",
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "GPS_RAW_INT",
        "GLOBAL_POSITION_INT",
        "RC_CHANNELS",
        "SERVO_OUTPUT_RAW",
        "ACTUATOR_OUTPUT_STATUS",
        "SCALED_IMU",
        "RAW_IMU",
        "HIGHRES_IMU",
        "SCALED_PRESSURE",
        "VIBRATION",
        "ESTIMATOR_STATUS",
        "VFR_HUD",
        "SYS_STATUS",
        "BATTERY_STATUS",
        "SYSTEM_TIME",
        "HOME_POSITION",
        "EXTENDED_SYS_STATE",
        "MISSION_CURRENT",
        "STATUSTEXT",
        "COMMAND_ACK",
        "AUTOPILOT_VERSION",
        "AVAILABLE_MODES",
        "CURRENT_MODE",
        "PROTOCOL_VERSION",
        "MESSAGE_INTERVAL",
        "PARAM_VALUE",
    ] {
        assert!(kinds.contains(expected), "{expected} never sent: {kinds:?}");
    }
}
