//! `aerobat references`: the reference flights of `recordings/` (listed in
//! `recordings/references.toml`), the project's memory of how the vehicle flies.
//!
//! * `aerobat references` replays each one in-process (every service, every output bit
//!   for bit: `aerobat_nodes::replay`), what `tests/references.rs` asserts.
//! * `aerobat references --remake` flies each one again on the whole stack (`aerobat fly`,
//!   lock-step, with the list's stack config), prints what changed against the file
//!   there (per topic: messages, how many differ, from when, the largest change and in
//!   which field), and replaces the files that changed: the recording repacked with zstd
//!   level 19 and without message indexes (lossless, checked) and its stack config with
//!   paths relative to `recordings/`, so a fresh clone anywhere replays it.
//!
//! Run it on purpose, after a change that alters flight behaviour, and commit the files.

use crate::error::CliError;
use crate::stack::fly::{self, FlyArgs};
use aerobat_messages::BusMessage;
use aerobat_nodes::replay::{replay, Options, Service};
use aerobat_nodes::StackConfig;
use aerobat_recording::{RecorderOptions, Recording};
use serde::Deserialize;
use std::path::{Component, Path, PathBuf};

/// `aerobat references` arguments.
#[derive(Debug, clap::Args)]
pub struct ReferencesArgs {
    /// The list of reference flights.
    #[arg(long, value_name = "FILE", default_value = "recordings/references.toml")]
    pub list: PathBuf,
    /// Fly them again, print what changed and replace the files that changed.
    #[arg(long)]
    pub remake: bool,
    /// Make the existing recordings self-contained without flying them: embed the stack
    /// config of each side-car and the vehicle and mission it names (every message kept
    /// as it is, checked), replay from the embedded copies, replace the file.
    #[arg(long, conflicts_with = "remake")]
    pub embed: bool,
    /// Only these flights (by name).
    #[arg(long = "only", value_name = "NAME")]
    pub only: Vec<String>,
}

/// `recordings/references.toml`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct List {
    /// Stack config every flight flies with, relative to the list.
    config: PathBuf,
    /// The flights.
    flight: Vec<Flight>,
}

/// One reference flight.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Flight {
    /// File stem: `NAME.mcap`, `NAME.mcap.stack.toml`.
    name: String,
    /// Mission file, relative to the list.
    mission: PathBuf,
    /// Vehicle file, relative to the list (default: the mission's, else the config's).
    vehicle: Option<PathBuf>,
    /// Take-off and landing speed for this flight instead of the config's
    /// `planner.climb_speed_mps`, m/s (a fixed-pitch vehicle cannot brake a fast descent).
    climb_speed_mps: Option<f64>,
}

fn load_list(path: &Path) -> Result<List, CliError> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        CliError::input(format!(
            "reference list `{}`: cannot read it: {e}",
            path.display()
        ))
    })?;
    let list: List = toml::from_str(&text)
        .map_err(|e| CliError::input(format!("reference list `{}`: {e}", path.display())))?;
    for (i, f) in list.flight.iter().enumerate() {
        if f.name.is_empty()
            || !f
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(CliError::input(format!(
                "reference list `{}`: flight[{i}].name `{}`: use letters, digits, `-` and `_`",
                path.display(),
                f.name
            )));
        }
    }
    Ok(list)
}

/// Runs `aerobat references`, printing a line (or a few) per flight as it goes; returns
/// the whole text.
pub fn run(args: &ReferencesArgs) -> Result<String, CliError> {
    let list = load_list(&args.list)?;
    let dir = args.list.parent().unwrap_or(Path::new(".")).to_path_buf();
    for name in &args.only {
        if !list.flight.iter().any(|f| &f.name == name) {
            return Err(CliError::input(format!(
                "--only {name}: not in `{}`",
                args.list.display()
            )));
        }
    }
    let mut text = String::new();
    for f in list
        .flight
        .iter()
        .filter(|f| args.only.is_empty() || args.only.contains(&f.name))
    {
        let line = if args.remake {
            remake(&dir, &list, f)?
        } else if args.embed {
            crate::references_embed::embed(&dir, &f.name)?
        } else {
            check(&dir, &f.name)?
        };
        print!("{line}");
        text.push_str(&line);
    }
    Ok(text)
}

