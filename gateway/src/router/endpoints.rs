//! The endpoint tasks: one supervised task per configured endpoint, reporting
//! [`RouterEvent`]s.
//!
//! - UDP client, TCP client and serial ride on `links::transport` (which already supervises
//!   and reopens them with backoff); each is one client for the whole run, and bytes queued
//!   while it is down are dropped and counted by links.
//! - The UDP server (one socket, many peers) and the TCP server (many connections) use tokio
//!   sockets directly, because each peer/connection is a client of its own with its own send
//!   queue and writer task. Their sockets are bound by the caller ([`bind`]) so tests can bind
//!   port 0 and read the address back.
//!
//! Every reader feeds its own [`MavParser`]; rejected input is counted per client and logged
//! at warn at most every 10 s per client.
//!
//! A serial endpoint marked as a radio modem gets the router's batches itself and writes
//! them through a [`RadioShaper`] (byte budget, priorities, telemetry thinning), fed with the
//! RADIO_STATUS frames its reader sees; the router's queue to it never fills, so the radio
//! never holds up the router, the head link or the other endpoints.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use bytes::Bytes;
use links::transport::{
    self, CancellationToken, DatagramSocket, EndpointConfig, LinkEvent, LinkOptions, LinkSender,
    SerialConfig, TcpConfig, UdpConfig,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use super::radio::{self, RadioSettings, RadioShaper};
use super::signing::{self, SharedSigner};
use super::{ClientPolicy, ClientStats, MavParser, Parsed, RouterEvent};
use crate::config::MavEndpointConfig;
use crate::vehicle::EndpointId;

/// An endpoint ready to run: servers already bound.
#[derive(Debug)]
pub enum BoundEndpoint {
    /// Driven by a links transport (UDP client, TCP client, serial).
    Link {
        /// What links should open.
        endpoint: EndpointConfig,
        /// The endpoint as configured, for logs.
        name: String,
        /// A serial radio modem's shaping, if any.
        radio: Option<RadioSettings>,
        /// Its clients' signing policy.
        policy: ClientPolicy,
    },
    /// A bound UDP server socket and its clients' signing policy.
    UdpServer(DatagramSocket, ClientPolicy),
    /// A bound TCP listener and its clients' signing policy.
    TcpServer(TcpListener, ClientPolicy),
}

impl BoundEndpoint {
    /// The local address of a server endpoint.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match self {
            Self::Link { .. } => None,
            Self::UdpServer(s, _) => s.local_addr().ok(),
            Self::TcpServer(l, _) => l.local_addr().ok(),
        }
    }
}

/// Why an endpoint could not be prepared.
#[derive(Debug, thiserror::Error)]
#[error("cannot bind {endpoint}: {source}")]
pub struct BindError {
    /// The endpoint as configured.
    pub endpoint: String,
    /// The operating system's error.
    #[source]
    pub source: std::io::Error,
}

/// Binds the server endpoints of `configs` (the others are opened by their tasks).
///
/// # Errors
/// [`BindError`] for the first server address that cannot be bound.
pub async fn bind(configs: &[MavEndpointConfig]) -> Result<Vec<BoundEndpoint>, BindError> {
    let mut out = Vec::with_capacity(configs.len());
    for cfg in configs {
        let err = |source| BindError {
            endpoint: cfg.to_string(),
            source,
        };
        out.push(match cfg {
            MavEndpointConfig::UdpServer(c) => {
                BoundEndpoint::UdpServer(DatagramSocket::bind(c.bind).map_err(err)?, cfg.policy())
            }
            MavEndpointConfig::TcpServer(c) => BoundEndpoint::TcpServer(
                TcpListener::bind(c.bind).await.map_err(err)?,
                cfg.policy(),
            ),
            MavEndpointConfig::UdpClient(c) => BoundEndpoint::Link {
                endpoint: EndpointConfig::Udp(UdpConfig { peer: c.address }),
                name: cfg.to_string(),
                radio: None,
                policy: cfg.policy(),
            },
            MavEndpointConfig::TcpClient(c) => BoundEndpoint::Link {
                endpoint: EndpointConfig::Tcp(TcpConfig { peer: c.address }),
                name: cfg.to_string(),
                radio: None,
                policy: cfg.policy(),
            },
            MavEndpointConfig::Serial(c) => BoundEndpoint::Link {
                endpoint: EndpointConfig::Serial(SerialConfig {
                    path: c.path.clone(),
                    baud: c.baud,
                }),
                name: cfg.to_string(),
                radio: c.radio_settings(),
                policy: cfg.policy(),
            },
        });
    }
    Ok(out)
}

