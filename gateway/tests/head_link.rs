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
