//! `gateway`: the MAVLink companion gateway for the sensor head.
//!
//! ```text
//! gateway                     embedded simulated head, UDP to 127.0.0.1:14550, TCP 127.0.0.1:5760
//! gateway --config FILE       configs/*.toml
//! gateway --scenario FILE     script the simulated head
//! gateway --list-ports        serial ports present
//! ```

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use gateway::config::Config;
use links::transport::CancellationToken;

/// The MAVLink companion gateway for the sensor head.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Configuration file (TOML, see configs/); without it the built-in defaults
    /// (= configs/sim.toml) are used.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Scenario file scripting the simulated head (implies the simulated head).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// List the serial ports present and exit.
    #[arg(long)]
    list_ports: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.list_ports {
        let ports = links::transport::ports::available_ports();
        if ports.is_empty() {
            println!("no serial ports found");
        }
        for p in ports {
            println!("{p}");
        }
        return Ok(());
    }
    let mut config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    if let Some(path) = &args.scenario {
        config.head = gateway::config::head_with_scenario(&config.head, path)?;
    }
    init_tracing(&config.logging.level)?;

    // One thread does it all: every task is small and never blocks (SPI transfers run on
    // the blocking pool), and a single thread saves the cross-thread wake-ups that cost
    // more CPU than the work itself at 50 Hz (measured with gateway-bench resources).
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")?;
    runtime.block_on(async move {
        let endpoints = gateway::router::endpoints::bind(&config.mavlink.endpoints).await?;
        for (cfg, bound) in config.mavlink.endpoints.iter().zip(&endpoints) {
            match bound.local_addr() {
                Some(addr) => tracing::info!(endpoint = %cfg, %addr, "bound"),
                None => tracing::info!(endpoint = %cfg, "configured"),
            }
        }
        let shutdown = CancellationToken::new();
        let signal = shutdown.clone();
        tokio::spawn(async move {
            wait_for_signal().await;
            tracing::info!("signal received");
            signal.cancel();
        });
        gateway::app::run(config, endpoints, shutdown).await?;
        anyhow::Ok(())
    })
}

/// Ctrl-C or SIGTERM.
async fn wait_for_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let mut term = match signal(SignalKind::terminate()) {
            Ok(s) => s,
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
                return;
            }
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

fn init_tracing(default_level: &str) -> anyhow::Result<()> {
    use tracing_subscriber::EnvFilter;
    let filter = match std::env::var("RUST_LOG") {
        Ok(v) if !v.is_empty() => {
            EnvFilter::try_new(&v).with_context(|| format!("RUST_LOG={v}"))?
        }
        _ => EnvFilter::try_new(default_level)
            .with_context(|| format!("logging.level = {default_level:?}"))?,
    };
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    Ok(())
}