/// Settings shared by the endpoint tasks.
#[derive(Debug, Clone)]
pub struct EndpointOptions {
    /// Send queue per client, messages.
    pub queue_len: usize,
    /// A UDP server peer silent this long is dropped.
    pub peer_timeout: Duration,
    /// The vehicle's (system, component): a radio sequences and signs these frames itself.
    pub own_ids: (u8, u8),
    /// The router's signer, for the radios.
    pub signer: SharedSigner,
}

/// Hands out client ids, unique for the gateway's lifetime.
#[derive(Debug, Default, Clone)]
pub struct IdAllocator(Arc<AtomicU32>);

impl IdAllocator {
    /// The next id.
    pub fn next(&self) -> EndpointId {
        EndpointId(self.0.fetch_add(1, Ordering::Relaxed))
    }
}

/// Starts one task per endpoint.
pub fn spawn_all(
    bound: Vec<BoundEndpoint>,
    options: &EndpointOptions,
    events: mpsc::Sender<RouterEvent>,
    shutdown: &CancellationToken,
) -> Vec<JoinHandle<()>> {
    let ids = IdAllocator::default();
    bound
        .into_iter()
        .map(|b| {
            let ctx = |policy| Ctx {
                ids: ids.clone(),
                events: events.clone(),
                options: options.clone(),
                shutdown: shutdown.clone(),
                policy,
            };
            match b {
                BoundEndpoint::Link {
                    endpoint,
                    name,
                    radio,
                    policy,
                } => tokio::spawn(run_link(endpoint, name, radio, ctx(policy))),
                BoundEndpoint::UdpServer(s, policy) => tokio::spawn(run_udp_server(s, ctx(policy))),
                BoundEndpoint::TcpServer(l, policy) => tokio::spawn(run_tcp_server(l, ctx(policy))),
            }
        })
        .collect()
}

#[derive(Clone)]
struct Ctx {
    ids: IdAllocator,
    events: mpsc::Sender<RouterEvent>,
    options: EndpointOptions,
    shutdown: CancellationToken,
    policy: ClientPolicy,
}

/// One client's receive side: parser, counters, rate-limited warnings.
struct Reader {
    id: EndpointId,
    name: String,
    parser: MavParser,
    stats: Arc<ClientStats>,
    rejected_reported: u64,
    last_warn: Option<Instant>,
    /// The last RADIO_STATUS received (txbuf, rssi, remrssi), until taken.
    radio_status: Option<(u8, u8, u8)>,
}

impl Reader {
    fn new(id: EndpointId, name: String, stats: Arc<ClientStats>) -> Self {
        Self {
            id,
            name,
            parser: MavParser::new(),
            stats,
            rejected_reported: 0,
            last_warn: None,
            radio_status: None,
        }
    }

    /// Called when no bytes came for [`STALL`] while a frame was unfinished.
    async fn stalled(&mut self, events: &mpsc::Sender<RouterEvent>) -> bool {
        for parsed in self.parser.resync() {
            if !self.hand_on(parsed, events).await {
                return false;
            }
        }
        self.feed(&[], false, events).await
    }

    /// Hands a parsed frame to the router, in the order the frames arrived; `false` if the
    /// router is gone.
    async fn hand_on(&mut self, parsed: Parsed, events: &mpsc::Sender<RouterEvent>) -> bool {
        let event = match parsed {
            Parsed::Frame(frame) => {
                if let mavlink::dialects::development::MavMessage::RADIO_STATUS(r) = &frame.msg {
                    self.radio_status = Some((r.txbuf, r.rssi, r.remrssi));
                }
                RouterEvent::Frame {
                    id: self.id,
                    frame: Box::new(frame),
                }
            }
            Parsed::Undecoded(frame) => RouterEvent::Undecoded { id: self.id, frame },
        };
        events.send(event).await.is_ok()
    }

