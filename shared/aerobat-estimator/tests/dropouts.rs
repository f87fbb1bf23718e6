//! Motion-capture dropouts (coasting), outliers (gating) and divergence.

mod common;
use aerobat_estimator::{MocapOutcome, Status};
use aerobat_math::Vec3;
use common::*;

/// Checks a 0.5 s dropout starting at `start` (s): error <= 5 cm throughout, Coasting
/// with a growing position std during it, Ok again shortly after; returns the largest
/// position error during the dropout and the position std at its end.
fn check_dropout(truth: &[Truth], start: f64, seed: u64) -> (f64, f64) {
    let mut setup = Setup::conservative(seed);
    setup.dropouts.push((start, 0.5));
    let run = run(truth, &setup);
    let latency = setup.mocap.latency;
    let coast = setup.estimator.coasting_after;
    let end = start + 0.5;
    // The last frame before the dropout was taken at start - 10 ms and fused 10 ms later.
    let coasting: Vec<&Row> = run
        .rows
        .iter()
        .filter(|r| r.truth.t > start - 0.01 + coast + 1e-6 && r.truth.t < end + latency - 1e-6)
        .collect();
    assert!(coasting.len() > 400, "{} coasting rows", coasting.len());
    for r in &coasting {
        assert_eq!(r.health.status, Status::Coasting, "t = {:.3}", r.truth.t);
    }
    let time_since = coasting.last().unwrap().health.time_since_mocap.unwrap();
    assert!(time_since > 0.5, "time since the last frame {time_since} s");
    // the position std grows (checked every 10 ms) and ends several times larger
    let stds: Vec<f64> = coasting
        .iter()
        .step_by(10)
        .map(|r| r.health.position_std.amax())
        .collect();
    assert!(stds.windows(2).all(|w| w[1] > w[0]), "{stds:?}");
    let (s0, s1) = (stds[0], *stds.last().unwrap());
    assert!(s1 > 3.0 * s0, "position std {s0} -> {s1} m");
    // the error stays within 5 cm, during and after
    let worst = run
        .rows
        .iter()
        .filter(|r| r.truth.t >= start)
        .map(pos_err)
        .fold(0.0, f64::max);
    assert!(worst <= 0.05, "worst position error {worst} m");
    // Ok again once the first frame after the dropout is fused (taken at `end`, fused
    // `latency` later), and the position is re-acquired within 5 mm in 0.1 s
    for r in run.rows.iter().filter(|r| r.truth.t >= end + latency + 1e-6) {
        assert_eq!(r.health.status, Status::Ok, "t = {:.3}", r.truth.t);
    }
    let after = run.rows.iter().find(|r| r.truth.t >= end + 0.1).unwrap();
    assert!(pos_err(after) < 5e-3, "{} m after re-acquisition", pos_err(after));
    assert_eq!(run.rows.last().unwrap().health.rejected, 0);
    let worst_in = coasting.iter().map(|r| pos_err(r)).fold(0.0, f64::max);
    println!(
        "dropout at {start} s: worst position error {:.2} mm, position std {:.2} -> {:.2} mm",
        worst_in * 1e3,
        s0 * 1e3,
        s1 * 1e3
    );
    (worst_in, s1)
}

#[test]
fn dropout_in_hover_coasts_and_recovers() {
    // GIVEN 3 s of hover with the conservative sensors and a 0.5 s motion-capture
    // dropout from 1.5 s
    // WHEN the filter runs on the IMU alone through it
    // THEN the health says Coasting during the gap with a growing position std, the
    // position error stays <= 5 cm, and the health is Ok again once frames come back.
    let (worst, std) = check_dropout(&hover(3.0), 1.5, 21);
    assert!(worst < 0.05 && std > 1e-3);
}

