//! Writes simulated flights as CSV for filters outside this crate (VQF, in
//! `scripts/vqf_flights.py`): per scenario, flight and seed, `<scenario>__<flight>__<seed>.imu.csv`
//! (BROAD's columns: `t_s, gyr_*_rad_s, acc_*_m_s2, mag_*_uT`, body axes FRD) and
//! `…truth.csv` (`t_s, qw, qx, qy, qz`, body → NED). Prints the site's magnetic declination
//! (rad) on stdout, which a magnetic-north filter's heading needs added.
//!
//! ```text
//! cargo run -p estimator --release --example flights_csv -- DIR SEEDS [PROFILE.toml|-] [simulated|none|CAL.toml]
//! ```
//! Flights 1, 2, 3, turn and climb; every scenario of `estimator::flights::SCENARIOS`. The
//! accelerometer columns are calibrated as `estimator flights --accel-calibration` would
//! (default `simulated`: the simulated pre-flight calibration of each seed), so VQF sees the
//! same samples as the project's filters; `-` for the thesis profile.

use estimator::calibration::AccelCalibration;
use estimator::flights::{self, AccelCalibrationMode, Flight, FlightOptions};
use estimator::math::quat_to_wxyz;
use estimator::sensors::SensorProfile;
use std::fmt::Write as _;
use std::process::ExitCode;

const USAGE: &str = "usage: flights_csv DIR SEEDS [PROFILE.toml|-] [simulated|none|CAL.toml]";

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or(USAGE)?;
    let seeds: u64 = args
        .next()
        .ok_or(USAGE)?
        .parse()
        .map_err(|e| format!("SEEDS: {e}"))?;
    let profile = match args.next().as_deref() {
        Some("-") | None => SensorProfile::thesis(),
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
            SensorProfile::from_toml_str(&text, path).map_err(|e| e.to_string())?
        }
    };
    let accel_calibration = match args.next().as_deref() {
        Some("simulated") | None => AccelCalibrationMode::simulated(),
        Some("none") => AccelCalibrationMode::None,
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
            AccelCalibrationMode::Fixed(
                AccelCalibration::from_toml_str(&text, path).map_err(|e| e.to_string())?,
            )
        }
    };
    std::fs::create_dir_all(&dir).map_err(|e| format!("{dir}: {e}"))?;
    let flights_list = [
        Flight::One,
        Flight::Two,
        Flight::Three,
        Flight::SustainedTurn,
        Flight::SustainedClimb,
    ];
    for &scenario in flights::SCENARIOS {
        let disturbances = flights::scenario(scenario).ok_or("unknown scenario")?;
        for flight in flights_list {
            for seed in 1..=seeds {
                let options = FlightOptions {
                    disturbances,
                    accel_calibration: accel_calibration.clone(),
                    ..FlightOptions::default()
                };
                let data = flights::generate_with(flight, seed, &profile, &options)
                    .map_err(|e| format!("{flight} seed {seed}: {e}"))?;
                let mut imu = String::from(
                    "t_s,gyr_x_rad_s,gyr_y_rad_s,gyr_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,mag_x_uT,mag_y_uT,mag_z_uT\n",
                );
                for s in &data.imu {
                    let m = s.mag_ut.unwrap_or_default();
                    let (g, a) = (s.gyro_rad_s, s.accel_m_s2);
                    writeln!(
                        imu,
                        "{},{},{},{},{},{},{},{},{},{}",
                        s.t_us as f64 * 1e-6,
                        g.x,
                        g.y,
                        g.z,
                        a.x,
                        a.y,
                        a.z,
                        m.x,
                        m.y,
                        m.z
                    )
                    .map_err(|e| e.to_string())?;
                }
                let mut truth = String::from("t_s,qw,qx,qy,qz\n");
                for t in &data.truth {
                    let q = quat_to_wxyz(&t.attitude);
                    writeln!(
                        truth,
                        "{},{},{},{},{}",
                        t.t_us as f64 * 1e-6,
                        q[0],
                        q[1],
                        q[2],
                        q[3]
                    )
                    .map_err(|e| e.to_string())?;
                }
                let stem = format!("{dir}/{scenario}__{flight}__{seed}");
                std::fs::write(format!("{stem}.imu.csv"), imu).map_err(|e| e.to_string())?;
                std::fs::write(format!("{stem}.truth.csv"), truth).map_err(|e| e.to_string())?;
            }
        }
    }
    let field = FlightOptions::default().sim.site.mag_ned_ut;
    println!("{}", field.y.atan2(field.x));
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flights_csv: {e}");
            ExitCode::FAILURE
        }
    }
}
