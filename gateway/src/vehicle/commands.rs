//! Commands: every COMMAND_LONG / COMMAND_INT gets a COMMAND_ACK echoing its `command`, at
//! once and from the autopilot component; what is not implemented is
//! `MAV_RESULT_UNSUPPORTED`, never silence (QGroundControl waits 1.2 s, MAVSDK 0.5 s).
//!
//! Replies that carry data (REQUEST_MESSAGE and friends) follow their ACK, as the command
//! protocol asks.

use mavlink::MavHeader;
use mavlink::dialects::development::{self as dialect, MavCmd, MavMessage, MavResult};

use super::control::Sender;
use super::streams::{RateOverride, StreamId};
use super::telemetry::in_air;
use super::{Dest, EndpointId, Origin, Outgoing, Vehicle};
use crate::state::GpsFixType;

/// A command, from either COMMAND_LONG or COMMAND_INT, with its parameters as floats
/// (COMMAND_INT's x/y scaled back from 1e7 degrees only where a command needs them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The command.
    pub command: MavCmd,
    /// Parameters 1–7 (for COMMAND_INT, 5 and 6 are the raw x and y as floats, and NaN where
    /// they are INT32_MAX, the message's "unset" for its integer parameters).
    pub params: [f32; 7],
    /// Came as COMMAND_INT.
    pub is_int: bool,
    /// COMMAND_INT's x and y as latitude and longitude, 1e7 degrees, when its frame is a
    /// global one and both are set, with whether its z is relative to home
    /// (`MAV_FRAME_GLOBAL_RELATIVE_ALT`, `_INT`) or above mean sea level (`MAV_FRAME_GLOBAL`,
    /// `_INT`).
    pub position_e7: Option<(i32, i32, bool)>,
}

impl Command {
    /// From a COMMAND_LONG.
    pub fn from_long(c: &dialect::COMMAND_LONG_DATA) -> Self {
        Command {
            command: c.command,
            params: [
                c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
            ],
            is_int: false,
            position_e7: None,
        }
    }

    /// From a COMMAND_INT.
    pub fn from_int(c: &dialect::COMMAND_INT_DATA) -> Self {
        Command {
            command: c.command,
            params: [
                c.param1,
                c.param2,
                c.param3,
                c.param4,
                int_param(c.x),
                int_param(c.y),
                c.z,
            ],
            is_int: true,
            position_e7: {
                use dialect::MavFrame as F;
                let relative = match c.frame {
                    F::MAV_FRAME_GLOBAL | F::MAV_FRAME_GLOBAL_INT => Some(false),
                    F::MAV_FRAME_GLOBAL_RELATIVE_ALT | F::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => {
                        Some(true)
                    }
                    _ => None,
                };
                relative
                    .filter(|_| c.x != i32::MAX && c.y != i32::MAX)
                    .map(|relative| (c.x, c.y, relative))
            },
        }
    }
}

/// COMMAND_INT's x or y as a float parameter: INT32_MAX marks it unset, as NaN does a float
/// parameter (the message's definition).
fn int_param(v: i32) -> f32 {
    if v == i32::MAX { f32::NAN } else { v as f32 }
}

/// The COMMAND_ACK for `command` to the sender of `header`.
pub fn ack(command: MavCmd, result: MavResult, header: &MavHeader) -> MavMessage {
    MavMessage::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: header.system_id.min(255) as u8,
        target_component: header.component_id,
    })
}

/// The capabilities AUTOPILOT_VERSION announces.
#[allow(deprecated)] // PARAM_FLOAT is what QGroundControl and MAVSDK look for.
pub fn capabilities() -> dialect::MavProtocolCapability {
    use dialect::MavProtocolCapability as C;
    C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | C::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | C::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        | C::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
}

/// This crate's version as `flight_sw_version` (major, minor, patch, type = official).
pub fn flight_sw_version() -> u32 {
    let mut parts = env!("CARGO_PKG_VERSION")
        .split('.')
        .map(|p| p.parse::<u32>().unwrap_or(0).min(255));
    let major = parts.next().unwrap_or(0);
    let minor = parts.next().unwrap_or(0);
    let patch = parts.next().unwrap_or(0);
    (major << 24) | (minor << 16) | (patch << 8) | 255
}

