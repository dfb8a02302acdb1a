//! Attitude estimation for the sensor head: the frame and rotation conventions, the thesis's
//! sensor models and simulated flights, and its attitude filters behind one trait.
//!
//! The library is deterministic: no clock, no IO, no tokio, no MAVLink. Time arrives with
//! every sample, so every run is exactly reproducible.
//!
//! # Layout
//! - [`math`]: NED/FRD, ZYX Euler, scalar-first Hamilton quaternions (body → NED), kinematics.
//! - [`filter`]: the [`filter::AttitudeFilter`] trait and its sample types.
//! - [`filters`]: the thesis's four filters (NLCF, EKF-7s, mEKF-4s, mEKF-7s), their settings
//!   and the registry [`filters::by_name`] / [`filters::NAMES`].
//! - [`csv`]: the input and output CSV formats of the `estimator` command, parsed without IO.

pub mod csv;
pub mod filter;
pub mod filters;
pub mod math;
