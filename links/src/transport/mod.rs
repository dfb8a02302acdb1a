//! Transports: supervised byte pipes that only move bytes.
//!
//! Every endpoint (serial, SPI, UDP, TCP, and the in-memory pair for tests) is driven by one
//! supervised task and seen by its user through the same [`LinkHandle`]:
//!
//! - [`LinkHandle::rx`] yields [`LinkEvent`]s: [`LinkEvent::Connected`] when the endpoint is
//!   up, [`LinkEvent::Data`] with the bytes exactly as they arrived (no framing: a frame may be
//!   split across events or several frames may share one), [`LinkEvent::Disconnected`] when it
//!   went down, and [`LinkEvent::Listening`] for server endpoints once they are bound;
//! - [`LinkHandle::tx`] takes [`Bytes`] to write. Bytes handed over while the endpoint is down
//!   are dropped and counted in [`LinkStats`] (a stale actuator command is worse than none).
//!
//! Any codec sits on top: push the `Data` bytes into the frame [`Decoder`](crate::Decoder)
//! (which resynchronises by itself after a loss) or the
//! [`NmeaParser`](crate::nmea::NmeaParser) (call its `reset` on `Disconnected` so that halves
//! of two sentences are not joined).
//!
//! # Supervision
//!
//! An I/O error never ends a link. The supervisor reports the loss **once** (one
//! `Disconnected` event and one `warn` log line), then reopens the endpoint with exponential
//! backoff ([`LinkOptions::backoff_initial`] doubling up to [`LinkOptions::backoff_max`]) until
//! it is back, reporting the failed attempts only at `debug` level; the next success is one
//! `Connected` event. A link ends only when the shared shutdown token is cancelled or the
//! receiver [`LinkHandle::rx`] is dropped.
//!
//! Channels are bounded ([`LinkOptions::channel_capacity`]): a slow consumer of `rx` applies
//! backpressure to the reading side (serial and TCP bytes then wait in the kernel, UDP
//! datagrams are dropped by the kernel); the SPI thread never blocks on the consumer and
//! counts what it had to drop instead.
//!
//! # Endpoints
//!
//! [`EndpointConfig`] parses from and prints back to strings such as `serial:/dev/ttyUSB0:115200`,
//! `udp:127.0.0.1:14600`, `udp-listen:0.0.0.0:14600`, `tcp:127.0.0.1:5000`,
//! `tcp-listen:0.0.0.0:5000` and `spi:/dev/spidev0.0?hz=100000&mode=0&size=135`; in a TOML
//! config either that string or a table with a `kind` key is accepted.

mod datagram;
mod endpoint;
pub mod memory;
pub mod ports;
mod sender;
mod serial;
mod spi;
mod tcp;
mod udp;

use std::io;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use bytes::{Bytes, BytesMut};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
pub use tokio_util::sync::CancellationToken;

pub use datagram::DatagramSocket;
pub use endpoint::{
    DEFAULT_BAUD, EndpointConfig, EndpointError, SerialConfig, SpiConfig, SpiMode, TcpConfig,
    TcpListenConfig, UdpConfig, UdpListenConfig,
};
pub use sender::{LinkSender, SendRefused};
pub use spi::SpiTxQueue;

/// What a link reports to its user, in order.
#[derive(Debug)]
pub enum LinkEvent {
    /// A server endpoint is bound and waits for its peer (TCP and UDP listen modes only).
    Listening {
        /// The bound local address (useful when the config asked for port 0).
        local_addr: SocketAddr,
    },
    /// The endpoint is up: the device is open or a peer is connected. For `udp-listen` this is
    /// sent again whenever datagrams start arriving from a different peer.
    Connected(ConnectionInfo),
    /// Bytes as they arrived; no framing is implied.
    Data(Bytes),
    /// The endpoint went down (or could not be opened the first time). Sent once per loss;
    /// the supervisor keeps reopening silently until the next [`LinkEvent::Connected`].
    Disconnected {
        /// Why the endpoint went down.
        error: TransportError,
    },
}

