//! Predicted motor thrusts along a trajectory (open loop, perfect tracking: the inversion
//! of Eqs. 2-4 by [`aerobat_model::flatness::invert`]), their sampling, and their refined
//! local extremes.
//!
//! ## One sample
//! [`Tables::motors`] evaluates segment `seg` at normalised time `tau` in `[0, 1]`:
//! * `invert` succeeds: its motor thrusts;
//! * `invert` reports `Singular` (the force points straight down within the cone of
//!   `flatness::SINGULAR_EPS`, e.g. a vertical path decelerating faster than `g`, as in
//!   Fig. 5 of the paper): the attitude map of Eqs. 9-13 has its coordinate singularity
//!   exactly there for both signs of sigma, but the physics is regular. The sample is
//!   evaluated with the mirrored force `-F` (acceleration `-a - 2 g`, jerk and snap
//!   negated), whose attitude has the same body z axis, and the collective is flipped back:
//!   `f_i = f_i' - f_total' / 2` (the mixer is linear and spreads `f_total` as `f_total / 4`
//!   per motor). This is the attitude the controller holds through that region (it keeps
//!   `q_d` when the map is singular and flies `f_total = F . b3(q_d)`), i.e. upright with
//!   negative thrust for `sigma = +1`;
//! * `invert` reports `FreeFall` (`||F|| < FREE_FALL_FRACTION m g`, in practice only at a
//!   free-fall node, where the thrust passes through zero): the motor thrusts have a finite
//!   limit there, and the sample is moved by [`FREE_FALL_SHIFT`] (normalised time) into the
//!   segment. If it is still in free fall it is skipped and counted;
//! * a non-finite sample (overflow at absurd segment times) makes the whole evaluation
//!   infeasible rather than a NaN.
//!
//! The flat outputs come from per-segment tables of the derivative polynomials (physical
//! units, monomials in `tau`): the same polynomials as `Trajectory::sample_segment`, equal
//! to rounding, about four times faster, which matters because every optimiser evaluation
//! samples the whole path.
//!
//! ## Extremes
//! Every segment is sampled at `n` equally spaced normalised times, both ends included. For
//! every motor, each discrete local maximum (checked against `f_max`) and minimum (`f_min`)
//! whose slack is below [`ACTIVE_MARGIN`] of the thrust window, and the global ones, are
//! refined by bracketed successive parabolic interpolation (an extreme at a segment end is
//! refined inside the first sampling interval when the function still rises there). The
//! refined extremes near a bound are the constraints the optimiser linearises (`sqp`); the
//! largest violation over all of them is the feasibility measure `phi`.

use crate::poly::{falling, NCOEF};
use crate::{PlanError, Trajectory};
use aerobat_math::{FlatOutput, Vec3};
use aerobat_model::flatness::{invert, FlatnessError};
use aerobat_model::VehicleParams;

/// `||F||` below this fraction of `m g` counts as free fall at a sample (N per N).
pub const FREE_FALL_FRACTION: f64 = 1e-7;
/// Normalised-time shift of a sample that falls on a free-fall instant.
pub const FREE_FALL_SHIFT: f64 = 1e-4;
/// Slack (fraction of the thrust window `f_max - f_min`) below which extremes are refined
/// and linearised.
pub const ACTIVE_MARGIN: f64 = 0.2;
/// Parabolic refinement steps per extreme.
const REFINE_STEPS: usize = 5;

/// One predicted sample of the four motors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motors {
    /// Motor thrusts `f_1..f_4`, N, and the normalised time actually used.
    Ok([f64; 4], f64),
    /// The sample sits on a free-fall instant and was skipped.
    Skipped,
    /// The sample is not finite (overflow).
    Invalid,
}

/// Derivative tables of one segment: `d[axis][k][i]` multiplies `tau^i` in the k-th
/// physical derivative.
#[derive(Clone, Debug)]
struct SegTable {
    start: f64,
    duration: f64,
    sigma: f64,
    d: [[[f64; NCOEF]; 5]; 4],
}

/// Fast evaluation of the flat outputs of a trajectory (module docs).
#[derive(Clone, Debug)]
pub struct Tables {
    segs: Vec<SegTable>,
}

