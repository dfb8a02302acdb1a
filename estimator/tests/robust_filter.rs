//! Behaviour of the robust filter on synthetic data: convergence, bias recovery, magnetic
//! disturbance rejection and covariance consistency (normalised innovations).

use estimator::filter::{AttitudeFilter, ImuSample};
use estimator::math::{Euler, GRAVITY_M_S2};
use estimator::robust::{RobustConfig, RobustFilter};
use nalgebra::{UnitQuaternion, Vector3};

/// Deterministic Gaussian noise (SplitMix64 + Box–Muller), so the tests are reproducible
/// without a random-number crate.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    fn vec3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(self.gauss(), self.gauss(), self.gauss()) * sigma
    }
}

const DT_S: f64 = 0.0035;
const DT_US: u64 = 3500;

/// Earth field in NED, µT (north and down, dip ≈ 68°).
fn field_ned() -> Vector3<f64> {
    Vector3::new(18.0, 0.0, 45.0)
}

struct Truth {
    q: UnitQuaternion<f64>,
}

/// A body that rotates about its own origin (no translation), sampled like BROAD's IMU.
struct Sim {
    truth: Truth,
    noise: Noise,
    bias_rad_s: Vector3<f64>,
    gyro_sigma_rad_s: f64,
    accel_sigma_m_s2: f64,
    mag_sigma_ut: f64,
    heading_noise_rad: f64,
    t_us: u64,
}

impl Sim {
    fn new(q0: UnitQuaternion<f64>, seed: u64) -> Self {
        Self {
            truth: Truth { q: q0 },
            noise: Noise(seed),
            bias_rad_s: Vector3::zeros(),
            gyro_sigma_rad_s: 1.0e-4 / DT_S.sqrt(),
            accel_sigma_m_s2: 3.0e-3 / DT_S.sqrt(),
            mag_sigma_ut: 0.2,
            heading_noise_rad: 0.0,
            t_us: 0,
        }
    }

    /// Advances by one sample with body rate `w_rad_s` and returns the measurement.
    fn step(&mut self, w_rad_s: Vector3<f64>, mag_extra_ut: Vector3<f64>) -> ImuSample {
        self.truth.q *= UnitQuaternion::from_scaled_axis(w_rad_s * DT_S);
        self.t_us += DT_US;
        let q = self.truth.q;
        let f_ned = Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
        let head = UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            self.heading_noise_rad * self.noise.gauss(),
        );
        let m_ned = head * field_ned();
        ImuSample {
            t_us: self.t_us,
            gyro_rad_s: w_rad_s + self.bias_rad_s + self.noise.vec3(self.gyro_sigma_rad_s),
            accel_m_s2: q.inverse() * f_ned + self.noise.vec3(self.accel_sigma_m_s2),
            mag_ut: Some(q.inverse() * m_ned + mag_extra_ut + self.noise.vec3(self.mag_sigma_ut)),
        }
    }
}

fn tilt_and_heading_error_deg(
    est: &UnitQuaternion<f64>,
    truth: &UnitQuaternion<f64>,
) -> (f64, f64) {
    // Error in the earth frame, split into heading (about vertical) and the rest.
    let e = est * truth.inverse();
    let (w, z) = (e.w.abs(), if e.w < 0.0 { -e.k } else { e.k });
    let heading = 2.0 * (z / w).atan();
    let incl = 2.0 * (w * w + z * z).sqrt().clamp(0.0, 1.0).acos();
    (incl.to_degrees(), heading.to_degrees().abs())
}

fn wobble(t_s: f64) -> Vector3<f64> {
    Vector3::new(
        0.8 * (0.9 * t_s).sin(),
        0.6 * (0.7 * t_s + 1.0).sin(),
        0.5 * (0.45 * t_s + 2.0).sin(),
    )
}

#[test]
fn converges_from_30_degrees_on_static_data() {
    let q_true = Euler::from_degrees(5.0, -3.0, 40.0).to_quaternion();
    let mut sim = Sim::new(q_true, 1);
    let mut f = RobustFilter::with_defaults();
    // 30° off in total: 20° roll, −15° pitch, 15° heading.
    let q_wrong = q_true * Euler::from_degrees(20.0, -15.0, 15.0).to_quaternion();
    let (i0, h0) = tilt_and_heading_error_deg(&q_wrong, &q_true);
    assert!(q_wrong.angle_to(&q_true).to_degrees() > 29.0, "{i0} {h0}");
    f.set_attitude(0, q_wrong, 30f64.to_radians(), 30f64.to_radians());
    let mut tilt_at_5s = f64::NAN;
    for k in 0..(60.0 / DT_S) as usize {
        let s = sim.step(Vector3::zeros(), Vector3::zeros());
        f.update_imu(&s);
        if k == (5.0 / DT_S) as usize {
            tilt_at_5s = tilt_and_heading_error_deg(&f.attitude(), &sim.truth.q).0;
        }
    }
    let (incl, head) = tilt_and_heading_error_deg(&f.attitude(), &sim.truth.q);
    assert!(tilt_at_5s < 1.0, "tilt after 5 s: {tilt_at_5s}°");
    assert!(incl < 0.2, "inclination after 60 s: {incl}°");
    assert!(head < 1.0, "heading after 60 s: {head}°");
    assert!(f.status().healthy && f.at_rest());
}