/// Replays every service of reference `name`; one line, or an error at a divergence.
fn check(dir: &Path, name: &str) -> Result<String, CliError> {
    let rec_path = dir.join(format!("{name}.mcap"));
    if !rec_path.exists() {
        return Err(CliError::input(format!(
            "reference `{}` is missing: make it with `aerobat references --remake --only {name}`",
            rec_path.display()
        )));
    }
    check_file(&rec_path, name, false)
}

/// Replays every service of the recording at `rec_path` (reference `name`); one line, or
/// an error at a divergence. With `embedded` the stack is the one the recording embeds
/// (`--embed` checks its copies so); otherwise its side-car `.stack.toml` (the config the
/// list's flights are made and edited with), else the embedded one.
pub fn check_file(rec_path: &Path, name: &str, embedded: bool) -> Result<String, CliError> {
    let rec_path = rec_path.to_path_buf();
    let rec = crate::stack::replay::open(&rec_path)?;
    let side = fly::with_suffix(&rec_path, ".stack.toml");
    let copies = if embedded || !side.exists() {
        crate::embedded::stack_of(&rec_path, &rec)?
    } else {
        None
    };
    let stack = match &copies {
        Some(e) => e.stack.clone(),
        None => StackConfig::load(&side).map_err(|e| CliError::input(e.to_string()))?,
    };
    let all = crate::stack::replay::recorded(&rec);
    let msgs = crate::stack::replay::complete(&rec_path, &all, false)?;
    let o = replay(&stack, msgs, &Service::ALL, &Options::default())
        .map_err(|e| CliError::input(e.to_string()))?;
    if let Some(r) = o.divergence() {
        return Err(CliError::failure(format!(
            "reference `{}`: {} diverges after {} equal outputs: {}\n(if the change is meant, re-make the references: \
             `cargo run --release -- references --remake`, and commit them)",
            rec_path.display(),
            r.service.name(),
            r.compared,
            r.divergence.as_ref().map(|d| d.to_string()).unwrap_or_default()
        )));
    }
    let counts: Vec<String> = o
        .reports
        .iter()
        .map(|r| format!("{} {}", r.service.name(), r.compared))
        .collect();
    Ok(format!(
        "{name}: every output matched bit for bit ({})\n",
        counts.join(", ")
    ))
}

