//! Extraction, step 3: a [`Flight`] to the data of each figure (pure, no drawing).
//!
//! Each builder returns the figure or a [`Skip`] that names the missing topic. Time is
//! figure time, s since [`Flight::t0_ns`], from the message stamps.

use crate::flight::{state_at, Flight, State};
use crate::series::{central_difference, median_spacing, unwrap_deg, LineKind, Series};
use aerobat_math::{finite3, FlatOutput, Quat, Vec3};
use aerobat_messages::{
    AttitudeCommand, BusMessage, MotorCommand, SimTruth, StateEstimate, Trajectory, ATTITUDE_MODE_FLY,
};
use aerobat_model::VehicleParams;

/// Step of the sampled reference and nominal thrusts, ns (2 ms: the flips' fastest
/// features last tens of ms).
pub const REFERENCE_STEP_NS: u64 = 2_000_000;
/// Arm length drawn when the vehicle is unknown, m (the reference vehicle's, 0.175 m).
pub const DEFAULT_ARM_M: f64 = 0.175;

/// Why a figure was not made.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Skip {
    /// The figure's name (`path-xz`, `motors`, `z`, `roll`, `estimator-error`).
    pub figure: &'static str,
    /// The reason, naming the missing topic(s).
    pub reason: String,
}

impl std::fmt::Display for Skip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: skipped: {}", self.figure, self.reason)
    }
}

/// A horizontal line across a panel (an actuator limit).
#[derive(Clone, Debug, PartialEq)]
pub struct Limit {
    /// Text drawn next to the line, e.g. `f_max = 3 N`.
    pub label: String,
    /// Height, in the panel's y unit.
    pub value: f64,
}

/// One panel of a [`TimeFigure`]: lines against time.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// y-axis title with the unit, e.g. `z (m)`.
    pub y_label: String,
    /// The lines, drawn in this order (later on top).
    pub series: Vec<Series>,
    /// Horizontal limit lines.
    pub limits: Vec<Limit>,
}

/// A figure of panels stacked over a shared time axis (s).
#[derive(Clone, Debug, PartialEq)]
pub struct TimeFigure {
    /// File stem: `motors`, `z`, `roll` or `estimator-error`.
    pub name: &'static str,
    /// Title drawn on top.
    pub title: String,
    /// The panels, top to bottom.
    pub panels: Vec<Panel>,
    /// Remarks for the user (data left out, what is not drawn and why).
    pub notes: Vec<String>,
}

/// One attitude snapshot of the x-z path: a bar for the rotor arm and a tick for the
/// thrust axis, both projected on the x-z plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Figure time, s.
    pub t: f64,
    /// Centre: x, m.
    pub x: f64,
    /// Centre: z, m.
    pub z: f64,
    /// Half the rotor arm bar, `(dx, dz)`, m: the bar runs from centre - arm to centre +
    /// arm (the body x or y axis, whichever lies closer to the x-z plane, times the drawn
    /// arm length: the vehicle's times [`PathFigure::glyph_scale`]).
    pub arm: (f64, f64),
    /// The thrust tick from the centre, `(dx, dz)`, m: the body z axis times
    /// [`THRUST_TICK_ARMS`] drawn arm lengths.
    pub thrust: (f64, f64),
}

/// The x-z path with attitude snapshots (the paper's Figs. 3 and 8).
#[derive(Clone, Debug, PartialEq)]
pub struct PathFigure {
    /// Title drawn on top.
    pub title: String,
    /// The flown path, `(x, z)` in m (truth, or the estimate without truth).
    pub flown: Series,
    /// The planned path, `(x, z)` in m, when a trajectory was recorded.
    pub reference: Option<Series>,
    /// Attitude snapshots in time order.
    pub poses: Vec<Pose>,
    /// Time between snapshots, s (some are left out where the vehicle hovers: see
    /// [`path_xz`]).
    pub pose_interval_s: f64,
    /// Scale of the attitude glyphs: 1 when drawn to scale, less when the vehicle's arm
    /// is longer than [`GLYPH_MAX_EXTENT`] of the path's extent.
    pub glyph_scale: f64,
    /// Remarks for the user.
    pub notes: Vec<String>,
}

/// A figure ready to draw.
#[derive(Clone, Debug, PartialEq)]
pub enum Figure {
    /// The x-z path.
    Path(PathFigure),
    /// Stacked time panels.
    Time(TimeFigure),
}

