//! Mode and actuator commands, and the selector that gates them: the vehicle's side of the
//! manual/auto selector ([`crate::selector`]).
//!
//! - Mode requests (SET_MODE, MAV_CMD_DO_SET_MODE, MAV_CMD_DO_SET_STANDARD_MODE, and
//!   MAV_CMD_MISSION_START as an Auto request) go to the selector: Manual is always obeyed; Auto only while every gate is open, else
//!   COMMAND_ACK DENIED and a STATUSTEXT naming the gate.
//! - The client whose Auto request was accepted is the **controlling client**: gate (c)
//!   follows its HEARTBEAT only. In Manual any ground station or companion (a HEARTBEAT from
//!   MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER or MAV_AUTOPILOT_INVALID) keeps gate (c) open.
//!   A client that took Auto with a signed request is the controller only in signed frames:
//!   an unsigned HEARTBEAT or actuator command with its ids (a forgery, or a second ground
//!   station with the same default ids) neither keeps gate (c) open nor moves outputs 1–4.
//! - Actuator commands ([`super::actuators`]) for outputs 1–4 are refused in Manual and never
//!   reach the head; accepted ones feed the actuator-command timeout.
//! - Disarmed, the throttle output (`THR_CHAN`) is held at its minimum
//!   ([`actuators::Actuators::set_throttle`]); its commands are accepted (the surfaces move)
//!   but do not start the motor at arming: armed, it waits at its minimum for the next one.
//! - When a gate closes in Auto: Manual at once, outputs 1–4 released, a STATUSTEXT naming the
//!   gate, and HEARTBEAT and SYS_STATUS sent right away.

use std::collections::BTreeMap;

use mavlink::MavHeader;
use mavlink::dialects::development::{self as dialect, MavMessage, MavResult, MavSeverity};

use super::actuators::{self, ActuatorError, Actuators, Limits, OutputCommand};
use super::modes::{self, FlightMode};
use super::timing::{self, CycleStats};
use super::{Dest, Outgoing, Vehicle, params, telemetry};
use crate::selector::{GateSet, HeadObservation, Selector, Transition};
use crate::state::VehicleState;

/// Refusal and clamp texts are sent at most this often, µs (a client streaming commands in
/// Manual must not flood the link with STATUSTEXT).
pub const TEXT_INTERVAL_US: u64 = 1_000_000;
/// The cycle statistics go out this often, µs.
pub const STATS_INTERVAL_US: u64 = 1_000_000;

/// The slew-rate parameter, µs/s (0 = no limit).
pub const ACT_SLEW: &str = "ACT_SLEW";

/// The vehicle's control state.
#[derive(Debug, Clone)]
pub(super) struct Control {
    pub(super) selector: Selector,
    pub(super) actuators: Actuators,
    pub(super) timing: CycleStats,
    heartbeats: BTreeMap<(u8, u8), Seen>,
    controller: Option<Sender>,
    /// An unsigned HEARTBEAT with the signed controller's ids was logged (once per grant).
    unsigned_heartbeat_logged: bool,
    last_refusal_text_us: Option<u64>,
    last_clamp_text_us: Option<u64>,
    reported_auto: Option<bool>,
    next_stats_us: u64,
    /// When the last head frame arrived, µs.
    last_frame_us: Option<u64>,
    /// No head frame for longer than gate (a)'s bound: the last report is stale.
    frames_stale: bool,
    /// Send HEARTBEAT and SYS_STATUS on the next poll: what they report changed (the head's
    /// mode, a timing switch), not merely a request arrived; a client repeating a mode request
    /// must not multiply the heartbeats on a radio link.
    pub(super) status_now: bool,
}

impl Control {
    pub(super) fn new(selector: Selector, p: &params::Params) -> Self {
        Control {
            selector,
            actuators: Actuators::new(limits_from(p), p.value(ACT_SLEW).unwrap_or(0.0)),
            timing: CycleStats::new(),
            heartbeats: BTreeMap::new(),
            controller: None,
            unsigned_heartbeat_logged: false,
            last_refusal_text_us: None,
            last_clamp_text_us: None,
            reported_auto: None,
            next_stats_us: 0,
            last_frame_us: None,
            frames_stale: true,
            status_now: false,
        }
    }

