//! The attitude-level stream core: staleness on the receive clock, level descent, Land,
//! engagement only after a take-off, thrust maps and capabilities.

use aerobat_math::Quat;
use aerobat_messages::{
    AttitudeCommand, Header, ATTITUDE_MODE_FLY, ATTITUDE_MODE_IDLE, FAILSAFE_STALE_COMMAND,
};
use aerobat_nodes::autopilot::{
    AttitudeStream, Capabilities, SetpointKind, StackClock, StreamParams, ThrustMap,
};
use proptest::prelude::*;

const MS: u64 = 1_000_000;

fn params() -> StreamParams {
    StreamParams {
        mass: 0.58,
        gravity: 9.81,
        command_timeout_s: 0.05,
        descent_speed_mps: 0.3,
        land_after_s: 2.0,
    }
}

fn cmd(mode: u8, q: Quat, f: f64) -> AttitudeCommand {
    AttitudeCommand {
        header: Header::new(0, 0),
        q_d: q.to_array(),
        omega_d: [0.1, -0.2, 0.3],
        f_total: f,
        sigma: 1.0,
        held: 0,
        mode,
        pad: [0; 6],
    }
}

#[test]
fn a_stale_command_gives_level_descent_within_one_period_then_land() {
    // GIVEN a take-off (idle, then fly commands at 100 Hz, tilted and yawed 0.7 rad)
    let mut s = AttitudeStream::new(params()).unwrap();
    let tilted = Quat::from_euler(0.3, -0.2, 0.7);
    s.on_command(&cmd(ATTITUDE_MODE_IDLE, Quat::IDENTITY, 0.0), 0)
        .unwrap();
    let mut t = 0;
    for _ in 0..100 {
        t += 10 * MS;
        s.on_command(&cmd(ATTITUDE_MODE_FLY, tilted, 6.0), t).unwrap();
        let sp = s.update(t, None);
        assert_eq!(sp.kind, SetpointKind::Fly);
        assert_eq!(sp.f_total, 6.0);
        assert!(sp.engage);
    }
    let last = t;
    // WHEN the commands stop and the stream goes on at 100 Hz
    let mut first_stale = None;
    let mut first_land = None;
    for k in 1..=300 {
        let now = last + k * 10 * MS;
        let sp = s.update(now, Some(-0.1));
        if sp.kind != SetpointKind::Fly && first_stale.is_none() {
            first_stale = Some((now, sp));
        }
        if sp.kind == SetpointKind::Land && first_land.is_none() {
            first_land = Some(now);
        }
    }
    // THEN level descent starts at the first setpoint past the 50 ms timeout (within
    // one 10 ms period), level at the commanded yaw, descent thrust, then Land after 2 s
    let (at, sp) = first_stale.unwrap();
    assert!(
        at > last + 50 * MS && at <= last + 60 * MS,
        "stale at {} ms",
        (at - last) / MS
    );
    assert_eq!(sp.kind, SetpointKind::LevelDescent);
    assert_eq!(sp.failsafe, FAILSAFE_STALE_COMMAND);
    let (roll, pitch, yaw) = Quat::from_array(sp.q).to_euler();
    assert!(
        roll.abs() < 1e-12 && pitch.abs() < 1e-12,
        "roll {roll} pitch {pitch}"
    );
    assert!((yaw - 0.7).abs() < 1e-9, "yaw {yaw}");
    assert_eq!(sp.omega, [0.0; 3]);
    // v_z = -0.1 m/s, wanted -0.3: accelerate down at k * 0.2 = 0.6 m/s^2
    assert!((sp.f_total - 0.58 * (9.81 - 3.0 * 0.2)).abs() < 1e-9);
    let land = first_land.unwrap();
    assert!(land >= at + 2000 * MS && land <= at + 2010 * MS);
    assert!(
        !s.update(land + 10 * MS, None).engage,
        "no engagement once landing"
    );
}

#[test]
fn a_bridge_restarted_mid_flight_never_engages_by_itself() {
    // GIVEN a fresh stream that first sees fly commands (the bridge restarted in flight)
    let mut s = AttitudeStream::new(params()).unwrap();
    // WHEN fly commands keep coming
    for k in 0..50 {
        s.on_command(&cmd(ATTITUDE_MODE_FLY, Quat::IDENTITY, 5.7), k * 10 * MS)
            .unwrap();
        // THEN it streams them but never asks to engage
        let sp = s.update(k * 10 * MS, None);
        assert_eq!(sp.kind, SetpointKind::Fly);
        assert!(!sp.engage);
    }
    // AND after an idle command and fly again (a take-off) it does
    s.on_command(&cmd(ATTITUDE_MODE_IDLE, Quat::IDENTITY, 0.0), 600 * MS)
        .unwrap();
    s.on_command(&cmd(ATTITUDE_MODE_FLY, Quat::IDENTITY, 5.7), 610 * MS)
        .unwrap();
    assert!(s.update(610 * MS, None).engage);
    // AND once the autopilot took control away, not again until the next take-off
    s.release();
    s.on_command(&cmd(ATTITUDE_MODE_FLY, Quat::IDENTITY, 5.7), 620 * MS)
        .unwrap();
    assert!(!s.update(620 * MS, None).engage);
}

