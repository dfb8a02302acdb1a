//! The thesis's simulated flights (§4.4) and the evaluation of attitude filters on them
//! (Tables 4.7 and 4.8).
//!
//! ```
//! use estimator::flights::{self, Flight};
//! use estimator::sensors::SensorProfile;
//! let data = flights::generate(Flight::One, 7, &SensorProfile::thesis()).unwrap();
//! assert_eq!(data.imu.len(), 3001); // 60 s at 50 Hz, t = 0 included
//! assert_eq!(data.gps.len(), 301); // 5 Hz
//! ```
//!
//! - [`Flight`]: what the aircraft flies. [`generate`] / [`generate_with`] fly it once and
//!   collect every tick into a [`FlightData`] (truth at 50 Hz; IMU at 50 Hz; GPS at 5 Hz;
//!   air data and barometer at 50 Hz; raw counts).
//! - [`evaluate`] / [`evaluate_with`] run any [`AttitudeFilter`] over a flight and give the
//!   per-angle mean and RMS errors in degrees ([`ErrorStats`]; yaw error wrapped) after an
//!   optional settling time, with a [`Trace`] for plots.
//! - [`run_filters`] does that for several filters, flights and seeds and returns a
//!   [`ResultsTable`] (mean ± std over seeds) that [`ResultsTable::format`] prints in the
//!   layout of Tables 4.7 / 4.8, plus the first seed's traces for [`crate::plot`].
//! - [`scenario`] / [`SCENARIOS`]: named [`Disturbances`] (vibration, magnet, GPS outage) for
//!   [`FlightOptions::disturbances`], as `estimator flights --scenario` uses them.
//! - [`AccelCalibrationMode`] ([`FlightOptions::accel_calibration`]): the accelerometer
//!   samples of [`FlightData::imu`] raw (the library's default), calibrated by the simulated
//!   pre-flight procedure of [`crate::calibration`] run once per seed (`estimator flights`'s
//!   default), or by a fixed calibration. Every filter sees the same samples.
//!
//! The flights (airspeed 25 m/s, 100 m above Pampulha, heading north, trimmed at t = 0):
//!
//! | flight | duration | script |
//! |---|---|---|
//! | 1 | 60 s | straight and level (altitude, airspeed and course held) |
//! | 2 | 60 s | as 1 until 10 s; then elevator and throttle fixed at trim, an elevator doublet of ∓4° (nose up 10–11 s, nose down 11–12 s) excites the phugoid, which is left to oscillate |
//! | 3 | 60 s | level; 10 s climb to +50 m (pitch-limited, 12°); 25 s right turn (30° bank); 30 s left turn (−30°); 40 s wings level; 45 s descent back to 100 m |
//! | circuit | endless (240 s in [`generate`]) | rectangular circuit: 30 s legs, 90° course changes |
//! | sustained turn | 120 s | level until 10 s, then a 30° banked circle |
//! | sustained climb | 120 s | level until 10 s, then a climb to +300 m at the pitch limit |

use nalgebra::Vector3;
use serde::Serialize;

use crate::calibration::{self, AccelCalibration, CalibrationError, CalibrationProcedure};
use crate::filter::{AirSample, AttitudeFilter, GpsSample, ImuSample};
use crate::math::{self, Euler};
use crate::sensors::{SensorError, SensorProfile};
use crate::sim::head::{BaroSample, DiffPressureSample, GpsFix, HeadTick, SimulatedHead};
use crate::sim::{
    AutopilotTargets, LateralMode, ServoOverride, SimConfig, SimError, Simulator, TICK_US,
    TruthState, VerticalMode,
};

pub use crate::sim::head::{Disturbances, MagnetDisturbance, TimeWindow, Vibration};

/// Errors of flight generation and evaluation.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The sensor profile is invalid.
    #[error(transparent)]
    Sensor(#[from] SensorError),
    /// The simulator could not be set up or diverged.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A flight or evaluation option is unusable.
    #[error("flight options: {0}")]
    Options(String),
    /// The simulated accelerometer calibration failed.
    #[error("accelerometer calibration: {0}")]
    Calibration(#[from] CalibrationError),
}

/// What the aircraft flies. Serialises as its [`Flight::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum Flight {
    /// Thesis flight 1: straight and level.
    #[serde(rename = "1")]
    One,
    /// Thesis flight 2: straight and level, then an elevator doublet at 10 s (phugoid).
    #[serde(rename = "2")]
    Two,
    /// Thesis flight 3: climb at 10 s, right turn at 25 s, left turn at 30 s, descent.
    #[serde(rename = "3")]
    Three,
    /// A rectangular circuit for ever (for the gateway's simulated head).
    #[serde(rename = "circuit")]
    Circuit,
    /// A sustained 30° banked turn from 10 s.
    #[serde(rename = "turn")]
    SustainedTurn,
    /// A sustained climb from 10 s.
    #[serde(rename = "climb")]
    SustainedClimb,
    /// Parked on the ground, still, engine off (for pre-flight calibration and arming): see
    /// [`crate::sim::Simulator::park`]. Any flight after it starts in the air, trimmed.
    #[serde(rename = "parked")]
    Parked,
}

