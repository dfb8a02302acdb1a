//! Shared helpers of the `vehicle_*` tests: a vehicle, a client header, a plausible state,
//! and a simulated clock that polls the vehicle exactly when it asks.
#![allow(dead_code, deprecated)]

use gateway::state::{GpsFixType, VehicleState};
use gateway::vehicle::{Dest, EndpointId, Origin, Outgoing, Vehicle, VehicleConfig};
use links::frame::SensorBits;
use mavlink::MavHeader;
use mavlink::dialects::development::{self as dialect, MavCmd, MavMessage};

/// A GCS: system 255, component 190.
pub(crate) const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

pub(crate) const A: EndpointId = EndpointId(1);
pub(crate) const B: EndpointId = EndpointId(2);

pub(crate) fn vehicle() -> Vehicle {
    Vehicle::new(VehicleConfig::default()).expect("default config is valid")
}

/// A fresh temporary directory for one test.
pub(crate) fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("gv-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// [`flying_state`] standing still on the ground (no airspeed, no ground speed): where a
/// disarm needs no force code.
pub(crate) fn parked_state(t_us: u64) -> VehicleState {
    let mut s = flying_state(t_us);
    s.air.airspeed_m_s = 0.0;
    s.gps.speed_over_ground_m_s = 0.0;
    s
}

/// A flying aircraft over Lisbon with every sensor healthy and a 3-D fix.
pub(crate) fn flying_state(t_us: u64) -> VehicleState {
    let mut s = VehicleState {
        t_us,
        ..VehicleState::default()
    };
    s.attitude.healthy = true;
    s.attitude.euler.roll_rad = 0.1;
    s.attitude.euler.pitch_rad = 0.05;
    s.attitude.euler.yaw_rad = 1.0;
    s.gps.fix = GpsFixType::Fix3d;
    s.gps.lat_deg = 38.7369;
    s.gps.lon_deg = -9.1427;
    s.gps.alt_msl_m = 120.0;
    s.gps.satellites = 9;
    s.gps.hdop = Some(0.9);
    s.gps.speed_over_ground_m_s = 18.0;
    s.gps.unix_time_us = Some(1_700_000_000_000_000);
    s.air.airspeed_m_s = 17.0;
    s.air.baro_altitude_m = 118.0;
    s.air.static_pressure_pa = 99_900.0;
    s.air.diff_pressure_pa = 177.0;
    s.air.temperature_c = 21.5;
    s.rc_in_us = [Some(1500), Some(1500), Some(1600), Some(1500)];
    s.servo_out_us = [1500, 1500, 1600, 1500, 1000, 1000, 1000, 1000];
    s.sensors_ok = SensorBits::ALL;
    s.imu.gyro_read = true;
    s.proc_battery.voltage_v = 12.0;
    s.proc_battery.current_a = 0.8;
    s.act_battery.voltage_v = 7.4;
    s.act_battery.current_a = 2.5;
    s.link.connected = true;
    s.link.frames_ok = 1000;
    s
}

/// A ground station's HEARTBEAT (what opens the selector's controller gate).
pub(crate) fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: dialect::MavType::MAV_TYPE_GCS,
        autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: dialect::MavModeFlag::empty(),
        system_status: dialect::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

pub(crate) fn command_long(command: MavCmd, params: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
        command,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

/// PARAM_SET of `name` to `value` (REAL32) for the vehicle.
pub(crate) fn param_set(name: &str, value: f32) -> MavMessage {
    MavMessage::PARAM_SET(dialect::PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: dialect::MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

/// Send `msg` from endpoint `from` as the GCS; return what the vehicle answered.
pub(crate) fn send(
    v: &mut Vehicle,
    from: impl Into<Origin>,
    msg: MavMessage,
    now_us: u64,
) -> Vec<Outgoing> {
    let mut out = Vec::new();
    v.handle_message(from, &GCS, &msg, now_us, &mut out);
    out
}

/// Poll the vehicle from `start_us` to `end_us` (inclusive) whenever it asks, the way the
/// app's timer does; return everything sent with its time.
pub(crate) fn run(v: &mut Vehicle, start_us: u64, end_us: u64) -> Vec<(u64, Outgoing)> {
    let mut sent = Vec::new();
    let mut out = Vec::new();
    let mut t = start_us;
    loop {
        t = t.max(v.next_poll_us());
        if t > end_us {
            break;
        }
        v.poll(t, &mut out);
        sent.extend(out.drain(..).map(|o| (t, o)));
        if v.next_poll_us() <= t {
            t += 1;
        }
    }
    sent
}

/// The head's frame period, µs (50 Hz).
pub(crate) const FRAME_US: u64 = 20_000;
/// Where head frames fall within their 20 ms period in [`run_with_head`], µs.
pub(crate) const FRAME_PHASE_US: u64 = 7_000;

/// Like [`run`], with a head frame ([`flying_state`]) every 20 ms at [`FRAME_PHASE_US`]
/// and a poll right after each, as the app does.
pub(crate) fn run_with_head(v: &mut Vehicle, start_us: u64, end_us: u64) -> Vec<(u64, Outgoing)> {
    let mut sent = Vec::new();
    let mut frame =
        start_us.saturating_sub(FRAME_PHASE_US).div_ceil(FRAME_US) * FRAME_US + FRAME_PHASE_US;
    let mut t = start_us;
    while t <= end_us {
        let until = frame.min(end_us + 1) - 1;
        if until >= t {
            sent.extend(run(v, t, until));
        }
        if frame > end_us {
            break;
        }
        v.update_state(&flying_state(frame));
        sent.extend(run(v, frame, frame));
        t = frame + 1;
        frame += FRAME_US;
    }
    sent
}

/// How many messages of `id` endpoint `ep` received (directly or through `Dest::All`).
pub(crate) fn count_for(sent: &[(u64, Outgoing)], ep: EndpointId, id: u32) -> usize {
    use mavlink::Message;
    sent.iter()
        .filter(|(_, o)| matches!(o.dest, Dest::All) || o.dest == Dest::Only(ep))
        .filter(|(_, o)| o.msg.message_id() == id)
        .count()
}

/// The COMMAND_ACKs in `out`.
pub(crate) fn acks(out: &[Outgoing]) -> Vec<dialect::COMMAND_ACK_DATA> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::COMMAND_ACK(a) => Some(a.clone()),
            _ => None,
        })
        .collect()
}

/// COMPONENT_ARM_DISARM with param1 (1 arm, 0 disarm) and param2 (a force code or 0).
pub(crate) fn arm_disarm(param1: f32, param2: f32) -> MavMessage {
    command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [param1, param2, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// The result of one command from [`A`].
pub(crate) fn result(v: &mut Vehicle, command: MavMessage) -> dialect::MavResult {
    acks(&send(v, A, command, 0))[0].result
}

/// Takes the STATUSTEXTs out of `out` (and drops the rest), as text.
pub(crate) fn drain_texts(out: &mut Vec<Outgoing>) -> Vec<String> {
    out.drain(..)
        .filter_map(|o| match o.msg {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_owned()),
            _ => None,
        })
        .collect()
}

/// MISSION_COUNT of `count` items of `mission_type`, for the vehicle.
pub(crate) fn mission_count(mission_type: dialect::MavMissionType, count: u16) -> MavMessage {
    MavMessage::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
        count,
        target_system: 1,
        target_component: 1,
        mission_type,
        opaque_id: 0,
    })
}
