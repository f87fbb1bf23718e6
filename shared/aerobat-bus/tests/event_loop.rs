//! The event loop's two paths: which one a loop takes, and the single-listener path's
//! ticks, deadlines, re-checks and `run_once` with the `WaitSet`'s semantics. Every test
//! has its own prefix.

use aerobat_bus::{Bus, BusConfig, BusError, Control, EventLoop, Exit, Wake};
use aerobat_messages::*;
use std::time::{Duration, Instant};

fn bus(tag: &str) -> Bus {
    Bus::new(BusConfig::isolated(tag)).expect("bus")
}

#[test]
fn one_listener_waits_directly_several_or_none_in_the_waitset() {
    let b = bus("paths");
    let imu = b.subscriber::<Imu>().unwrap();
    let mocap = b.subscriber::<MocapPose>().unwrap();
    let waitset = b.waitset().unwrap();

    let mut timers_only = EventLoop::new(&waitset);
    timers_only.every(Duration::from_millis(10)).unwrap();
    assert!(timers_only.uses_waitset(), "no listener: the WaitSet");
    drop(timers_only);

    let mut lp = EventLoop::new(&waitset);
    lp.on_message_with_deadline(&imu, Duration::from_millis(50))
        .unwrap();
    lp.every(Duration::from_millis(10)).unwrap();
    assert!(!lp.uses_waitset(), "one listener, a deadline and a timer: direct");
    lp.on_message(&mocap).unwrap();
    assert!(lp.uses_waitset(), "two listeners: the WaitSet");
    drop(lp);

    let mut forced = EventLoop::new(&waitset);
    forced.on_message(&imu).unwrap();
    forced.force_waitset();
    assert!(forced.uses_waitset());
}

#[test]
fn zero_periods_are_refused() {
    let b = bus("zero");
    let imu = b.subscriber::<Imu>().unwrap();
    let waitset = b.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    let e = lp.every(Duration::ZERO).unwrap_err();
    assert!(matches!(e, BusError::Io { .. }), "{e}");
    assert!(e.to_string().contains("timer"), "{e}");
    let e = lp.on_message_with_deadline(&imu, Duration::ZERO).unwrap_err();
    assert!(e.to_string().contains("aerobat/imu"), "names the topic: {e}");
    assert!(lp.set_max_wait(Duration::ZERO).is_err());
    assert!(lp.recheck_every(Duration::ZERO).is_err());
}

#[test]
fn a_long_callback_is_followed_by_one_tick_not_a_burst() {
    let b = bus("burst");
    let imu = b.subscriber::<Imu>().unwrap();
    let waitset = b.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    lp.on_message(&imu).unwrap();
    // the timer's grid starts when it is attached, so after this
    let start = Instant::now();
    let tick = lp.every(Duration::from_millis(10)).unwrap();
    assert!(!lp.uses_waitset());
    let mut at = vec![];
    lp.run(|w| {
        assert_eq!(w, Wake::Tick(tick));
        at.push(start.elapsed());
        if at.len() == 2 {
            // five periods late
            std::thread::sleep(Duration::from_millis(55));
        }
        if at.len() == 5 {
            Control::Stop
        } else {
            Control::Continue
        }
    })
    .unwrap();
    // ticks at ~10, ~20, then one right after the 55 ms callback (~75), then on the
    // original grid (~80, ~90): never early, and no catching up with several ticks at
    // ~75 (a burst would put the fourth there)
    assert!(at[0] >= Duration::from_millis(10), "{at:?}");
    assert!(at[2] >= Duration::from_millis(75), "{at:?}");
    assert!(at[3] >= Duration::from_millis(80), "{at:?}");
    assert!(at[4] >= Duration::from_millis(90), "{at:?}");
}

/// The same scenario through both paths: a topic fed every 10 ms for 100 ms, then
/// silent; the deadline re-arms on every message and repeats while silent.
fn deadline_scenario(force_waitset: bool) -> (u32, u32, u32, u32) {
    let b = bus("deadline");
    let sub = b.subscriber::<AttitudeCommand>().unwrap();
    let p = b.publisher::<AttitudeCommand>().unwrap();
    let waitset = b.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    if force_waitset {
        lp.force_waitset();
    }
    let tick = lp.every(Duration::from_millis(10)).unwrap();
    let watchdog = lp
        .on_message_with_deadline(&sub, Duration::from_millis(40))
        .unwrap();
    assert_eq!(lp.uses_waitset(), force_waitset);
    let start = Instant::now();
    let (mut ticks, mut msgs, mut missed_fed, mut missed_silent) = (0, 0, 0, 0);
    let exit = lp
        .run(|w| {
            let fed = start.elapsed() < Duration::from_millis(100);
            match w {
                Wake::Tick(t) if t == tick => {
                    ticks += 1;
                    if fed {
                        p.publish(&AttitudeCommand::default()).unwrap();
                    }
                }
                Wake::Message(t) if t == watchdog => msgs += sub.drain(|_| {}).unwrap() as u32,
                Wake::DeadlineMissed(t) if t == watchdog => {
                    if fed {
                        missed_fed += 1
                    } else {
                        missed_silent += 1
                    }
                }
                other => panic!("unexpected {other:?}"),
            }
            if start.elapsed() >= Duration::from_millis(300) {
                Control::Stop
            } else {
                Control::Continue
            }
        })
        .unwrap();
    assert_eq!(exit, Exit::Stopped);
    (ticks, msgs, missed_fed, missed_silent)
}

