//! What the streamed messages say about a known state.
#![allow(deprecated)]

mod vehicle_support;

use gateway::state::GpsFixType;
use gateway::vehicle::{Dest, Outgoing, StreamId, VehicleEvent};
use links::frame::SensorBits;
use mavlink::dialects::development::{self as dialect, MavMessage, MavSysStatusSensor as S};
use vehicle_support::*;

fn sys_status(v: &gateway::vehicle::Vehicle) -> dialect::SYS_STATUS_DATA {
    match v.stream_message(StreamId::SysStatus, 0) {
        Some(MavMessage::SYS_STATUS(s)) => s,
        other => panic!("{other:?}"),
    }
}

#[test]
fn sys_status_bits_battery_and_drop_rate() {
    let mut v = vehicle();
    let mut s = flying_state(0);
    s.link.frames_ok = 9_900;
    s.link.frame_errors = 60;
    s.link.frames_lost = 40;
    v.update_state(&s);
    let st = sys_status(&v);
    let head = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | S::MAV_SYS_STATUS_SENSOR_3D_MAG
        | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | S::MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
        | S::MAV_SYS_STATUS_SENSOR_GPS
        | S::MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        | S::MAV_SYS_STATUS_AHRS;
    assert!(st.onboard_control_sensors_present.contains(head));
    assert!(st.onboard_control_sensors_enabled.contains(head));
    assert!(st.onboard_control_sensors_health.contains(head));
    // Absent subsystems read healthy: no phantom "fence breach".
    assert!(
        !st.onboard_control_sensors_present
            .contains(S::MAV_SYS_STATUS_GEOFENCE)
    );
    assert!(
        st.onboard_control_sensors_health
            .contains(S::MAV_SYS_STATUS_GEOFENCE)
    );
    assert_eq!(st.voltage_battery, 12_000);
    assert_eq!(st.current_battery, 80);
    // 12.0 V between 9.9 (empty) and 12.6 (full): 78 %.
    assert_eq!(st.battery_remaining, 78);
    // 100 bad of 10 000: 1 % = 100 c%.
    assert_eq!(st.drop_rate_comm, 100);
    assert_eq!(st.errors_comm, 60);

    // The magnetometer fails, the GPS loses its fix, the filter is not healthy.
    s.sensors_ok = SensorBits(SensorBits::ALL.0 & !SensorBits::MAG);
    s.gps.fix = GpsFixType::NoFix;
    s.attitude.healthy = false;
    v.update_state(&s);
    let st = sys_status(&v);
    let h = st.onboard_control_sensors_health;
    assert!(!h.contains(S::MAV_SYS_STATUS_SENSOR_3D_MAG));
    assert!(!h.contains(S::MAV_SYS_STATUS_SENSOR_GPS));
    assert!(!h.contains(S::MAV_SYS_STATUS_AHRS));
    assert!(h.contains(S::MAV_SYS_STATUS_SENSOR_3D_GYRO));
    assert!(
        st.onboard_control_sensors_present
            .contains(S::MAV_SYS_STATUS_SENSOR_3D_MAG)
    );
}

#[test]
fn sys_status_before_any_head_data() {
    let v = vehicle();
    let st = sys_status(&v);
    assert!(
        !st.onboard_control_sensors_health
            .contains(S::MAV_SYS_STATUS_SENSOR_3D_GYRO)
    );
    assert!(
        st.onboard_control_sensors_health
            .contains(S::MAV_SYS_STATUS_GEOFENCE)
    );
    assert_eq!(st.battery_remaining, -1);
}

