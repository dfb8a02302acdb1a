//! The gateway between the sensor head and the MAVLink world.
//!
//! Data flows one way through the modules, and back the other way for commands:
//!
//! ```text
//!  head link (links transport + frame decoder)          MAVLink endpoints (UDP, TCP, serial)
//!        │ Uplink frames                                      ▲ │
//!        ▼                                                    │ ▼
//!  adapter: frames → estimator samples → filter ──► VehicleState ──► vehicle (streams, params,
//!        ▲                                                          commands, missions)
//!        └──────────── Downlink frames ◄──────────── actuator / mode requests ◄──┘
//! ```
//!
//! # Layout
//! - [`state`]: [`state::VehicleState`], the one snapshot of the aircraft that the head side
//!   produces (once per 50 Hz frame) and the MAVLink side reads. SI units, NED/FRD.
//! - [`vehicle`]: the MAVLink vehicle as clients see it (heartbeat, streams, parameters,
//!   commands, missions), pure logic with time passed in.

pub mod app;
pub mod config;
mod pending;
pub mod router;
pub mod state;
#[allow(unreachable_pub)]
mod head {
    pub use crate::pending::head::*;
    pub use crate::pending::head_api::*;
}
pub mod vehicle;
