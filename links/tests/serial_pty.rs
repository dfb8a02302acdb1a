//! The serial transport through a real pseudo-terminal pair made by `socat`, at 115200 baud,
//! including killing socat and re-creating the pair at the same paths: each side must report
//! exactly one disconnect, keep retrying silently, and carry data again once the pair is back.
//!
//! Needs `socat` (`apt-get install socat`; `tests/run-all.sh` installs it). Without it these
//! tests fail with that message: they never skip silently.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use bytes::Bytes;
use links::transport::{
    self, CancellationToken, EndpointConfig, LinkEvent, LinkHandle, LinkOptions, SerialConfig,
};
use tokio::time::timeout;

const WAIT: Duration = Duration::from_secs(20);

fn require_socat() {
    let ok = Command::new("socat")
        .arg("-V")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "socat is not installed: these serial tests need it to make a pseudo-terminal pair. \
         Install it with `sudo apt-get install -y socat` (tests/run-all.sh does this by itself)."
    );
}

/// A socat-made pseudo-terminal pair linked at two paths.
struct PtyPair {
    child: Child,
    a: PathBuf,
    b: PathBuf,
}

impl PtyPair {
    fn start(a: &Path, b: &Path) -> Self {
        // Stale links from a previous run would make socat fail.
        let _ = std::fs::remove_file(a);
        let _ = std::fs::remove_file(b);
        let child = Command::new("socat")
            .arg("-d")
            .arg("-d")
            .arg(format!("pty,raw,echo=0,link={}", a.display()))
            .arg(format!("pty,raw,echo=0,link={}", b.display()))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("socat is installed but could not be started");
        let pair = Self {
            child,
            a: a.to_owned(),
            b: b.to_owned(),
        };
        pair.wait_for_links();
        pair
    }

