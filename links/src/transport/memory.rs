//! An in-memory duplex pair with the same [`LinkHandle`] interface as the real transports,
//! for unit tests of whatever sits on top: bytes sent on one handle's `tx` arrive as
//! [`LinkEvent::Data`] on the other's `rx`, unchanged and in order. Each side starts with one
//! [`LinkEvent::Connected`].
//!
//! [`pair_with_cable`] also returns a [`Cable`] that a test can unplug and plug back: both
//! sides then report one [`LinkEvent::Disconnected`] / [`LinkEvent::Connected`] exactly as a
//! supervised real link does, and bytes sent while unplugged are dropped and counted.

use std::sync::Arc;

use tokio::sync::{mpsc, watch};

use super::{
    CancellationToken, ConnectionInfo, LinkCtx, LinkEvent, LinkHandle, LinkOptions, LinkStats,
    TransportError,
};

/// Creates a connected pair `(a, b)`. Both tasks stop on `shutdown` or when their own `rx` is
/// dropped; bytes sent after the other side is gone are dropped and counted.
///
/// # Panics
///
/// Panics if called outside a tokio runtime.
pub fn pair(options: &LinkOptions, shutdown: CancellationToken) -> (LinkHandle, LinkHandle) {
    let (a, b, cable) = pair_with_cable(options, shutdown);
    // Without its sender the cable simply stays plugged in.
    drop(cable);
    (a, b)
}

/// Like [`pair`], plus the [`Cable`] between the two sides.
///
/// # Panics
///
/// Panics if called outside a tokio runtime.
pub fn pair_with_cable(
    options: &LinkOptions,
    shutdown: CancellationToken,
) -> (LinkHandle, LinkHandle, Cable) {
    let (plugged_tx, plugged_rx) = watch::channel(true);
    let (ctx_a, parts_a) = LinkCtx::new("memory:a".into(), options, shutdown.clone());
    let (ctx_b, parts_b) = LinkCtx::new("memory:b".into(), options, shutdown);
    let to_b = (ctx_b.events.clone(), parts_b.stats.clone());
    let to_a = (ctx_a.events.clone(), parts_a.stats.clone());
    let task_a = tokio::spawn(forward(ctx_a, to_b, plugged_rx.clone()));
    let task_b = tokio::spawn(forward(ctx_b, to_a, plugged_rx));
    (
        parts_a.into_handle(task_a),
        parts_b.into_handle(task_b),
        Cable {
            plugged: plugged_tx,
        },
    )
}

/// The simulated cable of a [`pair_with_cable`].
#[derive(Debug)]
pub struct Cable {
    plugged: watch::Sender<bool>,
}

impl Cable {
    /// Pulls the cable out: both sides report `Disconnected` once; bytes are dropped.
    pub fn unplug(&self) {
        self.plugged.send_replace(false);
    }

    /// Plugs it back: both sides report `Connected` once; bytes flow again.
    pub fn plug(&self) {
        self.plugged.send_replace(true);
    }

    /// Whether the cable is plugged in.
    pub fn is_plugged(&self) -> bool {
        *self.plugged.borrow()
    }
}

async fn changed_or_pending(rx: &mut watch::Receiver<bool>, alive: &mut bool) {
    if *alive && rx.changed().await.is_ok() {
        return;
    }
    // The cable was dropped: its state can no longer change.
    *alive = false;
    std::future::pending().await
}

