//! The parameter protocol: the list, reads, sets, persistence.
#![allow(deprecated)]

mod vehicle_support;

use gateway::vehicle::{Dest, Outgoing, Vehicle, VehicleConfig, VehicleError};
use mavlink::dialects::development::{self as dialect, MavMessage, MavParamError, MavResult};
use vehicle_support::*;

fn param_values(out: &[gateway::vehicle::Outgoing]) -> Vec<dialect::PARAM_VALUE_DATA> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::PARAM_VALUE(p) => Some(p.clone()),
            _ => None,
        })
        .collect()
}

fn request_list() -> MavMessage {
    // QGroundControl sends it to component 0.
    MavMessage::PARAM_REQUEST_LIST(dialect::PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 0,
    })
}

fn read_by_name(name: &str) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(dialect::PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
    })
}

#[test]
fn list_has_no_gaps_and_correct_count_and_index() {
    let mut v = vehicle();
    let out = send(&mut v, A, request_list(), 0);
    let values = param_values(&out);
    assert!(values.len() > 40, "{}", values.len());
    assert!(out.iter().all(|o| o.dest == Dest::Only(A)));
    for (i, p) in values.iter().enumerate() {
        assert_eq!(usize::from(p.param_index), i);
        assert_eq!(usize::from(p.param_count), values.len());
        assert_eq!(p.param_type, dialect::MavParamType::MAV_PARAM_TYPE_REAL32);
        let name = p.param_id.to_str().unwrap();
        assert!(!name.is_empty() && name.len() <= 16);
    }
    let names: Vec<&str> = values
        .iter()
        .map(|p| p.param_id.to_str().unwrap())
        .collect();
    for expected in [
        "SR_ATT_HZ",
        "SEL_HB_CYCLES",
        "SEL_GCS_TMO_S",
        "ACT1_MIN",
        "ACT8_MAX",
    ] {
        assert!(
            names.contains(&expected),
            "{expected} missing from {names:?}"
        );
    }
    let att = values
        .iter()
        .find(|p| p.param_id.to_str().unwrap() == "SR_ATT_HZ")
        .unwrap();
    assert_eq!(att.param_value, 50.0);
}

#[test]
fn read_by_name_and_by_index() {
    let mut v = vehicle();
    let by_name = param_values(&send(&mut v, A, read_by_name("ACT3_MAX"), 0));
    assert_eq!(by_name.len(), 1);
    assert_eq!(by_name[0].param_value, 2000.0);
    let index = by_name[0].param_index;
    let by_index = param_values(&send(
        &mut v,
        A,
        MavMessage::PARAM_REQUEST_READ(dialect::PARAM_REQUEST_READ_DATA {
            param_index: index as i16,
            target_system: 1,
            target_component: 1,
            param_id: "".into(),
        }),
        0,
    ));
    assert_eq!(by_index, by_name);
    // Unknown names and indices past the end: no value, a PARAM_ERROR to the asker (the
    // client need not time out), naming what it asked for.
    let out = send(&mut v, A, read_by_name("NO_SUCH"), 0);
    assert!(param_values(&out).is_empty());
    let e = param_errors(&out);
    assert_eq!(e.len(), 1);
    assert_eq!(out[0].dest, Dest::Only(A));
    assert_eq!(
        (
            e[0].param_id.to_str().unwrap(),
            e[0].param_index,
            e[0].error
        ),
        ("NO_SUCH", -1, MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST)
    );
    assert_eq!((e[0].target_system, e[0].target_component), (255, 190));
    let past_end = MavMessage::PARAM_REQUEST_READ(dialect::PARAM_REQUEST_READ_DATA {
        param_index: 30_000,
        target_system: 1,
        target_component: 1,
        param_id: "".into(),
    });
    let out = send(&mut v, A, past_end, 0);
    assert!(param_values(&out).is_empty());
    assert_eq!(param_errors(&out)[0].param_index, 30_000);
    // A broadcast read of a name we lack may be for another component: no answer from us.
    let broadcast = MavMessage::PARAM_REQUEST_READ(dialect::PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 0,
        param_id: "NO_SUCH".into(),
    });
    assert!(send(&mut v, A, broadcast, 0).is_empty());
}

