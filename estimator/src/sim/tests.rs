//! Physics sanity of the simulator and the simulated head.

use nalgebra::Vector3;

use super::head::{Disturbances, MagnetDisturbance, SimulatedHead, TimeWindow, Vibration};
use super::*;
use crate::flights::{self, Flight, FlightOptions};
use crate::math::GRAVITY_M_S2;
use crate::sensors::SensorProfile;

fn level() -> AutopilotTargets {
    AutopilotTargets {
        airspeed_m_s: Some(25.0),
        vertical: VerticalMode::Altitude { altitude_m: 100.0 },
        lateral: LateralMode::Course { course_rad: 0.0 },
    }
}

fn ideal(flight: Flight) -> flights::FlightData {
    flights::generate(flight, 1, &SensorProfile::ideal()).unwrap()
}

#[test]
fn trimmed_level_flight_holds_altitude_speed_and_reads_minus_g() {
    let mut sim = Simulator::new(SimConfig::default()).unwrap();
    let trim = *sim.trim();
    assert!(trim.alpha_rad > 0.0 && trim.alpha_rad < 10f64.to_radians());
    assert!(trim.throttle > 0.1 && trim.throttle < 0.9);
    for _ in 0..3000 {
        let t = *sim.step(&level(), &ServoOverride::NONE);
        assert!((-t.pos_ned_m.z - 100.0).abs() < 0.05, "{t:?}");
        assert!((t.air.airspeed_m_s - 25.0).abs() < 0.01);
        assert!(t.euler.roll_rad.abs() < 1e-6 && t.euler.yaw_rad.abs() < 1e-6);
        // Steady: the specific force is exactly minus gravity in body axes, |f| = g.
        let g_body = t.attitude.inverse() * Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let f = t.specific_force_body_m_s2;
        assert!((f + g_body).norm() < 1e-3, "{f:?}");
        assert!((f.norm() - GRAVITY_M_S2).abs() < 1e-3);
        assert!(f.z < -0.99 * GRAVITY_M_S2);
    }
}

#[test]
fn specific_force_integrated_with_true_attitude_reproduces_velocity() {
    for flight in [Flight::Two, Flight::Three] {
        let data = ideal(flight);
        let g = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let accel_ned = |t: &TruthState| t.attitude * t.specific_force_body_m_s2 + g;
        let mut v = data.truth[0].vel_ned_m_s;
        let mut worst = 0.0f64;
        for w in data.truth.windows(2) {
            v += 0.5 * TICK_S * (accel_ned(&w[0]) + accel_ned(&w[1]));
            worst = worst.max((v - w[1].vel_ned_m_s).norm());
        }
        // Trapezoidal integration of 50 Hz samples over 60 s of manoeuvres.
        assert!(worst < 0.1, "flight {flight}: velocity drift {worst} m/s");
        // And the velocity integrates to the position.
        let mut p = data.truth[0].pos_ned_m;
        for w in data.truth.windows(2) {
            p += 0.5 * TICK_S * (w[0].vel_ned_m_s + w[1].vel_ned_m_s);
        }
        let end = data.truth.last().unwrap().pos_ned_m;
        assert!((p - end).norm() < 0.5, "flight {flight}: {p:?} vs {end:?}");
    }
}

