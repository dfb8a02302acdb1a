//! `sensorhead-sim`: the gateway's simulated sensor head as a standalone process, speaking
//! the frame protocol on a serial port, a pseudo-terminal, UDP or TCP.
//!
//! ```text
//! sensorhead-sim --endpoint serial:/dev/pts/7:115200
//! sensorhead-sim --endpoint udp:127.0.0.1:14600 --scenario configs/scenarios/selector.toml
//! sensorhead-sim --endpoint tcp-listen:127.0.0.1:5600
//! ```
//!
//! Logs with `tracing` (`RUST_LOG`, default `info`).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use gateway::head::Scenario;
use gateway::head::sim::{RunOptions, SimHead, run};
use links::transport::{CancellationToken, EndpointConfig, LinkOptions};

/// The simulated sensor head on a real transport.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Where to speak the frame protocol: `serial:PATH:BAUD`, `udp:HOST:PORT`,
    /// `udp-listen:HOST:PORT`, `tcp:HOST:PORT` or `tcp-listen:HOST:PORT`.
    #[arg(long)]
    endpoint: EndpointConfig,
    /// A scenario file (TOML; see the gateway's `head::scenario` docs).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Override the scenario's first flight (`1`, `2`, `3`, `circuit`, `turn`, `climb`,
    /// `parked`).
    #[arg(long)]
    flight: Option<String>,
    /// Override the scenario's sensor noise seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Simulated seconds per second (1 = the head's real 50 Hz).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
}

/// The slowest and fastest `--speed`.
const MIN_SPEED: f64 = 0.001;
const MAX_SPEED: f64 = 1000.0;

#[tokio::main]
async fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let mut scenario = match &args.scenario {
        Some(path) => match Scenario::from_file(path) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("sensorhead-sim: {e}");
                return ExitCode::from(2);
            }
        },
        None => Scenario::default(),
    };
    if let Some(f) = args.flight {
        scenario.flight = f;
        scenario.then = None;
    }
    if let Some(s) = args.seed {
        scenario.seed = s;
    }
    if let Err(e) = scenario.validate() {
        eprintln!("sensorhead-sim: {e}");
        return ExitCode::from(2);
    }
    if let Err(e) = args.endpoint.validate() {
        eprintln!("sensorhead-sim: --endpoint {}: {e}", args.endpoint);
        return ExitCode::from(2);
    }
    if !(MIN_SPEED..=MAX_SPEED).contains(&args.speed) {
        eprintln!(
            "sensorhead-sim: --speed {}: expected {MIN_SPEED} to {MAX_SPEED} simulated seconds per second",
            args.speed
        );
        return ExitCode::from(2);
    }
    let sim = match SimHead::new(&scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("sensorhead-sim: {e}");
            return ExitCode::from(2);
        }
    };
    let shutdown = CancellationToken::new();
    let link = links::transport::spawn(
        args.endpoint.clone(),
        &LinkOptions::default(),
        shutdown.clone(),
    );
    tracing::info!(endpoint = %args.endpoint, flight = %scenario.flight, seed = scenario.seed, "simulated sensor head running");
    if let Some(c) = sim.accel_calibration() {
        // The gateway sees this head as a real one, uncalibrated unless told.
        tracing::info!(
            offset_m_s2 = ?c.offset_m_s2,
            matrix = ?c.matrix,
            "this head's pre-flight accelerometer calibration: put it under [attitude.accel_calibration] in the gateway's configuration (`estimator calibrate --seed {} --output FILE` writes it)",
            scenario.seed
        );
    }
    let stop = shutdown.clone();
    tokio::spawn(async move {
        let _ = tokio::signal::ctrl_c().await;
        tracing::info!("interrupted; stopping");
        stop.cancel();
    });
    run(
        sim,
        link,
        RunOptions { speed: args.speed },
        shutdown,
        None,
        None,
    )
    .await;
    ExitCode::SUCCESS
}
