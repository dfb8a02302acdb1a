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
//! - [`head`]: the head side: [`head::open`] starts the simulated or real head's transport
//!   and returns it with the link logic ([`head::link::HeadLink`]) for the app's loop;
//!   [`head::spawn`] runs both as a task behind a [`head::HeadHandle`] (state, requests,
//!   events); scenarios for the simulated head.
//! - [`selector`]: the software gate in front of the head's hardware selector (gates, Auto
//!   entry and fallback), pure logic on virtual time.
//! - [`adapter`]: frames → estimator samples → filter → [`state::VehicleState`].
//! - [`config`]: the typed TOML configuration ([`config::Config`]), validated at start-up.
//! - [`router`]: MAVLink endpoints (UDP client/server, TCP client/server, serial) and routing
//!   with mavlink-router semantics.
//! - [`tlog`]: telemetry logs: every routed packet recorded as a standard tlog (size-based
//!   rotation, one error and stop on a full disk), and [`tlog::replay`].
//! - [`app`]: [`app::run`] wires head, vehicle and router together until shutdown.

pub mod adapter;
pub mod app;
pub mod config;
pub mod head;
pub mod router;
pub mod selector;
pub mod state;
pub mod tlog;
pub mod vehicle;
