//! `aerobat replay FILE.mcap`: feeds a recording's inputs to services and compares every
//! output with the recorded one, bit for bit. By default through the real service
//! processes over iceoryx2, in lock-step ([`super::replay_ipc`]); with `--in-process`
//! through the services' nodes in this process, without IPC (`aerobat_nodes::replay`, the
//! library code the processes run). Both pick the same set of services, compare with the
//! same function, print the same lines ([`report`]) and the same first divergence (exit
//! 1); bad input exits 2. `--save-state FILE --at T` saves the replayed nodes' states at
//! `T` s (in-process); `--from-state FILE` starts mid-flight from such a file (both ways:
//! the processes restore their nodes from it, `AEROBAT_RESTORE`).

use crate::error::CliError;
use aerobat_nodes::replay::{replay, Options, Outcome, Recorded, Service, Snapshot};
use aerobat_nodes::{LoadedStack, StackConfig};
use std::path::{Path, PathBuf};

/// `aerobat replay` arguments.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The recording.
    pub recording: PathBuf,
    /// Services to replay: estimator, controller, bridge, planner (default: all four).
    #[arg(long = "service", value_name = "NAME")]
    pub services: Vec<String>,
    /// Stack config the services ran with (default: the config, vehicle and mission the
    /// recording embeds; for an older recording without them, `FILE.mcap.stack.toml`,
    /// which `aerobat fly` writes next to the recording).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Replay in this process (the services' nodes, no IPC) instead of through the
    /// service processes over iceoryx2: the same comparison, faster.
    #[arg(long)]
    pub in_process: bool,
    /// Save the replayed services' states (JSON) at `--at` seconds of the flight. Runs
    /// in-process (implies `--in-process`); the file starts either kind of replay.
    #[arg(long, value_name = "FILE", requires = "at")]
    pub save_state: Option<PathBuf>,
    /// Flight time for `--save-state`, s (the recording's stamps).
    #[arg(long, value_name = "SECONDS", requires = "save_state")]
    pub at: Option<f64>,
    /// Start mid-flight from states saved by `--save-state`: replays and compares only
    /// what comes after their time (the service processes restore their nodes from it).
    #[arg(long, value_name = "FILE", conflicts_with = "save_state")]
    pub from_state: Option<PathBuf>,
}

/// The services named on the command line (default: all four).
pub fn services(names: &[String]) -> Result<Vec<Service>, CliError> {
    if names.is_empty() {
        return Ok(Service::ALL.to_vec());
    }
    names
        .iter()
        .map(|s| {
            Service::parse(s).ok_or_else(|| {
                CliError::input(format!(
                    "`{s}` cannot be replayed: one of estimator, controller, bridge, planner"
                ))
            })
        })
        .collect()
}

/// The recording's stack config: `--config`, else the copies the recording embeds, else
/// the side-car `FILE.mcap.stack.toml` that `aerobat fly` writes next to it. The folder
/// of embedded copies (if used) must live as long as the replay.
pub fn stack_of(
    args: &ReplayArgs,
    rec: &aerobat_recording::Recording,
) -> Result<(LoadedStack, Option<tempfile::TempDir>), CliError> {
    if let Some(path) = &args.config {
        return Ok((
            StackConfig::load(path).map_err(|e| CliError::input(e.to_string()))?,
            None,
        ));
    }
    if let Some(e) = crate::embedded::stack_of(&args.recording, rec)? {
        return Ok((e.stack, Some(e.dir)));
    }
    let cfg_path = default_config(&args.recording);
    if !cfg_path.exists() {
        return Err(CliError::input(format!(
            "recording `{}` embeds no stack config and vehicle (recorded before they were embedded) and its \
             side-car `{}` is missing: give the config the services ran with as --config FILE",
            args.recording.display(),
            cfg_path.display()
        )));
    }
    Ok((
        StackConfig::load(&cfg_path).map_err(|e| CliError::input(e.to_string()))?,
        None,
    ))
}

/// Opens a recording; a cut or damaged one with a warning saying what was recovered,
/// one without a message on any of the stack's topics is an error.
pub fn open(path: &Path) -> Result<aerobat_recording::Recording, CliError> {
    let rec = aerobat_recording::open(path)
        .map_err(|e| CliError::input(format!("recording `{}`: {e}", path.display())))?;
    let ours = |name: &str| aerobat_messages::TOPICS.iter().any(|t| t.service == name);
    if !rec.topics().iter().any(|t| t.messages > 0 && ours(&t.name)) {
        let found: Vec<&str> = rec.topics().iter().map(|t| t.name.as_str()).collect();
        return Err(CliError::input(format!(
            "recording `{}` holds no message on any of the stack's topics (it has: {}): not an \
             Aerobat flight recording, nothing to replay",
            path.display(),
            if found.is_empty() {
                "no topics".to_string()
            } else {
                found.join(", ")
            }
        )));
    }
    let recovery = rec.recovery();
    if !recovery.complete {
        eprintln!(
            "warning: recording `{}` is not complete ({}); replaying the {} messages recovered",
            path.display(),
            recovery.error.as_deref().unwrap_or("unfinished"),
            recovery.messages_recovered
        );
    }
    Ok(rec)
}