/// Doublet amplitude of flight 2, rad of elevator.
const DOUBLET_RAD: f64 = 3.0 * std::f64::consts::PI / 180.0;
/// Duration of each half of the doublet, s.
const DOUBLET_HALF_S: f64 = 1.5;
/// Climb (and descent) of flight 3, m.
const FLIGHT3_CLIMB_M: f64 = 50.0;
/// Bank of the turns, rad.
const TURN_BANK_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;
/// Leg of the circuit, s.
const CIRCUIT_LEG_S: f64 = 30.0;

impl Flight {
    /// The thesis's three flights, in order.
    pub const THESIS: [Flight; 3] = [Flight::One, Flight::Two, Flight::Three];

    /// Every flight.
    pub const ALL: [Flight; 7] = [
        Flight::One,
        Flight::Two,
        Flight::Three,
        Flight::Circuit,
        Flight::SustainedTurn,
        Flight::SustainedClimb,
        Flight::Parked,
    ];

    /// Short name (`1`, `2`, `3`, `circuit`, `turn`, `climb`, `parked`), as tables and file
    /// names use.
    pub fn name(self) -> &'static str {
        match self {
            Flight::One => "1",
            Flight::Two => "2",
            Flight::Three => "3",
            Flight::Circuit => "circuit",
            Flight::SustainedTurn => "turn",
            Flight::SustainedClimb => "climb",
            Flight::Parked => "parked",
        }
    }

    /// The flight of a [`Flight::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == name)
    }

    /// How long [`generate`] flies it, s.
    pub fn default_duration_s(self) -> f64 {
        match self {
            Flight::One | Flight::Two | Flight::Three => 60.0,
            Flight::Circuit => 240.0,
            Flight::SustainedTurn | Flight::SustainedClimb => 120.0,
            Flight::Parked => 60.0,
        }
    }

    /// The autopilot targets and scripted servo overrides at time `t_s` for an aircraft set
    /// up as `sim` was (its initial airspeed, height, heading and trim).
    pub fn schedule(self, t_s: f64, sim: &Simulator) -> (AutopilotTargets, ServoOverride) {
        let cfg = sim.config();
        let h0 = cfg.altitude_m;
        let course0 = cfg.heading_rad;
        let level = AutopilotTargets {
            airspeed_m_s: Some(cfg.airspeed_m_s),
            vertical: VerticalMode::Altitude { altitude_m: h0 },
            lateral: LateralMode::Course {
                course_rad: course0,
            },
        };
        let none = ServoOverride::NONE;
        match self {
            // Parked, nothing flies (the head does not step the airframe).
            Flight::One | Flight::Parked => (level, none),
            Flight::Two => {
                if t_s < 10.0 {
                    return (level, none);
                }
                let targets = AutopilotTargets {
                    airspeed_m_s: None,
                    vertical: VerticalMode::TrimElevator,
                    ..level
                };
                let trim_e = sim.trim().elevator_rad;
                let elevator_rad = if t_s < 10.0 + DOUBLET_HALF_S {
                    trim_e - DOUBLET_RAD
                } else if t_s < 10.0 + 2.0 * DOUBLET_HALF_S {
                    trim_e + DOUBLET_RAD
                } else {
                    return (targets, none);
                };
                let o = ServoOverride {
                    elevator: Some(elevator_rad / cfg.limits.elevator_max_rad),
                    ..none
                };
                (targets, o)
            }
            Flight::Three => {
                let altitude_m = if (10.0..45.0).contains(&t_s) {
                    h0 + FLIGHT3_CLIMB_M
                } else {
                    h0
                };
                let lateral = if t_s < 25.0 {
                    level.lateral
                } else if t_s < 30.0 {
                    LateralMode::Bank {
                        bank_rad: TURN_BANK_RAD,
                    }
                } else if t_s < 40.0 {
                    LateralMode::Bank {
                        bank_rad: -TURN_BANK_RAD,
                    }
                } else {
                    LateralMode::Bank { bank_rad: 0.0 }
                };
                (
                    AutopilotTargets {
                        vertical: VerticalMode::Altitude { altitude_m },
                        lateral,
                        ..level
                    },
                    none,
                )
            }
            Flight::Circuit => {
                let leg = (t_s / CIRCUIT_LEG_S).floor();
                let course_rad = math::wrap_pi(course0 + leg * std::f64::consts::FRAC_PI_2);
                (
                    AutopilotTargets {
                        lateral: LateralMode::Course { course_rad },
                        ..level
                    },
                    none,
                )
            }
            Flight::SustainedTurn => {
                if t_s < 10.0 {
                    return (level, none);
                }
                (
                    AutopilotTargets {
                        lateral: LateralMode::Bank {
                            bank_rad: TURN_BANK_RAD,
                        },
                        ..level
                    },
                    none,
                )
            }
            Flight::SustainedClimb => {
                let altitude_m = if t_s < 10.0 { h0 } else { h0 + 300.0 };
                (
                    AutopilotTargets {
                        vertical: VerticalMode::Altitude { altitude_m },
                        ..level
                    },
                    none,
                )
            }
        }
    }
}