/// The AUTOPILOT_VERSION message of a vehicle with this uid.
pub fn autopilot_version(uid: u64) -> MavMessage {
    MavMessage::AUTOPILOT_VERSION(dialect::AUTOPILOT_VERSION_DATA {
        capabilities: capabilities(),
        uid,
        flight_sw_version: flight_sw_version(),
        middleware_sw_version: 0,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: [0; 8],
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
        uid2: [0; 18],
    })
}

/// The modes AVAILABLE_MODES lists, in `mode_index` order.
pub use super::control::MODES;

fn available_mode(v: &Vehicle, index: usize) -> Option<MavMessage> {
    super::control::available_mode(index, v.config.mode_numbering)
}

/// MAVLink-FTP opcodes and NAK error codes this vehicle uses.
mod ftp {
    pub(super) const OP_TERMINATE_SESSION: u8 = 1;
    pub(super) const OP_RESET_SESSIONS: u8 = 2;
    pub(super) const OP_ACK: u8 = 128;
    pub(super) const OP_NAK: u8 = 129;
    pub(super) const ERR_FILE_NOT_FOUND: u8 = 10;
}

/// The answer to a MAVLink-FTP request: this vehicle has no file system, so every request
/// is refused at once with a NAK (file not found). MAVProxy then falls back to
/// PARAM_REQUEST_LIST straight away instead of trying FTP for ~11 s. Session resets get an
/// ACK; replies (ACK/NAK from elsewhere) get nothing.
pub fn ftp_nak(
    request: &dialect::FILE_TRANSFER_PROTOCOL_DATA,
    header: &MavHeader,
) -> Option<dialect::FILE_TRANSFER_PROTOCOL_DATA> {
    let p = &request.payload;
    let opcode = p[3];
    if opcode == ftp::OP_ACK || opcode == ftp::OP_NAK {
        return None;
    }
    let seq = u16::from_le_bytes([p[0], p[1]]).wrapping_add(1);
    let mut payload = [0u8; 251];
    payload[0..2].copy_from_slice(&seq.to_le_bytes());
    payload[2] = p[2]; // session
    payload[5] = opcode; // req_opcode
    if opcode == ftp::OP_TERMINATE_SESSION || opcode == ftp::OP_RESET_SESSIONS {
        payload[3] = ftp::OP_ACK;
        payload[4] = 0;
    } else {
        payload[3] = ftp::OP_NAK;
        payload[4] = 1; // size
        payload[12] = ftp::ERR_FILE_NOT_FOUND;
    }
    Some(dialect::FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: header.system_id.min(255) as u8,
        target_component: header.component_id,
        payload,
    })
}

/// The answer to MAV_CMD_DO_SET_HOME in Auto while the geofence has a ceiling or radius:
/// they are from home, and the client flying the aircraft must not move them.
pub const HOME_LOCKED_TEXT: &str = "Home not moved in Auto: the geofence is from it";

