//! Sensor-head links: bytes on wires.
//!
//! # Layout
//!
//! - [`transport`]: supervised byte pipes (serial, SPI, UDP, TCP, an in-memory pair) behind one
//!   [`transport::LinkHandle`]; they only move bytes, any codec sits on top. Also
//!   [`transport::ports`] for listing the serial ports present.
//! - [`nmea`]: the GPS's NMEA 0183 link: a push parser for GGA / VTG / RMC / GSA with
//!   checksums and per-reason error counters, an epoch aggregator producing a
//!   [`nmea::GpsSolution`], and an encoder for the simulated head.

pub mod nmea;
pub mod transport;