#[test]
fn recovers_gyro_bias_during_motion_and_faster_at_rest() {
    let bias = Vector3::new(0.01, -0.02, 0.015);
    // Motion only: bias is observable through gravity and the field as the body turns.
    let mut sim = Sim::new(Euler::from_degrees(0.0, 0.0, 10.0).to_quaternion(), 2);
    sim.bias_rad_s = bias;
    let mut f = RobustFilter::with_defaults();
    let mut worst_late_deg = 0.0f64;
    for k in 0..(200.0 / DT_S) as usize {
        let t = k as f64 * DT_S;
        let s = sim.step(wobble(t), Vector3::zeros());
        f.update_imu(&s);
        assert!(!f.at_rest(), "rest detected while turning at t = {t}");
        if t > 150.0 {
            let e = f.attitude().angle_to(&sim.truth.q).to_degrees();
            worst_late_deg = worst_late_deg.max(e);
        }
    }
    let err = (f.gyro_bias_rad_s() - bias).norm();
    assert!(
        err < 2.0e-3,
        "bias error after 300 s of motion: {err} rad/s"
    );
    assert!(
        worst_late_deg < 1.5,
        "attitude error late in motion: {worst_late_deg}°"
    );

    // At rest the gyro measures its bias directly: much faster.
    let mut sim = Sim::new(UnitQuaternion::identity(), 3);
    sim.bias_rad_s = bias;
    let mut f = RobustFilter::with_defaults();
    for _ in 0..(10.0 / DT_S) as usize {
        let s = sim.step(Vector3::zeros(), Vector3::zeros());
        f.update_imu(&s);
    }
    let err = (f.gyro_bias_rad_s() - bias).norm();
    assert!(err < 2.0e-4, "bias error after 10 s at rest: {err} rad/s");
}

#[test]
fn attached_magnet_does_not_drag_heading() {
    let mut sim = Sim::new(UnitQuaternion::identity(), 4);
    let mut f = RobustFilter::with_defaults();
    for _ in 0..(30.0 / DT_S) as usize {
        f.update_imu(&sim.step(Vector3::zeros(), Vector3::zeros()));
    }
    // A magnet fixed to the body: a hard-iron offset as large as the earth field.
    let magnet = Vector3::new(30.0, -25.0, 10.0);
    let mut worst = 0.0f64;
    for k in 0..(60.0 / DT_S) as usize {
        let t = k as f64 * DT_S;
        f.update_imu(&sim.step(wobble(t), magnet));
        let (_, h) = tilt_and_heading_error_deg(&f.attitude(), &sim.truth.q);
        worst = worst.max(h);
    }
    assert!(
        worst < 2.0,
        "heading dragged {worst}° by an attached magnet"
    );
    // Magnet removed: heading updates come back.
    let mut used = false;
    for k in 0..(10.0 / DT_S) as usize {
        f.update_imu(&sim.step(wobble(k as f64 * DT_S), Vector3::zeros()));
        used |= f.status().mag_used;
    }
    assert!(used, "heading updates must resume once the field is clean");
}

/// The filter's innovations must be as large as its covariance says: with the measurement
/// models matched to the generator (white heading noise, one independent heading measurement
/// per sample, exact zero velocity), the mean NIS of every scalar measurement is ≈ 1.
#[test]
fn normalised_innovations_are_consistent() {
    let heading_noise_rad = 2f64.to_radians();
    let config = RobustConfig {
        gyro_noise_rad_s_rt_hz: 1.0e-4,
        gyro_scale_uncertainty: 1e-9,
        mag_heading_sigma_rad: heading_noise_rad,
        mag_heading_corr_s: DT_S,
        // The body rotates about its own origin: its true velocity is exactly zero, so the
        // speed bounds are (nearly) exact measurements.
        motion_speed_m_s: 1e-5,
        motion_speed_corr_s: DT_S,
        rest_speed_m_s: 1e-5,
        ..RobustConfig::default()
    };
    // At rest, then turning.
    for (seed, moving) in [(5u64, false), (6, true)] {
        let mut sim = Sim::new(Euler::from_degrees(3.0, -2.0, 30.0).to_quaternion(), seed);
        sim.heading_noise_rad = heading_noise_rad;
        sim.mag_sigma_ut = 0.0;
        sim.bias_rad_s = Vector3::new(0.003, -0.002, 0.004);
        let mut f = RobustFilter::new(config).expect("valid config");
        let n = (100.0 / DT_S) as usize;
        for k in 0..n {
            let t = k as f64 * DT_S;
            let w = if moving {
                wobble(t) * 0.5
            } else {
                Vector3::zeros()
            };
            f.update_imu(&sim.step(w, Vector3::zeros()));
            if k == (20.0 / DT_S) as usize {
                f.clear_nis();
            }
        }
        let nis = *f.nis();
        eprintln!("moving={moving}: {nis:?}");
        let heading = nis.heading.mean().expect("heading updates");
        assert!(
            (0.9..1.1).contains(&heading),
            "moving={moving}: heading NIS {heading}"
        );
        let velocity = if moving {
            nis.motion_velocity.mean().expect("velocity updates")
        } else {
            nis.rest_velocity.mean().expect("zero-velocity updates")
        };
        assert!(
            (0.8..1.2).contains(&velocity),
            "moving={moving}: velocity NIS {velocity}"
        );
        if !moving {
            let bias = nis.rest_bias.mean().expect("rest bias updates");
            assert!((0.9..1.1).contains(&bias), "rest bias NIS {bias}");
        }
    }
}

