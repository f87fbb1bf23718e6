//! The planner node: whole flights (lead-in, mission, roll back upright, landing) as one
//! trajectory, checked against independent oracles: the mission planned alone with
//! `aerobat-planner`, the time reverse of Fig. 2, the documented duration rule and the
//! polynomials evaluated by hand.

#![allow(clippy::needless_range_loop)] // axes and derivative orders index several arrays

use aerobat_convert::prelude::*;
use aerobat_messages::{
    Header, MissionRequest, Trajectory as TrajectoryMsg, TrajectorySegment, MAX_SEGMENTS, PLAN_INFEASIBLE,
    PLAN_INVALID, PLAN_OK,
};
use aerobat_nodes::planner::{
    join_pieces, Piece, PieceKind, PlanOutput, PlannerConfig, PlannerNode, SMOOTHSTEP_PEAK_SLOPE,
};
use aerobat_nodes::Node;
use aerobat_planner::{minimum_time, MinTimeOptions, Mission, Segment, Trajectory};
use aerobat_vehicle::VehicleConfig;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn vehicle(name: &str) -> VehicleConfig {
    VehicleConfig::load(root().join(format!("config/vehicles/{name}.toml"))).unwrap()
}

fn mission(name: &str) -> Mission {
    let text = std::fs::read_to_string(root().join(format!("config/missions/{name}.toml"))).unwrap();
    Mission::from_toml_str(&text).unwrap()
}

fn node(vehicle_name: &str) -> PlannerNode {
    PlannerNode::new(&vehicle(vehicle_name), &PlannerConfig::default(), [0.0, 0.0], 0.0).unwrap()
}

fn request(m: &Mission, id: u64, stamp_ns: u64) -> MissionRequest {
    MissionRequest::from_mission(Header::new(stamp_ns, id), id, m).unwrap()
}

/// Hand-written evaluation (independent of `aerobat_planner::poly`): derivative `k` (SI)
/// of axis `ax` of a message segment at `t` seconds after its start.
fn eval(s: &TrajectorySegment, ax: usize, k: usize, t: f64) -> f64 {
    let tau = t / s.duration;
    let mut acc = 0.0;
    for i in k..10 {
        let mut f = 1.0;
        for j in 0..k {
            f *= (i - j) as f64;
        }
        acc += s.coeffs[ax][i] * f * tau.powi((i - k) as i32);
    }
    acc / s.duration.powi(k as i32)
}

/// Derivatives 0..=4 of x, y, z, yaw at flight time `t` (s), by hand.
fn state(tr: &TrajectoryMsg, t: f64) -> [[f64; 5]; 4] {
    let segs = tr.used_segments();
    let i = segs.iter().rposition(|s| s.start <= t).unwrap_or(0);
    let s = &segs[i];
    let mut out = [[0.0; 5]; 4];
    for (ax, o) in out.iter_mut().enumerate() {
        for (k, v) in o.iter_mut().enumerate() {
            *v = eval(s, ax, k, (t - s.start).clamp(0.0, s.duration));
        }
    }
    out
}

fn ok(out: &PlanOutput) -> &TrajectoryMsg {
    assert_eq!(out.status.status, PLAN_OK, "{}", out.reason);
    out.trajectory.as_deref().expect("a trajectory with PLAN_OK")
}

/// Position and derivatives 1-4 continuous at every junction (left and right limits of
/// the two polynomials), relative to the size of the values.
fn assert_c4(tr: &TrajectoryMsg) {
    let segs = tr.used_segments();
    for w in 0..segs.len() - 1 {
        let (a, b) = (&segs[w], &segs[w + 1]);
        for ax in 0..4 {
            for k in 0..5 {
                let left = eval(a, ax, k, a.duration);
                let right = eval(b, ax, k, 0.0);
                assert!(
                    (left - right).abs() <= 1e-9 * (1.0 + left.abs()),
                    "junction {w}/{}: axis {ax}, derivative {k}: {left} vs {right}",
                    w + 1
                );
            }
        }
    }
}

fn assert_rest(s: &[[f64; 5]; 4], pos: [f64; 3]) {
    for ax in 0..3 {
        assert!(
            (s[ax][0] - pos[ax]).abs() < 1e-9,
            "axis {ax}: {} vs {}",
            s[ax][0],
            pos[ax]
        );
        // at rest: derivatives 1..4 zero up to the round-off of the polynomials (a
        // 0.25 s segment's snap carries about 1e-11 / T^4)
        for k in 1..5 {
            assert!(s[ax][k].abs() < 1e-6, "axis {ax} derivative {k} = {}", s[ax][k]);
        }
    }
}

fn mission_alone(m: &Mission, v: &VehicleConfig) -> Trajectory {
    let spec = m.path_spec(v.vehicle.gravity).unwrap();
    match m.timing.fixed_times() {
        Some(t) => spec.solve(t).unwrap(),
        None => {
            // with the thrust check the stack's planner is configured with
            let opts = MinTimeOptions {
                thrust_check: m
                    .timing
                    .thrust_check
                    .unwrap_or(PlannerConfig::default().thrust_check),
                ..MinTimeOptions::default()
            };
            minimum_time(&spec, &m.timing.planning_vehicle(&v.vehicle), &opts)
                .unwrap()
                .trajectory
        }
    }
}

