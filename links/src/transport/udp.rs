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

use bytes::BytesMut;
use tokio::net::UdpSocket;

use super::sender::{DirectGuard, DirectSocket};
use super::{ConnectionInfo, LinkCtx, TransportError, UdpConfig, UdpListenConfig};

/// Largest UDP payload.
const MAX_DATAGRAM: usize = 65_536;

/// Binds `addr` (and connects to `peer` if given) as a non-blocking socket: the tokio socket
/// the task reads from, and a clone of it for direct sends ([`super::LinkSender`]).
fn open(addr: SocketAddr, peer: Option<SocketAddr>) -> std::io::Result<(UdpSocket, StdUdpSocket)> {
    let socket = StdUdpSocket::bind(addr)?;
    if let Some(peer) = peer {
        socket.connect(peer)?;
    }
    socket.set_nonblocking(true)?;
    let direct = socket.try_clone()?;
    Ok((UdpSocket::from_std(socket)?, direct))
}

/// Opens the socket ([`open`]), reporting failures once and retrying with backoff; `None` on
/// shutdown.
async fn open_supervised(
    addr: SocketAddr,
    peer: Option<SocketAddr>,
    ctx: &mut LinkCtx,
) -> Option<(UdpSocket, StdUdpSocket)> {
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
    let mut buf = BytesMut::new();
    // One shutdown watch for the whole loop, not one registered and dropped per datagram.
    let shutdown = ctx.shutdown.clone().cancelled_owned();
    tokio::pin!(shutdown);
    loop {
        buf.clear();
        buf.reserve(MAX_DATAGRAM);
        tokio::select! {
            received = socket.recv_buf(&mut buf) => match received {
                Ok(_) => {
                    if ctx.data(buf.split().freeze()).await.is_err() {
                        return;
                    }
                }
                Err(e) => {
                    tracing::debug!(endpoint = %ctx.name, error = %e, "udp receive error");
                    ctx.count_transient();
                }
            },
            bytes = ctx.next_outgoing() => match socket.send(&bytes).await {
                Ok(_) => ctx.count_tx(bytes.len()),
                Err(e) => {
                    tracing::debug!(endpoint = %ctx.name, error = %e, "udp send error");
                    ctx.count_transient();
                    ctx.count_tx_dropped(bytes.len());
                }
            },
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
    let mut buf = BytesMut::new();
    // One shutdown watch for the whole loop, not one registered and dropped per datagram.
    let shutdown = ctx.shutdown.clone().cancelled_owned();
    tokio::pin!(shutdown);
    loop {
        buf.clear();
        buf.reserve(MAX_DATAGRAM);
        tokio::select! {
            received = socket.recv_buf_from(&mut buf) => match received {
                Ok((_, from)) => {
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
                    if ctx.data(buf.split().freeze()).await.is_err() {
                        return;
                    }
                }
                Err(e) => {
                    tracing::debug!(endpoint = %ctx.name, error = %e, "udp receive error");
                    ctx.count_transient();
                }
            },
            bytes = ctx.next_outgoing() => match peer {
                Some(to) => match socket.send_to(&bytes, to).await {
                    Ok(_) => ctx.count_tx(bytes.len()),
                    Err(e) => {
                        tracing::debug!(endpoint = %ctx.name, error = %e, "udp send error");
                        ctx.count_transient();
                        ctx.count_tx_dropped(bytes.len());
                    }
                },
                None => ctx.count_tx_dropped(bytes.len()),
            },
            () = &mut shutdown => return,
        }
    }
}
