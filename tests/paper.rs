//! The paper's flights reproduced (Cutler & How 2012, Sec. V; results in
//! ../shared/reference/vehicle.md), each from its mission file in config/missions/,
//! planned by the Sec. IV planner and flown in the closed-loop simulation (Sec. II plant,
//! Sec. III controller at 100 Hz / 1 kHz).

use aerobat_flight::{simulate, FlightLog, SimOptions, VehicleConfig};
use aerobat_math::{Quat, Vec3};
use aerobat_planner::mintime::{minimum_time, thrust_extremes, MinTimeOptions};
use aerobat_planner::mission::Mission;
use aerobat_planner::Trajectory;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn vehicle(name: &str) -> VehicleConfig {
    VehicleConfig::load(root().join("config/vehicles").join(name)).expect("shipped vehicle loads")
}

fn mission(name: &str) -> Mission {
    let path = root().join("config/missions").join(name);
    let text = std::fs::read_to_string(&path).expect("mission file");
    Mission::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Plans a fixed-time mission for `cfg`.
fn plan_fixed(m: &Mission, cfg: &VehicleConfig) -> Trajectory {
    let spec = m.path_spec(cfg.vehicle.gravity).expect("valid mission");
    let times = m.timing.fixed_times().expect("fixed timing");
    spec.solve(times).expect("solves")
}

fn fly(cfg: &VehicleConfig, tr: &Trajectory) -> FlightLog {
    simulate(cfg, tr, &SimOptions::default()).expect("simulates")
}

fn quat(a: &[f64; 4]) -> Quat {
    Quat::from_array(*a)
}

/// Plans a minimum-time mission for `cfg`.
fn plan_min_time(m: &Mission, cfg: &VehicleConfig) -> Trajectory {
    let spec = m.path_spec(cfg.vehicle.gravity).expect("valid mission");
    minimum_time(
        &spec,
        &m.timing.planning_vehicle(&cfg.vehicle),
        &MinTimeOptions::default(),
    )
    .expect("optimises")
    .trajectory
}

/// Roll angle of the heading-90 missions (rad): with body x along inertial +y, a roll
/// turns the body z axis in the inertial x-z plane (positive towards +x).
fn roll_of(q: &Quat) -> f64 {
    let bz = q.body_z();
    bz.x.atan2(bz.z)
}

/// Unwrapped roll history of a flight log, rad.
fn unwrapped_roll(log: &FlightLog) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(log.rows.len());
    let mut prev = 0.0;
    let mut acc = 0.0;
    for (i, r) in log.rows.iter().enumerate() {
        let a = roll_of(&quat(&r.q));
        if i > 0 {
            let mut d = a - prev;
            while d > std::f64::consts::PI {
                d -= 2.0 * std::f64::consts::PI;
            }
            while d < -std::f64::consts::PI {
                d += 2.0 * std::f64::consts::PI;
            }
            acc += d;
        } else {
            acc = a;
        }
        prev = a;
        out.push((r.t, acc));
    }
    out
}

#[test]
fn a_fig5_min_time_climb_variable_pitch_beats_fixed_pitch() {
    // GIVEN the 1 m hover-to-hover climb on the same waypoints
    let m = mission("climb-1m.toml");
    let vp = vehicle("acl-variable-pitch.toml");
    let fp = vehicle("acl-fixed-pitch.toml");
    // WHEN optimised for minimum time in each mode
    let tv = plan_min_time(&m, &vp);
    let tf = plan_min_time(&m, &fp);
    // THEN the variable-pitch path is shorter and decelerates faster than g somewhere,
    // and the fixed-pitch path never asks below f_min (dense check, 400 samples per
    // segment, independent of the optimiser's own sampling)
    let acc_min = |tr: &Trajectory| {
        (0..=4000)
            .map(|k| tr.sample(tr.duration() * k as f64 / 4000.0).acc.z)
            .fold(f64::MAX, f64::min)
    };
    let ev = thrust_extremes(&tv, &vp.vehicle, 400).unwrap();
    let ef = thrust_extremes(&tf, &fp.vehicle, 400).unwrap();
    println!(
        "Fig. 5: variable pitch {:.3} s (acc_z min {:.2} m/s^2, motors {:.3}..{:.3} N), fixed pitch {:.3} s (acc_z min {:.2}, motors {:.3}..{:.3} N); paper about 0.78 s vs 0.95 s",
        tv.duration(), acc_min(&tv), ev.min.thrust, ev.max.thrust, tf.duration(), acc_min(&tf), ef.min.thrust, ef.max.thrust
    );
    assert!(tv.duration() < tf.duration());
    assert!(
        acc_min(&tv) < -vp.vehicle.gravity,
        "variable pitch brakes harder than g"
    );
    assert!(
        ef.min.thrust >= fp.vehicle.actuator.f_min - 1e-6,
        "fixed pitch within f_min: {}",
        ef.min.thrust
    );
    assert!(ev.violation(&vp.vehicle) <= 1e-6 && ef.violation(&fp.vehicle) <= 1e-6);
}