    fn any_heartbeat_us(&self) -> Option<u64> {
        self.heartbeats.values().map(|s| s.any_us).max()
    }

    /// The last HEARTBEAT that speaks for `who`: a signed one if `who` is signed.
    fn heartbeat_of(&self, who: Sender) -> Option<u64> {
        let seen = self.heartbeats.get(&who.ids)?;
        if who.signed {
            seen.signed_us
        } else {
            Some(seen.any_us)
        }
    }

    fn text_due(last: &mut Option<u64>, now_us: u64) -> bool {
        if last.is_some_and(|t| now_us.saturating_sub(t) < TEXT_INTERVAL_US) {
            return false;
        }
        *last = Some(now_us);
        true
    }
}

/// When a sender's HEARTBEATs were last seen, µs.
#[derive(Debug, Clone, Copy)]
struct Seen {
    any_us: u64,
    signed_us: Option<u64>,
}

/// A message's sender as the selector sees it: its (system, component) ids, and whether its
/// signature verified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Sender {
    ids: (u8, u8),
    signed: bool,
}

impl Sender {
    pub(super) fn of(header: &MavHeader, signed: bool) -> Self {
        Sender {
            ids: (header.system_id.min(255) as u8, header.component_id),
            signed,
        }
    }

    /// Whether a message from `self` may act as `owner`: the same ids, and signed if the
    /// owner's grant was.
    fn speaks_for(self, owner: Sender) -> bool {
        self.ids == owner.ids && (self.signed || !owner.signed)
    }
}

impl std::fmt::Display for Sender {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.ids.0, self.ids.1)?;
        if self.signed {
            f.write_str(" (signed)")?;
        }
        Ok(())
    }
}

/// Output limits from the `ACTn_MIN/MAX/TRIM` parameters.
pub(super) fn limits_from(p: &params::Params) -> [Limits; actuators::OUTPUTS] {
    std::array::from_fn(|i| {
        let n = i + 1;
        let d = Limits::default();
        Limits {
            min_us: p.value(&format!("ACT{n}_MIN")).unwrap_or(d.min_us),
            max_us: p.value(&format!("ACT{n}_MAX")).unwrap_or(d.max_us),
            trim_us: p.value(&format!("ACT{n}_TRIM")).unwrap_or(d.trim_us),
        }
    })
}

/// Whether a HEARTBEAT comes from something that may control the vehicle: a ground station
/// or a companion controller.
pub fn is_controller_heartbeat(h: &dialect::HEARTBEAT_DATA) -> bool {
    h.mavtype == dialect::MavType::MAV_TYPE_GCS
        || h.mavtype == dialect::MavType::MAV_TYPE_ONBOARD_CONTROLLER
        || h.autopilot == dialect::MavAutopilot::MAV_AUTOPILOT_INVALID
}

/// "MANUAL: gate, gate, …" with every closed gate, the first (most basic) first. Longer than
/// one STATUSTEXT when several gates are closed: it then goes out in chunks
/// ([`telemetry::statustext_chunks`](super::telemetry::statustext_chunks)).
fn gates_text(prefix: &str, closed: GateSet) -> String {
    let mut text = prefix.to_owned();
    for (i, g) in closed.iter().enumerate() {
        if i > 0 {
            text.push_str(", ");
        }
        text.push_str(g.describe());
    }
    text
}

impl Vehicle {
    /// The mode the gateway asks the head for.
    pub fn requested_mode(&self) -> FlightMode {
        if self.control.selector.request().is_auto() {
            FlightMode::Auto
        } else {
            FlightMode::Manual
        }
    }

