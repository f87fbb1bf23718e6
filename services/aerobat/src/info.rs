//! `aerobat info FILE.mcap`: what a recording holds (duration, topics with message
//! counts, rates and sequence gaps, metadata and attachments, the embedded stack config,
//! vehicle and mission, the software version) and what a replay of it needs.

use crate::error::CliError;
use aerobat_recording::{Embedded, Recording};
use std::fmt::Write as _;
use std::path::PathBuf;

/// `aerobat info` arguments.
#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// The recording.
    pub recording: PathBuf,
    /// Leave out the texts of the embedded stack config, vehicle and mission.
    #[arg(long)]
    pub brief: bool,
}

/// Sequence numbers of one topic: its step (the smallest forward step: 1, or N on a
/// thinned topic), the forward jumps larger than it, the messages they skip, and returns
/// to 0 (publisher restarts).
#[derive(Debug, Default, PartialEq, Eq)]
pub struct SeqSummary {
    /// Smallest forward step.
    pub stride: u64,
    /// Forward jumps larger than the step.
    pub gaps: u64,
    /// Messages the jumps skip.
    pub missing: u64,
    /// Steps back to 0.
    pub restarts: u64,
}

/// The [`SeqSummary`] of sequence numbers in recorded order.
pub fn seq_summary(seqs: &[u64]) -> SeqSummary {
    let stride = seqs
        .windows(2)
        .filter(|w| w[1] > w[0])
        .map(|w| w[1] - w[0])
        .min()
        .unwrap_or(1);
    let mut s = SeqSummary {
        stride,
        ..SeqSummary::default()
    };
    for w in seqs.windows(2) {
        if w[1] > w[0] + stride {
            s.gaps += 1;
            s.missing += (w[1] - w[0]) / stride - 1;
        } else if w[1] == 0 && w[0] > 0 {
            s.restarts += 1;
        }
    }
    s
}

/// Runs `aerobat info`; the text to print.
pub fn run(args: &InfoArgs) -> Result<String, CliError> {
    let rec = aerobat_recording::open(&args.recording)
        .map_err(|e| CliError::input(format!("recording `{}`: {e}", args.recording.display())))?;
    let mut out = String::new();
    let _ = writeln!(out, "recording {}", args.recording.display());
    let _ = writeln!(out, "  {}", rec.recovery());
    topics(&rec, &mut out);
    embedded(&rec, &mut out, args.brief);
    let _ = writeln!(out, "replay:\n  {}", replay_needs(&args.recording, &rec));
    Ok(out)
}

fn topics(rec: &Recording, out: &mut String) {
    let msgs = rec.messages();
    let (Some(first), Some(last)) = (msgs.first(), msgs.last()) else {
        let _ = writeln!(out, "  no messages");
        return;
    };
    let span_s = (last.log_time_ns - first.log_time_ns) as f64 * 1e-9;
    let _ = writeln!(
        out,
        "  duration {span_s:.3} s (log times {:.3} .. {:.3} s), {} messages",
        first.log_time_ns as f64 * 1e-9,
        last.log_time_ns as f64 * 1e-9,
        msgs.len()
    );
    let _ = writeln!(out, "topics:");
    for t in rec.topics() {
        let mine: Vec<_> = rec.topic_messages(&t.name).collect();
        let seqs: Vec<u64> = mine.iter().map(|m| m.seq).collect();
        let rate = match (mine.first(), mine.last()) {
            (Some(a), Some(b)) if mine.len() > 1 && b.log_time_ns > a.log_time_ns => {
                (mine.len() - 1) as f64 / ((b.log_time_ns - a.log_time_ns) as f64 * 1e-9)
            }
            _ => 0.0,
        };
        let s = seq_summary(&seqs);
        let schema = t
            .schema
            .as_ref()
            .map_or("-".to_string(), |s| format!("{} ({})", s.name, s.encoding));
        let mut line = format!(
            "  {:<32} {:>7} msgs {:>8.1} Hz  {schema}",
            t.name,
            mine.len(),
            rate
        );
        if s.stride > 1 {
            let _ = write!(line, ", every {}th kept", s.stride);
        }
        if s.gaps > 0 {
            let _ = write!(line, ", {} gaps ({} missing)", s.gaps, s.missing);
        }
        if s.restarts > 0 {
            let _ = write!(line, ", {} restarts", s.restarts);
        }
        let _ = writeln!(out, "{line}");
    }
}

fn embedded(rec: &Recording, out: &mut String, brief: bool) {
    for m in rec.metadata() {
        let _ = writeln!(out, "metadata `{}`:", m.name);
        for (k, v) in &m.entries {
            let _ = writeln!(out, "  {k} = {v}");
        }
    }
    if rec.metadata().is_empty() {
        let _ = writeln!(out, "metadata: none");
    }
    let e = rec.embedded();
    if let Some((v, c)) = e.metadata.get("version").zip(e.metadata.get("git_commit")) {
        let commit = if c.is_empty() {
            "not built from a git checkout"
        } else {
            c
        };
        let _ = writeln!(out, "version: aerobat {v} ({commit})");
    }
    let _ = writeln!(out, "attachments:");
    for a in rec.attachments() {
        let _ = writeln!(out, "  {} ({}, {} bytes)", a.name, a.media_type, a.data.len());
    }
    if rec.attachments().is_empty() {
        let _ = writeln!(out, "  none");
    }
    if brief {
        return;
    }
    for (name, text) in [
        (Embedded::VEHICLE, &e.vehicle),
        (Embedded::MISSION, &e.mission),
        (Embedded::STACK_CONFIG, &e.stack_config),
    ] {
        if let Some(t) = text {
            let _ = writeln!(out, "--- {name}\n{}", t.trim_end());
        }
    }
}

fn names_a_mission(config: &str) -> bool {
    aerobat_nodes::StackConfig::parse(config, "embedded").is_ok_and(|c| c.stack.mission.is_some())
}

fn replay_needs(path: &std::path::Path, rec: &Recording) -> String {
    let e = rec.embedded();
    let side = super::stack::replay::default_config(path);
    if e.is_replayable() {
        let mission = match (&e.mission, e.stack_config.as_deref().map(names_a_mission)) {
            (Some(_), _) => "and the mission",
            (None, Some(true)) => "but NOT the mission its config names (give --config FILE)",
            (None, _) => "(no start mission)",
        };
        format!(
            "self-contained: the recording embeds the stack config, the vehicle {mission}; \
             `aerobat replay {}` needs nothing else",
            path.display()
        )
    } else if side.exists() {
        format!(
            "embeds no stack config and vehicle: the replay uses the side-car `{}` and the vehicle and \
             mission files it names",
            side.display()
        )
    } else {
        format!(
            "embeds no stack config and vehicle and has no side-car `{}`: a replay needs --config FILE \
             (the config the services ran with)",
            side.display()
        )
    }
}
