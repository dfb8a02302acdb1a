//! The MAVLink vehicle: what QGroundControl, MAVSDK, MAVProxy and pymavlink talk to.
//!
//! Pure logic: no sockets, no tokio, no clock. Time comes in as `now_us` (µs since the
//! gateway started, monotonic), messages come in through [`Vehicle::handle_message`] and go
//! out as [`Outgoing`] values that the router sends (from this vehicle's system and
//! component id, MAVLink 2). The only IO is the parameter and mission files, written
//! atomically when they change, and the reading of tlog files for a log download.
//!
//! # Layout
//! - [`streams`]: the streamed messages, their default rates and the per-endpoint schedule.
//! - [`telemetry`]: [`state::VehicleState`](crate::state::VehicleState) → MAVLink messages.
//! - [`params`]: the REAL32 parameter table and its file.
//! - [`commands`]: COMMAND_LONG / COMMAND_INT → COMMAND_ACK (+ replies).
//! - [`logs`]: log download (LOG_REQUEST_LIST / LOG_REQUEST_DATA) of the gateway's tlogs.
//! - [`mission`]: the mission protocol for mission, fence and rally items, and their file.
//! - [`modes`]: MANUAL / AUTO and the two numberings clients use (ArduPlane, PX4).
//! - [`control`]: mode and actuator commands through the selector ([`crate::selector`]).
//! - [`actuators`]: actuator command messages → limited, slew-rate-limited pulse widths.
//! - [`timing`]: statistics of the head's cycle period as received.
//!
//! # Use
//! The app calls [`Vehicle::endpoint_added`] / [`Vehicle::endpoint_removed`] as clients come
//! and go, [`Vehicle::update_state`] and then [`Vehicle::poll`] for every head frame (the
//! head-driven streams leave right then), [`Vehicle::handle_message`] for every message the
//! router finds addressed to the vehicle, and [`Vehicle::poll`] again at
//! [`Vehicle::next_poll_us`] for the clock-driven messages (heartbeat, SYS_STATUS, …).
//!
//! ```
//! use gateway::vehicle::{Dest, EndpointId, Vehicle, VehicleConfig};
//! use mavlink::dialects::development::MavMessage;
//!
//! let mut vehicle = Vehicle::new(VehicleConfig::default())?;
//! vehicle.endpoint_added(EndpointId(1), 0);
//! let mut out = Vec::new();
//! vehicle.poll(0, &mut out);
//! assert!(out.iter().any(|o| o.dest == Dest::All && matches!(o.msg, MavMessage::HEARTBEAT(_))));
//! assert_eq!(vehicle.next_poll_us(), 1_000_000);
//! # Ok::<(), gateway::vehicle::VehicleError>(())
//! ```

// Clients still send the legacy messages (REQUEST_DATA_STREAM, PING, SET_MODE, MISSION_ITEM,
// MISSION_REQUEST, MISSION_SET_CURRENT, GET_HOME_POSITION…): answering them is the point.
#![allow(deprecated)]

pub mod actuators;
pub mod calibration;
pub mod commands;
pub mod control;
pub mod fence;
pub mod logs;
pub mod mission;
pub mod modes;
pub mod params;
pub mod streams;
pub mod telemetry;
pub mod timing;

use std::collections::BTreeMap;
use std::path::PathBuf;

use mavlink::MavHeader;
use mavlink::dialects::development::{self as dialect, MavMessage};
use serde::Deserialize;

use crate::state::VehicleState;
pub use streams::{StreamId, StreamRates};

/// One MAVLink endpoint as the router numbers them (a UDP peer, a TCP client, a serial port).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EndpointId(pub u32);

/// Where a message came from: the endpoint, and whether the router verified its MAVLink 2
/// signature (only endpoints that check signatures say so). An [`EndpointId`] alone is an
/// unsigned message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Origin {
    /// The endpoint it arrived over.
    pub endpoint: EndpointId,
    /// Its signature verified with the signing key.
    pub signed: bool,
}

impl From<EndpointId> for Origin {
    fn from(endpoint: EndpointId) -> Self {
        Origin {
            endpoint,
            signed: false,
        }
    }
}

/// Where an outgoing message goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dest {
    /// Every endpoint.
    All,
    /// One endpoint (replies, and streams at that endpoint's own rate).
    Only(EndpointId),
}

/// A message the vehicle sends, from its own system and component id.
#[derive(Clone, Debug, PartialEq)]
pub struct Outgoing {
    /// Where to.
    pub dest: Dest,
    /// The message.
    pub msg: MavMessage,
}

/// Told when the attitude filter has refused the magnetometer for a second
/// ([`crate::adapter::CompassWatch`]): the heading goes on without it.
pub const COMPASS_REJECTED: &str = "Compass rejected by the attitude filter";
/// Told when it takes the magnetometer again.
pub const COMPASS_ACCEPTED: &str = "Compass accepted again by the attitude filter";

/// Told when Auto is engaged disarmed in flight: the throttle is held at its minimum.
pub const AUTO_DISARMED_IN_FLIGHT: &str = "AUTO disarmed in flight: throttle at minimum";

/// The refusal of a `THR_CHAN` change while armed.
pub const THR_CHAN_ARMED: &str = "THR_CHAN not changed: armed (disarm first)";
/// The refusal of a change to `name` while the gateway asks for Auto: the selector's
/// bounds, `ACT_SLEW`, `THR_CHAN` and the throttle output's limits (≤ 50 bytes for these
/// names: one STATUSTEXT).
pub fn not_changed_in_auto(name: &str) -> String {
    format!("{name} not changed in Auto: set in Manual")
}

/// The vehicle's settings (`[vehicle]` in the gateway config).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleConfig {
    /// MAVLink system id (1–254).
    pub system_id: u8,
    /// MAVLink component id of the autopilot (1).
    pub component_id: u8,
    /// Parameter file; `None` keeps parameters in memory only.
    pub params_path: Option<PathBuf>,
    /// Mission file (mission, fence and rally items); `None` keeps them in memory only.
    pub missions_path: Option<PathBuf>,
    /// Default stream rates, Hz (the `SR_*` parameters, once stored, take precedence).
    #[serde(rename = "streams")]
    pub stream_rates_hz: StreamRates,
    /// Mission upload: how long to wait for the next item before asking again, ms (1000:
    /// under QGroundControl's 1500 ms, after which it gives up on a vehicle that has not
    /// asked).
    pub mission_item_timeout_ms: u32,
    /// Mission upload: how often to ask again before giving up.
    pub mission_retries: u8,
    /// A unique id for AUTOPILOT_VERSION.uid (0 = derive from the system id).
    pub uid: u64,
    /// How HEARTBEAT, CURRENT_MODE and AVAILABLE_MODES number the modes: `"ardupilot"`
    /// (MANUAL 0, AUTO 10; pymavlink's `flightmode` reads the names) or `"px4"` (main mode in
    /// bits 16–23; MAVSDK's `flight_mode` reads Manual / Mission). Requests are accepted in
    /// both shapes either way.
    pub mode_numbering: modes::ModeNumbering,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            system_id: 1,
            component_id: 1,
            params_path: None,
            missions_path: None,
            stream_rates_hz: StreamRates::default(),
            mission_item_timeout_ms: 1000,
            mission_retries: 5,
            uid: 0,
            mode_numbering: modes::ModeNumbering::Ardupilot,
        }
    }
}

