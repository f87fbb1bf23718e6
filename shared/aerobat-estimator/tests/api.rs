//! The estimator's contract: initialisation, refused inputs, latency compensation
//! (delayed fusion equals on-time fusion), snapshot validation.

mod common;
use aerobat_estimator::{Estimator, EstimatorError, EstimatorParams, MocapOutcome, Status};
use aerobat_math::{Quat, Vec3};
use aerobat_sensors::{ImuSample, MocapSample};
use common::*;

fn hover_imu(t: f64) -> ImuSample {
    ImuSample {
        t,
        gyro: Vec3::new(0.001, -0.002, 0.0005),
        accel: Vec3::new(0.0, 0.0, 9.81),
    }
}

fn frame(t: f64) -> MocapSample {
    MocapSample {
        t,
        pos: Vec3::new(0.1, 0.2, 1.0),
        q: Quat::from_yaw(0.3),
    }
}

/// An estimator initialised and fused for 0.2 s of hover (filter time 0.2 s).
fn warmed() -> Estimator {
    let mut est = Estimator::new(EstimatorParams::default()).unwrap();
    for k in 1..=200 {
        let t = k as f64 * DT;
        est.predict(&hover_imu(t), DT).unwrap();
        if k % 10 == 5 && k > 10 {
            est.update_mocap(&frame(t - 0.005)).unwrap();
        }
    }
    est
}

#[test]
fn starts_uninitialised_and_the_first_delayed_frame_initialises_at_the_present() {
    // GIVEN a new filter fed IMU samples WHEN no frame has come THEN the status is
    // Uninitialised and there is no estimate; WHEN a frame taken 5 ms ago arrives THEN it
    // initialises the filter (position and attitude from the frame), the estimate is at
    // the filter time and the health is Ok.
    let mut est = Estimator::new(EstimatorParams::default()).unwrap();
    assert_eq!(est.health().status, Status::Uninitialised);
    assert!(est.health().time_since_mocap.is_none());
    for k in 1..=20 {
        est.predict(&hover_imu(k as f64 * DT), DT).unwrap();
    }
    assert!(est.estimate().is_none());
    assert_eq!(est.health().status, Status::Uninitialised);
    assert_eq!(
        est.update_mocap(&frame(0.015)).unwrap(),
        MocapOutcome::Initialised
    );
    let e = est.estimate().unwrap();
    assert_eq!(e.t, 0.020);
    assert!((e.pos - frame(0.0).pos).norm() < 1e-4, "{}", e.pos);
    assert!(e.q.angle_to(&frame(0.0).q) < 1e-3);
    let h = est.health();
    assert_eq!(h.status, Status::Ok);
    assert!((h.time_since_mocap.unwrap() - 0.005).abs() < 1e-12);
    // initial sigmas (0.5 mm, 0.5 m/s) propagated over the 5 ms since the frame
    let p = EstimatorParams::default();
    let expect = (p.mocap_position_sigma.powi(2) + (p.initial_velocity_sigma * 0.005).powi(2)).sqrt();
    assert!(
        (h.position_std.x / expect - 1.0).abs() < 0.01,
        "{} vs {expect}",
        h.position_std.x
    );
}

