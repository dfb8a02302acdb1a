//! Pre-flight calibration (MAV_CMD_PREFLIGHT_CALIBRATION): the gyro's and the airspeed
//! sensor's offsets measured at rest, stored, told and handed to the head side; refused
//! when armed, flying or busy; failed, changing nothing, when the aircraft moves.

mod vehicle_support;

use gateway::adapter::SensorOffsets;
use gateway::state::VehicleState;
use gateway::vehicle::calibration::{self, SAMPLES};
use gateway::vehicle::commands::ARM_REFUSED_CALIBRATING;
use gateway::vehicle::{Dest, Outgoing, SensorUpdate, Vehicle};
use mavlink::dialects::development::{MavCmd, MavMessage, MavResult};
use nalgebra::Vector3;
use vehicle_support::*;

fn calibrate(params: [f32; 7]) -> MavMessage {
    command_long(MavCmd::MAV_CMD_PREFLIGHT_CALIBRATION, params)
}

const GYRO: [f32; 7] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
const AIRSPEED: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0];
const GROUND_PRESSURE: [f32; 7] = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
const LEVEL: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0];
const CANCEL: [f32; 7] = [0.0; 7];

/// The ACK's result and the texts that answer calibration `params` from `from`.
fn answer(
    v: &mut Vehicle,
    from: gateway::vehicle::EndpointId,
    params: [f32; 7],
    now_us: u64,
) -> (MavResult, Vec<(Dest, String)>) {
    let out = send(v, from, calibrate(params), now_us);
    (acks(&out)[0].result, texts(&out))
}

fn texts(out: &[Outgoing]) -> Vec<(Dest, String)> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some((o.dest, t.text.to_str().unwrap_or("").to_owned())),
            _ => None,
        })
        .collect()
}

fn param_values(out: &[Outgoing]) -> Vec<(Dest, String, f32)> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::PARAM_VALUE(p) => Some((
                o.dest,
                p.param_id.to_str().unwrap_or("").to_owned(),
                p.param_value,
            )),
            _ => None,
        })
        .collect()
}

/// Standing still, the gyro reading `gyro` rad/s and the airspeed sensor `diff_pa`.
fn at_rest(t_us: u64, gyro: [f64; 3], diff_pa: f64) -> VehicleState {
    let mut s = parked_state(t_us);
    s.cycle = (t_us / FRAME_US) as u32;
    s.imu.accel_m_s2 = Vector3::new(0.3, 0.0, -9.8);
    s.imu.gyro_rad_s = Vector3::from(gyro);
    s.air.diff_pressure_pa = diff_pa;
    s
}

/// `frames` head frames of `state(t)` from `t0_us`, each polled as the app does.
fn frames(
    v: &mut Vehicle,
    t0_us: u64,
    n: u32,
    state: impl Fn(u64) -> VehicleState,
) -> Vec<Outgoing> {
    let mut out = Vec::new();
    for k in 0..u64::from(n) {
        let t = t0_us + k * FRAME_US;
        v.update_state(&state(t));
        v.poll(t, &mut out);
    }
    out
}

fn value(v: &Vehicle, name: &str) -> f32 {
    v.params().value(name).unwrap()
}

