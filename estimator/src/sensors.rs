//! Sensor models of thesis §4.2: what the head's sensors make of the ideal signals.
//!
//! - Triaxial (accelerometer, gyro, magnetometer), eq. 4.1: `ṽ = f_ADC(S R v + B + N)`.
//! - Uniaxial (static and differential pressure), eq. 4.2: `ṽ = f_ADC(S v + B + N)`.
//! - `f_ADC` (eq. 4.5) quantises to integer counts and saturates at the converter's limits
//!   ([`AdcParams`]). Every reading carries both the raw counts (what the head's frames send,
//!   with the scale `lsb`) and the physical value the counts stand for.
//! - The bias `B` is a constant plus a coloured part: white noise through a first-order
//!   low-pass filter, i.e. a first-order Gauss–Markov process with stationary variance
//!   `bias_var` and correlation time `bias_tau_s`. `N` is white, variance `noise_var` per
//!   sample.
//!
//! Units in a profile are SI-like and the same everywhere: accelerometer m/s², gyro rad/s,
//! magnetometer µT, pressures Pa, GPS m and m/s. [`SensorProfile::thesis`] converts the
//! thesis's tables (mg, °/s, Ga) into them; any other profile loads from TOML with
//! [`SensorProfile::from_toml_str`] (unknown keys are rejected) and is validated.
//!
//! Random numbers come from one seeded [`ChaCha8Rng`] stream per sensor, so a run is
//! reproducible from its seed and changing one sensor's parameters does not reshuffle the
//! noise of the others.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::math::GRAVITY_M_S2;

/// Errors of the sensor models and their profiles.
#[derive(Debug, thiserror::Error)]
pub enum SensorError {
    /// The TOML text did not parse into a profile (syntax, a wrong type, a missing or an
    /// unknown key); the message names the key and the line.
    #[error("sensor profile {origin}: {source}")]
    Toml {
        /// Where the text came from (a file name, or `<string>`).
        origin: String,
        /// The parser's error.
        #[source]
        source: toml::de::Error,
    },
    /// A value parsed but is not usable.
    #[error("sensor profile {origin}: `{key}` {reason}")]
    Invalid {
        /// Where the text came from.
        origin: String,
        /// The dotted key, e.g. `gyro.noise_var`.
        key: String,
        /// What was expected.
        reason: String,
    },
}

/// The analogue-to-digital converter of eq. 4.5: `count = clamp(round(v / lsb) + zero_count,
/// min_count, max_count)`, and the value a count stands for is `(count − zero_count) · lsb`.
///
/// The thesis writes 4.5 for a symmetric `b`-bit converter of reference `V_R`; that is
/// [`AdcParams::symmetric`] with `lsb = V_R / 2^(b−1)`. (Its middle branch subtracts a
/// further `2^(b−1)`, which would map 0 V to the most negative code; we read that as a typo,
/// see `estimator/README.md`.) Offset-binary parts such as the Honeywell HSC use a non-zero
/// `zero_count`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdcParams {
    /// Value of one count (the quantum), in the sensor's unit.
    pub lsb: f64,
    /// Most negative code (saturation below).
    pub min_count: i32,
    /// Most positive code (saturation above).
    pub max_count: i32,
    /// Code of a zero input.
    #[serde(default)]
    pub zero_count: i32,
}

impl AdcParams {
    /// A two's-complement converter of `bits` bits with quantum `lsb`: codes
    /// `−2^(bits−1) ..= 2^(bits−1) − 1`, zero at code 0.
    pub fn symmetric(lsb: f64, bits: u32) -> Self {
        let half = 1i64 << (bits.clamp(2, 31) - 1);
        Self {
            lsb,
            min_count: -half as i32,
            max_count: (half - 1) as i32,
            zero_count: 0,
        }
    }

    /// The code for a physical value (eq. 4.5). NaN maps to the zero code.
    pub fn quantise(&self, value: f64) -> i32 {
        if value.is_nan() {
            return self.zero_count;
        }
        let raw = (value / self.lsb).round() + f64::from(self.zero_count);
        raw.clamp(f64::from(self.min_count), f64::from(self.max_count)) as i32
    }

    /// The physical value of a code.
    pub fn to_physical(&self, count: i32) -> f64 {
        f64::from(count - self.zero_count) * self.lsb
    }

    /// The largest and smallest physical values the converter can report.
    pub fn range(&self) -> (f64, f64) {
        (
            self.to_physical(self.min_count),
            self.to_physical(self.max_count),
        )
    }

