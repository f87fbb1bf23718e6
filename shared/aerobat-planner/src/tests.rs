//! Closed-form planner tests against independent oracles.

use super::*;
use crate::poly::{falling, NCOEF};
use aerobat_math::Vec3;
use nalgebra::{DMatrix, DVector};

fn wp(p: [f64; 3]) -> Waypoint {
    Waypoint {
        position: p,
        ..Default::default()
    }
}

/// k-th physical derivative of segment `s`, axis `ax`, at normalised `tau`.
fn deriv(tr: &Trajectory, s: usize, ax: usize, k: usize, tau: f64) -> f64 {
    let seg = &tr.segments[s];
    let c = &seg.coeffs[ax];
    let mut acc = 0.0;
    for i in (k..NCOEF).rev() {
        acc = acc * tau + falling(i, k) * c[i];
    }
    acc / seg.duration.powi(k as i32)
}

/// Second method: the paper's direct formulation, one dense system with 10 (n - 1)
/// unknowns (monomials per segment), solved by nalgebra's LU. Fixed derivative m at an
/// interior node replaces continuity of m by two value conditions and drops the highest
/// remaining continuity condition, as Sec. IV describes.
fn dense_oracle(spec: &PathSpec, times: &[f64], ax: usize) -> Vec<[f64; NCOEF]> {
    let nseg = times.len();
    let nn = nseg + 1;
    let nu = NCOEF * nseg;
    let mut a = DMatrix::<f64>::zeros(nu, nu);
    let mut b = DVector::<f64>::zeros(nu);
    let mut row = 0;
    let val = |node: usize, m: usize| -> f64 {
        if m == 0 {
            if ax == 3 {
                spec.nodes[node].yaw
            } else {
                spec.nodes[node].pos[ax]
            }
        } else if ax == 3 {
            0.0
        } else {
            spec.nodes[node].fixed[m - 1].map_or(0.0, |v| v[ax])
        }
    };
    // row helper: k-th physical derivative of segment s at tau
    let put = |a: &mut DMatrix<f64>, row: usize, s: usize, k: usize, tau: f64, w: f64| {
        for i in k..NCOEF {
            a[(row, s * NCOEF + i)] += w * falling(i, k) * tau.powi((i - k) as i32) / times[s].powi(k as i32);
        }
    };
    for m in 0..5 {
        put(&mut a, row, 0, m, 0.0, 1.0);
        b[row] = val(0, m);
        row += 1;
        put(&mut a, row, nseg - 1, m, 1.0, 1.0);
        b[row] = val(nn - 1, m);
        row += 1;
    }
    for j in 1..nn - 1 {
        put(&mut a, row, j - 1, 0, 1.0, 1.0);
        b[row] = val(j, 0);
        row += 1;
        put(&mut a, row, j, 0, 0.0, 1.0);
        b[row] = val(j, 0);
        row += 1;
        let fixed: Vec<usize> = if ax == 3 {
            vec![]
        } else {
            (1..=4)
                .filter(|&m| spec.nodes[j].fixed[m - 1].is_some())
                .collect()
        };
        // continuity orders 5..=8 dropped by the parity rule, written out independently
        let mut dropped: Vec<usize> = vec![];
        for &m in &fixed {
            let cands: Vec<usize> = (5..=8).rev().filter(|p| !dropped.contains(p)).collect();
            let p = cands
                .iter()
                .copied()
                .find(|p| (p + m) % 2 == 1)
                .unwrap_or(cands[0]);
            dropped.push(p);
        }
        for m in 1..=8 {
            if fixed.contains(&m) {
                put(&mut a, row, j - 1, m, 1.0, 1.0);
                b[row] = val(j, m);
                row += 1;
                put(&mut a, row, j, m, 0.0, 1.0);
                b[row] = val(j, m);
                row += 1;
            } else if !dropped.contains(&m) {
                put(&mut a, row, j - 1, m, 1.0, 1.0);
                put(&mut a, row, j, m, 0.0, -1.0);
                row += 1;
            }
        }
    }
    assert_eq!(row, nu);
    let x = a.lu().solve(&b).expect("oracle system solvable");
    (0..nseg)
        .map(|s| std::array::from_fn(|i| x[s * NCOEF + i]))
        .collect()
}

