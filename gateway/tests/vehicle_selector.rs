//! The vehicle's selector on virtual time: Auto granted and refused, each gate's loss drops
//! to Manual with a text naming it, actuator commands refused in Manual and never in the
//! downlink, accepted, clamped and slew-limited in Auto, the actuator timeout, both mode
//! numberings, CURRENT_MODE / AVAILABLE_MODES.
#![allow(deprecated)]

mod vehicle_support;

use gateway::state::VehicleState;
use gateway::vehicle::commands::FORCE_DISARM;
use gateway::vehicle::modes::ModeNumbering;
use gateway::vehicle::{Dest, Origin, Outgoing, Vehicle, VehicleConfig};
use links::frame::RequestedMode;
use mavlink::dialects::development::{self as dialect, MavCmd, MavMessage, MavResult};
use vehicle_support::*;

/// The simulated world around the vehicle: head frames at 50 Hz and a GCS heartbeating.
struct World {
    t_us: u64,
    heartbeat: u8,
    /// The head's hardware would be in Auto if the gateway asks (switch Auto, DSP alive).
    switch_auto: bool,
    rc_present: bool,
    attitude_healthy: bool,
    dsp_alive: bool,
    frames: bool,
    gcs: bool,
    /// The GCS signs its heartbeats and commands (its endpoint checks signatures).
    signed: bool,
    /// The head stays in Manual whatever it is asked (its selector hardware says so).
    head_stays_manual: bool,
    out: Vec<Outgoing>,
}

impl World {
    fn new() -> Self {
        World {
            t_us: 0,
            heartbeat: 0,
            switch_auto: true,
            rc_present: true,
            attitude_healthy: true,
            dsp_alive: true,
            frames: true,
            gcs: true,
            signed: false,
            head_stays_manual: false,
            out: Vec::new(),
        }
    }

    fn state(&self, v: &Vehicle) -> VehicleState {
        let mut s = flying_state(self.t_us);
        s.head_heartbeat = self.heartbeat;
        s.cycle = (self.t_us / FRAME_US) as u32;
        s.attitude.healthy = self.attitude_healthy;
        s.selector.rc_switch_manual = !self.switch_auto || !self.rc_present;
        s.selector.rc_present = self.rc_present;
        s.selector.heartbeat_ok = self.dsp_alive;
        // The head does what the gateway asked, within Table 3.3.
        let asked = v.head_request().mode == RequestedMode::Auto;
        s.selector.auto_active = asked
            && self.dsp_alive
            && self.switch_auto
            && self.rc_present
            && !self.head_stays_manual;
        // What it drives: the pilot's sticks (throttle at 1200 us) and its centre on 5-8,
        // outputs 1-4 from the downlink in Auto, 5-8 from it whenever commanded.
        s.servo_out_us[2] = 1200;
        s.servo_out_us[4..].fill(1500);
        for (i, us) in v.head_request().actuator_us.into_iter().enumerate() {
            if let Some(us) = us.filter(|_| i >= 4 || s.selector.auto_active) {
                s.servo_out_us[i] = us;
            }
        }
        s
    }

    /// Runs the world for `ms` milliseconds.
    fn run(&mut self, v: &mut Vehicle, ms: u64) {
        let end = self.t_us + ms * 1000;
        while self.t_us < end {
            self.t_us += FRAME_US;
            if self.gcs && self.t_us % 1_000_000 == 0 {
                let hb = gcs_heartbeat();
                v.handle_message(self.origin(), &GCS, &hb, self.t_us, &mut self.out);
            }
            // Polls due between frames (the selector's deadlines among them).
            while v.next_poll_us() < self.t_us {
                let t = v.next_poll_us();
                v.poll(t, &mut self.out);
            }
            if self.frames {
                if self.dsp_alive {
                    self.heartbeat = self.heartbeat.wrapping_add(1);
                }
                let s = self.state(v);
                v.update_state_at(&s, self.t_us);
            }
            v.poll(self.t_us, &mut self.out);
        }
    }

    fn texts(&mut self) -> Vec<String> {
        drain_texts(&mut self.out)
    }

    /// Where the GCS's messages come from.
    fn origin(&self) -> Origin {
        Origin {
            endpoint: A,
            signed: self.signed,
        }
    }

    fn command(&mut self, v: &mut Vehicle, cmd: MavCmd, p: [f32; 7]) -> MavResult {
        let out = send(v, self.origin(), command_long(cmd, p), self.t_us);
        let ack = acks(&out);
        self.out.extend(out);
        ack[0].result
    }

    fn set_manual(&mut self, v: &mut Vehicle) -> MavResult {
        self.command(
            v,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }

    fn set_auto(&mut self, v: &mut Vehicle) -> MavResult {
        self.command(
            v,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }
}

/// A second ground station (system 250), beside [`GCS`].
const OTHER_GCS: mavlink::MavHeader = mavlink::MavHeader {
    system_id: 250,
    component_id: 190,
    sequence: 0,
};

fn servo(output: f32, us: f32) -> [f32; 7] {
    [output, us, 0.0, 0.0, 0.0, 0.0, 0.0]
}

/// In Auto, granted to the GCS over A (its frames signed if `signed`), a servo command
/// applied.
fn in_auto_as(signed: bool) -> (Vehicle, World) {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    w.signed = signed;
    w.run(&mut v, 1500);
    assert_eq!(
        w.set_auto(&mut v),
        MavResult::MAV_RESULT_ACCEPTED,
        "{:?}",
        w.texts()
    );
    let granted = if signed {
        "AUTO: controlled by 255/190 (signed)"
    } else {
        "AUTO: controlled by 255/190"
    };
    let texts = w.texts();
    assert!(texts.iter().any(|t| t == granted), "{texts:?}");
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1700.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    w.run(&mut v, 100);
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    assert_eq!(v.reported_mode(), gateway::vehicle::modes::FlightMode::Auto);
    w.texts();
    (v, w)
}

fn in_auto() -> (Vehicle, World) {
    in_auto_as(false)
}

#[test]
fn auto_is_refused_while_a_gate_is_closed_and_says_which() {
    // Nothing yet: head heartbeat and controller both missing.
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
    let t = w.texts();
    assert!(
        t.iter()
            .any(|t| t.starts_with("AUTO denied: head heartbeat lost")),
        "{t:?}"
    );

    type Setup = fn(&mut World);
    let cases: [(Setup, &str); 4] = [
        (|w| w.switch_auto = false, "RC switch in MANUAL"),
        (|w| w.rc_present = false, "RC signal lost"),
        (|w| w.attitude_healthy = false, "attitude unhealthy"),
        (|w| w.dsp_alive = false, "head heartbeat lost"),
    ];
    for (setup, why) in cases {
        let mut v = vehicle();
        v.endpoint_added(A, 0);
        let mut w = World::new();
        setup(&mut w);
        w.run(&mut v, 1500);
        w.texts();
        assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_DENIED, "{why}");
        let t = w.texts();
        assert!(
            t.iter()
                .any(|t| t.starts_with("AUTO denied") && t.contains(why)),
            "{why}: {t:?}"
        );
        assert_eq!(v.head_request().mode, RequestedMode::Manual);
    }
    // No GCS heartbeat.
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    w.gcs = false;
    w.run(&mut v, 1500);
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
    assert!(
        w.texts()
            .iter()
            .any(|t| t.contains("no GCS/controller heartbeat"))
    );
}

#[test]
fn each_gate_loss_drops_to_manual_at_once_and_says_why() {
    type Break = fn(&mut World);
    let cases: [(Break, &str, u64); 6] = [
        (
            |w| w.dsp_alive = false,
            "head heartbeat lost",
            5 * FRAME_US + FRAME_US,
        ),
        (
            |w| w.frames = false,
            "head heartbeat lost",
            5 * FRAME_US + FRAME_US,
        ),
        (|w| w.switch_auto = false, "RC switch in MANUAL", FRAME_US),
        (|w| w.rc_present = false, "RC signal lost", FRAME_US),
        (
            |w| w.attitude_healthy = false,
            "attitude unhealthy",
            FRAME_US,
        ),
        (|w| w.gcs = false, "no GCS/controller heartbeat", 4_000_000),
    ];
    for (brk, why, bound_us) in cases {
        let (mut v, mut w) = in_auto();
        // Keep commanding so the actuator timeout stays out of it.
        let t0 = w.t_us;
        brk(&mut w);
        let mut fell_at = None;
        // Frame by frame: "at once" is the first frame that shows the gate closed.
        while w.t_us < t0 + 6_000_000 {
            let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1700.0));
            w.run(&mut v, FRAME_US / 1000);
            if v.head_request().mode == RequestedMode::Manual {
                fell_at = Some(w.t_us);
                break;
            }
        }
        let fell_at = fell_at.unwrap_or_else(|| panic!("{why}: still Auto"));
        assert!(fell_at - t0 <= bound_us, "{why}: after {} µs", fell_at - t0);
        let t = w.texts();
        assert!(
            t.iter()
                .any(|t| t.starts_with("MANUAL: ") && t.contains(why)),
            "{why}: {t:?}"
        );
        // Outputs 1–4 leave the downlink at once.
        assert_eq!(v.head_request().actuator_us[..4], [None; 4], "{why}");
        // Auto does not come back by itself.
        w.run(&mut v, 300);
        assert_eq!(v.head_request().mode, RequestedMode::Manual, "{why}");
        // Every gate open again and Auto granted again: the command from before the fall
        // does not come back by itself either.
        (w.dsp_alive, w.frames, w.switch_auto, w.rc_present) = (true, true, true, true);
        (w.attitude_healthy, w.gcs) = (true, true);
        w.run(&mut v, 1500);
        assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED, "{why}");
        let a = v.head_request().actuator_us;
        assert_eq!((a[0], a[1], a[3]), (None, None, None), "{why}: {a:?}");
    }
}