#[test]
fn coordinated_turn_banks_at_atan_v_omega_over_g() {
    let data = ideal(Flight::SustainedTurn);
    let course = |t: &TruthState| t.vel_ned_m_s.y.atan2(t.vel_ned_m_s.x);
    let (a, b) = (2500, 5500); // 50 s to 110 s
    let mut turned = 0.0;
    for k in a..b {
        turned += crate::math::wrap_pi(course(&data.truth[k + 1]) - course(&data.truth[k]));
    }
    let omega = turned / ((b - a) as f64 * TICK_S);
    let speed = data.truth[a..b]
        .iter()
        .map(|t| t.vel_ned_m_s.xy().norm())
        .sum::<f64>()
        / (b - a) as f64;
    let bank = data.truth[a..b]
        .iter()
        .map(|t| t.euler.roll_rad)
        .sum::<f64>()
        / (b - a) as f64;
    let want = autopilot::coordinated_bank_rad(speed, omega);
    assert!(omega > 0.1, "turning right at {omega} rad/s");
    assert!(
        (bank - want).abs() < 1f64.to_radians(),
        "bank {} vs atan(Vω/g) {}",
        bank.to_degrees(),
        want.to_degrees()
    );
    assert!((bank - 30f64.to_radians()).abs() < 1f64.to_radians());
    let beta_max = data.truth[a..b]
        .iter()
        .map(|t| t.air.beta_rad.abs())
        .fold(0.0, f64::max);
    assert!(beta_max < 1f64.to_radians(), "sideslip {beta_max}");
}

#[test]
fn flight_two_oscillates_in_pitch_only() {
    let data = ideal(Flight::Two);
    let trim_pitch = data.truth[0].euler.pitch_rad.to_degrees();
    let pitch: Vec<f64> = data
        .truth
        .iter()
        .map(|t| t.euler.pitch_rad.to_degrees() - trim_pitch)
        .collect();
    assert!(
        pitch[..500].iter().all(|p| p.abs() < 1e-6),
        "level before 10 s"
    );
    let peak = pitch[500..700].iter().fold(0.0f64, |m, p| m.max(*p));
    assert!(peak > 8.0, "doublet pitches up {peak}°");
    // The phugoid: the pitch deviation changes sign repeatedly after the doublet.
    let crossings = pitch[700..2500]
        .windows(2)
        .filter(|w| w[0].signum() != w[1].signum())
        .count();
    assert!(crossings >= 3, "{crossings} crossings");
    for t in &data.truth {
        assert!(t.euler.roll_rad.abs() < 1e-6 && t.euler.yaw_rad.abs() < 1e-6);
    }
}

#[test]
fn flight_three_climbs_turns_and_descends() {
    let data = ideal(Flight::Three);
    let at = |t_s: f64| &data.truth[(t_s * 50.0) as usize];
    assert!((-at(9.9).pos_ned_m.z - 100.0).abs() < 0.1);
    assert!(-at(24.9).pos_ned_m.z > 135.0, "climbing");
    assert!(at(20.0).euler.pitch_rad.to_degrees() > 10.0);
    assert!(
        (at(29.0).euler.roll_rad.to_degrees() - 30.0).abs() < 2.0,
        "right turn"
    );
    assert!(
        (at(38.0).euler.roll_rad.to_degrees() + 30.0).abs() < 2.0,
        "left turn"
    );
    assert!(
        at(44.0).euler.roll_rad.abs() < 1f64.to_radians(),
        "wings level"
    );
    assert!(at(50.0).euler.pitch_rad.to_degrees() < -5.0, "descending");
    assert!((-at(60.0).pos_ned_m.z - 100.0).abs() < 5.0, "back at 100 m");
}

#[test]
fn caller_overrides_drive_the_surfaces() {
    let mut sim = Simulator::new(SimConfig::default()).unwrap();
    let trim_cmd = sim.truth().command;
    let pwm = ServoCommand {
        aileron: 0.2,
        ..trim_cmd
    }
    .to_pwm_us();
    let manual = ServoOverride::all(ServoCommand::from_pwm_us(pwm).unwrap());
    for _ in 0..50 {
        sim.step(&level(), &manual);
    }
    let t = sim.truth();
    assert!(
        t.euler.roll_rad > 20f64.to_radians(),
        "rolled right: {:?}",
        t.euler
    );
    assert!((t.command.aileron - 0.2).abs() < 1e-3);
    assert!((t.surfaces.aileron_rad - 0.2 * 25f64.to_radians()).abs() < 1e-3);
    // Back to the autopilot: it levels the wings again.
    for _ in 0..500 {
        sim.step(&level(), &ServoOverride::NONE);
    }
    assert!(sim.truth().euler.roll_rad.abs() < 2f64.to_radians());
}