#[test]
fn single_segment_is_the_scaled_smoothstep() {
    // GIVEN hover at 0.5 m and hover at 1.5 m WHEN solved for T = 0.8 s THEN z(t) is the
    // 9th-order smoothstep (analytic) and the end derivatives 1-4 vanish.
    let spec = PathSpec::from_waypoints(&[wp([0.0, 0.0, 0.5]), wp([0.0, 0.0, 1.5])], 9.81).unwrap();
    let tr = spec.solve(&[0.8]).unwrap();
    for k in 0..=20 {
        let t = 0.04 * k as f64;
        let s = t / 0.8;
        let z = 0.5 + 126.0 * s.powi(5) - 420.0 * s.powi(6) + 540.0 * s.powi(7) - 315.0 * s.powi(8)
            + 70.0 * s.powi(9);
        assert!((tr.sample(t).pos.z - z).abs() < 1e-12, "t={t}");
    }
    let e = tr.sample(0.8);
    assert!(e.vel.norm() + e.acc.norm() + e.jerk.norm() + e.snap.norm() < 1e-9);
}

#[test]
fn interior_waypoints_are_c8_and_match_the_dense_formulation() {
    // GIVEN 6 waypoints in 3-D with yaw and uneven segment times WHEN solved THEN every
    // waypoint is hit, derivatives 1-8 are continuous at interior nodes, the ends are at
    // rest, and the coefficients equal those of the dense system (second method).
    let pts = [
        [0.0, 0.0, 1.0],
        [1.0, 0.5, 1.5],
        [2.0, -0.5, 1.2],
        [2.5, 1.0, 2.0],
        [1.0, 2.0, 1.0],
        [0.0, 0.0, 1.0],
    ];
    let mut wps: Vec<Waypoint> = pts.iter().map(|p| wp(*p)).collect();
    wps[2].yaw_deg = Some(45.0);
    wps[4].yaw_deg = Some(-30.0);
    let spec = PathSpec::from_waypoints(&wps, 9.81).unwrap();
    let times = [0.9, 1.7, 0.4, 2.2, 1.1];
    let tr = spec.solve(&times).unwrap();
    for j in 1..5 {
        for ax in 0..4 {
            for k in 0..=8 {
                let l = deriv(&tr, j - 1, ax, k, 1.0);
                let r = deriv(&tr, j, ax, k, 0.0);
                // the 8th derivative carries T^-8 scaling: looser relative bound
                let tol = if k == 8 { 1e-5 } else { 1e-7 };
                assert!(
                    (l - r).abs() < tol * (1.0 + l.abs()),
                    "node {j} axis {ax} deriv {k}: {l} vs {r}"
                );
            }
        }
        assert!((tr.sample(tr.segments[j].start).pos - Vec3::from(pts[j])).norm() < 1e-10);
    }
    for ax in 0..4 {
        let oracle = dense_oracle(&spec, &times, ax);
        for s in 0..5 {
            for i in 0..NCOEF {
                let (a, b) = (tr.segments[s].coeffs[ax][i], oracle[s][i]);
                assert!(
                    (a - b).abs() < 1e-7 * (1.0 + b.abs()),
                    "seg {s} axis {ax} c{i}: {a} vs {b}"
                );
            }
        }
    }
}

