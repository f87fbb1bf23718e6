//! The controller node against trajectories planned with `aerobat-planner`, with the
//! dynamics inversion (`aerobat_model::flatness::invert`) and a hand-stepped
//! `aerobat_control::OuterLoop` as oracles.

use aerobat_control::OuterLoop;
use aerobat_convert::prelude::*;
use aerobat_math::{FlatOutput, Quat, Vec3};
use aerobat_messages::{
    AttitudeCommand, Header, MissionRequest, PlanStatus, StateEstimate, Trajectory, ATTITUDE_MODE_FLY,
    ATTITUDE_MODE_IDLE, ESTIMATE_COASTING, ESTIMATE_DIVERGED, ESTIMATE_OK, ESTIMATE_UNINITIALISED,
    PLAN_INFEASIBLE, PLAN_OK, PLAN_PLANNING,
};
use aerobat_model::flatness;
use aerobat_nodes::controller::{ControllerConfig, ControllerNode, ControllerState, PlanWait};
use aerobat_nodes::STEP_NS;
use aerobat_planner::{PathSpec, Waypoint};
use aerobat_vehicle::VehicleConfig;

const MS: u64 = 1_000_000;
const LEAD: f64 = aerobat_vehicle::DEFAULT_FEEDFORWARD_LEAD;

fn vehicle() -> VehicleConfig {
    VehicleConfig::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/vehicles/acl-variable-pitch.toml"
    ))
    .unwrap()
}

/// A rest-to-rest vertical path from `z0` to `z1` (m) in `duration` (s) at x = y = 0.
fn vertical(z0: f64, z1: f64, duration: f64) -> aerobat_planner::Trajectory {
    let w = |z: f64| Waypoint {
        position: [0.0, 0.0, z],
        ..Default::default()
    };
    PathSpec::from_waypoints(&[w(z0), w(z1)], 9.81)
        .unwrap()
        .solve(&[duration])
        .unwrap()
}

fn message(t: &aerobat_planner::Trajectory, id: u64, request: u64, start_ns: u64) -> Trajectory {
    Trajectory::from_planner(Header::new(0, id), id, request, start_ns, t).unwrap()
}

/// The oracle's sampling rule (the one of `aerobat_flight::simulate`): the trajectory at
/// `t`, past its end the final position as a hover.
fn sample(t: &aerobat_planner::Trajectory, time: f64) -> FlatOutput {
    let d = t.duration();
    if time <= d {
        t.sample(time.max(0.0))
    } else {
        let s = t.sample(d);
        FlatOutput {
            t: time,
            ..FlatOutput::hover(s.pos, s.yaw)
        }
    }
}

/// Reference flown at trajectory time `time`: pos/vel/yaw at it, feed-forward `LEAD` later.
fn flown(t: &aerobat_planner::Trajectory, time: f64) -> FlatOutput {
    let r = sample(t, time);
    let a = sample(t, time + LEAD);
    FlatOutput {
        acc: a.acc,
        jerk: a.jerk,
        snap: a.snap,
        yaw_rate: a.yaw_rate,
        yaw_acc: a.yaw_acc,
        sigma: a.sigma,
        ..r
    }
}

fn secs(stamp: u64, start: u64) -> f64 {
    (stamp as f64 - start as f64) * 1e-9
}

/// An estimate at `stamp` on the trajectory (position and velocity of the sample, the
/// attitude of its dynamics inversion), offset by `dz` in z.
fn estimate_on(
    v: &VehicleConfig,
    t: &aerobat_planner::Trajectory,
    start: u64,
    stamp: u64,
    dz: f64,
) -> StateEstimate {
    let s = sample(t, secs(stamp, start));
    let q = flatness::invert(&s, &v.vehicle, v.control.position.free_fall_force)
        .map(|f| f.q)
        .unwrap_or(Quat::from_yaw(s.yaw));
    StateEstimate {
        header: Header::new(stamp, stamp / STEP_NS),
        pos: [s.pos.x, s.pos.y, s.pos.z + dz],
        vel: [s.vel.x, s.vel.y, s.vel.z],
        q: q.to_array(),
        status: ESTIMATE_OK,
        ..StateEstimate::default()
    }
}

/// A 1 m hover mission (what a mission request carries).
fn hover_mission() -> aerobat_planner::Mission {
    aerobat_planner::Mission::from_toml_str(
        "[timing]\nmode = \"fixed\"\nsegment_times = [4.0]\n\
         [[waypoint]]\nposition = [0.0, 0.0, 1.0]\n[[waypoint]]\nposition = [0.0, 0.0, 1.0]\nyaw_deg = 10.0\n",
    )
    .unwrap()
}