    /// The mode the head reports it is in (what HEARTBEAT and CURRENT_MODE say). Without
    /// frames for longer than gate (a)'s bound the last report is stale and the mode reads
    /// Manual: that is where the head is by then (its DSP drops Auto without a fresh downlink,
    /// and the gateway asks for Manual).
    pub fn reported_mode(&self) -> FlightMode {
        if !self.control.frames_stale
            && self.head_link_up
            && self.state.is_some_and(|s| s.selector.auto_active)
        {
            FlightMode::Auto
        } else {
            FlightMode::Manual
        }
    }

    /// The controlling client (system, component), while Auto is granted to one.
    pub fn controller(&self) -> Option<(u8, u8)> {
        self.control.controller.map(|c| c.ids)
    }

    /// The selector's settings in use (`[selector]`, then the `SEL_*` parameters).
    pub fn selector_config(&self) -> &crate::selector::SelectorConfig {
        self.control.selector.config()
    }

    /// The selector's gates closed at `now_us`.
    pub fn closed_gates(&self, now_us: u64) -> GateSet {
        self.control.selector.closed_gates(now_us)
    }

    /// The cycle-period statistics of the head's frames as received.
    pub fn cycle_stats(&self) -> &CycleStats {
        &self.control.timing
    }

    pub(super) fn control_on_state(&mut self, state: &VehicleState, now_us: u64) {
        let c = &mut self.control;
        c.actuators.advance(now_us);
        if !state.link.connected {
            // Not a frame: the link task saying the link is lost (the last frame's data again).
            return;
        }
        c.actuators.set_reported(state.servo_out_us);
        c.selector.on_head_frame(
            &HeadObservation {
                heartbeat: state.head_heartbeat,
                rc_switch_manual: state.selector.rc_switch_manual,
                rc_present: state.selector.rc_present
                    && state.sensors_ok.has(links::frame::SensorBits::RC),
                rc_in_us: state.rc_in_us,
                attitude_healthy: state.attitude.healthy,
                auto_active: state.selector.auto_active,
            },
            now_us,
        );
        c.last_frame_us = Some(now_us);
        c.frames_stale = false;
        let ev = c.timing.on_frame(
            state.t_us,
            state.cycle,
            state.time_source,
            state.source_switched,
        );
        let name = |s: links::frame::TimeSource| match s {
            links::frame::TimeSource::TimePulse => "TIMEPULSE2",
            links::frame::TimeSource::Timer => "TIMER",
        };
        if let Some(m) = ev.step_measured {
            let step_us = m.step_us.unwrap_or(f64::NAN);
            tracing::info!(
                source = name(m.source),
                cycle = m.cycle,
                step_us,
                mean_us = c.timing.mean_us(),
                std_us = c.timing.std_us(),
                max_jitter_us = c.timing.max_jitter_us(),
                missed = c.timing.missed_cycles(),
                switches = c.timing.switches(),
                "head cycle timing step measured"
            );
            self.pending_text.push((
                MavSeverity::MAV_SEVERITY_INFO,
                format!("Timing step to {}: {step_us:+.0} us", name(m.source)),
            ));
        }
        if let Some(sw) = ev.switched {
            tracing::warn!(
                source = name(sw.source),
                cycle = sw.cycle,
                mean_us = c.timing.mean_us(),
                std_us = c.timing.std_us(),
                max_jitter_us = c.timing.max_jitter_us(),
                missed = c.timing.missed_cycles(),
                switches = c.timing.switches(),
                "head cycle timing switched"
            );
            // The head link's own event says so in words ("head timing: Timer"); clients see
            // the switch in SYS_STATUS at once.
            c.status_now = true;
        }
    }

