//! The one module that knows both the head's frames and the estimator: it turns each
//! [`Uplink`] frame into estimator samples (counts → SI with the frame's own ranges), runs the
//! configured attitude filter and fills a [`VehicleState`].
//!
//! What it derives:
//! - IMU in SI from the counts and the frame's `ranges` byte; the magnetometer is left out of
//!   the filter when an axis overflowed or the head marks it unhealthy;
//! - GPS: a [`GpsSample`] for each new solution with a fix, NED velocity (north/east from
//!   speed and course, down from the altitude change between solutions), UTC from the frame's
//!   GPS week and time of week;
//! - air data: barometric altitude (eq. 2.25) and airspeed (eq. 2.26);
//! - batteries from the ADC channels with configurable gains;
//! - the head's mod-256 I2C error counters unwrapped into totals since start;
//! - the attitude from the gateway's filter or, if so configured, the frame's quaternion.

use nalgebra::{UnitQuaternion, Vector3, Vector4};
use serde::Deserialize;

use crate::head::AttitudeConfig;
use crate::state::{
    AirData, Attitude, AttitudeSource, Battery, Gps, GpsFixType, Imu, VehicleState, Vibration,
};
use estimator::filter::{AirSample, AttitudeFilter, GpsSample, ImuSample};
use estimator::filters::{BuildError, FilterSettings};
use estimator::math::{Euler, quat_from_wxyz, quaternion_to_euler};
use links::frame::{ADC_V_PER_COUNT, SensorBits, Uplink};

/// Sea-level standard pressure of eq. 2.25, Pa.
pub const P0_PA: f64 = 101_325.0;
/// Temperature lapse rate of eq. 2.25, K/m.
pub const LAPSE_K_M: f64 = 0.0065;
/// Sea-level temperature of eq. 2.25, K.
pub const T0_K: f64 = 288.16;
/// Exponent of eq. 2.25.
pub const BARO_EXPONENT: f64 = 5.26;
/// Air density of eq. 2.26, kg/m³.
pub const RHO_KG_M3: f64 = 1.225;
/// The head's nominal cycle, µs.
pub const CYCLE_US: u64 = 20_000;

/// GPS time 0 (1980-01-06) on the Unix clock, ms.
const GPS_EPOCH_UNIX_MS: u64 = 315_964_800_000;
/// GPS − UTC, s (since 2017).
pub const GPS_LEAP_SECONDS: u64 = 18;
const WEEK_MS: u64 = 604_800_000;

/// Barometric altitude from static pressure (eq. 2.25 solved for h), m.
pub fn baro_altitude_m(pressure_pa: f64) -> f64 {
    if !(pressure_pa.is_finite() && pressure_pa > 0.0) {
        return 0.0;
    }
    T0_K / LAPSE_K_M * (1.0 - (pressure_pa / P0_PA).powf(1.0 / BARO_EXPONENT))
}

/// Static pressure at an altitude (eq. 2.25), Pa.
pub fn baro_pressure_pa(altitude_m: f64) -> f64 {
    P0_PA * (1.0 - LAPSE_K_M * altitude_m / T0_K).powf(BARO_EXPONENT)
}

/// Airspeed from dynamic pressure (eq. 2.26), m/s; 0 for a negative pressure.
pub fn airspeed_m_s(dynamic_pressure_pa: f64) -> f64 {
    if dynamic_pressure_pa > 0.0 {
        (2.0 * dynamic_pressure_pa / RHO_KG_M3).sqrt()
    } else {
        0.0
    }
}

/// Unix time of a GPS week and time of week, µs.
pub fn gps_to_unix_us(week: u16, tow_ms: u32) -> Option<u64> {
    let gps_ms = u64::from(week) * WEEK_MS + u64::from(tow_ms);
    (GPS_EPOCH_UNIX_MS + gps_ms)
        .checked_sub(GPS_LEAP_SECONDS * 1000)
        .map(|ms| ms * 1000)
}

/// GPS week and time of week of a Unix time in ms.
pub fn unix_ms_to_gps(unix_ms: u64) -> (u16, u32) {
    let gps_ms = (unix_ms + GPS_LEAP_SECONDS * 1000).saturating_sub(GPS_EPOCH_UNIX_MS);
    ((gps_ms / WEEK_MS) as u16, (gps_ms % WEEK_MS) as u32)
}

/// How one ADC channel reads: `value = volts · gain + offset`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelGain {
    /// Units per volt at the ADC pin (V/V for a divider, A/V for a current sense).
    pub gain: f64,
    /// Units at 0 V.
    #[serde(default)]
    pub offset: f64,
}

impl ChannelGain {
    /// The value of `counts`.
    pub fn apply(&self, counts: u16) -> f64 {
        f64::from(counts) * ADC_V_PER_COUNT * self.gain + self.offset
    }

    /// The counts for `value` (what a simulated head writes), saturated to 12 bits.
    pub fn counts_for(&self, value: f64) -> u16 {
        let c = (value - self.offset) / self.gain / ADC_V_PER_COUNT;
        if c.is_finite() {
            c.round().clamp(0.0, 4095.0) as u16
        } else {
            0
        }
    }
}

/// Gains of one battery's voltage and current channels.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BatteryGains {
    /// Voltage channel (divider).
    pub voltage: ChannelGain,
    /// Current channel (sense amplifier).
    pub current: ChannelGain,
}

impl Default for BatteryGains {
    /// A 1:6 divider (18 V full scale) and a 10 A/V current sense.
    fn default() -> Self {
        BatteryGains {
            voltage: ChannelGain {
                gain: 6.0,
                offset: 0.0,
            },
            current: ChannelGain {
                gain: 10.0,
                offset: 0.0,
            },
        }
    }
}

/// The adapter's settings (`[attitude]`, `[filter_settings]`, `[proc_battery]`,
/// `[act_battery]` tables in a config file; each optional).
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdapterConfig {
    /// Attitude source and filter name.
    pub attitude: AttitudeConfig,
    /// The filters' tuning.
    pub filter_settings: FilterSettings,
    /// Processing battery channels.
    pub proc_battery: BatteryGains,
    /// Actuation battery channels.
    pub act_battery: BatteryGains,
}

