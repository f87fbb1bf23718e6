//! The bridge node: the inner loop (Eqs. 14, 21-22, mixer Eq. 4) and the failsafes,
//! against hand-computed oracles.

use aerobat_math::Quat;
use aerobat_messages::*;
use aerobat_nodes::bridge::{
    BridgeConfig, BridgeNode, Phase, DESCENT_GAIN_PER_S, OPEN_LOOP_DESCENT_ACCEL_MPS2,
};
use aerobat_vehicle::VehicleConfig;
use proptest::prelude::*;

const MS: u64 = 1_000_000;

fn vehicle(fixed: bool) -> VehicleConfig {
    let name = if fixed {
        "acl-fixed-pitch"
    } else {
        "acl-variable-pitch"
    };
    let path = format!("{}/../../config/vehicles/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    VehicleConfig::load(path).expect("shipped vehicle loads")
}

fn node(fixed: bool, cfg: &BridgeConfig) -> (BridgeNode, VehicleConfig) {
    let v = vehicle(fixed);
    (BridgeNode::new(&v, cfg, 10).expect("valid bridge"), v)
}

fn command(stamp_ns: u64, q: Quat, f_total: f64, mode: u8) -> AttitudeCommand {
    AttitudeCommand {
        header: Header::new(stamp_ns, 0),
        q_d: q.to_array(),
        omega_d: [0.0; 3],
        f_total,
        sigma: 1.0,
        held: 0,
        mode,
        pad: [0; 6],
    }
}

fn estimate(stamp_ns: u64, q: Quat, pos: [f64; 3], vel: [f64; 3]) -> StateEstimate {
    StateEstimate {
        header: Header::new(stamp_ns, 0),
        pos,
        vel,
        q: q.to_array(),
        status: ESTIMATE_OK,
        time_since_mocap: 0.0,
        ..StateEstimate::default()
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn hover_command_on_its_own_attitude_gives_four_equal_thrusts() {
    for fixed in [false, true] {
        // GIVEN a bridge, a fresh fly command equal to the estimate's (yawed) attitude,
        // zero rates and f_total = m g
        let (mut b, v) = node(fixed, &BridgeConfig::default());
        let m_g = v.vehicle.mass * v.vehicle.gravity;
        let q = Quat::from_euler(0.0, 0.0, 0.7);
        b.on_attitude_command(&command(0, q, m_g, ATTITUDE_MODE_FLY))
            .unwrap();
        // WHEN the estimate arrives
        let out = b.on_estimate(&estimate(0, q, [0.0, 0.0, 1.0], [0.0; 3]));
        // THEN Eq. 4 inverted by hand with zero moments: f_i = m g / 4 each, armed, no
        // failsafe, stamped like the estimate, first sequence number
        for f in out.thrust {
            assert!(close(f, m_g / 4.0, 1e-12), "{:?}", out.thrust);
        }
        assert_eq!((out.armed, out.failsafe, out.saturated), (1, FAILSAFE_NONE, 0));
        assert_eq!((out.header.stamp_ns, out.header.seq), (0, 0));
        let out2 = b.on_estimate(&estimate(MS, q, [0.0, 0.0, 1.0], [0.0; 3]));
        assert_eq!((out2.header.stamp_ns, out2.header.seq), (MS, 1));
    }
}

#[test]
fn a_roll_rate_gives_the_damping_moment_of_eq22_through_motors_1_and_3() {
    // GIVEN the hover command on its own attitude, but a roll rate of 0.5 rad/s
    let (mut b, v) = node(false, &BridgeConfig::default());
    let (m, g, d) = (v.vehicle.mass, v.vehicle.gravity, v.vehicle.arm);
    let kd = v.control.attitude.kd[0];
    b.on_attitude_command(&command(0, Quat::IDENTITY, m * g, ATTITUDE_MODE_FLY))
        .unwrap();
    let mut e = estimate(0, Quat::IDENTITY, [0.0, 0.0, 1.0], [0.0; 3]);
    e.omega = [0.5, 0.0, 0.0];
    // WHEN the bridge steps
    let out = b.on_estimate(&e);
    // THEN M_x = -K_d,x 0.5 (Eq. 22) and Eq. 4 by hand: f1 - f3 = M_x / d, f1 + f3 =
    // f2 + f4 = m g / 2
    let mx = -kd * 0.5;
    let [f1, f2, f3, f4] = out.thrust;
    assert!(close(f1, m * g / 4.0 + mx / (2.0 * d), 1e-12), "{:?}", out.thrust);
    assert!(close(f3, m * g / 4.0 - mx / (2.0 * d), 1e-12));
    assert!(close(f2, m * g / 4.0, 1e-12) && close(f4, m * g / 4.0, 1e-12));
}

#[test]
fn stale_command_levels_and_descends_then_lands_then_recovers() {
    let cfg = BridgeConfig::default();
    let (mut b, v) = node(false, &cfg);
    let (m, g) = (v.vehicle.mass, v.vehicle.gravity);
    let kp = v.control.attitude.kp[0];
    let d = v.vehicle.arm;
    // GIVEN a vehicle flying a command stamped 0, rolled by 0.1 rad at 1 m height
    let roll = 0.1;
    let q = Quat::from_euler(roll, 0.0, 0.3);
    b.on_attitude_command(&command(0, q, m * g, ATTITUDE_MODE_FLY))
        .unwrap();
    assert_eq!(
        b.on_estimate(&estimate(0, q, [0.0, 0.0, 1.0], [0.0; 3])).failsafe,
        0
    );
    // a command exactly as old as the larger of command_timeout_s and ride_through_s
    // is still flown (a ride-through: no failsafe)
    let t_edge = s_to_ns(cfg.command_timeout_s.max(cfg.ride_through_s));
    assert_eq!(
        b.on_estimate(&estimate(t_edge, q, [0.0, 0.0, 1.0], [0.0; 3]))
            .failsafe,
        0
    );

    // WHEN the estimates go on past that without a new command
    for (k, vz) in [(0u64, 0.0), (1, -0.3), (2, -0.5)] {
        let t = t_edge + (k + 1) * MS;
        let out = b.on_estimate(&estimate(t, q, [0.0, 0.0, 1.0], [0.0, 0.0, vz]));
        // THEN: stale-command failsafe, armed
        assert_eq!((out.failsafe, out.armed), (FAILSAFE_STALE_COMMAND, 1));
        // the collective thrust follows f = m (g + k (-v_d - v_z)) / cos(tilt)
        let a = g + DESCENT_GAIN_PER_S * (-cfg.descent_speed_mps - vz);
        let f_law = m * a / roll.cos();
        let sum: f64 = out.thrust.iter().sum();
        assert!(close(sum, f_law, 1e-9), "vz {vz}: {sum} vs {f_law}");
        // and the attitude goes to level (yaw kept): the roll error 0.1 rad gives
        // |M_x| = K_p sin(0.1) / 2 against the roll (f1 < f3, motor 1 on +y), no pitch
        // or yaw moment
        let [f1, f2, f3, f4] = out.thrust;
        let mx = d * (f1 - f3);
        assert!(close(mx, -kp * roll.sin() / 2.0, 1e-9), "M_x {mx}");
        assert!(close(f2, f4, 1e-9));
    }
    assert_eq!(b.failsafe_count(), 1);

    // WHEN the estimate is below landed_height_m and slow
    let t = 200 * MS;
    let out = b.on_estimate(&estimate(t, q, [0.0, 0.0, 0.02], [0.0, 0.0, -0.05]));
    // THEN landed: idle thrusts, disarmed
    assert_eq!((out.failsafe, out.armed), (FAILSAFE_LANDED, 0));
    assert_eq!(out.thrust, [0.0; 4]);
    assert_eq!(b.phase(), Phase::Landed);
    // and it stays landed while the command is stale, even if the estimate says higher
    let out = b.on_estimate(&estimate(t + MS, q, [0.0, 0.0, 0.5], [0.0; 3]));
    assert_eq!((out.failsafe, out.armed), (FAILSAFE_LANDED, 0));

    // WHEN a fresh fly command arrives again (the controller is back)
    let t = 300 * MS;
    b.on_attitude_command(&command(t, q, m * g, ATTITUDE_MODE_FLY))
        .unwrap();
    let out = b.on_estimate(&estimate(t, q, [0.0, 0.0, 0.5], [0.0; 3]));
    // THEN normal flight: armed, no failsafe, hover thrusts on its own attitude
    assert_eq!((out.failsafe, out.armed), (FAILSAFE_NONE, 1));
    for f in out.thrust {
        assert!(close(f, m * g / 4.0, 1e-12));
    }
    assert_eq!(b.failsafe_count(), 1);
}

/// A rolling command: attitude `roll` about body x from `q0`, rates `omega` (rad/s)
/// about x, thrust `f` (N).
fn rolling(stamp: u64, q0: Quat, roll: f64, omega: f64, f: f64) -> AttitudeCommand {
    AttitudeCommand {
        q_d: (q0 * Quat::from_euler(roll, 0.0, 0.0)).to_array(),
        omega_d: [omega, 0.0, 0.0],
        ..command(stamp, q0, f, ATTITUDE_MODE_FLY)
    }
}

#[test]
fn a_command_that_stops_coming_is_flown_on_as_the_controller_would_have_sent_it() {
    // GIVEN two bridges flying a roll that speeds up at a steady alpha (as in a flip),
    // commands every 10 ms, the thrust falling at a steady rate
    let cfg = BridgeConfig::default();
    let (mut a, v) = node(false, &cfg);
    let (mut b, _) = node(false, &cfg);
    let m_g = v.vehicle.mass * v.vehicle.gravity;
    let (w0, alpha, f_dot) = (2.0, 30.0, -8.0);
    // the exact kinematics, integrated in 1 us steps (an independent second method):
    // roll angle and rate t s after the first command
    let roll_at = |t: f64| {
        let n = (t * 1e6).round() as u64;
        (0..n).fold(0.0, |th, i| th + (w0 + alpha * (i as f64 + 0.5) * 1e-6) * 1e-6)
    };
    let cmd_at = |stamp: u64| {
        let t = ns_to_s(stamp);
        rolling(stamp, Quat::IDENTITY, roll_at(t), w0 + alpha * t, m_g + f_dot * t)
    };
    let est = |stamp: u64| {
        let q = Quat::from_euler(roll_at(ns_to_s(stamp)), 0.0, 0.0);
        StateEstimate {
            omega: [w0 + alpha * ns_to_s(stamp), 0.0, 0.0],
            ..estimate(stamp, q, [0.0, 0.0, 2.0], [0.0; 3])
        }
    };
    for t in (0..=10).map(|k| k * MS) {
        if t % (10 * MS) == 0 {
            a.on_attitude_command(&cmd_at(t)).unwrap();
            b.on_attitude_command(&cmd_at(t)).unwrap();
        }
        assert_eq!(a.on_estimate(&est(t)), b.on_estimate(&est(t)));
    }
    // WHEN a's controller stops after the command at 10 ms while b's goes on with the
    // exact command every millisecond after the next one was due (21 ms on)
    let mut worst: f64 = 0.0;
    let last = (cfg.ride_through_s * 1000.0).round() as u64 + 10;
    for t in (11..=last).map(|k| k * MS) {
        if t > 20 * MS {
            b.on_attitude_command(&cmd_at(t)).unwrap();
        }
        let (oa, ob) = (a.on_estimate(&est(t)), b.on_estimate(&est(t)));
        // THEN a flies on without a failsafe, giving b's motor thrusts
        assert_eq!(oa.failsafe, FAILSAFE_NONE, "at {} ms", t / MS);
        for (fa, fb) in oa.thrust.iter().zip(ob.thrust) {
            worst = worst.max((fa - fb).abs());
        }
    }
    assert!(worst < 1e-6, "thrusts differ by {worst} N");
    // AND once it is older than the ride-through it is stale: level descent
    let t = s_to_ns(cfg.ride_through_s) + 11 * MS;
    assert_eq!(a.on_estimate(&est(t)).failsafe, FAILSAFE_STALE_COMMAND);
}

#[test]
fn stale_command_in_the_air_recovers_without_landing() {
    // GIVEN a stale-command descent in progress
    let (mut b, v) = node(true, &BridgeConfig::default());
    let m_g = v.vehicle.mass * v.vehicle.gravity;
    b.on_attitude_command(&command(0, Quat::IDENTITY, m_g, ATTITUDE_MODE_FLY))
        .unwrap();
    b.on_estimate(&estimate(0, Quat::IDENTITY, [0.0, 0.0, 2.0], [0.0; 3]));
    let out = b.on_estimate(&estimate(200 * MS, Quat::IDENTITY, [0.0, 0.0, 2.0], [0.0; 3]));
    assert_eq!(out.failsafe, FAILSAFE_STALE_COMMAND);
    // WHEN the controller publishes again
    b.on_attitude_command(&command(210 * MS, Quat::IDENTITY, m_g, ATTITUDE_MODE_FLY))
        .unwrap();
    let out = b.on_estimate(&estimate(210 * MS, Quat::IDENTITY, [0.0, 0.0, 1.9], [0.0; 3]));
    // THEN back on track
    assert_eq!((out.failsafe, out.armed), (FAILSAFE_NONE, 1));
    for f in out.thrust {
        assert!(close(f, m_g / 4.0, 1e-12));
    }
}

#[test]
fn missing_command_on_the_ground_idles_without_failsafe() {
    // GIVEN a fresh bridge (never flown) WHEN estimates arrive without any command
    let (mut b, v) = node(true, &BridgeConfig::default());
    let out = b.on_estimate(&estimate(5 * MS, Quat::IDENTITY, [0.0; 3], [0.0; 3]));
    // THEN idle at f_min (fixed pitch: 0 N clamped is f_min), disarmed, no failsafe
    assert_eq!(out.thrust, [v.vehicle.actuator.f_min; 4]);
    assert_eq!((out.armed, out.failsafe), (0, FAILSAFE_NONE));
    assert_eq!(b.failsafe_count(), 0);
}

#[test]
fn idle_mode_idles_the_motors_and_disarms() {
    for fixed in [false, true] {
        // GIVEN a vehicle flying, then a fresh idle command
        let (mut b, v) = node(fixed, &BridgeConfig::default());
        let a = &v.vehicle.actuator;
        let idle = 0.0f64.clamp(a.f_min, a.f_max);
        let m_g = v.vehicle.mass * v.vehicle.gravity;
        b.on_attitude_command(&command(0, Quat::IDENTITY, m_g, ATTITUDE_MODE_FLY))
            .unwrap();
        assert_eq!(
            b.on_estimate(&estimate(0, Quat::IDENTITY, [0.0; 3], [0.0; 3]))
                .armed,
            1
        );
        b.on_attitude_command(&command(10 * MS, Quat::IDENTITY, 0.0, ATTITUDE_MODE_IDLE))
            .unwrap();
        // WHEN the estimate arrives
        let out = b.on_estimate(&estimate(10 * MS, Quat::IDENTITY, [0.0; 3], [0.0; 3]));
        // THEN idle thrust (0 N for variable pitch, f_min = 0.15 N for fixed pitch),
        // disarmed, no failsafe
        assert_eq!(out.thrust, [idle; 4]);
        if fixed {
            assert_eq!(idle, a.f_min);
        }
        assert_eq!((out.armed, out.failsafe), (0, FAILSAFE_NONE));
        // and a stale idle command later is no failsafe either (not flying)
        let out = b.on_estimate(&estimate(500 * MS, Quat::IDENTITY, [0.0; 3], [0.0; 3]));
        assert_eq!((out.armed, out.failsafe), (0, FAILSAFE_NONE));
    }
}

#[test]
fn nan_command_is_refused_and_the_previous_one_flown() {
    // GIVEN a bridge flying a hover command
    let (mut b, v) = node(false, &BridgeConfig::default());
    let m_g = v.vehicle.mass * v.vehicle.gravity;
    b.on_attitude_command(&command(0, Quat::IDENTITY, m_g, ATTITUDE_MODE_FLY))
        .unwrap();
    // WHEN commands with NaN thrust, an infinite rate and a non-unit quaternion arrive
    let mut bad = vec![command(MS, Quat::IDENTITY, f64::NAN, ATTITUDE_MODE_FLY)];
    let mut c = command(MS, Quat::IDENTITY, m_g, ATTITUDE_MODE_FLY);
    c.omega_d[1] = f64::INFINITY;
    bad.push(c);
    bad.push(command(MS, Quat::new(0.9, 0.0, 0.0, 0.0), m_g, ATTITUDE_MODE_FLY));
    for c in &bad {
        // THEN each is refused and counted
        assert!(b.on_attitude_command(c).is_err());
    }
    assert_eq!(b.rejected_count(), 3);
    // and the output is the previous command's: finite, m g / 4 each
    let out = b.on_estimate(&estimate(MS, Quat::IDENTITY, [0.0, 0.0, 1.0], [0.0; 3]));
    for f in out.thrust {
        assert!(f.is_finite() && close(f, m_g / 4.0, 1e-12));
    }
    assert_eq!(out.failsafe, FAILSAFE_NONE);
}

#[test]
fn needs_command_only_on_outer_steps_until_it_arrives() {
    // GIVEN a bridge with a 10 ms controller period
    let (mut b, _) = node(false, &BridgeConfig::default());
    // THEN the outer steps 0 and 10 ms need their command, 11 ms does not
    assert!(b.needs_command(0));
    assert!(b.needs_command(10 * MS));
    assert!(!b.needs_command(11 * MS));
    // WHEN the command stamped 10 ms arrives THEN 10 ms no longer needs it, 20 ms does
    b.on_attitude_command(&command(10 * MS, Quat::IDENTITY, 5.0, ATTITUDE_MODE_FLY))
        .unwrap();
    assert!(!b.needs_command(10 * MS));
    assert!(b.needs_command(20 * MS));
}

#[test]
fn bad_estimate_while_flying_descends_open_loop_then_disarms() {
    // GIVEN a vehicle flying and disarm_after_s = 1 s
    let cfg = BridgeConfig {
        disarm_after_s: 1.0,
        ..BridgeConfig::default()
    };
    let (mut b, v) = node(false, &cfg);
    let (m, g) = (v.vehicle.mass, v.vehicle.gravity);
    b.on_attitude_command(&command(0, Quat::IDENTITY, m * g, ATTITUDE_MODE_FLY))
        .unwrap();
    b.on_estimate(&estimate(0, Quat::IDENTITY, [0.0, 0.0, 1.0], [0.0; 3]));
    // WHEN the estimator reports a diverged filter from 1 ms on (the command is fresh)
    let t0 = MS;
    for k in 0..5u64 {
        b.on_attitude_command(&command(t0 + k * MS, Quat::IDENTITY, m * g, ATTITUDE_MODE_FLY))
            .unwrap();
        let mut e = estimate(t0 + k * MS, Quat::IDENTITY, [0.0, 0.0, 1.0], [0.0; 3]);
        e.status = ESTIMATE_DIVERGED;
        let out = b.on_estimate(&e);
        // THEN bad-estimate failsafe: equal thrusts m (g - a_d) / 4, armed
        assert_eq!((out.failsafe, out.armed), (FAILSAFE_BAD_ESTIMATE, 1));
        for f in out.thrust {
            assert!(close(f, m * (g - OPEN_LOOP_DESCENT_ACCEL_MPS2) / 4.0, 1e-12));
        }
    }
    // WHEN the bad estimates last disarm_after_s THEN disarmed, idle
    let mut e = estimate(t0 + s_to_ns(1.0), Quat::IDENTITY, [0.0, 0.0, 0.3], [0.0; 3]);
    e.status = ESTIMATE_UNINITIALISED;
    let out = b.on_estimate(&e);
    assert_eq!(
        (out.failsafe, out.armed, out.thrust),
        (FAILSAFE_BAD_ESTIMATE, 0, [0.0; 4])
    );
    assert_eq!(b.failsafe_count(), 1);
}

#[test]
fn estimate_timeout_gives_open_loop_thrusts_then_disarms() {
    for fixed in [false, true] {
        // GIVEN a vehicle flying at t = 0 and disarm_after_s = 2 s
        let cfg = BridgeConfig {
            disarm_after_s: 2.0,
            ..BridgeConfig::default()
        };
        let (mut b, v) = node(fixed, &cfg);
        let (m, g) = (v.vehicle.mass, v.vehicle.gravity);
        b.on_attitude_command(&command(0, Quat::IDENTITY, m * g, ATTITUDE_MODE_FLY))
            .unwrap();
        b.on_estimate(&estimate(0, Quat::IDENTITY, [0.0, 0.0, 1.0], [0.0; 3]));
        // WHEN no estimate arrives and the deadline fires every 20 ms from 20 ms on
        let t0 = 20 * MS;
        let mut k = 0u64;
        loop {
            let now = t0 + k * 20 * MS;
            let out = b.on_estimate_timeout(now);
            assert_eq!(out.header.stamp_ns, now);
            if now - t0 < s_to_ns(2.0) {
                // THEN open loop: m (g - a_d) / 4 on each motor, armed, bad estimate
                assert_eq!((out.failsafe, out.armed), (FAILSAFE_BAD_ESTIMATE, 1));
                for f in out.thrust {
                    assert!(close(f, m * (g - OPEN_LOOP_DESCENT_ACCEL_MPS2) / 4.0, 1e-12));
                }
            } else {
                // THEN after disarm_after_s: disarmed at idle thrust
                let a = &v.vehicle.actuator;
                assert_eq!(out.armed, 0);
                assert_eq!(out.thrust, [0.0f64.clamp(a.f_min, a.f_max); 4]);
                break;
            }
            k += 1;
        }
        assert_eq!(k, 100, "disarmed exactly after 2 s of 20 ms deadlines");
    }
}

#[test]
fn estimate_timeout_on_the_ground_stays_idle() {
    // GIVEN a bridge that never flew WHEN the estimate deadline fires
    let (mut b, _) = node(false, &BridgeConfig::default());
    let out = b.on_estimate_timeout(123 * MS);
    // THEN idle, disarmed, no failsafe, stamped now
    assert_eq!(
        (out.armed, out.failsafe, out.thrust),
        (0, FAILSAFE_NONE, [0.0; 4])
    );
    assert_eq!(out.header.stamp_ns, 123 * MS);
}

#[test]
fn restored_state_continues_like_the_original() {
    // GIVEN a bridge in the middle of a stale-command descent, and a second bridge
    // restored from its saved state
    let (mut a, v) = node(false, &BridgeConfig::default());
    let m_g = v.vehicle.mass * v.vehicle.gravity;
    a.on_attitude_command(&command(0, Quat::IDENTITY, m_g, ATTITUDE_MODE_FLY))
        .unwrap();
    for k in 0..80 {
        a.on_estimate(&estimate(
            k * MS,
            Quat::IDENTITY,
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -0.2],
        ));
    }
    let (mut b, _) = node(false, &BridgeConfig::default());
    b.restore(&a.state()).unwrap();
    // WHEN both get the same inputs THEN they give the same outputs (the original is the
    // oracle), including the sequence numbers
    for k in 80..90 {
        let e = estimate(
            k * MS,
            Quat::from_euler(0.05, 0.0, 0.0),
            [0.0, 0.0, 0.8],
            [0.0; 3],
        );
        assert_eq!(a.on_estimate(&e), b.on_estimate(&e));
    }
    assert_eq!(a.failsafe_count(), b.failsafe_count());
}

#[test]
fn construction_refuses_a_bad_config() {
    // GIVEN an invalid command timeout or a zero controller period THEN refused, naming it
    let v = vehicle(false);
    let cfg = BridgeConfig {
        command_timeout_s: f64::NAN,
        ..BridgeConfig::default()
    };
    let e = BridgeNode::new(&v, &cfg, 10).unwrap_err();
    assert!(e.to_string().contains("bridge.command_timeout_s"), "{e}");
    let e = BridgeNode::new(&v, &BridgeConfig::default(), 0).unwrap_err();
    assert!(e.to_string().contains("controller.period_ms"), "{e}");
}

// ---------------------------------------------------------------------------------------
// Property test: whatever arrives, every output is finite and within the bounds.

fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -3.0f64..3.0,
        2 => -1e6f64..1e6,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e300),
        1 => Just(0.0),
    ]
}