/// Describes a freshly connected endpoint.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConnectionInfo {
    /// Human-readable description for logs, e.g. `serial /dev/ttyUSB0 at 115200 baud`.
    pub describe: String,
    /// The local socket address, for network endpoints.
    pub local_addr: Option<SocketAddr>,
    /// The peer's socket address, for network endpoints once it is known.
    pub peer_addr: Option<SocketAddr>,
}

/// Why an endpoint went down. Carried by [`LinkEvent::Disconnected`]; never ends the link.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The device could not be opened, the socket could not be bound or the peer refused.
    #[error("cannot open {endpoint}: {source}")]
    Open {
        /// The endpoint as configured.
        endpoint: String,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// Reading failed (for a USB serial adapter typically: it was pulled out).
    #[error("{endpoint}: read failed: {source}")]
    Read {
        /// The endpoint as configured.
        endpoint: String,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// Writing failed.
    #[error("{endpoint}: write failed: {source}")]
    Write {
        /// The endpoint as configured.
        endpoint: String,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// The other side closed the stream (end of file on a serial device, FIN on TCP).
    #[error("{endpoint}: closed by the other side")]
    Closed {
        /// The endpoint as configured.
        endpoint: String,
    },
    /// An SPI transfer failed.
    #[error("{endpoint}: SPI transfer failed: {source}")]
    Transfer {
        /// The endpoint as configured.
        endpoint: String,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// The endpoint kind does not exist on this platform (SPI off Linux).
    #[error("{endpoint}: not supported on this platform")]
    Unsupported {
        /// The endpoint as configured.
        endpoint: String,
    },
}

/// Tuning shared by all transports. `Default` gives the values documented on each field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkOptions {
    /// Capacity of both the event and the outgoing channel (default 64).
    pub channel_capacity: usize,
    /// Size of one read from a stream or of the datagram buffer, bytes (default 4096).
    pub read_buffer_bytes: usize,
    /// First reopen delay after a loss (default 100 ms).
    pub backoff_initial: Duration,
    /// Cap of the doubling reopen delay (default 2 s).
    pub backoff_max: Duration,
    /// A write to a stream (serial, TCP) that has not completed after this long means the
    /// other side stopped reading: the connection is treated as lost (default 2 s).
    pub write_timeout: Duration,
}

impl Default for LinkOptions {
    fn default() -> Self {
        Self {
            channel_capacity: 64,
            read_buffer_bytes: 4096,
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_secs(2),
            write_timeout: Duration::from_secs(2),
        }
    }
}

/// Counters of one link, readable while it runs (all monotonic).
#[derive(Debug, Default)]
pub struct LinkStats {
    bytes_rx: AtomicU64,
    bytes_tx: AtomicU64,
    bytes_tx_dropped: AtomicU64,
    bytes_rx_dropped: AtomicU64,
    connects: AtomicU64,
    disconnects: AtomicU64,
    open_attempts_failed: AtomicU64,
    transient_errors: AtomicU64,
}

/// A copy of [`LinkStats`] at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStatsSnapshot {
    /// Bytes delivered as [`LinkEvent::Data`].
    pub bytes_rx: u64,
    /// Bytes written to the endpoint.
    pub bytes_tx: u64,
    /// Outgoing bytes dropped because the endpoint was down (or, for `udp-listen`, had no peer
    /// yet; for SPI, superseded by newer bytes before they could be sent).
    pub bytes_tx_dropped: u64,
    /// Received bytes dropped because the consumer was not keeping up (SPI only).
    pub bytes_rx_dropped: u64,
    /// `Connected` events sent.
    pub connects: u64,
    /// `Disconnected` events sent.
    pub disconnects: u64,
    /// Reopen attempts that failed (reported once, counted every time).
    pub open_attempts_failed: u64,
    /// Errors that did not take the endpoint down (e.g. ICMP "port unreachable" on UDP).
    pub transient_errors: u64,
}

impl LinkStats {
    /// Reads all counters.
    pub fn snapshot(&self) -> LinkStatsSnapshot {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        LinkStatsSnapshot {
            bytes_rx: get(&self.bytes_rx),
            bytes_tx: get(&self.bytes_tx),
            bytes_tx_dropped: get(&self.bytes_tx_dropped),
            bytes_rx_dropped: get(&self.bytes_rx_dropped),
            connects: get(&self.connects),
            disconnects: get(&self.disconnects),
            open_attempts_failed: get(&self.open_attempts_failed),
            transient_errors: get(&self.transient_errors),
        }
    }

    fn add(counter: &AtomicU64, n: usize) {
        counter.fetch_add(n as u64, Ordering::Relaxed);
    }
}

/// The user's end of a running link.
#[derive(Debug)]
pub struct LinkHandle {
    /// Events from the link. Dropping it stops the link.
    pub rx: mpsc::Receiver<LinkEvent>,
    /// Bytes to write to the endpoint.
    pub tx: mpsc::Sender<Bytes>,
    /// The link's counters.
    pub stats: Arc<LinkStats>,
    /// The supervising task; it finishes after shutdown or once `rx` is dropped.
    pub task: JoinHandle<()>,
    direct: Arc<sender::DirectSlot>,
}

impl LinkHandle {
    /// A sender for this link: like [`LinkHandle::tx`], but UDP datagrams leave at once from
    /// the caller's buffer, without the hop through the queue (see [`LinkSender`]).
    pub fn sender(&self) -> LinkSender {
        LinkSender::new(self.tx.clone(), self.direct.clone(), self.stats.clone())
    }
}

/// Starts the supervised task for `endpoint` and returns its handle.
///
/// Never fails: an endpoint that cannot be opened is reported as one
/// [`LinkEvent::Disconnected`] and retried with backoff. The link stops when `shutdown` is
/// cancelled or the returned [`LinkHandle::rx`] is dropped.
///
/// # Panics
///
/// Panics if called outside a tokio runtime (like `tokio::spawn`).
///
/// # Example
///
/// ```
/// # #[tokio::main(flavor = "current_thread")]
/// # async fn main() {
/// use links::transport::{self, CancellationToken, LinkEvent, LinkOptions};
///
/// let shutdown = CancellationToken::new();
/// let options = LinkOptions::default();
/// let mut server = transport::spawn("udp-listen:127.0.0.1:0".parse().unwrap(), &options, shutdown.clone());
/// let Some(LinkEvent::Listening { local_addr }) = server.rx.recv().await else { panic!() };
///
/// let client_ep = format!("udp:{local_addr}").parse().unwrap();
/// let mut client = transport::spawn(client_ep, &options, shutdown.clone());
/// assert!(matches!(client.rx.recv().await, Some(LinkEvent::Connected(_))));
/// client.tx.send(bytes::Bytes::from_static(b"$GPGGA...")).await.unwrap();
///
/// assert!(matches!(server.rx.recv().await, Some(LinkEvent::Connected(_)))); // the new peer
/// let Some(LinkEvent::Data(bytes)) = server.rx.recv().await else { panic!() };
/// assert_eq!(&bytes[..], b"$GPGGA...");
/// shutdown.cancel();
/// # }
/// ```
pub fn spawn(
    endpoint: EndpointConfig,
    options: &LinkOptions,
    shutdown: CancellationToken,
) -> LinkHandle {
    let (ctx, handle_parts) = LinkCtx::new(endpoint.to_string(), options, shutdown);
    let task = match endpoint {
        EndpointConfig::Serial(cfg) => tokio::spawn(serial::run(cfg, ctx)),
        EndpointConfig::Tcp(cfg) => tokio::spawn(tcp::run_client(cfg, ctx)),
        EndpointConfig::TcpListen(cfg) => tokio::spawn(tcp::run_server(cfg, ctx)),
        EndpointConfig::Udp(cfg) => tokio::spawn(udp::run_client(cfg, ctx)),
        EndpointConfig::UdpListen(cfg) => tokio::spawn(udp::run_listen(cfg, ctx)),
        EndpointConfig::Spi(cfg) => spi::spawn(cfg, ctx),
    };
    handle_parts.into_handle(task)
}

/// The channel ends a [`LinkCtx`] was created with, waiting for the task's join handle.
struct HandleParts {
    rx: mpsc::Receiver<LinkEvent>,
    tx: mpsc::Sender<Bytes>,
    stats: Arc<LinkStats>,
    direct: Arc<sender::DirectSlot>,
}

impl HandleParts {
    fn into_handle(self, task: JoinHandle<()>) -> LinkHandle {
        LinkHandle {
            rx: self.rx,
            tx: self.tx,
            stats: self.stats,
            task,
            direct: self.direct,
        }
    }
}

/// Up/down state as last reported, so that each transition is reported exactly once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reported {
    Nothing,
    Up,
    Down,
}