#[test]
fn bad_samples_are_ignored_and_reset_restarts() {
    let mut sim = Sim::new(UnitQuaternion::identity(), 7);
    let mut f = RobustFilter::with_defaults();
    for _ in 0..1000 {
        f.update_imu(&sim.step(Vector3::zeros(), Vector3::zeros()));
    }
    let q = f.attitude();
    let mut bad = sim.step(Vector3::zeros(), Vector3::zeros());
    bad.gyro_rad_s.x = f64::NAN;
    f.update_imu(&bad);
    assert_eq!(f.attitude(), q);
    let mut no_mag = sim.step(Vector3::zeros(), Vector3::zeros());
    no_mag.mag_ut = Some(Vector3::new(f64::NAN, 0.0, 0.0));
    f.update_imu(&no_mag);
    assert!(f.status().healthy && !f.status().mag_used);
    f.reset();
    assert!(!f.status().initialised);
    assert_eq!(f.name(), "robust");
}

/// In flight (GPS and airspeed at 25 m/s) the filter must neither call steady flight "rest"
/// nor read the aircraft's speed as a tilt: on the thesis's flight 3 (climb, turns, descent)
/// with the thesis's sensors every angle stays within a few degrees.
#[test]
fn flies_thesis_flight_3_with_gps_and_airspeed() {
    use estimator::flights::{self, EvalOptions, Flight};
    use estimator::sensors::SensorProfile;
    let data = flights::generate(Flight::Three, 11, &SensorProfile::thesis()).expect("flight");
    let mut f = RobustFilter::new(RobustConfig::thesis_head()).expect("config");
    let (stats, _) = flights::evaluate_with(&data, &mut f, &EvalOptions { settle_s: 10.0 });
    for (axis, rms) in ["roll", "pitch", "yaw"].iter().zip(stats.rms_deg) {
        assert!(rms < 3.5, "{axis} RMS {rms}° on flight 3");
    }
    assert!(!f.at_rest(), "steady flight must not count as rest");
    assert!(f.status().healthy);
}

/// A gyro that reads 0.8 % low on x (as BROAD's does in some trials): the scale-factor state
/// finds it while the body turns, and the heading stays put instead of drifting.
#[test]
fn estimates_gyro_scale_factor_while_turning() {
    let mut sim = Sim::new(UnitQuaternion::identity(), 12);
    let mut f = RobustFilter::with_defaults();
    let scale = Vector3::new(-0.008, 0.0, 0.0);
    for k in 0..(150.0 / DT_S) as usize {
        let t = k as f64 * DT_S;
        let w = wobble(t) * 3.0;
        let mut s = sim.step(w, Vector3::zeros());
        s.gyro_rad_s += w.component_mul(&scale);
        f.update_imu(&s);
    }
    let est = f.gyro_scale_error();
    assert!(
        (est.x - scale.x).abs() < 0.002,
        "x scale estimate {} for {}",
        est.x,
        scale.x
    );
    assert!(est.y.abs() < 0.002 && est.z.abs() < 0.002, "{est:?}");
    let (incl, head) = tilt_and_heading_error_deg(&f.attitude(), &sim.truth.q);
    assert!(
        incl < 0.5 && head < 1.0,
        "inclination {incl}°, heading {head}°"
    );
}

