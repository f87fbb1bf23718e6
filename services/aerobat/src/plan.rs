//! `aerobat plan`: solve the mission, sample the trajectory, find the extreme motor thrusts.

use crate::error::CliError;
use crate::load::Input;
use aerobat_model::VehicleParams;
use aerobat_planner::{minimum_time, predicted_motor_thrusts, thrust_extremes};
use aerobat_planner::{MotorExtreme, PlanError, TimingMode, Trajectory};
use serde::Serialize;
use std::fmt::Write as _;
use std::time::Instant;

/// Output sample rate of `--out`, Hz (the outer-loop rate of the paper).
pub const SAMPLE_RATE: f64 = 100.0;
/// Most samples of one segment (an extremely long segment is sampled more sparsely).
const MAX_SEGMENT_SAMPLES: f64 = 100_000.0;

/// One sample of the planned reference and the motor thrusts that fly it exactly.
#[derive(Clone, Debug, Serialize)]
pub struct Sample {
    /// Time, s.
    pub t: f64,
    /// Position, m.
    pub pos: [f64; 3],
    /// Velocity, m/s.
    pub vel: [f64; 3],
    /// Acceleration, m/s^2.
    pub acc: [f64; 3],
    /// Jerk, m/s^3.
    pub jerk: [f64; 3],
    /// Snap, m/s^4.
    pub snap: [f64; 3],
    /// Yaw, rad.
    pub yaw: f64,
    /// Upright (+1) or inverted (-1).
    pub sigma: f64,
    /// Predicted motor thrusts f1..f4, N.
    pub motors: [f64; 4],
}

/// Where a motor thrust is most extreme.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Extreme {
    /// Thrust, N.
    pub thrust: f64,
    /// Time, s.
    pub t: f64,
    /// Motor, 1..=4 (Eq. 4 numbering).
    pub motor: usize,
    /// Segment, 0-based (segment i joins waypoints i and i + 1).
    pub segment: usize,
}

/// The result of planning.
#[derive(Debug)]
pub struct Planned {
    /// The trajectory.
    pub trajectory: Trajectory,
    /// How its times were chosen.
    pub mode: TimingMode,
    /// Wall-clock time of the solve, s.
    pub solve_seconds: f64,
    /// Minimum time only: the optimiser's statistics.
    pub optimiser: Option<OptimiserStats>,
    /// Largest predicted motor thrust.
    pub max: Extreme,
    /// Smallest predicted motor thrust.
    pub min: Extreme,
}