    /// Parses `data`; `datagram` resets the parser after it (a datagram holds whole frames).
    /// Returns `false` if the router is gone.
    async fn feed(
        &mut self,
        data: &[u8],
        datagram: bool,
        events: &mpsc::Sender<RouterEvent>,
    ) -> bool {
        self.parser.push(data);
        while let Some(parsed) = self.parser.next() {
            if !self.hand_on(parsed, events).await {
                return false;
            }
        }
        if datagram {
            self.parser.reset();
        }
        let c = self.parser.counters();
        self.stats.set_parser(&c);
        let rejected = c.rejected();
        if rejected > self.rejected_reported
            && self
                .last_warn
                .is_none_or(|t| t.elapsed() >= Duration::from_secs(10))
        {
            tracing::warn!(
                client = %self.name,
                garbage_bytes = c.garbage_bytes,
                bad_crc = c.bad_crc,
                unknown_id = c.unknown_id,
                bad_flags = c.bad_flags,
                "bad MAVLink input (counted, skipped)"
            );
            self.rejected_reported = rejected;
            self.last_warn = Some(Instant::now());
        }
        true
    }
}

async fn run_link(endpoint: EndpointConfig, name: String, radio: Option<RadioSettings>, ctx: Ctx) {
    let options = LinkOptions {
        channel_capacity: ctx.options.queue_len,
        ..LinkOptions::default()
    };
    let link = transport::spawn(endpoint, &options, ctx.shutdown.clone());
    run_link_handle(link, name, radio, ctx).await;
}

/// The client of one links transport (any [`transport::LinkHandle`], a memory pair in tests).
async fn run_link_handle(
    mut link: transport::LinkHandle,
    name: String,
    radio: Option<RadioSettings>,
    ctx: Ctx,
) {
    let id = ctx.ids.next();
    let stats = Arc::new(ClientStats::default());
    // A radio gets the router's batches itself and paces them out; other links take them
    // straight into links' writer.
    let (router_tx, mut radio_rx) = match radio {
        Some(_) => {
            let (tx, rx) = mpsc::channel(ctx.options.queue_len);
            (LinkSender::from(tx), Some(rx))
        }
        None => (link.sender(), None),
    };
    let mut shaper = radio.map(RadioShaper::new);
    let mut finaliser = Finaliser {
        own: ctx.options.own_ids,
        sequence: 0,
        signing: ctx.policy.signing,
        link_id: (id.0 & 0xFF) as u8,
        signer: ctx.options.signer.clone(),
    };
    if let Some(s) = &mut shaper {
        // Known before the first frame is offered: the vehicle's telemetry goes first.
        s.set_own_overhead(finaliser.own, finaliser.overhead());
        tracing::info!(
            client = %name,
            budget_bytes_s = s.settings().budget_bytes_s,
            radio_status = s.settings().honour_radio_status,
            "radio link"
        );
    }
    if ctx
        .events
        .send(RouterEvent::Added {
            id,
            name: name.clone(),
            tx: router_tx,
            stats: stats.clone(),
            policy: ctx.policy,
        })
        .await
        .is_err()
    {
        return;
    }
    let clock = tokio::time::Instant::now();
    let now_us = move || clock.elapsed().as_micros() as u64;
    let mut reader = Reader::new(id, name.clone(), stats);
    let mut radio_log = RadioLog::default();
    loop {
        let next_send = shaper.as_ref().and_then(|s| s.next_send_us(now_us()));
        let event = tokio::select! {
            event = link.rx.recv() => event,
            () = stall_timer(reader.parser.pending() > 0) => {
                if !reader.stalled(&ctx.events).await {
                    break;
                }
                continue;
            }
            batch = recv_some(&mut radio_rx) => {
                let (Some(batch), Some(s)) = (batch, shaper.as_mut()) else { break };
                let t = now_us();
                for frame in radio::split_frames(&batch) {
                    s.offer(frame, t);
                }
                radio_send(s, &mut finaliser, &link.tx, t);
                radio_log.maybe_log(&name, s);
                continue;
            }
            () = sleep_until_us(clock, next_send) => {
                if let Some(s) = shaper.as_mut() {
                    radio_send(s, &mut finaliser, &link.tx, now_us());
                }
                continue;
            }
        };
        let Some(event) = event else { break };
        match event {
            LinkEvent::Data(bytes) => {
                if !reader.feed(&bytes, false, &ctx.events).await {
                    break;
                }
                if let (Some((txbuf, rssi, remrssi)), Some(s)) =
                    (reader.radio_status.take(), shaper.as_mut())
                {
                    s.radio_status(txbuf, rssi, remrssi);
                }
            }
            LinkEvent::Disconnected { .. } => reader.parser.reset(),
            LinkEvent::Connected(info) => {
                tracing::debug!(client = %name, "{}", info.describe);
            }
            LinkEvent::Listening { .. } => {}
        }
    }
    if let Some(s) = &shaper {
        tracing::info!(client = %name, "{}", s.stats());
    }
    let _ = ctx.events.send(RouterEvent::Removed { id }).await;
}