/// Flies reference `f` again into a temporary folder, reports the changes against the
/// file in `dir` and replaces it when anything changed.
fn remake(dir: &Path, list: &List, f: &Flight) -> Result<String, CliError> {
    let tmp = tempfile::tempdir().map_err(|e| CliError::failure(format!("a temporary folder: {e}")))?;
    let fresh = tmp.path().join(format!("{}.mcap", f.name));
    let mut config = dir.join(&list.config);
    if let Some(v) = f.climb_speed_mps {
        // the list's config with this flight's speed, its paths made absolute
        let text = std::fs::read_to_string(&config)
            .map_err(|e| CliError::input(format!("`{}`: cannot read it: {e}", config.display())))?;
        let mut cfg = StackConfig::parse(&text, &config).map_err(|e| CliError::input(e.to_string()))?;
        cfg.resolve_paths(config.parent().unwrap_or(Path::new(".")));
        cfg.planner.climb_speed_mps = v;
        config = tmp.path().join("stack.toml");
        std::fs::write(&config, cfg.to_toml())
            .map_err(|e| CliError::failure(format!("{}: {e}", config.display())))?;
    }
    let summary = fly::run(&FlyArgs {
        mission: Some(dir.join(&f.mission)),
        vehicle: f.vehicle.as_ref().map(|v| dir.join(v)),
        config,
        seed: None,
        out: Some(fresh.clone()),
        summary: None,
        realtime: false,
        viewer: None,
        prefix: None,
        max_wall_s: 120.0,
        autopilot: None,
        autopilot_bin: None,
        autopilot_params: PathBuf::from("config/ardupilot-sitl.parm"),
        autopilot_speedup: 1.0,
        kill: Vec::new(),
    })?;
    if summary.failsafe_episodes > 0 || !summary.landed || summary.gaps > 0 || summary.plan_error.is_some() {
        return Err(CliError::failure(format!(
            "reference flight `{}` did not fly cleanly (failsafes {}, landed {}, gaps {}, plan {:?}): not kept",
            f.name, summary.failsafe_episodes, summary.landed, summary.gaps, summary.plan_error
        )));
    }
    let flown = aerobat_recording::open(&fresh)
        .map_err(|e| CliError::failure(format!("the new recording of `{}`: {e}", f.name)))?;
    let rec_path = dir.join(format!("{}.mcap", f.name));
    // The flight ends at the end of its trajectory (take-off, mission, landing): the stack
    // is stopped on the wall clock a little later, by a varying number of steps, so the
    // reference keeps what is the same on every run, up to the next 10 ms.
    // the stack config the flight flew with (as `fly` resolved it)
    let resolved = fly::with_suffix(&fresh, ".stack.toml");
    let text = std::fs::read_to_string(&resolved)
        .map_err(|e| CliError::failure(format!("{}: {e}", resolved.display())))?;
    let mut cfg = StackConfig::parse(&text, &resolved).map_err(|e| CliError::failure(e.to_string()))?;
    let plan_delay_s = cfg.planner.plan_delay_s;
    let end_ns =
        aerobat_messages::s_to_ns(plan_delay_s + summary.planned_s).div_ceil(10_000_000) * 10_000_000;
    if flown.messages().last().is_none_or(|m| m.log_time_ns < end_ns) {
        return Err(CliError::failure(format!(
            "reference flight `{}` was stopped before the end of its trajectory ({} s)",
            f.name,
            end_ns as f64 * 1e-9
        )));
    }
    let part = fly::with_suffix(&rec_path, ".part");
    let options = RecorderOptions {
        compression_level: 19,
        message_indexes: false,
        ..RecorderOptions::default()
    };
    aerobat_recording::repack(&flown, &part, options, |m| m.log_time_ns <= end_ns)
        .map_err(|e| CliError::failure(e.to_string()))?;
    let new = aerobat_recording::open(&part).map_err(|e| CliError::failure(e.to_string()))?;
    // that config, made portable: paths relative to `dir`, the default prefix
    cfg.stack.vehicle = relative_to(dir, &cfg.stack.vehicle)?;
    cfg.stack.mission = cfg
        .stack
        .mission
        .as_deref()
        .map(|m| relative_to(dir, m))
        .transpose()?;
    cfg.stack.recordings = PathBuf::from(".");
    cfg.stack.prefix = aerobat_nodes::config::StackSection::default().prefix;
    let cfg_text = format!(
        "# Stack config of the reference flight `{}` (paths relative to this folder), written by\n\
         # `aerobat references --remake`: what `aerobat replay {}.mcap` builds the services with.\n{}",
        f.name,
        f.name,
        cfg.to_toml()
    );
    let cfg_path = fly::with_suffix(&rec_path, ".stack.toml");
    let old_cfg = std::fs::read_to_string(&cfg_path).ok();
    let old = rec_path
        .exists()
        .then(|| aerobat_recording::open(&rec_path))
        .transpose()
        .ok()
        .flatten();
    let changes = match &old {
        Some(old) => changes(old, &new),
        None => vec!["new reference".to_string()],
    };
    let cfg_changed = old_cfg.as_deref() != Some(cfg_text.as_str());
    let mut out = format!(
        "{}: flown {:.2} s, tracking RMS {:.3} m, max {:.3} m; ",
        f.name, summary.duration_s, summary.tracking_rms_m, summary.tracking_max_m
    );
    if changes.is_empty() && !cfg_changed {
        let _ = std::fs::remove_file(&part);
        out.push_str("unchanged\n");
        return Ok(out);
    }
    out.push_str("changed\n");
    for c in &changes {
        out.push_str(&format!("  {c}\n"));
    }
    if cfg_changed {
        out.push_str(&format!("  {} rewritten\n", cfg_path.display()));
        std::fs::write(&cfg_path, &cfg_text)
            .map_err(|e| CliError::input(format!("{}: {e}", cfg_path.display())))?;
    }
    if changes.is_empty() {
        let _ = std::fs::remove_file(&part);
    } else {
        std::fs::rename(&part, &rec_path)
            .map_err(|e| CliError::input(format!("{}: {e}", rec_path.display())))?;
        let size = std::fs::metadata(&rec_path).map(|m| m.len()).unwrap_or(0);
        out.push_str(&format!("  wrote {} ({} kB)\n", rec_path.display(), size / 1000));
    }
    // the new files must replay: the same check the tests make
    out.push_str(&format!("  {}", check(dir, &f.name)?));
    Ok(out)
}

