//! Replay of the in-process lock-step runner's flights (`aerobat_nodes::replay`): the
//! runner's messages are the recording; the oracle is that recording itself, made by the
//! same nodes wired without replay. A mid-flight start from a saved state must reproduce
//! everything after it; a tampered state must not; a hole cuts the replayable part.

use aerobat_messages::*;
use aerobat_nodes::lockstep::Lockstep;
use aerobat_nodes::replay::{complete_prefix, replay, stamp_of, Options, Recorded, Service};
use aerobat_nodes::{LoadedStack, StackConfig};
use std::path::Path;

fn stack() -> LoadedStack {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut cfg = StackConfig::default();
    cfg.resolve_paths(&root.join("config"));
    cfg.stack.mission = Some(root.join("config/missions/climb-1m.toml"));
    cfg.stack.vehicle = root.join("config/vehicles/acl-variable-pitch.toml");
    cfg.load_referenced(Path::new("test")).unwrap()
}

/// A 3 s flight of the runner: every message it published, in order.
fn flight(stack: &LoadedStack) -> Vec<(&'static str, Vec<u8>)> {
    let mut run = Lockstep::new(stack).unwrap();
    let mut out = Vec::new();
    while run.time_ns() < 3_000_000_000 {
        let errors = run.step(|p| out.push((p.topic().service, p.bytes().to_vec())));
        assert!(errors.is_empty(), "{errors:?}");
    }
    out
}

fn as_recorded(msgs: &[(&'static str, Vec<u8>)]) -> Vec<Recorded<'static>> {
    // leaked: the messages live as long as the test process
    msgs.iter()
        .map(|(t, b)| Recorded {
            topic: t,
            bytes: Box::leak(b.clone().into_boxed_slice()),
        })
        .collect()
}

#[test]
fn a_replay_from_a_mid_flight_state_reproduces_everything_after_it() {
    // GIVEN a flight of the whole stack, and every service replayed up to 1.5 s (mid-climb)
    let stack = stack();
    let rec = as_recorded(&flight(&stack));
    let full = replay(
        &stack,
        &rec,
        &Service::ALL,
        &Options {
            from: None,
            save_at_ns: Some(1_500_000_000),
        },
    )
    .unwrap();
    assert!(full.divergence().is_none(), "{:?}", full.divergence());
    let snap = full.snapshot.clone().unwrap();

    // WHEN the replay starts from the states saved there
    let mid = replay(
        &stack,
        &rec,
        &Service::ALL,
        &Options {
            from: Some(&snap),
            save_at_ns: None,
        },
    )
    .unwrap();

    // THEN every output after 1.5 s matches the recording, and those are exactly the
    // recorded outputs stamped after it (an independent count)
    assert!(mid.divergence().is_none(), "{:?}", mid.divergence());
    for r in &mid.reports {
        let after: usize = r
            .service
            .outputs()
            .iter()
            .map(|t| {
                rec.iter()
                    .filter(|m| m.topic == *t && stamp_of(m.bytes) > 1_500_000_000)
                    .count()
            })
            .sum();
        assert_eq!(r.compared, after, "{:?}", r.service);
    }
    let est = mid
        .reports
        .iter()
        .find(|r| r.service == Service::Estimator)
        .unwrap();
    let last_imu = rec
        .iter()
        .filter(|m| m.topic == Imu::TOPIC.service)
        .map(|m| stamp_of(m.bytes))
        .max()
        .unwrap();
    assert_eq!(
        est.compared as u64,
        (last_imu - 1_500_000_000) / 1_000_000,
        "one estimate per IMU sample after 1.5 s"
    );

    // WHEN the saved state survives JSON (what `aerobat replay --save-state` writes)
    let back = aerobat_nodes::replay::Snapshot::from_json(&snap.to_json()).unwrap();
    // THEN it is the same state, bit for bit
    assert_eq!(back, snap);
}

#[test]
fn a_tampered_state_diverges_at_the_first_step_after_it() {
    // GIVEN the states of a flight saved at 1.5 s, with the controller's sequence counter
    // moved on by one (one field a restore must carry)
    let stack = stack();
    let rec = as_recorded(&flight(&stack));
    let full = replay(
        &stack,
        &rec,
        &[Service::Controller],
        &Options {
            from: None,
            save_at_ns: Some(1_500_000_000),
        },
    )
    .unwrap();
    let mut snap = full.snapshot.unwrap();
    snap.controller.as_mut().unwrap().flight.seq += 1;
    // WHEN the controller is replayed from it
    let mid = replay(
        &stack,
        &rec,
        &[Service::Controller],
        &Options {
            from: Some(&snap),
            save_at_ns: None,
        },
    )
    .unwrap();
    // THEN its first attitude command after 1.5 s differs in the header's seq
    let d = mid.reports[0].divergence.as_ref().expect("a divergence");
    assert_eq!(
        (d.topic, d.index, d.stamp_ns),
        (AttitudeCommand::TOPIC.service, 0, 1_510_000_000),
        "{d}"
    );
    assert!(d.field.starts_with("header"), "{d}");
}

#[test]
fn a_hole_in_the_recording_ends_what_is_replayed() {
    // GIVEN a flight with 30 IMU samples missing after 2 s (a damaged chunk)
    let stack = stack();
    let mut msgs = flight(&stack);
    let first = msgs
        .iter()
        .position(|(t, b)| *t == Imu::TOPIC.service && stamp_of(b) > 2_000_000_000)
        .unwrap();
    let mut dropped = 0;
    msgs.retain(|(t, b)| {
        let hole = *t == Imu::TOPIC.service && stamp_of(b) > 2_000_000_000 && dropped < 30;
        dropped += usize::from(hole);
        !hole
    });
    assert!(first > 0 && dropped == 30);
    let rec = as_recorded(&msgs);
    // WHEN the replayable part is taken
    let (part, hole) = complete_prefix(&rec);
    // THEN it ends at the last IMU sample before the hole, says how much is missing, and
    // replays bit for bit
    let hole = hole.expect("a hole");
    assert_eq!(
        (hole.topic, hole.last_ns, hole.missing),
        (Imu::TOPIC.service, Some(2_000_000_000), 30)
    );
    assert!(part
        .iter()
        .all(|m| m.topic == ServiceHealth::TOPIC.service || stamp_of(m.bytes) <= 2_000_000_000));
    let o = replay(&stack, part, &Service::ALL, &Options::default()).unwrap();
    assert!(o.divergence().is_none(), "{:?}", o.divergence());
    // AND the whole list, hole included, does not
    let o = replay(&stack, &rec, &[Service::Estimator], &Options::default()).unwrap();
    assert!(o.divergence().is_some());
    // AND a recording without a hole is replayable whole, one without its start not at all
    let whole = as_recorded(&flight(&stack));
    assert_eq!(complete_prefix(&whole).0.len(), whole.len());
    let late: Vec<Recorded<'_>> = whole
        .iter()
        .copied()
        .filter(|m| stamp_of(m.bytes) > 1_000_000_000)
        .collect();
    let (part, hole) = complete_prefix(&late);
    assert!(part.is_empty());
    assert_eq!(hole.map(|h| (h.last_ns, h.missing)), Some((None, 1001)));
}