#[derive(Clone, Debug)]
enum Input {
    Command {
        dt_ms: u64,
        q: [f64; 4],
        omega: [f64; 3],
        f: f64,
        sigma: f64,
        mode: u8,
    },
    Estimate {
        dt_ms: u64,
        q: [f64; 4],
        pos: [f64; 3],
        vel: [f64; 3],
        omega: [f64; 3],
        status: u8,
    },
    Timeout {
        dt_ms: u64,
    },
}

fn quat_strategy() -> impl Strategy<Value = [f64; 4]> {
    prop_oneof![
        3 => (-3.2f64..3.2, -1.6f64..1.6, -3.2f64..3.2)
            .prop_map(|(r, p, y)| Quat::from_euler(r, p, y).to_array()),
        1 => prop::array::uniform4(wild()),
    ]
}

fn input() -> impl Strategy<Value = Input> {
    prop_oneof![
        3 => (0u64..60, quat_strategy(), prop::array::uniform3(wild()), wild(),
              prop_oneof![Just(1.0), Just(-1.0), wild()], 0u8..3)
            .prop_map(|(dt_ms, q, omega, f, sigma, mode)| Input::Command { dt_ms, q, omega, f, sigma, mode }),
        6 => (0u64..30, quat_strategy(), prop::array::uniform3(wild()),
              prop::array::uniform3(wild()), prop::array::uniform3(wild()), 0u8..5)
            .prop_map(|(dt_ms, q, pos, vel, omega, status)| Input::Estimate { dt_ms, q, pos, vel, omega, status }),
        1 => (0u64..3000).prop_map(|dt_ms| Input::Timeout { dt_ms }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]
    #[test]
    fn every_output_is_finite_and_within_the_motor_bounds(
        inputs in prop::collection::vec(input(), 1..120),
        fixed in any::<bool>(),
    ) {
        // GIVEN either vehicle
        let (mut b, v) = node(fixed, &BridgeConfig { disarm_after_s: 1.0, ..BridgeConfig::default() });
        let (lo, hi) = (v.vehicle.actuator.f_min, v.vehicle.actuator.f_max);
        let mut t = 0u64;
        let mut seq = 0u64;
        // WHEN any sequence of (possibly NaN or infinite) commands, estimates and
        // timeouts arrives
        for i in inputs {
            let out = match i {
                Input::Command { dt_ms, q, omega, f, sigma, mode } => {
                    t += dt_ms * MS;
                    let c = AttitudeCommand {
                        header: Header::new(t, 0), q_d: q, omega_d: omega, f_total: f,
                        sigma, held: 0, mode, pad: [0; 6],
                    };
                    let _ = b.on_attitude_command(&c);
                    continue;
                }
                Input::Estimate { dt_ms, q, pos, vel, omega, status } => {
                    t += dt_ms * MS;
                    let e = StateEstimate {
                        header: Header::new(t, 0), q, pos, vel, omega, status,
                        time_since_mocap: 0.0, ..StateEstimate::default()
                    };
                    b.on_estimate(&e)
                }
                Input::Timeout { dt_ms } => {
                    t += dt_ms * MS;
                    b.on_estimate_timeout(t)
                }
            };
            // THEN every thrust is finite and within [f_min, f_max], the message is
            // valid, and the sequence counts up from 0
            for f in out.thrust {
                prop_assert!(f.is_finite() && f >= lo && f <= hi, "thrust {f} outside [{lo}, {hi}]");
            }
            prop_assert!(out.validate().is_ok(), "{:?}", out.validate());
            prop_assert_eq!(out.header.seq, seq);
            prop_assert_eq!(out.header.stamp_ns, t);
            seq += 1;
        }
    }
}
