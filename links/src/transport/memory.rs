//! An in-memory duplex pair with the same [`LinkHandle`] interface as the real transports,
//! for unit tests of whatever sits on top: bytes sent on one handle's `tx` arrive as
//! [`LinkEvent::Data`] on the other's `rx`, unchanged and in order. Each side starts with one
//! [`LinkEvent::Connected`].

use std::sync::Arc;

use bytes::Bytes;
use tokio::sync::mpsc;

use super::{
    CancellationToken, ConnectionInfo, LinkCtx, LinkEvent, LinkHandle, LinkOptions, LinkStats,
};

/// Creates a connected pair `(a, b)`. Both tasks stop on `shutdown` or when their own `rx` is
/// dropped; bytes sent after the other side is gone are dropped and counted.
///
/// # Panics
///
/// Panics if called outside a tokio runtime.
pub fn pair(options: &LinkOptions, shutdown: CancellationToken) -> (LinkHandle, LinkHandle) {
    let (ctx_a, parts_a) = LinkCtx::new("memory:a".into(), options, shutdown.clone());
    let (ctx_b, parts_b) = LinkCtx::new("memory:b".into(), options, shutdown);
    let to_b = (ctx_b.events.clone(), parts_b.stats.clone());
    let to_a = (ctx_a.events.clone(), parts_a.stats.clone());
    let task_a = tokio::spawn(forward(ctx_a, to_b));
    let task_b = tokio::spawn(forward(ctx_b, to_a));
    (parts_a.into_handle(task_a), parts_b.into_handle(task_b))
}

async fn forward(mut ctx: LinkCtx, (peer, peer_stats): (mpsc::Sender<LinkEvent>, Arc<LinkStats>)) {
    let info = ConnectionInfo {
        describe: ctx.name.clone(),
        local_addr: None,
        peer_addr: None,
    };
    if ctx.connected(info).await.is_err() {
        return;
    }
    // Hold only a weak sender for the peer so that the peer's task ending closes its channel.
    let peer = peer.downgrade();
    let shutdown = ctx.shutdown.clone();
    let own_events = ctx.events.clone();
    loop {
        let bytes: Bytes = tokio::select! {
            bytes = ctx.next_outgoing() => bytes,
            () = own_events.closed() => return,
            () = shutdown.cancelled() => return,
        };
        let len = bytes.len();
        let delivered = match peer.upgrade() {
            Some(peer) => tokio::select! {
                sent = peer.send(LinkEvent::Data(bytes)) => sent.is_ok(),
                () = shutdown.cancelled() => return,
            },
            None => false,
        };
        if delivered {
            ctx.count_tx(len);
            LinkStats::add(&peer_stats.bytes_rx, len);
        } else {
            ctx.count_tx_dropped(len);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
