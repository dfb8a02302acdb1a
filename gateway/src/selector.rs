//! The gateway's software gate in front of the head's hardware selector.
//!
//! The head's selector is Table 3.3 in hardware: Auto only while the DSP heartbeat lives and
//! the safety pilot's switch asks for Auto. The gateway adds a gate of its own in front of it:
//! it asks the head for Auto only while **every** gate is open, and asks for Manual at once
//! when any closes:
//!
//! | gate | open while |
//! |---|---|
//! | (a) [`Gate::HeadHeartbeat`] | head frames arrive and the DSP heartbeat counter moved within `head_heartbeat_cycles` cycles |
//! | (b) [`Gate::RcSwitch`] | the pilot's switch reads Auto (the head's own reading, or an RC input with threshold and hysteresis) |
//! | (b) [`Gate::RcSignal`] | the RC receiver's signal is present |
//! | (c) [`Gate::ControllerHeartbeat`] | the controlling client (ground station or companion) sent a HEARTBEAT within `controller_timeout_ms` |
//! | (d) [`Gate::Attitude`] | the attitude estimate is healthy |
//! | (f) [`Gate::Fence`] | the geofence, when enabled, is not breached and has a position to check |
//!
//! In Auto two more checks run: [`Gate::ActuatorCommands`], an actuator command within
//! `actuator_timeout_ms`; when it times out the configured failsafe applies
//! ([`ActuatorFailsafe`]: Manual by default, or Auto with every output at its trim and the
//! throttle at its minimum). And (e) [`Gate::HeadAuto`]: the head reports Auto, not Manual
//! for more than `head_heartbeat_cycles` of its cycles (at least [`HEAD_AUTO_FRAMES`]).
//!
//! Pure logic: no tokio, no clock. Observations come in with the time they were made
//! (`now_us`, µs on the caller's monotonic clock); [`Selector::evaluate`] says what to ask the
//! head for and why. A Manual request is always obeyed; an Auto request is refused with the
//! gates that are closed; Auto that loses a gate falls back to Manual and stays there until
//! Auto is asked for again.

use serde::Deserialize;

/// One 50 Hz head cycle, µs.
pub const CYCLE_US: u64 = 20_000;

/// Where gate (b) reads the pilot's switch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SwitchSide {
    /// Pulses above the threshold mean Auto.
    #[default]
    High,
    /// Pulses below the threshold mean Auto.
    Low,
}

/// What the actuator-command timeout does in Auto.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActuatorFailsafe {
    /// Fall back to Manual (the safety pilot flies).
    #[default]
    Manual,
    /// Stay in Auto with every commanded output at its trim (`ACTn_TRIM`), the throttle
    /// (`THR_CHAN`) at its minimum.
    Trim,
}

/// `[selector]` in the gateway config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectorConfig {
    /// Gate (a): the DSP heartbeat counter must move within this many cycles (20 ms each).
    pub head_heartbeat_cycles: u32,
    /// Gate (b): 0 = the head's own reading of the switch (what its selector hardware sees);
    /// 1–4 = RC input n, read against `rc_switch_threshold_us`.
    pub rc_switch_channel: u8,
    /// Gate (b): the switch threshold, µs.
    pub rc_switch_threshold_us: u16,
    /// Gate (b): the hysteresis band around the threshold, µs (total width): the switch reads
    /// Auto beyond threshold + hysteresis/2, Manual beyond threshold − hysteresis/2, and keeps
    /// its last reading in between.
    pub rc_switch_hysteresis_us: u16,
    /// Gate (b): which side of the threshold is Auto.
    pub rc_switch_auto: SwitchSide,
    /// Gate (c): the controlling client's HEARTBEAT must be younger than this, ms.
    pub controller_timeout_ms: u32,
    /// In Auto: an actuator command must arrive within this, ms (0 = no timeout).
    pub actuator_timeout_ms: u32,
    /// In Auto: what the actuator timeout does.
    pub actuator_failsafe: ActuatorFailsafe,
}

impl Default for SelectorConfig {
    fn default() -> Self {
        SelectorConfig {
            head_heartbeat_cycles: 5,
            rc_switch_channel: 0,
            rc_switch_threshold_us: 1500,
            rc_switch_hysteresis_us: 100,
            rc_switch_auto: SwitchSide::High,
            controller_timeout_ms: 3000,
            actuator_timeout_ms: 500,
            actuator_failsafe: ActuatorFailsafe::Manual,
        }
    }
}

/// A [`SelectorConfig`] that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SelectorConfigError {
    /// A value out of range; the message names the key and the range.
    #[error("selector.{key} = {value}: expected {expected}")]
    OutOfRange {
        /// The key under `[selector]`.
        key: &'static str,
        /// The configured value.
        value: u64,
        /// The valid range.
        expected: &'static str,
    },
}