/// Zero offsets the gateway takes off the head's samples, and the board's mounting trim, as
/// its pre-flight calibration measured them (the vehicle's `INS_GYROFFS_X/Y/Z`,
/// `ARSPD_OFFSET` and `AHRS_TRIM_X/Y` parameters).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorOffsets {
    /// The gyro's zero-rate offsets, rad/s: taken off the state's `imu.gyro_rad_s` (SCALED_IMU,
    /// HIGHRES_IMU) and the rate the attitude filter integrates (RAW_IMU's counts stay as
    /// measured).
    pub gyro_rad_s: Vector3<f64>,
    /// The airspeed sensor's zero offset, Pa: taken off the differential pressure before
    /// the airspeed is computed from it.
    pub diff_pressure_pa: f64,
    /// The board's roll on a level aircraft, rad: the reported attitude and body rates are
    /// the aircraft's, turned from the board's by this trim (the sensors and the filter stay
    /// in the board's axes).
    pub trim_roll_rad: f64,
    /// The board's pitch on a level aircraft, rad.
    pub trim_pitch_rad: f64,
}

impl SensorOffsets {
    /// The board's attitude in the aircraft's axes (`v_aircraft = q * v_board`), from the
    /// trim.
    pub fn board_in_aircraft(&self) -> UnitQuaternion<f64> {
        Euler::new(self.trim_roll_rad, self.trim_pitch_rad, 0.0).to_quaternion()
    }

    /// Whether a trim is set.
    pub fn has_trim(&self) -> bool {
        self.trim_roll_rad != 0.0 || self.trim_pitch_rad != 0.0
    }
}

/// Unwraps a mod-256 counter into a total.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Unwrap8 {
    last: Option<u8>,
    total: u64,
}

impl Unwrap8 {
    /// Adds the raw counter's advance since the last call (the first value counts in full:
    /// it is the count since the head's boot) and returns the total.
    pub fn update(&mut self, raw: u8) -> u64 {
        let delta = match self.last {
            None => u64::from(raw),
            Some(last) => u64::from(raw.wrapping_sub(last)),
        };
        self.last = Some(raw);
        self.total += delta;
        self.total
    }

    /// The total so far.
    pub fn total(&self) -> u64 {
        self.total
    }
}

/// Corner of the low-pass that the vibration is measured about, Hz: what moves slower is the
/// aircraft's own motion (ArduPilot's vibration floor filter uses the same figure).
pub const VIBE_FLOOR_HZ: f64 = 5.0;
/// Corner of the low-pass that averages the squared vibration, Hz.
pub const VIBE_MEAN_HZ: f64 = 2.0;
/// A gap between frames longer than this starts the vibration figures again, s.
pub const VIBE_GAP_S: f64 = 0.5;

/// Accelerometer vibration and clipping, for VIBRATION.
///
/// The level per axis is the RMS of the specific force about its [`VIBE_FLOOR_HZ`] low-pass,
/// averaged by a [`VIBE_MEAN_HZ`] low-pass of its square. At the head's 50 Hz a first-order
/// low-pass leaves white vibration of RMS σ at `(1 − α)·√(2 / (2 − α))·σ` about it (α the
/// filter's gain per sample, 0.39 here, so 0.68 σ), so the figure is divided by that factor:
/// broadband vibration (aliased engine harmonics) reads its own RMS, as it would at an IMU
/// rate of a kilohertz. The clip count is the number of samples since start with an axis at
/// the end of its range.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VibrationMonitor {
    last_t_us: Option<u64>,
    floor_m_s2: Vector3<f64>,
    mean_square: Vector3<f64>,
    clip_count: u32,
}

/// First-order low-pass gain per step of `dt_s` for a corner of `hz`.
fn low_pass_gain(dt_s: f64, hz: f64) -> f64 {
    let rc = 1.0 / (std::f64::consts::TAU * hz);
    dt_s / (dt_s + rc)
}

impl VibrationMonitor {
    /// Adds one sample of specific force at head time `t_us` and returns the figures.
    pub fn update(&mut self, t_us: u64, accel_m_s2: &Vector3<f64>, clipped: bool) -> Vibration {
        self.clip_count = self.clip_count.saturating_add(u32::from(clipped));
        let dt_s = self.last_t_us.map(|t| t_us.saturating_sub(t) as f64 * 1e-6);
        self.last_t_us = Some(t_us);
        match dt_s {
            Some(dt_s) if dt_s > 0.0 && dt_s <= VIBE_GAP_S => {
                let a = low_pass_gain(dt_s, VIBE_FLOOR_HZ);
                self.floor_m_s2 += (accel_m_s2 - self.floor_m_s2) * a;
                // Scaled so that white vibration reads its RMS (see the type's text).
                let white = (1.0 - a) * (2.0 / (2.0 - a)).sqrt();
                let d = (accel_m_s2 - self.floor_m_s2) / white;
                self.mean_square +=
                    (d.component_mul(&d) - self.mean_square) * low_pass_gain(dt_s, VIBE_MEAN_HZ);
            }
            _ => {
                // The first sample, or after a gap: start again from this one.
                self.floor_m_s2 = *accel_m_s2;
                self.mean_square = Vector3::zeros();
            }
        }
        Vibration {
            level_m_s2: self.mean_square.map(f64::sqrt),
            accel_clip_count: self.clip_count,
        }
    }
}

/// How long the filter must refuse the magnetometer's samples before the compass counts as
/// rejected, µs of frames.
pub const COMPASS_REJECT_AFTER_US: u64 = 1_000_000;
/// How long it must then go without refusing them before the compass counts as accepted
/// again, µs; doubled (up to [`COMPASS_ACCEPT_MAX_US`]) for each rejection that comes within
/// [`COMPASS_REPEAT_US`] of the last acceptance, so a marginal field does not flap.
pub const COMPASS_ACCEPT_AFTER_US: u64 = 3_000_000;
/// The longest acceptance hold, µs.
pub const COMPASS_ACCEPT_MAX_US: u64 = 60_000_000;
/// A rejection this soon after an acceptance doubles the next hold, µs.
pub const COMPASS_REPEAT_US: u64 = 30_000_000;
/// Contrary frames shorter than this (a sample refused now and then while the hold before
/// acceptance runs, or taken now and then during a disturbance) do not break a streak, µs.
pub const COMPASS_BLIP_US: u64 = 200_000;
/// Frames further apart than this (a lost link, a head reboot) start a streak again, µs.
const COMPASS_GAP_US: u64 = 100_000;