    fn validate(&self, origin: &str, key: &str) -> Result<(), SensorError> {
        if !(self.lsb.is_finite() && self.lsb > 0.0) {
            return Err(invalid(
                origin,
                &format!("{key}.lsb"),
                "must be finite and > 0",
            ));
        }
        if self.min_count >= self.max_count {
            return Err(invalid(
                origin,
                &format!("{key}.min_count"),
                "must be below max_count",
            ));
        }
        if !(self.min_count..=self.max_count).contains(&self.zero_count) {
            return Err(invalid(
                origin,
                &format!("{key}.zero_count"),
                "must lie within min_count..=max_count",
            ));
        }
        Ok(())
    }
}

/// Parameters of a triaxial sensor (eq. 4.1), in the sensor's unit (accelerometer m/s², gyro
/// rad/s, magnetometer µT).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriaxialParams {
    /// `S`: scale factors on the diagonal, cross-axis sensitivities off it (eq. 4.3), rows.
    pub scale: [[f64; 3]; 3],
    /// `R`: axis misalignment (eq. 4.4), rows; off-diagonal terms in radians.
    pub misalignment: [[f64; 3]; 3],
    /// Constant part of the bias `B`.
    pub bias: [f64; 3],
    /// Stationary variance of the coloured part of the bias (unit²).
    pub bias_var: [f64; 3],
    /// Correlation time of the coloured bias, s.
    pub bias_tau_s: f64,
    /// Variance of the white noise `N` per sample (unit²).
    pub noise_var: [f64; 3],
    /// The converter; absent for an analogue sensor (no quantisation, no saturation).
    pub adc: Option<AdcParams>,
}

impl TriaxialParams {
    /// A perfect sensor: `S = R = I`, no bias, no noise, no converter.
    pub fn ideal() -> Self {
        Self {
            scale: IDENTITY,
            misalignment: IDENTITY,
            bias: [0.0; 3],
            bias_var: [0.0; 3],
            bias_tau_s: 100.0,
            noise_var: [0.0; 3],
            adc: None,
        }
    }

    /// `S R` as one matrix.
    pub fn scale_misalignment(&self) -> Matrix3<f64> {
        rows(&self.scale) * rows(&self.misalignment)
    }

    fn validate(&self, origin: &str, key: &str) -> Result<(), SensorError> {
        let finite = |m: &[[f64; 3]; 3]| m.iter().flatten().all(|x| x.is_finite());
        if !finite(&self.scale) {
            return Err(invalid(origin, &format!("{key}.scale"), "must be finite"));
        }
        if !finite(&self.misalignment) {
            return Err(invalid(
                origin,
                &format!("{key}.misalignment"),
                "must be finite",
            ));
        }
        if !self.bias.iter().all(|x| x.is_finite()) {
            return Err(invalid(origin, &format!("{key}.bias"), "must be finite"));
        }
        check_var(origin, &format!("{key}.bias_var"), &self.bias_var)?;
        check_var(origin, &format!("{key}.noise_var"), &self.noise_var)?;
        if !(self.bias_tau_s.is_finite() && self.bias_tau_s > 0.0) {
            return Err(invalid(
                origin,
                &format!("{key}.bias_tau_s"),
                "must be finite and > 0",
            ));
        }
        if let Some(adc) = &self.adc {
            adc.validate(origin, &format!("{key}.adc"))?;
        }
        Ok(())
    }
}

/// Parameters of a uniaxial sensor (eq. 4.2), in the sensor's unit (Pa for both pressure
/// sensors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UniaxialParams {
    /// `S`: the scale factor.
    pub scale: f64,
    /// Constant part of the bias.
    pub bias: f64,
    /// Stationary variance of the coloured part of the bias (unit²).
    pub bias_var: f64,
    /// Correlation time of the coloured bias, s.
    pub bias_tau_s: f64,
    /// Variance of the white noise per sample (unit²).
    pub noise_var: f64,
    /// The converter; absent for an analogue sensor.
    pub adc: Option<AdcParams>,
}

impl UniaxialParams {
    /// A perfect sensor.
    pub fn ideal() -> Self {
        Self {
            scale: 1.0,
            bias: 0.0,
            bias_var: 0.0,
            bias_tau_s: 100.0,
            noise_var: 0.0,
            adc: None,
        }
    }

    fn validate(&self, origin: &str, key: &str) -> Result<(), SensorError> {
        if !(self.scale.is_finite() && self.bias.is_finite()) {
            return Err(invalid(
                origin,
                &format!("{key}.scale"),
                "scale and bias must be finite",
            ));
        }
        check_var(origin, &format!("{key}.bias_var"), &[self.bias_var])?;
        check_var(origin, &format!("{key}.noise_var"), &[self.noise_var])?;
        if !(self.bias_tau_s.is_finite() && self.bias_tau_s > 0.0) {
            return Err(invalid(
                origin,
                &format!("{key}.bias_tau_s"),
                "must be finite and > 0",
            ));
        }
        if let Some(adc) = &self.adc {
            adc.validate(origin, &format!("{key}.adc"))?;
        }
        Ok(())
    }
}