/// What differs between two recordings, one line per changed topic: message counts, how
/// many of the messages both have differ, the stamp of the first, and the largest change
/// of a float field with its name.
fn changes(old: &Recording, new: &Recording) -> Vec<String> {
    let mut lines = Vec::new();
    for topic in aerobat_messages::TOPICS {
        // health is published on the wall clock: its count is not part of the flight
        if topic.service == aerobat_messages::ServiceHealth::TOPIC.service {
            continue;
        }
        let a: Vec<&[u8]> = old
            .topic_messages(topic.service)
            .map(|m| m.payload.as_slice())
            .collect();
        let b: Vec<&[u8]> = new
            .topic_messages(topic.service)
            .map(|m| m.payload.as_slice())
            .collect();
        if a == b {
            continue;
        }
        let differ: Vec<usize> = (0..a.len().min(b.len())).filter(|&i| a[i] != b[i]).collect();
        let mut line = format!("{}: {} -> {} messages", topic.service, a.len(), b.len());
        if let Some(&first) = differ.first() {
            line.push_str(&format!(
                ", {} of them differ from t = {:.3} s",
                differ.len(),
                aerobat_nodes::replay::stamp_of(a[first]) as f64 * 1e-9
            ));
            let fields = aerobat_messages::fields::of_topic(topic.service).unwrap_or_default();
            if let Some((name, d)) = largest_change(&fields, differ.iter().map(|&i| (a[i], b[i]))) {
                line.push_str(&format!(", largest change {d:.3e} in `{name}`"));
            }
        }
        lines.push(line);
    }
    lines
}

/// The float64 field element with the largest absolute change over message pairs.
fn largest_change<'a>(
    fields: &[aerobat_messages::fields::Field],
    pairs: impl Iterator<Item = (&'a [u8], &'a [u8])>,
) -> Option<(String, f64)> {
    let mut best: Option<(String, f64)> = None;
    let f64_at = |m: &[u8], at: usize| {
        m.get(at..at + 8)
            .map(|s| f64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
    };
    for (a, b) in pairs {
        for f in fields.iter().filter(|f| f.ros_type.starts_with("float64")) {
            for i in 0..f.size / 8 {
                let at = f.offset + 8 * i;
                let (Some(x), Some(y)) = (f64_at(a, at), f64_at(b, at)) else {
                    continue;
                };
                let d = (x - y).abs();
                if d.is_finite() && best.as_ref().is_none_or(|(_, m)| d > *m) {
                    let name = if f.size > 8 {
                        format!("{}[{i}]", f.name)
                    } else {
                        f.name.to_string()
                    };
                    best = Some((name, d));
                }
            }
        }
    }
    best
}

/// `target` as a path relative to the folder `base` (both made absolute first).
fn relative_to(base: &Path, target: &Path) -> Result<PathBuf, CliError> {
    let abs =
        |p: &Path| std::fs::canonicalize(p).map_err(|e| CliError::input(format!("`{}`: {e}", p.display())));
    let (base, target) = (abs(base)?, abs(target)?);
    let b: Vec<Component> = base.components().collect();
    let t: Vec<Component> = target.components().collect();
    let common = b.iter().zip(&t).take_while(|(x, y)| x == y).count();
    let mut rel = PathBuf::new();
    for _ in common..b.len() {
        rel.push("..");
    }
    for c in &t[common..] {
        rel.push(c);
    }
    Ok(rel)
}
