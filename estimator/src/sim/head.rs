//! The simulated sensor head: the aircraft flying a scripted [`Flight`], its ideal signals
//! passed through the sensor models at the head's rates, one 50 Hz tick at a time.
//!
//! Each [`SimulatedHead::tick`] gives the ideal state and every reading of that tick: IMU
//! (accelerometer, gyro, magnetometer; 50 Hz, the head's loop), barometer and differential
//! pressure (50 Hz, read in the same I2C cycle), and every 10th tick a GPS solution (5 Hz,
//! as the LEA-6T reports it in GGA and VTG). Readings carry both physical values and raw
//! converter counts. The first tick reads the initial state at t = 0; each later one advances
//! the aircraft 20 ms first. Ticks can go on for ever (the [`Flight::Circuit`] flight never
//! ends), and a caller may fly the aircraft itself with [`SimulatedHead::tick_with`].
//!
//! Scenario knobs ([`Disturbances`]): engine vibration on the accelerometer and gyro, a nearby
//! magnet (hard and soft iron), a GPS outage, wind.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::environment;
use super::{AutopilotTargets, ServoOverride, SimError, Simulator, TICK_S, TICK_US, TruthState};
use crate::filter::{AirSample, GpsSample, ImuSample};
use crate::flights::{Flight, FlightError, FlightOptions};
use crate::sensors::{self, SensorProfile, SensorStream, SensorSuite, TriaxialReading};

/// A window of simulated time, `[start_s, end_s)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeWindow {
    /// Start, s.
    pub start_s: f64,
    /// End, s (exclusive).
    pub end_s: f64,
}

impl TimeWindow {
    /// Whether `t_s` lies inside.
    pub fn contains(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s < self.end_s
    }
}

/// Engine vibration: broadband (white at the 50 Hz sampling, i.e. aliased engine harmonics)
/// acceleration and angular rate added to the ideal signals before the sensor models, so the
/// accelerometer saturates as a real one would.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vibration {
    /// RMS acceleration per axis, m/s² (several g for a petrol engine on a stiff mount).
    pub accel_rms_m_s2: f64,
    /// RMS angular rate per axis, rad/s.
    pub gyro_rms_rad_s: f64,
    /// When; `None` for the whole flight.
    pub window: Option<TimeWindow>,
}

/// A magnet or iron near the magnetometer: `m' = A m + h` on the body-axis field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagnetDisturbance {
    /// Hard-iron offset `h`, body axes, µT.
    pub hard_iron_ut: Vector3<f64>,
    /// Soft-iron matrix `A` (identity for none).
    pub soft_iron: Matrix3<f64>,
    /// When; `None` for the whole flight.
    pub window: Option<TimeWindow>,
}

/// Scenario knobs; the default disturbs nothing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Disturbances {
    /// Engine vibration.
    pub vibration: Option<Vibration>,
    /// A nearby magnet.
    pub magnet: Option<MagnetDisturbance>,
    /// No GPS fix inside this window (the receiver still reports, with `valid = false`).
    pub gps_outage: Option<TimeWindow>,
}

/// One GPS solution as the receiver reports it (GGA + VTG).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsFix {
    /// Time of the solution, µs.
    pub t_us: u64,
    /// Whether the receiver has a fix (GGA quality 1) or not (quality 0, an outage).
    pub valid: bool,
    /// GGA latitude, degrees.
    pub lat_deg: f64,
    /// GGA longitude, degrees.
    pub lon_deg: f64,
    /// GGA altitude above mean sea level, m (at the GGA field's resolution).
    pub alt_msl_m: f64,
    /// The receiver's NED velocity, m/s (VTG gives its horizontal part).
    pub vel_ned_m_s: Vector3<f64>,
    /// VTG speed over ground, m/s.
    pub speed_over_ground_m_s: f64,
    /// VTG true course, rad in [0, 2π).
    pub course_rad: f64,
    /// Satellites used (GGA).
    pub satellites: u8,
    /// Horizontal dilution of precision (GGA).
    pub hdop: f64,
}

impl GpsFix {
    /// The filters' view of the solution.
    pub fn to_sample(&self) -> GpsSample {
        GpsSample {
            t_us: self.t_us,
            speed_over_ground_m_s: self.speed_over_ground_m_s,
            course_rad: self.course_rad,
            alt_msl_m: self.alt_msl_m,
        }
    }
}

/// A barometer reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroSample {
    /// Time, µs.
    pub t_us: u64,
    /// Static pressure, Pa.
    pub pressure_pa: f64,
    /// Raw count, if the sensor is digital.
    pub count: Option<i32>,
    /// The altitude eq. 2.25 gives for the reading, m MSL.
    pub pressure_altitude_m: f64,
    /// Air temperature (standard atmosphere at the true altitude, 0.1 °C resolution), °C.
    pub temperature_c: f64,
}

/// A differential-pressure reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffPressureSample {
    /// Time, µs.
    pub t_us: u64,
    /// Dynamic pressure, Pa.
    pub pressure_pa: f64,
    /// Raw count, if the sensor is digital.
    pub count: Option<i32>,
}

