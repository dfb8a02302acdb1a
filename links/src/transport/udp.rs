//! UDP endpoints. UDP has no connection, so neither mode ever reports a loss after it is
//! bound; ICMP "port unreachable" errors (the peer is not running yet) are counted as
//! transient errors in [`LinkStats`](super::LinkStats) and otherwise ignored.
//!
//! - `udp:IP:PORT` binds an ephemeral local port, sends every outgoing chunk as one datagram
//!   to the peer and receives only the peer's datagrams.
//! - `udp-listen:IP:PORT` binds the given address and replies to the last peer it heard from;
//!   outgoing bytes before any peer was heard are dropped and counted. A change of peer is
//!   reported as a new [`LinkEvent::Connected`](super::LinkEvent::Connected).

use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr};

use bytes::BytesMut;
use tokio::net::UdpSocket;

use super::{ConnectionInfo, LinkCtx, TransportError, UdpConfig, UdpListenConfig};

/// Largest UDP payload.
const MAX_DATAGRAM: usize = 65_536;

/// Binds `addr`, reporting failures once and retrying with backoff; `None` on shutdown.
async fn bind_supervised(addr: SocketAddr, ctx: &mut LinkCtx) -> Option<UdpSocket> {
    loop {
        match UdpSocket::bind(addr).await {
            Ok(socket) => return Some(socket),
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
    let socket = loop {
        let Some(socket) = bind_supervised(any, &mut ctx).await else {
            return;
        };
        match socket.connect(cfg.peer).await {
            Ok(()) => break socket,
            Err(source) => {
                let error = TransportError::Open {
                    endpoint: ctx.endpoint(),
                    source,
                };
                if ctx.disconnected(error).await.is_err() || !ctx.wait_backoff().await {
                    return;
                }
            }
        }
    };
    let info = ConnectionInfo {
        describe: format!("udp to {}", cfg.peer),
        local_addr: socket.local_addr().ok(),
        peer_addr: Some(cfg.peer),
    };
    if ctx.connected(info).await.is_err() {
        return;
    }
    let mut buf = BytesMut::new();
    let shutdown = ctx.shutdown.clone();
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
            () = shutdown.cancelled() => return,
        }
    }
}

pub(super) async fn run_listen(cfg: UdpListenConfig, mut ctx: LinkCtx) {
    let Some(socket) = bind_supervised(cfg.bind, &mut ctx).await else {
        return;
    };
    let local_addr = socket.local_addr().unwrap_or(cfg.bind);
    if ctx.listening(local_addr).await.is_err() {
        return;
    }
    let mut peer: Option<SocketAddr> = None;
    let mut buf = BytesMut::new();
    let shutdown = ctx.shutdown.clone();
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
            () = shutdown.cancelled() => return,
        }
    }
}
