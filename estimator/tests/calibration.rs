//! The pre-flight accelerometer calibration (`estimator::calibration`): exact recovery on
//! noise-free data, what it achieves on the thesis's quantised ADXL345, typed errors on bad
//! input, and its effect on the simulated flights.

use estimator::calibration::{
    self, AccelCalibration, CalibrationError, CalibrationProcedure, CalibrationResidual, FitModel,
    FitOptions, LevelReference, RejectReason, StaticLimits,
};
use estimator::filters::{self, FilterSettings};
use estimator::flights::{self, AccelCalibrationMode, EvalOptions, Flight, FlightOptions};
use estimator::math::{Euler, GRAVITY_M_S2};
use estimator::sensors::SensorProfile;
use nalgebra::{Matrix3, Rotation3, Vector3};

const MG: f64 = 1e-3 * GRAVITY_M_S2;

/// The specific force at rest in attitude `(roll, pitch)`, degrees.
fn at_rest(roll_deg: f64, pitch_deg: f64) -> Vector3<f64> {
    Euler::from_degrees(roll_deg, pitch_deg, 0.0)
        .to_dcm()
        .transpose()
        * Vector3::new(0.0, 0.0, -GRAVITY_M_S2)
}

/// Noise-free poses of a sensor `raw = a f + b`, 60 identical samples each.
fn exact_poses(
    a: &Matrix3<f64>,
    b: &Vector3<f64>,
    poses_deg: &[[f64; 2]],
) -> Vec<Vec<Vector3<f64>>> {
    poses_deg
        .iter()
        .map(|[r, p]| vec![a * at_rest(*r, *p) + b; 60])
        .collect()
}

fn refs(poses: &[Vec<Vector3<f64>>]) -> Vec<&[Vector3<f64>]> {
    poses.iter().map(Vec::as_slice).collect()
}

/// A symmetric scale / cross-axis matrix and a bias of the size of the thesis's (Table 4.4,
/// printed S_a) but different numbers.
fn known_sensor() -> (Matrix3<f64>, Vector3<f64>) {
    let s = Matrix3::new(1.03, 0.012, -0.008, 0.012, 0.97, 0.015, -0.008, 0.015, 1.01);
    let b = Vector3::new(-35.0, 22.0, 18.0) * MG;
    (s, b)
}

fn default_poses() -> Vec<[f64; 2]> {
    CalibrationProcedure::default().poses_deg
}

#[test]
fn exact_data_recover_offset_and_symmetric_matrix() {
    let (s, b) = known_sensor();
    let poses = exact_poses(&s, &b, &default_poses());
    let fit = calibration::fit_ellipsoid(&refs(&poses), &FitOptions::default()).unwrap();
    let c = fit.calibration;
    assert!(
        (c.offset() - b).amax() < 1e-9,
        "offset {:?} vs {b:?}",
        c.offset()
    );
    let inv = s.try_inverse().unwrap();
    assert!(
        (c.matrix3() - inv).amax() < 1e-9,
        "{} vs {inv}",
        c.matrix3()
    );
    assert!(fit.residual_max_m_s2 < 1e-9);
    assert!(fit.rejected.is_empty() && fit.used.len() == 12);
    assert!(fit.condition < 10.0, "well-spread poses: {}", fit.condition);
    // Every static reading is then gravity exactly, in every orientation (not only those
    // fitted).
    for (r, p) in [(10.0, 20.0), (-70.0, 5.0), (130.0, -40.0)] {
        let f = at_rest(r, p);
        assert!((c.apply(&(s * f + b)) - f).norm() < 1e-8);
    }
}

