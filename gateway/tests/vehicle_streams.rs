//! Stream scheduling over simulated time, per endpoint.
#![allow(deprecated)]

mod vehicle_support;

use gateway::vehicle::{Dest, StreamId};
use mavlink::dialects::development::{self as dialect, MavCmd, MavMessage, MavResult};
use vehicle_support::*;

const ATTITUDE: u32 = 30;
const GPS_RAW_INT: u32 = 24;
const HEARTBEAT: u32 = 0;
const VFR_HUD: u32 = 74;
const SECOND: u64 = 1_000_000;

/// MAV_CMD_SET_MESSAGE_INTERVAL for message `msg_id` (a float, as param1 carries it) from
/// endpoint `ep`; what the vehicle answered.
fn set_interval(
    v: &mut gateway::vehicle::Vehicle,
    ep: gateway::vehicle::EndpointId,
    msg_id: f32,
    interval_us: f32,
    now_us: u64,
) -> Vec<gateway::vehicle::Outgoing> {
    let params = [msg_id, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0];
    send(
        v,
        ep,
        command_long(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, params),
        now_us,
    )
}

#[test]
fn default_rates_over_ten_seconds() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    v.update_state(&flying_state(0));
    let sent = run_with_head(&mut v, 0, 10 * SECOND - 1);
    // 50 Hz ATTITUDE, 5 Hz GPS, 10 Hz VFR_HUD, 1 Hz heartbeat, for 10 s.
    assert_eq!(count_for(&sent, A, ATTITUDE), 500);
    assert_eq!(count_for(&sent, A, GPS_RAW_INT), 50);
    assert_eq!(count_for(&sent, A, VFR_HUD), 100);
    assert_eq!(count_for(&sent, A, HEARTBEAT), 10);
    // The first heartbeat goes out at once.
    let first_hb = sent
        .iter()
        .find(|(_, o)| matches!(o.msg, MavMessage::HEARTBEAT(_)))
        .unwrap();
    assert_eq!(first_hb.0, 0);
    // The home fix is announced.
    assert!(sent.iter().any(|(t, o)| *t == 0
        && matches!(&o.msg, MavMessage::STATUSTEXT(s) if s.text.to_str().unwrap().starts_with("Home set"))));
}

#[test]
fn every_stream_is_sent_at_its_configured_rate() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    v.update_state(&flying_state(0));
    let sent = run_with_head(&mut v, 0, 20 * SECOND - 1);
    for id in StreamId::ALL {
        let hz = v.stream_rates().get(id);
        // BATTERY_STATUS carries both batteries at each due time.
        let instances = if id == StreamId::BatteryStatus { 2 } else { 1 };
        let expected = (hz * 20.0).round() as usize * instances;
        assert_eq!(
            count_for(&sent, A, id.message_id()),
            expected,
            "{id:?} at {hz} Hz"
        );
    }
}

