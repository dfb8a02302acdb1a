//! The head link task: bytes from any links transport (serial, SPI, UDP, TCP, the in-memory
//! pair of the simulated head) → [`links::Decoder`] → [`Adapter`] → [`VehicleState`], and one
//! downlink frame per cycle with the latest [`HeadRequest`].
//!
//! The task never ends on a lost link: it reports the loss once (a `warn` line and a
//! [`HeadEvent::LinkLost`]), keeps the last state with `link.connected = false`, keeps
//! sending downlinks at a slow keep-alive rate, and reports the return once. Frame errors are
//! counted in [`VehicleState::link`] and reported at most once per
//! [`LinkTaskOptions::error_report_interval`], with the latest error in words.

use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use super::{HeadEvent, HeadRequest};
use crate::adapter::Adapter;
use crate::state::{HeadLinkStatus, VehicleState};
use links::frame::{AckResult, Downlink, Frame, HeadCommand, TimeSource};
use links::transport::{CancellationToken, LinkEvent, LinkHandle, LinkSender};
use links::{Decoder, FrameError};

/// The ends of the channels the link task serves.
#[derive(Debug)]
pub struct Channels {
    /// Where each new state goes.
    pub state: watch::Sender<VehicleState>,
    /// The latest request from the MAVLink side.
    pub request: watch::Receiver<HeadRequest>,
    /// Notable events.
    pub events: mpsc::Sender<HeadEvent>,
}

/// Timing of the link task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkTaskOptions {
    /// No good frame for this long: the link is lost (default 0.5 s, 25 cycles).
    pub lost_after: Duration,
    /// Frame errors are reported at most this often (default 5 s).
    pub error_report_interval: Duration,
    /// Downlink keep-alive period while no uplink arrives (default 100 ms).
    pub keepalive: Duration,
}

impl Default for LinkTaskOptions {
    fn default() -> Self {
        LinkTaskOptions {
            lost_after: Duration::from_millis(500),
            error_report_interval: Duration::from_secs(5),
            keepalive: Duration::from_millis(100),
        }
    }
}

/// Builds downlink frames: sequence numbers, the gateway heartbeat, the command handshake.
#[derive(Debug, Default, Clone)]
pub struct DownlinkBuilder {
    seq: u8,
    heartbeat: u8,
    cmd_seq: u8,
    pending: Option<HeadCommand>,
    last_requested: Option<HeadCommand>,
    last_result: Option<(u8, AckResult)>,
}

impl DownlinkBuilder {
    /// A builder starting at sequence 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// The next downlink for `request`. A command different from the previous request's
    /// gets a new `cmd_seq` and is repeated until acknowledged.
    pub fn next(&mut self, request: &HeadRequest) -> Downlink {
        if request.command != self.last_requested {
            self.last_requested = request.command;
            if let Some(c) = request.command.filter(|c| *c != HeadCommand::None) {
                self.cmd_seq = self.cmd_seq.wrapping_add(1);
                self.pending = Some(c);
                self.last_result = None;
            }
        }
        let d = Downlink {
            seq: self.seq,
            gateway_heartbeat: self.heartbeat,
            requested_mode: request.mode,
            actuator_us: request.actuator_us,
            cmd_seq: self.cmd_seq,
            command: self.pending.unwrap_or(HeadCommand::None),
        };
        self.seq = self.seq.wrapping_add(1);
        self.heartbeat = self.heartbeat.wrapping_add(1);
        d
    }

    /// Looks at the head's acknowledgement; returns the command and result when it is news.
    /// A final result ends the repetition.
    pub fn on_ack(&mut self, ack: &links::frame::CommandAck) -> Option<(HeadCommand, AckResult)> {
        let pending = self.pending?;
        let (id, _, _) = pending.to_wire();
        if ack.seq != self.cmd_seq || ack.cmd_id != id {
            return None;
        }
        if self.last_result == Some((ack.seq, ack.result)) {
            return None;
        }
        self.last_result = Some((ack.seq, ack.result));
        if ack.result != AckResult::InProgress {
            self.pending = None;
        }
        Some((pending, ack.result))
    }
}