impl Figure {
    /// File stem of the figure.
    pub fn name(&self) -> &'static str {
        match self {
            Figure::Path(_) => "path-xz",
            Figure::Time(t) => t.name,
        }
    }

    /// Remarks for the user.
    pub fn notes(&self) -> &[String] {
        match self {
            Figure::Path(p) => &p.notes,
            Figure::Time(t) => &t.notes,
        }
    }
}

fn missing(figure: &'static str, what: String) -> Skip {
    Skip { figure, reason: what }
}

fn no_topic(topic: &str) -> String {
    format!("no `{topic}` messages in the recording")
}

/// Largest gap joined by a line, s: ten sample spacings, at least 50 ms.
fn gap_for(t: &[f64]) -> f64 {
    median_spacing(t).map_or(0.05, |d| (10.0 * d).max(0.05))
}

fn times(f: &Flight, s: &[State]) -> Vec<f64> {
    s.iter().map(|s| f.time_s(s.stamp_ns)).collect()
}

fn note_non_finite(notes: &mut Vec<String>, s: &Series) {
    if s.non_finite > 0 {
        notes.push(format!(
            "{}: {} non-finite point(s) not drawn",
            s.label, s.non_finite
        ));
    }
}

/// The states a figure flies on: truth when recorded, else the estimate; with the
/// source's name for legends.
fn flown_states(f: &Flight) -> Option<(&'static str, Vec<State>)> {
    let truth = f.truth_states();
    if !truth.is_empty() {
        return Some(("sim truth", truth));
    }
    let est = f.estimate_states();
    (!est.is_empty()).then_some(("estimate", est))
}

/// Length of the thrust tick of an attitude glyph, in (drawn) arm lengths.
pub const THRUST_TICK_ARMS: f64 = 0.8;

/// Longest half-bar of an attitude glyph as a fraction of the path's larger extent (x or
/// z): beyond it the glyphs are drawn smaller than the vehicle ([`PathFigure::glyph_scale`]).
pub const GLYPH_MAX_EXTENT: f64 = 0.05;

/// A snapshot less than this many (drawn) arm lengths from the previous one (in the x-z plane)
/// and turned less than [`POSE_MIN_TURN_DEG`] from it is left out.
pub const POSE_MIN_MOVE_ARMS: f64 = 1.0;
/// See [`POSE_MIN_MOVE_ARMS`], deg.
pub const POSE_MIN_TURN_DEG: f64 = 30.0;

/// 99th percentile of the values (robust peak: a landing bump does not set it).
fn p99(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * 0.99).round() as usize]
}

/// The snapshot interval, s: short enough that at the flight's peak body rate a snapshot
/// turns at most 45 deg, and at its peak speed moves at most 1.2 arm lengths; a nice
/// number (1, 2, 2.5, 5 times a power of ten) between 10 ms and 0.5 s.
pub fn pose_interval(states: &[State], arm: f64) -> f64 {
    let rate = p99(states.iter().map(|s| s.omega.norm()).collect());
    let speed = p99(states
        .iter()
        .map(|s| (s.vel.x * s.vel.x + s.vel.z * s.vel.z).sqrt())
        .collect());
    let mut dt: f64 = 0.5;
    if rate > 0.0 {
        dt = dt.min(45f64.to_radians() / rate);
    }
    if speed > 0.0 {
        dt = dt.min(1.2 * arm / speed);
    }
    nice_floor(dt.max(0.01))
}

/// A "nice" interval (1, 2, 2.5 or 5 times a power of ten) at or below `x`.
pub fn nice_floor(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    for m in [5.0, 2.5, 2.0, 1.0] {
        if m * p <= x * (1.0 + 1e-9) {
            return m * p;
        }
    }
    p
}

