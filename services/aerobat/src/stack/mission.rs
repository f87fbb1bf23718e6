//! `aerobat mission FILE.toml` and `aerobat land|hold|disarm`: send a mission or an
//! operator's command to a running stack and wait for the planner's answer (the
//! controller switches to the new trajectory at its start, from the current reference;
//! a disarm makes it idle).

use crate::error::CliError;
use aerobat_bus::{Bus, BusConfig, Publisher};
use aerobat_convert::prelude::*;
use aerobat_messages::*;
use std::path::Path;
use std::time::{Duration, Instant};

/// How long to wait for the planner's status.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(30);

/// Sends the mission in `path` to the stack under `prefix`; the planner's answer as text,
/// or an error with its reason.
pub fn run(path: &Path, prefix: &str) -> Result<String, CliError> {
    let mission = aerobat_nodes::config::load_mission(path).map_err(CliError::input)?;
    let id = crate::stack::supervisor::request_id();
    // checked before anything is sent (the stamp is set once the stack's time is known)
    let mut req = MissionRequest::from_mission(Header::new(0, 0), id, &mission)
        .map_err(|e| CliError::input(format!("mission file `{}`: {e}", path.display())))?;
    let status = send(prefix, "mission", id, |now_ns| {
        req.header = Header::new(now_ns, 0);
        req
    })?;
    answer_text(&req, &status)
}

/// Sends command `command` (`COMMAND_*`) to the stack under `prefix`; the answer as text,
/// or an error with the planner's reason.
pub fn command(command: u8, force: bool, prefix: &str) -> Result<String, CliError> {
    let id = crate::stack::supervisor::request_id();
    let mut cmd = VehicleCommand::new(Header::new(0, 0), id, command, force);
    cmd.validate().map_err(|e| CliError::input(e.to_string()))?;
    let status = send(prefix, "command", id, |now_ns| {
        cmd.header = Header::new(now_ns, 0);
        cmd
    })?;
    command_text(&cmd, &status)
}

/// Publishes what `make` builds, stamped with the stack's newest time, and waits for the
/// planner's final status for request `id`.
fn send<T: BusMessage>(
    prefix: &str,
    port: &str,
    id: u64,
    make: impl FnOnce(u64) -> T,
) -> Result<PlanStatus, CliError> {
    let fail = |e: aerobat_bus::BusError| CliError::failure(e.to_string());
    let bus = Bus::new(BusConfig::new(port).with_prefix(prefix)).map_err(fail)?;
    let status = bus.subscriber::<PlanStatus>().map_err(fail)?;
    let out: Publisher<T> = bus.publisher::<T>().map_err(fail)?;
    let now_ns = stack_time(&bus, prefix)?;
    out.publish(&make(now_ns)).map_err(fail)?;
    let t0 = Instant::now();
    while t0.elapsed() < ANSWER_TIMEOUT {
        if !bus.wait(Duration::from_millis(10)) {
            return Err(CliError::failure("interrupted"));
        }
        let mut answer = None;
        let _ = status.drain(|s| {
            if s.request_id == id && s.status != PLAN_PLANNING {
                answer = Some(*s);
            }
        });
        if let Some(s) = answer {
            return Ok(s);
        }
    }
    Err(CliError::failure(format!(
        "no answer from the planner within {} s",
        ANSWER_TIMEOUT.as_secs()
    )))
}

/// The stack's newest time, ns: the estimate's stamp. A paused lock-step stack (landed,
/// nothing pending) publishes no estimate: then the estimator's heartbeat, kept for late
/// subscribers, carries the stamp of its newest input, the same time.
fn stack_time(bus: &Bus, prefix: &str) -> Result<u64, CliError> {
    let fail = |e: aerobat_bus::BusError| CliError::failure(e.to_string());
    let estimate = bus.subscriber::<StateEstimate>().map_err(fail)?;
    let health = bus.subscriber::<ServiceHealth>().map_err(fail)?;
    let mut heartbeat_ns = None;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        if !bus.wait(Duration::from_millis(10)) {
            return Err(CliError::failure("interrupted"));
        }
        if let Ok(Some(e)) = estimate.latest() {
            return Ok(e.header.stamp_ns);
        }
        let _ = health.drain(|h| {
            if h.service_id == SERVICE_ESTIMATOR && h.received > 0 {
                heartbeat_ns = Some(h.header.stamp_ns);
            }
        });
        if let Some(t) = heartbeat_ns.filter(|_| t0.elapsed() > Duration::from_millis(500)) {
            return Ok(t);
        }
    }
    Err(CliError::failure(format!(
        "no state estimate on stack `{prefix}` within 2 s: is the stack running?"
    )))
}

/// The planner's answer `s` to `req` as the command prints it, or its refusal as the error.
pub fn answer_text(req: &MissionRequest, s: &PlanStatus) -> Result<String, CliError> {
    let id = req.request_id;
    if s.status == PLAN_OK {
        Ok(format!(
            "mission `{}` (request {id}) planned: {:.2} s, {} segments, flying from t = {:.3} s{}\n",
            req.name(),
            s.total_time,
            s.segment_count,
            ns_to_s(s.header.stamp_ns),
            note(s)
        ))
    } else {
        Err(CliError::failure(format!(
            "the planner refused mission `{}`: {}; the vehicle keeps flying its current plan",
            req.name(),
            s.reason()
        )))
    }
}

/// The planner's answer `s` to command `c` as the command prints it, or its refusal.
pub fn command_text(c: &VehicleCommand, s: &PlanStatus) -> Result<String, CliError> {
    let (id, name) = (c.request_id, c.name());
    if s.status != PLAN_OK {
        return Err(CliError::failure(format!(
            "the planner refused `{name}`: {}; the vehicle keeps flying its current plan",
            s.reason()
        )));
    }
    if c.command == COMMAND_DISARM {
        return Ok(format!(
            "{} (request {id}) at t = {:.3} s\n",
            s.reason(),
            ns_to_s(s.header.stamp_ns)
        ));
    }
    let what = if c.command == COMMAND_LAND {
        "stopping, then landing"
    } else {
        "stopping, then hovering"
    };
    Ok(format!(
        "{name} (request {id}): {what}: {:.2} s, {} segments, from t = {:.3} s{}\n",
        s.total_time,
        s.segment_count,
        ns_to_s(s.header.stamp_ns),
        note(s)
    ))
}

/// The status's reason as a note after the answer (` (why)`), or nothing.
fn note(s: &PlanStatus) -> String {
    if s.reason().is_empty() {
        String::new()
    } else {
        format!(" ({})", s.reason())
    }
}