#[test]
fn ideal_sensors_read_the_truth() {
    let data = ideal(Flight::Three);
    let site = Site::pampulha();
    for (k, t) in data.truth.iter().enumerate() {
        let imu = &data.imu[k];
        assert_eq!(imu.t_us, t.t_us);
        assert!((imu.gyro_rad_s - t.rate_body_rad_s).norm() < 1e-12);
        assert!((imu.accel_m_s2 - t.specific_force_body_m_s2).norm() < 1e-12);
        let m = t.attitude.inverse() * site.mag_ned_ut;
        assert!((imu.mag_ut.unwrap() - m).norm() < 1e-9);
        assert!((data.baro[k].pressure_altitude_m - t.alt_msl_m).abs() < 1e-6);
        assert!((data.air[k].airspeed_m_s - t.air.airspeed_m_s).abs() < 1e-9);
    }
    assert_eq!(data.gps.len(), 301);
    for g in &data.gps {
        let t = &data.truth[(g.t_us / TICK_US) as usize];
        assert_eq!(g.t_us % 200_000, 0);
        assert!((g.speed_over_ground_m_s - t.vel_ned_m_s.xy().norm()).abs() < 1e-9);
        let course = t.vel_ned_m_s.y.atan2(t.vel_ned_m_s.x);
        assert!(crate::math::wrap_pi(g.course_rad - course).abs() < 1e-9);
        assert!((0.0..std::f64::consts::TAU).contains(&g.course_rad));
        assert!((g.alt_msl_m - t.alt_msl_m).abs() < 1e-9);
    }
}

#[test]
fn gps_fixes_have_the_thesis_velocity_noise() {
    let data = flights::generate(Flight::One, 3, &SensorProfile::thesis()).unwrap();
    let errs: Vec<f64> = data
        .gps_fixes
        .iter()
        .map(|f| f.vel_ned_m_s.x - data.truth[(f.t_us / TICK_US) as usize].vel_ned_m_s.x)
        .collect();
    let var = errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64;
    // 301 samples: the variance is within ±30 % of 1.6e-3 with overwhelming probability.
    assert!((var / 1.6e-3 - 1.0).abs() < 0.3, "{var}");
    for f in &data.gps_fixes {
        assert!(((f.alt_msl_m * 10.0).round() - f.alt_msl_m * 10.0).abs() < 1e-6);
    }
}

#[test]
fn disturbances_show_in_the_readings() {
    let window = TimeWindow {
        start_s: 20.0,
        end_s: 30.0,
    };
    let options = FlightOptions {
        duration_s: Some(40.0),
        disturbances: Disturbances {
            vibration: Some(Vibration {
                accel_rms_m_s2: 3.0 * GRAVITY_M_S2,
                gyro_rms_rad_s: 0.0,
                window: Some(window),
            }),
            magnet: Some(MagnetDisturbance {
                hard_iron_ut: Vector3::new(30.0, 0.0, 0.0),
                soft_iron: nalgebra::Matrix3::identity(),
                window: None,
            }),
            gps_outage: Some(window),
        },
        ..FlightOptions::default()
    };
    let data = flights::generate_with(Flight::One, 9, &SensorProfile::thesis(), &options).unwrap();
    let saturated = |range: std::ops::Range<usize>| {
        data.raw[range]
            .iter()
            .filter(|r| r.accel.unwrap().iter().any(|c| *c == 511 || *c == -512))
            .count()
    };
    assert_eq!(saturated(0..1000), 0, "no vibration before 20 s");
    assert!(
        saturated(1000..1500) > 300,
        "3 g RMS saturates a ±2 g accelerometer"
    );
    // Hard iron: +30 µT on body x, on top of the ≈ 17.8 µT of the north component.
    let mx = data.imu[10].mag_ut.unwrap().x;
    assert!((mx - (17.78 + 30.0)).abs() < 2.0, "{mx}");
    assert!(
        data.gps
            .iter()
            .all(|g| !window.contains(g.t_us as f64 * 1e-6))
    );
    let invalid = data.gps_fixes.iter().filter(|f| !f.valid).count();
    assert_eq!(invalid, 50);
    assert_eq!(data.gps.len() + invalid, data.gps_fixes.len());
}