/// Everything of one 50 Hz tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadTick {
    /// The ideal state.
    pub truth: TruthState,
    /// The gyro's true total bias at this tick (constant + coloured), rad/s: what a
    /// bias-estimating filter should find.
    pub true_gyro_bias_rad_s: Vector3<f64>,
    /// Accelerometer, m/s², with counts.
    pub accel: TriaxialReading,
    /// Gyro, rad/s, with counts.
    pub gyro: TriaxialReading,
    /// Magnetometer, µT, with counts.
    pub mag: TriaxialReading,
    /// The IMU sample a filter consumes.
    pub imu: ImuSample,
    /// Barometer.
    pub baro: BaroSample,
    /// Differential pressure.
    pub diff_pressure: DiffPressureSample,
    /// Airspeed from the differential pressure (eq. 2.26).
    pub air: AirSample,
    /// A GPS solution, on every 10th tick (5 Hz).
    pub gps: Option<GpsFix>,
}

/// The simulated head.
#[derive(Debug, Clone)]
pub struct SimulatedHead {
    sim: Simulator,
    sensors: SensorSuite,
    flight: Flight,
    disturbances: Disturbances,
    dist_rng: ChaCha8Rng,
    gps_every: u64,
    ticks: u64,
    alt_resolution_m: f64,
    profile: SensorProfile,
}

impl SimulatedHead {
    /// A head on an aircraft that will fly `flight`, with sensors from `profile` seeded by
    /// `seed`.
    ///
    /// # Errors
    /// [`FlightError::Sensor`] for an invalid profile, [`FlightError::Sim`] if the aircraft
    /// cannot be set up.
    pub fn new(
        flight: Flight,
        seed: u64,
        profile: &SensorProfile,
        options: &FlightOptions,
    ) -> Result<Self, FlightError> {
        profile.validate("<profile>")?;
        let mut sim = Simulator::new(options.sim.clone())?;
        if flight == Flight::Parked {
            sim.park();
        }
        let mut dist_rng = ChaCha8Rng::seed_from_u64(seed);
        dist_rng.set_stream(SensorStream::Disturbance as u64);
        Ok(Self {
            sim,
            sensors: SensorSuite::new(profile, seed),
            flight,
            disturbances: options.disturbances,
            dist_rng,
            gps_every: (50.0 / profile.gps.rate_hz).round().max(1.0) as u64,
            ticks: 0,
            alt_resolution_m: profile.gps.altitude_resolution_m,
            profile: profile.clone(),
        })
    }

    /// The simulator underneath.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// The scripted flight.
    pub fn flight(&self) -> Flight {
        self.flight
    }

    /// Switches to another scripted flight from the next tick on (its script is read at the
    /// current simulated time; the aircraft is not re-trimmed). Into [`Flight::Parked`] the
    /// aircraft is on the ground at once; out of it, it is launched
    /// ([`crate::sim::Simulator::launch`]).
    pub fn set_flight(&mut self, flight: Flight) {
        match (self.flight == Flight::Parked, flight == Flight::Parked) {
            (false, true) => self.sim.park(),
            (true, false) => self.sim.launch(),
            _ => {}
        }
        self.flight = flight;
    }

    /// The sensor profile (each converter's `lsb` is the scale the raw counts need).
    pub fn profile(&self) -> &SensorProfile {
        &self.profile
    }

    /// The next tick flying the caller's own autopilot targets (e.g. a guided mode) instead
    /// of the script, with the caller's overrides.
    pub fn tick_with_targets(
        &mut self,
        targets: &AutopilotTargets,
        overrides: &ServoOverride,
    ) -> HeadTick {
        if self.ticks > 0 {
            if self.flight == Flight::Parked {
                self.sim.step_parked();
            } else {
                self.sim.step(targets, overrides);
            }
        }
        self.read()
    }

    /// The next tick with the scripted flight's autopilot and overrides.
    pub fn tick(&mut self) -> HeadTick {
        self.tick_inner(None)
    }

    /// The next tick with the scripted autopilot targets but the caller's overrides (for
    /// example a gateway passing a pilot's PWM through): `Some` channels of `overrides`
    /// replace both the autopilot and the script.
    pub fn tick_with(&mut self, overrides: &ServoOverride) -> HeadTick {
        self.tick_inner(Some(overrides))
    }

    /// [`SimulatedHead::tick_with`], reporting a diverged simulation instead of holding the
    /// last state.
    ///
    /// # Errors
    /// [`SimError::Diverged`].
    pub fn try_tick_with(&mut self, overrides: &ServoOverride) -> Result<HeadTick, SimError> {
        if self.ticks > 0 {
            if self.flight == Flight::Parked {
                self.sim.step_parked();
            } else {
                let (targets, scripted) = self.flight.schedule(self.sim.t_s(), &self.sim);
                let merged = merge(&scripted, overrides);
                self.sim.try_step(&targets, &merged)?;
            }
        }
        Ok(self.read())
    }

