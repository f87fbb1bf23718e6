//! The Foxglove view of a flight: the bus messages the recorder drains, turned into the
//! Foxglove standard schemas (protobuf, from the `foxglove` SDK crate) that its 3D, plot
//! and raw-message panels understand, thinned to display rates. The recorder writes them
//! into the MCAP file beside the raw topics and, with `[viewer] listen`, serves the same
//! bytes live ([`crate::live`]).
//!
//! Frames (`world` is the inertial frame of the stack, z up, m):
//! * `world -> body`: the simulator's truth (the mocap pose when no simulator runs);
//! * `world -> estimate`: the state estimate.
//!
//! The topic names are declared once, in [`FOXGLOVE_TOPICS`].

use aerobat_convert::prelude::*;
use aerobat_math::Quat;
use aerobat_messages::{
    with_message, AttitudeCommand, Message, MocapPose, MotorCommand, SimTruth, StateEstimate, Trajectory,
};
use foxglove::messages::{
    line_primitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive,
    Point3, Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::{Encode, Schema};

/// Frame transforms `world -> body` and `world -> estimate` (`foxglove.FrameTransforms`),
/// [`POSE_PERIOD_NS`].
pub const TF: &str = "foxglove/tf";
/// The vehicle drawn to scale in `body`: arms, hub and four rotor discs coloured by the
/// commanded motor thrust (`foxglove.SceneUpdate`), [`POSE_PERIOD_NS`].
pub const VEHICLE: &str = "foxglove/vehicle";
/// The planned trajectory and the flown path as line strips and the mission's waypoints
/// as spheres, in `world` (`foxglove.SceneUpdate`), [`PATH_PERIOD_NS`] and at once when a
/// new plan or mission arrives.
pub const PATHS: &str = "foxglove/paths";
/// The attitude command `q_d` drawn at the estimated position (`foxglove.PoseInFrame`),
/// [`POSE_PERIOD_NS`].
pub const ATTITUDE_COMMAND: &str = "foxglove/attitude_command";
/// Estimate minus truth of the position, m (`foxglove.Vector3`), [`POSE_PERIOD_NS`];
/// only when a simulator publishes its truth.
pub const ESTIMATE_ERROR: &str = "foxglove/estimate_error";

/// Roll, pitch, yaw of the body (truth, else mocap), deg, Z-Y-X Euler angles as x, y, z
/// (`foxglove.Vector3`), [`POSE_PERIOD_NS`]: the Plot panel cannot take them from a
/// quaternion array.
pub const ATTITUDE: &str = "foxglove/attitude";

/// One Foxglove topic: its name and its schema (protobuf, from the SDK).
pub struct FoxgloveTopic {
    /// Topic name.
    pub name: &'static str,
    /// The SDK's schema (`foxglove.NAME`, protobuf descriptor set).
    pub schema: fn() -> Option<Schema>,
}

/// Every Foxglove topic the recorder writes and serves, in [`Out::topic`] order.
pub const FOXGLOVE_TOPICS: [FoxgloveTopic; 6] = [
    FoxgloveTopic {
        name: TF,
        schema: FrameTransforms::get_schema,
    },
    FoxgloveTopic {
        name: VEHICLE,
        schema: SceneUpdate::get_schema,
    },
    FoxgloveTopic {
        name: PATHS,
        schema: SceneUpdate::get_schema,
    },
    FoxgloveTopic {
        name: ATTITUDE_COMMAND,
        schema: PoseInFrame::get_schema,
    },
    FoxgloveTopic {
        name: ESTIMATE_ERROR,
        schema: Vector3::get_schema,
    },
    FoxgloveTopic {
        name: ATTITUDE,
        schema: Vector3::get_schema,
    },
];

/// The message encoding of every Foxglove topic.
pub const FOXGLOVE_ENCODING: &str = "protobuf";

/// Period of the pose-rate topics (tf, vehicle, attitude command, estimate error), ns of
/// stack time (50 Hz: smooth in the 3D panel, 2 % of the 1 kHz truth).
pub const POSE_PERIOD_NS: u64 = 20_000_000;
/// Period of the paths topic, ns of stack time (2 Hz: the flown path grows slowly).
pub const PATH_PERIOD_NS: u64 = 500_000_000;
/// Spacing of the flown path's points, ns of stack time (20 Hz).
pub const FLOWN_SPACING_NS: u64 = 50_000_000;
/// Spacing of the planned trajectory's samples, s of trajectory time.
pub const PLAN_SPACING_S: f64 = 0.02;
/// Most points kept of the flown path; beyond, every other one is dropped and the
/// spacing doubles (a long flight keeps its whole shape at a coarser grain).
pub const MAX_FLOWN_POINTS: usize = 4096;
/// Most samples of a planned trajectory (a longer one is sampled more coarsely).
pub const MAX_PLAN_POINTS: usize = 2048;

/// Rotor disc radius as a fraction of the arm (the vehicle file gives the arm, not the
/// propeller: 0.5 arm is the common proportion, discs of neighbouring rotors just clear).
const ROTOR_RADIUS_PER_ARM: f64 = 0.5;

/// One encoded Foxglove message: topic index in [`FOXGLOVE_TOPICS`], stamp (ns), bytes.
pub struct Out<'a> {
    /// Index in [`FOXGLOVE_TOPICS`].
    pub topic: usize,
    /// Log time = the stamp of the bus message that produced it, ns.
    pub stamp_ns: u64,
    /// Protobuf bytes.
    pub bytes: &'a [u8],
}