#[test]
fn level_trim_removes_an_axis_rotation_but_not_its_yaw() {
    // A sensor mounted 1.5° rolled and 1° pitched (and 2° yawed) in the airframe, plus scale
    // and bias: the norms see none of the rotation, the level trim sees its roll and pitch.
    let (s, b) = known_sensor();
    let mount =
        Rotation3::from_euler_angles(1.5f64.to_radians(), 1f64.to_radians(), 2f64.to_radians());
    let a = s * mount.matrix();
    let poses = exact_poses(&a, &b, &default_poses());
    let level = vec![a * at_rest(0.0, 0.0) + b; 200];
    let report = calibration::calibrate(
        &refs(&poses),
        &level,
        LevelReference::default(),
        &FitOptions::default(),
    )
    .unwrap();
    let c = report.calibration;
    let f = at_rest(0.0, 0.0);
    assert!(
        (c.apply(&(a * f + b)) - f).norm() < 1e-9,
        "level reads gravity exactly"
    );
    // What remains is a rotation about the vertical only: M·A is orthogonal and keeps z.
    let ma = c.matrix3() * a;
    assert!((ma.transpose() * ma - Matrix3::identity()).amax() < 1e-9);
    assert!((ma * Vector3::z() - Vector3::z()).norm() < 1e-9);
    let yaw = ma[(1, 0)].atan2(ma[(0, 0)]).to_degrees();
    assert!(yaw.abs() > 1.0 && yaw.abs() < 3.0, "yaw left alone: {yaw}");
    // The trim removed about the mounting's roll and pitch (the fitted symmetric matrix
    // absorbs a little of the rotation, so not exactly). Sensor axes turned +1.5° about x see
    // gravity turned by +1.5°, which reads as the body rolled by −1.5°.
    assert!(
        (report.trim.roll_rad.to_degrees() + 1.5).abs() < 0.3,
        "{:?}",
        report.trim
    );
    assert!(
        (report.trim.pitch_rad.to_degrees() + 1.0).abs() < 0.3,
        "{:?}",
        report.trim
    );
    // A known reference attitude (an aircraft on its wheels, 3° nose up) is trimmed to.
    let wheels = LevelReference {
        roll_rad: 0.0,
        pitch_rad: 3f64.to_radians(),
    };
    let level = vec![a * at_rest(0.0, 3.0) + b; 200];
    let report =
        calibration::calibrate(&refs(&poses), &level, wheels, &FitOptions::default()).unwrap();
    let f = at_rest(0.0, 3.0);
    assert!((report.calibration.apply(&(a * f + b)) - f).norm() < 1e-9);
}

#[test]
fn the_diagonal_model_needs_only_the_six_faces() {
    let diag = Matrix3::from_diagonal(&Vector3::new(0.98, 1.02, 1.01));
    let b = Vector3::new(0.2, -0.1, 0.3);
    let faces = &default_poses()[..6];
    let poses = exact_poses(&diag, &b, faces);
    let options = FitOptions {
        model: FitModel::Diagonal,
        ..FitOptions::default()
    };
    let fit = calibration::fit_ellipsoid(&refs(&poses), &options).unwrap();
    assert!((fit.calibration.offset() - b).amax() < 1e-9);
    assert!((fit.calibration.matrix3() - diag.try_inverse().unwrap()).amax() < 1e-9);
    // The symmetric model cannot be fitted from six poses.
    let err = calibration::fit_ellipsoid(&refs(&poses), &FitOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            CalibrationError::TooFewOrientations {
                usable: 6,
                required: 9,
                rejected: 0
            }
        ),
        "{err}"
    );
}

