//! Mission files: the waypoints of Sec. IV (with the attitude constraints of Sec. IV.B)
//! and how their segment times are chosen, read from TOML.
//!
//! ```toml
//! name = "flip"                                 # optional
//! description = "half flip at the apex"         # optional
//! vehicle = "../vehicles/acl-variable-pitch.toml" # optional, relative to this file
//!
//! [timing]                 # optional; default: mode = "minimum-time"
//! mode = "fixed"           # or "minimum-time" (Sec. IV.A)
//! segment_times = [0.53, 0.53]   # s, one per segment (fixed mode only)
//!
//! [[waypoint]]             # at least two; fields as in `Waypoint`
//! position = [0.0, 0.0, 1.0]
//!
//! [[waypoint]]
//! position = [0.2, 0.0, 1.27]
//! free_fall = true         # acceleration -g, thrust through zero
//! sigma = -1               # inverted from here on
//!
//! [[waypoint]]
//! position = [0.4, 0.0, 1.0]
//! ```
//!
//! Unknown keys are refused everywhere. Parse errors keep the TOML library's message,
//! which names the key and the line; the checks done after parsing (timing) name the key
//! and, where it can be found in the text, its line.

use crate::{PathSpec, PlanError, Waypoint};
use serde::{Deserialize, Serialize};

/// How the segment times of a mission are chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimingMode {
    /// Shortest total time within the motor thrust bounds (Sec. IV.A).
    #[default]
    MinimumTime,
    /// The segment times are given (`segment_times`); the closed form of Sec. IV.
    Fixed,
}

/// The `[timing]` table of a mission file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// `"minimum-time"` (default) or `"fixed"`.
    #[serde(default)]
    pub mode: TimingMode,
    /// Segment durations, s, one per segment: required with `mode = "fixed"`, refused
    /// otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segment_times: Option<Vec<f64>>,
    /// Minimum time only: relative tolerance on the total time (> 0, < 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Minimum time only: most optimiser iterations (>= 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<usize>,
    /// Minimum time only: motor-thrust samples per segment, both ends included (>= 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples_per_segment: Option<usize>,
    /// Minimum time only: shortest segment duration, s (> 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_segment_time: Option<f64>,
    /// Minimum time only: longest total time the feasibility search tries, s (> 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_total_time: Option<f64>,
    /// Minimum time only: starting segment durations, s, one per segment (only their
    /// ratios matter; default: from the segment lengths).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_times: Option<Vec<f64>>,
    /// Minimum time only: thrust kept in reserve at each motor bound, N (>= 0): the
    /// optimiser plans against `[f_min + margin, f_max - margin]`, leaving the feedback
    /// room to act. Sec. IV.A: "f_max and f_min can be treated as tuning gains".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thrust_margin: Option<f64>,
    /// Minimum time only: `"continuous"` (default: the true extremes between samples) or
    /// `"sampled"` (the former check, kept for the reference flights), see
    /// `mintime::ThrustCheck`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thrust_check: Option<crate::ThrustCheck>,
}

/// `Err(reason)` unless every entry is finite and > 0.
fn positive(v: &[f64]) -> Result<(), String> {
    match v.iter().enumerate().find(|(_, d)| !(d.is_finite() && **d > 0.0)) {
        Some((i, d)) => Err(format!("entry {i} is {d}; it must be finite and > 0")),
        None => Ok(()),
    }
}

impl Timing {
    /// The minimum-time optimiser options of this `[timing]` table (defaults for what it
    /// leaves out).
    pub fn min_time_options(&self) -> crate::MinTimeOptions {
        let d = crate::MinTimeOptions::default();
        crate::MinTimeOptions {
            samples_per_segment: self.samples_per_segment.unwrap_or(d.samples_per_segment),
            max_iterations: self.max_iterations.unwrap_or(d.max_iterations),
            tolerance: self.tolerance.unwrap_or(d.tolerance),
            min_segment_time: self.min_segment_time.unwrap_or(d.min_segment_time),
            max_total_time: self.max_total_time.unwrap_or(d.max_total_time),
            initial_times: self.initial_times.clone(),
            thrust_check: self.thrust_check.unwrap_or(d.thrust_check),
        }
    }

