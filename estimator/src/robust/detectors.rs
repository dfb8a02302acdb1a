//! The two detectors that decide which measurements the robust filter may trust: rest (the
//! IMU does not move, so the gyro reads its bias and the velocity is zero) and magnetic
//! disturbance (the field's norm or dip left the learned reference, so heading must come from
//! the gyro alone).

use nalgebra::Vector3;

/// First-order low-pass gain for a step `dt_s` and time constant `tau_s`.
pub(crate) fn lowpass_gain(dt_s: f64, tau_s: f64) -> f64 {
    let x = dt_s / tau_s;
    if x < 0.02 {
        // 1 − e^(−x) by its series: exact to < 1e-8 relative here, and no exp() per sample.
        x * (1.0 - x * (0.5 - x * (1.0 / 6.0 - x / 24.0)))
    } else {
        1.0 - (-x).exp()
    }
}

/// Rest detection from the gyro and the accelerometer.
///
/// At rest when, for at least `min_s` seconds, the low-passed bias-corrected rotation rate is
/// below `gyro_rad_s` and the accelerometer stays within `accel_m_s2` of its own low-passed
/// value (a tap or a vibration breaks rest at once).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RestDetector {
    gyro_lp_rad_s: Vector3<f64>,
    accel_lp_m_s2: Vector3<f64>,
    still_s: f64,
    primed: bool,
}

impl RestDetector {
    pub(crate) fn new() -> Self {
        Self {
            gyro_lp_rad_s: Vector3::zeros(),
            accel_lp_m_s2: Vector3::zeros(),
            still_s: 0.0,
            primed: false,
        }
    }

    /// Feeds one sample; returns whether the IMU is at rest.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn update(
        &mut self,
        dt_s: f64,
        gyro_corrected_rad_s: &Vector3<f64>,
        accel_m_s2: &Vector3<f64>,
        filter_s: f64,
        gyro_threshold_rad_s: f64,
        accel_threshold_m_s2: f64,
        min_s: f64,
    ) -> bool {
        if !self.primed {
            self.gyro_lp_rad_s = *gyro_corrected_rad_s;
            self.accel_lp_m_s2 = *accel_m_s2;
            self.primed = true;
        }
        let k = lowpass_gain(dt_s, filter_s);
        self.gyro_lp_rad_s += (gyro_corrected_rad_s - self.gyro_lp_rad_s) * k;
        self.accel_lp_m_s2 += (accel_m_s2 - self.accel_lp_m_s2) * k;
        let still = self.gyro_lp_rad_s.norm() < gyro_threshold_rad_s
            && gyro_corrected_rad_s.norm() < 4.0 * gyro_threshold_rad_s
            && (accel_m_s2 - self.accel_lp_m_s2).norm() < accel_threshold_m_s2;
        if still {
            self.still_s += dt_s;
        } else {
            self.still_s = 0.0;
        }
        self.still_s >= min_s
    }
}

/// Settings of the magnetic detector, copied out of the filter's configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MagDetectorSettings {
    pub(crate) norm_tolerance: f64,
    pub(crate) dip_tolerance_rad: f64,
    pub(crate) min_undisturbed_s: f64,
    pub(crate) new_reference_s: f64,
    pub(crate) reference_filter_s: f64,
    /// The earth field's dip from a model, when known: the reference dip from the start if
    /// the first field seen does not contradict it (that field is measured in an attitude
    /// that may still be degrees off, e.g. after aligning under vibration); the reference
    /// then does not follow the measured dip.
    pub(crate) known_dip_rad: Option<f64>,
}

/// Magnetic disturbance detection: the field's norm and dip against a learned reference.
///
/// The reference is the first field seen, then follows the undisturbed field slowly. A field
/// that leaves it by more than the tolerances is "disturbed": heading updates stop. If a
/// disturbed field stays steady (within the same tolerances of a candidate) for
/// `new_reference_s`, the candidate becomes the reference: the environment changed for good.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MagDetector {
    ref_norm_ut: f64,
    ref_dip_rad: f64,
    has_reference: bool,
    undisturbed_s: f64,
    cand_norm_ut: f64,
    cand_dip_rad: f64,
    cand_s: f64,
    has_candidate: bool,
    /// The reference dip is the model's (`known_dip_rad`).
    dip_from_model: bool,
    /// A field has been called disturbed since the start.
    seen_disturbance: bool,
}

