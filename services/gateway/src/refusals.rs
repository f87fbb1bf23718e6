//! Remote commands refused by Zenoh's access control, counted and logged.
//!
//! Zenoh's access control (`access_control` in the gateway's Zenoh config) drops a query
//! its rules do not allow before any queryable sees it, and says so only in its own
//! trace events (target [`ACL_TARGET`]: `... is unauthorized to Query (ingress) on KEY`).
//! The gateway's log subscriber therefore carries one more layer, [`Refusals`], enabled
//! for that target alone: it keeps each refused query on a `cmd/` key in a short queue
//! that the bus side takes every turn ([`take`]), counting each in the gateway's health
//! (`rejected`) and logging it as a warning. Everything else Zenoh traces is left to the
//! ordinary `RUST_LOG` filter.

use std::fmt::Write as _;
use std::sync::Mutex;
use tracing::field::{Field, Visit};
use tracing::{Event, Subscriber};
use tracing_subscriber::layer::{Context, Layer};
use tracing_subscriber::prelude::*;

/// Target of Zenoh's access-control decisions (its module path).
pub const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";

/// Refusals kept until the bus side takes them; more are counted but not described.
const KEEP: usize = 64;

/// Refusals not yet taken: their descriptions (at most [`KEEP`]) and how many in all.
static PENDING: Mutex<(Vec<String>, u64)> = Mutex::new((Vec::new(), 0));

/// The layer that picks refused commands out of Zenoh's access-control trace.
pub struct Refusals;

/// The `message` field of an event, as text.
struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }
}

/// Whether Zenoh's decision `message` refuses a query on a command key.
pub fn is_refused_command(message: &str) -> bool {
    message
        .split_once("is unauthorized to Query (ingress) on ")
        .is_some_and(|(_, key)| key.starts_with("aerobat/") && key.contains("/cmd/"))
}

impl<S: Subscriber> Layer<S> for Refusals {
    fn on_event(&self, event: &Event<'_>, _: Context<'_, S>) {
        let mut m = Message(String::new());
        event.record(&mut m);
        if !is_refused_command(&m.0) {
            return;
        }
        if let Ok(mut p) = PENDING.lock() {
            if p.0.len() < KEEP {
                p.0.push(m.0);
            }
            p.1 += 1;
        }
    }
}

/// The refusals since the last call: their descriptions and how many (the count may
/// exceed the descriptions kept).
pub fn take() -> (Vec<String>, u64) {
    match PENDING.lock() {
        Ok(mut p) if p.1 > 0 => std::mem::take(&mut *p),
        _ => (Vec::new(), 0),
    }
}

/// Logging to stderr with `RUST_LOG` (default `info`), as every service logs, plus the
/// [`Refusals`] layer; a second call does nothing.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let acl = tracing_subscriber::filter::Targets::new().with_target(ACL_TARGET, tracing::Level::TRACE);
    let _ = tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_target(false)
                .with_filter(filter),
        )
        .with(Refusals.with_filter(acl))
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_refused_queries_on_command_keys_count() {
        // GIVEN Zenoh's decision texts (fresh and cached) for a command, a telemetry
        // subscription and an allowed command
        let zid = "a1b2c3";
        let fresh =
            format!("{zid} on User: 'viewer' is unauthorized to Query (ingress) on aerobat/q1/cmd/mission");
        let cached = format!(
            "Using cached result: {zid} is unauthorized to Query (ingress) on aerobat/q1/cmd/mission"
        );
        let telemetry =
            format!("{zid} on x is unauthorized to Declare Subscriber (ingress) on aerobat/q1/imu");
        let allowed = format!("{zid} on x is authorized to Query (ingress) on aerobat/q1/cmd/mission");
        // THEN only the refused commands count
        assert!(is_refused_command(&fresh) && is_refused_command(&cached));
        assert!(!is_refused_command(&telemetry) && !is_refused_command(&allowed));
        assert!(!is_refused_command(
            "x is unauthorized to Query (ingress) on other/cmd/y"
        ));
    }
}
