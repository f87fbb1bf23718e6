//! Across processes: a publisher in a child process (this test binary re-run as
//! `child_publisher`) is killed with SIGKILL and started again; the parent's subscriber
//! gets the new process's messages (sequence from 0 again) and the dead node's resources
//! are cleaned.

use aerobat_bus::{unique_prefix, Bus, BusConfig};
use aerobat_messages::{Header, Imu};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const CHILD_ENV: &str = "AEROBAT_BUS_TEST_CHILD_PREFIX";

/// Not a test of its own: the body of the child process (returns at once otherwise).
#[test]
fn child_publisher() {
    let Ok(prefix) = std::env::var(CHILD_ENV) else {
        return;
    };
    let mut cfg = BusConfig::new("child").with_prefix(prefix);
    cfg.handle_signals = false;
    let bus = Bus::new(cfg).unwrap();
    let p = bus.publisher::<Imu>().unwrap();
    for seq in 0.. {
        p.publish(&Imu {
            header: Header::new(std::process::id() as u64, seq),
            ..Default::default()
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn spawn(prefix: &str) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["child_publisher", "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, prefix)
        .stdout(Stdio::null())
        .spawn()
        .unwrap()
}

/// Wait for `n` messages from process `pid`; returns their sequence numbers.
fn receive_from(sub: &aerobat_bus::Subscriber<Imu>, pid: u32, n: usize) -> Vec<u64> {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut seqs = vec![];
    while seqs.len() < n {
        assert!(
            Instant::now() < deadline,
            "only {} messages from {pid}",
            seqs.len()
        );
        sub.wait(Duration::from_millis(200)).unwrap();
        sub.drain(|m| {
            if m.header.stamp_ns == pid as u64 {
                seqs.push(m.header.seq)
            }
        })
        .unwrap();
    }
    seqs
}

#[test]
fn a_killed_publisher_process_restarts_and_is_cleaned_up() {
    let prefix = unique_prefix("proc");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let bus = Bus::new(BusConfig::new("parent").with_prefix(prefix.clone())).unwrap();
    let sub = bus.subscriber::<Imu>().unwrap();

    let mut first = spawn(&prefix);
    let seqs = receive_from(&sub, first.id(), 20);
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "in order, no gaps: {seqs:?}"
    );
    first.kill().unwrap(); // SIGKILL: no cleanup by the child
    first.wait().unwrap(); // reaped, so it is dead to iceoryx2's checks too

    let mut second = spawn(&prefix);
    let seqs = receive_from(&sub, second.id(), 20);
    assert!(
        seqs[0] < 20,
        "the restarted publisher starts again near 0: {seqs:?}"
    );
    // The dead node is gone (cleaned by the restart's node creation or here).
    let _ = bus.cleanup_dead_nodes().unwrap();
    assert_eq!(bus.cleanup_dead_nodes().unwrap(), 0);
    assert_eq!(bus.alive_nodes().unwrap(), 2, "parent and the second child");
    second.kill().unwrap();
    second.wait().unwrap();
    assert!(bus.cleanup_dead_nodes().unwrap() <= 1);
    assert_eq!(bus.alive_nodes().unwrap(), 1);
}
