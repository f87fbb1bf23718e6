//! The simulator node: ground contact, ballistics, sensor statistics, timing of the
//! motion capture, determinism, refusal of bad commands, and restore.

use aerobat_math::{Quat, Vec3};
use aerobat_messages::{Header, MotorCommand};
use aerobat_nodes::sim::{SimConfig, SimNode, SimOutputs};
use aerobat_nodes::{NodeError, STEP_NS};
use aerobat_vehicle::VehicleConfig;
use proptest::prelude::*;
use std::path::Path;

fn vehicle(name: &str) -> VehicleConfig {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../config/vehicles/{name}.toml"));
    VehicleConfig::load(p).expect("shipped vehicle file loads")
}

fn vp() -> VehicleConfig {
    vehicle("acl-variable-pitch")
}

/// Weight `m g`, N.
fn weight(v: &VehicleConfig) -> f64 {
    v.vehicle.mass * v.vehicle.gravity
}

fn cmd(t_ns: u64, thrust: [f64; 4], armed: u8) -> MotorCommand {
    MotorCommand {
        header: Header::new(t_ns, t_ns / STEP_NS),
        thrust,
        armed,
        ..Default::default()
    }
}

/// Every output message passes its own validation (finite, unit quaternions, ...).
fn assert_valid(o: &SimOutputs) {
    o.truth.validate().expect("truth valid");
    o.imu.validate().expect("imu valid");
    if let Some(m) = &o.mocap {
        m.validate().expect("mocap valid");
    }
}

/// Same attitude to rounding (componentwise; `angle_to` is imprecise near 0 because of
/// its acos).
fn quat_close(a: &Quat, b: &Quat) -> bool {
    let (a, b) = (a.to_array(), b.to_array());
    let d = |s: f64| (0..4).map(|i| (a[i] - s * b[i]).abs()).fold(0.0, f64::max);
    d(1.0).min(d(-1.0)) < 1e-12
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, v.sqrt())
}

#[test]
fn resting_on_the_ground_with_zero_thrust_stays_put_and_the_accelerometer_feels_gravity() {
    // GIVEN a variable-pitch sim at home (1.5, -2) heading 30 deg, conservative sensors
    let v = vp();
    let cfg = SimConfig::default();
    let mut sim = SimNode::new(&v, &cfg, [1.5, -2.0], 30.0, 7).unwrap();
    let g = v.vehicle.gravity;
    // WHEN zero thrust (armed) is commanded for 1 s
    let mut acc = [Vec::new(), Vec::new(), Vec::new()];
    let mut gyro = [Vec::new(), Vec::new(), Vec::new()];
    for k in 0..1000u64 {
        let o = sim.outputs();
        assert_valid(&o);
        // THEN it stays exactly at home on the ground, at rest, landed
        assert_eq!(o.truth.pos, [1.5, -2.0, 0.0], "step {k}");
        assert_eq!(o.truth.vel, [0.0; 3]);
        assert_eq!(o.truth.omega, [0.0; 3]);
        assert_eq!(o.truth.landed, 1);
        assert_eq!(o.truth.header, Header::new(k * STEP_NS, k));
        assert_eq!(o.imu.header, Header::new(k * STEP_NS, k));
        for i in 0..3 {
            acc[i].push(o.imu.accel[i]);
            gyro[i].push(o.imu.gyro[i]);
        }
        sim.step(Some(&cmd(k * STEP_NS, [0.0; 4], 1))).unwrap();
    }
    assert!(sim.landed());
    assert_eq!(sim.crashes(), 0);
    assert!(sim.last_touchdown().is_none());
    // heading kept: body x along 30 deg
    let q = sim.plant_state().q;
    assert!(quat_close(&q, &Quat::from_yaw(30f64.to_radians())), "{q:?}");
    // AND the accelerometer mean is the ground reaction [0, 0, g] (gravity, the oracle)
    // within the noise statistics: white sigma 4e-3 * sqrt(1000) = 0.126 m/s^2 per sample
    // (0.004 for the mean of 1000) plus a bias walk of 6e-3 m/s^2/sqrt(s) (<= 0.006 over
    // 1 s): 0.03 m/s^2 is beyond 4 sigma of both together
    let sigma = cfg.imu.accel_sample_sigma();
    for (i, expect) in [0.0, 0.0, g].iter().enumerate() {
        let (m, s) = mean_std(&acc[i]);
        assert!(
            (m - expect).abs() < 0.03,
            "accel[{i}] mean {m}, expected {expect}"
        );
        assert!((s / sigma - 1.0).abs() < 0.15, "accel[{i}] std {s} vs {sigma}");
    }
    // and the gyro mean is the turn-on bias (<= 1 deg/s) plus the mean of the 10 deg/s
    // RMS vibration (0.0055 rad/s for 1000 samples): below 0.0175 + 5 * 0.0055
    for (i, r) in gyro.iter().enumerate() {
        let (m, _) = mean_std(r);
        assert!(m.abs() < 0.0175 + 5.0 * 0.0055, "gyro[{i}] mean {m}");
    }
}