impl SelectorConfig {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`SelectorConfigError::OutOfRange`] naming the key.
    pub fn validate(&self) -> Result<(), SelectorConfigError> {
        let checks: [(
            &'static str,
            u64,
            std::ops::RangeInclusive<u64>,
            &'static str,
        ); 6] = [
            (
                "head_heartbeat_cycles",
                self.head_heartbeat_cycles.into(),
                1..=250,
                "1–250 cycles",
            ),
            (
                "rc_switch_channel",
                self.rc_switch_channel.into(),
                0..=4,
                "0 (the head's reading) or an RC input 1–4",
            ),
            (
                "rc_switch_threshold_us",
                self.rc_switch_threshold_us.into(),
                800..=2200,
                "800–2200 µs",
            ),
            (
                "rc_switch_hysteresis_us",
                self.rc_switch_hysteresis_us.into(),
                0..=400,
                "0–400 µs",
            ),
            (
                "controller_timeout_ms",
                self.controller_timeout_ms.into(),
                100..=60_000,
                "100–60000 ms",
            ),
            (
                "actuator_timeout_ms",
                self.actuator_timeout_ms.into(),
                0..=60_000,
                "0 (off) – 60000 ms",
            ),
        ];
        for (key, value, range, expected) in checks {
            if !range.contains(&value) {
                return Err(SelectorConfigError::OutOfRange {
                    key,
                    value,
                    expected,
                });
            }
        }
        Ok(())
    }
}

/// One gate of the selector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Gate {
    /// (a) Head frames arrive and the DSP heartbeat moves.
    HeadHeartbeat,
    /// (b) The pilot's switch reads Auto.
    RcSwitch,
    /// (b) The RC receiver's signal is present.
    RcSignal,
    /// (c) The controlling client's heartbeat is fresh.
    ControllerHeartbeat,
    /// (d) The attitude estimate is healthy.
    Attitude,
    /// In Auto only: actuator commands keep arriving.
    ActuatorCommands,
    /// (e) In Auto only: the head reports Auto. Frames saying Manual for more than
    /// `head_heartbeat_cycles` (at least [`HEAD_AUTO_FRAMES`]) of its cycles in a row, counted
    /// by its DSP counter (so frames read together after a stall count for every cycle they
    /// span, and a stalled DSP, gate (a)'s, for none), mean its hardware left Auto, or never
    /// entered it (a lost downlink, a stalled gateway, its own switch line, a protocol
    /// mismatch): the safety pilot has the aircraft, and Auto must not come back by itself
    /// when the downlink does.
    HeadAuto,
    /// (f) The geofence (when enabled, and set to act) is not breached, and there is a
    /// position to check it with ([`crate::vehicle::fence`]).
    Fence,
}

/// The head frames in a row that may report Manual while Auto is asked for before
/// [`Gate::HeadAuto`] closes: the gate (a) bound (`head_heartbeat_cycles`), at least this.
pub const HEAD_AUTO_FRAMES: u32 = 3;

impl Gate {
    /// The gates an Auto request needs open (not [`Gate::ActuatorCommands`], which only
    /// runs once Auto is in effect).
    pub const ENTRY: [Gate; 6] = [
        Gate::HeadHeartbeat,
        Gate::RcSwitch,
        Gate::RcSignal,
        Gate::ControllerHeartbeat,
        Gate::Attitude,
        Gate::Fence,
    ];

    /// A short name for STATUSTEXT (with the reason, at most 50 characters).
    pub fn describe(self) -> &'static str {
        match self {
            Gate::HeadHeartbeat => "head heartbeat lost",
            Gate::RcSwitch => "RC switch in MANUAL",
            Gate::RcSignal => "RC signal lost",
            Gate::ControllerHeartbeat => "no GCS/controller heartbeat",
            Gate::Attitude => "attitude unhealthy",
            Gate::ActuatorCommands => "actuator commands timed out",
            Gate::HeadAuto => "head not in AUTO",
            Gate::Fence => "geofence (breach or no position)",
        }
    }

    fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

impl std::fmt::Display for Gate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.describe())
    }
}

/// A set of gates (the closed ones, usually).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GateSet(u8);

impl GateSet {
    /// No gate.
    pub const EMPTY: GateSet = GateSet(0);

    /// Whether `gate` is in the set.
    pub fn contains(self, gate: Gate) -> bool {
        self.0 & gate.bit() != 0
    }

    /// Adds `gate`.
    pub fn insert(&mut self, gate: Gate) {
        self.0 |= gate.bit();
    }

    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The gates in the set, in [`Gate`] order.
    pub fn iter(self) -> impl Iterator<Item = Gate> {
        [
            Gate::HeadHeartbeat,
            Gate::RcSwitch,
            Gate::RcSignal,
            Gate::ControllerHeartbeat,
            Gate::Attitude,
            Gate::ActuatorCommands,
            Gate::HeadAuto,
            Gate::Fence,
        ]
        .into_iter()
        .filter(move |g| self.contains(*g))
    }

    /// The first gate in the set.
    pub fn first(self) -> Option<Gate> {
        self.iter().next()
    }

    /// The raw bits (bit n = the n-th [`Gate`]).
    pub fn bits(self) -> u8 {
        self.0
    }
}

impl std::fmt::Display for GateSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, g) in self.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            f.write_str(g.describe())?;
        }
        Ok(())
    }
}

/// What one head frame tells the selector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HeadObservation {
    /// The DSP software heartbeat counter of the frame.
    pub heartbeat: u8,
    /// The head's selector reads the pilot's switch in Manual (or no RC pulse on it).
    pub rc_switch_manual: bool,
    /// The RC receiver's signal is present.
    pub rc_present: bool,
    /// RC inputs 1–4, µs (`None` = no pulse).
    pub rc_in_us: [Option<u16>; 4],
    /// The attitude estimate is healthy.
    pub attitude_healthy: bool,
    /// The head's selector is in Auto (outputs 1–4 from the downlink).
    pub auto_active: bool,
}

/// The mode the gateway asks the head for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Request {
    /// Manual.
    #[default]
    Manual,
    /// Auto, every output commanded by the client.
    Auto,
    /// Auto, the actuator-command failsafe in effect: every commanded output at its trim.
    AutoTrim,
}