#[test]
fn rc_channels_contiguous_unused_and_rssi() {
    let mut v = vehicle();
    let mut s = flying_state(0);
    v.update_state(&s);
    let Some(MavMessage::RC_CHANNELS(rc)) = v.stream_message(StreamId::RcChannels, 0) else {
        panic!()
    };
    assert_eq!(rc.chancount, 4);
    assert_eq!(
        [rc.chan1_raw, rc.chan2_raw, rc.chan3_raw, rc.chan4_raw],
        [1500, 1500, 1600, 1500]
    );
    assert_eq!(rc.chan5_raw, u16::MAX);
    assert_eq!(rc.chan18_raw, u16::MAX);
    assert_eq!(rc.rssi, 100);

    s.rc_in_us = [Some(1500), None, Some(1500), Some(1500)];
    v.update_state(&s);
    let Some(MavMessage::RC_CHANNELS(rc)) = v.stream_message(StreamId::RcChannels, 0) else {
        panic!()
    };
    assert_eq!(rc.chan2_raw, 0);
    assert_eq!(rc.rssi, 75);

    s.rc_in_us = [None; 4];
    v.update_state(&s);
    let Some(MavMessage::RC_CHANNELS(rc)) = v.stream_message(StreamId::RcChannels, 0) else {
        panic!()
    };
    assert_eq!((rc.chancount, rc.chan1_raw, rc.rssi), (0, u16::MAX, 0));
}

#[test]
fn vfr_hud_gps_pressure_and_attitude() {
    let mut v = vehicle();
    let mut s = flying_state(0);
    s.gps.vel_ned_m_s = nalgebra::Vector3::new(10.0, 15.0, -2.0);
    s.gps.course_rad = std::f64::consts::FRAC_PI_2;
    v.update_state(&s);

    let Some(MavMessage::VFR_HUD(h)) = v.stream_message(StreamId::VfrHud, 0) else {
        panic!()
    };
    assert_eq!(h.airspeed, 17.0);
    assert_eq!(h.groundspeed, 18.0);
    assert_eq!(h.heading, 57); // 1 rad
    assert_eq!(h.throttle, 60); // output 3 at 1600 µs in 1000..2000
    assert_eq!(h.alt, 118.0);
    assert_eq!(h.climb, 2.0);

    let Some(MavMessage::GPS_RAW_INT(g)) = v.stream_message(StreamId::GpsRawInt, 0) else {
        panic!()
    };
    assert_eq!(g.fix_type, dialect::GpsFixType::GPS_FIX_TYPE_3D_FIX);
    assert_eq!((g.lat, g.lon, g.alt), (387_369_000, -91_427_000, 120_000));
    assert_eq!(
        (g.eph, g.vel, g.cog, g.satellites_visible),
        (90, 1800, 9000, 9)
    );

    let Some(MavMessage::GLOBAL_POSITION_INT(p)) = v.stream_message(StreamId::GlobalPositionInt, 0)
    else {
        panic!()
    };
    assert_eq!((p.vx, p.vy, p.vz), (1000, 1500, -200));
    assert_eq!(p.relative_alt, 0); // home is here
    assert_eq!(p.hdg, 5730);

    let Some(MavMessage::SCALED_PRESSURE(sp)) = v.stream_message(StreamId::ScaledPressure, 0)
    else {
        panic!()
    };
    assert_eq!(sp.press_abs, 999.0);
    assert!((sp.press_diff - 1.77).abs() < 1e-6);
    assert_eq!(sp.temperature, 2150);

    let Some(MavMessage::ATTITUDE(a)) = v.stream_message(StreamId::Attitude, 1_234_000) else {
        panic!()
    };
    assert_eq!(
        (a.time_boot_ms, a.roll, a.pitch, a.yaw),
        (1234, 0.1, 0.05, 1.0)
    );

    let Some(MavMessage::SYSTEM_TIME(t)) = v.stream_message(StreamId::SystemTime, 0) else {
        panic!()
    };
    assert_eq!(t.time_unix_usec, 1_700_000_000_000_000);
}