    fn tick_inner(&mut self, overrides: Option<&ServoOverride>) -> HeadTick {
        if self.ticks > 0 {
            if self.flight == Flight::Parked {
                self.sim.step_parked();
            } else {
                let (targets, scripted) = self.flight.schedule(self.sim.t_s(), &self.sim);
                let merged = match overrides {
                    Some(o) => merge(&scripted, o),
                    None => scripted,
                };
                self.sim.step(&targets, &merged);
            }
        }
        self.read()
    }

    fn read(&mut self) -> HeadTick {
        let truth = *self.sim.truth();
        let t_s = truth.t_us as f64 * 1e-6;
        let mut f = truth.specific_force_body_m_s2;
        let mut w = truth.rate_body_rad_s;
        let active = |w: Option<TimeWindow>| w.is_none_or(|win| win.contains(t_s));
        if let Some(v) = self.disturbances.vibration.filter(|v| active(v.window)) {
            for i in 0..3 {
                f[i] += v.accel_rms_m_s2 * sensors::normal(&mut self.dist_rng);
                w[i] += v.gyro_rms_rad_s * sensors::normal(&mut self.dist_rng);
            }
        }
        let mut m = truth.attitude.inverse() * self.sim.config().site.mag_ned_ut;
        if let Some(d) = self.disturbances.magnet.filter(|d| active(d.window)) {
            m = d.soft_iron * m + d.hard_iron_ut;
        }
        let dt = TICK_S;
        let accel = self.sensors.accel.measure(&f, dt);
        let gyro = self.sensors.gyro.measure(&w, dt);
        let true_gyro_bias_rad_s = self.sensors.gyro.bias();
        let mag = self.sensors.mag.measure(&m, dt);
        let imu = ImuSample {
            t_us: truth.t_us,
            gyro_rad_s: gyro.value,
            accel_m_s2: accel.value,
            mag_ut: Some(mag.value),
        };
        let p_static = environment::static_pressure_pa(truth.alt_msl_m);
        let b = self.sensors.baro.measure(p_static, dt);
        let baro = BaroSample {
            t_us: truth.t_us,
            pressure_pa: b.value,
            count: b.count,
            pressure_altitude_m: environment::pressure_altitude_m(b.value),
            temperature_c: (environment::temperature_c(truth.alt_msl_m) * 10.0).round() / 10.0,
        };
        let q = environment::dynamic_pressure_pa(truth.air.airspeed_m_s);
        let d = self.sensors.diff_pressure.measure(q, dt);
        let diff_pressure = DiffPressureSample {
            t_us: truth.t_us,
            pressure_pa: d.value,
            count: d.count,
        };
        let air = AirSample {
            t_us: truth.t_us,
            airspeed_m_s: environment::airspeed_from_dynamic_pressure_m_s(d.value),
        };
        let gps = (self.ticks % self.gps_every == 0).then(|| self.gps_fix(&truth, t_s));
        self.ticks += 1;
        HeadTick {
            truth,
            true_gyro_bias_rad_s,
            accel,
            gyro,
            mag,
            imu,
            baro,
            diff_pressure,
            air,
            gps,
        }
    }

    fn gps_fix(&mut self, truth: &TruthState, t_s: f64) -> GpsFix {
        let dt = self.gps_every as f64 * TICK_S;
        let meas = self
            .sensors
            .gps
            .measure(&truth.pos_ned_m, &truth.vel_ned_m_s, dt);
        let site = &self.sim.config().site;
        let (lat_deg, lon_deg) = site.lat_lon_deg(&meas.position_ned_m);
        let mut alt = site.alt_msl_m(&meas.position_ned_m);
        if self.alt_resolution_m > 0.0 {
            alt = (alt / self.alt_resolution_m).round() * self.alt_resolution_m;
        }
        let v = meas.velocity_ned_m_s;
        let valid = !self
            .disturbances
            .gps_outage
            .is_some_and(|w| w.contains(t_s));
        GpsFix {
            t_us: truth.t_us,
            valid,
            lat_deg,
            lon_deg,
            alt_msl_m: alt,
            vel_ned_m_s: v,
            speed_over_ground_m_s: v.x.hypot(v.y),
            course_rad: v.y.atan2(v.x).rem_euclid(std::f64::consts::TAU),
            satellites: if valid { 9 } else { 0 },
            hdop: if valid { 0.9 } else { 99.99 },
        }
    }
}

fn merge(scripted: &ServoOverride, caller: &ServoOverride) -> ServoOverride {
    ServoOverride {
        elevator: caller.elevator.or(scripted.elevator),
        aileron: caller.aileron.or(scripted.aileron),
        rudder: caller.rudder.or(scripted.rudder),
        throttle: caller.throttle.or(scripted.throttle),
    }
}

// Keep the tick length and the head's 50 Hz loop in one place.
const _: () = assert!(TICK_US == 20_000);
