//! The mission protocol for mission, fence and rally lists.
#![allow(deprecated)]

mod vehicle_support;

use gateway::vehicle::mission::MissionKind;
use gateway::vehicle::{Dest, Outgoing, StreamId, Vehicle, VehicleConfig};
use mavlink::dialects::development::{
    self as dialect, MavCmd, MavFrame, MavMessage, MavMissionResult, MavMissionType,
};
use vehicle_support::*;

const TYPES: [MavMissionType; 3] = [
    MavMissionType::MAV_MISSION_TYPE_MISSION,
    MavMissionType::MAV_MISSION_TYPE_FENCE,
    MavMissionType::MAV_MISSION_TYPE_RALLY,
];

fn item(seq: u16, mission_type: MavMissionType) -> dialect::MISSION_ITEM_INT_DATA {
    let command = match mission_type {
        // Circles (each a zone of its own: a polygon's vertices must come whole), of
        // inclusion group 2.
        MavMissionType::MAV_MISSION_TYPE_FENCE => MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        MavMissionType::MAV_MISSION_TYPE_RALLY => MavCmd::MAV_CMD_NAV_RALLY_POINT,
        _ => MavCmd::MAV_CMD_NAV_WAYPOINT,
    };
    dialect::MISSION_ITEM_INT_DATA {
        // (A fence circle's radius, m, must be positive.)
        param1: 10.0 + f32::from(seq) * 0.5,
        param2: 2.0,
        param3: 0.0,
        param4: f32::NAN,
        x: 387_369_000 + i32::from(seq) * 1000,
        y: -91_427_000 - i32::from(seq) * 1000,
        z: 100.0 + f32::from(seq),
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        current: u8::from(seq == 0),
        autocontinue: 1,
        mission_type,
    }
}

fn only(out: &[Outgoing]) -> &MavMessage {
    assert_eq!(out.len(), 1, "{out:?}");
    &out[0].msg
}

fn mission_ack(out: &[Outgoing]) -> dialect::MISSION_ACK_DATA {
    match only(out) {
        MavMessage::MISSION_ACK(a) => a.clone(),
        other => panic!("expected MISSION_ACK, got {other:?}"),
    }
}

/// Upload `n` items as a well-behaved GCS does; return the final ACK.
fn upload(
    v: &mut Vehicle,
    mission_type: MavMissionType,
    n: u16,
    now_us: u64,
) -> dialect::MISSION_ACK_DATA {
    let mut out = send(v, A, mission_count(mission_type, n), now_us);
    for expected in 0..n {
        let MavMessage::MISSION_REQUEST_INT(r) = only(&out) else {
            panic!("expected MISSION_REQUEST_INT, got {out:?}")
        };
        assert_eq!(r.seq, expected);
        assert_eq!(r.mission_type, mission_type);
        assert_eq!((r.target_system, r.target_component), (255, 190));
        assert_eq!(out[0].dest, Dest::Only(A));
        out = send(
            v,
            A,
            MavMessage::MISSION_ITEM_INT(item(expected, mission_type)),
            now_us,
        );
    }
    mission_ack(&out)
}

/// Download a list as a GCS does.
fn download(v: &mut Vehicle, mission_type: MavMissionType) -> Vec<dialect::MISSION_ITEM_INT_DATA> {
    let out = send(
        v,
        A,
        MavMessage::MISSION_REQUEST_LIST(dialect::MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type,
        }),
        0,
    );
    let MavMessage::MISSION_COUNT(c) = only(&out) else {
        panic!("{out:?}")
    };
    assert_eq!(c.mission_type, mission_type);
    (0..c.count)
        .map(|seq| {
            let out = send(
                v,
                A,
                MavMessage::MISSION_REQUEST_INT(dialect::MISSION_REQUEST_INT_DATA {
                    seq,
                    target_system: 1,
                    target_component: 1,
                    mission_type,
                }),
                0,
            );
            match only(&out) {
                MavMessage::MISSION_ITEM_INT(i) => i.clone(),
                other => panic!("{other:?}"),
            }
        })
        .collect()
}

fn same_item(a: &dialect::MISSION_ITEM_INT_DATA, b: &dialect::MISSION_ITEM_INT_DATA) -> bool {
    a.seq == b.seq
        && a.command == b.command
        && a.frame == b.frame
        && a.x == b.x
        && a.y == b.y
        && a.z == b.z
        && a.param1 == b.param1
        && a.param2 == b.param2
        && a.param4.is_nan() == b.param4.is_nan()
        && a.mission_type == b.mission_type
        && a.current == b.current
        && a.autocontinue == b.autocontinue
}

#[test]
fn empty_lists_answer_count_zero_at_once() {
    let mut v = vehicle();
    for t in TYPES {
        assert!(download(&mut v, t).is_empty());
    }
}