/// The consumer dropped [`LinkHandle::rx`]: the task should end.
#[derive(Debug)]
struct ConsumerGone;

/// Everything one transport task needs: its channels, shutdown token, counters and the
/// once-per-transition reporting state.
struct LinkCtx {
    name: String,
    events: mpsc::Sender<LinkEvent>,
    outgoing: mpsc::Receiver<Bytes>,
    outgoing_open: bool,
    shutdown: CancellationToken,
    stats: Arc<LinkStats>,
    reported: Reported,
    backoff: Backoff,
    read_buffer_bytes: usize,
    write_timeout: Duration,
    /// Where a datagram transport lends its socket to [`LinkSender`]s.
    direct: Arc<sender::DirectSlot>,
}

impl LinkCtx {
    fn new(
        name: String,
        options: &LinkOptions,
        shutdown: CancellationToken,
    ) -> (Self, HandleParts) {
        let capacity = options.channel_capacity.max(1);
        let (events, rx) = mpsc::channel(capacity);
        let (tx, outgoing) = mpsc::channel(capacity);
        let stats = Arc::new(LinkStats::default());
        let direct = Arc::new(sender::DirectSlot::default());
        let ctx = Self {
            name,
            events,
            outgoing,
            outgoing_open: true,
            shutdown,
            stats: stats.clone(),
            reported: Reported::Nothing,
            backoff: Backoff::new(options.backoff_initial, options.backoff_max),
            read_buffer_bytes: options.read_buffer_bytes.max(1),
            write_timeout: options.write_timeout.max(Duration::from_millis(1)),
            direct: direct.clone(),
        };
        (
            ctx,
            HandleParts {
                rx,
                tx,
                stats,
                direct,
            },
        )
    }

