//! The planner node: turns a mission request into a whole flight (take-off or a smooth
//! transition from the current reference, the mission planned with Sec. IV, a roll back
//! upright when it ends inverted, and the landing) and publishes it as one trajectory.
//!
//! ## The flight
//! A [`MissionRequest`] stamped `t` is answered by one [`TrajectoryMsg`] starting at
//! `start_ns = t + plan_delay_s`, made of pieces planned separately and joined end to
//! start ([`PieceKind`]):
//!
//! 1. **Lead-in** to the mission's first waypoint (with its yaw), from where the vehicle
//!    is at `start_ns`:
//!    * on the ground (no previous trajectory: `home` at z = 0; or the previous one has
//!      ended landed, its final z within [`LANDED_HEIGHT_M`] of the ground, at rest): a
//!      vertical [`PieceKind::TakeOff`] to the first waypoint's height, then a
//!      horizontal [`PieceKind::Traverse`] when the waypoint is more than
//!      [`TRAVERSE_MIN_M`] away sideways (the vehicle never slides along the ground);
//!    * flying: the previous trajectory's reference at `start_ns` (position and
//!      derivatives 1-4 of x, y, z and yaw) is the first node of a
//!      [`PieceKind::Transition`], so the new reference continues the old one exactly
//!      (C^4) at `start_ns`. From a moving reference the transition is checked against
//!      the vehicle's own bounds (it starts with the old reference's thrust, which may be
//!      at a bound); when none fits (mid-manoeuvre), the flight first flies the rest of
//!      the previous one up to its next rest ([`PieceKind::Continuation`]: the same
//!      polynomials, the current segment re-expanded from `start_ns`), then transitions
//!      from there. When the reference at rest hovers inverted and the mission starts
//!      upright, a [`PieceKind::RollUpright`] comes first. A mission that starts
//!      inverted is only joined to an inverted reference.
//! 2. **The mission**, planned exactly like `aerobat plan`: the closed form of Sec. IV for
//!    fixed segment times, otherwise minimum time within the motor bounds (Sec. IV.A,
//!    Eqs. 25-27) narrowed by the request's `thrust_margin`. Conditions no segment time
//!    can meet (a free-fall node on a vehicle with `f_min > 0`, an inverted segment on
//!    one that cannot reverse its thrust, a fixed acceleration whose thrust is outside
//!    `4 [f_min, f_max]`) are refused first, naming the waypoint. A fixed-time mission
//!    whose motor thrusts pass the bounds anywhere (the continuous check, Eq. 26 between
//!    samples) is refused unless `planner.allow_over_bounds`, and then flown (as
//!    `aerobat plan` plans it) with a note in the status reason; a note from the
//!    configured `thrust_check` alone is kept as a note. A minimum-time plan made within
//!    the sampled bounds that passes them between samples is planned again within the
//!    true extremes (a plan that passes is kept as it is). An inverted segment on a
//!    backend that cannot give a negative collective is refused first, naming the segment
//!    and the backend ([`PlannerNode::with_capabilities`]), and on such a backend every
//!    plan keeps each motor at or above 0 N.
//!
//! Every flight is checked last against the geofence (`planner.geofence_min_m`,
//! `geofence_max_m`) and the speed limit (`planner.max_speed_mps`) at
//! [`LIMIT_SAMPLES`] points per segment: a flight that leaves them is refused, naming
//! the piece, the time and the point.
//! 3. **Roll back upright** ([`PieceKind::RollUpright`]) when the mission ends inverted
//!    (sigma -1 on its last segment; with or without `land`, so every flight the planner
//!    can finish ends upright): the time reverse of the Fig. 2 path (feasible because
//!    Fig. 2 is: time reversal keeps accelerations and snap, flips velocity and jerk, and
//!    leaves the motor thrusts unchanged along the reversed path): from the final
//!    position `P` through a free-fall node with sigma +1 at `P + 0.2 u + 0.27 z` to
//!    `P + 0.4 u`, `u = (-sin psi, cos psi, 0)` across the heading (the flip is a roll
//!    about the body x axis), 0.52 s per segment. When its predicted thrusts pass the
//!    bounds or it would come closer than [`ROLL_MIN_HEIGHT_M`] to the ground, the flight
//!    ends hovering inverted without landing and the (`PLAN_OK`) status says why.
//! 4. **Landing** (with `land`): straight down to `(x, y, touchdown_z_m)`, at rest. The
//!    end point is a little below the ground (default -2 cm), so the reference passes
//!    z = 0 still descending slowly (about 0.1 m/s for a 1 m descent) and the vehicle
//!    surely touches down; the sim's ground contact stops it at z = 0 and the controller
//!    goes idle once landed.
//!
//! ## Commands
//! An operator's [`VehicleCommand`] (`aerobat land|hold|disarm`) is answered like a
//! mission, with a [`PlanStatus`] carrying its request id ([`PlannerNode::on_command`]):
//!
//! * **hold**: from the reference at `stamp + plan_delay_s`, a [`PieceKind::Stop`] to
//!   rest: over `T = max(1 s, |v| / 1 m/s^2)` to `p + v T / 2` (where a constant
//!   deceleration from `v` would stop; the yaw alike), checked against the motor bounds
//!   and the ground and retried at 1.5-4 `T`; when no stop fits (mid-manoeuvre, e.g. in
//!   the free fall of a flip) the previous flight is flown up to its next rest
//!   ([`PieceKind::Continuation`]). The vehicle then hovers there (inverted, if it was).
//! * **land**: the same stop, a roll upright when inverted, then the landing.
//! * **disarm**: allowed when the reference is on the ground (no flight, the last one
//!   has ended landed, or it is in its last [`LANDED_HEIGHT_M`] above the ground before
//!   it ends landed: the vehicle touches down before the landing's end); in the air, or before a flight that is to start, only with
//!   `force` (an emergency stop: the vehicle falls). Answered `PLAN_OK` without a
//!   trajectory; the controller then goes idle (motors idle, disarmed) and the planner
//!   forgets the flight: the next one takes off from the reference's ground point.
//!
//! Land and hold on the ground are refused (`PLAN_INVALID`), as is a command that fails
//! `validate()`.
//!
//! ## Junctions and durations
//! Every generated piece is one 9th-order segment in Hermite form
//! (`aerobat_planner::poly`): its ten boundary values per axis are the position and
//! derivatives 1-4 of the state it starts from and of the state it ends in, so each
//! junction is C^4 by construction (the mission's own ends are at rest unless its end
//! waypoints fix derivatives, and the pieces take those values over exactly). Sigma is
//! kept per segment. A rest-to-rest piece is the 9th-order smoothstep
//! `s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9`, whose peak slope is
//! `s'(1/2) = 630 / 256`. Its duration is
//! `T = max(1 s, 2.461 d / climb_speed_mps, 2.461 |d_psi| / yaw_rate_dps)`
//! ([`rest_to_rest_time`]): the peak speed is `climb_speed_mps` and the peak yaw rate
//! `yaw_rate_dps` (fixed durations rather than minimum time: take-off and landing
//! need slack, not speed). A transition from a moving state also gets
//! `T >= |v0| / 2 m/s^2`. Each generated piece from rest is checked against the motor
//! bounds narrowed by [`GENERATED_RESERVE`] of the thrust window (one from a moving
//! reference against the bounds themselves) and for not going below the ground (nor
//! below its lower end, with 1 mm of slack); a failing one is retried at 1.5, 2, 3, 4, 0.75 and 0.5 times
//! the duration, then refused. The yaw of the mission is shifted by a whole number of
//! turns to the one nearest the vehicle's heading (no 360 deg spin after a heading
//! that wound up).

