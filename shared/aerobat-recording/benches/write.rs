//! Write throughput of the recorder: 72-byte IMU-like messages at a simulated 1 kHz, with the
//! 1 s timed flush, zstd and uncompressed chunks, to a file in the temp directory. Each sample
//! creates a recorder, records its messages and finishes the file, so the time includes
//! compression, flushes and the summary.
//!
//! `cargo bench -p aerobat-recording --bench write`
//!
//! Measured on the project's 2-core machine with other builds running (upper bounds):
//! zstd 1.02 us per message (about 0.98 M messages/s), uncompressed 0.42 us (2.4 M/s). The
//! whole stack publishes a few thousand messages per second.

use std::time::{Duration, Instant};

use aerobat_recording::{Compression, Recorder, RecorderOptions};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

const SCHEMA: &str =
    "uint64 stamp_ns\nuint64 seq\nfloat64[3] gyro\nfloat64[3] accel\nfloat32 temperature\nuint32 status\n";

fn payload(i: u64) -> [u8; 72] {
    let mut p = [0u8; 72];
    let t = i as f64 * 1e-3;
    p[0..8].copy_from_slice(&(i * 1_000_000).to_le_bytes());
    p[8..16].copy_from_slice(&i.to_le_bytes());
    for k in 0..6 {
        let v = (t * (k + 1) as f64).sin() * 0.1 + if k == 5 { -9.81 } else { 0.0 };
        p[16 + 8 * k..24 + 8 * k].copy_from_slice(&v.to_le_bytes());
    }
    p[64..68].copy_from_slice(&25.0f32.to_le_bytes());
    p
}

fn write(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let payloads: Vec<[u8; 72]> = (0..4096).map(payload).collect();
    let mut group = c.benchmark_group("record_72B");
    group.throughput(Throughput::Elements(1));
    for (name, compression) in [("zstd", Compression::Zstd), ("none", Compression::None)] {
        let path = dir.path().join(format!("bench-{name}.mcap"));
        group.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let options = RecorderOptions {
                    compression,
                    ..RecorderOptions::default()
                };
                let start = Instant::now();
                let mut recorder = Recorder::create(&path, options).unwrap();
                let imu = recorder.add_topic("/imu", "b/msg/Imu", SCHEMA, "cdr").unwrap();
                for i in 0..iters {
                    let t = i * 1_000_000;
                    let p = &payloads[(i % 4096) as usize];
                    recorder.record(imu, i, t, t, p).unwrap();
                    recorder.maybe_flush(t).unwrap();
                }
                recorder.finish().unwrap();
                start.elapsed()
            });
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(4));
    targets = write
}
criterion_main!(benches);