    async fn emit(&self, event: LinkEvent) -> Result<(), ConsumerGone> {
        // The common case, room in the channel, needs no shutdown watch.
        let event = match self.events.try_send(event) {
            Ok(()) => return Ok(()),
            Err(mpsc::error::TrySendError::Closed(_)) => return Err(ConsumerGone),
            Err(mpsc::error::TrySendError::Full(event)) => event,
        };
        tokio::select! {
            sent = self.events.send(event) => sent.map_err(|_| ConsumerGone),
            // A consumer that stopped reading must not keep the task alive past shutdown.
            () = self.shutdown.cancelled() => Err(ConsumerGone),
        }
    }

    async fn listening(&mut self, local_addr: SocketAddr) -> Result<(), ConsumerGone> {
        tracing::info!(endpoint = %self.name, %local_addr, "listening");
        self.emit(LinkEvent::Listening { local_addr }).await
    }

    /// Reports the endpoint up and resets the backoff.
    async fn connected(&mut self, info: ConnectionInfo) -> Result<(), ConsumerGone> {
        self.backoff.reset();
        self.reported = Reported::Up;
        LinkStats::add(&self.stats.connects, 1);
        tracing::info!(endpoint = %self.name, describe = %info.describe, "connected");
        self.emit(LinkEvent::Connected(info)).await
    }

    /// Reports the endpoint down, unless that was already the last report (then the failure
    /// of a reopen attempt is only counted and logged at debug level).
    async fn disconnected(&mut self, error: TransportError) -> Result<(), ConsumerGone> {
        if self.reported == Reported::Down {
            LinkStats::add(&self.stats.open_attempts_failed, 1);
            tracing::debug!(endpoint = %self.name, %error, "reopen failed");
            return Ok(());
        }
        if self.reported == Reported::Nothing {
            LinkStats::add(&self.stats.open_attempts_failed, 1);
        }
        self.reported = Reported::Down;
        LinkStats::add(&self.stats.disconnects, 1);
        tracing::warn!(endpoint = %self.name, %error, "link down; reopening with backoff");
        self.emit(LinkEvent::Disconnected { error }).await
    }