#[test]
fn simulated_procedure_on_the_thesis_accelerometer() {
    // The thesis's ADXL345: bias (−28.95, −20.10, 13.69) mg, printed S_a (1–2 % scale, 1 %
    // cross-axis), 0.1° misalignment, 0.5 mg noise under a 3.9 mg quantum, and a coloured
    // bias of 0.5 mg (300 s) that the calibration sees one realisation of.
    let profile = SensorProfile::thesis();
    let q_mg = profile.accel.adc.unwrap().lsb / MG;
    let mut worst_bias_mg: f64 = 0.0;
    let mut worst_tilt_deg: f64 = 0.0;
    for seed in 1..=10 {
        let c = calibration::simulate_procedure(&profile, seed, &CalibrationProcedure::default())
            .unwrap();
        let fit = &c.report.fit;
        assert_eq!(fit.used.len(), 12, "every still pose is accepted");
        assert!(fit.rejected.is_empty());
        // The residual of a static pose is of the order of the quantum's undithered rounding
        // (a mean of readings that toggle between at most two codes), not of the bias.
        assert!(
            fit.residual_rms_m_s2 / MG < q_mg / 2.0,
            "seed {seed}: {} mg",
            fit.residual_rms_m_s2 / MG
        );
        let r = &c.residual;
        for (i, b) in r.bias_mg.iter().enumerate() {
            worst_bias_mg = worst_bias_mg.max(b.abs());
            // What can remain per axis: the coloured bias at calibration time (σ 0.5 mg, so
            // 4σ = 2 mg) plus the quantiser's mean error, at most q/π·exp(−2π²σ²/q²) ≈ 0.9 mg
            // with σ = 0.5 mg noise. The uncalibrated bias is 14–29 mg.
            assert!(b.abs() < 3.0, "seed {seed} axis {i}: {b} mg");
        }
        // Scale / cross-axis: 2 % uncalibrated; what remains is the fit's noise and the
        // unobservable 0.1° rotation about the vertical (0.17 %).
        assert!(
            r.matrix_error_pct < 0.5,
            "seed {seed}: {}",
            r.matrix_error_pct
        );
        assert!(c.uncalibrated.matrix_error_pct > 1.9);
        worst_tilt_deg = worst_tilt_deg.max(r.level_tilt_deg);
        // 3 mg of horizontal error is 0.18° of tilt; the raw sensor reads 2.87° at rest.
        assert!(r.level_tilt_deg < 0.2, "seed {seed}: {}", r.level_tilt_deg);
        assert!(c.uncalibrated.level_tilt_deg > 2.5);
        // The result is a valid, storable calibration.
        let text = c.calibration().to_toml_string();
        assert_eq!(
            AccelCalibration::from_toml_str(&text, "sim").unwrap(),
            c.calibration()
        );
    }
    // The residual is not zero either: the quantisation is barely dithered.
    assert!(worst_bias_mg > 0.1 && worst_tilt_deg > 0.01);
}

#[test]
fn perfect_sensor_is_left_almost_alone() {
    // An ideal analogue accelerometer: the calibration is the identity to numerical precision.
    let profile = SensorProfile::ideal();
    let c = calibration::simulate_procedure(&profile, 3, &CalibrationProcedure::default()).unwrap();
    let cal = c.calibration();
    assert!(cal.offset().amax() < 1e-9);
    assert!((cal.matrix3() - Matrix3::identity()).amax() < 1e-9);
    assert!(c.residual.level_tilt_deg < 1e-6);
}

