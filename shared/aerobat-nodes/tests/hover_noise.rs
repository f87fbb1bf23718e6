//! Hover noise of the whole stack in one thread (lock-step runner: sim with the shipped
//! sensor noise, estimator, planner, controller, bridge): how much of the sensor noise
//! reaches the motors and the airframe. Oracle: the same flight with the rate observer
//! switched off (the raw estimate fed back), and the sim truth for the body rates.

use aerobat_convert::prelude::*;
use aerobat_messages::*;
use aerobat_nodes::lockstep::Lockstep;
use aerobat_nodes::StackConfig;
use std::path::Path;

#[derive(Debug)]
struct HoverNoise {
    /// Standard deviation of each motor's commanded thrust, N.
    thrust_std: [f64; 4],
    /// RMS of the step-to-step change of the commanded thrusts, N.
    thrust_step_rms: f64,
    /// Standard deviation of the true body rates, deg/s.
    rate_std_deg: [f64; 3],
}

fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (m, (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt())
}

/// Flies the 1 m climb (no landing) with the shipped stack and measures a steady hover
/// from 1.5 s to 5 s after the climb's end. `observer = false` switches the rate
/// observer off on every axis (the raw estimate is fed back).
fn hover(observer: bool) -> HoverNoise {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut cfg = StackConfig::default();
    cfg.resolve_paths(&root.join("config"));
    cfg.stack.mission = Some(root.join("config/missions/climb-1m.toml"));
    cfg.stack.vehicle = root.join("config/vehicles/acl-variable-pitch.toml");
    cfg.planner.land = false;
    let mut stack = cfg.load_referenced(Path::new("test")).unwrap();
    if !observer {
        stack.vehicle.control.rate_filter.bandwidth = [0.0; 3];
        stack.vehicle.control.rate_filter.attitude_bandwidth = 0.0;
    }
    let mut run = Lockstep::new(&stack).unwrap();
    let mut window: Option<(u64, u64)> = None;
    let mut thrust: Vec<[f64; 4]> = Vec::new();
    let mut rates: Vec<[f64; 3]> = Vec::new();
    let mut k = 0;
    while window.is_none_or(|(_, end)| run.time_ns() <= end) {
        k += 1;
        assert!(k < 30_000, "the climb did not end");
        let errors = run.step(|p| {
            let inside = |t: u64| window.is_some_and(|(a, b)| (a..=b).contains(&t));
            match p {
                Message::Trajectory(t) => {
                    let end = t.start_ns + s_to_ns(t.to_planner().unwrap().duration());
                    window = Some((end + s_to_ns(1.5), end + s_to_ns(5.0)));
                }
                Message::SimTruth(t) if inside(t.header.stamp_ns) => rates.push(t.omega),
                Message::MotorCommand(m) if inside(m.header.stamp_ns) => thrust.push(m.thrust),
                _ => {}
            }
        });
        assert!(errors.is_empty(), "step {k}: {errors:?}");
    }
    let step = thrust
        .windows(2)
        .flat_map(|w| (0..4).map(move |i| (w[1][i] - w[0][i]).powi(2)))
        .sum::<f64>()
        / (4.0 * (thrust.len() - 1) as f64);
    HoverNoise {
        thrust_std: std::array::from_fn(|i| mean_std(&thrust.iter().map(|r| r[i]).collect::<Vec<_>>()).1),
        thrust_step_rms: step.sqrt(),
        rate_std_deg: std::array::from_fn(|i| {
            mean_std(&rates.iter().map(|r| r[i]).collect::<Vec<_>>())
                .1
                .to_degrees()
        }),
    }
}

#[test]
fn the_rate_observer_keeps_the_gyro_vibration_off_the_motors() {
    // GIVEN the shipped stack (conservative IMU: 10 deg/s RMS gyro vibration; motion
    // capture 1 mm, 0.5 deg) in a steady hover at 1.5 m
    // WHEN it hovers with the raw estimate fed back and with the rate observer
    let raw = hover(false);
    let filtered = hover(true);
    eprintln!("raw {raw:#?}\nfiltered {filtered:#?}");
    // THEN the raw loop shows the noise of the issue (about 0.66 N per motor, mostly
    // yaw: K_d,z 0.15 N m s x 0.175 rad/s / (4 x 0.01 m))
    assert!(raw.thrust_std.iter().all(|s| *s > 0.5), "{raw:?}");
    assert!(raw.thrust_step_rms > 0.5, "{raw:?}");
    // AND with the observer every motor command stays within the 0.05 N (more
    // than 10x less) and its step-to-step change drops by more than 100x; the yaw rate
    // jitter (which only the inner loop drives in hover) is nearly halved, within the
    // issue's 1 deg/s
    for i in 0..4 {
        assert!(filtered.thrust_std[i] <= 0.05, "{filtered:?}");
        assert!(filtered.thrust_std[i] < raw.thrust_std[i] / 10.0, "{filtered:?}");
    }
    assert!(filtered.thrust_step_rms < 0.008, "{filtered:?}");
    assert!(
        filtered.thrust_step_rms < raw.thrust_step_rms / 100.0,
        "{filtered:?}"
    );
    assert!(filtered.rate_std_deg[2] < 0.7, "{filtered:?}");
    assert!(
        filtered.rate_std_deg[2] < raw.rate_std_deg[2] / 1.7,
        "{filtered:?}"
    );
    // AND roll and pitch rates are no worse. (They stay near 5 deg/s, above the issue's
    // 1 deg/s: the vehicle really sways by about 0.3 deg at 1-3 Hz, the position loop's
    // answer to the estimate's position and velocity noise through Eq. 6; see README.)
    for i in 0..2 {
        assert!(filtered.rate_std_deg[i] < raw.rate_std_deg[i], "{filtered:?}");
    }
}
