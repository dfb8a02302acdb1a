//! UDP endpoints. UDP has no connection, so neither mode ever reports a loss after it is
//! bound; ICMP "port unreachable" errors (the peer is not running yet) are counted as
//! transient errors in [`LinkStats`](super::LinkStats) and otherwise ignored.
//!
//! - `udp:IP:PORT` binds an ephemeral local port, sends every outgoing chunk as one datagram
//!   to the peer and receives only the peer's datagrams.
//! - `udp-listen:IP:PORT` binds the given address and replies to the last peer it heard from;
//!   outgoing bytes before any peer was heard are dropped and counted. A change of peer is
//!   reported as a new [`LinkEvent::Connected`](super::LinkEvent::Connected).

use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket as StdUdpSocket};

use bytes::Bytes;

use super::datagram::DatagramSocket;
use super::sender::{DirectGuard, DirectSocket};
use super::{ConnectionInfo, LinkCtx, TransportError, UdpConfig, UdpListenConfig};

/// Largest UDP payload.
const MAX_DATAGRAM: usize = 65_536;

/// Binds `addr` (and connects to `peer` if given): the socket the task reads from, and a
/// duplicate of it for direct sends ([`super::LinkSender`]).
fn open(
    addr: SocketAddr,
    peer: Option<SocketAddr>,
) -> std::io::Result<(DatagramSocket, StdUdpSocket)> {
    let socket = StdUdpSocket::bind(addr)?;
    if let Some(peer) = peer {
        socket.connect(peer)?;
    }
    let socket = DatagramSocket::from_std(socket)?;
    let direct = socket.duplicate()?;
    Ok((socket, direct))
}

/// Opens the socket ([`open`]), reporting failures once and retrying with backoff; `None` on
/// shutdown.
async fn open_supervised(
    addr: SocketAddr,
    peer: Option<SocketAddr>,
    ctx: &mut LinkCtx,
) -> Option<(DatagramSocket, StdUdpSocket)> {
    loop {
        match open(addr, peer) {
            Ok(sockets) => return Some(sockets),
            Err(source) => {
                let error = TransportError::Open {
                    endpoint: ctx.endpoint(),
                    source,
                };
                if ctx.disconnected(error).await.is_err() || !ctx.wait_backoff().await {
                    return None;
                }
            }
        }
    }
}

/// Counts a chunk from the link's queue as sent or dropped; the queue is only used until
/// the socket is lent for direct sends, and like those it never waits for the kernel.
fn count_sent(ctx: &LinkCtx, len: usize, sent: std::io::Result<usize>) {
    match sent {
        Ok(_) => ctx.count_tx(len),
        Err(e) => {
            tracing::debug!(endpoint = %ctx.name, error = %e, "udp send error");
            if e.kind() != std::io::ErrorKind::WouldBlock {
                ctx.count_transient();
            }
            ctx.count_tx_dropped(len);
        }
    }
}

pub(super) async fn run_client(cfg: UdpConfig, mut ctx: LinkCtx) {
    let any: SocketAddr = if cfg.peer.is_ipv4() {
        (Ipv4Addr::UNSPECIFIED, 0).into()
    } else {
        (Ipv6Addr::UNSPECIFIED, 0).into()
    };
    let Some((socket, direct)) = open_supervised(any, Some(cfg.peer), &mut ctx).await else {
        return;
    };
    let info = ConnectionInfo {
        describe: format!("udp to {}", cfg.peer),
        local_addr: socket.local_addr().ok(),
        peer_addr: Some(cfg.peer),
    };
    if ctx.connected(info).await.is_err() {
        return;
    }
    let _lent = DirectGuard(ctx.direct.clone());
    ctx.direct.set(Some(DirectSocket {
        socket: direct,
        peer: None,
    }));
    let mut buf = vec![0; MAX_DATAGRAM];
    // One shutdown watch for the whole loop, not one registered and dropped per datagram.
    let shutdown = ctx.shutdown.clone().cancelled_owned();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            received = socket.recv_from(&mut buf) => match received {
                Ok((n, _)) => {
                    if ctx.data(Bytes::copy_from_slice(&buf[..n])).await.is_err() {
                        return;
                    }
                }
                Err(e) => {
                    tracing::debug!(endpoint = %ctx.name, error = %e, "udp receive error");
                    ctx.count_transient();
                }
            },
            bytes = ctx.next_outgoing() => count_sent(&ctx, bytes.len(), socket.try_send(&bytes)),
            () = &mut shutdown => return,
        }
    }
}

pub(super) async fn run_listen(cfg: UdpListenConfig, mut ctx: LinkCtx) {
    let Some((socket, direct)) = open_supervised(cfg.bind, None, &mut ctx).await else {
        return;
    };
    let _lent = DirectGuard(ctx.direct.clone());
    let local_addr = socket.local_addr().unwrap_or(cfg.bind);
    if ctx.listening(local_addr).await.is_err() {
        return;
    }
    let mut peer: Option<SocketAddr> = None;
    let mut buf = vec![0; MAX_DATAGRAM];
    // One shutdown watch for the whole loop, not one registered and dropped per datagram.
    let shutdown = ctx.shutdown.clone().cancelled_owned();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            received = socket.recv_from(&mut buf) => match received {
                Ok((n, from)) => {
                    if peer != Some(from) {
                        peer = Some(from);
                        let info = ConnectionInfo {
                            describe: format!("udp peer {from} on {local_addr}"),
                            local_addr: Some(local_addr),
                            peer_addr: Some(from),
                        };
                        if ctx.connected(info).await.is_err() {
                            return;
                        }
                        // Direct sends go to the new peer from now on.
                        if let Ok(socket) = direct.try_clone() {
                            ctx.direct.set(Some(DirectSocket {
                                socket,
                                peer: Some(from),
                            }));
                        }
                    }
                    if ctx.data(Bytes::copy_from_slice(&buf[..n])).await.is_err() {
                        return;
                    }
                }
                Err(e) => {
                    tracing::debug!(endpoint = %ctx.name, error = %e, "udp receive error");
                    ctx.count_transient();
                }
            },
            bytes = ctx.next_outgoing() => match peer {
                Some(to) => count_sent(&ctx, bytes.len(), socket.try_send_to(&bytes, to)),
                None => ctx.count_tx_dropped(bytes.len()),
            },
            () = &mut shutdown => return,
        }
    }
}