#[test]
fn upload_download_clear_round_trip_per_type() {
    let mut v = vehicle();
    for (k, t) in TYPES.into_iter().enumerate() {
        let n = 3 + k as u16;
        let ack = upload(&mut v, t, n, 0);
        assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
        assert_eq!(ack.mission_type, t);
        let got = download(&mut v, t);
        assert_eq!(got.len(), usize::from(n));
        for (seq, g) in got.iter().enumerate() {
            let mut want = item(seq as u16, t);
            want.target_system = 255;
            want.target_component = 190;
            assert!(same_item(g, &want), "{g:?} vs {want:?}");
            assert_eq!((g.target_system, g.target_component), (255, 190));
        }
    }
    // Lists are separate.
    assert_eq!(v.mission_items(MissionKind::Mission).len(), 3);
    assert_eq!(v.mission_items(MissionKind::Fence).len(), 4);
    assert_eq!(v.mission_items(MissionKind::Rally).len(), 5);

    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_CLEAR_ALL(dialect::MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        }),
        0,
    );
    let ack = mission_ack(&out);
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!(ack.mission_type, MavMissionType::MAV_MISSION_TYPE_FENCE);
    assert!(download(&mut v, MavMissionType::MAV_MISSION_TYPE_FENCE).is_empty());
    assert_eq!(
        download(&mut v, MavMissionType::MAV_MISSION_TYPE_RALLY).len(),
        5
    );

    send(
        &mut v,
        A,
        MavMessage::MISSION_CLEAR_ALL(dialect::MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_ALL,
        }),
        0,
    );
    for t in TYPES {
        assert!(download(&mut v, t).is_empty());
    }
}

