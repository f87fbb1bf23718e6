//! The software version and host a recording names (see `aerobat_recording::Embedded`).

/// The stack's version: the crate version, and the git commit when it was built from a
/// checkout (found by `build.rs`; empty when git or the checkout was missing).
pub fn software_version() -> (&'static str, &'static str) {
    (env!("CARGO_PKG_VERSION"), env!("AEROBAT_GIT_COMMIT"))
}

/// `0.1.0 (git 0123abcd...)`, or `0.1.0 (not built from a git checkout)`.
pub fn version_line() -> String {
    match software_version() {
        (v, "") => format!("{v} (not built from a git checkout)"),
        (v, c) => format!("{v} (git {c})"),
    }
}

/// This machine's host name (the kernel's), `unknown` when it cannot be read.
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// Nanoseconds since the Unix epoch, now (wall clock: only for naming when a file was made).
pub fn unix_time_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
