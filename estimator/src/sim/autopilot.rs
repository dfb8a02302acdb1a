//! Simple control loops, enough to fly scripted manoeuvres (successive loop closure after
//! Beard & McLain ch. 6, gains chosen for the Aerosonde at 25 m/s):
//!
//! - airspeed → throttle (PI about the trim throttle);
//! - altitude → pitch command (PI, saturated: a large altitude step is a climb or descent at
//!   the pitch limit), pitch → elevator (PD about the trim elevator);
//! - course → bank command (PI, saturated), bank → aileron (PID);
//! - lateral specific force → rudder (PI), which keeps turns coordinated;
//! - bank → aileron has a small integral so steady turns reach the commanded bank.

use nalgebra::Vector3;

use super::aircraft::{AirState, RigidBodyState, Trim};
use super::servo::{ServoCommand, SurfaceLimits};
use crate::math::{self, GRAVITY_M_S2};

/// What the longitudinal loops hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VerticalMode {
    /// Height above the site's ground (−D), m.
    Altitude {
        /// Target height, m.
        altitude_m: f64,
    },
    /// A pitch angle, rad.
    Pitch {
        /// Target pitch, rad.
        pitch_rad: f64,
    },
    /// Elevator fixed at its trim (open loop: the airframe's own dynamics, e.g. the phugoid).
    TrimElevator,
}

/// What the lateral loops hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LateralMode {
    /// Course over ground, rad from north, clockwise.
    Course {
        /// Target course, rad.
        course_rad: f64,
    },
    /// A bank angle, rad (positive right wing down).
    Bank {
        /// Target bank, rad.
        bank_rad: f64,
    },
}

/// The autopilot's targets for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutopilotTargets {
    /// Airspeed to hold with the throttle, m/s; `None` holds the trim throttle.
    pub airspeed_m_s: Option<f64>,
    /// Longitudinal mode.
    pub vertical: VerticalMode,
    /// Lateral mode.
    pub lateral: LateralMode,
}

/// Gains and limits of the loops (units: rad, m, m/s, throttle fraction).
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(missing_docs)] // kp/ki/kd of each loop, named after it.
pub struct AutopilotGains {
    pub airspeed_kp: f64,
    pub airspeed_ki: f64,
    pub altitude_kp: f64,
    pub altitude_ki: f64,
    /// Pitch-command limits, rad.
    pub pitch_max_rad: f64,
    pub pitch_min_rad: f64,
    pub pitch_kp: f64,
    pub pitch_kd: f64,
    pub course_kp: f64,
    pub course_ki: f64,
    /// Bank-command limit in course mode, rad.
    pub bank_max_rad: f64,
    pub roll_kp: f64,
    pub roll_kd: f64,
    pub roll_ki: f64,
    /// Rudder per lateral specific force in g (the turn-coordinator "ball").
    pub side_force_kp: f64,
    pub side_force_ki: f64,
}

impl Default for AutopilotGains {
    fn default() -> Self {
        Self {
            airspeed_kp: 0.05,
            airspeed_ki: 0.02,
            altitude_kp: 0.03,
            altitude_ki: 0.004,
            pitch_max_rad: 12f64.to_radians(),
            pitch_min_rad: -8f64.to_radians(),
            // δe = kp (θc − θ) − kd q, both in rad of elevator; negative because positive δe
            // pitches the nose down.
            pitch_kp: -1.5,
            pitch_kd: -0.3,
            course_kp: 1.5,
            course_ki: 0.02,
            bank_max_rad: 30f64.to_radians(),
            roll_kp: 0.8,
            roll_kd: 0.08,
            roll_ki: 0.1,
            side_force_kp: 0.4,
            side_force_ki: 0.8,
        }
    }
}

/// The loops and their integrators.
#[derive(Debug, Clone)]
pub struct Autopilot {
    gains: AutopilotGains,
    trim: Trim,
    limits: SurfaceLimits,
    airspeed_int: f64,
    altitude_int: f64,
    course_int: f64,
    roll_int: f64,
    side_force_int: f64,
}

