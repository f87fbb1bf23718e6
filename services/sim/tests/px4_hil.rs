//! `sim.hil = "px4"`: the sim service (the real binary) against PX4 SITL's side of its
//! simulator MAVLink interface, played by `px4_double.py` on pymavlink (an independent
//! MAVLink implementation), which checks the interface's rules and the physics it sees
//! against its own (module docs of the double). Skipped, with a message, where pymavlink
//! is not installed (`.ci/run` installs it).

use std::io::Read;
use std::net::TcpListener;

use std::process::{Child, Command, Stdio};

mod common;
use common::strip_ansi;

const DOUBLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/px4_double.py");
/// The stack's default vehicle (acl-variable-pitch): 0.58 kg, 3 N per motor.
const MASS: &str = "0.58";
const F_MAX: &str = "3.0";

fn have_pymavlink() -> bool {
    Command::new("python3")
        .args(["-c", "import pymavlink"])
        .status()
        .is_ok_and(|s| s.success())
}

/// The stack config with `sim.hil = "px4"` on `port`, written into `dir`.
fn config(dir: &std::path::Path, port: u16) -> std::path::PathBuf {
    common::hil_config(dir, "px4", "px4_port", port)
}

struct Sim(Child);

impl Sim {
    /// SIGTERM, then the service's log without colour sequences.
    fn stop(mut self) -> String {
        let _ = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let _ = self.0.wait();
        let mut log = String::new();
        if let Some(mut e) = self.0.stderr.take() {
            let _ = e.read_to_string(&mut log);
        }
        strip_ansi(&log)
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The number after `key=` in `line`.
fn count(line: &str, key: &str) -> u64 {
    let at = line
        .find(&format!("{key}="))
        .unwrap_or_else(|| panic!("no {key} in: {line}"));
    line[at + key.len() + 1..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect::<String>()
        .parse()
        .unwrap()
}

#[test]
fn px4_simulator_interface_follows_the_lockstep_contract() {
    if !have_pymavlink() {
        eprintln!("SKIP: pymavlink is not installed (pip install pymavlink)");
        return;
    }
    // GIVEN the sim serving PX4's simulator interface on a free TCP port
    let dir = tempfile::tempdir().unwrap();
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let cfg = config(dir.path(), port);
    let prefix = aerobat_bus::unique_prefix("px4test");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let sim = Sim(Command::new(env!("CARGO_BIN_EXE_aerobat-sim"))
        .args(["--config", &cfg.display().to_string(), "--prefix", &prefix])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap());
    // WHEN the PX4 double connects, flies its checks, reconnects
    let out = Command::new("python3")
        .args([DOUBLE, &port.to_string(), MASS, F_MAX])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let log = sim.stop();
    // THEN every check of the double passed
    assert!(
        out.status.success() && text.contains("\"done\": true"),
        "the PX4 double failed:\n{text}\n{}\nsim log:\n{log}",
        String::from_utf8_lossy(&out.stderr)
    );
    // AND the sim counted the exchange: the 13 unanswered sensors timed out, the NaN
    // was refused and the garbage discarded, the rest answered in lock-step
    let line = log
        .lines()
        .find(|l| l.contains("PX4 simulator link"))
        .unwrap_or_else(|| panic!("no link report in the sim log:\n{log}"));
    assert!(count(line, "timeouts") >= 13, "{line}");
    assert!(count(line, "refused") >= 1, "{line}");
    // the 50-byte bad frame and the 64 random bytes, less any that by chance framed
    assert!(count(line, "discarded_bytes") >= 50, "{line}");
    assert!(count(line, "answered") >= 500, "{line}");
    assert_eq!(log.matches("PX4 connected").count(), 2, "one reconnect:\n{log}");
}