    /// Evaluates the selector and sends what changed (called from `poll`).
    pub(super) fn control_poll(&mut self, now_us: u64, out: &mut Vec<Outgoing>) {
        if self.control.controller.is_none() {
            let t = self.control.any_heartbeat_us();
            self.control.selector.set_controller_heartbeat(t);
        }
        let bound_us = u64::from(self.control.selector.config().head_heartbeat_cycles)
            * crate::selector::CYCLE_US;
        self.control.frames_stale = self
            .control
            .last_frame_us
            .is_none_or(|t| now_us.saturating_sub(t) > bound_us);
        let d = self.control.selector.evaluate(now_us);
        match d.transition {
            Some(Transition::FellToManual { closed }) => {
                self.control.actuators.release_selected();
                self.control.controller = None;
                let t = self.control.any_heartbeat_us();
                self.control.selector.set_controller_heartbeat(t);
                let text = gates_text("MANUAL: ", closed);
                tracing::warn!(gates = %closed, "selector fell back to Manual");
                out.extend(self.statustext_to(
                    Dest::All,
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    &text,
                ));
                self.control.status_now = true;
            }
            Some(Transition::TrimFailsafe) => {
                self.control.actuators.all_to_trim();
                tracing::warn!("actuator commands timed out: outputs to trim, throttle to minimum");
                out.extend(self.statustext_to(
                    Dest::All,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    "Actuator commands timed out: trim, throttle min",
                ));
            }
            Some(Transition::CommandsBack) => {
                out.extend(self.statustext_to(
                    Dest::All,
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Actuator commands back",
                ));
            }
            None => {}
        }
        let auto = self.reported_mode() == FlightMode::Auto;
        if self.control.reported_auto != Some(auto) && self.state.is_some() {
            if self.control.reported_auto.is_some() {
                out.push(Outgoing {
                    dest: Dest::All,
                    msg: self.current_mode(),
                });
                self.control.status_now = true;
            }
            self.control.reported_auto = Some(auto);
        }
        if std::mem::take(&mut self.control.status_now) && !self.endpoints.is_empty() {
            out.push(Outgoing {
                dest: Dest::All,
                msg: self.heartbeat(),
            });
            if let Some(msg) = self.stream_message(super::StreamId::SysStatus, now_us) {
                out.push(Outgoing {
                    dest: Dest::All,
                    msg,
                });
            }
            if let Some(msg) = self.fence_status() {
                out.push(Outgoing {
                    dest: Dest::All,
                    msg,
                });
            }
        }
        if now_us >= self.control.next_stats_us && self.state.is_some() {
            self.control.next_stats_us = now_us + STATS_INTERVAL_US;
            if !self.endpoints.is_empty() {
                out.push(Outgoing {
                    dest: Dest::All,
                    msg: self.cycle_stats_message(now_us),
                });
            }
        }
    }

    /// When the control side next needs a poll, µs.
    pub(super) fn control_deadline_us(&self) -> ControlDeadlines {
        ControlDeadlines {
            selector_us: self.control.selector.next_deadline_us().unwrap_or(u64::MAX),
            stats_us: if self.state.is_some() {
                self.control.next_stats_us
            } else {
                u64::MAX
            },
        }
    }

    /// DEBUG_FLOAT_ARRAY `CYCLE` (layout: [`CycleStats::to_array`]).
    pub fn cycle_stats_message(&self, now_us: u64) -> MavMessage {
        let mut data = [0.0f32; 58];
        data[..timing::ARRAY_LEN].copy_from_slice(&self.control.timing.to_array());
        MavMessage::DEBUG_FLOAT_ARRAY(dialect::DEBUG_FLOAT_ARRAY_DATA {
            time_usec: now_us,
            array_id: timing::DEBUG_ARRAY_ID,
            name: timing::DEBUG_ARRAY_NAME.into(),
            data,
        })
    }

    /// CURRENT_MODE as of now: the mode the head is in, and the one requested.
    pub fn current_mode(&self) -> MavMessage {
        let n = self.config.mode_numbering;
        let mode = self.reported_mode();
        MavMessage::CURRENT_MODE(dialect::CURRENT_MODE_DATA {
            custom_mode: modes::custom_mode(mode, n),
            intended_custom_mode: modes::custom_mode(self.requested_mode(), n),
            standard_mode: standard_mode(mode),
        })
    }