#[test]
fn invalid_commands_are_refused_and_the_previous_one_kept() {
    // GIVEN a flying stream
    let mut s = AttitudeStream::new(params()).unwrap();
    s.on_command(&cmd(ATTITUDE_MODE_FLY, Quat::IDENTITY, 5.0), 0)
        .unwrap();
    // WHEN commands with NaN thrust, a zero quaternion or a norm-2 quaternion come
    let mut nan = cmd(ATTITUDE_MODE_FLY, Quat::IDENTITY, f64::NAN);
    nan.f_total = f64::NAN;
    let mut zero = cmd(ATTITUDE_MODE_FLY, Quat::IDENTITY, 5.0);
    zero.q_d = [0.0; 4];
    let mut two = cmd(ATTITUDE_MODE_FLY, Quat::IDENTITY, 5.0);
    two.q_d = [2.0, 0.0, 0.0, 0.0];
    // THEN each is refused, counted, and the setpoint is the previous command's
    for c in [nan, zero, two] {
        assert!(s.on_command(&c, 5 * MS).is_err());
    }
    assert_eq!(s.rejected_count(), 3);
    let sp = s.update(5 * MS, None);
    assert_eq!(
        (sp.kind, sp.f_total, sp.q),
        (SetpointKind::Fly, 5.0, [1.0, 0.0, 0.0, 0.0])
    );
}

#[test]
fn a_thrust_map_that_is_not_monotonic_is_refused_naming_the_field() {
    let bad = ThrustMap {
        newtons: vec![0.0, 6.0, 5.0],
        normalised: vec![0.0, 0.5, 1.0],
        reversible: false,
    };
    let (field, why) = bad.validate("bridge.mavlink").unwrap_err();
    assert_eq!(field, "bridge.mavlink.thrust_map.newtons");
    assert!(why.contains("monotonic"), "{why}");
    let negative = ThrustMap {
        newtons: vec![-12.0, 12.0],
        normalised: vec![-1.0, 1.0],
        reversible: false,
    };
    let (field, _) = negative.validate("bridge.mavlink").unwrap_err();
    assert_eq!(field, "bridge.mavlink.thrust_map.normalised");
}

#[test]
fn a_negative_collective_mission_is_refused_on_a_backend_without_it() {
    let no = Capabilities {
        attitude_level: true,
        negative_collective: false,
        max_tilt_deg: 180.0,
        motors_follow_collective: false,
        motor_deadband: 0.0,
        stream_rate_hz: 100.0,
    };
    let why = no.check_mission("mavlink", true).unwrap_err();
    assert!(
        why.contains("negative collective") && why.contains("mavlink"),
        "{why}"
    );
    assert!(no.check_mission("mavlink", false).is_ok());
    let yes = Capabilities {
        negative_collective: true,
        ..no
    };
    assert!(yes.check_mission("mavlink", true).is_ok());
}

#[test]
fn betaflight_in_3d_mode_gives_a_negative_collective_within_its_angle_limit() {
    use aerobat_nodes::bridge::{BackendKind, BridgeConfig};
    // GIVEN the Betaflight backend with and without 3D mode, and a vehicle whose motors
    // reverse (variable pitch, f_min = -3 N) or do not (fixed pitch, 0.15 N)
    let mut cfg = BridgeConfig {
        backend: BackendKind::Betaflight,
        ..BridgeConfig::default()
    };
    let one_way = Capabilities::of(&cfg, -3.0);
    cfg.betaflight.profile.three_d = true;
    let three_d = Capabilities::of(&cfg, -3.0);
    let fixed = Capabilities::of(&cfg, 0.15);
    // THEN only 3D mode with reversing motors gives a negative collective
    assert!(!one_way.negative_collective && three_d.negative_collective && !fixed.negative_collective);
    assert!(three_d.check_mission("betaflight", true).is_ok());
    assert!(one_way.check_mission("betaflight", true).is_err());
    // AND either flies tilts up to ANGLE mode's angle limit only
    assert_eq!((one_way.max_tilt_deg, three_d.max_tilt_deg), (60.0, 60.0));
    // AND 3D mode's motor deadband is 25 us of the 500 us each way
    assert_eq!((one_way.motor_deadband, three_d.motor_deadband), (0.0, 0.05));
    // AND in 3D mode a motor against the collective's sign is refused, naming it
    let mixed = [(0.0, [1.0, 1.0, 1.0, 1.0]), (0.5, [-0.4, 0.3, -0.4, -0.4])];
    let why = three_d.check_motor_directions(&mixed, 0.0).unwrap_err();
    assert!(why.contains("motor 2") && why.contains("0.500 s"), "{why}");
    // AND all motors reversed together pass, as does anything without 3D mode
    let reversed = [(0.0, [-0.4, -0.3, -0.4, -0.4])];
    assert!(three_d.check_motor_directions(&reversed, 0.0).is_ok());
    assert!(one_way.check_motor_directions(&mixed, 0.0).is_ok());
}