impl Autopilot {
    /// Loops around a trim.
    pub fn new(gains: AutopilotGains, trim: Trim, limits: SurfaceLimits) -> Self {
        Self {
            gains,
            trim,
            limits,
            airspeed_int: 0.0,
            altitude_int: 0.0,
            course_int: 0.0,
            roll_int: 0.0,
            side_force_int: 0.0,
        }
    }

    /// The trim the loops work about.
    pub fn trim(&self) -> &Trim {
        &self.trim
    }

    /// The command for this step, `dt_s` after the previous one.
    pub fn update(
        &mut self,
        targets: &AutopilotTargets,
        s: &RigidBodyState,
        air: &AirState,
        specific_force_body_m_s2: &Vector3<f64>,
        dt_s: f64,
    ) -> ServoCommand {
        let g = &self.gains;
        let e = math::quaternion_to_euler(&s.attitude);
        let rate = s.rate_body_rad_s;

        // Throttle.
        let throttle = match targets.airspeed_m_s {
            Some(v) => {
                let err = v - air.airspeed_m_s;
                let raw =
                    self.trim.throttle + g.airspeed_kp * err + g.airspeed_ki * self.airspeed_int;
                // Integrate only while not saturated (anti-windup).
                if (0.0..=1.0).contains(&raw) {
                    self.airspeed_int += err * dt_s;
                }
                raw.clamp(0.0, 1.0)
            }
            None => self.trim.throttle,
        };

        // Elevator.
        let pitch_cmd = match targets.vertical {
            VerticalMode::Altitude { altitude_m } => {
                let err = altitude_m + s.pos_ned_m.z;
                let raw =
                    self.trim.alpha_rad + g.altitude_kp * err + g.altitude_ki * self.altitude_int;
                if err.abs() < 10.0 {
                    self.altitude_int += err * dt_s;
                }
                Some(raw.clamp(g.pitch_min_rad, g.pitch_max_rad))
            }
            VerticalMode::Pitch { pitch_rad } => Some(pitch_rad),
            VerticalMode::TrimElevator => None,
        };
        let elevator_rad = match pitch_cmd {
            Some(theta_c) => {
                self.trim.elevator_rad + g.pitch_kp * (theta_c - e.pitch_rad) - g.pitch_kd * rate.y
            }
            None => self.trim.elevator_rad,
        };

        // Aileron.
        let bank_cmd = match targets.lateral {
            LateralMode::Course { course_rad } => {
                let vel_ned = s.attitude * s.vel_body_m_s;
                let course = vel_ned.y.atan2(vel_ned.x);
                let err = math::wrap_pi(course_rad - course);
                let raw = g.course_kp * err + g.course_ki * self.course_int;
                if err.abs() < 10f64.to_radians() {
                    self.course_int += err * dt_s;
                }
                raw.clamp(-g.bank_max_rad, g.bank_max_rad)
            }
            LateralMode::Bank { bank_rad } => bank_rad,
        };
        let roll_err = bank_cmd - e.roll_rad;
        let aileron_rad = g.roll_kp * roll_err + g.roll_ki * self.roll_int - g.roll_kd * rate.x;
        if roll_err.abs() < 10f64.to_radians() && aileron_rad.abs() < self.limits.aileron_max_rad {
            self.roll_int += roll_err * dt_s;
        }

        // Rudder: centre the ball (null the lateral specific force, f_y = 0: a coordinated
        // turn). A slip to the right (β > 0) reads f_y < 0 and needs nose right, i.e. δr < 0.
        let ball = specific_force_body_m_s2.y / GRAVITY_M_S2;
        let rudder_rad = g.side_force_kp * ball + g.side_force_ki * self.side_force_int;
        if rudder_rad.abs() < self.limits.rudder_max_rad {
            self.side_force_int += ball * dt_s;
        }

        self.limits.command_of(&super::aircraft::Surfaces {
            elevator_rad,
            aileron_rad,
            rudder_rad,
            throttle,
        })
    }
}

/// The bank of a steady coordinated turn at airspeed `v` and turn rate `omega`:
/// `φ = atan(V ω / g)`.
pub fn coordinated_bank_rad(airspeed_m_s: f64, turn_rate_rad_s: f64) -> f64 {
    (airspeed_m_s * turn_rate_rad_s / GRAVITY_M_S2).atan()
}