#[test]
fn moving_poses_are_rejected_and_too_few_remain() {
    let (s, b) = known_sensor();
    let mut poses = exact_poses(&s, &b, &default_poses());
    // Pose 2: rotated slowly (10°/s about x) while "held"; pose 5: a hand's tremor, ±0.15 m/s².
    poses[2] = (0..200)
        .map(|k| s * at_rest(90.0 + 10.0 * f64::from(k) * 0.02, 0.0) + b)
        .collect();
    for (k, v) in poses[5].iter_mut().enumerate() {
        v.x += if k % 2 == 0 { 0.15 } else { -0.15 };
    }
    poses[7].truncate(10);
    let fit = calibration::fit_ellipsoid(&refs(&poses), &FitOptions::default()).unwrap();
    assert_eq!(fit.used, vec![0, 1, 3, 4, 6, 8, 9, 10, 11]);
    let reasons: Vec<_> = fit.rejected.iter().map(|r| (r.pose, r.reason)).collect();
    assert!(
        matches!(
            reasons[0],
            (
                2,
                RejectReason::Moving { .. } | RejectReason::Drifting { .. }
            )
        ),
        "{reasons:?}"
    );
    assert!(
        matches!(reasons[1], (5, RejectReason::Moving { .. })),
        "{reasons:?}"
    );
    assert!(
        matches!(reasons[2], (7, RejectReason::TooShort { samples: 10 })),
        "{reasons:?}"
    );
    // The nine left still determine everything.
    assert!((fit.calibration.offset() - b).amax() < 1e-9);
    // One more moving pose and nine are no longer there.
    poses[0] = poses[5].clone();
    let err = calibration::fit_ellipsoid(&refs(&poses), &FitOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            CalibrationError::TooFewOrientations {
                usable: 8,
                required: 9,
                rejected: 4
            }
        ),
        "{err}"
    );
    // A slow drift that keeps each sample's spread small is caught by the halves' means.
    let drift: Vec<Vector3<f64>> = (0..200)
        .map(|k| s * at_rest(0.5 * f64::from(k) * 0.02, 0.0) + b)
        .collect();
    let limits = StaticLimits::default();
    let level = calibration::level_trim(
        &AccelCalibration::IDENTITY,
        &drift,
        LevelReference::default(),
        &limits,
    );
    assert!(
        matches!(level, Err(CalibrationError::LevelNotStatic(_))),
        "{level:?}"
    );
}

#[test]
fn bad_input_gives_typed_errors() {
    let (s, b) = known_sensor();
    let poses = exact_poses(&s, &b, &default_poses());
    // Too few orientations.
    let five = exact_poses(&s, &b, &default_poses()[..5]);
    let err = calibration::fit_ellipsoid(
        &refs(&five),
        &FitOptions {
            model: FitModel::Diagonal,
            ..FitOptions::default()
        },
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            CalibrationError::TooFewOrientations {
                usable: 5,
                required: 6,
                ..
            }
        ),
        "{err}"
    );
    // NaN and infinity name the pose and the sample.
    let mut bad = poses.clone();
    bad[4][17].y = f64::NAN;
    let err = calibration::fit_ellipsoid(&refs(&bad), &FitOptions::default()).unwrap_err();
    match &err {
        CalibrationError::NonFinite { what, sample } => {
            assert_eq!((what.as_str(), *sample), ("pose 4", 17));
        }
        e => panic!("{e}"),
    }
    assert!(err.to_string().contains("pose 4 sample 17"));
    let mut level = vec![s * at_rest(0.0, 0.0) + b; 100];
    level[3].z = f64::INFINITY;
    let err = calibration::level_trim(
        &AccelCalibration::IDENTITY,
        &level,
        LevelReference::default(),
        &StaticLimits::default(),
    )
    .unwrap_err();
    assert!(
        matches!(err, CalibrationError::NonFinite { sample: 3, .. }),
        "{err}"
    );
    // Twelve poses, all within 40° of level: offset and scale along z are not separable.
    let cone: Vec<[f64; 2]> = vec![
        [0.0, 0.0],
        [30.0, 0.0],
        [-30.0, 0.0],
        [0.0, 30.0],
        [0.0, -30.0],
        [20.0, 20.0],
        [-20.0, 20.0],
        [20.0, -20.0],
        [-20.0, -20.0],
        [40.0, 0.0],
        [0.0, 40.0],
        [-40.0, 0.0],
    ];
    let err =
        calibration::fit_ellipsoid(&refs(&exact_poses(&s, &b, &cone)), &FitOptions::default())
            .unwrap_err();
    assert!(
        matches!(err, CalibrationError::InsufficientSpan { .. }),
        "{err}"
    );
    // The same pose twelve times.
    let same = exact_poses(&s, &b, &[[10.0, 10.0]; 12]);
    let err = calibration::fit_ellipsoid(&refs(&same), &FitOptions::default()).unwrap_err();
    assert!(
        matches!(err, CalibrationError::InsufficientSpan { .. }),
        "{err}"
    );
    // Bad options.
    let err = calibration::fit_ellipsoid(
        &refs(&poses),
        &FitOptions {
            gravity_m_s2: f64::NAN,
            ..FitOptions::default()
        },
    )
    .unwrap_err();
    assert!(matches!(err, CalibrationError::Options(_)), "{err}");
    let err = calibration::simulate_procedure(
        &SensorProfile::thesis(),
        1,
        &CalibrationProcedure {
            pose_s: 0.0,
            ..CalibrationProcedure::default()
        },
    )
    .unwrap_err();
    assert!(matches!(err, CalibrationError::Options(_)), "{err}");
    // Stored calibrations: unknown key, singular or mirrored matrix, NaN.
    let err = AccelCalibration::from_toml_str(
        "offset_m_s2 = [0.0, 0.0, 0.0]\nmatrix = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\nscale = 2\n",
        "cal.toml",
    )
    .unwrap_err();
    assert!(matches!(err, CalibrationError::Toml { .. }) && err.to_string().contains("cal.toml"));
    for matrix in [
        "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]",
        "[[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
        "[[nan, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
    ] {
        let text = format!("offset_m_s2 = [0.0, 0.0, 0.0]\nmatrix = {matrix}\n");
        let err = AccelCalibration::from_toml_str(&text, "cal.toml").unwrap_err();
        assert!(
            matches!(err, CalibrationError::Invalid { .. }),
            "{matrix}: {err}"
        );
    }
}