/// Figure 1, `path-xz` (Figs. 3 and 8): the x-z path flown (truth, else estimate), the
/// planned path dashed, and the attitude at regular intervals ([`pose_interval`]); a
/// snapshot that hardly moved or turned since the previous one is left out
/// ([`POSE_MIN_MOVE_ARMS`]), so hovering and slow parts do not pile up. Drawn to scale
/// (the arm is the vehicle's) unless that is more than [`GLYPH_MAX_EXTENT`] of the path.
pub fn path_xz(f: &Flight, vehicle: Option<&VehicleParams>) -> Result<PathFigure, Skip> {
    let (source, states) = flown_states(f).ok_or_else(|| {
        missing(
            "path-xz",
            format!(
                "no `{}` or usable `{}` messages in the recording",
                SimTruth::TOPIC.service,
                StateEstimate::TOPIC.service
            ),
        )
    })?;
    let mut notes = Vec::new();
    let t = times(f, &states);
    let gap = gap_for(&t);
    let mut flown = Series::new(format!("flown ({source})"), LineKind::Truth, gap);
    for (s, t) in states.iter().zip(&t) {
        flown.push_timed(*t, s.pos.x, s.pos.z);
    }
    note_non_finite(&mut notes, &flown);
    let reference = if f.trajectories.is_empty() {
        notes.push(format!(
            "{}: reference path not drawn",
            no_topic(Trajectory::TOPIC.service)
        ));
        None
    } else {
        let mut r = Series::new("reference (planned)", LineKind::Reference, f64::INFINITY);
        for span in f.reference_samples(REFERENCE_STEP_NS) {
            r.break_line();
            for (_, s) in span {
                r.push(s.pos.x, s.pos.z);
            }
        }
        Some(r)
    };
    let arm = match vehicle {
        Some(v) => v.arm,
        None => {
            notes.push(format!("vehicle unknown: arm drawn {DEFAULT_ARM_M} m long"));
            DEFAULT_ARM_M
        }
    };
    // glyphs no longer than a twentieth of the path's extent: a small path stays readable
    let extent = [flown.x_range(), flown.y_range()]
        .into_iter()
        .chain(reference.iter().flat_map(|r| [r.x_range(), r.y_range()]))
        .flatten()
        .map(|(lo, hi)| hi - lo)
        .fold(0.0, f64::max);
    let glyph_scale = if extent > 0.0 {
        (GLYPH_MAX_EXTENT * extent / arm).min(1.0)
    } else {
        1.0
    };
    let arm = arm * glyph_scale;
    let interval = pose_interval(&states, arm);
    let mut poses: Vec<Pose> = Vec::new();
    let mut last_q: Option<Quat> = None;
    let mut next_t = f64::NEG_INFINITY;
    for (s, &ts) in states.iter().zip(&t) {
        if ts + 1e-9 < next_t {
            continue;
        }
        next_t = (ts / interval + 1e-6).floor() * interval + interval;
        if !(finite3(&s.pos) && s.q.is_finite()) {
            continue;
        }
        if let (Some(p), Some(q)) = (poses.last(), last_q) {
            let d = ((s.pos.x - p.x).powi(2) + (s.pos.z - p.z).powi(2)).sqrt();
            if d < POSE_MIN_MOVE_ARMS * arm && s.q.angle_to(&q) < POSE_MIN_TURN_DEG.to_radians() {
                continue;
            }
        }
        let bx = s.q.body_to_inertial(&Vec3::x());
        let by = s.q.body_to_inertial(&Vec3::y());
        let bz = s.q.body_z();
        let proj = |v: &Vec3| (v.x * v.x + v.z * v.z).sqrt();
        let a = if proj(&bx) >= proj(&by) { bx } else { by };
        poses.push(Pose {
            t: ts,
            x: s.pos.x,
            z: s.pos.z,
            arm: (a.x * arm, a.z * arm),
            thrust: (bz.x * THRUST_TICK_ARMS * arm, bz.z * THRUST_TICK_ARMS * arm),
        });
        last_q = Some(s.q);
    }
    Ok(PathFigure {
        title: format!("x-z path ({source}) with the attitude"),
        flown,
        reference,
        poses,
        pose_interval_s: interval,
        glyph_scale,
        notes,
    })
}

/// Below this fraction of `m g`, the total force counts as free fall for the nominal
/// thrusts (the attitude, hence the moments, are not defined at the zero crossing of a
/// free-fall node; the thrusts have a finite limit there).
pub const NOMINAL_FREE_FALL_FRACTION: f64 = 0.01;
/// Smallest `1 + n_z` (`n` the thrust direction) for the nominal thrusts: closer to
/// straight down the attitude map of Eqs. 9-13 is singular (`aerobat_model::flatness`).
pub const NOMINAL_SINGULAR_MARGIN: f64 = 1e-4;

