//! Scenarios for the simulated head: which flight, which seed, which disturbances, and timed
//! events (RC switch, RC signal, time pulse, DSP heartbeat, GPS, head link, corrupted bytes).
//!
//! A scenario is TOML; every key is optional and unknown keys are errors:
//!
//! ```toml
//! flight = "3"            # estimator flight: "1", "2", "3", "circuit", "turn", "climb",
//!                         # or "parked" (on the ground, still; any flight after it launches)
//! then = "circuit"        # what to fly once `flight` has run its course (default "circuit")
//! seed = 1                # sensor noise seed
//! rc_switch = "manual"    # the safety pilot's switch at start
//! rc_switch_channel = 0   # 1-4: the switch also drives RC input n (default 0: it does not)
//! utc_start_unix_s = 1371297600   # simulated GPS time at start (default: the wall clock)
//!
//! [wind]
//! ned_m_s = [3.0, 0.0, 0.0]
//! [vibration]
//! accel_rms_m_s2 = 2.0
//! gyro_rms_rad_s = 0.02
//! window = { start_s = 10.0, end_s = 20.0 }   # optional
//! [magnet]
//! hard_iron_ut = [10.0, 0.0, 0.0]
//! window = { start_s = 30.0, end_s = 40.0 }
//! [sensors]
//! diff_pressure_offset_pa = 25.0   # the airspeed sensor's zero offset (default 0)
//!
//! [[event]]
//! at_s = 5.0
//! rc_switch = "auto"      # or "manual"
//! [[event]]
//! at_s = 6.0
//! rc_switch_us = 1530     # the pulse on the switch's RC input (needs rc_switch_channel)
//! [[event]]
//! at_s = 8.0
//! rc_signal = "lost"      # or "ok"
//! [[event]]
//! at_s = 10.0
//! timepulse = "lost"      # or "ok"
//! [[event]]
//! at_s = 12.0
//! dsp = "stalled"         # or "ok"
//! [[event]]
//! at_s = 14.0
//! gps = "lost"            # or "ok"
//! [[event]]
//! at_s = 16.0
//! link = "down"           # or "up"
//! [[event]]
//! at_s = 17.0
//! gyro = "lost"           # or "ok": the gyro stops answering (attitude unhealthy)
//! [[event]]
//! at_s = 18.0
//! corrupt_bytes = 40      # garbage before this cycle's frame, and the frame damaged (bad CRC)
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use estimator::flights::{Flight, FlightOptions};
use estimator::sensors::SensorProfile;
use estimator::sim::head::{Disturbances, MagnetDisturbance, TimeWindow, Vibration};

/// The pulse widths an RC input can carry, µs (`rc_switch_us`).
pub const RC_SWITCH_US_MIN: u16 = 800;
/// See [`RC_SWITCH_US_MIN`].
pub const RC_SWITCH_US_MAX: u16 = 2200;
/// Earliest `utc_start_unix_s`: GPS week 0 (1980-01-06).
const UTC_START_MIN_S: u64 = 315_964_800;
/// Latest `utc_start_unix_s`: 2100-01-01.
const UTC_START_MAX_S: u64 = 4_102_444_800;
/// Most garbage bytes one event may write (about 90 s of a 115 200-baud link).
const CORRUPT_BYTES_MAX: u32 = 1_000_000;

/// A scenario that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("scenario {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The TOML does not describe a scenario.
    #[error("scenario {path}: {message}")]
    Parse {
        /// The file (`<inline>` for a string).
        path: String,
        /// The TOML error, with the key and what was expected.
        message: String,
    },
    /// A value is out of range.
    #[error("scenario: {0}")]
    Invalid(String),
}

/// The safety pilot's RC switch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SwitchPosition {
    /// Manual (the pilot flies; outputs 1–4 from the RC receiver).
    #[default]
    Manual,
    /// Auto allowed (outputs 1–4 from the DSP while its heartbeat lives).
    Auto,
}

/// A signal that is there or not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Presence {
    /// Lost.
    Lost,
    /// Back.
    Ok,
}

/// The DSP's main routine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DspState {
    /// The heartbeat stops.
    Stalled,
    /// The heartbeat runs.
    Ok,
}

/// The head link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkState {
    /// The head stops sending.
    Down,
    /// The head sends again.
    Up,
}