/// The home MAV_CMD_DO_SET_HOME asks for: param1 = 1 the current GPS position (a 3-D fix
/// needed: TEMPORARILY_REJECTED without), else latitude, longitude (param5/6, degrees; x/y in
/// 1e7 degrees for COMMAND_INT, whose frame must then be a global one) and altitude (param7,
/// m: above mean sea level, or for COMMAND_INT in a relative-altitude frame above the present
/// home, so that MAVProxy's map "Set Home" with 0 keeps the home's altitude). A position off
/// the globe or not finite, or relative with no home yet, is DENIED.
fn home_of(v: &Vehicle, cmd: &Command) -> Result<super::telemetry::Home, MavResult> {
    let p = cmd.params;
    if p[0] == 1.0 {
        return match &v.state {
            Some(s) if matches!(s.gps.fix, GpsFixType::Fix3d | GpsFixType::Dgps) => {
                Ok(super::telemetry::Home::from_state(s))
            }
            _ => Err(MavResult::MAV_RESULT_TEMPORARILY_REJECTED),
        };
    }
    if p[0] != 0.0 {
        return Err(MavResult::MAV_RESULT_DENIED);
    }
    let (lat_deg, lon_deg, alt_base_m) = match cmd.position_e7 {
        Some((x, y, relative)) => {
            let base = match (relative, &v.home) {
                (false, _) => 0.0,
                (true, Some(home)) => home.alt_msl_m,
                (true, None) => return Err(MavResult::MAV_RESULT_DENIED),
            };
            (f64::from(x) * 1e-7, f64::from(y) * 1e-7, base)
        }
        None if cmd.is_int => return Err(MavResult::MAV_RESULT_DENIED),
        None => (f64::from(p[4]), f64::from(p[5]), 0.0),
    };
    let alt_msl_m = alt_base_m + f64::from(p[6]);
    if !super::telemetry::on_globe(lat_deg, lon_deg, alt_msl_m)
        || (lat_deg == 0.0 && lon_deg == 0.0)
    {
        return Err(MavResult::MAV_RESULT_DENIED);
    }
    Ok(super::telemetry::Home {
        lat_deg,
        lon_deg,
        alt_msl_m,
        unix_time_us: v.state.as_ref().and_then(|s| s.gps.unix_time_us),
    })
}

/// COMPONENT_ARM_DISARM's param1 as 1 (arm), 0 (disarm) or -1 (neither).
fn arm_request(param1: f32) -> i8 {
    if param1 == 1.0 {
        1
    } else if param1 == 0.0 {
        0
    } else {
        -1
    }
}

