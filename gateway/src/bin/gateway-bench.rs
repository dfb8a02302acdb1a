//! `gateway-bench`: figures for the README (issue 4 §5). Prints, does not assert.
//!
//! ```text
//! gateway-bench latency   [--seconds 20]   frame sent to the gateway → its ATTITUDE datagram: p50/p99,
//!                                          alone and with a client downloading a 20 MB log
//! gateway-bench resources [--seconds 30]   CPU per second and RSS of the release binary, 50 Hz sim head, 3 clients
//!                         [--baseline BIN [--rounds 4] [--head external|embedded]]   … alternated with another gateway binary
//! gateway-bench routing   [--seconds 5]    UDP client → UDP client through the gateway and through MAVProxy
//! ```
//!
//! `latency` and `routing` start the release `gateway` binary next to this one
//! (`cargo build --release -p gateway --bins` first); `routing` also needs `mavproxy.py` on the
//! PATH (pip MAVProxy) for the side-by-side figure.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use clap::{Parser, Subcommand};
use gateway::head::Scenario;
use gateway::head::sim::SimHead;
use gateway::router::{MavParser, encode_v2};
use links::frame::Frame;
use mavlink::MavHeader;
use mavlink::dialects::development::{HEARTBEAT_DATA, MavMessage, NAMED_VALUE_FLOAT_DATA};

#[derive(Debug, Parser)]
#[command(about = "Gateway benchmarks: latency, resources, routing throughput")]
struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, Subcommand)]
enum What {
    /// Latency from a head frame's arrival to its ATTITUDE datagram.
    Latency {
        /// Measurement time, s.
        #[arg(long, default_value_t = 20)]
        seconds: u64,
    },
    /// CPU and memory of nominal running (50 Hz head embedded, then external; three UDP
    /// clients).
    Resources {
        /// Measurement time, s.
        #[arg(long, default_value_t = 30)]
        seconds: u64,
        /// Another gateway binary (e.g. a build of an earlier commit) to alternate with this
        /// one, so that both see the same machine load; prints the ratio.
        #[arg(long)]
        baseline: Option<PathBuf>,
        /// Alternations with `--baseline`.
        #[arg(long, default_value_t = 4)]
        rounds: usize,
        /// The head for `--baseline`: `external` (a `sensorhead-sim` process over UDP; the
        /// whole gateway process is counted) or `embedded` (the gateway's own threads, the
        /// simulated head's thread counted apart).
        #[arg(long, default_value = "external")]
        head: HeadArg,
    },
    /// Routing throughput and latency between two UDP clients, gateway vs MAVProxy.
    Routing {
        /// Measurement time per router and load, s.
        #[arg(long, default_value_t = 5)]
        seconds: u64,
    },
}

fn main() -> anyhow::Result<()> {
    match Args::parse().what {
        What::Latency { seconds } => latency(seconds),
        What::Resources {
            seconds,
            baseline: None,
            ..
        } => resources(seconds),
        What::Resources {
            seconds,
            baseline: Some(baseline),
            rounds,
            head,
        } => resources_against(seconds, &baseline, rounds, head.into()),
        What::Routing { seconds } => routing(seconds),
    }
}

fn release_bin(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe()?;
    let path = me.with_file_name(name);
    if !path.exists() {
        bail!(
            "{} not found: run cargo build --release -p gateway --bins",
            path.display()
        );
    }
    Ok(path)
}

fn free_udp_port() -> anyhow::Result<u16> {
    Ok(UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port())
}

struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        // SIGINT would be kinder, but std has no portable signal; the gateway holds no state
        // here that matters.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_gateway(config: &str) -> anyhow::Result<Running> {
    start_gateway_bin(&release_bin("gateway")?, config)
}

fn start_gateway_bin(bin: &std::path::Path, config: &str) -> anyhow::Result<Running> {
    start_gateway_with_log(bin, config, 0)
}

