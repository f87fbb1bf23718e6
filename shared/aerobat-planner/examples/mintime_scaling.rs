//! Minimum-time wall time against segment count (issue 11 item 5's table), for counts
//! beyond what `benches/mintime.rs` can repeat: one plan per count, the spiral of the
//! `mintime_segments` bench (waypoints 0.7 rad apart on a 2 m circle, heights 1 +- 0.3 m),
//! variable-pitch ACL quadrotor of `config/vehicles`, default options (continuous check).
//!
//! Run: `cargo run --release -p aerobat-planner --example mintime_scaling -- 10 20 50`
//! (segment counts; each line: wall time, iterations, closed-form solves, total time).

use aerobat_model::VehicleParams;
use aerobat_planner::{minimum_time, MinTimeOptions, PathSpec, Waypoint};

/// The shipped variable-pitch ACL quadrotor (`config/vehicles/acl-variable-pitch.toml`,
/// the values of the benches' literal).
fn vehicle() -> Result<VehicleParams, String> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/vehicles/acl-variable-pitch.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let doc: toml::Value = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    doc.get("vehicle")
        .cloned()
        .ok_or_else(|| format!("{}: no [vehicle] table", path.display()))?
        .try_into()
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// `n` segments of the bench's spiral.
fn spiral(n: usize) -> PathSpec {
    let w: Vec<Waypoint> = (0..=n)
        .map(|i| {
            let a = i as f64 * 0.7;
            Waypoint {
                position: [2.0 * a.cos(), 2.0 * a.sin(), 1.0 + 0.3 * (0.5 * a).sin()],
                ..Default::default()
            }
        })
        .collect();
    PathSpec::from_waypoints(&w, 9.81).expect("valid waypoints")
}

fn main() {
    let counts: Vec<usize> = std::env::args().skip(1).filter_map(|s| s.parse().ok()).collect();
    if counts.is_empty() {
        eprintln!("usage: mintime_scaling SEGMENTS...");
        std::process::exit(2);
    }
    let v = match vehicle() {
        Ok(v) => v,
        Err(e) => {
            eprintln!("mintime_scaling: {e}");
            std::process::exit(1);
        }
    };
    let o = MinTimeOptions::default();
    for n in counts {
        let spec = spiral(n);
        // wall time of a benchmark tool, not of an algorithm: the planner itself takes no
        // time from the clock
        let t0 = std::time::Instant::now();
        let r = minimum_time(&spec, &v, &o);
        let wall = t0.elapsed().as_secs_f64();
        match r {
            Ok(s) => println!(
                "{n} segments: {:.3} s wall, {} iterations, {} closed-form solves, total time {:.4} s (start {:.4} s)",
                wall, s.iterations, s.evaluations, s.total_time, s.initial_total_time
            ),
            Err(e) => println!("{n} segments: {wall:.3} s wall, error: {e}"),
        }
    }
}
