//! The robust attitude filter: a multiplicative error-state Kalman filter with gyro bias and
//! scale, accelerometer bias and horizontal velocity, built to survive what broke the
//! thesis's prototype (multi-g motion, vibration, shocks, magnets). Design and BROAD results:
//! `estimator/ROBUST.md`.
//!
//! # Design
//! - **State**: attitude `q` (body → NED), gyro bias `b` and scale-factor errors `s` (body),
//!   accelerometer bias `a` (body) and the horizontal velocity `v` (NED north/east, m/s)
//!   integrated from the accelerometer, and (with a known field) the field heading's slowly
//!   varying error. The error state is 15-D, with `δθ` in the *earth* frame (roll/pitch
//!   errors are `δθ_x,y`, the heading error is `δθ_z`).
//! - **Gravity reference without trusting single accelerometer samples**: the accelerometer
//!   is not a direct measurement of "down". Its specific force, rotated into NED, is
//!   integrated into the horizontal velocity; a tilt error makes that velocity grow as
//!   `g·δθ·t`. The filter then observes the velocity: while moving, a *bounded-speed*
//!   pseudo-measurement (`v ≈ 0 ± 0.15 m/s`, counted as one independent measurement per
//!   correlation time); at rest, a zero-velocity update; in flight, GPS velocity, or the
//!   air-velocity vector during an outage. Multi-g accelerations that average out over a
//!   second do not tilt the estimate, and a tap is just a short velocity blip. This is the
//!   error-state form of "low-pass the accelerometer in an almost-inertial frame". Vibration
//!   and clipping widen the velocity process noise.
//! - **Heading** comes from the magnetometer only, as a scalar measurement of `δθ_z` (the
//!   horizontal direction of the field rotated into NED, minus the declination), so a
//!   disturbed field can never tilt the estimate. Heading updates stop while the field's norm
//!   or dip leave their learned reference (module `detectors`); the grown heading variance
//!   then makes the filter re-acquire quickly when the field is clean again.
//!   With a known earth field (`mag_dip_sigma_rad` > 0, an aircraft that knows where it
//!   flies), the heading measurement gets its full tilt-dependent Jacobian and the field's dip
//!   against the model's becomes a tilt measurement independent of the accelerometer, which
//!   separates tilt from accelerometer bias.
//! - **Coordinated flight** (aircraft, with airspeed): the lateral specific force is zero, so
//!   the bank must balance the turn rate times the airspeed; a bank measurement with no
//!   accelerometer in it, which holds the roll under vibration and makes the accelerometer's
//!   lateral bias observable (ROBUST.md, "Vibration (session 3)").
//! - **Gyro bias** is estimated during motion through the attitude/bias cross-covariance and,
//!   much faster, at rest, where the gyro itself measures the bias. Cross-axis gyro errors
//!   (`gyro_cross_axis`) act as a bias that moves whenever the rate changes, so rate changes
//!   add bias process noise; measured gyro vibration adds attitude process noise.
//! - **Discretisation**: each sample is read as the mean over the interval that ends at its
//!   time stamp. The gyro sample is integrated over that interval (exact for such samples,
//!   and no output lag), and the accelerometer and magnetometer samples are rotated with the
//!   attitude of the interval's middle ([`RobustConfig::mid_interval_pairing`]). The output
//!   refers to the last sample's time stamp; a sensor's own latency is not the filter's
//!   (`RobustConfig::output_lead_s`, off by default).
//!
//! # Layout
//! - [`RobustFilter`]: the filter ([`crate::filter::AttitudeFilter`]).
//! - [`RobustConfig`], [`RobustConfigError`]: its settings.
//! - [`NisStats`]: running normalised-innovation statistics, for consistency checks.
//! - `detectors`: rest and magnetic-disturbance detection.

mod config;
mod detectors;

pub use config::{RobustConfig, RobustConfigError};

use crate::filter::{AirSample, AttitudeFilter, FilterStatus, GpsSample, ImuSample, TestRatios};
use crate::math::skew;
use detectors::{MagDetector, MagDetectorSettings, RestDetector};
use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector2, Vector3};

/// Error-state dimension: δθ (3, earth frame), δb (3, body), δs (3, gyro scale factors),
/// δa (3, accelerometer bias, body), δv (2, north/east), δm (1, the field's heading error;
/// used only with `mag_heading_white_rad` > 0).
const N: usize = 15;
const TH: usize = 0;
const BI: usize = 3;
const SC: usize = 6;
/// The gyro-error block: bias and scale.
const NG: usize = 6;
const BA: usize = 9;
const VE: usize = 12;
const MH: usize = 14;

type Cov = SMatrix<f64, N, N>;
type ErrVec = SVector<f64, N>;

/// GPS velocity is used while the last fix is younger than this, µs.
const GPS_FRESH_US: u64 = 2_000_000;
/// Airspeed is used while the last sample is younger than this, µs.
const AIR_FRESH_US: u64 = 1_000_000;

/// Running sums of normalised innovation squared (NIS) for one measurement type.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NisSum {
    /// Number of scalar innovations.
    pub count: u64,
    /// Sum of `y² / S` over them.
    pub sum: f64,
}

impl NisSum {
    fn add(&mut self, nis: f64) {
        self.count += 1;
        self.sum += nis;
    }

    /// The mean NIS (1.0 for a consistent scalar measurement), or `None` before any.
    pub fn mean(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }
}

/// Normalised innovation statistics per measurement type, since the last reset.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NisStats {
    /// Magnetometer heading.
    pub heading: NisSum,
    /// Velocity: bounded-speed pseudo-measurement while moving.
    pub motion_velocity: NisSum,
    /// Velocity: zero-velocity update at rest.
    pub rest_velocity: NisSum,
    /// Gyro bias at rest.
    pub rest_bias: NisSum,
    /// GPS velocity.
    pub gps_velocity: NisSum,
    /// Magnetic dip against the known field (tilt).
    pub dip: NisSum,
    /// Coordinated flight (bank against the turn rate times the airspeed).
    pub coordinated: NisSum,
}

