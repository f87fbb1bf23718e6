//! The MAVLink backend's numbers (issue 10, section 5), with the whole stack and the
//! recorder running in real time: `aerobat fly --realtime` of the hover mission with
//! `bridge.backend = "mavlink"` (PX4 rules) talking over loopback UDP to the pymavlink
//! autopilot double (`services/bridge/tests/autopilot_double.py`, an independent MAVLink
//! implementation). The double is not a physics: the simulated vehicle stays on the
//! ground while the bridge connects, audits, streams, switches to OFFBOARD and arms as
//! it would on PX4; every service, the recorder included, runs on the wall clock.
//!
//! * (a) setpoint stream: the inter-arrival times of SET_ATTITUDE_TARGET at the double,
//!   stamped by the kernel as each datagram reaches its socket (SO_TIMESTAMPNS), over the
//!   whole flight (faults included); p50 / p99 / max. Targets: p99 < 15 ms, max < 50 ms
//!   at >= 100 Hz.
//! * (b) link-loss detection: the double drops every packet both ways for 0.2 s (stdin
//!   `blackout 0.2`); from the last packet it sent before that (its CLOCK_MONOTONIC) to
//!   this bench receiving the first `aerobat/autopilot/status` with `link_alarm = 1`
//!   (CLOCK_MONOTONIC, woken by the sample's event). Target <= 100 ms. Also printed:
//!   the status's own `link_age_s` at the alarm (the bridge's measure).
//! * (c) command-timeout failsafe: `kill -9` of the controller service mid-flight; from
//!   this bench receiving the controller's last attitude command (woken by its event,
//!   like the bridge) to the kernel arrival stamp at the double of the first level
//!   setpoint (roll and pitch zero, body rates zero: the bridge's level descent).
//!   Target <= `bridge.command_timeout_s` (50 ms) + one stream period (10 ms).
//!   The supervisor's restart back-off is raised to 1 s for this flight so that the
//!   restarted controller does not come back before the failsafe shows.
//!
//! Each is flown with the shipped config and with `stack.realtime_priority = 50`.
//!
//! `cargo bench --bench mavlink` (needs python3 with pymavlink; `AEROBAT_BENCH_FLIGHTS`
//! flights per config, default 3; `AEROBAT_BENCH_DIR` keeps their files). Loopback only;
//! one flight at a time.

mod common;
use common::shipped_config_with;
#[path = "../tests/common/mod.rs"]
mod test_common;
use test_common::pid_of;

use aerobat_bus::{Bus, BusConfig, Subscriber};
use aerobat_messages::{AttitudeCommand, AutopilotStatus, BusMessage, ATTITUDE_MODE_FLY};
use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const DOUBLE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/services/bridge/tests/autopilot_double.py"
);

/// Link blackout injected by the double, s.
const BLACKOUT_S: f64 = 0.2;

/// One SET_ATTITUDE_TARGET at the double: kernel arrival stamp (CLOCK_MONOTONIC, s),
/// attitude (NED/FRD, w x y z), body rates (rad/s), normalised thrust.
struct Arrival {
    t: f64,
    q: [f64; 4],
    rates: [f64; 3],
}

/// Samples of one topic with their CLOCK_MONOTONIC receive times (s), as a watcher
/// thread collects them.
type Watched<T> = Arc<Mutex<Vec<(f64, T)>>>;

/// A change to the shipped config for one set of flights.
type Variant<'a> = &'a dyn Fn(&mut aerobat_nodes::StackConfig);

/// What one flight measured.
struct Flight {
    /// Inter-arrival times of the setpoints, s.
    gaps: Vec<f64>,
    /// Setpoints per second over the flight, Hz.
    rate_hz: f64,
    /// (b): last autopilot packet -> link alarm, s; and the status's `link_age_s` then.
    link_loss: Option<(f64, f64)>,
    /// (c): last attitude command -> first level-descent setpoint at the double, s.
    failsafe: Option<f64>,
}

fn now_s() -> f64 {
    aerobat_runtime::monotonic_ns() as f64 * 1e-9
}