#[test]
fn a_gyro_calibration_at_rest_stores_the_offsets_tells_everyone_and_restarts_the_filter() {
    let mut v = vehicle();
    // At start the head side gets the stored offsets (none), without a restart.
    assert_eq!(
        v.take_sensor_update(),
        Some(SensorUpdate {
            offsets: SensorOffsets::default(),
            reset_filter: false
        })
    );
    let bias = [0.05, -0.02, 0.01];
    v.update_state(&at_rest(0, bias, 0.0));
    assert_eq!(
        answer(&mut v, A, GYRO, 0),
        (
            MavResult::MAV_RESULT_ACCEPTED,
            vec![(Dest::All, "[cal] calibration started: 2 gyro".to_owned())]
        )
    );
    // Meanwhile: no second calibration, no arming (not even forced).
    assert_eq!(
        answer(&mut v, A, AIRSPEED, 0),
        (
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            vec![(
                Dest::Only(A),
                "Calibration refused: one is running".to_owned()
            )]
        )
    );
    for force in [0.0, 2989.0, 21196.0] {
        let out = send(&mut v, A, arm_disarm(1.0, force), 0);
        assert_eq!(
            acks(&out)[0].result,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        assert_eq!(
            texts(&out),
            vec![(Dest::Only(A), ARM_REFUSED_CALIBRATING.to_owned())]
        );
        assert!(!v.armed());
    }
    let half = frames(&mut v, FRAME_US, SAMPLES - 1, |t| at_rest(t, bias, 0.0));
    assert_eq!(
        texts(&half)
            .into_iter()
            .filter(|(_, t)| t.starts_with("[cal]"))
            .collect::<Vec<_>>(),
        vec![(Dest::All, "[cal] progress <50>".to_owned())]
    );
    assert!(param_values(&half).is_empty());
    assert_eq!(
        v.take_sensor_update(),
        None,
        "nothing changes before the end"
    );
    // The last sample: done.
    let out = frames(&mut v, SAMPLES as u64 * FRAME_US, 1, |t| {
        at_rest(t, bias, 0.0)
    });
    let said: Vec<String> = texts(&out).into_iter().map(|(_, t)| t).collect();
    assert!(
        said.contains(&"[cal] calibration done: gyro".to_owned()),
        "{said:?}"
    );
    assert!(
        said.contains(&"Gyro offsets 2.86 -1.15 0.57 deg/s".to_owned()),
        "{said:?}"
    );
    let values = param_values(&out);
    for (i, name) in ["INS_GYROFFS_X", "INS_GYROFFS_Y", "INS_GYROFFS_Z"]
        .into_iter()
        .enumerate()
    {
        assert_eq!(value(&v, name), bias[i] as f32);
        assert!(
            values.contains(&(Dest::All, name.to_owned(), bias[i] as f32)),
            "{values:?}"
        );
    }
    let update = v.take_sensor_update().expect("the head side is told");
    assert!(update.reset_filter);
    assert!((update.offsets.gyro_rad_s - Vector3::from(bias)).amax() < 1e-7);
    assert_eq!(update.offsets.diff_pressure_pa, 0.0);
    assert_eq!(v.take_sensor_update(), None);
    // Over: arming is up to the pre-arm checks again.
    let out = send(&mut v, A, arm_disarm(1.0, 0.0), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(v.armed());
}

#[test]
fn the_airspeed_sensor_is_zeroed_by_param6_and_by_mavproxys_calpress() {
    let mut v = vehicle();
    v.take_sensor_update();
    v.update_state(&at_rest(0, [0.0; 3], 30.0));
    assert_eq!(
        answer(&mut v, A, AIRSPEED, 0),
        (
            MavResult::MAV_RESULT_ACCEPTED,
            vec![(
                Dest::All,
                "[cal] calibration started: 2 airspeed".to_owned()
            )]
        )
    );
    let out = frames(&mut v, FRAME_US, SAMPLES, |t| at_rest(t, [0.0; 3], 30.0));
    let said: Vec<String> = texts(&out).into_iter().map(|(_, t)| t).collect();
    assert!(
        said.contains(&"[cal] calibration done: airspeed".to_owned()),
        "{said:?}"
    );
    assert!(
        said.contains(&"Airspeed offset 30.0 Pa".to_owned()),
        "{said:?}"
    );
    assert_eq!(value(&v, "ARSPD_OFFSET"), 30.0);
    assert_eq!(
        param_values(&out),
        vec![(Dest::All, "ARSPD_OFFSET".to_owned(), 30.0)]
    );
    let update = v.take_sensor_update().unwrap();
    assert_eq!(update.offsets.diff_pressure_pa, 30.0);
    assert!(!update.reset_filter, "the airspeed needs no filter restart");
    // Again with the ground-pressure calibration (MAVProxy's `calpress`): the sensor, now
    // read with 30 Pa taken off, still shows 2 Pa: 32 Pa in all.
    let t0 = 10_000_000;
    let out = send(&mut v, A, calibrate(GROUND_PRESSURE), t0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    frames(&mut v, t0, SAMPLES, |t| at_rest(t, [0.0; 3], 2.0));
    assert_eq!(value(&v, "ARSPD_OFFSET"), 32.0);
    // Without a working airspeed sensor: refused.
    let mut no_pitot = at_rest(t0 + 3_000_000, [0.0; 3], 0.0);
    no_pitot.sensors_ok.0 &= !links::frame::SensorBits::DIFF_PRESSURE;
    v.update_state(&no_pitot);
    assert_eq!(
        answer(&mut v, A, AIRSPEED, t0 + 3_000_000),
        (
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            vec![(
                Dest::Only(A),
                "Calibration refused: no airspeed sensor".to_owned()
            )]
        )
    );
}

#[test]
fn refused_when_armed_moving_without_data_or_not_done_here() {
    let mut v = vehicle();
    assert_eq!(v.take_sensor_update().map(|u| u.reset_filter), Some(false));
    let refusal = |v: &mut Vehicle, params| {
        let (ack, said) = answer(v, A, params, 0);
        assert_eq!(said.len(), 1, "{said:?}");
        assert_eq!(said[0].0, Dest::Only(A), "only the asker hears it");
        (ack, said[0].1.clone())
    };
    let rejected = MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
    assert_eq!(
        refusal(&mut v, GYRO),
        (rejected, "Calibration refused: no sensor data".into())
    );
    // Taxiing, 2 m/s over the ground.
    let mut taxiing = at_rest(0, [0.0; 3], 0.0);
    taxiing.gps.speed_over_ground_m_s = 2.0;
    v.update_state(&taxiing);
    assert_eq!(
        refusal(&mut v, GYRO),
        (rejected, "Calibration refused: moving".into())
    );
    v.update_state(&at_rest(0, [0.0; 3], 0.0));
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    for params in [GYRO, AIRSPEED, GROUND_PRESSURE, LEVEL] {
        assert_eq!(
            refusal(&mut v, params),
            (rejected, "Calibration refused: armed".into())
        );
    }
    assert_eq!(
        result(&mut v, arm_disarm(0.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    // What the gateway cannot calibrate: the compass, the accelerometer (calibrated offline,
    // `estimator calibrate`), RC, ESCs, temperatures, two sensors at once.
    let unsupported = [
        [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        [3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        [1.0, f32::NAN, 1.0, f32::NAN, 0.0, 0.0, 0.0],
        [f32::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ];
    for params in unsupported {
        assert_eq!(
            refusal(&mut v, params),
            (
                MavResult::MAV_RESULT_UNSUPPORTED,
                calibration::UNSUPPORTED_TEXT.into()
            ),
            "{params:?}"
        );
    }
    assert_eq!(v.take_sensor_update(), None, "no refusal changed anything");
    // Disarmed but flying without a fix to tell (a gateway restarted in the air): no gyro or
    // level calibration.
    let mut no_fix = flying_state(0);
    no_fix.gps.fix = gateway::state::GpsFixType::NoFix;
    v.update_state(&no_fix);
    for params in [GYRO, LEVEL] {
        assert_eq!(
            refusal(&mut v, params),
            (rejected, "Calibration refused: flying".into())
        );
    }
    v.update_state(&at_rest(0, [0.0; 3], 0.0));
    // NaN is a parameter left unset (MAVSDK sends its unused ones so): the gyro alone.
    let out = send(
        &mut v,
        A,
        calibrate([1.0, 0.0, 0.0, 0.0, 0.0, f32::NAN, f32::NAN]),
        0,
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        texts(&out),
        vec![(Dest::All, "[cal] calibration started: 2 gyro".to_owned())]
    );
    // Asked again (its ACK lost): it runs on, nothing said again.
    let out = send(&mut v, A, calibrate(GYRO), 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(texts(&out).is_empty());
    assert_eq!(v.take_sensor_update(), None);
}

#[test]
fn moving_cancelled_or_starved_it_fails_and_changes_nothing() {
    let mut v = vehicle();
    v.take_sensor_update();
    let outcome = |out: &[Outgoing]| {
        texts(out)
            .into_iter()
            .map(|(_, t)| t)
            .filter(|t| t.starts_with("[cal] calibration"))
            .collect::<Vec<_>>()
    };
    // Picked up and turned, a quarter of the way through.
    v.update_state(&at_rest(0, [0.0; 3], 0.0));
    send(&mut v, A, calibrate(GYRO), 0);
    let out = frames(&mut v, FRAME_US, SAMPLES, |t| {
        let turning = (25 * FRAME_US..50 * FRAME_US).contains(&t);
        at_rest(t, [0.0, if turning { 0.2 } else { 0.0 }, 0.0], 0.0)
    });
    assert_eq!(
        outcome(&out),
        vec!["[cal] calibration failed: moving, keep it still".to_owned()]
    );
    // Cancelled (MAVSDK's cancel: every parameter 0), to everyone.
    let t0 = 5_000_000;
    send(&mut v, A, calibrate(GYRO), t0);
    frames(&mut v, t0, 10, |t| at_rest(t, [0.1; 3], 0.0));
    assert_eq!(
        answer(&mut v, B, CANCEL, t0 + 300_000),
        (
            MavResult::MAV_RESULT_ACCEPTED,
            vec![(Dest::All, "[cal] calibration cancelled".to_owned())]
        )
    );
    let out = frames(&mut v, t0 + 320_000, SAMPLES, |t| at_rest(t, [0.1; 3], 0.0));
    assert!(outcome(&out).is_empty(), "{:?}", outcome(&out));
    // Nothing to cancel: accepted, nothing said.
    let out = send(&mut v, B, calibrate(CANCEL), t0 + 3_000_000);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(texts(&out).is_empty());
    // The head's frames stop (link lost) half-way: it fails at its deadline.
    let t1 = 20_000_000;
    send(&mut v, A, calibrate(AIRSPEED), t1);
    frames(&mut v, t1, 20, |t| at_rest(t, [0.0; 3], 10.0));
    let sent = run(&mut v, t1 + 20 * FRAME_US, t1 + 6_000_000);
    let failed_at = sent
        .iter()
        .find(|(_, o)| !outcome(std::slice::from_ref(o)).is_empty())
        .map(|(t, _)| *t);
    // At its deadline: the vehicle wakes for it.
    assert_eq!(failed_at, Some(t1 + calibration::DEADLINE_US));
    let out: Vec<Outgoing> = sent.into_iter().map(|(_, o)| o).collect();
    assert_eq!(
        outcome(&out),
        vec!["[cal] calibration failed: no sensor data".to_owned()]
    );
    for name in [
        "INS_GYROFFS_X",
        "INS_GYROFFS_Y",
        "INS_GYROFFS_Z",
        "ARSPD_OFFSET",
    ] {
        assert_eq!(value(&v, name), 0.0, "{name}");
    }
    assert_eq!(v.take_sensor_update(), None);
}

#[test]
fn the_offsets_are_parameters_set_only_disarmed_on_the_ground_and_stored() {
    let dir = temp_dir("calibration-params");
    let config = gateway::vehicle::VehicleConfig {
        params_path: Some(dir.join("params.txt")),
        ..Default::default()
    };
    let mut v = Vehicle::new(config.clone()).unwrap();
    v.update_state(&at_rest(0, [0.0; 3], 0.0));
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    v.take_sensor_update();
    let out = send(&mut v, A, param_set("INS_GYROFFS_Y", 0.07), 0);
    assert_eq!(
        texts(&out),
        vec![(Dest::Only(A), "INS_GYROFFS_Y not changed: armed".to_owned())]
    );
    assert_eq!(value(&v, "INS_GYROFFS_Y"), 0.0);
    // The value it has, written again (a script re-sending what it read): no restart.
    send(&mut v, A, param_set("INS_GYROFFS_Y", 0.0), 0);
    assert_eq!(v.take_sensor_update(), None);
    assert_eq!(
        result(&mut v, arm_disarm(0.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    // Disarmed but flying (a forced disarm): still refused, -0 is no new value either.
    v.update_state(&flying_state(0));
    send(&mut v, A, param_set("ARSPD_OFFSET", 12.0), 0);
    assert_eq!(value(&v, "ARSPD_OFFSET"), 0.0);
    send(&mut v, A, param_set("INS_GYROFFS_X", -0.0), 0);
    assert_eq!(v.take_sensor_update(), None);
    // Flying with no fix to tell, by the airspeed: the gyro's and the trim's refused, the
    // airspeed sensor's offset, whose reading that is, can be put right.
    let mut no_fix = flying_state(0);
    no_fix.gps.fix = gateway::state::GpsFixType::NoFix;
    v.update_state(&no_fix);
    let out = send(&mut v, A, param_set("AHRS_TRIM_X", 0.01), 0);
    assert_eq!(
        texts(&out),
        vec![(Dest::Only(A), "AHRS_TRIM_X not changed: flying".to_owned())]
    );
    send(&mut v, A, param_set("ARSPD_OFFSET", 3.0), 0);
    assert_eq!(value(&v, "ARSPD_OFFSET"), 3.0);
    assert!(v.take_sensor_update().is_some());
    // On the ground, disarmed: set, handed to the head side, stored.
    v.update_state(&at_rest(0, [0.0; 3], 0.0));
    let out = send(&mut v, A, param_set("INS_GYROFFS_Y", 0.07), 0);
    assert_eq!(
        param_values(&out),
        vec![(Dest::All, "INS_GYROFFS_Y".to_owned(), 0.07)]
    );
    let u = v.take_sensor_update().unwrap();
    assert!(u.reset_filter);
    assert_eq!(u.offsets.gyro_rad_s.y, f64::from(0.07f32));
    send(&mut v, A, param_set("ARSPD_OFFSET", 12.0), 0);
    let u = v.take_sensor_update().unwrap();
    assert!(!u.reset_filter);
    assert_eq!(u.offsets.diff_pressure_pa, 12.0);
    // Beyond what the calibration accepts: refused.
    send(&mut v, A, param_set("ARSPD_OFFSET", 150.0), 0);
    assert_eq!(value(&v, "ARSPD_OFFSET"), 12.0);
    // A new vehicle from the same file hands them to its head side at start.
    let mut again = Vehicle::new(config).unwrap();
    let u = again.take_sensor_update().unwrap();
    assert_eq!(u.offsets.diff_pressure_pa, 12.0);
    assert_eq!(u.offsets.gyro_rad_s.y, f64::from(0.07f32));
    assert!(!u.reset_filter);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_level_calibration_trims_the_attitude_the_aircraft_stands_at() {
    let mut v = vehicle();
    v.take_sensor_update();
    let standing = |t| {
        let mut s = at_rest(t, [0.0; 3], 0.0);
        s.attitude.euler = gateway::state::Attitude::default().euler;
        s.attitude.euler.roll_rad = (-1.5f64).to_radians();
        s.attitude.euler.pitch_rad = 2f64.to_radians();
        s
    };
    // Not before the attitude is healthy.
    let mut unready = standing(0);
    unready.attitude.healthy = false;
    v.update_state(&unready);
    assert_eq!(
        answer(&mut v, A, LEVEL, 0),
        (
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            vec![(
                Dest::Only(A),
                "Calibration refused: attitude not ready".to_owned()
            )]
        )
    );
    v.update_state(&standing(0));
    assert_eq!(
        answer(&mut v, A, LEVEL, 0),
        (
            MavResult::MAV_RESULT_ACCEPTED,
            vec![(Dest::All, "[cal] calibration started: 2 level".to_owned())]
        )
    );
    let out = frames(&mut v, FRAME_US, SAMPLES, standing);
    let said: Vec<String> = texts(&out).into_iter().map(|(_, t)| t).collect();
    assert!(
        said.ends_with(&[
            "Level trim roll -1.50 pitch 2.00 deg".to_owned(),
            "[cal] calibration done: level".to_owned()
        ]),
        "{said:?}"
    );
    let (x, y) = (value(&v, "AHRS_TRIM_X"), value(&v, "AHRS_TRIM_Y"));
    assert!((f64::from(x).to_degrees() + 1.5).abs() < 1e-4, "{x}");
    assert!((f64::from(y).to_degrees() - 2.0).abs() < 1e-4, "{y}");
    let names: Vec<String> = param_values(&out).into_iter().map(|(_, n, _)| n).collect();
    assert_eq!(names, ["AHRS_TRIM_X", "AHRS_TRIM_Y"]);
    let u = v.take_sensor_update().unwrap();
    assert!(!u.reset_filter, "a trim turns the output only");
    assert_eq!(u.offsets.trim_pitch_rad, f64::from(y));
    assert_eq!(u.offsets.gyro_rad_s, Vector3::zeros());
}

#[test]
fn a_reset_to_defaults_while_taxiing_holds_the_offsets_and_counts_only_what_changed() {
    let mut v = vehicle();
    v.update_state(&at_rest(0, [0.0; 3], 0.0));
    send(&mut v, A, param_set("INS_GYROFFS_X", 0.02), 0);
    send(&mut v, A, param_set("ACT2_MIN", 1100.0), 0);
    v.take_sensor_update();
    // Taxiing at 3 m/s: on the ground for the reset (QGroundControl's "Reset all to
    // firmware's defaults"), moving for the calibration's parameters.
    let mut taxiing = at_rest(FRAME_US, [0.0; 3], 0.0);
    taxiing.gps.speed_over_ground_m_s = 3.0;
    v.update_state(&taxiing);
    let storage = command_long(
        MavCmd::MAV_CMD_PREFLIGHT_STORAGE,
        [2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let out = send(&mut v, A, storage, 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let said: Vec<String> = texts(&out).into_iter().map(|(_, t)| t).collect();
    assert!(
        said.contains(&"INS_GYROFFS_X not changed: moving".to_owned()),
        "{said:?}"
    );
    assert!(
        said.contains(&"Parameters reset to defaults (1 changed)".to_owned()),
        "{said:?}"
    );
    assert_eq!(value(&v, "ACT2_MIN"), 1000.0);
    assert_eq!(value(&v, "INS_GYROFFS_X"), 0.02);
    assert_eq!(v.take_sensor_update(), None);
}