/// Handle one command: the ACK and any reply go to the sender.
pub(super) fn handle(
    v: &mut Vehicle,
    origin: Origin,
    header: &MavHeader,
    cmd: &Command,
    now_us: u64,
    out: &mut Vec<Outgoing>,
) {
    let from = origin.endpoint;
    let reply = Dest::Only(from);
    let who = Sender::of(header, origin.signed);
    let mut follow: [Option<MavMessage>; 2] = [None, None];
    // Where `follow` goes: the asker, unless every client must learn it.
    let mut follow_to = reply;
    let mut text: Option<(dialect::MavSeverity, String, Dest)> = None;
    // What the command's doing sends, after the ACK.
    let mut later = Vec::new();
    let p = cmd.params;
    let result = match cmd.command {
        MavCmd::MAV_CMD_REQUEST_MESSAGE => {
            let id = p[0];
            if !(id.is_finite() && id >= 0.0 && id.fract() == 0.0) {
                MavResult::MAV_RESULT_DENIED
            } else {
                match id as u32 {
                    // A MAVLink 1 endpoint cannot carry it.
                    id if !v.carries(from, id) => MavResult::MAV_RESULT_UNSUPPORTED,
                    435 => {
                        // AVAILABLE_MODES: param2 = 0 all, else that 1-based index.
                        let which = p[1] as usize;
                        if which == 0 {
                            out.push(Outgoing {
                                dest: reply,
                                msg: ack(cmd.command, MavResult::MAV_RESULT_ACCEPTED, header),
                            });
                            for i in 0..MODES.len() {
                                if let Some(msg) = available_mode(v, i) {
                                    out.push(Outgoing { dest: reply, msg });
                                }
                            }
                            return;
                        } else if which <= MODES.len() {
                            follow[0] = available_mode(v, which - 1);
                            MavResult::MAV_RESULT_ACCEPTED
                        } else {
                            MavResult::MAV_RESULT_DENIED
                        }
                    }
                    id => match v.requested_message(id, p[1], now_us) {
                        Some(Ok(msg)) => {
                            follow[0] = Some(msg);
                            if id == StreamId::BatteryStatus.message_id() {
                                // Both batteries, as the stream sends them.
                                follow[1] = v.actuation_battery_status(now_us);
                            }
                            MavResult::MAV_RESULT_ACCEPTED
                        }
                        Some(Err(result)) => result,
                        None => MavResult::MAV_RESULT_UNSUPPORTED,
                    },
                }
            }
        }
        MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
            if p[0] as i32 == 1 {
                follow[0] = Some(autopilot_version(v.uid()));
                MavResult::MAV_RESULT_ACCEPTED
            } else {
                MavResult::MAV_RESULT_ACCEPTED
            }
        }
        // A MAVLink 1 endpoint answers as a MAVLink 1 system does (the spec's NACK).
        MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION if !v.carries(from, 300) => {
            MavResult::MAV_RESULT_UNSUPPORTED
        }
        MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION => {
            follow[0] = Some(protocol_version());
            MavResult::MAV_RESULT_ACCEPTED
        }
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
            let interval = p[1];
            match (StreamId::from_message_id(p[0] as u32), interval) {
                // -1 disables, 0 restores the default, a positive value is the interval in
                // µs; anything else (between -1 and 0, below -1, NaN) is no interval.
                (Some(id), i)
                    if i.is_finite() && (i == -1.0 || i >= 0.0) && v.carries(from, p[0] as u32) =>
                {
                    let rate = if i == -1.0 {
                        RateOverride::Disabled
                    } else if i == 0.0 {
                        RateOverride::Default
                    } else {
                        RateOverride::IntervalUs(i.round() as u64)
                    };
                    v.set_endpoint_rate(from, id, rate, now_us);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                _ => MavResult::MAV_RESULT_DENIED,
            }
        }
        MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
            follow[0] = Some(v.message_interval(from, p[0] as u32));
            MavResult::MAV_RESULT_ACCEPTED
        }
        MavCmd::MAV_CMD_GET_HOME_POSITION => match v.home_position(now_us) {
            Some(msg) => {
                follow[0] = Some(msg);
                MavResult::MAV_RESULT_ACCEPTED
            }
            None => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        },
        // param1 exactly 1 arms and exactly 0 disarms (as ArduPilot reads it): a NaN, 0.7 or
        // 1.9 is no arming command at all.
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => match arm_request(p[0]) {
            1 if v.state.is_none() => {
                text = Some((
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    "PreArm: no data from the sensor head".into(),
                    reply,
                ));
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            }
            1 if !v.armed && v.calibration.running().is_some() => {
                // Not even forced: the calibration would take the engine's shaking, or the
                // take-off, for the sensor's offsets.
                text = Some((
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    ARM_REFUSED_CALIBRATING.into(),
                    reply,
                ));
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            }
            1 if !v.armed && !FORCE_ARM.contains(&p[1]) && v.prearm_failure().is_some() => {
                // As ArduPilot: a failed pre-arm check refuses, naming the check; the
                // force code arms anyway.
                let why = v.prearm_failure().unwrap_or_default();
                text = Some((
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    why.into(),
                    reply,
                ));
                MavResult::MAV_RESULT_FAILED
            }
            0 if v.armed && p[1] != FORCE_DISARM && v.state.as_ref().is_some_and(in_air) => {
                // As ArduPlane and PX4 do: a ground station's disarm in flight would cut an
                // Auto throttle, so it takes the force code. The pilot's switch to Manual
                // gives the throttle back to the stick without it.
                if let Some(s) = &v.state {
                    tracing::info!(
                        airspeed_m_s = s.air.airspeed_m_s,
                        ground_speed_m_s = s.gps.speed_over_ground_m_s,
                        "disarm refused: in flight"
                    );
                }
                text = Some((
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    DISARM_REFUSED_IN_FLIGHT.into(),
                    reply,
                ));
                MavResult::MAV_RESULT_FAILED
            }
            1 | 0 => {
                let arm = p[0] == 1.0;
                if v.armed != arm {
                    v.armed = arm;
                    v.apply_arming();
                    text = Some((
                        dialect::MavSeverity::MAV_SEVERITY_INFO,
                        if arm && v.prearm_failure().is_some() {
                            "Armed (pre-arm checks forced)"
                        } else if arm {
                            "Armed"
                        } else if v.state.as_ref().is_some_and(in_air) {
                            "Disarmed in flight (forced)"
                        } else {
                            "Disarmed"
                        }
                        .into(),
                        Dest::All,
                    ));
                }
                // The heartbeat is the confirmation clients wait for: send one now.
                follow[0] = Some(v.heartbeat());
                MavResult::MAV_RESULT_ACCEPTED
            }
            _ => MavResult::MAV_RESULT_DENIED,
        },
        // QGroundControl's "Reset all to firmware's defaults" (param1 = 2); reading and
        // writing the store (0, 1) have nothing to do: every PARAM_SET is stored as it comes.
        MavCmd::MAV_CMD_PREFLIGHT_STORAGE => match p[0] {
            0.0 | 1.0 => MavResult::MAV_RESULT_ACCEPTED,
            // Limits, trims, the slew and the selector's bounds change at once: only
            // disarmed, on the ground and in Manual (no output of the gateway's in use).
            2.0 if v.armed
                || v.state.as_ref().is_some_and(in_air)
                || v.reported_mode() == super::modes::FlightMode::Auto
                || v.head_request().mode == links::frame::RequestedMode::Auto =>
            {
                text = Some((
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    "Parameters not reset: disarm, land, Manual first".into(),
                    reply,
                ));
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            }
            2.0 => {
                let mut changes = Vec::new();
                let n = v.reset_params(now_us, &mut changes);
                out.push(Outgoing {
                    dest: reply,
                    msg: ack(cmd.command, MavResult::MAV_RESULT_ACCEPTED, header),
                });
                out.extend(changes);
                out.extend(v.statustext_to(
                    Dest::All,
                    dialect::MavSeverity::MAV_SEVERITY_NOTICE,
                    &format!("Parameters reset to defaults ({n} changed)"),
                ));
                return;
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        },
        MavCmd::MAV_CMD_PREFLIGHT_CALIBRATION => {
            let (result, why) = v.calibration_request(&p, reply, now_us);
            text = why;
            result
        }
        MavCmd::MAV_CMD_RUN_PREARM_CHECKS => {
            // MAVProxy's `arm prearms`: the result as a text to the asker (and in SYS_STATUS
            // while disarmed).
            text = Some(match v.prearm_failure() {
                Some(why) => (
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    why.into(),
                    reply,
                ),
                None => (
                    dialect::MavSeverity::MAV_SEVERITY_INFO,
                    PREARM_PASS.into(),
                    reply,
                ),
            });
            MavResult::MAV_RESULT_ACCEPTED
        }
        MavCmd::MAV_CMD_DO_SET_MODE => {
            let mode = super::modes::parse_do_set_mode(p[0], p[1], p[2], v.config.mode_numbering);
            let (result, why) = v.mode_request(mode, who, reply, now_us);
            text = why;
            if result == MavResult::MAV_RESULT_ACCEPTED {
                // The heartbeat that follows shows the mode the head is in (the change
                // follows on the next head frame).
                follow[0] = Some(v.heartbeat());
            }
            result
        }
        MavCmd::MAV_CMD_DO_SET_SERVO => {
            let output = p[0];
            let cmds = if (1.0..=8.0).contains(&output) && output.fract() == 0.0 {
                Ok(vec![super::actuators::OutputCommand {
                    output: output as u8,
                    us: p[1],
                }])
            } else {
                Err(super::actuators::ActuatorError::NoSuchOutput(
                    if output.is_finite() {
                        output.clamp(0.0, 1e6) as u32
                    } else {
                        0
                    },
                ))
            };
            let (result, why) = v.actuator_request(cmds, &[], who, now_us);
            text = why.map(|(s, t)| (s, t, reply));
            result
        }
        MavCmd::MAV_CMD_DO_SET_ACTUATOR => {
            let cmds = super::actuators::from_set_actuator(&p, |o| v.output_limits(o));
            let (result, why) = v.actuator_request(cmds, &[], who, now_us);
            text = why.map(|(s, t)| (s, t, reply));
            result
        }
        MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT => {
            let seq = p[0];
            if seq.is_finite()
                && seq >= 0.0
                && seq <= f32::from(u16::MAX)
                && v.missions.set_current(seq as u16)
            {
                follow[0] = Some(v.missions.mission_current());
                MavResult::MAV_RESULT_ACCEPTED
            } else {
                MavResult::MAV_RESULT_DENIED
            }
        }
        MavCmd::MAV_CMD_DO_SET_HOME if v.home_locked() => {
            text = Some((
                dialect::MavSeverity::MAV_SEVERITY_WARNING,
                HOME_LOCKED_TEXT.to_owned(),
                reply,
            ));
            MavResult::MAV_RESULT_DENIED
        }
        MavCmd::MAV_CMD_DO_SET_HOME => match home_of(v, cmd) {
            Ok(home) => {
                // Every client learns the new home (HOME_POSITION and a text), as from the
                // first fix.
                text = Some((
                    dialect::MavSeverity::MAV_SEVERITY_INFO,
                    home.announcement(),
                    Dest::All,
                ));
                v.home = Some(home);
                // The ceiling and the radius are from home.
                v.fence_check(now_us);
                follow[0] = v.home_position(now_us);
                follow_to = Dest::All;
                MavResult::MAV_RESULT_ACCEPTED
            }
            Err(result) => result,
        },
        MavCmd::MAV_CMD_DO_FENCE_ENABLE => {
            let (result, said) = v.fence_enable_command(p[0], reply, now_us, &mut later);
            text = Some(said);
            result
        }
        MavCmd::MAV_CMD_MISSION_START => {
            // pymavlink's `set_mode_auto()`, ArduPilot's way into AUTO: an Auto request like
            // DO_SET_MODE's, through the same gates. A first item other than 0 must be a
            // stored one; it becomes the current item once Auto is granted.
            let first = p[0];
            let first_ok = first == 0.0
                || (first.is_finite()
                    && first >= 0.0
                    && first.fract() == 0.0
                    && f64::from(first)
                        < v.missions.items(super::mission::MissionKind::Mission).len() as f64);
            if first_ok {
                let (result, why) =
                    v.mode_request(Ok(super::modes::FlightMode::Auto), who, reply, now_us);
                text = why;
                if result == MavResult::MAV_RESULT_ACCEPTED {
                    if first > 0.0 {
                        v.missions.set_current(first as u16);
                        follow[1] = Some(v.missions.mission_current());
                    }
                    follow[0] = Some(v.heartbeat());
                }
                result
            } else {
                text = Some((
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    format!("Mission start refused: no item {first}"),
                    reply,
                ));
                MavResult::MAV_RESULT_DENIED
            }
        }
        MavCmd::MAV_CMD_DO_SET_STANDARD_MODE => {
            let mode = super::modes::parse_standard_mode(p[0]);
            let (result, why) = v.mode_request(mode, who, reply, now_us);
            text = why;
            result
        }
        _ => MavResult::MAV_RESULT_UNSUPPORTED,
    };
    out.push(Outgoing {
        dest: reply,
        msg: ack(cmd.command, result, header),
    });
    for msg in follow.into_iter().flatten() {
        out.push(Outgoing {
            dest: follow_to,
            msg,
        });
    }
    out.append(&mut later);
    if let Some((severity, text, dest)) = text {
        out.extend(v.statustext_to(dest, severity, &text));
    }
}