#[test]
fn fixed_interior_derivatives_hold_and_drop_the_highest_continuity() {
    // GIVEN a velocity and an acceleration fixed at interior waypoints WHEN solved THEN
    // the values hold, derivatives up to 8 - (number fixed) stay continuous, and the
    // result equals the dense formulation with the same dropped conditions.
    let mut wps = vec![
        wp([0.0, 0.0, 1.0]),
        wp([1.0, 0.0, 1.5]),
        wp([2.0, 1.0, 1.5]),
        wp([3.0, 1.0, 1.0]),
    ];
    wps[1].velocity = Some([1.5, 0.2, 0.0]);
    wps[2].acceleration = Some([0.0, -2.0, 1.0]);
    wps[2].jerk = Some([0.5, 0.0, 0.0]);
    let spec = PathSpec::from_waypoints(&wps, 9.81).unwrap();
    let times = [1.0, 1.3, 0.8];
    let tr = spec.solve(&times).unwrap();
    let v = tr.sample(1.0).vel;
    assert!((v - Vec3::new(1.5, 0.2, 0.0)).norm() < 1e-9);
    let a = tr.sample(2.3);
    assert!(
        (a.acc - Vec3::new(0.0, -2.0, 1.0)).norm() < 1e-8
            && (a.jerk - Vec3::new(0.5, 0.0, 0.0)).norm() < 1e-8
    );
    // node 1 (velocity fixed) drops order 8; node 2 (acceleration, jerk) drops 7 and 8
    for (j, top) in [(1usize, 7usize), (2, 6)] {
        for ax in 0..3 {
            for k in 0..=top {
                let l = deriv(&tr, j - 1, ax, k, 1.0);
                let r = deriv(&tr, j, ax, k, 0.0);
                assert!(
                    (l - r).abs() < 1e-7 * (1.0 + l.abs()),
                    "node {j} axis {ax} deriv {k}"
                );
            }
        }
    }
    for ax in 0..3 {
        let oracle = dense_oracle(&spec, &times, ax);
        for s in 0..3 {
            for i in 0..NCOEF {
                let (a, b) = (tr.segments[s].coeffs[ax][i], oracle[s][i]);
                assert!(
                    (a - b).abs() < 1e-7 * (1.0 + b.abs()),
                    "seg {s} axis {ax} c{i}: {a} vs {b}"
                );
            }
        }
    }
}

#[test]
fn fixed_acceleration_with_equal_times_is_not_singular() {
    // GIVEN an acceleration fixed at the middle of two equal segments (the case where
    // dropping plain order 8 is singular) WHEN solved THEN it solves, holds the value,
    // and matches the dense formulation.
    let mut wps = vec![wp([0.0, 0.0, 1.0]), wp([0.5, 0.0, 1.3]), wp([1.0, 0.0, 1.0])];
    wps[1].acceleration = Some([0.0, 0.0, -9.81]);
    let spec = PathSpec::from_waypoints(&wps, 9.81).unwrap();
    let tr = spec.solve(&[0.5, 0.5]).unwrap();
    assert!((tr.sample(0.5).acc - Vec3::new(0.0, 0.0, -9.81)).norm() < 1e-9);
    for ax in 0..3 {
        let oracle = dense_oracle(&spec, &[0.5, 0.5], ax);
        for s in 0..2 {
            for i in 0..NCOEF {
                assert!(
                    (tr.segments[s].coeffs[ax][i] - oracle[s][i]).abs() < 1e-7 * (1.0 + oracle[s][i].abs())
                );
            }
        }
    }
}

#[test]
fn attitude_constraint_gives_that_attitude() {
    // GIVEN a -90 deg roll constraint with yaw 90 deg WHEN solved THEN at the node the
    // attitude map of the controller (Eqs. 9-13) puts the body z axis where the roll says.
    let mut wps = vec![wp([0.0, 0.0, 1.0]), wp([1.0, 0.0, 1.5]), wp([2.0, 0.0, 1.0])];
    for w in wps.iter_mut() {
        w.yaw_deg = Some(90.0);
    }
    wps[1].attitude = Some(AttitudeConstraint {
        roll_deg: -90.0,
        pitch_deg: 0.0,
        specific_thrust: 12.0,
    });
    let spec = PathSpec::from_waypoints(&wps, 9.81).unwrap();
    let tr = spec.solve(&[1.0, 1.0]).unwrap();
    let s = tr.sample(1.0);
    let f = s.acc + Vec3::new(0.0, 0.0, 9.81);
    let q = aerobat_model::flatness::attitude_from_force(&f, s.sigma, s.yaw).unwrap();
    let want = aerobat_math::Quat::from_euler(-90f64.to_radians(), 0.0, 90f64.to_radians());
    assert!((q.body_z() - want.body_z()).norm() < 1e-9);
    assert!((f.norm() - 12.0).abs() < 1e-9);
    assert!(q.angle_to(&want) < 1e-6, "angle {}", q.angle_to(&want));
}

