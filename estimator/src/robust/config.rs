//! The robust filter's settings: physical noise figures and detector thresholds, one set for
//! every recording.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Settings of [`super::RobustFilter`]. Every field is a physical quantity in the unit its name
/// says; [`RobustConfig::default`] is the one set used for every BROAD trial. Serde, so the
/// registry's settings file (`estimator run --settings FILE.toml`, section `[robust]`) can
/// override any field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobustConfig {
    /// White gyro noise density, rad/s/√Hz (BROAD's myon IMU measures ≈1.0e-4 at rest).
    pub gyro_noise_rad_s_rt_hz: f64,
    /// Relative gyro scale and misalignment uncertainty (e.g. 0.005 = 0.5 %): adds attitude
    /// process noise proportional to the rotation rate.
    pub gyro_scale_uncertainty: f64,
    /// Initial standard deviation of each gyro scale-factor error (estimated online; 0.01 =
    /// 1 %).
    pub gyro_scale_initial: f64,
    /// Random walk of the gyro scale-factor errors, 1/√s.
    pub gyro_scale_walk_rt_s: f64,
    /// Gyro cross-axis sensitivity (off-diagonal scale terms, relative; 0.02 = 2 %). They are
    /// not states: a cross-axis error `C ω` acts as a bias that changes whenever the rate
    /// changes, so each step adds bias process noise of `gyro_cross_axis² · |Δω|²` per axis
    /// (less the expected share of the gyro's measured white part, low-passed over
    /// `vibration_filter_s / 2`: vibration is no manoeuvre), and the bias re-converges after
    /// every change of manoeuvre. 0 = off.
    pub gyro_cross_axis: f64,
    /// Gyro bias random walk, rad/s/√s.
    pub gyro_bias_walk_rad_s_rt_s: f64,
    /// Initial gyro bias standard deviation, rad/s.
    pub gyro_bias_initial_rad_s: f64,
    /// White accelerometer noise density, m/s²/√Hz.
    pub accel_noise_m_s2_rt_hz: f64,
    /// Initial standard deviation of the accelerometer bias (estimated online, observable
    /// as the body turns), m/s².
    pub accel_bias_initial_m_s2: f64,
    /// Random walk of the accelerometer bias, m/s²/√s.
    pub accel_bias_walk_m_s2_rt_s: f64,
    /// Time constant of the vibration estimate (white part of the accelerometer signal,
    /// which widens the velocity process noise), s.
    pub vibration_filter_s: f64,
    /// Accelerometer full-scale range, m/s² (a sample at ≥ 98 % of it counts as clipped, and
    /// the accelerometer is then trusted less for a second); 0 = unknown, never clipped.
    pub accel_range_m_s2: f64,
    /// Typical horizontal speed of the IMU while it moves without a velocity sensor, m/s:
    /// the "velocity stays bounded" pseudo-measurement that makes gravity observable.
    pub motion_speed_m_s: f64,
    /// Correlation time of that speed, s: the pseudo-measurement counts as one independent
    /// measurement per this interval.
    pub motion_speed_corr_s: f64,
    /// Speed bound while the rest detector says "at rest", m/s.
    pub rest_speed_m_s: f64,
    /// Rest detection: low-passed rotation rate below this, rad/s.
    pub rest_gyro_rad_s: f64,
    /// Rest detection: accelerometer deviation from its low-passed value below this, m/s².
    pub rest_accel_m_s2: f64,
    /// Rest detection: the conditions must hold this long, s.
    pub rest_min_s: f64,
    /// Rest detection: low-pass time constant of the detector's signals, s.
    pub rest_filter_s: f64,
    /// Heading error of the magnetometer in an undisturbed field (local inhomogeneity,
    /// residual calibration), rad, one standard deviation.
    pub mag_heading_sigma_rad: f64,
    /// Correlation time of that heading error, s.
    pub mag_heading_corr_s: f64,
    /// The magnetometer's own white heading noise, rad, one standard deviation per sample.
    /// Greater than 0: the field's heading error is a state (first-order Gauss–Markov with
    /// `mag_heading_sigma_rad` and `mag_heading_corr_s`) measured with this noise, so that
    /// heading changes are seen as precisely as the magnetometer allows. 0: the error is
    /// allowed for by de-weighting each sample (`σ²·τ/Δt`), the default.
    pub mag_heading_white_rad: f64,
    /// With the field's heading error a state and the gate on: after this long of an
    /// undisturbed field rejected by the gate without a break, the heading's variance is
    /// reopened by `initial_heading_rad` (the heading, not the field, is wrong), s.
    pub mag_reacquire_s: f64,
    /// Magnetic declination, rad (east of true north positive): the heading is true heading.
    /// 0 makes it magnetic heading (BROAD's truth is aligned to magnetic north).
    pub mag_declination_rad: f64,
    /// Known dip (inclination) of the earth field at the site, rad (positive down, NED), e.g.
    /// from a world magnetic model; with `mag_dip_sigma_rad` > 0 the measured dip becomes a
    /// tilt measurement about the horizontal axis perpendicular to the field (independent of
    /// the accelerometer, so it separates tilt from accelerometer bias). Unused when
    /// `mag_dip_sigma_rad` is 0.
    pub mag_dip_rad: f64,
    /// Error of the known dip against the field the magnetometer sees (model error, residual
    /// calibration), rad, one standard deviation, correlated over `mag_heading_corr_s`; 0 =
    /// the dip is not used (the default: a lab's field is not the model's).
    pub mag_dip_sigma_rad: f64,
    /// Heading innovation gate, in standard deviations of the expected heading error
    /// (estimate plus field error); a larger innovation is treated as a disturbance. 0 = off
    /// (the default: on BROAD it changes nothing, and a heading that has drifted beyond the
    /// gate, e.g. under heavy vibration, is re-acquired only slowly).
    pub mag_gate_sigmas: f64,
    /// Gate of the known-field dip measurement, in standard deviations of what the model
    /// expects (estimate plus dip error): a larger innovation is a distortion within the
    /// detector's tolerances and is not used.
    pub mag_dip_gate_sigmas: f64,
    /// Magnetic disturbance: relative field-norm deviation from the learned reference.
    pub mag_norm_tolerance: f64,
    /// Magnetic disturbance: dip-angle deviation from the learned reference, rad.
    pub mag_dip_tolerance_rad: f64,
    /// The field must be undisturbed this long before heading updates resume, s.
    pub mag_min_undisturbed_s: f64,
    /// A disturbed but steady field becomes the new reference after this long, s.
    pub mag_new_reference_s: f64,
    /// Time constant of the reference's slow adaptation while undisturbed, s.
    pub mag_reference_filter_s: f64,
    /// GPS velocity noise (VTG speed and course), m/s, one standard deviation per fix.
    pub gps_velocity_sigma_m_s: f64,
    /// Heading from GPS course in straight and level flight: how far course may be from
    /// heading (crab angle in wind, sideslip), rad, one standard deviation, correlated over
    /// `mag_heading_corr_s`. Used while the GPS speed is above `min_airspeed_m_s`, the
    /// estimated bank below `course_max_roll_rad` and the turn rate below
    /// `course_max_turn_rate_rad_s`.
    pub course_heading_sigma_rad: f64,
    /// Use the course heading only while the magnetometer is not (disturbed or rejected): a
    /// known, undisturbed field is the better heading reference, and the course is off it by
    /// the crab angle in a crosswind.
    pub course_heading_fallback: bool,
    /// Straight flight for the course heading: largest bank, rad.
    pub course_max_roll_rad: f64,
    /// Straight flight for the course heading: largest turn rate, rad/s.
    pub course_max_turn_rate_rad_s: f64,
    /// Without GPS, an airspeed above this means "flying": the air-velocity vector replaces
    /// the bounded-speed pseudo-measurement, m/s.
    pub min_airspeed_m_s: f64,
    /// How far the air-velocity vector may be from the ground velocity (wind changes,
    /// sideslip, angle of attack), m/s.
    pub air_velocity_sigma_m_s: f64,
    /// Correlation time of that difference, s.
    pub air_velocity_corr_s: f64,
    /// Initial tilt (roll/pitch) standard deviation, rad.
    pub initial_tilt_rad: f64,
    /// Initial heading standard deviation, rad.
    pub initial_heading_rad: f64,
    /// Coarse alignment at start: the accelerometer and magnetometer are averaged over this
    /// long before filtering begins (the output meanwhile is the attitude of the averages), s.
    pub align_s: f64,
    /// A gap between samples longer than this resets the filter, s.
    pub max_gap_s: f64,
    /// Latency compensation, s: [`crate::filter::AttitudeFilter::attitude`] is predicted this far ahead
    /// with the last bias-corrected rate (0 = the filter's own time). Causal: a prediction
    /// from past samples, for a sensor whose output lags the motion by a known group delay.
    /// The integration itself adds no lag (each gyro sample acts over the interval that ends
    /// at its time stamp), so this is the sensor's delay beyond that, not a discretisation
    /// correction; off by default (ROBUST.md, "Discretisation and output time").
    pub output_lead_s: f64,
    /// Rotate each accelerometer and magnetometer sample into NED with the attitude of the
    /// middle of its sample interval, `q_{k−1} ⊗ exp(ω_k·Δt/2)`, instead of the interval's
    /// start `q_{k−1}` (accelerometer) or end `q_k` (magnetometer). Under the sample model the
    /// gyro integration assumes (each sample is the mean over `[t_{k−1}, t_k]`) this pairs each
    /// sample with the attitude of the same instant, and makes the velocity increment
    /// second-order accurate; it depends only on the sample interval. On by default
    /// (ROBUST.md, "Discretisation and output time").
    pub mid_interval_pairing: bool,
    /// Coordinated flight as a bank reference (thesis §6.5; ROBUST.md, "Coordinated
    /// flight"): while flying on airspeed (above `min_airspeed_m_s`), the lateral specific
    /// force `f_y = ω_z·V − g·(R e_y)_z` is taken to be zero, a roll measurement that does not
    /// use the accelerometer at all (the turn rate from the gyro times the airspeed gives the
    /// centripetal acceleration the bank must balance). This is how far the real `f_y` may be
    /// from zero (sideslip in manoeuvres, gusts), m/s², one standard deviation, correlated
    /// over `coordinated_corr_s`; the gyro's measured white noise times the airspeed is added.
    /// 0 = off (the default: a handheld IMU does not fly coordinated).
    pub coordinated_sigma_m_s2: f64,
    /// Correlation time of that lateral-force error, s.
    pub coordinated_corr_s: f64,
    /// Largest angle of attack the coordinated-flight reference believes, rad: the angle of
    /// the ground velocity in body axes (from the velocity estimate and the GPS climb rate)
    /// is clipped to it; it gives the `−ω_x·V·sin α` term of the centripetal acceleration.
    pub coordinated_alpha_max_rad: f64,
    /// Sideslip after rolling, for the coordinated-flight reference: the lateral force may be
    /// off by this much per rad/s of RMS roll rate over `coordinated_corr_s`, m/s² per rad/s
    /// (m/s).
    pub coordinated_roll_slip_m_s: f64,
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self {
            gyro_noise_rad_s_rt_hz: 1.5e-4,
            gyro_scale_uncertainty: 0.001,
            gyro_scale_initial: 0.003,
            gyro_scale_walk_rt_s: 1.0e-5,
            gyro_cross_axis: 0.0,
            gyro_bias_walk_rad_s_rt_s: 2.0e-5,
            gyro_bias_initial_rad_s: 0.02,
            accel_noise_m_s2_rt_hz: 3.0e-3,
            accel_bias_initial_m_s2: 0.005,
            accel_bias_walk_m_s2_rt_s: 1.0e-4,
            vibration_filter_s: 1.0,
            accel_range_m_s2: 0.0,
            motion_speed_m_s: 0.15,
            motion_speed_corr_s: 1.0,
            rest_speed_m_s: 0.01,
            rest_gyro_rad_s: 2.0_f64.to_radians(),
            rest_accel_m_s2: 0.5,
            rest_min_s: 1.5,
            rest_filter_s: 0.5,
            mag_heading_sigma_rad: 3.0_f64.to_radians(),
            mag_heading_corr_s: 30.0,
            mag_heading_white_rad: 0.0,
            mag_reacquire_s: 5.0,
            mag_declination_rad: 0.0,
            mag_dip_rad: 0.0,
            mag_dip_sigma_rad: 0.0,
            mag_gate_sigmas: 0.0,
            mag_dip_gate_sigmas: 3.0,
            mag_norm_tolerance: 0.1,
            mag_dip_tolerance_rad: 10.0_f64.to_radians(),
            mag_min_undisturbed_s: 0.5,
            mag_new_reference_s: 60.0,
            mag_reference_filter_s: 30.0,
            gps_velocity_sigma_m_s: 0.3,
            course_heading_sigma_rad: 2.0_f64.to_radians(),
            course_heading_fallback: false,
            course_max_roll_rad: 10.0_f64.to_radians(),
            course_max_turn_rate_rad_s: 2.0_f64.to_radians(),
            min_airspeed_m_s: 8.0,
            air_velocity_sigma_m_s: 1.0,
            air_velocity_corr_s: 5.0,
            initial_tilt_rad: 10.0_f64.to_radians(),
            initial_heading_rad: 30.0_f64.to_radians(),
            align_s: 0.5,
            max_gap_s: 0.5,
            output_lead_s: 0.0,
            mid_interval_pairing: true,
            coordinated_sigma_m_s2: 0.0,
            coordinated_corr_s: 1.0,
            coordinated_alpha_max_rad: 15.0_f64.to_radians(),
            coordinated_roll_slip_m_s: 4.0,
        }
    }
}

