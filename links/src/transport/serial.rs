//! Serial endpoint (tokio-serial): 8N1, no flow control, any baud rate the driver accepts.
//!
//! When the device disappears (a USB adapter pulled out, the pseudo-terminal's other side
//! closed) a read returns an error or end of file; the supervisor reports that once and keeps
//! reopening the same path with backoff until the device is back.

use tokio_serial::SerialPortBuilderExt;

use super::{ConnectionInfo, LinkCtx, SerialConfig, TransportError, supervise_stream};

pub(super) async fn run(cfg: SerialConfig, ctx: LinkCtx) {
    let endpoint = ctx.endpoint();
    supervise_stream(ctx, move || {
        let cfg = cfg.clone();
        let endpoint = endpoint.clone();
        async move {
            let path = cfg.path.to_string_lossy().into_owned();
            let stream = tokio_serial::new(path.as_str(), cfg.baud)
                .data_bits(tokio_serial::DataBits::Eight)
                .parity(tokio_serial::Parity::None)
                .stop_bits(tokio_serial::StopBits::One)
                .flow_control(tokio_serial::FlowControl::None)
                .open_native_async()
                .map_err(|e| TransportError::Open {
                    endpoint,
                    source: e.into(),
                })?;
            let info = ConnectionInfo {
                describe: format!("serial {path} at {} baud", cfg.baud),
                local_addr: None,
                peer_addr: None,
            };
            Ok((stream, info))
        }
    })
    .await;
}