impl Tables {
    /// Tables of `traj`.
    pub fn new(traj: &Trajectory) -> Self {
        let segs = traj
            .segments
            .iter()
            .map(|s| {
                let mut d = [[[0.0; NCOEF]; 5]; 4];
                let inv = 1.0 / s.duration;
                for (ax, da) in d.iter_mut().enumerate() {
                    let mut scale = 1.0;
                    for (k, dk) in da.iter_mut().enumerate() {
                        for (i, c) in dk.iter_mut().take(NCOEF - k).enumerate() {
                            *c = falling(i + k, k) * s.coeffs[ax][i + k] * scale;
                        }
                        scale *= inv;
                    }
                }
                SegTable {
                    start: s.start,
                    duration: s.duration,
                    sigma: s.sigma,
                    d,
                }
            })
            .collect();
        Self { segs }
    }

    /// Number of segments.
    pub fn len(&self) -> usize {
        self.segs.len()
    }

    /// Time on the trajectory clock of `tau` on segment `seg`, s.
    pub fn time(&self, seg: usize, tau: f64) -> f64 {
        let s = &self.segs[seg];
        s.start + tau * s.duration
    }

    /// The flat outputs of segment `seg` at normalised time `tau`.
    pub fn flat(&self, seg: usize, tau: f64) -> FlatOutput {
        let s = &self.segs[seg];
        let mut p = [1.0; NCOEF];
        for i in 1..NCOEF {
            p[i] = p[i - 1] * tau;
        }
        let ev =
            |ax: usize, k: usize| -> f64 { s.d[ax][k][..NCOEF - k].iter().zip(&p).map(|(c, t)| c * t).sum() };
        let v3 = |k: usize| Vec3::new(ev(0, k), ev(1, k), ev(2, k));
        FlatOutput {
            t: s.start + tau * s.duration,
            pos: v3(0),
            vel: v3(1),
            acc: v3(2),
            jerk: v3(3),
            snap: v3(4),
            yaw: ev(3, 0),
            yaw_rate: ev(3, 1),
            yaw_acc: ev(3, 2),
            sigma: s.sigma,
        }
    }

    /// Predicted motor thrusts of segment `seg` at normalised time `tau` (module docs).
    pub fn motors(&self, seg: usize, tau: f64, veh: &VehicleParams) -> Motors {
        let min_force = FREE_FALL_FRACTION * veh.mass * veh.gravity;
        match self.exact(seg, tau, veh, min_force) {
            Ok(m) => Motors::Ok(m, tau),
            Err(FlatnessError::FreeFall(_)) => {
                let shifted = if tau < 0.5 {
                    tau + FREE_FALL_SHIFT
                } else {
                    tau - FREE_FALL_SHIFT
                };
                match self.exact(seg, shifted, veh, min_force) {
                    Ok(m) => Motors::Ok(m, shifted),
                    Err(FlatnessError::FreeFall(_)) => Motors::Skipped,
                    Err(_) => Motors::Invalid,
                }
            }
            Err(_) => Motors::Invalid,
        }
    }

    fn exact(
        &self,
        seg: usize,
        tau: f64,
        veh: &VehicleParams,
        min_force: f64,
    ) -> Result<[f64; 4], FlatnessError> {
        let mut fo = self.flat(seg, tau);
        match invert(&fo, veh, min_force) {
            Ok(st) => finite4(st.motors),
            Err(FlatnessError::Singular) => {
                let g = veh.gravity_vector();
                fo.acc = -fo.acc - 2.0 * g;
                fo.jerk = -fo.jerk;
                fo.snap = -fo.snap;
                let st = invert(&fo, veh, min_force)?;
                let half = 0.5 * st.f_total;
                finite4(st.motors.map(|f| f - half))
            }
            Err(e) => Err(e),
        }
    }

    /// Thrust of one motor, `None` when skipped or invalid.
    fn motor(&self, seg: usize, motor: usize, tau: f64, veh: &VehicleParams) -> Option<f64> {
        match self.motors(seg, tau, veh) {
            Motors::Ok(m, _) => Some(m[motor]),
            _ => None,
        }
    }
}

fn finite4(m: [f64; 4]) -> Result<[f64; 4], FlatnessError> {
    if m.iter().all(|f| f.is_finite()) {
        Ok(m)
    } else {
        Err(FlatnessError::InvalidSample)
    }
}

/// A refined local extreme of one motor on one segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extreme {
    /// Segment index.
    pub seg: usize,
    /// Motor index (0-based).
    pub motor: usize,
    /// True for a maximum (checked against `f_max`), false for a minimum (`f_min`).
    pub upper: bool,
    /// Normalised time of the extreme.
    pub tau: f64,
    /// Motor thrust there, N.
    pub thrust: f64,
    /// True when the extreme was refined strictly inside its bracket (a smooth interior
    /// maximum of `+-f`, not a segment end).
    pub interior: bool,
}