#[test]
fn the_controllers_heartbeat_counts_not_anyone_elses() {
    let (mut v, mut w) = in_auto();
    assert_eq!(v.controller(), Some((255, 190)));
    // Another GCS keeps heartbeating; the controller goes silent.
    w.gcs = false;
    let other = OTHER_GCS;
    let t0 = w.t_us;
    while w.t_us < t0 + 5_000_000 && v.head_request().mode == RequestedMode::Auto {
        let hb = gcs_heartbeat();
        v.handle_message(B, &other, &hb, w.t_us, &mut w.out);
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1700.0));
        w.run(&mut v, 200);
    }
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    assert!(
        w.texts()
            .iter()
            .any(|t| t.contains("no GCS/controller heartbeat"))
    );
}

#[test]
fn actuator_commands_in_manual_are_refused_and_never_reach_the_head() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    w.run(&mut v, 1500);
    for o in 1..=4 {
        assert_eq!(
            w.command(
                &mut v,
                MavCmd::MAV_CMD_DO_SET_SERVO,
                servo(o as f32, 1700.0)
            ),
            MavResult::MAV_RESULT_DENIED
        );
    }
    let mut act = [f32::NAN; 7];
    act[1] = 0.5;
    act[6] = 0.0;
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_ACTUATOR, act),
        MavResult::MAV_RESULT_DENIED
    );
    // A second later, so that the first of the messages below has a text of its own.
    w.run(&mut v, 1000);
    w.texts();
    let mut out = Vec::new();
    for msg in [
        MavMessage::RC_CHANNELS_OVERRIDE(dialect::RC_CHANNELS_OVERRIDE_DATA {
            chan2_raw: 1900,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        MavMessage::MANUAL_CONTROL(dialect::MANUAL_CONTROL_DATA {
            x: 1000,
            y: 500,
            z: 800,
            r: 0,
            target: 1,
            ..Default::default()
        }),
        MavMessage::SET_ACTUATOR_CONTROL_TARGET(dialect::SET_ACTUATOR_CONTROL_TARGET_DATA {
            controls: [0.5, 0.5, 0.5, 0.5, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    ] {
        v.handle_message(A, &GCS, &msg, w.t_us, &mut out);
        w.run(&mut v, 100);
        assert_eq!(v.head_request().actuator_us[..4], [None; 4], "{msg:?}");
    }
    // One refusal text per second at most, naming Manual.
    let texts: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_owned()),
            _ => None,
        })
        .collect();
    assert_eq!(
        texts,
        ["Output 2 refused: MANUAL (RC pilot flies 1-4)"],
        "{texts:?}"
    );
    // Outputs 5–8 are allowed in Manual.
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(6.0, 1300.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    w.run(&mut v, 500);
    assert_eq!(v.head_request().actuator_us[5], Some(1300));
    assert_eq!(v.head_request().actuator_us[..4], [None; 4]);
    // Nothing refused in Manual was kept for later: granted Auto, outputs 1, 2 and 4 are
    // still uncommanded (3, the throttle, is held at its minimum: disarmed).
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    let a = v.head_request().actuator_us;
    assert_eq!(a[..4], [None, None, Some(1000), None], "{a:?}");
}

#[test]
fn in_auto_only_the_controller_moves_the_flight_outputs() {
    let (mut v, mut w) = in_auto();
    assert_eq!(v.controller(), Some((255, 190)));
    // (Within the 500 ms actuator timeout throughout: the controller commanded 100 ms ago.)
    w.run(&mut v, 100);
    assert_eq!(v.head_request().actuator_us[1], Some(1700));
    let other = OTHER_GCS;
    let from_other = |v: &mut Vehicle, w: &mut World, msg: MavMessage| {
        let mut out = Vec::new();
        v.handle_message(B, &other, &msg, w.t_us, &mut out);
        out
    };
    // A second client's servo command on a flight output: denied, named, nothing moves.
    let out = from_other(
        &mut v,
        &mut w,
        command_long(MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1300.0)),
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(t)
        if t.text.to_str().unwrap_or("").contains("controlled by 255/190")))
    );
    // Nor by the other message kinds, nor by releasing an output.
    let target =
        MavMessage::SET_ACTUATOR_CONTROL_TARGET(dialect::SET_ACTUATOR_CONTROL_TARGET_DATA {
            controls: [0.0, -1.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
    from_other(&mut v, &mut w, target);
    let release = MavMessage::RC_CHANNELS_OVERRIDE(dialect::RC_CHANNELS_OVERRIDE_DATA {
        target_system: 1,
        target_component: 1,
        chan2_raw: 0,
        ..Default::default()
    });
    from_other(&mut v, &mut w, release);
    let manual = MavMessage::MANUAL_CONTROL(dialect::MANUAL_CONTROL_DATA {
        target: 1,
        x: -1000,
        ..Default::default()
    });
    from_other(&mut v, &mut w, manual);
    w.run(&mut v, 100);
    assert_eq!(
        v.head_request().actuator_us[1],
        Some(1700),
        "still the controller's"
    );
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    // Outputs 5–8 stay open to every client.
    let out = from_other(
        &mut v,
        &mut w,
        command_long(MavCmd::MAV_CMD_DO_SET_SERVO, servo(6.0, 1800.0)),
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    // The controller itself still commands them.
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1600.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    w.run(&mut v, 300);
    assert_eq!(v.head_request().actuator_us[1], Some(1600));
}

/// Every STATUSTEXT in `out`, with where it goes.
fn texts_with_dest(out: &[Outgoing]) -> Vec<(Dest, String)> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some((o.dest, t.text.to_str().unwrap_or("").to_owned())),
            _ => None,
        })
        .collect()
}

/// In Auto, granted to the GCS's signed request over A, a signed servo command applied.
fn in_signed_auto() -> (Vehicle, World) {
    let (mut v, mut w) = in_auto_as(true);
    w.run(&mut v, 200);
    assert_eq!(v.head_request().actuator_us[1], Some(1700));
    (v, w)
}

