//! `aerobat replay`: a stack recording's inputs fed to the services reproduce every
//! recorded output bit for bit (oracle: the recording the service processes made); a
//! changed gain is caught at the first output it changes (oracle: the controller idles,
//! identically, until the trajectory starts at `plan_delay_s`); a cut recording replays
//! what is complete. The default replay runs the real service processes over iceoryx2;
//! `--in-process` runs the same nodes without IPC and is the second oracle: both must
//! print the same lines (counts included) and the same first divergence. Every process
//! replay must leave nothing behind (processes, iceoryx2 files, its temporary folder).

mod common;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn aerobat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(root()).env("RUST_LOG", "warn");
    c
}

/// Flies the climb in lock-step and records it to `dir/NAME.mcap` (with `extra` args).
fn fly_climb(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let rec = dir.join(format!("{name}.mcap"));
    let f = aerobat()
        .args(["fly", "--mission", "config/missions/climb-1m.toml", "--out"])
        .arg(&rec)
        .args(extra)
        .output()
        .unwrap();
    assert!(f.status.success(), "{}", String::from_utf8_lossy(&f.stderr));
    rec
}

/// A finished `aerobat replay`: its output and wall time.
struct Replay {
    out: Output,
    wall: Duration,
}

impl Replay {
    fn stdout(&self) -> String {
        String::from_utf8_lossy(&self.out.stdout).to_string()
    }
    fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.out.stderr).to_string()
    }
    /// The `error: ...` line.
    fn error_line(&self) -> String {
        self.stderr()
            .lines()
            .find(|l| l.starts_with("error: "))
            .unwrap_or_default()
            .to_string()
    }
}

/// Runs `aerobat replay REC ARGS`; for a process replay, checks that it left no service
/// process, no iceoryx2 file of its prefix and no temporary folder behind.
fn replay(rec: &Path, args: &[&str]) -> Replay {
    let t0 = Instant::now();
    let child = aerobat()
        .arg("replay")
        .arg(rec)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // the replay's prefix and folder carry its pid (`aerobat_bus::unique_prefix`)
    let prefix = format!("aerobat_replay_{}_", child.id());
    let out = child.wait_with_output().unwrap();
    let wall = t0.elapsed();
    let left = common::processes_matching(&format!("service .*--prefix {prefix}"));
    assert!(left.is_empty(), "service processes left behind: {left:?}");
    let leftovers = |dir: &Path| -> Vec<String> {
        std::fs::read_dir(dir)
            .map(|d| {
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().to_string())
                    .filter(|n| n.starts_with(&prefix))
                    .collect()
            })
            .unwrap_or_default()
    };
    let failed_service = String::from_utf8_lossy(&out.stderr).contains("its log is in");
    for dir in [
        Path::new("/dev/shm"),
        // config/iceoryx2.toml's root path
        Path::new("/dev/shm/iceoryx2"),
        Path::new("/dev/shm/iceoryx2/services"),
    ] {
        assert!(
            leftovers(dir).is_empty(),
            "left in {}: {:?}",
            dir.display(),
            leftovers(dir)
        );
    }
    if !failed_service {
        let tmp = std::env::temp_dir();
        assert!(
            leftovers(&tmp).is_empty(),
            "left in {}: {:?}",
            tmp.display(),
            leftovers(&tmp)
        );
    }
    eprintln!("replay {args:?}: {:.2} s", wall.as_secs_f64());
    Replay { out, wall }
}