    /// A HEARTBEAT from a client.
    pub(super) fn on_client_heartbeat(
        &mut self,
        who: Sender,
        h: &dialect::HEARTBEAT_DATA,
        now_us: u64,
    ) {
        if !is_controller_heartbeat(h) {
            return;
        }
        let seen = self.control.heartbeats.entry(who.ids).or_insert(Seen {
            any_us: now_us,
            signed_us: None,
        });
        seen.any_us = now_us;
        if who.signed {
            seen.signed_us = Some(now_us);
        }
        match self.control.controller {
            Some(c) if who.speaks_for(c) => self.control.selector.on_controller_heartbeat(now_us),
            Some(c) if c.ids == who.ids => {
                if !std::mem::replace(&mut self.control.unsigned_heartbeat_logged, true) {
                    tracing::warn!(
                        system = who.ids.0,
                        component = who.ids.1,
                        "an unsigned HEARTBEAT with the Auto controller's ids does not keep AUTO: \
                         it was granted to a signed request, so only signed heartbeats count"
                    );
                }
            }
            Some(_) => {}
            None => self.control.selector.on_controller_heartbeat(now_us),
        }
        // Forget clients silent for a minute (the map stays small).
        self.control
            .heartbeats
            .retain(|_, s| now_us.saturating_sub(s.any_us) < 60_000_000);
    }

    /// A mode request from the sender of `header`, whose replies go to `reply`: the result for
    /// COMMAND_ACK and a text, with where it goes (the requester's `reply`, or every client
    /// when Auto passes from one controller to another, so that the one who lost it knows).
    pub(super) fn mode_request(
        &mut self,
        mode: Result<FlightMode, modes::ModeError>,
        who: Sender,
        reply: Dest,
        now_us: u64,
    ) -> (MavResult, Option<(MavSeverity, String, Dest)>) {
        let mode = match mode {
            Ok(m) => m,
            Err(e) => {
                return (
                    MavResult::MAV_RESULT_DENIED,
                    Some((MavSeverity::MAV_SEVERITY_WARNING, e.to_string(), reply)),
                );
            }
        };
        match mode {
            FlightMode::Manual => {
                let was_auto = self.control.selector.request().is_auto();
                let _ = self.control.selector.request_mode(false, now_us);
                self.control.actuators.release_selected();
                self.control.controller = None;
                if was_auto {
                    tracing::info!(
                        system = who.ids.0,
                        component = who.ids.1,
                        "MANUAL requested"
                    );
                }
                (
                    MavResult::MAV_RESULT_ACCEPTED,
                    was_auto.then(|| (MavSeverity::MAV_SEVERITY_INFO, "MANUAL".to_owned(), reply)),
                )
            }
            FlightMode::Auto => {
                let previous = self.control.controller;
                // A controller whose grant was signed is taken over by a signed request only:
                // otherwise an unsigned one with its ids (or any other) would take Auto and
                // then move the surfaces with unsigned commands.
                if let Some(p) = previous.filter(|p| p.signed && !who.signed) {
                    tracing::info!(sender = %who, controller = %p, "AUTO refused: unsigned takeover");
                    return (
                        MavResult::MAV_RESULT_DENIED,
                        Some((
                            MavSeverity::MAV_SEVERITY_WARNING,
                            format!("AUTO denied: held by {p}"),
                            reply,
                        )),
                    );
                }
                // A signed request needs a signed heartbeat: an unsigned one with the same ids
                // may be anyone's.
                let hb = self.control.heartbeat_of(who);
                self.control.selector.set_controller_heartbeat(hb);
                match self.control.selector.request_mode(true, now_us) {
                    Ok(_) => {
                        // Disarmed, Auto holds the throttle at its minimum: in flight (after a
                        // restart of the gateway, which starts disarmed, or a forced disarm)
                        // that stops the motor the pilot was flying on. Say so at once, to
                        // every client; arming (allowed in flight) gives the throttle back.
                        if !self.armed
                            && self.state.as_ref().is_some_and(telemetry::in_air)
                            && previous.is_none_or(|p| !who.speaks_for(p))
                        {
                            self.pending_text.push((
                                MavSeverity::MAV_SEVERITY_WARNING,
                                super::AUTO_DISARMED_IN_FLIGHT.to_owned(),
                            ));
                        }
                        self.control.controller = Some(who);
                        self.control.unsigned_heartbeat_logged = false;
                        let text = match previous {
                            Some(p) if !who.speaks_for(p) => {
                                tracing::warn!(
                                    from = %p,
                                    to = %who,
                                    "AUTO control passed to another client"
                                );
                                (
                                    MavSeverity::MAV_SEVERITY_WARNING,
                                    format!("AUTO: control passed from {p} to {who}"),
                                    Dest::All,
                                )
                            }
                            _ => {
                                tracing::info!(controller = %who, "AUTO granted");
                                (
                                    MavSeverity::MAV_SEVERITY_INFO,
                                    format!("AUTO: controlled by {who}"),
                                    reply,
                                )
                            }
                        };
                        (MavResult::MAV_RESULT_ACCEPTED, Some(text))
                    }
                    Err(refused) => {
                        // Still as before: restore gate (c)'s source.
                        let t = match previous {
                            Some(c) => self.control.heartbeat_of(c),
                            None => self.control.any_heartbeat_us(),
                        };
                        self.control.selector.set_controller_heartbeat(t);
                        tracing::info!(gates = %refused.closed, "AUTO denied");
                        (
                            MavResult::MAV_RESULT_DENIED,
                            Some((
                                MavSeverity::MAV_SEVERITY_WARNING,
                                gates_text("AUTO denied: ", refused.closed),
                                reply,
                            )),
                        )
                    }
                }
            }
        }
    }

