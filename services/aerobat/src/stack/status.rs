//! `aerobat status`: the running services of a stack from their health messages.

use crate::error::CliError;
use aerobat_bus::{Bus, BusConfig};
use aerobat_messages::*;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// How long `status` listens: health is published twice a second.
const LISTEN: Duration = Duration::from_millis(1200);

fn status_name(s: u8) -> &'static str {
    match s {
        HEALTH_STARTING => "starting",
        HEALTH_OK => "ok",
        HEALTH_DEGRADED => "degraded",
        HEALTH_FAILSAFE => "FAILSAFE",
        HEALTH_STOPPING => "stopping",
        HEALTH_ERROR => "ERROR",
        _ => "?",
    }
}

fn alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    unsafe { libc::kill(pid as libc::pid_t, 0) == 0 }
}

/// Prints a table of the services running under `prefix`; an error when none is.
pub fn run(prefix: &str) -> Result<String, CliError> {
    let bus = Bus::new(BusConfig::new("status").with_prefix(prefix))
        .map_err(|e| CliError::failure(e.to_string()))?;
    let health = bus
        .subscriber::<ServiceHealth>()
        .map_err(|e| CliError::failure(e.to_string()))?;
    let mut seen: BTreeMap<(u32, u32), (ServiceHealth, Instant)> = BTreeMap::new();
    let t0 = Instant::now();
    while t0.elapsed() < LISTEN {
        if !bus.wait(Duration::from_millis(20)) {
            break;
        }
        let _ = health.drain(|h| {
            seen.insert((h.service_id, h.pid), (*h, Instant::now()));
        });
    }
    seen.retain(|(_, pid), _| alive(*pid));
    if seen.is_empty() {
        return Err(CliError::failure(format!(
            "no service of stack `{prefix}` reported within {:.1} s (is it running? `aerobat launch`)",
            LISTEN.as_secs_f64()
        )));
    }
    let stamp = seen
        .values()
        .map(|(h, _)| h.header.stamp_ns)
        .max()
        .map_or(0.0, ns_to_s);
    let mut out = format!(
        "stack `{prefix}`: {} service(s), stack time {stamp:.3} s\n",
        seen.len()
    );
    out.push_str(&table_head());
    for (h, _) in seen.values() {
        out.push_str(&table_row(h));
    }
    Ok(out)
}

/// The column heads of the status table.
pub fn table_head() -> String {
    format!(
        "{:<11} {:>7} {:<9} {:>9} {:>10} {:>10} {:>10} {:>8} {:>7}\n",
        "service", "pid", "status", "rate Hz", "input age", "published", "received", "rejected", "errors"
    )
}

/// One service's row of the status table.
pub fn table_row(h: &ServiceHealth) -> String {
    let name = SERVICE_NAMES.get(h.service_id as usize).copied().unwrap_or("?");
    let age = if h.last_input_age < 0.0 {
        "-".to_string()
    } else {
        format!("{:.1} ms", h.last_input_age * 1e3)
    };
    format!(
        "{:<11} {:>7} {:<9} {:>9.1} {:>10} {:>10} {:>10} {:>8} {:>7}\n",
        name,
        h.pid,
        status_name(h.status),
        h.rate_hz,
        age,
        h.published,
        h.received,
        h.rejected,
        h.errors
    )
}
