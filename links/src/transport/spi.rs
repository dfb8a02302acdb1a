//! SPI master endpoint (Linux `spidev`), in a blocking thread.
//!
//! Every period (`1 / rate_hz`, 50 Hz by default) the thread does one full-duplex transfer of
//! exactly `transfer_bytes`: it sends the outgoing bytes queued since the last transfer,
//! padded with `idle_byte`, and delivers everything clocked in as one
//! [`LinkEvent::Data`](super::LinkEvent::Data) (the slave's padding included; the frame
//! decoder on top skips it). A transfer that fails is reported once and the device is
//! reopened with backoff, like a serial port.
//!
//! The queueing rules are in [`SpiTxQueue`], which is pure and unit-tested. The ioctl path
//! itself **cannot be tested without SPI hardware** (there is no SPI loopback device on a
//! development machine); it is kept to a few lines of `spidev` calls for that reason.
//!
//! The thread never waits for the consumer: received transfers that do not fit in the event
//! channel are dropped and counted (`bytes_rx_dropped`), so pacing stays exact.

use std::collections::VecDeque;

use bytes::Bytes;
use tokio::task::JoinHandle;

use super::{LinkCtx, SpiConfig};

/// Outgoing bytes waiting for SPI transfers.
///
/// - Chunks (one [`Bytes`] from the link's `tx`, normally one frame) are sent in order.
/// - A chunk that does not fit in the rest of the current transfer starts the next one instead
///   (the rest is padding), so a frame no longer than a transfer is never split across two.
///   Longer chunks are split.
/// - At most `limit_bytes` wait: when more arrive, the oldest whole chunks are dropped, so the
///   head always receives the latest commands rather than a growing backlog.
#[derive(Debug, Clone)]
pub struct SpiTxQueue {
    pending: VecDeque<Bytes>,
    pending_bytes: usize,
    limit_bytes: usize,
    dropped_bytes: u64,
}

impl SpiTxQueue {
    /// A queue keeping at most `limit_bytes` (at least 1) of outgoing data.
    pub fn new(limit_bytes: usize) -> Self {
        Self {
            pending: VecDeque::new(),
            pending_bytes: 0,
            limit_bytes: limit_bytes.max(1),
            dropped_bytes: 0,
        }
    }

    /// Queues one chunk, dropping the oldest chunks beyond the limit. Returns the number of
    /// bytes dropped by this call.
    pub fn push(&mut self, chunk: Bytes) -> usize {
        if chunk.is_empty() {
            return 0;
        }
        self.pending_bytes += chunk.len();
        self.pending.push_back(chunk);
        let mut dropped = 0;
        while self.pending_bytes > self.limit_bytes && self.pending.len() > 1 {
            if let Some(old) = self.pending.pop_front() {
                self.pending_bytes -= old.len();
                dropped += old.len();
            }
        }
        self.dropped_bytes += dropped as u64;
        dropped
    }

    /// Bytes waiting.
    pub fn pending_bytes(&self) -> usize {
        self.pending_bytes
    }

    /// All bytes ever dropped by [`SpiTxQueue::push`].
    pub fn dropped_bytes(&self) -> u64 {
        self.dropped_bytes
    }

    /// Fills one whole transfer buffer: queued bytes first, then `idle` padding. Returns how
    /// many bytes of `out` are payload.
    pub fn fill(&mut self, out: &mut [u8], idle: u8) -> usize {
        let mut used = 0;
        while let Some(front) = self.pending.front_mut() {
            let room = out.len() - used;
            if room == 0 {
                break;
            }
            if front.len() <= room {
                out[used..used + front.len()].copy_from_slice(front);
                used += front.len();
                self.pending_bytes -= front.len();
                self.pending.pop_front();
            } else if used == 0 || front.len() > out.len() {
                // Too long for any transfer: split it, filling this one.
                let head = front.split_to(room);
                out[used..].copy_from_slice(&head);
                used += room;
                self.pending_bytes -= room;
            } else {
                // Fits in a fresh transfer: send it whole next time.
                break;
            }
        }
        out[used..].fill(idle);
        used
    }
}

/// Starts the SPI thread.
#[cfg(target_os = "linux")]
pub(super) fn spawn(cfg: SpiConfig, ctx: LinkCtx) -> JoinHandle<()> {
    let runtime = tokio::runtime::Handle::current();
    tokio::task::spawn_blocking(move || linux::run(cfg, ctx, &runtime))
}

