//! [`DatagramSocket`]: a UDP socket the runtime watches for reading only.
//!
//! tokio's `UdpSocket` registers its socket for read and write readiness. Every datagram sent
//! is then followed by a write-readiness event when the kernel frees its buffer (on loopback:
//! as soon as the receiver has read it), and that event wakes the runtime's thread a second
//! time per frame although nothing here ever waits to write. Datagrams are only ever sent
//! without waiting (one the kernel cannot take is dropped and counted, as by
//! [`super::LinkSender`]), so this socket is registered for readability alone.

use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};

/// A non-blocking UDP socket: receiving waits for a datagram, sending never waits.
#[derive(Debug)]
pub struct DatagramSocket {
    io: imp::Io,
}

impl DatagramSocket {
    /// Binds `addr`. Must be called within a tokio runtime.
    ///
    /// # Errors
    /// The operating system's error if the address cannot be bound.
    pub fn bind(addr: impl ToSocketAddrs) -> io::Result<Self> {
        Self::from_std(UdpSocket::bind(addr)?)
    }

    /// Takes over a bound (and possibly connected) socket and registers it with the runtime
    /// for readability. Must be called within a tokio runtime.
    ///
    /// # Errors
    /// The operating system's error if the socket cannot be made non-blocking or registered.
    pub fn from_std(socket: UdpSocket) -> io::Result<Self> {
        socket.set_nonblocking(true)?;
        Ok(Self {
            io: imp::Io::new(socket)?,
        })
    }

    /// The address the socket is bound to.
    ///
    /// # Errors
    /// The operating system's error.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.io.std().local_addr()
    }

    /// Waits for a datagram and copies it into `buf`; returns its length and sender. A longer
    /// datagram is truncated to `buf`'s length.
    ///
    /// # Errors
    /// The operating system's receive error, e.g. an ICMP "port unreachable" reported on a
    /// connected socket. The socket stays usable.
    pub async fn recv_from(&self, buf: &mut [u8]) -> io::Result<(usize, SocketAddr)> {
        self.io.recv_from(buf).await
    }

    /// Sends one datagram on a connected socket without waiting.
    ///
    /// # Errors
    /// `WouldBlock` if the kernel's buffer is full, or the operating system's send error.
    pub fn try_send(&self, bytes: &[u8]) -> io::Result<usize> {
        self.io.std().send(bytes)
    }

    /// Sends one datagram to `peer` without waiting.
    ///
    /// # Errors
    /// `WouldBlock` if the kernel's buffer is full, or the operating system's send error.
    pub fn try_send_to(&self, bytes: &[u8], peer: SocketAddr) -> io::Result<usize> {
        self.io.std().send_to(bytes, peer)
    }

    /// A second, non-blocking handle on the same socket, for direct sends from other tasks
    /// ([`super::LinkSender`]); sends through either reach the same peer.
    pub(super) fn duplicate(&self) -> io::Result<UdpSocket> {
        let socket = self.io.std().try_clone()?;
        socket.set_nonblocking(true)?;
        Ok(socket)
    }
}

#[cfg(unix)]
mod imp {
    use std::io;
    use std::net::{SocketAddr, UdpSocket};

    use tokio::io::unix::AsyncFd;
    use tokio::io::{Interest, Ready};

    /// The socket, registered for readability and errors (which epoll reports anyway), not
    /// for writability.
    #[derive(Debug)]
    pub(super) struct Io(AsyncFd<UdpSocket>);

    impl Io {
        // The project's one `unsafe`: tokio cannot check that the descriptor it registers
        // stays the same for the registration's lifetime.
        #[allow(unsafe_code)]
        pub(super) fn new(socket: UdpSocket) -> io::Result<Self> {
            // SAFETY: the `AsyncFd` owns the `UdpSocket`, which owns its descriptor and closes
            // it only when dropped; nothing here takes the socket out or hands out more than
            // `&UdpSocket`, and `UdpSocket::as_raw_fd` always returns that one descriptor.
            unsafe { AsyncFd::register_with_interest(socket, Interest::READABLE | Interest::ERROR) }
                .map(Self)
                .map_err(Into::into)
        }

        pub(super) fn std(&self) -> &UdpSocket {
            self.0.get_ref()
        }

        pub(super) async fn recv_from(&self, buf: &mut [u8]) -> io::Result<(usize, SocketAddr)> {
            loop {
                let mut ready = self.0.ready(Interest::READABLE | Interest::ERROR).await?;
                if ready.ready().is_error() {
                    // A pending socket error, e.g. the ICMP "port unreachable" that a datagram
                    // to an absent peer brings back. It is returned here, where receive errors
                    // are counted; left pending, it would fail the next send instead.
                    ready.clear_ready_matching(Ready::ERROR);
                    if let Some(error) = self.0.get_ref().take_error()? {
                        return Err(error);
                    }
                    continue;
                }
                if let Ok(received) = ready.try_io(|io| io.get_ref().recv_from(buf)) {
                    return received;
                }
                // `try_io` cleared the stale readiness: wait for the next datagram.
            }
        }
    }
}

#[cfg(not(unix))]
mod imp {
    use std::io;
    use std::net::{SocketAddr, UdpSocket};

    /// Elsewhere tokio's socket receives (registered for writing too), and a clone of it sends.
    #[derive(Debug)]
    pub(super) struct Io {
        tokio: tokio::net::UdpSocket,
        std: UdpSocket,
    }

    impl Io {
        pub(super) fn new(socket: UdpSocket) -> io::Result<Self> {
            let std = socket.try_clone()?;
            Ok(Self {
                tokio: tokio::net::UdpSocket::from_std(socket)?,
                std,
            })
        }

        pub(super) fn std(&self) -> &UdpSocket {
            &self.std
        }

        pub(super) async fn recv_from(&self, buf: &mut [u8]) -> io::Result<(usize, SocketAddr)> {
            self.tokio.recv_from(buf).await
        }
    }
}