/// Errors of [`Vehicle::new`].
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    /// The system id is 0 or 255, or the component id is 0.
    #[error(
        "invalid MAVLink ids: system {system_id} (expected 1–254), component {component_id} (expected 1–255)"
    )]
    InvalidIds {
        /// The configured system id.
        system_id: u8,
        /// The configured component id.
        component_id: u8,
    },
    /// A configured stream rate is not a number in 0–50 Hz.
    #[error("vehicle.streams.{key} = {hz}: expected a rate in Hz from 0 (off) to 50")]
    InvalidRate {
        /// The stream's key in `[vehicle.streams]`.
        key: &'static str,
        /// The configured value.
        hz: f32,
    },
    /// The parameter file is unreadable or corrupt.
    #[error(transparent)]
    Params(#[from] params::ParamsError),
    /// The mission file is unreadable or corrupt.
    #[error(transparent)]
    Mission(#[from] mission::MissionError),
    /// A selector setting is out of range.
    #[error(transparent)]
    Selector(#[from] crate::selector::SelectorConfigError),
}

/// The selector settings with the `SEL_*` parameters applied where they differ from their
/// defaults.
fn selector_from_params(
    mut s: crate::selector::SelectorConfig,
    p: &params::Params,
) -> Result<crate::selector::SelectorConfig, crate::selector::SelectorConfigError> {
    let changed = |name: &str| {
        p.index_of(name)
            .and_then(|i| p.get(i))
            .filter(|x| x.value != x.default)
            .map(|x| x.value)
    };
    for name in [params::SEL_HB_CYCLES, params::SEL_GCS_TMO_S] {
        if let Some(v) = changed(name) {
            apply_selector_param(&mut s, name, v);
        }
    }
    s.validate()?;
    Ok(s)
}

/// Sets the selector bound that `SEL_*` parameter `name` holds (other names: no change).
fn apply_selector_param(s: &mut crate::selector::SelectorConfig, name: &str, value: f32) {
    if name == params::SEL_HB_CYCLES {
        s.head_heartbeat_cycles = value.round() as u32;
    } else if name == params::SEL_GCS_TMO_S {
        s.controller_timeout_ms = (value * 1000.0).round() as u32;
    }
}

/// Something the head side reports that clients should hear of (STATUSTEXT), mapped by
/// the app from the head's own event type.
#[derive(Debug, Clone, PartialEq)]
pub enum VehicleEvent {
    /// The head link is up (again).
    HeadLinkUp {
        /// What the transport is.
        describe: String,
    },
    /// The head link is lost.
    HeadLinkLost {
        /// Why.
        reason: String,
    },
    /// Any other notable event, as text.
    Notice {
        /// How serious.
        severity: dialect::MavSeverity,
        /// Readable text (cut to 50 characters for STATUSTEXT).
        text: String,
    },
}

/// What the vehicle asks the head for (mode, actuator outputs, a command), as
/// [`Vehicle::head_request`] builds it from the selector and the actuator commands: outputs 1–4
/// only while Auto is requested.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct VehicleRequest {
    /// Requested selector mode.
    pub mode: links::frame::RequestedMode,
    /// Actuator commands 1–8, µs (`None` = not commanded).
    pub actuator_us: [Option<u16>; 8],
    /// A command for the head.
    pub command: Option<links::frame::HeadCommand>,
}

/// ArduPlane's MANUAL mode number (`custom_mode`).
pub const MODE_MANUAL: u32 = 0;
/// ArduPlane's AUTO mode number (`custom_mode`).
pub const MODE_AUTO: u32 = 10;
/// How late a clock-driven message may go out while head frames arrive, µs: a little more
/// than one 50 Hz frame, so that the next frame's poll sends it (see [`Vehicle::poll`]).
pub const CLOCK_SLACK_US: u64 = 25_000;
/// Head states closer together than this count as a running stream of frames, µs.
const STREAMING_GAP_US: u64 = 40_000;

struct Endpoint {
    schedule: streams::EndpointSchedule,
}

/// The vehicle.
pub struct Vehicle {
    config: VehicleConfig,
    params: params::Params,
    /// The effective default rates (config, then `SR_*` parameters).
    rates: StreamRates,
    endpoints: BTreeMap<EndpointId, Endpoint>,
    state: Option<VehicleState>,
    home: Option<telemetry::Home>,
    armed: bool,
    head_link_up: bool,
    /// The actuation battery's monitor has read a voltage: from then on BATTERY_STATUS id 1
    /// is sent whatever it reads (a battery gone flat or unplugged in flight must show).
    act_battery_seen: bool,
    missions: mission::Missions,
    /// Log download of the tlogs.
    logs: logs::Logs,
    /// Texts raised outside `poll` (e.g. by `update_state`), sent on the next poll.
    pending_text: Vec<(dialect::MavSeverity, String)>,
    /// The id of the last chunked STATUSTEXT (`statustext_to`).
    text_id: std::cell::Cell<u16>,
    next_poll_us: u64,
    /// A head frame arrived since the last poll.
    fresh_state: bool,
    /// When the last head state arrived, µs (see [`CLOCK_SLACK_US`]).
    last_state_us: Option<u64>,
    /// Parameter values the streams use, looked up once per change rather than per message.
    derived: Derived,
    /// Modes, actuators, the selector and the cycle statistics.
    control: control::Control,
    /// The pre-arm failure last announced, and when (µs), while disarmed.
    prearm_told: Option<(&'static str, u64)>,
    /// The pre-flight calibration under way.
    calibration: calibration::Calibration,
    /// New sensor offsets for the head side, until it takes them.
    sensor_update: Option<SensorUpdate>,
    /// Parameters changed outside a PARAM_SET (by a calibration), to announce on the next
    /// poll.
    pending_params: Vec<usize>,
    /// The geofence's breach state.
    fence: fence::Monitor,
}

/// What the head side must change in its adapter: the sensor offsets in force, and whether
/// to restart the attitude filter (the gyro's offsets changed, so the bias it has learnt is
/// off by the change).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorUpdate {
    /// The offsets to take off the head's samples.
    pub offsets: crate::adapter::SensorOffsets,
    /// Restart the filter.
    pub reset_filter: bool,
}

/// While disarmed, a failing pre-arm check is announced when it changes, and again this often
/// while it persists (as ArduPilot repeats its `PreArm:` texts), µs.
pub const PREARM_REPEAT_US: u64 = 30_000_000;

#[derive(Debug, Clone, Copy)]
struct Derived {
    batt_v_empty: f32,
    arming_check: u32,
    batt_v_full: f32,
    throttle_channel: usize,
    throttle_range_us: (f32, f32),
    fence: fence::Limits,
}

impl Derived {
    fn from_params(p: &params::Params) -> Self {
        let throttle_channel = p.value(params::THR_CHAN).unwrap_or(3.0).round() as usize;
        let (lo, hi) = params::actuator_range_names(throttle_channel);
        Derived {
            batt_v_empty: p.value(params::BATT_V_EMPTY).unwrap_or(0.0),
            // Rounded, as ArduPilot reads an integer parameter (0.9 is 1, all checks).
            arming_check: p.value(params::ARMING_CHECK).unwrap_or(1.0).round() as u32,
            batt_v_full: p.value(params::BATT_V_FULL).unwrap_or(0.0),
            throttle_channel,
            throttle_range_us: (p.value(lo).unwrap_or(1000.0), p.value(hi).unwrap_or(2000.0)),
            fence: fence::Limits::from_params(p),
        }
    }
}

impl std::fmt::Debug for Vehicle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Vehicle")
            .field("system_id", &self.config.system_id)
            .field("endpoints", &self.endpoints.len())
            .field("armed", &self.armed)
            .finish_non_exhaustive()
    }
}