    /// The vehicle the optimiser plans against: `vehicle` with its motor bounds moved in
    /// by [`Timing::thrust_margin`] (unchanged without one). The optimiser validates it,
    /// so a margin that leaves no room to hover is reported as a vehicle error.
    pub fn planning_vehicle(&self, vehicle: &aerobat_model::VehicleParams) -> aerobat_model::VehicleParams {
        let mut v = vehicle.clone();
        if let Some(m) = self.thrust_margin {
            v.actuator.f_min += m;
            v.actuator.f_max -= m;
        }
        v
    }

    /// The given segment times in fixed mode, `None` in minimum-time mode.
    pub fn fixed_times(&self) -> Option<&[f64]> {
        match self.mode {
            TimingMode::Fixed => self.segment_times.as_deref(),
            TimingMode::MinimumTime => None,
        }
    }

    /// Checks the table for a mission of `nseg` segments: `Err((key, reason))`.
    pub fn check(&self, nseg: usize) -> Result<(), (&'static str, String)> {
        let count = |key: &'static str, v: &[f64]| -> Result<(), (&'static str, String)> {
            if v.len() != nseg {
                return Err((
                    key,
                    format!(
                        "has {} entries but the mission has {nseg} segments (one fewer than its waypoints)",
                        v.len()
                    ),
                ));
            }
            positive(v).map_err(|r| (key, r))
        };
        let min_time_settings = [
            (
                "tolerance",
                self.tolerance
                    .is_some_and(|v| !(v.is_finite() && v > 0.0 && v < 1.0)),
                self.tolerance.is_some(),
                "must be in (0, 1)",
            ),
            (
                "max_iterations",
                self.max_iterations.is_some_and(|v| v < 1),
                self.max_iterations.is_some(),
                "must be >= 1",
            ),
            (
                "samples_per_segment",
                self.samples_per_segment.is_some_and(|v| v < 3),
                self.samples_per_segment.is_some(),
                "must be >= 3",
            ),
            (
                "min_segment_time",
                self.min_segment_time.is_some_and(|v| positive(&[v]).is_err()),
                self.min_segment_time.is_some(),
                "must be finite and > 0 s",
            ),
            (
                "max_total_time",
                self.max_total_time.is_some_and(|v| positive(&[v]).is_err()),
                self.max_total_time.is_some(),
                "must be finite and > 0 s",
            ),
            (
                "thrust_margin",
                self.thrust_margin.is_some_and(|v| !(v.is_finite() && v >= 0.0)),
                self.thrust_margin.is_some(),
                "must be finite and >= 0 N",
            ),
        ];
        match self.mode {
            TimingMode::Fixed => {
                let Some(times) = &self.segment_times else {
                    return Err((
                        "segment_times",
                        "is required with mode = \"fixed\": one duration (s) per segment".into(),
                    ));
                };
                count("segment_times", times)?;
                let set = min_time_settings.iter().map(|(k, _, set, _)| (*k, *set)).chain([
                    ("initial_times", self.initial_times.is_some()),
                    ("thrust_check", self.thrust_check.is_some()),
                ]);
                for (key, set) in set {
                    if set {
                        return Err((
                            key,
                            "is a minimum-time setting; it has no effect with mode = \"fixed\"".into(),
                        ));
                    }
                }
            }
            TimingMode::MinimumTime => {
                if self.segment_times.is_some() {
                    return Err(("segment_times", "is only used with mode = \"fixed\"; minimum-time mode chooses the segment times (Sec. IV.A)".into()));
                }
                for (key, bad, _, rule) in min_time_settings {
                    if bad {
                        return Err((key, rule.into()));
                    }
                }
                if let Some(v) = &self.initial_times {
                    count("initial_times", v)?;
                }
            }
        }
        Ok(())
    }
}

