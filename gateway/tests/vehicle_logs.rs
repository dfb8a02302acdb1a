//! Log download through the vehicle: the tlogs listed and served at the pace the vehicle's
//! poll deadline sets, and never while armed.

mod vehicle_support;

use gateway::vehicle::logs::{LOGS_ARMED, LOGS_STOPPED_ARMED, Pace};
use gateway::vehicle::{Dest, Outgoing, Vehicle};
use mavlink::dialects::development::{self as dialect, MavMessage, MavResult};
use vehicle_support::*;

fn request_data(id: u16, ofs: u32, count: u32) -> MavMessage {
    MavMessage::LOG_REQUEST_DATA(dialect::LOG_REQUEST_DATA_DATA {
        ofs,
        count,
        id,
        target_system: 1,
        target_component: 1,
    })
}

fn log_data(sent: &[(u64, Outgoing)]) -> Vec<(u64, dialect::LOG_DATA_DATA)> {
    sent.iter()
        .filter_map(|(t, o)| match &o.msg {
            MavMessage::LOG_DATA(d) => Some((*t, d.clone())),
            _ => None,
        })
        .collect()
}

fn texts(out: &[Outgoing]) -> Vec<String> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("?").to_owned()),
            _ => None,
        })
        .collect()
}

/// A vehicle serving a log directory with one tlog of `len` bytes, and client [`A`].
fn one_log(name: &str, len: usize) -> (Vehicle, std::path::PathBuf, Vec<u8>) {
    let dir = temp_dir(name);
    let bytes: Vec<u8> = (0..len).map(|k| (k % 251) as u8).collect();
    std::fs::write(dir.join("gateway-20261214T000000Z-0000.tlog"), &bytes).unwrap();
    let mut v = vehicle();
    v.set_log_directory(Some(dir.clone()));
    v.endpoint_added(A, 0);
    (v, dir, bytes)
}

#[test]
fn a_log_is_listed_and_downloaded_at_the_vehicles_own_pace() {
    let (mut v, dir, bytes) = one_log("logs-whole", 90 * 300 + 17);
    v.endpoint_added(B, 0);
    let list = MavMessage::LOG_REQUEST_LIST(dialect::LOG_REQUEST_LIST_DATA {
        start: 0,
        end: 0xffff,
        target_system: 1,
        target_component: 1,
    });
    assert!(send(&mut v, A, list, 0).is_empty());
    let entries: Vec<_> = run(&mut v, 0, 0)
        .into_iter()
        .filter_map(|(_, o)| match &o.msg {
            MavMessage::LOG_ENTRY(e) => Some((o.dest, e.id, e.num_logs, e.size)),
            _ => None,
        })
        .collect();
    assert_eq!(entries, [(Dest::Only(A), 0, 1, bytes.len() as u32)]);

    // The request sets the vehicle's next poll to now, and the poll deadlines carry the
    // download on between heartbeats: 301 packets at 2000/s take about 0.15 s.
    assert!(send(&mut v, A, request_data(0, 0, u32::MAX), 10_000).is_empty());
    assert_eq!(v.next_poll_us(), 0);
    let sent = run(&mut v, 10_000, 1_000_000);
    let data = log_data(&sent);
    let mut got = Vec::new();
    for (_, d) in &data {
        assert_eq!(d.ofs as usize, got.len());
        got.extend_from_slice(&d.data[..usize::from(d.count)]);
    }
    assert_eq!(got, bytes);
    let last_t = data.last().unwrap().0;
    assert!(last_t < 200_000, "finished at {last_t} µs");
    // Only the asker gets them.
    assert!(
        sent.iter()
            .all(|(_, o)| !matches!(o.msg, MavMessage::LOG_DATA(_)) || o.dest == Dest::Only(A))
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_radio_gets_its_download_slowly() {
    let (mut v, dir, _) = one_log("logs-radio", 90 * 300);
    v.set_endpoint_link_rate(A, 5760);
    send(&mut v, A, request_data(0, 0, u32::MAX), 0);
    let sent = run(&mut v, 0, 2_000_000);
    let n = log_data(&sent).len() as u32;
    // A burst of 2, then 18 a second.
    let pace = Pace::for_link(Some(5760));
    assert_eq!(pace.packets_s, 18);
    assert!((2 * 18..=2 * 18 + 2).contains(&n), "{n}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_download_wakes_the_vehicle_for_batches_not_for_every_packet() {
    let (mut v, dir, _) = one_log("logs-wakes", 90 * 1000);
    send(&mut v, A, request_data(0, 0, u32::MAX), 0);
    // The app's timer: a poll whenever the vehicle asks, nothing else (no head frames).
    let (mut t, mut polls, mut packets) = (0, 0, 0);
    let mut out = Vec::new();
    while packets < 1000 && t < 5_000_000 {
        t = t.max(v.next_poll_us());
        v.poll(t, &mut out);
        polls += 1;
        packets += out
            .iter()
            .filter(|o| matches!(o.msg, MavMessage::LOG_DATA(_)))
            .count();
        out.clear();
        assert!(
            v.next_poll_us() > t,
            "busy: the next poll is not later than {t}"
        );
    }
    assert_eq!(packets, 1000);
    // 1000 packets at 2000/s in batches of 20: about 50 polls, and a few for heartbeats.
    assert!(polls <= 60, "{polls} polls");
    assert!((450_000..=550_000).contains(&t), "done at {t} µs");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn no_log_download_while_armed() {
    let (mut v, dir, _) = one_log("logs-armed", 90 * 300);
    v.update_state(&parked_state(0));
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let out = send(&mut v, A, request_data(0, 0, u32::MAX), 0);
    assert_eq!(texts(&out), [LOGS_ARMED]);
    assert!(log_data(&run(&mut v, 0, 500_000)).is_empty());

    // Disarmed, it starts; armed again, it stops at once.
    assert_eq!(
        result(&mut v, arm_disarm(0.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    send(&mut v, A, request_data(0, 0, u32::MAX), 600_000);
    let first = log_data(&run(&mut v, 600_000, 600_000));
    assert!(!first.is_empty());
    assert_eq!(
        result(&mut v, arm_disarm(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let sent = run(&mut v, 600_001, 2_000_000);
    assert!(log_data(&sent).is_empty());
    let told: Vec<Outgoing> = sent.into_iter().map(|(_, o)| o).collect();
    assert!(
        texts(&told).iter().any(|t| t == LOGS_STOPPED_ARMED),
        "{:?}",
        texts(&told)
    );
    std::fs::remove_dir_all(dir).unwrap();
}
