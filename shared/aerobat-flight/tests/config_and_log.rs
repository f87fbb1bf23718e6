//! Vehicle files (errors name the file and the field) and the log writers.

mod common;

use aerobat_flight::{simulate, ConfigError, Hover, SimOptions, VehicleConfig, CSV_HEADER};
use aerobat_math::Vec3;
use std::path::PathBuf;

fn shipped_text(name: &str) -> String {
    std::fs::read_to_string(format!(
        "{}/../../config/vehicles/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

/// Writes `text` to a fresh file in the temp dir and returns its path.
fn write_temp(tag: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aerobat-flight-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{tag}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn shipped_vehicle_files_load() {
    // GIVEN the two shipped files WHEN loaded THEN both validate and carry their values.
    let vp = common::variable_pitch();
    assert_eq!(vp.vehicle.name, "acl-variable-pitch");
    assert_eq!(vp.vehicle.actuator.f_min, -3.0);
    let fp = common::fixed_pitch();
    assert_eq!(fp.vehicle.actuator.f_min, 0.15);
    assert!(fp.control.position.free_fall_force > 0.0);
}

#[test]
fn bad_values_name_the_file_and_the_field() {
    // GIVEN a copy of the shipped file with one value broken WHEN loaded THEN the error
    // message holds the file's path and the field as written in the file.
    let text = shipped_text("acl-variable-pitch");
    let cases = [
        (
            "mass",
            text.replace("mass = 0.58", "mass = -0.58"),
            "vehicle.mass",
        ),
        (
            "fmin",
            text.replace("f_min = -3.0", "f_min = 4.0"),
            "vehicle.actuator.f_min",
        ),
        (
            "kp",
            text.replace("kp = [16.0, 16.0, 16.0]", "kp = [16.0, 16.0, 0.0]"),
            "control.position.kp[2]",
        ),
        (
            "kd",
            text.replace("kd = [0.20, 0.20, 0.15]", "kd = [0.20, -0.20, 0.15]"),
            "control.attitude.kd[1]",
        ),
    ];
    for (tag, bad, field) in cases {
        assert_ne!(bad, text, "{tag}: the replacement must hit");
        let path = write_temp(tag, &bad);
        let e = VehicleConfig::load(&path).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { field: f, .. } if f == field),
            "{e:?}"
        );
        let msg = e.to_string();
        assert!(
            msg.contains(&path.display().to_string()) && msg.contains(field),
            "{msg}"
        );
    }
}

#[test]
fn syntax_and_schema_errors_name_the_file_key_and_line() {
    // GIVEN a file with an unknown key, one with a wrong type and one with broken syntax
    // WHEN loaded THEN the message holds the path, the key and the line number.
    let text = shipped_text("acl-fixed-pitch");
    let line_of = |t: &str, needle: &str| t.lines().position(|l| l.starts_with(needle)).unwrap() + 1;
    let unknown = text.replace("arm = 0.175", "arms = 0.175");
    let wrong_type = text.replace("free_fall_force = 0.3", "free_fall_force = \"low\"");
    let syntax = text.replace("gravity = 9.81", "gravity = = 9.81");
    for (tag, bad, key, needle) in [
        ("unknown", unknown, "arms", "arms"),
        ("type", wrong_type, "free_fall_force", "free_fall_force"),
        ("syntax", syntax, "", "gravity"),
    ] {
        let path = write_temp(tag, &bad);
        let e = VehicleConfig::load(&path).unwrap_err();
        assert!(matches!(e, ConfigError::Parse { .. }), "{e:?}");
        let msg = e.to_string();
        let line = line_of(&bad, needle);
        assert!(
            msg.contains(&path.display().to_string()) && msg.contains(key),
            "{msg}"
        );
        assert!(msg.contains(&format!("line {line}")), "line {line}: {msg}");
    }
    // and a missing file names its path
    let missing = std::env::temp_dir().join("aerobat-no-such-vehicle.toml");
    let e = VehicleConfig::load(&missing).unwrap_err();
    assert!(matches!(e, ConfigError::Io { .. }) && e.to_string().contains("aerobat-no-such-vehicle.toml"));
}

#[test]
fn csv_and_json_hold_every_row_with_units() {
    // GIVEN a 0.5 s hover logged every 10th tick WHEN written as CSV and JSON THEN the
    // CSV has the header with units and 1 + 1500/10 + 1 lines of 46 columns, and the
    // JSON parses back with the same rows and the summary.
    let cfg = common::variable_pitch();
    let log = simulate(
        &cfg,
        &Hover::new(Vec3::new(0.0, 0.0, 1.0), 0.0, 1.0, 0.5),
        &SimOptions {
            log_decimation: 10,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(log.rows.len(), 151, "ticks 0, 10, ..., 1500");
    let mut csv = Vec::new();
    log.write_csv(&mut csv).unwrap();
    let csv = String::from_utf8(csv).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], CSV_HEADER);
    assert!(
        CSV_HEADER.contains("t_s") && CSV_HEADER.contains("f_total_N") && CSV_HEADER.contains("pred_f4_N")
    );
    let cols = CSV_HEADER.split(',').count();
    assert_eq!(cols, 46);
    assert_eq!(lines.len(), 152);
    assert!(lines[1..]
        .iter()
        .all(|l| l.split(',').count() == cols && l.split(',').all(|x| x.parse::<f64>().is_ok())));
    assert_eq!(lines[2].split(',').next().unwrap().parse::<f64>().unwrap(), 0.01);
    let mut json = Vec::new();
    log.write_json(&mut json).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&json).unwrap();
    assert_eq!(v["rows"].as_array().unwrap().len(), 151);
    assert_eq!(v["vehicle"], "acl-variable-pitch");
    assert_eq!(v["summary"]["failsafe_count"], 0);
    assert_eq!(v["rows"][3]["motor_cmd"].as_array().unwrap().len(), 4);
    // to files too
    let dir = std::env::temp_dir().join(format!("aerobat-flight-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    log.save_csv(dir.join("f.csv")).unwrap();
    log.save_json(dir.join("f.json")).unwrap();
    assert_eq!(std::fs::read_to_string(dir.join("f.csv")).unwrap(), csv);
}

#[test]
fn invalid_options_and_references_are_refused() {
    let cfg = common::variable_pitch();
    let h = Hover::new(Vec3::zeros(), 0.0, 1.0, 1.0);
    for o in [
        SimOptions {
            log_decimation: 0,
            ..Default::default()
        },
        SimOptions {
            settle_time: -1.0,
            ..Default::default()
        },
        SimOptions {
            plant_max_step: 2e-3,
            ..Default::default()
        },
    ] {
        assert!(simulate(&cfg, &h, &o).is_err());
    }
    let bad = Hover::new(Vec3::zeros(), 0.0, 1.0, f64::NAN);
    assert!(simulate(&cfg, &bad, &SimOptions::default())
        .unwrap_err()
        .to_string()
        .contains("duration"));
    let bad = Hover::new(Vec3::zeros(), 0.0, 0.5, 1.0);
    assert!(simulate(&cfg, &bad, &SimOptions::default()).is_err());
}
