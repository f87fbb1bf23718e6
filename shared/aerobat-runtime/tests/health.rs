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

#[test]
fn the_service_loop_ends_on_a_failed_turn_with_the_error_and_an_error_health() {
    use aerobat_bus::{EventLoop, Wake};
    use aerobat_messages::{HEALTH_ERROR, HEALTH_OK};
    use aerobat_runtime::RuntimeError;
    // GIVEN a shell with a 1 ms timer whose third tick fails
    let bus = Bus::new(BusConfig::isolated("serve-error")).unwrap();
    let sub = bus.subscriber::<ServiceHealth>().unwrap();
    let mut health = Health::new(&bus, "planner").unwrap();
    health.set_status(HEALTH_OK);
    let waitset = bus.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    let tick = lp.every(std::time::Duration::from_millis(1)).unwrap();
    let mut ticks = 0;
    // WHEN it is served
    let result = aerobat_runtime::serve(
        &lp,
        &mut health,
        |h| h,
        |_, wake| {
            if wake == Wake::Tick(tick) {
                ticks += 1;
                if ticks == 3 {
                    return Err(RuntimeError::Other("the third tick".into()));
                }
            }
            Ok(())
        },
    );
    // THEN the loop stopped at that tick, returned its error, and the last health
    // published says the service ended in error
    assert_eq!(ticks, 3);
    assert!(
        matches!(&result, Err(RuntimeError::Other(w)) if w == "the third tick"),
        "{result:?}"
    );
    let mut last = None;
    sub.drain(|h| last = Some(*h)).unwrap();
    assert_eq!(last.expect("a health message").status, HEALTH_ERROR);
}

#[test]
fn a_polling_shell_runs_on_its_period_between_wake_ups_until_it_stops_polling() {
    use aerobat_bus::{Control, EventLoop, Wake};
    use aerobat_messages::HEALTH_STOPPING;
    use aerobat_runtime::{Health, Polling, RuntimeError};
    use std::time::Duration;
    struct Shell {
        health: Health,
        polling: bool,
        idle_calls: u32,
        ticks: u32,
    }
    // GIVEN a shell woken by a 100 ms timer that asks to poll every 1 ms at its first
    // tick, stops polling after 20 idle calls, and ends the loop at its third tick or
    // the first one after (when it is not polling)
    let bus = Bus::new(BusConfig::isolated("serve-polling")).unwrap();
    let sub = bus.subscriber::<ServiceHealth>().unwrap();
    let waitset = bus.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    let tick = lp.every(Duration::from_millis(100)).unwrap();
    let mut shell = Shell {
        health: Health::new(&bus, "bridge").unwrap(),
        polling: false,
        idle_calls: 0,
        ticks: 0,
    };
    let polling = Polling {
        period: |s: &Shell| s.polling.then_some(Duration::from_millis(1)),
        idle: |s: &mut Shell| {
            s.idle_calls += 1;
            s.polling = s.idle_calls < 20;
        },
    };
    // WHEN it is served
    let result = aerobat_runtime::serve_polling(
        &lp,
        &mut shell,
        |s| &mut s.health,
        polling,
        |s, wake| -> Result<Control, RuntimeError> {
            if wake != Wake::Tick(tick) {
                return Ok(Control::Continue);
            }
            s.ticks += 1;
            Ok(match s.ticks {
                1 => {
                    s.polling = true;
                    Control::Stop
                }
                n if n >= 3 && !s.polling => Control::Stop,
                _ => Control::Continue,
            })
        },
    );
    // THEN idle ran exactly the 20 times it polled, the loop went on after polling and
    // ended at a later tick with a clean stop
    assert!(result.is_ok(), "{result:?}");
    assert_eq!(shell.idle_calls, 20);
    assert!(shell.ticks >= 3 && !shell.polling);
    let mut last = None;
    sub.drain(|h| last = Some(*h)).unwrap();
    assert_eq!(last.expect("a health message").status, HEALTH_STOPPING);
}

#[test]
fn a_self_clocked_shell_runs_until_it_stops_or_fails_and_its_last_health_says_which() {
    use aerobat_bus::Control;
    use aerobat_messages::{HEALTH_ERROR, HEALTH_OK, HEALTH_STOPPING};
    use aerobat_runtime::RuntimeError;
    let bus = Bus::new(BusConfig::isolated("serve-clocked")).unwrap();
    let sub = bus.subscriber::<ServiceHealth>().unwrap();
    let last_status = || {
        let mut last = None;
        sub.drain(|h| last = Some(h.status)).unwrap();
        last.expect("a health message")
    };
    for fail in [false, true] {
        // GIVEN a shell that keeps its own time and ends at its fifth turn, by stopping or
        // by failing
        let mut health = Health::new(&bus, "sim").unwrap();
        health.set_status(HEALTH_OK);
        let mut turns = 0;
        // WHEN it is served
        let result = aerobat_runtime::serve_clocked(
            &bus,
            &mut health,
            |h| h,
            |_| {
                turns += 1;
                match turns {
                    5 if fail => Err(RuntimeError::Other("the fifth turn".into())),
                    5 => Ok(Control::Stop),
                    _ => Ok(Control::Continue),
                }
            },
        );
        // THEN it took exactly five turns, returned how it ended, and the last health
        // says so: stopping, or error
        assert_eq!(turns, 5);
        assert_eq!(result.is_err(), fail, "{result:?}");
        assert_eq!(last_status(), if fail { HEALTH_ERROR } else { HEALTH_STOPPING });
    }
}
