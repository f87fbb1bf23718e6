//! Predicted motor thrusts along a trajectory (open loop, perfect tracking: the inversion
//! of Eqs. 2-4 by [`aerobat_model::flatness::invert`]), their sampling, and their refined
//! local extremes.
//!
//! ## One sample
//! [`Tables::motors`] evaluates segment `seg` at normalised time `tau` in `[0, 1]`. Two
//! checks exist ([`ThrustCheck`]); the continuous one is the default:
//! * **Continuous**: the force direction comes from `D = (a + g) / (tau^k0 (1 - tau)^k1)`,
//!   the polynomial `a + g` with its zero-thrust roots at the segment ends divided out
//!   (`k0`, `k1` up to 2: a free-fall node, where the acceleration is fixed to `-g`, is a
//!   root of `a + g`; [`ZERO_THRUST_REL`] tells one from rounding). `D` is a positive
//!   multiple of `F = m (a + g)` inside the segment and tends to the first non-vanishing
//!   derivative of `F` at the node, so `flatness::invert_along` gives the attitude, body
//!   rates and angular acceleration with their finite limits there (a removable
//!   singularity of `F / ||F||`), with no cancellation near it, and zero thrust at the
//!   node itself. A zero of the thrust inside a segment (no node) has no direction and
//!   the sample is skipped and counted;
//! * **Sampled** (the former check): `flatness::invert` on `F` itself; a sample with
//!   `||F|| < FREE_FALL_FRACTION m g` is moved by [`FREE_FALL_SHIFT`] into the segment,
//!   where `F` has lost most of its digits (the spurious +5.93 N of the backflip at 20 us
//!   from its free-fall node);
//! * in both, where `invert` reports `Singular` (the force points straight down within
//!   the cone of `flatness::SINGULAR_EPS`, e.g. a vertical path decelerating faster than
//!   `g`, as in Fig. 5 of the paper): the attitude map of Eqs. 9-13 has its coordinate
//!   singularity exactly there for both signs of sigma, but the physics is regular. The
//!   sample is evaluated with the mirrored force `-F`, whose attitude has the same body z
//!   axis, and the collective is flipped back: `f_i = f_i' - f_total' / 2` (the mixer is
//!   linear and spreads `f_total` as `f_total / 4` per motor). This is the attitude the
//!   controller holds through that region (it keeps `q_d` when the map is singular and
//!   flies `f_total = F . b3(q_d)`), i.e. upright with negative thrust for `sigma = +1`;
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
//! refined:
//! * continuous check: Brent's maximiser over the whole bracket of the sample
//!   (`[tau_i-1, tau_i+1]`, the first / last interval for an end sample), which holds a
//!   local maximum at least as high as the sample; and every sampling interval with an
//!   end within [`RIPPLE_MARGIN`] of the bound or of the path's top sample (over all
//!   segments and motors, on that side) is searched too, for a second peak that no sample
//!   shows (on a time-optimal path the thrust rides the bound over flat humps with ripples
//!   finer than the sampling). The refined values are the continuous extremes to far
//!   below 1e-6 N (checked against a 1000 times denser evaluation in
//!   `tests/continuous.rs`);
//! * sampled check: five steps of bracketed successive parabolic interpolation (an
//!   extreme at a segment end refined inside the first sampling interval only when its
//!   midpoint still rises), which can miss a peak next to a node.
//!
//! The refined extremes near a bound are the constraints the optimiser linearises (`sqp`);
//! the largest violation over all of them is the feasibility measure `phi`.

use crate::poly::{falling, NCOEF};
use crate::{PlanError, Trajectory};
use aerobat_math::{FlatOutput, Vec3};
use aerobat_model::flatness::{invert, invert_along, FlatState, FlatnessError, ForceDirection};
use aerobat_model::VehicleParams;