#[test]
fn climb_1m_from_home_takes_off_flies_the_waypoints_and_lands() {
    // GIVEN the planner at home (0, 0) with the default config and the climb-1m mission
    let m = mission("climb-1m");
    let v = vehicle("acl-variable-pitch");
    let mut n = node("acl-variable-pitch");
    // WHEN it plans request 0 stamped 0
    let out = n.on_request(&PlannerNode::initial_request(&m).unwrap());
    let tr = ok(&out);
    // THEN the flight starts at (0, 0, 0) at rest, half a second after the stamp
    assert_eq!(tr.start_ns, 500_000_000);
    assert_eq!(tr.trajectory_id, 1);
    assert_rest(&state(tr, 0.0), [0.0, 0.0, 0.0]);
    // AND the take-off lasts max(1 s, 2.461 * 0.5 m / 0.5 m/s) (the documented rule)
    let t0 = SMOOTHSTEP_PEAK_SLOPE * 0.5 / 0.5;
    assert_eq!(out.pieces[0].kind, PieceKind::TakeOff);
    assert!((out.pieces[0].duration_s - t0).abs() < 1e-12);
    // AND its peak climb rate is climb_speed_mps (0.5 m/s) at mid-climb
    let peak = state(tr, t0 / 2.0)[2][1];
    assert!((peak - 0.5).abs() < 1e-9, "peak climb rate {peak}");
    // AND it passes every waypoint at the times of the mission planned alone
    let alone = mission_alone(&m, &v);
    let mut t = t0;
    for (k, wp) in m.waypoints.iter().enumerate() {
        let s = state(tr, t);
        for ax in 0..3 {
            assert!(
                (s[ax][0] - wp.position[ax]).abs() < 1e-9,
                "waypoint {k} axis {ax}"
            );
        }
        if k < alone.segments.len() {
            t += alone.segments[k].duration;
        }
    }
    // AND it ends at (0, 0, touchdown_z) at rest, upright, C^4 at every junction
    let end = tr.duration();
    assert_rest(
        &state(tr, end),
        [0.0, 0.0, PlannerConfig::default().touchdown_z_m],
    );
    assert_eq!(tr.used_segments().last().unwrap().sigma, 1.0);
    assert_c4(tr);
    let kinds: Vec<_> = out.pieces.iter().map(|p| p.kind).collect();
    assert_eq!(
        kinds,
        [PieceKind::TakeOff, PieceKind::Mission, PieceKind::Landing]
    );
    // AND the status says so
    assert_eq!(out.status.request_id, 0);
    assert_eq!(out.status.trajectory_id, 1);
    assert_eq!(out.status.segment_count, tr.segment_count);
    assert!((out.status.total_time - end).abs() < 1e-12);
    assert_eq!(tr.validate(), Ok(()));
}

#[test]
fn the_mission_part_equals_the_mission_planned_alone() {
    // GIVEN climb-1m (minimum time) and fig2 (fixed times) planned alone with the planner
    for name in ["climb-1m", "fig2-free-fall-inversion"] {
        let m = mission(name);
        let v = vehicle("acl-variable-pitch");
        let alone = mission_alone(&m, &v);
        // WHEN the node plans them as flights
        let out = node("acl-variable-pitch").on_request(&request(&m, 7, 0));
        let tr = ok(&out);
        let p = out.pieces.iter().find(|p| p.kind == PieceKind::Mission).unwrap();
        assert_eq!(p.segments, alone.segments.len());
        assert!((p.duration_s - alone.duration()).abs() < 1e-12);
        // THEN samples of the mission part, shifted by its start, match within 1e-9
        for i in 0..=400 {
            let t = alone.duration() * i as f64 / 400.0;
            let a = alone.sample(t);
            let f = state(tr, p.start_s + t);
            let want = [a.pos, a.vel, a.acc, a.jerk, a.snap];
            for (k, w) in want.iter().enumerate() {
                for ax in 0..3 {
                    assert!(
                        (f[ax][k] - w[ax]).abs() <= 1e-9 * (1.0 + w[ax].abs()),
                        "{name}: t {t}, axis {ax}, derivative {k}: {} vs {}",
                        f[ax][k],
                        w[ax]
                    );
                }
            }
            assert!((f[3][0] - a.yaw).abs() < 1e-9);
        }
        // AND sigma per segment is the mission's
        for (k, s) in alone.segments.iter().enumerate() {
            assert_eq!(tr.used_segments()[p.first_segment + k].sigma, s.sigma);
        }
    }
}

#[test]
fn fig2_ends_inverted_so_the_flight_rolls_back_upright_and_lands() {
    // GIVEN Fig. 2 (ends hovering inverted at (0.4, 0, 1), heading 90 deg)
    let m = mission("fig2-free-fall-inversion");
    let v = vehicle("acl-variable-pitch");
    let alone = mission_alone(&m, &v);
    // WHEN the node plans it
    let out = node("acl-variable-pitch").on_request(&request(&m, 3, 2_000_000_000));
    let tr = ok(&out);
    assert_eq!(tr.start_ns, 2_500_000_000);
    let kinds: Vec<_> = out.pieces.iter().map(|p| p.kind).collect();
    // THEN it takes off, flies the mission, rolls back upright and lands
    assert_eq!(
        kinds,
        [
            PieceKind::TakeOff,
            PieceKind::Mission,
            PieceKind::RollUpright,
            PieceKind::Landing
        ],
        "{}",
        out.reason
    );
    // AND the roll is the time reverse of Fig. 2 (positions equal at T - t, velocities
    // and jerks opposite, accelerations and snaps equal)
    let roll = out.pieces[2];
    let big_t = alone.duration();
    assert!((roll.duration_s - big_t).abs() < 1e-12);
    for i in 0..=200 {
        let t = big_t * i as f64 / 200.0;
        let a = alone.sample(big_t - t);
        let f = state(tr, roll.start_s + t);
        let want = [a.pos, -a.vel, a.acc, -a.jerk, a.snap];
        for (k, w) in want.iter().enumerate() {
            for ax in 0..3 {
                assert!(
                    (f[ax][k] - w[ax]).abs() <= 1e-8 * (1.0 + w[ax].abs()),
                    "t {t}, axis {ax}, derivative {k}: {} vs {}",
                    f[ax][k],
                    w[ax]
                );
            }
        }
    }
    // AND sigma: -1 on the mission's inverted segment and the roll's first, +1 on the last
    let segs = tr.used_segments();
    assert_eq!(segs[roll.first_segment].sigma, -1.0);
    assert_eq!(segs[roll.first_segment + 1].sigma, 1.0);
    assert_eq!(segs.last().unwrap().sigma, 1.0);
    // AND it lands below the roll's end (0, 0, 1), at rest, C^4 everywhere
    assert_rest(&state(tr, tr.duration()), [0.0, 0.0, -0.02]);
    assert_c4(tr);
    assert_eq!(out.status.reason(), "");
}