/// Parameters of the GPS receiver model (u-blox LEA-6T as the head uses it: GGA and VTG).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpsParams {
    /// Navigation rate, Hz (5 on the head). The simulator's 50 Hz tick must be a multiple.
    pub rate_hz: f64,
    /// White-noise variance of each NED velocity component, (m/s)² (thesis Table 4.2:
    /// 1.6 × 10⁻³, after Zhou et al. 2012).
    pub velocity_var_m2_s2: f64,
    /// Stationary standard deviation of the slowly wandering horizontal position error, m.
    pub horizontal_sigma_m: f64,
    /// Stationary standard deviation of the slowly wandering altitude error, m.
    pub vertical_sigma_m: f64,
    /// Correlation time of the position error, s.
    pub position_tau_s: f64,
    /// Resolution of the GGA altitude field, m (0.1: one decimal).
    pub altitude_resolution_m: f64,
}

impl GpsParams {
    fn validate(&self, origin: &str) -> Result<(), SensorError> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 50.0) {
            return Err(invalid(origin, "gps.rate_hz", "must be in (0, 50]"));
        }
        let tick = 50.0 / self.rate_hz;
        if (tick - tick.round()).abs() > 1e-9 {
            return Err(invalid(origin, "gps.rate_hz", "must divide 50 Hz evenly"));
        }
        check_var(origin, "gps.velocity_var_m2_s2", &[self.velocity_var_m2_s2])?;
        check_var(
            origin,
            "gps.horizontal_sigma_m",
            &[self.horizontal_sigma_m, self.vertical_sigma_m],
        )?;
        if !(self.position_tau_s.is_finite() && self.position_tau_s > 0.0) {
            return Err(invalid(origin, "gps.position_tau_s", "must be > 0"));
        }
        if !(self.altitude_resolution_m.is_finite() && self.altitude_resolution_m >= 0.0) {
            return Err(invalid(origin, "gps.altitude_resolution_m", "must be ≥ 0"));
        }
        Ok(())
    }
}

/// Every sensor of the head, as one typed profile (`[accel]`, `[gyro]`, `[mag]`, `[baro]`,
/// `[diff_pressure]`, `[gps]` tables in TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorProfile {
    /// ADXL345 accelerometer, m/s².
    pub accel: TriaxialParams,
    /// ITG-3200 gyro, rad/s.
    pub gyro: TriaxialParams,
    /// HMC5883L magnetometer, µT.
    pub mag: TriaxialParams,
    /// BMP085 static pressure, Pa.
    pub baro: UniaxialParams,
    /// Honeywell HSC ±10 mbar differential pressure, Pa.
    pub diff_pressure: UniaxialParams,
    /// u-blox LEA-6T GPS.
    pub gps: GpsParams,
}

impl Default for SensorProfile {
    fn default() -> Self {
        Self::thesis()
    }
}

