//! The embedded simulated sensor head: the estimator's [`SimulatedHead`] (aircraft, sensors)
//! with a simulated DSP around it that does what the thesis's head does each cycle:
//!
//! - times its cycle on the simulated GPS TIMEPULSE2 (50 Hz); when the pulse goes missing a
//!   20.1 ms TIMEOUT hands timing to the 20.0 ms internal TIMER, and the pulse's return hands
//!   it back (thesis §3.3.2); the frame says which source timed each cycle;
//! - reads the sensors as raw counts in the ranges its `ranges` byte names (ADXL345
//!   3.9 mg/LSB, ITG-3200 14.375 LSB/(°/s), HMC5883L at GN = 3, 660 LSB/Ga);
//! - parses the NMEA GGA and VTG sentences its simulated GPS receiver writes;
//! - runs its own attitude filter (the thesis's mEKF-7s) and reports it in the frame;
//! - drives the servo outputs through the heartbeat-gated selector of Table 3.3: Auto only
//!   while the DSP heartbeat pin lives and the pilot's RC switch asks for Auto. The DSP
//!   toggles the pin only while its main routine runs and a fresh downlink (5 cycles) asks
//!   for Auto, so the gateway's Manual request, or its silence, is Manual in hardware; the
//!   frame's heartbeat counter counts main-routine cycles either way. In Manual,
//!   outputs 1–4 come from the RC receiver (here the scripted autopilot's own commands, as
//!   a safety pilot flying the script would give), in Auto from the gateway's downlink;
//!   outputs 5–8 always come from the downlink. The outputs 1–4 fly the simulated aircraft.
//!
//! [`SimHead::cycle`] is one cycle, without any clock; [`run`] drives it on a tokio timer
//! over a [`LinkHandle`].

use std::time::Duration;

use bytes::Bytes;
use tokio::sync::{mpsc, watch};

use super::HeadEvent;
use super::scenario::{DspState, Event, LinkState, Presence, Scenario, SwitchPosition};
use crate::adapter::{BatteryGains, unix_ms_to_gps};
use crate::state::SimTruth;
use estimator::calibration::AccelCalibration;
use estimator::filter::{AttitudeFilter, GpsSample, ImuSample};
use estimator::filters::FilterSettings;
use estimator::flights::{AccelCalibrationMode, Flight, FlightError};
use estimator::math::quat_to_wxyz;
use estimator::sim::head::{HeadTick, SimulatedHead};
use estimator::sim::{ServoCommand, ServoOverride, TruthState};
use links::Decoder;
use links::frame::{
    AckResult, AdcCounts, AirData, CommandAck, Downlink, Frame, HeadAttitude, HeadCommand,
    HeadFilterStatus, Health, ImuCounts, MAG_OVERFLOW_COUNTS, Ranges, RequestedMode, SelectorState,
    SensorBits, TimeSource, Timing, Uplink,
};
use links::nmea::{FixQuality, Gga, GpsReader, Sentence, Talker, UtcTime, Vtg};
use links::transport::{CancellationToken, LinkEvent, LinkHandle};

/// The TIMEPULSE2 period, µs.
pub const PULSE_PERIOD_US: u64 = 20_000;
/// The TIMEOUT that declares the pulse missing, µs.
pub const TIMEOUT_US: u64 = 20_100;
/// The internal TIMER's period, µs.
pub const TIMER_PERIOD_US: u64 = 20_000;
/// A downlink older than this many cycles is stale (the selector's `downlink_fresh`).
pub const DOWNLINK_FRESH_CYCLES: u32 = 5;
/// Pulse width of a centred output, µs.
pub const PWM_CENTRE_US: u16 = 1500;
/// Half the pulse-width span, µs (1000–2000 µs).
pub const PWM_HALF_SPAN_US: f64 = 500.0;
/// The filter id the head reports for its mEKF-7s.
const HEAD_FILTER_ID: u8 = 4;
/// The switch's pulse in Manual on the RC input that carries it (`rc_switch_channel`), µs.
pub const RC_SWITCH_MANUAL_US: u16 = 1000;
/// The switch's pulse in Auto, µs.
pub const RC_SWITCH_AUTO_US: u16 = 2000;

/// Surface command → pulse width: −1..1 → 1000..2000 µs.
pub fn surface_to_us(x: f64) -> u16 {
    let x = if x.is_finite() {
        x.clamp(-1.0, 1.0)
    } else {
        0.0
    };
    (f64::from(PWM_CENTRE_US) + x * PWM_HALF_SPAN_US).round() as u16
}

/// Pulse width → surface command −1..1.
pub fn us_to_surface(us: u16) -> f64 {
    ((f64::from(us) - f64::from(PWM_CENTRE_US)) / PWM_HALF_SPAN_US).clamp(-1.0, 1.0)
}

