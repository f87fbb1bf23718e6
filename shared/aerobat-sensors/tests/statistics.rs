//! Statistical checks of the noise models: per-sample standard deviations from densities,
//! bias random walks whose variance grows linearly in time, motion-capture timing, noise
//! and dropouts, and determinism.

use aerobat_math::{Quat, Vec3};
use aerobat_sensors::{Imu, ImuParams, MocapParams, MotionCapture};

/// Sample mean and standard deviation of `x`.
fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, v.sqrt())
}

/// IMU with only white noise (no biases, no walks, no vibration).
fn white_only(rate_hz: f64) -> ImuParams {
    ImuParams {
        rate_hz,
        gyro_bias_random_walk: 0.0,
        gyro_turn_on_bias: 0.0,
        accel_bias_random_walk: 0.0,
        ..ImuParams::default()
    }
}

/// All three axes of `n` samples of (gyro - truth, accel - truth).
fn white_errors(p: ImuParams, n: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut imu = Imu::new(p.clone(), seed).unwrap();
    let w = Vec3::new(0.3, -1.0, 2.0);
    let f = Vec3::new(0.0, 0.0, 9.81);
    let (mut g, mut a) = (Vec::with_capacity(3 * n), Vec::with_capacity(3 * n));
    for k in 0..n {
        let s = imu.measure(k as f64 * p.period(), &w, &f);
        g.extend((s.gyro - w).iter());
        a.extend((s.accel - f).iter());
    }
    (g, a)
}

#[test]
fn white_noise_std_is_density_times_sqrt_rate() {
    // GIVEN the vehicle.md densities (gyro 5e-4 rad/s/sqrt(Hz), accel 4e-3 m/s^2/sqrt(Hz))
    // WHEN 3 x 60000 samples are taken at 1 kHz and at 250 Hz
    // THEN the sample standard deviation is density * sqrt(rate) within 2 % (the sampling
    // error of the estimate is about 0.2 %), and the mean is zero within 4 standard errors.
    for rate in [1000.0, 250.0] {
        let p = white_only(rate);
        let (g, a) = white_errors(p.clone(), 60_000, 11);
        let (gm, gs) = mean_std(&g);
        let (am, as_) = mean_std(&a);
        let g_expect = 5e-4 * rate.sqrt();
        let a_expect = 4e-3 * rate.sqrt();
        assert!(
            (gs / g_expect - 1.0).abs() < 0.02,
            "rate {rate}: gyro std {gs} vs {g_expect}"
        );
        assert!(
            (as_ / a_expect - 1.0).abs() < 0.02,
            "rate {rate}: accel std {as_} vs {a_expect}"
        );
        let n = g.len() as f64;
        assert!(gm.abs() < 4.0 * g_expect / n.sqrt(), "gyro mean {gm}");
        assert!(am.abs() < 4.0 * a_expect / n.sqrt(), "accel mean {am}");
        assert!((p.gyro_sample_sigma() - g_expect).abs() < 1e-15);
    }
}

#[test]
fn vibration_adds_in_quadrature() {
    // GIVEN 10 deg/s RMS vibration on top of the white noise WHEN sampled at 1 kHz
    // THEN the gyro error std is sqrt(sigma_white^2 + sigma_vib^2) within 2 %, and
    // gyro_effective_density reproduces it as a density.
    let p = ImuParams {
        gyro_vibration_rms: 10f64.to_radians(),
        ..white_only(1000.0)
    };
    let (g, _) = white_errors(p.clone(), 40_000, 5);
    let (_, s) = mean_std(&g);
    let expect = (p.gyro_sample_sigma().powi(2) + p.gyro_vibration_rms.powi(2)).sqrt();
    assert!((s / expect - 1.0).abs() < 0.02, "{s} vs {expect}");
    assert!((p.gyro_effective_density() * p.rate_hz.sqrt() - expect).abs() < 1e-12);
}