#[test]
fn a_free_fall_on_the_fixed_pitch_vehicle_is_infeasible_and_named() {
    // GIVEN the fixed-pitch vehicle (f_min 0.15 N per motor > 0)
    let mut n = node("acl-fixed-pitch");
    // WHEN it is asked for Fig. 2 (fixed times) and the flip (minimum time)
    for name in ["fig2-free-fall-inversion", "flip-180"] {
        let out = n.on_request(&request(&mission(name), 5, 0));
        // THEN PLAN_INFEASIBLE, the reason names waypoint 1 (the free-fall node), no trajectory
        assert_eq!(out.status.status, PLAN_INFEASIBLE, "{name}: {}", out.reason);
        assert!(out.trajectory.is_none());
        let r = out.status.reason();
        assert!(r.starts_with("waypoint 1: free fall"), "{r}");
        assert!(r.contains("0.60 N"), "{r}");
        assert!(r.len() <= 127);
        assert_eq!(out.status.trajectory_id, 0);
    }
    // AND the node has no flight: the next feasible plan takes off from home with id 1
    let out = n.on_request(&request(&mission("climb-1m"), 6, 0));
    assert_eq!(ok(&out).trajectory_id, 1);
    assert_eq!(out.status.header.seq, 2);
}

#[test]
fn a_request_with_nan_is_invalid_and_names_the_field() {
    // GIVEN climb-1m with a NaN in waypoint 1's z
    let mut req = request(&mission("climb-1m"), 9, 0);
    req.waypoints[1].position[2] = f64::NAN;
    // WHEN planned THEN PLAN_INVALID naming the field, no trajectory
    let out = node("acl-variable-pitch").on_request(&req);
    assert_eq!(out.status.status, PLAN_INVALID);
    assert!(out.trajectory.is_none());
    assert!(
        out.status.reason().contains("waypoints[1].position[2]"),
        "{}",
        out.reason
    );
    assert_eq!(out.status.request_id, 9);
    // AND a waypoint the planner refuses (sigma switch without free fall) is named too
    let mut req = request(&mission("climb-1m"), 10, 0);
    req.waypoints[2].sigma = -1;
    let out = node("acl-variable-pitch").on_request(&req);
    assert_eq!(out.status.status, PLAN_INVALID);
    assert!(
        out.status.reason().starts_with("waypoint 2: `sigma`"),
        "{}",
        out.reason
    );
}

#[test]
fn start_is_stamp_plus_delay_ids_increment_and_a_landed_vehicle_takes_off_again() {
    // GIVEN a planner with a 0.25 s plan delay and two requests, the second long after
    // the first flight has landed, from a mission displaced to (1, 2)
    let cfg = PlannerConfig {
        plan_delay_s: 0.25,
        ..Default::default()
    };
    let mut n = PlannerNode::new(&vehicle("acl-variable-pitch"), &cfg, [1.0, 2.0], 0.0).unwrap();
    let mut m = mission("climb-1m");
    for w in m.waypoints.iter_mut() {
        w.position[0] += 3.0;
    }
    // WHEN both are planned
    let a = n.on_request(&request(&m, 1, 1_000_000_000));
    let b = n.on_request(&request(&m, 2, 100_000_000_000));
    let (ta, tb) = (ok(&a), ok(&b));
    // THEN start = stamp + 0.25 s, ids 1 and 2, stamps and sequence numbers per output
    assert_eq!(ta.start_ns, 1_250_000_000);
    assert_eq!(tb.start_ns, 100_250_000_000);
    assert_eq!((ta.trajectory_id, tb.trajectory_id), (1, 2));
    assert_eq!((ta.request_id, tb.request_id), (1, 2));
    assert_eq!((ta.header.stamp_ns, ta.header.seq), (1_000_000_000, 0));
    assert_eq!((tb.header.stamp_ns, tb.header.seq), (100_000_000_000, 1));
    assert_eq!(
        (b.status.header.stamp_ns, b.status.header.seq),
        (100_000_000_000, 1)
    );
    // AND the first takes off from home (1, 2, 0), climbs, then traverses 2 m sideways
    assert_rest(&state(ta, 0.0), [1.0, 2.0, 0.0]);
    let kinds: Vec<_> = a.pieces.iter().map(|p| p.kind).collect();
    assert_eq!(
        kinds[..3],
        [PieceKind::TakeOff, PieceKind::Traverse, PieceKind::Mission]
    );
    let top = state(ta, a.pieces[0].duration_s);
    assert_rest(&top, [1.0, 2.0, 0.5]);
    // AND the second takes off from the ground below the first's end (3, 0, 0)
    assert_rest(&state(tb, 0.0), [3.0, 0.0, 0.0]);
    assert_eq!(b.pieces[0].kind, PieceKind::TakeOff);
    assert_c4(ta);
    assert_c4(tb);
    // AND a request older than the newest flight's is refused
    let c = n.on_request(&request(&m, 3, 50_000_000_000));
    assert_eq!(c.status.status, PLAN_INVALID);
    assert!(c.status.reason().contains("stamp_ns"), "{}", c.reason);
}