#[test]
fn a_signed_controller_is_obeyed_only_in_signed_frames() {
    let (mut v, mut w) = in_signed_auto();
    // An unsigned command with the controller's ids does not move the flight outputs.
    let out = send(
        &mut v,
        A,
        command_long(MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1300.0)),
        w.t_us,
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
    assert!(
        texts_with_dest(&out)
            .iter()
            .any(|(_, t)| t == "Outputs 1-4: AUTO controlled by 255/190 (signed)"),
        "{out:?}"
    );
    // Given the time to slew there (400 µs at 4000 µs/s), it would have.
    w.run(&mut v, 100);
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    assert_eq!(v.head_request().actuator_us[1], Some(1700));
}

#[test]
fn a_signed_controller_is_kept_only_by_signed_heartbeats() {
    // The controller falls silent. Heartbeats with its ids go on over B: signed in the first
    // run (Auto stays), unsigned in the second (a forgery, or a second ground station with
    // the same default ids: Manual within gate (c)'s bound).
    for signed in [true, false] {
        let (mut v, mut w) = in_signed_auto();
        w.gcs = false;
        let t0 = w.t_us;
        while w.t_us < t0 + 5_000_000 && v.head_request().mode == RequestedMode::Auto {
            let from = Origin {
                endpoint: B,
                signed,
            };
            v.handle_message(from, &GCS, &gcs_heartbeat(), w.t_us, &mut w.out);
            let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1700.0));
            w.run(&mut v, 200);
        }
        let texts = w.texts();
        if signed {
            assert_eq!(v.head_request().mode, RequestedMode::Auto, "{texts:?}");
        } else {
            assert_eq!(v.head_request().mode, RequestedMode::Manual);
            assert!(
                texts
                    .iter()
                    .any(|t| t.contains("no GCS/controller heartbeat")),
                "{texts:?}"
            );
            assert!(w.t_us - t0 <= 4_200_000, "{} us", w.t_us - t0);
        }
    }
}

#[test]
fn a_signed_auto_request_needs_a_signed_heartbeat() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    // The GCS's heartbeats arrive unsigned; its Auto request is signed.
    let mut w = World::new();
    w.run(&mut v, 1500);
    w.signed = true;
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_DENIED);
    assert!(
        w.texts()
            .iter()
            .any(|t| t.contains("no GCS/controller heartbeat"))
    );
    // Once its heartbeats are signed too, Auto is granted.
    w.run(&mut v, 1000);
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn auto_passing_to_another_client_is_told_to_every_client() {
    let (mut v, mut w) = in_auto();
    let mut out = Vec::new();
    v.handle_message(B, &OTHER_GCS, &gcs_heartbeat(), w.t_us, &mut out);
    let auto = command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    // The controller asking again: told alone, as at the first grant.
    let out = send(&mut v, A, auto.clone(), w.t_us);
    let texts = texts_with_dest(&out);
    assert_eq!(
        texts,
        [(Dest::Only(A), "AUTO: controlled by 255/190".to_owned())]
    );
    // Another client takes Auto over: every client hears it, the one who lost it included.
    let mut out = Vec::new();
    v.handle_message(B, &OTHER_GCS, &auto, w.t_us, &mut out);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let told = texts_with_dest(&out);
    assert_eq!(
        told,
        [(
            Dest::All,
            "AUTO: control passed from 255/190 to 250/190".to_owned()
        )]
    );
    assert_eq!(v.controller(), Some((250, 190)));
    // From now on the first controller is the other client.
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1300.0)),
        MavResult::MAV_RESULT_DENIED
    );
    let texts = w.texts();
    assert!(
        texts
            .iter()
            .any(|t| t == "Outputs 1-4: AUTO controlled by 250/190"),
        "{texts:?}"
    );
}

#[test]
fn actuator_commands_in_auto_are_clamped_slewed_and_time_out() {
    let (mut v, mut w) = in_auto();
    // The elevator slews from trim (1500) at ACT_SLEW = 4000 µs/s to 1700.
    w.run(&mut v, 100);
    assert_eq!(v.head_request().actuator_us[1], Some(1700));
    // Out of range: clamped to ACT2_MAX and said so.
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 2500.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let t = w.texts();
    assert!(
        t.iter().any(|t| t == "Output 2: 2500 us clamped to 2000"),
        "{t:?}"
    );
    w.run(&mut v, 20);
    let step = v.head_request().actuator_us[1].unwrap();
    assert!(
        step > 1700 && step <= 1700 + 80 + 1,
        "slewed by {}",
        step - 1700
    );
    w.run(&mut v, 300);
    assert_eq!(v.head_request().actuator_us[1], Some(2000));
    // No output beyond 8.
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(9.0, 1500.0)),
        MavResult::MAV_RESULT_DENIED
    );
    // Silence: the failsafe (Manual) after 500 ms, and it says so.
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 2000.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let t0 = w.t_us;
    while v.head_request().mode == RequestedMode::Auto && w.t_us < t0 + 2_000_000 {
        w.run(&mut v, 20);
    }
    let after = w.t_us - t0;
    assert!((480_000..=560_000).contains(&after), "after {after} µs");
    assert!(
        w.texts()
            .iter()
            .any(|t| t.contains("actuator commands timed out"))
    );
}

