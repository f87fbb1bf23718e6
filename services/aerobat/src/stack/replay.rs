//! `aerobat replay FILE.mcap`: feeds a recording's inputs to services' nodes (in-process,
//! the library code the service processes run) and compares every output with the
//! recorded one (`aerobat_nodes::replay`).

use crate::error::CliError;
use aerobat_nodes::replay::{replay, Recorded, Service};
use aerobat_nodes::StackConfig;
use std::path::{Path, PathBuf};

/// `aerobat replay` arguments.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The recording.
    pub recording: PathBuf,
    /// Services to replay: estimator, controller, bridge, planner (default: all four).
    #[arg(long = "service", value_name = "NAME")]
    pub services: Vec<String>,
    /// Stack config the services ran with (default: `FILE.mcap.stack.toml`, which
    /// `aerobat fly` writes next to the recording).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Runs the replay; the text to print, or an error (exit 1) at the first divergence.
pub fn run(args: &ReplayArgs) -> Result<String, CliError> {
    let services = if args.services.is_empty() {
        Service::ALL.to_vec()
    } else {
        args.services
            .iter()
            .map(|s| {
                Service::parse(s).ok_or_else(|| {
                    CliError::input(format!(
                        "`{s}` cannot be replayed: one of estimator, controller, bridge, planner"
                    ))
                })
            })
            .collect::<Result<Vec<_>, _>>()?
    };
    let cfg_path = args
        .config
        .clone()
        .unwrap_or_else(|| default_config(&args.recording));
    let stack = StackConfig::load(&cfg_path).map_err(|e| CliError::input(e.to_string()))?;
    let rec = aerobat_recording::open(&args.recording).map_err(|e| {
        CliError::input(format!("recording `{}`: {e}", args.recording.display()))
    })?;
    let recovery = rec.recovery();
    let mut text = String::new();
    if !recovery.complete {
        eprintln!(
            "warning: recording `{}` is not complete ({}); replaying the {} messages recovered",
            args.recording.display(),
            recovery.error.as_deref().unwrap_or("unfinished"),
            recovery.messages_recovered
        );
    }
    let msgs: Vec<Recorded<'_>> = rec
        .messages()
        .iter()
        .map(|m| Recorded { topic: &m.topic, bytes: &m.payload })
        .collect();
    for s in services {
        let r = replay(&stack, &msgs, s).map_err(|e| CliError::input(format!("{}: {e}", s.name())))?;
        match r.divergence {
            None => text.push_str(&format!(
                "{}: all {} outputs matched bit for bit{}\n",
                s.name(),
                r.compared,
                if r.refused > 0 { format!(" ({} inputs refused, as recorded)", r.refused) } else { String::new() }
            )),
            Some(d) => {
                print!("{text}");
                return Err(CliError::failure(format!(
                    "{}: first divergence after {} equal outputs: {d}",
                    s.name(),
                    r.compared
                )));
            }
        }
    }
    Ok(text)
}

/// The stack config `aerobat fly` writes next to a recording.
pub fn default_config(recording: &Path) -> PathBuf {
    super::fly::with_suffix(recording, ".stack.toml")
}