/// The robust attitude filter (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct RobustFilter {
    config: RobustConfig,
    mag_settings: MagDetectorSettings,
    q: UnitQuaternion<f64>,
    bias_rad_s: Vector3<f64>,
    scale: Vector3<f64>,
    accel_bias_m_s2: Vector3<f64>,
    vel_m_s: Vector2<f64>,
    /// The field's heading error (what the magnetometer's heading reads beyond the true
    /// heading), rad; a state only with `mag_heading_white_rad` > 0.
    mag_heading_err_rad: f64,
    /// How long the heading gate has rejected an undisturbed field without a break, s.
    heading_rejected_s: f64,
    p: Cov,
    last_t_us: Option<u64>,
    initialised: bool,
    rest: RestDetector,
    mag: MagDetector,
    at_rest: bool,
    status: FilterStatus,
    ratios: TestRatios,
    /// The next GPS solution is acquired, not tested: none since the filter (re)started.
    gps_acquire: bool,
    nis: NisStats,
    gps: Option<GpsSample>,
    air: Option<AirSample>,
    last_omega_rad_s: Vector3<f64>,
    /// The previous raw gyro sample, rad/s.
    last_gyro_rad_s: Option<Vector3<f64>>,
    /// Low-passed squared rate change beyond the gyro's white part, (rad/s)² per step.
    rate_change_lp: f64,
    /// The previous sample-to-sample change of the raw gyro, rad/s.
    last_gyro_diff_rad_s: Option<Vector3<f64>>,
    /// Low-passed per-axis variance of the gyro's second difference / 6: the white
    /// (vibration) part of its signal, (rad/s)² per sample.
    gyro_d2_var: f64,
    /// The previous accelerometer sample, m/s².
    last_accel_m_s2: Option<Vector3<f64>>,
    /// Low-passed per-axis variance of the accelerometer's sample-to-sample change / 2: the
    /// white (vibration) part of its signal, (m/s²)².
    accel_white_var: f64,
    /// Low-passed per-axis variance of the sample-to-sample change / 2, (m/s²)².
    accel_diff_var: f64,
    /// Seconds left during which the accelerometer counts as clipped.
    clipped_s: f64,
    /// Low-passed specific force in NED (time constant `vibration_filter_s` / 2), m/s².
    f_ned_lp: Vector3<f64>,
    steps_since_symmetrised: u32,
    align: Alignment,
    /// Time of the last GPS fix the course heading saw, µs.
    last_course_t_us: Option<u64>,
    /// The previous GPS fix's time (µs) and altitude (m), for the climb rate.
    last_gps_alt: Option<(u64, f64)>,
    /// Low-passed GPS climb rate as a down velocity, m/s.
    gps_down_m_s: f64,
    /// Low-passed angle of attack estimate (direction of the velocity in body axes), rad.
    alpha_rad: f64,
    /// Low-passed squared roll rate (body x), (rad/s)²: how recently the aircraft rolled,
    /// which is when it slips.
    roll_rate_sq_lp: f64,
}

/// Coarse alignment: the first samples' accelerometer and magnetometer are averaged before
/// the filter starts, so one vibrating first sample cannot start it upside down.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Alignment {
    active: bool,
    t0_us: u64,
    accel_sum: Vector3<f64>,
    mag_sum: Vector3<f64>,
    mag_n: u32,
}

impl Alignment {
    fn start(sample: &ImuSample) -> Self {
        Self {
            active: true,
            t0_us: sample.t_us,
            accel_sum: sample.accel_m_s2,
            mag_sum: sample.mag_ut.unwrap_or_else(Vector3::zeros),
            mag_n: u32::from(sample.mag_ut.is_some()),
        }
    }

    /// Adds a sample; returns the mean sample so far.
    fn add(&mut self, sample: &ImuSample) -> ImuSample {
        self.accel_sum += sample.accel_m_s2;
        if let Some(m) = sample.mag_ut {
            self.mag_sum += m;
            self.mag_n += 1;
        }
        ImuSample {
            accel_m_s2: self.accel_sum,
            mag_ut: (self.mag_n > 0).then_some(self.mag_sum / f64::from(self.mag_n)),
            ..*sample
        }
    }
}

impl RobustFilter {
    /// A filter with the given settings.
    ///
    /// # Errors
    /// [`RobustConfigError`] if a setting is invalid (see [`RobustConfig::validate`]).
    pub fn new(config: RobustConfig) -> Result<Self, RobustConfigError> {
        config.validate()?;
        let mag_settings = MagDetectorSettings {
            norm_tolerance: config.mag_norm_tolerance,
            dip_tolerance_rad: config.mag_dip_tolerance_rad,
            min_undisturbed_s: config.mag_min_undisturbed_s,
            new_reference_s: config.mag_new_reference_s,
            reference_filter_s: config.mag_reference_filter_s,
            known_dip_rad: (config.mag_dip_sigma_rad > 0.0).then_some(config.mag_dip_rad),
        };
        Ok(Self {
            config,
            mag_settings,
            q: UnitQuaternion::identity(),
            bias_rad_s: Vector3::zeros(),
            scale: Vector3::zeros(),
            accel_bias_m_s2: Vector3::zeros(),
            vel_m_s: Vector2::zeros(),
            mag_heading_err_rad: 0.0,
            heading_rejected_s: 0.0,
            p: Cov::zeros(),
            last_t_us: None,
            initialised: false,
            rest: RestDetector::new(),
            mag: MagDetector::new(),
            at_rest: false,
            status: FilterStatus::default(),
            ratios: TestRatios::default(),
            gps_acquire: true,
            nis: NisStats::default(),
            gps: None,
            air: None,
            last_omega_rad_s: Vector3::zeros(),
            last_gyro_rad_s: None,
            rate_change_lp: 0.0,
            last_gyro_diff_rad_s: None,
            gyro_d2_var: 0.0,
            last_accel_m_s2: None,
            accel_white_var: 0.0,
            accel_diff_var: 0.0,
            clipped_s: 0.0,
            f_ned_lp: Vector3::new(0.0, 0.0, -crate::math::GRAVITY_M_S2),
            steps_since_symmetrised: 0,
            last_course_t_us: None,
            last_gps_alt: None,
            gps_down_m_s: 0.0,
            alpha_rad: 0.0,
            roll_rate_sq_lp: 0.0,
            align: Alignment {
                active: false,
                t0_us: 0,
                accel_sum: Vector3::zeros(),
                mag_sum: Vector3::zeros(),
                mag_n: 0,
            },
        })
    }

    /// A filter with [`RobustConfig::default`].
    pub fn with_defaults() -> Self {
        match Self::new(RobustConfig::default()) {
            Ok(f) => f,
            // The defaults are checked by a unit test; this arm cannot be reached.
            Err(e) => unreachable!("default robust config invalid: {e}"),
        }
    }

    /// The settings in use.
    pub fn config(&self) -> &RobustConfig {
        &self.config
    }

    /// Whether the rest detector currently says "at rest".
    pub fn at_rest(&self) -> bool {
        self.at_rest
    }

    /// The estimated horizontal velocity (north, east), m/s.
    pub fn velocity_ne_m_s(&self) -> Vector2<f64> {
        self.vel_m_s
    }