/// Whether the attitude filter is refusing the magnetometer, as the pilot should hear of it
/// (SYS_STATUS, the pre-arm checks, a text on each change).
///
/// The compass counts as rejected once the filter has called the field disturbed
/// ([`estimator::filter::FilterStatus::mag_refused`]: its norm or dip off their references)
/// for [`COMPASS_REJECT_AFTER_US`] of frames, and as accepted again once it has gone
/// [`COMPASS_ACCEPT_AFTER_US`] (or the backed-off hold) without doing so. Either streak
/// survives contrary frames shorter than [`COMPASS_BLIP_US`], so an odd sample changes
/// nothing. Frames without a magnetometer sample or with the filter not healthy say nothing
/// either way: they neither end nor extend a streak (the sensor's own health bit covers a
/// missing magnetometer). Only filters that judge the field (`robust`) can reject the
/// compass; with `source = "head"` it is never rejected (the head's frame says whether its
/// filter used the sample, not whether it refused it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CompassWatch {
    rejected: bool,
    /// Frame time spent contradicting `rejected`, µs.
    streak_us: u64,
    /// Frame time since the streak was last contradicted, µs.
    blip_us: u64,
    last_t_us: Option<u64>,
    /// The hold before acceptance (0 until the first rejection).
    accept_after_us: u64,
    accepted_at_us: Option<u64>,
}

impl CompassWatch {
    /// One frame at head time `t_us`: whether the filter could judge a magnetometer sample
    /// (`usable`: one was there and the filter is healthy) and whether it refused it. Returns
    /// the compass's state.
    pub fn update(&mut self, t_us: u64, usable: bool, refused: bool) -> bool {
        let dt_us = match self.last_t_us {
            Some(last) if t_us > last && t_us - last <= COMPASS_GAP_US => t_us - last,
            Some(_) => {
                self.streak_us = 0;
                0
            }
            None => 0,
        };
        self.last_t_us = Some(t_us);
        if !usable {
            return self.rejected;
        }
        if refused == self.rejected {
            // Agrees with the state: a streak towards the other survives a short blip.
            self.blip_us += dt_us;
            if self.blip_us >= COMPASS_BLIP_US {
                self.streak_us = 0;
            }
            return self.rejected;
        }
        self.blip_us = 0;
        self.streak_us += dt_us;
        let hold = if self.rejected {
            self.accept_after_us
        } else {
            COMPASS_REJECT_AFTER_US
        };
        if self.streak_us >= hold {
            self.rejected = refused;
            self.streak_us = 0;
            if refused {
                let soon = self
                    .accepted_at_us
                    .is_some_and(|at| t_us.saturating_sub(at) < COMPASS_REPEAT_US);
                self.accept_after_us = if soon {
                    (self.accept_after_us * 2).min(COMPASS_ACCEPT_MAX_US)
                } else {
                    COMPASS_ACCEPT_AFTER_US
                };
            } else {
                self.accepted_at_us = Some(t_us);
            }
        }
        self.rejected
    }
}

/// Length of one of [`RecentMax`]'s two windows, µs of frames.
pub const RECENT_MAX_WINDOW_US: u64 = 500_000;

/// The largest of a value's recent samples: of the current window of
/// [`RECENT_MAX_WINDOW_US`] and the one before it, so of the last 0.5–1 s. A test ratio
/// above 1 for one frame is then still in an ESTIMATOR_STATUS sent at 1 Hz.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RecentMax {
    window_start_us: Option<u64>,
    current: Option<f64>,
    previous: Option<f64>,
}

impl RecentMax {
    /// Adds a sample (`None`: nothing measured this frame) at frame time `t_us` and returns
    /// the largest of the last 0.5–1 s, `None` if there was none.
    pub fn update(&mut self, t_us: u64, sample: Option<f64>) -> Option<f64> {
        let start = *self.window_start_us.get_or_insert(t_us);
        // A gap of a window or more (the adapter's frame clock jumps ahead over a head
        // reboot), or a clock that went back: start afresh.
        if t_us < start || t_us - start >= 2 * RECENT_MAX_WINDOW_US {
            *self = RecentMax {
                window_start_us: Some(t_us),
                ..RecentMax::default()
            };
        } else if t_us - start >= RECENT_MAX_WINDOW_US {
            self.previous = self.current.take();
            self.window_start_us = Some(start + RECENT_MAX_WINDOW_US);
        }
        if let Some(v) = sample.filter(|v| v.is_finite()) {
            self.current = Some(self.current.map_or(v, |c| c.max(v)));
        }
        match (self.current, self.previous) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }
}

/// Frames → [`VehicleState`].
pub struct Adapter {
    config: AdapterConfig,
    filter: Box<dyn AttitudeFilter>,
    filter_name: &'static str,
    cycle: Unwrap32,
    i2c: [Unwrap8; 5],
    last_gps: Option<(u64, f64)>,
    vel_down_m_s: f64,
    vibration: VibrationMonitor,
    compass: CompassWatch,
    mag_ratio: RecentMax,
    gps_ratio: RecentMax,
    offsets: SensorOffsets,
    state: VehicleState,
}

impl std::fmt::Debug for Adapter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Adapter")
            .field("filter", &self.filter_name)
            .field("cycle", &self.cycle)
            .finish_non_exhaustive()
    }
}

/// Unwraps the head's 32-bit cycle counter (and copes with a head reboot).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Unwrap32 {
    last: Option<u32>,
    total: u64,
}

impl Unwrap32 {
    fn update(&mut self, raw: u32) -> u64 {
        match self.last {
            None => self.total = u64::from(raw),
            Some(last) => self.total += u64::from(raw.wrapping_sub(last).max(1)),
        }
        self.last = Some(raw);
        self.total
    }
}

impl Adapter {
    /// An adapter running the filter `config.attitude.filter`.
    ///
    /// # Errors
    /// [`BuildError`] for a name `estimator list` does not print, or invalid filter settings.
    pub fn new(config: &AdapterConfig) -> Result<Self, BuildError> {
        let filter = estimator::filters::by_name(&config.attitude.filter, &config.filter_settings)?;
        let filter_name = filter.name();
        Ok(Adapter {
            config: config.clone(),
            filter,
            filter_name,
            cycle: Unwrap32::default(),
            i2c: [Unwrap8::default(); 5],
            last_gps: None,
            vel_down_m_s: 0.0,
            vibration: VibrationMonitor::default(),
            compass: CompassWatch::default(),
            mag_ratio: RecentMax::default(),
            gps_ratio: RecentMax::default(),
            offsets: SensorOffsets::default(),
            state: VehicleState::default(),
        })
    }

