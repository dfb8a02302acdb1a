//! `estimator`: runs the thesis's attitude filters on recorded data.
//!
//! - `estimator list`: the filters by name.
//! - `estimator run --filter NAME --input IMU.csv[.gz] --output OUT.csv[.gz]`: one filter over
//!   a CSV file (formats in `estimator::csv`).
//! - `estimator settings [--preset NAME]`: prints the settings as TOML, to copy and edit.
//! - `estimator flights [--seeds N] [--json FILE] [--plots DIR]`: every filter on the thesis's
//!   three simulated flights, mean and RMS error tables in the layout of Tables 4.7 / 4.8
//!   (`--flights 1,2,3,turn,climb` for others, `--scenario vibration|magnet|gps-outage` for
//!   the disturbances of `estimator::flights::scenario`, `--accel-calibration
//!   simulated|none|FILE.toml` for the accelerometer: calibrated by the simulated pre-flight
//!   procedure per seed (default), raw, or a stored calibration).
//! - `estimator calibrate [--seed N] [--profile P.toml] [--output FILE.toml]`: the simulated
//!   pre-flight accelerometer calibration, its report, and the calibration as TOML;
//!   `--input POSES.csv` fits a real head's recorded poses instead.

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use clap::{Parser, Subcommand};
use estimator::csv::{InputParser, QUAT_HEADER, write_quat_row};
use estimator::filters::{self, FilterSettings};

#[derive(Parser)]
#[command(
    name = "estimator",
    version,
    about = "The sensor head's attitude filters on recorded data"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Lists the filters by name.
    List,
    /// Runs one filter over an IMU CSV file and writes its attitude, one row per input row.
    Run(RunArgs),
    /// Prints the settings of a preset as TOML (a starting point for --settings FILE).
    Settings {
        /// Preset to print: thesis or broad.
        #[arg(long, default_value = "thesis")]
        preset: String,
    },
    /// Runs every filter on the thesis's three simulated flights over N seeds and prints the
    /// mean and RMS error tables (layout of Tables 4.7 and 4.8, mean ± std over the seeds).
    Flights(FlightsArgs),
    /// Simulates the pre-flight accelerometer calibration (12 static poses and a level trim)
    /// with the sensor profile, prints what it achieved and the calibration as TOML.
    Calibrate(CalibrateArgs),
}

#[derive(clap::Args)]
struct CalibrateArgs {
    /// Seed of the calibration's sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Sensor profile TOML (default: the thesis's).
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Write the calibration here (TOML, for `estimator flights --accel-calibration FILE`).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Fit a recording of a real head instead of simulating one: CSV with columns `pose`
    /// (orientation label; `level` for the level-trim samples) and `acc_x_m_s2`, `acc_y_m_s2`,
    /// `acc_z_m_s2` (raw readings).
    #[arg(long)]
    input: Option<PathBuf>,
    /// Pitch of the level reference of a recording, degrees (an aircraft on its wheels).
    #[arg(long, default_value_t = 0.0)]
    level_pitch_deg: f64,
}

#[derive(clap::Args)]
struct FlightsArgs {
    /// Number of seeds (sensor-noise realisations); seeds 1..=N.
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// Also write the tables as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write PNG figures (attitude per flight, gyro bias per flight) of the first seed here.
    #[arg(long)]
    plots: Option<PathBuf>,
    /// Filter settings: a preset name (thesis, broad) or a TOML file.
    #[arg(long, default_value = "thesis")]
    settings: String,
    /// Sensor profile TOML (default: the thesis's, Tables 4.1–4.4).
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Errors before this time are not counted, s (the filters still run).
    #[arg(long, default_value_t = 0.0)]
    settle_s: f64,
    /// Only these filters (comma-separated names; default all).
    #[arg(long, value_delimiter = ',')]
    filters: Vec<String>,
    /// Disturbance scenario: clean, vibration, magnet or gps-outage.
    #[arg(long, default_value = "clean")]
    scenario: String,
    /// Flights to fly (comma-separated: 1, 2, 3, circuit, turn, climb; default the thesis's
    /// three).
    #[arg(long, value_delimiter = ',')]
    flights: Vec<String>,
    /// Accelerometer calibration the filters' samples get: `simulated` (the simulated
    /// pre-flight procedure, once per seed, on its own noise stream: a user who calibrates
    /// before flying), `none` (raw readings: the profile's full bias and scale errors), or a
    /// calibration TOML file (`estimator calibrate --output`).
    #[arg(long, default_value = "simulated")]
    accel_calibration: String,
}