/// Straight, level, unaccelerated flight at `course_rad` (constant GPS velocity, no
/// magnetometer) for `duration_s` from an initial attitude `roll_rad`, heading 0. Returns the
/// final yaw, rad.
fn straight_flight_yaw(course_rad: f64, roll_rad: f64, duration_s: f64) -> f64 {
    use estimator::filter::GpsSample;
    let mut f = RobustFilter::new(RobustConfig::thesis_head()).unwrap();
    let q = UnitQuaternion::from_euler_angles(roll_rad, 0.0, 0.0);
    let accel = q.inverse() * Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
    let dt_us = 20_000;
    let n = (duration_s * 50.0) as u64;
    for i in 0..=n {
        let t_us = i * dt_us;
        if i % 10 == 0 {
            f.update_gps(&GpsSample {
                t_us,
                speed_over_ground_m_s: 25.0,
                course_rad,
                alt_msl_m: 900.0,
            });
        }
        f.update_imu(&ImuSample {
            t_us,
            gyro_rad_s: Vector3::zeros(),
            accel_m_s2: accel,
            mag_ut: None,
        });
    }
    f.attitude().euler_angles().2
}

#[test]
fn gps_course_gives_heading_only_in_straight_level_flight() {
    // Level: the course pulls the heading from 0 to 0.3 rad.
    let yaw = straight_flight_yaw(0.3, 0.0, 60.0);
    assert!((yaw - 0.3).abs() < 1f64.to_radians(), "level: yaw {yaw}");
    // Banked 30°: course is not heading in a turn, so it is not used.
    let yaw = straight_flight_yaw(0.3, 30f64.to_radians(), 60.0);
    assert!(yaw.abs() < 0.05, "banked: yaw {yaw}");
}

/// Consistent covariance on a simulated flight: with the simulator's own GPS velocity noise
/// (Table 4.2, σ = 0.04 m/s per axis) as the filter's figure, the normalised innovations of
/// the GPS velocity average near 1 over flights 3 and turn (climb, turns, descent; the first 10
/// s of convergence excluded). A covariance that ignored the accelerometer's and gyro's error
/// terms would make them far larger than 1, an over-cautious one far smaller.
#[test]
fn gps_velocity_innovations_are_consistent_on_simulated_flights() {
    use estimator::flights::{self, Flight};
    use estimator::sensors::SensorProfile;
    let config = RobustConfig {
        gps_velocity_sigma_m_s: 0.04,
        ..RobustConfig::thesis_head()
    };
    for flight in [Flight::Three, Flight::SustainedTurn] {
        let mut sum = 0.0;
        let mut count = 0u64;
        for seed in 1..=3 {
            let data = flights::generate(flight, seed, &SensorProfile::thesis()).expect("flight");
            let mut f = RobustFilter::new(config).expect("config");
            let mut gps = data.gps.iter().peekable();
            let mut air = data.air.iter().peekable();
            for imu in &data.imu {
                while let Some(g) = gps.next_if(|g| g.t_us <= imu.t_us) {
                    f.update_gps(g);
                }
                while let Some(a) = air.next_if(|a| a.t_us <= imu.t_us) {
                    f.update_air(a);
                }
                f.update_imu(imu);
                if imu.t_us == 10_000_000 {
                    f.clear_nis();
                }
            }
            let nis = f.nis().gps_velocity;
            sum += nis.sum;
            count += nis.count;
        }
        let mean = sum / count as f64;
        eprintln!("{flight}: mean GPS-velocity NIS {mean:.3} over {count}");
        assert!((0.7..1.3).contains(&mean), "{flight}: mean NIS {mean}");
    }
}

/// RMS error per angle (degrees) of the robust filter with `config` on `flight` (seed 1)
/// flown with `profile`, after 10 s.
fn flight_rms_deg(
    flight: estimator::flights::Flight,
    profile: &estimator::sensors::SensorProfile,
    scenario: &str,
    config: RobustConfig,
) -> [f64; 3] {
    use estimator::flights::{self, EvalOptions, FlightOptions};
    let options = FlightOptions {
        disturbances: flights::scenario(scenario).expect("scenario"),
        ..FlightOptions::default()
    };
    let data = flights::generate_with(flight, 1, profile, &options).expect("flight");
    let mut f = RobustFilter::new(config).expect("config");
    flights::evaluate_with(&data, &mut f, &EvalOptions { settle_s: 10.0 })
        .0
        .rms_deg
}

/// Known-field mode: with the thesis's uncalibrated accelerometer bias (≈2° of pitch in
/// straight flight, which GPS velocity cannot tell from a tilt), the magnetic dip against the
/// site's model fixes the tilt about the axis perpendicular to the field (on flight 1, mostly
/// pitch); without it the pitch error is the accelerometer's. A magnet that appears mid-flight
/// must not tilt the estimate through the dip.
#[test]
fn known_field_dip_separates_tilt_from_accelerometer_bias() {
    use estimator::flights::Flight;
    use estimator::sensors::SensorProfile;
    let profile = SensorProfile::thesis();
    let with_dip = flight_rms_deg(Flight::One, &profile, "clean", RobustConfig::thesis_head());
    let without = flight_rms_deg(
        Flight::One,
        &profile,
        "clean",
        RobustConfig {
            mag_dip_sigma_rad: 0.0,
            ..RobustConfig::thesis_head()
        },
    );
    assert!(with_dip[1] < 1.2, "pitch with the dip {:?}", with_dip);
    assert!(without[1] > 1.8, "pitch without the dip {:?}", without);
    let magnet = flight_rms_deg(Flight::One, &profile, "magnet", RobustConfig::thesis_head());
    assert!(
        magnet[1] < with_dip[1] + 0.2,
        "magnet {magnet:?} vs clean {with_dip:?}"
    );
}

