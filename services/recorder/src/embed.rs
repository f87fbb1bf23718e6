//! What the recorder embeds in every recording before its first message: the resolved
//! stack config, the vehicle and mission files it names, the software version and the
//! host (`aerobat_recording::Embedded`), so that the file replays with nothing beside it.

use aerobat_nodes::LoadedStack;
use aerobat_recording::Embedded;
use std::collections::BTreeMap;
use std::path::Path;

/// The embedded copies for a stack as the services loaded it. A file named by the config
/// that cannot be read now (it was read at start) is left out with a warning.
pub fn of_stack(stack: &LoadedStack) -> Embedded {
    let read = |what: &str, path: &Path| match std::fs::read_to_string(path) {
        Ok(text) => Some(text),
        Err(e) => {
            tracing::warn!(path = %path.display(), "the recording will not embed the {what}: {e}");
            None
        }
    };
    let cfg = &stack.config;
    let mut meta = version_entries();
    meta.insert("stack_config_file".into(), stack.path.display().to_string());
    meta.insert("vehicle_file".into(), cfg.stack.vehicle.display().to_string());
    if let Some(m) = &cfg.stack.mission {
        meta.insert("mission_file".into(), m.display().to_string());
    }
    meta.insert("vehicle".into(), stack.vehicle.vehicle.name.clone());
    meta.insert("clock".into(), format!("{:?}", cfg.stack.clock).to_lowercase());
    Embedded {
        stack_config: Some(cfg.to_toml()),
        vehicle: read("vehicle file", &cfg.stack.vehicle),
        mission: cfg.stack.mission.as_deref().and_then(|m| read("mission file", m)),
        metadata: meta,
    }
}

/// The version and host entries of the `aerobat` metadata record (also written by
/// `aerobat references --embed`, which names itself as the embedder).
pub fn version_entries() -> BTreeMap<String, String> {
    let (version, commit) = aerobat_runtime::version::software_version();
    let mut meta = BTreeMap::new();
    meta.insert("software".into(), "aerobat".into());
    meta.insert("version".into(), version.into());
    meta.insert("git_commit".into(), commit.into());
    meta.insert("host".into(), aerobat_runtime::version::host_name());
    meta.insert(
        "recorded_at_unix_ns".into(),
        aerobat_runtime::version::unix_time_ns().to_string(),
    );
    meta
}