/// `service: all N outputs matched bit for bit` -> (service, N), in order.
fn counts(text: &str) -> Vec<(String, usize)> {
    text.lines()
        .filter(|l| l.contains("outputs matched bit for bit"))
        .map(|l| {
            let mut w = l.split_whitespace();
            let s = w.next().unwrap().trim_end_matches(':').to_string();
            (s, w.nth(1).unwrap().parse().unwrap())
        })
        .collect()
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
    for (service, at_least) in [
        ("estimator", 5000),
        ("controller", 500),
        ("bridge", 5000),
        ("planner", 2),
    ] {
        let line = text
            .lines()
            .find(|l| l.starts_with(service))
            .unwrap_or_else(|| panic!("{text}"));
        let n: usize = line.split_whitespace().nth(2).unwrap().parse().unwrap();
        assert!(n >= at_least && line.contains("matched bit for bit"), "{line}");
    }

    // WHEN the controller is replayed with a different feed-forward lead
    let cfg = std::fs::read_to_string(format!("{}.stack.toml", rec.display())).unwrap();
    assert!(cfg.contains("feedforward_lead_s = 0.015"));
    let changed = dir.path().join("changed.toml");
    std::fs::write(
        &changed,
        cfg.replace("feedforward_lead_s = 0.015", "feedforward_lead_s = 0.02"),
    )
    .unwrap();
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
    assert!(
        err.contains("aerobat/attitude_command message 50") && err.contains("stamp 500000000 ns"),
        "{err}"
    );
    assert!(
        err.contains("`q_d[") || err.contains("`f_total`") || err.contains("`omega_d["),
        "{err}"
    );

    // WHEN the recording is cut in the middle of a chunk
    let bytes = std::fs::read(&rec).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::copy(
        format!("{}.stack.toml", rec.display()),
        format!("{}.stack.toml", cut.display()),
    )
    .unwrap();
    let r = aerobat()
        .arg("replay")
        .arg(&cut)
        .args(["--service", "estimator", "--service", "bridge"])
        .output()
        .unwrap();
    // THEN it says what was recovered and replays that part, which still matches
    let out = String::from_utf8_lossy(&r.stdout).to_string();
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert!(r.status.success(), "{out}{err}");
    assert!(err.contains("not complete") && err.contains("recovered"), "{err}");
    let n: usize = out
        .lines()
        .next()
        .unwrap()
        .split_whitespace()
        .nth(2)
        .unwrap()
        .parse()
        .unwrap();
    assert!(n > 100 && n < 5000, "{out}");
}

#[test]
fn process_replay_of_the_four_services_matches_every_output_like_the_in_process_replay() {
    // GIVEN a lock-step flight of the climb recorded by the stack
    let dir = tempfile::tempdir().unwrap();
    let rec = fly_climb(dir.path(), "climb", &[]);

    // WHEN the four services are replayed as processes over iceoryx2, and in-process
    let ipc = replay(&rec, &[]);
    let inp = replay(&rec, &["--in-process"]);

    // THEN every output matches, thousands of them, with the same counts both ways
    assert!(ipc.out.status.success(), "{}{}", ipc.stdout(), ipc.stderr());
    assert!(inp.out.status.success(), "{}{}", inp.stdout(), inp.stderr());
    let n = counts(&ipc.stdout());
    let names: Vec<&str> = n.iter().map(|(s, _)| s.as_str()).collect();
    assert_eq!(
        names,
        ["estimator", "controller", "bridge", "planner"],
        "{}",
        ipc.stdout()
    );
    for ((s, k), at_least) in n.iter().zip([5000, 500, 5000, 2]) {
        assert!(*k >= at_least, "{s}: {k}");
    }
    assert_eq!(n, counts(&inp.stdout()));
    assert_eq!(ipc.stdout(), inp.stdout());
    // AND the process replay takes a few seconds at most
    assert!(ipc.wall < Duration::from_secs(20), "{:?}", ipc.wall);
}

#[test]
fn process_replay_catches_a_changed_feedforward_lead_at_the_in_process_message() {
    // GIVEN a recorded climb and its stack config with another feed-forward lead
    let dir = tempfile::tempdir().unwrap();
    let rec = fly_climb(dir.path(), "climb", &[]);
    let cfg = std::fs::read_to_string(format!("{}.stack.toml", rec.display())).unwrap();
    assert!(cfg.contains("feedforward_lead_s = 0.015"));
    let changed = dir.path().join("changed.toml");
    std::fs::write(
        &changed,
        cfg.replace("feedforward_lead_s = 0.015", "feedforward_lead_s = 0.02"),
    )
    .unwrap();
    let args = ["--service", "controller", "--config", changed.to_str().unwrap()];

    // WHEN the controller process is replayed with it, and the node in-process
    let ipc = replay(&rec, &args);
    let inp = replay(&rec, &[&args[..], &["--in-process"]].concat());

    // THEN both fail with exit 1 at the first flying step (t = plan_delay = 0.5 s:
    // message 50 at 100 Hz) with the same message naming the field and both values
    assert_eq!(ipc.out.status.code(), Some(1), "{}", ipc.stderr());
    assert_eq!(inp.out.status.code(), Some(1), "{}", inp.stderr());
    let err = ipc.error_line();
    assert!(
        err.contains("aerobat/attitude_command message 50") && err.contains("stamp 500000000 ns"),
        "{err}"
    );
    assert_eq!(err, inp.error_line());
    assert_eq!(ipc.stdout(), inp.stdout());
}

