//! The stack a recording embeds (`aerobat_recording::Embedded`): its resolved config,
//! vehicle and mission written to a private temporary folder and loaded from there, so
//! that `replay` and `plot` work on a recording copied alone to another machine.

use crate::error::CliError;
use aerobat_nodes::{LoadedStack, StackConfig};
use aerobat_recording::{Embedded, Recording};
use std::path::Path;

/// A stack loaded from a recording's embedded copies; the folder holding them lives as
/// long as this value (the replay's service processes read the files from it).
pub struct EmbeddedStack {
    /// The loaded stack (vehicle and mission paths point into `dir`).
    pub stack: LoadedStack,
    /// The folder with `stack.toml`, `vehicle.toml` and `mission.toml`.
    pub dir: tempfile::TempDir,
}

/// The stack `rec` embeds, or `None` when it embeds no config or vehicle (a recording
/// made before they were embedded). An embedded copy that is refused is an error naming
/// the recording and the attachment.
pub fn stack_of(path: &Path, rec: &Recording) -> Result<Option<EmbeddedStack>, CliError> {
    let e = rec.embedded();
    let (Some(text), Some(vehicle)) = (&e.stack_config, &e.vehicle) else {
        return Ok(None);
    };
    let named = |what: &str| format!("{}:{what}", path.display());
    let mut cfg = StackConfig::parse(text, named(Embedded::STACK_CONFIG))
        .map_err(|err| CliError::input(err.to_string()))?;
    let dir = tempfile::Builder::new()
        .prefix("aerobat-embedded-")
        .tempdir()
        .map_err(|err| CliError::failure(format!("cannot create a temporary folder: {err}")))?;
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text)
            .map(|()| p.clone())
            .map_err(|err| CliError::failure(format!("cannot write `{}`: {err}", p.display())))
    };
    cfg.stack.vehicle = write("vehicle.toml", vehicle)?;
    cfg.stack.mission = match (&cfg.stack.mission, &e.mission) {
        (None, _) => None,
        (Some(_), Some(m)) => Some(write("mission.toml", m)?),
        (Some(m), None) => {
            return Err(CliError::input(format!(
                "recording `{}`: its stack config names the mission `{}` but the recording does not \
                 embed it ({}); give the config as --config FILE",
                path.display(),
                m.display(),
                Embedded::MISSION
            )))
        }
    };
    cfg.stack.recordings = dir.path().to_path_buf();
    let origin = write("stack.toml", &cfg.to_toml())?;
    let stack = cfg
        .load_referenced(&origin)
        .map_err(|err| CliError::input(format!("recording `{}`: embedded stack: {err}", path.display())))?;
    Ok(Some(EmbeddedStack { stack, dir }))
}