impl MagDetector {
    pub(crate) fn new() -> Self {
        Self {
            ref_norm_ut: 0.0,
            ref_dip_rad: 0.0,
            has_reference: false,
            undisturbed_s: 0.0,
            cand_norm_ut: 0.0,
            cand_dip_rad: 0.0,
            cand_s: 0.0,
            has_candidate: false,
            dip_from_model: false,
            seen_disturbance: false,
        }
    }

    /// Whether a field has been called disturbed since the start: a `false` from
    /// [`MagDetector::update`] before that is the first clean stretch being timed, not a
    /// refusal.
    pub(crate) fn seen_disturbance(&self) -> bool {
        self.seen_disturbance
    }

    /// The learned reference `(norm µT, dip rad)`, once there is one.
    pub(crate) fn reference(&self) -> Option<(f64, f64)> {
        self.has_reference
            .then_some((self.ref_norm_ut, self.ref_dip_rad))
    }

    /// How far a field `(norm µT, dip rad)` is from the reference, in units of the tolerance
    /// (the larger of norm and dip): above 1 the detector calls it disturbed. 0 before there
    /// is a reference (the field then becomes it).
    pub(crate) fn ratio(&self, s: &MagDetectorSettings, norm_ut: f64, dip_rad: f64) -> f64 {
        if !self.has_reference {
            return 0.0;
        }
        let norm = (norm_ut - self.ref_norm_ut).abs() / (s.norm_tolerance * self.ref_norm_ut);
        let dip = (dip_rad - self.ref_dip_rad).abs() / s.dip_tolerance_rad;
        norm.max(dip)
    }

    fn close(s: &MagDetectorSettings, norm_a: f64, dip_a: f64, norm_b: f64, dip_b: f64) -> bool {
        (norm_a - norm_b).abs() <= s.norm_tolerance * norm_b
            && (dip_a - dip_b).abs() <= s.dip_tolerance_rad
    }

