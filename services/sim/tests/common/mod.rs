//! Helpers shared by the sim service's integration tests.

use std::path::{Path, PathBuf};

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The shipped stack config in real time, without a start mission, on the default
/// vehicle, recording into `dir`, with `sim.hil = hil` and `sim.<port_key> = port`;
/// written into `dir`.
pub fn hil_config(dir: &Path, hil: &str, port_key: &str, port: u16) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/stack.toml")).unwrap();
    let mut v: toml::Value = toml::from_str(&text).unwrap();
    let stack = v["stack"].as_table_mut().unwrap();
    stack.insert("clock".into(), "realtime".into());
    stack.remove("mission");
    let vehicle = root().join("config/vehicles/acl-variable-pitch.toml");
    stack.insert("vehicle".into(), vehicle.display().to_string().into());
    stack.insert("recordings".into(), dir.display().to_string().into());
    let sim = v["sim"].as_table_mut().unwrap();
    sim.insert("hil".into(), hil.into());
    sim.insert(port_key.into(), i64::from(port).into());
    let path = dir.join("stack.toml");
    std::fs::write(&path, toml::to_string(&v).unwrap()).unwrap();
    path
}

/// `s` without ANSI colour sequences (`ESC [ ... m`).
pub fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d == 'm' {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}