#[test]
fn free_fall_and_sigma_switch() {
    // GIVEN a free-fall node with sigma switched to -1 WHEN solved THEN the acceleration
    // there is -g, the segments after it are inverted, and the end hovers inverted.
    let mut wps = vec![wp([0.0, 0.0, 1.0]), wp([0.2, 0.0, 1.27]), wp([0.4, 0.0, 1.0])];
    wps[1].free_fall = true;
    wps[1].sigma = Some(-1);
    // heading 0: the thrust passes zero along the body x axis, a pitch flip -> refused
    let e = PathSpec::from_waypoints(&wps, 9.81)
        .unwrap()
        .solve(&[0.53, 0.53])
        .unwrap_err();
    assert!(e.to_string().contains("yaw_deg"), "{e}");
    for w in wps.iter_mut() {
        w.yaw_deg = Some(90.0);
    }
    let spec = PathSpec::from_waypoints(&wps, 9.81).unwrap();
    let tr = spec.solve(&[0.53, 0.53]).unwrap();
    assert!((tr.sample(0.53).acc - Vec3::new(0.0, 0.0, -9.81)).norm() < 1e-9);
    assert_eq!(tr.segments[0].sigma, 1.0);
    assert_eq!(tr.segments[1].sigma, -1.0);
    assert_eq!(tr.sample(5.0).sigma, -1.0);
    // and the commanded attitude is continuous through the switch (Eqs. 9-13 with sigma)
    let v = aerobat_model::flatness::attitude_from_force;
    let att = |t: f64| {
        let s = tr.sample(t);
        v(&(s.acc + Vec3::new(0.0, 0.0, 9.81)), s.sigma, s.yaw).unwrap()
    };
    let (a, b) = (att(0.53 - 1e-4), att(0.53 + 1e-4));
    assert!(a.angle_to(&b) < 0.05, "attitude jumps by {} rad", a.angle_to(&b));
}

