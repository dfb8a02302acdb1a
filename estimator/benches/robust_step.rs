//! One step of the robust filter (9-D sample at 285.714 Hz), for comparison with VQF's
//! 0.54 µs per 9-D sample.
//!
//! Two measurements: criterion's usual wall time, and the benchmark thread's own CPU time
//! (`CLOCK_THREAD_CPUTIME_ID` through the `cpu-time` crate), which other processes sharing the
//! cores do not inflate. On a busy machine the second is the meaningful figure.

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use estimator::filter::{AttitudeFilter, ImuSample};
use estimator::robust::RobustFilter;
use nalgebra::Vector3;
use std::hint::black_box;

/// CPU time of the current thread, ns.
struct ThreadCpuTime;

struct NsFormatter;

impl ValueFormatter for NsFormatter {
    fn scale_values(&self, typical_ns: f64, values: &mut [f64]) -> &'static str {
        if typical_ns < 1e3 {
            "ns (CPU)"
        } else {
            values.iter_mut().for_each(|v| *v *= 1e-3);
            "µs (CPU)"
        }
    }

    fn scale_throughputs(
        &self,
        _typical: f64,
        _t: &Throughput,
        values: &mut [f64],
    ) -> &'static str {
        values.iter_mut().for_each(|v| *v = 0.0);
        "n/a"
    }

    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

impl Measurement for ThreadCpuTime {
    type Intermediate = cpu_time::ThreadTime;
    type Value = u64;
    fn start(&self) -> cpu_time::ThreadTime {
        cpu_time::ThreadTime::now()
    }
    fn end(&self, start: cpu_time::ThreadTime) -> u64 {
        start.elapsed().as_nanos() as u64
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &NsFormatter
    }
}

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

fn wall(c: &mut Criterion) {
    steps(c, "");
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    steps(c, "_cpu");
}

criterion_group!(wall_time, wall);
criterion_group! {
    name = cpu_time;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_time, cpu_time);
