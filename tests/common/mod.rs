//! Helpers shared by the end-to-end test binaries (each includes this with `mod common;`).
// (each binary uses some of them: the others are dead code there)
#![allow(dead_code)]

/// A loopback TCP port free now (the process under test binds it a moment later).
pub fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

/// The stdout of a finished command; panics with its stdout and stderr unless it exited 0.
pub fn ok(out: std::process::Output) -> String {
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// From a flight's service log, the 1 kHz path report of `service` (`sim`, `estimator`
/// or `bridge`, `aerobat_runtime::hot`): (steps counted, heap allocations).
pub fn hot_path_report(log: &str, service: &str) -> Option<(u64, u64)> {
    let line = log
        .lines()
        .find(|l| l.contains(&format!("{service} 1 kHz path: ")))?;
    let nums: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    // "<service> 1 kHz path: N steps after a warm-up of W, A heap allocations" and maybe
    // "; B more in C steps where a peer's port connected or dropped" (not the steady state)
    match nums.as_slice() {
        [1, n, _w, a, ..] => Some((*n, *a)),
        _ => None,
    }
}

/// The process id of the flight's `service` (`sim`, `controller`, ...) started with
/// `--config CONFIG` (the flight's resolved config, which names the flight), if running:
/// the running one, not its standby (`aerobat_runtime::STANDBY_COMM`).
pub fn pid_of(service: &str, config: &str) -> Option<u32> {
    running(&format!("service {service} --config {config}"))
}

/// The first process whose command line matches `pattern` (`pgrep -f`) and is not a
/// standby.
pub fn running(pattern: &str) -> Option<u32> {
    processes_matching(pattern)
        .into_iter()
        .find(|pid| !is_standby(*pid))
}

/// Every process whose command line matches the regular expression `pattern`
/// (`pgrep -f`; none when pgrep cannot run).
pub fn processes_matching(pattern: &str) -> Vec<u32> {
    std::process::Command::new("pgrep")
        .args(["-f", pattern])
        .output()
        .map(|out| {
            String::from_utf8_lossy(&out.stdout)
                .lines()
                .filter_map(|l| l.trim().parse().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// The scheduling policy of every thread of process `pid`, as the kernel reports it
/// (`/proc/PID/task/TID/stat` field 41: 0 `SCHED_OTHER`, 1 `SCHED_FIFO`, 5 `SCHED_IDLE`).
pub fn thread_policies(pid: u32) -> Vec<u32> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return vec![];
    };
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("stat")).ok())
        // fields after the command name (which may hold spaces) start at field 3
        .filter_map(|stat| {
            stat.rsplit_once(')')?
                .1
                .split_whitespace()
                .nth(41 - 3)?
                .parse()
                .ok()
        })
        .collect()
}

/// Whether process `pid` is a standby that has not taken over (its process name).
pub fn is_standby(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .is_ok_and(|c| c.trim() == aerobat_runtime::STANDBY_COMM)
}

/// A [`config_with`] edit: no start mission (the stack waits on the ground).
pub const NO_START_MISSION: (&str, &str) = ("mission = \"missions/climb-1m.toml\"", "# no start mission");
/// A [`config_with`] edit: the wall clock instead of lock-step.
pub const REALTIME: (&str, &str) = ("clock = \"lockstep\"", "clock = \"realtime\"");
/// Where a test's gateway takes its Zenoh session.
pub enum GatewayLink<'a> {
    /// A peer listening on this endpoint.
    Listen(&'a str),
    /// A client of the router at this endpoint.
    Client(&'a str),
}

/// A test's gateway: the [`config_with`] edits (through [`Gateway::edits`]) that start
/// it, after the recorder, as vehicle `testv`.
pub struct Gateway<'a> {
    /// Its Zenoh session.
    pub link: GatewayLink<'a>,
    /// Take remote missions and commands.
    pub commands: bool,
    /// Each `(topic, rate in Hz)` put on Zenoh (0: every message).
    pub publish: &'a [(&'a str, f64)],
}

