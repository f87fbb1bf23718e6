//! Closed-loop flights of the whole stack in one thread (the in-process lock-step runner):
//! sim with sensors, ground contact and the 2 ms motor delay, estimator, planner,
//! controller, bridge. Oracles: the planned reference (tracking), the sim truth
//! (estimator error), the ground (take-off and landing).

use aerobat_convert::prelude::*;
use aerobat_messages::*;
use aerobat_nodes::lockstep::Lockstep;
use aerobat_nodes::StackConfig;
use std::path::Path;

struct Outcome {
    track_rms: f64,
    track_max: f64,
    est_pos_rms: f64,
    landed_at_end: bool,
    failsafes: u64,
    flew: bool,
    planned: f64,
}

fn fly(mission: &str, vehicle: Option<&str>, extra_s: f64) -> Outcome {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut cfg = StackConfig::default();
    cfg.resolve_paths(&root.join("config"));
    cfg.stack.mission = Some(root.join(mission));
    let m = aerobat_nodes::config::load_mission(&root.join(mission)).unwrap();
    cfg.stack.vehicle = match vehicle {
        Some(v) => root.join(v),
        None => root.join("config/missions").join(m.vehicle.clone().unwrap()),
    };
    cfg.stack.home = [m.waypoints[0].position[0], m.waypoints[0].position[1]];
    cfg.stack.home_yaw_deg = m.waypoints[0].yaw_deg.unwrap_or(0.0);
    let stack = cfg.load_referenced(Path::new("test")).unwrap();
    let mut run = Lockstep::new(&stack).unwrap();
    let mut traj: Option<(aerobat_planner::Trajectory, u64)> = None;
    let (mut sq, mut n, mut max, mut esq, mut en) = (0.0, 0u64, 0.0f64, 0.0, 0u64);
    let mut truth = SimTruth::default();
    let mut failsafes = 0;
    let mut flew = false;
    let mut end_ns = u64::MAX;
    let mut k = 0u64;
    while run.time_ns() < end_ns && k < 60_000 {
        k += 1;
        let errors = run.step(|p| match p {
            Message::Trajectory(t) => {
                traj = Some((t.to_planner().unwrap(), t.start_ns));
                end_ns = t.start_ns + s_to_ns(t.to_planner().unwrap().duration() + extra_s);
            }
            Message::SimTruth(t) => {
                truth = *t;
                if t.landed == 0 {
                    flew = true;
                }
                if let Some((tr, start)) = &traj {
                    if t.header.stamp_ns >= *start {
                        let tau = ns_to_s(t.header.stamp_ns - start);
                        if tau <= tr.duration() {
                            let r = tr.sample(tau);
                            let e = ((t.pos[0] - r.pos.x).powi(2)
                                + (t.pos[1] - r.pos.y).powi(2)
                                + (t.pos[2] - r.pos.z).powi(2))
                            .sqrt();
                            sq += e * e;
                            n += 1;
                            max = max.max(e);
                        }
                    }
                }
            }
            Message::StateEstimate(e) if e.status == ESTIMATE_OK => {
                let d = (0..3).map(|i| (e.pos[i] - truth.pos[i]).powi(2)).sum::<f64>();
                esq += d;
                en += 1;
            }
            Message::MotorCommand(m) if m.failsafe != FAILSAFE_NONE => failsafes += 1,
            Message::PlanStatus(s) => assert_eq!(s.status, PLAN_OK, "{}", s.reason()),
            _ => {}
        });
        assert!(errors.is_empty(), "step {k}: {errors:?}");
    }
    Outcome {
        track_rms: (sq / n.max(1) as f64).sqrt(),
        track_max: max,
        est_pos_rms: (esq / en.max(1) as f64).sqrt(),
        landed_at_end: truth.landed == 1,
        failsafes,
        flew,
        planned: traj.map_or(0.0, |t| t.0.duration()),
    }
}

fn check(name: &str, o: &Outcome, bound: f64) {
    eprintln!(
        "{name}: planned {:.2} s, tracking RMS {:.4} m max {:.4} m, estimate RMS {:.2} mm, landed {}, failsafes {}",
        o.planned, o.track_rms, o.track_max, o.est_pos_rms * 1e3, o.landed_at_end, o.failsafes
    );
    assert!(o.flew, "{name}: never took off");
    assert!(
        o.track_max <= bound,
        "{name}: tracking max {} > {bound}",
        o.track_max
    );
    assert!(o.landed_at_end, "{name}: not landed at the end");
    assert_eq!(o.failsafes, 0, "{name}");
    assert!(o.est_pos_rms < 5e-3, "{name}: estimate RMS {}", o.est_pos_rms);
}

#[test]
fn hover_flight_takes_off_hovers_and_lands_on_track() {
    // GIVEN the hover mission, WHEN flown through every node with sensor noise,
    // THEN it takes off, tracks within 5 cm, lands, without a failsafe, and the estimate
    // stays within 5 mm RMS of the truth
    let o = fly("config/missions/hover.toml", None, 1.0);
    check("hover", &o, 0.05);
}

#[test]
fn climb_flights_of_both_vehicles_stay_on_track() {
    // GIVEN the minimum-time 1 m climb (planned for each vehicle), WHEN flown with take-off
    // and landing, THEN both track it (the fixed-pitch vehicle cannot brake harder than g:
    // its minimum-time plan is slower, its tracking looser)
    let o = fly("config/missions/climb-1m.toml", None, 1.0);
    check("climb VP", &o, 0.10);
    let o = fly(
        "config/missions/climb-1m.toml",
        Some("config/vehicles/acl-fixed-pitch.toml"),
        1.0,
    );
    check("climb FP", &o, 0.20);
}

#[test]
fn inverted_missions_roll_back_upright_and_land() {
    // GIVEN the missions that end inverted, WHEN flown, THEN the planner's roll back
    // upright brings the vehicle down on its feet, within 0.25 / 0.3 m of the reference
    let o = fly("config/missions/fig2-free-fall-inversion.toml", None, 1.0);
    check("fig2", &o, 0.25);
    let o = fly("config/missions/flip-180.toml", None, 1.0);
    check("flip", &o, 0.30);
}