use crate::autopilot::Capabilities;
use crate::bridge::BridgeConfig;
use crate::NodeError;
use aerobat_convert::prelude::*;
use aerobat_messages::{
    Header, MissionRequest, PlanStatus, Trajectory as TrajectoryMsg, VehicleCommand, COMMAND_DISARM,
    COMMAND_LAND, MAX_SEGMENTS, PLAN_FAILED, PLAN_INFEASIBLE, PLAN_INVALID, PLAN_OK,
};
use aerobat_model::{ActuatorKind, VehicleParams};
use aerobat_planner::poly::{basis, eval_derivs, NCOEF};
use aerobat_planner::{
    minimum_time, thrust_extremes_with, Mission, PathSpec, PlanError, Segment, ThrustCheck, Trajectory,
    Waypoint, YAW,
};
use aerobat_vehicle::VehicleConfig;
use serde::{Deserialize, Serialize};

/// `[planner]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// The trajectory planned for a request stamped `t` starts at `t + plan_delay_s`
    /// (stack clock), s: the planner's time budget. Lock-step waits for it.
    pub plan_delay_s: f64,
    /// Peak speed of the take-off, traverse, transition and landing pieces, m/s (the
    /// average is `1 / 2.461` of it; module docs).
    pub climb_speed_mps: f64,
    /// Peak yaw rate of those pieces, deg/s.
    pub yaw_rate_dps: f64,
    /// Height the landing ends at, m (<= 0: a little below the ground so that the vehicle
    /// surely touches down; module docs).
    pub touchdown_z_m: f64,
    /// Land after the mission (default true).
    pub land: bool,
    /// How the motor bounds of planned paths are checked (minimum time, the bounds
    /// note, the generated pieces) when the mission does not say: `"sampled"` (default,
    /// the former check, which the reference flights in `recordings/` were planned
    /// with) or `"continuous"` (the true extremes between samples and the analytic limits
    /// at free-fall nodes, `aerobat_planner::ThrustCheck`; what `aerobat plan` uses).
    pub thrust_check: ThrustCheck,
    /// Fly a fixed-time mission whose predicted motor thrusts pass the bounds (default
    /// false: refused before flight, naming the motor, the thrust and the segment).
    pub allow_over_bounds: bool,
    /// Lower corner of the geofence, ENU m: every point of the planned flight (all its
    /// pieces) must lie inside the box, or the mission is refused.
    pub geofence_min_m: [f64; 3],
    /// Upper corner of the geofence, ENU m.
    pub geofence_max_m: [f64; 3],
    /// Speed limit of the planned flight, m/s: a plan faster anywhere is refused.
    pub max_speed_mps: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            plan_delay_s: 0.5,
            climb_speed_mps: 0.5,
            yaw_rate_dps: 90.0,
            touchdown_z_m: -0.02,
            land: true,
            thrust_check: ThrustCheck::Sampled,
            allow_over_bounds: false,
            geofence_min_m: [-50.0, -50.0, -0.5],
            geofence_max_m: [50.0, 50.0, 30.0],
            max_speed_mps: 20.0,
        }
    }
}

impl PlannerConfig {
    /// Checks every field; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !(self.plan_delay_s > 0.0 && self.plan_delay_s <= 10.0) {
            return Err((
                "planner.plan_delay_s".into(),
                format!("must be in (0, 10] s, got {}", self.plan_delay_s),
            ));
        }
        if !(self.climb_speed_mps > 0.0 && self.climb_speed_mps <= 5.0) {
            return Err((
                "planner.climb_speed_mps".into(),
                format!("must be in (0, 5] m/s, got {}", self.climb_speed_mps),
            ));
        }
        if !(self.yaw_rate_dps > 0.0 && self.yaw_rate_dps <= 720.0) {
            return Err((
                "planner.yaw_rate_dps".into(),
                format!("must be in (0, 720] deg/s, got {}", self.yaw_rate_dps),
            ));
        }
        if !(self.touchdown_z_m >= -0.1 && self.touchdown_z_m <= 0.0) {
            return Err((
                "planner.touchdown_z_m".into(),
                format!("must be in [-0.1, 0] m, got {}", self.touchdown_z_m),
            ));
        }
        if !(self.max_speed_mps > 0.0 && self.max_speed_mps <= 100.0) {
            return Err((
                "planner.max_speed_mps".into(),
                format!("must be in (0, 100] m/s, got {}", self.max_speed_mps),
            ));
        }
        let (lo, hi) = (self.geofence_min_m, self.geofence_max_m);
        for (ax, name) in ["x", "y", "z"].iter().enumerate() {
            if !(lo[ax].is_finite() && hi[ax].is_finite() && lo[ax] < hi[ax]) {
                return Err((
                    "planner.geofence_min_m".into(),
                    format!(
                        "{name}: must be finite and below geofence_max_m's ({} < {} is false)",
                        lo[ax], hi[ax]
                    ),
                ));
            }
        }
        if !(lo[2] <= self.touchdown_z_m && hi[2] > 0.0 && (0..2).all(|a| lo[a] <= 0.0 && hi[a] >= 0.0)) {
            return Err((
                "planner.geofence_min_m".into(),
                format!(
                    "the geofence [{lo:?}, {hi:?}] m must hold home (0, 0, 0) and the touchdown height {} m",
                    self.touchdown_z_m
                ),
            ));
        }
        Ok(())
    }
}

/// Samples per segment of the geofence and speed check of a planned flight.
pub const LIMIT_SAMPLES: usize = 256;

/// A previous trajectory that ends at rest at most this high, m, has ended landed: the
/// next flight starts with a take-off from the ground below its end.
pub const LANDED_HEIGHT_M: f64 = 0.05;
/// Take-off: a horizontal traverse follows the vertical climb when the first waypoint is
/// more than this far sideways from the ground point, m.
pub const TRAVERSE_MIN_M: f64 = 0.01;
/// Peak of the 9th-order smoothstep's slope, `s'(1/2) = 630 / 256`: a rest-to-rest piece
/// of length `d` and duration `T` peaks at `2.461 d / T`.
pub const SMOOTHSTEP_PEAK_SLOPE: f64 = 630.0 / 256.0;
/// Shortest generated piece, s.
pub const MIN_PIECE_TIME_S: f64 = 1.0;
/// Generated pieces stay this fraction of the thrust window `f_max - f_min` inside each
/// motor bound (room for the feedback).
pub const GENERATED_RESERVE: f64 = 0.1;
/// The roll back upright: sideways offset of its free-fall node, m (Fig. 2: 0.2 m).
pub const ROLL_SIDEWAYS_M: f64 = 0.2;
/// ... its height above the start, m (Fig. 2: 0.27 m).
pub const ROLL_RISE_M: f64 = 0.27;
/// ... its segment durations, s (Fig. 2: 0.52 s each).
pub const ROLL_SEGMENT_S: f64 = 0.52;
/// ... the lowest height it may reach, m.
pub const ROLL_MIN_HEIGHT_M: f64 = 0.2;
/// A transition from a moving state lasts at least `|v0| / TRANSITION_DECEL`, m/s^2.
const TRANSITION_DECEL: f64 = 2.0;
/// Duration factors tried for a generated piece that fails its check.
const RETRY_FACTORS: [f64; 7] = [1.0, 1.5, 2.0, 3.0, 4.0, 0.75, 0.5];
/// Derivatives below this are rest (SI units).
const REST_TOL: f64 = 1e-6;

/// What a piece of the flight is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PieceKind {
    /// Vertical climb from the ground.
    TakeOff,
    /// Horizontal move after the climb, to the mission's first waypoint.
    Traverse,
    /// From the previous trajectory's reference to the mission's first waypoint.
    Transition,
    /// The rest of the previous flight from the start up to its next rest (when no
    /// transition can start from the moving reference).
    Continuation,
    /// The mission as requested (Sec. IV).
    Mission,
    /// From hovering inverted to hovering upright through a free-fall node.
    RollUpright,
    /// Straight down to the ground.
    Landing,
    /// From a moving reference to rest, for a hold or a land command.
    Stop,
}

