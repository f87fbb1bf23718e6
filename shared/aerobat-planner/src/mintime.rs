//! # Actuator-constrained minimum time (Sec. IV.A, Eqs. 25-27)
//!
//! [`minimum_time`] returns the segment durations `t_1 .. t_{n-1}` of a [`PathSpec`] that
//! minimise the total time (Eq. 25, the sum of the durations) subject to the motor bounds
//! `f_min <= f_i <= f_max` of Eq. 5 along the **whole** path (Eq. 26) and positive durations
//! (Eq. 27, made strict as `t_j >= min_segment_time`). As in the paper, every evaluation
//! solves the closed-form polynomial path for the current times ([`PathSpec::solve`]),
//! inverts the dynamics along it (Eqs. 2-3, `aerobat_model::flatness::invert`) and the mixer
//! (Eq. 4), and checks the resulting open-loop motor thrusts.
//!
//! ## Constraint evaluation
//! Each segment is sampled at [`MinTimeOptions::samples_per_segment`] equally spaced
//! normalised times, both ends included (default 32, so a 0.3 s segment is checked every
//! 10 ms before refinement). With the default [`ThrustCheck::Continuous`], every discrete
//! local maximum / minimum of every motor within 20 % of the thrust window of a bound
//! (and the global ones) is refined by Brent's method over its sampling bracket, and the
//! intervals next to the bound are searched for peaks between samples (in a report, also
//! every interval whose end slopes show a turning point: a dip narrower than the
//! sampling, far below the extremes), so the checked
//! value is the continuous extreme, not a sample: the returned path re-checked 1000 times
//! more densely stays within 1e-6 N of the bounds (`tests/continuous.rs`). Free-fall
//! nodes (zero thrust, where `F / ||F||` is a removable singularity) are evaluated at
//! their analytic limit, from the force polynomial with its root divided out (where
//! `||a + g||` is below `1e-4 g`; further out the plain force, whose direction the
//! divided polynomial's dropped rounding residual would shift by up to 1e-6 N); a vertical
//! force pointing down, where the attitude map of Eqs. 9-13 is singular, is evaluated on
//! the held (non-flipping) attitude the controller flies there (details in `eval`).
//! [`ThrustCheck::Sampled`] is the former check, kept for the reference flights.
//! The optimiser's inner evaluations (continuous check) refine only what decides feasibility and the
//! constraints (extremes within 20 % of a bound, ripples near a bound: `eval::Scope`);
//! the returned [`MinTimeSolution::extremes`] come from the full check.
//!
//! ## Algorithm
//! 1. **Feasible start.** Two start profiles (only their ratios matter): every segment
//!    flown rest to rest (`t_j ~ sqrt(L_j)`), and the whole polyline flown as one
//!    rest-to-rest smoothstep (fast in the middle, slow at the ends); or
//!    [`MinTimeOptions::initial_times`]. For each, the smallest feasible common scale, and
//!    the better of the two starts the SQP.
//!    With every derivative free at the interior nodes, scaling all durations by `c` maps
//!    the path to `r(t / c)`: accelerations scale as `c^-2`, jerk `c^-3`, snap `c^-4`, so the
//!    thrust deviations from hover shrink monotonically and feasibility is monotone in the
//!    common scale. The smallest feasible scale is bracketed by factors of 2 and found by
//!    the Illinois (regula falsi) method on the largest normalised violation, to 1e-10.
//!    Exceptions: fixed interior jerk or snap grow with the scale, and fixed accelerations
//!    (attitude constraints, free fall) stay, so feasibility can hold only in a window of
//!    scales; the bracketing therefore also searches below the start when nothing above it
//!    is feasible, up to [`MinTimeOptions::max_total_time`].
//! 2. **SQP with a trust region** in log-durations `x_j = ln t_j` (which keeps Eq. 27 and
//!    makes a single segment's constraints convex). At the feasible iterate, the refined
//!    extremes near a bound are linearised (gradients by forward differences of closed-form
//!    re-solves, one per segment, evaluated at the fixed refined normalised time: the
//!    envelope theorem), and clarabel solves the QP `min g^T d + 1/2 d^T H d` subject to
//!    the linearised bounds and `|d_j| <= Delta`, where `g = t / T_ref` and `H` is the
//!    Hessian of the Lagrangian: objective, finite-difference curvature of the
//!    multiplier-weighted extremes, and the envelope curvature of extremes that slide in
//!    time (details in `sqp`).
//! 3. **Feasibility restoration by scaling.** The trial durations are moved along the
//!    common scale to the nearest feasibility boundary (the same bracketing and Illinois
//!    steps as in 1., from a linear prediction), so every accepted iterate is feasible
//!    under the full sampled check, not only under the linearisation.
//! 4. **Accept / reject.** A trial is accepted when its total time decreases; the trust
//!    region grows when the decrease matches the QP prediction and shrinks otherwise.
//! 5. **Stop** when the QP predicts a relative decrease of the total time below
//!    [`MinTimeOptions::tolerance`]: a first-order KKT point of the sampled problem, a
//!    local optimum (the problem is not convex; other starts may find other local optima).
//!    After [`MinTimeOptions::max_iterations`] without that, [`PlanError::NoConvergence`]
//!    with the last feasible total time.
//!
//! ## Cost
//! Each iteration solves the closed form about `n^2 / 2 + n + 5` times for `n` segments
//! when the curvature is re-measured (`n` when it is reused), each solve costs `O(n)`:
//! `O(n^3)` per iteration. The time, though, goes to evaluating motor thrusts (the
//! inversion of Eqs. 2-4): every restoration step analyses the whole path (32 samples a
//! segment, and the refinement of the extremes near a bound), and the model evaluates
//! every constraint site once per segment. The wall time against segment count is in
//! README, Benchmarks (`examples/mintime_scaling.rs`). Linear cost per iteration would need sensitivities truncated where they
//! have decayed (the Jacobian of the constraints is dense in principle), a sparse QP and
//! no dense eigenvalue clipping; it is not done.
//!
//! ## Errors
//! A vehicle that fails `VehicleParams::validate` (for instance one that cannot hover
//! within its bounds) gives [`PlanError::Vehicle`]. Conditions that no time scale can
//! change are checked before any search and give [`PlanError::Infeasible`] naming the
//! waypoint or segment and the motor bound: an attitude or acceleration constraint whose
//! total thrust lies outside `[4 f_min, 4 f_max]`, a free-fall node (zero total thrust)
//! on a vehicle with `f_min > 0`, an inverted (`sigma = -1`) segment on a vehicle that
//! cannot reverse its thrust. A path that is infeasible at every common scale up to
//! `max_total_time` gives [`PlanError::Infeasible`] with the least violated bound found.
//! A failed QP solve (clarabel status) that persists after shrinking the trust region
//! gives [`PlanError::NoConvergence`] with the status and the last feasible time.
//! Durations at which the closed form cannot be evaluated (overflow, or the elimination
//! refusing very uneven durations as singular) count as infeasible during the search; a
//! spec that is singular at the start is reported as such. Nothing panics and no NaN
//! trajectory is returned.
//!
//! ## The bounds are tuning gains
//! The thrusts checked here assume perfect tracking with the nominal model (no feedback,
//! no parameter errors, no actuator dynamics), so a path at the bounds leaves no margin in
//! flight. As the paper remarks, `f_min` and `f_max` can be treated as tuning gains:
//! narrowing the thrust window passed in the [`VehicleParams`] makes the optimised paths
//! less aggressive.
//!
//! ## Determinism
//! The same inputs give bit-identical results: no randomness, no clock, no threads
//! (clarabel's default direct solver is sequential).