impl SensorProfile {
    /// The thesis's sensors (Tables 4.1–4.4 and the printed S matrices), plus datasheet
    /// figures where the thesis gives none. See `estimator/README.md` for each number's
    /// source and the unit readings chosen.
    pub fn thesis() -> Self {
        let mg = 1e-3 * GRAVITY_M_S2;
        let dps = 1f64.to_radians();
        let gauss_ut = 100.0;
        // 0.1° misalignment on every off-diagonal term (Table 4.1; R ≈ I in the thesis's
        // printed matrices, but the table gives 0.1°). Signs alternate so R is not a pure
        // scaling.
        let m = 0.1f64.to_radians();
        let misalign = [[1.0, m, -m], [-m, 1.0, m], [m, -m, 1.0]];
        let accel = TriaxialParams {
            scale: [[0.98, 0.01, 0.01], [0.01, 1.01, 0.01], [0.01, 0.01, 0.99]],
            misalignment: misalign,
            bias: [-28.95 * mg, -20.10 * mg, 13.69 * mg],
            // The thesis gives no accelerometer bias instability; a small one (0.5 mg).
            bias_var: [(0.5 * mg).powi(2); 3],
            bias_tau_s: 300.0,
            // Table 4.3 / the N_a vector: 223.59, 207.80, 266.29 ng² (10⁻⁹ g²).
            noise_var: [
                223.59e-9 * GRAVITY_M_S2.powi(2),
                207.80e-9 * GRAVITY_M_S2.powi(2),
                266.29e-9 * GRAVITY_M_S2.powi(2),
            ],
            // ADXL345 at ±2 g, 10-bit full resolution: 3.9 mg/LSB.
            adc: Some(AdcParams::symmetric(3.9 * mg, 10)),
        };
        let gyro = TriaxialParams {
            scale: [[1.01, 0.02, 0.02], [0.02, 0.99, 0.02], [0.02, 0.02, 0.98]],
            misalignment: misalign,
            bias: [-2.835 * dps, 4.345 * dps, -0.728 * dps],
            // Table 4.3: bias variances 4.69, 201.93, 6.30 µ(°/s)².
            bias_var: [
                4.69e-6 * dps * dps,
                201.93e-6 * dps * dps,
                6.30e-6 * dps * dps,
            ],
            bias_tau_s: 100.0,
            // Table 4.3: 32.93, 68.81, 30.67 µ(°/s)².
            noise_var: [
                32.93e-6 * dps * dps,
                68.81e-6 * dps * dps,
                30.67e-6 * dps * dps,
            ],
            // ITG-3200: 16-bit, 14.375 LSB/(°/s) (≈ ±2279 °/s before saturation).
            adc: Some(AdcParams::symmetric(dps / 14.375, 16)),
        };
        let mag = TriaxialParams {
            scale: IDENTITY,
            misalignment: IDENTITY,
            bias: [0.0; 3],
            bias_var: [0.0; 3],
            bias_tau_s: 100.0,
            // Table 4.3: 48.12, 44.04, 39.08 nGa² (10⁻⁹ Ga²).
            noise_var: [
                48.12e-9 * gauss_ut * gauss_ut,
                44.04e-9 * gauss_ut * gauss_ut,
                39.08e-9 * gauss_ut * gauss_ut,
            ],
            // HMC5883L: 12-bit, quantum 0.0012 Ga (Table 4.1) = 0.12 µT, ±2.46 Ga.
            adc: Some(AdcParams::symmetric(0.0012 * gauss_ut, 12)),
        };
        let baro = UniaxialParams {
            scale: 1.0,
            bias: 0.0,
            bias_var: 0.0,
            bias_tau_s: 100.0,
            // BMP085 ultra-low-power mode: 0.06 hPa RMS noise (datasheet).
            noise_var: 6.0 * 6.0,
            // Compensated output in whole pascals, 300–1100 hPa fits 17 unsigned bits.
            adc: Some(AdcParams {
                lsb: 1.0,
                min_count: 0,
                max_count: (1 << 17) - 1,
                zero_count: 0,
            }),
        };
        let diff_pressure = UniaxialParams {
            scale: 1.0,
            bias: 0.0,
            bias_var: 0.0,
            bias_tau_s: 100.0,
            // Not characterised in the thesis: 1 Pa RMS.
            noise_var: 1.0,
            // HSC ±10 mbar, 14-bit digital output, 10 %–90 % transfer function:
            // 2000 Pa over 0.8 · 16383 counts, zero at mid-scale.
            adc: Some(AdcParams {
                lsb: 2000.0 / (0.8 * 16383.0),
                min_count: 0,
                max_count: 16383,
                zero_count: 8192,
            }),
        };
        let gps = GpsParams {
            rate_hz: 5.0,
            velocity_var_m2_s2: 1.6e-3,
            horizontal_sigma_m: 1.5,
            vertical_sigma_m: 3.0,
            position_tau_s: 600.0,
            altitude_resolution_m: 0.1,
        };
        Self {
            accel,
            gyro,
            mag,
            baro,
            diff_pressure,
            gps,
        }
    }

    /// Perfect sensors (no error of any kind), GPS at 5 Hz: for tests and references.
    pub fn ideal() -> Self {
        Self {
            accel: TriaxialParams::ideal(),
            gyro: TriaxialParams::ideal(),
            mag: TriaxialParams::ideal(),
            baro: UniaxialParams::ideal(),
            diff_pressure: UniaxialParams::ideal(),
            gps: GpsParams {
                rate_hz: 5.0,
                velocity_var_m2_s2: 0.0,
                horizontal_sigma_m: 0.0,
                vertical_sigma_m: 0.0,
                position_tau_s: 600.0,
                altitude_resolution_m: 0.0,
            },
        }
    }