impl std::fmt::Display for Flight {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How to fly a flight.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FlightOptions {
    /// Duration, s; `None` for [`Flight::default_duration_s`].
    pub duration_s: Option<f64>,
    /// The simulator's set-up (airframe, site, initial airspeed/height/heading, wind).
    pub sim: SimConfig,
    /// Scenario knobs.
    pub disturbances: Disturbances,
    /// How the accelerometer samples in [`FlightData::imu`] are calibrated.
    pub accel_calibration: AccelCalibrationMode,
}

/// How [`generate_with`] calibrates the accelerometer samples it hands to the filters
/// ([`FlightData::imu`]; the raw counts in [`FlightData::raw`] stay as the converter gave
/// them, and [`SimulatedHead`] always streams raw readings, as a real head does).
#[derive(Debug, Clone, PartialEq, Default)]
pub enum AccelCalibrationMode {
    /// The sensor model's readings as they are: the profile's full accelerometer bias, scale
    /// and misalignment reach the filters (thesis profile: a tilt of ≈ 2.9° at rest).
    #[default]
    None,
    /// Before each flight the head is calibrated with this procedure, simulated with the
    /// flight's profile and seed on the calibration's own random stream
    /// ([`calibration::simulate_procedure`]), and that calibration is applied: what a user
    /// who calibrates the accelerometer before flying gets, residual error included.
    Simulated(CalibrationProcedure),
    /// A fixed calibration (for example one stored with
    /// [`AccelCalibration::to_toml_string`]).
    Fixed(AccelCalibration),
}

impl AccelCalibrationMode {
    /// The simulated procedure with its defaults ([`CalibrationProcedure::default`]).
    pub fn simulated() -> Self {
        Self::Simulated(CalibrationProcedure::default())
    }

    /// The calibration this mode applies to a flight with `profile` and `seed` (`None` for
    /// raw readings).
    ///
    /// # Errors
    /// [`FlightError::Calibration`] if the simulated procedure fails.
    pub fn calibration_for(
        &self,
        profile: &SensorProfile,
        seed: u64,
    ) -> Result<Option<AccelCalibration>, FlightError> {
        Ok(match self {
            Self::None => None,
            Self::Simulated(procedure) => {
                Some(calibration::simulate_procedure(profile, seed, procedure)?.calibration())
            }
            Self::Fixed(c) => Some(*c),
        })
    }
}

/// Raw converter counts of one tick (what the head's frames carry with each sensor's scale).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawCounts {
    /// Time, µs.
    pub t_us: u64,
    /// Accelerometer counts.
    pub accel: Option<[i32; 3]>,
    /// Gyro counts.
    pub gyro: Option<[i32; 3]>,
    /// Magnetometer counts.
    pub mag: Option<[i32; 3]>,
    /// Barometer count.
    pub baro: Option<i32>,
    /// Differential-pressure count.
    pub diff_pressure: Option<i32>,
}

/// One flown flight: every stream, in time order, at its own rate.
#[derive(Debug, Clone)]
pub struct FlightData {
    /// Which flight.
    pub flight: Flight,
    /// The seed of the sensor noise.
    pub seed: u64,
    /// Ideal states, 50 Hz (one per IMU sample, same `t_us`).
    pub truth: Vec<TruthState>,
    /// The gyro's true total bias at each tick, rad/s.
    pub true_gyro_bias_rad_s: Vec<Vector3<f64>>,
    /// IMU samples, 50 Hz.
    pub imu: Vec<ImuSample>,
    /// GPS solutions with a fix, 5 Hz, as filters consume them.
    pub gps: Vec<GpsSample>,
    /// Every GPS report (valid or not) with position, 5 Hz.
    pub gps_fixes: Vec<GpsFix>,
    /// Airspeed, 50 Hz.
    pub air: Vec<AirSample>,
    /// Barometer, 50 Hz.
    pub baro: Vec<BaroSample>,
    /// Differential pressure, 50 Hz.
    pub diff_pressure: Vec<DiffPressureSample>,
    /// Raw counts, 50 Hz.
    pub raw: Vec<RawCounts>,
    /// The calibration applied to the accelerometer samples of [`FlightData::imu`], if any
    /// ([`FlightOptions::accel_calibration`]).
    pub accel_calibration: Option<AccelCalibration>,
}