/// A place where the optimiser linearises the bounds: all four motors at one normalised
/// time of one segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Site {
    /// Segment index.
    pub seg: usize,
    /// Normalised time.
    pub tau: f64,
    /// Motor thrusts there, N.
    pub thrust: [f64; 4],
}

/// The thrust window of a vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// `f_min`, N.
    pub lo: f64,
    /// `f_max`, N.
    pub hi: f64,
}

impl Bounds {
    /// The bounds of `veh`.
    pub fn of(veh: &VehicleParams) -> Self {
        Self {
            lo: veh.actuator.f_min,
            hi: veh.actuator.f_max,
        }
    }
    /// `f_max - f_min`, N.
    pub fn range(&self) -> f64 {
        self.hi - self.lo
    }
    /// Slack of thrust `f` (N) to the upper (`upper`) or lower bound, as a fraction of the
    /// window: >= 0 when within the bound.
    pub fn slack(&self, f: f64, upper: bool) -> f64 {
        if upper {
            (self.hi - f) / self.range()
        } else {
            (f - self.lo) / self.range()
        }
    }
}

/// Everything the optimiser and the reports need from one trajectory.
#[derive(Clone, Debug)]
pub struct Analysis {
    /// Refined local extremes within [`ACTIVE_MARGIN`] of their bound.
    pub extremes: Vec<Extreme>,
    /// Largest normalised violation over all samples and refined extremes: `> 0` means
    /// infeasible, `+inf` when a sample was not finite or nothing could be evaluated.
    pub phi: f64,
    /// Global maximum motor thrust (refined); `None` if no sample could be evaluated.
    pub max: Option<Extreme>,
    /// Global minimum motor thrust (refined).
    pub min: Option<Extreme>,
    /// The extreme that realises `phi` (the worst one), when there is one.
    pub worst: Option<Extreme>,
    /// Samples skipped at free-fall instants.
    pub skipped: usize,
}

impl Analysis {
    /// The analysis of a path that could not be evaluated.
    pub fn invalid() -> Self {
        Self {
            extremes: Vec::new(),
            phi: f64::INFINITY,
            max: None,
            min: None,
            worst: None,
            skipped: 0,
        }
    }
}

/// Samples the path of `tab` at `n >= 2` points per segment, refines its extremes and
/// collects the sites (module docs).
pub fn analyse(tab: &Tables, veh: &VehicleParams, n: usize) -> Analysis {
    let b = Bounds::of(veh);
    let mut out = Analysis {
        phi: f64::NEG_INFINITY,
        ..Analysis::invalid()
    };
    let mut vals: Vec<Option<[f64; 4]>> = vec![None; n];
    let mut taus: Vec<f64> = vec![0.0; n];
    let step = 1.0 / (n - 1) as f64;
    for seg in 0..tab.len() {
        for (i, (v, t)) in vals.iter_mut().zip(taus.iter_mut()).enumerate() {
            let tau = if i == n - 1 { 1.0 } else { i as f64 * step };
            match tab.motors(seg, tau, veh) {
                Motors::Ok(m, used) => {
                    *v = Some(m);
                    *t = used;
                }
                Motors::Skipped => {
                    *v = None;
                    *t = tau;
                    out.skipped += 1;
                }
                Motors::Invalid => return Analysis::invalid(),
            }
        }
        for m in 0..4 {
            for upper in [true, false] {
                let sg = if upper { 1.0 } else { -1.0 };
                let g = |i: usize| vals[i].map(|v| sg * v[m]);
                // discrete local maxima of g (ties: the first of a plateau)
                for i in 0..n {
                    let Some(gi) = g(i) else { continue };
                    let left = if i > 0 { g(i - 1) } else { None };
                    let right = if i + 1 < n { g(i + 1) } else { None };
                    if left.is_some_and(|l| l >= gi) || right.is_some_and(|r| r > gi) {
                        continue;
                    }
                    let raw = Extreme {
                        seg,
                        motor: m,
                        upper,
                        tau: taus[i],
                        thrust: sg * gi,
                        interior: false,
                    };
                    let near = b.slack(raw.thrust, upper) < ACTIVE_MARGIN;
                    let best = if upper {
                        out.max.is_none_or(|e| raw.thrust > e.thrust)
                    } else {
                        out.min.is_none_or(|e| raw.thrust < e.thrust)
                    };
                    if !(near || best) {
                        continue;
                    }
                    let e = refine(tab, veh, raw, &taus, &vals, i, step);
                    consider(&mut out, &b, e);
                    if b.slack(e.thrust, upper) < ACTIVE_MARGIN {
                        out.extremes.push(e);
                    }
                }
            }
        }
    }
    if out.phi == f64::NEG_INFINITY {
        out.phi = f64::INFINITY; // nothing could be checked
    }
    out
}

