//! Golden outputs: every filter on a short fixed input (`tests/data/golden_input.csv`, a
//! synthetic 10 s flight at 50 Hz with magnetometer and 5 Hz GPS, sensor noise about the
//! thesis profile's) must reproduce
//! `tests/data/golden_<filter>.csv` to 1e-8, so an accidental change to any filter shows.
//! After an intended change: `UPDATE_GOLDEN=1 cargo test -p estimator --test golden`, then
//! review the diff.

mod common;

use std::path::PathBuf;

use common::{SensorNoise, moving_trajectory};
use estimator::csv::{InputParser, QUAT_HEADER, write_quat_row};
use estimator::filters::{FilterSettings, NAMES, by_name};

fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn updating() -> bool {
    std::env::var_os("UPDATE_GOLDEN").is_some()
}

/// The input file's text, generated from the synthetic trajectory.
fn generate_input() -> String {
    let mut s = String::from(
        "t_s,gyr_x_rad_s,gyr_y_rad_s,gyr_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,mag_x_uT,mag_y_uT,mag_z_uT,gps_speed_m_s,gps_course_rad,gps_alt_m\n",
    );
    for (imu, gps, _) in moving_trajectory(50.0, 10.0, &SensorNoise::THESIS, 11) {
        let m = imu.mag_ut.unwrap();
        let g = gps
            .map(|g| {
                format!(
                    "{},{},{}",
                    g.speed_over_ground_m_s, g.course_rad, g.alt_msl_m
                )
            })
            .unwrap_or_else(|| ",,".into());
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{g}\n",
            imu.t_us as f64 * 1e-6,
            imu.gyro_rad_s.x,
            imu.gyro_rad_s.y,
            imu.gyro_rad_s.z,
            imu.accel_m_s2.x,
            imu.accel_m_s2.y,
            imu.accel_m_s2.z,
            m.x,
            m.y,
            m.z
        ));
    }
    s
}

/// Runs `name` over the CSV text the way `estimator run` does.
pub fn run_filter(name: &str, input: &str) -> String {
    let mut lines = input.lines();
    let mut parser = InputParser::from_header(lines.next().unwrap()).unwrap();
    let mut f = by_name(name, &FilterSettings::thesis()).unwrap();
    let mut out = format!("{QUAT_HEADER}\n");
    for (i, line) in lines.enumerate() {
        let row = parser.parse(i + 2, line).unwrap();
        if let Some(g) = &row.gps {
            f.update_gps(g);
        }
        f.update_imu(&row.imu);
        write_quat_row(&mut out, row.t_s, &f.attitude());
    }
    out
}

fn parse_rows(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect()
}

#[test]
fn filters_reproduce_their_golden_outputs() {
    let input_path = data_dir().join("golden_input.csv");
    if updating() {
        std::fs::write(&input_path, generate_input()).unwrap();
    }
    let input = std::fs::read_to_string(&input_path).expect("golden input");
    for name in NAMES {
        let path = data_dir().join(format!("golden_{name}.csv"));
        let got = run_filter(name, &input);
        if updating() {
            std::fs::write(&path, &got).unwrap();
            continue;
        }
        let want =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let (g, w) = (parse_rows(&got), parse_rows(&want));
        assert_eq!(g.len(), w.len(), "{name}: row count");
        for (i, (a, b)) in g.iter().zip(&w).enumerate() {
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() <= 1e-8,
                    "{name}: row {} differs: {a:?} vs {b:?}",
                    i + 2
                );
            }
        }
    }
}

#[test]
fn golden_input_is_a_real_flight_the_filters_track() {
    // The golden outputs are only worth guarding if they are good: after 1 s of settling the
    // GPS-compensated filters track the synthetic truth within 2°, the others (which see the
    // ±0.8 m/s² speed changes as tilt) within 10°.
    let truth = moving_trajectory(50.0, 10.0, &SensorNoise::THESIS, 11);
    let input = std::fs::read_to_string(data_dir().join("golden_input.csv")).unwrap();
    for name in NAMES {
        let rows = parse_rows(&run_filter(name, &input));
        let mut worst: f64 = 0.0;
        for (row, (_, _, q_true)) in rows.iter().zip(&truth).skip(50) {
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                row[1], row[2], row[3], row[4],
            ));
            worst = worst.max(q.angle_to(q_true).to_degrees());
        }
        let bound = if name.starts_with("mekf") { 2.0 } else { 10.0 };
        assert!(
            worst < bound,
            "{name}: worst error {worst:.2}° on the golden input"
        );
    }
}
