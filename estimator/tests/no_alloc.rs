//! A filter step allocates nothing: a counting global allocator sees zero allocations on this
//! thread across thousands of steps of every filter (after construction).
#![allow(unsafe_code)] // a GlobalAlloc impl is unsafe by definition

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::{SensorNoise, moving_trajectory};
use estimator::filters::{FilterSettings, NAMES, by_name};

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is a
// const-initialised thread-local Cell, which never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCS.with(Cell::get)
}

#[test]
fn no_filter_step_allocates() {
    let data = moving_trajectory(100.0, 20.0, &SensorNoise::SMALL, 3);
    for settings in [FilterSettings::thesis(), FilterSettings::broad()] {
        for name in NAMES {
            let mut f = by_name(name, &settings).unwrap();
            // The counter works: building a boxed filter allocates.
            let before = allocations();
            let probe = Box::new(1u8);
            assert!(allocations() > before);
            drop(probe);

            let before = allocations();
            for (i, (imu, gps, _)) in data.iter().enumerate() {
                if let Some(g) = gps {
                    f.update_gps(g);
                }
                // Every fifth sample without magnetometer: the 6-D path too.
                let mut imu = *imu;
                if i % 5 == 0 {
                    imu.mag_ut = None;
                }
                f.update_imu(&imu);
                std::hint::black_box(f.attitude());
            }
            let st = f.status();
            assert_eq!(allocations() - before, 0, "{name} allocated");
            assert!(st.initialised && st.healthy, "{name}");
        }
    }
}
