//! `aerobat plan`: solve the mission, sample the trajectory, find the extreme motor thrusts.

use crate::error::CliError;
use crate::load::Input;
use aerobat_math::FlatOutput;
use aerobat_model::{flatness, VehicleParams};
use aerobat_planner::{TimingMode, Trajectory};
use serde::Serialize;
use std::fmt::Write as _;
use std::time::Instant;

/// Output sample rate of `--out`, Hz (the outer-loop rate of the paper).
pub const SAMPLE_RATE: f64 = 100.0;
/// Step of the dense scan for the extreme motor thrusts, s.
const SCAN_STEP: f64 = 1e-3;
/// Below this total force (N) a sample is free fall and has no attitude (Sec. III).
const FREE_FALL_FORCE: f64 = 1e-6;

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
    /// Predicted motor thrusts f1..f4, N (`None` in free fall, where the attitude is
    /// undefined).
    pub motors: Option<[f64; 4]>,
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
    /// Largest predicted motor thrust.
    pub max: Extreme,
    /// Smallest predicted motor thrust.
    pub min: Extreme,
}

fn a3(v: &aerobat_math::Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Motor thrusts that fly the sample exactly (differential flatness), `None` in free fall.
pub fn motors(s: &FlatOutput, vehicle: &VehicleParams) -> Option<[f64; 4]> {
    flatness::invert(s, vehicle, FREE_FALL_FORCE)
        .ok()
        .map(|f| f.motors)
}

/// Samples at [`SAMPLE_RATE`] from 0 to the end, the end time included.
pub fn samples(tr: &Trajectory, vehicle: &VehicleParams) -> Vec<Sample> {
    let total = tr.duration();
    let dt = 1.0 / SAMPLE_RATE;
    let n = (total / dt + 1e-9).floor() as usize;
    let mut times: Vec<f64> = (0..=n).map(|k| k as f64 * dt).collect();
    if total - times[n] > 1e-9 {
        times.push(total);
    }
    times
        .into_iter()
        .map(|t| {
            let s = tr.sample(t.min(total));
            Sample {
                t,
                pos: a3(&s.pos),
                vel: a3(&s.vel),
                acc: a3(&s.acc),
                jerk: a3(&s.jerk),
                snap: a3(&s.snap),
                yaw: s.yaw,
                sigma: s.sigma,
                motors: motors(&s, vehicle),
            }
        })
        .collect()
}

/// The largest and smallest predicted motor thrust, scanned every [`SCAN_STEP`] on each
/// segment (its ends included).
pub fn thrust_extremes(tr: &Trajectory, vehicle: &VehicleParams) -> (Extreme, Extreme) {
    let none = |thrust| Extreme {
        thrust,
        t: 0.0,
        motor: 0,
        segment: 0,
    };
    let (mut max, mut min) = (none(f64::NEG_INFINITY), none(f64::INFINITY));
    for (i, seg) in tr.segments.iter().enumerate() {
        let n = ((seg.duration / SCAN_STEP).ceil() as usize).max(8);
        for k in 0..=n {
            let t = seg.start + seg.duration * k as f64 / n as f64;
            let Some(f) = motors(&tr.sample_segment(i, t), vehicle) else {
                continue;
            };
            for (m, &v) in f.iter().enumerate() {
                if v > max.thrust {
                    max = Extreme {
                        thrust: v,
                        t,
                        motor: m + 1,
                        segment: i,
                    };
                }
                if v < min.thrust {
                    min = Extreme {
                        thrust: v,
                        t,
                        motor: m + 1,
                        segment: i,
                    };
                }
            }
        }
    }
    (max, min)
}

/// Solves the mission: fixed times by the closed form, otherwise minimum time.
pub fn plan(input: &Input) -> Result<Planned, CliError> {
    let m = &input.mission;
    let spec = m
        .path_spec(input.vehicle().gravity)
        .map_err(|e| input.plan_error(&e))?;
    let start = Instant::now();
    let trajectory = match m.timing.fixed_times() {
        Some(times) => spec.solve(times).map_err(|e| input.plan_error(&e))?,
        None => {
            tracing::info!(
                "optimising the segment times of {} segments for minimum time (Sec. IV.A) ...",
                spec.segments()
            );
            crate::plan::minimum_time(input, &spec)?
        }
    };
    let solve_seconds = start.elapsed().as_secs_f64();
    tracing::info!(
        "planned {:.3} s of flight in {:.3} s",
        trajectory.duration(),
        solve_seconds
    );
    let (max, min) = thrust_extremes(&trajectory, input.vehicle());
    if !max.thrust.is_finite() {
        return Err(CliError::failure(format!(
            "mission file `{}`: the trajectory is in free fall everywhere; no motor thrust can be predicted",
            input.mission_path.display()
        )));
    }
    Ok(Planned {
        trajectory,
        mode: m.timing.mode,
        solve_seconds,
        max,
        min,
    })
}

/// Minimum-time solve (Sec. IV.A).
fn minimum_time(input: &Input, _spec: &aerobat_planner::PathSpec) -> Result<Trajectory, CliError> {
    Err(CliError::failure(format!(
        "mission file `{}`: minimum-time planning is not available in this build; set [timing] mode = \"fixed\" with segment_times",
        input.mission_path.display()
    )))
}

/// The human-readable plan summary printed by `plan` and `sim`.
pub fn report(input: &Input, p: &Planned) -> String {
    let tr = &p.trajectory;
    let v = input.vehicle();
    let mut s = String::new();
    let name = input.mission.name.as_deref().unwrap_or("(unnamed)");
    let _ = writeln!(s, "mission     {name} ({})", input.mission_path.display());
    let _ = writeln!(
        s,
        "vehicle     {} ({})",
        v.name,
        input.vehicle_path.display()
    );
    let mode = match p.mode {
        TimingMode::Fixed => "fixed segment times (closed form, Sec. IV)".to_string(),
        TimingMode::MinimumTime => format!(
            "minimum time (Sec. IV.A), solved in {:.3} s",
            p.solve_seconds
        ),
    };
    let _ = writeln!(s, "timing      {mode}");
    let _ = writeln!(s, "total time  {:.4} s", tr.duration());
    let times: Vec<String> = tr
        .segment_times()
        .iter()
        .map(|t| format!("{t:.4}"))
        .collect();
    let _ = writeln!(s, "segments    {} s", times.join(", "));
    let (lo, hi) = (v.actuator.f_min, v.actuator.f_max);
    for (label, e, bound, over) in [
        ("max thrust", &p.max, hi, p.max.thrust > hi + 1e-9),
        ("min thrust", &p.min, lo, p.min.thrust < lo - 1e-9),
    ] {
        let flag = if over {
            "  EXCEEDS the motor bound"
        } else {
            ""
        };
        let _ = writeln!(
            s,
            "{label}  {:+.3} N, motor {} at t = {:.3} s, segment {} (bound {bound:+.2} N){flag}",
            e.thrust, e.motor, e.t, e.segment
        );
    }
    s
}