/// Throttle 0..1 → 1000..2000 µs.
pub fn throttle_to_us(x: f64) -> u16 {
    let x = if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        0.0
    };
    (1000.0 + x * 1000.0).round() as u16
}

/// Pulse width → throttle 0..1.
pub fn us_to_throttle(us: u16) -> f64 {
    ((f64::from(us) - 1000.0) / 1000.0).clamp(0.0, 1.0)
}

/// RC channels / outputs 1–4 (the ArduPilot order): aileron, elevator, throttle, rudder.
pub fn command_to_us(c: &ServoCommand) -> [u16; 4] {
    [
        surface_to_us(c.aileron),
        surface_to_us(c.elevator),
        throttle_to_us(c.throttle),
        surface_to_us(c.rudder),
    ]
}

/// Outputs 1–4 → the aircraft's surfaces.
pub fn us_to_command(us: &[u16; 4]) -> ServoCommand {
    ServoCommand {
        aileron: us_to_surface(us[0]),
        elevator: us_to_surface(us[1]),
        throttle: us_to_throttle(us[2]),
        rudder: us_to_surface(us[3]),
    }
}

/// Failsafe pulse width of outputs 5–8 without a downlink value, µs.
pub const AUX_FAILSAFE_US: u16 = PWM_CENTRE_US;

/// What one cycle produced.
#[derive(Debug, Clone)]
pub struct Cycle {
    /// The frame of this cycle.
    pub uplink: Uplink,
    /// When this cycle started on the head's clock, µs since the head started.
    pub start_us: u64,
    /// The ideal state.
    pub truth: TruthState,
    /// The head sends this frame (false while the scenario has the link down).
    pub send: bool,
    /// Garbage bytes to write before the frame.
    pub corrupt_bytes: u32,
    /// What the scenario changed this cycle, readable.
    pub notes: Vec<String>,
}

/// The simulated head and its DSP.
pub struct SimHead {
    head: SimulatedHead,
    scenario: Scenario,
    events: Vec<Event>,
    next_event: usize,
    next_flight: Option<(f64, Flight)>,
    /// The accelerometer calibration of the simulated pre-flight procedure.
    accel_calibration: Option<AccelCalibration>,
    // Scenario state.
    rc_switch: SwitchPosition,
    /// The pulse on the switch's RC input when an event set one (else the position's).
    rc_switch_us: Option<u16>,
    rc_present: bool,
    pulse_present: bool,
    dsp_alive: bool,
    /// The heartbeat pin as the selector hardware sees it (main routine alive and Auto wanted).
    pin_alive: bool,
    gps_present: bool,
    gyro_present: bool,
    link_up: bool,
    // DSP state.
    cycle: u32,
    heartbeat: u8,
    seq: u8,
    source: TimeSource,
    start_us: u64,
    started: bool,
    utc_start_ms: u64,
    gps: GpsReader,
    filter: Box<dyn AttitudeFilter>,
    filter_id: u8,
    filter_settings: FilterSettings,
    ranges: Ranges,
    battery_gains: (BatteryGains, BatteryGains),
    // Downlink.
    decoder: Decoder,
    downlink: Option<Downlink>,
    cycles_since_downlink: u32,
    downlink_errors: u8,
    version_mismatch: bool,
    last_cmd_seq: Option<u8>,
    ack: CommandAck,
    calibration_left: u16,
    outputs_us: [u16; 8],
}

impl std::fmt::Debug for SimHead {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimHead")
            .field("cycle", &self.cycle)
            .field("source", &self.source)
            .field("flight", &self.head.flight())
            .finish_non_exhaustive()
    }
}