    /// Parses and validates a profile. `origin` names the source in errors.
    ///
    /// # Errors
    /// [`SensorError::Toml`] for bad syntax, wrong types, missing or unknown keys;
    /// [`SensorError::Invalid`] for values out of range.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, SensorError> {
        let profile: Self = toml::from_str(text).map_err(|source| SensorError::Toml {
            origin: origin.to_owned(),
            source,
        })?;
        profile.validate(origin)?;
        Ok(profile)
    }

    /// The profile as TOML text ([`SensorProfile::from_toml_str`] reads it back).
    pub fn to_toml_string(&self) -> String {
        // Serialising plain structs of numbers and arrays cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every value.
    ///
    /// # Errors
    /// [`SensorError::Invalid`] naming the first bad key.
    pub fn validate(&self, origin: &str) -> Result<(), SensorError> {
        self.accel.validate(origin, "accel")?;
        self.gyro.validate(origin, "gyro")?;
        self.mag.validate(origin, "mag")?;
        self.baro.validate(origin, "baro")?;
        self.diff_pressure.validate(origin, "diff_pressure")?;
        self.gps.validate(origin)
    }
}

/// One triaxial reading: the physical value and, with a converter, the raw counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriaxialReading {
    /// The reading in the sensor's unit (after quantisation when there is a converter).
    pub value: Vector3<f64>,
    /// The converter's codes, or `None` for an analogue sensor.
    pub counts: Option<[i32; 3]>,
}

/// One uniaxial reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UniaxialReading {
    /// The reading in the sensor's unit.
    pub value: f64,
    /// The converter's code, or `None` for an analogue sensor.
    pub count: Option<i32>,
}

/// A first-order Gauss–Markov process (white noise through a first-order low-pass), exact
/// discretisation: `x ← a x + √(1 − a²) σ w`, `a = exp(−dt/τ)`.
#[derive(Debug, Clone)]
struct GaussMarkov {
    sigma: f64,
    tau_s: f64,
    x: f64,
}

impl GaussMarkov {
    fn new(var: f64, tau_s: f64, rng: &mut ChaCha8Rng) -> Self {
        let sigma = var.max(0.0).sqrt();
        Self {
            sigma,
            tau_s,
            x: sigma * normal(rng),
        }
    }

    fn step(&mut self, dt_s: f64, rng: &mut ChaCha8Rng) -> f64 {
        let a = (-dt_s.max(0.0) / self.tau_s).exp();
        self.x = a * self.x + (1.0 - a * a).sqrt() * self.sigma * normal(rng);
        self.x
    }
}

/// A triaxial sensor model with its own random stream.
#[derive(Debug, Clone)]
pub struct TriaxialModel {
    params: TriaxialParams,
    sr: Matrix3<f64>,
    bias_coloured: [GaussMarkov; 3],
    rng: ChaCha8Rng,
}