/// Starts the gateway with an earlier session's tlog of `seed_log_bytes` (if not 0) in its
/// tlog directory: log 0 of a log download.
fn start_gateway_with_log(
    bin: &std::path::Path,
    config: &str,
    seed_log_bytes: usize,
) -> anyhow::Result<Running> {
    let dir = std::env::temp_dir().join(format!("gateway-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let port = free_udp_port()?;
    let path = dir.join(format!("{port}.toml"));
    // The default config records a tlog (as measured); keep it out of the working directory.
    let tlog = dir.join(format!("tlogs-{port}"));
    if seed_log_bytes > 0 {
        std::fs::create_dir_all(&tlog)?;
        let bytes: Vec<u8> = (0..seed_log_bytes).map(|i| (i * 31 % 251) as u8).collect();
        std::fs::write(tlog.join("gateway-20000101T000000Z-0000.tlog"), bytes)?;
    }
    std::fs::write(
        &path,
        format!(
            "{config}\n[tlog]\ndirectory = {:?}\n",
            tlog.display().to_string()
        ),
    )?;
    let child = Command::new(bin)
        .arg("--config")
        .arg(&path)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .context("cannot start the gateway")?;
    std::thread::sleep(Duration::from_millis(500));
    Ok(Running(child))
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn latency(seconds: u64) -> anyhow::Result<()> {
    let alone = latency_run(seconds, false)?;
    let loaded = latency_run(seconds, true)?;
    for (what, r) in [("alone", &alone), ("with a log download", &loaded)] {
        println!(
            "latency frame sent -> ATTITUDE received (loopback UDP both ways), {what}, {} frames: \
             p50 {:.0} us, p99 {:.0} us, max {:.0} us{}",
            r.samples.len(),
            percentile(&r.samples, 0.5),
            percentile(&r.samples, 0.99),
            r.samples.last().copied().unwrap_or(f64::NAN),
            if r.download_bytes > 0 {
                format!(
                    "; download {:.0} kB/s",
                    r.download_bytes as f64 / 1e3 / r.download_s
                )
            } else {
                String::new()
            }
        );
    }
    println!(
        "with / alone: p50 {:.2}, p99 {:.2}",
        percentile(&loaded.samples, 0.5) / percentile(&alone.samples, 0.5),
        percentile(&loaded.samples, 0.99) / percentile(&alone.samples, 0.99)
    );
    Ok(())
}

struct LatencyRun {
    /// Frame → ATTITUDE, µs, sorted.
    samples: Vec<f64>,
    /// Log bytes the downloading client received, and in how long, s.
    download_bytes: u64,
    download_s: f64,
}

/// Size of the log downloaded beside the latency measurement.
const BENCH_LOG_BYTES: usize = 20_000_000;

fn latency_run(seconds: u64, download: bool) -> anyhow::Result<LatencyRun> {
    let head_port = free_udp_port()?;
    let gcs = UdpSocket::bind("127.0.0.1:0")?;
    let gcs_port = gcs.local_addr()?.port();
    let dl_port = free_udp_port()?;
    let _gw = start_gateway_with_log(
        &release_bin("gateway")?,
        &format!(
            "[head]\nlink = \"udp-listen:127.0.0.1:{head_port}\"\n\n\
             [vehicle.streams]\nattitude_quaternion = 0.0\n\n\
             [[mavlink.endpoints]]\nkind = \"udp-client\"\naddress = \"127.0.0.1:{gcs_port}\"\n\n\
             [[mavlink.endpoints]]\nkind = \"udp-server\"\nbind = \"127.0.0.1:{dl_port}\"\n"
        ),
        BENCH_LOG_BYTES,
    )?;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let downloader = download.then(|| {
        let stop = stop.clone();
        std::thread::spawn(move || download_log(dl_port, &stop))
    });
    let head = UdpSocket::bind("127.0.0.1:0")?;
    head.connect(("127.0.0.1", head_port))?;
    gcs.set_read_timeout(Some(Duration::from_millis(2)))?;
    let mut sim = SimHead::new(&Scenario::default())?;
    let mut buf = [0u8; links::frame::MAX_FRAME_LEN];
    let mut rx = [0u8; 65_536];
    let mut samples = Vec::new();
    let start = Instant::now();
    let mut next = start;
    let mut warm = 0;
    while start.elapsed() < Duration::from_secs(seconds + 2) {
        let c = sim.cycle();
        let n = Frame::Uplink(c.uplink).encode(&mut buf)?;
        // Drain what is left from the previous cycle.
        while gcs.recv(&mut rx).is_ok() {}
        let sent = Instant::now();
        head.send(&buf[..n])?;
        next += Duration::from_millis(20);
        let mut got = None;
        let mut parser = MavParser::new();
        while Instant::now() < next && got.is_none() {
            if let Ok(len) = gcs.recv(&mut rx) {
                parser.push(&rx[..len]);
                while let Some(f) = parser.next_frame() {
                    if matches!(f.msg, MavMessage::ATTITUDE(_)) && got.is_none() {
                        got = Some(sent.elapsed());
                    }
                }
                parser.reset();
            }
        }
        warm += 1;
        if let Some(d) = got {
            if warm > 100 {
                samples.push(d.as_secs_f64() * 1e6);
            }
        }
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (download_bytes, download_s) = match downloader {
        Some(t) => t
            .join()
            .map_err(|_| anyhow::anyhow!("the downloader panicked"))??,
        None => (0, 0.0),
    };
    samples.sort_by(f64::total_cmp);
    Ok(LatencyRun {
        samples,
        download_bytes,
        download_s,
    })
}

/// A client of the gateway's UDP server downloading log 0 over and over until `stop`;
/// returns the log bytes received and the seconds it ran.
fn download_log(port: u16, stop: &std::sync::atomic::AtomicBool) -> anyhow::Result<(u64, f64)> {
    let t0 = Instant::now();
    use mavlink::dialects::development::LOG_REQUEST_DATA_DATA;
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.connect(("127.0.0.1", port))?;
    sock.set_read_timeout(Some(Duration::from_millis(200)))?;
    let header = MavHeader {
        system_id: 250,
        component_id: 190,
        sequence: 0,
    };
    let ask = |ofs: u32| {
        let msg = MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
            ofs,
            count: u32::MAX,
            id: 0,
            target_system: 1,
            target_component: 1,
        });
        sock.send(&encode_v2(header, &msg))
    };
    ask(0)?;
    let mut bytes = 0u64;
    let mut rx = [0u8; 65_536];
    let mut parser = MavParser::new();
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let Ok(len) = sock.recv(&mut rx) else {
            // Nothing for 200 ms (the end lost): start again.
            ask(0)?;
            continue;
        };
        parser.push(&rx[..len]);
        while let Some(f) = parser.next_frame() {
            if let MavMessage::LOG_DATA(d) = f.msg {
                bytes += u64::from(d.count);
                if usize::from(d.count) < gateway::vehicle::logs::LOG_DATA_LEN {
                    ask(0)?;
                }
            }
        }
        parser.reset();
    }
    Ok((bytes, t0.elapsed().as_secs_f64()))
}

/// CPU time of every thread of `pid`, s, from `/proc/PID/task/*/schedstat` (nanoseconds on
/// the CPU; the clock-tick counters of `/proc/PID/stat` are too coarse for a process that
/// uses ~1 % of a core); falls back to `/proc/PID/stat` where schedstat is missing.
fn proc_cpu_s(pid: u32) -> anyhow::Result<ProcCpu> {
    let mut cpu = ProcCpu::default();
    let mut found = false;
    if let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for task in dir.flatten() {
            let Ok(text) = std::fs::read_to_string(task.path().join("schedstat")) else {
                continue;
            };
            let Some(ns) = text
                .split_whitespace()
                .next()
                .and_then(|v| v.parse::<u64>().ok())
            else {
                continue;
            };
            let s = ns as f64 * 1e-9;
            cpu.total_s += s;
            let name = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
            if name.trim() == SIM_HEAD_THREAD {
                cpu.sim_head_s += s;
            }
            found = true;
        }
    }
    if found {
        return Ok(cpu);
    }
    Ok(ProcCpu {
        total_s: proc_stat_cpu_s(pid)?,
        sim_head_s: 0.0,
    })
}