#[test]
fn a_manual_request_is_always_obeyed() {
    let (mut v, mut w) = in_auto();
    let r = w.command(
        &mut v,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    assert_eq!(v.head_request().actuator_us[..4], [None; 4]);
    // The Manual request released outputs 1-4: Auto again does not bring the old 1700 back.
    w.run(&mut v, 100);
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    let a = v.head_request().actuator_us;
    assert_eq!((a[0], a[1], a[3]), (None, None, None), "{a:?}");
    // SET_MODE in PX4's layout works too, both ways.
    let (mut v, mut w) = in_auto();
    let msg = MavMessage::SET_MODE(dialect::SET_MODE_DATA {
        custom_mode: 1 << 16,
        target_system: 1,
        base_mode: dialect::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    let _ = send(&mut v, A, msg, w.t_us);
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    w.run(&mut v, 100);
    let msg = MavMessage::SET_MODE(dialect::SET_MODE_DATA {
        custom_mode: (4 << 16) | (4 << 24),
        target_system: 1,
        base_mode: dialect::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    let _ = send(&mut v, A, msg, w.t_us);
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    assert_eq!(v.head_request().actuator_us[1], None);
    // DO_SET_STANDARD_MODE MISSION is Auto; others are refused.
    let r = w.command(
        &mut v,
        MavCmd::MAV_CMD_DO_SET_STANDARD_MODE,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
}

/// The HEARTBEATs in `out` (drained) as their AUTO flag: those to every endpoint, and the
/// count of those to the requester alone (DO_SET_MODE's confirmation).
fn heartbeats_auto(out: &mut Vec<Outgoing>) -> (Vec<bool>, usize) {
    let mut all = Vec::new();
    let mut replies = 0;
    for o in out.drain(..) {
        if let MavMessage::HEARTBEAT(h) = o.msg {
            match o.dest {
                Dest::All => all.push(
                    h.base_mode
                        .contains(dialect::MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED),
                ),
                Dest::Only(_) => replies += 1,
            }
        }
    }
    (all, replies)
}

#[test]
fn heartbeats_go_to_all_when_the_mode_changes_not_when_a_request_repeats() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    // Heartbeats are scheduled at whole seconds: everything below happens between 1 and 2 s.
    w.run(&mut v, 1100);
    w.out.clear();
    let manual = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..5 {
        let r = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, manual);
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
        w.run(&mut v, 20);
    }
    // Each request gets its acknowledgement and a heartbeat back; nobody else hears of it.
    assert_eq!(heartbeats_auto(&mut w.out), (vec![], 5));
    // A real change: one heartbeat to all as soon as the head reports Auto (its next frame).
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    w.run(&mut v, 40);
    assert_eq!(v.reported_mode(), gateway::vehicle::modes::FlightMode::Auto);
    assert_eq!(heartbeats_auto(&mut w.out), (vec![true], 1));
    // Repeating the granted request changes nothing the heartbeat reports.
    for _ in 0..5 {
        assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
        w.run(&mut v, 20);
    }
    assert_eq!(heartbeats_auto(&mut w.out), (vec![], 5));
    // Back to Manual: again one heartbeat to all, at once.
    let r = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, manual);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    w.run(&mut v, 40);
    assert!(w.t_us < 1_500_000, "{}", w.t_us);
    assert_eq!(heartbeats_auto(&mut w.out), (vec![false], 1));
}

#[test]
fn reported_mode_is_the_heads_in_the_configured_numbering() {
    for (numbering, manual, auto) in [
        (ModeNumbering::Ardupilot, 0u32, 10u32),
        (ModeNumbering::Px4, 1 << 16, (4 << 16) | (4 << 24)),
    ] {
        let config = VehicleConfig {
            mode_numbering: numbering,
            ..Default::default()
        };
        let mut v = Vehicle::new(config).unwrap();
        v.endpoint_added(A, 0);
        let mut w = World::new();
        w.run(&mut v, 1500);
        let custom = |v: &Vehicle| match v.heartbeat() {
            MavMessage::HEARTBEAT(h) => h.custom_mode,
            _ => unreachable!(),
        };
        assert_eq!(custom(&v), manual);
        w.out.clear();
        assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1600.0));
        w.run(&mut v, 100);
        assert_eq!(custom(&v), auto);
        // CURRENT_MODE went out on the change, naming MISSION as the standard mode.
        let cm = w
            .out
            .iter()
            .find_map(|o| match &o.msg {
                MavMessage::CURRENT_MODE(c) => Some(c.clone()),
                _ => None,
            })
            .expect("CURRENT_MODE on change");
        assert_eq!(cm.custom_mode, auto);
        assert_eq!(
            cm.standard_mode,
            dialect::MavStandardMode::MAV_STANDARD_MODE_MISSION
        );
        // The head in Manual while Auto is asked for (every gate open): HEARTBEAT says Manual.
        w.head_stays_manual = true;
        w.run(&mut v, 40);
        assert_eq!(v.head_request().mode, RequestedMode::Auto);
        assert_eq!(custom(&v), manual);
        // AVAILABLE_MODES lists both in this numbering, 1..number_modes.
        let out = send(
            &mut v,
            A,
            command_long(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [435.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ),
            w.t_us,
        );
        let modes: Vec<_> = out
            .iter()
            .filter_map(|o| match &o.msg {
                MavMessage::AVAILABLE_MODES(m) => {
                    Some((m.mode_index, m.number_modes, m.custom_mode))
                }
                _ => None,
            })
            .collect();
        assert_eq!(modes, vec![(1, 2, manual), (2, 2, auto)]);
    }
}

#[test]
fn the_head_leaving_auto_by_itself_falls_to_manual_and_auto_does_not_come_back() {
    let (mut v, mut w) = in_auto();
    let elevator = || servo(2.0, 1700.0);
    // A downlink gap the head rides out (its hardware in Manual for 4 frames): Auto stays.
    w.head_stays_manual = true;
    for _ in 0..4 {
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, elevator());
        w.run(&mut v, 20);
    }
    w.head_stays_manual = false;
    w.run(&mut v, 20);
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    w.texts();
    // Longer (every other gate open, the controller streaming): Manual, said so.
    w.head_stays_manual = true;
    for _ in 0..8 {
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, elevator());
        w.run(&mut v, 20);
    }
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    let texts = w.texts();
    assert!(
        texts.iter().any(|t| t == "MANUAL: head not in AUTO"),
        "{texts:?}"
    );
    // The head able to go Auto again: the gateway keeps asking for Manual (outputs 1-4 are
    // refused) until a client asks for Auto.
    w.head_stays_manual = false;
    for _ in 0..10 {
        assert_eq!(
            w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, elevator()),
            MavResult::MAV_RESULT_DENIED
        );
        w.run(&mut v, 20);
    }
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn garbage_mode_and_actuator_input_never_panics() {
    let (mut v, mut w) = in_auto();
    for p in [f32::NAN, f32::INFINITY, -1.0, 1e30, 255.5, 65536.0, 4e9] {
        // In Auto for every value, so that it reaches the actuators' clamping (a garbage mode
        // below may have been read as Manual).
        if v.head_request().mode != RequestedMode::Auto {
            assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED, "{p}");
        }
        for output in [1.0, 2.0, 4.0] {
            let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(output, p));
        }
        let mut act = [p; 7];
        act[6] = 0.0;
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_ACTUATOR, act);
        w.run(&mut v, 40);
        for us in v.head_request().actuator_us.into_iter().flatten() {
            assert!((1000..=2000).contains(&us), "{p}: {us}");
        }
        for cmd in [
            MavCmd::MAV_CMD_DO_SET_MODE,
            MavCmd::MAV_CMD_DO_SET_STANDARD_MODE,
            MavCmd::MAV_CMD_DO_SET_SERVO,
            MavCmd::MAV_CMD_DO_SET_ACTUATOR,
        ] {
            let _ = w.command(&mut v, cmd, [p; 7]);
            let _ = w.command(&mut v, cmd, [1.0, p, p, 0.0, 0.0, 0.0, 0.0]);
        }
        let msg = MavMessage::SET_MODE(dialect::SET_MODE_DATA {
            custom_mode: p as u32,
            target_system: 1,
            base_mode: dialect::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        });
        let _ = send(&mut v, A, msg, w.t_us);
    }
    w.run(&mut v, 100);
    let head = v.head_request();
    for us in head.actuator_us.into_iter().flatten() {
        assert!((800..=2200).contains(&us), "{us}");
    }
}

#[test]
fn a_link_lost_update_is_not_a_frame() {
    let (mut v, mut w) = in_auto();
    // The link task re-sends the last state with `connected = false` when the link is lost:
    // that must not keep gate (a) open.
    w.frames = false;
    let mut s = w.state(&v);
    s.link.connected = false;
    let t0 = w.t_us;
    while w.t_us < t0 + 300_000 {
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1700.0));
        // Even with a heartbeat counter that moves, only the `connected` flag can tell.
        s.head_heartbeat = s.head_heartbeat.wrapping_add(1);
        v.update_state_at(&s, w.t_us);
        w.run(&mut v, 20);
    }
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    assert_eq!(
        v.reported_mode(),
        gateway::vehicle::modes::FlightMode::Manual
    );
    assert!(w.texts().iter().any(|t| t.contains("head heartbeat lost")));
}

fn auto_request() -> MavMessage {
    command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

#[test]
fn an_unsigned_request_does_not_take_auto_from_a_signed_controller() {
    let (mut v, mut w) = in_signed_auto();
    // The same ids, unsigned (a second ground station with the default ids, or a forger whose
    // frames pass gate (c) on the real station's heartbeats): refused, nothing changes.
    let out = send(&mut v, A, auto_request(), w.t_us);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
    assert_eq!(
        texts_with_dest(&out),
        [(
            Dest::Only(A),
            "AUTO denied: held by 255/190 (signed)".to_owned()
        )]
    );
    let out = send(
        &mut v,
        A,
        command_long(MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1300.0)),
        w.t_us,
    );
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
    // Another station, unsigned with a heartbeat of its own: refused too.
    let mut out = Vec::new();
    v.handle_message(B, &OTHER_GCS, &gcs_heartbeat(), w.t_us, &mut out);
    v.handle_message(B, &OTHER_GCS, &auto_request(), w.t_us, &mut out);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
    assert_eq!(v.controller(), Some((255, 190)));
    w.run(&mut v, 200);
    assert_eq!(v.head_request().actuator_us[1], Some(1700));
    // A signed station may take it over, and everyone is told.
    let signed_b = Origin {
        endpoint: B,
        signed: true,
    };
    let mut out = Vec::new();
    v.handle_message(signed_b, &OTHER_GCS, &gcs_heartbeat(), w.t_us, &mut out);
    v.handle_message(signed_b, &OTHER_GCS, &auto_request(), w.t_us, &mut out);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    // (Longer than one STATUSTEXT: two chunks, to every client.)
    let told = texts_with_dest(&out);
    assert!(told.iter().all(|(d, _)| *d == Dest::All), "{told:?}");
    let joined: String = told.iter().map(|(_, t)| t.as_str()).collect();
    assert_eq!(
        joined,
        "AUTO: control passed from 255/190 (signed) to 250/190 (signed)"
    );
}