fn node(start_mission: bool) -> ControllerNode {
    ControllerNode::new(&vehicle(), &ControllerConfig::default(), 0.5, start_mission).unwrap()
}

#[test]
fn perfect_tracking_commands_the_thrust_of_the_dynamics_inversion() {
    // GIVEN the start mission pending (request 0, trajectory at 0.5 s), the planner's 1 m
    // climb in 2 s delivered at 0.1 s, and a perfect estimate (the reference itself) at
    // every 1 ms stamp
    // WHEN the node is stepped for 3.5 s
    // THEN commands come exactly on the 10 ms stamps (stamped like the estimate, seq from
    // 0), idle with zero thrust and the estimated attitude before 0.5 s, fly after, and
    // f_total equals m ||a_ref - g|| of flatness::invert on the reference 15 ms ahead
    // (feed-forward lead) within 1e-9 N at every step (the climb is upright); the
    // reference it flies is the trajectory's at stamp - start.
    let v = vehicle();
    let mut n = node(true);
    let climb = vertical(0.0, 1.0, 2.0);
    let start = 500 * MS;
    let msg = message(&climb, 1, 0, start);
    let mut seq = 0;
    let mut fly_steps = 0;
    for k in 0..=3500u64 {
        let stamp = k * STEP_NS;
        if k < 100 {
            assert_eq!(n.must_wait_for_plan(start), Some(0));
            assert_eq!(n.reference_at(stamp), None);
        }
        if k == 100 {
            n.on_trajectory(&msg).unwrap();
        }
        if k >= 100 {
            assert_eq!(n.must_wait_for_plan(stamp), None);
        }
        let e = estimate_on(&v, &climb, start, stamp, 0.0);
        assert_eq!(n.is_outer_step(stamp), k % 10 == 0);
        let c = n.on_estimate(&e).unwrap();
        if k % 10 != 0 {
            assert!(c.is_none(), "k = {k}");
            continue;
        }
        let c = c.unwrap();
        c.validate().unwrap();
        assert_eq!(c.header, Header::new(stamp, seq));
        seq += 1;
        if stamp < start {
            assert_eq!(c.mode, ATTITUDE_MODE_IDLE);
            assert_eq!((c.f_total, c.omega_d), (0.0, [0.0; 3]));
            assert_eq!(c.q_d, e.q);
            continue;
        }
        assert_eq!(c.mode, ATTITUDE_MODE_FLY, "k = {k}");
        let t = secs(stamp, start);
        let ahead = sample(&climb, t + LEAD);
        let oracle = flatness::invert(&ahead, &v.vehicle, 1.0).unwrap();
        let p = &v.vehicle;
        let by_hand = p.mass * (ahead.acc - Vec3::new(0.0, 0.0, -p.gravity)).norm();
        assert!((oracle.f_total - by_hand).abs() < 1e-12);
        assert!(
            (c.f_total - oracle.f_total).abs() < 1e-9,
            "t = {t}: {} vs {}",
            c.f_total,
            oracle.f_total
        );
        assert_eq!(c.sigma, 1.0);
        assert_eq!(c.held, 0);
        let r = n.reference_at(stamp).unwrap();
        assert_eq!(
            (r.pos, r.vel, r.acc),
            (sample(&climb, t).pos, sample(&climb, t).vel, ahead.acc)
        );
        fly_steps += 1;
    }
    // 0.5 s .. 3.5 s at 100 Hz; the climb ends in the air: no landing
    assert_eq!(fly_steps, 301);
    assert_eq!(n.stats().landings, 0);
    // the thrust varied: the test saw the climb's acceleration and braking
    let a_max = (0..200)
        .map(|i| climb.sample(i as f64 * 0.01).acc.z.abs())
        .fold(0.0, f64::max);
    assert!(a_max > 0.5, "{a_max}");
}