/// The embedded simulated head's thread (aircraft, sensors, the head's DSP and its own
/// filter): the stand-in for the hardware, counted apart from the gateway's own threads.
const SIM_HEAD_THREAD: &str = "sim-head";

/// CPU time of a process, s: all threads, and the simulated head's thread among them.
#[derive(Debug, Clone, Copy, Default)]
struct ProcCpu {
    total_s: f64,
    sim_head_s: f64,
}

fn proc_stat_cpu_s(pid: u32) -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    let after = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    // Fields 14 and 15 (utime, stime) are at 11 and 12 after the command name.
    let ticks: f64 = f[11].parse::<f64>()? + f[12].parse::<f64>()?;
    Ok(ticks / 100.0)
}

fn proc_rss_kb(pid: u32) -> anyhow::Result<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    for line in status.lines() {
        if let Some(v) = line.strip_prefix("VmRSS:") {
            return Ok(v.trim().trim_end_matches("kB").trim().parse()?);
        }
    }
    bail!("no VmRSS")
}

fn resources(seconds: u64) -> anyhow::Result<()> {
    resources_with(seconds, HeadKind::Embedded, None)?;
    // Baseline in the same run: every message in its own datagram (`batch_bytes = 0`), as
    // before batching; alternated with the default so a change of machine load hits both.
    let mut batched = Vec::new();
    let mut single = Vec::new();
    for _ in 0..2 {
        single.push(resources_with(seconds, HeadKind::External, Some(0))?);
        batched.push(resources_with(seconds, HeadKind::External, None)?);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!(
        "external head, mean of {} runs each: batched {:.2} %, one datagram per message {:.2} %, ratio {:.2}",
        batched.len(),
        mean(&batched),
        mean(&single),
        mean(&batched) / mean(&single)
    );
    Ok(())
}

/// `--head` of `resources --baseline`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum HeadArg {
    External,
    Embedded,
}

