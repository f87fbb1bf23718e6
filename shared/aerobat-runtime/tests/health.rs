//! The health publisher's counters and stamp, read back over the bus by a subscriber
//! (the oracle: the counts and stamps the test fed it).

use aerobat_bus::{Bus, BusConfig};
use aerobat_messages::ServiceHealth;
use aerobat_runtime::Health;

fn published(bus: &Bus, health: &mut Health) -> ServiceHealth {
    let sub = bus.subscriber::<ServiceHealth>().unwrap();
    health.publish_now();
    let mut last = None;
    sub.drain(|h| last = Some(*h)).unwrap();
    last.expect("a health message")
}

#[test]
fn a_refused_input_is_counted_but_its_stamp_is_not_the_newest_input() {
    // GIVEN a service's health with two accepted inputs and one refused one stamped far
    // in the future (the NaN command of the live test is stamped u64::MAX / 2)
    let bus = Bus::new(BusConfig::isolated("health")).unwrap();
    let mut health = Health::new(&bus, "bridge").unwrap();
    health.received(1_000_000);
    health.received(2_000_000);
    health.received_refused();
    // WHEN it publishes
    let h = published(&bus, &mut health);
    // THEN all three are received, one rejected, and the stamp is the newest accepted
    assert_eq!((h.received, h.rejected), (3, 1));
    assert_eq!(h.header.stamp_ns, 2_000_000);
    assert!(h.last_input_age >= 0.0);
}
