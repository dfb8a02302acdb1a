//! The head's TCP listener out of file descriptors: the accept fails, is counted and retried
//! (not spun on), and the waiting head connects once descriptors are free again. Alone in its
//! test binary, because it exhausts the whole process's descriptors.

use std::io::Write;
use std::time::Duration;

use links::transport::{self, CancellationToken, LinkEvent, LinkOptions};
use tokio::time::timeout;

const WAIT: Duration = Duration::from_secs(20);

#[tokio::test(flavor = "current_thread")]
async fn an_accept_without_descriptors_is_retried_until_they_are_back() {
    let shutdown = CancellationToken::new();
    let ep = "tcp-listen:127.0.0.1:0".parse().unwrap();
    let mut server = transport::spawn(ep, &LinkOptions::default(), shutdown.clone());
    let addr = match timeout(WAIT, server.rx.recv()).await.unwrap() {
        Some(LinkEvent::Listening { local_addr }) => local_addr,
        other => panic!("expected Listening, got {other:?}"),
    };
    // A small limit keeps the exhaustion quick (where `prlimit` exists; else the default).
    let _ = std::process::Command::new("prlimit")
        .args(["--pid", &std::process::id().to_string(), "--nofile=256:256"])
        .status();
    let mut held = Vec::new();
    while let Ok(f) = std::fs::File::open("/dev/null") {
        held.push(f);
    }
    // One descriptor for the head's socket; none left for the listener's accept.
    held.pop();
    let mut head = std::net::TcpStream::connect(addr).unwrap();

    let t0 = tokio::time::Instant::now();
    while server.stats.snapshot().transient_errors == 0 {
        assert!(t0.elapsed() < WAIT, "no accept failure counted");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // Not connected meanwhile, and retried every 100 ms rather than at once.
    tokio::time::sleep(Duration::from_millis(450)).await;
    let failures = server.stats.snapshot().transient_errors;
    assert!(
        (2..=8).contains(&failures),
        "{failures} accept failures in 0.45 s"
    );
    assert!(server.rx.try_recv().is_err(), "an event while accepts fail");

    drop(held);
    match timeout(WAIT, server.rx.recv()).await.unwrap() {
        Some(LinkEvent::Connected(info)) => {
            assert_eq!(info.peer_addr, Some(head.local_addr().unwrap()));
        }
        other => panic!("expected Connected, got {other:?}"),
    }
    head.write_all(b"frame").unwrap();
    match timeout(WAIT, server.rx.recv()).await.unwrap() {
        Some(LinkEvent::Data(b)) => assert_eq!(&b[..], b"frame"),
        other => panic!("expected data, got {other:?}"),
    }
    shutdown.cancel();
    server.task.await.unwrap();
}