/// A mission file (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mission {
    /// Human-readable name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Vehicle file, relative to the mission file (the command line chooses when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle: Option<String>,
    /// How the segment times are chosen.
    #[serde(default)]
    pub timing: Timing,
    /// The waypoints in flight order (`[[waypoint]]` tables).
    #[serde(rename = "waypoint")]
    pub waypoints: Vec<Waypoint>,
    /// 1-based line of each `[[waypoint]]` header in the source text (empty when the
    /// waypoints were written another way or the mission was built in code).
    #[serde(skip)]
    pub waypoint_lines: Vec<usize>,
}

/// A mission file that cannot be read. The message names the key and, where known, the
/// line (1-based).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MissionError {
    /// Not TOML, or a key that is unknown, missing or of the wrong type (the TOML
    /// library's message: it names the key and shows the line).
    #[error("{0}")]
    Toml(String),
    /// Parsed, but a value is invalid.
    #[error("{}`{field}` {reason}", line.map(|l| format!("line {l}: ")).unwrap_or_default())]
    Invalid {
        /// Dotted key, e.g. `timing.segment_times`.
        field: String,
        /// 1-based line of the key, when it can be found.
        line: Option<usize>,
        /// What is wrong.
        reason: String,
    },
}

/// 1-based line of the first line that starts with `prefix` (after indentation) at or
/// after the header line `header` (when given).
fn find_line(text: &str, header: Option<&str>, prefix: &str) -> Option<usize> {
    let mut in_section = header.is_none();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim_start();
        if let Some(h) = header {
            if l.starts_with('[') {
                in_section = l.trim_end().starts_with(h);
                continue;
            }
        }
        if in_section && l.starts_with(prefix) {
            let rest = l[prefix.len()..].trim_start();
            if rest.starts_with('=') || rest.is_empty() {
                return Some(i + 1);
            }
        }
    }
    None
}

fn waypoint_header_lines(text: &str) -> Vec<usize> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| {
            let s: String = l.chars().filter(|c| !c.is_whitespace()).collect();
            s.starts_with("[[waypoint]]")
        })
        .map(|(i, _)| i + 1)
        .collect()
}

impl Mission {
    /// Parses and checks a mission file's text.
    pub fn from_toml_str(text: &str) -> Result<Mission, MissionError> {
        let mut m: Mission =
            toml::from_str(text).map_err(|e| MissionError::Toml(e.to_string().trim_end().to_string()))?;
        let lines = waypoint_header_lines(text);
        if lines.len() == m.waypoints.len() {
            m.waypoint_lines = lines;
        }
        if m.waypoints.len() < 2 {
            return Err(MissionError::Invalid {
                field: "waypoint".into(),
                line: m.waypoint_lines.first().copied(),
                reason: format!(
                    "a mission needs at least 2 `[[waypoint]]` tables, got {}",
                    m.waypoints.len()
                ),
            });
        }
        m.timing
            .check(m.waypoints.len() - 1)
            .map_err(|(key, reason)| MissionError::Invalid {
                field: format!("timing.{key}"),
                line: find_line(text, Some("[timing]"), key).or_else(|| find_line(text, None, "[timing]")),
                reason,
            })?;
        Ok(m)
    }

    /// 1-based line of waypoint `index`'s `[[waypoint]]` header, when known.
    pub fn waypoint_line(&self, index: usize) -> Option<usize> {
        self.waypoint_lines.get(index).copied()
    }