#[test]
fn flights_are_reproducible_from_their_seed() {
    let p = SensorProfile::thesis();
    let a = flights::generate(Flight::Three, 5, &p).unwrap();
    let b = flights::generate(Flight::Three, 5, &p).unwrap();
    let c = flights::generate(Flight::Three, 6, &p).unwrap();
    assert_eq!(a.imu, b.imu);
    assert_eq!(a.gps, b.gps);
    assert_eq!(a.raw, b.raw);
    assert_eq!(
        a.truth, c.truth,
        "the flight itself does not depend on the seed"
    );
    assert_ne!(a.imu, c.imu);
    assert_ne!(a.gps, c.gps);
}

#[test]
fn circuit_flies_for_ever_round_a_rectangle() {
    let mut head = SimulatedHead::new(
        Flight::Circuit,
        1,
        &SensorProfile::ideal(),
        &FlightOptions::default(),
    )
    .unwrap();
    let mut last = head.tick();
    let mut max_dist = 0.0f64;
    for _ in 0..(250 * 50) {
        last = head.tick();
        max_dist = max_dist.max(last.truth.pos_ned_m.xy().norm());
    }
    // Four 30 s legs at 25 m/s: the circuit stays within a ~1 km box and returns.
    assert!(max_dist < 1500.0, "{max_dist}");
    assert!((-last.truth.pos_ned_m.z - 100.0).abs() < 2.0);
    assert_eq!(last.truth.t_us, 250 * 1_000_000);
}

#[test]
fn bad_configuration_is_an_error_not_a_panic() {
    let cfg = SimConfig {
        airspeed_m_s: f64::NAN,
        ..SimConfig::default()
    };
    assert!(matches!(Simulator::new(cfg), Err(SimError::Config(_))));
    let cfg = SimConfig {
        airspeed_m_s: 5.0,
        ..SimConfig::default()
    };
    assert!(matches!(Simulator::new(cfg), Err(SimError::Trim { .. })));
    let options = FlightOptions {
        duration_s: Some(-1.0),
        ..FlightOptions::default()
    };
    assert!(flights::generate_with(Flight::One, 1, &SensorProfile::thesis(), &options).is_err());
}

#[test]
fn gps_finite_differences_give_the_acceleration_the_filters_compensate() {
    // mEKF-4s/7s (eqs. 4.26, 4.37) difference GPS velocities and altitudes at 5 Hz; with
    // ideal sensors those differences must match the kinematics of the truth.
    let data = ideal(Flight::Three);
    let g = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
    let fixes = &data.gps_fixes;
    let mut worst_acc = 0.0f64;
    let mut worst_vd = 0.0f64;
    for w in fixes.windows(3) {
        let (k0, k, k2) = (
            (w[0].t_us / TICK_US) as usize,
            (w[1].t_us / TICK_US) as usize,
            (w[2].t_us / TICK_US) as usize,
        );
        let t = &data.truth[k];
        // The central difference is the mean acceleration over the 0.4 s between the fixes.
        let acc_gps = (w[2].vel_ned_m_s - w[0].vel_ned_m_s) / 0.4;
        let a = |t: &TruthState| t.attitude * t.specific_force_body_m_s2 + g;
        let mut acc_true = Vector3::zeros();
        let mut vd_true = 0.0;
        for j in k0..k2 {
            let (t0, t1) = (&data.truth[j], &data.truth[j + 1]);
            acc_true += 0.5 * (a(t0) + a(t1)) * TICK_S / 0.4;
            vd_true += 0.5 * (t0.vel_ned_m_s.z + t1.vel_ned_m_s.z) * TICK_S / 0.4;
        }
        // And near the middle it is close to the instantaneous value.
        assert!((acc_gps - a(t)).norm() < 1.5);
        worst_acc = worst_acc.max((acc_gps - acc_true).norm());
        let vd_gps = -(w[2].alt_msl_m - w[0].alt_msl_m) / 0.4;
        worst_vd = worst_vd.max((vd_gps - vd_true).abs());
    }
    assert!(worst_acc < 0.02, "acceleration mismatch {worst_acc} m/s²");
    assert!(worst_vd < 0.01, "V_D mismatch {worst_vd} m/s");
}

