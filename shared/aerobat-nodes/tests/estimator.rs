//! The estimator node against synthetic, noise-free sensors whose truth is known in
//! closed form.

use aerobat_convert::prelude::*;
use aerobat_math::{Quat, Vec3};
use aerobat_messages::{
    AutopilotState, Header, Imu, Message, MocapPose, StateEstimate, AP_VALID_ATTITUDE, AP_VALID_IMU,
    AP_VALID_IMU_NEW, ESTIMATE_COASTING, ESTIMATE_DIVERGED, ESTIMATE_OK, ESTIMATE_UNINITIALISED,
};
use aerobat_nodes::estimator::{EstimatorConfig, EstimatorNode, EstimatorNodeState, ImuSource};
use aerobat_nodes::Node;
use aerobat_nodes::STEP_NS;

const G: f64 = 9.81;

fn node() -> EstimatorNode {
    EstimatorNode::new(&EstimatorConfig::default()).unwrap()
}

/// The truth of a vehicle at rest at `p0` until `t0`, then accelerating at `a`
/// (inertial), attitude fixed (heading `yaw`, upright).
#[derive(Clone, Copy)]
struct Motion {
    p0: Vec3,
    a: Vec3,
    t0: f64,
    yaw: f64,
}

impl Motion {
    fn pos(&self, t: f64) -> Vec3 {
        let s = (t - self.t0).max(0.0);
        self.p0 + 0.5 * self.a * s * s
    }
    fn vel(&self, t: f64) -> Vec3 {
        self.a * (t - self.t0).max(0.0)
    }
    fn q(&self) -> Quat {
        Quat::from_yaw(self.yaw)
    }
    /// Exact specific force in body axes: R^T (a + g e_z); upright, so the yaw rotation
    /// of the horizontal part.
    fn accel(&self, t: f64) -> Vec3 {
        let a = if t >= self.t0 { self.a } else { Vec3::zeros() };
        let (s, c) = self.yaw.sin_cos();
        Vec3::new(c * a.x + s * a.y, -s * a.x + c * a.y, a.z + G)
    }
}

/// The step protocol for one ms: the frames delivered at `k` (taken `latency_ms` earlier,
/// every 10 ms), then the IMU sample `k`.
fn step(n: &mut EstimatorNode, m: &Motion, k: u64, latency_ms: u64, seq: &mut u64) -> StateEstimate {
    let now = k * STEP_NS;
    if k >= latency_ms && (k - latency_ms).is_multiple_of(10) {
        let taken = (k - latency_ms) * STEP_NS;
        let t = taken as f64 * 1e-9;
        let f = MocapPose::new(Header::new(now, *seq), taken, &m.pos(t), &m.q());
        *seq += 1;
        n.on_mocap(&f).unwrap();
    }
    let t = now as f64 * 1e-9;
    n.on_imu(&Imu::new(Header::new(now, k), &Vec3::zeros(), &m.accel(t)))
        .unwrap()
}

#[test]
fn stationary_vehicle_is_estimated_exactly_and_uninitialised_until_the_first_frame() {
    // GIVEN a vehicle at rest at (1, -2, 0.5) with heading 0.3 rad, an exact IMU
    // ([0, 0, g], zero gyro) at 1 kHz and exact motion capture at 100 Hz, 10 ms late
    // WHEN the node runs the step protocol for 2 s
    // THEN before the first frame arrives (10 ms) every estimate says uninitialised with
    // zeros and an identity attitude; from then on it is OK and equals the truth to 1e-9
    // (exact inputs: nothing to filter); one estimate per IMU stamp, seq from 0.
    let m = Motion {
        p0: Vec3::new(1.0, -2.0, 0.5),
        a: Vec3::zeros(),
        t0: 0.0,
        yaw: 0.3,
    };
    let mut n = node();
    let mut mseq = 0;
    for k in 0..=2000u64 {
        let e = step(&mut n, &m, k, 10, &mut mseq);
        assert_eq!(e.header, Header::new(k * STEP_NS, k));
        e.validate().unwrap();
        if k < 10 {
            assert_eq!(e.status, ESTIMATE_UNINITIALISED, "k = {k}");
            assert_eq!((e.pos, e.vel, e.q), ([0.0; 3], [0.0; 3], [1.0, 0.0, 0.0, 0.0]));
            assert!(!e.is_usable());
        } else {
            assert_eq!(e.status, ESTIMATE_OK, "k = {k}");
            let pos = aerobat_messages::vec3(&e.pos);
            assert!((pos - m.p0).norm() < 1e-9, "k = {k}: {pos}");
            assert!(aerobat_messages::vec3(&e.vel).norm() < 1e-9);
            assert!(aerobat_messages::quat(&e.q).angle_to(&m.q()) < 1e-9);
            // the newest fused frame was taken 10 ms ago (or a bit more between frames)
            assert!(e.time_since_mocap >= 0.0099 && e.time_since_mocap <= 0.0191);
        }
    }
    assert_eq!(n.stats().mocap, 200);
}