#[test]
fn missions_survive_a_new_vehicle_from_the_same_file() {
    let dir = temp_dir("missions-persist");
    let config = VehicleConfig {
        missions_path: Some(dir.join("missions.txt")),
        ..VehicleConfig::default()
    };
    {
        let mut v = Vehicle::new(config.clone()).unwrap();
        upload(&mut v, MavMissionType::MAV_MISSION_TYPE_MISSION, 4, 0);
        upload(&mut v, MavMissionType::MAV_MISSION_TYPE_RALLY, 2, 0);
    }
    let mut v = Vehicle::new(config.clone()).unwrap();
    let got = download(&mut v, MavMissionType::MAV_MISSION_TYPE_MISSION);
    assert_eq!(got.len(), 4);
    let mut want = item(3, MavMissionType::MAV_MISSION_TYPE_MISSION);
    want.target_system = 255;
    want.target_component = 190;
    assert!(same_item(&got[3], &want), "{:?}", got[3]);
    assert_eq!(
        download(&mut v, MavMissionType::MAV_MISSION_TYPE_RALLY).len(),
        2
    );
    assert!(download(&mut v, MavMissionType::MAV_MISSION_TYPE_FENCE).is_empty());

    // A corrupt file names itself and the line.
    std::fs::write(
        dir.join("missions.txt"),
        "mission 3 16 0 1 0 0 0 0 1 2 3\nmission 3 16\n",
    )
    .unwrap();
    let err = Vehicle::new(config).unwrap_err().to_string();
    assert!(
        err.contains("missions.txt") && err.contains("line 2"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_mission_file_holds_what_an_upload_would_accept_and_keeps_the_current_item() {
    let dir = temp_dir("missions-checked");
    let path = dir.join("missions.txt");
    let config = VehicleConfig {
        missions_path: Some(path.clone()),
        ..VehicleConfig::default()
    };
    let mission_current = |v: &mut Vehicle| match v.stream_message(StreamId::MissionCurrent, 0) {
        Some(MavMessage::MISSION_CURRENT(c)) => c.seq,
        other => panic!("{other:?}"),
    };
    {
        // Item 2 uploaded as current, with the flags at 5 and 7 (anything non-zero is true):
        // stored as 1, so the file always reads back.
        let mut v = Vehicle::new(config.clone()).unwrap();
        let mut out = send(
            &mut v,
            A,
            MavMessage::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
                count: 3,
                target_system: 1,
                target_component: 1,
                mission_type: TYPES[0],
                opaque_id: 0,
            }),
            0,
        );
        for seq in 0..3 {
            assert!(matches!(only(&out), MavMessage::MISSION_REQUEST_INT(_)));
            let mut it = item(seq, TYPES[0]);
            it.current = if seq == 2 { 5 } else { 0 };
            it.autocontinue = 7;
            out = send(&mut v, A, MavMessage::MISSION_ITEM_INT(it), 0);
        }
        assert_eq!(
            mission_ack(&out).mavtype,
            dialect::MavMissionResult::MAV_MISSION_ACCEPTED
        );
        assert_eq!(mission_current(&mut v), 2);
        let got = download(&mut v, TYPES[0]);
        let flags: Vec<_> = got.iter().map(|i| (i.current, i.autocontinue)).collect();
        assert_eq!(flags, [(0, 1), (0, 1), (1, 1)]);
    }
    // A restart keeps the current item, as the upload set it.
    let mut v = Vehicle::new(config.clone()).unwrap();
    assert_eq!(mission_current(&mut v), 2);
    assert_eq!(download(&mut v, TYPES[0]).len(), 3);

    // A hand-edited file is held to what an upload accepts, naming the line and the field.
    let good = "mission 3 16 0 1 0 0 0 0 1 2 3\nfence 3 5003 0 1 50 0 0 0 1 2 3\nrally 3 5100 0 1 0 0 0 0 1 2 3\n";
    std::fs::write(&path, good).unwrap();
    assert!(Vehicle::new(config.clone()).is_ok());
    // (A flag above 1, as an earlier version saved it, reads as 1.)
    std::fs::write(&path, format!("{good}mission 3 16 7 9 0 0 0 0 1 2 3\n")).unwrap();
    let mut v = Vehicle::new(config.clone()).unwrap();
    assert_eq!(mission_current(&mut v), 1);
    let flags: Vec<_> = download(&mut v, TYPES[0])
        .iter()
        .map(|i| (i.current, i.autocontinue))
        .collect();
    assert_eq!(flags, [(0, 1), (1, 1)]);
    for (bad, expected) in [
        ("mission 3 16 x 1 0 0 0 0 1 2 3", "CURRENT = 0 or 1"),
        ("mission 3 16 0 -1 0 0 0 0 1 2 3", "AUTOCONTINUE = 0 or 1"),
        ("fence 3 16 0 1 0 0 0 0 1 2 3", "a fence command"),
        (
            "fence 3 5001 0 1 4 0 0 0 1 2 3",
            "a fence that can be checked (fence item 1: 1 of 4 vertices)",
        ),
        ("rally 3 5001 0 1 0 0 0 0 1 2 3", "MAV_CMD_NAV_RALLY_POINT"),
    ] {
        std::fs::write(&path, format!("{good}{bad}\n")).unwrap();
        let err = Vehicle::new(config.clone()).unwrap_err().to_string();
        assert!(
            err.contains("missions.txt") && err.contains("line 4") && err.contains(expected),
            "{bad}: {err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn upload_asks_again_after_the_timeout_then_gives_up() {
    let mut v = vehicle();
    let out = send(
        &mut v,
        A,
        mission_count(MavMissionType::MAV_MISSION_TYPE_MISSION, 2),
        0,
    );
    assert!(matches!(only(&out), MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0));
    let timeout_us = u64::from(v.config().mission_item_timeout_ms) * 1000;
    assert_eq!(v.next_poll_us().min(timeout_us), v.next_poll_us());

    // Item 0 arrives; item 1 never does.
    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_ITEM_INT(item(0, TYPES[0])),
        100_000,
    );
    assert!(matches!(only(&out), MavMessage::MISSION_REQUEST_INT(r) if r.seq == 1));

    let mut requests = 0;
    let mut cancelled = false;
    let mut out = Vec::new();
    let mut t = 100_000;
    while t < 100_000 + 20 * timeout_us {
        t += 10_000;
        v.poll(t, &mut out);
        for o in out.drain(..) {
            match o.msg {
                MavMessage::MISSION_REQUEST_INT(r) => {
                    assert_eq!(r.seq, 1);
                    assert!(!cancelled);
                    requests += 1;
                }
                MavMessage::MISSION_ACK(a) => {
                    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED);
                    cancelled = true;
                }
                _ => {}
            }
        }
    }
    assert_eq!(requests, usize::from(v.config().mission_retries));
    assert!(cancelled);
    // Nothing was stored.
    assert!(v.mission_items(MissionKind::Mission).is_empty());
}

#[test]
fn out_of_order_items_are_asked_for_again() {
    let mut v = vehicle();
    send(
        &mut v,
        A,
        MavMessage::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
            count: 2,
            target_system: 1,
            target_component: 1,
            mission_type: TYPES[0],
            opaque_id: 0,
        }),
        0,
    );
    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_ITEM_INT(item(1, TYPES[0])),
        0,
    );
    assert!(matches!(only(&out), MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0));
    // An item of another type does not count.
    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_ITEM_INT(item(0, TYPES[1])),
        0,
    );
    assert!(out.is_empty());
    send(
        &mut v,
        A,
        MavMessage::MISSION_ITEM_INT(item(0, TYPES[0])),
        0,
    );
    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_ITEM_INT(item(1, TYPES[0])),
        0,
    );
    assert_eq!(
        mission_ack(&out).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    // A second client cannot upload over a running upload.
    send(
        &mut v,
        A,
        MavMessage::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
            count: 5,
            target_system: 1,
            target_component: 1,
            mission_type: TYPES[0],
            opaque_id: 0,
        }),
        0,
    );
    let out = send(
        &mut v,
        B,
        MavMessage::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
            count: 1,
            target_system: 1,
            target_component: 1,
            mission_type: TYPES[0],
            opaque_id: 0,
        }),
        0,
    );
    assert_eq!(
        mission_ack(&out).mavtype,
        MavMissionResult::MAV_MISSION_DENIED
    );
}

