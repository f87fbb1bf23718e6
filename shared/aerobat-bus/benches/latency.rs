//! One hop publish -> subscriber wake-up latency through `aerobat-bus`, with event
//! wake-ups (the subscriber blocks in an `EventLoop`; nothing busy-polls).
//!
//! Two threads of one process, each with its own `Bus` (node) on a fresh prefix, talk
//! through iceoryx2 shared memory exactly as two processes do. The publisher sends an
//! `Imu` sample stamped with a shared monotonic clock, then sleeps `PERIOD` (a 1 kHz
//! loop); the subscriber wakes on the notification, drains the sample and records
//! `now - stamp`. The first `WARMUP` samples are dropped.
//!
//! Three ways for the subscriber's loop to wait are measured, one after the other:
//! `EventLoop`'s single-listener path (the loop blocks in `select(2)` on the one
//! listener, no allocation per wake-up), the same with a deadline and a timer attached
//! (as the bridge runs it), and the same single listener forced through iceoryx2's
//! `WaitSet` (`EventLoop::force_waitset`: the loop as it was before the single-listener
//! path). Also printed: the publisher's cost of one `publish` call; a ping-pong between
//! two event loops with no pause (half the round trip); and the floor of this machine,
//! the same paced pattern over a bare Unix datagram socket pair without iceoryx2.
//!
//! `cargo bench -p aerobat-bus --bench latency` (samples: `AEROBAT_BENCH_SAMPLES`,
//! default 10000; `AEROBAT_BENCH_VARIANTS=waitset,direct,...` runs only those one-hop
//! variants, in that order: `direct`, `direct-timers`, `waitset`, `direct-pmqos`: the
//! first while holding a 0 us CPU wake-up latency, which needs root). Measured on the
//! project's 2-core machine (a VM; other sessions' builds sharing it, load average
//! 0.3-1.9), runs of 10000 samples:
//!
//! | what | p50 | p90 | p99 |
//! | --- | --- | --- | --- |
//! | one hop, 1 kHz paced, single-listener loop (6 runs) | 20-31 us | 38-46 us | 68-106 us |
//! | the same with a 50 ms deadline and a 20 ms timer (3 runs) | 26-30 us | 43-47 us | 83-125 us |
//! | the same listener through the `WaitSet` (6 runs) | 21-29 us | 41-47 us | 78-118 us |
//! | before the single-listener path: one hop, `WaitSet` (2 runs) | 24-27 us | 43-47 us | 93-113 us |
//! | `publish` call (loan, write, send, notify) | 9-12 us | | 42-53 us |
//! | ping-pong, half round trip, threads free to use both CPUs | 42-47 us | 48-55 us | 103-119 us |
//! | ping-pong, both threads on one CPU (`taskset -c 0`, earlier) | 8.7 us | 9.7 us | 34 us |
//! | raw iceoryx2 without this crate, paced (throwaway program, earlier) | 21-25 us | 40-45 us | 95-114 us |
//! | floor: bare Unix datagram, paced | 6-12 us | 19-25 us | 40-72 us |
//! | one hop, single-listener loop, CPU wake-up latency 0 us (PM QoS; 5 runs) | 15-22 us | 22-39 us | 43-66 us |
//! | the same, whole bench under `chrt -f 50` (3 runs) | 16 us | 20-23 us | 45-80 us |
//! | floor with PM QoS (1 run) | 4.8 us | 17 us | 65 us |
//!
//! Alternating the variants in one run (`waitset,direct` three times) gave p99 99, 85,
//! 84 us for the `WaitSet` and 68, 81, 81 us for the single-listener loop: the
//! single-listener path removes the per-wake-up allocation without costing latency, but
//! it does not change where a hop's time goes. About half of it is iceoryx2's
//! notification (`notify` alone costs ~9 us when the listener's thread sleeps), the rest
//! is this VM waking an idle vCPU: a bare socket wake-up already has a p99 of 40-70 us.
//! The 50 us p99 target is met by a hot hop on one CPU, not by a hop that wakes an idle
//! CPU here. (Under a load average of 4, p99 was 157-932 us for all three variants.)

use aerobat_bus::{unique_prefix, Bus, BusConfig, Control, EventLoop, Wake};
use aerobat_messages::{Header, Imu, MotorCommand};
use std::sync::mpsc;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const PERIOD: Duration = Duration::from_millis(1);
const WARMUP: usize = 500;

static EPOCH: OnceLock<Instant> = OnceLock::new();

fn now_ns() -> u64 {
    EPOCH.get_or_init(Instant::now).elapsed().as_nanos() as u64
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i] as f64 / 1000.0
}

/// How the subscriber's loop waits.
#[derive(Clone, Copy, Debug)]
enum Variant {
    /// One listener: the loop blocks on it directly (no allocation per wake-up).
    Direct,
    /// One listener with a deadline plus a timer, as the bridge runs it: still direct.
    DirectDeadlineTimer,
    /// The same single listener through iceoryx2's `WaitSet` (`force_waitset`), the
    /// loop before the single-listener path.
    WaitSet,
    /// `Direct` while the process holds a CPU wake-up latency of 0 us (PM QoS, as
    /// `stack.cpu_wakeup_latency_us = 0` does): idle CPUs poll instead of halting.
    DirectPmQos,
}

