//! Closed-loop flights on the simulated plant (1 kHz attitude loop, 100 Hz position
//! loop, RK4 plant) with the shipped vehicle files.

mod common;

use aerobat_flight::{simulate, FlightLog, Hover, Reference, SimOptions, VehicleConfig};
use aerobat_math::{FlatOutput, Quat, Vec3};
use aerobat_model::PlantState;
use common::{fixed_pitch, variable_pitch, Circle, SmoothStep};
use std::f64::consts::PI;

fn fly(cfg: &VehicleConfig, r: &dyn Reference, opts: &SimOptions) -> FlightLog {
    simulate(cfg, r, opts).unwrap_or_else(|e| panic!("{e}"))
}

fn all_finite(log: &FlightLog) -> bool {
    log.rows.iter().all(|r| {
        r.pos
            .iter()
            .chain(&r.vel)
            .chain(&r.q)
            .chain(&r.omega)
            .chain(&r.motor_cmd)
            .chain(&r.motor_thrust)
            .all(|x| x.is_finite())
    })
}

fn err(r: &aerobat_flight::LogRow) -> f64 {
    (Vec3::from(r.pos) - Vec3::from(r.ref_pos)).norm()
}

#[test]
fn hover_holds_for_both_vehicles() {
    // GIVEN either shipped vehicle at rest at the hover reference (z = 1 m, yaw 0.3)
    // WHEN it flies 5 s of hover THEN it stays within 1 um of the reference, each motor
    // holds m g / 4 (the analytic hover thrust), nothing saturates or fails.
    for cfg in [variable_pitch(), fixed_pitch()] {
        let h = Hover::new(Vec3::new(0.0, 0.0, 1.0), 0.3, 1.0, 5.0);
        let log = fly(&cfg, &h, &SimOptions::default());
        let s = &log.summary;
        let hover = cfg.vehicle.mass * cfg.vehicle.gravity / 4.0;
        assert!(s.pos_err_max < 1e-6, "{}: {s:?}", cfg.vehicle.name);
        for i in 0..4 {
            assert!((s.thrust_min[i] - hover).abs() < 1e-6 && (s.thrust_max[i] - hover).abs() < 1e-6);
        }
        assert_eq!((s.failsafe_count, s.held_steps), (0, 0));
        assert_eq!(s.time_at_bound, 0.0);
        assert!(
            (s.flight_time - 6.0).abs() < 1e-9,
            "5 s plus the default 1 s settle"
        );
    }
}

#[test]
fn disturbed_hover_recovers_for_both_vehicles() {
    // GIVEN either vehicle 0.2 m off the hover point, tilted 0.3 rad and yawed 0.5 rad off
    // WHEN it flies 12 s of hover THEN it returns to within 2 mm of the reference and
    // levels out (body z within 0.5 deg of up): the loops are stable, not just at rest.
    for cfg in [variable_pitch(), fixed_pitch()] {
        let mut st = PlantState::hover(&cfg.vehicle, Vec3::new(0.2, -0.1, 0.9), 0.5);
        st.q = Quat::from_euler(0.3, -0.2, 0.5);
        let h = Hover::new(Vec3::new(0.0, 0.0, 1.0), 0.0, 1.0, 12.0);
        let log = fly(
            &cfg,
            &h,
            &SimOptions {
                initial_state: Some(st),
                ..Default::default()
            },
        );
        let last = log.rows.last().unwrap();
        assert!(err(last) < 2e-3, "{}: {:?}", cfg.vehicle.name, log.summary);
        assert!(Quat::from_array(last.q).body_z().z > (0.5f64).to_radians().cos());
    }
}