#[test]
fn invalid_input_is_refused_and_leaves_the_state_untouched() {
    // GIVEN a running filter WHEN fed NaN/inf readings, dt <= 0 or not finite, a stamp
    // that does not advance, or bad frames (NaN, zero quaternion, older than the history,
    // newer than the filter time, not after the last fused frame)
    // THEN each call returns its error and the saved state is bit-identical to before.
    let mut est = warmed();
    let before = est.state();
    let bits0 = bits(&est);
    let t = 0.201;
    let nan = |mut s: ImuSample, i: usize| {
        match i {
            0 => s.gyro.x = f64::NAN,
            1 => s.accel.z = f64::INFINITY,
            _ => s.t = f64::NAN,
        }
        s
    };
    for i in 0..3 {
        assert_eq!(
            est.predict(&nan(hover_imu(t), i), DT),
            Err(EstimatorError::InvalidImu)
        );
    }
    for dt in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
        assert!(
            matches!(est.predict(&hover_imu(t), dt), Err(EstimatorError::InvalidDt(_))),
            "dt {dt}"
        );
    }
    assert!(matches!(
        est.predict(&hover_imu(0.2), DT),
        Err(EstimatorError::NonMonotonic { .. })
    ));
    assert!(matches!(
        est.predict(&hover_imu(0.15), DT),
        Err(EstimatorError::NonMonotonic { .. })
    ));
    let mut m = frame(0.198);
    m.pos.y = f64::NAN;
    assert_eq!(est.update_mocap(&m), Err(EstimatorError::InvalidMocap));
    let mut m = frame(0.198);
    m.q = Quat::new(0.0, 0.0, 0.0, 0.0);
    assert_eq!(est.update_mocap(&m), Err(EstimatorError::InvalidMocap));
    assert!(matches!(
        est.update_mocap(&frame(0.1)),
        Err(EstimatorError::MocapOutsideHistory { .. })
    ));
    assert!(matches!(
        est.update_mocap(&frame(0.25)),
        Err(EstimatorError::MocapOutsideHistory { .. })
    ));
    assert!(matches!(
        est.update_mocap(&frame(0.190)),
        Err(EstimatorError::MocapOutOfOrder { .. })
    ));
    assert!(matches!(
        est.update_mocap(&frame(0.185)),
        Err(EstimatorError::MocapOutOfOrder { .. })
    ));
    assert_eq!(bits(&est), bits0);
    assert_eq!(est.state(), before);
    // and the filter still works
    est.predict(&hover_imu(t), DT).unwrap();
    assert!(matches!(
        est.update_mocap(&frame(0.2005)).unwrap(),
        MocapOutcome::Fused { .. }
    ));
}

/// The first `n` frames of a seeded motion capture over the backflip, stamped on the
/// 1 kHz grid, plus the truth and the IMU samples.
fn flip_data(seconds: f64) -> (Vec<Truth>, Vec<ImuSample>, Vec<MocapSample>) {
    let truth: Vec<Truth> = fly_backflip(0.0).into_iter().filter(|s| s.t <= seconds).collect();
    let setup = Setup::conservative(4);
    let mut sim = Sim::new(&setup);
    let imu: Vec<ImuSample> = truth
        .iter()
        .map(|s| sim.imu.measure(s.t, &s.omega, &s.specific_force))
        .collect();
    let frames: Vec<MocapSample> = truth
        .iter()
        .filter_map(|s| {
            sim.mocap.observe(s.t, &s.pos, &s.q);
            sim.mocap.poll(f64::INFINITY)
        })
        .collect();
    (truth, imu, frames)
}

#[test]
fn delayed_fusion_equals_fusion_on_time() {
    // GIVEN the IMU samples and motion-capture frames of 2.6 s of the backflip (into the
    // flip)
    // WHEN filter A fuses each frame at its own stamp (no latency) and filter B receives
    // each frame 10 ms (10 IMU steps) late
    // THEN after the last step both have the same state and covariance to 1e-9
    // (re-propagation reproduces on-time fusion), whereas a filter C that fuses the late
    // frames as if they were current is centimetres off.
    let (truth, imu, frames) = flip_data(2.6);
    // only the frames B receives before the end
    let t_end = truth.last().unwrap().t;
    let frames: Vec<MocapSample> = frames
        .into_iter()
        .filter(|m| m.t + 0.010 <= t_end + 1e-9)
        .collect();
    let params = EstimatorParams::matched(
        &aerobat_sensors::ImuParams::conservative(),
        &aerobat_sensors::MocapParams::conservative(),
    );
    let mut a = Estimator::new(params.clone()).unwrap();
    let mut b = Estimator::new(params.clone()).unwrap();
    let mut c = Estimator::new(params).unwrap();
    let mut fa = frames.iter().peekable();
    let mut fb = frames.iter().peekable();
    let mut c_err: f64 = 0.0;
    for (s, sample) in truth.iter().zip(&imu) {
        a.predict(sample, DT).unwrap();
        b.predict(sample, DT).unwrap();
        c.predict(sample, DT).unwrap();
        while let Some(m) = fa.next_if(|m| m.t <= s.t + 1e-9) {
            a.update_mocap(m).unwrap();
        }
        while let Some(m) = fb.next_if(|m| m.t + 0.010 <= s.t + 1e-9) {
            b.update_mocap(m).unwrap();
            c.update_mocap(&MocapSample { t: s.t, ..*m }).unwrap();
        }
        if let Some(e) = c.estimate() {
            c_err = c_err.max((e.pos - s.pos).norm());
        }
    }
    let (ea, eb) = (a.estimate().unwrap(), b.estimate().unwrap());
    assert!(
        (ea.pos - eb.pos).norm() < 1e-9 && (ea.vel - eb.vel).norm() < 1e-9 && ea.q.angle_to(&eb.q) < 1e-9
    );
    assert!((ea.gyro_bias - eb.gyro_bias).norm() < 1e-9 && (ea.accel_bias - eb.accel_bias).norm() < 1e-9);
    assert!((a.covariance() - b.covariance()).abs().max() < 1e-12);
    // (without compensation the 10 ms lag costs a 3 m/s vehicle ~3 cm)
    assert!(c_err > 0.01, "uncompensated latency error {c_err} m");
}