impl From<HeadArg> for HeadKind {
    fn from(h: HeadArg) -> Self {
        match h {
            HeadArg::External => HeadKind::External,
            HeadArg::Embedded => HeadKind::Embedded,
        }
    }
}

/// Where the 50 Hz head runs during a resources measurement.
#[derive(Clone, Copy, PartialEq)]
enum HeadKind {
    /// Inside the gateway process: the simulated aircraft, its sensors, the head's DSP and its
    /// own filter run on their own thread, which is counted apart from the gateway's threads.
    Embedded,
    /// In a separate `sensorhead-sim` process, sending frames over loopback UDP as a real
    /// head on a serial or network link would: only the gateway's own work is counted.
    External,
}

/// One resources measurement; `batch_bytes` overrides `mavlink.batch_bytes`. Returns the
/// gateway's CPU, % of one core.
fn resources_with(seconds: u64, head: HeadKind, batch_bytes: Option<usize>) -> anyhow::Result<f64> {
    resources_of(&release_bin("gateway")?, seconds, head, batch_bytes)
}

/// This build against `baseline`, alternated `rounds` times (defaults otherwise).
fn resources_against(
    seconds: u64,
    baseline: &std::path::Path,
    rounds: usize,
    head: HeadKind,
) -> anyhow::Result<()> {
    let this = release_bin("gateway")?;
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    for _ in 0..rounds.max(1) {
        theirs.push(resources_of(baseline, seconds, head, None)?);
        ours.push(resources_of(&this, seconds, head, None)?);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        percentile(&v, 0.5)
    };
    println!(
        "{} head, {} alternations: this build mean {:.2} % (median {:.2}), baseline {} mean {:.2} % (median {:.2}), ratio of means {:.2}",
        match head {
            HeadKind::External => "external",
            HeadKind::Embedded => "embedded (gateway threads)",
        },
        ours.len(),
        mean(&ours),
        median(&ours),
        baseline.display(),
        mean(&theirs),
        median(&theirs),
        mean(&ours) / mean(&theirs)
    );
    Ok(())
}