#[test]
fn only_flight_output_commands_keep_the_actuator_timeout_quiet() {
    let (mut v, mut w) = in_auto();
    // The controller stops commanding the surfaces; another client (and the controller
    // itself) keep streaming output 6. Auto must still time out, at the actuator timeout.
    let t0 = w.t_us;
    while v.head_request().mode == RequestedMode::Auto && w.t_us < t0 + 2_000_000 {
        let out = send(
            &mut v,
            B,
            command_long(MavCmd::MAV_CMD_DO_SET_SERVO, servo(6.0, 1800.0)),
            w.t_us,
        );
        assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(7.0, 1200.0));
        w.run(&mut v, 20);
    }
    let after = w.t_us - t0;
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    assert!(after <= 560_000, "after {after} µs");
    assert!(
        w.texts()
            .iter()
            .any(|t| t.contains("actuator commands timed out"))
    );
    // Outputs 5-8 are still driven.
    assert_eq!(v.head_request().actuator_us[5], Some(1800));
}

#[test]
fn a_limit_changed_in_flight_moves_the_output_at_the_slew_rate() {
    let (mut v, mut w) = in_auto();
    w.run(&mut v, 100);
    assert_eq!(v.head_request().actuator_us[1], Some(1700));
    // Any client lowers ACT2_MAX under the output: it follows at ACT_SLEW (4000 µs/s,
    // 80 µs a frame), it does not jump 500 µs.
    let out = send(&mut v, B, param_set("ACT2_MAX", 1200.0), w.t_us);
    assert!(
        out.iter()
            .any(|o| matches!(o.msg, MavMessage::PARAM_VALUE(_)))
    );
    let mut last = 1700;
    for _ in 0..10 {
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1700.0));
        w.run(&mut v, 20);
        let now = v.head_request().actuator_us[1].unwrap();
        assert!(last - now <= 81, "{last} -> {now}");
        last = now;
    }
    assert_eq!(last, 1200);
}

#[test]
fn setting_one_selector_parameter_keeps_the_other_bound() {
    let selector = gateway::selector::SelectorConfig {
        controller_timeout_ms: 1000,
        ..Default::default()
    };
    let mut v = Vehicle::with_selector(VehicleConfig::default(), selector).unwrap();
    let _ = send(&mut v, A, param_set("SEL_HB_CYCLES", 7.0), 0);
    assert_eq!(v_selector(&v).head_heartbeat_cycles, 7);
    assert_eq!(v_selector(&v).controller_timeout_ms, 1000);
    let _ = send(&mut v, A, param_set("SEL_GCS_TMO_S", 2.0), 0);
    assert_eq!(v_selector(&v).controller_timeout_ms, 2000);
    assert_eq!(v_selector(&v).head_heartbeat_cycles, 7);
}

#[test]
fn the_selector_parameters_read_the_bounds_in_force_and_persist() {
    let dir = temp_dir("sel-params");
    let config = VehicleConfig {
        params_path: Some(dir.join("vehicle.params")),
        ..VehicleConfig::default()
    };
    let selector = |ms| gateway::selector::SelectorConfig {
        controller_timeout_ms: ms,
        ..Default::default()
    };
    // A ground station reads the configured 5 s, not a fixed 3 s.
    let mut v = Vehicle::with_selector(config.clone(), selector(5000)).unwrap();
    assert_eq!(v.params().value("SEL_GCS_TMO_S"), Some(5.0));
    assert_eq!(v.params().value("SEL_HB_CYCLES"), Some(5.0));
    // Set to 3 s (what used to be the fixed default) and restarted: still 3 s.
    let _ = send(&mut v, A, param_set("SEL_GCS_TMO_S", 3.0), 0);
    drop(v);
    let v = Vehicle::with_selector(config.clone(), selector(5000)).unwrap();
    assert_eq!(v_selector(&v).controller_timeout_ms, 3000);
    assert_eq!(v.params().value("SEL_GCS_TMO_S"), Some(3.0));
    // Only what was set is stored: a parameter nobody set follows the configuration.
    let text = std::fs::read_to_string(dir.join("vehicle.params")).unwrap();
    assert!(text.contains("SEL_GCS_TMO_S 3"), "{text}");
    assert!(!text.contains("SEL_HB_CYCLES"), "{text}");
    let cycles = gateway::selector::SelectorConfig {
        head_heartbeat_cycles: 9,
        ..selector(5000)
    };
    let v = Vehicle::with_selector(config, cycles).unwrap();
    assert_eq!(v_selector(&v).head_heartbeat_cycles, 9);
    assert_eq!(v.params().value("SEL_HB_CYCLES"), Some(9.0));
    std::fs::remove_dir_all(&dir).ok();
}

fn v_selector(v: &Vehicle) -> gateway::selector::SelectorConfig {
    v.selector_config().clone()
}

