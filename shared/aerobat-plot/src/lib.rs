//! # aerobat-plot
//!
//! Figures like those of Cutler & How (2012) from any flight recording of the stack
//! (MCAP), as SVG and PNG files. A pure library: recorded messages in, files out; no IPC,
//! no clock.
//!
//! | file stem | shows | mirrors |
//! |---|---|---|
//! | `path-xz` | the x-z path (truth if recorded, else estimate) with the attitude drawn along it at regular intervals (a bar for the rotor arm, a red tick for the body z / thrust axis; to scale, or smaller when the vehicle is large next to the path, as the legend says); the planned path dashed; equal axis scaling; m | Figs. 3 and 8 |
//! | `motors` | per motor: nominal thrust (the plan through differential flatness), commanded thrust (`aerobat/motor_command`), the thrust produced (`aerobat/sim/truth`), the limits `f_min`, `f_max`; N against s | Fig. 4 |
//! | `z` | z position (m), velocity (m/s) and acceleration (m/s^2) against the reference; the acceleration is a central difference of the velocity (the legend says over how long) | Figs. 5-6 |
//! | `roll` | roll angle (deg, unwrapped: a flip reads as one continuous curve, 0..180 or 0..+-360) and roll rate (deg/s, body x), commanded (`q_d`, `Omega_d`) against the estimate and the truth | Fig. 7 |
//! | `estimator-error` | estimate minus truth: position (mm), velocity (cm/s), attitude (deg, rotation vector in body axes); only with truth | (none) |
//!
//! ## Steps
//! 1. [`Flight::from_recording`] (or [`Flight::from_messages`]) decodes the topics the
//!    figures use, each in stamp order, checking every payload's size.
//! 2. [`figures`] turns a [`Flight`] into figure data ([`Figure`]: lines as [`Series`],
//!    attitude snapshots as [`figures::Pose`]): pure functions, tested on synthetic
//!    flights. A figure whose topics are missing is a [`Skip`] naming them.
//! 3. [`render`] draws a [`Figure`] as SVG text or PNG bytes (`plotters`; the text in
//!    DejaVu Sans embedded in the binary, so PNGs need no system font).
//!
//! [`plot_flight`] runs all three and writes `DIR/<stem>.svg` and `DIR/<stem>.png`.
//!
//! ## Time and data
//! Time is `header.stamp_ns`, in s since the earliest stamp of the recording's messages
//! (in a lock-step flight, the stack clock): a topic recorded at a lower rate, or with
//! holes (a truncated recording's recovered part), plots at the right times; a line is
//! not joined across a gap of more than ten sample spacings (at least 50 ms). Non-finite
//! values are never drawn: they break the line and are counted in the figure's notes.
//! Estimates whose filter is uninitialised or diverged are left out. The reference is
//! drawn while each recorded trajectory is flown (from its start to its end or to the
//! next trajectory's start). [`Flight::clip`] restricts every figure to a time window
//! (to zoom on a flip).

#![warn(missing_docs)]

pub mod figures;
pub mod flight;
pub mod render;
pub mod series;

pub use figures::{Figure, Skip};
pub use flight::Flight;
pub use series::{LineKind, Series};

use aerobat_model::VehicleParams;
use std::path::{Path, PathBuf};

/// A failure to draw or write a figure.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Writing a file (or creating the output folder) failed.
    #[error("cannot write `{path}`: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The embedded font could not be loaded.
    #[error("font: {0}")]
    Font(String),
    /// Drawing failed.
    #[error("drawing failed: {0}")]
    Draw(String),
    /// PNG encoding failed.
    #[error("PNG encoding failed: {0}")]
    Encode(String),
}

/// What [`plot_flight`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// The files written, SVG and PNG of each figure made, in figure order.
    pub written: Vec<PathBuf>,
    /// The figures not made and why.
    pub skipped: Vec<Skip>,
    /// Remarks, each prefixed with its figure's name (what is not drawn and why) and the
    /// flight's decoding problems.
    pub notes: Vec<String>,
}

/// The figures' names, in the order they are drawn.
pub const FIGURES: [&str; 5] = ["path-xz", "motors", "z", "roll", "estimator-error"];

/// Writes one figure as `DIR/<stem>.svg` and `DIR/<stem>.png`; returns both paths.
pub fn write_figure(fig: &Figure, dir: &Path) -> Result<[PathBuf; 2], PlotError> {
    let svg_path = dir.join(format!("{}.svg", fig.name()));
    let png_path = dir.join(format!("{}.png", fig.name()));
    let svg = render::svg(fig)?;
    std::fs::write(&svg_path, svg).map_err(|source| PlotError::Io {
        path: svg_path.clone(),
        source,
    })?;
    let png = render::png(fig)?;
    std::fs::write(&png_path, png).map_err(|source| PlotError::Io {
        path: png_path.clone(),
        source,
    })?;
    Ok([svg_path, png_path])
}

/// Every figure of a flight into `dir` (created if needed): see the crate docs. A
/// figure whose topics are missing is skipped (in [`Report::skipped`]). The vehicle
/// (Sec. II parameters) gives the arm length of the attitude glyphs, the nominal motor
/// thrusts and the thrust limits; without it the latter two are not drawn and the arm is
/// taken [`figures::DEFAULT_ARM_M`] long. `only`: the figures to write, by name
/// ([`FIGURES`]; empty: all).
pub fn plot_flight(
    flight: &Flight,
    vehicle: Option<&VehicleParams>,
    dir: &Path,
    only: &[String],
) -> Result<Report, PlotError> {
    let wanted = |name: &str| only.is_empty() || only.iter().any(|o| o == name);
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut report = Report {
        notes: flight.problems.clone(),
        ..Report::default()
    };
    for fig in figures::all(flight, vehicle) {
        match fig {
            Ok(fig) if !wanted(fig.name()) => {}
            Err(skip) if !wanted(skip.figure) => {}
            Ok(fig) => {
                report
                    .notes
                    .extend(fig.notes().iter().map(|n| format!("{}: {n}", fig.name())));
                report.written.extend(write_figure(&fig, dir)?);
            }
            Err(skip) => report.skipped.push(skip),
        }
    }
    Ok(report)
}
