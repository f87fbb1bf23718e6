//! The remote side, for the command line on another host: the health of the vehicles a
//! Zenoh network carries, and a mission or an operator's command sent to one vehicle's
//! gateway.

use crate::keys;
use aerobat_messages::{
    decode, BusMessage, MissionRequest, PlanStatus, ServiceHealth, VehicleCommand, CDR_HEADER,
};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// A Zenoh session of the command line, as a client of `connect` (e.g.
/// `tcp/10.0.0.2:7447`), with the credentials and TLS of `zenoh_config` when given.
pub fn open(connect: &str, zenoh_config: Option<&Path>) -> Result<zenoh::Session, String> {
    let cfg = crate::zconfig::client_config(zenoh_config, connect)?;
    zenoh::open(cfg).wait().map_err(|e| {
        format!(
            "cannot reach `{connect}` over Zenoh (nothing listens there, or it refused \
                 this peer's credentials: see --zenoh-config): {e}"
        )
    })
}

/// A Zenoh subscriber to the health of `vehicle` (every vehicle when `None`), for
/// [`collect_health`].
pub type HealthSubscriber =
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// The newest health of every service seen on `aerobat/<vehicle>/health` during
/// `listen` (every vehicle when `vehicle` is `None`), keyed by (vehicle, service id,
/// pid).
pub fn health(
    session: &zenoh::Session,
    vehicle: Option<&str>,
    listen: Duration,
) -> Result<BTreeMap<(String, u32, u32), ServiceHealth>, String> {
    Ok(collect_health(&health_subscriber(session, vehicle)?, listen))
}

/// Subscribes to `aerobat/<vehicle>/health` (every vehicle when `vehicle` is `None`).
pub fn health_subscriber(
    session: &zenoh::Session,
    vehicle: Option<&str>,
) -> Result<HealthSubscriber, String> {
    let key = keys::topic_key(vehicle.unwrap_or("*"), ServiceHealth::TOPIC.service);
    session
        .declare_subscriber(key.clone())
        .wait()
        .map_err(|e| format!("Zenoh subscriber `{key}`: {e}"))
}

/// The newest health of every service that `sub` receives during `listen`, keyed by
/// (vehicle, service id, pid).
pub fn collect_health(
    sub: &HealthSubscriber,
    listen: Duration,
) -> BTreeMap<(String, u32, u32), ServiceHealth> {
    let mut seen = BTreeMap::new();
    let t0 = Instant::now();
    while let Some(left) = listen.checked_sub(t0.elapsed()) {
        let Ok(Some(sample)) = sub.recv_timeout(left) else {
            continue;
        };
        let Some((v, _)) = keys::parse_topic_key(sample.key_expr().as_str()) else {
            continue;
        };
        let bytes = sample.payload().to_bytes();
        if let Some(h) = bytes
            .strip_prefix(&CDR_HEADER[..])
            .and_then(decode::<ServiceHealth>)
        {
            seen.insert((v.to_string(), h.service_id, h.pid), h);
        }
    }
    seen
}

/// Sends `request` to the gateway of `vehicle` and waits up to `timeout` for the
/// planner's status; the error says why there is none (no gateway answered, it refused
/// the request, or the planner did not answer).
pub fn mission(
    session: &zenoh::Session,
    vehicle: &str,
    request: &MissionRequest,
    timeout: Duration,
) -> Result<PlanStatus, String> {
    query(
        session,
        vehicle,
        keys::CMD_MISSION,
        aerobat_messages::as_bytes(request),
        timeout,
    )
}

/// Sends an operator's command to the gateway of `vehicle` (on its command's own key) and
/// waits up to `timeout` for the planner's status, as [`mission`] does.
pub fn command(
    session: &zenoh::Session,
    vehicle: &str,
    command: &VehicleCommand,
    timeout: Duration,
) -> Result<PlanStatus, String> {
    let name = keys::command_name(command.command)
        .ok_or_else(|| format!("VehicleCommand.command: unknown code {}", command.command))?;
    query(
        session,
        vehicle,
        name,
        aerobat_messages::as_bytes(command),
        timeout,
    )
}

/// A query on command key `cmd` of `vehicle` with `body` after the CDR header; its one
/// reply as a `PlanStatus`, or the error reply's text.
fn query(
    session: &zenoh::Session,
    vehicle: &str,
    cmd: &str,
    body: &[u8],
    timeout: Duration,
) -> Result<PlanStatus, String> {
    let key = keys::command_key(vehicle, cmd);
    let mut payload = CDR_HEADER.to_vec();
    payload.extend_from_slice(body);
    let replies = session
        .get(key.clone())
        .payload(payload)
        .timeout(timeout)
        .wait()
        .map_err(|e| format!("Zenoh query `{key}`: {e}"))?;
    let Ok(reply) = replies.recv() else {
        return Err(format!(
            "no gateway answered on `{key}`: vehicle `{vehicle}` unknown, its gateway not \
             running or without `gateway.commands`, or the query refused by access control"
        ));
    };
    match reply.result() {
        Ok(sample) => {
            let bytes = sample.payload().to_bytes();
            bytes
                .strip_prefix(&CDR_HEADER[..])
                .and_then(decode::<PlanStatus>)
                .ok_or_else(|| format!("the gateway's answer on `{key}` is not a PlanStatus"))
        }
        Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
    }
}