/// The head link's logic without a task of its own: feed it the transport's events
/// ([`HeadLink::on_event`]) and call [`HeadLink::housekeeping`] at
/// [`HeadLink::next_housekeeping`]; take the latest state ([`HeadLink::take_state`]) and
/// the notable events ([`HeadLink::take_events`]) after each call. [`run`] drives it as a task
/// publishing on watch channels; the app drives it inline in its own loop, so a frame reaches
/// the vehicle without a task hop.
pub struct HeadLink {
    adapter: Adapter,
    options: LinkTaskOptions,
    tx: LinkSender,
    decoder: Decoder,
    base_errors: u64,
    base_lost: u64,
    status: HeadLinkStatus,
    builder: DownlinkBuilder,
    t0: Instant,
    last_frame: Option<Instant>,
    last_housekeeping: Instant,
    lost_reported: bool,
    describe: String,
    reported_errors: u64,
    last_error: Option<FrameError>,
    last_error_report: Option<Instant>,
    last_source: Option<TimeSource>,
    last_auto: Option<bool>,
    /// The latest state (the last frame's, with the link status as it is now).
    state: VehicleState,
    /// `state` changed since [`HeadLink::take_state`].
    fresh: bool,
    events: Vec<HeadEvent>,
    frames: Vec<Result<Frame, FrameError>>,
}

impl std::fmt::Debug for HeadLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HeadLink")
            .field("describe", &self.describe)
            .field("status", &self.status)
            .finish_non_exhaustive()
    }
}

impl HeadLink {
    /// A head link that sends its downlinks through `tx` (a [`LinkHandle::sender`]).
    pub fn new(adapter: Adapter, options: LinkTaskOptions, tx: LinkSender) -> Self {
        let t0 = Instant::now();
        Self {
            adapter,
            options,
            tx,
            decoder: Decoder::new(),
            base_errors: 0,
            base_lost: 0,
            status: HeadLinkStatus::default(),
            builder: DownlinkBuilder::new(),
            t0,
            last_frame: None,
            last_housekeeping: t0,
            lost_reported: false,
            describe: String::from("sensor head"),
            reported_errors: 0,
            last_error: None,
            last_error_report: None,
            last_source: None,
            last_auto: None,
            state: VehicleState::default(),
            fresh: false,
            events: Vec::new(),
            frames: Vec::new(),
        }
    }

    /// Takes the vehicle's new sensor offsets from the next frame on, restarting the attitude
    /// filter if asked (after a gyro calibration).
    pub fn apply_sensor_update(&mut self, update: crate::vehicle::SensorUpdate) {
        self.adapter.set_sensor_offsets(update.offsets);
        if update.reset_filter {
            tracing::info!("attitude filter restarted with the new gyro offsets");
            self.adapter.reset_filter();
        }
    }

    /// The latest state if it changed since the last call (a new frame, or the link lost).
    pub fn take_state(&mut self) -> Option<VehicleState> {
        std::mem::take(&mut self.fresh).then_some(self.state)
    }

