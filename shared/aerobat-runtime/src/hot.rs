//! Counting the heap allocations of a service's 1 kHz path while it flies.
//!
//! A binary installs [`CountingAllocator`] as its global allocator (one line in its
//! `main.rs`: `aerobat` and the sim, estimator and bridge binaries do). A service wraps
//! each pass of its hot loop in [`HotPath::step`]; after a warm-up (the first publish of
//! each topic, lazy initialisation, log call sites registering), every allocation,
//! reallocation or zeroed allocation the thread makes inside a step is counted. At stop
//! the service logs the count with [`HotPath::report`] (info level):
//! `sim 1 kHz path: N steps after a warm-up of W, A heap allocations`, so any flight's log
//! shows whether its 1 kHz path allocated. Allocations outside a step (start-up, warnings
//! on error paths that the shell takes outside, other threads) are not counted.
//!
//! iceoryx2 allocates when it connects or drops a port: the publish that first meets a
//! new subscriber or listener (a peer started, e.g. restarted) or finds one gone (a peer
//! stopped, e.g. the sim at the end of a flight before the last estimates reach the
//! bridge), and the receive that first meets a new or gone publisher (the estimator's,
//! when the sim stops while it still steps). Those steps are topology changes, not the steady state: a step in which
//! [`aerobat_bus::port_changes`] moved has its allocations reported apart,
//! `...; A heap allocations; B more in C steps where a peer's port connected or dropped`.
//!
//! A step that handles a fault (a refused input, a bus error, a warning: the shell calls
//! [`fault`], as [`crate::Health`]'s refusal and error counters, [`crate::log_sparse`] and
//! [`crate::Warnings`] do) is not the steady state either: formatting the error's message
//! allocates. Its allocations are reported apart too,
//! `...; D more in E steps that handled a fault`, so a loaded machine that makes the
//! estimator refuse a late frame does not hide, or fake, a steady-state allocation.
//!
//! The allocator forwards to the system allocator; counting costs one thread-local read
//! per allocation outside a step.
//!
//! To find where a hot path allocates, run the service with `AEROBAT_HOT_BACKTRACE=1`:
//! the first [`BACKTRACES`] counted allocations of the process print their call stack to
//! stderr (captured with the step's counting paused, so the capture's own allocations
//! are not counted).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};

thread_local! {
    /// Whether this thread is inside a counted step.
    static IN_STEP: Cell<bool> = const { Cell::new(false) };
    /// Allocations this thread made inside counted steps.
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    /// Faults this thread's shell handled ([`fault`]).
    static FAULTS: Cell<u64> = const { Cell::new(0) };
}

/// Marks the current step of this thread as one that handles a fault (a refused input,
/// an error, a warning): its allocations are then counted apart from the steady state's.
/// Cheap (one thread-local increment); harmless outside a step.
pub fn fault() {
    FAULTS.with(|c| c.set(c.get() + 1));
}

/// Set by the first allocation through [`CountingAllocator`]: a report can tell "none
/// counted" from "not counting".
static INSTALLED: AtomicBool = AtomicBool::new(false);

/// How many counted allocations print their call stack with `AEROBAT_HOT_BACKTRACE=1`.
pub const BACKTRACES: u32 = 5;

/// Counted allocations whose call stack may still be printed (0: off). Set from the
/// environment by [`HotPath::new`]: the allocator itself must not read it (that allocates).
static TRACES_LEFT: AtomicU32 = AtomicU32::new(0);

/// The system allocator, counting the allocations made inside [`HotPath::step`].
pub struct CountingAllocator;

impl CountingAllocator {
    #[inline]
    fn count() {
        if !INSTALLED.load(Ordering::Relaxed) {
            INSTALLED.store(true, Ordering::Relaxed);
        }
        // const-initialised thread-locals without destructors: never allocate, usable
        // while the thread is set up or torn down (`try_with`)
        if IN_STEP.try_with(Cell::get).unwrap_or(false) {
            let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
            if TRACES_LEFT.load(Ordering::Relaxed) > 0 {
                Self::trace();
            }
        }
    }

    /// Prints the call stack of a counted allocation, counting paused meanwhile.
    #[cold]
    fn trace() {
        let take = TRACES_LEFT.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1));
        if take.is_err() {
            return;
        }
        IN_STEP.with(|c| c.set(false));
        let bt = std::backtrace::Backtrace::force_capture();
        eprintln!("heap allocation in a counted hot-path step:\n{bt}");
        IN_STEP.with(|c| c.set(true));
    }
}

// SAFETY: every call is forwarded unchanged to `System`.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        Self::count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        Self::count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        Self::count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Whether this process allocates through [`CountingAllocator`] (known once it has
/// allocated anything, which every service has by the time it flies).
pub fn counting_installed() -> bool {
    INSTALLED.load(Ordering::Relaxed)
}

/// One service's hot path: steps and the heap allocations made in them after a warm-up.
#[derive(Debug)]
pub struct HotPath {
    service: &'static str,
    what: &'static str,
    warmup: u64,
    steps: u64,
    /// This thread's count when counting started.
    base: u64,
    /// Allocations made in counted steps that connected or dropped a port.
    reconnect_allocs: u64,
    /// Counted steps that connected or dropped a port.
    reconnect_steps: u64,
    /// Allocations made in counted steps that handled a fault (and changed no port).
    fault_allocs: u64,
    /// Counted steps that handled a fault (and changed no port).
    fault_steps: u64,
}

