//! Sec. IV.A minimum time: tests against independent oracles (closed forms, brute force,
//! dense re-checks written here, not the optimiser's own numbers).

use aerobat_model::flatness::{invert, FlatnessError};
use aerobat_model::VehicleParams;
use aerobat_planner::{
    minimum_time, predicted_motor_thrusts, thrust_extremes, AttitudeConstraint, MinTimeOptions, PathSpec,
    PlanError, Trajectory, Waypoint,
};

/// The shipped vehicle files' `[vehicle]` tables.
fn vehicle(file: &str) -> VehicleParams {
    let path = format!("{}/../../config/vehicles/{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let v: toml::Value = toml::from_str(&text).unwrap();
    let p: VehicleParams = v["vehicle"].clone().try_into().unwrap();
    p.validate().unwrap();
    p
}
fn vp() -> VehicleParams {
    vehicle("acl-variable-pitch.toml")
}
fn fp() -> VehicleParams {
    vehicle("acl-fixed-pitch.toml")
}

fn wp(p: [f64; 3]) -> Waypoint {
    Waypoint {
        position: p,
        ..Default::default()
    }
}

/// Vertical hover-to-hover climb of `height` m through `interior` equally spaced waypoints.
fn climb(height: f64, interior: usize) -> PathSpec {
    let n = interior + 1;
    let w: Vec<Waypoint> = (0..=n)
        .map(|i| wp([0.0, 0.0, height * i as f64 / n as f64]))
        .collect();
    PathSpec::from_waypoints(&w, 9.81).unwrap()
}

/// A planar 3-waypoint path at constant height (two segments, a turn in the middle).
fn planar() -> PathSpec {
    PathSpec::from_waypoints(
        &[wp([0.0, 0.0, 1.0]), wp([1.0, 0.6, 1.0]), wp([2.0, 0.0, 1.0])],
        9.81,
    )
    .unwrap()
}

/// Oracle for vertical paths: all four motors equal, `4 f = m (g + z'')` (no moments).
fn vertical_motor(v: &VehicleParams, acc_z: f64) -> f64 {
    0.25 * v.mass * (v.gravity + acc_z)
}

/// Dense oracle for any path without free fall or a downward force: motor thrust range
/// from `flatness::invert` at `per_segment` samples per segment.
fn dense_range(tr: &Trajectory, v: &VehicleParams, per_segment: usize) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in &tr.segments {
        for i in 0..=per_segment {
            let t = s.start + s.duration * i as f64 / per_segment as f64;
            let m = invert(&tr.sample(t), v, 1e-9).expect("regular sample").motors;
            for f in m {
                lo = lo.min(f);
                hi = hi.max(f);
            }
        }
    }
    (lo, hi)
}

/// As [`dense_range`], skipping samples in free fall (`||F|| < 1e-6 N`, where the
/// attitude is undefined; the neighbouring samples carry the thrust's finite limit).
fn dense_range_skipping_free_fall(tr: &Trajectory, v: &VehicleParams, per_segment: usize) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in &tr.segments {
        for i in 0..=per_segment {
            let t = s.start + s.duration * i as f64 / per_segment as f64;
            let st = match invert(&tr.sample(t), v, 1e-6) {
                Ok(st) => st,
                Err(FlatnessError::FreeFall(_)) => continue,
                Err(e) => panic!("t = {t}: {e}"),
            };
            for f in st.motors {
                lo = lo.min(f);
                hi = hi.max(f);
            }
        }
    }
    (lo, hi)
}

/// Dense oracle for vertical paths (the formula above): (min motor, max motor, min acc_z).
fn dense_vertical(tr: &Trajectory, v: &VehicleParams, per_segment: usize) -> (f64, f64, f64) {
    let (mut lo, mut hi, mut amin) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY);
    for s in &tr.segments {
        for i in 0..=per_segment {
            let a = tr
                .sample(s.start + s.duration * i as f64 / per_segment as f64)
                .acc;
            assert!(a.x == 0.0 && a.y == 0.0, "the climb stays vertical");
            let f = vertical_motor(v, a.z);
            lo = lo.min(f);
            hi = hi.max(f);
            amin = amin.min(a.z);
        }
    }
    (lo, hi, amin)
}