#[test]
fn constant_acceleration_matches_half_a_t_squared_within_a_millimetre() {
    // GIVEN a vehicle at rest until 0.5 s, then accelerating at (0.8, -0.5, 0.3) m/s^2
    // (heading 1 rad), with exact IMU and motion capture (10 ms late)
    // WHEN the node runs to 3 s THEN the position matches p0 + a (t - t0)^2 / 2 within
    // 1 mm and the velocity a (t - t0) within 5 mm/s at every step after the start
    // (analytic truth; at 3 s the vehicle has moved 2.5 m).
    let m = Motion {
        p0: Vec3::new(0.0, 0.0, 1.0),
        a: Vec3::new(0.8, -0.5, 0.3),
        t0: 0.5,
        yaw: 1.0,
    };
    let mut n = node();
    let mut mseq = 0;
    let mut worst = 0.0f64;
    for k in 0..=3000u64 {
        let e = step(&mut n, &m, k, 10, &mut mseq);
        if k < 20 {
            continue;
        }
        let t = k as f64 * 1e-3;
        let dp = (aerobat_messages::vec3(&e.pos) - m.pos(t)).norm();
        let dv = (aerobat_messages::vec3(&e.vel) - m.vel(t)).norm();
        worst = worst.max(dp);
        assert!(dp < 1e-3, "t = {t}: position error {dp} m");
        assert!(dv < 5e-3, "t = {t}: velocity error {dv} m/s");
        assert_eq!(e.status, ESTIMATE_OK);
    }
    assert!((m.pos(3.0) - m.p0).norm() > 2.0, "the test must move the vehicle");
    assert!(worst > 0.0);
    eprintln!("worst position error {worst:e} m");
}

#[test]
fn invalid_inputs_are_refused_and_leave_the_node_as_it_was() {
    // GIVEN a node mid-flight, and a twin fed the same valid inputs
    // WHEN the first also gets a NaN IMU sample, an IMU stamp that goes back, a repeated
    // stamp, a NaN frame, a frame with a non-unit quaternion and a frame "taken" after it
    // was delivered
    // THEN each is refused with an error naming the problem, its state equals the twin's,
    // and the next valid inputs give bit-identical estimates on both.
    let m = Motion {
        p0: Vec3::new(0.2, 0.1, 0.0),
        a: Vec3::new(0.1, 0.0, 0.2),
        t0: 0.3,
        yaw: -0.5,
    };
    let (mut a, mut b) = (node(), node());
    let (mut sa, mut sb) = (0, 0);
    for k in 0..500 {
        step(&mut a, &m, k, 10, &mut sa);
        step(&mut b, &m, k, 10, &mut sb);
    }
    let now = 499 * STEP_NS;
    let mut bad = Imu::new(Header::new(now + STEP_NS, 0), &Vec3::zeros(), &m.accel(0.5));
    bad.gyro[1] = f64::NAN;
    let e = a.on_imu(&bad).unwrap_err().to_string();
    assert!(e.contains("gyro"), "{e}");
    let back = Imu::new(Header::new(now - STEP_NS, 0), &Vec3::zeros(), &m.accel(0.5));
    assert!(a.on_imu(&back).unwrap_err().to_string().contains("not after"));
    let same = Imu::new(Header::new(now, 0), &Vec3::zeros(), &m.accel(0.5));
    assert!(a.on_imu(&same).is_err());
    let mut f = MocapPose::new(Header::new(now, 0), now - 10 * STEP_NS, &m.p0, &m.q());
    f.position[0] = f64::NAN;
    assert!(a.on_mocap(&f).unwrap_err().to_string().contains("position"));
    let mut f = MocapPose::new(Header::new(now, 0), now - 10 * STEP_NS, &m.p0, &m.q());
    f.q = [0.5, 0.0, 0.0, 0.0];
    assert!(a.on_mocap(&f).unwrap_err().to_string().contains('q'));
    let f = MocapPose::new(Header::new(now, 0), now + STEP_NS, &m.p0, &m.q());
    assert!(a.on_mocap(&f).unwrap_err().to_string().contains("measured_ns"));
    // (the refusals are counted; everything else is as on the twin)
    assert_eq!(a.stats().imu_refused, 3);
    assert_eq!(a.stats().mocap_refused, 3);
    let (mut sta, stb) = (a.state(), b.state());
    sta.stats = stb.stats;
    assert_eq!(sta, stb);
    for k in 500..800 {
        let ea = step(&mut a, &m, k, 10, &mut sa);
        let eb = step(&mut b, &m, k, 10, &mut sb);
        assert_eq!(ea, eb);
        ea.validate().unwrap();
    }
}