#[test]
fn extended_sys_state_in_air_and_on_ground() {
    let mut v = vehicle();
    let Some(MavMessage::EXTENDED_SYS_STATE(e)) = v.stream_message(StreamId::ExtendedSysState, 0)
    else {
        panic!()
    };
    assert_eq!(
        e.landed_state,
        dialect::MavLandedState::MAV_LANDED_STATE_UNDEFINED
    );
    v.update_state(&flying_state(0));
    let Some(MavMessage::EXTENDED_SYS_STATE(e)) = v.stream_message(StreamId::ExtendedSysState, 0)
    else {
        panic!()
    };
    assert_eq!(
        e.landed_state,
        dialect::MavLandedState::MAV_LANDED_STATE_IN_AIR
    );
    assert_eq!(
        e.vtol_state,
        dialect::MavVtolState::MAV_VTOL_STATE_UNDEFINED
    );
    let mut parked = flying_state(0);
    parked.gps.speed_over_ground_m_s = 0.2;
    parked.air.airspeed_m_s = 1.0;
    v.update_state(&parked);
    let Some(MavMessage::EXTENDED_SYS_STATE(e)) = v.stream_message(StreamId::ExtendedSysState, 0)
    else {
        panic!()
    };
    assert_eq!(
        e.landed_state,
        dialect::MavLandedState::MAV_LANDED_STATE_ON_GROUND
    );
}

#[test]
fn head_events_become_statustext_for_everyone() {
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    let mut out = Vec::new();
    v.on_head_event(
        &VehicleEvent::HeadLinkLost {
            reason: "no frames for 0.5 s".into(),
        },
        &mut out,
    );
    let MavMessage::STATUSTEXT(t) = &out[0].msg else {
        panic!()
    };
    assert_eq!(out[0].dest, Dest::All);
    assert_eq!(t.severity, dialect::MavSeverity::MAV_SEVERITY_CRITICAL);
    assert_eq!(
        t.text.to_str().unwrap(),
        "Head link lost: no frames for 0.5 s"
    );
    let MavMessage::HEARTBEAT(hb) = v.heartbeat() else {
        panic!()
    };
    assert_eq!(hb.system_status, dialect::MavState::MAV_STATE_CRITICAL);

    // Long texts go out in MAVLink 2 chunks with one id, the last one shorter than 50 bytes.
    out.clear();
    let long = "Head link lost: /dev/ttyUSB0: No such file or directory (os error 2)";
    v.on_head_event(
        &VehicleEvent::HeadLinkLost {
            reason: long["Head link lost: ".len()..].into(),
        },
        &mut out,
    );
    let chunks = statustexts(&out);
    assert_eq!(chunks.len(), 2, "{chunks:?}");
    assert!(chunks.iter().all(|c| c.id != 0 && c.id == chunks[0].id));
    assert_eq!(
        chunks.iter().map(|c| c.chunk_seq).collect::<Vec<_>>(),
        [0, 1]
    );
    assert_eq!(chunks[0].text.to_str().unwrap().len(), 50);
    let joined: String = chunks.iter().map(|c| c.text.to_str().unwrap()).collect();
    assert_eq!(joined, long);
    assert!(out.iter().all(|o| o.dest == Dest::All));

    // The next long text has another id; a short one has id 0.
    out.clear();
    v.on_head_event(
        &VehicleEvent::Notice {
            severity: dialect::MavSeverity::MAV_SEVERITY_INFO,
            text: "x".repeat(100),
        },
        &mut out,
    );
    v.on_head_event(
        &VehicleEvent::Notice {
            severity: dialect::MavSeverity::MAV_SEVERITY_INFO,
            text: "short".into(),
        },
        &mut out,
    );
    let more = statustexts(&out);
    // 100 bytes fill two chunks exactly: an empty third one says the text ended.
    assert_eq!(more.len(), 4, "{more:?}");
    assert_ne!(more[0].id, chunks[0].id);
    assert_eq!(more[2].chunk_seq, 2);
    assert_eq!(more[2].text.to_str().unwrap(), "");
    assert_eq!((more[3].id, more[3].chunk_seq), (0, 0));
    assert_eq!(more[3].text.to_str().unwrap(), "short");
}

