//! Servo commands in normalised units, their PWM pulse widths, and the servos that move the
//! surfaces.
//!
//! Normalised units: elevator, aileron and rudder in −1..=1 (±1 is full deflection,
//! [`SurfaceLimits`]), throttle in 0..=1. PWM: surfaces `1500 + 500 · cmd` µs, throttle
//! `1000 + 1000 · cmd` µs, i.e. every channel spans 1000–2000 µs.
//!
//! Signs follow Beard & McLain: positive elevator is trailing edge down (nose down), positive
//! aileron rolls right, positive rudder yaws left.

use super::SimError;
use super::aircraft::Surfaces;

/// Lowest pulse width accepted, µs.
pub const PWM_MIN_US: u16 = 1000;
/// Highest pulse width accepted, µs.
pub const PWM_MAX_US: u16 = 2000;

/// The four actuator commands in normalised units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoCommand {
    /// Elevator, −1..=1.
    pub elevator: f64,
    /// Aileron, −1..=1.
    pub aileron: f64,
    /// Rudder, −1..=1.
    pub rudder: f64,
    /// Throttle, 0..=1.
    pub throttle: f64,
}

impl ServoCommand {
    /// The same command with every channel clamped into its range (NaN becomes neutral).
    pub fn clamped(self) -> Self {
        let c = |x: f64, lo: f64| if x.is_nan() { 0.0 } else { x.clamp(lo, 1.0) };
        Self {
            elevator: c(self.elevator, -1.0),
            aileron: c(self.aileron, -1.0),
            rudder: c(self.rudder, -1.0),
            throttle: c(self.throttle, 0.0),
        }
    }

    /// Pulse widths `[elevator, aileron, rudder, throttle]`, µs.
    pub fn to_pwm_us(self) -> [u16; 4] {
        let c = self.clamped();
        let surf = |x: f64| (1500.0 + 500.0 * x).round() as u16;
        [
            surf(c.elevator),
            surf(c.aileron),
            surf(c.rudder),
            (1000.0 + 1000.0 * c.throttle).round() as u16,
        ]
    }

    /// The command for pulse widths `[elevator, aileron, rudder, throttle]`, µs.
    ///
    /// # Errors
    /// [`SimError::PwmOutOfRange`] for a width outside 1000–2000 µs.
    pub fn from_pwm_us(pwm_us: [u16; 4]) -> Result<Self, SimError> {
        for (channel, &us) in pwm_us.iter().enumerate() {
            if !(PWM_MIN_US..=PWM_MAX_US).contains(&us) {
                return Err(SimError::PwmOutOfRange { channel, us });
            }
        }
        let surf = |us: u16| (f64::from(us) - 1500.0) / 500.0;
        Ok(Self {
            elevator: surf(pwm_us[0]),
            aileron: surf(pwm_us[1]),
            rudder: surf(pwm_us[2]),
            throttle: (f64::from(pwm_us[3]) - 1000.0) / 1000.0,
        })
    }
}

/// Per-channel overrides of the autopilot: `Some` channels come from the caller (a pilot, a
/// gateway, a scripted doublet), `None` channels from the internal autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoOverride {
    /// Elevator, −1..=1.
    pub elevator: Option<f64>,
    /// Aileron, −1..=1.
    pub aileron: Option<f64>,
    /// Rudder, −1..=1.
    pub rudder: Option<f64>,
    /// Throttle, 0..=1.
    pub throttle: Option<f64>,
}

impl ServoOverride {
    /// No override: the autopilot flies.
    pub const NONE: Self = Self {
        elevator: None,
        aileron: None,
        rudder: None,
        throttle: None,
    };

    /// Every channel from `cmd` (manual or external control).
    pub fn all(cmd: ServoCommand) -> Self {
        Self {
            elevator: Some(cmd.elevator),
            aileron: Some(cmd.aileron),
            rudder: Some(cmd.rudder),
            throttle: Some(cmd.throttle),
        }
    }