#[test]
fn a_request_during_a_flight_continues_the_reference_exactly() {
    // GIVEN a first flight started at 0.5 s (take-off of 2.46 s)
    let m = mission("climb-1m");
    let mut n = node("acl-variable-pitch");
    let a = n.on_request(&request(&m, 1, 0));
    let ta = *ok(&a);
    // WHEN a second request is stamped 1.0 s (start 1.5 s: 1 s into the climb, moving)
    let mut m2 = m.clone();
    for w in m2.waypoints.iter_mut() {
        w.position[1] += 0.5;
    }
    let b = n.on_request(&request(&m2, 2, 1_000_000_000));
    let tb = ok(&b);
    // THEN the new flight starts with a transition whose state at 0 is the old
    // reference's at 1.0 s, derivatives 0..4 of every axis
    assert_eq!(b.pieces[0].kind, PieceKind::Transition);
    let old = state(&ta, 1.0);
    let new = state(tb, 0.0);
    assert!(old[2][1] > 0.1, "the old reference is moving: {}", old[2][1]);
    assert_same_state(&old, &new);
    assert_c4(tb);
    assert_rest(&state(tb, b.pieces[1].start_s), [0.0, 0.5, 0.5]);
}

#[test]
fn more_than_max_segments_are_refused_with_a_reason() {
    // GIVEN 65 one-segment pieces (a mission request holds at most 31 segments, so the
    // node's flights stay below 64: the join is tested directly)
    let seg = Segment {
        start: 0.0,
        duration: 1.0,
        coeffs: [[0.0; 10]; 4],
        sigma: 1.0,
    };
    let piece = |kind| Piece {
        kind,
        trajectory: Trajectory {
            segments: vec![seg.clone()],
        },
    };
    let mut pieces = vec![piece(PieceKind::TakeOff)];
    pieces.extend((0..MAX_SEGMENTS).map(|_| piece(PieceKind::Mission)));
    // WHEN joined THEN refused, counting the segments
    let e = join_pieces(&pieces).unwrap_err();
    assert!(e.contains("65 segments") && e.contains("64"), "{e}");
    // AND 64 are joined, each starting where the previous ends
    let (tr, info) = join_pieces(&pieces[1..]).unwrap();
    assert_eq!(tr.segments.len(), 64);
    assert_eq!(info.len(), 64);
    for (k, s) in tr.segments.iter().enumerate() {
        assert_eq!(s.start, k as f64);
    }
}

#[test]
fn a_restored_node_plans_like_the_uninterrupted_one() {
    // GIVEN a node that flew one flight, and a fresh node restored from its state
    let m = mission("climb-1m");
    let mut a = node("acl-variable-pitch");
    let _ = a.on_request(&request(&m, 1, 0));
    let mut b = node("acl-variable-pitch");
    b.restore(a.state()).unwrap();
    // WHEN both plan the same next request (during the first flight)
    let req = request(&m, 2, 3_000_000_000);
    let (oa, ob) = (a.on_request(&req), b.on_request(&req));
    // THEN the outputs are identical
    assert_eq!(oa, ob);
    assert_eq!(ok(&oa).trajectory_id, 2);
    // AND a state with id counter 0 is refused, the node unchanged
    let mut bad = a.state();
    bad.next_trajectory_id = 0;
    assert!(b.restore(bad).is_err());
    assert_eq!(b.state(), a.state());
}

#[test]
fn without_landing_the_flight_ends_at_the_mission_end() {
    // GIVEN land = false
    let cfg = PlannerConfig {
        land: false,
        ..Default::default()
    };
    let mut n = PlannerNode::new(&vehicle("acl-variable-pitch"), &cfg, [0.0, 0.0], 0.0).unwrap();
    // WHEN climb-1m is planned THEN it ends hovering at its last waypoint
    let out = n.on_request(&request(&mission("climb-1m"), 1, 0));
    let tr = ok(&out);
    assert_eq!(out.pieces.last().unwrap().kind, PieceKind::Mission);
    assert_rest(&state(tr, tr.duration()), [0.0, 0.0, 1.5]);
}

#[test]
fn a_request_during_a_maneuver_at_the_bounds_finishes_it_first() {
    // GIVEN a first flight (take-off 2.46 s from 0.5 s, then the minimum-time climb at
    // the motor bounds) and a request stamped 3.0 s: it starts 3.0 s into that flight,
    // in the climb's braking, where no transition fits within the motor bounds
    let m = mission("climb-1m");
    let mut n = node("acl-variable-pitch");
    let ta = *ok(&n.on_request(&request(&m, 1, 0)));
    // WHEN planned
    let out = n.on_request(&request(&m, 2, 3_000_000_000));
    let tb = ok(&out);
    // THEN the flight first continues the old one up to its next rest (the climb's end,
    // 0.5 + 2.4609 + 0.7367 s), reproducing its reference exactly, then transitions
    let kinds: Vec<_> = out.pieces.iter().map(|p| p.kind).collect();
    assert_eq!(kinds[..2], [PieceKind::Continuation, PieceKind::Transition]);
    let climb_end = ta.used_segments()[3].start + ta.used_segments()[3].duration;
    let rest = out.pieces[0].duration_s;
    assert!((rest - (climb_end - 3.0)).abs() < 1e-9, "{rest}");
    for i in 0..=100 {
        let t = rest * i as f64 / 100.0;
        let (o, nw) = (state(&ta, 3.0 + t), state(tb, t));
        for ax in 0..4 {
            for k in 0..5 {
                assert!(
                    (o[ax][k] - nw[ax][k]).abs() <= 1e-9 * (1.0 + o[ax][k].abs()),
                    "t {t}, axis {ax}, derivative {k}: {} vs {}",
                    o[ax][k],
                    nw[ax][k]
                );
            }
        }
    }
    assert_rest(&state(tb, rest), [0.0, 0.0, 1.5]);
    assert_c4(tb);
}