/// `s''(u)` of the 9th-order smoothstep `s = 126u^5 - 420u^6 + 540u^7 - 315u^8 + 70u^9`,
/// differentiated here term by term, and `s'''`.
fn s2(u: f64) -> f64 {
    126.0 * 20.0 * u.powi(3) - 420.0 * 30.0 * u.powi(4) + 540.0 * 42.0 * u.powi(5) - 315.0 * 56.0 * u.powi(6)
        + 70.0 * 72.0 * u.powi(7)
}
fn s3(u: f64) -> f64 {
    126.0 * 60.0 * u.powi(2) - 420.0 * 120.0 * u.powi(3) + 540.0 * 210.0 * u.powi(4)
        - 315.0 * 336.0 * u.powi(5)
        + 70.0 * 504.0 * u.powi(6)
}
fn s4(u: f64) -> f64 {
    126.0 * 120.0 * u - 420.0 * 360.0 * u.powi(2) + 540.0 * 840.0 * u.powi(3) - 315.0 * 1680.0 * u.powi(4)
        + 70.0 * 3024.0 * u.powi(5)
}

/// Extreme of `s''` near `u0`: Newton on `s''' = 0`.
fn s2_extreme(u0: f64) -> f64 {
    let mut u = u0;
    for _ in 0..50 {
        u -= s3(u) / s4(u);
    }
    s2(u)
}

#[test]
fn single_vertical_segment_matches_the_closed_form_optimum() {
    // GIVEN hover to hover 1 m up in one 9th-order segment: z = L s(t / T), all motors
    // equal, 4 f = m (g + L s''(u) / T^2)
    // WHEN the optimiser runs for variable pitch (f in [-3, 3] N) and fixed pitch
    // (f in [0.15, 3] N)
    // THEN T equals max(sqrt(L s''_max / (4 f_max / m - g)), sqrt(L |s''_min| / (g - 4 f_min / m)))
    // with s''_max / s''_min from dense sampling refined by Newton on s''' = 0 (both terms
    // exist whenever the vehicle can hover: 4 f_min / m < g < 4 f_max / m).
    let grid: Vec<f64> = (0..=10_000).map(|i| i as f64 / 10_000.0).collect();
    let umax = *grid.iter().max_by(|a, b| s2(**a).total_cmp(&s2(**b))).unwrap();
    let umin = *grid.iter().min_by(|a, b| s2(**a).total_cmp(&s2(**b))).unwrap();
    let (s2max, s2min) = (s2_extreme(umax), s2_extreme(umin));
    assert!(s2max > 9.0 && s2min < -9.0, "{s2max} {s2min}");
    let l = 1.0;
    for (name, v) in [("variable pitch", vp()), ("fixed pitch", fp())] {
        let (m, g) = (v.mass, v.gravity);
        let (lo, hi) = (v.actuator.f_min, v.actuator.f_max);
        let up = (l * s2max / (4.0 * hi / m - g)).sqrt();
        let down = (l * -s2min / (g - 4.0 * lo / m)).sqrt();
        let expect = up.max(down);
        let sol = minimum_time(&climb(l, 0), &v, &MinTimeOptions::default()).unwrap();
        let err = (sol.total_time - expect).abs() / expect;
        println!(
            "{name}: T = {:.6} s, closed form {expect:.6} s (accel bound {up:.4} s, decel bound {down:.4} s)",
            sol.total_time
        );
        assert!(err < 1e-5, "{name}: {} vs {expect}", sol.total_time);
    }
}

