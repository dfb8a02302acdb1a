//! Synthetic inputs for the filter tests: a seeded normal generator and static or moving IMU
//! data with known truth.
#![allow(dead_code, unreachable_pub)]

use estimator::filter::{GpsSample, ImuSample};
use estimator::math::GRAVITY_M_S2;
use nalgebra::{UnitQuaternion, Vector3};

/// The magnetic field in NED used by the tests (no declination), µT.
pub const FIELD_NED_UT: [f64; 3] = [20.0, 0.0, 43.0];

/// xorshift64* with Box–Muller normals: reproducible without a dependency.
pub struct Noise(u64);

impl Noise {
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    pub fn vec3(&mut self, std: f64) -> Vector3<f64> {
        Vector3::new(self.normal(), self.normal(), self.normal()) * std
    }
}

/// Noise levels of the synthetic sensors.
#[derive(Clone, Copy)]
pub struct SensorNoise {
    pub gyro_rad_s: f64,
    pub accel_m_s2: f64,
    pub mag_ut: f64,
}

impl SensorNoise {
    /// About what the thesis's profile gives and its filter settings assume (Table 4.3 gyro
    /// noise, accelerometer and magnetometer quantisation).
    pub const THESIS: Self = Self {
        gyro_rad_s: 1.1e-4,
        accel_m_s2: 0.011,
        mag_ut: 0.04,
    };
    pub const SMALL: Self = Self {
        gyro_rad_s: 0.002,
        accel_m_s2: 0.02,
        mag_ut: 0.1,
    };
}

/// What an ideal, unaccelerated sensor at attitude `q` reads, plus noise and a gyro bias.
pub fn static_sample(
    t_us: u64,
    q: &UnitQuaternion<f64>,
    gyro_bias_rad_s: &Vector3<f64>,
    with_mag: bool,
    noise: &SensorNoise,
    rng: &mut Noise,
) -> ImuSample {
    let f = q.inverse() * Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
    let m = q.inverse() * Vector3::from(FIELD_NED_UT);
    ImuSample {
        t_us,
        gyro_rad_s: gyro_bias_rad_s + rng.vec3(noise.gyro_rad_s),
        accel_m_s2: f + rng.vec3(noise.accel_m_s2),
        mag_ut: with_mag.then(|| m + rng.vec3(noise.mag_ut)),
    }
}

/// A smooth moving trajectory at `rate_hz` for `duration_s`: body rates are sums of sines, the
/// vehicle flies north-east at 15 m/s and, after 2 s unaccelerated (so filters initialise as
/// on a thesis flight), changes speed sinusoidally by ±2 m/s; GPS at 5 Hz.
/// Returns each IMU sample with the true attitude after it and an optional GPS solution.
pub fn moving_trajectory(
    rate_hz: f64,
    duration_s: f64,
    noise: &SensorNoise,
    seed: u64,
) -> Vec<(ImuSample, Option<GpsSample>, UnitQuaternion<f64>)> {
    let mut rng = Noise::new(seed);
    let dt = 1.0 / rate_hz;
    let n = (duration_s * rate_hz).round() as usize;
    let mut q = estimator::math::Euler::from_degrees(5.0, 3.0, 45.0).to_quaternion();
    let course = 45f64.to_radians();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let t = i as f64 * dt;
        let w = Vector3::new(
            0.3 * (0.7 * t).sin(),
            0.2 * (0.5 * t + 1.0).sin(),
            0.15 * (0.3 * t).cos(),
        );
        q *= UnitQuaternion::from_scaled_axis(w * dt);
        // Speed 15 + 2 (1 − cos(0.4 τ)) m/s along the course from τ = t − 2 s on.
        let tau = (t - 2.0).max(0.0);
        let speed = 15.0 + 2.0 * (1.0 - (0.4 * tau).cos());
        let a_along = 0.8 * (0.4 * tau).sin();
        let a_ned = Vector3::new(course.cos(), course.sin(), 0.0) * a_along;
        let f = q.inverse() * (a_ned - Vector3::new(0.0, 0.0, GRAVITY_M_S2));
        let m = q.inverse() * Vector3::from(FIELD_NED_UT);
        let t_us = (t * 1e6).round() as u64;
        let imu = ImuSample {
            t_us,
            gyro_rad_s: w + rng.vec3(noise.gyro_rad_s),
            accel_m_s2: f + rng.vec3(noise.accel_m_s2),
            mag_ut: Some(m + rng.vec3(noise.mag_ut)),
        };
        let gps_every = (rate_hz / 5.0).round() as usize;
        let gps = (i % gps_every.max(1) == 0).then_some(GpsSample {
            t_us,
            speed_over_ground_m_s: speed,
            course_rad: course,
            alt_msl_m: 100.0,
        });
        out.push((imu, gps, q));
    }
    out
}

/// Inclination (tilt) error between two attitudes, rad: the angle between their down axes.
pub fn tilt_error_rad(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    let da = a.inverse() * Vector3::z();
    let db = b.inverse() * Vector3::z();
    da.angle(&db)
}