    async fn data(&self, bytes: Bytes) -> Result<(), ConsumerGone> {
        LinkStats::add(&self.stats.bytes_rx, bytes.len());
        self.emit(LinkEvent::Data(bytes)).await
    }

    fn count_tx_dropped(&self, n: usize) {
        LinkStats::add(&self.stats.bytes_tx_dropped, n);
    }

    fn count_tx(&self, n: usize) {
        LinkStats::add(&self.stats.bytes_tx, n);
    }

    fn count_transient(&self) {
        LinkStats::add(&self.stats.transient_errors, 1);
    }

    /// Next outgoing chunk, or pending forever once every sender is gone (so a `select!`
    /// branch on it simply goes quiet).
    async fn next_outgoing(&mut self) -> Bytes {
        if self.outgoing_open {
            if let Some(bytes) = self.outgoing.recv().await {
                return bytes;
            }
            self.outgoing_open = false;
        }
        std::future::pending().await
    }

    /// Waits the current backoff delay (then doubles it), dropping outgoing bytes meanwhile.
    /// Returns `false` if shutdown was requested.
    async fn wait_backoff(&mut self) -> bool {
        let delay = self.backoff.next_delay();
        let deadline = tokio::time::Instant::now() + delay;
        let shutdown = self.shutdown.clone();
        loop {
            tokio::select! {
                () = tokio::time::sleep_until(deadline) => return true,
                () = shutdown.cancelled() => return false,
                bytes = self.next_outgoing() => self.count_tx_dropped(bytes.len()),
            }
        }
    }

    fn endpoint(&self) -> String {
        self.name.clone()
    }
}

/// Exponential backoff: `initial`, doubling on every call to [`Backoff::next_delay`], capped at
/// `max`; [`Backoff::reset`] after a success.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Backoff {
    initial: Duration,
    max: Duration,
    next: Duration,
}

impl Backoff {
    /// A backoff starting at `initial` and capped at `max` (a zero `initial` is raised to 1 ms
    /// so that a dead endpoint cannot spin the CPU; `max` is at least `initial`).
    pub fn new(initial: Duration, max: Duration) -> Self {
        let initial = initial.max(Duration::from_millis(1));
        let max = max.max(initial);
        Self {
            initial,
            max,
            next: initial,
        }
    }

    /// The delay to wait now; the following call returns twice as much, up to the cap.
    pub fn next_delay(&mut self) -> Duration {
        let delay = self.next;
        self.next = (self.next * 2).min(self.max);
        delay
    }

    /// Starts again from the initial delay.
    pub fn reset(&mut self) {
        self.next = self.initial;
    }
}

/// How one connected stream session ended.
enum SessionEnd {
    /// The stream failed or closed: report it and reopen.
    Lost(TransportError),
    /// Shutdown was requested or the consumer is gone: end the task.
    Stop,
}

/// Moves bytes both ways between an open stream and the link until the stream fails.
async fn pump_stream<S>(stream: &mut S, ctx: &mut LinkCtx) -> SessionEnd
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let mut buf = BytesMut::with_capacity(ctx.read_buffer_bytes);
    // One shutdown watch for the session, not one per read.
    let shutdown = ctx.shutdown.clone().cancelled_owned();
    tokio::pin!(shutdown);
    loop {
        if buf.capacity() - buf.len() < ctx.read_buffer_bytes / 4 + 1 {
            buf.reserve(ctx.read_buffer_bytes);
        }
        tokio::select! {
            read = stream.read_buf(&mut buf) => match read {
                Ok(0) => return SessionEnd::Lost(TransportError::Closed { endpoint: ctx.endpoint() }),
                Ok(_) => {
                    if ctx.data(buf.split().freeze()).await.is_err() {
                        return SessionEnd::Stop;
                    }
                }
                Err(e) if is_transient(&e) => ctx.count_transient(),
                Err(source) => {
                    return SessionEnd::Lost(TransportError::Read { endpoint: ctx.endpoint(), source });
                }
            },
            bytes = ctx.next_outgoing() => {
                let written = write_with_timeout(stream, &bytes, ctx.write_timeout).await;
                match written {
                    Ok(()) => ctx.count_tx(bytes.len()),
                    Err(source) => {
                        ctx.count_tx_dropped(bytes.len());
                        return SessionEnd::Lost(TransportError::Write { endpoint: ctx.endpoint(), source });
                    }
                }
            }
            () = &mut shutdown => return SessionEnd::Stop,
        }
    }
}