#[test]
fn head_flies_caller_targets_and_switches_scripts() {
    let mut head = SimulatedHead::new(
        Flight::One,
        4,
        &SensorProfile::thesis(),
        &FlightOptions::default(),
    )
    .unwrap();
    let first = head.tick();
    assert_eq!(first.truth.t_us, 0);
    assert!(first.gps.is_some() && first.accel.counts.is_some());
    let lsb = head.profile().accel.adc.unwrap().lsb;
    assert!((first.accel.value.z - f64::from(first.accel.counts.unwrap()[2]) * lsb).abs() < 1e-12);
    let guided = AutopilotTargets {
        lateral: LateralMode::Course {
            course_rad: 90f64.to_radians(),
        },
        ..level()
    };
    let mut last = first;
    for _ in 0..(30 * 50) {
        last = head.tick_with_targets(&guided, &ServoOverride::NONE);
    }
    let course = last.truth.vel_ned_m_s.y.atan2(last.truth.vel_ned_m_s.x);
    assert!(
        (course.to_degrees() - 90.0).abs() < 2.0,
        "{}",
        course.to_degrees()
    );
    head.set_flight(Flight::SustainedTurn);
    for _ in 0..(10 * 50) {
        last = head.tick();
    }
    assert!(last.truth.euler.roll_rad.to_degrees() > 25.0);
    assert_eq!(head.flight(), Flight::SustainedTurn);
    assert_eq!(last.truth.t_us, 40 * 1_000_000);
}

#[test]
fn crosswind_makes_the_aircraft_crab() {
    // 5 m/s blowing towards the east; course north held: the nose points into the wind by
    // asin(5/25) and the airspeed stays 25 m/s.
    let options = FlightOptions {
        sim: SimConfig {
            wind_ned_m_s: Vector3::new(0.0, 5.0, 0.0),
            ..SimConfig::default()
        },
        ..FlightOptions::default()
    };
    let data = flights::generate_with(Flight::One, 1, &SensorProfile::ideal(), &options).unwrap();
    let end = data.truth.last().unwrap();
    assert!((end.air.airspeed_m_s - 25.0).abs() < 0.1, "{:?}", end.air);
    let course = end.vel_ned_m_s.y.atan2(end.vel_ned_m_s.x);
    assert!(
        course.abs() < 0.5f64.to_radians(),
        "course {}",
        course.to_degrees()
    );
    let crab = -(5.0f64 / 25.0).asin();
    assert!(
        (end.euler.yaw_rad - crab).abs() < 1f64.to_radians(),
        "yaw {}",
        end.euler.yaw_rad.to_degrees()
    );
    assert!((-end.pos_ned_m.z - 100.0).abs() < 1.0);
}

#[test]
fn the_simulated_head_can_move_to_another_thread() {
    fn assert_send<T: Send + 'static>() {}
    assert_send::<SimulatedHead>();
    assert_send::<flights::FlightData>();
}