    /// Feeds one field measurement (its norm and its dip in the current attitude estimate,
    /// whose tilt uncertainty is `tilt_sigma_rad`); returns whether heading updates may use
    /// it.
    pub(crate) fn update(
        &mut self,
        s: &MagDetectorSettings,
        dt_s: f64,
        norm_ut: f64,
        dip_rad: f64,
        tilt_sigma_rad: f64,
    ) -> bool {
        if !self.has_reference {
            self.ref_norm_ut = norm_ut;
            self.ref_dip_rad = dip_rad;
            self.has_reference = true;
            if let Some(known) = s.known_dip_rad {
                // The model's dip, unless this field contradicts it beyond the tolerance plus
                // three standard deviations of the tilt it was measured in (a wrong site).
                if (dip_rad - known).abs() <= s.dip_tolerance_rad + 3.0 * tilt_sigma_rad {
                    self.ref_dip_rad = known;
                    self.dip_from_model = true;
                }
            }
        }
        if Self::close(s, norm_ut, dip_rad, self.ref_norm_ut, self.ref_dip_rad) {
            self.has_candidate = false;
            self.undisturbed_s += dt_s;
            let k = lowpass_gain(dt_s, s.reference_filter_s);
            self.ref_norm_ut += (norm_ut - self.ref_norm_ut) * k;
            if !self.dip_from_model {
                self.ref_dip_rad += (dip_rad - self.ref_dip_rad) * k;
            }
            return self.undisturbed_s >= s.min_undisturbed_s;
        }
        self.undisturbed_s = 0.0;
        self.seen_disturbance = true;
        if !self.has_candidate
            || !Self::close(s, norm_ut, dip_rad, self.cand_norm_ut, self.cand_dip_rad)
        {
            self.cand_norm_ut = norm_ut;
            self.cand_dip_rad = dip_rad;
            self.cand_s = 0.0;
            self.has_candidate = true;
        } else {
            let k = lowpass_gain(dt_s, 1.0);
            self.cand_norm_ut += (norm_ut - self.cand_norm_ut) * k;
            self.cand_dip_rad += (dip_rad - self.cand_dip_rad) * k;
            self.cand_s += dt_s;
            if self.cand_s >= s.new_reference_s {
                self.ref_norm_ut = self.cand_norm_ut;
                self.ref_dip_rad = self.cand_dip_rad;
                self.has_candidate = false;
                self.dip_from_model = false;
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> MagDetectorSettings {
        MagDetectorSettings {
            norm_tolerance: 0.1,
            dip_tolerance_rad: 10f64.to_radians(),
            min_undisturbed_s: 0.5,
            new_reference_s: 20.0,
            reference_filter_s: 30.0,
            known_dip_rad: None,
        }
    }

    #[test]
    fn lowpass_gain_matches_exp() {
        for x in [1e-6f64, 1e-4, 0.005, 0.0199, 0.02, 0.3, 3.0] {
            let exact = 1.0 - (-x).exp();
            let g = lowpass_gain(x, 1.0);
            assert!((g - exact).abs() <= 1e-8 * exact, "x = {x}: {g} vs {exact}");
        }
    }

    #[test]
    fn magnet_stops_heading_and_a_steady_new_field_is_adopted() {
        let s = settings();
        let mut d = MagDetector::new();
        let dip = 68f64.to_radians();
        let dt = 0.01;
        let mut used = false;
        for _ in 0..100 {
            used = d.update(&s, dt, 48.0, dip, 0.0);
        }
        assert!(
            used,
            "undisturbed field must be used after min_undisturbed_s"
        );
        // A magnet: the norm doubles.
        assert!(!d.update(&s, dt, 96.0, dip, 0.0));
        // It stays; after new_reference_s it is the new normal.
        let mut adopted_after = None;
        for i in 0..3000 {
            if d.update(&s, dt, 96.0, dip, 0.0) {
                adopted_after = Some(i as f64 * dt);
                break;
            }
        }
        let t = adopted_after.expect("steady field must be adopted");
        assert!((20.0..21.0).contains(&t), "adopted after {t} s");
        assert!((d.reference().unwrap().0 - 96.0).abs() < 1.0);
    }

    #[test]
    fn known_dip_is_the_reference_unless_the_field_contradicts_it() {
        let known = -34.6f64.to_radians();
        let s = MagDetectorSettings {
            known_dip_rad: Some(known),
            ..settings()
        };
        let dt = 0.02;
        // Aligned 18° off under vibration, tilt still uncertain (10°): the model is the
        // reference, so the true dip is accepted once the tilt has converged.
        let mut d = MagDetector::new();
        d.update(&s, dt, 23.4, -16.3f64.to_radians(), 10f64.to_radians());
        assert_eq!(d.reference().unwrap().1, known);
        let mut used = false;
        for _ in 0..100 {
            used = d.update(&s, dt, 23.4, -34.0f64.to_radians(), 0.01);
        }
        assert!(used, "the model's dip must be accepted");
        assert_eq!(d.reference().unwrap().1, known, "the model's dip stays");
        // Without the model the first, wrong dip would be the reference and reject it.
        let mut d = MagDetector::new();
        d.update(
            &settings(),
            dt,
            23.4,
            -16.3f64.to_radians(),
            10f64.to_radians(),
        );
        assert!(!d.update(&settings(), dt, 23.4, -34.0f64.to_radians(), 0.01));
        // A field 100° from the model (another site): learnt from the measurement.
        let mut d = MagDetector::new();
        d.update(&s, dt, 47.0, 65f64.to_radians(), 10f64.to_radians());
        assert_eq!(d.reference().unwrap().1, 65f64.to_radians());
    }

    #[test]
    fn varying_disturbance_is_never_adopted() {
        let s = settings();
        let mut d = MagDetector::new();
        let dt = 0.01;
        d.update(&s, dt, 48.0, 1.2, 0.0);
        for i in 0..10_000 {
            // The field of a magnet attached to a rotating IMU: its norm swings.
            let norm = 70.0 + 25.0 * (i as f64 * 0.01).sin();
            assert!(!d.update(&s, dt, norm, 0.3, 0.0));
        }
    }

    #[test]
    fn rest_needs_min_time_and_a_tap_breaks_it() {
        let mut r = RestDetector::new();
        let g = Vector3::new(0.0, 0.0, -9.81);
        let w = Vector3::new(0.001, 0.0, 0.0);
        let dt = 0.01;
        let args = (0.5, 2f64.to_radians(), 0.5, 1.5);
        let mut rest_at = None;
        for i in 0..300 {
            if r.update(dt, &w, &g, args.0, args.1, args.2, args.3) {
                rest_at = Some(i);
                break;
            }
        }
        let i = rest_at.expect("rest");
        assert!((148..=151).contains(&i), "rest after {i} samples");
        let tap = g + Vector3::new(3.0, 0.0, 0.0);
        assert!(!r.update(dt, &w, &tap, args.0, args.1, args.2, args.3));
        assert!(!r.update(dt, &w, &g, args.0, args.1, args.2, args.3));
    }
}