#[test]
fn inverted_hover_holds_with_negative_thrust() {
    // GIVEN the variable-pitch vehicle hovering inverted (sigma = -1) WHEN it flies 5 s
    // THEN body z points down throughout, every motor pushes with -m g / 4 (negative
    // thrust), and the position stays within 1 um; disturbed by 0.1 m and 0.2 rad it
    // recovers to within 2 mm, still inverted and with negative total thrust throughout.
    let cfg = variable_pitch();
    let h = Hover::new(Vec3::new(0.0, 0.0, 1.0), 0.0, -1.0, 5.0);
    let log = fly(&cfg, &h, &SimOptions::default());
    let hover = cfg.vehicle.mass * cfg.vehicle.gravity / 4.0;
    assert!(log.summary.pos_err_max < 1e-6, "{:?}", log.summary);
    for r in &log.rows {
        assert!(Quat::from_array(r.q).body_z().z < -0.999_999);
        assert!(r.f_total < 0.0 && r.motor_thrust.iter().all(|f| (f + hover).abs() < 1e-6));
    }
    let mut st = PlantState::hover(&cfg.vehicle, Vec3::new(0.1, 0.0, 1.1), 0.0);
    st.q = Quat::from_euler(PI + 0.2, 0.1, 0.0);
    st.thrust = [-hover; 4];
    let log = fly(
        &cfg,
        &h,
        &SimOptions {
            initial_state: Some(st),
            settle_time: 3.0,
            ..Default::default()
        },
    );
    assert!(err(log.rows.last().unwrap()) < 2e-3, "{:?}", log.summary);
    assert!(log.rows.iter().all(|r| Quat::from_array(r.q).body_z().z < -0.9));
    assert!(log
        .rows
        .iter()
        .all(|r| r.f_total < 0.0 && r.motor_thrust.iter().sum::<f64>() < 0.0));
}

#[test]
fn circle_is_tracked_to_a_fraction_of_a_millimetre() {
    // GIVEN a horizontal circle of radius 1 m at 1 rad/s (1 m/s, 1 m/s^2, yaw turning at
    // 0.5 rad/s), exact derivatives, starting on the path
    // WHEN the variable-pitch vehicle flies two laps (no settle: the path ends moving)
    // THEN the RMS position error is below 2 mm and the largest below 4 mm.
    // Why that bound: with the jerk feed-forward (Omega_d, Eqs. 17-19) the only
    // unmodelled term is the angular acceleration (Eq. 22 has no torque feed-forward):
    // the 0.1 rad tilt turning at 1 rad/s needs about J * 0.1 = 6e-4 N m, held by an
    // attitude error of 6e-4 / (K_p / 2) = 2e-4 rad, i.e. g * 2e-4 = 2e-3 m/s^2 of
    // lateral acceleration error, or 2e-3 / k_p = 0.13 mm of position error (the motor
    // lag adds a similar amount); 2 mm leaves a factor of about 10.
    let cfg = variable_pitch();
    let c = Circle {
        centre: Vec3::new(0.0, 0.0, 1.0),
        radius: 1.0,
        rate: 1.0,
        yaw_rate: 0.5,
        duration: 4.0 * PI,
    };
    let log = fly(
        &cfg,
        &c,
        &SimOptions {
            settle_time: 0.0,
            ..Default::default()
        },
    );
    let s = &log.summary;
    assert!(s.pos_err_rms < 2e-3 && s.pos_err_max < 4e-3, "{s:?}");
    assert_eq!(s.failsafe_count, 0);
    // the vehicle really went round: it passed through (-1, 0) and (0, 1)
    let near = |p: Vec3| log.rows.iter().any(|r| (Vec3::from(r.pos) - p).norm() < 0.01);
    assert!(near(Vec3::new(-1.0, 0.0, 1.0)) && near(Vec3::new(0.0, 1.0, 1.0)));
    // and the fixed-pitch vehicle, about six times slower in attitude, within 5 mm
    let log = fly(
        &fixed_pitch(),
        &c,
        &SimOptions {
            settle_time: 0.0,
            ..Default::default()
        },
    );
    assert!(log.summary.pos_err_rms < 5e-3, "{:?}", log.summary);
}