/// One timed event; each key present takes effect at `at_s`.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Event {
    /// Simulated time, s from the start.
    pub at_s: f64,
    /// The pilot moves the switch.
    pub rc_switch: Option<SwitchPosition>,
    /// The pulse on the switch's RC input, µs (a switch between positions, a knob, a
    /// transmitter's trim or mix): only with [`Scenario::rc_switch_channel`]. The head's own
    /// switch line keeps the last `rc_switch` position; moving the switch (`rc_switch`) puts the
    /// pulse back to its position's 1000 or 2000 µs.
    pub rc_switch_us: Option<u16>,
    /// The RC receiver's signal.
    pub rc_signal: Option<Presence>,
    /// The GPS TIMEPULSE2.
    pub timepulse: Option<Presence>,
    /// The DSP heartbeat.
    pub dsp: Option<DspState>,
    /// The GPS fix.
    pub gps: Option<Presence>,
    /// The head link.
    pub link: Option<LinkState>,
    /// The gyro (ITG-3200) stops answering on I2C, or answers again: without it the
    /// attitude estimate is unhealthy (the selector's gate (d)).
    pub gyro: Option<Presence>,
    /// Garbage bytes to write before this cycle's frame, which is itself damaged (one
    /// payload byte flipped, so its CRC fails).
    pub corrupt_bytes: Option<u32>,
    /// Switch to another flight now.
    pub flight: Option<String>,
}

impl Event {
    fn has_action(&self) -> bool {
        self.rc_switch.is_some()
            || self.rc_switch_us.is_some()
            || self.rc_signal.is_some()
            || self.timepulse.is_some()
            || self.dsp.is_some()
            || self.gps.is_some()
            || self.link.is_some()
            || self.gyro.is_some()
            || self.corrupt_bytes.is_some()
            || self.flight.is_some()
    }
}

/// A time window in a scenario file.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    /// Start, s.
    pub start_s: f64,
    /// End, s (exclusive).
    pub end_s: f64,
}

impl From<Window> for TimeWindow {
    fn from(w: Window) -> Self {
        TimeWindow {
            start_s: w.start_s,
            end_s: w.end_s,
        }
    }
}

/// Engine vibration.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VibrationConfig {
    /// RMS acceleration per axis, m/s².
    pub accel_rms_m_s2: f64,
    /// RMS angular rate per axis, rad/s.
    #[serde(default)]
    pub gyro_rms_rad_s: f64,
    /// When (whole flight if absent).
    pub window: Option<Window>,
}

/// A magnet near the magnetometer.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagnetConfig {
    /// Hard-iron offset, body axes, µT.
    #[serde(default)]
    pub hard_iron_ut: [f64; 3],
    /// Soft-iron matrix rows (identity if absent).
    pub soft_iron: Option<[[f64; 3]; 3]>,
    /// When (whole flight if absent).
    pub window: Option<Window>,
}

/// Wind.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindConfig {
    /// Wind velocity (where the air moves to), NED, m/s.
    pub ned_m_s: [f64; 3],
}

/// The simulated sensors' errors beyond the thesis's models.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorsConfig {
    /// The differential-pressure (airspeed) sensor's zero offset, Pa: what it reads in still
    /// air (a Honeywell HSC ±10 mbar may be off by up to 2 % of its span, 40 Pa). The
    /// gateway's airspeed calibration removes it.
    pub diff_pressure_offset_pa: f64,
}

/// The largest |`sensors.diff_pressure_offset_pa`|, Pa: the sensor's whole span.
pub const DIFF_PRESSURE_OFFSET_MAX_PA: f64 = 1000.0;

/// Simulated battery levels (what the ADC channels read through the adapter's default gains).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BatteryConfig {
    /// Processing battery at start, V.
    pub proc_voltage_v: f64,
    /// Processing current, A.
    pub proc_current_a: f64,
    /// Actuation battery at start, V.
    pub act_voltage_v: f64,
    /// Actuation current at idle, A (throttle adds to it).
    pub act_current_a: f64,
    /// Voltage lost per minute of flight, V.
    pub drain_v_per_min: f64,
}

impl Default for BatteryConfig {
    fn default() -> Self {
        BatteryConfig {
            proc_voltage_v: 12.4,
            proc_current_a: 0.45,
            act_voltage_v: 8.2,
            act_current_a: 0.8,
            drain_v_per_min: 0.05,
        }
    }
}

