//! Flies the thesis's three flights and writes attitude and gyro-bias figures of a plain
//! gyro dead-reckoning "filter" (a baseline that shows the sensors' errors), to the
//! directory given as the first argument (default `.`).
use estimator::filter::{AttitudeFilter, FilterStatus, ImuSample};
use estimator::flights::{self, EvalOptions, Flight};
use estimator::plot;
use estimator::sensors::SensorProfile;
use nalgebra::UnitQuaternion;

struct DeadReckoning {
    q0: UnitQuaternion<f64>,
    q: UnitQuaternion<f64>,
    last_t_us: Option<u64>,
}

impl AttitudeFilter for DeadReckoning {
    fn name(&self) -> &'static str {
        "gyro only"
    }
    fn update_imu(&mut self, s: &ImuSample) {
        if let Some(t0) = self.last_t_us {
            let dt = s.t_us.saturating_sub(t0) as f64 * 1e-6;
            self.q *= UnitQuaternion::from_scaled_axis(s.gyro_rad_s * dt);
        }
        self.last_t_us = Some(s.t_us);
    }
    fn attitude(&self) -> UnitQuaternion<f64> {
        self.q
    }
    fn status(&self) -> FilterStatus {
        FilterStatus::default()
    }
    fn reset(&mut self) {
        self.q = self.q0;
        self.last_t_us = None;
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| ".".into()));
    std::fs::create_dir_all(&dir)?;
    let profile = SensorProfile::thesis();
    for flight in Flight::THESIS {
        let data = flights::generate(flight, 1, &profile)?;
        let mut f = DeadReckoning {
            q0: data.truth[0].attitude,
            q: data.truth[0].attitude,
            last_t_us: None,
        };
        let (stats, trace) = flights::evaluate_with(&data, &mut f, &EvalOptions::default());
        println!(
            "flight {flight}: RMS error roll/pitch/yaw {:.2?} deg",
            stats.rms_deg
        );
        let title = format!("FLIGHT {flight} - ATTITUDE");
        let path = dir.join(format!("flight{flight}_attitude.png"));
        std::fs::write(
            &path,
            plot::attitude_png(&title, std::slice::from_ref(&trace))?,
        )?;
        let path = dir.join(format!("flight{flight}_gyro_bias.png"));
        std::fs::write(
            &path,
            plot::gyro_bias_png(&format!("FLIGHT {flight} - GYRO BIAS"), &[trace])?,
        )?;
    }
    Ok(())
}