impl Vehicle {
    /// A vehicle with parameters and missions restored from their files.
    ///
    /// # Errors
    /// [`VehicleError::InvalidIds`] for system id 0/255 or component id 0;
    /// [`VehicleError::InvalidRate`] for a configured stream rate outside 0–50 Hz;
    /// [`VehicleError::Params`] / [`VehicleError::Mission`] for an unreadable or corrupt file
    /// (naming the file and the line).
    pub fn new(config: VehicleConfig) -> Result<Self, VehicleError> {
        Self::with_selector(config, crate::selector::SelectorConfig::default())
    }

    /// [`Vehicle::new`] with the selector's settings (`[selector]`). The parameters
    /// `SEL_HB_CYCLES` and `SEL_GCS_TMO_S`, when stored with a value other than their default
    /// (or set by a client later), take precedence over `head_heartbeat_cycles` and
    /// `controller_timeout_ms`.
    ///
    /// # Errors
    /// As [`Vehicle::new`], and [`VehicleError::Selector`] for a selector value out of range.
    pub fn with_selector(
        config: VehicleConfig,
        selector: crate::selector::SelectorConfig,
    ) -> Result<Self, VehicleError> {
        if config.system_id == 0 || config.system_id == 255 || config.component_id == 0 {
            return Err(VehicleError::InvalidIds {
                system_id: config.system_id,
                component_id: config.component_id,
            });
        }
        if let Some(w) = config.ids_warning() {
            tracing::warn!("{w}");
        }
        for id in StreamId::ALL {
            let hz = config.stream_rates_hz.get(id);
            if !(0.0..=streams::MAX_RATE_HZ).contains(&hz) {
                return Err(VehicleError::InvalidRate {
                    key: id.config_key(),
                    hz,
                });
            }
        }
        let params = params::Params::load(
            params::table(&config.stream_rates_hz, &selector),
            config.params_path.clone(),
        )?;
        let mut rates = config.stream_rates_hz;
        for id in StreamId::ALL {
            if let Some(hz) = params.value(id.param_name()) {
                rates.set(id, hz);
            }
        }
        let missions = mission::Missions::load(
            config.missions_path.clone(),
            u64::from(config.mission_item_timeout_ms) * 1000,
            config.mission_retries,
        )?;
        let selector = crate::selector::Selector::new(selector_from_params(selector, &params)?)?;
        let mut vehicle = Vehicle {
            control: control::Control::new(selector, &params),
            derived: Derived::from_params(&params),
            config,
            params,
            rates,
            endpoints: BTreeMap::new(),
            state: None,
            home: None,
            armed: false,
            head_link_up: false,
            act_battery_seen: false,
            missions,
            logs: logs::Logs::default(),
            pending_text: Vec::with_capacity(8),
            text_id: std::cell::Cell::new(0),
            next_poll_us: 0,
            fresh_state: false,
            last_state_us: None,
            prearm_told: None,
            calibration: calibration::Calibration::default(),
            sensor_update: None,
            pending_params: Vec::new(),
            fence: fence::Monitor::default(),
        };
        // The stored offsets, for the head side from the first frame on.
        vehicle.queue_sensor_update(false);
        vehicle.apply_arming();
        Ok(vehicle)
    }

    /// Disarmed, the throttle output (`THR_CHAN`, 1–4: an output the safety pilot's switch
    /// hands back) is held at its minimum whatever is commanded, as in ArduPilot; armed in
    /// Auto, it waits at its minimum for the next command and slews up to it at `ACT_SLEW`
    /// (armed in Manual it is the pilot's). Called whenever the armed state or `THR_CHAN`
    /// changes.
    fn apply_arming(&mut self) {
        let throttle = u8::try_from(self.derived.throttle_channel).ok();
        let auto = self.control.selector.request().is_auto();
        self.control
            .actuators
            .set_throttle(throttle, self.armed, auto);
    }

    /// The configuration this vehicle runs with.
    pub fn config(&self) -> &VehicleConfig {
        &self.config
    }

    /// The parameter store.
    pub fn params(&self) -> &params::Params {
        &self.params
    }

    /// New sensor offsets for the head side's adapter, once per change (the stored ones
    /// after start-up).
    pub fn take_sensor_update(&mut self) -> Option<SensorUpdate> {
        self.sensor_update.take()
    }

    /// The attitude filter settings the `ATT_*` parameters describe (for the head side at
    /// start-up; see [`params::filter_settings`]).
    pub fn filter_settings(&self) -> estimator::filters::FilterSettings {
        params::filter_settings(&self.params)
    }

    /// The effective default stream rates, Hz.
    pub fn stream_rates(&self) -> &StreamRates {
        &self.rates
    }

