//! `HotPath` with `CountingAllocator` installed (this test binary's global allocator):
//! the count is checked against allocations the test makes on purpose (a known number
//! per step), so a counter that missed or double-counted them would fail.

use aerobat_runtime::hot::counting_installed;
use aerobat_runtime::{CountingAllocator, HotPath};
use std::hint::black_box;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn allocations_inside_counted_steps_are_counted_exactly() {
    // GIVEN a hot path with a warm-up of 5 steps
    let mut hot = HotPath::new("test", "path", 5);
    let mut kept: Vec<Box<u64>> = Vec::with_capacity(64);
    // WHEN each of 20 steps makes 2 boxes (a `Vec` with room: no growth) and the code
    // between steps allocates too
    for i in 0..20u64 {
        hot.step(|| {
            kept.push(black_box(Box::new(i)));
            kept.push(black_box(Box::new(i + 1)));
        });
        black_box(vec![0u8; 32]);
    }
    // THEN exactly the 15 counted steps' 30 boxes are counted
    assert!(counting_installed());
    assert_eq!(hot.counted_steps(), 15);
    assert_eq!(hot.allocations(), 30);
    assert_eq!(kept.len(), 40);
}

#[test]
fn a_step_that_only_reuses_memory_counts_nothing_and_other_threads_do_not_count() {
    // GIVEN a buffer made before counting
    let mut hot = HotPath::new("test", "path", 0);
    let mut buf: Vec<f64> = Vec::with_capacity(1000);
    // WHEN steps fill and clear it while another thread allocates all along
    let other = std::thread::spawn(|| {
        for i in 0..10_000u64 {
            black_box(Box::new(i));
        }
    });
    for _ in 0..200 {
        hot.step(|| {
            buf.clear();
            buf.extend((0..1000).map(|k| k as f64));
        });
    }
    other.join().unwrap();
    // THEN nothing is counted
    assert_eq!(hot.counted_steps(), 200);
    assert_eq!(hot.allocations(), 0);
    // AND one growth past the capacity is seen: a realloc counts
    hot.step(|| buf.extend([1.0; 10]));
    assert_eq!(hot.allocations(), 1);
}

#[test]
fn allocations_of_a_step_that_handles_a_fault_are_counted_apart() {
    // GIVEN a hot path without warm-up
    let mut hot = HotPath::new("test", "path", 0);
    let mut kept: Vec<String> = Vec::with_capacity(64);
    // WHEN 10 steps each format one error message (1 allocation) and only every other
    // one reports the fault, as the shells do when they refuse an input
    for i in 0..10u64 {
        hot.step(|| {
            kept.push(black_box(format!("frame {i} refused")));
            if i % 2 == 0 {
                aerobat_runtime::hot::fault();
            }
        });
    }
    // THEN the 5 faulted steps' 5 allocations are apart, the other 5 stay in the count
    assert_eq!(hot.fault_allocations(), (5, 5));
    assert_eq!(hot.allocations(), 5);
    assert_eq!(kept.len(), 10);
}

#[test]
fn a_step_whose_publish_connects_a_new_listener_is_reported_apart_from_the_steady_state() {
    use aerobat_bus::{Bus, BusConfig};
    use aerobat_messages::{Header, MotorCommand};
    // GIVEN a publisher with one subscriber, warmed up (the first publishes connect it)
    let bus = Bus::new(BusConfig::isolated("hot_reconnect")).unwrap();
    let publisher = bus.publisher::<MotorCommand>().unwrap();
    let _first = bus.subscriber::<MotorCommand>().unwrap();
    let cmd = |seq| MotorCommand {
        header: Header::new(seq, seq),
        ..Default::default()
    };
    let mut hot = HotPath::new("test", "path", 10);
    let mut seq = 0;
    let mut step = |hot: &mut HotPath| {
        seq += 1;
        hot.step(|| publisher.publish(&cmd(seq)).unwrap());
    };
    for _ in 0..50 {
        step(&mut hot);
    }
    // THEN steady publishing allocates nothing
    assert_eq!(hot.allocations(), 0);
    assert_eq!(hot.reconnect_allocations(), (0, 0));
    // WHEN a second subscriber with its listener appears (made outside any step), and
    // the next publish connects it
    let second = bus.subscriber::<MotorCommand>().unwrap();
    step(&mut hot);
    // THEN that one step allocated (iceoryx2 connecting the ports: the oracle that the
    // case is real) and is reported apart; the steady-state count stays 0
    let (allocs, steps) = hot.reconnect_allocations();
    assert_eq!(steps, 1);
    assert!(
        allocs > 0,
        "connecting a listener allocated nothing: the case is not exercised"
    );
    assert_eq!(hot.allocations(), 0);
    // AND once connected, steps are steady again; dropping the subscriber is a change too
    for _ in 0..20 {
        step(&mut hot);
    }
    assert_eq!(hot.reconnect_allocations().1, 1);
    drop(second);
    for _ in 0..5 {
        step(&mut hot);
    }
    assert_eq!(hot.reconnect_allocations().1, 2, "the dropped port is a change");
    assert_eq!(hot.allocations(), 0);
}

#[test]
fn a_step_whose_receive_meets_a_new_or_gone_publisher_is_reported_apart() {
    use aerobat_bus::{Bus, BusConfig};
    use aerobat_messages::{Header, MotorCommand};
    // GIVEN a subscriber receiving from one publisher, warmed up
    let bus = Bus::new(BusConfig::isolated("hot_receive_reconnect")).unwrap();
    let subscriber = bus.subscriber::<MotorCommand>().unwrap();
    let first = bus.publisher::<MotorCommand>().unwrap();
    let cmd = |seq| MotorCommand {
        header: Header::new(seq, seq),
        ..Default::default()
    };
    let mut hot = HotPath::new("test", "path", 10);
    let mut seq = 0;
    let mut step = |hot: &mut HotPath, publisher: &aerobat_bus::Publisher<MotorCommand>| {
        seq += 1;
        publisher.publish(&cmd(seq)).unwrap();
        hot.step(|| while subscriber.receive().unwrap().is_some() {});
    };
    for _ in 0..50 {
        step(&mut hot, &first);
    }
    assert_eq!(hot.allocations(), 0, "steady receiving allocates nothing");
    // WHEN a second publisher appears (made outside any step) and the next receive
    // connects to it, and later the first one goes away
    let second = bus.publisher::<MotorCommand>().unwrap();
    step(&mut hot, &second);
    for _ in 0..20 {
        step(&mut hot, &second);
    }
    drop(first);
    for _ in 0..20 {
        step(&mut hot, &second);
    }
    // THEN the steps that met the change are reported apart (iceoryx2 allocated in
    // them: the oracle that the case is real), the steady-state count stays 0
    let (allocs, steps) = hot.reconnect_allocations();
    assert!(
        allocs > 0,
        "connecting to a publisher allocated nothing: the case is not exercised"
    );
    assert!((1..=4).contains(&steps), "{steps} steps reported apart");
    assert_eq!(hot.allocations(), 0);
}