/// The nominal motor thrusts `f_1..f_4` (N) of one reference sample: the inversion of
/// Eqs. 2-4 (`aerobat_model::flatness::invert`). `None` in free fall
/// ([`NOMINAL_FREE_FALL_FRACTION`]), near the singular direction
/// ([`NOMINAL_SINGULAR_MARGIN`]) or when a thrust is not finite.
pub fn nominal_thrusts(s: &FlatOutput, v: &VehicleParams) -> Option<[f64; 4]> {
    let f = (s.acc + v.gravity_vector()) * v.mass;
    let norm = f.norm();
    if !(norm.is_finite() && norm >= NOMINAL_FREE_FALL_FRACTION * v.mass * v.gravity) {
        return None;
    }
    if 1.0 + f.z / norm < NOMINAL_SINGULAR_MARGIN {
        return None;
    }
    let st = aerobat_model::flatness::invert(s, v, 0.0).ok()?;
    st.motors.iter().all(|m| m.is_finite()).then_some(st.motors)
}

/// Figure 2, `motors` (Fig. 4): per motor, the nominal thrust (the planned trajectory
/// through differential flatness, [`nominal_thrusts`]: what a perfectly tracked plan
/// needs, the thrusts the planner bounds; the line is bridged over the instants where
/// they are not defined), the
/// commanded thrust (`aerobat/motor_command` while armed) and, with truth, the thrust the
/// motors produced; the vehicle's limits `f_min`, `f_max` as horizontal lines. N.
pub fn motors(f: &Flight, vehicle: Option<&VehicleParams>) -> Result<TimeFigure, Skip> {
    if f.motor_commands.is_empty() {
        return Err(missing("motors", no_topic(MotorCommand::TOPIC.service)));
    }
    let mut notes = Vec::new();
    let mut panels: Vec<Panel> = (1..=4)
        .map(|i| Panel {
            y_label: format!("motor {i} thrust (N)"),
            series: Vec::new(),
            limits: Vec::new(),
        })
        .collect();
    // nominal (drawn last, on top)
    let mut nominal_lines: Option<Vec<Series>> = None;
    match (vehicle, f.trajectories.is_empty()) {
        (None, _) => notes.push("vehicle unknown: nominal thrusts and thrust limits not drawn".into()),
        (Some(_), true) => notes.push(format!(
            "{}: nominal thrusts not drawn",
            no_topic(Trajectory::TOPIC.service)
        )),
        (Some(v), false) => {
            let mut nominal: Vec<Series> = (0..4)
                .map(|_| Series::new("nominal (plan, flatness)", LineKind::Nominal, f64::INFINITY))
                .collect();
            for span in f.reference_samples(REFERENCE_STEP_NS) {
                nominal.iter_mut().for_each(Series::break_line);
                for (stamp, s) in span {
                    if let Some(m) = nominal_thrusts(&s, v) {
                        for (k, line) in nominal.iter_mut().enumerate() {
                            line.push(f.time_s(stamp), m[k]);
                        }
                    }
                }
            }
            nominal_lines = Some(nominal);
        }
    }
    // commanded
    let tc: Vec<f64> = f
        .motor_commands
        .iter()
        .map(|m| f.time_s(m.header.stamp_ns))
        .collect();
    let gap = gap_for(&tc);
    for (m, p) in panels.iter_mut().enumerate() {
        let mut s = Series::new(
            format!("commanded ({}, armed)", MotorCommand::TOPIC.service),
            LineKind::RawCommand,
            gap,
        );
        for (c, t) in f.motor_commands.iter().zip(&tc) {
            if c.armed == 1 {
                s.push(*t, c.thrust[m]);
            } else {
                s.break_line();
            }
        }
        note_non_finite(&mut notes, &s);
        p.series.push(s);
    }
    // produced
    if f.truth.is_empty() {
        notes.push(format!(
            "{}: produced thrusts not drawn",
            no_topic(SimTruth::TOPIC.service)
        ));
    } else {
        let tt: Vec<f64> = f.truth.iter().map(|m| f.time_s(m.header.stamp_ns)).collect();
        let gap = gap_for(&tt);
        for (m, p) in panels.iter_mut().enumerate() {
            let mut s = Series::new("produced (sim truth)", LineKind::Truth, gap);
            for (tr, t) in f.truth.iter().zip(&tt) {
                s.push(*t, tr.thrust[m]);
            }
            note_non_finite(&mut notes, &s);
            p.series.push(s);
        }
    }
    if let Some(nominal) = nominal_lines {
        for (p, s) in panels.iter_mut().zip(nominal) {
            p.series.push(s);
        }
    }
    if let Some(v) = vehicle.filter(|v| v.actuator.f_min.is_finite() && v.actuator.f_max.is_finite()) {
        let a = &v.actuator;
        for p in &mut panels {
            p.limits = vec![
                Limit {
                    label: format!("f_max = {} N", a.f_max),
                    value: a.f_max,
                },
                Limit {
                    label: format!("f_min = {} N", a.f_min),
                    value: a.f_min,
                },
            ];
        }
    }
    Ok(TimeFigure {
        name: "motors",
        title: "Motor thrusts: nominal (planned) vs actual".into(),
        panels,
        notes,
    })
}