/// Gyro cross-axis terms (2 % in the thesis's gyro) act as a bias that changes at every change
/// of rate: with their bias process noise the sustained turn's tilt stays small once the
/// accelerometer is calibrated; without it the bias learnt in level flight is wrong in the
/// turn and the tilt error grows to more than a degree.
#[test]
fn gyro_cross_axis_noise_keeps_the_tilt_in_a_sustained_turn() {
    use estimator::flights::Flight;
    use estimator::sensors::SensorProfile;
    let text = include_str!("../profiles/thesis_calibrated.toml");
    let profile = SensorProfile::from_toml_str(text, "thesis_calibrated.toml").expect("profile");
    let on = flight_rms_deg(
        Flight::SustainedTurn,
        &profile,
        "clean",
        RobustConfig::thesis_head(),
    );
    let off = flight_rms_deg(
        Flight::SustainedTurn,
        &profile,
        "clean",
        RobustConfig {
            gyro_cross_axis: 0.0,
            mag_dip_sigma_rad: 0.0,
            ..RobustConfig::thesis_head()
        },
    );
    assert!(on.iter().all(|e| *e < 0.5), "with cross-axis noise {on:?}");
    assert!(off[0].max(off[1]) > 1.0, "without {off:?}");
}

/// The gyro sample stamped `t_k` is integrated over the interval that ends there,
/// `q_k = q_{k−1} ⊗ exp(ω_k·Δt)` (VQF's convention; exact when the sample is the mean rate over
/// `[t_{k−1}, t_k]`, half a sample ahead when it is the instantaneous rate at `t_k`; see
/// ROBUST.md, "Discretisation and output time"). A trapezoid rule would give half the turn
/// here, and a rule that applied `ω_k` over `[t_k, t_{k+1}]` none until the next sample.
#[test]
fn gyro_sample_is_integrated_over_the_interval_it_ends() {
    let mut f = RobustFilter::with_defaults();
    let level = |t_us: u64, w_z: f64| ImuSample {
        t_us,
        gyro_rad_s: Vector3::new(0.0, 0.0, w_z),
        accel_m_s2: Vector3::new(0.0, 0.0, -GRAVITY_M_S2),
        mag_ut: None,
    };
    // Past the coarse alignment (0.5 s), but not yet "at rest" (1.5 s), so no rest update
    // moves the heading.
    let mut t_us = 0;
    for _ in 0..200 {
        f.update_imu(&level(t_us, 0.0));
        t_us += DT_US;
    }
    assert!(f.status().initialised && !f.at_rest());
    let yaw = |f: &RobustFilter| estimator::math::quaternion_to_euler(&f.attitude()).yaw_rad;
    let yaw0 = yaw(&f);
    let w_z = 1.0;
    f.update_imu(&level(t_us, w_z));
    let turned = yaw(&f) - yaw0;
    assert!(
        (turned - w_z * DT_S).abs() < 1e-3 * w_z * DT_S,
        "turned {turned} rad in the sample's own step, expected {}",
        w_z * DT_S
    );
    f.update_imu(&level(t_us + DT_US, 0.0));
    let after = yaw(&f) - yaw0;
    assert!(
        (after - turned).abs() < 1e-3 * w_z * DT_S,
        "the next (zero-rate) sample turned the body by {} rad",
        after - turned
    );
}

/// Tilt error (degrees, mean over the last 10 of 30 s) of a body rolling steadily at 3 rad/s
/// about its level x axis, with exact interval-mean samples (each accelerometer sample is the
/// mean body-frame specific force over its sample interval, as an integrating sensor gives).
fn steady_roll_tilt_error_deg(mid_interval_pairing: bool) -> f64 {
    let w = Vector3::new(3.0, 0.0, 0.0);
    let f_ned = Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
    let truth = |t_s: f64| UnitQuaternion::from_scaled_axis(w * t_s);
    let mut f = RobustFilter::new(RobustConfig {
        mid_interval_pairing,
        ..RobustConfig::default()
    })
    .unwrap();
    let (mut sum, mut n) = (0.0, 0u32);
    for k in 0..(30.0 / DT_S) as u64 {
        let t1 = k as f64 * DT_S;
        let sub = 32;
        let accel = (0..sub)
            .map(|j| truth(t1 - DT_S * (j as f64 + 0.5) / f64::from(sub)).inverse() * f_ned)
            .sum::<Vector3<f64>>()
            / f64::from(sub);
        f.update_imu(&ImuSample {
            t_us: k * DT_US,
            gyro_rad_s: w,
            accel_m_s2: accel,
            mag_ut: None,
        });
        if t1 >= 20.0 {
            sum += tilt_and_heading_error_deg(&f.attitude(), &truth(t1)).0;
            n += 1;
        }
    }
    sum / f64::from(n)
}

