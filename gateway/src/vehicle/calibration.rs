//! Pre-flight calibration (MAV_CMD_PREFLIGHT_CALIBRATION) of what the gateway itself can
//! calibrate from the head's samples at rest: the gyro's zero-rate offsets, the airspeed
//! sensor's zero offset and the board's level (its mounting trim). Each averages [`SAMPLES`]
//! head frames (2 s at 50 Hz) of an aircraft standing still and fails, changing nothing, if it
//! moved, if the samples stop coming or if the offset is beyond what the sensor can have.
//!
//! This module only measures; the vehicle stores the results as ArduPilot's parameters
//! (`INS_GYROFFS_X/Y/Z`, rad/s, `ARSPD_OFFSET`, Pa, `AHRS_TRIM_X/Y`, rad), which the adapter
//! applies to the head's samples and the attitude ([`crate::adapter::SensorOffsets`]), and
//! tells the progress in PX4's
//! `[cal]` texts, which MAVSDK's calibration plugin and QGroundControl parse
//! ([`started_text`] and the others).

use nalgebra::Vector3;

use mavlink::dialects::development::{MavResult, MavSeverity};

use super::{Dest, Outgoing, params};
use crate::adapter::SensorOffsets;
use crate::state::{GpsFixType, VehicleState};
use estimator::math::{Euler, quaternion_to_euler};
use links::frame::SensorBits;

/// Head frames averaged by one calibration (2 s at 50 Hz).
pub const SAMPLES: u32 = 100;
/// A calibration without [`SAMPLES`] usable frames by this long after its start fails, µs.
pub const DEADLINE_US: u64 = 5_000_000;
/// Still means each gyro axis's standard deviation over the samples under this, rad/s
/// (0.5 °/s; a MEMS gyro at rest is a few hundredths).
pub const STILL_GYRO_STD_RAD_S: f64 = 0.5 * std::f64::consts::PI / 180.0;
/// ... and each accelerometer axis's under this, m/s² (a running engine shakes more).
pub const STILL_ACCEL_STD_M_S2: f64 = 0.3;
/// ... and, for the level, each reported angle's under this, rad (0.5°).
pub const STILL_ATTITUDE_STD_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;
/// ... and, with a 3-D fix, the ground speed under this on every sample, m/s.
pub const STILL_GROUND_SPEED_M_S: f64 = 1.0;
/// The largest gyro offset accepted, rad/s (40.1 °/s: the ITG-3200's zero-rate tolerance is
/// ±40 °/s).
pub const GYRO_OFFSET_MAX_RAD_S: f64 = 0.7;
/// The largest airspeed offset accepted, Pa: 100 Pa reads 12.8 m/s, more than an HSC ±10 mbar
/// is off by (2 % of its span, 40 Pa); more is wind on an uncovered pitot, or flight.
pub const AIRSPEED_OFFSET_MAX_PA: f64 = 100.0;
/// The largest level trim accepted on either axis, rad (10°, ArduPilot's `AHRS_TRIM` range):
/// more is a board mounted crooked, or an aircraft not standing level.
pub const LEVEL_TRIM_MAX_RAD: f64 = 0.1745;

/// What is calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// The gyro's zero-rate offsets.
    Gyro,
    /// The airspeed (differential-pressure) sensor's zero offset.
    Airspeed,
    /// The board's roll and pitch on the aircraft standing level (its mounting trim).
    Level,
}

impl Kind {
    /// The sensor's name in the `[cal]` texts.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Gyro => "gyro",
            Kind::Airspeed => "airspeed",
            Kind::Level => "level",
        }
    }
}

/// Why a calibration failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Failure {
    /// The aircraft moved (or its engine shook it) during the samples.
    Moving,
    /// The head's samples stopped (link lost, sensor unread) before enough came.
    NoData,
    /// The offset is beyond what the sensor can have.
    OutOfRange,
}

impl Failure {
    /// The reason in the `[cal] calibration failed: …` text.
    pub fn reason(self) -> &'static str {
        match self {
            Failure::Moving => "moving, keep it still",
            Failure::NoData => "no sensor data",
            Failure::OutOfRange => "offset out of range",
        }
    }
}

/// What a head frame or a poll made of a running calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// Half of the samples are in: progress, percent.
    Progress(u8),
    /// Done: the gyro's zero-rate offsets, rad/s.
    Gyro(Vector3<f64>),
    /// Done: the airspeed sensor's zero offset, Pa.
    Airspeed(f64),
    /// Done: the board's level trim, roll and pitch, rad.
    Level {
        /// Roll, rad.
        roll_rad: f64,
        /// Pitch, rad.
        pitch_rad: f64,
    },
    /// Failed; nothing is to change.
    Failed(Kind, Failure),
}