/// A setting that cannot work.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RobustConfigError {
    /// A setting that must be a finite, strictly positive number is not.
    #[error("robust filter setting `{name}` must be finite and > 0, got {value}")]
    NotPositive {
        /// The field's name.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A setting outside its allowed range.
    #[error("robust filter setting `{name}` must be in [{min}, {max}], got {value}")]
    OutOfRange {
        /// The field's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// A relative tolerance outside (0, 1).
    #[error("robust filter setting `{name}` must be in (0, 1), got {value}")]
    NotFraction {
        /// The field's name.
        name: &'static str,
        /// The value given.
        value: f64,
    },
}

impl RobustConfig {
    /// These settings with the fields given in `toml_text` (`key = value` lines, the field
    /// names of this struct) replaced; an unknown field or a wrong type is an error.
    ///
    /// # Errors
    /// The TOML parser's or serde's message.
    pub fn with_overrides(&self, toml_text: &str) -> Result<Self, String> {
        let mut table = toml::Value::try_from(self).map_err(|e| e.to_string())?;
        let extra: toml::Table = toml_text
            .parse::<toml::Table>()
            .map_err(|e| e.to_string())?;
        if let Some(t) = table.as_table_mut() {
            t.extend(extra);
        }
        table.try_into().map_err(|e| e.to_string())
    }

    /// Settings for the thesis's sensor head (ADXL345 / ITG-3200 / HMC5883L at 50 Hz, Tables
    /// 4.1–4.4): large gyro bias (up to ≈4.3 °/s), scale errors and cross-axis terms (≈2 %), noisier sensors,
    /// and the declination of Pampulha in 2013 (−22.4°), since its flights are scored against
    /// true heading; the known field (dip, heading 1.5° gated at 3σ) and the coordinated-flight
    /// bank reference, since it flies with airspeed. Everything else as
    /// [`RobustConfig::default`].
    pub fn thesis_head() -> Self {
        Self {
            gyro_noise_rad_s_rt_hz: 3.0e-4,
            gyro_bias_initial_rad_s: 0.1,
            gyro_scale_initial: 0.03,
            // Table 4.1's gyro cross-axis sensitivity (2 %): not a state (only the diagonal
            // scale errors are), so it is process noise proportional to the rate, and bias
            // process noise at every change of rate (`gyro_cross_axis`).
            gyro_scale_uncertainty: 0.02,
            gyro_cross_axis: 0.02,
            gyro_bias_walk_rad_s_rt_s: 5.0e-5,
            accel_noise_m_s2_rt_hz: 0.03,
            mag_declination_rad: (-7.32f64).atan2(17.78),
            // IGRF at Pampulha, 2013 (the simulator's field, estimator/README.md): dip
            // −34.6°; a world magnetic model's inclination is good to ≈0.3°.
            mag_dip_rad: (-13.30f64).atan2(17.78f64.hypot(-7.32)),
            mag_dip_sigma_rad: 0.3_f64.to_radians(),
            accel_range_m_s2: 2.0 * 9.80665,
            accel_bias_initial_m_s2: 0.4,
            coordinated_sigma_m_s2: 0.1,
            // With the field known (declination from the model, ≈0.3–0.5°) and the
            // magnetometer calibrated (≈1° residual): 1.5°, and an innovation gate at 3σ so
            // that a distortion which passes the norm / dip detector (some orientations of a
            // magnet in a turn do) cannot pull the heading (ROBUST.md, "Heading under
            // vibration").
            mag_heading_sigma_rad: 1.5_f64.to_radians(),
            // The field's heading error as a state, measured with the magnetometer's own
            // noise (the HMC5883L's ≈0.2 µT on the ≈19 µT horizontal field: ≈0.5°), so that
            // a heading jump (the cross-axis terms in a fast roll) is seen at once.
            mag_heading_white_rad: 0.5_f64.to_radians(),
            mag_gate_sigmas: 3.0,
            // In a crosswind the course is the heading plus the crab angle (14° for 6 m/s
            // across 25 m/s), far beyond the 2° allowed for; with the field known, the
            // magnetometer holds the heading and the course stands in only while it is
            // disturbed (ROBUST.md, "Wind and the course heading").
            course_heading_fallback: true,
            ..Self::default()
        }
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`RobustConfigError`] naming the first setting that is not finite and positive, or a
    /// relative tolerance outside (0, 1).
    pub fn validate(&self) -> Result<(), RobustConfigError> {
        let positive = [
            ("gyro_noise_rad_s_rt_hz", self.gyro_noise_rad_s_rt_hz),
            ("gyro_scale_initial", self.gyro_scale_initial),
            ("gyro_scale_walk_rt_s", self.gyro_scale_walk_rt_s),
            ("gyro_bias_walk_rad_s_rt_s", self.gyro_bias_walk_rad_s_rt_s),
            ("gyro_bias_initial_rad_s", self.gyro_bias_initial_rad_s),
            ("accel_noise_m_s2_rt_hz", self.accel_noise_m_s2_rt_hz),
            ("accel_bias_initial_m_s2", self.accel_bias_initial_m_s2),
            ("accel_bias_walk_m_s2_rt_s", self.accel_bias_walk_m_s2_rt_s),
            ("vibration_filter_s", self.vibration_filter_s),
            ("motion_speed_m_s", self.motion_speed_m_s),
            ("motion_speed_corr_s", self.motion_speed_corr_s),
            ("rest_speed_m_s", self.rest_speed_m_s),
            ("rest_gyro_rad_s", self.rest_gyro_rad_s),
            ("rest_accel_m_s2", self.rest_accel_m_s2),
            ("rest_min_s", self.rest_min_s),
            ("rest_filter_s", self.rest_filter_s),
            ("mag_heading_sigma_rad", self.mag_heading_sigma_rad),
            ("mag_heading_corr_s", self.mag_heading_corr_s),
            ("mag_dip_tolerance_rad", self.mag_dip_tolerance_rad),
            ("mag_min_undisturbed_s", self.mag_min_undisturbed_s),
            ("mag_new_reference_s", self.mag_new_reference_s),
            ("mag_reference_filter_s", self.mag_reference_filter_s),
            ("gps_velocity_sigma_m_s", self.gps_velocity_sigma_m_s),
            ("course_heading_sigma_rad", self.course_heading_sigma_rad),
            ("course_max_roll_rad", self.course_max_roll_rad),
            (
                "course_max_turn_rate_rad_s",
                self.course_max_turn_rate_rad_s,
            ),
            ("min_airspeed_m_s", self.min_airspeed_m_s),
            ("air_velocity_sigma_m_s", self.air_velocity_sigma_m_s),
            ("air_velocity_corr_s", self.air_velocity_corr_s),
            ("initial_tilt_rad", self.initial_tilt_rad),
            ("initial_heading_rad", self.initial_heading_rad),
            ("align_s", self.align_s),
            ("max_gap_s", self.max_gap_s),
            ("coordinated_corr_s", self.coordinated_corr_s),
            ("mag_dip_gate_sigmas", self.mag_dip_gate_sigmas),
            ("mag_reacquire_s", self.mag_reacquire_s),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(RobustConfigError::NotPositive { name, value });
            }
        }
        use std::f64::consts::{FRAC_PI_2, PI};
        // (name, value, min, max, whether max itself is allowed): finite and in range.
        let ranged = [
            (
                "mag_heading_white_rad",
                self.mag_heading_white_rad,
                0.0,
                f64::INFINITY,
                true,
            ),
            (
                "mag_gate_sigmas",
                self.mag_gate_sigmas,
                0.0,
                f64::INFINITY,
                true,
            ),
            (
                "mag_dip_sigma_rad",
                self.mag_dip_sigma_rad,
                0.0,
                f64::INFINITY,
                true,
            ),
            ("mag_dip_rad", self.mag_dip_rad, -FRAC_PI_2, FRAC_PI_2, true),
            (
                "coordinated_sigma_m_s2",
                self.coordinated_sigma_m_s2,
                0.0,
                f64::INFINITY,
                true,
            ),
            (
                "coordinated_alpha_max_rad",
                self.coordinated_alpha_max_rad,
                0.0,
                FRAC_PI_2,
                false,
            ),
            (
                "coordinated_roll_slip_m_s",
                self.coordinated_roll_slip_m_s,
                0.0,
                f64::INFINITY,
                true,
            ),
            ("gyro_cross_axis", self.gyro_cross_axis, 0.0, 1.0, false),
            (
                "accel_range_m_s2",
                self.accel_range_m_s2,
                0.0,
                f64::INFINITY,
                true,
            ),
            (
                "mag_declination_rad",
                self.mag_declination_rad,
                -PI,
                PI,
                true,
            ),
            ("output_lead_s", self.output_lead_s, 0.0, 0.1, true),
        ];
        for (name, value, min, max, max_allowed) in ranged {
            let below_max = if max_allowed {
                value <= max
            } else {
                value < max
            };
            if !(value.is_finite() && value >= min && below_max) {
                return Err(RobustConfigError::OutOfRange {
                    name,
                    value,
                    min,
                    max,
                });
            }
        }
        let fractions = [
            ("gyro_scale_uncertainty", self.gyro_scale_uncertainty),
            ("mag_norm_tolerance", self.mag_norm_tolerance),
        ];
        for (name, value) in fractions {
            if !(value.is_finite() && value > 0.0 && value < 1.0) {
                return Err(RobustConfigError::NotFraction { name, value });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_replace_named_fields_and_reject_unknown_ones() {
        let base = RobustConfig::thesis_head();
        let c = base.with_overrides("mag_declination_rad = 0.0").unwrap();
        assert_eq!(c.mag_declination_rad, 0.0);
        assert_ne!(base.mag_declination_rad, 0.0);
        assert_eq!(
            RobustConfig {
                mag_declination_rad: base.mag_declination_rad,
                ..c
            },
            base
        );
        assert!(base.with_overrides("no_such_field = 1").is_err());
        assert!(base.with_overrides("mag_declination_rad = \"x\"").is_err());
        assert!(base.with_overrides("mag_declination_rad = ").is_err());
    }

    #[test]
    fn default_is_valid_and_bad_values_are_named() {
        assert_eq!(RobustConfig::default().validate(), Ok(()));
        let bad = RobustConfig {
            motion_speed_m_s: f64::NAN,
            ..RobustConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(RobustConfigError::NotPositive {
                name: "motion_speed_m_s",
                ..
            })
        ));
        let bad = RobustConfig {
            mag_norm_tolerance: 1.5,
            ..RobustConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(RobustConfigError::NotFraction {
                name: "mag_norm_tolerance",
                ..
            })
        ));
    }
}