#[test]
fn dropout_during_the_flip_coasts_and_recovers() {
    // GIVEN the backflip and a 0.5 s dropout from 2.0 s (the manoeuvre starts at 1 s; the
    // gap covers the pull-up into the flip, the -90 deg roll node at 2.2 s at about
    // 510 deg/s and the entry into the inverted free fall at 2.44 s)
    // WHEN the filter dead-reckons through it
    // THEN as in hover: Coasting, growing std, error <= 5 cm, Ok afterwards.
    let truth = fly_backflip(0.3);
    let gap: Vec<&Truth> = truth.iter().filter(|s| s.t >= 2.0 && s.t < 2.5).collect();
    let peak = gap
        .iter()
        .map(|s| s.omega.norm())
        .fold(0.0, f64::max)
        .to_degrees();
    assert!(peak > 500.0, "the dropout is during the flip: {peak} deg/s");
    check_dropout(&truth, 2.0, 22);
}

#[test]
fn outlier_one_metre_off_is_rejected_and_counted() {
    // GIVEN the backflip with one frame (taken at 2.0 s, during the manoeuvre) moved 1 m
    // WHEN it reaches the filter
    // THEN the gate rejects exactly that frame (squared Mahalanobis distance far above
    // the 6-dof chi-square threshold), the health counts 1 rejection, the estimate is not
    // pulled (error stays < 5 mm) and the status stays Ok.
    let truth = fly_backflip(0.0);
    let mut setup = Setup::conservative(5);
    setup.outliers.push((2.0, Vec3::new(0.6, -0.6, 0.28f64.sqrt())));
    let run = run(&truth, &setup);
    let rejected: Vec<_> = run
        .outcomes
        .iter()
        .filter(|(_, o)| matches!(o, MocapOutcome::Rejected { .. }))
        .collect();
    assert_eq!(rejected.len(), 1);
    let (m, o) = rejected[0];
    assert!((m.t - 2.0).abs() < 1e-6);
    let MocapOutcome::Rejected { mahalanobis2 } = *o else {
        unreachable!()
    };
    assert!(
        mahalanobis2 > 1e4 * setup.estimator.gate_chi2,
        "d2 = {mahalanobis2}"
    );
    let last = run.rows.last().unwrap();
    assert_eq!(last.health.rejected, 1);
    assert_eq!(last.health.consecutive_rejected, 0);
    for r in run.rows.iter().filter(|r| r.truth.t >= 1.9) {
        assert!(pos_err(r) < 5e-3, "t = {:.3}: {} m", r.truth.t, pos_err(r));
        assert_eq!(r.health.status, Status::Ok);
    }
}

#[test]
fn persistent_rejections_mean_diverged_and_reset_recovers() {
    // GIVEN hover WHEN from 1 s on every frame is 1 m off (the motion capture re-zeroed)
    // THEN 25 rejections in a row make the health Diverged; after reset() the next frame
    // re-initialises the filter at the new position and the health is Ok again.
    let truth = hover(2.0);
    let setup = Setup::conservative(9);
    let mut sim = Sim::new(&setup);
    let off = Vec3::new(1.0, 0.0, 0.0);
    let mut status_at = Vec::new();
    for (k, s) in truth.iter().enumerate() {
        let mut shifted = *s;
        if s.t >= 1.0 {
            shifted.pos += off;
        }
        sim.step(&shifted);
        let h = sim.est.health();
        status_at.push(h.status);
        if k == 1400 {
            assert_eq!(h.status, Status::Diverged);
            assert!(h.consecutive_rejected >= 25, "{h:?}");
            sim.est.reset();
            assert_eq!(sim.est.health().status, Status::Uninitialised);
            assert!(sim.est.estimate().is_none());
        }
    }
    let h = sim.est.health();
    assert_eq!(h.status, Status::Ok);
    let e = sim.est.estimate().unwrap();
    assert!((e.pos - (truth[0].pos + off)).norm() < 5e-3, "{}", e.pos);
    // Coasting before (no frame fused since 0.99 s), Diverged from the 25th bad frame
    // (taken at 1.24 s, delivered at 1.25 s) on
    assert_eq!(status_at[1240], Status::Coasting);
    assert_eq!(status_at[1260], Status::Diverged);
}