/// Running mean and spread (Welford's).
#[derive(Debug, Clone, Copy, Default)]
struct Spread {
    n: u32,
    mean: Vector3<f64>,
    m2: Vector3<f64>,
}

impl Spread {
    fn add(&mut self, x: &Vector3<f64>) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / f64::from(self.n);
        self.m2 += d.component_mul(&(x - self.mean));
    }

    /// The largest per-axis standard deviation.
    fn max_std(&self) -> f64 {
        if self.n < 2 {
            return 0.0;
        }
        (self.m2 / f64::from(self.n - 1)).max().max(0.0).sqrt()
    }
}

#[derive(Debug, Clone, Copy)]
struct Run {
    kind: Kind,
    started_us: u64,
    /// The head cycle of the last sample (a state delivered again, as on a lost link, is no
    /// new sample).
    last_cycle: Option<u32>,
    gyro: Spread,
    accel: Spread,
    diff_pressure: Spread,
    /// The reported roll and pitch (x, y).
    attitude: Spread,
    moved: bool,
}

/// The calibration under way, if any.
#[derive(Debug, Clone, Copy, Default)]
pub struct Calibration {
    run: Option<Run>,
}

impl Calibration {
    /// What is being calibrated now.
    pub fn running(&self) -> Option<Kind> {
        self.run.map(|r| r.kind)
    }

    /// Starts calibrating `kind` at `now_us`; false (and nothing changes) while another runs.
    pub fn start(&mut self, kind: Kind, now_us: u64) -> bool {
        if self.run.is_some() {
            return false;
        }
        self.run = Some(Run {
            kind,
            started_us: now_us,
            last_cycle: None,
            gyro: Spread::default(),
            accel: Spread::default(),
            diff_pressure: Spread::default(),
            attitude: Spread::default(),
            moved: false,
        });
        true
    }

    /// When the calibration under way fails for want of samples, µs.
    pub fn deadline_us(&self) -> Option<u64> {
        self.run.map(|r| r.started_us.saturating_add(DEADLINE_US))
    }

    /// Stops the calibration under way (nothing changes); what it was.
    pub fn cancel(&mut self) -> Option<Kind> {
        self.run.take().map(|r| r.kind)
    }

    /// One head frame. `applied` is what the state already has taken off or turned: the
    /// new offsets are the applied ones plus what the sensors still read, the new trim the
    /// applied one turned by the attitude still reported.
    pub fn on_state(&mut self, s: &VehicleState, applied: &SensorOffsets) -> Option<Outcome> {
        let run = self.run.as_mut()?;
        let fresh = |bits: u8| s.sensors_ok.has(bits) && s.sensors_stale.0 & bits == 0;
        let e = &s.attitude.euler;
        let finite = s.imu.accel_m_s2.iter().all(|x| x.is_finite())
            && s.imu.gyro_rad_s.iter().all(|x| x.is_finite())
            && s.air.diff_pressure_pa.is_finite()
            && e.roll_rad.is_finite()
            && e.pitch_rad.is_finite();
        // The accelerometer tells stillness for all three; each needs its own sensor too,
        // read afresh this cycle.
        let usable = s.link.connected
            && finite
            && run.last_cycle != Some(s.cycle)
            && fresh(SensorBits::ACCEL)
            && match run.kind {
                Kind::Gyro => s.imu.gyro_read && fresh(SensorBits::GYRO),
                Kind::Airspeed => fresh(SensorBits::DIFF_PRESSURE),
                Kind::Level => s.attitude.healthy,
            };
        if !usable {
            return None;
        }
        run.last_cycle = Some(s.cycle);
        run.moved |= moving_over_ground(s);
        // Flying through the air (no fix to tell): moving, but for the airspeed sensor, whose
        // very reading is what is being calibrated.
        run.moved |= run.kind != Kind::Airspeed && super::telemetry::in_air(s);
        run.accel.add(&s.imu.accel_m_s2);
        if s.imu.gyro_read {
            run.gyro.add(&s.imu.gyro_rad_s);
        }
        run.diff_pressure
            .add(&Vector3::new(s.air.diff_pressure_pa, 0.0, 0.0));
        let e = &s.attitude.euler;
        run.attitude
            .add(&Vector3::new(e.roll_rad, e.pitch_rad, 0.0));
        let n = run.accel.n;
        if n == SAMPLES / 2 {
            return Some(Outcome::Progress(50));
        }
        if n < SAMPLES {
            return None;
        }
        let run = self.run.take()?;
        // For the level, the attitude it averages must hold still too (a roll that wraps at
        // ±180° on an aircraft on its back would average to level).
        let moved = run.moved
            || run.gyro.max_std() > STILL_GYRO_STD_RAD_S
            || run.accel.max_std() > STILL_ACCEL_STD_M_S2
            || (run.kind == Kind::Level && run.attitude.max_std() > STILL_ATTITUDE_STD_RAD);
        if moved {
            return Some(Outcome::Failed(run.kind, Failure::Moving));
        }
        Some(match run.kind {
            Kind::Gyro if (applied.gyro_rad_s + run.gyro.mean).amax() <= GYRO_OFFSET_MAX_RAD_S => {
                Outcome::Gyro(applied.gyro_rad_s + run.gyro.mean)
            }
            Kind::Level => {
                // Reported q_NV = q_NB ⊗ q_VB⁻¹ reads (r, p) at rest: the board's attitude on
                // the aircraft is Euler(r, p, 0) ⊗ q_VB (the small yaw it gains is dropped).
                let left = Euler::new(run.attitude.mean.x, run.attitude.mean.y, 0.0);
                let trim =
                    quaternion_to_euler(&(left.to_quaternion() * applied.board_in_aircraft()));
                if trim.roll_rad.abs().max(trim.pitch_rad.abs()) <= LEVEL_TRIM_MAX_RAD {
                    Outcome::Level {
                        roll_rad: trim.roll_rad,
                        pitch_rad: trim.pitch_rad,
                    }
                } else {
                    Outcome::Failed(run.kind, Failure::OutOfRange)
                }
            }
            Kind::Airspeed => {
                let offset = applied.diff_pressure_pa + run.diff_pressure.mean.x;
                if offset.abs() <= AIRSPEED_OFFSET_MAX_PA {
                    Outcome::Airspeed(offset)
                } else {
                    Outcome::Failed(run.kind, Failure::OutOfRange)
                }
            }
            Kind::Gyro => Outcome::Failed(run.kind, Failure::OutOfRange),
        })
    }