impl FlightData {
    /// Duration from the first to the last tick, s.
    pub fn duration_s(&self) -> f64 {
        self.truth.last().map_or(0.0, |t| t.t_us as f64 * 1e-6)
    }

    fn push(&mut self, t: &HeadTick) {
        self.truth.push(t.truth);
        self.true_gyro_bias_rad_s.push(t.true_gyro_bias_rad_s);
        self.imu.push(t.imu);
        self.air.push(t.air);
        self.baro.push(t.baro);
        self.diff_pressure.push(t.diff_pressure);
        self.raw.push(RawCounts {
            t_us: t.truth.t_us,
            accel: t.accel.counts,
            gyro: t.gyro.counts,
            mag: t.mag.counts,
            baro: t.baro.count,
            diff_pressure: t.diff_pressure.count,
        });
        if let Some(fix) = t.gps {
            if fix.valid {
                self.gps.push(fix.to_sample());
            }
            self.gps_fixes.push(fix);
        }
    }
}

/// Flies `flight` with the default options (its default duration, the thesis aircraft set-up,
/// no disturbances) and sensors from `profile` seeded with `seed`.
///
/// # Errors
/// See [`generate_with`].
pub fn generate(
    flight: Flight,
    seed: u64,
    profile: &SensorProfile,
) -> Result<FlightData, FlightError> {
    generate_with(flight, seed, profile, &FlightOptions::default())
}

/// Flies `flight` with `options`.
///
/// # Errors
/// [`FlightError::Sensor`] for an invalid profile, [`FlightError::Sim`] if the aircraft
/// cannot be trimmed or diverges, [`FlightError::Options`] for a bad duration,
/// [`FlightError::Calibration`] if the simulated accelerometer calibration fails.
pub fn generate_with(
    flight: Flight,
    seed: u64,
    profile: &SensorProfile,
    options: &FlightOptions,
) -> Result<FlightData, FlightError> {
    let duration_s = options.duration_s.unwrap_or(flight.default_duration_s());
    if !(0.0..=86_400.0).contains(&duration_s) {
        return Err(FlightError::Options(format!(
            "duration {duration_s} s is not within 0..=86400 s"
        )));
    }
    let n = (duration_s * 1e6 / TICK_US as f64).round() as usize + 1;
    let mut head = SimulatedHead::new(flight, seed, profile, options)?;
    let mut data = FlightData {
        flight,
        seed,
        truth: Vec::with_capacity(n),
        true_gyro_bias_rad_s: Vec::with_capacity(n),
        imu: Vec::with_capacity(n),
        gps: Vec::with_capacity(n / 10 + 1),
        gps_fixes: Vec::with_capacity(n / 10 + 1),
        air: Vec::with_capacity(n),
        baro: Vec::with_capacity(n),
        diff_pressure: Vec::with_capacity(n),
        raw: Vec::with_capacity(n),
        accel_calibration: options.accel_calibration.calibration_for(profile, seed)?,
    };
    for _ in 0..n {
        let tick = head.try_tick_with(&ServoOverride::NONE)?;
        data.push(&tick);
    }
    if let Some(c) = &data.accel_calibration {
        for s in &mut data.imu {
            *s = c.apply_imu(s);
        }
    }
    Ok(data)
}

/// Evaluation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    /// Errors before this time are not counted (the filter still runs), s.
    pub settle_s: f64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self { settle_s: 0.0 }
    }
}

/// Per-angle errors of one run, degrees, `[roll, pitch, yaw]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Samples counted.
    pub samples: usize,
    /// Mean of (estimate − truth), degrees (Table 4.7).
    pub mean_deg: [f64; 3],
    /// Root mean square of (estimate − truth), degrees (Table 4.8).
    pub rms_deg: [f64; 3],
    /// Largest absolute error, degrees.
    pub max_abs_deg: [f64; 3],
}

/// Time series of one run, for plots.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Trace {
    /// The filter's name.
    pub filter: String,
    /// The flight.
    pub flight: Flight,
    /// Times, s.
    pub t_s: Vec<f64>,
    /// True `[roll, pitch, yaw]`, degrees.
    pub true_deg: Vec<[f64; 3]>,
    /// Estimated `[roll, pitch, yaw]`, degrees.
    pub est_deg: Vec<[f64; 3]>,
    /// True gyro bias, °/s.
    pub true_bias_dps: Vec<[f64; 3]>,
    /// Estimated gyro bias, °/s.
    pub est_bias_dps: Vec<[f64; 3]>,
}

/// Runs `filter` over `data` (after a [`AttitudeFilter::reset`]) and returns its errors with
/// the default [`EvalOptions`].
pub fn evaluate(data: &FlightData, filter: &mut dyn AttitudeFilter) -> ErrorStats {
    evaluate_with(data, filter, &EvalOptions::default()).0
}