/// `||F||` below this fraction of `m g` counts as free fall at a sample (N per N).
pub const FREE_FALL_FRACTION: f64 = 1e-7;
/// Normalised-time shift of a sample that falls on a free-fall instant.
pub const FREE_FALL_SHIFT: f64 = 1e-4;
/// Slack (fraction of the thrust window `f_max - f_min`) below which extremes are refined
/// and linearised.
pub const ACTIVE_MARGIN: f64 = 0.2;
/// Parabolic refinement steps per extreme ([`ThrustCheck::Sampled`]).
const REFINE_STEPS: usize = 5;
/// Bracket width (normalised time) at which Brent's maximiser stops
/// ([`ThrustCheck::Continuous`]): the thrust error of a smooth maximum is then about
/// `|f''| 1e-12` N (`f''` in N per unit `tau^2`), far below 1e-6 N.
const BRENT_XTOL: f64 = 1e-6;
/// Brent also stops after a parabolic step shorter than this (normalised time) that
/// moved the value by less than [`BRENT_VTOL`] (N): the parabola has converged on the
/// maximum, and the remaining steps would only shrink the bracket around it.
const BRENT_SETTLE_STEP: f64 = 1e-3;
const BRENT_VTOL: f64 = 1e-10;
/// On a segment with a zero-thrust node divided out, `||a + g||` above this fraction of
/// `g` is inverted from the plain force (its rounding is then below 1e-12 relative).
const PLAIN_FORCE_REL: f64 = 1e-4;
/// A maximiser within this (normalised time) of its bracket's end is not interior.
const EDGE: f64 = 1e-5;
/// Most Brent iterations per extreme.
const BRENT_MAX_ITER: usize = 100;
/// A segment end where `||a + g||` is below this fraction of the scale of the `a + g`
/// polynomial is a zero-thrust node (free fall: the acceleration was fixed to `-g` there,
/// the residual is rounding).
pub const ZERO_THRUST_REL: f64 = 1e-9;

/// How the motor bounds are checked along a trajectory.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ThrustCheck {
    /// The true extremes between samples: every discrete local extreme refined by Brent's
    /// maximiser over its whole sampling bracket (end samples over the first interval),
    /// and zero-thrust nodes evaluated at their analytic limit (module docs).
    #[default]
    Continuous,
    /// The former check, kept bit for bit for the reference flights until they are
    /// re-made: five parabolic steps per extreme, an extreme at a segment end refined
    /// only when the midpoint of the first interval rises, and free-fall instants
    /// evaluated `FREE_FALL_SHIFT` inside the segment. It can miss a peak next to a node
    /// and report a spurious spike at a free-fall node.
    Sampled,
}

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
    /// Continuous check only: the force direction `D = (a + g) / (tau^k0 (1 - tau)^k1)`
    /// (zero-thrust nodes of multiplicities `k0`, `k1` divided out), `dir[k][axis][i]`:
    /// k-th physical time derivative, coefficient of `tau^i`.
    dir: [[[f64; NCOEF]; 3]; 3],
    /// Whether `dir` has a zero-thrust node divided out (`k0 + k1 > 0`).
    divided: bool,
}

/// Fast evaluation of the flat outputs of a trajectory (module docs).
#[derive(Clone, Debug)]
pub struct Tables {
    segs: Vec<SegTable>,
    check: ThrustCheck,
    /// m/s^2, the `g` of `a + g`.
    gravity: f64,
}