/// SPI exists only on Linux: report that once and idle until shutdown.
#[cfg(not(target_os = "linux"))]
pub(super) fn spawn(_cfg: SpiConfig, mut ctx: LinkCtx) -> JoinHandle<()> {
    tokio::spawn(async move {
        let error = super::TransportError::Unsupported {
            endpoint: ctx.endpoint(),
        };
        if ctx.disconnected(error).await.is_ok() {
            ctx.shutdown.cancelled().await;
        }
    })
}

#[cfg(target_os = "linux")]
mod linux {
    use std::time::Instant;

    use bytes::Bytes;
    use spidev::{SpiModeFlags, Spidev, SpidevOptions, SpidevTransfer};
    use tokio::sync::mpsc::error::TrySendError;

    use super::SpiTxQueue;
    use crate::transport::{
        ConnectionInfo, LinkCtx, LinkEvent, LinkStats, SpiConfig, SpiMode, TransportError,
    };

    fn open(cfg: &SpiConfig, endpoint: &str) -> Result<Spidev, TransportError> {
        let open_err = |source| TransportError::Open {
            endpoint: endpoint.to_owned(),
            source,
        };
        let mut spi = Spidev::open(&cfg.path).map_err(open_err)?;
        let mode = match cfg.mode {
            SpiMode::Mode0 => SpiModeFlags::SPI_MODE_0,
            SpiMode::Mode1 => SpiModeFlags::SPI_MODE_1,
            SpiMode::Mode2 => SpiModeFlags::SPI_MODE_2,
            SpiMode::Mode3 => SpiModeFlags::SPI_MODE_3,
        };
        let options = SpidevOptions::new()
            .bits_per_word(8)
            .max_speed_hz(cfg.clock_hz)
            .mode(mode)
            .build();
        spi.configure(&options).map_err(open_err)?;
        Ok(spi)
    }