#[test]
fn zero_latency_frames_wait_for_the_imu_sample_of_their_time() {
    // GIVEN motion capture without latency (a frame taken at t_k is delivered at t_k,
    // before the IMU sample t_k: the filter cannot fuse it yet)
    // WHEN the node runs the step protocol
    // THEN each frame waits in the queue and is fused right after the prediction to
    // t_k: the estimates equal those of a second node that is handed each frame only
    // after the IMU sample of its time (oracle), and the position is exact.
    let m = Motion {
        p0: Vec3::new(0.0, 1.0, 0.5),
        a: Vec3::new(-0.4, 0.2, 0.1),
        t0: 0.2,
        yaw: 2.0,
    };
    let (mut a, mut b) = (node(), node());
    let mut seq = 0;
    for k in 0..1000u64 {
        let ea = step(&mut a, &m, k, 0, &mut seq);
        // oracle: IMU first, then the frame of the same time
        let now = k * STEP_NS;
        let t = now as f64 * 1e-9;
        let mut eb = b
            .on_imu(&Imu::new(Header::new(now, k), &Vec3::zeros(), &m.accel(t)))
            .unwrap();
        if k % 10 == 0 {
            let f = MocapPose::new(Header::new(now, 0), now, &m.pos(t), &m.q());
            b.on_mocap(&f).unwrap();
            // the node's estimate after the fusion: the filter's state now
            let est = b.filter().estimate().unwrap();
            eb = StateEstimate::from_estimate(eb.header, &est, &b.filter().health());
        }
        assert_eq!(a.queued(), 0);
        assert_eq!(ea, eb, "k = {k}");
        if k >= 10 {
            assert!((aerobat_messages::vec3(&ea.pos) - m.pos(t)).norm() < 1e-3);
        }
    }
}

#[test]
fn frames_before_the_first_imu_sample_wait_and_initialise_the_filter() {
    // GIVEN a frame delivered before any IMU sample WHEN the first IMU sample reaches
    // its time THEN the frame initialises the filter (the estimate is OK at the frame's
    // position); a ninth waiting frame is refused (queue of 8).
    let mut n = node();
    let p = Vec3::new(3.0, 2.0, 1.0);
    let f = MocapPose::new(Header::new(0, 0), 0, &p, &Quat::IDENTITY);
    n.on_mocap(&f).unwrap();
    assert_eq!(n.queued(), 1);
    let e = n
        .on_imu(&Imu::new(
            Header::new(0, 0),
            &Vec3::zeros(),
            &Vec3::new(0.0, 0.0, G),
        ))
        .unwrap();
    assert_eq!(e.status, ESTIMATE_OK);
    assert_eq!(e.pos, [3.0, 2.0, 1.0]);
    assert_eq!(n.queued(), 0);
    for i in 1..=8u64 {
        let f = MocapPose::new(
            Header::new(i * 10 * STEP_NS, 0),
            i * 10 * STEP_NS,
            &p,
            &Quat::IDENTITY,
        );
        n.on_mocap(&f).unwrap();
    }
    let f = MocapPose::new(Header::new(90 * STEP_NS, 0), 90 * STEP_NS, &p, &Quat::IDENTITY);
    assert!(n.on_mocap(&f).unwrap_err().to_string().contains("wait"));
    assert_eq!(n.queued(), 8);
}

