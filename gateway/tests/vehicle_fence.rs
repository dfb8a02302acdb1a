//! The geofence on virtual time: a fence uploaded over the mission protocol (or the
//! `FENCE_*` limits) breached in Auto hands the aircraft to the pilot and keeps Auto refused
//! until it has been back inside for 2 s; no position refuses and drops Auto; report-only
//! keeps Auto; MAV_CMD_DO_FENCE_ENABLE; a fence that cannot be checked is refused, and one
//! stored in the mission file is enforced after a restart.
#![allow(deprecated)]

mod vehicle_support;

use gateway::selector::SelectorConfig;
use gateway::state::{GpsFixType, VehicleState};
use gateway::vehicle::fence::LatLon;
use gateway::vehicle::mission::MissionKind;
use gateway::vehicle::modes::FlightMode;
use gateway::vehicle::{Dest, Outgoing, Vehicle, VehicleConfig};
use links::frame::RequestedMode;
use mavlink::dialects::development::{
    self as dialect, FenceBreach, MavCmd, MavFrame, MavMessage, MavMissionResult, MavMissionType,
    MavResult, MavSysStatusSensor,
};
use vehicle_support::*;

/// Where [`flying_state`] flies.
const ORIGIN: LatLon = LatLon {
    lat_deg: 38.7369,
    lon_deg: -9.1427,
};

/// An aircraft flying where the test puts it, its head doing what the gateway asks (the
/// pilot's switch at Auto), a ground station heartbeating once a second.
struct Sky {
    t_us: u64,
    heartbeat: u8,
    /// Metres east and north of [`ORIGIN`], and above mean sea level.
    east_m: f64,
    north_m: f64,
    alt_msl_m: f64,
    fix: GpsFixType,
    out: Vec<Outgoing>,
}

impl Sky {
    fn new() -> Self {
        Sky {
            t_us: 0,
            heartbeat: 0,
            east_m: 0.0,
            north_m: 0.0,
            alt_msl_m: 120.0,
            fix: GpsFixType::Fix3d,
            out: Vec::new(),
        }
    }

    fn state(&self, v: &Vehicle) -> VehicleState {
        let mut s = flying_state(self.t_us);
        s.head_heartbeat = self.heartbeat;
        s.cycle = (self.t_us / FRAME_US) as u32;
        s.selector.rc_present = true;
        s.selector.heartbeat_ok = true;
        s.selector.auto_active = v.head_request().mode == RequestedMode::Auto;
        let p = ORIGIN.offset_m(self.east_m, self.north_m);
        s.gps.lat_deg = p.lat_deg;
        s.gps.lon_deg = p.lon_deg;
        s.gps.alt_msl_m = self.alt_msl_m;
        s.gps.fix = self.fix;
        s.gps.new_this_frame = true;
        s
    }

    fn run(&mut self, v: &mut Vehicle, ms: u64) {
        let end = self.t_us + ms * 1000;
        while self.t_us < end {
            self.t_us += FRAME_US;
            if self.t_us % 1_000_000 == 0 {
                v.handle_message(A, &GCS, &gcs_heartbeat(), self.t_us, &mut self.out);
            }
            while v.next_poll_us() < self.t_us {
                let t = v.next_poll_us();
                v.poll(t, &mut self.out);
            }
            self.heartbeat = self.heartbeat.wrapping_add(1);
            let s = self.state(v);
            v.update_state_at(&s, self.t_us);
            v.poll(self.t_us, &mut self.out);
        }
    }

    fn send(&mut self, v: &mut Vehicle, msg: MavMessage) -> Vec<Outgoing> {
        let out = send(v, A, msg, self.t_us);
        self.out.extend(out.iter().cloned());
        out
    }

    fn command(&mut self, v: &mut Vehicle, cmd: MavCmd, param1: f32) -> MavResult {
        acks(&self.send(v, command_long(cmd, [param1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])))[0].result
    }

