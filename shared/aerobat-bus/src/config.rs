//! Finding and reading the iceoryx2 configuration.

use crate::BusError;
use iceoryx2::config::Config;
use std::path::{Path, PathBuf};

/// Environment variable naming an iceoryx2 config file to use instead of
/// `config/iceoryx2.toml`.
pub const ICEORYX2_CONFIG_ENV: &str = "AEROBAT_ICEORYX2_CONFIG";

/// The shipped `config/iceoryx2.toml`, compiled in: used when no file is found, so a
/// service started from any directory behaves the same.
pub const SHIPPED_ICEORYX2_CONFIG: &str = include_str!("../../../config/iceoryx2.toml");

fn parse(text: &str, origin: &str) -> Result<Config, BusError> {
    toml::from_str::<Config>(text).map_err(|e| BusError::Config {
        path: origin.to_string(),
        why: e.to_string(),
    })
}

/// Load the iceoryx2 config: `explicit` if given (it must exist), else the file named by
/// `AEROBAT_ICEORYX2_CONFIG`, else `config/iceoryx2.toml` relative to the working
/// directory (where iceoryx2 itself looks), else the compiled-in copy of the shipped file
/// ([`SHIPPED_ICEORYX2_CONFIG`]). Returns the config and where it came from.
pub fn load_iceoryx2_config(explicit: Option<&Path>) -> Result<(Config, String), BusError> {
    let read = |p: &Path| -> Result<(Config, String), BusError> {
        let origin = p.display().to_string();
        let text = std::fs::read_to_string(p).map_err(|e| BusError::Config {
            path: origin.clone(),
            why: e.to_string(),
        })?;
        Ok((parse(&text, &origin)?, origin))
    };
    if let Some(p) = explicit {
        return read(p);
    }
    if let Some(p) = std::env::var_os(ICEORYX2_CONFIG_ENV) {
        return read(&PathBuf::from(p));
    }
    let local = Path::new("config/iceoryx2.toml");
    if local.is_file() {
        return read(local);
    }
    Ok((
        parse(SHIPPED_ICEORYX2_CONFIG, "<shipped config/iceoryx2.toml>")?,
        "<shipped>".into(),
    ))
}