fn statustexts(out: &[Outgoing]) -> Vec<dialect::STATUSTEXT_DATA> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some(t.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn chunked_texts_are_ascii_bounded_and_end_short() {
    use gateway::vehicle::telemetry::{STATUSTEXT_MAX_CHUNKS, statustext_chunks};
    let info = dialect::MavSeverity::MAV_SEVERITY_INFO;
    let texts = |msgs: Vec<MavMessage>| -> Vec<(u16, u8, String)> {
        msgs.into_iter()
            .map(|m| match m {
                MavMessage::STATUSTEXT(t) => {
                    (t.id, t.chunk_seq, t.text.to_str().unwrap().to_owned())
                }
                _ => panic!(),
            })
            .collect()
    };
    // Fits: one message, id 0, the text as it is (UTF-8 allowed).
    assert_eq!(
        texts(statustext_chunks(info, "Output 2: 2500 µs", 7)),
        [(0, 0, "Output 2: 2500 µs".to_owned())]
    );
    // Longer: ASCII, so no character is split between chunks.
    let c = texts(statustext_chunks(
        info,
        &format!("{}µs at 3°", "a".repeat(48)),
        7,
    ));
    assert_eq!(
        c,
        [
            (7, 0, format!("{}us", "a".repeat(48))),
            (7, 1, " at 3deg".to_owned())
        ]
    );
    // Very long: cut, and the last chunk is still shorter than 50 bytes.
    let c = texts(statustext_chunks(info, &"b".repeat(1000), 9));
    assert_eq!(c.len(), STATUSTEXT_MAX_CHUNKS);
    assert_eq!(c.last().unwrap().2.len(), 49);
    assert!(c[..c.len() - 1].iter().all(|(_, _, t)| t.len() == 50));
}

/// Head frames of `s` every 20 ms for frames `frames` (the vehicle polled as it asks in
/// between); everything sent.
fn fly(
    v: &mut gateway::vehicle::Vehicle,
    s: &mut gateway::state::VehicleState,
    frames: std::ops::Range<u64>,
) -> Vec<(u64, Outgoing)> {
    let mut sent = Vec::new();
    for k in frames {
        s.t_us = k * 20_000;
        v.update_state(s);
        sent.extend(run(v, s.t_us, s.t_us + 19_999));
    }
    sent
}

/// What `pick` takes from each message sent, with its time.
fn picked<T>(sent: &[(u64, Outgoing)], pick: impl Fn(&MavMessage) -> Option<T>) -> Vec<(u64, T)> {
    sent.iter()
        .filter_map(|(t, o)| pick(&o.msg).map(|x| (*t, x)))
        .collect()
}

fn batteries(sent: &[(u64, Outgoing)]) -> Vec<(u64, dialect::BATTERY_STATUS_DATA)> {
    picked(sent, |m| match m {
        MavMessage::BATTERY_STATUS(b) => Some(b.clone()),
        _ => None,
    })
}

#[test]
fn battery_status_reports_both_batteries_at_each_due_time() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut s = flying_state(0);
    s.act_battery.voltage_v = 7.4;
    s.act_battery.current_a = 1.25;
    let sent = fly(&mut v, &mut s, 0..150);
    let b = batteries(&sent);
    // 1 Hz over 3 s, two batteries each time, processing first.
    assert_eq!(b.len(), 6, "{b:?}");
    for pair in b.chunks(2) {
        assert_eq!(pair[0].0, pair[1].0, "both at the same due time");
        let (p, a) = (&pair[0].1, &pair[1].1);
        assert_eq!((p.id, a.id), (0, 1));
        // The processing battery is SYS_STATUS's: 12.0 V, 0.8 A, 78 % of 9.9–12.6 V.
        assert_eq!(
            (p.voltages[0], p.current_battery, p.battery_remaining),
            (12_000, 80, 78)
        );
        assert_eq!(
            p.battery_function,
            dialect::MavBatteryFunction::MAV_BATTERY_FUNCTION_AVIONICS
        );
        // The actuation battery: no charge model, so no remaining figure.
        assert_eq!(
            a.battery_function,
            dialect::MavBatteryFunction::MAV_BATTERY_FUNCTION_PROPULSION
        );
        assert_eq!(
            (a.voltages[0], a.current_battery, a.battery_remaining),
            (7_400, 125, -1)
        );
        for x in [p, a] {
            // One voltage, no cells: cell 0 holds it, the rest is "unknown".
            assert!(x.voltages[1..].iter().all(|&c| c == u16::MAX));
            assert_eq!(x.temperature, i16::MAX);
            assert_eq!((x.current_consumed, x.energy_consumed), (-1, -1));
        }
    }
    let st = sys_status(&v);
    assert_eq!(
        (st.voltage_battery, st.current_battery, st.battery_remaining),
        (
            b[0].1.voltages[0],
            b[0].1.current_battery,
            b[0].1.battery_remaining
        )
    );

    // The actuation battery goes flat or comes loose (0 V), and the processing battery's
    // monitor goes mad (NaN): the first is still reported, at 0 V and UNHEALTHY (a battery
    // that vanished from the list would leave QGroundControl showing its last voltage); the
    // NaN reads as unknown, never as a number, in BATTERY_STATUS and SYS_STATUS alike.
    s.act_battery.voltage_v = 0.0;
    s.act_battery.current_a = 0.0;
    s.proc_battery.voltage_v = f64::NAN;
    s.proc_battery.current_a = f64::NAN;
    let sent = fly(&mut v, &mut s, 150..250);
    let b = batteries(&sent);
    assert_eq!(b.len(), 4, "{b:?}");
    for pair in b.chunks(2) {
        let (p, a) = (&pair[0].1, &pair[1].1);
        assert_eq!(
            (p.id, p.voltages[0], p.current_battery, p.battery_remaining),
            (0, u16::MAX, -1, -1)
        );
        assert_eq!(
            p.charge_state,
            dialect::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNDEFINED
        );
        assert_eq!((a.id, a.voltages[0], a.current_battery), (1, 0, 0));
        assert_eq!(
            a.charge_state,
            dialect::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNHEALTHY
        );
    }
    let st = sys_status(&v);
    assert_eq!(
        (st.voltage_battery, st.current_battery, st.battery_remaining),
        (u16::MAX, -1, -1)
    );
}