#[test]
fn commands_equal_a_hand_stepped_outer_loop_through_a_trajectory_switch() {
    // GIVEN a climb 0 -> 1 m (start 0.5 s, 2 s long) and a second climb 1 -> 1.5 m that
    // starts at 3 s where the first left the reference (the planner's smooth switch),
    // an estimate 5 mm below the reference (the integral and feedback work)
    // WHEN the node flies both
    // THEN every fly command equals, bit for bit, that of one OuterLoop stepped by hand
    // with the reference rule of aerobat_flight::simulate (pos/vel now, feed-forward
    // 15 ms ahead, final hover past the end), dt = 10 ms (the first nominal), never
    // reset at the switch (oracle).
    let v = vehicle();
    let mut n = node(false);
    let a = vertical(0.0, 1.0, 2.0);
    let b = vertical(1.0, 1.5, 1.5);
    let (sa, sb) = (500 * MS, 3000 * MS);
    n.on_trajectory(&message(&a, 1, 0, sa)).unwrap();
    let mut ol = OuterLoop::new(&v.vehicle, &v.control.position).unwrap();
    let mut compared = 0;
    for k in 0..=5000u64 {
        let stamp = k * STEP_NS;
        if k == 2000 {
            // delivered during the first trajectory: it waits for its start
            n.on_trajectory(&message(&b, 2, 5, sb)).unwrap();
            assert_eq!(n.next().unwrap().trajectory_id, 2);
        }
        let (traj, start) = if stamp >= sb { (&b, sb) } else { (&a, sa) };
        let e = estimate_on(&v, traj, start, stamp, -0.005);
        let Some(c) = n.on_estimate(&e).unwrap() else {
            continue;
        };
        if stamp < sa {
            assert_eq!(c.mode, ATTITUDE_MODE_IDLE);
            continue;
        }
        let r = flown(traj, secs(stamp, start));
        let oracle = ol.update(&e.to_control_state(), &r, 0.01).unwrap();
        let mut expect = AttitudeCommand::from_control(c.header, &oracle);
        expect.mode = ATTITUDE_MODE_FLY;
        assert_eq!(c, expect, "k = {k}");
        compared += 1;
    }
    assert_eq!(compared, 451);
    assert_eq!(n.active().unwrap().trajectory_id, 2);
    assert_eq!(n.stats().activations, 2);
    assert!(ol.state().integral.z != 0.0);
}

#[test]
fn landing_goes_idle_and_a_new_trajectory_starts_from_a_reset_loop() {
    // GIVEN a descent 1 m -> ground in 2 s (start 0) flown with an estimate 5 mm above
    // the reference (so the loop's integral is not zero at touchdown)
    // WHEN the trajectory ends with the estimate on the ground (z = 5 mm < 30 mm) at rest
    // THEN the commands are fly up to the end, idle (zero thrust) at every step after it,
    // and one landing is counted; a take-off trajectory starting at 3 s is flown from
    // 3 s on, its first command equal to that of a fresh node given only the take-off
    // (oracle: the loop restarts from zero memory and the nominal dt).
    let v = vehicle();
    let mut n = node(false);
    let down = vertical(1.0, 0.0, 2.0);
    let up = vertical(0.0, 1.0, 2.0);
    n.on_trajectory(&message(&down, 1, 0, 0)).unwrap();
    for k in (0..=2990u64).step_by(10) {
        let stamp = k * STEP_NS;
        let e = estimate_on(&v, &down, 0, stamp, 0.005);
        let c = n.on_estimate(&e).unwrap().unwrap();
        let want = if stamp <= 2000 * MS {
            ATTITUDE_MODE_FLY
        } else {
            ATTITUDE_MODE_IDLE
        };
        assert_eq!(c.mode, want, "k = {k}");
        if want == ATTITUDE_MODE_IDLE {
            assert_eq!(c.f_total, 0.0);
        }
    }
    assert_eq!(n.stats().landings, 1);
    assert!(!n.is_flying());
    n.on_trajectory(&message(&up, 2, 3, 3000 * MS)).unwrap();
    let e = estimate_on(&v, &up, 3000 * MS, 3000 * MS, 0.005);
    let c = n.on_estimate(&e).unwrap().unwrap();
    let mut fresh = node(false);
    fresh.on_trajectory(&message(&up, 2, 3, 3000 * MS)).unwrap();
    let f = fresh.on_estimate(&e).unwrap().unwrap();
    assert_eq!(c.mode, ATTITUDE_MODE_FLY);
    assert_eq!(
        (c.q_d, c.omega_d, c.f_total, c.sigma, c.held),
        (f.q_d, f.omega_d, f.f_total, f.sigma, f.held)
    );
    assert!(n.is_flying());
}

