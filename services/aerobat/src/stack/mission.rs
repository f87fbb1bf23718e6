//! `aerobat mission FILE.toml`: sends a mission to a running stack and waits for the
//! planner's answer (the controller switches to the new trajectory at its start, from
//! the current reference).

use crate::error::CliError;
use aerobat_bus::{Bus, BusConfig};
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
    let fail = |e: aerobat_bus::BusError| CliError::failure(e.to_string());
    let bus = Bus::new(BusConfig::new("mission").with_prefix(prefix)).map_err(fail)?;
    let estimate = bus.subscriber::<StateEstimate>().map_err(fail)?;
    let status = bus.subscriber::<PlanStatus>().map_err(fail)?;
    let requests = bus.publisher::<MissionRequest>().map_err(fail)?;
    let health = bus.subscriber::<ServiceHealth>().map_err(fail)?;
    // The request is stamped with the stack's newest time (the estimate's stamp): the
    // trajectory starts plan_delay later on the stack's clock. A paused lock-step stack
    // (landed, nothing pending) publishes no estimate: then the estimator's heartbeat,
    // kept for late subscribers, carries the stamp of its newest input, the same time.
    let mut now_ns = None;
    let mut heartbeat_ns = None;
    let t0 = Instant::now();
    while now_ns.is_none() && t0.elapsed() < Duration::from_secs(2) {
        if !bus.wait(Duration::from_millis(10)) {
            return Err(CliError::failure("interrupted"));
        }
        if let Ok(Some(e)) = estimate.latest() {
            now_ns = Some(e.header.stamp_ns);
        }
        let _ = health.drain(|h| {
            if h.service_id == SERVICE_ESTIMATOR && h.received > 0 {
                heartbeat_ns = Some(h.header.stamp_ns);
            }
        });
        if now_ns.is_none() && t0.elapsed() > Duration::from_millis(500) {
            now_ns = heartbeat_ns;
        }
    }
    let Some(now_ns) = now_ns else {
        return Err(CliError::failure(format!(
            "no state estimate on stack `{prefix}` within 2 s: is the stack running?"
        )));
    };
    let id = crate::stack::supervisor::request_id();
    let req = MissionRequest::from_mission(Header::new(now_ns, 0), id, &mission)
        .map_err(|e| CliError::input(format!("mission file `{}`: {e}", path.display())))?;
    requests.publish(&req).map_err(fail)?;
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
            return answer_text(&req, &s);
        }
    }
    Err(CliError::failure(format!(
        "no answer from the planner within {} s",
        ANSWER_TIMEOUT.as_secs()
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
            if s.reason().is_empty() {
                String::new()
            } else {
                format!(" ({})", s.reason())
            }
        ))
    } else {
        Err(CliError::failure(format!(
            "the planner refused mission `{}`: {}; the vehicle keeps flying its current plan",
            req.name(),
            s.reason()
        )))
    }
}