/// The polynomials `D_axis(tau)` of [`SegTable::dir`] (value only, coefficients in `tau`)
/// and the root multiplicities: `a + g` divided by `tau` while it vanishes at 0 and by
/// `1 - tau` while it vanishes at 1 (at most twice each; the remainders are rounding).
fn direction_polys(d: &[[[f64; NCOEF]; 5]; 4], gravity: f64) -> ([[f64; NCOEF]; 3], (u8, u8)) {
    let mut p = [[0.0; NCOEF]; 3];
    for ax in 0..3 {
        p[ax][..NCOEF - 2].copy_from_slice(&d[ax][2][..NCOEF - 2]);
    }
    p[2][0] += gravity;
    let scale = gravity + p.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let tol = ZERO_THRUST_REL * scale;
    let mut len = NCOEF - 2; // coefficients in use
    let (mut k0, mut k1) = (0u8, 0u8);
    let norm3 = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    while k0 < 2 && len > 1 && norm3([p[0][0], p[1][0], p[2][0]]) <= tol {
        for q in p.iter_mut() {
            q.copy_within(1..len, 0);
            q[len - 1] = 0.0;
        }
        len -= 1;
        k0 += 1;
    }
    let at_one =
        |p: &[[f64; NCOEF]; 3], len: usize| norm3(std::array::from_fn(|ax| p[ax][..len].iter().sum::<f64>()));
    while k1 < 2 && len > 1 && at_one(&p, len) <= tol {
        // P(tau) = (tau - 1) R(tau) + P(1); D = P / (1 - tau) = -R
        for q in p.iter_mut() {
            let mut r = [0.0; NCOEF];
            r[len - 2] = q[len - 1];
            for i in (1..len - 1).rev() {
                r[i - 1] = q[i] + r[i];
            }
            for i in 0..len - 1 {
                q[i] = -r[i];
            }
            q[len - 1] = 0.0;
        }
        len -= 1;
        k1 += 1;
    }
    (p, (k0, k1))
}