/// Writes and flushes all of `bytes`, failing with `TimedOut` if that takes longer than
/// `limit` (a peer that stopped reading would otherwise stall the link's reads too).
async fn write_with_timeout<S: AsyncWrite + Unpin>(
    stream: &mut S,
    bytes: &[u8],
    limit: Duration,
) -> io::Result<()> {
    let write = async {
        stream.write_all(bytes).await?;
        stream.flush().await
    };
    match tokio::time::timeout(limit, write).await {
        Ok(result) => result,
        Err(_) => Err(io::Error::new(
            io::ErrorKind::TimedOut,
            format!("write did not complete within {limit:?}"),
        )),
    }
}

/// Errors after which simply reading again is right.
fn is_transient(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::Interrupted | io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
    )
}

/// The supervisor loop shared by serial and TCP client endpoints: open, pump, report the loss
/// once, back off, reopen; until shutdown.
async fn supervise_stream<S, F, Fut>(mut ctx: LinkCtx, mut open: F)
where
    S: AsyncRead + AsyncWrite + Unpin,
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<(S, ConnectionInfo), TransportError>>,
{
    loop {
        let opened = tokio::select! {
            opened = open() => opened,
            () = ctx.shutdown.cancelled() => return,
        };
        let end = match opened {
            Ok((mut stream, info)) => {
                if ctx.connected(info).await.is_err() {
                    return;
                }
                pump_stream(&mut stream, &mut ctx).await
            }
            Err(error) => SessionEnd::Lost(error),
        };
        match end {
            SessionEnd::Stop => return,
            SessionEnd::Lost(error) => {
                if ctx.disconnected(error).await.is_err() {
                    return;
                }
            }
        }
        if !ctx.wait_backoff().await {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_the_cap_and_resets() {
        let mut b = Backoff::new(Duration::from_millis(100), Duration::from_secs(2));
        let got: Vec<u128> = (0..7).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(got, [100, 200, 400, 800, 1600, 2000, 2000]);
        b.reset();
        assert_eq!(b.next_delay(), Duration::from_millis(100));
    }

    #[test]
    fn backoff_never_zero_and_cap_at_least_initial() {
        let mut b = Backoff::new(Duration::ZERO, Duration::ZERO);
        assert_eq!(b.next_delay(), Duration::from_millis(1));
        assert_eq!(b.next_delay(), Duration::from_millis(1));
    }

    #[tokio::test]
    async fn disconnect_reported_once_per_loss() {
        let (mut ctx, mut parts) = LinkCtx::new(
            "test".into(),
            &LinkOptions::default(),
            CancellationToken::new(),
        );
        let err = || TransportError::Closed {
            endpoint: "test".into(),
        };
        ctx.disconnected(err()).await.unwrap();
        ctx.disconnected(err()).await.unwrap();
        ctx.disconnected(err()).await.unwrap();
        ctx.connected(ConnectionInfo {
            describe: "up".into(),
            local_addr: None,
            peer_addr: None,
        })
        .await
        .unwrap();
        ctx.disconnected(err()).await.unwrap();
        ctx.disconnected(err()).await.unwrap();
        drop(ctx);
        let mut kinds = Vec::new();
        while let Some(ev) = parts.rx.recv().await {
            kinds.push(match ev {
                LinkEvent::Connected(_) => "up",
                LinkEvent::Disconnected { .. } => "down",
                _ => "other",
            });
        }
        assert_eq!(kinds, ["down", "up", "down"]);
        let s = parts.stats.snapshot();
        assert_eq!(
            (s.connects, s.disconnects, s.open_attempts_failed),
            (1, 2, 4)
        );
    }
}