#[test]
fn a_fixed_pitch_vehicle_idles_at_f_min_and_stays_on_the_ground() {
    // GIVEN the fixed-pitch vehicle (f_min = 0.15 N per motor, 0.6 N < weight 5.7 N)
    let v = vehicle("acl-fixed-pitch");
    let f_min = v.vehicle.actuator.f_min;
    assert!(4.0 * f_min < weight(&v));
    let mut sim = SimNode::new(&v, &SimConfig::default(), [0.0, 0.0], 0.0, 1).unwrap();
    // WHEN it starts, and then is disarmed with a large thrust in the command
    let o = sim.outputs();
    // THEN the motors start at f_min (zero clamped to the bounds)
    assert_eq!(o.truth.thrust, [f_min; 4]);
    for k in 0..300u64 {
        let _ = sim.outputs();
        sim.step(Some(&cmd(k * STEP_NS, [3.0; 4], 0))).unwrap();
    }
    // and a disarmed command is zero thrust clamped to f_min: it never lifts off
    assert_eq!(sim.command(), [f_min; 4]);
    assert!(sim.landed());
    assert_eq!(sim.plant_state().pos.z, 0.0);
    assert!(sim.plant_state().thrust.iter().all(|f| (f - f_min).abs() < 1e-12));
}

/// A sim whose motors already produce `per_motor` (N) each, landed at the origin.
fn settled(v: &VehicleConfig, per_motor: f64) -> SimNode {
    let mut sim = SimNode::new(v, &SimConfig::default(), [0.0, 0.0], 0.0, 3).unwrap();
    let mut s = sim.state();
    s.plant.thrust = [per_motor; 4];
    s.command = [per_motor; 4];
    sim.restore(&s).unwrap();
    sim
}

#[test]
fn thrust_above_weight_lifts_off_along_the_analytic_parabola() {
    // GIVEN motors settled at 1.05 m g in total, landed (motor lag out of the way)
    let v = vp();
    let (m, g) = (v.vehicle.mass, v.vehicle.gravity);
    let f = 1.05 * weight(&v);
    let mut sim = settled(&v, f / 4.0);
    let a = f / m - g;
    // WHEN that thrust is held for 1 s
    for k in 0..1000u64 {
        let o = sim.outputs();
        // THEN z(t) = (F/m - g) t^2 / 2 from t = 0 (analytic ballistics; RK4 is exact
        // for a quadratic, so only rounding remains), x and y stay 0
        let t = k as f64 * 1e-3;
        let z = 0.5 * a * t * t;
        assert!(
            (o.truth.pos[2] - z).abs() < 1e-9,
            "t {t}: z {} vs {z}",
            o.truth.pos[2]
        );
        assert!((o.truth.vel[2] - a * t).abs() < 1e-9);
        assert!(o.truth.pos[0].abs() < 1e-12 && o.truth.pos[1].abs() < 1e-12);
        assert_eq!(o.truth.landed, u8::from(k == 0));
        // and the accelerometer feels thrust / m once airborne
        if k > 0 {
            assert!((sim.specific_force_body() - Vec3::new(0.0, 0.0, f / m)).norm() < 1e-9);
        }
        sim.step(Some(&cmd(k * STEP_NS, [f / 4.0; 4], 1))).unwrap();
    }
}

