//! Failsafes that reach the motors: the sim's motor-link timeout, and the bridge's
//! no-estimate failsafe on the IMU closed around the simulated plant (an inverted vehicle
//! is rolled upright within the bounds, then lands).

use aerobat_convert::prelude::*;
use aerobat_math::{Quat, Vec3};
use aerobat_messages::*;
use aerobat_model::PlantState;
use aerobat_nodes::bridge::{BridgeConfig, BridgeNode, Phase};
use aerobat_nodes::sim::{SimConfig, SimNode};
use aerobat_nodes::{answer, Node, STEP_NS};
use aerobat_vehicle::VehicleConfig;
use std::f64::consts::PI;

const MS: u64 = 1_000_000;

fn vehicle(name: &str) -> VehicleConfig {
    let path = format!("{}/../../config/vehicles/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    VehicleConfig::load(path).expect("shipped vehicle loads")
}

fn cmd(t_ns: u64, thrust: [f64; 4]) -> MotorCommand {
    MotorCommand {
        header: Header::new(t_ns, 0),
        thrust,
        armed: 1,
        saturated: 0,
        failsafe: FAILSAFE_NONE,
        pad: [0; 5],
    }
}

#[test]
fn the_motor_link_holds_the_last_command_for_its_timeout_then_idles() {
    for (name, idle) in [("acl-variable-pitch", 0.0), ("acl-fixed-pitch", 0.15)] {
        // GIVEN a sim (motor link timeout 0.3 s, the default) on a 2 N command from step 0
        let v = vehicle(name);
        let cfg = SimConfig::default();
        assert_eq!(cfg.motor_link_timeout_s, 0.3);
        let mut sim = SimNode::new(&v, &cfg, [0.0, 0.0], 0.0, 1).unwrap();
        let _ = sim.outputs();
        sim.step(Some(&cmd(0, [2.0; 4]))).unwrap();
        // WHEN no command follows
        for k in 1..=300u64 {
            let _ = sim.outputs();
            sim.step(None).unwrap();
            // THEN it is held up to 300 ms after it was accepted (step 0)
            assert_eq!(sim.command(), [2.0; 4], "step {k}");
            assert!(!sim.link_lost());
        }
        // and one step later the motors are at idle: 0 N, or f_min for fixed pitch
        let _ = sim.outputs();
        sim.step(None).unwrap();
        assert!(sim.link_lost());
        assert_eq!(sim.command(), [idle; 4], "{name}");
        assert_eq!(sim.link_losses(), 1);
        // WHEN a command arrives again THEN it is applied at once
        let t = sim.time_ns();
        let _ = sim.outputs();
        sim.step(Some(&cmd(t, [1.0; 4]))).unwrap();
        assert_eq!((sim.command(), sim.link_lost()), ([1.0; 4], false));
    }
}

#[test]
fn a_resumed_world_holds_the_truths_thrust_for_the_timeout_only() {
    // GIVEN a sim resumed from a truth hovering at 1 m on 1.4 N per motor
    let v = vehicle("acl-variable-pitch");
    let cfg = SimConfig {
        motor_link_timeout_s: 0.05,
        ..SimConfig::default()
    };
    let mut sim = SimNode::new(&v, &cfg, [0.0, 0.0], 0.0, 1).unwrap();
    let state = PlantState {
        t: 0.0,
        pos: Vec3::new(0.0, 0.0, 1.0),
        vel: Vec3::zeros(),
        q: Quat::IDENTITY,
        omega: Vec3::zeros(),
        thrust: [1.4; 4],
    };
    sim.resume_from(&SimTruth::from_plant(Header::new(1000 * MS, 0), &state, false))
        .unwrap();
    // WHEN no motor command ever comes
    for _ in 0..=50 {
        let _ = sim.outputs();
        sim.step(None).unwrap();
        assert_eq!(sim.command(), [1.4; 4]);
    }
    let _ = sim.outputs();
    sim.step(None).unwrap();
    // THEN after 50 ms the motors idle
    assert_eq!((sim.command(), sim.link_lost()), ([0.0; 4], true));
}

/// A sim resumed mid-air at `z` with attitude `q` on the thrusts `thrust`, and a bridge
/// flying it (its newest estimate and a fresh fly command at the truth's stamp).
fn in_the_air(v: &VehicleConfig, z: f64, q: Quat, sigma: f64) -> (SimNode, BridgeNode, u64) {
    let (m, g) = (v.vehicle.mass, v.vehicle.gravity);
    let f = sigma * m * g;
    let mut sim = SimNode::new(v, &SimConfig::default(), [0.0, 0.0], 0.0, 7).unwrap();
    let t0 = 2000 * MS;
    let state = PlantState {
        t: 0.0,
        pos: Vec3::new(0.0, 0.0, z),
        vel: Vec3::zeros(),
        q,
        omega: Vec3::zeros(),
        thrust: [f / 4.0; 4],
    };
    sim.resume_from(&SimTruth::from_plant(Header::new(t0, 0), &state, false))
        .unwrap();
    let mut b = BridgeNode::new(v, &BridgeConfig::default(), 10).unwrap();
    let fly = AttitudeCommand {
        header: Header::new(t0, 0),
        q_d: q.to_array(),
        omega_d: [0.0; 3],
        f_total: f,
        sigma,
        held: 0,
        mode: ATTITUDE_MODE_FLY,
        pad: [0; 6],
    };
    b.on_message((&fly).into(), &mut |_| {}).unwrap();
    let e = StateEstimate {
        header: Header::new(t0, 0),
        pos: [0.0, 0.0, z],
        q: q.to_array(),
        status: ESTIMATE_OK,
        ..StateEstimate::default()
    };
    let out: MotorCommand = answer(&mut b, (&e).into()).unwrap().expect("a command");
    assert_eq!((out.armed, out.failsafe), (1, FAILSAFE_NONE));
    sim.poll(&mut |_| {});
    sim.on_message((&out).into(), &mut |_| {}).unwrap();
    (sim, b, t0)
}

struct Outcome {
    first_failsafe_ns: Option<u64>,
    upright_after_s: Option<f64>,
    /// Lowest height in the first second (the recovery), m.
    min_z: f64,
    landed_after_s: f64,
}

/// The estimator is gone: every IMU sample goes to the bridge (wired as the stack does,
/// through `Node`) and each motor command it makes is applied at its own step (the sim's
/// step grid); a step without one holds the last. Up to 15 s.
fn estimator_lost(sim: &mut SimNode, b: &mut BridgeNode, t0: u64) -> Outcome {
    let mut o = Outcome {
        first_failsafe_ns: None,
        upright_after_s: None,
        min_z: f64::MAX,
        landed_after_s: f64::NAN,
    };
    let lim = sim.vehicle().actuator;
    while sim.time_ns() < t0 + 15_000 * MS {
        let out = sim.outputs();
        let s = *sim.plant_state();
        if sim.time_ns() < t0 + 1000 * MS {
            o.min_z = o.min_z.min(s.pos.z);
        }
        if o.upright_after_s.is_none() && s.q.body_z().z > 10f64.to_radians().cos() {
            o.upright_after_s = Some(ns_to_s(sim.time_ns() - t0));
        }
        let m: Option<MotorCommand> = answer(b, (&out.imu).into()).unwrap();
        if let Some(m) = &m {
            assert_eq!(m.header.stamp_ns, out.imu.header.stamp_ns, "on the step grid");
            assert!(m
                .thrust
                .iter()
                .all(|f| f.is_finite() && *f >= lim.f_min && *f <= lim.f_max));
            if m.failsafe == FAILSAFE_BAD_ESTIMATE {
                o.first_failsafe_ns.get_or_insert(m.header.stamp_ns);
            }
        }
        match &m {
            Some(m) => sim.on_message(m.into(), &mut |_| {}),
            None => sim.step(None),
        }
        .expect("the sim applies every failsafe command");
        if sim.landed() {
            o.landed_after_s = ns_to_s(sim.time_ns() - t0);
            break;
        }
    }
    o
}

#[test]
fn an_inverted_vehicle_without_estimates_is_rolled_upright_then_lands_softly() {
    // GIVEN the variable-pitch vehicle hovering inverted at 1.5 m (reversed thrust, the
    // end of the Fig. 2 manoeuvre), flown by the bridge on estimates
    let v = vehicle("acl-variable-pitch");
    let inverted = Quat::from_euler(PI, 0.0, 0.0);
    let (mut sim, mut b, t0) = in_the_air(&v, 1.5, inverted, -1.0);
    // WHEN the estimates stop (the estimator is killed) and only the IMU goes on
    let o = estimator_lost(&mut sim, &mut b, t0);
    // THEN the failsafe starts ride_through_s (150 ms) after the last estimate: until
    // then the bridge flies its last command (hover inverted) on the IMU
    let ride = aerobat_messages::s_to_ns(BridgeConfig::default().ride_through_s);
    assert_eq!(o.first_failsafe_ns, Some(t0 + ride));
    // it rolls upright within half a second (bang-bang bound for 180 deg at the bounds:
    // 2 sqrt(pi I / (d (f_max - f_min))) = 0.27 s; the roll has priority over the
    // collective, so it falls meanwhile, and the descent law catches it at 1.5 g at most)
    // and stays above 0.5 m in the first second
    let up = o.upright_after_s.expect("rolled upright");
    assert!(up < 0.5, "upright after {up} s");
    assert!(o.min_z > 0.5, "fell to {} m", o.min_z);
    // and lands, no crash (a touchdown slower than 1 m/s, nearly level), within the
    // bridge's disarm_after_s (10 s)
    let td = sim.last_touchdown().expect("touched down");
    assert!(!td.crash && td.speed_mps < 0.6 && td.tilt_deg < 10.0, "{td:?}");
    assert!(o.landed_after_s < 10.0, "landed after {} s", o.landed_after_s);
    assert!(matches!(b.phase(), Phase::BadEstimate { .. }));
    eprintln!(
        "inverted at 1.5 m: upright after {up:.3} s, lowest {:.3} m, touchdown {:.3} m/s tilt {:.1} deg after {:.2} s",
        o.min_z, td.speed_mps, td.tilt_deg, o.landed_after_s
    );
}

#[test]
fn an_upright_vehicle_without_estimates_descends_and_lands() {
    for name in ["acl-variable-pitch", "acl-fixed-pitch"] {
        // GIVEN a vehicle hovering upright at 1 m, tilted 20 deg
        let v = vehicle(name);
        let q = Quat::from_euler(20f64.to_radians(), 0.0, 0.5);
        let (mut sim, mut b, t0) = in_the_air(&v, 1.0, q, 1.0);
        // WHEN the estimates stop
        let o = estimator_lost(&mut sim, &mut b, t0);
        // THEN it levels, descends and touches down slowly and level (vertically: nothing
        // damps the horizontal speed the 20 deg tilt gave before it levelled, with no
        // position or horizontal velocity to feed back)
        let td = sim.last_touchdown().expect("touched down");
        assert!(td.sink_rate_mps < 0.6 && td.tilt_deg < 10.0, "{name}: {td:?}");
        eprintln!("{name} tilted 20 deg at 1 m: touchdown {td:?}");
        let up = o.upright_after_s.expect("level");
        assert!(up < 0.6, "{name}: level after {up} s");
        assert!(
            o.landed_after_s < 10.0,
            "{name}: landed after {} s",
            o.landed_after_s
        );
    }
}

#[test]
fn the_descent_thrust_is_reversed_for_an_inverted_variable_pitch_vehicle_only() {
    // GIVEN both vehicles WHEN inverted (cos tilt = -1) at rest vertically
    for (name, reversible) in [("acl-variable-pitch", true), ("acl-fixed-pitch", false)] {
        let v = vehicle(name);
        let b = BridgeNode::new(&v, &BridgeConfig::default(), 10).unwrap();
        let (m, g) = (v.vehicle.mass, v.vehicle.gravity);
        let a = g + aerobat_nodes::bridge::DESCENT_GAIN_PER_S * (-0.3);
        // THEN variable pitch: the mirror of upright, -m a; fixed pitch: 0
        let f = b.descent_thrust(0.0, -1.0);
        let want = if reversible { -m * a } else { 0.0 };
        assert!((f - want).abs() < 1e-12, "{name}: {f} vs {want}");
        // and upright it is m a, at 90 deg 0
        assert!((b.descent_thrust(0.0, 1.0) - m * a).abs() < 1e-12);
        assert_eq!(b.descent_thrust(0.0, 0.0), 0.0);
    }
}

#[test]
fn the_failsafe_attitude_law_is_eq_22_near_level_and_does_not_vanish_inverted() {
    // GIVEN the variable-pitch bridge and its gains
    let v = vehicle("acl-variable-pitch");
    let b = BridgeNode::new(&v, &BridgeConfig::default(), 10).unwrap();
    let kp = v.control.attitude.kp[0];
    let zero = Vec3::zeros();
    // WHEN rolled 0.3 rad THEN Eq. 22: M_x = -K_p sin(0.3) / 2
    let m = b.upright_moment(&Quat::IDENTITY, &Quat::from_euler(0.3, 0.0, 0.0), &zero);
    assert!((m.x + kp * 0.3f64.sin() / 2.0).abs() < 1e-12, "{m:?}");
    // WHEN rolled 179 deg THEN |M_x| = K_p sin(89.5 deg) / sqrt(2) (Eq. 22 would give
    // K_p sin(179 deg) / 2, 60 times less), rolling back the short way
    let r = 179f64.to_radians();
    let m = b.upright_moment(&Quat::IDENTITY, &Quat::from_euler(r, 0.0, 0.0), &zero);
    let want = kp * (r / 2.0).sin() / 2f64.sqrt();
    assert!((m.x.abs() - want).abs() < 1e-9 && m.x < 0.0, "{m:?} vs {want}");
    // and the steps are on the sim's grid: STEP_NS is 1 ms
    assert_eq!(STEP_NS, MS);
}
