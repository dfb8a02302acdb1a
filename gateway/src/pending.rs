//! Stand-ins for the head and vehicle APIs until their branches are merged (removed then).
#![allow(missing_docs, unreachable_pub, dead_code)]

pub mod head {
    use serde::Deserialize;
    #[derive(Debug, Clone, PartialEq, Deserialize)]
    #[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
    pub enum HeadConfig {
        Sim {},
        Link {
            endpoint: links::transport::EndpointConfig,
        },
    }
    impl Default for HeadConfig {
        fn default() -> Self {
            Self::Sim {}
        }
    }
    #[derive(Debug, Clone, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    pub struct AttitudeConfig {
        pub filter: String,
    }
    impl Default for AttitudeConfig {
        fn default() -> Self {
            Self {
                filter: "mekf7s".into(),
            }
        }
    }
}

pub mod head_api {
    use super::head::{AttitudeConfig, HeadConfig};
    use crate::state::VehicleState;
    use tokio::sync::{mpsc, watch};
    #[derive(Clone, Copy, Debug, PartialEq, Default)]
    pub struct HeadRequest {
        pub mode: links::frame::RequestedMode,
        pub actuator_us: [Option<u16>; 8],
        pub command: Option<links::frame::HeadCommand>,
    }
    #[derive(Debug, Clone)]
    pub enum HeadEvent {
        LinkLost,
    }
    #[derive(Debug, thiserror::Error)]
    #[error("head")]
    pub struct HeadError;
    pub struct HeadHandle {
        pub state: watch::Receiver<VehicleState>,
        pub request: watch::Sender<HeadRequest>,
        pub events: mpsc::Receiver<HeadEvent>,
    }
    pub async fn spawn(
        _head: &HeadConfig,
        _attitude: &AttitudeConfig,
        shutdown: links::transport::CancellationToken,
    ) -> Result<HeadHandle, HeadError> {
        let (stx, srx) = watch::channel(VehicleState::default());
        let (rtx, _rrx) = watch::channel(HeadRequest::default());
        let (_etx, erx) = mpsc::channel(8);
        tokio::spawn(async move {
            let mut iv = tokio::time::interval(std::time::Duration::from_millis(20));
            let mut t = 0;
            loop {
                tokio::select! {
                    _ = shutdown.cancelled() => return,
                    _ = iv.tick() => { t += 20_000; stx.send_modify(|s| s.t_us = t); }
                }
            }
        });
        Ok(HeadHandle {
            state: srx,
            request: rtx,
            events: erx,
        })
    }
}