impl Tables {
    /// Tables of `traj` for the bound check `check`; `gravity` (m/s^2) locates the
    /// zero-thrust nodes.
    pub fn new(traj: &Trajectory, check: ThrustCheck, gravity: f64) -> Self {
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
                let (p, (k0, k1)) = match check {
                    ThrustCheck::Continuous => direction_polys(&d, gravity),
                    ThrustCheck::Sampled => ([[0.0; NCOEF]; 3], (0, 0)),
                };
                let mut dir = [[[0.0; NCOEF]; 3]; 3];
                for ax in 0..3 {
                    let mut scale = 1.0;
                    for k in 0..3 {
                        for i in 0..NCOEF - k {
                            dir[k][ax][i] = falling(i + k, k) * p[ax][i + k] * scale;
                        }
                        scale *= inv;
                    }
                }
                SegTable {
                    start: s.start,
                    duration: s.duration,
                    sigma: s.sigma,
                    d,
                    dir,
                    divided: k0 + k1 > 0,
                }
            })
            .collect();
        Self { segs, check, gravity }
    }

    /// The force direction `D` (m/s^2) and its derivatives at `tau` on segment `seg`.
    fn direction(&self, seg: usize, tau: f64) -> ForceDirection {
        let s = &self.segs[seg];
        let mut p = [1.0; NCOEF];
        for i in 1..NCOEF {
            p[i] = p[i - 1] * tau;
        }
        let ev = |k: usize| {
            Vec3::from_fn(|ax, _| s.dir[k][ax][..NCOEF - k].iter().zip(&p).map(|(c, t)| c * t).sum())
        };
        ForceDirection {
            d: ev(0),
            d_dot: ev(1),
            d_ddot: ev(2),
        }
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
        if self.check == ThrustCheck::Continuous {
            return match self.along(seg, tau, veh) {
                Ok(m) => Motors::Ok(m, tau),
                Err(FlatnessError::FreeFall(_)) => Motors::Skipped,
                Err(_) => Motors::Invalid,
            };
        }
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

    /// The continuous check's inversion: the direction from [`Tables::direction`]; where
    /// the force points straight down, the mirrored direction and the collective flipped
    /// back (as in `exact`).
    fn along(&self, seg: usize, tau: f64, veh: &VehicleParams) -> Result<[f64; 4], FlatnessError> {
        self.state(seg, tau, veh).and_then(|st| finite4(st.motors))
    }

    /// The full inverted state of [`Tables::along`] (the motor thrusts of a mirrored
    /// sample already flipped back).
    pub fn state(&self, seg: usize, tau: f64, veh: &VehicleParams) -> Result<FlatState, FlatnessError> {
        let fo = self.flat(seg, tau);
        let force = fo.acc + Vec3::new(0.0, 0.0, self.gravity);
        let mut dir = if self.segs[seg].divided && force.norm() >= PLAIN_FORCE_REL * self.gravity {
            // away from the node the plain force is the more precise: the divided
            // polynomial dropped the node's rounding residual, which shifts its direction
            // by that residual over the distance to the node
            ForceDirection {
                d: force,
                d_dot: fo.jerk,
                d_ddot: fo.snap,
            }
        } else {
            self.direction(seg, tau)
        };
        if dir.d.norm() < FREE_FALL_FRACTION * veh.gravity {
            // a zero of the thrust inside a segment, not at a node: no direction there
            return Err(FlatnessError::FreeFall(dir.d.norm() * veh.mass));
        }
        match invert_along(&fo, &dir, veh) {
            Err(FlatnessError::Singular) => {
                dir.d = -dir.d;
                dir.d_dot = -dir.d_dot;
                dir.d_ddot = -dir.d_ddot;
                let mut st = invert_along(&fo, &dir, veh)?;
                let half = 0.5 * st.f_total;
                st.motors = st.motors.map(|f| f - half);
                st.f_total = -st.f_total;
                Ok(st)
            }
            r => r,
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

#[cfg(feature = "optimiser")]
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
    analyse_for(tab, veh, n, Scope::Report)
}

/// What an [`Analysis`] is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scope {
    /// Everything: the constraints and the path's refined global extremes (reports).
    Report,
    /// The optimiser's inner evaluations: only what decides feasibility and the constraints.
    /// Extremes with a slack above [`ACTIVE_MARGIN`] are taken at their samples (a
    /// sample cannot miss a bound by that much: the refinement moves a value by far
    /// less), and the ripple search covers only the intervals near the bound, not
    /// those near the path's top; so `phi`, its sign and the extremes near the bounds
    /// are those of [`Scope::Report`], the global `max` / `min` may be a sample's.
    Constraints,
}

/// [`analyse`] for `scope`.
pub fn analyse_for(tab: &Tables, veh: &VehicleParams, n: usize, scope: Scope) -> Analysis {
    let b = Bounds::of(veh);
    let mut out = Analysis {
        phi: f64::NEG_INFINITY,
        ..Analysis::invalid()
    };
    // all samples first: the ripple search's level needs the path's top samples
    let nseg = tab.len();
    let mut all_vals: Vec<Option<[f64; 4]>> = vec![None; nseg * n];
    let mut all_taus: Vec<f64> = vec![0.0; nseg * n];
    let step = 1.0 / (n - 1) as f64;
    // per side (upper, lower): the largest sampled `+-f` of any motor on the path
    let mut top = [f64::NEG_INFINITY; 2];
    for seg in 0..nseg {
        let vals = &mut all_vals[seg * n..(seg + 1) * n];
        let taus = &mut all_taus[seg * n..(seg + 1) * n];
        for (i, (v, t)) in vals.iter_mut().zip(taus.iter_mut()).enumerate() {
            let tau = if i == n - 1 { 1.0 } else { i as f64 * step };
            match tab.motors(seg, tau, veh) {
                Motors::Ok(m, used) => {
                    *v = Some(m);
                    *t = used;
                    for f in m {
                        top[0] = top[0].max(f);
                        top[1] = top[1].max(-f);
                    }
                }
                Motors::Skipped => {
                    *v = None;
                    *t = tau;
                    out.skipped += 1;
                }
                Motors::Invalid => return Analysis::invalid(),
            }
        }
    }
    let all_slopes = if scope == Scope::Report && tab.check == ThrustCheck::Continuous {
        slopes(tab, veh, n, &all_vals, &all_taus)
    } else {
        Vec::new()
    };
    for seg in 0..nseg {
        let vals = &all_vals[seg * n..(seg + 1) * n];
        let taus = &all_taus[seg * n..(seg + 1) * n];
        let slopes = all_slopes.get(seg * n..(seg + 1) * n).unwrap_or(&[]);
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
                    if !near && (!best || scope == Scope::Constraints) {
                        if scope == Scope::Constraints {
                            // for phi (which must stay finite when nothing is near a bound)
                            consider(&mut out, &b, raw);
                        }
                        continue;
                    }
                    let e = match tab.check {
                        ThrustCheck::Continuous => refine_brent(tab, veh, raw, taus, vals, i, step),
                        ThrustCheck::Sampled => refine(tab, veh, raw, taus, vals, i, step),
                    };
                    consider(&mut out, &b, e);
                    if b.slack(e.thrust, upper) < ACTIVE_MARGIN {
                        out.extremes.push(e);
                    }
                }
                if tab.check == ThrustCheck::Continuous {
                    let top = match scope {
                        Scope::Report => top[usize::from(!upper)],
                        Scope::Constraints => f64::INFINITY,
                    };
                    let samples = Samples { taus, vals, slopes };
                    hidden_peaks(tab, veh, &mut out, (seg, m, upper), top, samples);
                }
            }
        }
    }
    if out.phi == f64::NEG_INFINITY {
        out.phi = f64::INFINITY; // nothing could be checked
    }
    out
}