impl PieceKind {
    /// Lower-case name for logs and reasons.
    pub fn name(self) -> &'static str {
        match self {
            PieceKind::TakeOff => "take-off",
            PieceKind::Traverse => "traverse",
            PieceKind::Transition => "transition",
            PieceKind::Continuation => "continuation",
            PieceKind::Mission => "mission",
            PieceKind::RollUpright => "roll upright",
            PieceKind::Landing => "landing",
            PieceKind::Stop => "stop",
        }
    }
}

/// One piece of a flight: its kind and its trajectory on its own clock (from 0).
#[derive(Clone, Debug, PartialEq)]
pub struct Piece {
    /// What it is.
    pub kind: PieceKind,
    /// Its segments, the first starting at 0 s.
    pub trajectory: Trajectory,
}

/// Where a piece lies in the joined flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PieceInfo {
    /// What it is.
    pub kind: PieceKind,
    /// Index of its first segment in the flight.
    pub first_segment: usize,
    /// Its segments, count.
    pub segments: usize,
    /// Its start on the flight's clock, s.
    pub start_s: f64,
    /// Its duration, s.
    pub duration_s: f64,
}

/// The answer to one request.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanOutput {
    /// The status to publish (after the trajectory).
    pub status: PlanStatus,
    /// The flight with `PLAN_OK`, else none (the controller keeps flying what it flies).
    pub trajectory: Option<Box<TrajectoryMsg>>,
    /// The pieces of the flight with `PLAN_OK` (empty otherwise).
    pub pieces: Vec<PieceInfo>,
    /// The whole reason (the status holds at most 127 bytes of it); empty when there is
    /// nothing to say.
    pub reason: String,
}

/// The previous flight, as the node keeps it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PreviousPlan {
    /// Stack time of its t = 0, ns.
    pub start_ns: u64,
    /// Its id.
    pub trajectory_id: u64,
    /// The request it answered.
    pub request_id: u64,
    /// Its segments.
    pub trajectory: Trajectory,
}

/// What [`PlannerNode::state`] saves and [`PlannerNode::restore`] takes back.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannerState {
    /// The newest published flight.
    pub previous: Option<PreviousPlan>,
    /// Id of the next trajectory (>= 1).
    pub next_trajectory_id: u64,
    /// Sequence number of the next trajectory message.
    pub trajectory_seq: u64,
    /// Sequence number of the next status message.
    pub status_seq: u64,
    /// Where a disarm left the vehicle, `[x, y, yaw]` (m, m, rad), when it came after the
    /// newest flight: the next flight takes off from there.
    #[serde(default)]
    pub disarmed_at: Option<[f64; 3]>,
}

/// Position and derivatives 1-4 of x, y, z (m, m/s, ...) and yaw (rad, rad/s, ...):
/// `jet[axis][order]`.
type Jet = [[f64; 5]; 4];

/// Why a request was not planned: a `PLAN_*` code and the reason.
struct Refusal {
    status: u8,
    reason: String,
}

fn refuse(status: u8, reason: impl Into<String>) -> Refusal {
    Refusal {
        status,
        reason: reason.into(),
    }
}

/// Duration of a rest-to-rest piece over `distance` m and `yaw_change` rad (module docs):
/// `max(1 s, 2.461 d / v, 2.461 |d_psi| / yaw rate)`, s.
pub fn rest_to_rest_time(cfg: &PlannerConfig, distance: f64, yaw_change: f64) -> f64 {
    (SMOOTHSTEP_PEAK_SLOPE * distance.abs() / cfg.climb_speed_mps)
        .max(SMOOTHSTEP_PEAK_SLOPE * yaw_change.abs() / cfg.yaw_rate_dps.to_radians())
        .max(MIN_PIECE_TIME_S)
}

/// Joins pieces into one flight: each piece's segments shifted to start where the
/// previous piece ends (coefficients and sigma unchanged: they are in the segment's own
/// normalised time). Refuses an empty flight or one of more than [`MAX_SEGMENTS`]
/// segments, with a reason that counts the segments of every piece.
pub fn join_pieces(pieces: &[Piece]) -> Result<(Trajectory, Vec<PieceInfo>), String> {
    let total: usize = pieces.iter().map(|p| p.trajectory.segments.len()).sum();
    if total > MAX_SEGMENTS {
        let parts: Vec<String> = pieces
            .iter()
            .map(|p| format!("{} {}", p.kind.name(), p.trajectory.segments.len()))
            .collect();
        return Err(format!(
            "the flight needs {total} segments, more than the {MAX_SEGMENTS} of a trajectory message ({})",
            parts.join(", ")
        ));
    }
    if total == 0 {
        return Err("the flight has no segment".into());
    }
    let mut segments = Vec::with_capacity(total);
    let mut infos = Vec::with_capacity(pieces.len());
    let mut t = 0.0;
    for p in pieces {
        let start_s = t;
        let first_segment = segments.len();
        for s in &p.trajectory.segments {
            segments.push(Segment {
                start: t,
                ..s.clone()
            });
            t += s.duration;
        }
        infos.push(PieceInfo {
            kind: p.kind,
            first_segment,
            segments: p.trajectory.segments.len(),
            start_s,
            duration_s: t - start_s,
        });
    }
    Ok((Trajectory { segments }, infos))
}

/// The jet of segment `seg` at normalised time `tau` (physical derivatives).
fn segment_jet(seg: &Segment, tau: f64) -> Jet {
    let mut jet = [[0.0; 5]; 4];
    let inv = 1.0 / seg.duration;
    for (ax, out) in jet.iter_mut().enumerate() {
        *out = eval_derivs(&seg.coeffs[ax], tau);
        let mut f = 1.0;
        for v in out.iter_mut() {
            *v *= f;
            f *= inv;
        }
    }
    jet
}

fn start_jet(t: &Trajectory) -> Jet {
    segment_jet(&t.segments[0], 0.0)
}

fn end_jet(t: &Trajectory) -> Jet {
    segment_jet(t.segments.last().expect("a piece has segments"), 1.0)
}

/// A jet at rest at `pos` with heading `yaw` (rad).
fn rest_jet(pos: [f64; 3], yaw: f64) -> Jet {
    let mut j = [[0.0; 5]; 4];
    for ax in 0..3 {
        j[ax][0] = pos[ax];
    }
    j[YAW][0] = yaw;
    j
}

fn at_rest(j: &Jet) -> bool {
    j.iter().all(|ax| ax[1..].iter().all(|d| d.abs() <= REST_TOL))
}

