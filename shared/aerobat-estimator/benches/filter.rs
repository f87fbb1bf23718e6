//! One 1 kHz prediction and one motion-capture update (with and without re-propagating
//! a 10 ms latency), on a filter warmed up in hover with the conservative sensors.
//!
//! `cargo bench -p aerobat-estimator --bench filter`. Measured on the shared 2-core
//! development machine (criterion median): predict 2.1 us, update_mocap with 10 ms
//! latency 32 us, update_mocap without latency 7.9 us.

use aerobat_estimator::{Estimator, EstimatorParams};
use aerobat_math::{Quat, Vec3};
use aerobat_sensors::{Imu, ImuParams, MocapParams, MocapSample, MotionCapture};
use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};

const DT: f64 = 1e-3;

/// A filter that has run 1 s of tilted, rotating flight at 1 kHz with 100 Hz frames
/// delivered 10 ms late; returns it with its IMU and the time of the next step.
fn warmed() -> (Estimator, Imu, f64) {
    let imu_p = ImuParams::conservative();
    let mocap_p = MocapParams::conservative();
    let mut imu = Imu::new(imu_p.clone(), 1).unwrap();
    let mut mocap = MotionCapture::new(mocap_p.clone(), 2).unwrap();
    let mut est = Estimator::new(EstimatorParams::matched(&imu_p, &mocap_p)).unwrap();
    let omega = Vec3::new(0.3, -0.2, 0.1);
    let q0 = Quat::from_euler(0.2, -0.1, 0.5);
    for k in 0..1000 {
        let t = k as f64 * DT;
        let q = q0.integrate(&omega, t);
        let f = q.inertial_to_body(&Vec3::new(0.0, 0.0, 9.81));
        est.predict(&imu.measure(t, &omega, &f), DT).unwrap();
        mocap.observe(t, &Vec3::new(0.0, 0.0, 1.0), &q);
        while let Some(m) = mocap.poll(t) {
            est.update_mocap(&m).unwrap();
        }
    }
    (est, imu, 1.0)
}

fn filter(c: &mut Criterion) {
    let (est, imu, t0) = warmed();
    let sample = imu
        .clone()
        .measure(t0, &Vec3::new(0.3, -0.2, 0.1), &Vec3::new(0.0, 0.0, 9.81));

    let mut e = est.clone();
    let mut s = sample;
    c.bench_function("predict (1 kHz step, 15-state covariance)", |b| {
        b.iter(|| {
            s.t += DT;
            e.predict(black_box(&s), DT).unwrap();
        })
    });

    let frame = |t: f64| MocapSample {
        t,
        pos: est.nominal().pos,
        q: est.nominal().q,
    };
    let now = est.time().unwrap();
    c.bench_function(
        "update_mocap, 10 ms latency (fuse + re-propagate 10 steps)",
        |b| {
            b.iter_batched(
                || est.clone(),
                |mut e| e.update_mocap(black_box(&frame(now - 0.010))).unwrap(),
                BatchSize::LargeInput,
            )
        },
    );
    c.bench_function("update_mocap, no latency (fuse only)", |b| {
        b.iter_batched(
            || est.clone(),
            |mut e| e.update_mocap(black_box(&frame(now))).unwrap(),
            BatchSize::LargeInput,
        )
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(3));
    targets = filter
}
criterion_main!(benches);