#[test]
fn frames_between_imu_steps_split_the_step() {
    // GIVEN frames stamped 0.4 ms after an IMU step
    // WHEN filter B gets them 10.6 ms late (the step containing the stamp is split)
    // and filter A gets the same IMU stream with an extra, linearly interpolated sample at
    // each stamp and fuses the frames on time
    // THEN both end with the same state to 1e-9.
    let (truth, imu, frames) = flip_data(2.0);
    let t_end = truth.last().unwrap().t;
    let frames: Vec<MocapSample> = frames
        .iter()
        .map(|m| MocapSample { t: m.t + 4e-4, ..*m })
        .filter(|m| m.t + 0.0106 <= t_end + 1e-9)
        .collect();
    let params = EstimatorParams::matched(
        &aerobat_sensors::ImuParams::conservative(),
        &aerobat_sensors::MocapParams::conservative(),
    );
    let mut a = Estimator::new(params.clone()).unwrap();
    let mut b = Estimator::new(params).unwrap();
    let mut prev: Option<ImuSample> = None;
    let mut fa = frames.iter().peekable();
    let mut fb = frames.iter().peekable();
    for (s, sample) in truth.iter().zip(&imu) {
        if let (Some(p), Some(m)) = (prev, fa.peek()) {
            if m.t > p.t && m.t < sample.t {
                let tau = (m.t - p.t) / (sample.t - p.t);
                let mid = ImuSample {
                    t: m.t,
                    gyro: p.gyro + (sample.gyro - p.gyro) * tau,
                    accel: p.accel + (sample.accel - p.accel) * tau,
                };
                a.predict(&mid, tau * DT).unwrap();
                a.update_mocap(fa.next().unwrap()).unwrap();
                a.predict(sample, (1.0 - tau) * DT).unwrap();
            } else {
                a.predict(sample, DT).unwrap();
            }
        } else {
            a.predict(sample, DT).unwrap();
        }
        b.predict(sample, DT).unwrap();
        while let Some(m) = fb.next_if(|m| m.t + 0.0106 <= s.t + 1e-9) {
            b.update_mocap(m).unwrap();
        }
        prev = Some(*sample);
    }
    let (ea, eb) = (a.estimate().unwrap(), b.estimate().unwrap());
    assert!((ea.pos - eb.pos).norm() < 1e-9, "{} vs {}", ea.pos, eb.pos);
    assert!((ea.vel - eb.vel).norm() < 1e-9 && ea.q.angle_to(&eb.q) < 1e-9);
    assert!((a.covariance() - b.covariance()).abs().max() < 1e-12);
}

#[test]
fn restore_refuses_a_corrupt_snapshot() {
    // GIVEN a snapshot WHEN a number in it is NaN or the history is out of order
    // THEN restore refuses it and the filter is unchanged.
    let mut est = warmed();
    let good = est.state();
    let mut bad = good.clone();
    bad.nominal.vel.x = f64::NAN;
    assert!(matches!(est.restore(&bad), Err(EstimatorError::InvalidState(_))));
    let mut bad = good.clone();
    bad.history.swap(3, 4);
    assert!(est
        .restore(&bad)
        .unwrap_err()
        .to_string()
        .contains("history entry 4"));
    assert_eq!(est.state(), good);
    est.restore(&good).unwrap();
    assert_eq!(est.state(), good);
}
