//! One hop publish -> subscriber wake-up latency through `aerobat-bus`, with event
//! wake-ups (the subscriber blocks in an `EventLoop`; nothing busy-polls).
//!
//! Two threads of one process, each with its own `Bus` (node) on a fresh prefix, talk
//! through iceoryx2 shared memory exactly as two processes do. The publisher sends an
//! `Imu` sample stamped with a shared monotonic clock, then sleeps `PERIOD` (a 1 kHz
//! loop); the subscriber wakes on the notification, drains the sample and records
//! `now - stamp`. The first `WARMUP` samples are dropped.
//!
//! Also printed: the publisher's cost of one `publish` call; a ping-pong between two
//! event loops with no pause (half the round trip); and the floor of this machine, the
//! same paced pattern over a bare Unix datagram socket pair without iceoryx2.
//!
//! `cargo bench -p aerobat-bus --bench latency` (samples: `AEROBAT_BENCH_SAMPLES`,
//! default 10000). Measured on the project's 2-core machine (a VM; other sessions' builds
//! sharing it, load average about 1.3), five runs:
//!
//! | what | p50 | p90 | p99 |
//! | --- | --- | --- | --- |
//! | one hop, 1 kHz paced, subscriber asleep in its `WaitSet` | 22-29 us | 41-50 us | 87-133 us |
//! | `publish` call (loan, write, send, notify) | 10-13 us | | 51-68 us |
//! | ping-pong, half round trip, threads free to use both CPUs | 40-50 us | 52-63 us | 102-120 us |
//! | ping-pong, both threads on one CPU (`taskset -c 0`) | 8.7 us | 9.7 us | 34 us |
//! | raw iceoryx2 without this crate, paced (throwaway program) | 21-25 us | 40-45 us | 95-114 us |
//! | floor: bare Unix datagram, paced | 10-12 us | 23-26 us | 44-59 us |
//!
//! The crate adds nothing measurable over raw iceoryx2 (the same pattern with iceoryx2's
//! own `WaitSet`, listener and notifier gives the same numbers). About half of a hop is
//! iceoryx2's notification (`notify` alone costs ~9 us when the listener's thread
//! sleeps), the rest is this VM waking an idle vCPU: a bare socket wake-up already has a
//! p99 near 50 us. The 50 us p99 target is met by a hot hop on one CPU, not by a hop
//! that wakes an idle CPU here.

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

fn main() {
    let n: usize = std::env::var("AEROBAT_BENCH_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000);
    let total = n + WARMUP;
    now_ns();
    let prefix = unique_prefix("bench");
    let (ready_tx, ready_rx) = mpsc::channel();
    let sub_prefix = prefix.clone();
    let subscriber = std::thread::spawn(move || {
        let bus = Bus::new(BusConfig::new("bench_sub").with_prefix(sub_prefix)).unwrap();
        let sub = bus.subscriber::<Imu>().unwrap();
        let waitset = bus.waitset().unwrap();
        let mut lp = EventLoop::new(&waitset);
        let token = lp.on_message(&sub).unwrap();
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
    // Let the subscriber block in its WaitSet first.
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
        "one_hop_wakeup/imu ({} samples at ~{:.0} Hz, {} wake-ups): p50 {:.1} us, p90 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us, mean {:.1} us",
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
        "publish_call/imu (loan, write, send, notify; publisher side): p50 {:.1} us, p99 {:.1} us",
        percentile(&cost, 0.50),
        percentile(&cost, 0.99),
    );
    ping_pong(n);
    unix_datagram_floor(n);
}

/// The floor of this machine: the same paced pattern over a bare Unix datagram socket
/// pair (the kind of file descriptor iceoryx2's events wake a `WaitSet` through), no
/// iceoryx2 at all.
fn unix_datagram_floor(n: usize) {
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
        "floor/unix_datagram_wakeup (same pacing, no iceoryx2): p50 {:.1} us, p90 {:.1} us, p99 {:.1} us",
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
