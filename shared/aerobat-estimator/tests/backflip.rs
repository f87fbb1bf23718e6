//! The estimator during the 360-degree backflip (vehicle.md conservative sensors):
//! accuracy against truth, consistency (NEES), determinism and mid-flight restore.

mod common;
use aerobat_estimator::{Estimator, EstimatorState, MocapOutcome, Status};
use common::*;

/// Errors are scored from this time on, s: half a second after the first frame, so the
/// initial transient (velocity starts unknown, sigma 0.5 m/s) is not scored.
const SCORE_FROM: f64 = 0.5;

#[test]
fn backflip_accuracy_with_conservative_sensors() {
    // GIVEN the backflip (1 s hover, 3.36 s manoeuvre up to 564 deg/s, 0.3 s hover) and
    // the conservative vehicle.md sensors (gyro 5e-4 rad/s/sqrt(Hz) + 10 deg/s RMS
    // vibration, up to 1 deg/s turn-on bias; accel 4e-3 m/s^2/sqrt(Hz), 0.05 m/s^2 bias;
    // motion capture 1 mm, 0.5 deg, 10 ms latency) with seed 1
    // WHEN the filter runs at 1 kHz with 100 Hz delayed frames
    // THEN position RMS <= 5 mm, velocity RMS <= 5 cm/s and attitude RMS <= 1 deg against
    // the truth, over the whole flight and over the manoeuvre alone; no frame is rejected
    // and the health is Ok throughout.
    let truth = fly_backflip(0.3);
    let run = run(&truth, &Setup::conservative(1));
    let p = rms(&run.rows, SCORE_FROM, pos_err);
    let v = rms(&run.rows, SCORE_FROM, vel_err);
    let a = rms(&run.rows, SCORE_FROM, att_err).to_degrees();
    println!(
        "whole flight: position RMS {:.3} mm, velocity RMS {:.3} cm/s, attitude RMS {:.3} deg",
        p * 1e3,
        v * 1e2,
        a
    );
    assert!(p <= 5e-3 && v <= 5e-2 && a <= 1.0);
    let flip: Vec<Row> = run
        .rows
        .iter()
        .filter(|r| r.truth.t >= PRE_HOVER && r.truth.t <= PRE_HOVER + 3.36)
        .copied()
        .collect();
    let (pf, vf, af) = (
        rms(&flip, 0.0, pos_err),
        rms(&flip, 0.0, vel_err),
        rms(&flip, 0.0, att_err).to_degrees(),
    );
    println!(
        "manoeuvre:    position RMS {:.3} mm, velocity RMS {:.3} cm/s, attitude RMS {:.3} deg",
        pf * 1e3,
        vf * 1e2,
        af
    );
    assert!(pf <= 5e-3 && vf <= 5e-2 && af <= 1.0);
    let max_rate = flip
        .iter()
        .map(|r| r.truth.omega.norm())
        .fold(0.0, f64::max)
        .to_degrees();
    assert!(max_rate > 500.0, "the manoeuvre is a real flip: {max_rate} deg/s");
    assert!(run
        .outcomes
        .iter()
        .all(|(_, o)| !matches!(o, MocapOutcome::Rejected { .. })));
    assert!(run
        .rows
        .iter()
        .filter(|r| r.truth.t >= 0.02)
        .all(|r| r.health.status == Status::Ok));
    // the body rate output is gyro minus bias: within the gyro noise of the truth
    let w = rms(&run.rows, SCORE_FROM, |r| {
        (r.est.unwrap().omega - r.truth.omega).norm()
    })
    .to_degrees();
    assert!(
        w < 20.0,
        "body-rate RMS {w} deg/s (10 deg/s RMS vibration per axis)"
    );
}

/// Wilson-Hilferty approximation of the chi-square quantile with `k` dof at the
/// standard normal quantile `z`.
fn chi2_quantile(k: f64, z: f64) -> f64 {
    let c = 2.0 / (9.0 * k);
    k * (1.0 - c + z * c.sqrt()).powi(3)
}