#[test]
fn deadlines_rearm_on_messages_and_repeat_on_silence_on_both_paths() {
    for force_waitset in [false, true] {
        let (ticks, msgs, missed_fed, missed_silent) = deadline_scenario(force_waitset);
        let path = if force_waitset { "waitset" } else { "direct" };
        println!("{path}: {ticks} ticks, {msgs} messages, {missed_fed} misses fed, {missed_silent} silent");
        // 300 ms at 10 ms (late on a loaded machine, never early, no burst)
        assert!((15..=31).contains(&ticks), "{path}: {ticks} ticks");
        assert!(msgs >= 5, "{path}: {msgs} messages");
        // fed every 10 ms against a 40 ms deadline: no miss
        assert_eq!(missed_fed, 0, "{path}");
        // silent from ~90 ms to 300 ms: misses at +40, +80, ... (about 5)
        assert!((2..=6).contains(&missed_silent), "{path}: {missed_silent} misses");
    }
}

#[test]
fn run_once_returns_after_one_wake_up_or_the_timeout() {
    let b = bus("once");
    let p = b.publisher::<Imu>().unwrap();
    let sub = b.subscriber::<Imu>().unwrap();
    let waitset = b.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    let on_imu = lp.on_message(&sub).unwrap();
    let tick = lp.every(Duration::from_millis(300)).unwrap();
    assert!(!lp.uses_waitset());
    // nothing due: the timeout (several of the loop's 20 ms bounded waits)
    let start = Instant::now();
    let mut wakes = vec![];
    let exit = lp
        .run_once(Duration::from_millis(70), |w| {
            wakes.push(w);
            Control::Continue
        })
        .unwrap();
    let waited = start.elapsed();
    assert_eq!(exit, Exit::Handled);
    assert!(wakes.is_empty(), "{wakes:?}");
    assert!(
        waited >= Duration::from_millis(70) && waited < Duration::from_millis(250),
        "{waited:?}"
    );
    // a queued notification: at once
    p.publish(&Imu::default()).unwrap();
    let start = Instant::now();
    let exit = lp
        .run_once(Duration::from_secs(5), |w| {
            wakes.push(w);
            sub.drain(|_| {}).unwrap();
            Control::Continue
        })
        .unwrap();
    assert_eq!(exit, Exit::Handled);
    assert_eq!(wakes, vec![Wake::Message(on_imu)]);
    assert!(start.elapsed() < Duration::from_millis(100));
    // then the timer
    wakes.clear();
    let exit = lp
        .run_once(Duration::from_secs(5), |w| {
            wakes.push(w);
            Control::Continue
        })
        .unwrap();
    assert_eq!(exit, Exit::Handled);
    assert_eq!(wakes, vec![Wake::Tick(tick)]);
    // Stop from the callback
    p.publish(&Imu::default()).unwrap();
    let exit = lp.run_once(Duration::from_secs(5), |_| Control::Stop).unwrap();
    assert_eq!(exit, Exit::Stopped);
}

#[test]
fn a_recheck_reports_a_silent_topic_as_a_message() {
    for force_waitset in [false, true] {
        let b = bus("recheck");
        let sub = b.subscriber::<Imu>().unwrap();
        let waitset = b.waitset().unwrap();
        let mut lp = EventLoop::new(&waitset);
        if force_waitset {
            lp.force_waitset();
        }
        let on_imu = lp
            .on_message_with_deadline(&sub, Duration::from_millis(500))
            .unwrap();
        lp.recheck_every(Duration::from_millis(20)).unwrap();
        let start = Instant::now();
        let (mut rechecks, mut missed) = (0, 0);
        lp.run(|w| {
            match w {
                Wake::Message(t) if t == on_imu => rechecks += 1,
                Wake::DeadlineMissed(t) if t == on_imu => missed += 1,
                other => panic!("unexpected {other:?}"),
            }
            if start.elapsed() >= Duration::from_millis(600) {
                Control::Stop
            } else {
                Control::Continue
            }
        })
        .unwrap();
        // every 20 ms for 600 ms: about 30 (late, never early)
        assert!(
            (10..=31).contains(&rechecks),
            "{force_waitset}: {rechecks} re-checks"
        );
        // a re-check is no sample: the 500 ms deadline was still missed once
        assert_eq!(missed, 1, "{force_waitset}");
    }
}

#[test]
fn a_message_burst_is_drained_without_loss() {
    // A publisher thread fires 5000 samples in bursts of 100 per millisecond; the loop
    // must see all of them (QoS buffer 2048, drained on every wake-up) and never block
    // while any is queued (a stall would end at the 10 s bound with samples missing).
    let b = bus("flood");
    let prefix = b.prefix().to_string();
    let sub = b.subscriber::<Imu>().unwrap();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let publisher = std::thread::spawn(move || {
        let bus = Bus::new(BusConfig::new("flood_pub").with_prefix(prefix)).unwrap();
        let p = bus.publisher::<Imu>().unwrap();
        ready_rx.recv().unwrap();
        for seq in 0..5000u64 {
            p.publish(&Imu {
                header: Header::new(seq, seq),
                ..Default::default()
            })
            .unwrap();
            if seq % 100 == 99 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        let _ = done_rx.recv_timeout(Duration::from_secs(20));
    });
    let waitset = b.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    let on_imu = lp.on_message(&sub).unwrap();
    let start = Instant::now();
    let mut seqs = Vec::with_capacity(5000);
    ready_tx.send(()).unwrap();
    lp.run(|w| {
        if w == Wake::Message(on_imu) {
            sub.drain(|m| seqs.push(m.header.seq)).unwrap();
        }
        if seqs.len() >= 5000 || start.elapsed() > Duration::from_secs(10) {
            Control::Stop
        } else {
            Control::Continue
        }
    })
    .unwrap();
    done_tx.send(()).unwrap();
    publisher.join().unwrap();
    assert_eq!(seqs.len(), 5000, "after {:?}", start.elapsed());
    assert!(seqs.iter().enumerate().all(|(i, s)| *s == i as u64));
}
