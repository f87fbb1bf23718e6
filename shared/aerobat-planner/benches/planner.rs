//! Closed-form solve (Sec. IV), all four axes, at 1 .. 100 000 segments.
//! Run: `cargo bench -p aerobat-planner --bench planner`.

use aerobat_planner::{PathSpec, Waypoint};
use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

fn problem(nseg: usize) -> (PathSpec, Vec<f64>) {
    let wps: Vec<Waypoint> = (0..=nseg)
        .map(|i| {
            let a = i as f64 * 0.7;
            Waypoint {
                position: [a.cos() * 2.0, a.sin() * 2.0, 1.0 + 0.3 * (0.5 * a).sin()],
                yaw_deg: Some(10.0 * i as f64),
                ..Default::default()
            }
        })
        .collect();
    let spec = PathSpec::from_waypoints(&wps, 9.81).expect("valid waypoints");
    let times = (0..nseg).map(|i| 0.5 + 0.1 * (i % 5) as f64).collect();
    (spec, times)
}

fn closed_form(c: &mut Criterion) {
    let mut g = c.benchmark_group("closed_form_solve");
    g.sample_size(10);
    for n in [1usize, 10, 100, 1000, 10_000, 100_000] {
        let (spec, times) = problem(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| spec.solve(black_box(&times)).expect("solves"))
        });
    }
    g.finish();
}

criterion_group!(benches, closed_form);
criterion_main!(benches);