#[derive(clap::Args)]
struct RunArgs {
    /// Filter name (see `estimator list`).
    #[arg(long)]
    filter: String,
    /// Input CSV, optionally gzip-compressed (.gz).
    #[arg(long)]
    input: PathBuf,
    /// Output CSV `t_s,qw,qx,qy,qz` (body → NED); gzip-compressed when it ends in .gz.
    #[arg(long)]
    output: PathBuf,
    /// Settings: a preset name (thesis, broad) or a TOML file.
    #[arg(long, default_value = "thesis")]
    settings: String,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::List => {
            for name in filters::NAMES {
                println!("{name:14} {}", filters::describe(name).unwrap_or(""));
            }
            Ok(())
        }
        Command::Run(args) => run(&args),
        Command::Settings { preset } => {
            let s = FilterSettings::preset(&preset).ok_or_else(|| {
                anyhow!(
                    "unknown preset {preset:?}; presets: {}",
                    FilterSettings::PRESETS.join(", ")
                )
            })?;
            print!("{}", toml::to_string_pretty(&s)?);
            Ok(())
        }
        Command::Flights(args) => flights_cmd(&args),
        Command::Calibrate(args) => calibrate_cmd(&args),
    }
}

fn load_profile(path: Option<&Path>) -> Result<estimator::sensors::SensorProfile> {
    use estimator::sensors::SensorProfile;
    Ok(match path {
        None => SensorProfile::thesis(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading profile {}", path.display()))?;
            SensorProfile::from_toml_str(&text, &path.display().to_string())?
        }
    })
}

/// `simulated`, `none` or a calibration file.
fn accel_calibration_mode(spec: &str) -> Result<estimator::flights::AccelCalibrationMode> {
    use estimator::calibration::AccelCalibration;
    use estimator::flights::AccelCalibrationMode;
    Ok(match spec {
        "simulated" => AccelCalibrationMode::simulated(),
        "none" => AccelCalibrationMode::None,
        path => {
            let path = Path::new(path);
            if !path.exists() {
                bail!("--accel-calibration {spec:?}: neither simulated, none nor an existing file");
            }
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading calibration {}", path.display()))?;
            AccelCalibrationMode::Fixed(AccelCalibration::from_toml_str(
                &text,
                &path.display().to_string(),
            )?)
        }
    })
}

/// The fit's and the trim's figures, on stderr (`rejected` lists the poses left out).
fn print_fit_and_trim(
    fit: &estimator::calibration::EllipsoidFit,
    trim: &estimator::calibration::LevelTrim,
    rejected: impl Fn(&estimator::calibration::EllipsoidFit),
) {
    let mg = 1e-3 * estimator::math::GRAVITY_M_S2;
    eprintln!(
        "ellipsoid fit ({:?}): {} poses used, {} rejected, residual RMS {:.2} mg (max {:.2} mg), condition {:.1}, {} iterations",
        fit.model,
        fit.used.len(),
        fit.rejected.len(),
        fit.residual_rms_m_s2 / mg,
        fit.residual_max_m_s2 / mg,
        fit.condition,
        fit.iterations
    );
    rejected(fit);
    eprintln!(
        "level trim: removed roll {:.3}°, pitch {:.3}° ({} samples)",
        trim.roll_rad.to_degrees(),
        trim.pitch_rad.to_degrees(),
        trim.samples
    );
}

fn print_calibration(c: &estimator::calibration::SimulatedCalibration) {
    print_fit_and_trim(&c.report.fit, &c.report.trim, |_| {});
    for (label, r) in [
        ("calibrated", &c.residual),
        ("uncalibrated", &c.uncalibrated),
    ] {
        eprintln!(
            "{label:>12}: bias [{:.2}, {:.2}, {:.2}] mg, matrix error ≤ {:.2} %, level error [{:.2}, {:.2}, {:.2}] mg, level tilt {:.3}°, worst tilt |roll| ≤ 60° |pitch| ≤ 30° {:.3}°",
            r.bias_mg[0],
            r.bias_mg[1],
            r.bias_mg[2],
            r.matrix_error_pct,
            r.level_error_mg[0],
            r.level_error_mg[1],
            r.level_error_mg[2],
            r.level_tilt_deg,
            r.envelope_tilt_deg
        );
    }
}