/// Rotating each accelerometer sample with the attitude of the middle of its interval pairs it
/// with the attitude of the same instant. With the interval's start instead, a steady rotation
/// about a horizontal axis turns the specific force by ω·Δt/2 in NED, which the velocity
/// reference reads as a tilt of about that size (3 rad/s · 1.75 ms ≈ 0.3°).
#[test]
fn accelerometer_is_paired_with_the_mid_interval_attitude() {
    let mid = steady_roll_tilt_error_deg(true);
    let start = steady_roll_tilt_error_deg(false);
    assert!(mid < 0.05, "mid-interval pairing: tilt error {mid:.3}°");
    assert!(
        start > 0.15,
        "start-of-interval pairing: tilt error {start:.3}°"
    );
}

/// Runs the robust filter over one simulated flight (seed 1) and returns the filter with its
/// RMS error after 10 s (roll, pitch, yaw; degrees).
fn fly(
    flight: estimator::flights::Flight,
    profile: &estimator::sensors::SensorProfile,
    scenario: &str,
    config: RobustConfig,
) -> (RobustFilter, [f64; 3]) {
    use estimator::flights::{self, EvalOptions, FlightOptions};
    let options = FlightOptions {
        disturbances: flights::scenario(scenario).expect("scenario"),
        ..FlightOptions::default()
    };
    let data = flights::generate_with(flight, 1, profile, &options).expect("flight");
    let mut f = RobustFilter::new(config).expect("config");
    let rms = flights::evaluate_with(&data, &mut f, &EvalOptions { settle_s: 10.0 })
        .0
        .rms_deg;
    (f, rms)
}

/// Coordinated flight as a bank reference (thesis §6.5): the lateral specific force is zero,
/// so the bank balances the turn rate times the airspeed, with no accelerometer in it. Under
/// 1 g of vibration (where the accelerometer alone leaves several degrees of roll) and with
/// the thesis's uncalibrated accelerometer (whose y bias reads as roll in straight flight),
/// roll stays well under a degree with it, and does not without it.
#[test]
fn coordinated_flight_holds_the_bank_under_vibration_and_accelerometer_bias() {
    use estimator::flights::Flight;
    use estimator::sensors::SensorProfile;
    let profile = SensorProfile::thesis();
    let off = RobustConfig {
        coordinated_sigma_m_s2: 0.0,
        ..RobustConfig::thesis_head()
    };
    for flight in [Flight::One, Flight::SustainedTurn] {
        let (_, on_vib) = fly(flight, &profile, "vibration", RobustConfig::thesis_head());
        let (_, off_vib) = fly(flight, &profile, "vibration", off);
        assert!(on_vib[0] < 0.8, "{flight}, vibration, with: {on_vib:?}");
        assert!(
            off_vib[0] > 1.2,
            "{flight}, vibration, without: {off_vib:?}"
        );
    }
    let (f, on) = fly(Flight::One, &profile, "clean", RobustConfig::thesis_head());
    let (_, without) = fly(Flight::One, &profile, "clean", off);
    assert!(on[0] < 0.3, "clean, with: {on:?}");
    assert!(without[0] > 1.5, "clean, without: {without:?}");
    // The y accelerometer bias (−0.20 m/s² plus 1 % cross-axis of the −9.8 m/s² on z) is
    // then found instead of being read as roll.
    let b = f.accel_bias_m_s2();
    assert!((b.y + 0.30).abs() < 0.05, "accelerometer bias {b:?}");
    assert!(f.nis().coordinated.count > 2500);
}

/// The magnetic detector's reference dip is the known field's: the coarse alignment under
/// 1 g of vibration is degrees off, and a reference learnt from it rejected the true field
/// for the whole flight (the heading then ran on the gyro alone).
#[test]
fn magnetometer_is_used_under_vibration() {
    use estimator::flights::Flight;
    use estimator::sensors::SensorProfile;
    let (f, rms) = fly(
        Flight::One,
        &SensorProfile::thesis(),
        "vibration",
        RobustConfig::thesis_head(),
    );
    // 60 s at 50 Hz: the heading is measured on nearly every sample.
    assert!(f.nis().heading.count > 2500, "{:?}", f.nis().heading);
    assert!(f.nis().dip.count > 2500, "{:?}", f.nis().dip);
    assert!(rms.iter().all(|e| *e < 1.0), "{rms:?}");
}