fn pos(j: &Jet) -> [f64; 3] {
    [j[0][0], j[1][0], j[2][0]]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// One segment of duration `t` (s) from `start` to `end` in Hermite form (Sec. IV's
/// 9th-order polynomial with the ten boundary values of each axis given).
fn hermite(start: &Jet, end: &Jet, t: f64, sigma: f64) -> Option<Segment> {
    let b = basis();
    let mut coeffs = [[0.0; NCOEF]; 4];
    for ax in 0..4 {
        let mut nu = [0.0; NCOEF];
        let mut tp = 1.0;
        for m in 0..5 {
            nu[m] = tp * start[ax][m];
            nu[5 + m] = tp * end[ax][m];
            tp *= t;
        }
        for (r, c) in coeffs[ax].iter_mut().enumerate() {
            *c = (0..NCOEF).map(|v| b.h[r][v] * nu[v]).sum();
            if !c.is_finite() {
                return None;
            }
        }
    }
    Some(Segment {
        start: 0.0,
        duration: t,
        coeffs,
        sigma,
    })
}

/// The `PLAN_*` code of a planner error.
fn plan_error(e: &PlanError, margin_given: bool) -> Refusal {
    let status = match e {
        PlanError::TooFewWaypoints(_)
        | PlanError::BadWaypoint { .. }
        | PlanError::BadTimes(_)
        | PlanError::Singular { .. }
        | PlanError::InvalidOption(_) => PLAN_INVALID,
        PlanError::Vehicle(_) if margin_given => PLAN_INVALID,
        PlanError::Infeasible(_) => PLAN_INFEASIBLE,
        PlanError::Vehicle(_) | PlanError::NotFinite | PlanError::NoConvergence(_) => PLAN_FAILED,
    };
    let reason = match e {
        PlanError::Vehicle(v) if margin_given => format!("timing.thrust_margin leaves no room: {v}"),
        _ => e.to_string(),
    };
    refuse(status, reason)
}

/// `v` with its motor bounds narrowed by [`GENERATED_RESERVE`] of the thrust window
/// (what generated pieces are checked against).
fn reserve_of(v: &VehicleParams) -> VehicleParams {
    let mut reserve = v.clone();
    let r = GENERATED_RESERVE * (v.actuator.f_max - v.actuator.f_min);
    reserve.actuator.f_min += r;
    reserve.actuator.f_max -= r;
    reserve
}

/// The pure planner: mission requests in, plan status and trajectory out (module docs).
#[derive(Clone, Debug)]
pub struct PlannerNode {
    vehicle: VehicleParams,
    reserve: VehicleParams,
    cfg: PlannerConfig,
    home: [f64; 2],
    home_yaw: f64,
    /// `bridge.backend` and what it can fly ([`Self::with_capabilities`]).
    backend: &'static str,
    caps: Capabilities,
    state: PlannerState,
}

impl PlannerNode {
    /// A planner for `vehicle` (its `[vehicle]` table) with `cfg`; the vehicle stands at
    /// `home` (`[x, y]`, m, on the ground) with heading `home_yaw_deg` (deg) until the
    /// first flight.
    pub fn new(
        vehicle: &VehicleConfig,
        cfg: &PlannerConfig,
        home: [f64; 2],
        home_yaw_deg: f64,
    ) -> Result<Self, NodeError> {
        cfg.validate().map_err(|(f, r)| NodeError::config(f, r))?;
        vehicle
            .vehicle
            .validate()
            .map_err(|e| NodeError::config("stack.vehicle", e.to_string()))?;
        if !(home.iter().all(|v| v.is_finite()) && home_yaw_deg.is_finite()) {
            return Err(NodeError::config("stack.home", "must be finite"));
        }
        let v = vehicle.vehicle.clone();
        let sim = BridgeConfig::default();
        Ok(Self {
            reserve: reserve_of(&v),
            caps: Capabilities::of(&sim, v.actuator.f_min),
            backend: sim.backend.name(),
            vehicle: v,
            cfg: cfg.clone(),
            home,
            home_yaw: home_yaw_deg.to_radians(),
            state: PlannerState {
                previous: None,
                next_trajectory_id: 1,
                trajectory_seq: 0,
                status_seq: 0,
                disarmed_at: None,
            },
        })
    }

    /// Plans for a backend (named `backend` in refusals) that flies `caps` (a planner
    /// from [`Self::new`] plans for the simulator). Without a negative collective, an
    /// inverted segment is refused before take-off with [`Capabilities::check_mission`]'s
    /// reason, and every plan keeps each motor at or above 0 N (what a mixer that
    /// clips at zero can give).
    pub fn with_capabilities(mut self, backend: &'static str, caps: Capabilities) -> Self {
        if !caps.negative_collective {
            self.vehicle.actuator.f_min = self.vehicle.actuator.f_min.max(0.0);
            self.reserve = reserve_of(&self.vehicle);
        }
        self.backend = backend;
        self.caps = caps;
        self
    }

    /// Request 0, stamped 0, for the stack config's start mission.
    pub fn initial_request(mission: &Mission) -> Result<MissionRequest, NodeError> {
        MissionRequest::from_mission(Header::new(0, 0), 0, mission)
            .map_err(|e| NodeError::config("stack.mission", e.to_string()))
    }

    /// The config.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// The newest published flight.
    pub fn previous(&self) -> Option<&PreviousPlan> {
        self.state.previous.as_ref()
    }

    /// The state to save.
    pub fn state(&self) -> PlannerState {
        self.state.clone()
    }

    /// Takes a saved state back; refused (state unchanged) when its trajectory would not
    /// make a valid message or the id counter is 0.
    pub fn restore(&mut self, state: PlannerState) -> Result<(), NodeError> {
        if state.next_trajectory_id == 0 {
            return Err(NodeError::Input(
                "PlannerState.next_trajectory_id: must be >= 1".into(),
            ));
        }
        if let Some(p) = &state.previous {
            TrajectoryMsg::from_planner(Header::default(), 1, 0, p.start_ns, &p.trajectory)?;
        }
        self.state = state;
        Ok(())
    }

    /// Plans the flight for `req` (module docs). With `PLAN_OK` the trajectory starts at
    /// `req.header.stamp_ns + plan_delay_s` and becomes the previous flight; otherwise
    /// there is no trajectory and the node's state is unchanged (but for the status
    /// sequence number).
    pub fn on_request(&mut self, req: &MissionRequest) -> PlanOutput {
        let header = self.status_header(req.header.stamp_ns);
        let planned = self.plan(req);
        self.answer(header, req.request_id, planned)
    }

    /// Answers an operator's command (module docs, "Commands"): land and hold as a new
    /// flight from the reference at `stamp + plan_delay_s` (like a mission's), disarm as
    /// a `PLAN_OK` status without a trajectory when it may be done. A refusal leaves the
    /// node's state unchanged (but for the status sequence number).
    pub fn on_command(&mut self, c: &VehicleCommand) -> PlanOutput {
        let header = self.status_header(c.header.stamp_ns);
        if let Err(e) = c.validate() {
            return self.refused(header, c.request_id, refuse(PLAN_INVALID, e.to_string()));
        }
        if c.command == COMMAND_DISARM {
            return match self.disarm(c) {
                Ok(note) => PlanOutput {
                    status: PlanStatus::new(header, c.request_id, PLAN_OK, 0, 0.0, 0, &note),
                    trajectory: None,
                    pieces: vec![],
                    reason: note,
                },
                Err(r) => self.refused(header, c.request_id, r),
            };
        }
        let planned = self.stop_flight(c);
        self.answer(header, c.request_id, planned)
    }

    /// The status header of an answer to a request stamped `stamp` (ns); counts it.
    fn status_header(&mut self, stamp: u64) -> Header {
        let header = Header::new(stamp, self.state.status_seq);
        self.state.status_seq += 1;
        header
    }

    /// Publishes a planned flight (it becomes the previous one) or the refusal.
    #[allow(clippy::type_complexity)]
    fn answer(
        &mut self,
        header: Header,
        request_id: u64,
        planned: Result<(Trajectory, Vec<PieceInfo>, u64, String), Refusal>,
    ) -> PlanOutput {
        let (joined, pieces, start_ns, note) = match planned {
            Ok(p) => p,
            Err(r) => return self.refused(header, request_id, r),
        };
        let id = self.state.next_trajectory_id;
        let th = Header::new(header.stamp_ns, self.state.trajectory_seq);
        let msg = match TrajectoryMsg::from_planner(th, id, request_id, start_ns, &joined) {
            Ok(msg) => msg,
            Err(e) => return self.refused(header, request_id, refuse(PLAN_FAILED, e.to_string())),
        };
        self.state.next_trajectory_id += 1;
        self.state.trajectory_seq += 1;
        self.state.disarmed_at = None;
        let status = PlanStatus::new(
            header,
            request_id,
            PLAN_OK,
            id,
            joined.duration(),
            joined.segments.len() as u32,
            &note,
        );
        self.state.previous = Some(PreviousPlan {
            start_ns,
            trajectory_id: id,
            request_id,
            trajectory: joined,
        });
        PlanOutput {
            status,
            trajectory: Some(Box::new(msg)),
            pieces,
            reason: note,
        }
    }

    fn refused(&self, header: Header, request_id: u64, r: Refusal) -> PlanOutput {
        PlanOutput {
            status: PlanStatus::new(header, request_id, r.status, 0, 0.0, 0, &r.reason),
            trajectory: None,
            pieces: vec![],
            reason: r.reason,
        }
    }

    /// The start of a flight answering a request stamped `stamp` (ns).
    fn start_of(&self, stamp: u64, what: &str) -> Result<u64, Refusal> {
        let delay_ns = (self.cfg.plan_delay_s * 1e9).round() as u64;
        stamp.checked_add(delay_ns).ok_or_else(|| {
            refuse(
                PLAN_INVALID,
                format!("{what}.header.stamp_ns: too large to add the plan delay"),
            )
        })
    }

    /// Land or hold: from the reference at the start, a stop to rest (or the previous
    /// flight up to its next rest), then for land a roll upright when inverted and the
    /// landing.
    #[allow(clippy::type_complexity)]
    fn stop_flight(&self, c: &VehicleCommand) -> Result<(Trajectory, Vec<PieceInfo>, u64, String), Refusal> {
        let start_ns = self.start_of(c.header.stamp_ns, "VehicleCommand")?;
        let (mut cur, mut sigma, t) = match self.situation(start_ns)? {
            Situation::Ground(_) => {
                return Err(refuse(
                    PLAN_INVALID,
                    format!("{}: the vehicle is on the ground", c.name()),
                ))
            }
            Situation::Flying { jet, sigma, t } => (jet, sigma, t),
        };
        let mut pieces = vec![];
        match self.stop(&cur, sigma) {
            Some(p) => pieces.push(p),
            None => {
                let prev = &self
                    .state
                    .previous
                    .as_ref()
                    .expect("flying means a previous flight");
                if let Some((rest, jet, s)) = continuation(&prev.trajectory, t) {
                    pieces.push(Piece {
                        kind: PieceKind::Continuation,
                        trajectory: rest,
                    });
                    (cur, sigma) = (jet, s);
                }
            }
        }
        if let Some(p) = pieces.last() {
            cur = end_jet(&p.trajectory);
        }
        let mut notes = vec![];
        if c.command == COMMAND_LAND {
            if sigma < 0.0 {
                cur = self.push_roll(&cur, "land", &mut pieces)?;
            }
            if cur[2][0] - self.cfg.touchdown_z_m > 0.01 {
                let p = pos(&cur);
                let ground = rest_jet([p[0], p[1], self.cfg.touchdown_z_m], cur[YAW][0]);
                pieces.push(self.generated(PieceKind::Landing, &cur, &ground, 1.0, &self.reserve)?);
            }
        } else if sigma < 0.0 {
            notes.push("holding inverted".to_string());
        }
        let (joined, infos) = join_pieces(&pieces).map_err(|r| refuse(PLAN_INVALID, r))?;
        self.limits(&joined, &infos)
            .map_err(|why| refuse(PLAN_INFEASIBLE, why))?;
        self.backend_limits(&joined)?;
        Ok((joined, infos, start_ns, notes.join("; ")))
    }

    /// One piece from the reference `a` to rest (module docs, "Commands"): at rest
    /// already, [`MIN_PIECE_TIME_S`] in place; moving, a stop over `T` to
    /// `p + v T / 2` (the distance of a constant deceleration from `v`; yaw alike),
    /// `T = max(1 s, 2 |v| / 2 m/s^2)` and 1.5, 2, 3 and 4 times it until the piece
    /// keeps the vehicle's motor bounds and the ground. `None` when none does.
    fn stop(&self, a: &Jet, sigma: f64) -> Option<Piece> {
        let speed = (a[0][1].powi(2) + a[1][1].powi(2) + a[2][1].powi(2)).sqrt();
        let base = MIN_PIECE_TIME_S.max(2.0 * speed / TRANSITION_DECEL);
        let floor = a[2][0].min(0.0) - 1e-3;
        let veh = if at_rest(a) { &self.reserve } else { &self.vehicle };
        let end = |t: f64| {
            let mut b = [[0.0; 5]; 4];
            for ax in 0..4 {
                b[ax][0] = a[ax][0] + a[ax][1] * t / 2.0;
            }
            b
        };
        let durations = [1.0, 1.5, 2.0, 3.0, 4.0].map(|f| base * f);
        let trajectory = self.first_fit(a, end, durations, sigma, veh, floor).ok()?;
        Some(Piece {
            kind: PieceKind::Stop,
            trajectory,
        })
    }

    /// Whether a disarm at the command's stamp may be done (module docs, "Commands"): on
    /// the ground always, in the air (or before a flight that is to start) only forced.
    /// Done, it forgets the flight and keeps where the vehicle is for the next take-off.
    fn disarm(&mut self, c: &VehicleCommand) -> Result<String, Refusal> {
        let stamp = c.header.stamp_ns;
        let ground_at = |j: &Jet| [j[0][0], j[1][0], j[YAW][0]];
        let (at, note) = match &self.state.previous {
            None => {
                let at = self
                    .state
                    .disarmed_at
                    .unwrap_or([self.home[0], self.home[1], self.home_yaw]);
                (at, "disarmed on the ground".to_string())
            }
            Some(p) if stamp < p.start_ns => {
                if c.force == 0 {
                    return Err(refuse(
                        PLAN_INFEASIBLE,
                        format!(
                            "disarm: trajectory {} starts at t = {:.3} s; force it to cancel the flight",
                            p.trajectory_id,
                            p.start_ns as f64 * 1e-9
                        ),
                    ));
                }
                (
                    ground_at(&start_jet(&p.trajectory)),
                    "disarmed (forced) before the flight started".into(),
                )
            }
            Some(p) => match self.situation(stamp)? {
                Situation::Ground(g) => (ground_at(&g), "disarmed on the ground".into()),
                // touched down in the last of the landing (the reference ends a little
                // below the ground, so the vehicle is down before its end)
                Situation::Flying { jet, .. }
                    if jet[2][0] <= LANDED_HEIGHT_M && ends_landed(&p.trajectory) =>
                {
                    (ground_at(&jet), "disarmed on the ground".into())
                }
                Situation::Flying { jet, .. } if c.force == 1 => (
                    ground_at(&jet),
                    format!("disarmed in the air (forced) at z = {:.2} m", jet[2][0]),
                ),
                Situation::Flying { jet, .. } => {
                    return Err(refuse(
                        PLAN_INFEASIBLE,
                        format!(
                            "disarm: the vehicle is flying (reference at z = {:.2} m): land first, \
                             or force it (an emergency stop: the vehicle falls)",
                            jet[2][0]
                        ),
                    ))
                }
            },
        };
        self.state.previous = None;
        self.state.disarmed_at = Some(at);
        Ok(note)
    }

    #[allow(clippy::type_complexity)]
    fn plan(&self, req: &MissionRequest) -> Result<(Trajectory, Vec<PieceInfo>, u64, String), Refusal> {
        let mission = req
            .to_mission()
            .map_err(|e| refuse(PLAN_INVALID, e.to_string()))?;
        let start_ns = self.start_of(req.header.stamp_ns, "MissionRequest")?;
        let mut mission_tr = self.plan_mission(&mission, None)?;
        let mut notes: Vec<String> = vec![];
        // refused on the true extremes (the sampled check can flag the removable
        // singularity next to a free-fall node); the note keeps the configured check
        if !self.cfg.allow_over_bounds {
            let mut over = self.bounds_note(&mission_tr, ThrustCheck::Continuous);
            // minimum time within the sampled bounds can pass them between samples:
            // planned again within the true extremes (flights that pass keep their plan)
            let sampled =
                mission.timing.thrust_check.unwrap_or(self.cfg.thrust_check) == ThrustCheck::Sampled;
            if over.is_some() && sampled && mission.timing.fixed_times().is_none() {
                mission_tr = self.plan_mission(&mission, Some(ThrustCheck::Continuous))?;
                over = self.bounds_note(&mission_tr, ThrustCheck::Continuous);
            }
            if let Some(n) = over {
                return Err(refuse(
                    PLAN_INFEASIBLE,
                    format!("{n} (planner.allow_over_bounds = true flies it anyway)"),
                ));
            }
        }
        if let Some(n) = self.bounds_note(&mission_tr, self.cfg.thrust_check) {
            notes.push(n);
        }

        // 1. lead-in, from where the vehicle is at start_ns
        let m0 = start_jet(&mission_tr);
        let mission_sigma = mission_tr.segments[0].sigma;
        let mut pieces = vec![];
        let yaw_shift = match self.situation(start_ns)? {
            Situation::Ground(g) => {
                if mission_sigma < 0.0 {
                    return Err(refuse(PLAN_INFEASIBLE, "waypoint 0: the mission starts inverted (sigma -1) but the vehicle takes off upright"));
                }
                let shift = turns(g[YAW][0], m0[YAW][0]);
                let target = yaw_shifted(&m0, shift);
                let mut top = rest_jet([g[0][0], g[1][0], target[2][0]], target[YAW][0]);
                let sideways = dist(pos(&top), pos(&target));
                if sideways <= TRAVERSE_MIN_M {
                    top = target;
                }
                pieces.push(self.generated(PieceKind::TakeOff, &g, &top, 1.0, &self.reserve)?);
                if sideways > TRAVERSE_MIN_M {
                    pieces.push(self.generated(PieceKind::Traverse, &top, &target, 1.0, &self.reserve)?);
                }
                shift
            }
            Situation::Flying { jet, sigma, t } => {
                self.lead_in_flying(jet, sigma, t, &m0, mission_sigma, &mut pieces)?
            }
        };
        shift_yaw(&mut mission_tr, yaw_shift);

        // 2. the mission
        let mut end = end_jet(&mission_tr);
        let mut end_sigma = mission_tr.segments.last().map_or(1.0, |s| s.sigma);
        pieces.push(Piece {
            kind: PieceKind::Mission,
            trajectory: mission_tr,
        });

        // 3. roll back upright
        if end_sigma < 0.0 {
            match self.roll_upright(&end) {
                Ok(roll) => {
                    end = end_jet(&roll);
                    end_sigma = 1.0;
                    pieces.push(Piece {
                        kind: PieceKind::RollUpright,
                        trajectory: roll,
                    });
                }
                Err(why) => notes.insert(0, format!("ends hovering inverted, no landing: {why}")),
            }
        }

        // 4. landing
        if self.cfg.land && end_sigma > 0.0 && end[2][0] - self.cfg.touchdown_z_m > 0.01 {
            let p = pos(&end);
            let ground = rest_jet([p[0], p[1], self.cfg.touchdown_z_m], end[YAW][0]);
            pieces.push(self.generated(PieceKind::Landing, &end, &ground, 1.0, &self.reserve)?);
        }

        let (joined, infos) = join_pieces(&pieces).map_err(|r| refuse(PLAN_INVALID, r))?;
        self.limits(&joined, &infos)
            .map_err(|why| refuse(PLAN_INFEASIBLE, why))?;
        self.backend_limits(&joined)?;
        Ok((joined, infos, start_ns, notes.join("; ")))
    }

    /// What the backend can be asked, along the whole flight's predicted states
    /// ([`LIMIT_SAMPLES`] points per segment, the attitude the controller holds): a tilt
    /// within [`Capabilities::max_tilt_deg`] and, where the motors all run in the
    /// collective's direction ([`Capabilities::motors_follow_collective`]), each motor with
    /// the collective's sign.
    fn backend_limits(&self, tr: &Trajectory) -> Result<(), Refusal> {
        let caps = &self.caps;
        if caps.max_tilt_deg >= 180.0 && !caps.motors_follow_collective {
            return Ok(());
        }
        let states = aerobat_planner::predicted_states(tr, &self.vehicle, LIMIT_SAMPLES + 1)
            .map_err(|e| refuse(PLAN_INVALID, e.to_string()))?;
        let backend = self.backend;
        for (t, st) in &states {
            let tilt = st.q.body_z().z.clamp(-1.0, 1.0).acos().to_degrees();
            if tilt > caps.max_tilt_deg {
                return Err(refuse(PLAN_INFEASIBLE, format!(
                    "the flight tilts {tilt:.0} deg at t = {t:.2} s, over the {} deg that backend `{backend}` can be asked",
                    caps.max_tilt_deg
                )));
            }
        }
        let motors: Vec<(f64, [f64; 4])> = states.iter().map(|(t, st)| (*t, st.motors)).collect();
        // within the deadband a motor is off by as much either way (and next to a
        // free-fall node, where every thrust is near zero, rounding picks the sign)
        let tolerance = caps.motor_deadband * self.vehicle.actuator.f_max + 1e-6;
        caps.check_motor_directions(&motors, tolerance)
            .map_err(|why| refuse(PLAN_INFEASIBLE, format!("backend `{backend}`: {why}")))
    }

    /// The geofence and the speed limit along the whole flight, [`LIMIT_SAMPLES`] points
    /// per segment; the error names the limit, the piece, its time and the point.
    fn limits(&self, tr: &Trajectory, infos: &[PieceInfo]) -> Result<(), String> {
        let (lo, hi, vmax) = (
            self.cfg.geofence_min_m,
            self.cfg.geofence_max_m,
            self.cfg.max_speed_mps,
        );
        let mut t0 = 0.0;
        for (i, s) in tr.segments.iter().enumerate() {
            let piece = infos
                .iter()
                .find(|p| (p.first_segment..p.first_segment + p.segments).contains(&i))
                .map_or("flight", |p| p.kind.name());
            for k in 0..=LIMIT_SAMPLES {
                let tau = k as f64 / LIMIT_SAMPLES as f64;
                let j = segment_jet(s, tau);
                let (p, t) = (pos(&j), t0 + tau * s.duration);
                if (0..3).any(|a| p[a] < lo[a] || p[a] > hi[a]) {
                    return Err(format!(
                        "{piece} leaves the geofence at t = {t:.2} s: ({:.2}, {:.2}, {:.2}) m outside \
                         [{lo:?}, {hi:?}] m (planner.geofence_min_m / geofence_max_m)",
                        p[0], p[1], p[2]
                    ));
                }
                let v = (j[0][1].powi(2) + j[1][1].powi(2) + j[2][1].powi(2)).sqrt();
                if v > vmax {
                    return Err(format!(
                        "{piece} reaches {v:.2} m/s at t = {t:.2} s, over planner.max_speed_mps = {vmax} m/s"
                    ));
                }
            }
            t0 += s.duration;
        }
        Ok(())
    }

    /// The lead-in from a reference in the air (module docs): an immediate transition
    /// when it moves (checked against the vehicle's own bounds: it starts with the old
    /// reference's thrust), else (or when that fails) the rest of the previous flight
    /// up to its next rest, then from rest a roll upright if needed and a transition.
    /// Returns the yaw shift (rad) of the mission.
    fn lead_in_flying(
        &self,
        mut cur: Jet,
        mut sigma: f64,
        t: f64,
        m0: &Jet,
        mission_sigma: f64,
        pieces: &mut Vec<Piece>,
    ) -> Result<f64, Refusal> {
        if !at_rest(&cur) {
            if sigma == mission_sigma {
                let shift = turns(cur[YAW][0], m0[YAW][0]);
                let target = yaw_shifted(m0, shift);
                if let Ok(p) = self.generated(PieceKind::Transition, &cur, &target, sigma, &self.vehicle) {
                    pieces.push(p);
                    return Ok(shift);
                }
            }
            let prev = &self
                .state
                .previous
                .as_ref()
                .expect("flying means a previous flight")
                .trajectory;
            if let Some((rest, rest_jet_, rest_sigma)) = continuation(prev, t) {
                pieces.push(Piece {
                    kind: PieceKind::Continuation,
                    trajectory: rest,
                });
                cur = rest_jet_;
                sigma = rest_sigma;
            }
        }
        if sigma < 0.0 && mission_sigma > 0.0 {
            cur = self.push_roll(&cur, "lead-in", pieces)?;
        } else if sigma > 0.0 && mission_sigma < 0.0 {
            return Err(refuse(
                PLAN_INFEASIBLE,
                "waypoint 0: the mission starts inverted (sigma -1) but the vehicle flies upright",
            ));
        }
        let shift = turns(cur[YAW][0], m0[YAW][0]);
        let target = yaw_shifted(m0, shift);
        let same = dist(pos(&cur), pos(&target)) < 1e-9
            && (cur[YAW][0] - target[YAW][0]).abs() < 1e-12
            && at_rest(&cur)
            && at_rest(&target);
        if !same {
            let veh = if at_rest(&cur) {
                &self.reserve
            } else {
                &self.vehicle
            };
            pieces.push(self.generated(PieceKind::Transition, &cur, &target, mission_sigma, veh)?);
        }
        Ok(shift)
    }

    /// Where the vehicle's reference is at `start_ns`.
    fn situation(&self, start_ns: u64) -> Result<Situation, Refusal> {
        let Some(p) = &self.state.previous else {
            let [x, y, yaw] = self
                .state
                .disarmed_at
                .unwrap_or([self.home[0], self.home[1], self.home_yaw]);
            return Ok(Situation::Ground(rest_jet([x, y, 0.0], yaw)));
        };
        if start_ns < p.start_ns {
            return Err(refuse(
                PLAN_INVALID,
                format!(
                    "MissionRequest.header.stamp_ns: older than the request of trajectory {}",
                    p.trajectory_id
                ),
            ));
        }
        let tr = &p.trajectory;
        let t = (start_ns - p.start_ns) as f64 * 1e-9;
        let end = end_jet(tr);
        if t >= tr.duration() && ends_landed(tr) {
            return Ok(Situation::Ground(rest_jet(
                [end[0][0], end[1][0], 0.0],
                end[YAW][0],
            )));
        }
        let i = tr.segment_at(t);
        let s = &tr.segments[i];
        let tau = ((t - s.start) / s.duration).clamp(0.0, 1.0);
        Ok(Situation::Flying {
            jet: segment_jet(s, tau),
            sigma: s.sigma,
            t,
        })
    }

    /// The mission alone, as `aerobat plan` plans it (closed form or minimum time,
    /// Sec. IV); minimum time checks the bounds with `check`, else the mission's
    /// `thrust_check`, else the config's.
    fn plan_mission(&self, m: &Mission, check: Option<ThrustCheck>) -> Result<Trajectory, Refusal> {
        let nseg = m.waypoints.len().saturating_sub(1);
        m.timing
            .check(nseg)
            .map_err(|(key, why)| refuse(PLAN_INVALID, format!("timing.{key}: {why}")))?;
        let margin = m.timing.thrust_margin.is_some();
        let spec = m
            .path_spec(self.vehicle.gravity)
            .map_err(|e| plan_error(&e, margin))?;
        self.precheck(&spec)?;
        let tr = match m.timing.fixed_times() {
            Some(times) => spec.solve(times).map_err(|e| plan_error(&e, margin))?,
            None => {
                let planning = m.timing.planning_vehicle(&self.vehicle);
                let mut opts = m.timing.min_time_options();
                opts.thrust_check = check.or(m.timing.thrust_check).unwrap_or(self.cfg.thrust_check);
                minimum_time(&spec, &planning, &opts)
                    .map_err(|e| plan_error(&e, margin))?
                    .trajectory
            }
        };
        Ok(tr)
    }

    /// Conditions no segment time can meet, in waypoint order (short texts).
    fn precheck(&self, spec: &PathSpec) -> Result<(), Refusal> {
        let v = &self.vehicle;
        let (lo, hi) = (v.actuator.f_min, v.actuator.f_max);
        let kind = match v.actuator.kind {
            ActuatorKind::FixedPitch { .. } => "fixed-pitch",
            ActuatorKind::VariablePitch { .. } => "variable-pitch",
        };
        let g = v.gravity_vector();
        for (j, node) in spec.nodes.iter().enumerate() {
            if let Some(a) = node.fixed[1] {
                let force = v.mass * (a + g).norm();
                if force <= 1e-9 * v.mass * v.gravity {
                    if lo > 0.0 {
                        return Err(refuse(PLAN_INFEASIBLE, format!(
                            "waypoint {j}: free fall needs thrust 0 but the {kind} vehicle has at least 4 f_min = {:.2} N", 4.0 * lo)));
                    }
                } else {
                    let sides = [(j > 0).then(|| spec.sigma[j - 1]), spec.sigma.get(j).copied()];
                    for s in sides.into_iter().flatten() {
                        let total = s * force;
                        if total > 4.0 * hi || total < 4.0 * lo {
                            return Err(refuse(PLAN_INFEASIBLE, format!(
                                "waypoint {j}: its fixed acceleration needs {total:.2} N of thrust, outside 4 [f_min, f_max] = [{:.2}, {:.2}] N", 4.0 * lo, 4.0 * hi)));
                        }
                    }
                }
            }
            let inverted = spec.sigma.get(j).is_some_and(|s| *s < 0.0);
            self.caps.check_mission(self.backend, inverted).map_err(|why| {
                refuse(
                    PLAN_INFEASIBLE,
                    format!("segment {j} (waypoint {j} to {}): {why}", j + 1),
                )
            })?;
            if inverted && lo >= 0.0 {
                return Err(refuse(PLAN_INFEASIBLE, format!(
                    "segment {j} (waypoint {j} to {}): inverted flight needs negative thrust but the {kind} vehicle has f_min = {lo} N", j + 1)));
            }
        }
        Ok(())
    }

    /// A note when the predicted motor thrusts of the mission pass the vehicle's bounds.
    fn bounds_note(&self, tr: &Trajectory, check: ThrustCheck) -> Option<String> {
        let ex = thrust_extremes_with(tr, &self.vehicle, 32, check).ok()?;
        if ex.violation(&self.vehicle) <= 1e-6 {
            return None;
        }
        let e = if ex.max.thrust > self.vehicle.actuator.f_max {
            ex.max
        } else {
            ex.min
        };
        // below 0 N where the vehicle's motors could reverse: the backend is the limit
        let why = if e.thrust < 0.0 && !self.caps.negative_collective {
            format!(
                " (below 0 N: backend `{}` gives no negative collective)",
                self.backend
            )
        } else {
            String::new()
        };
        Some(format!(
            "mission passes the motor bounds: {:+.2} N, motor {}, segment {}{why}",
            e.thrust,
            e.motor + 1,
            e.segment
        ))
    }

    /// A generated one-segment piece from `a` to `b` (module docs: duration rule, check,
    /// retries).
    fn generated(
        &self,
        kind: PieceKind,
        a: &Jet,
        b: &Jet,
        sigma: f64,
        veh: &VehicleParams,
    ) -> Result<Piece, Refusal> {
        let d = dist(pos(a), pos(b));
        let speed = (a[0][1].powi(2) + a[1][1].powi(2) + a[2][1].powi(2)).sqrt();
        let base = rest_to_rest_time(&self.cfg, d, b[YAW][0] - a[YAW][0]).max(speed / TRANSITION_DECEL);
        let floor = a[2][0].min(b[2][0]).min(0.0) - 1e-3;
        let durations = RETRY_FACTORS.map(|f| base * f);
        let trajectory = self
            .first_fit(a, |_| *b, durations, sigma, veh, floor)
            .map_err(|why| {
                refuse(
                    PLAN_INFEASIBLE,
                    format!(
                        "{}: {why} at every duration tried ({base:.2} s x 0.5..4)",
                        kind.name()
                    ),
                )
            })?;
        Ok(Piece { kind, trajectory })
    }

    /// The first of `durations` (s) whose one-segment piece from `a` to `end(t)` keeps
    /// `veh`'s motor bounds and stays above `floor` (m); else why the last one failed.
    fn first_fit(
        &self,
        a: &Jet,
        end: impl Fn(f64) -> Jet,
        durations: impl IntoIterator<Item = f64>,
        sigma: f64,
        veh: &VehicleParams,
        floor: f64,
    ) -> Result<Trajectory, String> {
        let mut why = String::from("no duration tried");
        for t in durations {
            let Some(seg) = hermite(a, &end(t), t, sigma) else {
                why = "coefficients overflow".into();
                continue;
            };
            let tr = Trajectory { segments: vec![seg] };
            match self.check(&tr, veh, floor) {
                Ok(()) => return Ok(tr),
                Err(w) => why = w,
            }
        }
        Err(why)
    }

    /// Motor bounds of `veh` and lowest height `floor` (m) along `tr`.
    fn check(&self, tr: &Trajectory, veh: &VehicleParams, floor: f64) -> Result<(), String> {
        let ex = thrust_extremes_with(tr, veh, 32, self.cfg.thrust_check).map_err(|e| e.to_string())?;
        if ex.violation(veh) > 1e-9 {
            let e = if ex.max.thrust > veh.actuator.f_max {
                ex.max
            } else {
                ex.min
            };
            return Err(format!(
                "motor {} needs {:+.2} N, outside [{:.2}, {:.2}] N",
                e.motor + 1,
                e.thrust,
                veh.actuator.f_min,
                veh.actuator.f_max
            ));
        }
        for s in &tr.segments {
            for k in 0..=64 {
                let z = segment_jet(s, k as f64 / 64.0)[2][0];
                if z < floor {
                    return Err(format!("goes down to z = {z:.3} m, below {floor:.3} m"));
                }
            }
        }
        Ok(())
    }

    /// Appends the roll upright from the inverted hover `cur` to `pieces`; its end state,
    /// or the refusal (naming `what` needed it).
    fn push_roll(&self, cur: &Jet, what: &str, pieces: &mut Vec<Piece>) -> Result<Jet, Refusal> {
        let roll = self
            .roll_upright(cur)
            .map_err(|why| refuse(PLAN_INFEASIBLE, format!("{what}: hovering inverted and {why}")))?;
        let end = end_jet(&roll);
        pieces.push(Piece {
            kind: PieceKind::RollUpright,
            trajectory: roll,
        });
        Ok(end)
    }

    /// The roll back upright from the inverted state `p` (module docs), or why not.
    fn roll_upright(&self, p: &Jet) -> Result<Trajectory, String> {
        let yaw = p[YAW][0];
        let u = [-yaw.sin(), yaw.cos()];
        let p0 = pos(p);
        let d = |k: usize| Some([p[0][k], p[1][k], p[2][k]]);
        let wps = [
            Waypoint {
                position: p0,
                velocity: d(1),
                acceleration: d(2),
                jerk: d(3),
                snap: d(4),
                sigma: Some(-1),
                yaw_deg: Some(yaw.to_degrees()),
                ..Default::default()
            },
            Waypoint {
                position: [
                    p0[0] + ROLL_SIDEWAYS_M * u[0],
                    p0[1] + ROLL_SIDEWAYS_M * u[1],
                    p0[2] + ROLL_RISE_M,
                ],
                free_fall: true,
                sigma: Some(1),
                ..Default::default()
            },
            Waypoint {
                position: [
                    p0[0] + 2.0 * ROLL_SIDEWAYS_M * u[0],
                    p0[1] + 2.0 * ROLL_SIDEWAYS_M * u[1],
                    p0[2],
                ],
                ..Default::default()
            },
        ];
        // the planner's own sigma-switch test needs the heading (the flip is a roll about
        // body x); the yaw is then set to exactly `yaw` (no round trip through degrees)
        let mut tr = PathSpec::from_waypoints(&wps, self.vehicle.gravity)
            .and_then(|s| s.solve(&[ROLL_SEGMENT_S, ROLL_SEGMENT_S]))
            .map_err(|e| format!("the roll upright cannot be planned: {e}"))?;
        for s in tr.segments.iter_mut() {
            s.coeffs[YAW] = [0.0; NCOEF];
            s.coeffs[YAW][0] = yaw;
        }
        self.check(&tr, &self.vehicle, ROLL_MIN_HEIGHT_M)
            .map_err(|w| format!("the roll upright {w}"))?;
        Ok(tr)
    }
}

/// Whether a flight ends on the ground: at rest, at most [`LANDED_HEIGHT_M`] high, upright.
fn ends_landed(tr: &Trajectory) -> bool {
    let end = end_jet(tr);
    let last = tr.segments.last().expect("a stored flight has segments");
    at_rest(&end) && end[2][0] <= LANDED_HEIGHT_M && last.sigma > 0.0
}

/// Where the reference is at the new start.
enum Situation {
    /// On the ground, at rest.
    Ground(Jet),
    /// In the air (or moving).
    Flying {
        /// The reference at the start.
        jet: Jet,
        /// Its sigma.
        sigma: f64,
        /// Time on the previous flight's clock, s.
        t: f64,
    },
}

/// The whole number of turns (rad) to add to `target` to bring it nearest to `current`.
fn turns(current: f64, target: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    ((current - target) / tau).round() * tau
}

fn yaw_shifted(j: &Jet, shift: f64) -> Jet {
    let mut j = *j;
    j[YAW][0] += shift;
    j
}

/// The part of `s` after normalised time `tau0`, as a segment of its own: the same
/// polynomial re-expanded about `tau0` (Taylor shift of the monomial coefficients),
/// `c'_k = L^k / k! p^(k)(tau0)` with `L = 1 - tau0`.
fn cut_segment(s: &Segment, tau0: f64) -> Segment {
    let l = 1.0 - tau0;
    let mut coeffs = [[0.0; NCOEF]; 4];
    for (ax, out) in coeffs.iter_mut().enumerate() {
        let c = &s.coeffs[ax];
        let mut lk = 1.0;
        let mut fact = 1.0;
        for (k, o) in out.iter_mut().enumerate() {
            if k > 0 {
                lk *= l;
                fact *= k as f64;
            }
            // p^(k)(tau0) by Horner
            let mut d = 0.0;
            for i in (k..NCOEF).rev() {
                let mut f = 1.0;
                for j in 0..k {
                    f *= (i - j) as f64;
                }
                d = d * tau0 + f * c[i];
            }
            *o = d / fact * lk;
        }
    }
    Segment {
        start: 0.0,
        duration: l * s.duration,
        coeffs,
        sigma: s.sigma,
    }
}

/// The rest of `tr` from `t` (s) up to the end of the first segment after it that ends
/// at rest: the segment holding `t` cut at `t` ([`cut_segment`]), then whole segments.
/// Returns it, the rest state and its sigma; `None` when nothing is left.
fn continuation(tr: &Trajectory, t: f64) -> Option<(Trajectory, Jet, f64)> {
    let i = tr.segment_at(t);
    let s = &tr.segments[i];
    let tau0 = ((t - s.start) / s.duration).clamp(0.0, 1.0);
    let r = (i..tr.segments.len())
        .find(|&k| at_rest(&segment_jet(&tr.segments[k], 1.0)))
        .unwrap_or(tr.segments.len() - 1);
    let mut segments = vec![];
    if tau0 < 1.0 - 1e-12 {
        segments.push(cut_segment(s, tau0));
    }
    segments.extend(tr.segments[i + 1..=r].iter().cloned());
    let last = segments.last()?;
    let (jet, sigma) = (segment_jet(last, 1.0), last.sigma);
    Some((Trajectory { segments }, jet, sigma))
}

fn shift_yaw(tr: &mut Trajectory, shift: f64) {
    if shift != 0.0 {
        for s in tr.segments.iter_mut() {
            s.coeffs[YAW][0] += shift;
        }
    }
}

impl crate::Checkpointed for PlannerNode {
    fn checkpoint(&self) -> impl Serialize + '_ {
        &self.state
    }

    fn resume(&mut self, state: PlannerState) -> Result<(), NodeError> {
        self.restore(state)
    }
}