/// A script for the simulated head.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// The estimator flight to fly first.
    pub flight: String,
    /// The flight after `flight` has run its default duration.
    pub then: Option<String>,
    /// Sensor noise seed.
    pub seed: u64,
    /// The RC switch at start.
    pub rc_switch: SwitchPosition,
    /// 1–4: the switch also drives RC input n, as a receiver channel (Manual 1000 µs, Auto
    /// 2000 µs, or an event's `rc_switch_us`), for a gateway that reads the switch there
    /// (`selector.rc_switch_channel`). The pilot's stick on that input no longer reaches the
    /// head's RC input, but still flies the simulated aircraft. 0 (default): no RC input
    /// carries the switch.
    pub rc_switch_channel: u8,
    /// Simulated GPS time at start, s since the Unix epoch (`None`: the wall clock).
    pub utc_start_unix_s: Option<u64>,
    /// Wind.
    pub wind: Option<WindConfig>,
    /// Engine vibration.
    pub vibration: Option<VibrationConfig>,
    /// A magnet.
    pub magnet: Option<MagnetConfig>,
    /// Batteries.
    pub battery: BatteryConfig,
    /// Sensor errors.
    pub sensors: SensorsConfig,
    /// Timed events.
    #[serde(rename = "event")]
    pub events: Vec<Event>,
}

impl Default for Scenario {
    /// Thesis flight 3, then the circuit for ever; Manual; no disturbance.
    fn default() -> Self {
        Scenario {
            flight: "3".to_owned(),
            then: Some("circuit".to_owned()),
            seed: 1,
            rc_switch: SwitchPosition::Manual,
            rc_switch_channel: 0,
            utc_start_unix_s: None,
            wind: None,
            vibration: None,
            magnet: None,
            battery: BatteryConfig::default(),
            sensors: SensorsConfig::default(),
            events: Vec::new(),
        }
    }
}

fn flight_named(name: &str, key: &str) -> Result<Flight, ScenarioError> {
    Flight::from_name(name).ok_or_else(|| {
        ScenarioError::Invalid(format!(
            "{key} = {name:?}: expected one of {}",
            Flight::ALL.map(|f| format!("{:?}", f.name())).join(", ")
        ))
    })
}