mod eval;
#[cfg(feature = "optimiser")]
mod qp;

#[cfg(feature = "optimiser")]
use crate::PathSpec;
use crate::{PlanError, Trajectory};
use aerobat_model::flatness::FlatnessError;
use aerobat_model::VehicleParams;
#[cfg(feature = "optimiser")]
use eval::Bounds;
pub use eval::ThrustCheck;
use eval::{analyse, check_trajectory, Analysis, Extreme, Tables};
#[cfg(feature = "optimiser")]
use eval::{analyse_for, Scope};

/// Options of [`minimum_time`].
#[derive(Clone, Debug, PartialEq)]
pub struct MinTimeOptions {
    /// Constraint samples per segment, both ends included (>= 3). Local extremes between
    /// samples are refined (module docs), so this only has to resolve the separate
    /// extremes of one segment. Default 32.
    pub samples_per_segment: usize,
    /// Most SQP iterations (each: one or two QPs, one restoration, one gradient and one
    /// curvature evaluation). Default 500.
    pub max_iterations: usize,
    /// Relative tolerance on the total time: stop when the QP predicts a relative
    /// decrease below it (> 0). Default 1e-6.
    pub tolerance: f64,
    /// Smallest segment duration, s (> 0): Eq. 27 made strict. Default 1e-3 s.
    pub min_segment_time: f64,
    /// Largest total time the feasibility search tries, s. Default 1000 s.
    pub max_total_time: f64,
    /// Start ratios: segment durations, s (any positive scale, only the ratios are used).
    /// Default: from the segment lengths.
    pub initial_times: Option<Vec<f64>>,
    /// How the motor bounds are checked. Default [`ThrustCheck::Continuous`].
    pub thrust_check: ThrustCheck,
}

