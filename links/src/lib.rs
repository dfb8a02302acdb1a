//! Bytes on wires between the sensor head and the gateway.
//!
//! The sensor-head frame protocol is specified in `links/FRAMES.md`; this crate is its
//! reference implementation. Codecs here do no IO: they turn bytes into values and back, and
//! count what they reject. Transports only move bytes.
//!
//! # Layout
//! - [`frame`]: the uplink and downlink frames as Rust values, their encoder and constants.
//! - [`decoder`]: the push/pull frame decoder, its typed errors and counters.
//! - [`codec`]: the same decoder as a `tokio_util` codec for stream transports.
//! - [`transport`]: supervised byte pipes (serial, SPI, UDP, TCP, an in-memory pair) behind one
//!   [`transport::LinkHandle`]; any codec sits on top. Also [`transport::ports`] for listing the
//!   serial ports present.
//! - [`nmea`]: the GPS's NMEA 0183 link: a push parser for GGA / VTG / RMC / GSA with
//!   checksums and per-reason error counters, an epoch aggregator producing a
//!   [`nmea::GpsSolution`], and an encoder for the simulated head.

pub mod codec;
pub mod decoder;
pub mod frame;
pub mod nmea;
pub mod transport;
mod wire;

pub use decoder::{Decoder, DecoderStats, FrameError};
pub use frame::{Downlink, Frame, FrameKind, Uplink};
