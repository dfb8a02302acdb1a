//! The flight simulator: a 6-DOF rigid-body fixed wing (Aerosonde, Beard & McLain 2012) over
//! a flat, non-rotating Earth, integrated with fixed-step RK4, with simple control loops and
//! servo commands a caller may override channel by channel.
//!
//! Time is simulated: [`Simulator::step`] advances exactly one 50 Hz tick (the head's loop,
//! [`TICK_US`]) in [`SimConfig::substeps`] RK4 steps, so a run depends only on its inputs.
//!
//! ```
//! use estimator::sim::{AutopilotTargets, LateralMode, ServoOverride, SimConfig, Simulator, VerticalMode};
//! let mut sim = Simulator::new(SimConfig::default()).unwrap();
//! let hold = AutopilotTargets {
//!     airspeed_m_s: Some(25.0),
//!     vertical: VerticalMode::Altitude { altitude_m: 100.0 },
//!     lateral: LateralMode::Course { course_rad: 0.0 },
//! };
//! for _ in 0..50 {
//!     sim.step(&hold, &ServoOverride::NONE);
//! }
//! assert!((sim.truth().air.airspeed_m_s - 25.0).abs() < 0.5);
//! ```
//!
//! # Layout
//! - [`aircraft`]: parameters, forces and moments, equations of motion, trim.
//! - [`autopilot`]: the control loops and their targets.
//! - [`servo`]: normalised servo commands, PWM, overrides, servo lag.
//! - [`environment`]: the site, its magnetic field, eqs. 2.25–2.26.
//! - [`head`]: the simulated sensor head: aircraft + sensor models at their rates + a
//!   scripted flight, one tick at a time (what the gateway streams).

pub mod aircraft;
pub mod autopilot;
pub mod environment;
pub mod head;
pub mod servo;

use nalgebra::{Matrix3, SVector, UnitQuaternion, Vector3};

pub use aircraft::{AirState, AircraftParams, RigidBodyState, Surfaces, Trim};
pub use autopilot::{Autopilot, AutopilotGains, AutopilotTargets, LateralMode, VerticalMode};
pub use environment::Site;
pub use servo::{ServoCommand, ServoOverride, SurfaceLimits};

use crate::math::{self, Euler};

/// One tick of the head's loop, µs (50 Hz).
pub const TICK_US: u64 = 20_000;
/// One tick, s.
pub const TICK_S: f64 = 0.02;
/// The pitch of the aircraft parked on its wheels ([`Simulator::park`]), rad: 2°, nose up.
pub const PARKED_PITCH_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;

/// Errors of the simulator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// No straight-and-level trim exists at the requested airspeed.
    #[error("cannot trim for level flight at {airspeed_m_s} m/s: {reason}")]
    Trim {
        /// The requested airspeed, m/s.
        airspeed_m_s: f64,
        /// Why.
        reason: &'static str,
    },
    /// A PWM pulse width outside 1000–2000 µs.
    #[error("PWM channel {channel}: {us} µs is outside 1000–2000 µs")]
    PwmOutOfRange {
        /// Channel index (elevator, aileron, rudder, throttle).
        channel: usize,
        /// The width, µs.
        us: u16,
    },
    /// A configuration value is unusable.
    #[error("simulator configuration: {0}")]
    Config(&'static str),
    /// The state became non-finite (the aircraft was driven out of the model's envelope).
    #[error("simulation diverged at t = {t_us} µs")]
    Diverged {
        /// Time of the bad state, µs.
        t_us: u64,
    },
}