proptest! {
    #[test]
    fn the_thrust_map_is_monotonic_within_its_range_and_inverts(
        a in -20.0f64..20.0, b in -20.0f64..20.0, rev in any::<bool>(),
    ) {
        let map = if rev {
            ThrustMap { newtons: vec![-12.0, -1.0, 0.0, 12.0], normalised: vec![-1.0, -0.2, 0.1, 1.0], reversible: true }
        } else {
            ThrustMap { newtons: vec![0.0, 2.0, 12.0], normalised: vec![0.0, 0.3, 1.0], reversible: false }
        };
        map.validate("m").unwrap();
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        let (ul, uh) = (map.normalise(lo), map.normalise(hi));
        prop_assert!(ul <= uh);
        let min = map.normalised[0];
        prop_assert!(ul >= min && uh <= 1.0);
        prop_assert!(rev || ul >= 0.0);
        let n0 = map.newtons[0];
        let n1 = *map.newtons.last().unwrap();
        if lo > n0 && lo < n1 {
            prop_assert!((map.newtons_of(ul) - lo).abs() < 1e-9);
        }
        prop_assert!(map.normalise(f64::NAN).is_finite());
    }
}

#[test]
fn the_stale_deadline_is_the_first_instant_the_command_is_no_longer_flown() {
    // GIVEN a take-off and a fly command received at 1 s
    let mut s = AttitudeStream::new(params()).unwrap();
    assert_eq!(s.stale_after_ns(), None);
    s.on_command(&cmd(ATTITUDE_MODE_IDLE, Quat::IDENTITY, 0.0), 0)
        .unwrap();
    let t = 1000 * MS;
    s.on_command(&cmd(ATTITUDE_MODE_FLY, Quat::IDENTITY, 6.0), t)
        .unwrap();
    // WHEN its stale deadline is asked
    let d = s.stale_after_ns().unwrap();
    // THEN it is command_timeout_s after the receipt, and `update` (a second reading of
    // the same rule) flies the command up to it and descends 1 ns later
    assert_eq!(d, t + 50 * MS);
    assert_eq!(s.update(d, None).kind, SetpointKind::Fly);
    assert_eq!(s.update(d + 1, None).kind, SetpointKind::LevelDescent);
}

proptest! {
    #[test]
    fn stack_clock_is_short_by_the_least_delay_of_its_windows(
        offset_ms in -1_000_000i64..1_000_000,
        delays_us in proptest::collection::vec(0u64..3_000, 50..400),
    ) {
        // GIVEN a stack clock a fixed offset from the local one, its stamps received
        // every 1 ms after delays of up to 3 ms, every 10th one after at most 20 us
        // (what the local process sees of a sim publishing to shared memory)
        let mut clock = StackClock::new(100 * MS);
        let truth = |local: u64| (local as i128 + offset_ms as i128 * MS as i128).max(0) as u64;
        let start = 2_000_000 * MS;
        let mut stamped = Vec::new();
        for (i, d) in delays_us.iter().enumerate() {
            let d = if i % 10 == 0 { d % 21 } else { *d } * 1000;
            let sent = start + i as u64 * MS;
            stamped.push((truth(sent), sent + d));
        }
        // receipt order is local-time order
        stamped.sort_by_key(|&(_, local)| local);
        for (i, &(stack, local)) in stamped.iter().enumerate() {
            clock.observe(stack, local);
            // WHEN read at the receipt time, once ten stamps are in
            if i >= 10 {
                let at = clock.at(local).unwrap() as i128;
                let err = at - truth(local) as i128;
                // THEN it is never ahead of the stack clock, and short by at most the
                // least delay of a window (20 us)
                prop_assert!(err <= 0, "{err} ns ahead");
                prop_assert!(err >= -20_000, "{err} ns behind");
            }
        }
    }
}

#[test]
fn stack_clock_follows_a_slower_stack_within_two_windows() {
    // GIVEN a stack clock that runs at half the local rate (a sim that fell behind),
    // stamps received without delay every 1 ms
    let mut clock = StackClock::new(100 * MS);
    assert_eq!(clock.at(5), None);
    let stack = |local: u64| local / 2;
    for local in (0..1_000).map(|i| 1_000 * MS + i * MS) {
        clock.observe(stack(local), local);
        // WHEN read at the newest receipt, a window and more after a start
        let at = clock.at(local).unwrap();
        // THEN it is never behind (the offset only shrinks) and ahead by at most the
        // drift over two windows (200 ms local: 100 ms of stack time)
        assert!(at >= stack(local));
        assert!(
            at - stack(local) <= 100 * MS + MS,
            "{} ms ahead",
            (at - stack(local)) / MS
        );
    }
}