/// Builds the Foxglove messages from the bus messages, fed in stamp order.
pub struct View {
    arm: f64,
    f_min: f64,
    f_max: f64,
    truth: Option<SimTruth>,
    mocap: Option<MocapPose>,
    estimate: Option<StateEstimate>,
    motors: Option<MotorCommand>,
    command: Option<AttitudeCommand>,
    next_pose_ns: u64,
    next_path_ns: u64,
    next_flown_ns: u64,
    flown_spacing_ns: u64,
    flown: Vec<Point3>,
    plan: Vec<Point3>,
    waypoints: Vec<[f64; 3]>,
    buf: Vec<u8>,
}

impl View {
    /// A view of a vehicle with arm `arm` (m) and motor thrust bounds `f_min..f_max` (N).
    pub fn new(arm: f64, f_min: f64, f_max: f64) -> Self {
        Self {
            arm,
            f_min,
            f_max,
            truth: None,
            mocap: None,
            estimate: None,
            motors: None,
            command: None,
            next_pose_ns: 0,
            next_path_ns: 0,
            next_flown_ns: 0,
            flown_spacing_ns: FLOWN_SPACING_NS,
            flown: Vec::new(),
            plan: Vec::new(),
            waypoints: Vec::new(),
            buf: Vec::with_capacity(4096),
        }
    }