#[test]
fn rc_override_leaves_a_channel_at_uint16_max_as_it_is() {
    let (mut v, mut w) = in_auto();
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(6.0, 1800.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    w.run(&mut v, 100);
    assert_eq!(v.head_request().actuator_us[5], Some(1800));
    // Only channel 7 given; the others UINT16_MAX ("ignore this field"): output 6 and the
    // controller's output 2 stay commanded.
    let mut chans = [u16::MAX; 8];
    chans[6] = 1600;
    let msg = MavMessage::RC_CHANNELS_OVERRIDE(dialect::RC_CHANNELS_OVERRIDE_DATA {
        target_system: 1,
        target_component: 1,
        chan1_raw: chans[0],
        chan2_raw: chans[1],
        chan3_raw: chans[2],
        chan4_raw: chans[3],
        chan5_raw: chans[4],
        chan6_raw: chans[5],
        chan7_raw: chans[6],
        chan8_raw: chans[7],
        ..Default::default()
    });
    let _ = send(&mut v, A, msg, w.t_us);
    w.run(&mut v, 100);
    let a = v.head_request().actuator_us;
    assert_eq!(
        (a[1], a[5], a[6]),
        (Some(1700), Some(1800), Some(1600)),
        "{a:?}"
    );
}

#[test]
fn command_int_set_actuator_leaves_x_and_y_at_int32_max_alone() {
    let (mut v, mut w) = in_auto();
    // Outputs 7-12 (param 7 = 1): output 7 to +0.5, the rest unset; COMMAND_INT's x and y
    // (outputs 11 and 12, which do not exist) at INT32_MAX, the message's "unset".
    let msg = MavMessage::COMMAND_INT(dialect::COMMAND_INT_DATA {
        command: MavCmd::MAV_CMD_DO_SET_ACTUATOR,
        param1: 0.5,
        param2: f32::NAN,
        param3: f32::NAN,
        param4: f32::NAN,
        x: i32::MAX,
        y: i32::MAX,
        z: 1.0,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let out = send(&mut v, A, msg, w.t_us);
    assert_eq!(
        acks(&out)[0].result,
        MavResult::MAV_RESULT_ACCEPTED,
        "{out:?}"
    );
    w.run(&mut v, 300);
    let a = v.head_request().actuator_us;
    assert!(a[6].is_some_and(|us| us > 1500), "{a:?}");
    assert_eq!((a[4], a[5], a[7]), (None, None, None), "{a:?}");
}

/// A vehicle with `actuator_failsafe = "trim"`, its world run for 1.5 s (gates open).
fn with_trim_failsafe() -> (Vehicle, World) {
    use gateway::selector::{ActuatorFailsafe, SelectorConfig};
    let selector = SelectorConfig {
        actuator_failsafe: ActuatorFailsafe::Trim,
        ..Default::default()
    };
    let mut v = Vehicle::with_selector(VehicleConfig::default(), selector).unwrap();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    w.run(&mut v, 1500);
    (v, w)
}

#[test]
fn the_trim_failsafe_puts_every_commanded_output_at_its_trim_and_keeps_auto() {
    let (mut v, mut w) = with_trim_failsafe();
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    for (output, us) in [(2.0, 1700.0), (6.0, 1800.0)] {
        assert_eq!(
            w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(output, us)),
            MavResult::MAV_RESULT_ACCEPTED
        );
    }
    w.run(&mut v, 300);
    let a = v.head_request().actuator_us;
    assert_eq!((a[1], a[5]), (Some(1700), Some(1800)));
    w.texts();
    // Silence: after the 500 ms timeout every commanded output slews to its trim (1500), the
    // others stay uncommanded, and Auto stays.
    w.run(&mut v, 800);
    let texts = w.texts();
    assert!(
        texts
            .iter()
            .any(|t| t == "Actuator commands timed out: trim, throttle min"),
        "{texts:?}"
    );
    let a = v.head_request().actuator_us;
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    assert_eq!((a[1], a[5]), (Some(1500), Some(1500)), "{a:?}");
    assert_eq!(
        (a[0], a[3], a[4], a[6], a[7]),
        (None, None, None, None, None)
    );
    // The throttle (output 3) of a disarmed vehicle is held at its minimum throughout.
    assert_eq!(a[2], Some(1000));
    // Commands back: said so, and the output follows them again.
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1600.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    w.run(&mut v, 200);
    assert!(w.texts().iter().any(|t| t == "Actuator commands back"));
    assert_eq!(v.head_request().actuator_us[1], Some(1600));
}

#[test]
fn the_trim_failsafe_drops_an_armed_throttle_to_its_minimum() {
    let (mut v, mut w) = with_trim_failsafe();
    // The throttle on output 4 (THR_CHAN), output 3 a surface like the elevator.
    let _ = send(&mut v, A, param_set("THR_CHAN", 4.0), w.t_us);
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    arm(&mut w, &mut v, true);
    for (output, us) in [(2.0, 1700.0), (3.0, 1700.0), (4.0, 1800.0)] {
        assert_eq!(
            w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(output, us)),
            MavResult::MAV_RESULT_ACCEPTED
        );
    }
    w.run(&mut v, 400);
    let a = v.head_request().actuator_us;
    assert_eq!(a[1..4], [Some(1700), Some(1700), Some(1800)], "{a:?}");
    // Silence: 20 ms after the 500 ms timeout the surfaces are on their way to their trim
    // (at ACT_SLEW), but the throttle is at its minimum already (ACT4_TRIM's 1500 would be
    // half throttle); the vehicle stays armed and in Auto.
    w.run(&mut v, 120);
    let a = v.head_request().actuator_us;
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    assert!(v.armed());
    assert!(
        a[1..3]
            .iter()
            .all(|u| u.is_some_and(|u| (1501..1700).contains(&u))),
        "{a:?}"
    );
    assert_eq!(a[3], Some(1000), "{a:?}");
    w.run(&mut v, 200);
    let a = v.head_request().actuator_us;
    assert_eq!(a[1..4], [Some(1500), Some(1500), Some(1000)], "{a:?}");
    // A new throttle command starts it again, from the minimum at ACT_SLEW.
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(4.0, 1600.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    w.run(&mut v, 40);
    let t = v.head_request().actuator_us[3].unwrap();
    assert!((1000..1600).contains(&t), "{t}");
    w.run(&mut v, 400);
    assert_eq!(v.head_request().actuator_us[3], Some(1600));
}

#[test]
fn the_throttle_starts_from_what_the_head_drives_never_from_its_trim() {
    let (mut v, mut w) = in_auto();
    arm(&mut w, &mut v, true);
    // Armed in Auto with nothing commanded: the minimum, not the pilot's stick (the head's
    // source for an uncommanded output in Auto).
    for _ in 0..4 {
        assert_eq!(
            w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1500.0)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        w.run(&mut v, 100);
        assert_eq!(v.head_request().actuator_us[2], Some(1000));
    }
    // Manual gives outputs 1-4 back to the pilot (throttle stick at 1200 us); back in Auto
    // the first throttle command starts from there (bumpless): no jump to ACT3_TRIM's
    // 1500 us, no cut to the minimum.
    assert_eq!(w.set_manual(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    w.run(&mut v, 100);
    assert_eq!(v.head_request().actuator_us[2], None);
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    w.run(&mut v, 20);
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(3.0, 1400.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let mut seen = vec![v.head_request().actuator_us[2].unwrap()];
    for _ in 0..5 {
        w.run(&mut v, 20);
        seen.push(v.head_request().actuator_us[2].unwrap());
    }
    assert_eq!(seen[0], 1200, "{seen:?}");
    assert!(seen.windows(2).all(|p| p[0] <= p[1]), "{seen:?}");
    assert_eq!(*seen.last().unwrap(), 1400, "{seen:?}");
}

#[test]
fn arming_in_manual_leaves_the_throttle_to_the_pilot_and_drops_a_staged_command() {
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    w.run(&mut v, 1500);
    // Staged in Auto while disarmed (held), then Manual, armed there (on the pilot's
    // throttle, through the head's hardware).
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(3.0, 1900.0));
    w.run(&mut v, 40);
    assert_eq!(v.head_request().actuator_us[2], Some(1000));
    let manual = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, manual),
        MavResult::MAV_RESULT_ACCEPTED
    );
    arm(&mut w, &mut v, true);
    w.run(&mut v, 100);
    // Auto engaged in flight: until the controller's first command the pilot's stick
    // stays (uncommanded), neither the staged 1900 nor a cut to the minimum.
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    for _ in 0..5 {
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1500.0));
        w.run(&mut v, 20);
        assert_eq!(v.head_request().actuator_us[2], None);
    }
    let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(3.0, 1300.0));
    w.run(&mut v, 20);
    let us = v.head_request().actuator_us[2].unwrap();
    assert!((1200..=1300).contains(&us), "{us}");
}