    /// The clock: a calibration still short of its samples [`DEADLINE_US`] after its start
    /// fails.
    pub fn poll(&mut self, now_us: u64) -> Option<Outcome> {
        let run = self.run?;
        if now_us.saturating_sub(run.started_us) < DEADLINE_US {
            return None;
        }
        self.run = None;
        Some(Outcome::Failed(run.kind, Failure::NoData))
    }
}

/// The stored calibration in words, for `gateway check`: each part that is set, or `none
/// stored`.
pub fn describe(o: &SensorOffsets) -> String {
    let mut parts = Vec::new();
    if o.gyro_rad_s != Vector3::zeros() {
        let d = o.gyro_rad_s.map(f64::to_degrees);
        parts.push(format!(
            "gyro offsets {:.2} {:.2} {:.2} deg/s",
            d.x, d.y, d.z
        ));
    }
    if o.diff_pressure_pa != 0.0 {
        parts.push(format!("airspeed offset {:.1} Pa", o.diff_pressure_pa));
    }
    if o.has_trim() {
        parts.push(format!(
            "level trim roll {:.2} pitch {:.2} deg",
            o.trim_roll_rad.to_degrees(),
            o.trim_pitch_rad.to_degrees()
        ));
    }
    if parts.is_empty() {
        "none stored".to_owned()
    } else {
        parts.join(", ")
    }
}

/// Over [`STILL_GROUND_SPEED_M_S`] over the ground, by a 3-D fix.
fn moving_over_ground(s: &VehicleState) -> bool {
    matches!(s.gps.fix, GpsFixType::Fix3d | GpsFixType::Dgps)
        && s.gps.speed_over_ground_m_s > STILL_GROUND_SPEED_M_S
}

/// PX4's start text (version stamp 2), which MAVSDK and QGroundControl wait for.
pub fn started_text(kind: Kind) -> String {
    format!("[cal] calibration started: 2 {}", kind.name())
}

/// PX4's progress text.
pub fn progress_text(percent: u8) -> String {
    format!("[cal] progress <{percent}>")
}

/// PX4's success text.
pub fn done_text(kind: Kind) -> String {
    format!("[cal] calibration done: {}", kind.name())
}

/// PX4's failure text.
pub fn failed_text(failure: Failure) -> String {
    format!("[cal] calibration failed: {}", failure.reason())
}

/// PX4's cancellation text.
pub const CANCELLED_TEXT: &str = "[cal] calibration cancelled";