fn calibrate_recording(args: &CalibrateArgs, path: &Path) -> Result<()> {
    use estimator::calibration::{self, FitOptions, LevelReference};
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let rec = calibration::parse_pose_csv(&text).map_err(|e| match e {
        calibration::CalibrationError::Csv { line, reason } => {
            anyhow!("{}:{line}: {reason}", path.display())
        }
        e => anyhow!("{}: {e}", path.display()),
    })?;
    let reference = LevelReference {
        roll_rad: 0.0,
        pitch_rad: args.level_pitch_deg.to_radians(),
    };
    let report = calibration::calibrate(
        &rec.pose_slices(),
        &rec.level,
        reference,
        &FitOptions::default(),
    )
    .with_context(|| format!("calibrating from {}", path.display()))?;
    print_fit_and_trim(&report.fit, &report.trim, |fit| {
        for r in &fit.rejected {
            eprintln!("  rejected pose {:?}: {:?}", rec.labels[r.pose], r.reason);
        }
    });
    let text = report.calibration.to_toml_string();
    print!("{text}");
    if let Some(out) = &args.output {
        std::fs::write(out, &text).with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}

fn calibrate_cmd(args: &CalibrateArgs) -> Result<()> {
    use estimator::calibration::{CalibrationProcedure, simulate_procedure};
    if let Some(path) = &args.input {
        return calibrate_recording(args, path);
    }
    let profile = load_profile(args.profile.as_deref())?;
    let procedure = CalibrationProcedure::default();
    let c = simulate_procedure(&profile, args.seed, &procedure)?;
    eprintln!(
        "simulated accelerometer calibration, seed {}: {} poses of {} s, level {} s",
        args.seed,
        procedure.poses_deg.len(),
        procedure.pose_s,
        procedure.level_s
    );
    print_calibration(&c);
    let text = c.calibration().to_toml_string();
    print!("{text}");
    if let Some(path) = &args.output {
        std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn flights_cmd(args: &FlightsArgs) -> Result<()> {
    use estimator::flights::{self, EvalOptions, Flight, FlightOptions, Metric};

    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let mut settings = load_settings(&args.settings)?;
    // The filters know the site's declination, as an AHRS is told where it flies; the
    // simulated truth is referred to true north.
    let disturbances = flights::scenario(&args.scenario).ok_or_else(|| {
        anyhow!(
            "unknown scenario {:?}; scenarios: {}",
            args.scenario,
            flights::SCENARIOS.join(", ")
        )
    })?;
    let flight_list: Vec<Flight> = if args.flights.is_empty() {
        Flight::THESIS.to_vec()
    } else {
        args.flights
            .iter()
            .map(|n| {
                Flight::from_name(n).ok_or_else(|| {
                    anyhow!(
                        "unknown flight {n:?}; flights: {}",
                        Flight::ALL.map(Flight::name).join(", ")
                    )
                })
            })
            .collect::<Result<_>>()?
    };
    let options = FlightOptions {
        disturbances,
        accel_calibration: accel_calibration_mode(&args.accel_calibration)?,
        ..FlightOptions::default()
    };
    let field = options.sim.site.mag_ned_ut;
    let declination_rad = field.y.atan2(field.x);
    settings.set_declination(declination_rad);
    eprintln!(
        "magnetic declination {:.2}° (site field N {:.2}, E {:.2}, D {:.2} µT)",
        declination_rad.to_degrees(),
        field.x,
        field.y,
        field.z
    );
    let profile = load_profile(args.profile.as_deref())?;
    let seeds: Vec<u64> = (1..=args.seeds).collect();
    describe_accel(&options.accel_calibration, &profile, &seeds)?;
    let names: Vec<&str> = if args.filters.is_empty() {
        filters::NAMES.to_vec()
    } else {
        args.filters.iter().map(String::as_str).collect()
    };
    let mut filters = names
        .iter()
        .map(|n| filters::by_name(n, &settings))
        .collect::<Result<Vec<_>, _>>()?;
    let total = (flight_list.len() * seeds.len() * filters.len()) as u64;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} flights {bar:30} {pos}/{len} runs, {elapsed} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let report = flights::run_filters(
        &flight_list,
        &seeds,
        &profile,
        &options,
        &EvalOptions {
            settle_s: args.settle_s,
        },
        &mut filters,
        &mut |p| bar.set_position(p.done as u64),
    )?;
    bar.finish_and_clear();
    println!("{}", report.table.format(Metric::Mean));
    println!("{}", report.table.format(Metric::Rms));
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&report.table)?;
        std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(dir) = &args.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (flight, traces) in report.table.flights.iter().zip(&report.traces) {
            let png =
                estimator::plot::attitude_png(&format!("FLIGHT {flight} - ATTITUDE"), traces)?;
            let path = dir.join(format!("flight{flight}_attitude.png"));
            std::fs::write(&path, png).with_context(|| format!("writing {}", path.display()))?;
            // Biases only of the filters that estimate them.
            let biased: Vec<_> = traces
                .iter()
                .filter(|t| t.filter != "mekf4s")
                .cloned()
                .collect();
            if !biased.is_empty() {
                let png = estimator::plot::gyro_bias_png(
                    &format!("FLIGHT {flight} - GYRO BIAS"),
                    &biased,
                )?;
                let path = dir.join(format!("flight{flight}_gyro_bias.png"));
                std::fs::write(&path, png)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
        }
        eprintln!("figures in {}", dir.display());
    }
    Ok(())
}

/// One stderr line on what the filters' accelerometer samples are.
fn describe_accel(
    mode: &estimator::flights::AccelCalibrationMode,
    profile: &estimator::sensors::SensorProfile,
    seeds: &[u64],
) -> Result<()> {
    use estimator::calibration::{AccelCalibration, CalibrationResidual, simulate_procedure};
    use estimator::flights::AccelCalibrationMode;
    match mode {
        AccelCalibrationMode::None => {
            let r = CalibrationResidual::of_profile(&AccelCalibration::IDENTITY, profile);
            eprintln!(
                "accelerometer: raw (not calibrated): level tilt {:.2}° from the profile's bias and scale",
                r.level_tilt_deg
            );
        }
        AccelCalibrationMode::Fixed(c) => {
            let r = CalibrationResidual::of_profile(c, profile);
            eprintln!(
                "accelerometer: fixed calibration: residual level tilt {:.3}° against the profile",
                r.level_tilt_deg
            );
        }
        AccelCalibrationMode::Simulated(procedure) => {
            let mut tilt = Vec::with_capacity(seeds.len());
            let mut bias = Vec::with_capacity(seeds.len());
            for &seed in seeds {
                let c = simulate_procedure(profile, seed, procedure)?;
                tilt.push(c.residual.level_tilt_deg);
                bias.push(nalgebra::Vector3::from(c.residual.level_error_mg).norm());
            }
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
            eprintln!(
                "accelerometer: calibrated before each flight by the simulated procedure ({} poses, level trim; own noise per seed): residual level error {:.2} mg mean ({:.2} max), level tilt {:.3}° mean ({:.3}° max) over {} seed(s)",
                procedure.poses_deg.len(),
                mean(&bias),
                max(&bias),
                mean(&tilt),
                max(&tilt),
                seeds.len()
            );
        }
    }
    Ok(())
}

/// A preset name or a TOML file.
fn load_settings(spec: &str) -> Result<FilterSettings> {
    if let Some(s) = FilterSettings::preset(spec) {
        return Ok(s);
    }
    let path = Path::new(spec);
    if !path.exists() {
        bail!(
            "--settings {spec:?}: neither a preset ({}) nor an existing file",
            FilterSettings::PRESETS.join(", ")
        );
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading settings {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("settings file {}", path.display()))
}

fn open_input(path: &Path) -> Result<Box<dyn BufRead>> {
    let mut file = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut magic = [0u8; 2];
    let n = file.read(&mut magic)?;
    drop(file);
    let file = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    Ok(if n == 2 && magic == [0x1f, 0x8b] {
        Box::new(BufReader::new(flate2::read::MultiGzDecoder::new(file)))
    } else {
        Box::new(BufReader::new(file))
    })
}

fn run(args: &RunArgs) -> Result<()> {
    let settings = load_settings(&args.settings)?;
    let mut filter = filters::by_name(&args.filter, &settings)?;
    let input = &args.input;
    let mut lines = open_input(input)?.lines();
    let header = match lines.next() {
        Some(h) => h.with_context(|| format!("{}:1: reading", input.display()))?,
        None => bail!("{}:1: empty file: no header line", input.display()),
    };
    let mut parser = InputParser::from_header(&header)
        .map_err(|e| anyhow!("{}:{}: {}", input.display(), e.line, e.kind))?;

    let out_file = File::create(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    let mut out: Box<dyn Write> = if args.output.extension().is_some_and(|e| e == "gz") {
        Box::new(BufWriter::new(flate2::write::GzEncoder::new(
            out_file,
            flate2::Compression::default(),
        )))
    } else {
        Box::new(BufWriter::new(out_file))
    };
    let result = (|| -> Result<usize> {
        writeln!(out, "{QUAT_HEADER}")?;
        let mut row_text = String::with_capacity(96);
        let mut rows = 0usize;
        for (i, line) in lines.enumerate() {
            let line_no = i + 2;
            let line = line.with_context(|| format!("{}:{line_no}: reading", input.display()))?;
            let row = parser
                .parse(line_no, &line)
                .map_err(|e| anyhow!("{}:{}: {}", input.display(), e.line, e.kind))?;
            if let Some(gps) = &row.gps {
                filter.update_gps(gps);
            }
            filter.update_imu(&row.imu);
            row_text.clear();
            write_quat_row(&mut row_text, row.t_s, &filter.attitude());
            out.write_all(row_text.as_bytes())?;
            rows += 1;
        }
        out.flush()?;
        Ok(rows)
    })();
    drop(out);
    match result {
        Ok(rows) => {
            let st = filter.status();
            eprintln!(
                "{}: {rows} rows -> {} (initialised {}, healthy {})",
                filter.name(),
                args.output.display(),
                st.initialised,
                st.healthy
            );
            Ok(())
        }
        Err(e) => {
            // Leave no half-written output behind.
            let _ = std::fs::remove_file(&args.output);
            Err(e)
        }
    }
}
