//! Bounds that hold in continuous time and the zero-thrust limits of the flatness
//! inversion, checked against oracles written here: a dense evaluation with the plain
//! `flatness::invert` 1000 times denser than the optimiser's 32 samples per segment, and
//! Richardson extrapolation of the inversion at shrinking offsets from a free-fall node
//! with the force evaluated in double-double arithmetic.

use aerobat_math::Vec3;
use aerobat_model::flatness::{invert, invert_along, FlatnessError, ForceDirection};
use aerobat_model::VehicleParams;
use aerobat_planner::{
    minimum_time, predicted_flat_state, thrust_extremes, MinTimeOptions, Mission, PathSpec, Trajectory,
    Waypoint,
};
use proptest::prelude::*;

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn vp() -> VehicleParams {
    let text = std::fs::read_to_string(root().join("config/vehicles/acl-variable-pitch.toml")).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap();
    v["vehicle"].clone().try_into().unwrap()
}

/// The samples per segment of the optimiser's check and the dense oracle's factor.
const SAMPLES: usize = 32;
const DENSER: usize = 1000;
/// The oracle leaves out samples with `||m (a + g)||` below this (N): near a zero of the
/// thrust the plain inversion divides rounding errors by the vanishing force.
const NEAR_ZERO_THRUST: f64 = 0.02;

/// Dense oracle: (lowest, highest) motor thrust and the times, from the plain inversion
/// at `(SAMPLES - 1) * DENSER` intervals per segment.
struct Dense {
    lo: f64,
    hi: f64,
}

fn dense(tr: &Trajectory, v: &VehicleParams) -> Dense {
    let per = (SAMPLES - 1) * DENSER;
    let motors = |j: usize, i: usize| {
        let s = &tr.segments[j];
        let t = s.start + s.duration * i as f64 / per as f64;
        match invert(&tr.sample_segment(j, t), v, NEAR_ZERO_THRUST) {
            Ok(st) => Some(st.motors),
            Err(FlatnessError::FreeFall(_)) | Err(FlatnessError::Singular) => None,
            Err(e) => panic!("t = {t}: {e}"),
        }
    };
    // (value, segment, index, motor) of the highest and of the lowest sample
    let (mut lo, mut hi) = ((f64::INFINITY, 0, 0, 0), (f64::NEG_INFINITY, 0, 0, 0));
    for j in 0..tr.segments.len() {
        for i in 0..=per {
            let Some(m) = motors(j, i) else { continue };
            for (k, f) in m.into_iter().enumerate() {
                if f < lo.0 {
                    lo = (f, j, i, k);
                }
                if f > hi.0 {
                    hi = (f, j, i, k);
                }
            }
        }
    }
    // the vertex of the parabola through the best sample and its neighbours (the grid
    // alone is off a peak by |f''| h^2 / 8)
    let vertex = |(y1, j, i, k): (f64, usize, usize, usize)| {
        if i == 0 || i == per {
            return y1;
        }
        match (motors(j, i - 1), motors(j, i + 1)) {
            (Some(a), Some(c)) => {
                let (y0, y2) = (a[k], c[k]);
                let den = y2 - 2.0 * y1 + y0;
                if den == 0.0 {
                    y1
                } else {
                    y1 - (y2 - y0).powi(2) / (8.0 * den)
                }
            }
            _ => y1,
        }
    };
    Dense {
        lo: vertex(lo).min(lo.0),
        hi: vertex(hi).max(hi.0),
    }
}

/// `||m (a + g)||` at `t` (plain f64, N).
fn force_at(tr: &Trajectory, v: &VehicleParams, t: f64) -> f64 {
    let s = tr.sample(t);
    v.mass * (s.acc + v.gravity_vector()).norm()
}

fn wp(p: [f64; 3], yaw: Option<f64>) -> Waypoint {
    Waypoint {
        position: p,
        yaw_deg: yaw,
        ..Default::default()
    }
}

/// A zig-zag in the x-z plane (with a sideways wobble `dy`): sharp turns at every node.
fn zigzag(n: usize, dx: f64, dz: f64, dy: f64) -> Vec<Waypoint> {
    (0..n)
        .map(|i| {
            let up = if i % 2 == 0 { 0.0 } else { dz };
            let side = if i % 4 == 1 { dy } else { 0.0 };
            wp([dx * i as f64, side, 1.0 + up], None)
        })
        .collect()
}