/// Arms, or disarms with the force code (the world flies: a plain disarm is refused).
fn arm(w: &mut World, v: &mut Vehicle, arm: bool) {
    let force = if arm { 0.0 } else { FORCE_DISARM };
    let p = [f32::from(u8::from(arm)), force, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        w.command(v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(v.armed(), arm);
}

#[test]
fn a_disarmed_vehicle_holds_its_throttle_at_the_minimum() {
    let (mut v, mut w) = in_auto();
    // Disarmed in Auto: the throttle (output 3) goes to the head at ACT3_MIN even before any
    // command, so the pilot's stick does not reach it either.
    assert_eq!(v.head_request().actuator_us[2], Some(1000));
    // Full throttle commanded: accepted (the surfaces move), the throttle stays, said so once.
    let full = [3.0, 1900.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..5 {
        assert_eq!(
            w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, full),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1600.0)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        w.run(&mut v, 100);
    }
    let a = v.head_request().actuator_us;
    assert_eq!((a[1], a[2]), (Some(1600), Some(1000)), "{a:?}");
    let texts = w.texts();
    let held = "Output 3: throttle held at minimum: disarmed";
    assert_eq!(texts.iter().filter(|t| *t == held).count(), 1, "{texts:?}");
    // Every other message that commands the throttle is held the same way.
    let mut override_ = dialect::RC_CHANNELS_OVERRIDE_DATA {
        target_system: 1,
        target_component: 1,
        ..Default::default()
    };
    (override_.chan1_raw, override_.chan2_raw) = (u16::MAX, 1600);
    (override_.chan3_raw, override_.chan4_raw) = (1900, u16::MAX);
    let mut target = [f32::NAN; 8];
    target[3] = 1.0;
    for msg in [
        MavMessage::RC_CHANNELS_OVERRIDE(override_),
        MavMessage::MANUAL_CONTROL(dialect::MANUAL_CONTROL_DATA {
            z: 1000,
            target: 1,
            ..Default::default()
        }),
        MavMessage::SET_ACTUATOR_CONTROL_TARGET(dialect::SET_ACTUATOR_CONTROL_TARGET_DATA {
            controls: target,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    ] {
        for _ in 0..5 {
            v.handle_message(w.origin(), &GCS, &msg, w.t_us, &mut w.out);
            w.run(&mut v, 40);
        }
        assert_eq!(v.head_request().actuator_us[2], Some(1000), "{msg:?}");
    }
    let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1600.0));
    let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, full);
    // Armed: the command staged while disarmed does not start the motor; it waits at its
    // minimum (the elevator's command goes on) ...
    w.texts();
    arm(&mut w, &mut v, true);
    assert_eq!(v.head_request().actuator_us[2], Some(1000));
    for _ in 0..4 {
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1600.0));
        w.run(&mut v, 100);
    }
    let a = v.head_request().actuator_us;
    assert_eq!((a[1], a[2]), (Some(1600), Some(1000)), "{a:?}");
    // ... until the next throttle command: up from the minimum at ACT_SLEW (4000 µs/s), not a
    // jump to 1900.
    let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, full);
    w.run(&mut v, 100);
    let up = v.head_request().actuator_us[2].unwrap();
    assert!((1300..=1500).contains(&up), "{up}");
    w.run(&mut v, 300);
    assert_eq!(v.head_request().actuator_us[2], Some(1900));
    // Armed, a throttle command is not "held".
    assert_eq!(
        w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, full),
        MavResult::MAV_RESULT_ACCEPTED
    );
    for _ in 0..11 {
        w.run(&mut v, 100);
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, full);
    }
    assert!(!w.texts().iter().any(|t| t == held));
    // A plain disarm in flight is refused: the throttle stays where it was commanded.
    assert_eq!(
        w.command(
            &mut v,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_FAILED
    );
    for _ in 0..3 {
        w.run(&mut v, 100);
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, full);
    }
    assert!(v.armed());
    assert_eq!(v.head_request().actuator_us[2], Some(1900));
    // Disarmed (forced): the throttle drops to its minimum at once, the elevator stays.
    arm(&mut w, &mut v, false);
    let a = v.head_request().actuator_us;
    assert_eq!((a[1], a[2]), (Some(1600), Some(1000)), "{a:?}");
    assert!(w.texts().iter().any(|t| t == "Disarmed in flight (forced)"));
    // In Auto THR_CHAN does not move (output 3, the motor, would be released from its
    // minimum to the head's own source, and output 4 held at its minimum): refused, the
    // motor stays at its minimum.
    let _ = send(&mut v, A, param_set("THR_CHAN", 4.0), w.t_us);
    assert_eq!(v.params().value("THR_CHAN"), Some(3.0));
    w.run(&mut v, 100);
    assert_eq!(v.head_request().actuator_us[2], Some(1000));
    // Set in Manual, it moves the hold for the next Auto: output 3 is free, output 4 held.
    // (The throttle must be on an output the safety pilot's switch hands back, 1-4: 5 is
    // out of THR_CHAN's range.)
    let auto_with_throttle_on = |w: &mut World, v: &mut Vehicle, chan: f32| {
        assert_eq!(w.set_manual(v), MavResult::MAV_RESULT_ACCEPTED);
        w.run(v, 20);
        let out = send(v, A, param_set("THR_CHAN", 5.0), w.t_us);
        assert!(out.iter().any(|o| matches!(
            &o.msg,
            MavMessage::PARAM_ERROR(e)
                if e.error == dialect::MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        )));
        let _ = send(v, A, param_set("THR_CHAN", chan), w.t_us);
        assert_eq!(v.params().value("THR_CHAN"), Some(chan));
        assert_eq!(w.set_auto(v), MavResult::MAV_RESULT_ACCEPTED);
    };
    auto_with_throttle_on(&mut w, &mut v, 4.0);
    for (output, us) in [(3.0, 1900.0), (4.0, 1800.0)] {
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(output, us));
    }
    w.run(&mut v, 100);
    let a = v.head_request().actuator_us;
    assert!(a[2].is_some_and(|us| us > 1300), "{a:?}");
    assert_eq!(a[3], Some(1000), "{a:?}");
    // Back to 3 (through Manual, which releases outputs 1-4): output 3 held again, output 4
    // uncommanded.
    auto_with_throttle_on(&mut w, &mut v, 3.0);
    w.run(&mut v, 200);
    let a = v.head_request().actuator_us;
    assert_eq!((a[2], a[3]), (Some(1000), None), "{a:?}");
}

/// Stores `n` waypoints from the GCS (the items sent as the vehicle asks for them, in order).
fn store_mission(v: &mut Vehicle, w: &mut World, n: u16) {
    let kind = dialect::MavMissionType::MAV_MISSION_TYPE_MISSION;
    let count = mission_count(kind, n);
    let mut out = send(v, w.origin(), count, w.t_us);
    for seq in 0..n {
        let item = dialect::MISSION_ITEM_INT_DATA {
            x: 387_369_000 + i32::from(seq) * 1000,
            y: -91_427_000,
            z: 100.0,
            seq,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            frame: dialect::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            autocontinue: 1,
            mission_type: kind,
            ..Default::default()
        };
        out = send(v, w.origin(), MavMessage::MISSION_ITEM_INT(item), w.t_us);
    }
    let accepted = out.iter().any(|o| {
        matches!(&o.msg, MavMessage::MISSION_ACK(a)
            if a.mavtype == dialect::MavMissionResult::MAV_MISSION_ACCEPTED)
    });
    assert!(accepted, "{out:?}");
}

fn current_item(v: &Vehicle) -> u16 {
    match v.stream_message(gateway::vehicle::StreamId::MissionCurrent, 0) {
        Some(MavMessage::MISSION_CURRENT(c)) => c.seq,
        other => panic!("{other:?}"),
    }
}