/// Runs `filter` over `data`: the filter is reset, then at each 50 Hz tick it gets the GPS
/// solution of that tick (when there is one with a fix), the airspeed, and then the IMU
/// sample; its attitude after the IMU step is compared with the truth of the same tick.
/// Errors are `estimate − truth` per ZYX Euler angle, each wrapped into (−180°, 180°].
/// A hand-built `FlightData` whose `truth` or `true_gyro_bias_rad_s` is shorter than `imu`
/// is evaluated up to the shortest of the three.
pub fn evaluate_with(
    data: &FlightData,
    filter: &mut dyn AttitudeFilter,
    opts: &EvalOptions,
) -> (ErrorStats, Trace) {
    filter.reset();
    let n = data.imu.len();
    let mut trace = Trace {
        filter: filter.name().to_owned(),
        flight: data.flight,
        t_s: Vec::with_capacity(n),
        true_deg: Vec::with_capacity(n),
        est_deg: Vec::with_capacity(n),
        true_bias_dps: Vec::with_capacity(n),
        est_bias_dps: Vec::with_capacity(n),
    };
    let mut sum = [0.0; 3];
    let mut sum_sq = [0.0; 3];
    let mut max_abs = [0.0f64; 3];
    let mut count = 0usize;
    let mut gps = data.gps.iter().peekable();
    let ticks = data
        .imu
        .iter()
        .zip(&data.truth)
        .zip(&data.true_gyro_bias_rad_s)
        .enumerate();
    for (k, ((imu, truth), tb)) in ticks {
        while let Some(g) = gps.next_if(|g| g.t_us <= imu.t_us) {
            filter.update_gps(g);
        }
        if let Some(a) = data.air.get(k) {
            filter.update_air(a);
        }
        filter.update_imu(imu);
        let est = math::quaternion_to_euler(&filter.attitude());
        let t_s = imu.t_us as f64 * 1e-6;
        let e = euler_error_deg(&est, &truth.euler);
        if t_s >= opts.settle_s {
            for i in 0..3 {
                sum[i] += e[i];
                sum_sq[i] += e[i] * e[i];
                max_abs[i] = max_abs[i].max(e[i].abs());
            }
            count += 1;
        }
        trace.t_s.push(t_s);
        trace.true_deg.push(truth.euler.to_degrees());
        trace.est_deg.push(est.to_degrees());
        trace
            .true_bias_dps
            .push([tb.x.to_degrees(), tb.y.to_degrees(), tb.z.to_degrees()]);
        let eb = filter.gyro_bias_rad_s();
        trace
            .est_bias_dps
            .push([eb.x.to_degrees(), eb.y.to_degrees(), eb.z.to_degrees()]);
    }
    let c = count.max(1) as f64;
    let stats = ErrorStats {
        samples: count,
        mean_deg: sum.map(|s| s / c),
        rms_deg: sum_sq.map(|s| (s / c).sqrt()),
        max_abs_deg: max_abs,
    };
    (stats, trace)
}

/// `estimate − truth` per angle in degrees, each wrapped into (−180°, 180°].
pub fn euler_error_deg(est: &Euler, truth: &Euler) -> [f64; 3] {
    [
        math::wrap_pi(est.roll_rad - truth.roll_rad).to_degrees(),
        math::wrap_pi(est.pitch_rad - truth.pitch_rad).to_degrees(),
        math::wrap_pi(est.yaw_rad - truth.yaw_rad).to_degrees(),
    ]
}

/// A mean and a sample standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for a single value).
    pub std: f64,
}

impl MeanStd {
    /// Of a set of values (NaN for none).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = if values.len() > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        Self { mean, std }
    }
}

/// One filter on one flight over several seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SeedSummary {
    /// Number of seeds.
    pub seeds: usize,
    /// Mean error per angle (mean ± std over seeds), degrees.
    pub mean_deg: [MeanStd; 3],
    /// RMS error per angle (mean ± std over seeds), degrees.
    pub rms_deg: [MeanStd; 3],
}

impl SeedSummary {
    /// Aggregates runs of the same filter on the same flight with different seeds.
    pub fn from_runs(runs: &[ErrorStats]) -> Self {
        let pick = |f: &dyn Fn(&ErrorStats) -> [f64; 3]| {
            [0, 1, 2].map(|i| MeanStd::of(&runs.iter().map(|r| f(r)[i]).collect::<Vec<_>>()))
        };
        Self {
            seeds: runs.len(),
            mean_deg: pick(&|r| r.mean_deg),
            rms_deg: pick(&|r| r.rms_deg),
        }
    }
}

/// Which statistic a table shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// Mean error (Table 4.7).
    Mean,
    /// RMS error (Table 4.8).
    Rms,
}

