//! `--out` files: JSON or CSV, chosen by the extension.

use crate::error::CliError;
use crate::load::Input;
use crate::plan::{samples, Extreme, Planned, Sample};
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// Output format of `--out`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// `.json`
    Json,
    /// `.csv`
    Csv,
}

/// The format for `path`'s extension, or an input error that names the file.
pub fn format_of(path: &Path) -> Result<Format, CliError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("json") => Ok(Format::Json),
        Some("csv") => Ok(Format::Csv),
        _ => Err(CliError::input(format!(
            "output file `{}`: the extension must be .json or .csv",
            path.display()
        ))),
    }
}

/// Writes `bytes` to `path`, creating its folder; the error names the file.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    let fail =
        |e: std::io::Error| CliError::input(format!("cannot write output file `{}`: {e}", path.display()));
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(fail)?;
    }
    let mut f = std::fs::File::create(path).map_err(fail)?;
    f.write_all(bytes).map_err(fail)
}

#[derive(Serialize)]
struct Coeffs<'a> {
    x: &'a [f64],
    y: &'a [f64],
    z: &'a [f64],
    yaw: &'a [f64],
}

#[derive(Serialize)]
struct SegmentOut<'a> {
    start: f64,
    duration: f64,
    sigma: f64,
    coeffs: Coeffs<'a>,
}

#[derive(Serialize)]
struct PlanOut<'a> {
    mission: Option<&'a str>,
    mission_file: String,
    vehicle: &'a str,
    vehicle_file: String,
    timing: &'a str,
    total_time: f64,
    segment_times: Vec<f64>,
    /// How to read `segments[].coeffs`.
    coefficients: &'static str,
    segments: Vec<SegmentOut<'a>>,
    max_thrust: Extreme,
    min_thrust: Extreme,
    f_min: f64,
    f_max: f64,
    /// How `samples` are spaced.
    sampling: String,
    samples: Vec<Sample>,
}

const CSV_HEADER: &str = "t_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,ax_m_s2,ay_m_s2,az_m_s2,jx_m_s3,jy_m_s3,jz_m_s3,sx_m_s4,sy_m_s4,sz_m_s4,yaw_rad,sigma,f1_N,f2_N,f3_N,f4_N";

/// A number for a CSV cell: shortest round-trip form, in exponent notation when very
/// small or large (so a cell stays short).
pub fn num(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-4..1e9).contains(&a) || !v.is_finite() {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn csv(samples: &[Sample]) -> String {
    let mut s = String::with_capacity(samples.len() * 200);
    s.push_str(CSV_HEADER);
    s.push('\n');
    for x in samples {
        let mut cols: Vec<String> = vec![num(x.t)];
        for v in [&x.pos, &x.vel, &x.acc, &x.jerk, &x.snap] {
            cols.extend(v.iter().map(|&c| num(c)));
        }
        cols.push(num(x.yaw));
        cols.push(num(x.sigma));
        cols.extend(x.motors.iter().map(|&c| num(c)));
        s.push_str(&cols.join(","));
        s.push('\n');
    }
    s
}

/// Writes the planned trajectory to `path` (JSON: everything; CSV: samples only).
pub fn write_plan(path: &Path, input: &Input, p: &Planned) -> Result<(), CliError> {
    let format = format_of(path)?;
    let samples = samples(&p.trajectory, input.vehicle()).map_err(|e| input.plan_error(&e))?;
    let bytes = match format {
        Format::Csv => csv(&samples).into_bytes(),
        Format::Json => {
            let tr = &p.trajectory;
            let out = PlanOut {
                mission: input.mission.name.as_deref(),
                mission_file: input.mission_path.display().to_string(),
                vehicle: &input.vehicle().name,
                vehicle_file: input.vehicle_path.display().to_string(),
                timing: match p.mode {
                    aerobat_planner::TimingMode::Fixed => "fixed",
                    aerobat_planner::TimingMode::MinimumTime => "minimum-time",
                },
                total_time: tr.duration(),
                segment_times: tr.segment_times(),
                coefficients: "monomials in tau = (t - start) / duration: coeffs.<axis>[i] multiplies tau^i; x, y, z in m, yaw in rad",
                segments: tr
                    .segments
                    .iter()
                    .map(|s| SegmentOut {
                        start: s.start,
                        duration: s.duration,
                        sigma: s.sigma,
                        coeffs: Coeffs { x: &s.coeffs[0], y: &s.coeffs[1], z: &s.coeffs[2], yaw: &s.coeffs[3] },
                    })
                    .collect(),
                max_thrust: p.max,
                min_thrust: p.min,
                f_min: input.vehicle().actuator.f_min,
                f_max: input.vehicle().actuator.f_max,
                sampling: format!(
                    "equally spaced within each segment at {} Hz or faster, both ends included; a free-fall instant is evaluated 1e-4 of the segment inside it",
                    crate::plan::SAMPLE_RATE
                ),
                samples,
            };
            serde_json::to_vec_pretty(&out)
                .map_err(|e| CliError::failure(format!("cannot encode `{}`: {e}", path.display())))?
        }
    };
    write_file(path, &bytes)
}
