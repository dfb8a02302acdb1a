//! The app's main loop as `gateway` runs it: the embedded simulated head and one UDP client,
//! for three seconds. The head's frames drive the loop (each is handed to the vehicle inside
//! it) and neither the loop's timer nor anything else wakes its thread between frames.

use std::path::Path;
use std::time::Duration;

use gateway::config::Config;
use gateway::router::endpoints;
use links::transport::CancellationToken;

#[cfg(target_os = "linux")]
#[tokio::test(flavor = "current_thread")]
async fn frames_drive_the_loop_and_nothing_wakes_it_between_them() {
    let gcs = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let text = format!(
        "[tlog]\nenabled = false\n\n[[mavlink.endpoints]]\nkind = \"udp-client\"\naddress = \"{}\"\n",
        gcs.local_addr().unwrap()
    );
    let config = Config::parse(&text, Path::new("<test>")).unwrap();
    let bound = endpoints::bind(&config.mavlink.endpoints).await.unwrap();
    let shutdown = CancellationToken::new();
    let app = tokio::spawn(gateway::app::run(config, bound, shutdown.clone()));
    tokio::time::sleep(Duration::from_millis(500)).await;
    let sleeps_before = thread_sleeps();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let sleeps = thread_sleeps() - sleeps_before;
    shutdown.cancel();
    let stats = app.await.unwrap().unwrap();

    // 50 Hz for about 3 s (the start-up takes a little).
    assert!(stats.head_states >= 100, "{stats:?}");
    // Heartbeats and the slow streams ride on the frames; a timer that fired on its own
    // schedule (e.g. one extended lazily instead of replaced) would wake the loop every
    // 100 ms or so on top of them.
    assert!(stats.timer_wakes * 5 <= stats.head_states, "{stats:?}");
    assert!(stats.turns >= stats.head_states, "{stats:?}");
    // The thread itself sleeps about once per frame: nothing wakes it between frames, not even
    // a timer the loop never sees fire (tokio's wheel waking for an entry that was extended
    // rather than replaced: 15 more per second).
    let frames = 3 * 50;
    assert!(sleeps <= frames + frames / 5, "{sleeps} sleeps in 3 s");

    // And the client got the telemetry.
    gcs.set_nonblocking(true).unwrap();
    let mut buf = [0u8; 2048];
    let mut datagrams = 0;
    while gcs.recv(&mut buf).is_ok() {
        datagrams += 1;
    }
    assert!(datagrams >= 100, "{datagrams} datagrams");
}

#[cfg(target_os = "linux")]
/// How often this thread (the runtime's only one) has blocked so far: its voluntary context
/// switches (Linux).
fn thread_sleeps() -> u64 {
    let status = std::fs::read_to_string("/proc/thread-self/status").unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap()
}