/// A fixed-time rest-to-rest hop from (0, 0, 1) to (d, 0, 1) m in `t` s: one 9th-order
/// segment with both ends at rest to the 4th derivative, so the 9th-order smoothstep.
fn hop(d: f64, t: f64) -> Mission {
    Mission::from_toml_str(&format!(
        "name = \"hop\"\n[timing]\nmode = \"fixed\"\nsegment_times = [{t}]\n\
         [[waypoint]]\nposition = [0.0, 0.0, 1.0]\n[[waypoint]]\nposition = [{d}, 0.0, 1.0]\n"
    ))
    .unwrap()
}

fn node_with(cfg: &PlannerConfig) -> PlannerNode {
    PlannerNode::new(&vehicle("acl-variable-pitch"), cfg, [0.0, 0.0], 0.0).unwrap()
}

/// Peak of the smoothstep's second derivative `s'' = 2520 tau^3 (1 - tau)^3 (1 - 2 tau)`,
/// by dense evaluation.
fn smoothstep_peak_accel() -> f64 {
    (0..=100_000)
        .map(|k| {
            let u = k as f64 / 100_000.0;
            2520.0 * u.powi(3) * (1.0 - u).powi(3) * (1.0 - 2.0 * u)
        })
        .fold(0.0, f64::max)
}

#[test]
fn a_fixed_time_mission_truly_beyond_the_bounds_is_refused_unless_allowed() {
    // GIVEN a 3 m hop in 0.6 s: its peak acceleration d s''max / T^2 needs an average
    // motor thrust m |a + g| / 4 above f_max, so some motor is surely beyond it
    let v = vehicle("acl-variable-pitch").vehicle;
    let (d, t) = (3.0, 0.6);
    let a = d * smoothstep_peak_accel() / (t * t);
    let mean = v.mass * (a * a + v.gravity * v.gravity).sqrt() / 4.0;
    assert!(mean > 1.5 * v.actuator.f_max, "the oracle's premise: {mean} N");
    // WHEN planned with the default config THEN refused before flight, saying how to
    // fly it anyway
    let out = node("acl-variable-pitch").on_request(&request(&hop(d, t), 1, 0));
    assert_eq!(out.status.status, PLAN_INFEASIBLE, "{}", out.reason);
    assert!(out.reason.contains("passes the motor bounds"), "{}", out.reason);
    assert!(out.reason.contains("planner.allow_over_bounds"), "{}", out.reason);
    assert!(out.trajectory.is_none());
    // AND with planner.allow_over_bounds it is flown, with the note
    let cfg = PlannerConfig {
        allow_over_bounds: true,
        ..PlannerConfig::default()
    };
    let out = node_with(&cfg).on_request(&request(&hop(d, t), 2, 0));
    ok(&out);
    assert!(out.reason.contains("passes the motor bounds"), "{}", out.reason);
}

#[test]
fn the_speed_limit_and_the_geofence_refuse_flights_that_leave_them() {
    // GIVEN a 10 m hop in 4 s: the smoothstep peaks at 630/256 d / T = 6.15 m/s at mid
    // time and never passes x = 10 m (it is monotone)
    let (d, t) = (10.0, 4.0);
    let peak = 630.0 / 256.0 * d / t;
    let plan = |cfg: PlannerConfig| node_with(&cfg).on_request(&request(&hop(d, t), 3, 0));
    // WHEN the limit is just under the peak THEN refused, naming the limit; just over it
    // THEN flown
    let out = plan(PlannerConfig {
        max_speed_mps: peak - 0.05,
        ..PlannerConfig::default()
    });
    assert_eq!(out.status.status, PLAN_INFEASIBLE, "{}", out.reason);
    assert!(out.reason.contains("planner.max_speed_mps"), "{}", out.reason);
    ok(&plan(PlannerConfig {
        max_speed_mps: peak + 0.05,
        ..PlannerConfig::default()
    }));
    // WHEN the geofence ends 5 cm short of the far waypoint THEN refused, naming it;
    // 5 cm beyond THEN flown
    let fence = |x: f64| PlannerConfig {
        geofence_max_m: [x, 50.0, 30.0],
        ..PlannerConfig::default()
    };
    let out = plan(fence(d - 0.05));
    assert_eq!(out.status.status, PLAN_INFEASIBLE, "{}", out.reason);
    assert!(out.reason.contains("leaves the geofence"), "{}", out.reason);
    ok(&plan(fence(d + 0.05)));
    // AND a geofence that does not hold home is a config error naming the key
    let (key, why) = PlannerConfig {
        geofence_min_m: [1.0, -50.0, -0.5],
        ..PlannerConfig::default()
    }
    .validate()
    .unwrap_err();
    assert_eq!(key, "planner.geofence_min_m", "{why}");
}

#[test]
fn the_backflip_flagged_by_the_sampled_check_alone_is_flown_with_a_note() {
    // GIVEN backflip-360 (fixed times) whose predicted thrusts pass +-3 N (checked by
    // the planner's own thrust_extremes on the mission alone, with the stack's check)
    let m = mission("backflip-360");
    let v = vehicle("acl-variable-pitch");
    let ex = aerobat_planner::thrust_extremes_with(
        &mission_alone(&m, &v),
        &v.vehicle,
        32,
        PlannerConfig::default().thrust_check,
    )
    .unwrap();
    let beyond = ex.violation(&v.vehicle) > 1e-6;
    // (the sampled check's peak next to a free-fall node; the continuous check, which
    // decides refusals, finds it within the bounds)
    // WHEN planned THEN it is flown (as `aerobat plan` plans it) and the reason notes
    // the bounds exactly when the sampled check passes them
    let out = node("acl-variable-pitch").on_request(&request(&m, 4, 0));
    let tr = ok(&out);
    assert_eq!(
        out.status.reason().contains("passes the motor bounds"),
        beyond,
        "{}",
        out.reason
    );
    assert_eq!(tr.used_segments().last().unwrap().sigma, 1.0);
    assert_c4(tr);
}

