//! Shared by the bridge's tests against pymavlink (an independent MAVLink implementation).

use std::process::Command;

/// pymavlink present? In CI it must be (`.ci/run` installs it); elsewhere the test skips.
pub fn have_pymavlink() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import pymavlink"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must have python3 with pymavlink"
        );
        eprintln!("skipped: python3 with pymavlink is not installed");
    }
    ok
}