/// A 10 m/s crosswind crabs the course 23° off the heading on flight 3. With the field known
/// the course heading stands in only while the magnetometer is disturbed
/// (`course_heading_fallback`); read as heading all the time, its 2° allowance for the crab is
/// wrong and the heading follows the course.
#[test]
fn crosswind_does_not_pull_the_heading_to_the_course() {
    use estimator::flights::{self, EvalOptions, Flight, FlightOptions};
    use estimator::sensors::SensorProfile;
    let mut options = FlightOptions::default();
    options.sim.wind_ned_m_s = Vector3::new(-6.0, 8.0, 0.0);
    let data = flights::generate_with(Flight::Three, 1, &SensorProfile::thesis(), &options)
        .expect("flight");
    let rms = |config: RobustConfig| {
        let mut f = RobustFilter::new(config).expect("config");
        flights::evaluate_with(&data, &mut f, &EvalOptions { settle_s: 10.0 })
            .0
            .rms_deg
    };
    let fallback = rms(RobustConfig::thesis_head());
    let always = rms(RobustConfig {
        course_heading_fallback: false,
        ..RobustConfig::thesis_head()
    });
    assert!(fallback.iter().all(|e| *e < 1.0), "fallback {fallback:?}");
    assert!(always[2] > 1.5, "course always {always:?}");
}

/// The field's heading error as a slowly varying state (`mag_heading_white_rad` > 0): flight
/// 3's 3 rad/s roll reversal puts ≈1.4° into the heading at once through the gyro's cross-axis
/// terms, which the magnetometer then shows within a second; with the error only allowed for
/// by de-weighting each sample it takes tens of seconds to remove.
#[test]
fn field_error_state_sees_a_heading_jump_at_once() {
    use estimator::flights::Flight;
    use estimator::sensors::SensorProfile;
    let profile = SensorProfile::thesis();
    let (f, with) = fly(
        Flight::Three,
        &profile,
        "clean",
        RobustConfig::thesis_head(),
    );
    let (_, without) = fly(
        Flight::Three,
        &profile,
        "clean",
        RobustConfig {
            mag_heading_white_rad: 0.0,
            ..RobustConfig::thesis_head()
        },
    );
    assert!(with.iter().all(|e| *e < 0.45), "with the state {with:?}");
    assert!(without[2] > 0.5, "without {without:?}");
    // The 0.5° white figure is conservative for the simulated magnetometer (≈0.1°).
    let nis = f.nis().heading.mean().expect("heading updates");
    assert!(nis < 0.3, "heading NIS {nis}");
}

/// The magnetometer's test ratio (ESTIMATOR_STATUS `mag_ratio`) stays below 1 on a clean
/// field and exceeds it while a magnet on the body disturbs it, and a sample above 1 is
/// never used for the heading: with the BROAD defaults (the detector alone) on a turning
/// body, and with the thesis head's known field (the heading's innovation gate too, as the
/// gateway runs it) on thesis flight 1 with the magnet scenario.
#[test]
fn magnetometer_test_ratio_exceeds_one_while_the_field_is_disturbed() {
    let mut sim = Sim::new(UnitQuaternion::identity(), 4);
    let mut f = RobustFilter::with_defaults();
    let mut clean_max = 0.0f64;
    for k in 0..(30.0 / DT_S) as usize {
        f.update_imu(&sim.step(wobble(k as f64 * DT_S), Vector3::zeros()));
        // (Not while aligning: the first samples are not tested.)
        if k as f64 * DT_S > 5.0 {
            let r = f
                .test_ratios()
                .mag
                .expect("a magnetometer sample is tested");
            clean_max = clean_max.max(r);
        }
        assert_eq!(f.test_ratios().gps_velocity, None, "no GPS was given");
    }
    assert!(clean_max < 1.0, "clean field: largest ratio {clean_max}");
    let magnet = Vector3::new(30.0, -25.0, 10.0);
    let (mut above, mut n) = (0usize, 0usize);
    for k in 0..(20.0 / DT_S) as usize {
        f.update_imu(&sim.step(wobble(30.0 + k as f64 * DT_S), magnet));
        let r = f.test_ratios().mag.expect("tested");
        n += 1;
        if r > 1.0 {
            above += 1;
            assert!(!f.status().mag_used, "a sample at ratio {r} was used");
        }
    }
    eprintln!("clean: largest ratio {clean_max:.2}; magnet: {above} of {n} above 1");
    assert!(
        above * 10 > n * 9,
        "magnet: only {above} of {n} samples above 1"
    );
    // Without a magnetometer sample there is nothing to rate.
    let mut s = sim.step(Vector3::zeros(), Vector3::zeros());
    s.mag_ut = None;
    f.update_imu(&s);
    assert_eq!(f.test_ratios().mag, None);

    // The thesis head, magnet from 20 s to 40 s of flight 1.
    use estimator::flights::{self, Flight, FlightOptions};
    use estimator::sensors::SensorProfile;
    let options = FlightOptions {
        disturbances: flights::scenario("magnet").expect("scenario"),
        ..FlightOptions::default()
    };
    let data =
        flights::generate_with(Flight::One, 1, &SensorProfile::thesis(), &options).expect("flight");
    let mut f = RobustFilter::new(RobustConfig::thesis_head()).expect("config");
    let mut gps = data.gps.iter().peekable();
    let (mut clean, mut clean_above, mut magnet, mut magnet_above) = (0, 0, 0, 0);
    for imu in &data.imu {
        f.update_imu(imu);
        while let Some(g) = gps.next_if(|g| g.t_us <= imu.t_us) {
            f.update_gps(g);
        }
        let t_s = imu.t_us as f64 * 1e-6;
        let Some(r) = f.test_ratios().mag.filter(|_| t_s > 10.0) else {
            continue;
        };
        if r > 1.0 {
            assert!(
                !f.status().mag_used,
                "{t_s:.2} s: a sample at ratio {r} was used"
            );
        }
        if (20.5..40.0).contains(&t_s) {
            magnet += 1;
            magnet_above += usize::from(r > 1.0);
        } else if !(20.0..41.0).contains(&t_s) {
            clean += 1;
            clean_above += usize::from(r > 1.0);
        }
    }
    eprintln!(
        "thesis head: clean {clean_above} of {clean} above 1, magnet {magnet_above} of {magnet}"
    );
    assert!(
        clean_above * 100 < clean,
        "clean: {clean_above} of {clean} above 1"
    );
    assert!(
        magnet_above * 10 > magnet * 9,
        "magnet: {magnet_above} of {magnet} above 1"
    );
}