#[test]
fn with_the_head_link_down_the_batteries_read_unknown() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut s = flying_state(0);
    let _ = fly(&mut v, &mut s, 0..10);
    s.link.connected = false;
    // The link task's "lost" update repeats the last frame's data with `connected` false.
    let sent = fly(&mut v, &mut s, 10..110);
    let b = batteries(&sent);
    assert_eq!(b.len(), 4, "{b:?}");
    for (_, x) in &b {
        assert_eq!(
            (x.voltages[0], x.current_battery, x.battery_remaining),
            (u16::MAX, -1, -1),
            "{x:?}"
        );
        assert_eq!(
            x.charge_state,
            dialect::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNDEFINED
        );
    }
    let st = sys_status(&v);
    assert_eq!(
        (st.voltage_battery, st.current_battery, st.battery_remaining),
        (u16::MAX, -1, -1)
    );
    // Back: the figures are back.
    s.link.connected = true;
    let sent = fly(&mut v, &mut s, 110..160);
    let b = batteries(&sent);
    assert_eq!(b.last().unwrap().1.voltages[0], 7_400);
    assert_eq!(sys_status(&v).voltage_battery, 12_000);
}

#[test]
fn no_actuation_battery_is_reported_until_one_reads() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut s = flying_state(0);
    s.act_battery.voltage_v = 0.0;
    let sent = fly(&mut v, &mut s, 0..100);
    let b = batteries(&sent);
    assert_eq!(b.len(), 2, "{b:?}");
    assert!(b.iter().all(|(_, x)| x.id == 0), "{b:?}");
}