#[test]
fn consistency_nees_within_chi_square_band() {
    // GIVEN M = 20 independent backflips (seeds 100..120, conservative sensors)
    // WHEN the normalised estimation error squared of [dp, dv, dtheta] (9 dof, with the
    // filter's 9 x 9 covariance block) is averaged over the runs at each instant every
    // 50 ms from 0.5 s on (the Monte Carlo ANEES of Bar-Shalom, Li & Kirubarajan 2001,
    // Sec. 5.4: for a consistent filter M * ANEES(t) ~ chi2(9 M) at every t)
    // THEN at least 90 % of the instants lie in the two-sided 95 % band
    // [chi2_0.025(180), chi2_0.975(180)] / 20 = [7.24, 10.95]; the ANEES averaged over the
    // instants lies in the 99 % band [6.74, 11.63] (no independence over time assumed);
    // and each 3-dof block (position, velocity, attitude) averages within 3 +- 15 %.
    let truth = fly_backflip(0.3);
    let m = 20;
    let runs: Vec<Run> = (100..100 + m)
        .map(|seed| run(&truth, &Setup::conservative(seed)))
        .collect();
    let k0 = (SCORE_FROM / DT) as usize;
    let instants: Vec<usize> = (k0..truth.len()).step_by(50).collect();
    let mf = m as f64;
    let band = |z: f64| (chi2_quantile(9.0 * mf, -z) / mf, chi2_quantile(9.0 * mf, z) / mf);
    let (lo95, hi95) = band(1.960);
    let (lo99, hi99) = band(2.576);
    let mut inside = 0;
    let mut total = 0.0;
    let mut blocks = [0.0; 3];
    for &k in &instants {
        let anees = runs.iter().map(|r| r.rows[k].nees).sum::<f64>() / mf;
        inside += usize::from(anees >= lo95 && anees <= hi95);
        total += anees;
        for r in &runs {
            let (row, e) = (&r.rows[k], r.rows[k].est.unwrap());
            for (b, var) in [e.pos_var, e.vel_var, e.att_var].iter().enumerate() {
                blocks[b] += (0..3).map(|j| row.err[3 * b + j].powi(2) / var[j]).sum::<f64>() / mf;
            }
        }
    }
    let n = instants.len() as f64;
    let (mean, frac) = (total / n, inside as f64 / n);
    let b = blocks.map(|v| v / n);
    println!(
        "ANEES {mean:.3} (99 % band [{lo99:.2}, {hi99:.2}]); {:.1} % of {} instants in the 95 % band [{lo95:.2}, {hi95:.2}]; position {:.3}, velocity {:.3}, attitude {:.3}",
        100.0 * frac,
        instants.len(),
        b[0],
        b[1],
        b[2]
    );
    assert!(
        frac >= 0.90,
        "only {:.1} % of the instants are consistent",
        100.0 * frac
    );
    assert!(
        mean >= lo99 && mean <= hi99,
        "ANEES {mean} outside [{lo99}, {hi99}]"
    );
    for v in b {
        assert!((v / 3.0 - 1.0).abs() < 0.15, "block NEES {v}");
    }
}

#[test]
fn same_seed_same_bits() {
    // GIVEN two runs of the backflip with one seed WHEN compared THEN every logged number
    // and the final state are bit-identical; another seed gives other bits.
    let truth = fly_backflip(0.0);
    let a = run(&truth, &Setup::conservative(7));
    let b = run(&truth, &Setup::conservative(7));
    assert_eq!(a.final_bits, b.final_bits);
    for (ra, rb) in a.rows.iter().zip(&b.rows) {
        assert_eq!(ra.err.map(f64::to_bits), rb.err.map(f64::to_bits));
    }
    assert_ne!(a.final_bits, run(&truth, &Setup::conservative(8)).final_bits);
}

#[test]
fn restore_mid_flight_continues_bit_for_bit() {
    // GIVEN a backflip run WHEN at 2.5 s (inverted, mid-flip) the estimator state is saved
    // to JSON, loaded into a fresh estimator and the run continues with it
    // THEN the final state is bit-identical to the uninterrupted run.
    let truth = fly_backflip(0.0);
    let setup = Setup::conservative(3);
    let whole = run(&truth, &setup);
    let mut sim = Sim::new(&setup);
    let cut = (2.5 / DT) as usize;
    for s in &truth[..cut] {
        sim.step(s);
    }
    let json = serde_json::to_string(&sim.est.state()).unwrap();
    let saved: EstimatorState = serde_json::from_str(&json).unwrap();
    assert_eq!(saved, sim.est.state());
    let mut fresh = Estimator::new(setup.estimator.clone()).unwrap();
    fresh.restore(&saved).unwrap();
    sim.est = fresh;
    for s in &truth[cut..] {
        sim.step(s);
    }
    assert_eq!(bits(&sim.est), whole.final_bits);
}