/// The GPS velocity's test ratio (ESTIMATOR_STATUS `vel_ratio`) is small on a consistent
/// flight and above 1 for a velocity the filter re-seats instead of reading it as tilt.
#[test]
fn gps_velocity_test_ratio_flags_a_jump() {
    use estimator::flights::{self, Flight};
    use estimator::sensors::SensorProfile;
    let data = flights::generate(Flight::Three, 1, &SensorProfile::thesis()).expect("flight");
    let mut f = RobustFilter::new(RobustConfig::thesis_head()).expect("config");
    let mut gps = data.gps.iter().peekable();
    let (mut sum, mut count, mut worst) = (0.0, 0u32, 0.0f64);
    let mut last = None;
    for imu in &data.imu {
        f.update_imu(imu);
        while let Some(g) = gps.next_if(|g| g.t_us <= imu.t_us) {
            f.update_gps(g);
            if last.is_none() {
                assert_eq!(
                    f.test_ratios().gps_velocity,
                    None,
                    "the first fix is tested"
                );
            }
            last = Some(*g);
        }
        if let Some(r) = f.test_ratios().gps_velocity {
            if imu.t_us > 10_000_000 {
                sum += r;
                count += 1;
                worst = worst.max(r);
            }
        }
    }
    assert!(count > 100, "{count} GPS ratios");
    let mean = sum / f64::from(count);
    eprintln!("GPS velocity ratio: mean {mean:.2}, worst {worst:.2} over {count}");
    assert!(mean < 0.4 && worst < 1.0, "mean {mean}, worst {worst}");
    let mut jump = last.expect("a GPS sample");
    jump.t_us = data.imu.last().expect("imu").t_us + 1;
    jump.speed_over_ground_m_s += 15.0;
    f.update_gps(&jump);
    let r = f.test_ratios().gps_velocity.expect("tested");
    assert!(r > 1.0, "a 15 m/s jump rated {r}");
    // After an outage of 2 s the next fix is acquired, however far off.
    let steps = |f: &mut RobustFilter, t_us: &mut u64, n: usize| {
        for _ in 0..n {
            *t_us += 20_000;
            let last = data.imu.last().expect("imu");
            f.update_imu(&ImuSample {
                t_us: *t_us,
                ..*last
            });
        }
    };
    let mut t_us = jump.t_us;
    steps(&mut f, &mut t_us, 100);
    jump.t_us += 2_000_000;
    jump.speed_over_ground_m_s += 15.0;
    f.update_gps(&jump);
    assert_eq!(f.test_ratios().gps_velocity, None);
    // So is the first after the filter starts again (its velocity from zero, after a gap in
    // the IMU samples longer than `max_gap_s`), however soon.
    t_us += 1_000_000;
    steps(&mut f, &mut t_us, 20);
    assert!(t_us - jump.t_us < 2_000_000, "no GPS outage");
    jump.t_us = t_us;
    f.update_gps(&jump);
    assert_eq!(
        f.test_ratios().gps_velocity,
        None,
        "a restarted filter tested the GPS"
    );
    jump.t_us += 200_000;
    f.update_gps(&jump);
    assert!(
        f.test_ratios().gps_velocity.is_some(),
        "the next one is tested"
    );
}
