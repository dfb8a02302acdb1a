//! One step of each filter (`update_imu` with a 9-D sample, a GPS solution every tenth step
//! for the mEKFs), on a moving trajectory so every correction runs. Target: mEKF-7s under
//! 1 µs per step (the thesis's DSP needed 2.12 ms).
//!
//! Each filter is measured twice: criterion's wall time, and the benchmark thread's CPU time
//! (`step_cpu`), the meaningful figure on a machine shared with other work.

use criterion::measurement::Measurement;
use criterion::{Criterion, criterion_group, criterion_main};
use estimator::filter::{GpsSample, ImuSample};
use estimator::filters::{FilterSettings, NAMES, by_name};
use estimator::math::GRAVITY_M_S2;
use nalgebra::{UnitQuaternion, Vector3};
use std::hint::black_box;

#[path = "support/thread_cpu.rs"]
mod thread_cpu;
use thread_cpu::ThreadCpuTime;

fn samples(n: usize) -> Vec<(ImuSample, Option<GpsSample>)> {
    let dt = 0.02;
    let mut q = UnitQuaternion::identity();
    (0..n)
        .map(|i| {
            let t = i as f64 * dt;
            let w = Vector3::new(0.3 * (0.7 * t).sin(), 0.2 * (0.5 * t).cos(), 0.1);
            q *= UnitQuaternion::from_scaled_axis(w * dt);
            let imu = ImuSample {
                t_us: (t * 1e6) as u64,
                gyro_rad_s: w,
                accel_m_s2: q.inverse() * Vector3::new(0.3, 0.0, -GRAVITY_M_S2),
                mag_ut: Some(q.inverse() * Vector3::new(20.0, 0.0, 43.0)),
            };
            let gps = (i % 10 == 0).then_some(GpsSample {
                t_us: imu.t_us,
                speed_over_ground_m_s: 20.0 + 0.1 * t,
                course_rad: 0.1 * t,
                alt_msl_m: 100.0 + t,
            });
            (imu, gps)
        })
        .collect()
}

fn steps<M: Measurement + 'static>(c: &mut Criterion<M>, group_name: &str) {
    let data = samples(4096);
    let settings = FilterSettings::thesis();
    let mut group = c.benchmark_group(group_name);
    for name in NAMES {
        let mut f = by_name(name, &settings).unwrap();
        let mut i = 0usize;
        group.bench_function(*name, |b| {
            b.iter(|| {
                let (imu, gps) = &data[i % data.len()];
                // Wrapping around restarts time; reset so every step is a real step.
                if i % data.len() == 0 {
                    f.reset();
                }
                if let Some(g) = gps {
                    f.update_gps(g);
                }
                f.update_imu(black_box(imu));
                i += 1;
                black_box(f.attitude())
            })
        });
    }
    group.finish();
}

fn wall(c: &mut Criterion) {
    steps(c, "step");
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    steps(c, "step_cpu");
}

criterion_group!(wall_time, wall);
criterion_group! {
    name = cpu_time;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_time, cpu_time);