impl Default for MinTimeOptions {
    fn default() -> Self {
        Self {
            samples_per_segment: 32,
            max_iterations: 500,
            tolerance: 1e-6,
            min_segment_time: 1e-3,
            max_total_time: 1000.0,
            initial_times: None,
            thrust_check: ThrustCheck::Continuous,
        }
    }
}

/// One extreme motor thrust and where it occurs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorExtreme {
    /// Motor thrust, N.
    pub thrust: f64,
    /// Motor index 0..=3 (motor `motor + 1` of Eq. 4: 1 on +y, 2 on -x, 3 on -y, 4 on +x).
    pub motor: usize,
    /// Segment index (the segment from waypoint `segment` to `segment + 1`).
    pub segment: usize,
    /// Time on the trajectory clock, s.
    pub time: f64,
}

/// The largest and smallest predicted motor thrusts of a trajectory (open loop, perfect
/// tracking; sampled and refined as in the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrustExtremes {
    /// Largest motor thrust.
    pub max: MotorExtreme,
    /// Smallest motor thrust.
    pub min: MotorExtreme,
    /// Samples skipped because they fell on a free-fall instant (module docs).
    pub skipped_samples: usize,
}

impl ThrustExtremes {
    /// How far the extremes go beyond the bounds of `vehicle`, N: `max(f_max_seen - f_max,
    /// f_min - f_min_seen)`, `<= 0` when the trajectory is within them.
    pub fn violation(&self, vehicle: &VehicleParams) -> f64 {
        (self.max.thrust - vehicle.actuator.f_max).max(vehicle.actuator.f_min - self.min.thrust)
    }
}

/// Result of [`minimum_time`].
#[derive(Clone, Debug, PartialEq)]
pub struct MinTimeSolution {
    /// The optimised trajectory.
    pub trajectory: Trajectory,
    /// Its segment durations, s.
    pub segment_times: Vec<f64>,
    /// Its total time, s (Eq. 25).
    pub total_time: f64,
    /// Total time of the feasible start (smallest feasible common scale of the initial
    /// ratios), s.
    pub initial_total_time: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// Closed-form solves ([`PathSpec::solve`]) used, including gradients.
    pub evaluations: usize,
    /// Extreme predicted motor thrusts of the result and where they occur.
    pub extremes: ThrustExtremes,
}

/// The extreme predicted motor thrusts of any trajectory (fixed-time or optimised), with
/// `samples_per_segment >= 2` samples per segment, both ends included, and refinement of
/// the local extremes to the true (continuous-time) extremes (module docs).
pub fn thrust_extremes(
    traj: &Trajectory,
    vehicle: &VehicleParams,
    samples_per_segment: usize,
) -> Result<ThrustExtremes, PlanError> {
    thrust_extremes_with(traj, vehicle, samples_per_segment, ThrustCheck::Continuous)
}

/// [`thrust_extremes`] with the bound check `check`.
pub fn thrust_extremes_with(
    traj: &Trajectory,
    vehicle: &VehicleParams,
    samples_per_segment: usize,
    check: ThrustCheck,
) -> Result<ThrustExtremes, PlanError> {
    vehicle
        .validate()
        .map_err(|e| PlanError::Vehicle(e.to_string()))?;
    check_trajectory(traj)?;
    if samples_per_segment < 2 {
        return Err(PlanError::InvalidOption(format!(
            "samples_per_segment must be >= 2, got {samples_per_segment}"
        )));
    }
    let an = analyse(
        &Tables::new(traj, check, vehicle.gravity),
        vehicle,
        samples_per_segment,
    );
    extremes_of(traj, &an)
}

