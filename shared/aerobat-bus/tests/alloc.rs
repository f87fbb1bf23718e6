//! A single-listener `EventLoop` allocates nothing per wake-up, receive or publish: a
//! counting global
//! allocator (this test binary of its own) counts the allocations of the loop's thread
//! while a publisher thread streams 2000 `Imu` samples at ~1 kHz into a loop with a
//! deadline and a timer, then pauses (the deadline must be missed), then sends a last
//! sample that stops the loop. The same scenario on the `WaitSet` path
//! (`EventLoop::force_waitset`) is the control: it must count allocations, so the test
//! would fail on the old loop.

use aerobat_bus::{Bus, BusConfig, Control, EventLoop, Exit, Wake};
use aerobat_messages::{Header, Imu, StateEstimate};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::mpsc;
use std::time::{Duration, Instant};

struct Counting;

thread_local! {
    /// Whether this thread's allocations are counted, and how many were.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

fn count_one() {
    // const-initialised thread-locals without destructors: no allocation, no recursion
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Start counting this thread's allocations from zero / stop and return the count.
fn start_counting() {
    COUNT.with(|c| c.set(0));
    COUNTING.with(|c| c.set(true));
}
fn stop_counting() -> u64 {
    COUNTING.with(|c| c.set(false));
    COUNT.with(Cell::get)
}

const WARMUP: usize = 200;
const TICK: Duration = Duration::from_millis(5);
const DEADLINE: Duration = Duration::from_millis(40);
const PAUSE: Duration = Duration::from_millis(200);
const STOP_SEQ: u64 = u64::MAX;

#[derive(Debug)]
struct Outcome {
    uses_waitset: bool,
    exit: Exit,
    /// Allocations of the loop's thread from the end of the warm-up to the loop's return.
    allocs: u64,
    /// Answers published while counting.
    published: u64,
    /// Wake-ups (callbacks) in that window.
    wakes: u64,
    /// Sequence numbers received, in order (the stop sample excluded).
    seqs: Vec<u64>,
    /// Ticks in the counted window and its length.
    ticks: u64,
    window: Duration,
    /// Deadline misses once the stream had ended (during the pause) / while it flowed.
    misses_in_pause: u64,
    misses_while_streaming: u64,
}

fn fly(n: usize, force_waitset: bool) -> Outcome {
    let bus = Bus::new(BusConfig::isolated("alloc")).unwrap();
    let prefix = bus.prefix().to_string();
    let sub = bus.subscriber::<Imu>().unwrap();
    // the loop answers every sample on another topic, as the estimator does (its
    // subscriber connected, so every publish delivers)
    let echo = bus.publisher::<StateEstimate>().unwrap();
    let _echo_sub = bus.subscriber::<StateEstimate>().unwrap();
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let publisher = std::thread::spawn(move || {
        let bus = Bus::new(BusConfig::new("alloc_pub").with_prefix(prefix)).unwrap();
        let p = bus.publisher::<Imu>().unwrap();
        ready_rx.recv().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        let imu = |seq| Imu {
            header: Header::new(seq, seq),
            gyro: [0.01, 0.02, 0.03],
            accel: [0.0, 0.0, 9.81],
        };
        for seq in 0..n as u64 {
            p.publish(&imu(seq)).unwrap();
            std::thread::sleep(Duration::from_millis(1));
        }
        // silence: the watchdog must bark
        std::thread::sleep(PAUSE);
        p.publish(&imu(STOP_SEQ)).unwrap();
        // alive until the loop has read it
        let _ = done_rx.recv_timeout(Duration::from_secs(30));
    });

    let waitset = bus.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    if force_waitset {
        lp.force_waitset();
    }
    let on_imu = lp.on_message_with_deadline(&sub, DEADLINE).unwrap();
    let tick = lp.every(TICK).unwrap();
    let uses_waitset = lp.uses_waitset();

    // everything the callback touches exists before counting starts
    let mut seqs: Vec<u64> = Vec::with_capacity(n + 1);
    let mut stopped = false;
    let (mut counting, mut wakes, mut ticks, mut published) = (false, 0u64, 0u64, 0u64);
    let (mut misses_in_pause, mut misses_while_streaming) = (0u64, 0u64);
    let mut started = Instant::now();
    ready_tx.send(()).unwrap();
    let exit = lp
        .run(|w| {
            match w {
                Wake::Message(t) if t == on_imu => {
                    sub.drain(|m| {
                        if m.header.seq == STOP_SEQ {
                            stopped = true;
                        } else {
                            seqs.push(m.header.seq);
                            let e = StateEstimate {
                                header: Header::new(m.header.stamp_ns, m.header.seq),
                                ..Default::default()
                            };
                            echo.publish(&e).unwrap();
                            published += u64::from(counting);
                        }
                    })
                    .unwrap();
                }
                Wake::DeadlineMissed(t) if t == on_imu => {
                    if seqs.len() >= n {
                        misses_in_pause += 1;
                    } else {
                        misses_while_streaming += 1;
                    }
                }
                Wake::Tick(t) if t == tick => ticks += u64::from(counting),
                _ => {}
            }
            wakes += u64::from(counting);
            if !counting && seqs.len() >= WARMUP {
                counting = true;
                started = Instant::now();
                start_counting();
            }
            if stopped {
                Control::Stop
            } else {
                Control::Continue
            }
        })
        .unwrap();
    let allocs = stop_counting();
    let window = started.elapsed();
    done_tx.send(()).unwrap();
    publisher.join().unwrap();
    Outcome {
        uses_waitset,
        exit,
        allocs,
        published,
        wakes,
        seqs,
        ticks,
        window,
        misses_in_pause,
        misses_while_streaming,
    }
}

fn check_the_flight(o: &Outcome, n: usize) {
    assert_eq!(o.exit, Exit::Stopped);
    // every sample, in order, once
    assert_eq!(o.seqs.len(), n, "received {} of {n}", o.seqs.len());
    assert!(
        o.seqs.iter().enumerate().all(|(i, s)| *s == i as u64),
        "in order without gaps"
    );
    // ticks at the timer's rate (loose: a loaded machine runs late, never early; no
    // burst after a late wake-up)
    let expected = o.window.as_secs_f64() / TICK.as_secs_f64();
    assert!(
        o.ticks as f64 >= expected / 2.0 && o.ticks as f64 <= expected + 2.0,
        "{} ticks in {:?}, expected about {expected:.0}",
        o.ticks,
        o.window
    );
    // the watchdog barked in the pause (200 ms silence, 40 ms deadline: about 5)
    assert!(
        (1..=10).contains(&o.misses_in_pause),
        "{} deadline misses in the pause",
        o.misses_in_pause
    );
}

#[test]
fn a_single_listener_loop_allocates_nothing_per_wake_up() {
    let n = 2000;
    let o = fly(n, false);
    println!(
        "single listener: {} allocations in {} wake-ups over {:?} ({} ticks, {} deadline misses in the pause, {} while streaming)",
        o.allocs, o.wakes, o.window, o.ticks, o.misses_in_pause, o.misses_while_streaming
    );
    assert!(!o.uses_waitset, "one listener: the direct path");
    check_the_flight(&o, n);
    assert!(o.wakes as usize >= (n - WARMUP) / 2, "{} wake-ups", o.wakes);
    // The loop, its wake-ups, the receiving and the publishing allocate nothing. (With
    // iceoryx2's own `ipc::Service`, `Publisher::loan_uninit` makes an `Rc` for every
    // loaned sample, `ChunkMutSharedState::new`: one allocation per answer published;
    // `aerobat_bus::Service` recycles that block.)
    assert!(o.published as usize >= n - WARMUP - 1, "{} answers", o.published);
    assert_eq!(
        o.allocs, 0,
        "{} allocations in {} steady-state wake-ups with {} answers published",
        o.allocs, o.wakes, o.published
    );
}

/// The control: the same flight through iceoryx2's `WaitSet` allocates on every wake-up
/// with an event, so the assertion above would fail on the old loop.
#[test]
fn the_waitset_path_allocates_per_wake_up() {
    let n = 600;
    let o = fly(n, true);
    println!(
        "waitset: {} allocations in {} wake-ups over {:?} ({:.2} per wake-up)",
        o.allocs,
        o.wakes,
        o.window,
        o.allocs as f64 / o.wakes.max(1) as f64
    );
    assert!(o.uses_waitset);
    check_the_flight(&o, n);
    assert!(
        o.allocs >= (n - WARMUP) as u64,
        "the WaitSet allocates at least once per message wake-up: {} in {} wake-ups",
        o.allocs,
        o.wakes
    );
}