    /// The validated path problem for a vehicle with gravity `gravity` (m/s^2); with
    /// fixed timing the number of segment times is checked too.
    pub fn path_spec(&self, gravity: f64) -> Result<PathSpec, PlanError> {
        let spec = PathSpec::from_waypoints(&self.waypoints, gravity)?;
        if let Some(times) = self.timing.fixed_times() {
            if times.len() != spec.segments() {
                return Err(PlanError::BadTimes(format!(
                    "{} segment times for {} segments",
                    times.len(),
                    spec.segments()
                )));
            }
        }
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::AttitudeConstraint;

    const FULL: &str = r#"
name = "everything"
description = "every key a mission file may hold"
vehicle = "../vehicles/acl-variable-pitch.toml"

[timing]
mode = "fixed"
segment_times = [0.6, 0.5, 0.7]

[[waypoint]]
position = [0, 0, 1]
yaw_deg = 90.0
velocity = [0.0, 0.0, 0.0]
acceleration = [0.0, 0.0, 0.0]
jerk = [0.0, 0.0, 0.0]
snap = [0.0, 0.0, 0.0]

[[waypoint]]
position = [1.0, 0.0, 1.5]
attitude = { roll_deg = -90.0, pitch_deg = 0.0, specific_thrust = 12.0 }

[[waypoint]]
position = [2.0, 0.0, 1.8]
free_fall = true
sigma = -1

[[waypoint]]
position = [3.0, 0.0, 1.0]
"#;

    #[test]
    fn a_full_example_parses() {
        // GIVEN a mission with every key WHEN parsed THEN every value lands in its field.
        let m = Mission::from_toml_str(FULL).unwrap();
        assert_eq!(m.name.as_deref(), Some("everything"));
        assert_eq!(m.vehicle.as_deref(), Some("../vehicles/acl-variable-pitch.toml"));
        assert_eq!(m.timing.mode, TimingMode::Fixed);
        assert_eq!(m.timing.fixed_times(), Some(&[0.6, 0.5, 0.7][..]));
        assert_eq!(m.waypoints.len(), 4);
        assert_eq!(m.waypoints[0].position, [0.0, 0.0, 1.0]);
        assert_eq!(m.waypoints[0].yaw_deg, Some(90.0));
        assert_eq!(m.waypoints[0].snap, Some([0.0; 3]));
        assert_eq!(
            m.waypoints[1].attitude,
            Some(AttitudeConstraint {
                roll_deg: -90.0,
                pitch_deg: 0.0,
                specific_thrust: 12.0
            })
        );
        assert!(m.waypoints[2].free_fall);
        assert_eq!(m.waypoints[2].sigma, Some(-1));
        assert_eq!(m.waypoint_lines, vec![10, 18, 22, 27]);
        let spec = m.path_spec(9.81).unwrap();
        assert_eq!(spec.segments(), 3);
        assert_eq!(spec.sigma, vec![1.0, 1.0, -1.0]);
        let tr = spec.solve(m.timing.fixed_times().unwrap()).unwrap();
        assert!((tr.duration() - 1.8).abs() < 1e-12);
    }

    #[test]
    fn the_default_timing_is_minimum_time() {
        let m = Mission::from_toml_str(
            "[[waypoint]]\nposition = [0, 0, 0]\n[[waypoint]]\nposition = [0, 0, 1]\n",
        )
        .unwrap();
        assert_eq!(m.timing.mode, TimingMode::MinimumTime);
        assert_eq!(m.timing.fixed_times(), None);
        assert_eq!(m.name, None);
        assert_eq!(m.vehicle, None);
    }

    fn err(text: &str) -> String {
        Mission::from_toml_str(text).unwrap_err().to_string()
    }

    #[test]
    fn an_unknown_key_is_named_with_its_line() {
        let e = err(&FULL.replace("free_fall = true", "freefall = true"));
        assert!(e.contains("freefall") && e.contains("line 24"), "{e}");
        let e = err(&FULL.replace("mode = \"fixed\"", "mode = \"fixed\"\nspeed = 3"));
        assert!(e.contains("speed") && e.contains("line 8"), "{e}");
        let e = err(&format!("colour = 'red'\n{FULL}"));
        assert!(e.contains("colour") && e.contains("line 1"), "{e}");
        let e = err(&FULL.replace("roll_deg = -90.0", "roll = -90.0"));
        assert!(e.contains("roll"), "{e}");
    }

    #[test]
    fn a_wrong_type_is_named_with_its_line() {
        let e = err(&FULL.replace("position = [1.0, 0.0, 1.5]", "position = \"up\""));
        // the message quotes the offending line, key included
        assert!(
            e.contains("line 19") && e.contains("position = \"up\"") && e.contains("invalid type"),
            "{e}"
        );
        let e = err(&FULL.replace("sigma = -1", "sigma = \"inverted\""));
        assert!(e.contains("line 25") && e.contains("sigma = \"inverted\""), "{e}");
        let e = err(&FULL.replace("mode = \"fixed\"", "mode = \"fast\""));
        assert!(e.contains("fast") && e.contains("line 7"), "{e}");
        let e = err(&FULL.replace("position = [0, 0, 1]", "position = [0, 0]"));
        assert!(e.contains("line 11"), "{e}");
    }

    #[test]
    fn a_missing_position_is_named() {
        let e = err(&FULL.replace("position = [2.0, 0.0, 1.8]\n", ""));
        assert!(e.contains("missing field `position`"), "{e}");
        assert!(e.contains("line 22"), "{e}");
        let e = err("name = 'no waypoints'\n");
        assert!(e.contains("missing field `waypoint`"), "{e}");
    }

    #[test]
    fn timing_is_checked_against_the_waypoints() {
        let e = err(&FULL.replace("segment_times = [0.6, 0.5, 0.7]", "segment_times = [0.6, 0.5]"));
        assert!(
            e.contains("timing.segment_times") && e.contains("line 8") && e.contains("3 segments"),
            "{e}"
        );
        let e = err(&FULL.replace(
            "segment_times = [0.6, 0.5, 0.7]",
            "segment_times = [0.6, -0.5, 0.7]",
        ));
        assert!(e.contains("entry 1"), "{e}");
        let e = err(&FULL.replace("segment_times = [0.6, 0.5, 0.7]\n", ""));
        assert!(
            e.contains("timing.segment_times") && e.contains("required") && e.contains("line 6"),
            "{e}"
        );
        let e = err(&FULL.replace("mode = \"fixed\"", "mode = \"minimum-time\""));
        assert!(
            e.contains("timing.segment_times") && e.contains("only used"),
            "{e}"
        );
        let e = err(&FULL
            .replace("mode = \"fixed\"", "tolerance = 2.0\nmode = \"minimum-time\"")
            .replace("segment_times = [0.6, 0.5, 0.7]\n", ""));
        assert!(e.contains("timing.tolerance") && e.contains("line 7"), "{e}");
        let min_time = |extra: &str| {
            FULL.replace("mode = \"fixed\"", &format!("mode = \"minimum-time\"\n{extra}"))
                .replace("segment_times = [0.6, 0.5, 0.7]\n", "")
        };
        let m = Mission::from_toml_str(&min_time("samples_per_segment = 16\nmin_segment_time = 0.01\nmax_total_time = 60.0\ninitial_times = [1, 1, 2]")).unwrap();
        assert_eq!(m.timing.samples_per_segment, Some(16));
        assert_eq!(m.timing.initial_times, Some(vec![1.0, 1.0, 2.0]));
        let e = err(&min_time("samples_per_segment = 2"));
        assert!(
            e.contains("timing.samples_per_segment") && e.contains(">= 3") && e.contains("line 8"),
            "{e}"
        );
        let e = err(&min_time("initial_times = [1.0, 2.0]"));
        assert!(
            e.contains("timing.initial_times") && e.contains("3 segments"),
            "{e}"
        );
        let e = err(&FULL.replace("mode = \"fixed\"", "mode = \"fixed\"\nmax_iterations = 5"));
        assert!(
            e.contains("timing.max_iterations") && e.contains("no effect") && e.contains("line 8"),
            "{e}"
        );
        let e = err("[[waypoint]]\nposition = [0, 0, 0]\n");
        assert!(e.contains("at least 2"), "{e}");
    }

    #[test]
    fn invalid_waypoints_come_back_from_path_spec_with_their_index() {
        // sigma may only change at a free-fall waypoint (validated by PathSpec)
        let m = Mission::from_toml_str(&FULL.replace("free_fall = true\n", "")).unwrap();
        let e = m.path_spec(9.81).unwrap_err();
        assert!(
            matches!(&e, PlanError::BadWaypoint { index: 2, field, .. } if field == "sigma"),
            "{e}"
        );
        assert_eq!(m.waypoint_line(2), Some(22));
    }
}