#[test]
fn simulated_calibration_is_applied_to_every_filters_samples_only() {
    let profile = SensorProfile::thesis();
    let raw = flights::generate(Flight::Three, 4, &profile).unwrap();
    let options = FlightOptions {
        accel_calibration: AccelCalibrationMode::simulated(),
        ..FlightOptions::default()
    };
    let cal = flights::generate_with(Flight::Three, 4, &profile, &options).unwrap();
    let c = cal.accel_calibration.expect("calibration recorded");
    assert!(raw.accel_calibration.is_none());
    // The procedure has its own noise stream: the flight's every other stream is untouched.
    assert_eq!(raw.raw, cal.raw, "raw counts stay raw");
    assert_eq!(raw.truth, cal.truth);
    for (r, k) in raw.imu.iter().zip(&cal.imu) {
        assert_eq!(
            (r.t_us, r.gyro_rad_s, r.mag_ut),
            (k.t_us, k.gyro_rad_s, k.mag_ut)
        );
        assert_eq!(k.accel_m_s2, c.apply(&r.accel_m_s2));
    }
    // The same seed gives the same calibration on every flight (one head, calibrated once).
    let c1 = flights::generate_with(
        Flight::One,
        4,
        &profile,
        &FlightOptions {
            duration_s: Some(1.0),
            ..options.clone()
        },
    )
    .unwrap()
    .accel_calibration;
    assert_eq!(c1, Some(c));
    // And it is the procedure's, not the simulator's true bias.
    assert_ne!(c.offset_m_s2, profile.accel.bias);
    let fixed = AccelCalibrationMode::Fixed(c);
    assert_eq!(fixed.calibration_for(&profile, 99).unwrap(), Some(c));
}

/// Total tilt RMS `√(φ² + θ²)` of `filter` on `flight`, mean over seeds 1..=3, after 10 s.
fn tilt_rms_deg(name: &str, flight: Flight, mode: &AccelCalibrationMode) -> f64 {
    let profile = SensorProfile::thesis();
    let mut settings = FilterSettings::thesis();
    let field = FlightOptions::default().sim.site.mag_ned_ut;
    settings.set_declination(field.y.atan2(field.x));
    let options = FlightOptions {
        accel_calibration: mode.clone(),
        ..FlightOptions::default()
    };
    let mut total = 0.0;
    for seed in 1..=3 {
        let data = flights::generate_with(flight, seed, &profile, &options).unwrap();
        let mut f = filters::by_name(name, &settings).unwrap();
        let (stats, _) = flights::evaluate_with(&data, f.as_mut(), &EvalOptions { settle_s: 10.0 });
        total += stats.rms_deg[0].hypot(stats.rms_deg[1]);
    }
    total / 3.0
}