#[test]
fn bias_random_walk_variance_grows_linearly_in_time() {
    // GIVEN 400 IMUs (seeds 0..400) with no white noise and no turn-on bias, gyro walk
    // 4e-5 rad/s^2/sqrt(Hz) and accel walk 6e-3 m/s^3/sqrt(Hz)
    // WHEN each runs for 2 s at 1 kHz and, separately, at 200 Hz
    // THEN the ensemble variance of the biases (1200 values per sensor) at 0.5 s, 1 s and
    // 2 s is K^2 t within 15 % (about 4 standard errors), independent of the sample rate.
    for rate in [1000.0, 200.0] {
        let p = ImuParams {
            rate_hz: rate,
            gyro_noise_density: 0.0,
            gyro_turn_on_bias: 0.0,
            accel_noise_density: 0.0,
            ..ImuParams::default()
        };
        let checkpoints = [0.5, 1.0, 2.0];
        let steps: Vec<usize> = checkpoints.iter().map(|t| (t * rate).round() as usize).collect();
        let mut gyro = vec![Vec::new(); 3];
        let mut accel = vec![Vec::new(); 3];
        for seed in 0..400 {
            let mut imu = Imu::new(p.clone(), seed).unwrap();
            let mut k = 0;
            for (c, &n) in steps.iter().enumerate() {
                while k < n {
                    imu.measure(k as f64 / rate, &Vec3::zeros(), &Vec3::zeros());
                    k += 1;
                }
                gyro[c].extend(imu.gyro_bias().iter());
                accel[c].extend(imu.accel_bias().iter());
            }
        }
        for (c, t) in checkpoints.iter().enumerate() {
            let var = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64; // mean is 0
            let (vg, va) = (var(&gyro[c]), var(&accel[c]));
            let (eg, ea) = (4e-5f64.powi(2) * t, 6e-3f64.powi(2) * t);
            assert!(
                (vg / eg - 1.0).abs() < 0.15,
                "rate {rate} t {t}: gyro var {vg} vs {eg}"
            );
            assert!(
                (va / ea - 1.0).abs() < 0.15,
                "rate {rate} t {t}: accel var {va} vs {ea}"
            );
        }
    }
}

#[test]
fn same_seed_same_bits_other_seed_other_bits() {
    // GIVEN two IMUs and two motion-capture systems with one seed WHEN fed the same truth
    // THEN every sample is bit-identical; a third with another seed differs.
    let run = |seed: u64| {
        let mut imu = Imu::new(ImuParams::conservative(), seed).unwrap();
        let mut mc = MotionCapture::new(MocapParams::conservative(), seed).unwrap();
        let mut out = Vec::new();
        for k in 0..500 {
            let t = k as f64 * 1e-3;
            let s = imu.measure(t, &Vec3::new(0.1, 0.2, t), &Vec3::new(0.0, 0.0, 9.8));
            out.extend([s.gyro.x, s.gyro.y, s.gyro.z, s.accel.x, s.accel.y, s.accel.z].map(f64::to_bits));
            mc.observe(t, &Vec3::new(t, 0.0, 1.0), &Quat::from_yaw(t));
            while let Some(m) = mc.poll(t) {
                out.extend([m.t, m.pos.x, m.pos.y, m.pos.z, m.q.w, m.q.x, m.q.y, m.q.z].map(f64::to_bits));
            }
        }
        out
    };
    assert_eq!(run(42), run(42));
    assert_ne!(run(42), run(43));
}

