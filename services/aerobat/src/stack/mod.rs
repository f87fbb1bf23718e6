//! The stack commands: `launch`, `fly`, `fleet`, `status`, `mission`, `replay` and the hidden
//! `service` (one service process, started by the supervisor or by a replay).

pub mod faults;
pub mod firmware;
pub mod fleet;
pub mod fly;
pub mod kept;
pub mod mission;
pub mod remote;
pub mod replay;
pub mod replay_ipc;
pub mod status;
pub mod supervisor;

use crate::error::CliError;
use aerobat_nodes::{LoadedStack, StackConfig};
use std::path::{Path, PathBuf};

/// Reads a stack config and makes its paths absolute (relative to the file's folder), so
/// that the resolved text can be written anywhere; every error names the file and field.
pub fn read_config(path: &Path) -> Result<StackConfig, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::input(format!("stack config `{}`: cannot read it: {e}", path.display())))?;
    let mut cfg = StackConfig::parse(&text, path).map_err(|e| CliError::input(e.to_string()))?;
    let base = path
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                Path::new(".")
            } else {
                p
            }
        })
        .unwrap_or(Path::new("."));
    let base = std::fs::canonicalize(base)
        .map_err(|e| CliError::input(format!("stack config `{}`: {e}", path.display())))?;
    cfg.resolve_paths(&base);
    Ok(cfg)
}

/// Checks the files a (resolved) config names; the error names the field and the file.
pub fn check(cfg: StackConfig, origin: &Path) -> Result<LoadedStack, CliError> {
    let loaded = cfg
        .load_referenced(origin)
        .map_err(|e| CliError::input(e.to_string()))?;
    loaded
        .config
        .validate()
        .map_err(|(f, r)| CliError::input(format!("stack config `{}`: `{f}`: {r}", origin.display())))?;
    Ok(loaded)
}

/// Writes the resolved config text to `path` (the services read it).
pub fn write_resolved(cfg: &StackConfig, path: &Path) -> Result<PathBuf, CliError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError::input(format!("cannot create `{}`: {e}", dir.display())))?;
    }
    let text = format!(
        "# Resolved stack config written by aerobat (every path absolute).\n{}",
        cfg.to_toml()
    );
    std::fs::write(path, text)
        .map_err(|e| CliError::input(format!("cannot write `{}`: {e}", path.display())))?;
    Ok(path.to_path_buf())
}

/// UTC date and time of now as `yyyymmdd-hhmmss` (file names).
pub fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // civil from days (Howard Hinnant's algorithm)
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

/// `aerobat launch`: starts the stack of `config` and supervises it until SIGINT/SIGTERM.
pub fn launch(config: &Path, prefix: Option<&str>) -> Result<(), CliError> {
    let cfg = read_config(config)?;
    let prefix = prefix
        .map(str::to_string)
        .unwrap_or_else(|| aerobat_bus::prefix_from_env_or(&cfg.stack.prefix));
    let loaded = check(cfg, config)?;
    let bus = aerobat_bus::Bus::new(aerobat_bus::BusConfig::new("supervisor").with_prefix(prefix.clone()))
        .map_err(|e| CliError::failure(e.to_string()))?;
    let _ = bus.cleanup_dead_nodes();
    let health = bus
        .subscriber::<aerobat_messages::ServiceHealth>()
        .map_err(|e| CliError::failure(e.to_string()))?;
    let truths = bus
        .polled_subscriber::<aerobat_messages::SimTruth>()
        .map_err(|e| CliError::failure(e.to_string()))?;
    // a restarted sim resumes the world from the newest truth (as under `fly`)
    let resume = std::env::temp_dir().join(format!("{prefix}sim-resume.json"));
    let mut last_truth = None;
    let lockstep =
        (loaded.config.stack.clock == aerobat_nodes::ClockMode::Lockstep).then_some(&loaded.config.lockstep);
    let mut sup = supervisor::Supervisor::new(config, &prefix, &loaded.config.supervisor, None)?
        .with_watchdog(lockstep);
    tracing::info!(prefix = %prefix, config = %config.display(), "launching the stack");
    sup.start_all(&bus, &health)?;
    tracing::info!("all services running; Ctrl-C stops the stack");
    while sup.wait(&bus, std::time::Duration::from_millis(20)) {
        let _ = health.drain(|h| sup.heard(h));
        let _ = truths.drain(|t| last_truth = Some(*t));
        sup.poll(&bus, &mut |name| {
            supervisor::sim_resume_env(name, last_truth.as_ref(), &resume)
        });
    }
    let _ = std::fs::remove_file(&resume);
    tracing::info!("stopping the stack");
    let killed = sup.stop_all();
    let _ = bus.cleanup_dead_nodes();
    if killed.is_empty() {
        Ok(())
    } else {
        Err(CliError::failure(format!("had to kill: {}", killed.join(", "))))
    }
}

/// Which stack: its config and prefix.
#[derive(Debug, clap::Args)]
pub struct StackArgs {
    /// Stack config.
    #[arg(long, value_name = "FILE", default_value = "config/stack.toml")]
    pub config: PathBuf,
    /// iceoryx2 prefix of the stack (default: `AEROBAT_PREFIX`, else the config's).
    #[arg(long)]
    pub prefix: Option<String>,
}

impl StackArgs {
    /// The prefix: `--prefix`, else `AEROBAT_PREFIX`, else the config's.
    pub fn prefix(&self) -> String {
        self.prefix.clone().unwrap_or_else(|| {
            let own = read_config(&self.config).map(|c| c.stack.prefix);
            aerobat_bus::prefix_from_env_or(&own.unwrap_or_else(|_| aerobat_bus::DEFAULT_PREFIX.into()))
        })
    }
}

/// Runs one service in this process.
pub fn service(name: &str, args: &aerobat_runtime::ServiceArgs) -> Result<(), CliError> {
    let r = match name {
        "sim" => aerobat_service_sim::run(args),
        "estimator" => aerobat_service_estimator::run(args),
        "planner" => aerobat_service_planner::run(args),
        "controller" => aerobat_service_controller::run(args),
        "bridge" => aerobat_service_bridge::run(args),
        "recorder" => aerobat_service_recorder::run(args),
        "gateway" => aerobat_service_gateway::run(args),
        _ => {
            return Err(CliError::input(format!(
                "`{name}` is not a service: {:?}",
                aerobat_nodes::SERVICES
            )))
        }
    };
    match r {
        // a standby released before the go: the stack stopped, nothing failed
        Ok(()) | Err(aerobat_runtime::RuntimeError::Released) => Ok(()),
        Err(e) => Err(CliError::failure(format!("{name}: {e}"))),
    }
}