impl Request {
    /// Whether this asks the head for Auto.
    pub fn is_auto(self) -> bool {
        !matches!(self, Request::Manual)
    }
}

/// A change [`Selector::evaluate`] made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    /// Auto fell back to Manual: these gates closed.
    FellToManual {
        /// The closed gates.
        closed: GateSet,
    },
    /// The actuator-command failsafe put every output at its trim (Auto stays).
    TrimFailsafe,
    /// Actuator commands came back after [`Transition::TrimFailsafe`].
    CommandsBack,
}

/// What the selector decided at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decision {
    /// What to ask the head for.
    pub request: Request,
    /// The gates closed right now (an Auto request would be refused for these).
    pub closed: GateSet,
    /// What changed with this evaluation, if anything.
    pub transition: Option<Transition>,
}

/// An Auto request the selector refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("AUTO denied: {closed}")]
pub struct Refused {
    /// The gates that are closed.
    pub closed: GateSet,
}

/// The software gate.
#[derive(Debug, Clone)]
pub struct Selector {
    config: SelectorConfig,
    /// Last heartbeat counter seen and when it last changed (or was first seen).
    heartbeat: Option<(u8, u64)>,
    /// Last head frame, µs.
    last_frame_us: Option<u64>,
    head: HeadObservation,
    /// Gate (b) on an RC input: the latched switch reading (true = Auto).
    switch_auto: bool,
    controller_heartbeat_us: Option<u64>,
    last_actuator_us: Option<u64>,
    request: Request,
    /// Head frames in a row reporting Manual while Auto is asked for.
    frames_not_auto: u32,
    /// When Auto was last asked for (from Manual), µs.
    auto_since_us: u64,
    /// Gate (f): the geofence allows Auto (open until the vehicle says otherwise: with no
    /// fence there is nothing to breach).
    fence_allows: bool,
}

impl Selector {
    /// A selector in Manual.
    ///
    /// # Errors
    /// [`SelectorConfigError`] for a value out of range.
    pub fn new(config: SelectorConfig) -> Result<Self, SelectorConfigError> {
        config.validate()?;
        Ok(Selector {
            config,
            heartbeat: None,
            last_frame_us: None,
            head: HeadObservation::default(),
            switch_auto: false,
            controller_heartbeat_us: None,
            last_actuator_us: None,
            request: Request::Manual,
            frames_not_auto: 0,
            auto_since_us: 0,
            fence_allows: true,
        })
    }