    /// Takes `offsets` off the head's samples from the next frame on.
    pub fn set_sensor_offsets(&mut self, offsets: SensorOffsets) {
        self.offsets = offsets;
    }

    /// The offsets in force.
    pub fn sensor_offsets(&self) -> SensorOffsets {
        self.offsets
    }

    /// The filter's name.
    pub fn filter_name(&self) -> &'static str {
        self.filter_name
    }

    /// The latest state.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// Resets the filter (after a head reboot or on command).
    pub fn reset_filter(&mut self) {
        self.filter.reset();
        self.compass = CompassWatch::default();
        self.mag_ratio = RecentMax::default();
        self.gps_ratio = RecentMax::default();
    }

    /// Processes one uplink frame received at gateway time `t_us` and returns the new state
    /// (the link status is left as it was; the link task fills it).
    pub fn process(&mut self, frame: &Uplink, t_us: u64) -> &VehicleState {
        let cycles = self.cycle.update(frame.timing.cycle);
        let head_t_us = cycles * CYCLE_US;
        let s = &mut self.state;
        s.t_us = t_us;
        s.cycle = frame.timing.cycle;
        s.time_source = frame.timing.source;
        s.source_switched = frame.timing.source_switched;
        s.head_heartbeat = frame.timing.heartbeat;
        s.selector = frame.selector;
        s.sensors_ok = frame.health.sensor_ok;
        s.sensors_stale = frame.health.sensor_stale;
        for (i, raw) in frame.health.i2c_errors.iter().enumerate() {
            s.i2c_errors[i] = self.i2c[i].update(*raw);
        }

        // IMU.
        let accel = Vector3::from(frame.imu.accel_m_s2());
        // As measured (the head's own estimate is of this), and less the calibrated offsets
        // (the state, the gateway's filter).
        let gyro_measured = frame.imu.gyro_rad_s().map(Vector3::from);
        let gyro = gyro_measured.map(|g| g - self.offsets.gyro_rad_s);
        let mag_ok = frame.health.sensor_ok.has(SensorBits::MAG);
        let mag = frame.imu.mag_ut().map(Vector3::from).filter(|_| mag_ok);
        s.imu = Imu {
            accel_m_s2: accel,
            gyro_rad_s: gyro.unwrap_or_else(Vector3::zeros),
            gyro_read: gyro.is_some(),
            mag_ut: mag,
            accel_counts: frame.imu.accel_counts,
            gyro_counts: frame.imu.gyro_counts,
            mag_counts: frame.imu.mag_counts,
        };
        s.vibration = self
            .vibration
            .update(head_t_us, &accel, frame.imu.accel_clipped());

        // Air data (eqs. 2.25, 2.26).
        let static_pa = frame.air.pressure_pa();
        let diff_pa = frame.air.diff_pressure_pa() - self.offsets.diff_pressure_pa;
        s.air = AirData {
            static_pressure_pa: static_pa,
            temperature_c: frame.air.temperature_c(),
            diff_pressure_pa: diff_pa,
            baro_altitude_m: baro_altitude_m(static_pa),
            airspeed_m_s: airspeed_m_s(diff_pa),
        };

        // GPS.
        let g = &frame.gps;
        let fix = match (g.fix_quality, g.gga_valid) {
            (0, _) | (_, false) => {
                if g.utc_ms.is_none() && g.satellites == 0 && !g.vtg_valid && g.fix_quality == 0 {
                    if frame.health.sensor_ok.has(SensorBits::GPS) {
                        GpsFixType::NoFix
                    } else {
                        GpsFixType::NoGps
                    }
                } else {
                    GpsFixType::NoFix
                }
            }
            (2, true) => GpsFixType::Dgps,
            (_, true) => GpsFixType::Fix3d,
        };
        let sog = f64::from(g.sog_cm_s) / 100.0;
        let course_rad = (f64::from(g.course_cdeg) / 100.0).to_radians();
        let alt_msl_m = f64::from(g.alt_msl_mm) / 1000.0;
        let has_fix = matches!(fix, GpsFixType::Fix3d | GpsFixType::Dgps);
        let new_fix = g.new_this_cycle && has_fix;
        if new_fix {
            if let Some((t_prev, alt_prev)) = self.last_gps {
                let dt = (head_t_us.saturating_sub(t_prev)) as f64 * 1e-6;
                if dt > 0.0 {
                    self.vel_down_m_s = -(alt_msl_m - alt_prev) / dt;
                }
            }
            self.last_gps = Some((head_t_us, alt_msl_m));
        } else if !has_fix {
            self.last_gps = None;
            self.vel_down_m_s = 0.0;
        }
        let unix_time_us = match (frame.timing.gps_week, frame.timing.gps_tow_ms) {
            (Some(w), Some(tow)) => gps_to_unix_us(w, tow),
            _ => None,
        };
        s.gps = Gps {
            fix,
            lat_deg: f64::from(g.lat_e7) * 1e-7,
            lon_deg: f64::from(g.lon_e7) * 1e-7,
            alt_msl_m,
            satellites: g.satellites,
            hdop: g.hdop_x100.map(|h| f64::from(h) / 100.0),
            speed_over_ground_m_s: sog,
            course_rad,
            vel_ned_m_s: Vector3::new(
                sog * course_rad.cos(),
                sog * course_rad.sin(),
                self.vel_down_m_s,
            ),
            utc_ms_of_day: g.utc_ms,
            unix_time_us,
            new_this_frame: g.new_this_cycle,
        };

        // RC, servos, ADC.
        s.rc_in_us = frame.rc_in_us.map(|us| (us != 0).then_some(us));
        s.servo_out_us = frame.servo_out_us;
        let battery = |gains: &BatteryGains, counts: [u16; 2]| Battery {
            voltage_v: gains.voltage.apply(counts[0]),
            current_a: gains.current.apply(counts[1]),
        };
        s.proc_battery = battery(&self.config.proc_battery, frame.adc.proc_battery_counts);
        s.act_battery = battery(&self.config.act_battery, frame.adc.act_battery_counts);
        s.ir_horizon_v = frame
            .adc
            .ir_horizon_counts
            .map(|c| f64::from(c) * ADC_V_PER_COUNT);

        // The head's estimate.
        let q = frame.attitude.quaternion();
        let head_q = UnitQuaternion::from_quaternion(quat_from_wxyz(&Vector4::from(q)));
        let head_bias = Vector3::from(frame.attitude.gyro_bias_rad_s());
        s.head_attitude = Attitude {
            quaternion: head_q,
            euler: quaternion_to_euler(&head_q),
            rate_body_rad_s: gyro_measured.unwrap_or_else(Vector3::zeros) - head_bias,
            gyro_bias_rad_s: head_bias,
            healthy: frame.attitude.status.initialised && frame.attitude.status.healthy,
            source: AttitudeSource::Head,
            filter_name: "head",
            mag_refused: false,
            compass_rejected: false,
            mag_test_ratio: None,
            gps_velocity_test_ratio: None,
        };

        // The gateway's filter.
        if let Some(gyro) = gyro {
            let imu = ImuSample {
                t_us: head_t_us,
                gyro_rad_s: gyro,
                accel_m_s2: self
                    .config
                    .attitude
                    .accel_calibration
                    .map_or(accel, |c| c.apply(&accel)),
                mag_ut: mag,
            };
            self.filter.update_imu(&imu);
        }
        if new_fix && g.vtg_valid {
            self.filter.update_gps(&GpsSample {
                t_us: head_t_us,
                speed_over_ground_m_s: sog,
                course_rad,
                alt_msl_m,
            });
        }
        if frame.health.sensor_ok.has(SensorBits::DIFF_PRESSURE) {
            self.filter.update_air(&AirSample {
                t_us: head_t_us,
                airspeed_m_s: s.air.airspeed_m_s,
            });
        }
        let status = self.filter.status();
        // Only a step rates anything: without a gyro sample the last ones would be stale.
        let ratios = if gyro.is_some() {
            self.filter.test_ratios()
        } else {
            estimator::filter::TestRatios::default()
        };
        let fq = self.filter.attitude();
        let fbias = self.filter.gyro_bias_rad_s();
        let gateway = Attitude {
            quaternion: fq,
            euler: quaternion_to_euler(&fq),
            rate_body_rad_s: s.imu.gyro_rad_s - fbias,
            // The bias of the rate as measured: the calibrated offset and what the filter
            // still finds on top of it.
            gyro_bias_rad_s: fbias + self.offsets.gyro_rad_s,
            healthy: status.initialised && status.healthy && gyro.is_some(),
            source: AttitudeSource::Gateway,
            filter_name: self.filter_name,
            mag_refused: status.mag_refused,
            compass_rejected: false,
            mag_test_ratio: self.mag_ratio.update(head_t_us, ratios.mag),
            gps_velocity_test_ratio: self.gps_ratio.update(head_t_us, ratios.gps_velocity),
        };
        s.attitude = match self.config.attitude.source {
            AttitudeSource::Gateway => gateway,
            AttitudeSource::Head => s.head_attitude,
        };
        if self.offsets.has_trim() {
            // The aircraft's attitude: the board's, less its mounting (q_NV = q_NB ⊗ q_VB⁻¹).
            let board = self.offsets.board_in_aircraft();
            let a = &mut s.attitude;
            a.quaternion *= board.inverse();
            a.euler = quaternion_to_euler(&a.quaternion);
            a.rate_body_rad_s = board * a.rate_body_rad_s;
        }
        s.attitude.compass_rejected = self.compass.update(
            head_t_us,
            s.imu.mag_ut.is_some() && s.attitude.healthy,
            s.attitude.mag_refused,
        );
        &self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn baro_altitude_inverts_eq_2_25() {
        for h in [-100.0, 0.0, 150.0, 1000.0, 3000.0] {
            assert!((baro_altitude_m(baro_pressure_pa(h)) - h).abs() < 1e-6);
        }
        assert_eq!(baro_altitude_m(P0_PA), 0.0);
        assert_eq!(baro_altitude_m(-5.0), 0.0);
    }

    #[test]
    fn airspeed_of_eq_2_26() {
        // ½ ρ V² at 20 m/s is 245 Pa.
        assert!((airspeed_m_s(0.5 * RHO_KG_M3 * 400.0) - 20.0).abs() < 1e-9);
        assert_eq!(airspeed_m_s(-3.0), 0.0);
    }

    #[test]
    fn mod_256_counters_unwrap() {
        let mut u = Unwrap8::default();
        assert_eq!(u.update(250), 250);
        assert_eq!(u.update(255), 255);
        assert_eq!(u.update(3), 259);
        assert_eq!(u.update(3), 259);
    }

    #[test]
    fn gps_time_round_trips() {
        let unix_ms = 1_765_600_000_123u64;
        let (w, tow) = unix_ms_to_gps(unix_ms);
        assert_eq!(gps_to_unix_us(w, tow), Some(unix_ms * 1000));
    }

    #[test]
    fn battery_gains_round_trip_within_a_count() {
        let g = BatteryGains::default();
        let c = g.voltage.counts_for(12.4);
        assert!((g.voltage.apply(c) - 12.4).abs() < 6.0 * ADC_V_PER_COUNT);
    }

    #[test]
    fn adapter_config_reads_from_toml() {
        let c: AdapterConfig =
            toml::from_str("[attitude]\nfilter = \"nlcf\"\n[proc_battery.voltage]\ngain = 11.0\n")
                .unwrap();
        assert_eq!(c.attitude.filter, "nlcf");
        assert_eq!(c.proc_battery.voltage.gain, 11.0);
        assert_eq!(c.act_battery, BatteryGains::default());
        assert!(toml::from_str::<AdapterConfig>("[proc_battery]\nvolts = 1\n").is_err());
    }

    #[test]
    fn unknown_filter_is_an_error() {
        let cfg = AdapterConfig {
            attitude: AttitudeConfig {
                filter: "kalman9000".into(),
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(Adapter::new(&cfg).is_err());
    }

    /// Uniform noise of RMS `rms` (a fixed sequence: xorshift).
    fn noise(state: &mut u64, rms: f64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        let u = (*state >> 11) as f64 / (1u64 << 53) as f64;
        (2.0 * u - 1.0) * 3f64.sqrt() * rms
    }

    #[test]
    fn vibration_reads_the_rms_of_broadband_vibration_and_not_the_motion() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let run = |vibration_rms: [f64; 3], motion_m_s2: f64, seed: &mut u64| {
            let mut m = VibrationMonitor::default();
            let mut sum_sq = Vector3::zeros();
            let n = 5000u64;
            for k in 0..n {
                let t_s = k as f64 * 0.02;
                let slow = motion_m_s2 * (std::f64::consts::TAU * 0.5 * t_s).sin();
                let a = Vector3::new(
                    slow + noise(seed, vibration_rms[0]),
                    noise(seed, vibration_rms[1]),
                    -9.8 + noise(seed, vibration_rms[2]),
                );
                let v = m.update(k * CYCLE_US, &a, false);
                if k >= 500 {
                    sum_sq += v.level_m_s2.component_mul(&v.level_m_s2);
                }
            }
            (sum_sq / (n - 500) as f64).map(f64::sqrt)
        };
        // White vibration of 3, 6 and 1 m/s² RMS reads 3, 6 and 1 (within 5 %).
        let v = run([3.0, 6.0, 1.0], 0.0, &mut seed);
        for (got, want) in v.iter().zip([3.0, 6.0, 1.0]) {
            assert!((got / want - 1.0).abs() < 0.05, "{v:?}");
        }
        // A manoeuvre at 0.5 Hz, 5 m/s² (3.5 RMS), with no vibration: well under it.
        let v = run([0.0; 3], 5.0, &mut seed);
        assert!(v.x < 0.6 && v.y == 0.0 && v.z == 0.0, "{v:?}");
    }

    #[test]
    fn vibration_starts_again_after_a_gap_instead_of_reading_the_step() {
        let mut m = VibrationMonitor::default();
        let level = Vector3::new(0.0, 0.0, -9.8);
        for k in 0..100 {
            assert_eq!(
                m.update(k * CYCLE_US, &level, false).level_m_s2,
                Vector3::zeros()
            );
        }
        // A second without frames, and the aircraft is upside down now.
        let flipped = -level;
        let v = m.update(100 * CYCLE_US + 1_000_000, &flipped, false);
        assert_eq!(v.level_m_s2, Vector3::zeros());
        let v = m.update(101 * CYCLE_US + 1_000_000, &flipped, false);
        assert_eq!(v.level_m_s2, Vector3::zeros());
        // Without the gap the same step reads as vibration for a while.
        let v = m.update(102 * CYCLE_US + 1_000_000, &level, false);
        assert!(v.level_m_s2.z > 1.0, "{v:?}");
    }

    /// Feeds `frames` frames 20 ms apart from `*t_us` on; the states.
    fn watch(
        w: &mut CompassWatch,
        t_us: &mut u64,
        frames: u64,
        usable: bool,
        refused: bool,
    ) -> Vec<bool> {
        (0..frames)
            .map(|_| {
                *t_us += CYCLE_US;
                w.update(*t_us, usable, refused)
            })
            .collect()
    }

    #[test]
    fn compass_is_rejected_after_a_second_of_refusals_and_accepted_after_three_without() {
        let (mut w, mut t) = (CompassWatch::default(), 0);
        assert!(watch(&mut w, &mut t, 10, true, false).iter().all(|r| !r));
        // Refused for 0.9 s, then 0.2 s clean, over and over: nothing.
        for _ in 0..3 {
            assert!(watch(&mut w, &mut t, 45, true, true).iter().all(|r| !r));
            assert!(watch(&mut w, &mut t, 10, true, false).iter().all(|r| !r));
        }
        // A second of refusals with a clean frame now and then: rejected (the clean frames
        // do not count towards the second).
        let mut r = Vec::new();
        for _ in 0..4 {
            r.extend(watch(&mut w, &mut t, 15, true, true));
            r.extend(watch(&mut w, &mut t, 1, true, false));
        }
        r.extend(watch(&mut w, &mut t, 10, true, true));
        // The 50th refused frame: the 5th of the fourth block of 15 + 1.
        assert_eq!(r.iter().position(|&r| r), Some(3 * 16 + 4), "{r:?}");
        // 2.9 s without refusals, then 0.2 s of them: still rejected, and the hold restarts;
        // 3 s without refusals but for a refused frame every half second: accepted.
        assert!(watch(&mut w, &mut t, 145, true, false).iter().all(|&r| r));
        assert!(watch(&mut w, &mut t, 10, true, true).iter().all(|&r| r));
        assert!(watch(&mut w, &mut t, 145, true, false).iter().all(|&r| r));
        assert!(watch(&mut w, &mut t, 10, true, true).iter().all(|&r| r));
        let mut r = Vec::new();
        for _ in 0..6 {
            r.extend(watch(&mut w, &mut t, 25, true, false));
            r.extend(watch(&mut w, &mut t, 1, true, true));
        }
        assert_eq!(r.iter().position(|&r| !r), Some(6 * 26 - 2), "{r:?}");
    }

    #[test]
    fn compass_frames_without_a_judgement_neither_end_nor_extend_a_streak() {
        let (mut w, mut t) = (CompassWatch::default(), 0);
        assert!(!watch(&mut w, &mut t, 1, true, false)[0]);
        // 0.6 s refused, 2 s with no sample (an overflowed axis) or the filter unhealthy,
        // 0.4 s refused: a second of refusals.
        assert!(watch(&mut w, &mut t, 30, true, true).iter().all(|r| !r));
        assert!(watch(&mut w, &mut t, 100, false, false).iter().all(|r| !r));
        let r = watch(&mut w, &mut t, 30, true, true);
        assert_eq!(r.iter().position(|&r| r), Some(19), "{r:?}");
        // Rejected, and no sample for 10 s: still rejected, and no acceptance from it.
        assert!(watch(&mut w, &mut t, 500, false, false).iter().all(|&r| r));
        // A second without frames (the link lost) restarts a streak: 0.6 s + 0.6 s of refusals
        // around it are no rejection.
        let (mut w, mut t) = (CompassWatch::default(), 0);
        assert!(watch(&mut w, &mut t, 30, true, true).iter().all(|r| !r));
        t += 1_000_000;
        assert!(watch(&mut w, &mut t, 30, true, true).iter().all(|r| !r));
    }

    #[test]
    fn a_compass_that_keeps_failing_must_prove_itself_longer() {
        let (mut w, mut t) = (CompassWatch::default(), 0);
        assert!(!watch(&mut w, &mut t, 1, true, false)[0]);
        // Frames until the state changes.
        let until_change = |w: &mut CompassWatch, t: &mut u64, refused: bool| {
            let before = w.rejected;
            (1..=5000u64)
                .find(|_| watch(w, t, 1, true, refused)[0] != before)
                .expect("a change")
        };
        // A marginal field: refused again as soon as it is accepted, over and over.
        let mut holds_s = Vec::new();
        for _ in 0..7 {
            assert_eq!(until_change(&mut w, &mut t, true), 50);
            holds_s.push(until_change(&mut w, &mut t, false) as f64 * 0.02);
        }
        assert_eq!(holds_s, [3.0, 6.0, 12.0, 24.0, 48.0, 60.0, 60.0]);
        // A rejection long after the last acceptance starts from 3 s again.
        assert!(watch(&mut w, &mut t, 1500, true, false).iter().all(|r| !r));
        assert_eq!(until_change(&mut w, &mut t, true), 50);
        assert_eq!(until_change(&mut w, &mut t, false), 150);
    }

    #[test]
    fn recent_max_keeps_a_spike_for_half_a_second_to_a_second() {
        let mut m = RecentMax::default();
        // Frames every 20 ms; one spike of 2 at 0.1 s among ratios of 0.3.
        let mut seen = Vec::new();
        for k in 0..100u64 {
            let t = k * CYCLE_US;
            let r = if k == 5 { 2.0 } else { 0.3 };
            seen.push(m.update(t, Some(r)));
        }
        let last_with_spike = seen.iter().rposition(|r| *r == Some(2.0)).unwrap();
        // The spike's window ends at 0.5 s and is kept through the next: until 1 s.
        assert_eq!(last_with_spike as u64 * CYCLE_US, 980_000);
        assert!(seen[last_with_spike + 1..].iter().all(|r| *r == Some(0.3)));
        // Nothing measured for a second: nothing to report; NaN is no sample.
        let t = 100 * CYCLE_US;
        assert_eq!(m.update(t, None), Some(0.3));
        assert_eq!(m.update(t + 1_000_000, Some(f64::NAN)), None);
        assert_eq!(m.update(t + 1_020_000, Some(0.7)), Some(0.7));
        // A clock that goes back starts afresh.
        assert_eq!(m.update(0, None), None);
    }

    #[test]
    fn the_filters_test_ratios_reach_the_state_and_the_heads_estimate_has_none() {
        let run = |source| {
            let mut cfg = AdapterConfig {
                attitude: AttitudeConfig {
                    source,
                    ..Default::default()
                },
                ..Default::default()
            };
            // A real head's: no model dip (a field against the model's dip is rated above 1
            // for as long as it lasts, since the filter refuses the dip measurement).
            cfg.filter_settings.set_dip(None);
            let mut a = Adapter::new(&cfg).unwrap();
            let mut f = Uplink::default();
            f.health.sensor_ok = SensorBits::ALL;
            f.imu.accel_counts = [0, 0, -256];
            f.imu.mag_counts = [200, 0, 400];
            let mut ratios = Vec::new();
            for k in 0..600u32 {
                if k == 500 {
                    // The gyro's range unreadable: no gyro sample, no filter step.
                    f.imu.ranges.gyro_fs_sel = 0;
                }
                f.timing.cycle = k;
                let s = a.process(&f, u64::from(k) * CYCLE_US);
                assert_eq!(s.imu.gyro_read, k < 500, "frame {k}");
                ratios.push(s.attitude.mag_test_ratio);
            }
            ratios
        };
        let ratios = run(AttitudeSource::Gateway);
        let r = ratios[499].expect("the robust filter tests the field");
        assert!((0.0..1.0).contains(&r), "a steady field rated {r}");
        // Without steps the last rating goes within a second, instead of staying.
        assert_eq!(ratios[550..], [None; 50]);
        assert!(run(AttitudeSource::Head).iter().all(Option::is_none));
    }

    #[test]
    fn clipped_samples_are_counted_from_the_frames_counts() {
        let mut a = Adapter::new(&AdapterConfig::default()).unwrap();
        let mut f = Uplink::default();
        let mut counts = Vec::new();
        // ±2 g full resolution: 511 and −512 are the ends of the range.
        for (k, accel) in [[0, 0, -256], [511, 0, -256], [0, 0, -512], [510, -511, 0]]
            .into_iter()
            .enumerate()
        {
            f.timing.cycle = k as u32;
            f.imu.accel_counts = accel;
            counts.push(
                a.process(&f, k as u64 * CYCLE_US)
                    .vibration
                    .accel_clip_count,
            );
        }
        assert_eq!(counts, [0, 1, 2, 2]);
    }

    #[test]
    fn head_source_reports_the_frames_quaternion() {
        let cfg = AdapterConfig {
            attitude: AttitudeConfig {
                source: AttitudeSource::Head,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut a = Adapter::new(&cfg).unwrap();
        let mut f = Uplink::default();
        let q = estimator::math::Euler::from_degrees(10.0, -5.0, 90.0).to_quaternion();
        let e = estimator::math::quat_to_wxyz(q.quaternion());
        f.attitude.q_x32767 =
            links::frame::HeadAttitude::quantise_quaternion([e[0], e[1], e[2], e[3]]);
        f.attitude.status.initialised = true;
        f.attitude.status.healthy = true;
        let s = a.process(&f, 0);
        assert_eq!(s.attitude.source, AttitudeSource::Head);
        assert!(s.attitude.healthy);
        assert!(s.attitude.quaternion.angle_to(&q) < 1e-3);
    }

    #[test]
    fn accel_calibration_is_applied_before_the_filter() {
        // A head resting level whose accelerometer reads 8 counts (31 mg) on x: pitch 1.8°
        // to a filter that takes it raw, level once the configured calibration removes it.
        let lsb = links::frame::Ranges::default().accel_m_s2_per_lsb();
        let pitch_after = |calibration| {
            let cfg = AdapterConfig {
                attitude: AttitudeConfig {
                    filter: "nlcf".into(),
                    accel_calibration: calibration,
                    ..Default::default()
                },
                ..Default::default()
            };
            let mut a = Adapter::new(&cfg).unwrap();
            let mut f = Uplink::default();
            f.imu.accel_counts = [8, 0, -256];
            let mut pitch_deg = f64::NAN;
            for k in 0..500u32 {
                f.timing.cycle = k;
                let s = a.process(&f, u64::from(k) * CYCLE_US);
                // The reported IMU stays as the head sent it.
                assert!((s.imu.accel_m_s2.x - 8.0 * lsb).abs() < 1e-12);
                pitch_deg = s.attitude.euler.pitch_rad.to_degrees();
            }
            pitch_deg
        };
        let raw = pitch_after(None);
        assert!(
            (raw - (8.0f64 / 256.0).atan().to_degrees()).abs() < 0.1,
            "{raw}"
        );
        let calibration = estimator::calibration::AccelCalibration {
            offset_m_s2: [8.0 * lsb, 0.0, 0.0],
            ..Default::default()
        };
        let calibrated = pitch_after(Some(calibration));
        assert!(calibrated.abs() < 0.05, "{calibrated}");
    }

    #[test]
    fn sensor_offsets_come_off_the_filters_gyro_and_the_airspeed() {
        // At rest, level, the gyro reading 3 counts (0.21 °/s) on x and the airspeed sensor
        // 30 Pa: the calibration's offsets. The filter integrates nothing, the rate reads 0,
        // the airspeed 0; the IMU stays as measured.
        let cfg = AdapterConfig {
            attitude: AttitudeConfig {
                filter: "nlcf".into(),
                ..Default::default()
            },
            ..Default::default()
        };
        let mut f = Uplink::default();
        f.imu.accel_counts = [0, 0, -256];
        f.imu.gyro_counts = [3, 0, 0];
        f.air.diff_pressure_counts = links::frame::AirData::diff_pressure_counts_for(30.0);
        let gyro_x = f.imu.gyro_rad_s().unwrap()[0];
        let diff_pa = f.air.diff_pressure_pa();
        let run = |offsets: SensorOffsets| {
            let mut a = Adapter::new(&cfg).unwrap();
            a.set_sensor_offsets(offsets);
            assert_eq!(a.sensor_offsets(), offsets);
            let mut f = f;
            let mut last = VehicleState::default();
            for k in 0..1500u32 {
                f.timing.cycle = k;
                last = *a.process(&f, u64::from(k) * CYCLE_US);
                // SCALED_IMU's rate has the offset off; RAW_IMU's counts stay.
                assert_eq!(last.imu.gyro_rad_s.x, gyro_x - offsets.gyro_rad_s.x);
                assert_eq!(last.imu.gyro_counts, f.imu.gyro_counts);
            }
            last
        };
        let raw = run(SensorOffsets::default());
        assert!((raw.air.diff_pressure_pa - diff_pa).abs() < 1e-12);
        assert!(raw.air.airspeed_m_s > 6.0, "{}", raw.air.airspeed_m_s);
        let offsets = SensorOffsets {
            gyro_rad_s: Vector3::new(gyro_x, 0.0, 0.0),
            diff_pressure_pa: diff_pa,
            ..SensorOffsets::default()
        };
        let calibrated = run(offsets);
        assert!(calibrated.air.diff_pressure_pa.abs() < 1e-12);
        assert_eq!(calibrated.air.airspeed_m_s, 0.0);
        assert!(calibrated.attitude.rate_body_rad_s.x.abs() < 1e-12);
        assert!(calibrated.attitude.euler.roll_rad.abs() < 1e-9);
        // Reported against the rate as measured: the offset is part of the bias.
        let b = calibrated.attitude.gyro_bias_rad_s.x;
        assert!((b - gyro_x).abs() < 1e-12, "{b}");
        // Uncalibrated, the filter has to find the bias itself; until it has, the attitude
        // drifts (NLCF: a standing roll error that its integral slowly removes).
        assert!(
            raw.attitude.euler.roll_rad.abs() > 1e-6,
            "{}",
            raw.attitude.euler.roll_rad
        );
    }

    #[test]
    fn the_level_trim_turns_the_reported_attitude_and_rates_into_the_aircrafts() {
        // A board mounted 3° nose up and 1° right wing down on a level aircraft: with the trim
        // the attitude reads level, and a turn about the aircraft's vertical reads as yaw; the
        // sensors, the filter and the head's estimate stay the board's.
        let cfg = AdapterConfig {
            attitude: AttitudeConfig {
                filter: "nlcf".into(),
                ..Default::default()
            },
            ..Default::default()
        };
        let board = Euler::from_degrees(1.0, 3.0, 0.0).to_quaternion();
        let g_board = board.inverse() * Vector3::new(0.0, 0.0, -estimator::math::GRAVITY_M_S2);
        let lsb = links::frame::Ranges::default().accel_m_s2_per_lsb();
        let mut f = Uplink::default();
        f.imu.accel_counts = [0, 1, 2].map(|i| (g_board[i] / lsb).round() as i16);
        let trim = SensorOffsets {
            trim_roll_rad: 1f64.to_radians(),
            trim_pitch_rad: 3f64.to_radians(),
            ..SensorOffsets::default()
        };
        let run = |offsets: SensorOffsets| {
            let mut a = Adapter::new(&cfg).unwrap();
            a.set_sensor_offsets(offsets);
            let mut f = f;
            let mut last = VehicleState::default();
            for k in 0..3000u32 {
                f.timing.cycle = k;
                last = *a.process(&f, u64::from(k) * CYCLE_US);
            }
            last
        };
        let untrimmed = run(SensorOffsets::default());
        let e = untrimmed.attitude.euler;
        assert!((e.pitch_rad.to_degrees() - 3.0).abs() < 0.3, "{e:?}");
        assert!((e.roll_rad.to_degrees() - 1.0).abs() < 0.3, "{e:?}");
        let trimmed = run(trim);
        let e = trimmed.attitude.euler;
        assert!(e.pitch_rad.to_degrees().abs() < 0.3, "{e:?}");
        assert!(e.roll_rad.to_degrees().abs() < 0.3, "{e:?}");
        // The same estimate turned: the yaw barely moves, the head's attitude is untouched.
        let dyaw = (e.yaw_rad - untrimmed.attitude.euler.yaw_rad).to_degrees();
        assert!(dyaw.abs() < 0.2, "{dyaw}");
        assert_eq!(trimmed.head_attitude, untrimmed.head_attitude);
        // 20 °/s about the aircraft's vertical, as the board's gyro sees it, reads as yaw
        // (untransformed it would be 1 °/s off on x, 14 LSB).
        let mut a = Adapter::new(&cfg).unwrap();
        a.set_sensor_offsets(trim);
        let yaw_rate = Vector3::new(0.0, 0.0, 20f64.to_radians());
        let scale = f.imu.ranges.gyro_rad_s_per_lsb().unwrap();
        let w_board = board.inverse() * yaw_rate;
        f.imu.gyro_counts = [0, 1, 2].map(|i| (w_board[i] / scale).round() as i16);
        let s = *a.process(&f, 0);
        let r = s.attitude.rate_body_rad_s - yaw_rate;
        assert!(r.amax() < 2.0 * scale, "{r}");
    }
}
