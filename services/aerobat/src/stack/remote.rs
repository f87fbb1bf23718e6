//! `aerobat status|mission|land|hold|disarm --connect ENDPOINT`: the same commands from another host,
//! over Zenoh through the stack's gateway (`aerobat_service_gateway::remote`).

use crate::error::CliError;
use aerobat_convert::prelude::*;
use aerobat_messages::*;
use aerobat_service_gateway::remote;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How long a remote `status` listens: the gateway puts health at the rate
/// `gateway.publish` gives it (2 Hz in the shipped lab config).
const LISTEN: Duration = Duration::from_millis(1500);

/// Where the stack is when it is not on this host.
#[derive(Debug, Clone, clap::Args)]
pub struct RemoteArgs {
    /// Reach the stack over Zenoh instead of this host's shared memory: a Zenoh router
    /// or the gateway's listening endpoint, e.g. `tcp/10.0.0.2:7447`.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    /// The vehicle (its `gateway.vehicle`); `status` without it lists every vehicle seen.
    #[arg(long, value_name = "NAME", requires = "connect")]
    pub vehicle: Option<String>,
    /// Zenoh config of this client (JSON5: user and password, TLS), e.g.
    /// `config/zenoh/ground.json5`.
    #[arg(long, value_name = "FILE", requires = "connect")]
    pub zenoh_config: Option<PathBuf>,
}

fn session(connect: &str, args: &RemoteArgs) -> Result<zenoh::Session, CliError> {
    if let Some(f) = &args.zenoh_config {
        if !f.is_file() {
            return Err(CliError::input(format!(
                "--zenoh-config `{}`: no such file",
                f.display()
            )));
        }
    }
    remote::open(connect, args.zenoh_config.as_deref()).map_err(CliError::failure)
}

/// The status table of every service of the vehicle (or of every vehicle) seen on the
/// Zenoh network at `connect`.
pub fn status(connect: &str, args: &RemoteArgs) -> Result<String, CliError> {
    let s = session(connect, args)?;
    let seen = remote::health(&s, args.vehicle.as_deref(), LISTEN).map_err(CliError::failure)?;
    if seen.is_empty() {
        let what = args
            .vehicle
            .as_ref()
            .map_or("no vehicle".to_string(), |v| format!("vehicle `{v}`: no service"));
        return Err(CliError::failure(format!(
            "{what} reported on `{connect}` within {:.1} s (is its gateway running, with \
             \"aerobat/health\" in gateway.publish?)",
            LISTEN.as_secs_f64()
        )));
    }
    let mut out = String::new();
    let mut vehicles: Vec<&str> = seen.keys().map(|(v, _, _)| v.as_str()).collect();
    vehicles.dedup();
    for v in vehicles {
        let rows: Vec<&ServiceHealth> = seen.iter().filter(|(k, _)| k.0 == v).map(|(_, h)| h).collect();
        let stamp = rows.iter().map(|h| h.header.stamp_ns).max().map_or(0.0, ns_to_s);
        out.push_str(&format!(
            "vehicle `{v}` on {connect}: {} service(s), stack time {stamp:.3} s\n",
            rows.len()
        ));
        out.push_str(&super::status::table_head());
        for h in rows {
            out.push_str(&super::status::table_row(h));
        }
    }
    Ok(out)
}

/// Sends the mission in `path` to the vehicle's gateway; the planner's answer as text.
pub fn mission(path: &Path, connect: &str, args: &RemoteArgs) -> Result<String, CliError> {
    let Some(vehicle) = &args.vehicle else {
        return Err(CliError::input("`mission --connect` needs `--vehicle NAME`"));
    };
    let m = aerobat_nodes::config::load_mission(path).map_err(CliError::input)?;
    let id = super::supervisor::request_id();
    // the gateway stamps it with the stack's newest time
    let req = MissionRequest::from_mission(Header::new(0, 0), id, &m)
        .map_err(|e| CliError::input(format!("mission file `{}`: {e}", path.display())))?;
    let s = session(connect, args)?;
    let timeout = aerobat_service_gateway::ANSWER_TIMEOUT + Duration::from_secs(5);
    let status = remote::mission(&s, vehicle, &req, timeout).map_err(CliError::failure)?;
    super::mission::answer_text(&req, &status)
}

/// Sends command `command` (`COMMAND_*`) to the vehicle's gateway; the answer as text.
pub fn command(command: u8, force: bool, connect: &str, args: &RemoteArgs) -> Result<String, CliError> {
    let c = VehicleCommand::new(Header::new(0, 0), super::supervisor::request_id(), command, force);
    let Some(vehicle) = &args.vehicle else {
        return Err(CliError::input(format!(
            "`{} --connect` needs `--vehicle NAME`",
            c.name()
        )));
    };
    c.validate().map_err(|e| CliError::input(e.to_string()))?;
    let s = session(connect, args)?;
    let timeout = aerobat_service_gateway::ANSWER_TIMEOUT + Duration::from_secs(5);
    let status = remote::command(&s, vehicle, &c, timeout).map_err(CliError::failure)?;
    super::mission::command_text(&c, &status)
}
