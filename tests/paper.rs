//! The paper's flights reproduced (Cutler & How 2012, Sec. V; results in
//! ../shared/reference/vehicle.md), each from its mission file in config/missions/,
//! planned by the Sec. IV planner and flown in the closed-loop simulation (Sec. II plant,
//! Sec. III controller at 100 Hz / 1 kHz).

use aerobat_flight::{simulate, FlightLog, SimOptions, VehicleConfig};
use aerobat_math::{Quat, Vec3};
use aerobat_planner::mission::Mission;
use aerobat_planner::Trajectory;
use std::path::{Path, PathBuf};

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

#[allow(dead_code)]
fn exists(p: &Path) -> bool {
    p.exists()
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
    // WHEN flown closed loop THEN it tracks the path, rolls over through free fall and
    // ends hovering inverted at the last waypoint: body z down, thrust -m g.
    let log = fly(&cfg, &tr);
    if std::env::var("AEROBAT_DEBUG").is_ok() {
        for r in log.rows.iter().step_by(20) {
            let (ro, _, _) = quat(&r.q).to_euler();
            let (rd, _, _) = quat(&r.q_d).to_euler();
            eprintln!("t={:.3} pos=({:.3},{:.3}) ref=({:.3},{:.3}) roll={:.0} roll_d={:.0} f={:.2} held={} cmd={:.2?} act={:.2?} pred={:.2?} wd={:.1?} w={:.1?}", r.t, r.pos[0], r.pos[2], r.ref_pos[0], r.ref_pos[2], ro.to_degrees(), rd.to_degrees(), r.f_total, r.held, r.motor_cmd, r.motor_thrust, r.motor_predicted, r.omega_d, r.omega);
        }
    }
    let s = &log.summary;
    assert!(s.pos_err_max < 0.05, "max tracking error {} m", s.pos_err_max);
    assert_eq!(s.failsafe_count, 0);
    let last = log.rows.last().unwrap();
    let bz = quat(&last.q).body_z();
    assert!(bz.z < -0.999, "final body z {bz}");
    assert!((Vec3::from(last.pos) - Vec3::new(0.4, 0.0, 1.0)).norm() < 0.01, "final position {:?}", last.pos);
    assert!((last.f_total + mg).abs() < 0.05 * mg, "final thrust {} N", last.f_total);
    // and the body axis turned continuously: no step between ticks larger than the
    // rate the motors can produce (here: 0.05 rad per 1 ms tick = 50 rad/s)
    for w in log.rows.windows(2) {
        let a = quat(&w[0].q).angle_to(&quat(&w[1].q));
        assert!(a < 0.05, "attitude step of {a} rad at t = {}", w[1].t);
    }
}
