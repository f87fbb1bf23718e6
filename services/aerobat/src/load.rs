//! Reading the mission and the vehicle files; every error names the file.

use crate::error::CliError;
use aerobat_flight::VehicleConfig;
use aerobat_model::VehicleParams;
use aerobat_planner::{Mission, PlanError};
use std::path::{Path, PathBuf};

/// The vehicle used when neither `--vehicle` nor the mission's `vehicle` names one
/// (relative to the working directory, else to this repository).
pub const DEFAULT_VEHICLE: &str = "config/vehicles/acl-variable-pitch.toml";

/// Everything a command needs from its input files.
#[derive(Debug)]
pub struct Input {
    /// The mission file as given.
    pub mission_path: PathBuf,
    /// The parsed mission.
    pub mission: Mission,
    /// The vehicle file that was used.
    pub vehicle_path: PathBuf,
    /// The vehicle parameters and controller gains (validated).
    pub config: VehicleConfig,
}

fn read(path: &Path, what: &str) -> Result<String, CliError> {
    std::fs::read_to_string(path)
        .map_err(|e| CliError::input(format!("cannot read {what} file `{}`: {e}", path.display())))
}

/// Where the vehicle file is: `--vehicle`, else the mission's `vehicle` (relative to the
/// mission file), else [`DEFAULT_VEHICLE`].
fn vehicle_path(mission_path: &Path, mission: &Mission, flag: Option<&Path>) -> PathBuf {
    if let Some(p) = flag {
        return p.to_path_buf();
    }
    if let Some(v) = &mission.vehicle {
        let base = mission_path.parent().unwrap_or_else(|| Path::new(""));
        return base.join(v);
    }
    let local = PathBuf::from(DEFAULT_VEHICLE);
    if local.exists() {
        local
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_VEHICLE)
    }
}

impl Input {
    /// Reads the mission and its vehicle.
    pub fn load(mission_path: &Path, vehicle_flag: Option<&Path>) -> Result<Self, CliError> {
        let text = read(mission_path, "mission")?;
        let mission = Mission::from_toml_str(&text)
            .map_err(|e| CliError::input(format!("mission file `{}`: {e}", mission_path.display())))?;
        let vehicle_path = vehicle_path(mission_path, &mission, vehicle_flag);
        let config = VehicleConfig::load(&vehicle_path).map_err(|e| CliError::input(e.to_string()))?;
        tracing::info!(
            "mission `{}`, vehicle `{}` ({})",
            mission_path.display(),
            config.vehicle.name,
            vehicle_path.display()
        );
        Ok(Self {
            mission_path: mission_path.to_path_buf(),
            mission,
            vehicle_path,
            config,
        })
    }

    /// The vehicle's physical parameters.
    pub fn vehicle(&self) -> &VehicleParams {
        &self.config.vehicle
    }

    /// A planner error as one message naming the mission file (and the waypoint's line)
    /// with its exit code: 2 for a problem in the file, 1 for a planning failure.
    pub fn plan_error(&self, e: &PlanError) -> CliError {
        let file = self.mission_path.display();
        match e {
            PlanError::BadWaypoint { index, .. } | PlanError::Singular { waypoint: index } => {
                let at = self
                    .mission
                    .waypoint_line(*index)
                    .map(|l| format!(" (line {l})"))
                    .unwrap_or_default();
                let msg = format!("mission file `{file}`{at}: {e}");
                if matches!(e, PlanError::BadWaypoint { .. }) {
                    CliError::input(msg)
                } else {
                    CliError::failure(msg)
                }
            }
            PlanError::TooFewWaypoints(_) | PlanError::BadTimes(_) | PlanError::InvalidOption(_) => {
                CliError::input(format!("mission file `{file}`: {e}"))
            }
            PlanError::Vehicle(_) => {
                CliError::input(format!("vehicle file `{}`: {e}", self.vehicle_path.display()))
            }
            // infeasible, no convergence, overflow: valid input the planner cannot fly
            _ => CliError::failure(format!(
                "mission file `{file}` cannot be planned for vehicle `{}`: {e}",
                self.vehicle().name
            )),
        }
    }
}