#[test]
fn a_thrust_step_lifts_off_when_the_lagging_motors_pass_the_weight() {
    // GIVEN motors settled at 0.99 m g, landed, then a step command to 1.05 m g: the
    // variable-pitch servo is a first-order lag (tau = 15 ms; the 5.7 N/s slope is far
    // below the 85 N/s rate limit), so T(t) = F - dF e^(-t/tau)
    let v = vp();
    let m = v.vehicle.mass;
    let w = weight(&v);
    let tau = 0.015;
    let (f0, f) = (0.99 * w, 1.05 * w);
    let df = f - f0;
    let mut sim = settled(&v, f0 / 4.0);
    // lift-off when T = W: t* = tau ln(dF / (F - W)); after it (analytic, integrating
    // a(t) = (F - W)/m - dF/m e^(-t/tau) twice from rest at t*):
    let t_star = tau * (df / (f - w)).ln();
    let e = |t: f64| (-t / tau).exp();
    let z_of = |t: f64| {
        if t <= t_star {
            return 0.0;
        }
        let s = t - t_star;
        (f - w) / (2.0 * m) * s * s + df * tau / m * (-tau * (e(t) - e(t_star)) - e(t_star) * s)
    };
    // WHEN it is held for 0.6 s
    let mut lifted_at = None;
    for k in 0..600u64 {
        let o = sim.outputs();
        let t = k as f64 * 1e-3;
        // THEN each motor follows the lag (analytic first-order response; RK4's local
        // error (h/tau)^5/120 of the remaining step sums to 1.4e-8 N at most)
        let fm = (f - df * e(t)) / 4.0;
        assert!(
            (o.truth.thrust[0] - fm).abs() < 2e-8,
            "t {t}: {} vs {fm}",
            o.truth.thrust[0]
        );
        // and the height follows the analytic curve; lift-off is resolved to the step,
        // which costs at most a'(t*) dt^2 / 2 = 1.3e-5 m/s of climb rate (5e-5 m)
        assert!(
            (o.truth.pos[2] - z_of(t)).abs() < 5e-5,
            "t {t}: {} vs {}",
            o.truth.pos[2],
            z_of(t)
        );
        if o.truth.landed == 0 && lifted_at.is_none() {
            lifted_at = Some(t);
        }
        sim.step(Some(&cmd(k * STEP_NS, [f / 4.0; 4], 1))).unwrap();
    }
    // and it is airborne at the end of the step containing t* or of the next one
    let lifted = lifted_at.expect("lifted off");
    assert!(
        lifted > t_star && lifted <= t_star + 2e-3,
        "{lifted} vs t* {t_star}"
    );
}

/// A sim released in the air at `z` (m) with attitude `q`, motors and command at zero.
fn dropped(z: f64, q: Quat, cfg: &SimConfig) -> SimNode {
    let mut sim = SimNode::new(&vp(), cfg, [0.0, 0.0], 0.0, 5).unwrap();
    let mut s = sim.state();
    s.landed = false;
    s.plant.pos = Vec3::new(0.2, 0.1, z);
    s.plant.q = q;
    s.plant.thrust = [0.0; 4];
    s.command = [0.0; 4];
    sim.restore(&s).unwrap();
    sim
}

#[test]
fn dropped_from_half_a_metre_it_touches_down_at_the_ballistic_time_and_speed_then_rests() {
    // GIVEN the vehicle released at rest at h = 0.5 m with zero thrust
    let cfg = SimConfig::default();
    let g = vp().vehicle.gravity;
    let h = 0.5;
    let mut sim = dropped(h, Quat::IDENTITY, &cfg);
    let t_c = (2.0 * h / g).sqrt();
    let v_c = (2.0 * g * h).sqrt();
    // WHEN it falls (no command at all: the zero command is held)
    let mut landed_step = None;
    let mut fall_acc = Vec::new();
    for k in 0..1000u64 {
        let o = sim.outputs();
        assert_valid(&o);
        if o.truth.landed == 1 && landed_step.is_none() {
            landed_step = Some(k);
        }
        if landed_step.is_none() {
            fall_acc.push(o.imu.accel[2]);
            // free fall: z = h - g t^2 / 2
            let t = k as f64 * 1e-3;
            assert!((o.truth.pos[2] - (h - 0.5 * g * t * t)).abs() < 1e-9);
        } else {
            // THEN afterwards it rests where it landed
            assert_eq!(o.truth.pos, [0.2, 0.1, 0.0]);
            assert_eq!(o.truth.vel, [0.0; 3]);
        }
        sim.step(None).unwrap();
    }
    // THEN the first landed step is the first at or after t_c = sqrt(2 h / g) (0.3193 s)
    let k = landed_step.expect("touched down") as f64 * 1e-3;
    assert!(k - 1e-3 < t_c && t_c <= k, "landed at step time {k}, t_c {t_c}");
    // and the touchdown reports the time and speed sqrt(2 g h) (3.13 m/s): a crash
    let td = *sim.last_touchdown().unwrap();
    assert!((td.t_ns as f64 * 1e-9 - t_c).abs() < 1e-5, "{td:?}");
    assert!((td.speed_mps - v_c).abs() < 1e-3, "{td:?} vs {v_c}");
    assert!((td.sink_rate_mps - v_c).abs() < 1e-3);
    assert!(td.tilt_deg.abs() < 1e-6);
    assert!(td.crash);
    assert_eq!(sim.crashes(), 1);
    assert!(sim.landed());
    // and the accelerometer read ~0 in free fall (an accelerometer does not feel
    // gravity): 319 samples of sigma 0.126 m/s^2, mean within 0.04 (5 sigma)
    let (m, _) = mean_std(&fall_acc);
    assert!(m.abs() < 0.04, "free-fall accel mean {m}");
}