    pub(super) fn run(cfg: SpiConfig, mut ctx: LinkCtx, runtime: &tokio::runtime::Handle) {
        if !cfg.fits_period() {
            tracing::warn!(
                endpoint = %ctx.name,
                transfer_us = cfg.transfer_time().as_micros() as u64,
                period_us = cfg.period().as_micros() as u64,
                "an SPI transfer takes longer than the period at this clock; the rate will not be met"
            );
        }
        let endpoint = ctx.endpoint();
        let period = cfg.period();
        let mut queue = SpiTxQueue::new(cfg.transfer_bytes);
        let mut tx_buf = vec![cfg.idle_byte; cfg.transfer_bytes];
        loop {
            let spi = match open(&cfg, &endpoint) {
                Ok(spi) => spi,
                Err(error) => {
                    if runtime.block_on(ctx.disconnected(error)).is_err()
                        || !runtime.block_on(ctx.wait_backoff())
                    {
                        return;
                    }
                    continue;
                }
            };
            let info = ConnectionInfo {
                describe: format!(
                    "spi {} at {} Hz, mode {}, {} bytes at {} Hz",
                    cfg.path.display(),
                    cfg.clock_hz,
                    u8::from(cfg.mode),
                    cfg.transfer_bytes,
                    cfg.rate_hz
                ),
                local_addr: None,
                peer_addr: None,
            };
            if runtime.block_on(ctx.connected(info)).is_err() {
                return;
            }
            let mut deadline = Instant::now();
            let error = loop {
                if ctx.shutdown.is_cancelled() || ctx.events.is_closed() {
                    return;
                }
                // Collect what the gateway wants sent.
                while let Ok(chunk) = ctx.outgoing.try_recv() {
                    let dropped = queue.push(chunk);
                    ctx.count_tx_dropped(dropped);
                }
                let payload = queue.fill(&mut tx_buf, cfg.idle_byte);
                let mut rx_buf = vec![0u8; cfg.transfer_bytes];
                let mut transfer = SpidevTransfer::read_write(&tx_buf, &mut rx_buf);
                if let Err(source) = spi.transfer(&mut transfer) {
                    break TransportError::Transfer {
                        endpoint: endpoint.clone(),
                        source,
                    };
                }
                ctx.count_tx(payload);
                let len = rx_buf.len();
                LinkStats::add(&ctx.stats.bytes_rx, len);
                match ctx.events.try_send(LinkEvent::Data(Bytes::from(rx_buf))) {
                    Ok(()) => {}
                    Err(TrySendError::Full(_)) => LinkStats::add(&ctx.stats.bytes_rx_dropped, len),
                    Err(TrySendError::Closed(_)) => return,
                }
                // Pace on absolute deadlines; after an overrun start afresh instead of bursting.
                deadline += period;
                let now = Instant::now();
                if deadline > now {
                    std::thread::sleep(deadline - now);
                } else {
                    deadline = now;
                }
            };
            drop(spi);
            if runtime.block_on(ctx.disconnected(error)).is_err()
                || !runtime.block_on(ctx.wait_backoff())
            {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fill(q: &mut SpiTxQueue, size: usize) -> (Vec<u8>, usize) {
        let mut out = vec![0xAA; size];
        let n = q.fill(&mut out, 0x00);
        (out, n)
    }

    #[test]
    fn pads_with_the_idle_byte() {
        let mut q = SpiTxQueue::new(8);
        q.push(Bytes::from_static(&[1, 2, 3]));
        let mut out = [0u8; 8];
        assert_eq!(q.fill(&mut out, 0x7E), 3);
        assert_eq!(out, [1, 2, 3, 0x7E, 0x7E, 0x7E, 0x7E, 0x7E]);
        assert_eq!(q.fill(&mut out, 0xFF), 0, "nothing left: all idle");
        assert_eq!(out, [0xFF; 8]);
    }

    #[test]
    fn a_chunk_that_fits_a_transfer_is_never_split() {
        let mut q = SpiTxQueue::new(16);
        q.push(Bytes::from_static(&[1, 2, 3, 4, 5]));
        q.push(Bytes::from_static(&[6, 7, 8, 9, 10]));
        let (out, n) = fill(&mut q, 8);
        assert_eq!((n, &out[..]), (5, &[1, 2, 3, 4, 5, 0, 0, 0][..]));
        let (out, n) = fill(&mut q, 8);
        assert_eq!((n, &out[..]), (5, &[6, 7, 8, 9, 10, 0, 0, 0][..]));
        assert_eq!(q.pending_bytes(), 0);
    }

    #[test]
    fn small_chunks_share_a_transfer() {
        let mut q = SpiTxQueue::new(16);
        q.push(Bytes::from_static(&[1, 2]));
        q.push(Bytes::from_static(&[3, 4]));
        let (out, n) = fill(&mut q, 6);
        assert_eq!((n, &out[..]), (4, &[1, 2, 3, 4, 0, 0][..]));
    }

    #[test]
    fn a_chunk_longer_than_a_transfer_is_split() {
        let mut q = SpiTxQueue::new(4);
        q.push(Bytes::from_static(&[1, 2, 3, 4, 5, 6, 7, 8, 9, 10]));
        let mut all = Vec::new();
        for _ in 0..3 {
            let (out, n) = fill(&mut q, 4);
            all.extend_from_slice(&out[..n]);
        }
        assert_eq!(all, (1..=10).collect::<Vec<u8>>());
    }

    #[test]
    fn backlog_drops_oldest_whole_chunks() {
        let mut q = SpiTxQueue::new(8);
        assert_eq!(q.push(Bytes::from_static(&[1, 1, 1, 1])), 0);
        assert_eq!(q.push(Bytes::from_static(&[2, 2, 2, 2])), 0);
        assert_eq!(q.push(Bytes::from_static(&[3, 3, 3, 3])), 4);
        assert_eq!(q.dropped_bytes(), 4);
        let (out, n) = fill(&mut q, 8);
        assert_eq!((n, &out[..]), (8, &[2, 2, 2, 2, 3, 3, 3, 3][..]));
        assert!(q.push(Bytes::new()) == 0 && q.pending_bytes() == 0);
    }

    #[test]
    fn fill_conserves_bytes_in_order() {
        // Whatever the chunking, the payload read back is the concatenation of what was
        // queued (nothing dropped while under the limit).
        let chunks: [&[u8]; 5] = [&[1, 2, 3], &[4], &[5, 6, 7, 8, 9, 10, 11], &[12, 13], &[14]];
        for size in 1..=12 {
            let mut q = SpiTxQueue::new(64);
            for c in chunks {
                q.push(Bytes::copy_from_slice(c));
            }
            let mut all = Vec::new();
            for _ in 0..64 {
                let (out, n) = fill(&mut q, size);
                all.extend_from_slice(&out[..n]);
                assert!(out[n..].iter().all(|&b| b == 0));
            }
            assert_eq!(all, (1..=14).collect::<Vec<u8>>(), "transfer size {size}");
        }
    }
}