/// Figure 3, `z` (Figs. 5-6): z position (m), velocity (m/s) and acceleration (m/s^2)
/// against the reference. The actual acceleration is the central difference of the
/// velocity (truth, else estimate) over +-h, h = max(10 ms, the sample spacing), every h.
pub fn z(f: &Flight) -> Result<TimeFigure, Skip> {
    let truth = f.truth_states();
    let est = f.estimate_states();
    if truth.is_empty() && est.is_empty() {
        return Err(missing(
            "z",
            format!(
                "no `{}` or usable `{}` messages in the recording",
                SimTruth::TOPIC.service,
                StateEstimate::TOPIC.service
            ),
        ));
    }
    let mut notes = Vec::new();
    let mut panels = vec![
        Panel {
            y_label: "z (m)".into(),
            series: Vec::new(),
            limits: Vec::new(),
        },
        Panel {
            y_label: "z velocity (m/s)".into(),
            series: Vec::new(),
            limits: Vec::new(),
        },
        Panel {
            y_label: "z acceleration (m/s²)".into(),
            series: Vec::new(),
            limits: Vec::new(),
        },
    ];
    if f.trajectories.is_empty() {
        notes.push(format!(
            "{}: reference not drawn",
            no_topic(Trajectory::TOPIC.service)
        ));
    } else {
        let mut r: Vec<Series> = (0..3)
            .map(|_| Series::new("reference (planned)", LineKind::Reference, f64::INFINITY))
            .collect();
        for span in f.reference_samples(REFERENCE_STEP_NS) {
            r.iter_mut().for_each(Series::break_line);
            for (stamp, s) in span {
                let t = f.time_s(stamp);
                r[0].push(t, s.pos.z);
                r[1].push(t, s.vel.z);
                r[2].push(t, s.acc.z);
            }
        }
        for (p, s) in panels.iter_mut().zip(r) {
            p.series.push(s);
        }
    }
    for (name, kind, states) in [
        ("estimate", LineKind::Estimate, &est),
        ("sim truth", LineKind::Truth, &truth),
    ] {
        if states.is_empty() {
            continue;
        }
        let t = times(f, states);
        let gap = gap_for(&t);
        let mut sz = Series::new(name, kind, gap);
        let mut sv = Series::new(name, kind, gap);
        for (s, t) in states.iter().zip(&t) {
            sz.push(*t, s.pos.z);
            sv.push(*t, s.vel.z);
        }
        note_non_finite(&mut notes, &sz);
        panels[0].series.push(sz);
        panels[1].series.push(sv);
    }
    if truth.is_empty() {
        notes.push(format!(
            "{}: the estimate is drawn instead",
            no_topic(SimTruth::TOPIC.service)
        ));
    }
    let (name, kind, states) = if truth.is_empty() {
        ("estimate", LineKind::Estimate, &est)
    } else {
        ("sim truth", LineKind::Truth, &truth)
    };
    let t = times(f, states);
    let v: Vec<f64> = states.iter().map(|s| s.vel.z).collect();
    let h = median_spacing(&t).unwrap_or(0.01).max(0.01);
    let h_ms = (h * 1e3).round();
    let mut sa = Series::new(
        format!(
            "{name}: central difference of velocity over {} ms, every {h_ms} ms",
            2.0 * h_ms
        ),
        kind,
        gap_for(&t).max(3.0 * h),
    );
    for (t, a) in central_difference(&t, &v, h, h, gap_for(&t).max(2.5 * h)) {
        sa.push(t, a);
    }
    panels[2].series.push(sa);
    Ok(TimeFigure {
        name: "z",
        title: "Altitude tracking: z position, velocity, acceleration".into(),
        panels,
        notes,
    })
}