fn resources_of(
    bin: &std::path::Path,
    seconds: u64,
    head: HeadKind,
    batch_bytes: Option<usize>,
) -> anyhow::Result<f64> {
    let clients: Vec<UdpSocket> = (0..3)
        .map(|_| UdpSocket::bind("127.0.0.1:0"))
        .collect::<Result<_, _>>()?;
    let head_port = free_udp_port()?;
    let mut config = match head {
        HeadKind::Embedded => String::from("[head.sim]\n"),
        HeadKind::External => format!("[head]\nlink = \"udp-listen:127.0.0.1:{head_port}\"\n"),
    };
    if let Some(b) = batch_bytes {
        config += &format!("\n[mavlink]\nbatch_bytes = {b}\n");
    }
    for c in &clients {
        config += &format!(
            "\n[[mavlink.endpoints]]\nkind = \"udp-client\"\naddress = \"{}\"\n",
            c.local_addr()?
        );
    }
    let gw = start_gateway_bin(bin, &config)?;
    let _head = match head {
        HeadKind::Embedded => None,
        HeadKind::External => Some(Running(
            Command::new(release_bin("sensorhead-sim")?)
                .arg("--endpoint")
                .arg(format!("udp:127.0.0.1:{head_port}"))
                .env("RUST_LOG", "warn")
                .stdout(Stdio::null())
                .stderr(Stdio::inherit())
                .spawn()
                .context("cannot start sensorhead-sim")?,
        )),
    };
    let pid = gw.0.id();
    // Clients read everything in background threads, as a GCS would.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let counts: Vec<_> = clients
        .into_iter()
        .map(|c| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                c.set_read_timeout(Some(Duration::from_millis(100))).ok();
                let mut buf = [0u8; 65_536];
                let mut n = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    if c.recv(&mut buf).is_ok() {
                        n += 1;
                    }
                }
                n
            })
        })
        .collect();
    std::thread::sleep(Duration::from_secs(3));
    let cpu0 = proc_cpu_s(pid)?;
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs(seconds));
    let cpu1 = proc_cpu_s(pid)?;
    let wall = t0.elapsed().as_secs_f64();
    let rss = proc_rss_kb(pid)?;
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let received: Vec<u64> = counts.into_iter().map(|h| h.join().unwrap_or(0)).collect();
    let batching = match batch_bytes {
        Some(0) => "one datagram per message",
        _ => "batched",
    };
    let name = bin
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let pct = |s: f64| 100.0 * s / wall;
    let total = pct(cpu1.total_s - cpu0.total_s);
    let sim = pct(cpu1.sim_head_s - cpu0.sim_head_s);
    let cpu = match head {
        HeadKind::Embedded => {
            println!(
                "resources over {wall:.0} s (embedded 50 Hz sim head; 3 UDP clients, {batching}; {name}): gateway threads {:.2} % of one core, the simulated head's thread {sim:.2} %, whole process {total:.2} %; RSS {:.1} MB; datagrams per client {received:?}",
                total - sim,
                rss as f64 / 1024.0,
            );
            total - sim
        }
        HeadKind::External => {
            println!(
                "resources over {wall:.0} s (50 Hz head in a separate sensorhead-sim process, over UDP; 3 UDP clients, {batching}; {name}): gateway CPU {total:.2} % of one core, RSS {:.1} MB; datagrams per client {received:?}",
                rss as f64 / 1024.0,
            );
            total
        }
    };
    Ok(cpu)
}

/// One routing measurement: A sends NAMED_VALUE_FLOAT at `rate` (0 = as fast as possible)
/// to `a_to`, B listens on `b`; B first announces itself to `b_to` if given.
fn measure_routing(
    a: &UdpSocket,
    a_to: SocketAddr,
    b: &UdpSocket,
    b_to: Option<SocketAddr>,
    seconds: u64,
    rate: u32,
) -> anyhow::Result<(f64, f64, f64, u64, u64)> {
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let header = |sys: u8, seq: u8| MavHeader {
        system_id: u32::from(sys),
        component_id: 190,
        sequence: seq,
    };
    // Announce both (servers learn peers from their first datagram).
    for _ in 0..3 {
        a.send_to(&encode_v2(header(200, 0), &hb), a_to)?;
        if let Some(to) = b_to {
            b.send_to(&encode_v2(header(201, 0), &hb), to)?;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    b.set_read_timeout(Some(Duration::from_millis(200)))?;
    let mut buf = [0u8; 65_536];
    while b.recv(&mut buf).is_ok() {}
    let epoch = Instant::now();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reader = {
        let b = b.try_clone()?;
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut parser = MavParser::new();
            let mut lat = Vec::new();
            let mut n = 0u64;
            let mut buf = [0u8; 65_536];
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if let Ok(len) = b.recv(&mut buf) {
                    parser.push(&buf[..len]);
                    while let Some(f) = parser.next_frame() {
                        if let MavMessage::NAMED_VALUE_FLOAT(v) = f.msg {
                            if f.header.system_id == 200 {
                                n += 1;
                                let now = epoch.elapsed().as_micros() as u64;
                                lat.push(now.saturating_sub(u64::from(v.time_boot_ms)) as f64);
                            }
                        }
                    }
                }
            }
            (n, lat)
        })
    };
    let start = Instant::now();
    let mut sent = 0u64;
    let period = if rate > 0 {
        Duration::from_secs_f64(1.0 / f64::from(rate))
    } else {
        Duration::ZERO
    };
    let mut next = Instant::now();
    while start.elapsed() < Duration::from_secs(seconds) {
        // µs since the epoch in time_boot_ms: wraps after 71 minutes, far beyond a run.
        let t = epoch.elapsed().as_micros() as u32;
        let msg = MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: t,
            value: sent as f32,
            name: mavlink::types::CharArray::new(*b"bench\0\0\0\0\0"),
        });
        a.send_to(&encode_v2(header(200, sent as u8), &msg), a_to)?;
        sent += 1;
        if rate > 0 {
            next += period;
            if let Some(w) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(w);
            }
        } else if sent % 64 == 0 {
            // Yield so the router and the reader get the CPU on a small machine.
            std::thread::yield_now();
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(500));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (received, mut lat) = reader
        .join()
        .map_err(|_| anyhow::anyhow!("reader panicked"))?;
    lat.sort_by(f64::total_cmp);
    Ok((
        received as f64 / elapsed,
        percentile(&lat, 0.5),
        percentile(&lat, 0.99),
        sent,
        received,
    ))
}