fn a3(v: &aerobat_math::Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Samples of the trajectory, from 0 to the end (both included), about [`SAMPLE_RATE`]:
/// equally spaced within each segment (at least that rate, up to [`MAX_SEGMENT_SAMPLES`]
/// per segment), each interior waypoint once.
/// The predicted motor thrusts come from the optimiser's own evaluation
/// ([`predicted_motor_thrusts`]: perfect tracking, including the singular vertical
/// attitude and free-fall instants, which it evaluates 1e-4 of the segment inside); a
/// sample that is exactly in free fall there is left out.
pub fn samples(tr: &Trajectory, vehicle: &VehicleParams) -> Result<Vec<Sample>, PlanError> {
    let mut out: Vec<Sample> =
        Vec::with_capacity((tr.duration() * SAMPLE_RATE) as usize + tr.segments.len() + 1);
    for (i, seg) in tr.segments.iter().enumerate() {
        let n = ((seg.duration * SAMPLE_RATE).ceil().min(MAX_SEGMENT_SAMPLES) as usize + 1).max(2);
        let one = Trajectory {
            segments: vec![seg.clone()],
        };
        for (t, motors) in predicted_motor_thrusts(&one, vehicle, n)? {
            if out.last().is_some_and(|p| t <= p.t + 1e-12) {
                continue; // the interior waypoint, already the last sample of segment i - 1
            }
            let s = tr.sample_segment(i, t);
            out.push(Sample {
                t,
                pos: a3(&s.pos),
                vel: a3(&s.vel),
                acc: a3(&s.acc),
                jerk: a3(&s.jerk),
                snap: a3(&s.snap),
                yaw: s.yaw,
                sigma: s.sigma,
                motors,
            });
        }
    }
    Ok(out)
}

impl From<MotorExtreme> for Extreme {
    fn from(e: MotorExtreme) -> Self {
        Self {
            thrust: e.thrust,
            t: e.time,
            motor: e.motor + 1,
            segment: e.segment,
        }
    }
}

/// What the minimum-time optimiser reports besides the trajectory.
#[derive(Clone, Copy, Debug)]
pub struct OptimiserStats {
    /// Total time of the feasible start, s.
    pub initial_total_time: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// Closed-form solves.
    pub evaluations: usize,
}

/// Solves the mission: fixed times by the closed form, otherwise minimum time (Sec.
/// IV.A); the extreme motor thrusts by the optimiser's own check in both cases.
pub fn plan(input: &Input) -> Result<Planned, CliError> {
    let m = &input.mission;
    let vehicle = input.vehicle();
    let spec = m.path_spec(vehicle.gravity).map_err(|e| input.plan_error(&e))?;
    let opts = m.timing.min_time_options();
    let start = Instant::now();
    let (trajectory, optimiser) = match m.timing.fixed_times() {
        Some(times) => (spec.solve(times).map_err(|e| input.plan_error(&e))?, None),
        None => {
            tracing::info!(
                "optimising {} segment times for minimum time within the motor bounds (Sec. IV.A) ...",
                spec.segments()
            );
            let planning = m.timing.planning_vehicle(vehicle);
            let sol = minimum_time(&spec, &planning, &opts).map_err(|e| input.plan_error(&e))?;
            let stats = OptimiserStats {
                initial_total_time: sol.initial_total_time,
                iterations: sol.iterations,
                evaluations: sol.evaluations,
            };
            (sol.trajectory, Some(stats))
        }
    };
    let solve_seconds = start.elapsed().as_secs_f64();
    tracing::info!(
        "planned {:.3} s of flight in {:.3} s",
        trajectory.duration(),
        solve_seconds
    );
    let ex =
        thrust_extremes(&trajectory, vehicle, opts.samples_per_segment).map_err(|e| input.plan_error(&e))?;
    Ok(Planned {
        trajectory,
        mode: m.timing.mode,
        solve_seconds,
        optimiser,
        max: ex.max.into(),
        min: ex.min.into(),
    })
}

/// The human-readable plan summary printed by `plan` and `sim`.
pub fn report(input: &Input, p: &Planned) -> String {
    let tr = &p.trajectory;
    let v = input.vehicle();
    let mut s = String::new();
    let name = input.mission.name.as_deref().unwrap_or("(unnamed)");
    let _ = writeln!(s, "mission     {name} ({})", input.mission_path.display());
    let _ = writeln!(s, "vehicle     {} ({})", v.name, input.vehicle_path.display());
    let mode = match p.mode {
        TimingMode::Fixed => "fixed segment times (closed form, Sec. IV)".to_string(),
        TimingMode::MinimumTime => match p.optimiser {
            Some(o) => format!(
                "minimum time (Sec. IV.A): {:.4} s at the feasible start, {} iterations, {} solves, {:.3} s",
                o.initial_total_time, o.iterations, o.evaluations, p.solve_seconds
            ),
            None => "minimum time (Sec. IV.A)".into(),
        },
    };
    let _ = writeln!(s, "timing      {mode}");
    let _ = writeln!(s, "total time  {:.4} s", tr.duration());
    let times: Vec<String> = tr.segment_times().iter().map(|t| format!("{t:.4}")).collect();
    let _ = writeln!(s, "segments    {} s", times.join(", "));
    let n = input.mission.waypoints.len();
    let carried = aerobat_messages::MAX_WAYPOINTS;
    let _ = if n > carried {
        writeln!(
            s,
            "stack       NOT flyable by the stack: {n} waypoints, a mission request carries at most {carried} \
             (`fly` and `mission` refuse it)"
        )
    } else {
        writeln!(
            s,
            "stack       flyable by the stack ({n} of at most {carried} waypoints)"
        )
    };
    let (lo, hi) = (v.actuator.f_min, v.actuator.f_max);
    for (label, e, bound, over) in [
        ("max thrust", &p.max, hi, p.max.thrust > hi + 1e-9),
        ("min thrust", &p.min, lo, p.min.thrust < lo - 1e-9),
    ] {
        let flag = if over { "  EXCEEDS the motor bound" } else { "" };
        let _ = writeln!(
            s,
            "{label}  {:+.3} N, motor {} at t = {:.3} s, segment {} (bound {bound:+.2} N){flag}",
            e.thrust, e.motor, e.t, e.segment
        );
    }
    s
}