impl HotPath {
    /// The hot path `what` of `service` (for the report, e.g. `"sim"`, `"1 kHz path"`)
    /// whose first `warmup` steps (count) are not counted.
    pub fn new(service: &'static str, what: &'static str, warmup: u64) -> Self {
        if std::env::var_os("AEROBAT_HOT_BACKTRACE").is_some_and(|v| v == "1") {
            TRACES_LEFT.store(BACKTRACES, Ordering::Relaxed);
        }
        Self {
            service,
            what,
            warmup,
            steps: 0,
            base: ALLOCS.with(Cell::get),
            reconnect_allocs: 0,
            reconnect_steps: 0,
            fault_allocs: 0,
            fault_steps: 0,
        }
    }

    /// The 1 kHz path of the sim, estimator and bridge: a warm-up of 100 steps (0.1 s of
    /// flight: every topic published once, the log call sites registered).
    pub fn one_khz(service: &'static str) -> Self {
        Self::new(service, "1 kHz path", 100)
    }

    /// Runs one pass of the hot loop, counting its allocations once the warm-up is over.
    /// Steps do not nest (an inner step ends the counting of the outer one).
    pub fn step<R>(&mut self, f: impl FnOnce() -> R) -> R {
        self.steps += 1;
        if self.steps <= self.warmup {
            return f();
        }
        let (allocs, changes, faults) = (
            ALLOCS.with(Cell::get),
            aerobat_bus::port_changes(),
            FAULTS.with(Cell::get),
        );
        IN_STEP.with(|c| c.set(true));
        let r = f();
        IN_STEP.with(|c| c.set(false));
        let made = ALLOCS.with(Cell::get) - allocs;
        if aerobat_bus::port_changes() != changes {
            self.reconnect_allocs += made;
            self.reconnect_steps += 1;
        } else if FAULTS.with(Cell::get) != faults {
            self.fault_allocs += made;
            self.fault_steps += 1;
        }
        r
    }

    /// Steps counted so far (after the warm-up).
    pub fn counted_steps(&self) -> u64 {
        self.steps.saturating_sub(self.warmup)
    }

    /// Heap allocations in the counted steps (of this thread, since [`HotPath::new`]),
    /// without those of steps that connected or dropped a port or handled a fault.
    pub fn allocations(&self) -> u64 {
        ALLOCS.with(Cell::get) - self.base - self.reconnect_allocs - self.fault_allocs
    }

    /// Heap allocations in counted steps that connected or dropped a port, and how many
    /// such steps there were.
    pub fn reconnect_allocations(&self) -> (u64, u64) {
        (self.reconnect_allocs, self.reconnect_steps)
    }

    /// Heap allocations in counted steps that handled a fault ([`fault`]) and changed no
    /// port, and how many such steps there were.
    pub fn fault_allocations(&self) -> (u64, u64) {
        (self.fault_allocs, self.fault_steps)
    }

    /// Logs the count (info; a warning when the path allocated), or that nothing was
    /// counted because the binary does not install [`CountingAllocator`].
    pub fn report(&self) {
        let (service, what) = (self.service, self.what);
        let (steps, warmup, allocs) = (self.counted_steps(), self.warmup, self.allocations());
        if !counting_installed() {
            tracing::info!(
                "{service} {what}: {steps} steps; heap allocations not counted (no counting allocator)"
            );
            return;
        }
        let mut reconnects = match self.reconnect_allocations() {
            (0, 0) => String::new(),
            (n, k) => format!("; {n} more in {k} steps where a peer's port connected or dropped"),
        };
        if let (n, k @ 1..) = self.fault_allocations() {
            reconnects += &format!("; {n} more in {k} steps that handled a fault");
        }
        if allocs == 0 {
            tracing::info!(
                "{service} {what}: {steps} steps after a warm-up of {warmup}, 0 heap allocations{reconnects}"
            );
        } else {
            tracing::warn!(
                "{service} {what}: {steps} steps after a warm-up of {warmup}, {allocs} heap allocations{reconnects}"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // This crate's unit tests do not install the allocator (the integration test
    // `tests/hot.rs` does): only the bookkeeping is checked here.
    #[test]
    fn given_a_warm_up_when_stepping_then_only_later_steps_are_counted() {
        let mut hot = HotPath::new("test", "path", 3);
        for i in 0..10 {
            let r = hot.step(|| i * 2);
            assert_eq!(r, i * 2);
        }
        assert_eq!(hot.counted_steps(), 7);
        assert!(!IN_STEP.with(Cell::get), "the flag is cleared after a step");
    }

    #[test]
    fn given_steps_when_one_handles_a_fault_then_it_is_counted_apart() {
        let mut hot = HotPath::new("test", "path", 0);
        hot.step(|| ());
        hot.step(fault);
        hot.step(|| ());
        assert_eq!(hot.counted_steps(), 3);
        assert_eq!(
            hot.fault_allocations().1,
            1,
            "exactly the step that called fault()"
        );
    }
}
