//! Whole-stack benchmarks: every service as its own process over iceoryx2, started by
//! `aerobat fly`.
//!
//! * lock-step speed: simulated time per wall time of the hover mission (14 s of flight
//!   with take-off and landing), recorder and monitor running; target at least 20x;
//! * real-time jitter: the sim service's 1 kHz tick periods during a real-time flight
//!   (its log line `1 kHz tick period: ...`); target p99 within 200 us of 1 ms. Flown
//!   twice: with normal scheduling, and with `stack.realtime_priority = 50` (SCHED_FIFO
//!   for the 1 kHz services, as on a flight computer; it says so if it may not). Also
//!   printed: the heap allocations each 1 kHz service counted in its loop (target 0).
//! * the Foxglove view (README "Foxglove"): lock-step flights alternating with and
//!   without its topics in the file (`recorder.foxglove`), the real-time factor and the
//!   bytes per flight second of each (target: at most 10 % more bytes, the real-time
//!   factor unchanged within noise); and a real-time hover serving the live view with a
//!   Foxglove WebSocket client connected (tests/python/live_view.py): the sim's tick
//!   periods as above and the client's pose frame rate (target >= 30 Hz). Needs python3
//!   with websockets, mcap, mcap-ros2-support, foxglove-sdk (.ci/run installs them).
//!
//! `cargo bench --bench stack`

mod common;
use common::shipped_config_with;

use std::process::Command;

fn fly(dir: &std::path::Path, tag: &str, extra: &[&str]) -> (serde_json::Value, String) {
    let out = dir.join(format!("{tag}.mcap"));
    let summary = dir.join(format!("{tag}.json"));
    let st = Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "info")
        .args(["fly", "--mission", "config/missions/hover.toml", "--out"])
        .arg(&out)
        .arg("--summary")
        .arg(&summary)
        .args(extra)
        .output()
        .expect("aerobat fly runs");
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let s = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let log = std::fs::read_to_string(format!("{}.log", out.display())).unwrap_or_default();
    (s, log)
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let mut rtf = Vec::new();
    for i in 0..5 {
        let (s, _) = fly(dir.path(), &format!("lockstep{i}"), &[]);
        rtf.push(s["real_time_factor"].as_f64().unwrap());
    }
    rtf.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!(
        "lock-step hover (14 s): real-time factor min {:.1}x, median {:.1}x, max {:.1}x over {} flights (target >= 20x)",
        rtf[0],
        rtf[rtf.len() / 2],
        rtf[rtf.len() - 1],
        rtf.len()
    );
    // the shipped config with real-time priority, its paths made absolute
    let rt_config = shipped_config_with(dir.path(), "realtime-priority", |c| {
        c.stack.realtime_priority = 50
    });
    foxglove_view(dir.path());
    for (tag, extra) in [
        ("normal scheduling", vec!["--realtime"]),
        (
            "SCHED_FIFO 50",
            vec!["--realtime", "--config", rt_config.as_str()],
        ),
    ] {
        let (s, log) = fly(dir.path(), &format!("realtime-{}", tag.len()), &extra);
        let line = log
            .lines()
            .find(|l| l.contains("1 kHz tick period"))
            .unwrap_or("no tick-period line in the sim's log");
        let fifo = if log.contains("no real-time scheduling") {
            " (priority refused)"
        } else {
            ""
        };
        println!(
            "real-time hover, {tag}{fifo}: {} (target p99 within 200 us of 1000 us); tracking max {:.3} m",
            line.trim(),
            s["tracking_max_m"].as_f64().unwrap_or(f64::NAN)
        );
        // each 1 kHz service's heap-allocation count of the flight (`HotPath::report`)
        for l in log.lines().filter(|l| l.contains(" 1 kHz path: ")) {
            println!("  {}", l.trim());
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// The Foxglove view's cost: file bytes and lock-step speed with and without its topics,
/// and the live view with a client connected.
fn foxglove_view(dir: &std::path::Path) {
    let off = shipped_config_with(dir, "no-foxglove", |c| c.recorder.foxglove = false);
    let (mut rtf, mut bps) = ([Vec::new(), Vec::new()], [Vec::new(), Vec::new()]);
    for i in 0..5 {
        // alternate, so that a drift of the machine's speed hits both alike
        for (k, extra) in [vec![], vec!["--config", off.as_str()]].iter().enumerate() {
            let tag = format!("fox{k}-{i}");
            let (s, _) = fly(dir, &tag, extra);
            rtf[k].push(s["real_time_factor"].as_f64().unwrap());
            let side: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{tag}.mcap.json"))).unwrap())
                    .unwrap();
            bps[k].push(side["bytes"].as_f64().unwrap() / s["duration_s"].as_f64().unwrap());
        }
    }
    let (b_on, b_off) = (median(bps[0].clone()), median(bps[1].clone()));
    println!(
        "Foxglove view, lock-step hover, median of 5 each: {:.0} bytes per flight second with it, {:.0} without ({:+.1} %, target <= +10 %); real-time factor {:.1}x with, {:.1}x without",
        b_on,
        b_off,
        100.0 * (b_on / b_off - 1.0),
        median(rtf[0].clone()),
        median(rtf[1].clone())
    );
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = format!("127.0.0.1:{port}");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/live_view.py");
    let live = dir.join("live-client.json"); // (live.json is the flight summary)
    let client = Command::new("python3")
        .arg(&script)
        .arg("collect")
        .arg(format!("ws://{addr}"))
        .arg(&live)
        .spawn()
        .expect("python3 runs");
    let (_, log) = fly(dir, "live", &["--realtime", "--viewer", &addr]);
    let collected = client.wait_with_output().expect("the client ran");
    let line = log
        .lines()
        .find(|l| l.contains("1 kHz tick period"))
        .unwrap_or("no tick-period line in the sim's log");
    let out = Command::new("python3")
        .arg(&script)
        .arg("compare")
        .arg(&live)
        .arg(dir.join("live.mcap"))
        .output()
        .expect("python3 runs");
    let rate = serde_json::from_slice::<serde_json::Value>(&out.stdout)
        .ok()
        .and_then(|d| d["pose_rate_hz"].as_f64());
    let Some(rate) = rate.filter(|_| collected.status.success()) else {
        println!(
            "live Foxglove client failed ({}): {}",
            collected.status,
            String::from_utf8_lossy(&out.stderr)
        );
        return;
    };
    println!(
        "real-time hover with a live Foxglove client: {} ; pose frames at the client {rate:.1} Hz (target >= 30 Hz)",
        line.trim()
    );
    for l in log.lines().filter(|l| l.contains(" 1 kHz path: ")) {
        println!("  {}", l.trim());
    }
}