/// The predicted motor thrusts `(t, [f_1, f_2, f_3, f_4])` (s, N) of any trajectory at
/// `samples_per_segment >= 2` equally spaced normalised times per segment, both ends
/// included (each interior node once), for plotting and logging. At a zero-thrust node
/// the thrusts are the analytic limits (continuous check, module docs); a sample where
/// the thrust passes through zero inside a segment is left out.
pub fn predicted_motor_thrusts(
    traj: &Trajectory,
    vehicle: &VehicleParams,
    samples_per_segment: usize,
) -> Result<Vec<(f64, [f64; 4])>, PlanError> {
    let states = predicted_states(traj, vehicle, samples_per_segment)?;
    Ok(states.into_iter().map(|(t, s)| (t, s.motors)).collect())
}

/// The whole inverted state (attitude, rates, thrusts) `(t, state)` at the samples of
/// [`predicted_motor_thrusts`], as the continuous check evaluates it: where the force
/// points straight down (a vertical path falling faster than gravity) the attitude the
/// controller holds, upright with negative thrust for sigma = +1 (module docs).
pub fn predicted_states(
    traj: &Trajectory,
    vehicle: &VehicleParams,
    samples_per_segment: usize,
) -> Result<Vec<(f64, aerobat_model::flatness::FlatState)>, PlanError> {
    vehicle
        .validate()
        .map_err(|e| PlanError::Vehicle(e.to_string()))?;
    check_trajectory(traj)?;
    let n = samples_per_segment;
    if n < 2 {
        return Err(PlanError::InvalidOption(format!(
            "samples_per_segment must be >= 2, got {n}"
        )));
    }
    let tab = Tables::new(traj, ThrustCheck::Continuous, vehicle.gravity);
    let mut out = Vec::with_capacity(tab.len() * (n - 1) + 1);
    for s in 0..tab.len() {
        for i in usize::from(s > 0)..n {
            let tau = if i == n - 1 {
                1.0
            } else {
                i as f64 / (n - 1) as f64
            };
            match tab.state(s, tau, vehicle) {
                Ok(st) if st.motors.iter().all(|f| f.is_finite()) => out.push((tab.time(s, tau), st)),
                Err(FlatnessError::FreeFall(_)) => {}
                _ => return Err(PlanError::NotFinite),
            }
        }
    }
    Ok(out)
}

/// The inversion of Eqs. 2-4 that the continuous check uses, at normalised time `tau` in
/// `[0, 1]` of segment `segment`: at a zero-thrust node (free fall) the attitude, body
/// rates and angular acceleration are their analytic limits from inside the segment
/// (`eval` module docs). An error for a zero of the thrust inside a segment (no
/// direction) or a non-finite sample.
pub fn predicted_flat_state(
    traj: &Trajectory,
    vehicle: &VehicleParams,
    segment: usize,
    tau: f64,
) -> Result<aerobat_model::flatness::FlatState, PlanError> {
    check_trajectory(traj)?;
    if segment >= traj.segments.len() || !(0.0..=1.0).contains(&tau) {
        return Err(PlanError::InvalidOption(format!(
            "segment {segment} at tau = {tau}: the trajectory has {} segments, tau must be in [0, 1]",
            traj.segments.len()
        )));
    }
    let tab = Tables::new(traj, ThrustCheck::Continuous, vehicle.gravity);
    tab.state(segment, tau, vehicle)
        .map_err(|e| PlanError::Infeasible(format!("segment {segment} at tau = {tau}: {e}")))
}

fn extremes_of(traj: &Trajectory, an: &Analysis) -> Result<ThrustExtremes, PlanError> {
    if an.phi == f64::INFINITY {
        return Err(PlanError::NotFinite);
    }
    let conv = |e: Extreme| {
        let s = &traj.segments[e.seg];
        MotorExtreme {
            thrust: e.thrust,
            motor: e.motor,
            segment: e.seg,
            time: s.start + e.tau * s.duration,
        }
    };
    match (an.max, an.min) {
        (Some(max), Some(min)) => Ok(ThrustExtremes {
            max: conv(max),
            min: conv(min),
            skipped_samples: an.skipped,
        }),
        _ => Err(PlanError::Infeasible(
            "no sample of the trajectory could be evaluated (all in free fall)".into(),
        )),
    }
}