#[test]
fn b_fig6_variable_pitch_optimal_climb_flown_in_both_modes() {
    // GIVEN the variable-pitch-optimal 1 m climb (Fig. 6 flew the same reference in both modes)
    let m = mission("climb-1m.toml");
    let vp = vehicle("acl-variable-pitch.toml");
    let fp = vehicle("acl-fixed-pitch.toml");
    let tr = plan_min_time(&m, &vp);
    // WHEN flown closed loop by the variable-pitch and by the fixed-pitch vehicle
    let lv = fly(&vp, &tr);
    let lf = fly(&fp, &tr);
    let ov = lv.summary.overshoot_pct.expect("start and end differ");
    let of = lf.summary.overshoot_pct.expect("start and end differ");
    // the peak height, computed here from the log (an independent check of the summary)
    let peak = |l: &FlightLog| l.rows.iter().map(|r| r.pos[2]).fold(f64::MIN, f64::max);
    println!(
        "Fig. 6: overshoot variable pitch {ov:.2} % (peak {:.3} m), fixed pitch {of:.2} % (peak {:.3} m); paper 1 % and 60 %",
        peak(&lv), peak(&lf)
    );
    // THEN variable pitch overshoots at most 2 %, and fixed pitch (which cannot brake
    // harder than g - 4 f_min / m) overshoots more
    assert!(ov <= 2.0, "variable-pitch overshoot {ov} %");
    assert!((peak(&lv) - 1.5).max(0.0) / 1.0 * 100.0 <= 2.0 + 1e-9);
    assert!(of > ov + 5.0, "fixed pitch overshoots more: {of} % vs {ov} %");
    assert!(lf.rows.iter().all(|r| r
        .motor_cmd
        .iter()
        .all(|&f| f >= fp.vehicle.actuator.f_min - 1e-12)));
}

#[test]
fn d_fig7_flip_at_the_apex_completes_quickly_and_ends_inverted() {
    // GIVEN the 180 deg flip at the apex of an x-z parabola (free fall and sigma switch there)
    let cfg = vehicle("acl-variable-pitch.toml");
    let tr = plan_min_time(&mission("flip-180.toml"), &cfg);
    // WHEN flown closed loop
    let log = fly(&cfg, &tr);
    let roll = unwrapped_roll(&log);
    let first = |deg: f64| {
        roll.iter()
            .find(|(_, r)| r.abs().to_degrees() >= deg)
            .map(|(t, _)| *t)
            .expect("reaches it")
    };
    let (t10, t45, t135, t170) = (first(10.0), first(45.0), first(135.0), first(170.0));
    let peak_rate = log
        .rows
        .iter()
        .map(|r| r.omega_d[0].abs())
        .fold(0.0, f64::max)
        .to_degrees();
    println!(
        "Figs. 7-8: flip {:.3} s from 45 to 135 deg, {:.3} s from 10 to 170 deg, commanded roll rate peak {peak_rate:.0} deg/s, maneuver {:.3} s; paper: under 0.4 s, about 1200 deg/s",
        t135 - t45, t170 - t10, tr.duration()
    );
    // THEN the rotation through the side-on half of the flip (45 to 135 deg) takes under
    // 0.4 s, the vehicle ends hovering inverted at the last waypoint, and it never turns
    // back past upright or on past inverted (the roll stays within 0..190 deg)
    assert!(t135 - t45 < 0.4, "flip took {} s", t135 - t45);
    let last = log.rows.last().unwrap();
    assert!(quat(&last.q).body_z().z < -0.999);
    assert!((Vec3::from(last.pos) - Vec3::new(1.0, 0.0, 1.0)).norm() < 0.02);
    assert!(roll.iter().all(|(_, r)| r.abs().to_degrees() < 190.0));
    assert_eq!(log.summary.failsafe_count, 0);
}