/// Fraction of the thrust window within which a sampling interval next to the bound or to
/// the path's top sample is searched for a peak that no sample shows (continuous
/// check).
pub const RIPPLE_MARGIN: f64 = 0.02;

/// Continuous check: on a time-optimal path the thrust rides the bound over wide, nearly
/// flat humps with ripples smaller than the sampling can resolve, and a second peak can
/// sit between two samples that both fall (neither is a discrete local maximum). Every
/// interval `[tau_i, tau_i+1]` with an end within [`RIPPLE_MARGIN`] of the bound or of
/// `top` (the path's largest sampled `+-f` on this side, any motor) is searched by Brent's
/// method; a peak found strictly inside that is not already known is added like a
/// discrete one. `top` is the path's, not the segment's: a ripple rises less than
/// `RIPPLE_MARGIN` above its samples (the premise of this search), so a segment whose
/// samples stay further below the path's top holds neither the global extreme nor, unless
/// near the bound, a constraint; searching each segment's own top cost most of the
/// optimiser's time.
fn hidden_peaks(
    tab: &Tables,
    veh: &VehicleParams,
    out: &mut Analysis,
    (seg, motor, upper): (usize, usize, bool),
    top: f64,
    Samples { taus, vals, slopes }: Samples,
) {
    let b = Bounds::of(veh);
    let sg = if upper { 1.0 } else { -1.0 };
    let g = |i: usize| vals[i].map(|v| sg * v[motor]);
    // `g` rises out of sample i and falls into sample i + 1: a peak between them,
    // however far below the level
    let turning = |i: usize| match (slopes.get(i), slopes.get(i + 1)) {
        (Some(Some(l)), Some(Some(r))) => sg * l[motor] > 0.0 && sg * r[motor] < 0.0,
        _ => false,
    };
    let bound = if upper { b.hi } else { -b.lo };
    let level = (bound.min(top)) - RIPPLE_MARGIN * b.range();
    let neg = |tau: f64| tab.motor(seg, motor, tau, veh).map(|f| -sg * f);
    for i in 0..taus.len() - 1 {
        let (Some(ga), Some(gc)) = (g(i), g(i + 1)) else {
            continue;
        };
        let turns = turning(i);
        if ga.max(gc) < level && !turns {
            continue;
        }
        let (a, c) = (taus[i], taus[i + 1]);
        let x = a + 0.381_966_011_250_105 * (c - a);
        let Some(fx) = neg(x) else { continue };
        if !turns && !parabola_peaks_inside((a, ga), (x, -fx), (c, gc)) {
            continue;
        }
        let window = (a + EDGE, c - EDGE);
        let seed = Some([(a, -ga), (c, -gc)]);
        let (tau, fb) = brent_min(&neg, a, c, (x, fx), seed, Some(window));
        let val = -fb;
        let inside = tau > window.0 && tau < window.1;
        if !(inside && val > ga.max(gc)) {
            continue;
        }
        let known = out
            .extremes
            .iter()
            .chain(out.max.iter())
            .chain(out.min.iter())
            .any(|e| e.seg == seg && e.motor == motor && e.upper == upper && (e.tau - tau).abs() < 1e-6);
        if known {
            continue;
        }
        let e = Extreme {
            seg,
            motor,
            upper,
            tau,
            thrust: sg * val,
            interior: true,
        };
        consider(out, &b, e);
        if b.slack(e.thrust, upper) < ACTIVE_MARGIN {
            out.extremes.push(e);
        }
    }
}