#[cfg(feature = "optimiser")]
/// Minimum-time segment durations for `spec` on `vehicle` under the motor bounds (Sec.
/// IV.A, Eqs. 25-27; algorithm and errors in the module docs).
pub fn minimum_time(
    spec: &PathSpec,
    vehicle: &VehicleParams,
    opts: &MinTimeOptions,
) -> Result<MinTimeSolution, PlanError> {
    vehicle
        .validate()
        .map_err(|e| PlanError::Vehicle(e.to_string()))?;
    check_options(spec, opts)?;
    precheck(spec, vehicle)?;
    let mut prob = Problem {
        spec,
        veh: vehicle,
        n: opts.samples_per_segment,
        bounds: Bounds::of(vehicle),
        check: opts.thrust_check,
        solves: 0,
    };
    let (a, b) = initial_ratios(spec, vehicle);
    // contradictory constraints are singular at any times: report them as such
    spec.solve(opts.initial_times.as_ref().unwrap_or(&a))?;
    let start = match &opts.initial_times {
        Some(t) => search::initial_point(&mut prob, t, opts)?,
        None => {
            // the better of two start profiles (module docs, step 1); an error only when
            // neither has a feasible scale
            match (
                search::initial_point(&mut prob, &a, opts),
                search::initial_point(&mut prob, &b, opts),
            ) {
                (Ok(pa), Ok(pb)) => {
                    if pb.total < pa.total {
                        pb
                    } else {
                        pa
                    }
                }
                (Ok(p), Err(_)) | (Err(_), Ok(p)) => p,
                (Err(e), Err(_)) => return Err(e),
            }
        }
    };
    let initial_total_time = start.total;
    let (best, iterations) = sqp::optimise(&mut prob, start, opts)?;
    let traj = best.traj.expect("an accepted point has a trajectory");
    // the inner evaluations refine only what the constraints need; the report refines
    // the global extremes too
    let tab = best.tab.as_ref().expect("an accepted point has tables");
    let extremes = extremes_of(&traj, &analyse(tab, vehicle, opts.samples_per_segment))?;
    Ok(MinTimeSolution {
        segment_times: best.times,
        total_time: best.total,
        trajectory: traj,
        initial_total_time,
        iterations,
        evaluations: prob.solves,
        extremes,
    })
}

#[cfg(feature = "optimiser")]
fn check_options(spec: &PathSpec, o: &MinTimeOptions) -> Result<(), PlanError> {
    let bad = |s: String| Err(PlanError::InvalidOption(s));
    if o.samples_per_segment < 3 {
        return bad(format!(
            "samples_per_segment must be >= 3, got {}",
            o.samples_per_segment
        ));
    }
    if o.max_iterations == 0 {
        return bad("max_iterations must be >= 1".into());
    }
    if !(o.tolerance.is_finite() && o.tolerance > 0.0) {
        return bad(format!("tolerance must be finite and > 0, got {}", o.tolerance));
    }
    if !(o.min_segment_time.is_finite() && o.min_segment_time > 0.0) {
        return bad(format!(
            "min_segment_time must be finite and > 0 s, got {}",
            o.min_segment_time
        ));
    }
    let n = spec.segments();
    if !(o.max_total_time.is_finite() && o.max_total_time > o.min_segment_time * n as f64) {
        return bad(format!(
            "max_total_time must be finite and above {} segments x min_segment_time, got {} s",
            n, o.max_total_time
        ));
    }
    if let Some(t) = &o.initial_times {
        if t.len() != n {
            return Err(PlanError::BadTimes(format!(
                "{} initial times for {} segments",
                t.len(),
                n
            )));
        }
        if let Some((i, v)) = t.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0)) {
            return Err(PlanError::BadTimes(format!(
                "initial time of segment {i} is {v} s; it must be finite and > 0"
            )));
        }
    }
    Ok(())
}

