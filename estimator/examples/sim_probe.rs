//! Prints a flight's truth at 1 Hz (a look at what the simulator flies).
use estimator::flights::{self, Flight};
use estimator::sensors::SensorProfile;

fn main() {
    let name = std::env::args().nth(1).unwrap_or_else(|| "1".into());
    let Some(flight) = Flight::from_name(&name) else {
        eprintln!("unknown flight {name}");
        std::process::exit(2);
    };
    let data = match flights::generate(flight, 1, &SensorProfile::thesis()) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    println!("t_s  h_m  V_m_s  roll pitch yaw (deg)  alpha beta (deg)  f_body  elev thr");
    for (k, t) in data.truth.iter().enumerate().step_by(50) {
        let e = t.euler.to_degrees();
        let f = t.specific_force_body_m_s2;
        println!(
            "{:5.1} {:7.2} {:6.2}  {:7.2} {:6.2} {:7.2}  {:6.2} {:6.2}  [{:6.2} {:6.2} {:6.2}]  {:6.3} {:5.3}  acc[{:.2} {:.2} {:.2}]",
            t.t_us as f64 * 1e-6,
            -t.pos_ned_m.z,
            t.air.airspeed_m_s,
            e[0],
            e[1],
            e[2],
            t.air.alpha_rad.to_degrees(),
            t.air.beta_rad.to_degrees(),
            f.x,
            f.y,
            f.z,
            t.command.elevator,
            t.command.throttle,
            data.imu[k].accel_m_s2.x,
            data.imu[k].accel_m_s2.y,
            data.imu[k].accel_m_s2.z,
        );
    }
}
