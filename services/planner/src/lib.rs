//! The planner service (being built).
use aerobat_runtime::{RuntimeError, ServiceArgs};

/// Runs the service until SIGINT or SIGTERM.
pub fn run(_args: &ServiceArgs) -> Result<(), RuntimeError> {
    Err(RuntimeError::Other("the planner service is not built yet".into()))
}