#[cfg(feature = "optimiser")]
/// Conditions no time scale can change (module docs, Errors).
fn precheck(spec: &PathSpec, veh: &VehicleParams) -> Result<(), PlanError> {
    let (lo, hi) = (veh.actuator.f_min, veh.actuator.f_max);
    for (s, &sigma) in spec.sigma.iter().enumerate() {
        if sigma < 0.0 && lo >= 0.0 {
            return Err(PlanError::Infeasible(format!(
                "segment {s} (waypoint {s} to {}) is flown inverted (sigma = -1), which needs negative total thrust, but actuator.f_min = {lo} N: \
                 a rotor that cannot reverse its thrust cannot fly it at any segment time",
                s + 1
            )));
        }
    }
    let g = veh.gravity_vector();
    for (j, node) in spec.nodes.iter().enumerate() {
        let Some(a) = node.fixed[1] else { continue };
        let force = veh.mass * (a + g).norm();
        let free_fall = force <= 1e-9 * veh.mass * veh.gravity;
        let sides = [
            (j > 0).then(|| spec.sigma[j - 1]),
            (j < spec.sigma.len()).then(|| spec.sigma[j]),
        ];
        for sigma in sides.into_iter().flatten() {
            if free_fall {
                if lo > 0.0 {
                    return Err(PlanError::Infeasible(format!(
                        "waypoint {j} is a free-fall node (zero total thrust), but actuator.f_min = {lo} N > 0: four motors at or above f_min cannot sum to zero thrust at any segment time"
                    )));
                }
                continue;
            }
            let total = sigma * force;
            let (what, bound, limit) = if total > 4.0 * hi {
                ("above", "actuator.f_max", hi)
            } else if total < 4.0 * lo {
                ("below", "actuator.f_min", lo)
            } else {
                continue;
            };
            return Err(PlanError::Infeasible(format!(
                "waypoint {j}: its fixed acceleration (attitude or acceleration constraint) needs a total thrust of {total:.4} N, {what} 4 x {bound} = {:.4} N; no segment time changes the thrust at a node whose acceleration is fixed",
                4.0 * limit
            )));
        }
    }
    Ok(())
}

#[cfg(feature = "optimiser")]
/// Peak of `s''` for the 9th-order smoothstep `s` (rest-to-rest segment): a segment of
/// length `L` and duration `T` peaks at `S2_MAX L / T^2`.
const S2_MAX: f64 = 9.372;

#[cfg(feature = "optimiser")]
/// Two start profiles (only the ratios matter): each segment flown rest to rest,
/// `t_j ~ sqrt(L_j)` (the time of a 9th-order rest-to-rest segment of length `L_j` at a
/// given peak acceleration), and the whole polyline flown as one rest-to-rest smoothstep
/// `S(t) = L s(t / T)`, the waypoints reached where `S` passes their arc length (fast in the
/// middle, slow at the ends, like a time-optimal climb). `L_j` is the distance plus 0.2 m
/// per radian of yaw and 0.02 m, so that no segment starts at zero length.
fn initial_ratios(spec: &PathSpec, veh: &VehicleParams) -> (Vec<f64>, Vec<f64>) {
    let m = veh.mass;
    let up = 4.0 * veh.actuator.f_max / m - veh.gravity;
    let down = veh.gravity - 4.0 * veh.actuator.f_min / m;
    let a = up.min(down).max(1e-3);
    let lens: Vec<f64> = spec
        .nodes
        .windows(2)
        .map(|w| (w[1].pos - w[0].pos).norm() + 0.2 * (w[1].yaw - w[0].yaw).abs() + 0.02)
        .collect();
    let per_segment = lens.iter().map(|l| (S2_MAX * l / a).sqrt()).collect();
    let total: f64 = lens.iter().sum();
    let t_total = (S2_MAX * total / a).sqrt();
    let mut arc = 0.0;
    let mut prev = 0.0;
    let mut whole = Vec::with_capacity(lens.len());
    for l in &lens {
        arc += l;
        let u = smoothstep_inverse((arc / total).min(1.0));
        // keep every duration positive even where the smoothstep is flat
        whole.push(((u - prev) * t_total).max(1e-3 * t_total));
        prev = u;
    }
    (per_segment, whole)
}

#[cfg(feature = "optimiser")]
/// `u` in [0, 1] with `s(u) = y` for the 9th-order smoothstep `s` (bisection; `s` is
/// increasing on [0, 1]).
fn smoothstep_inverse(y: f64) -> f64 {
    let s = |u: f64| u.powi(5) * (126.0 + u * (-420.0 + u * (540.0 + u * (-315.0 + u * 70.0))));
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if s(mid) < y {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(feature = "optimiser")]
/// The problem being optimised and its evaluation counter.
struct Problem<'a> {
    spec: &'a PathSpec,
    veh: &'a VehicleParams,
    n: usize,
    bounds: Bounds,
    check: ThrustCheck,
    solves: usize,
}

#[cfg(feature = "optimiser")]
/// One evaluated set of segment durations.
#[derive(Clone, Debug)]
struct Point {
    times: Vec<f64>,
    total: f64,
    /// `None` when the closed form overflowed (then infeasible).
    traj: Option<Trajectory>,
    /// Evaluation tables of `traj`.
    tab: Option<Tables>,
    an: Analysis,
}

