//! Vehicle files: `[vehicle]` (the model's parameters) and `[control]` (the gains).

use aerobat_control::ControlGains;
use aerobat_model::VehicleParams;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A vehicle file such as `config/vehicles/acl-variable-pitch.toml`: the physical
/// parameters (Sec. II) and the controller gains (Sec. III).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// `[vehicle]` with `[vehicle.actuator]`.
    pub vehicle: VehicleParams,
    /// `[control]` with `[control.position]` and `[control.attitude]`.
    pub control: ControlGains,
}

/// Why a vehicle file was refused. Every message starts with the file's path and names
/// the field (and, for syntax and type errors, the line).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("vehicle file `{}`: cannot read it: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for a vehicle (syntax, unknown or missing key, wrong
    /// type); `message` is the TOML parser's, which gives the line, column and key.
    #[error("vehicle file `{}`: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (line, column, key).
        message: String,
    },
    /// The file parses but a value is out of range.
    #[error("vehicle file `{}`: `{field}`: {reason}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The dotted field as written in the file, e.g. `vehicle.actuator.f_min` or
        /// `control.position.kp[2]`.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

impl VehicleConfig {
    /// Reads, parses and validates a vehicle file (both the vehicle and the gains).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates the text of a vehicle file; `origin` names it in errors.
    pub fn parse(text: &str, origin: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = origin.as_ref().to_path_buf();
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.clone(),
            message: e.to_string().trim_end().to_string(),
        })?;
        cfg.validate()
            .map_err(|(field, reason)| ConfigError::Invalid { path, field, reason })?;
        Ok(cfg)
    }

    /// Runs both validations; the error is `(field as written in the file, reason)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        self.vehicle.validate().map_err(|e| {
            // The model names actuator fields relative to `[vehicle]`.
            let field = if e.field.starts_with("vehicle.") {
                e.field
            } else {
                format!("vehicle.{}", e.field)
            };
            (field, e.reason)
        })?;
        self.control.validate().map_err(|e| (e.field, e.reason))
    }
}