    /// Takes one bus message of topic `service` (payload `bytes`, stamped `stamp_ns`) and
    /// hands `out` the Foxglove messages now due. A payload that does not decode is ignored
    /// (the raw topic records it as it came).
    pub fn feed(&mut self, service: &str, stamp_ns: u64, bytes: &[u8], out: &mut impl FnMut(Out<'_>)) {
        let new_paths = with_message(service, bytes, |m| match m {
            Message::SimTruth(t) => {
                self.truth = Some(*t);
                Some(false)
            }
            Message::StateEstimate(e) => {
                self.estimate = Some(*e);
                Some(false)
            }
            Message::MocapPose(p) => {
                self.mocap = Some(*p);
                None
            }
            Message::MotorCommand(c) => {
                self.motors = Some(*c);
                None
            }
            Message::AttitudeCommand(c) => {
                self.command = Some(*c);
                None
            }
            Message::Trajectory(t) => {
                self.set_plan(t);
                Some(true)
            }
            Message::MissionRequest(r) => {
                let n = (r.waypoint_count as usize).min(r.waypoints.len());
                self.waypoints = r.waypoints[..n].iter().map(|w| w.position).collect();
                Some(true)
            }
            _ => None,
        });
        // what did not decode, and topics that change no pose or path, end here
        let Some(Some(new_paths)) = new_paths else {
            return;
        };
        if let Some(p) = self.body_position() {
            if stamp_ns >= self.next_flown_ns {
                self.push_flown(p);
                self.next_flown_ns = next_multiple(stamp_ns, self.flown_spacing_ns);
            }
        }
        if stamp_ns >= self.next_pose_ns && (self.truth.is_some() || self.estimate.is_some()) {
            self.next_pose_ns = next_multiple(stamp_ns, POSE_PERIOD_NS);
            self.emit_poses(stamp_ns, out);
        }
        if new_paths || stamp_ns >= self.next_path_ns {
            self.next_path_ns = next_multiple(stamp_ns, PATH_PERIOD_NS);
            let msg = self.paths(stamp_ns);
            self.emit(2, stamp_ns, &msg, out);
        }
    }

    /// The vehicle's position for the flown path: truth, else mocap, else the estimate.
    fn body_position(&self) -> Option<[f64; 3]> {
        self.truth
            .map(|t| t.pos)
            .or(self.mocap.map(|m| m.position))
            .or(self.estimate.map(|e| e.pos))
    }

    fn push_flown(&mut self, p: [f64; 3]) {
        if self.flown.len() >= MAX_FLOWN_POINTS {
            let mut i = 0;
            self.flown.retain(|_| {
                i += 1;
                i % 2 == 1
            });
            self.flown_spacing_ns *= 2;
        }
        self.flown.push(point(p));
    }

    fn set_plan(&mut self, t: &Trajectory) {
        self.plan.clear();
        let Ok(traj) = t.to_planner() else { return };
        let duration = t.duration();
        let steps = ((duration / PLAN_SPACING_S).ceil() as usize).clamp(1, MAX_PLAN_POINTS - 1);
        for i in 0..=steps {
            let s = traj.sample(duration * i as f64 / steps as f64);
            self.plan.push(point([s.pos.x, s.pos.y, s.pos.z]));
        }
    }

    fn emit_poses(&mut self, stamp_ns: u64, out: &mut impl FnMut(Out<'_>)) {
        let mut tf = FrameTransforms::default();
        let body = self
            .truth
            .map(|t| (t.header.stamp_ns, t.pos, t.q))
            .or(self.mocap.map(|m| (m.header.stamp_ns, m.position, m.q)));
        if let Some((ns, pos, q)) = body {
            tf.transforms.push(transform("body", ns, pos, q));
        }
        if let Some(e) = &self.estimate {
            tf.transforms
                .push(transform("estimate", e.header.stamp_ns, e.pos, e.q));
        }
        self.emit(0, stamp_ns, &tf, out);
        if let Some((_, _, q)) = body {
            let vehicle = self.vehicle(stamp_ns);
            self.emit(1, stamp_ns, &vehicle, out);
            let (roll, pitch, yaw) = Quat::from_array(q).normalized().to_euler();
            let deg = Vector3 {
                x: roll.to_degrees(),
                y: pitch.to_degrees(),
                z: yaw.to_degrees(),
            };
            self.emit(5, stamp_ns, &deg, out);
        }
        if let (Some(c), Some(e)) = (&self.command, &self.estimate) {
            let pose = PoseInFrame {
                timestamp: Some(stamp(c.header.stamp_ns)),
                frame_id: "world".into(),
                pose: Some(Pose {
                    position: Some(vector(e.pos)),
                    orientation: Some(rotation(c.q_d)),
                }),
            };
            self.emit(3, stamp_ns, &pose, out);
        }
        if let (Some(t), Some(e)) = (&self.truth, &self.estimate) {
            let err = Vector3 {
                x: e.pos[0] - t.pos[0],
                y: e.pos[1] - t.pos[1],
                z: e.pos[2] - t.pos[2],
            };
            self.emit(4, stamp_ns, &err, out);
        }
    }

    /// The vehicle in `body`: two arms of length `2 arm`, a hub, and the four rotors at
    /// Eq. 4's positions (motor 1 on +y, 2 on -x, 3 on -y, 4 on +x) coloured by thrust.
    fn vehicle(&self, stamp_ns: u64) -> SceneUpdate {
        let d = self.arm;
        let thrust = self.motors.map_or([0.0; 4], |m| m.thrust);
        let at = [[0.0, d, 0.0], [-d, 0.0, 0.0], [0.0, -d, 0.0], [d, 0.0, 0.0]];
        let rotor = 2.0 * ROTOR_RADIUS_PER_ARM * d;
        let cube = |size: [f64; 3], color: Color| CubePrimitive {
            pose: Some(pose_at([0.0; 3])),
            size: Some(vector(size)),
            color: Some(color),
        };
        let grey = Color {
            r: 0.3,
            g: 0.3,
            b: 0.35,
            a: 1.0,
        };
        let entity = SceneEntity {
            timestamp: Some(stamp(stamp_ns)),
            frame_id: "body".into(),
            id: "vehicle".into(),
            frame_locked: true,
            cubes: vec![
                cube([2.0 * d, 0.1 * d, 0.05 * d], grey),
                cube([0.1 * d, 2.0 * d, 0.05 * d], grey),
                // the hub, red on the front (+x) half so the heading shows
                cube([0.3 * d, 0.3 * d, 0.15 * d], grey),
            ],
            arrows: Vec::new(),
            spheres: vec![SpherePrimitive {
                pose: Some(pose_at([0.12 * d, 0.0, 0.0])),
                size: Some(vector([0.1 * d; 3])),
                color: Some(Color {
                    r: 1.0,
                    g: 0.1,
                    b: 0.1,
                    a: 1.0,
                }),
            }],
            cylinders: at
                .iter()
                .zip(thrust)
                .map(|(p, f)| CylinderPrimitive {
                    pose: Some(pose_at([p[0], p[1], 0.05 * d])),
                    size: Some(vector([rotor, rotor, 0.02 * d])),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: Some(thrust_color(f, self.f_min, self.f_max)),
                })
                .collect(),
            ..Default::default()
        };
        SceneUpdate {
            deletions: Vec::new(),
            entities: vec![entity],
        }
    }

    fn paths(&self, stamp_ns: u64) -> SceneUpdate {
        let line = |id: &str, points: &[Point3], color: Color| SceneEntity {
            timestamp: Some(stamp(stamp_ns)),
            frame_id: "world".into(),
            id: id.into(),
            lines: vec![LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                pose: Some(pose_at([0.0; 3])),
                thickness: 2.0,
                scale_invariant: true,
                points: points.to_vec(),
                color: Some(color),
                colors: Vec::new(),
                indices: Vec::new(),
            }],
            ..Default::default()
        };
        let mut entities = vec![
            line(
                "plan",
                &self.plan,
                Color {
                    r: 0.1,
                    g: 0.8,
                    b: 0.2,
                    a: 1.0,
                },
            ),
            line(
                "flown",
                &self.flown,
                Color {
                    r: 1.0,
                    g: 0.55,
                    b: 0.0,
                    a: 1.0,
                },
            ),
        ];
        entities.push(SceneEntity {
            timestamp: Some(stamp(stamp_ns)),
            frame_id: "world".into(),
            id: "waypoints".into(),
            spheres: self
                .waypoints
                .iter()
                .map(|w| SpherePrimitive {
                    pose: Some(pose_at(*w)),
                    size: Some(vector([0.06; 3])),
                    color: Some(Color {
                        r: 0.2,
                        g: 0.4,
                        b: 1.0,
                        a: 0.8,
                    }),
                })
                .collect(),
            ..Default::default()
        });
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    fn emit<M: Encode>(&mut self, topic: usize, stamp_ns: u64, msg: &M, out: &mut impl FnMut(Out<'_>)) {
        self.buf.clear();
        // Encoding into a Vec cannot run out of room: the error type has no other cause.
        if msg.encode(&mut self.buf).is_ok() {
            out(Out {
                topic,
                stamp_ns,
                bytes: &self.buf,
            });
        }
    }
}

/// The smallest multiple of `period` above `ns`.
fn next_multiple(ns: u64, period: u64) -> u64 {
    (ns / period + 1) * period
}

fn stamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn point(p: [f64; 3]) -> Point3 {
    Point3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn vector(p: [f64; 3]) -> Vector3 {
    Vector3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

/// An Eq. 1 attitude `q` (maps world to body coordinates) as Foxglove's rotation of the
/// child frame in its parent (body to world): the conjugate.
pub fn rotation(q: [f64; 4]) -> Quaternion {
    Quaternion {
        x: -q[1],
        y: -q[2],
        z: -q[3],
        w: q[0],
    }
}

fn pose_at(p: [f64; 3]) -> Pose {
    Pose {
        position: Some(vector(p)),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

fn transform(child: &str, ns: u64, pos: [f64; 3], q: [f64; 4]) -> FrameTransform {
    FrameTransform {
        timestamp: Some(stamp(ns)),
        parent_frame_id: "world".into(),
        child_frame_id: child.into(),
        translation: Some(vector(pos)),
        rotation: Some(rotation(q)),
    }
}

/// A motor's colour: grey at zero thrust, to red at `f_max`, to blue at `f_min` (< 0,
/// variable pitch); out of range or NaN clamps (a NaN shows grey).
pub fn thrust_color(f: f64, f_min: f64, f_max: f64) -> Color {
    let s = if f >= 0.0 && f_max > 0.0 {
        (f / f_max).min(1.0)
    } else if f < 0.0 && f_min < 0.0 {
        -(f / f_min).min(1.0)
    } else {
        0.0
    };
    let grey = 0.6;
    if s >= 0.0 {
        Color {
            r: grey + (1.0 - grey) * s,
            g: grey * (1.0 - s),
            b: grey * (1.0 - s),
            a: 1.0,
        }
    } else {
        let s = -s;
        Color {
            r: grey * (1.0 - s),
            g: grey * (1.0 - s),
            b: grey + (1.0 - grey) * s,
            a: 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerobat_math::Vec3;
    use aerobat_messages::{as_bytes, BusMessage, Header};
    use foxglove::Decode;

    fn truth(ns: u64, pos: [f64; 3], q: [f64; 4]) -> SimTruth {
        SimTruth {
            header: Header {
                stamp_ns: ns,
                seq: ns / 1_000_000,
            },
            pos,
            q,
            ..Default::default()
        }
    }

    #[test]
    fn the_transform_rotation_takes_body_vectors_to_world_as_eq_1_does() {
        // GIVEN an attitude q of Eq. 1 (roll 0.3, pitch -0.5, yaw 2 rad) and a body vector
        let q = Quat::from_euler(0.3, -0.5, 2.0);
        let vb = Vec3::new(0.2, -1.0, 0.7);
        // WHEN the Foxglove rotation (child body in parent world) rotates it, Hamilton
        // product r (x) v (x) r*, written out here
        let r = rotation([q.w, q.x, q.y, q.z]);
        let (w, u) = (r.w, Vec3::new(r.x, r.y, r.z));
        let got = vb * (w * w - u.dot(&u)) + u * (2.0 * u.dot(&vb)) + u.cross(&vb) * (2.0 * w);
        // THEN it is Eq. 1's body-to-inertial rotation of aerobat-math
        let want = q.body_to_inertial(&vb);
        assert!((got - want).norm() < 1e-12, "{got} vs {want}");
    }

    #[test]
    fn a_second_of_1_khz_truth_gives_50_poses_and_2_paths() {
        // GIVEN a view and one second of truth at 1 kHz
        let mut view = View::new(0.175, -3.0, 3.0);
        let mut counts = [0usize; FOXGLOVE_TOPICS.len()];
        let mut last_tf = None;
        for i in 0..1000u64 {
            let t = truth(i * 1_000_000, [0.0, 0.0, i as f64 * 1e-3], [1.0, 0.0, 0.0, 0.0]);
            // WHEN each is fed in stamp order
            view.feed(
                SimTruth::TOPIC.service,
                t.header.stamp_ns,
                as_bytes(&t),
                &mut |o| {
                    counts[o.topic] += 1;
                    if o.topic == 0 {
                        last_tf = Some(FrameTransforms::decode(o.bytes).unwrap());
                    }
                },
            );
        }
        // THEN the pose topics come at 50 Hz, the paths at 2 Hz, nothing needs an estimate
        assert_eq!(counts[0], 50, "tf");
        assert_eq!(counts[1], 50, "vehicle");
        assert_eq!(counts[5], 50, "attitude");
        assert_eq!(counts[2], 2, "paths");
        assert_eq!((counts[3], counts[4]), (0, 0), "no command, no estimate");
        // AND the last transform is the truth it was made from (stamp 980 ms, z 0.98 m)
        let tf = last_tf.unwrap();
        let b = &tf.transforms[0];
        assert_eq!(
            (b.parent_frame_id.as_str(), b.child_frame_id.as_str()),
            ("world", "body")
        );
        let ts = b.timestamp.unwrap();
        assert_eq!((ts.sec(), ts.nsec()), (0, 980_000_000));
        assert!((b.translation.unwrap().z - 0.98).abs() < 1e-12);
    }

    #[test]
    fn the_flown_path_keeps_its_shape_past_its_point_budget() {
        // GIVEN a view fed far more path points than it keeps
        let mut view = View::new(0.175, -3.0, 3.0);
        let n = 3 * MAX_FLOWN_POINTS as u64;
        for i in 0..n {
            let t = truth(i * FLOWN_SPACING_NS, [i as f64, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
            view.feed(
                SimTruth::TOPIC.service,
                t.header.stamp_ns,
                as_bytes(&t),
                &mut |_| {},
            );
        }
        // THEN it holds at most the budget, from the first point to (near) the last
        assert!(view.flown.len() <= MAX_FLOWN_POINTS);
        assert_eq!(view.flown[0].x, 0.0);
        let last = view.flown.last().unwrap().x;
        assert!(last >= (n - 4) as f64, "{last} of {n}");
    }

    #[test]
    fn rotor_colours_run_from_blue_through_grey_to_red() {
        // GIVEN variable-pitch bounds -3..3 N, WHEN coloured, THEN the ends are pure
        // red and blue, zero (and NaN) grey, and beyond the bounds clamps
        let c = |f| {
            let k = thrust_color(f, -3.0, 3.0);
            [k.r, k.g, k.b]
        };
        assert_eq!(c(3.0), [1.0, 0.0, 0.0]);
        assert_eq!(c(9.0), [1.0, 0.0, 0.0]);
        assert_eq!(c(-3.0), [0.0, 0.0, 1.0]);
        assert_eq!(c(0.0), [0.6, 0.6, 0.6]);
        assert_eq!(c(f64::NAN), [0.6, 0.6, 0.6]);
        // a fixed-pitch vehicle (f_min > 0) never shows blue
        assert!(thrust_color(0.1, 0.2, 4.0).b >= 0.6 * (1.0 - 0.1 / 4.0) - 1e-12);
    }
}