#[test]
fn a_slow_upright_touchdown_is_no_crash_and_a_tilted_one_is_but_both_end_level() {
    let cfg = SimConfig::default();
    // GIVEN a drop from 2 cm (sqrt(2 g h) = 0.63 m/s < 1 m/s), upright
    let mut sim = dropped(0.02, Quat::IDENTITY, &cfg);
    for _ in 0..200 {
        let _ = sim.outputs();
        sim.step(None).unwrap();
    }
    // THEN it touched down without a crash
    let td = *sim.last_touchdown().unwrap();
    assert!((td.speed_mps - (2.0 * 9.81 * 0.02f64).sqrt()).abs() < 1e-3);
    assert!(!td.crash);
    assert_eq!(sim.crashes(), 0);
    // GIVEN the same drop rolled 60 deg (> 45 deg) at heading 0.5 rad
    let q = Quat::from_euler(60f64.to_radians(), 0.0, 0.5);
    let mut sim = dropped(0.02, q, &cfg);
    for _ in 0..200 {
        let _ = sim.outputs();
        sim.step(None).unwrap();
    }
    // THEN it is a crash reporting the 60 deg tilt, and it rests level at its heading
    let td = *sim.last_touchdown().unwrap();
    assert!((td.tilt_deg - 60.0).abs() < 1e-6, "{td:?}");
    assert!(td.crash);
    assert_eq!(sim.crashes(), 1);
    let rest = sim.plant_state().q;
    assert!(quat_close(&rest, &Quat::from_yaw(0.5)), "{rest:?}");
    // and the accelerometer at rest reads [0, 0, g] (body = inertial up to yaw)
    let f = sim.specific_force_body();
    assert!((f - Vec3::new(0.0, 0.0, 9.81)).norm() < 1e-12);
}

/// Runs `n` steps of a command sequence that lifts off, rolls and descends; returns the
/// outputs.
fn fly(sim: &mut SimNode, from: u64, n: u64) -> Vec<SimOutputs> {
    let h = weight(&vp()) / 4.0;
    (from..from + n)
        .map(|k| {
            let o = sim.outputs();
            let c = match k {
                0..=599 => [1.1 * h, 1.1 * h + 0.002, 1.1 * h, 1.1 * h - 0.002],
                600..=999 => [h + 0.003, h, h - 0.003, h],
                _ => [0.9 * h; 4],
            };
            sim.step(Some(&cmd(k * STEP_NS, c, 1))).unwrap();
            o
        })
        .collect()
}

#[test]
fn the_same_seed_gives_the_same_bits_and_another_seed_other_noise() {
    // GIVEN two sims with seed 11 and one with seed 12
    let v = vp();
    let cfg = SimConfig::default();
    let mk = |seed| SimNode::new(&v, &cfg, [0.0, 0.0], 0.0, seed).unwrap();
    let (mut a, mut b, mut c) = (mk(11), mk(11), mk(12));
    // WHEN each flies the same 2000 commands
    let (oa, ob, oc) = (fly(&mut a, 0, 2000), fly(&mut b, 0, 2000), fly(&mut c, 0, 2000));
    // THEN the same seed gives identical outputs, bit for bit (Debug prints every f64
    // exactly, sign of zero included)
    assert_eq!(oa, ob);
    assert_eq!(format!("{oa:?}"), format!("{ob:?}"));
    // and the other seed the same truth but different sensor noise
    assert!(oa.iter().zip(&oc).all(|(x, y)| x.truth == y.truth));
    assert_ne!(oa[0].imu.gyro, oc[0].imu.gyro);
    assert_ne!(oa[0].imu.accel, oc[0].imu.accel);
    let (ma, mc) = (oa[10].mocap.unwrap(), oc[10].mocap.unwrap());
    assert_ne!(ma.position, mc.position);
    // and the flight did leave the ground
    assert!(oa.iter().any(|o| o.truth.pos[2] > 0.1));
}