#[test]
fn parked_aircraft_is_still_reads_plus_g_up_and_launches_into_its_flight() {
    let options = FlightOptions {
        sim: SimConfig {
            wind_ned_m_s: Vector3::new(-3.0, 0.0, 0.0),
            ..SimConfig::default()
        },
        ..FlightOptions::default()
    };
    let mut head =
        SimulatedHead::new(Flight::Parked, 1, &SensorProfile::ideal(), &options).unwrap();
    let first = head.tick();
    for _ in 0..500 {
        let t = head.tick().truth;
        assert_eq!(t.pos_ned_m, first.truth.pos_ned_m);
        assert_eq!(t.vel_ned_m_s, Vector3::zeros());
        assert_eq!(t.rate_body_rad_s, Vector3::zeros());
        // The ground holds it up: the accelerometer reads 1 g, up, in body axes.
        assert!((t.specific_force_body_m_s2.norm() - GRAVITY_M_S2).abs() < 1e-9);
        assert!(
            (t.attitude * t.specific_force_body_m_s2 - Vector3::new(0.0, 0.0, -GRAVITY_M_S2))
                .norm()
                < 1e-9
        );
        assert!(
            (t.euler.pitch_rad - PARKED_PITCH_RAD).abs() < 1e-12 && t.euler.roll_rad.abs() < 1e-12
        );
        // A 3 m/s wind from the north, nose north (2° up): a head wind on the pitot.
        let along_nose = 3.0 * PARKED_PITCH_RAD.cos();
        assert!((t.air.airspeed_m_s - along_nose).abs() < 1e-9);
        // Engine off, surfaces neutral.
        assert_eq!(t.command, ServoCommand::default());
        assert_eq!(t.surfaces, Surfaces::default());
    }
    assert_eq!(head.simulator().t_s(), 10.0);
    // On the ground, at the site's origin (the flight was set up 100 m above it).
    let site = &head.simulator().config().site;
    assert_eq!(first.truth.alt_msl_m, site.alt_msl_m(&Vector3::zeros()));
    // Launched: it flies on from its trimmed state, at its airspeed and height.
    head.set_flight(Flight::One);
    for _ in 0..250 {
        head.tick();
    }
    let t = head.tick().truth;
    assert!(
        (t.air.airspeed_m_s - 25.0).abs() < 2.0,
        "{}",
        t.air.airspeed_m_s
    );
    assert!((-t.pos_ned_m.z - 100.0).abs() < 10.0, "{}", t.pos_ned_m.z);
    // Parked again in the middle of a flight: on the ground at once; launched again, it
    // starts afresh from its trim 100 m up, not from where it was parked.
    for _ in 0..500 {
        head.tick();
    }
    head.set_flight(Flight::Parked);
    let t = head.tick().truth;
    assert_eq!(t.pos_ned_m, Vector3::zeros());
    head.set_flight(Flight::One);
    let t = head.tick().truth;
    assert!((-t.pos_ned_m.z - 100.0).abs() < 1.0, "{}", t.pos_ned_m.z);
    assert!(t.pos_ned_m.x.abs() < 1.0, "{}", t.pos_ned_m.x);
    assert!(
        (t.air.airspeed_m_s - 25.0).abs() < 0.5,
        "{}",
        t.air.airspeed_m_s
    );
}

#[test]
fn a_parked_pitot_reads_only_the_wind_at_the_nose() {
    for wind in [[3.0, 0.0, 0.0], [0.0, 4.0, 0.0]] {
        let options = FlightOptions {
            sim: SimConfig {
                wind_ned_m_s: Vector3::from(wind),
                ..SimConfig::default()
            },
            ..FlightOptions::default()
        };
        let mut head =
            SimulatedHead::new(Flight::Parked, 1, &SensorProfile::ideal(), &options).unwrap();
        // A tail wind or a cross wind: nothing in the pitot.
        let airspeed = head.tick().truth.air.airspeed_m_s;
        assert!(airspeed.abs() < 0.2, "{wind:?}: {airspeed}");
    }
}
