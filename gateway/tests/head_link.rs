//! The head side as the app uses it: `head::spawn` with the embedded simulated head, in real
//! time over links' in-memory pair: states, downlink actuators through the selector, corrupt
//! bytes counted and survived, a link that goes down and comes back.

use std::time::Duration;

use gateway::head::scenario::{Event, LinkState, Presence, SwitchPosition};
use gateway::head::{
    AttitudeConfig, HeadConfig, HeadEvent, HeadHandle, HeadRequest, Scenario, SimHeadConfig, spawn,
};
use gateway::state::VehicleState;
use links::frame::{RequestedMode, TimeSource};
use links::transport::CancellationToken;

fn scenario(rc_switch: SwitchPosition, events: Vec<Event>) -> Scenario {
    Scenario {
        flight: "1".to_owned(),
        then: None,
        seed: 5,
        rc_switch,
        utc_start_unix_s: Some(1_371_297_600),
        events,
        ..Scenario::default()
    }
}

fn elevator_request() -> HeadRequest {
    let mut actuator_us = [None; 8];
    actuator_us[1] = Some(1650);
    actuator_us[6] = Some(1100);
    HeadRequest {
        mode: RequestedMode::Auto,
        actuator_us,
        command: None,
    }
}

/// Collects every state and event for `secs` seconds.
async fn watch_for(h: &mut HeadHandle, secs: f64) -> (Vec<VehicleState>, Vec<HeadEvent>) {
    let end = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
    let mut states = Vec::new();
    let mut events = Vec::new();
    loop {
        tokio::select! {
            () = tokio::time::sleep_until(end) => break,
            changed = h.state.changed() => {
                assert!(changed.is_ok(), "the head task ended");
                states.push(*h.state.borrow_and_update());
            }
            Some(e) = h.events.recv() => events.push(e),
        }
    }
    (states, events)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn embedded_head_flies_counts_errors_and_survives_a_lost_link() {
    let events = vec![
        Event {
            at_s: 0.4,
            corrupt_bytes: Some(80),
            ..Default::default()
        },
        Event {
            at_s: 1.0,
            link: Some(LinkState::Down),
            ..Default::default()
        },
        Event {
            at_s: 1.9,
            link: Some(LinkState::Up),
            ..Default::default()
        },
        Event {
            at_s: 2.2,
            timepulse: Some(Presence::Lost),
            ..Default::default()
        },
    ];
    let config = HeadConfig::Sim(SimHeadConfig {
        scenario_file: None,
        scenario: scenario(SwitchPosition::Auto, events),
    });
    let shutdown = CancellationToken::new();
    let mut h = spawn(&config, &AttitudeConfig::default(), shutdown.clone())
        .await
        .unwrap();
    h.request.send_replace(elevator_request());
    let (states, events) = watch_for(&mut h, 3.4).await;
    shutdown.cancel();

    let frames: Vec<_> = states.iter().filter(|s| s.link.connected).collect();
    // 3.4 s at 50 Hz less 0.9 s of link down: about 125 frames.
    assert!(frames.len() > 90, "{} frames", frames.len());
    let last = states.last().unwrap();
    assert!(last.link.connected, "the link came back");
    assert!(last.link.frame_errors >= 1, "corrupt bytes were counted");
    assert!(
        last.link.frames_lost >= 30,
        "{} frames lost",
        last.link.frames_lost
    );
    assert!(last.attitude.healthy);
    assert_eq!(last.attitude.filter_name, gateway::head::DEFAULT_FILTER);
    // The downlink reached the head: Auto in effect, output 2 from the request, output 7 too.
    assert!(last.selector.auto_active && last.selector.downlink_fresh);
    assert_eq!(last.servo_out_us[1], 1650);
    assert_eq!(last.servo_out_us[6], 1100);
    // The time pulse went missing at 2.2 s: the frames say the TIMER times the cycle.
    assert_eq!(last.time_source, TimeSource::Timer);

    let has = |f: &dyn Fn(&HeadEvent) -> bool| events.iter().any(f);
    assert!(has(
        &|e| matches!(e, HeadEvent::FrameErrors { total_errors, .. } if *total_errors >= 1)
    ));
    let lost = events
        .iter()
        .position(|e| matches!(e, HeadEvent::LinkLost { .. }))
        .expect("link loss reported");
    let back = events
        .iter()
        .rposition(|e| matches!(e, HeadEvent::LinkUp { .. }))
        .expect("link return reported");
    assert!(back > lost);
    assert_eq!(
        events
            .iter()
            .filter(|e| matches!(e, HeadEvent::LinkLost { .. }))
            .count(),
        1,
        "reported once: {events:?}"
    );
    assert!(has(&|e| matches!(
        e,
        HeadEvent::TimeSourceChanged {
            source: TimeSource::Timer
        }
    )));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_manual_the_downlink_never_reaches_outputs_1_to_4() {
    let config = HeadConfig::Sim(SimHeadConfig {
        scenario_file: None,
        scenario: scenario(SwitchPosition::Manual, Vec::new()),
    });
    let shutdown = CancellationToken::new();
    let mut h = spawn(&config, &AttitudeConfig::default(), shutdown.clone())
        .await
        .unwrap();
    h.request.send_replace(elevator_request());
    let (states, _) = watch_for(&mut h, 1.5).await;
    shutdown.cancel();
    assert!(states.len() > 50);
    for s in &states {
        assert!(!s.selector.auto_active);
        let rc: Vec<u16> = s.rc_in_us.iter().map(|r| r.unwrap()).collect();
        assert_eq!(
            s.servo_out_us[..4],
            rc[..],
            "outputs 1–4 follow the RC receiver"
        );
        assert_ne!(s.servo_out_us[1], 1650);
    }
    // The auxiliary outputs still come from the downlink once it arrives.
    assert_eq!(states.last().unwrap().servo_out_us[6], 1100);
}

#[tokio::test]
async fn an_unknown_filter_stops_start_up() {
    let attitude = AttitudeConfig {
        filter: "kalman9000".into(),
        ..AttitudeConfig::default()
    };
    let err = spawn(&HeadConfig::default(), &attitude, CancellationToken::new())
        .await
        .unwrap_err();
    assert!(err.to_string().contains("kalman9000"), "{err}");
}

#[test]
fn head_config_reads_from_toml() {
    #[derive(serde::Deserialize)]
    struct Cfg {
        head: HeadConfig,
        attitude: AttitudeConfig,
    }
    let c: Cfg = toml::from_str(
        r#"
        head.link = "serial:/dev/ttyUSB0:115200"
        [attitude]
        source = "head"
        filter = "nlcf"
        "#,
    )
    .unwrap();
    assert!(matches!(c.head, HeadConfig::Link(_)));
    assert_eq!(c.attitude.filter, "nlcf");
    let c: Cfg = toml::from_str(
        r#"
        [head.sim]
        scenario_file = "configs/scenarios/selector-demo.toml"
        [attitude]
        "#,
    )
    .unwrap();
    assert!(matches!(c.head, HeadConfig::Sim(_)));
    let bad = toml::from_str::<Cfg>("[head.sim]\nscenaro = 1\n[attitude]\n");
    assert!(bad.is_err());
}

/// CRC-16/CCITT-FALSE, the frame protocol's CRC (over version … payload).
fn crc16(bytes: &[u8]) -> u16 {
    let mut crc = 0xFFFFu16;
    for b in bytes {
        crc ^= u16::from(*b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

fn uplink_bytes(seq: u8, version: Option<u8>) -> Vec<u8> {
    let mut u = links::frame::Uplink {
        seq,
        ..Default::default()
    };
    u.timing.cycle = u32::from(seq);
    u.timing.heartbeat = seq;
    u.imu.accel_counts = [0, 0, -256];
    let mut buf = [0u8; links::frame::MAX_FRAME_LEN];
    let n = links::frame::Frame::Uplink(u).encode(&mut buf).unwrap();
    let mut v = buf[..n].to_vec();
    if let Some(version) = version {
        v[2] = version;
        let crc = crc16(&v[2..n - 2]);
        v[n - 2..].copy_from_slice(&crc.to_le_bytes());
    }
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn link_task_reports_version_mismatch_loss_and_return_and_answers_every_frame() {
    use gateway::adapter::{Adapter, AdapterConfig};
    use gateway::head::link::{Channels, HeadLink, LinkTaskOptions, run};
    use links::transport::{LinkEvent, LinkOptions, memory};
    use tokio::sync::{mpsc, watch};

    let shutdown = CancellationToken::new();
    let (gateway_end, mut head_end) = memory::pair(&LinkOptions::default(), shutdown.clone());
    let (state_tx, mut state_rx) = watch::channel(VehicleState::default());
    let (request_tx, request_rx) = watch::channel(HeadRequest::default());
    let (event_tx, mut event_rx) = mpsc::channel(64);
    let options = LinkTaskOptions {
        lost_after: Duration::from_millis(200),
        error_report_interval: Duration::from_secs(5),
        keepalive: Duration::from_millis(50),
    };
    let head = HeadLink::new(
        Adapter::new(&AdapterConfig::default()).unwrap(),
        options,
        gateway_end.sender(),
    );
    tokio::spawn(run(
        gateway_end,
        head,
        Channels {
            state: state_tx,
            request: request_rx,
            events: event_tx,
        },
        shutdown.clone(),
    ));
    let mut actuators = [None; 8];
    actuators[4] = Some(1234);
    request_tx.send_replace(HeadRequest {
        mode: RequestedMode::Auto,
        actuator_us: actuators,
        command: None,
    });
    let send = |b: Vec<u8>| head_end.tx.try_send(bytes::Bytes::from(b)).unwrap();
    for seq in 0..5u8 {
        send(uplink_bytes(seq, None));
    }
    send(uplink_bytes(5, Some(9)));
    let mut garbage = vec![0xA5, 0x5A, 0x01, 0x01, 0x7F];
    garbage.extend(std::iter::repeat_n(0x33, 200));
    send(garbage);
    for seq in 6..10u8 {
        send(uplink_bytes(seq, None));
    }
    tokio::time::sleep(Duration::from_millis(600)).await;
    for seq in 10..15u8 {
        send(uplink_bytes(seq, None));
    }
    tokio::time::sleep(Duration::from_millis(150)).await;
    state_rx.mark_changed();
    let s = *state_rx.borrow_and_update();
    shutdown.cancel();

    assert_eq!(s.link.frames_ok, 14);
    assert!(s.link.frame_errors >= 2, "{:?}", s.link);
    assert_eq!(s.cycle, 14);
    assert!(s.link.connected);
    let mut events = Vec::new();
    while let Ok(e) = event_rx.try_recv() {
        events.push(e);
    }
    let kinds: Vec<String> = events.iter().map(ToString::to_string).collect();
    assert!(
        events.iter().any(|e| matches!(
            e,
            HeadEvent::VersionMismatch {
                head_version: 9,
                gateway_version: 1
            }
        )),
        "{kinds:?}"
    );
    let lost = events
        .iter()
        .position(|e| matches!(e, HeadEvent::LinkLost { .. }))
        .expect("loss reported");
    let ups: Vec<usize> = events
        .iter()
        .enumerate()
        .filter(|(_, e)| matches!(e, HeadEvent::LinkUp { .. }))
        .map(|(i, _)| i)
        .collect();
    assert_eq!(ups.len(), 2, "{kinds:?}");
    assert!(ups[0] < lost && lost < ups[1], "{kinds:?}");

    // Every good uplink was answered with a downlink carrying the request, plus keep-alives
    // while the head was silent.
    let mut downlinks = Vec::new();
    let mut decoder = links::Decoder::new();
    while let Ok(ev) = head_end.rx.try_recv() {
        if let LinkEvent::Data(b) = ev {
            decoder.decode(&b, |r| {
                if let Ok(links::frame::Frame::Downlink(d)) = r {
                    downlinks.push(d);
                }
            });
        }
    }
    assert!(downlinks.len() >= 14 + 5, "{}", downlinks.len());
    assert!(
        downlinks
            .iter()
            .all(|d| d.requested_mode == RequestedMode::Auto && d.actuator_us[4] == Some(1234))
    );
    // Sequence and gateway heartbeat advance by one per frame.
    for w in downlinks.windows(2) {
        assert_eq!(w[1].seq, w[0].seq.wrapping_add(1));
        assert_eq!(
            w[1].gateway_heartbeat,
            w[0].gateway_heartbeat.wrapping_add(1)
        );
    }
}