impl SimHead {
    /// A head flying `scenario`.
    ///
    /// # Errors
    /// [`FlightError`] if the aircraft cannot be set up.
    pub fn new(scenario: &Scenario) -> Result<Self, FlightError> {
        scenario
            .validate()
            .map_err(|e| FlightError::Options(e.to_string()))?;
        let profile = scenario.sensor_profile();
        let options = scenario.flight_options();
        let first = scenario.first_flight();
        let head = SimulatedHead::new(first, scenario.seed, &profile, &options)?;
        // What its owner got from the pre-flight calibration (`estimator calibrate`): the
        // simulated procedure on this head's accelerometer.
        let accel_calibration =
            AccelCalibrationMode::simulated().calibration_for(&profile, scenario.seed)?;
        let next_flight = scenario
            .next_flight()
            .map(|f| (first.default_duration_s(), f));
        let utc_start_ms = scenario.utc_start_unix_s.map_or_else(
            || {
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_millis() as u64)
            },
            |s| s * 1000,
        );
        // Align the start on a pulse edge, as the receiver's TIMEPULSE2 is UTC-aligned.
        let utc_start_ms = utc_start_ms - utc_start_ms % (PULSE_PERIOD_US / 1000);
        let mut filter_settings = FilterSettings::default();
        // The head is told the site's declination, as an AHRS is told where it flies.
        let field = head.simulator().config().site.mag_ned_ut;
        filter_settings.set_declination(field.y.atan2(field.x));
        let filter = estimator::filters::by_name("mekf7s", &filter_settings)
            .map_err(|e| FlightError::Options(e.to_string()))?;
        Ok(SimHead {
            head,
            events: scenario.sorted_events(),
            scenario: scenario.clone(),
            next_event: 0,
            next_flight,
            accel_calibration,
            rc_switch: scenario.rc_switch,
            rc_switch_us: None,
            rc_present: true,
            pulse_present: true,
            dsp_alive: true,
            pin_alive: false,
            gps_present: true,
            gyro_present: true,
            link_up: true,
            cycle: 0,
            heartbeat: 0,
            seq: 0,
            source: TimeSource::TimePulse,
            start_us: 0,
            started: false,
            utc_start_ms,
            gps: GpsReader::new(),
            filter,
            filter_id: HEAD_FILTER_ID,
            filter_settings,
            ranges: Ranges::default(),
            battery_gains: (BatteryGains::default(), BatteryGains::default()),
            decoder: Decoder::new(),
            downlink: None,
            cycles_since_downlink: u32::MAX,
            downlink_errors: 0,
            version_mismatch: false,
            last_cmd_seq: None,
            ack: CommandAck::default(),
            calibration_left: 0,
            outputs_us: [PWM_CENTRE_US; 8],
        })
    }

    /// The accelerometer calibration its owner would have from `estimator calibrate` (the
    /// simulated pre-flight procedure on this head's sensor and seed): the gateway applies it
    /// unless the configuration gives one.
    pub fn accel_calibration(&self) -> Option<AccelCalibration> {
        self.accel_calibration
    }

    /// Magnetic declination of the simulated site, rad, east positive.
    pub fn declination_rad(&self) -> f64 {
        let field = self.head.simulator().config().site.mag_ned_ut;
        field.y.atan2(field.x)
    }

    /// Sets the gains the simulated ADC channels are scaled for (the adapter's, so that the
    /// gateway reads back the scenario's battery levels).
    pub fn set_battery_gains(&mut self, proc: BatteryGains, act: BatteryGains) {
        self.battery_gains = (proc, act);
    }

    /// The simulated aircraft's ideal state as of the last cycle.
    pub fn truth(&self) -> &TruthState {
        self.head.simulator().truth()
    }

    /// The head's clock at the start of the next cycle, µs since it started.
    pub fn next_start_us(&self) -> u64 {
        self.next_start()
    }

    /// The RC switch as it is now.
    pub fn rc_switch(&self) -> SwitchPosition {
        self.rc_switch
    }

    /// Moves the RC switch (tests; scenarios use events).
    pub fn set_rc_switch(&mut self, position: SwitchPosition) {
        self.rc_switch = position;
    }

    /// The DSP's main routine runs or is stalled (tests; scenarios use events).
    pub fn set_dsp_alive(&mut self, alive: bool) {
        self.dsp_alive = alive;
    }

    /// The RC receiver's signal is there or not (tests; scenarios use events).
    pub fn set_rc_signal(&mut self, present: bool) {
        self.rc_present = present;
    }

    /// The TIMEPULSE2 is there or not (tests; scenarios use events).
    pub fn set_timepulse(&mut self, present: bool) {
        self.pulse_present = present;
    }

    /// Bytes from the gateway: downlink frames.
    pub fn on_downlink_bytes(&mut self, bytes: &[u8]) {
        let mut frames = Vec::new();
        self.decoder.decode(bytes, |r| frames.push(r));
        for r in frames {
            match r {
                Ok(Frame::Downlink(d)) => {
                    self.version_mismatch = false;
                    self.downlink = Some(d);
                    self.cycles_since_downlink = 0;
                }
                Ok(Frame::Uplink(_)) => {
                    self.downlink_errors = self.downlink_errors.wrapping_add(1);
                }
                Err(links::FrameError::VersionMismatch { .. }) => {
                    self.version_mismatch = true;
                    self.downlink_errors = self.downlink_errors.wrapping_add(1);
                }
                Err(_) => self.downlink_errors = self.downlink_errors.wrapping_add(1),
            }
        }
    }

    fn next_start(&self) -> u64 {
        if !self.started {
            return 0;
        }
        let last = self.start_us;
        match (self.source, self.pulse_present) {
            (TimeSource::TimePulse, true) => last + PULSE_PERIOD_US,
            (TimeSource::TimePulse, false) => last + TIMEOUT_US,
            (TimeSource::Timer, false) => last + TIMER_PERIOD_US,
            // The pulse is back: its next edge starts the cycle and disables the TIMER.
            (TimeSource::Timer, true) => (last / PULSE_PERIOD_US + 1) * PULSE_PERIOD_US,
        }
    }

    fn apply_events(&mut self, t_s: f64, notes: &mut Vec<String>, corrupt: &mut u32) {
        while let Some(e) = self.events.get(self.next_event).cloned() {
            if e.at_s > t_s {
                break;
            }
            self.next_event += 1;
            if let Some(p) = e.rc_switch {
                self.rc_switch = p;
                self.rc_switch_us = None;
                notes.push(format!("RC switch to {p:?}"));
            }
            if let Some(us) = e.rc_switch_us {
                self.rc_switch_us = Some(us);
                notes.push(format!("RC switch pulse {us} us"));
            }
            if let Some(p) = e.rc_signal {
                self.rc_present = p == Presence::Ok;
                notes.push(format!("RC signal {p:?}"));
            }
            if let Some(p) = e.timepulse {
                self.pulse_present = p == Presence::Ok;
                notes.push(format!("TIMEPULSE2 {p:?}"));
            }
            if let Some(d) = e.dsp {
                self.dsp_alive = d == DspState::Ok;
                notes.push(format!("DSP {d:?}"));
            }
            if let Some(p) = e.gps {
                self.gps_present = p == Presence::Ok;
                notes.push(format!("GPS {p:?}"));
            }
            if let Some(p) = e.gyro {
                self.gyro_present = p == Presence::Ok;
                notes.push(format!("gyro {p:?}"));
            }
            if let Some(l) = e.link {
                self.link_up = l == LinkState::Up;
                notes.push(format!("head link {l:?}"));
            }
            if let Some(n) = e.corrupt_bytes {
                *corrupt = corrupt.saturating_add(n);
                notes.push(format!("{n} corrupt bytes"));
            }
            if let Some(f) = e.flight.as_deref().and_then(Flight::from_name) {
                self.head.set_flight(f);
                self.next_flight = None;
                notes.push(format!("flight {}", f.name()));
            }
        }
    }

    /// Runs one cycle: timing, scenario events, selector and outputs, aircraft step, sensor
    /// reads, GPS, the head's filter, the frame.
    pub fn cycle(&mut self) -> Cycle {
        let start_us = self.next_start();
        let new_source = if !self.started || self.pulse_present {
            TimeSource::TimePulse
        } else {
            TimeSource::Timer
        };
        let switched = self.started && new_source != self.source;
        self.source = new_source;
        self.start_us = start_us;
        let first = !self.started;
        self.started = true;

        let mut notes = Vec::new();
        let mut corrupt = 0;
        let t_s = self.head.simulator().t_s();
        self.apply_events(t_s, &mut notes, &mut corrupt);
        if let Some((at_s, f)) = self.next_flight
            && t_s >= at_s
        {
            self.head.set_flight(f);
            self.next_flight = None;
            notes.push(format!("flight {} from now on", f.name()));
        }

        // RC receiver: the safety pilot flies what the script's autopilot would.
        let sim = self.head.simulator();
        let (targets, scripted) = self.head.flight().schedule(sim.t_s(), sim);
        // Parked, the pilot's sticks are neutral and the throttle closed.
        let pilot = if self.head.flight() == Flight::Parked {
            ServoCommand::default()
        } else {
            scripted.apply(sim.autopilot_command(&targets))
        };
        let sticks_us = if self.rc_present {
            command_to_us(&pilot)
        } else {
            [0; 4]
        };
        // A switch wired to an RC input takes that input's place in the frame; the stick it
        // replaces still flies the simulated aircraft (a real receiver has more channels).
        let mut rc_in_us = sticks_us;
        let switch_input = usize::from(self.scenario.rc_switch_channel).checked_sub(1);
        if let Some(input) = switch_input.and_then(|i| rc_in_us.get_mut(i))
            && self.rc_present
        {
            *input = self.rc_switch_us.unwrap_or(match self.rc_switch {
                SwitchPosition::Manual => RC_SWITCH_MANUAL_US,
                SwitchPosition::Auto => RC_SWITCH_AUTO_US,
            });
        }

        // Downlink freshness and the selector (Table 3.3).
        self.cycles_since_downlink = self.cycles_since_downlink.saturating_add(u32::from(!first));
        let fresh = self.cycles_since_downlink <= DOWNLINK_FRESH_CYCLES;
        let downlink = self.downlink.filter(|_| fresh);
        // No RC pulse on the switch channel reads as Manual.
        let switch_manual = self.rc_switch == SwitchPosition::Manual || !self.rc_present;
        // The DSP's side of the selector: it toggles the heartbeat pin only while its main
        // routine runs *and* a fresh downlink asks for Auto, so that the gateway's Manual
        // request (or its silence) forces the hardware to Manual: the hardware itself only
        // ANDs the pin with the pilot's switch (Table 3.3).
        let wants_auto = downlink.is_some_and(|d| d.requested_mode == RequestedMode::Auto);
        self.pin_alive = self.dsp_alive && wants_auto;
        let auto_active = self.pin_alive && !switch_manual;
        let actuators = downlink.map_or([None; 8], |d| d.actuator_us);
        for i in 0..4 {
            let from = if auto_active { actuators[i] } else { None };
            // Without a pulse (lost RC in Manual, or no value in Auto) fall back to the RC
            // receiver, and hold the last output when that has no pulse either.
            self.outputs_us[i] = from
                .or((sticks_us[i] != 0).then_some(sticks_us[i]))
                .unwrap_or(self.outputs_us[i]);
        }
        for (out, a) in self.outputs_us.iter_mut().zip(actuators).skip(4) {
            *out = a.unwrap_or(AUX_FAILSAFE_US);
        }
        let mut out14 = [0u16; 4];
        out14.copy_from_slice(&self.outputs_us[..4]);
        let command = us_to_command(&out14);
        let tick = self.head.tick_with(&ServoOverride::all(command));

        // Commands.
        self.handle_command(downlink.as_ref());

        let uplink = self.frame(
            &tick,
            start_us,
            switched,
            rc_in_us,
            downlink.as_ref(),
            auto_active,
        );
        if self.dsp_alive {
            self.heartbeat = self.heartbeat.wrapping_add(1);
        }
        self.cycle = self.cycle.wrapping_add(1);
        self.seq = self.seq.wrapping_add(1);
        Cycle {
            uplink,
            start_us,
            truth: tick.truth,
            send: self.link_up,
            corrupt_bytes: corrupt,
            notes,
        }
    }

    fn handle_command(&mut self, downlink: Option<&Downlink>) {
        if self.calibration_left > 0 {
            self.calibration_left -= 1;
            if self.calibration_left == 0 {
                self.ack.result = AckResult::Done;
            }
        }
        let Some(d) = downlink else { return };
        if d.command == HeadCommand::None || self.last_cmd_seq == Some(d.cmd_seq) {
            return;
        }
        self.last_cmd_seq = Some(d.cmd_seq);
        let result = match d.command {
            HeadCommand::None => return,
            HeadCommand::GyroCalibrate { cycles } => {
                if cycles == 0 {
                    AckResult::BadArgument
                } else if self.calibration_left > 0 {
                    AckResult::Busy
                } else {
                    self.calibration_left = cycles;
                    AckResult::InProgress
                }
            }
            HeadCommand::SetAccelRange { code } => {
                if code > 0x07 {
                    AckResult::BadArgument
                } else {
                    self.ranges.accel_range = (code & 0x03) as u8;
                    self.ranges.accel_full_res = code & 0x04 != 0;
                    AckResult::Done
                }
            }
            HeadCommand::SetMagGain { gain } => {
                if gain > 7 {
                    AckResult::BadArgument
                } else {
                    self.ranges.mag_gain = gain as u8;
                    AckResult::Done
                }
            }
            HeadCommand::ResetFilter => {
                self.filter.reset();
                AckResult::Done
            }
            HeadCommand::SelectFilter { filter_id } => {
                let name = match filter_id {
                    1 => Some("nlcf"),
                    2 => Some("ekf7s"),
                    3 => Some("mekf4s"),
                    4 => Some("mekf7s"),
                    _ => None,
                };
                match name.and_then(|n| estimator::filters::by_name(n, &self.filter_settings).ok())
                {
                    Some(f) => {
                        self.filter = f;
                        self.filter_id = filter_id as u8;
                        AckResult::Done
                    }
                    None => AckResult::BadArgument,
                }
            }
            HeadCommand::Other { .. } => AckResult::UnknownCommand,
        };
        let (cmd_id, _, _) = d.command.to_wire();
        self.ack = CommandAck {
            seq: d.cmd_seq,
            cmd_id,
            result,
        };
    }

    fn imu_counts(&self, tick: &HeadTick) -> ImuCounts {
        let r = self.ranges;
        let a_lsb = r.accel_m_s2_per_lsb();
        let accel_max = i32::from(r.accel_max_counts());
        let accel_counts = tick.accel.value.map(|v| {
            let c = (v / a_lsb).round();
            if c.is_finite() {
                c.clamp(-f64::from(accel_max + 1), f64::from(accel_max)) as i16
            } else {
                0
            }
        });
        let g_lsb = r.gyro_rad_s_per_lsb().unwrap_or(1.0);
        let gyro_counts = tick.gyro.value.map(|v| {
            if !self.gyro_present {
                return 0;
            }
            let c = (v / g_lsb).round();
            if c.is_finite() {
                c.clamp(-32768.0, 32767.0) as i16
            } else {
                0
            }
        });
        // The estimator's magnetometer model quantises at 0.12 µT; the head runs the
        // HMC5883L at GN = 3 (660 LSB/Ga), so re-express the field in that gain's counts,
        // with the part's overflow code beyond its 12-bit output.
        let m_lsb = r.mag_ut_per_lsb();
        let mut mag_counts = [0i16; 3];
        for (i, v) in tick.mag.value.iter().enumerate() {
            let c = (v / m_lsb).round();
            mag_counts[i] = if c.is_finite() && (-2048.0..=2047.0).contains(&c) {
                c as i16
            } else {
                MAG_OVERFLOW_COUNTS
            };
        }
        if mag_counts.contains(&MAG_OVERFLOW_COUNTS) {
            mag_counts = [MAG_OVERFLOW_COUNTS; 3];
        }
        let mut ranges = r;
        if !self.gyro_present {
            // The DSP reads FS_SEL back from the part; a part that does not answer reads 0,
            // which no valid configuration has (the gateway then has no gyro scale).
            ranges.gyro_fs_sel = 0;
        }
        ImuCounts {
            accel_counts: [accel_counts[0], accel_counts[1], accel_counts[2]],
            gyro_counts: [gyro_counts[0], gyro_counts[1], gyro_counts[2]],
            mag_counts,
            ranges,
        }
    }

    /// The simulated receiver writes GGA and VTG for the fix; the DSP parses them.
    fn gps_nmea(&mut self, tick: &HeadTick) {
        let Some(fix) = tick.gps else { return };
        let utc_ms = self.utc_start_ms + fix.t_us / 1000;
        let ms_of_day = (utc_ms % 86_400_000) as u32;
        let valid = fix.valid && self.gps_present;
        let gga = Gga {
            talker: Talker::Gps,
            utc_time: UtcTime::from_ms_of_day(ms_of_day),
            lat_deg: valid.then_some(fix.lat_deg),
            lon_deg: valid.then_some(fix.lon_deg),
            fix_quality: if valid {
                FixQuality::Gps
            } else {
                FixQuality::Invalid
            },
            satellites: Some(if valid { fix.satellites } else { 0 }),
            hdop: valid.then_some(fix.hdop as f32),
            alt_msl_m: valid.then_some(fix.alt_msl_m as f32),
            geoid_separation_m: valid.then_some(50.0),
        };
        let vtg = Vtg {
            talker: Talker::Gps,
            course_true_deg: valid.then_some(fix.course_rad.to_degrees() as f32),
            speed_over_ground_m_s: valid.then_some(fix.speed_over_ground_m_s as f32),
        };
        let mut bytes = Vec::with_capacity(160);
        for s in [Sentence::Gga(gga), Sentence::Vtg(vtg)] {
            match links::nmea::encode(&s) {
                Ok(buf) => bytes.extend_from_slice(buf.as_bytes()),
                Err(e) => tracing::debug!(error = %e, "simulated GPS sentence not encoded"),
            }
        }
        self.gps.push(&bytes, |_| {});
    }

    fn frame(
        &mut self,
        tick: &HeadTick,
        start_us: u64,
        switched: bool,
        rc_in_us: [u16; 4],
        downlink: Option<&Downlink>,
        auto_active: bool,
    ) -> Uplink {
        let imu = self.imu_counts(tick);
        self.gps_nmea(tick);
        let solution = self.gps.aggregator.sample_for_cycle();
        let gps = solution.map_or_else(Default::default, |(s, new)| s.to_frame(new));

        // The head's own filter, on what it read.
        let gyro = imu.gyro_rad_s().unwrap_or([0.0; 3]);
        let sample = ImuSample {
            t_us: u64::from(self.cycle) * crate::adapter::CYCLE_US,
            gyro_rad_s: gyro.into(),
            accel_m_s2: imu.accel_m_s2().into(),
            mag_ut: imu.mag_ut().map(Into::into),
        };
        self.filter.update_imu(&sample);
        if gps.new_this_cycle && gps.gga_valid && gps.vtg_valid {
            self.filter.update_gps(&GpsSample {
                t_us: sample.t_us,
                speed_over_ground_m_s: f64::from(gps.sog_cm_s) / 100.0,
                course_rad: (f64::from(gps.course_cdeg) / 100.0).to_radians(),
                alt_msl_m: f64::from(gps.alt_msl_mm) / 1000.0,
            });
        }
        let st = self.filter.status();
        let e = quat_to_wxyz(self.filter.attitude().quaternion());
        let b = self.filter.gyro_bias_rad_s();
        let bias = |x: f64| (x * 1e4).round().clamp(-32768.0, 32767.0) as i16;
        let attitude = HeadAttitude {
            q_x32767: HeadAttitude::quantise_quaternion([e[0], e[1], e[2], e[3]]),
            gyro_bias_e4_rad_s: [bias(b.x), bias(b.y), bias(b.z)],
            status: HeadFilterStatus {
                initialised: st.initialised,
                healthy: st.healthy,
                accel_used: st.accel_used,
                mag_used: st.mag_used,
                gps_compensation: st.gps_compensation,
                filter_id: self.filter_id,
            },
        };

        // Time.
        let utc_ms = self.utc_start_ms + start_us / 1000;
        let (week, tow) = unix_ms_to_gps(utc_ms);
        let gps_time_known = self.gps_present || self.source == TimeSource::TimePulse;

        // ADC.
        let t_min = tick.truth.t_us as f64 * 1e-6 / 60.0;
        let bat = &self.scenario.battery;
        let throttle = tick.truth.surfaces.throttle;
        let (pg, ag) = &self.battery_gains;
        let ir =
            |angle: f64| ((1.5 + 0.8 * angle.sin()) / links::frame::ADC_V_PER_COUNT).round() as u16;
        let adc = AdcCounts {
            ir_horizon_counts: [
                ir(tick.truth.euler.roll_rad),
                ir(tick.truth.euler.pitch_rad),
            ],
            proc_battery_counts: [
                pg.voltage
                    .counts_for(bat.proc_voltage_v - bat.drain_v_per_min * t_min),
                pg.current.counts_for(bat.proc_current_a),
            ],
            act_battery_counts: [
                ag.voltage
                    .counts_for(bat.act_voltage_v - bat.drain_v_per_min * t_min - 0.3 * throttle),
                ag.current.counts_for(bat.act_current_a + 12.0 * throttle),
            ],
        };

        let mut ok = SensorBits::ALL.0;
        if imu.mag_counts.contains(&MAG_OVERFLOW_COUNTS) {
            ok &= !SensorBits::MAG;
        }
        if !gps.gga_valid {
            ok &= !SensorBits::GPS;
        }
        if !self.rc_present {
            ok &= !SensorBits::RC;
        }
        if !self.gyro_present {
            ok &= !SensorBits::GYRO;
        }
        let stale = if gps.new_this_cycle || !gps.gga_valid {
            0
        } else {
            SensorBits::GPS
        };

        Uplink {
            seq: self.seq,
            timing: Timing {
                cycle: self.cycle,
                gps_tow_ms: gps_time_known.then_some(tow),
                gps_week: gps_time_known.then_some(week),
                source: self.source,
                source_switched: switched,
                heartbeat: self.heartbeat,
            },
            imu,
            air: AirData {
                baro_pressure_pa: tick
                    .baro
                    .pressure_pa
                    .round()
                    .clamp(0.0, f64::from(u32::MAX)) as u32,
                baro_temp_c_x10: (tick.baro.temperature_c * 10.0)
                    .round()
                    .clamp(-32768.0, 32767.0) as i16,
                diff_pressure_counts: AirData::diff_pressure_counts_for(
                    tick.diff_pressure.pressure_pa,
                ),
            },
            adc,
            gps,
            attitude,
            rc_in_us,
            servo_out_us: self.outputs_us,
            selector: SelectorState {
                heartbeat_ok: self.pin_alive,
                rc_switch_manual: self.rc_switch == SwitchPosition::Manual || !self.rc_present,
                auto_active,
                auto_requested: downlink.is_some_and(|d| d.requested_mode == RequestedMode::Auto),
                rc_present: self.rc_present,
                downlink_fresh: downlink.is_some(),
                downlink_version_mismatch: self.version_mismatch,
            },
            health: Health {
                sensor_ok: SensorBits(ok),
                sensor_stale: SensorBits(stale),
                i2c_errors: [0; 5],
            },
            ack: self.ack,
            last_downlink_seq: self.downlink.map_or(0, |d| d.seq),
            downlink_errors: self.downlink_errors,
        }
    }
}