#[test]
fn a_trajectory_that_ends_in_the_air_never_lands_even_near_the_ground() {
    // GIVEN a descent from 1 m to 5 cm (above landed_height_m = 3 cm) WHEN flown past its
    // end with the estimate on its final point THEN the controller keeps flying (hover).
    let v = vehicle();
    let mut n = node(false);
    let t = vertical(1.0, 0.05, 1.0);
    n.on_trajectory(&message(&t, 1, 0, 0)).unwrap();
    for k in (0..=3000u64).step_by(10) {
        let c = n
            .on_estimate(&estimate_on(&v, &t, 0, k * MS, 0.0))
            .unwrap()
            .unwrap();
        assert_eq!(c.mode, ATTITUDE_MODE_FLY);
    }
    assert_eq!(n.stats().landings, 0);
}

#[test]
fn an_unusable_estimate_repeats_the_last_command_in_flight_and_idles_on_the_ground() {
    // GIVEN a node with nothing to fly WHEN the estimate is uninitialised THEN idle with an
    // identity attitude. GIVEN a node flying a climb WHEN an estimate says diverged THEN
    // the last command is repeated with the new stamp and held = 1 (counted); coasting is
    // usable; the next good step integrates over the 20 ms since the last update (oracle:
    // a hand-stepped OuterLoop).
    let v = vehicle();
    let mut n = node(false);
    let climb = vertical(0.0, 1.0, 2.0);
    let mut e = estimate_on(&v, &climb, 0, 0, 0.0);
    e.status = ESTIMATE_UNINITIALISED;
    e.q = Quat::from_yaw(0.7).to_array();
    let c = n.on_estimate(&e).unwrap().unwrap();
    assert_eq!((c.mode, c.q_d), (ATTITUDE_MODE_IDLE, [1.0, 0.0, 0.0, 0.0]));
    n.on_trajectory(&message(&climb, 1, 0, 100 * MS)).unwrap();
    let mut ol = OuterLoop::new(&v.vehicle, &v.control.position).unwrap();
    let mut last = None;
    for k in (100..=600u64).step_by(10) {
        let stamp = k * MS;
        let mut e = estimate_on(&v, &climb, 100 * MS, stamp, 0.002);
        if k == 300 {
            e.status = ESTIMATE_DIVERGED;
        }
        if k == 400 {
            e.status = ESTIMATE_COASTING;
        }
        let c = n.on_estimate(&e).unwrap().unwrap();
        if k == 300 {
            let prev: AttitudeCommand = last.unwrap();
            assert_eq!(c.header.stamp_ns, stamp);
            assert_eq!(c.header.seq, prev.header.seq + 1);
            assert_eq!(c.held, 1);
            assert_eq!(
                (c.q_d, c.omega_d, c.f_total, c.mode),
                (prev.q_d, prev.omega_d, prev.f_total, ATTITUDE_MODE_FLY)
            );
            continue;
        }
        let dt = if k == 310 { 0.02 } else { 0.01 };
        let o = ol
            .update(&e.to_control_state(), &flown(&climb, secs(stamp, 100 * MS)), dt)
            .unwrap();
        assert_eq!(c.f_total, o.f_total, "k = {k}");
        assert_eq!(c.q_d, o.q_d.to_array());
        last = Some(c);
    }
    assert_eq!(n.stats().unusable_estimates, 1);
}

