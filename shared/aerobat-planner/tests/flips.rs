//! Minimum time for the paper's flips (Figs. 3-4 and 7-8): missions with several
//! free-fall and attitude nodes, checked by a dense evaluation written here.

use aerobat_model::flatness::{invert, FlatnessError};
use aerobat_model::VehicleParams;
use aerobat_planner::{minimum_time, MinTimeOptions, Mission, PathSpec, Trajectory};

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn vp() -> VehicleParams {
    let text = std::fs::read_to_string(root().join("config/vehicles/acl-variable-pitch.toml")).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap();
    v["vehicle"].clone().try_into().unwrap()
}

fn mission(name: &str) -> (Mission, PathSpec) {
    let text = std::fs::read_to_string(root().join(format!("config/missions/{name}.toml"))).unwrap();
    let m = Mission::from_toml_str(&text).unwrap();
    let spec = m.path_spec(9.81).unwrap();
    (m, spec)
}

/// Motor range by the plain inversion at `per` samples per segment, leaving out
/// `||m (a + g)|| < 0.02 N` (next to the free-fall nodes, where it divides rounding by
/// the vanishing force).
fn dense(tr: &Trajectory, v: &VehicleParams, per: usize) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (j, s) in tr.segments.iter().enumerate() {
        for i in 0..=per {
            let t = s.start + s.duration * i as f64 / per as f64;
            match invert(&tr.sample_segment(j, t), v, 0.02) {
                Ok(st) => {
                    for f in st.motors {
                        lo = lo.min(f);
                        hi = hi.max(f);
                    }
                }
                Err(FlatnessError::FreeFall(_)) => {}
                Err(e) => panic!("t = {t}: {e}"),
            }
        }
    }
    (lo, hi)
}

#[test]
fn backflip_minimum_time_from_the_hand_tuned_times_stays_within_the_bounds() {
    // GIVEN the backflip (two attitude and two free-fall nodes, a sigma switch at each)
    // started from its hand-tuned fixed times (3.88 s, feasible)
    let v = vp();
    let (_, spec) = mission("backflip-360");
    let start = vec![1.5, 0.2, 0.48, 0.2, 1.5];
    let o = MinTimeOptions {
        initial_times: Some(start.clone()),
        ..Default::default()
    };
    // WHEN planned for minimum time
    let sol = minimum_time(&spec, &v, &o).unwrap();
    // THEN it is faster than the start and a dense inversion written here (20 000 samples
    // per segment) finds every motor within [-3, 3] N to 1e-6 N, including next to the
    // free-fall nodes (only |m (a + g)| < 0.02 N is left out)
    assert!(
        sol.total_time < 0.95 * start.iter().sum::<f64>(),
        "{}",
        sol.total_time
    );
    let (lo, hi) = dense(&sol.trajectory, &v, 20_000);
    assert!(
        hi <= v.actuator.f_max + 1e-6 && lo >= v.actuator.f_min - 1e-6,
        "[{lo}, {hi}]"
    );
    // and the optimiser's own extremes are those of the dense check
    assert!(
        (sol.extremes.max.thrust - hi).abs() < 1e-6,
        "{:?} vs {hi}",
        sol.extremes.max
    );
}

#[test]
fn flip_180_keeps_minimum_time() {
    // GIVEN the 180 deg flip as shipped (minimum time) WHEN planned with its own options
    let v = vp();
    let (m, spec) = mission("flip-180");
    let sol = minimum_time(&spec, &v, &m.timing.min_time_options()).unwrap();
    // THEN the plan rides the bounds (within 1e-3 N of +-3 N) and a dense check finds no
    // motor beyond them
    let (lo, hi) = dense(&sol.trajectory, &v, 20_000);
    assert!(
        hi <= v.actuator.f_max + 1e-6 && lo >= v.actuator.f_min - 1e-6,
        "[{lo}, {hi}]"
    );
    assert!(
        hi > v.actuator.f_max - 1e-3 || lo < v.actuator.f_min + 1e-3,
        "[{lo}, {hi}]"
    );
}