/// PROTOCOL_VERSION: MAVLink 2.0 (versions ×100).
pub fn protocol_version() -> MavMessage {
    MavMessage::PROTOCOL_VERSION(dialect::PROTOCOL_VERSION_DATA {
        version: 200,
        min_version: 100,
        max_version: 200,
        spec_version_hash: [0; 8],
        library_version_hash: [0; 8],
    })
}

impl Vehicle {
    /// This vehicle's AUTOPILOT_VERSION uid.
    pub fn uid(&self) -> u64 {
        if self.config.uid != 0 {
            self.config.uid
        } else {
            // "SENSHEAD" with the system id in the low byte.
            0x5345_4E53_4845_4100 | u64::from(self.config.system_id)
        }
    }

    /// The message REQUEST_MESSAGE asks for: `Some(Ok)` to send, `Some(Err)` for a known
    /// message that cannot be sent now, `None` for one this vehicle does not provide.
    fn requested_message(
        &self,
        id: u32,
        param2: f32,
        now_us: u64,
    ) -> Option<Result<MavMessage, MavResult>> {
        match id {
            0 => Some(Ok(self.heartbeat())),
            // PARAM_VALUE: param2 is the index.
            22 => Some(
                Some(param2)
                    .filter(|i| i.is_finite() && *i >= 0.0 && (*i as usize) < self.params.count())
                    .map(|i| self.param_value(i as usize))
                    .ok_or(MavResult::MAV_RESULT_DENIED),
            ),
            148 => Some(Ok(autopilot_version(self.uid()))),
            300 => Some(Ok(protocol_version())),
            436 => Some(Ok(self.current_mode())),
            350 => Some(Ok(self.cycle_stats_message(now_us))),
            244 => Some(Ok(self.message_interval_any(param2 as u32))),
            _ => {
                let stream = StreamId::from_message_id(id)?;
                Some(
                    self.stream_message(stream, now_us)
                        .ok_or(MavResult::MAV_RESULT_FAILED),
                )
            }
        }
    }