    /// Output commands from a client: refused for outputs 1–4 unless the gateway asks the
    /// head for Auto; clamped to the limits. Returns the ACK result and a text for the sender.
    pub(super) fn actuator_request(
        &mut self,
        commands: Result<Vec<OutputCommand>, ActuatorError>,
        released: &[u8],
        who: Sender,
        now_us: u64,
    ) -> (MavResult, Option<(MavSeverity, String)>) {
        let auto = self.control.selector.request().is_auto();
        let commands = match commands {
            Ok(c) => c,
            Err(e) => {
                return (
                    MavResult::MAV_RESULT_DENIED,
                    Some((MavSeverity::MAV_SEVERITY_WARNING, e.to_string())),
                );
            }
        };
        // In Auto the flight outputs (1–4) belong to the client that was granted Auto: a
        // second ground station or script may not move them (nor release them), whole
        // message refused as in Manual. Outputs 5–8 are open to every client in both modes.
        let flight = |o: u8| (1..=actuators::SELECTED_OUTPUTS).contains(&usize::from(o));
        let touches_flight =
            commands.iter().any(|c| flight(c.output)) || released.iter().any(|&o| flight(o));
        if let (true, true, Some(owner)) = (auto, touches_flight, self.control.controller) {
            if !who.speaks_for(owner) {
                let text =
                    Control::text_due(&mut self.control.last_refusal_text_us, now_us).then(|| {
                        (
                            MavSeverity::MAV_SEVERITY_WARNING,
                            format!("Outputs 1-4: AUTO controlled by {owner}"),
                        )
                    });
                if text.is_some() {
                    tracing::info!(
                        sender = %who,
                        controller = %owner,
                        "actuator command refused: not the Auto controller"
                    );
                }
                return (MavResult::MAV_RESULT_DENIED, text);
            }
        }
        // Releasing 1–4 in Manual is a no-op (they are not commanded then): allowed.
        match self.control.actuators.command(&commands, auto) {
            Ok(applied) => {
                for &o in released {
                    self.control.actuators.release(o);
                }
                // Only the flight outputs' commands (the controller's, checked above) keep
                // the actuator timeout quiet: a stream for outputs 5–8, from anyone, must not
                // hold the surfaces at the controller's last command after it fell silent.
                if auto && commands.iter().any(|c| flight(c.output)) {
                    self.control.selector.on_actuator_command(now_us);
                }
                let held = applied.iter().find(|a| a.held);
                let clamped = applied.iter().find(|a| a.clamped);
                let text = match (held, clamped) {
                    (Some(a), _)
                        if Control::text_due(&mut self.control.last_clamp_text_us, now_us) =>
                    {
                        tracing::info!(output = a.output, "throttle command held: disarmed");
                        Some((
                            MavSeverity::MAV_SEVERITY_NOTICE,
                            format!("Output {}: throttle held at minimum: disarmed", a.output),
                        ))
                    }
                    (Some(_), _) => None,
                    (None, Some(a))
                        if Control::text_due(&mut self.control.last_clamp_text_us, now_us) =>
                    {
                        let orig = commands
                            .iter()
                            .find(|c| c.output == a.output)
                            .map_or(a.target_us, |c| c.us);
                        tracing::info!(
                            output = a.output,
                            requested_us = orig,
                            clamped_us = a.target_us,
                            "actuator command clamped"
                        );
                        Some((
                            MavSeverity::MAV_SEVERITY_NOTICE,
                            format!(
                                "Output {}: {:.0} us clamped to {:.0}",
                                a.output, orig, a.target_us
                            ),
                        ))
                    }
                    _ => None,
                };
                (MavResult::MAV_RESULT_ACCEPTED, text)
            }
            Err(e) => {
                let text = Control::text_due(&mut self.control.last_refusal_text_us, now_us)
                    .then(|| (MavSeverity::MAV_SEVERITY_WARNING, e.to_string()));
                if text.is_some() {
                    tracing::info!(error = %e, "actuator command refused");
                }
                (MavResult::MAV_RESULT_DENIED, text)
            }
        }
    }

