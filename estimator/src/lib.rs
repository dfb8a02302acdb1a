//! Attitude estimation for the sensor head: the frame and rotation conventions, the thesis's
//! sensor models and simulated flights, and its attitude filters behind one trait.
//!
//! The library is deterministic: no clock, no IO, no tokio, no MAVLink. Time arrives with
//! every sample, so every run is exactly reproducible.
//!
//! # Layout
//! - [`math`]: NED/FRD, ZYX Euler, scalar-first Hamilton quaternions (body → NED), kinematics.
//! - [`filter`]: the [`filter::AttitudeFilter`] trait and its sample types.
//! - [`robust`]: the robust filter (error-state Kalman filter with bias, velocity-based
//!   gravity reference, magnetic disturbance rejection), `estimator::robust::RobustFilter`.

pub mod filter;
pub mod math;
pub mod robust;
