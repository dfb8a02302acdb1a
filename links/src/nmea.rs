//! NMEA 0183 (in progress).