/// How to set up a simulator.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// The airframe.
    pub aircraft: AircraftParams,
    /// Surface deflection limits and servo lag.
    pub limits: SurfaceLimits,
    /// Control-loop gains.
    pub gains: AutopilotGains,
    /// Where (origin of NED, magnetic field).
    pub site: Site,
    /// Initial (and trim) airspeed, m/s.
    pub airspeed_m_s: f64,
    /// Initial height above the site's ground, m.
    pub altitude_m: f64,
    /// Initial heading, rad.
    pub heading_rad: f64,
    /// Constant wind, NED, m/s (blowing towards).
    pub wind_ned_m_s: Vector3<f64>,
    /// RK4 steps per 50 Hz tick (8: 400 Hz internally).
    pub substeps: u32,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            aircraft: AircraftParams::aerosonde(),
            limits: SurfaceLimits::default(),
            gains: AutopilotGains::default(),
            site: Site::pampulha(),
            airspeed_m_s: 25.0,
            altitude_m: 100.0,
            heading_rad: 0.0,
            wind_ned_m_s: Vector3::zeros(),
            substeps: 8,
        }
    }
}

/// The ideal (true) state at one tick, as the sensors would see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthState {
    /// Time, µs since the start.
    pub t_us: u64,
    /// Position from the site's origin, NED, m.
    pub pos_ned_m: Vector3<f64>,
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// Ground velocity, NED, m/s.
    pub vel_ned_m_s: Vector3<f64>,
    /// Ground velocity, body axes, m/s.
    pub vel_body_m_s: Vector3<f64>,
    /// Attitude, body → NED.
    pub attitude: UnitQuaternion<f64>,
    /// The same attitude as ZYX Euler angles.
    pub euler: Euler,
    /// Body rates, rad/s.
    pub rate_body_rad_s: Vector3<f64>,
    /// Specific force (what an ideal accelerometer reads), body axes, m/s².
    pub specific_force_body_m_s2: Vector3<f64>,
    /// Airspeed, angle of attack, sideslip.
    pub air: AirState,
    /// The surfaces as they are.
    pub surfaces: Surfaces,
    /// The command applied over the last tick.
    pub command: ServoCommand,
}

/// The simulator: airframe, servos and autopilot, advanced one tick at a time.
#[derive(Debug, Clone)]
pub struct Simulator {
    cfg: SimConfig,
    j_inv: Matrix3<f64>,
    x: SVector<f64, 13>,
    surfaces: Surfaces,
    autopilot: Autopilot,
    command: ServoCommand,
    t_us: u64,
    truth: TruthState,
}

impl Simulator {
    /// A simulator trimmed for straight and level flight at the configured airspeed, height
    /// and heading.
    ///
    /// # Errors
    /// [`SimError::Trim`] if the airframe cannot trim there; [`SimError::Config`] for a
    /// non-finite or non-positive setting.
    pub fn new(cfg: SimConfig) -> Result<Self, SimError> {
        if cfg.substeps == 0 {
            return Err(SimError::Config("substeps must be at least 1"));
        }
        let finite = cfg.airspeed_m_s.is_finite()
            && cfg.airspeed_m_s > 0.0
            && cfg.altitude_m.is_finite()
            && cfg.heading_rad.is_finite()
            && cfg.wind_ned_m_s.iter().all(|w| w.is_finite());
        if !finite {
            return Err(SimError::Config(
                "airspeed, altitude, heading and wind must be finite, airspeed > 0",
            ));
        }
        let j_inv = cfg
            .aircraft
            .inertia()
            .try_inverse()
            .ok_or(SimError::Config("singular inertia matrix"))?;
        let trim = aircraft::trim_level(&cfg.aircraft, cfg.airspeed_m_s)?;
        let mut sim = Self {
            j_inv,
            x: SVector::zeros(),
            surfaces: Surfaces::default(),
            autopilot: Autopilot::new(cfg.gains, trim, cfg.limits),
            command: ServoCommand::default(),
            t_us: 0,
            truth: placeholder_truth(),
            cfg,
        };
        sim.set_trimmed();
        Ok(sim)
    }

