//! `aerobat references --embed`: makes the existing reference recordings self-contained
//! without flying them again. Each `NAME.mcap` is rewritten with the stack config of its
//! side-car `NAME.mcap.stack.toml` and the vehicle and mission files that config names
//! embedded (`aerobat_recording::embed`: every message, schema, sequence number and time
//! unchanged, checked by reading the file back), then replayed from the embedded copies
//! alone (every service, bit for bit) before it replaces the original.

use crate::error::CliError;
use crate::stack::fly;
use aerobat_nodes::StackConfig;
use aerobat_recording::{Embedded, RecorderOptions};
use std::path::Path;

/// The options the reference files are packed with (as `--remake` writes them).
pub fn reference_options() -> RecorderOptions {
    RecorderOptions {
        compression_level: 19,
        message_indexes: false,
        ..RecorderOptions::default()
    }
}

/// What `--embed` writes for reference `rec_path`: the side-car's config (as it stands,
/// paths relative to the recordings folder), the files it names, and the version of the
/// tool that embedded them (the flight itself was recorded before copies were embedded).
pub fn side_car_copies(rec_path: &Path) -> Result<Embedded, CliError> {
    let side = fly::with_suffix(rec_path, ".stack.toml");
    let text = std::fs::read_to_string(&side)
        .map_err(|e| CliError::input(format!("`{}`: cannot read it: {e}", side.display())))?;
    let loaded = StackConfig::load(&side).map_err(|e| CliError::input(e.to_string()))?;
    let read = |p: &Path| {
        std::fs::read_to_string(p)
            .map_err(|e| CliError::input(format!("`{}`: cannot read it: {e}", p.display())))
    };
    let cfg = &loaded.config;
    let mut meta = aerobat_service_recorder::embed::version_entries();
    meta.remove("recorded_at_unix_ns");
    meta.insert(
        "embedded_by".into(),
        format!(
            "aerobat references --embed, after the flight, from {}",
            side.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        ),
    );
    meta.insert("vehicle".into(), loaded.vehicle.vehicle.name.clone());
    meta.insert("clock".into(), format!("{:?}", cfg.stack.clock).to_lowercase());
    let parsed = StackConfig::parse(&text, &side).map_err(|e| CliError::input(e.to_string()))?;
    meta.insert("vehicle_file".into(), parsed.stack.vehicle.display().to_string());
    if let Some(m) = &parsed.stack.mission {
        meta.insert("mission_file".into(), m.display().to_string());
    }
    Ok(Embedded {
        stack_config: Some(parsed.to_toml()),
        vehicle: Some(read(&cfg.stack.vehicle)?),
        mission: cfg.stack.mission.as_deref().map(read).transpose()?,
        metadata: meta,
    })
}

/// Embeds the side-car copies into reference `name` of `dir` and checks the result; one
/// line saying what was done.
pub fn embed(dir: &Path, name: &str) -> Result<String, CliError> {
    let rec_path = dir.join(format!("{name}.mcap"));
    let rec = crate::stack::replay::open(&rec_path)?;
    let copies = side_car_copies(&rec_path)?;
    let had = rec.embedded();
    if (&had.stack_config, &had.vehicle, &had.mission)
        == (&copies.stack_config, &copies.vehicle, &copies.mission)
    {
        return Ok(format!(
            "{name}: already embeds its config, vehicle and mission\n"
        ));
    }
    let (meta, files) = copies.records(aerobat_runtime::version::unix_time_ns());
    let part = fly::with_suffix(&rec_path, ".part");
    aerobat_recording::embed(&rec, &part, reference_options(), &[meta], &files)
        .map_err(|e| CliError::failure(e.to_string()))?;
    let before = std::fs::metadata(&rec_path).map(|m| m.len()).unwrap_or(0);
    let after = std::fs::metadata(&part).map(|m| m.len()).unwrap_or(0);
    let checked = super::references::check_file(&part, name, true);
    if let Err(e) = checked {
        let _ = std::fs::remove_file(&part);
        return Err(e);
    }
    std::fs::rename(&part, &rec_path)
        .map_err(|e| CliError::failure(format!("`{}`: {e}", rec_path.display())))?;
    Ok(format!(
        "{name}: embedded its config, vehicle and mission ({before} -> {after} bytes); replayed from them alone: {}",
        checked.unwrap_or_default().trim_start_matches(&format!("{name}: "))
    ))
}