impl Scenario {
    /// Parses a scenario from TOML text; `origin` names it in errors.
    ///
    /// # Errors
    /// [`ScenarioError::Parse`] or [`ScenarioError::Invalid`].
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: origin.to_owned(),
            message: e.to_string(),
        })?;
        s.validate()?;
        Ok(s)
    }

    /// Reads a scenario file.
    ///
    /// # Errors
    /// [`ScenarioError`].
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Checks names and numbers.
    ///
    /// # Errors
    /// [`ScenarioError::Invalid`] naming the key.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        flight_named(&self.flight, "flight")?;
        if let Some(t) = &self.then {
            flight_named(t, "then")?;
        }
        if self.rc_switch_channel > 4 {
            return Err(ScenarioError::Invalid(format!(
                "rc_switch_channel = {}: expected 0 (none) or an RC input 1-4",
                self.rc_switch_channel
            )));
        }
        for (i, e) in self.events.iter().enumerate() {
            if let Some(us) = e.rc_switch_us {
                if self.rc_switch_channel == 0 {
                    return Err(ScenarioError::Invalid(format!(
                        "event {}: rc_switch_us needs rc_switch_channel = 1-4 (the RC input that carries the switch)",
                        i + 1
                    )));
                }
                if !(RC_SWITCH_US_MIN..=RC_SWITCH_US_MAX).contains(&us) {
                    return Err(ScenarioError::Invalid(format!(
                        "event {}: rc_switch_us = {us}: expected {RC_SWITCH_US_MIN}-{RC_SWITCH_US_MAX} µs",
                        i + 1
                    )));
                }
            }
            if !(e.at_s.is_finite() && e.at_s >= 0.0) {
                return Err(ScenarioError::Invalid(format!(
                    "event {}: at_s = {} must be a time ≥ 0 s",
                    i + 1,
                    e.at_s
                )));
            }
            if !e.has_action() {
                return Err(ScenarioError::Invalid(format!(
                    "event {} at {} s changes nothing: give rc_switch, rc_switch_us, rc_signal, timepulse, dsp, gps, link, gyro, corrupt_bytes or flight",
                    i + 1,
                    e.at_s
                )));
            }
            if let Some(f) = &e.flight {
                flight_named(f, &format!("event {} flight", i + 1))?;
            }
            if let Some(n) = e.corrupt_bytes
                && n > CORRUPT_BYTES_MAX
            {
                return Err(ScenarioError::Invalid(format!(
                    "event {}: corrupt_bytes = {n}: expected at most {CORRUPT_BYTES_MAX}",
                    i + 1
                )));
            }
        }
        let windows = [
            self.vibration.and_then(|v| v.window),
            self.magnet.and_then(|m| m.window),
        ];
        for w in windows.into_iter().flatten() {
            if !(w.start_s.is_finite() && w.end_s.is_finite() && w.start_s <= w.end_s) {
                return Err(ScenarioError::Invalid(format!(
                    "window {{ start_s = {}, end_s = {} }} must have start_s ≤ end_s",
                    w.start_s, w.end_s
                )));
            }
        }
        if let Some(v) = &self.vibration
            && !(v.accel_rms_m_s2.is_finite()
                && v.gyro_rms_rad_s.is_finite()
                && v.accel_rms_m_s2 >= 0.0
                && v.gyro_rms_rad_s >= 0.0)
        {
            return Err(ScenarioError::Invalid(
                "vibration: RMS values must be finite and ≥ 0".to_owned(),
            ));
        }
        if let Some(t) = self.utc_start_unix_s
            && !(UTC_START_MIN_S..=UTC_START_MAX_S).contains(&t)
        {
            return Err(ScenarioError::Invalid(format!(
                "utc_start_unix_s = {t}: expected {UTC_START_MIN_S} (1980, GPS week 0) to {UTC_START_MAX_S} (2100)"
            )));
        }
        let mut numbers: Vec<(&str, f64)> = Vec::new();
        if let Some(w) = &self.wind {
            numbers.extend(w.ned_m_s.map(|x| ("wind.ned_m_s", x)));
        }
        if let Some(m) = &self.magnet {
            numbers.extend(m.hard_iron_ut.map(|x| ("magnet.hard_iron_ut", x)));
            for row in m.soft_iron.iter().flatten() {
                numbers.extend(row.map(|x| ("magnet.soft_iron", x)));
            }
        }
        let b = &self.battery;
        numbers.extend([
            ("battery.proc_voltage_v", b.proc_voltage_v),
            ("battery.proc_current_a", b.proc_current_a),
            ("battery.act_voltage_v", b.act_voltage_v),
            ("battery.act_current_a", b.act_current_a),
            ("battery.drain_v_per_min", b.drain_v_per_min),
        ]);
        numbers.push((
            "sensors.diff_pressure_offset_pa",
            self.sensors.diff_pressure_offset_pa,
        ));
        if let Some((key, x)) = numbers.into_iter().find(|(_, x)| !x.is_finite()) {
            return Err(ScenarioError::Invalid(format!(
                "{key}: {x} is not a number"
            )));
        }
        let offset = self.sensors.diff_pressure_offset_pa;
        if offset.abs() > DIFF_PRESSURE_OFFSET_MAX_PA {
            return Err(ScenarioError::Invalid(format!(
                "sensors.diff_pressure_offset_pa = {offset}: expected within ±{DIFF_PRESSURE_OFFSET_MAX_PA} Pa (the sensor's span)"
            )));
        }
        Ok(())
    }

    /// The first flight.
    pub fn first_flight(&self) -> Flight {
        Flight::from_name(&self.flight).unwrap_or(Flight::Three)
    }

    /// The flight after the first.
    pub fn next_flight(&self) -> Option<Flight> {
        self.then.as_deref().and_then(Flight::from_name)
    }

    /// The simulated head's sensors: the thesis's, with this scenario's offsets.
    pub fn sensor_profile(&self) -> SensorProfile {
        let mut profile = SensorProfile::thesis();
        profile.diff_pressure.bias += self.sensors.diff_pressure_offset_pa;
        profile
    }

    /// The estimator's flight options for this scenario.
    pub fn flight_options(&self) -> FlightOptions {
        let mut options = FlightOptions::default();
        if let Some(w) = self.wind {
            options.sim.wind_ned_m_s = Vector3::from(w.ned_m_s);
        }
        options.disturbances = Disturbances {
            vibration: self.vibration.map(|v| Vibration {
                accel_rms_m_s2: v.accel_rms_m_s2,
                gyro_rms_rad_s: v.gyro_rms_rad_s,
                window: v.window.map(Into::into),
            }),
            magnet: self.magnet.map(|m| MagnetDisturbance {
                hard_iron_ut: Vector3::from(m.hard_iron_ut),
                soft_iron: m
                    .soft_iron
                    .map_or_else(Matrix3::identity, |r| Matrix3::from_row_slice(&r.concat())),
                window: m.window.map(Into::into),
            }),
            gps_outage: None,
        };
        options
    }

    /// The events in time order.
    pub fn sorted_events(&self) -> Vec<Event> {
        let mut e = self.events.clone();
        e.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn issue_example_parses() {
        let s = Scenario::from_toml(
            r#"
            flight = "circuit"
            seed = 7
            [[event]]
            at_s = 5.0
            rc_switch = "auto"
            [[event]]
            at_s = 10.0
            timepulse = "lost"
            "#,
            "t",
        )
        .unwrap();
        assert_eq!(s.first_flight(), Flight::Circuit);
        assert_eq!(s.events.len(), 2);
        assert_eq!(s.events[0].rc_switch, Some(SwitchPosition::Auto));
        assert_eq!(s.events[1].timepulse, Some(Presence::Lost));
        let s = Scenario::from_toml("[[event]]\nat_s = 1.0\ngyro = \"lost\"\n", "t").unwrap();
        assert_eq!(s.events[0].gyro, Some(Presence::Lost));
    }

    #[test]
    fn the_shipped_example_parses() {
        let text = include_str!("../../../configs/scenarios/selector-demo.toml");
        let s = Scenario::from_toml(text, "selector-demo.toml").unwrap();
        assert_eq!(s.first_flight(), Flight::Three);
        assert_eq!(s.next_flight(), Some(Flight::Circuit));
        assert!(s.events.len() >= 10);
        assert!(s.flight_options().disturbances.vibration.is_some());
    }

    #[test]
    fn bad_keys_and_values_are_named() {
        let e = Scenario::from_toml("fligth = \"3\"", "f.toml").unwrap_err();
        assert!(e.to_string().contains("fligth"), "{e}");
        let e = Scenario::from_toml("flight = \"7\"", "f.toml").unwrap_err();
        assert!(e.to_string().contains("\"7\""), "{e}");
        let e = Scenario::from_toml("[[event]]\nat_s = 1.0", "f.toml").unwrap_err();
        assert!(e.to_string().contains("changes nothing"), "{e}");
        let e = Scenario::from_toml("[[event]]\nat_s = 1.0\ntimepulse = \"gone\"", "f.toml")
            .unwrap_err();
        assert!(e.to_string().contains("gone"), "{e}");
    }

    #[test]
    fn parked_with_an_airspeed_offset() {
        let s = Scenario::from_toml(
            "flight = \"parked\"\nthen = \"parked\"\n[sensors]\ndiff_pressure_offset_pa = 25.0",
            "f.toml",
        )
        .unwrap();
        assert_eq!(s.first_flight(), Flight::Parked);
        assert_eq!(s.next_flight(), Some(Flight::Parked));
        let thesis = SensorProfile::thesis().diff_pressure.bias;
        assert_eq!(s.sensor_profile().diff_pressure.bias, thesis + 25.0);
        assert_eq!(
            Scenario::default().sensor_profile(),
            SensorProfile::thesis()
        );
        let e = Scenario::from_toml("[sensors]\ndiff_pressure_offset_pa = 2000.0", "f.toml")
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("sensors.diff_pressure_offset_pa = 2000"),
            "{e}"
        );
        let e = Scenario::from_toml("[sensors]\noffset = 1.0", "f.toml").unwrap_err();
        assert!(e.to_string().contains("offset"), "{e}");
    }

    #[test]
    fn a_switch_pulse_needs_the_rc_input_that_carries_it() {
        let e = Scenario::from_toml("[[event]]\nat_s = 1.0\nrc_switch_us = 1530", "f.toml")
            .unwrap_err();
        assert!(e.to_string().contains("needs rc_switch_channel"), "{e}");
        let e = Scenario::from_toml("rc_switch_channel = 5", "f.toml").unwrap_err();
        assert!(e.to_string().contains("rc_switch_channel = 5"), "{e}");
        let e = Scenario::from_toml(
            "rc_switch_channel = 4\n[[event]]\nat_s = 1.0\nrc_switch_us = 3000",
            "f.toml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("rc_switch_us = 3000"), "{e}");
        let s = Scenario::from_toml(
            "rc_switch_channel = 4\n[[event]]\nat_s = 1.0\nrc_switch_us = 1530",
            "f.toml",
        )
        .unwrap();
        assert_eq!(s.rc_switch_channel, 4);
        assert_eq!(s.events[0].rc_switch_us, Some(1530));
    }
}