/// How [`run`] paces the head.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// Simulated seconds per wall-clock second (1 = real time, the head's 50 Hz).
    pub speed: f64,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { speed: 1.0 }
    }
}

/// Drives `sim` on its own clock over `link` (the head's end) until `shutdown`: one uplink
/// frame per cycle, downlink bytes fed back. Scenario notes go to the log and, if given, to
/// `events`; each cycle's true state, if given, to `truth`.
///
/// The head runs on a thread of its own, sleeping with the operating system's
/// high-resolution timer rather than tokio's millisecond timer wheel: each cycle is computed
/// about a millisecond early and its frame leaves at the cycle's start, so that the frame's
/// arrival times carry the head's own period (the 20.1 ms TIMEOUT cycle and the pulse's return
/// are each 100 µs off the 20.0 ms rhythm, which a 1 ms timer would hide).
pub async fn run(
    sim: SimHead,
    link: LinkHandle,
    options: RunOptions,
    shutdown: CancellationToken,
    events: Option<mpsc::Sender<HeadEvent>>,
    truth: Option<watch::Sender<SimTruth>>,
) {
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let stop = shutdown.clone();
    let spawned = std::thread::Builder::new()
        .name("sim-head".into())
        .spawn(move || {
            run_blocking(sim, link, options, &stop, events.as_ref(), truth.as_ref());
            let _ = done_tx.send(());
        });
    match spawned {
        Ok(_) => {
            let _ = done_rx.await;
        }
        Err(e) => tracing::error!(error = %e, "simulated head thread not started"),
    }
}