/// Results of several filters on several flights, rows flight × angle, columns filters.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResultsTable {
    /// Column names.
    pub filters: Vec<String>,
    /// Row groups.
    pub flights: Vec<Flight>,
    /// The seeds used.
    pub seeds: Vec<u64>,
    /// The settling time excluded, s.
    pub settle_s: f64,
    /// `cells[flight][filter]`.
    pub cells: Vec<Vec<SeedSummary>>,
}

impl ResultsTable {
    /// The table as text in the layout of thesis Tables 4.7 / 4.8: one row per flight and
    /// angle (φ, θ, ψ), one column per filter, `mean ± std` over the seeds (degrees).
    pub fn format(&self, metric: Metric) -> String {
        use std::fmt::Write as _;
        let title = match metric {
            Metric::Mean => "Mean error (degrees), layout of thesis Table 4.7",
            Metric::Rms => "RMS error (degrees), layout of thesis Table 4.8",
        };
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{title}; mean ± std over {} seed(s); first {} s excluded",
            self.seeds.len(),
            self.settle_s
        );
        let width = self
            .filters
            .iter()
            .map(|f| f.chars().count())
            .max()
            .unwrap_or(0)
            .max(15);
        let _ = write!(out, "{:<8}{:<7}", "flight", "angle");
        for f in &self.filters {
            let _ = write!(out, " {f:>width$}");
        }
        out.push('\n');
        for (fi, flight) in self.flights.iter().enumerate() {
            for (ai, angle) in ["φ", "θ", "ψ"].iter().enumerate() {
                let label = if ai == 0 { flight.name() } else { "" };
                let _ = write!(out, "{label:<8}{angle:<7}");
                for cell in self.cells.get(fi).into_iter().flatten() {
                    let ms = match metric {
                        Metric::Mean => cell.mean_deg[ai],
                        Metric::Rms => cell.rms_deg[ai],
                    };
                    let text = format!("{:.2} ± {:.2}", ms.mean, ms.std);
                    let _ = write!(out, " {text:>width$}");
                }
                out.push('\n');
            }
        }
        out
    }
}

/// Progress of [`run_filters`]: runs done out of the total (one run = one filter on one
/// flight with one seed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Runs finished.
    pub done: usize,
    /// Runs in all.
    pub total: usize,
}

/// The outcome of [`run_filters`].
#[derive(Debug, Clone)]
pub struct FlightsReport {
    /// The error tables.
    pub table: ResultsTable,
    /// Traces of the first seed, `traces[flight][filter]`.
    pub traces: Vec<Vec<Trace>>,
}

/// Flies every flight once per seed and runs every filter on it.
///
/// # Errors
/// [`FlightError`] from [`generate_with`]; [`FlightError::Options`] for no seeds.
pub fn run_filters(
    flights: &[Flight],
    seeds: &[u64],
    profile: &SensorProfile,
    options: &FlightOptions,
    eval: &EvalOptions,
    filters: &mut [Box<dyn AttitudeFilter>],
    progress: &mut dyn FnMut(Progress),
) -> Result<FlightsReport, FlightError> {
    if seeds.is_empty() {
        return Err(FlightError::Options("at least one seed is needed".into()));
    }
    let total = flights.len() * seeds.len() * filters.len();
    let mut done = 0;
    let mut cells = Vec::with_capacity(flights.len());
    let mut traces = Vec::with_capacity(flights.len());
    for &flight in flights {
        let mut runs: Vec<Vec<ErrorStats>> = vec![Vec::with_capacity(seeds.len()); filters.len()];
        let mut first_traces = Vec::with_capacity(filters.len());
        for (si, &seed) in seeds.iter().enumerate() {
            let data = generate_with(flight, seed, profile, options)?;
            for (fi, filter) in filters.iter_mut().enumerate() {
                let (stats, trace) = evaluate_with(&data, filter.as_mut(), eval);
                runs[fi].push(stats);
                if si == 0 {
                    first_traces.push(trace);
                }
                done += 1;
                progress(Progress { done, total });
            }
        }
        cells.push(runs.iter().map(|r| SeedSummary::from_runs(r)).collect());
        traces.push(first_traces);
    }
    Ok(FlightsReport {
        table: ResultsTable {
            filters: filters.iter().map(|f| f.name().to_owned()).collect(),
            flights: flights.to_vec(),
            seeds: seeds.to_vec(),
            settle_s: eval.settle_s,
            cells,
        },
        traces,
    })
}

/// The scenario names [`scenario`] knows, for `estimator flights --scenario`.
pub const SCENARIOS: &[&str] = &["clean", "vibration", "magnet", "gps-outage"];

