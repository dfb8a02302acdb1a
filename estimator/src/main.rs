//! `estimator`: runs the thesis's attitude filters on recorded data.
//!
//! - `estimator list`: the filters by name.
//! - `estimator run --filter NAME --input IMU.csv[.gz] --output OUT.csv[.gz]`: one filter over
//!   a CSV file (formats in `estimator::csv`).
//! - `estimator settings [--preset NAME]`: prints the settings as TOML, to copy and edit.
//! - `estimator flights [--seeds N] [--json FILE] [--plots DIR]`: every filter on the thesis's
//!   three simulated flights, mean and RMS error tables in the layout of Tables 4.7 / 4.8.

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
    }
}

fn flights_cmd(args: &FlightsArgs) -> Result<()> {
    use estimator::flights::{self, EvalOptions, Flight, FlightOptions, Metric};
    use estimator::sensors::SensorProfile;

    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let mut settings = load_settings(&args.settings)?;
    // The filters know the site's declination, as an AHRS is told where it flies; the
    // simulated truth is referred to true north.
    let options = FlightOptions::default();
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
    let profile = match &args.profile {
        None => SensorProfile::thesis(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading profile {}", path.display()))?;
            SensorProfile::from_toml_str(&text, &path.display().to_string())?
        }
    };
    let names: Vec<&str> = if args.filters.is_empty() {
        filters::NAMES.to_vec()
    } else {
        args.filters.iter().map(String::as_str).collect()
    };
    let mut filters = names
        .iter()
        .map(|n| filters::by_name(n, &settings))
        .collect::<Result<Vec<_>, _>>()?;
    let seeds: Vec<u64> = (1..=args.seeds).collect();
    let total = (Flight::THESIS.len() * seeds.len() * filters.len()) as u64;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} flights {bar:30} {pos}/{len} runs, {elapsed} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let report = flights::run_filters(
        &Flight::THESIS,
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