#[test]
fn divergence_is_reported_then_the_filter_reinitialises_from_the_next_frame() {
    // GIVEN a node at rest at the origin WHEN the motion capture suddenly reports the
    // vehicle 2 m away (every frame gated out as an outlier) THEN after
    // max_consecutive_rejections (25) frames the estimate says diverged once, then
    // uninitialised until the next frame re-initialises the filter at the new position
    // (coasting before that: no frame fused for more than 50 ms).
    let mut n = node();
    let m = Motion {
        p0: Vec3::zeros(),
        a: Vec3::zeros(),
        t0: 0.0,
        yaw: 0.0,
    };
    let jumped = Vec3::new(2.0, 0.0, 0.0);
    let mut statuses = Vec::new();
    let mut last = None;
    for k in 0..1000u64 {
        let now = k * STEP_NS;
        if k >= 10 && k % 10 == 0 {
            let p = if k < 500 { m.p0 } else { jumped };
            n.on_mocap(&MocapPose::new(
                Header::new(now, 0),
                now - 10 * STEP_NS,
                &p,
                &m.q(),
            ))
            .unwrap();
        }
        let e = n
            .on_imu(&Imu::new(Header::new(now, k), &Vec3::zeros(), &m.accel(0.0)))
            .unwrap();
        e.validate().unwrap();
        if statuses.last() != Some(&e.status) {
            statuses.push(e.status);
        }
        last = Some(e);
    }
    assert_eq!(
        statuses,
        vec![
            ESTIMATE_UNINITIALISED,
            ESTIMATE_OK,
            ESTIMATE_COASTING,
            ESTIMATE_DIVERGED,
            ESTIMATE_UNINITIALISED,
            ESTIMATE_OK
        ]
    );
    assert_eq!(n.stats().resets, 1);
    let e = last.unwrap();
    assert!((aerobat_messages::vec3(&e.pos) - jumped).norm() < 1e-6);
}

#[test]
fn state_and_restore_continue_bit_for_bit() {
    // GIVEN a node mid-manoeuvre with frames waiting in its queue (zero latency, saved
    // between a frame and the IMU sample of its time)
    // WHEN its state is saved (through TOML text), restored into a fresh node, and both
    // get the same inputs
    // THEN every later estimate is bit-identical to the un-interrupted node's (oracle),
    // sequence numbers included; a corrupt state is refused and leaves the node as it was.
    let m = Motion {
        p0: Vec3::new(0.0, 0.0, 1.0),
        a: Vec3::new(0.3, 0.7, -0.2),
        t0: 0.1,
        yaw: 0.4,
    };
    let mut a = node();
    let mut seq = 0;
    for k in 0..730u64 {
        step(&mut a, &m, k, 0, &mut seq);
    }
    // a frame taken at 730 ms delivered now: queued until the IMU sample 730
    let now = 730 * STEP_NS;
    a.on_mocap(&MocapPose::new(Header::new(now, 0), now, &m.pos(0.73), &m.q()))
        .unwrap();
    assert_eq!(a.queued(), 1);
    let text = toml::to_string(&a.state()).unwrap();
    let saved: EstimatorNodeState = toml::from_str(&text).unwrap();
    assert_eq!(saved, a.state());
    let mut b = node();
    let mut corrupt = saved.clone();
    corrupt.queue[0].sample.pos.x = f64::NAN;
    let fresh = b.state();
    assert!(b.restore(&corrupt).is_err());
    assert_eq!(b.state(), fresh);
    b.restore(&saved).unwrap();
    for k in 730..1500u64 {
        let now = k * STEP_NS;
        let t = now as f64 * 1e-9;
        if k > 730 && k % 10 == 0 {
            let f = MocapPose::new(Header::new(now, 0), now, &m.pos(t), &m.q());
            a.on_mocap(&f).unwrap();
            b.on_mocap(&f).unwrap();
        }
        let imu = Imu::new(Header::new(now, k), &Vec3::zeros(), &m.accel(t));
        let (ea, eb) = (a.on_imu(&imu).unwrap(), b.on_imu(&imu).unwrap());
        assert_eq!(ea, eb, "k = {k}");
        assert_eq!(ea.header.seq, k);
    }
}