    fn home_position(&self, now_us: u64) -> Option<MavMessage> {
        self.stream_message(StreamId::HomePosition, now_us)
    }

    /// The `custom_mode` of the mode the head is in, in the configured numbering.
    pub fn custom_mode(&self) -> u32 {
        super::modes::custom_mode(self.reported_mode(), self.config.mode_numbering)
    }

    /// MESSAGE_INTERVAL for `message_id` as seen by endpoint `from`.
    fn message_interval(&self, from: EndpointId, message_id: u32) -> MavMessage {
        let interval_us = match StreamId::from_message_id(message_id) {
            Some(id) => match self.stream_interval_us(from, id) {
                Some(us) => us.min(i32::MAX as u64) as i32,
                None => -1,
            },
            None if message_id == 0 => super::streams::HEARTBEAT_INTERVAL_US as i32,
            None => 0,
        };
        MavMessage::MESSAGE_INTERVAL(dialect::MESSAGE_INTERVAL_DATA {
            interval_us,
            message_id: message_id.min(u32::from(u16::MAX)) as u16,
        })
    }

    /// MESSAGE_INTERVAL of the default rate (REQUEST_MESSAGE has no endpoint context).
    fn message_interval_any(&self, message_id: u32) -> MavMessage {
        let interval_us = match StreamId::from_message_id(message_id) {
            Some(id) => super::streams::interval_us(self.rates.get(id))
                .map_or(-1, |us| us.min(i32::MAX as u64) as i32),
            None if message_id == 0 => super::streams::HEARTBEAT_INTERVAL_US as i32,
            None => 0,
        };
        MavMessage::MESSAGE_INTERVAL(dialect::MESSAGE_INTERVAL_DATA {
            interval_us,
            message_id: message_id.min(u32::from(u16::MAX)) as u16,
        })
    }
}

/// COMPONENT_ARM_DISARM's param2 that disarms in flight too (MAVLink's `MAV_CMD_COMPONENT_ARM_DISARM`
/// force value, as ArduPilot, PX4, MAVSDK's `kill` and MAVProxy's `disarm force` use it).
pub const FORCE_DISARM: f32 = 21196.0;
/// The answer to MAV_CMD_RUN_PREARM_CHECKS when every check passes.
pub const PREARM_PASS: &str = "Pre-arm checks pass";
/// COMPONENT_ARM_DISARM's param2 values that arm although a pre-arm check fails: ArduPilot's
/// 2989 (MAVProxy's `arm throttle force`) and MAVLink's 21196.
pub const FORCE_ARM: [f32; 2] = [2989.0, FORCE_DISARM];
/// The STATUSTEXT that answers an arming refused while a calibration runs.
pub const ARM_REFUSED_CALIBRATING: &str = "Arming refused: calibration running";
/// The STATUSTEXT that answers a disarm refused in flight (one text: within 50 characters).
pub const DISARM_REFUSED_IN_FLIGHT: &str = "Disarm refused: in flight (force: param2 21196)";
