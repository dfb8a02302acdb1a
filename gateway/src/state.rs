//! The aircraft as the gateway knows it: one snapshot per head frame.
//!
//! The head side (the adapter) fills a [`VehicleState`] from each uplink frame and the
//! attitude filter; the MAVLink side only reads it. Everything is in SI units with the
//! estimator's conventions (NED earth frame, FRD body frame, quaternion body → NED).

use nalgebra::{UnitQuaternion, Vector3};

use estimator::math::Euler;
use links::frame::{SelectorState, SensorBits, TimeSource};

/// Where the attitude in [`VehicleState::attitude`] comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AttitudeSource {
    /// A filter of the `estimator` crate run by the gateway on the head's raw samples.
    #[default]
    Gateway,
    /// The head's own estimate from the uplink frame.
    Head,
}

/// The attitude estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    /// Body → NED.
    pub quaternion: UnitQuaternion<f64>,
    /// The same as ZYX Euler angles.
    pub euler: Euler,
    /// Body rates with the estimated gyro bias removed, rad/s, in the aircraft's axes (the
    /// board's turned by the level trim, `AHRS_TRIM_X/Y`, as the attitude is).
    pub rate_body_rad_s: Vector3<f64>,
    /// Estimated gyro bias, rad/s, of the gyro as measured (the calibrated offsets and what the
    /// filter finds on top), in the board's axes.
    pub gyro_bias_rad_s: Vector3<f64>,
    /// The estimate is usable (filter initialised and healthy).
    pub healthy: bool,
    /// Which estimate this is.
    pub source: AttitudeSource,
    /// The filter's name (`estimator list`), or `"head"`.
    pub filter_name: &'static str,
    /// The filter's last step refused the magnetometer's sample as a disturbed field (always
    /// false for the head's own estimate).
    pub mag_refused: bool,
    /// The filter has refused the magnetometer's samples for a while and not yet gone as long
    /// without refusing them ([`crate::adapter::CompassWatch`]).
    pub compass_rejected: bool,
    /// The filter's magnetometer test ratio (above 1: refused), the largest of the last
    /// 0.5–1 s of frames; `None` if it tested none then (and for the head's estimate).
    pub mag_test_ratio: Option<f64>,
    /// The same for the GPS velocity.
    pub gps_velocity_test_ratio: Option<f64>,
}

impl Default for Attitude {
    fn default() -> Self {
        Attitude {
            quaternion: UnitQuaternion::identity(),
            euler: Euler::default(),
            rate_body_rad_s: Vector3::zeros(),
            gyro_bias_rad_s: Vector3::zeros(),
            healthy: false,
            source: AttitudeSource::Gateway,
            filter_name: "",
            mag_refused: false,
            compass_rejected: false,
            mag_test_ratio: None,
            gps_velocity_test_ratio: None,
        }
    }
}

/// Scaled inertial samples of this frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Imu {
    /// Specific force, m/s² (level at rest: `[0, 0, −g]`).
    pub accel_m_s2: Vector3<f64>,
    /// Angular rate as measured less the calibrated zero-rate offsets (`INS_GYROFFS_*`; the
    /// filter's own bias estimate included), rad/s; zero without a reading.
    pub gyro_rad_s: Vector3<f64>,
    /// The gyro gave a reading this frame (its range readable).
    pub gyro_read: bool,
    /// Magnetic field, µT (`None` if the magnetometer overflowed or is unhealthy).
    pub mag_ut: Option<Vector3<f64>>,
    /// Raw counts as the frame carried them (for RAW_IMU).
    pub accel_counts: [i16; 3],
    /// Raw gyro counts.
    pub gyro_counts: [i16; 3],
    /// Raw magnetometer counts.
    pub mag_counts: [i16; 3],
}

/// Accelerometer vibration, as VIBRATION reports it ([`crate::adapter::VibrationMonitor`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vibration {
    /// RMS specific force above the aircraft's own motion, per body axis, m/s².
    pub level_m_s2: Vector3<f64>,
    /// Samples since start with an accelerometer axis at the end of its range.
    pub accel_clip_count: u32,
}

/// Barometer, differential pressure and what follows from them (eqs. 2.25–2.26).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AirData {
    /// Static pressure, Pa.
    pub static_pressure_pa: f64,
    /// Barometer temperature, °C.
    pub temperature_c: f64,
    /// Differential (dynamic) pressure, Pa.
    pub diff_pressure_pa: f64,
    /// Barometric altitude, m (eq. 2.25, p0 = 101 325 Pa).
    pub baro_altitude_m: f64,
    /// Airspeed from the dynamic pressure, m/s (eq. 2.26, ρ = 1.225 kg/m³; 0 for negative
    /// pressure).
    pub airspeed_m_s: f64,
}

/// GPS fix type, as MAVLink's `GPS_FIX_TYPE` orders them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GpsFixType {
    /// No receiver data.
    #[default]
    NoGps,
    /// Receiver present, no fix.
    NoFix,
    /// 2-D fix.
    Fix2d,
    /// 3-D fix.
    Fix3d,
    /// Differential fix.
    Dgps,
}