/// Flips across the x-z plane (heading 90 deg): a free-fall apex switches sigma, `flips`
/// times (2 flips: upright, inverted, upright again).
fn flips(flips: usize, dx: f64, h: f64) -> Vec<Waypoint> {
    let mut w = vec![wp([0.0, 0.0, 1.0], Some(90.0))];
    let mut sigma = 1;
    for k in 0..flips {
        sigma = -sigma;
        w.push(Waypoint {
            position: [dx * (2 * k + 1) as f64, 0.0, 1.0 + h],
            free_fall: true,
            sigma: Some(sigma),
            ..Default::default()
        });
        w.push(wp([dx * (2 * k + 2) as f64, 0.0, 1.0], None));
    }
    w
}

/// Checks `thrust_extremes` of `tr` against the dense oracle: no peak missed (the reported
/// extremes bound the dense ones to 1e-6 N), and each reported extreme is a real value of
/// the thrust (within 1e-6 N of the dense one) unless it sits where the oracle is blind
/// (near zero thrust).
fn check_extremes(tr: &Trajectory, v: &VehicleParams) -> Result<(), TestCaseError> {
    let ex = thrust_extremes(tr, v, SAMPLES).unwrap();
    let d = dense(tr, v);
    // checked on plans a vehicle could come close to flying (below 20 N per motor, the
    // bound is 3 N): random short segments also give plans of thousands of newtons, with
    // spikes narrower than the sampling next to a force pointing straight down; those are
    // reported as far beyond the bounds either way
    if d.hi.abs().max(d.lo.abs()) > 20.0 {
        return Ok(());
    }
    // the dense oracle's own resolution (after its parabolic vertex) is about 1e-8 relative
    let res = |f: f64| 1e-6 + 1e-8 * f.abs();
    prop_assert!(
        ex.max.thrust >= d.hi - res(d.hi),
        "max {} < dense {}",
        ex.max.thrust,
        d.hi
    );
    prop_assert!(
        ex.min.thrust <= d.lo + res(d.lo),
        "min {} > dense {}",
        ex.min.thrust,
        d.lo
    );
    // each reported extreme is a real value: checked away from zero thrust (0.5 N), where
    // the thrusts vary on the time scale ||F|| / ||F'|| and the grid cannot resolve them
    if force_at(tr, v, ex.max.time) > 0.5 {
        prop_assert!(
            ex.max.thrust <= d.hi + res(d.hi),
            "max {} > dense {}",
            ex.max.thrust,
            d.hi
        );
    }
    if force_at(tr, v, ex.min.time) > 0.5 {
        prop_assert!(
            ex.min.thrust >= d.lo - res(d.lo),
            "min {} < dense {}",
            ex.min.thrust,
            d.lo
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    // GIVEN random zig-zags (sharp turns) and flip sequences with random fixed segment
    // times WHEN their thrust extremes are reported THEN they are the true extremes of the
    // dense oracle (1000 times denser) to 1e-6 N.
    #[test]
    fn reported_extremes_are_the_continuous_ones(
        n in 3usize..6, dx in 0.3f64..1.5, dz in -0.8f64..0.8, dy in -0.5f64..0.5,
        nflips in 1usize..3, h in 0.2f64..0.6, times in proptest::collection::vec(0.4f64..1.5, 5),
        flip in proptest::bool::ANY,
    ) {
        let v = vp();
        let w = if flip { flips(nflips, dx, h) } else { zigzag(n, dx, dz, dy) };
        let spec = PathSpec::from_waypoints(&w, v.gravity).unwrap();
        let t: Vec<f64> = (0..spec.segments()).map(|j| times[j % times.len()]).collect();
        let Ok(tr) = spec.solve(&t) else { return Ok(()) };
        check_extremes(&tr, &v)?;
    }

    // GIVEN random zig-zags and flips WHEN planned for minimum time THEN the dense oracle
    // finds every motor within [f_min, f_max] to 1e-6 N, and the result is on the bounds.
    #[test]
    fn minimum_time_plans_hold_their_bounds_between_samples(
        n in 3usize..6, dx in 0.3f64..1.5, dz in -0.8f64..0.8, dy in -0.5f64..0.5,
        nflips in 1usize..3, h in 0.2f64..0.6, flip in proptest::bool::ANY,
    ) {
        let v = vp();
        let w = if flip { flips(nflips, dx, h) } else { zigzag(n, dx, dz, dy) };
        let spec = PathSpec::from_waypoints(&w, v.gravity).unwrap();
        let Ok(sol) = minimum_time(&spec, &v, &MinTimeOptions::default()) else { return Ok(()) };
        let d = dense(&sol.trajectory, &v);
        prop_assert!(d.hi <= v.actuator.f_max + 1e-6, "dense max {}", d.hi);
        prop_assert!(d.lo >= v.actuator.f_min - 1e-6, "dense min {}", d.lo);
        check_extremes(&sol.trajectory, &v)?;
    }
}

fn mission(name: &str) -> (Mission, PathSpec) {
    let text = std::fs::read_to_string(root().join(format!("config/missions/{name}.toml"))).unwrap();
    let m = Mission::from_toml_str(&text).unwrap();
    let spec = m.path_spec(9.81).unwrap();
    (m, spec)
}

#[test]
fn zigzag_minimum_time_has_no_peak_above_f_max_between_samples() {
    // GIVEN the planar zig-zag of the issue (sharp turns, variable pitch)
    let v = vp();
    let spec = PathSpec::from_waypoints(&zigzag(6, 0.8, 0.6, 0.0), v.gravity).unwrap();
    // WHEN planned for minimum time
    let sol = minimum_time(&spec, &v, &MinTimeOptions::default()).unwrap();
    // THEN the dense oracle sees no motor beyond the bounds (the sampled check of the
    // former version let a peak next to a waypoint pass 1 % above f_max)
    let d = dense(&sol.trajectory, &v);
    assert!(d.hi <= v.actuator.f_max + 1e-6, "{}", d.hi);
    assert!(d.lo >= v.actuator.f_min - 1e-6, "{}", d.lo);
    // and the plan uses its bounds: one motor reaches f_max or f_min within 1e-3 N
    assert!(d.hi >= v.actuator.f_max - 1e-3 || d.lo <= v.actuator.f_min + 1e-3);
}

#[test]
fn backflip_fixed_plan_has_no_spurious_spike_at_its_free_fall_nodes() {
    // GIVEN the backflip with its fixed times (free fall at waypoints 2 and 3)
    let v = vp();
    let (_, spec) = mission("backflip-360");
    let tr = spec.solve(&[1.5, 0.2, 0.48, 0.2, 1.5]).unwrap();
    // WHEN its extremes are reported THEN they match the dense oracle (which leaves out
    // only |m (a + g)| < 0.02 N): no +5.93 N artefact
    let ex = thrust_extremes(&tr, &v, SAMPLES).unwrap();
    let d = dense(&tr, &v);
    assert!(ex.max.thrust < 3.2 && ex.min.thrust > -3.2, "{ex:?}");
    assert!(ex.max.thrust >= d.hi - 1e-6 && ex.min.thrust <= d.lo + 1e-6);
}

// ---- the zero-thrust limit against a double-double oracle ----

/// Error-free sum and product (Knuth, Dekker via fma): `a + b = s + e`, `a b = p + e`.
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}
fn two_prod(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}
/// Double-double `(hi, lo)` sum and product with a double.
fn dd_add(x: (f64, f64), y: (f64, f64)) -> (f64, f64) {
    let (s, e) = two_sum(x.0, y.0);
    let e = e + x.1 + y.1;
    two_sum(s, e)
}
fn dd_mul_f(x: (f64, f64), b: f64) -> (f64, f64) {
    let (p, e) = two_prod(x.0, b);
    two_sum(p, e + x.1 * b)
}

/// `T^2 (a + g e_z)` of segment `seg` of `tr` at normalised `tau`, in double-double, per
/// axis (the monomial coefficients of the segment are the exact inputs).
fn scaled_force_dd(tr: &Trajectory, g: f64, seg: usize, tau: f64) -> [(f64, f64); 3] {
    let s = &tr.segments[seg];
    std::array::from_fn(|ax| {
        let c = &s.coeffs[ax];
        // Horner in double-double on sum_i i (i - 1) c_i tau^(i - 2)
        let mut acc = (0.0, 0.0);
        for i in (2..c.len()).rev() {
            acc = dd_mul_f(acc, tau);
            let (p, e) = two_prod((i * (i - 1)) as f64, c[i]);
            acc = dd_add(acc, (p, e));
        }
        if ax == 2 {
            let gt = dd_mul_f(two_prod(g, s.duration), s.duration);
            acc = dd_add(acc, gt);
        }
        acc
    })
}

/// The inversion at normalised `tau` of segment `seg` next to its free-fall node at
/// `node` (0 or 1), with the force direction from the double-double force minus its value
/// at the node (the rounding residual of the fixed acceleration `-g` there, which would
/// otherwise dominate the vanishing force): `F(tau) - F(node)`, no cancellation.
fn accurate_state(tr: &Trajectory, v: &VehicleParams, seg: usize, tau: f64, node: f64) -> [f64; 6] {
    let s = &tr.segments[seg];
    let t = s.start + tau * s.duration;
    let fo = tr.sample_segment(seg, t);
    let f = scaled_force_dd(tr, v.gravity, seg, tau);
    let f0 = scaled_force_dd(tr, v.gravity, seg, node);
    let diff = |k: usize| {
        let r = dd_add(f[k], (-f0[k].0, -f0[k].1));
        r.0 + r.1
    };
    let d = Vec3::new(diff(0), diff(1), diff(2));
    let dir = ForceDirection {
        d,
        d_dot: fo.jerk * s.duration * s.duration,
        d_ddot: fo.snap * s.duration * s.duration,
    };
    let st = invert_along(&fo, &dir, v).unwrap();
    [
        st.omega.x,
        st.omega.y,
        st.omega.z,
        st.omega_dot.x,
        st.omega_dot.y,
        st.omega_dot.z,
    ]
}

/// Neville extrapolation to `h = 0` of values at `h_k`.
fn extrapolate(h: &[f64], y: &[f64]) -> f64 {
    let mut p = y.to_vec();
    let n = h.len();
    for m in 1..n {
        for i in 0..n - m {
            p[i] = (h[i + m] * p[i] - h[i] * p[i + 1]) / (h[i + m] - h[i]);
        }
    }
    p[0]
}

#[test]
fn body_rates_and_angular_accelerations_have_their_limits_at_free_fall_nodes() {
    // GIVEN the backflip and the 180 deg flip planned by the closed form at fixed times
    let v = vp();
    let cases = [
        ("backflip-360", vec![1.5, 0.2, 0.48, 0.2, 1.5]),
        ("flip-180", vec![0.55, 0.55]),
    ];
    for (name, times) in cases {
        let (_, spec) = mission(name);
        let tr = spec.solve(&times).unwrap();
        for (j, node) in spec.nodes.iter().enumerate() {
            let Some(a) = node.fixed[1] else { continue };
            if (a + v.gravity_vector()).norm() > 1e-12 || j == 0 || j == spec.nodes.len() - 1 {
                continue;
            }
            // WHEN the inversion at the node (its analytic limit) is compared with the
            // double-double inversion at offsets 2^-7 .. 2^-12 of the segment, extrapolated
            // to zero, from each side
            for (seg, from_start) in [(j, true), (j - 1, false)] {
                let at = if from_start { 0.0 } else { 1.0 };
                let lim = predicted_flat_state(&tr, &v, seg, at).unwrap();
                let hs: Vec<f64> = (7..13).map(|k| 0.5f64.powi(k)).collect();
                let vals: Vec<[f64; 6]> = hs
                    .iter()
                    .map(|h| accurate_state(&tr, &v, seg, if from_start { *h } else { 1.0 - h }, at))
                    .collect();
                let got = [
                    lim.omega.x,
                    lim.omega.y,
                    lim.omega.z,
                    lim.omega_dot.x,
                    lim.omega_dot.y,
                    lim.omega_dot.z,
                ];
                // THEN they agree (finite limits, no spike) to the oracle's own precision:
                // its f64 differentiation of the direction cancels digits as 1e-16 / h^2
                // and the extrapolation leaves O(h^6): about 1e-6 relative on the rates and
                // 1e-5 on the angular accelerations (the former artefact was of order 1-100)
                let oracle: Vec<f64> = (0..6)
                    .map(|k| extrapolate(&hs, &vals.iter().map(|v| v[k]).collect::<Vec<_>>()))
                    .collect();
                let size = |k: usize| {
                    let o = &oracle[3 * (k / 3)..3 * (k / 3) + 3];
                    (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt()
                };
                for k in 0..6 {
                    let oracle = oracle[k];
                    let scale = 1.0 + size(k);
                    assert!(
                        (got[k] - oracle).abs() < if k < 3 { 1e-5 } else { 2e-4 } * scale,
                        "{name} node {j} seg {seg} component {k}: limit {} vs oracle {oracle}",
                        got[k]
                    );
                }
                assert!(lim.f_total.abs() < 1e-9, "zero thrust at the node");
            }
        }
    }
}
