//! `estimator`: runs the thesis's attitude filters on recorded data.
//!
//! - `estimator list`: the filters by name.
//! - `estimator run --filter NAME --input IMU.csv[.gz] --output OUT.csv[.gz]`: one filter over
//!   a CSV file (formats in `estimator::csv`).
//! - `estimator settings [--preset NAME]`: prints the settings as TOML, to copy and edit.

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
    }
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