/// Records `e` as a candidate for the global extremes and the worst violation.
fn consider(out: &mut Analysis, b: &Bounds, e: Extreme) {
    if e.upper {
        if out.max.is_none_or(|x| e.thrust > x.thrust) {
            out.max = Some(e);
        }
    } else if out.min.is_none_or(|x| e.thrust < x.thrust) {
        out.min = Some(e);
    }
    let v = -b.slack(e.thrust, e.upper);
    if v > out.phi {
        out.phi = v;
        out.worst = Some(e);
    }
}

/// Refines the discrete local maximum of `sign * f_motor` at sample `i`.
fn refine(
    tab: &Tables,
    veh: &VehicleParams,
    raw: Extreme,
    taus: &[f64],
    vals: &[Option<[f64; 4]>],
    i: usize,
    step: f64,
) -> Extreme {
    let n = taus.len();
    let sg = if raw.upper { 1.0 } else { -1.0 };
    let g = |tau: f64| tab.motor(raw.seg, raw.motor, tau, veh).map(|f| sg * f);
    let gv = |k: usize| vals[k].map(|v| sg * v[raw.motor]);
    let gi = sg * raw.thrust;
    // bracket a < b < c with g(b) >= g(a), g(c)
    let bracket = if i > 0 && i + 1 < n {
        match (gv(i - 1), gv(i + 1)) {
            (Some(ga), Some(gc)) => Some(((taus[i - 1], ga), (taus[i], gi), (taus[i + 1], gc))),
            _ => None,
        }
    } else {
        // an end sample: does g still rise just inside the segment?
        let (t0, inward) = if i == 0 {
            (taus[0], step)
        } else {
            (taus[n - 1], -step)
        };
        let th = t0 + 0.5 * inward;
        let t1 = t0 + inward;
        match (g(th), g(t1)) {
            (Some(gh), Some(g1)) if gh > gi => {
                let (a, c) = if inward > 0.0 {
                    ((t0, gi), (t1, g1))
                } else {
                    ((t1, g1), (t0, gi))
                };
                Some((a, (th, gh), c))
            }
            _ => None,
        }
    };
    let Some(((mut a, mut fa), (mut bt, mut fb), (mut c, mut fc))) = bracket else {
        return raw;
    };
    let mut interior = true;
    for _ in 0..REFINE_STEPS {
        // vertex of the parabola through the three points
        let p = (bt - a) * (fb - fc);
        let q = (bt - c) * (fb - fa);
        let den = 2.0 * (p - q);
        if den == 0.0 {
            break;
        }
        let u = bt - ((bt - a) * p - (bt - c) * q) / den;
        if !(u > a && u < c) || (u - bt).abs() <= 1e-12 {
            break;
        }
        let Some(fu) = g(u) else { break };
        let moved = (u - bt).abs();
        if fu >= fb {
            if u < bt {
                (c, fc) = (bt, fb);
            } else {
                (a, fa) = (bt, fb);
            }
            (bt, fb) = (u, fu);
        } else if u < bt {
            (a, fa) = (u, fu);
        } else {
            (c, fc) = (u, fu);
        }
        if moved < 1e-9 {
            break;
        }
    }
    interior &= bt > a && bt < c;
    Extreme {
        tau: bt,
        thrust: sg * fb,
        interior,
        ..raw
    }
}

/// Checks a trajectory's shape and returns an error for an empty one.
pub fn check_trajectory(traj: &Trajectory) -> Result<(), PlanError> {
    if traj.segments.is_empty() {
        return Err(PlanError::BadTimes("the trajectory has no segments".into()));
    }
    for (i, s) in traj.segments.iter().enumerate() {
        if !(s.duration.is_finite() && s.duration > 0.0 && s.start.is_finite()) {
            return Err(PlanError::BadTimes(format!(
                "segment {i} has duration {} s; durations must be finite and > 0",
                s.duration
            )));
        }
    }
    Ok(())
}