#[test]
fn process_replay_starts_mid_flight_from_states_saved_in_process() {
    // GIVEN a recorded climb and the four services' states saved in-process at 3.0 s
    let dir = tempfile::tempdir().unwrap();
    let rec = fly_climb(dir.path(), "climb", &[]);
    let state = dir.path().join("state-3s.json");
    let state_arg = state.to_str().unwrap();
    let save = replay(&rec, &["--save-state", state_arg, "--at", "3.0"]);
    assert!(save.out.status.success(), "{}", save.stderr());

    // WHEN the service processes restore it (AEROBAT_RESTORE) and replay the rest, and
    // the nodes do in-process
    let ipc = replay(&rec, &["--from-state", state_arg]);
    let inp = replay(&rec, &["--from-state", state_arg, "--in-process"]);

    // THEN every output after 3.0 s matches, with the same counts both ways (the planner
    // does not plan the start mission again: nothing of it after 3.0 s)
    assert!(ipc.out.status.success(), "{}{}", ipc.stdout(), ipc.stderr());
    assert!(inp.out.status.success(), "{}{}", inp.stdout(), inp.stderr());
    assert!(
        ipc.stdout()
            .starts_with("starting mid-flight from the states saved at 3 s"),
        "{}",
        ipc.stdout()
    );
    let n = counts(&ipc.stdout());
    assert_eq!(n, counts(&inp.stdout()));
    assert_eq!(n.len(), 4, "{}", ipc.stdout());
    assert!(n[0].1 > 3000 && n[0].1 < 4000, "{n:?}");
    assert_eq!(n[3], ("planner".to_string(), 0));
    assert_eq!(ipc.stdout(), inp.stdout());

    // WHEN the saved state lacks a replayed service's state (saved with the controller
    // only) THEN the process replay refuses it as bad input (exit 2), naming the file
    let only = dir.path().join("controller-only.json");
    let only_arg = only.to_str().unwrap();
    let s = replay(
        &rec,
        &["--service", "controller", "--save-state", only_arg, "--at", "3.0"],
    );
    assert!(s.out.status.success(), "{}", s.stderr());
    let r = replay(&rec, &["--from-state", only_arg]);
    assert_eq!(r.out.status.code(), Some(2), "{}", r.stderr());
    assert!(
        r.error_line().contains(only_arg) && r.error_line().contains("estimator"),
        "{}",
        r.stderr()
    );
}