#[test]
fn mission_start_is_an_auto_request_through_the_same_gates() {
    let start = |w: &mut World, v: &mut Vehicle, first: f32| {
        w.command(
            v,
            MavCmd::MAV_CMD_MISSION_START,
            [first, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    };
    // A gate closed (the pilot's switch in MANUAL): refused, and the head stays in Manual.
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    w.switch_auto = false;
    w.run(&mut v, 1500);
    store_mission(&mut v, &mut w, 3);
    w.texts();
    assert_eq!(start(&mut w, &mut v, 0.0), MavResult::MAV_RESULT_DENIED);
    // Refused with a stored first item: the current item stays where it was.
    assert_eq!(start(&mut w, &mut v, 2.0), MavResult::MAV_RESULT_DENIED);
    assert_eq!(current_item(&v), 0);
    assert!(
        w.texts()
            .iter()
            .any(|t| t.starts_with("AUTO denied") && t.contains("RC switch in MANUAL"))
    );
    assert_eq!(v.head_request().mode, RequestedMode::Manual);

    // Gates open: a first item that is not stored is refused before any mode change...
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    w.run(&mut v, 1500);
    store_mission(&mut v, &mut w, 3);
    w.texts();
    for bad in [3.0, -1.0, 0.5, f32::NAN] {
        assert_eq!(
            start(&mut w, &mut v, bad),
            MavResult::MAV_RESULT_DENIED,
            "{bad}"
        );
        w.run(&mut v, 100);
        assert_eq!(v.head_request().mode, RequestedMode::Manual, "{bad}");
    }
    assert!(
        w.texts()
            .iter()
            .any(|t| t == "Mission start refused: no item 3")
    );
    // ... and pymavlink's `set_mode_auto()` (param1 0) engages Auto for its sender.
    assert_eq!(start(&mut w, &mut v, 0.0), MavResult::MAV_RESULT_ACCEPTED);
    assert!(w.texts().iter().any(|t| t == "AUTO: controlled by 255/190"));
    w.run(&mut v, 100);
    assert_eq!(v.head_request().mode, RequestedMode::Auto);
    assert_eq!(v.reported_mode(), gateway::vehicle::modes::FlightMode::Auto);
    assert_eq!(current_item(&v), 0);
    // In Auto, a stored first item becomes the current one (MISSION_CURRENT to the asker).
    let before = w.out.len();
    assert_eq!(start(&mut w, &mut v, 2.0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(current_item(&v), 2);
    assert!(w.out[before..].iter().any(|o| matches!(&o.msg,
        MavMessage::MISSION_CURRENT(c) if c.seq == 2)));
    // The pilot's switch takes it back as from any Auto.
    w.switch_auto = false;
    w.run(&mut v, 100);
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
}

#[test]
fn the_selectors_bounds_do_not_move_in_auto() {
    let (mut v, mut w) = in_auto();
    for (name, value, why) in [
        (
            "SEL_GCS_TMO_S",
            60.0,
            "SEL_GCS_TMO_S not changed in Auto: set in Manual",
        ),
        (
            "SEL_HB_CYCLES",
            250.0,
            "SEL_HB_CYCLES not changed in Auto: set in Manual",
        ),
    ] {
        let before = v.params().value(name);
        let out = send(&mut v, w.origin(), param_set(name, value), w.t_us);
        assert_eq!(v.params().value(name), before, "{name}");
        let texts: Vec<_> = out
            .iter()
            .filter_map(|o| match &o.msg {
                MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap().to_owned()),
                _ => None,
            })
            .collect();
        assert_eq!(texts, [why]);
        assert!(out.iter().any(|o| matches!(
            &o.msg,
            MavMessage::PARAM_ERROR(e)
                if e.error == dialect::MavParamError::MAV_PARAM_ERROR_PERMISSION_DENIED
        )));
        // The value it has is no change.
        let out = send(&mut v, w.origin(), param_set(name, before.unwrap()), w.t_us);
        assert!(
            out.iter()
                .all(|o| !matches!(o.msg, MavMessage::STATUSTEXT(_)))
        );
    }
    // The client's script dies: the 3 s bound still holds (the refused 60 s would have kept
    // it in control for a minute).
    w.gcs = false;
    let t0 = w.t_us;
    while v.head_request().mode == RequestedMode::Auto && w.t_us < t0 + 10_000_000 {
        let _ = w.command(&mut v, MavCmd::MAV_CMD_DO_SET_SERVO, servo(2.0, 1700.0));
        w.run(&mut v, 100);
    }
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    assert!(w.t_us - t0 <= 4_100_000, "{} us", w.t_us - t0);
    // In Manual they change, for the next Auto.
    w.gcs = true;
    let _ = send(&mut v, w.origin(), param_set("SEL_GCS_TMO_S", 10.0), w.t_us);
    assert_eq!(v.params().value("SEL_GCS_TMO_S"), Some(10.0));
    let _ = send(&mut v, w.origin(), param_set("SEL_HB_CYCLES", 10.0), w.t_us);
    assert_eq!(v.params().value("SEL_HB_CYCLES"), Some(10.0));
}

#[test]
fn the_throttles_output_and_limits_and_the_slew_limit_do_not_move_in_auto() {
    use gateway::vehicle::not_changed_in_auto as why;
    let (mut v, mut w) = in_auto();
    // Disarmed in Auto: the motor (output 3) sits at ACT3_MIN.
    assert_eq!(v.head_request().actuator_us[2], Some(1000));
    let texts = |out: &[Outgoing]| -> Vec<String> {
        out.iter()
            .filter_map(|o| match &o.msg {
                MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap().to_owned()),
                _ => None,
            })
            .collect()
    };
    // Another client raises the minimum, puts the maximum under it (the lower of the two is
    // the minimum in force), or moves the throttle to output 1: refused, and the motor and
    // output 1 stay where they are.
    for (name, value, why) in [
        ("ACT3_MIN", 1900.0, why("ACT3_MIN")),
        ("ACT3_MAX", 850.0, why("ACT3_MAX")),
        ("THR_CHAN", 1.0, why("THR_CHAN")),
    ] {
        let before = v.params().value(name);
        let out = send(&mut v, B, param_set(name, value), w.t_us);
        assert_eq!(v.params().value(name), before, "{name}");
        assert_eq!(texts(&out), [why]);
        assert!(out.iter().any(|o| matches!(
            &o.msg,
            MavMessage::PARAM_ERROR(e)
                if e.error == dialect::MavParamError::MAV_PARAM_ERROR_PERMISSION_DENIED
        )));
        w.run(&mut v, 50);
        let a = v.head_request().actuator_us;
        assert_eq!((a[0], a[2]), (None, Some(1000)), "{name}: {a:?}");
    }
    // Armed, the same.
    arm(&mut w, &mut v, true);
    let out = send(&mut v, B, param_set("ACT3_MIN", 1900.0), w.t_us);
    assert_eq!(texts(&out), [why("ACT3_MIN")]);
    assert_eq!(v.params().value("ACT3_MIN"), Some(1000.0));
    let out = send(&mut v, B, param_set("ACT3_MAX", 1800.0), w.t_us);
    assert_eq!(texts(&out), [why("ACT3_MAX")]);
    // Nor is the slew limit lifted: a limit changed in flight still slews.
    let out = send(&mut v, B, param_set("ACT_SLEW", 0.0), w.t_us);
    assert_eq!(texts(&out), [why("ACT_SLEW")]);
    assert_eq!(v.params().value("ACT_SLEW"), Some(4000.0));
    // The other outputs' limits still change in flight (at the slew rate, see above).
    let _ = send(&mut v, B, param_set("ACT1_MIN", 1100.0), w.t_us);
    assert_eq!(v.params().value("ACT1_MIN"), Some(1100.0));
    // In Manual (the pilot's switch) the minimum changes, for the next Auto.
    arm(&mut w, &mut v, false);
    w.switch_auto = false;
    w.run(&mut v, 100);
    assert_eq!(v.head_request().mode, RequestedMode::Manual);
    for (name, value) in [
        ("ACT3_MIN", 1050.0),
        ("ACT3_MAX", 1950.0),
        ("ACT_SLEW", 8000.0),
    ] {
        let out = send(&mut v, B, param_set(name, value), w.t_us);
        assert!(texts(&out).is_empty(), "{:?}", texts(&out));
        assert_eq!(v.params().value(name), Some(value));
    }
}

#[test]
fn engaging_auto_disarmed_in_flight_warns_that_the_throttle_is_held() {
    use gateway::vehicle::AUTO_DISARMED_IN_FLIGHT;
    let mut v = vehicle();
    v.endpoint_added(A, 0);
    let mut w = World::new();
    w.run(&mut v, 1500);
    w.texts();
    // Flying (the world's state), disarmed: granted, with the warning to every client.
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    w.run(&mut v, 100);
    let warned: Vec<_> = w
        .out
        .iter()
        .filter(|o| {
            matches!(&o.msg, MavMessage::STATUSTEXT(t)
                if t.text.to_str().unwrap() == AUTO_DISARMED_IN_FLIGHT
                    && t.severity == dialect::MavSeverity::MAV_SEVERITY_WARNING)
        })
        .map(|o| o.dest)
        .collect();
    assert_eq!(warned, [Dest::All]);
    // Asking again while in Auto repeats nothing.
    w.out.clear();
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    w.run(&mut v, 100);
    assert!(!w.texts().iter().any(|t| t == AUTO_DISARMED_IN_FLIGHT));
    // Armed (allowed in flight), Auto again: no warning.
    assert_eq!(w.set_manual(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        w.command(
            &mut v,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    w.run(&mut v, 100);
    w.texts();
    assert_eq!(w.set_auto(&mut v), MavResult::MAV_RESULT_ACCEPTED);
    w.run(&mut v, 100);
    assert!(!w.texts().iter().any(|t| t == AUTO_DISARMED_IN_FLIGHT));
}
