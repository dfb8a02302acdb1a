//! The serial path end to end: `sensorhead-sim` as a real process on one end of a
//! pseudo-terminal pair made by socat, the gateway's head link (`head::spawn` with a serial
//! endpoint) on the other. Corrupt bytes injected by the scenario are counted and survived.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use gateway::head::{AttitudeConfig, HeadConfig, HeadEvent, spawn};
use links::transport::{CancellationToken, EndpointConfig};

/// Kills the child when dropped, so a failing test leaves no process behind.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn socat_available() -> bool {
    Command::new("socat")
        .arg("-V")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn wait_for(path: &Path) {
    for _ in 0..100 {
        if path.exists() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("{} did not appear", path.display());
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("head-pty-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sensorhead_sim_over_a_pty_pair_reaches_the_gateway() {
    if !socat_available() {
        eprintln!("socat not installed (apt-get install socat): the pty test cannot run");
        return;
    }
    let dir = temp_dir("pair");
    let head_end = dir.join("head");
    let gateway_end = dir.join("gateway");
    let _socat = Reaped(
        Command::new("socat")
            .arg(format!("pty,raw,echo=0,link={}", head_end.display()))
            .arg(format!("pty,raw,echo=0,link={}", gateway_end.display()))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("socat starts"),
    );
    wait_for(&head_end);
    wait_for(&gateway_end);
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        "flight = \"1\"\nutc_start_unix_s = 1371297600\n\
         [[event]]\nat_s = 0.6\ncorrupt_bytes = 50\n\
         [[event]]\nat_s = 1.2\ncorrupt_bytes = 50\n",
    )
    .unwrap();
    let _sim = Reaped(
        Command::new(env!("CARGO_BIN_EXE_sensorhead-sim"))
            .arg("--endpoint")
            .arg(format!("serial:{}:115200", head_end.display()))
            .arg("--scenario")
            .arg(&scenario)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .spawn()
            .expect("sensorhead-sim starts"),
    );

    let endpoint: EndpointConfig = format!("serial:{}:115200", gateway_end.display())
        .parse()
        .unwrap();
    let shutdown = CancellationToken::new();
    let mut h = spawn(
        &HeadConfig::Link(endpoint),
        &AttitudeConfig::default(),
        shutdown.clone(),
    )
    .await
    .unwrap();
    let end = tokio::time::Instant::now() + Duration::from_secs(3);
    let mut events = Vec::new();
    loop {
        tokio::select! {
            () = tokio::time::sleep_until(end) => break,
            Some(e) = h.events.recv() => events.push(e),
        }
    }
    let s = *h.state.borrow();
    shutdown.cancel();
    let _ = std::fs::remove_dir_all(&dir);

    assert!(s.link.connected, "{events:?}");
    // About 2.5 s of frames at 50 Hz once the process is up.
    assert!(s.link.frames_ok > 60, "{} frames", s.link.frames_ok);
    assert!(s.link.frame_errors >= 2, "{} errors", s.link.frame_errors);
    assert!(s.attitude.healthy);
    // The process answers downlinks: the head sees them as fresh.
    assert!(s.selector.downlink_fresh);
    assert!(events.iter().any(|e| matches!(e, HeadEvent::LinkUp { .. })));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sensorhead_sim_over_udp_reaches_the_gateway() {
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint: EndpointConfig = format!("udp-listen:127.0.0.1:{port}").parse().unwrap();
    let shutdown = CancellationToken::new();
    let h = spawn(
        &HeadConfig::Link(endpoint),
        &AttitudeConfig::default(),
        shutdown.clone(),
    )
    .await
    .unwrap();
    let _sim = Reaped(
        Command::new(env!("CARGO_BIN_EXE_sensorhead-sim"))
            .arg("--endpoint")
            .arg(format!("udp:127.0.0.1:{port}"))
            .arg("--flight")
            .arg("circuit")
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .spawn()
            .expect("sensorhead-sim starts"),
    );
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let s = *h.state.borrow();
    shutdown.cancel();
    assert!(s.link.connected);
    assert!(s.link.frames_ok > 50, "{} frames", s.link.frames_ok);
    assert_eq!(s.link.frame_errors, 0);
    // Downlinks go back to the head's address: it reports them fresh.
    assert!(s.selector.downlink_fresh);
    assert!(s.proc_battery.voltage_v > 11.0 && s.proc_battery.voltage_v < 13.0);
}

#[test]
fn sensorhead_sim_rejects_a_bad_endpoint_and_scenario() {
    let out = Command::new(env!("CARGO_BIN_EXE_sensorhead-sim"))
        .args(["--endpoint", "carrier-pigeon:1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let dir = temp_dir("bad");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "flight = \"9\"\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sensorhead-sim"))
        .args(["--endpoint", "udp:127.0.0.1:9"])
        .arg("--scenario")
        .arg(&bad)
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("flight") && err.contains("\"9\""), "{err}");
}