/// Follows `T` on the stack's bus in a thread of its own: every sample with its
/// CLOCK_MONOTONIC receive time (the thread blocks on the samples' event).
fn watch<T: BusMessage + Copy + Send + 'static>(
    prefix: &str,
    stop: Arc<AtomicBool>,
) -> (Watched<T>, std::thread::JoinHandle<()>) {
    let got = Arc::new(Mutex::new(Vec::new()));
    let (g, prefix) = (got.clone(), prefix.to_string());
    let h = std::thread::spawn(move || {
        let mut cfg = BusConfig::new("mavbench-watch").with_prefix(prefix);
        cfg.handle_signals = false;
        let bus = Bus::new(cfg).expect("bench bus");
        let sub: Subscriber<T> = bus.subscriber().expect("bench subscriber");
        while !stop.load(Ordering::Relaxed) {
            let _ = sub.drain(|m| {
                let t = now_s();
                g.lock().unwrap().push((t, *m));
            });
            let _ = sub.wait(Duration::from_millis(20));
        }
    });
    (got, h)
}

fn flight(dir: &Path, i: usize, variant: Variant) -> Result<Flight, String> {
    let arrivals_path = dir.join(format!("arrivals{i}.jsonl"));
    let mut double = Command::new("python3")
        .arg(DOUBLE)
        .args(["--autopilot", "px4", "--duration", "300", "--arrivals"])
        .arg(&arrivals_path)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("python3: {e}"))?;
    let mut to_double = double.stdin.take().unwrap();
    let mut out = BufReader::new(double.stdout.take().unwrap());
    let mut first = String::new();
    out.read_line(&mut first).map_err(|e| e.to_string())?;
    let port = serde_json::from_str::<Value>(&first)
        .ok()
        .and_then(|v| v["port"].as_u64())
        .ok_or_else(|| format!("the double did not print its port: {first}"))?;
    let events = Arc::new(Mutex::new(Vec::<Value>::new()));
    let ev = events.clone();
    let reader = std::thread::spawn(move || {
        for line in out.lines().map_while(Result::ok) {
            if let Ok(v) = serde_json::from_str::<Value>(&line) {
                ev.lock().unwrap().push(v);
            }
        }
    });
    let config = shipped_config_with(dir, &format!("mavlink{i}"), |c| {
        c.bridge.backend = aerobat_nodes::bridge::BackendKind::Mavlink;
        c.bridge.mavlink.autopilot = aerobat_nodes::mavlink::AutopilotKind::Px4;
        c.bridge.mavlink.url = format!("udpout:127.0.0.1:{port}");
        c.supervisor.restart_backoff_s = vec![1.0];
        variant(c);
    });
    let prefix = aerobat_bus::unique_prefix("mavbench");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let stop = Arc::new(AtomicBool::new(false));
    let (commands, wc) = watch::<AttitudeCommand>(&prefix, stop.clone());
    let (status, ws) = watch::<AutopilotStatus>(&prefix, stop.clone());
    let rec = dir.join(format!("mavlink{i}.mcap"));
    let resolved = dir.join(format!("mavlink{i}.mcap.stack.toml"));
    let mut fly = Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "info")
        .args([
            "fly",
            "--realtime",
            "--mission",
            "config/missions/hover.toml",
            "--config",
            &config,
            "--prefix",
            &prefix,
            "--out",
        ])
        .arg(&rec)
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("aerobat fly: {e}"))?;
    let fly_err = fly.stderr.take().unwrap();
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = BufReader::new(fly_err).read_to_string_lossy(&mut s);
        s
    });
    // the faults, once the bridge is in OFFBOARD with the controller flying for 2 s
    let t0 = Instant::now();
    let flying_since = || {
        let c = commands.lock().unwrap();
        let first_fly = c
            .iter()
            .find(|(_, m)| m.mode == ATTITUDE_MODE_FLY)
            .map(|(t, _)| *t);
        let offboard = status.lock().unwrap().iter().any(|(_, s)| s.in_control_mode == 1);
        first_fly.filter(|_| offboard)
    };
    let mut faults = false;
    while t0.elapsed() < Duration::from_secs(90) {
        if matches!(fly.try_wait(), Ok(Some(_))) {
            break;
        }
        if flying_since().is_some_and(|t| now_s() - t > 2.0) {
            faults = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut killed_at = None;
    if faults {
        writeln!(to_double, "blackout {BLACKOUT_S}").map_err(|e| e.to_string())?;
        std::thread::sleep(Duration::from_secs(3));
        if let Some(pid) = pid_of("controller", &resolved.display().to_string()) {
            // SAFETY: kill(2) on the controller service of this bench's own flight.
            unsafe {
                libc::kill(pid as libc::pid_t, libc::SIGKILL);
            }
            killed_at = Some(now_s());
        }
    }
    let st = fly.wait().map_err(|e| e.to_string())?;
    let first_fly = flying_since();
    let fly_log = err_reader.join().unwrap_or_default();
    stop.store(true, Ordering::Relaxed);
    let _ = (wc.join(), ws.join());
    drop(to_double); // the double writes its arrival log and ends
    let _ = double.wait();
    let _ = reader.join();
    if !st.success() {
        return Err(format!("aerobat fly failed ({st}): {fly_log}"));
    }
    if !faults {
        return Err(format!("the bridge never flew in OFFBOARD: {fly_log}"));
    }
    let arrivals: Vec<Arrival> = std::fs::read_to_string(&arrivals_path)
        .map_err(|e| format!("{}: {e}", arrivals_path.display()))?
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter_map(|v| {
            let f = |x: &Value| x.as_f64();
            let q = v["q"].as_array()?;
            let r = v["rates"].as_array()?;
            Some(Arrival {
                t: f(&v["mono_s"])?,
                q: [f(&q[0])?, f(&q[1])?, f(&q[2])?, f(&q[3])?],
                rates: [f(&r[0])?, f(&r[1])?, f(&r[2])?],
            })
        })
        .collect();
    if arrivals.len() < 100 {
        return Err(format!("only {} setpoints arrived", arrivals.len()));
    }
    let gaps: Vec<f64> = arrivals.windows(2).map(|w| w[1].t - w[0].t).collect();
    // where the long gaps were: seconds after the first fly command, and the faults
    let fly0 = first_fly.unwrap_or(arrivals[0].t);
    let blackout_at = events
        .lock()
        .unwrap()
        .iter()
        .find(|e| e["event"] == "blackout")
        .and_then(|e| e["start_mono"].as_f64());
    let long: Vec<String> = arrivals
        .windows(2)
        .filter(|w| w[1].t - w[0].t > 0.015)
        .map(|w| format!("{:.1} ms at {:+.2} s", 1e3 * (w[1].t - w[0].t), w[0].t - fly0))
        .collect();
    println!(
        "flight {i}: gaps over 15 ms ({}): {}; first fly command at 0 s, blackout at {:+.2} s, controller killed at {:+.2} s",
        long.len(),
        long.join(", "),
        blackout_at.map_or(f64::NAN, |b| b - fly0),
        killed_at.map_or(f64::NAN, |k| k - fly0)
    );
    let span = arrivals[arrivals.len() - 1].t - arrivals[0].t;
    let rate_hz = (arrivals.len() - 1) as f64 / span;
    // (b)
    let blackout = events
        .lock()
        .unwrap()
        .iter()
        .find(|e| e["event"] == "blackout")
        .cloned();
    let link_loss = blackout.and_then(|b| {
        let last = b["last_sent_mono"].as_f64()?;
        let st = status.lock().unwrap();
        let (t, s) = st.iter().find(|(t, s)| *t > last && s.link_alarm == 1)?;
        Some((t - last, s.link_age_s))
    });
    // (c)
    let failsafe = killed_at.and_then(|k| {
        let c = commands.lock().unwrap();
        let last_cmd = c.iter().rev().find(|(t, _)| *t < k).map(|(t, _)| *t)?;
        let level = |a: &&Arrival| {
            a.t > last_cmd && a.q[1].abs() < 1e-6 && a.q[2].abs() < 1e-6 && a.rates == [0.0, 0.0, 0.0]
        };
        arrivals.iter().find(level).map(|a| a.t - last_cmd)
    });
    Ok(Flight {
        gaps,
        rate_hz,
        link_loss,
        failsafe,
    })
}

/// `read_to_string` that keeps going over invalid UTF-8 (a service's log line).
trait ReadLossy {
    fn read_to_string_lossy(&mut self, s: &mut String) -> std::io::Result<()>;
}

impl<R: std::io::Read> ReadLossy for R {
    fn read_to_string_lossy(&mut self, s: &mut String) -> std::io::Result<()> {
        let mut b = Vec::new();
        self.read_to_end(&mut b)?;
        s.push_str(&String::from_utf8_lossy(&b));
        Ok(())
    }
}

fn quantile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn main() {
    let ok = Command::new("python3")
        .args(["-c", "import pymavlink"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        println!("skipped: needs python3 with pymavlink (python3 -m pip install pymavlink)");
        return;
    }
    let n: usize = std::env::var("AEROBAT_BENCH_FLIGHTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    // AEROBAT_BENCH_DIR keeps the flights' files (recordings, logs, arrival logs) there
    let tmp = tempfile::tempdir().unwrap();
    let dir =
        std::env::var_os("AEROBAT_BENCH_DIR").map_or(tmp.path().to_path_buf(), std::path::PathBuf::from);
    // the shipped config; with SCHED_FIFO for the 1 kHz services and the bridge (its I/O
    // threads inherit it)
    let variants: [(&str, Variant); 2] = [
        ("shipped config", &|_| {}),
        ("stack.realtime_priority = 50", &|c| {
            c.stack.realtime_priority = 50
        }),
    ];
    let mut k = 0;
    for (label, variant) in variants {
        println!("== {label}");
        let mut all_gaps = Vec::new();
        let (mut loss, mut fs) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let i = k;
            k += 1;
            match flight(&dir, i, variant) {
                Ok(f) => {
                    let mut g = f.gaps.clone();
                    g.sort_by(|a, b| a.partial_cmp(b).unwrap());
                    println!(
                        "flight {i}: {} setpoints at {:.1} Hz, inter-arrival p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; \
                         link alarm {} ; failsafe setpoint {}",
                        g.len() + 1,
                        f.rate_hz,
                        1e3 * quantile(&g, 0.5),
                        1e3 * quantile(&g, 0.99),
                        1e3 * g[g.len() - 1],
                        f.link_loss.map_or("not seen".into(), |(d, age)| format!(
                            "{:.1} ms after the last packet (status link_age_s {:.1} ms)",
                            1e3 * d,
                            1e3 * age
                        )),
                        f.failsafe.map_or("not seen".into(), |d| format!(
                            "{:.1} ms after the last command",
                            1e3 * d
                        )),
                    );
                    all_gaps.extend(f.gaps);
                    loss.extend(f.link_loss.map(|x| x.0));
                    fs.extend(f.failsafe);
                }
                Err(e) => println!("flight {i} failed: {e}"),
            }
        }
        summarise(label, n, all_gaps, &loss, &fs);
    }
}

/// The variant's numbers against the targets.
fn summarise(label: &str, n: usize, mut all_gaps: Vec<f64>, loss: &[f64], fs: &[f64]) {
    if all_gaps.is_empty() {
        println!("{label}: no flight measured");
        return;
    }
    all_gaps.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let ms = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{:.1}", 1e3 * x))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "{label}: (a) SET_ATTITUDE_TARGET inter-arrival at the autopilot, {} gaps over {n} flights: p50 {:.2} ms, \
         p99 {:.2} ms, max {:.2} ms (target p99 < 15 ms, max < 50 ms)",
        all_gaps.len(),
        1e3 * quantile(&all_gaps, 0.5),
        1e3 * quantile(&all_gaps, 0.99),
        1e3 * all_gaps[all_gaps.len() - 1]
    );
    println!(
        "{label}: (b) link-loss detection, last autopilot packet -> link alarm: {} ms (target <= 100 ms)",
        ms(loss)
    );
    println!(
        "{label}: (c) command-timeout failsafe, last attitude command -> first level-descent setpoint at the autopilot: {} ms \
         (target <= 50 ms + one 10 ms period)",
        ms(fs)
    );
}