#[test]
fn smooth_step_is_tracked_without_overshoot() {
    // GIVEN a 1 m hover-to-hover step along x in 2 s (9th-order polynomial, Eqs. 23-24)
    // WHEN the variable-pitch vehicle flies it and settles 1 s THEN the RMS error is
    // below 5 mm (peak acceleration 1.9 m/s^2, snap up to 30 m/s^4: the same
    // angular-acceleration argument as the circle gives a few mm), overshoot below 0.5 %,
    // and it ends within 1 mm of the target.
    let cfg = variable_pitch();
    let s = SmoothStep::new(Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 1.0), 2.0);
    let log = fly(&cfg, &s, &SimOptions::default());
    let su = &log.summary;
    assert!(su.pos_err_rms < 5e-3 && su.pos_err_final < 1e-3, "{su:?}");
    assert!(su.overshoot_pct.unwrap() < 0.5, "{su:?}");
}

#[test]
fn variable_pitch_climbs_with_far_less_overshoot_than_fixed_pitch() {
    // GIVEN the Fig. 6 experiment: a 1 m climb (z 0.5 -> 1.5 m) in 0.78 s, the
    // variable-pitch minimum time of Fig. 5, flown by both vehicles
    // WHEN flown THEN variable pitch overshoots less than 2 % while fixed pitch, which
    // cannot push below f_min to brake, overshoots at least five times as much (the
    // paper measured 1 % and 60 %).
    let s = SmoothStep::new(Vec3::new(0.0, 0.0, 0.5), Vec3::new(0.0, 0.0, 1.5), 0.78);
    let vp = fly(&variable_pitch(), &s, &SimOptions::default()).summary;
    let fp = fly(&fixed_pitch(), &s, &SimOptions::default()).summary;
    let (ov, of) = (vp.overshoot_pct.unwrap(), fp.overshoot_pct.unwrap());
    assert!(ov < 2.0 && of > 5.0 * ov && of > 5.0, "vp {ov} %, fp {of} %");
    // variable pitch used negative thrust to brake; fixed pitch sat on f_min instead
    assert!(vp.cmd_thrust_min.iter().all(|f| *f < 0.0), "{vp:?}");
    assert!(fp.cmd_thrust_min.iter().all(|f| *f == 0.15), "{fp:?}");
}

#[test]
fn large_initial_error_converges_without_nan() {
    // GIVEN either vehicle 3 m sideways and 2 m below the hover point, tilted 0.8 rad,
    // yawed 1 rad off and tumbling at (3, -2, 1) rad/s
    // WHEN it flies 15 s of hover THEN every logged value stays finite, no controller
    // step fails, it loses less than 1.5 m of height on the way, and it ends within
    // 1 cm of the reference.
    for cfg in [variable_pitch(), fixed_pitch()] {
        let mut st = PlantState::hover(&cfg.vehicle, Vec3::new(3.0, -1.0, -1.0), 1.0);
        st.q = Quat::from_euler(0.7, -0.4, 1.0);
        st.omega = Vec3::new(3.0, -2.0, 1.0);
        let h = Hover::new(Vec3::new(0.0, 0.0, 1.0), 0.0, 1.0, 15.0);
        let log = fly(
            &cfg,
            &h,
            &SimOptions {
                initial_state: Some(st),
                log_decimation: 10,
                ..Default::default()
            },
        );
        let name = &cfg.vehicle.name;
        assert!(all_finite(&log), "{name}");
        assert_eq!(log.summary.failsafe_count, 0);
        let zmin = log.rows.iter().map(|r| r.pos[2]).fold(f64::INFINITY, f64::min);
        assert!(zmin > -2.5, "{name}: fell to z = {zmin}");
        assert!(log.summary.pos_err_final < 1e-2, "{name}: {:?}", log.summary);
    }
}

