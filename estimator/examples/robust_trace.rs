//! One simulated flight through the robust filter, printed at 1 Hz: time, error per angle
//! (degrees), the estimated accelerometer bias (m/s²) and the truth's roll, pitch and yaw, for
//! looking at where an error comes from.
//!
//! ```text
//! cargo run -p estimator --release --example robust_trace -- FLIGHT [SEED [SCENARIO [PROFILE.toml]]]
//! ```
//! FLIGHT as `estimator flights --flights` (1, 2, 3, turn, climb, circuit); SCENARIO one of
//! `estimator::flights::SCENARIOS`. The filter is `RobustConfig::thesis_head()`
//! with the fields of `$ROBUST_TOML` replaced.

use estimator::flights::{self, EvalOptions, Flight, FlightOptions};
use estimator::robust::{RobustConfig, RobustFilter};
use estimator::sensors::SensorProfile;
use std::process::ExitCode;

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
    let mut args = std::env::args().skip(1);
    let flight_name = args
        .next()
        .ok_or("usage: robust_trace FLIGHT [SEED [SCENARIO]]")?;
    let flight = Flight::ALL
        .iter()
        .copied()
        .find(|f| f.to_string() == flight_name)
        .ok_or_else(|| format!("unknown flight {flight_name}"))?;
    let seed: u64 = match args.next() {
        Some(s) => s.parse().map_err(|e| format!("SEED: {e}"))?,
        None => 1,
    };
    let scenario = args.next().unwrap_or_else(|| "clean".into());
    let disturbances =
        flights::scenario(&scenario).ok_or_else(|| format!("unknown scenario {scenario}"))?;
    let options = FlightOptions {
        disturbances,
        ..FlightOptions::default()
    };
    let profile = match args.next() {
        Some(path) => {
            let text = std::fs::read_to_string(&path).map_err(|e| format!("{path}: {e}"))?;
            SensorProfile::from_toml_str(&text, &path).map_err(|e| e.to_string())?
        }
        None => SensorProfile::thesis(),
    };
    let data =
        flights::generate_with(flight, seed, &profile, &options).map_err(|e| e.to_string())?;
    let mut filter = RobustFilter::new(config_from_env()?).map_err(|e| e.to_string())?;
    let (stats, trace) =
        flights::evaluate_with(&data, &mut filter, &EvalOptions { settle_s: 10.0 });
    println!("t_s err_roll err_pitch err_yaw roll pitch yaw");
    for k in (0..trace.t_s.len()).step_by(50) {
        let e: Vec<f64> = (0..3)
            .map(|i| {
                let d = trace.est_deg[k][i] - trace.true_deg[k][i];
                (d + 180.0).rem_euclid(360.0) - 180.0
            })
            .collect();
        println!(
            "{:5.1} {:6.2} {:6.2} {:6.2} {:7.1} {:6.1} {:7.1}",
            trace.t_s[k],
            e[0],
            e[1],
            e[2],
            trace.true_deg[k][0],
            trace.true_deg[k][1],
            trace.true_deg[k][2]
        );
    }
    println!(
        "RMS {:?}  accel bias estimate {:?}",
        stats.rms_deg,
        filter.accel_bias_m_s2()
    );
    let nis = filter.nis();
    for (name, n) in [
        ("heading", nis.heading),
        ("dip", nis.dip),
        ("gps velocity", nis.gps_velocity),
        ("coordinated flight", nis.coordinated),
    ] {
        println!("NIS {name}: {:?} over {} updates", n.mean(), n.count);
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("robust_trace: {e}");
            ExitCode::FAILURE
        }
    }
}