#[test]
fn legacy_requests_and_bad_sequence() {
    let mut v = vehicle();
    upload(&mut v, TYPES[0], 2, 0);
    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_REQUEST(dialect::MISSION_REQUEST_DATA {
            seq: 1,
            target_system: 1,
            target_component: 1,
            mission_type: TYPES[0],
        }),
        0,
    );
    // The legacy request is answered in kind: MISSION_ITEM, degrees as floats.
    let MavMessage::MISSION_ITEM(i) = only(&out) else {
        panic!("{out:?}")
    };
    let stored = item(1, TYPES[0]);
    assert_eq!(
        (i.seq, i.command, i.frame),
        (1, stored.command, stored.frame)
    );
    assert!(
        (f64::from(i.x) - f64::from(stored.x) * 1e-7).abs() < 1e-5,
        "{i:?}"
    );
    assert!(
        (f64::from(i.y) - f64::from(stored.y) * 1e-7).abs() < 1e-5,
        "{i:?}"
    );
    assert_eq!(
        (i.z, i.param1, i.param2),
        (stored.z, stored.param1, stored.param2)
    );
    assert_eq!((i.target_system, i.target_component), (255, 190));
    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_REQUEST_INT(dialect::MISSION_REQUEST_INT_DATA {
            seq: 2,
            target_system: 1,
            target_component: 1,
            mission_type: TYPES[0],
        }),
        0,
    );
    assert_eq!(
        mission_ack(&out).mavtype,
        MavMissionResult::MAV_MISSION_INVALID_SEQUENCE
    );

    // Legacy float upload: degrees become 1e7 integers.
    send(
        &mut v,
        A,
        MavMessage::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
            count: 1,
            target_system: 1,
            target_component: 1,
            mission_type: TYPES[2],
            opaque_id: 0,
        }),
        0,
    );
    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_ITEM(dialect::MISSION_ITEM_DATA {
            param1: 0.0,
            param2: 0.0,
            param3: 0.0,
            param4: 0.0,
            x: 38.5,
            y: -9.25,
            z: 50.0,
            seq: 0,
            command: MavCmd::MAV_CMD_NAV_RALLY_POINT,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 0,
            autocontinue: 0,
            mission_type: TYPES[2],
        }),
        0,
    );
    assert_eq!(
        mission_ack(&out).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    let rally = v.mission_items(MissionKind::Rally);
    assert_eq!((rally[0].x, rally[0].y), (385_000_000, -92_500_000));
}

#[test]
fn set_current_answers_mission_current() {
    let mut v = vehicle();
    upload(&mut v, TYPES[0], 3, 0);
    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_SET_CURRENT(dialect::MISSION_SET_CURRENT_DATA {
            seq: 2,
            target_system: 1,
            target_component: 1,
        }),
        0,
    );
    let MavMessage::MISSION_CURRENT(c) = only(&out) else {
        panic!("{out:?}")
    };
    assert_eq!((c.seq, c.total), (2, 3));
    assert_eq!(out[0].dest, Dest::All);
    // Past the end: unchanged, with a reason.
    let out = send(
        &mut v,
        A,
        MavMessage::MISSION_SET_CURRENT(dialect::MISSION_SET_CURRENT_DATA {
            seq: 9,
            target_system: 1,
            target_component: 1,
        }),
        0,
    );
    assert!(
        out.iter()
            .any(|o| matches!(o.msg, MavMessage::STATUSTEXT(_)))
    );
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::MISSION_CURRENT(c) if c.seq == 2))
    );
}

#[test]
fn do_set_mission_current_command() {
    let mut v = vehicle();
    let cmd = |seq: f32| {
        command_long(
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
            [seq, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    };
    assert_eq!(
        acks(&send(&mut v, A, cmd(0.0), 0))[0].result,
        dialect::MavResult::MAV_RESULT_DENIED
    );
    upload(&mut v, TYPES[0], 3, 0);
    let out = send(&mut v, A, cmd(1.0), 0);
    assert_eq!(
        acks(&out)[0].result,
        dialect::MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(
        out.iter().any(
            |o| matches!(&o.msg, MavMessage::MISSION_CURRENT(c) if c.seq == 1 && c.total == 3)
        )
    );
    assert_eq!(
        acks(&send(&mut v, A, cmd(3.0), 0))[0].result,
        dialect::MavResult::MAV_RESULT_DENIED
    );
}

#[test]
fn a_waypoint_is_not_a_fence_vertex() {
    let mut v = vehicle();
    send(
        &mut v,
        A,
        MavMessage::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
            count: 1,
            target_system: 1,
            target_component: 1,
            mission_type: TYPES[1],
            opaque_id: 0,
        }),
        0,
    );
    let mut wp = item(0, TYPES[1]);
    wp.command = MavCmd::MAV_CMD_NAV_WAYPOINT;
    let out = send(&mut v, A, MavMessage::MISSION_ITEM_INT(wp), 0);
    let ack = mission_ack(&out);
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_UNSUPPORTED);
    assert_eq!(ack.mission_type, TYPES[1]);
    assert!(v.mission_items(MissionKind::Fence).is_empty());
    // No upload is left waiting: no retries later.
    let mut later = Vec::new();
    v.poll(10_000_000, &mut later);
    assert!(!later.iter().any(|o| matches!(
        o.msg,
        MavMessage::MISSION_REQUEST_INT(_) | MavMessage::MISSION_ACK(_)
    )));
}

fn write_partial(start: i16, end: i16, mission_type: MavMissionType) -> MavMessage {
    MavMessage::MISSION_WRITE_PARTIAL_LIST(dialect::MISSION_WRITE_PARTIAL_LIST_DATA {
        start_index: start,
        end_index: end,
        target_system: 1,
        target_component: 1,
        mission_type,
    })
}

