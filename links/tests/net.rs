//! UDP and TCP transports on 127.0.0.1 with port 0: data both ways, peers coming and going,
//! reconnection reported once per loss.

use std::net::SocketAddr;
use std::time::Duration;

use bytes::Bytes;
use links::transport::{
    self, CancellationToken, EndpointConfig, LinkEvent, LinkHandle, LinkOptions,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::time::timeout;

const WAIT: Duration = Duration::from_secs(20);

fn options() -> LinkOptions {
    LinkOptions {
        backoff_initial: Duration::from_millis(10),
        backoff_max: Duration::from_millis(100),
        ..LinkOptions::default()
    }
}

async fn next(link: &mut LinkHandle) -> LinkEvent {
    timeout(WAIT, link.rx.recv())
        .await
        .expect("timed out waiting for a link event")
        .expect("link ended")
}

async fn listening(link: &mut LinkHandle) -> SocketAddr {
    match next(link).await {
        LinkEvent::Listening { local_addr } => local_addr,
        other => panic!("expected Listening, got {other:?}"),
    }
}

async fn connected(link: &mut LinkHandle) -> Option<SocketAddr> {
    match next(link).await {
        LinkEvent::Connected(info) => info.peer_addr,
        other => panic!("expected Connected, got {other:?}"),
    }
}

async fn disconnected(link: &mut LinkHandle) {
    match next(link).await {
        LinkEvent::Disconnected { .. } => {}
        other => panic!("expected Disconnected, got {other:?}"),
    }
}

async fn data(link: &mut LinkHandle, want: &[u8]) {
    let mut got = Vec::new();
    while got.len() < want.len() {
        match next(link).await {
            LinkEvent::Data(b) => got.extend_from_slice(&b),
            other => panic!("expected data, got {other:?}"),
        }
    }
    assert_eq!(got, want);
}

async fn wait_until(what: &str, mut cond: impl FnMut() -> bool) {
    timeout(WAIT, async {
        while !cond() {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    })
    .await
    .unwrap_or_else(|_| panic!("timed out waiting for {what}"));
}

fn ep(s: &str) -> EndpointConfig {
    s.parse().unwrap()
}

#[tokio::test]
async fn udp_client_and_listener_exchange_datagrams() {
    let shutdown = CancellationToken::new();
    let mut server = transport::spawn(ep("udp-listen:127.0.0.1:0"), &options(), shutdown.clone());
    let addr = listening(&mut server).await;
    assert_ne!(addr.port(), 0);

    // Nobody to reply to yet: dropped and counted.
    server.tx.send(Bytes::from_static(b"early")).await.unwrap();
    wait_until("early bytes counted", || {
        server.stats.snapshot().bytes_tx_dropped == 5
    })
    .await;

    let mut client = transport::spawn(ep(&format!("udp:{addr}")), &options(), shutdown.clone());
    assert_eq!(connected(&mut client).await, Some(addr));
    client
        .tx
        .send(Bytes::from_static(b"hello head"))
        .await
        .unwrap();
    let peer = connected(&mut server).await.expect("peer address");
    data(&mut server, b"hello head").await;
    server
        .tx
        .send(Bytes::from_static(b"hello gateway"))
        .await
        .unwrap();
    data(&mut client, b"hello gateway").await;

    // A second peer takes over the replies.
    let other = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    other.send_to(b"me now", addr).await.unwrap();
    let new_peer = connected(&mut server).await.unwrap();
    assert_ne!(new_peer, peer);
    assert_eq!(new_peer, other.local_addr().unwrap());
    data(&mut server, b"me now").await;
    server.tx.send(Bytes::from_static(b"to you")).await.unwrap();
    let mut buf = [0u8; 16];
    let (n, from) = timeout(WAIT, other.recv_from(&mut buf))
        .await
        .unwrap()
        .unwrap();
    assert_eq!((&buf[..n], from), (&b"to you"[..], addr));

    shutdown.cancel();
    server.task.await.unwrap();
    client.task.await.unwrap();
}

#[tokio::test]
async fn udp_client_survives_an_absent_peer() {
    // A port with nobody on it: ICMP "port unreachable" comes back as errors.
    let probe = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let addr = probe.local_addr().unwrap();
    drop(probe);
    let shutdown = CancellationToken::new();
    let mut client = transport::spawn(ep(&format!("udp:{addr}")), &options(), shutdown.clone());
    connected(&mut client).await;
    for _ in 0..5 {
        client
            .tx
            .send(Bytes::from_static(b"anyone?"))
            .await
            .unwrap();
    }
    wait_until("transient errors counted", || {
        client.stats.snapshot().transient_errors >= 1
    })
    .await;
    // The peer starts: traffic flows on the same link, which never went down.
    let peer = UdpSocket::bind(addr).await.unwrap();
    client.tx.send(Bytes::from_static(b"now?")).await.unwrap();
    let mut buf = [0u8; 16];
    let (n, from) = timeout(WAIT, peer.recv_from(&mut buf))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(&buf[..n], b"now?");
    peer.send_to(b"yes", from).await.unwrap();
    data(&mut client, b"yes").await;
    assert_eq!(client.stats.snapshot().disconnects, 0);
    shutdown.cancel();
    client.task.await.unwrap();
}

/// `LinkHandle::sender` writes datagrams at once (no queue, no task hop) once the socket is
/// bound and, for `udp-listen`, a peer was heard; before that, and for a peer that is not
/// there, it drops and counts as the queue does; after shutdown nothing is sent.
#[tokio::test]
async fn udp_sender_writes_datagrams_directly_and_counts_what_it_drops() {
    let shutdown = CancellationToken::new();
    let mut server = transport::spawn(ep("udp-listen:127.0.0.1:0"), &options(), shutdown.clone());
    let addr = listening(&mut server).await;
    let to_peer = server.sender();
    // No peer yet: the queue path, dropped by the task and counted.
    to_peer.try_send(b"early").unwrap();
    wait_until("early bytes counted", || {
        server.stats.snapshot().bytes_tx_dropped == 5
    })
    .await;

    // A plain non-blocking socket, so that "already there" is what the kernel says.
    let peer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.set_nonblocking(true).unwrap();
    peer.send_to(b"hi", addr).unwrap();
    connected(&mut server).await;
    data(&mut server, b"hi").await;
    // Sent before this call returns: the datagram is already in the peer's socket.
    let mut batch = bytes::BytesMut::from(&b"one"[..]);
    to_peer.try_send_buf(&mut batch).unwrap();
    assert!(batch.is_empty());
    let mut buf = [0u8; 16];
    let (n, from) = peer
        .recv_from(&mut buf)
        .expect("datagram already delivered");
    assert_eq!((&buf[..n], from), (&b"one"[..], addr));
    assert_eq!(server.stats.snapshot().bytes_tx, 3);

    // A client link to a port with nobody on it: the ICMP errors are counted (by whichever of
    // the task's receive and the next direct send sees them first), the link stays up and
    // every byte is accounted for as sent or dropped.
    let probe = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let absent = probe.local_addr().unwrap();
    drop(probe);
    let mut client = transport::spawn(ep(&format!("udp:{absent}")), &options(), shutdown.clone());
    connected(&mut client).await;
    let to_absent = client.sender();
    let mut refused = 0;
    for _ in 0..5 {
        if to_absent.try_send(b"anyone?").is_err() {
            refused += 1;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    wait_until("transient errors counted", || {
        client.stats.snapshot().transient_errors >= 1
    })
    .await;
    let s = client.stats.snapshot();
    assert_eq!(s.bytes_tx_dropped, 7 * refused);
    assert_eq!(s.bytes_tx + s.bytes_tx_dropped, 5 * 7);
    assert_eq!(s.disconnects, 0);

    shutdown.cancel();
    server.task.await.unwrap();
    client.task.await.unwrap();
    // The tasks withdrew their sockets: nothing leaves any more.
    assert!(to_peer.try_send(b"late").is_err());
    assert!(peer.recv_from(&mut buf).is_err());
}

#[tokio::test]
async fn tcp_client_reconnects_and_reports_each_loss_once() {
    let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = probe.local_addr().unwrap();
    drop(probe);
    let shutdown = CancellationToken::new();
    let mut client = transport::spawn(ep(&format!("tcp:{addr}")), &options(), shutdown.clone());

    // Refused while the server is down: one report, many silent attempts.
    disconnected(&mut client).await;
    wait_until("several refused attempts", || {
        client.stats.snapshot().open_attempts_failed >= 3
    })
    .await;
    assert!(client.rx.is_empty());
    // Bytes handed over while down are dropped, not queued for later.
    client.tx.send(Bytes::from_static(b"stale")).await.unwrap();
    wait_until("stale bytes dropped", || {
        client.stats.snapshot().bytes_tx_dropped == 5
    })
    .await;

    let listener = TcpListener::bind(addr).await.unwrap();
    let (mut server, _) = timeout(WAIT, listener.accept()).await.unwrap().unwrap();
    assert_eq!(connected(&mut client).await, Some(addr));
    client
        .tx
        .send(Bytes::from_static(b"frame-1"))
        .await
        .unwrap();
    let mut buf = [0u8; 7];
    timeout(WAIT, server.read_exact(&mut buf))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(&buf, b"frame-1");
    server.write_all(b"downlink").await.unwrap();
    data(&mut client, b"downlink").await;

    // The server closes: one Disconnected, then back on the next accept.
    drop(server);
    disconnected(&mut client).await;
    let (mut server, _) = timeout(WAIT, listener.accept()).await.unwrap().unwrap();
    connected(&mut client).await;
    server.write_all(b"again").await.unwrap();
    data(&mut client, b"again").await;
    let s = client.stats.snapshot();
    assert_eq!((s.connects, s.disconnects), (2, 2), "{s:?}");
    shutdown.cancel();
    client.task.await.unwrap();
}

#[tokio::test]
async fn tcp_listener_takes_one_head_at_a_time_newest_wins() {
    let shutdown = CancellationToken::new();
    let mut server = transport::spawn(ep("tcp-listen:127.0.0.1:0"), &options(), shutdown.clone());
    let addr = listening(&mut server).await;

    let mut first = TcpStream::connect(addr).await.unwrap();
    assert_eq!(
        connected(&mut server).await,
        Some(first.local_addr().unwrap())
    );
    first.write_all(b"from first").await.unwrap();
    data(&mut server, b"from first").await;
    server
        .tx
        .send(Bytes::from_static(b"to first"))
        .await
        .unwrap();
    let mut buf = [0u8; 8];
    timeout(WAIT, first.read_exact(&mut buf))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(&buf, b"to first");

    // A second head connection replaces the first, which is closed.
    let mut second = TcpStream::connect(addr).await.unwrap();
    assert_eq!(
        connected(&mut server).await,
        Some(second.local_addr().unwrap())
    );
    let mut rest = Vec::new();
    let n = timeout(WAIT, first.read_to_end(&mut rest))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(n, 0, "the replaced connection is closed");
    server
        .tx
        .send(Bytes::from_static(b"to second"))
        .await
        .unwrap();
    let mut buf = [0u8; 9];
    timeout(WAIT, second.read_exact(&mut buf))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(&buf, b"to second");

    // The head goes away: reported once; the listener stays and takes the next one.
    drop(second);
    disconnected(&mut server).await;
    let mut third = TcpStream::connect(addr).await.unwrap();
    connected(&mut server).await;
    third.write_all(b"third").await.unwrap();
    data(&mut server, b"third").await;
    let s = server.stats.snapshot();
    assert_eq!((s.connects, s.disconnects), (3, 1), "{s:?}");
    shutdown.cancel();
    server.task.await.unwrap();
}

#[tokio::test]
async fn dropping_rx_stops_the_link() {
    let shutdown = CancellationToken::new();
    let mut server = transport::spawn(ep("udp-listen:127.0.0.1:0"), &options(), shutdown.clone());
    let addr = listening(&mut server).await;
    let sender = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    drop(server.rx);
    // The task notices when it next has something to deliver.
    sender.send_to(b"x", addr).await.unwrap();
    timeout(WAIT, server.task).await.unwrap().unwrap();
}

#[tokio::test]
async fn a_peer_that_stops_reading_is_dropped_after_the_write_timeout() {
    let shutdown = CancellationToken::new();
    let opts = LinkOptions {
        write_timeout: Duration::from_millis(100),
        ..options()
    };
    let mut server = transport::spawn(ep("tcp-listen:127.0.0.1:0"), &opts, shutdown.clone());
    let addr = listening(&mut server).await;
    // Connected but never reads: the kernel buffers fill, then the write stalls.
    let _stuck = TcpStream::connect(addr).await.unwrap();
    connected(&mut server).await;
    let tx = server.tx.clone();
    let feeder = tokio::spawn(async move {
        let chunk = Bytes::from(vec![0x55u8; 1 << 20]);
        for _ in 0..256 {
            if tx.send(chunk.clone()).await.is_err() {
                break;
            }
        }
    });
    match next(&mut server).await {
        LinkEvent::Disconnected { error } => {
            assert!(error.to_string().contains("write"), "{error}");
        }
        other => panic!("expected Disconnected, got {other:?}"),
    }
    // The listener is still there for the next head.
    let _next = TcpStream::connect(addr).await.unwrap();
    connected(&mut server).await;
    shutdown.cancel();
    server.task.await.unwrap();
    feeder.abort();
}

/// A [`DatagramSocket`](transport::DatagramSocket) is registered for reading only: the
/// write-readiness event that follows each datagram sent on it (when the receiver has read it
/// and the kernel frees its buffer) must not wake the runtime, which never waits to write.
/// tokio's own socket, registered for both, is woken about once per datagram (102 times for
/// 100 on an idle machine; wake-ups that fall together under load merge): the baseline shows
/// that the count sees those wake-ups.
#[cfg(target_os = "linux")]
#[test]
fn datagram_socket_is_not_woken_by_the_sends_it_makes() {
    let ours = sleeps_while_sending(|socket| async move {
        let socket = transport::DatagramSocket::from_std(socket).unwrap();
        let mut buf = [0u8; 16];
        assert!(timeout(SENDING, socket.recv_from(&mut buf)).await.is_err());
    });
    let tokio_socket = sleeps_while_sending(|socket| async move {
        let socket = UdpSocket::from_std(socket).unwrap();
        let mut buf = [0u8; 16];
        assert!(timeout(SENDING, socket.recv_from(&mut buf)).await.is_err());
    });
    assert!(ours <= 5, "{ours} sleeps while 100 datagrams were sent");
    assert!(
        tokio_socket >= 20,
        "baseline: {tokio_socket} sleeps for tokio's socket"
    );
}

/// How long [`sleeps_while_sending`] sends for, and each wait in it lasts.
#[cfg(target_os = "linux")]
const SENDING: Duration = Duration::from_millis(400);

/// Registers a connected socket with a fresh current-thread runtime through `wait`, which
/// then waits for a datagram that never comes, while another thread sends 100 datagrams on
/// the same socket (every 2 ms) and a third reads them. Returns how often the runtime's
/// thread blocked meanwhile.
#[cfg(target_os = "linux")]
fn sleeps_while_sending<F, Fut>(wait: F) -> u64
where
    F: FnOnce(std::net::UdpSocket) -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let peer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.connect(peer.local_addr().unwrap()).unwrap();
    socket.set_nonblocking(true).unwrap();
    let sender = socket.try_clone().unwrap();
    runtime.block_on(async move {
        let waiting = wait(socket);
        let reader = std::thread::spawn(move || {
            peer.set_read_timeout(Some(SENDING)).unwrap();
            let mut buf = [0u8; 16];
            while peer.recv(&mut buf).is_ok() {}
        });
        let writer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            for _ in 0..100 {
                sender.send(b"x").unwrap();
                std::thread::sleep(Duration::from_millis(2));
            }
        });
        let before = thread_sleeps();
        waiting.await;
        let sleeps = thread_sleeps() - before;
        writer.join().unwrap();
        reader.join().unwrap();
        sleeps
    })
}

/// How often this thread has blocked so far: its voluntary context switches (Linux).
#[cfg(target_os = "linux")]
fn thread_sleeps() -> u64 {
    let status = std::fs::read_to_string("/proc/thread-self/status").unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap()
}
