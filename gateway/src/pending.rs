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

pub mod vehicle {
    use serde::Deserialize;
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
    pub struct EndpointId(pub u32);
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum Dest {
        All,
        Only(EndpointId),
    }
    #[derive(Debug, Clone, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    pub struct VehicleConfig {
        pub system_id: u8,
        pub component_id: u8,
    }
    impl Default for VehicleConfig {
        fn default() -> Self {
            Self {
                system_id: 1,
                component_id: 1,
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

pub mod vehicle_api {
    use super::vehicle::{Dest, EndpointId, VehicleConfig};
    use mavlink::dialects::development::{HEARTBEAT_DATA, MavMessage};
    pub struct Outgoing {
        pub dest: Dest,
        pub msg: MavMessage,
    }
    #[derive(Debug, thiserror::Error)]
    #[error("vehicle")]
    pub struct VehicleError;
    pub struct Vehicle {
        next: u64,
    }
    impl Vehicle {
        pub fn new(_c: VehicleConfig) -> Result<Self, VehicleError> {
            Ok(Self { next: 0 })
        }
        pub fn endpoint_added(&mut self, _id: EndpointId, _now_us: u64) {}
        pub fn endpoint_removed(&mut self, _id: EndpointId) {}
        pub fn handle_message(
            &mut self,
            _from: EndpointId,
            _h: &mavlink::MavHeader,
            _m: &MavMessage,
            _now_us: u64,
            _out: &mut Vec<Outgoing>,
        ) {
        }
        pub fn update_state(&mut self, _s: &crate::state::VehicleState) {}
        pub fn on_head_event(&mut self, _e: &super::head_api::HeadEvent, _out: &mut Vec<Outgoing>) {
        }
        pub fn poll(&mut self, now_us: u64, out: &mut Vec<Outgoing>) {
            if now_us >= self.next {
                self.next = now_us + 1_000_000;
                out.push(Outgoing {
                    dest: Dest::All,
                    msg: MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
                });
            }
        }
        pub fn next_poll_us(&self) -> u64 {
            self.next
        }
        pub fn head_request(&self) -> super::head_api::HeadRequest {
            Default::default()
        }
    }
}
