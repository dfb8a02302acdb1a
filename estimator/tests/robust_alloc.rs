//! The robust filter's step allocates nothing: a counting global allocator watches a run of
//! 9-D, 6-D and GPS updates after construction, with the default settings and with the
//! aircraft's (`RobustConfig::thesis_head`: known field, airspeed and the coordinated-flight
//! reference).
#![allow(unsafe_code)] // a GlobalAlloc implementation is unsafe by definition

use estimator::filter::{AirSample, AttitudeFilter, GpsSample, ImuSample};
use estimator::robust::{RobustConfig, RobustFilter};
use nalgebra::Vector3;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

thread_local! {
    // Only allocations of the thread under test count (the test harness has its own).
    static WATCHED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if WATCHED.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    }
}

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_does_not_allocate() {
    let samples: Vec<ImuSample> = (0..20_000u64)
        .map(|k| {
            let ph = k as f64 * 0.003;
            ImuSample {
                t_us: 1_000 + k * 3_500,
                gyro_rad_s: if k < 2_000 {
                    Vector3::new(1e-4, -2e-4, 1e-4)
                } else {
                    Vector3::new(0.8 * ph.sin(), 0.5 * ph.cos(), 0.3)
                },
                accel_m_s2: Vector3::new(0.5 * ph.sin(), 0.1, 9.8),
                mag_ut: (k % 7 != 0).then(|| Vector3::new(18.0 + ph.cos(), 2.0, 45.0)),
            }
        })
        .collect();
    let gps = GpsSample {
        t_us: 30_000_000,
        speed_over_ground_m_s: 20.0,
        course_rad: 0.4,
        alt_msl_m: 300.0,
    };
    let aircraft = RobustFilter::new(RobustConfig::thesis_head()).expect("thesis_head");
    let mut after = 0;
    for (mut filter, air) in [(RobustFilter::with_defaults(), false), (aircraft, true)] {
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        WATCHED.with(|w| w.set(true));
        for (k, s) in samples.iter().enumerate() {
            if air {
                filter.update_air(&AirSample {
                    t_us: s.t_us,
                    airspeed_m_s: 22.0,
                });
            }
            filter.update_imu(s);
            if k % 57 == 0 {
                filter.update_gps(&GpsSample {
                    t_us: s.t_us,
                    ..gps
                });
            }
            std::hint::black_box(filter.attitude());
        }
        WATCHED.with(|w| w.set(false));
        after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(
            after - before,
            0,
            "the filter (airspeed: {air}) allocated {} times",
            after - before
        );
        assert!(filter.status().healthy, "airspeed: {air}");
        if air {
            assert!(
                filter.nis().coordinated.count > 10_000,
                "{:?}",
                filter.nis()
            );
        }
    }
    // The counter works: a Vec allocation on the watched thread is seen.
    WATCHED.with(|w| w.set(true));
    let v = std::hint::black_box(vec![1u8; 64]);
    WATCHED.with(|w| w.set(false));
    drop(v);
    assert!(
        ALLOCATIONS.load(Ordering::SeqCst) > after,
        "counting allocator saw nothing"
    );
}