fn routing(seconds: u64) -> anyhow::Result<()> {
    let a = UdpSocket::bind("127.0.0.1:0")?;
    let b = UdpSocket::bind("127.0.0.1:0")?;
    let mut rows = Vec::new();

    // The gateway: A and B are both peers of its UDP server.
    let port = free_udp_port()?;
    let server: SocketAddr = format!("127.0.0.1:{port}").parse()?;
    {
        let _gw = start_gateway(&format!(
            "[head.sim]\n\n[vehicle.streams]\nattitude = 0.0\nattitude_quaternion = 0.0\ngps_raw_int = 0.0\nglobal_position_int = 0.0\nrc_channels = 0.0\nservo_output_raw = 0.0\nactuator_output_status = 0.0\nscaled_imu = 0.0\nraw_imu = 0.0\nhighres_imu = 0.0\nscaled_pressure = 0.0\nvibration = 0.0\nestimator_status = 0.0\nvfr_hud = 0.0\nsys_status = 0.0\nbattery_status = 0.0\nsystem_time = 0.0\nhome_position = 0.0\nextended_sys_state = 0.0\nmission_current = 0.0\n\n\
             [mavlink]\nqueue_len = 1024\n\n[[mavlink.endpoints]]\nkind = \"udp-server\"\nbind = \"{server}\"\n"
        ))?;
        for rate in [1000, 0] {
            let r = measure_routing(&a, server, &b, Some(server), seconds, rate)?;
            rows.push(("gateway", rate, r));
        }
    }

    // MAVProxy: A is its master (udpin), B one of its outputs.
    let mp_port = free_udp_port()?;
    let master: SocketAddr = format!("127.0.0.1:{mp_port}").parse()?;
    let mp = Command::new("mavproxy.py")
        .args([
            "--master",
            &format!("udpin:{master}"),
            "--out",
            &format!("udpout:{}", b.local_addr()?),
            "--daemon",
            "--non-interactive",
            "--nowait",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn();
    match mp {
        Ok(child) => {
            let _mp = Running(child);
            std::thread::sleep(Duration::from_secs(4));
            for rate in [1000, 0] {
                let r = measure_routing(&a, master, &b, None, seconds, rate)?;
                rows.push(("MAVProxy", rate, r));
            }
        }
        Err(e) => println!("MAVProxy not run ({e}); pip install MAVProxy for the comparison"),
    }

    println!("routing UDP client A -> UDP client B, NAMED_VALUE_FLOAT, {seconds} s per row:");
    println!(
        "{:<9} {:>9} {:>12} {:>10} {:>10} {:>10} {:>10}",
        "router", "offered", "delivered/s", "p50 us", "p99 us", "sent", "received"
    );
    for (name, rate, (mps, p50, p99, sent, received)) in &rows {
        let offered = if *rate == 0 {
            "max".to_string()
        } else {
            format!("{rate}/s")
        };
        println!(
            "{name:<9} {offered:>9} {mps:>12.0} {p50:>10.0} {p99:>10.0} {sent:>10} {received:>10}"
        );
    }
    let best = |who: &str| {
        rows.iter()
            .filter(|r| r.0 == who && r.1 == 0)
            .map(|r| r.2.0)
            .next()
    };
    if let (Some(g), Some(m)) = (best("gateway"), best("MAVProxy")) {
        println!(
            "throughput ratio gateway / MAVProxy at max load: {:.1}",
            g / m
        );
    }
    Ok(())
}
