//! `aerobat sim`: fly the planned trajectory in the closed-loop simulator.

use crate::error::CliError;
use crate::load::Input;
use crate::plan::Planned;
use std::path::Path;

/// Flies `planned` and prints the summary; writes the flight log to `out`.
pub fn run(input: &Input, _planned: &Planned, out: Option<&Path>) -> Result<(), CliError> {
    if let Some(out) = out {
        crate::output::format_of(out)?;
    }
    Err(CliError::failure(format!(
        "mission file `{}`: the closed-loop simulator is not available in this build",
        input.mission_path.display()
    )))
}
