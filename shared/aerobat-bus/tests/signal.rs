//! SIGTERM and SIGINT end a single-listener `EventLoop` promptly, with `Exit::Terminated`
//! (iceoryx2's signal handling, as the services run it). The loop runs in a child process
//! (this test binary re-run as `child_loop`, so that the signal reaches nothing else);
//! the parent sends the signal once the loop runs and measures until the child reports
//! that `run` returned.
//!
//! * idle: no traffic and a 60 s timer, the loop in a thread of its own. The kernel hands
//!   a process-directed signal to the main thread, so the loop's `select` is not
//!   interrupted: only the loop's bounded wait (20 ms) lets it see the request. Measured
//!   here: 10-13 ms (the signal lands mid-wait); with the bound raised to 3 s it took 2.9 s;
//! * busy: a 1 kHz publisher in the child, the loop in the test's thread: the request is
//!   seen after the next wake-up (0.1-2.5 ms measured).

use aerobat_bus::{Bus, BusConfig, Control, EventLoop, Exit, Wake};
use aerobat_messages::{Header, Imu};
use iceoryx2_bb_posix::process::{Process, ProcessId};
use iceoryx2_bb_posix::signal::Signal;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const CHILD_ENV: &str = "AEROBAT_BUS_SIGNAL_CHILD";

/// The loop of the child; prints `READY <prefix>` from its first wake-up and `EXIT
/// <result>` as soon as `run` returns.
fn child_run(busy: bool) -> Exit {
    let bus = Bus::new(BusConfig::isolated("sigchild")).unwrap();
    let prefix = bus.prefix().to_string();
    let sub = bus.subscriber::<Imu>().unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stopped = stop.clone();
    let publisher = std::thread::spawn(move || {
        let mut cfg = BusConfig::new("sigpub").with_prefix(prefix);
        cfg.handle_signals = false;
        let bus = Bus::new(cfg).unwrap();
        let p = bus.publisher::<Imu>().unwrap();
        let mut last = None;
        for seq in 0.. {
            if stopped.load(std::sync::atomic::Ordering::Relaxed) {
                break;
            }
            // busy: 1 kHz; idle: one message, then silence until told to stop
            if busy || last.is_none() {
                let _ = p.publish(&Imu {
                    header: Header::new(seq, seq),
                    ..Default::default()
                });
                last = Some(seq);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let waitset = bus.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    let on_imu = lp.on_message(&sub).unwrap();
    // nothing but the bounded wait wakes an idle loop
    let _slow = lp.every(Duration::from_secs(60)).unwrap();
    assert!(!lp.uses_waitset());
    let mut ready = false;
    let exit = lp.run(|w| {
        if w == Wake::Message(on_imu) {
            sub.drain(|_| {}).unwrap();
            if !ready {
                ready = true;
                println!("READY {}", bus.prefix());
                std::io::stdout().flush().unwrap();
            }
        }
        Control::Continue
    });
    // at once, before the loop, the ports and the node are dropped
    println!("EXIT {:?}", exit.as_ref().map_err(|e| e.to_string()));
    std::io::stdout().flush().unwrap();
    // the publisher's node goes first, so that this bus, last on its prefix, removes it
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    publisher.join().unwrap();
    exit.unwrap()
}

/// Not a test of its own: the body of the child process (returns at once otherwise).
#[test]
fn child_loop() {
    let Ok(mode) = std::env::var(CHILD_ENV) else {
        return;
    };
    if mode == "idle" {
        std::thread::spawn(|| child_run(false)).join().unwrap();
    } else {
        child_run(true);
    }
}

struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs the child in `mode`, sends `signal` once its loop runs; returns how long until
/// the child reported the end of `run`.
fn time_to_exit(mode: &str, signal: Signal) -> Duration {
    let mut child = KillOnDrop(
        Command::new(std::env::current_exe().unwrap())
            .args(["child_loop", "--exact", "--nocapture", "--test-threads=1"])
            .env(CHILD_ENV, mode)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let stdout = child.0.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx.send((line, Instant::now())).is_err() {
                break;
            }
        }
    });
    let next = |what: &str| loop {
        let (line, at) = rx
            .recv_timeout(Duration::from_secs(20))
            .unwrap_or_else(|e| panic!("{mode}: no {what} line from the child ({e})"));
        // libtest prints "test child_loop ... " without a newline before the test runs
        if let Some(i) = line.find(what) {
            return (line[i..].to_string(), at);
        }
    };
    let (ready, _) = next("READY");
    let prefix = ready.trim_start_matches("READY").trim().to_string();
    // let the loop settle into its waits (not a multiple of its 20 ms bound, so that an
    // idle loop is caught mid-wait)
    std::thread::sleep(Duration::from_millis(110));
    let pid = ProcessId::new(child.0.id() as _);
    let sent = Instant::now();
    Process::from_pid(pid).send_signal(signal).unwrap();
    let (line, at) = next("EXIT");
    assert_eq!(line, "EXIT Ok(Terminated)", "{mode}");
    let status = child.0.wait().unwrap();
    assert!(status.success(), "{mode}: child {status}");
    // the child removed its prefix's files; a dead node's are swept here
    drop(aerobat_bus::PrivatePrefix::named(&prefix));
    at.duration_since(sent)
}

#[test]
fn sigterm_ends_an_idle_single_listener_loop_promptly() {
    let d = time_to_exit("idle", Signal::Terminate);
    println!("idle loop: SIGTERM to Exit::Terminated in {d:?}");
    // the loop's waits are bounded to 20 ms; the rest is slack for a loaded machine
    assert!(d < Duration::from_millis(150), "{d:?}");
}

#[test]
fn sigint_ends_a_busy_single_listener_loop_promptly() {
    let d = time_to_exit("busy", Signal::Interrupt);
    println!("busy loop: SIGINT to Exit::Terminated in {d:?}");
    assert!(d < Duration::from_millis(150), "{d:?}");
}