/// Gives the vehicle's frames on a radio their sequence number (contiguous over what is
/// actually sent) and, if the endpoint signs and a key is present, their signature.
struct Finaliser {
    own: (u8, u8),
    sequence: u8,
    signing: super::SigningMode,
    link_id: u8,
    signer: SharedSigner,
}

impl Finaliser {
    /// The signature bytes each of the vehicle's frames will gain now.
    fn overhead(&self) -> usize {
        let keyed = signing::lock(&self.signer)
            .as_ref()
            .is_some_and(signing::Signer::has_key);
        if keyed && self.signing != super::SigningMode::Off {
            signing::SIGNATURE_LEN
        } else {
            0
        }
    }

    fn finalise(&mut self, frame: Bytes) -> Bytes {
        let Some((sys, comp, msg_id, len)) = radio::frame_info(&frame) else {
            return frame;
        };
        // The vehicle's frames come unsigned, as MAVLink 2 or (to a MAVLink 1 radio) 1.
        let v2 = frame[0] == super::parser::STX_V2;
        if (sys, comp) != self.own || (v2 && frame[2] & 0x01 != 0) || len != frame.len() {
            return frame;
        }
        use mavlink::Message as _;
        let extra_crc = mavlink::dialects::development::MavMessage::extra_crc(msg_id);
        let mut buf = bytes::BytesMut::with_capacity(frame.len() + signing::SIGNATURE_LEN);
        buf.extend_from_slice(&frame);
        super::set_sequence(&mut buf, self.sequence, extra_crc);
        self.sequence = self.sequence.wrapping_add(1);
        if v2 && self.signing != super::SigningMode::Off {
            if let Some(s) = signing::lock(&self.signer).as_mut() {
                let now = signing::timestamp_of(std::time::SystemTime::now());
                s.sign_in_place(&mut buf, 0, extra_crc, self.link_id, now);
            }
        }
        buf.freeze()
    }
}

/// Writes what the radio's budget allows now, as one chunk.
fn radio_send(
    shaper: &mut RadioShaper,
    finaliser: &mut Finaliser,
    tx: &mpsc::Sender<Bytes>,
    now_us: u64,
) {
    shaper.set_own_overhead(finaliser.own, finaliser.overhead());
    let frames = shaper.poll_with(now_us, |f| finaliser.finalise(f));
    if frames.is_empty() {
        return;
    }
    let chunk = if frames.len() == 1 {
        frames.into_iter().next().unwrap_or_default()
    } else {
        let mut b = bytes::BytesMut::with_capacity(frames.iter().map(Bytes::len).sum());
        for f in &frames {
            b.extend_from_slice(f);
        }
        b.freeze()
    };
    // links counts what its writer cannot take (a stuck port).
    let _ = tx.try_send(chunk);
}

/// Logs a radio's counters when its thinning or drops change notably, at most every 10 s.
#[derive(Default)]
struct RadioLog {
    last: Option<Instant>,
    scale: f64,
    dropped: u64,
}

impl RadioLog {
    fn maybe_log(&mut self, name: &str, shaper: &RadioShaper) {
        if self
            .last
            .is_some_and(|t| t.elapsed() < Duration::from_secs(10))
        {
            return;
        }
        let stats = shaper.stats();
        let first = self.last.is_none();
        let scale_moved = (stats.scale - self.scale).abs() > 0.25 * self.scale.max(0.05);
        let dropped = stats.dropped_total() > self.dropped;
        if (first && stats.scale < 1.0) || (!first && (scale_moved || dropped)) {
            tracing::info!(client = %name, "{stats}");
            self.last = Some(Instant::now());
            self.scale = stats.scale;
            self.dropped = stats.dropped_total();
        } else if first {
            self.scale = stats.scale;
        }
    }
}