#[test]
fn battery_status_waits_for_the_first_head_frame() {
    let v = vehicle();
    assert_eq!(v.stream_message(StreamId::BatteryStatus, 0), None);
}

#[test]
fn vibration_reports_the_levels_and_clip_count_at_2_hz() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut s = flying_state(0);
    s.vibration.level_m_s2 = nalgebra::Vector3::new(3.5, 4.25, 31.0);
    s.vibration.accel_clip_count = 17;
    let sent = fly(&mut v, &mut s, 0..150);
    let vib = picked(&sent, |m| match m {
        MavMessage::VIBRATION(v) => Some(v.clone()),
        _ => None,
    });
    // 2 Hz over 3 s.
    assert_eq!(vib.len(), 6, "{vib:?}");
    for (t, m) in &vib {
        assert_eq!(m.time_usec, *t);
        assert_eq!(
            (m.vibration_x, m.vibration_y, m.vibration_z),
            (3.5, 4.25, 31.0)
        );
        // One accelerometer: the other two counts stay 0.
        assert_eq!((m.clipping_0, m.clipping_1, m.clipping_2), (17, 0, 0));
    }
}

fn texts(sent: &[(u64, Outgoing)]) -> Vec<(dialect::MavSeverity, String)> {
    picked(sent, |m| match m {
        MavMessage::STATUSTEXT(t) => Some((t.severity, t.text.to_str().unwrap().to_owned())),
        _ => None,
    })
    .into_iter()
    .map(|(_, x)| x)
    .collect()
}

#[test]
fn a_rejected_compass_is_told_unhealthy_and_blocks_arming() {
    use dialect::MavSeverity as Sev;
    use gateway::vehicle::{COMPASS_ACCEPTED, COMPASS_REJECTED};
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    // On the ground (the pre-arm check is for take-off).
    let mut s = flying_state(0);
    s.air.airspeed_m_s = 0.0;
    s.gps.speed_over_ground_m_s = 0.0;
    s.imu.mag_ut = Some(nalgebra::Vector3::new(20.0, -2.0, 40.0));
    let sent = fly(&mut v, &mut s, 0..100);
    assert!(texts(&sent).iter().all(|(_, t)| !t.contains("Compass")));
    assert!(
        sys_status(&v)
            .onboard_control_sensors_health
            .contains(S::MAV_SYS_STATUS_SENSOR_3D_MAG)
    );
    assert_eq!(v.prearm_failure(), None);

    // The filter refuses the field: told once, the magnetometer unhealthy, no arming.
    s.attitude.compass_rejected = true;
    let sent = fly(&mut v, &mut s, 100..200);
    let told: Vec<_> = texts(&sent)
        .into_iter()
        .filter(|(_, t)| t.contains("ompass"))
        .collect();
    assert_eq!(
        told,
        [
            (Sev::MAV_SEVERITY_WARNING, COMPASS_REJECTED.to_owned()),
            (
                Sev::MAV_SEVERITY_WARNING,
                gateway::vehicle::telemetry::PREARM_COMPASS_REJECTED.to_owned()
            )
        ]
    );
    let st = sys_status(&v);
    assert!(
        !st.onboard_control_sensors_health
            .contains(S::MAV_SYS_STATUS_SENSOR_3D_MAG)
    );
    assert!(
        !st.onboard_control_sensors_health
            .contains(S::MAV_SYS_STATUS_PREARM_CHECK)
    );
    assert_eq!(
        v.prearm_failure(),
        Some(gateway::vehicle::telemetry::PREARM_COMPASS_REJECTED)
    );
    // In the air it does not stop an arm (after a restart in flight, say): the motor matters
    // more; the magnetometer still reads unhealthy.
    let mut airborne = s;
    airborne.air.airspeed_m_s = 20.0;
    v.update_state(&airborne);
    assert_eq!(v.prearm_failure(), None);
    assert!(
        !sys_status(&v)
            .onboard_control_sensors_health
            .contains(S::MAV_SYS_STATUS_SENSOR_3D_MAG)
    );
    v.update_state(&s);

    // Taken again: told, healthy, armable.
    s.attitude.compass_rejected = false;
    let sent = fly(&mut v, &mut s, 200..300);
    let told: Vec<_> = texts(&sent)
        .into_iter()
        .filter(|(_, t)| t.contains("ompass"))
        .collect();
    assert_eq!(
        told,
        [(Sev::MAV_SEVERITY_INFO, COMPASS_ACCEPTED.to_owned())]
    );
    assert_eq!(v.prearm_failure(), None);

    // Rejected, and then the magnetometer itself fails: its own health's pre-arm text.
    s.attitude.compass_rejected = true;
    s.sensors_ok = SensorBits(SensorBits::ALL.0 & !SensorBits::MAG);
    let sent = fly(&mut v, &mut s, 300..400);
    let told: Vec<_> = texts(&sent)
        .into_iter()
        .filter(|(_, t)| t.starts_with("Compass"))
        .collect();
    assert_eq!(
        told,
        [(Sev::MAV_SEVERITY_WARNING, COMPASS_REJECTED.to_owned())]
    );
    assert_eq!(v.prearm_failure(), Some("PreArm: magnetometer unhealthy"));
}

