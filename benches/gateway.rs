//! The Zenoh gateway's latency and cost (issue 13), in real-time hovers flown by
//! `aerobat fly --realtime`:
//!
//! * bus to remote: the estimate put on Zenoh at 100 Hz (`gateway.publish`), from its
//!   arrival on this bench's own bus subscriber to its arrival at this bench's Zenoh
//!   subscriber, a client over loopback TCP (both instants on this process's monotonic
//!   clock, matched by sequence number): p50, p99, max;
//! * the flight's cost: the sim's 1 kHz tick periods (its log line) in flights with the
//!   gateway and the subscriber attached, alternating with flights of the same config
//!   without the gateway. The subscriber stands for a ground host: it runs under
//!   `SCHED_IDLE` here, as the gateway does (`gateway.idle_priority`), so that what the
//!   ticks show is the gateway's cost, not a ground station's on the same 2 cores.
//!
//! `cargo bench --bench gateway`

mod common;
#[path = "../tests/common/mod.rs"]
mod test_common;
use aerobat_bus::{Bus, BusConfig};
use aerobat_messages::{decode, BusMessage, StateEstimate, CDR_HEADER};
use std::collections::HashMap;
use std::process::{Child, Command};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Flights of each kind.
const PAIRS: usize = 2;

/// `aerobat fly --realtime` of the hover under `prefix`.
fn fly(dir: &std::path::Path, tag: &str, config: &str, prefix: &str) -> (Child, std::path::PathBuf) {
    let out = dir.join(format!("{tag}.mcap"));
    let child = Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "info")
        .args([
            "fly",
            "--realtime",
            "--mission",
            "config/missions/hover.toml",
            "--config",
            config,
        ])
        .args(["--prefix", prefix, "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("aerobat fly runs");
    (child, out)
}

/// The sim's tick-period line of a flight's log.
fn tick_line(out: &std::path::Path) -> String {
    let log = std::fs::read_to_string(format!("{}.log", out.display())).unwrap_or_default();
    log.lines()
        .find(|l| l.contains("1 kHz tick period"))
        .map_or("no tick-period line in the sim's log".into(), |l| {
            l.trim().to_string()
        })
}

/// Arrival instants by sequence number: on the bus, at the Zenoh subscriber.
type Arrivals = (HashMap<u64, Instant>, HashMap<u64, Instant>);

/// Watches a flight with the gateway: the bench's bus subscriber and Zenoh subscriber,
/// until the flight ends.
fn watch(mut child: Child, prefix: &str, endpoint: &str) -> Arrivals {
    let remote = Arc::new(Mutex::new(HashMap::new()));
    let mut on_bus = HashMap::new();
    let t0 = Instant::now();
    let (bus, session) = loop {
        let bus = Bus::new(BusConfig::new("bench").with_prefix(prefix.to_string()));
        let session = aerobat_service_gateway::remote::open(endpoint, None);
        if let (Ok(b), Ok(s)) = (bus, session) {
            break (b, s);
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the gateway did not come up"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let estimates = bus.polled_subscriber::<StateEstimate>().unwrap();
    let key = aerobat_service_gateway::keys::topic_key("bench", StateEstimate::TOPIC.service);
    let sink = remote.clone();
    let _sub = session
        .declare_subscriber(key)
        .callback(move |sample| {
            let at = Instant::now();
            let bytes = sample.payload().to_bytes();
            if let Some(e) = bytes
                .strip_prefix(&CDR_HEADER[..])
                .and_then(decode::<StateEstimate>)
            {
                sink.lock().unwrap().insert(e.header.seq, at);
            }
        })
        .wait()
        .unwrap();
    while matches!(child.try_wait(), Ok(None)) {
        let _ = estimates.drain(|e| {
            on_bus.insert(e.header.seq, Instant::now());
        });
        std::thread::sleep(Duration::from_micros(100));
    }
    drop(_sub);
    let remote = std::mem::take(&mut *remote.lock().unwrap());
    (on_bus, remote)
}

fn percentile(v: &[f64], p: f64) -> f64 {
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// Runs `f` on a thread of its own under `SCHED_IDLE`, as are the threads it starts (the
/// Zenoh subscriber's): the subscriber stands for a ground host, so on these 2 cores it
/// takes only time the flight leaves, and the ticks measure the gateway's cost.
fn as_ground<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    std::thread::scope(|s| {
        s.spawn(|| {
            let param = libc::sched_param { sched_priority: 0 };
            // SAFETY: sched_setscheduler reads the valid sched_param; 0 is this thread.
            let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
            assert_eq!(rc, 0, "SCHED_IDLE: {}", std::io::Error::last_os_error());
            f()
        })
        .join()
        .unwrap()
    })
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", test_common::free_port());
    let with = common::shipped_config_with(dir.path(), "with-gateway", |c| {
        c.supervisor.services.insert(1, "gateway".into());
        c.gateway.vehicle = "bench".into();
        c.gateway.listen = vec![endpoint.clone()];
        c.gateway.publish.insert("aerobat/estimate".into(), 100.0);
        c.gateway.publish.insert("aerobat/health".into(), 2.0);
    });
    let without = common::shipped_config_with(dir.path(), "without-gateway", |_| {});
    let mut latencies_ms = Vec::new();
    let mut remote_total = 0;
    for i in 0..PAIRS {
        let prefix = aerobat_bus::unique_prefix("gwbench");
        let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
        let (child, out) = fly(dir.path(), &format!("with{i}"), &with, &prefix);
        let (on_bus, remote) = as_ground(|| watch(child, &prefix, &endpoint));
        for (seq, at) in &remote {
            if let Some(b) = on_bus.get(seq) {
                latencies_ms.push(at.saturating_duration_since(*b).as_secs_f64() * 1e3);
            }
        }
        remote_total += remote.len();
        println!(
            "with the gateway and a subscriber: {} ({} estimates remote)",
            tick_line(&out),
            remote.len()
        );
        let prefix = aerobat_bus::unique_prefix("gwbench");
        let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
        let (mut child, out) = fly(dir.path(), &format!("without{i}"), &without, &prefix);
        let _ = child.wait();
        println!("without the gateway:               {}", tick_line(&out));
    }
    latencies_ms.sort_by(|a, b| a.partial_cmp(b).unwrap());
    if latencies_ms.is_empty() {
        println!("bus to remote: no estimate arrived");
        return;
    }
    println!(
        "bus to remote (estimate at 100 Hz, loopback TCP): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} messages ({} arrived remote)",
        percentile(&latencies_ms, 0.5),
        percentile(&latencies_ms, 0.99),
        latencies_ms[latencies_ms.len() - 1],
        latencies_ms.len(),
        remote_total
    );
}
