//! `aerobat plot FILE.mcap --out DIR`: figures like the paper's from a flight recording
//! (`aerobat_plot`): reads the recording and the vehicle of its stack config, writes an SVG
//! and a PNG per figure, prints the files written; a figure whose topics are missing is
//! skipped with a warning naming them.

use crate::error::CliError;
use aerobat_model::VehicleParams;
use aerobat_nodes::StackConfig;
use aerobat_plot::{plot_flight, Flight, PlotError};
use std::path::PathBuf;

/// `aerobat plot` arguments.
#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// The recording (MCAP, as `aerobat fly` or the recorder service writes it).
    pub recording: PathBuf,
    /// Folder for the figures (created if needed): `<figure>.svg` and `<figure>.png`.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Stack config of the flight, for the vehicle (default: the vehicle the recording
    /// embeds, else `FILE.mcap.stack.toml` next to the recording; without either the
    /// nominal thrusts and limits are not drawn).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Start of the time window to plot, s since the recording's first stamp (default:
    /// the start), e.g. to zoom on a flip.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub from: Option<f64>,
    /// End of the time window to plot, s (default: the end).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub to: Option<f64>,
    /// Only these figures: path-xz, motors, z, roll, estimator-error (default: all).
    #[arg(long = "figure", value_name = "NAME")]
    pub figures: Vec<String>,
}

fn vehicle(args: &PlotArgs, rec: &aerobat_recording::Recording) -> Result<Option<VehicleParams>, CliError> {
    if args.config.is_none() {
        if let Some(e) = crate::embedded::stack_of(&args.recording, rec)? {
            return Ok(Some(e.stack.vehicle.vehicle));
        }
    }
    let (path, explicit) = match &args.config {
        Some(p) => (p.clone(), true),
        None => (
            PathBuf::from(format!("{}.stack.toml", args.recording.display())),
            false,
        ),
    };
    if !explicit && !path.exists() {
        eprintln!(
            "warning: no stack config `{}`: the vehicle is unknown (no nominal thrusts, no thrust limits)",
            path.display()
        );
        return Ok(None);
    }
    match StackConfig::load(&path) {
        Ok(s) => Ok(Some(s.vehicle.vehicle)),
        Err(e) if explicit => Err(CliError::input(e.to_string())),
        Err(e) => {
            eprintln!("warning: {e}: the vehicle is unknown (no nominal thrusts, no thrust limits)");
            Ok(None)
        }
    }
}

/// Runs `aerobat plot`; the text to print (the files written).
pub fn run(args: &PlotArgs) -> Result<String, CliError> {
    for (name, v) in [("--from", args.from), ("--to", args.to)] {
        if v.is_some_and(|v| !v.is_finite()) {
            return Err(CliError::input(format!(
                "{name} must be a finite number of seconds"
            )));
        }
    }
    if let (Some(a), Some(b)) = (args.from, args.to) {
        if a >= b {
            return Err(CliError::input(format!("--from {a} s must be before --to {b} s")));
        }
    }
    if let Some(bad) = args
        .figures
        .iter()
        .find(|f| !aerobat_plot::FIGURES.contains(&f.as_str()))
    {
        return Err(CliError::input(format!(
            "--figure {bad}: one of {}",
            aerobat_plot::FIGURES.join(", ")
        )));
    }
    let rec = aerobat_recording::open(&args.recording).map_err(|e| CliError::input(e.to_string()))?;
    let recovery = rec.recovery();
    if !recovery.complete {
        eprintln!(
            "warning: recording `{}` is not complete ({}); plotting the {} messages recovered",
            args.recording.display(),
            recovery.error.as_deref().unwrap_or("unfinished"),
            recovery.messages_recovered
        );
    }
    let vehicle = vehicle(args, &rec)?;
    let mut flight = Flight::from_recording(&rec);
    drop(rec);
    if args.from.is_some() || args.to.is_some() {
        flight.clip(args.from, args.to);
    }
    let report = plot_flight(&flight, vehicle.as_ref(), &args.out, &args.figures).map_err(|e| match e {
        PlotError::Io { .. } => CliError::input(e.to_string()),
        _ => CliError::failure(e.to_string()),
    })?;
    for s in &report.skipped {
        eprintln!("warning: {s}");
    }
    for n in &report.notes {
        eprintln!("note: {n}");
    }
    if report.written.is_empty() {
        return Err(CliError::input(format!(
            "recording `{}` has none of the topics the figures need: nothing written",
            args.recording.display()
        )));
    }
    Ok(report
        .written
        .iter()
        .map(|p| format!("wrote {}\n", p.display()))
        .collect())
}
