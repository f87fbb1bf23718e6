//! The update steps allocate nothing: a counting global allocator (per thread, so the
//! test harness's own threads do not count) sees zero allocations across thousands of
//! outer- and inner-loop steps after construction, on the normal path, the held
//! (free-fall) path, the saturated path and the error path.

use aerobat_control::{InnerLoop, OuterLoop, StateEstimate};
#[path = "common/mod.rs"]
mod common;

use aerobat_math::{FlatOutput, Quat, Vec3};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCS.with(|c| c.get())
}

#[test]
fn outer_and_inner_steps_do_not_allocate() {
    // GIVEN both loops constructed (construction may allocate: the vehicle name, errors)
    let (v, g) = common::shipped(false);
    let mut outer = OuterLoop::new(&v, &g.position).unwrap();
    let mut inner = InnerLoop::new(&v, &g.attitude).unwrap();
    let mut est = StateEstimate {
        pos: Vec3::zeros(),
        vel: Vec3::zeros(),
        q: Quat::from_euler(0.2, -0.1, 0.3),
        omega: Vec3::new(0.5, 0.0, -0.2),
    };
    let mut r = FlatOutput::hover(Vec3::zeros(), 0.0);
    let mut ok = 0usize;
    let mut errors = 0usize;
    // WHEN 1000 outer steps and 10 000 inner steps run through normal, free-fall (held),
    // saturated and invalid inputs
    let before = allocations();
    for k in 0..1000 {
        let t = k as f64 * 0.01;
        r.t = t;
        r.acc = match k % 4 {
            0 => Vec3::new(t.sin(), t.cos(), 0.0),
            1 => Vec3::new(0.0, 0.0, -9.81), // free fall: held
            2 => Vec3::new(30.0, 0.0, 10.0), // beyond 4 f_max: saturated
            _ => Vec3::new(0.0, 0.0, -20.0), // straight down: held
        };
        r.sigma = if k % 7 == 0 { -1.0 } else { 1.0 };
        est.pos = Vec3::new(0.1 * t.cos(), 0.0, 0.05);
        if k % 50 == 0 {
            est.vel.x = f64::NAN; // an invalid estimate: an error, still no allocation
        } else {
            est.vel.x = 0.0;
        }
        match outer.update(&est, &r, 0.01) {
            Ok(cmd) => {
                for j in 0..10 {
                    let q = Quat::from_euler(0.01 * j as f64, 0.3, t);
                    let m = inner.update(&cmd, &q, &est.omega).unwrap();
                    ok += m.thrust.len();
                }
                let mut bad = cmd;
                bad.omega_d.y = f64::INFINITY;
                if inner.update(&bad, &est.q, &est.omega).is_err() {
                    errors += 1;
                }
            }
            Err(_) => errors += 1,
        }
    }
    let after = allocations();
    // THEN no step allocated (and the paths were exercised)
    assert!(ok > 0 && errors > 0);
    assert_eq!(
        after - before,
        0,
        "the update steps allocated {} times",
        after - before
    );
    // and the counter works: a Vec allocates once
    let v: Vec<u8> = Vec::with_capacity(8);
    assert_eq!(allocations() - after, 1);
    drop(v);
}