#[test]
fn e_fig3_backflip_ends_upright_after_one_full_turn() {
    // GIVEN the 360 deg translating backflip (-90 deg / +90 deg roll constraints)
    let cfg = vehicle("acl-variable-pitch.toml");
    let m = mission("backflip-360.toml");
    let tr = plan_fixed(&m, &cfg);
    // WHEN flown closed loop, with 3 s to settle in hover afterwards
    let log = simulate(
        &cfg,
        &tr,
        &SimOptions {
            settle_time: 3.0,
            ..SimOptions::default()
        },
    )
    .expect("simulates");
    if std::env::var("AEROBAT_DEBUG_E").is_ok() {
        for r in log.rows.iter().step_by(50) {
            eprintln!("t={:.2} pos=({:.2},{:.2}) ref=({:.2},{:.2}) roll={:.0} roll_d={:.0} f={:.2} held={} sig={} cmd={:.1?} pred={:.1?}", r.t, r.pos[0], r.pos[2], r.ref_pos[0], r.ref_pos[2], roll_of(&quat(&r.q)).to_degrees(), roll_of(&quat(&r.q_d)).to_degrees(), r.f_total, r.held, r.ref_sigma, r.motor_cmd, r.motor_predicted);
        }
    }
    let roll = unwrapped_roll(&log);
    let turned = roll.last().unwrap().1 - roll[0].1;
    let ideal = thrust_extremes(&tr, &cfg.vehicle, 400).unwrap();
    let s = &log.summary;
    let (cmin, cmax) = (
        s.cmd_thrust_min.iter().cloned().fold(f64::MAX, f64::min),
        s.cmd_thrust_max.iter().cloned().fold(f64::MIN, f64::max),
    );
    let apex = log.rows.iter().map(|r| r.pos[2]).fold(f64::MIN, f64::max);
    println!(
        "Figs. 3-4: backflip {:.2} s, {:.2} m along x, apex {:.3} m above start, turned {:.1} deg; ideal motor thrusts {:.2}..{:.2} N, simulated commands {cmin:.2}..{cmax:.2} N, {:.3} s at a bound; tracking RMS {:.3} m, max {:.3} m; paper: about -1..2.6 N ideal, touching +-3 N in simulation",
        tr.duration(), 4.2, apex - 1.0, turned.to_degrees(), ideal.min.thrust, ideal.max.thrust, s.time_at_bound, s.pos_err_rms, s.pos_err_max
    );
    // THEN it turns one full backward roll, and ends upright in hover at the last waypoint
    assert!(
        (turned.abs().to_degrees() - 360.0).abs() < 10.0,
        "turned {} deg",
        turned.to_degrees()
    );
    let last = log.rows.last().unwrap();
    assert!(quat(&last.q).body_z().z > 0.999, "ends upright");
    assert!(
        (Vec3::from(last.pos) - Vec3::new(4.2, 0.0, 1.0)).norm() < 0.02,
        "ends at {:?}",
        last.pos
    );
    assert!(Vec3::from(last.vel).norm() < 0.02, "ends in hover");
    assert!(s.pos_err_max < 1.0, "tracking within 1 m: {}", s.pos_err_max);
    // and the simulated commands respect Eq. 5 while the ideal ones are reported
    assert!(cmin >= cfg.vehicle.actuator.f_min - 1e-12 && cmax <= cfg.vehicle.actuator.f_max + 1e-12);
}

