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
//!
//! `cargo bench --bench stack`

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
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("config/stack.toml")).unwrap();
    let mut cfg = aerobat_nodes::StackConfig::parse(&text, "config/stack.toml").unwrap();
    cfg.resolve_paths(&root.join("config"));
    cfg.stack.realtime_priority = 50;
    let rt_config = dir.path().join("realtime-priority.toml");
    std::fs::write(&rt_config, cfg.to_toml()).unwrap();
    let rt_config = rt_config.display().to_string();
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