/// One segment's samples for [`hidden_peaks`]: normalised times, motor thrusts (N) and,
/// in a report, their slopes (N per unit `tau`; empty otherwise).
#[derive(Clone, Copy)]
struct Samples<'a> {
    taus: &'a [f64],
    vals: &'a [Option<[f64; 4]>],
    slopes: &'a [Option<[f64; 4]>],
}

/// Step (normalised time) of the one-sided differences of [`slopes`].
const SLOPE_STEP: f64 = 1e-6;

/// The slope of every motor's thrust at every sample (N per unit `tau`), by a one-sided
/// difference into the segment: with them a report also finds a dip narrower than the
/// sampling between two samples far from the path's extremes (the rise out of one
/// sample and the fall into the next).
fn slopes(
    tab: &Tables,
    veh: &VehicleParams,
    n: usize,
    vals: &[Option<[f64; 4]>],
    taus: &[f64],
) -> Vec<Option<[f64; 4]>> {
    (0..vals.len())
        .map(|k| {
            let (seg, i) = (k / n, k % n);
            let v = vals[k]?;
            let h = if i + 1 == n { -SLOPE_STEP } else { SLOPE_STEP };
            match tab.motors(seg, taus[k] + h, veh) {
                Motors::Ok(w, _) => Some(std::array::from_fn(|m| (w[m] - v[m]) / h)),
                _ => None,
            }
        })
        .collect()
}