#[test]
fn a_restored_sim_continues_bit_for_bit() {
    // GIVEN a sim flown for 700 steps (airborne, rolling), its state saved between steps
    // and once more after the outputs of a step were taken
    let v = vp();
    let cfg = SimConfig {
        mocap_dropouts: vec![[0.9, 0.05]],
        ..SimConfig::default()
    };
    let mut orig = SimNode::new(&v, &cfg, [0.3, 0.4], 10.0, 21).unwrap();
    fly(&mut orig, 0, 705);
    let saved = orig.state();
    assert!(!saved.landed && !saved.mocap_in_flight.is_empty());
    let expected = fly(&mut orig, 705, 1000);
    // WHEN a sim with another seed and home restores the state and flies the same
    let mut other = SimNode::new(&v, &cfg, [5.0, 5.0], 0.0, 99).unwrap();
    other.restore(&saved).unwrap();
    let got = fly(&mut other, 705, 1000);
    // THEN it gives exactly what the original gave (noise, frames in flight, seqs)
    assert_eq!(format!("{expected:?}"), format!("{got:?}"));
    // and the same for a state saved after outputs() of step 705
    let mut again = SimNode::new(&v, &cfg, [0.3, 0.4], 10.0, 21).unwrap();
    fly(&mut again, 0, 705);
    let first = again.outputs();
    let saved = again.state();
    let mut other = SimNode::new(&v, &cfg, [0.0, 0.0], 0.0, 1).unwrap();
    other.restore(&saved).unwrap();
    assert_eq!(
        other.outputs(),
        first,
        "a repeated outputs() returns the same step"
    );
    assert_eq!(
        format!("{:?}", fly(&mut other, 705, 1000)),
        format!("{expected:?}")
    );
}

#[test]
fn a_nan_command_is_refused_and_the_last_one_held() {
    // GIVEN a sim hovering on a valid command of 1.02 m g
    let v = vp();
    let h = weight(&v) / 4.0;
    let mut sim = SimNode::new(&v, &SimConfig::default(), [0.0, 0.0], 0.0, 2).unwrap();
    let _ = sim.outputs();
    sim.step(Some(&cmd(0, [1.02 * h; 4], 1))).unwrap();
    // WHEN a command with a NaN thrust arrives
    let _ = sim.outputs();
    let bad = cmd(STEP_NS, [1.0, f64::NAN, 1.0, 1.0], 1);
    let e = sim.step(Some(&bad)).unwrap_err();
    // THEN it is refused naming the field, the step still happened, the last is held
    let NodeError::Input(msg) = &e else {
        panic!("{e:?}")
    };
    assert!(msg.contains("thrust[1]"), "{msg}");
    assert_eq!(sim.time_ns(), 2 * STEP_NS);
    assert_eq!(sim.command(), [1.02 * h; 4]);
    assert_eq!(sim.refused(), 1);
    // and so are a command from the future and one older than the last accepted
    let _ = sim.outputs();
    assert!(sim.step(Some(&cmd(10 * STEP_NS, [0.0; 4], 1))).is_err());
    let _ = sim.outputs();
    sim.step(Some(&cmd(3 * STEP_NS, [1.01 * h; 4], 1))).unwrap();
    let _ = sim.outputs();
    let e = sim.step(Some(&cmd(2 * STEP_NS, [0.0; 4], 1))).unwrap_err();
    assert!(e.to_string().contains("out of order"), "{e}");
    assert_eq!(sim.command(), [1.01 * h; 4]);
    // and a thrust beyond Eq. 5 is clamped to the bounds, not refused
    let _ = sim.outputs();
    sim.step(Some(&cmd(5 * STEP_NS, [9.0, -9.0, 1.0, 1.0], 1)))
        .unwrap();
    assert_eq!(sim.command(), [3.0, -3.0, 1.0, 1.0]);
}