#[cfg(feature = "optimiser")]
impl Point {
    fn feasible(&self) -> bool {
        self.an.phi <= 0.0
    }
}

#[cfg(feature = "optimiser")]
impl Problem<'_> {
    /// The closed form for `times`; `None` when it cannot be evaluated there (overflow, or
    /// the elimination's relative pivot test trips on very uneven durations): such times
    /// count as infeasible. A spec that is singular at every time is caught before the
    /// search ([`minimum_time`] solves it once at the start ratios).
    fn solve(&mut self, times: &[f64]) -> Result<Option<Trajectory>, PlanError> {
        self.solves += 1;
        match self.spec.solve(times) {
            Ok(t) => Ok(Some(t)),
            Err(PlanError::NotFinite | PlanError::Singular { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Evaluation tables of `traj` for this problem's bound check.
    fn tables(&self, traj: &Trajectory) -> Tables {
        Tables::new(traj, self.check, self.veh.gravity)
    }

    fn eval(&mut self, times: Vec<f64>) -> Result<Point, PlanError> {
        let traj = self.solve(&times)?;
        let tab = traj.as_ref().map(|t| self.tables(t));
        let an = match &tab {
            Some(t) => {
                // the sampled check stays bit for bit as it was (reference flights)
                let scope = match self.check {
                    ThrustCheck::Continuous => Scope::Constraints,
                    ThrustCheck::Sampled => Scope::Report,
                };
                analyse_for(t, self.veh, self.n, scope)
            }
            None => Analysis::invalid(),
        };
        let total = times.iter().sum();
        Ok(Point {
            times,
            total,
            traj,
            tab,
            an,
        })
    }

    /// Text for the worst violation of `p`.
    fn describe(&self, p: &Point) -> String {
        match (&p.traj, p.an.worst) {
            (Some(tr), Some(w)) => {
                let s = &tr.segments[w.seg];
                let (bound, v) = if w.upper {
                    ("actuator.f_max", self.bounds.hi)
                } else {
                    ("actuator.f_min", self.bounds.lo)
                };
                format!(
                    "at total time {:.4} s, motor {} on segment {} (waypoint {} to {}) needs {:.4} N at t = {:.4} s, beyond {bound} = {v} N",
                    p.total,
                    w.motor + 1,
                    w.seg,
                    w.seg,
                    w.seg + 1,
                    w.thrust,
                    s.start + w.tau * s.duration
                )
            }
            _ => format!(
                "at total time {:.4} s the path cannot be evaluated (overflow)",
                p.total
            ),
        }
    }
}

#[cfg(feature = "optimiser")]
mod search;
#[cfg(feature = "optimiser")]
mod sqp;

#[cfg(all(test, feature = "optimiser"))]
mod tests {
    use super::*;

    #[test]
    fn options_are_checked() {
        // GIVEN a valid two-waypoint problem WHEN options are out of range THEN the
        // error names the option.
        let wps = [
            crate::Waypoint {
                position: [0.0; 3],
                ..Default::default()
            },
            crate::Waypoint {
                position: [0.0, 0.0, 1.0],
                ..Default::default()
            },
        ];
        let spec = PathSpec::from_waypoints(&wps, 9.81).unwrap();
        for (o, word) in [
            (
                MinTimeOptions {
                    samples_per_segment: 2,
                    ..Default::default()
                },
                "samples_per_segment",
            ),
            (
                MinTimeOptions {
                    tolerance: 0.0,
                    ..Default::default()
                },
                "tolerance",
            ),
            (
                MinTimeOptions {
                    min_segment_time: -1.0,
                    ..Default::default()
                },
                "min_segment_time",
            ),
            (
                MinTimeOptions {
                    max_iterations: 0,
                    ..Default::default()
                },
                "max_iterations",
            ),
            (
                MinTimeOptions {
                    max_total_time: f64::NAN,
                    ..Default::default()
                },
                "max_total_time",
            ),
        ] {
            let e = check_options(&spec, &o).unwrap_err();
            assert!(e.to_string().contains(word), "{e}");
        }
        let o = MinTimeOptions {
            initial_times: Some(vec![1.0, 2.0]),
            ..Default::default()
        };
        assert!(matches!(check_options(&spec, &o), Err(PlanError::BadTimes(_))));
    }
}