/// The latest GPS solution.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gps {
    /// Fix type.
    pub fix: GpsFixType,
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// Satellites used.
    pub satellites: u8,
    /// Horizontal dilution of precision, when known.
    pub hdop: Option<f64>,
    /// Speed over ground, m/s.
    pub speed_over_ground_m_s: f64,
    /// Course over ground, rad from true north.
    pub course_rad: f64,
    /// Velocity, NED, m/s (north/east from speed and course; down from altitude change).
    pub vel_ned_m_s: Vector3<f64>,
    /// UTC time of day of the solution, ms, when known.
    pub utc_ms_of_day: Option<u32>,
    /// UTC time since the Unix epoch, µs, when the date is known too.
    pub unix_time_us: Option<u64>,
    /// A new solution arrived with this frame (5 Hz).
    pub new_this_frame: bool,
}

/// One battery from two ADC channels.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Battery {
    /// Voltage, V.
    pub voltage_v: f64,
    /// Current, A.
    pub current_a: f64,
}

/// How the head link is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HeadLinkStatus {
    /// The transport is up.
    pub connected: bool,
    /// Good frames so far.
    pub frames_ok: u64,
    /// Rejected frames so far (CRC, length, version, kind).
    pub frame_errors: u64,
    /// Frames missing by sequence number so far.
    pub frames_lost: u64,
    /// The head speaks another protocol version (frames arrive but cannot be read).
    pub version_mismatch: bool,
}

/// The aircraft, as of the latest head frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Gateway time of this snapshot, µs since the gateway started (monotonic).
    pub t_us: u64,
    /// The head's cycle counter.
    pub cycle: u32,
    /// What timed the head's cycle.
    pub time_source: TimeSource,
    /// The time source switched at this cycle (the frame's own flag).
    pub source_switched: bool,
    /// The DSP software heartbeat counter.
    pub head_heartbeat: u8,
    /// The attitude estimate the gateway reports.
    pub attitude: Attitude,
    /// The head's own estimate, always carried for comparison.
    pub head_attitude: Attitude,
    /// Inertial samples.
    pub imu: Imu,
    /// Accelerometer vibration and clipping.
    pub vibration: Vibration,
    /// Air data.
    pub air: AirData,
    /// GPS.
    pub gps: Gps,
    /// RC receiver inputs 1–4, µs (`None` = no pulse).
    pub rc_in_us: [Option<u16>; 4],
    /// Servo outputs 1–8 as the head drives them, µs.
    pub servo_out_us: [u16; 8],
    /// The hardware selector as the head reports it (Manual/Auto actually in effect).
    pub selector: SelectorState,
    /// Healthy sensors.
    pub sensors_ok: SensorBits,
    /// Sensors with stale data this cycle.
    pub sensors_stale: SensorBits,
    /// I2C failures since boot per sensor (accel, gyro, mag, baro, diff pressure), unwrapped
    /// by the adapter from the frame's mod-256 counters.
    pub i2c_errors: [u64; 5],
    /// Processing battery.
    pub proc_battery: Battery,
    /// Actuation battery.
    pub act_battery: Battery,
    /// Infrared horizon sensors 1 and 2, V.
    pub ir_horizon_v: [f64; 2],
    /// The head link's health.
    pub link: HeadLinkStatus,
    /// The simulated aircraft's true state for this frame, when the head is the embedded
    /// simulator (`None` for a real head). Streamed as SIM_STATE for tests and users who
    /// want to compare the estimate with the truth.
    pub sim_truth: Option<SimTruth>,
}

/// The simulated aircraft's true state at one head cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimTruth {
    /// The head cycle this truth belongs to ([`VehicleState::cycle`]).
    pub cycle: u32,
    /// Attitude, body → NED.
    pub attitude: UnitQuaternion<f64>,
    /// The same as ZYX Euler angles.
    pub euler: Euler,
    /// Body rates, rad/s.
    pub rate_body_rad_s: Vector3<f64>,
    /// Specific force, body axes, m/s².
    pub specific_force_body_m_s2: Vector3<f64>,
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// Ground velocity, NED, m/s.
    pub vel_ned_m_s: Vector3<f64>,
}

impl SimTruth {
    /// The truth of one simulator state, for head cycle `cycle`.
    pub fn from_truth(cycle: u32, t: &estimator::sim::TruthState) -> Self {
        SimTruth {
            cycle,
            attitude: t.attitude,
            euler: t.euler,
            rate_body_rad_s: t.rate_body_rad_s,
            specific_force_body_m_s2: t.specific_force_body_m_s2,
            lat_deg: t.lat_deg,
            lon_deg: t.lon_deg,
            alt_msl_m: t.alt_msl_m,
            vel_ned_m_s: t.vel_ned_m_s,
        }
    }
}
