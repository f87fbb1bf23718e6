//! Sec. IV.A minimum time on the paper vehicle (MIT ACL quadrotor, vehicle.md).
//! Run: `cargo bench -p aerobat-planner --bench mintime`.
//!
//! * `climb_1m/*`: the Fig. 5 climb, hover to hover 1 m up through two interior waypoints
//!   (1/3 m and 2/3 m, free arrival times), and the single-segment climb;
//! * `mission_10wp_3d/*`: a 10-waypoint 3-D loop (9 segments, heights 1 to 2 m);
//! * `mintime_segments/N`: time against segment count, `N` segments of a 3-D spiral
//!   (waypoints 0.7 rad apart on a 2 m circle, heights 1 +- 0.3 m), variable pitch.
//!
//! Targets on the 2-core machine: the climb (variable pitch) within 5 ms; issue 11 item
//! 5: the 10-waypoint mission within 5 ms and 500 waypoints within 2 s (not met, README
//! Benchmarks). Counts beyond 19 segments take seconds per plan: the table of wall time
//! against segment count comes from `examples/mintime_scaling.rs`, one plan per count.

use aerobat_model::{ActuatorKind, ActuatorParams, VehicleParams};
use aerobat_planner::{minimum_time, MinTimeOptions, PathSpec, Waypoint};
use criterion::{black_box, criterion_group, criterion_main, Criterion};

/// The ACL quadrotor of vehicle.md (as in config/vehicles/*.toml).
fn vehicle(variable_pitch: bool) -> VehicleParams {
    let actuator = if variable_pitch {
        ActuatorParams {
            f_min: -3.0,
            f_max: 3.0,
            kind: ActuatorKind::VariablePitch {
                rate_limit: 85.0,
                lag: 0.015,
            },
        }
    } else {
        ActuatorParams {
            f_min: 0.15,
            f_max: 3.0,
            kind: ActuatorKind::FixedPitch { time_constant: 0.08 },
        }
    };
    VehicleParams {
        name: "acl".into(),
        mass: 0.58,
        inertia: [0.006, 0.006, 0.011],
        arm: 0.175,
        yaw_coefficient: 0.010,
        gravity: 9.81,
        actuator,
    }
}

fn spec(points: &[[f64; 3]]) -> PathSpec {
    let w: Vec<Waypoint> = points
        .iter()
        .map(|p| Waypoint {
            position: *p,
            ..Default::default()
        })
        .collect();
    PathSpec::from_waypoints(&w, 9.81).expect("valid waypoints")
}

/// The 10-waypoint 3-D mission.
pub const MISSION: [[f64; 3]; 10] = [
    [0.0, 0.0, 1.0],
    [1.0, 0.5, 1.5],
    [2.0, -0.5, 1.2],
    [2.5, 1.0, 2.0],
    [1.0, 2.0, 1.0],
    [0.0, 1.0, 1.5],
    [-1.0, 0.0, 1.0],
    [-1.5, -1.0, 2.0],
    [0.0, -1.5, 1.5],
    [0.5, 0.0, 1.0],
];

fn bench(c: &mut Criterion) {
    let fig5 = spec(&[
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0 / 3.0],
        [0.0, 0.0, 2.0 / 3.0],
        [0.0, 0.0, 1.0],
    ]);
    let single = spec(&[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]);
    let mission = spec(&MISSION);
    let o = MinTimeOptions::default();
    let mut g = c.benchmark_group("climb_1m");
    for (name, vp) in [("fig5_variable_pitch", true), ("fig5_fixed_pitch", false)] {
        let v = vehicle(vp);
        g.bench_function(name, |b| {
            b.iter(|| minimum_time(black_box(&fig5), &v, &o).expect("feasible"))
        });
    }
    let v = vehicle(true);
    g.bench_function("single_segment_variable_pitch", |b| {
        b.iter(|| minimum_time(black_box(&single), &v, &o).expect("feasible"))
    });
    g.finish();
    let mut g = c.benchmark_group("mission_10wp_3d");
    g.sample_size(20);
    for (name, vp) in [("variable_pitch", true), ("fixed_pitch", false)] {
        let v = vehicle(vp);
        g.bench_function(name, |b| {
            b.iter(|| minimum_time(black_box(&mission), &v, &o).expect("feasible"))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("mintime_segments");
    g.sample_size(10);
    let v = vehicle(true);
    for n in [3usize, 9, 19] {
        let pts: Vec<[f64; 3]> = (0..=n)
            .map(|i| {
                let a = i as f64 * 0.7;
                [2.0 * a.cos(), 2.0 * a.sin(), 1.0 + 0.3 * (0.5 * a).sin()]
            })
            .collect();
        let sp = spec(&pts);
        g.bench_function(format!("{n}"), |b| {
            b.iter(|| minimum_time(black_box(&sp), &v, &o).expect("feasible"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