/// The messages of a recording's bus topics, for the replay (the Foxglove view's
/// `foxglove/*` topics are protobuf, not bus payloads: left out).
pub fn recorded(rec: &aerobat_recording::Recording) -> Vec<Recorded<'_>> {
    rec.messages()
        .iter()
        .filter(|m| aerobat_messages::topic_by_service(&m.topic).is_some())
        .map(|m| Recorded {
            topic: &m.topic,
            bytes: &m.payload,
        })
        .collect()
}

/// The part of a recording's messages that can be replayed: up to the first hole (a
/// damaged chunk the reader skipped), with a warning saying where it is; all of them
/// when the replay starts mid-flight (`mid_flight`: from a saved state, the inputs after
/// it are what counts). An error when the flight's start is missing.
pub fn complete<'a, 'b>(
    path: &Path,
    all: &'b [Recorded<'a>],
    mid_flight: bool,
) -> Result<&'b [Recorded<'a>], CliError> {
    let (part, hole) = aerobat_nodes::replay::complete_prefix(all);
    match hole {
        None => Ok(part),
        Some(_) if mid_flight => Ok(all),
        Some(h) => match h.last_ns {
            None => Err(CliError::input(format!(
                "recording `{}`: its first {} messages of `{}` are missing (a damaged first chunk, or a recorder \
                 started late): nothing can be replayed from the flight's start (a saved state can start it later: \
                 --from-state)",
                path.display(),
                h.missing,
                h.topic
            ))),
            Some(last) => {
                eprintln!(
                    "warning: recording `{}`: {} messages of `{}` are missing after t = {:.3} s (a damaged chunk); \
                     replaying the {} messages before them",
                    path.display(),
                    h.missing,
                    h.topic,
                    last as f64 * 1e-9,
                    part.len()
                );
                Ok(part)
            }
        },
    }
}

fn read_snapshot(path: &Path) -> Result<Snapshot, CliError> {
    aerobat_runtime::read_saved_state(path).map_err(CliError::input)
}

/// Runs the replay (through the service processes, or in-process with `--in-process` or
/// `--save-state`); the text to print, or an error (exit 1) at the first divergence.
pub fn run(args: &ReplayArgs) -> Result<String, CliError> {
    let asked = services(&args.services)?;
    let rec = open(&args.recording)?;
    let (stack, _embedded_dir) = stack_of(args, &rec)?;
    let all = recorded(&rec);
    let msgs = complete(&args.recording, &all, args.from_state.is_some())?;
    let from = args.from_state.as_deref().map(read_snapshot).transpose()?;
    let save_at_ns = match args.at {
        Some(t) if !(t.is_finite() && t >= 0.0) => {
            return Err(CliError::input(format!("--at {t}: a flight time >= 0 s")))
        }
        t => t.map(aerobat_messages::s_to_ns),
    };
    let outcome = if args.in_process || args.save_state.is_some() {
        let options = Options {
            from: from.as_ref(),
            save_at_ns,
        };
        replay(&stack, msgs, &asked, &options).map_err(|e| CliError::input(e.to_string()))?
    } else {
        let from = args
            .from_state
            .as_deref()
            .zip(from.as_ref())
            .map(|(path, snapshot)| super::replay_ipc::FromState { path, snapshot });
        super::replay_ipc::replay(&stack, msgs, &asked, from)?
    };
    if let (Some(path), Some(s)) = (&args.save_state, &outcome.snapshot) {
        std::fs::write(path, s.to_json() + "\n").map_err(|e| {
            CliError::input(format!("saved state `{}`: cannot write it: {e}", path.display()))
        })?;
    }
    let mut text = report(&outcome, from.as_ref().map(|s| s.stamp_ns));
    if let Some(path) = &args.save_state {
        text.push_str(&format!(
            "saved the states at {} s to {}\n",
            args.at.unwrap_or(0.0),
            path.display()
        ));
    }
    match outcome.divergence() {
        None => Ok(text),
        Some(r) => {
            print!("{text}");
            Err(CliError::failure(format!(
                "{}: first divergence after {} equal outputs: {}",
                r.service.name(),
                r.compared,
                r.divergence.as_ref().map(|d| d.to_string()).unwrap_or_default()
            )))
        }
    }
}

/// The lines `aerobat replay` prints: one per service that matched (up to the first
/// that diverged), and the services added to the set.
pub fn report(o: &Outcome, from_ns: Option<u64>) -> String {
    let mut text = String::new();
    if let Some(t) = from_ns {
        text.push_str(&format!(
            "starting mid-flight from the states saved at {} s\n",
            t as f64 * 1e-9
        ));
    }
    for (s, why) in &o.added {
        text.push_str(&format!("note: {} replayed too: {why}\n", s.name()));
    }
    for r in &o.reports {
        if r.divergence.is_some() {
            break;
        }
        text.push_str(&format!(
            "{}: all {} outputs matched bit for bit{}\n",
            r.service.name(),
            r.compared,
            if r.refused > 0 {
                format!(" ({} inputs refused, as recorded)", r.refused)
            } else {
                String::new()
            }
        ));
    }
    text
}

/// The stack config `aerobat fly` writes next to a recording.
pub fn default_config(recording: &Path) -> PathBuf {
    super::fly::with_suffix(recording, ".stack.toml")
}
