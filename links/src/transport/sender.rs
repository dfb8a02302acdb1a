//! [`LinkSender`]: the sending end of a link, with a direct path for datagram transports.
//!
//! Every link takes outgoing bytes through its bounded queue, which its task drains. For the
//! UDP transports the task does nothing but hand each chunk to the kernel, so the hop through
//! the queue (a channel operation, a task wake-up, an allocation per chunk) is all overhead:
//! once a UDP socket is bound (and, for `udp-listen`, a peer has been heard) the task
//! publishes a clone of its socket here, and [`LinkSender::try_send`] writes the datagram at
//! once from the caller's buffer, without blocking. The semantics are the queue's: a datagram
//! that the kernel cannot take now (`EWOULDBLOCK`), or that the endpoint refuses (ICMP "port
//! unreachable"), is dropped and counted in [`LinkStats`], never waited for. Streams (serial,
//! TCP) and the SPI thread keep the queue: they need a writer that handles partial writes.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::{Arc, Mutex, PoisonError};

use bytes::{Bytes, BytesMut};
use tokio::sync::mpsc;

use super::LinkStats;
use super::datagram::DatagramSocket;

/// A UDP socket the transport task lent out for direct sends: connected (`peer` unset) or
/// sending to the last peer heard.
#[derive(Debug)]
pub(super) struct DirectSocket {
    pub(super) socket: UdpSocket,
    pub(super) peer: Option<SocketAddr>,
}

/// The slot a datagram transport task publishes its socket in; shared with every
/// [`LinkSender`] of the link.
#[derive(Debug, Default)]
pub(super) struct DirectSlot {
    socket: Mutex<Option<DirectSocket>>,
}

impl DirectSlot {
    /// Lends `socket` (non-blocking) for direct sends, or withdraws it with `None`.
    pub(super) fn set(&self, socket: Option<DirectSocket>) {
        *self.socket.lock().unwrap_or_else(PoisonError::into_inner) = socket;
    }
}

/// Withdraws the socket from the slot when the transport task ends (or its socket is closed),
/// so that nothing is sent on a link that stopped.
pub(super) struct DirectGuard(pub(super) Arc<DirectSlot>);

impl Drop for DirectGuard {
    fn drop(&mut self) {
        self.0.set(None);
    }
}

/// Why [`LinkSender::try_send`] did not send.
#[derive(Debug, thiserror::Error)]
pub enum SendRefused {
    /// The link's queue is full (the endpoint is slower than its producer).
    #[error("the link's send queue is full")]
    Full,
    /// The link's task has ended.
    #[error("the link has ended")]
    Closed,
    /// The kernel refused the datagram (its buffer is full, or the peer is unreachable).
    #[error("datagram not sent: {0}")]
    Datagram(io::Error),
}

/// The sending end of a link; cheap to clone. Every refusal is already counted in the link's
/// [`LinkStats`] (`bytes_tx_dropped`) when the link has them.
#[derive(Debug, Clone)]
pub struct LinkSender {
    queue: mpsc::Sender<Bytes>,
    direct: Option<(Arc<DirectSlot>, Arc<LinkStats>)>,
}

impl LinkSender {
    pub(super) fn new(
        queue: mpsc::Sender<Bytes>,
        direct: Arc<DirectSlot>,
        stats: Arc<LinkStats>,
    ) -> Self {
        Self {
            queue,
            direct: Some((direct, stats)),
        }
    }

    /// Sends `bytes` as one chunk (one datagram on UDP) without waiting: directly on a datagram
    /// socket the transport has lent, else through the link's queue (one copy).
    ///
    /// # Errors
    /// [`SendRefused`] if the chunk was dropped.
    pub fn try_send(&self, bytes: &[u8]) -> Result<(), SendRefused> {
        if let Some(sent) = self.try_direct(bytes) {
            return sent;
        }
        self.queue_send(Bytes::copy_from_slice(bytes))
    }

    /// As [`LinkSender::try_send`] with the whole of `buf`, which is empty afterwards either
    /// way. The direct path keeps `buf`'s allocation for the next chunk; the queue path hands
    /// the bytes over without a copy.
    ///
    /// # Errors
    /// [`SendRefused`] if the chunk was dropped.
    pub fn try_send_buf(&self, buf: &mut BytesMut) -> Result<(), SendRefused> {
        if let Some(sent) = self.try_direct(buf) {
            buf.clear();
            return sent;
        }
        self.queue_send(buf.split().freeze())
    }

    /// A sender that writes every chunk as one datagram to `peer` on (a duplicate of)
    /// `socket` at once, without a queue or a task: for a server socket shared by many peers.
    /// Refusals are counted in the returned sender's own [`LinkStats`] only.
    ///
    /// # Errors
    /// The operating system's error if the socket cannot be duplicated.
    pub fn datagram(socket: &DatagramSocket, peer: SocketAddr) -> io::Result<Self> {
        let socket = socket.duplicate()?;
        let slot = Arc::new(DirectSlot::default());
        slot.set(Some(DirectSocket {
            socket,
            peer: Some(peer),
        }));
        // No queue behind it: the channel is closed from the start.
        let (queue, _) = mpsc::channel(1);
        Ok(Self {
            queue,
            direct: Some((slot, Arc::new(LinkStats::default()))),
        })
    }

    fn queue_send(&self, bytes: Bytes) -> Result<(), SendRefused> {
        self.queue.try_send(bytes).map_err(|e| match e {
            mpsc::error::TrySendError::Full(_) => SendRefused::Full,
            mpsc::error::TrySendError::Closed(_) => SendRefused::Closed,
        })
    }

    /// `None` when no socket is lent (use the queue).
    fn try_direct(&self, bytes: &[u8]) -> Option<Result<(), SendRefused>> {
        let (slot, stats) = self.direct.as_ref()?;
        let guard = slot.socket.lock().unwrap_or_else(PoisonError::into_inner);
        let direct = guard.as_ref()?;
        let sent = match direct.peer {
            Some(peer) => direct.socket.send_to(bytes, peer),
            None => direct.socket.send(bytes),
        };
        drop(guard);
        Some(match sent {
            Ok(_) => {
                LinkStats::add(&stats.bytes_tx, bytes.len());
                Ok(())
            }
            Err(e) => {
                if e.kind() != io::ErrorKind::WouldBlock {
                    LinkStats::add(&stats.transient_errors, 1);
                }
                LinkStats::add(&stats.bytes_tx_dropped, bytes.len());
                tracing::trace!(error = %e, "datagram dropped");
                Err(SendRefused::Datagram(e))
            }
        })
    }
}

/// A sender on a plain queue (no direct path, no counters): what a radio shaper, a TCP writer
/// or a test drains itself.
impl From<mpsc::Sender<Bytes>> for LinkSender {
    fn from(queue: mpsc::Sender<Bytes>) -> Self {
        Self {
            queue,
            direct: None,
        }
    }
}