impl Gateway<'_> {
    /// The edits, to be borrowed with [`borrowed`].
    pub fn edits(&self) -> Vec<(&'static str, String)> {
        let (vehicle, link) = match self.link {
            GatewayLink::Listen(e) => (
                "vehicle = \"testv\" #".to_string(),
                ("listen = []                                 #", e),
            ),
            GatewayLink::Client(e) => (
                "vehicle = \"testv\"\nmode = \"client\" #".to_string(),
                ("connect = []                                #", e),
            ),
        };
        let mut publish = String::from("[gateway.publish]\n");
        for (topic, hz) in self.publish {
            publish += &format!("\"{topic}\" = {hz:?}\n");
        }
        let mut out = vec![
            ("vehicle = \"\"                                #", vehicle),
            (
                link.0,
                format!("{} = [\"{}\"] #", link.0.split(' ').next().unwrap(), link.1),
            ),
            ("# [gateway.publish]:", publish + "# "),
            (
                "services = [\"recorder\", \"planner\"",
                "services = [\"recorder\", \"gateway\", \"planner\"".to_string(),
            ),
        ];
        if self.commands {
            out.push(("commands = false", "commands = true".to_string()));
        }
        out
    }
}

/// `fixed` then `owned`, as [`config_with`] takes them.
pub fn borrowed<'a>(
    fixed: &[(&'a str, &'a str)],
    owned: &'a [(&'static str, String)],
) -> Vec<(&'a str, &'a str)> {
    let owned = owned.iter().map(|(from, to)| (*from, to.as_str()));
    fixed.iter().copied().chain(owned).collect()
}

/// `config/stack.toml` of the checkout at `root` with each `(from, to)` replaced (every
/// `from` must be there) and its relative paths made absolute, written into `dir` as
/// `name`; its path.
pub fn config_with(
    root: &std::path::Path,
    dir: &std::path::Path,
    name: &str,
    edits: &[(&str, &str)],
) -> String {
    let mut text = std::fs::read_to_string(root.join("config/stack.toml")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "config/stack.toml has no `{from}`");
        text = text.replace(from, to);
    }
    let text = text
        .replace("\"vehicles/", &format!("\"{}/config/vehicles/", root.display()))
        .replace("\"missions/", &format!("\"{}/config/missions/", root.display()))
        .replace("\"../recordings\"", &format!("\"{}\"", dir.display()));
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

/// Every message of `T`'s topic in `rec`, in log order (messages of another size are
/// skipped: a recording of another build).
pub fn recorded<T: aerobat_messages::BusMessage + Copy>(rec: &aerobat_recording::Recording) -> Vec<T> {
    rec.topic_messages(T::TOPIC.service)
        .filter(|m| m.payload.len() == std::mem::size_of::<T>())
        // SAFETY: the length is checked; the message types are plain old data (repr(C)).
        .map(|m| unsafe { std::ptr::read_unaligned(m.payload.as_ptr() as *const T) })
        .collect()
}

/// A finished real-time `aerobat fly` of `mission` from the checkout: its output, the
/// services' log (`<out>.log`) and the flight summary (JSON, `Null` if none was written).
pub struct RealtimeFlight {
    /// The `fly` process's output.
    pub run: std::process::Output,
    /// The services' log.
    pub log: String,
    /// The flight summary.
    pub summary: serde_json::Value,
}

/// Flies `mission` in real time with `RUST_LOG=rust_log` and the `extra` arguments,
/// recording to `out` with the summary in `out` with the extension `.json`.
pub fn fly_realtime(mission: &str, out: &std::path::Path, rust_log: &str, extra: &[&str]) -> RealtimeFlight {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let summary = out.with_extension("json");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(&root)
        .env("RUST_LOG", rust_log)
        .args(["fly", "--realtime", "--mission", mission])
        .args(extra)
        .arg("--out")
        .arg(out)
        .arg("--summary")
        .arg(&summary)
        .output()
        .unwrap();
    let log = std::fs::read_to_string(format!("{}.log", out.display())).unwrap_or_default();
    let summary = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    RealtimeFlight { run, log, summary }
}

/// A launched stack (`aerobat launch`, `fly`): stopped with SIGTERM, then waited for (20 s,
/// then SIGKILL) when dropped, so that a failed assertion leaves no stack running. A child
/// the test already waited for is left alone.
pub struct Launched(pub std::process::Child);

/// `aerobat launch --config CONFIG --prefix PREFIX` started in the background (output
/// dropped), stopped when the guard is dropped.
pub fn launch(config: &std::path::Path, prefix: &str) -> Launched {
    Launched(
        std::process::Command::new(env!("CARGO_BIN_EXE_aerobat"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("RUST_LOG", "warn")
            .arg("launch")
            .arg("--config")
            .arg(config)
            .args(["--prefix", prefix])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("aerobat launch starts"),
    )
}

impl Drop for Launched {
    fn drop(&mut self) {
        if !matches!(self.0.try_wait(), Ok(None)) {
            return;
        }
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let t0 = std::time::Instant::now();
        while t0.elapsed() < std::time::Duration::from_secs(20) {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