#[test]
fn must_wait_for_plan_names_the_request_until_its_answer_is_in() {
    let v = vehicle();
    // GIVEN no start mission WHEN asked at any stamp THEN nothing to wait for.
    let n = node(false);
    assert_eq!(n.must_wait_for_plan(0), None);
    assert_eq!(n.must_wait_for_plan(u64::MAX), None);
    // GIVEN the start mission (request 0 stamped 0, plan delay 0.5 s)
    // THEN nothing to wait for before 0.5 s, request 0 from 0.5 s on; a PLANNING status
    // changes nothing; an OK status leaves the trajectory to wait for; the trajectory
    // clears it.
    let mut n = node(true);
    assert_eq!(n.must_wait_for_plan(499 * MS), None);
    assert_eq!(n.must_wait_for_plan(500 * MS), Some(0));
    let status = |req: u64, code: u8, traj: u64, why: &str| {
        PlanStatus::new(
            Header::new(0, 0),
            req,
            code,
            traj,
            if code == PLAN_OK { 2.0 } else { 0.0 },
            if code == PLAN_OK { 1 } else { 0 },
            why,
        )
    };
    n.on_plan_status(&status(0, PLAN_PLANNING, 0, "")).unwrap();
    assert_eq!(n.plan_wait(500 * MS), Some(PlanWait::Status(0)));
    n.on_plan_status(&status(0, PLAN_OK, 1, "")).unwrap();
    assert_eq!(n.plan_wait(500 * MS), Some(PlanWait::Trajectory(0)));
    let climb = vertical(0.0, 1.0, 2.0);
    n.on_trajectory(&message(&climb, 1, 0, 500 * MS)).unwrap();
    assert_eq!(n.must_wait_for_plan(500 * MS), None);
    // fly it a little
    for k in (0..=1000u64).step_by(10) {
        n.on_estimate(&estimate_on(&v, &climb, 500 * MS, k * MS, 0.0))
            .unwrap();
    }
    // GIVEN a mission request 7 stamped 2 s THEN request 7 from 2.5 s on; an INFEASIBLE
    // answer clears it and the node keeps flying its trajectory.
    let hover = hover_mission();
    let req = |id: u64, stamp: u64| MissionRequest::from_mission(Header::new(stamp, 0), id, &hover).unwrap();
    n.on_mission_request(&req(7, 2000 * MS)).unwrap();
    assert_eq!(n.must_wait_for_plan(2499 * MS), None);
    assert_eq!(n.must_wait_for_plan(2500 * MS), Some(7));
    n.on_plan_status(&status(7, PLAN_INFEASIBLE, 0, "beyond the motor bounds"))
        .unwrap();
    assert_eq!(n.must_wait_for_plan(2500 * MS), None);
    assert_eq!(n.active().unwrap().trajectory_id, 1);
    assert!(n.is_flying());
    // GIVEN requests 8 (3 s) and 9 (4 s) pending THEN the earlier is waited for first;
    // an OK for 9 (8's answer lost) means 8 was answered before: only 9's trajectory is
    // left.
    n.on_mission_request(&req(8, 3000 * MS)).unwrap();
    n.on_mission_request(&req(9, 4000 * MS)).unwrap();
    assert_eq!(n.must_wait_for_plan(5000 * MS), Some(8));
    n.on_plan_status(&status(9, PLAN_OK, 4, "")).unwrap();
    assert_eq!(n.plan_wait(5000 * MS), Some(PlanWait::Trajectory(9)));
    // a timed-out wait is given up
    assert!(n.give_up_plan(9));
    assert_eq!(n.must_wait_for_plan(u64::MAX), None);
    assert_eq!(n.stats().plans_given_up, 1);
    // an invalid request is refused and not remembered
    let mut bad = req(10, 0);
    bad.waypoint_count = 1;
    assert!(n
        .on_mission_request(&bad)
        .unwrap_err()
        .to_string()
        .contains("waypoint_count"));
    assert_eq!(n.must_wait_for_plan(u64::MAX), None);
}

#[test]
fn outer_steps_fall_on_multiples_in_lockstep_and_on_new_periods_in_real_time() {
    // GIVEN stamps 3, 7, 10, 12, 15, 20, 21, 29, 35 ms WHEN stepped THEN lock-step steps on
    // 10 and 20 only; real time on the first stamp of each 10 ms period: 3, 10, 20, 35.
    let stamps = [3u64, 7, 10, 12, 15, 20, 21, 29, 35];
    let v = vehicle();
    let climb = vertical(0.0, 1.0, 2.0);
    for (realtime, want) in [(false, vec![10, 20]), (true, vec![3, 10, 20, 35])] {
        let mut n = node(false).with_realtime(realtime);
        let mut got = vec![];
        for s in stamps {
            if n.on_estimate(&estimate_on(&v, &climb, 0, s * MS, 0.0))
                .unwrap()
                .is_some()
            {
                got.push(s);
            }
        }
        assert_eq!(got, want, "realtime = {realtime}");
    }
}

#[test]
fn invalid_inputs_are_refused_and_the_state_is_kept() {
    // GIVEN a flying node WHEN it gets a NaN estimate, a trajectory with a zero-length
    // segment THEN both are refused naming the field, and its state is unchanged.
    let v = vehicle();
    let mut n = node(false);
    let climb = vertical(0.0, 1.0, 2.0);
    n.on_trajectory(&message(&climb, 1, 0, 0)).unwrap();
    for k in (0..=500u64).step_by(10) {
        n.on_estimate(&estimate_on(&v, &climb, 0, k * MS, 0.01)).unwrap();
    }
    let before = n.state();
    let mut e = estimate_on(&v, &climb, 0, 510 * MS, 0.0);
    e.vel[2] = f64::NAN;
    assert!(n.on_estimate(&e).unwrap_err().to_string().contains("vel"));
    let mut t = message(&climb, 2, 0, 600 * MS);
    t.segments[0].duration = 0.0;
    assert!(n.on_trajectory(&t).unwrap_err().to_string().contains("duration"));
    assert_eq!(n.state(), before);
}