    fn wait_for_links(&self) {
        let deadline = std::time::Instant::now() + WAIT;
        while !(self.a.exists() && self.b.exists()) {
            assert!(
                std::time::Instant::now() < deadline,
                "socat did not create {} and {}",
                self.a.display(),
                self.b.display()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Kills socat (SIGTERM, so that it closes both masters as an unplugged adapter would) and
    /// waits for it; removes the links if it left them.
    fn kill(mut self) {
        let _ = Command::new("kill")
            .arg("-TERM")
            .arg(self.child.id().to_string())
            .status();
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.a);
        let _ = std::fs::remove_file(&self.b);
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn paths(tag: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir();
    let id = std::process::id();
    (
        dir.join(format!("links-pty-{id}-{tag}-a")),
        dir.join(format!("links-pty-{id}-{tag}-b")),
    )
}

fn serial(path: &Path) -> EndpointConfig {
    EndpointConfig::Serial(SerialConfig {
        path: path.to_owned(),
        baud: 115_200,
    })
}

fn fast_options() -> LinkOptions {
    LinkOptions {
        backoff_initial: Duration::from_millis(20),
        backoff_max: Duration::from_millis(200),
        ..LinkOptions::default()
    }
}

/// The next event that is not data; data before it is returned too.
async fn next_state_event(link: &mut LinkHandle) -> (LinkEvent, Vec<u8>) {
    let mut data = Vec::new();
    loop {
        let ev = timeout(WAIT, link.rx.recv())
            .await
            .expect("timed out waiting for a link event")
            .expect("link ended");
        match ev {
            LinkEvent::Data(b) => data.extend_from_slice(&b),
            other => return (other, data),
        }
    }
}

async fn expect_connected(link: &mut LinkHandle) {
    let (ev, _) = next_state_event(link).await;
    assert!(
        matches!(ev, LinkEvent::Connected(_)),
        "expected Connected, got {ev:?}"
    );
}

async fn expect_disconnected(link: &mut LinkHandle) {
    let (ev, _) = next_state_event(link).await;
    assert!(
        matches!(ev, LinkEvent::Disconnected { .. }),
        "expected Disconnected, got {ev:?}"
    );
}

/// Receives exactly `want` (possibly in several chunks).
async fn receive_exactly(link: &mut LinkHandle, want: &[u8]) {
    let mut got = Vec::new();
    while got.len() < want.len() {
        let ev = timeout(WAIT, link.rx.recv())
            .await
            .unwrap_or_else(|_| panic!("timed out after {} of {} bytes", got.len(), want.len()))
            .expect("link ended");
        match ev {
            LinkEvent::Data(b) => got.extend_from_slice(&b),
            other => panic!("unexpected {other:?} after {} bytes", got.len()),
        }
    }
    assert_eq!(got, want);
}

fn pattern(seed: u8, len: usize) -> Vec<u8> {
    (0..len)
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
        .collect()
}

async fn exchange(a: &mut LinkHandle, b: &mut LinkHandle, seed: u8) {
    let ab = pattern(seed, 3000);
    let ba = pattern(seed.wrapping_add(1), 1000);
    for chunk in ab.chunks(100) {
        a.tx.send(Bytes::copy_from_slice(chunk)).await.unwrap();
    }
    receive_exactly(b, &ab).await;
    b.tx.send(Bytes::from(ba.clone())).await.unwrap();
    receive_exactly(a, &ba).await;
}

async fn wait_until(what: &str, mut cond: impl FnMut() -> bool) {
    timeout(WAIT, async {
        while !cond() {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await
    .unwrap_or_else(|_| panic!("timed out waiting for {what}"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pty_pair_at_115200_survives_socat_restart() {
    require_socat();
    let (pa, pb) = paths("restart");
    let pair = PtyPair::start(&pa, &pb);
    let shutdown = CancellationToken::new();
    let mut a = transport::spawn(serial(&pa), &fast_options(), shutdown.clone());
    let mut b = transport::spawn(serial(&pb), &fast_options(), shutdown.clone());
    expect_connected(&mut a).await;
    expect_connected(&mut b).await;
    exchange(&mut a, &mut b, 1).await;

    // Pull the "cable": both ends report the loss once...
    pair.kill();
    expect_disconnected(&mut a).await;
    expect_disconnected(&mut b).await;
    // ...and keep trying to reopen, silently.
    wait_until("several failed reopen attempts", || {
        a.stats.snapshot().open_attempts_failed >= 3 && b.stats.snapshot().open_attempts_failed >= 3
    })
    .await;
    assert!(
        a.rx.is_empty() && b.rx.is_empty(),
        "reopen attempts must not be reported"
    );

    // Plug it back at the same paths: one Connected each (nothing else in between), and
    // bytes flow again.
    let pair = PtyPair::start(&pa, &pb);
    expect_connected(&mut a).await;
    expect_connected(&mut b).await;
    exchange(&mut a, &mut b, 7).await;

    for link in [&a, &b] {
        let s = link.stats.snapshot();
        assert_eq!((s.connects, s.disconnects), (2, 1), "{s:?}");
    }
    assert!(a.rx.is_empty() && b.rx.is_empty());

    shutdown.cancel();
    timeout(WAIT, a.task).await.unwrap().unwrap();
    timeout(WAIT, b.task).await.unwrap().unwrap();
    pair.kill();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn device_absent_at_start_is_reported_once_and_opened_when_it_appears() {
    require_socat();
    let (pa, pb) = paths("late");
    let _ = std::fs::remove_file(&pa);
    let shutdown = CancellationToken::new();
    let mut a = transport::spawn(serial(&pa), &fast_options(), shutdown.clone());
    expect_disconnected(&mut a).await;
    wait_until("failed open attempts", || {
        a.stats.snapshot().open_attempts_failed >= 3
    })
    .await;
    assert!(a.rx.is_empty());

    let pair = PtyPair::start(&pa, &pb);
    expect_connected(&mut a).await;
    // The other end, opened directly as a file, sees what the link writes.
    a.tx.send(Bytes::from_static(b"$GPGGA\r\n")).await.unwrap();
    let got = tokio::task::spawn_blocking(move || {
        use std::io::Read;
        let mut f = std::fs::File::open(&pb).unwrap();
        let mut buf = [0u8; 8];
        f.read_exact(&mut buf).unwrap();
        buf
    });
    assert_eq!(&timeout(WAIT, got).await.unwrap().unwrap(), b"$GPGGA\r\n");
    let s = a.stats.snapshot();
    assert_eq!((s.connects, s.disconnects), (1, 1));
    shutdown.cancel();
    timeout(WAIT, a.task).await.unwrap().unwrap();
    pair.kill();
}