#[test]
fn on_the_autopilots_imu_each_new_sample_is_integrated_once_and_the_sensor_topic_is_refused() {
    // GIVEN an estimator on the autopilot's IMU, and one on aerobat/imu, both fed the
    // same vehicle accelerating at 2 m/s^2 along x, its frames every 10 ms and its IMU
    // every 20 ms (a polled link); the autopilot's states also come between samples
    // (attitude only, or the same sample again without AP_VALID_IMU_NEW)
    let cfg = EstimatorConfig {
        imu_source: ImuSource::Autopilot,
        ..EstimatorConfig::default()
    };
    let mut on_autopilot = EstimatorNode::new(&cfg).unwrap();
    let mut on_sensor = node();
    let m = Motion {
        p0: Vec3::new(1.0, 2.0, 0.5),
        a: Vec3::new(2.0, 0.0, 0.0),
        t0: 0.1,
        yaw: 0.0,
    };
    let mut seq = 0;
    let mut estimates = 0;
    for k in 0..=400u64 {
        let now = k * STEP_NS;
        let t = now as f64 * 1e-9;
        if k % 10 == 0 {
            let f = MocapPose::new(Header::new(now, seq), now, &m.pos(t), &m.q());
            seq += 1;
            on_autopilot.on_mocap(&f).unwrap();
            on_sensor.on_mocap(&f).unwrap();
        }
        if k % 20 != 0 {
            continue;
        }
        let imu = Imu::new(Header::new(now, k), &Vec3::zeros(), &m.accel(t));
        let state = |valid: u8, stamp: u64| AutopilotState {
            header: Header::new(stamp, k),
            q: m.q().to_array(),
            gyro: imu.gyro,
            accel: imu.accel,
            valid,
            ..AutopilotState::default()
        };
        let mut out = Vec::new();
        let fresh = state(AP_VALID_ATTITUDE | AP_VALID_IMU | AP_VALID_IMU_NEW, now);
        on_autopilot
            .on_message(Message::AutopilotState(&fresh), &mut |msg| {
                if let Message::StateEstimate(e) = msg {
                    out.push(*e)
                }
            })
            .unwrap();
        for again in [
            state(AP_VALID_ATTITUDE, now + 1),
            state(AP_VALID_ATTITUDE | AP_VALID_IMU, now + 2),
        ] {
            on_autopilot
                .on_message(Message::AutopilotState(&again), &mut |_| {
                    panic!("answered a state without a new sample")
                })
                .unwrap();
        }
        let from_sensor = on_sensor.on_imu(&imu).unwrap();
        // THEN one estimate per new sample, at its stamp, and the same one the
        // sensor-fed filter gives for the same sample
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].header.stamp_ns, now);
        assert_eq!(out[0].pos, from_sensor.pos);
        assert_eq!(out[0].vel, from_sensor.vel);
        estimates += 1;
    }
    // AND it follows the motion (x = 1 + (0.4 - 0.1)^2 m at 0.4 s)
    assert_eq!(estimates, 21);
    let e = on_sensor
        .on_imu(&Imu::new(
            Header::new(401 * STEP_NS, 401),
            &Vec3::zeros(),
            &m.accel(0.401),
        ))
        .unwrap();
    assert!((e.pos[0] - m.pos(0.401).x).abs() < 0.01, "{:?}", e.pos);
    // AND aerobat/imu is refused by the autopilot-fed node, naming the topic
    let imu = Imu::new(Header::new(500 * STEP_NS, 500), &Vec3::zeros(), &m.accel(0.5));
    let err = on_autopilot
        .on_message(Message::Imu(&imu), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("aerobat/imu"), "{err}");
}