fn roll_deg(q: &Quat) -> f64 {
    q.to_euler().0.to_degrees()
}

fn unwrapped(
    label: String,
    kind: LineKind,
    t: &[f64],
    deg: &[f64],
    gap: f64,
    fly: Option<&[bool]>,
) -> Series {
    let u = unwrap_deg(deg);
    let mut s = Series::new(label, kind, gap);
    for (i, (t, v)) in t.iter().zip(&u).enumerate() {
        if fly.is_some_and(|f| !f[i]) {
            s.break_line();
        } else {
            s.push(*t, *v);
        }
    }
    s
}

/// Shifts each unwrapped angle series (deg) by whole turns to agree with the first
/// truth series (else the first series) where it starts: series unwrapped separately
/// could otherwise start a turn apart (a window that opens upside down).
fn align_turns(series: &mut [Series]) {
    let r = series.iter().position(|s| s.kind == LineKind::Truth).unwrap_or(0);
    let Some(reference) = series.get(r).map(|s| s.points().collect::<Vec<_>>()) else {
        return;
    };
    if reference.is_empty() {
        return;
    }
    for (i, s) in series.iter_mut().enumerate() {
        let Some((t0, y0)) = s.points().next() else {
            continue;
        };
        if i == r {
            continue;
        }
        let j = reference.partition_point(|p| p.0 < t0).min(reference.len() - 1);
        let shift = 360.0 * ((reference[j].1 - y0) / 360.0).round();
        if shift != 0.0 {
            for seg in &mut s.segments {
                for p in seg.iter_mut() {
                    p.1 += shift;
                }
            }
        }
    }
}

/// Figure 4, `roll` (Fig. 7): roll angle (deg, Z-Y-X Euler roll, unwrapped so a flip
/// reads as a continuous curve) and roll rate (deg/s, body x rate), commanded
/// (`aerobat/attitude_command` `q_d`, `Omega_d` while flying) against the estimate (its
/// rate is the gyro minus the bias estimate) and, when recorded, the truth.
pub fn roll(f: &Flight) -> Result<TimeFigure, Skip> {
    if f.attitude_commands.is_empty() {
        return Err(missing("roll", no_topic(AttitudeCommand::TOPIC.service)));
    }
    let truth = f.truth_states();
    let est = f.estimate_states();
    if truth.is_empty() && est.is_empty() {
        return Err(missing(
            "roll",
            format!(
                "no `{}` or usable `{}` messages in the recording",
                StateEstimate::TOPIC.service,
                SimTruth::TOPIC.service
            ),
        ));
    }
    let mut notes = Vec::new();
    let mut angle = Panel {
        y_label: "roll (deg)".into(),
        series: Vec::new(),
        limits: Vec::new(),
    };
    let mut rate = Panel {
        y_label: "roll rate, body x (deg/s)".into(),
        series: Vec::new(),
        limits: Vec::new(),
    };
    for (name, kind, states) in [
        ("estimate", LineKind::Estimate, &est),
        ("sim truth", LineKind::Truth, &truth),
    ] {
        if states.is_empty() {
            if kind == LineKind::Truth {
                notes.push(format!("{}: truth not drawn", no_topic(SimTruth::TOPIC.service)));
            }
            continue;
        }
        let t = times(f, states);
        let gap = gap_for(&t);
        let deg: Vec<f64> = states.iter().map(|s| roll_deg(&s.q)).collect();
        angle
            .series
            .push(unwrapped(name.into(), kind, &t, &deg, gap, None));
        let mut r = Series::new(name, kind, gap);
        for (s, t) in states.iter().zip(&t) {
            r.push(*t, s.omega.x.to_degrees());
        }
        note_non_finite(&mut notes, &r);
        rate.series.push(r);
    }
    let c = &f.attitude_commands;
    let t: Vec<f64> = c.iter().map(|m| f.time_s(m.header.stamp_ns)).collect();
    let gap = gap_for(&t);
    let fly: Vec<bool> = c.iter().map(|m| m.mode == ATTITUDE_MODE_FLY).collect();
    let deg: Vec<f64> = c
        .iter()
        .map(|m| roll_deg(&Quat::from_array(m.q_d).normalized()))
        .collect();
    let label = format!("commanded ({})", AttitudeCommand::TOPIC.service);
    let sa = unwrapped(label.clone(), LineKind::Command, &t, &deg, gap, Some(&fly));
    let mut sr = Series::new(label, LineKind::Command, gap);
    for (m, t) in c.iter().zip(&t) {
        if m.mode == ATTITUDE_MODE_FLY {
            sr.push(*t, m.omega_d[0].to_degrees());
        } else {
            sr.break_line();
        }
    }
    if sa.is_empty() {
        notes.push("the controller never flew (every attitude command idle): no command drawn".into());
    }
    angle.series.push(sa);
    rate.series.push(sr);
    align_turns(&mut angle.series);
    Ok(TimeFigure {
        name: "roll",
        title: "Roll angle and roll rate: commanded vs measured".into(),
        panels: vec![angle, rate],
        notes,
    })
}