    /// The 1-σ attitude uncertainty in the earth frame `[roll-ish x, pitch-ish y, heading]`,
    /// rad.
    pub fn attitude_sigma_rad(&self) -> Vector3<f64> {
        Vector3::new(
            self.p[(TH, TH)].max(0.0).sqrt(),
            self.p[(TH + 1, TH + 1)].max(0.0).sqrt(),
            self.p[(TH + 2, TH + 2)].max(0.0).sqrt(),
        )
    }

    /// Normalised innovation statistics since construction or the last
    /// [`RobustFilter::clear_nis`].
    pub fn nis(&self) -> &NisStats {
        &self.nis
    }

    /// Clears the NIS statistics (e.g. after the convergence phase).
    pub fn clear_nis(&mut self) {
        self.nis = NisStats::default();
    }

    /// Starts (or restarts) the filter at a given attitude with the given 1-σ tilt and heading
    /// uncertainties (rad), e.g. from a stored attitude; the next IMU sample continues from
    /// here instead of initialising from the accelerometer and magnetometer.
    pub fn set_attitude(
        &mut self,
        t_us: u64,
        attitude: UnitQuaternion<f64>,
        tilt_sigma_rad: f64,
        heading_sigma_rad: f64,
    ) {
        self.q = attitude;
        self.initialised = true;
        self.gps_acquire = true;
        self.last_t_us = Some(t_us);
        for i in 0..N {
            for j in 0..N {
                if i != j && (i < BI || j < BI) {
                    self.p[(i, j)] = 0.0;
                }
            }
        }
        for i in 0..2 {
            self.p[(TH + i, TH + i)] = tilt_sigma_rad.powi(2);
        }
        self.p[(TH + 2, TH + 2)] = heading_sigma_rad.powi(2);
        for i in 0..3 {
            if self.p[(BI + i, BI + i)] <= 0.0 {
                self.p[(BI + i, BI + i)] = self.config.gyro_bias_initial_rad_s.powi(2);
                self.p[(SC + i, SC + i)] = self.config.gyro_scale_initial.powi(2);
                self.p[(BA + i, BA + i)] = self.config.accel_bias_initial_m_s2.powi(2);
            }
        }
        for i in 0..2 {
            self.p[(VE + i, VE + i)] = self.config.motion_speed_m_s.powi(2);
        }
        if self.config.mag_heading_white_rad > 0.0 && self.p[(MH, MH)] <= 0.0 {
            self.p[(MH, MH)] = self.config.mag_heading_sigma_rad.powi(2);
        }
        self.update_status();
    }