    /// The notable events since the last call, oldest first.
    pub fn take_events(&mut self) -> std::vec::Drain<'_, HeadEvent> {
        self.events.drain(..)
    }

    /// When [`HeadLink::housekeeping`] is due: a keep-alive period after the last frame or the
    /// last housekeeping. While frames arrive every frame does its work, so this keeps moving
    /// and a caller's timer never fires between frames.
    pub fn next_housekeeping(&self) -> Instant {
        let quiet_from = self
            .last_frame
            .map_or(self.last_housekeeping, |t| t.max(self.last_housekeeping));
        quiet_from + self.options.keepalive.min(Duration::from_millis(100))
    }

    /// One event from the transport: frames are decoded, each uplink updates the state and is
    /// answered with a downlink carrying `request`.
    pub fn on_event(&mut self, event: LinkEvent, request: &HeadRequest) {
        let now = Instant::now();
        match event {
            LinkEvent::Data(bytes) => {
                let mut frames = std::mem::take(&mut self.frames);
                self.decoder.decode(&bytes, |r| frames.push(r));
                let mut uplinks = 0;
                for r in frames.drain(..) {
                    match r {
                        Ok(Frame::Uplink(u)) => {
                            self.on_uplink(&u, now);
                            uplinks += 1;
                        }
                        Ok(Frame::Downlink(_)) => {
                            tracing::debug!("downlink frame on the uplink ignored");
                        }
                        Err(e) => self.on_frame_error(e),
                    }
                }
                self.frames = frames;
                for _ in 0..uplinks {
                    self.send_downlink(request);
                }
                self.report_errors(now);
            }
            LinkEvent::Connected(info) => {
                self.describe = info.describe;
            }
            LinkEvent::Listening { local_addr } => {
                tracing::info!(%local_addr, "head link waiting for the sensor head");
            }
            LinkEvent::Disconnected { error } => {
                // Start afresh: a partial frame from before the loss is garbage.
                let stats = *self.decoder.stats();
                self.base_errors += stats.errors();
                self.base_lost += stats.seq_gaps;
                self.reported_errors = self.reported_errors.min(self.errors_total());
                self.decoder = Decoder::new();
                self.check_lost(now, Some(error.to_string()));
            }
        }
    }

    /// The quiet-head work: the lost-link check, error reports and keep-alive downlinks.
    pub fn housekeeping(&mut self, request: &HeadRequest) {
        let now = Instant::now();
        self.last_housekeeping = now;
        self.check_lost(now, None);
        self.report_errors(now);
        let quiet = self
            .last_frame
            .is_none_or(|t| now.duration_since(t) >= self.options.keepalive);
        if quiet {
            self.send_downlink(request);
        }
    }

    fn emit(&mut self, event: HeadEvent) {
        if self.events.len() >= super::EVENT_CAPACITY {
            tracing::debug!("head event dropped: too many not taken");
            return;
        }
        self.events.push(event);
    }

    fn errors_total(&self) -> u64 {
        self.base_errors + self.decoder.stats().errors()
    }

    fn on_frame_error(&mut self, e: FrameError) {
        if let FrameError::VersionMismatch { got, expected } = e
            && !self.status.version_mismatch
        {
            self.status.version_mismatch = true;
            tracing::warn!(head_version = got, gateway_version = expected, "{e}");
            self.emit(HeadEvent::VersionMismatch {
                head_version: got,
                gateway_version: expected,
            });
        }
        self.last_error = Some(e);
    }

    fn report_errors(&mut self, now: Instant) {
        let total = self.errors_total();
        if total == self.reported_errors {
            return;
        }
        let due = self
            .last_error_report
            .is_none_or(|t| now.duration_since(t) >= self.options.error_report_interval);
        if !due {
            return;
        }
        let new_errors = total - self.reported_errors;
        let last_error = self
            .last_error
            .map_or_else(|| "unknown".to_owned(), |e| e.to_string());
        tracing::warn!(
            new_errors,
            total_errors = total,
            last_error = %last_error,
            "head link: frames rejected"
        );
        self.emit(HeadEvent::FrameErrors {
            new_errors,
            total_errors: total,
            last_error,
        });
        self.reported_errors = total;
        self.last_error_report = Some(now);
    }

    fn send_downlink(&mut self, request: &HeadRequest) {
        let d = self.builder.next(request);
        let mut buf = [0u8; links::frame::DOWNLINK_FRAME_LEN];
        match Frame::Downlink(d).encode(&mut buf) {
            Ok(n) => {
                // Never wait on a stuck transport: a stale actuator command is worse than
                // none, and the next cycle brings a fresh one.
                if let Err(e) = self.tx.try_send(&buf[..n]) {
                    tracing::trace!(error = %e, "downlink dropped");
                }
            }
            Err(e) => tracing::error!(error = %e, "downlink frame not encoded"),
        }
    }

    fn on_uplink(&mut self, frame: &links::frame::Uplink, now: Instant) {
        self.status.frames_ok += 1;
        self.status.version_mismatch = false;
        if self.lost_reported || self.last_frame.is_none() {
            self.lost_reported = false;
            tracing::info!(describe = %self.describe, "head frames arriving");
            self.emit(HeadEvent::LinkUp {
                describe: self.describe.clone(),
            });
        }
        self.last_frame = Some(now);
        self.status.connected = true;
        self.status.frame_errors = self.errors_total();
        self.status.frames_lost = self.base_lost + self.decoder.stats().seq_gaps;
        let t_us = now.duration_since(self.t0).as_micros() as u64;
        let mut state = *self.adapter.process(frame, t_us);
        state.link = self.status;
        if self.last_source.is_some_and(|s| s != state.time_source) {
            tracing::warn!(source = ?state.time_source, cycle = state.cycle, "head time source switched");
            self.emit(HeadEvent::TimeSourceChanged {
                source: state.time_source,
            });
        }
        self.last_source = Some(state.time_source);
        let auto = state.selector.auto_active;
        if self.last_auto.is_some_and(|a| a != auto) {
            tracing::info!(auto_active = auto, "head selector changed");
            self.emit(HeadEvent::SelectorChanged { auto_active: auto });
        }
        self.last_auto = Some(auto);
        if let Some((command, result)) = self.builder.on_ack(&frame.ack) {
            tracing::info!(?command, ?result, "head acknowledged a command");
            self.emit(HeadEvent::CommandAck { command, result });
        }
        self.state = state;
        self.fresh = true;
    }

    fn check_lost(&mut self, now: Instant, reason: Option<String>) {
        let silent = self
            .last_frame
            .is_none_or(|t| now.duration_since(t) >= self.options.lost_after);
        if self.lost_reported || !(silent || reason.is_some()) {
            return;
        }
        if self.last_frame.is_none() && reason.is_none() {
            // Never had the head: say so once, after the same delay.
            if now.duration_since(self.t0) < self.options.lost_after {
                return;
            }
        }
        let reason = reason.unwrap_or_else(|| {
            format!(
                "no frames from the sensor head for {} ms",
                self.options.lost_after.as_millis()
            )
        });
        tracing::warn!(%reason, "head link lost");
        self.emit(HeadEvent::LinkLost { reason });
        self.lost_reported = true;
        self.status.connected = false;
        self.state.link = self.status;
        self.fresh = true;
    }
}

/// Runs the head link as a task until `shutdown` (a lost link never ends it), publishing
/// each state on [`Channels::state`] and each event on [`Channels::events`].
pub async fn run(
    mut link: LinkHandle,
    mut head: HeadLink,
    channels: Channels,
    shutdown: CancellationToken,
) {
    // One shutdown watch for the whole loop, not one registered and dropped per frame.
    let shutdown = shutdown.cancelled_owned();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            ev = link.rx.recv() => {
                let Some(ev) = ev else {
                    tracing::warn!("head link transport ended");
                    break;
                };
                let request = *channels.request.borrow();
                head.on_event(ev, &request);
            }
            () = tokio::time::sleep_until(head.next_housekeeping()) => {
                let request = *channels.request.borrow();
                head.housekeeping(&request);
            }
        }
        if let Some(state) = head.take_state() {
            channels.state.send_replace(state);
        }
        for event in head.take_events() {
            if channels.events.try_send(event).is_err() {
                tracing::debug!("head event dropped: the receiver is full or gone");
            }
        }
    }
}