fn estimator_status(v: &gateway::vehicle::Vehicle) -> dialect::ESTIMATOR_STATUS_DATA {
    match v.stream_message(StreamId::EstimatorStatus, 0) {
        Some(MavMessage::ESTIMATOR_STATUS(e)) => e,
        other => panic!("{other:?}"),
    }
}

#[test]
fn estimator_status_flags_follow_the_attitude_the_fix_and_the_sensors() {
    use dialect::EstimatorStatusFlags as F;
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut s = flying_state(0);
    s.attitude.mag_test_ratio = Some(0.25);
    s.attitude.gps_velocity_test_ratio = Some(0.5);
    // Streamed at 1 Hz by default.
    let sent = fly(&mut v, &mut s, 0..150);
    let est = picked(&sent, |m| match m {
        MavMessage::ESTIMATOR_STATUS(e) => Some(e.clone()),
        _ => None,
    });
    assert_eq!(est.len(), 3, "{est:?}");
    let good = F::ESTIMATOR_ATTITUDE
        | F::ESTIMATOR_VELOCITY_HORIZ
        | F::ESTIMATOR_VELOCITY_VERT
        | F::ESTIMATOR_POS_HORIZ_REL
        | F::ESTIMATOR_POS_HORIZ_ABS
        | F::ESTIMATOR_POS_VERT_ABS
        | F::ESTIMATOR_PRED_POS_HORIZ_REL
        | F::ESTIMATOR_PRED_POS_HORIZ_ABS;
    for (t, e) in &est {
        assert_eq!(e.time_usec, *t);
        assert_eq!(e.flags, good);
        assert_eq!((e.mag_ratio, e.vel_ratio), (0.25, 0.5));
        assert_eq!(
            (e.pos_horiz_ratio, e.tas_ratio, e.pos_horiz_accuracy),
            (0.0, 0.0, 0.0)
        );
    }

    // The filter re-seated on the GPS velocity; the field refused.
    s.attitude.gps_velocity_test_ratio = Some(3.0);
    s.attitude.mag_test_ratio = Some(2.5);
    v.update_state(&s);
    let e = estimator_status(&v);
    assert_eq!(e.flags, good | F::ESTIMATOR_GPS_GLITCH);
    assert_eq!((e.mag_ratio, e.vel_ratio), (2.5, 3.0));

    // Fix lost, barometer and accelerometer stale, attitude unusable, nothing tested.
    s.gps.fix = GpsFixType::NoFix;
    s.sensors_stale = SensorBits(SensorBits::BARO | SensorBits::ACCEL);
    s.attitude.healthy = false;
    s.attitude.mag_test_ratio = None;
    s.attitude.gps_velocity_test_ratio = None;
    v.update_state(&s);
    let e = estimator_status(&v);
    assert_eq!(
        e.flags,
        F::ESTIMATOR_CONST_POS_MODE | F::ESTIMATOR_ACCEL_ERROR
    );
    assert_eq!((e.mag_ratio, e.vel_ratio), (0.0, 0.0));
    // The fix alone gives the altitude too.
    s.gps.fix = GpsFixType::Fix3d;
    v.update_state(&s);
    assert!(
        estimator_status(&v)
            .flags
            .contains(F::ESTIMATOR_POS_VERT_ABS)
    );
    // No message before the first head frame.
    assert_eq!(vehicle().stream_message(StreamId::EstimatorStatus, 0), None);
}

