//! Sensor-head links (work in progress, see issue 2).