/// The next event of an optional channel; pending forever without one.
pub(crate) async fn recv_some<T>(rx: &mut Option<mpsc::Receiver<T>>) -> Option<T> {
    match rx {
        Some(rx) => rx.recv().await,
        None => std::future::pending().await,
    }
}

/// Sleeps until `at_us` on `clock`, or for ever if `None`.
async fn sleep_until_us(clock: tokio::time::Instant, at_us: Option<u64>) {
    match at_us {
        Some(t) => tokio::time::sleep_until(clock + Duration::from_micros(t)).await,
        None => std::future::pending().await,
    }
}

/// A stream reader that waited this long in the middle of a frame gives up on it
/// ([`MavParser::resync`]); the longest frame takes 49 ms at 57600 baud.
const STALL: Duration = Duration::from_millis(250);

/// A future that fires [`STALL`] from now if the reader has an unfinished frame, else never.
async fn stall_timer(pending: bool) {
    if pending {
        tokio::time::sleep(STALL).await;
    } else {
        std::future::pending::<()>().await;
    }
}

struct UdpPeer {
    id: EndpointId,
    reader: Reader,
    last_rx: Instant,
}

async fn run_udp_server(socket: DatagramSocket, ctx: Ctx) {
    let socket = Arc::new(socket);
    let local = socket
        .local_addr()
        .map_or_else(|_| "?".to_owned(), |a| a.to_string());
    tracing::info!(endpoint = %format!("udp-server {local}"), "listening");
    let mut peers: std::collections::HashMap<SocketAddr, UdpPeer> = Default::default();
    let mut buf = vec![0u8; 65_536];
    let mut sweep = tokio::time::interval(Duration::from_secs(1));
    loop {
        tokio::select! {
            _ = ctx.shutdown.cancelled() => break,
            _ = sweep.tick() => {
                let timeout = ctx.options.peer_timeout;
                let stale: Vec<SocketAddr> = peers
                    .iter()
                    .filter(|(_, p)| p.last_rx.elapsed() > timeout)
                    .map(|(a, _)| *a)
                    .collect();
                for addr in stale {
                    if let Some(p) = peers.remove(&addr) {
                        tracing::info!(client = %p.reader.name, "UDP peer silent, dropped");
                        let _ = ctx.events.send(RouterEvent::Removed { id: p.id }).await;
                    }
                }
            }
            received = socket.recv_from(&mut buf) => {
                let (n, addr) = match received {
                    Ok(r) => r,
                    Err(e) => {
                        // ICMP errors from a peer gone away; the socket itself is fine.
                        tracing::debug!(error = %e, "udp-server receive error");
                        continue;
                    }
                };
                if let std::collections::hash_map::Entry::Vacant(slot) = peers.entry(addr) {
                    let id = ctx.ids.next();
                    let name = format!("udp-server {local} peer {addr}");
                    let stats = Arc::new(ClientStats::default());
                    // Datagrams to the peer leave from the router's flush at once.
                    let tx = match LinkSender::datagram(&socket, addr) {
                        Ok(tx) => tx,
                        Err(e) => {
                            tracing::warn!(client = %name, error = %e, "UDP peer ignored: socket not duplicated");
                            continue;
                        }
                    };
                    tracing::info!(client = %name, "new UDP peer");
                    if ctx.events.send(RouterEvent::Added { id, name: name.clone(), tx, stats: stats.clone(), policy: ctx.policy }).await.is_err() {
                        break;
                    }
                    slot.insert(UdpPeer { id, reader: Reader::new(id, name, stats), last_rx: Instant::now() });
                }
                let Some(peer) = peers.get_mut(&addr) else { continue };
                peer.last_rx = Instant::now();
                if !peer.reader.feed(&buf[..n], true, &ctx.events).await {
                    break;
                }
            }
        }
    }
}