    fn set_auto(&mut self, v: &mut Vehicle) -> MavResult {
        acks(&self.send(
            v,
            command_long(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [1.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ),
        ))[0]
            .result
    }

    /// Takes the STATUSTEXTs sent so far (and drops the rest).
    fn texts(&mut self) -> Vec<String> {
        drain_texts(&mut self.out)
    }

    /// The last FENCE_STATUS and SYS_STATUS sent so far.
    fn last_status(
        &self,
    ) -> (
        Option<dialect::FENCE_STATUS_DATA>,
        Option<dialect::SYS_STATUS_DATA>,
    ) {
        let fence = self.out.iter().rev().find_map(|o| match &o.msg {
            MavMessage::FENCE_STATUS(f) => Some(f.clone()),
            _ => None,
        });
        let sys = self.out.iter().rev().find_map(|o| match &o.msg {
            MavMessage::SYS_STATUS(s) => Some(s.clone()),
            _ => None,
        });
        (fence, sys)
    }
}

/// A vehicle with no actuator timeout (the test sends no actuator commands) that has flown
/// 1.5 s.
fn vehicle_in(config: VehicleConfig) -> (Vehicle, Sky) {
    let selector = SelectorConfig {
        actuator_timeout_ms: 0,
        ..SelectorConfig::default()
    };
    let mut v = Vehicle::with_selector(config, selector).unwrap();
    v.endpoint_added(A, 0);
    let mut sky = Sky::new();
    sky.run(&mut v, 1500);
    (v, sky)
}

fn fence_item(
    seq: u16,
    command: MavCmd,
    param1: f32,
    at: LatLon,
) -> dialect::MISSION_ITEM_INT_DATA {
    dialect::MISSION_ITEM_INT_DATA {
        param1,
        x: (at.lat_deg * 1e7).round() as i32,
        y: (at.lon_deg * 1e7).round() as i32,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        ..Default::default()
    }
}

/// Uploads `items` as the fence list; the final MISSION_ACK's result.
fn upload_fence(
    v: &mut Vehicle,
    sky: &mut Sky,
    items: &[dialect::MISSION_ITEM_INT_DATA],
) -> MavMissionResult {
    let mut out = sky.send(
        v,
        mission_count(MavMissionType::MAV_MISSION_TYPE_FENCE, items.len() as u16),
    );
    loop {
        let next = out.iter().find_map(|o| match &o.msg {
            MavMessage::MISSION_REQUEST_INT(r) => Some(Err(r.seq)),
            MavMessage::MISSION_ACK(a) => Some(Ok(a.mavtype)),
            _ => None,
        });
        match next.expect("a request or an ACK") {
            Ok(result) => return result,
            Err(seq) => {
                out = sky.send(
                    v,
                    MavMessage::MISSION_ITEM_INT(items[usize::from(seq)].clone()),
                )
            }
        }
    }
}

/// MISSION_CLEAR_ALL of `mission_type`.
fn clear_all(mission_type: MavMissionType) -> MavMessage {
    MavMessage::MISSION_CLEAR_ALL(dialect::MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type,
    })
}

/// The result of the MISSION_ACK in `out`, if there is one.
fn mission_ack(out: &[Outgoing]) -> Option<MavMissionResult> {
    out.iter().find_map(|o| match &o.msg {
        MavMessage::MISSION_ACK(a) => Some(a.mavtype),
        _ => None,
    })
}

/// A circle of `radius_m` about [`ORIGIN`] the aircraft must stay in.
fn circle(radius_m: f32) -> Vec<dialect::MISSION_ITEM_INT_DATA> {
    vec![fence_item(
        0,
        MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        radius_m,
        ORIGIN,
    )]
}

fn has(texts: &[String], want: &str) -> bool {
    texts.iter().any(|t| t == want)
}

