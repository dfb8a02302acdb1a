//! Every filter converges from a 30° initial error on static data, at the thesis's 50 Hz and at
//! BROAD's 285.7 Hz, with and without a magnetometer; the bias-estimating filters find a
//! constant gyro bias on static data.

mod common;

use common::{Noise, SensorNoise, static_sample, tilt_error_rad};
use estimator::filters::{FilterSettings, NAMES, by_name};
use estimator::math::Euler;
use nalgebra::{UnitQuaternion, Vector3};

/// Feeds a first sample from an attitude 30° away from the truth (so the filter initialises
/// wrongly), then `duration_s` of static data at the truth. Returns (total error, tilt error) in
/// degrees at the end.
fn run_static(
    name: &str,
    settings: &FilterSettings,
    rate_hz: f64,
    duration_s: f64,
    with_mag: bool,
    bias: Vector3<f64>,
) -> (f64, f64, Vector3<f64>) {
    let truth = Euler::from_degrees(20.0, -10.0, 60.0).to_quaternion();
    let axis = nalgebra::Unit::new_normalize(Vector3::new(1.0, -2.0, 0.5));
    let wrong = truth * UnitQuaternion::from_axis_angle(&axis, 30f64.to_radians());
    let mut f = by_name(name, settings).unwrap();
    let mut rng = Noise::new(7);
    let noise = SensorNoise::SMALL;
    f.update_imu(&static_sample(
        0,
        &wrong,
        &bias,
        with_mag,
        &SensorNoise {
            gyro_rad_s: 0.0,
            accel_m_s2: 0.0,
            mag_ut: 0.0,
        },
        &mut rng,
    ));
    assert!(f.status().initialised, "{name} did not initialise");
    if with_mag {
        let start_err = f.attitude().angle_to(&truth).to_degrees();
        assert!(
            (start_err - 30.0).abs() < 1e-6,
            "{name} started {start_err}° off"
        );
    }
    let n = (duration_s * rate_hz) as u64;
    for i in 1..=n {
        let t_us = (i as f64 * 1e6 / rate_hz).round() as u64;
        f.update_imu(&static_sample(
            t_us, &truth, &bias, with_mag, &noise, &mut rng,
        ));
    }
    let st = f.status();
    assert!(st.healthy, "{name} unhealthy");
    assert_eq!(st.mag_used, with_mag, "{name} mag_used");
    (
        f.attitude().angle_to(&truth).to_degrees(),
        tilt_error_rad(&f.attitude(), &truth).to_degrees(),
        f.gyro_bias_rad_s(),
    )
}

#[test]
fn every_filter_converges_from_30_degrees_9d() {
    for preset in FilterSettings::PRESETS {
        let settings = FilterSettings::preset(preset).unwrap();
        for rate in [50.0, 285.714] {
            for name in NAMES {
                let (err, tilt, _) =
                    run_static(name, &settings, rate, 60.0, true, Vector3::zeros());
                assert!(
                    err < 1.0,
                    "{name} ({preset}) at {rate} Hz: {err:.3}° after 60 s"
                );
                assert!(
                    tilt < 0.5,
                    "{name} ({preset}) at {rate} Hz: tilt {tilt:.3}°"
                );
            }
        }
    }
}

#[test]
fn every_filter_levels_from_30_degrees_6d() {
    for name in NAMES {
        let (_, tilt, _) = run_static(
            name,
            &FilterSettings::thesis(),
            100.0,
            60.0,
            false,
            Vector3::zeros(),
        );
        assert!(tilt < 0.5, "{name} 6-D: tilt {tilt:.3}° after 60 s");
    }
}

#[test]
fn bias_estimating_filters_find_a_static_gyro_bias() {
    let bias = Vector3::new(0.8, -0.5, 0.3).map(f64::to_radians);
    // Not `mekf7s-tuned`: Fig. 5.14's bias noise (0.02–0.06 (°/s)² per 50 Hz step) makes its
    // bias estimate a fast random walk by design.
    for name in ["nlcf", "ekf7s", "mekf7s"] {
        let (err, _, b) = run_static(name, &FilterSettings::thesis(), 50.0, 300.0, true, bias);
        let berr = (b - bias).abs().max().to_degrees();
        assert!(berr < 0.05, "{name}: bias error {berr:.4} °/s ({b:?})");
        assert!(err < 1.0, "{name}: {err:.3}° with bias");
    }
    // mEKF-4s has no bias state and reports none.
    let (_, _, b) = run_static("mekf4s", &FilterSettings::thesis(), 50.0, 10.0, true, bias);
    assert_eq!(b, Vector3::zeros());
}
