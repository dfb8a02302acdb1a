//! The robust filter on the simulated flights (thesis flights 1–3, sustained turn and climb),
//! clean and with the disturbances that broke the prototype: RMS error per angle, degrees,
//! mean over seeds.
//!
//! ```text
//! cargo run -p estimator --release --example robust_flights [-- SEEDS [PROFILE.toml]]
//! ```
//!
//! `ROBUST_TOML='key = value ...'` in the environment overrides fields of
//! `RobustConfig::thesis_head()` (for experiments); PROFILE.toml replaces the thesis sensor
//! profile.

use estimator::flights::{
    self, Disturbances, EvalOptions, Flight, FlightOptions, MagnetDisturbance, TimeWindow,
    Vibration,
};
use estimator::robust::{RobustConfig, RobustFilter};
use estimator::sensors::SensorProfile;
use nalgebra::{Matrix3, Vector3};
use std::process::ExitCode;

fn scenarios() -> Vec<(&'static str, Disturbances)> {
    vec![
        ("clean", Disturbances::default()),
        (
            "vibration 1 g",
            Disturbances {
                vibration: Some(Vibration {
                    accel_rms_m_s2: 9.81,
                    gyro_rms_rad_s: 0.02,
                    window: None,
                }),
                ..Disturbances::default()
            },
        ),
        (
            "vibration 1 g, accel only",
            Disturbances {
                vibration: Some(Vibration {
                    accel_rms_m_s2: 9.81,
                    gyro_rms_rad_s: 0.0,
                    window: None,
                }),
                ..Disturbances::default()
            },
        ),
        (
            "vibration, gyro only",
            Disturbances {
                vibration: Some(Vibration {
                    accel_rms_m_s2: 0.0,
                    gyro_rms_rad_s: 0.02,
                    window: None,
                }),
                ..Disturbances::default()
            },
        ),
        (
            "magnet 20-40 s",
            Disturbances {
                magnet: Some(MagnetDisturbance {
                    hard_iron_ut: Vector3::new(25.0, -15.0, 10.0),
                    soft_iron: Matrix3::new(1.1, 0.05, 0.0, 0.05, 0.95, 0.0, 0.0, 0.0, 1.0),
                    window: Some(TimeWindow {
                        start_s: 20.0,
                        end_s: 40.0,
                    }),
                }),
                ..Disturbances::default()
            },
        ),
        (
            "GPS outage 20-40 s",
            Disturbances {
                gps_outage: Some(TimeWindow {
                    start_s: 20.0,
                    end_s: 40.0,
                }),
                ..Disturbances::default()
            },
        ),
    ]
}

/// `RobustConfig::thesis_head()` with the fields of `$ROBUST_TOML` replaced.
fn config_from_env() -> Result<RobustConfig, String> {
    let base = RobustConfig::thesis_head();
    match std::env::var("ROBUST_TOML") {
        Ok(text) => base
            .with_overrides(&text)
            .map_err(|e| format!("ROBUST_TOML: {e}")),
        Err(_) => Ok(base),
    }
}

fn run() -> Result<(), String> {
    let seeds: u64 = match std::env::args().nth(1) {
        Some(s) => s.parse().map_err(|e| format!("SEEDS: {e}"))?,
        None => 3,
    };
    let profile = match std::env::args().nth(2) {
        Some(path) => {
            let text = std::fs::read_to_string(&path).map_err(|e| format!("{path}: {e}"))?;
            SensorProfile::from_toml_str(&text, &path).map_err(|e| e.to_string())?
        }
        None => SensorProfile::thesis(),
    };
    let config = config_from_env()?;
    let flights_list = [
        Flight::One,
        Flight::Two,
        Flight::Three,
        Flight::SustainedTurn,
        Flight::SustainedClimb,
    ];
    println!(
        "robust filter, RMS error (roll, pitch, yaw) in degrees, mean of {seeds} seeds, after 10 s settling"
    );
    println!("| scenario | flight | roll | pitch | yaw |");
    println!("|---|---|---|---|---|");
    for (name, dist) in scenarios() {
        for flight in flights_list {
            let mut sum = [0.0; 3];
            for seed in 0..seeds {
                let options = FlightOptions {
                    disturbances: dist,
                    ..FlightOptions::default()
                };
                let data = flights::generate_with(flight, seed + 1, &profile, &options)
                    .map_err(|e| format!("{flight} seed {seed}: {e}"))?;
                let mut filter = RobustFilter::new(config).map_err(|e| e.to_string())?;
                let (stats, _) =
                    flights::evaluate_with(&data, &mut filter, &EvalOptions { settle_s: 10.0 });
                for (acc, rms) in sum.iter_mut().zip(stats.rms_deg) {
                    *acc += rms / seeds as f64;
                }
            }
            println!(
                "| {name} | {flight} | {:.2} | {:.2} | {:.2} |",
                sum[0], sum[1], sum[2]
            );
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("robust_flights: {e}");
            ExitCode::FAILURE
        }
    }
}