#[test]
fn state_and_restore_continue_bit_for_bit() {
    // GIVEN a node mid-flight with a next trajectory waiting and a request pending
    // WHEN its state is saved (through TOML text) and restored into a fresh node, and
    // both get the same estimates THEN every later command is identical to the
    // un-interrupted node's (oracle), through the switch; a corrupt state is refused.
    let v = vehicle();
    let mut a = node(true);
    let climb = vertical(0.0, 1.0, 2.0);
    let more = vertical(1.0, 1.5, 1.0);
    a.on_trajectory(&message(&climb, 1, 0, 500 * MS)).unwrap();
    for k in (0..=1500u64).step_by(10) {
        a.on_estimate(&estimate_on(&v, &climb, 500 * MS, k * MS, -0.01))
            .unwrap();
    }
    a.on_trajectory(&message(&more, 2, 3, 2600 * MS)).unwrap();
    let hover = hover_mission();
    a.on_mission_request(&MissionRequest::from_mission(Header::new(1500 * MS, 0), 4, &hover).unwrap())
        .unwrap();
    let text = toml::to_string(&a.state()).unwrap();
    let saved: ControllerState = toml::from_str(&text).unwrap();
    assert_eq!(saved, a.state());
    let mut b = node(false);
    let mut corrupt = saved.clone();
    corrupt.outer.integral.x = 1e3;
    assert!(b.restore(&corrupt).is_err());
    b.restore(&saved).unwrap();
    assert_eq!(b.must_wait_for_plan(2000 * MS), Some(4));
    for k in 1501..=4000u64 {
        let stamp = k * MS;
        let (t, s) = if stamp >= 2600 * MS {
            (&more, 2600 * MS)
        } else {
            (&climb, 500 * MS)
        };
        let e = estimate_on(&v, t, s, stamp, -0.01);
        assert_eq!(a.on_estimate(&e).unwrap(), b.on_estimate(&e).unwrap(), "k = {k}");
    }
    assert_eq!(b.active().unwrap().trajectory_id, 2);
}

#[test]
fn a_disarm_the_planner_allows_idles_at_the_next_step_and_a_refused_one_flies_on() {
    use aerobat_messages::{VehicleCommand, COMMAND_DISARM};
    // GIVEN a controller flying a 1 m climb from 0 s
    let v = vehicle();
    let mut n = node(false);
    let climb = vertical(0.0, 1.0, 4.0);
    n.on_trajectory(&message(&climb, 1, 0, 0)).unwrap();
    let fly = |n: &mut ControllerNode, ms: u64| {
        n.on_estimate(&estimate_on(&v, &climb, 0, ms * MS, 0.0))
            .unwrap()
            .unwrap()
    };
    assert_eq!(fly(&mut n, 1000).mode, ATTITUDE_MODE_FLY);
    // WHEN a disarm stamped 1.0 s comes THEN its status is waited for from its own stamp
    // (no plan delay)
    let cmd = |id| VehicleCommand::new(Header::new(1000 * MS, 0), id, COMMAND_DISARM, false);
    n.on_vehicle_command(&cmd(8)).unwrap();
    assert_eq!(n.plan_wait(1010 * MS), Some(PlanWait::Status(8)));
    // AND refused by the planner, the flight goes on
    let refused = PlanStatus::new(Header::new(1000 * MS, 0), 8, PLAN_INFEASIBLE, 0, 0.0, 0, "flying");
    n.on_plan_status(&refused).unwrap();
    assert_eq!(n.plan_wait(1010 * MS), None);
    assert_eq!(fly(&mut n, 1010).mode, ATTITUDE_MODE_FLY);
    // AND allowed (a forced one), every later step is idle with zero thrust
    n.on_vehicle_command(&cmd(9)).unwrap();
    let allowed = PlanStatus::new(Header::new(1000 * MS, 0), 9, PLAN_OK, 0, 0.0, 0, "disarmed");
    n.on_plan_status(&allowed).unwrap();
    for ms in (1020..1100).step_by(10) {
        let c = fly(&mut n, ms);
        assert_eq!((c.mode, c.f_total), (ATTITUDE_MODE_IDLE, 0.0), "{ms} ms");
    }
    assert!(!n.is_flying());
    assert_eq!(n.stats().disarms, 1);
}
