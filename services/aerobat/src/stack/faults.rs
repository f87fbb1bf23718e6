//! `aerobat fly --kill SERVICE@WHEN`: kill -9 a service at a chosen moment of the flight,
//! the fault a hostile tester injects by hand, made repeatable (the supervisor restarts
//! the service as after any crash, warm from its checkpoint).
//!
//! `WHEN` is trajectory time, taken from the flight's own trajectory as soon as the
//! planner has published it:
//! * `SECONDS` after the trajectory's start (`controller@2.5`);
//! * `segK` or `segK.F`: the start of the trajectory's segment `K` (0-based, take-off
//!   and landing pieces included) plus the fraction `F` of its duration
//!   (`estimator@seg3.5`: the middle of segment 3).
//!
//! The kill happens at the first sim truth at or after that time (the flight loop checks
//! every millisecond of wall time while one is near), and the flight summary lists each
//! one with the stack time it happened at.

use super::supervisor::Supervisor;
use crate::error::CliError;
use serde::Serialize;

/// When to kill, in trajectory terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KillTime {
    /// Seconds after the trajectory's start.
    Seconds(f64),
    /// Segment index plus a fraction of its duration.
    Segment {
        /// Index of the segment (0-based).
        index: usize,
        /// Fraction of its duration, in [0, 1).
        fraction: f64,
    },
}

/// One `--kill SERVICE@WHEN`.
#[derive(Clone, Debug, PartialEq)]
pub struct KillAt {
    /// The service (one of `aerobat_nodes::SERVICES`).
    pub service: String,
    /// When.
    pub when: KillTime,
    /// The text given, for messages.
    pub spec: String,
}

/// Parses `SERVICE@SECONDS` or `SERVICE@segK[.F]` (clap value parser).
pub fn parse_kill(s: &str) -> Result<KillAt, String> {
    let (service, when) = s
        .split_once('@')
        .ok_or_else(|| format!("`{s}`: expected SERVICE@SECONDS or SERVICE@segK.F"))?;
    if !aerobat_nodes::SERVICES.contains(&service) {
        return Err(format!(
            "`{s}`: no service `{service}` (one of {})",
            aerobat_nodes::SERVICES.join(", ")
        ));
    }
    let bad = |why: &str| format!("`{s}`: {why}");
    let when = if let Some(seg) = when.strip_prefix("seg") {
        let x: f64 = seg
            .parse()
            .map_err(|_| bad("`segK.F` wants a segment number such as seg3 or seg3.5"))?;
        if !(0.0..1e6).contains(&x) {
            return Err(bad("the segment number must be >= 0 (and below 1e6)"));
        }
        KillTime::Segment {
            index: x.trunc() as usize,
            fraction: x.fract(),
        }
    } else {
        let t: f64 = when
            .parse()
            .map_err(|_| bad("the time must be seconds after the trajectory's start, or segK.F"))?;
        if !(t.is_finite() && t >= 0.0) {
            return Err(bad("the time must be finite and >= 0 s"));
        }
        KillTime::Seconds(t)
    };
    Ok(KillAt {
        service: service.to_string(),
        when,
        spec: s.to_string(),
    })
}

/// A kill that happened (in the flight summary).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct KillSummary {
    /// The service.
    pub service: String,
    /// The `--kill` value.
    pub spec: String,
    /// Stack time it was due, s.
    pub due_s: f64,
    /// Stack time of the newest sim truth when the signal was sent, s.
    pub at_s: f64,
    /// The process killed.
    pub pid: u32,
}

/// The pending kills of one flight.
pub struct Kills {
    pending: Vec<(KillAt, Option<u64>)>,
    done: Vec<KillSummary>,
}

impl Kills {
    /// The kills asked for on the command line.
    pub fn new(kills: &[KillAt]) -> Self {
        Self {
            pending: kills.iter().map(|k| (k.clone(), None)).collect(),
            done: Vec::new(),
        }
    }

    /// Resolves the due times against the flight's trajectory (`start_ns`, its stack
    /// time at t = 0); an error names a segment the trajectory does not have.
    pub fn resolve(&mut self, traj: &aerobat_planner::Trajectory, start_ns: u64) -> Result<(), CliError> {
        for (k, due) in self.pending.iter_mut().filter(|(_, d)| d.is_none()) {
            let t = match k.when {
                KillTime::Seconds(t) => t,
                KillTime::Segment { index, fraction } => {
                    let s = traj.segments.get(index).ok_or_else(|| {
                        CliError::input(format!(
                            "--kill {}: the trajectory has {} segments (0 to {})",
                            k.spec,
                            traj.segments.len(),
                            traj.segments.len().saturating_sub(1)
                        ))
                    })?;
                    s.start + fraction * s.duration
                }
            };
            *due = Some(start_ns + aerobat_messages::s_to_ns(t));
        }
        Ok(())
    }

    /// Kills every resolved kill due at `now_ns` (the newest sim truth's stamp).
    pub fn fire(&mut self, now_ns: u64, sup: &mut Supervisor) {
        let (due, rest): (Vec<_>, Vec<_>) = std::mem::take(&mut self.pending)
            .into_iter()
            .partition(|(_, d)| d.is_some_and(|d| now_ns >= d));
        self.pending = rest;
        for (k, d) in due {
            let ns_s = |ns: u64| ns as f64 * 1e-9;
            match sup.kill(&k.service) {
                Some(pid) => {
                    tracing::warn!(service = %k.service, pid, at_s = ns_s(now_ns), "--kill {}: killed (SIGKILL)", k.spec);
                    self.done.push(KillSummary {
                        service: k.service.clone(),
                        spec: k.spec.clone(),
                        due_s: ns_s(d.unwrap_or(now_ns)),
                        at_s: ns_s(now_ns),
                        pid,
                    });
                }
                None => tracing::warn!(
                    "--kill {}: `{}` is not running: nothing killed",
                    k.spec,
                    k.service
                ),
            }
        }
    }

    /// The soonest resolved due time still pending, ns.
    pub fn next_due(&self) -> Option<u64> {
        self.pending.iter().filter_map(|(_, d)| *d).min()
    }

    /// The kills done.
    pub fn done(self) -> Vec<KillSummary> {
        self.done
    }
}