/// How early a cycle is computed before its frame is due.
const COMPUTE_AHEAD: Duration = Duration::from_millis(2);

fn sleep_until(deadline: std::time::Instant, shutdown: &CancellationToken) {
    loop {
        let now = std::time::Instant::now();
        if now >= deadline || shutdown.is_cancelled() {
            return;
        }
        // Wake at least every 50 ms to notice a shutdown.
        std::thread::sleep((deadline - now).min(Duration::from_millis(50)));
    }
}

fn run_blocking(
    mut sim: SimHead,
    mut link: LinkHandle,
    options: RunOptions,
    shutdown: &CancellationToken,
    events: Option<&mpsc::Sender<HeadEvent>>,
    truth: Option<&watch::Sender<SimTruth>>,
) {
    let speed = if options.speed.is_finite() && options.speed > 0.0 {
        options.speed
    } else {
        1.0
    };
    let t0 = std::time::Instant::now();
    let at = |head_us: u64| t0 + Duration::from_secs_f64(head_us as f64 * 1e-6 / speed);
    let mut buf = [0u8; links::frame::MAX_FRAME_LEN];
    let mut garbage_state: u32 = 0x9E37_79B9;
    while !shutdown.is_cancelled() {
        let due = at(sim.next_start_us());
        sleep_until(due.checked_sub(COMPUTE_AHEAD).unwrap_or(due), shutdown);
        loop {
            match link.rx.try_recv() {
                Ok(LinkEvent::Data(bytes)) => sim.on_downlink_bytes(&bytes),
                Ok(_) => {}
                Err(mpsc::error::TryRecvError::Empty) => break,
                Err(mpsc::error::TryRecvError::Disconnected) => return,
            }
        }
        let c = sim.cycle();
        if let Some(tx) = truth {
            // Published before the frame leaves, so the gateway finds this cycle's truth when
            // it has decoded this cycle's frame.
            tx.send_replace(SimTruth::from_truth(c.uplink.timing.cycle, &c.truth));
        }
        for n in &c.notes {
            tracing::info!(event = %n, t_s = c.truth.t_us as f64 * 1e-6, "simulated head");
            if let Some(tx) = events {
                let _ = tx.try_send(HeadEvent::Sim { message: n.clone() });
            }
        }
        if !c.send {
            continue;
        }
        let mut out = Vec::with_capacity(c.corrupt_bytes as usize + buf.len());
        for _ in 0..c.corrupt_bytes {
            // xorshift: garbage that is not all zeros, deterministic.
            garbage_state ^= garbage_state << 13;
            garbage_state ^= garbage_state >> 17;
            garbage_state ^= garbage_state << 5;
            out.push(garbage_state as u8);
        }
        match Frame::Uplink(c.uplink).encode(&mut buf) {
            Ok(n) => {
                let from = out.len();
                out.extend_from_slice(&buf[..n]);
                if c.corrupt_bytes > 0 {
                    // Damage this cycle's frame too (a payload byte: bad CRC).
                    out[from + links::frame::HEADER_LEN + 3] ^= 0x5A;
                }
            }
            Err(e) => tracing::error!(error = %e, "uplink frame not encoded"),
        }
        sleep_until(due, shutdown);
        // A full queue means the gateway is not reading: drop this cycle's frame.
        let _ = link.tx.try_send(Bytes::from(out));
    }
}
