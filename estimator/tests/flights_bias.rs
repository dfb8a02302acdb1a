//! On the thesis's Flight 1 (straight and level, the flight meant to test bias convergence)
//! the bias-estimating filters recover the simulated gyro bias (Table 4.4's −2.835, 4.345,
//! −0.728 °/s plus the profile's slow coloured part) to within 0.05 °/s per axis, averaged over
//! the last 20 s.

use estimator::filters::{FilterSettings, by_name};
use estimator::flights::{self, EvalOptions, Flight, FlightOptions};
use estimator::sensors::SensorProfile;

#[test]
fn bias_estimating_filters_recover_the_gyro_bias_on_flight_1() {
    let field = FlightOptions::default().sim.site.mag_ned_ut;
    let mut settings = FilterSettings::thesis();
    settings.set_declination(field.y.atan2(field.x));
    for seed in [1, 2] {
        let data = flights::generate(Flight::One, seed, &SensorProfile::thesis()).unwrap();
        // The bias is far from zero, so recovering it is not an accident of initialisation.
        let b0 = data.true_gyro_bias_rad_s[0].map(f64::to_degrees);
        assert!(b0.abs().max() > 4.0, "true bias {b0:?}");
        // `mekf7s-tuned` is left out: Fig. 5.14's bias noise makes its estimate wander by design.
        for name in ["nlcf", "ekf7s", "mekf7s"] {
            let mut f = by_name(name, &settings).unwrap();
            let (_, trace) = flights::evaluate_with(&data, f.as_mut(), &EvalOptions::default());
            let last: Vec<usize> = (0..trace.t_s.len())
                .filter(|&i| trace.t_s[i] >= trace.t_s.last().unwrap() - 20.0)
                .collect();
            for axis in 0..3 {
                let err = last
                    .iter()
                    .map(|&i| trace.est_bias_dps[i][axis] - trace.true_bias_dps[i][axis])
                    .sum::<f64>()
                    / last.len() as f64;
                assert!(
                    err.abs() < 0.05,
                    "{name}, seed {seed}, axis {axis}: bias error {err:.4} °/s"
                );
            }
        }
    }
}