/// The stack config with `bridge.backend = backend` and `extra` appended, on the
/// variable-pitch vehicle, loaded as the services load it.
fn stack_with(backend: &str, extra: &str) -> aerobat_nodes::LoadedStack {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("stack.toml");
    let vehicle = root().join("config/vehicles/acl-variable-pitch.toml");
    std::fs::write(
        &path,
        format!(
            "[stack]\nvehicle = {:?}\n[bridge]\nbackend = \"{backend}\"\n{extra}",
            vehicle.display().to_string()
        ),
    )
    .unwrap();
    aerobat_nodes::StackConfig::load(&path).unwrap()
}

const REVERSIBLE_MAP: &str = "[bridge.mavlink.thrust_map]\nnewtons = [-12.0, 12.0]\n\
                              normalised = [-1.0, 1.0]\nreversible = true\n";

#[test]
fn an_inverted_mission_on_a_backend_without_negative_thrust_is_refused_before_take_off() {
    // GIVEN the variable-pitch vehicle (motors reach -3 N) behind backends that cannot
    // pass a negative collective on: MAVLink with the default (clamped) thrust map, and
    // Betaflight (sticks for ANGLE mode)
    for backend in ["mavlink", "betaflight"] {
        let mut n = PlannerNode::from_stack(&stack_with(backend, "")).unwrap();
        // WHEN it is asked for missions with an inverted (sigma -1) segment
        for name in ["fig2-free-fall-inversion", "flip-180", "backflip-360"] {
            let out = n.on_request(&request(&mission(name), 1, 0));
            // THEN refused before any trajectory, naming the segment, the need and the backend
            assert_eq!(
                out.status.status, PLAN_INFEASIBLE,
                "{backend} {name}: {}",
                out.reason
            );
            assert!(out.trajectory.is_none());
            let r = &out.reason;
            assert!(r.starts_with("segment "), "{r}");
            assert!(
                r.contains("negative collective") && r.contains(&format!("`{backend}`")),
                "{r}"
            );
            // AND it fits the status message whole (what `aerobat fly` prints)
            assert_eq!(out.status.reason(), r.as_str());
        }
    }
    // AND with a reversible map (PX4 CA_R_REV, HeliQuad) the same Fig. 2 flight plans
    let mut n = PlannerNode::from_stack(&stack_with("mavlink", REVERSIBLE_MAP)).unwrap();
    let out = n.on_request(&request(&mission("fig2-free-fall-inversion"), 1, 0));
    ok(&out);
    // AND so it does on the simulator, which the planner of `new` plans for
    let out = node("acl-variable-pitch").on_request(&request(&mission("fig2-free-fall-inversion"), 1, 0));
    ok(&out);
}

const THREE_D: &str = "[bridge.betaflight.profile]\nthree_d = true\n";

#[test]
fn betaflight_in_3d_mode_plans_the_dive_but_nothing_beyond_its_mixer_and_angle_limit() {
    let text = std::fs::read_to_string(root().join("tests/missions/betaflight-dive.toml")).unwrap();
    let dive = Mission::from_toml_str(&text).unwrap();
    // GIVEN Betaflight in 3D mode on the variable-pitch vehicle
    let mut n = PlannerNode::from_stack(&stack_with("betaflight", THREE_D)).unwrap();
    // WHEN asked for the dive; THEN planned, and (by hand-written evaluation of the
    // message's polynomials) it falls faster than gravity while level: a + g points down,
    // which an upright vehicle flies only with a negative collective
    let out = n.on_request(&request(&dive, 1, 0));
    let tr = ok(&out);
    let g = vehicle("acl-variable-pitch").vehicle.gravity;
    let mut lowest = f64::INFINITY;
    for s in tr.used_segments() {
        for k in 0..=200 {
            let t = s.duration * k as f64 / 200.0;
            assert!(eval(s, 0, 2, t).abs() < 1e-6 && eval(s, 1, 2, t).abs() < 1e-6);
            lowest = lowest.min(eval(s, 2, 2, t) + g);
        }
    }
    assert!(lowest < -5.0, "a + g at least {lowest} m/s^2");
    // AND without 3D mode the same dive is refused as passing the motor bounds below
    // 0 N, naming the backend
    let mut one_way = PlannerNode::from_stack(&stack_with("betaflight", "")).unwrap();
    let out = one_way.on_request(&request(&dive, 1, 0));
    assert_eq!(out.status.status, PLAN_INFEASIBLE, "{}", out.reason);
    assert!(
        out.reason.contains("negative collective") && out.reason.contains("`betaflight`"),
        "{}",
        out.reason
    );
    // AND the 180 deg flip, whose negative collective 3D mode gives, is refused for its
    // tilt: ANGLE mode cannot be asked beyond angle_limit (60 deg)
    let out = n.on_request(&request(&mission("flip-180"), 2, 0));
    assert_eq!(out.status.status, PLAN_INFEASIBLE, "{}", out.reason);
    assert!(
        out.reason.contains("tilts") && out.reason.contains("60 deg"),
        "{}",
        out.reason
    );
    // AND a minimum-time yaw turn, whose plan drives two motors below 0 N under a
    // positive collective, is refused: the 3D mixer reverses all motors together
    let turn = Mission::from_toml_str(
        "name = \"turn\"\n[timing]\nmode = \"minimum-time\"\n\
         [[waypoint]]\nposition = [0.0, 0.0, 1.0]\n\
         [[waypoint]]\nposition = [0.0, 0.0, 1.0]\nyaw_deg = 180.0\n",
    )
    .unwrap();
    let out = n.on_request(&request(&turn, 3, 0));
    assert_eq!(out.status.status, PLAN_INFEASIBLE, "{}", out.reason);
    assert!(out.reason.contains("collective's direction"), "{}", out.reason);
}