/// Minimal feasible common scale of `ratios` by bisection against `feasible`.
fn min_scale(spec: &PathSpec, ratios: &[f64], feasible: &dyn Fn(&Trajectory) -> bool) -> f64 {
    let total: f64 = ratios.iter().sum();
    let times = |c: f64| ratios.iter().map(|r| r / total * c).collect::<Vec<_>>();
    // the closed form refuses some very uneven durations (see the report): infeasible here
    let ok = |c: f64| spec.solve(&times(c)).is_ok_and(|tr| feasible(&tr));
    let (mut lo, mut hi) = (0.05, 0.1);
    while !ok(hi) {
        if hi > 100.0 {
            return f64::INFINITY;
        }
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if ok(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

/// Brute force over duration ratios: a grid on the simplex, then grids of shrinking step
/// around the best point. Returns (best total time, its ratios).
fn brute_force(spec: &PathSpec, feasible: &dyn Fn(&Trajectory) -> bool) -> (f64, Vec<f64>) {
    let n = spec.segments();
    assert!(n == 2 || n == 3);
    let eval = |r: &[f64]| min_scale(spec, r, feasible);
    let mut best = (f64::INFINITY, vec![]);
    let consider = |r: Vec<f64>, best: &mut (f64, Vec<f64>)| {
        if r.iter().all(|v| *v > 0.005) {
            let t = eval(&r);
            if t < best.0 {
                *best = (t, r);
            }
        }
    };
    let step = 0.05;
    let k = (1.0 / step) as usize;
    for i in 1..k {
        if n == 2 {
            consider(vec![i as f64 * step, 1.0 - i as f64 * step], &mut best);
        } else {
            for j in 1..k - i {
                let (a, b) = (i as f64 * step, j as f64 * step);
                consider(vec![a, b, 1.0 - a - b], &mut best);
            }
        }
    }
    let mut h = step;
    for _ in 0..4 {
        h /= 4.0;
        let c = best.1.clone();
        for di in -4i32..=4 {
            for dj in -4i32..=4 {
                if n == 2 && dj != 0 {
                    continue;
                }
                let a = c[0] + di as f64 * h;
                let r = if n == 2 {
                    vec![a, 1.0 - a]
                } else {
                    vec![a, c[1] + dj as f64 * h, 1.0 - a - c[1] - dj as f64 * h]
                };
                consider(r, &mut best);
            }
        }
    }
    best
}

#[test]
fn small_problems_match_brute_force() {
    // GIVEN small problems (a 1 m climb with one interior waypoint, two segments; the same
    // climb with two interior waypoints, three segments; a planar 3-waypoint path at constant
    // height, two segments) on both vehicles
    // WHEN the optimiser runs, and independently a brute force over the duration ratios finds
    // for each ratio the smallest feasible common scale (bisection on a dense check written
    // here: 300 samples per segment, vertical formula or flatness::invert)
    // THEN the optimiser's total time is within 1 % of the brute-force optimum and not worse
    // than it (beyond 2e-4 relative: the brute force samples 300 points per segment, so it
    // accepts paths up to its sampling error above the bounds).
    let planar = planar();
    let cases = [
        ("climb, 2 segments", climb(1.0, 1), true),
        ("climb, 3 segments", climb(1.0, 2), true),
        ("planar, 2 segments", planar, false),
    ];
    for (vname, v) in [("VP", vp()), ("FP", fp())] {
        let (lo, hi) = (v.actuator.f_min, v.actuator.f_max);
        for (name, spec, vertical) in &cases {
            let feasible = |tr: &Trajectory| {
                let (a, b) = if *vertical {
                    let (a, b, _) = dense_vertical(tr, &v, 300);
                    (a, b)
                } else {
                    dense_range(tr, &v, 300)
                };
                a >= lo && b <= hi
            };
            let (bf, ratios) = brute_force(spec, &feasible);
            let sol = minimum_time(spec, &v, &MinTimeOptions::default()).unwrap();
            let gap = (sol.total_time - bf) / bf;
            println!("{vname} {name}: optimiser {:.6} s {:?}, brute force {bf:.6} s (ratios {ratios:.4?}), gap {:+.3e}", sol.total_time, sol.segment_times, gap);
            assert!(gap.abs() < 0.01, "{vname} {name}: {} vs {bf}", sol.total_time);
            assert!(
                gap < 2e-4,
                "{vname} {name}: optimiser {} worse than brute force {bf}",
                sol.total_time
            );
        }
    }
}

/// The Fig. 5 waypoints (see the test below for the choice).
fn fig5() -> PathSpec {
    climb(1.0, 2)
}

#[test]
fn fig5_variable_pitch_is_faster_because_it_brakes_harder_than_gravity() {
    // GIVEN the paper's Fig. 5 experiment: hover to hover 1 m up, same waypoints for both
    // modes. Two interior waypoints (1/3 m and 2/3 m) with free arrival times: the minimum
    // that lets the optimiser stretch the acceleration phase and shorten the braking phase
    // independently (the asymmetric curves of the paper); one interior waypoint only moves
    // the midpoint, more waypoints shorten the climbs a little further.
    // WHEN optimised for variable pitch (f in [-3, 3] N) and fixed pitch (f in [0.15, 3] N)
    // THEN the variable-pitch climb is shorter and decelerates faster than g somewhere
    // (acc_z < -9.81 m/s^2, negative thrust), while the fixed-pitch climb never asks for less
    // than f_min and never decelerates beyond g - 4 f_min / m (dense checks written here).
    let v = vp();
    let f = fp();
    let a = minimum_time(&fig5(), &v, &MinTimeOptions::default()).unwrap();
    let b = minimum_time(&fig5(), &f, &MinTimeOptions::default()).unwrap();
    let (vlo, vhi, vamin) = dense_vertical(&a.trajectory, &v, 2000);
    let (flo, fhi, famin) = dense_vertical(&b.trajectory, &f, 2000);
    println!(
        "Fig. 5: variable pitch {:.4} s {:.4?} (acc_z min {vamin:.2} m/s^2, motors {vlo:.3} .. {vhi:.3} N); fixed pitch {:.4} s {:.4?} (acc_z min {famin:.2} m/s^2, motors {flo:.3} .. {fhi:.3} N); paper: about 0.78 s and 0.95 s",
        a.total_time, a.segment_times, b.total_time, b.segment_times
    );
    assert!(a.total_time < b.total_time);
    assert!(
        vamin < -v.gravity,
        "variable pitch decelerates faster than g: {vamin}"
    );
    assert!(vlo < 0.0, "and uses reverse thrust: {vlo}");
    let tol = 1e-6;
    assert!(flo >= f.actuator.f_min - tol, "{flo}");
    assert!(
        famin >= -(f.gravity - 4.0 * f.actuator.f_min / f.mass) - 4.0 * tol / f.mass,
        "{famin}"
    );
    assert!(vhi <= v.actuator.f_max + tol && fhi <= f.actuator.f_max + tol);
    // the fixed-pitch climb is limited by braking: it touches f_min
    assert!(flo < f.actuator.f_min + 1e-3, "{flo}");
}

#[test]
fn returned_paths_stay_feasible_under_a_hundred_times_denser_check() {
    // GIVEN the optimised Fig. 5 climbs and a 3-D 6-waypoint path with yaw
    // WHEN the returned trajectories are re-checked at 3200 samples per segment (100 times
    // the default 32) with flatness::invert (or the vertical formula)
    // THEN every motor thrust is within the bounds up to 1e-6 N (the refinement of the
    // extremes converges to about 1e-9 in normalised time), and the reported extremes agree
    // with the dense ones to 1e-6 N.
    let tol = 1e-6;
    for v in [vp(), fp()] {
        let sol = minimum_time(&fig5(), &v, &MinTimeOptions::default()).unwrap();
        let (lo, hi, _) = dense_vertical(&sol.trajectory, &v, 3200);
        assert!(
            lo >= v.actuator.f_min - tol && hi <= v.actuator.f_max + tol,
            "{lo} {hi}"
        );
        assert!((sol.extremes.max.thrust - hi).abs() < tol && (sol.extremes.min.thrust - lo).abs() < tol);
    }
    let mut w: Vec<Waypoint> = [
        [0.0, 0.0, 1.0],
        [1.0, 0.5, 1.5],
        [2.0, -0.5, 1.2],
        [2.5, 1.0, 2.0],
        [1.0, 2.0, 1.0],
        [0.0, 0.0, 1.0],
    ]
    .iter()
    .map(|p| wp(*p))
    .collect();
    w[2].yaw_deg = Some(45.0);
    w[4].yaw_deg = Some(-30.0);
    let spec = PathSpec::from_waypoints(&w, 9.81).unwrap();
    for v in [vp(), fp()] {
        let sol = minimum_time(&spec, &v, &MinTimeOptions::default()).unwrap();
        let (lo, hi) = dense_range(&sol.trajectory, &v, 3200);
        assert!(
            lo >= v.actuator.f_min - tol && hi <= v.actuator.f_max + tol,
            "{lo} {hi}"
        );
        assert!(
            (sol.extremes.max.thrust - hi).abs() < tol,
            "{} {hi}",
            sol.extremes.max.thrust
        );
        // a time-optimal path saturates somewhere
        assert!(
            hi > v.actuator.f_max - 1e-4 || lo < v.actuator.f_min + 1e-4,
            "{lo} {hi}"
        );
    }
}

#[test]
fn thrust_reports_for_fixed_time_paths_match_dense_sampling() {
    // GIVEN fixed-time trajectories (a vertical single segment with known analytic thrust,
    // and the planar path) WHEN their predicted motor thrusts and extremes are reported
    // THEN the samples equal 4 f = m (g + L s''(t/T) / T^2) and the extremes agree with a
    // dense invert-based scan (value to 1e-6 N, time to 1e-3 s, same motor and segment).
    let v = vp();
    let (l, t) = (1.0, 1.2);
    let tr = climb(l, 0).solve(&[t]).unwrap();
    let samples = predicted_motor_thrusts(&tr, &v, 41).unwrap();
    assert_eq!(samples.len(), 41);
    for (ts, m) in &samples {
        let expect = vertical_motor(&v, l * s2(ts / t) / (t * t));
        for f in m {
            assert!((f - expect).abs() < 1e-9, "t={ts}: {f} vs {expect}");
        }
    }
    let planar = planar();
    let tr = planar.solve(&[1.1, 0.9]).unwrap();
    let ext = thrust_extremes(&tr, &v, 32).unwrap();
    let (mut best_hi, mut best_lo) = ((f64::NEG_INFINITY, 0.0, 0usize), (f64::INFINITY, 0.0, 0usize));
    for k in 0..=20_000 {
        let ts = tr.duration() * k as f64 / 20_000.0;
        let m = invert(&tr.sample(ts), &v, 1e-9).unwrap().motors;
        for (i, f) in m.iter().enumerate() {
            if *f > best_hi.0 {
                best_hi = (*f, ts, i);
            }
            if *f < best_lo.0 {
                best_lo = (*f, ts, i);
            }
        }
    }
    assert!(
        (ext.max.thrust - best_hi.0).abs() < 1e-6
            && (ext.max.time - best_hi.1).abs() < 1e-3
            && ext.max.motor == best_hi.2,
        "{ext:?} {best_hi:?}"
    );
    assert!(
        (ext.min.thrust - best_lo.0).abs() < 1e-6
            && (ext.min.time - best_lo.1).abs() < 1e-3
            && ext.min.motor == best_lo.2,
        "{ext:?} {best_lo:?}"
    );
    assert_eq!(ext.max.segment, tr.segment_at(ext.max.time));
    assert!(ext.violation(&v) < 0.0);
}

#[test]
fn same_input_gives_the_same_bits() {
    // GIVEN one problem WHEN optimised twice THEN the results are identical bit for bit.
    let a = minimum_time(&fig5(), &vp(), &MinTimeOptions::default()).unwrap();
    let b = minimum_time(&fig5(), &vp(), &MinTimeOptions::default()).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.total_time.to_bits(), b.total_time.to_bits());
}

#[test]
fn impossible_problems_are_reported_with_where_and_why() {
    // GIVEN a vehicle that cannot hover WHEN optimised THEN PlanError::Vehicle says so.
    let mut weak = vp();
    weak.actuator.f_max = 1.0;
    let e = minimum_time(&climb(1.0, 0), &weak, &MinTimeOptions::default()).unwrap_err();
    assert!(
        matches!(&e, PlanError::Vehicle(m) if m.contains("cannot hover")),
        "{e}"
    );

    // GIVEN an attitude constraint whose specific thrust exceeds 4 f_max / m (20.7 m/s^2)
    // THEN Infeasible names the waypoint and f_max.
    let mut w = vec![wp([0.0, 0.0, 1.0]), wp([1.0, 0.0, 1.5]), wp([2.0, 0.0, 1.0])];
    w[1].attitude = Some(AttitudeConstraint {
        roll_deg: 0.0,
        pitch_deg: 20.0,
        specific_thrust: 25.0,
    });
    let spec = PathSpec::from_waypoints(&w, 9.81).unwrap();
    let e = minimum_time(&spec, &vp(), &MinTimeOptions::default()).unwrap_err();
    assert!(
        matches!(&e, PlanError::Infeasible(m) if m.contains("waypoint 1") && m.contains("f_max")),
        "{e}"
    );

    // GIVEN the Fig. 2 free-fall inversion (free fall at the middle node, sigma -1 after it)
    // THEN the variable-pitch vehicle flies it, the fixed-pitch one is refused naming
    // f_min (it can neither reach zero thrust nor fly inverted).
    let mut w = vec![wp([0.0, 0.0, 1.0]), wp([0.2, 0.0, 1.27]), wp([0.4, 0.0, 1.0])];
    w[0].yaw_deg = Some(90.0); // the flip is a roll about the body x axis, across the motion
    w[1].free_fall = true;
    w[1].sigma = Some(-1);
    let spec = PathSpec::from_waypoints(&w, 9.81).unwrap();
    let ok = minimum_time(&spec, &vp(), &MinTimeOptions::default()).unwrap();
    assert!(ok.extremes.violation(&vp()) <= 1e-9 && ok.total_time > 0.0);
    let e = minimum_time(&spec, &fp(), &MinTimeOptions::default()).unwrap_err();
    assert!(
        matches!(&e, PlanError::Infeasible(m) if m.contains("f_min")),
        "{e}"
    );
    // and a free-fall node without inversion, fixed pitch: names the waypoint
    let mut w2 = w.clone();
    w2[1].sigma = None;
    w2[1].free_fall = true;
    let spec2 = PathSpec::from_waypoints(&w2, 9.81).unwrap();
    let e = minimum_time(&spec2, &fp(), &MinTimeOptions::default()).unwrap_err();
    assert!(
        matches!(&e, PlanError::Infeasible(m) if m.contains("waypoint 1") && m.contains("free-fall") && m.contains("f_min")),
        "{e}"
    );

    // GIVEN an interior jerk so large that no scale works (it grows with the scale and the
    // short scales are infeasible anyway) THEN Infeasible with the least violation found.
    let mut w3 = vec![wp([0.0, 0.0, 1.0]), wp([0.0, 0.0, 1.5]), wp([0.0, 0.0, 2.0])];
    w3[1].jerk = Some([0.0, 0.0, 5000.0]);
    let spec3 = PathSpec::from_waypoints(&w3, 9.81).unwrap();
    let e = minimum_time(&spec3, &vp(), &MinTimeOptions::default()).unwrap_err();
    assert!(
        matches!(&e, PlanError::Infeasible(m) if m.contains("least violation") && m.contains("motor")),
        "{e}"
    );

    // GIVEN an iteration limit too small THEN NoConvergence with the last feasible time.
    let e = minimum_time(
        &fig5(),
        &vp(),
        &MinTimeOptions {
            max_iterations: 1,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(
        matches!(&e, PlanError::NoConvergence(m) if m.contains("last feasible total time")),
        "{e}"
    );

    // GIVEN bad options THEN InvalidOption / BadTimes.
    let e = minimum_time(
        &fig5(),
        &vp(),
        &MinTimeOptions {
            samples_per_segment: 1,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(matches!(e, PlanError::InvalidOption(_)), "{e}");
    let e = minimum_time(
        &fig5(),
        &vp(),
        &MinTimeOptions {
            initial_times: Some(vec![1.0, -1.0, 1.0]),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(matches!(e, PlanError::BadTimes(_)), "{e}");
}

#[test]
fn fig2_flip_finds_its_narrow_window_of_feasible_times() {
    // GIVEN the Fig. 2 manoeuvre (hover to hover 0.4 m along x, free fall at the 0.27 m apex
    // with sigma switched to -1): a fixed interior acceleration, so the path is not
    // self-similar under time scaling and the flip at the apex is within the motor bounds
    // only for segment times of about 0.45 s to 0.55 s (shorter: too fast; longer: the
    // thrust passes zero with too little horizontal force and the attitude must turn over
    // almost instantly)
    // WHEN optimised (variable pitch)
    // THEN the result is in that window, faster than the paper's 1.06 s, feasible under a
    // dense check written here (20 000 samples per segment), and 1 % faster at the same
    // ratios is not.
    let mut w = vec![wp([0.0, 0.0, 1.0]), wp([0.2, 0.0, 1.27]), wp([0.4, 0.0, 1.0])];
    w[0].yaw_deg = Some(90.0);
    w[1].free_fall = true;
    w[1].sigma = Some(-1);
    let spec = PathSpec::from_waypoints(&w, 9.81).unwrap();
    let v = vp();
    let sol = minimum_time(&spec, &v, &MinTimeOptions::default()).unwrap();
    println!(
        "Fig. 2: {:.4} s {:?} (paper: about 1.06 s)",
        sol.total_time, sol.segment_times
    );
    assert!(
        sol.total_time > 0.8 && sol.total_time < 1.06,
        "{}",
        sol.total_time
    );
    let tol = 1e-6;
    let (lo, hi) = dense_range_skipping_free_fall(&sol.trajectory, &v, 20_000);
    assert!(
        lo >= v.actuator.f_min - tol && hi <= v.actuator.f_max + tol,
        "{lo} {hi}"
    );
    let faster: Vec<f64> = sol.segment_times.iter().map(|t| 0.99 * t).collect();
    let (lo, hi) = dense_range_skipping_free_fall(&spec.solve(&faster).unwrap(), &v, 2_000);
    assert!(lo < v.actuator.f_min || hi > v.actuator.f_max, "{lo} {hi}");
}

#[test]
fn initial_times_only_set_the_start() {
    // GIVEN start ratios far from the optimum WHEN optimised THEN the same local optimum
    // (to 1e-4) as from the default start, and the start itself was feasible and slower.
    let a = minimum_time(&fig5(), &vp(), &MinTimeOptions::default()).unwrap();
    let b = minimum_time(
        &fig5(),
        &vp(),
        &MinTimeOptions {
            initial_times: Some(vec![3.0, 1.0, 1.0]),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        (a.total_time - b.total_time).abs() < 1e-4 * a.total_time,
        "{} {}",
        a.total_time,
        b.total_time
    );
    assert!(b.initial_total_time > b.total_time);
}
