//! One outer-loop (position) update and one inner-loop (attitude) update, on the
//! reference vehicle of `config/vehicles/acl-variable-pitch.toml` in a tilted, yawed,
//! moving state (so every branch of the normal path runs). Target: <= 1 us each.

use aerobat_control::{AttitudeCommand, InnerLoop, OuterLoop, StateEstimate};
#[path = "../tests/common/mod.rs"]
mod common;

use aerobat_math::{FlatOutput, Quat, Vec3};
use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn steps(c: &mut Criterion) {
    let (v, g) = common::shipped(false);
    let mut outer = OuterLoop::new(&v, &g.position).unwrap();
    let mut inner = InnerLoop::new(&v, &g.attitude).unwrap();
    let est = StateEstimate {
        pos: Vec3::new(0.01, -0.02, 1.0),
        vel: Vec3::new(0.9, 0.1, 0.05),
        q: Quat::from_euler(0.1, -0.2, 0.5),
        omega: Vec3::new(0.3, -0.2, 0.1),
    };
    let mut r = FlatOutput::hover(Vec3::new(0.0, 0.0, 1.0), 0.5);
    r.vel = Vec3::new(1.0, 0.0, 0.0);
    r.acc = Vec3::new(0.0, 1.0, 0.2);
    r.jerk = Vec3::new(-1.0, 0.0, 0.0);
    r.yaw_rate = 0.2;
    outer.update(&est, &r, 0.01).unwrap();
    c.bench_function("outer_loop_update", |b| {
        b.iter(|| {
            outer
                .update(black_box(&est), black_box(&r), black_box(0.01))
                .unwrap()
        })
    });
    let cmd: AttitudeCommand = outer.update(&est, &r, 0.01).unwrap();
    c.bench_function("inner_loop_update", |b| {
        b.iter(|| {
            inner
                .update(black_box(&cmd), black_box(&est.q), black_box(&est.omega))
                .unwrap()
        })
    });
}

criterion_group!(benches, steps);
criterion_main!(benches);
