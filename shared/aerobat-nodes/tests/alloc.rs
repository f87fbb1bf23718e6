//! The 1 kHz paths allocate nothing: a counting global allocator around the in-process
//! lock-step runner (sim, estimator, controller, bridge; the planner only answers the
//! start mission, before the counted steps).

use aerobat_nodes::lockstep::Lockstep;
use aerobat_nodes::StackConfig;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Only the thread that runs the stack is counted: the test harness's own thread
    // allocates while it books the test it started, and on a loaded machine it may do so
    // late, inside the counted steps.
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTED.try_with(Cell::get).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn a_lockstep_flight_allocates_nothing_per_step() {
    // GIVEN the whole stack in one thread flying the climb (take-off, mission, landing)
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut cfg = StackConfig::default();
    cfg.resolve_paths(&root.join("config"));
    cfg.stack.mission = Some(root.join("config/missions/climb-1m.toml"));
    let stack = cfg.load_referenced(Path::new("test")).unwrap();
    let mut run = Lockstep::new(&stack).unwrap();
    let mut sink = 0u64;
    // (the first steps deliver the plan: its trajectory is converted once)
    for _ in 0..100 {
        let e = run.step(|p| sink += p.bytes().len() as u64);
        assert!(e.is_empty());
    }
    // WHEN 5000 more steps fly through take-off, the climb and the landing
    COUNTED.set(true);
    let before = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..5000 {
        let e = run.step(|p| sink += p.bytes().len() as u64);
        assert!(e.is_empty());
    }
    let n = ALLOCS.load(Ordering::Relaxed) - before;
    COUNTED.set(false);
    // THEN not one allocation happened
    assert!(sink > 0);
    assert_eq!(n, 0, "{n} allocations in 5000 steps");
}