#[test]
fn highres_imu_reports_the_sensors_in_si_units_and_which_are_fresh() {
    use dialect::HighresImuUpdatedFlags as U;
    let mut v = vehicle();
    let mut s = flying_state(0);
    s.imu.accel_m_s2 = nalgebra::Vector3::new(0.5, -0.25, -9.75);
    s.imu.gyro_rad_s = nalgebra::Vector3::new(0.125, -0.0625, 0.5);
    s.attitude.gyro_bias_rad_s = nalgebra::Vector3::new(0.01, 0.01, 0.01);
    s.imu.mag_ut = Some(nalgebra::Vector3::new(20.0, -5.0, 40.0));
    v.update_state(&s);
    let Some(MavMessage::HIGHRES_IMU(h)) = v.stream_message(StreamId::HighresImu, 0) else {
        panic!()
    };
    assert_eq!((h.xacc, h.yacc, h.zacc), (0.5, -0.25, -9.75));
    // The gyro as read, not corrected with the filter's bias.
    assert_eq!((h.xgyro, h.ygyro, h.zgyro), (0.125, -0.0625, 0.5));
    // µT → gauss.
    assert_eq!((h.xmag, h.ymag, h.zmag), (0.2, -0.05, 0.4));
    assert_eq!((h.abs_pressure, h.diff_pressure), (999.0, 1.77));
    assert_eq!((h.pressure_alt, h.temperature), (118.0, 21.5));
    assert_eq!(h.fields_updated, U::all());
    assert_eq!(h.id, 0);
    // A stale barometer, an unhealthy airspeed sensor and an overflowed magnetometer sample:
    // their bits clear, the magnetometer's fields 0.
    s.sensors_stale = SensorBits(SensorBits::BARO);
    s.sensors_ok = SensorBits(SensorBits::ALL.0 & !SensorBits::DIFF_PRESSURE);
    s.imu.mag_ut = None;
    v.update_state(&s);
    let Some(MavMessage::HIGHRES_IMU(h)) = v.stream_message(StreamId::HighresImu, 0) else {
        panic!()
    };
    let imu = U::HIGHRES_IMU_UPDATED_XACC
        | U::HIGHRES_IMU_UPDATED_YACC
        | U::HIGHRES_IMU_UPDATED_ZACC
        | U::HIGHRES_IMU_UPDATED_XGYRO
        | U::HIGHRES_IMU_UPDATED_YGYRO
        | U::HIGHRES_IMU_UPDATED_ZGYRO;
    assert_eq!(h.fields_updated, imu);
    assert_eq!((h.xmag, h.ymag, h.zmag), (0.0, 0.0, 0.0));
    // A gyro without a reading (its range unreadable, though the head calls it healthy).
    s.imu.gyro_read = false;
    s.imu.gyro_rad_s = nalgebra::Vector3::zeros();
    v.update_state(&s);
    let Some(MavMessage::HIGHRES_IMU(h)) = v.stream_message(StreamId::HighresImu, 0) else {
        panic!()
    };
    assert_eq!(
        h.fields_updated,
        U::HIGHRES_IMU_UPDATED_XACC | U::HIGHRES_IMU_UPDATED_YACC | U::HIGHRES_IMU_UPDATED_ZACC
    );
}
