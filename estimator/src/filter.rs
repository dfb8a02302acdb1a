//! The one interface every attitude filter implements, so the gateway and the tools can pick
//! a filter by name.
//!
//! Time comes in with every sample (`t_us`, microseconds on the caller's clock); a filter
//! never reads a clock, so the same inputs always give the same outputs.

use nalgebra::{UnitQuaternion, Vector3};

/// One inertial sample: gyro, accelerometer and, when present, magnetometer, in body axes
/// (FRD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Sample time, µs.
    pub t_us: u64,
    /// Angular rate, rad/s.
    pub gyro_rad_s: Vector3<f64>,
    /// Specific force, m/s² (level at rest reads `[0, 0, −g]`).
    pub accel_m_s2: Vector3<f64>,
    /// Magnetic field, µT, or `None` for a 6-D sample.
    pub mag_ut: Option<Vector3<f64>>,
}

/// One GPS solution as the head parses it from GGA and VTG.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsSample {
    /// Time of the solution, µs (same clock as [`ImuSample::t_us`]).
    pub t_us: u64,
    /// Speed over ground (VTG), m/s.
    pub speed_over_ground_m_s: f64,
    /// Course over ground (VTG), rad from true north, clockwise.
    pub course_rad: f64,
    /// Altitude above mean sea level (GGA), m.
    pub alt_msl_m: f64,
}

/// One air-data sample (airspeed from the differential-pressure sensor, eq. 2.26).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirSample {
    /// Sample time, µs.
    pub t_us: u64,
    /// True airspeed, m/s.
    pub airspeed_m_s: f64,
}

/// What a filter says of its own state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FilterStatus {
    /// The filter has been initialised from its first measurements.
    pub initialised: bool,
    /// The estimate is usable (initialised, finite, covariance bounded).
    pub healthy: bool,
    /// The last accelerometer (gravity) correction was applied.
    pub accel_used: bool,
    /// The last magnetometer (heading) correction was applied.
    pub mag_used: bool,
    /// The last magnetometer sample was refused as a disturbed field: its norm or dip off the
    /// learnt (or model) ones, or not yet clean for long enough after such a disturbance. Not
    /// set for a sample the filter simply cannot use (a vertical field, a pitch beyond a
    /// heading model's limit), for one its innovation gate turns down (that doubts the
    /// heading estimate as much as the field), nor by filters that take every sample.
    pub mag_refused: bool,
    /// GPS acceleration compensation was active on the last step.
    pub gps_compensation: bool,
}

/// Innovation test ratios, as MAVLink's ESTIMATOR_STATUS reports them: the size of a
/// measurement's disagreement with the estimate divided by the threshold beyond which the
/// filter refuses it, so that a value above 1 means refused. Each is of the measurements
/// tested since the start of the last [`AttitudeFilter::update_imu`] (the largest, if several
/// were), and `None` for a kind the filter did not test then or never tests.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TestRatios {
    /// The magnetometer's heading: the larger of the field's disagreement with the learnt (or
    /// model) field and of the heading innovation against its gate. Above 1 the heading is
    /// not corrected. (After a disturbance the field must also stay clean for a while before
    /// it is used again: refused, with a ratio below 1. The robust filter's separate dip
    /// measurement is not rated: a refused dip leaves the heading in use.)
    pub mag: Option<f64>,
    /// The GPS velocity; not for a solution the filter acquires (the first, the first after
    /// an outage or a restart of the filter), which re-seats its velocity.
    pub gps_velocity: Option<f64>,
}

/// An attitude filter. `update_imu` is the step; it must not allocate.
pub trait AttitudeFilter: Send {
    /// The filter's name as `estimator list` prints it and configs spell it.
    fn name(&self) -> &'static str;
    /// Advances the filter to `sample.t_us` with one IMU sample.
    fn update_imu(&mut self, sample: &ImuSample);
    /// Feeds a GPS solution; filters that do not use GPS ignore it.
    fn update_gps(&mut self, _sample: &GpsSample) {}
    /// Feeds an airspeed sample; filters that do not use it ignore it.
    fn update_air(&mut self, _sample: &AirSample) {}
    /// The attitude, body → NED.
    fn attitude(&self) -> UnitQuaternion<f64>;
    /// The estimated gyro bias, rad/s (zero for filters that do not estimate it).
    fn gyro_bias_rad_s(&self) -> Vector3<f64> {
        Vector3::zeros()
    }
    /// The filter's own view of its health.
    fn status(&self) -> FilterStatus;
    /// The innovation test ratios of the last step (none for filters that test nothing).
    fn test_ratios(&self) -> TestRatios {
        TestRatios::default()
    }
    /// Forgets everything; the next samples initialise it again.
    fn reset(&mut self);
}