impl TriaxialModel {
    /// A model from parameters, seeded with `seed` on stream `stream`.
    pub fn new(params: TriaxialParams, seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let bias_coloured =
            [0, 1, 2].map(|i| GaussMarkov::new(params.bias_var[i], params.bias_tau_s, &mut rng));
        Self {
            sr: params.scale_misalignment(),
            params,
            bias_coloured,
            rng,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &TriaxialParams {
        &self.params
    }

    /// The total bias `B` (constant + coloured) of the last reading, in the output unit.
    pub fn bias(&self) -> Vector3<f64> {
        Vector3::new(
            self.params.bias[0] + self.bias_coloured[0].x,
            self.params.bias[1] + self.bias_coloured[1].x,
            self.params.bias[2] + self.bias_coloured[2].x,
        )
    }

    /// One reading of the ideal vector `ideal`, `dt_s` after the previous one (eq. 4.1).
    pub fn measure(&mut self, ideal: &Vector3<f64>, dt_s: f64) -> TriaxialReading {
        for gm in &mut self.bias_coloured {
            gm.step(dt_s, &mut self.rng);
        }
        let mut v = self.sr * ideal + self.bias();
        for i in 0..3 {
            v[i] += self.params.noise_var[i].max(0.0).sqrt() * normal(&mut self.rng);
        }
        match &self.params.adc {
            Some(adc) => {
                let counts = [0, 1, 2].map(|i| adc.quantise(v[i]));
                TriaxialReading {
                    value: Vector3::from(counts.map(|c| adc.to_physical(c))),
                    counts: Some(counts),
                }
            }
            None => TriaxialReading {
                value: v,
                counts: None,
            },
        }
    }
}

/// A uniaxial sensor model with its own random stream.
#[derive(Debug, Clone)]
pub struct UniaxialModel {
    params: UniaxialParams,
    bias_coloured: GaussMarkov,
    rng: ChaCha8Rng,
}

impl UniaxialModel {
    /// A model from parameters, seeded with `seed` on stream `stream`.
    pub fn new(params: UniaxialParams, seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let bias_coloured = GaussMarkov::new(params.bias_var, params.bias_tau_s, &mut rng);
        Self {
            params,
            bias_coloured,
            rng,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &UniaxialParams {
        &self.params
    }

    /// One reading of the ideal value, `dt_s` after the previous one (eq. 4.2).
    pub fn measure(&mut self, ideal: f64, dt_s: f64) -> UniaxialReading {
        let b = self.params.bias + self.bias_coloured.step(dt_s, &mut self.rng);
        let v = self.params.scale * ideal
            + b
            + self.params.noise_var.max(0.0).sqrt() * normal(&mut self.rng);
        match &self.params.adc {
            Some(adc) => {
                let count = adc.quantise(v);
                UniaxialReading {
                    value: adc.to_physical(count),
                    count: Some(count),
                }
            }
            None => UniaxialReading {
                value: v,
                count: None,
            },
        }
    }
}

/// What the GPS model makes of the true position and velocity, before formatting as GGA and
/// VTG.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsMeasurement {
    /// Position error added to the true NED position, m.
    pub position_ned_m: Vector3<f64>,
    /// Measured NED velocity, m/s.
    pub velocity_ned_m_s: Vector3<f64>,
}

/// The GPS receiver's error model: white velocity noise (Table 4.2) and a slowly wandering
/// (Gauss–Markov) position error.
#[derive(Debug, Clone)]
pub struct GpsModel {
    params: GpsParams,
    pos_err: [GaussMarkov; 3],
    rng: ChaCha8Rng,
}

impl GpsModel {
    /// A model from parameters, seeded with `seed` on stream `stream`.
    pub fn new(params: GpsParams, seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let h = params.horizontal_sigma_m.powi(2);
        let v = params.vertical_sigma_m.powi(2);
        let pos_err = [h, h, v].map(|var| GaussMarkov::new(var, params.position_tau_s, &mut rng));
        Self {
            params,
            pos_err,
            rng,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &GpsParams {
        &self.params
    }

    /// One solution, `dt_s` after the previous one.
    pub fn measure(
        &mut self,
        true_pos_ned_m: &Vector3<f64>,
        true_vel_ned_m_s: &Vector3<f64>,
        dt_s: f64,
    ) -> GpsMeasurement {
        let mut pos = *true_pos_ned_m;
        for (i, gm) in self.pos_err.iter_mut().enumerate() {
            pos[i] += gm.step(dt_s, &mut self.rng);
        }
        let sigma_v = self.params.velocity_var_m2_s2.max(0.0).sqrt();
        let mut vel = *true_vel_ned_m_s;
        for i in 0..3 {
            vel[i] += sigma_v * normal(&mut self.rng);
        }
        GpsMeasurement {
            position_ned_m: pos,
            velocity_ned_m_s: vel,
        }
    }
}

/// Stream numbers of the sensors' random generators (one per sensor).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorStream {
    /// Accelerometer.
    Accel = 1,
    /// Gyro.
    Gyro = 2,
    /// Magnetometer.
    Mag = 3,
    /// Barometer.
    Baro = 4,
    /// Differential pressure.
    DiffPressure = 5,
    /// GPS.
    Gps = 6,
    /// Scenario disturbances (vibration).
    Disturbance = 7,
}

/// Every sensor of a profile, seeded from one seed.
#[derive(Debug, Clone)]
pub struct SensorSuite {
    /// Accelerometer, m/s².
    pub accel: TriaxialModel,
    /// Gyro, rad/s.
    pub gyro: TriaxialModel,
    /// Magnetometer, µT.
    pub mag: TriaxialModel,
    /// Static pressure, Pa.
    pub baro: UniaxialModel,
    /// Differential pressure, Pa.
    pub diff_pressure: UniaxialModel,
    /// GPS.
    pub gps: GpsModel,
}

impl SensorSuite {
    /// All models of `profile`, each on its own stream of `seed`.
    pub fn new(profile: &SensorProfile, seed: u64) -> Self {
        Self {
            accel: TriaxialModel::new(profile.accel.clone(), seed, SensorStream::Accel as u64),
            gyro: TriaxialModel::new(profile.gyro.clone(), seed, SensorStream::Gyro as u64),
            mag: TriaxialModel::new(profile.mag.clone(), seed, SensorStream::Mag as u64),
            baro: UniaxialModel::new(profile.baro.clone(), seed, SensorStream::Baro as u64),
            diff_pressure: UniaxialModel::new(
                profile.diff_pressure.clone(),
                seed,
                SensorStream::DiffPressure as u64,
            ),
            gps: GpsModel::new(profile.gps.clone(), seed, SensorStream::Gps as u64),
        }
    }
}

/// A standard normal draw.
pub(crate) fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

fn rows(m: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

fn invalid(origin: &str, key: &str, reason: &str) -> SensorError {
    SensorError::Invalid {
        origin: origin.to_owned(),
        key: key.to_owned(),
        reason: reason.to_owned(),
    }
}

fn check_var(origin: &str, key: &str, v: &[f64]) -> Result<(), SensorError> {
    if v.iter().all(|x| x.is_finite() && *x >= 0.0) {
        Ok(())
    } else {
        Err(invalid(origin, key, "must be finite and ≥ 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mean_var(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / n;
        let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, v)
    }

    #[test]
    fn adc_quantises_and_saturates() {
        let adc = AdcParams::symmetric(0.5, 4); // codes −8..=7
        assert_eq!(adc.quantise(0.0), 0);
        assert_eq!(adc.quantise(0.24), 0);
        assert_eq!(adc.quantise(0.26), 1);
        assert_eq!(adc.quantise(-1.1), -2);
        assert_eq!(adc.quantise(100.0), 7);
        assert_eq!(adc.quantise(-100.0), -8);
        assert_eq!(adc.range(), (-4.0, 3.5));
        let hsc = SensorProfile::thesis().diff_pressure.adc.unwrap();
        assert_eq!(hsc.quantise(0.0), 8192);
        assert!((hsc.to_physical(hsc.quantise(383.0)) - 383.0).abs() <= hsc.lsb / 2.0);
        assert_eq!(hsc.quantise(5000.0), 16383);
    }

    #[test]
    fn thesis_quanta_match_the_datasheets() {
        let p = SensorProfile::thesis();
        let accel = p.accel.adc.unwrap();
        assert!((accel.lsb / GRAVITY_M_S2 - 0.0039).abs() < 1e-12);
        assert_eq!((accel.min_count, accel.max_count), (-512, 511));
        let gyro = p.gyro.adc.unwrap();
        assert!((1.0 / gyro.lsb.to_degrees() - 14.375).abs() < 1e-9);
        let mag = p.mag.adc.unwrap();
        assert!((mag.lsb - 0.12).abs() < 1e-12);
        assert_eq!(mag.max_count, 2047);
    }

    #[test]
    fn triaxial_noise_and_bias_match_parameters() {
        let mut params = TriaxialParams::ideal();
        params.bias = [0.1, -0.2, 0.3];
        params.noise_var = [0.01, 0.04, 0.09];
        let mut model = TriaxialModel::new(params, 7, 1);
        let n = 40_000;
        let mut axes = [vec![], vec![], vec![]];
        for _ in 0..n {
            let r = model.measure(&Vector3::new(1.0, 2.0, 3.0), 0.02);
            assert!(r.counts.is_none());
            for (axis, v) in axes.iter_mut().zip(r.value.iter()) {
                axis.push(*v);
            }
        }
        let want_mean = [1.1, 1.8, 3.3];
        let want_var = [0.01, 0.04, 0.09];
        for i in 0..3 {
            let (m, v) = mean_var(&axes[i]);
            let se = (want_var[i] / n as f64).sqrt();
            assert!((m - want_mean[i]).abs() < 5.0 * se, "axis {i}: mean {m}");
            assert!((v / want_var[i] - 1.0).abs() < 0.05, "axis {i}: var {v}");
        }
    }

    #[test]
    fn scale_and_cross_axis_apply() {
        let mut params = TriaxialParams::ideal();
        params.scale = [[1.1, 0.02, 0.0], [0.0, 0.9, 0.0], [0.0, 0.0, 1.0]];
        let mut model = TriaxialModel::new(params, 1, 1);
        let r = model.measure(&Vector3::new(1.0, 1.0, 0.0), 0.02);
        assert!((r.value - Vector3::new(1.12, 0.9, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn coloured_bias_has_its_variance_and_correlation() {
        let mut params = UniaxialParams::ideal();
        params.bias_var = 4.0;
        params.bias_tau_s = 1.0;
        let mut model = UniaxialModel::new(params, 3, 4);
        let dt = 0.1;
        let xs: Vec<f64> = (0..100_000).map(|_| model.measure(0.0, dt).value).collect();
        let (m, v) = mean_var(&xs);
        assert!(m.abs() < 0.1, "mean {m}");
        assert!((v / 4.0 - 1.0).abs() < 0.1, "var {v}");
        // Lag-1 autocorrelation exp(−dt/τ).
        let c1 =
            xs.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum::<f64>() / (xs.len() - 1) as f64 / v;
        assert!((c1 - (-dt).exp()).abs() < 0.02, "lag-1 {c1}");
    }

    #[test]
    fn quantised_reading_steps_by_the_quantum_and_saturates() {
        let p = SensorProfile::thesis();
        let mut accel = TriaxialModel::new(p.accel.clone(), 11, 1);
        let lsb = p.accel.adc.unwrap().lsb;
        for k in 0..200 {
            let r = accel.measure(&Vector3::new(0.01 * k as f64, 0.0, -GRAVITY_M_S2), 0.02);
            let counts = r.counts.unwrap();
            for (v, c) in r.value.iter().zip(counts) {
                assert!((v - f64::from(c) * lsb).abs() < 1e-12);
            }
        }
        // 5 g on x saturates at +511 counts, −5 g at −512.
        let r = accel.measure(&Vector3::new(5.0 * GRAVITY_M_S2, 0.0, 0.0), 0.02);
        assert_eq!(r.counts.unwrap()[0], 511);
        let r = accel.measure(&Vector3::new(-5.0 * GRAVITY_M_S2, 0.0, 0.0), 0.02);
        assert_eq!(r.counts.unwrap()[0], -512);
    }

    #[test]
    fn thesis_gyro_bias_shows_through() {
        let p = SensorProfile::thesis();
        let mut gyro = TriaxialModel::new(p.gyro.clone(), 5, 2);
        let n = 5000;
        let mut sum = Vector3::zeros();
        for _ in 0..n {
            sum += gyro.measure(&Vector3::zeros(), 0.02).value;
        }
        let mean_dps = (sum / n as f64).map(f64::to_degrees);
        let want = Vector3::new(-2.835, 4.345, -0.728);
        // Quantum 0.07 °/s, coloured bias σ ≤ 0.015 °/s: the mean is within a few hundredths.
        assert!((mean_dps - want).amax() < 0.06, "{mean_dps:?}");
    }

    #[test]
    fn same_seed_same_readings_other_seed_other_readings() {
        let p = SensorProfile::thesis();
        let run = |seed| {
            let mut s = SensorSuite::new(&p, seed);
            (0..50)
                .map(|_| s.gyro.measure(&Vector3::new(0.1, 0.2, 0.3), 0.02).value)
                .collect::<Vec<_>>()
        };
        assert_eq!(run(42), run(42));
        assert_ne!(run(42), run(43));
    }

    #[test]
    fn profile_round_trips_through_toml() {
        let p = SensorProfile::thesis();
        let text = p.to_toml_string();
        let back = SensorProfile::from_toml_str(&text, "<round-trip>").unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn committed_profile_file_is_the_thesis_profile() {
        let text = include_str!("../profiles/thesis.toml");
        let p = SensorProfile::from_toml_str(text, "profiles/thesis.toml").unwrap();
        assert_eq!(p, SensorProfile::thesis());
    }

    #[test]
    fn calibrated_profile_differs_from_the_thesis_only_in_the_accelerometer_calibration() {
        let text = include_str!("../profiles/thesis_calibrated.toml");
        let p = SensorProfile::from_toml_str(text, "profiles/thesis_calibrated.toml").unwrap();
        let mut expected = SensorProfile::thesis();
        let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        expected.accel.scale = identity;
        expected.accel.misalignment = identity;
        expected.accel.bias = [0.0; 3];
        assert_eq!(p, expected);
    }

    #[test]
    fn analogue_sensor_is_a_profile_without_adc() {
        let text = SensorProfile::thesis().to_toml_string().replace(
            "[mag.adc]\nlsb = 0.12\nmin_count = -2048\nmax_count = 2047\nzero_count = 0\n",
            "",
        );
        let p = SensorProfile::from_toml_str(&text, "analogue.toml").unwrap();
        assert!(p.mag.adc.is_none());
        assert!(p.accel.adc.is_some());
    }

    #[test]
    fn unknown_key_is_rejected_with_its_name() {
        let text = SensorProfile::thesis()
            .to_toml_string()
            .replace("[gyro]\n", "[gyro]\nnoise_variance = 1.0\n");
        let err = SensorProfile::from_toml_str(&text, "bad.toml").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, SensorError::Toml { .. }));
        assert!(
            msg.contains("bad.toml") && msg.contains("noise_variance"),
            "{msg}"
        );
    }

    #[test]
    fn bad_value_is_rejected_with_its_key() {
        let mut p = SensorProfile::thesis();
        p.gyro.noise_var[1] = -1.0;
        let err = SensorProfile::from_toml_str(&p.to_toml_string(), "x.toml").unwrap_err();
        assert!(err.to_string().contains("gyro.noise_var"), "{err}");
        let mut p = SensorProfile::thesis();
        p.gps.rate_hz = 3.0;
        let err = SensorProfile::from_toml_str(&p.to_toml_string(), "x.toml").unwrap_err();
        assert!(err.to_string().contains("gps.rate_hz"), "{err}");
    }
}
