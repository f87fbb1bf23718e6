//! Zero heap allocations in the 1 kHz path after construction (counting allocator).

mod common;
use aerobat_estimator::{Estimator, EstimatorParams, MocapOutcome};
use aerobat_math::Vec3;
use aerobat_sensors::{Imu, ImuParams, ImuSample, MocapParams, MotionCapture};
use common::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Counts the allocations (alloc, alloc_zeroed, realloc) made by the current thread.
struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    ALLOCS.with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCS.with(|c| c.get())
}

#[test]
fn predict_and_update_do_not_allocate() {
    // GIVEN an estimator, an IMU and a motion capture built (all allocation happens here)
    // and the truth precomputed
    // WHEN 4.6 s of the backflip run through them: 4600 predicts, ~450 delayed frames
    // fused (each re-propagating 10 steps), a dropout, an outlier rejected, health and
    // estimate read every step
    // THEN the counting allocator sees zero allocations in that loop.
    let truth = fly_backflip(0.3);
    let imu_p = ImuParams::conservative();
    let mocap_p = MocapParams::conservative();
    let mut imu = Imu::new(imu_p.clone(), 1).unwrap();
    let mut mocap = MotionCapture::new(mocap_p.clone(), 2).unwrap();
    mocap.schedule_dropout(2.0, 0.5).unwrap();
    let mut est = Estimator::new(EstimatorParams::matched(&imu_p, &mocap_p)).unwrap();
    let (mut fused, mut rejected, mut checksum) = (0u32, 0u32, 0.0);
    let before = allocations();
    for s in &truth {
        let sample: ImuSample = imu.measure(s.t, &s.omega, &s.specific_force);
        est.predict(&sample, DT).unwrap();
        mocap.observe(s.t, &s.pos, &s.q);
        while let Some(mut m) = mocap.poll(s.t) {
            if (m.t - 3.0).abs() < 1e-6 {
                m.pos += Vec3::new(1.0, 0.0, 0.0);
            }
            match est.update_mocap(&m).unwrap() {
                MocapOutcome::Rejected { .. } => rejected += 1,
                _ => fused += 1,
            }
        }
        checksum += est.health().position_std.x + est.estimate().map_or(0.0, |e| e.pos.x);
    }
    let n = allocations() - before;
    assert_eq!(n, 0, "{n} allocations in the loop");
    assert!(
        fused > 400 && rejected == 1 && checksum.is_finite(),
        "{fused} fused, {rejected} rejected"
    );
    // and the counter works
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before && v.len() == 16);
    let _ = Estimator::new(EstimatorParams::default()).unwrap();
}