#[test]
fn ill_posed_problems_are_reported() {
    let g = 9.81;
    // too few
    assert_eq!(
        PathSpec::from_waypoints(&[wp([0.0; 3])], g),
        Err(PlanError::TooFewWaypoints(1))
    );
    // non-finite
    let e = PathSpec::from_waypoints(&[wp([0.0; 3]), wp([f64::NAN, 0.0, 0.0])], g).unwrap_err();
    assert!(
        matches!(e, PlanError::BadWaypoint { index: 1, ref field, .. } if field == "position"),
        "{e}"
    );
    // repeated
    let e =
        PathSpec::from_waypoints(&[wp([0.0; 3]), wp([1.0, 0.0, 0.0]), wp([1.0, 0.0, 0.0])], g).unwrap_err();
    assert!(matches!(e, PlanError::BadWaypoint { index: 2, .. }), "{e}");
    // sigma switch without free fall
    let mut w = vec![wp([0.0; 3]), wp([1.0, 0.0, 0.0]), wp([2.0, 0.0, 0.0])];
    w[1].sigma = Some(-1);
    let e = PathSpec::from_waypoints(&w, g).unwrap_err();
    assert!(e.to_string().contains("free_fall"), "{e}");
    // contradictory constraints
    let mut w = vec![wp([0.0; 3]), wp([1.0, 0.0, 0.0]), wp([2.0, 0.0, 0.0])];
    w[1].free_fall = true;
    w[1].acceleration = Some([0.0; 3]);
    assert!(PathSpec::from_waypoints(&w, g).is_err());
    let mut w = vec![wp([0.0; 3]), wp([1.0, 0.0, 0.0]), wp([2.0, 0.0, 0.0])];
    w[1].attitude = Some(AttitudeConstraint {
        roll_deg: 0.0,
        pitch_deg: 0.0,
        specific_thrust: -5.0,
    });
    assert!(PathSpec::from_waypoints(&w, g)
        .unwrap_err()
        .to_string()
        .contains("sign"));
    // bad times
    let spec = PathSpec::from_waypoints(&[wp([0.0; 3]), wp([1.0, 0.0, 0.0])], g).unwrap();
    assert!(matches!(spec.solve(&[0.0]), Err(PlanError::BadTimes(_))));
    assert!(matches!(
        spec.solve(&[f64::INFINITY]),
        Err(PlanError::BadTimes(_))
    ));
    assert!(matches!(spec.solve(&[1.0, 1.0]), Err(PlanError::BadTimes(_))));
    // overflow: absurd times give an error, not NaN
    let spec =
        PathSpec::from_waypoints(&[wp([0.0; 3]), wp([1.0, 0.0, 0.0]), wp([2.0, 0.0, 0.0])], g).unwrap();
    match spec.solve(&[1e-200, 1e200]) {
        Ok(tr) => assert!(tr
            .segments
            .iter()
            .all(|s| s.coeffs.iter().flatten().all(|c| c.is_finite()))),
        Err(e) => assert!(
            matches!(e, PlanError::Singular { .. } | PlanError::NotFinite),
            "{e}"
        ),
    }
}

#[test]
fn ten_thousand_segments_solve_and_stay_smooth() {
    // GIVEN 10001 waypoints on a helix WHEN solved THEN every node is hit and the
    // derivatives are continuous (the banded elimination is stable at scale).
    let n = 10_001;
    let wps: Vec<Waypoint> = (0..n)
        .map(|i| {
            let a = i as f64 * 0.3;
            wp([a.cos(), a.sin(), 1.0 + 0.01 * i as f64])
        })
        .collect();
    let spec = PathSpec::from_waypoints(&wps, 9.81).unwrap();
    let times: Vec<f64> = (0..n - 1).map(|i| 0.3 + 0.1 * ((i % 7) as f64)).collect();
    let tr = spec.solve(&times).unwrap();
    for j in (1..n - 1).step_by(997) {
        for k in 0..=8 {
            let l = deriv(&tr, j - 1, 0, k, 1.0);
            let r = deriv(&tr, j, 0, k, 0.0);
            assert!(
                (l - r).abs() < 1e-6 * (1.0 + l.abs()),
                "node {j} deriv {k}: {l} vs {r}"
            );
        }
        let p = tr.sample(tr.segments[j].start).pos;
        assert!((p - spec.nodes[j].pos).norm() < 1e-9);
    }
}

#[test]
fn very_uneven_segment_times_solve() {
    // GIVEN a climb through 1/3 and 2/3 m with durations 1 : 1 : 18 (and 1 : 1 : 100)
    // WHEN solved THEN it solves (no false "singular"), hits every waypoint and matches the
    // dense formulation.
    let wps = vec![
        wp([0.0; 3]),
        wp([0.0, 0.0, 1.0 / 3.0]),
        wp([0.0, 0.0, 2.0 / 3.0]),
        wp([0.0, 0.0, 1.0]),
    ];
    let spec = PathSpec::from_waypoints(&wps, 9.81).unwrap();
    for times in [[0.08, 0.08, 1.44], [0.02, 0.02, 2.0]] {
        let tr = spec.solve(&times).unwrap_or_else(|e| panic!("{times:?}: {e}"));
        for j in 1..3 {
            assert!((tr.sample(tr.segments[j].start).pos - spec.nodes[j].pos).norm() < 1e-9);
        }
        let oracle = dense_oracle(&spec, &times, 2);
        for s in 0..3 {
            for i in 0..NCOEF {
                let (a, b) = (tr.segments[s].coeffs[2][i], oracle[s][i]);
                assert!(
                    (a - b).abs() < 1e-6 * (1.0 + b.abs()),
                    "{times:?} seg {s} c{i}: {a} vs {b}"
                );
            }
        }
    }
}

