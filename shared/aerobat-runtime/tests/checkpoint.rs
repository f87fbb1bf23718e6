//! Checkpoints for warm restarts. Oracles: the nodes' own allocating `state()` (a second
//! way to the same memory), an uninterrupted second flight of the same stack (what a
//! resumed node must go on to publish), the counting allocator (a save allocates
//! nothing), and the file layout's documented rules (a torn or corrupt slot is never
//! loaded).

use aerobat_nodes::lockstep::Lockstep;
use aerobat_nodes::{Checkpointed, StackConfig};
use aerobat_runtime::checkpoint::{format_of, load, CheckpointWriter, FILE_LEN};
use aerobat_runtime::hot::{CountingAllocator, HotPath};
use std::path::Path;

#[global_allocator]
static A: CountingAllocator = CountingAllocator;

/// The in-process stack flying the backflip (Figs. 3-4).
fn backflip() -> Lockstep {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut cfg = StackConfig::default();
    cfg.resolve_paths(&root.join("config"));
    let mission = root.join("config/missions/backflip-360.toml");
    let m = aerobat_nodes::config::load_mission(&mission).unwrap();
    cfg.stack.vehicle = root.join("config/missions").join(m.vehicle.clone().unwrap());
    cfg.stack.mission = Some(mission);
    let stack = cfg.load_referenced(Path::new("test")).unwrap();
    Lockstep::new(&stack).unwrap()
}

