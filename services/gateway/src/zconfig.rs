//! The Zenoh config of `[gateway]`: the file it names (endpoints, TLS, user/password,
//! access control), else Zenoh's defaults with multicast scouting off; then `mode`,
//! `listen` and `connect` when given.

use aerobat_nodes::config::GatewayConfig;
use std::path::Path;

/// The Zenoh config for `cfg`; the error names the file or the key.
pub fn zenoh_config(cfg: &GatewayConfig) -> Result<zenoh::Config, String> {
    let mut z = if cfg.zenoh_config.as_os_str().is_empty() {
        let mut z = zenoh::Config::default();
        // discovery by multicast would announce the vehicle to the whole LAN: peers are
        // named by their endpoints instead
        insert(&mut z, "scouting/multicast/enabled", "false")?;
        insert(&mut z, "mode", &json_string(&cfg.mode))?;
        z
    } else {
        from_file(&cfg.zenoh_config)?
    };
    endpoints(&mut z, "listen/endpoints", &cfg.listen)?;
    endpoints(&mut z, "connect/endpoints", &cfg.connect)?;
    Ok(z)
}

/// A client config for the remote command line: `file` when given (credentials, TLS),
/// else client mode with scouting off; then `connect`.
pub fn client_config(file: Option<&Path>, connect: &str) -> Result<zenoh::Config, String> {
    let mut z = match file {
        Some(f) => from_file(f)?,
        None => {
            let mut z = zenoh::Config::default();
            insert(&mut z, "scouting/multicast/enabled", "false")?;
            insert(&mut z, "mode", "\"client\"")?;
            z
        }
    };
    endpoints(&mut z, "connect/endpoints", &[connect.to_string()])?;
    Ok(z)
}

fn from_file(path: &Path) -> Result<zenoh::Config, String> {
    zenoh::Config::from_file(path).map_err(|e| format!("Zenoh config `{}`: {e}", path.display()))
}

fn endpoints(z: &mut zenoh::Config, key: &str, list: &[String]) -> Result<(), String> {
    if list.is_empty() {
        return Ok(());
    }
    let items: Vec<String> = list.iter().map(|e| json_string(e)).collect();
    insert(z, key, &format!("[{}]", items.join(",")))
}

fn insert(z: &mut zenoh::Config, key: &str, value: &str) -> Result<(), String> {
    z.insert_json5(key, value)
        .map_err(|e| format!("Zenoh config `{key}` = {value}: {e}"))
}

/// `s` as a JSON string literal.
fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}