#[test]
fn without_negative_thrust_every_plan_keeps_the_motors_at_or_above_zero() {
    // GIVEN a minimum-time half turn in yaw on the spot: the yaw moment is a thrust
    // difference (Eq. 4), so on the simulator the variable-pitch vehicle's plan drives
    // two motors below 0 N to turn fast
    let dash = Mission::from_toml_str(
        "name = \"turn\"\n[timing]\nmode = \"minimum-time\"\n\
         [[waypoint]]\nposition = [0.0, 0.0, 1.0]\n\
         [[waypoint]]\nposition = [0.0, 0.0, 1.0]\nyaw_deg = 180.0\n",
    )
    .unwrap();
    let v = vehicle("acl-variable-pitch").vehicle;
    let lowest = |n: &mut PlannerNode| {
        let out = n.on_request(&request(&dash, 1, 0));
        let tr = ok(&out).to_planner().unwrap();
        let ex = aerobat_planner::thrust_extremes_with(&tr, &v, 64, aerobat_planner::ThrustCheck::Continuous)
            .unwrap();
        (ex.min.thrust, tr.duration())
    };
    let (sim_low, sim_t) = lowest(&mut node("acl-variable-pitch"));
    assert!(
        sim_low < -0.05,
        "the oracle mission must need negative motor thrust: {sim_low}"
    );
    // WHEN the same turn is planned for Betaflight (motors clip at idle)
    let (bf_low, bf_t) = lowest(&mut PlannerNode::from_stack(&stack_with("betaflight", "")).unwrap());
    // THEN every motor stays at or above 0 N along the whole flight (continuous extremes),
    // and the flight is slower for it
    assert!(bf_low >= -1e-6, "{bf_low}");
    assert!(bf_t > sim_t, "{bf_t} vs {sim_t}");
}

#[test]
fn a_minimum_time_plan_that_passes_the_bounds_between_samples_is_planned_again_within_them() {
    // GIVEN the stack's planner (default: minimum time within the sampled bounds) and a
    // minimum-time 2 m dash, whose sampled optimum passes f_max between samples
    let dash = Mission::from_toml_str(
        "name = \"dash\"\n[timing]\nmode = \"minimum-time\"\n\
         [[waypoint]]\nposition = [0.0, 0.0, 1.0]\n[[waypoint]]\nposition = [2.0, 0.0, 1.0]\n",
    )
    .unwrap();
    let v = vehicle("acl-variable-pitch").vehicle;
    let alone = MinTimeOptions {
        thrust_check: aerobat_planner::ThrustCheck::Sampled,
        ..MinTimeOptions::default()
    };
    let sampled = minimum_time(&dash.path_spec(v.gravity).unwrap(), &v, &alone)
        .unwrap()
        .trajectory;
    let peak = |tr: &Trajectory, n: usize| {
        aerobat_planner::predicted_motor_thrusts(tr, &v, n)
            .unwrap()
            .iter()
            .flat_map(|(_, f)| *f)
            .fold(f64::MIN, f64::max)
    };
    assert!(
        peak(&sampled, 20_000) > v.actuator.f_max + 1e-6,
        "the oracle mission must pass f_max"
    );
    // WHEN the node plans it
    let out = node("acl-variable-pitch").on_request(&request(&dash, 1, 0));
    // THEN it is flown, and a dense evaluation (20 000 points per segment) of the whole
    // flight's motor thrusts stays within f_max to 1e-6 N
    let tr = ok(&out).to_planner().unwrap();
    let top = peak(&tr, 20_000);
    assert!(top <= v.actuator.f_max + 1e-6, "{top}");
}

/// Operator's command `code` (`COMMAND_*`) with request id `id` stamped `stamp_ns`.
fn command(code: u8, id: u64, stamp_ns: u64, force: bool) -> aerobat_messages::VehicleCommand {
    aerobat_messages::VehicleCommand::new(Header::new(stamp_ns, 0), id, code, force)
}

/// A flight whose reference moves sideways at 6.92 s: take-off to 1 m (0.5 to 5.42 s),
/// then a fixed-time 3 m hop in 3 s (the smoothstep's peak speed 2.46 m/s at its middle).
fn moving_flight() -> (PlannerNode, TrajectoryMsg) {
    let mut n = node("acl-variable-pitch");
    let first = *ok(&n.on_request(&request(&hop(3.0, 3.0), 1, 0)));
    (n, first)
}

/// The derivatives 0..=4 of the two states agree (relative 1e-9).
fn assert_same_state(a: &[[f64; 5]; 4], b: &[[f64; 5]; 4]) {
    for ax in 0..4 {
        for k in 0..5 {
            assert!(
                (a[ax][k] - b[ax][k]).abs() <= 1e-9 * (1.0 + a[ax][k].abs()),
                "axis {ax}, derivative {k}: {} vs {}",
                a[ax][k],
                b[ax][k]
            );
        }
    }
}

