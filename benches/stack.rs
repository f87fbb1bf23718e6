//! Whole-stack benchmarks: every service as its own process over iceoryx2, started by
//! `aerobat fly`.
//!
//! * lock-step speed: simulated time per wall time of the hover mission (14 s of flight
//!   with take-off and landing), recorder and monitor running; target at least 20x;
//! * real-time jitter: the sim service's 1 kHz tick periods during a real-time flight
//!   (its log line `1 kHz tick period: ...`); target p99 within 200 us of 1 ms.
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
    let (s, log) = fly(dir.path(), "realtime", &["--realtime"]);
    let line = log
        .lines()
        .find(|l| l.contains("1 kHz tick period"))
        .unwrap_or("no tick-period line in the sim's log");
    println!(
        "real-time hover: {} (target p99 within 200 us of 1000 us); tracking max {:.3} m",
        line.trim(),
        s["tracking_max_m"].as_f64().unwrap_or(f64::NAN)
    );
}
