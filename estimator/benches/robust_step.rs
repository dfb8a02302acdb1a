//! One step of the robust filter (9-D sample at 285.714 Hz), for comparison with VQF's
//! 0.54 µs per 9-D sample.

use criterion::{Criterion, criterion_group, criterion_main};
use estimator::filter::{AttitudeFilter, ImuSample};
use estimator::robust::RobustFilter;
use nalgebra::Vector3;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut filter = RobustFilter::with_defaults();
    let mut t_us = 0u64;
    let mut k = 0u64;
    c.bench_function("robust_step_9d_moving", |b| {
        b.iter(|| {
            t_us += 3500;
            k += 1;
            let ph = k as f64 * 0.01;
            let s = ImuSample {
                t_us,
                gyro_rad_s: Vector3::new(0.5 * ph.sin(), 0.3 * ph.cos(), 0.2),
                accel_m_s2: Vector3::new(0.3 * ph.cos(), 0.2, 9.8),
                mag_ut: Some(Vector3::new(15.0, 1.0, 40.0)),
            };
            filter.update_imu(black_box(&s));
            black_box(filter.attitude())
        })
    });
    let mut filter = RobustFilter::with_defaults();
    let mut t_us = 0u64;
    c.bench_function("robust_step_9d_rest", |b| {
        b.iter(|| {
            t_us += 3500;
            let s = ImuSample {
                t_us,
                gyro_rad_s: Vector3::new(0.001, -0.002, 0.003),
                accel_m_s2: Vector3::new(0.0, 0.0, 9.81),
                mag_ut: Some(Vector3::new(15.0, 1.0, 40.0)),
            };
            filter.update_imu(black_box(&s));
            black_box(filter.attitude())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