#[test]
fn fixed_pitch_never_commands_below_f_min() {
    // GIVEN the fixed-pitch vehicle and a 1 m descent in 0.6 s, which asks for
    // decelerations beyond what f_min = 0.15 N allows (and accelerations down near g)
    // WHEN flown THEN no motor command is ever below f_min (nor above f_max), although
    // the commands do reach f_min (the test is not vacuous), and the actual thrusts stay
    // above f_min too (a first-order lag never passes its input).
    let cfg = fixed_pitch();
    let s = SmoothStep::new(Vec3::new(0.0, 0.0, 1.5), Vec3::new(0.0, 0.0, 0.5), 0.6);
    let log = fly(&cfg, &s, &SimOptions::default());
    let (lo, hi) = (cfg.vehicle.actuator.f_min, cfg.vehicle.actuator.f_max);
    for r in &log.rows {
        assert!(
            r.motor_cmd.iter().all(|f| *f >= lo && *f <= hi),
            "t = {}: {:?}",
            r.t,
            r.motor_cmd
        );
        assert!(r.motor_thrust.iter().all(|f| *f >= lo - 1e-12));
    }
    assert!(
        log.summary.cmd_thrust_min.contains(&lo) && log.summary.time_at_bound > 0.0,
        "{:?}",
        log.summary
    );
    // the open-loop prediction does want less than f_min: that is what the clamp removed
    let predicted_min = log
        .rows
        .iter()
        .flat_map(|r| r.motor_predicted)
        .filter(|f| f.is_finite())
        .fold(f64::INFINITY, f64::min);
    assert!(predicted_min < lo, "{predicted_min}");
}

/// A hover reference whose samples are NaN for 0.1 s (a broken reference source).
struct Glitchy(Hover);

impl Reference for Glitchy {
    fn sample(&self, t: f64) -> FlatOutput {
        let mut s = self.0.sample(t);
        if (1.0..1.1).contains(&t) {
            s.acc.x = f64::NAN;
        }
        s
    }
    fn duration(&self) -> f64 {
        self.0.duration()
    }
}

#[test]
fn failsafe_keeps_the_last_command_and_counts_it() {
    // GIVEN a hover reference that is NaN between 1.0 s and 1.1 s WHEN flown THEN the
    // ten position-loop steps in that window fail and are counted, the last attitude
    // command is kept (the vehicle keeps hovering within 1 um) and the flight goes on.
    let cfg = variable_pitch();
    let r = Glitchy(Hover::new(Vec3::new(0.0, 0.0, 1.0), 0.0, 1.0, 3.0));
    let log = fly(&cfg, &r, &SimOptions::default());
    let s = &log.summary;
    assert_eq!(
        (s.outer_failsafes, s.inner_failsafes, s.failsafe_count),
        (10, 0, 10)
    );
    assert!(all_finite(&log) && s.pos_err_max < 1e-6, "{s:?}");
}

#[test]
fn summary_agrees_with_the_log_rows() {
    // GIVEN a logged flight (every tick) WHEN the RMS and the overshoot are recomputed
    // from the rows by the definitions in FlightSummary's docs THEN they agree.
    let cfg = fixed_pitch();
    let (a, b) = (Vec3::new(0.0, 0.0, 0.5), Vec3::new(0.0, 0.0, 1.5));
    let s = SmoothStep::new(a, b, 0.78);
    let log = fly(&cfg, &s, &SimOptions::default());
    let n = log.rows.len() as f64;
    let rms = (log.rows.iter().map(|r| err(r).powi(2)).sum::<f64>() / n).sqrt();
    let peak = log
        .rows
        .iter()
        .map(|r| r.pos[2])
        .fold(f64::NEG_INFINITY, f64::max);
    let overshoot = 100.0 * (peak - b.z).max(0.0) / (b - a).norm();
    let su = &log.summary;
    assert!((su.pos_err_rms - rms).abs() < 1e-12 && (su.overshoot_pct.unwrap() - overshoot).abs() < 1e-9);
    let at_bound = log
        .rows
        .iter()
        .filter(|r| r.motor_cmd.iter().any(|f| *f == 0.15 || *f == 3.0))
        .count();
    assert!((su.time_at_bound - at_bound as f64 * 1e-3).abs() < 1e-9);
    // and a hover (start = end) has no overshoot
    let h = fly(&cfg, &Hover::new(a, 0.0, 1.0, 0.5), &SimOptions::default());
    assert_eq!(h.summary.overshoot_pct, None);
}