    /// New settings (timeouts take effect at once; the mode stays).
    ///
    /// # Errors
    /// [`SelectorConfigError`] for a value out of range; the old settings stay.
    pub fn set_config(&mut self, config: SelectorConfig) -> Result<(), SelectorConfigError> {
        config.validate()?;
        self.config = config;
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &SelectorConfig {
        &self.config
    }

    /// What the selector asks the head for now (as of the last evaluation).
    pub fn request(&self) -> Request {
        self.request
    }

    /// A head frame arrived at `now_us`.
    pub fn on_head_frame(&mut self, obs: &HeadObservation, now_us: u64) {
        // A frame in Manual counts towards gate (e) for the DSP cycles since the last one
        // (several, for frames read together after a stall); none while the DSP is stalled
        // (its counter still), which is gate (a)'s, within its own bound.
        // No more cycles than the time since the last frame (or since Auto was asked for)
        // holds: a head reset or a repeated frame makes the counter jump, not the clock.
        let counted = self
            .heartbeat
            .map_or(1, |(hb, _)| u32::from(obs.heartbeat.wrapping_sub(hb)));
        let from_us = self
            .last_frame_us
            .map_or(now_us, |t| t.max(self.auto_since_us));
        let elapsed = now_us.saturating_sub(from_us) / CYCLE_US + 1;
        let cycles = counted.min(u32::try_from(elapsed).unwrap_or(u32::MAX));
        self.frames_not_auto = if !self.request.is_auto() || obs.auto_active {
            0
        } else {
            self.frames_not_auto.saturating_add(cycles)
        };
        match self.heartbeat {
            Some((hb, _)) if hb == obs.heartbeat => {}
            _ => self.heartbeat = Some((obs.heartbeat, now_us)),
        }
        self.last_frame_us = Some(now_us);
        self.head = *obs;
        if self.config.rc_switch_channel > 0 {
            let ch = usize::from(self.config.rc_switch_channel - 1);
            self.switch_auto = match obs.rc_in_us.get(ch).copied().flatten() {
                Some(us) => self.read_switch(us),
                // No pulse on the switch channel reads as Manual (as the hardware does).
                None => false,
            };
        }
    }

    fn read_switch(&self, us: u16) -> bool {
        let t = i32::from(self.config.rc_switch_threshold_us);
        let half = i32::from(self.config.rc_switch_hysteresis_us) / 2;
        let x = i32::from(us);
        let (auto_if, manual_if) = match self.config.rc_switch_auto {
            SwitchSide::High => (x > t + half, x < t - half),
            SwitchSide::Low => (x < t - half, x > t + half),
        };
        if auto_if {
            true
        } else if manual_if {
            false
        } else if half == 0 {
            // No band: exactly on the threshold is Manual.
            false
        } else {
            self.switch_auto
        }
    }

    /// Gate (f): whether the geofence allows Auto (the vehicle checks it on every head frame
    /// and whenever the fence or its parameters change).
    pub fn set_fence(&mut self, allows: bool) {
        self.fence_allows = allows;
    }

    /// Whether gate (f) is open (what [`Selector::set_fence`] last said).
    pub fn fence_allows(&self) -> bool {
        self.fence_allows
    }

    /// The controlling client's HEARTBEAT arrived at `now_us`.
    pub fn on_controller_heartbeat(&mut self, now_us: u64) {
        self.controller_heartbeat_us = Some(now_us);
    }

    /// Replaces when the controlling client's HEARTBEAT was last seen (`None` = never): the
    /// vehicle switches gate (c) to another client this way.
    pub fn set_controller_heartbeat(&mut self, at_us: Option<u64>) {
        self.controller_heartbeat_us = at_us;
    }

    /// An actuator command was accepted at `now_us`.
    pub fn on_actuator_command(&mut self, now_us: u64) {
        self.last_actuator_us = Some(now_us);
    }

    fn older_than(t: Option<u64>, now_us: u64, limit_us: u64) -> bool {
        t.is_none_or(|t| now_us.saturating_sub(t) > limit_us)
    }

    /// The gates closed at `now_us` (entry gates, plus the actuator check and (e) while in
    /// Auto).
    pub fn closed_gates(&self, now_us: u64) -> GateSet {
        let mut closed = GateSet::EMPTY;
        let hb_limit_us = u64::from(self.config.head_heartbeat_cycles) * CYCLE_US;
        if Self::older_than(self.heartbeat.map(|(_, t)| t), now_us, hb_limit_us)
            || Self::older_than(self.last_frame_us, now_us, hb_limit_us)
        {
            closed.insert(Gate::HeadHeartbeat);
        }
        let switch_auto = if self.config.rc_switch_channel == 0 {
            !self.head.rc_switch_manual
        } else {
            self.switch_auto
        };
        if !switch_auto {
            closed.insert(Gate::RcSwitch);
        }
        if !self.head.rc_present {
            closed.insert(Gate::RcSignal);
        }
        let controller_limit_us = u64::from(self.config.controller_timeout_ms) * 1000;
        if Self::older_than(self.controller_heartbeat_us, now_us, controller_limit_us) {
            closed.insert(Gate::ControllerHeartbeat);
        }
        if !self.head.attitude_healthy {
            closed.insert(Gate::Attitude);
        }
        if !self.fence_allows {
            closed.insert(Gate::Fence);
        }
        if self.request.is_auto() && self.actuators_timed_out(now_us) {
            closed.insert(Gate::ActuatorCommands);
        }
        let head_auto_frames = self.config.head_heartbeat_cycles.max(HEAD_AUTO_FRAMES);
        if self.request.is_auto() && self.frames_not_auto > head_auto_frames {
            closed.insert(Gate::HeadAuto);
        }
        closed
    }

    fn actuators_timed_out(&self, now_us: u64) -> bool {
        self.config.actuator_timeout_ms > 0
            && Self::older_than(
                self.last_actuator_us,
                now_us,
                u64::from(self.config.actuator_timeout_ms) * 1000,
            )
    }

    /// A client asks for `auto` (true) or Manual (false) at `now_us`.
    ///
    /// # Errors
    /// [`Refused`] with the closed gates when Auto is asked for while any gate is closed
    /// (the request stays as it was). Manual is never refused.
    pub fn request_mode(&mut self, auto: bool, now_us: u64) -> Result<Request, Refused> {
        if !auto {
            self.request = Request::Manual;
            return Ok(self.request);
        }
        let mut closed = self.closed_gates(now_us);
        // Asking for Auto is not itself late with actuator commands.
        closed = GateSet(closed.bits() & !Gate::ActuatorCommands.bit());
        if !closed.is_empty() {
            return Err(Refused { closed });
        }
        if !self.request.is_auto() {
            // The actuator timeout counts from the moment Auto is entered, and so do the
            // head's frames in Manual.
            self.last_actuator_us = Some(self.last_actuator_us.map_or(now_us, |t| t.max(now_us)));
            self.frames_not_auto = 0;
            self.auto_since_us = now_us;
            self.request = Request::Auto;
        }
        Ok(self.request)
    }

    /// Decides at `now_us`: in Auto, any closed entry gate means Manual at once; the actuator
    /// timeout applies the failsafe.
    pub fn evaluate(&mut self, now_us: u64) -> Decision {
        let closed = self.closed_gates(now_us);
        let entry_closed = GateSet(closed.bits() & !Gate::ActuatorCommands.bit());
        let mut transition = None;
        if self.request.is_auto() {
            let timed_out = closed.contains(Gate::ActuatorCommands);
            let failsafe_manual =
                timed_out && self.config.actuator_failsafe == ActuatorFailsafe::Manual;
            if !entry_closed.is_empty() || failsafe_manual {
                let mut why = entry_closed;
                if failsafe_manual {
                    why.insert(Gate::ActuatorCommands);
                }
                self.request = Request::Manual;
                transition = Some(Transition::FellToManual { closed: why });
            } else if timed_out && self.request == Request::Auto {
                self.request = Request::AutoTrim;
                transition = Some(Transition::TrimFailsafe);
            } else if !timed_out && self.request == Request::AutoTrim {
                self.request = Request::Auto;
                transition = Some(Transition::CommandsBack);
            }
        }
        Decision {
            request: self.request,
            closed,
            transition,
        }
    }

    /// When the next gate could close on its own (a timeout running out), µs: the caller
    /// should evaluate again by then. `None` in Manual.
    pub fn next_deadline_us(&self) -> Option<u64> {
        if !self.request.is_auto() {
            return None;
        }
        let hb = u64::from(self.config.head_heartbeat_cycles) * CYCLE_US;
        let actuators = if self.config.actuator_timeout_ms > 0 && self.request == Request::Auto {
            self.last_actuator_us
                .map(|t| t + u64::from(self.config.actuator_timeout_ms) * 1000 + 1)
        } else {
            None
        };
        [
            self.heartbeat.map(|(_, t)| t + hb + 1),
            self.last_frame_us.map(|t| t + hb + 1),
            self.controller_heartbeat_us
                .map(|t| t + u64::from(self.config.controller_timeout_ms) * 1000 + 1),
            actuators,
        ]
        .into_iter()
        .flatten()
        .min()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_is_checked_at_both_ends_of_its_range() {
        assert!(SelectorConfig::default().validate().is_ok());
        type Setter = fn(&mut SelectorConfig, u32);
        let cases: [(&str, Setter); 6] = [
            ("head_heartbeat_cycles", |c, v| c.head_heartbeat_cycles = v),
            ("rc_switch_channel", |c, v| c.rc_switch_channel = v as u8),
            ("rc_switch_threshold_us", |c, v| {
                c.rc_switch_threshold_us = v as u16
            }),
            ("rc_switch_hysteresis_us", |c, v| {
                c.rc_switch_hysteresis_us = v as u16
            }),
            ("controller_timeout_ms", |c, v| c.controller_timeout_ms = v),
            ("actuator_timeout_ms", |c, v| c.actuator_timeout_ms = v),
        ];
        let limits: [(u32, u32); 6] = [
            (1, 250),
            (0, 4),
            (800, 2200),
            (0, 400),
            (100, 60_000),
            (0, 60_000),
        ];
        for ((name, set), (lo, hi)) in cases.into_iter().zip(limits) {
            for (v, ok) in [(lo, true), (hi, true), (hi + 1, false)]
                .into_iter()
                .chain(lo.checked_sub(1).map(|v| (v, false)))
            {
                let mut c = SelectorConfig::default();
                set(&mut c, v);
                match c.validate() {
                    Ok(()) => assert!(ok, "{name} = {v} accepted"),
                    Err(SelectorConfigError::OutOfRange { key, value, .. }) => {
                        assert!(!ok, "{name} = {v} refused");
                        assert_eq!((key, value), (name, u64::from(v)));
                    }
                }
            }
        }
    }

    const GOOD: HeadObservation = HeadObservation {
        heartbeat: 0,
        rc_switch_manual: false,
        rc_present: true,
        rc_in_us: [Some(1500); 4],
        attitude_healthy: true,
        auto_active: true,
    };

    /// A selector fed for a second of good 50 Hz frames and controller heartbeats; returns
    /// it and the time.
    fn running(config: SelectorConfig) -> (Selector, u64, u8) {
        let mut s = Selector::new(config).unwrap();
        let mut t = 0;
        let mut hb = 0u8;
        for _ in 0..50 {
            hb = hb.wrapping_add(1);
            s.on_head_frame(
                &HeadObservation {
                    heartbeat: hb,
                    ..GOOD
                },
                t,
            );
            if t % 1_000_000 == 0 {
                s.on_controller_heartbeat(t);
            }
            t += CYCLE_US;
        }
        s.on_actuator_command(t);
        (s, t, hb)
    }

    /// Feeds frames with gate states from `mask` (bit set = that entry gate closed) for long
    /// enough that every closed gate reads closed.
    fn apply_mask(s: &mut Selector, mut t: u64, mut hb: u8, mask: u8) -> u64 {
        let closed = |g: Gate| mask & g.bit() != 0;
        // Long enough for a stopped heartbeat (5 cycles) but not the controller timeout.
        for _ in 0..10 {
            if !closed(Gate::HeadHeartbeat) {
                hb = hb.wrapping_add(1);
            }
            let obs = HeadObservation {
                heartbeat: hb,
                rc_switch_manual: closed(Gate::RcSwitch),
                rc_present: !closed(Gate::RcSignal),
                rc_in_us: [Some(1500); 4],
                attitude_healthy: !closed(Gate::Attitude),
                auto_active: true,
            };
            s.on_head_frame(&obs, t);
            s.on_actuator_command(t);
            t += CYCLE_US;
        }
        if closed(Gate::ControllerHeartbeat) {
            // Jump past the controller timeout, keeping the head's heartbeat as it is.
            t += u64::from(s.config.controller_timeout_ms) * 1000;
            for _ in 0..10 {
                if !closed(Gate::HeadHeartbeat) {
                    hb = hb.wrapping_add(1);
                }
                let obs = HeadObservation {
                    heartbeat: hb,
                    rc_switch_manual: closed(Gate::RcSwitch),
                    rc_present: !closed(Gate::RcSignal),
                    rc_in_us: [Some(1500); 4],
                    attitude_healthy: !closed(Gate::Attitude),
                    auto_active: true,
                };
                s.on_head_frame(&obs, t);
                s.on_actuator_command(t);
                t += CYCLE_US;
            }
        } else {
            s.on_controller_heartbeat(t);
        }
        t
    }

    fn mask_set(mask: u8) -> GateSet {
        GateSet(mask)
    }

    #[test]
    fn every_gate_combination_decides_auto_entry() {
        for mask in 0u8..32 {
            let (mut s, t, hb) = running(SelectorConfig::default());
            let t = apply_mask(&mut s, t, hb, mask);
            assert_eq!(s.closed_gates(t), mask_set(mask), "mask {mask:05b}");
            let r = s.request_mode(true, t);
            if mask == 0 {
                assert_eq!(r, Ok(Request::Auto));
                assert_eq!(s.evaluate(t).request, Request::Auto);
            } else {
                assert_eq!(
                    r,
                    Err(Refused {
                        closed: mask_set(mask)
                    }),
                    "mask {mask:05b}"
                );
                let d = s.evaluate(t);
                assert_eq!(d.request, Request::Manual);
                assert_eq!(d.transition, None);
            }
            // Manual is always obeyed.
            assert_eq!(s.request_mode(false, t), Ok(Request::Manual));
            assert_eq!(s.evaluate(t).request, Request::Manual);
        }
    }

    #[test]
    fn every_gate_combination_drops_auto_at_once() {
        for mask in 1u8..32 {
            let (mut s, t, hb) = running(SelectorConfig::default());
            assert_eq!(s.request_mode(true, t), Ok(Request::Auto));
            let t = apply_mask(&mut s, t, hb, mask);
            let d = s.evaluate(t);
            assert_eq!(d.request, Request::Manual, "mask {mask:05b}");
            assert_eq!(
                d.transition,
                Some(Transition::FellToManual {
                    closed: mask_set(mask)
                }),
                "mask {mask:05b}"
            );
            // Latched: reopening every gate does not bring Auto back by itself.
            let t2 = apply_mask(&mut s, t, 200, 0);
            let d = s.evaluate(t2);
            assert_eq!(d.request, Request::Manual);
            assert_eq!(d.transition, None);
            assert!(d.closed.is_empty(), "{}", d.closed);
            assert_eq!(s.request_mode(true, t2), Ok(Request::Auto));
        }
    }

    #[test]
    fn each_gate_closes_within_its_bound() {
        let config = SelectorConfig::default();
        // (a) heartbeat counter stops: closed after 5 cycles, not before.
        let (mut s, t, hb) = running(config.clone());
        s.request_mode(true, t).unwrap();
        let stopped = HeadObservation {
            heartbeat: hb,
            ..GOOD
        };
        let mut now = t;
        let mut fell_at = None;
        for i in 1..=10u64 {
            now = t + i * CYCLE_US;
            s.on_head_frame(&stopped, now);
            s.on_actuator_command(now);
            s.on_controller_heartbeat(now);
            if s.evaluate(now).request == Request::Manual && fell_at.is_none() {
                fell_at = Some(i);
            }
        }
        let fell_at = fell_at.expect("fell to Manual");
        assert!((5..=6).contains(&fell_at), "fell after {fell_at} cycles");
        let _ = now;

        // (a) frames stop altogether: closed by the deadline the selector names.
        let (mut s, t, _) = running(config.clone());
        s.on_controller_heartbeat(t);
        s.request_mode(true, t).unwrap();
        let deadline = s.next_deadline_us().unwrap();
        assert!(deadline <= t + 5 * CYCLE_US + 1, "{deadline}");
        assert_eq!(s.evaluate(deadline - 2).request, Request::Auto);
        let d = s.evaluate(deadline);
        assert_eq!(d.request, Request::Manual);
        assert!(d.closed.contains(Gate::HeadHeartbeat));

        // (c) controller heartbeat: exactly the timeout.
        let (mut s, t, mut hb) = running(config.clone());
        s.on_controller_heartbeat(t);
        s.request_mode(true, t).unwrap();
        let limit = u64::from(config.controller_timeout_ms) * 1000;
        let mut now = t;
        while now < t + limit + 2 * CYCLE_US {
            now += CYCLE_US;
            hb = hb.wrapping_add(1);
            s.on_head_frame(
                &HeadObservation {
                    heartbeat: hb,
                    ..GOOD
                },
                now,
            );
            s.on_actuator_command(now);
            let d = s.evaluate(now);
            if now - t <= limit {
                assert_eq!(d.request, Request::Auto, "at {} µs", now - t);
            } else {
                assert_eq!(
                    d.transition,
                    Some(Transition::FellToManual {
                        closed: mask_set(Gate::ControllerHeartbeat.bit())
                    })
                );
                break;
            }
        }
    }

    #[test]
    fn the_head_leaving_auto_by_itself_is_manual_for_good() {
        let config = SelectorConfig::default();
        let bound = config.head_heartbeat_cycles.max(HEAD_AUTO_FRAMES);
        let (mut s, mut t, mut hb) = running(config);
        assert!(s.request_mode(true, t).is_ok());
        let mut frame = |s: &mut Selector, auto_active: bool, dsp_ran: bool, t: &mut u64| {
            if dsp_ran {
                hb = hb.wrapping_add(1);
            }
            s.on_head_frame(
                &HeadObservation {
                    heartbeat: hb,
                    auto_active,
                    ..GOOD
                },
                *t,
            );
            s.on_controller_heartbeat(*t);
            s.on_actuator_command(*t);
            *t += CYCLE_US;
            s.evaluate(*t)
        };
        // The head's first frames after the request may still say Manual; so may `bound`
        // frames in a row later (a short downlink gap): Auto stays. Frames whose DSP counter
        // did not move do not count (a stalled DSP is gate (a)'s, within its bound).
        for _ in 0..3 {
            assert_eq!(frame(&mut s, false, false, &mut t).transition, None);
        }
        for _ in 0..bound {
            assert_eq!(frame(&mut s, false, true, &mut t).transition, None);
        }
        assert_eq!(frame(&mut s, true, true, &mut t).request, Request::Auto);
        for _ in 0..bound {
            assert_eq!(frame(&mut s, false, true, &mut t).request, Request::Auto);
        }
        // One more: Manual at once, naming the gate.
        let d = frame(&mut s, false, true, &mut t);
        let closed = match d.transition {
            Some(Transition::FellToManual { closed }) => closed,
            other => panic!("{other:?}"),
        };
        assert_eq!(closed.iter().collect::<Vec<_>>(), [Gate::HeadAuto]);
        assert_eq!(Gate::HeadAuto.describe(), "head not in AUTO");
        // The head's Auto coming back (the downlink again) does not bring Auto back, and in
        // Manual the gate is open: Auto can be asked for again.
        for _ in 0..10 {
            assert_eq!(frame(&mut s, true, true, &mut t).request, Request::Manual);
        }
        assert!(!s.closed_gates(t).contains(Gate::HeadAuto));
        assert!(s.request_mode(true, t).is_ok());
    }

    #[test]
    fn gate_e_counts_the_heads_cycles_not_the_frames_read() {
        for cycles in [1u32, 2, 5, 9] {
            let config = SelectorConfig {
                head_heartbeat_cycles: cycles,
                ..SelectorConfig::default()
            };
            let bound = cycles.max(HEAD_AUTO_FRAMES);
            let (mut s, t, mut hb) = running(config.clone());
            assert!(s.request_mode(true, t).is_ok());
            let mut read = |s: &mut Selector, step: u8, t: u64| {
                hb = hb.wrapping_add(step);
                s.on_head_frame(
                    &HeadObservation {
                        heartbeat: hb,
                        auto_active: false,
                        ..GOOD
                    },
                    t,
                );
                s.closed_gates(t).contains(Gate::HeadAuto)
            };
            // `bound - 1` cycles, then stalled frames (no count, no reset), then one more
            // cycle: still open; the next closes it.
            for _ in 1..bound {
                assert!(!read(&mut s, 1, t), "{cycles}");
            }
            for _ in 0..3 {
                assert!(!read(&mut s, 0, t), "{cycles}");
            }
            assert!(!read(&mut s, 1, t), "{cycles}");
            assert!(read(&mut s, 1, t), "{cycles}");
            // Frames read together after a stall: one report spanning `bound + 1` cycles, and
            // as much time.
            let (mut s, t, hb) = running(config.clone());
            assert!(s.request_mode(true, t).is_ok());
            let late = t + u64::from(bound) * CYCLE_US;
            let obs = HeadObservation {
                heartbeat: hb.wrapping_add(bound as u8 + 1),
                auto_active: false,
                ..GOOD
            };
            s.on_head_frame(&obs, late);
            assert!(s.closed_gates(late).contains(Gate::HeadAuto), "{cycles}");
            // A counter that jumps without the time (a head reset, a repeated frame) counts
            // for the time only (since the last frame, or since Auto was asked for).
            let (mut s, t, hb) = running(config.clone());
            let asked = t;
            assert!(s.request_mode(true, asked).is_ok());
            let obs = HeadObservation {
                heartbeat: hb.wrapping_add(200),
                auto_active: false,
                ..GOOD
            };
            s.on_head_frame(&obs, asked + CYCLE_US);
            assert!(
                !s.closed_gates(asked + CYCLE_US).contains(Gate::HeadAuto),
                "{cycles}"
            );
        }
    }

    /// Good frames and controller heartbeats from `from` to `to` (inclusive), no actuator
    /// commands; returns the heartbeat counter.
    fn feed(s: &mut Selector, from: u64, to: u64, mut hb: u8) -> u8 {
        let mut t = from;
        while t <= to {
            hb = hb.wrapping_add(1);
            s.on_head_frame(
                &HeadObservation {
                    heartbeat: hb,
                    ..GOOD
                },
                t,
            );
            s.on_controller_heartbeat(t);
            t += CYCLE_US;
        }
        hb
    }

    #[test]
    fn actuator_timeout_applies_the_failsafe() {
        // Manual (default).
        let (mut s, t, hb) = running(SelectorConfig::default());
        s.on_controller_heartbeat(t);
        s.request_mode(true, t).unwrap();
        feed(&mut s, t, t + 500_000, hb);
        assert_eq!(s.evaluate(t + 500_000).request, Request::Auto);
        let d = s.evaluate(t + 500_001);
        assert_eq!(
            d.transition,
            Some(Transition::FellToManual {
                closed: mask_set(Gate::ActuatorCommands.bit())
            })
        );
        assert_eq!(
            Gate::ActuatorCommands.to_string(),
            "actuator commands timed out"
        );

        // Trim: stays Auto, comes back with commands.
        let config = SelectorConfig {
            actuator_failsafe: ActuatorFailsafe::Trim,
            ..Default::default()
        };
        let (mut s, t, hb) = running(config);
        s.on_controller_heartbeat(t);
        s.request_mode(true, t).unwrap();
        let hb = feed(&mut s, t, t + 500_000, hb);
        let d = s.evaluate(t + 500_001);
        assert_eq!(d.request, Request::AutoTrim);
        assert_eq!(d.transition, Some(Transition::TrimFailsafe));
        assert_eq!(s.evaluate(t + 500_002).transition, None);
        feed(&mut s, t + 500_020, t + 510_000, hb);
        s.on_actuator_command(t + 510_000);
        let d = s.evaluate(t + 510_000);
        assert_eq!(d.request, Request::Auto);
        assert_eq!(d.transition, Some(Transition::CommandsBack));

        // Off.
        let config = SelectorConfig {
            actuator_timeout_ms: 0,
            ..Default::default()
        };
        let (mut s, t, hb) = running(config);
        s.on_controller_heartbeat(t);
        s.request_mode(true, t).unwrap();
        feed(&mut s, t, t + 900_000, hb);
        assert_eq!(s.evaluate(t + 900_000).request, Request::Auto);
    }

    #[test]
    fn rc_channel_switch_has_hysteresis() {
        let config = SelectorConfig {
            rc_switch_channel: 4,
            rc_switch_threshold_us: 1500,
            rc_switch_hysteresis_us: 100,
            ..Default::default()
        };
        let mut s = Selector::new(config.clone()).unwrap();
        let frame = |s: &mut Selector, us: Option<u16>, t: u64| {
            s.on_head_frame(
                &HeadObservation {
                    heartbeat: (t / CYCLE_US) as u8,
                    rc_in_us: [Some(1000), Some(1000), Some(1000), us],
                    // The head's own reading is ignored when a channel is configured.
                    rc_switch_manual: true,
                    ..GOOD
                },
                t,
            );
            !s.closed_gates(t).contains(Gate::RcSwitch)
        };
        // (pulse, expected reading) going up then down through the band.
        let path = [
            (1000, false),
            (1500, false),
            (1549, false),
            (1550, false),
            (1551, true),
            (1500, true),
            (1451, true),
            (1450, true),
            (1449, false),
            (1500, false),
            (2000, true),
        ];
        for (i, (us, want)) in path.into_iter().enumerate() {
            assert_eq!(
                frame(&mut s, Some(us), i as u64 * CYCLE_US),
                want,
                "step {i}: {us} µs"
            );
        }
        // No pulse reads Manual, and stays so until the pulse is beyond the band again.
        assert!(!frame(&mut s, None, 20 * CYCLE_US));
        assert!(!frame(&mut s, Some(1500), 21 * CYCLE_US));
        assert!(frame(&mut s, Some(1600), 22 * CYCLE_US));

        // Low side.
        let mut s = Selector::new(SelectorConfig {
            rc_switch_auto: SwitchSide::Low,
            ..config.clone()
        })
        .unwrap();
        assert!(frame(&mut s, Some(1000), 0));
        assert!(frame(&mut s, Some(1540), CYCLE_US));
        assert!(!frame(&mut s, Some(1551), 2 * CYCLE_US));
        assert!(!frame(&mut s, Some(1460), 3 * CYCLE_US));
        assert!(frame(&mut s, Some(1449), 4 * CYCLE_US));

        // No band: the threshold itself is Manual.
        let mut s = Selector::new(SelectorConfig {
            rc_switch_hysteresis_us: 0,
            ..config
        })
        .unwrap();
        assert!(!frame(&mut s, Some(1500), 0));
        assert!(frame(&mut s, Some(1501), CYCLE_US));
        assert!(!frame(&mut s, Some(1500), 2 * CYCLE_US));
    }

    #[test]
    fn heartbeat_counter_wraps_and_clock_never_panics() {
        let (mut s, t, _) = running(SelectorConfig::default());
        // Wrap 255 → 0 counts as moving.
        s.on_head_frame(
            &HeadObservation {
                heartbeat: 255,
                ..GOOD
            },
            t,
        );
        s.on_head_frame(
            &HeadObservation {
                heartbeat: 0,
                ..GOOD
            },
            t + 6 * CYCLE_US,
        );
        s.on_controller_heartbeat(t + 6 * CYCLE_US);
        assert!(s.closed_gates(t + 6 * CYCLE_US).is_empty());
        // A clock that goes backwards, or to the end of time, never panics.
        let _ = s.evaluate(0);
        let _ = s.evaluate(u64::MAX);
        s.on_actuator_command(u64::MAX);
        let _ = s.request_mode(true, u64::MAX);
        let _ = s.next_deadline_us();
        // Never had a frame: gate (a) is closed.
        let s = Selector::new(SelectorConfig::default()).unwrap();
        assert!(s.closed_gates(0).contains(Gate::HeadHeartbeat));
        assert!(s.closed_gates(0).contains(Gate::ControllerHeartbeat));
    }

    #[test]
    fn config_is_checked_and_read_from_toml() {
        let c: SelectorConfig = toml::from_str(
            "rc_switch_channel = 4\nrc_switch_auto = \"low\"\nactuator_failsafe = \"trim\"",
        )
        .unwrap();
        assert_eq!(c.rc_switch_channel, 4);
        assert_eq!(c.rc_switch_auto, SwitchSide::Low);
        assert_eq!(c.actuator_failsafe, ActuatorFailsafe::Trim);
        assert!(toml::from_str::<SelectorConfig>("rc_switch_chanel = 4").is_err());
        for bad in [
            SelectorConfig {
                rc_switch_channel: 5,
                ..Default::default()
            },
            SelectorConfig {
                head_heartbeat_cycles: 0,
                ..Default::default()
            },
            SelectorConfig {
                controller_timeout_ms: 10,
                ..Default::default()
            },
            SelectorConfig {
                rc_switch_hysteresis_us: 1000,
                ..Default::default()
            },
        ] {
            let e = Selector::new(bad).unwrap_err();
            assert!(e.to_string().starts_with("selector."), "{e}");
        }
        // Every STATUSTEXT fits: "AUTO denied: " + all gates is long, but one gate is short.
        for g in Gate::ENTRY {
            assert!(format!("AUTO denied: {g}").len() <= 50);
            assert!(format!("MANUAL: {g}").len() <= 50);
        }
    }
}
