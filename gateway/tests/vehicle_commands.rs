//! Commands: an ACK for every one, and what the implemented ones do.
#![allow(deprecated)]

mod vehicle_support;

use gateway::vehicle::{Dest, MODE_AUTO, MODE_MANUAL};
use mavlink::dialects::development::{
    self as dialect, MavCmd, MavMessage, MavModeFlag, MavProtocolCapability, MavResult,
};
use num_traits::FromPrimitive;
use vehicle_support::*;

fn p1(command: MavCmd, p1: f32) -> MavMessage {
    command_long(command, [p1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
}

fn heartbeat_of(out: &[gateway::vehicle::Outgoing]) -> Option<dialect::HEARTBEAT_DATA> {
    out.iter().find_map(|o| match &o.msg {
        MavMessage::HEARTBEAT(h) => Some(h.clone()),
        _ => None,
    })
}

#[test]
fn every_command_gets_one_ack_echoing_it_long_and_int() {
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    let mut n = 0;
    for id in 0..=u16::MAX as u32 {
        let Some(command) = MavCmd::from_u32(id) else {
            continue;
        };
        n += 1;
        let out = send(&mut v, A, command_long(command, [0.0; 7]), 0);
        let a = acks(&out);
        assert_eq!(a.len(), 1, "{command:?}");
        assert_eq!(a[0].command, command);
        assert_eq!(a[0].target_system, 255);
        assert_eq!(a[0].target_component, 190);
        // The ACK comes first and goes to the asker only.
        assert!(
            matches!(out[0].msg, MavMessage::COMMAND_ACK(_)),
            "{command:?}"
        );
        assert_eq!(out[0].dest, Dest::Only(A));

        let int = MavMessage::COMMAND_INT(dialect::COMMAND_INT_DATA {
            command,
            target_system: 1,
            target_component: 0,
            ..Default::default()
        });
        let a = acks(&send(&mut v, B, int, 0));
        assert_eq!(a.len(), 1, "{command:?} as COMMAND_INT");
        assert_eq!(a[0].command, command);
    }
    assert!(n > 100, "only {n} commands in the dialect?");
}

#[test]
fn unknown_commands_are_unsupported() {
    let mut v = vehicle();
    for command in [
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavCmd::MAV_CMD_DO_LAND_START,
        MavCmd::MAV_CMD_USER_1,
    ] {
        let a = acks(&send(&mut v, A, command_long(command, [0.0; 7]), 0));
        assert_eq!(
            a[0].result,
            MavResult::MAV_RESULT_UNSUPPORTED,
            "{command:?}"
        );
    }
    // QGroundControl's metadata requests: UNSUPPORTED at once.
    for id in [395.0, 397.0] {
        let a = acks(&send(&mut v, A, p1(MavCmd::MAV_CMD_REQUEST_MESSAGE, id), 0));
        assert_eq!(a[0].result, MavResult::MAV_RESULT_UNSUPPORTED);
    }
}

#[test]
fn autopilot_version_by_request_message_and_capabilities() {
    let mut v = vehicle();
    for msg in [
        p1(MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0),
        p1(MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0),
    ] {
        let out = send(&mut v, A, msg, 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
        let version = out
            .iter()
            .find_map(|o| match &o.msg {
                MavMessage::AUTOPILOT_VERSION(a) => Some(a.clone()),
                _ => None,
            })
            .expect("AUTOPILOT_VERSION follows");
        for cap in [
            MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2,
            MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
            MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
            MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
            MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
            MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
        ] {
            assert!(version.capabilities.contains(cap), "{cap:?}");
        }
        assert_ne!(version.uid, 0);
        assert_ne!(version.flight_sw_version, 0);
    }
}

#[test]
fn available_modes_lists_manual_and_auto() {
    let mut v = vehicle();
    let out = send(
        &mut v,
        A,
        command_long(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [435.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        0,
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let modes: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::AVAILABLE_MODES(m) => Some(m.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(modes.len(), 2);
    assert_eq!((modes[0].mode_index, modes[0].number_modes), (1, 2));
    assert_eq!(modes[0].custom_mode, MODE_MANUAL);
    assert_eq!(modes[0].mode_name.to_str().unwrap(), "MANUAL");
    assert_eq!((modes[1].mode_index, modes[1].custom_mode), (2, MODE_AUTO));
}

#[test]
fn request_message_sends_any_streamed_message_once() {
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    for id in [30u32, 24, 33, 74, 1, 2, 65, 36, 375, 29, 242, 245] {
        let out = send(&mut v, A, p1(MavCmd::MAV_CMD_REQUEST_MESSAGE, id as f32), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED, "{id}");
        use mavlink::Message;
        assert_eq!(
            out.iter().filter(|o| o.msg.message_id() == id).count(),
            1,
            "{id}"
        );
    }
}

#[test]
fn home_position_only_after_a_fix() {
    let mut v = vehicle();
    let mut state = flying_state(0);
    state.gps.fix = gateway::state::GpsFixType::NoFix;
    v.update_state(&state);
    let out = send(&mut v, A, p1(MavCmd::MAV_CMD_GET_HOME_POSITION, 0.0), 0);
    assert_eq!(
        acks(&out)[0].result,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    v.update_state(&flying_state(20_000));
    let mut later = flying_state(40_000);
    later.gps.lat_deg += 0.01; // home stays where the first fix was
    v.update_state(&later);
    let out = send(&mut v, A, p1(MavCmd::MAV_CMD_GET_HOME_POSITION, 0.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let home = out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::HOME_POSITION(h) => Some(h.clone()),
            _ => None,
        })
        .unwrap();
    assert_eq!(home.latitude, 387_369_000);
    assert_eq!(home.longitude, -91_427_000);
    assert_eq!(home.altitude, 120_000);
}

#[test]
fn do_set_home_moves_home_for_every_client() {
    use gateway::vehicle::StreamId;
    let home_of = |out: &[gateway::vehicle::Outgoing]| {
        out.iter().find_map(|o| match &o.msg {
            MavMessage::HOME_POSITION(h) => Some((o.dest, h.clone())),
            _ => None,
        })
    };
    let set_home = |p: [f32; 7]| command_long(MavCmd::MAV_CMD_DO_SET_HOME, p);
    let mut v = vehicle();
    // param1 = 1 (here) needs a 3-D fix.
    let mut no_fix = flying_state(0);
    no_fix.gps.fix = gateway::state::GpsFixType::Fix2d;
    v.update_state(&no_fix);
    let out = send(&mut v, A, set_home([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0);
    assert_eq!(
        acks(&out)[0].result,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(home_of(&out).is_none());
    // A given position (COMMAND_LONG: degrees, m MSL): every client is told.
    let out = send(
        &mut v,
        A,
        set_home([0.0, 0.0, 0.0, 0.0, 38.75, -9.125, 95.5]),
        0,
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let (dest, h) = home_of(&out).expect("HOME_POSITION follows");
    assert_eq!(dest, Dest::All);
    assert_eq!(
        (h.latitude, h.longitude, h.altitude),
        (387_500_000, -91_250_000, 95_500)
    );
    assert_eq!(
        texts(&out),
        vec![(Dest::All, "Home set: 38.750000 -9.125000 95.5 m".to_owned())]
    );
    // The streams and GLOBAL_POSITION_INT's relative altitude use it (120 m MSL - 95.5 m).
    v.update_state(&flying_state(20_000));
    let Some(MavMessage::GLOBAL_POSITION_INT(g)) =
        v.stream_message(StreamId::GlobalPositionInt, 20_000)
    else {
        panic!()
    };
    assert_eq!(g.relative_alt, 24_500);
    // The current position, with a fix (a first fix does not move a home already set).
    let mut here = flying_state(40_000);
    here.gps.lat_deg = 38.7;
    v.update_state(&here);
    let out = send(&mut v, A, set_home([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(home_of(&out).unwrap().1.latitude, 387_000_000);
    // COMMAND_INT: x/y in 1e7 degrees, full precision, in a global MSL frame only.
    let int = |frame, x: i32, y: i32| {
        MavMessage::COMMAND_INT(dialect::COMMAND_INT_DATA {
            command: MavCmd::MAV_CMD_DO_SET_HOME,
            frame,
            x,
            y,
            z: 101.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    };
    let global = || {
        int(
            dialect::MavFrame::MAV_FRAME_GLOBAL,
            387_369_123,
            -91_427_987,
        )
    };
    let out = send(&mut v, A, global(), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let h = home_of(&out).unwrap().1;
    assert_eq!(
        (h.latitude, h.longitude, h.altitude),
        (387_369_123, -91_427_987, 101_000)
    );
    // A relative-altitude frame: z above the present home (MAVProxy's map "Set Home" sends 0
    // to keep its altitude).
    let mut keep = int(
        dialect::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        387_000_001,
        -91_000_001,
    );
    if let MavMessage::COMMAND_INT(c) = &mut keep {
        c.z = -1.0;
    }
    let out = send(&mut v, A, keep, 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let h = home_of(&out).unwrap().1;
    assert_eq!(
        (h.latitude, h.longitude, h.altitude),
        (387_000_001, -91_000_001, 100_000)
    );
    assert_eq!(result(&mut v, global()), MavResult::MAV_RESULT_ACCEPTED);
    // Refused, home unchanged: a local frame, positions off the globe or unset, (0, 0), a
    // param1 that is neither 0 nor 1.
    for msg in [
        int(
            dialect::MavFrame::MAV_FRAME_LOCAL_NED,
            387_000_000,
            -91_000_000,
        ),
        int(dialect::MavFrame::MAV_FRAME_GLOBAL, i32::MAX, -91_000_000),
        set_home([0.0, 0.0, 0.0, 0.0, 91.0, 0.0, 10.0]),
        set_home([0.0, 0.0, 0.0, 0.0, 10.0, 181.0, 10.0]),
        set_home([0.0, 0.0, 0.0, 0.0, f32::NAN, 10.0, 10.0]),
        set_home([0.0, 0.0, 0.0, 0.0, 10.0, 10.0, f32::INFINITY]),
        set_home([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0]),
        set_home([0.5, 0.0, 0.0, 0.0, 10.0, 10.0, 10.0]),
    ] {
        let out = send(&mut v, A, msg.clone(), 0);
        assert_eq!(
            acks(&out)[0].result,
            MavResult::MAV_RESULT_DENIED,
            "{msg:?}"
        );
        assert!(home_of(&out).is_none());
    }
    let out = send(&mut v, A, p1(MavCmd::MAV_CMD_GET_HOME_POSITION, 0.0), 0);
    assert_eq!(home_of(&out).unwrap().1.latitude, 387_369_123);
    // Relative to a home that does not exist yet: refused.
    let mut fresh = vehicle();
    fresh.update_state(&no_fix);
    let relative = int(
        dialect::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        387_000_000,
        -91_000_000,
    );
    let out = send(&mut fresh, A, relative, 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
}

#[test]
fn arm_and_disarm_show_in_the_heartbeat() {
    let mut v = vehicle();
    // No head data yet: arming is refused, with a reason.
    let out = send(&mut v, A, p1(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0), 0);
    assert_eq!(
        acks(&out)[0].result,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(
        out.iter()
            .any(|o| matches!(o.msg, MavMessage::STATUSTEXT(_)))
    );
    assert!(!v.armed());

    v.update_state(&flying_state(0));
    let hb = heartbeat_of(&[gateway::vehicle::Outgoing {
        dest: Dest::All,
        msg: v.heartbeat(),
    }])
    .unwrap();
    assert!(
        !hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    let out = send(&mut v, A, p1(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(v.armed());
    let hb = heartbeat_of(&out).expect("a heartbeat confirms at once");
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(hb.system_status, dialect::MavState::MAV_STATE_ACTIVE);

    // (On the ground: in flight a disarm takes the force code, see below.)
    v.update_state(&parked_state(0));
    let out = send(&mut v, A, p1(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        !heartbeat_of(&out)
            .unwrap()
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    // Only exactly 1 and 0 arm and disarm: NaN (MAVLink's unset), 0.7 or 1.9 are neither.
    for p in [3.0, f32::NAN, 0.7, 1.9, -1.0] {
        let out = send(&mut v, A, p1(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED, "{p}");
        assert!(!v.armed(), "{p}");
    }
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    for p in [f32::NAN, 0.7, 0.3, -0.5] {
        let out = send(&mut v, A, p1(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED, "{p}");
        assert!(v.armed(), "{p}");
    }
}

fn texts(out: &[gateway::vehicle::Outgoing]) -> Vec<(Dest, String)> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some((o.dest, t.text.to_str().unwrap_or("").to_owned())),
            _ => None,
        })
        .collect()
}

#[test]
fn a_disarm_in_flight_needs_the_force_code() {
    use gateway::vehicle::commands::{DISARM_REFUSED_IN_FLIGHT, FORCE_DISARM};
    let disarm = |force: f32| arm_disarm(0.0, force);
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    let out = send(&mut v, A, p1(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);

    // Flying (17 m/s airspeed, 18 m/s over the ground): refused, said to the asker only, and
    // the vehicle stays armed (the heartbeat is not sent as a confirmation either).
    let out = send(&mut v, A, disarm(0.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_FAILED);
    assert_eq!(
        texts(&out),
        vec![(Dest::Only(A), DISARM_REFUSED_IN_FLIGHT.to_owned())]
    );
    assert!(DISARM_REFUSED_IN_FLIGHT.len() <= 50);
    assert!(v.armed());
    assert!(heartbeat_of(&out).is_none());
    // Either speed alone is flying: airspeed with no GPS fix, ground speed with the airspeed
    // sensor reading nothing.
    let mut no_gps = flying_state(0);
    no_gps.gps.fix = gateway::state::GpsFixType::NoFix;
    let mut no_air = flying_state(0);
    no_air.air.airspeed_m_s = 0.0;
    for s in [&no_gps, &no_air] {
        v.update_state(s);
        let out = send(&mut v, A, disarm(0.0), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_FAILED);
        assert!(v.armed());
    }
    // Not flying, so obeyed below: ground speed without a 3-D fix, airspeed from a failed
    // sensor, and speeds at the thresholds themselves (8 m/s air, 6 m/s ground).
    let mut no_fix = flying_state(0);
    no_fix.gps.fix = gateway::state::GpsFixType::Fix2d;
    no_fix.air.airspeed_m_s = 0.0;
    let mut bad_pitot = flying_state(0);
    bad_pitot.gps.speed_over_ground_m_s = 0.0;
    bad_pitot.sensors_ok = links::frame::SensorBits(
        links::frame::SensorBits::ALL.0 & !links::frame::SensorBits::DIFF_PRESSURE,
    );
    let mut at_thresholds = flying_state(0);
    at_thresholds.air.airspeed_m_s = 8.0;
    at_thresholds.gps.speed_over_ground_m_s = 6.0;
    // Just above either threshold: flying.
    let mut air_above = at_thresholds;
    air_above.air.airspeed_m_s = 8.01;
    let mut ground_above = at_thresholds;
    ground_above.gps.speed_over_ground_m_s = 6.01;
    for s in [&air_above, &ground_above] {
        v.update_state(s);
        let out = send(&mut v, A, disarm(0.0), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_FAILED);
    }
    for s in [&no_fix, &bad_pitot, &at_thresholds] {
        v.update_state(s);
        let out = send(&mut v, A, disarm(0.0), 0);
        assert_eq!(
            acks(&out)[0].result,
            MavResult::MAV_RESULT_ACCEPTED,
            "{s:?}"
        );
        assert!(!v.armed());
        let out = send(&mut v, A, arm_disarm(1.0, 2989.0), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
        assert!(v.armed());
    }
    v.update_state(&flying_state(0));
    // Any other param2 is no force code.
    let out = send(&mut v, A, disarm(21195.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_FAILED);
    assert!(v.armed());

    // The force code disarms in flight, and everyone is told.
    let out = send(&mut v, A, disarm(FORCE_DISARM), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!v.armed());
    assert_eq!(
        texts(&out),
        vec![(Dest::All, "Disarmed in flight (forced)".to_owned())]
    );
    assert!(
        !heartbeat_of(&out)
            .unwrap()
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    // Already disarmed: a plain disarm in flight is a no-op, accepted.
    let out = send(&mut v, A, disarm(0.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);

    // On the ground (the EXTENDED_SYS_STATE ON_GROUND case): a plain disarm is obeyed.
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let mut parked = flying_state(0);
    parked.gps.speed_over_ground_m_s = 0.2;
    parked.air.airspeed_m_s = 1.0;
    v.update_state(&parked);
    let out = send(&mut v, A, disarm(0.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!v.armed());
    assert_eq!(texts(&out), vec![(Dest::All, "Disarmed".to_owned())]);
}

#[test]
fn a_failed_pre_arm_check_refuses_to_arm_and_names_itself() {
    use gateway::state::GpsFixType;
    use gateway::vehicle::StreamId;
    use links::frame::SensorBits;
    use mavlink::dialects::development::MavSysStatusSensor as S;
    let arm = |force: f32| arm_disarm(1.0, force);
    let prearm_bit = |v: &gateway::vehicle::Vehicle| match v.stream_message(StreamId::SysStatus, 0)
    {
        Some(MavMessage::SYS_STATUS(st)) => {
            assert!(
                st.onboard_control_sensors_present
                    .contains(S::MAV_SYS_STATUS_PREARM_CHECK)
            );
            assert!(
                st.onboard_control_sensors_enabled
                    .contains(S::MAV_SYS_STATUS_PREARM_CHECK)
            );
            st.onboard_control_sensors_health
                .contains(S::MAV_SYS_STATUS_PREARM_CHECK)
        }
        other => panic!("{other:?}"),
    };
    let mut v = vehicle();
    assert!(!prearm_bit(&v), "no head data yet");
    let without = |bit: u8| {
        let mut s = flying_state(0);
        s.sensors_ok = SensorBits(SensorBits::ALL.0 & !bit);
        s
    };
    let mut cases = vec![
        (without(SensorBits::GYRO), "PreArm: gyro unhealthy"),
        (
            without(SensorBits::ACCEL),
            "PreArm: accelerometer unhealthy",
        ),
        (without(SensorBits::RC), "PreArm: no RC receiver signal"),
        (without(SensorBits::MAG), "PreArm: magnetometer unhealthy"),
        (without(SensorBits::BARO), "PreArm: barometer unhealthy"),
        (
            without(SensorBits::DIFF_PRESSURE),
            "PreArm: airspeed sensor unhealthy",
        ),
        (
            without(SensorBits::ADC),
            "PreArm: battery monitor unhealthy",
        ),
    ];
    let mut s = flying_state(0);
    s.attitude.healthy = false;
    cases.push((s, "PreArm: attitude not converged"));
    let mut s = flying_state(0);
    s.gps.fix = GpsFixType::Fix2d;
    cases.push((s, "PreArm: GPS has no 3-D fix"));
    for volts in [9.89, f64::NAN] {
        let mut s = flying_state(0);
        s.proc_battery.voltage_v = volts; // BATT_V_EMPTY is 9.9
        cases.push((s, "PreArm: battery below BATT_V_EMPTY"));
    }
    let mut s = flying_state(0);
    s.link.connected = false;
    cases.push((s, "PreArm: sensor head link down"));
    let run_checks = |v: &mut gateway::vehicle::Vehicle| {
        let out = send(v, A, p1(MavCmd::MAV_CMD_RUN_PREARM_CHECKS, 0.0), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
        texts(&out)
    };
    for (state, why) in &cases {
        v.update_state(state);
        assert!(!prearm_bit(&v), "{why}");
        // MAV_CMD_RUN_PREARM_CHECKS (MAVProxy's `arm prearms`) names it to the asker.
        assert_eq!(run_checks(&mut v), vec![(Dest::Only(A), (*why).to_owned())]);
        // Refused with the reason, to the asker; a param2 that is no force code changes
        // nothing.
        for force in [0.0, 1.0, 21195.0] {
            let out = send(&mut v, A, arm(force), 0);
            assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_FAILED, "{why}");
            assert_eq!(texts(&out), vec![(Dest::Only(A), (*why).to_owned())]);
            assert!(why.len() <= 50);
            assert!(!v.armed(), "{why}");
        }
    }
    // The force codes arm anyway (ArduPilot's 2989, MAVLink's 21196), and say so.
    for force in [2989.0, 21196.0] {
        v.update_state(&cases[2].0);
        let out = send(&mut v, A, arm(force), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
        assert!(v.armed());
        assert_eq!(
            texts(&out),
            vec![(Dest::All, "Armed (pre-arm checks forced)".to_owned())]
        );
        v.update_state(&parked_state(0));
        let out = send(&mut v, A, p1(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    }
    // Every check passing (the battery at BATT_V_EMPTY itself passes): ready, and a plain arm
    // is obeyed.
    let mut s = flying_state(0);
    s.proc_battery.voltage_v = f64::from(9.9f32);
    v.update_state(&s);
    assert!(prearm_bit(&v));
    assert_eq!(
        run_checks(&mut v),
        vec![(Dest::Only(A), "Pre-arm checks pass".to_owned())]
    );
    let out = send(&mut v, A, arm(0.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(texts(&out), vec![(Dest::All, "Armed".to_owned())]);
    // Armed, a check that fails later disarms nothing and arming again is a no-op. The
    // pre-arm bit stays set while armed, as ArduPilot reports it (the checks are behind us;
    // MAVSDK's `is_armable` stays true); the receiver's own health bit shows the loss.
    v.update_state(&cases[2].0);
    assert!(prearm_bit(&v));
    match v.stream_message(StreamId::SysStatus, 0) {
        Some(MavMessage::SYS_STATUS(st)) => assert!(
            !st.onboard_control_sensors_health
                .contains(S::MAV_SYS_STATUS_SENSOR_RC_RECEIVER)
        ),
        other => panic!("{other:?}"),
    }
    let out = send(&mut v, A, arm(0.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(v.armed());
    // Disarmed (forced: the state still flies), the failing check shows again.
    let out = send(&mut v, A, arm_disarm(0.0, 21196.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!v.armed());
    assert!(!prearm_bit(&v));
}

#[test]
fn arming_check_leaves_out_the_checks_it_clears_as_ardupilot_numbers_them() {
    use links::frame::SensorBits as B;
    let mut v = vehicle();
    let set = |v: &mut gateway::vehicle::Vehicle, mask: f32| {
        let _ = send(v, A, param_set("ARMING_CHECK", mask), 0);
        assert_eq!(v.params().value("ARMING_CHECK"), Some(mask));
    };
    // MAVProxy's `arm uncheck NAME` from the default 1: every bit of 25 but the one.
    let full = 33_554_430u32;
    for (sensor, bit, why) in [
        (B::RC, 1u32 << 6, "PreArm: no RC receiver signal"),
        (
            B::DIFF_PRESSURE,
            1 << 9,
            "PreArm: airspeed sensor unhealthy",
        ),
        (B::MAG, 1 << 2, "PreArm: magnetometer unhealthy"),
        (B::BARO, 1 << 1, "PreArm: barometer unhealthy"),
        (B::GYRO, 1 << 4, "PreArm: gyro unhealthy"),
        (B::ACCEL, 1 << 4, "PreArm: accelerometer unhealthy"),
        (B::ADC, 1 << 8, "PreArm: battery monitor unhealthy"),
    ] {
        let mut s = flying_state(0);
        s.sensors_ok = B(B::ALL.0 & !sensor);
        v.update_state(&s);
        set(&mut v, 1.0);
        assert_eq!(v.prearm_failure(), Some(why));
        set(&mut v, (full & !bit) as f32);
        assert_eq!(v.prearm_failure(), None, "{why}");
        // Only that check left: it runs.
        set(&mut v, bit as f32);
        assert_eq!(v.prearm_failure(), Some(why));
        // 0: none.
        set(&mut v, 0.0);
        assert_eq!(v.prearm_failure(), None, "{why}");
    }
    // The attitude filter under INS too; bit 0 with others is still every check.
    let mut s = flying_state(0);
    s.attitude.healthy = false;
    v.update_state(&s);
    set(&mut v, (full & !(1 << 4)) as f32);
    assert_eq!(v.prearm_failure(), None);
    set(&mut v, (1 << 4) as f32);
    assert_eq!(v.prearm_failure(), Some("PreArm: attitude not converged"));
    set(&mut v, 3.0);
    assert_eq!(v.prearm_failure(), Some("PreArm: attitude not converged"));
    // SYS_STATUS's pre-arm bit (QGroundControl's "Ready To Fly") follows the mask as the arm
    // does.
    let ready = |v: &gateway::vehicle::Vehicle| match v
        .stream_message(gateway::vehicle::StreamId::SysStatus, 0)
    {
        Some(MavMessage::SYS_STATUS(st)) => st.onboard_control_sensors_health.contains(
            mavlink::dialects::development::MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK,
        ),
        other => panic!("{other:?}"),
    };
    assert!(!ready(&v));
    set(&mut v, (full & !(1 << 4)) as f32);
    assert!(ready(&v));
    // A fraction rounds, as ArduPilot reads an integer parameter: 0.9 is 1, every check.
    set(&mut v, 0.9);
    assert_eq!(v.prearm_failure(), Some("PreArm: attitude not converged"));
    // GPS and the battery voltage by their bits too; the head link whatever the mask.
    let mut s = flying_state(0);
    s.gps.fix = gateway::state::GpsFixType::NoFix;
    s.proc_battery.voltage_v = 5.0;
    v.update_state(&s);
    set(&mut v, (full & !(1 << 3)) as f32);
    assert_eq!(
        v.prearm_failure(),
        Some("PreArm: battery below BATT_V_EMPTY")
    );
    set(&mut v, (full & !(1 << 3) & !(1 << 8)) as f32);
    assert_eq!(v.prearm_failure(), None);
    s.link.connected = false;
    v.update_state(&s);
    set(&mut v, 0.0);
    assert_eq!(v.prearm_failure(), Some("PreArm: sensor head link down"));
    // And the arm follows: refused with every check, obeyed with the failing one left out.
    let mut s = flying_state(0);
    s.sensors_ok = B(B::ALL.0 & !B::RC);
    v.update_state(&s);
    set(&mut v, 1.0);
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_FAILED
    );
    set(&mut v, (full & !(1 << 6)) as f32);
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
}

#[test]
fn a_failing_pre_arm_check_is_announced_when_it_changes_and_every_30_s_while_disarmed() {
    use links::frame::SensorBits;
    let mut v = vehicle();
    let prearm_texts = |v: &mut gateway::vehicle::Vehicle, state: &gateway::state::VehicleState| {
        v.update_state(state);
        let mut out = Vec::new();
        v.poll(state.t_us, &mut out);
        texts(&out)
            .into_iter()
            .filter(|(_, t)| t.starts_with("PreArm"))
            .map(|(dest, t)| {
                assert_eq!(dest, Dest::All);
                t
            })
            .collect::<Vec<_>>()
    };
    let at = |t_s: f64, rc: bool, attitude: bool| {
        let mut s = flying_state((t_s * 1e6) as u64);
        if !rc {
            s.sensors_ok = SensorBits(SensorBits::ALL.0 & !SensorBits::RC);
        }
        s.attitude.healthy = attitude;
        s
    };
    // Every check passing: nothing said.
    for t in 0..50 {
        assert!(prearm_texts(&mut v, &at(f64::from(t) * 0.02, true, true)).is_empty());
    }
    let rc = "PreArm: no RC receiver signal";
    assert_eq!(prearm_texts(&mut v, &at(1.0, false, true)), [rc]);
    for t in [1.02, 1.5, 10.0, 30.9] {
        assert!(prearm_texts(&mut v, &at(t, false, true)).is_empty(), "{t}");
    }
    // Still failing 30 s later: said again.
    assert_eq!(prearm_texts(&mut v, &at(31.0, false, true)), [rc]);
    // A new reason: said at once, but not twice within a second (told when it is up).
    assert!(prearm_texts(&mut v, &at(31.5, false, false)).is_empty());
    assert_eq!(
        prearm_texts(&mut v, &at(32.0, false, false)),
        ["PreArm: attitude not converged"]
    );
    // Passing, then failing again within the 30 s: news, told again.
    assert!(prearm_texts(&mut v, &at(40.0, true, true)).is_empty());
    assert_eq!(prearm_texts(&mut v, &at(41.0, false, true)), [rc]);
    // With the head link down no frame comes, and the polls carry on: told, then repeated.
    let mut down = at(42.0, true, true);
    down.link.connected = false;
    let link = "PreArm: sensor head link down";
    assert_eq!(prearm_texts(&mut v, &down), [link]);
    let mut polled = |t_s: f64| {
        let mut out = Vec::new();
        v.poll((t_s * 1e6) as u64, &mut out);
        texts(&out)
            .into_iter()
            .filter(|(_, t)| t.starts_with("PreArm"))
            .count()
    };
    assert_eq!(polled(50.0), 0);
    assert_eq!(polled(71.9), 0);
    assert_eq!(polled(72.0), 1);
    // The link back with a failing check: a change, told.
    assert_eq!(prearm_texts(&mut v, &at(73.0, false, true)), [rc]);
    // Armed (forced): no pre-arm texts, however long the check fails.
    let out = send(&mut v, A, arm_disarm(1.0, 2989.0), 73_000_000);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    for t in [74.0, 110.0, 150.0] {
        assert!(prearm_texts(&mut v, &at(t, false, false)).is_empty(), "{t}");
    }
}

#[test]
fn heartbeat_fields() {
    let mut v = vehicle();
    let MavMessage::HEARTBEAT(hb) = v.heartbeat() else {
        panic!("not a heartbeat")
    };
    assert_eq!(hb.mavtype, dialect::MavType::MAV_TYPE_FIXED_WING);
    assert_eq!(hb.autopilot, dialect::MavAutopilot::MAV_AUTOPILOT_GENERIC);
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    );
    assert_eq!(hb.custom_mode, MODE_MANUAL);
    assert_eq!(hb.mavlink_version, 3);
    assert_eq!(hb.system_status, dialect::MavState::MAV_STATE_BOOT);

    let mut s = flying_state(0);
    s.selector.auto_active = true;
    v.update_state(&s);
    let MavMessage::HEARTBEAT(hb) = v.heartbeat() else {
        panic!("not a heartbeat")
    };
    assert_eq!(hb.custom_mode, MODE_AUTO);
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    );
    assert_eq!(hb.system_status, dialect::MavState::MAV_STATE_STANDBY);

    s.link.connected = false;
    v.update_state(&s);
    let MavMessage::HEARTBEAT(hb) = v.heartbeat() else {
        panic!("not a heartbeat")
    };
    assert_eq!(hb.system_status, dialect::MavState::MAV_STATE_CRITICAL);
}

#[test]
fn set_mode_manual_accepted_auto_denied_with_reason() {
    let mut v = vehicle();
    let base = f32::from(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits());
    let manual = command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [base, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(
        acks(&send(&mut v, A, manual, 0))[0].result,
        MavResult::MAV_RESULT_ACCEPTED
    );

    let auto = command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [base, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let out = send(&mut v, A, auto, 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
    let text = out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap().to_string()),
            _ => None,
        })
        .expect("the denial says why");
    assert!(text.contains("AUTO"), "{text}");

    // MAVSDK's PX4-style hold(): DO_SET_MODE(129, 4, 3).
    let hold = command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [129.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(
        acks(&send(&mut v, A, hold, 0))[0].result,
        MavResult::MAV_RESULT_DENIED
    );
}

#[test]
fn timesync_and_ping_are_answered() {
    let mut v = vehicle();
    let out = send(
        &mut v,
        A,
        MavMessage::TIMESYNC(dialect::TIMESYNC_DATA {
            tc1: 0,
            ts1: 123_456_789,
            target_system: 0,
            target_component: 0,
        }),
        5_000_000,
    );
    let MavMessage::TIMESYNC(t) = &out[0].msg else {
        panic!("{out:?}")
    };
    assert_eq!(t.tc1, 5_000_000_000);
    assert_eq!(t.ts1, 123_456_789);
    assert_eq!(out[0].dest, Dest::Only(A));
    // A timesync answer (tc1 ≠ 0) is not answered again.
    let answer = MavMessage::TIMESYNC(dialect::TIMESYNC_DATA {
        tc1: 7,
        ts1: 8,
        target_system: 1,
        target_component: 1,
    });
    assert!(send(&mut v, A, answer, 0).is_empty());

    let out = send(
        &mut v,
        B,
        MavMessage::PING(dialect::PING_DATA {
            time_usec: 42,
            seq: 9,
            target_system: 0,
            target_component: 0,
        }),
        0,
    );
    let MavMessage::PING(p) = &out[0].msg else {
        panic!("{out:?}")
    };
    assert_eq!(
        (p.time_usec, p.seq, p.target_system, p.target_component),
        (42, 9, 255, 190)
    );
    assert_eq!(out[0].dest, Dest::Only(B));
}

#[test]
fn ftp_is_refused_at_once() {
    let mut v = vehicle();
    let mut payload = [0u8; 251];
    payload[0..2].copy_from_slice(&7u16.to_le_bytes());
    payload[3] = 4; // OpenFileRO
    let out = send(
        &mut v,
        A,
        MavMessage::FILE_TRANSFER_PROTOCOL(dialect::FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: 1,
            target_component: 1,
            payload,
        }),
        0,
    );
    let MavMessage::FILE_TRANSFER_PROTOCOL(f) = &out[0].msg else {
        panic!("{out:?}")
    };
    assert_eq!(u16::from_le_bytes([f.payload[0], f.payload[1]]), 8);
    assert_eq!(f.payload[3], 129); // NAK
    assert_eq!(f.payload[5], 4); // for OpenFileRO
    assert_eq!(f.target_system, 255);
}

#[test]
fn request_message_param_value_by_index() {
    let mut v = vehicle();
    let out = send(
        &mut v,
        A,
        command_long(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [22.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        0,
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::PARAM_VALUE(p) if p.param_index == 2))
    );
    let out = send(
        &mut v,
        A,
        command_long(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [22.0, 9999.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        0,
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
}

#[test]
fn legacy_set_mode_explains_a_refused_auto() {
    let mut v = vehicle();
    let set_mode = |custom_mode| {
        MavMessage::SET_MODE(dialect::SET_MODE_DATA {
            custom_mode,
            target_system: 1,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        })
    };
    assert!(send(&mut v, A, set_mode(MODE_MANUAL), 0).is_empty());
    let out = send(&mut v, A, set_mode(MODE_AUTO), 0);
    assert!(out.iter().any(
        |o| matches!(&o.msg, MavMessage::STATUSTEXT(s) if s.text.to_str().unwrap().starts_with("AUTO denied: "))
    ));
    // The gateway does not ask the head for Auto (what it reports would be Manual anyway:
    // no head frame has come).
    assert_eq!(v.head_request().mode, links::frame::RequestedMode::Manual);
    assert_eq!(v.custom_mode(), MODE_MANUAL);
}
