//! `aerobat replay`: a stack recording's inputs fed to the services' nodes reproduce every
//! recorded output bit for bit (oracle: the recording the service processes made); a
//! changed gain is caught at the first output it changes (oracle: the controller idles,
//! identically, until the trajectory starts at `plan_delay_s`); a cut recording replays
//! what is complete.

use std::path::PathBuf;
use std::process::Command;

fn aerobat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR"))).env("RUST_LOG", "warn");
    c
}

#[test]
fn replay_reproduces_a_stack_flight_and_catches_a_changed_gain() {
    // GIVEN a lock-step flight of the climb recorded by the stack
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("climb.mcap");
    let f = aerobat()
        .args(["fly", "--mission", "config/missions/climb-1m.toml", "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(f.status.success(), "{}", String::from_utf8_lossy(&f.stderr));

    // WHEN every service is replayed THEN every output matches, thousands of them
    let r = aerobat().arg("replay").arg(&rec).output().unwrap();
    let text = String::from_utf8_lossy(&r.stdout).to_string();
    assert!(r.status.success(), "{text}{}", String::from_utf8_lossy(&r.stderr));
    for (service, at_least) in [("estimator", 5000), ("controller", 500), ("bridge", 5000), ("planner", 2)] {
        let line = text.lines().find(|l| l.starts_with(service)).unwrap_or_else(|| panic!("{text}"));
        let n: usize = line.split_whitespace().nth(2).unwrap().parse().unwrap();
        assert!(n >= at_least && line.contains("matched bit for bit"), "{line}");
    }

    // WHEN the controller is replayed with a different feed-forward lead
    let cfg = std::fs::read_to_string(format!("{}.stack.toml", rec.display())).unwrap();
    assert!(cfg.contains("feedforward_lead_s = 0.015"));
    let changed = dir.path().join("changed.toml");
    std::fs::write(&changed, cfg.replace("feedforward_lead_s = 0.015", "feedforward_lead_s = 0.02")).unwrap();
    let r = aerobat()
        .arg("replay")
        .arg(&rec)
        .args(["--service", "controller", "--config"])
        .arg(&changed)
        .output()
        .unwrap();
    // THEN it fails at the first flying step (t = plan_delay = 0.5 s: message 50 at
    // 100 Hz), naming the topic and the field with both values
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(err.contains("aerobat/attitude_command message 50") && err.contains("stamp 500000000 ns"), "{err}");
    assert!(err.contains("`q_d[") || err.contains("`f_total`") || err.contains("`omega_d["), "{err}");

    // WHEN the recording is cut in the middle of a chunk
    let bytes = std::fs::read(&rec).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::copy(format!("{}.stack.toml", rec.display()), format!("{}.stack.toml", cut.display())).unwrap();
    let r = aerobat().arg("replay").arg(&cut).args(["--service", "estimator", "--service", "bridge"]).output().unwrap();
    // THEN it says what was recovered and replays that part, which still matches
    let out = String::from_utf8_lossy(&r.stdout).to_string();
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert!(r.status.success(), "{out}{err}");
    assert!(err.contains("not complete") && err.contains("recovered"), "{err}");
    let n: usize = out.lines().next().unwrap().split_whitespace().nth(2).unwrap().parse().unwrap();
    assert!(n > 100 && n < 5000, "{out}");
}
