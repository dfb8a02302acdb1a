//! The world around the aircraft: the site (origin of the flat Earth, geodetic conversion),
//! its magnetic field, and the air-data relations of thesis eqs. 2.25–2.26.

use nalgebra::Vector3;

/// Standard sea-level pressure p0 of eq. 2.25, Pa (760 mmHg).
pub const P0_PA: f64 = 101_325.0;
/// Temperature lapse rate B of eq. 2.25, K/m.
pub const LAPSE_K_M: f64 = 0.0065;
/// Sea-level temperature T0 of eq. 2.25, K.
pub const T0_K: f64 = 288.16;
/// Exponent of eq. 2.25.
pub const BARO_EXPONENT: f64 = 5.26;
/// Air density ρ of eq. 2.26 (and of the aircraft model), kg/m³.
pub const RHO_KG_M3: f64 = 1.225;

/// Static pressure at an altitude above mean sea level, eq. 2.25: `P = p0 (1 − B h/T0)^5.26`.
pub fn static_pressure_pa(alt_msl_m: f64) -> f64 {
    P0_PA
        * (1.0 - LAPSE_K_M * alt_msl_m / T0_K)
            .max(0.0)
            .powf(BARO_EXPONENT)
}

/// The altitude eq. 2.25 gives for a static pressure (its inverse), m MSL.
pub fn pressure_altitude_m(pressure_pa: f64) -> f64 {
    T0_K / LAPSE_K_M * (1.0 - (pressure_pa.max(0.0) / P0_PA).powf(1.0 / BARO_EXPONENT))
}

/// Air temperature of the same standard atmosphere at an altitude, °C.
pub fn temperature_c(alt_msl_m: f64) -> f64 {
    T0_K - LAPSE_K_M * alt_msl_m - 273.15
}

/// Dynamic pressure for a true airspeed, eq. 2.26: `P_din = ½ ρ V_T²`, Pa.
pub fn dynamic_pressure_pa(airspeed_m_s: f64) -> f64 {
    0.5 * RHO_KG_M3 * airspeed_m_s * airspeed_m_s
}

/// True airspeed from a differential pressure (eq. 2.26 inverted; negative pressures read as
/// zero airspeed), m/s.
pub fn airspeed_from_dynamic_pressure_m_s(pressure_pa: f64) -> f64 {
    (2.0 * pressure_pa.max(0.0) / RHO_KG_M3).sqrt()
}

/// Where the simulated flights take place: the flat Earth's origin and its magnetic field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Site {
    /// Latitude of the NED origin, degrees (south negative).
    pub lat_deg: f64,
    /// Longitude of the NED origin, degrees (west negative).
    pub lon_deg: f64,
    /// Ground altitude at the origin, m above mean sea level.
    pub ground_alt_msl_m: f64,
    /// Earth's magnetic field at the site, NED, µT.
    pub mag_ned_ut: Vector3<f64>,
}

impl Site {
    /// Pampulha airport (SBBH), Belo Horizonte, beside UFMG: 19.8512° S, 43.9506° W, ground
    /// 789 m MSL. Magnetic field from IGRF (evaluated with the `ppigrf` package) at 800 m on
    /// 2013-06-01, the thesis's year: N 17.78, E −7.32, D −13.30 µT (declination −22.4°,
    /// inclination −34.6°, total 23.4 µT, inside the South Atlantic Anomaly).
    pub fn pampulha() -> Self {
        Self {
            lat_deg: -19.8512,
            lon_deg: -43.9506,
            ground_alt_msl_m: 789.0,
            mag_ned_ut: Vector3::new(17.782, -7.320, -13.305),
        }
    }

    /// Geodetic latitude and longitude (degrees) of a NED position relative to the origin
    /// (flat-Earth tangent plane with the WGS-84 radii of curvature at the origin).
    pub fn lat_lon_deg(&self, pos_ned_m: &Vector3<f64>) -> (f64, f64) {
        const A_M: f64 = 6_378_137.0;
        const E2: f64 = 6.694_379_990_14e-3;
        let lat0 = self.lat_deg.to_radians();
        let s2 = lat0.sin().powi(2);
        let r_meridian = A_M * (1.0 - E2) / (1.0 - E2 * s2).powf(1.5) + self.ground_alt_msl_m;
        let r_normal = A_M / (1.0 - E2 * s2).sqrt() + self.ground_alt_msl_m;
        let lat = self.lat_deg + (pos_ned_m.x / r_meridian).to_degrees();
        let lon = self.lon_deg + (pos_ned_m.y / (r_normal * lat0.cos())).to_degrees();
        (lat, lon)
    }

    /// Altitude above mean sea level of a NED position, m.
    pub fn alt_msl_m(&self, pos_ned_m: &Vector3<f64>) -> f64 {
        self.ground_alt_msl_m - pos_ned_m.z
    }
}

impl Default for Site {
    fn default() -> Self {
        Self::pampulha()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pressure_altitude_inverts_eq_2_25() {
        assert!((static_pressure_pa(0.0) - P0_PA).abs() < 1e-9);
        // ≈ 12 Pa per metre near sea level.
        let dp = static_pressure_pa(0.0) - static_pressure_pa(1.0);
        assert!((dp - 12.0).abs() < 0.3, "{dp}");
        for h in [-100.0, 0.0, 789.0, 3000.0] {
            assert!((pressure_altitude_m(static_pressure_pa(h)) - h).abs() < 1e-6);
        }
    }

    #[test]
    fn airspeed_inverts_eq_2_26() {
        assert!((dynamic_pressure_pa(40.0) - 980.0).abs() < 1e-9);
        assert!(
            (airspeed_from_dynamic_pressure_m_s(dynamic_pressure_pa(25.0)) - 25.0).abs() < 1e-12
        );
        assert_eq!(airspeed_from_dynamic_pressure_m_s(-3.0), 0.0);
    }

    #[test]
    fn one_kilometre_north_is_about_32_arc_seconds() {
        let site = Site::pampulha();
        let (lat, lon) = site.lat_lon_deg(&Vector3::new(1000.0, 1000.0, -100.0));
        assert!(((lat - site.lat_deg) * 3600.0 - 32.52).abs() < 0.05);
        // East: 1 km / (R cos 19.85°).
        assert!(((lon - site.lon_deg) * 3600.0 - 34.37).abs() < 0.05);
        assert!((site.alt_msl_m(&Vector3::new(0.0, 0.0, -100.0)) - 889.0).abs() < 1e-12);
        let m = site.mag_ned_ut;
        let decl = m.y.atan2(m.x).to_degrees();
        assert!((decl + 22.4).abs() < 0.1, "{decl}");
    }
}