    /// `auto` with the overridden channels replaced.
    pub fn apply(&self, auto: ServoCommand) -> ServoCommand {
        ServoCommand {
            elevator: self.elevator.unwrap_or(auto.elevator),
            aileron: self.aileron.unwrap_or(auto.aileron),
            rudder: self.rudder.unwrap_or(auto.rudder),
            throttle: self.throttle.unwrap_or(auto.throttle),
        }
        .clamped()
    }
}

/// Full deflections and servo lag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceLimits {
    /// Elevator deflection at ±1, rad.
    pub elevator_max_rad: f64,
    /// Aileron deflection at ±1, rad.
    pub aileron_max_rad: f64,
    /// Rudder deflection at ±1, rad.
    pub rudder_max_rad: f64,
    /// First-order time constant of the surface servos, s.
    pub servo_tau_s: f64,
    /// First-order time constant of the motor, s.
    pub motor_tau_s: f64,
}

impl Default for SurfaceLimits {
    fn default() -> Self {
        Self {
            elevator_max_rad: 25f64.to_radians(),
            aileron_max_rad: 25f64.to_radians(),
            rudder_max_rad: 25f64.to_radians(),
            servo_tau_s: 0.03,
            motor_tau_s: 0.1,
        }
    }
}

impl SurfaceLimits {
    /// The deflections a settled command gives.
    pub fn deflections(&self, cmd: &ServoCommand) -> Surfaces {
        let c = cmd.clamped();
        Surfaces {
            elevator_rad: c.elevator * self.elevator_max_rad,
            aileron_rad: c.aileron * self.aileron_max_rad,
            rudder_rad: c.rudder * self.rudder_max_rad,
            throttle: c.throttle,
        }
    }

    /// The normalised command of a deflection (clamped).
    pub fn command_of(&self, s: &Surfaces) -> ServoCommand {
        ServoCommand {
            elevator: s.elevator_rad / self.elevator_max_rad,
            aileron: s.aileron_rad / self.aileron_max_rad,
            rudder: s.rudder_rad / self.rudder_max_rad,
            throttle: s.throttle,
        }
        .clamped()
    }

    /// Moves the surfaces `dt_s` towards the command (exact first-order lag).
    pub fn advance(&self, s: &mut Surfaces, cmd: &ServoCommand, dt_s: f64) {
        let target = self.deflections(cmd);
        let ks = 1.0 - (-dt_s / self.servo_tau_s).exp();
        let km = 1.0 - (-dt_s / self.motor_tau_s).exp();
        s.elevator_rad += ks * (target.elevator_rad - s.elevator_rad);
        s.aileron_rad += ks * (target.aileron_rad - s.aileron_rad);
        s.rudder_rad += ks * (target.rudder_rad - s.rudder_rad);
        s.throttle += km * (target.throttle - s.throttle);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pwm_round_trips_and_rejects_out_of_range() {
        let cmd = ServoCommand {
            elevator: -0.5,
            aileron: 0.25,
            rudder: 1.0,
            throttle: 0.3,
        };
        assert_eq!(cmd.to_pwm_us(), [1250, 1625, 2000, 1300]);
        assert_eq!(ServoCommand::from_pwm_us(cmd.to_pwm_us()).unwrap(), cmd);
        assert!(matches!(
            ServoCommand::from_pwm_us([1500, 1500, 2100, 1000]),
            Err(SimError::PwmOutOfRange {
                channel: 2,
                us: 2100
            })
        ));
        let wild = ServoCommand {
            elevator: 3.0,
            aileron: f64::NAN,
            rudder: -7.0,
            throttle: -1.0,
        };
        assert_eq!(wild.to_pwm_us(), [2000, 1500, 1000, 1000]);
    }

    #[test]
    fn override_replaces_only_its_channels() {
        let auto = ServoCommand {
            elevator: 0.1,
            aileron: 0.2,
            rudder: 0.3,
            throttle: 0.4,
        };
        let o = ServoOverride {
            elevator: Some(-0.2),
            ..ServoOverride::NONE
        };
        let c = o.apply(auto);
        assert_eq!((c.elevator, c.aileron, c.throttle), (-0.2, 0.2, 0.4));
    }
}