    fn initialise(&mut self, sample: &ImuSample) {
        // Tilt: the rotation taking the measured specific force onto NED "up" (−z).
        let up_ned = Vector3::new(0.0, 0.0, -1.0);
        let tilt = UnitQuaternion::rotation_between(&sample.accel_m_s2, &up_ned)
            .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 1e-9));
        let mut q = tilt;
        if let Some(m) = sample.mag_ut {
            let m_e = tilt * m;
            if m_e.xy().norm() > 1e-6 {
                let yaw = m_e.y.atan2(m_e.x) - self.config.mag_declination_rad;
                q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw) * tilt;
            }
        }
        self.q = q;
        self.bias_rad_s = Vector3::zeros();
        self.scale = Vector3::zeros();
        self.accel_bias_m_s2 = Vector3::zeros();
        self.vel_m_s = Vector2::zeros();
        let c = &self.config;
        let mut p = Cov::zeros();
        for i in 0..2 {
            p[(TH + i, TH + i)] = c.initial_tilt_rad.powi(2);
            p[(VE + i, VE + i)] = c.motion_speed_m_s.powi(2);
        }
        p[(TH + 2, TH + 2)] = c.initial_heading_rad.powi(2);
        if c.mag_heading_white_rad > 0.0 {
            p[(MH, MH)] = c.mag_heading_sigma_rad.powi(2);
        }
        self.mag_heading_err_rad = 0.0;
        for i in 0..3 {
            p[(BI + i, BI + i)] = c.gyro_bias_initial_rad_s.powi(2);
            p[(SC + i, SC + i)] = c.gyro_scale_initial.powi(2);
            p[(BA + i, BA + i)] = c.accel_bias_initial_m_s2.powi(2);
        }
        self.p = p;
        self.initialised = true;
        // Its velocity starts again from zero: the next GPS velocity is no test of it.
        self.gps_acquire = true;
    }

    /// Covariance and state prediction over `dt_s` with the raw rate, the corrected rate and
    /// the specific force in NED.
    fn predict(
        &mut self,
        dt_s: f64,
        gyro_raw_rad_s: &Vector3<f64>,
        omega_rad_s: &Vector3<f64>,
        f_ned: &Vector3<f64>,
        gps: bool,
    ) {
        let c = &self.config;
        let r = self.q.to_rotation_matrix().into_inner();
        // Transition: δθ' = δθ − R (δb + diag(ω_raw) δs) dt ; δv' = δv + [δθ]× f dt (tilt
        // columns only unless GPS makes heading observable from horizontal acceleration).
        let mut a = SMatrix::<f64, 3, NG>::zeros(); // ∂δθ'/∂(δb, δs)
        let rdt = -r * dt_s;
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&rdt);
        for j in 0..3 {
            for i in 0..3 {
                a[(i, 3 + j)] = rdt[(i, j)] * gyro_raw_rad_s[j];
            }
        }
        // ∂δv'/∂δθ (rows x, y), from the low-passed specific force: vibration is no
        // manoeuvre, and must not make heading look observable.
        let sk = -skew(&self.f_ned_lp) * dt_s;
        let mut g = SMatrix::<f64, 2, 3>::zeros();
        for i in 0..2 {
            g[(i, 0)] = sk[(i, 0)];
            g[(i, 1)] = sk[(i, 1)];
            if gps {
                g[(i, 2)] = sk[(i, 2)];
            }
        }
        // ∂δv'/∂δa = −R dt (rows x, y).
        let mut h = SMatrix::<f64, 2, 3>::zeros();
        for i in 0..2 {
            for j in 0..3 {
                h[(i, j)] = rdt[(i, j)];
            }
        }
        // P' = F P Fᵀ with F = I + E, E nonzero only in the θ rows (A on the gyro block) and
        // the v rows (G on θ, H on δa): P' = P + M + Mᵀ + M Eᵀ with M = E P (5 rows).
        let p = &self.p;
        let mut m = SMatrix::<f64, 5, N>::zeros();
        let m_theta = a * p.fixed_view::<NG, N>(BI, 0);
        let m_vel = g * p.fixed_view::<3, N>(TH, 0) + h * p.fixed_view::<3, N>(BA, 0);
        m.fixed_view_mut::<3, N>(0, 0).copy_from(&m_theta);
        m.fixed_view_mut::<2, N>(3, 0).copy_from(&m_vel);
        // M Eᵀ: columns θ = M_gyro Aᵀ, columns v = M_θ Gᵀ + M_a Hᵀ (5×5, rows θ, v).
        let me_theta = m.fixed_view::<5, NG>(0, BI) * a.transpose();
        let me_vel = m.fixed_view::<5, 3>(0, TH) * g.transpose()
            + m.fixed_view::<5, 3>(0, BA) * h.transpose();
        let np = &mut self.p;
        for (row, pi) in [TH, TH + 1, TH + 2, VE, VE + 1].into_iter().enumerate() {
            for j in 0..N {
                np[(pi, j)] += m[(row, j)];
                np[(j, pi)] += m[(row, j)];
            }
        }
        for (row, pi) in [TH, TH + 1, TH + 2, VE, VE + 1].into_iter().enumerate() {
            for k in 0..3 {
                np[(pi, TH + k)] += me_theta[(row, k)];
            }
            for k in 0..2 {
                np[(pi, VE + k)] += me_vel[(row, k)];
            }
        }
        // Process noise.
        let w = omega_rad_s.norm();
        // Gyro white noise beyond the sensor's own (vibration): per-sample variance σ² is a
        // density² of σ²·dt. Measured from second differences, which smooth motion hardly
        // reaches (ω̈·dt²), with a margin of 2 for the sensor's own noise.
        let own_gyro = c.gyro_noise_rad_s_rt_hz.powi(2) / dt_s;
        let gyro_vib = (self.gyro_d2_var - 2.0 * own_gyro).max(0.0) * dt_s;
        let q_theta =
            (c.gyro_noise_rad_s_rt_hz.powi(2) + gyro_vib + (c.gyro_scale_uncertainty * w).powi(2))
                * dt_s;
        // The cross-axis "bias" C·ω moves with the rate's manoeuvre content, not with its
        // white part (vibration and noise only add white error C·n, already in q_theta): the
        // white part's expected share of |Δω|² (2 · 3 axes · σ²) is taken off.
        // The excess is low-passed before it is clipped at zero (unit gain, so a manoeuvre's
        // total is kept): clipping single samples would turn the white part's scatter into a
        // steady bias walk.
        let excess = self.last_gyro_rad_s.map_or(0.0, |g0| {
            (gyro_raw_rad_s - g0).norm_squared() - 6.0 * self.gyro_d2_var
        });
        let k_rate = detectors::lowpass_gain(dt_s, 0.5 * c.vibration_filter_s);
        self.rate_change_lp += (excess - self.rate_change_lp) * k_rate;
        let rate_change = self.rate_change_lp.max(0.0);
        let q_bias =
            c.gyro_bias_walk_rad_s_rt_s.powi(2) * dt_s + c.gyro_cross_axis.powi(2) * rate_change;
        let q_scale = c.gyro_scale_walk_rt_s.powi(2) * dt_s;
        // Velocity noise: the accelerometer's own noise, plus its measured white part
        // (vibration: per-sample variance σ² is a density² of σ²·dt), plus, while it clips,
        // as much as a full g would bring.
        let clip = if self.clipped_s > 0.0 {
            9.81f64.powi(2)
        } else {
            0.0
        };
        let q_vel =
            (c.accel_noise_m_s2_rt_hz.powi(2) + (self.accel_white_var + clip) * dt_s) * dt_s;
        let q_accel_bias = c.accel_bias_walk_m_s2_rt_s.powi(2) * dt_s;
        for i in 0..3 {
            np[(TH + i, TH + i)] += q_theta;
            np[(BI + i, BI + i)] += q_bias;
            np[(SC + i, SC + i)] += q_scale;
            np[(BA + i, BA + i)] += q_accel_bias;
        }
        for i in 0..2 {
            np[(VE + i, VE + i)] += q_vel;
        }
        // The field's heading error: first-order Gauss–Markov, σ mag_heading_sigma_rad,
        // correlation time mag_heading_corr_s. Its row of F is φ·e_m and no other row reads
        // it, so F P Fᵀ scales its row and column by φ.
        if c.mag_heading_white_rad > 0.0 {
            let phi = 1.0 - detectors::lowpass_gain(dt_s, c.mag_heading_corr_s);
            for j in 0..N {
                np[(MH, j)] *= phi;
                np[(j, MH)] *= phi;
            }
            np[(MH, MH)] += c.mag_heading_sigma_rad.powi(2) * (1.0 - phi * phi);
            self.mag_heading_err_rad *= phi;
        }

        // State.
        if let Some(g0) = self.last_gyro_rad_s {
            let d = gyro_raw_rad_s - g0;
            if let Some(d0) = self.last_gyro_diff_rad_s {
                let d2 = (d - d0).norm_squared() / 18.0;
                let k = detectors::lowpass_gain(dt_s, c.vibration_filter_s);
                self.gyro_d2_var += (d2 - self.gyro_d2_var) * k;
            }
            self.last_gyro_diff_rad_s = Some(d);
        }
        self.last_gyro_rad_s = Some(*gyro_raw_rad_s);
        self.vel_m_s += f_ned.xy() * dt_s;
        // The sample stamped t_k acts over [t_{k-1}, t_k] (VQF's convention too): exact when
        // it is the mean rate over that interval, half a sample ahead when it is the
        // instantaneous rate at t_k, so this rule adds no output lag (ROBUST.md,
        // "Discretisation and output time").
        self.q *= UnitQuaternion::from_scaled_axis(omega_rad_s * dt_s);
    }

    /// One scalar measurement of error-state component `j`: innovation `y` (already
    /// corrected by the error `dx` accumulated this step), variance `r`. Returns the NIS.
    fn update_component(&mut self, dx: &mut ErrVec, j: usize, y: f64, r: f64) -> f64 {
        let y = y - dx[j];
        let s = self.p[(j, j)] + r;
        if !(s.is_finite() && s > 0.0) {
            return 0.0;
        }
        let col: ErrVec = self.p.column(j).into_owned();
        dx.axpy(y / s, &col, 1.0);
        // P −= c cᵀ / s (P is symmetric, so row j = column j).
        self.p.ger(-1.0 / s, &col, &col, 1.0);
        y * y / s
    }

    /// One scalar measurement `y = hᵀ δθ + noise` of the attitude error (earth frame), variance
    /// `r`; `y` is corrected by the error `dx` accumulated this step. Returns the NIS.
    fn update_attitude_row(&mut self, dx: &mut ErrVec, h: &Vector3<f64>, y: f64, r: f64) -> f64 {
        let y = y - h.dot(&Vector3::new(dx[TH], dx[TH + 1], dx[TH + 2]));
        let col: ErrVec = self.p.fixed_columns::<3>(TH) * h;
        let s = h.dot(&Vector3::new(col[TH], col[TH + 1], col[TH + 2])) + r;
        if !(s.is_finite() && s > 0.0) {
            return 0.0;
        }
        dx.axpy(y / s, &col, 1.0);
        self.p.ger(-1.0 / s, &col, &col, 1.0);
        y * y / s
    }

    /// Coordinated flight (thesis §6.5): the lateral specific force is zero, so the bank
    /// must balance the centripetal acceleration `ω_z·V` (body velocity along x). The
    /// measurement, in units of g: `0 = f_y / g = ω_z V / g − (R e_y)_z`, with the earth-frame
    /// attitude error entering as `−((R e_y) × ẑ)·δθ` and the gyro's z bias and scale error
    /// through `ω_z` (ROBUST.md, "Coordinated flight").
    fn coordinated_flight(
        &mut self,
        dx: &mut ErrVec,
        gyro_raw_rad_s: &Vector3<f64>,
        omega_rad_s: &Vector3<f64>,
        airspeed_m_s: f64,
        gps_fresh: bool,
        dt_s: f64,
    ) {
        let c = self.config;
        let g = crate::math::GRAVITY_M_S2;
        // Angle of attack from the vertical plane only, so a horizontal wind does not enter:
        // the air velocity V·(cos α, 0, sin α) in body axes has the down component
        // V·(cos α·(R e_x)_z + sin α·(R e_z)_z), which must be the GPS climb rate's (no
        // vertical wind). To first order in α: α = (v_d/V − (R e_x)_z) / (R e_z)_z. Held
        // through a GPS outage and in steep banks.
        if gps_fresh {
            let xz = (self.q * Vector3::x()).z;
            let zz = (self.q * Vector3::z()).z;
            if zz > 0.5 {
                let alpha = ((self.gps_down_m_s / airspeed_m_s - xz) / zz)
                    .clamp(-c.coordinated_alpha_max_rad, c.coordinated_alpha_max_rad);
                let k = detectors::lowpass_gain(dt_s, 1.0);
                self.alpha_rad += (alpha - self.alpha_rad) * k;
            }
        }
        let (sa, ca) = self.alpha_rad.sin_cos();
        let (vx, vz) = (airspeed_m_s * ca, airspeed_m_s * sa);
        let ey = self.q * Vector3::y();
        // a_y = (ω × v)_y = ω_z v_x − ω_x v_z.
        let a_y = omega_rad_s.z * vx - omega_rad_s.x * vz;
        let y = -(a_y / g - ey.z);
        let own_gyro = c.gyro_noise_rad_s_rt_hz.powi(2) / dt_s;
        let gyro_white = self.gyro_d2_var.max(own_gyro);
        // A roll slips the aircraft for a while (adverse yaw, then the sideslip decays): an
        // error of `coordinated_roll_slip_m_s · p_rms` correlated over `coordinated_corr_s`,
        // p_rms the roll rate's RMS over that time.
        let k_roll = detectors::lowpass_gain(dt_s, c.coordinated_corr_s);
        let p2 = omega_rad_s.x * omega_rad_s.x;
        self.roll_rate_sq_lp += (p2 - self.roll_rate_sq_lp) * k_roll;
        let slip = c.coordinated_roll_slip_m_s.powi(2)
            * self.roll_rate_sq_lp.max(p2 * dt_s / c.coordinated_corr_s);
        // The gyro's z bias and scale error enter through ω_z·v_x; they are not corrected by
        // this measurement (a slip would leak into the bias and so into the heading), only
        // allowed for as noise.
        let rate_err =
            self.p[(BI + 2, BI + 2)] + gyro_raw_rad_s.z.powi(2) * self.p[(SC + 2, SC + 2)];
        let r = ((c.coordinated_sigma_m_s2.powi(2) + slip) * c.coordinated_corr_s / dt_s
            + (vx * vx + vz * vz) * gyro_white
            + vx * vx * rate_err)
            / (g * g);
        let h = Vector3::new(-ey.y, ey.x, 0.0);
        let nis = self.update_attitude_row(dx, &h, y, r);
        self.nis.coordinated.add(nis);
    }

    /// The field heading as `y = hᵀδθ + δm + white`, with the field's heading error `δm` a
    /// state (slowly varying) and only the magnetometer's white noise as `R`: heading changes
    /// are then measured as well as the magnetometer allows, the absolute heading only to
    /// `mag_heading_sigma_rad` (ROBUST.md, "The field's heading error as a state"). The tilt
    /// columns of `h` come from the reference field (the detector's reference dip, the
    /// declination), not from the sample: a row that moved with each noisy sample would, with
    /// this small `R`, feign tilt information at a static attitude (the EKF's spurious
    /// observability). Gated at `mag_gate_sigmas` (when > 0) of the innovation's own σ.
    fn heading_with_field_error(&mut self, dx: &mut ErrVec, y: f64, dt_s: f64) {
        let c = self.config;
        let h = match (c.mag_dip_sigma_rad > 0.0, self.mag.reference()) {
            (true, Some((_, dip))) => {
                // Rotating by δθ moves the azimuth of a field of dip δ and azimuth α by
                // −tan δ (cos α δθ_x + sin α δθ_y) besides δθ_z.
                let t = -dip.tan();
                let (sa, ca) = c.mag_declination_rad.sin_cos();
                Vector3::new(t * ca, t * sa, 1.0)
            }
            _ => Vector3::new(0.0, 0.0, 1.0),
        };
        let y = y
            - self.mag_heading_err_rad
            - h.dot(&Vector3::new(dx[TH], dx[TH + 1], dx[TH + 2]))
            - dx[MH];
        let col: ErrVec = self.p.fixed_columns::<3>(TH) * h + self.p.column(MH);
        let r = c.mag_heading_white_rad.powi(2);
        let s = h.dot(&Vector3::new(col[TH], col[TH + 1], col[TH + 2])) + col[MH] + r;
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        if c.mag_gate_sigmas > 0.0 {
            self.note_mag_ratio(y.abs() / (c.mag_gate_sigmas * s.sqrt()));
        }
        if c.mag_gate_sigmas > 0.0 && y.abs() > c.mag_gate_sigmas * s.sqrt() {
            // (Not `mag_refused`: the gate doubts the heading as much as the field.)
            // A field the detector calls undisturbed that the gate keeps rejecting: after
            // `mag_reacquire_s` the heading itself is taken to be wrong (e.g. it settled while
            // the tilt was still far off) and its variance is reopened.
            self.heading_rejected_s += dt_s;
            if self.heading_rejected_s >= c.mag_reacquire_s {
                self.p[(TH + 2, TH + 2)] += c.initial_heading_rad.powi(2);
                self.heading_rejected_s = 0.0;
            }
            return;
        }
        self.heading_rejected_s = 0.0;
        dx.axpy(y / s, &col, 1.0);
        self.p.ger(-1.0 / s, &col, &col, 1.0);
        self.nis.heading.add(y * y / s);
        self.status.mag_used = true;
    }

    /// A velocity measurement (GPS, or the airspeed vector): an ordinary Kalman update, except
    /// that a jump the covariance cannot explain (the first fix, the end of an outage, a
    /// switch of reference) re-seats the velocity instead of being read as a tilt error.
    fn velocity_reference(&mut self, v_ne_m_s: &Vector2<f64>, r: f64, gps: bool) {
        let y = v_ne_m_s - self.vel_m_s;
        let s_max = (0..2)
            .map(|i| y[i] * y[i] / (self.p[(VE + i, VE + i)] + r))
            .fold(0.0, f64::max);
        if gps {
            // Beyond 5σ the velocity is re-seated rather than read as a tilt error.
            keep_max(&mut self.ratios.gps_velocity, s_max.sqrt() / 5.0);
        }
        if s_max > 25.0 {
            self.vel_m_s = *v_ne_m_s;
            for i in 0..2 {
                for j in 0..N {
                    self.p[(VE + i, j)] = 0.0;
                    self.p[(j, VE + i)] = 0.0;
                }
                self.p[(VE + i, VE + i)] = r;
            }
            return;
        }
        let mut dx = ErrVec::zeros();
        for i in 0..2 {
            let nis = self.update_component(&mut dx, VE + i, y[i], r);
            if gps {
                self.nis.gps_velocity.add(nis);
            }
        }
        self.inject(&dx);
    }

    /// Heading from the GPS course while flying straight and level (issue 7): independent of
    /// the tilt, so a tilt error (e.g. an unobservable accelerometer bias in straight flight)
    /// cannot leak into the heading through the tilt-compensated magnetometer. Course equals
    /// heading only up to the crab angle, which the correlated variance allows for.
    fn course_heading(&mut self, sample: &GpsSample) {
        let c = self.config;
        let (roll, _, yaw) = self.q.euler_angles();
        let turn_rate = (self.q * self.last_omega_rad_s).z;
        if sample.speed_over_ground_m_s < c.min_airspeed_m_s
            || roll.abs() > c.course_max_roll_rad
            || turn_rate.abs() > c.course_max_turn_rate_rad_s
        {
            return;
        }
        if c.course_heading_fallback && self.status.mag_used {
            return;
        }
        let dt_s = match self.last_course_t_us.replace(sample.t_us) {
            Some(t) if sample.t_us > t => ((sample.t_us - t) as f64 * 1e-6).min(1.0),
            _ => return,
        };
        let noise = c.gps_velocity_sigma_m_s / sample.speed_over_ground_m_s;
        let r = c.course_heading_sigma_rad.powi(2) * c.mag_heading_corr_s / dt_s + noise * noise;
        let y = crate::math::wrap_pi(sample.course_rad - yaw);
        let mut dx = ErrVec::zeros();
        self.update_component(&mut dx, TH + 2, y, r);
        self.inject(&dx);
    }

    /// Applies the accumulated error estimate to the nominal state.
    fn inject(&mut self, dx: &ErrVec) {
        let dtheta = Vector3::new(dx[TH], dx[TH + 1], dx[TH + 2]);
        self.q = UnitQuaternion::from_scaled_axis(dtheta) * self.q;
        self.bias_rad_s += Vector3::new(dx[BI], dx[BI + 1], dx[BI + 2]);
        self.scale += Vector3::new(dx[SC], dx[SC + 1], dx[SC + 2]);
        self.accel_bias_m_s2 += Vector3::new(dx[BA], dx[BA + 1], dx[BA + 2]);
        self.vel_m_s += Vector2::new(dx[VE], dx[VE + 1]);
        self.mag_heading_err_rad += dx[MH];
        // Keep P symmetric against round-off, now and then.
        self.steps_since_symmetrised += 1;
        if self.steps_since_symmetrised >= 64 {
            self.steps_since_symmetrised = 0;
            for i in 0..N {
                for j in (i + 1)..N {
                    let v = 0.5 * (self.p[(i, j)] + self.p[(j, i)]);
                    self.p[(i, j)] = v;
                    self.p[(j, i)] = v;
                }
            }
        }
    }

    /// Tracks the white part of the accelerometer signal (vibration) and clipping.
    fn watch_accel(&mut self, accel_m_s2: &Vector3<f64>, dt_s: f64) {
        let c = &self.config;
        if let Some(prev) = self.last_accel_m_s2 {
            let d2 = (accel_m_s2 - prev).norm_squared() / 6.0;
            let k = detectors::lowpass_gain(dt_s, c.vibration_filter_s);
            self.accel_diff_var += (d2 - self.accel_diff_var) * k;
            // What the sensor's own noise explains (with a margin of 2) is not vibration.
            let own = c.accel_noise_m_s2_rt_hz.powi(2) / dt_s;
            self.accel_white_var = (self.accel_diff_var - 2.0 * own).max(0.0);
        }
        self.last_accel_m_s2 = Some(*accel_m_s2);
        let clipped = c.accel_range_m_s2 > 0.0
            && accel_m_s2
                .iter()
                .any(|v| v.abs() >= 0.98 * c.accel_range_m_s2);
        if clipped {
            self.clipped_s = 1.0;
        } else {
            self.clipped_s = (self.clipped_s - dt_s).max(0.0);
        }
    }

    /// The horizontal air-velocity vector (NED north/east) from a fresh airspeed sample, when
    /// the aircraft is flying.
    fn air_velocity_ne(&self, t_us: u64) -> Option<Vector2<f64>> {
        let air = self.air?;
        if t_us.saturating_sub(air.t_us) > AIR_FRESH_US
            || air.airspeed_m_s < self.config.min_airspeed_m_s
        {
            return None;
        }
        let v = self.q * Vector3::new(air.airspeed_m_s, 0.0, 0.0);
        Some(v.xy())
    }

    /// The gyro reading corrected for bias and scale factor.
    fn corrected_rate(&self, gyro_rad_s: &Vector3<f64>) -> Vector3<f64> {
        gyro_rad_s - gyro_rad_s.component_mul(&self.scale) - self.bias_rad_s
    }

    /// The estimated accelerometer bias, body axes, m/s².
    pub fn accel_bias_m_s2(&self) -> Vector3<f64> {
        self.accel_bias_m_s2
    }

    /// The estimated relative gyro scale-factor errors (0.01 = the gyro reads 1 % high).
    pub fn gyro_scale_error(&self) -> Vector3<f64> {
        self.scale
    }

    fn step(&mut self, sample: &ImuSample, dt_s: f64) {
        let c = self.config;
        let gps_fresh = self
            .gps
            .is_some_and(|g| sample.t_us.saturating_sub(g.t_us) < GPS_FRESH_US);
        let omega = self.corrected_rate(&sample.gyro_rad_s);
        self.last_omega_rad_s = omega;
        self.watch_accel(&sample.accel_m_s2, dt_s);
        // Accelerometer and magnetometer samples are rotated with the attitude of their own
        // instant: the middle of [t_{k-1}, t_k] for interval-mean samples (the model under
        // which the gyro step is exact), i.e. half a gyro step after the interval's start and
        // half a step before its end (ROBUST.md, "Discretisation and output time").
        let half_step = if c.mid_interval_pairing {
            UnitQuaternion::from_scaled_axis(omega * (0.5 * dt_s))
        } else {
            UnitQuaternion::identity()
        };
        let f_ned = self.q * half_step * (sample.accel_m_s2 - self.accel_bias_m_s2);
        let k_f = detectors::lowpass_gain(dt_s, 0.5 * c.vibration_filter_s);
        self.f_ned_lp += (f_ned - self.f_ned_lp) * k_f;
        self.predict(dt_s, &sample.gyro_rad_s, &omega, &f_ned, gps_fresh);

        let flying = self.air_velocity_ne(sample.t_us).is_some()
            || (gps_fresh && self.gps.is_some_and(|g| g.speed_over_ground_m_s > 2.0));
        let still = self.rest.update(
            dt_s,
            &omega,
            &sample.accel_m_s2,
            c.rest_filter_s,
            c.rest_gyro_rad_s,
            c.rest_accel_m_s2,
            c.rest_min_s,
        );
        // Steady flight looks like rest to an IMU; a moving vehicle is never "at rest".
        self.at_rest = still && !flying;

        let mut dx = ErrVec::zeros();
        // Velocity.
        if self.at_rest {
            let r = c.rest_speed_m_s.powi(2);
            for i in 0..2 {
                let nis = self.update_component(&mut dx, VE + i, -self.vel_m_s[i], r);
                self.nis.rest_velocity.add(nis);
            }
            let r_b = c.gyro_noise_rad_s_rt_hz.powi(2) / dt_s;
            for i in 0..3 {
                let y = sample.gyro_rad_s[i] - self.bias_rad_s[i];
                let nis = self.update_component(&mut dx, BI + i, y, r_b);
                self.nis.rest_bias.add(nis);
            }
        } else if gps_fresh {
            // GPS velocity arrives through update_gps.
        } else if let Some(v_air) = self.air_velocity_ne(sample.t_us) {
            // No GPS but flying: the air-velocity vector (airspeed along the body x axis)
            // stands in for the ground velocity; the wind makes it off by a nearly constant
            // amount, which the velocity state absorbs without tilting the attitude.
            self.inject(&dx);
            dx = ErrVec::zeros();
            let r = c.air_velocity_sigma_m_s.powi(2) * c.air_velocity_corr_s / dt_s;
            self.velocity_reference(&v_air, r, false);
        } else {
            let r = c.motion_speed_m_s.powi(2) * c.motion_speed_corr_s / dt_s;
            for i in 0..2 {
                let nis = self.update_component(&mut dx, VE + i, -self.vel_m_s[i], r);
                self.nis.motion_velocity.add(nis);
            }
        }
        self.status.accel_used = self.clipped_s == 0.0;
        if c.coordinated_sigma_m_s2 > 0.0 && !self.at_rest {
            if let Some(air) = self.air.filter(|a| {
                sample.t_us.saturating_sub(a.t_us) <= AIR_FRESH_US
                    && a.airspeed_m_s >= c.min_airspeed_m_s
            }) {
                self.coordinated_flight(
                    &mut dx,
                    &sample.gyro_rad_s,
                    &omega,
                    air.airspeed_m_s,
                    gps_fresh,
                    dt_s,
                );
            }
        }

        // Heading.
        self.status.mag_used = false;
        self.status.mag_refused = false;
        if let Some(m) = sample.mag_ut {
            let norm = m.norm();
            // q_k ⊗ exp(−ω_k·Δt/2): the attitude of the interval's middle (see above).
            let m_e = self.q * half_step.inverse() * m;
            let horiz = m_e.xy().norm();
            if norm > 1e-3 && horiz > 0.05 * norm {
                let dip = m_e.z.atan2(horiz);
                let tilt_sigma_rad = self.p[(TH, TH)]
                    .max(self.p[(TH + 1, TH + 1)])
                    .max(0.0)
                    .sqrt();
                self.note_mag_ratio(self.mag.ratio(&self.mag_settings, norm, dip));
                if self
                    .mag
                    .update(&self.mag_settings, dt_s, norm, dip, tilt_sigma_rad)
                {
                    if c.mag_dip_sigma_rad > 0.0 {
                        // Rotating by ε about a = (−sin α, cos α, 0), α the field's horizontal
                        // direction, lowers the dip by ε: H = −a. Gated at 3σ of what the
                        // model expects, so a distortion that passes the detector's tolerances
                        // cannot tilt the estimate.
                        let (sa, ca) = (m_e.y / horiz, m_e.x / horiz);
                        let h = Vector3::new(sa, -ca, 0.0);
                        let y = c.mag_dip_rad - dip;
                        let expected = (h.dot(&(self.p.fixed_view::<3, 3>(TH, TH) * h))
                            + c.mag_dip_sigma_rad.powi(2))
                        .sqrt();
                        let dtheta = Vector3::new(dx[TH], dx[TH + 1], dx[TH + 2]);
                        if (y - h.dot(&dtheta)).abs() <= c.mag_dip_gate_sigmas * expected {
                            let r = c.mag_dip_sigma_rad.powi(2) * c.mag_heading_corr_s / dt_s;
                            let nis = self.update_attitude_row(&mut dx, &h, y, r);
                            self.nis.dip.add(nis);
                        }
                    }
                    let y = crate::math::wrap_pi(c.mag_declination_rad - m_e.y.atan2(m_e.x));
                    if c.mag_heading_white_rad > 0.0 {
                        self.heading_with_field_error(&mut dx, y, dt_s);
                    } else {
                        // Innovation gate against the heading error the model expects (estimate
                        // plus field error); while gated the heading variance grows by the field
                        // error's own rate, so a real heading drift is re-acquired later.
                        let expected =
                            (self.p[(TH + 2, TH + 2)] + c.mag_heading_sigma_rad.powi(2)).sqrt();
                        if c.mag_gate_sigmas > 0.0 {
                            self.note_mag_ratio(
                                (y - dx[TH + 2]).abs() / (c.mag_gate_sigmas * expected),
                            );
                        }
                        if c.mag_gate_sigmas == 0.0
                            || (y - dx[TH + 2]).abs() <= c.mag_gate_sigmas * expected
                        {
                            let r = c.mag_heading_sigma_rad.powi(2) * c.mag_heading_corr_s / dt_s;
                            let nis = if c.mag_dip_sigma_rad > 0.0 {
                                // Known field: the horizontal direction of q·m depends on the tilt
                                // too, dψ = δθ_z − (m_z / h²)(m_x δθ_x + m_y δθ_y).
                                let k = -m_e.z / (horiz * horiz);
                                let h = Vector3::new(k * m_e.x, k * m_e.y, 1.0);
                                self.update_attitude_row(&mut dx, &h, y, r)
                            } else {
                                self.update_component(&mut dx, TH + 2, y, r)
                            };
                            self.nis.heading.add(nis);
                            self.status.mag_used = true;
                        } else {
                            self.p[(TH + 2, TH + 2)] +=
                                c.mag_heading_sigma_rad.powi(2) / c.mag_heading_corr_s * dt_s;
                        }
                    }
                } else {
                    // The detector calls the field disturbed (or is timing the clean stretch
                    // after a disturbance; the first one after the start is no refusal).
                    self.status.mag_refused = self.mag.seen_disturbance();
                }
            }
        }
        self.inject(&dx);
    }
}

