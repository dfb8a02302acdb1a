//! Attitude estimation for the sensor head: the frame and rotation conventions, the thesis's
//! sensor models and simulated flights, and its attitude filters behind one trait.
//!
//! The library is deterministic: no clock, no IO, no tokio, no MAVLink. Time arrives with
//! every sample, so every run is exactly reproducible.
//!
//! # Layout
//! - [`calibration`]: pre-flight accelerometer calibration (ellipsoid fit, level trim) and
//!   its simulated procedure.
//! - [`math`]: NED/FRD, ZYX Euler, scalar-first Hamilton quaternions (body → NED), kinematics.
//! - [`filter`]: the [`filter::AttitudeFilter`] trait and its sample types.
//! - [`filters`]: the thesis's four filters (NLCF, EKF-7s, mEKF-4s, mEKF-7s), their settings
//!   and the registry [`filters::by_name`] / [`filters::NAMES`].
//! - [`csv`]: the input and output CSV formats of the `estimator` command, parsed without IO.
//! - [`sensors`]: the sensor models of thesis §4.2 and their TOML-loadable profiles.
//! - [`sim`]: the 6-DOF fixed-wing flight simulator, its autopilot and servos, and the
//!   simulated sensor head ([`sim::head`]) that streams readings tick by tick.
//! - [`flights`]: the thesis's three flights (and a few more), their generation into sample
//!   streams, and the evaluation of filters on them (Tables 4.7 / 4.8).
//! - [`plot`]: PNG figures of estimated vs true attitude and gyro bias.
//! - [`robust`]: the robust filter (error-state Kalman filter with gyro bias and scale,
//!   accelerometer bias and velocity; magnetic disturbance rejection; for aircraft, GPS
//!   velocity and course, airspeed, and a known earth field), `estimator::robust::RobustFilter`.

pub mod calibration;
pub mod csv;
pub mod filter;
pub mod filters;
pub mod flights;
pub mod math;
pub mod plot;
pub mod robust;
pub mod sensors;
pub mod sim;