#[test]
fn two_endpoints_at_different_attitude_rates() {
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    v.endpoint_added(A, 0);
    v.endpoint_added(B, 0);
    // B asks for ATTITUDE at 4 Hz (250 000 µs); A keeps the 50 Hz default.
    let out = set_interval(&mut v, B, ATTITUDE as f32, 250_000.0, 0);
    let ack = &acks(&out)[0];
    assert_eq!(ack.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
    assert_eq!(ack.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(out.iter().all(|o| o.dest == Dest::Only(B)));

    let sent = run_with_head(&mut v, 0, 10 * SECOND - 1);
    assert_eq!(count_for(&sent, A, ATTITUDE), 500);
    assert_eq!(count_for(&sent, B, ATTITUDE), 40);
    // Other streams are unchanged for B.
    assert_eq!(count_for(&sent, B, GPS_RAW_INT), 50);
    assert_eq!(v.stream_interval_us(A, StreamId::Attitude), Some(20_000));
    assert_eq!(v.stream_interval_us(B, StreamId::Attitude), Some(250_000));
    // Shared streams go out once for both (Dest::All), not once per endpoint.
    let gps_all = sent
        .iter()
        .filter(|(_, o)| o.dest == Dest::All && matches!(o.msg, MavMessage::GPS_RAW_INT(_)))
        .count();
    assert_eq!(gps_all, 50);
}

/// The BATTERY_STATUS ids an endpoint received, in order.
fn battery_ids(
    sent: &[(u64, gateway::vehicle::Outgoing)],
    ep: gateway::vehicle::EndpointId,
) -> Vec<u8> {
    sent.iter()
        .filter(|(_, o)| o.dest == Dest::All || o.dest == Dest::Only(ep))
        .filter_map(|(_, o)| match &o.msg {
            MavMessage::BATTERY_STATUS(b) => Some(b.id),
            _ => None,
        })
        .collect()
}

#[test]
fn both_batteries_follow_each_endpoints_own_rate() {
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    v.endpoint_added(A, 0);
    v.endpoint_added(B, 0);
    // B asks for BATTERY_STATUS at 4 Hz; A keeps the 1 Hz default.
    let out = set_interval(&mut v, B, 147.0, 250_000.0, 0);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let sent = run_with_head(&mut v, 0, 10 * SECOND - 1);
    let (a, b) = (battery_ids(&sent, A), battery_ids(&sent, B));
    assert_eq!(a, [0, 1].repeat(10));
    assert_eq!(b, [0, 1].repeat(40));
    // REQUEST_MESSAGE 147 answers with both too.
    let out = send(
        &mut v,
        A,
        command_long(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [147.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        10 * SECOND,
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let ids: Vec<u8> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::BATTERY_STATUS(b) => Some(b.id),
            _ => None,
        })
        .collect();
    assert_eq!(ids, [0, 1]);
}

#[test]
fn set_message_interval_disable_and_default() {
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    v.endpoint_added(A, 0);
    v.endpoint_added(B, 0);
    let disable = command_long(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [ATTITUDE as f32, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    send(&mut v, A, disable, 0);
    let sent = run_with_head(&mut v, 0, 2 * SECOND - 1);
    assert_eq!(count_for(&sent, A, ATTITUDE), 0);
    assert_eq!(count_for(&sent, B, ATTITUDE), 100);

    // Between -1 and 0, below -1 or NaN: no interval, refused, and the stream stays off.
    for bad in [-0.5, -2.0, f32::NAN] {
        let out = set_interval(&mut v, A, ATTITUDE as f32, bad, 2 * SECOND - 1);
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED, "{bad}");
    }
    assert_eq!(v.stream_interval_us(A, StreamId::Attitude), None);
    let default = command_long(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [ATTITUDE as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    send(&mut v, A, default, 2 * SECOND - 1);
    let sent = run_with_head(&mut v, 2 * SECOND, 4 * SECOND - 1);
    assert_eq!(count_for(&sent, A, ATTITUDE), 100);

    // GET_MESSAGE_INTERVAL reports per endpoint.
    set_interval(&mut v, B, ATTITUDE as f32, -1.0, 4 * SECOND);
    let out = send(
        &mut v,
        B,
        command_long(
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
            [ATTITUDE as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        4 * SECOND,
    );
    let interval = out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::MESSAGE_INTERVAL(m) => Some(m.interval_us),
            _ => None,
        })
        .expect("MESSAGE_INTERVAL follows the ACK");
    assert_eq!(interval, -1);
}

#[test]
fn set_message_interval_refuses_what_is_not_streamed() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    for (msg_id, interval) in [
        (9999.0, 1000.0),
        (ATTITUDE as f32, -7.0),
        (ATTITUDE as f32, f32::NAN),
    ] {
        let out = set_interval(&mut v, A, msg_id, interval, 0);
        assert_eq!(
            acks(&out)[0].result,
            MavResult::MAV_RESULT_DENIED,
            "{msg_id} {interval}"
        );
    }
    assert_eq!(v.stream_interval_us(A, StreamId::Attitude), Some(20_000));
}

fn request_data_stream(stream: dialect::MavDataStream, rate_hz: u16, start: u8) -> MavMessage {
    MavMessage::REQUEST_DATA_STREAM(dialect::REQUEST_DATA_STREAM_DATA {
        req_message_rate: rate_hz,
        target_system: 1,
        target_component: 1,
        req_stream_id: stream,
        start_stop: start,
    })
}

#[test]
fn request_data_stream_changes_only_its_endpoint() {
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    v.endpoint_added(A, 0);
    v.endpoint_added(B, 0);
    // MAVProxy's request: everything at 4 Hz, on its own link.
    send(
        &mut v,
        B,
        request_data_stream(dialect::MavDataStream::MAV_DATA_STREAM_ALL, 4, 1),
        0,
    );
    let sent = run_with_head(&mut v, 0, 10 * SECOND - 1);
    assert_eq!(count_for(&sent, B, ATTITUDE), 40);
    assert_eq!(count_for(&sent, B, GPS_RAW_INT), 40);
    assert_eq!(count_for(&sent, A, ATTITUDE), 500);
    assert_eq!(count_for(&sent, A, GPS_RAW_INT), 50);

    // EXTRA1 (ATTITUDE) at 10 Hz; POSITION stopped.
    send(
        &mut v,
        B,
        request_data_stream(dialect::MavDataStream::MAV_DATA_STREAM_EXTRA1, 10, 1),
        10 * SECOND,
    );
    send(
        &mut v,
        B,
        request_data_stream(dialect::MavDataStream::MAV_DATA_STREAM_POSITION, 10, 0),
        10 * SECOND,
    );
    let sent = run_with_head(&mut v, 10 * SECOND, 20 * SECOND - 1);
    assert_eq!(count_for(&sent, B, ATTITUDE), 100);
    assert_eq!(count_for(&sent, B, 33), 0);
    assert_eq!(count_for(&sent, A, 33), 50);
    // Heartbeats are not a stream: they keep coming.
    assert_eq!(count_for(&sent, B, HEARTBEAT), 10);
}

#[test]
fn stream_rate_parameter_changes_the_default_for_all() {
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    v.endpoint_added(A, 0);
    v.endpoint_added(B, 0);
    // B has its own ATTITUDE rate, which a new default must not override.
    set_interval(&mut v, B, ATTITUDE as f32, 500_000.0, 0);
    send(&mut v, A, param_set("SR_ATT_HZ", 10.0), 0);
    let sent = run_with_head(&mut v, 0, 10 * SECOND - 1);
    assert_eq!(count_for(&sent, A, ATTITUDE), 100);
    assert_eq!(count_for(&sent, B, ATTITUDE), 20);
}

#[test]
fn endpoint_removed_gets_nothing_more() {
    let mut v = vehicle();
    v.update_state(&flying_state(0));
    v.endpoint_added(A, 0);
    v.endpoint_added(B, 0);
    run_with_head(&mut v, 0, SECOND);
    v.endpoint_removed(B);
    let sent = run_with_head(&mut v, SECOND + 1, 3 * SECOND);
    assert!(sent.iter().all(|(_, o)| o.dest != Dest::Only(B)));
    // With only A left, everything goes to A (as All or Only(A)).
    assert!(count_for(&sent, A, ATTITUDE) >= 99);
}

#[test]
fn nothing_but_status_before_the_first_head_frame() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let sent = run(&mut v, 0, 2 * SECOND - 1);
    assert_eq!(count_for(&sent, A, ATTITUDE), 0);
    assert_eq!(count_for(&sent, A, HEARTBEAT), 2);
    assert_eq!(count_for(&sent, A, 1), 2); // SYS_STATUS
    assert_eq!(count_for(&sent, A, 242), 0); // no home yet
}

#[test]
fn attitude_leaves_with_the_frame_and_the_clock_wakes_only_for_clock_streams() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut out = Vec::new();
    v.poll(0, &mut out);
    // Only clock-driven things are scheduled: the next is a second away.
    assert_eq!(v.next_poll_us(), SECOND);
    out.clear();
    v.poll(SECOND / 2, &mut out);
    assert!(out.is_empty());

    // A head frame arrives at an arbitrary phase: ATTITUDE goes out on the poll right after.
    v.update_state(&flying_state(SECOND / 2 + 3_333));
    assert_eq!(v.next_poll_us(), 0, "poll now");
    v.poll(SECOND / 2 + 3_333, &mut out);
    assert!(out.iter().any(|o| matches!(o.msg, MavMessage::ATTITUDE(_))));
    // Frames are arriving: the next clock-driven message rides on a frame, so the timer
    // is set a little more than a frame after it (it fires only if the frames stop).
    assert_eq!(v.next_poll_us(), SECOND + gateway::vehicle::CLOCK_SLACK_US);
    // Without a new frame, nothing head-driven is sent again.
    out.clear();
    v.poll(SECOND / 2 + 30_000, &mut out);
    assert!(out.is_empty());
    // The frames have stopped (more than two periods): the clock is exact again.
    v.poll(SECOND / 2 + 60_000, &mut out);
    assert_eq!(v.next_poll_us(), SECOND);
}

#[test]
fn clock_driven_messages_ride_on_frames_at_most_a_frame_late() {
    // 50 Hz frames at a phase that never hits the heartbeat's whole seconds.
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut out = Vec::new();
    let mut sent = Vec::new();
    let mut t = 7_000;
    while t < 5 * SECOND {
        v.update_state(&flying_state(t));
        v.poll(t, &mut out);
        // No timer falls between this frame and the next (the app would sleep until then).
        assert!(
            v.next_poll_us() > t + 20_000 || v.next_poll_us() <= t,
            "{t}"
        );
        sent.extend(out.drain(..).map(|o| (t, o)));
        t += 20_000;
    }
    let beats: Vec<u64> = sent
        .iter()
        .filter(|(_, o)| matches!(o.msg, MavMessage::HEARTBEAT(_)))
        .map(|(t, _)| *t)
        .collect();
    // One a second, each with the first frame after its whole second (7 ms late here).
    assert_eq!(beats.len(), 5, "{beats:?}");
    for (k, t) in beats.iter().enumerate().skip(1) {
        assert_eq!(*t, k as u64 * SECOND + 7_000);
    }
}

#[test]
fn jittery_frames_keep_the_rates() {
    // Frames 20 ms apart ± 3 ms: ATTITUDE still at 50 Hz, GPS at 5 Hz, none twice per frame.
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut sent = Vec::new();
    let mut out = Vec::new();
    for k in 0..500u64 {
        let jitter = [0, 3_000, 1_000, 5_000, 2_000][(k % 5) as usize];
        let t = k * 20_000 + jitter;
        v.update_state(&flying_state(t));
        v.poll(t, &mut out);
        sent.extend(out.drain(..).map(|o| (t, o)));
    }
    assert_eq!(count_for(&sent, A, ATTITUDE), 500);
    assert_eq!(count_for(&sent, A, GPS_RAW_INT), 50);
    assert_eq!(count_for(&sent, A, VFR_HUD), 100);
}

#[test]
fn home_text_goes_out_on_the_next_poll_even_with_streams_off() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut disable_all = Vec::new();
    v.handle_message(
        A,
        &GCS,
        &request_data_stream(dialect::MavDataStream::MAV_DATA_STREAM_ALL, 0, 0),
        0,
        &mut disable_all,
    );
    run(&mut v, 0, SECOND / 2);
    assert!(v.next_poll_us() >= SECOND, "only the heartbeat is left");
    v.update_state(&flying_state(SECOND / 2));
    assert!(v.next_poll_us() <= SECOND / 2);
    let sent = run(&mut v, SECOND / 2, SECOND / 2);
    assert!(
        sent.iter()
            .any(|(_, o)| matches!(o.msg, MavMessage::STATUSTEXT(_)))
    );
}

#[test]
fn same_inputs_same_outputs() {
    let script = |v: &mut gateway::vehicle::Vehicle| {
        let mut all = Vec::new();
        v.endpoint_added(A, 0);
        v.endpoint_added(B, 3_000);
        for k in 0..250u64 {
            let t = k * 20_000;
            v.update_state(&flying_state(t));
            if k == 40 {
                all.extend(send(
                    v,
                    B,
                    request_data_stream(dialect::MavDataStream::MAV_DATA_STREAM_EXTRA1, 7, 1),
                    t,
                ));
            }
            all.extend(run(v, t, t + 19_999).into_iter().map(|(_, o)| o));
        }
        all
    };
    let a = script(&mut vehicle());
    let b = script(&mut vehicle());
    assert!(a.len() > 500, "{}", a.len());
    assert_eq!(a, b);
}

#[test]
fn next_poll_stays_near_without_endpoints() {
    let mut v = vehicle();
    let mut out = Vec::new();
    v.poll(5 * SECOND, &mut out);
    assert!(out.is_empty());
    assert_eq!(v.next_poll_us(), 6 * SECOND);
}

/// A MAVLink 1 endpoint (`mavlink_version = 1`) beside a MAVLink 2 one: the stream whose
/// message has no MAVLink 1 form (ACTUATOR_OUTPUT_STATUS, 375) is off for it whatever is
/// asked, and asking for a message above id 255 there is refused instead of accepted and
/// never delivered; the MAVLink 2 endpoint is unchanged.
#[test]
fn a_mavlink1_endpoint_is_neither_streamed_nor_promised_what_mavlink1_cannot_carry() {
    const ACTUATOR_OUTPUT_STATUS: u32 = 375;
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    v.endpoint_added(B, 0);
    v.set_endpoint_mavlink1(A, 0);
    v.update_state(&flying_state(0));
    let sent = run_with_head(&mut v, 0, 2 * SECOND - 1);
    assert_eq!(count_for(&sent, A, ACTUATOR_OUTPUT_STATUS), 0);
    assert_eq!(count_for(&sent, B, ACTUATOR_OUTPUT_STATUS), 10, "5 Hz");
    assert_eq!(count_for(&sent, A, ATTITUDE), 100, "the rest as before");
    // Asking for it on A changes nothing; B may.
    let a = acks(&set_interval(&mut v, A, 375.0, 100_000.0, 2 * SECOND));
    assert_eq!(a[0].result, MavResult::MAV_RESULT_DENIED);
    let a = acks(&set_interval(&mut v, B, 375.0, 100_000.0, 2 * SECOND));
    assert_eq!(a[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        v.stream_interval_us(A, StreamId::ActuatorOutputStatus),
        None
    );
    // A legacy REQUEST_DATA_STREAM of every stream does not bring it back on A.
    send(
        &mut v,
        A,
        request_data_stream(dialect::MavDataStream::MAV_DATA_STREAM_ALL, 10, 1),
        2 * SECOND,
    );
    let sent = run_with_head(&mut v, 2 * SECOND, 4 * SECOND - 1);
    assert_eq!(count_for(&sent, A, ACTUATOR_OUTPUT_STATUS), 0);
    assert_eq!(count_for(&sent, B, ACTUATOR_OUTPUT_STATUS), 20, "10 Hz now");
    // One-off requests: above 255 refused on A, answered on B; below 255 answered on A.
    let request = |id: f32| {
        command_long(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    };
    let protocol = command_long(MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION, [0.0; 7]);
    for (ep, msg, expected, follows) in [
        (A, request(436.0), MavResult::MAV_RESULT_UNSUPPORTED, false),
        (A, request(435.0), MavResult::MAV_RESULT_UNSUPPORTED, false),
        (
            A,
            protocol.clone(),
            MavResult::MAV_RESULT_UNSUPPORTED,
            false,
        ),
        (A, request(148.0), MavResult::MAV_RESULT_ACCEPTED, true),
        (B, request(436.0), MavResult::MAV_RESULT_ACCEPTED, true),
        (B, protocol, MavResult::MAV_RESULT_ACCEPTED, true),
    ] {
        let out = send(&mut v, ep, msg.clone(), 4 * SECOND);
        assert_eq!(acks(&out)[0].result, expected, "{ep:?} {msg:?}");
        assert_eq!(out.len() > 1, follows, "{ep:?} {msg:?}: {out:?}");
    }
}