    /// The limits of output `n` (1–8) as the parameters set them.
    pub(super) fn output_limits(&self, output: u8) -> Limits {
        self.control.actuators.limits(output).unwrap_or_default()
    }

    /// Output limits and slew rate changed with a parameter.
    pub(super) fn control_params_changed(&mut self) {
        let limits = limits_from(&self.params);
        let slew = self.params.value(ACT_SLEW).unwrap_or(0.0);
        self.control.actuators.set_limits(limits, slew);
    }

    /// The downlink request for the head as of now.
    pub(super) fn control_head_request(&self) -> super::VehicleRequest {
        let request = self.control.selector.request();
        super::VehicleRequest {
            mode: if request.is_auto() {
                links::frame::RequestedMode::Auto
            } else {
                links::frame::RequestedMode::Manual
            },
            actuator_us: self.control.actuators.downlink_us(request.is_auto()),
            command: None,
        }
    }

    /// What SYS_STATUS says of the selector and the timing.
    pub(super) fn control_status(&self, now_us: u64) -> telemetry::ControlStatus {
        telemetry::ControlStatus {
            closed_gates: self.control.selector.closed_gates(now_us).bits(),
            time_switches: self.control.timing.switches(),
            missed_cycles: self.control.timing.missed_cycles(),
            timer: self.control.timing.source() == links::frame::TimeSource::Timer,
        }
    }