#[test]
fn process_replay_of_the_bridge_on_a_thinned_recording_adds_the_estimator() {
    // GIVEN a climb recorded with 1 estimate and 1 truth in 10 (`recorder.keep_every`)
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(root().join("config/stack.toml")).unwrap();
    let config_dir = root().join("config");
    let mut thin = base
        .replace(
            "vehicle = \"vehicles/",
            &format!("vehicle = \"{}/vehicles/", config_dir.display()),
        )
        .replace(
            "mission = \"missions/",
            &format!("mission = \"{}/missions/", config_dir.display()),
        )
        .replace(
            "recordings = \"../recordings\"",
            &format!("recordings = \"{}\"", dir.path().display()),
        );
    assert_ne!(thin, base);
    thin.push_str("\n[recorder.keep_every]\n\"aerobat/estimate\" = 10\n\"aerobat/sim/truth\" = 10\n");
    let thin_cfg = dir.path().join("thin.toml");
    std::fs::write(&thin_cfg, thin).unwrap();
    let rec = fly_climb(dir.path(), "thin", &["--config", thin_cfg.to_str().unwrap()]);

    // WHEN the bridge process is replayed (and the bridge node in-process)
    let ipc = replay(&rec, &["--service", "bridge"]);
    let inp = replay(&rec, &["--service", "bridge", "--in-process"]);

    // THEN the estimator process is added: the bridge reads its estimates over the bus,
    // the kept estimates and every motor command match, as in-process
    assert!(ipc.out.status.success(), "{}{}", ipc.stdout(), ipc.stderr());
    assert!(inp.out.status.success(), "{}{}", inp.stdout(), inp.stderr());
    let text = ipc.stdout();
    assert!(
        text.starts_with("note: estimator replayed too: the recording keeps 1 estimate in 10"),
        "{text}"
    );
    let n = counts(&text);
    assert_eq!(
        n.iter().map(|(s, _)| s.as_str()).collect::<Vec<_>>(),
        ["estimator", "bridge"],
        "{text}"
    );
    assert!(n[0].1 >= 500 && n[1].1 >= 5000 && n[1].1 > 9 * n[0].1, "{n:?}");
    assert_eq!(text, inp.stdout());
}

#[test]
fn a_recording_with_a_damaged_chunk_replays_up_to_it() {
    // GIVEN a recorded climb (several 1 MiB chunks) and two copies with one byte flipped
    // (inside a zstd chunk: its CRC no longer matches): in a chunk of the middle, and in
    // the first chunk of the flight's data
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("climb.mcap");
    let f = aerobat()
        .args(["fly", "--mission", "config/missions/climb-1m.toml", "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(f.status.success(), "{}", String::from_utf8_lossy(&f.stderr));
    let bytes = std::fs::read(&rec).unwrap();
    let cfg = std::fs::read(format!("{}.stack.toml", rec.display())).unwrap();
    let damaged = |name: &str, at: usize| {
        let mut b = bytes.clone();
        b[at] ^= 0x40;
        let p = dir.path().join(name);
        std::fs::write(&p, b).unwrap();
        std::fs::write(format!("{}.stack.toml", p.display()), &cfg).unwrap();
        p
    };
    let mut chunks = mcap::Summary::read(&bytes).unwrap().unwrap().chunk_indexes;
    chunks.retain(|c| c.message_end_time > 0); // the flight's data (not the stamp-0 plan)
    chunks.sort_by_key(|c| c.message_start_time);
    assert!(chunks.len() >= 3, "{chunks:?}");
    let middle = |c: &mcap::records::ChunkIndex| (c.chunk_start_offset + c.chunk_length / 2) as usize;
    let late = damaged("late.mcap", middle(&chunks[chunks.len() / 2]));
    let early = damaged("early.mcap", middle(&chunks[0]));

    // WHEN every service is replayed from the one damaged late
    let r = aerobat()
        .arg("replay")
        .arg(&late)
        .arg("--in-process")
        .output()
        .unwrap();
    // THEN it says the file is damaged, where the replayable part ends, and replays that
    // part bit for bit (fewer motor commands than the whole flight's 6500)
    let out = String::from_utf8_lossy(&r.stdout).to_string();
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert!(r.status.success(), "{out}{err}");
    assert!(
        err.contains("not complete") && err.contains("damaged chunk") && err.contains("replaying the"),
        "{err}"
    );
    let bridge = out
        .lines()
        .find(|l| l.starts_with("bridge:"))
        .unwrap_or_else(|| panic!("{out}"));
    let n: usize = bridge.split_whitespace().nth(2).unwrap().parse().unwrap();
    assert!(n > 1000 && n < 6000, "{bridge}");

    // WHEN the one damaged in its first chunk is replayed
    let r = aerobat()
        .arg("replay")
        .arg(&early)
        .arg("--in-process")
        .output()
        .unwrap();
    // THEN nothing can be replayed from the start: exit 2, saying why
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(
        err.contains("are missing") && err.contains("flight's start"),
        "{err}"
    );
}