#[test]
fn c_fig2_free_fall_node_with_sigma_switch_ends_hovering_inverted() {
    // GIVEN Fig. 2's mission: hover to hover 0.4 m along x, free fall (-g) at the middle
    // node and sigma switched from +1 to -1 there, on the variable-pitch vehicle
    let cfg = vehicle("acl-variable-pitch.toml");
    let m = mission("fig2-free-fall-inversion.toml");
    let tr = plan_fixed(&m, &cfg);
    // WHEN planned THEN the apex is 0.27 m above the start (the waypoint, and the
    // highest point: the vertical velocity vanishes there by symmetry), the signed total
    // thrust goes from positive to negative through zero
    let n = 1000;
    let (mut zmax, mut fmin, mut fmax) = (f64::MIN, f64::MAX, f64::MIN);
    for k in 0..=n {
        let s = tr.sample(tr.duration() * k as f64 / n as f64);
        zmax = zmax.max(s.pos.z);
        if let Ok(f) = aerobat_model::flatness::invert(&s, &cfg.vehicle, 1e-6) {
            fmin = fmin.min(f.f_total);
            fmax = fmax.max(f.f_total);
        }
    }
    assert!((zmax - 1.27).abs() < 1e-6, "apex {zmax}");
    let mg = cfg.vehicle.mass * cfg.vehicle.gravity;
    assert!(fmax > mg && fmin < -mg, "signed thrust {fmin} .. {fmax} N");
    // WHEN flown closed loop (3 s to settle afterwards) THEN it tracks the path, rolls
    // over through free fall and ends hovering inverted at the last waypoint: body z
    // down, thrust -m g.
    let log = simulate(
        &cfg,
        &tr,
        &SimOptions {
            settle_time: 3.0,
            ..SimOptions::default()
        },
    )
    .expect("simulates");
    if std::env::var("AEROBAT_DEBUG").is_ok() {
        for r in log.rows.iter().step_by(20) {
            let (ro, _, _) = quat(&r.q).to_euler();
            let (rd, _, _) = quat(&r.q_d).to_euler();
            eprintln!("t={:.3} pos=({:.3},{:.3}) ref=({:.3},{:.3}) roll={:.0} roll_d={:.0} f={:.2} held={} cmd={:.2?} act={:.2?} pred={:.2?} wd={:.1?} w={:.1?}", r.t, r.pos[0], r.pos[2], r.ref_pos[0], r.ref_pos[2], ro.to_degrees(), rd.to_degrees(), r.f_total, r.held, r.motor_cmd, r.motor_thrust, r.motor_predicted, r.omega_d, r.omega);
        }
    }
    let s = &log.summary;
    // (the 1.04 s inversion keeps some motors at a bound for about 0.1 s: 6 cm measured)
    assert!(s.pos_err_max < 0.1, "max tracking error {} m", s.pos_err_max);
    assert_eq!(s.failsafe_count, 0);
    let last = log.rows.last().unwrap();
    let bz = quat(&last.q).body_z();
    assert!(bz.z < -0.999, "final body z {bz}");
    assert!(
        (Vec3::from(last.pos) - Vec3::new(0.4, 0.0, 1.0)).norm() < 0.01,
        "final position {:?}",
        last.pos
    );
    assert!(
        (last.f_total + mg).abs() < 0.05 * mg,
        "final thrust {} N",
        last.f_total
    );
    // and the body axis turned continuously: no step between ticks larger than the
    // rate the motors can produce (here: 0.05 rad per 1 ms tick = 50 rad/s)
    for w in log.rows.windows(2) {
        let a = quat(&w[0].q).angle_to(&quat(&w[1].q));
        assert!(a < 0.05, "attitude step of {a} rad at t = {}", w[1].t);
    }
}

#[test]
fn braking_harder_than_gravity_with_a_lateral_error_stays_upright() {
    // GIVEN the variable-pitch-optimal climb, which brakes at about -2.3 g (the force
    // demand points down: upright with negative thrust), and a start 5 mm off sideways so
    // that the demand is not exactly vertical (a reference that itself moves sideways while
    // braking harder than g is planned, by the sigma convention, as a turn-over: see the
    // outer loop's docs)
    let cfg = vehicle("acl-variable-pitch.toml");
    let tr = plan_min_time(&mission("climb-1m.toml"), &cfg);
    let mut start = aerobat_model::PlantState::hover(
        &cfg.vehicle,
        tr.sample(0.0).pos + Vec3::new(0.005, -0.003, 0.0),
        0.0,
    );
    start.t = 0.0;
    let log = simulate(
        &cfg,
        &tr,
        &SimOptions {
            initial_state: Some(start),
            ..SimOptions::default()
        },
    )
    .expect("simulates");
    // WHEN flown THEN the vehicle never turns over (it reverses its thrust instead), and
    // still overshoots the climb by at most 2 %
    let max_tilt = log
        .rows
        .iter()
        .map(|r| quat(&r.q).body_z().z.clamp(-1.0, 1.0).acos())
        .fold(0.0, f64::max)
        .to_degrees();
    let min_thrust = log.rows.iter().map(|r| r.f_total).fold(f64::MAX, f64::min);
    println!(
        "braking with a lateral error: max tilt {max_tilt:.2} deg, least commanded thrust {min_thrust:.2} N"
    );
    assert!(max_tilt < 10.0, "tilted {max_tilt} deg");
    assert!(min_thrust < 0.0, "it brakes with negative thrust");
    assert!(log.summary.overshoot_pct.unwrap() <= 2.0);
}