async fn forward(
    mut ctx: LinkCtx,
    (peer, peer_stats): (mpsc::Sender<LinkEvent>, Arc<LinkStats>),
    mut plugged: watch::Receiver<bool>,
) {
    let info = || ConnectionInfo {
        describe: "memory pair".to_owned(),
        local_addr: None,
        peer_addr: None,
    };
    let mut up = *plugged.borrow_and_update();
    if up && ctx.connected(info()).await.is_err() {
        return;
    }
    let mut cable_alive = true;
    // Hold only a weak sender for the peer so that the peer's task ending closes its channel.
    let peer = peer.downgrade();
    let shutdown = ctx.shutdown.clone();
    let own_events = ctx.events.clone();
    loop {
        tokio::select! {
            () = changed_or_pending(&mut plugged, &mut cable_alive) => {
                let now = *plugged.borrow_and_update();
                if now != up {
                    up = now;
                    let reported = if up {
                        ctx.connected(info()).await
                    } else {
                        let error = TransportError::Closed { endpoint: ctx.endpoint() };
                        ctx.disconnected(error).await
                    };
                    if reported.is_err() {
                        return;
                    }
                }
            }
            bytes = ctx.next_outgoing() => {
                let len = bytes.len();
                let delivered = match peer.upgrade() {
                    Some(peer) if up && *plugged.borrow() => tokio::select! {
                        sent = peer.send(LinkEvent::Data(bytes)) => sent.is_ok(),
                        () = shutdown.cancelled() => return,
                    },
                    _ => false,
                };
                if delivered {
                    ctx.count_tx(len);
                    LinkStats::add(&peer_stats.bytes_rx, len);
                } else {
                    ctx.count_tx_dropped(len);
                }
            }
            () = own_events.closed() => return,
            () = shutdown.cancelled() => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytes::Bytes;

    async fn next_data(h: &mut LinkHandle) -> Bytes {
        loop {
            match h.rx.recv().await.expect("link ended") {
                LinkEvent::Data(b) => return b,
                LinkEvent::Connected(_) => {}
                other => panic!("unexpected {other:?}"),
            }
        }
    }

    #[tokio::test]
    async fn bytes_cross_both_ways_in_order() {
        let shutdown = CancellationToken::new();
        let (mut a, mut b) = pair(&LinkOptions::default(), shutdown.clone());
        for i in 0..100u8 {
            a.tx.send(Bytes::from(vec![i; usize::from(i) + 1]))
                .await
                .unwrap();
        }
        for i in 0..100u8 {
            assert_eq!(next_data(&mut b).await, vec![i; usize::from(i) + 1]);
        }
        b.tx.send(Bytes::from_static(b"back")).await.unwrap();
        assert_eq!(next_data(&mut a).await, &b"back"[..]);
        let sa = a.stats.snapshot();
        let sb = b.stats.snapshot();
        assert_eq!(sa.bytes_tx, (1..=100u64).sum::<u64>());
        assert_eq!(sb.bytes_rx, sa.bytes_tx);
        assert_eq!((sa.connects, sb.connects), (1, 1));
        shutdown.cancel();
        a.task.await.unwrap();
        b.task.await.unwrap();
    }

    #[tokio::test]
    async fn unplugging_the_cable_is_reported_once_per_side() {
        let shutdown = CancellationToken::new();
        let (mut a, mut b, cable) = pair_with_cable(&LinkOptions::default(), shutdown.clone());
        assert!(matches!(a.rx.recv().await, Some(LinkEvent::Connected(_))));
        assert!(matches!(b.rx.recv().await, Some(LinkEvent::Connected(_))));
        cable.unplug();
        cable.unplug();
        assert!(!cable.is_plugged());
        assert!(matches!(
            a.rx.recv().await,
            Some(LinkEvent::Disconnected { .. })
        ));
        assert!(matches!(
            b.rx.recv().await,
            Some(LinkEvent::Disconnected { .. })
        ));
        a.tx.send(Bytes::from_static(b"void")).await.unwrap();
        // (Plugging in before the task has taken "void" could deliver it: wait for the drop.)
        tokio::time::timeout(std::time::Duration::from_secs(10), async {
            while a.stats.snapshot().bytes_tx_dropped != 4 {
                tokio::time::sleep(std::time::Duration::from_millis(1)).await;
            }
        })
        .await
        .expect("bytes sent while unplugged were not dropped");
        cable.plug();
        assert!(matches!(a.rx.recv().await, Some(LinkEvent::Connected(_))));
        assert!(matches!(b.rx.recv().await, Some(LinkEvent::Connected(_))));
        a.tx.send(Bytes::from_static(b"back")).await.unwrap();
        assert_eq!(next_data(&mut b).await, &b"back"[..]);
        let s = a.stats.snapshot();
        assert_eq!((s.connects, s.disconnects, s.bytes_tx_dropped), (2, 1, 4));
        assert_eq!(b.stats.snapshot().disconnects, 1);
        shutdown.cancel();
        a.task.await.unwrap();
        b.task.await.unwrap();
    }

    #[tokio::test]
    async fn dropping_rx_ends_that_side() {
        let shutdown = CancellationToken::new();
        let (a, mut b) = pair(&LinkOptions::default(), shutdown.clone());
        drop(a.rx);
        a.task.await.unwrap();
        // The peer's outgoing bytes now have nowhere to go: counted, not delivered.
        b.tx.send(Bytes::from_static(b"lost")).await.unwrap();
        assert!(matches!(b.rx.recv().await, Some(LinkEvent::Connected(_))));
        tokio::time::timeout(std::time::Duration::from_secs(10), async {
            while b.stats.snapshot().bytes_tx_dropped != 4 {
                tokio::time::sleep(std::time::Duration::from_millis(1)).await;
            }
        })
        .await
        .expect("the 4 bytes were never counted as dropped");
        assert_eq!(b.stats.snapshot().bytes_tx, 0);
        shutdown.cancel();
        b.task.await.unwrap();
    }
}