/// Steps `run` `n` times, appending every published message (topic and bytes).
fn fly(run: &mut Lockstep, n: usize, out: &mut Vec<(&'static str, Vec<u8>)>) {
    for _ in 0..n {
        let errors = run.step(|p| out.push((p.topic().service, p.bytes().to_vec())));
        assert!(errors.is_empty(), "{errors:?}");
    }
}

/// The apex of the backflip: take-off (about 2.4 s) plus 1.94 s into the mission.
const APEX_STEPS: usize = 4_900;

fn save_and_load<N: Checkpointed>(dir: &Path, name: &str, node: &N) -> (N::State, u64) {
    let path = dir.join(name);
    let format = format_of::<N::State>();
    let mut w = CheckpointWriter::create(&path, &format, 0).unwrap();
    let mut hot = HotPath::new("test", "checkpoint save", 1);
    // the first save warms up (nothing of it is counted), the second is counted
    for stamp in [1, 2] {
        hot.step(|| w.save(stamp, &node.checkpoint()).unwrap());
    }
    let l = load::<N::State>(&path, &format).unwrap();
    assert_eq!((l.seq, l.stamp_ns), (2, 2));
    (l.state, hot.allocations())
}

#[test]
fn a_checkpoint_at_the_backflip_apex_holds_each_nodes_whole_state_without_allocating() {
    // GIVEN the stack flown to the apex of the backflip (a plan active, the estimator's
    // IMU history full, the bridge flying)
    let mut run = backflip();
    fly(&mut run, APEX_STEPS, &mut Vec::new());
    let dir = tempfile::tempdir().unwrap();
    // WHEN each node's checkpoint view is saved to a file and loaded back
    let (est, a1) = save_and_load(dir.path(), "estimator", &run.estimator);
    let (ctl, a2) = save_and_load(dir.path(), "controller", &run.controller);
    let (brg, a3) = save_and_load(dir.path(), "bridge", &run.bridge);
    let (pln, a4) = save_and_load(dir.path(), "planner", &run.planner);
    // THEN each is exactly what the node's allocating state() gives
    assert_eq!(est, run.estimator.state());
    assert!(!est.filter.history.is_empty() && run.controller.active().is_some());
    assert_eq!(ctl, run.controller.state());
    assert_eq!(brg, run.bridge.state());
    assert_eq!(pln, run.planner.state());
    // AND no save allocated
    assert_eq!((a1, a2, a3, a4), (0, 0, 0, 0));
}

#[test]
fn nodes_resumed_from_checkpoints_at_the_apex_fly_on_bit_for_bit() {
    // GIVEN two identical stacks flown to the backflip's apex
    let (mut a, mut b) = (backflip(), backflip());
    let (mut out_a, mut out_b) = (Vec::new(), Vec::new());
    fly(&mut a, APEX_STEPS, &mut out_a);
    fly(&mut b, APEX_STEPS, &mut out_b);
    assert_eq!(out_a, out_b);
    // WHEN a's estimator, controller, bridge and planner are replaced by fresh nodes
    // resumed from their checkpoints (as restarted processes would be)
    let dir = tempfile::tempdir().unwrap();
    let mut fresh = backflip();
    let (est, _) = save_and_load(dir.path(), "estimator", &a.estimator);
    let (ctl, _) = save_and_load(dir.path(), "controller", &a.controller);
    let (brg, _) = save_and_load(dir.path(), "bridge", &a.bridge);
    let (pln, _) = save_and_load(dir.path(), "planner", &a.planner);
    fresh.estimator.resume(est).unwrap();
    fresh.controller.resume(ctl).unwrap();
    fresh.bridge.resume(brg).unwrap();
    fresh.planner.resume(pln).unwrap();
    a.estimator = fresh.estimator;
    a.controller = fresh.controller;
    a.bridge = fresh.bridge;
    a.planner = fresh.planner;
    // THEN the rest of the flight (through the second free-fall node, the landing) is
    // the uninterrupted one's, bit for bit
    let (mut rest_a, mut rest_b) = (Vec::new(), Vec::new());
    fly(&mut a, 6_000, &mut rest_a);
    fly(&mut b, 6_000, &mut rest_b);
    assert!(rest_a.len() > 20_000);
    assert!(rest_a == rest_b, "the resumed stack diverged");
}

/// The format of the plain test states.
const F: &str = "test-state";

fn slot_seq_offset(slot: usize) -> usize {
    // the documented layout: a 64-byte header, then two slots of 32 + CAPACITY bytes
    64 + slot * (FILE_LEN - 64) / 2
}

#[test]
fn a_torn_or_corrupt_slot_is_never_loaded() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ck");
    // GIVEN saves 1 (slot 1) and 2 (slot 0) of different values
    let mut w = CheckpointWriter::create(&path, F, 0).unwrap();
    w.save(10, &(1u64, 1.5f64)).unwrap();
    w.save(20, &(2u64, 2.5f64)).unwrap();
    drop(w);
    let newest = load::<(u64, f64)>(&path, F).unwrap();
    assert_eq!((newest.seq, newest.stamp_ns, newest.state), (2, 20, (2, 2.5)));
    // WHEN the newest slot is left invalid, as by a kill in the middle of its write
    let mut bytes = std::fs::read(&path).unwrap();
    let s0 = slot_seq_offset(0);
    let torn = {
        let mut b = bytes.clone();
        b[s0..s0 + 8].copy_from_slice(&0u64.to_le_bytes());
        b
    };
    std::fs::write(&path, &torn).unwrap();
    // THEN the older save is loaded
    let l = load::<(u64, f64)>(&path, F).unwrap();
    assert_eq!((l.seq, l.state), (1, (1, 1.5)));
    // WHEN instead a byte of the newest slot's data differs from its hash
    bytes[s0 + 32] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    // THEN the older save is loaded too
    assert_eq!(load::<(u64, f64)>(&path, F).unwrap().seq, 1);
    // WHEN both slots are bad, or the state is of another type, or the file is short
    let s1 = slot_seq_offset(1);
    bytes[s1 + 32] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let e = load::<(u64, f64)>(&path, F).unwrap_err().to_string();
    // THEN the error names the file and the reason
    assert!(
        e.contains("ck") && e.contains("no slot holds a whole state"),
        "{e}"
    );
    let mut w = CheckpointWriter::create(&path, "another", 0).unwrap();
    w.save(1, &(3u64, 3.5f64)).unwrap();
    drop(w);
    let e = load::<(u64, f64)>(&path, F).unwrap_err().to_string();
    assert!(e.contains("another type or build"), "{e}");
    std::fs::write(&path, b"short").unwrap();
    let e = load::<(u64, f64)>(&path, F).unwrap_err().to_string();
    assert!(e.contains("not a checkpoint file"), "{e}");
}

#[test]
fn a_state_larger_than_a_slot_is_refused_and_the_previous_save_stays() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big");
    // GIVEN one good save
    let mut w = CheckpointWriter::create(&path, F, 0).unwrap();
    w.save(5, &vec![1u8; 100]).unwrap();
    // WHEN a state larger than the slot is saved
    let big = vec![7u8; aerobat_runtime::checkpoint::CAPACITY + 1];
    let e = w.save(6, &big).unwrap_err().to_string();
    // THEN it is refused, saying why, and the good save is what loads
    assert!(e.contains("does not serialise"), "{e}");
    let l = load::<Vec<u8>>(&path, F).unwrap();
    assert_eq!((l.seq, l.stamp_ns, l.state.len()), (1, 5, 100));
}
