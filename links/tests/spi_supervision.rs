//! The SPI thread's supervision, which needs no SPI hardware: a device that is missing, or a
//! file that is not an SPI device, is reported once and retried with backoff until shutdown,
//! which ends the blocking thread. (The transfers themselves need a real spidev device and are
//! not tested here; see the transport docs.)

use std::time::Duration;

use links::transport::{self, CancellationToken, EndpointConfig, LinkEvent, LinkOptions};
use tokio::time::timeout;

const WAIT: Duration = Duration::from_secs(20);

async fn reported_once_then_retried(endpoint: &str) {
    let options = LinkOptions {
        backoff_initial: Duration::from_millis(5),
        backoff_max: Duration::from_millis(20),
        ..LinkOptions::default()
    };
    let shutdown = CancellationToken::new();
    let endpoint: EndpointConfig = endpoint.parse().unwrap();
    let mut link = transport::spawn(endpoint, &options, shutdown.clone());
    match timeout(WAIT, link.rx.recv()).await.unwrap() {
        Some(LinkEvent::Disconnected { error }) => {
            let text = error.to_string();
            assert!(text.contains("cannot open"), "{text}");
        }
        other => panic!("expected one Disconnected, got {other:?}"),
    }
    timeout(WAIT, async {
        while link.stats.snapshot().open_attempts_failed < 5 {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    })
    .await
    .expect("the SPI thread did not retry");
    assert!(link.rx.is_empty(), "retries must not be reported");
    assert_eq!(link.stats.snapshot().disconnects, 1);
    shutdown.cancel();
    timeout(WAIT, link.task)
        .await
        .expect("the SPI thread did not stop on shutdown")
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn missing_spi_device_is_reported_once_and_retried() {
    reported_once_then_retried("spi:/dev/spidev-links-test-absent?hz=100000").await;
}

#[cfg(target_os = "linux")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_file_that_is_not_spi_is_rejected_at_configure() {
    // /dev/null opens, but the SPI ioctls fail on it.
    reported_once_then_retried("spi:/dev/null").await;
}