/// `item(seq)` with its altitude moved: what `wp changealt` sends.
fn edited(seq: u16, mission_type: MavMissionType) -> dialect::MISSION_ITEM_INT_DATA {
    dialect::MISSION_ITEM_INT_DATA {
        z: 500.0 + f32::from(seq),
        current: 0,
        ..item(seq, mission_type)
    }
}

/// Answers a partial write's requests with `edited` items; the sequence numbers asked for
/// and the final ACK.
fn answer_partial(
    v: &mut Vehicle,
    mut out: Vec<Outgoing>,
    mission_type: MavMissionType,
) -> (Vec<u16>, dialect::MISSION_ACK_DATA) {
    let mut asked = Vec::new();
    loop {
        match only(&out) {
            MavMessage::MISSION_REQUEST_INT(r) => {
                assert_eq!(r.mission_type, mission_type);
                assert_eq!(out[0].dest, Dest::Only(A));
                asked.push(r.seq);
                let seq = r.seq;
                out = send(
                    v,
                    A,
                    MavMessage::MISSION_ITEM_INT(edited(seq, mission_type)),
                    0,
                );
            }
            MavMessage::MISSION_ACK(a) => return (asked, a.clone()),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn a_partial_write_replaces_only_its_items() {
    for t in TYPES {
        let mut v = vehicle();
        assert_eq!(
            upload(&mut v, t, 4, 0).mavtype,
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
        let out = send(&mut v, A, write_partial(1, 2, t), 0);
        let (asked, ack) = answer_partial(&mut v, out, t);
        assert_eq!(asked, vec![1, 2], "{t:?}");
        assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
        assert_eq!(ack.mission_type, t);
        let got = download(&mut v, t);
        assert_eq!(got.len(), 4);
        for (seq, it) in got.iter().enumerate() {
            let seq = seq as u16;
            let want = if (1..=2).contains(&seq) {
                edited(seq, t)
            } else {
                item(seq, t)
            };
            assert!(same_item(it, &want), "{t:?} {seq}: {it:?}");
        }
    }
}

#[test]
fn a_partial_write_keeps_the_current_item_and_persists() {
    let dir = temp_dir("mission_partial");
    let path = dir.join("missions.txt");
    let config = VehicleConfig {
        missions_path: Some(path.clone()),
        ..Default::default()
    };
    let mut v = Vehicle::new(config.clone()).unwrap();
    upload(&mut v, TYPES[0], 3, 0);
    let set = MavMessage::MISSION_SET_CURRENT(dialect::MISSION_SET_CURRENT_DATA {
        seq: 2,
        target_system: 1,
        target_component: 1,
    });
    send(&mut v, A, set, 0);
    let out = send(&mut v, A, write_partial(0, 0, TYPES[0]), 0);
    let (asked, ack) = answer_partial(&mut v, out, TYPES[0]);
    assert_eq!(
        (asked, ack.mavtype),
        (vec![0], MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    let current = |v: &Vehicle| match v.stream_message(StreamId::MissionCurrent, 0) {
        Some(MavMessage::MISSION_CURRENT(c)) => (c.seq, c.total),
        other => panic!("{other:?}"),
    };
    assert_eq!(current(&v), (2, 3));
    // The file holds the edit.
    let again = Vehicle::new(config).unwrap();
    let items = again.mission_items(MissionKind::Mission);
    assert_eq!(items.len(), 3);
    assert_eq!((items[0].z, items[1].z), (500.0, 101.0));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn one_past_the_last_item_is_the_last_and_the_length_appends() {
    let t = TYPES[0];
    // MAVProxy's `wp changealt 2 …` on a three-item list sends 2..=3.
    let mut v = vehicle();
    upload(&mut v, t, 3, 0);
    let out = send(&mut v, A, write_partial(2, 3, t), 0);
    let (asked, ack) = answer_partial(&mut v, out, t);
    assert_eq!(
        (asked, ack.mavtype),
        (vec![2], MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    assert_eq!(v.mission_items(MissionKind::Mission).len(), 3);
    assert_eq!(v.mission_items(MissionKind::Mission)[2].z, 502.0);
    // Starting at the length appends; so does a partial write to an empty list at 0.
    let out = send(&mut v, A, write_partial(3, 4, t), 0);
    let (asked, _) = answer_partial(&mut v, out, t);
    assert_eq!(asked, vec![3, 4]);
    let zs: Vec<f32> = v
        .mission_items(MissionKind::Mission)
        .iter()
        .map(|i| i.z)
        .collect();
    assert_eq!(zs, vec![100.0, 101.0, 502.0, 503.0, 504.0]);
    let mut v = vehicle();
    let out = send(&mut v, A, write_partial(0, 0, t), 0);
    let (asked, _) = answer_partial(&mut v, out, t);
    assert_eq!(asked, vec![0]);
    assert_eq!(v.mission_items(MissionKind::Mission).len(), 1);
}

#[test]
fn a_partial_write_outside_the_list_is_refused_and_changes_nothing() {
    let t = TYPES[0];
    let mut v = vehicle();
    upload(&mut v, t, 3, 0);
    let before = download(&mut v, t);
    for (start, end) in [(4, 4), (1, 0), (-1, 1), (1, 4), (0, 2000), (3, 1000)] {
        let out = send(&mut v, A, write_partial(start, end, t), 0);
        let acks: Vec<_> = out
            .iter()
            .filter_map(|o| match &o.msg {
                MavMessage::MISSION_ACK(a) => Some(a.mavtype),
                _ => None,
            })
            .collect();
        assert_eq!(
            acks,
            vec![MavMissionResult::MAV_MISSION_ERROR],
            "{start}..={end}"
        );
        let text = format!("mission update {start}-{end} rejected: 3 items");
        assert!(
            out.iter()
                .any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(s)
                if s.text.to_str().unwrap() == text && o.dest == Dest::Only(A))),
            "{out:?}"
        );
        // No upload started: an item now is not taken.
        let out = send(&mut v, A, MavMessage::MISSION_ITEM_INT(edited(1, t)), 0);
        assert!(out.is_empty(), "{out:?}");
    }
    let after = download(&mut v, t);
    assert!(before.iter().zip(&after).all(|(a, b)| same_item(a, b)));
    assert_eq!(after.len(), 3);
    // MAV_MISSION_TYPE_ALL is no list to write into.
    let out = send(
        &mut v,
        A,
        write_partial(0, 0, MavMissionType::MAV_MISSION_TYPE_ALL),
        0,
    );
    assert_eq!(
        mission_ack(&out).mavtype,
        MavMissionResult::MAV_MISSION_UNSUPPORTED
    );
}

#[test]
fn a_partial_write_during_another_upload_is_denied_and_a_lost_item_cancels_it() {
    let t = TYPES[0];
    let mut v = vehicle();
    upload(&mut v, t, 3, 0);
    let out = send(&mut v, A, write_partial(1, 2, t), 0);
    assert!(matches!(only(&out), MavMessage::MISSION_REQUEST_INT(r) if r.seq == 1));
    // Another client meanwhile: denied.
    let out = send(&mut v, B, write_partial(0, 0, t), 0);
    assert_eq!(
        mission_ack(&out).mavtype,
        MavMissionResult::MAV_MISSION_DENIED
    );
    assert_eq!(out[0].dest, Dest::Only(B));
    // Item 1 arrives, item 2 never does: asked again for 2, then cancelled; nothing changed.
    let out = send(&mut v, A, MavMessage::MISSION_ITEM_INT(edited(1, t)), 10);
    assert!(matches!(only(&out), MavMessage::MISSION_REQUEST_INT(r) if r.seq == 2));
    let timeout_us = u64::from(v.config().mission_item_timeout_ms) * 1000;
    let mut asked = Vec::new();
    let mut cancelled = false;
    let mut out = Vec::new();
    let mut now = 10;
    while now < 20 * timeout_us {
        now += 10_000;
        v.poll(now, &mut out);
        for o in out.drain(..) {
            match o.msg {
                MavMessage::MISSION_REQUEST_INT(r) => asked.push(r.seq),
                MavMessage::MISSION_ACK(a) => {
                    cancelled = a.mavtype == MavMissionResult::MAV_MISSION_OPERATION_CANCELLED
                }
                _ => {}
            }
        }
    }
    assert!(cancelled);
    assert!(
        !asked.is_empty() && asked.iter().all(|&s| s == 2),
        "{asked:?}"
    );
    let zs: Vec<f32> = v
        .mission_items(MissionKind::Mission)
        .iter()
        .map(|i| i.z)
        .collect();
    assert_eq!(zs, vec![100.0, 101.0, 102.0]);
}

#[test]
fn a_refused_partial_write_leaves_the_upload_running_and_a_clear_tells_the_uploader() {
    let t = TYPES[0];
    let mut v = vehicle();
    let count = mission_count(t, 3);
    send(&mut v, A, count, 0);
    let out = send(&mut v, A, MavMessage::MISSION_ITEM_INT(item(0, t)), 0);
    assert!(matches!(only(&out), MavMessage::MISSION_REQUEST_INT(r) if r.seq == 1));
    // The uploader's own partial write out of the (empty) list: refused, its upload goes on.
    let out = send(&mut v, A, write_partial(5, 5, t), 0);
    assert!(out.iter().any(|o| matches!(&o.msg,
        MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_ERROR)));
    let out = send(&mut v, A, MavMessage::MISSION_ITEM_INT(item(1, t)), 0);
    assert!(matches!(only(&out), MavMessage::MISSION_REQUEST_INT(r) if r.seq == 2));
    // Another client clears the missions: done for it, and the uploader is told its upload
    // ended (OPERATION_CANCELLED) instead of waiting for requests that never come.
    let clear = MavMessage::MISSION_CLEAR_ALL(dialect::MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: t,
    });
    let out = send(&mut v, B, clear, 0);
    let mut acks: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::MISSION_ACK(a) => Some((o.dest, a.mavtype)),
            _ => None,
        })
        .collect();
    acks.sort_by_key(|(d, _)| format!("{d:?}"));
    assert_eq!(
        acks,
        [
            (
                Dest::Only(A),
                MavMissionResult::MAV_MISSION_OPERATION_CANCELLED
            ),
            (Dest::Only(B), MavMissionResult::MAV_MISSION_ACCEPTED)
        ]
    );
    let out = send(&mut v, A, MavMessage::MISSION_ITEM_INT(item(2, t)), 0);
    assert!(out.is_empty(), "{out:?}");
    assert!(v.mission_items(MissionKind::Mission).is_empty());
}

/// Item `seq` of the mission list in the INT form, from the GCS over A.
fn int_item(v: &mut Vehicle, seq: u16, now_us: u64) -> Vec<Outgoing> {
    send(
        v,
        A,
        MavMessage::MISSION_ITEM_INT(item(seq, TYPES[0])),
        now_us,
    )
}

/// `out` is one MISSION_REQUEST_INT for `seq`.
fn asks_int(out: &[Outgoing], seq: u16) {
    assert!(
        matches!(only(out), MavMessage::MISSION_REQUEST_INT(r) if r.seq == seq),
        "{out:?}"
    );
}

/// `out` is one legacy MISSION_REQUEST for `seq`.
fn asks_legacy(out: &[Outgoing], seq: u16) {
    assert!(
        matches!(only(out), MavMessage::MISSION_REQUEST(r) if r.seq == seq),
        "{out:?}"
    );
}

/// `out` is the MISSION_ACK ACCEPTED that ends an upload.
fn accepted(out: &[Outgoing]) {
    assert_eq!(
        mission_ack(out).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
}

/// `item(seq)` as a legacy float MISSION_ITEM.
fn float_item(seq: u16, mission_type: MavMissionType) -> MavMessage {
    let i = item(seq, mission_type);
    MavMessage::MISSION_ITEM(dialect::MISSION_ITEM_DATA {
        param1: i.param1,
        param2: i.param2,
        param3: i.param3,
        param4: i.param4,
        x: (f64::from(i.x) * 1e-7) as f32,
        y: (f64::from(i.y) * 1e-7) as f32,
        z: i.z,
        seq,
        command: i.command,
        target_system: 1,
        target_component: 1,
        frame: i.frame,
        current: i.current,
        autocontinue: i.autocontinue,
        mission_type,
    })
}

fn count(n: u16) -> MavMessage {
    MavMessage::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: TYPES[0],
        opaque_id: 0,
    })
}

/// Polls the vehicle from `*t_us` until it sends something; what it sent.
fn wait_for_vehicle(v: &mut Vehicle, t_us: &mut u64) -> Vec<Outgoing> {
    let mut out = Vec::new();
    while out.is_empty() {
        *t_us = v.next_poll_us().max(*t_us);
        v.poll(*t_us, &mut out);
        out.retain(|o| {
            matches!(
                o.msg,
                MavMessage::MISSION_REQUEST(_)
                    | MavMessage::MISSION_REQUEST_INT(_)
                    | MavMessage::MISSION_ACK(_)
            )
        });
        *t_us += 1;
    }
    out
}

#[test]
fn an_uploader_that_waits_for_the_legacy_request_gets_it_after_a_timeout_and_then_at_once() {
    let mut v = vehicle();
    let timeout_us = u64::from(v.config().mission_item_timeout_ms) * 1000;
    // An old script: it sends MISSION_COUNT and waits for MISSION_REQUEST, never reading
    // MISSION_REQUEST_INT.
    let out = send(&mut v, A, count(3), 0);
    asks_int(&out, 0);
    let mut t = 0;
    let out = wait_for_vehicle(&mut v, &mut t);
    assert!((timeout_us..timeout_us + 20_000).contains(&t), "{t}");
    let MavMessage::MISSION_REQUEST(r) = only(&out) else {
        panic!("{out:?}")
    };
    assert_eq!((r.seq, r.target_system, r.target_component), (0, 255, 190));
    // It answers in floats; the rest is asked for the same way, at once.
    let mut out = send(&mut v, A, float_item(0, TYPES[0]), t);
    for seq in 1..3 {
        let MavMessage::MISSION_REQUEST(r) = only(&out) else {
            panic!("{out:?}")
        };
        assert_eq!(r.seq, seq);
        out = send(&mut v, A, float_item(seq, TYPES[0]), t);
    }
    accepted(&out);
    let stored = v.mission_items(MissionKind::Mission);
    assert_eq!(stored.len(), 3);
    // (An f32 of degrees holds 1e-7 degrees to within 20 units here.)
    assert!(
        (stored[2].x - item(2, TYPES[0]).x).abs() <= 40,
        "{stored:?}"
    );
    // Its next upload is asked for in its form from the start.
    let out = send(&mut v, A, count(1), t);
    asks_legacy(&out, 0);
    let out = send(&mut v, A, float_item(0, TYPES[0]), t);
    accepted(&out);
    let out = send(&mut v, A, count(1), t);
    asks_legacy(&out, 0);
    // Answered in the INT form after all: asked that way, then and next time.
    let out = int_item(&mut v, 0, t);
    accepted(&out);
    let out = send(&mut v, A, count(1), t);
    asks_int(&out, 0);
    let _ = int_item(&mut v, 0, t);
    // Another client (the same ids over another link, too) is asked with MISSION_REQUEST_INT.
    let other = mavlink::MavHeader {
        system_id: 250,
        ..GCS
    };
    let mut out = Vec::new();
    v.handle_message(B, &other, &count(1), t, &mut out);
    asks_int(&out, 0);
}

#[test]
fn an_uploader_that_answers_nothing_is_asked_both_ways_then_cancelled() {
    let mut v = vehicle();
    let _ = send(&mut v, A, count(2), 0);
    let mut t = 0;
    let mut forms = Vec::new();
    loop {
        let out = wait_for_vehicle(&mut v, &mut t);
        match only(&out) {
            MavMessage::MISSION_REQUEST(r) => forms.push(("legacy", r.seq)),
            MavMessage::MISSION_REQUEST_INT(r) => forms.push(("int", r.seq)),
            MavMessage::MISSION_ACK(a) => {
                assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED);
                break;
            }
            other => panic!("{other:?}"),
        }
    }
    // Five retries after the first request, alternating; all for item 0.
    assert_eq!(
        forms,
        [
            ("legacy", 0),
            ("int", 0),
            ("legacy", 0),
            ("int", 0),
            ("legacy", 0)
        ]
    );
}

#[test]
fn mavsdks_refusal_of_the_legacy_request_switches_back_and_keeps_the_upload() {
    let mut v = vehicle();
    // MISSION_REQUEST_INT for item 0 is lost on the link; after the timeout MAVSDK gets
    // MISSION_REQUEST and answers, as it does, MISSION_ACK UNSUPPORTED ("use the INT form").
    let _ = send(&mut v, A, count(2), 0);
    let mut t = 0;
    let out = wait_for_vehicle(&mut v, &mut t);
    asks_legacy(&out, 0);
    let nack = MavMessage::MISSION_ACK(dialect::MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        mavtype: MavMissionResult::MAV_MISSION_UNSUPPORTED,
        mission_type: TYPES[0],
        opaque_id: 0,
    });
    let out = send(&mut v, A, nack.clone(), t);
    asks_int(&out, 0);
    let out = int_item(&mut v, 0, t);
    asks_int(&out, 1);
    let out = int_item(&mut v, 1, t);
    accepted(&out);
    assert_eq!(v.mission_items(MissionKind::Mission).len(), 2);
    // The same ACK while asking with MISSION_REQUEST_INT still cancels (the uploader gave up).
    let _ = send(&mut v, A, count(2), t);
    assert!(send(&mut v, A, nack, t).is_empty());
    let out = int_item(&mut v, 0, t);
    assert!(out.is_empty(), "{out:?}");
    assert_eq!(v.mission_items(MissionKind::Mission).len(), 2);
}

#[test]
fn a_late_int_answer_to_the_first_request_keeps_the_int_form() {
    // On a congested link the answer to MISSION_REQUEST_INT(0) arrives just after the retry
    // went out as MISSION_REQUEST: the uploader speaks INT, and is asked that way for the rest
    // (an INT-only script would ignore legacy requests and be cancelled).
    let mut v = vehicle();
    let _ = send(&mut v, A, count(3), 0);
    let mut t = 0;
    let out = wait_for_vehicle(&mut v, &mut t);
    asks_legacy(&out, 0);
    let out = int_item(&mut v, 0, t);
    assert!(
        matches!(only(&out), MavMessage::MISSION_REQUEST_INT(r) if r.seq == 1),
        "{out:?}"
    );
    let out = int_item(&mut v, 1, t);
    asks_int(&out, 2);
    // A timeout now (the uploader has answered) does not flip the form either.
    let out = wait_for_vehicle(&mut v, &mut t);
    asks_int(&out, 2);
    let out = int_item(&mut v, 2, t);
    accepted(&out);
    // Not learnt as legacy.
    let out = send(&mut v, A, count(1), t);
    asks_int(&out, 0);
}

#[test]
fn the_item_just_received_again_is_not_asked_for_again() {
    // The uploader resends item 0 (our request for item 1 crossed its resend): item 1's
    // request is already out, so a second one would have it send item 1 twice, and so on
    // down the list. Only an item out of order otherwise is asked for again.
    let mut v = vehicle();
    let _ = send(&mut v, A, count(3), 0);
    let out = int_item(&mut v, 0, 0);
    asks_int(&out, 1);
    let out = int_item(&mut v, 0, 0);
    assert!(out.is_empty(), "{out:?}");
    // One ahead: asked for the one needed.
    let out = int_item(&mut v, 2, 0);
    asks_int(&out, 1);
    let out = int_item(&mut v, 1, 0);
    asks_int(&out, 2);
    let out = int_item(&mut v, 2, 0);
    accepted(&out);
    let stored = v.mission_items(MissionKind::Mission);
    assert_eq!(stored.len(), 3);
    assert_eq!(stored[1].params[0], item(1, TYPES[0]).param1);
}
