//! `aerobat sim`: fly the planned trajectory in the closed-loop simulator.

use crate::error::CliError;
use crate::load::Input;
use crate::output::{format_of, write_file, Format};
use crate::plan::Planned;
use aerobat_flight::{simulate, FlightLog, FlightSummary, SimError, SimOptions, INNER_PERIOD, OUTER_DIVIDER};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// Longest reference `sim` flies, s (600 000 ticks at 1 kHz).
const MAX_FLIGHT: f64 = 600.0;
/// Most rows kept in the flight log; longer flights are logged every n-th tick.
const MAX_LOG_ROWS: usize = 100_000;

/// Flies `planned` (reference plus the default settle time), prints the summary and
/// writes the flight log to `out` (CSV or JSON by extension).
pub fn run(input: &Input, planned: &Planned, out: Option<&Path>) -> Result<(), CliError> {
    let format = out.map(format_of).transpose()?;
    let tr = &planned.trajectory;
    if tr.duration() > MAX_FLIGHT {
        return Err(CliError::failure(format!(
            "mission file `{}`: the trajectory lasts {:.1} s; `sim` flies at most {MAX_FLIGHT} s",
            input.mission_path.display(),
            tr.duration()
        )));
    }
    let mut opts = SimOptions::default();
    let ticks = ((tr.duration() + opts.settle_time) / INNER_PERIOD).ceil() as usize + 1;
    opts.log_decimation = ticks.div_ceil(MAX_LOG_ROWS).max(1);
    if opts.log_decimation > 1 {
        tracing::info!(
            "long flight: logging every {}th tick (the summary uses all)",
            opts.log_decimation
        );
    }
    tracing::info!(
        "flying {:.3} s (+ {:.1} s settle): attitude loop {:.0} Hz, position loop {:.0} Hz, RK4 plant ...",
        tr.duration(),
        opts.settle_time,
        1.0 / INNER_PERIOD,
        1.0 / (INNER_PERIOD * OUTER_DIVIDER as f64)
    );
    let start = Instant::now();
    let log = simulate(&input.config, tr, &opts).map_err(|e| sim_error(input, &e))?;
    tracing::info!(
        "simulated {:.3} s in {:.3} s",
        log.summary.flight_time,
        start.elapsed().as_secs_f64()
    );
    print!("{}", report(&log.summary, input));
    if let (Some(out), Some(format)) = (out, format) {
        write_log(out, format, &log)?;
        println!("wrote {} ({} rows)", out.display(), log.rows.len());
    }
    Ok(())
}

fn sim_error(input: &Input, e: &SimError) -> CliError {
    match e {
        SimError::Config(..) => {
            CliError::input(format!("vehicle file `{}`: {e}", input.vehicle_path.display()))
        }
        _ => CliError::failure(format!(
            "simulating mission file `{}`: {e}",
            input.mission_path.display()
        )),
    }
}

fn write_log(out: &Path, format: Format, log: &FlightLog) -> Result<(), CliError> {
    let mut bytes = Vec::new();
    match format {
        Format::Csv => log.write_csv(&mut bytes),
        Format::Json => log.write_json(&mut bytes),
    }
    .map_err(|e| {
        CliError::failure(format!(
            "cannot encode the flight log for `{}`: {e}",
            out.display()
        ))
    })?;
    write_file(out, &bytes)
}

fn range(lo: &[f64; 4], hi: &[f64; 4]) -> String {
    let min = lo.iter().copied().fold(f64::INFINITY, f64::min);
    let max = hi.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    format!("{min:+.3} .. {max:+.3} N")
}

/// The flight summary as printed by `sim`.
pub fn report(s: &FlightSummary, input: &Input) -> String {
    let a = &input.vehicle().actuator;
    let mut o = String::new();
    let _ = writeln!(o, "flight      {:.3} s simulated", s.flight_time);
    let _ = writeln!(
        o,
        "pos error   RMS {:.4} m, max {:.4} m, final {:.4} m",
        s.pos_err_rms, s.pos_err_max, s.pos_err_final
    );
    let _ = match s.overshoot_pct {
        Some(p) => writeln!(o, "overshoot   {p:.2} % of the start-to-end distance"),
        None => writeln!(o, "overshoot   n/a (the mission ends where it starts)"),
    };
    let _ = writeln!(
        o,
        "saturation  {:.3} s with a motor command at f_min {:+.2} N or f_max {:+.2} N",
        s.time_at_bound, a.f_min, a.f_max
    );
    let _ = writeln!(
        o,
        "failsafes   {} (position loop {}, attitude loop {}); free-fall holds {} steps",
        s.failsafe_count, s.outer_failsafes, s.inner_failsafes, s.held_steps
    );
    let _ = writeln!(o, "commanded   {}", range(&s.cmd_thrust_min, &s.cmd_thrust_max));
    let _ = writeln!(o, "actual      {}", range(&s.thrust_min, &s.thrust_max));
    o
}