/// A named set of [`Disturbances`] (the ones that broke the thesis's prototype):
///
/// - `clean`: none;
/// - `vibration`: 1 g RMS engine vibration on the accelerometers and 0.02 rad/s on the
///   gyros, the whole flight;
/// - `magnet`: hard iron (25, −15, 10) µT and a 10 % soft-iron distortion from 20 s to 40 s;
/// - `gps-outage`: no GPS fix from 20 s to 40 s.
pub fn scenario(name: &str) -> Option<Disturbances> {
    let window = Some(TimeWindow {
        start_s: 20.0,
        end_s: 40.0,
    });
    Some(match name {
        "clean" => Disturbances::default(),
        "vibration" => Disturbances {
            vibration: Some(Vibration {
                accel_rms_m_s2: 9.81,
                gyro_rms_rad_s: 0.02,
                window: None,
            }),
            ..Disturbances::default()
        },
        "magnet" => Disturbances {
            magnet: Some(MagnetDisturbance {
                hard_iron_ut: Vector3::new(25.0, -15.0, 10.0),
                soft_iron: nalgebra::Matrix3::new(1.1, 0.05, 0.0, 0.05, 0.95, 0.0, 0.0, 0.0, 1.0),
                window,
            }),
            ..Disturbances::default()
        },
        "gps-outage" => Disturbances {
            gps_outage: window,
            ..Disturbances::default()
        },
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::UnitQuaternion;

    use super::*;
    use crate::filter::FilterStatus;

    /// A "filter" that knows the truth: zero error by construction.
    struct Oracle {
        truth: Vec<(u64, UnitQuaternion<f64>)>,
        q: UnitQuaternion<f64>,
    }

    impl AttitudeFilter for Oracle {
        fn name(&self) -> &'static str {
            "oracle"
        }
        fn update_imu(&mut self, s: &ImuSample) {
            if let Ok(k) = self.truth.binary_search_by_key(&s.t_us, |(t, _)| *t) {
                self.q = self.truth[k].1;
            }
        }
        fn attitude(&self) -> UnitQuaternion<f64> {
            self.q
        }
        fn status(&self) -> FilterStatus {
            FilterStatus::default()
        }
        fn reset(&mut self) {
            self.q = UnitQuaternion::identity();
        }
    }

    /// Gyro-only dead reckoning from a known initial attitude.
    struct GyroIntegrator {
        q0: UnitQuaternion<f64>,
        q: UnitQuaternion<f64>,
        last_t_us: Option<u64>,
        gps_seen: usize,
        air_seen: usize,
    }

    impl GyroIntegrator {
        fn new(q0: UnitQuaternion<f64>) -> Self {
            Self {
                q0,
                q: q0,
                last_t_us: None,
                gps_seen: 0,
                air_seen: 0,
            }
        }
    }

    impl AttitudeFilter for GyroIntegrator {
        fn name(&self) -> &'static str {
            "gyro"
        }
        fn update_imu(&mut self, s: &ImuSample) {
            if let Some(t0) = self.last_t_us {
                let dt = (s.t_us - t0) as f64 * 1e-6;
                self.q *= UnitQuaternion::from_scaled_axis(s.gyro_rad_s * dt);
            }
            self.last_t_us = Some(s.t_us);
        }
        fn update_gps(&mut self, _s: &GpsSample) {
            self.gps_seen += 1;
        }
        fn update_air(&mut self, _s: &AirSample) {
            self.air_seen += 1;
        }
        fn attitude(&self) -> UnitQuaternion<f64> {
            self.q
        }
        fn status(&self) -> FilterStatus {
            FilterStatus::default()
        }
        fn reset(&mut self) {
            self.q = self.q0;
            self.last_t_us = None;
            self.gps_seen = 0;
            self.air_seen = 0;
        }
    }

    fn oracle(data: &FlightData) -> Oracle {
        Oracle {
            truth: data.truth.iter().map(|t| (t.t_us, t.attitude)).collect(),
            q: UnitQuaternion::identity(),
        }
    }

    #[test]
    fn the_truth_has_zero_error() {
        let data = generate(Flight::Three, 2, &SensorProfile::thesis()).unwrap();
        let stats = evaluate(&data, &mut oracle(&data));
        assert_eq!(stats.samples, data.imu.len());
        for i in 0..3 {
            assert!(stats.rms_deg[i] < 1e-9 && stats.mean_deg[i].abs() < 1e-9);
        }
    }

    #[test]
    fn a_known_yaw_gyro_bias_gives_the_analytic_error() {
        // Only a gyro bias of 1 °/s about the local vertical, everything else perfect: on
        // flight 1 (constant attitude) the integrated yaw error is exactly 1°/s · t and roll
        // and pitch stay true.
        let q0 = Simulator::new(SimConfig::default())
            .unwrap()
            .truth()
            .attitude;
        let b = q0.inverse() * Vector3::new(0.0, 0.0, 1f64.to_radians());
        let mut profile = SensorProfile::ideal();
        profile.gyro.bias = [b.x, b.y, b.z];
        let data = generate(Flight::One, 1, &profile).unwrap();
        let mut f = GyroIntegrator::new(data.truth[0].attitude);
        let (stats, trace) = evaluate_with(&data, &mut f, &EvalOptions::default());
        // Mean of t over 0..60 s is 30, RMS is 60/√3.
        assert!((stats.mean_deg[2] - 30.0).abs() < 0.05, "{stats:?}");
        assert!((stats.rms_deg[2] - 60.0 / 3f64.sqrt()).abs() < 0.05);
        assert!(stats.rms_deg[0] < 1e-6 && stats.rms_deg[1] < 1e-6);
        assert!((stats.max_abs_deg[2] - 60.0).abs() < 1e-6);
        assert_eq!(f.gps_seen, 301);
        assert_eq!(f.air_seen, 3001);
        assert_eq!(trace.t_s.len(), 3001);
        let tb = Vector3::from(trace.true_bias_dps[0]);
        assert!((tb.norm() - 1.0).abs() < 1e-12);
        // Settling: only 30..60 s counted, mean 45°.
        let (late, _) = evaluate_with(&data, &mut f, &EvalOptions { settle_s: 30.0 });
        assert_eq!(late.samples, 1501);
        assert!((late.mean_deg[2] - 45.0).abs() < 0.05, "{late:?}");
        // Evaluation resets the filter: a second run gives the same numbers.
        assert_eq!(evaluate(&data, &mut f), stats);
    }

    #[test]
    fn yaw_error_is_wrapped() {
        let e = euler_error_deg(
            &Euler::from_degrees(0.0, 0.0, 179.0),
            &Euler::from_degrees(0.0, 0.0, -179.0),
        );
        assert!((e[2] + 2.0).abs() < 1e-9, "{e:?}");
    }

    #[test]
    fn tables_aggregate_over_seeds_in_the_thesis_layout() {
        let profile = SensorProfile::thesis();
        let options = FlightOptions {
            duration_s: Some(20.0),
            ..FlightOptions::default()
        };
        let q0 = generate_with(Flight::One, 0, &profile, &options)
            .unwrap()
            .truth[0]
            .attitude;
        let mut filters: Vec<Box<dyn AttitudeFilter>> = vec![
            Box::new(GyroIntegrator::new(q0)),
            Box::new(GyroIntegrator::new(q0)),
        ];
        let mut calls = vec![];
        let report = run_filters(
            &[Flight::One, Flight::Two],
            &[1, 2, 3],
            &profile,
            &options,
            &EvalOptions::default(),
            &mut filters,
            &mut |p| calls.push(p),
        )
        .unwrap();
        assert_eq!(calls.len(), 12);
        assert_eq!(
            calls.last().unwrap(),
            &Progress {
                done: 12,
                total: 12
            }
        );
        let t = &report.table;
        assert_eq!(t.cells.len(), 2);
        assert_eq!(t.cells[0].len(), 2);
        assert_eq!(t.cells[0][0].seeds, 3);
        // The thesis gyro biases (−2.8, 4.3, −0.7 °/s) drive a dead-reckoning filter off by
        // tens of degrees in 20 s, and the seeds' coloured bias makes them differ a little.
        assert!(t.cells[0][0].rms_deg[1].mean > 10.0);
        assert!(t.cells[0][0].rms_deg[1].std > 0.0);
        assert_eq!(report.traces.len(), 2);
        assert_eq!(report.traces[1].len(), 2);
        let text = t.format(Metric::Rms);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2 + 2 * 3, "{text}");
        assert!(lines[0].contains("Table 4.8") && lines[0].contains("3 seed"));
        assert!(lines[1].contains("gyro") && lines[1].contains("angle"));
        assert!(lines[2].starts_with('1') && lines[2].contains('φ') && lines[2].contains(" ± "));
        assert!(lines[5].starts_with('2'));
        assert!(t.format(Metric::Mean).contains("Table 4.7"));
        let s = SeedSummary::from_runs(&[
            ErrorStats {
                samples: 1,
                mean_deg: [1.0, 2.0, 3.0],
                rms_deg: [1.0, 2.0, 3.0],
                max_abs_deg: [0.0; 3],
            },
            ErrorStats {
                samples: 1,
                mean_deg: [3.0, 2.0, 1.0],
                rms_deg: [3.0, 2.0, 1.0],
                max_abs_deg: [0.0; 3],
            },
        ]);
        assert_eq!(s.mean_deg[0].mean, 2.0);
        assert!((s.mean_deg[0].std - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(s.rms_deg[1].std, 0.0);
    }

    #[test]
    fn flight_names_round_trip() {
        for f in Flight::ALL {
            assert_eq!(Flight::from_name(f.name()), Some(f));
            let v = toml::Value::try_from(f).unwrap();
            assert_eq!(v.as_str(), Some(f.name()), "serialises as its name");
        }
        assert_eq!(Flight::from_name("4"), None);
    }
}