/// Whether the parabola through three points `(tau, g)` (`a < x < c`) is concave with its
/// vertex strictly inside `(a, c)`: a monotone interval, or one curving upwards, has no
/// peak for Brent's method to find at the sampling's scale.
fn parabola_peaks_inside((a, ga): (f64, f64), (x, gx): (f64, f64), (c, gc): (f64, f64)) -> bool {
    if gx > ga.max(gc) {
        return true;
    }
    // divided differences: g = ga + s1 (t - a) + s2 (t - a) (t - x)
    let s1 = (gx - ga) / (x - a);
    let s2 = ((gc - gx) / (c - x) - s1) / (c - a);
    if s2 >= 0.0 {
        return false;
    }
    // g'(t) = s1 + s2 (2 t - a - x) = 0
    let vertex = 0.5 * (a + x) - 0.5 * s1 / s2;
    vertex > a && vertex < c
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

/// [`ThrustCheck::Continuous`]: the maximum of `sign * f_motor` over the sampling bracket
/// of the discrete local maximum at sample `i` (`[tau_{i-1}, tau_{i+1}]`, or the first /
/// last interval for an end sample) by Brent's method (golden section with parabolic
/// steps), started at the sample; the best point evaluated is returned, so the result is
/// never below the sample. A smooth function that is largest at sample `i` among its
/// neighbours has a local maximum in that bracket, so no peak between samples is lost.
fn refine_brent(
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
    let neg = |tau: f64| tab.motor(raw.seg, raw.motor, tau, veh).map(|f| -sg * f);
    let gi = sg * raw.thrust;
    let (a, c) = if i == 0 {
        (taus[0], (taus[0] + step).min(1.0))
    } else if i + 1 == n {
        ((taus[n - 1] - step).max(0.0), taus[n - 1])
    } else {
        if vals[i - 1].is_none() || vals[i + 1].is_none() {
            return raw;
        }
        (taus[i - 1], taus[i + 1])
    };
    let at = |j: usize| vals[j].map(|v| (taus[j], -sg * v[raw.motor]));
    let finish = |(bt, fb): (f64, f64)| {
        let (tau, val) = if -fb > gi { (bt, -fb) } else { (taus[i], gi) };
        Extreme {
            tau,
            thrust: sg * val,
            interior: tau > a + EDGE && tau < c - EDGE,
            ..raw
        }
    };
    let (x0, seed) = if i == 0 || i + 1 == n {
        // start inside, the end value is kept as the best so far
        let x = a + 0.381_966_011_250_105 * (c - a);
        let Some(fx) = neg(x) else { return raw };
        let Some(other) = (if i == 0 { at(1) } else { at(n - 2) }) else {
            return raw;
        };
        let end = (taus[i], -gi);
        // the end is the maximum when the thrust falls away from it at once and the
        // samples show no interior peak; the first test is needed next to a free-fall
        // node, where a peak can be narrower than the sampling (tests/continuous.rs)
        let inward = taus[i] + if i == 0 { EDGE } else { -EDGE };
        let Some(fin) = neg(inward) else { return raw };
        if fin < end.1 {
            // rising away from the end: a peak next to it, searched from there
            return finish(brent_min(&neg, a, c, (inward, fin), Some([end, other]), None));
        }
        let (l, r) = if i == 0 { (end, other) } else { (other, end) };
        if !parabola_peaks_inside((l.0, -l.1), (x, -fx), (r.0, -r.1)) {
            return raw;
        }
        ((x, fx), Some([end, other]))
    } else {
        ((taus[i], -gi), at(i - 1).zip(at(i + 1)).map(|(l, r)| [l, r]))
    };
    finish(brent_min(&neg, a, c, x0, seed, None))
}

/// Brent's `localmin` on `[a, b]` from the evaluated start `(x, f(x))`; returns the best
/// point evaluated (a `None` value ends the search). With `window = Some((lo, hi))` the
/// caller keeps only a minimum strictly inside `(lo, hi)`: the search stops as soon as its
/// bracket (which always holds the best point) has left that window, since its result
/// would be discarded (a monotone interval otherwise costs the whole golden-section
/// descent to the end).
fn brent_min(
    f: &dyn Fn(f64) -> Option<f64>,
    mut a: f64,
    mut b: f64,
    (x0, f0): (f64, f64),
    seed: Option<[(f64, f64); 2]>,
    window: Option<(f64, f64)>,
) -> (f64, f64) {
    const CGOLD: f64 = 0.381_966_011_250_105;
    let (mut x, mut w, mut v) = (x0, x0, x0);
    let (mut fx, mut fw, mut fv) = (f0, f0, f0);
    let (mut d, mut e) = (0.0f64, 0.0f64);
    if let Some([p, q]) = seed {
        // two more evaluated points: the first step can be parabolic at once
        let (p, q) = if p.1 <= q.1 { (p, q) } else { (q, p) };
        (w, fw, v, fv) = (p.0, p.1, q.0, q.1);
        (d, e) = (b - a, b - a);
    }
    for _ in 0..BRENT_MAX_ITER {
        let m = 0.5 * (a + b);
        let tol = 1e-12 * x.abs() + 0.25 * BRENT_XTOL;
        let t2 = 2.0 * tol;
        if (x - m).abs() <= t2 - 0.5 * (b - a) {
            break;
        }
        if window.is_some_and(|(lo, hi)| b <= lo || a >= hi) {
            break;
        }
        let mut golden = true;
        if e.abs() > tol {
            // parabola through x, w, v
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            } else {
                q = -q;
            }
            if p.abs() < (0.5 * q * e).abs() && p > q * (a - x) && p < q * (b - x) {
                e = d;
                d = p / q;
                let u = x + d;
                if u - a < t2 || b - u < t2 {
                    d = if x < m { tol } else { -tol };
                }
                golden = false;
            }
        }
        if golden {
            e = if x < m { b - x } else { a - x };
            d = CGOLD * e;
        }
        let u = if d.abs() >= tol {
            x + d
        } else if d > 0.0 {
            x + tol
        } else {
            x - tol
        };
        let Some(fu) = f(u) else { break };
        let settled = !golden && (u - x).abs() < BRENT_SETTLE_STEP && (fu - fx).abs() < BRENT_VTOL;
        if fu <= fx {
            if u < x {
                b = x;
            } else {
                a = x;
            }
            (v, fv, w, fw, x, fx) = (w, fw, x, fx, u, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                (v, fv, w, fw) = (w, fw, u, fu);
            } else if fu <= fv || v == x || v == w {
                (v, fv) = (u, fu);
            }
        }
        if settled {
            break;
        }
    }
    (x, fx)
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
