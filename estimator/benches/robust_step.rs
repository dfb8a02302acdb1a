//! One step of the robust filter (9-D sample at 285.714 Hz), for comparison with VQF's
//! 0.54 µs per 9-D sample.
//!
//! Two measurements: criterion's usual wall time, and the benchmark thread's own CPU time
//! (`CLOCK_THREAD_CPUTIME_ID` through the `cpu-time` crate), which other processes sharing the
//! cores do not inflate. On a busy machine the second is the meaningful figure.

use criterion::measurement::Measurement;
use criterion::{Criterion, criterion_group, criterion_main};
use estimator::filter::{AirSample, AttitudeFilter, GpsSample, ImuSample};
use estimator::robust::{RobustConfig, RobustFilter};
use nalgebra::Vector3;
use std::hint::black_box;

#[path = "support/thread_cpu.rs"]
mod thread_cpu;
use thread_cpu::ThreadCpuTime;

fn moving_sample(k: u64) -> ImuSample {
    let ph = k as f64 * 0.01;
    ImuSample {
        t_us: 1_000 + k * 3500,
        gyro_rad_s: Vector3::new(0.5 * ph.sin(), 0.3 * ph.cos(), 0.2),
        accel_m_s2: Vector3::new(0.3 * ph.cos(), 0.2, 9.8),
        mag_ut: Some(Vector3::new(15.0, 1.0, 40.0)),
    }
}

fn rest_sample(k: u64) -> ImuSample {
    ImuSample {
        t_us: 1_000 + k * 3500,
        gyro_rad_s: Vector3::new(0.001, -0.002, 0.003),
        accel_m_s2: Vector3::new(0.0, 0.0, 9.81),
        mag_ut: Some(Vector3::new(15.0, 1.0, 40.0)),
    }
}

fn steps<M: Measurement + 'static>(c: &mut Criterion<M>, suffix: &str) {
    for (name, make) in [
        (
            "robust_step_9d_moving",
            moving_sample as fn(u64) -> ImuSample,
        ),
        ("robust_step_9d_rest", rest_sample),
    ] {
        let mut filter = RobustFilter::with_defaults();
        let mut k = 0u64;
        c.bench_function(&format!("{name}{suffix}"), |b| {
            b.iter(|| {
                k += 1;
                filter.update_imu(black_box(&make(k)));
                black_box(filter.attitude())
            })
        });
    }
}

/// The aircraft configuration (`RobustConfig::thesis_head`: known field, so dip and the
/// tilt-coupled heading are used, and airspeed, so the coordinated-flight bank reference is;
/// 50 Hz) in a banked turn, a GPS fix every tenth step.
fn thesis_head_steps<M: Measurement + 'static>(c: &mut Criterion<M>, suffix: &str) {
    let mut filter = match RobustFilter::new(RobustConfig::thesis_head()) {
        Ok(f) => f,
        Err(e) => panic!("thesis_head config: {e}"),
    };
    let mut k = 0u64;
    c.bench_function(&format!("robust_step_thesis_head_gps{suffix}"), |b| {
        b.iter(|| {
            k += 1;
            let t_us = 1_000 + k * 20_000;
            if k % 10 == 0 {
                let course = (k as f64 * 0.0045).rem_euclid(std::f64::consts::TAU);
                filter.update_gps(black_box(&GpsSample {
                    t_us,
                    speed_over_ground_m_s: 25.0,
                    course_rad: course,
                    alt_msl_m: 889.0,
                }));
            }
            filter.update_air(black_box(&AirSample {
                t_us,
                airspeed_m_s: 25.0,
            }));
            let yaw = k as f64 * 0.0045;
            filter.update_imu(black_box(&ImuSample {
                t_us,
                gyro_rad_s: Vector3::new(0.0, 0.113, 0.196),
                accel_m_s2: Vector3::new(0.3, 0.0, -11.3),
                mag_ut: Some(Vector3::new(19.23 * yaw.cos(), -19.23 * yaw.sin(), -13.3)),
            }));
            black_box(filter.attitude())
        })
    });
}

fn wall(c: &mut Criterion) {
    steps(c, "");
    thesis_head_steps(c, "");
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    steps(c, "_cpu");
    thesis_head_steps(c, "_cpu");
}

criterion_group!(wall_time, wall);
criterion_group! {
    name = cpu_time;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_time, cpu_time);