#[test]
fn motion_capture_frames_come_at_100_hz_with_the_latency_and_not_in_a_dropout() {
    // GIVEN 100 Hz motion capture with 10 ms latency and a dropout over [0.3, 0.4) s
    let v = vp();
    let cfg = SimConfig {
        mocap_dropouts: vec![[0.3, 0.1]],
        ..SimConfig::default()
    };
    assert_eq!((cfg.mocap.rate_hz, cfg.mocap.latency), (100.0, 0.010));
    let mut sim = SimNode::new(&v, &cfg, [1.0, 2.0], 45.0, 4).unwrap();
    // WHEN it runs for 1 s on the ground
    let mut frames = Vec::new();
    for k in 0..1000u64 {
        let o = sim.outputs();
        if let Some(m) = o.mocap {
            // THEN each frame is stamped with its delivery step and was taken 10 ms
            // earlier, at a 10 ms grid point
            assert_eq!(m.header.stamp_ns, k * STEP_NS);
            assert_eq!(m.measured_ns + 10 * STEP_NS, m.header.stamp_ns);
            assert_eq!(m.measured_ns % (10 * STEP_NS), 0);
            // and measures the pose within 5 sigma (1 mm, 0.5 deg)
            let p = Vec3::from(m.position) - Vec3::new(1.0, 2.0, 0.0);
            assert!(p.amax() < 5e-3, "{p}");
            let q = Quat::from_array(m.q);
            assert!(
                q.angle_to(&Quat::from_yaw(45f64.to_radians())) < 5.0 * 0.5f64.to_radians() * 3f64.sqrt()
            );
            frames.push(m);
        }
        sim.step(None).unwrap();
    }
    // and the frames taken at 0, 10, ..., 980 ms arrive, except the ten in the dropout
    let measured: Vec<u64> = frames.iter().map(|m| m.measured_ns / STEP_NS).collect();
    let expect: Vec<u64> = (0..99u64)
        .map(|i| i * 10)
        .filter(|t| !(300..400).contains(t))
        .collect();
    assert_eq!(measured, expect);
    // with their own sequence numbers from 0
    let seqs: Vec<u64> = frames.iter().map(|m| m.header.seq).collect();
    assert_eq!(seqs, (0..frames.len() as u64).collect::<Vec<_>>());
}

#[test]
fn invalid_parameters_are_refused_naming_the_field() {
    let v = vp();
    let mut cfg = SimConfig::default();
    cfg.imu.rate_hz = 500.0;
    let e = SimNode::new(&v, &cfg, [0.0, 0.0], 0.0, 1).unwrap_err();
    assert!(e.to_string().contains("sim.imu.rate_hz"), "{e}");
    let cfg = SimConfig {
        crash_speed_mps: 0.0,
        ..SimConfig::default()
    };
    assert!(SimNode::new(&v, &cfg, [0.0, 0.0], 0.0, 1)
        .unwrap_err()
        .to_string()
        .contains("sim.crash_speed_mps"));
    let e = SimNode::new(&v, &SimConfig::default(), [f64::NAN, 0.0], 0.0, 1).unwrap_err();
    assert!(e.to_string().contains("stack.home"), "{e}");
}

/// A thrust value: ordinary, out of bounds, or not finite.
fn thrust() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -4.0..4.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => prop::num::f64::ANY,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn random_commands_never_put_a_nan_out(
        cmds in prop::collection::vec((prop::array::uniform4(thrust()), 0u8..=2, prop::bool::weighted(0.8)), 1..400)
    ) {
        // GIVEN a sim WHEN it gets random commands (NaN, inf, out of bounds, bad armed
        // flags, or none at all)
        let v = vp();
        let (lo, hi) = (v.vehicle.actuator.f_min, v.vehicle.actuator.f_max);
        let mut sim = SimNode::new(&v, &SimConfig::default(), [0.0, 0.0], 0.0, 9).unwrap();
        for (k, (th, armed, present)) in cmds.iter().enumerate() {
            let o = sim.outputs();
            // THEN every output is finite and valid
            assert_valid(&o);
            let before = sim.command();
            let c = cmd(k as u64 * STEP_NS, *th, *armed);
            let r = sim.step(present.then_some(&c));
            let invalid = th.iter().any(|f| !f.is_finite()) || *armed > 1;
            // and exactly the invalid ones are refused, holding the last command
            prop_assert_eq!(r.is_err(), *present && invalid);
            if !present || invalid {
                prop_assert_eq!(sim.command(), before);
            }
            // and the applied thrust is always within Eq. 5
            prop_assert!(sim.command().iter().all(|f| (lo..=hi).contains(f)));
            prop_assert!(sim.plant_state().is_finite());
        }
    }
}