#[test]
fn calibrated_flights_have_less_tilt_error() {
    // Flight 1 is straight and level: the specific force keeps one direction in the body, so
    // an accelerometer error reads as a tilt that GPS and airspeed cannot reveal, and a filter
    // without another tilt reference carries it in full. The calibration shrinks that
    // apparent tilt at rest from `raw` to `cal` (CalibrationResidual, mean over the seeds);
    // of that reduction at least half must show in the filters that have no other tilt
    // reference.
    let profile = SensorProfile::thesis();
    let raw = CalibrationResidual::of_profile(&AccelCalibration::IDENTITY, &profile).level_tilt_deg;
    let cal = (1..=3)
        .map(|seed| {
            calibration::simulate_procedure(&profile, seed, &CalibrationProcedure::default())
                .unwrap()
                .residual
                .level_tilt_deg
        })
        .sum::<f64>()
        / 3.0;
    let removed = raw - cal;
    assert!(removed > 2.0, "raw {raw}, calibrated {cal}");
    let simulated = AccelCalibrationMode::simulated();
    for name in ["mekf7s", "ekf7s", "nlcf"] {
        let none = tilt_rms_deg(name, Flight::One, &AccelCalibrationMode::None);
        let with = tilt_rms_deg(name, Flight::One, &simulated);
        assert!(
            none - with > 0.5 * removed,
            "{name} flight 1: tilt {none:.2}° raw, {with:.2}° calibrated, apparent tilt removed {removed:.2}°"
        );
    }
    // The robust filter has tilt references of its own besides the accelerometer (the
    // coordinated-flight bank and the known field's dip) and estimates the accelerometer
    // bias with them, so it gains little from the calibration; it must not lose more than
    // the calibration's own residual tilt on any flight, straight (1) or manoeuvring (3).
    for flight in [Flight::One, Flight::Three] {
        let none = tilt_rms_deg("robust", flight, &AccelCalibrationMode::None);
        let with = tilt_rms_deg("robust", flight, &simulated);
        assert!(
            with <= none + cal,
            "robust {flight:?}: {none:.2}° raw, {with:.2}° calibrated, residual {cal:.2}°"
        );
    }
}

#[test]
fn a_sensor_far_from_nominal_still_converges() {
    // 0.3 g of offset, ±20 % scale, 5 % cross-axis: well outside a datasheet's tolerances,
    // still inside the fit's basin from the nominal sensor.
    let s = Matrix3::new(1.2, 0.05, -0.04, 0.05, 0.8, 0.03, -0.04, 0.03, 1.1);
    let b = Vector3::new(0.3, -0.25, 0.2) * GRAVITY_M_S2;
    let poses = exact_poses(&s, &b, &default_poses());
    let options = FitOptions {
        limits: StaticLimits {
            max_norm_error_m_s2: 0.5 * GRAVITY_M_S2,
            ..StaticLimits::default()
        },
        ..FitOptions::default()
    };
    let fit = calibration::fit_ellipsoid(&refs(&poses), &options).unwrap();
    assert!((fit.calibration.offset() - b).amax() < 1e-9, "{fit:?}");
    assert!((fit.calibration.matrix3() - s.try_inverse().unwrap()).amax() < 1e-9);
    // With the default gross check, poses whose norm is 0.2 g off are not taken as gravity.
    let err = calibration::fit_ellipsoid(&refs(&poses), &FitOptions::default()).unwrap_err();
    assert!(
        matches!(err, CalibrationError::TooFewOrientations { .. }),
        "{err}"
    );
}