/// The vehicle's side: the command, the samples, the results stored and told.
impl super::Vehicle {
    /// MAV_CMD_PREFLIGHT_CALIBRATION's `params`: the ACK's result and a text for it (the
    /// start goes to every client, a refusal to the asker `reply`).
    pub(super) fn calibration_request(
        &mut self,
        params: &[f32; 7],
        reply: Dest,
        now_us: u64,
    ) -> (MavResult, Option<(MavSeverity, String, Dest)>) {
        // NaN is a parameter left unset (the command protocol's rule; MAVSDK sends its
        // unused parameters so).
        let set: Vec<usize> = (0..7)
            .filter(|&i| params[i] != 0.0 && !params[i].is_nan())
            .collect();
        let kind = match set.as_slice() {
            // All zero: PX4's (and MAVSDK's) cancellation.
            [] => {
                let text = self.calibration.cancel().map(|_| {
                    (
                        MavSeverity::MAV_SEVERITY_INFO,
                        CANCELLED_TEXT.to_owned(),
                        Dest::All,
                    )
                });
                return (MavResult::MAV_RESULT_ACCEPTED, text);
            }
            [0] if params[0] == 1.0 => Kind::Gyro,
            // The airspeed calibration, and the ground-pressure one: ArduPilot's also zeroes
            // its airspeed sensor (MAVProxy's `calpress`); the barometer needs no ground
            // reference here (its altitudes are pressure altitudes of the standard
            // atmosphere, the position's come from the GPS).
            [5] if params[5] == 2.0 => Kind::Airspeed,
            [2] if params[2] == 1.0 => Kind::Airspeed,
            // Board level (MAVProxy's `ahrstrim`).
            [4] if params[4] == 2.0 => Kind::Level,
            _ => {
                return (
                    MavResult::MAV_RESULT_UNSUPPORTED,
                    Some((
                        MavSeverity::MAV_SEVERITY_WARNING,
                        UNSUPPORTED_TEXT.to_owned(),
                        reply,
                    )),
                );
            }
        };
        let refused = |why: &str| {
            (
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                Some((
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("Calibration refused: {why}"),
                    reply,
                )),
            )
        };
        let Some(s) = &self.state else {
            return refused("no sensor data");
        };
        if self.calibration.running() == Some(kind) {
            // The same request again (its ACK lost): it runs on (and fails by itself if the
            // aircraft has started moving).
            return (MavResult::MAV_RESULT_ACCEPTED, None);
        } else if let Some(why) = self.calibration_blocked(kind == Kind::Airspeed) {
            return refused(why);
        } else if kind == Kind::Airspeed && !s.sensors_ok.has(SensorBits::DIFF_PRESSURE) {
            return refused("no airspeed sensor");
        } else if kind == Kind::Level && !s.attitude.healthy {
            return refused("attitude not ready");
        } else if !self.calibration.start(kind, now_us) {
            return refused("one is running");
        }
        tracing::info!(sensor = kind.name(), "calibration started");
        (
            MavResult::MAV_RESULT_ACCEPTED,
            Some((
                MavSeverity::MAV_SEVERITY_INFO,
                started_text(kind),
                Dest::All,
            )),
        )
    }