#[test]
fn a_breach_in_auto_hands_the_aircraft_to_the_pilot_until_it_is_back_inside() {
    let (mut v, mut sky) = vehicle_in(VehicleConfig::default());
    assert_eq!(
        upload_fence(&mut v, &mut sky, &circle(200.0)),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    sky.run(&mut v, 1000);
    let (fence, sys) = sky.last_status();
    let (fence, sys) = (fence.expect("FENCE_STATUS beside SYS_STATUS"), sys.unwrap());
    assert_eq!((fence.breach_status, fence.breach_count), (0, 0));
    let geofence = MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE;
    assert!(sys.onboard_control_sensors_present.contains(geofence));
    assert!(sys.onboard_control_sensors_enabled.contains(geofence));
    assert!(sys.onboard_control_sensors_health.contains(geofence));
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    sky.run(&mut v, 200);
    assert_eq!(v.reported_mode(), FlightMode::Auto);
    sky.texts();

    // 150 m east: inside. 210 m: out, and Manual within the frame.
    sky.east_m = 150.0;
    sky.run(&mut v, 500);
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    sky.east_m = 210.0;
    sky.run(&mut v, 20);
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    let (fence, sys) = sky.last_status();
    let (fence, sys) = (fence.unwrap(), sys.unwrap());
    assert_eq!((fence.breach_status, fence.breach_count), (1, 1));
    assert_eq!(fence.breach_type, FenceBreach::FENCE_BREACH_BOUNDARY);
    assert!(!sys.onboard_control_sensors_health.contains(geofence));
    assert_ne!(sys.errors_count1 & (1 << 7), 0, "gate (f) is bit 7");
    let texts = sky.texts();
    assert!(
        has(&texts, "Geofence breach: fence zone at item 0"),
        "{texts:?}"
    );
    assert!(
        has(&texts, "MANUAL: geofence (breach or no position)"),
        "{texts:?}"
    );

    // Outside, and back inside for less than 2 s: Auto refused, saying why.
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
    assert!(has(
        &sky.texts(),
        "AUTO denied: geofence (breach or no position)"
    ));
    sky.east_m = 100.0;
    sky.run(&mut v, 1900);
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
    sky.run(&mut v, 200);
    let texts = sky.texts();
    assert!(has(&texts, "Geofence breach cleared"), "{texts:?}");
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    sky.run(&mut v, 100);
    assert_eq!(v.reported_mode(), FlightMode::Auto);
    // Told once: the breach's text came once, the count is one.
    assert_eq!(sky.last_status().0.unwrap().breach_count, 1);
}

#[test]
fn report_only_tells_the_breach_and_keeps_auto() {
    let (mut v, mut sky) = vehicle_in(VehicleConfig::default());
    sky.send(&mut v, param_set("FENCE_ACTION", 0.0));
    sky.send(&mut v, param_set("FENCE_ALT_MAX", 50.0));
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    sky.run(&mut v, 200);
    sky.texts();
    // Home is the first fix, 120 m above mean sea level: 171 m is 51 m above it.
    sky.alt_msl_m = 171.0;
    sky.run(&mut v, 100);
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    let fence = sky.last_status().0.unwrap();
    assert_eq!((fence.breach_status, fence.breach_count), (1, 1));
    assert_eq!(fence.breach_type, FenceBreach::FENCE_BREACH_MAXALT);
    assert_eq!(
        fence.breach_mitigation,
        dialect::FenceMitigate::FENCE_MITIGATE_NONE
    );
    assert!(has(&sky.texts(), "Geofence breach: altitude 51 m > 50 m"));
    // The fence's parameters change only in Manual.
    sky.send(&mut v, param_set("FENCE_ACTION", 1.0));
    assert!(has(
        &sky.texts(),
        "FENCE_ACTION not changed in Auto: set in Manual"
    ));
    assert_eq!(v.params().value("FENCE_ACTION"), Some(0.0));
    sky.run(&mut v, 20);
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
}

#[test]
fn without_a_position_auto_is_refused_and_dropped() {
    let (mut v, mut sky) = vehicle_in(VehicleConfig::default());
    sky.send(&mut v, param_set("FENCE_RADIUS", 500.0));
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    sky.run(&mut v, 200);
    sky.texts();
    // The receiver loses its fix: the fence cannot be checked.
    sky.fix = GpsFixType::NoFix;
    sky.run(&mut v, 20);
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    let texts = sky.texts();
    assert!(
        has(&texts, "Geofence: no GPS position, AUTO not allowed"),
        "{texts:?}"
    );
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
    // The fix back (inside): Auto again, with nothing to wait out (it never left).
    sky.fix = GpsFixType::Fix3d;
    sky.run(&mut v, 20);
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    // Beyond the radius (home is where the first fix was).
    sky.north_m = -510.0;
    sky.run(&mut v, 20);
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    assert!(has(
        &sky.texts(),
        "Geofence breach: 510 m from home > 500 m"
    ));
    // Disabled, nothing is checked and nothing is told.
    sky.send(&mut v, param_set("FENCE_ENABLE", 0.0));
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    sky.run(&mut v, 1000);
    assert_eq!(v.reported_mode(), FlightMode::Auto);
    assert!(
        sky.last_status().0.is_none(),
        "no FENCE_STATUS while disabled"
    );
}

#[test]
fn do_fence_enable_switches_the_fence_and_tells_every_client() {
    let (mut v, mut sky) = vehicle_in(VehicleConfig::default());
    assert_eq!(
        upload_fence(&mut v, &mut sky, &circle(100.0)),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    sky.east_m = 300.0;
    sky.run(&mut v, 100);
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
    let out = sky.send(
        &mut v,
        command_long(MavCmd::MAV_CMD_DO_FENCE_ENABLE, [0.0; 7]),
    );
    assert!(
        matches!(&out[0].msg, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED)
    );
    let told = out.iter().find_map(|o| match &o.msg {
        MavMessage::PARAM_VALUE(p) if p.param_id.to_str().unwrap() == "FENCE_ENABLE" => {
            Some((o.dest, p.param_value))
        }
        _ => None,
    });
    assert_eq!(told, Some((Dest::All, 0.0)));
    assert!(has(&sky.texts(), "Geofence disabled"));
    assert_eq!(v.params().value("FENCE_ENABLE"), Some(0.0));
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    sky.run(&mut v, 100);
    assert_eq!(v.reported_mode(), FlightMode::Auto);
    sky.texts();
    // In Auto the fence is not switched (nor its list changed, nor home moved).
    assert_eq!(
        sky.command(&mut v, MavCmd::MAV_CMD_DO_FENCE_ENABLE, 1.0),
        MavResult::MAV_RESULT_DENIED
    );
    assert!(has(
        &sky.texts(),
        "FENCE_ENABLE not changed in Auto: set in Manual"
    ));
    assert_eq!(v.params().value("FENCE_ENABLE"), Some(0.0));
    // In Manual, enabled again outside: Auto refused.
    assert_eq!(
        sky.command(
            &mut v,
            MavCmd::MAV_CMD_DO_SET_MODE,
            1.0 // param2 0: MANUAL
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    sky.run(&mut v, 100);
    assert_eq!(
        sky.command(&mut v, MavCmd::MAV_CMD_DO_FENCE_ENABLE, 1.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
    sky.run(&mut v, 20);
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    // No floor to disable; anything else is no request.
    assert_eq!(
        sky.command(&mut v, MavCmd::MAV_CMD_DO_FENCE_ENABLE, 2.0),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    assert_eq!(
        sky.command(&mut v, MavCmd::MAV_CMD_DO_FENCE_ENABLE, 0.5),
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(v.params().value("FENCE_ENABLE"), Some(1.0));
}

#[test]
fn in_auto_the_fence_list_and_home_stay_as_they_are() {
    let (mut v, mut sky) = vehicle_in(VehicleConfig::default());
    sky.send(&mut v, param_set("FENCE_RADIUS", 500.0));
    assert_eq!(
        upload_fence(&mut v, &mut sky, &circle(300.0)),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    // An upload begun in Manual and ended in Auto.
    let mut out = sky.send(
        &mut v,
        mission_count(MavMissionType::MAV_MISSION_TYPE_FENCE, 1),
    );
    assert!(
        matches!(&out[0].msg, MavMessage::MISSION_REQUEST_INT(_)),
        "{out:?}"
    );
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    sky.texts();
    out = sky.send(
        &mut v,
        MavMessage::MISSION_ITEM_INT(circle(5000.0)[0].clone()),
    );
    let ack = mission_ack(&out);
    assert_eq!(ack, Some(MavMissionResult::MAV_MISSION_DENIED));
    assert!(has(
        &sky.texts(),
        "Fence not changed in Auto: set in Manual"
    ));
    // A new upload, a clear (of the fence or of everything): denied.
    assert_eq!(
        upload_fence(&mut v, &mut sky, &circle(5000.0)),
        MavMissionResult::MAV_MISSION_DENIED
    );
    // (A mission upload under way meanwhile is not touched by the refused clears.)
    let out = sky.send(
        &mut v,
        mission_count(MavMissionType::MAV_MISSION_TYPE_MISSION, 2),
    );
    assert!(matches!(&out[0].msg, MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0));
    for mission_type in [
        MavMissionType::MAV_MISSION_TYPE_FENCE,
        MavMissionType::MAV_MISSION_TYPE_ALL,
    ] {
        let out = sky.send(&mut v, clear_all(mission_type));
        assert_eq!(
            mission_ack(&out),
            Some(MavMissionResult::MAV_MISSION_DENIED),
            "{out:?}"
        );
        assert_eq!(out.len(), 2, "the text and the ACK only: {out:?}");
    }
    let stored = v.mission_items(MissionKind::Fence);
    assert_eq!((stored.len(), stored[0].params[0]), (1, 300.0));
    let mut waypoint = fence_item(0, MavCmd::MAV_CMD_NAV_WAYPOINT, 0.0, ORIGIN);
    waypoint.mission_type = MavMissionType::MAV_MISSION_TYPE_MISSION;
    let out = sky.send(&mut v, MavMessage::MISSION_ITEM_INT(waypoint));
    assert!(
        matches!(&out[0].msg, MavMessage::MISSION_REQUEST_INT(r) if r.seq == 1),
        "the mission upload goes on: {out:?}"
    );
    // Home does not move while the radius is from it.
    let out = sky.send(
        &mut v,
        command_long(
            MavCmd::MAV_CMD_DO_SET_HOME,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
    assert!(has(
        &sky.texts(),
        "Home not moved in Auto: the geofence is from it"
    ));
    // The mission itself may change in Auto.
    let out = sky.send(&mut v, clear_all(MavMissionType::MAV_MISSION_TYPE_MISSION));
    assert!(
        matches!(&out[0].msg, MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    // Back in Manual, it all may change.
    assert_eq!(
        sky.command(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, 1.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    sky.run(&mut v, 100);
    assert_eq!(
        upload_fence(&mut v, &mut sky, &circle(5000.0)),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
}

#[test]
fn a_fence_that_cannot_be_checked_is_refused_and_the_old_one_stays() {
    let (mut v, mut sky) = vehicle_in(VehicleConfig::default());
    assert_eq!(
        upload_fence(&mut v, &mut sky, &circle(100.0)),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    sky.texts();
    // A polygon of 4 vertices with only 3 sent.
    let p = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
    let bad: Vec<_> = (0..3)
        .map(|i| fence_item(i, p, 4.0, ORIGIN.offset_m(100.0 * f64::from(i), 50.0)))
        .collect();
    assert_eq!(
        upload_fence(&mut v, &mut sky, &bad),
        MavMissionResult::MAV_MISSION_INVALID_PARAM1
    );
    assert!(has(&sky.texts(), "Fence refused, item 0: 3 of 4 vertices"));
    assert_eq!(v.mission_items(MissionKind::Fence).len(), 1);
    // A legacy MISSION_ITEM (float degrees) with no latitude is no vertex at (0, 0).
    sky.send(
        &mut v,
        mission_count(MavMissionType::MAV_MISSION_TYPE_FENCE, 1),
    );
    let out = sky.send(
        &mut v,
        MavMessage::MISSION_ITEM(dialect::MISSION_ITEM_DATA {
            param1: 100.0,
            x: f32::NAN,
            y: ORIGIN.lon_deg as f32,
            command: MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
            ..Default::default()
        }),
    );
    let ack = mission_ack(&out);
    assert_eq!(ack, Some(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X));
    assert_eq!(v.mission_items(MissionKind::Fence)[0].params[0], 100.0);
    // The old fence still holds.
    sky.east_m = 150.0;
    sky.run(&mut v, 20);
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
}

#[test]
fn a_stored_fence_holds_after_a_restart_and_a_clear_lifts_it() {
    let dir = temp_dir("fence-restart");
    let config = VehicleConfig {
        missions_path: Some(dir.join("missions.txt")),
        ..VehicleConfig::default()
    };
    {
        let (mut v, mut sky) = vehicle_in(config.clone());
        // Inside the circle of 100 m at 300 m east: outside it at the origin.
        let item = fence_item(
            0,
            MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            100.0,
            ORIGIN.offset_m(300.0, 0.0),
        );
        assert_eq!(
            upload_fence(&mut v, &mut sky, &[item]),
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
    }
    let (mut v, mut sky) = vehicle_in(config);
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
    let out = sky.send(&mut v, clear_all(MavMissionType::MAV_MISSION_TYPE_FENCE));
    assert!(
        matches!(&out[0].msg, MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    // Checked again at once, not at the next frame.
    assert_eq!(sky.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    std::fs::remove_dir_all(&dir).unwrap();
}