/// A recording in the format of `parse_pose_csv`, with an extra column and poses interleaved.
fn recording_csv(s: &Matrix3<f64>, b: &Vector3<f64>) -> String {
    let mut text = String::from("t_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,pose\n");
    let mut t = 0.0;
    for round in 0..2 {
        for (k, [r, p]) in default_poses().iter().enumerate() {
            for _ in 0..40 {
                let v = s * at_rest(*r, *p) + b;
                text.push_str(&format!("{t},{},{},{},face{k}\n", v.x, v.y, v.z));
                t += 0.02;
            }
        }
        if round == 0 {
            text.push('\n');
        }
    }
    for _ in 0..100 {
        let v = s * at_rest(0.0, 0.0) + b;
        text.push_str(&format!("{t},{},{},{},level\n", v.x, v.y, v.z));
        t += 0.02;
    }
    text
}

#[test]
fn recorded_poses_parse_and_calibrate() {
    let (s, b) = known_sensor();
    let rec = calibration::parse_pose_csv(&recording_csv(&s, &b)).unwrap();
    assert_eq!(rec.labels.len(), 12);
    assert_eq!(rec.labels[3], "face3");
    assert!(
        rec.poses.iter().all(|p| p.len() == 80),
        "both rounds joined"
    );
    assert_eq!(rec.level.len(), 100);
    let report = calibration::calibrate(
        &rec.pose_slices(),
        &rec.level,
        LevelReference::default(),
        &FitOptions::default(),
    )
    .unwrap();
    assert!((report.calibration.offset() - b).amax() < 1e-9);
    let f = at_rest(0.0, 0.0);
    assert!((report.calibration.apply(&(s * f + b)) - f).norm() < 1e-9);
    // Malformed files name the line.
    for (text, line, want) in [
        ("", 1, "no header"),
        ("pose,acc_x_m_s2,acc_y_m_s2\nlevel,0,0\n", 1, "acc_z_m_s2"),
        (
            "pose,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2\nlevel,0,0,-9.8\nlevel,0,x,-9.8\n",
            3,
            "not a number",
        ),
        (
            "pose,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2\n\nlevel,0,0\n",
            3,
            "3 cells",
        ),
        (
            "pose,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2\n,0,0,-9.8\n",
            2,
            "empty pose label",
        ),
    ] {
        match calibration::parse_pose_csv(text) {
            Err(CalibrationError::Csv { line: l, reason }) => {
                assert_eq!(l, line, "{text:?}: {reason}");
                assert!(reason.contains(want), "{text:?}: {reason}");
            }
            other => panic!("{text:?}: {other:?}"),
        }
    }
    // NaN parses as a number and is caught by the fit, naming pose and sample.
    let text = "pose,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2\na,NaN,0,-9.8\n";
    let rec = calibration::parse_pose_csv(text).unwrap();
    let err = calibration::fit_ellipsoid(&rec.pose_slices(), &FitOptions::default()).unwrap_err();
    assert!(
        matches!(err, CalibrationError::NonFinite { sample: 0, .. }),
        "{err}"
    );
}

#[test]
fn a_level_pose_that_is_not_level_is_a_tilt_error_no_fit_can_see() {
    let profile = SensorProfile::thesis();
    let exact =
        calibration::simulate_procedure(&profile, 5, &CalibrationProcedure::default()).unwrap();
    let off = calibration::simulate_procedure(
        &profile,
        5,
        &CalibrationProcedure {
            level_sigma_deg: 1.0,
            ..CalibrationProcedure::default()
        },
    )
    .unwrap();
    // The poses, and so the fit, are the same; only the trim moved, by the table's error.
    assert_eq!(exact.report.fit, off.report.fit);
    let moved = (off.report.trim.roll_rad - exact.report.trim.roll_rad)
        .hypot(off.report.trim.pitch_rad - exact.report.trim.pitch_rad)
        .to_degrees();
    assert!(moved > 0.05, "{moved}");
    assert!(
        (off.residual.level_tilt_deg - moved).abs() < exact.residual.level_tilt_deg + 0.01,
        "residual {} vs table error {moved}",
        off.residual.level_tilt_deg
    );
}
