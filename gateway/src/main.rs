//! `gateway`: the MAVLink companion gateway for the sensor head.
//!
//! ```text
//! gateway                     embedded simulated head, UDP to 127.0.0.1:14550, TCP 127.0.0.1:5760
//! gateway --config FILE       configs/*.toml
//! gateway --scenario FILE     script the simulated head
//! gateway --list-ports        serial ports present
//! gateway [--config FILE] [--scenario FILE] check
//!                             read everything start-up reads, open nothing, say what is wrong
//! gateway replay FILE --to udp:HOST:PORT [--speed X] [--source-system N]
//!                             play a tlog to an endpoint (X: 1 = as recorded, 0 = flat out)
//! ```

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use gateway::config::Config;
use gateway::tlog;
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
    /// Something else than running the gateway.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Check the configuration (with --config / --scenario) as start-up does: the file, the
    /// parameter and mission files, the signing key, the scenario; opens no port and exits
    /// 0 if the gateway would start, 1 naming the first problem if not.
    Check,
    /// Play a tlog (the gateway's or any other) to an endpoint, one UDP datagram per packet.
    Replay {
        /// The tlog file.
        file: PathBuf,
        /// Where to send: udp:HOST:PORT.
        #[arg(long, value_name = "udp:HOST:PORT")]
        to: String,
        /// Time factor: 1 = as recorded, 10 = ten times faster, 0 = as fast as possible.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Only packets from this MAVLink system (e.g. 1 = the vehicle's side of the log).
        #[arg(long, value_name = "N")]
        source_system: Option<u8>,
    },
}

fn replay(
    file: &std::path::Path,
    to: &str,
    speed: f64,
    source_system: Option<u8>,
) -> anyhow::Result<()> {
    let target = tlog::ReplayTarget::parse(to)?;
    let options = tlog::ReplayOptions {
        speed,
        source_system,
    };
    let stats = tlog::replay(file, target, &options)?;
    if let Some(offset) = stats.truncated_at {
        eprintln!(
            "note: {} ends inside a record at byte {offset} (cut short); stopped there",
            file.display()
        );
    }
    println!(
        "replayed {} packets ({:.1} s recorded, {} skipped) from {} to {to}",
        stats.packets,
        stats.recorded_us as f64 / 1e6,
        stats.skipped,
        file.display()
    );
    Ok(())
}

/// `gateway check`: what start-up reads, read the same way; devices not present now are
/// noted (the gateway waits for them), and what it would open is listed.
fn check(config: &Config) -> anyhow::Result<()> {
    use gateway::head::HeadConfig;
    use links::transport::EndpointConfig;
    let vehicle =
        gateway::vehicle::Vehicle::with_selector(config.vehicle.clone(), config.selector.clone())?;
    let offsets = gateway::vehicle::params::sensor_offsets(vehicle.params());
    println!(
        "calibration: {}",
        gateway::vehicle::calibration::describe(&offsets)
    );
    println!("geofence: {}", vehicle.fence_description());
    let has_key = match config.mavlink.signing.files() {
        Some(files) => gateway::router::Signer::load(files.clone())?.has_key(),
        None => false,
    };
    match (&config.mavlink.signing.key_file, has_key) {
        (Some(path), true) => println!("signing: key from {}", path.display()),
        (Some(path), false) => println!(
            "signing: no key yet ({} absent): nothing is signed or checked until one is installed",
            path.display()
        ),
        (None, _) => println!("signing: no key: nothing is signed or checked"),
    }
    gateway::head::check(&config.head, &config.attitude)?;
    let mut devices = Vec::new();
    match &config.head {
        HeadConfig::Sim(_) => {
            println!("head: the embedded simulated head");
        }
        HeadConfig::Link(link) => {
            println!("head: {link}");
            if let EndpointConfig::Serial(c) = link {
                devices.push(c.path.clone());
            }
            if let EndpointConfig::Spi(c) = link {
                devices.push(c.path.clone());
            }
        }
    }
    println!(
        "attitude: {} ({:?})",
        config.attitude.filter, config.attitude.source
    );
    for ep in &config.mavlink.endpoints {
        let policy = ep.policy();
        let version = if policy.mavlink1 { ", MAVLink 1" } else { "" };
        println!("endpoint: {ep} (signing {:?}{version})", policy.signing);
        if let gateway::config::MavEndpointConfig::Serial(c) = ep {
            devices.push(c.path.clone());
        }
    }
    for w in config.mavlink.signing_warnings(has_key) {
        println!("warning: {w}");
    }
    for path in devices.iter().filter(|p| !p.exists()) {
        println!(
            "note: {} is not present now; the gateway waits for it",
            path.display()
        );
    }
    println!("configuration OK");
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if let Some(Command::Replay {
        file,
        to,
        speed,
        source_system,
    }) = &args.command
    {
        return replay(file, to, *speed, *source_system);
    }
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
    if let Some(Command::Check) = &args.command {
        return check(&config);
    }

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