/// Figure 5, `estimator-error`: estimate minus truth at each usable estimate's stamp
/// (truth interpolated between samples at most 50 ms apart): position (mm) and velocity
/// (cm/s) per inertial axis, attitude (deg) as the rotation vector from the true to the
/// estimated attitude in body axes. Only with truth recorded.
pub fn estimator_error(f: &Flight) -> Result<TimeFigure, Skip> {
    if f.truth.is_empty() {
        return Err(missing("estimator-error", no_topic(SimTruth::TOPIC.service)));
    }
    let est = f.estimate_states();
    if est.is_empty() {
        return Err(missing(
            "estimator-error",
            format!(
                "no usable `{}` messages in the recording",
                StateEstimate::TOPIC.service
            ),
        ));
    }
    let truth = f.truth_states();
    let stamps: Vec<u64> = truth.iter().map(|s| s.stamp_ns).collect();
    let t: Vec<f64> = times(f, &est);
    let gap = gap_for(&t);
    let axes = ["x", "y", "z"];
    let mk = |prefix: &str| -> Vec<Series> {
        (0..3)
            .map(|i| Series::new(format!("{prefix}{}", axes[i]), LineKind::Axis(i as u8), gap))
            .collect()
    };
    let (mut sp, mut sv, mut sq) = (mk(""), mk(""), mk(""));
    for (e, t) in est.iter().zip(&t) {
        match state_at(&truth, &stamps, e.stamp_ns, 50_000_000) {
            Some(tr) => {
                let dp = (e.pos - tr.pos) * 1e3;
                let dv = (e.vel - tr.vel) * 1e2;
                let rot = tr.q.to_nalgebra().inverse() * e.q.to_nalgebra();
                let dq = rot.scaled_axis() * 180.0 / std::f64::consts::PI;
                for i in 0..3 {
                    sp[i].push(*t, dp[i]);
                    sv[i].push(*t, dv[i]);
                    sq[i].push(*t, dq[i]);
                }
            }
            None => {
                for s in sp.iter_mut().chain(sv.iter_mut()).chain(sq.iter_mut()) {
                    s.break_line();
                }
            }
        }
    }
    let mut notes = Vec::new();
    for s in sp.iter().chain(&sv).chain(&sq) {
        note_non_finite(&mut notes, s);
    }
    if sp[0].is_empty() {
        return Err(missing(
            "estimator-error",
            format!(
                "no `{}` stamp falls within the `{}` data",
                StateEstimate::TOPIC.service,
                SimTruth::TOPIC.service
            ),
        ));
    }
    Ok(TimeFigure {
        name: "estimator-error",
        title: "Estimator error (estimate - truth)".into(),
        panels: vec![
            Panel {
                y_label: "position error (mm)".into(),
                series: sp,
                limits: Vec::new(),
            },
            Panel {
                y_label: "velocity error (cm/s)".into(),
                series: sv,
                limits: Vec::new(),
            },
            Panel {
                y_label: "attitude error, body axes (deg)".into(),
                series: sq,
                limits: Vec::new(),
            },
        ],
        notes,
    })
}

/// Every figure of a flight, in order (`path-xz`, `motors`, `z`, `roll`,
/// `estimator-error`): each made, or skipped with the reason.
pub fn all(f: &Flight, vehicle: Option<&VehicleParams>) -> Vec<Result<Figure, Skip>> {
    vec![
        path_xz(f, vehicle).map(Figure::Path),
        motors(f, vehicle).map(Figure::Time),
        z(f).map(Figure::Time),
        roll(f).map(Figure::Time),
        estimator_error(f).map(Figure::Time),
    ]
}