    /// Why nothing may be calibrated now, if so: armed, or moving (over 1 m/s over the ground
    /// with a fix), or flying by [`super::telemetry::in_air`]. For the airspeed sensor
    /// (`airspeed`) its own reading does not count, since an offset is what is being set.
    pub(super) fn calibration_blocked(&self, airspeed: bool) -> Option<&'static str> {
        let s = self.state.as_ref();
        if self.armed {
            Some("armed")
        } else if s.is_some_and(moving_over_ground) {
            Some("moving")
        } else if !airspeed && s.is_some_and(super::telemetry::in_air) {
            Some("flying")
        } else {
            None
        }
    }

    /// One head frame for the calibration under way.
    pub(super) fn calibration_on_state(&mut self, state: &VehicleState) {
        // Every head frame comes here: nothing to look up unless one runs.
        if self.calibration.running().is_none() {
            return;
        }
        let applied = params::sensor_offsets(&self.params);
        if let Some(outcome) = self.calibration.on_state(state, &applied) {
            self.calibration_outcome(outcome);
        }
    }

    /// The clock for the calibration, and the parameters it changed, told to every client.
    pub(super) fn calibration_poll(&mut self, now_us: u64, out: &mut Vec<Outgoing>) {
        if let Some(outcome) = self.calibration.poll(now_us) {
            self.calibration_outcome(outcome);
        }
        for index in std::mem::take(&mut self.pending_params) {
            out.push(Outgoing {
                dest: Dest::All,
                msg: self.param_value(index),
            });
        }
    }

    /// The offsets in the parameters changed (by a calibration or a PARAM_SET): the head side
    /// takes them, and restarts its filter if the gyro's changed. A calibration under way
    /// would mix samples taken with the old and the new offsets: it is cancelled.
    pub(super) fn sensor_offsets_changed(&mut self, gyro: bool, out: &mut Vec<Outgoing>) {
        self.queue_sensor_update(gyro);
        if self.calibration.cancel().is_some() {
            out.extend(self.statustext_to(
                Dest::All,
                MavSeverity::MAV_SEVERITY_INFO,
                CANCELLED_TEXT,
            ));
        }
    }

    fn calibration_outcome(&mut self, outcome: Outcome) {
        let info = MavSeverity::MAV_SEVERITY_INFO;
        match outcome {
            Outcome::Progress(percent) => self.pending_text.push((info, progress_text(percent))),
            Outcome::Gyro(offsets) => {
                let values = [0, 1, 2].map(|i| (params::INS_GYROFFS[i], offsets[i] as f32));
                if !self.store_calibration(&values) {
                    return;
                }
                let deg = offsets.map(f64::to_degrees);
                tracing::info!(
                    x_deg_s = deg.x,
                    y_deg_s = deg.y,
                    z_deg_s = deg.z,
                    "gyro calibrated"
                );
                // The figures first: the done text ends MAVSDK's and QGroundControl's wait.
                self.pending_text.push((
                    info,
                    format!("Gyro offsets {:.2} {:.2} {:.2} deg/s", deg.x, deg.y, deg.z),
                ));
                self.pending_text.push((info, done_text(Kind::Gyro)));
            }
            Outcome::Airspeed(offset_pa) => {
                if !self.store_calibration(&[(params::ARSPD_OFFSET, offset_pa as f32)]) {
                    return;
                }
                tracing::info!(offset_pa, "airspeed sensor calibrated");
                self.pending_text
                    .push((info, format!("Airspeed offset {offset_pa:.1} Pa")));
                self.pending_text.push((info, done_text(Kind::Airspeed)));
            }
            Outcome::Level {
                roll_rad,
                pitch_rad,
            } => {
                let values = [
                    (params::AHRS_TRIM[0], roll_rad as f32),
                    (params::AHRS_TRIM[1], pitch_rad as f32),
                ];
                if !self.store_calibration(&values) {
                    return;
                }
                let (roll, pitch) = (roll_rad.to_degrees(), pitch_rad.to_degrees());
                tracing::info!(roll_deg = roll, pitch_deg = pitch, "level calibrated");
                self.pending_text.push((
                    info,
                    format!("Level trim roll {roll:.2} pitch {pitch:.2} deg"),
                ));
                self.pending_text.push((info, done_text(Kind::Level)));
            }
            Outcome::Failed(kind, failure) => {
                tracing::warn!(
                    sensor = kind.name(),
                    reason = failure.reason(),
                    "calibration failed"
                );
                self.pending_text
                    .push((MavSeverity::MAV_SEVERITY_WARNING, failed_text(failure)));
            }
        }
        self.next_poll_us = 0;
    }

    /// A calibration's results into the parameters (stored, told on the next poll) and the
    /// head side; false, and nothing stored, if one is outside its parameter's range (an f32
    /// rounded past the limit).
    fn store_calibration(&mut self, values: &[(&'static str, f32)]) -> bool {
        let in_range = |&(name, value): &(&str, f32)| {
            self.params
                .index_of(name)
                .and_then(|i| self.params.get(i))
                .is_some_and(|p| value >= p.min && value <= p.max)
        };
        if !values.iter().all(in_range) {
            tracing::warn!(?values, "calibration result outside its parameters' ranges");
            self.pending_text.push((
                MavSeverity::MAV_SEVERITY_WARNING,
                failed_text(Failure::OutOfRange),
            ));
            return false;
        }
        for &(name, value) in values {
            match self.params.set(name, value) {
                Ok(index) => self.pending_params.push(index),
                Err(e) => tracing::error!("{e}"),
            }
        }
        if let Err(e) = self.params.save() {
            tracing::error!("{e}");
            self.pending_text.push((
                MavSeverity::MAV_SEVERITY_ERROR,
                "Parameter file write failed".to_owned(),
            ));
        }
        let gyro = values
            .iter()
            .any(|(name, _)| params::INS_GYROFFS.contains(name));
        self.queue_sensor_update(gyro);
        true
    }

    /// The offsets in the parameters, for the head side to take (with a filter restart if
    /// `reset_filter`, or if one not yet taken asked for it).
    pub(super) fn queue_sensor_update(&mut self, reset_filter: bool) {
        self.sensor_update = Some(super::SensorUpdate {
            offsets: params::sensor_offsets(&self.params),
            reset_filter: reset_filter || self.sensor_update.is_some_and(|u| u.reset_filter),
        });
    }
}

/// The answer to a calibration this gateway does not do.
pub const UNSUPPORTED_TEXT: &str = "Calibration: gyro, airspeed and level only";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::VehicleState;

    /// A still aircraft on the ground: 1 g up, the gyro at `gyro`, the airspeed sensor at
    /// `diff_pa`, a 3-D fix at `sog` m/s.
    fn still(gyro: [f64; 3], diff_pa: f64, sog: f64) -> VehicleState {
        let mut s = VehicleState {
            cycle: next_cycle(),
            ..VehicleState::default()
        };
        s.link.connected = true;
        s.imu.accel_m_s2 = Vector3::new(0.0, 0.0, -9.81);
        s.imu.gyro_rad_s = Vector3::from(gyro);
        s.imu.gyro_read = true;
        s.air.diff_pressure_pa = diff_pa;
        s.sensors_ok = SensorBits::ALL;
        s.gps.fix = GpsFixType::Fix3d;
        s.gps.speed_over_ground_m_s = sog;
        s
    }

    /// A head cycle no earlier state had.
    fn next_cycle() -> u32 {
        static CYCLE: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        CYCLE.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    }

    #[test]
    fn only_fresh_healthy_finite_samples_of_a_connected_head_count() {
        let mut c = Calibration::default();
        c.start(Kind::Gyro, 0);
        let applied = SensorOffsets::default();
        let mut counted = 0;
        let mut feed = |c: &mut Calibration, s: &VehicleState| {
            let before = c.run.map(|r| r.accel.n);
            let out = c.on_state(s, &applied);
            let after = c.run.map(|r| r.accel.n);
            if after != before || out.is_some() {
                counted += 1;
            }
        };
        let good = still([0.01; 3], 0.0, 0.0);
        feed(&mut c, &good);
        // The same state again (a lost link delivers the last frame once more).
        feed(&mut c, &good);
        let mut stale = still([0.01; 3], 0.0, 0.0);
        stale.sensors_stale = SensorBits(SensorBits::GYRO);
        feed(&mut c, &stale);
        let mut unhealthy = still([0.01; 3], 0.0, 0.0);
        unhealthy.sensors_ok = SensorBits(SensorBits::ALL.0 & !SensorBits::ACCEL);
        feed(&mut c, &unhealthy);
        let mut lost = still([0.01; 3], 0.0, 0.0);
        lost.link.connected = false;
        feed(&mut c, &lost);
        let mut nan = still([0.01; 3], 0.0, 0.0);
        nan.imu.gyro_rad_s.y = f64::NAN;
        feed(&mut c, &nan);
        let mut unread = still([0.01; 3], 0.0, 0.0);
        unread.imu.gyro_read = false;
        feed(&mut c, &unread);
        assert_eq!(counted, 1, "only the first state counted");
        // Flying through the air without a fix to tell: moving, for the gyro.
        let mut flying = still([0.01; 3], 0.0, 0.0);
        flying.gps.fix = GpsFixType::NoFix;
        flying.air.airspeed_m_s = 17.0;
        c.cancel();
        let states = std::iter::repeat_n(flying, SAMPLES as usize);
        assert_eq!(
            outcome_of(&mut c, Kind::Gyro, &applied, states),
            Some(Outcome::Failed(Kind::Gyro, Failure::Moving))
        );
    }

    fn run(c: &mut Calibration, states: impl Iterator<Item = VehicleState>) -> Vec<Outcome> {
        states
            .filter_map(|s| c.on_state(&s, &SensorOffsets::default()))
            .collect()
    }

    /// Starts `kind`, feeds it `states` (each a new cycle) with `applied` in force, and
    /// returns the last outcome.
    fn outcome_of(
        c: &mut Calibration,
        kind: Kind,
        applied: &SensorOffsets,
        states: impl Iterator<Item = VehicleState>,
    ) -> Option<Outcome> {
        assert!(c.start(kind, 0));
        states
            .filter_map(|mut s| {
                s.cycle = next_cycle();
                c.on_state(&s, applied)
            })
            .last()
    }

    #[test]
    fn gyro_offsets_are_the_mean_of_two_seconds_at_rest() {
        let mut c = Calibration::default();
        assert!(c.start(Kind::Gyro, 0));
        assert!(!c.start(Kind::Airspeed, 0), "one at a time");
        let bias = [-0.0495, 0.0758, -0.0127];
        // Noise of ±0.002 rad/s around the bias.
        let states = (0..SAMPLES).map(|i| {
            let e = if i % 2 == 0 { 0.002 } else { -0.002 };
            still([bias[0] + e, bias[1] - e, bias[2] + e], 0.0, 0.1)
        });
        let outcomes = run(&mut c, states);
        assert_eq!(outcomes[0], Outcome::Progress(50));
        let Outcome::Gyro(offsets) = outcomes[1] else {
            panic!("{outcomes:?}")
        };
        assert!((offsets - Vector3::from(bias)).amax() < 1e-12, "{offsets}");
        assert_eq!(outcomes.len(), 2);
        assert_eq!(c.running(), None);
        // Again, with those offsets already off the state's gyro: what it still reads adds.
        let applied = SensorOffsets {
            gyro_rad_s: offsets,
            ..SensorOffsets::default()
        };
        let states = (0..SAMPLES).map(|_| still([0.001, 0.0, 0.0], 0.0, 0.0));
        let last = outcome_of(&mut c, Kind::Gyro, &applied, states);
        let Some(Outcome::Gyro(again)) = last else {
            panic!("{last:?}")
        };
        assert!(
            (again - offsets - Vector3::new(0.001, 0.0, 0.0)).amax() < 1e-12,
            "{again}"
        );
    }

    #[test]
    fn a_moving_aircraft_fails_and_changes_nothing() {
        // Turned by hand: 2 °/s on one axis for a quarter of the samples.
        let mut c = Calibration::default();
        c.start(Kind::Gyro, 0);
        let states = (0..SAMPLES).map(|i| {
            let r = if i > 70 && i < 95 { 0.035 } else { 0.0 };
            still([0.0, 0.0, r], 0.0, 0.0)
        });
        assert_eq!(
            run(&mut c, states).last(),
            Some(&Outcome::Failed(Kind::Gyro, Failure::Moving))
        );
        // Shaken (an engine running): the accelerometer's spread.
        c.start(Kind::Airspeed, 0);
        let states = (0..SAMPLES).map(|i| {
            let mut s = still([0.0; 3], 3.0, 0.0);
            s.imu.accel_m_s2.x = if i % 2 == 0 { 0.5 } else { -0.5 };
            s
        });
        assert_eq!(
            run(&mut c, states).last(),
            Some(&Outcome::Failed(Kind::Airspeed, Failure::Moving))
        );
        // Taxiing at 2 m/s, however smoothly.
        c.start(Kind::Gyro, 0);
        let states = (0..SAMPLES).map(|_| still([0.0; 3], 0.0, 2.0));
        assert_eq!(
            run(&mut c, states).last(),
            Some(&Outcome::Failed(Kind::Gyro, Failure::Moving))
        );
        // Still again: it passes (the thresholds are not what failed a still aircraft).
        c.start(Kind::Gyro, 0);
        let states = (0..SAMPLES).map(|_| still([0.0; 3], 0.0, 0.9));
        assert!(matches!(run(&mut c, states).last(), Some(Outcome::Gyro(_))));
    }

    #[test]
    fn the_airspeed_offset_adds_to_the_one_already_applied() {
        let mut c = Calibration::default();
        // 20 Pa already taken off, 5 Pa still read: the sensor is 25 Pa off.
        let applied = SensorOffsets {
            diff_pressure_pa: 20.0,
            ..SensorOffsets::default()
        };
        let states = (0..SAMPLES).map(|_| still([0.0; 3], 5.0, 0.0));
        assert_eq!(
            outcome_of(&mut c, Kind::Airspeed, &applied, states),
            Some(Outcome::Airspeed(25.0))
        );
        // 383 Pa is 25 m/s: flying, or wind in the pitot. Refused.
        c.start(Kind::Airspeed, 0);
        let states = (0..SAMPLES).map(|_| still([0.0; 3], 383.0, 0.0));
        assert_eq!(
            run(&mut c, states).last(),
            Some(&Outcome::Failed(Kind::Airspeed, Failure::OutOfRange))
        );
        // A gyro 50 °/s off is no gyro to fly on.
        c.start(Kind::Gyro, 0);
        let states = (0..SAMPLES).map(|_| still([0.0, 0.873, 0.0], 0.0, 0.0));
        assert_eq!(
            run(&mut c, states).last(),
            Some(&Outcome::Failed(Kind::Gyro, Failure::OutOfRange))
        );
    }

    #[test]
    fn unusable_frames_do_not_count_and_the_deadline_ends_it() {
        let mut c = Calibration::default();
        c.start(Kind::Airspeed, 1_000);
        for _ in 0..2 * SAMPLES {
            let mut s = still([0.0; 3], 0.0, 0.0);
            s.sensors_ok = SensorBits(SensorBits::ALL.0 & !SensorBits::DIFF_PRESSURE);
            assert_eq!(c.on_state(&s, &SensorOffsets::default()), None);
        }
        assert_eq!(c.deadline_us(), Some(1_000 + DEADLINE_US));
        assert_eq!(c.poll(1_000 + DEADLINE_US - 1), None);
        assert_eq!(c.running(), Some(Kind::Airspeed));
        assert_eq!(
            c.poll(1_000 + DEADLINE_US),
            Some(Outcome::Failed(Kind::Airspeed, Failure::NoData))
        );
        assert_eq!(c.running(), None);
        assert_eq!(c.poll(1_000 + 2 * DEADLINE_US), None);
        // Cancelled: nothing more comes of it.
        c.start(Kind::Gyro, 0);
        assert_eq!(c.cancel(), Some(Kind::Gyro));
        assert_eq!(
            c.on_state(&still([0.0; 3], 0.0, 0.0), &SensorOffsets::default()),
            None
        );
        assert_eq!(c.cancel(), None);
    }

    #[test]
    fn the_texts_are_px4s_and_fit_a_statustext() {
        for kind in [Kind::Gyro, Kind::Airspeed, Kind::Level] {
            assert!(started_text(kind).starts_with("[cal] calibration started: 2 "));
            assert!(done_text(kind).starts_with("[cal] calibration done: "));
            assert!(started_text(kind).len() <= 50);
        }
        for f in [Failure::Moving, Failure::NoData, Failure::OutOfRange] {
            assert!(failed_text(f).len() <= 50, "{}", failed_text(f));
        }
        assert_eq!(progress_text(50), "[cal] progress <50>");
        assert!(UNSUPPORTED_TEXT.len() <= 50);
    }

    #[test]
    fn the_level_trim_is_the_reported_attitude_at_rest_added_to_the_trim_in_force() {
        let reporting = |roll_deg: f64, pitch_deg: f64| {
            let mut s = still([0.0; 3], 0.0, 0.0);
            s.attitude.healthy = true;
            s.attitude.euler = Euler::from_degrees(roll_deg, pitch_deg, 120.0);
            s
        };
        let level = |c: &mut Calibration, s: &VehicleState, applied: &SensorOffsets| {
            let states = std::iter::repeat_n(*s, SAMPLES as usize);
            outcome_of(c, Kind::Level, applied, states)
        };
        let mut c = Calibration::default();
        // No trim yet, the aircraft reads 2° nose up, 1° right: that is the board's mounting.
        let Some(Outcome::Level {
            roll_rad,
            pitch_rad,
        }) = level(&mut c, &reporting(1.0, 2.0), &SensorOffsets::default())
        else {
            panic!()
        };
        assert!((roll_rad.to_degrees() - 1.0).abs() < 1e-9, "{roll_rad}");
        assert!((pitch_rad.to_degrees() - 2.0).abs() < 1e-9, "{pitch_rad}");
        // With a 2° pitch trim in force it reads 0.5° more: 2.5° in all.
        let applied = SensorOffsets {
            trim_pitch_rad: 2f64.to_radians(),
            ..SensorOffsets::default()
        };
        let Some(Outcome::Level { pitch_rad, .. }) = level(&mut c, &reporting(0.0, 0.5), &applied)
        else {
            panic!()
        };
        assert!((pitch_rad.to_degrees() - 2.5).abs() < 1e-9, "{pitch_rad}");
        // 12°: no board is mounted so, or the aircraft is not standing level.
        assert_eq!(
            level(&mut c, &reporting(0.0, 12.0), &SensorOffsets::default()),
            Some(Outcome::Failed(Kind::Level, Failure::OutOfRange))
        );
        // On its back, the roll flipping between +179.9° and −179.9°: not still, not level.
        let states = (0..SAMPLES).map(|i| reporting(if i % 2 == 0 { 179.9 } else { -179.9 }, 0.0));
        assert_eq!(
            outcome_of(&mut c, Kind::Level, &SensorOffsets::default(), states),
            Some(Outcome::Failed(Kind::Level, Failure::Moving))
        );
        // Without a healthy attitude nothing counts.
        let mut unhealthy = reporting(0.0, 1.0);
        unhealthy.attitude.healthy = false;
        c.start(Kind::Level, 0);
        for _ in 0..SAMPLES {
            unhealthy.cycle = next_cycle();
            assert_eq!(c.on_state(&unhealthy, &SensorOffsets::default()), None);
        }
    }
}