    /// Why the vehicle may not arm now ([`telemetry::prearm_failure`]), `None` if it may.
    pub fn prearm_failure(&self) -> Option<&'static str> {
        telemetry::prearm_failure(
            self.state.as_ref(),
            self.head_link_up,
            self.derived.batt_v_empty,
            self.derived.arming_check,
        )
    }

    /// Whether the vehicle is armed (COMPONENT_ARM_DISARM).
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The stored items of one mission type.
    pub fn mission_items(&self, kind: mission::MissionKind) -> &[mission::MissionItem] {
        self.missions.items(kind)
    }

    /// A new endpoint appeared: it gets a heartbeat at once and the default streams.
    pub fn endpoint_added(&mut self, id: EndpointId, now_us: u64) {
        self.endpoints.insert(
            id,
            Endpoint {
                schedule: streams::EndpointSchedule::new(now_us, &self.rates),
            },
        );
        self.next_poll_us = self.next_poll_us.min(now_us);
    }

    /// An endpoint went away: its streams and per-endpoint rates are forgotten.
    pub fn endpoint_removed(&mut self, id: EndpointId) {
        self.endpoints.remove(&id);
        self.missions.endpoint_removed(id);
        self.logs.endpoint_removed(id);
    }

    /// `id` is on a slow link of `bytes_s` (a serial port, [`crate::router::ClientPolicy`]):
    /// log downloads to it take [`logs::LINK_SHARE_PERCENT`] of it.
    pub fn set_endpoint_link_rate(&mut self, id: EndpointId, bytes_s: u32) {
        self.logs.set_link_rate(id, bytes_s);
    }

    /// Endpoint `id` reads only MAVLink 1 (`mavlink_version = 1`): nothing without a MAVLink
    /// 1 form (a message id above 255) is streamed to it, and asking for one there is refused
    /// instead of accepted and never delivered.
    pub fn set_endpoint_mavlink1(&mut self, id: EndpointId, now_us: u64) {
        if let Some(ep) = self.endpoints.get_mut(&id) {
            ep.schedule.set_mavlink1(&self.rates, now_us);
        }
    }

    /// Whether message `msg_id` can reach endpoint `id` (MAVLink 1 carries ids up to 255).
    fn carries(&self, id: EndpointId, msg_id: u32) -> bool {
        streams::in_mavlink1(msg_id)
            || !self
                .endpoints
                .get(&id)
                .is_some_and(|e| e.schedule.is_mavlink1())
    }

    /// Serves the `*.tlog` files of `dir` to log downloads (`None`, the default: no logs).
    pub fn set_log_directory(&mut self, dir: Option<PathBuf>) {
        self.logs.set_dir(dir);
    }

    /// The endpoints the vehicle streams to.
    pub fn endpoints(&self) -> impl Iterator<Item = EndpointId> + '_ {
        self.endpoints.keys().copied()
    }

    /// The effective interval of a stream for one endpoint, µs (`None` = off or unknown
    /// endpoint).
    pub fn stream_interval_us(&self, endpoint: EndpointId, stream: StreamId) -> Option<u64> {
        self.endpoints
            .get(&endpoint)
            .and_then(|e| e.schedule.interval_for(stream, &self.rates))
    }

    /// Whether a message with this header is for this vehicle: targeted at our system (or
    /// 0) and our component (or 0), or untargeted.
    pub fn is_for_us(&self, msg: &MavMessage) -> bool {
        use mavlink::Message;
        let sys_ok = msg
            .target_system_id()
            .is_none_or(|s| s == 0 || s == self.config.system_id);
        let comp_ok = msg
            .target_component_id()
            .is_none_or(|c| c == 0 || c == self.config.component_id);
        sys_ok && comp_ok
    }

    /// `target_system` / `target_component` name this vehicle itself (not a broadcast).
    fn addressed_to_us(&self, system: u8, component: u8) -> bool {
        system == self.config.system_id && component == self.config.component_id
    }

    /// A frame for the vehicle that the dialect cannot decode (message `msg_id`) arrived from
    /// `from`. Commands among them are answered by the router (COMMAND_ACK UNSUPPORTED); a
    /// mission item with an unknown command ends its upload with MISSION_ACK UNSUPPORTED.
    /// Anything else cannot be acted on.
    pub fn handle_undecoded(
        &mut self,
        from: EndpointId,
        header: &MavHeader,
        msg_id: u32,
        out: &mut Vec<Outgoing>,
    ) {
        use mavlink::MessageData as _;
        match msg_id {
            dialect::MISSION_ITEM_DATA::ID | dialect::MISSION_ITEM_INT_DATA::ID => {
                self.missions.undecodable_item(from, header, out);
            }
            // The router has answered them.
            dialect::COMMAND_INT_DATA::ID | dialect::COMMAND_LONG_DATA::ID => {}
            _ => tracing::debug!(
                msg_id,
                "a message for the vehicle did not decode; not handled"
            ),
        }
    }

    /// Handle a message from `from` (an endpoint, or an [`Origin`] that says whether it was
    /// signed); replies go to `out` (most to the endpoint only). Messages targeted elsewhere,
    /// and our own, are ignored.
    pub fn handle_message(
        &mut self,
        from: impl Into<Origin>,
        header: &MavHeader,
        msg: &MavMessage,
        now_us: u64,
        out: &mut Vec<Outgoing>,
    ) {
        let origin = from.into();
        let from = origin.endpoint;
        if header.system_id == u32::from(self.config.system_id)
            && header.component_id == self.config.component_id
        {
            return;
        }
        if !self.is_for_us(msg) {
            return;
        }
        if !self.endpoints.contains_key(&from) {
            self.endpoint_added(from, now_us);
        }
        let reply = Dest::Only(from);
        match msg {
            MavMessage::COMMAND_LONG(c) => {
                let cmd = commands::Command::from_long(c);
                self.handle_command(origin, header, &cmd, now_us, out);
            }
            MavMessage::COMMAND_INT(c) => {
                let cmd = commands::Command::from_int(c);
                self.handle_command(origin, header, &cmd, now_us, out);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for index in 0..self.params.count() {
                    out.push(Outgoing {
                        dest: reply,
                        msg: self.param_value(index),
                    });
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&i| i < self.params.count())
                } else {
                    self.params.index_of(param_name(&r.param_id))
                };
                let msg = match index {
                    Some(index) => Some(self.param_value(index)),
                    // Asked of us by name: we say it does not exist. A broadcast read may be
                    // for another component behind the router, which answers for itself.
                    None => self
                        .addressed_to_us(r.target_system, r.target_component)
                        .then(|| {
                            param_error(
                                header,
                                &r.param_id,
                                r.param_index,
                                dialect::MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
                            )
                        }),
                };
                if let Some(msg) = msg {
                    out.push(Outgoing { dest: reply, msg });
                }
            }
            MavMessage::PARAM_SET(s) => {
                let to = Some(header);
                self.handle_param_set(s, reply, to, now_us, out);
            }
            MavMessage::REQUEST_DATA_STREAM(r) => {
                let rate = if r.start_stop == 0 || r.req_message_rate == 0 {
                    streams::RateOverride::Disabled
                } else {
                    streams::RateOverride::IntervalUs(
                        (1_000_000 / u64::from(r.req_message_rate)).max(streams::MIN_INTERVAL_US),
                    )
                };
                for &id in StreamId::group(r.req_stream_id as u8) {
                    self.set_endpoint_rate(from, id, rate, now_us);
                }
            }
            MavMessage::TIMESYNC(t) => {
                if t.tc1 == 0 {
                    let mut answer = t.clone();
                    answer.tc1 = (now_us as i64).saturating_mul(1000);
                    answer.ts1 = t.ts1;
                    answer.target_system = header.system_id.min(255) as u8;
                    answer.target_component = header.component_id;
                    out.push(Outgoing {
                        dest: reply,
                        msg: MavMessage::TIMESYNC(answer),
                    });
                }
            }
            MavMessage::PING(p) => {
                // A request has target 0/0; a reply names its requester (which is not us).
                if p.target_system == 0 && p.target_component == 0 {
                    out.push(Outgoing {
                        dest: reply,
                        msg: MavMessage::PING(dialect::PING_DATA {
                            time_usec: p.time_usec,
                            seq: p.seq,
                            target_system: header.system_id.min(255) as u8,
                            target_component: header.component_id,
                        }),
                    });
                }
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
                if let Some(nak) = commands::ftp_nak(f, header) {
                    out.push(Outgoing {
                        dest: reply,
                        msg: MavMessage::FILE_TRANSFER_PROTOCOL(nak),
                    });
                }
            }
            other if self.logs.handle(from, other, self.armed, now_us, out) => {}
            other if self.handle_control_message(origin, header, other, now_us, out) => {}
            other => {
                let fence_before = self.missions.fence_generation();
                self.missions
                    .set_fence_locked(self.control.selector.request().is_auto());
                self.missions
                    .handle(from, header, other, now_us, out, &self.config);
                if self.missions.fence_generation() != fence_before {
                    self.fence_check(now_us);
                }
            }
        }
        self.next_poll_us = self
            .next_poll_us
            .min(self.missions.next_deadline_us())
            .min(self.logs.next_deadline_us());
    }

    /// Take in the latest snapshot of the aircraft (once per head frame). The head-driven
    /// streams that are due go out on the next [`Vehicle::poll`], which the caller should
    /// make right away ([`Vehicle::next_poll_us`] is 0 after this).
    pub fn update_state(&mut self, state: &VehicleState) {
        self.update_state_at(state, state.t_us);
    }

    /// [`Vehicle::update_state`] at `now_us` on the vehicle's own clock (the selector's
    /// timeouts run on it).
    pub fn update_state_at(&mut self, state: &VehicleState, now_us: u64) {
        self.control_on_state(state, now_us);
        self.calibration_on_state(state);
        if self.home.is_none()
            && matches!(
                state.gps.fix,
                crate::state::GpsFixType::Fix3d | crate::state::GpsFixType::Dgps
            )
            && state.sensors_ok.has(links::frame::SensorBits::GPS)
            && telemetry::on_globe(state.gps.lat_deg, state.gps.lon_deg, state.gps.alt_msl_m)
        {
            // (A working receiver's fix on the globe: home is what the geofence's ceiling and
            // radius are from.)
            let home = telemetry::Home::from_state(state);
            self.pending_text
                .push((dialect::MavSeverity::MAV_SEVERITY_INFO, home.announcement()));
            self.home = Some(home);
            // Send the text on the very next poll.
            self.next_poll_us = 0;
        }
        // After home (the first fix sets it): the ceiling and radius are from it. The
        // selector evaluates on the poll that follows.
        self.fence_on_state(state, now_us);
        self.head_link_up = state.link.connected;
        self.act_battery_seen |= state.act_battery.voltage_v > 0.0;
        let was_rejected = self
            .state
            .as_ref()
            .is_some_and(|s| s.attitude.compass_rejected);
        match (was_rejected, state.attitude.compass_rejected) {
            (false, true) => self.pending_text.push((
                dialect::MavSeverity::MAV_SEVERITY_WARNING,
                COMPASS_REJECTED.into(),
            )),
            (true, false) => self.pending_text.push((
                dialect::MavSeverity::MAV_SEVERITY_INFO,
                COMPASS_ACCEPTED.into(),
            )),
            _ => {}
        }
        self.state = Some(*state);
        self.last_state_us = Some(now_us);
        // Head-driven streams go out on the next poll (the app polls right after this).
        self.fresh_state = true;
        self.next_poll_us = 0;
    }

    /// While disarmed, tell every client a failing pre-arm check (QGroundControl lists them
    /// under "Not Ready"): a new one at once (at most once a second; one that follows sooner
    /// is told when the second is up), the same one again every [`PREARM_REPEAT_US`], and one
    /// that comes back after the checks passed as a new one. Called from every poll (one
    /// follows each head frame, and they go on with the head link down); nothing before the
    /// first head frame (SYS_STATUS shows every sensor unhealthy then).
    fn announce_prearm(&mut self, now_us: u64) {
        if self.armed || self.state.is_none() {
            return;
        }
        let Some(why) = self.prearm_failure() else {
            // Passing: forget the reason (a failure that returns is news), keep the time.
            if let Some((told, _)) = &mut self.prearm_told {
                *told = "";
            }
            return;
        };
        let due = match self.prearm_told {
            None => true,
            Some((told, at_us)) => {
                let since = now_us.saturating_sub(at_us);
                since >= PREARM_REPEAT_US || (told != why && since >= 1_000_000)
            }
        };
        if due {
            self.prearm_told = Some((why, now_us));
            self.pending_text
                .push((dialect::MavSeverity::MAV_SEVERITY_WARNING, why.to_owned()));
        }
    }

    /// Announce a head-side event to every endpoint (STATUSTEXT).
    pub fn on_head_event(&mut self, event: &VehicleEvent, out: &mut Vec<Outgoing>) {
        use dialect::MavSeverity as S;
        let (severity, text) = match event {
            VehicleEvent::HeadLinkUp { describe } => {
                self.head_link_up = true;
                (S::MAV_SEVERITY_INFO, format!("Head link up: {describe}"))
            }
            VehicleEvent::HeadLinkLost { reason } => {
                self.head_link_up = false;
                (
                    S::MAV_SEVERITY_CRITICAL,
                    format!("Head link lost: {reason}"),
                )
            }
            VehicleEvent::Notice { severity, text } => (*severity, text.clone()),
        };
        out.extend(self.statustext_to(Dest::All, severity, &text));
    }

    /// Send what is due at `now_us`: heartbeats (1 Hz), every stream per endpoint, pending
    /// texts, and mission upload retries.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<Outgoing>) {
        self.announce_prearm(now_us);
        self.calibration_poll(now_us, out);
        let mut pending = std::mem::take(&mut self.pending_text);
        for (severity, text) in pending.drain(..) {
            out.extend(self.statustext_to(Dest::All, severity, &text));
        }
        // Keep the buffer (and its capacity) for the next texts.
        self.pending_text = pending;
        self.missions.poll(now_us, out);
        self.logs.poll(now_us, self.armed, out);
        self.control_poll(now_us, out);

        let all_count = self.endpoints.len();
        // Heartbeats.
        let mut due_count = 0;
        for ep in self.endpoints.values_mut() {
            due_count += usize::from(ep.schedule.heartbeat_due(now_us));
        }
        if due_count > 0 {
            let hb = self.heartbeat();
            self.emit(
                due_count == all_count,
                out,
                hb,
                None,
                |s, now| s.take_heartbeat(now),
                now_us,
            );
        }
        // Streams: head-driven ones only when a frame came in since the last poll.
        let fresh = std::mem::take(&mut self.fresh_state);
        for id in StreamId::ALL {
            if id.follows_head() && !fresh {
                continue;
            }
            let mut due_count = 0;
            for ep in self.endpoints.values() {
                due_count += usize::from(ep.schedule.is_due(id, &self.rates, now_us));
            }
            if due_count == 0 {
                continue;
            }
            let Some(msg) = self.stream_message(id, now_us) else {
                // Nothing to send yet (e.g. no home): keep the schedule moving.
                let rates = self.rates;
                for ep in self.endpoints.values_mut() {
                    ep.schedule.take_due(id, &rates, now_us);
                }
                continue;
            };
            // BATTERY_STATUS reports the actuation battery beside the processing one.
            let second = match id {
                StreamId::BatteryStatus => self.actuation_battery_status(now_us),
                // FENCE_STATUS beside SYS_STATUS, as ArduPilot sends it.
                StreamId::SysStatus => self.fence_status(),
                _ => None,
            };
            let rates = self.rates;
            self.emit(
                due_count == all_count,
                out,
                msg,
                second,
                |s, now| s.take_due(id, &rates, now),
                now_us,
            );
        }
        let control = self.control_deadline_us();
        let clock_driven = self
            .endpoints
            .values()
            .map(|e| e.schedule.next_due())
            .fold(control.stats_us, u64::min);
        // While head frames arrive, every frame polls the vehicle anyway: the clock-driven
        // messages (heartbeats, SYS_STATUS, statistics, …) then go out with the first frame
        // at or after their time, at most a frame late, instead of waking the gateway
        // between frames. If the frames stop, the timer is at most CLOCK_SLACK_US late once.
        // Selector timeouts and the mission protocol's are never postponed.
        let streaming = self
            .last_state_us
            .is_some_and(|t| now_us.saturating_sub(t) < STREAMING_GAP_US);
        let slack = if streaming { CLOCK_SLACK_US } else { 0 };
        self.next_poll_us = clock_driven
            .saturating_add(slack)
            .min(self.missions.next_deadline_us())
            .min(self.logs.next_deadline_us())
            .min(control.selector_us)
            .min(self.calibration.deadline_us().unwrap_or(u64::MAX))
            // Never further than a second ahead (no endpoints: nothing scheduled), so the
            // caller's timer stays in range.
            .min(now_us.saturating_add(streams::HEARTBEAT_INTERVAL_US));
        if !self.pending_text.is_empty() {
            self.next_poll_us = now_us;
        }
    }

    /// Send `msg` (and `second` right after it, the same stream's other instance) to every
    /// endpoint for which `take` says it is due: once to all if every endpoint is due, else
    /// once per due endpoint.
    fn emit(
        &mut self,
        all_due: bool,
        out: &mut Vec<Outgoing>,
        msg: MavMessage,
        second: Option<MavMessage>,
        mut take: impl FnMut(&mut streams::EndpointSchedule, u64) -> bool,
        now_us: u64,
    ) {
        if all_due {
            for ep in self.endpoints.values_mut() {
                take(&mut ep.schedule, now_us);
            }
            out.push(Outgoing {
                dest: Dest::All,
                msg,
            });
            if let Some(msg) = second {
                out.push(Outgoing {
                    dest: Dest::All,
                    msg,
                });
            }
        } else {
            for (&id, ep) in self.endpoints.iter_mut() {
                if take(&mut ep.schedule, now_us) {
                    for msg in std::iter::once(&msg).chain(&second) {
                        out.push(Outgoing {
                            dest: Dest::Only(id),
                            msg: msg.clone(),
                        });
                    }
                }
            }
        }
    }

    /// When [`Vehicle::poll`] next has something to send, µs: at most a second after the
    /// last poll, 0 (= now) after [`Vehicle::update_state`] or a new endpoint.
    pub fn next_poll_us(&self) -> u64 {
        self.next_poll_us
    }

    /// What to ask the head for: the selector's mode and the actuator outputs (outputs 1–4
    /// only while Auto is requested).
    pub fn head_request(&self) -> VehicleRequest {
        self.control_head_request()
    }

    /// The HEARTBEAT as of now.
    pub fn heartbeat(&self) -> MavMessage {
        use dialect::MavModeFlag as F;
        let auto = self.reported_mode() == modes::FlightMode::Auto;
        let mut base_mode = F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        base_mode |= if auto {
            F::MAV_MODE_FLAG_AUTO_ENABLED | F::MAV_MODE_FLAG_STABILIZE_ENABLED
        } else {
            F::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        };
        if self.armed {
            base_mode |= F::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let system_status = if self.state.is_none() {
            dialect::MavState::MAV_STATE_BOOT
        } else if !self.head_link_up {
            dialect::MavState::MAV_STATE_CRITICAL
        } else if self.armed {
            dialect::MavState::MAV_STATE_ACTIVE
        } else {
            dialect::MavState::MAV_STATE_STANDBY
        };
        MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: self.custom_mode(),
            mavtype: dialect::MavType::MAV_TYPE_FIXED_WING,
            autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_GENERIC,
            base_mode,
            system_status,
            mavlink_version: 3,
        })
    }

    /// The message of stream `id` as of now (`None` if it has nothing to say yet).
    pub fn stream_message(&self, id: StreamId, now_us: u64) -> Option<MavMessage> {
        telemetry::build(id, &self.telemetry_context(now_us))
    }

    /// BATTERY_STATUS of the actuation battery (id 1), sent after the processing battery's
    /// (the stream's own message); `None` while no actuation battery has been seen.
    pub(super) fn actuation_battery_status(&self, now_us: u64) -> Option<MavMessage> {
        telemetry::battery_status(
            &self.telemetry_context(now_us),
            telemetry::BatteryId::Actuation,
        )
    }

    /// What the telemetry builders read, as of now.
    fn telemetry_context(&self, now_us: u64) -> telemetry::Context<'_> {
        telemetry::Context {
            state: self.state.as_ref(),
            home: self.home.as_ref(),
            armed: self.armed,
            head_link_up: self.head_link_up,
            now_us,
            batt_v_empty: self.derived.batt_v_empty,
            arming_check: self.derived.arming_check,
            batt_v_full: self.derived.batt_v_full,
            throttle_channel: self.derived.throttle_channel,
            throttle_range_us: self.derived.throttle_range_us,
            mission_current: self.missions.current(),
            mission_count: self.missions.items(mission::MissionKind::Mission).len() as u16,
            control: self.control_status(now_us),
            act_battery_seen: self.act_battery_seen,
            fence: self.fence_bits(),
        }
    }

    fn set_endpoint_rate(
        &mut self,
        endpoint: EndpointId,
        id: StreamId,
        rate: streams::RateOverride,
        now_us: u64,
    ) {
        if let Some(ep) = self.endpoints.get_mut(&endpoint) {
            ep.schedule.set_override(id, rate, &self.rates, now_us);
            self.next_poll_us = self.next_poll_us.min(ep.schedule.next_due());
        }
    }

    fn param_value(&self, index: usize) -> MavMessage {
        let p = self.params.get(index).expect("index below count");
        MavMessage::PARAM_VALUE(dialect::PARAM_VALUE_DATA {
            param_value: p.value,
            param_count: self.params.count() as u16,
            param_index: index as u16,
            param_id: p.name.into(),
            param_type: dialect::MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    /// Every parameter back to its default, as PARAM_SETs would put it there (each change
    /// applied, stored and told to every client); the number changed.
    fn reset_params(&mut self, now_us: u64, out: &mut Vec<Outgoing>) -> usize {
        let mut changed = 0;
        for i in 0..self.params.count() {
            let Some(p) = self.params.get(i).cloned() else {
                continue;
            };
            if p.value.to_bits() == p.default.to_bits() {
                continue;
            }
            let set = dialect::PARAM_SET_DATA {
                param_value: p.default,
                target_system: self.config.system_id,
                target_component: self.config.component_id,
                param_id: p.name.into(),
                param_type: dialect::MavParamType::MAV_PARAM_TYPE_REAL32,
            };
            self.handle_param_set(&set, Dest::All, None, now_us, out);
            // Counted only if it took (a calibration parameter is held while moving).
            if self.params.value(p.name).map(f32::to_bits) == Some(p.default.to_bits()) {
                changed += 1;
            }
        }
        changed
    }

    /// A PARAM_SET, answered to `reply`; a set that is not applied is also told to the
    /// sender `to` (if a client sent it) in a PARAM_ERROR.
    fn handle_param_set(
        &mut self,
        s: &dialect::PARAM_SET_DATA,
        reply: Dest,
        to: Option<&MavHeader>,
        now_us: u64,
        out: &mut Vec<Outgoing>,
    ) {
        let name = param_name(&s.param_id);
        let refuse = |error, out: &mut Vec<Outgoing>| {
            if let Some(h) = to {
                out.push(Outgoing {
                    dest: reply,
                    msg: param_error(h, &s.param_id, -1, error),
                });
            }
        };
        let auto = self.control.selector.request().is_auto();
        // Locked in Auto:
        // - THR_CHAN and the throttle's limits: the gateway drives the throttle, at its
        //   minimum while disarmed, so a new channel or limit would move a motor at once, at
        //   any client's word (disarmed, not even slewed). A pair set with the maximum under
        //   the minimum is swapped ([`actuators::Limits`]): either may be the minimum in force.
        // - ACT_SLEW: the slew limit is what keeps a limit changed in flight, or a jump in a
        //   controller's commands, from moving a surface at once.
        // - The selector's bounds: they hand the aircraft back to the pilot when a link dies
        //   (a 60 s client timeout set in flight would keep a dead script in control for a
        //   minute).
        // - The geofence's: in Auto it is what hands the aircraft back to the pilot, and the
        //   client flying it must not lift it (nor its fence list, nor home: see
        //   `Missions::set_fence_locked` and MAV_CMD_DO_SET_HOME).
        // All take effect from Manual (where the pilot's receiver drives outputs 1-4), for the
        // next Auto.
        let (thr_min, thr_max) = params::actuator_range_names(self.derived.throttle_channel);
        let locked_in_auto = [
            params::THR_CHAN,
            thr_min,
            thr_max,
            control::ACT_SLEW,
            params::SEL_HB_CYCLES,
            params::SEL_GCS_TMO_S,
            params::FENCE_ENABLE,
            params::FENCE_ACTION,
            params::FENCE_ALT_MAX,
            params::FENCE_RADIUS,
        ]
        .contains(&name);
        let locked = if name == params::THR_CHAN && self.armed {
            // Armed, the throttle stays where it is: moving it would leave the motor's output
            // unheld at the next disarm and hand a surface the throttle's treatment.
            Some(THR_CHAN_ARMED.to_owned())
        } else if let Some(why) = params::is_calibration(name)
            .then(|| self.calibration_blocked(name == params::ARSPD_OFFSET))
            .flatten()
        {
            // A new gyro offset restarts the attitude filter, a new airspeed offset or trim
            // moves what the ground stations see at once: disarmed, still, not flying.
            Some(format!("{name} not changed: {why}"))
        } else if locked_in_auto && auto {
            Some(not_changed_in_auto(name))
        } else {
            None
        };
        if let Some(why) = locked.filter(|_| self.params.value(name) != Some(s.param_value)) {
            tracing::info!("{why}");
            out.extend(self.statustext_to(reply, dialect::MavSeverity::MAV_SEVERITY_WARNING, &why));
            if let Some(index) = self.params.index_of(name) {
                out.push(Outgoing {
                    dest: Dest::All,
                    msg: self.param_value(index),
                });
            }
            refuse(
                dialect::MavParamError::MAV_PARAM_ERROR_PERMISSION_DENIED,
                out,
            );
            return;
        }
        // Compared as numbers, as the lock above compares them (-0 is 0).
        let before = self.params.value(name);
        match self.params.set(name, s.param_value) {
            Ok(index) => {
                // Only a change: the same value written again (a script re-sending what it
                // read) restarts nothing and cancels nothing.
                if params::is_calibration(name) && before != Some(s.param_value) {
                    self.sensor_offsets_changed(params::INS_GYROFFS.contains(&name), out);
                }
                self.derived = Derived::from_params(&self.params);
                if name.starts_with("FENCE_") {
                    // Checked now: an Auto request that follows sees the new limits.
                    self.fence_check(now_us);
                }
                self.control_params_changed();
                self.apply_arming();
                // Each changes its own bound only: the other keeps its value, whether it came
                // from the parameter or from `[selector]`.
                if name == params::SEL_HB_CYCLES || name == params::SEL_GCS_TMO_S {
                    let mut c = self.control.selector.config().clone();
                    let v = self.params.value(name).unwrap_or(s.param_value);
                    apply_selector_param(&mut c, name, v);
                    if let Err(e) = self.control.selector.set_config(c) {
                        tracing::warn!("{e}");
                    }
                }
                if let Some(id) = StreamId::ALL.into_iter().find(|id| id.param_name() == name) {
                    self.rates.set(id, s.param_value);
                    for ep in self.endpoints.values_mut() {
                        ep.schedule.rephase(id, &self.rates, now_us);
                    }
                    self.next_poll_us = self.next_poll_us.min(now_us);
                }
                if let Err(e) = self.params.save() {
                    tracing::error!("{e}");
                    out.extend(self.statustext_to(
                        Dest::All,
                        dialect::MavSeverity::MAV_SEVERITY_ERROR,
                        "Parameter file write failed",
                    ));
                }
                // Every endpoint hears of the change (the spec: the value is broadcast).
                out.push(Outgoing {
                    dest: Dest::All,
                    msg: self.param_value(index),
                });
            }
            Err(params::ParamSetError::OutOfRange {
                name,
                value,
                min,
                max,
            }) => {
                // Not applied: echo the current value so the client sees it did not take,
                // and say why to the asker.
                if let Some(index) = self.params.index_of(name) {
                    out.push(Outgoing {
                        dest: Dest::All,
                        msg: self.param_value(index),
                    });
                }
                out.extend(self.statustext_to(
                    reply,
                    dialect::MavSeverity::MAV_SEVERITY_WARNING,
                    &format!(
                        "{name} not set: {} is outside [{min}, {max}]",
                        short_number(value)
                    ),
                ));
                refuse(
                    dialect::MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
                    out,
                );
            }
            Err(params::ParamSetError::Unknown(_)) => {
                // As for a read: a broadcast set may be another component's.
                if self.addressed_to_us(s.target_system, s.target_component) {
                    refuse(dialect::MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST, out);
                }
            }
        }
    }

    /// `text` for `dest`: one STATUSTEXT, or chunks with a fresh id if it is longer than 50
    /// bytes ([`telemetry::statustext_chunks`]).
    fn statustext_to(
        &self,
        dest: Dest,
        severity: dialect::MavSeverity,
        text: &str,
    ) -> impl Iterator<Item = Outgoing> + use<> {
        let id = if text.len() > telemetry::STATUSTEXT_LEN {
            // Ids 1..=65535 in turn (0 means "not chunked").
            let id = self.text_id.get() % u16::MAX + 1;
            self.text_id.set(id);
            id
        } else {
            0
        };
        telemetry::statustext_chunks(severity, text, id)
            .into_iter()
            .map(move |msg| Outgoing { dest, msg })
    }

    fn handle_command(
        &mut self,
        from: Origin,
        header: &MavHeader,
        cmd: &commands::Command,
        now_us: u64,
        out: &mut Vec<Outgoing>,
    ) {
        commands::handle(self, from, header, cmd, now_us, out);
    }
}

impl VehicleConfig {
    /// What is legal but will puzzle the ground stations: a `component_id` other than 1
    /// (MAV_COMP_ID_AUTOPILOT1), where MAVSDK's `first_autopilot()` and QGroundControl look
    /// for the vehicle.
    pub fn ids_warning(&self) -> Option<String> {
        (self.component_id != 1).then(|| {
            format!(
                "vehicle.component_id = {}: ground stations look for the autopilot at component \
                 1 (MAVSDK's first_autopilot() will not find this vehicle)",
                self.component_id
            )
        })
    }
}

/// PARAM_ERROR for the client `to` about `param_id` / `param_index` (as it asked): the
/// parameter protocol's answer to a read or set that cannot be done, where an older vehicle
/// would stay silent and leave the client to time out.
fn param_error(
    to: &MavHeader,
    param_id: &mavlink::types::CharArray<16>,
    param_index: i16,
    error: dialect::MavParamError,
) -> MavMessage {
    MavMessage::PARAM_ERROR(dialect::PARAM_ERROR_DATA {
        param_index,
        target_system: to.system_id.min(255) as u8,
        target_component: to.component_id,
        param_id: *param_id,
        error,
    })
}

/// `x` for a text: as it is while short, in exponent form when large (an f32 of 3.4e38
/// would otherwise take 39 digits).
fn short_number(x: f32) -> String {
    if x.abs() < 1e7 {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// A parameter name from a 16-byte MAVLink id (NUL-terminated unless 16 long).
fn param_name(id: &mavlink::types::CharArray<16>) -> &str {
    id.to_str().unwrap_or("")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_from_toml_keeps_defaults_and_rejects_unknown_keys() {
        let c: VehicleConfig = toml::from_str(
            "system_id = 3\nparams_path = \"/tmp/p.params\"\n[streams]\nattitude = 25.0\n",
        )
        .unwrap();
        assert_eq!(c.system_id, 3);
        assert_eq!(c.component_id, 1);
        assert_eq!(c.stream_rates_hz.attitude, 25.0);
        assert_eq!(c.stream_rates_hz.gps_raw_int, 5.0);
        assert_eq!(
            c.params_path.as_deref(),
            Some(std::path::Path::new("/tmp/p.params"))
        );
        let err = toml::from_str::<VehicleConfig>("[streams]\nattitud = 1.0\n").unwrap_err();
        assert!(err.to_string().contains("attitud"), "{err}");
    }

    #[test]
    fn a_component_id_other_than_the_autopilots_is_warned_about() {
        let mut c = VehicleConfig::default();
        assert_eq!(c.ids_warning(), None);
        c.component_id = 2;
        let w = c.ids_warning().unwrap();
        assert!(
            w.contains("component_id = 2") && w.contains("first_autopilot"),
            "{w}"
        );
    }

    #[test]
    fn bad_stream_rates_name_their_key() {
        for hz in [-1.0, 51.0, f32::NAN] {
            let mut config = VehicleConfig::default();
            config.stream_rates_hz.vfr_hud = hz;
            let err = Vehicle::new(config).unwrap_err();
            assert!(matches!(
                err,
                VehicleError::InvalidRate { key: "vfr_hud", .. }
            ));
            assert!(err.to_string().contains("vehicle.streams.vfr_hud"), "{err}");
        }
        // Every key is the serde name.
        for id in StreamId::ALL {
            let text = format!("[streams]\n{} = 2.5\n", id.config_key());
            let c: VehicleConfig = toml::from_str(&text).unwrap();
            assert_eq!(c.stream_rates_hz.get(id), 2.5, "{id:?}");
        }
    }

    #[test]
    fn stream_groups_cover_every_stream() {
        for id in StreamId::ALL {
            let in_group = [1u8, 2, 3, 6, 10, 11, 12]
                .iter()
                .any(|&g| StreamId::group(g).contains(&id));
            assert!(in_group, "{id:?} is in no REQUEST_DATA_STREAM group");
            assert_eq!(StreamId::from_message_id(id.message_id()), Some(id));
            assert_eq!(StreamId::ALL[id.index()], id);
        }
    }
}