    /// The trimmed straight and level state at the configured airspeed, height above the
    /// origin and heading, at the current time, with a fresh autopilot.
    fn set_trimmed(&mut self) {
        let cfg = &self.cfg;
        let trim = *self.autopilot.trim();
        let attitude = Euler::new(0.0, trim.alpha_rad, cfg.heading_rad).to_quaternion();
        let air_body =
            Vector3::new(trim.alpha_rad.cos(), 0.0, trim.alpha_rad.sin()) * cfg.airspeed_m_s;
        let state = RigidBodyState {
            pos_ned_m: Vector3::new(0.0, 0.0, -cfg.altitude_m),
            vel_body_m_s: air_body + attitude.inverse() * cfg.wind_ned_m_s,
            attitude,
            rate_body_rad_s: Vector3::zeros(),
        };
        self.surfaces = Surfaces {
            elevator_rad: trim.elevator_rad,
            aileron_rad: 0.0,
            rudder_rad: 0.0,
            throttle: trim.throttle,
        };
        self.command = cfg.limits.command_of(&self.surfaces);
        self.autopilot = Autopilot::new(cfg.gains, trim, cfg.limits);
        self.x = aircraft::pack(&state);
        self.truth = self.make_truth();
    }

    /// Launches a parked aircraft ([`Simulator::park`]): from now on it flies from the
    /// trimmed state it was set up in (its airspeed, its height above the origin, its
    /// heading), with a fresh autopilot, as if thrown into the air there; the time goes on.
    pub fn launch(&mut self) {
        self.set_trimmed();
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The trim the simulator started from.
    pub fn trim(&self) -> &Trim {
        self.autopilot.trim()
    }

    /// Simulated time now, s.
    pub fn t_s(&self) -> f64 {
        self.t_us as f64 * 1e-6
    }

    /// The ideal state now.
    pub fn truth(&self) -> &TruthState {
        &self.truth
    }

    /// The rigid-body state now.
    pub fn state(&self) -> RigidBodyState {
        aircraft::unpack(&self.x)
    }

    /// The autopilot's command for `targets` now, without stepping (what the channels not
    /// overridden would get).
    pub fn autopilot_command(&self, targets: &AutopilotTargets) -> ServoCommand {
        let mut ap = self.autopilot.clone();
        ap.update(
            targets,
            &self.state(),
            &self.truth.air,
            &self.truth.specific_force_body_m_s2,
            TICK_S,
        )
    }

    /// Advances one tick: the autopilot computes a command for `targets`, `overrides`
    /// replaces any channels the caller drives, the servos move and the airframe is
    /// integrated. Returns the new ideal state.
    ///
    /// If the state ever becomes non-finite (only possible when a caller flies the model far
    /// outside its envelope) the simulator stays at its last good state; see
    /// [`Simulator::try_step`] to be told.
    pub fn step(&mut self, targets: &AutopilotTargets, overrides: &ServoOverride) -> &TruthState {
        let _ = self.try_step(targets, overrides);
        &self.truth
    }

    /// Holds the aircraft parked: on the ground at the site's origin, wings level at
    /// [`PARKED_PITCH_RAD`] on its initial heading, still, engine off (neutral surfaces, no
    /// throttle), the accelerometer feeling the ground's reaction and the pitot the wind
    /// along the nose. [`Simulator::launch`] puts it back in the air. The time does not
    /// advance; see [`Simulator::step_parked`].
    pub fn park(&mut self) {
        let attitude = Euler::new(0.0, PARKED_PITCH_RAD, self.cfg.heading_rad).to_quaternion();
        let pos_ned_m = Vector3::zeros();
        let (lat_deg, lon_deg) = self.cfg.site.lat_lon_deg(&pos_ned_m);
        // The air moves past the still aircraft at minus the wind; a pitot reads only what
        // comes at the nose (a tail wind reads nothing).
        let air_body = attitude.inverse() * -self.cfg.wind_ned_m_s;
        let airspeed_m_s = air_body.x.max(0.0);
        self.truth = TruthState {
            t_us: self.t_us,
            pos_ned_m,
            lat_deg,
            lon_deg,
            alt_msl_m: self.cfg.site.alt_msl_m(&pos_ned_m),
            vel_ned_m_s: Vector3::zeros(),
            vel_body_m_s: Vector3::zeros(),
            attitude,
            euler: math::quaternion_to_euler(&attitude),
            rate_body_rad_s: Vector3::zeros(),
            specific_force_body_m_s2: attitude.inverse()
                * Vector3::new(0.0, 0.0, -math::GRAVITY_M_S2),
            air: AirState {
                airspeed_m_s,
                alpha_rad: 0.0,
                beta_rad: 0.0,
            },
            surfaces: Surfaces::default(),
            command: ServoCommand::default(),
        };
    }

    /// One tick parked ([`Simulator::park`]): the time advances, nothing moves.
    pub fn step_parked(&mut self) -> &TruthState {
        self.t_us += TICK_US;
        self.park();
        &self.truth
    }

    /// [`Simulator::step`], reporting divergence.
    ///
    /// # Errors
    /// [`SimError::Diverged`] if integration produced a non-finite state; the simulator
    /// then keeps its previous state and time.
    pub fn try_step(
        &mut self,
        targets: &AutopilotTargets,
        overrides: &ServoOverride,
    ) -> Result<&TruthState, SimError> {
        let state = self.state();
        let auto = self.autopilot.update(
            targets,
            &state,
            &self.truth.air,
            &self.truth.specific_force_body_m_s2,
            TICK_S,
        );
        let cmd = overrides.apply(auto);
        let h = TICK_S / f64::from(self.cfg.substeps);
        let (mut x, mut surfaces) = (self.x, self.surfaces);
        for _ in 0..self.cfg.substeps {
            self.cfg.limits.advance(&mut surfaces, &cmd, h);
            x = self.rk4(&x, &surfaces, h);
            let e = x.fixed_rows::<4>(6).normalize();
            x.fixed_rows_mut::<4>(6).copy_from(&e);
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(SimError::Diverged {
                t_us: self.t_us + TICK_US,
            });
        }
        self.x = x;
        self.surfaces = surfaces;
        self.command = cmd;
        self.t_us += TICK_US;
        self.truth = self.make_truth();
        Ok(&self.truth)
    }

    fn rk4(&self, x: &SVector<f64, 13>, u: &Surfaces, h: f64) -> SVector<f64, 13> {
        let p = &self.cfg.aircraft;
        let w = &self.cfg.wind_ned_m_s;
        let f = |x: &SVector<f64, 13>| aircraft::derivative(p, &self.j_inv, x, u, w).dx;
        let k1 = f(x);
        let k2 = f(&(x + k1 * (h / 2.0)));
        let k3 = f(&(x + k2 * (h / 2.0)));
        let k4 = f(&(x + k3 * h));
        x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
    }

    fn make_truth(&self) -> TruthState {
        let d = aircraft::derivative(
            &self.cfg.aircraft,
            &self.j_inv,
            &self.x,
            &self.surfaces,
            &self.cfg.wind_ned_m_s,
        );
        let s = aircraft::unpack(&self.x);
        let (lat_deg, lon_deg) = self.cfg.site.lat_lon_deg(&s.pos_ned_m);
        TruthState {
            t_us: self.t_us,
            pos_ned_m: s.pos_ned_m,
            lat_deg,
            lon_deg,
            alt_msl_m: self.cfg.site.alt_msl_m(&s.pos_ned_m),
            vel_ned_m_s: s.attitude * s.vel_body_m_s,
            vel_body_m_s: s.vel_body_m_s,
            attitude: s.attitude,
            euler: math::quaternion_to_euler(&s.attitude),
            rate_body_rad_s: s.rate_body_rad_s,
            specific_force_body_m_s2: d.specific_force_body_m_s2,
            air: d.air,
            surfaces: self.surfaces,
            command: self.command,
        }
    }
}

fn placeholder_truth() -> TruthState {
    TruthState {
        t_us: 0,
        pos_ned_m: Vector3::zeros(),
        lat_deg: 0.0,
        lon_deg: 0.0,
        alt_msl_m: 0.0,
        vel_ned_m_s: Vector3::zeros(),
        vel_body_m_s: Vector3::zeros(),
        attitude: UnitQuaternion::identity(),
        euler: Euler::default(),
        rate_body_rad_s: Vector3::zeros(),
        specific_force_body_m_s2: Vector3::zeros(),
        air: AirState::default(),
        surfaces: Surfaces::default(),
        command: ServoCommand::default(),
    }
}

#[cfg(test)]
mod tests;