#[test]
fn mocap_runs_at_100_hz_with_latency_and_measurement_stamps() {
    // GIVEN a 100 Hz system with 10 ms latency offered the truth at 1 kHz for 1 s
    // WHEN polled every step
    // THEN 100 frames are taken, each stamped with the time it was taken (10 ms apart),
    // each delivered exactly 10 ms (10 steps) after its stamp and not before.
    let p = MocapParams {
        latency: 0.010,
        ..MocapParams::conservative()
    };
    let mut mc = MotionCapture::new(p, 3).unwrap();
    let mut delivered = Vec::new();
    for k in 0..1000 {
        let t = k as f64 * 1e-3;
        mc.observe(t, &Vec3::new(0.0, 0.0, 1.0), &Quat::IDENTITY);
        while let Some(m) = mc.poll(t) {
            delivered.push((k, m.t));
        }
    }
    assert_eq!(mc.frames_taken(), 100);
    assert_eq!(delivered.len(), 99, "the last frame is still in flight");
    for (i, (k, t)) in delivered.iter().enumerate() {
        assert!((t - i as f64 * 0.01).abs() < 1e-12, "frame {i} stamped {t}");
        assert_eq!(*k, 10 * i + 10, "frame {i} delivered at step {k}");
    }
    assert_eq!(mc.pending(), 1);
}

#[test]
fn mocap_noise_has_the_configured_sigmas() {
    // GIVEN 1 mm and 0.5 deg noise WHEN 20000 frames of a tilted, yawed pose are taken
    // THEN the position error std per axis is 1 mm and the attitude error rotation vector
    // (body axes) has std 0.5 deg per axis, both within 3 %.
    let p = MocapParams {
        latency: 0.0,
        ..MocapParams::conservative()
    };
    let mut mc = MotionCapture::new(p.clone(), 9).unwrap();
    let pos = Vec3::new(1.0, -2.0, 1.5);
    let q = Quat::from_euler(0.4, -0.3, 1.2);
    let (mut ep, mut eq) = (Vec::new(), Vec::new());
    for k in 0..20_000 {
        let t = k as f64 * 0.01;
        assert!(mc.observe(t, &pos, &q));
        let m = mc.poll(t).unwrap();
        assert!((m.q.norm() - 1.0).abs() < 1e-12);
        ep.extend((m.pos - pos).iter());
        // q_meas = E(n) (x) q  =>  E(n) = q_meas (x) q*, n = -2 vec(E) for small angles
        let e = (m.q * q.conj()).same_hemisphere_as(&Quat::IDENTITY);
        let angle = 2.0 * e.vec().norm().atan2(e.w);
        let n = if angle > 0.0 {
            -e.vec().normalize() * angle
        } else {
            Vec3::zeros()
        };
        eq.extend(n.iter());
    }
    let (_, sp) = mean_std(&ep);
    let (_, sq) = mean_std(&eq);
    assert!((sp / p.position_sigma - 1.0).abs() < 0.03, "position std {sp}");
    assert!(
        (sq / p.attitude_sigma - 1.0).abs() < 0.03,
        "attitude std {} deg",
        sq.to_degrees()
    );
}

#[test]
fn dropouts_lose_frames_and_leave_later_noise_unchanged() {
    // GIVEN the same seed with and without a 0.5 s dropout at t = 1 s
    // WHEN offered 2 s of truth at 1 kHz
    // THEN the frames stamped in [1, 1.5) s are missing (50 frames), every other frame is
    // delivered, and those frames are bit-identical to the run without the dropout.
    let run = |dropout: bool| {
        let mut mc = MotionCapture::new(MocapParams::conservative(), 77).unwrap();
        if dropout {
            mc.schedule_dropout(1.0, 0.5).unwrap();
        }
        let mut frames = Vec::new();
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            mc.observe(t, &Vec3::new(t, 0.0, 1.0), &Quat::IDENTITY);
            while let Some(m) = mc.poll(t) {
                frames.push(m);
            }
        }
        (frames, mc.frames_lost())
    };
    let (all, lost0) = run(false);
    let (some, lost) = run(true);
    assert_eq!(lost0, 0);
    assert_eq!(lost, 50);
    assert_eq!(all.len() - some.len(), 50);
    assert!(some.iter().all(|m| !(m.t >= 1.0 - 1e-12 && m.t < 1.5 - 1e-12)));
    let kept: Vec<_> = all
        .iter()
        .filter(|m| !(m.t >= 1.0 - 1e-12 && m.t < 1.5 - 1e-12))
        .copied()
        .collect();
    assert_eq!(kept, some);
}