#[test]
fn hold_mid_flight_stops_where_a_constant_deceleration_would_and_hovers() {
    use aerobat_messages::COMMAND_HOLD;
    // GIVEN a flight moving sideways at 2.46 m/s at 6.92 s (the hop's middle)
    let (mut n, first) = moving_flight();
    let take_off = first.used_segments()[0].duration;
    let mid = 0.5 + take_off + 1.5;
    let old = state(&first, mid - 0.5);
    assert!(old[0][1] > 2.4, "moving: {}", old[0][1]);
    // WHEN a hold is stamped half a second (the plan delay) before it
    let out = n.on_command(&command(
        COMMAND_HOLD,
        5,
        ((mid - 0.5) * 1e9).round() as u64,
        false,
    ));
    let tr = ok(&out);
    // THEN the new flight is one stop piece that starts exactly on the old reference
    // (derivatives 0-4, evaluated by hand) and ends at rest at p + v T / 2, hovering
    assert_eq!(out.status.request_id, 5);
    assert_eq!(
        out.pieces.iter().map(|p| p.kind).collect::<Vec<_>>(),
        [PieceKind::Stop]
    );
    assert_eq!(tr.request_id, 5);
    assert_same_state(&old, &state(tr, 0.0));
    let t = tr.duration();
    assert!(t >= 1.0, "{t}");
    let want = [old[0][0] + old[0][1] * t / 2.0, old[1][0], old[2][0]];
    assert_rest(&state(tr, t), want);
    // AND the stop never goes back: the speed along x stays >= 0 (sampled by hand)
    for i in 0..=200 {
        let v = state(tr, t * i as f64 / 200.0)[0][1];
        assert!(v >= -1e-9, "backwards at {i}: {v}");
    }
}

#[test]
fn land_mid_flight_stops_then_lands_straight_down_below_the_stop() {
    use aerobat_messages::COMMAND_LAND;
    // GIVEN the same moving flight
    let (mut n, first) = moving_flight();
    let mid = 0.5 + first.used_segments()[0].duration + 1.5;
    // WHEN a land is stamped so that it starts at the hop's middle
    let out = n.on_command(&command(
        COMMAND_LAND,
        6,
        ((mid - 0.5) * 1e9).round() as u64,
        false,
    ));
    let tr = ok(&out);
    // THEN it stops, then lands at the stop's (x, y) on the touchdown height, C^4 all along
    let kinds: Vec<_> = out.pieces.iter().map(|p| p.kind).collect();
    assert_eq!(kinds, [PieceKind::Stop, PieceKind::Landing]);
    let stop = state(tr, out.pieces[1].start_s);
    let end = state(tr, tr.duration());
    assert_rest(
        &end,
        [stop[0][0], stop[1][0], PlannerConfig::default().touchdown_z_m],
    );
    assert_c4(tr);
    // AND a later mission takes off again from there (the landing ended on the ground)
    let later = ((mid + tr.duration() + 1.0) * 1e9) as u64;
    let again = n.on_request(&request(&mission("climb-1m"), 7, later));
    assert_eq!(again.pieces[0].kind, PieceKind::TakeOff);
    let a0 = state(ok(&again), 0.0);
    assert!(
        (a0[0][0] - stop[0][0]).abs() < 1e-9 && a0[2][0].abs() < 1e-12,
        "{a0:?}"
    );
}

#[test]
fn hold_and_land_on_the_ground_are_refused_and_a_bad_command_names_its_field() {
    use aerobat_messages::{COMMAND_HOLD, COMMAND_LAND};
    // GIVEN a planner that has not flown
    let mut n = node("acl-variable-pitch");
    for code in [COMMAND_HOLD, COMMAND_LAND] {
        // WHEN told to hold or land THEN refused as invalid, saying it is on the ground
        let out = n.on_command(&command(code, 3, 0, false));
        assert_eq!(out.status.status, PLAN_INVALID);
        assert!(out.reason.contains("on the ground"), "{}", out.reason);
        assert!(out.trajectory.is_none());
    }
    // AND an unknown code, or a forced land, is refused naming the field
    let mut bad = command(COMMAND_LAND, 3, 0, false);
    bad.command = 7;
    assert!(n.on_command(&bad).reason.contains("VehicleCommand.command"));
    let forced = command(COMMAND_LAND, 3, 0, true);
    assert!(n.on_command(&forced).reason.contains("VehicleCommand.force"));
    assert_eq!(n.state().next_trajectory_id, 1);
}

#[test]
fn disarm_is_done_on_the_ground_refused_in_the_air_and_forced_only_when_asked() {
    use aerobat_messages::COMMAND_DISARM;
    // GIVEN a planner on the ground WHEN disarmed THEN ok without a trajectory
    let mut n = node("acl-variable-pitch");
    let out = n.on_command(&command(COMMAND_DISARM, 2, 0, false));
    assert_eq!(out.status.status, PLAN_OK, "{}", out.reason);
    assert!(out.trajectory.is_none() && out.status.trajectory_id == 0);
    // GIVEN the moving flight: before its start and in the air a disarm is refused,
    // naming why and the way to force it, and the flight is kept
    let (mut n, first) = moving_flight();
    for stamp in [100_000_000, 6_000_000_000] {
        let out = n.on_command(&command(COMMAND_DISARM, 3, stamp, false));
        assert_eq!(out.status.status, PLAN_INFEASIBLE);
        assert!(out.reason.contains("force"), "{}", out.reason);
        assert_eq!(n.previous().unwrap().trajectory_id, first.trajectory_id);
    }
    // WHEN forced in the air at 6 s THEN done, the flight forgotten; AND the next mission
    // takes off from the ground below where the reference was (evaluated by hand)
    let at = state(&first, 6.0 - 0.5);
    let out = n.on_command(&command(COMMAND_DISARM, 4, 6_000_000_000, true));
    assert_eq!(out.status.status, PLAN_OK, "{}", out.reason);
    assert!(out.reason.contains("forced"), "{}", out.reason);
    assert!(n.previous().is_none());
    let next = n.on_request(&request(&mission("climb-1m"), 5, 7_000_000_000));
    assert_eq!(next.pieces[0].kind, PieceKind::TakeOff);
    let s0 = state(ok(&next), 0.0);
    assert!(
        (s0[0][0] - at[0][0]).abs() < 1e-9 && s0[2][0] == 0.0,
        "{s0:?} vs {at:?}"
    );
}