async fn run_tcp_server(listener: TcpListener, ctx: Ctx) {
    let local = listener
        .local_addr()
        .map_or_else(|_| "?".to_owned(), |a| a.to_string());
    tracing::info!(endpoint = %format!("tcp-server {local}"), "listening");
    loop {
        tokio::select! {
            _ = ctx.shutdown.cancelled() => return,
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    let _ = stream.set_nodelay(true);
                    let name = format!("tcp-server {local} client {peer}");
                    tokio::spawn(run_tcp_client(stream, name, ctx.clone()));
                }
                Err(e) => {
                    // Out of descriptors and the like: wait a little instead of spinning.
                    tracing::warn!(error = %e, "tcp-server accept failed");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }
    }
}

async fn run_tcp_client(stream: TcpStream, name: String, ctx: Ctx) {
    let id = ctx.ids.next();
    let stats = Arc::new(ClientStats::default());
    let (tx, mut rx) = mpsc::channel::<Bytes>(ctx.options.queue_len);
    tracing::info!(client = %name, "TCP client connected");
    if ctx
        .events
        .send(RouterEvent::Added {
            id,
            name: name.clone(),
            tx: tx.into(),
            stats: stats.clone(),
            policy: ctx.policy,
        })
        .await
        .is_err()
    {
        return;
    }
    let (mut read, mut write) = stream.into_split();
    let done = ctx.shutdown.child_token();
    let writer_done = done.clone();
    let writer = tokio::spawn(async move {
        loop {
            tokio::select! {
                _ = writer_done.cancelled() => return,
                next = rx.recv() => {
                    let Some(bytes) = next else { return };
                    if write.write_all(&bytes).await.is_err() {
                        writer_done.cancel();
                        return;
                    }
                }
            }
        }
    });
    let mut reader = Reader::new(id, name.clone(), stats);
    let mut buf = vec![0u8; 4096];
    loop {
        tokio::select! {
            _ = done.cancelled() => break,
            () = stall_timer(reader.parser.pending() > 0) => {
                if !reader.stalled(&ctx.events).await {
                    break;
                }
            }
            n = read.read(&mut buf) => match n {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    if !reader.feed(&buf[..n], false, &ctx.events).await {
                        break;
                    }
                }
            }
        }
    }
    done.cancel();
    let _ = writer.await;
    tracing::info!(client = %name, "TCP client disconnected");
    let _ = ctx.events.send(RouterEvent::Removed { id }).await;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::router::signing::{Signer, SignerFiles, SigningKey, timestamp_of};
    use crate::router::{MavParser, SigningMode, encode_v2};
    use mavlink::MavHeader;
    use mavlink::dialects::development::{HEARTBEAT_DATA, MavMessage};

    fn frame(sys: u8) -> Bytes {
        encode_v2(
            MavHeader {
                system_id: u32::from(sys),
                component_id: 1,
                sequence: 0,
            },
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        )
    }

    fn signer() -> Signer {
        Signer::new(
            Some(SigningKey::new([3; 32])),
            SignerFiles {
                key: None,
                timestamp: None,
            },
            0,
            timestamp_of(std::time::SystemTime::now()),
        )
    }

    /// A radio endpoint task over an in-memory link: what it writes stays within the budget,
    /// and a RADIO_STATUS read from the link slows its telemetry down.
    #[tokio::test]
    async fn a_radio_endpoint_keeps_to_its_budget_and_hears_radio_status() {
        use mavlink::dialects::development::{ATTITUDE_DATA, RADIO_STATUS_DATA};
        let shutdown = CancellationToken::new();
        let (ours, mut far) = transport::memory::pair(&LinkOptions::default(), shutdown.clone());
        let (events_tx, mut events) = mpsc::channel(64);
        let ctx = Ctx {
            ids: IdAllocator::default(),
            events: events_tx,
            options: EndpointOptions {
                queue_len: 64,
                peer_timeout: Duration::from_secs(30),
                own_ids: (1, 1),
                signer: SharedSigner::default(),
            },
            shutdown: shutdown.clone(),
            policy: ClientPolicy {
                shaped: true,
                ..ClientPolicy::default()
            },
        };
        let settings = RadioSettings::from_baud(4_800); // 480 B/s, burst 280 B
        let task = tokio::spawn(run_link_handle(ours, "radio".into(), Some(settings), ctx));
        let Some(RouterEvent::Added { tx, .. }) = events.recv().await else {
            panic!("no client")
        };
        let attitude = encode_v2(
            MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            },
            &MavMessage::ATTITUDE(ATTITUDE_DATA::default()),
        );
        // 50 Hz ATTITUDE (≈ 1.6 kB/s offered) for 2 s, counting what comes out.
        let mut got = 0usize;
        let start = tokio::time::Instant::now();
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        let count = |far: &mut transport::LinkHandle| {
            let mut n = 0;
            while let Ok(ev) = far.rx.try_recv() {
                if let LinkEvent::Data(b) = ev {
                    n += b.len();
                }
            }
            n
        };
        while start.elapsed() < Duration::from_secs(2) {
            tick.tick().await;
            tx.try_send(&attitude).unwrap();
            got += count(&mut far);
        }
        let elapsed = start.elapsed().as_secs_f64();
        assert!(
            got as f64 <= 480.0 * elapsed + 280.0 + 64.0,
            "{got} B in {elapsed} s"
        );
        assert!(
            got as f64 >= 480.0 * elapsed * 0.5,
            "{got} B in {elapsed} s"
        );
        // The radio reports a nearly full buffer several times: telemetry nearly stops.
        let status = encode_v2(
            MavHeader {
                system_id: 51,
                component_id: 68,
                sequence: 0,
            },
            &MavMessage::RADIO_STATUS(RADIO_STATUS_DATA {
                txbuf: 5,
                ..Default::default()
            }),
        );
        for _ in 0..30 {
            far.tx.send(status.clone()).await.unwrap();
        }
        // Its RADIO_STATUS also went to the router, unchanged.
        let mut routed = 0;
        while routed < 30 {
            match tokio::time::timeout(Duration::from_secs(2), events.recv()).await {
                Ok(Some(RouterEvent::Frame { frame, .. })) => {
                    assert!(matches!(frame.msg, MavMessage::RADIO_STATUS(_)));
                    routed += 1;
                }
                other => panic!("{other:?}"),
            }
        }
        let start = tokio::time::Instant::now();
        let mut slow = 0usize;
        while start.elapsed() < Duration::from_secs(1) {
            tick.tick().await;
            tx.try_send(&attitude).unwrap();
            slow += count(&mut far);
        }
        // 30 × 60 ms of slowdown (capped at 2 s): at most a frame or two in that second.
        assert!(slow <= 3 * attitude.len(), "{slow}");
        shutdown.cancel();
        drop(tx);
        let _ = task.await;
    }

    #[test]
    fn the_radio_sequences_and_signs_the_vehicles_frames_as_they_leave() {
        let shared = SharedSigner::default();
        let mut f = Finaliser {
            own: (1, 1),
            sequence: 0,
            signing: SigningMode::Require,
            link_id: 9,
            signer: shared.clone(),
        };
        assert_eq!(f.overhead(), 0);
        // No key: sequenced, unsigned.
        let a = f.finalise(frame(1));
        let b = f.finalise(frame(1));
        let mut p = MavParser::new();
        p.push(&a);
        p.push(&b);
        let seqs: Vec<u8> = std::iter::from_fn(|| p.next_frame())
            .map(|x| x.header.sequence)
            .collect();
        assert_eq!(seqs, [0, 1]);
        // With a key: signed, verifiable, link id of the client.
        *signing::lock(&shared) = Some(signer());
        assert_eq!(f.overhead(), signing::SIGNATURE_LEN);
        let c = f.finalise(frame(1));
        assert!(signing::is_signed(&c));
        assert_eq!(c[c.len() - 13], 9);
        assert_eq!(c[4], 2);
        assert_eq!(signer().verify(&c), Ok(()));
        // Forwarded frames of other systems pass untouched.
        let other = frame(42);
        assert_eq!(f.finalise(other.clone()), other);
        // A MAVLink 1 radio's frames (the router queues them as MAVLink 1): sequenced with a
        // good CRC, never signed, even with the key.
        let v1 = super::super::parser::encode_v1(
            MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 200,
            },
            &MavMessage::HEARTBEAT(Default::default()),
        );
        let d = f.finalise(v1.clone());
        assert_eq!(d.len(), v1.len(), "unsigned");
        let mut p = MavParser::new();
        p.push(&d);
        let x = p.next_frame().expect("a good MAVLink 1 frame");
        assert_eq!(
            (x.version, x.header.sequence),
            (mavlink::MavlinkVersion::V1, 3)
        );
    }
}