impl AttitudeFilter for RobustFilter {
    fn name(&self) -> &'static str {
        "robust"
    }

    fn update_imu(&mut self, sample: &ImuSample) {
        let finite = sample.gyro_rad_s.iter().all(|v| v.is_finite())
            && sample.accel_m_s2.iter().all(|v| v.is_finite())
            && sample.accel_m_s2.norm() > 1e-6;
        let sample = ImuSample {
            mag_ut: sample
                .mag_ut
                .filter(|m| m.iter().all(|v| v.is_finite()) && m.norm() > 1e-6),
            ..*sample
        };
        // Judged afresh by this step, if it steps (not while aligning or after a gap).
        self.status.mag_used = false;
        self.status.mag_refused = false;
        self.ratios = TestRatios::default();
        if !finite {
            return;
        }
        let Some(last) = self.last_t_us else {
            self.last_t_us = Some(sample.t_us);
            self.align = Alignment::start(&sample);
            self.initialise(&sample);
            self.update_status();
            return;
        };
        if sample.t_us <= last {
            return;
        }
        let dt_s = (sample.t_us - last) as f64 * 1e-6;
        self.last_t_us = Some(sample.t_us);
        if self.align.active {
            let mean = self.align.add(&sample);
            self.initialise(&mean);
            let aligned_s = (sample.t_us - self.align.t0_us) as f64 * 1e-6;
            self.align.active = aligned_s < self.config.align_s;
            self.update_status();
            return;
        }
        if dt_s > self.config.max_gap_s {
            self.align = Alignment::start(&sample);
            self.initialise(&sample);
            self.update_status();
            return;
        }
        self.step(&sample, dt_s);
        self.update_status();
    }

    fn update_gps(&mut self, sample: &GpsSample) {
        if !(sample.speed_over_ground_m_s.is_finite() && sample.course_rad.is_finite()) {
            return;
        }
        if let Some((t0, h0)) = self.last_gps_alt {
            if sample.t_us > t0 && sample.alt_msl_m.is_finite() {
                let dt_s = (sample.t_us - t0) as f64 * 1e-6;
                if dt_s < 2.0 {
                    let down = -(sample.alt_msl_m - h0) / dt_s;
                    let k = detectors::lowpass_gain(dt_s, 1.0);
                    self.gps_down_m_s += (down - self.gps_down_m_s) * k;
                } else {
                    self.gps_down_m_s = 0.0;
                }
            }
        }
        if sample.alt_msl_m.is_finite() {
            self.last_gps_alt = Some((sample.t_us, sample.alt_msl_m));
        }
        // The first fix, the first after an outage (when the velocity is no longer the GPS's)
        // and the first since the filter (re)started are acquired rather than tested: their
        // jump from the velocity kept without GPS is no glitch.
        let after_outage = self
            .gps
            .is_none_or(|g| sample.t_us.saturating_sub(g.t_us) >= GPS_FRESH_US);
        self.gps = Some(*sample);
        if !self.initialised {
            return;
        }
        let acquiring = std::mem::take(&mut self.gps_acquire) || after_outage;
        let (s, c) = sample.course_rad.sin_cos();
        let v = Vector2::new(c, s) * sample.speed_over_ground_m_s;
        let r = self.config.gps_velocity_sigma_m_s.powi(2);
        let tested = self.ratios.gps_velocity;
        self.velocity_reference(&v, r, true);
        if acquiring {
            self.ratios.gps_velocity = tested;
        }
        self.status.gps_compensation = true;
        self.course_heading(sample);
    }

    fn update_air(&mut self, sample: &AirSample) {
        if sample.airspeed_m_s.is_finite() && sample.airspeed_m_s >= 0.0 {
            self.air = Some(*sample);
        }
    }

    fn attitude(&self) -> UnitQuaternion<f64> {
        if self.config.output_lead_s > 0.0 {
            self.q
                * UnitQuaternion::from_scaled_axis(
                    self.last_omega_rad_s * self.config.output_lead_s,
                )
        } else {
            self.q
        }
    }

    fn gyro_bias_rad_s(&self) -> Vector3<f64> {
        self.bias_rad_s
    }

    fn status(&self) -> FilterStatus {
        self.status
    }

    fn test_ratios(&self) -> TestRatios {
        self.ratios
    }

    fn reset(&mut self) {
        if let Ok(fresh) = Self::new(self.config) {
            *self = fresh;
        }
    }
}

impl RobustFilter {
    /// Keeps the largest magnetometer test ratio of this step.
    fn note_mag_ratio(&mut self, ratio: f64) {
        keep_max(&mut self.ratios.mag, ratio);
    }

    fn update_status(&mut self) {
        let finite =
            self.q.coords.iter().all(|v| v.is_finite()) && self.p.iter().all(|v| v.is_finite());
        let bounded = (0..N).all(|i| self.p[(i, i)] >= 0.0 && self.p[(i, i)] < 1e6);
        self.status.initialised = self.initialised;
        self.status.healthy = self.initialised && finite && bounded;
    }
}

/// `slot` becomes the larger of itself and `ratio` (a ratio that is not finite is ignored).
fn keep_max(slot: &mut Option<f64>, ratio: f64) {
    if ratio.is_finite() {
        *slot = Some(slot.map_or(ratio, |r| r.max(ratio)));
    }
}
