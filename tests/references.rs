//! The reference flights of `recordings/` (listed in `recordings/references.toml`) as
//! regression tests: every service's every output, replayed from each recording, equals
//! the recorded one bit for bit (oracle: what the service processes published when the
//! stack flew it). A change of flight behaviour fails here until the references are
//! re-made on purpose (`aerobat references --remake`), which says what changed.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn aerobat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(root()).env("RUST_LOG", "warn");
    c
}

const NAMES: [&str; 6] = [
    "hover",
    "climb-vp",
    "climb-fp",
    "fig2-free-fall-inversion",
    "flip-180",
    "backflip-360",
];

#[test]
fn every_reference_flight_replays_bit_for_bit() {
    // GIVEN the reference flights in recordings/, each about 1 MB at most
    for name in NAMES {
        let rec = root().join("recordings").join(format!("{name}.mcap"));
        let size = std::fs::metadata(&rec)
            .unwrap_or_else(|e| panic!("{}: {e}", rec.display()))
            .len();
        assert!(size <= 1_100_000, "{name}: {size} bytes");
    }
    // WHEN they are replayed (every service, in-process)
    let r = aerobat().arg("references").output().unwrap();
    let out = String::from_utf8_lossy(&r.stdout).to_string();
    // THEN every output of every service matches, thousands of motor commands per flight
    assert!(r.status.success(), "{out}{}", String::from_utf8_lossy(&r.stderr));
    for name in NAMES {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("{name}:")))
            .unwrap_or_else(|| panic!("{out}"));
        assert!(line.contains("every output matched bit for bit"), "{line}");
        let bridge: usize = line
            .split("bridge ")
            .nth(1)
            .and_then(|s| s.split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        assert!(bridge > 4000, "{line}");
    }
}

/// A reference list in `dir` holding a copy of `climb-vp` flown with `lead_s` as the
/// controller's feed-forward lead (paths absolute: the copy lives outside recordings/).
fn copy_with_lead(dir: &Path, lead_s: &str) -> PathBuf {
    let rec = root().join("recordings");
    std::fs::copy(rec.join("climb-vp.mcap"), dir.join("climb-vp.mcap")).unwrap();
    let abs = |text: String| text.replace("\"../config/", &format!("\"{}/config/", root().display()));
    let cfg = abs(std::fs::read_to_string(rec.join("climb-vp.mcap.stack.toml")).unwrap());
    assert!(cfg.contains("feedforward_lead_s = 0.015"), "{cfg}");
    std::fs::write(
        dir.join("climb-vp.mcap.stack.toml"),
        cfg.replace(
            "feedforward_lead_s = 0.015",
            &format!("feedforward_lead_s = {lead_s}"),
        ),
    )
    .unwrap();
    let base = abs(std::fs::read_to_string(rec.join("reference.stack.toml")).unwrap());
    std::fs::write(
        dir.join("reference.stack.toml"),
        base.replace(
            "feedforward_lead_s = 0.015",
            &format!("feedforward_lead_s = {lead_s}"),
        ),
    )
    .unwrap();
    let list = format!(
        "config = \"reference.stack.toml\"\n[[flight]]\nname = \"climb-vp\"\nmission = \"{0}/config/missions/climb-1m.toml\"\n\
         vehicle = \"{0}/config/vehicles/acl-variable-pitch.toml\"\n",
        root().display()
    );
    let path = dir.join("references.toml");
    std::fs::write(&path, list).unwrap();
    path
}

#[test]
fn a_behaviour_change_fails_until_remade_and_the_remake_says_what_changed() {
    // GIVEN the climb reference, with the controller's feed-forward lead changed
    let dir = tempfile::tempdir().unwrap();
    let list = copy_with_lead(dir.path(), "0.02");

    // WHEN the references are checked
    let r = aerobat()
        .arg("references")
        .arg("--list")
        .arg(&list)
        .output()
        .unwrap();
    // THEN the check fails (exit 1) at the controller's first flying step (t = plan_delay
    // = 0.5 s: until then it idles, identically) and says how to re-make them
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(
        err.contains("controller diverges") && err.contains("stamp 500000000 ns"),
        "{err}"
    );
    assert!(err.contains("references --remake"), "{err}");

    // WHEN they are re-made
    let r = aerobat()
        .arg("references")
        .arg("--list")
        .arg(&list)
        .arg("--remake")
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&r.stdout).to_string();
    assert!(r.status.success(), "{out}{}", String::from_utf8_lossy(&r.stderr));
    // THEN it prints which topics changed and from when: the attitude and motor commands
    // from the first flying step, the sensors only after the vehicle moved differently;
    // the new files replay bit for bit
    let line = |topic: &str| {
        out.lines()
            .find(|l| l.trim_start().starts_with(topic))
            .unwrap_or_else(|| panic!("{topic}: {out}"))
            .to_string()
    };
    assert!(
        line("aerobat/attitude_command:").contains("differ from t = 0.500 s"),
        "{out}"
    );
    assert!(line("aerobat/motor_command:").contains("largest change"), "{out}");
    let imu_from: f64 = line("aerobat/imu:")
        .split("from t = ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(imu_from > 0.5, "{out}");
    assert!(
        !out.contains("aerobat/trajectory"),
        "the plan does not depend on the controller: {out}"
    );
    assert!(
        out.contains("climb-vp: every output matched bit for bit"),
        "{out}"
    );

    // WHEN re-made once more THEN nothing changed (a lock-step flight is deterministic)
    let r = aerobat()
        .arg("references")
        .arg("--list")
        .arg(&list)
        .arg("--remake")
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&r.stdout).to_string();
    assert!(
        out.contains("unchanged"),
        "{out}{}",
        String::from_utf8_lossy(&r.stderr)
    );
}
