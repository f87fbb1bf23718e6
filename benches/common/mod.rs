//! Helpers shared by the whole-stack benches (`benches/stack.rs`, `benches/mavlink.rs`).

use std::path::Path;

/// The shipped `config/stack.toml` changed by `edit`, its paths made absolute, written
/// to `dir/NAME.toml`; returns that path.
pub fn shipped_config_with(
    dir: &Path,
    name: &str,
    edit: impl FnOnce(&mut aerobat_nodes::StackConfig),
) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("config/stack.toml")).unwrap();
    let mut cfg = aerobat_nodes::StackConfig::parse(&text, "config/stack.toml").unwrap();
    cfg.resolve_paths(&root.join("config"));
    edit(&mut cfg);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, cfg.to_toml()).unwrap();
    path.display().to_string()
}