    /// Handle a message that commands actuators or modes; `true` if it was one.
    pub(super) fn handle_control_message(
        &mut self,
        from: super::Origin,
        header: &MavHeader,
        msg: &MavMessage,
        now_us: u64,
        out: &mut Vec<Outgoing>,
    ) -> bool {
        let reply = Dest::Only(from.endpoint);
        let who = Sender::of(header, from.signed);
        let (result, text) = match msg {
            MavMessage::HEARTBEAT(h) => {
                self.on_client_heartbeat(who, h, now_us);
                return true;
            }
            MavMessage::SET_MODE(m) => {
                let mode = modes::parse_custom_mode(m.custom_mode);
                if let (_, Some((severity, text, dest))) =
                    self.mode_request(mode, who, reply, now_us)
                {
                    out.extend(self.statustext_to(dest, severity, &text));
                }
                return true;
            }
            MavMessage::SET_ACTUATOR_CONTROL_TARGET(t) => {
                let cmds = actuators::from_control_target(t.group_mlx, &t.controls, |o| {
                    self.output_limits(o)
                });
                let (r, t) = self.actuator_request(cmds, &[], who, now_us);
                (Some(r), t)
            }
            MavMessage::RC_CHANNELS_OVERRIDE(o) => {
                let (cmds, released) = actuators::from_rc_override([
                    o.chan1_raw,
                    o.chan2_raw,
                    o.chan3_raw,
                    o.chan4_raw,
                    o.chan5_raw,
                    o.chan6_raw,
                    o.chan7_raw,
                    o.chan8_raw,
                ]);
                let (r, t) = self.actuator_request(Ok(cmds), &released, who, now_us);
                (Some(r), t)
            }
            MavMessage::MANUAL_CONTROL(m) => {
                if m.target != 0 && m.target != self.config.system_id {
                    return true;
                }
                let cmds =
                    actuators::from_manual_control(m.x, m.y, m.z, m.r, |o| self.output_limits(o));
                let (r, t) = self.actuator_request(Ok(cmds), &[], who, now_us);
                (Some(r), t)
            }
            _ => return false,
        };
        let _ = result;
        if let Some((severity, text)) = text {
            out.extend(self.statustext_to(reply, severity, &text));
        }
        true
    }
}

/// The standard mode of `mode` (AVAILABLE_MODES, CURRENT_MODE).
pub fn standard_mode(mode: FlightMode) -> dialect::MavStandardMode {
    match mode {
        FlightMode::Manual => dialect::MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
        FlightMode::Auto => dialect::MavStandardMode::MAV_STANDARD_MODE_MISSION,
    }
}

/// The modes AVAILABLE_MODES lists, in `mode_index` order (1-based on the wire).
pub const MODES: [FlightMode; 2] = [FlightMode::Manual, FlightMode::Auto];

/// AVAILABLE_MODES for `index` (0-based) of [`MODES`].
pub fn available_mode(index: usize, numbering: modes::ModeNumbering) -> Option<MavMessage> {
    let mode = *MODES.get(index)?;
    Some(MavMessage::AVAILABLE_MODES(dialect::AVAILABLE_MODES_DATA {
        custom_mode: modes::custom_mode(mode, numbering),
        properties: dialect::MavModeProperty::empty(),
        number_modes: MODES.len() as u8,
        mode_index: index as u8 + 1,
        standard_mode: standard_mode(mode),
        mode_name: mode.name().into(),
    }))
}

/// When the control side next needs a poll, µs.
#[derive(Debug, Clone, Copy)]
pub(super) struct ControlDeadlines {
    /// A selector timeout (a gate closing in Auto): exact, never postponed.
    pub(super) selector_us: u64,
    /// The next cycle statistics (clock-driven, may ride on a head frame).
    pub(super) stats_us: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::selector::Gate;

    #[test]
    fn gate_texts_name_every_closed_gate_within_the_chunks() {
        let mut all = GateSet::EMPTY;
        for g in Gate::ENTRY {
            all.insert(g);
        }
        all.insert(Gate::ActuatorCommands);
        for prefix in ["MANUAL: ", "AUTO denied: "] {
            let t = gates_text(prefix, all);
            assert!(
                t.starts_with(&format!("{prefix}head heartbeat lost, ")),
                "{t}"
            );
            for g in all.iter() {
                assert!(t.contains(g.describe()), "{t}");
            }
            // All six fit the chunks a text may take.
            let room = crate::vehicle::telemetry::STATUSTEXT_LEN
                * crate::vehicle::telemetry::STATUSTEXT_MAX_CHUNKS;
            assert!(t.len() < room, "{t}");
        }
        let mut one = GateSet::EMPTY;
        one.insert(Gate::RcSwitch);
        assert_eq!(
            gates_text("AUTO denied: ", one),
            "AUTO denied: RC switch in MANUAL"
        );
    }
}
