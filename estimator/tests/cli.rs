//! The `estimator` command: listing, a run that matches the library, gzip in and out, and bad
//! input stopping with the file, the line and the reason.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_estimator"))
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("estimator-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn golden_input() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden_input.csv")
}

fn run(filter: &str, input: &Path, output: &Path) -> Output {
    bin()
        .args(["run", "--filter", filter, "--input"])
        .arg(input)
        .arg("--output")
        .arg(output)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const HEADER: &str = "t_s,gyr_x_rad_s,gyr_y_rad_s,gyr_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2";

#[test]
fn list_names_every_filter() {
    let o = bin().arg("list").output().unwrap();
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    for name in estimator::filters::NAMES {
        assert!(
            text.lines().any(|l| l.starts_with(name)),
            "{name} missing:\n{text}"
        );
    }
}

#[test]
fn run_writes_the_golden_output_plain_and_gzipped() {
    let dir = tmp_dir("run");
    let out = dir.join("out.csv");
    let o = run("mekf7s", &golden_input(), &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let want = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden_mekf7s.csv"),
    )
    .unwrap();
    assert_eq!(std::fs::read_to_string(&out).unwrap(), want);

    // Gzip in, gzip out.
    let gz_in = dir.join("in.csv.gz");
    let mut enc = flate2::write::GzEncoder::new(
        std::fs::File::create(&gz_in).unwrap(),
        flate2::Compression::fast(),
    );
    enc.write_all(std::fs::read(golden_input()).unwrap().as_slice())
        .unwrap();
    enc.finish().unwrap();
    let gz_out = dir.join("out.csv.gz");
    let o = run("mEKF-7s", &gz_in, &gz_out);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut text = String::new();
    std::io::Read::read_to_string(
        &mut flate2::read::GzDecoder::new(std::fs::File::open(&gz_out).unwrap()),
        &mut text,
    )
    .unwrap();
    assert_eq!(text, want);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn six_d_input_without_mag_columns_runs() {
    let dir = tmp_dir("sixd");
    let input = dir.join("in.csv");
    let mut s = format!("{HEADER}\n");
    for i in 0..100 {
        s.push_str(&format!("{},0.001,0,0,0,0,-9.81\n", i as f64 * 0.01));
    }
    std::fs::write(&input, s).unwrap();
    for name in estimator::filters::NAMES {
        let out = dir.join(format!("{name}.csv"));
        let o = run(name, &input, &out);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(text.lines().count(), 101, "{name}: one row per input row");
        assert!(text.starts_with("t_s,qw,qx,qy,qz\n"));
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// Writes `rows` after the header, runs, and returns stderr; asserts failure and no output.
fn failing(name: &str, rows: &str) -> String {
    let dir = tmp_dir(name);
    let input = dir.join("bad.csv");
    std::fs::write(&input, format!("{HEADER}\n{rows}")).unwrap();
    let out = dir.join("out.csv");
    let o = run("ekf7s", &input, &out);
    assert!(!o.status.success(), "{name}: should fail");
    assert!(!out.exists(), "{name}: left a partial output");
    let e = stderr(&o);
    assert!(e.contains("bad.csv:"), "{name}: no file name in {e}");
    std::fs::remove_dir_all(dir).unwrap();
    e
}

#[test]
fn bad_input_stops_with_file_line_and_reason() {
    let ok = "0,0,0,0,0,0,-9.81\n0.01,0,0,0,0,0,-9.81\n";
    let e = failing("malformed", &format!("{ok}0.02,0,zero,0,0,0,-9.81\n"));
    assert!(
        e.contains("bad.csv:4:") && e.contains("gyr_y_rad_s") && e.contains("not a number"),
        "{e}"
    );
    let e = failing("time", &format!("{ok}0.005,0,0,0,0,0,-9.81\n"));
    assert!(e.contains("bad.csv:4:") && e.contains("not after"), "{e}");
    let e = failing("nan", &format!("{ok}0.02,0,0,0,NaN,0,-9.81\n"));
    assert!(
        e.contains("bad.csv:4:") && e.contains("acc_x_m_s2") && e.contains("finite"),
        "{e}"
    );
    let e = failing("short", &format!("{ok}0.02,0,0,0,0,0\n"));
    assert!(
        e.contains("bad.csv:4:") && e.contains("6 cells where the header has 7"),
        "{e}"
    );
    let e = failing("empty-line", &format!("{ok}\n0.03,0,0,0,0,0,-9.81\n"));
    assert!(e.contains("bad.csv:4:"), "{e}");
}

#[test]
fn bad_arguments_are_reported() {
    let dir = tmp_dir("args");
    let o = run("ukf", &golden_input(), &dir.join("o.csv"));
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("unknown filter \"ukf\""),
        "{}",
        stderr(&o)
    );
    let o = run("nlcf", &dir.join("missing.csv"), &dir.join("o.csv"));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("missing.csv"), "{}", stderr(&o));
    let header_only = dir.join("header.csv");
    std::fs::write(&header_only, "t_s,gyr_x_rad_s\n").unwrap();
    let o = run("nlcf", &header_only, &dir.join("o.csv"));
    assert!(
        stderr(&o).contains("header.csv:1:") && stderr(&o).contains("missing column"),
        "{}",
        stderr(&o)
    );
    let o = bin()
        .args(["run", "--filter", "nlcf", "--settings", "nope"])
        .arg("--input")
        .arg(golden_input())
        .arg("--output")
        .arg(dir.join("o.csv"))
        .output()
        .unwrap();
    assert!(
        !o.status.success() && stderr(&o).contains("neither a preset"),
        "{}",
        stderr(&o)
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn settings_round_trip_through_toml() {
    let o = bin()
        .args(["settings", "--preset", "broad"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    let back: estimator::filters::FilterSettings = toml::from_str(&text).unwrap();
    assert_eq!(back, estimator::filters::FilterSettings::broad());
    // A partial file overrides only what it names.
    let part: estimator::filters::FilterSettings =
        toml::from_str("[nlcf]\nk_p_rad_s = 2.0\n").unwrap();
    assert_eq!(part.nlcf.k_p_rad_s, 2.0);
    assert_eq!(
        part.mekf7s,
        estimator::filters::FilterSettings::thesis().mekf7s
    );
}

#[test]
fn flights_take_a_scenario_and_a_flight_list() {
    let o = bin()
        .args([
            "flights",
            "--seeds",
            "1",
            "--scenario",
            "gps-outage",
            "--flights",
            "turn",
            "--filters",
            "robust,mekf7s",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(
        text.lines().any(|l| l.starts_with("turn")),
        "no turn row:\n{text}"
    );
    assert!(text.contains("robust") && text.contains("mekf7s"), "{text}");
    assert!(!text.lines().any(|l| l.starts_with("1 ")), "{text}");
    for (flag, value, want) in [
        ("--scenario", "storm", "unknown scenario \"storm\""),
        ("--flights", "4", "unknown flight \"4\""),
        (
            "--accel-calibration",
            "bogus.toml",
            "neither simulated, none nor an existing file",
        ),
    ] {
        let o = bin()
            .args(["flights", "--seeds", "1", flag, value])
            .output()
            .unwrap();
        assert!(
            !o.status.success() && stderr(&o).contains(want),
            "{}",
            stderr(&o)
        );
    }
}

#[test]
fn calibrate_writes_a_calibration_that_flights_read() {
    let dir = tmp_dir("calibrate");
    let file = dir.join("accel.toml");
    let o = bin()
        .args(["calibrate", "--seed", "2", "--output"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("ellipsoid fit") && err.contains("level tilt"),
        "{err}"
    );
    let text = std::fs::read_to_string(&file).unwrap();
    assert_eq!(String::from_utf8(o.stdout).unwrap(), text);
    let c = estimator::calibration::AccelCalibration::from_toml_str(&text, "accel.toml").unwrap();
    let expect = estimator::calibration::simulate_procedure(
        &estimator::sensors::SensorProfile::thesis(),
        2,
        &estimator::calibration::CalibrationProcedure::default(),
    )
    .unwrap()
    .calibration();
    assert_eq!(c, expect);
    let rms = |mode: &std::ffi::OsStr| {
        let o = bin()
            .args([
                "flights",
                "--seeds",
                "1",
                "--flights",
                "1",
                "--filters",
                "mekf7s",
            ])
            .args(["--settle-s", "10", "--accel-calibration"])
            .arg(mode)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let text = String::from_utf8(o.stdout.clone()).unwrap();
        let rms = text.split("RMS error").nth(1).unwrap().to_owned();
        let roll: f64 = rms
            .lines()
            .find(|l| l.starts_with('1'))
            .and_then(|l| l.split_whitespace().nth(2))
            .and_then(|v| v.parse().ok())
            .unwrap();
        (roll, stderr(&o))
    };
    let (raw, raw_err) = rms(std::ffi::OsStr::new("none"));
    let (stored, stored_err) = rms(file.as_os_str());
    let (simulated, sim_err) = rms(std::ffi::OsStr::new("simulated"));
    assert!(raw_err.contains("raw (not calibrated)"), "{raw_err}");
    assert!(stored_err.contains("fixed calibration"), "{stored_err}");
    assert!(sim_err.contains("simulated procedure"), "{sim_err}");
    // Flight 1 roll: ≈ 2° raw, a few tenths calibrated either way.
    assert!(
        stored < raw / 3.0 && simulated < raw / 3.0,
        "{raw} {stored} {simulated}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn calibrate_fits_a_recorded_head() {
    let dir = tmp_dir("calibrate-input");
    let csv = dir.join("poses.csv");
    // An exact sensor with a 0.2 m/s² x offset and 2 % z scale, in the default procedure's
    // twelve attitudes, then level.
    let scale = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, 1.02));
    let offset = nalgebra::Vector3::new(0.2, 0.0, 0.0);
    let mut text = String::from("pose,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2\n");
    let mut poses = estimator::calibration::CalibrationProcedure::default().poses_deg;
    poses.push([0.0, 0.0]);
    for (k, [r, p]) in poses.iter().enumerate() {
        let f = estimator::math::Euler::from_degrees(*r, *p, 0.0)
            .to_dcm()
            .transpose()
            * nalgebra::Vector3::new(0.0, 0.0, -estimator::math::GRAVITY_M_S2);
        let v = scale * f + offset;
        let label = if k == 12 {
            "level".to_owned()
        } else {
            format!("p{k}")
        };
        for _ in 0..60 {
            text.push_str(&format!("{label},{},{},{}\n", v.x, v.y, v.z));
        }
    }
    std::fs::write(&csv, text).unwrap();
    let o = bin()
        .args(["calibrate", "--input"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("12 poses used"), "{}", stderr(&o));
    let c = estimator::calibration::AccelCalibration::from_toml_str(
        &String::from_utf8(o.stdout).unwrap(),
        "out",
    )
    .unwrap();
    assert!((c.offset() - offset).amax() < 1e-6, "{c:?}");
    assert!((c.matrix3()[(2, 2)] - 1.0 / 1.02).abs() < 1e-6, "{c:?}");
    // A bad line stops it with file and line.
    std::fs::write(
        &csv,
        "pose,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2\nlevel,0,zero,-9.8\n",
    )
    .unwrap();
    let o = bin()
        .args(["calibrate", "--input"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("poses.csv:2: `acc_y_m_s2`"),
        "{}",
        stderr(&o)
    );
    std::fs::remove_dir_all(&dir).ok();
}