/// A random mission: `n` waypoints on a wandering 3-D path with yaw, some interior
/// waypoints with a fixed velocity, acceleration, jerk or snap (as `mask` bits select),
/// and random segment times in [0.2, 2] s. Deterministic in `seed`.
fn random_mission(n: usize, seed: u64, fixed: bool) -> (PathSpec, Vec<f64>) {
    let mut rng = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = || {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut p = [0.0, 0.0, 1.0];
    let mut wps = Vec::with_capacity(n);
    for i in 0..n {
        let mut w = wp(p);
        w.yaw_deg = Some(360.0 * next() - 180.0);
        if fixed && i > 0 && i + 1 < n {
            let r = next();
            let v = [2.0 * next() - 1.0, 2.0 * next() - 1.0, 2.0 * next() - 1.0];
            if r < 0.15 {
                w.velocity = Some(v);
            } else if r < 0.3 {
                w.acceleration = Some(v);
            } else if r < 0.4 {
                w.jerk = Some(v);
                w.snap = Some([v[1], v[2], v[0]]);
            }
        }
        wps.push(w);
        for a in &mut p {
            *a += 2.0 * next() - 1.0;
        }
    }
    let spec = PathSpec::from_waypoints(&wps, 9.81).unwrap();
    let times = (0..n - 1).map(|_| 0.2 + 1.8 * next()).collect();
    (spec, times)
}

/// The inputs of `solve_axes` for `spec` as `PathSpec::solve` forms them, written out
/// here independently: (fixed-derivative mask, known values of x, y, z with 3 axes,
/// known values of yaw).
fn axis_structure(spec: &PathSpec) -> (Vec<u8>, Vec<f64>, Vec<f64>) {
    let nn = spec.nodes.len();
    let mut mask = vec![0u8; nn];
    let mut known = vec![0.0; nn * 5 * 3];
    let mut ky = vec![0.0; nn * 5];
    for (j, node) in spec.nodes.iter().enumerate() {
        for k in 0..4 {
            if let Some(v) = node.fixed[k] {
                mask[j] |= 1 << k;
                for ax in 0..3 {
                    known[(j * 5 + k + 1) * 3 + ax] = v[ax];
                }
            }
        }
        for ax in 0..3 {
            known[j * 15 + ax] = node.pos[ax];
        }
        ky[j * 5] = node.yaw;
    }
    mask[0] = crate::solve::ALL_FIXED;
    mask[nn - 1] = crate::solve::ALL_FIXED;
    (mask, known, ky)
}

#[test]
fn fast_solve_reproduces_the_straightforward_elimination_bit_for_bit() {
    // GIVEN random missions (2 to 40 waypoints, with and without fixed interior
    // derivatives, yaw solved with x, y, z or on its own)
    for seed in 0..300u64 {
        let n = 2 + (seed as usize * 7) % 39;
        let (spec, times) = random_mission(n, seed, seed % 2 == 0);
        // WHEN solved by the fast path (PathSpec::solve) THEN every coefficient equals,
        // bit for bit, the one of the former assembly and pivoted elimination
        // (`solve_reference`, second implementation) for the same structure
        let tr = spec.solve(&times).unwrap();
        let nn = n;
        let (mask, known, ky) = axis_structure(&spec);
        let mut ymask = vec![0u8; nn];
        ymask[0] = crate::solve::ALL_FIXED;
        ymask[nn - 1] = crate::solve::ALL_FIXED;
        let c3 = crate::solve_reference::solve_axes(&times, &mask, &known, 3).unwrap();
        let cy = crate::solve_reference::solve_axes(&times, &ymask, &ky, 1).unwrap();
        let interior_free = mask[1..nn - 1].iter().all(|&m| m == 0);
        if interior_free {
            // one elimination for all four axes, as PathSpec::solve does
            let mut k4 = vec![0.0; nn * 5 * 4];
            for r in 0..nn * 5 {
                k4[r * 4..r * 4 + 3].copy_from_slice(&known[r * 3..r * 3 + 3]);
                k4[r * 4 + 3] = ky[r];
            }
            let c4 = crate::solve_reference::solve_axes(&times, &mask, &k4, 4).unwrap();
            for s in 0..n - 1 {
                for ax in 0..4 {
                    for i in 0..NCOEF {
                        assert_eq!(
                            tr.segments[s].coeffs[ax][i].to_bits(),
                            c4[s * 4 + ax][i].to_bits(),
                            "seed {seed} seg {s} axis {ax} c{i}"
                        );
                    }
                }
            }
        } else {
            for s in 0..n - 1 {
                for i in 0..NCOEF {
                    for ax in 0..3 {
                        assert_eq!(
                            tr.segments[s].coeffs[ax][i].to_bits(),
                            c3[s * 3 + ax][i].to_bits(),
                            "seed {seed} seg {s} axis {ax} c{i}"
                        );
                    }
                    assert_eq!(tr.segments[s].coeffs[3][i].to_bits(), cy[s][i].to_bits());
                }
            }
        }
        // AND every coefficient matches the dense formulation (second method, nalgebra's
        // LU on the 10 (n - 1) monomial unknowns) to 1e-7 of the segment's largest one
        // (durations differing tenfold make the dense system's 8th-order rows differ by
        // 1e8 in scale: its own rounding error reaches 1e-9)
        if n <= 12 {
            for ax in 0..4 {
                let oracle = dense_oracle(&spec, &times, ax);
                for s in 0..n - 1 {
                    let big = oracle[s].iter().fold(1.0f64, |m, v| m.max(v.abs()));
                    for i in 0..NCOEF {
                        let (a, b) = (tr.segments[s].coeffs[ax][i], oracle[s][i]);
                        assert!(
                            (a - b).abs() <= 1e-7 * big,
                            "seed {seed} seg {s} axis {ax} c{i}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn value_sensitivities_match_central_differences() {
    // GIVEN random missions (with and without fixed interior derivatives)
    for seed in 0..40u64 {
        let n = 3 + (seed as usize * 5) % 14;
        let (spec, times) = random_mission(n, 1000 + seed, seed % 2 == 0);
        // durations within [0.5, 1.5] s: tenfold ratios would make the difference
        // quotient's own rounding error (cond ~1e8 / h) larger than the tolerance
        let times: Vec<f64> = times.iter().map(|t| 0.5 + (t - 0.2) / 1.8).collect();
        let (mask, known, _) = axis_structure(&spec);
        let sys = crate::solve::System::new(&times, &mask, &known, 3).unwrap();
        let mut dv = Vec::new();
        for seg in 0..n - 1 {
            // WHEN the node values' sensitivity to ln t_seg comes from implicit
            // differentiation through the factored band system
            sys.value_sensitivity(seg, &mut dv);
            // THEN it matches a central difference of two fresh solves (independent:
            // no factors shared), h = 1e-4 in ln t
            let h = 1e-4;
            let at = |s: f64| {
                let mut t = times.clone();
                t[seg] *= s.exp();
                crate::solve::System::new(&t, &mask, &known, 3)
                    .unwrap()
                    .values()
                    .to_vec()
            };
            let (vp, vm) = (at(h), at(-h));
            let scale = vp.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for i in 0..dv.len() {
                let fd = (vp[i] - vm[i]) / (2.0 * h);
                assert!(
                    (dv[i] - fd).abs() <= 1e-6 * scale,
                    "seed {seed} seg {seg} entry {i}: {} vs {fd}",
                    dv[i]
                );
            }
            // and a fixed value (positions, fixed derivatives) does not move
            for j in 0..n {
                for m in 0..5 {
                    if m == 0 || mask[j] & (1 << (m - 1)) != 0 {
                        assert!((0..3).all(|ax| dv[(j * 5 + m) * 3 + ax] == 0.0));
                    }
                }
            }
        }
    }
}

/// A random problem for `System::new` with free interior nodes: `nseg` segments, `nrhs`
/// axes, durations in [0.2, 2] s or (`wide`) log-uniform in [0.02, 2] s (neighbouring
/// ratios up to 100: pivoting at work, and some singular systems), known values in
/// [-5, 5] with some exact zeros of either sign.
fn random_free_problem(
    nseg: usize,
    nrhs: usize,
    wide: bool,
    rng: &mut impl FnMut() -> f64,
) -> (Vec<f64>, Vec<u8>, Vec<f64>) {
    let times = (0..nseg)
        .map(|_| {
            if wide {
                0.02 * 100f64.powf(rng())
            } else {
                0.2 + 1.8 * rng()
            }
        })
        .collect();
    let mut mask = vec![0u8; nseg + 1];
    mask[0] = crate::solve::ALL_FIXED;
    mask[nseg] = crate::solve::ALL_FIXED;
    let known = (0..(nseg + 1) * 5 * nrhs)
        .map(|_| match rng() {
            u if u < 0.05 => 0.0,
            u if u < 0.1 => -0.0,
            _ => 10.0 * rng() - 5.0,
        })
        .collect();
    (times, mask, known)
}

#[test]
fn block_elimination_reproduces_the_band_elimination_bit_for_bit() {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut rng = move || {
        // splitmix64, uniform in [0, 1)
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let counts = [
        1usize, 2, 3, 4, 5, 6, 7, 8, 9, 10, 13, 17, 31, 64, 100, 257, 1000, 3000,
    ];
    let (mut solved, mut singular) = (0, 0);
    let mut dv = (Vec::new(), Vec::new());
    for &nseg in &counts {
        let reps = if nseg <= 100 { 12 } else { 2 };
        for rep in 0..reps {
            for nrhs in [1, 3, 4] {
                // GIVEN a random problem with free interior nodes
                let wide = rep % 3 == 2;
                let (times, mask, known) = random_free_problem(nseg, nrhs, wide, &mut rng);
                let what = format!("nseg {nseg} rep {rep} nrhs {nrhs}");
                // WHEN solved by the specialised elimination and by the generic band one
                let fast = crate::solve::System::new(&times, &mask, &known, nrhs);
                let band = crate::solve::System::new_band(&times, &mask, &known, nrhs);
                // THEN both fail alike, or the node values, the coefficients and the
                // sensitivities agree bit for bit
                let (fast, band) = match (fast, band) {
                    (Err(a), Err(b)) => {
                        assert_eq!(a, b, "{what}");
                        singular += 1;
                        continue;
                    }
                    (Ok(a), Ok(b)) => (a, b),
                    (a, b) => panic!("{what}: {:?} vs {:?}", a.err(), b.err()),
                };
                solved += 1;
                assert_eq!(fast.is_block(), nseg > 1, "{what}: the specialised path is taken");
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(fast.values()), bits(band.values()), "{what}: values");
                match (fast.coefficients(), band.coefficients()) {
                    (Ok(a), Ok(b)) => assert!(
                        a.iter().zip(&b).all(|(a, b)| bits(a) == bits(b)),
                        "{what}: coefficients"
                    ),
                    (a, b) => assert_eq!(a.err(), b.err(), "{what}: coefficients"),
                }
                for seg in (0..nseg).step_by(1 + nseg / 8) {
                    fast.value_sensitivity(seg, &mut dv.0);
                    band.value_sensitivity(seg, &mut dv.1);
                    assert_eq!(bits(&dv.0), bits(&dv.1), "{what}: sensitivity to segment {seg}");
                }
                fast.recycle();
                band.recycle();
            }
        }
    }
    // AND the cases exercise both outcomes
    assert!(
        solved > 500 && singular > 0,
        "solved {solved}, singular {singular}"
    );
}