fn param_errors(out: &[Outgoing]) -> Vec<dialect::PARAM_ERROR_DATA> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::PARAM_ERROR(e) => Some(e.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn set_is_echoed_to_everyone_and_out_of_range_is_not_applied() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    v.endpoint_added(B, 0);
    let out = send(&mut v, A, param_set("ACT2_MIN", 1100.0), 0);
    let values = param_values(&out);
    assert_eq!(values.len(), 1);
    assert_eq!(values[0].param_value, 1100.0);
    assert_eq!(values[0].param_id.to_str().unwrap(), "ACT2_MIN");
    assert_eq!(out[0].dest, Dest::All);

    let out = send(&mut v, A, param_set("ACT2_MIN", 5000.0), 0);
    assert_eq!(param_values(&out)[0].param_value, 1100.0);
    assert_eq!(v.params().value("ACT2_MIN"), Some(1100.0));
    // The asker hears why, in words and in a PARAM_ERROR; the others only see the value.
    let texts: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some((o.dest, t.text.to_str().unwrap().to_owned())),
            _ => None,
        })
        .collect();
    assert_eq!(
        texts,
        [(
            Dest::Only(A),
            "ACT2_MIN not set: 5000 is outside [800, 2200]".to_owned()
        )]
    );
    let errors: Vec<_> = out
        .iter()
        .filter(|o| matches!(o.msg, MavMessage::PARAM_ERROR(_)))
        .collect();
    assert_eq!(errors.len(), 1);
    assert_eq!(errors[0].dest, Dest::Only(A));
    assert_eq!(
        param_errors(&out)[0].error,
        MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
    );
    // A huge value is told in a short text, not in 39 digits.
    let out = send(&mut v, A, param_set("ACT2_MIN", 3.4e38), 0);
    let text = out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap().to_owned()),
            _ => None,
        })
        .unwrap();
    assert_eq!(text, "ACT2_MIN not set: 3.4e38 is outside [800, 2200]");
    // An unknown name: nothing changes, nothing is echoed, the asker gets DOES_NOT_EXIST.
    let out = send(&mut v, A, param_set("NO_SUCH", 1.0), 0);
    assert!(param_values(&out).is_empty());
    let e = param_errors(&out);
    assert_eq!(e.len(), 1, "{out:?}");
    assert_eq!(e[0].error, MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST);
    assert_eq!(e[0].param_id.to_str().unwrap(), "NO_SUCH");
    // Broadcast (target 0): the name may be another component's, so we stay silent.
    let broadcast = MavMessage::PARAM_SET(dialect::PARAM_SET_DATA {
        param_value: 1.0,
        target_system: 0,
        target_component: 0,
        param_id: "NO_SUCH".into(),
        param_type: dialect::MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    assert!(send(&mut v, A, broadcast, 0).is_empty());
}

#[test]
fn set_survives_a_new_vehicle_from_the_same_file() {
    let dir = temp_dir("params-persist");
    let config = VehicleConfig {
        params_path: Some(dir.join("vehicle.params")),
        ..VehicleConfig::default()
    };
    {
        let mut v = Vehicle::new(config.clone()).unwrap();
        send(&mut v, A, param_set("SR_GPS_RAW_HZ", 2.0), 0);
        send(&mut v, A, param_set("SEL_GCS_TMO_S", 7.5), 0);
    }
    assert!(!dir.join("vehicle.params.tmp").exists());
    let mut v = Vehicle::new(config).unwrap();
    assert_eq!(v.params().value("SR_GPS_RAW_HZ"), Some(2.0));
    assert_eq!(v.params().value("SEL_GCS_TMO_S"), Some(7.5));
    // The restored stream rate is in effect.
    assert_eq!(v.stream_rates().gps_raw_int, 2.0);
    let values = param_values(&send(&mut v, A, read_by_name("SR_GPS_RAW_HZ"), 0));
    assert_eq!(values[0].param_value, 2.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn corrupt_file_stops_start_up_naming_file_and_line() {
    let dir = temp_dir("params-corrupt");
    let path = dir.join("vehicle.params");
    std::fs::write(&path, "SR_ATT_HZ 25\nACT1_MIN\n").unwrap();
    let err = Vehicle::new(VehicleConfig {
        params_path: Some(path),
        ..VehicleConfig::default()
    })
    .unwrap_err();
    assert!(matches!(err, VehicleError::Params(_)));
    let text = err.to_string();
    assert!(
        text.contains("vehicle.params") && text.contains("line 2"),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn invalid_ids_are_refused() {
    for (system_id, component_id) in [(0, 1), (255, 1), (1, 0)] {
        let err = Vehicle::new(VehicleConfig {
            system_id,
            component_id,
            ..VehicleConfig::default()
        })
        .unwrap_err();
        assert!(matches!(err, VehicleError::InvalidIds { .. }));
    }
}

#[test]
fn messages_for_other_systems_are_ignored() {
    let mut v = vehicle();
    let other = MavMessage::PARAM_REQUEST_LIST(dialect::PARAM_REQUEST_LIST_DATA {
        target_system: 7,
        target_component: 1,
    });
    assert!(send(&mut v, A, other, 0).is_empty());
    let other_comp = MavMessage::PARAM_REQUEST_LIST(dialect::PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 154,
    });
    assert!(send(&mut v, A, other_comp, 0).is_empty());
}

#[test]
fn preflight_storage_resets_every_parameter_to_its_default_only_disarmed() {
    use mavlink::dialects::development::MavCmd;
    let dir = temp_dir("params-reset");
    let path = dir.join("params.txt");
    let config = VehicleConfig {
        params_path: Some(path.clone()),
        ..VehicleConfig::default()
    };
    let mut v = Vehicle::new(config.clone()).unwrap();
    v.endpoint_added(A, 0);
    v.endpoint_added(B, 0);
    v.update_state(&parked_state(0));
    for (name, value) in [
        ("ACT2_MIN", 1100.0),
        ("THR_CHAN", 4.0),
        ("SR_ATT_HZ", 20.0),
        ("SEL_GCS_TMO_S", 7.0),
    ] {
        let _ = send(&mut v, A, param_set(name, value), 0);
    }
    assert_eq!(v.selector_config().controller_timeout_ms, 7000);
    let storage = |p1: f32| {
        command_long(
            MavCmd::MAV_CMD_PREFLIGHT_STORAGE,
            [p1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    };
    // Reading and writing the store: accepted, nothing changes.
    for p1 in [0.0, 1.0] {
        let out = send(&mut v, A, storage(p1), 0);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
        assert!(param_values(&out).is_empty());
    }
    assert_eq!(
        acks(&send(&mut v, A, storage(7.0), 0))[0].result,
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    // Armed: refused, with a reason.
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let out = send(&mut v, A, storage(2.0), 0);
    assert_eq!(
        acks(&out)[0].result,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert_eq!(v.params().value("ACT2_MIN"), Some(1100.0));
    assert_eq!(
        result(&mut v, arm_disarm(0.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    // Flying (disarmed, say forced): refused too.
    v.update_state(&flying_state(20_000));
    let out = send(&mut v, A, storage(2.0), 0);
    assert_eq!(
        acks(&out)[0].result,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert_eq!(v.params().value("THR_CHAN"), Some(4.0));
    v.update_state(&parked_state(0));
    // Disarmed on the ground in Manual: the four go back, every client is told each, the
    // file holds nothing.
    let out = send(&mut v, A, storage(2.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(matches!(out[0].msg, MavMessage::COMMAND_ACK(_)));
    let told: Vec<(String, f32)> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::PARAM_VALUE(p) => {
                assert_eq!(o.dest, Dest::All);
                Some((p.param_id.to_str().unwrap().to_owned(), p.param_value))
            }
            _ => None,
        })
        .collect();
    assert_eq!(
        told,
        [
            ("SR_ATT_HZ".to_owned(), 50.0),
            ("SEL_GCS_TMO_S".to_owned(), 3.0),
            ("ACT2_MIN".to_owned(), 1000.0),
            ("THR_CHAN".to_owned(), 3.0)
        ]
    );
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(t)
        if t.text.to_str().unwrap() == "Parameters reset to defaults (4 changed)"))
    );
    // Each applied as a PARAM_SET is: the selector's bound and the stream rate (the hold's
    // move with THR_CHAN: `a_disarmed_vehicle_holds_its_throttle_at_the_minimum`).
    assert_eq!(v.selector_config().controller_timeout_ms, 3000);
    let interval = command_long(
        MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
        [30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let out = send(&mut v, A, interval, 0);
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::MESSAGE_INTERVAL(m)
            if m.message_id == 30 && m.interval_us == 20_000)),
        "{out:?}"
    );
    for i in 0..v.params().count() {
        let p = v.params().get(i).unwrap();
        assert_eq!(p.value.to_bits(), p.default.to_bits(), "{}", p.name);
    }
    let stored = std::fs::read_to_string(&path).unwrap();
    assert!(
        !stored
            .lines()
            .any(|l| !l.starts_with('#') && !l.trim().is_empty()),
        "{stored}"
    );
    // A restart from the file agrees.
    assert_eq!(
        Vehicle::new(config).unwrap().params().value("THR_CHAN"),
        Some(3.0)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_readme_parameter_table_is_the_table() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).unwrap();
    let section = readme
        .split("\n### Parameters\n")
        .nth(1)
        .expect("README has a Parameters section");
    let section = section.split("\n#").next().unwrap();
    let mut documented = std::collections::BTreeMap::new();
    for row in section.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        let name = cells[1].split('`').nth(1).unwrap();
        let default: f32 = cells[2].parse().unwrap();
        let (min, max) = cells[3].split_once('–').unwrap();
        let (min, max): (f32, f32) = (min.parse().unwrap(), max.parse().unwrap());
        let names: Vec<String> = if name.contains("ACTn_") {
            (1..=8)
                .map(|n| name.replace("ACTn", &format!("ACT{n}")))
                .collect()
        } else {
            vec![name.to_owned()]
        };
        for n in names {
            assert!(documented.insert(n, (default, min, max)).is_none(), "{row}");
        }
    }
    let v = vehicle();
    let p = v.params();
    // Exact, but for the one value the table rounds (2.7777… m/s, 10 km/h, as 2.78).
    let close = |a: f32, b: f32| a == b || (a == 2.78 && (b - 2.777_778).abs() < 1e-6);
    for i in 0..p.count() {
        let q = p.get(i).unwrap();
        let Some(&(default, min, max)) = documented.get(q.name) else {
            panic!("{} is not in the README's parameter table", q.name);
        };
        assert!(
            close(default, q.default),
            "{}: {default} vs {}",
            q.name,
            q.default
        );
        assert!(
            close(min, q.min) && close(max, q.max),
            "{}: {min}–{max}",
            q.name
        );
    }
    assert_eq!(
        documented.len(),
        p.count(),
        "the README lists parameters the table lacks"
    );
}

#[test]
fn thr_chan_does_not_move_while_armed() {
    let mut v = vehicle();
    v.update_state(&parked_state(0));
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let out = send(&mut v, A, param_set("THR_CHAN", 4.0), 0);
    assert_eq!(v.params().value("THR_CHAN"), Some(3.0));
    let mut told = Vec::new();
    for o in &out {
        match &o.msg {
            MavMessage::STATUSTEXT(t) => {
                assert_eq!(o.dest, Dest::Only(A));
                told.push(t.text.to_str().unwrap().to_owned());
            }
            MavMessage::PARAM_VALUE(p) => {
                assert_eq!((o.dest, p.param_value), (Dest::All, 3.0));
            }
            MavMessage::PARAM_ERROR(e) => {
                assert_eq!(
                    (o.dest, e.error),
                    (
                        Dest::Only(A),
                        MavParamError::MAV_PARAM_ERROR_PERMISSION_DENIED
                    )
                );
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(told, [gateway::vehicle::THR_CHAN_ARMED]);
    assert_eq!(
        out.iter()
            .filter(|o| matches!(o.msg, MavMessage::PARAM_ERROR(_)))
            .count(),
        1,
        "one PERMISSION_DENIED: {out:?}"
    );
    // Setting the value it has is no change, and other parameters still change.
    let out = send(&mut v, A, param_set("THR_CHAN", 3.0), 0);
    assert!(
        out.iter()
            .all(|o| !matches!(o.msg, MavMessage::STATUSTEXT(_)))
    );
    let _ = send(&mut v, A, param_set("ACT2_MIN", 1100.0), 0);
    assert_eq!(v.params().value("ACT2_MIN"), Some(1100.0));
    // Disarmed, it moves.
    assert_eq!(
        result(&mut v, arm_disarm(0.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let _ = send(&mut v, A, param_set("THR_CHAN", 4.0), 0);
    assert_eq!(v.params().value("THR_CHAN"), Some(4.0));
}