impl Variant {
    fn label(self) -> &'static str {
        match self {
            Variant::Direct => "one_hop_wakeup/imu single-listener loop",
            Variant::DirectDeadlineTimer => {
                "one_hop_wakeup/imu single-listener loop + deadline 50 ms + timer 20 ms"
            }
            Variant::WaitSet => "one_hop_wakeup/imu WaitSet loop",
            Variant::DirectPmQos => {
                "one_hop_wakeup/imu single-listener loop, CPU wake-up latency 0 us (PM QoS)"
            }
        }
    }
}

fn main() {
    let n: usize = std::env::var("AEROBAT_BENCH_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000);
    now_ns();
    // AEROBAT_BENCH_VARIANTS: which one-hop variants, in which order (a comma list of
    // direct, direct-timers, waitset); default all three.
    let variants: Vec<Variant> = match std::env::var("AEROBAT_BENCH_VARIANTS") {
        Ok(list) => list
            .split(',')
            .filter_map(|v| match v.trim() {
                "direct" => Some(Variant::Direct),
                "direct-timers" => Some(Variant::DirectDeadlineTimer),
                "waitset" => Some(Variant::WaitSet),
                "direct-pmqos" => Some(Variant::DirectPmQos),
                _ => None,
            })
            .collect(),
        Err(_) => vec![
            Variant::Direct,
            Variant::DirectDeadlineTimer,
            Variant::WaitSet,
            Variant::DirectPmQos,
        ],
    };
    for v in variants {
        one_hop(n, v);
    }
    if std::env::var_os("AEROBAT_BENCH_VARIANTS").is_none() {
        ping_pong(n);
        unix_datagram_floor(n, "");
        match aerobat_bus::hold_cpu_wakeup_latency(0) {
            Ok(_held) => unix_datagram_floor(n, ", CPU wake-up latency 0 us (PM QoS)"),
            Err(e) => println!("floor with PM QoS: not measured ({e})"),
        }
    }
}

/// The paced one-hop measurement with the subscriber's loop waiting as `variant` says.
fn one_hop(n: usize, variant: Variant) {
    let _held = match variant {
        Variant::DirectPmQos => match aerobat_bus::hold_cpu_wakeup_latency(0) {
            Ok(f) => Some(f),
            Err(e) => {
                println!("{}: not measured ({e})", variant.label());
                return;
            }
        },
        _ => None,
    };
    let total = n + WARMUP;
    let prefix = unique_prefix("bench");
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let (ready_tx, ready_rx) = mpsc::channel();
    let sub_prefix = prefix.clone();
    let subscriber = std::thread::spawn(move || {
        let bus = Bus::new(BusConfig::new("bench_sub").with_prefix(sub_prefix)).unwrap();
        let sub = bus.subscriber::<Imu>().unwrap();
        let waitset = bus.waitset().unwrap();
        let mut lp = EventLoop::new(&waitset);
        let token = match variant {
            Variant::Direct => lp.on_message(&sub).unwrap(),
            Variant::DirectDeadlineTimer => {
                let t = lp
                    .on_message_with_deadline(&sub, Duration::from_millis(50))
                    .unwrap();
                lp.every(Duration::from_millis(20)).unwrap();
                t
            }
            Variant::WaitSet => {
                lp.force_waitset();
                lp.on_message(&sub).unwrap()
            }
            Variant::DirectPmQos => lp.on_message(&sub).unwrap(),
        };
        assert_eq!(lp.uses_waitset(), matches!(variant, Variant::WaitSet));
        let mut lat = Vec::with_capacity(total);
        let mut wakes = 0u64;
        ready_tx.send(()).unwrap();
        lp.run(|w| {
            if w == Wake::Message(token) {
                wakes += 1;
                sub.drain(|m| lat.push(now_ns().saturating_sub(m.header.stamp_ns)))
                    .unwrap();
            }
            if lat.len() >= total {
                Control::Stop
            } else {
                Control::Continue
            }
        })
        .unwrap();
        (lat, wakes)
    });
    let bus = Bus::new(BusConfig::new("bench_pub").with_prefix(prefix)).unwrap();
    let publisher = bus.publisher::<Imu>().unwrap();
    ready_rx.recv().unwrap();
    // Let the subscriber block in its loop first.
    std::thread::sleep(Duration::from_millis(50));
    let start = Instant::now();
    let mut cost = Vec::with_capacity(total);
    for seq in 0..total as u64 {
        let mut m = Imu {
            header: Header::new(0, seq),
            gyro: [0.01, 0.02, 0.03],
            accel: [0.0, 0.0, 9.81],
        };
        m.header.stamp_ns = now_ns();
        publisher.publish(&m).unwrap();
        cost.push(now_ns() - m.header.stamp_ns);
        std::thread::sleep(PERIOD);
    }
    cost.sort_unstable();
    let (lat, wakes) = subscriber.join().unwrap();
    let elapsed = start.elapsed();
    let mut l: Vec<u64> = lat[WARMUP..].to_vec();
    l.sort_unstable();
    let mean = l.iter().sum::<u64>() as f64 / l.len() as f64 / 1000.0;
    println!(
        "{} ({} samples at ~{:.0} Hz, {} wake-ups): p50 {:.1} us, p90 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us, mean {:.1} us",
        variant.label(),
        l.len(),
        total as f64 / elapsed.as_secs_f64(),
        wakes,
        percentile(&l, 0.50),
        percentile(&l, 0.90),
        percentile(&l, 0.99),
        percentile(&l, 0.999),
        *l.last().unwrap() as f64 / 1000.0,
        mean,
    );
    println!(
        "  publish_call/imu (loan, write, send, notify; publisher side): p50 {:.1} us, p99 {:.1} us",
        percentile(&cost, 0.50),
        percentile(&cost, 0.99),
    );
}

/// The floor of this machine: the same paced pattern over a bare Unix datagram socket
/// pair (the kind of file descriptor iceoryx2's events wake a `WaitSet` through), no
/// iceoryx2 at all.
fn unix_datagram_floor(n: usize, condition: &str) {
    use std::os::unix::net::UnixDatagram;
    let total = n + WARMUP;
    let (a, b) = UnixDatagram::pair().unwrap();
    let rx = std::thread::spawn(move || {
        let mut lat = Vec::with_capacity(total);
        let mut buf = [0u8; 8];
        for _ in 0..total {
            b.recv(&mut buf).unwrap();
            lat.push(now_ns().saturating_sub(u64::from_le_bytes(buf)));
        }
        lat
    });
    std::thread::sleep(Duration::from_millis(50));
    for _ in 0..total {
        a.send(&now_ns().to_le_bytes()).unwrap();
        std::thread::sleep(PERIOD);
    }
    let mut l = rx.join().unwrap()[WARMUP..].to_vec();
    l.sort_unstable();
    println!(
        "floor/unix_datagram_wakeup (same pacing, no iceoryx2{condition}): p50 {:.1} us, p90 {:.1} us, p99 {:.1} us",
        percentile(&l, 0.50),
        percentile(&l, 0.90),
        percentile(&l, 0.99),
    );
}

/// Round trip through two topics with both sides blocked in event loops and no pause
/// between messages (the threads stay awake): half the round trip is the hot one-hop
/// latency without the cost of waking an idle CPU.
fn ping_pong(n: usize) {
    let total = n + WARMUP;
    let prefix = unique_prefix("pingpong");
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let (ready_tx, ready_rx) = mpsc::channel();
    let echo_prefix = prefix.clone();
    let echo = std::thread::spawn(move || {
        let bus = Bus::new(BusConfig::new("echo").with_prefix(echo_prefix)).unwrap();
        let sub = bus.subscriber::<Imu>().unwrap();
        let back = bus.publisher::<MotorCommand>().unwrap();
        let waitset = bus.waitset().unwrap();
        let mut lp = EventLoop::new(&waitset);
        lp.on_message(&sub).unwrap();
        let mut n = 0;
        ready_tx.send(()).unwrap();
        lp.run(|_| {
            sub.drain(|m| {
                back.publish(&MotorCommand {
                    header: m.header,
                    ..Default::default()
                })
                .unwrap();
                n += 1;
            })
            .unwrap();
            if n >= total {
                Control::Stop
            } else {
                Control::Continue
            }
        })
        .unwrap();
    });
    let bus = Bus::new(BusConfig::new("ping").with_prefix(prefix)).unwrap();
    let ping = bus.publisher::<Imu>().unwrap();
    let pong = bus.subscriber::<MotorCommand>().unwrap();
    let waitset = bus.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    lp.on_message(&pong).unwrap();
    ready_rx.recv().unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let mut rtt = Vec::with_capacity(total);
    for seq in 0..total as u64 {
        let t0 = now_ns();
        ping.publish(&Imu {
            header: Header::new(t0, seq),
            ..Default::default()
        })
        .unwrap();
        let mut got = false;
        while !got {
            lp.run_once(Duration::from_secs(1), |_| {
                pong.drain(|m| {
                    if m.header.seq == seq {
                        got = true;
                    }
                })
                .unwrap();
                Control::Continue
            })
            .unwrap();
        }
        rtt.push(now_ns() - t0);
    }
    echo.join().unwrap();
    let mut half: Vec<u64> = rtt[WARMUP..].iter().map(|r| r / 2).collect();
    half.sort_unstable();
    println!(
        "ping_pong/half_round_trip ({} round trips): p50 {:.1} us, p90 {:.1} us, p99 {:.1} us, max {:.1} us",
        half.len(),
        percentile(&half, 0.50),
        percentile(&half, 0.90),
        percentile(&half, 0.99),
        *half.last().unwrap() as f64 / 1000.0,
    );
}
